"""Where the time of alignment trials on worker threads goes (Table 1 on 2 workers).

On the Table 1 set-up (WVEM, N = 201, L = 7, seed 0) it prints:

* **per-trial overhead**: the wall time per trial of 1-step trials
  (``RunParams(threshold=None, max_steps=1)``) on one worker, through
  ``run_trials`` (the batch: what every trial shares prepared once, the order
  parameters of many trials at once at the end) and through ``run_trial`` for
  each trial (every trial alone, as before the batch), next to the engine's
  one-step call alone with its arguments ready. The difference from the
  engine's call is the Python work per trial, which holds the GIL. Medians of
  ``--repeats`` alternating runs.
* **threads** (Linux): full Table 1 trials on 1 and 2 workers, with each
  worker thread's ``/proc/self/task/<tid>/schedstat`` read after every
  trial: per trial, its CPU time, the time it was runnable but waiting for a
  core (other jobs on the machine) and the rest of its wall time, when it
  was blocked (on the GIL or a lock); then the calling thread's CPU time
  while the workers run (it should be ~0: it only waits) and the time of the
  result assembly after them (serial). Blocked time is what the GIL costs;
  waiting for a core is the machine's load, not the library's.
* **threads or processes**: in each of ``--rounds`` rounds, the trials on 1
  worker, on 2 worker threads (``run_trials``) and split over 2 processes of
  one worker started together: the speed-up that threads reach next to the
  one that two independent processes reach at the same moment (the
  machine's, with no GIL);
* **pairs**: the speed-up of 2 workers over 1 (``bench_alignment.workload``:
  ``--pairs`` paired runs of ``--trials`` trials, the median), unless
  ``--pairs 0``.

``python benchmarks/bench_workers.py`` (~2-3 min on 2 quiet cores).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

import flocknav  # noqa: E402
from flocknav import simulate  # noqa: E402

PARAMS = flocknav.AlignmentParams.for_model("wvem", agents=201, box=7.0)
ONE_STEP = flocknav.RunParams(threshold=None, max_steps=1)


def load() -> str:
    return ", ".join(f"{v:.2f}" for v in os.getloadavg()) if hasattr(os, "getloadavg") else "?"


def overhead(trials: int, repeats: int) -> list[str]:
    """Microseconds per 1-step trial: the batch, each trial alone, the engine call alone."""
    batch = simulate._PaperTrials(PARAMS, ONE_STEP, 0)
    x, y, theta, _ = batch(0)
    rng = np.random.default_rng(0)

    def engine_alone() -> None:
        for _ in range(trials):
            batch.engine.run(x.copy(), y.copy(), theta.copy(), batch.alpha, batch.demanded, rng)

    def alone() -> None:
        simulate.map_trials(
            lambda i: flocknav.run_trial(PARAMS, ONE_STEP, seed=0, trial=i), trials, 1
        )

    ways = {
        "run_trials (the batch)": lambda: flocknav.run_trials(PARAMS, ONE_STEP, trials=trials,
                                                              workers=1),
        "run_trial for each trial": alone,
        "engine call alone": engine_alone,
    }  # fmt: skip
    times: dict[str, list[float]] = {name: [] for name in ways}
    for _ in range(repeats):  # alternating, so that a burst of load hits all alike
        for name, way in ways.items():
            t = time.perf_counter()
            way()
            times[name].append((time.perf_counter() - t) / trials * 1e6)
    engine = statistics.median(times["engine call alone"])
    lines = [
        "",
        f"Per-trial overhead: 1-step trials of N = 201 on 1 worker, {trials} trials, median of"
        f" {repeats} (load average now {load()})",
    ]
    for name, values in times.items():
        med = statistics.median(values)
        extra = "" if name == "engine call alone" else f", {med - engine:6.1f} us above the engine"
        lines.append(f"  {name:<26} {med:7.1f} us per trial{extra}")
    return lines


def schedstat() -> tuple[int, int, int]:
    """This thread's CPU time, time waiting for a core (ns), and the wall clock (ns)."""
    with open(f"/proc/self/task/{threading.get_native_id()}/schedstat", encoding="ascii") as f:
        cpu, waited, _ = f.read().split()
    return int(cpu), int(waited), time.perf_counter_ns()


