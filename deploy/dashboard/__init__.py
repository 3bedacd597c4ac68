"""The live dashboard: watch a patrol in the browser, live over Zenoh or replayed from a run folder.

One page (``static/``: plain JavaScript and canvas, nothing loaded from outside) fed by a read-only
aiohttp server (``server.py``). Both modes build the same document: the *scene* (map, team, thresholds,
``scene.py``) and time series of poses, visits, trust, the team's running max, node moves and events.
Replay reads a finished run folder (``replay.py``) and sends it once, bounded in size; the page plays
it. Live mode is one more Zenoh client on the run's key space (``live.py``) that only subscribes; its
state (``feed.py``, no I/O) keeps bounded histories and the server streams what is new at a bounded rate.

``python -m trustpatrol.deploy.dashboard`` (``command.py``) is the entry point.
"""
