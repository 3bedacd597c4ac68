"""The in-process driver is deterministic: same seed, same files; another seed, other files.

Each run happens in its own interpreter with its own ``PYTHONHASHSEED``, so that an iteration over a set
or dict of strings whose order depends on string hashing would show up as a difference. The batched pose
sampling of the in-process driver is checked against one timer event per pose (the Zenoh robots' way).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.deploy.inprocess import InProcessRun

pytestmark = pytest.mark.e2e  # each run happens in its own interpreter (its own PYTHONHASHSEED)

ROOT = Path(__file__).resolve().parents[1]
STRATEGIES = ("naive", "central", "local", "all-perform")
DURATION = 700.0  # long enough for r3 to become untrusted (central: about 660 s) and the local monitor to act
FILES = ("visits.csv", "trust.csv")

_RUNS = """
import sys
from pathlib import Path
from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.deploy.inprocess import InProcessRun

out, seed, duration = Path(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
base = load_scenario(default_scenario_path())
for strategy in sys.argv[4:]:
    scenario = override(base, {"strategy": strategy, "seed": seed, "duration_s": duration})
    InProcessRun(scenario).run().write(out / strategy)
"""


def _runs(out: Path, seed: int, hash_seed: str) -> Path:
    env = {**os.environ, "PYTHONHASHSEED": hash_seed}
    subprocess.run([sys.executable, "-c", _RUNS, str(out), str(seed), str(DURATION), *STRATEGIES],
                   cwd=ROOT, env=env, check=True, timeout=120)
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("determinism")
    return {"a": _runs(base / "a", 1, "1"), "b": _runs(base / "b", 1, "2"), "other": _runs(base / "c", 2, "1")}


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_same_seed_gives_byte_identical_files(runs: dict[str, Path], strategy: str) -> None:
    for name in FILES:
        a = (runs["a"] / strategy / name).read_bytes()
        b = (runs["b"] / strategy / name).read_bytes()
        assert a.count(b"\n") > 10, f"{strategy}/{name} is nearly empty"
        assert a == b, f"{strategy}/{name} differs between two runs with seed 1"
    for robot in ("r1", "r3"):  # the robots' own ground truth too
        for suffix in (".csv", "_poses.csv"):
            path = Path("robots") / f"{robot}{suffix}"
            assert (runs["a"] / strategy / path).read_bytes() == (runs["b"] / strategy / path).read_bytes()


@pytest.mark.parametrize("strategy", ["naive", "central", "local"])
def test_another_seed_gives_other_visits(runs: dict[str, Path], strategy: str) -> None:
    # the poor performer's speed samples differ, so its visit times do
    assert (runs["a"] / strategy / "visits.csv").read_bytes() != (runs["other"] / strategy / "visits.csv").read_bytes()


def test_all_perform_draws_nothing_random(runs: dict[str, Path]) -> None:
    # no poor performer and no slowdowns in the museum scenario: the seed has nothing to change
    a, other = runs["a"] / "all-perform" / "visits.csv", runs["other"] / "all-perform" / "visits.csv"
    assert a.read_bytes() == other.read_bytes()


@pytest.mark.parametrize("strategy", ["central", "local"])
def test_batched_poses_change_nothing(strategy: str) -> None:
    scenario = override(load_scenario(default_scenario_path()), {"strategy": strategy, "duration_s": 400.0})
    eager = InProcessRun(scenario, batch_poses=False).run()
    batched = InProcessRun(scenario).run()
    assert eager.authority.records.csv_tables() == batched.authority.records.csv_tables()
    for rid, robot in eager.robots.items():
        other = batched.robots[rid]
        assert len(robot.trajectory) == 401  # t = 0, 1, ..., 400 at 1 Hz
        assert robot.trajectory == other.trajectory  # exactly, float for float
        assert robot.visit_log == other.visit_log
        assert robot.stamper.next_seq == other.stamper.next_seq  # poses still take their sequence numbers
    assert eager.published == batched.published


def test_leg_sample_is_pose_at_float_for_float() -> None:
    import random

    from trustpatrol.agents.core.kinematics import Pose2D, plan_leg, spin_leg

    rnd = random.Random(7)
    for _ in range(50):
        start = Pose2D(rnd.uniform(-5, 5), rnd.uniform(-5, 5), rnd.uniform(-3.1, 3.1))
        waypoints = [(rnd.uniform(-5, 5), rnd.uniform(-5, 5), 0.0) for _ in range(rnd.randint(0, 4))]
        x, y = start.x, start.y
        for i, (wx, wy, _) in enumerate(waypoints):  # lengths at least the straight line
            waypoints[i] = (wx, wy, ((wx - x) ** 2 + (wy - y) ** 2) ** 0.5 * rnd.uniform(1.0, 1.5))
            x, y = wx, wy
        t0 = rnd.uniform(0, 100)
        leg = plan_leg(start, waypoints, t0, 0.25, 1.5) if waypoints else spin_leg(start, t0, 6.283, 1.5)
        times = sorted([t0 - 1, t0, leg.arrival, leg.arrival + 2] + [rnd.uniform(t0, leg.arrival) for _ in range(20)]
                       + [p.t_start for p in leg.phases])
        expected = [(t, p.x, p.y, p.theta) for t in times for p in [leg.pose_at(t)]]
        assert leg.sample(times) == expected
