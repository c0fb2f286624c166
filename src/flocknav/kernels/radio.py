"""The radio stage of a flight: messages with loss, delay, a neighbour limit and sensing noise.

(docs/realworld.md section 5.) Every random decision of the radio is a
counter-based hash of (key, step, receiver, sender, stream) -> a uniform in
[0, 1) (splitmix64's finaliser, chained): it depends on no loop order, costs
no state, and flocknav.control.link_uniform is the same function in Python.
Streams: 0 the loss draw; 1, 2 the received position's Box-Muller pair; 3, 4
the received heading's.

:func:`flocknav.kernels.engine.run` calls :func:`radio_receive` (stage 4:
what each drone receives and keeps, the layers and the velocity terms from
it; :func:`radio_sums` those from the kept messages without a delay) and
:func:`pair_stats` (stage 5: the physical pair statistics, collisions and
the closest pair, on the true positions).
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core.extending import intrinsic
from numba.cpython.unsafe.numbers import trailing_zeros

from flocknav.kernels.flocking import (
    CA,
    FX,
    FY,
    SA,
    _closest,
    _is_gone,
    _pair_stats,
    all_sums,
)
from flocknav.kernels.grid import block_runs, cell_index, grid_shape, minimum_image, wrap_cell
from flocknav.kernels.stages import PAD, X, Y, _copy8, band_size, splat8, turn

# The receiver loop calls no function that takes an array unless it is inlined
# (numba's IR inlining, inline="always"): each array passed to a compiled call
# costs two atomic reference-count updates, and at one call a receiver these
# were a tenth of the radio's time.
_block_runs = njit(nogil=True, inline="always")(block_runs.py_func)  # (grid.block_runs)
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
    ``cstart``), the senders of the current block of cells, one receiver's
    candidates and messages, and the senders' weighted headings.

    A receiver's candidates are the senders of the 3 x 3 block of cells
    around it, in the order of the cells (row by row) and, within a cell, of
    the labels. Receivers come sorted by the engine's cells (in the periodic
    box the same grid when there is no sensing noise), so a block's senders
    are copied once into one contiguous buffer with their labels, padded
    with far-away entries to whole vectors of 8. Without sensing noise each
    receiver then makes one pass over the block that vectorises, 64
    candidates at a time: each candidate's differences by the minimum image
    (the exact ones: no candidate is shifted; in a block without a periodic
    shift, of 6 cells a side or more, the plain differences, which are
    those), the exact range test and, with loss, every candidate's loss
    draw, into bits of the messages in range and of those that arrive; only
    the arrived are then visited, in order. In brute force, or with sensing
    noise (:func:`_in_range`; the block's senders then at their images next
    to it, the runs' periodic shifts), a first pass keeps the candidates
    within a hair more than the window, and only these go through the exact
    test (by the minimum image) and the noise; then the loss draws
    (:func:`_keep_arrived`). Results do not depend on the first pass: it
    keeps every candidate the exact test can accept, in the same order, and
    a loss draw of a message out of range decides nothing. Then the nearest
    K (:func:`_nearest`).

    ``flight``: ``(weights, ra2, forces, out)`` as for :func:`radio_sums`:
    every way below writes each receiver's rows ``SA, CA, FX, FY`` of
    ``out``. With a delay (``src != dst``) the senders' codes are all known
    already: each receiver's layer and its sums (:func:`radio_sums`', term
    for term) are then taken from its kept messages at once, and ``csr`` is
    left as it is; without one, ``csr`` gets the kept messages, the layers
    come after all are received, and then :func:`radio_sums` takes the sums
    from ``csr``. When every message is kept (no nearest K), without sensing
    noise and with H = 2, no message is listed at all: :func:`_receive_all`
    takes the layers and the sums in each receiver's vectorised pass (the
    same terms in another order), and ``off[0] = -1`` marks ``csr`` empty.

    Returns ``(csr, work, delivered, lost, n_alpha)`` and writes ``layer``
    codes into ``rcode[dst]`` by label.
    """
    rx, ry, ru, rv, rok, rcode = ring
    p_loss, sigma_pos, sigma_heading, max_nb, reach, radius, key, far = radio
    off, nj, ndx, ndy, nd2, nu, nv = csr
    order, cstart, cell, bx, by, cbx, cby, cq, cand, cj, mj = work[:11]
    mdx, mdy, md2, rank, lo, hi, shx, shy, mt, wu, wv = work[11:22]
    cd2, cwu, cwv, ccode = work[22:26]
    n = s.shape[1]
    px = s[X]
    py = s[Y]
    pu = s[2]
    pv = s[3]
    hops = rcode.shape[1]
    weights, ra2, forces, out = flight
    r_rep, r_att, k_rep, k_att = forces
    inline = src != dst
    # Step k's broadcasts (a failed drone sends nothing).
    masked = gone.shape[0] > 0  # (tested inline: no call with an array in the loops)
    n_alpha = 0
    for p in range(n):
        i = ids[p]
        rx[dst, i] = px[p]
        ry[dst, i] = py[p]
        ru[dst, i] = pu[p]
        rv[dst, i] = pv[p]
        rok[dst, i] = not (masked and gone[p])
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
    turned = sigma_heading > 0.0
    # A message is lost when its loss draw u = (h >> 11) 2^-53 is below p_loss: when the
    # integer h >> 11 (< 2^53) is below p_loss 2^53 (exact), i.e. below its ceiling.
    lossy = p_loss > 0.0
    lose = _loss_bound(p_loss)
    final = rcode[src, hops - 1]  # (the senders' weights: their last round's layer)
    work = (order, cstart, cell, bx, by, cbx, cby, cq, cand, cj, mj,
            mdx, mdy, md2, rank, lo, hi, shx, shy, mt, wu, wv, cd2, cwu, cwv, ccode)  # fmt: skip
    exact = not (brute or noisy_pos)  # (whether the block's pass is the exact test)
    # Every message kept, no sensing noise, H = 2: no lists (_receive_all). Without a delay
    # the senders' layers are this step's: a pass of layers first, the sums after them all.
    unlisted = exact and not turned and max_nb == 0 and hops == 2
    grid_in = (mx, my, h, x0, y0, box, cstart, order, bx, by)
    scratch = (lo, hi, shx, shy, cbx, cby, cj, cwu, cwv, ccode)
    tests = (k, key, lim2, r2, ra2, lose, far, forces)
    heads = (weights, final, ru[src], rv[src], wu, wv)
    if unlisted:
        rows = (rcode[src, 0], rcode[dst, 1])
        if lossy:  # (as a literal: the flight without loss compiles without its draws)
            delivered, lost = _unlisted(px, py, ids, alpha, gone, masked, rows, grid_in,
                                        scratch, tests, heads, out, inline, True)  # fmt: skip
        else:
            delivered, lost = _unlisted(px, py, ids, alpha, gone, masked, rows, grid_in,
                                        scratch, tests, heads, out, inline, False)  # fmt: skip
        off[0] = -1  # (no lists this step: csr holds no messages)
        return csr, work, delivered, lost, n_alpha
    if inline and not turned:
        _weigh(heads)
    total = 0
    last = -1
    nb = 0
    nb8 = 0
    one = np.uint64(1)
    wrap = box
    hstep = _chain(key, k)
    for p in range(n):
        if masked and gone[p]:  # a failed drone receives nothing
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
        hk = _chain(hstep, i)
        if brute:
            nb = cstart[1]  # (every sender, each at its minimum image below)
        else:
            cc = cell_index(xi, yi, mx, my, h, x0, y0)
            if cc != last:  # (receivers come sorted by cell: mostly the last one's block)
                nr = _block_runs(cc, mx, my, box, cstart, lo, hi, shx, shy)
                ub = np.uint64(0)  # (unsigned indices: no negative-index checks)
                for r in range(nr):
                    # Without sensing noise, the senders' own positions (the pass takes
                    # minimum images); with it, their images next to the block.
                    ex = shx[r] if noisy_pos else 0.0
                    ey = shy[r] if noisy_pos else 0.0
                    q = np.uint64(lo[r])
                    end = np.uint64(hi[r])
                    while q < end:
                        cbx[ub] = bx[q] + ex
                        cby[ub] = by[q] + ey
                        cq[ub] = q
                        cj[ub] = order[q]
                        ub += one
                        q += one
                nb = np.int64(ub)
                nb8 = (nb + 7) // 8 * 8  # (whole vectors: far-away pads after the block)
                for t in range(nb, nb8):
                    cbx[t] = math.inf
                    cby[t] = math.inf
                    cj[t] = -1
                last = cc
                wrap = _block_wrap(nr, shx, shy, mx, my, box)
        # The messages in range, in candidate order: labels mj, squared distances
        # md2, and where their differences (receiver minus sender, the minimum
        # image) are: (mdx[mt[e]], mdy[mt[e]]) (the pass: by candidate; else by
        # message).
        if exact:  # (no sensing noise: each candidate's minimum image is exact)
            uc = np.uint64(0)
            heard = 0
            for base in range(0, nb8, 64):
                # 64 candidates at a time, in a loop that vectorises: each one's
                # differences and whether it is in range and, with loss, whether it
                # arrives (its loss draw), as bits; then those kept, in order.
                u0 = np.uint64(base)
                kept = np.uint64(0)
                for e in range(min(nb8 - base, 64)):
                    t = u0 + np.uint64(e)
                    dx = minimum_image(xi - cbx[t], wrap)
                    dy = minimum_image(yi - cby[t], wrap)
                    d2 = dx * dx + dy * dy
                    mdx[t] = dx
                    mdy[t] = dy
                    cd2[t] = d2
                    j = cj[t]
                    hit = (d2 > 0.0) & (d2 <= lim2) & (j != i)
                    heard += 1 if hit else 0
                    if lossy:
                        hit = hit & (_chain(_chain(hk, j), 0) >> _S11 >= lose)
                    kept |= (one << np.uint64(e)) if hit else np.uint64(0)
                while kept != 0:
                    t = u0 + np.uint64(trailing_zeros(kept))
                    kept &= kept - one
                    mt[uc] = t
                    mj[uc] = cj[t]
                    md2[uc] = cd2[t]
                    uc += one
            c = np.int64(uc)
            lost += heard - c
        else:
            c = _in_range(xi, yi, i, nb, brute, noisy_pos, cbx, cby, cq, cand, order, bx, by,
                          box, loose2, lim2, win2, hk, sigma_pos, slack,
                          mt, mj, md2, mdx, mdy)  # fmt: skip
            if lossy:  # each in-range message lost with probability p_loss
                c0 = c
                c = _keep_arrived(hk, lose, c, mt, mj, md2)
                lost += c0 - c
        delivered += c
        # 3. The kept messages: all, or the nearest K (by distance, then label).
        keep = c
        if max_nb > 0 and c > max_nb:
            keep = max_nb
            _nearest(mj, md2, c, keep, rank, cand, cd2)
        else:
            for e in range(c):
                rank[e] = e
        if inline:  # the layer and the sums at once, from the kept messages
            led = alpha[p]
            for rnd in range(1, hops):  # (unsigned indices: no negative-index checks)
                best = far
                codes = rcode[src, rnd - 1]
                for t in range(0 if led else keep):
                    e = np.uint64(rank[t])
                    if md2[e] <= r2:
                        best = min(best, codes[np.uint64(mj[e])])
                rcode[dst, rnd, i] = 1 if led else min(far, best + 1)
            sa = 0.0
            ca = 0.0
            fx = 0.0
            fy = 0.0
            for t in range(0 if led else keep):  # (an alpha drone's are neither)
                e = np.uint64(rank[t])
                j = np.uint64(mj[e])
                d2 = md2[e]
                if d2 <= ra2:
                    if turned:
                        hu = ru[src, j]
                        hv = rv[src, j]
                        z3, _ = _gaussians(_chain(hk, j), 3)
                        hu, hv = turn(hu, hv, sigma_heading * z3)
                        w = weights[final[j]]
                        ca += w * hu
                        sa += w * hv
                    else:  # (the same products, taken once a step)
                        ca += wu[j]
                        sa += wv[j]
                d = math.sqrt(d2)
                if d <= r_att:
                    f = (r_rep - d) / d * (k_rep if d <= r_rep else k_att)
                    q = np.uint64(mt[e])
                    fx += f * mdx[q]
                    fy += f * mdy[q]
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
            if turned:
                z3, _ = _gaussians(_chain(hk, j), 3)
                hu, hv = turn(hu, hv, sigma_heading * z3)
            q = mt[e]
            w = total + t
            nj[w] = j
            ndx[w] = mdx[q]
            ndy[w] = mdy[q]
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
    csr = (off, nj, ndx, ndy, nd2, nu, nv)
    if not inline:  # the sums from the kept messages, now that every sender's layer is known
        radio_sums(csr, alpha, gone, final, weights, ra2, forces, out)
    return csr, work, delivered, lost, n_alpha


