"""Real-world conditions of 3D flights (docs/realworld.md "In 3D", docs/3d.md; SPEC 10, 13).

1. Defaults bit for bit: explicit defaults, and the 3D kernel's conditions
   stages forced on at their defaults (tests/test_3d_flights.py covers the
   plain flight itself).
2. Planar consistency: a noise-free 3D flight in z = 0 with every condition
   but the sensing noise (dynamics, failures, hazard, swarm metrics, loss,
   delay, the nearest K) equals the 2D flight with them, to 1e-12 (the 2D
   conditions are checked against their oracles in tests/test_realworld.py
   and tests/test_radio.py).
3. Dynamics: the a_max and omega_max bounds at every step (property test),
   one step against a numpy oracle, flying on.
4. Faults, 5. swarm metrics (numpy, networkx), 6. radio (total loss, a delay
   and loss against a numpy oracle given the engine's own loss decisions,
   sigma 0, the sensing noise's law), 7. N controllers (flocknav.control in
   3D) flown drone by drone against the engine to 1e-12 (with the radio, and
   with a_max and omega_max binding often), 8. bad input and the command
   line.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import replace

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from typer.testing import CliRunner

from flocknav import navigation
from flocknav.cli import app
from flocknav.control import (
    DroneConfig,
    DroneState,
    Message,
    Mission,
    announce,
    received,
    step,
)
from flocknav.navigation import (
    FlightState,
    FlockingParams,
    Scenario,
    avoidance_scenario,
    initial_flock,
    navigation_scenario,
    run_flight,
    start_state,
)
from flocknav.params import RunParams, layer_weights
from flocknav.scenarios import (
    ConstantHeading,
    Cylinder,
    Disc,
    Sphere,
    Waypoints,
    ground,
    helix,
    wall,
    wall3d,
)
from flocknav.setups import build
from flocknav.simulate import trial_seed
from flocknav.swarm import algebraic_connectivity
from tests import oracle
from tests.test_3d_flights import _cap, _compare, _lift, _lift_scenario, oracle_step
from tests.test_control import angle_between, fly_controllers
from tests.test_radio import engine_mask

runner = CliRunner()
TOL = 1e-12
OFF = {"a_max": math.inf, "omega_max": math.pi, "dt": 1.0, "hazard": 0.0, "p_loss": 0.0,
       "delay": 0, "max_neighbours": None, "sigma_pos": 0.0, "sigma_heading": 0.0}  # fmt: skip


def _same(a, b):
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.headings, b.headings)
    assert str(a.outcome()) == str(b.outcome())
    assert np.array_equal(a.series.layer_counts, b.series.layer_counts)
    assert np.array_equal(a.series.cross_track, b.series.cross_track)
    assert (a.following == b.following).all()


def _run(params, scenario, steps, seed=2, trial=5, state=None):
    run = RunParams(threshold=None, max_steps=steps, record_every=1)
    return run_flight(params, scenario, seed=seed, trial=trial, run=run, state=state)


def _open3(n=12, steps=40, elevation=0.3):
    """A small flight in open space (a constant heading, climbing) of ``steps`` steps."""
    scenario = Scenario(
        path=ConstantHeading(0.0, elevation=elevation),
        informed_start=(0.5, 0.5, 0.5),
        start_region=(0.0, 0.0, 0.0, 1.5, 1.5, 1.5),
        max_steps=steps,
        laps=0,
    )
    return FlockingParams(agents=n, dim=3), scenario


PERIODIC = Scenario(
    path=ConstantHeading(0.7, elevation=0.4),
    informed_start=(2.0, 2.0, 2.0),
    start_region=(1.0, 1.0, 1.0, 3.0, 3.0, 3.0),
    max_steps=400,
    laps=0,
)
PERIODIC_PARAMS = FlockingParams(dim=3, boundary="periodic", box=4.0, agents=30)


# --- 1. defaults: bit for bit ----------------------------------------------------------


@pytest.mark.parametrize("scenario", [navigation_scenario(3), avoidance_scenario(3)])
def test_defaults_are_the_plain_3d_flight_bit_for_bit(monkeypatch, scenario):
    scenario = replace(scenario, max_steps=300)
    params = FlockingParams(dim=3)
    plain = run_flight(params, scenario, seed=4, trial=2)
    explicit = replace(params, **OFF)
    assert not explicit.radio and not explicit.limited
    _same(plain, run_flight(explicit, replace(scenario, failures=()), seed=4, trial=2))
    monkeypatch.setattr(navigation, "_conditions",
                        functools.partial(navigation._conditions, force=True))  # fmt: skip
    general = run_flight(params, scenario, seed=4, trial=2)
    _same(plain, general)
    assert general.failed == 0 and (general.fail_step == -1).all()
    # Measuring the swarm metrics changes nothing else.
    measured = run_flight(params, replace(scenario, swarm_metrics=True), seed=4, trial=2)
    assert np.array_equal(plain.positions, measured.positions)
    assert (plain.min_distance, plain.drone_collisions) == (
        measured.min_distance,
        measured.drone_collisions,
    )
    assert plain.series.delivered is None and plain.messages_delivered == 0


def test_a_radio_that_changes_nothing_flies_the_ideal_3d_flight():
    """Radio on (K = N keeps every message): the whole 3D radio pipeline, to rounding."""
    params = FlockingParams(dim=3, noise=0.2)
    scenario = replace(navigation_scenario(3), max_steps=300)
    ideal = _run(params, scenario, 300)
    radio = _run(replace(params, max_neighbours=params.agents), scenario, 300)
    err = oracle.rounded_position_error(radio.recording.positions, ideal.recording.positions, 0.0)
    assert err.max() < TOL
    assert (radio.recording.layers == ideal.recording.layers).all()
    assert radio.messages_lost == 0 and radio.messages_delivered > 0


# --- 2. planar consistency with the 2D conditions ----------------------------------------

CONDITIONS = FlockingParams(noise=0.0, a_max=0.01, omega_max=0.4, dt=0.7, hazard=0.002,
                            p_loss=0.3, delay=2, max_neighbours=5)  # fmt: skip
AVOID = replace(avoidance_scenario(), obstacles=(wall(13.0), Disc((8.0, 3.0), 1.0)),
                swarm_metrics=True, failures=((4, 50), (7, 0)))  # fmt: skip
AVOID3 = (wall3d(13.0), Cylinder((8.0, 3.0), 1.0))
PLANAR_BOX = Scenario(path=ConstantHeading(0.7), informed_start=(2.0, 2.0),
                      start_region=(1.0, 1.0, 3.0, 3.0), max_steps=400, laps=0,
                      swarm_metrics=True, failures=((3, 30),))  # fmt: skip
PLANAR = {
    "avoid": (CONDITIONS, AVOID, AVOID3),
    "avoid-regulation-off": (replace(CONDITIONS, regulation=False), AVOID, AVOID3),
    "no-radio": (replace(CONDITIONS, p_loss=0.0, delay=0, max_neighbours=None), AVOID, AVOID3),
    "navigation-radio": (
        FlockingParams(noise=0.0, p_loss=0.2, delay=1, max_neighbours=4),
        replace(navigation_scenario(), max_steps=500),
        (),
    ),
    "periodic": (replace(CONDITIONS, boundary="periodic", box=4.0, agents=20), PLANAR_BOX, ()),
    "periodic-hops-3": (
        replace(
            CONDITIONS,
            boundary="periodic",
            box=4.0,
            agents=20,
            omega_max=0.05,
            a_max=0.2,
            p_loss=0.5,
            delay=0,
            max_neighbours=3,
            hops=3,
            hop_weights=(50.0, 16.0, 4.0, 1.0),
        ),
        PLANAR_BOX,
        (),
    ),
}


@pytest.mark.parametrize("case", list(PLANAR))
def test_a_planar_flight_with_the_conditions_equals_the_2d_flight(case):
    p2, s2, obstacles3 = PLANAR[case]
    s3 = _lift_scenario(s2, obstacles3)
    state = start_state(p2, s2, np.random.default_rng(5))
    r2 = run_flight(p2, s2, state=state, seed=1)
    r3 = run_flight(replace(p2, dim=3), s3, state=_lift(state), seed=1)
    _compare(r2, r3)
    for name in ("failed", "failed_collisions", "messages_delivered", "messages_lost"):
        assert getattr(r3, name) == getattr(r2, name), name
    assert (r3.fail_step == r2.fail_step).all()
    for name in ("cohesion", "connectivity", "cohesion_mean", "connectivity_min", "duration"):
        a, b = getattr(r2, name), getattr(r3, name)
        assert (math.isnan(a) and math.isnan(b)) or abs(a - b) <= TOL, name
    if p2.radio:
        assert (r3.series.delivered == r2.series.delivered).all()
        assert (r3.series.lost == r2.series.lost).all() and r3.messages_lost > 0
    if s2.swarm_metrics:
        for name in ("cohesion", "connectivity", "separation"):
            np.testing.assert_allclose(getattr(r3.series, name), getattr(r2.series, name),
                                       rtol=0, atol=TOL)  # fmt: skip
    if p2.limited:
        np.testing.assert_allclose(r3.final.velocities[:, :2], r2.final.velocities, rtol=0,
                                   atol=TOL)  # fmt: skip
        assert (r3.final.velocities[:, 2] == 0.0).all()
    if p2.hazard > 0 or s2.failures:
        assert r2.failed > 0  # (the hazard and the schedule are at work)


# --- 3. dynamics ----------------------------------------------------------------------


def _velocities(result, cap):
    """v(k) of every step from the snapshots (open space): v(0) = cap along the heading."""
    x = result.recording.positions
    e = result.recording.headings
    return np.concatenate([cap * e[:1], np.diff(x, axis=0)]), e


@settings(max_examples=20, deadline=None)
@given(
    a_max=st.floats(1e-3, 0.3),
    omega_max=st.floats(0.01, math.pi),
    dt=st.floats(0.1, 3.0),
    noise=st.floats(0.0, 2.0),
    n=st.integers(2, 12),
    seed=st.integers(0, 1000),
    unbounded=st.sampled_from(["none", "a_max", "omega_max"]),
)
def test_dynamics_bounds_hold_at_every_step_in_3d(a_max, omega_max, dt, noise, n, seed,
                                                 unbounded):  # fmt: skip
    params, scenario = _open3(n=n, steps=30)
    a_max = math.inf if unbounded == "a_max" else a_max
    omega_max = math.pi if unbounded == "omega_max" else omega_max
    params = replace(params, a_max=a_max, omega_max=omega_max, dt=dt, noise=noise)
    r = run_flight(params, scenario, seed=seed, record_every=1)
    v, e = _velocities(r, min(params.speed, params.v_max))
    change = np.linalg.norm(np.diff(v, axis=0), axis=-1)
    assert (change <= a_max * dt + 1e-12).all()
    assert (angle_between(e[:-1], e[1:]) <= omega_max + 1e-12).all()
    assert (np.linalg.norm(v, axis=-1) <= params.v_max + 1e-12).all()  # the speed cap holds
    np.testing.assert_allclose(np.linalg.norm(e, axis=-1), 1.0, rtol=0, atol=1e-12)


def test_the_bounds_bind_and_alpha_drones_obey_them():
    params, scenario = _open3(n=10, steps=60, elevation=1.2)  # the leader must climb steeply
    r = run_flight(replace(params, omega_max=0.02, a_max=0.004), scenario, seed=3, record_every=1)
    v, e = _velocities(r, min(params.speed, params.v_max))
    turn = angle_between(e[:-1], e[1:])
    assert np.isclose(turn[:, 0], 0.02, rtol=0, atol=1e-12).sum() >= 5  # the informed drone
    change = np.linalg.norm(np.diff(v, axis=0), axis=-1)
    assert np.isclose(change, 0.004, rtol=0, atol=1e-12).sum() >= 10


def _clamp(vd, o, e, dv_max, omega_max):
    """The 3D dynamics in numpy: the straight line to v_des by dv_max, then the turn cut."""
    change = vd - o
    size = np.linalg.norm(change, axis=1)
    scale = np.where(size > dv_max, dv_max / np.where(size > 0, size, 1.0), 1.0)
    v1 = o + change * scale[:, None]
    speed = np.linalg.norm(o, axis=1)
    r = np.where(speed[:, None] > 0, o / np.where(speed > 0, speed, 1.0)[:, None], e)
    angle = angle_between(r, v1)
    q = v1 - (v1 * r).sum(1)[:, None] * r
    q /= np.linalg.norm(q, axis=1)[:, None]
    cut = np.linalg.norm(v1, axis=1)[:, None] * (np.cos(omega_max) * r + np.sin(omega_max) * q)
    over = angle > omega_max
    return np.where(over[:, None], cut, v1), size > dv_max, over


def test_one_step_with_a_max_and_omega_max_against_the_oracle():
    rng = np.random.default_rng(7)
    n = 12
    x = rng.uniform(0.0, 1.5, (n, 3))
    e = rng.normal(size=(n, 3))
    e /= np.linalg.norm(e, axis=1)[:, None]
    vel = 0.1 * rng.normal(size=(n, 3))
    vel[3] = 0.0  # the turn is measured from the heading
    vel[0] = (0.02, -0.02, 0.0)  # the informed drone, square to its waypoint's direction
    params = FlockingParams(agents=n, dim=3, noise=0.0, a_max=0.12, omega_max=0.15, dt=0.5)
    scenario = Scenario(path=Waypoints(((5.0, 5.0, 5.0), (9.0, 0.0, 0.0))),
                        informed_start=(0.5, 0.5, 0.5),
                        start_region=(0.0, 0.0, 0.0, 1.5, 1.5, 1.5), max_steps=1)  # fmt: skip
    zeros = np.zeros(n, np.int64)
    state = FlightState(x, e, zeros, zeros, vel)
    r = run_flight(params, scenario, state=state, run=RunParams(threshold=None, max_steps=1))
    want_x, _ = oracle_step(params, scenario, state, np.random.default_rng(0))
    v, cut, turned = _clamp(want_x - x, vel, e, params.a_max * params.dt, params.omega_max)
    assert cut.sum() >= 3 and turned.sum() >= 3 and turned[0]  # the bounds at work, alpha too
    np.testing.assert_allclose(r.positions, x + v, rtol=0, atol=1e-13)
    np.testing.assert_allclose(r.final.velocities, v, rtol=0, atol=1e-13)
    np.testing.assert_allclose(r.headings, v / np.linalg.norm(v, axis=1)[:, None], rtol=0,
                               atol=1e-13)  # fmt: skip


def test_an_exactly_opposite_turn_goes_counter_clockwise_about_z():
    from flocknav.kernels import space3d

    om = 0.3
    args = (True, om, math.cos(om), math.sin(om))
    v = space3d.bounded_velocity3((-0.1, 0.0, 0.0), (0.1, 0.0, 0.0), (1.0, 0.0, 0.0), math.inf,
                                  *args)  # fmt: skip
    np.testing.assert_allclose(v[:3], (0.1 * math.cos(om), 0.1 * math.sin(om), 0.0), atol=1e-16)
    up = space3d.bounded_velocity3((0.0, 0.0, -0.1), (0.0, 0.0, 0.1), (0.0, 0.0, 1.0), math.inf,
                                   *args)  # fmt: skip
    assert abs(angle_between(np.array(up[:3]), np.array([0.0, 0.0, 1.0])) - om) < 1e-15
    assert up[3] and abs(np.linalg.norm(up[:3]) - 0.1) < 1e-16


def test_flying_on_keeps_the_velocity_in_3d():
    """Two halves with the final state's velocities are the whole flight."""
    params, scenario = _open3(steps=30)
    params = replace(params, noise=0.0, a_max=0.02, omega_max=0.3)
    whole = run_flight(params, scenario, seed=2)
    half = run_flight(params, replace(scenario, max_steps=15), seed=2)
    assert half.final.velocities.shape == (params.agents, 3)
    rest = run_flight(params, replace(scenario, max_steps=15), seed=2, state=half.final)
    np.testing.assert_allclose(rest.positions, whole.positions, rtol=0, atol=1e-12)


