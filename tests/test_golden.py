"""The in-process driver still produces the recorded golden outputs, byte for byte.

The fingerprints in ``tests/golden/manifest.json`` were recorded before a behaviour-preserving
refactor; a deliberate change of behaviour regenerates them (``python -m tests.golden.record``) in
its own commit.
"""

from __future__ import annotations

import json

import pytest

from tests.golden import record

pytestmark = pytest.mark.slow  # 32 whole in-process runs


@pytest.fixture(scope="module")
def expected() -> dict:
    return json.loads(record.MANIFEST.read_text())


def test_manifest_covers_every_case(expected: dict) -> None:
    assert set(expected) == set(record.cases())
    assert all(len(prints) >= 10 for prints in expected.values())


@pytest.mark.parametrize("name", sorted(record.cases()))
def test_run_matches_golden(name: str, expected: dict, tmp_path) -> None:
    actual = {name: record.fingerprint(name, record.cases()[name], tmp_path)}
    assert record.differences({name: expected[name]}, actual) == []
