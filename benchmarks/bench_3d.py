"""Benchmark the 3D engine against the 2D engine in the same run (one core).

The 3D engine (``kernels.space3d.run3``) is one loop, as the 2D one: alignment is its
``VICSEK`` configuration, flights its ``FLOCKING`` one.

* alignment: ``run_trial`` of WVEM for exactly the steps asked (no stop), in
  the periodic cube at rho3 = 3.0766 (3D) and in the square at rho = 4.102
  (2D): the same expected neighbour count, 12.9;
* flights: ``run_flight`` with the paper's ``FlockingParams`` in the periodic
  cube (3D) and box (2D), eta = 0.1, for exactly the steps asked.

Each row is the median of ``--repeats`` timed runs (after one warm-up run
that compiles), in million agent-steps per second: by the wall clock (2D, 3D,
their ratio) and by the CPU time of the thread that ran it (3D cpu: the
rate per core however busy the machine is; on a shared machine the wall-clock
rate falls with the load, the CPU rate much less). The issue's targets (3D
alignment >= 4 M, 3D flights >= 3 M per core) are judged on both. The load
average is printed before and after. ``python benchmarks/bench_3d.py`` (1-2 min
on 2 cores; ``--quick``: under a minute).
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import argparse
import statistics
import time
from collections.abc import Callable
from typing import Any

TARGETS = {"alignment": 4.0, "flight": 3.0}  # M agent-steps/s per core, 3D (issue 10)


def _align(n: int, dim: int, steps: int) -> Callable[[int], Any]:
    from flocknav import AlignmentParams, RunParams, run_trial
    from flocknav.params import box_for_density

    params = AlignmentParams.for_model("wvem", agents=n, box=box_for_density(n, dim=dim),
                                       dim=dim, noise=0.1)  # fmt: skip
    run = RunParams(threshold=None, max_steps=steps)
    return lambda seed: run_trial(params, run, seed=seed)


def _flight(n: int, dim: int, steps: int) -> Callable[[int], Any]:
    from dataclasses import replace

    from flocknav.navigation import FlockingParams, avoidance_scenario, run_flight
    from flocknav.params import box_for_density
    from flocknav.scenarios import ConstantHeading

    box = box_for_density(n, dim=dim)
    params = FlockingParams(agents=n, boundary="periodic", box=box, dim=dim)
    middle = box / 2
    start = (middle, middle, middle)[:dim]
    region = (0.0,) * dim + (box * (1 - 1e-9),) * dim
    scenario = replace(avoidance_scenario(dim=dim), path=ConstantHeading(0.0), obstacles=(),
                       informed_start=start, start_region=region, max_steps=steps,
                       laps=0)  # fmt: skip
    return lambda seed: run_flight(params, scenario, seed=seed)


def _rate(make: Callable[[int, int, int], Callable[[int], Any]], n: int, dim: int, steps: int,
          repeats: int) -> tuple[float, float]:  # fmt: skip
    """The wall-clock and CPU-time rates (M agent-steps/s), medians of ``repeats`` runs."""
    run = make(n, dim, steps)
    run(0)  # compile and warm up
    wall = []
    cpu = []
    for k in range(repeats):
        begin, begin_cpu = time.perf_counter(), time.thread_time()
        run(k + 1)
        wall.append(time.perf_counter() - begin)
        cpu.append(time.thread_time() - begin_cpu)
    return n * steps / statistics.median(wall) / 1e6, n * steps / statistics.median(cpu) / 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer sizes and repeats")
    parser.add_argument("--repeats", type=int, default=None, help="timed runs a row")
    args = parser.parse_args()
    repeats = args.repeats or (3 if args.quick else 5)
    rows = [("alignment", _align, 5_000, 200), ("flight", _flight, 5_000, 200)]
    if not args.quick:
        rows.insert(1, ("alignment", _align, 100_000, 20))
        rows.append(("flight", _flight, 100_000, 20))
    print(f"load average {os.getloadavg()[0]:.2f} (2 cores: above ~1 other work competes)")
    print(f"{'what':10s} {'N':>8s} {'2D':>7s} {'3D':>7s} {'3D/2D':>6s} {'3D cpu':>7s}  target (3D)")
    for what, make, n, steps in rows:
        two, _ = _rate(make, n, 2, steps, repeats)
        three, three_cpu = _rate(make, n, 3, steps, repeats)
        target = TARGETS[what]
        verdict = "met" if min(three, three_cpu) >= target else (
            "met per CPU second" if three_cpu >= target else "MISSED")  # fmt: skip
        print(f"{what:10s} {n:8d} {two:7.2f} {three:7.2f} {three / two:6.2f} {three_cpu:7.2f}  "
              f">= {target:g} M: {verdict}")  # fmt: skip
    print(f"(M agent-steps/s per core, median of {repeats}; 2D, 3D: wall clock, 3D cpu: the "
          f"thread's CPU time; load average {os.getloadavg()[0]:.2f})")  # fmt: skip


if __name__ == "__main__":
    main()
