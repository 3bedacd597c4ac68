"""A robot process joins its run: it asks the authority of its deployment, waiting for it if it is not up yet.

The robot knows its id, the router and its deployment's name only. It waits until the authority's join
queryable (``keys.join``) is declared on the router (the querier's matching status: an event), asks it
(also every :data:`RETRY_S` without that event: a retried query, in case the event is missed), and takes the :class:`~trustpatrol.common.wire.messages.Welcome`. A query that finds the queryable
but gets no answer (the authority is going down, or still replaying its log) is asked again after the next
matching event or the query's own timeout, up to :data:`MAX_FAILED_ROUNDS` times in a row (then the
authority is broken, not starting: the robot gives up with the last error). The Welcome's scenario becomes
the run's :class:`Setup`; the graph file of a ``map.kind = "file"`` scenario is written into the robot's folder (or a temporary one).
The robot prints ``<id>: joining deployment '<name>' ...`` before it waits (tests wait for that line).
"""

from __future__ import annotations

import logging
import os
import socket
import tempfile
import time
from pathlib import Path

import msgspec

from trustpatrol.common.model.config import ConfigError, Scenario
from trustpatrol.common.model.world import build_world
from trustpatrol.common.runtime.message_bus import MessageBus
from trustpatrol.common.runtime.process import Setup
from trustpatrol.common.wire import keys
from trustpatrol.common.wire.messages import JoinRequest, MessageDecodeError, Welcome, decode_as, encode

log = logging.getLogger(__name__)

__all__ = ["ASK_TIMEOUT_S", "MAX_FAILED_ROUNDS", "RETRY_S", "JoinTimeout", "join", "setup_of"]

#: Wall seconds one join query waits for its answer.
ASK_TIMEOUT_S = 5.0
#: Join queries in a row that found the queryable but got no Welcome before the robot gives up.
MAX_FAILED_ROUNDS = 5
#: Wall seconds a robot waits for the queryable's matching event before it asks anyway (a retried query:
#: the join does not hang on the event alone).
RETRY_S = 2.0


class JoinTimeout(ValueError):
    """No authority answered the join ask in time."""


async def join(mbus: MessageBus, deployment: str, robot: str, *, timeout: float | None = None) -> Welcome:
    """Ask to join ``deployment`` as ``robot`` until the authority answers; its Welcome.

    Args:
        mbus: the robot's bus.
        deployment: the deployment's name (``--deployment``).
        robot: the robot's id.
        timeout: wall seconds to wait for an answer in all (None: for ever).

    Raises:
        JoinTimeout: no answer within ``timeout``.
        ValueError: :data:`MAX_FAILED_ROUNDS` queries in a row were answered with errors or not at all.
    """
    key = keys.join(deployment, robot)
    request = encode(JoinRequest(sender=robot, seq=0, t=0.0, host=socket.gethostname()[:256]))
    deadline = None if timeout is None else time.monotonic() + timeout
    print(f"{robot}: joining deployment {deployment!r} (waiting for its authority)", flush=True)
    said, failed, last = False, 0, "no answer"
    while True:
        left = None if deadline is None else deadline - time.monotonic()
        if left is not None and left <= 0:
            raise JoinTimeout(f"no authority of deployment {deployment!r} answered within {timeout:g} s "
                              f"(key {key})")
        wait = RETRY_S if left is None else min(RETRY_S, left)
        matched = await mbus.bus.wait_for_queryables(key, timeout=wait)
        if matched and not said:
            log.info("%s: the authority of %r is up, joining", robot, deployment)
            said = True
        replies = await mbus.bus.query(key, request, timeout=min(ASK_TIMEOUT_S, left or ASK_TIMEOUT_S))
        if not replies and not matched:
            continue  # nobody there yet: wait for the queryable again
        for reply in replies:
            if not reply.ok:
                last = f"error reply {reply.payload[:200]!r}"
                continue
            try:
                return decode_as(reply.payload, Welcome)
            except MessageDecodeError as err:
                last = f"malformed answer ({err})"
                mbus.reject(err.reason, key, str(err))
        failed += 1
        if failed >= MAX_FAILED_ROUNDS:
            raise ValueError(f"join {key}: {failed} queries in a row got no Welcome; last: {last}")


def setup_of(welcome: Welcome, robot: str, out: Path | None) -> Setup:
    """The robot's :class:`Setup` from ``welcome`` (its graph file written under ``out`` or a temporary folder).

    Raises:
        ValueError: the authority refused the robot, or sent a scenario that does not decode or build.
    """
    if welcome.error:
        raise ValueError(f"the authority refused to let {robot} join: {welcome.error}")
    try:
        scenario = msgspec.json.decode(welcome.scenario, type=Scenario)
    except (msgspec.ValidationError, msgspec.DecodeError) as err:
        raise ConfigError(f"the authority's scenario (run {welcome.run_id}): {err}") from err
    if scenario.map.kind == "file":
        if not welcome.map_file or not welcome.map_name or Path(welcome.map_name).name != welcome.map_name:
            raise ConfigError(f"the authority's scenario (run {welcome.run_id}): map.file: no graph file sent")
        folder = (out / "map") if out is not None else Path(tempfile.mkdtemp(prefix="trustpatrol-map-"))
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / welcome.map_name
        # robots of one host may share ``out``: each writes its own copy, then renames it into place (atomic),
        # so no robot ever reads a copy that another is still writing
        partial = folder / f".{welcome.map_name}.{robot}.partial"
        partial.write_bytes(welcome.map_file)
        os.replace(partial, path)
        scenario = msgspec.structs.replace(scenario, map=msgspec.structs.replace(scenario.map, file=str(path)))
    return Setup(robot, welcome.run_id, scenario, build_world(scenario), out)
