"""The 3D engine: one compiled loop for 3D alignment trials and flights (docs/3d.md).

As the 2D engine (:mod:`flocknav.kernels.engine`), an alignment trial (SPEC section 10)
and a flight (eq. 13-19 in 3D) are two configurations of one loop, :func:`run3`, picked
by its velocity model, ``VICSEK`` or ``FLOCKING``. Space is the periodic cube ``[0,
L)^3`` (minimum image on each axis) or open space; headings are unit vectors. The state
is kept sorted by cell (rows ``X, Y, Z, EX, EY, EZ``, one drone a column). Every step:

1. **cells**: a cell list of cubes of side ``h >=`` the reach (r; for a flight the
   largest of r, r_align, r_att and the safety distance; at most ``max(64 N, 65536)``
   cells in the cube, about ``4 N`` in open space over the drones' bounding box), and
   the state counting-sorted by cell (stable: an almost sorted state stays almost in
   place; :func:`sort_cells3`). A periodic cube of fewer than 3 cells a side is
   searched by brute force (minimum image per axis);
2. **scenario flags** and **regulation** (obstacles: half-spaces, spheres, vertical
   cylinders): which drones detect an obstacle, and whether they become alpha;
3. **path**: each informed drone's demanded heading (its constant heading, or towards
   its waypoint), avoidance outranking it;
4. **layers**: a breadth-first search from the alpha drones over the interaction
   graph (``0 < d <= r``), a drone's code = 1 + its hops, capped at H + 1 (alpha 1,
   beta 2, gamma 3 for WVEM; :func:`layers3`);
5. **measurements**: Deg (1 - mean over non-alpha drones of ``atan2(|e_i x e_d|, e_i .
   e_d) / pi``; VEM: ``e_d`` the normalised mean heading) and phi = ``|mean e_i|``
   (:func:`measure3`), layer counts, the path's and obstacles' measures, snapshots,
   and (``FLOCKING``) every pair term of eq. 16-17 with the pair statistics in one pass
   (:func:`flight_sums3`);
6. **stop**: eq. 23 with patience (:func:`patience3`), the end of the path, or
   ``max_steps``;
7. **noise**: for each drone in label order, two uniform draws from ``rng``: first
   ``c`` (the cosine of the polar angle: on ``[cos(eta/2), 1]`` for the angular noise,
   ``[-1, 1]`` when ``eta >= 2 pi`` or for the vectorial models' xi), then the azimuth
   ``phi`` on ``[0, 2 pi)`` (:func:`draw_noise3`). None when eta = 0;
8. **velocity** and 9. **move**: ``VICSEK`` (:func:`vicsek_move3`): ``w_i = sum_j
   k_layer(j) e_j`` over the neighbours (:func:`heading_sums3`); the noise-free heading
   ``u = w_i / |w_i|`` (the old heading when ``w_i = 0``). Angular noise: ``e = sqrt(1
   - c^2) (cos(phi) t1 + sin(phi) t2) + c u`` with ``(t1, t2, u)`` the orthonormal basis
   of :func:`basis` (Duff et al. 2017). Vectorial: ``normalise(m + eta xi)``, ``m = w_i
   / W_i`` (the own heading when nobody is seen); vectorial-unit: ``normalise(u + eta
   xi)``; ``xi = (sqrt(1 - c^2) cos(phi), sqrt(1 - c^2) sin(phi), c)``; a zero sum keeps
   ``u``. Alpha drones fly their demanded heading with the same kind of noise; then ``x
   += v0 e``. ``FLOCKING`` (:func:`flight_move3`): eq. 16-19 (alignment, repulsion,
   attraction, capped at v_max), then ``x += v``; both wrapped into the cube.

The pair passes (stages 5 and 8) read each drone's 27-cell block from a slab that holds
the drones of three layers of cells, copied once a layer (:func:`fill_slab3`): the block
is three contiguous ranges of the slab. Stages a configuration does not use cost
nothing: an alignment trial has no obstacles, path or flight measures (zero-length
arrays switch them off, :func:`no_path3`, :func:`no_obstacles3`,
:func:`no_flight_measures3`), and its velocity stage is the Vicsek one. The real-world
conditions of flights (docs/realworld.md, "In 3D") are the optional ``real`` record:
left out, numba compiles the loop without them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flocknav.kernels import engine
from flocknav.kernels.grid import (
    CELL_MARGIN,
    MAX_CELLS_PER_DRONE,
    MAX_PERIODIC_CELLS_PER_DRONE,
    MIN_CELL_CAP,
    is_small_box,
    minimum_image,
    wrap_cell,
    wrap_coordinate,
)
from flocknav.kernels.radio import (
    _S11,
    _chain,
    _gaussians,
    _loss_bound,
    _nearest,
    _range_limit,
    _uniform,
)
from flocknav.kernels.stages import place_by_cell

ANGULAR = 0
VECTORIAL = 1
VECTORIAL_UNIT = 2
# The velocity models of :func:`run3` (stage 8), the 2D engine's.
VICSEK = engine.VICSEK
FLOCKING = engine.FLOCKING

# Rows of the sorted state: position, unit heading.
X, Y, Z, EX, EY, EZ = 0, 1, 2, 3, 4, 5
NROW = 6

PAD = 8
_TWO_PI = 2.0 * math.pi


@njit(cache=True, nogil=True)
def grid_shape3(s, box, cell_min):
    """The grid ``(mx, my, mz, h, x0, y0, z0)`` for the drones of state ``s``."""
    n = s.shape[1]
    if box > 0.0:
        cap = max(MAX_PERIODIC_CELLS_PER_DRONE * n, MIN_CELL_CAP) ** (1.0 / 3.0)
        m = max(int(min(box / (cell_min * CELL_MARGIN), cap)), 1)
        return m, m, m, box / m, 0.0, 0.0, 0.0
    if n == 0:
        return 1, 1, 1, cell_min * CELL_MARGIN, 0.0, 0.0, 0.0
    lo = np.empty(3)
    hi = np.empty(3)
    for a in range(3):
        lo[a] = s[a, 0]
        hi[a] = s[a, 0]
    for i in range(1, n):
        for a in range(3):
            lo[a] = min(lo[a], s[a, i])
            hi[a] = max(hi[a], s[a, i])
    side = (MAX_CELLS_PER_DRONE * n) ** (1.0 / 3.0) + 1.0
    h = cell_min * CELL_MARGIN
    for a in range(3):
        h = max(h, 2.0 * ((0.5 * hi[a] - 0.5 * lo[a]) / side))
    ms = np.empty(3, np.int64)
    for a in range(3):
        ms[a] = int(min((0.5 * hi[a] - 0.5 * lo[a]) / (0.5 * h), side)) + 1
    return ms[0], ms[1], ms[2], h, lo[0], lo[1], lo[2]


@njit(cache=True, nogil=True)
def _cell_of(x, lo, inv_h, m):
    return min(max(int((x - lo) * inv_h), 0), m - 1)


@njit(cache=True, nogil=True)
def resort3(s, alpha, ids, grid, cell, start, s_to, alpha_to, ids_to):
    """Stable counting sort of the state by cell into ``*_to``; ``start`` indexes cells."""
    mx, my, mz, h, x0, y0, z0 = grid
    n = s.shape[1]
    inv_h = 1.0 / h
    ncell = mx * my * mz
    start[: ncell + 1] = 0
    for i in range(n):
        cx = _cell_of(s[X, i], x0, inv_h, mx)
        cy = _cell_of(s[Y, i], y0, inv_h, my)
        cz = _cell_of(s[Z, i], z0, inv_h, mz)
        c = (cz * my + cy) * mx + cx
        cell[i] = c
        start[c + 1] += 1
    place_by_cell(s, alpha, ids, cell, start, ncell, s_to, alpha_to, ids_to)


@njit(cache=True, nogil=True)
def sort_cells3(state, spare, box, cell_min, cell, start):
    """Stage 1 of the 3D engine: the grid of cubes of side >= ``cell_min`` for the state,
    and the state counting-sorted by cell (:func:`resort3`).

    ``state`` and ``spare`` are ``(s, alpha, ids)`` (the sorted state, its flags and
    labels) and the buffers of the same shapes. Returns ``(grid, brute, start, state,
    spare)``: state and spare swapped after a sort, unsorted when ``brute`` (a periodic
    cube of fewer than 3 cells a side); ``start`` (the cells' first sorted positions)
    grown when it was too short.
    """
    grid = grid_shape3(state[0], box, cell_min)
    brute = is_small_box(grid[0], box)
    if brute:
        return grid, brute, start, state, spare
    ncell = grid[0] * grid[1] * grid[2]
    if start.shape[0] < ncell + 1:
        start = np.empty(ncell + 1, np.int64)
    resort3(state[0], state[1], state[2], grid, cell, start, spare[0], spare[1], spare[2])
    return grid, brute, start, spare, state


@njit(cache=True, nogil=True)
def measure3(s, alpha, n_alpha, reference, threshold, k, max_steps, deg_out, phi_out):
    """Deg and phi of step k (:func:`deg_phi3`) where they are needed: for the stopping
    rule (``threshold`` not NaN: a Deg below it may be a bound) or recorded (``deg_out``,
    ``phi_out`` not empty: into row k, Deg exactly). Returns Deg (0 when not needed)."""
    stop_on_deg = not math.isnan(threshold)
    record_deg = deg_out.shape[0] > 0
    record_phi = phi_out.shape[0] > 0
    if not (stop_on_deg or record_deg or record_phi):
        return 0.0
    exact = record_deg or k >= max_steps
    deg, phi = deg_phi3(s, alpha, n_alpha, reference, threshold if stop_on_deg else 2.0, exact)
    if record_deg:
        deg_out[k] = deg
    if record_phi:
        phi_out[k] = phi
    return deg


@njit(cache=True, nogil=True)
def patience3(deg, threshold, patience, k, streak, k_first):
    """Eq. 23 with patience: the run of steps with ``Deg >= threshold`` after step k.

    Returns ``(streak, k_first, stopped)``: the run's length and first step, and whether
    it has lasted ``patience`` steps (then k_con is ``k_first``).
    """
    if deg < threshold:
        return 0, k_first, False
    if streak == 0:
        k_first = k
    return streak + 1, k_first, streak + 1 >= patience


@njit(cache=True, nogil=True)
def draw_noise3(rng, c_lo, ids, draws, drawn):
    """The noise of a step: for each drone in label order, ``c`` uniform on ``[c_lo, 1]``
    (the cosine of the polar angle), then the azimuth uniform on ``[0, 2 pi)``.

    Into ``draws`` (N, 2) by label, then ``drawn`` (N, 2) by sorted position (``ids``: the
    labels): the move reads them in its order, where a read by label (a random access in
    a large flock) would wait on memory inside the move's long arithmetic (28 ns a drone
    at N = 100,000); here the reads are independent and overlap.
    """
    for i in range(draws.shape[0]):
        draws[i, 0] = rng.uniform(c_lo, 1.0)
        draws[i, 1] = rng.uniform(0.0, _TWO_PI)
    for p in range(ids.shape[0]):
        i = ids[p]
        drawn[p, 0] = draws[i, 0]
        drawn[p, 1] = draws[i, 1]


@njit(cache=True, nogil=True)
def block_runs3(c, grid, box, start, lo, hi, sh):
    """The runs of sorted drones in the 3 x 3 x 3 block of cells around cell ``c``.

    Run r is drones ``lo[r]:hi[r]``, whose images next to cell ``c`` are
    shifted by ``sh[r, :]``; returns the number of runs (9 to 27; fewer at
    open edges). The three cells of a block row along x are one run except
    at the periodic x edges.
    """
    mx, my, mz = grid[0], grid[1], grid[2]
    periodic = box > 0.0
    cx = c % mx
    cy = (c // mx) % my
    cz = c // (mx * my)
    nr = 0
    for dz in range(-1, 2):
        rz, shz = wrap_cell(cz + dz, mz, box)
        if rz < 0:
            continue
        for dy in range(-1, 2):
            ry, shy = wrap_cell(cy + dy, my, box)
            if ry < 0:
                continue
            row = (rz * my + ry) * mx
            if not periodic or 1 <= cx <= mx - 2:
                a = max(cx - 1, 0)
                b = min(cx + 1, mx - 1)
                lo[nr] = start[row + a]
                hi[nr] = start[row + b + 1]
                sh[nr, 0] = 0.0
                sh[nr, 1] = shy
                sh[nr, 2] = shz
                nr += 1
                continue
            for dx in range(-1, 2):
                rx, shx = wrap_cell(cx + dx, mx, box)
                lo[nr] = start[row + rx]
                hi[nr] = start[row + rx + 1]
                sh[nr, 0] = shx
                sh[nr, 1] = shy
                sh[nr, 2] = shz
                nr += 1
    return nr


@njit(cache=True, nogil=True)
def layers3(s, alpha, layer, box, radius, hops, grid, start, brute, runs, queue):
    """Layer codes (1 + hops to the nearest alpha drone, capped at H + 1); returns N_alpha."""
    lo, hi, sh = runs
    n = s.shape[1]
    x = s[X]
    y = s[Y]
    z = s[Z]
    r2 = radius * radius
    far = hops + 1
    n_alpha = 0
    for q in range(n):
        if alpha[q]:
            layer[q] = 1
            queue[n_alpha] = q
            n_alpha += 1
        else:
            layer[q] = far
    head = 0
    tail = n_alpha
    code = 2
    mx, my = grid[0], grid[1]
    h, x0, y0, z0 = grid[3], grid[4], grid[5], grid[6]
    inv_h = 1.0 / h
    while head < tail and code < far:
        end = tail
        for t in range(head, end):
            a = queue[t]
            if brute:
                for q in range(n):
                    if layer[q] == far:
                        dx = minimum_image(x[q] - x[a], box)
                        dy = minimum_image(y[q] - y[a], box)
                        dz = minimum_image(z[q] - z[a], box)
                        d2 = dx * dx + dy * dy + dz * dz
                        if 0.0 < d2 <= r2:
                            layer[q] = code
                            queue[tail] = q
                            tail += 1
                continue
            c = (
                _cell_of(z[a], z0, inv_h, grid[2]) * my + _cell_of(y[a], y0, inv_h, my)
            ) * mx + _cell_of(x[a], x0, inv_h, mx)
            nr = block_runs3(c, grid, box, start, lo, hi, sh)
            for r in range(nr):
                for q in range(lo[r], hi[r]):
                    if layer[q] == far:
                        dx = x[q] + sh[r, 0] - x[a]
                        dy = y[q] + sh[r, 1] - y[a]
                        dz = z[q] + sh[r, 2] - z[a]
                        d2 = dx * dx + dy * dy + dz * dz
                        if 0.0 < d2 <= r2:
                            layer[q] = code
                            queue[tail] = q
                            tail += 1
        head = end
        code += 1
    return n_alpha


@njit(cache=True, nogil=True, fastmath={"reassoc"})
def _sums1(bx, by, bz, bu, bv, bw, t0, t8, xi, yi, zi, r2):
    """Weighted heading sums over candidates ``b*[t0:t8]`` (only the summation order relaxed).

    As the 2D engine's passes: whole buffers and a range (a slice made for a call costs
    numba two atomic reference counts), indexed unsigned (no check for negative indices
    that would turn the loads into gathers), and no call inside.
    """
    a = 0.0
    b = 0.0
    c = 0.0
    u0 = np.uint64(t0)
    for k in range(t8 - t0):
        t = u0 + np.uint64(k)
        dx = bx[t] - xi
        dy = by[t] - yi
        dz = bz[t] - zi
        d2 = dx * dx + dy * dy + dz * dz
        seen = (d2 <= r2) & (d2 > 0.0)
        a += bu[t] if seen else 0.0
        b += bv[t] if seen else 0.0
        c += bw[t] if seen else 0.0
    return a, b, c


@njit(cache=True, nogil=True, fastmath={"reassoc"})
def _sums2(bx, by, bz, bu, bv, bw, t0, t8, xi, yi, zi, xj, yj, zj, r2):
    """:func:`_sums1` for two drones at once: every candidate is loaded once."""
    ai = 0.0
    bi = 0.0
    ci = 0.0
    aj = 0.0
    bj = 0.0
    cj = 0.0
    u0 = np.uint64(t0)
    for k in range(t8 - t0):
        t = u0 + np.uint64(k)
        ex = bx[t]
        ey = by[t]
        ez = bz[t]
        u = bu[t]
        v = bv[t]
        w = bw[t]
        dx = ex - xi
        dy = ey - yi
        dz = ez - zi
        d2 = dx * dx + dy * dy + dz * dz
        seen = (d2 <= r2) & (d2 > 0.0)
        ai += u if seen else 0.0
        bi += v if seen else 0.0
        ci += w if seen else 0.0
        dx = ex - xj
        dy = ey - yj
        dz = ez - zj
        d2 = dx * dx + dy * dy + dz * dz
        seen = (d2 <= r2) & (d2 > 0.0)
        aj += u if seen else 0.0
        bj += v if seen else 0.0
        cj += w if seen else 0.0
    return ai, bi, ci, aj, bj, cj


@njit(cache=True, nogil=True, fastmath={"reassoc"})
def _weight_sum(bx, by, bz, bk, t0, t8, xi, yi, zi, r2):
    total = 0.0
    u0 = np.uint64(t0)
    for k in range(t8 - t0):
        t = u0 + np.uint64(k)
        dx = bx[t] - xi
        dy = by[t] - yi
        dz = bz[t] - zi
        d2 = dx * dx + dy * dy + dz * dz
        total += bk[t] if (d2 <= r2) & (d2 > 0.0) else 0.0
    return total


@njit(cache=True, nogil=True)
def slab_entries3(grid, box, start):
    """The most entries a slab of :func:`fill_slab3` needs, its padding included."""
    mx, my, mz = grid
    # Each layer's drones as a slab holds them: with the periodic images of its first
    # and last rows and columns.
    per_layer = np.zeros(mz, np.int64)
    for cz in range(mz):
        base = cz * my * mx
        if start[base] == start[base + my * mx]:
            continue
        count = 0
        for ey in range(my + 2):
            ry, _ = wrap_cell(ey - 1, my, box)
            if ry < 0:
                continue
            row = base + ry * mx
            count += start[row + mx] - start[row]
            if box > 0.0:
                count += start[row + 1] - start[row] + start[row + mx] - start[row + mx - 1]
        per_layer[cz] = count
    most = 0
    for cz in range(mz):
        entries = 0
        for dz in range(-1, 2):
            rz, _ = wrap_cell(cz + dz, mz, box)
            if rz >= 0:
                entries += per_layer[rz]
        most = max(most, entries)
    return most + (my + 3) * PAD


@njit(cache=True, nogil=True)
def fill_slab3(cz, grid, box, start, src, band, col):
    """Copy the drones of layers cz - 1, cz, cz + 1, shifted next to layer cz, into ``band``.

    The slab is ordered by row, then column, then layer: for each row ``ey = 0 .. my + 1``
    (row ``ey - 1``; in the periodic cube rows -1 and my are the images of the last and
    first rows) and each column ``ex = 0 .. mx + 1`` (likewise), the column's cells of the
    three layers; every row is followed by ``PAD`` far-away weightless entries.
    ``col[ey * (mx + 3) + ex]`` is where a column starts (``ex = mx + 2``: the row's end).
    The 27-cell block of cell ``(cx, cy, cz)`` is then the three ranges ``col[e * (mx + 3)
    + cx] : col[e * (mx + 3) + cx + 3]``, ``e = cy .. cy + 2``, and each drone is copied
    into 3 slabs (a band of 3 x 3 rows for each row of cells, one range a block, copies
    it into 9: 2.7 times the copying, for a third of the ranges).

    ``src`` is ``(x, y, z, wv, wk)`` by sorted position (wv: (3, N) weighted headings; wk:
    the weights, copied only when not empty) and ``band`` the buffers ``(bx, by, bz, bu,
    bv, bw, bk)`` (:func:`slab_entries3` long). Returns the slab's length.
    """
    mx, my, mz = grid
    x, y, z, wv, wk = src
    bx, by, bz, bu, bv, bw, bk = band
    wu_ = wv[0]
    wv_ = wv[1]
    ww_ = wv[2]
    weighted = wk.shape[0] > 0
    layers = np.empty(3, np.int64)
    shz = np.empty(3)
    nz = 0
    for dz in range(-1, 2):
        rz, oz = wrap_cell(cz + dz, mz, box)
        if rz < 0:
            continue
        layers[nz] = rz * my * mx
        shz[nz] = oz
        nz += 1
    w = mx + 3
    nb = 0
    for ey in range(my + 2):
        ry, oy = wrap_cell(ey - 1, my, box)
        if ry < 0:
            col[ey * w : ey * w + w] = nb
            continue
        for ex in range(mx + 2):
            col[ey * w + ex] = nb
            cx, ox = wrap_cell(ex - 1, mx, box)
            if cx < 0:
                continue
            for k in range(nz):
                c = layers[k] + ry * mx + cx
                oz = shz[k]
                q0 = start[c]
                for j in range(start[c + 1] - q0):
                    q = q0 + j
                    t = nb + j
                    bx[t] = x[q] + ox
                    by[t] = y[q] + oy
                    bz[t] = z[q] + oz
                    bu[t] = wu_[q]
                    bv[t] = wv_[q]
                    bw[t] = ww_[q]
                    if weighted:
                        bk[t] = wk[q]
                nb += start[c + 1] - q0
        col[ey * w + mx + 2] = nb
        for t in range(nb, nb + PAD):
            bx[t] = np.inf
            by[t] = np.inf
            bz[t] = np.inf
            bu[t] = 0.0
            bv[t] = 0.0
            bw[t] = 0.0
            if weighted:
                bk[t] = 0.0
        nb += PAD
    return nb


@njit(cache=True, nogil=True)
def block_ranges3(col, w, cx, cy):
    """The three ranges ``(a0, a8, b0, b8, c0, c8)`` of cell (cx, cy)'s block in a slab.

    Each rounded up to a multiple of 8: the extra entries are two columns away (never
    neighbours) or the row's far-away padding.
    """
    a0 = col[cy * w + cx]
    b0 = col[(cy + 1) * w + cx]
    c0 = col[(cy + 2) * w + cx]
    a8 = a0 + (col[cy * w + cx + 3] - a0 + 7) // 8 * 8
    b8 = b0 + (col[(cy + 1) * w + cx + 3] - b0 + 7) // 8 * 8
    c8 = c0 + (col[(cy + 2) * w + cx + 3] - c0 + 7) // 8 * 8
    return a0, a8, b0, b8, c0, c8


@njit(cache=True, nogil=True)
def slab_buffers3(size, weighted):
    """The buffers ``(bx, by, bz, bu, bv, bw, bk)`` of a slab of ``size`` entries."""
    return (np.empty(size), np.empty(size), np.empty(size), np.empty(size), np.empty(size),
            np.empty(size), np.empty(size if weighted else 0))  # fmt: skip


@njit(cache=True, nogil=True)
def heading_sums3(s, wv, wk, box, radius, grid, start, brute, out, out_w):
    """``w_i`` (into ``out``, (3, N)) and, when ``wk`` is not empty, ``W_i`` (``out_w``).

    ``wv`` (3, N): the weighted unit headings by sorted position; ``wk``: the
    weights. Layer by layer, the drones of the layer and of the two next to it are
    copied once into a slab (:func:`fill_slab3`), where a cell's 27-cell block is three
    contiguous ranges, and every drone of the cell is summed over them (two at a time).
    """
    n = s.shape[1]
    x = s[X]
    y = s[Y]
    z = s[Z]
    r2 = radius * radius
    weighted = wk.shape[0] > 0
    if brute:
        for p in range(n):
            a = 0.0
            b = 0.0
            c = 0.0
            ws = 0.0
            for q in range(n):
                dx = minimum_image(x[q] - x[p], box)
                dy = minimum_image(y[q] - y[p], box)
                dz = minimum_image(z[q] - z[p], box)
                d2 = dx * dx + dy * dy + dz * dz
                if 0.0 < d2 <= r2:
                    a += wv[0, q]
                    b += wv[1, q]
                    c += wv[2, q]
                    if weighted:
                        ws += wk[q]
            out[0, p] = a
            out[1, p] = b
            out[2, p] = c
            if weighted:
                out_w[p] = ws
        return
    mx, my, mz = grid[0], grid[1], grid[2]
    g = (mx, my, mz)
    band = slab_buffers3(slab_entries3(g, box, start), weighted)
    bx, by, bz, bu, bv, bw, bk = band
    w = mx + 3
    col = np.empty((my + 2) * w, np.int64)
    for cz in range(mz):
        if start[cz * my * mx] == start[(cz + 1) * my * mx]:
            continue
        fill_slab3(cz, g, box, start, (x, y, z, wv, wk), band, col)
        for cy in range(my):
            base = (cz * my + cy) * mx
            if start[base] == start[base + mx]:
                continue
            for cx in range(mx):
                p0 = start[base + cx]
                p1 = start[base + cx + 1]
                if p0 == p1:
                    continue
                a0, a8, b0, b8, c0, c8 = block_ranges3(col, w, cx, cy)
                p = p0
                while p + 1 < p1:
                    xi, yi, zi, xj, yj, zj = x[p], y[p], z[p], x[p + 1], y[p + 1], z[p + 1]
                    a1, b1, c1, d1, e1, f1 = _sums2(bx, by, bz, bu, bv, bw, a0, a8, xi, yi, zi,
                                                    xj, yj, zj, r2)  # fmt: skip
                    a2, b2, c2, d2, e2, f2 = _sums2(bx, by, bz, bu, bv, bw, b0, b8, xi, yi, zi,
                                                    xj, yj, zj, r2)  # fmt: skip
                    a3, b3, c3, d3, e3, f3 = _sums2(bx, by, bz, bu, bv, bw, c0, c8, xi, yi, zi,
                                                    xj, yj, zj, r2)  # fmt: skip
                    out[0, p] = a1 + a2 + a3
                    out[1, p] = b1 + b2 + b3
                    out[2, p] = c1 + c2 + c3
                    out[0, p + 1] = d1 + d2 + d3
                    out[1, p + 1] = e1 + e2 + e3
                    out[2, p + 1] = f1 + f2 + f3
                    p += 2
                if p < p1:
                    xi, yi, zi = x[p], y[p], z[p]
                    a1, b1, c1 = _sums1(bx, by, bz, bu, bv, bw, a0, a8, xi, yi, zi, r2)
                    a2, b2, c2 = _sums1(bx, by, bz, bu, bv, bw, b0, b8, xi, yi, zi, r2)
                    a3, b3, c3 = _sums1(bx, by, bz, bu, bv, bw, c0, c8, xi, yi, zi, r2)
                    out[0, p] = a1 + a2 + a3
                    out[1, p] = b1 + b2 + b3
                    out[2, p] = c1 + c2 + c3
                if weighted:
                    for p in range(p0, p1):
                        xi, yi, zi = x[p], y[p], z[p]
                        wa = _weight_sum(bx, by, bz, bk, a0, a8, xi, yi, zi, r2)
                        wb = _weight_sum(bx, by, bz, bk, b0, b8, xi, yi, zi, r2)
                        out_w[p] = wa + wb + _weight_sum(bx, by, bz, bk, c0, c8, xi, yi, zi, r2)


@njit(cache=True, nogil=True)
def basis(ux, uy, uz):
    """An orthonormal basis ``(t1, t2)`` of the plane normal to the unit vector u.

    Duff et al. 2017 ("Building an orthonormal basis, revisited"):
    ``sign = copysign(1, uz)``, ``a = -1 / (sign + uz)``, ``b = ux uy a``,
    ``t1 = (1 + sign ux^2 a, sign b, -sign ux)``, ``t2 = (b, sign + uy^2 a, -uy)``.
    """
    sign = math.copysign(1.0, uz)
    a = -1.0 / (sign + uz)
    b = ux * uy * a
    return (1.0 + sign * ux * ux * a, sign * b, -sign * ux), (b, sign + uy * uy * a, -uy)


@njit(cache=True, nogil=True)
def cap_turn(ux, uy, uz, c, phi):
    """The unit vector at polar angle arccos(c) and azimuth phi around u (:func:`basis`)."""
    t1, t2 = basis(ux, uy, uz)
    st = math.sqrt(max(0.0, 1.0 - c * c))
    a = st * math.cos(phi)
    b = st * math.sin(phi)
    return (a * t1[0] + b * t2[0] + c * ux, a * t1[1] + b * t2[1] + c * uy,
            a * t1[2] + b * t2[2] + c * uz)  # fmt: skip


@njit(cache=True, nogil=True)
def _unit(a, b, c, ka, kb, kc):
    """``(a, b, c)`` normalised; ``(ka, kb, kc)`` when it is the zero vector."""
    if a == 0.0 and b == 0.0 and c == 0.0:
        return ka, kb, kc
    m = max(abs(a), abs(b), abs(c))  # (scaled: no underflow of tiny sums)
    a /= m
    b /= m
    c /= m
    h = math.sqrt(a * a + b * b + c * c)
    return a / h, b / h, c / h


@njit(cache=True, nogil=True)
def new_heading(w, wsum, e, noise_model, eta, c, phi, noisy):
    """A drone's new unit heading from ``w`` (3 sums), ``wsum`` (W_i) and its heading ``e``."""
    ux, uy, uz = _unit(w[0], w[1], w[2], e[0], e[1], e[2])
    if not noisy:
        return ux, uy, uz
    if noise_model == ANGULAR:
        return cap_turn(ux, uy, uz, c, phi)
    st = math.sqrt(max(0.0, 1.0 - c * c))
    xx = eta * st * math.cos(phi)
    xy = eta * st * math.sin(phi)
    xz = eta * c
    if noise_model == VECTORIAL:
        if wsum > 0.0:
            mx = w[0] / wsum
            my = w[1] / wsum
            mz = w[2] / wsum
        else:
            mx, my, mz = e[0], e[1], e[2]
    else:
        mx, my, mz = ux, uy, uz
    return _unit(mx + xx, my + xy, mz + xz, ux, uy, uz)


@njit(cache=True, nogil=True)
def deg_phi3(s, alpha, n_alpha, ref, threshold, exact):
    """Deg and phi of the sorted state; ``ref[0]`` NaN: VEM's normalised mean heading.

    Unless ``exact``, a returned ``deg < threshold`` may be an upper bound
    (angle >= |sin angle| = |e x e_d|).
    """
    n = s.shape[1]
    sx = 0.0
    sy = 0.0
    sz = 0.0
    for q in range(n):
        sx += s[EX, q]
        sy += s[EY, q]
        sz += s[EZ, q]
    norm = math.sqrt(sx * sx + sy * sy + sz * sz)
    phi = norm / n
    if math.isnan(ref[0]):
        if norm > 0.0:
            rx, ry, rz = sx / norm, sy / norm, sz / norm
        else:
            rx, ry, rz = 1.0, 0.0, 0.0
    else:
        rx, ry, rz = ref[0], ref[1], ref[2]
    n_free = n - n_alpha
    if n_free == 0:
        return 1.0, phi
    if not exact:
        bound = 0.0
        for q in range(n):
            if not alpha[q]:
                cx = s[EY, q] * rz - s[EZ, q] * ry
                cy = s[EZ, q] * rx - s[EX, q] * rz
                cz = s[EX, q] * ry - s[EY, q] * rx
                bound += math.sqrt(cx * cx + cy * cy + cz * cz)
        deg = (math.pi - bound / n_free) / math.pi
        if deg < threshold:
            return deg, phi
    dev = 0.0
    for q in range(n):
        if not alpha[q]:
            cx = s[EY, q] * rz - s[EZ, q] * ry
            cy = s[EZ, q] * rx - s[EX, q] * rz
            cz = s[EX, q] * ry - s[EY, q] * rx
            dot = s[EX, q] * rx + s[EY, q] * ry + s[EZ, q] * rz
            dev += math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), dot)
    return (math.pi - dev / n_free) / math.pi, phi


