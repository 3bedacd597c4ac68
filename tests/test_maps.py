"""Grids of museum rooms (common/maps.py): sizes, geometry, and runs on them through a graph file."""

from __future__ import annotations

import math

import pytest

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.model.graph import PatrolGraph
from trustpatrol.common.model.maps import GRID_SHAPES, grid_for_team, room_grid
from trustpatrol.common.model.museum import museum_graph
from trustpatrol.common.model.route import plan_route
from trustpatrol.common.model.world import build_world

D = 2.5
H = math.sqrt(2.0) * D
L = 5.0


@pytest.mark.parametrize("rows,cols", [(1, 1), (1, 3), (3, 2), (4, 4), (8, 8)])
def test_counts_of_nodes_rooms_and_corridors(rows: int, cols: int) -> None:
    g = room_grid(rows, cols)
    rooms = rows * cols
    corridors = rows * (cols - 1) + (rows - 1) * cols  # west-east pairs + north-south pairs
    assert len(g.nodes) == 4 * rooms
    assert len(g.rooms()) == rooms
    edges = list(g.nx.edges(data=True))
    assert len(edges) == 5 * rooms + corridors  # AB, AD, BC, DC, BD per room
    assert sum(1 for _, _, a in edges if a.get("corridor")) == corridors
    assert all(a["length"] == L for _, _, a in edges if a.get("corridor"))


def test_every_room_has_the_museum_loop_and_fits_its_cell() -> None:
    g = room_grid(3, 5)
    for room in range(1, 16):
        nodes = [4 * (room - 1) + k for k in range(4)]
        assert all(g.room(v) == room for v in nodes)
        assert plan_route(g, nodes).length == pytest.approx(2 * D + 2 * H)  # A-B-C-D-A by hand
        row, col = divmod(room - 1, 5)
        for v in nodes:
            x, y = g.position(v)
            assert col * 7.5 < x < (col + 1) * 7.5
            assert (2 - row) * 5.0 < y < (3 - row) * 5.0  # row 0 is the north row


def test_two_by_four_grid_is_the_museum_up_to_room_names() -> None:
    grid, museum = room_grid(2, 4), museum_graph()

    def shape(g: PatrolGraph) -> tuple[list, list]:
        pos = sorted((round(x, 9), round(y, 9)) for x, y in (g.position(v) for v in g.nodes))
        lengths = sorted(round(a["length"], 9) for _, _, a in g.nx.edges(data=True))
        return pos, lengths

    assert shape(grid) == shape(museum)


def test_bad_sizes_are_refused() -> None:
    with pytest.raises(ValueError, match="rows"):
        room_grid(0, 3)
    with pytest.raises(ValueError, match="cols"):
        room_grid(2, 1.5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="robots=12"):
        grid_for_team(12)


@pytest.mark.parametrize("robots", [16, 64])
def test_a_grid_file_gives_one_room_per_robot(tmp_path, robots: int) -> None:
    path = tmp_path / "grid.json"
    grid_for_team(robots).save_json(path)
    scenario = override(load_scenario(default_scenario_path()),
                        {"map.kind": "file", "map.file": str(path), "robots.count": robots})
    world = build_world(scenario)
    assert world.partition.strategy == "room"
    assert len(world.robots) == robots == math.prod(GRID_SHAPES[robots])
    assert all(len(block) == 4 for block in world.partition.blocks.values())
