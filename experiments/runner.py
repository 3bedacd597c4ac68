"""The experiment sweep: grid cells x strategies x trials (x noise), one run folder each, results.csv and summary.md.

Layout of an experiment folder::

    results.csv                    one row per run (experiments/rows.py: COLUMNS)
    twins.csv                      the in-process twin of every real-process run (same scenario and seed)
    summary.md                     table, claims, noise comparison, timing noise
    experiment.json                the command's parameters
    figures/*.png                  experiments/figures.py
    <strategy>[-noise]/trial<k>/   the run folder (summary.json, visits.csv, trust.csv, robots/, ...)
    twins/<strategy>[-noise]/trial<k>/
    cell<c>/<strategy>[-noise]/trial<k>/   with a grid: the runs of cell c (experiment.json: ``cells``)

A grid (``experiments/grid.py``) sweeps scenario fields: every cell of its cartesian product runs every
strategy and trial; results.csv has a column per grid field and summary.md the statistics per cell.

A real-process run that did not keep its time scale (``faithful: false`` in its summary) is marked: its
``faithful`` cell in results.csv, a note in summary.md, and the progress line after it (the launcher's
own warning is switched off here, it would tear the progress bar). With ``retry_unfaithful`` = n such a
run is run again, up to n times, into ``<folder>-rerun<k>``, until one is faithful; the row is the last
run's and its ``reruns`` cell says how many re-runs it took.

Seeds: trial k (1-based) of every strategy uses ``seed + k - 1`` (``common/model/scenarios/museum.toml``: run i of
a sweep uses seed + i), so the strategies of one trial share their random draws (paired comparisons), and
the noisy runs of a trial share them too. Runs go through ``deploy.launcher.execute_run``; with
``jobs > 1`` a process pool runs that many at once (each real-process run starts its own router on a free
port).

Strategies are named here (analysis code compares them) but every name is checked against the policy
table (``common/model/strategy.py``); the default sweep is every strategy of that table.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, TextIO

import msgspec

from trustpatrol.common.model.config import Scenario, override
from trustpatrol.common.model.strategy import STRATEGY_NAMES, policy_for
from trustpatrol.experiments import stats
from trustpatrol.experiments.grid import Grid
from trustpatrol.experiments.rows import COLUMNS, row_from_summary, write_rows

log = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_STRATEGIES", "NOISE", "RunSpec", "Progress", "run_seed", "plan_runs",
    "execute_spec", "run_experiment",
]

#: The default sweep: every strategy of the policy table (the paper's, then the baselines).
DEFAULT_STRATEGIES = STRATEGY_NAMES
#: The ``--noise`` slowdowns (choice): every robot, 4 per sim hour on average, each 120 s at 30 % speed, i.e.
#: a localization failure that nearly stops a robot for about two room loops (the paper's robots 4 and 6).
NOISE = {"robots.slowdown_rate_per_h": 4.0, "robots.slowdown_factor": 0.3, "robots.slowdown_duration_s": 120.0}


@dataclass(frozen=True)
class RunSpec:
    """One run of the sweep."""

    strategy: str
    noise: bool
    trial: int
    seed: int
    cell: int = 0  # 1-based index of the grid cell; 0 without a grid

    @property
    def group(self) -> str:
        return f"{self.strategy}-noise" if self.noise else self.strategy

    @property
    def folder(self) -> str:
        inner = f"{self.group}/trial{self.trial}"
        return f"cell{self.cell}/{inner}" if self.cell else inner


def run_seed(experiment_seed: int, trial: int) -> int:
    """The seed of trial ``trial`` (1-based): ``experiment_seed + trial - 1``."""
    return experiment_seed + trial - 1


def plan_runs(strategies: Sequence[str], trials: int, seed: int, noise_modes: Sequence[bool] = (False,),
              cells: int = 0) -> list[RunSpec]:
    """Every run, trial by trial (so a partial sweep has every strategy of its first trials), cell by cell.

    Args:
        cells: the number of grid cells (0: no grid).

    Raises:
        ValueError: a name in ``strategies`` is not in the policy table.
    """
    for name in strategies:
        policy_for(name)
    return [RunSpec(s, noisy, k, run_seed(seed, k), c)
            for c in (range(1, cells + 1) if cells else (0,))
            for k in range(1, trials + 1) for noisy in noise_modes for s in strategies]


def scenario_for(base: Scenario, spec: RunSpec, noise: dict[str, float] | None = None,
                 cell: Mapping[str, Any] | None = None) -> Scenario:
    """The base scenario with the run's slowdowns (when noisy), grid cell, strategy and seed, in that order."""
    updates: dict[str, Any] = dict(noise or NOISE) if spec.noise else {}
    updates.update(cell or {})
    updates.update(strategy=spec.strategy, seed=spec.seed)
    return override(base, updates, source="experiment")


