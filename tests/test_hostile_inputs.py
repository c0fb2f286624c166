"""Inputs a hostile user tried: each gives a normal result or one line and exit 2.

Every case here was once a crash (a segfault, a MemoryError, a NaN, a
traceback or a blocked read); the tests replay them exactly.
"""

from __future__ import annotations

import functools
import json
import math
import os
import subprocess
import sys
import textwrap
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from flocknav import AlignmentParams, RunParams, State, neighbours, run_trial, run_trials, simulate
from flocknav.cli import app
from flocknav.kernels.grid import grid_shape
from flocknav.navigation import FlockingParams, Scenario, run_flights
from flocknav.params import MAX_INT, layer_weights
from flocknav.scenarios import Cylinder, Disc, HalfPlane, HalfSpace, Segment, Sphere, Waypoints
from tests import oracle
from tests.kernel_helpers import flight_steps, kernel_steps
from tests.test_kernel import oracle_steps, position_error

runner = CliRunner()
SMALL = ["align", "--agents", "20", "--trials", "1", "--max-steps", "20", "--quiet"]


def refused(result, starts: str) -> None:
    """One line on stderr that starts with ``starts``, exit 2, nothing on stdout."""
    assert result.exit_code == 2, result.output
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {starts}"), result.stderr
    assert "Traceback" not in result.stderr


# -- 1. the cell grid stays O(N) whatever L / r is ---------------------------------------


@pytest.mark.parametrize(
    "extra",
    [
        ["--radius", "1e-12"], ["--box", "1e15"], ["--box", "1e18"], ["--radius", "1e-4"],
        ["--radius", "1e-9"], ["--box", "1e5"], ["--box", "1e10"], ["--density", "1e-10"],
        ["--box", "1e4"], ["--box", "1e100"], ["--box", "1e-100"],
        ["--speed", "1e100", "--boundary", "open"],
    ],
)  # fmt: skip
def test_tiny_radius_or_huge_box_runs(extra):
    result = runner.invoke(app, [*SMALL, *extra])
    assert result.exit_code == 0, result.output
    assert "converged" in result.stdout


@pytest.mark.parametrize(
    ("n", "box", "radius"),
    [(20, 7.0, 1e-12), (20, 1e15, 1.0), (20, 1e18, 1.0), (500, 1e10, 1e-3), (1, 1e300, 1e-300)],
)
def test_grid_is_bounded(n, box, radius):
    x = np.zeros(n)
    mx, my, h, _, _ = grid_shape(x, x, box, radius)
    assert mx * my <= max(64 * n, 1 << 16)
    assert h >= radius  # coarser cells, never finer than the radius


def clustered(n, box, span, rng, *, corner=True):
    """Drones in a few tight clusters; with ``corner``, one straddles the box's corner.

    Positions are whole multiples of twice the spacing of floats at ``box``,
    so that every difference and periodic shift is exact and the kernel and
    the oracle see the very same distances even at L = 1e18.
    """
    centres = rng.uniform(0.1 * box, 0.9 * box, (3, 2))
    if corner:
        centres[0] = (0.0, 0.0)
    pos = centres[rng.integers(0, 3, n)] + rng.uniform(-span, span, (n, 2))
    quantum = 2.0 * np.spacing(box)
    return np.mod(np.round(pos / quantum) * quantum, box)


@pytest.mark.parametrize(
    ("box", "radius", "span"),
    [(7.0, 1e-12, 3e-12), (1e15, 1.0, 2.0), (1e18, 500.0, 1000.0), (4.5e5, 1.0, 1.5),
     (1e4, 1e-4, 3e-4)],
)  # fmt: skip
def test_search_at_the_extremes_matches_brute_force(box, radius, span):
    rng = np.random.default_rng(1)
    pos = clustered(60, box, span, rng)
    offsets, indices = neighbours(pos, radius, box)
    fast = [indices[offsets[i] : offsets[i + 1]].tolist() for i in range(60)]
    adj = oracle.adjacency(pos[:, 0], pos[:, 1], box, radius)
    assert fast == [np.flatnonzero(row).tolist() for row in adj]
    assert sum(map(len, fast)) > 60  # the clusters do see each other


@pytest.mark.parametrize(
    ("box", "radius", "span", "speed"),
    [(7.0, 1e-12, 3e-12, 1e-13), (1e15, 1.0, 2.0, 0.03), (4.5e5, 1.0, 1.5, 0.03)],
)
@pytest.mark.parametrize("update", ["synchronous", "sequential"])
def test_alignment_at_the_extremes_matches_the_oracle(box, radius, span, speed, update):
    # Away from the box's edges (moves at L = 1e15 round to 1/8, and the
    # kernel's periodic shifts then round differently from the oracle's).
    rng = np.random.default_rng(2)
    n = 40
    pos = clustered(n, box, span, rng, corner=False)
    th = oracle.wrap_angle(rng.uniform(0, 2 * np.pi, n))
    alpha = np.arange(n) < 2
    dem = np.full(n, math.pi / 4)
    args = (pos[:, 0], pos[:, 1], th, alpha, dem, box, radius, speed, (10.0, 5.0, 1.0), 3)
    kx, ky, kt = kernel_steps(*args, noise=0.2, seed=3, update=update)
    ox, oy, ot = oracle_steps(*args, 0.2, 3, update)
    assert position_error(kx, ox, box) <= 1e-9 * span + 4 * np.spacing(box)
    assert position_error(ky, oy, box) <= 1e-9 * span + 4 * np.spacing(box)
    assert np.abs(oracle.wrap_angle(kt - ot)).max() < 1e-9


