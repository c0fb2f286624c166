"""Run alignment trials: one, or many in parallel (docs/model.md sections 4, 5, 7, 8).

A trial is one initial condition run until it converges (eq. 23 with the
patience rule) or reaches ``max_steps``. Trial ``i`` of root seed ``s``
draws everything from ``numpy.random.SeedSequence(s, spawn_key=(i,))``,
the same stream as ``SeedSequence(s).spawn(n)[i]``, so any trial can be
replayed alone and results never depend on the number of workers or the
order in which trials finish.

>>> from flocknav import AlignmentParams, RunParams, run_trials
>>> trials = run_trials(AlignmentParams(agents=50, box=3.5), trials=4, seed=1, workers=2)
>>> trials.summary()["converged_fraction"]
1.0
"""

from __future__ import annotations

import itertools
import math
import os
import queue
import sys
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from flocknav.metrics import consistency_degree, polarisation
from flocknav.params import AlignmentParams, RunParams, check_int, columns, layer_weights
from flocknav.resources import cap_workers
from flocknav.state import (
    State,
    State3,
    check_given,
    consistency_3d,
    initial_state,
    paper_draws,
    polarisation_3d,
    wrap_angle,
)

if TYPE_CHECKING:
    import pandas as pd


def trial_seed(seed: int, trial: int) -> np.random.SeedSequence:
    """The stream of trial ``trial`` under root seed ``seed``.

    >>> a = trial_seed(7, 3).generate_state(2)
    >>> b = np.random.SeedSequence(7).spawn(5)[3].generate_state(2)
    >>> bool((a == b).all())
    True
    """
    check_int("seed", seed, minimum=0)
    check_int("trial", trial, minimum=0)
    return np.random.SeedSequence(seed, spawn_key=(trial,))


@dataclass(frozen=True, eq=False)
class Series:
    """Per-step measurements of one trial, steps 0 .. last (docs/model.md section 7).

    Attributes:
        consistency: float64 (K,), Deg(k) of eq. 22.
        polarisation: float64 (K,), phi(k).
        layer_counts: int64 (K, H + 1), drones in layers alpha, beta, gamma
            (for H = 2; by hop 0 .. H in a hop hierarchy).
    """

    consistency: np.ndarray
    polarisation: np.ndarray
    layer_counts: np.ndarray


@dataclass(frozen=True, eq=False)
class Recording:
    """Snapshots of one trial every ``record_every`` steps.

    Attributes:
        steps: int64 (S,), the step of each snapshot.
        positions: float64 (S, N, 2); (S, N, 3) in 3D.
        headings: float64 (S, N); in 3D the unit vectors, (S, N, 3).
        layers: int8 (S, N), 1 alpha, 2 beta, 3 gamma.
        flags: int8 (S, N), scenario flags s_i = knows_path + 2 detects_obstacle
            (eq. 13), or None where there are no scenarios (alignment trials).
    """

    steps: np.ndarray
    positions: np.ndarray
    headings: np.ndarray
    layers: np.ndarray
    flags: np.ndarray | None = None

    @staticmethod
    def buffers(max_steps: int, every: int, n: int) -> tuple[np.ndarray, ...]:
        """Zeroed kernel buffers for snapshots every ``every`` steps (none when 0).

        ``(x, y, heading, layer, flags)``, each (max_steps // every + 1, N);
        float64, and int8 for layers and flags.
        """
        s = max_steps // every + 1 if every else 0
        floats = tuple(np.zeros((s, n)) for _ in range(3))
        return (*floats, np.zeros((s, n), np.int8), np.zeros((s, n), np.int8))

    @classmethod
    def from_buffers(
        cls, buffers: tuple[np.ndarray, ...], every: int, last: int, flags: bool
    ) -> Recording | None:
        """The snapshots a kernel wrote into :meth:`buffers` up to step ``last``."""
        if not every:
            return None
        taken = last // every + 1
        x, y, heading, layer, flag = (b[:taken] for b in buffers)
        return cls(np.arange(taken) * every, np.stack([x, y], axis=-1), heading, layer,
                   flag if flags else None)  # fmt: skip

    def to_frame(self) -> pd.DataFrame:
        """Long form: one row per snapshot and drone (step, drone, x, y, heading, layer[, flag]);
        in 3D (step, drone, x, y, z, ex, ey, ez, layer)."""
        import pandas as pd

        s, n = self.headings.shape[:2]
        cols: dict[str, Any] = {
            "step": np.repeat(self.steps, n),
            "drone": np.tile(np.arange(n), s),
        }
        for a, name in enumerate("xyz"[: self.positions.shape[-1]]):
            cols[name] = self.positions[..., a].ravel()
        if self.headings.ndim == 3:
            for a, name in enumerate(("ex", "ey", "ez")):
                cols[name] = self.headings[..., a].ravel()
        else:
            cols["heading"] = self.headings.ravel()
        cols["layer"] = self.layers.ravel()
        if self.flags is not None:
            cols["flag"] = self.flags.ravel()
        return pd.DataFrame(cols)


