"""A flight's pair pass and follower velocities against plain numpy (docs/model.md section 5.2).

:func:`flocknav.kernels.flocking.all_sums` (every pair term of eq. 16-17 and
the pair statistics, band by band) is checked against an O(N^2) numpy
oracle: the sums to rounding (the kernel sums in another order), the counts
exactly. :func:`flocknav.kernels.engine.follower_velocities` (eq. 16-19 for
all followers in one vectorised loop) is checked bit for bit against the
velocity stage's scalar arithmetic, written out here in plain Python floats.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flocknav.kernels import engine, flocking, stages
from flocknav.kernels.grid import grid_shape, is_small_box
from flocknav.kernels.stages import NROW, TH, U, V, X, Y, resort
from flocknav.navigation import FlockingParams, Scenario, run_flight
from flocknav.scenarios import ConstantHeading
from tests import oracle

R_REP, R_ATT, R_ALIGN = 0.7, 1.0, 1.0
FORCES = (R_REP, R_ATT, 0.8 / R_REP, 0.016 / (R_ATT - R_REP))  # c_rep, c_att scaled by 2^-e_f


def sorted_state(x, y, theta, box, reach):
    """The engine's sorted state (rows X ... TH), its grid, cell starts and brute flag."""
    n = len(x)
    s = np.empty((NROW, n))
    s[X], s[Y] = x, y
    s[U], s[V], s[TH] = np.cos(theta), np.sin(theta), theta
    grid = grid_shape(s[X], s[Y], box, reach)
    brute = is_small_box(grid[0], box)
    start = np.empty(grid[0] * grid[1] + 1, np.int64)
    ids = np.arange(n)
    if brute:
        return s, ids, grid, start, brute
    out, ids_to = np.empty_like(s), np.empty_like(ids)
    resort(s, np.zeros(n, bool), ids, grid, np.empty(n, np.int64), start, out,
           np.zeros(n, bool), ids_to)  # fmt: skip
    return out, ids_to, grid, start, brute


def numpy_sums(x, y, wu, wv, box, reach2, s2):
    """Rows SA ... ZERO of every drone and the smallest pair d^2 within reach, O(N^2)."""
    r_rep, r_att, k_rep, k_att = FORCES
    with np.errstate(invalid="ignore", divide="ignore"):
        dx, dy = oracle.displacements(x, y, box)  # x_j - x_i
        d2 = dx * dx + dy * dy
        d = np.sqrt(d2)
        seen = d2 > 0.0
        aligned = seen & (d2 <= R_ALIGN * R_ALIGN)
        inside = seen & (d <= r_att)
        w = np.where(inside, (r_rep - d) / d * np.where(d <= r_rep, k_rep, k_att), 0.0)
        fx = np.where(inside, w * -dx, 0.0)  # x_ij = x_i - x_j
        fy = np.where(inside, w * -dy, 0.0)
    sums = np.stack([
        np.where(aligned, wv[None, :], 0.0).sum(1), np.where(aligned, wu[None, :], 0.0).sum(1),
        fx.sum(1), fy.sum(1), (d2 < s2).sum(1).astype(float), (d2 == 0.0).sum(1).astype(float),
    ])  # fmt: skip
    scale = np.stack([
        np.where(aligned, np.abs(wv[None, :]), 0.0).sum(1),
        np.where(aligned, np.abs(wu[None, :]), 0.0).sum(1), np.abs(fx).sum(1), np.abs(fy).sum(1),
    ])  # fmt: skip
    near = seen & (d2 <= reach2)
    return sums, scale, (d2[near].min() if near.any() else math.inf)


