"""The Python API: build a scenario, run it, sweep it, read a run folder back.

    import trustpatrol as tp
    scenario = tp.Scenario.museum(duration_s=900)
    result = tp.run(scenario, strategy="central", seed=2)            # in-process, virtual time
    hurt = tp.run(scenario, faults=["r6:kill@600", "r3:partition@300+120"])  # as trustpatrol run --fault
    result.summary["running_max_mean_s"], result.visits["t"]
    rows = tp.experiment(scenario, strategies=["naive", "central"], trials=5)
    rows = tp.experiment(scenario, strategies=["naive", "central"], grid={"trust.eps": [0.05, 0.1]})
    again = tp.RunResult.load("runs/central")                         # any finished run folder

Everything else in the package is private by convention. Errors are the typed errors the CLI turns into
one-line messages: :class:`ConfigError` (scenario, overrides, graph files), :class:`ResultsSchemaError`
(a run folder of another results schema), :class:`LaunchError` (a multi-process run that failed).
"""

from __future__ import annotations

import csv
import json
import math
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from trustpatrol.common.model.config import ConfigError, Scenario
from trustpatrol.deploy import provenance
from trustpatrol.deploy.errors import LaunchError
from trustpatrol.deploy.provenance import ResultsSchemaError

__all__ = ["ConfigError", "LaunchError", "ResultsSchemaError", "RunResult", "Scenario", "experiment", "run"]

Driver = Literal["inprocess", "zenoh"]

#: Column types of the run folder's tables (everything else is text).
_TABLES: dict[str, dict[str, type]] = {
    "visits": {"t": float, "robot": str, "node": int, "refresh_s": float},
    "trust": {"t": float, "robot": str, "alpha": float, "beta": float, "tau": float, "gamma": float, "trusted": bool},
    "reassignments": {"t": float, "node": int, "from": str, "to": str, "reason": str},
    "transitions": {"t": float, "robot": str, "to_trusted": bool, "tau": float, "gamma": float},
    "team": {"t": float, "running_max_s": float},
}


def _column(values: list[str], kind: type) -> np.ndarray:
    if kind is bool:
        return np.array([v == "true" for v in values], dtype=bool)
    if kind is str:
        return np.array(values, dtype=str)
    return np.array([kind(v) for v in values], dtype=kind)


def _read_table(path: Path, kinds: dict[str, type]) -> dict[str, np.ndarray]:
    """A CSV table as column name -> numpy array (typed by ``kinds``); empty columns if the file is absent."""
    if not path.exists():
        return {name: _column([], kind) for name, kind in kinds.items()}
    with path.open(newline="") as handle:
        rows = list(csv.reader(handle))
    header, body = rows[0], rows[1:]
    return {name: _column([r[i] for r in body], kinds.get(name, str)) for i, name in enumerate(header)}


