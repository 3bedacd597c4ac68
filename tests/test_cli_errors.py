"""Bad input from users: ``trustpatrol run`` with a bad argument, config or graph file.

Each case runs the real command in a subprocess and expects exit code 2, exactly one line on stderr that
names what is wrong (the argument, or the file and the field or line), and nothing written: the --out
folder is not created.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e  # every case starts the command as a process

GRAPH_TEXT = "garbage here\n1 2\n"  # patrolling_sim .graph: the first line must be the node count
JSON_GRAPH = '{"nodes": [{"id": 1, "x": 0.0, "y": 0.0}]}'  # node-link JSON without "edges"

CONFIGS = {
    "unknown.toml": "[robots]\nspeeed = 0.3\n",
    "wrongtype.toml": '[robots]\nspeed = "fast"\n',
    "range.toml": "[network]\nloss_data = 1.0\n",
    "badtoml.toml": "seed = [\n",
    "badsection.toml": "[netwrk]\nloss_data = 0.1\n",
    "graph.toml": '[map]\nkind = "file"\nfile = "bad.graph"\n',
    "jsongraph.toml": '[map]\nkind = "file"\nfile = "bad.json"\n',
    "nograph.toml": '[map]\nkind = "file"\nfile = "missing.graph"\n',
}

# (arguments, words the one stderr line must contain)
CASES = [
    (["--robots", "abc"], ["--robots", "invalid int value", "'abc'"]),
    (["--strategy", "fastest"], ["--strategy", "invalid choice", "'fastest'"]),
    (["--duration", "-5"], ["duration_s", "> 0", "-5"]),
    (["--time-scale", "nan"], ["time_scale", "nan"]),
    (["--loss", "1.5"], ["network.loss_data", "< 1", "1.5"]),
    (["--loss-ack", "-0.1"], ["network.loss_ack", ">= 0", "-0.1"]),
    (["--poor", "r9"], ["robots.poor[0]", "'r9'"]),
    (["--robots", "40"], ["40 robots", "robots.count"]),
    (["--config", "absent.toml"], ["absent.toml", "cannot read"]),
    (["--config", "unknown.toml"], ["unknown.toml", "unknown field 'speeed'", "$.robots"]),
    (["--config", "wrongtype.toml"], ["wrongtype.toml", "$.robots.speed", "'fast'"]),
    (["--config", "range.toml"], ["range.toml", "$.network.loss_data", "< 1"]),
    (["--config", "badtoml.toml"], ["badtoml.toml", "invalid TOML"]),
    (["--config", "badsection.toml"], ["badsection.toml", "unknown field 'netwrk'"]),
    (["--config", "graph.toml"], ["bad.graph", ":1", "node count"]),
    (["--config", "jsongraph.toml"], ["bad.json", "edges"]),
    (["--config", "nograph.toml"], ["nograph.toml", "$.map.file", "missing.graph"]),
]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("cli")
    (folder / "bad.graph").write_text(GRAPH_TEXT)
    (folder / "bad.json").write_text(JSON_GRAPH)
    for name, text in CONFIGS.items():
        (folder / name).write_text(text)
    return folder


def run_cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "trustpatrol.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=60)


@pytest.mark.parametrize(("args", "words"), CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_input_is_one_line_exit_2_and_nothing_written(args: list[str], words: list[str], workdir: Path) -> None:
    out = workdir / "out"
    proc = run_cli(["run", *args, "--out", str(out), "--quiet"], workdir)
    lines = proc.stderr.splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("trustpatrol"), lines[0]
    for word in words:
        assert word in lines[0], (word, lines[0])
    assert not out.exists()
    assert proc.stdout == ""


def test_missing_out_is_one_line(workdir: Path) -> None:
    proc = run_cli(["run", "--duration", "10"], workdir)
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [
        "trustpatrol run: error: the following arguments are required: --out (see trustpatrol run --help)"
    ]


def test_bad_graph_file_for_the_graph_command(workdir: Path) -> None:
    proc = run_cli(["graph", "bad.graph"], workdir)
    assert proc.returncode == 2
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and "bad.graph:1" in lines[0], proc.stderr
