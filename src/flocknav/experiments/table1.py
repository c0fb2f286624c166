"""Table 1: VEM, VEM-alpha and WVEM at three flock sizes (paper section 4.1)."""

from __future__ import annotations

from typing import Any

import numpy as np

from flocknav.experiments.common import Outcome, Settings, paper_params, point_summaries, run_points
from flocknav.params import MODELS, AlignmentParams, RunParams

SIZES = ((101, 4.962), (201, 7.0), (501, 11.051))

# The paper's Table 1: mean, 25th, 50th, 75th percentile of k_con.
PAPER: dict[tuple[int, str], tuple[float, float, float, float]] = {
    (101, "vem"): (84.13, 55.00, 81.00, 105.50),
    (101, "vem-alpha"): (568.39, 362.50, 542.50, 741.00),
    (101, "wvem"): (113.70, 83.50, 97.00, 122.00),
    (201, "vem"): (153.74, 104.00, 135.50, 193.50),
    (201, "vem-alpha"): (1236.60, 701.50, 969.00, 1489.50),
    (201, "wvem"): (238.57, 152.50, 185.50, 301.50),
    (501, "vem"): (296.30, 204.50, 282.50, 357.00),
    (501, "vem-alpha"): (4097.30, 1550.50, 3157.00, 4333.00),
    (501, "wvem"): (662.36, 370.50, 656.00, 757.00),
}


def run(settings: Settings) -> Outcome:
    """Every model at every size; 100 trials a cell (quick: 10)."""
    trials = settings.count(100, 10)
    points: list[AlignmentParams] = []
    for n, box in SIZES:
        for model in MODELS:
            base = paper_params(agents=n, box=box)
            points.append(
                base if model == "wvem" else AlignmentParams.for_model(model, agents=n, box=box)
            )
    frame = run_points(points, RunParams(), trials, settings)
    rows = point_summaries(frame, ["agents", "box", "model"])
    summary = [
        {
            k: r[k]
            for k in (
                "agents",
                "box",
                "model",
                "trials",
                "converged_fraction",
                "mean",
                "p25",
                "p50",
                "p75",
            )
        }
        | {"reached_reference": float(g["reference_consistency"].ge(g["threshold"]).mean())}
        for r, (_, g) in zip(rows, frame.groupby("point", sort=True), strict=True)
    ]
    return Outcome("table1", frame, summary, _figure(summary), _notes(summary))


def comparison(summary: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Our rows beside the paper's, with the ratio of the means."""
    out = []
    for row in summary:
        paper = PAPER[(row["agents"], row["model"])]
        ratio = row["mean"] / paper[0] if row["mean"] is not None else None
        out.append(
            {
                **row,
                "paper_mean": paper[0],
                "paper_p25": paper[1],
                "paper_p50": paper[2],
                "paper_p75": paper[3],
                "ratio": ratio,
            }
        )
    return out


def _notes(summary: list[dict[str, Any]]) -> list[str]:
    rows = comparison(summary)
    ratios = [r["ratio"] for r in rows if r["ratio"] is not None]
    vem = [r for r in rows if r["model"] == "vem"]
    return [
        f"Mean k_con is {min(ratios):.2f} to {max(ratios):.2f} times the paper's.",
        "VEM reaches the reference in "
        f"{100 * max(r['reached_reference'] for r in vem):.0f}% of trials at most (the paper: no).",
    ]


def _figure(summary: list[dict[str, Any]]) -> Any:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    width = 0.13
    for m, model in enumerate(MODELS):
        rows = [r for r in summary if r["model"] == model]
        x = np.arange(len(rows)) + (m - 1) * 2.2 * width
        ours = [r["mean"] or np.nan for r in rows]
        paper = [PAPER[(r["agents"], model)][0] for r in rows]
        ax.bar(x - width / 2, ours, width, label=f"{model} (flocknav)")
        ax.bar(x + width / 2, paper, width, label=f"{model} (paper)", alpha=0.5, hatch="//")
    ax.set_xticks(np.arange(len(SIZES)), [f"N = {n}, L = {b:g}" for n, b in SIZES])
    ax.set_yscale("log")
    ax.set_ylabel("mean convergence time k_con")
    ax.set_title("Table 1: alignment performance of each model")
    ax.legend(fontsize="x-small", ncol=3)
    return fig