STOPPING = "flocknav: stopping once the trials under way have ended (Ctrl-C again: at once)"


def map_trials(
    one: Callable[[int], Any],
    trials: int,
    workers: int | None,
    progress: Callable[[int], None] | None = None,
) -> list[Any]:
    """``[one(i) for i in range(trials)]`` on ``workers`` threads, in trial order.

    ``workers`` (default: one per core) is capped at the trials and at 4 per
    core (:func:`flocknav.resources.cap_workers`).

    The compiled kernels release the GIL, so threads run trials truly in
    parallel. ``progress(done)`` is called, in the calling thread, after each
    finished trial. If ``one`` raises, no new trial starts, the running ones
    finish, and the first error is raised here. On Ctrl-C (KeyboardInterrupt)
    likewise; while trials are still under way, the line ``STOPPING`` is
    written to stderr first, so that the wait for them is not taken for a hang.
    """
    check_int("trials", trials, minimum=1)
    if workers is not None:
        check_int("workers", workers, minimum=1)
    workers = cap_workers(workers, trials)[0]
    results: list[Any] = [None] * trials
    if workers == 1 or trials == 1:
        for i in range(trials):
            results[i] = one(i)
            if progress:
                progress(i + 1)
        return results
    # Each worker claims the next trial itself, so that no future is made per
    # trial and the calling thread, which would take the GIL and a core from
    # the workers, wakes only to report progress (never without a callback).
    claim = itertools.count().__next__  # (atomic: one C call under the GIL)
    stop = threading.Event()
    finished: queue.SimpleQueue[bool] | None = queue.SimpleQueue() if progress else None

    def work() -> None:
        ok = False
        try:
            while not stop.is_set() and (i := claim()) < trials:
                results[i] = one(i)
                if finished is not None:
                    finished.put(True)
            ok = True
        finally:
            if not ok:
                stop.set()
                if finished is not None:
                    finished.put(False)  # wakes the caller: no more trials come

    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(work) for _ in range(workers)]
        try:
            if progress and finished is not None:
                for done in range(1, trials + 1):
                    if not finished.get():
                        break
                    progress(done)
            for future in futures:
                future.result()
        except BaseException as exc:
            stop.set()  # (an error, or Ctrl-C: let the running trials end, start none)
            if isinstance(exc, KeyboardInterrupt) and not all(f.done() for f in futures):
                # (the pool's exit waits for them: say so, or the wait looks like a hang)
                sys.stderr.write(STOPPING + "\n")
                sys.stderr.flush()
            raise
    return results