# --- 4. faults ------------------------------------------------------------------------


def test_failed_drones_never_move_and_are_absent_for_the_others_in_3d():
    """A drone failed at step 0, with no noise: the others fly as if it were not there."""
    params, scenario = _open3(n=12, steps=40)
    params = replace(params, noise=0.0)
    state = start_state(params, scenario, np.random.default_rng(11))
    gone = params.agents - 1
    failed = run_flight(params, replace(scenario, failures=((gone, 0),)), state=state,
                        record_every=1)  # fmt: skip
    keep = np.arange(params.agents) != gone
    fewer = FlightState(state.positions[keep], state.headings[keep], state.target[keep],
                        state.arrivals[keep])  # fmt: skip
    alone = run_flight(replace(params, agents=params.agents - 1), scenario, state=fewer)
    assert (failed.recording.positions[:, gone] == state.positions[gone]).all()
    assert (failed.recording.headings[:, gone] == state.headings[gone]).all()
    np.testing.assert_allclose(failed.positions[keep], alone.positions, rtol=0, atol=1e-10)
    assert failed.followers == alone.followers and not failed.following[gone]
    assert failed.failed == 1 and failed.fail_step.tolist() == [-1] * 11 + [0]
    assert (failed.series.alive == 11).all()
    assert failed.series.layer_counts.sum(axis=1).tolist() == [11] * 41
    assert failed.final.failed.tolist() == [False] * 11 + [True]
    # Flying on from the final state keeps it failed.
    on = run_flight(params, scenario, state=failed.final)
    assert (on.positions[gone] == failed.positions[gone]).all()
    assert on.failed == 1 and on.fail_step[gone] == 0