def _keep_scenario(folder: Path, scenario: Scenario) -> None:
    """Write ``scenario.json`` into a run folder that lacks it (the in-process driver does not write one)."""
    if not (folder / "scenario.json").exists():
        from trustpatrol.common.runtime.run_files import write_run_scenario

        write_run_scenario(folder / "scenario.json", scenario)


def execute_spec(job: dict[str, Any]) -> dict[str, Any]:
    """Run one spec (in a pool worker or inline) and return ``{"row": ..., "twin": ..., "warning": ...}``.

    ``twin``: the in-process twin's row or None; ``warning``: the one line of a run that was not faithful
    to its time scale, else None.

    ``job`` is plain data (picklable): ``spec`` (RunSpec fields), ``scenario`` (JSON bytes of the run's
    scenario), ``out`` (experiment folder), ``driver``, ``twin`` (also run the in-process twin), ``cell``
    (grid field -> value, copied into the rows), ``retry_unfaithful`` (re-runs of an unfaithful run).
    """
    from trustpatrol.deploy.launcher import execute_run
    from trustpatrol.deploy.summary import faithful_warning

    if not log.isEnabledFor(logging.DEBUG):  # the cores' INFO lines would tear the progress bar apart
        for name in ("agents", "authority", "common", "deploy"):
            logging.getLogger(f"trustpatrol.{name}").setLevel(logging.WARNING)
    spec = RunSpec(**job["spec"])
    scenario = msgspec.json.decode(job["scenario"], type=Scenario)
    out = Path(job["out"])
    result: dict[str, Any] = {"spec": job["spec"], "row": None, "twin": None, "warning": None}
    error = ""
    for attempt in (1, 2):  # a real-process run that could not start (a port race, say) is tried once more
        folder = out / spec.folder
        if attempt == 2:
            folder = out / f"{spec.folder}-retry"
        try:
            summary = execute_run(scenario, folder, driver=job["driver"], router=None, echo=False, warn=False)
            reruns = 0
            while summary.get("faithful") is False and reruns < job.get("retry_unfaithful", 0):
                reruns += 1
                log.info("run %s not faithful (%s): re-run %d", spec.folder, summary.get("faithful_reason"), reruns)
                folder = out / f"{spec.folder}-rerun{reruns}"
                summary = execute_run(scenario, folder, driver=job["driver"], router=None, echo=False, warn=False)
            result["warning"] = faithful_warning(summary)
            _keep_scenario(folder, scenario)
            result["row"] = {**row_from_summary(summary, noise=spec.noise, trial=spec.trial,
                                                folder=str(folder.relative_to(out)),
                                                onset_s=scenario.robots.poor_onset_s), **job["cell"],
                             "reruns": reruns}
            break
        except Exception as err:  # noqa: BLE001 - recorded in the row, the sweep goes on
            error = f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
            log.warning("run %s attempt %d failed: %s", spec.folder, attempt, error)
    if result["row"] is None:
        row = {c: None for c in COLUMNS}
        row.update(strategy=spec.strategy, noise=spec.noise, trial=spec.trial, seed=spec.seed,
                   driver=job["driver"], folder=spec.folder, error=error, **job["cell"])
        result["row"] = row
    if job["twin"] and job["driver"] != "inprocess":
        folder = out / "twins" / spec.folder
        summary = execute_run(scenario, folder, driver="inprocess")
        _keep_scenario(folder, scenario)
        result["twin"] = {**row_from_summary(summary, noise=spec.noise, trial=spec.trial,
                                             folder=str(folder.relative_to(out)),
                                             onset_s=scenario.robots.poor_onset_s), **job["cell"]}
    return result


