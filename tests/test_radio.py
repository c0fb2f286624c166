"""Radio conditions of flights (docs/realworld.md section 5; SPEC section 13).

Loss, delay, the nearest K messages and sensing noise, in the compiled
engine: defaults bit for bit, total loss, the delay against the numpy oracle
of tests/test_control.py given the engine's own loss decisions, the hash and
the noise's statistics, the message counts, bad input. (The agreement with
N controllers flown drone by drone is in tests/test_control.py.)
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats
from typer.testing import CliRunner

from flocknav import RunParams, control, trial_seed
from flocknav.cli import app
from flocknav.control import arrives, link_uniform
from flocknav.kernels import radio as kradio
from flocknav.navigation import (
    FlockingParams,
    Scenario,
    avoidance_scenario,
    initial_flock,
    navigation_scenario,
    radio_key,
    run_flight,
)
from flocknav.scenarios.paths import ConstantHeading
from flocknav.setups import build
from tests import oracle
from tests.test_control import MASKED, oracle_flight, wrap

runner = CliRunner()
TOL = 1e-12


def _same(a, b):
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.headings, b.headings)
    assert np.array_equal(a.series.layer_counts, b.series.layer_counts)
    assert a.min_distance == b.min_distance and a.drone_collisions == b.drone_collisions


def _run(params, scenario, steps, seed=2, trial=5):
    run = RunParams(threshold=None, max_steps=steps, record_every=1)
    return run_flight(params, scenario, seed=seed, trial=trial, run=run)


# --- defaults ----------------------------------------------------------------------


@pytest.mark.parametrize("scenario", [navigation_scenario(), avoidance_scenario()])
def test_explicit_defaults_are_the_plain_flight_bit_for_bit(scenario):
    scenario = replace(scenario, max_steps=400)
    plain = run_flight(FlockingParams(), scenario, seed=4, trial=2)
    explicit = FlockingParams(p_loss=0.0, delay=0, max_neighbours=None, sigma_pos=0.0,
                              sigma_heading=0.0)  # fmt: skip
    assert not explicit.radio and explicit.max_neighbours is None
    _same(plain, run_flight(explicit, scenario, seed=4, trial=2))
    assert plain.series.delivered is None and plain.messages_delivered == 0


def test_a_radio_that_changes_nothing_flies_the_ideal_flight():
    """Radio on (K = N keeps every message): the whole radio pipeline, to rounding."""
    params = FlockingParams(noise=0.2)
    scenario = replace(navigation_scenario(), max_steps=300)
    ideal = _run(params, scenario, 300)
    radio = _run(replace(params, max_neighbours=params.agents), scenario, 300)
    assert oracle.rounded_position_error(radio.recording.positions,
                                         ideal.recording.positions, 0.0).max() < TOL  # fmt: skip
    assert (radio.recording.layers == ideal.recording.layers).all()
    assert radio.messages_lost == 0 and radio.messages_delivered > 0


def test_sensing_noise_zero_is_no_sensing_noise_bit_for_bit():
    scenario = replace(navigation_scenario(), max_steps=200)
    # (K = N keeps every message, through the lists of messages that sensing noise needs)
    lossy = FlockingParams(p_loss=0.25, delay=1, max_neighbours=15)
    # (sigma 0 is the default, so the noisy branch is run with noise that vanishes in rounding)
    explicit = replace(lossy, sigma_pos=1e-300, sigma_heading=1e-300)
    _same(_run(lossy, scenario, 200), _run(explicit, scenario, 200))
    # ... and the radio's key leaves the flight's own stream alone: with every
    # message lost from the start nobody hears anyone in either flight.
    assert _run(replace(lossy, p_loss=1.0), scenario, 200).messages_delivered == 0


@pytest.mark.parametrize("delay", [0, 3])
def test_keeping_every_message_without_lists_is_the_flight_with_them(delay):
    """No nearest K and no sensing noise: the receivers keep no lists of messages (a
    vectorised pass, sums in another order); K = N keeps every message through the lists."""
    scenario = replace(navigation_scenario(), max_steps=200)
    every = FlockingParams(p_loss=0.25, delay=delay, noise=0.2)
    a = _run(every, scenario, 200)
    b = _run(replace(every, max_neighbours=every.agents), scenario, 200)
    assert oracle.rounded_position_error(a.recording.positions, b.recording.positions,
                                         0.0).max() < TOL  # fmt: skip
    assert (a.recording.layers == b.recording.layers).all()
    assert (a.messages_delivered, a.messages_lost) == (b.messages_delivered, b.messages_lost)
    assert a.messages_lost > 0


# --- loss ----------------------------------------------------------------------------


@pytest.mark.parametrize("delay", [0, 2])
def test_total_loss_followers_fly_straight(delay):
    """p_loss = 1: nobody hears anybody; a follower keeps its heading and feels no force."""
    params = FlockingParams(noise=0.0, p_loss=1.0, delay=delay)
    scenario = replace(navigation_scenario(), max_steps=120)
    r = _run(params, scenario, 120)
    step = np.diff(r.recording.positions, axis=0)[:, params.informed :]
    h0 = r.recording.headings[0, params.informed :]
    speed = min(params.c_align * params.speed, params.v_max)
    want = speed * np.stack([np.cos(h0), np.sin(h0)], axis=-1)
    assert np.abs(step - want[None]).max() < 1e-15
    # Every follower is gamma (no alpha message arrives), the informed drone alpha.
    layers = r.recording.layers[:, params.informed :]
    assert (layers == 3).all() and (r.recording.layers[:, 0] == 1).all()
    assert r.messages_delivered == 0 and r.messages_lost > 0
    if delay:
        assert (r.series.lost[:delay] == 0).all()  # nothing was sent yet


def test_the_loss_rate_is_p_loss():
    params = FlockingParams(agents=40, p_loss=0.3)
    scenario = replace(navigation_scenario(), max_steps=300)
    r = _run(params, scenario, 300)
    total = r.messages_delivered + r.messages_lost
    assert total > 20_000
    assert abs(r.messages_lost / total - 0.3) < 4 * math.sqrt(0.3 * 0.7 / total)
    assert r.series.delivered.sum() == r.messages_delivered
    assert r.outcome()["messages_lost"] == r.messages_lost


# --- delay and loss against the oracle ------------------------------------------------


def engine_mask(params, scenario, steps, seed, trial):
    """The engine's loss decisions arrive[k, i, j], recomputed from its hash."""
    rng = np.random.default_rng(trial_seed(seed, trial))
    initial_flock(params, scenario, rng)
    key = radio_key(rng)
    n = params.agents
    return np.array(
        [[[arrives(key, k, i, j, params.p_loss) for j in range(n)] for i in range(n)]
         for k in range(steps)]
    )  # fmt: skip


