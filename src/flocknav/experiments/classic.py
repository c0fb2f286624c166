"""The classic Vicsek results: Vicsek et al. 1995 (Fig. 2) and Gregoire & Chate 2004.

Not the paper's experiments: they check flocknav's Vicsek variants
(docs/physics.md) against the collective-motion literature.

* ``vicsek1995``: VEM with self-inclusion and angular noise, v0 = 0.03,
  r = 1. Panel a: phi(eta) at rho = 4 for N = 40, 100, 400 and 4,000; panel
  b: phi(rho) at eta = 2 for N = 400. The critical noise eta_c and the
  exponent beta of phi ~ (eta_c - eta)^beta are fitted for the largest N
  (:func:`fit_power_law`: eta_c at the susceptibility's peak, beta by least
  squares in log-log); the 1995 abstract quotes beta ~ 0.45.
* ``chate2004``: vectorial noise, rho = 2, v0 = 0.5, r = 1, self-inclusion:
  phi(eta) and the Binder cumulant G across the transition for three sizes.
  A dip of G below its disordered value 1/3 near the transition marks the
  discontinuous transition of that paper; the summary says whether it
  appears.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from flocknav.experiments.common import Outcome, Settings
from flocknav.order import OrderPoint, box_at, run_curve
from flocknav.params import AlignmentParams

if TYPE_CHECKING:
    import pandas as pd

BETA_1995 = 0.45  # Vicsek et al. 1995, abstract


def _vem(**overrides: Any) -> AlignmentParams:
    return AlignmentParams.for_model("vem", include_self=True, **overrides)


def _curve(points: list[AlignmentParams], run: dict[str, int], trials: int,
           settings: Settings) -> list[OrderPoint]:  # fmt: skip
    total = len(points) * trials

    def progress(done: int) -> None:
        if settings.progress:
            settings.progress(done, total)

    return run_curve(points, transient=run["transient"], steps=run["steps"], every=run["every"],
                     trials=trials, seed=settings.seed, workers=settings.workers,
                     progress=progress)  # fmt: skip


def _rows(curve: Sequence[OrderPoint], **labels: Any) -> list[pd.DataFrame]:
    """Each point's per-trial rows, with ``labels`` as extra columns."""
    rows = []
    for point in curve:
        frame = point.to_frame()
        for key, value in labels.items():
            frame[key] = value
        rows.append(frame)
    return rows


def fit_power_law(
    eta: Sequence[float], phi: Sequence[float], chi: Sequence[float], span: float = 0.5
) -> dict[str, float] | None:
    """Fit phi = A (eta_c - eta)^beta on the ordered side of a curve.

    Method: eta_c is the noise of the largest susceptibility chi (the usual
    finite-size estimate of the critical point); beta is the least-squares
    slope of log phi against log(eta_c - eta) over the points with
    0 < (eta_c - eta) / eta_c <= ``span`` and phi < 0.95 (away from
    saturation). Returns eta_c, beta, the points used and the rms residual
    of the fit, or None with fewer than 3 such points.
    """
    x = np.asarray(eta, dtype=float)
    y = np.asarray(phi, dtype=float)
    eta_c = float(x[int(np.argmax(np.asarray(chi, dtype=float)))])
    reduced = (eta_c - x) / eta_c if eta_c > 0 else np.zeros_like(x)
    keep = (reduced > 0) & (reduced <= span) & (y < 0.95) & (y > 0)
    if keep.sum() < 3:
        return None
    lx = np.log(eta_c - x[keep])
    ly = np.log(y[keep])
    beta, intercept = np.polyfit(lx, ly, 1)
    rms = float(np.sqrt(np.mean((ly - (beta * lx + intercept)) ** 2)))
    return {"eta_c": eta_c, "beta": float(beta), "rms": rms, "points": float(keep.sum()),
            "span": span}  # fmt: skip