def check_trials_memory(
    params: AlignmentParams, run: RunParams, trials: int, workers: int | None
) -> None:
    """Refuse, in one line, a batch of trials that cannot fit in the memory available."""
    from flocknav.resources import KERNEL_BYTES_PER_DRONE, check_memory, grid_cells, run_bytes

    n = params.agents
    frames = run.max_steps // run.record_every + 1 if run.record_every else 0
    series = (run.max_steps + 1) * 40.0 if run.record_series else 0.0
    cell_min = params.radius + (params.speed if params.update == "sequential" else 0.0)
    box = params.space.kernel
    needed = run_bytes(
        n, trials, (os.cpu_count() or 1) if workers is None else workers,
        kept_per_trial=48.0 * n + series, working_per_drone=KERNEL_BYTES_PER_DRONE,
        cells=grid_cells(n, box, cell_min, params.dim), frames=frames, dim=params.dim,
    )  # fmt: skip
    what = f"{trials} trial{'s' if trials > 1 else ''} of {n} drones"
    if frames:
        what += f" recorded every {run.record_every} of {run.max_steps} steps"
    if series:
        what += f" with series of {run.max_steps} steps"
    check_memory(what, needed)


@dataclass(frozen=True, eq=False)
class TrialResult:
    """The outcome of one trial.

    Attributes:
        trial: index of the trial's stream under ``seed``.
        seed: the root seed of the trial's stream (initial state and noise).
        converged: whether Deg settled (eq. 23) within ``max_steps``.
        k_con: the convergence time, or None when censored (never a number
            that looks like a time).
        steps: the last step simulated (k_con + patience - 1 when converged).
        consistency, polarisation: Deg and phi at the last step (for VEM,
            Deg is the self-consistency against the circular mean).
        reference_consistency: Deg at the last step against
            ``params.reference`` (pi/4 in the paper) for every model: it tells
            whether the flock reached the reference state, which VEM cannot.
        final: the state at the last step (a :class:`~flocknav.state.State3` in 3D).
        series, recording: present when asked for in :class:`RunParams`.
    """

    trial: int
    seed: int
    converged: bool
    k_con: int | None
    steps: int
    consistency: float
    reference_consistency: float
    polarisation: float
    final: State | State3
    series: Series | None = None
    recording: Recording | None = None

    # The fields that make a trial's row in every table (``--out``, sweeps,
    # experiments); their types give the columns' types.
    OUTCOME: ClassVar[tuple[str, ...]] = (
        "converged", "k_con", "steps", "consistency", "reference_consistency", "polarisation",
    )  # fmt: skip

    def outcome(self) -> dict[str, Any]:
        """The trial's results as one table row (``k_con`` None where censored)."""
        return {name: getattr(self, name) for name in self.OUTCOME}


def check_state(params: AlignmentParams, state: State | State3) -> None:
    """Refuse a given state that does not fit ``params``."""
    check_given(State3 if params.dim == 3 else State, params, state)
    if int(state.alpha.sum()) != params.informed:
        raise ValueError(
            f"state: has {int(state.alpha.sum())} alpha drones, params.informed is "
            f"{params.informed}"
        )


class _Engine2D:
    """What every 2D alignment trial of ``(params, run)`` passes the engine alike, built once.

    The records that no trial writes (the model, no path, no obstacles, the
    control, the flight measures switched off) are shared by the trials of
    a batch, also by trials running at the same time; :meth:`run` gives each
    trial its own outputs.
    """

    def __init__(self, params: AlignmentParams, run: RunParams, *, phi_only: bool = False) -> None:
        from flocknav.kernels import engine

        n = self.n = params.agents
        self.hops = params.hops
        self.max_steps = run.max_steps
        self.every = run.record_every
        self.series = run.max_steps + 1 if run.record_series else 0
        self.phi_only = phi_only
        update = engine.SEQUENTIAL if params.update == "sequential" else engine.SYNCHRONOUS
        self.model = (
            engine.VICSEK, update, params.space.kernel, params.radius, params.speed,
            params.noise, np.array(layer_weights(*params.weights)), np.zeros(7), False,
            engine.NOISE_MODELS[params.noise_model], params.include_self,
        )  # fmt: skip
        self.path = engine.no_path()
        self.obstacles = engine.no_obstacles()
        self.control = run.control(params.reference if params.informed > 0 else math.nan)
        self.flight = engine.no_flight_measures()
        self.no_flags = np.zeros((0, n), np.int8)
        self.kernel = engine.run

    def run(
        self,
        x: np.ndarray,
        y: np.ndarray,
        theta: np.ndarray,
        alpha: np.ndarray,
        demanded: np.ndarray,
        rng: np.random.Generator,
    ) -> tuple[Any, ...]:
        """Run one trial from ``(x, y, theta)``, which end as the final state.

        ``alpha`` and ``demanded`` are only read. Returns ``(last, k_con,
        deg, phi, counts, snaps)`` (see :func:`advance`).
        """
        length = 0 if self.phi_only else self.series
        deg = np.zeros(length)
        phi = np.zeros(self.max_steps + 1 if self.phi_only else length)
        counts = np.zeros((length, self.hops + 1), np.int64)
        snaps = Recording.buffers(self.max_steps, self.every, self.n)
        target = np.zeros(self.n, np.int64)  # (written by waypoints only: there are none)
        last, k_con = self.kernel(
            (x, y, theta, alpha, demanded, target, target.copy()), self.model, self.path,
            self.obstacles, self.control, rng, (deg, phi, counts, *self.flight),
            (*snaps[:4], self.no_flags),
        )  # fmt: skip
        return int(last), int(k_con), deg, phi, counts, snaps


