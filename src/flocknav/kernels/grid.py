"""Cell lists: the spatial index behind every neighbour search.

A grid of square cells of side ``h >= cell_min`` covers the periodic box
``[0, L)^2`` (``box = L > 0``) or, in the open plane (``box = 0``), the
bounding box of the drones. Two drones within ``cell_min`` of each other
then sit in the same or in adjacent cells, so a search visits the 3 x 3
block of cells around a drone instead of all N drones. Cells are numbered
row by row, so once the drones are sorted by cell the three cells of a row of
the block are one contiguous run of drones: a block is at most three runs
(nine at the periodic x edges), each with the periodic shift that brings its
drones next to the centre cell.

In the periodic box the grid has ``m = floor(L / cell_min)`` cells a side,
capped so that the grid has at most ``max(64 N, 65536)`` cells: a tiny radius
or a huge box then gets coarser cells (any side ``>= cell_min`` finds the same
neighbours), and memory and time per step stay O(N) whatever ``L / r`` is.
``m < 3`` means a block would visit a cell twice, and callers then fall back
to a brute-force search (:func:`is_small_box`).
"""

from __future__ import annotations

import math

from numba import njit

# Cells are made a hair larger than the search radius, so that a rounding
# error in the cell index can never put two drones within the radius two
# cells apart.
CELL_MARGIN = 1.0 + 1e-9
# In the open plane a sparse flock would need a huge grid; cells grow instead
# (any side >= cell_min is correct), so the grid has at most about this many
# cells per drone.
MAX_CELLS_PER_DRONE = 4.0
# In the periodic box the grid is capped at this many cells per drone (and at
# least MIN_CELL_CAP cells), so a small radius or a large box cannot make the
# grid, its memory or the per-step walk over its rows unbounded. The paper's
# set-ups (at most 25 cells per drone, r = 0.1 in Figure 7) stay under the cap.
MAX_PERIODIC_CELLS_PER_DRONE = 64
MIN_CELL_CAP = 1 << 16


@njit(cache=True, nogil=True)
def wrap_coordinate(x: float, box: float) -> float:
    """Wrap one coordinate into ``[0, box)``."""
    if 0.0 <= x < box:
        return x
    x = x % box
    if x >= box:  # a tiny negative x rounds to box itself
        x = 0.0
    return x


@njit(cache=True, nogil=True)
def minimum_image(d: float, box: float) -> float:
    """Minimum-image displacement component, for ``|d| < box``; ``box = 0``: open plane."""
    if box > 0.0:
        half = 0.5 * box
        if d > half:
            return d - box
        if d < -half:
            return d + box
    return d


@njit(cache=True, nogil=True)
def grid_shape(x, y, box, cell_min):
    """Choose the grid for drones at ``(x, y)``: returns ``(mx, my, h, x0, y0)``.

    ``mx * my`` cells of side ``h``, lower-left corner ``(x0, y0)``.
    """
    n = x.shape[0]
    if box > 0.0:
        cap = math.sqrt(max(MAX_PERIODIC_CELLS_PER_DRONE * n, MIN_CELL_CAP))
        m = max(int(min(box / (cell_min * CELL_MARGIN), cap)), 1)
        return m, m, box / m, 0.0, 0.0
    if n == 0:
        return 1, 1, cell_min * CELL_MARGIN, 0.0, 0.0
    x0 = x1 = x[0]
    y0 = y1 = y[0]
    for i in range(1, n):
        x0 = min(x0, x[i])
        x1 = max(x1, x[i])
        y0 = min(y0, y[i])
        y1 = max(y1, y[i])
    side = math.sqrt(MAX_CELLS_PER_DRONE * n) + 1.0
    # Halved extents cannot overflow to inf for coordinates near the float limit.
    wx = 0.5 * x1 - 0.5 * x0
    wy = 0.5 * y1 - 0.5 * y0
    h = max(cell_min * CELL_MARGIN, 2.0 * (wx / side), 2.0 * (wy / side))
    return int(min(wx / (0.5 * h), side)) + 1, int(min(wy / (0.5 * h), side)) + 1, h, x0, y0


@njit(cache=True, nogil=True)
def is_small_box(mx: int, box: float) -> bool:
    """True when a periodic grid is too coarse for 3 x 3 blocks (brute force instead)."""
    return box > 0.0 and mx < 3


@njit(cache=True, nogil=True)
def cell_index(x, y, mx, my, h, x0, y0):
    """Row-major index of the cell that holds ``(x, y)``."""
    cx = min(max(int((x - x0) / h), 0), mx - 1)
    cy = min(max(int((y - y0) / h), 0), my - 1)
    return cy * mx + cx


@njit(cache=True, nogil=True)
def wrap_cell(c, m, box):
    """Row or column ``c`` of a grid ``m`` cells wide, as ``(index, shift)``.

    In the periodic box an index one past either edge wraps round, and the
    shift brings that cell's drones next to the original one; in the open
    plane (``box = 0``) such an index is ``-1``: no cell.
    """
    if box > 0.0:
        if c < 0:
            return c + m, -box
        if c >= m:
            return c - m, box
    elif c < 0 or c >= m:
        return -1, 0.0
    return c, 0.0


@njit(cache=True, nogil=True)
def block_runs(c, mx, my, box, start, lo, hi, sx, sy):
    """The runs of sorted drones that make up the 3 x 3 block around cell ``c``.

    Writes run r as drones ``lo[r]:hi[r]`` whose images next to cell ``c``
    are at ``(x + sx[r], y + sy[r])``; returns the number of runs (3 to 9,
    fewer at open-plane edges). Arrays need room for 9 runs.
    """
    cx = c % mx
    cy = c // mx
    periodic = box > 0.0
    nr = 0
    for dcy in range(-1, 2):
        ry, shift_y = wrap_cell(cy + dcy, my, box)
        if ry < 0:
            continue
        row = ry * mx
        if not periodic or 1 <= cx <= mx - 2:
            a = max(cx - 1, 0)
            b = min(cx + 1, mx - 1)
            lo[nr] = start[row + a]
            hi[nr] = start[row + b + 1]
            sx[nr] = 0.0
            sy[nr] = shift_y
            nr += 1
            continue
        for dcx in range(-1, 2):
            rx, shift_x = wrap_cell(cx + dcx, mx, box)
            lo[nr] = start[row + rx]
            hi[nr] = start[row + rx + 1]
            sx[nr] = shift_x
            sy[nr] = shift_y
            nr += 1
    return nr