# --- 3D flights (docs/3d.md, "3D flights") ------------------------------------------
#
# Obstacles: a kind and six numbers. HALF_SPACE (px, py, pz, nx, ny, nz): a point
# of the plane and the unit normal into free space, inside (p - P) . n < 0;
# SPHERE (cx, cy, cz, R, 0, 0); CYLINDER (cx, cy, R, 0, 0, 0), vertical.

HALF_SPACE = 0
SPHERE = 1
CYLINDER = 2

# Per-drone sums of a flight step, one row each: the weighted alignment sum
# (3), c_rep rep + c_att att (3, scaled by a power of two), drones closer than
# `safety` and at distance 0 (both counting the drone itself), and the
# smallest squared distance within reach.
AX, AY, AZ, FX3, FY3, FZ3, CLOSE3, ZERO3, MIND3 = 0, 1, 2, 3, 4, 5, 6, 7, 8
NSUM3 = 9
# A tangent projection this short (squared) counts as 0 (docs/3d.md, "3D flights").
_TINY2 = 1e-24


@njit(cache=True, nogil=True)
def signed_distance3(kind, g, x, y, z):
    """Distance from ``(x, y, z)`` to the obstacle's surface, negative inside."""
    if kind == HALF_SPACE:
        return (x - g[0]) * g[3] + (y - g[1]) * g[4] + (z - g[2]) * g[5]
    if kind == SPHERE:
        dx = x - g[0]
        dy = y - g[1]
        dz = z - g[2]
        return math.sqrt(dx * dx + dy * dy + dz * dz) - g[3]
    return math.hypot(x - g[0], y - g[1]) - g[2]


