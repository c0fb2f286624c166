"""3D alignment trials (SPEC section 10, docs/3d.md): the kernel against a numpy oracle."""

from __future__ import annotations

import dataclasses
import math

import networkx as nx
import numpy as np
import pytest
from scipy import stats
from typer.testing import CliRunner

from flocknav import AlignmentParams, RunParams
from flocknav.cli import app
from flocknav.params import DENSITY_3D, box_for_density, layer_weights
from flocknav.simulate import run_trial, run_trials, trial_seed
from flocknav.state import State, State3, consistency_3d, initial_state_3d, unit_vectors

runner = CliRunner()
ONE = RunParams(threshold=None, max_steps=1)


def _mi(d: np.ndarray, box: float) -> np.ndarray:
    """Minimum image per axis (box 0: open space)."""
    if box <= 0.0:
        return d
    return np.where(d > box / 2, d - box, np.where(d < -box / 2, d + box, d))


def _adjacency(pos: np.ndarray, box: float, radius: float) -> np.ndarray:
    d = _mi(pos[None, :, :] - pos[:, None, :], box)
    d2 = (d * d).sum(axis=-1)
    return (d2 > 0.0) & (d2 <= radius * radius)


def _layers(adj: np.ndarray, alpha: np.ndarray, hops: int) -> np.ndarray:
    """Layer codes 1 + hops to the nearest alpha drone, capped at H + 1 (a numpy BFS)."""
    n = len(alpha)
    code = np.full(n, hops + 1)
    code[alpha] = 1
    frontier = alpha.copy()
    for c in range(2, hops + 1):
        reached = adj[frontier].any(axis=0) & (code == hops + 1)
        code[reached] = c
        frontier = reached
    return code


