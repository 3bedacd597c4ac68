"""patrolling_sim-style idleness metrics, checked against values worked out by hand."""

from __future__ import annotations

import math

import pytest

from trustpatrol.common.model.idleness import idleness_metrics


def test_two_vertices_by_hand() -> None:
    # vertex 1 at 0, 10, 30 -> intervals 10, 20; vertex 2 at 5, 9, 13, 17 -> 4, 4, 4
    visits = [(0.0, 1), (5.0, 2), (9.0, 2), (10.0, 1), (13.0, 2), (17.0, 2), (30.0, 1)]
    m = idleness_metrics(visits, [1, 2])
    assert m["per_vertex"][1] == {"avg": 15.0, "std": 5.0, "visits": 3}
    assert m["per_vertex"][2] == {"avg": 4.0, "std": 0.0, "visits": 4}
    assert m["worst_avg"] == 15.0
    assert m["graph_avg"] == pytest.approx(9.5) and m["graph_median"] == pytest.approx(9.5)
    assert m["graph_std"] == pytest.approx(5.5) and m["graph_avg_std"] == pytest.approx(2.5)
    assert (m["global_min"], m["global_max"]) == (4.0, 20.0)
    assert m["global_avg"] == pytest.approx(42.0 / 5)
    assert m["global_std"] == pytest.approx(math.sqrt((10**2 + 20**2 + 3 * 4**2) / 5 - (42 / 5) ** 2))
    assert m["complete_patrol_cycles"] == 2 and m["intervals"] == 5


def test_an_unvisited_vertex_is_reported_not_hidden() -> None:
    m = idleness_metrics([(1.0, 1), (3.0, 1)], [1, 2, 3])
    assert m["unmeasured_vertices"] == [2, 3]
    assert math.isnan(m["per_vertex"][2]["avg"]) and m["per_vertex"][3]["visits"] == 0
    assert m["worst_avg"] == 2.0 and m["complete_patrol_cycles"] == 0


def test_order_of_the_log_does_not_matter() -> None:
    visits = [(0.0, 1), (7.0, 1), (2.0, 1)]
    assert idleness_metrics(visits, [1])["per_vertex"][1]["avg"] == 3.5
