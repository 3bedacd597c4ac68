"""The commands keep OpenBLAS to one thread unless the user chose a number (common/runtime/blas_threads.py)."""

from __future__ import annotations

import os

import pytest

from trustpatrol import cli
from trustpatrol.common.runtime.blas_threads import one_blas_thread


def test_one_thread_unless_set(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    one_blas_thread()
    assert os.environ["OPENBLAS_NUM_THREADS"] == "1"
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "4")
    one_blas_thread()
    assert os.environ["OPENBLAS_NUM_THREADS"] == "4"


def test_the_command_sets_it_before_it_builds_its_parser(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[str | None] = []

    def interrupted() -> None:  # the parser imports the sub-commands, and with them numpy
        seen.append(os.environ.get("OPENBLAS_NUM_THREADS"))
        raise KeyboardInterrupt

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(["run"]) == 130
    assert seen == ["1"]
