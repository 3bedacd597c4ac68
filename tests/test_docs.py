"""docs/architecture.md shows the channel table as the code has it."""

from __future__ import annotations

from pathlib import Path

from trustpatrol.common.wire import channels

DOC = Path(__file__).resolve().parents[1] / "docs" / "architecture.md"


def test_architecture_doc_holds_the_current_channel_table() -> None:
    table = channels.markdown_table().strip()
    assert table in DOC.read_text(), ("docs/architecture.md's channel table is stale: paste "
                                      "`python -c 'from trustpatrol.common.wire import channels; "
                                      "print(channels.markdown_table())'`")
    assert table.count("\n") >= len(channels.CHANNELS) + 1
