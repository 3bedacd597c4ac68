"""Key expressions (common/wire/keys.py): building, parsing, and the per-process keys derived from the channel table."""

from __future__ import annotations

import pytest

from trustpatrol.common.model.strategy import POLICIES, policy_for
from trustpatrol.common.wire import channels, keys

RUN = "run1"
P = f"trustpatrol/@v1/{RUN}"


def test_keys_are_built_under_the_sender_prefix() -> None:
    assert keys.visit(RUN, "r1") == f"{P}/from/r1/visit"
    assert keys.pose(RUN, "r2") == f"{P}/from/r2/pose"
    assert keys.observation(RUN, "r3") == f"{P}/from/r3/observation"
    assert keys.direct(RUN, "r1", "r2", "task") == f"{P}/from/r1/to/r2/task"
    assert keys.direct(RUN, "r2", "authority", "ack") == f"{P}/from/r2/to/authority/ack"
    assert keys.direct(RUN, "r2", "authority", "resend") == f"{P}/from/r2/to/authority/resend"
    assert keys.control(RUN) == f"{P}/from/authority/control"
    assert keys.assignment(RUN) == f"{P}/from/authority/assignment"
    assert keys.trust_query(RUN) == f"{P}/authority/trust"
    assert keys.assist_claim(RUN) == f"{P}/authority/assist"
    assert keys.alive(RUN, "r7") == f"{P}/alive/r7"
    assert keys.all_from(RUN, "visit") == f"{P}/from/*/visit"
    assert keys.to_me(RUN, "r5", "assist") == f"{P}/from/*/to/r5/assist"
    assert keys.alive_all(RUN) == f"{P}/alive/*"
    assert keys.AUTHORITY_ID == "authority"


def test_key_kinds_are_the_channel_tables_names() -> None:
    assert keys.BROADCAST_KINDS == {n for n, c in channels.CHANNELS.items() if not c.directed}
    assert keys.DIRECT_KINDS == {n for n, c in channels.CHANNELS.items() if c.directed}
    assert keys.QUERY_KINDS == set(channels.ASKS)
    assert not {"ready"} & (keys.BROADCAST_KINDS | keys.DIRECT_KINDS)  # retired: nothing sends it
    assert "heartbeat" in keys.BROADCAST_KINDS  # revived: an idle robot's watermark


def test_keys_parse() -> None:
    assert keys.parse("trustpatrol/@v1/run1/from/r1/visit") == keys.KeyInfo("run1", "r1", "visit", None)
    assert keys.parse("trustpatrol/@v1/x/from/r1/to/r9/ack") == keys.KeyInfo("x", "r1", "ack", "r9")
    assert keys.parse("trustpatrol/@v1/x/from/authority/control") == keys.KeyInfo("x", "authority", "control")
    assert keys.parse("trustpatrol/@v1/x/authority/trust") == keys.KeyInfo("x", "authority", "trust")
    assert keys.parse("trustpatrol/@v1/x/alive/r3") == keys.KeyInfo("x", "r3", "alive")


@pytest.mark.parametrize(
    "key",
    [
        "",
        "trustpatrol/@v2/run1/from/r1/visit",
        "other/@v1/run1/from/r1/visit",
        "trustpatrol/@v1/run1",
        "trustpatrol/@v1/run1/from/r1",
        "trustpatrol/@v1/run1/from/r1/teleport",
        "trustpatrol/@v1/run1/from/r1/ready",
        "trustpatrol/@v1/run1/from/*/visit",
        "trustpatrol/@v1/run1/from/r1/to/r2/visit",
        "trustpatrol/@v1/run1/from/r1/at/r2/task",
        "trustpatrol/@v1/run1/authority/secrets",
        "trustpatrol/@v1/run1/alive/r1/extra",
        "trustpatrol/@v1/run1/from/r1/visit/extra",
        "trustpatrol/@v1//from/r1/visit",
    ],
)
def test_keys_parse_rejects_keys_outside_the_scheme(key: str) -> None:
    with pytest.raises(ValueError):
        keys.parse(key)


@pytest.mark.parametrize("bad", ["", "a/b", "r*", "$x", "a#", "q?", "@v1"])
def test_keys_reject_bad_ids(bad: str) -> None:
    with pytest.raises(ValueError):
        keys.visit(bad, "r1")
    with pytest.raises(ValueError):
        keys.visit("run1", bad)
    with pytest.raises(ValueError):
        keys.direct("run1", "r1", bad, "task")
    with pytest.raises(ValueError):
        keys.publications("run1", bad)