@pytest.mark.parametrize(("p_loss", "delay"), [(0.0, 2), (0.3, 1), (0.5, 3), (0.3, 0)])
@pytest.mark.parametrize("case", ["navigation", "avoid-regulation-off", "hops-3", "periodic"])
def test_delay_and_loss_match_the_oracle(case, p_loss, delay):
    """A drone aligns with the headings of step k - delay (the oracle, the same history)."""
    params, scenario = MASKED[case]
    params = replace(params, p_loss=p_loss, delay=delay)
    steps = 150
    arrive = engine_mask(params, scenario, steps, seed=2, trial=5)
    want = oracle_flight(params, scenario, steps, arrive, delay, seed=2, trial=5)
    got = _run(params, scenario, steps).recording
    box = float(params.box or 0.0)
    assert oracle.rounded_position_error(got.positions, want[0], box).max() < TOL
    assert np.abs(wrap(got.headings - want[1])).max() < TOL
    assert (got.layers[:steps] == want[2]).all()


def test_a_delayed_alpha_message_decides_the_layer():
    """Two drones: the follower is beta once the leader's message of step k - d arrives."""
    scenario = Scenario(path=ConstantHeading(0.0), informed_start=(0.0, 0.0),
                        start_region=(0.5, -0.01, 0.51, 0.01), start_heading=0.0,
                        max_steps=10, laps=0)  # fmt: skip
    r = _run(FlockingParams(agents=2, noise=0.0, delay=3), scenario, 10)
    assert list(r.recording.layers[:6, 1]) == [3, 3, 3, 2, 2, 2]


