"""Stages shared by the compiled trial loops (alignment and flight).

The engine keeps the drones sorted by cell in a float state with one drone a
column (rows ``X, Y, U, V, TH``); these are the stages alignment trials and
flights share: the layer codes and angle wrap, the stable counting sort by
cell (:func:`resort`), the layers of eq. 7-8 and
of the hop hierarchy (:func:`layers`), the band of
three cell rows a drone's candidates are read from (:func:`fill_band`), a
drone's heading angle (:func:`angle`) and the noise turn of a unit heading
(:func:`turn`).
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core.extending import intrinsic

from flocknav.kernels.grid import block_runs, cell_index, minimum_image, wrap_cell

ALPHA = 1
BETA = 2
GAMMA = 3

# Rows of the engine's sorted state, one drone a column: position, unit
# heading, and heading angle (NaN: the angle of the unit heading, computed
# only where it is needed; alpha drones keep the exact angle they flew).
X, Y, U, V, TH = 0, 1, 2, 3, 4
NROW = 5

_TWO_PI = 2.0 * math.pi


@njit(cache=True, nogil=True)
def wrap_angle(t):
    """Wrap an angle to ``(-pi, pi]``; angles already there are untouched."""
    if -math.pi < t <= math.pi:
        return t
    t = math.pi - (math.pi - t) % _TWO_PI
    if t <= -math.pi:
        t += _TWO_PI
    return t


@njit(cache=True, nogil=True)
def resort(s, alpha, ids, grid, cell, start, s_to, alpha_to, ids_to):
    """Sort the state by cell into ``*_to`` (``start`` then indexes cells).

    ``s`` holds one drone per column (rows x, y, then any others: headings,
    for flights the heading angle too); ``alpha`` and ``ids`` are moved along.

    A stable counting sort (an almost sorted input stays almost in place,
    which keeps the memory traffic of large flocks sequential); each drone is
    moved once, straight to its place, and ``cell[i]`` is the cell of input
    column i. The cell side's reciprocal is multiplied instead of divided by:
    a drone within rounding of a cell edge may then land in the cell next to
    :func:`~flocknav.kernels.grid.cell_index`'s, which the cells' 1e-9 margin
    absorbs: drones within the radius stay in adjacent cells. The cells are
    found in a loop of their own, which vectorises, and counted after (~8 %
    of the sort, measured 2026-12-24).
    """
    mx, my, h, x0, y0 = grid
    n = s.shape[1]
    x = s[X]
    y = s[Y]
    inv_h = 1.0 / h
    ncell = mx * my
    start[: ncell + 1] = 0
    for i in range(n):
        cx = min(max(int((x[i] - x0) * inv_h), 0), mx - 1)
        cy = min(max(int((y[i] - y0) * inv_h), 0), my - 1)
        cell[i] = cy * mx + cx
    for i in range(n):
        start[cell[i] + 1] += 1
    place_by_cell(s, alpha, ids, cell, start, ncell, s_to, alpha_to, ids_to)


@njit(cache=True, nogil=True)
def place_by_cell(s, alpha, ids, cell, start, ncell, s_to, alpha_to, ids_to):
    """The counting sort's second half (:func:`resort`, and the 3D loops' ``resort3``).

    ``start[c + 1]`` holds the count of cell c (``start[0]`` = 0) and becomes the
    first sorted position of cell c + 1; then each column i is moved once, in input
    order (stable), straight to its place in cell ``cell[i]``.
    """
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:ncell].copy()
    rows = s.shape[0]
    for i in range(s.shape[1]):
        c = cell[i]
        q = fill[c]
        fill[c] = q + 1
        if rows == NROW:  # the engine's state: the copy unrolled
            s_to[X, q] = s[X, i]
            s_to[Y, q] = s[Y, i]
            s_to[U, q] = s[U, i]
            s_to[V, q] = s[V, i]
            s_to[TH, q] = s[TH, i]
        elif rows == 6:  # the 3D loops' state (position, unit heading): unrolled too
            for row in range(6):
                s_to[row, q] = s[row, i]
        else:
            for row in range(rows):
                s_to[row, q] = s[row, i]
        alpha_to[q] = alpha[i]
        ids_to[q] = ids[i]


@njit(cache=True, nogil=True)
def layers(s, alpha, layer, box, radius, hops, grid, start, brute, runs, queue):
    """Eq. 7-8, and the hop-count hierarchy: a drone's layer code is 1 + its hops.

    Alpha drones (flag set) have code 1 (hop 0); a breadth-first search over
    the interaction graph (neighbours at ``0 < distance <= radius``) gives
    every other drone 1 + its number of hops to the nearest alpha drone,
    capped at ``hops`` (H): drones farther than H - 1 hops, or not connected
    to an alpha drone, get code H + 1. With H = 2 these are the paper's
    alpha (1), beta (2) and gamma (3). ``queue``: int64 (N,) scratch space.
    Each drone is expanded at most once: O(N x neighbours).

    Returns the number of alpha drones.
    """
    mx, my, h, x0, y0 = grid
    lo, hi, sx, sy = runs
    n = s.shape[1]
    x = s[X]
    y = s[Y]
    r2 = radius * radius
    far = hops + 1
    n_alpha = 0
    for q in range(n):
        if alpha[q]:
            layer[q] = ALPHA
            queue[n_alpha] = q
            n_alpha += 1
        else:
            layer[q] = far
    head = 0
    tail = n_alpha
    code = ALPHA + 1  # the code the current frontier gives its unreached neighbours
    while head < tail and code < far:
        end = tail
        for t in range(head, end):
            a = queue[t]
            if brute:
                for q in range(n):
                    if layer[q] == far:
                        dx = minimum_image(x[q] - x[a], box)
                        dy = minimum_image(y[q] - y[a], box)
                        d2 = dx * dx + dy * dy
                        if 0.0 < d2 <= r2:
                            layer[q] = code
                            queue[tail] = q
                            tail += 1
                continue
            nr = block_runs(
                cell_index(x[a], y[a], mx, my, h, x0, y0), mx, my, box, start, lo, hi, sx, sy
            )
            for r in range(nr):
                for q in range(lo[r], hi[r]):
                    if layer[q] == far:
                        dx = x[q] + sx[r] - x[a]
                        dy = y[q] + sy[r] - y[a]
                        d2 = dx * dx + dy * dy
                        if 0.0 < d2 <= r2:
                            layer[q] = code
                            queue[tail] = q
                            tail += 1
        head = end
        code += 1
    return n_alpha


PAD = 8  # far-away weightless entries after a band: the sums may read up to 7 past a block


@njit(cache=True, nogil=True)
def band_size(n):
    """The entries a band buffer of ``n`` drones needs: each of its (distinct) rows once,
    its two image columns at most once more, the ``PAD`` pads, and the 7 more that
    :func:`fill_band`'s 8-wide copies may write past its last drone."""
    return 2 * n + 2 * PAD + 8