def check_pass(x, y, theta, weights, box, safety=0.1, gone=()):
    reach = max(R_ALIGN, R_ATT, safety)
    s, ids, grid, start, brute = sorted_state(x, y, theta, box, reach)
    px = s[X].copy()
    for i in gone:  # a failed drone reads as +inf in the pair pass, as in the engine
        s[X, np.flatnonzero(ids == i)] = math.inf
    w = np.asarray(weights, dtype=float)[ids]
    wu, wv = w * s[U], w * s[V]
    out = np.full((flocking.NSUM, len(x)), np.nan)
    args = (s, wu, wv, box, grid, start, brute, R_ALIGN**2, FORCES, reach**2, safety**2)
    best2 = flocking.all_sums(*args, math.inf, out)
    want, scale, want2 = numpy_sums(s[X], s[Y], wu, wv, box, reach**2, safety**2)
    assert np.array_equal(out[flocking.CLOSE], want[4])
    assert np.array_equal(out[flocking.ZERO], want[5])
    for row in (flocking.SA, flocking.CA, flocking.FX, flocking.FY):
        # Reordered sums: within a few roundings of the sum of the terms' sizes.
        err = np.abs(out[row] - want[row]) / (1e-300 + scale[row])
        assert err.max() <= 1e-13, (row, err.max())
    assert best2 == pytest.approx(want2, rel=1e-12)
    # A flight's best so far below every pair: no closest search, best2 unchanged; or
    # between: lowered to the closest pair. The statistics are the same either way (with
    # a best so far, most drones take them without a pass of their own).
    for best in (0.0, 1.5 * want2 if want2 < math.inf else 0.5):
        again = np.full_like(out, np.nan)
        assert flocking.all_sums(*args, best, again) == min(best, best2)
        assert np.array_equal(again, out)
    # The radio's pass: the same statistics alone.
    stats = np.full_like(out, np.nan)
    assert flocking.all_sums(*args, math.inf, stats, True) == best2
    assert np.array_equal(stats[flocking.CLOSE : flocking.ZERO + 1], want[4:6])
    s[X] = px


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("n, box", [(300, 8.5), (200, 0.0), (40, 2.5), (400, 3.2)])
def test_pair_pass_matches_numpy(seed, n, box):
    # Periodic (cells, and at L = 2.5 the brute-force images), the open plane,
    # and a box of exactly 3 cells a side (every block wraps round).
    rng = np.random.default_rng(seed)
    side = box if box > 0 else 6.0
    x = rng.uniform(0.0, np.nextafter(side, 0.0), n)
    y = rng.uniform(0.0, np.nextafter(side, 0.0), n)
    theta = rng.uniform(-math.pi, math.pi, n)
    check_pass(x, y, theta, rng.choice([10.0, 5.0, 1.0], n), box)


def test_pair_pass_counts_coincident_drones_and_skips_failed_ones():
    rng = np.random.default_rng(7)
    x = rng.uniform(0.0, 6.0, 120)
    y = rng.uniform(0.0, 6.0, 120)
    x[1], y[1] = x[0], y[0]  # a pair at the same point
    x[2:5], y[2:5] = x[10], y[10]  # four at one point
    x[20], y[20] = x[21] + 0.05, y[21]  # closer than safety
    theta = rng.uniform(-math.pi, math.pi, 120)
    check_pass(x, y, theta, np.ones(120), 6.0, gone=(5, 21, 40))
    check_pass(x, y, theta, np.ones(120), 0.0, safety=0.0)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(2, 60), st.sampled_from([0.0, 3.0, 4.0, 7.3]), st.integers(0, 2**32 - 1),
    st.floats(0.0, 1.5),
)  # fmt: skip
def test_pair_pass_property(n, box, seed, safety):
    rng = np.random.default_rng(seed)
    side = box if box > 0 else 3.0
    # Clumped: a few centres, so that cells hold many drones and pairs are close.
    centres = rng.uniform(0.0, side, (3, 2))
    pick = rng.integers(0, 3, n)
    x = np.mod(centres[pick, 0] + rng.normal(0.0, 0.3, n), side) if box else centres[pick, 0]
    y = np.mod(centres[pick, 1] + rng.normal(0.0, 0.3, n), side) if box else centres[pick, 1]
    if not box:
        x = x + rng.normal(0.0, 0.3, n)
        y = y + rng.normal(0.0, 0.3, n)
    x = np.where(x >= side, 0.0, x) if box else x
    y = np.where(y >= side, 0.0, y) if box else y
    check_pass(x, y, rng.uniform(-math.pi, math.pi, n), rng.uniform(0.5, 10.0, n), box, safety)