# --- max_neighbours ---------------------------------------------------------------------


def test_max_neighbours_bounds_the_messages_used():
    """K = 1: a drone aligns with its nearest message only (a chain, not a flock)."""
    params = FlockingParams(agents=30)
    scenario = replace(navigation_scenario(), max_steps=300)
    one = _run(replace(params, max_neighbours=1), scenario, 300)
    all_ = _run(params, scenario, 300)
    assert np.abs(one.recording.positions - all_.recording.positions).max() > 1e-3
    # The delivered count is of the messages received, before the K nearest are kept.
    assert one.messages_delivered > 30 * 301


# --- sensing noise ----------------------------------------------------------------------


def test_the_hash_is_the_controllers_bit_for_bit():
    rng = np.random.default_rng(0)
    for _ in range(2000):
        key = int(rng.integers(0, 2**63)) * 2 + int(rng.integers(0, 2))
        args = (int(rng.integers(0, 10**6)), int(rng.integers(0, 10**5)),
                int(rng.integers(0, 10**5)), int(rng.integers(0, 5)))  # fmt: skip
        assert kradio.link_uniform(np.uint64(key), *args) == link_uniform(key, *args)


def test_the_sensing_noise_is_gaussian():
    """The received positions' errors (per axis) and heading turns: N(0, 1) after scaling."""
    key = radio_key(np.random.default_rng(7))
    z = np.array([control._gaussians(key, 5, i, j, s)
                  for i in range(60) for j in range(60) for s in (1, 3)])  # fmt: skip
    for i, j, s in ((0, 1, 1), (7, 3, 3), (59, 58, 1)):  # the engine's, to the last bit
        h = np.uint64(key)
        for value in (5, i, j):
            h = np.uint64(kradio._chain(h, value))
        assert kradio._gaussians(h, s) == control._gaussians(key, 5, i, j, s)
    x, y, h = z[0::2, 0], z[0::2, 1], z[1::2, 0]
    for sample in (x, y, h):
        assert stats.kstest(sample, "norm").pvalue > 1e-3
    assert abs(np.corrcoef(x, y)[0, 1]) < 0.05
    assert np.abs(z).max() <= kradio.NOISE_BOUND


def test_sensing_noise_reaches_the_flight():
    """A still leader and a follower 0.5 east (v0 = 0): repulsion through noisy positions."""
    scenario = Scenario(path=ConstantHeading(0.0), informed_start=(0.0, 0.0),
                        start_region=(0.5, -1e-9, 0.5 + 1e-9, 1e-9), start_heading=0.0,
                        max_steps=40, laps=0)  # fmt: skip
    base = FlockingParams(agents=2, noise=0.0, speed=0.0)
    quiet = _run(base, scenario, 40)
    noisy = _run(replace(base, sigma_pos=0.05), scenario, 40)
    assert np.abs(np.diff(quiet.recording.positions[:, 1, 1])).max() < 1e-8
    assert np.abs(np.diff(noisy.recording.positions[:, 1, 1])).max() > 1e-4
    assert (noisy.recording.positions[:, 0] == 0.0).all()  # the leader stays put


# --- set-ups and bad input -------------------------------------------------------------


def test_keys_reach_the_params():
    params, _ = build("avoid", {"p_loss": 0.2, "delay": 3, "max_neighbours": 7,
                                       "sigma_pos": 0.01, "sigma_heading": 0.02})  # fmt: skip
    assert (params.p_loss, params.delay, params.max_neighbours) == (0.2, 3, 7)
    assert (params.sigma_pos, params.sigma_heading) == (0.01, 0.02)
    result = runner.invoke(app, ["avoid", "--trials", "1", "--quiet", "--json", "--p-loss", "0.2",
                                 "--delay", "2", "--max-neighbours", "5", "--sigma-pos", "0.01",
                                 "--sigma-heading", "0.01"])  # fmt: skip
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (["--p-loss", "1.5"], "p_loss"),
        (["--p-loss", "-0.1"], "p_loss"),
        (["--delay", "-1"], "delay"),
        (["--delay", "301"], "delay"),
        (["--max-neighbours", "-1"], "max_neighbours"),
        (["--max-neighbours", "0"], "max_neighbours"),
        (["--sigma-pos", "-0.1"], "sigma_pos"),
        (["--sigma-pos", "nan"], "sigma_pos"),
        (["--sigma-heading", "-1"], "sigma_heading"),
    ],
)
def test_cli_bad_inputs_exit_2_with_one_line(args, name):
    result = runner.invoke(app, ["avoid", "--trials", "1", "--quiet", *args])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {name}"), result.stderr
    assert "Traceback" not in result.output


