"""Tests of the injected message loss: common/loss.py, its use in MessageBus.send, config and CLI."""

from __future__ import annotations

import asyncio
import math
import random

import pytest

from trustpatrol.common.wire import keys
from trustpatrol.common.model.config import ConfigError, Scenario, override, parse_scenario
from trustpatrol.common.wire.loss import LossError, LossModel
from trustpatrol.common.wire.messages import Ack, VisitReport
from trustpatrol.common.runtime.message_bus import MessageBus
from trustpatrol.cli import build_parser, scenario_from_args

VISIT = VisitReport(sender="r1", seq=1, t=1.0, node=3)
ACK = Ack(sender="authority", seq=1, t=1.0, of_sender="r1", of_seq=1)


def decisions(model: LossModel, msgs: list) -> list[bool]:
    return [model.drop(m) for m in msgs]


def test_no_loss_drops_nothing_and_certain_choices_are_kept_apart() -> None:
    msgs = [VISIT, ACK] * 500
    assert not any(decisions(LossModel(0.0, 0.0, seed=1, process="r1"), msgs))
    only_acks = LossModel(0.0, 0.999999, seed=1, process="r1")
    got = decisions(only_acks, msgs)
    assert not any(got[0::2])  # data never dropped
    assert only_acks.dropped_data == 0 and only_acks.dropped_ack == sum(got[1::2]) == only_acks.dropped


def test_drop_rate_is_close_to_the_probability() -> None:
    model = LossModel(0.3, 0.1, seed=7, process="authority")
    n = 20000
    data = sum(model.drop(VISIT) for _ in range(n))
    acks = sum(model.drop(ACK) for _ in range(n))
    # binomial: 4 standard deviations, sqrt(n p (1 - p))
    assert abs(data - 0.3 * n) < 4 * math.sqrt(n * 0.3 * 0.7)
    assert abs(acks - 0.1 * n) < 4 * math.sqrt(n * 0.1 * 0.9)
    assert (model.dropped_data, model.dropped_ack) == (data, acks)


def test_seeded_per_process_and_reproducible() -> None:
    msgs = [VISIT, ACK, VISIT] * 200
    a = decisions(LossModel(0.5, 0.5, seed=3, process="r1"), msgs)
    assert a == decisions(LossModel(0.5, 0.5, seed=3, process="r1"), msgs)
    assert a != decisions(LossModel(0.5, 0.5, seed=3, process="r2"), msgs)
    assert a != decisions(LossModel(0.5, 0.5, seed=4, process="r1"), msgs)
    # the same draws as an independent generator with the documented seed string
    rng = random.Random("3:r1")
    assert a == [rng.random() < 0.5 for _ in msgs]


@pytest.mark.parametrize("bad", [-0.1, 1.0, 1.5, math.nan, math.inf])
def test_probabilities_outside_0_1_are_refused(bad: float) -> None:
    with pytest.raises(LossError, match="common/loss.py: loss_data"):
        LossModel(bad, 0.0)
    with pytest.raises(LossError, match="loss_ack"):
        LossModel(0.0, bad)


def test_config_network_section() -> None:
    assert Scenario().network.loss_data == 0.0 and Scenario().network.loss_ack == 0.0
    s = parse_scenario("[network]\nloss_data = 0.25\nloss_ack = 0.5\n")
    assert (s.network.loss_data, s.network.loss_ack) == (0.25, 0.5)
    assert LossModel.for_process(Scenario(), "r1") is None
    model = LossModel.for_process(s, "r1")
    assert model is not None and (model.loss_data, model.loss_ack, model.seed, model.process) == (0.25, 0.5, 1, "r1")
    with pytest.raises(ConfigError, match=r"x.toml: \$.network.loss_ack: expected a number < 1, got 1"):
        parse_scenario("[network]\nloss_ack = 1.0\n", "x.toml")
    with pytest.raises(ConfigError, match=r"unknown field 'loss' in \$.network"):
        parse_scenario("[network]\nloss = 0.1\n", "x.toml")
    with pytest.raises(ConfigError, match=r"\$.network.loss_data: expected a number >= 0"):
        override(Scenario(), {"network.loss_data": -0.5})


def run_args(*argv: str):
    return build_parser().parse_args(["run", "--out", "x", *argv])


def test_cli_loss_options() -> None:
    s = scenario_from_args(run_args("--loss", "0.3"))
    assert (s.network.loss_data, s.network.loss_ack) == (0.3, 0.3)
    s = scenario_from_args(run_args("--loss", "0.3", "--loss-ack", "0.1"))
    assert (s.network.loss_data, s.network.loss_ack) == (0.3, 0.1)
    s = scenario_from_args(run_args("--loss-data", "0.2"))
    assert (s.network.loss_data, s.network.loss_ack) == (0.2, 0.0)


class FakeBus:
    """Just what MessageBus.send and .counters use of a Bus."""

    name = "fake"

    def __init__(self) -> None:
        self.published: list[tuple[str, bytes]] = []
        self.counters = {"dropped": 0}

    async def publish(self, key: str, payload: bytes, sent: float | None = None) -> None:
        self.published.append((key, payload))


def test_message_bus_drops_before_publishing_and_counts() -> None:
    bus = FakeBus()
    loss = LossModel(0.5, 0.0, seed=11, process="r1")
    mbus = MessageBus(bus, loss=loss)  # type: ignore[arg-type]
    expected = [not d for d in decisions(LossModel(0.5, 0.0, seed=11, process="r1"), [VISIT] * 100 + [ACK] * 10)]

    async def go() -> None:
        for _ in range(100):
            await mbus.send(keys.visit("run", "r1"), VISIT)
        for _ in range(10):
            await mbus.send(keys.direct("run", "authority", "r1", "ack"), ACK)

    asyncio.run(go())
    assert len(bus.published) == sum(expected)
    counters = mbus.counters
    assert counters["published"] == len(bus.published)
    assert counters["injected_drops"] == 100 - sum(expected[:100]) and counters["injected_drops_ack"] == 0
    assert counters["published"] + counters["injected_drops"] == 110
    assert MessageBus(FakeBus()).counters["injected_drops"] == 0  # type: ignore[arg-type]
