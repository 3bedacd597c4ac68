"""The one wire schema of trustpatrol: tagged msgspec Structs encoded as MessagePack.

Every message derives from :class:`Message` (``sender``, ``seq``, ``t``) and carries an explicit,
stable, short tag in the ``type`` field, so a single :data:`AnyMessage` union decodes any of them.
Rules for changing this module (msgspec "Schema evolution"):

* never change or reuse a tag, never rename, retype or remove a field; a type nothing sends is removed
  with its tag retired (:data:`RETIRED_TAGS`: decoding it gives "unknown type");
* new fields go at the end of a Struct and always have a default;
* unknown fields are ignored on decode (``forbid_unknown_fields=False``), so an older process can read
  a newer peer's messages and vice versa;
* no numpy values in wire types: plain ``int``, ``float``, ``str``, ``bool``, lists and tuples.

Constraints are declared with :class:`msgspec.Meta` and enforced by the decoder only (msgspec does not
validate on construction): a receiver rejects negative, NaN or infinite times, empty or malformed ids and
negative node ids with :class:`MessageDecodeError`.
"""

from __future__ import annotations

import sys
from types import MappingProxyType
from typing import Annotated, Any, Mapping, TypeVar, Union

import msgspec

from trustpatrol.common.wire.decode_errors import MessageDecodeError, classify

__all__ = [
    "ID_PATTERN", "RETIRED_TAGS", "Message", "VisitReport", "Heartbeat", "Ack", "Observed", "TrustObservation",
    "TrustQuery", "TrustEntry", "TrustAnswer", "TrustReport", "TransitionEntry", "MoveEntry", "ReassignTask",
    "ReturnAllTasks", "TourTask", "AssistingNeighbour", "AssistClaim", "AssistGrant", "Assignment", "RunStart", "Pose",
    "JoinRequest", "Welcome",
    "SEQ_STRIDE", "AnyMessage", "TAGS", "MessageDecodeError", "encode", "decode", "decode_as", "to_builtins",
]

#: Tags of removed types, never to be reused for another meaning.
RETIRED_TAGS = frozenset({"run_stop", "ready"})

ID_PATTERN = r"^[A-Za-z0-9_.-]+$"
"""Pattern of every id on the wire (robots ``r1``..``rN``, ``authority``, run ids)."""

_FMAX = sys.float_info.max  # msgspec bounds must be finite: le=max float rejects +inf (and NaN)

Id = Annotated[str, msgspec.Meta(min_length=1, max_length=64, pattern=ID_PATTERN)]
OptionalId = Annotated[str, msgspec.Meta(max_length=64, pattern=r"^[A-Za-z0-9_.-]*$")]  # "" = none
NodeId = Annotated[int, msgspec.Meta(ge=0)]
Count = Annotated[int, msgspec.Meta(ge=0)]
SimTime = Annotated[float, msgspec.Meta(ge=0.0, le=_FMAX)]  # sim seconds, finite, >= 0
Finite = Annotated[float, msgspec.Meta(ge=-_FMAX, le=_FMAX)]  # any finite float (NaN fails both bounds)
PositiveFinite = Annotated[float, msgspec.Meta(gt=0.0, le=_FMAX)]
Unit = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]  # a probability
Text = Annotated[str, msgspec.Meta(max_length=256)]  # free-form short text (reasons, states)


class Message(msgspec.Struct, frozen=True, tag_field="type", forbid_unknown_fields=False):
    """Base of every wire message (never sent itself).

    Attributes:
        sender: id of the sending process (``r3``, ``authority``, ...).
        seq: per-sender sequence number, >= 0; ``(sender, seq)`` identifies a message for :class:`Ack`.
        t: sim time in seconds at which the message was produced, finite and >= 0.
    """

    sender: Id
    seq: Count
    t: SimTime


class VisitReport(Message, tag="visit"):
    """The sender visited ``node`` at time ``t``.

    Attributes:
        node: the visited node.
        index: how many visits the sender reported before this one (0 for its first): a receiver that
            holds visits ``0 .. index - 1`` knows it has every earlier one (``common/model/watermarks.py``).
        watermark: the sender's promise that every visit it will report later is stamped at or after this
            sim time (the arrival of the leg it started at ``t``); 0 = no promise beyond ``t``.
    """

    node: NodeId
    index: Count = 0
    watermark: SimTime = 0.0


class Heartbeat(Message, tag="heartbeat"):
    """A watermark without a visit: the sender has reported ``visits`` visits, and every later one will be
    stamped at or after ``watermark`` (sent by a robot that has had nothing to report for a while).

    Attributes:
        state: free text about the sender (kept from the retired liveness heartbeat of the same tag).
        visits: how many visits the sender has reported so far.
        watermark: as in :class:`VisitReport`.
    """

    state: Text = ""
    visits: Count = 0
    watermark: SimTime = 0.0


