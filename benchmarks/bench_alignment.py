"""Benchmark the WVEM alignment step: flocknav's compiled kernel vs numpy and scipy.

Set-up (paper, section 4.1): density rho = 4.102 (box side L = sqrt(N / rho)),
interaction radius r = 1, speed 0.03, noise 0, one alpha drone (drone 0,
heading pi/4) and weights k_alpha = 10, k_beta = 5, k_gamma = 1; synchronous
update, one thread. For each N it prints, in million agent-steps per second:

* flocknav: the compiled engine ``flocknav.kernels.engine.run`` as an
  alignment trial, called directly with no stopping rule, so that it runs
  exactly ``steps`` updates;
* numpy: a plain O(N^2) step (full N x N displacement matrices), where memory
  allows;
* cKDTree: scipy's periodic k-d tree neighbour search plus ``np.bincount``
  weighted sums,

then the paper's Table 1 workload (400 trials of N = 201) on 1 and 2 worker
threads (5 paired runs, the median speed-up), and numba's first-call compile
time (cold and warm cache).

Run ``python benchmarks/bench_alignment.py`` (about 4-6 minutes on 2 cores),
``--quick`` for a short run, ``--sizes 201,501`` to pick sizes,
``--workload-only`` for the Table 1 workload alone (~40 s).
"""

from __future__ import annotations

import os

# One thread for numpy's BLAS (the O(N^2) step uses a matrix product); set
# before numpy is imported.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from functools import partial  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402
import scipy  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

import flocknav  # noqa: E402
from flocknav.kernels import engine  # noqa: E402

DENSITY = 4.102
RADIUS = 1.0
SPEED = 0.03
HEADING = math.pi / 4
WEIGHTS = (10.0, 5.0, 1.0)  # k_alpha, k_beta, k_gamma

DEFAULT_SIZES = (201, 501, 5_000, 50_000, 1_000_000)
QUICK_MAX_N = 5_000
NUMPY_MAX_N = 5_000
NUMPY_BYTES_PER_PAIR = 40  # peak of the O(N^2) step: ~5 float64 N x N arrays
KDTREE_MAX_STEP_S = 20.0
KERNEL_FIRST_AGENT_STEPS = 1_000_000  # size of the kernel's first calibration run
# From this N on, 'uniform' windows are shorter (WINDOW_AGENT_STEPS / N steps)
# and one initial state is enough.
LARGE_N = 50_000
WINDOW = 200  # steps from the uniform start in the 'uniform' column
WINDOW_AGENT_STEPS = 20_000_000  # window length for N >= LARGE_N: this / N steps

TARGET_RATE = 7.0  # M agent-steps/s per core, every N >= 201
TARGET_SCALING = 2.0  # per-agent-step cost at 1e6 within 2x of 5,000
TARGET_SPEEDUP = 1.85  # 2 workers vs 1, median of the paired runs

COMPILE_SNIPPET = (
    "import time; t=time.perf_counter(); import flocknav; "
    "flocknav.run_trial(flocknav.AlignmentParams(agents=20, box=2.2)); "
    "print(time.perf_counter()-t)"
)


@dataclass(frozen=True)
class Flock:
    """A flock at one step (drone labels in order); ``box`` is the side L."""

    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    alpha: np.ndarray
    demanded: np.ndarray
    box: float

    @property
    def n(self) -> int:
        return int(self.x.shape[0])

    def moved(self, x: np.ndarray, y: np.ndarray, theta: np.ndarray) -> Flock:
        """The same flock with a new state."""
        return Flock(x, y, theta, self.alpha, self.demanded, self.box)


@dataclass(frozen=True)
class Timing:
    """A best-of-repeats measurement: ``rate`` in M agent-steps/s, or a reason for none."""

    rate: float | None
    steps: int = 0
    seconds: float = 0.0
    note: str = ""


# --------------------------------------------------------------------------- set-up