def test_flight_in_a_huge_periodic_box_matches_the_oracle():
    box = 1e12
    rng = np.random.default_rng(4)
    n = 30
    pos = clustered(n, box, 1.5, rng)
    th = oracle.wrap_angle(rng.uniform(0, 2 * np.pi, n))
    knows = np.arange(n) < 1
    coef = (1.0, 1.0, 0.05, 0.7, 0.001, 1.0, 0.1)
    kx, ky, kt = flight_steps(pos[:, 0], pos[:, 1], th, knows, box=box, coefficients=coef)
    ox, oy, ot = oracle.flocking_step(
        pos[:, 0], pos[:, 1], th, knows, np.zeros(n, bool), np.zeros(n), np.zeros(n), box, 1.0,
        0.1, (50.0, 16.0, 1.0), coef, True, np.zeros(n),
    )  # fmt: skip
    assert position_error(kx, ox, box) < 1e-3 and position_error(ky, oy, box) < 1e-3
    assert np.abs(oracle.wrap_angle(kt - ot)).max() < 1e-9


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["avoid", "--speed", "1e308", "--v-max", "1e308", "--wall", "1e308"], "wall: got 1e+308"),
        (["avoid", "--wall", "1e308"], "wall: got 1e+308, must be at most 1e+100 in magnitude"),
        (["navigate", "--v-max", "1e308", "--c-align", "1e308"], "c_align: got 1e+308"),
        (["navigate", "--c-att", "1e101"], "c_att: got 1e+101, must be at most 1e+100"),
        (["align", "--speed", "1e308", "--boundary", "open"], "speed: got 1e+308"),
        (["align", "--box", "1e308"], "box: got 1e+308, must be at most 1e+100 in magnitude"),
        (["align", "--radius", "5e-324"], "radius: got 5e-324, must be at least 1e-100"),
        (["align", "--box", "1e-200"], "box: got 1e-200, must be at least 1e-100"),
        (["navigate", "--r-rep", "1e-200"], "r_rep: got 1e-200, must be at least 1e-100"),
        (["navigate", "--speed", "5e-324"], "speed: got 5e-324, must be 0 or at least 1e-100"),
        (["navigate", "--c-att", "1e-99", "--c-rep", "1e5"], "c_att: got 1e-99, must be 0 or >="),
        (["align", "--density", "1e308"], "density: got 1e+308, which makes the box side"),
        (["align", "--density", "1e-320"], "density: got 1e-320, which makes the box side"),
    ],
)
def test_magnitudes_that_would_overflow_are_refused(args, message):
    # These overflowed positions or velocities to inf: a segfault or a traceback.
    refused(runner.invoke(app, [*args, "--trials", "1", "--max-steps", "5", "--quiet"]), message)


def test_states_beyond_the_magnitude_limit_are_refused():
    state = State(np.array([[1e300, 0.0], [0.0, 0.0]]), np.zeros(2), np.zeros(2, bool),
                  np.zeros(2))  # fmt: skip
    params = AlignmentParams(agents=2, informed=0, boundary="open")
    with pytest.raises(ValueError, match="state: positions reach 1e\\+300, must be at most"):
        run_trial(params, state=state)


def test_workers_beyond_four_per_core_are_capped_with_a_note():
    result = runner.invoke(app, ["align", "--agents", "10", "--box", "2", "--trials", "40",
                                 "--workers", "100000", "--quiet"])  # fmt: skip
    assert result.exit_code == 0, result.output
    cores = os.cpu_count() or 1
    assert f"note: workers capped at {4 * cores} (4 x {cores} cores)" in result.stderr
    assert f"(seed 0, {4 * cores} workers)" in result.stdout
    # Fewer trials than workers: capped silently at the trials unless asked for more.
    quiet = runner.invoke(app, ["align", "--agents", "10", "--box", "2", "--trials", "1"])
    assert quiet.exit_code == 0 and "note" not in quiet.stderr and "1 worker)" in quiet.stdout


def test_reproduce_refuses_trials_that_cannot_fit(tmp_path):
    result = runner.invoke(app, ["reproduce", "table1", "--quick", "--out", str(tmp_path / "r"),
                                 "--trials", str(10**9), "--quiet"])  # fmt: skip
    refused(result, "memory: reproduce with 1000000000 trials a point needs about")
    assert not (tmp_path / "r").exists()


def test_an_address_space_limit_lowers_the_memory_available():
    # Under ulimit -v the estimate is checked against what is left under the limit.
    script = textwrap.dedent("""
        import resource
        from flocknav.resources import available_memory
        free = available_memory()
        resource.setrlimit(resource.RLIMIT_AS, (2 * 2**30, resource.RLIM_INFINITY))
        limited = available_memory()
        print(limited < min(free, 2 * 2**30))
    """)
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=120, check=True)  # fmt: skip
    assert run.stdout.split() == ["True"]


# -- 2. integers beyond int64 are refused up front ----------------------------------------


@pytest.mark.parametrize(
    ("option", "value", "name"),
    [("--seed", str(2**64), "seed"), ("--seed", str(2**63), "seed"),
     ("--max-steps", str(2**64), "max_steps"), ("--patience", str(2**64), "patience"),
     ("--agents", str(2**64), "agents")],
)  # fmt: skip
def test_integers_beyond_int64_are_refused(tmp_path, option, value, name):
    out = tmp_path / "t.parquet"
    result = runner.invoke(app, [*SMALL, option, value, "--out", str(out)])
    refused(result, f"{name}: got {value}, must be an integer from")
    assert not list(tmp_path.iterdir())


def test_the_largest_seed_is_stored_losslessly(tmp_path):
    import pandas as pd

    out, rec = tmp_path / "t.parquet", tmp_path / "r.nc"
    result = runner.invoke(app, [*SMALL, "--seed", str(MAX_INT), "--out", str(out),
                                 "--record", str(rec)])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert pd.read_parquet(out)["seed"].tolist() == [MAX_INT]
    from flocknav.trajectory import Trajectory

    assert Trajectory.read(rec).seed == MAX_INT


def test_the_api_refuses_seeds_beyond_int64():
    with pytest.raises(ValueError, match="seed: got 18446744073709551616"):
        run_trials(AlignmentParams(agents=10, box=2.0), trials=1, seed=2**64)
    with pytest.raises(ValueError, match="seed: got -1"):
        run_trial(AlignmentParams(agents=10, box=2.0), seed=-1)
    with pytest.raises(ValueError, match="seed: got 18446744073709551616"):
        run_flights(FlockingParams(), Scenario(max_steps=5), trials=1, seed=2**64)


# -- 3. weights: only their ratios matter ------------------------------------------------


@pytest.mark.parametrize(
    ("extra", "message"),
    [(["--k-gamma", "1e-320"], "k_gamma: got 1e-320, must be >= 1e-100 x the largest weight"),
     (["--k-beta", "1e-300", "--k-gamma", "1e-300"], "k_beta: got 1e-300, must be >= 1e-100"),
     (["--k-alpha", "1e308"], "k_beta: got 5.0, must be >= 1e-100 x the largest weight")],
)  # fmt: skip
def test_weights_spanning_more_than_1e100_are_refused(extra, message):
    refused(runner.invoke(app, ["align", "--agents", "50", "--box", "3", *extra]), message)