def advance(
    params: AlignmentParams,
    run: RunParams,
    state: State | State3,
    rng: np.random.Generator,
    *,
    phi_only: bool = False,
) -> tuple[Any, ...]:
    """Run an alignment trial on the engine from ``state`` until it stops (``run``).

    The noise comes from ``rng``; ``phi_only`` records the polarisation of
    every step and nothing else. Returns ``(final, last, k_con, deg, phi,
    counts, snapshots)``: the final :class:`State`, the last step, k_con (-1:
    censored), and the engine's series and snapshot buffers (see
    ``kernels.engine.run``). With ``params.dim == 3`` the state is a
    :class:`State3` and the loop ``kernels.space3d.run3`` (snapshot buffers
    ``(positions, headings, layers)``).
    """
    if params.dim == 3:
        return _advance3(params, run, state, rng, phi_only=phi_only)
    assert isinstance(state, State)
    x = state.positions[:, 0].copy()
    y = state.positions[:, 1].copy()
    theta = state.headings.copy()
    alpha = state.alpha.copy()
    demanded = state.demanded.copy()
    out = _Engine2D(params, run, phi_only=phi_only).run(x, y, theta, alpha, demanded, rng)
    final = State(np.column_stack([x, y]), theta, alpha, demanded)
    return final, *out


def _advance3(
    params: AlignmentParams,
    run: RunParams,
    state: State | State3,
    rng: np.random.Generator,
    *,
    phi_only: bool = False,
) -> tuple[Any, ...]:
    """:func:`advance` in 3D (``kernels.space3d.run3``, its ``VICSEK`` configuration)."""
    from flocknav.kernels import space3d

    assert isinstance(state, State3)
    n = params.agents
    pos = state.positions.copy()
    e = state.headings.copy()
    length = run.max_steps + 1 if run.record_series else 0
    deg = np.zeros(0 if phi_only else length)
    phi = np.zeros(run.max_steps + 1 if phi_only else length)
    counts = np.zeros((0 if phi_only else length, params.hops + 1), np.int64)
    frames = run.max_steps // run.record_every + 1 if run.record_every else 0
    snaps = (np.zeros((frames, n, 3)), np.zeros((frames, n, 3)), np.zeros((frames, n), np.int8))
    reference = np.array(params.heading_vector if params.informed > 0 else (math.nan,) * 3)
    weights = np.array(layer_weights(*params.weights))
    threshold = math.nan if run.threshold is None else run.threshold
    noise_model = ("angular", "vectorial", "vectorial-unit").index(params.noise_model)
    last, k_con = space3d.run3(
        (pos, e, state.alpha.copy(), state.demanded.copy(), np.zeros(n, np.int64),
         np.zeros(n, np.int64)),
        (space3d.VICSEK, params.space.kernel, params.radius, params.speed, params.noise,
         weights, np.zeros(7), False, noise_model, params.include_self),
        space3d.no_path3(),
        space3d.no_obstacles3(),
        (run.max_steps, run.record_every, threshold, run.patience, reference, 0.0),
        rng,
        (deg, phi, counts, *space3d.no_flight_measures3()),
        (*snaps, np.zeros((0, n), np.int8)),
        None,
    )  # fmt: skip
    final = State3(pos, e, state.alpha.copy(), state.demanded.copy())
    return final, int(last), int(k_con), deg, phi, counts, snaps


