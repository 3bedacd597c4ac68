"""The speed and scale benchmark: both drivers on the museum and on grids of rooms (16 to 1,000 robots).

    python -m bench.benchmark [--out bench.json] [--full] [--teams 8,16,32,64] [--repeats N]
                              [--large-teams 256,512,1000] [--large-duration 3600] ...

The large teams run in-process only, for one sim hour each; the in-process growth slope is fitted over
every in-process team (8 to 1,000), and the issue's targets are printed beside the figures.

Per map and driver (central strategy, the paper's poor performer r3, seed 1), the median over the runs of:
sim seconds per wall second, the wall time of a 30-minute run (measured start-up + 1800 s / speed),
peak memory (VmHWM) per process and in total, messages per second through the authority, the trust-query
round trip p50/p99, the authority's CPU share (percent of one core), and whether the run kept up
(nothing given up, every visit recorded, and the same decisions as the in-process reference). Then the
fitted growth of cost with team size (log-log slope: 1 = linear), and the museum's time-scale sweep: the
highest time scale whose run still matches the in-process reference (deploy/crosscheck.py).

In-process runs happen in a fresh interpreter each (``--one``), so that their VmHWM is their own. The
multi-process runs (``bench/processes.py``) are sampled from /proc (VmHWM, utime + stime) every
``SAMPLE_S`` wall seconds while they run, and a query client sends trust queries to the running authority
through the router.
Defaults finish in a few minutes on a 2-core machine; ``--full`` runs every map for 1800 sim s, 3 times.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.measuring import decisions, hwm_kb, percentile, scenario_for
from bench.processes import run_processes
from trustpatrol import _native
from trustpatrol.common.runtime.blas_threads import one_blas_thread

#: Default time scale and sim duration of the multi-process run per team size.
PROCESS_PLAN = {8: (300.0, 1800.0), 16: (100.0, 600.0), 32: (50.0, 400.0), 64: (20.0, 300.0)}
#: Beyond 450x: a central museum run kept 600-645x with the event-time windows (load 3; 450x was the old cap,
#: so the sweep could not say where the limit was). ``bench.load_experiment --sweep`` brackets it to 10 %.
SWEEP_SCALES = (300.0, 450.0, 600.0, 800.0, 1000.0, 1200.0)


# ---------------------------------------------------------------------------------------------- in-process
def one_inprocess(team: int, duration: float, strategy: str, folder: Path) -> dict[str, Any]:
    """One in-process run in this interpreter (called with ``--one``): its figures."""
    from trustpatrol.common.wire.messages import TrustQuery
    from trustpatrol.deploy.inprocess import InProcessRun

    scenario = scenario_for(team, duration, 1.0, folder, strategy)
    started = time.perf_counter()
    run = InProcessRun(scenario)
    setup = time.perf_counter() - started
    cpu = time.process_time()
    run.run()
    cpu = time.process_time() - cpu
    to_authority = run.counters["to_authority"]
    rtts = []
    for i in range(200):
        q = TrustQuery(sender="bench", seq=i, t=run.now, subjects=[])
        t0 = time.perf_counter()
        run.authority.on_ask("trust", q, run.now)
        rtts.append(time.perf_counter() - t0)
    written = time.process_time()
    summary = run.write(folder / f"ip-{team}-{os.getpid()}")
    written = time.process_time() - written
    return {"sim_per_wall": duration / run.wall_s, "sim_per_cpu": duration / cpu, "run_wall_s": run.wall_s,
            "setup_s": setup, "write_ms": written * 1e3,
            "wall_30min_s": setup + 1800.0 / (duration / run.wall_s),
            "peak_mb_total": hwm_kb(os.getpid()) / 1024.0, "peak_mb_per_process": hwm_kb(os.getpid()) / 1024.0,
            "authority_msgs_per_s": to_authority / run.wall_s,
            "query_rtt_p50_ms": percentile(rtts, 50) * 1e3, "query_rtt_p99_ms": percentile(rtts, 99) * 1e3,
            "authority_cpu_pct": math.nan, "given_up": summary["messages"].get("given_up", 0), "match": True,
            "events": run.counters["delivered"], "summary": decisions(summary)}


def run_inprocess(team: int, duration: float, strategy: str, folder: Path) -> dict[str, Any]:
    out = subprocess.run([sys.executable, "-m", "bench.benchmark", "--one", str(team), "--duration", str(duration),
                          "--strategy", strategy, "--work", str(folder)],
                         capture_output=True, text=True, check=True, cwd=Path(__file__).resolve().parents[1])
    return json.loads(out.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------------------------------------- report
METRICS = (("sim_per_wall", "sim s/wall s", "{:.0f}"), ("sim_per_cpu", "sim s/CPU s", "{:.0f}"),
           ("wall_30min_s", "30-min wall s", "{:.1f}"), ("write_ms", "write CPU ms", "{:.0f}"),
           ("peak_mb_per_process", "peak MB/proc", "{:.0f}"), ("peak_mb_total", "peak MB total", "{:.0f}"),
           ("authority_msgs_per_s", "auth msg/s", "{:.0f}"), ("query_rtt_p50_ms", "query p50 ms", "{:.3f}"),
           ("query_rtt_p99_ms", "query p99 ms", "{:.3f}"), ("authority_cpu_pct", "auth CPU %", "{:.0f}"))


def median_row(runs: list[dict[str, Any]]) -> dict[str, Any]:
    row: dict[str, Any] = {"runs": len(runs), "all_match": all(r["match"] for r in runs),
                           "given_up": sum(r["given_up"] for r in runs)}
    for key in {k for r in runs for k, v in r.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}:
        values = [r[key] for r in runs if isinstance(r.get(key), (int, float)) and not math.isnan(r[key])]
        row[key] = statistics.median(values) if values else math.nan
    for key, _, _ in METRICS:
        row.setdefault(key, math.nan)
    row["problems"] = sorted({p for r in runs for p in r.get("problems", [])})
    return row


def slope(points: list[tuple[float, float]]) -> float:
    """Least-squares slope of log(cost) against log(team size)."""
    pts = [(math.log(n), math.log(c)) for n, c in points if c > 0 and math.isfinite(c)]
    if len(pts) < 2:
        return math.nan
    mx = sum(x for x, _ in pts) / len(pts)
    my = sum(y for _, y in pts) / len(pts)
    den = sum((x - mx) ** 2 for x, _ in pts)
    return sum((x - mx) * (y - my) for x, y in pts) / den if den else math.nan


def table(rows: list[dict[str, Any]]) -> list[str]:
    head = ["map", "driver", "runs"] + [label for _, label, _ in METRICS] + ["ok"]
    lines = [" | ".join(head)]
    for r in rows:
        cells = [r["map"], r["driver"], str(r["runs"])]
        cells += [fmt.format(r.get(k, math.nan)) if isinstance(r.get(k), (int, float)) else "-" for k, _, fmt in METRICS]
        cells.append("yes" if r["all_match"] and not r["given_up"] else "NO")
        lines.append(" | ".join(cells))
    return lines


def large_team_targets(rows: list[dict[str, Any]], growth: dict[str, float]) -> list[str]:
    """The in-process targets of issue 14 beside the measured figures (the largest team's row)."""
    mine = [r for r in rows if r["driver"] == "inprocess"]
    if not mine:
        return []
    big = max(mine, key=lambda r: r["team"])
    hour = 3600.0 / big["sim_per_wall"] + big.get("setup_s", 0.0)
    slope_value = growth.get("wall_per_sim_s", math.nan)
    return [f"in-process {big['team']} robots: 1 sim hour in {hour:.1f} wall s including set-up (target <= 60), "
            f"peak {big['peak_mb_total']:.0f} MB (target < 2048), {big['sim_per_wall']:.0f} sim s per wall s",
            f"in-process wall per sim s from {min(r['team'] for r in mine)} to {big['team']} robots: log-log slope "
            f"{slope_value:.2f} (target <= 1.1)"]


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m bench.benchmark", description=__doc__.split("\n")[0])
    p.add_argument("--out", default="bench.json", help="JSON results file (default bench.json)")
    p.add_argument("--teams", default="8,16,32,64", help="team sizes: 8 is the museum, others room grids")
    p.add_argument("--repeats", type=int, default=3, help="runs per in-process cell and museum process cell")
    p.add_argument("--repeats-large", type=int, default=1,
                   help="runs per multi-process grid cell and per large in-process team")
    p.add_argument("--large-teams", default="256,512,1000",
                   help="in-process only team sizes (room grids), run for --large-duration ('' skips)")
    p.add_argument("--large-duration", type=float, default=3600.0, help="sim seconds of a large in-process run")
    p.add_argument("--strategy", default="central")
    p.add_argument("--scales", default=",".join(f"{s:g}" for s in SWEEP_SCALES),
                   help="museum time scales to cross-check against the in-process reference ('' skips)")
    p.add_argument("--sweep-repeats", type=int, default=1)
    p.add_argument("--no-processes", action="store_true", help="in-process driver only")
    p.add_argument("--full", action="store_true", help="1800 sim s everywhere, 3 runs per cell")
    p.add_argument("--one", type=int, help=argparse.SUPPRESS)  # internal: one in-process run, JSON on stdout
    p.add_argument("--duration", type=float, default=1800.0, help=argparse.SUPPRESS)
    p.add_argument("--work", help=argparse.SUPPRESS)
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    one_blas_thread()  # as the trustpatrol command runs, for its child interpreters too
    args = parse_args(argv)
    if args.one is not None:
        print(json.dumps(one_inprocess(args.one, args.duration, args.strategy, Path(args.work))))
        return 0
    teams = [int(t) for t in args.teams.split(",") if t]
    if args.full:
        args.repeats = args.repeats_large = 3
    started = time.monotonic()
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="trustpatrol-bench-") as tmp:
        work = Path(tmp)
        references: dict[tuple[int, float], dict[str, Any]] = {}
        for team in teams:
            ip = [run_inprocess(team, 1800.0, args.strategy, work) for _ in range(args.repeats)]
            references[(team, 1800.0)] = ip[0]["summary"]
            rows.append({"map": "museum" if team == 8 else f"grid{team}", "team": team, "driver": "inprocess",
                         **median_row(ip)})
            print(" | ".join(table(rows[-1:])[1:]), flush=True)
        for team in [int(t) for t in args.large_teams.split(",") if t]:
            ip = [run_inprocess(team, args.large_duration, args.strategy, work) for _ in range(args.repeats_large)]
            rows.append({"map": f"grid{team}", "team": team, "driver": "inprocess",
                         "duration_s": args.large_duration, **median_row(ip)})
            print(" | ".join(table(rows[-1:])[1:]), flush=True)
        if not args.no_processes:
            for team in teams:
                scale, duration = PROCESS_PLAN.get(team, (20.0, 300.0))
                if args.full:
                    duration = 1800.0
                if (team, duration) not in references:
                    references[(team, duration)] = run_inprocess(team, duration, args.strategy, work)["summary"]
                n = args.repeats if team == 8 else args.repeats_large
                mp = [run_processes(team, duration, scale, args.strategy, work, references[(team, duration)])
                      for _ in range(n)]
                rows.append({"map": "museum" if team == 8 else f"grid{team}", "team": team,
                             "driver": f"processes@{scale:g}x", "duration_s": duration, **median_row(mp)})
                print(" | ".join(table(rows[-1:])[1:]), flush=True)
        sweep = []
        if args.scales and not args.no_processes:
            ref = references.get((8, 1800.0)) or run_inprocess(8, 1800.0, args.strategy, work)["summary"]
            for scale in [float(s) for s in args.scales.split(",") if s]:
                runs = [run_processes(8, 1800.0, scale, args.strategy, work, ref) for _ in range(args.sweep_repeats)]
                sweep.append({"time_scale": scale, "match": all(r["match"] for r in runs),
                              "wall_s": statistics.median(r["run_wall_s"] for r in runs),
                              "wall_30min_s": statistics.median(r.get("wall_30min_s", math.nan) for r in runs),
                              "problems": sorted({p for r in runs for p in r["problems"]})})
                print(f"sweep museum {scale:g}x: wall {sweep[-1]['wall_s']:.1f} s, "
                      f"{'matches' if sweep[-1]['match'] else 'DIFFERS: ' + '; '.join(sweep[-1]['problems'])}",
                      flush=True)
    growth = {}
    for driver in sorted({r["driver"].split("@")[0] for r in rows}):
        mine = [r for r in rows if r["driver"].startswith(driver)]
        growth[driver] = {
            "wall_per_sim_s": slope([(r["team"], 1.0 / r["sim_per_wall"]) for r in mine if driver == "inprocess"]),
            "cpu_s_per_sim_s": slope([(r["team"], r["cpu_s_total"] / r["duration_s"]) for r in mine
                                      if "cpu_s_total" in r]),
            "peak_mb_total": slope([(r["team"], r["peak_mb_total"]) for r in mine]),
            "authority_cpu_per_sim_s": slope([(r["team"], r["authority_cpu_pct"] / r["time_scale"]) for r in mine
                                              if "time_scale" in r]),
        }
    matching = [s["time_scale"] for s in sweep if s["match"]]
    highest = None
    for s in sweep:  # the highest scale below which every swept scale matched
        if not s["match"]:
            break
        highest = s["time_scale"]
    result = {"rows": rows, "growth_loglog_slope": growth, "sweep": sweep, "highest_matching_scale": highest,
              "matching_scales": matching, "bench_wall_s": time.monotonic() - started,
              "load_average": os.getloadavg(), "cpus": os.cpu_count(), "strategy": args.strategy,
              "build": _native.state()}
    Path(args.out).write_text(json.dumps(result, indent=2, default=str) + "\n")
    print()
    print("\n".join(table(rows)))
    print("growth with team size (log-log slope, 1 = linear): "
          + "; ".join(f"{d}: " + ", ".join(f"{k} {v:.2f}" for k, v in g.items() if math.isfinite(v))
                      for d, g in growth.items()))
    print("\n".join(large_team_targets(rows, growth.get("inprocess", {}))))
    if sweep:
        print(f"museum time-scale sweep: matching {matching}; highest matching scale (all below matched too): "
              f"{highest}")
    print(f"medians of {args.repeats} runs per in-process and museum cell, {args.repeats_large} per process grid "
          f"cell; {_native.state()} build; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; "
          f"wrote {args.out} "
          f"({time.monotonic() - started:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
