"""Beyond the paper: Table 1 and Figure 8 in three dimensions (docs/3d.md).

* ``3d-table1``: VEM, VEM-alpha and WVEM at N = 101, 201 and 501 in the
  periodic cube at the 3D density rho3 = 3.0766, which gives each drone the
  expected neighbour count of the paper's 2D density 4.102 at r = 1
  (12.887). Beside each row, the paper's 2D value and the ratio.
* ``3d-radius``: Figure 8's sweep of the interaction radius (runs capped at
  1,000 steps, a censored run counted as 1,000 for the choice of the
  optimum) for WVEM at N = 201 in the cube at rho3; the optimum is compared
  with the 2D one at equal expected neighbour count.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flocknav.experiments.common import (
    Outcome,
    Settings,
    k_con_arrays,
    paper_params,
    point_summaries,
    run_points,
)
from flocknav.experiments.radius import K_MAX
from flocknav.experiments.table1 import PAPER
from flocknav.params import DENSITY_3D, MODELS, PAPER_DENSITY, AlignmentParams, RunParams
from flocknav.params import box_for_density as side

SIZES = (101, 201, 501)
# Figure 8's optimum in 2D (README, seed 0, 100 trials a radius), and its neighbour count.
OPTIMAL_RADIUS_2D = 1.6


def neighbours_expected(radius: float, dim: int) -> float:
    """The expected neighbour count rho V(r) at the paper's density (2D) or rho3 (3D)."""
    if dim == 2:
        return PAPER_DENSITY * math.pi * radius**2
    return DENSITY_3D * 4.0 / 3.0 * math.pi * radius**3


def run_3d_table1(settings: Settings) -> Outcome:
    """Every model at every size in the cube at rho3; 100 trials a cell (quick: 10)."""
    trials = settings.count(100, 10)
    points: list[AlignmentParams] = []
    for n in SIZES:
        box = side(n, dim=3)
        for model in MODELS:
            points.append(AlignmentParams.for_model(model, agents=n, box=box, dim=3))
    frame = run_points(points, RunParams(), trials, settings)
    rows = point_summaries(frame, ["agents", "box", "model"])
    summary = []
    for r in rows:
        paper = PAPER[(r["agents"], r["model"])]
        keys = ("agents", "box", "model", "trials", "converged_fraction", "mean", "p25", "p50",
                "p75", "mean_capped")  # fmt: skip
        summary.append({k: r[k] for k in keys} | {
            "paper_2d_mean": paper[0],
            "ratio_to_2d": r["mean"] / paper[0] if r["mean"] is not None else None,
        })  # fmt: skip
    return Outcome("3d-table1", frame, summary, _table_figure(summary))


def _table_figure(summary: list[dict[str, Any]]) -> Any:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    width = 0.13
    for m, model in enumerate(MODELS):
        rows = [r for r in summary if r["model"] == model]
        x = np.arange(len(rows)) + (m - 1) * 2.2 * width
        ax.bar(x - width / 2, [r["mean"] or np.nan for r in rows], width, label=f"{model} (3D)")
        ax.bar(x + width / 2, [r["paper_2d_mean"] for r in rows], width, alpha=0.5, hatch="//",
               label=f"{model} (paper, 2D)")  # fmt: skip
    ax.set_xticks(np.arange(len(SIZES)), [f"N = {n}, L = {side(n, dim=3):g}" for n in SIZES])
    ax.set_yscale("log")
    ax.set_ylabel("mean convergence time k_con")
    ax.set_title(f"Table 1 in 3D (rho3 = {DENSITY_3D:g}) against the paper's 2D values")
    ax.legend(fontsize="x-small", ncol=3)
    return fig


