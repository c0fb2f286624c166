"""The flocking stages of the engine: the pair terms of eq. 16-17 and the path's cross-track.

:func:`flocknav.kernels.engine.run` composes these into a flight (its
``FLOCKING`` velocity). On the engine's sorted layout, each row of cells is
copied with its two neighbour rows into one band ordered by column, and a
drone's candidates are then one contiguous range of the band, summed by a
loop that vectorises: every pair term in one pass (alignment, repulsion,
attraction, and the pair statistics: drones closer than the safety distance,
at the same point, and the closest pair within reach).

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

from flocknav.kernels.grid import block_runs, cell_index, grid_shape, minimum_image
from flocknav.kernels.obstacles import point_segment
from flocknav.kernels.stages import PAD, X, Y, fill_band, turn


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
# power of two), drones
# closer than `safety` and at distance 0 (both counting the drone itself),
# and the smallest squared distance within reach.
SA, CA, FX, FY, CLOSE, ZERO, MIND2 = 0, 1, 2, 3, 4, 5, 6
NSUM = 7


@njit(cache=True, nogil=True, fastmath={"reassoc"}, error_model="numpy")
def _flight_sums(bx, by, bu, bv, xi, yi, ra2, forces, reach2, s2, best2, out, p):
    """Every term of eq. 16-17 for the drone at ``(xi, yi)`` over candidates ``b*``.

    Writes column ``p`` of ``out`` (rows ``SA`` ... ``MIND2``). ``bu, bv``
    are the candidates' weighted unit headings; ``forces`` is ``(r_rep,
    r_att, c_rep / r_rep, c_att / (r_att - r_rep))``, so that repulsion
    (d <= r_rep) and attraction (r_rep < d <= r_att) share one factor,
    ``(r_rep - d) / d`` times the constant of the range. Only the order of
    summation is relaxed (so that the loop vectorises); every range test is
    exact, and a candidate at distance 0 (the drone itself, or one at the
    same point) adds to no term. The closest candidate within reach is looked
    for (a minimum does not vectorise) only when one is closer than
    ``best2``, the smallest squared pair distance of the flight so far; else
    ``MIND2`` is inf.
    """
    r_rep, r_att, k_rep, k_att = forces
    sa = 0.0
    ca = 0.0
    fx = 0.0
    fy = 0.0
    close = 0.0
    zero = 0.0
    closer = 0.0
    for t in range(bx.shape[0]):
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
        close += 1.0 if d2 < s2 else 0.0
        zero += 1.0 if d2 == 0.0 else 0.0
        closer += 1.0 if seen & (d2 <= reach2) & (d2 < best2) else 0.0
    out[SA, p] = sa
    out[CA, p] = ca
    out[FX, p] = fx
    out[FY, p] = fy
    out[CLOSE, p] = close
    out[ZERO, p] = zero
    out[MIND2, p] = _closest(bx, by, xi, yi, reach2) if closer > 0.0 else np.inf


@njit(cache=True, nogil=True, error_model="numpy")
def _pair_stats(bx, by, xi, yi, reach2, s2, best2, out, p):
    """The pair statistics of :func:`_flight_sums` alone (rows ``CLOSE, ZERO, MIND2``)."""
    close = 0.0
    zero = 0.0
    closer = 0.0
    for t in range(bx.shape[0]):
        dx = xi - bx[t]
        dy = yi - by[t]
        d2 = dx * dx + dy * dy
        close += 1.0 if d2 < s2 else 0.0
        zero += 1.0 if d2 == 0.0 else 0.0
        closer += 1.0 if (d2 > 0.0) & (d2 <= reach2) & (d2 < best2) else 0.0
    out[CLOSE, p] = close
    out[ZERO, p] = zero
    out[MIND2, p] = _closest(bx, by, xi, yi, reach2) if closer > 0.0 else np.inf


@njit(cache=True, nogil=True)
def _closest(bx, by, xi, yi, reach2):
    """The smallest squared distance ``0 < d^2 <= reach2`` to a candidate (inf if none).

    A min does not vectorise, so four independent minima run side by side
    (candidate ranges are whole multiples of 8, or of 1 in brute force).
    """
    m0 = m1 = m2 = m3 = np.inf
    n = bx.shape[0]
    t = 0
    while t + 4 <= n:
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
    for q in range(t, n):
        dx = xi - bx[q]
        dy = yi - by[q]
        d2 = dx * dx + dy * dy
        if 0.0 < d2 <= reach2:
            m0 = min(m0, d2)
    return min(min(m0, m1), min(m2, m3))


@njit(cache=True, nogil=True)
def all_sums(s, wu, wv, box, grid, start, brute, ra2, forces, reach2, s2, best2, out,
             stats_only=False):  # fmt: skip
    """:func:`_flight_sums` of every drone: band by band, or over all drones when ``brute``.

    ``stats_only``: the pair statistics alone (:func:`_pair_stats`; rows
    ``SA ... FY`` of ``out`` untouched, ``wu, wv`` unread: the radio's sums
    come from the messages). Returns ``best2`` lowered to the smallest
    squared pair distance within reach seen.
    """
    n = s.shape[1]
    x = s[X]
    y = s[Y]
    if brute:  # a periodic box too small for cells: every drone at its minimum image
        bx = np.empty(n)
        by = np.empty(n)
        for p in range(n):
            for q in range(n):  # the image of q nearest p, as the bands shift them
                bx[q] = x[q] + (minimum_image(x[q] - x[p], box) - (x[q] - x[p]))
                by[q] = y[q] + (minimum_image(y[q] - y[p], box) - (y[q] - y[p]))
            if stats_only:
                _pair_stats(bx, by, x[p], y[p], reach2, s2, best2, out, p)
            else:
                _flight_sums(bx, by, wu, wv, x[p], y[p], ra2, forces, reach2, s2, best2, out, p)
            best2 = min(best2, out[MIND2, p])
        return best2
    mx, my = grid[0], grid[1]
    size = 2 * n + 2 * PAD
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
            if stats_only:
                for p in range(start[cy * mx + cx], start[cy * mx + cx + 1]):
                    _pair_stats(bx[t0:t8], by[t0:t8], x[p], y[p], reach2, s2, best2, out, p)
                    best2 = min(best2, out[MIND2, p])
                continue
            for p in range(start[cy * mx + cx], start[cy * mx + cx + 1]):
                _flight_sums(
                    bx[t0:t8], by[t0:t8], bu[t0:t8], bv[t0:t8], x[p], y[p],
                    ra2, forces, reach2, s2, best2, out, p,
                )  # fmt: skip
                best2 = min(best2, out[MIND2, p])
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


# --- Radio: messages with loss, delay, a neighbour limit and sensing noise -----------
#
# (docs/realworld.md section 5.) Every random decision of the radio is a
# counter-based hash of (key, step, receiver, sender, stream) -> a uniform in
# [0, 1) (splitmix64's finaliser, chained): it depends on no loop order, costs
# no state, and flocknav.control.link_uniform is the same function in Python.
# Streams: 0 the loss draw; 1, 2 the received position's Box-Muller pair; 3, 4
# the received heading's.

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_TWO_PI = 2.0 * math.pi
# A Box-Muller radius from a 53-bit uniform is at most sqrt(-2 ln 2^-53) = 8.5717:
# a received position is never farther than this many sigma_pos from the sent one.
NOISE_BOUND = 8.6


@njit(cache=True, nogil=True)
def _mix(z):
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


@njit(cache=True, nogil=True)
def _chain(h, value):
    return _mix((h ^ np.uint64(value)) + _GOLDEN)


@njit(cache=True, nogil=True)
def _uniform(h):
    return float(h >> _S11) * (1.0 / 9007199254740992.0)


@njit(cache=True, nogil=True)
def link_uniform(key, step, receiver, sender, stream):
    """The radio's uniform in [0, 1) of one message and stream (see above)."""
    h = _chain(_chain(_chain(_chain(key, step), receiver), sender), stream)
    return _uniform(h)


