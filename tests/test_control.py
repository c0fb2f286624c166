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
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from flocknav import RunParams, trial_seed
from flocknav.control import (
    DroneConfig,
    DroneState,
    Message,
    Mission,
    Reading,
    announce,
    arrives,
    received,
    relay,
    sense,
    step,
)
from flocknav.navigation import (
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


def start(params, scenario, seed, trial):
    """The trial's rng, standing after the initial state's draws, and the controllers' states."""
    rng = np.random.default_rng(trial_seed(seed, trial))
    pos, theta = initial_flock(params, scenario, rng)
    drones = [
        DroneState.start(i, pos[i], theta[i], Mission.from_scenario(scenario, i < params.informed))
        for i in range(params.agents)
    ]
    return rng, drones


def fly_controllers(params, scenario, steps, seed=0, trial=0, arrive=None, delay=0, radio=False,
                    counts=None):  # fmt: skip
    """Fly one controller a drone, drone by drone, for ``steps`` steps.

    ``arrive[k, i, j]``: at step k drone i receives drone j's messages of step
    k - delay, in every round (None: everyone hears everyone). ``radio``: the
    channel of the engine's radio instead (``params``' p_loss, delay and
    sensing noise, decided by the engine's hash with the flight's key; the
    controllers use ``params.max_neighbours``); ``counts`` (a list) then gets
    each step's (delivered, lost) messages in range. Returns positions
    (steps + 1, N, 2), headings (steps + 1, N) and the layers of steps 0 ..
    steps - 1 (steps, N).
    """
    config = DroneConfig.from_params(params)
    rng, drones = start(params, scenario, seed, trial)
    n = params.agents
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
                dx = oracle.minimum_image_vector(np.array(d.x - m.x), np.array(d.y - m.y),
                                                 float(params.box or 0.0))  # fmt: skip
                d2 = float(dx[0] * dx[0] + dx[1] * dx[1])
                if d2 > 0.0 and math.sqrt(d2) <= config.reach:
                    if arrives(key, k, i, j, params.p_loss):
                        got += 1
                    else:
                        lost += 1
        return (got, lost)

    sent_by_step = []  # every round's messages of every step
    positions = [[(d.x, d.y) for d in drones]]
    headings = [[d.heading for d in drones]]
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
        if params.noise > 0:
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
        positions.append([(d.x, d.y) for d in drones])
        headings.append([d.heading for d in drones])
    return np.array(positions), np.array(headings), np.array(layers)


def engine_flight(params, scenario, steps, seed=0, trial=0):
    run = RunParams(threshold=None, max_steps=steps, record_every=1)
    return run_flight(params, scenario, seed=seed, trial=trial, run=run).recording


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
}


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


def code_blocks(path):
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.DOTALL)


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
        (
            lambda: DroneConfig.from_params(SimpleNamespace(a_max=0.01)),  # (FlockingParams')
            "a_max: got 0.01, must be inf",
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