def paper_flock(n: int, seed: int = 0) -> Flock:
    """The paper's initial condition for N drones at density 4.102."""
    box = math.sqrt(n / DENSITY)
    params = flocknav.AlignmentParams.for_model(
        "wvem", agents=n, box=box, radius=RADIUS, speed=SPEED, noise=0.0,
        k_alpha=WEIGHTS[0], k_beta=WEIGHTS[1], k_gamma=WEIGHTS[2], informed=1, reference=HEADING,
    )  # fmt: skip
    state = flocknav.paper_initial_state(params, np.random.default_rng(seed))
    return Flock(
        state.positions[:, 0].copy(),
        state.positions[:, 1].copy(),
        state.headings.copy(),
        state.alpha.copy(),
        state.demanded.copy(),
        box,
    )


def cpu_model() -> str:
    """The CPU model name from /proc/cpuinfo, or the platform's guess."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def available_memory() -> int:
    """Bytes of memory available now (MemAvailable), or 8 GiB if unknown."""
    try:
        with open("/proc/meminfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 8 << 30


def load_average() -> str:
    """The 1, 5 and 15 minute load averages (other jobs on the machine skew timings)."""
    if not hasattr(os, "getloadavg"):
        return "?"
    return ", ".join(f"{v:.2f}" for v in os.getloadavg())


def header() -> str:
    """Machine and library versions."""
    load = load_average()
    return "\n".join(
        [
            "WVEM alignment step benchmark (synchronous, noise 0, one alpha drone)",
            f"  rho = {DENSITY}, r = {RADIUS:g}, v0 = {SPEED:g}, "
            f"k = {WEIGHTS[0]:g}/{WEIGHTS[1]:g}/{WEIGHTS[2]:g}, one thread",
            f"  machine: {os.cpu_count()} cores, {cpu_model()}, load average {load}",
            f"  python {platform.python_version()}, numpy {np.__version__}, "
            f"numba {numba.__version__}, scipy {scipy.__version__}, "
            f"flocknav {flocknav.__version__}",
        ]
    )


# --------------------------------------------------------------------------- the three steps


def kernel_run(flock: Flock, steps: int) -> Flock:
    """Exactly ``steps`` synchronous updates with flocknav's compiled kernel.

    No stopping rule (threshold NaN), so the engine never stops early;
    nothing is recorded (zero-length arrays).
    """
    x, y, theta = flock.x.copy(), flock.y.copy(), flock.theta.copy()
    zeros = np.zeros(x.size, np.int64)
    snap = np.zeros((0, x.size))
    flag = np.zeros((0, x.size), np.int8)
    engine.run(
        (x, y, theta, flock.alpha.copy(), flock.demanded.copy(), zeros, zeros.copy()),
        (engine.VICSEK, engine.SYNCHRONOUS, flock.box, RADIUS, SPEED, 0.0,
         np.array([0.0, *WEIGHTS]), np.zeros(7), False, engine.ANGULAR, False),
        engine.no_path(),
        engine.no_obstacles(),
        (int(steps), 0, math.nan, 1, HEADING, 0.0),
        np.random.default_rng(0),
        (*engine.no_series(), np.zeros((0, 3), np.int64), *engine.no_flight_measures()),
        (snap, snap, snap, flag, flag),
    )  # fmt: skip
    return flock.moved(x, y, theta)


def wrap_position(p: np.ndarray, box: float) -> np.ndarray:
    """Wrap coordinates into [0, box) (a tiny negative value rounds to 0, not box)."""
    w: np.ndarray = np.mod(p, box)
    w[w >= box] = 0.0
    return w


def finish_step(flock: Flock, sum_cos: np.ndarray, sum_sin: np.ndarray) -> Flock:
    """Eq. 11-12 and 2-3 from the weighted sums: atan2, no-neighbour rule, move, wrap."""
    lone = (sum_cos == 0.0) & (sum_sin == 0.0)
    theta = np.where(
        flock.alpha, flock.demanded, np.where(lone, flock.theta, np.arctan2(sum_sin, sum_cos))
    )
    x = wrap_position(flock.x + SPEED * np.cos(theta), flock.box)
    y = wrap_position(flock.y + SPEED * np.sin(theta), flock.box)
    return flock.moved(x, y, theta)


def layer_weights(alpha: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """Eq. 7-10: the weight of each drone from its layer (alpha, beta, else gamma)."""
    k_alpha, k_beta, k_gamma = WEIGHTS
    return np.where(alpha, k_alpha, np.where(beta, k_beta, k_gamma))


def numpy_step(flock: Flock) -> Flock:
    """One synchronous step, O(N^2): full minimum-image displacement matrices."""
    x, y, box = flock.x, flock.y, flock.box
    half = 0.5 * box
    d2 = np.zeros((flock.n, flock.n))
    for p in (x, y):
        d = p[None, :] - p[:, None]  # d[i, j] = p_j - p_i
        np.subtract(d, box, out=d, where=d > half)
        np.add(d, box, out=d, where=d < -half)
        d *= d
        d2 += d
        del d
    adjacent = (d2 > 0.0) & (d2 <= RADIUS * RADIUS)  # eq. 4
    del d2
    beta = ~flock.alpha & adjacent[:, flock.alpha].any(axis=1)
    c = layer_weights(flock.alpha, beta)
    sums = adjacent.astype(np.float64) @ np.column_stack(
        [c * np.cos(flock.theta), c * np.sin(flock.theta)]
    )
    return finish_step(flock, sums[:, 0], sums[:, 1])


def kdtree_neighbours(flock: Flock, method: str) -> tuple[np.ndarray, np.ndarray]:
    """Directed neighbour pairs (i sees j), each unordered pair both ways.

    The tree searches a hair beyond r; the exact test 0 < d^2 <= r^2 on
    minimum-image displacements then decides, as in the other two steps.
    """
    points = np.column_stack([flock.x, flock.y])
    tree = cKDTree(points, boxsize=flock.box)
    reach = RADIUS * (1.0 + 1e-9)
    if method == "query_pairs":
        pairs = tree.query_pairs(reach, output_type="ndarray")
        i, j = pairs[:, 0], pairs[:, 1]
    else:
        found = tree.sparse_distance_matrix(tree, reach, output_type="ndarray")
        i, j = found["i"], found["j"]
    half = 0.5 * flock.box
    dx = flock.x[j] - flock.x[i]
    dy = flock.y[j] - flock.y[i]
    dx = np.where(dx > half, dx - flock.box, np.where(dx < -half, dx + flock.box, dx))
    dy = np.where(dy > half, dy - flock.box, np.where(dy < -half, dy + flock.box, dy))
    d2 = dx * dx + dy * dy
    keep = (d2 > 0.0) & (d2 <= RADIUS * RADIUS)
    i, j = i[keep], j[keep]
    if method == "query_pairs":  # i < j only: add the other direction
        i, j = np.concatenate([i, j]), np.concatenate([j, i])
    return i, j


def kdtree_step(flock: Flock, method: str = "query_pairs") -> Flock:
    """One synchronous step: cKDTree neighbour pairs plus ``np.bincount`` sums."""
    n = flock.n
    i, j = kdtree_neighbours(flock, method)
    beta = np.zeros(n, dtype=bool)
    beta[i[flock.alpha[j]]] = True  # i sees an alpha drone
    beta &= ~flock.alpha
    c = layer_weights(flock.alpha, beta)
    wc = (c * np.cos(flock.theta))[j]
    ws = (c * np.sin(flock.theta))[j]
    sum_cos = np.bincount(i, weights=wc, minlength=n)
    sum_sin = np.bincount(i, weights=ws, minlength=n)
    return finish_step(flock, sum_cos, sum_sin)


def stepper(step: Callable[[Flock], Flock]) -> Callable[[Flock, int], Flock]:
    """Turn a one-step function into ``run(flock, steps)``."""

    def run(flock: Flock, steps: int) -> Flock:
        for _ in range(steps):
            flock = step(flock)
        return flock

    return run


# --------------------------------------------------------------------------- measuring


def best_time(run: Callable[[Flock, int], Flock], flock: Flock, steps: int, repeats: int) -> float:
    """Best wall time of ``repeats`` runs of ``steps`` steps from ``flock``."""
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        run(flock, steps)
        best = min(best, time.perf_counter() - t)
    return best


def measure(
    run: Callable[[Flock, int], Flock],
    flock: Flock,
    target_s: float,
    repeats: int,
    first_steps: int = 1,
) -> Timing:
    """Calibrate the step count to take ~``target_s``, then the best of ``repeats``.

    The calibration runs (doubling the steps until one takes half the
    target) are also the warm-up. When one step alone is longer than the
    target it is measured once more at most (the calibration run counts).
    """
    steps = first_steps
    while True:
        t = time.perf_counter()
        run(flock, steps)
        took = time.perf_counter() - t
        if took >= target_s / 2:
            break
        steps *= 2
    if steps == 1 and took >= target_s:
        best = took
        if repeats > 1 and took < 10.0:
            best = min(best, best_time(run, flock, 1, 1))
    else:
        steps = max(1, round(steps * target_s / took))
        best = best_time(run, flock, steps, repeats)
    return Timing(flock.n * steps / best / 1e6, steps, best)


def window_rate(n: int, target_s: float, repeats: int) -> Timing:
    """flocknav over the first steps of fresh uniform flocks: the stated density.

    Left alone, a noise-free flock clumps, and the local density (so the cost
    of a step) grows with time; a window of ``WINDOW`` steps from the
    paper's uniform start measures the step at rho = 4.102 itself. Calls are
    repeated on independent initial states (seeds 0, 1, ...) to fill
    ``target_s``. For N >= 50,000 the window is shorter (``WINDOW_AGENT_STEPS
    / N`` steps) and includes the once-per-call cost (allocation and the
    first sort of drones that arrive in random order), so it errs low.
    """
    w = WINDOW if n < LARGE_N else max(10, WINDOW_AGENT_STEPS // n)
    flocks = [paper_flock(n, seed) for seed in range(64 if n < LARGE_N else 1)]
    t = time.perf_counter()
    kernel_run(flocks[0], w)  # warm-up and calibration
    calls = max(1, min(len(flocks), round(target_s / (time.perf_counter() - t))))
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        for f in flocks[:calls]:
            kernel_run(f, w)
        best = min(best, time.perf_counter() - t)
    return Timing(n * w * calls / best / 1e6, w, best)


def pick_kdtree_method(flock: Flock) -> tuple[str, dict[str, float]]:
    """Time one step of each cKDTree search (best of 3); return the faster and the times."""
    times = {
        method: best_time(stepper(partial(kdtree_step, method=method)), flock, 1, 3)
        for method in ("query_pairs", "sparse_distance_matrix")
    }
    return min(times, key=times.__getitem__), times


def heading_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Largest angular difference between two heading arrays (wrapped)."""
    d = np.angle(np.exp(1j * (a - b)))
    return float(np.abs(d).max())


