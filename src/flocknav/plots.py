"""Figures in the paper's style (matplotlib). Every function takes ``ax=None`` and returns the Axes.

Layer colours follow the paper: alpha red, beta blue, gamma purple. In
trajectory plots the informed drone is red, its followers blue and drones
that left the flock black.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from flocknav.metrics import layer_styles
from flocknav.state import wrap_angle

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from flocknav.scenarios.obstacles import Obstacle
    from flocknav.scenarios.paths import Path
    from flocknav.trajectory import Trajectory


def _axes(ax: Axes | None) -> Axes:
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    return plt.subplots(figsize=(6, 6))[1]


def snapshot(
    positions: np.ndarray,
    headings: np.ndarray,
    layers: np.ndarray,
    *,
    box: float | None = None,
    radius: float | None = None,
    arrow: float | None = None,
    title: str | None = None,
    ax: Axes | None = None,
    hops: int = 2,
) -> Axes:
    """Drones as arrows coloured by layer (paper Figure 3), or by hop (``hops`` > 2).

    ``box`` draws the periodic box outline; ``radius`` the interaction
    radius around every alpha drone; ``arrow`` is the arrow length (default
    a fortieth of the view).
    """
    ax = _axes(ax)
    pos = np.asarray(positions, dtype=float)
    th = np.asarray(headings, dtype=float)
    lay = np.asarray(layers)
    span = box if box else float(np.ptp(pos, axis=0).max(initial=0.0)) or 1.0
    length = arrow if arrow else span / 40
    styles = layer_styles(hops, ("red", "blue", "purple"))
    for code in sorted(styles, reverse=True):  # alpha drawn last, on top
        sel = lay == code
        if sel.any():
            name, colour = styles[code]
            ax.quiver(
                pos[sel, 0], pos[sel, 1], length * np.cos(th[sel]), length * np.sin(th[sel]),
                color=colour, angles="xy", scale_units="xy", scale=1.0,
                width=0.004, label=f"{name} ({int(sel.sum())})",
            )  # fmt: skip
    if radius:
        from matplotlib.patches import Circle

        for p in pos[lay == 1]:
            ax.add_patch(Circle(tuple(p), radius, fill=False, color="red", ls="--", lw=0.8))
    if box:
        from matplotlib.patches import Rectangle

        ax.add_patch(Rectangle((0, 0), box, box, fill=False, color="black", lw=1.0))
        ax.set_xlim(-0.02 * box, 1.02 * box)
        ax.set_ylim(-0.02 * box, 1.02 * box)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    handles, labels = ax.get_legend_handles_labels()
    ax.legend(handles[::-1], labels[::-1], loc="upper right", fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def deviation(
    steps: np.ndarray,
    headings: np.ndarray,
    reference: float | None,
    *,
    alpha: np.ndarray | None = None,
    consistency: np.ndarray | None = None,
    ax: Axes | None = None,
) -> Axes:
    """Each drone's |theta_i - theta_d| over time, Deg(k) as an inset (paper Figure 4).

    ``headings`` is (S, N); ``reference`` None uses the circular mean of each
    step (VEM). ``alpha`` (N,) marks drones left out (drawn in red).
    """
    ax = _axes(ax)
    th = np.asarray(headings, dtype=float)
    if reference is None:
        ref = np.arctan2(np.sin(th).sum(1), np.cos(th).sum(1))[:, None]
    else:
        ref = np.full((th.shape[0], 1), reference)
    dev = np.abs(wrap_angle(th - ref))
    colours = ["red" if alpha is not None and alpha[i] else None for i in range(th.shape[1])]
    for i in range(th.shape[1]):
        ax.plot(steps, dev[:, i], lw=0.6, color=colours[i] or _cycle_colour(i))
    ax.set_xlabel("time step k")
    ax.set_ylabel(r"$|\theta_i - \theta_d|$ (rad)")
    ax.set_ylim(0, math.pi)
    if consistency is not None:
        inset = ax.inset_axes((0.5, 0.5, 0.45, 0.4))
        inset.plot(steps, consistency, color="black", lw=1.0)
        inset.set_title("Deg(k)", fontsize="small")
        inset.tick_params(labelsize="x-small")
        inset.set_ylim(min(0.5, float(np.nanmin(consistency))), 1.0)
    return ax


def _cycle_colour(i: int) -> Any:
    """The i-th colour of matplotlib's default cycle."""
    import matplotlib as mpl

    cycle = mpl.rcParams["axes.prop_cycle"].by_key()["color"]
    return cycle[i % len(cycle)]