def threads(trials: int) -> list[str]:
    """Per-trial CPU, waiting and blocked time of the worker threads on 1 and 2 workers."""
    if not Path(f"/proc/self/task/{threading.get_native_id()}/schedstat").exists():
        return ["", "Threads: no /proc/self/task/<tid>/schedstat here (Linux only); skipped"]
    run = flocknav.RunParams()
    lines = [
        "",
        f"Threads: Table 1 trials (N = 201, full runs), {trials} trials, per trial"
        " (workers summed)",
        f"  {'workers':>7} {'wall s':>7} {'CPU us':>8} {'waiting us':>10} {'blocked us':>10}"
        f" {'caller CPU us':>13} {'assembly us':>11}  load average",
    ]
    simulate.map_trials(simulate._PaperTrials(PARAMS, run, 0), 4, 2)  # warm-up
    rows: dict[int, list[dict[str, float]]] = {1: [], 2: []}  # us per trial
    for workers in (1, 2, 1, 2):
        batch = simulate._PaperTrials(PARAMS, run, 0)
        first: dict[int, tuple[int, int, int]] = {}
        last: dict[int, tuple[int, int, int]] = {}

        def one(i: int, batch: Any = batch, first: Any = first, last: Any = last) -> Any:
            tid = threading.get_native_id()
            if tid not in first:
                first[tid] = schedstat()
            out = batch(i)
            last[tid] = schedstat()
            return out

        caller = schedstat()
        t = time.perf_counter()
        raw = simulate.map_trials(one, trials, workers)
        wall = time.perf_counter() - t
        caller_cpu = schedstat()[0] - caller[0]
        t = time.perf_counter()
        batch.results(raw)
        assembly = time.perf_counter() - t
        cpu = waited = blocked = 0
        for tid, (c0, w0, t0) in first.items():
            c1, w1, t1 = last[tid]
            cpu += c1 - c0
            waited += w1 - w0
            blocked += (t1 - t0) - (c1 - c0) - (w1 - w0)
        if workers == 1:  # (the calling thread is the worker)
            caller_cpu -= cpu
        per = 1e3 * trials
        row = {"cpu": cpu, "blocked": blocked, "caller": caller_cpu}
        rows[workers].append({k: v / per for k, v in row.items()})
        rows[workers][-1]["assembly"] = assembly / trials * 1e6
        lines.append(
            f"  {workers:>7} {wall:7.2f} {cpu / per:8.0f} {waited / per:10.0f}"
            f" {blocked / per:10.1f} {caller_cpu / per:13.1f} {assembly / trials * 1e6:11.1f}"
            f"  {load()}"
        )
    one, two = rows[1], rows[2]
    estimate = statistics.median(
        (a["cpu"] + a["assembly"]) / ((b["cpu"] + b["blocked"] + b["caller"]) / 2 + b["assembly"])
        for a, b in zip(one, two, strict=True)
    )
    lines.append(
        "  (waiting: runnable, but the cores were busy; blocked: asleep, on the GIL or a lock;"
        " the first trial of each worker is not counted)"
    )
    lines.append(
        f"  speed-up if the 2 cores were free (no waiting): {estimate:.2f}x ="
        " (CPU + assembly) of 1 worker / ((CPU + blocked + caller CPU) / 2 + assembly) of 2"
    )
    return lines