def test_tiny_equal_weights_run():
    tiny = ["--k-alpha", "1e-170", "--k-beta", "1e-170", "--k-gamma", "1e-170"]
    result = runner.invoke(app, ["align", "--agents", "50", "--box", "3", *tiny, "--quiet"])
    assert result.exit_code == 0, result.output
    assert "converged        100/100" in result.stdout


@pytest.mark.parametrize("power", [-1000, -300, 0, 300, 950])
def test_weights_scaled_by_a_power_of_two_give_identical_trials(power):
    base = AlignmentParams(agents=60, box=3.8, noise=0.3, k_alpha=10.0, k_beta=5.0, k_gamma=1.0)
    scale = 2.0**power
    scaled = AlignmentParams(agents=60, box=3.8, noise=0.3, k_alpha=10.0 * scale,
                             k_beta=5.0 * scale, k_gamma=1.0 * scale)  # fmt: skip
    run = RunParams(max_steps=300, record_series=True)
    a, b = run_trial(base, run, seed=5), run_trial(scaled, run, seed=5)
    assert np.array_equal(a.final.headings, b.final.headings)
    assert np.array_equal(a.series.consistency, b.series.consistency)
    assert layer_weights(10.0 * scale, 5.0 * scale, 1.0 * scale) == [0.0, 0.625, 0.3125, 0.0625]


def test_tiny_weights_equal_unit_weights_to_rounding():
    state = State(np.random.default_rng(0).uniform(0, 3.0, (40, 2)),
                  np.random.default_rng(1).uniform(-3, 3, 40),
                  np.arange(40) < 1, np.full(40, math.pi / 4))  # fmt: skip
    run = RunParams(max_steps=30, patience=1000)
    one = run_trial(AlignmentParams(agents=40, box=3.0, k_alpha=1, k_beta=1, k_gamma=1), run,
                    state=state)  # fmt: skip
    tiny = run_trial(
        AlignmentParams(agents=40, box=3.0, k_alpha=1e-170, k_beta=1e-170, k_gamma=1e-170),
        run, state=state,
    )  # fmt: skip
    assert np.abs(oracle.wrap_angle(one.final.headings - tiny.final.headings)).max() < 1e-12


# -- 4. sizes that cannot fit are refused before any work ---------------------------------


@pytest.mark.parametrize(
    "args",
    [
        ["align", "--agents", "1000000000"],
        ["align", "--trials", str(10**12)],
        ["align", "--record", "r.nc", "--max-steps", str(10**9)],
        ["align", "--plot", "f.png", "--max-steps", str(10**9), "--trials", "1"],
        ["navigate", "--agents", "1000000000"],
        ["navigate", "--trials", str(10**12)],
        ["avoid", "--record", "r.nc", "--max-steps", str(10**9)],
    ],
)
def test_runs_that_cannot_fit_are_refused(tmp_path, args):
    args = [str(tmp_path / a) if a.endswith((".nc", ".png")) else a for a in args]
    result = runner.invoke(app, [*args, "--quiet"])
    refused(result, "memory: ")
    assert "needs about" in result.stderr and "available" in result.stderr
    assert not list(tmp_path.iterdir())


def test_the_api_refuses_runs_that_cannot_fit():
    with pytest.raises(ValueError, match=r"memory: 1000000000000 trials of 10 drones"):
        run_trials(AlignmentParams(agents=10, box=2.0), trials=10**12)
    with pytest.raises(ValueError, match=r"memory: 1 trial of 10 drones recorded every 1"):
        run_trial(AlignmentParams(agents=10, box=2.0), RunParams(max_steps=10**12, record_every=1))


def test_many_trials_hold_few_futures(monkeypatch):
    # Thousands of trials on two threads: only a few are submitted ahead.
    from concurrent.futures import ThreadPoolExecutor

    import flocknav.simulate

    outstanding = [0, 0]  # now, most

    class Counting(ThreadPoolExecutor):
        def submit(self, fn, /, *args, **kwargs):
            outstanding[0] += 1
            outstanding[1] = max(outstanding[1], outstanding[0])
            future = super().submit(fn, *args, **kwargs)
            future.add_done_callback(lambda _: outstanding.__setitem__(0, outstanding[0] - 1))
            return future

    monkeypatch.setattr(flocknav.simulate, "ThreadPoolExecutor", Counting)
    assert flocknav.simulate.map_trials(lambda i: i, 5000, 2) == list(range(5000))
    assert outstanding[1] <= 8


@pytest.mark.parametrize("kind", ["zero", "fifo", "binary", "folder", "big"])
def test_configs_that_are_not_small_text_files_are_refused(tmp_path, kind):
    path = tmp_path / "c.toml"
    message = f"config: {str(path)!r} is not a regular file"
    if kind == "zero":
        path = "/dev/zero"
        message = "config: '/dev/zero' is not a regular file"
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "binary":
        path.write_bytes(b"agents = 3\n\x80\x81")
        message = f"config: {str(path)!r} is not a UTF-8 text file (byte 11 is 0x80)"
    elif kind == "folder":
        path.mkdir()
    else:
        path.write_text("# " + "x" * (1 << 20) + "\n")
        message = f"config: {str(path)!r} has 1048579 bytes, more than the 1048576"
    refused(runner.invoke(app, ["align", "--config", str(path)]), message)


# -- 10. option-parser errors are one line that names the value -----------------------------


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["align", "--agents", "abc"], "agents: got 'abc', must be an integer"),
        (["align", "--box", "1e5x"], "box: got '1e5x', must be a number"),
        (["navigate", "--seed", "1.5"], "seed: got '1.5', must be an integer"),
        (["align", "--agnets", "3"], "No such option: --agnets"),
        (["align", "--boundary"], "Option '--boundary' requires an argument"),
        (["animate"], "Missing argument 'trajectory'"),
        (["bogus"], "No such command 'bogus'"),
    ],
)
def test_parser_errors_are_one_line(args, message):
    refused(runner.invoke(app, args), message)