def _basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Duff et al. 2017 (the kernel's documented basis)."""
    sign = math.copysign(1.0, u[2])
    a = -1.0 / (sign + u[2])
    b = u[0] * u[1] * a
    return (np.array([1.0 + sign * u[0] ** 2 * a, sign * b, -sign * u[0]]),
            np.array([b, sign + u[1] ** 2 * a, -u[1]]))  # fmt: skip


def _unit(v: np.ndarray, keep: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return keep if n == 0.0 else v / n


def oracle_step(params: AlignmentParams, state: State3, rng: np.random.Generator) -> State3:
    """One synchronous 3D step in O(N^2) numpy, drawing (c, phi) a drone in label order."""
    pos, e, alpha = state.positions, state.headings, state.alpha
    n = params.agents
    box = params.space.kernel
    adj = _adjacency(pos, box, params.radius)
    weights = np.array(layer_weights(*params.weights))
    k = weights[_layers(adj, alpha, params.hops)]
    vectorial = params.noise_model != "angular"
    eta = params.noise
    c_lo = -1.0 if vectorial or eta >= 2 * math.pi else math.cos(eta / 2)
    draws = np.zeros((n, 2))
    if eta > 0.0:
        for i in range(n):
            draws[i, 0] = rng.uniform(c_lo, 1.0)
            draws[i, 1] = rng.uniform(0.0, 2 * math.pi)
    new = np.empty_like(e)
    for i in range(n):
        c, ph = draws[i]
        s = math.sqrt(max(0.0, 1.0 - c * c))
        xi = np.array([s * math.cos(ph), s * math.sin(ph), c])
        if alpha[i]:
            d = state.demanded[i]
            if eta == 0.0:
                new[i] = d
            elif vectorial:
                new[i] = _unit(d + eta * xi, d)
            else:
                t1, t2 = _basis(d)
                new[i] = s * math.cos(ph) * t1 + s * math.sin(ph) * t2 + c * d
            continue
        seen = adj[i] | (np.arange(n) == i) if params.include_self else adj[i]
        w = (k[seen, None] * e[seen]).sum(axis=0)
        u = _unit(w, e[i])
        if eta == 0.0:
            new[i] = u
        elif params.noise_model == "angular":
            t1, t2 = _basis(u)
            new[i] = s * math.cos(ph) * t1 + s * math.sin(ph) * t2 + c * u
        else:
            wsum = k[seen].sum()
            m = (w / wsum if wsum > 0 else e[i]) if params.noise_model == "vectorial" else u
            new[i] = _unit(m + eta * xi, u)
    moved = pos + params.speed * new
    if box > 0.0:
        moved = np.mod(moved, box)
    return State3(moved, new, alpha.copy(), state.demanded.copy())


def _state(params: AlignmentParams, seed: int = 5) -> State3:
    return initial_state_3d(params, np.random.default_rng(seed))


def _one_step(params: AlignmentParams, state: State3) -> State3:
    final = run_trial(params, ONE, seed=0, state=state).final
    assert isinstance(final, State3)
    return final


def _check_against_oracle(params: AlignmentParams, state: State3) -> None:
    got = _one_step(params, state)
    want = oracle_step(params, state, np.random.default_rng(trial_seed(0, 0)))
    box = params.space.kernel
    np.testing.assert_allclose(_mi(got.positions - want.positions, box), 0.0, atol=1e-12)
    np.testing.assert_allclose(got.headings, want.headings, atol=1e-12)


CASES = [
    {"boundary": "periodic", "box": 4.5, "noise": 1.0},
    {"boundary": "periodic", "box": 2.5, "noise": 2.0},  # < 3 cells a side: brute force
    {"boundary": "open", "box": 4.0, "noise": 0.7},
    {"boundary": "periodic", "box": 4.5, "noise": 7.0},  # the whole sphere
    {"boundary": "periodic", "box": 4.5, "noise": 0.8, "noise_model": "vectorial"},
    {"boundary": "open", "box": 4.0, "noise": 0.8, "noise_model": "vectorial-unit",
     "include_self": True},
    {"boundary": "periodic", "box": 4.5, "noise": 0.4, "include_self": True, "hops": 4,
     "hop_weights": (20, 10, 5, 2, 1)},
    {"boundary": "periodic", "box": 4.5, "noise": 0.0, "informed": 0, "k_alpha": 1.0,
     "k_beta": 1.0, "k_gamma": 1.0},
]  # fmt: skip


@pytest.mark.parametrize("case", CASES)
def test_one_step_matches_the_numpy_oracle(case):
    params = AlignmentParams(agents=180, dim=3, elevation=0.4, **case)
    _check_against_oracle(params, _state(params))


def test_neighbours_across_faces_edges_and_corners():
    """Drones within r of each other only through faces, edges and corners of the cube."""
    box = 5.0
    rng = np.random.default_rng(1)
    # Each coordinate near 0 or near L (within 0.6), so pairs meet across every face, edge, corner.
    side = rng.integers(0, 2, (240, 3))
    pos = np.where(
        side == 0, rng.uniform(0.0, 0.6, (240, 3)), rng.uniform(box - 0.6, box, (240, 3))
    )
    params = AlignmentParams(agents=240, dim=3, box=box, noise=0.3, hops=6, informed=2,
                             hop_weights=(7, 6, 5, 4, 3, 2, 1))  # fmt: skip
    state = State3(pos, unit_vectors(rng.uniform(-1, 1, 240), rng.uniform(0, 6.28, 240)),
                   np.arange(240) < 2, np.where((np.arange(240) < 2)[:, None],
                                                params.heading_vector, 0.0))  # fmt: skip
    _check_against_oracle(params, state)
    # The hop counts against networkx's shortest paths.
    rec = run_trial(params, RunParams(threshold=None, max_steps=0, record_every=1), state=state)
    assert rec.recording is not None
    graph = nx.from_numpy_array(_adjacency(pos, box, 1.0).astype(int))
    hops = nx.multi_source_dijkstra_path_length(graph, {0, 1})
    want = [1 + min(hops.get(i, 99), 6) for i in range(240)]
    assert rec.recording.layers[0].tolist() == want
    assert sorted(set(want)) != [1, 7]  # (the test has depth)


def test_planar_runs_equal_the_2d_runs():
    """A noise-free 3D run started in z = 0 with planar headings stays there, and is the 2D run."""
    hop3 = {"hops": 3, "hop_weights": (8, 4, 2, 1)}
    for boundary, box, extra in (("periodic", 3.5, {}), ("open", 3.5, {}), ("periodic", 3.5, hop3)):
        p2 = AlignmentParams(agents=60, box=box, boundary=boundary, reference=0.3, **extra)
        p3 = AlignmentParams(agents=60, box=box, boundary=boundary, reference=0.3, dim=3, **extra)
        rng = np.random.default_rng(2)
        xy = rng.uniform(0.0, box, (60, 2))
        theta = rng.uniform(-math.pi, math.pi, 60)
        alpha = np.arange(60) == 0
        xy[0] = 0.0
        theta[0] = 0.3
        s2 = State(xy, theta, alpha, np.where(alpha, 0.3, 0.0))
        e = np.column_stack([np.cos(theta), np.sin(theta), np.zeros(60)])
        pos = np.column_stack([xy, np.zeros(60)])
        s3 = State3(pos, e, alpha, np.where(alpha[:, None], p3.heading_vector, 0.0))
        run = RunParams(max_steps=1500, record_series=True)
        r2 = run_trial(p2, run, state=s2)
        r3 = run_trial(p3, run, state=s3)
        assert r3.k_con == r2.k_con and r3.steps == r2.steps
        assert r2.converged or boundary == "open"
        f2, f3 = r2.final, r3.final
        assert isinstance(f3, State3)
        assert (f3.positions[:, 2] == 0.0).all() and (f3.headings[:, 2] == 0.0).all()
        d = _mi(f3.positions[:, :2] - f2.positions, p2.space.kernel)
        np.testing.assert_allclose(d, 0.0, atol=1e-12)
        h2 = np.column_stack([np.cos(f2.headings), np.sin(f2.headings)])
        np.testing.assert_allclose(f3.headings[:, :2], h2, atol=1e-12)
        assert r2.series is not None and r3.series is not None
        np.testing.assert_allclose(r3.series.consistency, r2.series.consistency, atol=1e-12)
        assert (r3.series.layer_counts == r2.series.layer_counts).all()


def test_rotation_invariance():
    """Rotate every position, heading and the demanded heading: the run rotates with them."""
    params = AlignmentParams(agents=120, dim=3, box=4.0, boundary="open", informed=2)
    state = _state(params, seed=9)
    q, _ = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))  # a proper rotation
    turned = State3(state.positions @ q.T + 10.0, state.headings @ q.T, state.alpha.copy(),
                    state.demanded @ q.T)  # fmt: skip
    run = RunParams(threshold=None, max_steps=300)
    a = run_trial(params, run, state=state).final
    b = run_trial(params, run, state=turned).final
    np.testing.assert_allclose(b.positions, a.positions @ q.T + 10.0, atol=1e-10)
    np.testing.assert_allclose(b.headings, a.headings @ q.T, atol=1e-10)


