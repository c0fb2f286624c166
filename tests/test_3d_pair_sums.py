"""The 3D loops' pair passes against plain numpy (docs/3d.md, "Speed").

:func:`flocknav.kernels.space3d.heading_sums3` (the alignment sums w_i and W_i)
and :func:`~flocknav.kernels.space3d.flight_sums3` (every pair term of eq.
16-17 in 3D and the pair statistics) read each drone's 27-cell block from
slabs of three layers of cells, and the flight pass lists the candidates
within reach before the pass with the square root and the division. Both are
checked against O(N^2) numpy over the minimum images: the sums to rounding
(the kernels sum in another order), the counts exactly; in periodic cubes of
3, 4 and 7 cells a side, below 3 (brute force), in open space (flat and thin
flocks too), clumped flocks, drones at one point and failed drones.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flocknav.kernels import space3d
from flocknav.kernels.space3d import (
    AX,
    AY,
    AZ,
    CLOSE3,
    EX,
    EZ,
    FX3,
    FY3,
    FZ3,
    MIND3,
    NROW,
    NSUM3,
    PAD,
    ZERO3,
    X,
    Y,
    Z,
)

R_REP, R_ATT = 0.7, 1.0


def forces(r_rep=R_REP, r_att=R_ATT):
    """The kernel's ``(r_rep, r_att, k_rep, k_att)`` (c_rep = 0.8, c_att = 0.016, unscaled)."""
    return (r_rep, r_att, 0.8 / r_rep, 0.016 / (r_att - r_rep))


def sorted_state(pos, e, box, reach):
    """The 3D loops' sorted state (rows X ... EZ), labels, grid, cell starts, brute flag."""
    n = len(pos)
    s = np.empty((NROW, n))
    s[X : Z + 1] = pos.T
    s[EX : EZ + 1] = e.T
    state = (s, np.zeros(n, np.bool_), np.arange(n))
    spare = (np.empty_like(s), np.zeros(n, np.bool_), np.arange(n))
    grid, brute, start, (s, _, ids), _ = space3d.sort_cells3(
        state, spare, box, reach, np.empty(n, np.int64), np.empty(2, np.int64)
    )
    return s, ids, grid, start, brute


def differences(s, box):
    """d[i, j] = x_j - x_i per axis (minimum image in the periodic cube), shape (N, N, 3)."""
    p = s[X : Z + 1].T
    with np.errstate(invalid="ignore"):
        d = p[None, :, :] - p[:, None, :]
    if box > 0:
        d = np.where(d > box / 2, d - box, np.where(d < -box / 2, d + box, d))
    return d


def unit(rng, n):
    e = rng.normal(size=(n, 3))
    return e / np.linalg.norm(e, axis=1)[:, None]


def check_heading_sums(pos, e, weights, box, radius=1.0):
    s, ids, grid, start, brute = sorted_state(pos, e, box, radius)
    w = np.asarray(weights, dtype=float)[ids]
    wv = w * s[EX : EZ + 1]
    out = np.full((3, len(pos)), np.nan)
    out_w = np.full(len(pos), np.nan)
    space3d.heading_sums3(s, wv, w, box, radius, grid, start, brute, out, out_w)
    d = differences(s, box)
    d2 = (d * d).sum(-1)
    seen = (d2 > 0) & (d2 <= radius * radius)
    want = np.where(seen[:, :, None], wv.T[None, :, :], 0.0).sum(1).T
    scale = np.where(seen[:, :, None], np.abs(wv.T)[None, :, :], 0.0).sum(1).T
    assert np.all(np.abs(out - want) <= 1e-13 * (scale + 1e-300)), np.abs(out - want).max()
    np.testing.assert_allclose(out_w, np.where(seen, w[None, :], 0.0).sum(1), rtol=1e-13)
    # Without the weights' sums (the angular noise): the same w_i, W_i untouched.
    out2 = np.full_like(out, np.nan)
    none = np.empty(0)
    space3d.heading_sums3(s, wv, none, box, radius, grid, start, brute, out2, none)
    np.testing.assert_array_equal(out2, out)


