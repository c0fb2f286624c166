"""Benchmark the flight engine against the version before its rewrite (A/B, one run).

Two versions of flocknav are timed side by side, each in a worker process of
its own python: "current" (this checkout, by default the python running this
script) and "baseline" (commit 223bae0, before the engine rewrite, installed
in a separate venv; built on first use). Each measurement runs on one version
at a time, alternating current, baseline, current, baseline ... over the
repeats, and the tables give medians.

* flights: ``run_flight`` with the paper's ``FlockingParams()`` in a periodic
  box at density rho = 4.102 (L = sqrt(N / rho)), noise 0.1, one informed drone
  flying heading 0 from the box's centre, the others uniform in the box;
* alignment: ``run_trial`` of ``AlignmentParams.for_model("wvem", agents=N,
  box=L)`` run for exactly the steps asked (patience > max_steps);

both at N = 201, 5,000, 50,000 and 1,000,000 in million agent-steps per second
per core; then the Table 1 workload on 1 and 2 worker threads, and checks that
the two versions agree (Table 1 k_con bit for bit, the flights' followers
statistically).

Run ``python benchmarks/bench_engine.py`` (full, ~5-15 min on 2 cores) or
``--quick`` (N <= 50,000, shorter timings, ~1 min once the baseline is built).
"""

from __future__ import annotations

import os

# One thread everywhere (rates are per core); the worker processes inherit it.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import contextlib  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import queue  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Iterator  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
BASELINE_REF = "223bae0"  # main before the engine rewrite
BASELINE_DIR = "/tmp/flocknav-baseline"
PINNED = ("numpy", "numba", "llvmlite")  # the baseline venv gets the current versions

DENSITY = 4.102
FLIGHT_HEADING = 0.0  # the informed drone's constant heading
DEFAULT_SIZES = (201, 5_000, 50_000, 1_000_000)
QUICK_MAX_N = 50_000
WINDOW = 200  # at most this many steps per call, from a fresh uniform start
MAX_CALLS = 400  # fresh starts (trials 0, 1, ...) per timing at small N
PROBE_AGENT_STEPS = 200_000  # size of the first (calibration, warm-up) call at each N
GROWTH = 3.0  # per-agent-step cost may grow this much from one size to the next
MIN_STEPS = 3  # steps per call at least (the baseline may get fewer: see base_cap_s)

TARGET_FLIGHT_RATE = 6.0  # M agent-steps/s per core, N >= TARGET_FROM_N
TARGET_FLIGHT_RATIO = 8.0  # current / baseline, N >= TARGET_FROM_N
TARGET_FROM_N = 5_000
TARGET_ALIGN_RATIO = 0.95  # alignment no slower than the baseline (noise allowed)
TARGET_COST_RATIO = 2.0  # flight cost / alignment cost per agent-step
TARGET_SPEEDUP = 1.85  # Table 1 workload, 2 workers vs 1

# The compiled kernels timed: the one engine, or the baseline's two kernels.
ENGINE = ("flocknav.kernels.engine", "run")
FLIGHT_KERNEL = ("flocknav.kernels.flocking", "run_flocking")
ALIGNMENT_KERNEL = ("flocknav.kernels.alignment", "run_alignment")

CURRENT, BASELINE = "current", "baseline"
VERSIONS = (CURRENT, BASELINE)


# =========================================================================== worker
# Runs inside each version's python (``--worker``): reads one JSON request per
# line on stdin, answers one JSON line on stdout. Everything here imports
# flocknav lazily, so that the same file serves both versions.


