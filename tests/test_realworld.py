"""Real-world conditions of flights (docs/realworld.md; SPEC section 13).

Dynamics (a_max, omega_max, dt), faults (scheduled failures, hazard) and the
swarm metrics, against plain numpy oracles and networkx.
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from flocknav import navigation
from flocknav.cli import app
from flocknav.navigation import (
    FlightState,
    FlockingParams,
    Scenario,
    avoidance_scenario,
    navigation_scenario,
    run_flight,
)
from flocknav.params import RunParams
from flocknav.scenarios.paths import ConstantHeading
from flocknav.setups import build
from flocknav.swarm import algebraic_connectivity
from tests import oracle

runner = CliRunner()


def _same(a, b):
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.headings, b.headings)
    assert a.outcome() == b.outcome() or str(a.outcome()) == str(b.outcome())
    assert np.array_equal(a.series.layer_counts, b.series.layer_counts)
    assert np.array_equal(a.series.cross_track, b.series.cross_track)


def _open_flight(n=12, seed=3, steps=40):
    """A small open-plane flight (constant heading east) run ``steps`` steps."""
    scenario = Scenario(
        path=ConstantHeading(0.0),
        informed_start=(0.5, 0.5),
        start_region=(0.0, 0.0, 1.5, 1.5),
        max_steps=steps,
        laps=0,
    )
    return FlockingParams(agents=n), scenario


# --- defaults: bit for bit -------------------------------------------------------


@pytest.mark.parametrize("scenario", [navigation_scenario(), avoidance_scenario()])
def test_defaults_are_the_plain_flight_bit_for_bit(monkeypatch, scenario):
    """Explicit defaults, and the engine's conditions stages forced on at their defaults."""
    scenario = replace(scenario, max_steps=600)
    plain = run_flight(FlockingParams(), scenario, seed=4, trial=2)
    explicit = FlockingParams(a_max=math.inf, omega_max=math.pi, dt=1.0, hazard=0.0)
    _same(plain, run_flight(explicit, replace(scenario, failures=()), seed=4, trial=2))
    forced = functools.partial(navigation._conditions, force=True)
    monkeypatch.setattr(navigation, "_conditions", forced)
    general = run_flight(FlockingParams(), scenario, seed=4, trial=2)
    _same(plain, general)
    # Measuring the swarm metrics changes nothing else.
    measured = run_flight(FlockingParams(), replace(scenario, swarm_metrics=True), seed=4, trial=2)
    assert np.array_equal(plain.positions, measured.positions)
    assert plain.min_distance == measured.min_distance
    assert plain.drone_collisions == measured.drone_collisions


def test_hazard_zero_is_no_hazard_bit_for_bit(monkeypatch):
    params, scenario = _open_flight(steps=60)
    params = replace(params, noise=0.3)
    plain = run_flight(params, scenario, seed=1)
    monkeypatch.setattr(navigation, "_conditions",
                        functools.partial(navigation._conditions, force=True))  # fmt: skip
    _same(plain, run_flight(replace(params, hazard=0.0), scenario, seed=1))


# --- dynamics --------------------------------------------------------------------


def _velocities(result, cap):
    """v(k) of every step from the snapshots (open plane): v(0) = cap along the heading."""
    x = result.recording.positions
    h = result.recording.headings
    v0 = cap * np.stack([np.cos(h[0]), np.sin(h[0])], axis=-1)
    return np.concatenate([v0[None], np.diff(x, axis=0)]), h


