"""The built wheel installs one top-level package, ``trustpatrol``, and works outside the repository.

The wheel is built from the checkout, installed without dependencies into a fresh virtual environment
without a pip of its own (the test interpreter's ``pip --python`` installs it; its dependencies come from
the test interpreter's site-packages through PYTHONPATH, which does not process the editable install's .pth
hook), and run from a folder outside the repository.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.e2e


#: What the wheel is built from (a copy, so that the build leaves nothing in the checkout).
SOURCES = ("pyproject.toml", "README.md", "trustpatrol", "agents", "authority", "common", "deploy", "experiments")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src, out = tmp_path_factory.mktemp("src"), tmp_path_factory.mktemp("wheel")
    for name in SOURCES:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(REPO / name, src / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(out), str(src)],
                   check=True, timeout=300, capture_output=True)
    (path,) = out.glob("trustpatrol-*.whl")
    return path


def test_wheel_holds_only_the_trustpatrol_package(wheel: Path) -> None:
    names = zipfile.ZipFile(wheel).namelist()
    top = {name.split("/")[0] for name in names}
    assert top == {"trustpatrol", f"{wheel.name.split('-')[0]}-{wheel.name.split('-')[1]}.dist-info"}, top
    for sub in ("agents", "authority", "common", "deploy", "experiments"):
        assert f"trustpatrol/{sub}/__init__.py" in names
    assert "trustpatrol/common/model/scenarios/museum.toml" in names


def test_installed_wheel_runs_the_api_outside_the_checkout(wheel: Path, tmp_path: Path) -> None:
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)  # the test interpreter's pip installs into it (ensurepip: ~9 CPU s)
    python = env_dir / "bin" / "python"
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index",
                    "--quiet", str(wheel)], check=True, timeout=300, capture_output=True)
    listing = subprocess.run(
        [str(python), "-c", "import sysconfig, os; p = sysconfig.get_paths()['purelib']; "
         "print('\\n'.join(sorted(n for n in os.listdir(p) if not n.endswith(('.dist-info', '.pth')) "
         "and n not in ('pip', 'setuptools', '_distutils_hack', 'pkg_resources', '__pycache__'))))"],
        check=True, capture_output=True, text=True).stdout.split()
    assert listing == ["trustpatrol"], listing
    deps = sysconfig.get_paths()["purelib"]  # numpy, zenoh, ... of the test interpreter
    env = {**os.environ, "PYTHONPATH": deps}
    code = ("import trustpatrol; print(trustpatrol.run(trustpatrol.Scenario.museum(), strategy='central', "
            "driver='inprocess').summary['running_max_mean_s']); print(trustpatrol.__file__)")
    result = subprocess.run([str(python), "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, result.stderr
    value, location = result.stdout.split()
    assert float(value) > 0.0
    assert str(env_dir) in location and str(REPO) not in location
