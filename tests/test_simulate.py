"""The trial runner: seeds, results, tables, recordings."""

from __future__ import annotations

import numpy as np
import pytest

from flocknav import (
    AlignmentParams,
    RunParams,
    State,
    paper_initial_state,
    run_trial,
    run_trials,
    trial_seed,
)


def test_trial_streams_are_spawned_children():
    children = np.random.SeedSequence(5).spawn(4)
    for i, child in enumerate(children):
        assert (trial_seed(5, i).generate_state(4) == child.generate_state(4)).all()


def test_paper_initial_state():
    p = AlignmentParams(agents=201, box=7.0)
    s = paper_initial_state(p, np.random.default_rng(0))
    assert s.positions.shape == (201, 2)
    assert (s.positions[0] == 0).all() and s.headings[0] == pytest.approx(np.pi / 4)
    assert s.alpha.sum() == 1 and s.alpha[0]
    assert ((s.positions >= 0) & (s.positions < 7)).all()
    assert ((s.headings > -np.pi) & (s.headings <= np.pi)).all()
    with pytest.raises(ValueError):
        s.positions[0, 0] = 1.0  # read-only


def test_state_is_validated():
    with pytest.raises(ValueError, match="positions: got shape"):
        State(np.zeros((3, 3)), np.zeros(3), np.zeros(3, bool), np.zeros(3))
    with pytest.raises(ValueError, match="headings: got a NaN"):
        State(np.zeros((2, 2)), np.array([0.0, np.nan]), np.zeros(2, bool), np.zeros(2))
    with pytest.raises(ValueError, match="state: has 2 drones"):
        run_trial(
            AlignmentParams(agents=3, box=1.0),
            state=State(np.zeros((2, 2)), np.zeros(2), np.zeros(2, bool), np.zeros(2)),
        )


def test_table_has_one_row_per_trial_with_every_parameter():
    p = AlignmentParams.for_model("vem-alpha", agents=50, box=3.5)
    t = run_trials(p, RunParams(max_steps=100), trials=5, seed=2, workers=2)
    df = t.to_frame()
    assert len(df) == 5 and df["trial"].tolist() == [0, 1, 2, 3, 4]
    assert str(df["k_con"].dtype) == "Int64"
    assert df["k_con"].isna().tolist() == [not c for c in t.converged]
    for col in ("seed", "model", "agents", "box", "radius", "k_alpha", "threshold", "max_steps"):
        assert col in df.columns
    s = t.summary()
    assert set(s) >= {"model", "agents", "box", "trials", "converged_fraction", "mean", "p25",
                      "p50", "p75", "reached_reference", "seconds"}  # fmt: skip
    assert np.isnan(t.k_con[~t.converged]).all()


def test_recording_shapes():
    run = RunParams(max_steps=25, record_every=10, record_series=True)
    r = run_trial(AlignmentParams(agents=30, box=2.7), run, seed=1)
    rec = r.recording
    assert rec is not None
    assert rec.steps.tolist() == [0, 10, 20][: r.steps // 10 + 1]
    assert rec.positions.shape == (len(rec.steps), 30, 2)
    assert rec.layers.dtype == np.int8 and set(np.unique(rec.layers)) <= {1, 2, 3}
    assert np.array_equal(
        rec.positions[0],
        paper_initial_state(
            AlignmentParams(agents=30, box=2.7), np.random.default_rng(trial_seed(1, 0))
        ).positions,
    )


def test_open_plane_runs():
    p = AlignmentParams(agents=80, box=4.4, boundary="open")
    r = run_trial(p, RunParams(max_steps=300), seed=0)
    assert np.isfinite(r.final.positions).all()
    assert r.final.positions.max() > 4.4 or r.final.positions.min() < 0  # nothing wraps


def test_bad_batch_arguments():
    with pytest.raises(ValueError, match="trials: got 0"):
        run_trials(AlignmentParams(), trials=0)
    with pytest.raises(ValueError, match="workers: got 0"):
        run_trials(AlignmentParams(), trials=1, workers=0)
    with pytest.raises(ValueError, match="seed: got -1"):
        run_trials(AlignmentParams(), trials=1, seed=-1)


def test_importing_flocknav_does_not_load_numba():
    import subprocess
    import sys

    code = "import sys, flocknav; assert 'numba' not in sys.modules, 'numba imported'"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_progress_is_reported_for_every_trial():
    seen: list[int] = []
    run_trials(AlignmentParams(agents=30, box=2.7), trials=5, workers=2, progress=seen.append)
    assert sorted(seen) == [1, 2, 3, 4, 5]


def test_a_given_state_must_match_the_informed_count():
    state = State(np.zeros((3, 2)), np.zeros(3), np.array([True, False, False]), np.zeros(3))
    with pytest.raises(ValueError, match=r"state: has 1 alpha drones, params\.informed is 0"):
        run_trial(AlignmentParams(agents=3, box=1.0, informed=0), state=state)


def test_positions_outside_the_periodic_box_are_refused():
    state = State(np.array([[0.0, 0.0], [14.5, 0.0]]), np.zeros(2), np.zeros(2, bool), np.zeros(2))
    with pytest.raises(ValueError, match=r"state: positions must lie in \[0, 7\)"):
        run_trial(AlignmentParams(agents=2, box=7.0, informed=0), state=state)
    from flocknav.navigation import FlockingParams, Scenario, run_flight

    with pytest.raises(ValueError, match="start_region: drones must start inside"):
        run_flight(FlockingParams(boundary="periodic", box=1.0), Scenario())