def test_a_delay_longer_than_the_run_is_refused():
    with pytest.raises(ValueError, match=r"^delay: got 11, must be <= max_steps \(10\)$"):
        run_flight(FlockingParams(delay=11), replace(navigation_scenario(), max_steps=10))
    with pytest.raises(ValueError, match=r"^max_neighbours: got -2, must be an integer >= 1"):
        FlockingParams(max_neighbours=-2)


# --- the receive stage against a plain oracle --------------------------------------------


def _minimum_image(d, box):
    if box > 0:
        return np.where(d > box / 2, d - box, np.where(d < -box / 2, d + box, d))
    return d


def oracle_receive(case, k, src, dst):
    """Stage 4 by the rules of docs/realworld.md section 5, receiver by receiver, in Python.

    Returns, by sorted position, each receiver's kept messages (sender, d2,
    dx, dy, u, v, in (d2, sender) order), its layer codes of rounds 1 .. H - 1
    and its sums (SA, CA, FX, FY), and the step's delivered and lost counts.
    With no delay (``src == dst``) the messages are this step's broadcasts.
    """
    s, ids, alpha, gone, ring, settings, box, weights, ra2, forces = case
    p_loss, sigma_pos, sigma_heading, max_nb, reach, radius, key, far = settings
    r_rep, r_att, k_rep, k_att = forces
    key = int(key)
    n = s.shape[1]
    hops = ring[5].shape[1]
    live = ~gone if gone.shape[0] else np.ones(n, np.bool_)
    sx, sy, su, sv, sok = (a[src].copy() for a in ring[:5])
    code = ring[5][src].copy()
    if src == dst:  # (this step's broadcasts)
        sx[ids], sy[ids], su[ids], sv[ids], sok[ids] = s[0], s[1], s[2], s[3], live
        code[0, ids] = np.where(alpha, 1, far)
    kept = []
    delivered = lost = 0
    for p in range(n):
        i = int(ids[p])
        heard = []
        for j in np.flatnonzero(sok) if live[p] else []:
            j = int(j)
            if j == i:
                continue
            xj, yj = sx[j], sy[j]
            if sigma_pos > 0:
                z1, z2 = control._gaussians(key, k, i, j, 1)
                xj, yj = xj + sigma_pos * z1, yj + sigma_pos * z2
            dx = float(_minimum_image(s[0, p] - xj, box))
            dy = float(_minimum_image(s[1, p] - yj, box))
            d2 = dx * dx + dy * dy
            if not (d2 > 0 and (d2 <= reach * reach or math.sqrt(d2) <= reach)):
                continue
            if not arrives(key, k, i, j, p_loss):
                lost += 1
                continue
            u, v = su[j], sv[j]
            if sigma_heading > 0:
                z3, _ = control._gaussians(key, k, i, j, 3)
                u, v = control._turn(u, v, sigma_heading * z3)
            heard.append((d2, j, dx, dy, u, v))
        delivered += len(heard)
        heard.sort(key=lambda m: (m[0], m[1]))
        kept.append(heard[:max_nb] if max_nb > 0 else heard)
    codes = np.zeros((hops - 1, n), np.int64)  # (by sorted position)
    for r in range(1, hops):
        for p in range(n):
            near = [code[r - 1, m[1]] + 1 for m in kept[p] if m[0] <= radius * radius]
            codes[r - 1, p] = 1 if alpha[p] else min([far, *near]) if live[p] else far
        if src == dst:  # (round r of this step, heard in round r + 1)
            code[r, ids] = codes[r - 1]
    sums = []
    for p in range(n):
        sa = ca = fx = fy = 0.0
        for d2, j, dx, dy, u, v in kept[p] if live[p] and not alpha[p] else []:
            if d2 <= ra2:
                w = weights[code[hops - 1, j]]
                ca += w * u
                sa += w * v
            d = math.sqrt(d2)
            if d <= r_att:
                f = (r_rep - d) / d * (k_rep if d <= r_rep else k_att)
                fx += f * dx
                fy += f * dy
        sums.append((sa, ca, fx, fy))
    return kept, codes.T.tolist(), sums, delivered, lost


