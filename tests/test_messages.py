"""Tests of the wire schema: round trips, stable tags and rejection of invalid input."""

from __future__ import annotations

import json
import math
import random
from typing import Any

import msgspec
import pytest

from trustpatrol.common.wire import messages as m

# The tags of the spec (the brief), not read back from the code: changing one breaks the wire.
SPEC_TAGS = {
    "visit": m.VisitReport,
    "heartbeat": m.Heartbeat,
    "ack": m.Ack,
    "observation": m.TrustObservation,
    "trust_query": m.TrustQuery,
    "trust_answer": m.TrustAnswer,
    "reassign": m.ReassignTask,
    "return_all": m.ReturnAllTasks,
    "tour": m.TourTask,
    "assisting": m.AssistingNeighbour,
    "assist_claim": m.AssistClaim,
    "assist_grant": m.AssistGrant,
    "assignment": m.Assignment,
    "trust_report": m.TrustReport,
    "run_start": m.RunStart,
    "pose": m.Pose,
    "join": m.JoinRequest,
    "welcome": m.Welcome,
}

H = {"sender": "r1", "seq": 7, "t": 12.5}  # a valid header

SAMPLES: list[m.Message] = [
    m.VisitReport(**H, node=3),
    m.VisitReport(**H, node=3, index=4, watermark=30.25),
    m.Heartbeat(**H, visits=5, watermark=12.5),
    m.Ack(**H, of_sender="authority", of_seq=41),
    m.TrustObservation(**H, subject="r3", positive=False),
    m.TrustObservation(**H, subject="r3", positive=True, weight=0.5, dimension="refresh"),
    m.TrustQuery(**H),
    m.TrustQuery(**H, subjects=["r2", "r3"]),
    m.TrustAnswer(
        **H,
        entries=[
            m.TrustEntry("r3", 2.0, 11.0, 2.0 / 13.0, 0.91, False, assisted_by=["r1"], nodes=[8, 9, 10]),
            m.TrustEntry("r1", 12.0, 1.0, 12.0 / 13.0, 0.95, True),
        ],
    ),
    m.TrustAnswer(**H, entries=[]),
    m.ReassignTask(**H, node=9, from_robot="r3", to_robot="r1", reason="untrusted"),
    m.ReturnAllTasks(**H, robot="r3", nodes=[8, 9, 10, 11]),
    m.TourTask(**H, robot="r2", tour=[4, 5, 1, 0], own=[4, 5], depart=80.5),
    m.TourTask(**H, robot="r3", tour=[], own=[9]),
    m.AssistingNeighbour(**H, assisted="r3", node=9),
    m.AssistingNeighbour(**H, assisted="r3", node=9, active=False),
    m.AssistClaim(**H, assisted="r3", node=9),
    m.AssistGrant(**H, assisted="r3", node=9, granted=False, holder="r2"),
    m.AssistGrant(**H, assisted="r3", node=9, granted=True),
    m.Assignment(**H, owners=[(0, "r1"), (1, "r1"), (8, "r3")], version=3),
    m.TrustReport(**H, entries=[m.TrustEntry(robot="r3", alpha=1.0, beta=12.0, tau=1 / 13, gamma=0.9, trusted=False)],
                  transitions=[m.TransitionEntry(t=600.0, robot="r3", to_trusted=False, tau=1 / 13, gamma=0.9)],
                  reassignments=[m.MoveEntry(t=600.0, node=10, from_robot="r3", to_robot="r2", reason="untrusted")],
                  running_max_s=180.5),
    m.RunStart(**H, run_id="run-20240101.1", epoch_wall=1.7e9, time_scale=60.0, duration_s=1800.0, strategy="central"),
    m.Pose(**H, x=-1.5, y=20.25, theta=-3.1),
    m.JoinRequest(**H, host="robot-3.lan"),
    m.Welcome(**H, run_id="run-1", incarnation=0, first_seq=0, scenario=b"{}"),
    m.Welcome(**H, run_id="run-1", incarnation=2, first_seq=2 * m.SEQ_STRIDE, scenario=b'{"seed": 1}', nodes=[8, 9],
              at_node=9, run_start=m.RunStart(**H, run_id="run-1", epoch_wall=1.7e9, time_scale=60.0,
                                              duration_s=1800.0, strategy="central"),
              map_name="grid.graph", map_file=b"3\n"),
]


def raw(tag: str, **fields: Any) -> bytes:
    """A message encoded by hand, as a plain msgpack map (independent of the module's encoder)."""
    return msgspec.msgpack.encode({"type": tag, **H, **fields})


