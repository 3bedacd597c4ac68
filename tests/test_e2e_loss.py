"""Real processes under 30 % injected loss of data and of acknowledgements: nothing lost, nothing twice.

The launcher runs the router, the authority and eight robot processes with ``[network] loss_data =
loss_ack = 0.3``. The robots' own ground-truth logs (robots/<id>.csv) are the reference: the authority's
visits.csv must hold exactly the same (robot, node, t) multiset, and every trust observation a robot sent
(its ``monitor_observations_sent`` counter) must have reached the authority's core exactly once (the
core's ``observations_received`` counts first copies only; duplicates are acknowledged and dropped).
"""

from __future__ import annotations

import csv
import json
from collections import Counter
from pathlib import Path

import pytest

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.deploy.launcher import launch

LOSS = 0.3


def _visits(path: Path) -> Counter[tuple[str, int, float]]:
    with path.open(newline="") as handle:
        return Counter((row["robot"], int(row["node"]), float(row["t"])) for row in csv.DictReader(handle))


def _ground_truth(out: Path) -> Counter[tuple[str, int, float]]:
    truth: Counter[tuple[str, int, float]] = Counter()
    for path in sorted((out / "robots").glob("r*.csv")):
        if not path.stem.endswith("_poses"):
            truth.update(_visits(path))
    return truth


@pytest.fixture(scope="module")
def lossy_local_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("loss") / "run"
    scenario = override(load_scenario(default_scenario_path()), {
        "strategy": "local", "duration_s": 900.0, "time_scale": 150.0,
        "network.loss_data": LOSS, "network.loss_ack": LOSS,
    })
    return launch(scenario, out, echo=False), out


def test_every_visit_recorded_exactly_once_under_loss(lossy_local_run: tuple[dict, Path]) -> None:
    summary, out = lossy_local_run
    assert all(p["exit_code"] == 0 for p in summary["processes"].values()), summary["processes"]
    truth = _ground_truth(out)
    recorded = _visits(out / "visits.csv")
    assert sum(truth.values()) > 200  # 8 robots, 900 sim s: a real run, not an empty one
    assert truth - recorded == Counter(), "visits lost"
    assert recorded - truth == Counter(), "visits recorded that no robot made (or twice)"
    # the loss was real and the acknowledgement scheme worked for it
    msgs = summary["messages"]
    assert msgs["injected_drops"] > 0.2 * msgs["published"]  # about 30 % of what left the processes
    assert msgs["retransmissions"] > 0 and msgs["duplicates_ignored"] > 0
    assert msgs["given_up"] == 0


def test_every_observation_applied_exactly_once_under_loss(lossy_local_run: tuple[dict, Path]) -> None:
    summary, out = lossy_local_run
    sent = 0
    for path in sorted((out / "robots").glob("r*.json")):
        info = json.loads(path.read_text())
        sent += info["counters"]["monitor_observations_sent"]
        assert info["counters"]["outstanding"] == 0, (path.stem, info["counters"])
    counters = json.loads((out / "authority.json").read_text())["counters"]
    assert sent > 0
    assert counters["observations_received"] == sent
    assert counters["duplicates"] > 0  # lost acks made the robots resend, and the copies were recognised


def test_robots_and_authority_agree_on_the_final_owners(lossy_local_run: tuple[dict, Path]) -> None:
    summary, out = lossy_local_run
    held = {}
    for path in sorted((out / "robots").glob("r*.json")):
        info = json.loads(path.read_text())
        held.update({node: info["robot"] for node in info["nodes"]})
    table = {node: rid for rid, record in summary["robots"].items() for node in record["nodes"]}
    assert held == table