@settings(max_examples=25, deadline=None)
@given(
    a_max=st.floats(1e-3, 0.3),
    omega_max=st.floats(0.01, math.pi),
    dt=st.floats(0.1, 3.0),
    noise=st.floats(0.0, 2.0),
    n=st.integers(2, 12),
    seed=st.integers(0, 1000),
    unbounded=st.sampled_from(["none", "a_max", "omega_max"]),
)
def test_dynamics_bounds_hold_at_every_step(a_max, omega_max, dt, noise, n, seed, unbounded):
    params, scenario = _open_flight(n=n, steps=30)
    a_max = math.inf if unbounded == "a_max" else a_max
    omega_max = math.pi if unbounded == "omega_max" else omega_max
    params = replace(params, a_max=a_max, omega_max=omega_max, dt=dt, noise=noise)
    r = run_flight(params, scenario, seed=seed, record_every=1)
    v, h = _velocities(r, min(params.speed, params.v_max))
    change = np.hypot(*np.moveaxis(np.diff(v, axis=0), -1, 0))
    assert (change <= a_max * dt + 1e-12).all()
    turn = np.abs(oracle.wrap_angle(np.diff(h, axis=0)))
    assert (turn <= omega_max + 1e-12).all()
    # The speed cap still holds.
    assert (np.hypot(v[..., 0], v[..., 1]) <= params.v_max + 1e-12).all()


def test_one_step_with_a_max_against_the_oracle():
    rng = np.random.default_rng(7)
    n = 10
    x, y = rng.uniform(0, 1.5, n), rng.uniform(0, 1.5, n)
    theta = rng.uniform(-math.pi, math.pi, n)
    params = FlockingParams(agents=n, noise=0.0, a_max=0.03, dt=0.5)
    scenario = replace(_open_flight(n=n)[1], max_steps=1)
    state = FlightState(np.column_stack([x, y]), theta, np.zeros(n, np.int64),
                        np.zeros(n, np.int64))  # fmt: skip
    r = run_flight(params, scenario, state=state, run=RunParams(threshold=None, max_steps=1))
    knows = np.arange(n) < params.informed
    xo, yo, _ = oracle.flocking_step(
        x, y, theta, knows, np.zeros(n, bool), np.zeros(n), np.zeros(n), 0.0, params.radius,
        params.speed, params.weights, (1.0, 1.0, 0.05, 0.7, 0.001, 1.0, 0.1), True, np.zeros(n),
    )  # fmt: skip
    desired = np.column_stack([xo - x, yo - y])
    cap = min(params.speed, params.v_max)
    v0 = cap * np.column_stack([np.cos(theta), np.sin(theta)])
    change = desired - v0
    size = np.hypot(*change.T)
    bound = params.a_max * params.dt
    scale = np.where(size > bound, bound / np.where(size > 0, size, 1.0), 1.0)
    v1 = v0 + change * scale[:, None]
    assert (size > bound).sum() >= 3  # the bound is at work
    np.testing.assert_allclose(r.positions, np.column_stack([x, y]) + v1, rtol=0, atol=1e-13)
    np.testing.assert_allclose(r.final.velocities, v1, rtol=0, atol=1e-13)


def test_flying_on_keeps_the_velocity():
    """Two halves with the final state's velocities are the whole flight."""
    params, scenario = _open_flight(steps=30)
    params = replace(params, noise=0.0, a_max=0.02, omega_max=0.3)
    whole = run_flight(params, scenario, seed=2)
    half = run_flight(params, replace(scenario, max_steps=15), seed=2)
    rest = run_flight(params, replace(scenario, max_steps=15), seed=2, state=half.final)
    np.testing.assert_allclose(rest.positions, whole.positions, rtol=0, atol=1e-12)


# --- faults ----------------------------------------------------------------------


def test_failed_drones_never_move_and_are_absent_for_the_others():
    """A drone failed at step 0, with no noise: the others fly as if it were not there."""
    params, scenario = _open_flight(n=12, steps=40)
    params = replace(params, noise=0.0)
    rng = np.random.default_rng(11)
    state = navigation.start_state(params, scenario, rng)
    gone = params.agents - 1  # a follower, so that the others keep their labels
    failed = run_flight(params, replace(scenario, failures=((gone, 0),)), state=state,
                        record_every=1)  # fmt: skip
    keep = np.arange(params.agents) != gone
    fewer = FlightState(state.positions[keep], state.headings[keep], state.target[keep],
                        state.arrivals[keep])  # fmt: skip
    alone = run_flight(replace(params, agents=params.agents - 1), scenario, state=fewer)
    assert (failed.recording.positions[:, gone] == state.positions[gone]).all()
    np.testing.assert_allclose(failed.positions[keep], alone.positions, rtol=0, atol=1e-10)
    assert failed.failed == 1 and failed.fail_step.tolist() == [-1] * 11 + [0]
    assert (failed.series.alive == 11).all()
    assert failed.series.layer_counts.sum(axis=1).tolist() == [11] * 41