def test_collisions_with_failed_drones_are_counted_in_3d():
    params, scenario = _open3(n=10, steps=80)
    scenario = replace(scenario, failures=((0, 10), (3, 25)), safety=0.3)
    r = run_flight(replace(params, noise=0.05), scenario, seed=5, record_every=1)
    pos = r.recording.positions
    dead = np.zeros(pos.shape[:2], bool)
    for drone, when in scenario.failures:
        dead[when:, drone] = True
        assert (pos[when:, drone] == pos[when, drone]).all()
        assert r.fail_step[drone] == when
    d = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1)
    close = d < scenario.safety
    live = ~dead
    assert r.failed_collisions == (close & live[:, :, None] & dead[:, None, :]).sum() > 0
    assert r.drone_collisions == np.triu(close & live[:, :, None] & live[:, None, :], 1).sum()
    assert r.failed == 2


def test_the_informed_drone_failing_in_3d():
    params, scenario = build("navigate", {"dim": 3, "fail_informed_at": 200, "max_steps": 400})
    assert scenario.failures == ((0, 200),)
    r = run_flight(params, scenario, seed=0, record_every=10)
    pos = r.recording.positions
    assert (pos[20:, 0] == pos[20, 0]).all() and (pos[19, 0] != pos[20, 0]).any()
    assert r.followers == 0  # a failed informed drone leads nobody
    assert r.steps == 400  # it never finishes the lap
    assert (r.recording.layers[21:] != 1).all()  # nobody is alpha any more


def test_hazard_one_fails_everyone_at_step_one_in_3d():
    params, scenario = _open3(steps=20)
    scenario = replace(scenario, swarm_metrics=True)
    r = run_flight(replace(params, hazard=1.0), scenario, seed=0, record_every=1)
    assert (r.fail_step == 1).all()
    pos = r.recording.positions
    assert (pos[1:] == pos[1]).all() and (pos[1] != pos[0]).any()
    assert r.series.alive.tolist() == [12] + [0] * 20
    assert math.isnan(r.connectivity) and math.isnan(r.cohesion)


