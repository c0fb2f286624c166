"""Figures 7 and 8: the influence of the interaction radius (paper 4.2.2)."""

from __future__ import annotations

import numpy as np

from flocknav.experiments.common import (
    Outcome,
    Settings,
    k_con_arrays,
    paper_params,
    point_summaries,
    run_points,
)
from flocknav.params import RunParams
from flocknav.simulate import run_trial

K_MAX = 1000  # the paper's Figure 8 caps runs at 1000 steps


def run_fig7(settings: Settings) -> Outcome:
    """Snapshots after 1000 steps for r = 0.1, 0.2, 0.3: clusters, not one flock."""
    import matplotlib.pyplot as plt
    import pandas as pd

    from flocknav.neighbours import components, neighbours
    from flocknav.plots import snapshot

    radii = (0.1, 0.2, 0.3)
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.5))
    rows, summary = [], {}
    for ax, r in zip(axes, radii, strict=True):
        params = paper_params(radius=r)
        res = run_trial(params, RunParams(max_steps=K_MAX, record_every=K_MAX), seed=settings.seed)
        rec = res.recording
        assert rec is not None
        pos, th, lay = rec.positions[-1], rec.headings[-1], rec.layers[-1]
        snapshot(
            pos, th, lay, box=params.box, radius=r, title=f"r = {r:g}, k = {rec.steps[-1]}", ax=ax
        )
        clusters = int(components(*neighbours(pos, r, params.box)).max()) + 1
        aligned = int((np.abs(np.angle(np.exp(1j * (th - params.reference)))) < 0.05).sum())
        summary[f"r={r:g}"] = {
            "clusters": clusters,
            "aligned_with_alpha": aligned,
            "converged": res.converged,
        }
        rows.append(
            pd.DataFrame(
                {
                    "radius": r,
                    "drone": np.arange(pos.shape[0]),
                    "x": pos[:, 0],
                    "y": pos[:, 1],
                    "heading": th,
                    "layer": lay,
                    "step": int(rec.steps[-1]),
                    "trial": 0,
                }
            )
        )
    return Outcome("fig7", pd.concat(rows, ignore_index=True), summary, fig)


def run_fig8(settings: Settings) -> Outcome:
    """Mean k_con against r from 0.1 to 3.5, runs capped at 1000 steps."""
    import matplotlib.pyplot as plt

    from flocknav.plots import sweep

    step = 0.4 if settings.quick else 0.1
    radii = [
        round(float(r), 2) for r in np.arange(0.1 if not settings.quick else 0.2, 3.5 + 1e-9, step)
    ]
    trials = settings.count(100, 8)
    points = [paper_params(radius=r) for r in radii]
    frame = run_points(
        points, RunParams(max_steps=K_MAX), trials, settings, [{"radius_value": r} for r in radii]
    )
    rows = point_summaries(frame, ["radius"])
    best = min(rows, key=lambda r: r["mean_capped"])
    fig, ax = plt.subplots(figsize=(7, 4.5))
    sweep(radii, k_con_arrays(frame), label="mean over converged trials", xlabel="radius r", ax=ax)
    ax.plot(
        radii,
        [r["mean_capped"] for r in rows],
        "k--",
        lw=0.8,
        label=f"mean with censored runs counted as {K_MAX}",
    )
    ax.axvline(best["radius"], color="red", lw=0.8, label=f"optimal r = {best['radius']:g}")
    ax.legend(fontsize="small")
    summary = {
        "points": rows,
        "optimal_radius": best["radius"],
        "k_max": K_MAX,
        "optimal_radius_rule": "smallest mean k_con with censored runs counted as k_max",
    }
    return Outcome("fig8", frame, summary, fig)