@dataclass
class RunResult:
    """One finished run: its summary, provenance and logs as plain Python and numpy.

    Attributes:
        path: the run folder (None for a run made without ``out``; its files are gone).
        summary: ``summary.json`` (see the README's "Reading the results").
        provenance: code, package versions, scenario and its hash, command line, host, results schema.
        visits: columns ``t, robot, node, refresh_s`` as the authority recorded every visit.
        trust: columns ``t, robot, alpha, beta, tau, gamma, trusted``.
        reassignments: columns ``t, node, from, to, reason``: every node move.
        transitions: columns ``t, robot, to_trusted, tau, gamma``.
        team: columns ``t, running_max_s``: M_k^R each patrol period.

    The graph-level idleness metrics are in ``summary["idleness"]``; :attr:`idleness` has the per-node ones.
    """

    path: Path | None
    summary: dict[str, Any]
    provenance: dict[str, Any]
    visits: dict[str, np.ndarray] = field(repr=False)
    trust: dict[str, np.ndarray] = field(repr=False)
    reassignments: dict[str, np.ndarray] = field(repr=False)
    transitions: dict[str, np.ndarray] = field(repr=False)
    team: dict[str, np.ndarray] = field(repr=False)

    @classmethod
    def load(cls, path: str | Path) -> RunResult:
        """Read a finished run folder.

        Raises:
            ResultsSchemaError: no provenance, another results schema, or no ``summary.json``.
        """
        folder = Path(path)
        record = provenance.read(folder)
        try:
            summary = json.loads((folder / "summary.json").read_text())
        except (OSError, ValueError) as err:
            raise ResultsSchemaError(f"{folder / 'summary.json'}: unreadable: {err}") from None
        tables = {name: _read_table(folder / f"{name}.csv", kinds) for name, kinds in _TABLES.items()}
        return cls(path=folder, summary=summary, provenance=record, **tables)

    @property
    def idleness(self) -> dict[str, np.ndarray]:
        """patrolling_sim's per-node idleness (``summary["idleness"]["per_vertex"]``) as columns ``node, avg_s,
        std_s, visits`` (NaN for a node visited less than twice; empty for a folder without the section)."""
        per_vertex = (self.summary.get("idleness") or {}).get("per_vertex", {})
        nodes = sorted(per_vertex, key=int)

        def column(key: str) -> np.ndarray:
            return np.array([math.nan if per_vertex[n][key] is None else per_vertex[n][key] for n in nodes],
                            dtype=float)

        return {"node": np.array([int(n) for n in nodes], dtype=int), "avg_s": column("avg"),
                "std_s": column("std"), "visits": np.array([per_vertex[n]["visits"] for n in nodes], dtype=int)}

    @property
    def scenario(self) -> Scenario:
        """The scenario exactly as it was run."""
        import msgspec

        return msgspec.convert(self.provenance["scenario"], Scenario)

    def to_pandas(self, table: str = "visits") -> Any:
        """One table as a ``pandas.DataFrame`` (pandas is optional: ImportError if it is not installed)."""
        import pandas as pd  # optional dependency

        if table not in _TABLES:
            raise ValueError(f"table: {table!r} is not one of {', '.join(_TABLES)}")
        return pd.DataFrame(getattr(self, table))


def _with(scenario: Scenario | None, strategy: str | None, seed: int | None, overrides: dict[str, Any]) -> Scenario:
    base = scenario if scenario is not None else Scenario.museum()
    fields = dict(overrides)
    if strategy is not None:
        fields["strategy"] = strategy
    if seed is not None:
        fields["seed"] = seed
    return base.replace(**fields)


def _check_faults(scenario: Scenario, faults: Sequence[str], driver: Driver) -> list[str]:
    """``faults`` as a list, each spec checked against the team, the duration and the driver.

    Raises:
        ConfigError: a malformed spec, an unknown target, a time outside the run, or a fault ``driver`` cannot
            inject (the message names the spec).
    """
    from trustpatrol.common.model.faults import FaultError, parse_faults
    from trustpatrol.common.model.world import robot_ids

    if isinstance(faults, str):
        raise ConfigError(f"faults: give a list of specs, not the string {faults!r}")
    specs = list(faults)
    try:
        parse_faults(specs, robot_ids(scenario.robots.count), scenario.duration_s, driver=driver)
    except FaultError as err:
        raise ConfigError(f"faults: {err}") from None
    return specs


def _execute(scenario: Scenario, out: Path, driver: Driver, router: str | None, faults: list[str]) -> None:
    from trustpatrol.common.model.world import build_world
    from trustpatrol.deploy.launcher import execute_run

    build_world(scenario)  # a bad map fails before anything is written
    execute_run(scenario, out, driver=driver, router=router, echo=False, faults=faults)