def numpy_flight_sums(s, wv, box, ra2, fc, reach2, s2):
    """Rows AX ... ZERO3 of every drone and the smallest pair d^2 within reach, O(N^2)."""
    r_rep, r_att, k_rep, k_att = fc
    d = -differences(s, box)  # x_ij = x_i - x_j
    with np.errstate(invalid="ignore", divide="ignore"):
        d2 = (d * d).sum(-1)
        dist = np.sqrt(d2)
        seen = d2 > 0.0
        aligned = seen & (d2 <= ra2)
        inside = seen & (dist <= r_att)
        w = np.where(inside, (r_rep - dist) / dist * np.where(dist <= r_rep, k_rep, k_att), 0.0)
        f = np.where(inside[:, :, None], w[:, :, None] * d, 0.0)
    a = np.where(aligned[:, :, None], wv.T[None, :, :], 0.0)
    sums = np.concatenate([a.sum(1).T, f.sum(1).T, (d2 < s2).sum(1)[None, :],
                           (d2 == 0.0).sum(1)[None, :]])  # fmt: skip
    scale = np.concatenate([np.abs(a).sum(1).T, np.abs(f).sum(1).T])
    near = seen & (d2 <= reach2)
    return sums, scale, (d2[near].min() if near.any() else math.inf), near, d2


def check_flight_sums(pos, e, weights, box, safety=0.1, gone=(), r_align=1.0, fc=None):
    fc = forces() if fc is None else fc
    reach = max(1.0, r_align, fc[1], safety)
    s, ids, grid, start, brute = sorted_state(pos, e, box, reach)
    for i in gone:  # a failed drone reads as +inf in the pair pass, as in fly3
        s[X, np.flatnonzero(ids == i)] = math.inf
    wv = np.asarray(weights, dtype=float)[ids] * s[EX : EZ + 1]
    ra2, reach2, s2 = r_align**2, reach**2, safety**2
    out = np.full((NSUM3, len(pos)), np.nan)
    args = (s, wv, box, grid, start, brute, ra2, fc, reach2, s2)
    best2 = space3d.flight_sums3(*args, math.inf, out)
    want, scale, want2, near, d2 = numpy_flight_sums(s, wv, box, ra2, fc, reach2, s2)
    assert np.array_equal(out[CLOSE3], want[6])
    assert np.array_equal(out[ZERO3], want[7])
    for row in (AX, AY, AZ, FX3, FY3, FZ3):
        err = np.abs(out[row] - want[row]) / (1e-300 + scale[row])
        assert err.max() <= 1e-13, (row, err.max())
    assert best2 == pytest.approx(want2, rel=1e-12)  # (images shifted: d^2 to rounding)
    # Each drone's closest within reach, looked for while the flight's best is inf.
    nearest = np.where(near, d2, np.inf).min(axis=1, initial=np.inf)
    first = np.minimum.accumulate(np.concatenate([[np.inf], nearest]))[:-1]
    # (Clearly: a pair's d^2 from either side differs in rounding, the images are shifted.)
    looked = nearest < first * (1 - 1e-9)  # a candidate beat the best so far (sorted order)
    np.testing.assert_allclose(out[MIND3][looked], nearest[looked], rtol=1e-12)
    assert np.all(np.isinf(out[MIND3][nearest > first * (1 + 1e-9)]))
    some = np.isfinite(out[MIND3])
    np.testing.assert_allclose(out[MIND3][some], nearest[some], rtol=1e-12)
    # A flight's best so far below every pair: no closest search, best2 unchanged.
    assert space3d.flight_sums3(*args, 0.0, out) == 0.0
    assert np.all(np.isinf(out[MIND3]))


CUBES = [(300, 8.0), (120, 3.2), (250, 4.5), (40, 2.5), (300, 0.0)]


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("n, box", CUBES)
def test_heading_and_flight_sums_match_numpy(seed, n, box):
    # Periodic cubes of 7, 3 (every block wraps round) and 4 cells a side, one
    # too small for cells (brute force), and open space.
    rng = np.random.default_rng(seed)
    side = box if box > 0 else 5.0
    pos = rng.uniform(0.0, np.nextafter(side, 0.0), (n, 3))
    e = unit(rng, n)
    weights = rng.choice([10.0, 5.0, 1.0], n)
    check_heading_sums(pos, e, weights, box)
    check_flight_sums(pos, e, weights, box)


@pytest.mark.parametrize("shape", ["flat", "thin", "point"])
def test_flat_and_thin_flocks_in_open_space(shape):
    """One layer of cells (a flock in a plane), one row, and every drone in one cell."""
    rng = np.random.default_rng(4)
    n = 150
    pos = rng.uniform(0.0, 6.0, (n, 3))
    if shape in ("flat", "thin"):
        pos[:, 2] = 1.5
    if shape == "thin":
        pos[:, 1] = -2.0
    if shape == "point":
        pos = rng.uniform(0.0, 0.4, (n, 3))
    e = unit(rng, n)
    check_heading_sums(pos, e, rng.uniform(0.5, 10.0, n), 0.0)
    check_flight_sums(pos, e, rng.uniform(0.5, 10.0, n), 0.0, safety=0.05)