def test_parser_errors_from_the_installed_command():
    # The console script, not just the test runner, prints one line and exits 2.
    run = subprocess.run(
        [os.path.join(os.path.dirname(sys.executable), "flocknav"), "align", "--agents", "x"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr.strip().splitlines() == [
        "error: agents: got 'x', must be an integer (see flocknav align --help)"
    ]


# -- 11. a cold kernel cache is announced -------------------------------------------------


def test_uncached_tells_a_cold_cache_from_a_warm_one(tmp_path):
    # A tiny kernel with its own cache folder: cold, then compiled, then warm
    # in a new process.
    (tmp_path / "tinykernel.py").write_text(
        textwrap.dedent("""
        from numba import njit

        @njit(cache=True)
        def double(x):
            return 2 * x
    """)
    )
    script = textwrap.dedent("""
        import sys
        sys.path.insert(0, sys.argv[1])
        from flocknav.kernels import uncached
        from tinykernel import double
        before = uncached(double)
        double(2)
        print(before, uncached(double))
    """)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}

    def run() -> str:
        return subprocess.run(
            [sys.executable, "-c", script, str(tmp_path)], capture_output=True, text=True,
            env=env, timeout=120, check=True,
        ).stdout.split()  # fmt: skip

    assert run() == ["True", "False"]
    assert run() == ["False", "False"]


def test_a_cold_cache_is_announced_on_stderr(monkeypatch):
    import flocknav.kernels

    monkeypatch.setattr(flocknav.kernels, "uncached", lambda *kernels: True)
    result = runner.invoke(app, [*SMALL])
    assert result.exit_code == 0
    assert "compiling the kernels (once" in result.stderr
    monkeypatch.setattr(flocknav.kernels, "uncached", lambda *kernels: False)
    assert "compiling" not in runner.invoke(app, [*SMALL]).stderr


def test_the_cold_cache_notice_checks_the_engine_of_the_runs_dimension(monkeypatch):
    # A 3D run compiles the 3D engine (space3d.run3), not the 2D one: announced by it.
    import flocknav.kernels
    from flocknav.kernels import engine, space3d

    for cold, dim, said in ((space3d.run3, "3", "about 30-90 s"), (engine.run, "2", "30-90 s"),
                            (engine.run, "3", None), (space3d.run3, "2", None)):  # fmt: skip
        monkeypatch.setattr(flocknav.kernels, "uncached", lambda *k, cold=cold: cold in k)
        for command in (["align", "--agents", "20", "--max-steps", "5"],
                        ["navigate", "--max-steps", "5"]):  # fmt: skip
            result = runner.invoke(app, [*command, "--dim", dim, "--trials", "1", "--quiet"])
            assert result.exit_code == 0, result.output
            notices = [ln for ln in result.stderr.splitlines() if "compiling the kernels" in ln]
            assert len(notices) == (0 if said is None else 1), (dim, cold, notices)
            assert said is None or said in notices[0]


# -- 12. the avoid summary says how many followed --------------------------------------------


def test_avoid_summary_has_followers():
    result = runner.invoke(app, ["avoid", "--trials", "2", "--quiet"])
    assert result.exit_code == 0, result.output
    assert "followers        mean" in result.stdout


# -- 13. 3D flights and their outputs, as a hostile user tried them ------------------------


def test_the_flight_memory_estimate_counts_the_radio_ring_and_the_series(monkeypatch):
    # --delay keeps delay + 1 steps of every drone's broadcasts: 1e8 steps of 15 drones
    # were 96 GiB the estimate did not see (a MemoryError traceback in 3D, the OOM
    # killer in 2D).
    import flocknav.resources
    from flocknav.navigation import check_flights_memory, navigation_scenario

    seen: list[float] = []
    monkeypatch.setattr(
        flocknav.resources, "check_memory", lambda what, needed: seen.append(needed)
    )
    scenario = replace(navigation_scenario(3), max_steps=10**6)
    cases = [{"dim": 3}, {"dim": 3, "delay": 10**6}, {"dim": 3, "p_loss": 0.5},
             {"dim": 2, "delay": 10**6}]  # fmt: skip
    for case in cases:
        check_flights_memory(FlockingParams(**case), scenario, 1, 1, scenario.run())
    check_flights_memory(FlockingParams(dim=3), replace(scenario, swarm_metrics=True), 1, 1,
                         scenario.run())  # fmt: skip
    plain, delayed, lossy, delayed_2d, swarm = seen
    ring = (10**6 + 1) * 15 * (6 * 8 + 1 + 2 * 8)  # sent positions and headings, flag, hops
    assert delayed - plain >= ring and delayed_2d - plain >= 0.7 * ring
    assert lossy - plain >= (10**6 + 1) * 16  # the radio's two counts a step
    assert swarm - plain >= (10**6 + 1) * 24  # cohesion, connectivity, separation a step


def test_a_delay_that_cannot_fit_is_refused_up_front():
    result = runner.invoke(app, ["navigate", "--dim", "3", "--agents", "1000", "--max-steps",
                                 str(10**9), "--delay", str(10**9), "--trials", "1",
                                 "--quiet"])  # fmt: skip
    refused(result, "memory: 1 flight of 1000 drones over 1000000000 steps with messages "
                    "delayed 1000000000 steps needs about")  # fmt: skip


def said(result: Any) -> list[str]:
    """The lines on stderr, but the note that the kernels are being compiled."""
    return [line for line in result.stderr.splitlines() if "compiling the kernels" not in line]


def small_flight(*extra: str) -> list[str]:
    return ["avoid", "--dim", "3", "--trials", "2", "--max-steps", "12", "--workers", "1",
            "--quiet", *extra]  # fmt: skip


def test_an_output_that_cannot_be_written_loses_no_other(tmp_path, monkeypatch):
    # A full disk: the netCDF writer crashed the process (a traceback, then a segfault)
    # and took --out and the summary with it.
    import shutil

    import flocknav.cli

    free = shutil.disk_usage(tmp_path).free
    usage = shutil.disk_usage
    monkeypatch.setattr(shutil, "disk_usage",
                        lambda p: usage(p)._replace(free=4096) if str(p) == str(tmp_path)
                        else usage(p))  # fmt: skip

    def no_space(fig, path):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(flocknav.cli, "save_figure", no_space)
    out, rec, png, page = (tmp_path / n for n in ("o.csv", "r.nc", "p.png", "v.html"))
    # (A lap ends when it ends: the recording's size is known only after the flights.)
    lap = ["navigate", "--dim", "3", "--trials", "2", "--max-steps", "12", "--workers", "1",
           "--quiet"]  # fmt: skip
    result = runner.invoke(app, [*lap, "--out", str(out), "--record", str(rec), "--plot",
                                 str(png), "--view", str(page)])  # fmt: skip
    assert result.exit_code == 1, result.output
    assert "followers" in result.stdout and f"trials written   {out}" in result.stdout
    assert out.exists() and page.exists() and not rec.exists() and not png.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.csv", "v.html"]  # no temporaries
    assert said(result) == [
        f"error: record: cannot write {str(rec)!r}: it needs about 90.7 KiB, and only 4.0 KiB "
        f"are free on the disk of {str(tmp_path)!r}",
        f"error: plot: cannot write {str(png)!r} (No space left on device)",
        "flocknav navigate: 2 outputs not written; everything else was",
    ]
    assert free > 4096
    # A flight that flies all its steps (avoid): the size is known, refused before any work.
    result = runner.invoke(app, small_flight("--out", str(tmp_path / "o2.csv"), "--record",
                                             str(rec)))  # fmt: skip
    refused(result, f"record: cannot write {str(rec)!r}: it needs about 90.7 KiB, and only")
    assert not (tmp_path / "o2.csv").exists()


def test_a_recording_is_not_started_on_a_disk_without_room_for_it(tmp_path, monkeypatch):
    import shutil

    from flocknav.navigation import avoidance_scenario
    from flocknav.trajectory import Trajectory

    flights = run_flights(FlockingParams(dim=3), replace(avoidance_scenario(3), max_steps=5),
                          trials=1, workers=1, record_every=1)  # fmt: skip
    traj = Trajectory.from_flights(flights, "avoid")
    usage = shutil.disk_usage
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(p)._replace(free=10))
    message = r"^record: cannot write '.*r\.nc': it needs about 70\.3 KiB, and only 10 B are free"
    with pytest.raises(ValueError, match=message):
        traj.write(tmp_path / "sub" / "r.nc")
    assert not (tmp_path / "sub").exists() or not any((tmp_path / "sub").iterdir())
    monkeypatch.setattr(shutil, "disk_usage", usage)
    assert Trajectory.read(traj.write(tmp_path / "r.nc")).dim == 3


