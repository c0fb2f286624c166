"""Figures 9 and 10: flocking navigation and obstacle avoidance (paper 4.3)."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import numpy as np

from flocknav.experiments.common import Outcome, Settings
from flocknav.navigation import (
    Flights,
    FlockingParams,
    avoidance_scenario,
    navigation_scenario,
    run_flights,
)


def _frame(flights: Flights, **labels: Any) -> Any:
    frame = flights.to_frame()
    for k, v in labels.items():
        frame.insert(0, k, v)
    return frame


def _draw(flights: Flights, ax: Any, title: str) -> None:
    from flocknav.plots import trajectories

    r = flights.results[0]
    rec = r.recording
    assert rec is not None
    informed = np.arange(flights.params.agents) < flights.params.informed
    trajectories(
        rec.positions,
        informed=informed,
        following=r.following,
        path=flights.scenario.path,
        obstacles=flights.scenario.obstacles,
        ax=ax,
    )
    ax.set_title(title)


def run_fig9(settings: Settings) -> Outcome:
    """k_alpha = 50 with k_beta = 1 and 16: who follows the rectangle."""
    import matplotlib.pyplot as plt
    import pandas as pd

    trials = settings.count(10, 3)
    fig, axes = plt.subplots(1, 2, figsize=(13, 5))
    frames, summary = [], {}
    for ax, kb in zip(axes, (1.0, 16.0), strict=True):
        flights = run_flights(
            FlockingParams(k_beta=kb),
            navigation_scenario(),
            trials=trials,
            seed=settings.seed,
            workers=settings.workers,
            record_every=1,
        )
        s = flights.summary()
        summary[f"k_beta={kb:g}"] = {
            k: s[k] for k in ("trials", "followers_mean", "followers_min", "followers_max")
        }
        frames.append(_frame(flights, k_beta_value=kb))
        _draw(flights, ax, f"k_beta = {kb:g}: {s['followers_mean']:.2f} followers of 14 (mean)")
    summary["followers_mean"] = {k.split("=")[1]: v["followers_mean"] for k, v in summary.items()}
    summary["params"] = asdict(FlockingParams())
    return Outcome("fig9", pd.concat(frames, ignore_index=True), summary, fig)


def run_fig10(settings: Settings) -> Outcome:
    """The wall at x = 13 with and without layer regulation."""
    import matplotlib.pyplot as plt
    import pandas as pd

    trials = settings.count(10, 3)
    fig, axes = plt.subplots(1, 2, figsize=(11, 6))
    frames, summary = [], {}
    for ax, regulation in zip(axes, (True, False), strict=True):
        flights = run_flights(
            FlockingParams(regulation=regulation),
            avoidance_scenario(),
            trials=trials,
            seed=settings.seed,
            workers=settings.workers,
            record_every=1,
        )
        s = flights.summary()
        key = "on" if regulation else "off"
        summary[key] = {
            "trials": s["trials"],
            "dis": s["dis_mean"],
            "closest_approach": s["closest_approach_min"],
            "crossed": s["crossed"],
            "collisions": s["collisions"],
        }
        frames.append(_frame(flights))
        _draw(flights, ax, f"regulation {key}: Dis = {s['dis_mean']:.3f}")
    summary["dis"] = {k: summary[k]["dis"] for k in ("on", "off")}
    summary["closest_approach"] = {k: summary[k]["closest_approach"] for k in ("on", "off")}
    return Outcome("fig10", pd.concat(frames, ignore_index=True), summary, fig)