def test_collisions_with_failed_drones_are_counted():
    """A drone that fails ahead of the flock: the pair-steps within safety, from snapshots."""
    params, scenario = _open_flight(n=10, steps=80)
    scenario = replace(scenario, failures=((0, 10), (3, 25)), safety=0.3)
    r = run_flight(replace(params, noise=0.05), scenario, seed=5, record_every=1)
    pos = r.recording.positions
    dead = np.zeros(pos.shape[:2], bool)
    for drone, step in scenario.failures:
        dead[step:, drone] = True
        assert (pos[step:, drone] == pos[step, drone]).all()
        assert r.fail_step[drone] == step
    d = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1)
    close = d < scenario.safety
    live = ~dead
    wreck = (close & live[:, :, None] & dead[:, None, :]).sum()
    pairs = np.triu(close & live[:, :, None] & live[:, None, :], k=1).sum()
    assert r.failed_collisions == wreck > 0
    assert r.drone_collisions == pairs
    assert r.failed == 2


def test_the_informed_drone_failing():
    params, scenario = build("navigate", {"fail_informed_at": 500, "max_steps": 800})
    assert scenario.failures == ((0, 500),)
    r = run_flight(params, scenario, seed=0, record_every=10)
    pos = r.recording.positions
    assert (pos[50:, 0] == pos[50, 0]).all()
    assert (pos[49, 0] != pos[50, 0]).any()
    assert r.followers == 0  # a failed informed drone leads nobody
    assert r.steps == 800  # it never finishes the lap


def test_hazard_one_fails_everyone_at_step_one():
    params, scenario = _open_flight(steps=20)
    scenario = replace(scenario, swarm_metrics=True)
    r = run_flight(replace(params, hazard=1.0), scenario, seed=0, record_every=1)
    assert (r.fail_step == 1).all()
    pos = r.recording.positions
    assert (pos[1:] == pos[1]).all() and (pos[1] != pos[0]).any()
    assert r.series.alive.tolist() == [12] + [0] * 20
    assert math.isnan(r.connectivity) and math.isnan(r.cohesion)


def test_hazard_fails_at_the_expected_rate():
    params, scenario = _open_flight(n=200, steps=50)
    r = run_flight(replace(params, hazard=0.02), scenario, seed=3)
    expect = 200 * (1 - 0.98**50)
    assert abs(r.failed - expect) < 4 * math.sqrt(200 * 0.64 * 0.36)
    steps = r.fail_step[r.fail_step >= 0]
    assert steps.min() >= 1 and steps.max() <= 50


# --- swarm metrics ---------------------------------------------------------------


def _graph(p, radius, box=None):
    d = p[None] - p[:, None]
    if box is not None:
        d -= box * np.round(d / box)
    d = np.hypot(d[..., 0], d[..., 1])
    g = nx.Graph()
    g.add_nodes_from(range(len(p)))
    g.add_edges_from(zip(*np.nonzero(np.triu((d > 0) & (d <= radius), 1)), strict=True))
    return g, d


