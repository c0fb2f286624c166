"""The per-drone controller (flocknav.control, docs/control.md) against the engine and an oracle.

1. N controllers flown drone by drone, in Python, with ideal communication
   and the trial's own noise draws, against the compiled engine's flight
   recorded at every step: positions, headings and layers at every step, to
   1e-12 (free running: nothing is reset from the engine's state).
2. With a fixed loss mask and a fixed delay, against a plain numpy oracle of
   the decentralised step (written here, after tests/oracle.flocking_step)
   that applies the same masks; with an all-true mask and no delay the oracle
   is checked against the engine.
3. With the engine's radio (docs/realworld.md section 5: loss, delay, the
   nearest K, sensing noise), N controllers fed the engine's own loss
   decisions and sensing noise (recomputed from its counter-based hash)
   against the engine's flight, to 1e-12, and its message counts exactly.
4. The doc's examples run, the controller imports no numba, bad input is
   refused in one line.
5. Dynamics (a_max, omega_max; docs/realworld.md section 2): N controllers
   against the engine's flight to 1e-12 with the bounds binding often, ideal
   (above) and with the radio (the RADIO cases), an exactly opposite v(0);
   ``bounded_velocity`` against a numpy oracle of the docs' rule and the
   engines' kernels, and a property test that the bounds hold.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from flocknav import RunParams, trial_seed
from flocknav.control import (
    DroneConfig,
    DroneState,
    Message,
    Mission,
    Reading,
    announce,
    arrives,
    bounded_velocity,
    received,
    relay,
    sense,
    step,
)
from flocknav.navigation import (
    FlightState,
    FlockingParams,
    Scenario,
    avoidance_scenario,
    initial_flock,
    navigation_scenario,
    radio_key,
    run_flight,
)
from flocknav.scenarios import ConstantHeading, Disc, Segment, Waypoints
from tests import oracle

ROOT = Path(__file__).resolve().parents[1]
TOL = 1e-12


def wrap(t):
    return (np.asarray(t) + np.pi) % (2 * np.pi) - np.pi


def start(params, scenario, seed, trial, state=None):
    """The trial's rng, standing after the initial state's draws, and the controllers' states.

    ``state``: a :class:`FlightState` to start from instead (its velocities
    too; the rng then draws nothing first, as run_flight's).
    """
    rng = np.random.default_rng(trial_seed(seed, trial))
    velocities = [None] * params.agents
    if state is None:
        pos, theta = initial_flock(params, scenario, rng)
    else:
        pos, theta = state.positions, state.headings
        if state.velocities is not None:
            velocities = [tuple(v) for v in state.velocities]
    missions = [Mission.from_scenario(scenario, i < params.informed) for i in range(params.agents)]
    drones = [
        DroneState.start(i, pos[i], theta[i], missions[i], velocities[i])
        for i in range(params.agents)
    ]
    return rng, drones


def fly_controllers(params, scenario, steps, seed=0, trial=0, arrive=None, delay=0, radio=False,
                    counts=None, state=None):  # fmt: skip
    """Fly one controller a drone, drone by drone, for ``steps`` steps.

    ``arrive[k, i, j]``: at step k drone i receives drone j's messages of step
    k - delay, in every round (None: everyone hears everyone). ``radio``: the
    channel of the engine's radio instead (``params``' p_loss, delay and
    sensing noise, decided by the engine's hash with the flight's key; the
    controllers use ``params.max_neighbours``); ``counts`` (a list) then gets
    each step's (delivered, lost) messages in range. Returns positions
    (steps + 1, N, 2), headings (steps + 1, N) and the layers of steps 0 ..
    steps - 1 (steps, N). ``state``: the flight's start (None: drawn).

    In 3D (``params.dim`` 3; ideal or ``radio`` only) the noise is the trial's
    (c, phi) draws of the spherical cap, and positions and headings are
    3-vectors (steps + 1, N, 3).
    """
    config = DroneConfig.from_params(params)
    rng, drones = start(params, scenario, seed, trial, state)
    n = params.agents
    three = params.dim == 3
    box = float(params.box or 0.0)
    c_lo = -1.0 if params.noise >= 2 * math.pi else math.cos(params.noise / 2)
    key = radio_key(rng) if radio else 0
    if radio:
        delay = params.delay

    def channel(k, i, sent):
        """What drone i receives at step k of the messages ``sent`` (the engine's radio)."""
        out = [
            received(sent[j], key, k, i, params.sigma_pos, params.sigma_heading)
            for j in range(n)
            if j != i
        ]
        return [m for m in out if arrives(key, k, i, m.sender, params.p_loss)]

    def tally(k):
        """The engine's count of step k: messages received in range, delivered or lost."""
        if k < delay:
            return (0, 0)
        sent = sent_by_step[k - delay][0]
        got = lost = 0
        for i, d in enumerate(drones):
            for j in range(n):
                if j == i:
                    continue
                m = received(sent[j], key, k, i, params.sigma_pos, params.sigma_heading)
                if three:
                    off = np.array([d.x - m.x, d.y - m.y, d.z - m.z])
                    if box:
                        off -= box * np.round(off / box)
                    d2 = float(off[0] * off[0] + off[1] * off[1] + off[2] * off[2])
                else:
                    dx = oracle.minimum_image_vector(np.array(d.x - m.x), np.array(d.y - m.y), box)
                    d2 = float(dx[0] * dx[0] + dx[1] * dx[1])
                if d2 > 0.0 and math.sqrt(d2) <= config.reach:
                    if arrives(key, k, i, j, params.p_loss):
                        got += 1
                    else:
                        lost += 1
        return (got, lost)

    def heading(d):
        return d.direction if three else d.heading

    sent_by_step = []  # every round's messages of every step
    positions = [[d.position for d in drones]]
    headings = [[heading(d) for d in drones]]
    layers = []

    def hears(k, i, r, now):
        """What drone i receives in round r of step k (``now``: the rounds of step k so far)."""
        if k < delay:
            return []
        sent = sent_by_step[k - delay][r] if delay else now[r]
        if radio:
            return channel(k, i, sent)
        return [sent[j] for j in range(n) if arrive is None or arrive[k, i, j]]

    for k in range(steps):
        rounds = [[announce(config, d) for d in drones]]
        for r in range(config.rounds):
            rounds.append(
                [
                    relay(config, d, rounds[r][i], hears(k, i, r, rounds))
                    for i, d in enumerate(drones)
                ]
            )
        sent_by_step.append(rounds)
        if counts is not None:
            counts.append(tally(k))
        if params.noise > 0 and three:
            turns = [(rng.uniform(c_lo, 1.0), rng.uniform(0.0, 2 * math.pi)) for _ in range(n)]
        elif params.noise > 0:
            turns = [rng.uniform(-params.noise / 2, params.noise / 2) for _ in range(n)]
        else:
            turns = [0.0] * n
        last = len(rounds) - 1
        commands = [
            step(config, d, rounds[last][i], hears(k, i, last, rounds), turns[i])
            for i, d in enumerate(drones)
        ]
        layers.append([c.layer for c in commands])
        drones = [c.state for c in commands]
        positions.append([d.position for d in drones])
        headings.append([heading(d) for d in drones])
    return np.array(positions), np.array(headings), np.array(layers)


def engine_flight(params, scenario, steps, seed=0, trial=0, state=None):
    run = RunParams(threshold=None, max_steps=steps, record_every=1)
    return run_flight(params, scenario, seed=seed, trial=trial, run=run, state=state).recording


OPEN_PATH = Scenario(
    path=Waypoints(((3.0, 1.5), (6.0, 4.0)), closed=False),
    max_steps=400,
    laps=0,
)
OBSTACLES = Scenario(
    path=ConstantHeading(0.2),
    obstacles=(Disc((5.0, 2.0), 1.0), Segment((9.0, -4.0), (9.0, 6.0))),
    informed_start=(0.0959, 0.0959),
    max_steps=400,
    laps=0,
)
PERIODIC = Scenario(
    path=ConstantHeading(0.7),
    informed_start=(2.0, 2.0),
    start_region=(1.0, 1.0, 3.0, 3.0),
    max_steps=400,
    laps=0,
)

CASES = {
    "navigation": (FlockingParams(), navigation_scenario()),
    "avoid-regulation-on": (FlockingParams(), avoidance_scenario()),
    "avoid-regulation-off": (FlockingParams(regulation=False), avoidance_scenario()),
    "hops-3": (FlockingParams(hops=3, hop_weights=(50.0, 16.0, 4.0, 1.0)), navigation_scenario()),
    "hops-1": (FlockingParams(hops=1, hop_weights=(50.0, 1.0)), navigation_scenario()),
    "open-path": (FlockingParams(informed=2), OPEN_PATH),
    "obstacles-on": (FlockingParams(), OBSTACLES),
    "obstacles-off": (FlockingParams(regulation=False), OBSTACLES),
    "periodic": (FlockingParams(boundary="periodic", box=4.0, agents=20), PERIODIC),
}


@pytest.mark.parametrize("case", list(CASES))
def test_controllers_fly_the_engines_flight(case):
    params, scenario = CASES[case]
    steps = 300
    rec = engine_flight(params, scenario, steps, seed=3, trial=1)
    pos, head, layers = fly_controllers(params, scenario, steps, seed=3, trial=1)
    assert rec.positions.shape == pos.shape  # (no path ended the flight early)
    box = float(params.box or 0.0)
    err = oracle.rounded_position_error(pos, rec.positions, box).max()
    assert err < TOL, err
    assert np.abs(wrap(head - rec.headings)).max() < TOL
    assert (layers == rec.layers[:steps]).all()
    # What the case exercises.
    if case.startswith("avoid") or case.startswith("obstacles"):
        assert (rec.flags[:steps] >= 2).any()  # drones detected the obstacle
    if case == "hops-3":
        assert (layers == 3).any() and (layers == 4).any()
    if case == "periodic":
        assert (np.abs(np.diff(rec.positions[:, :, 0], axis=0)) > 1.0).any()  # wrapped round


# ---------------------------------------------------------------------------
# The numpy oracle of the decentralised step, with fixed masks.


def oracle_flight(params, scenario, steps, arrive, delay, seed=0, trial=0):
    """The decentralised flight, all drones at once in numpy, O(N^2) a step.

    As :func:`tests.oracle.flocking_step`, except that drone i sees drone j
    only where ``arrive[k, i, j]`` (j != i), and then as j was at step
    k - delay (nobody before step ``delay``): its position, heading and
    layer; layers are H - 1 rounds of "1 + the smallest layer received from
    within r" from the alpha drones' 1 (every other H + 1), each round from
    the senders' round before of step k - delay.
    """
    n = params.agents
    box = float(params.box or 0.0)
    rng = np.random.default_rng(trial_seed(seed, trial))
    x, y, theta = oracle.initial_flight_state(
        n, params.informed, scenario.start_region, scenario.informed_start,
        scenario.start_heading, rng,
    )  # fmt: skip
    knows = np.arange(n) < params.informed
    follower = oracle.PathFollower(scenario.path, knows, params.speed, box)
    weights = np.array([0.0, *params.weights])
    c_align, r_align = params.c_align, params.alignment_radius
    r_rep, r_att, v_max, speed = params.r_rep, params.r_att, params.v_max, params.speed
    far = params.hops + 1
    history = []
    positions = [np.column_stack([x, y])]
    headings = [theta.copy()]
    layers = []
    eye = np.eye(n, dtype=bool)
    for k in range(steps):
        detects, avoid, _ = oracle.obstacle_flags(scenario.obstacles, x, y, theta)
        demanded = follower.demanded(x, y, theta)
        alpha = knows | (detects & params.regulation)
        demanded = np.where(detects, avoid, demanded)
        if k >= delay > 0:
            sx, sy, stheta, slayers = history[k - delay]
            link = arrive[k] & ~eye
        elif k >= delay:  # no delay: the senders as they are now
            sx, sy, stheta, slayers = x, y, theta, []
            link = arrive[k] & ~eye
        else:
            sx, sy, stheta, slayers = x, y, theta, [np.full(n, far)] * far
            link = np.zeros((n, n), dtype=bool)
        # x_i - x_j, receiver i (rows), sender j (columns) as it was sent.
        dx, dy = oracle.minimum_image_vector(x[:, None] - sx[None, :], y[:, None] - sy[None, :],
                                             box)  # fmt: skip
        d = np.hypot(dx, dy)
        near = link & (d > 0) & (d <= params.radius)
        rounds = [np.where(alpha, 1, far)]
        if delay == 0:
            slayers = rounds  # this step's rounds, each from the one before
        for r in range(1, params.hops):
            best = np.where(near, slayers[r - 1][None, :], far).min(axis=1)
            rounds.append(np.where(alpha, 1, np.minimum(far, best + 1)))
        history.append((x, y, theta, rounds))
        layer = rounds[-1]
        layers.append(layer)
        c = weights[slayers[-1]]  # each sender weighted by the layer it sent
        seen = link & (d > 0) & (d <= r_align)
        s_sum = (seen * (c * np.sin(stheta))[None, :]).sum(axis=1)
        c_sum = (seen * (c * np.cos(stheta))[None, :]).sum(axis=1)
        dtheta = rng.uniform(-params.noise / 2, params.noise / 2, n) if params.noise else 0.0
        lone = (s_sum == 0) & (c_sum == 0)
        t_align = np.where(lone, theta, np.arctan2(s_sum, c_sum))
        t_align = np.where(detects & ~alpha, avoid, t_align) + dtheta
        with np.errstate(divide="ignore", invalid="ignore"):
            ux = np.where(link & (d > 0), dx / d, 0.0)  # from j to i
            uy = np.where(link & (d > 0), dy / d, 0.0)
        rep = link & (d > 0) & (d <= r_rep)
        att = link & (d > r_rep) & (d <= r_att)
        f = np.where(rep, params.c_rep * (r_rep - d) / r_rep, 0.0)
        f += np.where(att, params.c_att * (r_rep - d) / (r_att - r_rep), 0.0)
        vx = c_align * speed * np.cos(t_align) + (f * ux).sum(axis=1)
        vy = c_align * speed * np.sin(t_align) + (f * uy).sum(axis=1)
        norm = np.hypot(vx, vy)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(norm > 0, np.minimum(norm, v_max) / norm, 0.0)
        new = np.where(norm > 0, np.arctan2(vy, vx), theta)
        vx, vy = vx * scale, vy * scale
        t_alpha = oracle.wrap_angle(demanded + dtheta)
        cap = min(speed, v_max)
        vx = np.where(alpha, cap * np.cos(t_alpha), vx)
        vy = np.where(alpha, cap * np.sin(t_alpha), vy)
        theta = np.where(alpha, t_alpha, new)
        x = oracle.wrap_position(x + vx, box)
        y = oracle.wrap_position(y + vy, box)
        positions.append(np.column_stack([x, y]))
        headings.append(theta.copy())
    return np.array(positions), np.array(headings), np.array(layers)


def mask(steps, n, p_loss, seed):
    return np.random.default_rng(seed).random((steps, n, n)) >= p_loss


MASKED = {
    "navigation": (FlockingParams(), navigation_scenario()),
    "avoid-regulation-on": (FlockingParams(), avoidance_scenario()),
    "avoid-regulation-off": (FlockingParams(regulation=False), avoidance_scenario()),
    "hops-3": (FlockingParams(hops=3, hop_weights=(50.0, 16.0, 4.0, 1.0)), navigation_scenario()),
    "periodic": (FlockingParams(boundary="periodic", box=4.0, agents=20), PERIODIC),
}


@pytest.mark.parametrize(("p_loss", "delay"), [(0.3, 0), (0.0, 2), (0.3, 1), (0.5, 3)])
@pytest.mark.parametrize("case", list(MASKED))
def test_controllers_with_losses_and_delays_match_the_oracle(case, p_loss, delay):
    params, scenario = MASKED[case]
    steps = 200
    arrive = mask(steps, params.agents, p_loss, seed=11)
    want = oracle_flight(params, scenario, steps, arrive, delay, seed=2, trial=5)
    got = fly_controllers(params, scenario, steps, seed=2, trial=5, arrive=arrive, delay=delay)
    box = float(params.box or 0.0)
    assert oracle.rounded_position_error(got[0], want[0], box).max() < TOL
    assert np.abs(wrap(got[1] - want[1])).max() < TOL
    assert (got[2] == want[2]).all()
    # The masks matter: the ideal flight is another one.
    ideal = fly_controllers(params, scenario, steps, seed=2, trial=5)
    assert np.abs(ideal[0] - got[0]).max() > 1e-6


@pytest.mark.parametrize("case", ["navigation", "avoid-regulation-off", "hops-3", "periodic"])
def test_the_oracle_with_every_message_and_no_delay_is_the_engine(case):
    params, scenario = MASKED[case]
    steps = 200
    every = np.ones((steps, params.agents, params.agents), dtype=bool)
    want = engine_flight(params, scenario, steps, seed=2, trial=5)
    pos, head, layers = oracle_flight(params, scenario, steps, every, 0, seed=2, trial=5)
    box = float(params.box or 0.0)
    assert oracle.rounded_position_error(pos, want.positions, box).max() < TOL
    assert np.abs(wrap(head - want.headings)).max() < TOL
    assert (layers == want.layers[:steps]).all()


RADIO = {
    "loss": (FlockingParams(p_loss=0.3), navigation_scenario()),
    "delay": (FlockingParams(delay=3), navigation_scenario()),
    "loss-delay-hops-3": (
        FlockingParams(hops=3, hop_weights=(50.0, 16.0, 4.0, 1.0), p_loss=0.2, delay=2),
        navigation_scenario(),
    ),
    "nearest-4": (FlockingParams(max_neighbours=4, p_loss=0.1), navigation_scenario()),
    "sensing": (FlockingParams(sigma_pos=0.05, sigma_heading=0.1), navigation_scenario()),
    "everything-avoid-off": (
        FlockingParams(
            regulation=False,
            p_loss=0.3,
            delay=1,
            max_neighbours=5,
            sigma_pos=0.02,
            sigma_heading=0.05,
        ),
        avoidance_scenario(),
    ),
    "periodic": (
        FlockingParams(
            boundary="periodic",
            box=4.0,
            agents=20,
            p_loss=0.2,
            delay=2,
            max_neighbours=6,
            sigma_pos=0.03,
        ),
        PERIODIC,
    ),
    # The dynamics (section 5 below) with the radio: the bounds bind often.
    "loss-binding": (FlockingParams(p_loss=0.3, a_max=0.005, omega_max=0.05),
                     navigation_scenario()),
    "delay-a-max": (FlockingParams(delay=3, a_max=0.005), navigation_scenario()),
    "sensing-omega-max": (FlockingParams(sigma_pos=0.05, sigma_heading=0.1, omega_max=0.05),
                          navigation_scenario()),
    "everything-dynamics-avoid-off": (
        FlockingParams(regulation=False, p_loss=0.3, delay=1, max_neighbours=5, sigma_pos=0.02,
                       sigma_heading=0.05, a_max=0.01, omega_max=0.1, dt=0.8),
        avoidance_scenario(),
    ),
    "periodic-binding": (
        FlockingParams(boundary="periodic", box=4.0, agents=20, p_loss=0.2, delay=2,
                       max_neighbours=6, sigma_pos=0.03, a_max=0.005, omega_max=0.05),
        PERIODIC,
    ),
}  # fmt: skip


@pytest.mark.parametrize("case", list(RADIO))
def test_controllers_with_the_engines_radio_fly_the_engines_flight(case):
    params, scenario = RADIO[case]
    steps = 150
    run = RunParams(threshold=None, max_steps=steps, record_every=1)
    got = run_flight(params, scenario, seed=3, trial=1, run=run)
    rec = got.recording
    counts: list = []
    pos, head, layers = fly_controllers(params, scenario, steps, seed=3, trial=1, radio=True,
                                        counts=counts)  # fmt: skip
    box = float(params.box or 0.0)
    assert oracle.rounded_position_error(pos, rec.positions, box).max() < TOL
    assert np.abs(wrap(head - rec.headings)).max() < TOL
    assert (layers == rec.layers[:steps]).all()
    counts = np.array(counts)
    assert (counts[:, 0] == got.series.delivered[:steps]).all()
    assert (counts[:, 1] == got.series.lost[:steps]).all()
    if params.p_loss > 0:
        assert counts[:, 1].sum() > 0
    # The radio matters: the ideal flight is another one.
    ideal = run_flight(replace(params, p_loss=0.0, delay=0, max_neighbours=None, sigma_pos=0.0,
                               sigma_heading=0.0), scenario, seed=3, trial=1, run=run)  # fmt: skip
    assert np.abs(ideal.recording.positions - rec.positions).max() > 1e-6


# ---------------------------------------------------------------------------
# 5. Dynamics (docs/realworld.md section 2): a_max and omega_max in the controller.

BINDING = {"a_max": 0.005, "omega_max": 0.05}  # the bounds cut most steps' velocities

DYNAMICS = {
    "binding": (FlockingParams(**BINDING), navigation_scenario()),
    "a-max": (FlockingParams(a_max=0.005), navigation_scenario()),
    "omega-max": (FlockingParams(omega_max=0.05), navigation_scenario()),
    "mild-dt": (FlockingParams(a_max=0.02, omega_max=0.3, dt=0.5), navigation_scenario()),
    "avoid-regulation-on": (FlockingParams(a_max=0.005, omega_max=0.06), avoidance_scenario()),
    "obstacles-off": (FlockingParams(regulation=False, a_max=0.01, omega_max=0.1), OBSTACLES),
    "hops-3": (
        FlockingParams(hops=3, hop_weights=(50.0, 16.0, 4.0, 1.0), **BINDING),
        navigation_scenario(),
    ),
    "periodic": (FlockingParams(boundary="periodic", box=4.0, agents=20, **BINDING), PERIODIC),
}


def flown_velocities(pos, head, box, cap):
    """v(k) of steps 0 .. K from the positions (minimum image): v(0) = cap along the heading."""
    d = np.diff(pos, axis=0)
    if box:
        d -= box * np.round(d / box)
    v0 = cap * np.stack([np.cos(head[0]), np.sin(head[0])], axis=-1)
    return np.concatenate([v0[None], d])


def angle_between(a, b):
    """The angle between the vectors of the last axis, atan2(|a x b|, a . b)."""
    if a.shape[-1] == 2:
        cross = np.abs(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])
    else:
        cross = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.arctan2(cross, (a * b).sum(-1))