@njit(cache=True, nogil=True)
def _weigh(heads):
    """Each sender's weighted heading, as eq. 16 weighs it: ``wu, wv`` from the
    headings ``u, v`` and the weights of the senders' final codes."""
    weights, final, u, v, wu, wv = heads
    for j in range(u.shape[0]):
        w = weights[final[j]]
        wu[j] = w * u[j]
        wv[j] = w * v[j]


@njit(cache=True, nogil=True)
def _unlisted(px, py, ids, alpha, gone, masked, rows, grid_in, scratch, tests, heads, out,
              inline, lossy):  # fmt: skip
    """Stage 4 when every message is kept, without lists (:func:`_receive_all`): without a
    delay (``inline`` false) a pass of layers, then the senders' weighted headings and a
    pass of sums; with one the headings, then one pass of both. ``rows``: the senders'
    round-0 codes and the receivers' layers; ``lossy`` is passed as a literal, so that
    the flight without loss compiles without its draws. Returns ``(delivered, lost)``."""
    codes, layer = rows
    wu, wv = heads[4], heads[5]
    if not inline:
        _receive_all(px, py, ids, alpha, gone, masked, codes, layer, grid_in, scratch,
                     tests, wu, wv, out, False, True, lossy)  # fmt: skip
    _weigh(heads)
    return _receive_all(px, py, ids, alpha, gone, masked, codes, layer, grid_in, scratch,
                        tests, wu, wv, out, True, inline, lossy)  # fmt: skip


