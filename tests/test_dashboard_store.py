"""The page's run store (deploy/dashboard/static/store.js) in Node: the lookups the page draws from.

Poses interpolated between samples, a node's idleness at any time, owners after node moves, the latest
trust record, a robot's refresh statistics, failures, and a live delta appended to a replay-shaped store.
Skips without ``node``.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

STORE = Path(__file__).resolve().parents[1] / "deploy" / "dashboard" / "static" / "store.js"

SCRIPT = """
import { RunStore } from "%s";
const doc = {
  mode: "replay", run: {},
  scene: { robots: ["r1", "r2"], owners: { "1": "r1", "2": "r2" },
           map: { nodes: [[1, 0, 0, null], [2, 1, 0, null]], edges: [[1, 2]] } },
  series: {
    poses: { r1: [[0, 10], [0, 10], [0, 0], [3.0, -3.0]] },
    visits: [[5, 3], ["r1", "r2"], [1, 2], [5, 3]],
    trust: [[60], ["r1"], [2], [1], [0.67], [0.27], [1]],
    team: [[60], [61.5]],
    moves: [[30], [1], ["r2"]],
  },
  events: [[50, "back", "r2", "r2 is back"], [40, "failed", "r2", "r2 failed"]],
};
const s = new RunStore(doc);
const out = {
  pose: s.poseAt("r1", 5), before: s.poseAt("r1", -1), after: s.poseAt("r1", 99), none: s.poseAt("r2", 5),
  idle: [s.idleAt(1, 4), s.idleAt(1, 7), s.idleAt(2, 10)],
  owners: [s.ownersAt(10), s.ownersAt(31)],
  trust: [s.trustAt("r1", 59), s.trustAt("r1", 61)],
  refresh: [s.refreshAt("r1", 4), s.refreshAt("r1", 6)],
  failed: [s.failedAt("r2", 39), s.failedAt("r2", 45), s.failedAt("r2", 55)],
  team: [s.teamAt(59), s.teamAt(60)], maxIdle: s.maxIdleAt(6),
};
s.append({ series: { visits: [[8], ["r1"], [1], [3]] }, robots: ["r3", "r1"] });
out.live = { idle: s.idleAt(1, 9), refresh: s.refreshAt("r1", 9), robots: s.robots };
console.log(JSON.stringify(out));
"""


def test_the_page_store_answers_what_the_page_draws() -> None:
    node = shutil.which("node")
    if node is None:
        pytest.skip("no node: the page's store is tested in Node")
    result = subprocess.run([node, "--input-type=module", "-e", SCRIPT % STORE.as_uri()], capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout)
    assert out["pose"]["x"] == pytest.approx(5.0) and out["pose"]["y"] == 0
    assert out["pose"]["th"] == pytest.approx(3.0 + (2 * 3.14159265 - 6.0) / 2, abs=1e-6)  # the short way round
    assert out["before"]["x"] == 0 and out["after"]["x"] == 10 and out["none"] is None
    assert out["idle"] == [4, 2, 7]
    assert out["owners"] == [{"1": "r1", "2": "r2"}, {"1": "r2", "2": "r2"}]
    assert out["trust"][0] is None and out["trust"][1]["tau"] == 0.67 and out["trust"][1]["trusted"] is True
    assert out["refresh"] == [{"max": None, "avg": None, "visits": 0}, {"max": 5, "avg": 5, "visits": 1}]
    assert out["failed"] == [False, True, False]  # events are kept in time order whatever order they came in
    assert out["team"] == [None, 61.5] and out["maxIdle"] == 3  # node 2, last visited at 3 s
    assert out["live"] == {"idle": 1, "refresh": {"max": 5, "avg": 4, "visits": 2}, "robots": ["r1", "r2", "r3"]}
