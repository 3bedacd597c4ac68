"""Tests of scenario loading: the shipped museum.toml, strict decoding, one-line errors, overrides."""

from __future__ import annotations

import tomllib
from pathlib import Path

import msgspec
import pytest

from trustpatrol.common.model.config import (
    ConfigError,
    RobotsConfig,
    Scenario,
    default_scenario_path,
    load_scenario,
    override,
    parse_scenario,
    with_overrides,
)

SECTIONS = ("map", "robots", "monitor", "trust", "local", "network", "timing")


def error_of(text: str, source: str = "museum.toml") -> str:
    with pytest.raises(ConfigError) as info:
        parse_scenario(text, source)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{source}: ")
    return message


# ------------------------------------------------------------------------------ the shipped file


def test_default_path_is_the_shipped_file() -> None:
    path = default_scenario_path()
    assert path.name == "museum.toml" and path.parent.name == "scenarios" and path.is_file()
    assert path.resolve() == (Path(__file__).parent.parent / "common" / "model" / "scenarios" / "museum.toml").resolve()


def test_shipped_museum_has_the_papers_values() -> None:
    s = load_scenario(default_scenario_path())
    assert s.map.kind == "museum"
    assert s.robots.count == 8
    assert s.robots.speed == 0.25
    assert s.robots.poor == ["r3"]
    assert (s.robots.poor_speed_mean, s.robots.poor_speed_std) == (0.15, 0.10)
    assert s.monitor.rho == 3.0
    assert s.trust.theta_tau == 0.5
    assert s.duration_s >= 1800.0  # "over 30 minutes"
    assert s.strategy in ("naive", "central", "local", "all-perform", "threshold")


def test_shipped_museum_spells_out_every_field() -> None:
    raw = tomllib.loads(default_scenario_path().read_text(encoding="utf-8"))
    top = set(Scenario.__struct_fields__) - set(SECTIONS)
    assert top <= set(raw)
    for section in SECTIONS:
        cls = type(getattr(Scenario(), section))
        expected = set(cls.__struct_fields__)
        if section == "map":
            expected -= {"d", "h", "l"}  # None (generator defaults) has no TOML spelling: commented out
        assert expected <= set(raw[section]), section


def test_defaults_are_the_shipped_setup() -> None:
    assert load_scenario(default_scenario_path()) == Scenario()
    assert parse_scenario("") == Scenario()


def test_scenario_is_frozen() -> None:
    s = Scenario()
    with pytest.raises(AttributeError):
        s.seed = 2  # type: ignore[misc]
    with pytest.raises(AttributeError):
        s.robots.count = 3  # type: ignore[misc]


def test_partial_file_keeps_other_defaults() -> None:
    s = parse_scenario('strategy = "local"\n[robots]\ncount = 4\npoor = ["r2", "r4"]\n')
    assert s.strategy == "local"
    assert s.robots.count == 4 and s.robots.poor == ["r2", "r4"]
    assert s.robots.speed == 0.25 and s.trust == Scenario().trust


def test_integer_accepted_for_float_field() -> None:
    assert parse_scenario("duration_s = 600").duration_s == 600.0


# ------------------------------------------------------------------------------ errors


def test_unknown_top_level_key() -> None:
    message = error_of("foo = 1\n")
    assert "unknown field 'foo'" in message and "$" in message


def test_unknown_nested_key() -> None:
    assert error_of("[trust]\nfoo = 1\n") == "museum.toml: unknown field 'foo' in $.trust"


def test_unknown_section() -> None:
    assert "unknown field 'robot'" in error_of("[robot]\ncount = 3\n")


def test_wrong_type_names_the_field_path() -> None:
    message = error_of('[robots]\ncount = "eight"\n')
    assert "$.robots.count" in message and "'eight'" in message
    assert "$.robots.count" in error_of("[robots]\ncount = 2.5\n")
    assert "$.local.reporter_weighting" in error_of('[local]\nreporter_weighting = "yes"\n')
    assert "$.robots" in error_of("robots = 3\n")


def test_out_of_range_value() -> None:
    assert error_of("[robots]\nspeed = -1\n") == "museum.toml: $.robots.speed: expected a number > 0, got -1"
    assert "$.robots.speed" in error_of("[robots]\nspeed = 0\n")
    assert "$.robots.speed" in error_of("[robots]\nspeed = nan\n")
    assert "$.robots.speed" in error_of("[robots]\nspeed = inf\n")
    assert "$.monitor.window_visits" in error_of("[monitor]\nwindow_visits = 0\n")
    assert "$.trust.theta_tau" in error_of("[trust]\ntheta_tau = 1.5\n")


def test_unknown_strategy_lists_the_choices() -> None:
    message = error_of('strategy = "greedy"\n')
    assert "$.strategy" in message and "'greedy'" in message and "'central'" in message


def test_poor_id_out_of_range() -> None:
    message = error_of('[robots]\ncount = 4\npoor = ["r5"]\n')
    assert "$.robots.poor[0]" in message and "'r5'" in message
    assert "$.robots.poor[1]" in error_of('[robots]\npoor = ["r1", "r0"]\n')
    assert "$.robots.poor[0]" in error_of('[robots]\npoor = ["robot3"]\n')