@njit(cache=True, nogil=True, inline="always")
def _block_wrap(nr, shx, shy, mx, my, box):
    """The box to take a block's differences in by the minimum image: 0 (the plain
    differences) when none of its ``nr`` runs is shifted across a periodic edge and the grid
    has 6 cells a side or more (no difference is then beyond half the box), else ``box``."""
    if mx < 6 or my < 6:
        return box
    for r in range(nr):
        if shx[r] != 0.0 or shy[r] != 0.0:
            return box
    return 0.0


@njit(cache=True, nogil=True, fastmath={"reassoc"}, error_model="numpy")
def _receive_all(px, py, ids, alpha, gone, masked, codes, layer, grid_in, scratch, tests, wu,
                 wv, out, sums, layers, lossy):  # fmt: skip
    """:func:`radio_receive` of every receiver when it keeps every message (no nearest
    K), without sensing noise and with the WVEM layers (H = 2): no list of messages.

    Each receiver makes one pass over its block that vectorises (as the ideal
    flight's :func:`~flocknav.kernels.flocking._flight_sums`): every
    candidate's differences (by the minimum image; the plain ones in a block
    without a periodic shift), the exact range test, the loss draw, and then,
    under the mask of the messages that arrive, with ``layers`` its layer
    (beta when one is an alpha message from within r: ``codes``, the senders'
    round-0 codes, into ``layer`` by label) and the counts, with ``sums`` the
    sums of eq. 16-17 (rows ``SA, CA, FX, FY`` of ``out``, from the senders'
    weighted headings ``wu, wv``). Without a delay the sums need every
    sender's layer of this step: a pass of layers, then one of sums. The
    tests and counts are those of the lists; the sums are the same terms,
    summed in another order (``reassoc``, as the ideal flight's).
    ``grid_in``: the senders' grid; ``scratch``: ``(lo, hi, shx, shy)`` for
    the block's runs and ``(cbx, cby, cj, cwu, cwv, ccode)`` the block, its
    weighted headings and codes copied with it; ``tests``: ``(k, key, lim2,
    r2, ra2, lose, far, forces)``; ``lossy``: whether to draw losses (a literal).
    Returns ``(delivered, lost)``. A pass of layers alone (``sums`` false) skips
    the receivers without an alpha sender in their block (their layer is far:
    the only round-0 codes are 1 and far), so its counts are not the step's.
    """
    mx, my, h, x0, y0, box, cstart, order, bx, by = grid_in
    lo, hi, shx, shy, cbx, cby, cj, cwu, cwv, ccode = scratch
    k, key, lim2, r2, ra2, lose, far, forces = tests
    r_rep, r_att, k_rep, k_att = forces
    n = px.shape[0]
    one = np.uint64(1)
    delivered = 0
    lost = 0
    last = -1
    lead = far
    nb8 = 0
    wrap = box
    hstep = _chain(key, k)
    for p in range(n):
        if masked and gone[p]:  # a failed drone receives nothing
            if layers:
                layer[ids[p]] = 1 if alpha[p] else far
            if sums:
                out[SA, p] = 0.0
                out[CA, p] = 0.0
                out[FX, p] = 0.0
                out[FY, p] = 0.0
            continue
        i = ids[p]
        xi = px[p]
        yi = py[p]
        hk = _chain(hstep, i)
        cc = cell_index(xi, yi, mx, my, h, x0, y0)
        if cc != last:  # (radio_receive's block copy, with the senders' headings and codes)
            nr = _block_runs(cc, mx, my, box, cstart, lo, hi, shx, shy)
            ub = np.uint64(0)
            lead = far  # (the block's smallest code: 1 when an alpha drone sends in it)
            for r in range(nr):
                q = np.uint64(lo[r])
                end = np.uint64(hi[r])
                while q < end:
                    j = order[q]
                    cbx[ub] = bx[q]
                    cby[ub] = by[q]
                    cj[ub] = j
                    cwu[ub] = wu[j]
                    cwv[ub] = wv[j]
                    ccode[ub] = codes[j]
                    lead = min(lead, codes[j])
                    ub += one
                    q += one
            nb = np.int64(ub)
            nb8 = (nb + 7) // 8 * 8  # (whole vectors: far-away pads after the block)
            for t in range(nb, nb8):
                cbx[t] = math.inf
                cby[t] = math.inf
                cj[t] = -1
                cwu[t] = 0.0
                cwv[t] = 0.0
                ccode[t] = far
            last = cc
            wrap = _block_wrap(nr, shx, shy, mx, my, box)
        if not sums and lead == far:  # no alpha message in the block: the layer is far
            layer[i] = 1 if alpha[p] else far
            continue
        heard = 0
        got = 0
        best = far
        sa = 0.0
        ca = 0.0
        fx = 0.0
        fy = 0.0
        for e in range(nb8):
            t = np.uint64(e)
            dx = minimum_image(xi - cbx[t], wrap)
            dy = minimum_image(yi - cby[t], wrap)
            d2 = dx * dx + dy * dy
            j = cj[t]
            hit = (d2 > 0.0) & (d2 <= lim2) & (j != i)
            heard += 1 if hit else 0
            if lossy:
                hit = hit & (_chain(_chain(hk, j), 0) >> _S11 >= lose)
            got += 1 if hit else 0
            best = min(best, ccode[t] if hit & (d2 <= r2) else far)
            aligned = hit & (d2 <= ra2)
            ca += cwu[t] if aligned else 0.0
            sa += cwv[t] if aligned else 0.0
            d = math.sqrt(d2)
            inside = hit & (d <= r_att)
            w = (r_rep - d) / d * (k_rep if d <= r_rep else k_att)
            fx += w * dx if inside else 0.0  # (the select after the product: pads are at inf)
            fy += w * dy if inside else 0.0
        delivered += got
        lost += heard - got
        led = alpha[p]
        if layers:
            layer[i] = 1 if led else min(far, best + 1)
        if sums:
            out[SA, p] = 0.0 if led else sa  # (an alpha drone's are neither)
            out[CA, p] = 0.0 if led else ca
            out[FX, p] = 0.0 if led else fx
            out[FY, p] = 0.0 if led else fy
    return delivered, lost