class KernelClock:
    """Time every call of a compiled kernel made from Python while active.

    The kernel (``flocknav.kernels.engine.run``, or in the baseline
    ``flocknav.kernels.flocking.run_flocking``) is replaced by
    a timing wrapper in every flocknav module that holds it, and put back on
    exit. ``calls`` stays 0 if the version calls no kernel of that name; the
    caller then falls back to the wall time of the whole call.
    """

    def __init__(self, *kernels: tuple[str, str]) -> None:
        """``kernels``: (module, name) candidates; the first one the version has is timed."""
        import importlib

        self.seconds = 0.0
        self.calls = 0
        self._patched: list[Any] = []
        real = None
        for module, name in kernels:
            try:
                real = getattr(importlib.import_module(module), name, None)
            except ImportError:
                continue
            if real is not None:
                break
        if real is None:
            return
        self._name = name
        self._real = real

        def timed(*args: Any, **kwargs: Any) -> Any:
            t = time.perf_counter()
            try:
                return real(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - t
                self.calls += 1

        self._timed = timed

    def __enter__(self) -> KernelClock:
        if not hasattr(self, "_real"):
            return self
        for mod in list(sys.modules.values()):
            if getattr(mod, "__name__", "").startswith("flocknav") and (
                getattr(mod, self._name, None) is self._real
            ):
                setattr(mod, self._name, self._timed)
                self._patched.append(mod)
        return self

    def __exit__(self, *exc: object) -> None:
        for mod in self._patched:
            setattr(mod, self._name, self._real)
        self._patched.clear()


@contextlib.contextmanager
def no_follower_count() -> Iterator[None]:
    """Skip run_flight's end-of-flight follower count in timed runs.

    ``navigation._component`` builds the neighbour graph of the final state and
    labels it with a pure-Python search (~10 s at N = 1e6): not the engine, and
    the same in both versions. The agreement checks keep it.
    """
    import numpy as np

    import flocknav.navigation as nav

    real = getattr(nav, "_component", None)
    if real is None:
        yield
        return

    def none(positions: Any, radius: Any, box: Any, roots: Any) -> Any:
        out = np.zeros(len(positions), dtype=bool)
        out[roots] = True
        return out

    nav._component = none
    try:
        yield
    finally:
        nav._component = real


def box_side(n: int) -> float:
    return math.sqrt(n / DENSITY)


def flight_setup(n: int, steps: int, radio: dict[str, Any] | None = None) -> tuple[Any, Any]:
    """FlockingParams() in the periodic box at rho = 4.102 and a constant-heading scenario.

    ``radio``: FlockingParams overrides (the radio conditions of the radio row).
    """
    import numpy as np

    from flocknav.navigation import FlockingParams, Scenario
    from flocknav.scenarios import ConstantHeading

    box = box_side(n)
    edge = float(np.nextafter(box, 0.0))  # uniform(0, edge) stays < box even rounded up
    params = FlockingParams(agents=n, boundary="periodic", box=box, **(radio or {}))
    scenario = Scenario(
        path=ConstantHeading(FLIGHT_HEADING), laps=0, max_steps=steps,
        start_region=(0.0, 0.0, edge, edge), informed_start=(0.5 * box, 0.5 * box),
    )  # fmt: skip
    return params, scenario


def alignment_params(n: int) -> Any:
    import flocknav

    return flocknav.AlignmentParams.for_model("wvem", agents=n, box=box_side(n))


def table1_params() -> Any:
    import flocknav

    return flocknav.AlignmentParams.for_model("wvem", agents=201, box=7.0)


def _digest(*arrays: Any) -> str:
    h = hashlib.sha1()
    for a in arrays:
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def op_info() -> dict[str, Any]:
    import numba
    import numpy as np

    import flocknav

    hooks = {}
    for module, name in (ENGINE, FLIGHT_KERNEL, ALIGNMENT_KERNEL):
        try:
            hooks[f"{module}.{name}"] = hasattr(__import__(module, fromlist=[name]), name)
        except Exception as e:  # a broken kernel module
            hooks[f"{module}.{name}"] = f"{type(e).__name__}: {e}"
    return {
        "python": platform.python_version(),
        "executable": sys.executable,
        "numpy": np.__version__,
        "numba": numba.__version__,
        "numba_threads": int(numba.config.NUMBA_NUM_THREADS),
        "flocknav": flocknav.__version__,
        "file": flocknav.__file__,
        "hooks": hooks,
    }


def op_warm() -> dict[str, Any]:
    """Load or compile both kernels (tiny runs)."""
    import flocknav
    from flocknav.navigation import run_flight

    t = time.perf_counter()
    params, scenario = flight_setup(60, 3)
    run_flight(params, scenario)
    flocknav.run_trial(alignment_params(60), flocknav.RunParams(patience=10, max_steps=3))
    return {"seconds": time.perf_counter() - t}


def op_flight(
    n: int, steps: int, calls: int, seed: int = 0, radio: dict[str, Any] | None = None
) -> dict[str, Any]:
    """``calls`` flights of ``steps`` steps (trials 0 .. calls-1); kernel and wall time."""
    from flocknav.navigation import run_flight

    params, scenario = flight_setup(n, steps, radio)
    clock = KernelClock(ENGINE, FLIGHT_KERNEL)
    wall = 0.0
    digests = []
    done = set()
    with clock, no_follower_count():
        for trial in range(calls):
            t = time.perf_counter()
            r = run_flight(params, scenario, seed=seed, trial=trial)
            wall += time.perf_counter() - t
            digests.append(_digest(r.positions, r.headings))
            done.add(int(r.steps))
    return _timing(clock, wall, digests, done)


def op_align(n: int, steps: int, calls: int, seed: int = 0) -> dict[str, Any]:
    """``calls`` alignment trials of exactly ``steps`` updates; kernel and wall time."""
    import flocknav

    params = alignment_params(n)
    # Patience beyond max_steps: the stopping rule can never fire.
    run = flocknav.RunParams(threshold=1.0 - 1e-12, patience=steps + 2, max_steps=steps)
    clock = KernelClock(ENGINE, ALIGNMENT_KERNEL)
    wall = 0.0
    digests = []
    done = set()
    with clock:
        for trial in range(calls):
            t = time.perf_counter()
            r = flocknav.run_trial(params, run, seed=seed, trial=trial)
            wall += time.perf_counter() - t
            digests.append(_digest(r.final.positions, r.final.headings))
            done.add(int(r.steps))
    return _timing(clock, wall, digests, done)


def _timing(clock: Any, wall: float, digests: list[str], done: set[int]) -> dict[str, Any]:
    """What a worker reports of its calls: kernel and wall time, digests, steps run."""
    return {
        "kernel_s": clock.seconds,
        "kernel_calls": clock.calls,
        "wall_s": wall,
        "digest": _digest_list(digests),
        "steps_done": sorted(done),
    }


def _digest_list(digests: list[str]) -> str:
    return hashlib.sha1("".join(digests).encode()).hexdigest()[:16]


def op_workload(trials: int, workers: int, seed: int = 0) -> dict[str, Any]:
    """The Table 1 workload: run_trials(wvem, N = 201, L = 7) on ``workers`` threads."""
    import flocknav

    cpu = time.process_time()
    r = flocknav.run_trials(table1_params(), trials=trials, seed=seed, workers=workers)
    cpu = time.process_time() - cpu
    k_con = [None if k is None else int(k) for k in (x.k_con for x in r.results)]
    digests = [_digest(x.final.positions, x.final.headings) for x in r.results]
    return {"seconds": r.seconds, "cpu_s": cpu, "k_con": k_con, "digests": digests}


def followers_setup(name: str, steps: int) -> tuple[Any, Any]:
    from flocknav.navigation import FlockingParams, avoidance_scenario, navigation_scenario

    if name == "lap":
        return FlockingParams(), navigation_scenario()
    if name == "wall":
        return FlockingParams(), avoidance_scenario()
    return flight_setup(201, steps)


def op_followers(name: str, trials: int, steps: int, seed: int = 0) -> dict[str, Any]:
    """``trials`` flights of a set-up: followers, steps and final-state digests per flight."""
    from flocknav.navigation import run_flights

    params, scenario = followers_setup(name, steps)
    f = run_flights(params, scenario, trials=trials, seed=seed, workers=1)
    return {
        "agents": params.agents,
        "max_steps": scenario.max_steps,
        "followers": [r.followers for r in f.results],
        "steps": [r.steps for r in f.results],
        "digests": [_digest(r.positions, r.headings) for r in f.results],
        "seconds": f.seconds,
    }


OPS: dict[str, Callable[..., dict[str, Any]]] = {
    "info": op_info,
    "warm": op_warm,
    "flight": op_flight,
    "align": op_align,
    "workload": op_workload,
    "followers": op_followers,
}


def worker_main() -> int:
    """Serve requests until stdin closes; library output goes to stderr."""
    out = sys.stdout
    sys.stdout = sys.stderr
    for line in sys.stdin:
        if not line.strip():
            continue
        req = json.loads(line)
        try:
            res = OPS[req["op"]](**req.get("args", {}))
        except MemoryError:
            res = {"error": "MemoryError: not enough memory"}
        except Exception as e:
            text = " ".join(f"{type(e).__name__}: {e}".split())
            res = {"error": text[:400]}
        out.write(json.dumps(res) + "\n")
        out.flush()
    return 0


# =========================================================================== driver side


class Worker:
    """One version's worker process; requests are answered in order, with a timeout.

    A worker that dies or overruns is killed and restarted (and warmed up) on
    the next request, so one bad size does not end the benchmark.
    """

    def __init__(self, label: str, python: str, log_dir: str) -> None:
        self.label = label
        self.python = python
        self.log = os.path.join(log_dir, f"{label}.log")
        self.proc: subprocess.Popen[str] | None = None
        self.lines: queue.Queue[str | None] = queue.Queue()
        self.starts = 0

    def start(self) -> None:
        self.lines = queue.Queue()
        log = open(self.log, "a", encoding="utf-8")  # noqa: SIM115 (kept by the process)
        # -I: isolated, so the worker imports the flocknav its own venv installs
        # (not this checkout's src through the script's folder or PYTHONPATH).
        self.proc = subprocess.Popen(
            [self.python, "-I", str(Path(__file__).resolve()), "--worker"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log,
            text=True, bufsize=1, cwd=tempfile.gettempdir(),
        )  # fmt: skip
        log.close()
        self.starts += 1
        stdout = self.proc.stdout
        assert stdout is not None

        def pump() -> None:
            for line in stdout:
                self.lines.put(line)
            self.lines.put(None)

        threading.Thread(target=pump, daemon=True).start()

    def stop(self) -> None:
        if self.proc is None:
            return
        with contextlib.suppress(OSError):
            assert self.proc.stdin is not None
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.proc = None

    def log_tail(self) -> str:
        try:
            with open(self.log, encoding="utf-8", errors="replace") as f:
                lines = [s.strip() for s in f.read().splitlines() if s.strip()]
        except OSError:
            return ""
        return lines[-1][:300] if lines else ""

    def request(self, op: str, timeout: float = 600.0, **args: Any) -> dict[str, Any]:
        """Send one request; a dict with ``error`` when it failed, overran or the worker died."""
        if self.proc is None:
            self.start()
            if op not in ("info", "warm"):
                self.request("warm", timeout=600.0)
        assert self.proc is not None and self.proc.stdin is not None
        try:
            self.proc.stdin.write(json.dumps({"op": op, "args": args}) + "\n")
            self.proc.stdin.flush()
        except OSError:
            pass
        try:
            line = self.lines.get(timeout=timeout)
        except queue.Empty:
            self.proc.kill()
            self.proc.wait()
            self.proc = None
            return {"error": f"took over {timeout:g} s (stopped)", "timeout": True}
        if line is None:
            rc = self.proc.wait()
            self.proc = None
            why = "killed (out of memory?)" if rc in (-9, 137) else f"exit status {rc}"
            return {"error": f"worker died, {why}: {self.log_tail()}"}
        res: dict[str, Any] = json.loads(line)
        return res


@dataclass
class Config:
    sizes: list[int]
    repeats: int
    target_s: float  # aim of one current-version timing
    base_cap_s: float  # longest one baseline timing
    limit_s: float  # longest any one timing; a size needing more is skipped
    trials: int  # Table 1 workload
    pairs: int  # paired (1 worker, 2 workers) runs
    check_trials: int  # flights per followers set-up, Table 1 trials in the check
    box_steps: int  # steps of the periodic-box followers check
    quick: bool


@dataclass
class Side:
    """One version's timings at one size: ``calls`` calls of ``steps`` steps per repeat.

    Each repeat also times the same calls with 0 steps (the kernel's per-call
    set-up and the step-0 measurements); the rate is per step with that
    subtracted, N * steps * calls / (time - set-up).
    """

    n: int
    steps: int = 0
    calls: int = 0
    timed: dict[int, float] = field(default_factory=dict)  # repeat -> kernel seconds
    walls: dict[int, float] = field(default_factory=dict)  # repeat -> whole-call seconds
    setups: list[float] = field(default_factory=list)  # seconds of the 0-step calls
    digests: set[str] = field(default_factory=set)
    note: str = ""
    whole_call: bool = False  # timed whole calls (no kernel hook was called)

    @property
    def setup(self) -> float:
        return statistics.median(self.setups) if self.setups else 0.0

    def rate_at(self, repeat: int) -> float | None:
        t = self.timed.get(repeat)
        if t is None or t - self.setup <= 0.0:
            return None
        return self.n * self.steps * self.calls / (t - self.setup) / 1e6

    @property
    def rates(self) -> list[float]:
        return [r for r in map(self.rate_at, sorted(self.timed)) if r is not None]

    @property
    def rate(self) -> float | None:
        return statistics.median(self.rates) if self.rates else None

    @property
    def setup_share(self) -> float | None:
        """Median share of the timed calls that is set-up (the 0-step calls)."""
        if not self.timed or not self.setups:
            return None
        return self.setup / statistics.median(self.timed.values())

    @property
    def overhead(self) -> float | None:
        """Median time outside the kernel (Python set-up), relative to kernel time."""
        shares = [self.walls[r] / t - 1.0 for r, t in self.timed.items() if r in self.walls]
        return statistics.median(shares) if shares and not self.whole_call else None


@dataclass
class Row:
    n: int
    sides: dict[str, Side]

    @property
    def ratios(self) -> list[float]:
        a, b = self.sides[CURRENT], self.sides[BASELINE]
        out = []
        for r in sorted(a.timed):
            x, y = a.rate_at(r), b.rate_at(r)
            if x is not None and y is not None:
                out.append(x / y)
        return out

    @property
    def ratio(self) -> float | None:
        return statistics.median(self.ratios) if self.ratios else None

    @property
    def same(self) -> str:
        a, b = self.sides[CURRENT], self.sides[BASELINE]
        if (a.steps, a.calls) != (b.steps, b.calls) or not a.digests or not b.digests:
            return "-"
        return "yes" if a.digests == b.digests else "no"


def load_average() -> str:
    if not hasattr(os, "getloadavg"):
        return "?"
    return ", ".join(f"{v:.2f}" for v in os.getloadavg())


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def git(*args: str, cwd: Path | str = REPO) -> str:
    """A read-only git query (no optional locks); '' when git fails."""
    done = subprocess.run(
        ["git", "--no-optional-locks", "-C", str(cwd), *args],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    return done.stdout.strip() if done.returncode == 0 else ""


def tree_state(path: Path | str) -> str:
    """'<commit>' plus the uncommitted changes under src/ (tracked files)."""
    head = git("rev-parse", "--short", "HEAD", cwd=path) or "?"
    changed = git("status", "--porcelain", "--untracked-files=no", "--", "src", cwd=path)
    files = [line[3:].rsplit("/", 1)[-1] for line in changed.splitlines() if line.strip()]
    return head + (f" + uncommitted changes ({', '.join(files)})" if files else " (clean)")


# --------------------------------------------------------------------------- the baseline


def run_step(what: str, cmd: list[str], cwd: str | None = None) -> None:
    print(f"  {what}: {' '.join(cmd)}", flush=True)
    done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        tail = (done.stderr or done.stdout).strip().splitlines()[-5:]
        raise SystemExit(f"building the baseline failed at '{what}':\n    " + "\n    ".join(tail))


def pinned_versions(python: str) -> list[str]:
    """``name==version`` of PINNED in ``python``'s environment (so both venvs match)."""
    code = (
        "import importlib.metadata as m\n"
        f"for p in {PINNED!r}:\n"
        "    try: print(p + '==' + m.version(p))\n"
        "    except m.PackageNotFoundError: pass\n"
    )
    done = subprocess.run([python, "-I", "-c", code], capture_output=True, text=True, check=False)
    return done.stdout.split() if done.returncode == 0 else []


def imports_flocknav(python: str) -> str:
    """The flocknav ``python`` imports ('' if none)."""
    done = subprocess.run(
        [python, "-I", "-c", "import flocknav; print(flocknav.__file__)"],
        capture_output=True, text=True, check=False, cwd=tempfile.gettempdir(),
    )  # fmt: skip
    return done.stdout.strip() if done.returncode == 0 else ""


def ensure_baseline(python: str | None, folder: str, ref: str, current_python: str) -> str:
    """The baseline's python: as given, or the venv under ``folder``, built if missing.

    Building: ``git clone`` this repository into ``folder`` and check out
    ``ref`` (nothing in this checkout is touched), then ``python -m venv
    folder/.venv`` and ``pip install -e folder``, with numpy, numba and
    llvmlite pinned to the current python's versions.
    """
    if python is not None:
        if not imports_flocknav(python):
            raise SystemExit(f"--baseline {python}: that python cannot import flocknav")
        return python
    base = Path(folder)
    venv_python = base / ".venv" / "bin" / "python"
    if venv_python.exists() and imports_flocknav(str(venv_python)):
        return str(venv_python)
    print(f"Building the baseline ({ref}) in {base} ...", flush=True)
    t = time.perf_counter()
    if not (base / ".git").exists():
        if base.exists() and any(base.iterdir()):
            raise SystemExit(f"--baseline-dir {base} exists and is not a git checkout")
        run_step("clone", ["git", "clone", "--quiet", "--no-checkout", str(REPO), str(base)])
    run_step("check out", ["git", "-C", str(base), "checkout", "--quiet", "--detach", ref])
    if not venv_python.exists():
        run_step("venv", [current_python, "-m", "venv", str(base / ".venv")])
    pins = pinned_versions(current_python)
    cmd = [str(venv_python), "-m", "pip", "install", "--quiet", "-e", str(base)]
    if pins:
        constraints = base / ".venv" / "bench-constraints.txt"
        constraints.write_text("\n".join(pins) + "\n", encoding="utf-8")
        cmd[4:4] = ["-c", str(constraints)]
    run_step("install", cmd)
    if not imports_flocknav(str(venv_python)):
        raise SystemExit(f"the baseline venv {venv_python} cannot import flocknav")
    print(f"  built in {time.perf_counter() - t:.0f} s", flush=True)
    return str(venv_python)


# --------------------------------------------------------------------------- measuring


@dataclass(frozen=True)
class Cost:
    """What one call costs a version at one size: seconds per step, plus a set-up."""

    step: float  # seconds per step (N agent-steps)
    setup: float  # seconds per call with 0 steps

    def call(self, steps: int) -> float:
        return self.setup + self.step * steps


def plan(cost: Cost, target_s: float) -> tuple[int, int]:
    """Steps per call (MIN_STEPS .. WINDOW) and calls (fresh starts) to fill ``target_s``."""
    steps = min(WINDOW, max(MIN_STEPS, round(target_s / cost.step)))
    calls = max(1, min(MAX_CALLS, round(target_s / cost.call(steps))))
    return steps, calls


def fit(cost: Cost, steps: int, calls: int, cap_s: float) -> tuple[int, int]:
    """Fewer calls, then fewer steps (at least 1), so that one timing takes <= ``cap_s``."""
    if cost.call(steps) * calls <= cap_s:
        return steps, calls
    calls = max(1, math.floor(cap_s / cost.call(steps)))
    if cost.call(steps) * calls > cap_s:
        steps = max(1, min(steps, math.floor((cap_s - cost.setup) / cost.step)))
    return steps, calls


def op_timeout(predicted: float | None, n: int, cfg: Config) -> float:
    """Wall limit of one request: the prediction with room, plus set-up time at large N."""
    base = cfg.limit_s if predicted is None else min(cfg.limit_s, predicted)
    return 3.0 * base + 30.0 + 2e-5 * n


def measure_size(
    kind: str,
    n: int,
    workers: dict[str, Worker],
    cfg: Config,
    prev_cost: dict[str, float],
) -> Row:
    """Time ``kind`` ('flight' or 'align') at N = ``n`` on both versions, interleaved."""
    row = Row(n, {v: Side(n) for v in VERSIONS})
    cost: dict[str, Cost] = {}
    probe = max(1, min(WINDOW, round(PROBE_AGENT_STEPS / n)))

    def seconds(res: dict[str, Any], calls: int, side: Side) -> float:
        if res.get("kernel_calls", 0) >= calls and res["kernel_s"] > 0:
            return float(res["kernel_s"])
        side.whole_call = True
        return float(res["wall_s"])

    def ask(v: str, steps: int, calls: int, predicted: float | None) -> dict[str, Any] | None:
        side = row.sides[v]
        res = workers[v].request(kind, op_timeout(predicted, n, cfg), n=n, steps=steps, calls=calls)
        if "error" in res:
            side.note = res["error"]
            return None
        if res["steps_done"] != [steps]:
            side.note = f"ran {res['steps_done']} steps, not {steps}"
        return res

    # Calibration: one call of ``probe`` steps (also the warm-up at this size),
    # then one of 0 steps; the previous size's cost decides whether to try.
    for v in VERSIONS:
        side = row.sides[v]
        guess = prev_cost.get(v)
        predicted = None if guess is None else guess * GROWTH * n * probe
        if predicted is not None and predicted > cfg.limit_s:
            side.note = f"skipped: {probe} step(s) predicted ~{predicted:.0f} s > {cfg.limit_s:g} s"
            continue
        res = ask(v, probe, 1, predicted)
        zero = None if res is None else ask(v, 0, 1, predicted)
        if res is None or zero is None:
            continue
        t1, t0 = seconds(res, 1, side), seconds(zero, 1, side)
        cost[v] = Cost(max(t1 - t0, 0.25 * t1) / probe, t0)
        prev_cost[v] = t1 / (n * probe)

    if not cost:
        return row
    steps, calls = plan(cost.get(CURRENT, cost.get(BASELINE, Cost(1.0, 0.0))), cfg.target_s)
    for v, c in cost.items():
        cap = cfg.limit_s if v == CURRENT else min(cfg.limit_s, cfg.base_cap_s)
        side = row.sides[v]
        side.steps, side.calls = fit(c, steps, calls, cap)
        if c.call(1) > cfg.limit_s:
            side.note = f"skipped: one step ~{c.call(1):.0f} s > {cfg.limit_s:g} s"
            side.steps = side.calls = 0

    for r in range(cfg.repeats):
        for v in VERSIONS:
            side = row.sides[v]
            if not side.steps or v not in cost:
                continue
            zero = ask(v, 0, side.calls, cost[v].setup * side.calls)
            res = ask(v, side.steps, side.calls, cost[v].call(side.steps) * side.calls)
            if zero is None or res is None:
                continue
            side.setups.append(seconds(zero, side.calls, side))
            side.timed[r] = seconds(res, side.calls, side)
            side.walls[r] = float(res["wall_s"])
            side.digests.add(res["digest"])
    for side in row.sides.values():
        if side.timed and side.setup_share is not None and side.setup_share > 0.8:
            side.note = (
                f"set-up is {100 * side.setup_share:.0f} % of the timed calls: rate unreliable"
            )
    return row


def fmt(x: float | None, spec: str, width: int) -> str:
    return f"{x:{width}{spec}}" if x is not None else f"{'n/a':>{width}}"


def fmt_x(x: float | None, width: int) -> str:
    """A ratio as '2.50x' right-aligned in ``width``, or 'n/a'."""
    return (f"{x:.2f}x" if x is not None else "n/a").rjust(width)


def verdict(ok: bool | None) -> str:
    return "-" if ok is None else ("ok" if ok else "MISS")


def size_tables(workers: dict[str, Worker], cfg: Config) -> tuple[list[str], dict[str, Any]]:
    """Flights and alignment at every size, then the cost column; lines and verdicts."""
    rows: dict[str, list[Row]] = {"flight": [], "align": []}
    for kind in ("flight", "align"):
        prev: dict[str, float] = {}
        for n in cfg.sizes:
            print(f"  {kind:<6} N = {n:>9,} ...", end="", flush=True)
            t = time.perf_counter()
            rows[kind].append(measure_size(kind, n, workers, cfg, prev))
            print(f" {time.perf_counter() - t:.0f} s", flush=True)

    lines: list[str] = []
    verdicts: dict[str, Any] = {"flight_rate": [], "flight_ratio": [], "align": [], "cost": []}
    titles = {
        "flight": "Flights: run_flight, FlockingParams() in the periodic box, eta = 0.1, "
        "one informed drone on heading 0",
        "align": "Alignment: run_trial, AlignmentParams.for_model('wvem'), exactly the steps given",
    }
    for kind in ("flight", "align"):
        lines += ["", titles[kind]]
        if kind == "flight":
            target = (
                f">={TARGET_FLIGHT_RATE:g}M >={TARGET_FLIGHT_RATIO:g}x (N >= {TARGET_FROM_N:,})"
            )
        else:
            target = f">={TARGET_ALIGN_RATIO:g}x"
        head = (
            f"{'N':>10} {'L':>8} | {'steps x calls':>13} {'(baseline)':>12} | {'current':>8}"
            f" {'baseline':>8} {'ratio':>7} | {'same':>4} | {target}"
        )
        lines += [head, "-" * len(head)]
        notes: list[str] = []
        for row in rows[kind]:
            a, b = row.sides[CURRENT], row.sides[BASELINE]
            plan_a = f"{a.steps} x {a.calls}" if a.steps else "-"
            plan_b = f"({b.steps} x {b.calls})" if b.steps else "(-)"
            if kind == "flight":
                judged = row.n >= TARGET_FROM_N
                ok_rate = None if not judged or a.rate is None else a.rate >= TARGET_FLIGHT_RATE
                ok_ratio = (
                    None if not judged or row.ratio is None else (row.ratio >= TARGET_FLIGHT_RATIO)
                )
                if judged:
                    verdicts["flight_rate"].append((row.n, a.rate, ok_rate))
                    verdicts["flight_ratio"].append((row.n, row.ratio, ok_ratio))
                marks = f"{verdict(ok_rate):>4} {verdict(ok_ratio):>4}"
            else:
                ok = None if row.ratio is None else row.ratio >= TARGET_ALIGN_RATIO
                verdicts["align"].append((row.n, row.ratio, ok))
                marks = f"{verdict(ok):>4}"
            lines.append(
                f"{row.n:>10,} {box_side(row.n):>8.3f} | {plan_a:>13} {plan_b:>12} |"
                f" {fmt(a.rate, '.2f', 8)} {fmt(b.rate, '.3f', 8)} {fmt_x(row.ratio, 7)} |"
                f" {row.same:>4} | {marks}"
            )
            for v, side in row.sides.items():
                if side.note:
                    notes.append(f"  N = {row.n:,}, {v}: {side.note}")
                if side.whole_call:
                    notes.append(
                        f"  N = {row.n:,}, {v}: no kernel hook was called; timed whole calls"
                    )
                spread = spread_text(side.rates)
                if spread:
                    notes.append(f"  N = {row.n:,}, {v}: repeats {spread}")
            share = [row.sides[v].setup_share for v in VERSIONS]
            if any(x is not None and x > 0.05 for x in share):
                notes.append(
                    f"  N = {row.n:,}: per-call set-up (0-step calls, subtracted) was"
                    f" current {fmt_pct(share[0])}, baseline {fmt_pct(share[1])}"
                    " of the timed calls"
                )
            over = [row.sides[v].overhead for v in VERSIONS]
            if any(x is not None and x > 0.05 for x in over):
                notes.append(
                    f"  N = {row.n:,}: time outside the kernel (Python set-up, not timed):"
                    f" current {fmt_pct(over[0])}, baseline {fmt_pct(over[1])} of kernel time"
                )
        lines += notes

    lines += [
        "",
        "Flight cost / alignment cost per agent-step (alignment rate / flight rate,"
        f" medians; target <= {TARGET_COST_RATIO:g}x)",
        f"{'N':>10} | {'current':>8} {'<=2x':>4} | {'baseline':>8}",
    ]
    for fr, ar in zip(rows["flight"], rows["align"], strict=True):
        ratio = {}
        for v in VERSIONS:
            f_rate, a_rate = fr.sides[v].rate, ar.sides[v].rate
            ratio[v] = a_rate / f_rate if f_rate and a_rate else None
        ok = None if ratio[CURRENT] is None else ratio[CURRENT] <= TARGET_COST_RATIO
        verdicts["cost"].append((fr.n, ratio[CURRENT], ok))
        lines.append(
            f"{fr.n:>10,} | {fmt_x(ratio[CURRENT], 8)} {verdict(ok):>4} |"
            f" {fmt_x(ratio[BASELINE], 8)}"
        )
    return lines, verdicts


def spread_text(rates: list[float]) -> str:
    """'min-max (n)' of the repeats when they differ by more than 10 %."""
    if len(rates) < 2 or max(rates) <= 1.1 * min(rates):
        return ""
    return f"{min(rates):.3g}-{max(rates):.3g} M/s over {len(rates)} (median shown)"


def fmt_pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.0f} %"


# --------------------------------------------------------------------------- workload


RADIO_ROW = {"p_loss": 0.3, "delay": 5, "max_neighbours": 7}
# The radio row less one condition, or one alone (the current version only): what each costs.
RADIO_PARTS = {
    "no loss": {"delay": 5, "max_neighbours": 7},
    "no nearest K": {"p_loss": 0.3, "delay": 5},
    "delay alone": {"delay": 5},
    "loss alone": {"p_loss": 0.3},
}
RADIO_N = 5_000
TARGET_RADIO_RATIO = 2.0  # radio flight cost / ideal flight cost, same worker


def radio_table(workers: dict[str, Worker], cfg: Config) -> list[str]:
    """The flight with radio (RADIO_ROW) against the ideal flight, N = 5,000, same worker.

    Interleaved ideal, radio, ideal, ... on the current version and, when the
    baseline has a radio (``--baseline-ref`` a commit with one; 223bae0 has
    none), on the baseline too, the versions alternating; medians of the
    kernel rates. The target is the current version's cost radio / ideal. The
    current version also flies the row less one condition (RADIO_PARTS), to
    show what each costs.
    """
    steps, calls = (100, 2) if cfg.quick else (200, 3)
    versions = [CURRENT, BASELINE]
    rates: dict[str, dict[str, list[float]]] = {v: {"ideal": [], "radio": []} for v in versions}
    rates[CURRENT].update({name: [] for name in RADIO_PARTS})
    missing: dict[str, str] = {}
    for _ in range(cfg.repeats):
        for v in [v for v in versions if v not in missing]:
            flights = [("ideal", None), ("radio", RADIO_ROW)]
            if v == CURRENT:
                flights += list(RADIO_PARTS.items())
            for name, radio in flights:
                res = workers[v].request("flight", timeout=600, n=RADIO_N, steps=steps,
                                         calls=calls, radio=radio)  # fmt: skip
                if "error" in res:
                    missing[v] = str(res["error"])
                    break
                seconds = res["kernel_s"] if res["kernel_calls"] else res["wall_s"]
                rates[v][name].append(RADIO_N * (steps + 1) * calls / seconds / 1e6)
    if CURRENT in missing:
        return [f"  radio flights: n/a ({missing[CURRENT]})"]
    row = ", ".join(f"{k} = {v}" for k, v in RADIO_ROW.items())
    lines = ["", f"  Radio flights ({row}), N = {RADIO_N:,}, {steps} steps x {calls}"
                 " flights, M agent-steps/s:"]  # fmt: skip
    med = {v: {k: statistics.median(x) for k, x in r.items()} for v, r in rates.items()
           if r["radio"]}  # fmt: skip
    for v, m in med.items():
        lines.append(f"    {v + ':':<10} ideal {m['ideal']:8.2f}   radio {m['radio']:8.2f}"
                     f"   cost radio / ideal {m['ideal'] / m['radio']:.2f}x")  # fmt: skip
    if BASELINE in med:
        speedup = med[CURRENT]["radio"] / med[BASELINE]["radio"]
        lines.append(f"    radio flight, current / baseline {speedup:.2f}x")
    else:
        lines.append(f"    (baseline: no radio: {missing.get(BASELINE, 'n/a')})")
    parts = ", ".join(f"{name} {med[CURRENT]['ideal'] / med[CURRENT][name]:.2f}x"
                      for name in RADIO_PARTS)  # fmt: skip
    lines.append(f"    current, cost / ideal of the row less a condition, or one alone: {parts}")
    ratio = med[CURRENT]["ideal"] / med[CURRENT]["radio"]
    lines.append(f"    cost radio / ideal, current {ratio:.2f}x (target <= {TARGET_RADIO_RATIO:g}x)"
                 f" {verdict(ratio <= TARGET_RADIO_RATIO)}")  # fmt: skip
    return lines


def workload(workers: dict[str, Worker], cfg: Config) -> tuple[list[str], dict[str, Any]]:
    """Table 1 workload on 1 and 2 threads, paired runs, both versions interleaved."""
    print(f"  Table 1 workload, {cfg.pairs} pairs x 2 versions ...", end="", flush=True)
    t0 = time.perf_counter()
    for w in workers.values():
        w.request("workload", timeout=300, trials=2, workers=2)  # warm-up (threads)
    runs: dict[str, dict[int, list[dict[str, Any]]]] = {v: {1: [], 2: []} for v in VERSIONS}
    errors: dict[str, str] = {}
    for p in range(cfg.pairs):
        order = (1, 2) if p % 2 == 0 else (2, 1)
        for v in VERSIONS:
            for nw in order:
                if v in errors:
                    continue
                res = workers[v].request(
                    "workload", timeout=60 + 0.5 * cfg.trials, trials=cfg.trials, workers=nw
                )
                if "error" in res:
                    errors[v] = res["error"]
                else:
                    runs[v][nw].append(res)
    print(f" {time.perf_counter() - t0:.0f} s", flush=True)

    lines = [
        "",
        f"Table 1 workload: run_trials(wvem, N = 201, L = 7), {cfg.trials} trials, seed 0,"
        f" workers 1 and 2, {cfg.pairs} paired runs, medians",
        f"{'version':>9} | {'1 worker':>9} {'2 workers':>9} trials/s | {'cores busy':>10} |"
        f" {'speed-up':>8} {'(range)':>13} | {'>=' + format(TARGET_SPEEDUP, 'g') + 'x':>6} |"
        " k_con 1 = 2 workers",
    ]
    lines.append("-" * len(lines[-1]))
    out: dict[str, Any] = {}
    k_ref: dict[str, list[Any]] = {}
    for v in VERSIONS:
        one, two = runs[v][1], runs[v][2]
        if v in errors or not one or not two:
            lines.append(f"{v:>9} | {errors.get(v, 'no runs')}")
            continue
        speedups = [a["seconds"] / b["seconds"] for a, b in zip(one, two, strict=False)]
        med = statistics.median(speedups)
        rate1 = cfg.trials / statistics.median(r["seconds"] for r in one)
        rate2 = cfg.trials / statistics.median(r["seconds"] for r in two)
        busy2 = statistics.median(r["cpu_s"] / r["seconds"] for r in two)
        all_k = [r["k_con"] for r in one + two]
        same = all(k == all_k[0] for k in all_k)
        k_ref[v] = all_k[0]
        ok = med >= TARGET_SPEEDUP
        out[v] = (med, ok, busy2)
        lines.append(
            f"{v:>9} | {rate1:9.1f} {rate2:9.1f}          | {busy2:10.2f} |"
            f" {med:7.2f}x {f'({min(speedups):.2f}-{max(speedups):.2f})':>13} |"
            f" {verdict(ok):>6} | {'yes' if same else 'NO'}"
        )
    if len(k_ref) == 2:
        same = k_ref[CURRENT] == k_ref[BASELINE]
        k = [x for x in k_ref[CURRENT] if x is not None]
        mean = f"{statistics.fmean(k):.1f}" if k else "n/a"
        lines.append(
            f"  k_con of all {cfg.trials} trials, current vs baseline: "
            f"{'identical' if same else 'DIFFERENT'} (mean {mean} steps,"
            f" {len(k)}/{cfg.trials} converged)"
        )
        out["k_con_same"] = same
    busy = [o[2] for k, o in out.items() if k in VERSIONS]
    if busy and min(busy) < 1.5:
        lines.append(
            "  (2 workers kept under 1.5 cores busy: other jobs share the CPUs, and with"
            " sched_autogroup each session gets an equal share; the speed-up then reads ~1x)"
        )
    lines.append(f"  load average now {load_average()}")
    return lines, out


# --------------------------------------------------------------------------- agreement


def agreement(workers: dict[str, Worker], cfg: Config) -> tuple[list[str], dict[str, Any]]:
    """Table 1 k_con bit for bit; the flights' followers close (statistically)."""
    out: dict[str, Any] = {}
    t = cfg.check_trials
    lines = ["", f"Agreement, current vs baseline (seed 0, trials 0 .. {t - 1}):"]
    res = {v: w.request("workload", timeout=600, trials=t, workers=1) for v, w in workers.items()}
    if any("error" in r for r in res.values()):
        errs = "; ".join(f"{v}: {r['error']}" for v, r in res.items() if "error" in r)
        lines.append(f"  Table 1 (N = 201, L = 7): n/a ({errs})")
        out["table1"] = None
    else:
        a, b = res[CURRENT], res[BASELINE]
        same_k = a["k_con"] == b["k_con"]
        same_state = sum(x == y for x, y in zip(a["digests"], b["digests"], strict=True))
        lines.append(
            f"  Table 1 (N = 201, L = 7): k_con {'identical' if same_k else 'DIFFERENT'}"
            f" ({', '.join(map(str, a['k_con'][:6]))}{', ...' if t > 6 else ''});"
            f" final states bit-identical in {same_state}/{t}  {verdict(same_k)}"
        )
        if not same_k:
            lines.append(f"    current  {a['k_con']}\n    baseline {b['k_con']}")
        out["table1"] = same_k

    names = {
        "lap": "paper lap (Fig. 9), open plane",
        "wall": "wall x = 13 (Fig. 10), regulation on",
        "box": f"periodic box rho = {DENSITY}, {cfg.box_steps} steps",
    }
    lines.append(
        "  Flights' followers (close: |difference of means| <= 3 standard errors"
        " + max(0.5, 1 % of N - 1)):"
    )
    head = (
        f"    {'set-up':<38} {'N':>4} | {'current mean (min-max)':>22} |"
        f" {'baseline mean (min-max)':>23} | {'diff':>6} {'tol':>5} | {'identical':>9} |"
    )
    lines.append(head)
    out["followers"] = []
    for key, name in names.items():
        got = {
            v: w.request("followers", timeout=600, name=key, trials=t, steps=cfg.box_steps)
            for v, w in workers.items()
        }
        if any("error" in r for r in got.values()):
            errs = "; ".join(f"{v}: {r['error']}" for v, r in got.items() if "error" in r)
            lines.append(f"    {name:<38} n/a ({errs})")
            out["followers"].append((name, None))
            continue
        a, b = got[CURRENT], got[BASELINE]
        fa, fb = a["followers"], b["followers"]
        n = a["agents"]
        diff = statistics.fmean(fa) - statistics.fmean(fb)
        se = math.sqrt((statistics.pvariance(fa) + statistics.pvariance(fb)) / max(1, t - 1))
        tol = 3.0 * se + max(0.5, 0.01 * (n - 1))
        ok = abs(diff) <= tol
        same = sum(x == y for x, y in zip(a["digests"], b["digests"], strict=True))
        cells = [
            f"{statistics.fmean(f):.2f} ({min(f)}-{max(f)})".rjust(w)
            for f, w in ((fa, 22), (fb, 23))
        ]
        lines.append(
            f"    {name:<38} {n:>4} | {cells[0]} | {cells[1]} | {diff:+6.2f} {tol:5.2f} |"
            f" {f'{same}/{t}':>9} | {verdict(ok)}"
        )
        out["followers"].append((name, ok))
    return lines, out


# --------------------------------------------------------------------------- main


def header(workers: dict[str, Worker], pythons: dict[str, str], cfg: Config, ref: str) -> list[str]:
    lines = [
        "Flight engine benchmark: current vs baseline (before the engine rewrite)",
        f"  machine: {os.cpu_count()} cores, {cpu_model()}, load average {load_average()}",
        f"  rates in million agent-steps per second per core (one thread:"
        f" NUMBA_NUM_THREADS=1), median of {cfg.repeats} repeats, interleaved current,"
        " baseline, ...",
    ]
    for v in VERSIONS:
        info = workers[v].request("info", timeout=120)
        if "error" in info:
            lines.append(f"  {v}: {pythons[v]}: cannot start ({info['error']})")
            continue
        src = Path(info["file"]).resolve().parent.parent.parent
        lines.append(
            f"  {v:<8} {tree_state(src)}: {info['file']}"
            f"\n           python {info['python']} ({info['executable']}), numpy"
            f" {info['numpy']}, numba {info['numba']}, {info['numba_threads']} numba thread(s)"
        )
        if v == BASELINE and ref:
            want = git("rev-parse", f"{ref}^{{commit}}", cwd=src)
            if want and git("rev-parse", "HEAD", cwd=src) != want:
                lines.append(f"           WARNING: the baseline is not at {ref}")
        hooks = info["hooks"]
        found = [k for k, ok in hooks.items() if ok is True]
        engine = f"{ENGINE[0]}.{ENGINE[1]}"
        pair = [f"{m}.{n}" for m, n in (FLIGHT_KERNEL, ALIGNMENT_KERNEL)]
        if engine in found:
            lines.append(f"           timing the kernel {engine}")
        elif all(k in found for k in pair):
            lines.append(f"           timing the kernels {' and '.join(pair)}")
        else:
            lines.append(f"           kernels not found ({hooks}): those rates time whole calls")
    return lines


def parse_sizes(text: str) -> list[int]:
    """'201,5000,1e6' -> [201, 5000, 1000000]."""
    sizes = [int(float(s.replace("_", ""))) for s in text.split(",") if s.strip()]
    if not sizes or min(sizes) < 2:
        raise argparse.ArgumentTypeError("sizes must be integers >= 2, comma separated")
    return sizes


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick",
        action="store_true",
        help="N <= 50,000, shorter timings, 40-trial workload, 3 pairs (~1 min)",
    )
    parser.add_argument(
        "--sizes",
        type=parse_sizes,
        default=None,
        help="comma-separated N (default 201,5000,50000,1000000)",
    )
    parser.add_argument(
        "--repeats", type=int, default=None, help="repeats of every timing (default 5)"
    )
    parser.add_argument(
        "--trials", type=int, default=None, help="Table 1 workload trials (default 400, quick 40)"
    )
    parser.add_argument(
        "--pairs", type=int, default=None, help="paired 1/2-worker runs (default 5, quick 3)"
    )
    parser.add_argument(
        "--target-s",
        type=float,
        default=None,
        help="aim of one current-version timing (default 1, quick 0.25)",
    )
    parser.add_argument(
        "--limit-s",
        type=float,
        default=60.0,
        help="skip a size whose one timing would exceed this (default 60)",
    )
    parser.add_argument(
        "--current",
        metavar="PYTHON",
        default=sys.executable,
        help="python of the version under test (default: this one)",
    )
    parser.add_argument(
        "--baseline",
        metavar="PYTHON",
        default=None,
        help="python of the baseline venv (default: BASELINE_DIR/.venv/bin/python,"
        " built if missing)",
    )
    parser.add_argument(
        "--baseline-dir",
        default=BASELINE_DIR,
        help=f"where to build the baseline (default {BASELINE_DIR})",
    )
    parser.add_argument(
        "--baseline-ref",
        default=BASELINE_REF,
        help=f"commit of the baseline (default {BASELINE_REF})",
    )
    parser.add_argument(
        "--no-checks", action="store_true", help="skip the agreement checks (timings only)"
    )
    parser.add_argument("--no-workload", action="store_true", help="skip the Table 1 workload")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        return worker_main()

    quick = args.quick
    cfg = Config(
        sizes=args.sizes or [n for n in DEFAULT_SIZES if not quick or n <= QUICK_MAX_N],
        repeats=args.repeats or 5,
        target_s=args.target_s or (0.25 if quick else 1.0),
        base_cap_s=2.0 if quick else 8.0,
        limit_s=args.limit_s,
        trials=args.trials or (40 if quick else 400),
        pairs=args.pairs or (3 if quick else 5),
        check_trials=6 if quick else 20,
        box_steps=300 if quick else 1000,
        quick=quick,
    )
    begin = time.perf_counter()
    pythons = {
        CURRENT: args.current,
        BASELINE: ensure_baseline(
            args.baseline, args.baseline_dir, args.baseline_ref, args.current
        ),
    }
    with tempfile.TemporaryDirectory(prefix="bench-engine-") as logs:
        workers = {v: Worker(v, pythons[v], logs) for v in VERSIONS}
        try:
            print("\n".join(header(workers, pythons, cfg, args.baseline_ref)))
            print("\nLoading or compiling the kernels ...", flush=True)
            for v, w in workers.items():
                res = w.request("warm", timeout=900)
                print(f"  {v}: {res.get('error') or format(res['seconds'], '.1f') + ' s'}")
            sections: list[str] = []
            agree: dict[str, Any] = {}
            if not args.no_checks:
                lines, agree = agreement(workers, cfg)
                print("\n".join(lines), flush=True)
            print("\nMeasuring ...", flush=True)
            table, verdicts = size_tables(workers, cfg)
            load = load_average()
            work, speed = ([], {}) if args.no_workload else workload(workers, cfg)
            sections += [*table, f"  load average after the tables: {load}", *work]
            sections += radio_table(workers, cfg)
            print("\n".join(sections))
            print("\n".join(summary(verdicts, speed, agree)))
        finally:
            for w in workers.values():
                w.stop()
            restarts = {v: w.starts - 1 for v, w in workers.items() if w.starts > 1}
            if restarts:
                print(f"(workers restarted after a failure or overrun: {restarts})")
    print(f"\nTotal benchmark time {time.perf_counter() - begin:.0f} s")
    return 0


def summary(verdicts: dict[str, Any], speed: dict[str, Any], agree: dict[str, Any]) -> list[str]:
    """Every target in one list, with ok / MISS."""

    def line(name: str, items: list[tuple[int, float | None, bool | None]], unit: str) -> str:
        cells = [
            f"{n:,}: {'n/a' if x is None else format(x, '.2f') + unit} {verdict(ok)}"
            for n, x, ok in items
        ]
        return f"  {name:<44} " + ("; ".join(cells) if cells else "n/a (no size measured)")

    lines = ["", "Targets (current version):"]
    lines.append(
        line(f"flights >= {TARGET_FLIGHT_RATE:g} M/s per core", verdicts["flight_rate"], " M/s")
    )
    lines.append(
        line(f"flights >= {TARGET_FLIGHT_RATIO:g}x baseline", verdicts["flight_ratio"], "x")
    )
    lines.append(line(f"alignment >= {TARGET_ALIGN_RATIO:g}x baseline", verdicts["align"], "x"))
    lines.append(line(f"flight / alignment cost <= {TARGET_COST_RATIO:g}x", verdicts["cost"], "x"))
    if CURRENT in speed:
        med, ok, _ = speed[CURRENT]
        lines.append(
            f"  {'2 workers >= ' + format(TARGET_SPEEDUP, 'g') + 'x 1 worker':<44}"
            f" {med:.2f}x {verdict(ok)}"
        )
    else:
        lines.append(f"  {'2 workers vs 1':<44} n/a")
    t1 = [agree.get("table1"), speed.get("k_con_same")]
    t1_ok = None if all(x is None for x in t1) else all(x is not False for x in t1)
    lines.append(f"  {'Table 1 k_con bit-identical to the baseline':<44} {verdict(t1_ok)}")
    fol = [ok for _, ok in agree.get("followers", [])]
    fol_ok = None if not fol or all(x is None for x in fol) else all(x is not False for x in fol)
    lines.append(f"  {'flights followers close to the baseline':<44} {verdict(fol_ok)}")
    return lines


if __name__ == "__main__":
    sys.exit(main())