@njit(cache=True, nogil=True)
def _gaussians(hs, stream):
    """A standard normal pair (Box-Muller) from streams ``stream`` and ``stream + 1``."""
    u1 = 1.0 - _uniform(_chain(hs, stream))  # in (0, 1]
    u2 = _uniform(_chain(hs, stream + 1))
    rho = math.sqrt(-2.0 * math.log(u1))
    return rho * math.cos(_TWO_PI * u2), rho * math.sin(_TWO_PI * u2)


@njit(cache=True, nogil=True)
def radio_receive(s, ids, alpha, gone, ring, src, dst, k, radio, box, csr, work, flight):
    """Stage 4 with radio: this step's messages, received and kept, and the layers from them.

    ``s``, ``ids``, ``alpha``, ``gone``: the sorted state, labels, alpha
    flags and failed drones (length 0: none) of step k. ``ring``: ``(rx, ry,
    ru, rv, rok, rcode)``, the broadcasts by slot and label (rcode: int64
    (slots, H, N), the layer code of every round); slot ``dst`` gets step
    k's, and the messages read are slot ``src``'s (step k - delay; nothing
    when ``rok`` is false there). ``radio``: ``(p_loss, sigma_pos,
    sigma_heading, max_neighbours (0: all), reach R, radius r, key, far)``.
    ``csr``: ``(off, nj, ndx, ndy, nd2, nu, nv)``, each receiver's kept
    messages (by sorted position; grown as needed); ``work``: scratch
    (:func:`radio_work`): the sender grid (the senders that broadcast, sorted
    by cell: labels ``order``, sent positions ``bx, by``, cell starts
    ``cstart``), and one receiver's candidates and messages.

    A receiver's candidates are the senders of the 3 x 3 block of cells
    around it, in the order of the cells (row by row) and, within a cell, of
    the labels. A branch-free pass over each run of the block keeps those
    within a hair more than the window (periodic images by the run's shift);
    only these go through the exact test (by the minimum image), the hash,
    the noise and the loss. Results do not depend on the first pass: it
    keeps every candidate the exact test can accept, in the same order.

    ``flight``: ``(weights, ra2, forces, out)`` as for :func:`radio_sums`.
    With a delay (``src != dst``) the senders' codes are all known already:
    each receiver's layer and its rows ``SA, CA, FX, FY`` of ``out``
    (:func:`radio_sums`, term for term) are then taken from its kept
    messages at once, and ``csr`` is left as it is; without one, ``csr``
    gets the kept messages, the layers come after all are received, and the
    sums are :func:`radio_sums`'s.

    Returns ``(csr, work, delivered, lost, n_alpha)`` and writes ``layer``
    codes into ``rcode[dst]`` by label.
    """
    rx, ry, ru, rv, rok, rcode = ring
    p_loss, sigma_pos, sigma_heading, max_nb, reach, radius, key, far = radio
    off, nj, ndx, ndy, nd2, nu, nv = csr
    order, cstart, cell, bx, by, cand, mj, mdx, mdy, md2, rank, lossu, lo, hi, shx, shy = work
    n = s.shape[1]
    px = s[X]
    py = s[Y]
    pu = s[2]
    pv = s[3]
    hops = rcode.shape[1]
    weights, ra2, forces, out = flight
    r_rep, r_att, k_rep, k_att = forces
    inline = src != dst
    best_code = np.empty(hops, np.int64)
    # Step k's broadcasts (a failed drone sends nothing).
    n_alpha = 0
    for p in range(n):
        i = ids[p]
        rx[dst, i] = px[p]
        ry[dst, i] = py[p]
        ru[dst, i] = pu[p]
        rv[dst, i] = pv[p]
        rok[dst, i] = not _is_gone(gone, p)
        rcode[dst, 0, i] = 1 if alpha[p] else far
        if alpha[p]:
            n_alpha += 1
    delivered = 0
    lost = 0
    off[0] = 0
    # The senders' grid over their sent positions; a received position is within
    # NOISE_BOUND sigma_pos of the sent one, so cells of that much more than R
    # hold every message that can arrive within R.
    window = reach + NOISE_BOUND * sigma_pos
    sx = rx[src]
    sy = ry[src]
    grid = grid_shape(sx, sy, box, window)
    mx, my, h, x0, y0 = grid
    brute = box > 0.0 and mx < 3
    ncell = 1 if brute else mx * my
    if cstart.shape[0] < 2 * ncell + 2:
        cstart = np.empty(2 * ncell + 2, np.int64)
    cstart[: ncell + 1] = 0
    sending = rok[src]
    for j in range(n):  # (only the drones that broadcast at step k - delay)
        c = 0 if brute else cell_index(sx[j], sy[j], mx, my, h, x0, y0)
        cell[j] = c
        if sending[j]:
            cstart[c + 1] += 1
    for c in range(ncell):
        cstart[c + 1] += cstart[c]
    fill = cstart[ncell + 1 : 2 * ncell + 1]
    fill[:] = cstart[:ncell]
    for j in range(n):  # (labels in increasing order within a cell)
        if sending[j]:
            c = cell[j]
            t = fill[c]
            order[t] = j
            bx[t] = sx[j]
            by[t] = sy[j]
            fill[c] = t + 1
    win2 = window * window * (1.0 + 1e-12)  # (then the exact test, as the controller's)
    # The first pass's bound: a hair more than the window, so that no rounding of
    # the shifted images can drop a candidate the exact test accepts.
    loose = window * (1.0 + 1e-9) + 1e-9 * box
    loose2 = loose * loose
    r2 = radius * radius
    noisy_pos = sigma_pos > 0.0
    # In range: 0 < d2 <= lim2, the same as d2 <= reach2 or sqrt(d2) <= reach.
    lim2 = _range_limit(reach)
    if not noisy_pos:
        lim2 = min(lim2, win2)  # (without noise, the window's test too)
    # A received position is at least (sent distance - sigma_pos rho) away: beyond
    # reach by more than rounding, it is out of range whatever its angle.
    slack = reach * (1.0 + 1e-9) + 1e-9 * box
    total = 0
    last = -1
    nr = 0
    for p in range(n):
        if _is_gone(gone, p):  # a failed drone receives nothing
            off[p + 1] = total
            if inline:
                for rnd in range(1, hops):
                    rcode[dst, rnd, ids[p]] = 1 if alpha[p] else far
                out[SA, p] = 0.0
                out[CA, p] = 0.0
                out[FX, p] = 0.0
                out[FY, p] = 0.0
            continue
        i = ids[p]
        xi = px[p]
        yi = py[p]
        hk = _chain(_chain(key, k), i)
        if brute:
            nr = 1
            lo[0] = 0
            hi[0] = cstart[1]
            shx[0] = math.nan  # (every sender at its minimum image)
            shy[0] = math.nan
        else:
            cc = cell_index(xi, yi, mx, my, h, x0, y0)
            if cc != last:  # (receivers come sorted by cell: mostly the last one's block)
                nr = block_runs(cc, mx, my, box, cstart, lo, hi, shx, shy)
                last = cc
        c = 0
        if not noisy_pos:
            # The messages in range, in candidate order: a branch-free pass over
            # each run of the block (its own image exact, see above), the minimum
            # image taken only in the runs across the periodic edges.
            for r in range(nr):
                if shx[r] == 0.0 and shy[r] == 0.0:
                    for q in range(lo[r], hi[r]):
                        dx = xi - bx[q]
                        dy = yi - by[q]
                        d2 = dx * dx + dy * dy
                        j = order[q]
                        mj[c] = j
                        mdx[c] = dx
                        mdy[c] = dy
                        md2[c] = d2
                        c += 1 if (d2 > 0.0) & (d2 <= lim2) & (j != i) else 0
                else:
                    for q in range(lo[r], hi[r]):
                        dx = minimum_image(xi - bx[q], box)
                        dy = minimum_image(yi - by[q], box)
                        d2 = dx * dx + dy * dy
                        j = order[q]
                        mj[c] = j
                        mdx[c] = dx
                        mdy[c] = dy
                        md2[c] = d2
                        c += 1 if (d2 > 0.0) & (d2 <= lim2) & (j != i) else 0
        else:
            # The candidates: the block's senders within a hair more than the
            # window (by the runs' shifts), in order; then the exact test.
            m = 0
            for r in range(nr):
                if brute:
                    for q in range(lo[r], hi[r]):
                        cand[m] = q
                        m += 1
                    continue
                xs = xi - shx[r]
                ys = yi - shy[r]
                for q in range(lo[r], hi[r]):
                    ex = xs - bx[q]
                    ey = ys - by[q]
                    cand[m] = q
                    m += 1 if ex * ex + ey * ey <= loose2 else 0
            for t in range(m):
                q = cand[t]
                xj = bx[q]
                yj = by[q]
                dx = minimum_image(xi - xj, box)
                dy = minimum_image(yi - yj, box)
                d2 = dx * dx + dy * dy
                if d2 > win2:
                    continue  # (no noise can bring it within reach)
                j = order[q]
                if j == i:
                    continue
                hs = _chain(hk, j)
                u1 = 1.0 - _uniform(_chain(hs, 1))  # (_gaussians(hs, 1), in two halves)
                rho = math.sqrt(-2.0 * math.log(u1))
                if math.sqrt(d2) - sigma_pos * rho * (1.0 + 1e-9) > slack:
                    continue  # out of range whatever the angle: neither delivered nor lost
                u2 = _uniform(_chain(hs, 2))
                xj = xj + sigma_pos * (rho * math.cos(_TWO_PI * u2))
                yj = yj + sigma_pos * (rho * math.sin(_TWO_PI * u2))
                dx = minimum_image(xi - xj, box)
                dy = minimum_image(yi - yj, box)
                d2 = dx * dx + dy * dy
                if not (d2 > 0.0 and d2 <= lim2):
                    continue  # out of range: neither delivered nor lost
                mj[c] = j
                mdx[c] = dx
                mdy[c] = dy
                md2[c] = d2
                c += 1
        if p_loss > 0.0:  # each in-range message lost with probability p_loss
            for e in range(c):
                lossu[e] = _uniform(_chain(_chain(hk, mj[e]), 0))
            kept = 0
            for e in range(c):
                mj[kept] = mj[e]
                mdx[kept] = mdx[e]
                mdy[kept] = mdy[e]
                md2[kept] = md2[e]
                kept += 0 if lossu[e] < p_loss else 1
            lost += c - kept
            c = kept
        delivered += c
        # 3. The kept messages: all, or the nearest K (by distance, then label) in
        # that order.
        keep = c
        if max_nb > 0 and c > max_nb:
            keep = max_nb
            _nearest(mj, md2, c, keep, rank)
        else:
            for e in range(c):
                rank[e] = e
        if inline:  # the layer and the sums at once, from the kept messages
            for rnd in range(1, hops):
                best_code[rnd] = far
            sa = 0.0
            ca = 0.0
            fx = 0.0
            fy = 0.0
            led = alpha[p]
            for t in range(0 if led else keep):  # (an alpha drone's are neither)
                e = rank[t]
                j = mj[e]
                d2 = md2[e]
                if d2 <= r2:
                    for rnd in range(1, hops):
                        best_code[rnd] = min(best_code[rnd], rcode[src, rnd - 1, j])
                if d2 <= ra2:
                    hu = ru[src, j]
                    hv = rv[src, j]
                    if sigma_heading > 0.0:
                        z3, _ = _gaussians(_chain(hk, j), 3)
                        hu, hv = turn(hu, hv, sigma_heading * z3)
                    w = weights[rcode[src, hops - 1, j]]
                    ca += w * hu
                    sa += w * hv
                d = math.sqrt(d2)
                if d <= r_att:
                    f = (r_rep - d) / d * (k_rep if d <= r_rep else k_att)
                    fx += f * mdx[e]
                    fy += f * mdy[e]
            for rnd in range(1, hops):
                rcode[dst, rnd, i] = 1 if led else min(far, best_code[rnd] + 1)
            out[SA, p] = sa
            out[CA, p] = ca
            out[FX, p] = fx
            out[FY, p] = fy
            continue
        if total + keep > nj.shape[0]:
            size = 2 * nj.shape[0] + keep
            nj = _grown_int(nj, size, total)
            ndx = _grown(ndx, size, total)
            ndy = _grown(ndy, size, total)
            nd2 = _grown(nd2, size, total)
            nu = _grown(nu, size, total)
            nv = _grown(nv, size, total)
        for t in range(keep):
            e = rank[t]
            j = mj[e]
            hu = ru[src, j]
            hv = rv[src, j]
            if sigma_heading > 0.0:
                z3, _ = _gaussians(_chain(hk, j), 3)
                hu, hv = turn(hu, hv, sigma_heading * z3)
            w = total + t
            nj[w] = j
            ndx[w] = mdx[e]
            ndy[w] = mdy[e]
            nd2[w] = md2[e]
            nu[w] = hu
            nv[w] = hv
        total += keep
        off[p + 1] = total
    # The layers: H - 1 relay rounds, round r from the senders' round r - 1 of
    # step k - delay (of this step when there is no delay: src == dst).
    for rnd in range(1, hops if not inline else 1):
        for p in range(n):
            i = ids[p]
            if alpha[p] or _is_gone(gone, p):
                rcode[dst, rnd, i] = 1 if alpha[p] else far
                continue
            best = far
            for e in range(off[p], off[p + 1]):
                if nd2[e] <= r2:
                    best = min(best, rcode[src, rnd - 1, nj[e]])
            rcode[dst, rnd, i] = min(far, best + 1)
    work = (order, cstart, cell, bx, by, cand, mj, mdx, mdy, md2, rank, lossu, lo, hi, shx, shy)
    return (off, nj, ndx, ndy, nd2, nu, nv), work, delivered, lost, n_alpha