@njit(cache=True, nogil=True)
def surface_normal3(kind, g, x, y, z):
    """The outward unit normal at the surface point nearest ``(x, y, z)``.

    At a sphere's centre: +z; on a cylinder's axis: +x (every surface point
    is then nearest).
    """
    if kind == HALF_SPACE:
        return g[3], g[4], g[5]
    if kind == SPHERE:
        return _unit(x - g[0], y - g[1], z - g[2], 0.0, 0.0, 1.0)
    a, b, _ = _unit(x - g[0], y - g[1], 0.0, 1.0, 0.0, 0.0)
    return a, b, 0.0


@njit(cache=True, nogil=True)
def avoidance3(kind, g, fixed, x, y, z, ex, ey, ez):
    """The avoidance heading of a drone at ``(x, y, z)`` flying the unit heading ``e``.

    ``fixed`` (3,), not NaN: that unit vector. Else along the surface: ``e``
    projected on the tangent plane at the nearest surface point, normalised;
    where that projection is 0 (its length <= 1e-12: the heading along the
    normal, up to rounding), the tangent direction closest to +z (+z
    projected); where that is 0 too (a horizontal tangent plane), the first
    vector of the plane's basis (:func:`basis` of the normal).
    """
    if not math.isnan(fixed[0]):
        return fixed[0], fixed[1], fixed[2]
    nx, ny, nz = surface_normal3(kind, g, x, y, z)
    d = ex * nx + ey * ny + ez * nz
    tx = ex - d * nx
    ty = ey - d * ny
    tz = ez - d * nz
    if tx * tx + ty * ty + tz * tz > _TINY2:
        return _unit(tx, ty, tz, 0.0, 0.0, 1.0)
    tx = -nz * nx
    ty = -nz * ny
    tz = 1.0 - nz * nz
    if tx * tx + ty * ty + tz * tz > _TINY2:
        return _unit(tx, ty, tz, 0.0, 0.0, 1.0)
    t1, _ = basis(nx, ny, nz)
    return t1[0], t1[1], t1[2]


@njit(cache=True, nogil=True)
def point_segment3(px, py, pz, ax, ay, az, bx, by, bz):
    """Distance from ``p`` to the segment from ``a`` to ``b`` in 3D."""
    ex = bx - ax
    ey = by - ay
    ez = bz - az
    den = ex * ex + ey * ey + ez * ez
    t = 0.0
    if den > 0.0:
        t = min(max(((px - ax) * ex + (py - ay) * ey + (pz - az) * ez) / den, 0.0), 1.0)
    dx = px - ax - t * ex
    dy = py - ay - t * ey
    dz = pz - az - t * ez
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@njit(cache=True, nogil=True)
def cross_track3(px, py, pz, wp, closed, heading, start):
    """Distance from ``p`` to the path: the 3D polyline, or the line through ``start``
    along the unit ``heading`` (a constant heading; ``heading[0]`` NaN: waypoints)."""
    if not math.isnan(heading[0]):
        dx = px - start[0]
        dy = py - start[1]
        dz = pz - start[2]
        cx = dy * heading[2] - dz * heading[1]
        cy = dz * heading[0] - dx * heading[2]
        cz = dx * heading[1] - dy * heading[0]
        return math.sqrt(cx * cx + cy * cy + cz * cz)
    p = wp.shape[0]
    if p == 1:
        return point_segment3(px, py, pz, wp[0, 0], wp[0, 1], wp[0, 2], wp[0, 0], wp[0, 1],
                              wp[0, 2])  # fmt: skip
    best = math.inf
    legs = p if closed else p - 1
    for s in range(legs):
        e = (s + 1) % p
        best = min(best, point_segment3(px, py, pz, wp[s, 0], wp[s, 1], wp[s, 2], wp[e, 0],
                                        wp[e, 1], wp[e, 2]))  # fmt: skip
    return best


@njit(cache=True, nogil=True, fastmath={"reassoc"})
def _d2_pass3(bx, by, bz, t0, t8, xi, yi, zi, xj, yj, zj, di, dj, o):
    """The squared distances from drones i and j to candidates ``b*[t0:t8]``, into
    ``di[o:]`` and ``dj[o:]``. As :func:`_sums1`: whole buffers, a range indexed
    unsigned, no call."""
    u0 = np.uint64(t0)
    uo = np.uint64(o)
    for k in range(t8 - t0):
        t = u0 + np.uint64(k)
        ex = bx[t]
        ey = by[t]
        ez = bz[t]
        dx = xi - ex
        dy = yi - ey
        dz = zi - ez
        di[uo + np.uint64(k)] = dx * dx + dy * dy + dz * dz
        dx = xj - ex
        dy = yj - ey
        dz = zj - ez
        dj[uo + np.uint64(k)] = dx * dx + dy * dy + dz * dz


@njit(cache=True, nogil=True, fastmath={"reassoc"})
def _d2_pass1(bx, by, bz, n, xi, yi, zi, di):
    """:func:`_d2_pass3` for one drone over candidates ``b*[0:n]`` (the brute force)."""
    for t in range(n):
        dx = xi - bx[t]
        dy = yi - by[t]
        dz = zi - bz[t]
        di[t] = dx * dx + dy * dy + dz * dz


@njit(cache=True, nogil=True)
def _compact1(di, n, lim2, idx):
    """:func:`_compact3` for one drone: the candidates ``0:n`` with ``d^2 <= lim2`` into
    ``idx``; returns their count."""
    m = np.uint64(0)
    one = np.uint64(1)
    nil = np.uint64(0)
    for t in range(n):
        idx[m] = t
        m += one if di[t] <= lim2 else nil
    return np.int64(m)


@njit(cache=True, nogil=True)
def _compact3(di, dj, o, t0, t8, lim2, idx, mi, mj):
    """Append to ``idx[mi:]`` the candidates ``t0:t8`` with ``d^2 <= lim2`` (d^2 in
    ``di[o:]``), and to ``idx[mj:]`` drone j's (``dj``); returns the new ends. A
    branch-free store each, indexed unsigned."""
    uo = np.uint64(o)
    ui = np.uint64(mi)
    uj = np.uint64(mj)
    one = np.uint64(1)
    nil = np.uint64(0)
    for k in range(t8 - t0):
        t = t0 + k
        idx[ui] = t
        idx[uj] = t
        ui += one if di[uo + np.uint64(k)] <= lim2 else nil
        uj += one if dj[uo + np.uint64(k)] <= lim2 else nil
    return np.int64(ui), np.int64(uj)