def trajectories(
    positions: np.ndarray,
    *,
    informed: np.ndarray,
    following: np.ndarray,
    path: Path | None = None,
    obstacles: Sequence[Obstacle] = (),
    ax: Axes | None = None,
) -> Axes:
    """Flight paths (paper Figures 9-10): informed red, followers blue, detached black.

    ``positions`` is (S, N, 2); the path (dashed) and obstacles (grey) are
    drawn when given.
    """
    from flocknav.scenarios.obstacles import Disc, HalfPlane, Segment
    from flocknav.scenarios.paths import Waypoints

    ax = _axes(ax)
    pos = np.asarray(positions, dtype=float)
    groups = (
        (~informed & ~following, "black", "left the flock"),
        (~informed & following, "blue", "followers"),
        (informed, "red", "informed drone"),
    )
    for sel, colour, label in groups:
        for n, i in enumerate(np.flatnonzero(sel)):
            ax.plot(pos[:, i, 0], pos[:, i, 1], color=colour, lw=0.8,
                    label=f"{label} ({int(sel.sum())})" if n == 0 else None)  # fmt: skip
    if isinstance(path, Waypoints):
        pts = path.array
        if path.closed:
            pts = np.vstack([pts, pts[:1]])
        ax.plot(pts[:, 0], pts[:, 1], "k--", lw=0.8, label="path")
    lo = np.nanmin(pos.reshape(-1, 2), axis=0)
    hi = np.nanmax(pos.reshape(-1, 2), axis=0)
    for o in obstacles:
        if isinstance(o, HalfPlane):
            (px, py), (nx, ny) = o.point, o.normal
            t = np.linspace(-1e3, 1e3, 2)
            ax.plot(px - ny * t, py + nx * t, color="grey", lw=3, label="obstacle")
        elif isinstance(o, Disc):
            from matplotlib.patches import Circle

            ax.add_patch(Circle(o.center, o.radius, color="grey", alpha=0.6))
        elif isinstance(o, Segment):
            ax.plot([o.a[0], o.b[0]], [o.a[1], o.b[1]], color="grey", lw=3)
    pad = 0.05 * float(max(hi - lo)) + 0.5
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.legend(loc="best", fontsize="small")
    return ax