@njit(cache=True, nogil=True)
def _range_limit(reach):
    """The largest ``d2`` with ``d2 <= reach ** 2`` or ``sqrt(d2) <= reach``: a message's range."""
    reach2 = reach * reach
    if not reach2 < math.inf:
        return reach2
    t = reach2
    while math.sqrt(np.nextafter(t, math.inf)) <= reach:
        t = np.nextafter(t, math.inf)
    while t > 0.0 and math.sqrt(t) > reach:
        t = np.nextafter(t, -math.inf)
    return max(reach2, t)


@njit(cache=True, nogil=True)
def radio_work(n):
    """The scratch space of :func:`radio_receive` for ``n`` drones."""
    return (np.empty(n, np.int64), np.empty(2, np.int64), np.empty(n, np.int64),
            np.empty(n), np.empty(n), np.empty(n, np.int64), np.empty(n, np.int64),
            np.empty(n), np.empty(n), np.empty(n), np.empty(n, np.int64), np.empty(n),
            np.empty(9, np.int64), np.empty(9, np.int64), np.empty(9), np.empty(9))  # fmt: skip


@njit(cache=True, nogil=True)
def _nearest(mj, md2, c, keep, rank):
    """The ``keep`` smallest of messages ``0 .. c - 1`` by ``(md2, mj)``, in that order.

    Writes their indices into ``rank[:keep]``. Labels are distinct, so the
    order is total and the result is the selection sort's. Few messages
    (the common case): each one's rank counted; many: a selection sort of
    the indices.
    """
    if c <= 32:
        for e in range(c):
            de = md2[e]
            je = mj[e]
            below = 0
            for f in range(c):
                df = md2[f]
                below += 1 if (df < de) | ((df == de) & (mj[f] < je)) else 0
            if below < keep:
                rank[below] = e
        return
    for e in range(c):
        rank[e] = e
    for t in range(keep):
        best = t
        for e in range(t + 1, c):
            a = rank[e]
            b = rank[best]
            if md2[a] < md2[b] or (md2[a] == md2[b] and mj[a] < mj[b]):
                best = e
        rank[t], rank[best] = rank[best], rank[t]