@njit(cache=True, nogil=True, fastmath={"reassoc"}, error_model="numpy")
def _near_pass3(bx, by, bz, bu, bv, bw, idx, k0, k8, xi, yi, zi, ra2, forces, reach2, s2,
                best2):  # fmt: skip
    """Every term of eq. 16-17 in 3D for the drone at ``(xi, yi, zi)`` over the candidates
    ``b*[idx[k0:k8]]``.

    As the 2D engine's: ``forces = (r_rep, r_att, c_rep / r_rep, c_att / (r_att -
    r_rep))`` (scaled), one factor ``(r_rep - d) / d`` times the constant of the range;
    only the order of summation relaxed; every range test exact; a candidate at distance
    0 adds to no term. Returns the alignment sum, the forces, the drones closer than
    ``safety`` and at distance 0, and how many within reach are closer than ``best2``.
    """
    r_rep, r_att, k_rep, k_att = forces
    ax = 0.0
    ay = 0.0
    az = 0.0
    fx = 0.0
    fy = 0.0
    fz = 0.0
    close = 0.0
    zero = 0.0
    closer = 0.0
    for k in range(k0, k8):
        t = idx[k]
        dx = xi - bx[t]  # x_ij = x_i - x_j points from j to i
        dy = yi - by[t]
        dz = zi - bz[t]
        d2 = dx * dx + dy * dy + dz * dz
        seen = d2 > 0.0
        aligned = seen & (d2 <= ra2)
        ax += bu[t] if aligned else 0.0
        ay += bv[t] if aligned else 0.0
        az += bw[t] if aligned else 0.0
        d = math.sqrt(d2)
        inside = seen & (d <= r_att)
        w = (r_rep - d) / d * (k_rep if d <= r_rep else k_att)
        fx += w * dx if inside else 0.0
        fy += w * dy if inside else 0.0
        fz += w * dz if inside else 0.0
        close += 1.0 if d2 < s2 else 0.0
        zero += 1.0 if d2 == 0.0 else 0.0
        closer += 1.0 if seen & (d2 <= reach2) & (d2 < best2) else 0.0
    return ax, ay, az, fx, fy, fz, close, zero, closer


@njit(cache=True, nogil=True)
def _closest3(bx, by, bz, idx, k0, k1, xi, yi, zi, reach2):
    """The smallest ``0 < d^2 <= reach2`` to the candidates ``idx[k0:k1]`` (inf if none)."""
    mind = np.inf
    for k in range(k0, k1):
        t = idx[k]
        dx = xi - bx[t]
        dy = yi - by[t]
        dz = zi - bz[t]
        d2 = dx * dx + dy * dy + dz * dz
        if 0.0 < d2 <= reach2 and d2 < mind:
            mind = d2
    return mind


@njit(cache=True, nogil=True)
def near_limit3(ra2, r_att, reach2, s2):
    """A bound on the ``d^2`` of every candidate that adds to a term of a flight step.

    The alignment, the safety distance and the reach test ``d^2`` itself; the forces test
    ``d = sqrt(d^2) <= r_att``, and as ``sqrt`` is correctly rounded that implies ``d^2 <=
    r_att^2 (1 + 2^-51)``: the margin is far wider. A tiny ``r_att`` (whose square loses
    precision) leaves every candidate in.
    """
    att2 = r_att * r_att * (1.0 + 1e-12) if r_att > 1e-100 else np.inf
    return max(ra2, att2, reach2, s2)


@njit(cache=True, nogil=True)
def flight_sums3(s, wv, box, grid, start, brute, ra2, forces, reach2, s2, best2, out):
    """Every term of eq. 16-17 in 3D for every drone, into the rows ``AX`` ... ``MIND3`` of
    ``out``; returns ``best2`` lowered to the smallest squared pair distance within reach
    seen.

    ``wv`` (3, N): the weighted unit headings by sorted position. Slab by slab, as
    :func:`heading_sums3`. A 27-cell block of side ``h >= reach`` holds ``27 h^3 rho``
    candidates and the ball of radius ``reach`` only ``4/3 pi reach^3 rho`` of them (15.5 %
    at most), and the forces need a square root and a division each: so for each drone one
    vectorised pass writes the candidates' ``d^2`` (:func:`_d2_pass3`), those within the
    ball (:func:`near_limit3`) are listed (:func:`_compact3`), and every term is summed over
    that list alone (:func:`_near_pass3`, padded with far-away entries to whole vectors).
    The closest candidate within reach is looked for (a minimum does not vectorise) only
    when one is closer than ``best2``, the smallest squared pair distance of the flight so
    far; else ``MIND3`` is inf.
    """
    n = s.shape[1]
    x = s[X]
    y = s[Y]
    z = s[Z]
    lim2 = near_limit3(ra2, forces[1], reach2, s2)
    if brute:  # a periodic cube too small for cells: every drone at its minimum image
        size = n
        bx, by, bz, bu, bv, bw, bk = slab_buffers3(n + 1, False)
        for q in range(n):
            bu[q] = wv[0, q]
            bv[q] = wv[1, q]
            bw[q] = wv[2, q]
    else:
        mx, my, mz = grid[0], grid[1], grid[2]
        size = slab_entries3((mx, my, mz), box, start)
        bx, by, bz, bu, bv, bw, bk = slab_buffers3(size + 1, False)
    far = size  # one far-away weightless entry past the candidates: the lists' padding
    bx[far] = by[far] = bz[far] = np.inf
    bu[far] = bv[far] = bw[far] = 0.0
    di = np.empty(size)
    dj = np.empty(0 if brute else size)
    half = size + 8
    idx = np.empty(half if brute else 2 * half, np.int64)  # i's list, then from `half` j's
    if brute:
        for p in range(n):
            xi, yi, zi = x[p], y[p], z[p]
            for q in range(n):
                bx[q] = xi + minimum_image(x[q] - xi, box)
                by[q] = yi + minimum_image(y[q] - yi, box)
                bz[q] = zi + minimum_image(z[q] - zi, box)
            _d2_pass1(bx, by, bz, n, xi, yi, zi, di)
            mi = _compact1(di, n, lim2, idx)
            m8 = (mi + 7) // 8 * 8
            for k in range(mi, m8):
                idx[k] = far
            sums = _near_pass3(bx, by, bz, bu, bv, bw, idx, 0, m8, xi, yi, zi, ra2, forces,
                               reach2, s2, best2)  # fmt: skip
            for r in range(MIND3):
                out[r, p] = sums[r]
            mind = _closest3(bx, by, bz, idx, 0, mi, xi, yi, zi, reach2) if sums[8] else np.inf
            out[MIND3, p] = mind
            best2 = min(best2, mind)
        return best2
    g = (mx, my, mz)
    band = (bx, by, bz, bu, bv, bw, bk)
    w = mx + 3
    col = np.empty((my + 2) * w, np.int64)
    for cz in range(mz):
        if start[cz * my * mx] == start[(cz + 1) * my * mx]:
            continue
        fill_slab3(cz, g, box, start, (x, y, z, wv, bk), band, col)
        for cy in range(my):
            base = (cz * my + cy) * mx
            if start[base] == start[base + mx]:
                continue
            for cx in range(mx):
                p0 = start[base + cx]
                p1 = start[base + cx + 1]
                if p0 == p1:
                    continue
                a0, a8, b0, b8, c0, c8 = block_ranges3(col, w, cx, cy)
                ob = a8 - a0
                oc = ob + b8 - b0
                for p in range(p0, p1, 2):  # two drones at a time: each candidate loaded once
                    q = min(p + 1, p1 - 1)  # (a cell's odd last drone twice)
                    xi, yi, zi, xj, yj, zj = x[p], y[p], z[p], x[q], y[q], z[q]
                    _d2_pass3(bx, by, bz, a0, a8, xi, yi, zi, xj, yj, zj, di, dj, 0)
                    _d2_pass3(bx, by, bz, b0, b8, xi, yi, zi, xj, yj, zj, di, dj, ob)
                    _d2_pass3(bx, by, bz, c0, c8, xi, yi, zi, xj, yj, zj, di, dj, oc)
                    mi, mj = _compact3(di, dj, 0, a0, a8, lim2, idx, 0, half)
                    mi, mj = _compact3(di, dj, ob, b0, b8, lim2, idx, mi, mj)
                    mi, mj = _compact3(di, dj, oc, c0, c8, lim2, idx, mi, mj)
                    m8 = (mi + 7) // 8 * 8  # padded to whole vectors
                    for k in range(mi, m8):
                        idx[k] = far
                    sums = _near_pass3(bx, by, bz, bu, bv, bw, idx, 0, m8, xi, yi, zi, ra2,
                                       forces, reach2, s2, best2)  # fmt: skip
                    for r in range(MIND3):
                        out[r, p] = sums[r]
                    mind = np.inf
                    if sums[8] > 0.0:
                        mind = _closest3(bx, by, bz, idx, 0, mi, xi, yi, zi, reach2)
                    out[MIND3, p] = mind
                    best2 = min(best2, mind)
                    if q == p:
                        continue
                    m8 = half + (mj - half + 7) // 8 * 8
                    for k in range(mj, m8):
                        idx[k] = far
                    sums = _near_pass3(bx, by, bz, bu, bv, bw, idx, half, m8, xj, yj, zj, ra2,
                                       forces, reach2, s2, best2)  # fmt: skip
                    for r in range(MIND3):
                        out[r, q] = sums[r]
                    mind = np.inf
                    if sums[8] > 0.0:
                        mind = _closest3(bx, by, bz, idx, half, mj, xj, yj, zj, reach2)
                    out[MIND3, q] = mind
                    best2 = min(best2, mind)
    return best2


@njit(cache=True, nogil=True)
def _norm3(a, b, c):
    """``|(a, b, c)|`` without underflow or overflow of the squares."""
    n2 = a * a + b * b + c * c
    if 1e-290 < n2 < 1e290:
        return math.sqrt(n2)
    m = max(abs(a), abs(b), abs(c))
    if m == 0.0:
        return 0.0
    a /= m
    b /= m
    c /= m
    return m * math.sqrt(a * a + b * b + c * c)


# --- Real-world conditions of 3D flights (docs/realworld.md, "In 3D") ------------------
#
# As the 2D engine's (kernels/engine.py, kernels/radio.py), with 3-vectors. The radio's
# random numbers are the 2D radio's counter-based hash (kernels/radio.py), streams: 0 the
# loss; 1, 2 the received position's Box-Muller pair (x, y) and 5, 6 a third pair whose
# first normal is z; 3, 4 the heading's (its first normal: the tilt angle) and 7 the
# tilt's direction.

# |(z1, z2)| and |z5| are each at most 8.5717 (Box-Muller from 53-bit uniforms): a
# received position is never farther than sqrt(2) 8.5717 = 12.13 sigma_pos from the sent
# one.
NOISE_BOUND3 = 12.2


@njit(cache=True, nogil=True)
def turn_towards(rx, ry, rz, vx, vy, vz, cr, cos_om, sin_om):
    """``v`` turned, at its speed, to the angle ``omega`` (cos, sin given) from the unit ``r``.

    In the plane of ``r`` and ``v`` (``cr = |r x v|``; towards ``v``'s side: the
    direction ``(r x v) x r``); where ``v`` is exactly opposite ``r`` (``cr = 0``), towards
    ``z x r`` (counter-clockwise about +z, as in 2D) or, for ``r`` along z, the first
    vector of :func:`basis`.
    """
    sp = _norm3(vx, vy, vz)
    if cr > 0.0:
        cx = ry * vz - rz * vy
        cy = rz * vx - rx * vz
        cz = rx * vy - ry * vx
        qx, qy, qz = _unit(cy * rz - cz * ry, cz * rx - cx * rz, cx * ry - cy * rx, 0.0, 0.0,
                           0.0)  # fmt: skip
    else:
        qx, qy, qz = _unit(-ry, rx, 0.0, 0.0, 0.0, 0.0)
    if qx == 0.0 and qy == 0.0 and qz == 0.0:
        t1, _ = basis(rx, ry, rz)
        qx, qy, qz = t1[0], t1[1], t1[2]
    return (sp * (rx * cos_om + qx * sin_om), sp * (ry * cos_om + qy * sin_om),
            sp * (rz * cos_om + qz * sin_om))  # fmt: skip


@njit(cache=True, nogil=True)
def bounded_velocity3(v, o, h, dv_max, turning, omega_max, cos_om, sin_om):
    """The desired velocity ``v`` within the dynamics' bounds; ``(vx, vy, vz, changed)``.

    ``v``, ``o`` (the previous velocity) and ``h`` (the unit heading, which the turn is
    measured from where ``o`` is 0) as 3-tuples. As the 2D engine's ``bounded_velocity``:
    first ``|v - o| <= dv_max`` along the straight line from ``o``; then a turn of more
    than ``omega_max`` from ``o``'s direction (the angle ``atan2(|r x v|, r . v)``) is cut
    to ``omega_max`` at the same speed (:func:`turn_towards`).
    """
    vx, vy, vz = v
    ox, oy, oz = o
    changed = False
    ex = vx - ox
    ey = vy - oy
    ez = vz - oz
    e = _norm3(ex, ey, ez)
    if e > dv_max:
        f = dv_max / e
        vx = ox + ex * f
        vy = oy + ey * f
        vz = oz + ez * f
        changed = True
    if turning:
        s = _norm3(ox, oy, oz)
        if s > 0.0:
            rx, ry, rz = ox / s, oy / s, oz / s
        else:
            rx, ry, rz = h
        cr = _norm3(ry * vz - rz * vy, rz * vx - rx * vz, rx * vy - ry * vx)
        dp = rx * vx + ry * vy + rz * vz
        if (cr != 0.0 or dp != 0.0) and math.atan2(cr, dp) > omega_max:
            vx, vy, vz = turn_towards(rx, ry, rz, vx, vy, vz, cr, cos_om, sin_om)
            changed = True
    return vx, vy, vz, changed


@njit(cache=True, nogil=True)
def tilt(ex, ey, ez, t, phi):
    """The unit vector at the angle ``t`` from the unit ``e``, towards the azimuth ``phi``
    of :func:`basis`'s plane: ``cos(t) e + sin(t) (cos(phi) t1 + sin(phi) t2)``."""
    t1, t2 = basis(ex, ey, ez)
    ct = math.cos(t)
    a = math.sin(t) * math.cos(phi)
    b = math.sin(t) * math.sin(phi)
    return (a * t1[0] + b * t2[0] + ct * ex, a * t1[1] + b * t2[1] + ct * ey,
            a * t1[2] + b * t2[2] + ct * ez)  # fmt: skip