def agreement(n: int, kd_method: str) -> list[str]:
    """One step from the same state: numpy and cKDTree headings against the kernel's."""
    flock = paper_flock(n, seed=1)
    ref = kernel_run(flock, 1)
    lines = [f"Agreement with flocknav's kernel, one step at N = {n} (need < 1e-9):"]
    for name, got in (
        ("numpy O(N^2)", numpy_step(flock)),
        ("cKDTree", kdtree_step(flock, kd_method)),
    ):
        gap = heading_gap(got.theta, ref.theta)
        pos = max(float(np.abs(got.x - ref.x).max()), float(np.abs(got.y - ref.y).max()))
        verdict = "ok" if gap < 1e-9 else "MISMATCH"
        lines.append(
            f"  {name:<13} max |d heading| = {gap:.1e}, max |d position| = {pos:.1e}  {verdict}"
        )
    return lines


# --------------------------------------------------------------------------- the table


def fmt_rate(t: Timing) -> str:
    return f"{t.rate:9.3f}" if t.rate is not None else f"{'n/a':>9}"


def fmt_ratio(a: Timing, b: Timing) -> str:
    if a.rate is None or b.rate is None:
        return f"{'n/a':>9}"
    return f"{a.rate / b.rate:8.1f}x"


def size_table(sizes: list[int], repeats: int, target_s: float, kd_method: str) -> list[str]:
    """Measure every size with the three steps and return the table's lines."""
    memory = available_memory()
    rows: list[tuple[int, float, Timing, Timing, Timing, Timing]] = []
    kd_per_agent: float | None = None  # seconds per agent-step at the last size
    kd_run = stepper(partial(kdtree_step, method=kd_method))
    notes: list[str] = []
    for n in sizes:
        flock = paper_flock(n)
        print(f"  N = {n:,} ...", end="", flush=True)
        first = max(1, KERNEL_FIRST_AGENT_STEPS // n)
        uniform = window_rate(n, target_s, repeats)
        fn = measure(kernel_run, flock, target_s, repeats, first)
        need = NUMPY_BYTES_PER_PAIR * n * n
        if n > NUMPY_MAX_N or need > memory // 2:
            np_t = Timing(None, note=f"N x N arrays need ~{need / 2**30:,.0f} GiB")
        else:
            np_t = measure(stepper(numpy_step), flock, target_s, repeats)
        guess = None if kd_per_agent is None else kd_per_agent * n * 1.5
        if guess is not None and guess > KDTREE_MAX_STEP_S:
            kd_t = Timing(None, note=f"one step ~{guess:.0f} s > {KDTREE_MAX_STEP_S:g} s")
        else:
            kd_t = measure(kd_run, flock, target_s, repeats)
        if kd_t.rate is not None:
            kd_per_agent = 1e-6 / kd_t.rate
        for label, t in (("numpy", np_t), ("cKDTree", kd_t)):
            if t.note:
                notes.append(f"  N = {n:,}: {label} n/a ({t.note})")
        rows.append((n, flock.box, uniform, fn, np_t, kd_t))
        print(" done", flush=True)

    lines = [
        "",
        "Rates in million agent-steps per second, best of repeats.",
        f"uniform: flocknav over the first {WINDOW} steps of fresh uniform flocks (rho = 4.102);",
        "  for N >= 50,000 windows of 2e7 / N steps, once-per-call cost included.",
        "evolved: flocknav run on from one start for ~1 s (steps given): a noise-free flock",
        "  clumps, so later steps see denser neighbourhoods and cost more.",
        "numpy and cKDTree are timed like 'evolved' (from the same start).",
        f"{'N':>10} {'L':>8} | {'uniform':>8} {'window':>6} {'>=7?':>4} | {'evolved':>8}"
        f" {'steps':>6} | {'numpy':>9} {'steps':>5} | {'cKDTree':>9} {'steps':>5} |"
        f" {'fn/numpy':>8} {'fn/cKDTree':>10}",
    ]
    lines.append("-" * len(lines[-1]))
    for n, box, uniform, fn, np_t, kd_t in rows:
        ok = "ok" if uniform.rate is not None and uniform.rate >= TARGET_RATE else "MISS"
        lines.append(
            f"{n:>10,} {box:>8.3f} | {uniform.rate:8.2f} {uniform.steps:>6} {ok:>4} |"
            f" {fn.rate:8.2f} {fn.steps:>6} | {fmt_rate(np_t)} {np_t.steps or '-':>5} |"
            f" {fmt_rate(kd_t)} {kd_t.steps or '-':>5} |"
            f" {fmt_ratio(fn, np_t):>8} {fmt_ratio(fn, kd_t):>10}"
        )
    lines += notes
    lines.append(f"  load average after the table: {load_average()}")
    lines.append(
        f"  cKDTree search: {kd_method} (the faster of query_pairs and sparse_distance_matrix)"
    )
    lines.append(
        f"  target: flocknav >= {TARGET_RATE:g} M agent-steps/s per core for every N >= 201"
        " (judged on 'uniform'); the speed ratios use 'evolved'"
    )

    by_n = {n: u for n, _, u, _, _, _ in rows}
    small, large = by_n.get(5_000), by_n.get(1_000_000)
    if small and large and small.rate and large.rate:
        ratio = small.rate / large.rate
        verdict = "ok" if ratio <= TARGET_SCALING else "MISS"
        lines.append(
            f"Cost per agent-step, N = 1,000,000 vs 5,000 ('uniform'): {ratio:.2f}x"
            f"  (target <= {TARGET_SCALING:g}x)  {verdict}"
        )
    else:
        lines.append("Cost per agent-step, N = 1,000,000 vs 5,000: n/a (needs both sizes)")
    return lines


# --------------------------------------------------------------------------- workload, compile


def workload(trials: int, pairs: int) -> list[str]:
    """Table 1 workload (WVEM, N = 201, L = 7) on 1 and 2 worker threads, paired runs.

    Each pair runs 1 then 2 workers (2 then 1 in odd pairs, so that neither
    always goes first) and gives one speed-up; the verdict is on the median.
    """
    params = flocknav.AlignmentParams.for_model("wvem", agents=201, box=7.0)
    flocknav.run_trials(params, trials=4, seed=0, workers=2)  # warm-up
    seconds: dict[int, list[float]] = {1: [], 2: []}
    cores: dict[int, list[float]] = {1: [], 2: []}  # CPU time / wall time
    speedups: list[float] = []
    k_con: list[np.ndarray] = []
    lines = [
        "",
        f"Table 1 workload: run_trials(wvem, N = 201, L = 7), {trials} trials, seed 0,"
        f" {pairs} paired runs of 1 and 2 workers",
    ]
    for p in range(pairs):
        load = load_average()
        for w in (1, 2) if p % 2 == 0 else (2, 1):
            cpu = time.process_time()
            r = flocknav.run_trials(params, trials=trials, seed=0, workers=w)
            cpu = time.process_time() - cpu
            seconds[w].append(r.seconds)
            cores[w].append(cpu / r.seconds)
            k_con.append(r.k_con)
        speedups.append(seconds[1][-1] / seconds[2][-1])
        lines.append(
            f"  pair {p + 1}: 1 worker {seconds[1][-1]:.2f} s ({cores[1][-1]:.2f} cores busy),"
            f" 2 workers {seconds[2][-1]:.2f} s ({cores[2][-1]:.2f} cores busy):"
            f" {speedups[-1]:.2f}x; load average before {load}"
        )
    same = all(np.array_equal(k_con[0], k, equal_nan=True) for k in k_con)
    speedup = statistics.median(speedups)
    k = k_con[0]
    lines.append(
        f"  mean k_con {np.nanmean(k):.1f} steps, converged {np.isfinite(k).mean():.0%};"
        f" median 1 worker {trials / statistics.median(seconds[1]):.1f} trials/s,"
        f" 2 workers {trials / statistics.median(seconds[2]):.1f} trials/s"
    )
    verdict = "ok" if speedup >= TARGET_SPEEDUP else "MISS"
    lines.append(
        f"  speed-up 2 vs 1 workers: median {speedup:.2f}x (range {min(speedups):.2f}-"
        f"{max(speedups):.2f}; target >= {TARGET_SPEEDUP:g}x)  {verdict}"
    )
    lines.append(f"  identical k_con arrays in every run: {'yes' if same else 'NO'}")
    if min(cores[2]) < 1.7:
        lines.append(
            "  (a 2-worker run kept under 1.7 cores busy: other jobs share the CPUs, and with"
            " sched_autogroup each session gets an equal share; see the load averages)"
        )
    return lines


def compile_times() -> list[str]:
    """First-call time of a fresh interpreter, with a cold and then a warm numba cache."""
    lines = ["", "numba first call (import flocknav + run_trial(N = 20) in a fresh python):"]
    with tempfile.TemporaryDirectory(prefix="flocknav-numba-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for label in ("cold (compiles)", "warm (loads the cache)"):
            done = subprocess.run(
                [sys.executable, "-c", COMPILE_SNIPPET],
                env=env, capture_output=True, text=True, timeout=900, check=False,
            )  # fmt: skip
            if done.returncode == 0:
                value = f"{float(done.stdout.strip().splitlines()[-1]):.2f} s"
            else:
                value = f"failed: {done.stderr.strip().splitlines()[-1:]}"
            lines.append(f"  {label:<24} {value}")
    return lines


# --------------------------------------------------------------------------- main


def parse_sizes(text: str) -> list[int]:
    """'201,501,1e6' -> [201, 501, 1000000]."""
    sizes = [int(float(s.replace("_", ""))) for s in text.split(",") if s.strip()]
    if not sizes or min(sizes) < 2:
        raise argparse.ArgumentTypeError("sizes must be integers >= 2, comma separated")
    return sizes


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick",
        action="store_true",
        help="N up to 5,000 only, fewer repeats, 40 trials and 3 pairs for the workload",
    )
    parser.add_argument(
        "--sizes",
        type=parse_sizes,
        default=None,
        help="comma-separated N, e.g. 201,501 (default: 201,501,5000,50000,1000000)",
    )
    parser.add_argument(
        "--repeats", type=int, default=None, help="best of this many (default 3, quick 2)"
    )
    parser.add_argument(
        "--trials", type=int, default=None, help="workload trials (default 400, quick 40)"
    )
    parser.add_argument(
        "--pairs",
        type=int,
        default=None,
        help="workload: paired runs of 1 and 2 workers (default 5, quick 3)",
    )
    parser.add_argument(
        "--workload-only",
        action="store_true",
        help="only the Table 1 workload (no size table, no compile times)",
    )
    args = parser.parse_args(argv)
    for name in ("repeats", "trials", "pairs"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            parser.error(f"--{name}: got {getattr(args, name)}, must be an integer >= 1")

    sizes = args.sizes or [n for n in DEFAULT_SIZES if not args.quick or n <= QUICK_MAX_N]
    repeats = args.repeats or (2 if args.quick else 3)
    trials = args.trials or (40 if args.quick else 400)
    pairs = args.pairs or (3 if args.quick else 5)
    target_s = 0.5 if args.quick else 1.0

    begin = time.perf_counter()
    print(header())
    if not args.workload_only:
        print("\nWarming up (loading or compiling the kernel) ...", flush=True)
        t = time.perf_counter()
        kernel_run(paper_flock(201), 1)
        print(f"  first kernel call: {time.perf_counter() - t:.2f} s")

        kd_method, kd_times = pick_kdtree_method(paper_flock(5_000))
        print("  cKDTree one step at N = 5,000: " + ", ".join(
            f"{m} {s * 1e3:.1f} ms" for m, s in kd_times.items()))  # fmt: skip
        print()
        print("\n".join(agreement(201, kd_method)))
        print("\nMeasuring ...")
        print("\n".join(size_table(sizes, repeats, target_s, kd_method)))
    print("\n".join(workload(trials, pairs)), flush=True)
    if not args.workload_only:
        print("\n".join(compile_times()))
    print(f"\nTotal benchmark time {time.perf_counter() - begin:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