@njit(cache=True, nogil=True)
def _grown(a, size, keep):
    b = np.empty(size)
    b[:keep] = a[:keep]
    return b


@njit(cache=True, nogil=True)
def _grown_int(a, size, keep):
    b = np.empty(size, np.int64)
    b[:keep] = a[:keep]
    return b


@njit(cache=True, nogil=True)
def radio_sums(csr, alpha, gone, code, weights, ra2, forces, out):
    """Eq. 16-17 from each drone's kept messages: writes rows ``SA, CA, FX, FY`` of ``out``.

    ``code``: int64 (N,) by label, the layer each sender broadcast in its last
    round (its weight); ``forces`` as for :func:`_flight_sums`.
    """
    off, nj, ndx, ndy, nd2, nu, nv = csr
    r_rep, r_att, k_rep, k_att = forces
    n = off.shape[0] - 1
    for p in range(n):
        sa = 0.0
        ca = 0.0
        fx = 0.0
        fy = 0.0
        if not (alpha[p] or _is_gone(gone, p)):
            for e in range(off[p], off[p + 1]):
                d2 = nd2[e]
                if d2 <= ra2:
                    w = weights[code[nj[e]]]
                    ca += w * nu[e]
                    sa += w * nv[e]
                d = math.sqrt(d2)
                if d <= r_att:
                    f = (r_rep - d) / d * (k_rep if d <= r_rep else k_att)
                    fx += f * ndx[e]
                    fy += f * ndy[e]
        out[SA, p] = sa
        out[CA, p] = ca
        out[FX, p] = fx
        out[FY, p] = fy
