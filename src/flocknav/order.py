"""Steady-state runs and the order parameter: phi, its error, susceptibility and Binder cumulant.

A steady-state run (docs/physics.md) discards a transient of ``transient``
steps, then samples the polarisation phi(k) every ``every`` steps for
``steps`` steps (at k = transient, transient + every, ... < transient +
steps); nothing stops it early. Over ``trials`` independent trials of one
parameter set (a *point*):

* ``phi_mean``: the mean over trials of each trial's time average of phi;
* ``phi_sem``: the standard deviation of those trial averages / sqrt(trials)
  (None for one trial);
* ``susceptibility`` chi = N (<phi^2> - <phi>^2) and the Binder cumulant
  G = 1 - <phi^4> / (3 <phi^2>^2), with <.> over all samples of all trials.

>>> import flocknav as fn
>>> point = run_order(fn.AlignmentParams(agents=40, box=3.16, informed=0, noise=1.0,
...                   k_alpha=1, k_beta=1), transient=50, steps=100, trials=2)
>>> 0.0 <= point.phi_mean <= 1.0, point.samples
(True, 100)
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from flocknav.params import (
    MAX_INT,
    MAX_MAGNITUDE,
    AlignmentParams,
    RunParams,
    check_int,
    check_real,
    columns,
)
from flocknav.simulate import advance, map_trials, trial_seed
from flocknav.state import initial_state

if TYPE_CHECKING:
    import pandas as pd


def moments(phi: np.ndarray) -> np.ndarray:
    """Time averages of phi, phi^2 and phi^4 of one trial's samples, as float64 (3,)."""
    phi = np.asarray(phi, dtype=float)
    if phi.size == 0:
        raise ValueError("phi: got no samples, need >= 1")
    if not np.isfinite(phi).all():
        raise ValueError("phi: got a value that is not finite, need finite samples")
    return np.array([phi.mean(), (phi**2).mean(), (phi**4).mean()])


def observables(trial_moments: np.ndarray, agents: int) -> dict[str, float | None]:
    """phi_mean, phi_sem, susceptibility and Binder cumulant from per-trial moments (T, 3).

    Every trial has the same number of samples, so the averages over all
    samples of all trials are the means of the trials' averages.

    >>> observables(np.array([[0.5, 0.25, 0.0625]] * 3), agents=100)
    {'phi_mean': 0.5, 'phi_sem': 0.0, 'susceptibility': 0.0, 'binder': 0.6666666666666667}
    """
    m = np.asarray(trial_moments, dtype=float)
    if m.ndim != 2 or m.shape[1] != 3 or m.shape[0] == 0:
        raise ValueError(f"trial_moments: got shape {m.shape}, must be (trials >= 1, 3)")
    check_int("agents", agents, minimum=1)
    phi, phi2, phi4 = m.mean(axis=0)
    sem = float(m[:, 0].std(ddof=1) / math.sqrt(len(m))) if len(m) > 1 else None
    # A flock that never moves off phi = 0 has <phi^2> = 0: its cumulant is
    # undefined. (<phi^4> / <phi^2> first: <phi^2>^2 of a tiny phi underflows.)
    binder = float(1.0 - phi4 / phi2 / (3.0 * phi2)) if phi2 > 0.0 else math.nan
    return {
        "phi_mean": float(phi),
        "phi_sem": sem,
        # (Clamped at 0: a constant phi's rounding can make the variance -1e-17.)
        "susceptibility": float(agents * max(phi2 - phi * phi, 0.0)),
        "binder": binder,
    }


