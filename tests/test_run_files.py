"""The result-file writers of common/runtime/run_files.py."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from trustpatrol.common.runtime.run_files import write_csv, write_poses


def test_poses_are_written_as_the_csv_writer_writes_them(tmp_path: Path) -> None:
    rows = [(0.0, 1.23456, -0.00004, math.pi), (1e6 / 3, -0.0, 1e21, -math.pi), (2, 3, 4, 5),
            (math.inf, -math.inf, math.nan, 0.99995), (0.00005, 0.00015, -12.34565, 7.0)]
    write_poses(tmp_path / "fast.csv", rows)
    write_csv(tmp_path / "slow.csv", [["t", "x", "y", "theta"]] + [[f"{v:.4f}" for v in row] for row in rows])
    assert (tmp_path / "fast.csv").read_bytes() == (tmp_path / "slow.csv").read_bytes()
    with (tmp_path / "fast.csv").open(newline="") as handle:
        read = list(csv.reader(handle))
    assert read[0] == ["t", "x", "y", "theta"] and read[3] == ["2.0000", "3.0000", "4.0000", "5.0000"]
    assert len(read) == len(rows) + 1


def test_no_poses_is_a_header_alone(tmp_path: Path) -> None:
    write_poses(tmp_path / "sub" / "p.csv", [])
    assert (tmp_path / "sub" / "p.csv").read_bytes() == b"t,x,y,theta\r\n"