def test_poor_id_duplicate() -> None:
    assert "$.robots.poor[1]" in error_of('[robots]\npoor = ["r3", "r3"]\n')


def test_no_poor_performer_is_valid() -> None:
    assert parse_scenario('strategy = "all-perform"\n[robots]\npoor = []\n').robots.poor == []


def test_map_file_kind_without_file() -> None:
    assert "$.map.file" in error_of('[map]\nkind = "file"\n')


def test_map_file_without_file_kind() -> None:
    assert "$.map.file" in error_of('[map]\nfile = "x.graph"\n')


def test_museum_lengths_only_for_museum() -> None:
    assert "$.map.d" in error_of('[map]\nkind = "file"\nfile = "x.graph"\nd = 2.0\n')
    assert parse_scenario("[map]\nd = 2.0\nl = 5\n").map.l == 5.0


def test_poor_speed_bounds_order() -> None:
    assert "poor_speed" in error_of("[robots]\npoor_speed_mean = 0.3\n")
    assert "poor_speed" in error_of("[robots]\npoor_speed_min = 0.2\n")


def test_hysteresis_not_below_threshold() -> None:
    assert "$.trust.recover_tau" in error_of("[trust]\nrecover_tau = 0.4\n")


def test_invalid_toml() -> None:
    assert "invalid TOML" in error_of("x = = 1\n")


def test_load_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[robots]\nspeed = -1\n", encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert str(info.value).startswith(f"{path}: $.robots.speed")


def test_load_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="nope.toml"):
        load_scenario(tmp_path / "nope.toml")


def test_map_file_relative_to_the_toml_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "grid.graph").write_text("0\n", encoding="utf-8")
    path = tmp_path / "s.toml"
    path.write_text('[map]\nkind = "file"\nfile = "maps/grid.graph"\n', encoding="utf-8")
    monkeypatch.chdir("/")
    assert Path(load_scenario(path).map.file) == tmp_path / "maps" / "grid.graph"


def test_map_file_missing(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text('[map]\nkind = "file"\nfile = "missing.graph"\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"\$\.map\.file"):
        load_scenario(path)


def test_config_error_is_a_value_error() -> None:
    assert issubclass(ConfigError, ValueError)


# ------------------------------------------------------------------------------ overrides


def test_with_overrides_top_level() -> None:
    base = Scenario()
    s = with_overrides(base, strategy="local", seed=5)
    assert (s.strategy, s.seed) == ("local", 5)
    assert base.strategy == "central" and base.seed == 1
    s = with_overrides(base, robots=RobotsConfig(count=16, poor=["r3", "r12"]))
    assert s.robots.count == 16 and s.robots.poor == ["r3", "r12"]


def test_with_overrides_validates_again() -> None:
    with pytest.raises(ConfigError, match=r"\$\.strategy"):
        with_overrides(Scenario(), strategy="greedy")
    with pytest.raises(ConfigError, match=r"\$\.duration_s"):
        with_overrides(Scenario(), duration_s=-5.0)
    with pytest.raises(ConfigError, match="unknown field 'foo'"):
        with_overrides(Scenario(), foo=1)
    with pytest.raises(ConfigError, match=r"\$\.robots\.poor\[0\]"):
        with_overrides(Scenario(), robots=RobotsConfig(count=2))  # r3 no longer exists


def test_override_dotted_keys() -> None:
    base = Scenario()
    s = override(base, {"robots.count": 16, "strategy": "local", "trust.theta_gamma": 0.8})
    assert s.robots.count == 16 and s.strategy == "local" and s.trust.theta_gamma == 0.8
    assert s.robots.speed == base.robots.speed and base.robots.count == 8
    assert isinstance(s, Scenario) and isinstance(s.robots, RobotsConfig)


def test_override_section_as_dict() -> None:
    s = override(Scenario(), {"local": {"coordination": "none"}})
    assert s.local.coordination == "none" and s.local.query_period_factor == 1.0


def test_override_errors() -> None:
    with pytest.raises(ConfigError, match=r"unknown field 'foo' in \$\.robots"):
        override(Scenario(), {"robots.foo": 1})
    with pytest.raises(ConfigError, match="unknown field 'nope'"):
        override(Scenario(), {"nope.x": 1})
    with pytest.raises(ConfigError, match=r"\$\.seed"):
        override(Scenario(), {"seed.x": 1})
    with pytest.raises(ConfigError, match=r"\$\.robots\.count"):
        override(Scenario(), {"robots.count": 0})
    with pytest.raises(ConfigError, match=r"\$\.robots\.count"):
        override(Scenario(), {"robots.count": "16"})


def test_override_from_strings() -> None:
    s = override(Scenario(), {"robots.count": "16", "local.reporter_weighting": "true"}, strict=False)
    assert s.robots.count == 16 and s.local.reporter_weighting is True


def test_override_result_round_trips_through_toml_types() -> None:
    s = override(Scenario(), {"robots.count": 12})
    assert msgspec.convert(msgspec.to_builtins(s), Scenario) == s