def run_3d_radius(settings: Settings) -> Outcome:
    """WVEM's mean k_con against r from 0.1 to 3.5 in the cube, runs capped at 1,000 steps."""
    import matplotlib.pyplot as plt

    from flocknav.plots import sweep

    step = 0.4 if settings.quick else 0.1
    start = 0.2 if settings.quick else 0.1
    radii = [round(float(r), 2) for r in np.arange(start, 3.5 + 1e-9, step)]
    trials = settings.count(100, 8)
    box = side(201, dim=3)
    points = [paper_params(radius=r, box=box, dim=3) for r in radii]
    frame = run_points(points, RunParams(max_steps=K_MAX), trials, settings,
                       [{"radius_value": r} for r in radii])  # fmt: skip
    rows = point_summaries(frame, ["radius"])
    best = min(rows, key=lambda r: r["mean_capped"])
    count_2d = neighbours_expected(OPTIMAL_RADIUS_2D, 2)
    equal_count = (count_2d / (DENSITY_3D * 4.0 / 3.0 * math.pi)) ** (1.0 / 3.0)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    sweep(radii, k_con_arrays(frame), label="mean over converged trials", xlabel="radius r", ax=ax)
    ax.plot(radii, [r["mean_capped"] for r in rows], "k--", lw=0.8,
            label=f"mean with censored runs counted as {K_MAX}")  # fmt: skip
    ax.axvline(best["radius"], color="red", lw=0.8, label=f"optimal r = {best['radius']:g}")
    ax.axvline(equal_count, color="grey", ls=":", lw=0.8,
               label=f"2D optimum's neighbour count: r = {equal_count:.2f}")  # fmt: skip
    ax.set_title(f"Figure 8 in 3D: WVEM, N = 201, L = {box:g}")
    ax.legend(fontsize="small")
    summary = {
        "points": rows,
        "optimal_radius": best["radius"],
        "optimal_neighbours": neighbours_expected(best["radius"], 3),
        "k_max": K_MAX,
        "optimal_radius_2d": OPTIMAL_RADIUS_2D,
        "optimal_neighbours_2d": count_2d,
        "equal_count_radius": equal_count,
        "box": box,
        "optimal_radius_rule": "smallest mean k_con with censored runs counted as k_max",
    }
    return Outcome("3d-radius", frame, summary, fig)


# 3d-avoid: a building (a vertical cylinder) in the flock's way, and its 2D twin (a disc).
BUILDING = ((13.0, 0.85), 1.5)  # centre (x, y) on the flock's line of flight, radius


def run_3d_avoid(settings: Settings) -> Outcome:
    """The flock flying east at a building, with and without layer regulation, in 3D and
    (for comparison) in 2D with a disc of the same centre and radius."""
    from dataclasses import replace

    import matplotlib.pyplot as plt
    import pandas as pd

    from flocknav.navigation import FlockingParams, avoidance_scenario, run_flights
    from flocknav.scenarios import Cylinder, Disc

    trials = settings.count(100, 3)
    (cx, cy), radius = BUILDING
    scenes = {
        3: replace(avoidance_scenario(dim=3), obstacles=(Cylinder((cx, cy), radius),)),
        2: replace(avoidance_scenario(), obstacles=(Disc((cx, cy), radius),)),
    }
    frames = []
    summary: dict[str, Any] = {"trials": trials, "building": {"center_xy": [cx, cy],
                               "radius": radius, "avoidance": "along the surface"}}  # fmt: skip
    for dim, scenario in scenes.items():
        for regulation in (True, False):
            params = FlockingParams(dim=dim, regulation=regulation)
            flights = run_flights(params, scenario, trials=trials, seed=settings.seed,
                                  workers=settings.workers)  # fmt: skip
            s = flights.summary()
            frame = flights.to_frame()
            frame["dim_value"], frame["regulation_value"] = dim, regulation
            frames.append(frame)
            summary[f"{dim}d-{'on' if regulation else 'off'}"] = {
                k: s[k]
                for k in (
                    "dis_mean",
                    "closest_approach_min",
                    "crossed",
                    "collisions",
                    "followers_mean",
                    "drone_collisions",
                )
            }
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    labels = ["2D on", "2D off", "3D on", "3D off"]
    keys = ["2d-on", "2d-off", "3d-on", "3d-off"]
    for ax, (column, title) in zip(axes, (("followers_mean", "followers at the end (of 14)"),
                                          ("closest_approach_min", "closest approach (min)"),
                                          ("crossed", "flights that reached the building")),
                                   strict=True):  # fmt: skip
        ax.bar(range(4), [summary[k][column] for k in keys], color=["C0", "C1", "C0", "C1"],
               alpha=0.9)  # fmt: skip
        ax.set_xticks(range(4), labels)
        ax.set_title(title, fontsize="medium")
        ax.axhline(0.0, color="black", lw=0.6)
    fig.suptitle(f"A building (cylinder r = {radius:g}) in the way: regulation on and off, 3D "
                 "against its 2D twin (a disc)")  # fmt: skip
    fig.tight_layout()
    return Outcome("3d-avoid", pd.concat(frames, ignore_index=True), summary, fig)


