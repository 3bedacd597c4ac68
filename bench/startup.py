"""The start-up benchmark: the whole ``trustpatrol run`` command, and start-up / teardown by team size.

    python -m bench.startup [--out bench_startup.json] [--repeats 3] [--scales 300,450,600,900]
                            [--teams 8,64] [--spawn]

Each figure is the median of ``--repeats`` runs of the real command (``trustpatrol run ... --quiet``, a
fresh process each time, so its imports count), read from the wall clock around it and from the run's
``summary.json`` (``lifecycle``: start-up is command start to RunStart, teardown run end to the launcher's
return). It prints, beside the issue's targets and as ratios to them:

* the 30-minute museum (central, 8 robots) at each time scale of ``--scales``: the whole command's wall
  time and whether the run kept its time scale (``faithful``); the target is the highest faithful scale's
  wall time, at most 6 s;
* start-up for 10 processes (8 robots, the authority, the router: the museum) and for 66 (64 robots on a
  room grid, a short run): at most 1.5 s and 6 s.

``--spawn`` starts every child as ``python -m ...`` instead of forking it from the warm parent
(``deploy/forkserver.py``), for the comparison.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from trustpatrol.common.model.config import default_scenario_path
from trustpatrol.common.model.maps import grid_for_team
from trustpatrol.deploy.forked import SPAWN_ENV

#: The issue's targets (wall s).
WHOLE_RUN_TARGET_S = 6.0
STARTUP_TARGETS_S = {10: 1.5, 66: 6.0}
#: Sim duration and time scale of the start-up runs of a room grid (short: only start-up and teardown count).
GRID_RUN = (60.0, 20.0)


def trustpatrol_command() -> list[str]:
    """The ``trustpatrol`` command of this interpreter's environment."""
    script = Path(sys.executable).with_name("trustpatrol")
    return [str(script)] if script.exists() else [sys.executable, "-m", "trustpatrol.cli"]


def grid_config(team: int, folder: Path) -> Path:
    """A scenario TOML: the shipped museum's, on the room grid of ``team`` robots."""
    graph = folder / f"grid{team}.json"
    grid_for_team(team).save_json(graph)
    text = default_scenario_path().read_text()
    for old, new in (('kind = "museum"', 'kind = "file"'), ('file = ""', f'file = "{graph}"'),
                     ("count = 8 ", f"count = {team} ")):
        if old not in text:
            raise ValueError(f"{default_scenario_path()}: no {old!r} to replace")
        text = text.replace(old, new, 1)
    path = folder / f"grid{team}.toml"
    path.write_text(text)
    return path


def one_run(args: list[str], folder: Path, spawn: bool) -> dict[str, Any]:
    """Run ``trustpatrol run ARGS`` once; its wall time and summary figures."""
    out = Path(tempfile.mkdtemp(prefix="run-", dir=folder))
    env = {**os.environ, **({SPAWN_ENV: "1"} if spawn else {})}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.monotonic()
    proc = subprocess.run([*trustpatrol_command(), "run", "--quiet", "--out", str(out / "run"), *args],
                          capture_output=True, text=True, env=env, timeout=600)
    wall = time.monotonic() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the command and every process it waited for
    cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        print(f"  run failed ({proc.returncode}): {' | '.join(tail)}", file=sys.stderr, flush=True)
        return {"ok": False, "wall_s": wall, "cpu_s": cpu}
    summary = json.loads((out / "run" / "summary.json").read_text())
    life = summary.get("lifecycle", {})
    return {"ok": True, "wall_s": wall, "cpu_s": cpu, "faithful": bool(summary.get("faithful")),
            "startup_s": life.get("startup_s"), "teardown_s": life.get("teardown_s"),
            "robots_ready_s": life.get("robots_ready_s"), "launch_s": life.get("launch_s"),
            "forked": life.get("forked")}


def median_of(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The median of each figure over the runs that finished (``faithful``: all of them were)."""
    done = [r for r in runs if r["ok"]]
    row: dict[str, Any] = {"runs": len(runs), "finished": len(done),
                           "faithful": bool(done) and all(r["faithful"] for r in done)}
    for key in ("wall_s", "cpu_s", "startup_s", "teardown_s", "robots_ready_s", "launch_s"):
        values = [r[key] for r in done if r.get(key) is not None]
        row[key] = statistics.median(values) if values else None
    return row


def _s(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f} s"


def _ratio(value: float | None, target: float) -> str:
    return "n/a" if value is None else f"{value:.2f} s ({value / target:.2f} x target {target:g} s)"


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its table; the exit code."""
    p = argparse.ArgumentParser(prog="python -m bench.startup", description=__doc__.splitlines()[0])
    p.add_argument("--out", help="write the figures as JSON here")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--scales", default="300,450,600,900", help="time scales of the 30-minute museum run")
    p.add_argument("--teams", default="8,64", help="team sizes of the start-up runs (8: the museum)")
    p.add_argument("--spawn", action="store_true", help="spawn every child instead of forking it")
    args = p.parse_args(argv)
    result: dict[str, Any] = {"launch": "spawn" if args.spawn else "fork", "whole_run": {}, "startup": {}}
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as tmp:
        folder = Path(tmp)
        for scale in (float(s) for s in args.scales.split(",") if s):
            runs = [one_run(["--strategy", "central", "--time-scale", f"{scale:g}"], folder, args.spawn)
                    for _ in range(args.repeats)]
            row = result["whole_run"][f"{scale:g}"] = median_of(runs)
            print(f"museum 30 min at {scale:g}x: whole command {_s(row['wall_s'])} ({_s(row['cpu_s'])} CPU), "
                  f"start-up {_s(row['startup_s'])}, teardown {_s(row['teardown_s'])}, faithful {row['faithful']} "
                  f"({row['finished']}/{row['runs']} finished)", flush=True)
        for team in (int(t) for t in args.teams.split(",") if t):
            if team == 8:
                run_args = ["--strategy", "central", "--duration", f"{GRID_RUN[0]:g}", "--time-scale",
                            f"{GRID_RUN[1]:g}"]
            else:
                run_args = ["--config", str(grid_config(team, folder)), "--strategy", "central", "--duration",
                            f"{GRID_RUN[0]:g}", "--time-scale", f"{GRID_RUN[1]:g}"]
            row = result["startup"][str(team + 2)] = median_of(
                [one_run(run_args, folder, args.spawn) for _ in range(args.repeats)])
            print(f"{team + 2} processes: start-up {_s(row['startup_s'])} (launcher started {_s(row['launch_s'])}, "
                  f"last robot ready {_s(row['robots_ready_s'])}), teardown {_s(row['teardown_s'])}, whole "
                  f"command {_s(row['cpu_s'])} CPU", flush=True)
    print(f"targets ({result['launch']}, median of {args.repeats}):")
    faithful = [(float(s), r) for s, r in result["whole_run"].items() if r["faithful"]]
    if faithful:
        scale, row = max(faithful)
        print(f"  whole trustpatrol run, 30-min museum at the highest faithful scale ({scale:g}x): "
              f"{_ratio(row['wall_s'], WHOLE_RUN_TARGET_S)}")
    else:
        print("  whole trustpatrol run: no scale of --scales was faithful")
    for processes, target in STARTUP_TARGETS_S.items():
        row = result["startup"].get(str(processes))
        if row is not None:
            print(f"  start-up, {processes} processes: {_ratio(row['startup_s'], target)}")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
