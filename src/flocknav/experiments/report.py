"""report.md: every experiment that ran, with its figure, numbers and the paper's."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from flocknav.experiments import table1
from flocknav.files import atomic

# The experiments beyond the paper (flocknav.experiments.classic).
CLASSIC = ("vicsek1995", "chate2004")

TITLES = {
    "table1": "Table 1 - model comparison (section 4.1)",
    "fig3": "Figure 3 - from disorder to alignment",
    "fig4": "Figure 4 - deviation from the reference over time",
    "fig5": "Figure 5 - k_alpha with k_beta = 1 (section 4.2.1)",
    "fig6": "Figure 6 - k_alpha and k_beta together",
    "fig7": "Figure 7 - too short interaction radii (section 4.2.2)",
    "fig8": "Figure 8 - convergence time against the interaction radius",
    "fig9": "Figure 9 - flocking navigation (section 4.3.1)",
    "fig10": "Figure 10 - obstacle avoidance with and without layer regulation (section 4.3.2)",
    "vicsek1995": "Beyond the paper: Vicsek et al. 1995, Fig. 2 (docs/physics.md)",
    "chate2004": "Beyond the paper: Gregoire & Chate 2004, vectorial noise (docs/physics.md)",
}


def _fmt(v: Any, digits: int = 2) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def _table1(summary: list[dict[str, Any]]) -> list[str]:
    lines = [
        "| N | L | model | paper mean | ours mean | ratio | paper p25/p50/p75 | ours p25/p50/p75 "
        "| converged | reaches pi/4 |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in table1.comparison(summary):
        lines.append(
            f"| {r['agents']} | {r['box']:g} | {r['model']} | {r['paper_mean']:.2f} | "
            f"{_fmt(r['mean'])} | {_fmt(r['ratio'])} | {r['paper_p25']:.1f} / "
            f"{r['paper_p50']:.1f} / {r['paper_p75']:.1f} | {_fmt(r['p25'], 1)} / "
            f"{_fmt(r['p50'], 1)} / {_fmt(r['p75'], 1)} | "
            f"{100 * r['converged_fraction']:.0f}% | {100 * r['reached_reference']:.0f}% |"
        )
    lines += [
        "",
        "Where the times differ, no definition was changed to make them agree. Likely "
        "reasons: the paper does not say how it decides that Deg stays above Deg_d (we "
        "require 100 consecutive steps and report the first), how it treats runs that never "
        "settle (censored here at 20,000 steps and left out of the statistics), which update "
        "order it used (the sequential one roughly halves every time: docs/model.md section 4.4), "
        "or how it draws the initial state; and a mean over 100 trials has a standard error "
        "of 5-10 %.",
    ]
    return lines


def _highlights(name: str, s: Any) -> list[str]:
    if name == "fig5":
        return [
            f"Optimum k_alpha = {_fmt(s['optimum'])} (mean k_con {_fmt(s['optimum_mean'])}); "
            f"saturation from k_alpha = {_fmt(s['saturation'])} (every later mean within 5 % "
            "of the optimum)."
        ]
    if name == "fig6":
        lines = []
        for p in ("a", "b"):
            best = s[f"optimum_{p}"]
            lines.append(
                f"Optimum of panel {p}: n/a." if best is None else
                f"Optimum of panel {p}: k_alpha = {best['k_alpha']:g}, k_beta = "
                f"{best['k_beta']:g} (mean k_con {best['mean']:.2f})."
            )  # fmt: skip
        return [*lines, f"Runs capped at {s['max_steps']} steps (k_beta >> k_alpha barely "
                "converges)."]  # fmt: skip
    if name == "fig8":
        return [
            f"Optimal radius r = {s['optimal_radius']} ({s['optimal_radius_rule']}; "
            f"k_max = {s['k_max']})."
        ]
    if name == "fig9":
        return [
            f"Mean followers (of 14) for k_beta = {k}: {v:.2f}."
            for k, v in s["followers_mean"].items()
        ]
    if name == "fig10":
        return [
            f"Regulation {k}: Dis = {s[k]['dis']:.3f}, closest approach "
            f"{s[k]['closest_approach']:.3f}, flights that reached the wall {s[k]['crossed']} "
            f"of {s[k]['trials']}."
            for k in ("on", "off")
        ]
    if name == "vicsek1995":
        fit = s["fit"]
        if fit is None:
            return ["Too few ordered points for the power-law fit."]
        return [
            f"Fit of phi ~ (eta_c - eta)^beta for N = {fit['agents']}: eta_c = "
            f"{fit['eta_c']:.2f} (the susceptibility's peak), beta = {fit['beta']:.2f} "
            f"(least squares in log-log over {fit['points']:.0f} points within "
            f"{100 * fit['span']:.0f} % of eta_c below it); the 1995 abstract quotes beta ~ "
            f"{s['beta_published']}.",
            "A finite flock and a finite run round the curve off near eta_c, and the fitted beta "
            "depends on the noise grid and the fitted range; the published value came from the "
            "paper's own sizes, runs and fit, so the two agree only as well as those do.",
        ]
    if name == "chate2004":
        lines = [
            f"N = {n}: Binder cumulant minimum {v['binder_min']:.3f}"
            f"{' (below 1/3: a dip)' if v['dip'] else ''}."
            for n, v in s["sizes"].items()
        ]
        verdict = (
            "The dip of G below 1/3 that marks the discontinuous transition appears."
            if s["dip_seen"]
            else "No dip of G below 1/3 at these sizes: Gregoire & Chate see it only for large "
            "systems (L of order 100 and more), beyond what this run covers."
        )
        return [*lines, verdict]
    if name == "fig7":
        return [
            f"{k}: {v['clusters']} clusters; {v['aligned_with_alpha']} drones within 0.05 rad "
            "of pi/4."
            for k, v in s.items()
        ]
    if name == "fig3":
        counts = "; ".join(
            f"k = {k}: {c['alpha']} / {c['beta']} / {c['gamma']}"
            for k, c in s["layer_counts"].items()
        )
        return [
            f"k_con = {s['k_con']} (trial 0).",
            f"Drones per layer (alpha / beta / gamma) in the snapshots: {counts}.",
        ]
    if name == "fig4":
        return [
            f"k_con = {s['k_con']} (trial 0); Deg = {_fmt(s['final_consistency'], 4)} at the "
            f"last step ({s['steps']})."
        ]
    return []


def write_report(out: Path, names: list[str], quick: bool) -> Path:
    """Gather the experiments found in ``out`` (in ``names`` order) into report.md."""
    lines = [
        "# flocknav: "
        + ("the paper reproduced" if set(names) - set(CLASSIC) else "the classic Vicsek results"),
        "",
        "Variant: "
        + ("quick (fewer trials, coarser grids: a smoke test, not a result)" if quick else "full")
        + ". Each section's numbers are in NAME.json and the rows behind its figure in "
        "NAME.parquet: one per trial, or for Figures 3, 4 and 7 one per drone and step shown.",
        "",
    ]
    for name in names:
        path = out / f"{name}.json"
        if not path.exists():
            continue
        summary = json.loads(path.read_text())
        lines += [f"## {TITLES[name]}", "", f"![{name}]({name}.png)", ""]
        if name == "table1":
            lines += _table1(summary)
        else:
            lines += [f"* {h}" for h in _highlights(name, summary)]
        lines.append("")
    report = out / "report.md"
    with atomic(report) as tmp:
        tmp.write_text("\n".join(lines))
    return report