# 3d-kbeta: does k_beta still matter in 3D? k_alpha = 10 and k_gamma = 1 (the paper's WVEM),
# k_beta swept, at N = 201 in the plane (L = 7) and in the cube (rho3), the same trials each.
K_BETAS = (0.5, 1.0, 2.0, 3.0, 5.0, 7.0, 10.0, 20.0)
K_BETAS_QUICK = (1.0, 5.0, 20.0)
KBETA_MAX_STEPS = 5000  # k_beta >> k_alpha barely converges (Figure 6): cap the cost


def run_3d_kbeta(settings: Settings) -> Outcome:
    """WVEM's mean k_con against k_beta (k_alpha = 10, k_gamma = 1) in 2D and in 3D."""
    import matplotlib.pyplot as plt

    from flocknav.plots import sweep

    values = K_BETAS_QUICK if settings.quick else K_BETAS
    trials = settings.count(100, 6)
    boxes = {2: 7.0, 3: side(201, dim=3)}
    grid = [(d, b) for d in boxes for b in values]
    labels: list[dict[str, Any]] = [{"dim_value": d, "k_beta_value": b} for d, b in grid]
    points = [paper_params(k_beta=b, box=boxes[d], dim=d) for d, b in grid]
    frame = run_points(points, RunParams(max_steps=KBETA_MAX_STEPS), trials, settings, labels)
    rows = point_summaries(frame, ["dim", "k_beta"])
    arrays = k_con_arrays(frame)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    summary: dict[str, Any] = {"k_alpha": 10.0, "k_gamma": 1.0, "agents": 201, "trials": trials,
                               "max_steps": KBETA_MAX_STEPS, "boxes": boxes}  # fmt: skip
    for d in boxes:
        idx = [j for j, lab in enumerate(labels) if lab["dim_value"] == d]
        sweep(list(values), [arrays[j] for j in idx], label=f"{d}D (L = {boxes[d]:g})",
              xlabel="k_beta (k_alpha = 10, k_gamma = 1)", ax=ax)  # fmt: skip
        mine = [r for r in rows if r["dim"] == d]
        best = min(mine, key=lambda r: r["mean_capped"])
        flat = next((r for r in mine if r["k_beta"] == 1.0), None)  # beta weighted as gamma
        summary[f"{d}d"] = {
            "points": mine,
            "optimum": best["k_beta"],
            "optimum_mean": best["mean_capped"],
            "k_beta_1_mean": None if flat is None else flat["mean_capped"],
            "gain_over_k_beta_1": None if flat is None
            else 1.0 - best["mean_capped"] / flat["mean_capped"],
            "spread": max(r["mean_capped"] for r in mine) / best["mean_capped"],
        }  # fmt: skip
    ax.set_xscale("log")
    ax.set_title("Does k_beta still matter in 3D? WVEM, N = 201")
    ax.legend(fontsize="small")
    summary["mean_rule"] = f"mean k_con with runs censored at {KBETA_MAX_STEPS} counted as such"
    return Outcome("3d-kbeta", frame, summary, fig)