@njit(cache=True, nogil=True)
def live_cohesion3(s, gone, box):
    """The live drones' mean distance to their centroid (NaN if none is live).

    In the periodic cube the centroid is, per axis, the circular mean of the coordinates
    (angles 2 pi x / L), and distances are minimum images. ``gone``: bool by sorted
    position (length 0: nobody failed).
    """
    n = s.shape[1]
    masked = gone.shape[0] > 0
    live = 0
    c = np.zeros(3)
    sn = np.zeros(3)
    cs = np.zeros(3)
    for p in range(n):
        if masked and gone[p]:
            continue
        live += 1
        for a in range(3):
            if box > 0.0:
                t = 2.0 * math.pi * s[a, p] / box
                sn[a] += math.sin(t)
                cs[a] += math.cos(t)
            else:
                c[a] += s[a, p]
    if live == 0:
        return math.nan
    for a in range(3):
        if box > 0.0:
            c[a] = (math.atan2(sn[a], cs[a]) / (2.0 * math.pi)) % 1.0 * box
        else:
            c[a] /= live
    total = 0.0
    for p in range(n):
        if masked and gone[p]:
            continue
        dx = minimum_image(s[X, p] - c[0], box)
        dy = minimum_image(s[Y, p] - c[1], box)
        dz = minimum_image(s[Z, p] - c[2], box)
        total += math.sqrt(dx * dx + dy * dy + dz * dz)
    return total / live


@njit(cache=True, nogil=True)
def _block_of(s, p, grid, box, start, runs):
    """The runs of the 27-cell block around drone ``p``'s cell (:func:`block_runs3`)."""
    mx, my = grid[0], grid[1]
    inv_h = 1.0 / grid[3]
    c = (_cell_of(s[Z, p], grid[6], inv_h, grid[2]) * my + _cell_of(s[Y, p], grid[5], inv_h, my)
         ) * mx + _cell_of(s[X, p], grid[4], inv_h, mx)  # fmt: skip
    return block_runs3(c, grid, box, start, runs[0], runs[1], runs[2])


@njit(cache=True, nogil=True)
def largest_component3(s, gone, box, radius, grid, start, brute, runs, label, queue):
    """The size of the largest connected component of live drones (links 0 < d <= radius).

    A breadth-first search over the cells (of side >= radius); ``label`` and ``queue``:
    int64 (N,) scratch.
    """
    lo, hi, sh = runs
    n = s.shape[1]
    masked = gone.shape[0] > 0
    r2 = radius * radius
    for q in range(n):
        label[q] = -2 if masked and gone[q] else -1
    largest = 0
    comp = 0
    for root in range(n):
        if label[root] != -1:
            continue
        label[root] = comp
        queue[0] = root
        head = 0
        tail = 1
        while head < tail:
            a = queue[head]
            head += 1
            if brute:
                for q in range(n):
                    if label[q] == -1:
                        dx = minimum_image(s[X, q] - s[X, a], box)
                        dy = minimum_image(s[Y, q] - s[Y, a], box)
                        dz = minimum_image(s[Z, q] - s[Z, a], box)
                        d2 = dx * dx + dy * dy + dz * dz
                        if 0.0 < d2 <= r2:
                            label[q] = comp
                            queue[tail] = q
                            tail += 1
                continue
            nr = _block_of(s, a, grid, box, start, runs)
            for r in range(nr):
                for q in range(lo[r], hi[r]):
                    if label[q] == -1:
                        dx = s[X, q] + sh[r, 0] - s[X, a]
                        dy = s[Y, q] + sh[r, 1] - s[Y, a]
                        dz = s[Z, q] + sh[r, 2] - s[Z, a]
                        d2 = dx * dx + dy * dy + dz * dz
                        if 0.0 < d2 <= r2:
                            label[q] = comp
                            queue[tail] = q
                            tail += 1
        largest = max(largest, tail)
        comp += 1
    return largest


@njit(cache=True, nogil=True)
def wreck_pairs3(s, gone, box, s2, grid, start, brute, runs):
    """The pairs of a failed drone and a live one closer than the safety distance (d^2 < s2)."""
    lo, hi, sh = runs
    n = s.shape[1]
    count = 0.0
    for a in range(n):
        if not gone[a]:
            continue
        if brute:
            for q in range(n):
                if not gone[q]:
                    dx = minimum_image(s[X, q] - s[X, a], box)
                    dy = minimum_image(s[Y, q] - s[Y, a], box)
                    dz = minimum_image(s[Z, q] - s[Z, a], box)
                    if dx * dx + dy * dy + dz * dz < s2:
                        count += 1.0
            continue
        nr = _block_of(s, a, grid, box, start, runs)
        for r in range(nr):
            for q in range(lo[r], hi[r]):
                if not gone[q]:
                    dx = s[X, q] + sh[r, 0] - s[X, a]
                    dy = s[Y, q] + sh[r, 1] - s[Y, a]
                    dz = s[Z, q] + sh[r, 2] - s[Z, a]
                    if dx * dx + dy * dy + dz * dz < s2:
                        count += 1.0
    return count


@njit(cache=True, nogil=True)
def radio_work3(n):
    """The scratch space of :func:`radio_receive3` for ``n`` drones."""
    return (np.empty(n, np.int64), np.empty(2, np.int64), np.empty(n, np.int64),
            np.empty((3, n)), np.empty(n, np.int64), np.empty((3, n)), np.empty(n, np.int64),
            np.empty((4, n)), np.empty(n, np.int64), np.empty(n), np.empty(27, np.int64),
            np.empty(27, np.int64), np.empty((27, 3)), np.empty(n, np.int64),
            np.empty(n + 8), np.empty((6, n)), np.empty((3, n)), np.empty(n, np.int64),
            np.empty((3, n + 8)), np.empty(n + 8, np.int64), np.empty(n + 8, np.int64),
            np.empty((3, n + 8)))  # fmt: skip


@njit(cache=True, nogil=True)
def radio_receive3(s, ids, alpha, gone, ring, src, dst, k, settings, box, csr, work, flight):
    """Stage 4 of a 3D flight with radio: the step's messages, received and kept, and the
    layers from them (the 2D engine's ``radio_receive``, docs/realworld.md section 5).

    ``s``, ``ids``, ``alpha``, ``gone``: the sorted state, labels, alpha flags and failed
    drones (length 0: none) of step k. ``ring``: ``(rpos, rhead, rok, rcode)``, the
    broadcasts by slot and label: float64 (slots, 3, N) twice, bool (slots, N) and int64
    (slots, H, N) the layer code of every round; slot ``dst`` gets step k's, and the
    messages read are slot ``src``'s (step k - delay; none where ``rok`` is false).
    ``settings``: ``(p_loss, sigma_pos, sigma_heading, max_neighbours (0: all), reach R,
    radius r, key, far)``. ``csr``: ``(off, nj, nd)``: each receiver's kept messages (by
    sorted position): the senders, and rows ``dx, dy, dz, d2, ex, ey, ez`` (x_i - x_j as
    received, its square, the received heading), grown as needed. ``work``:
    :func:`radio_work3`.

    A receiver's candidates are the senders (by their sent positions, on a grid of cells
    of side >= R + 12.2 sigma_pos) of the 27 cells around it. A candidate within that
    window (minimum image) gets its sensing noise; in range when ``0 < d <= R`` at the
    received position; then the loss; then the nearest ``max_neighbours`` by ``(d^2,
    label)``. The layers are H - 1 relay rounds over the kept messages, round r from the
    senders' round r - 1 of step k - delay (of this step when ``src == dst``). Returns
    ``(csr, work, delivered, lost, n_alpha)``.

    When every message is kept (no nearest K), without sensing noise and with H = 2, no
    message is listed: :func:`_receive_all3` takes each receiver's layer and its sums of
    eq. 16-17 in its pass over the block (the same terms in another order), into
    ``work``'s rows ``rs`` (``work[15]``, by sorted position), and ``off[0] = -1``
    marks ``csr`` empty: the engine then takes the sums from ``rs`` instead of calling
    :func:`radio_sums3`. ``flight``: ``(weights, ra2, forces)``, as for
    :func:`radio_sums3`.
    """
    rpos, rhead, rok, rcode = ring
    p_loss, sigma_pos, sigma_heading, max_nb, reach, radius, key, far = settings
    off, nj, nd = csr
    order, cstart, cell, spos, slab, bpos, mj, md, rank, lossu, lo, hi, sh, sel, sd2 = work[:15]
    rs, sw, scode, cb, cj, ccode, cw = work[15:]
    n = s.shape[1]
    hops = rcode.shape[1]
    masked = gone.shape[0] > 0
    n_alpha = 0
    for p in range(n):  # step k's broadcasts (a failed drone sends nothing)
        i = ids[p]
        for a in range(3):
            rpos[dst, a, i] = s[a, p]
            rhead[dst, a, i] = s[3 + a, p]
        rok[dst, i] = not (masked and gone[p])
        rcode[dst, 0, i] = 1 if alpha[p] else far
        if alpha[p]:
            n_alpha += 1
    # The senders of step k - delay on a grid of their sent positions.
    window = reach + NOISE_BOUND3 * sigma_pos
    m = 0
    for j in range(n):
        if rok[src, j]:
            slab[m] = j
            for a in range(3):
                spos[a, m] = rpos[src, a, j]
            m += 1
    grid = grid_shape3(spos[:, :m], box, window)
    mx, my, mz = grid[0], grid[1], grid[2]
    inv_h = 1.0 / grid[3]
    brute = is_small_box(mx, box)
    ncell = 1 if brute else mx * my * mz
    if cstart.shape[0] < 2 * ncell + 2:
        cstart = np.empty(2 * ncell + 2, np.int64)
    cstart[: ncell + 1] = 0
    for t in range(m):
        c = 0
        if not brute:
            c = (_cell_of(spos[2, t], grid[6], inv_h, mz) * my
                 + _cell_of(spos[1, t], grid[5], inv_h, my)) * mx + _cell_of(
                spos[0, t], grid[4], inv_h, mx)  # fmt: skip
        cell[t] = c
        cstart[c + 1] += 1
    for c in range(ncell):
        cstart[c + 1] += cstart[c]
    fill = cstart[ncell + 1 : 2 * ncell + 1]
    fill[:] = cstart[:ncell]
    for t in range(m):  # (labels in increasing order within a cell)
        c = cell[t]
        q = fill[c]
        fill[c] = q + 1
        order[q] = slab[t]
        for a in range(3):
            bpos[a, q] = spos[a, t]
    work = (order, cstart, cell, spos, slab, bpos, mj, md, rank, lossu, lo, hi, sh, sel, sd2,
            rs, sw, scode, cb, cj, ccode, cw)  # fmt: skip
    win2 = window * window * (1.0 + 1e-12)
    lim2 = _range_limit(reach)
    r2 = radius * radius
    noisy_pos = sigma_pos > 0.0
    hstep = _chain(key, k)
    delivered = 0
    lost = 0
    total = 0
    off[0] = 0
    if not noisy_pos and sigma_heading == 0.0 and max_nb == 0 and hops == 2:
        # Every message kept, no noise, H = 2: no lists (without a delay the senders'
        # layers are this step's: a pass of layers first, the sums after them all).
        weights, ra2, forces = flight
        blocks = (grid, inv_h, brute, box, m, cstart, order, bpos, lo, hi, sh, cb, cj, ccode, cw)
        tests = (k, key, lim2, r2, ra2, _loss_bound(p_loss), far, forces)
        codes = rcode[src, 0]
        layer = rcode[dst, 1]
        for q in range(m):  # the senders' round-0 codes, by place in the grid
            scode[q] = codes[order[q]]
        lossy = p_loss > 0.0  # (passed as a literal: without loss, no draws are compiled)
        flock = (s, ids, alpha, gone, masked, scode, layer)
        if src == dst:  # (with radio on, a flight without delay has loss)
            _receive_all3(flock, blocks, tests, sw, rs, True, False)
        for q in range(m):  # and their weighted headings, now that their layers are known
            j = order[q]
            w = weights[rcode[src, 1, j]]
            for a in range(3):
                sw[a, q] = w * rhead[src, a, j]
        if lossy:
            delivered, lost = _receive_all3(flock, blocks, tests, sw, rs, True, True)
        else:
            delivered, lost = _receive_all3(flock, blocks, tests, sw, rs, False, True)
        off[0] = -1  # (no lists: the sums are in work's rs)
        return (off, nj, nd), work, delivered, lost, n_alpha
    for p in range(n):
        if masked and gone[p]:  # a failed drone receives nothing
            off[p + 1] = total
            continue
        i = ids[p]
        xi = s[X, p]
        yi = s[Y, p]
        zi = s[Z, p]
        hk = _chain(hstep, i)
        if brute:
            nr = 1
            lo[0] = 0
            hi[0] = m
            sh[0, 0] = math.nan  # (every sender at its minimum image)
        else:
            cc = (_cell_of(zi, grid[6], inv_h, mz) * my + _cell_of(yi, grid[5], inv_h, my)
                  ) * mx + _cell_of(xi, grid[4], inv_h, mx)  # fmt: skip
            nr = block_runs3(cc, grid, box, cstart, lo, hi, sh)
        c = 0
        for r in range(nr if not noisy_pos else 0):
            # Without noise, the messages in range in one branch-free pass over each run:
            # a run of the block's own image needs no minimum image (a sender in range
            # is within R < L / 2 on each axis; one beyond L / 2 is out of range either
            # way), the runs across the periodic faces take it.
            if sh[r, 0] == 0.0 and sh[r, 1] == 0.0 and sh[r, 2] == 0.0:
                for q in range(lo[r], hi[r]):
                    dx = xi - bpos[0, q]
                    dy = yi - bpos[1, q]
                    dz = zi - bpos[2, q]
                    d2 = dx * dx + dy * dy + dz * dz
                    j = order[q]
                    mj[c] = j
                    md[0, c] = dx
                    md[1, c] = dy
                    md[2, c] = dz
                    md[3, c] = d2
                    c += 1 if (d2 > 0.0) & (d2 <= lim2) & (j != i) else 0
            else:
                for q in range(lo[r], hi[r]):
                    dx = minimum_image(xi - bpos[0, q], box)
                    dy = minimum_image(yi - bpos[1, q], box)
                    dz = minimum_image(zi - bpos[2, q], box)
                    d2 = dx * dx + dy * dy + dz * dz
                    j = order[q]
                    mj[c] = j
                    md[0, c] = dx
                    md[1, c] = dy
                    md[2, c] = dz
                    md[3, c] = d2
                    c += 1 if (d2 > 0.0) & (d2 <= lim2) & (j != i) else 0
        for r in range(nr if noisy_pos else 0):
            for q in range(lo[r], hi[r]):
                j = order[q]
                if j == i:
                    continue
                xj = bpos[0, q]
                yj = bpos[1, q]
                zj = bpos[2, q]
                dx = minimum_image(xi - xj, box)
                dy = minimum_image(yi - yj, box)
                dz = minimum_image(zi - zj, box)
                d2 = dx * dx + dy * dy + dz * dz
                if d2 > win2:
                    continue  # (no noise can bring it within reach)
                hs = _chain(hk, j)
                z1, z2 = _gaussians(hs, 1)
                z5, _ = _gaussians(hs, 5)
                dx = minimum_image(xi - (xj + sigma_pos * z1), box)
                dy = minimum_image(yi - (yj + sigma_pos * z2), box)
                dz = minimum_image(zi - (zj + sigma_pos * z5), box)
                d2 = dx * dx + dy * dy + dz * dz
                if not (d2 > 0.0 and d2 <= lim2):
                    continue  # out of range: neither delivered nor lost
                mj[c] = j
                md[0, c] = dx
                md[1, c] = dy
                md[2, c] = dz
                md[3, c] = d2
                c += 1
        if p_loss > 0.0:  # each in-range message lost with probability p_loss
            for e in range(c):
                lossu[e] = _uniform(_chain(_chain(hk, mj[e]), 0))
            kept = 0
            for e in range(c):
                mj[kept] = mj[e]
                for a in range(4):
                    md[a, kept] = md[a, e]
                kept += 0 if lossu[e] < p_loss else 1
            lost += c - kept
            c = kept
        delivered += c
        keep = c
        if max_nb > 0 and c > max_nb:  # the nearest K, by (distance, label), in that order
            keep = max_nb
            _nearest(mj, md[3], c, keep, rank, sel, sd2)
        else:
            for e in range(c):
                rank[e] = e
        if total + keep > nj.shape[0]:
            size = 2 * nj.shape[0] + keep
            grown = np.empty(size, np.int64)
            grown[:total] = nj[:total]
            nj = grown
            grown_d = np.empty((7, size))
            grown_d[:, :total] = nd[:, :total]
            nd = grown_d
        for t in range(keep):
            e = rank[t]
            j = mj[e]
            w = total + t
            hx = rhead[src, 0, j]
            hy = rhead[src, 1, j]
            hz = rhead[src, 2, j]
            if sigma_heading > 0.0:
                hs = _chain(hk, j)
                z3, _ = _gaussians(hs, 3)
                hx, hy, hz = tilt(hx, hy, hz, sigma_heading * z3,
                                  _TWO_PI * _uniform(_chain(hs, 7)))  # fmt: skip
            nj[w] = j
            for a in range(4):
                nd[a, w] = md[a, e]
            nd[4, w] = hx
            nd[5, w] = hy
            nd[6, w] = hz
        total += keep
        off[p + 1] = total
    # The layers: H - 1 relay rounds.
    for rnd in range(1, hops):
        for p in range(n):
            i = ids[p]
            if alpha[p] or (masked and gone[p]):
                rcode[dst, rnd, i] = 1 if alpha[p] else far
                continue
            best = far
            for e in range(off[p], off[p + 1]):
                if nd[3, e] <= r2:
                    best = min(best, rcode[src, rnd - 1, nj[e]])
            rcode[dst, rnd, i] = min(far, best + 1)
    return (off, nj, nd), work, delivered, lost, n_alpha


