"""Scenario configuration: TOML decoded into frozen msgspec Structs that reject unknown keys.

Every field has a default (documented by the comment beside it), so an empty TOML file is the paper's
setup; ``common/model/scenarios/museum.toml`` spells every value out with the reason for each choice the paper
leaves open. Errors are :class:`ConfigError` with one line naming the source, the field path and the
problem, e.g. ``museum.toml: $.robots.speed: expected a number > 0, got -1``.
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path
from typing import Annotated, Any, Literal, Mapping

import msgspec
import msgspec.structs
import msgspec.toml

from trustpatrol.common.model.config_errors import describe
from trustpatrol.common.model.strategy import STRATEGY_NAMES, StrategyPolicy, policy_for

logger = logging.getLogger(__name__)

__all__ = [
    "STRATEGIES",
    "ConfigError",
    "MapConfig",
    "RobotsConfig",
    "MonitorConfig",
    "TrustConfig",
    "LocalConfig",
    "NetworkConfig",
    "TimingConfig",
    "Scenario",
    "load_scenario",
    "parse_scenario",
    "with_overrides",
    "override",
    "default_scenario_path",
]

_FMAX = sys.float_info.max  # msgspec bounds must be finite; le=max float also rejects inf and NaN

Pos = Annotated[float, msgspec.Meta(gt=0.0, le=_FMAX)]
NonNeg = Annotated[float, msgspec.Meta(ge=0.0, le=_FMAX)]
Prob = Annotated[float, msgspec.Meta(gt=0.0, lt=1.0)]
LossProb = Annotated[float, msgspec.Meta(ge=0.0, lt=1.0)]
RobotId = Annotated[str, msgspec.Meta(pattern=r"^r[1-9][0-9]*$")]
Name = Annotated[str, msgspec.Meta(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]

#: The scenario's strategy field admits exactly the names of the policy table (common/model/strategy.py).
Strategy = Literal[STRATEGY_NAMES]  # type: ignore[valid-type]
STRATEGIES: tuple[str, ...] = STRATEGY_NAMES


class ConfigError(ValueError):
    """An invalid scenario: the message is one line naming the source, the field path and the problem."""


class MapConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """The patrol graph."""

    kind: Literal["museum", "file"] = "museum"  # the paper's 8-room museum, or a patrolling_sim .graph file
    file: str = ""  # graph file, relative to the TOML's folder; required iff kind = "file"
    d: Pos | None = None  # museum: horizontal/vertical edge length in a room (m); None = generator default
    h: Pos | None = None  # museum: diagonal edge length in a room (m); None = generator default
    l: Pos | None = None  # museum: corridor edge between adjacent rooms (m); None = generator default  # noqa: E741
    # the initial assignment, robot -> nodes, instead of the room / chain partition (every node once; P stays
    # that of the default partition). Empty: the default. The clairvoyant baseline's search fills it in.
    blocks: dict[str, list[int]] = msgspec.field(default_factory=dict)
    blocks_from_s: NonNeg = 0.0  # when map.blocks take over: 0 = the run starts from them; later = the authority
    # moves the default partition's nodes to them at the first period end from then (the clairvoyant's onset)
    tour_robots: list[str] = msgspec.field(default_factory=list)  # these robots share one spaced tour over their
    # map.blocks nodes instead (the clairvoyant's tour candidate); it starts at the run start or blocks_from_s


class RobotsConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """The team, its kinematics and the poor performers."""

    count: Annotated[int, msgspec.Meta(ge=1)] = 8  # paper: 8 robots, one room each
    speed: Pos = 0.25  # max forward speed of a normal robot (m/s), paper
    turn_rate: Pos = 1.5  # max yaw rate (rad/s); paper silent, typical TurtleBot navigation limit
    poor: list[RobotId] = msgspec.field(default_factory=lambda: ["r3"])  # poor performers, paper: robot 3
    poor_onset_s: NonNeg = 0.0  # sim time the poor performers start performing poorly (s)
    liars: list[RobotId] = msgspec.field(default_factory=list)  # local monitors that report every neighbour negative
    poor_speed_mean: Pos = 0.15  # poor performer's max speed ~ N(mean, std), resampled per visit (paper)
    poor_speed_std: NonNeg = 0.10  # paper
    poor_speed_min: Pos = 0.03  # samples are clipped to [min, max]: no stall, no reversing
    poor_speed_max: Pos = 0.25  # the normal speed: a poor performer is never faster than a good one
    pose_rate_hz: Pos = 1.0  # pose messages per sim second (trajectory figures)
    slowdown_rate_per_h: NonNeg = 0.0  # transient slowdowns of good robots (localization errors), per sim hour
    slowdown_factor: Annotated[float, msgspec.Meta(gt=0.0, le=1.0)] = 0.5  # speed multiplier while slowed
    slowdown_duration_s: NonNeg = 60.0  # length of one slowdown (sim s)
    task_apply_delay_s: NonNeg = 10.0  # a reassignment takes effect this long after it was decided (sim s)



class MonitorConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """The performance monitor (paper Section IV.C, eq. 4 and 5)."""

    window_visits: Annotated[int, msgspec.Meta(ge=1)] = 8  # k: visits in the running-max window
    rho: NonNeg = 3.0  # thresholds are mean + rho * sigma (paper: rho = 3)
    sigma_ddof: Annotated[int, msgspec.Meta(ge=0, le=1)] = 0  # 0 = population std, 1 = sample std
    sigma_floor: NonNeg = 0.05  # sigma >= sigma_floor * leave-one-out mean (relative, dimensionless)
    patrol_period_factor: Pos = 1.25  # P = expected max refresh of the largest partition * this
    expected_cycle_factor: Pos = 1.3  # local monitor: E(MaxCycle) = expected good cycle * this
    startup_grace_periods: Annotated[int, msgspec.Meta(ge=0)] = 1  # n: the first n periods make no observation

    @property
    def first_observed_period(self) -> int:
        """k of the first period the monitors judge: n = ``startup_grace_periods`` start-up periods, then n + 1.

        Period k is ``((k - 1) P, k P]``. The central monitor's tick k and a local monitor's check at k P
        make the first trust observation at ``(n + 1) P``; neither observes at or before ``n P``, so grace 1
        means "no observation from the first P" and grace 0 observes from the first tick. The statistics of
        an observation are the usual ones: M_k^r's last k visits and a local A_k^v's window may reach back
        into the start-up periods.
        """
        return self.startup_grace_periods + 1


class TrustConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """The beta trust model (paper eq. 1-3) and the untrusted-set rule."""

    eps: Annotated[float, msgspec.Meta(gt=0.0, le=0.5)] = 0.1  # gamma = Beta mass within tau +- eps
    theta_tau: Prob = 0.5  # untrusted iff tau < theta_tau and gamma > theta_gamma (paper: 0.5)
    theta_gamma: Prob = 0.9  # confidence needed to declare a robot untrusted
    recover_tau: Prob = 0.5  # hysteresis: an untrusted robot rejoins T only once tau >= recover_tau


class LocalConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """The local observation and assignment strategy (paper Fig. 3)."""

    coordination: Literal["first", "none"] = "first"  # "first": assist only if no other neighbour does
    query_period_factor: Pos = 1.0  # robots query the trust authority every P * this
    query_offset_periods: NonNeg = 0.25  # a robot's query comes this many P after its check ...
    query_stagger_periods: NonNeg = 0.5  # ... plus rank/N * this many P (r1 first): a deterministic claim order
    reporter_weighting: bool = True  # weight observations by the reporter's trust (paper's extension, reputation.py)
    node_window_periods: Pos = 2.0  # A_k^v averages a neighbour node's refresh over the last n * P
    node_choice: Literal["best", "closest"] = "best"  # which node of the untrusted neighbour to take


class NetworkConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Injected message loss (common/loss.py): publications only, never queries and their replies."""

    loss_data: LossProb = 0.0  # probability that a published data message (not an Ack) is dropped
    loss_ack: LossProb = 0.0  # probability that a published acknowledgement is dropped


class TimingConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Event time in the distributed runs: when a window closes without every watermark, and heartbeats."""

    allowed_lateness_s: NonNeg = 5.0  # a local monitor's check runs at the latest this long after its time (sim s)
    central_lateness_s: NonNeg = 60.0  # the authority's period window closes at the latest this long after its end
    heartbeat_interval_s: Pos = 2.0  # a robot with no visit to report sends its watermark this often (sim s)


class Scenario(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """One run's complete configuration."""

    name: Name = "museum"  # scenario name (used in run ids)
    seed: Annotated[int, msgspec.Meta(ge=0)] = 1  # seed of the run's single random generator
    strategy: Strategy = "central"  # task reassignment strategy
    duration_s: Pos = 1800.0  # sim seconds (paper: "over 30 minutes")
    time_scale: Pos = 100.0  # sim seconds per wall second in distributed runs
    map: MapConfig = msgspec.field(default_factory=MapConfig)
    robots: RobotsConfig = msgspec.field(default_factory=RobotsConfig)
    monitor: MonitorConfig = msgspec.field(default_factory=MonitorConfig)
    trust: TrustConfig = msgspec.field(default_factory=TrustConfig)
    local: LocalConfig = msgspec.field(default_factory=LocalConfig)
    network: NetworkConfig = msgspec.field(default_factory=NetworkConfig)
    timing: TimingConfig = msgspec.field(default_factory=TimingConfig)

    @property
    def policy(self) -> StrategyPolicy:
        """What this run's strategy switches on (``common/model/strategy.py``)."""
        return policy_for(self.strategy)

    # -- constructors of the public API (``trustpatrol.Scenario``) --------------------------------------------
    @classmethod
    def from_toml(cls, path: str | os.PathLike[str], **overrides: Any) -> Scenario:
        """The scenario of a TOML file, with keyword overrides (see :meth:`replace`).

        Raises:
            ConfigError: the file or an override is invalid (one line naming the file, field and problem).
        """
        return load_scenario(path).replace(**overrides)

    @classmethod
    def museum(cls, **overrides: Any) -> Scenario:
        """The paper's museum (the shipped ``museum.toml``: 8 robots, r3 poor), with keyword overrides."""
        return load_scenario(default_scenario_path()).replace(**overrides)

    @classmethod
    def from_graph(cls, path: str | os.PathLike[str], *, robots: int, **overrides: Any) -> Scenario:
        """The museum's settings on another map: a ``.graph`` (patrolling_sim) or node-link JSON file.

        Args:
            path: the graph file (checked when the world is built; a missing file fails here).
            robots: team size; a map whose rooms match it gets the room partition, any other the chain one.
            overrides: further overrides (see :meth:`replace`); ``robots__poor=["r2"]`` names the poor performers.
        """
        source = os.fspath(path)
        if not os.path.isfile(source):
            raise ConfigError(f"{source}: no such graph file")
        base = {"map.kind": "file", "map.file": os.path.abspath(source), "robots.count": robots}
        return override(cls.museum(), base, source=source).replace(**overrides)

    def replace(self, **overrides: Any) -> Scenario:
        """This scenario with fields changed and validated like the TOML.

        A keyword names a field (``seed=3``), a nested field with ``__`` (``robots__count=16``, i.e. the TOML's
        ``robots.count``), or a section with a dict that is merged into it (``trust={"eps": 0.05}``).

        Raises:
            ConfigError: an unknown field or an invalid value.
        """
        if not overrides:
            return self
        return override(self, _dotted(overrides), source="overrides")