def test_hazard_fails_at_the_expected_rate_in_3d():
    params, scenario = _open3(n=200, steps=50)
    r = run_flight(replace(params, hazard=0.02), scenario, seed=3)
    expect = 200 * (1 - 0.98**50)
    assert abs(r.failed - expect) < 4 * math.sqrt(200 * 0.64 * 0.36)
    when = r.fail_step[r.fail_step >= 0]
    assert when.min() >= 1 and when.max() <= 50


# --- 5. swarm metrics -------------------------------------------------------------------


def _graph(p, radius, box=None):
    d = p[None] - p[:, None]
    if box is not None:
        d -= box * np.round(d / box)
    d = np.linalg.norm(d, axis=-1)
    g = nx.Graph()
    g.add_nodes_from(range(len(p)))
    g.add_edges_from(zip(*np.nonzero(np.triu((d > 0) & (d <= radius), 1)), strict=True))
    return g, d


@pytest.mark.parametrize("periodic", [False, True])
def test_swarm_metrics_against_numpy_and_networkx_in_3d(periodic):
    if periodic:
        params, scenario, box = replace(PERIODIC_PARAMS, noise=0.5), PERIODIC, 4.0
        scenario = replace(scenario, start_region=(0.0, 0.0, 0.0, 4.0, 4.0, 4.0), max_steps=60)
    else:
        (params, scenario), box = _open3(n=20, steps=60), None
    scenario = replace(scenario, swarm_metrics=True, failures=((3, 20), (5, 40)))
    r = run_flight(params, scenario, seed=8, record_every=1)
    s = r.series
    reach = max(params.radius, params.alignment_radius, params.r_att, scenario.safety)
    for k in range(0, 61, 6):
        live = ~np.isin(np.arange(params.agents), [d for d, t in scenario.failures if t <= k])
        p = r.recording.positions[k][live]
        g, d = _graph(p, params.radius, box)
        largest = max(len(c) for c in nx.connected_components(g))
        assert s.connectivity[k] == pytest.approx(largest / live.sum(), abs=1e-15)
        if box is None:
            e = p - p.mean(axis=0)
        else:  # the circular mean per axis, and minimum images
            t = 2 * np.pi * p / box
            centre = np.arctan2(np.sin(t).sum(0), np.cos(t).sum(0)) / (2 * np.pi) % 1.0 * box
            e = p - centre
            e -= box * np.round(e / box)
        assert s.cohesion[k] == pytest.approx(np.linalg.norm(e, axis=1).mean(), rel=1e-12)
        pair = d[np.triu_indices(len(p), 1)]
        pair = pair[pair <= reach]
        assert s.separation[k] == pytest.approx(pair.min() if pair.size else math.inf, rel=1e-12)
        assert s.alive[k] == live.sum()
        lam2 = sorted(nx.laplacian_spectrum(g))[1]
        assert algebraic_connectivity(p, params.radius, box) == pytest.approx(lam2, abs=1e-9)
    assert r.cohesion_mean == pytest.approx(np.mean(s.cohesion))
    assert (r.cohesion, r.connectivity) == (s.cohesion[-1], s.connectivity[-1])
    assert r.connectivity_min == np.min(s.connectivity)
    assert r.min_distance == pytest.approx(np.min(s.separation), rel=1e-15)
    lam = algebraic_connectivity(r.recording.positions, params.radius, box)  # every snapshot
    assert lam.shape == (61,) and (lam >= -1e-9).all()


# --- 6. radio -----------------------------------------------------------------------------


@pytest.mark.parametrize("delay", [0, 2])
def test_total_loss_followers_fly_straight_in_3d(delay):
    """p_loss = 1: nobody hears anybody; a follower keeps its heading and feels no force."""
    params = FlockingParams(dim=3, noise=0.0, p_loss=1.0, delay=delay)
    scenario = replace(navigation_scenario(3), max_steps=120)
    r = _run(params, scenario, 120)
    moves = np.diff(r.recording.positions, axis=0)[:, params.informed :]
    e0 = r.recording.headings[0, params.informed :]
    speed = min(params.c_align * params.speed, params.v_max)
    assert np.abs(moves - speed * e0[None]).max() < 1e-14
    layers = r.recording.layers
    assert (layers[:, params.informed :] == 3).all() and (layers[:, 0] == 1).all()
    assert r.messages_delivered == 0 and r.messages_lost > 0
    if delay:
        assert (r.series.lost[:delay] == 0).all()  # nothing was sent yet


def test_the_loss_rate_is_p_loss_in_3d():
    params = FlockingParams(dim=3, agents=40, p_loss=0.3)
    r = _run(params, replace(navigation_scenario(3), max_steps=300), 300)
    total = r.messages_delivered + r.messages_lost
    assert total > 20_000
    assert abs(r.messages_lost / total - 0.3) < 4 * math.sqrt(0.3 * 0.7 / total)
    assert r.series.delivered.sum() == r.messages_delivered


