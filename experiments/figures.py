"""The paper's figures from run folders and experiment folders (matplotlib, Agg backend, PNG files).

* Fig. 13 ``fig13_running_max.png``: the running max refresh M^R per strategy, bars with 1-sd error bars
  (runs with noise beside those without when both exist).
* Fig. 5 ``fig5_trust.png``: every robot's trust score (expected trust tau) over time, the 0.5 threshold.
* Fig. 8 / 12 ``fig8_refresh.png``: refresh of each visit over time for a good robot (the one that took the
  first reassigned node, else the first good robot) and the poor performer, their running max over the last
  k visits, the first reassignment and the expected max refresh of a good robot's partition.
* Fig. 6 / 9 ``fig6_assignments.png``: the task assignment on the map, before (initial partition) and after
  (the moment the most nodes were away from their original owner), nodes coloured by owner.
* Fig. 7 / 10 ``fig7_trajectories.png``: every robot's trajectory on the map.

``plot_run(folder)`` draws the four run figures into ``folder/figures``; ``plot_experiment(dir)`` draws
Fig. 13 and the run figures of the first trial of every acting strategy (its policy moves tasks or runs
local monitors: central, local, threshold; the first strategy of the rows when none of them ran) into
``dir/figures``, with the strategy in the file names; with a grid, Fig. 13 once per cell
(``fig13_running_max_cell<c>.png``, cells numbered as in summary.md) and the run figures of the first cell.
Nothing is run: only files are read.
"""

from __future__ import annotations

import csv
import json
import logging
from collections import defaultdict, deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override  # noqa: E402
from trustpatrol.common.model.partition import robot_sort_key  # noqa: E402
from trustpatrol.common.model.strategy import POLICIES  # noqa: E402
from trustpatrol.common.runtime.run_files import load_run_scenario  # noqa: E402
from trustpatrol.common.model.world import build_world  # noqa: E402
from trustpatrol.experiments import stats  # noqa: E402
from trustpatrol.experiments.grid import encode_value  # noqa: E402
from trustpatrol.experiments.rows import grid_fields_of, read_rows  # noqa: E402

log = logging.getLogger(__name__)

__all__ = ["RunData", "fig13", "fig_trust", "fig_refresh", "fig_assignments", "fig_trajectories",
           "plot_run", "plot_experiment", "plot_path"]

_COLORS = plt.get_cmap("tab10").colors


def _color(robot: str) -> tuple[float, float, float]:
    number = int(robot[1:]) if robot[1:].isdigit() else 0
    return _COLORS[(number - 1) % len(_COLORS)]


