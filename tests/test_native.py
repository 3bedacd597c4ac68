"""The compiled build's guard (trustpatrol/_native.py): a compiled module whose source changed runs from the source."""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from trustpatrol import _native


def _package(root: Path, name: str, value: str) -> Path:
    package = root / name
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "mod.py").write_text(f"VALUE = {value!r}\n")
    return package


def _manifest(here: Path, module: str, source: Path, text: str | None = None) -> None:
    data = (text or source.read_text()).encode()
    entry = {"source": os.path.relpath(source, here), "sha256": hashlib.sha256(data).hexdigest()}
    (here / _native.MANIFEST).write_text(json.dumps({module: entry}))


@pytest.fixture
def isolated_imports(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    # without this checkout's own finder: a checkout whose build is stale has one, and the tests install theirs
    monkeypatch.setattr(sys, "meta_path", [f for f in sys.meta_path if not isinstance(f, _native._SourceFinder)])
    monkeypatch.setattr(sys, "path", list(sys.path))
    before = set(sys.modules)
    yield
    for name in set(sys.modules) - before:
        del sys.modules[name]


def test_no_manifest_is_the_pure_install(tmp_path: Path) -> None:
    assert _native.state(str(tmp_path)) == "pure"


def test_a_changed_source_makes_the_build_stale(tmp_path: Path) -> None:
    here = tmp_path / "trustpatrol"
    here.mkdir()
    source = _package(tmp_path, "pkg", "old").joinpath("mod.py")
    _manifest(here, "pkg.mod", source)
    assert _native.state(str(here)) == "compiled"
    source.write_text("VALUE = 'new'\n")
    assert _native.state(str(here)) == "stale"
    assert _native.stale_sources(json.loads((here / _native.MANIFEST).read_text()), str(here)) == ["pkg.mod"]
    source.unlink()
    assert _native.state(str(here)) == "stale"


def test_a_stale_build_runs_the_sources_and_says_so_once(tmp_path: Path, isolated_imports: None,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    here = tmp_path / "trustpatrol"
    here.mkdir()
    source = _package(tmp_path / "checkout", "stalepkg", "edited").joinpath("mod.py")
    _manifest(here, "stalepkg.mod", source, text="VALUE = 'as compiled'\n")
    _package(tmp_path / "shadow", "stalepkg", "compiled")  # what Python would load first, as it would a .so
    sys.path.insert(0, str(tmp_path / "shadow"))
    _native.use_current_sources(str(here))
    _native.use_current_sources(str(here))
    assert importlib.import_module("stalepkg.mod").VALUE == "edited"
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "stalepkg.mod" in err and "make compiled" in err


def test_a_current_build_is_left_alone(tmp_path: Path, isolated_imports: None) -> None:
    here = tmp_path / "trustpatrol"
    here.mkdir()
    source = _package(tmp_path / "checkout", "currentpkg", "compiled").joinpath("mod.py")
    _manifest(here, "currentpkg.mod", source)
    finders = list(sys.meta_path)
    _native.use_current_sources(str(here))
    assert sys.meta_path == finders


@pytest.mark.parametrize("text", ["{not json", "[]", '{"m": {"source": 1}}'])
def test_an_unreadable_manifest_is_one_clear_error(tmp_path: Path, text: str) -> None:
    (tmp_path / _native.MANIFEST).write_text(text)
    with pytest.raises(ImportError, match=r"_compiled_sources.json: not a manifest"):
        _native.state(str(tmp_path))


def test_the_compiled_modules_exist() -> None:
    for module in _native.COMPILED:
        assert importlib.util.find_spec(module) is not None, module