@njit(cache=True, nogil=True, inline="always")
def _in_range(xi, yi, i, nb, brute, noisy_pos, cbx, cby, cq, cand, order, bx, by, box,
              loose2, lim2, win2, hk, sigma_pos, slack, mt, mj, md2, mdx, mdy):  # fmt: skip
    """Receiver ``i``'s messages in range (:func:`radio_receive`), in candidate order, in
    brute force (every sender) or with sensing noise.

    Message ``e`` gets its label ``mj[e]``, squared distance ``md2[e]`` and
    differences ``mdx[e], mdy[e]`` (receiver minus sender, the minimum image;
    with sensing noise from the received position), and ``mt[e] = e``;
    returns how many. The candidates within a hair more than the window (by
    the block's shifted images ``cbx, cby``; ``cq``: their places among the
    senders ``bx, by, order``) go through the exact test by the minimum image.
    """
    c = 0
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
            j = order[q]
            mt[c] = c
            mj[c] = j
            md2[c] = d2
            mdx[c] = dx
            mdy[c] = dy
            c += 1 if (d2 > 0.0) & (d2 <= lim2) & (j != i) else 0
        return c
    for t in range(m):
        q = cand[t]
        xj = bx[q]
        yj = by[q]
        dx = minimum_image(xi - xj, box)
        dy = minimum_image(yi - yj, box)
        d2 = dx * dx + dy * dy
        j = order[q]
        if d2 > win2 or j == i:
            continue  # (no noise can bring it within reach)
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
        mt[c] = c
        mj[c] = j
        md2[c] = d2
        mdx[c] = dx
        mdy[c] = dy
        c += 1
    return c


