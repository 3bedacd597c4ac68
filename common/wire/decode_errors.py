"""Why bytes are not a valid message: :class:`MessageDecodeError` and its reason from msgspec's error (pure).

Split from ``messages.py`` (which re-exports the error) to keep that module under the size limit.
"""

from __future__ import annotations

import re

import msgspec

__all__ = ["MessageDecodeError", "classify"]


class MessageDecodeError(ValueError):
    """Bytes that are not a valid message.

    Attributes:
        reason: short machine-friendly cause: ``"not msgpack"``, ``"not a message"`` (valid msgpack but not
            a map), ``"unknown type"`` (missing or unknown tag), ``"invalid field: <path>"`` or
            ``"wrong type"`` (from :func:`decode_as`).
        detail: the underlying decoder's message.
    """

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason} ({detail})" if detail else reason)
        self.reason = reason
        self.detail = detail


_AT = re.compile(r"^(?P<body>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.DOTALL)
_MISSING = re.compile(r"^Object missing required field `(?P<field>[^`]*)`$")


def classify(err: msgspec.ValidationError) -> MessageDecodeError:
    """The :class:`MessageDecodeError` of a msgspec validation error (its reason from the error's path)."""
    text = str(err)
    m = _AT.match(text)
    body, path = (m.group("body"), m.group("path") or "") if m else (text, "")
    missing = _MISSING.match(body)
    if missing:
        path = f"{path}.{missing.group('field')}"
    if path == ".type":
        return MessageDecodeError("unknown type", text)
    if not path:
        return MessageDecodeError("not a message", text)
    return MessageDecodeError(f"invalid field: {path.lstrip('.')}", text)
