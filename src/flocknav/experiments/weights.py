"""Figures 5 and 6: the influence of the weights k_alpha and k_beta (paper 4.2.1)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from flocknav.experiments.common import (
    Outcome,
    Settings,
    k_con_arrays,
    paper_params,
    point_summaries,
    run_points,
)
from flocknav.params import RunParams

SATURATION_BAND = 0.05  # "none of the convergence times exceeds the optimal one by more than 5 %"


def saturation(values: Sequence[float], means: Sequence[float | None]) -> dict[str, Any]:
    """The optimum (smallest mean k_con) and the saturation point.

    The saturation point is the first value from which no mean exceeds the
    optimal mean by more than 5 %, as the paper defines it for Figure 5.
    """
    finite = [(v, m) for v, m in zip(values, means, strict=True) if m is not None]
    if not finite:
        return {"optimum": None, "optimum_mean": None, "saturation": None}
    best_v, best_m = min(finite, key=lambda vm: vm[1])
    limit = best_m * (1 + SATURATION_BAND)
    sat = None
    for j, (v, _) in enumerate(finite):
        if all(m <= limit for _, m in finite[j:]):
            sat = v
            break
    return {"optimum": best_v, "optimum_mean": best_m, "saturation": sat, "band": [best_m, limit]}


def run_fig5(settings: Settings) -> Outcome:
    """k_beta = 1, k_alpha = 1 .. 100."""
    import matplotlib.pyplot as plt

    from flocknav.plots import sweep

    values = [1, 2, 5, 10, 20, 50, 100] if settings.quick else list(range(1, 101))
    trials = settings.count(100, 8)
    points = [paper_params(k_alpha=float(v), k_beta=1.0) for v in values]
    frame = run_points(points, RunParams(), trials, settings, [{"k_alpha": v} for v in values])
    rows = point_summaries(frame, ["k_alpha", "k_beta"])
    found = saturation(values, [r["mean"] for r in rows])
    fig, ax = plt.subplots(figsize=(7, 4.5))
    sweep(values, k_con_arrays(frame), xlabel="k_alpha (k_beta = 1)", ax=ax)
    if found["optimum"] is not None:
        ax.axhline(found["band"][0], color="red", ls="--", lw=0.8)
        ax.axhline(found["band"][1], color="red", ls=":", lw=0.8)
        ax.scatter(
            [found["optimum"]],
            [found["optimum_mean"]],
            color="red",
            zorder=3,
            label=f"optimum k_alpha = {found['optimum']}",
        )
        if found["saturation"] is not None:
            sat_mean = next(r["mean"] for r in rows if r["k_alpha"] == found["saturation"])
            ax.scatter(
                [found["saturation"]],
                [sat_mean],
                color="blue",
                zorder=3,
                label=f"saturation k_alpha = {found['saturation']}",
            )
        ax.legend(fontsize="small")
    ax.set_xscale("log")
    return Outcome("fig5", frame, {"points": rows, **found}, fig)


def run_fig6(settings: Settings) -> Outcome:
    """A grid of k_alpha and k_beta: (a) k_beta absolute, (b) k_beta relative to k_alpha."""
    import matplotlib.pyplot as plt

    from flocknav.plots import sweep

    if settings.quick:
        alphas, absolute, relative = [1, 10, 50], [0.5, 1, 5], [0.5, 1, 4]
    else:
        alphas = [1, 2, 5, 10, 20, 50, 100]
        absolute = [0.2, 0.5, 1, 2, 5, 10]
        relative = [0.1, 0.25, 0.5, 1, 2, 4]
    trials = settings.count(100, 6)
    run = RunParams(max_steps=5000)  # k_beta >> k_alpha barely converges: cap the cost
    labels, points = [], []
    for panel, betas in (("a", absolute), ("b", relative)):
        for b in betas:
            for a in alphas:
                k_beta = b if panel == "a" else b * a
                labels.append(
                    {"panel": panel, "k_alpha": a, "k_beta_value": b, "k_beta_abs": k_beta}
                )
                points.append(paper_params(k_alpha=float(a), k_beta=float(k_beta)))
    frame = run_points(points, run, trials, settings, labels)
    rows = point_summaries(frame, ["panel", "k_alpha", "k_beta_value", "k_beta_abs"])
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8), sharey=True)
    arrays = k_con_arrays(frame)
    summary: dict[str, Any] = {"points": rows, "max_steps": run.max_steps}
    for ax, panel, betas in ((axes[0], "a", absolute), (axes[1], "b", relative)):
        for b in betas:
            idx = [
                j
                for j, lab in enumerate(labels)
                if lab["panel"] == panel and lab["k_beta_value"] == b
            ]
            name = f"k_beta = {b:g}" if panel == "a" else f"k_beta = {b:g} k_alpha"
            sweep(alphas, [arrays[j] for j in idx], label=name, xlabel="k_alpha", ax=ax)
        ax.set_xscale("log")
        ax.set_title(f"({panel}) k_beta {'absolute' if panel == 'a' else 'relative to k_alpha'}")
        chosen = [r for r in rows if r["panel"] == panel and r["mean"] is not None]
        best = min(chosen, key=lambda r: r["mean"]) if chosen else None
        summary[f"optimum_{panel}"] = (
            None
            if best is None
            else {"k_alpha": best["k_alpha"], "k_beta": best["k_beta_abs"], "mean": best["mean"]}
        )
    return Outcome("fig6", frame, summary, fig)
