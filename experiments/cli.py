"""The ``trustpatrol experiment`` and ``trustpatrol plot`` sub-commands (registered by ``trustpatrol/cli.py``).

The command line imports this module, never the other way: user errors are the run layer's
:class:`~trustpatrol.deploy.errors.CliError`.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from trustpatrol.deploy.errors import CliError

log = logging.getLogger(__name__)

__all__ = ["add_commands", "cmd_experiment", "cmd_plot"]


def _strategies(text: str) -> list[str]:
    from trustpatrol.common.model.strategy import POLICIES, STRATEGY_NAMES

    names = [s.strip() for s in text.replace(" ", ",").split(",") if s.strip()]
    bad = [s for s in names if s not in POLICIES]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown strategy {bad[0] if bad else text!r} "
                                         f"(choose from {', '.join(STRATEGY_NAMES)})")
    return list(dict.fromkeys(names))


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Add ``experiment`` and ``plot`` to the ``trustpatrol`` sub-command parser."""
    from trustpatrol.common.model.strategy import STRATEGY_NAMES as DEFAULT_STRATEGIES  # the runner's default
    from trustpatrol.deploy.launcher import DRIVERS

    exp = sub.add_parser("experiment", help="the paper's Section V-VI: every strategy x trials, results.csv, "
                                            "summary.md and figures")
    exp.add_argument("--trials", type=int, default=5, help="runs per strategy (default 5, as the paper)")
    exp.add_argument("--strategies", type=_strategies, default=list(DEFAULT_STRATEGIES),
                     help=f"comma-separated (default {','.join(DEFAULT_STRATEGIES)})")
    exp.add_argument("--duration", type=float, help="sim seconds per run (default: the scenario's, 1800)")
    from trustpatrol.deploy.autoscale import time_scale_arg

    exp.add_argument("--time-scale", type=time_scale_arg,
                     help="sim seconds per wall second of real-process runs, or 'auto' (probe runs pick the "
                          "highest this machine keeps, deploy/autoscale.py)")
    exp.add_argument("--seed", type=int, default=1, help="experiment seed; trial k uses seed + k - 1")
    exp.add_argument("--out", default="runs/experiment", help="experiment folder (default runs/experiment)")
    exp.add_argument("--jobs", type=int, default=1, help="runs at the same time (default 1)")
    exp.add_argument("--driver", choices=DRIVERS, default="zenoh",
                     help="zenoh: real processes (default); inprocess: virtual time")
    exp.add_argument("--noise", nargs="?", const="both", default="off", choices=("off", "on", "both"),
                     help="transient slowdowns of every robot: --noise alone runs every strategy with and "
                          "without them (both), 'on' only with")
    exp.add_argument("--config", help="scenario TOML (default: the shipped museum.toml)")
    exp.add_argument("--grid", action="append", default=[], metavar="FIELD=V1,V2,...",
                     help="sweep a scenario field (TOML path and values, e.g. trust.eps=0.05,0.1,0.2); repeat "
                          "it for more fields: every cell of their product runs every strategy and trial")
    exp.add_argument("--retry-unfaithful", type=int, nargs="?", const=2, default=0, metavar="N",
                     help="re-run a real-process run that was not faithful to its time scale, up to N times "
                          "(default N 2); results.csv's reruns column counts them")
    exp.add_argument("--no-twins", action="store_true",
                     help="do not repeat real-process runs in-process (the timing-noise estimate)")
    exp.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    exp.add_argument("--force", action="store_true", help="write into a non-empty --out folder")
    exp.set_defaults(func=cmd_experiment)

    plot = sub.add_parser("plot", help="redraw the figures of a finished run or experiment folder")
    plot.add_argument("folder", help="experiment folder (results.csv) or run folder (summary.json)")
    plot.set_defaults(func=cmd_plot)


def cmd_experiment(args: argparse.Namespace) -> int:
    """``trustpatrol experiment``: the sweep into ``--out``; exit code 1 when a run failed."""
    from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
    from trustpatrol.experiments.grid import make_grid, parse_grid_arg
    from trustpatrol.experiments.runner import run_experiment

    out = Path(args.out)
    if out.exists() and any(out.iterdir()) and not args.force:
        raise CliError(f"--out {out}: folder exists and is not empty (--force to write into it)")
    if args.trials < 1 or args.jobs < 1:
        raise CliError("--trials and --jobs must be at least 1")
    if args.retry_unfaithful < 0:
        raise CliError(f"--retry-unfaithful: expected a count >= 0, got {args.retry_unfaithful}")
    base = load_scenario(args.config or default_scenario_path())
    updates: dict[str, object] = {}
    if args.duration is not None:
        updates["duration_s"] = args.duration
    if args.time_scale is not None and args.time_scale != "auto":
        updates["time_scale"] = args.time_scale
    if updates:
        base = override(base, updates, source="command line")
    if args.time_scale == "auto" and args.driver == "zenoh":
        from trustpatrol.deploy.autoscale import calibrate

        calibration = calibrate(base)  # with --jobs > 1 the runs share the machine: each gets a share of it
        scale = calibration.time_scale / args.jobs
        print(f"experiment: --time-scale auto: {calibration.describe()}; {scale:g}x for {args.jobs} at a time",
              file=sys.stderr)
        updates["time_scale"] = scale
        base = override(base, updates, source="command line")
    pairs = [parse_grid_arg(text) for text in args.grid]
    fields = [field for field, _ in pairs]
    if len(set(fields)) < len(fields):
        raise CliError(f"--grid {next(f for f in fields if fields.count(f) > 1)}: given twice")
    grid = make_grid(base, dict(pairs))
    cells = len(grid.cells()) if grid.fields else 1
    modes = {"off": (False,), "on": (True,), "both": (False, True)}[args.noise]
    total = cells * len(args.strategies) * args.trials * len(modes)
    print(f"experiment: {total} runs ({f'{cells} grid cells x ' if grid.fields else ''}"
          f"{', '.join(args.strategies)} x {args.trials} trials"
          f"{' x noise off/on' if len(modes) == 2 else ''}), {base.duration_s:g} sim s each, "
          f"{args.driver} driver, {args.jobs} at a time -> {out}/", file=sys.stderr)
    result = run_experiment(
        base, out, strategies=args.strategies, trials=args.trials, seed=args.seed, noise_modes=modes,
        driver=args.driver, jobs=args.jobs, twins=not args.no_twins, figures=not args.no_figures, grid=grid,
        retry_unfaithful=args.retry_unfaithful,
    )
    print(result["summary_md"])
    print(f"results in {out}/ (results.csv, summary.md, figures/); {result['wall_s']:.0f} wall s")
    failed = [r for r in result["rows"] if r.get("error")]
    return 1 if failed else 0


def cmd_plot(args: argparse.Namespace) -> int:
    """``trustpatrol plot``: redraw the figures of a folder and print their paths."""
    from trustpatrol.experiments.figures import plot_path

    try:
        paths = plot_path(Path(args.folder))
    except FileNotFoundError as err:
        raise CliError(str(err)) from err
    for path in paths:
        print(path)
    return 0
