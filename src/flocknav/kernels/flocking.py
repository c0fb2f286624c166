"""The flocking stages of the engine: the pair terms of eq. 16-17 and the path's cross-track.

:func:`flocknav.kernels.engine.run` composes these into a flight (its
``FLOCKING`` velocity). On the engine's sorted layout, each row of cells is
copied with its two neighbour rows into one band ordered by column, and a
drone's candidates are then one contiguous range of the band, summed by a
loop that vectorises: alignment, repulsion and attraction in one pass, which
also tells whether any candidate but the drone itself could count in the pair
statistics (drones closer than the safety distance, at the same point, and
the closest pair within reach); only then are those taken, in a pass of
their own.

With real-world conditions on (docs/realworld.md): the pairs of a live and
a failed drone closer than the safety distance (:func:`wreck_pairs`), and the
swarm metrics of a step (:func:`live_cohesion`, :func:`largest_component`).
In these, ``gone`` (bool by sorted position; length 0: no failed drone)
marks the failed drones.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flocknav.kernels.grid import block_runs, cell_index, minimum_image
from flocknav.kernels.obstacles import point_segment
from flocknav.kernels.stages import X, Y, band_size, fill_band


@njit(cache=True, nogil=True)
def cross_track(px, py, wp, closed, heading, x0, y0):
    """Distance from ``(px, py)`` to the path.

    A polyline (closed: with its last-to-first leg), or for a constant
    heading the line through the informed drone's start along that heading.
    """
    if not math.isnan(heading):
        return abs((px - x0) * math.sin(heading) - (py - y0) * math.cos(heading))
    p = wp.shape[0]
    if p == 1:
        return math.hypot(px - wp[0, 0], py - wp[0, 1])
    best = math.inf
    legs = p if closed else p - 1
    for s in range(legs):
        e = (s + 1) % p
        best = min(best, point_segment(px, py, wp[s, 0], wp[s, 1], wp[e, 0], wp[e, 1]))
    return best


# Per-drone sums of a step, one row each: alignment (sin, cos), the weighted
# repulsion + attraction (x, y: c_rep rep + c_att att of eq. 16, scaled by a
# power of two), and drones closer than `safety` and at distance 0 (both
# counting the drone itself). (The closest pair within reach is all_sums'
# return value alone: no row is written for it.)
SA, CA, FX, FY, CLOSE, ZERO = 0, 1, 2, 3, 4, 5
NSUM = 6


@njit(cache=True, nogil=True, fastmath={"reassoc"}, error_model="numpy")
def _flight_sums(bx, by, bu, bv, t0, t8, xi, yi, ra2, forces, rare2, out, p):
    """Eq. 16-17 for the drone at ``(xi, yi)`` over candidates ``b*[t0:t8]``.

    Writes column ``p`` of ``out`` (rows ``SA`` ... ``FY``). ``bu, bv``
    are the candidates' weighted unit headings; ``forces`` is ``(r_rep,
    r_att, c_rep / r_rep, c_att / (r_att - r_rep))``, so that repulsion
    (d <= r_rep) and attraction (r_rep < d <= r_att) share one factor,
    ``(r_rep - d) / d`` times the constant of the range. Only the order of
    summation is relaxed (so that the loop vectorises); every range test is
    exact, and a candidate at distance 0 (the drone itself, or one at the
    same point) adds to no term.

    Returns how many candidates have ``d^2 <= rare2``, a bound above every
    distance the pair statistics count (:func:`_rare_bound`). A count of 1
    is the drone itself alone: its statistics are then known without a pass
    (:func:`all_sums`); otherwise :func:`_pair_stats` takes them. The
    statistics' own five compares and three sums cost a quarter of the pass
    (measured 2026-12-24, AMD EPYC), this count one compare and one sum.

    The candidates come as a range of whole buffers, not as slices, and this
    function calls no other: numba counts the references of a slice made for
    a call, and of an array passed on to a call in a branch, up and down with
    atomic instructions (four slices and the closest-pair call were 14 a
    drone, a third of a flight step). The range is indexed unsigned, so that
    numba's check for negative indices does not turn the loads into gathers.
    """
    r_rep, r_att, k_rep, k_att = forces
    sa = 0.0
    ca = 0.0
    fx = 0.0
    fy = 0.0
    rare = 0.0
    u0 = np.uint64(t0)
    for k in range(t8 - t0):
        t = u0 + np.uint64(k)
        dx = xi - bx[t]  # x_ij = x_i - x_j points from j to i
        dy = yi - by[t]
        d2 = dx * dx + dy * dy
        seen = d2 > 0.0
        aligned = seen & (d2 <= ra2)
        ca += bu[t] if aligned else 0.0
        sa += bv[t] if aligned else 0.0
        d = math.sqrt(d2)
        inside = seen & (d <= r_att)
        w = (r_rep - d) / d * (k_rep if d <= r_rep else k_att)
        fx += w * dx if inside else 0.0  # (the select after the product: pads are at inf)
        fy += w * dy if inside else 0.0
        rare += 1.0 if d2 <= rare2 else 0.0
    out[SA, p] = sa
    out[CA, p] = ca
    out[FX, p] = fx
    out[FY, p] = fy
    return rare


@njit(cache=True, nogil=True)
def _rare_bound(reach2, s2, best2):
    """The largest d^2 below every one the pair statistics count, at ``0`` or above.

    A candidate counts in :func:`_pair_stats` when ``d^2 < s2``, ``d^2 == 0``,
    or ``d^2 <= reach2`` and ``d^2 < best2``: all are ``d^2 < q`` for
    ``q = max(s2, min(best2, next(reach2)))`` (next: the float after), that
    is ``d^2 <= `` the float before q (0 where q is 0).
    """
    q = max(s2, min(best2, np.nextafter(reach2, np.inf)))
    return np.nextafter(q, 0.0) if q > 0.0 else 0.0


@njit(cache=True, nogil=True, error_model="numpy", fastmath={"reassoc"})
def _pair_stats(bx, by, t0, t8, xi, yi, reach2, s2, best2, out, p):
    """The pair statistics of a drone's candidates (rows ``CLOSE, ZERO``: those closer than
    ``safety`` and at distance 0, the drone itself included; returns how many within reach
    are closer than ``best2``). Its sums are of 0 and 1, exact in any order, so the loop may
    be vectorised (``reassoc``)."""
    close = 0.0
    zero = 0.0
    closer = 0.0
    u0 = np.uint64(t0)
    for k in range(t8 - t0):
        t = u0 + np.uint64(k)
        dx = xi - bx[t]
        dy = yi - by[t]
        d2 = dx * dx + dy * dy
        close += 1.0 if d2 < s2 else 0.0
        zero += 1.0 if d2 == 0.0 else 0.0
        closer += 1.0 if (d2 > 0.0) & (d2 <= reach2) & (d2 < best2) else 0.0
    out[CLOSE, p] = close
    out[ZERO, p] = zero
    return closer


@njit(cache=True, nogil=True)
def _closest(bx, by, t0, t8, xi, yi, reach2):
    """The smallest squared distance ``0 < d^2 <= reach2`` to candidates ``t0:t8`` (inf if none).

    A min does not vectorise, so four independent minima run side by side
    (candidate ranges are whole multiples of 8, or of 1 in brute force).
    """
    m0 = m1 = m2 = m3 = np.inf
    t = t0
    while t + 4 <= t8:
        for k in range(4):
            dx = xi - bx[t + k]
            dy = yi - by[t + k]
            d2 = dx * dx + dy * dy
            if 0.0 < d2 <= reach2:
                if k == 0:
                    m0 = min(m0, d2)
                elif k == 1:
                    m1 = min(m1, d2)
                elif k == 2:
                    m2 = min(m2, d2)
                else:
                    m3 = min(m3, d2)
        t += 4
    for q in range(t, t8):
        dx = xi - bx[q]
        dy = yi - by[q]
        d2 = dx * dx + dy * dy
        if 0.0 < d2 <= reach2:
            m0 = min(m0, d2)
    return min(min(m0, m1), min(m2, m3))


@njit(cache=True, nogil=True)
def all_sums(s, wu, wv, box, grid, start, brute, ra2, forces, reach2, s2, best2, out,
             stats_only=False):  # fmt: skip
    """:func:`_flight_sums` and the pair statistics of every drone: band by band, or over all
    drones when ``brute``.

    The statistics (rows ``CLOSE, ZERO``, and the closest pair) come from
    :func:`_pair_stats` only for a drone with a candidate other than itself
    that they could count (:func:`_flight_sums`' count of those below
    :func:`_rare_bound` is not 1): for the others they are the drone itself
    alone (closer than ``safety`` when ``s2 > 0``, at distance 0, no closer
    pair), the same numbers without the pass. ``stats_only``: the pair
    statistics alone (:func:`_pair_stats`; rows ``SA ... FY`` of ``out``
    untouched, ``wu, wv`` unread: the radio's sums come from the messages).
    Returns ``best2`` lowered to the smallest squared pair distance within
    reach seen.
    """
    n = s.shape[1]
    x = s[X]
    y = s[Y]
    self_close = 1.0 if s2 > 0.0 else 0.0  # (d^2 = 0 < s2: each drone counts itself)
    rare2 = _rare_bound(reach2, s2, best2)
    if brute:  # a periodic box too small for cells: every drone at its minimum image
        bx = np.empty(n)
        by = np.empty(n)
        for p in range(n):
            for q in range(n):  # the image of q nearest p, as the bands shift them
                bx[q] = x[q] + (minimum_image(x[q] - x[p], box) - (x[q] - x[p]))
                by[q] = y[q] + (minimum_image(y[q] - y[p], box) - (y[q] - y[p]))
            rare = 0.0
            if not stats_only:
                rare = _flight_sums(bx, by, wu, wv, 0, n, x[p], y[p], ra2, forces, rare2, out, p)
            # (The statistics after the pass, the same in both loops: written out in each,
            # since a shared inlined function made flights 24 % slower, measured.)
            if rare == 1.0 and math.isfinite(x[p]) and math.isfinite(y[p]):  # itself alone
                out[CLOSE, p] = self_close
                out[ZERO, p] = 1.0
                continue
            closer = _pair_stats(bx, by, 0, n, x[p], y[p], reach2, s2, best2, out, p)
            if closer > 0.0:
                best2 = min(best2, _closest(bx, by, 0, n, x[p], y[p], reach2))
                rare2 = _rare_bound(reach2, s2, best2)
        return best2
    mx, my = grid[0], grid[1]
    size = band_size(n)
    bx = np.empty(size)
    by = np.empty(size)
    bu = np.empty(size)
    bv = np.empty(size)
    col = np.empty(mx + 3, np.int64)
    none = np.empty(0)
    for cy in range(my):
        if start[cy * mx] == start[(cy + 1) * mx]:
            continue
        fill_band((x, y, wu, wv, none), (bx, by, bu, bv, none), cy, grid, box, start, col)
        for cx in range(mx):
            t0 = col[cx]
            t8 = t0 + (col[cx + 3] - t0 + 7) // 8 * 8  # the extra entries are never in reach
            for p in range(start[cy * mx + cx], start[cy * mx + cx + 1]):
                rare = 0.0
                if not stats_only:
                    rare = _flight_sums(bx, by, bu, bv, t0, t8, x[p], y[p], ra2, forces, rare2,
                                        out, p)  # fmt: skip
                if rare == 1.0 and math.isfinite(x[p]) and math.isfinite(y[p]):  # itself alone
                    out[CLOSE, p] = self_close
                    out[ZERO, p] = 1.0
                    continue
                closer = _pair_stats(bx, by, t0, t8, x[p], y[p], reach2, s2, best2, out, p)
                if closer > 0.0:
                    best2 = min(best2, _closest(bx, by, t0, t8, x[p], y[p], reach2))
                    rare2 = _rare_bound(reach2, s2, best2)
    return best2


@njit(cache=True, nogil=True)
def _is_gone(gone, q):
    return gone.shape[0] > 0 and gone[q]


@njit(cache=True, nogil=True)
def wreck_pairs(s, gone, box, s2, grid, start, brute, runs):
    """The pairs of a failed drone and a live one closer than the safety distance (d^2 < s2)."""
    mx, my, h, x0, y0 = grid
    lo, hi, sx, sy = runs
    n = s.shape[1]
    x = s[X]
    y = s[Y]
    count = 0.0
    for a in range(n):
        if not gone[a]:
            continue
        if brute:
            for q in range(n):
                if not gone[q]:
                    dx = minimum_image(x[q] - x[a], box)
                    dy = minimum_image(y[q] - y[a], box)
                    if dx * dx + dy * dy < s2:
                        count += 1.0
            continue
        c = cell_index(x[a], y[a], mx, my, h, x0, y0)
        nr = block_runs(c, mx, my, box, start, lo, hi, sx, sy)
        for r in range(nr):
            for q in range(lo[r], hi[r]):
                if not gone[q]:
                    dx = x[q] + sx[r] - x[a]
                    dy = y[q] + sy[r] - y[a]
                    if dx * dx + dy * dy < s2:
                        count += 1.0
    return count


@njit(cache=True, nogil=True)
def live_cohesion(s, gone, box):
    """The live drones' mean distance to their centroid (NaN if none is live).

    In the periodic box the centroid is, per axis, the circular mean of the
    coordinates (angles 2 pi x / L), and distances are minimum images.
    """
    n = s.shape[1]
    x = s[X]
    y = s[Y]
    live = 0
    cx = 0.0
    cy = 0.0
    sxs = sxc = sys_ = syc = 0.0
    for p in range(n):
        if _is_gone(gone, p):
            continue
        live += 1
        if box > 0.0:
            tx = 2.0 * math.pi * x[p] / box
            ty = 2.0 * math.pi * y[p] / box
            sxs += math.sin(tx)
            sxc += math.cos(tx)
            sys_ += math.sin(ty)
            syc += math.cos(ty)
        else:
            cx += x[p]
            cy += y[p]
    if live == 0:
        return math.nan
    if box > 0.0:
        cx = (math.atan2(sxs, sxc) / (2.0 * math.pi)) % 1.0 * box
        cy = (math.atan2(sys_, syc) / (2.0 * math.pi)) % 1.0 * box
    else:
        cx /= live
        cy /= live
    total = 0.0
    for p in range(n):
        if _is_gone(gone, p):
            continue
        total += math.hypot(minimum_image(x[p] - cx, box), minimum_image(y[p] - cy, box))
    return total / live


@njit(cache=True, nogil=True)
def largest_component(s, gone, box, radius, grid, start, brute, runs, label, queue):
    """The size of the largest connected component of live drones (links 0 < d <= radius).

    A breadth-first search over the cells (of side >= radius); ``label`` and
    ``queue``: int64 (N,) scratch space.
    """
    mx, my, h, x0, y0 = grid
    lo, hi, sx, sy = runs
    n = s.shape[1]
    x = s[X]
    y = s[Y]
    r2 = radius * radius
    for q in range(n):
        label[q] = -2 if _is_gone(gone, q) else -1
    largest = 0
    c = 0
    for root in range(n):
        if label[root] != -1:
            continue
        label[root] = c
        queue[0] = root
        head = 0
        tail = 1
        while head < tail:
            a = queue[head]
            head += 1
            if brute:
                for q in range(n):
                    if label[q] == -1:
                        dx = minimum_image(x[q] - x[a], box)
                        dy = minimum_image(y[q] - y[a], box)
                        d2 = dx * dx + dy * dy
                        if 0.0 < d2 <= r2:
                            label[q] = c
                            queue[tail] = q
                            tail += 1
                continue
            nr = block_runs(
                cell_index(x[a], y[a], mx, my, h, x0, y0), mx, my, box, start, lo, hi, sx, sy
            )
            for r in range(nr):
                for q in range(lo[r], hi[r]):
                    if label[q] == -1:
                        dx = x[q] + sx[r] - x[a]
                        dy = y[q] + sy[r] - y[a]
                        d2 = dx * dx + dy * dy
                        if 0.0 < d2 <= r2:
                            label[q] = c
                            queue[tail] = q
                            tail += 1
        largest = max(largest, tail)
        c += 1
    return largest
