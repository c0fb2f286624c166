"""Beyond the paper: does a deeper hierarchy help? (the paper's closing question).

The paper ends by asking for "a better approach to define the layers and
assign weights". ``hierarchy`` compares four models:

* ``wvem-paper``: WVEM with the paper's weights (alignment 10, 5, 1; the
  flights' 50, 16, 1);
* ``wvem-tuned``: WVEM (the hop hierarchy of depth H = 2) with tuned weights;
* ``hops3-tuned``, ``hops4-tuned``: the hop hierarchy of depth 3 and 4
  (docs/model.md section 3.1), tuned.

Every tuned model is tuned the same way (:func:`flocknav.tune.tune`, Optuna's
TPE): its weights as H ratios k_h / k_{h+1} in [1.05, 100] (log-uniform),
k_H = 1, the same budget and trials per evaluation, so the comparison is
between hierarchies, not between tuning efforts. Two objectives:

* alignment (Table 1's set-up, N = 201 and N = 501, tuned at each N): the
  mean k_con, a censored trial counted as ``max_steps``;
* navigation (the paper's lap, 15 drones): the followers at the end.

Tuning runs on the trial streams of ``seed + 1``; every number reported
comes from fresh trials of ``seed`` (100 per point in the full variant), so
the tuned models are not credited with the luck of their tuning trials.
Differences are paired (every model flies the same trials) and given with
their standard error.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from flocknav.experiments.common import Outcome, Settings, paper_params, run_points
from flocknav.metrics import standard_error
from flocknav.params import MAX_INT, RunParams, parse_weights

if TYPE_CHECKING:
    import pandas as pd

MODELS = ("wvem-paper", "wvem-tuned", "hops3-tuned", "hops4-tuned")
DEPTH = {"wvem-tuned": 2, "hops3-tuned": 3, "hops4-tuned": 4}
RATIOS = "hop_weights=1.05:100"
LABELS = {"wvem-paper": "WVEM, paper", "wvem-tuned": "WVEM, tuned",
          "hops3-tuned": "hops H = 3, tuned", "hops4-tuned": "hops H = 4, tuned"}  # fmt: skip


def _plan(settings: Settings) -> dict[str, Any]:
    if settings.quick:
        return {"sizes": (201,), "tune_trials": 3, "budget": 3, "trials": settings.count(6, 6),
                "flights": settings.count(6, 6), "workers": 1}  # fmt: skip
    return {"sizes": (201, 501), "tune_trials": 30, "budget": 50,
            "trials": settings.count(100, 6), "flights": settings.count(100, 6),
            "workers": settings.workers}  # fmt: skip


def _tune(kind: str, fixed: dict[str, Any], objective: str, plan: dict[str, Any],
          settings: Settings, tell: Callable[[], None]) -> Any:  # fmt: skip
    from flocknav.tune import tune

    return tune(
        kind, fixed, RATIOS, objective, trials=plan["tune_trials"], budget=plan["budget"],
        seed=(settings.seed + 1) % (MAX_INT + 1), workers=plan["workers"],
        progress=lambda done, total, best: tell(),
    )  # fmt: skip


def _stats(values: np.ndarray) -> dict[str, float]:
    """Mean and standard error (NaN for one value)."""
    return {"mean": float(values.mean()), "sem": standard_error(values)}


def _paired(ours: np.ndarray, theirs: np.ndarray) -> tuple[float, float]:
    """Mean of ours - theirs and its standard error (the same trials)."""
    s = _stats(ours - theirs)
    return s["mean"], s["sem"]


def run_hierarchy(settings: Settings) -> Outcome:
    """Tune and compare WVEM and the hop hierarchies (alignment and navigation)."""
    import pandas as pd

    from flocknav.navigation import FlockingParams, navigation_scenario, run_flights

    plan = _plan(settings)
    tunings = len(plan["sizes"]) * len(DEPTH) + len(DEPTH)
    done = [0]

    def tell() -> None:
        done[0] += 1
        if settings.progress:
            settings.progress(done[0], tunings * plan["budget"])

    weights: dict[str, dict[str, tuple[float, ...]]] = {}
    tuned: dict[str, dict[str, Any]] = {}
    frames: list[pd.DataFrame] = []
    align: dict[str, dict[str, Any]] = {}
    run = RunParams()
    for n in plan["sizes"]:
        key = str(n)
        weights[key] = {"wvem-paper": paper_params().weights}
        tuned[key] = {}
        for model, hops in DEPTH.items():
            result = _tune("align", {"agents": n, "hops": hops}, "mean_k_con", plan, settings, tell)
            weights[key][model] = parse_weights("hop_weights", result.best["hop_weights"])
            tuned[key][model] = {"objective": result.objective, "stderr": result.stderr,
                                 "evaluations": result.evaluations}  # fmt: skip
        points = [_align_params(n, weights[key][m]) for m in MODELS]
        frame = run_points(points, run, plan["trials"], settings,
                           [{"part": "align", "name": m} for m in MODELS])  # fmt: skip
        frames.append(frame)
        capped = _capped(frame, run.max_steps)
        align[key] = _compare(capped, weights[key], tuned[key], frame)
    # Navigation: the paper's flight weights, and each hierarchy tuned for followers.
    scenario = navigation_scenario()
    flight_weights = {"wvem-paper": FlockingParams().weights}
    flight_tuned: dict[str, Any] = {}
    for model, hops in DEPTH.items():
        result = _tune("navigate", {"hops": hops}, "followers", plan, settings, tell)
        flight_weights[model] = parse_weights("hop_weights", result.best["hop_weights"])
        flight_tuned[model] = {"objective": result.objective, "stderr": result.stderr,
                               "evaluations": result.evaluations}  # fmt: skip
    # ... and the weights tuned for alignment at the smallest N, flown on the same lap.
    first = str(plan["sizes"][0])
    navigate: dict[str, Any] = {}
    parts = (("navigate", flight_weights, flight_tuned),
             ("navigate-align-weights", weights[first], tuned[first]))  # fmt: skip
    for part, chosen, tunes in parts:
        followers: dict[str, np.ndarray] = {}
        for model in MODELS:
            params = _flight_params(chosen[model])
            flights = run_flights(params, scenario, trials=plan["flights"], seed=settings.seed,
                                  workers=settings.workers)  # fmt: skip
            frame = flights.to_frame()
            frame["part"], frame["name"] = part, model
            frames.append(frame)
            followers[model] = frame["followers"].to_numpy(dtype=float)
        navigate[part] = _compare(followers, chosen, tunes, None)
    summary = {
        "align": align,
        "navigate": navigate["navigate"],
        "navigate_align_weights": navigate["navigate-align-weights"],
        "informed_group": FlockingParams().agents - FlockingParams().informed,
        "align_weights_from": first,
        "tuning": {
            "trials": plan["tune_trials"],
            "budget": plan["budget"],
            "seed": (settings.seed + 1) % (MAX_INT + 1),
            "sampler": "tpe",
            "ratios": RATIOS.split("=")[1],
        },
        "trials": plan["trials"],
        "flights": plan["flights"],
        "seed": settings.seed,
    }
    table = pd.concat(frames, ignore_index=True)
    return Outcome("hierarchy", table, summary, _figure(summary))


def _align_params(n: int, weights: tuple[float, ...]) -> Any:
    from flocknav.params import box_for_density

    hops = len(weights) - 1
    extra = {"hops": hops, "hop_weights": weights} if weights != paper_params().weights else {}
    return paper_params(agents=n, box=box_for_density(n), **extra)


def _flight_params(weights: tuple[float, ...]) -> Any:
    from flocknav.navigation import FlockingParams

    if weights == FlockingParams().weights:
        return FlockingParams()
    return FlockingParams(hops=len(weights) - 1, hop_weights=weights)


def _capped(frame: pd.DataFrame, max_steps: int) -> dict[str, np.ndarray]:
    """Each model's k_con per trial, a censored trial counted as ``max_steps``."""
    out = {}
    for name, group in frame.groupby("name", sort=False):
        k = group["k_con"].astype("Float64").to_numpy(dtype=float, na_value=np.nan)
        out[str(name)] = np.where(np.isnan(k), float(max_steps), k)
    return out