def oracle_flight3(params, scenario, steps, arrive, delay, seed=0, trial=0):
    """The decentralised 3D flight, all drones at once in numpy, O(N^2) a step.

    Drone i sees drone j (j != i) only where ``arrive[k, i, j]``, and then as j
    was at step k - delay (nobody before step ``delay``): its position, heading
    and layer; layers are H - 1 rounds of "1 + the smallest layer received from
    within r", each from the senders' round before of step k - delay. A constant
    heading (no obstacles); the noise is the cap's (c, phi), drawn per drone in
    label order.
    """
    n = params.agents
    box = float(params.box or 0.0)
    rng = np.random.default_rng(trial_seed(seed, trial))
    x, e = initial_flock(params, scenario, rng)
    alpha = np.arange(n) < params.informed
    demanded = np.array(scenario.path.vector)
    weights = np.array(layer_weights(*params.weights))
    r_rep, r_att, speed, v_max = params.r_rep, params.r_att, params.speed, params.v_max
    far = params.hops + 1
    c_lo = -1.0 if params.noise >= 2 * math.pi else math.cos(params.noise / 2)
    eye = np.eye(n, dtype=bool)
    history = []
    positions, headings, layers = [x.copy()], [e.copy()], []
    for k in range(steps):
        link = arrive[k] & ~eye if k >= delay else np.zeros((n, n), bool)
        sx, se, slayers = history[k - delay] if k >= delay > 0 else (x, e, None)
        diff = x[:, None] - sx[None]  # x_i - x_j, receiver i (rows), sender j as sent
        if box:
            diff -= box * np.round(diff / box)
        d = np.linalg.norm(diff, axis=-1)
        near = link & (d > 0) & (d <= params.radius)
        rounds = [np.where(alpha, 1, far)]
        for r in range(1, params.hops):
            sent = (slayers if slayers is not None else rounds)[r - 1]
            best = np.where(near, sent[None], far).min(axis=1)
            rounds.append(np.where(alpha, 1, np.minimum(far, best + 1)))
        history.append((x, e, rounds))
        layers.append(rounds[-1])
        code = (slayers if slayers is not None else rounds)[-1]
        seen = link & (d > 0) & (d <= params.alignment_radius)
        s = (seen[..., None] * (weights[code][:, None] * se)[None]).sum(axis=1)
        size = np.linalg.norm(s, axis=1)
        u = np.where(size[:, None] > 0, s / np.where(size > 0, size, 1.0)[:, None], e)
        draws = [(rng.uniform(c_lo, 1.0), rng.uniform(0.0, 2 * math.pi)) for _ in range(n)]
        if params.noise:
            u = np.array([_cap(u[i], *draws[i]) for i in range(n)])
        with np.errstate(divide="ignore", invalid="ignore"):
            f = np.where(link & (d > 0) & (d <= r_rep), params.c_rep * (r_rep - d) / r_rep, 0.0)
            f += np.where(link & (d > r_rep) & (d <= r_att),
                          params.c_att * (r_rep - d) / (r_att - r_rep), 0.0)  # fmt: skip
            unit = np.where((d > 0)[..., None], diff / d[..., None], 0.0)
        v = params.c_align * speed * u + (f[..., None] * unit).sum(axis=1)
        norm = np.linalg.norm(v, axis=1)
        new = np.where(norm[:, None] > 0, v / np.where(norm > 0, norm, 1.0)[:, None], e)
        v = (
            v
            * np.where(norm > 0, np.minimum(norm, v_max) / np.where(norm > 0, norm, 1.0), 0.0)[
                :, None
            ]
        )
        for i in np.flatnonzero(alpha):
            a = _cap(demanded, *draws[i]) if params.noise else demanded
            v[i] = min(speed, v_max) * a
            new[i] = a
        x = x + v
        if box:
            x = x % box
        e = new
        positions.append(x.copy())
        headings.append(e.copy())
    return np.array(positions), np.array(headings), np.array(layers)


ORACLE = {
    "open": (FlockingParams(dim=3, noise=0.3), replace(_open3(n=15, steps=200)[1])),
    "hops-3": (
        FlockingParams(dim=3, noise=0.1, hops=3, hop_weights=(50.0, 16.0, 4.0, 1.0)),
        _open3(n=15, steps=200)[1],
    ),
    "periodic": (replace(PERIODIC_PARAMS, noise=0.2), PERIODIC),
}


@pytest.mark.parametrize(("p_loss", "delay"), [(0.0, 2), (0.3, 1), (0.5, 3), (0.3, 0)])
@pytest.mark.parametrize("case", list(ORACLE))
def test_delay_and_loss_match_the_oracle_in_3d(case, p_loss, delay):
    params, scenario = ORACLE[case]
    params = replace(params, p_loss=p_loss, delay=delay)
    steps = 150
    r = _run(params, scenario, steps)
    arrive = engine_mask(params, scenario, steps, seed=2, trial=5)
    pos, head, layers = oracle_flight3(params, scenario, steps, arrive, delay, seed=2, trial=5)
    box = float(params.box or 0.0)
    assert oracle.rounded_position_error(r.recording.positions, pos, box).max() < 1e-11
    assert np.abs(r.recording.headings - head).max() < 1e-11
    assert (r.recording.layers[:steps] == layers).all()
    # The delay and the loss matter: the oracle without them is another flight.
    ideal = oracle_flight3(params, scenario, steps, np.ones_like(arrive), 0, seed=2, trial=5)
    assert np.abs(ideal[0] - pos).max() > 1e-6


@pytest.mark.parametrize("delay", [0, 3])
@pytest.mark.parametrize("space", ["open", "periodic", "small box"])
def test_keeping_every_message_without_lists_is_the_flight_with_them_in_3d(delay, space):
    """No nearest K and no sensing noise: the 3D receivers keep no lists of messages (one
    pass over the block, sums in another order); K = N keeps every message through them.
    (The small box has under 3 cells a side: every sender at its minimum image. In the
    open, the alignment's range is beyond r, so that the layers' range is not the radio's.)"""
    params = FlockingParams(dim=3, p_loss=0.25, delay=delay, noise=0.2, r_align=1.4)
    scenario = replace(navigation_scenario(3), max_steps=200)
    if space == "periodic":
        params = replace(PERIODIC_PARAMS, agents=40, p_loss=0.25, delay=delay, noise=0.2)
        scenario = replace(PERIODIC, max_steps=200)
    elif space == "small box":
        params = replace(PERIODIC_PARAMS, box=2.5, agents=25, p_loss=0.25, delay=delay)
        scenario = replace(PERIODIC, max_steps=200, informed_start=(1.25, 1.25, 1.25),
                           start_region=(0.25, 0.25, 0.25, 2.25, 2.25, 2.25))  # fmt: skip
    scenario = replace(scenario, failures=((3, 40), (0, 120)))  # (a follower, then the leader)
    a = _run(params, scenario, 200)
    b = _run(replace(params, max_neighbours=params.agents), scenario, 200)
    box = params.box if space != "open" else 0.0
    assert oracle.rounded_position_error(a.recording.positions, b.recording.positions,
                                         box).max() < TOL  # fmt: skip
    assert (a.recording.layers == b.recording.layers).all()
    assert (a.messages_delivered, a.messages_lost) == (b.messages_delivered, b.messages_lost)
    assert a.messages_lost > 0 and (a.recording.layers == 2).any()


def test_the_3d_range_test_without_lists_is_exact_at_the_edge():
    """Senders at distance R = 1 from a receiver at the origin, each where another grouping
    of d2's three terms would cross the range: the pass without lists (fastmath reassoc)
    decides each as the lists do, d2 summed x, y, z in order."""
    from flocknav.kernels.radio import _range_limit

    lim2 = _range_limit(1.0)
    rng = np.random.default_rng(7)
    edge, kept = [], []
    while len(edge) < 16:
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        sq = v * v
        ordered = (sq[0] + sq[1]) + sq[2]
        others = (sq[0] + (sq[1] + sq[2]), (sq[0] + sq[2]) + sq[1])
        if any((o <= lim2) != (ordered <= lim2) for o in others):
            edge.append(-v)  # (the receiver minus the sender is then v, exactly)
            kept.append(ordered <= lim2)
    assert 0 < sum(kept) < len(kept)  # both decisions are at stake
    n = len(edge) + 1
    x = np.vstack([np.zeros(3), edge])
    e = rng.normal(size=(n, 3))
    e /= np.linalg.norm(e, axis=1)[:, None]
    zeros = np.zeros(n, np.int64)
    state = FlightState(x, e, zeros, zeros, None)
    scenario = Scenario(path=Waypoints(((5.0, 5.0, 5.0), (9.0, 0.0, 0.0))),
                        informed_start=(0.0, 0.0, 0.0),
                        start_region=(-1.0, -1.0, -1.0, 1.0, 1.0, 1.0), max_steps=1)  # fmt: skip
    params = FlockingParams(agents=n, dim=3, noise=0.0, p_loss=1e-300)  # (loss never drawn)
    run = RunParams(threshold=None, max_steps=1)
    free = run_flight(params, scenario, state=state, run=run)
    lists = run_flight(replace(params, max_neighbours=n), scenario, state=state, run=run)
    assert free.messages_delivered == lists.messages_delivered
    assert free.messages_lost == lists.messages_lost == 0