@njit(cache=True, nogil=True, inline="always")
def _keep_arrived(hk, lose, c, mt, mj, md2):
    """Drop the lost of messages ``0 .. c - 1``, keeping their order; returns how many arrived.

    A message is lost when its loss draw (:func:`link_uniform`'s stream 0 of
    its sender ``mj``, from the receiver's hash ``hk``) is below p_loss: when
    its top 53 bits are below ``lose`` (the ceiling of p_loss 2^53).
    """
    kept = 0
    for e in range(c):
        mt[kept] = mt[e]
        mj[kept] = mj[e]
        md2[kept] = md2[e]
        kept += 1 if _chain(_chain(hk, mj[e]), 0) >> _S11 >= lose else 0
    return kept


@njit(cache=True, nogil=True)
def _loss_bound(p_loss):
    """The integer form of the loss test: ``_uniform(h) < p_loss`` exactly when
    ``h >> 11 < _loss_bound(p_loss)`` (``0 <= p_loss <= 1``).

    The draw is ``m 2^-53`` with the integer ``m = h >> 11 < 2^53``, and
    ``p_loss 2^53`` is exact (a power-of-two scaling), so ``m 2^-53 < p_loss``
    exactly when ``m < p_loss 2^53``: when ``m`` is below that number's ceiling.
    """
    return np.uint64(math.ceil(math.ldexp(min(max(p_loss, 0.0), 1.0), 53)))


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
    return (np.empty(n, np.int64), np.empty(2, np.int64),
            np.empty(n, np.int64), np.empty(n), np.empty(n), np.empty(n + 8), np.empty(n + 8),
            np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n + 8, np.int64),
            np.empty(n, np.int64), np.empty(n + 8), np.empty(n + 8), np.empty(n),
            np.empty(n, np.int64), np.empty(9, np.int64),
            np.empty(9, np.int64), np.empty(9), np.empty(9), np.empty(n, np.int64),
            np.empty(n), np.empty(n), np.empty(n + 8),
            np.empty(n + 8), np.empty(n + 8), np.empty(n + 8, np.int64))  # fmt: skip