def test_samples_cover_every_type() -> None:
    assert {type(s) for s in SAMPLES} == set(SPEC_TAGS.values())


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda s: type(s).__name__)
def test_round_trip(msg: m.Message) -> None:
    data = m.encode(msg)
    assert isinstance(data, bytes)
    back = m.decode(data)
    assert type(back) is type(msg)
    assert back == msg
    assert m.decode_as(data, type(msg)) == msg


def test_tags_are_the_spec_tags() -> None:
    assert dict(m.TAGS) == SPEC_TAGS
    assert len(set(SPEC_TAGS.values())) == len(SPEC_TAGS)


@pytest.mark.parametrize("tag", ["run_stop", "ready"])
def test_retired_tags_decode_as_unknown_and_are_never_reused(tag: str) -> None:
    assert tag in m.RETIRED_TAGS and tag not in m.TAGS
    with pytest.raises(m.MessageDecodeError) as info:
        m.decode(raw(tag))
    assert info.value.reason == "unknown type"


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda s: type(s).__name__)
def test_tag_on_the_wire(msg: m.Message) -> None:
    plain = msgspec.msgpack.decode(m.encode(msg))
    expected = next(tag for tag, cls in SPEC_TAGS.items() if cls is type(msg))
    assert plain["type"] == expected
    assert plain["sender"] == msg.sender and plain["seq"] == msg.seq and plain["t"] == msg.t


def test_tags_is_read_only() -> None:
    with pytest.raises(TypeError):
        m.TAGS["visit"] = m.Ack  # type: ignore[index]


def test_hand_encoded_message_decodes() -> None:
    msg = m.decode(raw("visit", node=4))
    assert msg == m.VisitReport(sender="r1", seq=7, t=12.5, node=4)


def test_integer_time_accepted_as_float() -> None:
    msg = m.decode(msgspec.msgpack.encode({"type": "visit", "sender": "r1", "seq": 0, "t": 3, "node": 0}))
    assert msg.t == 3.0 and isinstance(msg.t, float)


def test_newer_peer_extra_field_is_ignored() -> None:
    msg = m.decode(raw("visit", node=4, confidence=0.9))
    assert msg == m.VisitReport(**H, node=4)


def test_older_peer_missing_defaulted_fields_get_defaults() -> None:
    msg = m.decode(raw("observation", subject="r3", positive=True))
    assert isinstance(msg, m.TrustObservation)
    assert msg.weight == 1.0 and msg.dimension == "refresh"
    grant = m.decode(raw("assist_grant", assisted="r3", node=2, granted=True))
    assert grant.holder == ""


@pytest.mark.parametrize(
    "data",
    [b"", b"\xc1", b"\xff\xff\xff", b"\x93\x01\x02", b"\x81\xa4type"],
    ids=["empty", "reserved-byte", "junk", "truncated-array", "truncated-map"],
)
def test_garbage_bytes(data: bytes) -> None:
    with pytest.raises(m.MessageDecodeError):
        m.decode(data)


def test_random_garbage_only_raises_decode_error() -> None:
    rng = random.Random(20240601)
    for _ in range(500):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40)))
        with pytest.raises(m.MessageDecodeError):
            m.decode(data)


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda s: type(s).__name__)
def test_every_truncation_rejected(msg: m.Message) -> None:
    data = m.encode(msg)
    for n in range(len(data)):
        with pytest.raises(m.MessageDecodeError) as info:
            m.decode(data[:n])
        assert info.value.reason == "not msgpack"


def test_trailing_bytes_rejected() -> None:
    with pytest.raises(m.MessageDecodeError) as info:
        m.decode(m.encode(SAMPLES[0]) + b"\x00")
    assert info.value.reason == "not msgpack"


@pytest.mark.parametrize(
    "data",
    [
        raw("teleport", node=1),
        raw("VisitReport", node=1),  # a class name is not a tag
        raw("", node=1),
        msgspec.msgpack.encode({**H, "node": 1}),  # no tag at all
        msgspec.msgpack.encode({"type": 5, **H, "node": 1}),
    ],
    ids=["unknown", "class-name", "empty", "missing", "not-a-string"],
)
def test_unknown_type(data: bytes) -> None:
    with pytest.raises(m.MessageDecodeError) as info:
        m.decode(data)
    assert info.value.reason == "unknown type"


@pytest.mark.parametrize("value", [5, [1, 2], "visit", None, 1.5])
def test_msgpack_that_is_not_a_map(value: Any) -> None:
    with pytest.raises(m.MessageDecodeError) as info:
        m.decode(msgspec.msgpack.encode(value))
    assert info.value.reason == "not a message"