def run_vicsek1995(settings: Settings) -> Outcome:
    """Vicsek et al. 1995, Fig. 2: phi(eta) for four sizes at rho = 4, and phi(rho) at eta = 2."""
    import matplotlib.pyplot as plt
    import pandas as pd

    quick = settings.quick
    sizes = (40, 100) if quick else (40, 100, 400, 4000)
    noises = [0.5, 2.0, 3.5, 5.0] if quick else [round(0.25 * k, 2) for k in range(0, 21)]
    densities = [0.5, 4.0] if quick else [0.1, 0.25, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0]
    run = {"transient": 100, "steps": 100, "every": 10} if quick else {
        "transient": 2000, "steps": 2000, "every": 10}  # fmt: skip
    trials = settings.count(10, 2)
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(11, 4.5))
    rows: list[Any] = []
    panel_a: dict[str, Any] = {}
    for n in sizes:
        points = [_vem(agents=n, box=box_at(n, 4.0), noise=eta) for eta in noises]
        curve = _curve(points, run, trials, settings)
        phi = [p.phi_mean for p in curve]
        sem = [p.phi_sem or 0.0 for p in curve]
        ax_a.errorbar(noises, phi, yerr=sem, marker="o", ms=3, capsize=2, label=f"N = {n}")
        panel_a[str(n)] = [{"noise": p.params.noise, "phi": p.phi_mean, "phi_sem": p.phi_sem,
                            "susceptibility": p.susceptibility} for p in curve]  # fmt: skip
        rows += _rows(curve, panel="a")
    largest = sizes[-1]
    top = panel_a[str(largest)]
    fit = fit_power_law(noises, [r["phi"] for r in top], [r["susceptibility"] for r in top])
    n_b = 100 if quick else 400
    points = [_vem(agents=n_b, box=box_at(n_b, rho), noise=2.0) for rho in densities]
    curve_b = _curve(points, run, trials, settings)
    phi_b = [p.phi_mean for p in curve_b]
    ax_b.errorbar(densities, phi_b, yerr=[p.phi_sem or 0.0 for p in curve_b], marker="o", ms=3,
                  capsize=2, label=f"N = {n_b}, eta = 2")  # fmt: skip
    rows += _rows(curve_b, panel="b")
    ax_a.set_xlabel(r"noise $\eta$")
    ax_a.set_ylabel(r"$\phi$")
    ax_a.set_title(r"a: $\rho$ = 4")
    ax_b.set_xlabel(r"density $\rho$")
    ax_b.set_title(r"b: $\eta$ = 2")
    for ax in (ax_a, ax_b):
        ax.set_ylim(0, 1.02)
        ax.legend(fontsize="small")
    fig.tight_layout()
    summary = {
        "run": run,
        "trials": trials,
        "phi_eta": panel_a,
        "phi_rho": [{"density": d, "phi": f} for d, f in zip(densities, phi_b, strict=True)],
        "fit": None if fit is None else {**fit, "agents": largest},
        "beta_published": BETA_1995,
    }
    return Outcome("vicsek1995", pd.concat(rows, ignore_index=True), summary, fig)


def run_chate2004(settings: Settings) -> Outcome:
    """Gregoire & Chate 2004: vectorial noise, rho = 2, v0 = 0.5; phi and G over the transition."""
    import matplotlib.pyplot as plt
    import pandas as pd

    quick = settings.quick
    sizes = (64, 128) if quick else (256, 1024, 2048)
    noises = [0.3, 0.6, 0.9] if quick else [round(0.3 + 0.05 * k, 2) for k in range(0, 11)]
    run = {"transient": 100, "steps": 100, "every": 5} if quick else {
        "transient": 3000, "steps": 3000, "every": 5}  # fmt: skip
    trials = settings.count(8, 2)
    fig, (ax_phi, ax_g) = plt.subplots(1, 2, figsize=(11, 4.5))
    rows: list[Any] = []
    out: dict[str, Any] = {}
    for n in sizes:
        points = [
            AlignmentParams.for_model("vem", agents=n, box=box_at(n, 2.0), noise=eta, speed=0.5,
                                      noise_model="vectorial", include_self=True)
            for eta in noises
        ]  # fmt: skip
        curve = _curve(points, run, trials, settings)
        phi = [p.phi_mean for p in curve]
        binder = [p.binder for p in curve]
        ax_phi.errorbar(noises, phi, yerr=[p.phi_sem or 0.0 for p in curve], marker="o", ms=3,
                        capsize=2, label=f"N = {n}")  # fmt: skip
        ax_g.plot(noises, binder, marker="o", ms=3, label=f"N = {n}")
        dip = min(binder) < 1.0 / 3.0 - 0.02
        out[str(n)] = {"noise": noises, "phi": phi, "binder": binder,
                       "binder_min": min(binder), "dip": dip}  # fmt: skip
        rows += _rows(curve)
    ax_g.axhline(1.0 / 3.0, color="grey", lw=0.8, ls="--")
    ax_phi.set_ylabel(r"$\phi$")
    ax_g.set_ylabel(r"Binder cumulant $G$ (dashed: 1/3)")
    for ax in (ax_phi, ax_g):
        ax.set_xlabel(r"vectorial noise $\eta$")
        ax.legend(fontsize="small")
    fig.suptitle(r"vectorial noise, $\rho$ = 2, $v_0$ = 0.5")
    fig.tight_layout()
    summary = {"run": run, "trials": trials, "sizes": out,
               "dip_seen": any(v["dip"] for v in out.values())}  # fmt: skip
    return Outcome("chate2004", pd.concat(rows, ignore_index=True), summary, fig)