@pytest.mark.parametrize("eta", [0.5, 2.0, 5.0, 7.0])
def test_cap_noise_distribution(eta):
    """Drones that see nobody: cos(polar angle) of the turn uniform on [cos(eta/2), 1], the
    azimuth uniform (KS tests)."""
    n = 4000
    params = AlignmentParams(agents=n, dim=3, box=1.0, boundary="open", informed=0, noise=eta,
                             k_alpha=1, k_beta=1, k_gamma=1, radius=1e-3)  # fmt: skip
    rng = np.random.default_rng(4)
    pos = np.column_stack([np.arange(n) * 10.0, np.zeros(n), np.zeros(n)])
    e = unit_vectors(rng.uniform(-1, 1, n), rng.uniform(0, 2 * math.pi, n))
    state = State3(pos, e, np.zeros(n, bool), np.zeros((n, 3)))
    new = _one_step(params, state).headings
    cos_polar = (new * e).sum(axis=1)
    lo = -1.0 if eta >= 2 * math.pi else math.cos(eta / 2)
    assert cos_polar.min() >= lo - 1e-12
    assert stats.kstest(cos_polar, stats.uniform(lo, 1.0 - lo).cdf).pvalue > 1e-3
    # The azimuth about e, in a basis of the plane normal to e that is not the kernel's.
    t1 = np.cross(e, [0.3, 0.5, 0.81])
    t1 /= np.linalg.norm(t1, axis=1)[:, None]
    t2 = np.cross(e, t1)
    azimuth = np.mod(np.arctan2((new * t2).sum(axis=1), (new * t1).sum(axis=1)), 2 * math.pi)
    assert stats.kstest(azimuth, stats.uniform(0.0, 2 * math.pi).cdf).pvalue > 1e-3


def test_consistency_series_matches_numpy():
    for informed in (0, 3):
        extra = {} if informed else {"k_alpha": 1.0, "k_beta": 1.0, "k_gamma": 1.0}
        params = AlignmentParams(agents=90, dim=3, box=3.0, informed=informed, elevation=-0.7,
                                 noise=0.3, **extra)  # fmt: skip
        state = _state(params)
        r = run_trial(params, RunParams(threshold=None, max_steps=0, record_series=True),
                      state=state)  # fmt: skip
        reference = None if informed == 0 else np.array(params.heading_vector)
        want = consistency_3d(state.headings, reference, state.alpha)
        assert r.series is not None
        assert r.series.consistency[0] == pytest.approx(want, abs=1e-13)
        phi = float(np.linalg.norm(state.headings.mean(axis=0)))
        assert r.series.polarisation[0] == pytest.approx(phi, abs=1e-13)
        e = state.headings[~state.alpha]
        ref = e.sum(axis=0) / np.linalg.norm(e.sum(axis=0)) if reference is None else reference
        if informed == 0:
            ref = state.headings.sum(axis=0)
            ref /= np.linalg.norm(ref)
        angle = np.arccos(np.clip(e @ ref, -1, 1))
        assert want == pytest.approx(1 - angle.mean() / math.pi, abs=1e-9)