@dataclass(frozen=True, eq=False)
class OrderPoint:
    """The steady state of one parameter set over ``trials`` trials.

    Attributes:
        params: the model.
        transient, steps, every: the run (see the module docstring).
        seed: the root seed (trial i uses stream ``trial_seed(seed, i)``).
        moments: float64 (trials, 3), each trial's time averages of phi,
            phi^2 and phi^4.
        seconds: wall time.
    """

    params: AlignmentParams
    transient: int
    steps: int
    every: int
    seed: int
    moments: np.ndarray
    seconds: float

    # The columns of a trial's row in every table (``--out``, sweeps): the
    # columns of ``moments``, and the fields of the run (their types give the
    # columns' types).
    MOMENTS: ClassVar[tuple[str, ...]] = ("phi", "phi2", "phi4")
    RUN: ClassVar[tuple[str, ...]] = ("transient", "steps", "every")

    @property
    def samples(self) -> int:
        """Samples of phi per trial."""
        return len(range(0, self.steps, self.every))

    @functools.cached_property
    def observables(self) -> dict[str, float | None]:
        """phi_mean, phi_sem, susceptibility and binder of the point (:func:`observables`)."""
        return observables(self.moments, self.params.agents)

    def summary(self) -> dict[str, Any]:
        """noise, density, agents, box, phi_mean, phi_sem, susceptibility, binder."""
        return {
            "noise": self.params.noise,
            "density": self.params.density,
            "agents": self.params.agents,
            "box": self.params.box,
            **self.observables,
        }

    @property
    def phi_mean(self) -> float:
        return float(self.observables["phi_mean"])  # type: ignore[arg-type]

    @property
    def phi_sem(self) -> float | None:
        return self.observables["phi_sem"]

    @property
    def susceptibility(self) -> float:
        return float(self.observables["susceptibility"])  # type: ignore[arg-type]

    @property
    def binder(self) -> float:
        return float(self.observables["binder"])  # type: ignore[arg-type]

    def to_frame(self) -> pd.DataFrame:
        """One row per trial: stream, its time averages of phi, phi^2, phi^4, every parameter."""
        import pandas as pd

        rows = pd.DataFrame(
            {
                "trial": np.arange(len(self.moments)),
                "seed": self.seed,
                "model": self.params.model,
                "density": self.params.density,
                **{name: self.moments[:, j] for j, name in enumerate(self.MOMENTS)},
            }
        )
        for name, value in {
            **columns(self.params),
            **{name: getattr(self, name) for name in self.RUN},
        }.items():
            rows[name] = value
        return rows


def check_order_run(transient: int, steps: int, every: int) -> None:
    """Refuse a steady-state run that is not one (in one line)."""
    check_int("transient", transient, minimum=0)
    check_int("steps", steps, minimum=1)
    check_int("every", every, minimum=1)
    if transient + steps > MAX_INT:
        raise ValueError(
            f"steps: got transient {transient} + steps {steps}, must add up to <= {MAX_INT}"
        )


def check_order_memory(
    params: AlignmentParams, transient: int, steps: int, workers: int | None, trials: int = 1
) -> None:
    """Refuse, in one line, a steady-state run that cannot fit in the memory available.

    Each running trial keeps phi of every step (8 bytes a step) besides its state.
    """
    import os

    from flocknav.resources import check_memory
    from flocknav.simulate import check_trials_memory

    check_trials_memory(params, RunParams(threshold=None, max_steps=transient + steps), 1, workers)
    running = min((os.cpu_count() or 1) if workers is None else workers, trials)
    check_memory(
        f"--transient {transient} + --steps {steps} on {running} worker(s)",
        8.0 * (transient + steps + 1) * running,
    )


def trial_moments(
    params: AlignmentParams, transient: int, steps: int, every: int, seed: int, trial: int
) -> np.ndarray:
    """One steady-state trial from the paper's initial condition: its phi moments (3,)."""
    rng = np.random.default_rng(trial_seed(seed, trial))
    state = initial_state(params, rng)
    run = RunParams(threshold=None, max_steps=transient + steps - 1)
    phi = advance(params, run, state, rng, phi_only=True)[4]
    return moments(phi[transient::every])


