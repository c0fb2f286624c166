"""The radio stage of a flight: messages with loss, delay, a neighbour limit and sensing noise.

(docs/realworld.md section 5.) Every random decision of the radio is a
counter-based hash of (key, step, receiver, sender, stream) -> a uniform in
[0, 1) (splitmix64's finaliser, chained): it depends on no loop order, costs
no state, and flocknav.control.link_uniform is the same function in Python.
Streams: 0 the loss draw; 1, 2 the received position's Box-Muller pair; 3, 4
the received heading's.

:func:`flocknav.kernels.engine.run` calls :func:`radio_receive` (stage 4:
what each drone receives and keeps, and the layers from it) and
:func:`radio_sums` (the velocity terms from the kept messages).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flocknav.kernels.flocking import CA, FX, FY, SA, _is_gone
from flocknav.kernels.grid import block_runs, cell_index, grid_shape, minimum_image
from flocknav.kernels.stages import X, Y, turn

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
    by cell: labels ``order``, each label's place ``where`` (-1: none), sent
    positions ``bx, by``, cell starts ``cstart``), the senders of the
    current block of cells, and one receiver's candidates and messages.

    A receiver's candidates are the senders of the 3 x 3 block of cells
    around it, in the order of the cells (row by row) and, within a cell, of
    the labels. Receivers come sorted by the engine's cells (in the periodic
    box the same grid when there is no sensing noise), so a block's senders
    are copied once into one contiguous buffer, each at its image next to
    the block (the runs' periodic shifts), and each receiver of the block
    makes one branch-free pass over it: inside the box (no shift, no noise)
    that pass is the exact test; across a periodic edge, or with sensing
    noise, it keeps those within a hair more than the window, and only these
    go through the exact test (by the minimum image), the hash and the
    noise. Results do not depend on the first pass: it keeps every
    candidate the exact test can accept, in the same order. The loss hashes
    follow over the messages in range, then the nearest K
    (:func:`_nearest`).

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
    order, where, cstart, cell, bx, by, cbx, cby, cq, cand, mq, mj = work[:12]
    mdx, mdy, md2, rank, lossu, lo, hi, shx, shy = work[12:]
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
        where[j] = -1
        if sending[j]:
            c = cell[j]
            t = fill[c]
            order[t] = j
            where[j] = t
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
    nb = 0
    exact = False  # (whether the block's pass is the exact test)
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
        me = where[i]
        if brute:
            nb = cstart[1]  # (every sender, each at its minimum image below)
        else:
            cc = cell_index(xi, yi, mx, my, h, x0, y0)
            if cc != last:  # (receivers come sorted by cell: mostly the last one's block)
                nr = block_runs(cc, mx, my, box, cstart, lo, hi, shx, shy)
                nb = 0
                exact = not noisy_pos
                for r in range(nr):
                    ex = shx[r]
                    ey = shy[r]
                    if ex != 0.0 or ey != 0.0:
                        exact = False
                    for q in range(lo[r], hi[r]):
                        cbx[nb] = bx[q] + ex
                        cby[nb] = by[q] + ey
                        cq[nb] = q
                        nb += 1
                last = cc
        c = 0
        if exact:
            # The messages in range, in candidate order, in one branch-free pass
            # (every image its own: the minimum image's distance, exact).
            for t in range(nb):
                dx = xi - cbx[t]
                dy = yi - cby[t]
                d2 = dx * dx + dy * dy
                q = cq[t]
                mq[c] = q
                md2[c] = d2
                c += 1 if (d2 > 0.0) & (d2 <= lim2) & (q != me) else 0
        else:
            # The candidates: those within a hair more than the window (by the
            # shifted images), in order; then the exact test.
            m = 0
            if brute:
                for t in range(nb):
                    cand[t] = t
                m = nb
            else:
                for t in range(nb):
                    ex = xi - cbx[t]
                    ey = yi - cby[t]
                    cand[m] = cq[t]
                    m += 1 if ex * ex + ey * ey <= loose2 else 0
            if not noisy_pos:
                for t in range(m):
                    q = cand[t]
                    dx = minimum_image(xi - bx[q], box)
                    dy = minimum_image(yi - by[q], box)
                    d2 = dx * dx + dy * dy
                    mq[c] = q
                    md2[c] = d2
                    c += 1 if (d2 > 0.0) & (d2 <= lim2) & (q != me) else 0
            else:
                for t in range(m):
                    q = cand[t]
                    xj = bx[q]
                    yj = by[q]
                    dx = minimum_image(xi - xj, box)
                    dy = minimum_image(yi - yj, box)
                    d2 = dx * dx + dy * dy
                    if d2 > win2 or q == me:
                        continue  # (no noise can bring it within reach)
                    hs = _chain(hk, order[q])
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
                    mq[c] = q
                    mdx[c] = dx
                    mdy[c] = dy
                    md2[c] = d2
                    c += 1
        for e in range(c):
            mj[e] = order[mq[e]]
        if p_loss > 0.0:  # each in-range message lost with probability p_loss
            for e in range(c):
                lossu[e] = _uniform(_chain(_chain(hk, mj[e]), 0))
            kept = 0
            for e in range(c):
                mq[kept] = mq[e]
                mj[kept] = mj[e]
                md2[kept] = md2[e]
                if noisy_pos:
                    mdx[kept] = mdx[e]
                    mdy[kept] = mdy[e]
                kept += 0 if lossu[e] < p_loss else 1
            lost += c - kept
            c = kept
        delivered += c
        # 3. The kept messages: all, or the nearest K (by distance, then label).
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
                    if noisy_pos:
                        dx = mdx[e]
                        dy = mdy[e]
                    else:  # (in range: the minimum image is the pass's own difference)
                        q = mq[e]
                        dx = minimum_image(xi - bx[q], box)
                        dy = minimum_image(yi - by[q], box)
                    f = (r_rep - d) / d * (k_rep if d <= r_rep else k_att)
                    fx += f * dx
                    fy += f * dy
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
            if noisy_pos:
                dx = mdx[e]
                dy = mdy[e]
            else:
                q = mq[e]
                dx = minimum_image(xi - bx[q], box)
                dy = minimum_image(yi - by[q], box)
            w = total + t
            nj[w] = j
            ndx[w] = dx
            ndy[w] = dy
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
    work = (order, where, cstart, cell, bx, by, cbx, cby, cq, cand, mq, mj,
            mdx, mdy, md2, rank, lossu, lo, hi, shx, shy)  # fmt: skip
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
    return (np.empty(n, np.int64), np.empty(n, np.int64), np.empty(2, np.int64),
            np.empty(n, np.int64), np.empty(n), np.empty(n), np.empty(n), np.empty(n),
            np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, np.int64),
            np.empty(n, np.int64), np.empty(n), np.empty(n), np.empty(n),
            np.empty(n, np.int64), np.empty(n), np.empty(9, np.int64),
            np.empty(9, np.int64), np.empty(9), np.empty(9))  # fmt: skip


@njit(cache=True, nogil=True)
def _nearest(mj, md2, c, keep, rank):
    """The ``keep`` smallest of messages ``0 .. c - 1`` by ``(md2, mj)``, in that order.

    Writes their indices into ``rank[:keep]`` (``keep < c``; ``rank[keep]``
    gets the rest). Each message's rank is counted, by distance alone and
    branch-free (branch mispredictions, not comparisons, are what a
    selection of 7 of about 15 costs); when two distances are equal (the
    ranks then do not add up to 0 + 1 + ... + (c - 1)) they are counted
    again with the labels as tie-break. Many messages and few kept (c > 64
    and c > 8 keep: a dense clump): a selection sort of the indices instead,
    O(keep c) rather than O(c^2). Labels are distinct, so the order is total
    and the result is the full sort's first ``keep``.
    """
    if c > 64 and c > 8 * keep:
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
        return
    total = 0
    for e in range(c):
        de = md2[e]
        below = 0
        for f in range(c):
            below += 1 if md2[f] < de else 0
        total += below
        rank[min(below, keep)] = e
    if total == c * (c - 1) // 2:
        return
    for e in range(c):
        de = md2[e]
        je = mj[e]
        below = 0
        for f in range(c):
            df = md2[f]
            below += 1 if (df < de) | ((df == de) & (mj[f] < je)) else 0
        rank[min(below, keep)] = e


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