@pytest.mark.parametrize("case", list(DYNAMICS))
def test_controllers_with_dynamics_fly_the_engines_flight(case):
    params, scenario = DYNAMICS[case]
    steps = 300
    rec = engine_flight(params, scenario, steps, seed=3, trial=1)
    pos, head, layers = fly_controllers(params, scenario, steps, seed=3, trial=1)
    assert rec.positions.shape == pos.shape
    box = float(params.box or 0.0)
    assert oracle.rounded_position_error(pos, rec.positions, box).max() < TOL
    assert np.abs(wrap(head - rec.headings)).max() < TOL
    assert (layers == rec.layers[:steps]).all()
    # The bounds hold at every step, and bind (the informed drone's too).
    dv_max = params.a_max * params.dt
    v = flown_velocities(pos, head, box, min(params.speed, params.v_max))
    change = np.linalg.norm(np.diff(v, axis=0), axis=-1)
    turn = angle_between(v[:-1], v[1:])
    assert (change <= dv_max + 1e-12).all() and (turn <= params.omega_max + 1e-12).all()
    cut = np.isclose(change, dv_max, rtol=0, atol=1e-12)
    turned = np.isclose(turn, params.omega_max, rtol=0, atol=1e-12)
    assert cut.sum() >= (100 if params.a_max < math.inf else 0), cut.sum()
    assert turned.sum() >= (5 if params.omega_max < math.pi else 0), turned.sum()
    assert cut[:, 0].sum() + turned[:, 0].sum() >= 10  # alpha drones obey them too
    # The bounds matter: the flight without them is another one.
    free = engine_flight(replace(params, a_max=math.inf, omega_max=math.pi), scenario, steps,
                         seed=3, trial=1)  # fmt: skip
    assert np.abs(free.positions - rec.positions).max() > 1e-3