def receive_case(seed, n, box, hops=2, p_loss=0.3, sigma_pos=0.0, sigma_heading=0.0, max_nb=5,
                 failed=0.0, silent=0.1, lattice=False):  # fmt: skip
    """A random stage-4 input: the receivers (in random order), the senders' slot, the settings.

    ``box``: the periodic box's side (0: the open plane, the senders' positions
    then spread wider than the receivers'); ``lattice``: positions on a grid
    of step 0.5, so that many distances are equal (ties by label) and some
    exactly R; ``silent``, ``failed``: the fractions that sent nothing and
    that receive nothing.
    """
    rng = np.random.default_rng(seed)
    side = box if box > 0 else 6.0
    if lattice:
        pts = np.arange(0.0, side, 0.5)
        pos = np.stack([rng.choice(pts, n), rng.choice(pts, n)])
        sent = np.stack([rng.choice(pts, n), rng.choice(pts, n)])
    else:
        pos = rng.uniform(0, side, (2, n))
        sent = (pos + rng.normal(0, 0.4, (2, n))) % side if box > 0 else rng.uniform(-1, 7, (2, n))
    th = rng.uniform(-np.pi, np.pi, n)
    s = np.zeros((5, n))
    s[0], s[1], s[2], s[3], s[4] = pos[0], pos[1], np.cos(th), np.sin(th), th
    ids = rng.permutation(n)
    alpha = rng.random(n) < 0.1
    gone = rng.random(n) < failed if failed > 0 else np.zeros(0, np.bool_)
    slots, src = 3, 1
    far = hops + 1
    ring = (np.zeros((slots, n)), np.zeros((slots, n)), np.zeros((slots, n)),
            np.zeros((slots, n)), np.zeros((slots, n), np.bool_),
            np.full((slots, hops, n), far, np.int64))  # fmt: skip
    ring[0][src], ring[1][src] = sent[0], sent[1]
    ph = rng.uniform(-np.pi, np.pi, n)
    ring[2][src], ring[3][src] = np.cos(ph), np.sin(ph)
    ring[4][src] = rng.random(n) >= silent
    ring[5][src] = rng.integers(1, far + 1, (hops, n))
    key = np.uint64(radio_key(rng))
    settings = (p_loss, sigma_pos, sigma_heading, max_nb, 1.0, 0.8, key, far)
    weights = np.array([0.0, *np.geomspace(50.0, 1.0, hops + 1)])
    forces = (0.7, 1.0, 0.05 / 0.7, 0.001 / 0.3)
    return (s, ids, alpha, gone, ring, settings, box, weights, 0.9**2, forces), src


def engine_receive(case, k, src, dst):
    """The compiled stage 4 on ``case`` (as kernels.engine.run calls it)."""
    s, ids, alpha, gone, ring, settings, box, weights, ra2, forces = case
    ring = tuple(a.copy() for a in ring)
    n = s.shape[1]
    small = np.empty(4)  # (the kept messages' arrays are grown as needed)
    csr = (np.zeros(n + 1, np.int64), np.empty(4, np.int64), small, small.copy(), small.copy(),
           small.copy(), small.copy())  # fmt: skip
    out = np.full((7, n), np.nan)
    csr, _, delivered, lost, _ = kradio.radio_receive(
        s, ids, alpha, gone, ring, src, dst, k, settings, box, csr, kradio.radio_work(n),
        (weights, ra2, forces, out),
    )  # fmt: skip
    codes = ring[5][dst][1:][:, ids].T.tolist()
    return csr, codes, out[:4].T, delivered, lost