def _outcome(params: AlignmentParams, final: State | State3) -> tuple[float, float, float]:
    """Deg (against the model's reference), Deg against ``params.reference``, and phi."""
    if isinstance(final, State3):
        reference = np.array(params.heading_vector)
        return (
            consistency_3d(final.headings, None if params.informed == 0 else reference,
                           final.alpha),
            consistency_3d(final.headings, reference, final.alpha),
            polarisation_3d(final.headings),
        )  # fmt: skip
    theta = final.headings
    return (
        consistency_degree(
            theta, None if params.informed == 0 else params.reference, alpha=final.alpha
        ),
        consistency_degree(theta, params.reference, alpha=final.alpha),
        polarisation(theta),
    )


def run_trial(
    params: AlignmentParams,
    run: RunParams | None = None,
    *,
    seed: int = 0,
    trial: int = 0,
    state: State | State3 | None = None,
) -> TrialResult:
    """Run one trial; by default from the paper's initial condition.

    ``seed`` and ``trial`` pick the stream (see :func:`trial_seed`); the
    initial state is drawn from it unless ``state`` is given, and the noise
    always comes from it.

    >>> r = run_trial(AlignmentParams(agents=30, box=2.7), seed=3)
    >>> r.converged, r.k_con is not None
    (True, True)
    """
    run = RunParams() if run is None else run
    check_int("seed", seed, minimum=0)
    check_int("trial", trial, minimum=0)
    check_trials_memory(params, run, 1, 1)
    rng = np.random.default_rng(trial_seed(seed, trial))
    if state is None:
        state = initial_state(params, rng)
    else:
        check_state(params, state)
    final, last, k_con, deg, phi, counts, snaps = advance(params, run, state, rng)
    return _trial_result(
        params, run, seed, trial, final, (last, k_con, deg, phi, counts, snaps),
        _outcome(params, final),
    )  # fmt: skip


def _trial_result(
    params: AlignmentParams,
    run: RunParams,
    seed: int,
    trial: int,
    final: State | State3,
    out: tuple[Any, ...],
    outcome: tuple[float, float, float],
) -> TrialResult:
    """The :class:`TrialResult` of the engine's ``out`` ``(last, k_con, deg, phi,
    counts, snaps)`` and the ``outcome`` (:func:`_outcome`)."""
    last, k_con, deg, phi, counts, snaps = out
    every = run.record_every
    series = None
    if run.record_series:
        series = Series(deg[: last + 1], phi[: last + 1], counts[: last + 1])
    if params.dim == 3:
        taken = last // every + 1 if every else 0
        recording = (
            Recording(np.arange(taken) * every, *(b[:taken] for b in snaps)) if every else None
        )
    else:
        recording = Recording.from_buffers(snaps, every, last, flags=False)
    consistency, reference_consistency, phi_last = outcome
    return TrialResult(
        trial=trial,
        seed=seed,
        converged=k_con >= 0,
        k_con=int(k_con) if k_con >= 0 else None,
        steps=int(last),
        consistency=consistency,
        reference_consistency=reference_consistency,
        polarisation=phi_last,
        final=final,
        series=series,
        recording=recording,
    )