@pytest.mark.parametrize("a_max", [math.inf, 0.15])
def test_an_exactly_opposite_velocity_turns_counter_clockwise_as_in_the_engine(a_max):
    """Every drone starts flying backwards, (-0.1, 0) with heading 0: the informed drone's
    desired (0.1, 0) (after the a_max step, (0.05, 0)) is exactly opposite v(0)."""
    params = FlockingParams(noise=0.0, a_max=a_max, omega_max=0.3)
    scenario = Scenario(path=ConstantHeading(0.0), informed_start=(0.5, 0.5),
                        start_region=(0.0, 0.0, 1.5, 1.5), max_steps=100, laps=0)  # fmt: skip
    pos, _ = initial_flock(params, scenario, np.random.default_rng(5))
    n = params.agents
    zeros = np.zeros(n, np.int64)
    state = FlightState(pos, np.zeros(n), zeros, zeros, np.tile([-0.1, 0.0], (n, 1)))
    steps = 100
    rec = engine_flight(params, scenario, steps, state=state)
    got, head, layers = fly_controllers(params, scenario, steps, state=state)
    assert oracle.rounded_position_error(got, rec.positions, 0.0).max() < TOL
    assert np.abs(wrap(head - rec.headings)).max() < TOL
    assert (layers == rec.layers[:steps]).all()
    # Counter-clockwise from (-1, 0) by omega_max, at the speed after the a_max step.
    speed = 0.1 if a_max == math.inf else 0.05
    first = got[1, 0] - got[0, 0]
    want = speed * np.array([-math.cos(0.3), -math.sin(0.3)])
    np.testing.assert_allclose(first, want, rtol=0, atol=1e-15)