def test_sensing_noise_zero_is_no_sensing_noise_bit_for_bit_in_3d():
    scenario = replace(navigation_scenario(3), max_steps=200)
    # (K = N keeps every message, through the lists of messages that sensing noise needs)
    lossy = FlockingParams(dim=3, p_loss=0.25, delay=1, max_neighbours=FlockingParams().agents)
    # (sigma 0 is the default: the noisy branch is run with noise that vanishes in rounding)
    explicit = replace(lossy, sigma_pos=1e-300, sigma_heading=1e-300)
    a, b = _run(lossy, scenario, 200), _run(explicit, scenario, 200)
    assert np.array_equal(a.recording.positions, b.recording.positions)
    assert np.array_equal(a.recording.headings, b.recording.headings)
    assert np.array_equal(a.recording.layers, b.recording.layers)
    assert (a.messages_delivered, a.messages_lost) == (b.messages_delivered, b.messages_lost)


def test_the_3d_sensing_noise_has_its_law():
    """Position: N(0, sigma^2) on each axis; heading: tilted by |N(0, sigma_h^2)| uniformly."""
    sent = Message(0, 1.0, 2.0, 0.6, 0.8, 1, 3.0, 0.0)
    got = [received(sent, 12345, k, i, 0.1, 0.2) for k in range(40) for i in range(1, 101)]
    z = np.array([[m.x - 1.0, m.y - 2.0, m.z - 3.0] for m in got]) / 0.1
    for a in range(3):
        assert stats.kstest(z[:, a], "norm").pvalue > 1e-3
    assert abs(np.corrcoef(z.T)[0, 2]) < 0.1
    e = np.array([[m.u, m.v, m.w] for m in got])
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 1.0, rtol=0, atol=1e-14)
    tilt = angle_between(e, np.array([0.6, 0.8, 0.0]))
    assert stats.kstest(tilt / 0.2, stats.halfnorm.cdf).pvalue > 1e-3
    # The tilt's direction, about the sent heading, is uniform.
    t1 = np.array([0.0, 0.0, 1.0])
    t2 = np.cross([0.6, 0.8, 0.0], t1)
    side = np.arctan2(e @ t2, e @ t1)
    assert stats.kstest(side, stats.uniform(-math.pi, 2 * math.pi).cdf).pvalue > 1e-3


def test_sensing_noise_reaches_the_3d_flight():
    scenario = replace(navigation_scenario(3), max_steps=100)
    plain = _run(FlockingParams(dim=3, noise=0.0, max_neighbours=15), scenario, 100)
    for noisy in (dict(sigma_pos=0.01), dict(sigma_heading=0.01)):
        r = _run(FlockingParams(dim=3, noise=0.0, **noisy), scenario, 100)
        assert np.abs(r.recording.positions - plain.recording.positions).max() > 1e-6


# --- 7. the controller in 3D against the engine --------------------------------------------


CITY = replace(
    avoidance_scenario(3),
    obstacles=(Cylinder((6.0, 1.0), 1.0), Sphere((9.0, 0.0, 5.5), 1.0), ground(3.5),
               wall3d(heading=None)),
    max_steps=300,
)  # fmt: skip
SPIRAL_PATH = helix(center=(2.0, 0.0), radius=2.0, altitude=1.0, turns=1.0)
SPIRAL = Scenario(
    path=SPIRAL_PATH,
    informed_start=SPIRAL_PATH.points[0],
    max_steps=300,
    laps=0,
    start_region=(*(c - 0.8 for c in SPIRAL_PATH.points[0]),
                  *(c + 0.8 for c in SPIRAL_PATH.points[0])),
)  # fmt: skip
IDEAL = {
    "navigation": (FlockingParams(dim=3), navigation_scenario(3)),
    "avoid-regulation-on": (FlockingParams(dim=3), avoidance_scenario(3)),
    "avoid-regulation-off": (FlockingParams(dim=3, regulation=False), avoidance_scenario(3)),
    "city-along-surfaces": (FlockingParams(dim=3, noise=0.3), CITY),
    "city-regulation-off": (FlockingParams(dim=3, regulation=False), CITY),
    "hops-3": (FlockingParams(dim=3, hops=3, hop_weights=(50.0, 16.0, 4.0, 1.0)),
               navigation_scenario(3)),
    "helix-open-path": (FlockingParams(dim=3, informed=2), SPIRAL),
    "periodic": (PERIODIC_PARAMS, PERIODIC),
}  # fmt: skip


def _agree(pos, head, layers, rec, box, steps):
    assert rec.positions.shape == pos.shape  # (no path ended the flight early)
    assert oracle.rounded_position_error(pos, rec.positions, box).max() < TOL
    assert np.abs(head - rec.headings).max() < TOL
    assert (layers == rec.layers[:steps]).all()


@pytest.mark.parametrize("case", list(IDEAL))
def test_3d_controllers_fly_the_engines_flight(case):
    params, scenario = IDEAL[case]
    steps = 250
    rec = _run(params, scenario, steps, seed=3, trial=1).recording
    pos, head, layers = fly_controllers(params, scenario, steps, seed=3, trial=1)
    _agree(pos, head, layers, rec, float(params.box or 0.0), steps)
    if case.startswith(("avoid", "city")):
        assert (rec.flags[:steps] >= 2).any()  # drones detected an obstacle
    if case == "hops-3":
        assert (layers == 3).any() and (layers == 4).any()
    if case == "periodic":
        assert (np.abs(np.diff(rec.positions, axis=0)) > 1.0).any()  # wrapped round
    if case.startswith("helix"):
        assert np.ptp(rec.positions[:, 0, 2]) > 0.5  # the leader climbed