class _PaperTrials:
    """The 2D trials of a batch from the paper's start: :func:`run_trial` for
    each, with what is the same for every trial prepared once.

    ``batch(i)`` runs trial ``i`` (on any thread) and gives its raw outcome
    ``(x, y, theta, out)``, ``out`` as :meth:`_Engine2D.run` gives it;
    :meth:`results` makes the :class:`TrialResult` s, with the order
    parameters of many trials computed at once. Results are bit-identical to
    :func:`run_trial`'s (``tests/test_trials_batch.py``).
    """

    BLOCK = 256  # trials whose order parameters are computed together

    def __init__(self, params: AlignmentParams, run: RunParams, seed: int) -> None:
        self.params, self.run, self.seed = params, run, seed
        self.engine = _Engine2D(params, run)
        n, m = params.agents, params.informed
        # paper_initial_state: the informed drones are 0 .. m - 1, at (0, 0),
        # with the reference heading.
        self.start_heading = wrap_angle(np.array(params.reference))
        self.alpha = np.zeros(n, dtype=bool)
        self.alpha[:m] = True
        self.demanded = np.where(self.alpha, self.start_heading, 0.0)
        # The final states share one read-only copy (the kernel only reads its own).
        self.final_alpha = self.alpha.copy()
        self.final_demanded = self.demanded.copy()

    def __call__(self, trial: int) -> tuple[Any, ...]:
        """Trial ``trial``: ``paper_initial_state`` and :func:`advance`, without
        the checks that the batch did once."""
        stream = np.random.SeedSequence(self.seed, spawn_key=(trial,))  # trial_seed
        rng = np.random.Generator(np.random.PCG64(stream))  # default_rng
        x, y, theta = paper_draws(self.params, rng, self.start_heading)
        return x, y, theta, self.engine.run(x, y, theta, self.alpha, self.demanded, rng)

    def results(self, raw: list[Any]) -> list[TrialResult]:
        """The trials' results from their raw outcomes (``raw[i]``: trial ``i``).

        ``raw`` is emptied on the way, so that each trial's x and y go as its
        positions are made.
        """
        results: list[TrialResult] = []
        for begin in range(0, len(raw), self.BLOCK):
            block = raw[begin : begin + self.BLOCK]
            raw[begin : begin + self.BLOCK] = [None] * len(block)
            outcomes = _outcomes(self.params, np.stack([r[2] for r in block]))
            for j in range(len(block)):
                x, y, theta, out = block[j]
                block[j] = None
                final = State(np.column_stack([x, y]), theta, self.final_alpha,
                              self.final_demanded)  # fmt: skip
                trial = begin + j
                results.append(
                    _trial_result(self.params, self.run, self.seed, trial, final, out, outcomes[j])
                )
        return results


def _outcomes(params: AlignmentParams, theta: np.ndarray) -> list[tuple[float, float, float]]:
    """:func:`_outcome` of many 2D final states from the paper's start at once.

    ``theta``: float64 (T, N), the final headings, one trial a row; the alpha
    drones are the first ``params.informed``. The sums run along C-contiguous
    rows, so numpy sums each row exactly as it sums that trial's 1D array in
    :func:`~flocknav.metrics.consistency_degree` and
    :func:`~flocknav.metrics.polarisation`: the values are bit-identical.
    """
    theta = np.ascontiguousarray(theta, dtype=float)
    trials, n = theta.shape
    m = params.informed
    cos_sum = np.cos(theta).sum(axis=1).tolist()
    sin_sum = np.sin(theta).sum(axis=1).tolist()
    free = np.ascontiguousarray(theta[:, m:])

    def deg(reference: float | np.ndarray) -> list[float]:
        if m == n:  # no non-alpha drone
            return [1.0] * trials
        dev = np.ascontiguousarray(np.abs(wrap_angle(free - reference))).sum(axis=1)
        return [(math.pi - d / (n - m)) / math.pi for d in dev.tolist()]

    against_reference = deg(params.reference)
    if m == 0:  # VEM: against the circular mean heading
        mean = np.array([math.atan2(s, c) for s, c in zip(sin_sum, cos_sum, strict=True)])
        own = deg(mean[:, None])
    else:
        own = against_reference
    phi = [math.hypot(c, s) / n for c, s in zip(cos_sum, sin_sum, strict=True)]
    return list(zip(own, against_reference, phi, strict=True))