CHILD = """
import sys, time
import flocknav
from flocknav import simulate
params = flocknav.AlignmentParams.for_model("wvem", agents=201, box=7.0)
lo, hi = int(sys.argv[1]), int(sys.argv[2])
batch = simulate._PaperTrials(params, flocknav.RunParams(), 0)
batch(0)
print("ready", flush=True)
sys.stdin.readline()
t0 = time.perf_counter()
batch.results([batch(i) for i in range(lo, hi)])
print(t0, time.perf_counter(), flush=True)
"""


def two_processes(trials: int) -> float:
    """Wall time of the trials split over two processes of one worker, started together.

    Each process loads the kernel, then waits; both get the go at once, and
    the wall time runs from the first start to the last end (the monotonic
    clock is the same for every process).
    """
    import subprocess

    half = trials // 2
    children = [
        subprocess.Popen(
            [sys.executable, "-c", CHILD, str(lo), str(hi)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        for lo, hi in ((0, half), (half, trials))
    ]
    for child in children:
        assert child.stdout is not None and child.stdout.readline().strip() == "ready"
    for child in children:
        assert child.stdin is not None
        child.stdin.write("go\n")
        child.stdin.flush()
    spans = []
    for child in children:
        out, _ = child.communicate(timeout=600)
        spans.append(tuple(map(float, out.split())))
    return max(end for _, end in spans) - min(start for start, _ in spans)


def threads_or_processes(trials: int, rounds: int) -> list[str]:
    """The speed-up of 2 threads and of 2 processes over 1 worker, in the same rounds."""
    params, lines = PARAMS, [""]
    lines.append(
        f"Threads or processes: {trials} Table 1 trials on 1 worker, on 2 worker threads"
        f" (run_trials) and on 2 processes of 1 worker each, {rounds} rounds"
    )
    ratios: dict[str, list[float]] = {"threads": [], "processes": []}
    for r in range(rounds):
        before = load()
        one = flocknav.run_trials(params, trials=trials, workers=1).seconds
        threads_s = flocknav.run_trials(params, trials=trials, workers=2).seconds
        processes_s = two_processes(trials)
        ratios["threads"].append(one / threads_s)
        ratios["processes"].append(one / processes_s)
        lines.append(
            f"  round {r + 1}: 1 worker {one:.2f} s, 2 threads {threads_s:.2f} s"
            f" ({one / threads_s:.2f}x), 2 processes {processes_s:.2f} s"
            f" ({one / processes_s:.2f}x); load average before {before}"
        )
    lines.append(
        f"  median: 2 threads {statistics.median(ratios['threads']):.2f}x,"
        f" 2 processes {statistics.median(ratios['processes']):.2f}x"
    )
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=400, help="Table 1 trials (default 400)")
    parser.add_argument(
        "--pairs", type=int, default=5, help="paired 1/2-worker runs (default 5; 0: none)"
    )
    parser.add_argument(
        "--repeats", type=int, default=7, help="overhead: median of this many (default 7)"
    )
    parser.add_argument(
        "--rounds",
        type=int,
        default=3,
        help="rounds of 1 worker, 2 threads, 2 processes (default 3; 0: none)",
    )
    args = parser.parse_args(argv)
    for name, least in (("trials", 2), ("pairs", 0), ("repeats", 1), ("rounds", 0)):
        if getattr(args, name) < least:
            parser.error(f"--{name}: got {getattr(args, name)}, must be an integer >= {least}")
    print(f"Trials on worker threads: {os.cpu_count()} cores, load average {load()}, "
          f"flocknav {flocknav.__version__}, python {sys.version.split()[0]}")  # fmt: skip
    flocknav.run_trials(PARAMS, ONE_STEP, trials=2, workers=2)  # loads the kernel
    print("\n".join(overhead(2000, args.repeats)), flush=True)
    print("\n".join(threads(args.trials)), flush=True)
    if args.rounds:
        print("\n".join(threads_or_processes(args.trials, args.rounds)), flush=True)
    if args.pairs:
        sys.path.insert(0, str(Path(__file__).parent))
        from bench_alignment import workload

        print("\n".join(workload(args.trials, args.pairs)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