RADIO = {
    "loss": (FlockingParams(dim=3, p_loss=0.3), navigation_scenario(3)),
    "delay": (FlockingParams(dim=3, delay=3), navigation_scenario(3)),
    "loss-delay-hops-3": (
        FlockingParams(dim=3, hops=3, hop_weights=(50.0, 16.0, 4.0, 1.0), p_loss=0.2, delay=2),
        navigation_scenario(3),
    ),
    "nearest-4": (FlockingParams(dim=3, max_neighbours=4, p_loss=0.1), navigation_scenario(3)),
    "sensing": (FlockingParams(dim=3, sigma_pos=0.05, sigma_heading=0.1), navigation_scenario(3)),
    "everything-city-off": (
        FlockingParams(
            dim=3,
            regulation=False,
            p_loss=0.3,
            delay=1,
            max_neighbours=5,
            sigma_pos=0.02,
            sigma_heading=0.05,
        ),
        CITY,
    ),
    "periodic": (
        replace(
            PERIODIC_PARAMS,
            agents=20,
            p_loss=0.2,
            delay=2,
            max_neighbours=6,
            sigma_pos=0.03,
            sigma_heading=0.02,
        ),
        PERIODIC,
    ),
    # With the dynamics' bounds (binding often), as the 2D ones of tests/test_control.py.
    "loss-binding": (FlockingParams(dim=3, p_loss=0.3, a_max=0.005, omega_max=0.05),
                     navigation_scenario(3)),
    "delay-a-max": (FlockingParams(dim=3, delay=3, a_max=0.005), navigation_scenario(3)),
    "everything-dynamics-city-off": (
        FlockingParams(dim=3, regulation=False, p_loss=0.3, delay=1, max_neighbours=5,
                       sigma_pos=0.02, sigma_heading=0.05, a_max=0.01, omega_max=0.1, dt=0.8),
        CITY,
    ),
    "periodic-binding": (
        replace(PERIODIC_PARAMS, agents=20, p_loss=0.2, delay=2, max_neighbours=6,
                sigma_pos=0.03, sigma_heading=0.02, a_max=0.005, omega_max=0.05),
        PERIODIC,
    ),
}  # fmt: skip


@pytest.mark.parametrize("case", list(RADIO))
def test_3d_controllers_with_the_engines_radio_fly_the_engines_flight(case):
    params, scenario = RADIO[case]
    steps = 150
    got = _run(params, scenario, steps, seed=3, trial=1)
    counts: list = []
    pos, head, layers = fly_controllers(params, scenario, steps, seed=3, trial=1, radio=True,
                                        counts=counts)  # fmt: skip
    _agree(pos, head, layers, got.recording, float(params.box or 0.0), steps)
    counts = np.array(counts)
    assert (counts[:, 0] == got.series.delivered[:steps]).all()
    assert (counts[:, 1] == got.series.lost[:steps]).all()
    if params.p_loss > 0:
        assert counts[:, 1].sum() > 0
    # The radio matters: the ideal flight is another one.
    ideal = _run(replace(params, p_loss=0.0, delay=0, max_neighbours=None, sigma_pos=0.0,
                         sigma_heading=0.0), scenario, steps, seed=3, trial=1)  # fmt: skip
    assert np.abs(ideal.recording.positions - got.recording.positions).max() > 1e-6


DYNAMICS = {
    "binding": (FlockingParams(dim=3, a_max=0.005, omega_max=0.05), navigation_scenario(3)),
    "a-max": (FlockingParams(dim=3, a_max=0.005), navigation_scenario(3)),
    "omega-max": (FlockingParams(dim=3, omega_max=0.05), navigation_scenario(3)),
    "helix-mild-dt": (FlockingParams(dim=3, informed=2, a_max=0.02, omega_max=0.3, dt=0.5),
                      SPIRAL),
    "city-along-surfaces": (FlockingParams(dim=3, noise=0.3, a_max=0.005, omega_max=0.06), CITY),
    "city-regulation-off": (FlockingParams(dim=3, regulation=False, a_max=0.01,
                                           omega_max=0.1), CITY),
    "periodic": (replace(PERIODIC_PARAMS, a_max=0.005, omega_max=0.05), PERIODIC),
}  # fmt: skip


@pytest.mark.parametrize("case", list(DYNAMICS))
def test_3d_controllers_with_dynamics_fly_the_engines_flight(case):
    params, scenario = DYNAMICS[case]
    steps = 250
    rec = _run(params, scenario, steps, seed=3, trial=1).recording
    pos, head, layers = fly_controllers(params, scenario, steps, seed=3, trial=1)
    box = float(params.box or 0.0)
    _agree(pos, head, layers, rec, box, steps)
    # The bounds hold at every step, and bind (the informed drone's too).
    d = np.diff(pos, axis=0)
    if box:
        d -= box * np.round(d / box)
    v = np.concatenate([min(params.speed, params.v_max) * head[:1], d])
    change = np.linalg.norm(np.diff(v, axis=0), axis=-1)
    turn = angle_between(v[:-1], v[1:])
    dv_max = params.a_max * params.dt
    assert (change <= dv_max + 1e-12).all() and (turn <= params.omega_max + 1e-12).all()
    cut = np.isclose(change, dv_max, rtol=0, atol=1e-12)
    turned = np.isclose(turn, params.omega_max, rtol=0, atol=1e-12)
    assert cut.sum() >= (50 if params.a_max < math.inf else 0), cut.sum()
    assert turned.sum() >= (5 if params.omega_max < math.pi else 0), turned.sum()
    assert cut[:, 0].sum() + turned[:, 0].sum() >= 10  # alpha drones obey them too
    free = _run(replace(params, a_max=math.inf, omega_max=math.pi), scenario, steps, seed=3,
                trial=1)  # fmt: skip
    assert np.abs(free.recording.positions - rec.positions).max() > 1e-3


@pytest.mark.parametrize(
    ("a_max", "axis"), [(math.inf, (1.0, 0.0, 0.0)), (0.15, (1.0, 0.0, 0.0)), (0.15, (0, 0, 1.0))]
)
def test_3d_controllers_turn_an_exactly_opposite_velocity_as_the_engine(a_max, axis):
    """Every drone starts flying backwards, -0.1 ``axis``, heading ``axis``: the informed
    drone's desired velocity (along ``axis``, after the a_max step 0.05 ``axis``) is exactly
    opposite v(0): turned about +z (counter-clockwise), or for ``axis`` z towards +x."""
    params = FlockingParams(dim=3, noise=0.0, a_max=a_max, omega_max=0.3)
    axis = np.array(axis, dtype=float)
    up = Waypoints(((0.5, 0.5, 50.0), (0.5, 0.5, 90.0)), closed=False)  # exactly +z from the start
    scenario = Scenario(path=up if axis[2] else ConstantHeading(0.0),
                        informed_start=(0.5, 0.5, 0.5),
                        start_region=(0.0, 0.0, 0.0, 1.5, 1.5, 1.5), max_steps=80,
                        laps=0)  # fmt: skip
    pos, _ = initial_flock(params, scenario, np.random.default_rng(5))
    n = params.agents
    zeros = np.zeros(n, np.int64)
    state = FlightState(pos, np.tile(axis, (n, 1)), zeros, zeros, np.tile(-0.1 * axis, (n, 1)))
    steps = 80
    rec = _run(params, scenario, steps, state=state).recording
    got, head, layers = fly_controllers(params, scenario, steps, seed=2, trial=5, state=state)
    _agree(got, head, layers, rec, 0.0, steps)
    speed = 0.1 if a_max == math.inf else 0.05
    q = np.array([0.0, -1.0, 0.0]) if axis[2] == 0.0 else np.array([1.0, 0.0, 0.0])
    want = speed * (-math.cos(0.3) * axis + math.sin(0.3) * q)
    np.testing.assert_allclose(got[1, 0] - got[0, 0], want, rtol=0, atol=1e-15)