def _read_csv(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


class RunData:
    """The files of one finished run folder, read on demand."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self.summary: dict[str, Any] = json.loads((self.folder / "summary.json").read_text())
        if (self.folder / "scenario.json").exists():
            self.scenario = load_run_scenario(self.folder / "scenario.json")
        else:  # an in-process run folder written by `trustpatrol run --driver inprocess` has none
            log.warning("%s: no scenario.json, drawing with the shipped museum scenario", self.folder)
            updates = {"strategy": self.summary["strategy"], "duration_s": self.summary.get("duration_s") or 1800.0}
            self.scenario = override(load_scenario(default_scenario_path()), updates, source=str(self.folder))
        self.world = build_world(self.scenario)
        self.robots = sorted(self.summary["robots"], key=robot_sort_key)

    @property
    def strategy(self) -> str:
        return self.summary["strategy"]

    def poor(self) -> list[str]:
        return [r for r in self.robots if self.summary["robots"][r].get("poor_performer")]

    def trust(self) -> list[dict[str, str]]:
        return _read_csv(self.folder / "trust.csv")

    def visits(self) -> list[dict[str, str]]:
        return _read_csv(self.folder / "visits.csv")

    def poses(self, robot: str) -> list[dict[str, str]]:
        return _read_csv(self.folder / "robots" / f"{robot}_poses.csv")


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------------------- Fig. 13

def fig13(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """Bars of the running max refresh per strategy (mean, 1-sd error bars), noisy runs beside clean ones."""
    groups = stats.group_stats(rows)
    names = list(dict.fromkeys(g.strategy for g in groups))
    noisy = any(g.noise for g in groups)
    fig, ax = plt.subplots(figsize=(7, 4))
    width = 0.38 if noisy else 0.6
    for offset, flag, label, colour in ((-width / 2 if noisy else 0.0, False, "no noise", "#4c72b0"),
                                        (width / 2, True, "with slowdowns", "#dd8452")):
        if flag and not noisy:
            continue
        xs, ms, ss = [], [], []
        for i, name in enumerate(names):
            g = next((g for g in groups if g.strategy == name and g.noise == flag), None)
            if g is None:
                continue
            xs.append(i + offset)
            ms.append(g.running_max[0])
            ss.append(g.running_max[1] if g.running_max[1] == g.running_max[1] else 0.0)
        ax.bar(xs, ms, width, yerr=ss, capsize=4, color=colour, label=label if noisy else None)
    ax.set_xticks(range(len(names)), names)
    ax.set_ylabel("running max refresh $M_k^R$ (s)")
    ax.set_title("Running max refresh per strategy (error bars: 1 sd)")
    if noisy:
        ax.legend()
    fig.tight_layout()
    return _save(fig, path)


# ------------------------------------------------------------------------------------------- run figures

def fig_trust(run: RunData, path: Path) -> Path:
    """Fig. 5: expected trust tau of every robot over time, and the 0.5 threshold."""
    series: dict[str, list[tuple[float, float]]] = defaultdict(list)
    for row in run.trust():
        series[row["robot"]].append((float(row["t"]), float(row["tau"])))
    fig, ax = plt.subplots(figsize=(8, 4))
    poor = set(run.poor())
    for robot in run.robots:
        pts = sorted(series.get(robot, []))
        if not pts:
            continue
        ax.step([0.0] + [t for t, _ in pts], [0.5] + [v for _, v in pts], where="post", color=_color(robot),
                lw=2.2 if robot in poor else 1.2, label=f"{robot}{' (poor)' if robot in poor else ''}")
    theta = run.scenario.trust.theta_tau
    ax.axhline(theta, color="k", ls="--", lw=1, label=f"threshold {theta:g}")
    ax.set_ylim(0, 1)
    ax.set_xlabel("sim time (s)")
    ax.set_ylabel("trust score $\\tau$")
    ax.set_title(f"Trust of every robot ({run.strategy})")
    ax.legend(ncol=5, fontsize=7, loc="center right", bbox_to_anchor=(1.0, 0.3))
    fig.tight_layout()
    return _save(fig, path)


def _good_robot(run: RunData) -> str:
    poor = set(run.poor())
    for move in run.summary.get("reassignments", []):
        if move["to"] not in poor and move.get("reason") not in ("returned", "return"):
            return move["to"]
    return next((r for r in run.robots if r not in poor), run.robots[0])


def fig_refresh(run: RunData, path: Path) -> Path:
    """Fig. 8 / 12: refresh over time of a good robot and the poor performer, reassignment, expected max."""
    poor = run.poor()
    good = _good_robot(run)
    shown = [good, *poor[:1]]
    k = run.scenario.monitor.window_visits
    fig, ax = plt.subplots(figsize=(8, 4))
    visits = run.visits()
    for robot in shown:
        pts = [(float(v["t"]), float(v["refresh_s"])) for v in visits if v["robot"] == robot]
        if not pts:
            continue
        window: deque[float] = deque(maxlen=k)
        running = []
        for _, r in pts:
            window.append(r)
            running.append(max(window))
        label = f"{robot} ({'poor performer' if robot in poor else 'good performer'})"
        ax.plot([t for t, _ in pts], [r for _, r in pts], ".", ms=3, color=_color(robot), alpha=0.6)
        ax.plot([t for t, _ in pts], running, "-", color=_color(robot), label=f"{label}, max of last {k}")
    moves = [m for m in run.summary.get("reassignments", []) if m.get("reason") not in ("returned", "return")]
    if moves:
        ax.axvline(moves[0]["t"], color="grey", ls=":", label=f"first reassignment (t = {moves[0]['t']:.0f} s)")
    world = run.world
    expected = world.partition.expected_refresh(world.graph, {r: run.scenario.robots.speed for r in run.robots})
    ax.axhline(expected[good], color="k", ls="--", lw=1, label=f"expected max refresh {expected[good]:.0f} s")
    ax.set_xlabel("sim time (s)")
    ax.set_ylabel("refresh time (s)")
    ax.set_title(f"Refresh of a good and the poor performer ({run.strategy})")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def _draw_map(ax: Any, run: RunData, owners: dict[int, str] | None) -> None:
    graph = run.world.graph
    for node, members in graph.rooms().items():
        xs = [graph.position(v)[0] for v in members]
        ys = [graph.position(v)[1] for v in members]
        pad = 0.8
        ax.add_patch(Rectangle((min(xs) - pad, min(ys) - pad), max(xs) - min(xs) + 2 * pad,
                               max(ys) - min(ys) + 2 * pad, fill=False, ec="#999999", lw=1))
        ax.text(min(xs) - pad + 0.1, max(ys) + pad - 0.1, f"room {node}", fontsize=6, va="top", color="#777777")
    for u, v in graph.nx.edges():
        (x1, y1), (x2, y2) = graph.position(u), graph.position(v)
        ax.plot([x1, x2], [y1, y2], "-", color="#cccccc", lw=0.8, zorder=1)
    if owners is not None:
        for node in graph.nodes:
            x, y = graph.position(node)
            robot = owners.get(node, "")
            ax.scatter([x], [y], s=60, color=_color(robot) if robot else "k", zorder=3, edgecolors="k", lw=0.5)
            ax.text(x, y + 0.45, robot, fontsize=6, ha="center", zorder=4)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def _after_owners(run: RunData) -> tuple[dict[int, str], float | None]:
    owners = {v: r for r, info in run.summary["robots"].items() for v in info["original_nodes"]}
    original = dict(owners)
    best, best_t, best_moved = dict(owners), None, 0
    for move in sorted(run.summary.get("reassignments", []), key=lambda m: m["t"]):
        owners[int(move["node"])] = move["to"]
        moved = sum(1 for v, r in owners.items() if original.get(v) != r)
        if moved > best_moved:
            best, best_t, best_moved = dict(owners), move["t"], moved
    return best, best_t


def fig_assignments(run: RunData, path: Path) -> Path:
    """Fig. 6 / 9: the assignment before and after the reassignments, nodes coloured by owner."""
    before = {v: r for r, info in run.summary["robots"].items() for v in info["original_nodes"]}
    after, t = _after_owners(run)
    fig, axes = plt.subplots(2, 1, figsize=(8, 6))
    _draw_map(axes[0], run, before)
    axes[0].set_title("before: initial partition", fontsize=9)
    _draw_map(axes[1], run, after)
    axes[1].set_title("after: no reassignment" if t is None else f"after: t = {t:.0f} s", fontsize=9)
    fig.suptitle(f"Task assignments ({run.strategy})")
    fig.tight_layout()
    return _save(fig, path)


def fig_trajectories(run: RunData, path: Path) -> Path:
    """Fig. 7 / 10: every robot's trajectory on the map."""
    fig, ax = plt.subplots(figsize=(9, 3.8))
    _draw_map(ax, run, None)
    for robot in run.robots:
        poses = run.poses(robot)
        if poses:
            ax.plot([float(p["x"]) for p in poses], [float(p["y"]) for p in poses], "-", lw=0.7,
                    color=_color(robot), alpha=0.8, label=robot)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    ax.set_title(f"Trajectories ({run.strategy})")
    fig.tight_layout()
    return _save(fig, path)


def plot_run(folder: Path, outdir: Path | None = None, suffix: str = "") -> list[Path]:
    """The four run figures of one run folder (into ``folder/figures`` unless ``outdir``)."""
    run = RunData(folder)
    outdir = outdir or Path(folder) / "figures"
    return [
        fig_trust(run, outdir / f"fig5_trust{suffix}.png"),
        fig_refresh(run, outdir / f"fig8_refresh{suffix}.png"),
        fig_assignments(run, outdir / f"fig6_assignments{suffix}.png"),
        fig_trajectories(run, outdir / f"fig7_trajectories{suffix}.png"),
    ]


def plot_experiment(folder: Path) -> list[Path]:
    """Fig. 13 and the run figures of a representative run per acting strategy (see the module docstring)."""
    folder = Path(folder)
    rows = [r for r in read_rows(folder / "results.csv") if not r.get("error")]
    outdir = folder / "figures"
    grid = grid_fields_of(folder / "results.csv")
    if grid:  # a Fig. 13 per grid cell, the run figures of the first cell
        cells: dict[tuple[str, ...], list[dict[str, Any]]] = {}
        for r in read_rows(folder / "results.csv"):  # every row: cells numbered as in summary.md
            cells.setdefault(tuple(encode_value(r[f]) for f in grid), []).extend([] if r.get("error") else [r])
        paths = [fig13(cell_rows, outdir / f"fig13_running_max_cell{i}.png")
                 for i, cell_rows in enumerate(cells.values(), 1)]
        rows = next(iter(cells.values()), [])
    else:
        paths = [fig13(rows, outdir / "fig13_running_max.png")]
    acting = [name for name, p in POLICIES.items() if p.central_acts or p.local_monitor]
    wanted = [s for s in acting if any(r["strategy"] == s for r in rows)]
    if not wanted:
        wanted = list(dict.fromkeys(r["strategy"] for r in rows))[:1]
    for strategy in wanted:
        candidates = sorted((r for r in rows if r["strategy"] == strategy),
                            key=lambda r: (bool(r["noise"]), r["trial"]))
        if candidates and (folder / candidates[0]["folder"] / "summary.json").exists():
            paths += plot_run(folder / candidates[0]["folder"], outdir, suffix=f"_{strategy}")
    return paths


def plot_path(folder: Path) -> list[Path]:
    """``trustpatrol plot DIR``: an experiment folder (results.csv) or a run folder (summary.json)."""
    folder = Path(folder)
    if (folder / "results.csv").exists():
        return plot_experiment(folder)
    if (folder / "summary.json").exists():
        return plot_run(folder)
    raise FileNotFoundError(f"{folder}: neither results.csv (experiment) nor summary.json (run) found")
