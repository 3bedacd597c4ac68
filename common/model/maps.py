"""Generated patrol maps beyond the paper's museum: grids of museum rooms, for larger teams (pure).

``room_grid(rows, cols)`` lays out ``rows x cols`` rooms of the museum's shape and size
(:mod:`common.model.museum`: 7.5 m x 5 m, four nodes A, B, C, D, loop 2d + 2h), room ``i`` = 1..rows*cols
numbered row by row from the north-west corner, nodes ``4(i-1) .. 4(i-1)+3``. Rows alternate as in
the museum (even rows as its north row, odd rows mirrored in y and shifted east by d) and every pair of
west-east or north-south neighbouring rooms is joined by one corridor of length ``l`` between its
closest node pair. With one room per robot the room partition gives every robot the museum's loop,
so a grid of N rooms is the museum's experiment for a team of N.
"""

from __future__ import annotations

from trustpatrol.common.model.graph import PatrolGraph
from trustpatrol.common.model.museum import D_DEFAULT, L_DEFAULT, room_geometry, rooms_graph

#: Team sizes of the benchmark and the grids that give them one room each (rows, cols).
GRID_SHAPES: dict[int, tuple[int, int]] = {8: (2, 4), 16: (4, 4), 32: (4, 8), 64: (8, 8), 128: (8, 16), 256: (16, 16),
                                           512: (16, 32), 1000: (25, 40)}


def room_grid(rows: int, cols: int, d: float = D_DEFAULT, h: float | None = None,
              l: float = L_DEFAULT) -> PatrolGraph:
    """A ``rows x cols`` grid of museum rooms (layout in the module docstring).

    Args:
        rows: rooms north to south, >= 1.
        cols: rooms west to east, >= 1.
        d, h, l: the museum's edge lengths (:func:`common.model.museum.museum_graph`).

    Raises:
        ValueError: a non-positive row or column count, or lengths the museum refuses.
    """
    for name, value in (("rows", rows), ("cols", cols)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"room_grid: {name}={value!r} must be an int >= 1")
    grid = [[row * cols + col + 1 for col in range(cols)] for row in range(rows)]
    return rooms_graph(grid, *room_geometry(d, h, l), name=f"room_grid_{rows}x{cols}")


def grid_for_team(robots: int) -> PatrolGraph:
    """The room grid with one room per robot for a team size of :data:`GRID_SHAPES`.

    Raises:
        ValueError: a team size without a grid shape.
    """
    if robots not in GRID_SHAPES:
        raise ValueError(f"grid_for_team: robots={robots!r}: no grid shape, choose one of {sorted(GRID_SHAPES)}")
    return room_grid(*GRID_SHAPES[robots])
