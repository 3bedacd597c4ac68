"""The errors of the refresh tracker and the trust model.

A module of their own, kept interpreted in the compiled build (``trustpatrol._native``): an error that is also a
``KeyError`` subclasses two built-in types, which a mypyc class cannot.
"""

from __future__ import annotations


class RefreshError(ValueError):
    """Bad input to the refresh tracker."""


class UnknownNodeError(RefreshError, KeyError):
    """A node id that the tracker does not hold."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class OutOfOrderVisitError(RefreshError):
    """A visit or query time earlier than recorded history."""


class TrustError(ValueError):
    """Bad input to the trust model."""


class UnknownRobotError(TrustError, KeyError):
    """A robot id that the ledger does not hold."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""
