"""The hop-count hierarchy: layers are hops to the nearest alpha drone (docs/model.md 3.1).

Checked against networkx's breadth-first search and a plain numpy O(N^2)
oracle of one heading update; WVEM is the hierarchy of depth 2, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import replace

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from flocknav import AlignmentParams, RunParams, run_trial
from flocknav.cli import app
from flocknav.metrics import layer_counts
from flocknav.navigation import (
    FlockingParams,
    avoidance_scenario,
    navigation_scenario,
    run_flight,
)
from flocknav.state import State
from tests import oracle
from tests.kernel_helpers import kernel_steps


def engine_layers(x, y, alpha, box, radius, weights, boundary="periodic"):
    """The layer codes the engine gives at step 0, by drone label."""
    n = len(x)
    hops = len(weights) - 1
    params = AlignmentParams(
        agents=n, box=box, radius=radius, informed=int(alpha.sum()), boundary=boundary,
        hops=hops, hop_weights=tuple(weights) if hops != 2 else (),
    )  # fmt: skip
    state = State(np.column_stack([x, y]), np.zeros(n), alpha, np.zeros(n))
    run = RunParams(threshold=None, max_steps=0, record_every=1, record_series=True)
    result = run_trial(params, run, state=state)
    assert result.recording is not None
    counts = result.series.layer_counts[0]
    layers = result.recording.layers[0].astype(np.int64)
    assert counts.tolist() == layer_counts(layers, hops).tolist()
    return layers


def networkx_layers(x, y, alpha, box, radius, hops):
    """1 + hops to the nearest alpha drone (networkx BFS), capped at H + 1."""
    graph = nx.from_numpy_array(oracle.adjacency(x, y, box, radius).astype(int))
    sources = [int(i) for i in np.flatnonzero(alpha)]
    far = hops + 1
    codes = np.full(len(x), far)
    if sources:
        for node, h in nx.multi_source_dijkstra_path_length(graph, sources).items():
            codes[node] = min(1 + h, far)
    return codes


def decreasing(hops):
    return tuple(float(2 ** (hops - h)) for h in range(hops + 1))


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 60),
    alphas=st.integers(0, 4),
    hops=st.integers(1, 7),
    side=st.floats(1.0, 12.0),
    radius=st.floats(0.3, 2.5),
    periodic=st.booleans(),
    seed=st.integers(0, 2**31),
)
def test_hops_match_a_breadth_first_search(n, alphas, hops, side, radius, periodic, seed):
    """Random graphs: sparse ones with unconnected drones, several alpha drones,
    small boxes (the brute-force path) and large ones (the cell list)."""
    rng = np.random.default_rng(seed)
    alphas = min(alphas, n)
    x, y = rng.uniform(0.0, side, (2, n))
    alpha = np.zeros(n, bool)
    alpha[:alphas] = True
    # (informed drones are the first ones; at least one, or all are at hop H)
    box = side if periodic else 0.0
    boundary = "periodic" if periodic else "open"
    got = engine_layers(x, y, alpha, side, radius, decreasing(hops), boundary)
    assert got.tolist() == networkx_layers(x, y, alpha, box, radius, hops).tolist()


def test_unconnected_and_coincident_drones():
    """A drone out of reach is at hop H; one at the alpha drone's very point is
    not its neighbour (distance 0), but reaches it through another drone."""
    x = np.array([1.0, 1.5, 2.3, 3.1, 9.0, 1.0])
    y = np.array([1.0, 1.0, 1.0, 1.0, 9.0, 1.0])
    alpha = np.array([True, False, False, False, False, False])
    got = engine_layers(x, y, alpha, 20.0, 1.0, decreasing(4), "open")
    assert got.tolist() == [1, 2, 3, 4, 5, 3]
    got = engine_layers(x, y, alpha, 20.0, 1.0, decreasing(2), "open")
    assert got.tolist() == [1, 2, 3, 3, 3, 3]


def hop_oracle_step(x, y, theta, alpha, demanded, box, radius, speed, weights, dtheta):
    """One synchronous update with hop weights: numpy, O(N^2), obviously correct."""
    hops = len(weights) - 1
    a = oracle.adjacency(x, y, box, radius)
    code = np.where(alpha, 1, hops + 1)
    frontier = alpha.copy()
    for h in range(1, hops):
        reached = (a[:, frontier].any(axis=1)) & (code == hops + 1)
        code[reached] = h + 1
        frontier = reached
    c = np.array([0.0, *weights])[code]
    s_sum = (a * (c * np.sin(theta))[None, :]).sum(axis=1)
    c_sum = (a * (c * np.cos(theta))[None, :]).sum(axis=1)
    lone = (s_sum == 0) & (c_sum == 0)
    new = np.where(alpha, demanded, np.where(lone, theta, np.arctan2(s_sum, c_sum)))
    new = oracle.wrap_angle(new + dtheta)
    xn = oracle.wrap_position(x + speed * np.cos(new), box)
    yn = oracle.wrap_position(y + speed * np.sin(new), box)
    return xn, yn, new


@pytest.mark.parametrize("hops", [1, 2, 3, 5])
@pytest.mark.parametrize("box", [0.0, 6.0])
def test_one_step_matches_the_oracle(hops, box):
    rng = np.random.default_rng(hops)
    n = 150
    x, y = rng.uniform(0.0, 6.0, (2, n))
    theta = rng.uniform(-math.pi, math.pi, n)
    alpha = np.zeros(n, bool)
    alpha[[0, 7]] = True
    demanded = np.full(n, 0.4)
    weights = (40.0, 13.0, 7.0, 2.5, 1.7, 1.0)[-(hops + 1) :]
    # no noise: the oracle's step is exact, the kernel's to rounding
    got = kernel_steps(x, y, theta, alpha, demanded, box, 1.0, 0.03, weights, 1)
    want = hop_oracle_step(x, y, theta, alpha, demanded, box, 1.0, 0.03, weights, 0.0)
    for g, w in zip(got, want, strict=True):
        assert np.allclose(g, w, rtol=0.0, atol=1e-12)


def test_two_hops_are_wvem_bit_for_bit():
    """H = 2 with weights (k_alpha, k_beta, k_gamma) is WVEM: every number equal.

    Both routes run the same layer stage, so this checks the parameters'
    plumbing (hop_weights against k_*); the stage itself is checked against
    the oracle (H = 2 in test_one_step_matches_the_oracle) and the goldens.
    """
    wvem = AlignmentParams(agents=201, noise=0.3, k_alpha=12.0, k_beta=4.0, k_gamma=1.5)
    hop = replace(wvem, k_alpha=10.0, k_beta=5.0, k_gamma=1.0, hop_weights=(12.0, 4.0, 1.5))
    run = RunParams(max_steps=800, record_series=True, record_every=7)
    for update in ("synchronous", "sequential"):
        for trial in range(3):
            a = run_trial(replace(wvem, update=update), run, seed=5, trial=trial)
            b = run_trial(replace(hop, update=update), run, seed=5, trial=trial)
            assert a.outcome() == b.outcome()
            assert np.array_equal(a.final.positions, b.final.positions)
            assert np.array_equal(a.final.headings, b.final.headings)
            assert a.series is not None and b.series is not None
            assert np.array_equal(a.series.consistency, b.series.consistency)
            assert np.array_equal(a.series.layer_counts, b.series.layer_counts)
            assert a.recording is not None and b.recording is not None
            assert np.array_equal(a.recording.layers, b.recording.layers)


@pytest.mark.parametrize("scenario", [navigation_scenario, avoidance_scenario])
def test_two_hop_flights_are_wvem_bit_for_bit(scenario):
    """The flights' plumbing of hop_weights, as for alignment above."""
    wvem = FlockingParams()
    hop = replace(wvem, hop_weights=(wvem.k_alpha, wvem.k_beta, wvem.k_gamma))
    for trial in range(2):
        a = run_flight(wvem, scenario(), seed=3, trial=trial)
        b = run_flight(hop, scenario(), seed=3, trial=trial)
        assert str(a.outcome()) == str(b.outcome())  # (NaN == NaN as text)
        assert np.array_equal(a.positions, b.positions)
        assert np.array_equal(a.series.layer_counts, b.series.layer_counts)


