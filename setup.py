"""Build hook for the optional compiled build; the metadata is in ``pyproject.toml``.

``TRUSTPATROL_COMPILE=1`` compiles the modules in ``COMPILED`` with mypyc (``make compiled``; mypy must be
installed, and a C compiler). Without it the package is pure Python, as always. A compiled build writes
``trustpatrol/_compiled_sources.json``, the hash of every source it compiled: ``trustpatrol._native`` runs
the Python sources instead when one of them has changed since (docs/compiled.md).
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import shutil
import tomllib
from importlib.machinery import EXTENSION_SUFFIXES
from pathlib import Path

from setuptools import setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent
STAGE = ROOT / "build" / "mypyc-src"


def _native():
    """``trustpatrol/_native.py`` (the list of compiled modules), loaded without importing the package."""
    spec = importlib.util.spec_from_file_location("_trustpatrol_native", ROOT / "trustpatrol" / "_native.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def package_folder() -> dict[str, str]:
    """Package -> its folder in the repository, from pyproject.toml's ``package-dir`` and ``packages``."""
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    roots = setuptools["package-dir"]
    folders = {}
    for package in setuptools["packages"]:
        root = max((name for name in roots if package == name or package.startswith(name + ".")), key=len)
        folders[package] = str(Path(roots[root], *package[len(root):].split(".")[1:]))
    return folders


NATIVE = _native()
COMPILED, GROUP, MANIFEST = NATIVE.COMPILED, NATIVE.GROUP, NATIVE.MANIFEST


def _stage() -> list[str]:
    """Copies every module under its installed name (``trustpatrol/agents/...``): mypy names a module by its path."""
    shutil.rmtree(STAGE, ignore_errors=True)
    for package, folder in package_folder().items():
        target = STAGE.joinpath(*package.split("."))
        target.mkdir(parents=True, exist_ok=True)
        for source in (ROOT / folder).glob("*.py"):
            shutil.copy2(source, target / source.name)
    return [str(STAGE.joinpath(*module.split(".")).with_suffix(".py")) for module in COMPILED]


def _remove_extensions() -> None:
    """Deletes the in-place extensions and the manifest before a build: a build that fails leaves the pure package,
    and a module no longer in ``COMPILED`` loses its extension (Python would load it before the source)."""
    (ROOT / "trustpatrol" / MANIFEST).unlink(missing_ok=True)
    for folder in package_folder().values():
        for path in (ROOT / folder).iterdir():
            if any(path.name.endswith(suffix) for suffix in EXTENSION_SUFFIXES):
                path.unlink()


class BuildWithManifest(build_ext):
    """``build_ext`` that also writes the manifest of compiled sources beside the group's shared library."""

    def run(self) -> None:
        if self.inplace:
            _remove_extensions()
        super().run()
        library = Path(self.get_ext_fullpath(GROUP + "__mypyc"))
        manifest = {}
        for module in COMPILED:
            compiled = STAGE.joinpath(*module.split(".")).with_suffix(".py")  # the bytes mypyc compiled
            beside = Path(self.get_ext_fullpath(module)).with_name(compiled.name)  # the installed source
            manifest[module] = {"source": os.path.relpath(beside, library.parent),
                                "sha256": hashlib.sha256(compiled.read_bytes()).hexdigest()}
        (library.parent / MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")


def _extensions() -> list:
    if os.environ.get("TRUSTPATROL_COMPILE") != "1":
        return []
    from mypyc.build import mypycify

    flags = ["--ignore-missing-imports", "--follow-imports=silent", "--python-version=3.11"]
    return mypycify(flags + _stage(), opt_level="3", group_name=GROUP, target_dir=str(ROOT / "build" / "mypyc"))


extensions = _extensions()
setup(ext_modules=extensions, cmdclass={"build_ext": BuildWithManifest} if extensions else {})