def oracle_bounded(desired, previous, heading, dv_max, omega_max):
    """The dynamics' rule of docs/realworld.md section 2 (2D) and section 7 (3D), in numpy.

    Returns the velocity and whether a bound cut the desired one.
    """
    vd, o, e = (np.array(a, dtype=float) for a in (desired, previous, heading))
    change = vd - o
    size = np.linalg.norm(change)
    cut = size > dv_max
    v = o + change * (dv_max / size) if cut else vd
    r = o / np.linalg.norm(o) if np.linalg.norm(o) > 0 else e
    if v.size == 2:
        cross = r[0] * v[1] - r[1] * v[0]
        angle = abs(np.arctan2(cross, r @ v))
        # the side of v; exactly opposite (cross 0): counter-clockwise
        q = (1.0 if cross >= 0 else -1.0) * np.array([-r[1], r[0]])
    else:
        cross = np.linalg.norm(np.cross(r, v))
        angle = np.arctan2(cross, r @ v)
        q = v - (v @ r) * r  # square to r, on v's side
        if cross == 0:  # exactly opposite: z x r, or for r along z (1, 0, 0) (Duff's t1)
            q = np.cross([0.0, 0.0, 1.0], r)
            if not q.any():
                q = np.array([1.0, 0.0, 0.0])
    turned = bool(v.any()) and angle > omega_max
    if turned:
        q = q / np.linalg.norm(q)
        v = np.linalg.norm(v) * (math.cos(omega_max) * r + math.sin(omega_max) * q)
    return v, bool(cut or turned)


