"""Steady-state runs and the observables of the order parameter (phi, sem, chi, Binder)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import flocknav as fn
from flocknav.order import grid_points, moments, observables, run_curve, run_order

VEM = dict(informed=0, k_alpha=1.0, k_beta=1.0)


def test_a_constant_phi_has_no_susceptibility_and_binder_two_thirds():
    out = observables(np.stack([moments(np.full(50, 0.7))] * 4), agents=100)
    assert out["phi_mean"] == pytest.approx(0.7, abs=1e-15)
    assert out["phi_sem"] == pytest.approx(0.0, abs=1e-15)
    assert out["susceptibility"] == pytest.approx(0.0, abs=1e-12)
    for phi in np.linspace(0.0, 1.0, 200):  # never negative from rounding
        assert observables(np.stack([moments(np.full(7, phi))]), agents=10)["susceptibility"] >= 0
    assert out["binder"] == pytest.approx(2.0 / 3.0, abs=1e-12)


@given(st.lists(st.floats(0.0, 1.0), min_size=2, max_size=40), st.integers(1, 5))
def test_observables_equal_the_plain_formulas_over_all_samples(samples, trials):
    """Equal-length trials: the per-trial moments give exactly the all-sample averages."""
    rng = np.random.default_rng(len(samples) + trials)
    phis = [rng.permutation(np.array(samples)) * rng.uniform(0.5, 1.0) for _ in range(trials)]
    out = observables(np.stack([moments(p) for p in phis]), agents=37)
    every = np.concatenate(phis)
    m1, m2, m4 = every.mean(), (every**2).mean(), (every**4).mean()
    assert out["phi_mean"] == pytest.approx(m1, abs=1e-12)
    assert out["susceptibility"] == pytest.approx(37 * (m2 - m1 * m1), abs=1e-9)
    if m2 > 0:
        assert out["binder"] == pytest.approx(1 - m4 / m2 / (3 * m2), rel=1e-9, abs=1e-12)
    else:
        assert math.isnan(out["binder"])
    means = np.array([p.mean() for p in phis])
    if trials == 1:
        assert out["phi_sem"] is None
    else:
        assert out["phi_sem"] == pytest.approx(means.std(ddof=1) / math.sqrt(trials), abs=1e-12)


def test_a_trials_samples_are_its_recorded_polarisation_after_the_transient():
    params = fn.AlignmentParams(agents=60, box=4.0, noise=1.5, **VEM)
    point = run_order(params, transient=30, steps=41, every=4, trials=3, seed=2)
    assert point.samples == len(range(0, 41, 4)) == 11
    for trial in range(3):
        r = fn.run_trial(
            params, fn.RunParams(threshold=None, max_steps=70, record_series=True),
            seed=2, trial=trial,
        )  # fmt: skip
        assert r.series is not None
        phi = r.series.polarisation[30:71:4]
        np.testing.assert_allclose(point.moments[trial], moments(phi), rtol=0, atol=1e-15)


def test_order_points_share_their_trial_streams_and_count_progress():
    params = fn.AlignmentParams(agents=30, box=3.0, include_self=True, **VEM)
    points = grid_points(params, [0.5, 2.0], [3.0, 5.0])
    assert [(p.noise, p.density) for p in points] == [
        (0.5, pytest.approx(3.0)), (2.0, pytest.approx(3.0)),
        (0.5, pytest.approx(5.0)), (2.0, pytest.approx(5.0)),
    ]  # fmt: skip
    seen: list[int] = []
    finished: list[float] = []
    curve = run_curve(points, transient=5, steps=10, trials=2, seed=4, workers=1,
                      progress=seen.append,
                      done=lambda p: finished.append(p.params.noise))  # fmt: skip
    assert seen == list(range(1, 9))
    assert finished == [0.5, 2.0, 0.5, 2.0]  # each point handed over as it finished
    again = run_order(points[1], transient=5, steps=10, trials=2, seed=4)
    np.testing.assert_array_equal(curve[1].moments, again.moments)
    rows = curve[0].to_frame()
    assert list(rows["trial"]) == [0, 1] and set(rows["include_self"]) == {True}
    assert {"phi", "phi2", "phi4", "transient", "steps", "every", "noise"} <= set(rows.columns)


def test_noise_orders_the_classic_vicsek_flock():
    """Vicsek et al. 1995: at rho = 4, small noise orders the flock, large noise does not."""
    params = fn.AlignmentParams(agents=100, box=5.0, include_self=True, speed=0.03, **VEM)
    low, high = run_curve(grid_points(params, [0.2, 5.5], None), transient=400, steps=200,
                          trials=2, seed=0)  # fmt: skip
    assert low.phi_mean > 0.9
    assert high.phi_mean < 0.35


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(transient=-1), r"^transient: got -1"),
        (dict(steps=0), r"^steps: got 0"),
        (dict(every=0), r"^every: got 0"),
        (dict(trials=0), r"^trials: got 0"),
    ],
)
def test_bad_steady_state_runs_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        run_order(fn.AlignmentParams(agents=5, box=2.0), **kwargs)


def test_curves_take_any_sequence_of_noises():
    params = fn.AlignmentParams(agents=30, box=3.0, **VEM)
    for noises in ((x for x in [1.0, 2.0]), np.array([1.0, 2.0]), (1, 2.0)):
        assert [p.noise for p in grid_points(params, noises, None)] == [1.0, 2.0]


def test_bad_curves_are_refused():
    with pytest.raises(ValueError, match=r"^noise: got no values"):
        grid_points(fn.AlignmentParams(), [], None)
    with pytest.raises(ValueError, match=r"^noise: got 1 more than once"):
        grid_points(fn.AlignmentParams(), [1.0, 2.0, 1.0], None)
    with pytest.raises(ValueError, match=r"^noise: got 3.0, must be a list of numbers"):
        grid_points(fn.AlignmentParams(), 3.0, None)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^points: got none"):
        run_curve([])
    with pytest.raises(ValueError, match=r"^params: got None, must be an AlignmentParams"):
        run_order(None)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^agents: got 0"):
        observables(np.array([[0.5, 0.25, 0.1]]), agents=0)
    with pytest.raises(ValueError, match=r"^phi: got a value that is not finite"):
        moments(np.array([0.5, np.nan]))
    with pytest.raises(ValueError, match=r"^steps: got transient 9000000000000000000 \+ steps"):
        run_order(fn.AlignmentParams(agents=5, box=2.0), transient=9 * 10**18, steps=9 * 10**18)
    with pytest.raises(ValueError, match=r"^memory: --transient 100000000000 \+ --steps 5"):
        run_order(fn.AlignmentParams(agents=5, box=2.0), transient=10**11, steps=5, trials=1)
    with pytest.raises(ValueError, match=r"^noise: got -1"):
        grid_points(fn.AlignmentParams(), [0.5, -1.0], None)
    with pytest.raises(ValueError, match=r"^density: got 0"):
        grid_points(fn.AlignmentParams(), [0.5], [0.0])


def test_a_sweep_of_kind_order_gives_the_same_points(tmp_path):
    from flocknav.order import summarise_table
    from flocknav.sweeps import SweepSpec, read_results, sweep

    spec = SweepSpec("order", {"agents": 30, "include_self": True, "transient": 20, "steps": 30,
                               "every": 3}, grid={"noise": [0.5, 3.0], "density": [2.0, 4.0]},
                     trials=2, chunk=3)  # fmt: skip
    sweep(spec, tmp_path / "sweep", workers=1)
    rows = read_results(tmp_path / "sweep")
    assert len(rows) == 8 and set(rows["status"]) == {"ok"} and set(rows["model"]) == {"vem"}
    points = summarise_table(rows)
    assert [(p["density"], p["noise"]) for p in points] == [
        (pytest.approx(2.0), 0.5), (pytest.approx(2.0), 3.0),
        (pytest.approx(4.0), 0.5), (pytest.approx(4.0), 3.0),
    ]  # fmt: skip
    params = fn.AlignmentParams.for_model("vem", agents=30, include_self=True,
                                          box=math.sqrt(30 / 4.0), noise=3.0)  # fmt: skip
    direct = run_order(params, transient=20, steps=30, every=3, trials=2).summary()
    for key in ("phi_mean", "phi_sem", "susceptibility", "binder"):
        assert points[3][key] == pytest.approx(direct[key], abs=1e-15)
    with pytest.raises(ValueError, match=r"^fixed: unknown key 'max_steps' for order"):
        SweepSpec("order", {"max_steps": 5})
    with pytest.raises(ValueError, match=r"^steps: got 0"):
        SweepSpec("order", {"steps": 0})


def test_a_3d_steady_state_is_the_recorded_3d_trial():
    """phi of a 3D steady-state trial = |mean unit heading| of the same trial, recorded."""
    from flocknav.order import trial_moments
    from flocknav.params import RunParams

    params = fn.AlignmentParams(agents=60, box=2.7, noise=1.5, dim=3, **VEM)
    got = trial_moments(params, transient=20, steps=30, every=3, seed=4, trial=1)
    run = RunParams(threshold=None, max_steps=49, record_every=1)
    rec = fn.run_trial(params, run, seed=4, trial=1).recording
    assert rec is not None and rec.headings.shape == (50, 60, 3)
    phi = np.linalg.norm(rec.headings.mean(axis=1), axis=1)[20::3]
    np.testing.assert_allclose(got, moments(phi), rtol=0.0, atol=1e-14)


def test_noise_orders_a_3d_flock_and_the_cube_side_follows_the_density():
    """In 3D too, small noise orders a VEM flock and large noise does not (phi ~ N^-1/2)."""
    params = fn.AlignmentParams(agents=120, box=1.0, speed=0.03, dim=3, **VEM)
    points = grid_points(params, [0.3, 6.0], [3.0])
    assert [p.box for p in points] == [pytest.approx(40.0 ** (1 / 3), abs=1e-15)] * 2
    low, high = run_curve(points, transient=300, steps=200, trials=2, seed=0)
    assert low.phi_mean > 0.9
    assert high.phi_mean < 0.3