@pytest.mark.parametrize("box", [0.0, 8.0])
def test_pairs_at_the_exact_bounds_of_the_ranges(box):
    """Pairs exactly at, and a rounding beyond, the bounds of the pair pass's tests.

    A-B at ``d^2 = r_att^2 (1 + 2^-52)``: beyond r_att^2 = r_align^2 = reach^2
    = 1, but ``sqrt(d^2)`` rounds to 1 = r_att, and the forces' test is on d:
    attracted, not aligned, not within reach. C-D at ``d^2 = 1`` exactly: aligned,
    attracted and within reach (the closest pair). G-H at exactly the safety
    distance: not closer than it. In the box (shifted by -2.5 in x) A-B and G-H
    are periodic images of each other across x = 0.
    """
    e = 2.0**-26
    x = np.array([2.0, 3.0, 5.0, 5.0, 2.0, 2.0]) - (2.5 if box else 0.0)
    y = np.array([2.0, 2.0 + e, 5.0, 6.0, 4.0, 4.125])
    x = np.where(x < 0.0, x + box, x)
    assert (3.0 - 2.0) ** 2 + ((2.0 + e) - 2.0) ** 2 == 1.0 + 2.0**-52
    assert math.sqrt(1.0 + 2.0**-52) == 1.0
    theta = np.array([0.3, 1.2, -0.4, 2.0, 0.1, -2.5])
    for safety, pairs in ((0.125, (4, 5)), (0.0, ())):
        keep = [i for i in range(6) if i not in (4, 5) or pairs]
        check_pass(x[keep], y[keep], theta[keep], np.ones(len(keep)), box, safety=safety)
    reach = 1.0
    s, ids, grid, start, brute = sorted_state(x, y, theta, box, reach)
    assert not brute or box == 0.0
    out = np.full((flocking.NSUM, 6), np.nan)
    best2 = flocking.all_sums(s, s[U].copy(), s[V].copy(), box, grid, start, brute, R_ALIGN**2,
                              FORCES, reach**2, 0.125**2, math.inf, out)  # fmt: skip
    at = {int(i): int(np.flatnonzero(ids == i)[0]) for i in range(6)}
    a, c, g = at[0], at[2], at[4]
    assert out[flocking.FX, a] > 0.0  # attracted towards B (at larger x)
    assert out[flocking.SA, a] == 0.0 and out[flocking.CA, a] == 0.0  # but not aligned
    assert out[flocking.CA, c] == s[U, at[3]] and out[flocking.SA, c] == s[V, at[3]]
    assert out[flocking.FY, c] > 0.0  # attracted towards D (d = r_att)
    assert out[flocking.CLOSE, g] == 1.0  # itself only: H is at the safety distance
    assert best2 == 0.125**2  # G-H, within reach
    # Without G and H, the closest pair within reach is C-D at exactly reach^2.
    s, ids, grid, start, brute = sorted_state(x[:4], y[:4], theta[:4], box, reach)
    out = np.full((flocking.NSUM, 4), np.nan)
    best2 = flocking.all_sums(s, s[U].copy(), s[V].copy(), box, grid, start, brute, R_ALIGN**2,
                              FORCES, reach**2, 0.0, math.inf, out)  # fmt: skip
    assert best2 == 1.0


