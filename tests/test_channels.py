"""The channel table (common/wire/channels.py) and what is derived from it: routes, Send / Ask validation, types."""

from __future__ import annotations

import pytest

from trustpatrol.common.model.strategy import POLICIES, policy_for
from trustpatrol.common.wire import channels
from trustpatrol.common.wire.contract import Ask, Send
from trustpatrol.common.wire.messages import (
    Ack, Assignment, AssistingNeighbour, Pose, ReassignTask, ReturnAllTasks, RunStart, TAGS, TourTask, TrustObservation,
    VisitReport,
)

ROBOTS = ["r1", "r2", "r3"]
CENTRAL, LOCAL = policy_for("central"), policy_for("local")


def route(name: str, sender: str, to: str | None = None, policy=CENTRAL) -> list[str]:
    return channels.receivers(name, sender, to, ROBOTS, policy)


@pytest.mark.parametrize("name,sender,to,central,local", [
    ("visit", "r2", None, ["authority"], ["authority", "r1", "r3"]),
    ("resend", "r2", "authority", ["authority"], ["authority"]),  # a resent visit: the authority only
    ("observation", "r1", None, ["authority"], ["authority"]),
    ("pose", "r1", None, [], []),
    ("task", "authority", "r2", ["r2"], ["r2"]),
    ("task", "r1", "r3", ["r3", "authority"], ["r3", "authority"]),  # the authority mirrors every node move
    ("assist", "r1", "authority", ["authority"], ["authority"]),
    ("ack", "r1", "authority", ["authority"], ["authority"]),
    ("ack", "authority", "r3", ["r3"], ["r3"]),
    ("ack", "r1", "r2", ["r2"], ["r2"]),
    ("assignment", "authority", None, ROBOTS, ROBOTS),
    ("control", "authority", None, ROBOTS, ROBOTS),
])
def test_routes(name: str, sender: str, to: str | None, central: list[str], local: list[str]) -> None:
    assert route(name, sender, to, CENTRAL) == central
    assert route(name, sender, to, LOCAL) == local


def test_a_message_never_returns_to_its_sender() -> None:
    for policy in POLICIES.values():
        for name, chan in channels.CHANNELS.items():
            for sender in ("authority", *ROBOTS):
                targets = [t for t in ("authority", *ROBOTS) if t != sender] if chan.directed else [None]
                for to in targets:
                    assert sender not in route(name, sender, to, policy)


def test_directed_receivers_must_be_addressable() -> None:
    assert route("assist", "r1", "r2") == []  # assist is never addressed to a robot
    assert route("resend", "r1", "r2") == []
    assert not channels.hears("r2", "assist", CENTRAL, to="r2")
    assert channels.hears("authority", "assist", CENTRAL, to="authority")
    assert channels.hears("authority", "task", CENTRAL)  # whoever the task is addressed to


def test_reliable_broadcasts_resend_to_their_acknowledger_only() -> None:
    for chan in channels.CHANNELS.values():
        if chan.directed or chan.acked_by != "authority":
            assert chan.resend == ""  # directed messages are resent as they are; RunStart by its announcer
            continue
        via = channels.channel(chan.resend)
        assert via.directed and via.addressed_to == {"authority"} and via.audience == ("receiver",)
        assert set(chan.types) <= set(via.types) and chan.publishers <= via.publishers
    assert channels.channel("visit").resend == "resend"


def test_every_channel_is_consistent() -> None:
    for name, chan in channels.CHANNELS.items():
        assert chan.name == name and chan.types and chan.publishers and chan.summary
        assert bool(chan.addressed_to) == chan.directed
        assert ("receiver" in chan.audience) == chan.directed
        assert chan.reliable == bool(chan.acked_by)
        assert all(cls in TAGS.values() for cls in chan.types)
    for ask in channels.ASKS.values():
        assert ask.request in TAGS.values() and ask.answer in TAGS.values()


def test_types_for_kind() -> None:
    assert channels.types_for_kind("visit") == (VisitReport,)
    assert channels.types_for_kind("resend") == (VisitReport, TrustObservation)
    assert channels.types_for_kind("task") == (ReassignTask, ReturnAllTasks, TourTask)
    assert channels.types_for_kind("control") == (RunStart,)
    assert channels.types_for_kind("assignment") == (Assignment,)
    assert channels.types_for_kind("ack") == (Ack,) and channels.types_for_kind("pose") == (Pose,)
    assert channels.types_for_kind("assist") == (AssistingNeighbour,)  # the channel; the ask has no key type
    assert channels.types_for_kind("trust") is None and channels.types_for_kind("alive") is None


def test_send_and_ask_validate_against_the_table() -> None:
    visit = VisitReport(sender="r1", seq=0, t=0.0, node=1)
    Send("visit", visit)
    Send("resend", visit, to="authority")
    with pytest.raises(ValueError, match="needs a receiver"):
        Send("task", visit)
    with pytest.raises(ValueError, match="broadcast"):
        Send("visit", visit, to="authority")
    with pytest.raises(ValueError, match="never addressed"):
        Send("assist", visit, to="r2")
    with pytest.raises(ValueError, match="never addressed"):
        Send("task", visit, to="authority")
    with pytest.raises(ValueError, match="unknown channel"):
        Send("ready", visit)
    with pytest.raises(ValueError):
        channels.channel("nonsense")
    Ask("trust", visit)
    with pytest.raises(ValueError):
        Ask("weather", visit)


def test_markdown_table_has_one_row_per_channel_and_ask() -> None:
    rows = channels.markdown_table().splitlines()[2:]
    names = [row.split(" | ")[0].removeprefix("| ") for row in rows]
    assert names == [*channels.CHANNELS, *(f"ask {a}" for a in channels.ASKS)]
    assert "| visit | VisitReport | robot | authority, local_monitors | - | acked by authority, resent on resend |" in rows[0]
