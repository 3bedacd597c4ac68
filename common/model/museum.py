"""The paper's *museum* patrol graph (Fig. 1, Section V.B): 8 equal rooms, 2 rows x 4 columns, 30 m x 10 m.

Rooms are ``ROOM_WIDTH`` = 7.5 m (x) by ``ROOM_HEIGHT`` = 5 m (y). Room ``i`` (1..8, node attribute
``room``) is owned by robot ``r<i>`` and holds the node ids ``4(i-1) .. 4(i-1)+3``, which are its nodes
A, B, C, D in that order, i.e. in the order of its optimal loop.

Room shape. In a room frame A = (0, 0), B = (d, 0), D = (0, d) and C = (t, t) on the diagonal with
|BC| = |DC| = h, so t = (d + sqrt(2h^2 - d^2)) / 2; ABCD is convex iff h > d / sqrt(2). Edges AB, AD
(length d), BC, DC (length h) and the chord BD (its straight length sqrt(2) d). The optimal closed walk
through the four nodes is A-B-C-D-A = 2d + 2h (the other two cyclic orders cost 2d + 2h + sqrt(2) d
or more). With the default h = sqrt(2) d every diagonal edge has length h, and giving away C (the
"side node" of the paper's Section VI.B) leaves A-B-D-A = 2d + sqrt(2) d = 2d + h, as the paper says.

Layout. North row (y in [5, 10]) is ``ROOM_GRID[0]``, south row (y in [0, 5]) is ``ROOM_GRID[1]``,
columns west to east::

    1 3 2 4
    8 5 7 6

so room 3 has exactly the neighbours {1, 2, 5} and room 6 the neighbours {4, 7}, matching the paper's
Section VI.A (robots 1, 5 and 2 assist robot 3; robots 4 and 7 assist robot 6); corner rooms have 2
neighbouring rooms and middle rooms 3. North rooms use the shape as above (A south-west, C north-east);
south rooms are mirrored in y (A north-west) and shifted east by d, so that the south room's A sits
straight below the north room's B. Each room pair is joined by one corridor edge of length l between
its closest pair of nodes (ties go to the lowest ids); for h > d, as with the defaults, that is
west-east neighbours C (west room) to D (east room), north-south neighbours
B (north) to A (south). Every middle room thus has three different doorway nodes (room 3: D to room 1,
C to room 2, B to room 5), and C is a doorway node of every room except the easternmost ones.

Why partitioning wins iff l > h. The partition strategy gives each robot its own room: refresh time
(2d + 2h) / v. The cyclic strategy spaces 8 robots evenly on one closed walk of length T: refresh
(T / 8) / v. A closed walk through all 32 nodes enters and leaves every room, so it crosses at least 8
corridors (>= 8 l), and inside a room visited once it walks a Hamiltonian path, at least 2d + h (drop
one h edge from the loop); each further visit of a room saves at most h inside (for h >= d) but costs
another l. So T >= 8(2d + h) + 8 l, with equality when doorways sit at the ends of such paths, and the
partition is better iff 2d + 2h < 2d + h + l, i.e. iff l > h.

Defaults. d = 2.5 m, h = sqrt(2) d = 3.536 m, l = 5 m.

* In-room loop 2d + 2h = 12.07 m: 48.3 s at the normal 0.25 m/s (the brief's 40-60 s).
* The shape is t = 3.415 m square; with the row shift it leaves 0.79 m between every node and the
  nearest wall of its room (4 x 7.5 m = 30 m by 2 x 5 m = 10 m overall).
* The longest straight corridor is C to D between west-east neighbours: sqrt(4.085^2 + 0.915^2) =
  4.19 m (north-south doorways are 1.59 m apart), so l must be >= 4.19 m for metric consistency.
  l = 5 m is the round value above that and above h: l - h = 1.46 m, so the cyclic tour costs each
  robot at least 2d + h + l = 13.54 m (54.1 s) against 12.07 m for the partition.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

from trustpatrol.common.model.graph import PatrolGraph
from trustpatrol.common.model.plain_graph import PlainGraph

D_DEFAULT = 2.5
H_DEFAULT = math.sqrt(2.0) * D_DEFAULT
L_DEFAULT = 5.0
ROOM_WIDTH = 7.5
ROOM_HEIGHT = 5.0
#: Room ids by (row, column); row 0 is the north row (larger y), columns run west to east.
ROOM_GRID: tuple[tuple[int, ...], ...] = ((1, 3, 2, 4), (8, 5, 7, 6))
NODES_PER_ROOM = 4


def room_nodes(room: int) -> list[int]:
    """Node ids A, B, C, D of museum room ``room`` (1..8)."""
    return [NODES_PER_ROOM * (room - 1) + k for k in range(NODES_PER_ROOM)]


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"museum_graph: {name}={value!r} must be a positive finite length in metres")
    return value


def museum_graph(d: float = D_DEFAULT, h: float | None = None, l: float = L_DEFAULT) -> PatrolGraph:
    """Build the museum patrol graph (layout and parameter reasons in the module docstring).

    Args:
        d: length of the horizontal/vertical in-room edges AB, AD (metres).
        h: length of the diagonal in-room edges BC, DC (metres); default sqrt(2) d. Must exceed
            d / sqrt(2) so that the room quadrilateral is convex.
        l: length of every corridor edge between adjacent rooms (metres); at least the straight-line
            distance between the two doorway nodes.

    Raises:
        ValueError: naming the offending parameter (``d``, ``h`` or ``l``) and the bound it breaks.
    """
    return rooms_graph(ROOM_GRID, *room_geometry(d, h, l), name="museum")


def room_geometry(d: float = D_DEFAULT, h: float | None = None,
                  l: float = L_DEFAULT) -> tuple[float, float, float, float, float, float]:
    """The checked room shape ``(d, h, l, t, margin_x, margin_y)`` of :func:`museum_graph` (same errors)."""
    d = _positive("d", d)
    h = math.sqrt(2.0) * d if h is None else _positive("h", h)
    l = _positive("l", l)
    if h <= d / math.sqrt(2.0):
        raise ValueError(f"museum_graph: h={h!r} must exceed d/sqrt(2) = {d / math.sqrt(2.0):.6g} "
                         f"for a convex room (d={d!r})")
    t = (d + math.sqrt(2.0 * h * h - d * d)) / 2.0
    side = max(d, t)
    margin_x = (ROOM_WIDTH - (side + d)) / 2.0  # the south row is shifted east by d
    margin_y = (ROOM_HEIGHT - side) / 2.0
    if margin_x <= 0.0 or margin_y <= 0.0:
        raise ValueError(f"museum_graph: d={d!r}, h={h!r}: the room shape ({side + d:.3g} m x {side:.3g} m "
                         f"with the row shift) does not fit in a {ROOM_WIDTH} m x {ROOM_HEIGHT} m room")
    return d, h, l, t, margin_x, margin_y


def rooms_graph(grid: Sequence[Sequence[int]], d: float, h: float, l: float, t: float, margin_x: float,
                margin_y: float, *, name: str) -> PatrolGraph:
    """Lay out the rooms of ``grid`` (room ids by row, north row first) and join neighbours by corridors.

    The museum's geometry for any number of rows: even rows (counted from the north) as the museum's
    north row, odd rows mirrored in y and shifted east by d as its south row, four nodes per room
    (:func:`room_nodes`), one corridor of length ``l`` between the closest node pair of each pair of
    west-east or north-south neighbouring rooms. ``t``, ``margin_x`` and ``margin_y`` come from
    :func:`museum_graph`'s checks of ``d`` and ``h``.

    Raises:
        ValueError: ``l`` is shorter than the straight line of some corridor.
    """
    shape = [(0.0, 0.0), (d, 0.0), (t, t), (0.0, d)]  # A, B, C, D
    lengths = {(0, 1): d, (1, 2): h, (2, 3): h, (0, 3): d, (1, 3): math.hypot(d, d)}

    g = PlainGraph(name=name, d=d, h=h, l=l)
    cell: dict[int, tuple[int, int]] = {}
    rows = len(grid)
    for row, room_ids in enumerate(grid):
        base_y = (rows - 1 - row) * ROOM_HEIGHT
        for col, room in enumerate(room_ids):
            cell[room] = (row, col)
            x0 = col * ROOM_WIDTH + margin_x
            ids = room_nodes(room)
            for node, (sx, sy) in zip(ids, shape):
                if row % 2 == 0:  # north row: as drawn, south-west corner A
                    x, y = x0 + sx, base_y + margin_y + sy
                else:  # south row: mirrored in y, shifted east by d
                    x, y = x0 + d + sx, base_y + ROOM_HEIGHT - margin_y - sy
                g.add_node(node, x=x, y=y, room=room)
            for (i, j), length in lengths.items():
                g.add_edge(ids[i], ids[j], length=length)

    longest = (0.0, 0, 0)
    for ra, rb in itertools.combinations(sorted(cell), 2):
        (row_a, col_a), (row_b, col_b) = cell[ra], cell[rb]
        if abs(row_a - row_b) + abs(col_a - col_b) != 1:
            continue
        pairs = sorted((math.dist((g.nodes[u]["x"], g.nodes[u]["y"]), (g.nodes[v]["x"], g.nodes[v]["y"])), u, v)
                       for u in room_nodes(ra) for v in room_nodes(rb))
        straight, u, v = pairs[0]  # sorted by (distance, u, v): ties go to the lowest ids
        longest = max(longest, (straight, ra, rb))
        g.add_edge(u, v, length=l, corridor=True)
    if l < longest[0]:
        raise ValueError(f"museum_graph: l={l!r} is shorter than the straight-line corridor between rooms "
                         f"{longest[1]} and {longest[2]}; need l >= {longest[0]:.6g} m")
    return PatrolGraph(g, source=name)