# ----------------------------------------------------------------------------------------- errors

def _check(s: Scenario, source: str) -> None:
    """Cross-field validation (what per-field constraints cannot express)."""

    def fail(path: str, problem: str) -> None:
        raise ConfigError(f"{source}: {path}: {problem}")

    r = s.robots
    seen: set[str] = set()
    for i, rid in enumerate(r.poor):
        if int(rid[1:]) > r.count:
            fail(f"$.robots.poor[{i}]", f"{rid!r} is not a robot of this scenario (r1..r{r.count})")
        if rid in seen:
            fail(f"$.robots.poor[{i}]", f"duplicate robot {rid!r}")
        seen.add(rid)
    for i, rid in enumerate(r.liars):
        if int(rid[1:]) > r.count:
            fail(f"$.robots.liars[{i}]", f"{rid!r} is not a robot of this scenario (r1..r{r.count})")
        if rid in r.liars[:i]:
            fail(f"$.robots.liars[{i}]", f"duplicate robot {rid!r}")
    if not r.poor_speed_min <= r.poor_speed_mean <= r.poor_speed_max:
        fail(
            "$.robots.poor_speed_mean",
            "expected poor_speed_min <= poor_speed_mean <= poor_speed_max, "
            f"got {r.poor_speed_min} <= {r.poor_speed_mean} <= {r.poor_speed_max}",
        )
    mp = s.map
    placed: set[int] = set()
    for rid, nodes in mp.blocks.items():
        if not (rid[:1] == "r" and rid[1:].isdigit() and 1 <= int(rid[1:]) <= r.count):
            fail(f"$.map.blocks.{rid}", f"{rid!r} is not a robot of this scenario (r1..r{r.count})")
        twice = sorted(placed.intersection(nodes) | {v for v in nodes if nodes.count(v) > 1})
        if twice:
            fail(f"$.map.blocks.{rid}", f"nodes {twice} are given to more than one robot")
        placed.update(nodes)
    for rid in mp.tour_robots:
        if rid not in mp.blocks:
            fail("$.map.tour_robots", f"{rid!r} has no map.blocks entry (a tour is over its robots' blocks)")
    if mp.kind == "file" and not mp.file:
        fail("$.map.file", "required when map.kind = 'file'")
    if mp.kind != "file" and mp.file:
        fail("$.map.file", f"only allowed when map.kind = 'file', got kind {mp.kind!r}")
    if mp.kind != "museum":
        for name in ("d", "h", "l"):
            if getattr(mp, name) is not None:
                fail(f"$.map.{name}", f"only applies to map.kind = 'museum', got kind {mp.kind!r}")
    if s.trust.recover_tau < s.trust.theta_tau:
        fail(
            "$.trust.recover_tau",
            f"expected >= trust.theta_tau ({s.trust.theta_tau}), got {s.trust.recover_tau}",
        )


