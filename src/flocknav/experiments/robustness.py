"""Beyond the paper: does WVEM survive the real world? (docs/realworld.md).

WVEM against VEM-alpha (the same flocking algorithm with equal weights),
with the paper's flocking parameters and 15 drones, 100 flights a point:

* the navigation lap against message loss ``p_loss`` and radio ``delay``:
  followers at the end, and the path error (the mean distance of the flock's
  centroid to the path over the flight);
* the avoidance wall against the inertia bound ``a_max``: moves that ended
  in the wall (collisions), drone pairs closer than the safety distance, and
  Dis (eq. 24);
* the informed drone failing halfway round the lap (at half the median
  length of an ideal lap): what is left of the flock, the share of the
  live drones in its largest connected group at the end, and the path
  error over the 200 steps after the failure. (Followers, the informed drone's group, are 0 by
  definition once it has failed.)

Every point flies the same flights 0 .. n-1 of the seed (common random
numbers).
"""

from __future__ import annotations

import math
from dataclasses import fields, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from flocknav.experiments.common import Outcome, Settings
from flocknav.metrics import standard_error

if TYPE_CHECKING:
    import pandas as pd

    from flocknav.navigation import FlockingParams, Scenario

P_LOSS = (0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9)
DELAY = (0, 1, 2, 5, 10)
A_MAX = (math.inf, 0.05, 0.02, 0.01)
WINDOW = 200  # steps after the informed drone's failure over which the path error is taken
MODELS = ("wvem", "vem-alpha")


def _models() -> dict[str, FlockingParams]:
    from flocknav.navigation import FlockingParams

    return {"wvem": FlockingParams(),
            "vem-alpha": FlockingParams(k_alpha=1.0, k_beta=1.0, k_gamma=1.0)}  # fmt: skip


def radio_available() -> bool:
    """Whether the flights have the lossy, delayed radio (p_loss, delay)."""
    from flocknav.navigation import FlockingParams

    names = {f.name for f in fields(FlockingParams)}
    return {"p_loss", "delay"} <= names


def _fly(params: FlockingParams, scenario: Scenario, trials: int, settings: Settings,
         labels: dict[str, Any], after: int = 0) -> pd.DataFrame:  # fmt: skip
    """One row per flight with the path error: the mean |cross-track| over the flight, or
    with ``after`` over the ``WINDOW`` steps from it."""
    from flocknav.navigation import run_flights

    flights = run_flights(params, scenario, trials=trials, seed=settings.seed,
                          workers=settings.workers)  # fmt: skip
    frame = flights.to_frame()
    end = after + WINDOW if after else None
    frame["path_error"] = [float(np.mean(np.abs(r.series.cross_track[after:end])))
                           for r in flights.results]  # fmt: skip
    for key, value in labels.items():
        frame[key] = value
    return frame


def _point(frame: pd.DataFrame, columns: tuple[str, ...]) -> dict[str, Any]:
    out: dict[str, Any] = {"flights": len(frame)}
    for c in columns:
        v = frame[c].to_numpy(dtype=float)
        out[c] = float(v.mean())
        out[f"{c}_sem"] = standard_error(v)
    return out


