"""The in-process driver's routes are the channel table's receivers, for every channel, sender and receiver."""

from __future__ import annotations

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.model.strategy import POLICIES
from trustpatrol.common.wire import channels
from trustpatrol.common.wire.channels import AUTHORITY_ID, CHANNELS
from trustpatrol.deploy.inprocess import InProcessRun


def test_routes_equal_the_channel_table_receivers() -> None:
    base = load_scenario(default_scenario_path())
    for name in POLICIES:
        run = InProcessRun(override(base, {"strategy": name}))
        everyone = [AUTHORITY_ID, *run.robots]
        for channel in CHANNELS:
            for sender in everyone:
                for to in (None, *everyone):
                    expected = channels.receivers(channel, sender, to, list(run.robots), run.scenario.policy)
                    assert run._route(channel, sender, to) == expected, (name, channel, sender, to)