def test_deeper_hierarchies_change_the_run_and_count_every_hop():
    params = AlignmentParams(hops=4, hop_weights=(16, 8, 4, 2, 1))
    run = RunParams(record_series=True)
    r = run_trial(params, run, seed=0, trial=0)
    assert r.series is not None
    counts = r.series.layer_counts
    assert counts.shape[1] == 5
    assert (counts.sum(axis=1) == params.agents).all()
    assert (counts[:, 0] == 1).all()
    assert counts[:, 2:4].sum() > 0  # drones two and three hops out exist
    assert r.k_con != run_trial(AlignmentParams(), run, seed=0, trial=0).k_con


def test_flights_fly_a_hop_hierarchy():
    params = FlockingParams(hops=3, hop_weights=(50, 16, 4, 1))
    f = run_flight(params, navigation_scenario(), seed=0, trial=0)
    assert f.series.layer_counts.shape[1] == 4
    assert (f.series.layer_counts.sum(axis=1) == params.agents).all()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"hops": 3}, "hop_weights: got none, but hops = 3 needs 4 weights"),
        ({"hops": 0}, "hops: got 0, must be an integer from 1 to 100"),
        ({"hops": 101, "hop_weights": tuple(range(102, 0, -1))}, "hops: got 101"),
        ({"hops": 3, "hop_weights": (4, 3, 2)}, "hop_weights: got 3 weights (4,3,2), must be"),
        ({"hops": 3, "hop_weights": (4, 3, 3, 1)}, "must be strictly decreasing"),
        ({"hops": 2, "hop_weights": (1, 2, 3)}, "must be strictly decreasing"),
        ({"hops": 2, "hop_weights": (3, 2, 0)}, "hop_weights[2]: got 0"),
        ({"hops": 2, "hop_weights": (3, 2, math.nan)}, "hop_weights[2]: got nan"),
        ({"hops": 2, "hop_weights": "3,x,1"}, "hop_weights: got '3,x,1', must be numbers"),
        ({"hops": 2, "hop_weights": (1e300, 1.0, 1e-300)}, "k_H must be >= 1e-100 x k_0"),
        ({"hop_weights": (3, 2, 1), "k_beta": 2.0}, "k_beta: got 2.0, but hop_weights"),
    ],
)
def test_bad_hops_are_refused(kwargs, message):
    with pytest.raises(ValueError) as err:
        AlignmentParams(**kwargs)
    assert message in str(err.value)
    with pytest.raises(ValueError) as err:
        FlockingParams(**kwargs)
    assert message in str(err.value)