RECEIVE = {
    "periodic": {"n": 160, "box": 6.0},
    "periodic, 10 cells a side (blocks without a shift: plain differences)": {
        "n": 420,
        "box": 10.0,
    },
    "periodic, noise": {"n": 160, "box": 6.0, "sigma_pos": 0.1, "sigma_heading": 0.2},
    "periodic, failed and silent": {"n": 160, "box": 6.0, "failed": 0.2, "silent": 0.3},
    "small periodic box (every sender, minimum image)": {"n": 40, "box": 2.5},
    "small periodic box, noise": {"n": 40, "box": 4.0, "sigma_pos": 0.15},
    "open plane": {"n": 160, "box": 0.0},
    "open plane, noise": {"n": 160, "box": 0.0, "sigma_pos": 0.05, "max_nb": 3},
    "lattice: equal distances": {"n": 160, "box": 6.0, "lattice": True, "max_nb": 4},
    "lattice, open plane": {"n": 120, "box": 0.0, "lattice": True, "max_nb": 2},
    "hops 3, every message": {"n": 160, "box": 6.0, "hops": 3, "p_loss": 0.0, "max_nb": 0},
    "many neighbours": {"n": 400, "box": 4.0, "p_loss": 0.1, "max_nb": 40},
    # Every message kept, no sensing noise, H = 2: no lists (radio._receive_all).
    "every message (no lists)": {"n": 160, "box": 6.0, "max_nb": 0},
    "every message, 10 cells a side": {"n": 420, "box": 10.0, "max_nb": 0},
    "every message, failed and silent": {
        "n": 160,
        "box": 6.0,
        "failed": 0.2,
        "silent": 0.3,
        "max_nb": 0,
    },
    "every message, open plane": {"n": 160, "box": 0.0, "max_nb": 0},
    "every message, lattice": {"n": 160, "box": 6.0, "lattice": True, "max_nb": 0},
}


@pytest.mark.parametrize("case", list(RECEIVE))
@pytest.mark.parametrize("delay", [0, 2])
def test_receive_matches_the_oracle(case, delay):
    """Kept messages (exactly), layer codes, counts (exactly) and sums (to 1e-12)."""
    inputs, src = receive_case(11, **RECEIVE[case])
    dst = src if delay == 0 else 0
    k = 7
    want = oracle_receive(inputs, k, src, dst)
    want_kept, want_codes, want_sums, want_delivered, want_lost = want
    csr, codes, sums, delivered, lost = engine_receive(inputs, k, src, dst)
    assert (delivered, lost) == (want_delivered, want_lost)
    assert want_delivered > 0 and (lost > 0 or inputs[5][0] == 0.0)
    assert codes == want_codes
    scale = 1.0 + np.abs(np.array(want_sums)).max()
    assert np.abs(sums - np.array(want_sums)).max() <= TOL * scale
    cfg = RECEIVE[case]
    lists = not (cfg.get("max_nb", 5) == 0 and cfg.get("hops", 2) == 2
                 and not cfg.get("sigma_pos") and not cfg.get("sigma_heading"))  # fmt: skip
    assert (csr[0][0] >= 0) == lists  # (off[0] = -1: no lists, the sums taken in the pass)
    if delay == 0 and lists:  # the kept messages themselves, in (distance, sender) order
        off, nj, ndx, ndy, nd2, nu, nv = csr
        for p, heard in enumerate(want_kept):
            at = slice(off[p], off[p + 1])
            got = sorted(zip(nd2[at], nj[at], ndx[at], ndy[at], nu[at], nv[at], strict=True),
                         key=lambda m: (m[0], m[1]))  # fmt: skip
            assert [tuple(map(float, m)) for m in got] == [tuple(map(float, m)) for m in heard]


def test_the_lattice_case_has_ties_and_messages_at_the_range():
    """The lattice case exercises what it is for: equal distances beyond the K-th, d = R."""
    inputs, src = receive_case(11, **RECEIVE["lattice: equal distances"])
    s, _, _, _, ring = inputs[:5]
    dx = _minimum_image(s[0][:, None] - ring[0][src][None], 6.0)
    dy = _minimum_image(s[1][:, None] - ring[1][src][None], 6.0)
    d2 = dx * dx + dy * dy
    assert (d2 == 1.0).sum() > 100  # (exactly R = 1 away: in range)
    kept = oracle_receive(inputs, 7, src, 0)[0]
    ties = sum(len(h) == 4 and any(m[0] == h[-1][0] for m in h[:-1]) for h in kept)
    assert ties > 10