@pytest.mark.parametrize("weighted", [False, True])
@pytest.mark.parametrize("n, box", [(300, 8.5), (200, 0.0), (60, 3.2), (500, 4.0)])
def test_band_is_the_three_rows_by_column_bit_for_bit(n, box, weighted):
    """:func:`stages.fill_band` against the band built in plain numpy, every row of cells.

    For each column (and the periodic images of the last and first columns,
    before and after), the drones of rows cy - 1, cy, cy + 1 in that order,
    shifted next to row cy; then ``PAD`` far-away weightless entries.
    """
    rng = np.random.default_rng(n)
    side = box if box > 0 else 6.0
    x = rng.uniform(0.0, np.nextafter(side, 0.0), n)
    y = rng.uniform(0.0, np.nextafter(side, 0.0), n)
    x[:40:4], y[:40:4] = x[1], y[1]  # a crowded cell (more than 8 drones)
    s, _, grid, start, brute = sorted_state(x, y, rng.uniform(-math.pi, math.pi, n), box, 1.0)
    assert not brute
    mx, my = grid[0], grid[1]
    wu, wv, w = rng.normal(size=n), rng.normal(size=n), rng.uniform(0.5, 2.0, n)
    size = 2 * n + 2 * stages.PAD
    for cy in range(my):
        band = tuple(np.full(size, np.nan) for _ in range(5))
        col = np.full(mx + 3, -1, np.int64)
        stages.fill_band((s[X], s[Y], wu, wv, w if weighted else np.empty(0)), band, cy, grid,
                         box, start, col)  # fmt: skip
        want = [[] for _ in range(5)]
        want_col = []
        for e in range(mx + 2):
            want_col.append(sum(len(a) for a in want[0]))
            cx, ox = e - 1, 0.0
            if cx < 0 or cx >= mx:
                if not box:
                    continue
                cx, ox = (mx - 1, -box) if cx < 0 else (0, box)
            for ry in (cy - 1, cy, cy + 1):
                if not box and not 0 <= ry < my:
                    continue
                oy = -box if ry < 0 else (box if ry >= my else 0.0)
                c = (ry % my) * mx + cx
                q = slice(start[c], start[c + 1])
                for row, v in enumerate((s[X][q] + ox, s[Y][q] + oy, wu[q], wv[q], w[q])):
                    want[row].append(v)
        nb = sum(len(a) for a in want[0])
        assert list(col[: mx + 2]) == want_col and col[mx + 2] == nb
        pads = (np.inf, np.inf, 0.0, 0.0, 0.0)
        for row in range(5 if weighted else 4):
            got = band[row][: nb + stages.PAD]
            expect = np.concatenate([*want[row], np.full(stages.PAD, pads[row])])
            assert np.array_equal(got, expect), (cy, row)
        if not weighted:
            assert np.isnan(band[4]).all()  # (no weights: bw untouched)


# --- Followers' velocities ---------------------------------------------------------------

LO, HI = 2.0**-960, 2.0**960  # where a length is sqrt(a^2 + b^2), not hypot


def scalar_stage(sa, ca, fx, fy, u, v, draw, c_speed, scale_back, v_max):
    """The velocity stage of engine.run for a follower that detects nothing, in Python floats.

    Returns ``(a, b, vx, vy)``, or None where a length takes hypot (its squares
    out of range) or there is no velocity: the cases the vectorised loop leaves
    to the stage.
    """
    if sa == 0.0 and ca == 0.0:
        a, b = u, v
    else:
        if not LO < sa * sa + ca * ca < HI:
            return None
        h = engine._length.py_func(sa, ca)
        a, b = ca / h, sa / h
    if draw != 0.0:
        a, b = stages.turn.py_func(a, b, draw)
    vx = c_speed * a + fx * scale_back
    vy = c_speed * b + fy * scale_back
    if not LO < vx * vx + vy * vy < HI:
        return None
    norm = engine._length.py_func(vx, vy)
    a, b = vx / norm, vy / norm
    if norm > v_max:
        scale = v_max / norm
        vx, vy = vx * scale, vy * scale
    return a, b, vx, vy