def _clock(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


class Progress:
    """A plain-text progress bar on a stream: runs done/total, elapsed, estimated remaining."""

    def __init__(self, total: int, stream: TextIO | None = None, width: int = 24,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.total, self.width, self.clock = total, width, clock
        self.stream = stream if stream is not None else sys.stderr
        self.started = clock()
        self.done = 0
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def line(self, note: str = "") -> str:
        """The bar as text (no line ending)."""
        elapsed = self.clock() - self.started
        filled = int(self.width * self.done / self.total) if self.total else self.width
        remaining = elapsed / self.done * (self.total - self.done) if self.done else None
        eta = _clock(remaining) if remaining is not None else "?"
        text = (f"[{'#' * filled}{'.' * (self.width - filled)}] {self.done}/{self.total} runs  "
                f"elapsed {_clock(elapsed)}  remaining ~{eta}")
        return f"{text}  {note}" if note else text

    def step(self, note: str = "") -> None:
        """One more run done."""
        self.done += 1
        self.show(note)

    def show(self, note: str = "") -> None:
        text = self.line(note)
        if self._tty:
            end = "\n" if self.done >= self.total else ""
            self.stream.write(f"\r\x1b[2K{text}{end}")
        else:
            self.stream.write(text + "\n")
        self.stream.flush()


def run_experiment(
    base: Scenario,
    out: Path,
    *,
    strategies: Sequence[str] = DEFAULT_STRATEGIES,
    trials: int = 5,
    seed: int = 1,
    noise_modes: Sequence[bool] = (False,),
    driver: str = "zenoh",
    jobs: int = 1,
    twins: bool = True,
    noise: dict[str, float] | None = None,
    figures: bool = True,
    progress: TextIO | None = None,
    grid: Grid | None = None,
    retry_unfaithful: int = 0,
) -> dict[str, Any]:
    """Run the sweep into ``out`` and write results.csv, twins.csv, summary.md and the figures.

    Args:
        grid: the validated grid (``experiments.grid.make_grid``); None: the base scenario only.
        retry_unfaithful: re-run a real-process run that reports ``faithful: false`` up to this many times.

    Returns:
        ``{"rows": [...], "twins": [...], "wall_s": float, "summary_md": str}``; with a grid every row also
        has a key per grid field.

    Raises:
        ConfigError: a run's scenario is invalid (checked for every run before the first starts).
    """
    grid = grid or Grid()
    cells = grid.cells() if grid.fields else []
    specs = plan_runs(strategies, trials, seed, noise_modes, len(cells))
    # every run's scenario, validated before anything is written or run
    jobs_data = [{"spec": asdict(s), "out": str(out), "driver": driver, "twin": twins,
                  "retry_unfaithful": retry_unfaithful,
                  "cell": cells[s.cell - 1] if s.cell else {},
                  "scenario": msgspec.json.encode(scenario_for(base, s, noise, cells[s.cell - 1] if s.cell else None))}
                 for s in specs]
    out.mkdir(parents=True, exist_ok=True)
    params = {"strategies": list(strategies), "trials": trials, "seed": seed, "driver": driver, "jobs": jobs,
              "duration_s": base.duration_s, "time_scale": base.time_scale,
              "noise": [bool(n) for n in noise_modes], "noise_settings": noise or NOISE, "twins": twins,
              "grid": {f: list(v) for f, v in zip(grid.fields, grid.values)},
              "cells": {f"cell{i}": cell for i, cell in enumerate(cells, 1)}}
    (out / "experiment.json").write_text(json.dumps({**params, "scenario": msgspec.to_builtins(base)}, indent=2))
    bar = Progress(len(specs), progress)
    bar.show("starting")
    started = time.monotonic()
    results: list[dict[str, Any]] = []

    def note(res: dict[str, Any]) -> str:
        row = res["row"]
        state = f"FAILED ({row['error']})" if row.get("error") else f"M^R {row['running_max_mean_s']:.1f} s"
        if res.get("warning"):
            state += f", {res['warning']}"
        return f"last: {RunSpec(**res['spec']).folder} {state}"

    if jobs <= 1:
        for job in jobs_data:
            res = execute_spec(job)
            results.append(res)
            bar.step(note(res))
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            pending: set[Future[dict[str, Any]]] = {pool.submit(execute_spec, job) for job in jobs_data}
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    res = fut.result()
                    results.append(res)
                    bar.step(note(res))
    wall = time.monotonic() - started
    order = {RunSpec(**j["spec"]): i for i, j in enumerate(jobs_data)}
    results.sort(key=lambda r: order[RunSpec(**r["spec"])])
    rows = [r["row"] for r in results]
    twin_rows = [r["twin"] for r in results if r["twin"] is not None]
    write_rows(out / "results.csv", rows, grid.fields)
    if twin_rows:
        write_rows(out / "twins.csv", twin_rows, grid.fields)
    meta = {"trials": trials, "seeds": f"{seed}..{run_seed(seed, trials)}", "duration": f"{base.duration_s:g} sim s",
            "driver": driver, "time scale": f"{base.time_scale:g}x" if driver != "inprocess" else "virtual",
            "jobs": jobs, "wall time": f"{wall:.0f} s"}
    if any(noise_modes):
        meta["noise"] = ", ".join(f"{k.split('.')[-1]} {v:g}" for k, v in (noise or NOISE).items())
    if grid.fields:
        meta["grid"] = f"{len(cells)} cells of " + " x ".join(f"{f} ({len(v)})" for f, v in zip(grid.fields, grid.values))
    md = stats.render_summary(rows, twin_rows, meta, grid.fields)
    (out / "summary.md").write_text(md)
    if figures:
        from trustpatrol.experiments.figures import plot_experiment

        try:
            plot_experiment(out)
        except Exception as err:  # noqa: BLE001 - the numbers are written; a figure problem must not lose them
            log.error("figures failed: %s", err)
    return {"rows": rows, "twins": twin_rows, "wall_s": wall, "summary_md": md}