# Each of _nearest's ways: (c, keep) ranges of the count of all, of the messages within the
# first 16's keep-th distance, the selection sort, and the count of all with many kept.
NEAREST_WAYS = {"count": ((2, 24), (1, 23)), "first 16": ((25, 300), (1, 16)),
                "selection": ((136, 300), (17, 37)), "many kept": ((25, 64), (17, 63))}  # fmt: skip


@pytest.mark.parametrize("way", NEAREST_WAYS)
@pytest.mark.parametrize("seed", range(12))
def test_nearest_is_the_full_sorts_first_k(way, seed):
    """The nearest K of c messages by (distance, label): the sort's first K, in that order."""
    rng = np.random.default_rng(seed)
    (c_lo, c_hi), (k_lo, k_hi) = NEAREST_WAYS[way]
    c = int(rng.integers(c_lo, c_hi + 1))
    keep = int(rng.integers(k_lo, min(k_hi, c - 1, (c - 1) // 8 if way == "selection" else c) + 1))
    levels = int(rng.integers(1, 2 * c)) if seed % 2 else 10**9  # (few: many equal distances)
    md2 = rng.integers(1, levels + 1, c) / levels
    mj = rng.permutation(10 * c)[:c]
    rank = np.full(c, -1)
    kradio._nearest(mj, md2, c, keep, rank, np.empty(c, np.int64), np.empty(c + 8))
    want = sorted(range(c), key=lambda e: (md2[e], mj[e]))[:keep]
    assert list(rank[:keep]) == want


# --- the compiled pieces against plain oracles ---------------------------------------


RECEIVE_DENSE = {"n": 900, "box": 6.0, "p_loss": 0.3, "max_nb": 7}


@pytest.mark.parametrize("delay", [0, 2])
def test_receive_matches_the_oracle_in_dense_exact_blocks(delay):
    """Blocks inside the box of more than 64 candidates (the exact pass, 64 at a time)."""
    inputs, src = receive_case(12, **RECEIVE_DENSE)
    sent_x, sent_y = inputs[4][0][src], inputs[4][1][src]
    side = 6.0 / 5  # (5 cells a side: the block of cell (1, 1) is inside the box)
    assert ((sent_x < 3 * side) & (sent_y < 3 * side)).sum() > 3 * 64
    dst = src if delay == 0 else 0
    want_kept, want_codes, want_sums, want_delivered, want_lost = oracle_receive(
        inputs, 7, src, dst
    )
    csr, codes, sums, delivered, lost = engine_receive(inputs, 7, src, dst)
    assert (delivered, lost) == (want_delivered, want_lost) and lost > 0
    assert codes == want_codes
    scale = 1.0 + np.abs(np.array(want_sums)).max()
    assert np.abs(sums - np.array(want_sums)).max() <= TOL * scale
    if delay == 0:
        off, nj, ndx, ndy, nd2, nu, nv = csr
        for p, heard in enumerate(want_kept):
            at = slice(off[p], off[p + 1])
            got = list(zip(nd2[at], nj[at], ndx[at], ndy[at], nu[at], nv[at], strict=True))
            assert [tuple(map(float, m)) for m in got] == [tuple(map(float, m)) for m in heard]


@pytest.mark.parametrize("seed", range(6))
def test_keep_arrived_is_the_documented_loss_draw(seed):
    """The integer loss test (top 53 bits against _loss_bound) is control.arrives, bit for
    bit: at random p_loss, and at p_loss a message's draw (not lost: u < p_loss) or next to it."""
    rng = np.random.default_rng(seed)
    key = int(rng.integers(0, 2**63))
    k, i = int(rng.integers(0, 1000)), int(rng.integers(0, 500))
    c = 60
    mj = rng.permutation(500)[:c].astype(np.int64)
    draws = [link_uniform(key, k, i, int(j), 0) for j in mj]
    u0 = draws[int(rng.integers(0, c))]
    cases = [float(rng.random()), u0, float(np.nextafter(u0, 1.0)),
             float(np.nextafter(u0, 0.0)), 1.0, 5e-324, 0.5]  # fmt: skip
    hk = np.uint64(kradio._chain(np.uint64(kradio._chain(np.uint64(key), k)), i))
    for p in cases:
        mt = np.arange(c)
        js = mj.copy()
        md2 = rng.random(c)
        d2 = md2.copy()
        kept = kradio._keep_arrived(hk, kradio._loss_bound(p), c, mt, js, md2)
        want = [e for e in range(c) if arrives(key, k, i, int(mj[e]), p)]
        assert kept == len(want), p
        assert list(mt[:kept]) == want and list(js[:kept]) == list(mj[want])
        assert np.array_equal(md2[:kept], d2[want])
        assert [draws[e] >= p for e in range(c)] == [e in want for e in range(c)]
    assert kradio._loss_bound(0.0) == 0 and kradio._loss_bound(1.0) == 2**53


def _stats_oracle(x, y, box, reach2, s2):
    """CLOSE and ZERO per drone (each counting itself) and the smallest d^2 in (0, reach2]."""
    with np.errstate(invalid="ignore"):
        dx, dy = oracle.displacements(x, y, box)
        d2 = dx * dx + dy * dy
    near = (d2 > 0.0) & (d2 <= reach2)
    return (
        (d2 < s2).sum(1).astype(float),
        (d2 == 0.0).sum(1).astype(float),
        (d2[near].min() if near.any() else math.inf),
    )


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize(("n", "box"), [(400, 9.0), (300, 0.0), (30, 2.5), (500, 3.2)])
def test_pair_stats_are_the_flight_pass_statistics(seed, n, box):
    """radio.pair_stats: exactly all_sums(stats_only)'s counts and minimum, and numpy's."""
    from flocknav.kernels import flocking
    from flocknav.kernels.grid import grid_shape, is_small_box
    from flocknav.kernels.stages import resort

    rng = np.random.default_rng(seed)
    side = box if box > 0 else 7.0
    x = rng.uniform(0.0, np.nextafter(side, 0.0), n)
    y = rng.uniform(0.0, np.nextafter(side, 0.0), n)
    x[1], y[1] = x[0], y[0]  # two drones at one point
    x[5:8], y[5:8] = x[20] + 0.03, y[20]  # three at one point, 0.03 from a fourth
    s = np.zeros((5, n))
    s[0], s[1] = x, y
    reach, safety = 1.0, 0.1
    grid = grid_shape(s[0], s[1], box, reach)
    brute = is_small_box(grid[0], box)
    start = np.zeros(grid[0] * grid[1] + 1, np.int64)
    if not brute:
        out = np.empty_like(s)
        resort(s, np.zeros(n, bool), np.arange(n), grid, np.empty(n, np.int64), start, out,
               np.zeros(n, bool), np.empty(n, np.int64))  # fmt: skip
        s = out
    s[0, 3] = math.inf  # a failed drone, masked as the engine masks it
    args = (s, box, grid, start, brute, reach**2, safety**2)
    got = np.full((flocking.NSUM, n), np.nan)
    best2, band = kradio.pair_stats(*args, math.inf, got, kradio.stats_band(1))  # (grown)
    want = np.full_like(got, np.nan)
    none = np.empty(0)
    want2 = flocking.all_sums(s, none, none, box, grid, start, brute, 0.0, (0.0, 0.0, 0.0, 0.0),
                              reach**2, safety**2, math.inf, want, True)  # fmt: skip
    assert best2 == want2
    rows = [flocking.CLOSE, flocking.ZERO]
    assert np.array_equal(got[rows], want[rows])
    close, zero, near2 = _stats_oracle(s[0], s[1], box, reach**2, safety**2)
    assert np.array_equal(got[flocking.CLOSE], close)
    assert np.array_equal(got[flocking.ZERO], zero)
    assert best2 == pytest.approx(near2, rel=1e-12)
    assert zero.max() >= 2.0  # (the coincident drones, one of them perhaps the failed one)
    # A flight's best so far below every pair: no closest search, best2 unchanged.
    again = np.full_like(got, np.nan)
    assert kradio.pair_stats(*args, 0.0, again, band)[0] == 0.0
    assert np.array_equal(again[rows], got[rows])