def _convert(raw: Any, source: str, *, strict: bool = True) -> Scenario:
    try:
        scenario = msgspec.convert(raw, Scenario, strict=strict)
    except msgspec.ValidationError as err:
        raise ConfigError(f"{source}: {describe(err, raw, Scenario)}") from None
    _check(scenario, source)
    return scenario


# ----------------------------------------------------------------------------------------- API


def parse_scenario(text: str, source: str = "<string>", *, base_dir: str | os.PathLike[str] | None = None) -> Scenario:
    """Decodes and validates a scenario from TOML text.

    Args:
        text: the TOML document.
        source: name used in error messages (usually the file name).
        base_dir: folder that a relative ``map.file`` is relative to; it is made absolute against it.
            None leaves ``map.file`` as written.

    Raises:
        ConfigError: invalid TOML, an unknown key, a value of the wrong type or out of range, or
            inconsistent fields.
    """
    try:
        scenario = msgspec.toml.decode(text, type=Scenario)
    except msgspec.ValidationError as err:
        raise ConfigError(f"{source}: {describe(err, msgspec.toml.decode(text), Scenario)}") from None
    except msgspec.DecodeError as err:
        raise ConfigError(f"{source}: invalid TOML: {err}") from None
    _check(scenario, source)
    if base_dir is not None and scenario.map.file and not os.path.isabs(scenario.map.file):
        resolved = os.path.normpath(os.path.join(os.fspath(base_dir), scenario.map.file))
        scenario = msgspec.structs.replace(scenario, map=msgspec.structs.replace(scenario.map, file=resolved))
    return scenario


def _dotted(overrides: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Keyword overrides as dotted keys: ``robots__count`` -> ``robots.count``; section dicts are merged."""
    out: dict[str, Any] = {}
    for key, value in overrides.items():
        name = prefix + key.replace("__", ".")
        if isinstance(value, Mapping):
            out.update(_dotted(value, name + "."))
        else:
            out[name] = value
    return out


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Loads a scenario TOML file; a relative ``map.file`` becomes absolute against the file's folder.

    Raises:
        ConfigError: the file cannot be read, is invalid (see :func:`parse_scenario`), or names a
            ``map.file`` that does not exist.
    """
    source = os.fspath(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{source}: cannot read: {getattr(err, 'strerror', None) or err}") from None
    scenario = parse_scenario(text, source, base_dir=Path(path).parent)
    if scenario.map.file and not os.path.isfile(scenario.map.file):
        raise ConfigError(f"{source}: $.map.file: no such file {scenario.map.file!r}")
    logger.debug("loaded scenario %r from %s", scenario.name, source)
    return scenario


def with_overrides(scenario: Scenario, **fields: Any) -> Scenario:
    """Replaces top-level fields (``strategy="local"``, ``robots=RobotsConfig(...)``) and validates again.

    Raises:
        ConfigError: an unknown field, or a resulting scenario that is invalid.
    """
    try:
        replaced = msgspec.structs.replace(scenario, **fields)
    except TypeError:
        unknown = sorted(set(fields) - set(Scenario.__struct_fields__))
        raise ConfigError(f"override: unknown field {unknown[0]!r} in $") from None
    raw = msgspec.to_builtins(replaced)
    return _convert(raw, "override")


def override(
    scenario: Scenario, updates: Mapping[str, Any], *, strict: bool = True, source: str = "override"
) -> Scenario:
    """Applies dotted-key overrides, e.g. ``{"robots.count": 16, "strategy": "local"}``, and validates again.

    Args:
        scenario: the base scenario.
        updates: dotted field path -> new value (a value may itself be a Struct or a dict for a section).
        strict: False lets strings convert to numbers and booleans (``"16"`` -> 16), for command lines.
        source: name used in error messages.

    Raises:
        ConfigError: an unknown key, a wrong value, or a resulting scenario that is invalid.
    """
    raw = msgspec.to_builtins(scenario)
    for key, value in updates.items():
        parts = key.split(".")
        node = raw
        for depth, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                path = "$." + ".".join(parts[: depth + 1])
                raise ConfigError(f"{source}: {path}: not a table, cannot set {key!r}")
            node = child
        node[parts[-1]] = msgspec.to_builtins(value)
    return _convert(raw, source, strict=strict)


def default_scenario_path() -> Path:
    """Path of the shipped ``common/model/scenarios/museum.toml`` (the paper's setup, every value explained)."""
    return Path(__file__).with_name("scenarios") / "museum.toml"