@intrinsic
def _below8(typingctx, a, q, x, lanes):
    """How many of ``a[q:q + 8]`` are below ``x``, of the lanes set in ``lanes`` (bit ``l``:
    ``a[q + l]``): one vector compare and a popcount.

    Unchecked: ``a`` (float64, one-dimensional, contiguous; refused otherwise)
    must hold the 8 entries, whichever lanes count. (A count by a loop over
    ``a`` vectorises too, but into a sum of lanes and a scalar remainder.)
    """
    if not (isinstance(a, types.Array) and a.ndim == 1 and a.layout == "C"
            and a.dtype == types.float64 and isinstance(q, types.Integer)
            and isinstance(lanes, types.Integer)):  # fmt: skip
        return None

    def codegen(context, builder, signature, args):
        v8 = ir.VectorType(ir.DoubleType(), 8)
        arr = context.make_array(signature.args[0])(context, builder, args[0])
        v = builder.load(builder.bitcast(builder.gep(arr.data, [args[1]]), v8.as_pointer()),
                         align=8)  # fmt: skip
        bits = builder.bitcast(builder.fcmp_ordered("<", v, splat8(builder, args[2])),
                               ir.IntType(8))  # fmt: skip
        bits = builder.and_(bits, builder.trunc(args[3], ir.IntType(8)))
        return builder.zext(builder.ctpop(bits), ir.IntType(64))

    return types.int64(a, q, types.float64, lanes), codegen