def test_follower_velocities_are_the_scalar_stage_bit_for_bit():
    rng = np.random.default_rng(3)
    n = 3000
    sums = np.zeros((flocking.NSUM, n))
    sums[: flocking.FY + 1] = 10.0 ** rng.uniform(-170, 5, (4, n)) * rng.choice([-1, 1], (4, n))
    sums[flocking.SA : flocking.CA + 1, :300] = 0.0  # no neighbour: the heading is kept
    sums[flocking.FX : flocking.FY + 1, 300:400] = 0.0  # no repulsion or attraction
    sums[: flocking.FY + 1, 400:420] = 0.0  # nothing at all
    sums[: flocking.FY + 1, 420:440] = 1e-300  # the squares underflow
    sums[: flocking.FY + 1, 440:460] = 1e200  # the squares overflow
    theta = rng.uniform(-math.pi, math.pi, n)
    u, v = np.cos(theta), np.sin(theta)
    turns = np.zeros((3, n))
    turns[0] = np.where(rng.random(n) < 0.8, rng.uniform(-0.05, 0.05, n), 0.0)
    turns[1], turns[2] = np.cos(turns[0]), np.sin(turns[0])
    scale_back = 2.0**-4
    for c_speed, v_max in ((0.1, 0.1), (0.0, 1e300), (2.0, 0.5)):
        out = np.full((engine.NFOLLOW, n), np.nan)
        engine.follower_velocities(sums, u, v, turns, c_speed, scale_back, v_max, out, 0, n)
        assert np.isin(out[engine.EXACT], (0.0, 1.0)).all()
        left = 0
        for p in range(n):
            sa, ca, fx, fy = (float(t) for t in sums[: flocking.FY + 1, p])
            want = scalar_stage(sa, ca, fx, fy, float(u[p]), float(v[p]), float(turns[0, p]),
                                c_speed, scale_back, v_max)  # fmt: skip
            assert (out[engine.EXACT, p] == 1.0) == (want is not None), p
            if want is None:
                left += 1
                continue
            got = (out[engine.A, p], out[engine.B, p], out[engine.VX, p], out[engine.VY, p])
            assert got == want, p
        assert 40 <= left < n // 4  # the tiny and huge sums (and, at c_speed = 0, no velocity)
        # A chunk: drones p0:p1, their turns and outputs from column 0.
        part = np.full((engine.NFOLLOW, 600), np.nan)
        turns_part = turns[:, 100:700].copy()
        engine.follower_velocities(sums, u, v, turns_part, c_speed, scale_back, v_max, part,
                                   100, 700)  # fmt: skip
        assert np.array_equal(part, out[:, 100:700], equal_nan=True)


@pytest.mark.parametrize("box", [0.0, 17.0])
def test_a_flight_of_several_chunks_is_the_oracles(box):
    # The velocity stage takes its followers engine.CHUNK drones at a time:
    # three chunks and a part one, step by step against the numpy oracle.
    n = 2 * engine.CHUNK + engine.CHUNK // 2 + 3
    params = FlockingParams(agents=n, informed=2, noise=0.3, boundary="periodic" if box else "open",
                            box=box or None)  # fmt: skip
    side = box or 16.0
    scenario = Scenario(path=ConstantHeading(0.4), laps=0, max_steps=4,
                        start_region=(0.0, 0.0, np.nextafter(side, 0.0), np.nextafter(side, 0.0)),
                        informed_start=(0.5 * side, 0.5 * side))  # fmt: skip
    r = run_flight(params, scenario, seed=2, record_every=1)
    oracle.check_flight(r, params, scenario, 1e-10)


def test_length_is_hypot_to_a_rounding_and_hypot_itself_out_of_range():
    rng = np.random.default_rng(11)
    a = 10.0 ** rng.uniform(-280, 280, 20000) * rng.choice([-1.0, 1.0], 20000)
    b = a * 10.0 ** rng.uniform(-20, 20, 20000)
    length = engine._length.py_func
    for ai, bi in zip(a.tolist(), b.tolist(), strict=True):
        h = math.hypot(ai, bi)
        got = length(ai, bi)
        q = ai * ai + bi * bi
        if 2.0**-960 < q < 2.0**960:
            assert abs(got - h) <= np.spacing(h), (ai, bi)
        else:
            assert got == h, (ai, bi)
    assert engine._length(3.0, 4.0) == 5.0
    assert engine._length(0.0, 0.0) == 0.0
    assert engine._length(1e-200, 1e-200) == math.hypot(1e-200, 1e-200)