def splat8(builder, x):
    """LLVM IR for a vector of 8 copies of the scalar ``x`` (for the intrinsics)."""
    v8 = ir.VectorType(x.type, 8)
    one = builder.insert_element(ir.Constant(v8, ir.Undefined), x, ir.IntType(32)(0))
    return builder.shuffle_vector(one, one, ir.Constant(ir.VectorType(ir.IntType(32), 8), [0] * 8))


@intrinsic
def _copy8(typingctx, dst, d, src, q, shift):
    """``dst[d:d + 8] = src[q:q + 8] (+ shift)``: one vector load and store (unchecked).

    ``shift`` a float: added to each entry (the IEEE addition of a scalar
    loop); None: a plain copy. Both arrays are float64, one-dimensional and
    contiguous (refused otherwise), and must hold the 8 entries.
    """
    for a in (dst, src):
        if not (isinstance(a, types.Array) and a.ndim == 1 and a.layout == "C"
                and a.dtype == types.float64):  # fmt: skip
            return None
    add = not isinstance(shift, types.NoneType)

    def codegen(context, builder, signature, args):
        v8 = ir.VectorType(ir.DoubleType(), 8)

        def at(k, index):
            a = context.make_array(signature.args[k])(context, builder, args[k])
            return builder.bitcast(builder.gep(a.data, [index]), v8.as_pointer())

        v = builder.load(at(2, args[3]), align=8)
        if add:
            v = builder.fadd(v, splat8(builder, args[4]))
        builder.store(v, at(0, args[1]), align=8)
        return context.get_dummy_value()

    return types.none(dst, d, src, q, shift), codegen