def _stop_at(trial: int, real: Any) -> Any:
    """``real`` (run_flight) that sends this process SIGTERM during flight ``trial``."""
    import signal

    def fly(*args: Any, **kwargs: Any) -> Any:
        result = real(*args, **kwargs)
        if kwargs["trial"] == trial:
            os.kill(os.getpid(), signal.SIGTERM)  # (the handler raises here, at once)
        return result

    return fly


def test_a_stopped_flight_batch_keeps_the_finished_flights(tmp_path, monkeypatch):
    import signal

    import pandas as pd

    import flocknav.navigation
    from flocknav.trajectory import Trajectory

    full = tmp_path / "full.csv"
    assert runner.invoke(app, small_flight("--trials", "5", "--out", str(full))).exit_code == 0
    monkeypatch.setattr(flocknav.navigation, "run_flight",
                        _stop_at(2, flocknav.navigation.run_flight))  # fmt: skip
    out, rec = tmp_path / "o.csv", tmp_path / "r.nc"
    result = runner.invoke(app, small_flight("--trials", "5", "--out", str(out), "--record",
                                             str(rec)))  # fmt: skip
    assert result.exit_code == 128 + signal.SIGTERM, result.output
    assert result.stdout == "" and "Traceback" not in result.stderr
    assert said(result) == [
        "flocknav avoid: stopped by SIGTERM; the 2 of 5 flights that had finished (trials 0 to "
        f"1) are in {out} and {rec}"
    ]
    kept = pd.read_csv(out)
    pd.testing.assert_frame_equal(kept, pd.read_csv(full).iloc[:2])
    assert Trajectory.read(rec).trials.tolist() == [0, 1]
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler is put back


def test_a_stopped_flight_batch_without_outputs_says_nothing_is_kept(monkeypatch):
    import flocknav.navigation

    monkeypatch.setattr(flocknav.navigation, "run_flight",
                        _stop_at(0, flocknav.navigation.run_flight))  # fmt: skip
    result = runner.invoke(app, small_flight())
    assert result.exit_code == 143 and said(result) == [
        "flocknav avoid: stopped by SIGTERM; 0 of 2 flights had finished; nothing is kept (give "
        "--out FILE to keep the finished flights' rows)"
    ]


def test_a_stopped_alignment_or_order_run_says_what_it_kept(tmp_path, monkeypatch):
    import signal

    import pandas as pd

    import flocknav.order
    import flocknav.simulate

    def stopped(*args: Any, **kwargs: Any) -> Any:
        os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(flocknav.simulate, "run_trials", stopped)
    result = runner.invoke(app, SMALL)
    assert result.exit_code == 143 and said(result) == [
        "flocknav align: stopped by SIGTERM; nothing is kept (the trials' table and files are "
        "written when all trials have run)"
    ]
    real = flocknav.order.run_order
    calls: list[int] = []

    @functools.wraps(real)  # (the options' defaults are read from its signature)
    def second_stops(*args: Any, **kwargs: Any) -> Any:
        calls.append(1)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGTERM)
        return real(*args, **kwargs)

    monkeypatch.setattr(flocknav.order, "run_order", second_stops)
    out = tmp_path / "o.csv"
    result = runner.invoke(app, ["order", "--agents", "20", "--noise", "0,1,2", "--transient",
                                 "5", "--steps", "5", "--trials", "2", "--out", str(out),
                                 "--quiet"])  # fmt: skip
    assert result.exit_code == 143 and said(result) == [
        f"flocknav order: stopped by SIGTERM; the 1 of 3 points that had finished are in {out}"
    ]
    assert pd.read_csv(out)["point"].tolist() == [0, 0]


