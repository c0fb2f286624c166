"""The Vicsek variants: noise models and self-inclusion, against the numpy oracle and their laws."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from flocknav import AlignmentParams, RunParams, run_trial
from tests import oracle
from tests.kernel_helpers import kernel_steps
from tests.test_kernel import angle_error, position_error, swarms

TOL = 1e-12
MODELS = ("angular", "vectorial", "vectorial-unit")


def oracle_variant(case, noise_model, include_self):
    """The oracle's steps, and the product over steps of each step's largest condition
    number of a heading: how much the roundings of the sums can move the results (an
    ill-conditioned heading's error moves its neighbours' sums in the next step)."""
    rng = np.random.default_rng(case["seed"])
    eta = case["noise"]
    n = case["x"].size
    step = oracle.variant_sequential if case["update"] == "sequential" else oracle.variant_step
    x, y, th = case["x"], case["y"], case["th"]
    cond = 1.0
    for _ in range(case["steps"]):
        if eta == 0:
            draws = np.zeros(n)
        elif noise_model == "angular":
            draws = rng.uniform(-eta / 2, eta / 2, n)
        else:
            draws = rng.uniform(0.0, 2 * np.pi, n)
        variant = (noise_model, eta, include_self)
        x, y, th, worst = step(x, y, th, case["alpha"], case["dem"], case["box"],
                               case["radius"], case["speed"], case["weights"], draws,
                               variant)  # fmt: skip
        cond *= worst
    return x, y, th, cond


@settings(max_examples=60)
@given(swarms(), st.sampled_from(MODELS), st.booleans())
def test_every_variant_matches_the_oracle(case, noise_model, include_self):
    args = (case["x"], case["y"], case["th"], case["alpha"], case["dem"], case["box"],
            case["radius"], case["speed"], case["weights"], case["steps"])  # fmt: skip
    kx, ky, kt = kernel_steps(
        *args, noise=case["noise"], seed=case["seed"], update=case["update"],
        noise_model=noise_model, include_self=include_self,
    )  # fmt: skip
    ox, oy, ot, cond = oracle_variant(case, noise_model, include_self)
    # Exact to 1e-12 while no heading is ill conditioned; a heading near the cancelling of
    # its sums (say vectorial noise as large as the mean heading) is only as exact as the
    # sums' rounding (~1e-14 relative, for up to 150 terms) times its condition number.
    tol = max(TOL, 1e-14 * cond)
    assert angle_error(kt, ot) < tol
    assert position_error(kx, ox, case["box"]) < tol
    assert position_error(ky, oy, case["box"]) < tol


def _lone_turns(noise_model: str, eta: float, steps: int, seed: int = 0) -> np.ndarray:
    """The turns of one lone drone (nobody to see) over ``steps`` steps."""
    params = AlignmentParams(agents=1, informed=0, box=50.0, noise=eta, noise_model=noise_model,
                             k_alpha=1.0, k_beta=1.0)  # fmt: skip
    r = run_trial(params, RunParams(threshold=None, max_steps=steps, record_every=1), seed=seed)
    assert r.recording is not None
    return oracle.wrap_angle(np.diff(r.recording.headings[:, 0]))


def test_vectorial_unit_noise_of_one_turns_uniformly_on_half_a_circle():
    turns = _lone_turns("vectorial-unit", 1.0, 4000)
    assert np.abs(turns).max() <= math.pi / 2 + 1e-12
    result = stats.kstest(turns, stats.uniform(loc=-math.pi / 2, scale=math.pi).cdf)
    assert result.pvalue > 1e-3, result


@pytest.mark.parametrize("eta", [0.3, 2.5])
def test_vectorial_turns_follow_their_analytic_law(eta):
    """A lone drone's m is its heading: the turn is the angle of (1, 0) + eta xi, xi uniform.

    Its CDF: P(turn <= t) is the measure of the directions phi with
    atan2(eta sin phi, 1 + eta cos phi) <= t, computed on a fine grid of phi.
    """
    turns = _lone_turns("vectorial", eta, 4000, seed=1)
    phi = np.linspace(-math.pi, math.pi, 200_001)
    law = np.sort(np.arctan2(eta * np.sin(phi), 1 + eta * np.cos(phi)))

    def cdf(t: np.ndarray) -> np.ndarray:
        return np.searchsorted(law, t, side="right") / law.size

    result = stats.kstest(turns, cdf)
    assert result.pvalue > 1e-3, result


def test_angular_turns_are_uniform_on_the_noise_interval():
    turns = _lone_turns("angular", 1.2, 4000, seed=2)
    result = stats.kstest(turns, stats.uniform(loc=-0.6, scale=1.2).cdf)
    assert result.pvalue > 1e-3, result


@pytest.mark.parametrize("noise_model", MODELS)
def test_a_lone_drone_counting_itself_keeps_its_heading_plus_noise(noise_model):
    params = AlignmentParams(agents=1, informed=0, box=50.0, noise=0.0, include_self=True,
                             noise_model=noise_model, k_alpha=1.0, k_beta=1.0)  # fmt: skip
    start = run_trial(params, RunParams(threshold=None, max_steps=0), seed=4).final.headings
    r = run_trial(params, RunParams(threshold=None, max_steps=30), seed=4)
    assert angle_error(r.final.headings, start) < 1e-14
    noisy = AlignmentParams(agents=1, informed=0, box=50.0, noise=0.4, include_self=True,
                            noise_model=noise_model, k_alpha=1.0, k_beta=1.0)  # fmt: skip
    counted = _lone_turns_of(noisy)
    plain = _lone_turns_of(
        AlignmentParams(**{**noisy.__dict__, "include_self": False})  # the same draws
    )
    np.testing.assert_allclose(counted, plain, atol=1e-12)


def _lone_turns_of(params: AlignmentParams) -> np.ndarray:
    r = run_trial(params, RunParams(threshold=None, max_steps=50, record_every=1), seed=5)
    assert r.recording is not None
    return oracle.wrap_angle(np.diff(r.recording.headings[:, 0]))


def test_two_drones_counting_themselves_align_where_plain_ones_swap():
    x = np.array([0.0, 0.5])
    y = np.array([0.0, 0.0])
    th = np.array([0.3, 1.1])
    args = (x, y, th, np.zeros(2, bool), np.zeros(2), 0.0, 1.0, 0.0, (1.0, 1.0, 1.0), 1)
    _, _, swapped = kernel_steps(*args)
    np.testing.assert_allclose(swapped, [1.1, 0.3], atol=1e-15)
    _, _, aligned = kernel_steps(*args, include_self=True)
    np.testing.assert_allclose(aligned, [0.7, 0.7], atol=1e-15)


def test_bad_variants_are_refused_in_one_line():
    with pytest.raises(ValueError, match=r"^noise_model: got 'gaussian', must be one of angular"):
        AlignmentParams(noise_model="gaussian")
    with pytest.raises(ValueError, match=r"^include_self: got 1, must be true or false"):
        AlignmentParams(include_self=1)  # type: ignore[arg-type]