def run_order(
    params: AlignmentParams,
    *,
    transient: int = 1000,
    steps: int = 1000,
    every: int = 1,
    trials: int = 10,
    seed: int = 0,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> OrderPoint:
    """The steady state of ``params`` over ``trials`` trials (see the module docstring)."""
    if not isinstance(params, AlignmentParams):
        raise ValueError(f"params: got {params!r}, must be an AlignmentParams")
    check_order_run(transient, steps, every)
    check_int("trials", trials, minimum=1)
    check_int("seed", seed, minimum=0)
    check_order_memory(params, transient, steps, workers, trials)
    begin = time.perf_counter()
    rows = map_trials(
        lambda i: trial_moments(params, transient, steps, every, seed, i),
        trials, workers, progress,
    )  # fmt: skip
    return OrderPoint(params, transient, steps, every, seed, np.array(rows),
                      time.perf_counter() - begin)  # fmt: skip


def grid_points(
    params: AlignmentParams, noises: Sequence[float], densities: Sequence[float] | None
) -> list[AlignmentParams]:
    """The parameter sets of a curve: every noise (and density: the box for N at it) in turn.

    Without densities every point keeps ``params.box``; with them, the box is
    sqrt(N / density) (3D: the cube root) exactly (not rounded), so a point's
    density is the one asked for.
    """
    etas = _values("noise", noises)
    boxes = [params.box]
    if densities is not None:
        boxes = [box_at(params.agents, density, params.dim)
                 for density in _values("density", densities, positive=True)]  # fmt: skip
    return [replace(params, noise=eta, box=box) for box in boxes for eta in etas]


def box_at(agents: int, density: float, dim: int = 2) -> float:
    """The side sqrt(N / density) (3D: the cube root) of the box of ``agents`` drones at
    ``density``, unrounded.

    (:func:`flocknav.box_for_density` rounds it to the paper's sizes.)
    """
    check_real("density", density, gt=0.0)
    side = math.sqrt(agents / density) if dim == 2 else (agents / density) ** (1.0 / 3.0)
    if not 0.0 < side <= MAX_MAGNITUDE:
        formula = "sqrt(N / density)" if dim == 2 else "(N / density)^(1/3)"
        raise ValueError(
            f"density: got {density!r}, which makes the box side {formula} = {side:g} "
            f"(N = {agents}); it must come out in (0, {MAX_MAGNITUDE:g}]"
        )
    return side


def _values(name: str, values: Any, positive: bool = False) -> list[float]:
    """Distinct real numbers >= 0 (``positive``: > 0) from a sequence, an iterator or an
    array, refused in one line."""
    try:
        out = [float(v) for v in np.atleast_1d(np.asarray(list(values), dtype=float))]
    except (TypeError, ValueError):
        raise ValueError(f"{name}: got {values!r}, must be a list of numbers") from None
    if not out:
        raise ValueError(f"{name}: got no values, need >= 1")
    for v in out:
        if positive:
            check_real(name, v, gt=0.0)
        else:
            check_real(name, v, ge=0.0)
    repeated = sorted({v for v in out if out.count(v) > 1})
    if repeated:
        raise ValueError(f"{name}: got {repeated[0]:g} more than once; each value must be new")
    return out


def run_curve(
    points: Sequence[AlignmentParams],
    *,
    transient: int = 1000,
    steps: int = 1000,
    every: int = 1,
    trials: int = 10,
    seed: int = 0,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
    done: Callable[[OrderPoint], None] | None = None,
) -> list[OrderPoint]:
    """:func:`run_order` of every point, with the same trial streams (common random numbers).

    ``progress(done)`` counts trials over the whole curve; ``done(point)``,
    if given, receives each point as soon as it is finished (so that a caller
    can keep it, whatever happens to the rest of the curve).
    """
    points = list(points)
    if not points:
        raise ValueError("points: got none, need >= 1")
    out: list[OrderPoint] = []
    for k, point in enumerate(points):
        offset = k * trials

        def tick(done: int, offset: int = offset) -> None:
            if progress:
                progress(offset + done)

        result = run_order(point, transient=transient, steps=steps, every=every,
                           trials=trials, seed=seed, workers=workers, progress=tick)  # fmt: skip
        out.append(result)
        if done is not None:
            done(result)
    return out


def summarise_table(rows: pd.DataFrame) -> list[dict[str, Any]]:
    """Each point's observables from a table of trial rows (a sweep of kind ``order``, or
    ``flocknav order --out``): one dict per ``point``, with its noise, density, agents,
    box, phi_mean, phi_sem, susceptibility and binder. Failed rows are left out.
    """
    if "status" in rows:
        rows = rows[rows["status"] == "ok"]
    out = []
    for point, group in rows.groupby("point", sort=True):
        first = group.iloc[0]
        agents = int(first["agents"])
        out.append({
            "point": int(str(point)),
            "noise": float(first["noise"]),
            "density": agents / float(first["box"]) ** 2,
            "agents": agents,
            "box": float(first["box"]),
            **observables(group[["phi", "phi2", "phi4"]].to_numpy(dtype=float), agents),
        })  # fmt: skip
    return out