def run(scenario: Scenario | None = None, *, strategy: str | None = None, seed: int | None = None,
        driver: Driver = "inprocess", out: str | Path | None = None, router: str | None = None,
        faults: Sequence[str] = (), **overrides: Any) -> RunResult:
    """Run one scenario and return its result.

    Args:
        scenario: what to run (default: the paper's museum, ``Scenario.museum()``).
        strategy: overrides the scenario's strategy (``trustpatrol.common.model.strategy.STRATEGY_NAMES``).
        seed: overrides the scenario's seed.
        driver: ``"inprocess"`` (one process, virtual time, deterministic) or ``"zenoh"`` (a router, the
            authority and one OS process per robot over Zenoh on a scaled wall clock).
        out: run folder to write (must not exist or be empty); None: a temporary folder, removed after loading.
        router: ``"zenoh"`` only: the endpoint of an existing router (default: start one).
        faults: faults to inject, the specs of ``trustpatrol run --fault`` (sim seconds): ``"r6:kill@600"`` (the
            robot dies and stays dead: its nodes fail over), ``"r6:restart@600"`` (it dies and rejoins at once),
            ``"r8:partition@1200+150"`` (cut off for 150 sim s) and, with ``driver="zenoh"`` only,
            ``"authority:restart@900"`` / ``"authority:partition@T+D"``. ``summary["faults"]`` records them.
        overrides: further scenario fields, validated like the TOML (see ``Scenario.replace``).

    Raises:
        ConfigError: an invalid override, map or fault spec. LaunchError: a multi-process run failed.
    """
    chosen = _with(scenario, strategy, seed, overrides)
    specs = _check_faults(chosen, faults, driver)
    if out is None:
        with tempfile.TemporaryDirectory(prefix="trustpatrol-") as tmp:
            _execute(chosen, Path(tmp) / "run", driver, router, specs)
            result = RunResult.load(Path(tmp) / "run")
        result.path = None
        return result
    folder = Path(out)
    if folder.exists() and any(folder.iterdir()):
        raise ConfigError(f"out: {folder}: folder exists and is not empty")
    _execute(chosen, folder, driver, router, specs)
    return RunResult.load(folder)


def experiment(scenario: Scenario | None = None, *, strategies: Sequence[str] | None = None, trials: int = 5,
               seed: int = 1, noise: Literal["off", "on", "both"] = "off", driver: Driver = "inprocess",
               jobs: int = 1, out: str | Path | None = None, twins: bool = False, figures: bool = False,
               grid: Mapping[str, Sequence[Any]] | None = None) -> list[dict[str, Any]]:
    """Run every strategy ``trials`` times (trial k uses seed + k - 1) and return one row per run.

    The same sweep as ``trustpatrol experiment`` (``results.csv``'s columns); ``out`` keeps its folder
    (results.csv, summary.md, one run folder per run, figures when ``figures``), None a temporary one.

    Args:
        grid: scenario fields to sweep, dotted as in the TOML -> their values, e.g. ``{"trust.eps": [0.05,
            0.1], "robots.count": [8, 16]}``: every cell of the product runs every strategy and trial; each
            row then has a key per field (summary.md: the statistics per cell).

    Raises:
        ConfigError: an unknown strategy, ``trials`` / ``jobs`` below 1, or a bad grid field or value
            (checked before any run starts).
    """
    from trustpatrol.common.model.strategy import policy_for
    from trustpatrol.experiments.grid import make_grid
    from trustpatrol.experiments.runner import DEFAULT_STRATEGIES, run_experiment

    names = list(strategies) if strategies is not None else list(DEFAULT_STRATEGIES)
    try:
        for name in names:
            policy_for(name)
    except ValueError as err:
        raise ConfigError(f"strategies: {err}") from None
    if trials < 1 or jobs < 1:
        raise ConfigError("trials and jobs must be at least 1")
    modes = {"off": (False,), "on": (True,), "both": (False, True)}[noise]
    base = scenario if scenario is not None else Scenario.museum()
    cells = make_grid(base, grid, source="grid")

    def sweep(folder: Path) -> list[dict[str, Any]]:
        result = run_experiment(base, folder, strategies=names, trials=trials, seed=seed, noise_modes=modes,
                                driver=driver, jobs=jobs, twins=twins and driver != "inprocess", figures=figures,
                                grid=cells)
        return result["rows"]

    if out is None:
        with tempfile.TemporaryDirectory(prefix="trustpatrol-exp-") as tmp:
            return sweep(Path(tmp))
    return sweep(Path(out))