def test_initial_state_and_density():
    assert box_for_density(201, dim=3) == round((201 / DENSITY_3D) ** (1 / 3), 3)
    params = AlignmentParams(agents=500, dim=3, box=box_for_density(500, dim=3), informed=2,
                             elevation=0.5)  # fmt: skip
    assert params.density == pytest.approx(DENSITY_3D, rel=1e-3)
    s = _state(params)
    assert s.positions.shape == (500, 3) and (s.positions[:2] == 0).all()
    assert np.allclose(np.linalg.norm(s.headings, axis=1), 1.0)
    np.testing.assert_allclose(s.headings[:2], [params.heading_vector] * 2)
    assert params.heading_vector[2] == pytest.approx(math.sin(0.5))


def test_converges_and_is_reproducible():
    params = AlignmentParams(agents=201, dim=3, box=box_for_density(201, dim=3))
    trials = run_trials(params, trials=8, seed=0, workers=2)
    assert trials.converged.all()
    again = run_trial(params, seed=0, trial=5)
    assert again.k_con == trials.results[5].k_con
    frame = trials.to_frame()
    assert set(frame["dim"]) == {3}


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"dim": 4}, "dim: got 4, must be 2 or 3"),
        ({"dim": 3, "elevation": 2.0}, "elevation: got 2.0, must be a finite number >= -1.5708"),
        ({"elevation": 0.5}, "elevation: got 0.5, must be 0 with dim 2"),
        ({"dim": 3, "update": "sequential"}, "update: got 'sequential', must be synchronous"),
    ],
)
def test_bad_parameters(kwargs, message):
    with pytest.raises(ValueError, match=message) as info:
        AlignmentParams(**kwargs)
    assert "\n" not in str(info.value)


def test_wrong_state_kind_is_refused():
    params = AlignmentParams(agents=3, dim=3, box=3.0)
    s2 = State(np.zeros((3, 2)), np.zeros(3), np.array([True, False, False]), np.zeros(3))
    with pytest.raises(ValueError, match="state: got State, must be a State3"):
        run_trial(params, state=s2)
    with pytest.raises(ValueError, match=r"headings: .* must be unit vectors"):
        State3(np.zeros((2, 3)), np.ones((2, 3)), np.zeros(2, bool), np.zeros((2, 3)))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--dim", "4"], "dim: got 4, must be 2 or 3"),
        (["--dim", "3", "--elevation", "2.0"], "elevation: got 2.0"),
        (["--elevation", "0.5"], "elevation: got 0.5, must be 0 with dim 2"),
    ],
)
def test_cli_refuses_in_one_line(args, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["align", "--quiet", *args])
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.startswith("error")]
    assert len(lines) == 1 and message in lines[0]


def test_cli_3d_wvem_converges():
    result = runner.invoke(app, ["align", "--dim", "3", "--model", "wvem", "--agents", "201",
                                 "--trials", "10", "--workers", "2", "--quiet"])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "wvem  3D  N = 201  L = 4.028" in result.output
    assert "converged        10/10" in result.output


# Stored results of the two 3D loops before they became one engine (``run3`` for
# alignment and ``fly3`` for flights, commit d58b52d): the alignment trial is now the
# engine's VICSEK configuration and must give what the alignment loop gave. Trial 2 of
# seed 4, 40 steps, N = 120 in the cube at rho3 (open space where named): the final
# polarisation, the sum of the Deg series and drone 0's final position.
STORED_40_STEPS = [
    ("wvem", {"noise": 0.6}, 0.9694808922057367, 34.55130257308488,
     (0.8397414116738487, 0.8198941605266313, 0.02392815698930687)),
    ("wvem", {"noise": 0.6, "include_self": True, "noise_model": "vectorial"},
     0.7979230164639289, 31.429992370212247,
     (0.7727468880528473, 0.6932096543304059, 0.00963896372203237)),
    ("vem", {"noise": 0.6, "noise_model": "vectorial-unit"}, 0.8821480059977309,
     33.63635313425166, (0.9473722115143619, 2.3580038176072615, 1.0665393357609712)),
    ("vem-alpha", {"noise": 0.6, "noise_model": "vectorial", "boundary": "open"},
     0.7527002293070881, 30.13975709853266,
     (0.7727468880528473, 0.6932096543304059, 0.009638963722032596)),
    ("wvem", {"noise": 0.4, "hops": 3, "hop_weights": (20.0, 10.0, 5.0, 1.0)},
     0.9860655401931361, 34.37389693229898,
     (0.8468157343516534, 0.8335395994204158, 0.016036598614320077)),
    ("vem", {"noise": 7.0, "include_self": True}, 0.07039684881308438, 21.841567840418342,
     (0.20900697612673325, 2.1271569631893894, 1.671126427787904)),
    ("wvem", {"noise": 0.5, "agents": 40, "box": 1.5}, 0.984687900241438, 35.66691699461649,
     (0.8144073530925068, 0.8526080886510642, 0.04986942753459244)),  # brute force
]  # fmt: skip


