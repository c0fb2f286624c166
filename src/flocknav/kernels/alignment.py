"""The alignment stages of the engine: Vicsek headings (eq. 11-12) and consistency (eq. 20-22).

:func:`flocknav.kernels.engine.run` composes these into an alignment trial
(its ``VICSEK`` velocity). How they are fast and still exact float64:

* The drones are kept sorted by cell, and for each row of cells the three
  rows around it are copied into one band ordered by column
  (:func:`~flocknav.kernels.stages.fill_band`), where every neighbour block
  is one contiguous range and the inner loop vectorises.
* A heading is carried as its unit vector ``(cos, sin)``. Eq. 11 then needs
  no trigonometry: the new unit vector is the weighted sum normalised, then
  turned by the noise angle.
* The consistency degree is first bounded cheaply (|sin| <= |angle|); the
  exact value (one atan2 a drone) is computed only when the bound cannot
  already tell that Deg is below the threshold, or when it is recorded.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flocknav.kernels.grid import block_runs, cell_index, minimum_image, wrap_coordinate
from flocknav.kernels.stages import TH, U, V, X, Y, band_size, fill_band, turn, wrap_angle

# Noise models (docs/physics.md).
ANGULAR = 0
VECTORIAL = 1
VECTORIAL_UNIT = 2


@njit(cache=True, nogil=True)
def heading_sum(s):
    """The sum of the unit headings ``(su, sv)`` and its length; phi is the length / N."""
    u = s[U]
    v = s[V]
    su = 0.0
    sv = 0.0
    for q in range(s.shape[1]):
        su += u[q]
        sv += v[q]
    return su, sv, math.sqrt(su * su + sv * sv)


@njit(cache=True, nogil=True)
def consistency(s, alpha, n_alpha, ref_u, ref_v, threshold, exact):
    """Eq. 20-22 and the polarisation; returns ``(deg, phi)``.

    ``ref_u`` NaN means VEM: the reference is the flock's circular mean
    heading. Alpha drones are the reference state and are left out of the
    sum (they add exactly 0 when noise-free). A flock with no non-alpha drone
    is fully consistent (Deg = 1). Unless ``exact``, a returned
    ``deg < threshold`` may be an upper bound of the true value.
    """
    n = s.shape[1]
    u = s[U]
    v = s[V]
    su, sv, norm = heading_sum(s)
    phi = norm / n
    if math.isnan(ref_u):
        ref_u, ref_v = (su / norm, sv / norm) if norm > 0.0 else (1.0, 0.0)
    n_free = n - n_alpha
    if n_free == 0:
        return 1.0, phi
    if not exact:
        bound = 0.0
        for q in range(n):
            if not alpha[q]:
                bound += abs(u[q] * ref_v - v[q] * ref_u)
        deg = (math.pi - bound / n_free) / math.pi
        if deg < threshold:
            return deg, phi
    dev = 0.0
    for q in range(n):
        if not alpha[q]:
            dev += math.atan2(abs(u[q] * ref_v - v[q] * ref_u), u[q] * ref_u + v[q] * ref_v)
    return (math.pi - dev / n_free) / math.pi, phi


@njit(cache=True, nogil=True, fastmath={"reassoc"})
def _sums1(bx, by, bu, bv, xi, yi, r2):
    """Weighted heading sums of eq. 11 for one drone over candidates ``b*``.

    Only the order of summation is relaxed (so that the loop vectorises); the
    neighbour test ``0 < d^2 <= r^2`` is evaluated exactly. The weights are
    loaded before the test, so that it becomes a plain and-mask.
    """
    c = 0.0
    s = 0.0
    for t in range(bx.shape[0]):
        dx = bx[t] - xi
        dy = by[t] - yi
        a = bu[t]
        b = bv[t]
        d2 = dx * dx + dy * dy
        seen = (d2 <= r2) & (d2 > 0.0)
        c += a if seen else 0.0
        s += b if seen else 0.0
    return c, s


@njit(cache=True, nogil=True, fastmath={"reassoc"})
def _sums2(bx, by, bu, bv, xi, yi, xj, yj, r2):
    """:func:`_sums1` for two drones at once: every candidate is loaded once."""
    ci = 0.0
    si = 0.0
    cj = 0.0
    sj = 0.0
    for t in range(bx.shape[0]):
        ex = bx[t]
        ey = by[t]
        a = bu[t]
        b = bv[t]
        dx = ex - xi
        dy = ey - yi
        d2 = dx * dx + dy * dy
        seen = (d2 <= r2) & (d2 > 0.0)
        ci += a if seen else 0.0
        si += b if seen else 0.0
        dx = ex - xj
        dy = ey - yj
        d2 = dx * dx + dy * dy
        seen = (d2 <= r2) & (d2 > 0.0)
        cj += a if seen else 0.0
        sj += b if seen else 0.0
    return ci, si, cj, sj


@njit(cache=True, nogil=True)
def _brute_sums(x, y, wu, wv, w, p, box, r2, nu, nv, nw):
    """Eq. 11 sums for drone p over all drones (boxes too small for cells).

    ``w`` (not empty): the weights, summed into ``nw[p]`` as well.
    """
    weighted = w.shape[0] > 0
    c = 0.0
    sn = 0.0
    ws = 0.0
    for q in range(x.shape[0]):
        dx = minimum_image(x[q] - x[p], box)
        dy = minimum_image(y[q] - y[p], box)
        d2 = dx * dx + dy * dy
        if 0.0 < d2 <= r2:
            c += wu[q]
            sn += wv[q]
            if weighted:
                ws += w[q]
    nu[p] = c
    nv[p] = sn
    if weighted:
        nw[p] = ws


@njit(cache=True, nogil=True, fastmath={"reassoc"})
def _weight_sum(bx, by, bw, xi, yi, r2):
    """The sum of the weights of the candidates ``b*`` within r of ``(xi, yi)`` (W_i)."""
    total = 0.0
    for t in range(bx.shape[0]):
        dx = bx[t] - xi
        dy = by[t] - yi
        d2 = dx * dx + dy * dy
        total += bw[t] if (d2 <= r2) & (d2 > 0.0) else 0.0
    return total


@njit(cache=True, nogil=True, error_model="numpy")
def normalise(c, s, u, v):
    """Turn the sums ``(c, s)`` into unit headings in place; ``(u, v)`` where nobody was seen.

    (NumPy's error model: the division by zero of a drone alone is discarded,
    and the loop vectorises.)
    """
    for p in range(c.shape[0]):
        a = c[p]
        b = s[p]
        alone = (a == 0.0) & (b == 0.0)
        inv_norm = 1.0 / math.sqrt(a * a + b * b)
        c[p] = u[p] if alone else a * inv_norm
        s[p] = v[p] if alone else b * inv_norm


@njit(cache=True, nogil=True)
def synchronous_sums(s, wu, wv, w, box, radius, grid, start, brute, sums):
    """The sums of eq. 11 of every drone from the state at step k.

    ``wu, wv`` are the weighted unit headings; ``sums = (nu, nv, nw)``
    receives, per drone, the sums of its neighbours' weighted headings and,
    when ``w`` (the weights) is not empty, of their weights (W_i).

    Row by row of cells, the band of the three rows around it is copied into
    one buffer (:func:`~flocknav.kernels.stages.fill_band`); the drones of a
    cell are then summed in pairs over their block, a contiguous range of the
    band. The range is rounded up to the step of the vector loop (4 for a
    pair, 8 for a single drone) so that no scalar tail runs: the extra
    entries are from columns at least two cells away (never neighbours) or
    the far-away padding. (The buffers are allocated here: LLVM then knows
    they alias nothing.)
    """
    nu, nv, nw = sums
    n = s.shape[1]
    x = s[X]
    y = s[Y]
    r2 = radius * radius
    weighted = w.shape[0] > 0
    mx, my = grid[0], grid[1]
    if brute:
        for p in range(n):
            _brute_sums(x, y, wu, wv, w, p, box, r2, nu, nv, nw)
        return
    size = band_size(n)
    bx = np.empty(size)
    by = np.empty(size)
    bu = np.empty(size)
    bv = np.empty(size)
    bw = np.empty(size) if weighted else w  # (empty: no weights)
    col = np.empty(mx + 3, np.int64)
    for cy in range(my):
        if start[cy * mx] == start[(cy + 1) * mx]:
            continue
        fill_band((x, y, wu, wv, w), (bx, by, bu, bv, bw), cy, grid, box, start, col)
        for cx in range(mx):
            p = start[cy * mx + cx]
            p1 = start[cy * mx + cx + 1]
            if p == p1:
                continue
            t0 = col[cx]
            nb = col[cx + 3] - t0
            t4 = t0 + (nb + 3) // 4 * 4
            t8 = t0 + (nb + 7) // 8 * 8
            if weighted:
                for q in range(p, p1):
                    nw[q] = _weight_sum(bx[t0:t8], by[t0:t8], bw[t0:t8], x[q], y[q], r2)
            while p + 1 < p1:
                ci, si, cj, sj = _sums2(
                    bx[t0:t4], by[t0:t4], bu[t0:t4], bv[t0:t4], x[p], y[p], x[p + 1], y[p + 1],
                    r2,
                )  # fmt: skip
                nu[p] = ci
                nv[p] = si
                nu[p + 1] = cj
                nv[p + 1] = sj
                p += 2
            if p < p1:
                nu[p], nv[p] = _sums1(bx[t0:t8], by[t0:t8], bu[t0:t8], bv[t0:t8], x[p], y[p], r2)


@njit(cache=True, nogil=True)
def _unit(a, b, keep_a, keep_b):
    """``(a, b)`` normalised; ``(keep_a, keep_b)`` when it is the zero vector."""
    if a == 0.0 and b == 0.0:
        return keep_a, keep_b
    h = math.hypot(a, b)  # (hypot: no underflow of tiny sums)
    return a / h, b / h


@njit(cache=True, nogil=True)
def noisy_heading(c, s, wsum, u, v, noise_model, eta, draw):
    """A drone's new unit heading from its sums (docs/physics.md): eq. 11-12 and the noise.

    ``(c, s)``: the sums of the neighbours' weighted headings, ``wsum``
    their weights; ``(u, v)`` the drone's heading (kept when it sees
    nobody); ``draw`` the step's noise draw: the angle dtheta (ANGULAR), or
    the direction of the random unit vector xi (the vectorial models).
    ANGULAR: the normalised sum turned by dtheta. VECTORIAL: normalise(m +
    eta xi), m = sum / wsum (the drone's heading if it sees nobody).
    VECTORIAL_UNIT: normalise(e + eta xi), e the normalised sum. Where that
    vector is exactly 0, the noise-free heading.
    """
    if noise_model == ANGULAR:
        a, b = _unit(c, s, u, v)
        return turn(a, b, draw) if draw != 0.0 else (a, b)
    if noise_model == VECTORIAL:
        if wsum > 0.0:
            ma = c / wsum
            mb = s / wsum
            ea, eb = _unit(ma, mb, u, v)
        else:  # nobody seen: m is the drone's own heading
            ma, mb, ea, eb = u, v, u, v
    else:
        ea, eb = _unit(c, s, u, v)
        ma, mb = ea, eb
    if eta == 0.0:
        return ea, eb
    return _unit(ma + eta * math.cos(draw), mb + eta * math.sin(draw), ea, eb)


@njit(cache=True, nogil=True)
def alpha_heading(dem, noise_model, eta, draw):
    """An alpha drone's new unit heading and angle: its demanded heading ``dem`` plus noise.

    The same kind of noise as the others': turned by dtheta (ANGULAR; the
    angle is then ``wrap(dem + dtheta)`` exactly), or normalise(e_d + eta
    xi) (the vectorial models; the angle is that of the unit vector, NaN).
    """
    a = math.cos(dem)
    b = math.sin(dem)
    if noise_model == ANGULAR:
        if draw != 0.0:
            a, b = turn(a, b, draw)
        return a, b, wrap_angle(dem + draw)
    if eta == 0.0:
        return a, b, wrap_angle(dem)
    a, b = _unit(a + eta * math.cos(draw), b + eta * math.sin(draw), a, b)
    return a, b, math.nan


@njit(cache=True, nogil=True)
def sequential_sweep(s, alpha, inv, layer, model, noise, grid, start, brute, runs):
    """Algorithm 1 read literally: drones in label order, each updated in place.

    Drone i (sorted position ``inv[i]``) sees the new heading and position of
    every drone labelled below it. Layers (and so weights) are those of step
    k, as docs/model.md section 3 fixes. ``model``: ``(weights, box, radius,
    speed, include_self)``; ``noise``: ``(noise_model, eta, draws, dem)``:
    the draws by label (empty: none) and each alpha drone's demanded heading
    by sorted position. The cells were built with side >= radius + speed, so
    a drone that has already moved this step is still found from its old cell.
    """
    weights, box, radius, speed, include_self = model
    noise_model, eta, draws, dem = noise
    mx, my, h, x0, y0 = grid
    lo, hi, sx, sy = runs
    n = s.shape[1]
    x = s[X]
    y = s[Y]
    u = s[U]
    v = s[V]
    r2 = radius * radius
    noisy = draws.shape[0] > 0
    for i in range(n):
        p = inv[i]
        draw = draws[i] if noisy else 0.0
        if alpha[p]:
            a, b, s[TH, p] = alpha_heading(dem[p], noise_model, eta, draw)
        else:
            s[TH, p] = math.nan
            if brute:
                nr = 1
                lo[0] = 0
                hi[0] = n
            else:
                nr = block_runs(
                    cell_index(x[p], y[p], mx, my, h, x0, y0), mx, my, box, start, lo, hi, sx, sy
                )
            c = 0.0
            sn = 0.0
            ws = 0.0
            for r in range(nr):
                for q in range(lo[r], hi[r]):
                    dx = minimum_image(x[q] - x[p], box)
                    dy = minimum_image(y[q] - y[p], box)
                    d2 = dx * dx + dy * dy
                    if 0.0 < d2 <= r2:
                        w = weights[layer[q]]
                        c += w * u[q]
                        sn += w * v[q]
                        ws += w
            if include_self:
                w = weights[layer[p]]
                c += w * u[p]
                sn += w * v[p]
                ws += w
            if noise_model != ANGULAR:
                a, b = noisy_heading(c, sn, ws, u[p], v[p], noise_model, eta, draw)
            else:
                if c == 0.0 and sn == 0.0:  # nobody seen: keep the heading
                    a = u[p]
                    b = v[p]
                else:
                    norm = math.sqrt(c * c + sn * sn)
                    a = c / norm
                    b = sn / norm
                if noisy:
                    a, b = turn(a, b, draw)
        u[p] = a
        v[p] = b
        xn = x[p] + speed * a
        yn = y[p] + speed * b
        if box > 0.0:
            xn = wrap_coordinate(xn, box)
            yn = wrap_coordinate(yn, box)
        x[p] = xn
        y[p] = yn