def test_coincident_failed_and_far_reaching_drones():
    rng = np.random.default_rng(7)
    n = 160
    pos = rng.uniform(0.0, 6.0, (n, 3))
    pos[1] = pos[0]  # a pair at one point
    pos[2:6] = pos[10]  # five at one point
    pos[20] = pos[21] + (0.05, 0.0, 0.0)  # closer than safety
    e = unit(rng, n)
    check_flight_sums(pos, e, np.ones(n), 6.0, gone=(5, 21, 40))
    check_flight_sums(pos, e, np.ones(n), 0.0, safety=0.0)
    # A reach set by the safety distance, the alignment radius below r_rep, other forces.
    check_flight_sums(pos, e, np.ones(n), 6.0, safety=1.4, r_align=0.5)
    check_flight_sums(pos, e, np.ones(n), 0.0, r_align=1.2, fc=forces(0.3, 1.1))


def test_a_pair_at_the_rounded_edge_of_r_att_is_inside():
    """``d^2 = 1 + 2^-52`` is beyond r_att^2 = 1, but ``sqrt(d^2)`` rounds to 1 = r_att: the
    forces' test is on d, exactly, so the pair attracts; the alignment's is on d^2."""
    pos = np.array([[2.0, 2.0, 2.0], [3.0, 2.0 + 2.0**-26, 2.0], [5.5, 5.5, 5.5]])
    s = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    d = pos[1] - pos[0]
    assert (d * d).sum() == 1.0 + 2.0**-52 and math.sqrt((d * d).sum()) == 1.0
    check_flight_sums(pos, s, np.ones(3), 0.0, safety=0.0)
    state, ids, grid, start, brute = sorted_state(pos, s, 0.0, 1.0)
    out = np.zeros((NSUM3, 3))
    space3d.flight_sums3(state, state[EX : EZ + 1].copy(), 0.0, grid, start, brute, 1.0,
                         forces(), 1.0, 0.0, 0.0, out)  # fmt: skip
    first = int(np.flatnonzero(ids == 0)[0])
    assert out[FX3, first] != 0.0  # attracted
    assert out[AY, first] == 0.0  # not aligned with drone 1


@pytest.mark.parametrize("box", [3.2, 4.5, 0.0])
def test_a_slab_holds_every_entry_it_was_sized_for(box):
    rng = np.random.default_rng(1)
    side = box if box > 0 else 4.0
    pos = rng.uniform(0.0, np.nextafter(side, 0.0), (200, 3))
    pos[:60] = pos[:60] * 0.2  # a clump
    s, _, grid, start, _ = sorted_state(pos, unit(rng, 200), box, 1.0)
    g = (grid[0], grid[1], grid[2])
    size = space3d.slab_entries3(g, box, start)
    band = space3d.slab_buffers3(size, True)
    col = np.empty((g[1] + 2) * (g[0] + 3), np.int64)
    src = (s[X], s[Y], s[Z], s[EX : EZ + 1].copy(), np.ones(200))
    lengths = [space3d.fill_slab3(cz, g, box, start, src, band, col) for cz in range(g[2])]
    assert max(lengths) <= size <= max(lengths) + (g[1] + 3) * PAD
    # Each slab holds its three layers' drones, and in the cube their images on the sides.
    per_layer = np.bincount((s[Z] / grid[3]).astype(int).clip(0, g[2] - 1), minlength=g[2])
    for cz, length in enumerate(lengths):
        layers = [c % g[2] for c in (cz - 1, cz, cz + 1)] if box else [
            c for c in (cz - 1, cz, cz + 1) if 0 <= c < g[2]]  # fmt: skip
        assert length >= per_layer[layers].sum()


@settings(max_examples=40, deadline=None)
@given(
    st.integers(2, 80), st.sampled_from([0.0, 3.0, 4.0, 6.3]), st.integers(0, 2**32 - 1),
    st.floats(0.0, 1.5),
)  # fmt: skip
def test_pair_passes_property(n, box, seed, safety):
    rng = np.random.default_rng(seed)
    side = box if box > 0 else 3.0
    # Clumped: a few centres, so that cells hold many drones and pairs are close.
    centres = rng.uniform(0.0, side, (3, 3))
    pos = centres[rng.integers(0, 3, n)] + rng.normal(0.0, 0.3, (n, 3))
    if box:
        pos = np.mod(pos, side)
        pos = np.where(pos >= side, 0.0, pos)
    e = unit(rng, n)
    weights = rng.uniform(0.5, 10.0, n)
    check_heading_sums(pos, e, weights, box)
    check_flight_sums(pos, e, weights, box, safety)