def test_keys_reject_unknown_kinds() -> None:
    with pytest.raises(ValueError):
        keys.direct(RUN, "r1", "r2", "visit")
    with pytest.raises(ValueError):
        keys.all_from(RUN, "task")
    with pytest.raises(ValueError):
        keys.broadcast(RUN, "r1", "ready")


def test_keys_round_trip() -> None:
    for kind in sorted(keys.BROADCAST_KINDS):
        assert keys.parse(keys.broadcast(RUN, "r2", kind)) == keys.KeyInfo(RUN, "r2", kind)
    for kind in sorted(keys.QUERY_KINDS):
        assert keys.parse(keys.authority_query(RUN, kind)) == keys.KeyInfo(RUN, "authority", kind)
    for kind in sorted(keys.DIRECT_KINDS):
        assert keys.parse(keys.direct(RUN, "r2", "r3", kind)) == keys.KeyInfo(RUN, "r2", kind, "r3")


def test_robot_subscriptions_per_strategy() -> None:
    central = keys.subscriptions(RUN, "r1", policy_for("central"))
    assert sorted(central) == sorted([
        f"{P}/from/authority/control", f"{P}/from/authority/assignment",
        f"{P}/from/*/to/r1/task", f"{P}/from/*/to/r1/ack",
    ])
    local = keys.subscriptions(RUN, "r1", policy_for("local"))
    # a local monitor hears its neighbours' visits and watermarks
    assert sorted(local) == sorted([*central, f"{P}/from/*/visit", f"{P}/from/*/heartbeat"])


def test_no_robot_subscribes_to_what_only_the_authority_is_sent() -> None:
    for policy in POLICIES.values():
        subs = keys.subscriptions(RUN, "r3", policy)
        assert f"{P}/from/*/to/r3/assist" not in subs  # assist is only ever addressed to the authority
        assert f"{P}/from/*/to/r3/resend" not in subs
        assert f"{P}/from/*/observation" not in subs and f"{P}/from/*/pose" not in subs


def test_authority_subscriptions() -> None:
    for policy in POLICIES.values():
        assert sorted(keys.subscriptions(RUN, "authority", policy)) == sorted([
            f"{P}/from/*/visit", f"{P}/from/*/heartbeat", f"{P}/from/*/observation", f"{P}/from/*/to/*/task",
            f"{P}/from/*/to/authority/assist", f"{P}/from/*/to/authority/ack", f"{P}/from/*/to/authority/resend",
        ])


def test_every_subscription_hears_only_keys_of_the_table() -> None:
    # each subscribed pattern, with its wildcards filled in, parses to a kind the table routes to that process
    for me in ("authority", "r2"):
        for policy in POLICIES.values():
            for pattern in keys.subscriptions(RUN, me, policy):
                info = keys.parse(pattern.replace("/*/", "/r9/"))
                to = info.receiver if info.receiver != "r9" else None
                assert channels.hears(me, info.kind, policy, to=to), (me, policy.name, pattern)


def test_publications_stay_under_the_own_prefix() -> None:
    robot = keys.publications(RUN, "r4")
    assert all(k.startswith(f"{P}/from/r4/") for k in robot)
    assert f"{P}/from/r4/to/authority/assist" in robot and f"{P}/from/r4/to/*/task" in robot
    assert f"{P}/from/r4/to/authority/resend" in robot
    assert not any(k.endswith(("/control", "/assignment")) for k in robot)  # the authority's broadcasts
    authority = keys.publications(RUN, "authority")
    assert sorted(authority) == sorted([keys.control(RUN), keys.assignment(RUN), f"{P}/from/authority/to/*/task",
                                        f"{P}/from/authority/to/*/ack", f"{P}/from/authority/trust_report"])


def test_asks_served_tokens_followed() -> None:
    assert keys.asks(RUN, "r1") == [keys.trust_query(RUN), keys.assist_claim(RUN)]
    assert keys.asks(RUN, "authority") == []
    assert keys.served(RUN, "authority") == [keys.trust_query(RUN), keys.assist_claim(RUN)]
    assert keys.served(RUN, "r1") == []
    assert keys.tokens(RUN, "r1") == [keys.alive(RUN, "r1")]
    assert keys.tokens(RUN, "authority") == [keys.alive(RUN, "authority")]
    assert keys.followed(RUN, "authority") == [keys.alive_all(RUN)]
    assert keys.followed(RUN, "r1") == []