@njit(cache=True, nogil=True, inline="always")
def _nearest(mj, md2, c, keep, rank, sel, sd2):
    """The ``keep`` smallest of messages ``0 .. c - 1`` by ``(md2, mj)``, in that order.

    Writes their indices into ``rank[:keep]`` (``keep < c``; ``rank[keep]``
    gets the rest); ``sel`` (int64, ``c`` entries) and ``sd2`` (float64, ``c
    + 8``) are scratch space. Each message's rank is counted, by
    distance alone and branch-free; when two distances are equal (the ranks
    then do not add up to 0 + 1 + ... + (c - 1)) they are counted again with
    the labels as tie-break. Labels are distinct, so the order is total and
    the result is the full sort's first ``keep``.

    Of more than 24 messages (and ``keep <= 16``) only those within the
    ``keep``-th smallest distance of the first 16 are ranked, a bound of the
    ``keep``-th of all (about ``keep c / 16`` of the ``c``), copied into
    ``sel, sd2`` and counted 8 at a time (:func:`_below8`): 1.7x faster at
    30 messages, 2.3x at 48, 4x at 90 (2026-12-24, AMD EPYC). Fewer are
    counted one at a time, against all (a loop that vectorises: as fast at
    20, 2x faster at 9). Many messages and many kept (c > 64 and c > 8
    keep): a selection sort, O(keep c).
    """
    if c > 24 and keep <= 16:
        bound = 0.0  # the keep-th smallest distance of messages 0 .. 15
        for e in range(16):
            de = md2[e]
            below = _below8(md2, 0, de, 255) + _below8(md2, 8, de, 255)
            bound = max(bound, de) if below < keep else bound
        m = 0
        for e in range(c):
            sel[m] = e
            sd2[m] = md2[e]
            m += 1 if md2[e] <= bound else 0
        # Their ranks, 8 at a time: the whole vectors of sd2, then the lanes of the last one.
        # (Written out here and below: a shared inlined function, called with md2 there
        # and sd2 here, made numba count the arrays' references at each call, 70 ns.)
        full = m // 8 * 8
        tail = (1 << (m - full)) - 1
        total = 0
        for e in range(m):
            de = sd2[e]
            below = _below8(sd2, full, de, tail)
            for b in range(0, full, 8):
                below += _below8(sd2, b, de, 255)
            total += below
            rank[min(below, keep)] = sel[e]
        if total == m * (m - 1) // 2:
            return
        for e in range(m):
            de = sd2[e]
            je = mj[sel[e]]
            below = 0
            for f in range(m):
                df = sd2[f]
                below += 1 if (df < de) | ((df == de) & (mj[sel[f]] < je)) else 0
            rank[min(below, keep)] = sel[e]
        return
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