@njit(cache=True, nogil=True, fastmath={"reassoc"}, error_model="numpy")
def _receive_all3(flock, blocks, tests, sw, rs, lossy, both):
    """Every receiver's pass over its block when it keeps every message (:func:`radio_receive3`).

    ``flock``: ``(s, ids, alpha, gone, masked, scode, layer)``: the sorted state, labels,
    alpha flags, failed drones, the senders' round-0 codes by place in their grid, and
    the receivers' layers by label (written). The block's senders are copied, with their
    codes and weighted headings ``sw`` (by place), into one buffer padded to whole
    vectors, once for the receivers of a cell; then one pass over it that vectorises:
    each sender's differences, the exact range test and the loss draw, and under the mask
    of the messages that arrive the layer (beta when one is an alpha message from within
    r) and, with ``both``, the sums of eq. 16-17 into rows ``AX`` ... ``FZ3`` of ``rs``
    (by sorted position). The tests and counts are those of the lists; the sums are the
    same terms in another order (``reassoc`` without ``nsz``: LLVM's reassociation pass
    then leaves ``d2``'s three terms in their order, and only the vectoriser reorders
    the accumulations: tests/test_3d_realworld.py flies senders at the range's edge, where
    another order of the three terms crosses it). ``lossy`` and ``both`` come as literals.
    Without ``both`` (a pass of layers, before the senders' layers are all known) only
    the layers are written, and a receiver without an alpha sender in its block is not
    visited (its layer is far: the round-0 codes are 1 and far); the counts
    ``(delivered, lost)`` returned are those of the pass with ``both``.
    """
    s, ids, alpha, gone, masked, scode, layer = flock
    grid, inv_h, brute, box, m, cstart, order, bpos, lo, hi, sh, cb, cj, ccode, cw = blocks
    k, key, lim2, r2, ra2, lose, far, forces = tests
    r_rep, r_att, k_rep, k_att = forces
    mx, my, mz = grid[0], grid[1], grid[2]
    n = s.shape[1]
    hstep = _chain(key, k)
    delivered = 0
    lost = 0
    nr = 1
    last = -1
    lead = far
    nb8 = 0
    wrap = box
    one = np.uint64(1)
    for p in range(n):
        i = ids[p]
        led = alpha[p]
        if (masked and gone[p]) or (led and not both):  # (an alpha drone's layer is 1)
            layer[i] = 1 if led else far
            if both:
                for a in range(6):
                    rs[a, p] = 0.0
            continue
        xi = s[X, p]
        yi = s[Y, p]
        zi = s[Z, p]
        hk = _chain(hstep, i)
        cc = 0
        if not brute:
            cc = (_cell_of(zi, grid[6], inv_h, mz) * my + _cell_of(yi, grid[5], inv_h, my)
                  ) * mx + _cell_of(xi, grid[4], inv_h, mx)  # fmt: skip
        if cc != last:
            # The block's senders, copied once for the receivers of a cell (they come sorted
            # by the engine's cells) into one buffer padded with far-away entries to whole
            # vectors of 8, so that the pass is one loop that vectorises. Its differences are
            # all by the minimum image when a run crosses a periodic face (or in brute
            # force), else all plain: the same as radio_receive3's for every sender in
            # range (with 3 cells a side or more, a plain difference across the block is
            # below 2 h and its minimum image beyond h, out of range either way).
            if brute:
                lo[0] = 0
                hi[0] = m
            else:
                nr = block_runs3(cc, grid, box, cstart, lo, hi, sh)
            wrap = box if brute else 0.0
            lead = far  # (the block's smallest code: 1 when an alpha drone sends in it)
            ub = np.uint64(0)
            for r in range(nr):
                if not brute and (sh[r, 0] != 0.0 or sh[r, 1] != 0.0 or sh[r, 2] != 0.0):
                    wrap = box
                q = np.uint64(lo[r])
                end = np.uint64(hi[r])
                while q < end:
                    cb[0, ub] = bpos[0, q]
                    cb[1, ub] = bpos[1, q]
                    cb[2, ub] = bpos[2, q]
                    cj[ub] = order[q]
                    ccode[ub] = scode[q]
                    lead = min(lead, scode[q])
                    if both:  # (the senders' weighted headings are known for the sums)
                        cw[0, ub] = sw[0, q]
                        cw[1, ub] = sw[1, q]
                        cw[2, ub] = sw[2, q]
                    ub += one
                    q += one
            nb = np.int64(ub)
            nb8 = (nb + 7) // 8 * 8
            for t in range(nb, nb8):
                cb[0, t] = math.inf
                cb[1, t] = math.inf
                cb[2, t] = math.inf
                cj[t] = -1
                ccode[t] = far
                cw[0, t] = 0.0
                cw[1, t] = 0.0
                cw[2, t] = 0.0
            last = cc
        if not both and lead == far:  # no alpha message in the block: the layer is far
            layer[i] = far
            continue
        heard = 0
        got = 0
        best = far
        ax = 0.0
        ay = 0.0
        az = 0.0
        fx = 0.0
        fy = 0.0
        fz = 0.0
        for e in range(nb8):
            t = np.uint64(e)
            dx = minimum_image(xi - cb[0, t], wrap)
            dy = minimum_image(yi - cb[1, t], wrap)
            dz = minimum_image(zi - cb[2, t], wrap)
            d2 = dx * dx + dy * dy + dz * dz
            j = cj[t]
            hit = (d2 > 0.0) & (d2 <= lim2) & (j != i)
            heard += 1 if hit else 0
            if lossy:
                hit = hit & (_chain(_chain(hk, j), 0) >> _S11 >= lose)
            got += 1 if hit else 0
            best = min(best, ccode[t] if hit & (d2 <= r2) else far)
            if both:
                aligned = hit & (d2 <= ra2)
                ax += cw[0, t] if aligned else 0.0
                ay += cw[1, t] if aligned else 0.0
                az += cw[2, t] if aligned else 0.0
                d = math.sqrt(d2)
                inside = hit & (d <= r_att)
                f = (r_rep - d) / d * (k_rep if d <= r_rep else k_att)
                fx += f * dx if inside else 0.0  # (the select after the product: pads at inf)
                fy += f * dy if inside else 0.0
                fz += f * dz if inside else 0.0
        delivered += got
        lost += heard - got
        if both:
            layer[i] = 1 if led else min(far, best + 1)
            rs[AX, p] = 0.0 if led else ax  # (an alpha drone's are neither)
            rs[AY, p] = 0.0 if led else ay
            rs[AZ, p] = 0.0 if led else az
            rs[FX3, p] = 0.0 if led else fx
            rs[FY3, p] = 0.0 if led else fy
            rs[FZ3, p] = 0.0 if led else fz
        else:
            layer[i] = min(far, best + 1)
    return delivered, lost


@njit(cache=True, nogil=True)
def radio_sums3(csr, alpha, gone, code, weights, ra2, forces, out):
    """Eq. 16-17 from each drone's kept messages: rows ``AX`` ... ``FZ3`` of ``out``.

    ``code``: int64 (N,) by label, the layer each sender broadcast in its last round (its
    weight); ``forces`` as for :func:`_near_pass3`.
    """
    off, nj, nd = csr
    r_rep, r_att, k_rep, k_att = forces
    masked = gone.shape[0] > 0
    n = off.shape[0] - 1
    for p in range(n):
        ax = 0.0
        ay = 0.0
        az = 0.0
        fx = 0.0
        fy = 0.0
        fz = 0.0
        if not (alpha[p] or (masked and gone[p])):
            for e in range(off[p], off[p + 1]):
                d2 = nd[3, e]
                if d2 <= ra2:
                    w = weights[code[nj[e]]]
                    ax += w * nd[4, e]
                    ay += w * nd[5, e]
                    az += w * nd[6, e]
                d = math.sqrt(d2)
                if d <= r_att:
                    f = (r_rep - d) / d * (k_rep if d <= r_rep else k_att)
                    fx += f * nd[0, e]
                    fy += f * nd[1, e]
                    fz += f * nd[2, e]
        out[AX, p] = ax
        out[AY, p] = ay
        out[AZ, p] = az
        out[FX3, p] = fx
        out[FY3, p] = fy
        out[FZ3, p] = fz


# --- The engine: one loop for 3D alignment trials and flights ------------------------


def no_path3() -> tuple[np.ndarray, bool, np.ndarray, int]:
    """The ``path`` record of a run without waypoints or a measured path (alignment)."""
    return np.zeros((0, 3)), False, np.full(3, math.nan), 0


def no_obstacles3() -> tuple[np.ndarray, ...]:
    """The ``obstacles`` record of a run without obstacles."""
    return np.zeros(0, np.int64), np.zeros((0, 6)), np.zeros(0), np.zeros((0, 3))


def no_flight_measures3() -> tuple[np.ndarray, ...]:
    """The last six ``measures`` (waypoint ... following), switched off."""
    return (np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 0)), np.zeros(0), np.zeros(0),
            np.zeros(0, np.bool_))  # fmt: skip