def summarise(k_con: Sequence[int | None]) -> dict[str, Any]:
    """Converged fraction, and mean and quartiles of k_con over converged trials.

    Censored trials (None) count in the fraction only; the statistics are
    None when no trial converged. Percentiles interpolate linearly (numpy's
    default).

    >>> summarise([10, 20, None, 30])
    {'trials': 4, 'converged_fraction': 0.75, 'mean': 20.0, 'p25': 15.0, 'p50': 20.0, 'p75': 25.0}
    """
    done = np.array([k for k in k_con if k is not None], dtype=float)
    out: dict[str, Any] = {
        "trials": len(k_con),
        "converged_fraction": done.size / len(k_con) if len(k_con) else 0.0,
    }
    stats: list[float | None] = [None] * 4
    if done.size:
        stats = [float(done.mean()), *map(float, np.percentile(done, [25, 50, 75]))]
    out.update(zip(("mean", "p25", "p50", "p75"), stats, strict=True))
    return out


@dataclass(frozen=True, eq=False)
class Trials:
    """Many trials of one parameter set, in trial order.

    Attributes:
        params, run: what was run.
        seed: the root seed; trial i used :func:`trial_seed` (seed, i).
        results: one :class:`TrialResult` per trial.
        seconds: wall time of the whole batch.
    """

    params: AlignmentParams
    run: RunParams
    seed: int
    results: tuple[TrialResult, ...]
    seconds: float

    @property
    def k_con(self) -> np.ndarray:
        """float64 (trials,): k_con, NaN where censored."""
        return np.array([np.nan if r.k_con is None else r.k_con for r in self.results])

    @property
    def converged(self) -> np.ndarray:
        return np.array([r.converged for r in self.results], dtype=bool)

    def summary(self) -> dict[str, Any]:
        """:func:`summarise` of the trials, with the model, the wall time and
        ``reached_reference``: the fraction of trials whose final headings are
        consistent (Deg >= threshold) with ``params.reference`` (NaN without a
        threshold)."""
        threshold = self.run.threshold
        reached = [
            math.nan if threshold is None else r.reference_consistency >= threshold
            for r in self.results
        ]
        return {
            "model": self.params.model,
            "agents": self.params.agents,
            "box": self.params.box,
            **summarise([r.k_con for r in self.results]),
            "reached_reference": float(np.mean(reached)),
            "seconds": self.seconds,
        }

    def to_frame(self) -> pd.DataFrame:
        """One row per trial: the stream, the outcome and every parameter.

        ``k_con`` is a nullable integer column (``<NA>`` where censored).
        """
        import pandas as pd

        rows = pd.DataFrame(
            [
                {"trial": r.trial, "seed": self.seed, "model": self.params.model,
                 **r.outcome()}
                for r in self.results
            ]
        )  # fmt: skip
        rows["k_con"] = pd.array(rows["k_con"].tolist(), dtype="Int64")
        for name, value in columns(self.params, self.run).items():
            rows[name] = value
        return rows


def run_trials(
    params: AlignmentParams,
    run: RunParams | None = None,
    *,
    trials: int = 100,
    seed: int = 0,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> Trials:
    """Run ``trials`` independent trials on ``workers`` threads (default: all cores).

    Each trial has its own stream, so the results are bit-identical whatever
    ``workers`` is (see :func:`map_trials`), and trial ``i`` is
    ``run_trial(params, run, seed=seed, trial=i)`` bit for bit. In 2D the
    batch does once what is the same for every trial (the checks, the
    engine's records) and computes the final order parameters of many trials
    at once, after they have run.
    """
    check_int("trials", trials, minimum=1)
    check_int("seed", seed, minimum=0)
    run = RunParams() if run is None else run
    check_trials_memory(params, run, trials, workers)
    begin = time.perf_counter()

    if params.dim == 3:
        results = map_trials(lambda i: run_trial(params, run, seed=seed, trial=i), trials,
                             workers, progress)  # fmt: skip
    else:
        batch = _PaperTrials(params, run, seed)
        results = batch.results(map_trials(batch, trials, workers, progress))
    return Trials(params, run, seed, tuple(results), time.perf_counter() - begin)