def test_a_3d_controller_senses_the_3d_obstacles():
    config = DroneConfig(noise=0.0)
    me = DroneState.start(0, (1.0, 0.0, 4.2), (0.0, 0.0, -1.0), Mission(obstacles=(ground(4.0),)))
    msg = announce(config, me)
    assert msg.alpha and msg.dim == 3  # regulation: it detects the ground, square to it
    command = step(config, me, msg, [])
    # Flying straight down at a horizontal surface: the first vector of its basis.
    assert command.detects and command.vz == pytest.approx(0.0, abs=1e-17)
    assert math.hypot(command.vx, command.vy) == pytest.approx(0.1)


# --- 8. bad input, the command line ----------------------------------------------------------


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: FlockingParams(dim=3, a_max=0.0), "a_max: got 0.0, must be a number > 0"),
        (lambda: FlockingParams(dim=3, omega_max=4.0), "omega_max: got 4.0"),
        (lambda: FlockingParams(dim=3, p_loss=1.5), "p_loss: got 1.5"),
        (lambda: FlockingParams(dim=3, max_neighbours=0), "max_neighbours: got 0"),
        (lambda: FlockingParams(dim=3, sigma_heading=-1.0), "sigma_heading: got -1.0"),
        (
            lambda: run_flight(
                FlockingParams(dim=3), replace(navigation_scenario(3), failures=((15, 10),))
            ),
            "failures: drone 15 is out of range",
        ),
        (
            lambda: run_flight(
                FlockingParams(dim=3, delay=400), replace(navigation_scenario(3), max_steps=300)
            ),
            "delay: got 400, must be <= max_steps (300)",
        ),
        (
            lambda: FlightState(
                np.zeros((2, 3)),
                np.tile([1.0, 0.0, 0.0], (2, 1)),
                np.zeros(2, int),
                np.zeros(2, int),
                np.zeros((2, 2)),
            ),
            "velocities: got shape (2, 2), must be (2, 3)",
        ),
        (lambda: DroneState(0, 0.0, 0.0, 1.0, 0.0, Mission(), 0.0), "z, w: got (0.0, None)"),
        (
            lambda: DroneState.start(0, (0.0, 0.0, 0.0), (2.0, 0.0, 0.0)),
            "heading: got (2.0, 0.0, 0.0), must be a unit vector",
        ),
        (
            lambda: DroneState.start(
                0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), Mission(waypoints=((1.0, 2.0),))
            ),
            "mission.waypoints: got 2D points, must be 3D",
        ),
        (
            lambda: DroneState.start(
                0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), Mission(obstacles=(wall(),))
            ),
            "mission.obstacles[0]: got a 2D HalfPlane, must be 3D",
        ),
        (
            lambda: DroneState.start(0, (0.0, 0.0), 0.0, Mission(heading=(1.0, 0.0, 0.0))),
            "mission.heading: got (1.0, 0.0, 0.0), must be an angle in 2D",
        ),
        (
            lambda: step(
                DroneConfig(),
                DroneState.start(0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
                Message(0, 0.0, 0.0, 1.0, 0.0, 3, 0.0, 0.0),
                [Message(1, 0.5, 0.0, 1.0, 0.0, 3)],
            ),
            "heard: a 2D message of drone 1, must be 3D",
        ),
        (
            lambda: step(
                DroneConfig(),
                DroneState.start(0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
                Message(0, 0.0, 0.0, 1.0, 0.0, 3, 0.0, 0.0),
                [],
                (2.0, 0.0),
            ),
            "turn: got c = 2.0",
        ),
        (
            lambda: step(
                DroneConfig(),
                DroneState.start(0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
                Message(0, 0.0, 0.0, 1.0, 0.0, 3, 0.0, 0.0),
                [],
                0.3,
            ),
            "turn: got 0.3, must be a pair",
        ),
        (
            lambda: DroneState.start(0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), velocity=(0.1, 0.0)),
            "velocity: got (0.1, 0.0), must be 3 numbers (vx, vy, vz) like the drone",
        ),
    ],
)
def test_bad_input_is_refused_in_one_line(make, message):
    with pytest.raises(ValueError) as info:
        make()
    text = str(info.value)
    assert "\n" not in text and text.startswith(message), text


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (["--p-loss", "1.5"], "p_loss"),
        (["--a-max", "0"], "a_max"),
        (["--omega-max", "4"], "omega_max"),
        (["--failures", "15:10"], "failures"),
        (["--delay", "9999"], "delay"),
        (["--fail-informed-at", "99999"], "fail_informed_at"),
    ],
)
def test_cli_bad_3d_inputs_exit_2_with_one_line(args, name):
    result = runner.invoke(app, ["navigate", "--dim", "3", "--trials", "1", "--quiet", *args])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {name}"), result.stderr
    assert "Traceback" not in result.output


def test_the_cli_flies_3d_conditions_and_reports_them():
    args = ["navigate", "--dim", "3", "--p-loss", "0.3", "--delay", "5", "--a-max", "0.02",
            "--trials", "3", "--max-steps", "300", "--fail-informed-at", "200",
            "--swarm-metrics"]  # fmt: skip
    result = runner.invoke(app, [*args, "--quiet"])
    assert result.exit_code == 0, result.output
    out = result.output
    assert "flocknav navigate: 3D  N = 15" in out
    assert "a_max = 0.02" in out and "p_loss = 0.3" in out and "delay = 5" in out
    assert "messages delivered" in out and "lost (" in out
    assert "3 drones failed" in out
    summary = json.loads(runner.invoke(app, [*args, "--quiet", "--json"]).stdout)
    assert summary["failed"] == 3 and summary["messages_lost"] > 0
    assert 0.0 < summary["connectivity_mean"] <= 1.0