@njit(cache=True, nogil=True)
def vicsek_move3(st, alpha, dem, layer, weights, settings, grid, start, brute, drawn, work):
    """Stages 8-9 of an alignment trial (``VICSEK``): eq. 11-12 in 3D at v0, synchronous.

    ``st``: the sorted state, moved in place; ``alpha``, ``dem`` (3, N), ``layer``,
    ``drawn`` (N, 2): the alpha flags, their demanded headings, the layer codes and the
    noise draws ``(c, phi)``, by sorted position. ``settings``: ``(box, radius, speed,
    noise, noise_model, include_self)``; ``work``: ``(wv, wk, out, out_w)``, the weighted
    headings and weights, and the sums of :func:`heading_sums3` (``wk``, ``out_w`` of
    length 0 for the angular noise).
    """
    box, radius, speed, noise, noise_model, include_self = settings
    wv, wk, out, out_w = work
    n = st.shape[1]
    vectorial = noise_model != ANGULAR
    noisy = noise > 0.0
    for p in range(n):
        w = weights[layer[p]]
        wv[0, p] = w * st[EX, p]
        wv[1, p] = w * st[EY, p]
        wv[2, p] = w * st[EZ, p]
        if vectorial:
            wk[p] = w
    heading_sums3(st, wv, wk, box, radius, grid, start, brute, out, out_w)
    w3 = np.empty(3)
    e3 = np.empty(3)
    for p in range(n):
        c = drawn[p, 0]
        ph = drawn[p, 1]
        if alpha[p]:
            a, b, cz = dem[0, p], dem[1, p], dem[2, p]
            if noisy:
                if vectorial:
                    a, b, cz = _unit(
                        a + noise * math.sqrt(max(0.0, 1.0 - c * c)) * math.cos(ph),
                        b + noise * math.sqrt(max(0.0, 1.0 - c * c)) * math.sin(ph),
                        cz + noise * c, a, b, cz,
                    )  # fmt: skip
                else:
                    a, b, cz = cap_turn(a, b, cz, c, ph)
        else:
            w3[0] = out[0, p]
            w3[1] = out[1, p]
            w3[2] = out[2, p]
            wsum = out_w[p] if vectorial else 0.0
            if include_self:
                w3[0] += wv[0, p]
                w3[1] += wv[1, p]
                w3[2] += wv[2, p]
                if vectorial:
                    wsum += wk[p]
            e3[0] = st[EX, p]
            e3[1] = st[EY, p]
            e3[2] = st[EZ, p]
            a, b, cz = new_heading(w3, wsum, e3, noise_model, noise, c, ph, noisy)
        xn = st[X, p] + speed * a
        yn = st[Y, p] + speed * b
        zn = st[Z, p] + speed * cz
        if box > 0.0:
            xn = wrap_coordinate(xn, box)
            yn = wrap_coordinate(yn, box)
            zn = wrap_coordinate(zn, box)
        st[X, p] = xn
        st[Y, p] = yn
        st[Z, p] = zn
        st[EX, p] = a
        st[EY, p] = b
        st[EZ, p] = cz


@njit(cache=True, nogil=True)
def flight_move3(st, ids, flags, dem, avoid, sums, drawn, gone, settings, dynamics, obstacles):
    """Stages 8-9 of a flight (``FLOCKING``): eq. 16-19 in 3D, then the move; returns the
    drone moves that ended inside an obstacle.

    ``flags``: ``(alpha, detects, masked)``, the alpha and detecting drones by sorted
    position, and whether any drone has failed (``gone``, by sorted position: those
    neither move nor turn). ``dem``, ``avoid`` (3, N): the demanded and avoidance
    headings; ``sums``: the rows ``AX`` ... ``FZ3`` of the pair pass (or the radio's);
    ``drawn`` (N, 2): the noise draws. ``settings``: ``(box, noisy, c_speed, scale_back,
    v_max, cap)``, c_speed = c_align v0 and cap = min(v0, v_max); ``dynamics``:
    ``(limited, vel, dv_max, turning, omega_max, cos_om, sin_om)`` (vel by label,
    updated in place when ``limited``); ``obstacles``: ``(kind, geometry)``.
    """
    alpha, detects, masked = flags
    box, noisy, c_speed, scale_back, v_max, cap = settings
    limited, vel, dv_max, turning, omega_max, cos_om, sin_om = dynamics
    ob_kind, ob_geom = obstacles
    m_obs = ob_kind.shape[0]
    px = st[X]
    py = st[Y]
    pz = st[Z]
    hits = 0.0
    for p in range(st.shape[1]):
        if masked and gone[p]:  # a failed drone neither moves nor turns
            continue
        i = ids[p]
        c = drawn[p, 0]
        ph = drawn[p, 1]
        if alpha[p]:  # flies its demanded heading at v0 (capped at v_max)
            a, b, cz = dem[0, p], dem[1, p], dem[2, p]
            if noisy:
                a, b, cz = cap_turn(a, b, cz, c, ph)
            vx = cap * a
            vy = cap * b
            vz = cap * cz
        else:
            if detects[p]:  # regulation off: avoidance as the alignment heading
                a, b, cz = avoid[0, p], avoid[1, p], avoid[2, p]
            else:
                a, b, cz = _unit(sums[AX, p], sums[AY, p], sums[AZ, p], st[EX, p], st[EY, p],
                                 st[EZ, p])  # fmt: skip
            if noisy:
                a, b, cz = cap_turn(a, b, cz, c, ph)
            vx = c_speed * a + sums[FX3, p] * scale_back
            vy = c_speed * b + sums[FY3, p] * scale_back
            vz = c_speed * cz + sums[FZ3, p] * scale_back
            norm = _norm3(vx, vy, vz)
            if norm > 0.0:
                # (Below v_max the factor is norm / norm = 1 exactly: a branch around the
                # division gives the same bits, but the speed of a flight is about v_max,
                # so the branch is mispredicted half the time: 4 % slower, measured.)
                scale = min(norm, v_max) / norm
                a = vx / norm
                b = vy / norm
                cz = vz / norm
                vx *= scale
                vy *= scale
                vz *= scale
            else:  # no velocity: the heading is kept
                a = st[EX, p]
                b = st[EY, p]
                cz = st[EZ, p]
        if limited:  # dynamics: the velocity change and the turn of a step bounded
            vx, vy, vz, changed = bounded_velocity3(
                (vx, vy, vz), (vel[i, 0], vel[i, 1], vel[i, 2]), (st[EX, p], st[EY, p],
                st[EZ, p]), dv_max, turning, omega_max, cos_om, sin_om,
            )  # fmt: skip
            if changed:
                norm = _norm3(vx, vy, vz)
                if norm > 0.0:
                    a = vx / norm
                    b = vy / norm
                    cz = vz / norm
                else:
                    a = st[EX, p]
                    b = st[EY, p]
                    cz = st[EZ, p]
            vel[i, 0] = vx
            vel[i, 1] = vy
            vel[i, 2] = vz
        xn = px[p] + vx
        yn = py[p] + vy
        zn = pz[p] + vz
        for mo in range(m_obs):
            if signed_distance3(ob_kind[mo], ob_geom[mo], xn, yn, zn) < 0.0:
                hits += 1.0
        if box > 0.0:
            xn = wrap_coordinate(xn, box)
            yn = wrap_coordinate(yn, box)
            zn = wrap_coordinate(zn, box)
        px[p] = xn
        py[p] = yn
        pz[p] = zn
        st[EX, p] = a
        st[EY, p] = b
        st[EZ, p] = cz
    return hits


