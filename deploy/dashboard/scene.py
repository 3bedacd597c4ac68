"""The scene of a run: what the page draws that does not change over time (the map, the team, thresholds).

Built from the scenario and its :class:`~trustpatrol.common.model.world.World` the same way in both modes,
so a live run and its replay look the same. Rooms are drawn as the bounding box of their nodes plus a
margin (the graph has no walls). The reference level of the running-max chart is the all-perform run's
``running_max_mean_s`` when one is given (:func:`reference_level`), else the partition's nominal max
refresh (every robot at nominal speed, no turns), labelled as such.
"""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path
from typing import Any

from trustpatrol.common.model.config import Scenario
from trustpatrol.common.model.world import World

#: Room margin as a fraction of the graph's median edge length (at most 0.4 of the closest gap between rooms).
ROOM_MARGIN = 0.45
#: Margin of the whole map around its rooms and nodes, as a fraction of the median edge length.
MAP_MARGIN = 0.15


class BadReference(ValueError):
    """A ``--reference`` that is neither a number of seconds nor a finished run folder."""


def reference_level(value: str | float | None) -> dict[str, Any] | None:
    """The running-max reference line: ``{"value": seconds, "label": text}`` or None.

    Args:
        value: seconds (a number or a numeric string), or a run folder whose ``summary.json`` gives
            ``running_max_mean_s`` (an all-perform run, typically).

    Raises:
        BadReference: neither a positive number nor a folder with a readable ``summary.json``.
    """
    if value is None:
        return None
    try:
        seconds = float(value)
    except ValueError:
        seconds = None
    if seconds is not None:
        if not seconds > 0.0:
            raise BadReference(f"--reference: {value!r} must be positive seconds or a run folder")
        return {"value": seconds, "label": f"reference {seconds:.1f} s"}
    path = Path(str(value)) / "summary.json"
    try:
        summary = json.loads(path.read_text())
        level = float(summary["running_max_mean_s"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise BadReference(f"--reference {value}: no running_max_mean_s in {path} ({err})") from None
    return {"value": level, "label": f"{summary.get('strategy', 'reference')} run, mean M_k^R {level:.1f} s"}


def _boxes(world: World) -> dict[int, tuple[float, float, float, float]]:
    out = {}
    for room, nodes in world.graph.rooms().items():
        xs = [world.graph.position(v)[0] for v in nodes]
        ys = [world.graph.position(v)[1] for v in nodes]
        out[room] = (min(xs), min(ys), max(xs), max(ys))
    return out


def _rooms(world: World, unit: float) -> list[list[float]]:
    """``[room, x0, y0, x1, y1]`` per room: its nodes' box plus a margin that keeps the boxes apart."""
    boxes = _boxes(world)
    gap = math.inf
    for a, (ax0, ay0, ax1, ay1) in boxes.items():
        for b, (bx0, by0, bx1, by1) in boxes.items():
            if a < b:  # boxes apart along x or y stay apart with margins under half that distance
                gap = min(gap, max(bx0 - ax1, ax0 - bx1, by0 - ay1, ay0 - by1))
    margin = min(ROOM_MARGIN * unit, 0.4 * gap) if gap > 0 else ROOM_MARGIN * unit
    return [[room, x0 - margin, y0 - margin, x1 + margin, y1 + margin] for room, (x0, y0, x1, y1) in boxes.items()]


def build_scene(scenario: Scenario, world: World, *, reference: dict[str, Any] | None = None,
                source: str = "") -> dict[str, Any]:
    """The scene document of a run of ``scenario`` on ``world``.

    Args:
        scenario: the run's effective scenario.
        world: ``build_world(scenario)``.
        reference: the running-max reference line (:func:`reference_level`), or None for the nominal level.
        source: where the scenario came from (shown in the page).
    """
    graph = world.graph
    lengths = [float(d["length"]) for _, _, d in graph.nx.edges(data=True)]
    unit = statistics.median(lengths) if lengths else 1.0
    rooms = _rooms(world, unit)
    margin = MAP_MARGIN * unit
    nodes = [[v, round(graph.position(v)[0], 4), round(graph.position(v)[1], 4), graph.room(v)]
             for v in graph.nodes]
    xs = [n[1] for n in nodes]
    ys = [n[2] for n in nodes]
    x0 = min([*xs, *(r[1] for r in rooms)]) - margin
    y0 = min([*ys, *(r[2] for r in rooms)]) - margin
    x1 = max([*xs, *(r[3] for r in rooms)]) + margin
    y1 = max([*ys, *(r[4] for r in rooms)]) + margin
    partition = world.partition
    owners = ({} if partition.strategy == "cyclic"
              else {str(v): r for r, block in partition.blocks.items() for v in block})
    factor = scenario.monitor.patrol_period_factor
    nominal = world.period / factor
    if reference is None:
        reference = {"value": nominal, "label": f"nominal max refresh {nominal:.1f} s (all perform, no turns)"}
    return {
        "name": scenario.name,
        "strategy": scenario.strategy,
        "seed": scenario.seed,
        "duration_s": scenario.duration_s,
        "time_scale": scenario.time_scale,
        "source": source,
        "map": {"source": graph.source, "nodes": nodes, "edges": [[u, v] for u, v in graph.nx.edges],
                "rooms": rooms, "bounds": [x0, y0, x1, y1]},
        "robots": partition.robots(),
        "poor": list(scenario.robots.poor),
        "partition": partition.strategy,
        "owners": owners,
        "period_s": world.period,
        "thresholds": {"theta_tau": scenario.trust.theta_tau, "theta_gamma": scenario.trust.theta_gamma,
                       "recover_tau": scenario.trust.recover_tau},
        "reference": reference,
    }
