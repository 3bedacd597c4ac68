"""The per-period rows (MonitorRow, TrustRow) and their CSV cells, NamedTuple and dataclass rows alike."""

from __future__ import annotations

from trustpatrol.authority.core.central_monitor import RobotJudgement
from trustpatrol.authority.core.records import (
    MONITOR_COLUMNS, TRUST_COLUMNS, MonitorRow, RunRecords, TrustRow, VisitRow, to_csv_rows,
)
from trustpatrol.common.model.trust import TrustSnapshot


def test_monitor_row_takes_each_judgement_field_by_name() -> None:
    assert MonitorRow._fields == ("t", *RobotJudgement._fields)  # add_monitor passes a judgement positionally
    records = RunRecords()
    j = RobotJudgement("r2", 40.5, 20.25, 55.0, None, "positive", True, False)
    records.add_monitor([j], 90.0)
    (row,) = records.monitor
    assert row.t == 90.0
    assert all(getattr(row, name) == getattr(j, name) for name in RobotJudgement._fields)


def test_csv_rows_of_namedtuple_and_dataclass_rows() -> None:
    records = RunRecords()
    records.add_monitor([RobotJudgement("r1", 3.0, 2.0, None, 1.5, "none", False, True)], 10.0)
    records.add_trust([TrustSnapshot("r1", 2.0, 1.0, 2.0 / 3.0, 0.25, True)], 10.0)
    assert list(to_csv_rows(records.monitor, MONITOR_COLUMNS)) == [
        list(MONITOR_COLUMNS), [10.0, "r1", 3.0, 2.0, "", 1.5, "none", "false", "true"],
    ]
    assert list(to_csv_rows(records.trust)) == [list(TRUST_COLUMNS), [10.0, "r1", 2.0, 1.0, 2.0 / 3.0, 0.25, "true"]]
    assert records.trust == [TrustRow(10.0, "r1", 2.0, 1.0, 2.0 / 3.0, 0.25, True)]
    visits = [VisitRow(t=5.0, robot="r3", node=7, refresh_s=5.0, late=True)]
    assert list(to_csv_rows(visits)) == [["t", "robot", "node", "refresh_s", "late"], [5.0, "r3", 7, 5.0, "true"]]