@njit(cache=True, nogil=True)
def run3(drones, model, path, obstacles, control, rng, measures, snapshots, real=None):
    """Run one 3D alignment trial or flight in place; returns ``(last_step, k_con)``.

    The 2D engine's records (``kernels.engine.run``) with 3-vectors:

    drones, by label: ``(pos, e, informed, demanded, target, arrivals)``:
        float64 (N, 3) positions and unit headings (overwritten with the last
        step's), bool (N,) the alpha drones of an alignment trial, the drones
        that know the path in a flight, float64 (N, 3) each one's constant
        demanded heading (unused with waypoints), int64 (N,) its current
        waypoint and the waypoints it has reached (in place).
    model: ``(velocity, box, radius, speed, noise, weights, coefficients,
        regulation, noise_model, include_self)``: velocity ``VICSEK`` (an
        alignment trial) or ``FLOCKING`` (a flight); box 0.0 for open space;
        weights ``[unused, k_0, ..., k_H]`` by layer code; coefficients
        (FLOCKING) float64 (7,) ``c_align, r_align, c_rep, r_rep, c_att,
        r_att, v_max``; regulation: detecting drones become alpha (eq. 14);
        noise_model ``ANGULAR``, ``VECTORIAL`` or ``VECTORIAL_UNIT`` and
        include_self (VICSEK only; a flight's noise is angular).
    path: ``(wp, closed, heading, laps)``: waypoints float64 (P, 3) (P = 0:
        none), heading float64 (3,) the constant heading the cross-track is
        measured along (NaN with waypoints), laps as in 2D
        (:func:`no_path3`: none).
    obstacles (M): ``(kind, geometry, detection, fixed)``: int64 (M,),
        float64 (M, 6), (M,), (M, 3) (rows of NaN: along the surface;
        :func:`no_obstacles3`: none).
    control: ``(max_steps, every, threshold, patience, reference, safety)``:
        snapshots every ``every`` steps (0: none); threshold NaN never stops
        on it; reference float64 (3,), NaN for the flock's normalised mean
        heading (VEM); safety: the collision distance (FLOCKING).
    measures, one row a step (each off when of length 0): ``(deg, phi,
        counts, waypoint, track, mean_distance, closest, totals,
        following)`` as the 2D engine's, and following: bool (N,), gets the
        drones in the informed drones' connected component at the end
        (FLOCKING; :func:`no_flight_measures3`: the last six off).
    snapshots: ``(pos, e, layer, flag)``: every ``every`` steps the positions
        and unit headings, float64 (S, N, 3), the layer codes and the
        scenario flags s_i (1 informed + 2 detecting; off when of length 0),
        int8 (S, N), by label; S = max_steps // every + 1.
    real (FLOCKING only; None: none of these; docs/realworld.md, "In 3D"):
        the 2D engine's record with 3-vectors: ``((dv_max, omega_max, vel),
        (fail_at, hazard, wrecks), (cohesion, connectivity, separation),
        (settings, key, delivered, lost))``, vel float64 (N, 3) by label
        (each drone's velocity at step 0, overwritten with the last step's).
        Dynamics: the desired velocity clamped by :func:`bounded_velocity3`;
        faults: a drone failed by step k is masked out of every neighbour
        stage (its x reads as +inf there), neither moves nor turns, and the
        hazard draws one uniform a live drone after the noise (in label
        order); the swarm metrics by :func:`live_cohesion3` and
        :func:`largest_component3`; the radio by :func:`radio_receive3`
        (stage 4: layers; with every message kept and no noise also the velocity
        terms) and :func:`radio_sums3` (the velocity terms from the lists), the
        pair pass then counting the pair statistics (physical).
    """
    pos, e_in, informed, demanded, target, arrivals = drones
    velocity, box, radius, speed, noise, weights, coefficients, regulation = model[:8]
    noise_model, include_self = model[8], model[9]
    wp, closed, path_heading, laps = path
    ob_kind, ob_geom, ob_detect, ob_fixed = obstacles
    max_steps, every, threshold, patience, reference, safety = control
    deg_out, phi_out, counts, waypoint, track, mean_distance, closest, totals, following = measures
    snap_pos, snap_e, snap_layer, snap_flag = snapshots
    n = pos.shape[0]
    m_obs = ob_kind.shape[0]
    hops = weights.shape[0] - 2
    flocking = velocity == FLOCKING
    if flocking:  # (the noise variants are the alignment models')
        noise_model = ANGULAR
        include_self = False
    vectorial = noise_model != ANGULAR
    st = np.empty((NROW, n))
    for i in range(n):
        for a in range(3):
            st[a, i] = pos[i, a]
            st[3 + a, i] = e_in[i, a]
    kn = informed.copy()
    ids = np.arange(n)
    spare = (np.empty_like(st), np.empty_like(kn), np.empty_like(ids))
    cell = np.empty(n, np.int64)
    start = np.empty(2, np.int64)
    runs = (np.empty(27, np.int64), np.empty(27, np.int64), np.empty((27, 3)))
    layer = np.empty(n, np.int64)
    queue = np.empty(n, np.int64)
    # By sorted position; of length 0 where unused (an alignment trial allocates what the
    # alignment loop did: docs/3d.md, "One engine").
    regulated = np.zeros(n if m_obs > 0 or flocking else 0, np.bool_)
    detects = np.zeros(n if m_obs > 0 or flocking or snap_flag.shape[0] > 0 else 0, np.bool_)
    avoid = np.zeros((3, n if m_obs > 0 else 0))
    dem = np.empty((3, n))  # (an alpha drone's, written in stage 3 before it is read)
    nf = n if flocking else 0
    nv = n - nf
    wv = np.empty((3, n))
    sums = np.empty((NSUM3, nf))
    # The alignment's sums (w_i, and W_i for the vectorial noise models).
    vicsek_work = (wv, np.empty(nv if vectorial else 0), np.empty((3, nv)),
                   np.empty(nv if vectorial else 0))  # fmt: skip
    noisy = noise > 0.0
    draws = np.zeros((n, 2))
    drawn = np.zeros((n, 2))  # the draws by sorted position
    c_lo = -1.0 if vectorial or noise >= _TWO_PI else math.cos(0.5 * noise)
    # Stage parameters. A flight's c_rep and c_att go into the pass scaled by the power
    # of two that puts the larger in [0.5, 1) (exact), the sums scaled back after.
    reach = radius
    c_align = 0.0
    v_max = speed
    forces = (0.0, 0.0, 0.0, 0.0)
    e_f = 0
    ra2 = 0.0
    radio_reach = radius
    if flocking:
        c_align, r_align, c_rep, r_rep, c_att, r_att, v_max = (
            coefficients[0], coefficients[1], coefficients[2], coefficients[3],
            coefficients[4], coefficients[5], coefficients[6],
        )  # fmt: skip
        reach = max(radius, r_align, r_att, safety)
        e_f = math.frexp(max(c_rep, c_att))[1]
        forces = (r_rep, r_att, math.ldexp(c_rep, -e_f) / r_rep,
                  math.ldexp(c_att, -e_f) / (r_att - r_rep))  # fmt: skip
        ra2 = r_align * r_align
        radio_reach = max(radius, r_align, r_att)
    scale_back = math.ldexp(1.0, e_f)
    reach2 = reach * reach
    s2 = safety * safety
    best2 = math.inf
    close_pairs = 0.0
    hits = 0.0
    self_close = 1.0 if s2 > 0.0 else 0.0
    stop_on_deg = not math.isnan(threshold)
    distance_sum = np.zeros(m_obs)
    for mo in range(m_obs):
        closest[mo] = math.inf
    p_count = wp.shape[0]
    lead = -1
    for i in range(n):
        if informed[i]:
            lead = i
            break
    # A constant heading's path is the line through the informed drone's start, or with
    # no informed drone through the flock's starting centroid.
    origin = np.zeros(3)
    if waypoint.shape[0] > 0:
        for a in range(3):
            if lead >= 0:
                origin[a] = pos[lead, a]
            elif n > 0:
                origin[a] = np.mean(pos[:, a])
    streak = 0
    k_first = 0
    k_con = -1
    k = 0
    cap = min(speed, v_max)
    move = (box, noisy, c_align * speed, scale_back, v_max, cap)
    # Real-world conditions: all off unless ``real`` is given (then compiled apart).
    dv_max = math.inf
    omega_max = math.pi
    vel = np.zeros((0, 3))
    fail_at = np.zeros(0, np.int64)
    hazard = 0.0
    wrecks = np.zeros(1)
    coh_out = np.zeros(0)
    con_out = np.zeros(0)
    sep_out = np.zeros(0)
    radio_set = np.zeros(6)
    radio_key = np.zeros(1, np.uint64)
    sent_out = np.zeros(0, np.int64)
    lost_out = np.zeros(0, np.int64)
    if real is not None:
        dynamics, faults_in, swarm_out, radio_in = real
        dv_max, omega_max, vel = dynamics
        fail_at, hazard, wrecks = faults_in
        coh_out, con_out, sep_out = swarm_out
        radio_set, radio_key, sent_out, lost_out = radio_in
    limited = flocking and (dv_max < math.inf or omega_max < math.pi)
    turning = omega_max < math.pi
    cos_om = math.cos(omega_max)
    sin_om = math.sin(omega_max)
    bounds = (limited, vel, dv_max, turning, omega_max, cos_om, sin_om)
    faults = flocking and fail_at.shape[0] > 0
    record_coh = coh_out.shape[0] > 0
    record_con = con_out.shape[0] > 0
    record_sep = sep_out.shape[0] > 0
    gone = np.zeros(n if faults else 0, np.bool_)  # by sorted position: failed by step k
    hold = np.empty(n if faults else 0)
    label = np.empty(n if record_con else 0, np.int64)
    n_gone = 0
    wreck_pairs_seen = 0.0
    # Radio: the broadcasts of the last delay + 1 steps by slot and label, each
    # receiver's kept messages (csr) and the scratch space.
    radio = flocking and radio_set[0] > 0.0
    delay = int(radio_set[2]) if radio else 0
    slots = delay + 1 if radio else 0
    nr_ = n if radio else 0
    ring = (np.zeros((slots, 3, nr_)), np.zeros((slots, 3, nr_)), np.zeros((slots, nr_), np.bool_),
            np.full((slots, hops, nr_), hops + 1, np.int64))  # fmt: skip
    cap0 = 16 * nr_ + 16
    csr = (np.zeros(nr_ + 1, np.int64), np.empty(cap0, np.int64), np.empty((7, cap0)))
    work = radio_work3(nr_)
    record_radio = sent_out.shape[0] > 0
    while True:
        # 1. Cells.
        grid, brute, start, (st, kn, ids), spare = sort_cells3((st, kn, ids), spare, box,
                                                               reach, cell, start)  # fmt: skip
        px = st[X]
        py = st[Y]
        pz = st[Z]
        # Faults: the drones failed by step k.
        if faults:
            n_gone = 0
            for p in range(n):
                g = fail_at[ids[p]] <= k
                gone[p] = g
                if g:
                    n_gone += 1
        masked = n_gone > 0
        # 2. Scenario flags and regulation.
        if m_obs > 0:
            distance_sum[:] = 0.0
            for p in range(n):
                best = math.inf
                detects[p] = False
                for mo in range(m_obs):
                    d = signed_distance3(ob_kind[mo], ob_geom[mo], px[p], py[p], pz[p])
                    closest[mo] = min(closest[mo], d)
                    distance_sum[mo] += d
                    if d <= ob_detect[mo] and d < best:
                        best = d
                        detects[p] = True
                        avoid[0, p], avoid[1, p], avoid[2, p] = avoidance3(
                            ob_kind[mo], ob_geom[mo], ob_fixed[mo], px[p], py[p], pz[p],
                            st[EX, p], st[EY, p], st[EZ, p],
                        )  # fmt: skip
                regulated[p] = kn[p] or (regulation and detects[p])
                if masked and gone[p]:  # a failed drone detects nothing and leads nobody
                    detects[p] = False
                    regulated[p] = False
        elif masked:
            for p in range(n):
                regulated[p] = kn[p] and not gone[p]
        alpha = regulated if m_obs > 0 or masked else kn
        # 3. Path: the informed drones' demanded headings.
        for p in range(n):
            if not kn[p] or (masked and gone[p]):
                continue
            i = ids[p]
            if p_count == 0:
                dem[0, p] = demanded[i, 0]
                dem[1, p] = demanded[i, 1]
                dem[2, p] = demanded[i, 2]
                continue
            w = target[i]
            dx = minimum_image(wp[w, 0] - px[p], box)
            dy = minimum_image(wp[w, 1] - py[p], box)
            dz = minimum_image(wp[w, 2] - pz[p], box)
            if math.sqrt(dx * dx + dy * dy + dz * dz) <= speed:
                arrivals[i] += 1
                if closed:
                    target[i] = (w + 1) % p_count
                elif w + 1 < p_count:
                    target[i] = w + 1
            w = target[i]
            if not closed and arrivals[i] >= p_count:  # end of an open path: fly on
                dem[0, p] = st[EX, p]
                dem[1, p] = st[EY, p]
                dem[2, p] = st[EZ, p]
            else:
                dx = minimum_image(wp[w, 0] - px[p], box)
                dy = minimum_image(wp[w, 1] - py[p], box)
                dz = minimum_image(wp[w, 2] - pz[p], box)
                dem[0, p], dem[1, p], dem[2, p] = _unit(dx, dy, dz, st[EX, p], st[EY, p],
                                                        st[EZ, p])  # fmt: skip
        if m_obs > 0:
            for p in range(n):
                if detects[p] and alpha[p]:  # avoidance outranks navigation (eq. 15)
                    dem[0, p] = avoid[0, p]
                    dem[1, p] = avoid[1, p]
                    dem[2, p] = avoid[2, p]
        # 4. Layers (failed drones masked out: no one reaches them).
        src = 0
        if radio:  # each drone's, from the messages it kept (slot src: step k - delay)
            dst = k % slots
            src = (k + 1) % slots if delay > 0 else dst
            settings = (radio_set[1], radio_set[4], radio_set[5], int(radio_set[3]),
                        radio_reach, radius, radio_key[0], hops + 1)  # fmt: skip
            flight = (weights, ra2, forces)
            csr, work, sent_k, lost_k, n_alpha = radio_receive3(
                st, ids, alpha, gone, ring, src, dst, k, settings, box, csr, work, flight
            )
            final_code = ring[3][dst, hops - 1]
            for p in range(n):
                layer[p] = final_code[ids[p]]
            if record_radio:
                sent_out[k] = sent_k
                lost_out[k] = lost_k
        else:
            if masked:
                for p in range(n):
                    if gone[p]:
                        hold[p] = px[p]
                        px[p] = math.inf
            n_alpha = layers3(st, alpha, layer, box, radius, hops, grid, start, brute, runs,
                              queue)  # fmt: skip
            if masked:
                for p in range(n):
                    if gone[p]:
                        px[p] = hold[p]
        # 5. Measurements of step k.
        deg = measure3(st, alpha, n_alpha, reference, threshold, k, max_steps, deg_out, phi_out)
        if counts.shape[0] > 0:
            for p in range(n):
                if not (masked and gone[p]):  # failed drones are in no layer
                    counts[k, layer[p] - 1] += 1
        if waypoint.shape[0] > 0:
            cxs = 0.0
            cys = 0.0
            czs = 0.0
            for p in range(n):
                cxs += px[p]
                cys += py[p]
                czs += pz[p]
            waypoint[k] = target[lead] if lead >= 0 else -1
            track[k] = cross_track3(cxs / n, cys / n, czs / n, wp, closed, path_heading, origin)
            for mo in range(m_obs):
                mean_distance[k, mo] = distance_sum[mo] / n
        if every > 0 and k % every == 0:
            row = k // every
            flags = snap_flag.shape[0] > 0
            for p in range(n):
                i = ids[p]
                for a in range(3):
                    snap_pos[row, i, a] = st[a, p]
                    snap_e[row, i, a] = st[3 + a, p]
                snap_layer[row, i] = layer[p]
                if flags:
                    snap_flag[row, i] = (1 if kn[p] else 0) + (2 if detects[p] else 0)
        if flocking:
            # Every pair term of the step in one pass: alignment, repulsion, attraction
            # (eq. 16-17), and the closest pairs and collisions.
            for p in range(n):
                w = weights[layer[p]]
                wv[0, p] = w * st[EX, p]
                wv[1, p] = w * st[EY, p]
                wv[2, p] = w * st[EZ, p]
            if masked:
                for p in range(n):
                    if gone[p]:
                        hold[p] = px[p]
                        px[p] = math.inf
            step2 = flight_sums3(st, wv, box, grid, start, brute, ra2, forces, reach2, s2,
                                 math.inf if record_sep else best2, sums)  # fmt: skip
            for p in range(n):
                if masked and gone[p]:
                    continue
                close_pairs += 0.5 * (sums[CLOSE3, p] - self_close)
                if sums[ZERO3, p] > 1.0:  # another drone at the same point
                    step2 = 0.0
            best2 = min(best2, step2)
            if radio and csr[0][0] < 0:  # (no lists: the receivers' pass took the sums)
                sums[AX : FZ3 + 1] = work[15]
            elif radio:  # alignment and forces from the kept messages (the pairs: statistics)
                radio_sums3(csr, alpha, gone, ring[3][src, hops - 1], weights, ra2, forces,
                            sums)  # fmt: skip
            if masked:
                for p in range(n):
                    if gone[p]:
                        px[p] = hold[p]
                if s2 > 0.0:
                    wreck_pairs_seen += wreck_pairs3(st, gone, box, s2, grid, start, brute, runs)
            if record_sep:
                sep_out[k] = math.sqrt(step2)
            if record_coh:
                coh_out[k] = live_cohesion3(st, gone, box)
            if record_con:
                con_out[k] = math.nan
                if n_gone < n:
                    big = largest_component3(st, gone, box, radius, grid, start, brute, runs,
                                             label, queue)  # fmt: skip
                    con_out[k] = big / (n - n_gone)
        # 6. Stop.
        if stop_on_deg:
            streak, k_first, stopped = patience3(deg, threshold, patience, k, streak, k_first)
            if stopped:
                k_con = k_first
                break
        finished = False
        if lead >= 0 and p_count > 0 and laps > 0:
            need = 1 + p_count * laps if closed else p_count
            finished = arrivals[lead] >= need
        if k >= max_steps or finished:
            break
        # 7. Noise: (c, phi) a drone, in label order.
        if noisy:
            draw_noise3(rng, c_lo, ids, draws, drawn)
        if hazard > 0.0:  # each live drone fails at the next step with probability hazard
            for i in range(n):
                if fail_at[i] > k and rng.uniform(0.0, 1.0) < hazard:
                    fail_at[i] = k + 1
        # 8. Velocity, 9. move.
        if flocking:
            hits += flight_move3(st, ids, (alpha, detects, masked), dem, avoid, sums, drawn,
                                 gone, move, bounds, (ob_kind, ob_geom))  # fmt: skip
        else:
            vicsek_move3(st, alpha, dem, layer, weights,
                         (box, radius, speed, noise, noise_model, include_self), grid, start,
                         brute, drawn, vicsek_work)  # fmt: skip
        k += 1
    # The followers: the informed drones' connected component of the final state.
    if following.shape[0] > 0:
        grid, brute, start, (st, kn, ids), spare = sort_cells3((st, kn, ids), spare, box,
                                                               radius, cell, start)  # fmt: skip
        roots = kn.copy()
        if faults:  # failed drones are in no component and lead nobody
            for p in range(n):
                gone[p] = fail_at[ids[p]] <= k
                if gone[p]:
                    roots[p] = False
                    hold[p] = st[X, p]
                    st[X, p] = math.inf
        layers3(st, roots, layer, box, radius, n + 1, grid, start, brute, runs, queue)
        for p in range(n):
            following[ids[p]] = layer[p] <= n + 1 and not (faults and gone[p])
            if faults and gone[p]:
                st[X, p] = hold[p]
    for p in range(n):
        i = ids[p]
        for a in range(3):
            pos[i, a] = st[a, p]
            e_in[i, a] = st[3 + a, p]
    if totals.shape[0] > 0:
        totals[0] = math.sqrt(best2)
        totals[1] = close_pairs
        totals[2] = hits
    wrecks[0] = wreck_pairs_seen
    return k, k_con
