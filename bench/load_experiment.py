"""The load experiment of issue 11: are multi-process runs right under load, or do they say they are not?

    python -m bench.load_experiment [--repeats N] [--time-scale X] [--duration S] [--busy 2]
                                    [--sweep 100,200,300,450,600,800] [--sweep-busy N] [--auto] [--out DIR]

Part 1, per repetition: three 8-robot museum runs at the same time (central seed 21, local seed 22,
central seed 23 with ``--loss 0.3``), each a real multi-process run (``trustpatrol run``: router,
authority, one process per robot), beside ``--busy`` busy-loop processes. Each is compared with the
in-process reference of its scenario (no loss: the reference is what the run should have been): it
*matches* when ``deploy/crosscheck.py`` finds no difference: the same trust transitions and
reassignments in the same patrol periods (``floor(t / P)``), and ``running_max_mean_s`` within 1 % of
the reference's. The table gives per run: time scale, ``faithful``, the run's worst timer-lateness p99 and
delivery-lag p99 (sim s), periods closed by lateness, late data and late moves, and the match; then how many
matched and how many mismatched silently (``faithful: true`` but no match, the failure this experiment
looks for).

Part 2 (``--sweep``): one central museum run per scale, alone (beside ``--sweep-busy`` busy loops, none by
default: the idle figure), and the highest scale at
which the run was faithful and matched its reference. The listed scales are run in order up to the first
that fails; while none failed the sweep goes on, each scale :data:`GROWTH` times the last, and between the
highest kept and the lowest failed scale it bisects (geometric mean) until they are within
:data:`RESOLUTION` (10 %), at most :data:`MAX_SWEEP` runs, so the maximum is bracketed, not cut off at the
largest listed scale; the highest kept scale is run once more, and if that run fails the next lower one is
reported. ``--auto`` then asks ``--time-scale auto`` (``deploy/autoscale.py``) for the same run
and prints whether its pick is within 10 % of the sweep's.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from trustpatrol.common.model.config import Scenario
from trustpatrol.deploy.crosscheck import compare
from trustpatrol.deploy.inprocess import InProcessRun

RUNS = (("central", 21, 0.0), ("local", 22, 0.0), ("central", 23, 0.3))
#: The sweep's run, and how it goes on past the listed scales.
SWEEP_RUN = ("central", 21, 0.0)
GROWTH = 1.5
RESOLUTION = 1.1
MAX_SWEEP = 14
_BUSY = "while True: pass"


def reference(strategy: str, seed: int, duration: float) -> dict[str, Any]:
    """The in-process run of the scenario, as its summary."""
    scenario = Scenario.museum(strategy=strategy, seed=seed, duration_s=duration)
    with tempfile.TemporaryDirectory() as tmp:
        return InProcessRun(scenario).run().write(Path(tmp))


def launch(strategy: str, seed: int, loss: float, scale: float, duration: float, out: Path) -> subprocess.Popen:
    """Start one ``trustpatrol run`` (the zenoh driver) writing into ``out``."""
    cmd = [sys.executable, "-m", "trustpatrol.cli", "run", "--strategy", strategy, "--seed", str(seed),
           "--time-scale", str(scale), "--duration", str(duration), "--loss", str(loss), "--out", str(out), "--quiet"]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def row(name: str, scale: float, summary: dict[str, Any] | None, ref: dict[str, Any], error: str = "") -> dict:
    """One line of the table."""
    if summary is None:
        return {"run": name, "scale": scale, "faithful": None, "lag_p99_s": None, "by_lateness": None,
                "late_data": None, "late_moves": None, "match": False, "why": error}
    timing = (summary.get("timing") or {}).get("run") or {}
    why = compare(ref, summary)
    return {"run": name, "scale": scale, "faithful": summary.get("faithful"), "lag_p99_s": timing.get("lag_p99_s"),
            "lateness_p99_s": timing.get("lateness_p99_s"),
            "by_lateness": timing.get("windows_by_lateness"), "late_data": timing.get("late_data"),
            "late_moves": timing.get("late_moves"), "match": not why,
            "why": "; ".join(why) or (summary.get("faithful_reason") if summary.get("faithful") is False else "")}


@contextmanager
def busy_loops(count: int) -> Iterator[None]:
    """``count`` busy-loop processes (one core each) for the duration of the block."""
    loops = [subprocess.Popen([sys.executable, "-c", _BUSY]) for _ in range(count)]
    try:
        yield
    finally:
        for loop in loops:
            loop.kill()
            loop.wait()


def together(runs: tuple, scale: float, duration: float, busy: int, root: Path,
             refs: dict[tuple[str, int], dict[str, Any]]) -> list[dict]:
    """The runs at the same time beside ``busy`` busy loops; their rows."""
    with busy_loops(busy):
        procs = [(r, root / f"{r[0]}-s{r[1]}-loss{r[2]:g}", None) for r in runs]
        procs = [(r, out, launch(*r, scale, duration, out)) for r, out, _ in procs]
        rows = []
        for (strategy, seed, loss), out, proc in procs:
            _, err = proc.communicate(timeout=duration / scale * 10 + 120)
            name = f"{strategy} s{seed}" + (f" loss {loss:g}" if loss else "")
            path = out / "summary.json"
            summary = json.loads(path.read_text()) if path.exists() else None
            rows.append(row(name, scale, summary, refs[(strategy, seed)], (err or "").strip()[-200:]))
        return rows


def print_table(rows: list[dict]) -> None:
    print(f"{'run':<22} {'scale':>6} {'faithful':>8} {'late p99':>8} {'lag p99':>8} {'by late':>7} {'late d':>6} "
          f"{'late mv':>7} match")
    for r in rows:
        late, lag = (f"{r[k]:.2f}" if r[k] is not None else "-" for k in ("lateness_p99_s", "lag_p99_s"))
        print(f"{r['run']:<22} {r['scale']:>6g} {str(r['faithful']):>8} {late:>8} {lag:>8} {str(r['by_lateness']):>7} "
              f"{str(r['late_data']):>6} {str(r['late_moves']):>7} {'yes' if r['match'] else 'NO'}"
              + (f"  ({r['why']})" if r["why"] else ""))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.load_experiment", description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1, help="repetitions of the three runs at once (0: sweep only)")
    parser.add_argument("--time-scale", type=float, default=100.0)
    parser.add_argument("--duration", type=float, default=1800.0, help="sim seconds per run")
    parser.add_argument("--busy", type=int, default=2, help="busy-loop processes beside the runs")
    parser.add_argument("--sweep", default="", help="comma-separated scales for part 2 ('' to skip)")
    parser.add_argument("--sweep-busy", type=int, default=0, help="busy-loop processes beside the sweep's runs")
    parser.add_argument("--auto", action="store_true", help="after the sweep: what --time-scale auto picks")
    parser.add_argument("--out", type=Path, default=None, help="keep the run folders here")
    args = parser.parse_args(argv)
    root = args.out or Path(tempfile.mkdtemp(prefix="load_experiment_"))
    refs = {(s, seed): reference(s, seed, args.duration) for s, seed, _ in RUNS}
    rows: list[dict] = []
    for rep in range(args.repeats):
        started = time.monotonic()
        rows += together(RUNS, args.time_scale, args.duration, args.busy, root / f"rep{rep}", refs)
        print(f"repetition {rep + 1}/{args.repeats}: {time.monotonic() - started:.0f} wall s", file=sys.stderr)
    if rows:
        print_table(rows)
        silent = sum(1 for r in rows if r["faithful"] is True and not r["match"])
        print(f"matched {sum(r['match'] for r in rows)} of {len(rows)}; silent mismatches (faithful but no match): "
              f"{silent}")
    if args.sweep:
        highest = sweep(sorted(float(x) for x in args.sweep.split(",")), args.duration, root, refs,
                        busy=args.sweep_busy)
        if args.auto:
            compare_auto(highest, args.duration, root, busy=args.sweep_busy)
    return 0


def sweep(scales: list[float], duration: float, root: Path, refs: dict[tuple[str, int], dict[str, Any]],
          busy: int = 0) -> float:
    """Part 2 (module docstring): prints the table and the highest kept scale; returns it (0: none)."""
    rows: list[dict] = []

    def kept(scale: float) -> bool:
        rows.append(together((SWEEP_RUN,), scale, duration, busy, root / f"run{len(rows) + 1}-{scale:g}x", refs)[0])
        return bool(rows[-1]["faithful"] and rows[-1]["match"])

    good, bad = 0.0, float("inf")
    for scale in scales:
        if not kept(scale):
            bad = scale
            break
        good = scale
    while len(rows) < MAX_SWEEP and bad / max(good, 1e-9) > RESOLUTION and good:
        scale = good * GROWTH if bad == float("inf") else (good * bad) ** 0.5
        if kept(scale):
            good = scale
        else:
            bad = scale
    if good and not kept(good):  # a second run at the highest: near the limit a run passes by luck
        bad, good = good, max((r["scale"] for r in rows if r["faithful"] and r["match"] and r["scale"] < good),
                              default=0.0)
    print_table(sorted(rows, key=lambda r: r["scale"]))
    print(f"highest faithful and matching scale: {good:.0f}x (lowest that failed: {bad:.0f}x)" if good
          else "no scale was faithful and matched")
    return good


def compare_auto(highest: float, duration: float, root: Path, busy: int = 0) -> None:
    """What ``--time-scale auto`` picks for the sweep's run (beside ``busy`` busy loops), against the sweep's."""
    from trustpatrol.deploy.autoscale import calibrate

    strategy, seed, _ = SWEEP_RUN
    with busy_loops(busy):
        found = calibrate(Scenario.museum(strategy=strategy, seed=seed, duration_s=duration), work=root / "auto")
    near = highest > 0 and abs(found.time_scale - highest) <= 0.1 * highest
    print(f"--time-scale auto: {found.describe()}; {'within' if near else 'NOT within'} 10 % of {highest:.0f}x")


if __name__ == "__main__":
    sys.exit(main())