def test_bounded_velocity_against_the_numpy_oracle():
    rng = np.random.default_rng(17)
    seen = {"cut": 0, "turned": 0, "free": 0}
    for dim in (2, 3):
        for k in range(400):
            desired = rng.normal(0.0, 0.1, dim)
            previous = rng.normal(0.0, 0.1, dim) if k % 7 else np.zeros(dim)
            heading = rng.normal(size=dim)
            heading /= np.linalg.norm(heading)
            if k % 11 == 0:  # exactly opposite v(k), along an axis (along z too, in 3D)
                previous = np.zeros(dim)
                previous[k % dim] = 0.1 if k % 2 else -0.1
                desired = -rng.uniform(0.5, 3.0) * previous
            dv_max = [math.inf, 0.02, 0.2, 0.0][k % 4]
            omega_max = [math.pi, 0.05, 1.0, 2.5, math.pi][k % 5]
            want, changed = oracle_bounded(desired, previous, heading, dv_max, omega_max)
            got, got_changed = bounded_velocity(desired, previous, heading, dv_max, omega_max)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
            assert got_changed == changed
            seen["cut" if changed and dv_max < math.inf else "free"] += 1
            if omega_max < math.pi and changed:
                seen["turned"] += 1
    assert min(seen.values()) >= 100, seen
    # Exactly opposite in the plane: counter-clockwise; in 3D z x r, for r along z +x.
    v, _ = bounded_velocity((-0.1, 0.0), (0.1, 0.0), (1.0, 0.0), math.inf, 0.3)
    np.testing.assert_allclose(v, (0.1 * math.cos(0.3), 0.1 * math.sin(0.3)), atol=1e-17)
    v, _ = bounded_velocity((0.0, 0.0, -0.1), (0.0, 0.0, 0.1), (0.0, 0.0, 1.0), math.inf, 0.3)
    np.testing.assert_allclose(v, (0.1 * math.sin(0.3), 0.0, 0.1 * math.cos(0.3)), atol=1e-17)