@njit(cache=True, nogil=True)
def fill_band(src, band, cy, grid, box, start, col):
    """Copy the drones of rows cy - 1, cy, cy + 1, shifted next to row cy, into ``band``.

    ``src`` is ``(x, y, wu, wv, w)`` by sorted position and ``band`` the
    buffers ``(bx, by, bu, bv, bw)`` they are copied into; ``w`` (the weights,
    for the vectorial noise) is copied only when it is not empty. The band is
    ordered by column (and by row within a column), with the periodic images
    of the last and first columns added before and after, so that the 3 x 3
    block of cell ``(cx, cy)`` is the one contiguous range
    ``col[cx]:col[cx + 3]``. Each drone is copied into 3 bands, instead of
    into the 9 blocks around it. ``PAD`` far-away weightless entries follow
    the band, whose buffers must hold 7 entries more than it and its pads
    (the copy writes 8 entries at a time).

    A cell of at most 8 drones (the most common by far: ~4.7 at the paper's
    density) is copied as one vector of 8 entries per buffer (:func:`_copy8`),
    the entries past its drones overwritten by the next cell or the pads:
    without the loop's exit, mispredicted about once a cell (measured
    2026-12-24, AMD EPYC: ~15 ns a drone before). Larger cells, and those
    whose 8 entries would pass the end of ``src``, take the loop.
    """
    x, y, wu, wv, w = src
    bx, by, bu, bv, bw = band
    mx, my = grid[0], grid[1]
    weighted = w.shape[0] > 0
    rows = np.empty(3, np.int64)
    shift = np.empty(3)
    nrow = 0
    for dcy in range(-1, 2):
        ry, oy = wrap_cell(cy + dcy, my, box)
        if ry < 0:
            continue
        rows[nrow] = ry * mx
        shift[nrow] = oy
        nrow += 1
    # (Unsigned indices, and a while loop: numba then neither checks for
    # negative indices nor LLVM vectorises a copy of ~4 entries behind run-time
    # alias checks; ~25 % faster.)
    one = np.uint64(1)
    nb = np.uint64(0)
    n = np.uint64(x.shape[0])
    eight = np.uint64(8)
    for e in range(mx + 2):  # e - 1 is the column; e = 0 and mx + 1 are the images
        col[e] = nb
        cx, ox = wrap_cell(e - 1, mx, box)
        if cx < 0:
            continue
        for k in range(nrow):
            c = rows[k] + cx
            oy = shift[k]
            q0 = np.uint64(start[c])
            m = np.uint64(start[c + 1]) - q0
            if m <= eight and q0 + eight <= n:
                _copy8(bx, nb, x, q0, ox)
                _copy8(by, nb, y, q0, oy)
                _copy8(bu, nb, wu, q0, None)
                _copy8(bv, nb, wv, q0, None)
                if weighted:
                    _copy8(bw, nb, w, q0, None)
                nb += m
                continue
            if weighted:
                for j in range(m):
                    bw[nb + j] = w[q0 + j]
            j = np.uint64(0)
            while j < m:
                bx[nb + j] = x[q0 + j] + ox
                by[nb + j] = y[q0 + j] + oy
                bu[nb + j] = wu[q0 + j]
                bv[nb + j] = wv[q0 + j]
                j += one
            nb += m
    end = np.int64(nb)
    col[mx + 2] = end
    for t in range(end, end + PAD):
        bx[t] = np.inf
        by[t] = np.inf
        bu[t] = 0.0
        bv[t] = 0.0
        if weighted:
            bw[t] = 0.0


@njit(cache=True, nogil=True)
def angle(s, p):
    """Sorted drone p's heading angle: row ``TH``, or where that is NaN the angle of ``(U, V)``."""
    t = s[TH, p]
    return math.atan2(s[V, p], s[U, p]) if math.isnan(t) else t


@njit(cache=True, nogil=True)
def turn(a, b, dt):
    """The unit heading ``(a, b)`` turned by the noise angle dt (eq. 11's dtheta)."""
    cd = math.cos(dt)
    sd = math.sin(dt)
    return a * cd - b * sd, a * sd + b * cd
