"""The compiled trial kernel against the numpy oracle (eq. 2-4, 7-12, 20-22)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flocknav import AlignmentParams, RunParams, State, run_trial
from tests import oracle
from tests.kernel_helpers import kernel_steps

TOL = 1e-12


def angle_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(oracle.wrap_angle(np.asarray(a) - np.asarray(b))).max(initial=0.0))


def position_error(a: np.ndarray, b: np.ndarray, box: float) -> float:
    d = np.asarray(a) - np.asarray(b)
    if box > 0:
        d = np.abs(d)
        d = np.minimum(d, box - d)
    return float(np.abs(d).max(initial=0.0))


def oracle_steps(x, y, th, alpha, dem, box, radius, speed, weights, steps, noise, seed, update):
    rng = np.random.default_rng(seed)
    step = oracle.sequential_step if update == "sequential" else oracle.synchronous_step
    for _ in range(steps):
        dt = rng.uniform(-noise / 2, noise / 2, x.size) if noise > 0 else np.zeros(x.size)
        x, y, th = step(x, y, th, alpha, dem, box, radius, speed, weights, dt)
    return x, y, th


@st.composite
def swarms(draw):
    periodic = draw(st.booleans())
    n = draw(st.integers(1, 150))
    box = draw(st.floats(1.0, 12.0)) if periodic else 0.0
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    span = box if periodic else draw(st.floats(0.5, 15.0))
    x = rng.uniform(0, span, n)
    y = rng.uniform(0, span, n)
    if periodic:
        x[x >= box] = 0.0
        y[y >= box] = 0.0
    th = oracle.wrap_angle(rng.uniform(0, 2 * np.pi, n))
    alpha = rng.random(n) < draw(st.sampled_from([0.0, 0.02, 0.2]))
    dem = rng.uniform(-np.pi, np.pi, n)
    steps = draw(st.integers(1, 3))
    update = draw(st.sampled_from(["synchronous", "sequential"]))
    if n > 3 and draw(st.booleans()):
        # Coincident drones, for one synchronous step only. Later (and within a
        # sequential sweep, once the first of them has moved) they can stand
        # 1e-17 apart, or exactly one step apart with speed == radius, where
        # rounding alone decides whether they see each other.
        x[1], y[1] = x[0], y[0]
        steps = 1
        update = "synchronous"
    return dict(
        x=x, y=y, th=th, alpha=alpha, dem=dem, box=box,
        radius=draw(st.floats(0.1, 4.0)),
        speed=draw(st.floats(0.0, 0.4)),
        weights=(draw(st.floats(0.1, 50.0)), draw(st.floats(0.1, 20.0)), draw(st.floats(0.1, 3.0))),
        steps=steps,
        noise=draw(st.sampled_from([0.0, 0.3, 2 * np.pi])),
        seed=draw(st.integers(0, 1000)),
        update=update,
    )  # fmt: skip


def compare(case):
    args = (case["x"], case["y"], case["th"], case["alpha"], case["dem"], case["box"],
            case["radius"], case["speed"], case["weights"], case["steps"])  # fmt: skip
    kx, ky, kt = kernel_steps(*args, noise=case["noise"], seed=case["seed"], update=case["update"])
    ox, oy, ot = oracle_steps(*args, case["noise"], case["seed"], case["update"])
    return (
        angle_error(kt, ot),
        position_error(kx, ox, case["box"]),
        position_error(ky, oy, case["box"]),
    )


@given(swarms())
def test_kernel_matches_oracle(case):
    assert max(compare(case)) < TOL


def test_adversarial_exact_distances_across_edges():
    # Drones exactly r apart across both edges, coincident pairs, an alpha on
    # the edge, r >= L/2: dyadic coordinates make every distance exact.
    box = 8.0
    x = np.array([0.25, 7.25, 4.0, 4.0, 3.0, 3.0, 0.0, 1.0, 7.0])
    y = np.array([4.0, 4.0, 0.5, 7.5, 3.0, 3.0, 0.0, 0.0, 0.0])
    th = np.array([0.1, 2.0, -1.0, 3.0, 0.5, -0.5, 0.7, -2.5, 1.5])
    alpha = np.zeros(9, bool)
    alpha[6] = True
    dem = np.full(9, np.pi / 4)
    for radius in (1.0, 0.5, 4.0, 6.0, 12.0):
        for update in ("synchronous", "sequential"):
            case = dict(x=x, y=y, th=th, alpha=alpha, dem=dem, box=box, radius=radius,
                        speed=0.0, weights=(10.0, 5.0, 1.0), steps=1, noise=0.0, seed=0,
                        update=update)  # fmt: skip
            assert max(compare(case)) < TOL, (radius, update)


def test_alpha_heading_is_exactly_the_demanded_one():
    p = AlignmentParams(agents=60, box=3.8, informed=3, reference=2.5)
    r = run_trial(p, RunParams(max_steps=50, record_every=1), seed=4)
    assert r.recording is not None
    assert (r.recording.headings[:, :3] == 2.5).all()
    assert (r.final.headings[:3] == 2.5).all()


def test_lone_drone_keeps_its_heading():
    x, _, th = kernel_steps([1.0, 5.0], [1.0, 5.0], [0.3, -2.0], [False, False], [0, 0],
                            10.0, 1.0, 0.1, (1, 1, 1), 7)  # fmt: skip
    assert angle_error(th, [0.3, -2.0]) < TOL
    assert x[0] == pytest.approx(1.0 + 0.7 * np.cos(0.3))


def test_lone_drone_with_noise_keeps_heading_plus_noise():
    _, _, th = kernel_steps([1.0], [1.0], [0.3], [False], [0.0], 10.0, 1.0, 0.1, (1, 1, 1), 1,
                            noise=1.0, seed=9)  # fmt: skip
    dt = np.random.default_rng(9).uniform(-0.5, 0.5, 1)
    assert angle_error(th, 0.3 + dt) < TOL


def test_exactly_cancelling_neighbours_keep_the_heading():
    # Find a heading a whose opposite a - pi has exactly opposite sin and cos.
    rng = np.random.default_rng(0)
    for a in rng.uniform(0, np.pi, 10_000):
        b = a - np.pi
        if np.sin(a) == -np.sin(b) and np.cos(a) == -np.cos(b):
            break
    else:
        pytest.skip("no exactly cancelling pair found")
    _, _, th = kernel_steps([1.0, 1.5, 0.5], [1.0, 1.0, 1.0], [0.4, a, b], [False] * 3, [0] * 3,
                            0.0, 0.6, 0.0, (1, 1, 1), 1)  # fmt: skip
    assert th[0] == pytest.approx(0.4, abs=TOL)


def test_recorded_layers_and_consistency_match_the_oracle():
    p = AlignmentParams(agents=120, box=5.4, informed=2)
    run = RunParams(max_steps=30, record_series=True, record_every=1)
    r = run_trial(p, run, seed=11)
    rec, series = r.recording, r.series
    assert rec is not None and series is not None
    alpha = np.arange(120) < 2
    for k in (0, 7, 30):
        pos = rec.positions[k]
        want = oracle.layers(pos[:, 0], pos[:, 1], alpha, p.box, p.radius)
        assert (rec.layers[k] == want).all()
        assert series.layer_counts[k].tolist() == np.bincount(want, minlength=4)[1:].tolist()
        deg = oracle.consistency_degree(rec.headings[k], alpha, p.reference)
        assert series.consistency[k] == pytest.approx(deg, abs=TOL)
        assert series.polarisation[k] == pytest.approx(
            oracle.polarisation(rec.headings[k]), abs=TOL
        )


def test_vem_reference_is_the_circular_mean():
    p = AlignmentParams.for_model("vem", agents=80, box=4.4)
    r = run_trial(p, RunParams(max_steps=12, record_series=True, record_every=4), seed=2)
    assert r.recording is not None and r.series is not None
    for row, k in enumerate(r.recording.steps):
        want = oracle.consistency_degree(r.recording.headings[row], np.zeros(80, bool), None)
        assert r.series.consistency[k] == pytest.approx(want, abs=TOL)


def test_single_drone_and_identical_positions_run():
    for informed in (0, 1):
        p = AlignmentParams(agents=1, box=1.0, informed=informed)
        r = run_trial(p, RunParams(patience=5))
        assert r.converged and r.k_con == 0 and r.steps == 4
    pos = np.full((10, 2), 2.0)
    state = State(pos, np.linspace(-3, 3, 10), np.zeros(10, bool), np.zeros(10))
    r = run_trial(AlignmentParams(agents=10, box=4.0, informed=0), RunParams(max_steps=5),
                  state=state)  # fmt: skip
    assert np.isfinite(r.final.headings).all()
    # Nobody sees anybody at distance 0: every heading is kept for the first step.
    _, _, th = kernel_steps(pos[:, 0], pos[:, 1], state.headings, state.alpha, state.demanded,
                            4.0, 1.0, 0.0, (1, 1, 1), 1)  # fmt: skip
    assert angle_error(th, state.headings) < TOL