def _compare(values: dict[str, np.ndarray], weights: dict[str, tuple[float, ...]],
             tuned: dict[str, Any], frame: pd.DataFrame | None) -> dict[str, Any]:  # fmt: skip
    """Each model's mean and error, and its paired difference from the paper's WVEM and
    from tuned WVEM."""
    models: dict[str, Any] = {}
    for model in MODELS:
        v = values[model]
        row: dict[str, Any] = {"weights": list(weights[model]), **_stats(v)}
        if frame is not None:
            row["converged"] = float(frame.loc[frame["name"] == model, "converged"].mean())
        for base in ("wvem-paper", "wvem-tuned"):
            if model != base:
                row[f"minus_{base}"], row[f"minus_{base}_sem"] = _paired(v, values[base])
        if model in tuned:
            row["tuning"] = tuned[model]
        models[model] = row
    return {"models": models}


def _figure(summary: dict[str, Any]) -> Any:
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.8))
    sizes = list(summary["align"])
    width = 0.8 / len(MODELS)
    for j, model in enumerate(MODELS):
        means = [summary["align"][n]["models"][model]["mean"] for n in sizes]
        sems = [summary["align"][n]["models"][model]["sem"] for n in sizes]
        left.bar(np.arange(len(sizes)) + (j - 1.5) * width, means, width, yerr=sems,
                 capsize=3, label=LABELS[model])  # fmt: skip
    left.set_xticks(np.arange(len(sizes)), [f"N = {n}" for n in sizes])
    left.set_ylabel("mean k_con (censored = max_steps)")
    left.set_title("alignment: tuned for the mean k_con")
    left.legend(fontsize="small")
    first = summary["align_weights_from"]
    groups = (("navigate", "tuned for followers"),
              ("navigate_align_weights", f"alignment's weights (N = {first})"))  # fmt: skip
    for j, model in enumerate(MODELS):
        nav = [summary[g]["models"][model] for g, _ in groups]
        right.bar(np.arange(len(groups)) + (j - 1.5) * width, [v["mean"] for v in nav], width,
                  yerr=[v["sem"] for v in nav], capsize=3, label=LABELS[model])  # fmt: skip
    right.axhline(summary["informed_group"], color="black", ls=":", lw=0.8,
                  label="every follower")  # fmt: skip
    right.set_xticks(np.arange(len(groups)), [label for _, label in groups])
    right.set_ylabel("followers at the end of the lap")
    right.set_title("navigation (15 drones, the paper's lap)")
    right.legend(fontsize="small")
    fig.tight_layout()
    return fig