@pytest.mark.parametrize("box", [0.0, 5.0])
def test_move_followers_moves_exactly_the_plain_followers(box):
    """:func:`engine.move_followers` against stage 9 written out for each drone.

    A drone is moved (by its velocity, to its new heading, its angle NaN,
    ``EXACT`` set to ``MOVED``) exactly when it is no alpha drone, detects
    nothing, has ``EXACT`` set and its move ends in ``[0, box)`` on both axes
    (anywhere in the open plane); every other drone, and every other column
    outside ``p0:p1``, is left bit for bit as it was.
    """
    rng = np.random.default_rng(3)
    n, p0, p1 = 300, 40, 270
    side = box if box > 0 else 5.0
    s = np.empty((NROW, n))
    s[X] = rng.uniform(0.0, np.nextafter(side, 0.0), n)
    s[Y] = rng.uniform(0.0, np.nextafter(side, 0.0), n)
    s[U], s[V], s[TH] = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
    s[X, p0 : p0 + 20 : 4] = side - 1e-17  # at the far edge: a move there may leave the box
    s[Y, p0 + 1 : p0 + 21 : 4] = 0.0
    alpha = rng.random(n) < 0.1
    detects = rng.random(n) < 0.1
    follow = np.empty((engine.NFOLLOW, p1 - p0))
    follow[engine.A], follow[engine.B] = rng.normal(size=(2, p1 - p0))
    follow[engine.VX], follow[engine.VY] = rng.uniform(-0.1, 0.1, (2, p1 - p0))
    follow[engine.EXACT] = (rng.random(p1 - p0) < 0.9).astype(float)
    want_s, want_f = s.copy(), follow.copy()
    for p in range(p0, p1):
        k = p - p0
        xn = float(s[X, p]) + float(follow[engine.VX, k])
        yn = float(s[Y, p]) + float(follow[engine.VY, k])
        inside = box == 0.0 or (0.0 <= xn < box and 0.0 <= yn < box)
        if follow[engine.EXACT, k] != 0.0 and not alpha[p] and not detects[p] and inside:
            want_s[:, p] = (xn, yn, follow[engine.A, k], follow[engine.B, k], math.nan)
            want_f[engine.EXACT, k] = engine.MOVED
    engine.move_followers(s, alpha, detects, box, follow, p0, p1)
    assert np.array_equal(s, want_s, equal_nan=True)
    assert np.array_equal(follow, want_f)
    moved = want_f[engine.EXACT] == engine.MOVED
    assert 0 < moved.sum() < p1 - p0  # both kinds were there
    if box:  # some plain followers were left to the loop: their moves leave the box
        plain = (follow[engine.EXACT] == 1.0) & ~alpha[p0:p1] & ~detects[p0:p1]
        assert plain.any()


@pytest.mark.parametrize("masked", [False, True])
def test_layer_and_pair_counts_are_plain_counts(masked):
    """``_layer_counts`` (four tallies side by side) and ``_pair_counts`` (a reassociated sum of
    whole numbers) against plain numpy counts; failed drones are in neither."""
    rng = np.random.default_rng(5)
    n, hops = 1001, 3
    layer = rng.integers(1, hops + 2, n)
    gone = rng.random(n) < 0.2 if masked else np.zeros(0, bool)
    live = ~gone if masked else np.ones(n, bool)
    row = np.full(hops + 1, 7, np.int64)  # added to
    engine._layer_counts(layer, gone, masked, np.full((4, hops + 1), -3, np.int64), row)
    assert list(row) == list(7 + np.bincount(layer[live] - 1, minlength=hops + 1))
    sums = np.zeros((flocking.NSUM, n))
    sums[flocking.CLOSE] = rng.integers(1, 40, n)
    sums[flocking.ZERO] = 1.0
    close, count, same = engine._pair_counts(sums, gone, masked)
    assert close == sums[flocking.CLOSE][live].sum() and count == live.sum() and not same
    at = np.flatnonzero(~live)[0] if masked else 0
    sums[flocking.ZERO, at] = 2.0
    assert engine._pair_counts(sums, gone, masked)[2] == (not masked)