def test_bounded_velocity_is_the_engines_kernel():
    from flocknav.kernels import engine, space3d

    rng = np.random.default_rng(3)
    for k in range(300):
        dim = 2 + k % 2
        desired, previous = rng.normal(0.0, 0.1, (2, dim))
        heading = rng.normal(size=dim)
        heading /= np.linalg.norm(heading)
        if k % 9 == 0:
            previous = -desired
        dv_max = [math.inf, 0.01, 0.1][k % 3]
        om = [math.pi, 0.05, 0.7, 2.0][k % 4]
        got, changed = bounded_velocity(desired, previous, heading, dv_max, om)
        args = (dv_max, om < math.pi, om, math.cos(om), math.sin(om))
        if dim == 2:
            want = engine.bounded_velocity(*desired, *previous, *heading, *args)
        else:
            want = space3d.bounded_velocity3(tuple(desired), tuple(previous), tuple(heading),
                                             *args)  # fmt: skip
        np.testing.assert_allclose(got, want[:dim], rtol=0, atol=1e-17)
        assert changed == want[dim]


unit = st.floats(-1.0, 1.0, allow_subnormal=False)


def direction(x):
    """The unit vector along x (scaled first: tiny components neither underflow)."""
    x = x / np.abs(x).max()
    return x / np.linalg.norm(x)