BAD_FIELDS = [
    ("visit", {"node": 1, "t": -1.0}, "t"),
    ("visit", {"node": 1, "t": -1e-9}, "t"),
    ("visit", {"node": 1, "t": math.nan}, "t"),
    ("visit", {"node": 1, "t": math.inf}, "t"),
    ("visit", {"node": 1, "t": "0"}, "t"),
    ("visit", {"node": 1, "sender": ""}, "sender"),
    ("visit", {"node": 1, "sender": "r 1"}, "sender"),
    ("visit", {"node": 1, "sender": "r/1"}, "sender"),
    ("visit", {"node": 1, "sender": "r" * 65}, "sender"),
    ("visit", {"node": 1, "sender": 3}, "sender"),
    ("visit", {"node": 1, "seq": -1}, "seq"),
    ("visit", {"node": 1, "seq": "x"}, "seq"),
    ("visit", {"node": 1, "seq": True}, "seq"),
    ("visit", {"node": 1, "seq": 1.0}, "seq"),
    ("visit", {"node": -1}, "node"),
    ("visit", {"node": "3"}, "node"),
    ("visit", {}, "node"),  # missing required field
    ("ack", {"of_sender": "", "of_seq": 1}, "of_sender"),
    ("observation", {"subject": "r3", "positive": 1}, "positive"),
    ("observation", {"subject": "r3", "positive": True, "weight": 0.0}, "weight"),
    ("observation", {"subject": "r3", "positive": True, "weight": math.nan}, "weight"),
    ("observation", {"subject": "r3", "positive": True, "weight": math.inf}, "weight"),
    ("trust_query", {"subjects": "r3"}, "subjects"),
    ("trust_query", {"subjects": ["r3", ""]}, "subjects[1]"),
    (
        "trust_answer",
        {"entries": [{"robot": "r1", "alpha": 0.0, "beta": 1.0, "tau": 0.0, "gamma": 0.0, "trusted": True}]},
        "entries[0].alpha",
    ),
    (
        "trust_answer",
        {"entries": [{"robot": "r1", "alpha": 1.0, "beta": 1.0, "tau": 1.5, "gamma": 0.0, "trusted": True}]},
        "entries[0].tau",
    ),
    ("trust_answer", {"entries": [{"robot": "r1", "alpha": 1.0}]}, "entries[0].beta"),
    ("assignment", {"owners": [[0, "r1"], [1]], "version": 0}, "owners[1]"),
    ("assignment", {"owners": [[-1, "r1"]], "version": 0}, "owners[0][0]"),
    ("run_start", {"run_id": "x", "epoch_wall": 0.0, "time_scale": 0.0, "duration_s": 1.0, "strategy": "naive"},
     "time_scale"),
    ("pose", {"x": math.nan, "y": 0.0, "theta": 0.0}, "x"),
    ("pose", {"x": 0.0, "y": -math.inf, "theta": 0.0}, "y"),
]


@pytest.mark.parametrize("tag,fields,path", BAD_FIELDS)
def test_invalid_field(tag: str, fields: dict[str, Any], path: str) -> None:
    with pytest.raises(m.MessageDecodeError) as info:
        m.decode(raw(tag, **fields))
    assert info.value.reason == f"invalid field: {path}"
    assert "\n" not in str(info.value)


def test_decode_error_is_a_value_error() -> None:
    assert issubclass(m.MessageDecodeError, ValueError)
    with pytest.raises(ValueError):
        m.decode(b"\xc1")


def test_decode_as_wrong_type() -> None:
    data = m.encode(m.VisitReport(**H, node=1))
    with pytest.raises(m.MessageDecodeError) as info:
        m.decode_as(data, m.Ack)
    assert info.value.reason == "wrong type"
    with pytest.raises(m.MessageDecodeError):
        m.decode_as(b"\xc1", m.VisitReport)


def test_decode_as_rejects_non_wire_class() -> None:
    with pytest.raises(TypeError):
        m.decode_as(m.encode(SAMPLES[0]), m.TrustEntry)  # type: ignore[type-var]


def test_to_builtins_is_json_ready() -> None:
    msg = m.ReassignTask(**H, node=9, from_robot="r3", to_robot="r1")
    plain = m.to_builtins(msg)
    assert plain == {
        "type": "reassign", "sender": "r1", "seq": 7, "t": 12.5,
        "node": 9, "from_robot": "r3", "to_robot": "r1", "reason": "",
    }
    assignment = m.to_builtins(m.Assignment(**H, owners=[(0, "r1")], version=1))
    assert json.loads(json.dumps(assignment))["owners"] == [[0, "r1"]]


def test_messages_are_frozen() -> None:
    msg = m.VisitReport(**H, node=1)
    with pytest.raises(AttributeError):
        msg.node = 2  # type: ignore[misc]