def sweep(
    values: Sequence[float],
    k_con: Sequence[np.ndarray],
    *,
    label: str | None = None,
    xlabel: str = "parameter",
    ax: Axes | None = None,
) -> Axes:
    """Mean convergence time against a swept parameter, with the interquartile band.

    ``k_con[j]`` holds the k_con of the trials at ``values[j]`` (NaN:
    censored; statistics over converged trials, points with none are skipped).
    Paper Figures 5, 6 and 8.
    """
    ax = _axes(ax)
    x = np.asarray(values, dtype=float)
    stats = np.full((x.size, 4), np.nan)
    for j, k in enumerate(k_con):
        done = np.asarray(k, dtype=float)
        done = done[np.isfinite(done)]
        if done.size:
            stats[j] = [done.mean(), *np.percentile(done, [25, 50, 75])]
    (line,) = ax.plot(x, stats[:, 0], marker="o", ms=3, label=label)
    ax.fill_between(x, stats[:, 1], stats[:, 3], color=line.get_color(), alpha=0.25, lw=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(r"mean $k_{con}$ (band: 25th-75th percentile)")
    if label:
        ax.legend(fontsize="small")
    return ax


def figure(traj: Trajectory, trial: int = 0) -> Figure:
    """The natural figure of a recorded run: final snapshot and deviations for
    alignment runs, trajectories for flights.

    ``ValueError`` for an unknown trial or one with no recorded snapshot.
    """
    import matplotlib.pyplot as plt

    from flocknav.scenarios.serialise import scenario_from_dict
    from flocknav.trajectory import consistency_series

    k = traj.check_trial(trial)
    i = traj._index(trial)
    pos = np.stack([traj.x[i, :k], traj.y[i, :k]], axis=-1)
    params = traj.params
    if traj.kind == "align":
        fig, (left, right) = plt.subplots(1, 2, figsize=(12, 5.5))
        snapshot(pos[-1], traj.heading[i, k - 1], traj.layer[i, k - 1], box=traj.box,
                 title=f"step {int(traj.steps[k - 1])}", ax=left, hops=traj.hops)  # fmt: skip
        deviation(traj.steps[:k], traj.heading[i, :k], traj.reference(),
                  alpha=traj.layer[i, 0] == 1, consistency=consistency_series(traj, trial),
                  ax=right)  # fmt: skip
        return fig
    scenario = scenario_from_dict(traj.config["scenario"])
    fig, ax = plt.subplots(figsize=(10, 6))
    informed = np.arange(pos.shape[1]) < params["informed"]
    following = traj.following[i] if traj.following is not None else informed
    trajectories(pos, informed=informed, following=following, path=scenario.path,
                 obstacles=scenario.obstacles, ax=ax)  # fmt: skip
    ax.set_title(f"{traj.kind}: k_beta = {params['k_beta']:g}, regulation "
                 f"{'on' if params['regulation'] else 'off'}")  # fmt: skip
    return fig


def order_curve(points: Sequence[dict[str, Any]]) -> Figure:
    """phi against eta with its standard error, and chi and G beside it, one line per density.

    With one noise and several densities, the curves are against the density.

    ``points`` are :meth:`flocknav.order.OrderPoint.summary` dicts (noise,
    density, phi_mean, phi_sem, susceptibility, binder).
    """
    import matplotlib.pyplot as plt

    fig, (ax_phi, ax_chi, ax_g) = plt.subplots(1, 3, figsize=(13, 4))
    # One noise and several densities: a curve against the density instead.
    by_density = len({p["noise"] for p in points}) == 1 and len({p["density"] for p in points}) > 1
    x_key, line_key, line_name = (
        ("density", "noise", "eta") if by_density else ("noise", "density", "rho")
    )
    for value in sorted({p[line_key] for p in points}):
        row = sorted((p for p in points if p[line_key] == value), key=lambda p: p[x_key])
        eta = [p[x_key] for p in row]
        sem = [p["phi_sem"] if p["phi_sem"] is not None else 0.0 for p in row]
        label = f"{line_name} = {value:.3g}"
        ax_phi.errorbar(eta, [p["phi_mean"] for p in row], yerr=sem, marker="o", ms=3,
                        capsize=2, label=label)  # fmt: skip
        ax_chi.plot(eta, [p["susceptibility"] for p in row], marker="o", ms=3, label=label)
        ax_g.plot(eta, [p["binder"] for p in row], marker="o", ms=3, label=label)
    ax_phi.set_ylabel(r"$\phi$ (bars: standard error)")
    ax_phi.set_ylim(0.0, 1.02)
    ax_chi.set_ylabel(r"susceptibility $\chi = N(\langle\phi^2\rangle - \langle\phi\rangle^2)$")
    ax_g.set_ylabel(r"Binder cumulant $G = 1 - \langle\phi^4\rangle / 3\langle\phi^2\rangle^2$")
    for ax in (ax_phi, ax_chi, ax_g):
        ax.set_xlabel(r"density $\rho$" if by_density else r"noise $\eta$")
        ax.legend(fontsize="small")
    fig.suptitle(f"steady state, N = {points[0]['agents']}")
    fig.tight_layout()
    return fig
