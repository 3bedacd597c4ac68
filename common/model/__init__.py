"""The pure model of the paper: graph, maps, partitions, routes, refresh statistics, trust, config, world.

Nothing here imports zenoh, asyncio, threading or time, or knows about messages (``tests/test_layers.py``).
"""
