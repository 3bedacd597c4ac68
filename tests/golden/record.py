"""Golden outputs of the in-process driver: a fingerprint of every result file of a fixed set of runs.

A refactor that must not change behaviour is checked against them (``tests/test_golden.py``); a change
of behaviour regenerates them in its own commit, saying which numbers moved and why::

    python -m tests.golden.record            # rewrite tests/golden/manifest.json
    python -m tests.golden.record --check    # compare, print what differs

Each run is fingerprinted by the SHA-256 of its result files (visits, trust, monitor, team, authority, the robots'
visit logs and trajectories), of the robots' counters and of the ``reassignments``, ``transitions`` and
``authority_counters`` of its summary (as written: a count of 3 written as 3.0 is a difference).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.deploy.inprocess import InProcessRun

MANIFEST = Path(__file__).with_name("manifest.json")
DATA = Path(__file__).resolve().parents[1] / "data" / "patrolling_sim"
STRATEGIES = ("naive", "central", "local", "all-perform", "threshold", "adaptive")
SEEDS = (1, 2, 3, 4, 5)
NOISE = {"robots.slowdown_rate_per_h": 4.0, "robots.slowdown_factor": 0.3, "robots.slowdown_duration_s": 120.0}
FILES = ("visits.csv", "trust.csv", "monitor.csv", "team.csv", "reassignments.csv", "transitions.csv", "authority.json")


def cases() -> dict[str, dict]:
    """Run name -> scenario overrides: every strategy x seeds 1..5 on the museum, plus noise and a file map."""
    out: dict[str, dict] = {}
    for strategy in STRATEGIES:
        for seed in SEEDS:
            out[f"{strategy}-s{seed}"] = {"strategy": strategy, "seed": seed}
        out[f"{strategy}-noise-s1"] = {"strategy": strategy, "seed": 1, **NOISE}
    for strategy in ("central", "local", "adaptive"):
        out[f"{strategy}-grid-s1"] = {"strategy": strategy, "seed": 1, "map.kind": "file",
                                      "map.file": str(DATA / "grid.graph"), "robots.count": 4,
                                      "robots.poor": ["r2"]}
    return out


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def fingerprint(name: str, updates: dict, work: Path) -> dict[str, str]:
    """Run one case in-process and return file name -> SHA-256."""
    scenario = override(load_scenario(default_scenario_path()), updates)
    out = work / name
    summary = InProcessRun(scenario).run().write(out)
    prints = {f: _digest((out / f).read_bytes()) for f in FILES if (out / f).exists()}
    for path in sorted((out / "robots").glob("*.csv")):
        prints[f"robots/{path.name}"] = _digest(path.read_bytes())
    for path in sorted((out / "robots").glob("*.json")):  # the counters as written: 3 and 3.0 differ
        prints[f"robots/{path.name}.counters"] = _digest(json.dumps(json.loads(path.read_text())["counters"]).encode())
    for field in ("reassignments", "transitions", "authority_counters"):
        prints[f"summary.{field}"] = _digest(json.dumps(summary[field], sort_keys=True).encode())
    return prints


def record_all() -> dict[str, dict[str, str]]:
    with tempfile.TemporaryDirectory() as tmp:
        return {name: fingerprint(name, updates, Path(tmp)) for name, updates in cases().items()}


def differences(expected: dict, actual: dict) -> list[str]:
    """One line per run and file whose fingerprint differs (or is missing on one side)."""
    lines = []
    for name in sorted(set(expected) | set(actual)):
        e, a = expected.get(name, {}), actual.get(name, {})
        for f in sorted(set(e) | set(a)):
            if e.get(f) != a.get(f):
                lines.append(f"{name}: {f} differs")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.golden.record", description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare with the manifest instead of writing it")
    args = parser.parse_args(argv)
    actual = record_all()
    if args.check:
        diff = differences(json.loads(MANIFEST.read_text()), actual)
        print("\n".join(diff) or f"all {len(actual)} runs match")
        return 1 if diff else 0
    MANIFEST.write_text(json.dumps(actual, indent=1, sort_keys=True) + "\n")
    print(f"wrote {MANIFEST} ({len(actual)} runs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