def test_positions_and_scenarios_beyond_any_run_are_refused(tmp_path):
    # A file with a drone at 1e300 or an obstacle at 1e300: plot and animate died in
    # matplotlib (LinAlgError: Singular matrix); the API flew such scenarios with overflows.
    import json

    import xarray as xr

    from flocknav.navigation import avoidance_scenario, navigation_scenario
    from flocknav.scenarios import HalfSpace, Sphere, Waypoints

    good = tmp_path / "a.nc"
    assert runner.invoke(app, small_flight("--record", str(good))).exit_code == 0
    ds = xr.open_dataset(good, engine="h5netcdf").load()
    ds.close()
    x = ds["x"].values.copy()
    x[1, 3, 4] = 1e300
    ds.assign(x=(ds["x"].dims, x)).to_netcdf(tmp_path / "far.nc", engine="h5netcdf")
    config = json.loads(ds.attrs["config"])
    config["scenario"]["obstacles"][0]["point"] = [1e300, 0.0, 0.0]
    ds.attrs["config"] = json.dumps(config)
    ds.to_netcdf(tmp_path / "wall.nc", engine="h5netcdf")
    for command in (["plot", "-o", str(tmp_path / "p.png")], ["animate", "-o",
                    str(tmp_path / "a.gif")]):  # fmt: skip
        refused(runner.invoke(app, [command[0], str(tmp_path / "far.nc"), *command[1:]]),
                f"trajectory: '{tmp_path / 'far.nc'}' is damaged: variable x: got 1e+300 for "
                "drone 4 at trial 1 step 3, must be at most 1e+150 in magnitude")  # fmt: skip
        refused(runner.invoke(app, [command[0], str(tmp_path / "wall.nc"), *command[1:]]),
                f"trajectory: '{tmp_path / 'wall.nc'}' is damaged: config scenario: "
                "obstacles[0].point: got 1e+300, must be at most 1e+100 in magnitude")  # fmt: skip
    avoid, lap = avoidance_scenario(3), navigation_scenario(3)
    # (The obstacles and the path refuse such coordinates themselves now: see below.)
    with pytest.raises(ValueError, match=r"^obstacle\.center: got 1e\+300, must be at most"):
        replace(avoid, obstacles=(*avoid.obstacles, Sphere((1e300, 0.0, 0.0), 1.0)))
    with pytest.raises(ValueError, match=r"^obstacle\.point: got -1e\+101"):
        replace(avoid, obstacles=(HalfSpace((-1e101, 0.0, 0.0), (1.0, 0.0, 0.0)),))
    with pytest.raises(ValueError, match=r"^path\.points\[0\]: got 1e\+101, must be at most"):
        replace(lap, path=Waypoints(((0.0, 0.0, 1e101), (1.0, 1.0, 1.0))))
    with pytest.raises(ValueError, match=r"^start_region: got 1e\+300, must be at most"):
        replace(lap, start_region=(0.0, 0.0, 0.0, 1e300, 1e300, 1e300))
    replace(avoid, obstacles=(HalfSpace((1e100, 0.0, 0.0), (-1.0, 0.0, 0.0)),))  # the limit


def test_an_altitude_too_large_for_the_start_cube_is_refused_by_name():
    # The start cube of side 1.7 rounded to a point: refused as a start_region the user
    # never gave.
    from flocknav.navigation import avoidance_scenario, navigation_scenario

    message = "altitude: got 1e+17, must be less than 2^53 = 9.0072e+15 in magnitude"
    refused(runner.invoke(app, ["navigate", "--dim", "3", "--altitude", "1e17"]), message)
    refused(runner.invoke(app, ["avoid", "--dim", "3", "--altitude", "1e17"]), message)
    with pytest.raises(ValueError, match=r"^altitude: got 9\.0072e\+15, must be less than 2\^53"):
        navigation_scenario(3, altitude=2.0**53)
    assert avoidance_scenario(3, altitude=-(2.0**53 - 1)).start_region[2] < -(2.0**53 - 2)


@pytest.mark.parametrize(
    ("density", "message"),
    [("1e-320", "density: got 1e-320, which makes the box side sqrt(N / density) = inf"),
     ("1,1e-320", "density: got 1e-320, which makes the box side sqrt(N / density) = inf"),
     ("1,nan", "density: got nan, must be a finite number > 0"),
     ("2,0", "density: got 0.0, must be a finite number > 0")],
)  # fmt: skip
def test_order_densities_are_refused_under_their_own_name(density, message):
    refused(runner.invoke(app, ["order", "--density", density, "--quiet"]), message)


@pytest.mark.parametrize(
    ("args", "message"),
    [(["plot", "", "-o", "x.png"], "trajectory: got '', must be a file name"),
     (["plot", "x.nc", "-o", ""], "output: got '', must be a file name"),
     (["navigate", "--record", ""], "record: got '', must be a file name"),
     (["avoid", "--config", " "], "config: got ' ', must be a file name"),
     (["sweep", ""], "config: got '', must be a file name"),
     (["plot", "/dev/null", "-o", "x.png"], "trajectory: no file '/dev/null' (not a regular file)"),
     (["view", ".", "-o", "x.html"], "trajectory: no file '.' (a folder)")],
)  # fmt: skip
def test_empty_file_names_and_files_that_are_not_files_are_named(args, message):
    # An empty name was read as '.' and reported as "no file '.'".
    refused(runner.invoke(app, args), message)


def test_flight_reports_say_what_they_measured():
    result = runner.invoke(app, ["avoid", "--dim", "3", "--max-steps", "10", "--t-dis", "301",
                                 "--max-neighbours", "100000000000", "--trials", "1",
                                 "--quiet"])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "max_neighbours = 100000000000  (docs/realworld.md)" in result.stdout  # not 1e+11
    assert "over the last 11 steps (all; t_dis = 301), averaged over trials" in result.stdout


def test_an_animation_of_one_frame_says_one_frame(tmp_path):
    rec = tmp_path / "r.nc"
    assert runner.invoke(app, small_flight("--record", str(rec))).exit_code == 0
    result = runner.invoke(app, ["animate", str(rec), "-o", str(tmp_path / "a.gif"), "--stride",
                                 "100", "--quiet"])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("flocknav animate: 1 frame of trial 0 (avoid 3D)")


def test_every_flag_shows_its_default_as_off():
    for command in ("navigate", "reproduce", "animate", "tune"):
        text = " ".join(runner.invoke(app, [command, "--help"]).stdout.split())
        assert "no-quiet]" not in text and "no-quick]" not in text
        assert "No progress bar [default: off]" in text


@pytest.mark.parametrize(("dim", "side"), [("2", "1.917"), ("3", "1.7")])
def test_a_wall_inside_the_start_region_is_refused_by_name(dim, side):
    # It was refused as a start_region (that the user never gave) overlapping obstacles[0].
    message = f"wall: got 0.5, must be at x >= {side}: the flock starts in x from 0 to {side}"
    refused(runner.invoke(app, ["avoid", "--dim", dim, "--wall", "0.5"]), message)
    result = runner.invoke(app, ["avoid", "--dim", dim, "--wall", side, "--max-steps", "2",
                                 "--trials", "1", "--quiet"])  # fmt: skip
    assert result.exit_code == 0, result.output


def _no_space(*args: Any, **kwargs: Any) -> Any:
    raise OSError(28, "No space left on device")


