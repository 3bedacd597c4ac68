"""``--time-scale auto``: the probe runs and the scale they choose (a stand-in runner; no processes)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import pytest

from trustpatrol.common.model.config import Scenario
from trustpatrol.common.model.world import build_world
from trustpatrol.deploy.autoscale import CONFIRMATIONS, FLOOR, MAX_PROBES, PROBE_WALL_S, calibrate, time_scale_arg


class Machine:
    """Keeps any scale up to ``limit``; an unfaithful probe's summary proposes ``limit * 0.95`` as fitting."""

    def __init__(self, limit: float) -> None:
        self.limit = limit
        self.probes: list[Scenario] = []

    def __call__(self, scenario: Scenario, out: Path, **kwargs: Any) -> dict[str, Any]:
        assert kwargs["driver"] == "zenoh"
        self.probes.append(scenario)
        ok = scenario.time_scale <= self.limit
        return {"faithful": ok, "faithful_reason": "fine" if ok else "too fast",
                "fitting_time_scale": None if ok else self.limit * 0.95}


def check_search(machine: Machine, result: Any) -> None:
    """The chosen scale was kept by a probe, no probe above it was, and the search stayed within its bounds."""
    kept = [p.time_scale for p in machine.probes if p.time_scale <= machine.limit]
    assert result.time_scale == max(kept) <= machine.limit
    assert len(machine.probes) <= MAX_PROBES + CONFIRMATIONS  # the last one confirms the choice
    assert machine.probes[-1].time_scale == result.time_scale or result.time_scale == FLOOR
    assert [ok for _, ok, _ in result.probes] == [p.time_scale <= machine.limit for p in machine.probes]


@pytest.mark.parametrize("limit", [1000.0, 333.0, 470.0, 90.0])
def test_the_search_ends_within_ten_percent_of_the_highest_scale_the_machine_keeps(limit: float) -> None:
    machine = Machine(limit)
    result = calibrate(Scenario.museum(strategy="local"), runner=machine)
    check_search(machine, result)
    assert result.time_scale >= limit / 1.1
    probe = machine.probes[0]
    assert probe.time_scale == 800.0  # START
    assert probe.duration_s == 1800.0  # the whole run: 2.25 wall s at 800x
    assert probe.strategy == "local" and probe.robots.count == 8  # the run itself
    three = 3 * build_world(Scenario.museum()).period  # a slower probe: what PROBE_WALL_S holds, 3 P at least
    assert [p.duration_s for p in machine.probes] == [
        pytest.approx(min(1800.0, max(three, PROBE_WALL_S * p.time_scale))) for p in machine.probes]


def test_a_conservative_fitting_estimate_is_bisected_upwards() -> None:
    machine = Machine(333.0)
    result = calibrate(Scenario.museum(), runner=machine)
    scales = [p.time_scale for p in machine.probes]
    assert scales[:3] == [800.0, pytest.approx(333.0 * 0.95), pytest.approx((800.0 * 333.0 * 0.95) ** 0.5)]
    assert result.describe().startswith(f"time scale {result.time_scale:g}x (probes: 800x not faithful, 316.35x ok")


class LuckyMachine(Machine):
    """Keeps up to ``limit``, and up to ``lucky`` the first time it is asked for a scale."""

    def __init__(self, limit: float, lucky: float) -> None:
        super().__init__(limit)
        self.lucky = lucky

    def __call__(self, scenario: Scenario, out: Path, **kwargs: Any) -> dict[str, Any]:
        again = any(p.time_scale == scenario.time_scale for p in self.probes)
        ok = scenario.time_scale <= (self.limit if again else self.lucky)
        self.probes.append(scenario)
        return {"faithful": ok, "faithful_reason": "", "fitting_time_scale": None if ok else self.limit}


def test_a_scale_kept_by_luck_is_not_chosen_when_its_second_probe_fails() -> None:
    machine = LuckyMachine(limit=500.0, lucky=900.0)
    result = calibrate(Scenario.museum(), runner=machine)
    scales = [s for s, _, _ in result.probes]
    assert scales[:2] == [800.0, 1600.0]  # 800x kept (by luck), 1600x not
    assert [ok for s, ok, _ in result.probes if s == 800.0] == [True, False]  # its second probe failed
    assert result.time_scale == 500.0 and len(scales) <= MAX_PROBES + CONFIRMATIONS  # then it searched below


class RoomyMachine(LuckyMachine):
    """A LuckyMachine whose kept probes say how much faster their slowest node move would have allowed:
    ``headroom`` times the limit (the luck above it included)."""

    def __init__(self, limit: float, lucky: float, headroom: float) -> None:
        super().__init__(limit, lucky)
        self.headroom = headroom

    def __call__(self, scenario: Scenario, out: Path, **kwargs: Any) -> dict[str, Any]:
        summary = super().__call__(scenario, out, **kwargs)
        if summary["faithful"]:
            summary["headroom_time_scale"] = max(self.limit, scenario.time_scale) * self.headroom
        return summary


def test_no_probe_goes_past_a_kept_probe_s_headroom() -> None:
    machine = RoomyMachine(limit=1000.0, lucky=1000.0, headroom=1.05)
    result = calibrate(Scenario.museum(), runner=machine)
    scales = [s for s, _, _ in result.probes]
    assert scales[:2] == [800.0, 1050.0]  # not twice 800x: its moves had room for 1050x
    check_search(machine, result)
    assert result.time_scale >= 1000.0 / 1.1


def test_a_scale_kept_by_luck_and_without_headroom_is_probed_again_at_once() -> None:
    # 800x kept by luck, its slowest move just in time: no probe above it, its second probe fails, and the
    # search goes on below within the probes it has
    machine = RoomyMachine(limit=600.0, lucky=850.0, headroom=1.01)
    result = calibrate(Scenario.museum(), runner=machine)
    scales = [s for s, _, _ in result.probes]
    assert scales[:2] == [800.0, 800.0]
    assert result.time_scale >= 600.0 / 1.1 and result.time_scale <= 600.0
    assert len(scales) <= MAX_PROBES + CONFIRMATIONS


def test_a_machine_that_keeps_nothing_gets_the_floor() -> None:
    machine = Machine(1.0)
    result = calibrate(Scenario.museum(), runner=machine)
    assert result.time_scale == FLOOR and len(machine.probes) <= MAX_PROBES
    assert all(b.time_scale < a.time_scale for a, b in zip(machine.probes, machine.probes[1:]))


def test_the_time_scale_option_takes_a_number_or_auto() -> None:
    assert time_scale_arg("auto") == "auto" and time_scale_arg("AUTO") == "auto" and time_scale_arg("250") == 250.0
    assert time_scale_arg("-3") == -3.0  # the scenario's validation names the field: $.time_scale
    with pytest.raises(argparse.ArgumentTypeError, match="a number or 'auto', got 'fast'"):
        time_scale_arg("fast")
