"""A bounded, append-only table with read cursors: the live feed's histories.

Rows are appended; once a quarter more than ``maxlen`` are held, the oldest go down to ``maxlen`` (in
chunks, so trimming is cheap).
A reader keeps a cursor (the count of rows appended before its last read) and asks for what came since;
a reader whose cursor points at trimmed rows has lost data and must start again from a snapshot.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


class ColumnLog:
    """Rows of ``width`` values, the newest ``maxlen`` (and up to a quarter more) kept, read as columns."""

    def __init__(self, width: int, maxlen: int) -> None:
        if width < 1 or maxlen < 1:
            raise ValueError(f"ColumnLog: width {width} and maxlen {maxlen} must be positive")
        self.width = width
        self.maxlen = maxlen
        self._rows: list[Sequence[Any]] = []
        self._base = 0  # rows trimmed so far

    @property
    def total(self) -> int:
        """Rows appended since the start (kept or trimmed): the cursor of a reader that has read everything."""
        return self._base + len(self._rows)

    @property
    def base(self) -> int:
        """Rows trimmed so far: a cursor below this has lost data."""
        return self._base

    def __len__(self) -> int:
        return len(self._rows)

    def append(self, row: Sequence[Any]) -> None:
        """Add one row of :attr:`width` values."""
        if len(row) != self.width:
            raise ValueError(f"ColumnLog: a row of {len(row)} values, expected {self.width}")
        self._rows.append(row)
        if len(self._rows) >= self.maxlen + max(1, self.maxlen // 4):
            cut = len(self._rows) - self.maxlen
            del self._rows[:cut]
            self._base += cut

    def last(self) -> Sequence[Any] | None:
        """The newest row, or None."""
        return self._rows[-1] if self._rows else None

    def lost(self, cursor: int) -> bool:
        """Whether a reader at ``cursor`` missed rows that were trimmed."""
        return cursor < self._base

    def rows(self, cursor: int = 0) -> list[list[Any]]:
        """The rows appended after ``cursor`` that are still kept."""
        return [list(row) for row in self._rows[max(0, cursor - self._base):]]

    def since(self, cursor: int = 0) -> list[list[Any]]:
        """The rows appended after ``cursor`` that are still kept, as :attr:`width` columns."""
        rows = self._rows[max(0, cursor - self._base):]
        if not rows:
            return [[] for _ in range(self.width)]
        return [list(column) for column in zip(*rows)]
