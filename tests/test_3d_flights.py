"""3D flights (SPEC section 10, docs/3d.md "3D flights"): the kernel against 2D and numpy."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from flocknav.cli import app
from flocknav.kernels import space3d
from flocknav.navigation import (
    FlightState,
    FlockingParams,
    Scenario,
    avoidance_scenario,
    navigation_scenario,
    run_flight,
    run_flights,
    start_state,
)
from flocknav.params import RunParams, layer_weights
from flocknav.scenarios import (
    ConstantHeading,
    Cylinder,
    Disc,
    HalfPlane,
    HalfSpace,
    Sphere,
    Waypoints,
    ground,
    helix,
    rectangle,
    rectangle3d,
    wall,
    wall3d,
)
from flocknav.scenarios.obstacles import encode3
from flocknav.scenarios.serialise import scenario_from_dict, scenario_to_dict
from flocknav.simulate import trial_seed

runner = CliRunner()


def _lift(state: FlightState) -> FlightState:
    """A 2D flight state in the plane z = 0 of 3D."""
    n = state.agents
    pos = np.column_stack([state.positions, np.zeros(n)])
    e = np.column_stack([np.cos(state.headings), np.sin(state.headings), np.zeros(n)])
    return FlightState(pos, e, state.target, state.arrivals)


def _lift_scenario(s2: Scenario, obstacles3: tuple) -> Scenario:
    path = s2.path
    if isinstance(path, Waypoints):
        path = Waypoints(tuple((x, y, 0.0) for x, y in path.points), path.closed)
    x0, y0, x1, y1 = s2.start_region
    return replace(s2, path=path, obstacles=obstacles3, informed_start=(*s2.informed_start, 0.0),
                   start_region=(x0, y0, -1.0, x1, y1, 1.0))  # fmt: skip


def _compare(r2, r3):
    assert np.abs(r3.positions[:, 2]).max() == 0.0  # never leaves the plane
    assert np.abs(r3.headings[:, 2]).max() == 0.0
    np.testing.assert_allclose(r3.positions[:, :2], r2.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r3.headings[:, 0], np.cos(r2.headings), rtol=0, atol=1e-12)
    np.testing.assert_allclose(r3.headings[:, 1], np.sin(r2.headings), rtol=0, atol=1e-12)
    assert r3.steps == r2.steps
    assert r3.followers == r2.followers
    assert (r3.following == r2.following).all()
    np.testing.assert_allclose(r3.dis, r2.dis, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r3.closest_approach, r2.closest_approach, rtol=0, atol=1e-12)
    assert r3.obstacle_collisions == r2.obstacle_collisions
    assert r3.drone_collisions == r2.drone_collisions
    assert abs(r3.min_distance - r2.min_distance) <= 1e-12
    np.testing.assert_array_equal(r3.series.layer_counts, r2.series.layer_counts)
    np.testing.assert_array_equal(r3.series.waypoint, r2.series.waypoint)
    np.testing.assert_allclose(r3.series.cross_track, r2.series.cross_track, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r3.series.obstacle_distance, r2.series.obstacle_distance,
                               rtol=0, atol=1e-12)  # fmt: skip


@pytest.mark.parametrize("regulation", [True, False])
def test_a_planar_avoidance_flight_equals_the_2d_flight(regulation):
    p2 = FlockingParams(noise=0.0, regulation=regulation)
    p3 = replace(p2, dim=3)
    s2 = replace(avoidance_scenario(), obstacles=(wall(13.0), Disc((8.0, 3.0), 1.0)))
    s3 = _lift_scenario(s2, (wall3d(13.0, heading=(math.cos(math.pi / 2), 1.0, 0.0)),
                             Cylinder((8.0, 3.0), 1.0)))  # fmt: skip
    state = start_state(p2, s2, np.random.default_rng(5))
    r2 = run_flight(p2, s2, seed=1, state=state)
    r3 = run_flight(p3, s3, seed=1, state=_lift(state))
    assert min(r2.closest_approach) <= 1.0  # someone detected an obstacle
    _compare(r2, r3)


def test_a_planar_navigation_flight_with_waypoints_equals_the_2d_flight():
    p2 = FlockingParams(noise=0.0)
    p3 = replace(p2, dim=3)
    s2 = replace(navigation_scenario(), path=rectangle(width=6.0, height=4.0), max_steps=400,
                 obstacles=(HalfPlane((0.0, -3.0), (0.0, 1.0), heading=None),))  # fmt: skip
    s3 = _lift_scenario(s2, (HalfSpace((0.0, -3.0, 0.0), (0.0, 1.0, 0.0)),))
    state = start_state(p2, s2, np.random.default_rng(2))
    r2 = run_flight(p2, s2, seed=0, state=state)
    r3 = run_flight(p3, s3, seed=0, state=_lift(state))
    assert r2.series.waypoint.max() >= 2  # turned corners
    _compare(r2, r3)


# --- A numpy oracle of one flight step with noise ---------------------------------------


def _avoid_np(kind, g, fixed, x, e):
    if not np.isnan(fixed[0]):
        return fixed
    if kind == 0:
        n = g[3:6]
    elif kind == 1:
        d = x - g[:3]
        n = d / np.linalg.norm(d)
    else:
        d = np.array([x[0] - g[0], x[1] - g[1], 0.0])
        n = d / np.linalg.norm(d)
    t = e - (e @ n) * n
    if np.linalg.norm(t) > 1e-12:
        return t / np.linalg.norm(t)
    t = np.array([0.0, 0.0, 1.0]) - n[2] * n
    return t / np.linalg.norm(t)


def _dist_np(kind, g, x):
    if kind == 0:
        return (x - g[:3]) @ g[3:6]
    if kind == 1:
        return np.linalg.norm(x - g[:3]) - g[3]
    return math.hypot(x[0] - g[0], x[1] - g[1]) - g[2]


def _cap(u, c, phi):
    s = math.copysign(1.0, u[2])
    a = -1.0 / (s + u[2])
    b = u[0] * u[1] * a
    t1 = np.array([1.0 + s * u[0] ** 2 * a, s * b, -s * u[0]])
    t2 = np.array([b, s + u[1] ** 2 * a, -u[1]])
    st = math.sqrt(max(0.0, 1.0 - c * c))
    return st * math.cos(phi) * t1 + st * math.sin(phi) * t2 + c * u


def oracle_step(params, scenario, state, rng):
    """One synchronous 3D flight step, O(N^2) in numpy (docs/3d.md "3D flights")."""
    n = params.agents
    x = state.positions.copy()
    e = state.headings.copy()
    knows = np.arange(n) < params.informed
    kinds, geom, detect, fixed = encode3(scenario.obstacles)
    detects = np.zeros(n, bool)
    avoid = np.zeros((n, 3))
    for i in range(n):
        best = math.inf
        for m in range(len(kinds)):
            d = _dist_np(kinds[m], geom[m], x[i])
            if d <= detect[m] and d < best:
                best = d
                detects[i] = True
                avoid[i] = _avoid_np(kinds[m], geom[m], fixed[m], x[i], e[i])
    alpha = knows | (params.regulation & detects)
    dem = np.zeros((n, 3))
    wp = scenario.path.array
    target = state.target.copy()
    for i in np.flatnonzero(knows):
        if np.linalg.norm(wp[target[i]] - x[i]) <= params.speed:
            target[i] = (target[i] + 1) % len(wp)
        d = wp[target[i]] - x[i]
        dem[i] = d / np.linalg.norm(d)
    dem[alpha & detects] = avoid[alpha & detects]
    diff = x[:, None, :] - x[None, :, :]  # x_ij = x_i - x_j
    d2 = (diff**2).sum(-1)
    adj = (d2 > 0) & (d2 <= params.radius**2)
    code = np.full(n, params.hops + 1)
    code[alpha] = 1
    frontier = list(np.flatnonzero(alpha))
    c = 2
    while frontier and c <= params.hops:
        new = [j for j in range(n) if code[j] == params.hops + 1 and adj[frontier].any(axis=0)[j]]
        code[new] = c
        frontier = new
        c += 1
    w = np.array(layer_weights(*params.weights))[code]
    c_lo = math.cos(params.noise / 2)
    draws = [(rng.uniform(c_lo, 1.0), rng.uniform(0.0, 2 * math.pi)) for _ in range(n)]
    r_rep, r_att = params.r_rep, params.r_att
    new_x = x.copy()
    new_e = e.copy()
    cap = min(params.speed, params.v_max)
    for i in range(n):
        cz, ph = draws[i]
        if alpha[i]:
            v = cap * _cap(dem[i], cz, ph)
        else:
            if detects[i]:
                u = avoid[i]
            else:
                seen = (d2[i] > 0) & (d2[i] <= params.alignment_radius**2)
                s = (w[seen, None] * e[seen]).sum(axis=0)
                u = s / np.linalg.norm(s) if np.any(s != 0) else e[i]
            u = _cap(u, cz, ph)
            force = np.zeros(3)
            for j in range(n):
                d = math.sqrt(d2[i, j])
                if 0 < d <= r_rep:
                    force += params.c_rep * (r_rep - d) / r_rep * diff[i, j] / d
                elif r_rep < d <= r_att:
                    force += params.c_att * (r_rep - d) / (r_att - r_rep) * diff[i, j] / d
            v = params.c_align * params.speed * u + force
            norm = np.linalg.norm(v)
            new_e[i] = v / norm
            v = v / norm * min(norm, params.v_max)
        if alpha[i]:
            new_e[i] = v / np.linalg.norm(v)
        new_x[i] = x[i] + v
    return new_x, new_e


@pytest.mark.parametrize("regulation", [True, False])
def test_one_noisy_step_matches_a_numpy_oracle(regulation):
    params = FlockingParams(agents=60, dim=3, noise=0.8, regulation=regulation, informed=2)
    rng = np.random.default_rng(7)
    pos = rng.uniform(0.0, 2.2, (60, 3))
    e = rng.normal(size=(60, 3))
    e /= np.linalg.norm(e, axis=1)[:, None]
    obstacles = (HalfSpace((2.0, 0.0, 0.0), (-1.0, 0.0, 0.2)),
                 Sphere((1.0, 1.0, 3.0), 0.5, detection=0.8, heading=(0.0, 0.0, 1.0)),
                 Cylinder((-0.3, 1.0), 0.2, detection=0.5))  # fmt: skip
    path = Waypoints(((1.0, 1.0, 1.0), (5.0, 1.0, 1.0), (5.0, 5.0, 2.0)))
    scenario = Scenario(path=path, obstacles=obstacles, informed_start=(-10.0, -10.0, -10.0),
                        start_region=(-10.0, -10.0, -10.0, -9.0, -9.0, -9.0))  # fmt: skip
    zeros = np.zeros(60, np.int64)
    state = FlightState(pos, e, zeros, zeros)
    one = RunParams(threshold=None, max_steps=1)
    result = run_flight(params, scenario, seed=3, state=state, run=one)
    want_x, want_e = oracle_step(params, scenario, state, np.random.default_rng(trial_seed(3, 0)))
    np.testing.assert_allclose(result.positions, want_x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(result.headings, want_e, rtol=0, atol=1e-12)


# --- Obstacle geometry --------------------------------------------------------------


OBSTACLES = (HalfSpace((1.0, 2.0, 3.0), (0.3, -0.4, 1.2)), Sphere((1.0, -2.0, 0.5), 1.5),
             Cylinder((0.5, 0.25), 0.75), ground(-1.0))  # fmt: skip


@pytest.mark.parametrize("obstacle", OBSTACLES)
def test_signed_distances_match_numpy(obstacle):
    points = np.random.default_rng(0).uniform(-4.0, 4.0, (500, 3))
    kinds, geom, _, _ = encode3((obstacle,))
    got = [space3d.signed_distance3(kinds[0], geom[0], *p) for p in points]
    np.testing.assert_allclose(got, obstacle.distance(points), rtol=0, atol=1e-12)
    want = {
        HalfSpace: lambda p: (p - obstacle.point) @ obstacle.normal,
        Sphere: lambda p: np.linalg.norm(p - obstacle.center, axis=1) - obstacle.radius,
        Cylinder: lambda p: (
            np.hypot(p[:, 0] - obstacle.center_xy[0], p[:, 1] - obstacle.center_xy[1])
            - obstacle.radius
        ),
    }
    np.testing.assert_allclose(obstacle.distance(points), want[type(obstacle)](points),
                               rtol=0, atol=1e-12)  # fmt: skip


@pytest.mark.parametrize("obstacle", [HalfSpace((3.0, 0.0, 0.0), (-1.0, 0.0, 0.0)),
                                      Sphere((5.0, 0.0, 5.0), 1.0),
                                      Cylinder((5.0, 0.3), 1.2)])  # fmt: skip
def test_crossings_count_the_moves_that_end_inside(obstacle):
    # One informed drone flies straight through: its fixed avoidance heading is its own.
    o = replace(obstacle, detection=1e-6, heading=(1.0, 0.0, 0.0))
    scenario = Scenario(path=ConstantHeading(0.0), obstacles=(o,), informed_start=(0.0, 0.0, 5.0),
                        start_region=(-1.0, -1.0, 4.0, -0.5, -0.5, 4.5), max_steps=120,
                        laps=0, start_heading=0.0)  # fmt: skip
    params = FlockingParams(agents=1, dim=3, noise=0.0)
    r = run_flight(params, scenario, seed=0)
    x = 0.0
    inside = 0
    closest = math.inf
    for _ in range(120):
        closest = min(closest, float(o.distance(np.array([[x, 0.0, 5.0]]))[0]))
        x = x + 0.1
        inside += int(o.distance(np.array([[x, 0.0, 5.0]]))[0] < 0.0)
    closest = min(closest, float(o.distance(np.array([[x, 0.0, 5.0]]))[0]))
    assert inside > 0
    assert r.obstacle_collisions == inside
    assert r.crossed
    assert r.closest_approach[0] == pytest.approx(closest, abs=1e-12)


def test_the_along_surface_heading_projects_the_heading_on_the_tangent_plane():
    rng = np.random.default_rng(1)
    for o in OBSTACLES:
        kinds, geom, _, fixed = encode3((o,))
        for _ in range(50):
            x = rng.uniform(-3, 3, 3)
            e = rng.normal(size=3)
            e /= np.linalg.norm(e)
            got = np.array(space3d.avoidance3(kinds[0], geom[0], fixed[0], *x, *e))
            n = np.array(space3d.surface_normal3(kinds[0], geom[0], *x))
            t = e - (e @ n) * n
            np.testing.assert_allclose(got, t / np.linalg.norm(t), atol=1e-12)
            assert abs(got @ n) < 1e-12


def test_a_heading_square_to_the_surface_turns_to_the_tangent_closest_to_up():
    w = wall3d(heading=None)
    kinds, geom, _, fixed = encode3((w,))
    got = space3d.avoidance3(kinds[0], geom[0], fixed[0], 12.5, 0.0, 5.0, 1.0, 0.0, 0.0)
    assert got == (0.0, 0.0, 1.0)
    s = Sphere((0.0, 0.0, 0.0), 1.0)
    kinds, geom, _, fixed = encode3((s,))
    x = np.array([1.0, 1.0, 1.0]) / math.sqrt(3) * 1.5
    n = x / np.linalg.norm(x)
    got = np.array(space3d.avoidance3(kinds[0], geom[0], fixed[0], *x, *(-n)))
    up = np.array([0.0, 0.0, 1.0]) - n[2] * n
    np.testing.assert_allclose(got, up / np.linalg.norm(up), atol=1e-12)
    # The ground, flown straight down: no tangent is closest to +z; the basis' first.
    kinds, geom, _, fixed = encode3((ground(),))
    got = np.array(space3d.avoidance3(kinds[0], geom[0], fixed[0], 0.0, 0.0, 0.5, 0.0, 0.0, -1.0))
    assert abs(np.linalg.norm(got) - 1.0) < 1e-15 and got[2] == 0.0


def _rotation(seed: int) -> np.ndarray:
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def test_a_noise_free_flight_in_open_space_is_rotation_invariant():
    params = FlockingParams(agents=30, dim=3, noise=0.0)
    path = helix(center=(1.0, 1.0), radius=3.0, altitude=0.5, turns=1.0, per_turn=8)
    scenario = Scenario(path=path, informed_start=path.points[0], max_steps=150, laps=0,
                        start_region=(0.0, 0.0, 0.0, 1.7, 1.7, 1.7))  # fmt: skip
    state = start_state(params, scenario, np.random.default_rng(3))
    rot = _rotation(4)
    path_r = Waypoints(tuple(tuple(rot @ np.array(p)) for p in path.points), closed=False)
    scenario_r = Scenario(path=path_r, informed_start=path_r.points[0], max_steps=150, laps=0,
                          start_region=(-9.0, -9.0, -9.0, 9.0, 9.0, 9.0))  # fmt: skip
    e_r = state.headings @ rot.T
    e_r /= np.linalg.norm(e_r, axis=1)[:, None]
    state_r = FlightState(state.positions @ rot.T, e_r, state.target, state.arrivals)
    a = run_flight(params, scenario, state=state)
    b = run_flight(params, scenario_r, state=state_r)
    np.testing.assert_allclose(b.positions, a.positions @ rot.T, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.headings, a.headings @ rot.T, rtol=0, atol=1e-9)
    assert a.followers == b.followers
    assert a.drone_collisions == b.drone_collisions
    assert a.min_distance == pytest.approx(b.min_distance, abs=1e-9)
    np.testing.assert_allclose(a.series.cross_track, b.series.cross_track, rtol=0, atol=1e-9)


# --- Paths, defaults, results ---------------------------------------------------------


def test_the_builtin_3d_paths():
    r = rectangle3d(altitude=7.0)
    assert r.dim == 3 and r.closed and {p[2] for p in r.points} == {7.0}
    assert r.length == pytest.approx(60.0)
    h = helix(radius=2.0, climb=1.5, turns=2.0, per_turn=12)
    z = [p[2] for p in h.points]
    assert not h.closed and len(h.points) == 25 and z == sorted(z)
    assert z[-1] - z[0] == pytest.approx(3.0)


def test_a_helix_flight_climbs_and_reports_in_3d():
    path = helix(center=(2.0, 0.0), radius=2.0, altitude=1.0, turns=1.0, per_turn=8)
    scenario = Scenario(path=path, informed_start=path.points[0], max_steps=2000,
                        start_region=tuple(c - 0.8 for c in path.points[0])
                        + tuple(c + 0.8 for c in path.points[0]))  # fmt: skip
    r = run_flight(FlockingParams(dim=3), scenario, seed=0)
    assert r.steps < 2000  # arrived at the top
    assert r.positions.shape == (15, 3) and r.headings.shape == (15, 3)
    assert r.positions[0, 2] > 2.5
    np.testing.assert_allclose(np.linalg.norm(r.headings, axis=1), 1.0, atol=1e-12)


def test_flights_of_the_default_3d_scenarios():
    nav = run_flights(FlockingParams(dim=3), trials=2, seed=0)
    assert nav.scenario.dim == 3 and nav.summary()["followers_mean"] > 5
    on = run_flights(FlockingParams(dim=3), avoidance_scenario(3), trials=4, seed=0).summary()
    off = run_flights(FlockingParams(dim=3, regulation=False), avoidance_scenario(3), trials=4,
                      seed=0).summary()  # fmt: skip
    assert on["crossed"] == 0 and on["closest_approach_min"] > 0
    assert on["dis_mean"] > off["dis_mean"]
    frame = run_flights(FlockingParams(dim=3), avoidance_scenario(3), trials=2).to_frame()
    assert (frame["dim"] == 3).all() and "dis_0" in frame


def test_3d_scenarios_survive_a_round_trip_through_dicts():
    things = (Sphere((20.0, 0.0, 5.0), 1.0, heading=(0.0, 0.0, 2.0)), Cylinder((20.0, 9.0), 2.0),
              ground(0.5), wall3d(heading=None))  # fmt: skip
    s = replace(avoidance_scenario(3), obstacles=things,
                path=ConstantHeading(0.1, elevation=0.2))  # fmt: skip
    back = scenario_from_dict(json.loads(json.dumps(scenario_to_dict(s))))
    assert back == s
    h = replace(navigation_scenario(3), path=helix())
    assert scenario_from_dict(json.loads(json.dumps(scenario_to_dict(h)))) == h


# --- Bad input: one line ----------------------------------------------------------------


def _one_line(excinfo):
    assert "\n" not in str(excinfo.value)
    return str(excinfo.value)


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda: replace(avoidance_scenario(), obstacles=(Sphere((20.0, 0.0, 0.0), 1.0),)),
         "obstacles[0]: got a Sphere, a 3D obstacle, must be 2D"),
        (lambda: replace(avoidance_scenario(3), obstacles=(wall(),)),
         "obstacles[0]: got a HalfPlane, a 2D obstacle, must be 3D"),
        (lambda: replace(navigation_scenario(), path=rectangle3d()),
         "path: got 3D waypoints, must be 2D"),
        (lambda: replace(navigation_scenario(3), path=rectangle()),
         "path: got 2D waypoints, must be 3D"),
        (lambda: Waypoints(((0.0, 0.0), (1.0, 1.0, 1.0))), "path.points[1]"),
        (lambda: replace(avoidance_scenario(), path=ConstantHeading(0.0, elevation=0.3)),
         "path.elevation"),
        (lambda: run_flight(FlockingParams(dim=3), navigation_scenario()),
         "scenario: got a 2D scenario"),
        (lambda: run_flight(FlockingParams(), avoidance_scenario(3)),
         "scenario: got a 3D scenario"),
        (lambda: FlockingParams(dim=3, a_max=0.0), "a_max: got 0.0, must be a number > 0"),
        (lambda: FlockingParams(dim=3, p_loss=1.1), "p_loss"),
        (lambda: FlockingParams(dim=4), "dim: got 4, must be 2 or 3"),
        (lambda: Sphere((0.0, 0.0), 1.0), "obstacle.center"),
        (lambda: HalfSpace((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), "obstacle.normal"),
        (lambda: replace(avoidance_scenario(3), start_region=(0.0, 0.0, 1.0, 1.0)),
         "start_region"),
        (lambda: run_flight(FlockingParams(dim=3), navigation_scenario(3),
                            state=start_state(FlockingParams(), navigation_scenario(),
                                              np.random.default_rng(0))),
         "state: got a 2D state"),
    ],
)  # fmt: skip
def test_bad_3d_input_is_refused_in_one_line(make, words):
    with pytest.raises(ValueError) as excinfo:
        make()
    assert words in _one_line(excinfo)


@pytest.mark.parametrize("command", ["navigate", "avoid"])
def test_the_commands_fly_their_default_3d_scenarios(command):
    result = runner.invoke(app, [command, "--dim", "3", "--trials", "2", "--json", "--quiet"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["trials"] == 2 and summary["followers_mean"] > 0
    assert summary["min_distance"] > 0
    if command == "avoid":
        assert summary["crossed"] == 0 and summary["dis_mean"] > 0
        assert summary["closest_approach_min"] > 0


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["navigate", "--dim", "3", "--a-max", "0"], "a_max"),
        (["navigate", "--altitude", "3"], "altitude"),
    ],
)
def test_bad_3d_commands_fail_in_one_line(args, words, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and words in lines[0], result.output


@pytest.mark.parametrize("command", ["navigate", "avoid"])
def test_the_text_reports_of_3d_flights(command):
    from typer.testing import CliRunner

    from flocknav.cli import app

    result = CliRunner().invoke(app, [command, "--dim", "3", "--trials", "2", "--quiet"])
    assert result.exit_code == 0, result.output
    assert f"flocknav {command}: 3D  N = 15" in result.output
    assert (
        "at altitude 5" if command == "navigate" else "(0.0000, 1.0000, 0.0000)"
    ) in result.output