def run_robustness(settings: Settings) -> Outcome:
    """WVEM and VEM-alpha against loss, delay, inertia and the informed drone failing."""
    import pandas as pd

    from flocknav.navigation import avoidance_scenario, fail_informed, navigation_scenario

    trials = settings.count(100, 4)
    models = _models()
    lap = navigation_scenario()
    wall = avoidance_scenario()
    frames: list[pd.DataFrame] = []
    summary: dict[str, Any] = {"flights": trials, "seed": settings.seed, "agents": 15}
    total = (len(P_LOSS) + len(DELAY) + len(A_MAX) + 2) * len(MODELS) * trials
    done = [0]

    def fly(params: Any, scenario: Any, labels: dict[str, Any], after: int = 0) -> Any:
        frame = _fly(params, scenario, trials, settings, labels, after)
        frames.append(frame)
        done[0] += trials
        if settings.progress:
            settings.progress(done[0], total)
        return frame

    sweeps: list[tuple[str, tuple[float, ...], Any, tuple[str, ...]]] = [
        ("a_max", A_MAX, wall, ("obstacle_collisions", "drone_collisions", "dis_0")),
    ]
    if radio_available():
        cols = ("followers", "path_error")
        sweeps = [("p_loss", P_LOSS, lap, cols), ("delay", DELAY, lap, cols), *sweeps]
    for name, values, scenario, columns in sweeps:
        summary[name] = {}
        for model, params in models.items():
            rows = []
            for value in values:
                change: dict[str, Any] = {name: value}
                frame = fly(replace(params, **change), scenario,
                            {"part": name, "name": model, "value": value})  # fmt: skip
                rows.append({"value": value, **_point(frame, columns)})
            summary[name][model] = rows
    # The informed drone fails halfway round an ideal lap.
    summary["failure"] = {}
    for model, params in models.items():
        ideal = fly(params, lap, {"part": "ideal", "name": model, "value": math.nan})
        half = int(np.median(ideal["steps"])) // 2
        scenario = replace(lap, failures=fail_informed(params, lap, half), swarm_metrics=True)
        frame = fly(params, scenario, {"part": "failure", "name": model, "value": half}, half)
        summary["failure"][model] = {
            "fail_step": half,
            "ideal": _point(ideal, ("followers", "path_error")),
            **_point(frame, ("connectivity", "cohesion", "path_error")),
        }
    table = pd.concat(frames, ignore_index=True)
    return Outcome("robustness", table, summary, _figure(summary))


def _figure(summary: dict[str, Any]) -> Any:
    import matplotlib.pyplot as plt

    panels = [("p_loss", "followers", "followers (of 14)"),
              ("delay", "followers", "followers (of 14)"),
              ("a_max", "drone_collisions", "drone pair-steps closer than safety"),
              ("p_loss", "path_error", "path error (centroid to path)"),
              ("delay", "path_error", "path error (centroid to path)"),
              ("a_max", "dis_0", "Dis (eq. 24)")]  # fmt: skip
    fig, axes = plt.subplots(2, 4, figsize=(17, 7))
    for ax, (name, column, ylabel) in zip(axes[:, :3].ravel(), panels, strict=True):
        if name not in summary:
            ax.set_axis_off()
            ax.text(0.5, 0.5, f"{name}: no radio conditions in this version", ha="center")
            continue
        for model in MODELS:
            rows = summary[name][model]
            labels = ["inf" if math.isinf(r["value"]) else f"{r['value']:g}" for r in rows]
            ax.errorbar(range(len(rows)), [r[column] for r in rows],
                        yerr=[r[f"{column}_sem"] for r in rows], marker="o", capsize=3,
                        label=model)  # fmt: skip
            ax.set_xticks(range(len(rows)), labels)
        ax.set_xlabel(name + (" (steps)" if name == "delay" else ""))
        ax.set_ylabel(ylabel)
        ax.legend(fontsize="small")
    fail = summary["failure"]
    last = (("connectivity", "largest live group at the end"),
            ("path_error", f"path error, {WINDOW} steps after the failure"))  # fmt: skip
    for ax, (column, ylabel) in zip(axes[:, 3], last, strict=True):
        ax.bar(range(len(MODELS)), [fail[m][column] for m in MODELS],
               yerr=[fail[m][f"{column}_sem"] for m in MODELS], capsize=3,
               color=["C0", "C1"])  # fmt: skip
        ax.set_xticks(range(len(MODELS)), list(MODELS))
        ax.set_ylabel(ylabel)
        ax.set_title("the informed drone fails halfway", fontsize="medium")
    fig.tight_layout()
    return fig