@settings(max_examples=300, deadline=None)
@given(
    dim=st.sampled_from([2, 3]),
    values=st.lists(unit, min_size=9, max_size=9),
    dv_max=st.one_of(st.just(math.inf), st.floats(0.0, 2.0, allow_subnormal=False)),
    omega_max=st.floats(1e-3, math.pi),
    zero=st.booleans(),
)
def test_the_dynamics_bounds_hold(dim, values, dv_max, omega_max, zero):
    desired = np.array(values[:dim])
    previous = np.zeros(dim) if zero else np.array(values[3 : 3 + dim])
    heading = np.array(values[6 : 6 + dim])
    assume(np.linalg.norm(heading) > 1e-3)
    heading /= np.linalg.norm(heading)
    v, changed = bounded_velocity(desired, previous, heading, dv_max, omega_max)
    v = np.array(v)
    if not changed:
        assert (v == desired).all()
    assert np.linalg.norm(v - previous) <= dv_max * (1 + 1e-12) + 1e-15
    r = direction(previous) if previous.any() else heading
    if v.any():
        assert angle_between(r, direction(v)) <= omega_max + 1e-12
    # the speed cap holds: v lies between two velocities that respect it, or is turned
    speed = max(np.linalg.norm(desired), np.linalg.norm(previous))
    assert np.linalg.norm(v) <= speed * (1 + 1e-12)


def test_the_command_carries_the_velocity_the_next_step_starts_from():
    config = DroneConfig(noise=0.0, a_max=0.01, omega_max=0.2)
    lead = DroneState.start(0, (0.0, 0.0), 0.0, Mission(knows_path=True, heading=math.pi / 2))
    assert lead.velocity is None  # v(0): min(v0, v_max) along the heading
    first = step(config, lead, announce(config, lead), [])
    assert first.state.velocity == (first.vx, first.vy)
    v, _ = bounded_velocity((0.0, 0.1), (0.1, 0.0), (1.0, 0.0), 0.01, 0.2)
    assert (first.vx, first.vy) == v
    # A drone passes its measured velocity: standing still, the turn is from its heading.
    still = replace(lead, velocity=(0.0, 0.0))
    command = step(config, still, announce(config, still), [])
    assert math.hypot(command.vx, command.vy) == pytest.approx(0.01)
    assert command.state.heading == pytest.approx(0.2)
    # With no bound, the command is the one of before (and carries its velocity).
    free = step(DroneConfig(noise=0.0), lead, announce(config, lead), [])
    assert (free.vx, free.vy) == (pytest.approx(0.0, abs=1e-17), 0.1)
    assert free.state.velocity == (free.vx, free.vy)
    assert DroneConfig.from_params(FlockingParams(a_max=0.3, dt=0.5, omega_max=1.0)).dv_max == 0.15


def test_the_realworld_docs_controller_example_runs(capsys):
    text = (ROOT / "docs" / "realworld.md").read_text()
    section = text[text.index("### The per-drone controller") :]
    section = section[: section.index("\n## ")]
    (code,) = code_blocks_of(section)
    exec(compile(code, "docs/realworld.md", "exec"), {})
    assert "within the bounds" in capsys.readouterr().out


def test_a_lost_alpha_message_makes_a_gamma_drone():
    config = DroneConfig()
    lead = DroneState.start(0, (0.0, 0.0), 0.0, Mission(knows_path=True))
    near = DroneState.start(1, (0.5, 0.0), 0.0)
    sent = [announce(config, lead), announce(config, near)]
    assert [m.layer for m in sent] == [1, 3]
    assert relay(config, near, sent[1], sent).layer == 2  # beta: alpha within r
    assert relay(config, near, sent[1], sent[1:]).layer == 3  # the alpha message lost
    assert relay(config, lead, sent[0], []).layer == 1  # alpha whatever it hears


def test_own_and_coincident_messages_are_ignored():
    config = DroneConfig(noise=0.0)
    me = DroneState.start(4, (1.0, 1.0), 0.5)
    own = announce(config, me)
    late_own = Message(4, 0.8, 1.0, 1.0, 0.0, 1)  # its own, of an earlier step
    same_place = Message(7, 1.0, 1.0, 0.0, 1.0, 1)
    alone = step(config, me, own, [])
    assert step(config, me, own, [late_own, same_place]) == alone
    assert alone.vx == pytest.approx(0.1 * math.cos(0.5)) and not alone.alpha