class Ack(Message, tag="ack"):
    """Acknowledges the message ``(of_sender, of_seq)``; ``hole``: 1 + the index of the acknowledged robot's
    earliest visit the authority lacks while it holds a later one (0: none; ``agents/core/window_push.py``)."""

    of_sender: Id
    of_seq: Count
    hole: Count = 0


class Observed(msgspec.Struct, frozen=True, forbid_unknown_fields=False):
    """One more observation of a :class:`TrustObservation`'s check (sender, time and dimension: the parent's)."""

    subject: Id
    positive: bool
    weight: PositiveFinite = 1.0


class TrustObservation(Message, tag="observation"):
    """One positive (alpha) or negative (beta) observation of ``subject`` for the trust model; ``more``: the
    same check's others, applied after it in order (one message per check, not one per observed node)."""

    subject: Id
    positive: bool
    weight: PositiveFinite = 1.0
    dimension: Annotated[str, msgspec.Meta(min_length=1, max_length=64)] = "refresh"
    more: list[Observed] = []

    def each(self) -> list[TrustObservation]:
        """This observation and each of ``more``, alone (the same sender, seq, time and dimension), in order."""
        return [msgspec.structs.replace(self, more=[]) if self.more else self,
                *(msgspec.structs.replace(self, subject=m.subject, positive=m.positive, weight=m.weight, more=[])
                  for m in self.more)]


class TrustQuery(Message, tag="trust_query"):
    """Asks the trust authority for the trust records of ``subjects`` (empty = all robots)."""

    subjects: list[Id] = []


class TrustEntry(msgspec.Struct, frozen=True, forbid_unknown_fields=False):
    """One robot's trust record inside a :class:`TrustAnswer` (not a message by itself).

    Attributes:
        robot: the robot this record is about.
        alpha: positive evidence (prior 1), > 0.
        beta: negative evidence (prior 1), > 0.
        tau: expected trust alpha / (alpha + beta).
        gamma: confidence, the Beta(alpha, beta) mass within tau +- eps.
        trusted: membership of the trusted set T (False = in the untrusted set).
        assisted_by: robots currently annotated as assisting this robot.
        nodes: nodes currently owned by this robot.
    """

    robot: Id
    alpha: PositiveFinite
    beta: PositiveFinite
    tau: Unit
    gamma: Unit
    trusted: bool
    assisted_by: list[Id] = []
    nodes: list[NodeId] = []


class TrustAnswer(Message, tag="trust_answer"):
    """The trust authority's answer to a :class:`TrustQuery`."""

    entries: list[TrustEntry]


class ReassignTask(Message, tag="reassign"):
    """``node`` moves from ``from_robot`` to ``to_robot``."""

    node: NodeId
    from_robot: Id
    to_robot: Id
    reason: Text = ""


class ReturnAllTasks(Message, tag="return_all"):
    """The original tasks ``nodes`` of owner ``robot`` return to it."""

    robot: Id
    nodes: list[NodeId]


class TourTask(Message, tag="tour"):
    """Robot ``robot``'s whole route. ``tour`` non-empty: a closed tour shared with others; drive to its first node,
    leave it at ``depart`` and follow its order (``own``: its share of the owner table). Empty: patrol ``own``."""

    robot: Id
    tour: list[NodeId]
    own: list[NodeId]
    depart: SimTime = 0.0


class AssistingNeighbour(Message, tag="assisting"):
    """The sender assists ``assisted`` by patrolling ``node`` (``active=False``: assistance ended)."""

    assisted: Id
    node: NodeId
    active: bool = True


class AssistClaim(Message, tag="assist_claim"):
    """The sender asks the authority for the right to assist ``assisted`` at ``node`` (local coordination);
    stamped with the time of the trust query it follows. ``declined``: the sender's answer made ``assisted`` its
    choice but it takes no node (no claim: a later claimant need not wait for one; ``node`` is then 0)."""

    assisted: Id
    node: NodeId
    declined: bool = False


class AssistGrant(Message, tag="assist_grant"):
    """The authority's answer to an :class:`AssistClaim`; ``holder`` is the robot holding the right ("" = none)."""

    assisted: Id
    node: NodeId
    granted: bool
    holder: OptionalId = ""


class Assignment(Message, tag="assignment"):
    """The authority's current owner table as ``(node, robot)`` pairs, with a monotonic ``version``."""

    owners: list[tuple[NodeId, Id]]
    version: Count


class RunStart(Message, tag="run_start"):
    """Starts a run: sim time 0 is ``epoch_wall`` (unix seconds); sim runs ``time_scale`` x wall time."""

    run_id: Id
    epoch_wall: Finite
    time_scale: PositiveFinite
    duration_s: PositiveFinite
    strategy: Annotated[str, msgspec.Meta(min_length=1, max_length=64)]


class TransitionEntry(msgspec.Struct, frozen=True, forbid_unknown_fields=False):
    """A change of trust membership inside a :class:`TrustReport` (``to_trusted`` True: back to trusted)."""

    t: SimTime
    robot: Id
    to_trusted: bool
    tau: Unit
    gamma: Unit


