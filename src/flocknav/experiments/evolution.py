"""Figures 3 and 4: one WVEM flock from disorder to alignment (paper section 4.1)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from flocknav.experiments.common import Outcome, Settings, paper_params
from flocknav.params import AlignmentParams, RunParams, columns
from flocknav.simulate import Recording, Series, TrialResult, run_trial
from flocknav.state import wrap_angle

if TYPE_CHECKING:
    import pandas as pd


def _record(settings: Settings) -> tuple[AlignmentParams, TrialResult, Recording, Series]:
    """Trial 0 of the paper's WVEM set-up, recorded at every step."""
    params = paper_params()
    r = run_trial(
        params, RunParams(record_series=True, record_every=1), seed=settings.seed, trial=0
    )
    assert r.recording is not None and r.series is not None
    return params, r, r.recording, r.series


def _columns(params: AlignmentParams, seed: int) -> dict[str, Any]:
    """The columns every row shares: the trial's stream and every parameter."""
    return {"trial": 0, "seed": seed, **columns(params)}


def _snapshot_table(
    params: AlignmentParams, rec: Recording, picks: list[int], seed: int
) -> pd.DataFrame:
    """Figure 3's data: one row per drone at each snapshot step shown."""
    import pandas as pd

    n = rec.headings.shape[1]
    rows = np.searchsorted(rec.steps, picks)
    return pd.DataFrame(
        {
            "step": np.repeat(rec.steps[rows], n),
            "drone": np.tile(np.arange(n), len(picks)),
            "x": rec.positions[rows, :, 0].ravel(),
            "y": rec.positions[rows, :, 1].ravel(),
            "heading": rec.headings[rows].ravel(),
            "layer": rec.layers[rows].ravel(),
            **_columns(params, seed),
        }
    )


def _deviation_table(
    params: AlignmentParams, rec: Recording, series: Series, seed: int
) -> pd.DataFrame:
    """Figure 4's data: one row per drone and step, its deviation from the reference.

    ``deviation`` is |wrap(theta_i - theta_d)|, what the figure draws;
    ``consistency`` is Deg(k) of the step (the inset), the same on every row
    of a step.
    """
    import pandas as pd

    s, n = rec.headings.shape
    deviation = np.abs(wrap_angle(rec.headings - params.reference))
    return pd.DataFrame(
        {
            "step": np.repeat(rec.steps, n),
            "drone": np.tile(np.arange(n), s),
            "alpha": np.tile(rec.layers[0] == 1, s),
            "deviation": deviation.ravel(),
            "consistency": np.repeat(series.consistency[rec.steps], n),
            **_columns(params, seed),
        }
    )


def run_fig3(settings: Settings) -> Outcome:
    """Snapshots of the flock coloured by layer at four steps up to convergence."""
    import matplotlib.pyplot as plt

    from flocknav.plots import snapshot

    params, r, rec, _ = _record(settings)
    last = int(rec.steps[-1])
    picks = sorted({0, last // 8, last // 3, last})
    fig, axes = plt.subplots(1, len(picks), figsize=(4.2 * len(picks), 4.4))
    for ax, k in zip(np.atleast_1d(axes), picks, strict=True):
        snapshot(
            rec.positions[k],
            rec.headings[k],
            rec.layers[k],
            box=params.box,
            radius=params.radius,
            title=f"k = {k}",
            ax=ax,
        )
    summary: dict[str, Any] = {"k_con": r.k_con, "steps": r.steps, "snapshots": picks}
    summary["layer_counts"] = {
        str(k): dict(
            zip(
                ("alpha", "beta", "gamma"),
                np.bincount(rec.layers[k], minlength=4)[1:].tolist(),
                strict=True,
            )
        )
        for k in picks
    }
    return Outcome("fig3", _snapshot_table(params, rec, picks, settings.seed), summary, fig)


def run_fig4(settings: Settings) -> Outcome:
    """Each drone's deviation from pi/4 over time, Deg(k) as an inset."""
    import matplotlib.pyplot as plt

    from flocknav.plots import deviation

    params, r, rec, series = _record(settings)
    fig, ax = plt.subplots(figsize=(7, 5))
    deviation(
        rec.steps,
        rec.headings,
        params.reference,
        alpha=rec.layers[0] == 1,
        consistency=series.consistency,
        ax=ax,
    )
    ax.set_title(f"WVEM, N = {params.agents}: k_con = {r.k_con}")
    summary = {
        "k_con": r.k_con,
        "steps": r.steps,
        "final_consistency": float(series.consistency[-1]),
    }
    return Outcome("fig4", _deviation_table(params, rec, series, settings.seed), summary, fig)