def test_the_informed_drone_advances_its_waypoint():
    config = DroneConfig(noise=0.0)
    mission = Mission(knows_path=True, waypoints=((0.05, 0.0), (0.05, 5.0)), closed=False)
    me = DroneState.start(0, (0.0, 0.0), 0.0, mission)
    command = step(config, me, announce(config, me), [])
    assert command.state.mission.target == 1 and command.state.mission.arrivals == 1
    assert command.vx == pytest.approx(0.1 * math.cos(math.atan2(5.0, 0.05)))


def test_readings_of_a_real_sensor_replace_the_mission_obstacles():
    config = DroneConfig(noise=0.0)
    me = DroneState.start(2, (0.0, 0.0), 0.0)
    wall_ahead = [Reading(0.5, 1.0, None, (0.0, -1.0))]  # tangent flipped to the heading's side
    msg = announce(config, me, wall_ahead)
    assert msg.alpha  # regulation: a detecting drone is alpha
    command = step(config, me, msg, [], readings=wall_ahead)
    assert command.detects and command.alpha
    assert command.vy == pytest.approx(-0.1) and abs(command.vx) < 1e-17
    assert sense(me) == ()


def code_blocks_of(text):
    return re.findall(r"```python\n(.*?)```", text, flags=re.DOTALL)


def code_blocks(path):
    return code_blocks_of(path.read_text())


def test_the_docs_examples_run(capsys):
    blocks = code_blocks(ROOT / "docs" / "control.md")
    assert len(blocks) >= 2
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, "docs/control.md", "exec"), namespace)
    assert "layers of the last step" in capsys.readouterr().out


def test_the_controller_imports_no_numba():
    code = "import sys, flocknav.control; sys.exit('numba' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=False)  # fmt: skip
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: DroneConfig(r_rep=1.0, r_att=1.0), "r_rep: got 1.0, must be < r_att (1.0)"),
        (lambda: DroneConfig(weights=(1.0,)), "weights: got (1.0,), must be at least 2"),
        (lambda: DroneConfig(weights=(1.0, -1.0)), "weights[1]: got -1.0, must be > 0"),
        (lambda: DroneConfig(speed=math.nan), "speed: got nan, must be finite"),
        (lambda: DroneConfig(box=0.0), "box: got 0.0, must be > 0"),
        (lambda: DroneConfig(regulation=1), "regulation: got 1, must be true or false"),
        (lambda: DroneConfig(a_max=0.0), "a_max: got 0.0, must be a number > 0 (inf: no bound)"),
        (lambda: DroneConfig(a_max=math.nan), "a_max: got nan, must be a number > 0"),
        (lambda: DroneConfig(omega_max=4.0), "omega_max: got 4.0, must be in (0, pi]"),
        (lambda: DroneConfig(omega_max=0.0), "omega_max: got 0.0, must be in (0, pi]"),
        (lambda: DroneConfig(dt=-1.0), "dt: got -1.0, must be > 0"),
        (
            lambda: DroneState.start(0, (0.0, 0.0), 0.0, velocity=(0.1, 0.0, 0.0)),
            "velocity: got (0.1, 0.0, 0.0), must be 2 numbers (vx, vy) like the drone",
        ),
        (
            lambda: DroneState(0, 0.0, 0.0, 1.0, 0.0, velocity=(math.inf, 0.0)),
            "velocity: got inf, must be finite",
        ),
        (
            lambda: bounded_velocity((0.1, 0.0), (0.0, 0.0), (1.0, 0.0), -1.0),
            "dv_max: got -1.0, must be a number >= 0",
        ),
        (
            lambda: bounded_velocity((0.1, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0), 1.0),
            "previous: got (0.0, 0.0, 0.0), must be 2 numbers like desired",
        ),
        (lambda: DroneState(0, 0.0, 0.0, 2.0, 0.0), "u, v: got (2.0, 0.0), must be a unit vector"),
        (lambda: DroneState(-1, 0.0, 0.0, 1.0, 0.0), "drone: got -1, must be an integer >= 0"),
        (lambda: Message(0, 0.0, 0.0, 1.0, 0.0, 0), "layer: got 0, must be an integer >= 1"),
        (
            lambda: Mission(waypoints=((0.0, 0.0),), target=1),
            "target: got 1, must be < 1 (the waypoints)",
        ),
        (lambda: Mission(obstacles=("wall",)), "obstacles[0]: got 'wall', must be HalfPlane"),
        (lambda: Reading(0.0, 0.0), "detection: got 0.0, must be > 0"),
        (
            lambda: step(
                DroneConfig(),
                DroneState.start(0, (0.0, 0.0), 0.0),
                Message(0, 0.0, 0.0, 1.0, 0.0, 3),
                [Message(1, 0.5, 0.0, 1.0, 0.0, 9)],
            ),
            "heard: layer 9 of drone 1, must be 1 .. 3",
        ),
    ],
)
def test_bad_input_is_refused_in_one_line(make, message):
    with pytest.raises(ValueError) as info:
        make()
    text = str(info.value)
    assert "\n" not in text and text.startswith(message), text