class MoveEntry(msgspec.Struct, frozen=True, forbid_unknown_fields=False):
    """A node move inside a :class:`TrustReport`: ``node`` from ``from_robot`` to ``to_robot`` for ``reason``."""

    t: SimTime
    node: NodeId
    from_robot: OptionalId
    to_robot: Id
    reason: Text


class TrustReport(Message, tag="trust_report"):
    """The authority's view each patrol period, for observers (the dashboard): every robot's trust record,
    the membership changes and node moves since the previous report, and the team's running max M_k^R."""

    entries: list[TrustEntry]
    transitions: list[TransitionEntry] = []
    reassignments: list[MoveEntry] = []
    running_max_s: Annotated[float, msgspec.Meta(ge=0.0, le=_FMAX)] | None = None


class Pose(Message, tag="pose"):
    """The sender's pose in the map frame: metres and radians."""

    x: Finite
    y: Finite
    theta: Finite


#: Sequence numbers one incarnation of a robot may use: incarnation ``i`` stamps from ``i x SEQ_STRIDE`` on, so a
#: robot restarted mid-run never reuses a (sender, seq) pair of its previous life (see :class:`Welcome`).
SEQ_STRIDE = 1 << 40


class JoinRequest(Message, tag="join"):
    """A robot process asks its deployment's authority for its run (``seq`` and ``t`` 0: it knows neither yet)."""

    host: Text = ""


class Welcome(Message, tag="welcome"):
    """The answer to a :class:`JoinRequest` (``authority/core/joins.py`` says what each field holds).

    The run, the effective ``scenario`` (JSON) and graph file, the robot's ``incarnation`` and ``first_seq``, its
    current ``nodes``, the node of its latest reported visit, the RunStart once announced, or an ``error``.
    Every authority message with a seq below the Welcome's own is reflected in it.
    """

    run_id: Id
    incarnation: Count
    first_seq: Count
    scenario: bytes
    nodes: list[NodeId] = []
    at_node: NodeId | None = None
    run_start: RunStart | None = None
    map_name: Text = ""
    map_file: bytes = b""
    error: Text = ""


AnyMessage = Union[
    VisitReport, Heartbeat, Ack, TrustObservation, TrustQuery, TrustAnswer, ReassignTask, ReturnAllTasks, TourTask,
    AssistingNeighbour, AssistClaim, AssistGrant, Assignment, TrustReport, RunStart, Pose, JoinRequest, Welcome,
]

_TYPES: tuple[type[Message], ...] = AnyMessage.__args__  # type: ignore[attr-defined]


def _build_tags() -> Mapping[str, type[Message]]:
    tags: dict[str, type[Message]] = {}
    for cls in _TYPES:
        tag = cls.__struct_config__.tag
        if not isinstance(tag, str) or tag in tags or tag == cls.__name__ or tag in RETIRED_TAGS:
            raise RuntimeError(f"messages: {cls.__name__} needs its own explicit string tag, got {tag!r}")
        tags[tag] = cls
    return MappingProxyType(tags)


TAGS: Mapping[str, type[Message]] = _build_tags()
"""Wire tag -> message class (read-only)."""

_ENCODER = msgspec.msgpack.Encoder()
_DECODER = msgspec.msgpack.Decoder(AnyMessage)

M = TypeVar("M", bound=Message)


def encode(msg: Message) -> bytes:
    """Encodes a message to MessagePack bytes (no validation: constraints are checked on decode)."""
    return _ENCODER.encode(msg)


def decode(data: bytes | bytearray | memoryview) -> AnyMessage:
    """Decodes and validates one message of any type.

    Args:
        data: MessagePack bytes as produced by :func:`encode`.

    Returns:
        The message, an instance of one of the :data:`TAGS` classes.

    Raises:
        MessageDecodeError: the bytes are not a valid message (see its ``reason``).
        TypeError: ``data`` is not bytes-like.
    """
    try:
        return _DECODER.decode(data)
    except msgspec.ValidationError as err:
        raise classify(err) from None
    except msgspec.DecodeError as err:
        raise MessageDecodeError("not msgpack", str(err)) from None


def decode_as(data: bytes | bytearray | memoryview, cls: type[M]) -> M:
    """Decodes a message that must be of type ``cls``.

    Raises:
        MessageDecodeError: invalid message, or a valid one of another type (``reason == "wrong type"``).
        TypeError: ``cls`` is not one of the wire types.
    """
    if cls not in _TYPES:
        raise TypeError(f"decode_as: {cls!r} is not a wire message type")
    msg = decode(data)
    if not isinstance(msg, cls):
        raise MessageDecodeError(
            "wrong type", f"expected {cls.__struct_config__.tag!r}, got {msg.__struct_config__.tag!r}"
        )
    return msg


def to_builtins(msg: Message) -> dict[str, Any]:
    """The message as a plain dict (with its ``type`` tag) for logs and JSON."""
    return msgspec.to_builtins(msg)
