"""report.md: every experiment that ran, with its figure, numbers and the paper's."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path
from typing import Any

from flocknav.experiments import table1
from flocknav.files import atomic

# The experiments beyond the paper (flocknav.experiments.classic and .hierarchy).
CLASSIC = ("vicsek1995", "chate2004")
BEYOND = (*CLASSIC, "hierarchy", "robustness", "3d-table1", "3d-radius", "3d-avoid", "3d-kbeta")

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
    "hierarchy": "Beyond the paper: does a deeper hierarchy help? (docs/model.md section 3.1)",
    "robustness": "Beyond the paper: does WVEM survive the real world? (docs/realworld.md)",
    "3d-table1": "Beyond the paper: Table 1 in three dimensions (docs/3d.md)",
    "3d-radius": "Beyond the paper: Figure 8 in three dimensions (docs/3d.md)",
    "3d-avoid": "Beyond the paper: a building in the way, in three dimensions (docs/3d.md)",
    "3d-kbeta": "Beyond the paper: does k_beta still matter in three dimensions? (docs/3d.md)",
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
    if name == "hierarchy":
        return _hierarchy(s)
    if name == "robustness":
        return _robustness(s)
    if name == "3d-avoid":
        b = s["building"]
        lines = [
            f"The flock (15 drones, the paper's flocking parameters) flies east at a vertical "
            f"cylinder of radius {b['radius']:g} centred on its line of flight at "
            f"({b['center_xy'][0]:g}, {b['center_xy'][1]:g}), avoiding along the surface; "
            f"{s['trials']} flights each. Its 2D twin is a disc of the same centre and radius."
        ]
        for key in ("3d-on", "3d-off", "2d-on", "2d-off"):
            v = s[key]
            lines.append(
                f"{key[:2].upper()}, regulation {key[3:]}: closest approach "
                f"{v['closest_approach_min']:.3f}, flights that reached the building "
                f"{v['crossed']} of {s['trials']}, moves into it {v['collisions']}, followers "
                f"{v['followers_mean']:.1f} of 14, drone pair-steps under safety "
                f"{v['drone_collisions']}, Dis over the last steps {v['dis_mean']:.2f}."
            )
        change = "; ".join(
            f"regulation {r}: closest approach {s['2d-' + r]['closest_approach_min']:.3f} -> "
            f"{s['3d-' + r]['closest_approach_min']:.3f}, drone pair-steps under safety "
            f"{s['2d-' + r]['drone_collisions']} -> {s['3d-' + r]['drone_collisions']}, "
            f"followers {s['2d-' + r]['followers_mean']:.1f} -> "
            f"{s['3d-' + r]['followers_mean']:.1f}"
            for r in ("on", "off")
        )
        lines.append(
            f"What changes from 2D to 3D: {change}. The cylinder is infinite in z, so no drone "
            "can pass over it; the 3D flock is spread in height as well, which leaves its drones "
            "more room (fewer close pairs). In both, the flock splits round the building and "
            "only part of it stays in the informed drone's group."
        )
        return lines
    if name == "3d-table1":
        return _table1_3d(s)
    if name == "3d-kbeta":
        return _kbeta_3d(s)
    if name == "3d-radius":
        return [
            f"In the cube (N = 201, L = {s['box']:g}, rho3 = 3.0766), the optimal radius is "
            f"r = {s['optimal_radius']:g}, where a drone expects "
            f"{s['optimal_neighbours']:.1f} neighbours. In 2D the optimum is r = "
            f"{s['optimal_radius_2d']:g}, about {s['optimal_neighbours_2d']:.1f} neighbours; the "
            f"same count in 3D is at r = {s['equal_count_radius']:.2f}.",
            f"Runs are capped at {s['k_max']} steps and a censored run counts as {s['k_max']} "
            "for the choice of the optimum, as in Figure 8.",
        ]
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


def _verdict(diff: float, sem: float | None, better: str, unit: str, base: float) -> str:
    """Whether a paired difference is measurable (beyond two standard errors)."""
    if sem is None or math.isnan(sem):  # (one trial: no error, null in the JSON)
        return f"no error with one trial ({diff:+.1f} {unit})"
    if abs(diff) <= 2 * sem:
        return f"no measurable difference ({diff:+.1f} ± {sem:.1f} {unit})"
    helps = diff < 0 if better == "lower" else diff > 0
    share = f", {100 * abs(diff) / base:.0f} %" if base else ""
    return f"{'better' if helps else 'worse'} by {abs(diff):.1f} ± {sem:.1f} {unit}{share}"


def _hierarchy(s: dict[str, Any]) -> list[str]:
    from flocknav.experiments.hierarchy import DEPTH, LABELS, MODELS

    tuning = s["tuning"]
    lines = [
        f"Every tuned model had the same tuning: Optuna TPE, {tuning['budget']} evaluations of "
        f"{tuning['trials']} trials on the streams of seed {tuning['seed']}, its weights as "
        f"ratios k_h / k_(h+1) in [{tuning['ratios'].replace(':', ', ')}] with k_H = 1. The "
        f"numbers below are fresh trials of seed {s['seed']} ({s['trials']} per model, "
        f"{s['flights']} flights); differences are paired, ± one standard error; 'measurable' "
        "means beyond two standard errors.",
    ]

    def weights(w: list[float]) -> str:
        return ", ".join(f"{v:.3g}" for v in w)

    parts = [(f"Alignment at N = {n}, mean k_con (a censored trial counts as max_steps)",
              s["align"][n]["models"], "lower", "steps") for n in s["align"]]  # fmt: skip
    group = s["informed_group"]
    parts.append((f"Navigation, followers at the end of the lap (of {group}), weights tuned for "
                  "followers", s["navigate"]["models"], "higher", "followers"))  # fmt: skip
    parts.append((f"Navigation with the weights tuned for alignment at N = "
                  f"{s['align_weights_from']}", s["navigate_align_weights"]["models"], "higher",
                  "followers"))  # fmt: skip
    for title, models, better, unit in parts:
        paper, tuned = models["wvem-paper"], models["wvem-tuned"]
        rows = [f"{LABELS[m]} ({weights(models[m]['weights'])}): {models[m]['mean']:.1f} ± "
                f"{_fmt(models[m]['sem'], 1)}" for m in MODELS]  # fmt: skip
        lines.append(f"{title}: " + "; ".join(rows) + ".")
        against_paper = _verdict(
            tuned["minus_wvem-paper"], tuned["minus_wvem-paper_sem"], better, unit, paper["mean"]
        )
        deeper = "; ".join(
            f"H = {DEPTH[m]}: "
            + _verdict(
                models[m]["minus_wvem-tuned"],
                models[m]["minus_wvem-tuned_sem"],
                better,
                unit,
                tuned["mean"],
            )
            for m in ("hops3-tuned", "hops4-tuned")
        )
        lines.append(
            f"Tuning WVEM's weights against the paper's: {against_paper}. A deeper hierarchy "
            f"against tuned WVEM: {deeper}."
        )
    top = float(tuning["ratios"].split(":")[1])
    steep = sorted(
        f"{LABELS[m]} (alignment, N = {n})"
        for n in s["align"]
        for m in DEPTH
        if any(
            a / b >= 0.9 * top for a, b in itertools.pairwise(s["align"][n]["models"][m]["weights"])
        )
    )
    if steep:
        lines.append(
            f"A tuned ratio k_h / k_(h+1) came within 10 % of its upper bound {top:g} for "
            + ", ".join(steep)
            + ": steeper weights would be at least as fast. The limit of a steep hierarchy is "
            "a broadcast down the hop tree, each drone copying the drones one hop nearer the "
            "alpha drone, so that k_con approaches the number of hops across the flock."
        )
    if all(v["mean"] >= group - 0.2 for v in s["navigate"]["models"].values()):
        lines.append(
            "On the paper's lap every model tuned for followers keeps (almost) all of them: the "
            "lap has no headroom to tell the hierarchies apart there."
        )
    lines.append(
        "The hop counts are computed centrally, from the whole interaction graph of each "
        "step, as the paper's layers are; a real swarm would have to relay them (a drone's "
        "hop is one more than the smallest hop it hears), which takes a step a hop."
    )
    return lines


def _holds(rows: list[dict[str, Any]], column: str, share: float = 0.9) -> str:
    """The last value up to which ``column`` stays >= share x its first value."""
    first = rows[0][column]
    last = rows[0]["value"]
    for k, r in enumerate(rows[1:]):
        if r[column] < share * first:
            if k == 0:
                return f"at no value above {last:g} ({r[column]:.1f} already at {r['value']:g})"
            return f"up to {last:g} (then {r[column]:.1f} at {r['value']:g})"
        last = r["value"]
    return f"over the whole range (to {last:g}: {rows[-1][column]:.1f})"


def _table1_3d(rows: list[dict[str, Any]]) -> list[str]:
    lines = [
        "| N | L | model | converged | mean (3D) | p25/p50/p75 | paper 2D mean | 3D / 2D |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['agents']} | {r['box']:g} | {r['model']} | "
            f"{100 * r['converged_fraction']:.0f} % | {_fmt(r['mean'])} | {_fmt(r['p25'], 1)} / "
            f"{_fmt(r['p50'], 1)} / {_fmt(r['p75'], 1)} | {r['paper_2d_mean']:.2f} | "
            f"{_fmt(r['ratio_to_2d'])} |"
        )
    by = {(r["agents"], r["model"]): r for r in rows}
    sizes = sorted({r["agents"] for r in rows})
    slow = [
        f"N = {n}: {by[(n, 'vem-alpha')]['mean'] / by[(n, 'wvem')]['mean']:.1f}x"
        for n in sizes
        if by[(n, "vem-alpha")]["mean"] and by[(n, "wvem")]["mean"]
    ]
    paper = [f"{table1.PAPER[(n, 'vem-alpha')][0] / table1.PAPER[(n, 'wvem')][0]:.1f}x"
             for n in sizes]  # fmt: skip
    lines += [
        "",
        "What changes from 2D, at the same expected neighbour count (12.9 at r = 1): VEM-alpha "
        "takes "
        + ", ".join(slow)
        + " as long as WVEM (the paper's 2D table: "
        + ", ".join(paper)
        + "). "
        "The ratio column compares each 3D mean with the paper's 2D mean for the same N and "
        "model; the 3D cube is smaller in side (L = (N / rho3)^(1/3)), so information has "
        "fewer hops to cross.",
    ]
    return lines


def _kbeta_3d(s: dict[str, Any]) -> list[str]:
    lines = [
        f"WVEM at N = {s['agents']} with k_alpha = {s['k_alpha']:g} and k_gamma = "
        f"{s['k_gamma']:g}, k_beta swept; {s['trials']} trials a point, runs capped at "
        f"{s['max_steps']} steps (a censored run counts as {s['max_steps']} in the means)."
    ]
    for d in (2, 3):
        v = s[f"{d}d"]
        shown = ", ".join(f"{r['k_beta']:g}: {r['mean_capped']:.1f}" for r in v["points"])
        gain = v["gain_over_k_beta_1"]
        lines.append(
            f"{d}D: mean k_con by k_beta {shown}. The best is k_beta = {v['optimum']:g} "
            f"({v['optimum_mean']:.1f})"
            + ("" if gain is None else f", {100 * gain:.0f} % faster than k_beta = 1 (beta "
               "drones weighted as gamma ones)")
            + f"; the slowest point takes {v['spread']:.1f}x the best."
        )  # fmt: skip
    g2, g3 = s["2d"]["gain_over_k_beta_1"], s["3d"]["gain_over_k_beta_1"]
    if g2 is not None and g3 is not None:
        lines.append(
            f"What changes from 2D: an own weight for the beta layer saves {100 * g3:.0f} % "
            f"of the convergence time in 3D against {100 * g2:.0f} % in 2D"
            + (", so k_beta still matters in 3D." if g3 >= 0.1 else
               ", so in 3D k_beta matters little.")
        )  # fmt: skip
    return lines


def _percent(v: float | None) -> str:
    return "n/a" if v is None else f"{100 * v:.0f} %"


def _robustness(s: dict[str, Any]) -> list[str]:
    lines = [
        f"{s['agents']} drones, the paper's flocking parameters, {s['flights']} flights a point "
        f"(seed {s['seed']}); VEM-alpha is the same algorithm with all weights 1; ± one "
        "standard error."
    ]
    for name, what in (("p_loss", "message loss p_loss"), ("delay", "a radio delay (steps)")):
        if name not in s:
            lines.append(f"No {what} in this version: those panels are empty.")
            continue
        for model, rows in s[name].items():
            shown = ", ".join(f"{r['value']:g}: {r['followers']:.1f}" for r in rows)
            lines.append(
                f"{model} against {what}: followers {shown}; it keeps 90 % of its followers "
                f"{_holds(rows, 'followers')}. Path error from {rows[0]['path_error']:.2f} to "
                f"{rows[-1]['path_error']:.2f}."
            )
    for model, rows in s["a_max"].items():
        dis = ", ".join(
            f"{'inf' if r['value'] is None else format(r['value'], 'g')}: {r['dis_0']:.2f}"
            for r in rows
        )  # (inf is null in the JSON)
        hits = sum(r["obstacle_collisions"] for r in rows) * s["flights"]
        close = ", ".join(f"{r['drone_collisions']:.1f}" for r in rows)
        lines.append(
            f"{model} at the wall against a_max: Dis {dis}; moves into the wall in all "
            f"{len(rows)} settings: {hits:.0f}; drone pair-steps under the safety distance per "
            f"flight {close}."
        )
    for model, f in s["failure"].items():
        lines.append(
            f"{model}, the informed drone failing at step {f['fail_step']} (half an ideal lap; "
            f"ideal followers {f['ideal']['followers']:.1f}): the largest live group at the end "
            f"holds {100 * f['connectivity']:.0f} % ± {_percent(f['connectivity_sem'])} of "
            f"the live drones, cohesion {f['cohesion']:.2f}; path error over the next 200 steps "
            f"{f['path_error']:.2f} against {f['ideal']['path_error']:.2f} for a whole ideal lap."
        )
    return lines


def write_report(out: Path, names: list[str], quick: bool) -> Path:
    """Gather the experiments found in ``out`` (in ``names`` order) into report.md."""
    lines = [
        "# flocknav: "
        + (
            "the paper reproduced"
            if set(names) - set(BEYOND)
            else "the classic Vicsek results"
            if set(names) <= set(CLASSIC)
            else "beyond the paper"
        ),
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
        elif name == "3d-table1":
            lines += _table1_3d(summary)
        else:
            lines += [f"* {h}" for h in _highlights(name, summary)]
        lines.append("")
    report = out / "report.md"
    with atomic(report) as tmp:
        tmp.write_text("\n".join(lines))
    return report