@pytest.mark.parametrize(("model", "kwargs", "phi", "deg_sum", "first"), STORED_40_STEPS)
def test_the_engine_gives_the_stored_alignment_trials(model, kwargs, phi, deg_sum, first):
    kwargs = dict(kwargs)
    n = kwargs.pop("agents", 120)
    box = kwargs.pop("box", box_for_density(n, dim=3))
    params = AlignmentParams.for_model(model, agents=n, box=box, dim=3, **kwargs)
    run = RunParams(threshold=None, max_steps=40, record_series=True)
    result = run_trial(params, run, seed=4, trial=2)
    assert result.series is not None
    assert result.polarisation == pytest.approx(phi, rel=1e-9, abs=1e-12)
    assert float(result.series.consistency.sum()) == pytest.approx(deg_sum, rel=1e-9)
    np.testing.assert_allclose(result.final.positions[0], first, rtol=0, atol=1e-9)


def test_the_engine_gives_the_stored_convergence_times():
    """k_con of trials 0-3 at seed 0, N = 201 (eta = 0), as the alignment loop gave them."""
    stored = {"wvem": [125, 131, 51, 153], "vem": [45, 28, 51, 37],
              "vem-alpha": [1396, 1412, 905, 1082]}  # fmt: skip
    for model, k_con in stored.items():
        params = AlignmentParams.for_model(model, agents=201, box=box_for_density(201, dim=3),
                                           dim=3)  # fmt: skip
        assert [run_trial(params, seed=0, trial=t).k_con for t in range(4)] == k_con, model


@pytest.mark.parametrize("boundary", ["periodic", "open"])
def test_a_flight_without_forces_is_the_alignment_trial(boundary):
    """The engine's two configurations agree where the physics does: a 3D flight with
    c_rep = c_att = 0, c_align = 1, r_align = r and v_max = v0 is the WVEM alignment trial
    (angular noise) from the same state with the same noise draws, to rounding (9e-16
    after 60 steps when written)."""
    from flocknav.navigation import FlightState, FlockingParams, avoidance_scenario, run_flight
    from flocknav.scenarios import ConstantHeading

    n, box, steps = 150, 3.7, 60
    align = AlignmentParams.for_model("wvem", agents=n, box=box, dim=3, noise=0.3,
                                      boundary=boundary, elevation=0.3)  # fmt: skip
    start = initial_state_3d(align, np.random.default_rng(11))
    trial = run_trial(align, RunParams(threshold=None, max_steps=steps), seed=2, trial=1,
                      state=start)  # fmt: skip
    flock = FlockingParams(agents=n, dim=3, noise=0.3, boundary=boundary,
                           box=box if boundary == "periodic" else None, c_rep=0.0, c_att=0.0,
                           c_align=1.0, v_max=align.speed, speed=align.speed,
                           k_alpha=align.weights[0], k_beta=align.weights[1],
                           k_gamma=align.weights[2])  # fmt: skip
    scenario = dataclasses.replace(
        avoidance_scenario(dim=3), path=ConstantHeading(align.reference, elevation=0.3),
        obstacles=(), max_steps=steps, laps=0,
    )  # fmt: skip
    state = FlightState(start.positions.copy(), start.headings.copy(), np.zeros(n, np.int64),
                        np.zeros(n, np.int64))  # fmt: skip
    flight = run_flight(flock, scenario, seed=2, trial=1, state=state,
                        run=RunParams(threshold=None, max_steps=steps))  # fmt: skip
    assert flight.steps == trial.steps == steps
    assert isinstance(trial.final, State3)
    np.testing.assert_allclose(flight.final.headings, trial.final.headings, rtol=0, atol=1e-12)
    d = _mi(flight.final.positions - trial.final.positions, align.space.kernel)
    np.testing.assert_allclose(d, 0.0, atol=1e-12)
