"""Bad input from users: ``trustpatrol run`` with a bad argument, config or graph file.

Each case expects exit code 2, exactly one line on stderr that names what is wrong (the argument, or the
file and the field or line), nothing on stdout, and nothing written: the --out folder is not created. Every
case runs ``trustpatrol.cli.main`` in this process; three of them (an argument, a config file, the graph
command) also run the real command in a subprocess (marked e2e), which checks that nothing the process adds
around ``main`` (start-up, logging set-up, warnings) puts a second line on stderr or changes the exit code.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from trustpatrol.cli import main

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


@dataclass(frozen=True)
class Result:
    """What one command did: its exit code and its output."""

    returncode: int
    stdout: str
    stderr: str


def run_cli(args: list[str], cwd: Path) -> Result:
    """The real ``trustpatrol`` command in a subprocess."""
    proc = subprocess.run([sys.executable, "-m", "trustpatrol.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=60)
    return Result(proc.returncode, proc.stdout, proc.stderr)


@pytest.fixture
def run_main(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch):
    """``run_main(args, cwd)``: ``trustpatrol.cli.main(args)`` in this process, from the folder ``cwd``."""

    def run(args: list[str], cwd: Path) -> Result:
        monkeypatch.chdir(cwd)
        capsys.readouterr()
        try:
            code = main(args)
        except SystemExit as done:  # argparse's errors exit through the parser
            code = done.code
        out = capsys.readouterr()
        return Result(code, out.out, out.err)

    return run


def _check_bad_input(result: Result, words: list[str], out: Path) -> None:
    lines = result.stderr.splitlines()
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("trustpatrol"), lines[0]
    for word in words:
        assert word in lines[0], (word, lines[0])
    assert not out.exists()
    assert result.stdout == ""


@pytest.mark.parametrize(("args", "words"), CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_input_is_one_line_exit_2_and_nothing_written(args: list[str], words: list[str], workdir: Path,
                                                          run_main) -> None:
    out = workdir / "out"
    _check_bad_input(run_main(["run", *args, "--out", str(out), "--quiet"], workdir), words, out)


#: The cases that also run as a process: an argparse error and a config file error.
PROCESS_CASES = [case for case in CASES if case[0] in (["--robots", "abc"], ["--config", "unknown.toml"])]


@pytest.mark.e2e  # starts the command as a process
@pytest.mark.parametrize(("args", "words"), PROCESS_CASES, ids=[" ".join(a) for a, _ in PROCESS_CASES])
def test_the_command_as_a_process_prints_the_same_one_line(args: list[str], words: list[str],
                                                           workdir: Path) -> None:
    out = workdir / "out"
    _check_bad_input(run_cli(["run", *args, "--out", str(out), "--quiet"], workdir), words, out)


def test_missing_out_is_one_line(workdir: Path, run_main) -> None:
    result = run_main(["run", "--duration", "10"], workdir)
    assert result.returncode == 2
    assert result.stderr.splitlines() == [
        "trustpatrol run: error: the following arguments are required: --out (see trustpatrol run --help)"
    ]


def _check_bad_graph(result: Result) -> None:
    assert result.returncode == 2
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and "bad.graph:1" in lines[0], result.stderr


def test_bad_graph_file_for_the_graph_command(workdir: Path, run_main) -> None:
    _check_bad_graph(run_main(["graph", "bad.graph"], workdir))


@pytest.mark.e2e  # starts the command as a process
def test_bad_graph_file_for_the_graph_command_as_a_process(workdir: Path) -> None:
    _check_bad_graph(run_cli(["graph", "bad.graph"], workdir))