def test_hop_weights_read_from_text_and_models():
    assert AlignmentParams(hops=3, hop_weights="8, 4,2,1").hop_weights == (8.0, 4.0, 2.0, 1.0)
    assert AlignmentParams(hops=3, hop_weights=(8, 4, 2, 1)).model == "wvem"
    with pytest.raises(ValueError, match="hops: got 3, but model vem-alpha has equal weights"):
        AlignmentParams.for_model("vem-alpha", hops=3, hop_weights=(4, 3, 2, 1))


runner = CliRunner()


@pytest.mark.parametrize(
    "args",
    [
        ["align", "--hops", "3"],
        ["align", "--hops", "3", "--hop-weights", "1,2,3,4"],
        ["align", "--hop-weights", "5,x,1"],
        ["navigate", "--hops", "2", "--hop-weights", "5,4"],
        ["avoid", "--hops", "-1"],
    ],
)
def test_cli_refuses_bad_hops_in_one_line(args):
    result = runner.invoke(app, [*args, "--quiet"])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "hop" in lines[0] and "Traceback" not in result.output


def test_cli_runs_a_hop_hierarchy(tmp_path):
    out = tmp_path / "t.csv"
    result = runner.invoke(
        app,
        ["align", "--hops", "3", "--hop-weights", "20,10,5,1", "--trials", "3",
         "--workers", "1", "--quiet", "--out", str(out)],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "hops H = 3: k_0..k_H = 20,10,5,1" in result.output
    import pandas as pd

    table = pd.read_csv(out)
    assert (table["hops"] == 3).all() and (table["hop_weights"] == "20.0,10.0,5.0,1.0").all()