@njit(cache=True, nogil=True)
def pair_stats(s, box, grid, start, brute, reach2, s2, best2, out, band):
    """The pair statistics of a flight with radio (physical: true positions of step k).

    Rows ``CLOSE, ZERO`` of ``out`` and the returned ``best2``, exactly
    those of :func:`~flocknav.kernels.flocking.all_sums` with ``stats_only``
    (same candidates, same images, same arithmetic; counts and minima do not
    depend on the order). The band holds positions alone (copied as
    :func:`~flocknav.kernels.stages.fill_band` copies, 8 at a time; sharing
    that function cost the ideal flight 2 %), and the counting loop
    (:func:`~flocknav.kernels.flocking._pair_stats`) vectorises: its sums are
    of 0 and 1, exact in any order. ``band``: ``(bx, by, col)`` scratch space
    (grown as needed); returns ``(best2, band)``.
    """
    if brute:  # (a periodic box too small for cells: every drone at its minimum image)
        none = np.empty(0)
        return all_sums(s, none, none, box, grid, start, brute, 0.0, (0.0, 0.0, 0.0, 0.0),
                        reach2, s2, best2, out, True), band  # fmt: skip
    n = s.shape[1]
    x = s[X]
    y = s[Y]
    mx, my = grid[0], grid[1]
    bx, by, col = band
    if bx.shape[0] < band_size(n):  # (as all_sums': 3 rows of cells and their images)
        bx = np.empty(band_size(n))
        by = np.empty(band_size(n))
    if col.shape[0] < mx + 3:
        col = np.empty(mx + 3, np.int64)
    rows = np.empty(3, np.int64)
    shift = np.empty(3)
    one = np.uint64(1)
    eight = np.uint64(8)
    un = np.uint64(n)
    for cy in range(my):
        if start[cy * mx] == start[(cy + 1) * mx]:
            continue
        # The band of rows cy - 1 .. cy + 1 by column (stages.fill_band's, positions only).
        nrow = 0
        for dcy in range(-1, 2):
            ry, oy = wrap_cell(cy + dcy, my, box)
            if ry < 0:
                continue
            rows[nrow] = ry * mx
            shift[nrow] = oy
            nrow += 1
        # (As stages.fill_band: unsigned indices, and runs of up to 8 copied 8 at a time.)
        ub = np.uint64(0)
        for e in range(mx + 2):
            col[e] = ub
            cx, ox = wrap_cell(e - 1, mx, box)
            if cx < 0:
                continue
            for r in range(nrow):
                c = rows[r] + cx
                oy = shift[r]
                q0 = np.uint64(start[c])
                m = np.uint64(start[c + 1]) - q0
                if m <= eight and q0 + eight <= un:
                    _copy8(bx, ub, x, q0, ox)
                    _copy8(by, ub, y, q0, oy)
                    ub += m
                    continue
                j = np.uint64(0)
                while j < m:
                    bx[ub + j] = x[q0 + j] + ox
                    by[ub + j] = y[q0 + j] + oy
                    j += one
                ub += m
        nb = np.int64(ub)
        col[mx + 2] = nb
        for t in range(nb, nb + PAD):
            bx[t] = np.inf
            by[t] = np.inf
        for cx in range(mx):
            t0 = col[cx]
            t8 = t0 + (col[cx + 3] - t0 + 7) // 8 * 8  # the extra entries are never in reach
            for p in range(start[cy * mx + cx], start[cy * mx + cx + 1]):
                closer = _pair_stats(bx, by, t0, t8, x[p], y[p], reach2, s2, best2, out, p)
                if closer > 0.0:
                    best2 = min(best2, _closest(bx, by, t0, t8, x[p], y[p], reach2))
    return best2, (bx, by, col)


@njit(cache=True, nogil=True)
def stats_band(n):
    """The scratch space of :func:`pair_stats` for ``n`` drones."""
    return np.empty(band_size(n)), np.empty(band_size(n)), np.empty(4, np.int64)