def test_drawing_commands_on_a_full_disk_fail_in_one_line(tmp_path, monkeypatch):
    # plot, view and animate (GIF) printed tracebacks; Pillow's GIF writer failed again
    # when collected ("Exception ignored in PluginV3.__del__").
    import pathlib

    import flocknav.cli
    import flocknav.viewer

    rec = tmp_path / "r.nc"
    assert runner.invoke(app, small_flight("--record", str(rec))).exit_code == 0
    cases = [
        (flocknav.cli, "save_figure", ["plot", str(rec), "-o", str(tmp_path / "p.png")]),
        (flocknav.viewer, "write_view", ["view", str(rec), "-o", str(tmp_path / "v.html")]),
        (pathlib.Path, "write_bytes", ["animate", str(rec), "-o", str(tmp_path / "a.gif"),
                                       "--quiet"]),
    ]  # fmt: skip
    for owner, name, args in cases:
        with monkeypatch.context() as patch:
            patch.setattr(owner, name, _no_space)
            result = runner.invoke(app, args)
        assert result.exit_code == 1, result.output
        assert said(result) == [f"error: output: cannot write {args[3]!r} (No space left on "
                                "device)"]  # fmt: skip
        assert "Traceback" not in result.stderr and result.stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.nc"]


def test_a_video_that_ffmpeg_did_not_finish_is_not_reported_as_written(tmp_path, monkeypatch):
    # ffmpeg out of disk space printed its error, but the command said it had written the
    # video and kept the truncated file.
    from pathlib import Path

    import imageio_ffmpeg

    from flocknav.animation import check_mp4

    rec, good = tmp_path / "r.nc", tmp_path / "good.mp4"
    assert runner.invoke(app, small_flight("--record", str(rec))).exit_code == 0
    result = runner.invoke(app, ["animate", str(rec), "-o", str(good), "--quiet"])
    assert result.exit_code == 0, result.output
    check_mp4(good)  # a whole video passes
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(OSError, match="ffmpeg did not finish the video"):
        check_mp4(cut)
    data = good.read_bytes()

    def truncating(path: str, *args: Any, **kwargs: Any) -> Any:
        Path(path).write_bytes(data[:1000])  # what a full disk leaves
        while True:
            yield

    monkeypatch.setattr(imageio_ffmpeg, "write_frames", truncating)
    out = tmp_path / "bad.mp4"
    result = runner.invoke(app, ["animate", str(rec), "-o", str(out), "--quiet"])
    assert result.exit_code == 1 and not out.exists(), result.output
    assert said(result) == [f"error: output: cannot write {str(out)!r} (ffmpeg did not finish "
                            "the video (1000 bytes, incomplete: is the disk full?))"]  # fmt: skip


def test_reproduce_on_a_full_disk_fails_in_one_line(tmp_path, monkeypatch):
    import flocknav.experiments

    monkeypatch.setitem(flocknav.experiments.EXPERIMENTS, "fig3", lambda settings: object())
    monkeypatch.setattr(flocknav.experiments, "write_outcome", _no_space)
    result = runner.invoke(app, ["reproduce", "fig3", "--out", str(tmp_path / "r"), "--quiet"])
    assert result.exit_code == 1, result.output
    assert said(result) == [f"error: out: cannot write fig3's results to '{tmp_path / 'r'}' (No "
                            "space left on device)"]  # fmt: skip


def test_an_informed_drone_failing_twice_is_refused_under_both_names():
    # "failures: drone 0 is listed twice" when it was listed once and failed once by
    # --fail-informed-at.
    message = "fail_informed_at: got 10, but failures already has informed drone 0 fail at step 3"
    refused(runner.invoke(app, ["navigate", "--failures", "0:3", "--fail-informed-at", "10"]),
            message)  # fmt: skip


def test_order_reads_a_config_with_the_keys_of_its_sweep_points(tmp_path):
    # Every other set-up took --config; order, a sweep kind too, had none.
    from flocknav.setups import KEYS

    config = tmp_path / "o.toml"
    config.write_text("dim = 3\nagents = 30\ntransient = 5\nsteps = 5\nnoise = 1.5\n"
                      "trials = 2\nseed = 3\n")  # fmt: skip
    same = ["--dim", "3", "--agents", "30", "--transient", "5", "--steps", "5", "--trials", "2",
            "--seed", "3", "--quiet", "--json"]  # fmt: skip
    by_file = runner.invoke(app, ["order", "--config", str(config), "--quiet", "--json"])
    by_options = runner.invoke(app, ["order", *same, "--noise", "1.5"])
    assert by_file.exit_code == 0, by_file.output
    assert json.loads(by_file.stdout)["points"] == json.loads(by_options.stdout)["points"]
    over = runner.invoke(app, ["order", "--config", str(config), "--noise", "0,2", "--quiet",
                               "--json"])  # fmt: skip
    assert [p["noise"] for p in json.loads(over.stdout)["points"]] == [0.0, 2.0]
    config.write_text("bogus = 1\n")
    refused(runner.invoke(app, ["order", "--config", str(config)]),
            f"config: unknown key 'bogus' in {str(config)!r}; allowed keys: agents")  # fmt: skip
    for key in KEYS["order"]:  # every key of a sweep point of kind order is a key here
        config.write_text(f"{key} = []\n")
        assert "unknown key" not in runner.invoke(app, ["order", "--config", str(config)]).stderr


# -- Ctrl-C during the first compile ------------------------------------------------------


def test_ctrl_c_during_the_first_compile_says_what_it_waits_for_and_exits_130(tmp_path):
    # A cold cache (its own NUMBA_CACHE_DIR): the worker threads compile for 20 s or more,
    # and nothing interrupts a compile. The first Ctrl-C let the running trials end; the
    # second stopped the run (its line said), but the interpreter then joined the
    # compiling threads, and the third Ctrl-C printed a KeyboardInterrupt traceback from
    # threading._shutdown. Now the first says that it waits for the trials under way
    # (the wait looked like a hang), and the run ends at the second: its line, exit 130.
    import signal
    import time

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "PYTHONUNBUFFERED": "1"}
    command = [sys.executable, "-m", "flocknav", "align", "--agents", "20", "--trials", "2",
               "--workers", "2", "--max-steps", "50", "--quiet"]  # fmt: skip

    # (Tests started in the background by a shell ignore SIGINT, and the child would
    # inherit that and run to its end: it is given Python's default handling.)
    def default_sigint() -> None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, preexec_fn=default_sigint)  # fmt: skip
    assert process.stderr is not None
    notice = process.stderr.readline()
    assert "compiling the kernels" in notice, notice
    begin = time.monotonic()
    for _ in range(4):  # every 1.5 s until it has ended
        time.sleep(1.5)
        if process.poll() is not None:
            break
        process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=300)
    assert process.returncode == 130, err
    assert "Traceback" not in err and out == ""
    assert err.splitlines() == [
        simulate.STOPPING,
        "flocknav align: stopped by SIGINT; nothing is kept (the trials' table and files are "
        "written when all trials have run)",
    ]
    assert time.monotonic() - begin < 10.0  # not after the compile (20 s or more)


