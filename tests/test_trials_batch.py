"""run_trials' batched path: results bit-identical to run_trial's, trial by trial.

``run_trials`` runs 2D trials from the paper's start with the work that is
the same for every trial done once per batch and the order parameters of
many trials computed at once (``simulate._PaperTrials``); ``run_trial`` is
the reference it must match in every field, bit for bit.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from flocknav import AlignmentParams, RunParams, run_trial, run_trials, simulate
from flocknav.metrics import consistency_degree, polarisation
from flocknav.state import wrap_angle

CASES = {
    "table1": (AlignmentParams.for_model("wvem", agents=201, box=7.0), RunParams()),
    "vem-noise": (
        AlignmentParams.for_model("vem", agents=60, box=3.8, noise=0.3),
        RunParams(max_steps=150, record_series=True),
    ),
    "vem-alpha-sequential": (
        AlignmentParams.for_model("vem-alpha", agents=40, box=3.1, noise=0.2, update="sequential"),
        RunParams(max_steps=120, record_every=7),
    ),
    "hops-vectorial-self": (
        AlignmentParams(
            agents=50,
            box=3.5,
            noise=0.4,
            hops=3,
            hop_weights=(8.0, 4.0, 2.0, 1.0),
            informed=3,
            noise_model="vectorial",
            include_self=True,
            reference=4.0,
        ),
        RunParams(max_steps=100, record_series=True, record_every=10),
    ),
    "open-unit": (
        AlignmentParams(
            agents=9, box=1.5, boundary="open", noise=0.1, noise_model="vectorial-unit"
        ),
        RunParams(threshold=None, max_steps=40),
    ),
    "all-alpha": (AlignmentParams(agents=4, box=1.0, informed=4), RunParams(max_steps=20)),
    "one-drone": (AlignmentParams(agents=1, box=1.0, informed=0), RunParams(max_steps=5)),
}


def same(a, b) -> bool:
    if a is None or b is None:
        return a is b
    return a.dtype == b.dtype and np.array_equal(a, b)


def assert_identical(got, want):
    for name in ("trial", "seed", "converged", "k_con", "steps"):
        assert getattr(got, name) == getattr(want, name), name
    for name in ("consistency", "reference_consistency", "polarisation"):
        g, w = getattr(got, name), getattr(want, name)
        assert type(g) is float and g.hex() == w.hex(), (name, g, w)
    for name in ("positions", "headings", "alpha", "demanded"):
        g, w = getattr(got.final, name), getattr(want.final, name)
        assert same(g, w) and not g.flags.writeable, name
    assert (got.series is None) == (want.series is None)
    if want.series is not None:
        for name in ("consistency", "polarisation", "layer_counts"):
            assert same(getattr(got.series, name), getattr(want.series, name)), name
    assert (got.recording is None) == (want.recording is None)
    if want.recording is not None:
        for name in ("steps", "positions", "headings", "layers", "flags"):
            assert same(getattr(got.recording, name), getattr(want.recording, name)), name


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("workers", [1, 2])
def test_batch_results_are_run_trials_bit_for_bit(case, workers):
    params, run = CASES[case]
    trials = 4 if case == "table1" else 6
    batch = run_trials(params, run, trials=trials, seed=11, workers=workers)
    assert len(batch.results) == trials
    for i, got in enumerate(batch.results):
        assert_identical(got, run_trial(params, run, seed=11, trial=i))


def test_table1_batch_matches_the_golden_k_con():
    import json
    from pathlib import Path

    rows = json.loads((Path(__file__).parent / "goldens" / "table1_seed0.json").read_text())
    row = next(r for r in rows["rows"] if r["model"] == "wvem" and r["agents"] == 201)
    params = AlignmentParams.for_model("wvem", agents=201, box=row["box"])
    got = run_trials(params, trials=40, seed=0, workers=2)
    assert [r.k_con for r in got.results] == row["k_con"][:40]


@pytest.mark.parametrize("n", [1, 2, 7, 8, 9, 16, 17, 127, 128, 129, 201, 300, 1000])
@pytest.mark.parametrize("informed", [0, 1, 5])
def test_outcomes_of_many_trials_are_the_metrics_of_each(n, informed):
    if informed > n:
        pytest.skip("more alpha drones than drones")
    params = AlignmentParams(agents=n, box=2.0, informed=informed, reference=-2.5)
    rng = np.random.default_rng(n + 100 * informed)
    theta = wrap_angle(rng.uniform(-20.0, 20.0, (37, n)))
    alpha = np.arange(n) < informed
    for row, (own, against, phi) in zip(theta, simulate._outcomes(params, theta), strict=True):
        want_own = consistency_degree(row, None if informed == 0 else -2.5, alpha=alpha)
        assert own.hex() == want_own.hex()
        assert against.hex() == consistency_degree(row, -2.5, alpha=alpha).hex()
        assert phi.hex() == polarisation(row).hex()


def test_outcomes_with_no_free_drone_are_one():
    params = AlignmentParams(agents=3, box=1.0, informed=3)
    got = simulate._outcomes(params, np.zeros((2, 3)))
    assert [g[:2] for g in got] == [(1.0, 1.0)] * 2
    assert got[0][2] == pytest.approx(1.0)


def test_outcomes_accept_a_strided_block():
    params = AlignmentParams(agents=20, box=1.0)
    theta = np.random.default_rng(3).uniform(-math.pi, math.pi, (20, 8))
    assert simulate._outcomes(params, theta.T) == simulate._outcomes(params, theta.T.copy())


def test_the_batch_start_is_paper_initial_state():
    from flocknav import paper_initial_state, trial_seed

    for params in (CASES["hops-vectorial-self"][0], CASES["open-unit"][0], CASES["table1"][0]):
        batch = simulate._PaperTrials(params, RunParams(threshold=None, max_steps=1), seed=4)
        seen = {}
        real = batch.engine.kernel

        def keep(drones, *rest, seen=seen, real=real):
            seen["start"] = [a.copy() for a in drones[:5]]
            return real(drones, *rest)

        batch.engine.kernel = keep
        batch(3)
        want = paper_initial_state(params, np.random.default_rng(trial_seed(4, 3)))
        x, y, theta, alpha, demanded = seen["start"]
        assert same(np.column_stack([x, y]), want.positions)
        assert same(theta, want.headings) and same(alpha, want.alpha)
        assert same(demanded, want.demanded)


def test_workers_claim_trials_without_a_future_each(monkeypatch):
    from concurrent.futures import ThreadPoolExecutor

    submitted = []

    class Counting(ThreadPoolExecutor):
        def submit(self, fn, /, *args, **kwargs):
            submitted.append(fn)
            return super().submit(fn, *args, **kwargs)

    monkeypatch.setattr(simulate, "ThreadPoolExecutor", Counting)
    threads = set()

    def one(i):
        threads.add(threading.get_ident())
        return i * i

    assert simulate.map_trials(one, 3000, 2) == [i * i for i in range(3000)]
    assert len(submitted) == 2 and threading.get_ident() not in threads


def test_progress_counts_up_in_the_calling_thread():
    seen = []
    caller = threading.get_ident()

    def progress(done):
        assert threading.get_ident() == caller
        seen.append(done)

    simulate.map_trials(lambda i: i, 500, 2, progress)
    assert seen == list(range(1, 501))


@pytest.mark.parametrize("with_progress", [False, True])
def test_a_failing_trial_stops_the_batch_and_raises(with_progress):
    started = []
    lock = threading.Lock()

    def one(i):
        with lock:
            started.append(i)
        if i == 10:
            raise RuntimeError("trial 10 failed")
        return i

    with pytest.raises(RuntimeError, match="trial 10 failed"):
        simulate.map_trials(one, 100_000, 2, (lambda done: None) if with_progress else None)
    assert len(started) < 1000  # no new trial started once one failed


def test_a_failing_progress_callback_stops_the_batch():
    import time

    started = []

    def one(i):
        started.append(i)
        time.sleep(0.001)

    def progress(done):
        if done == 5:
            raise KeyboardInterrupt  # (Ctrl-C while a progress bar draws)

    with pytest.raises(KeyboardInterrupt):
        simulate.map_trials(one, 10_000, 2, progress)
    assert len(started) < 100  # the running trials end, no new one starts


def test_ctrl_c_says_that_it_waits_for_the_trials_under_way(capsys):
    import threading

    release = threading.Event()

    def one(i):
        if i > 0:  # trial 0 ends at once; the others wait until the Ctrl-C came
            release.wait(10)

    def progress(done):
        threading.Timer(0.2, release.set).start()  # (the trials end after the line)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        simulate.map_trials(one, 100, 2, progress)
    assert capsys.readouterr().err == simulate.STOPPING + "\n"
    with pytest.raises(KeyboardInterrupt):  # nothing under way (one worker): no such line
        simulate.map_trials(one, 3, 1, progress)
    assert capsys.readouterr().err == ""
