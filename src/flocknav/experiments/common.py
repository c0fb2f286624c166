"""What every experiment shares: the paper's settings, batch runs, outputs.

An experiment writes three files into its output folder, each atomically
(temporary file, then rename): ``NAME.parquet`` (the rows behind the figure:
for batches of trials one row per trial, with every parameter, the trial's
stream index and its results; for the single-trial Figures 3, 4 and 7, one
row per drone and step shown), ``NAME.json`` (the summary) and ``NAME.png``
(the figure).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flocknav.files import atomic
from flocknav.params import AlignmentParams, RunParams, columns
from flocknav.simulate import map_trials, run_trial, summarise

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure


@dataclass(frozen=True)
class Settings:
    """How much to run: the full variant reruns the paper, ``quick`` checks it runs.

    Attributes:
        quick: fewer trials and coarser grids (minutes for everything).
        trials: trials per point, overriding the variant's own count.
        seed: the root seed of every experiment; trial i of every point uses
            the stream ``SeedSequence(seed, spawn_key=(i,))``, so the points
            of a sweep share their initial conditions (common random numbers).
        workers: threads (default: all cores).
        progress: called with the number of finished trials of a batch.
    """

    quick: bool = False
    trials: int | None = None
    seed: int = 0
    workers: int | None = None
    progress: Callable[[int, int], None] | None = field(default=None, compare=False)

    def count(self, full: int, quick: int) -> int:
        if self.trials is not None:
            return self.trials
        return quick if self.quick else full


@dataclass(frozen=True, eq=False)
class Outcome:
    """What an experiment produced: its table, summary and figure."""

    name: str
    table: pd.DataFrame
    summary: Any
    figure: Figure
    notes: list[str] = field(default_factory=list)


def paper_params(**overrides: Any) -> AlignmentParams:
    """WVEM with the settings of the paper's section 4.1 (N = 201, L = 7)."""
    return AlignmentParams.for_model("wvem", **overrides)


def run_points(
    points: Sequence[AlignmentParams],
    run: RunParams,
    trials: int,
    settings: Settings,
    labels: Sequence[dict[str, Any]] | None = None,
) -> pd.DataFrame:
    """Run ``trials`` trials at every point, all on one pool; one row per trial.

    ``labels[j]`` adds columns to the rows of point j (e.g. the swept value).
    """
    import pandas as pd

    jobs = [(j, i) for j in range(len(points)) for i in range(trials)]

    def one(k: int) -> dict[str, Any]:
        j, i = jobs[k]
        r = run_trial(points[j], run, seed=settings.seed, trial=i)
        return {
            "point": j,
            **(labels[j] if labels else {}),
            "trial": i,
            "seed": settings.seed,
            "model": points[j].model,
            **r.outcome(),
            **columns(points[j], run),
        }

    def progress(done: int) -> None:
        if settings.progress:
            settings.progress(done, len(jobs))

    rows = map_trials(one, len(jobs), settings.workers, progress)
    frame = pd.DataFrame(rows)
    frame["k_con"] = pd.array(frame["k_con"].tolist(), dtype="Int64")
    return frame


def point_summaries(frame: pd.DataFrame, keys: Sequence[str]) -> list[dict[str, Any]]:
    """:func:`flocknav.summarise` of every point, with its ``keys`` and the capped mean.

    ``mean_capped`` counts a censored trial as ``max_steps`` (as the
    paper's Figure 8 does with k_max = 1000).
    """
    import pandas as pd

    out = []
    for _, group in frame.groupby("point", sort=True):
        k = [None if pd.isna(v) else int(v) for v in group["k_con"]]
        s = summarise(k)
        capped = [v if v is not None else int(group["max_steps"].iloc[0]) for v in k]
        row = {key: _plain(group[key].iloc[0]) for key in keys}
        out.append({**row, **s, "mean_capped": float(np.mean(capped))})
    return out


def _plain(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


def k_con_arrays(frame: pd.DataFrame) -> list[np.ndarray]:
    """k_con of every point (float, NaN where censored), in point order."""
    return [
        group["k_con"].astype("Float64").to_numpy(dtype=float, na_value=np.nan)
        for _, group in frame.groupby("point", sort=True)
    ]


def write_outcome(outcome: Outcome, out: Path) -> list[Path]:
    """Write NAME.parquet, NAME.json and NAME.png into ``out``, each atomically."""
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for suffix, write in (
        (".parquet", lambda p: outcome.table.to_parquet(p, index=False)),
        (".json", lambda p: p.write_text(json.dumps(_json_ready(outcome.summary), indent=2))),
        (".png", lambda p: outcome.figure.savefig(p, dpi=110, bbox_inches="tight")),
    ):
        path = out / f"{outcome.name}{suffix}"
        with atomic(path) as tmp:
            write(tmp)
        paths.append(path)
    plt.close(outcome.figure)
    return paths


def _json_ready(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_ready(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