def test_ctrl_c_outside_a_run_says_one_line_and_exits_130(monkeypatch):
    # Before the run started (here: while the cache is looked at) a Ctrl-C left typer's
    # silent exit 130: no word of what happened.
    import flocknav.cli

    def interrupted(*args: Any, **kwargs: Any) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(flocknav.cli, "_compile_notice", interrupted)
    result = runner.invoke(app, SMALL)
    assert result.exit_code == 130 and result.stdout == ""
    assert said(result) == ["flocknav align: stopped by SIGINT; nothing more is written"]


_BEYOND = "must be at most 1e+100 in magnitude (larger values overflow the simulation)"


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: Sphere((1e300, 0.0, 0.0), 1.0), "obstacle.center: got 1e+300"),
        (lambda: HalfSpace((0.0, -1e101, 0.0), (0.0, 0.0, 1.0)), "obstacle.point: got -1e+101"),
        (lambda: Cylinder((0.0, 1e300), 1.0), "obstacle.center_xy: got 1e+300"),
        (lambda: HalfPlane((1e300, 0.0), (1.0, 0.0)), "obstacle.point: got 1e+300"),
        (lambda: Disc((0.0, 1e300), 1.0), "obstacle.center: got 1e+300"),
        (lambda: Segment((0.0, 0.0), (1e300, 0.0)), "obstacle.b: got 1e+300"),
        (lambda: Waypoints(((0.0, 0.0), (1e300, 1.0))), "path.points[1]: got 1e+300"),
        (lambda: Waypoints(((0.0, 0.0, -1e300),)), "path.points[0]: got -1e+300"),
    ],
)  # fmt: skip
def test_scenario_classes_refuse_coordinates_beyond_1e100(make, message):
    # The classes took 1e300 (only a Scenario, the files and the options refused it).
    with pytest.raises(ValueError) as caught:
        make()
    assert str(caught.value) == f"{message}, {_BEYOND}"


def test_scenario_classes_take_coordinates_up_to_1e100_and_any_direction():
    assert Sphere((1e100, -1e100, 0.0), 1.0).center == (1e100, -1e100, 0.0)
    assert Waypoints(((0.0, 0.0), (1e100, 0.0))).points[1] == (1e100, 0.0)
    # Normals and headings are directions: any length, stored normalised (a sum of
    # squares of 1e200 overflowed to inf and made a zero normal).
    assert HalfSpace((0.0,) * 3, (1e300, 1e300, 0.0)).normal == pytest.approx(
        (0.5**0.5,) * 2 + (0.0,)
    )
    assert HalfPlane((0.0, 0.0), (0.0, 1e300)).normal == (0.0, 1.0)
    assert Sphere((0.0,) * 3, 1.0, heading=(0.0, 0.0, 1e300)).heading == (0.0, 0.0, 1.0)


def test_a_damaged_file_names_the_obstacle_by_its_index(tmp_path):
    from flocknav.navigation import avoidance_scenario
    from flocknav.scenarios.serialise import scenario_from_dict, scenario_to_dict

    data = scenario_to_dict(avoidance_scenario(3))
    data["obstacles"] = [*data["obstacles"], {"type": "sphere", "center": [1e300, 0, 0],
                                              "radius": 1.0}]  # fmt: skip
    k = len(data["obstacles"]) - 1
    with pytest.raises(ValueError) as caught:
        scenario_from_dict(data)
    assert str(caught.value) == f"obstacles[{k}].center: got 1e+300, {_BEYOND}"


@pytest.mark.parametrize(
    ("args", "text"),
    [(["navigate", "--a-max", "1e400"], "a_max: got '1e400'"),
     (["navigate", "--a-max", "-1E400"], "a_max: got '-1E400'"),
     (["align", "--noise", "1e999"], "noise: got '1e999'")],
)  # fmt: skip
def test_numbers_beyond_the_floats_are_not_read_as_inf(args, text):
    # --a-max 1e400 read as inf: "no bound", unsaid. Only inf spells infinity.
    result = runner.invoke(app, [*args, "--trials", "1", "--quiet"])
    refused(result, f"{text}, must be a number at most 1.798e+308 in magnitude (it would read "
                    "as inf; write inf for infinity)")  # fmt: skip


def test_an_a_max_of_inf_is_no_bound():
    base = ["navigate", "--agents", "10", "--trials", "1", "--max-steps", "10", "--json",
            "--quiet", "--workers", "1"]  # fmt: skip
    unbounded = runner.invoke(app, [*base, "--a-max", "inf"])
    assert unbounded.exit_code == 0, unbounded.output
    assert json.loads(unbounded.stdout)["min_distance"] == json.loads(
        runner.invoke(app, base).stdout)["min_distance"]  # fmt: skip


def test_config_numbers_beyond_the_floats_are_not_read_as_inf(tmp_path):
    # a_max = 1e400 in a config (or a sweep's grid) read as inf: "no bound", unsaid.
    config = tmp_path / "c.toml"
    config.write_text("agents = 10\na_max = 1e400\n")
    refused(runner.invoke(app, ["navigate", "--config", str(config), "--trials", "1"]),
            f"config: '{config}' line 2: got 1e400, must be a number at most 1.798e+308 in "
            "magnitude (it would read as inf; write inf for infinity)")  # fmt: skip
    # The line is the value's, not the first place its text appears (a comment here).
    config.write_text("# a_max = 1e400 would be refused\nagents = 10\na_max = 1e400\n")
    refused(runner.invoke(app, ["navigate", "--config", str(config), "--trials", "1"]),
            f"config: '{config}' line 3: got 1e400, must be")  # fmt: skip
    sweep = tmp_path / "s.toml"
    sweep.write_text('kind = "navigate"\ntrials = 1\n[grid]\na_max = [1.0, -1e400]\n')
    refused(runner.invoke(app, ["sweep", str(sweep), "--out", str(tmp_path / "o")]),
            f"config: '{sweep}' line 4: got -1e400, must be")  # fmt: skip
    assert not (tmp_path / "o").exists()
    config.write_text("agents = 10\nmax_steps = 10\na_max = inf\n")  # inf itself: no bound
    result = runner.invoke(app, ["navigate", "--config", str(config), "--trials", "1", "--quiet"])
    assert result.exit_code == 0, result.output
    refused(runner.invoke(app, ["order", "--noise", "0,1e400", "--trials", "1"]),
            "noise: got '1e400', must be a number at most 1.798e+308")  # fmt: skip