@pytest.mark.parametrize("periodic", [False, True])
def test_swarm_metrics_against_numpy_and_networkx(periodic):
    if periodic:
        params = FlockingParams(agents=60, boundary="periodic", box=4.0, noise=0.5)
        scenario = Scenario(path=ConstantHeading(0.3), informed_start=(2.0, 2.0),
                            start_region=(0.0, 0.0, 4.0, 4.0), max_steps=60, laps=0)  # fmt: skip
        box = 4.0
    else:
        params, scenario = _open_flight(n=20, steps=60)
        box = None
    scenario = replace(scenario, swarm_metrics=True, failures=((3, 20), (5, 40)))
    r = run_flight(params, scenario, seed=8, record_every=1)
    s = r.series
    reach = max(params.radius, params.alignment_radius, params.r_att, scenario.safety)
    for k in range(0, 61, 7):
        live = ~np.isin(np.arange(params.agents), [d for d, t in scenario.failures if t <= k])
        p = r.recording.positions[k][live]
        g, d = _graph(p, params.radius, box)
        largest = max(len(c) for c in nx.connected_components(g))
        assert s.connectivity[k] == pytest.approx(largest / live.sum(), abs=1e-15)
        if box is None:
            centre = p.mean(axis=0)
            cohesion = np.hypot(*(p - centre).T).mean()
        else:
            t = 2 * np.pi * p / box
            centre = np.arctan2(np.sin(t).sum(0), np.cos(t).sum(0)) / (2 * np.pi) % 1.0 * box
            e = p - centre
            e -= box * np.round(e / box)
            cohesion = np.hypot(*e.T).mean()
        assert s.cohesion[k] == pytest.approx(cohesion, rel=1e-12)
        pair = d[np.triu_indices(len(p), 1)]
        pair = pair[pair <= reach]
        assert s.separation[k] == pytest.approx(pair.min() if pair.size else math.inf, rel=1e-12)
        assert s.alive[k] == live.sum()
    assert r.cohesion_mean == pytest.approx(np.mean(s.cohesion))
    assert (r.cohesion, r.connectivity) == (s.cohesion[-1], s.connectivity[-1])
    assert r.connectivity_min == np.min(s.connectivity)
    assert r.min_distance == pytest.approx(np.min(s.separation), rel=1e-15)


def test_algebraic_connectivity_against_networkx():
    rng = np.random.default_rng(0)
    for n, side, box in [(15, 2.0, None), (30, 3.0, 3.0), (12, 6.0, None)]:
        p = rng.uniform(0, side, (n, 2))
        g, _ = _graph(p, 1.0, box)
        want = sorted(nx.laplacian_spectrum(g))[1]
        assert algebraic_connectivity(p, 1.0, box) == pytest.approx(want, abs=1e-9)
        if nx.is_connected(g):
            assert want == pytest.approx(nx.algebraic_connectivity(g, method="tracemin_lu"),
                                         abs=1e-6)  # fmt: skip
    frames = rng.uniform(0, 2, (4, 10, 2))
    assert algebraic_connectivity(frames, 1.0).shape == (4,)


# --- bad input -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (["--a-max", "0"], "a_max"),
        (["--a-max", "-1"], "a_max"),
        (["--a-max", "nan"], "a_max"),
        (["--omega-max", "0"], "omega_max"),
        (["--omega-max", "3.2"], "omega_max"),
        (["--dt", "0"], "dt"),
        (["--dt", "-0.5"], "dt"),
        (["--hazard", "1.5"], "hazard"),
        (["--hazard", "-0.1"], "hazard"),
        (["--failures", "3:-1"], "failures"),
        (["--failures", "3:99999"], "failures"),
        (["--failures", "15:10"], "failures"),
        (["--failures", "3:10,3:20"], "failures"),
        (["--failures", "three"], "failures"),
        (["--fail-informed-at", "-1"], "fail_informed_at"),
        (["--fail-informed-at", "6000"], "fail_informed_at"),
        (["--fail-informed-at", "5", "--informed", "0"], "fail_informed_at"),
    ],
)
def test_cli_bad_inputs_exit_2_with_one_line(args, name):
    result = runner.invoke(app, ["navigate", "--trials", "1", "--quiet", *args])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {name}"), result.stderr
    assert "Traceback" not in result.output


def test_cli_fail_informed_runs():
    result = runner.invoke(app, ["navigate", "--trials", "2", "--quiet", "--json",
                                 "--fail-informed-at", "500", "--max-steps", "700",
                                 "--a-max", "0.05", "--omega-max", "1"])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert '"failed": 2' in result.stdout
