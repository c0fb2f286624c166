"""Figures in the paper's style (matplotlib). Every function takes ``ax=None`` and returns the Axes.

Layer colours follow the paper: alpha red, beta blue, gamma purple. In
trajectory plots the informed drone is red, its followers blue and drones
that left the flock black. 3D recordings: :func:`snapshot3d` (a 3D view with
top and side views, returns the Figure), :func:`deviation3d` and
:func:`trajectories3d`; 3D flights: the same views with their obstacles and
path drawn, and :func:`flight_trajectories3d`.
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
    from mpl_toolkits.mplot3d.axes3d import Axes3D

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
    alignment runs, trajectories for flights. A 3D run: the final 3D snapshot
    with its top and side views (:func:`snapshot3d`) and :func:`deviation3d`.

    ``ValueError`` for an unknown trial or one with no recorded snapshot.
    """
    import matplotlib.pyplot as plt

    from flocknav.scenarios.serialise import scenario_from_dict
    from flocknav.trajectory import consistency_series

    k = traj.check_trial(trial)
    i = traj._index(trial)
    if traj.dim == 3:
        return _figure3d(traj, trial, i, k)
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


# The 3D view's default camera: elevation and azimuth in degrees (matplotlib's view_init).
VIEW_3D = (22.0, -58.0)
# Projections drawn beside the 3D view: name, axis pair, axis labels.
_PLANES = {"top": ((0, 1), ("x", "y")), "side": ((0, 2), ("x", "z"))}


def _span3(pos: np.ndarray, box: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Per axis, the range a 3D picture shows: the cube [0, L] or the drones' bounds."""
    if box:
        return np.zeros(3), np.full(3, float(box))
    lo = np.nanmin(pos.reshape(-1, 3), axis=0)
    hi = np.nanmax(pos.reshape(-1, 3), axis=0)
    pad = 0.05 * float(max(hi - lo)) + 0.5
    return lo - pad, hi + pad


def quiver3d(
    positions: np.ndarray,
    headings: np.ndarray,
    layers: np.ndarray,
    *,
    box: float | None = None,
    arrow: float | None = None,
    hops: int = 2,
    limits: tuple[np.ndarray, np.ndarray] | None = None,
    legend: bool = True,
    obstacles: Sequence[Any] = (),
    path: Path | None = None,
    ax: Axes3D | None = None,
) -> Axes3D:
    """Drones as 3D arrows coloured by layer (or by hop), the cube ``[0, L]^3`` drawn.

    ``positions`` and ``headings`` (unit vectors) are (N, 3); ``arrow`` is
    the arrow length (default a twentieth of the view); ``limits`` the
    (lo, hi) per axis (default the cube, or the drones' bounds in open space);
    ``obstacles``: 3D obstacles (spheres, vertical cylinders, half-spaces of
    ``flocknav.scenarios.obstacles``), drawn in grey: a sphere as a surface
    with its wireframe, a cylinder as its surface over the view's height, a
    half-space as the polygon where its plane meets the view's box
    (:func:`plane_polygon`); ``path``: 3D waypoints, drawn dashed.
    """
    if ax is None:
        import matplotlib.pyplot as plt

        ax = plt.figure(figsize=(7, 7)).add_subplot(projection="3d")
    pos = np.asarray(positions, dtype=float)
    e = np.asarray(headings, dtype=float)
    lay = np.asarray(layers)
    lo, hi = limits if limits is not None else _span3(pos, box)
    length = arrow if arrow else float(max(hi - lo)) / 20
    styles = layer_styles(hops, ("red", "blue", "purple"))
    for code in sorted(styles, reverse=True):  # alpha drawn last
        sel = lay == code
        if sel.any():
            name, colour = styles[code]
            p, u = pos[sel], length * e[sel]
            ax.quiver(p[:, 0], p[:, 1], p[:, 2], u[:, 0], u[:, 1], u[:, 2], color=colour,
                      arrow_length_ratio=0.35, linewidth=1.6 if code == 1 else 0.9,
                      label=f"{name} ({int(sel.sum())})")  # fmt: skip
    if box:
        _cube(ax, float(box))
    for o in obstacles:
        _obstacle3d(ax, o, lo, hi)
    _path3d(ax, path)
    _limits3d(ax, lo, hi)
    if legend:
        handles, labels = ax.get_legend_handles_labels()
        ax.legend(handles[::-1], labels[::-1], loc="upper left", fontsize="small")
    return ax


def _obstacle3d(ax: Axes3D, o: Any, lo: np.ndarray, hi: np.ndarray) -> None:
    """A 3D obstacle in grey, one collection each: a sphere (surface and wireframe), a
    vertical cylinder (over the view's height) or a half-space (its plane clipped to the
    view's box)."""
    style = {"color": "grey", "alpha": 0.3, "linewidth": 0.0, "shade": True}
    u, v = np.meshgrid(np.linspace(0.0, 2 * math.pi, 25), np.linspace(0.0, math.pi, 13))
    if hasattr(o, "center") and len(o.center) == 3:  # Sphere
        o3, r = np.asarray(o.center, dtype=float), float(o.radius)
        ax.plot_surface(o3[0] + r * np.cos(u) * np.sin(v), o3[1] + r * np.sin(u) * np.sin(v),
                        o3[2] + r * np.cos(v), **{**style, "linewidth": 0.3,
                                                  "edgecolor": "dimgrey"})  # fmt: skip
    elif hasattr(o, "center_xy"):  # Cylinder
        (cx, cy), r = o.center_xy, float(o.radius)
        u, z = np.meshgrid(np.linspace(0.0, 2 * math.pi, 25), np.linspace(lo[2], hi[2], 2))
        ax.plot_surface(cx + r * np.cos(u), cy + r * np.sin(u), z, **style)
    elif hasattr(o, "normal") and len(o.normal) == 3:  # HalfSpace
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        poly = plane_polygon(o.point, o.normal, lo, hi)
        if len(poly):
            ax.add_collection3d(Poly3DCollection([poly], facecolor="grey", alpha=0.3,
                                                 edgecolor="dimgrey", linewidth=0.8))  # fmt: skip


# Tick labels along the longest axis of a 3D view (fewer along shorter ones).
TICKS_3D = 4


def tick_bins(spans: Sequence[float]) -> list[int]:
    """How many intervals of ticks each axis of a 3D view gets: TICKS_3D along the
    longest, in proportion along the others; 0 (one tick, mid-axis) for an axis too
    short on screen for two labels. (The box's aspect is true, so a short axis is short
    on screen too, and its labels overlapped: ``9 8 7 ... 1`` along a z axis of 8
    beside a y axis of 55.)

    >>> tick_bins([17.5, 55.0, 8.0]), tick_bins([1.0, 1.0, 40.0])
    ([1, 4, 1], [0, 0, 4])
    """
    big = max(float(v) for v in spans)
    if not big > 0.0:
        return [TICKS_3D] * len(spans)
    return [0 if v < big / (2 * TICKS_3D) else max(1, round(TICKS_3D * float(v) / big))
            for v in spans]  # fmt: skip


def _ticks3d(ax: Any, lo: np.ndarray, hi: np.ndarray) -> None:
    from matplotlib.ticker import FixedLocator, MaxNLocator

    steps = [1, 2, 2.5, 5, 10]
    for axis, a, b, bins in zip((ax.xaxis, ax.yaxis, ax.zaxis), lo, hi, tick_bins(hi - lo),
                                strict=True):  # fmt: skip
        if bins:
            axis.set_major_locator(MaxNLocator(nbins=bins, steps=steps))
            continue
        values = MaxNLocator(nbins=2, steps=steps).tick_values(a, b)
        inside = [v for v in values if a <= v <= b] or [(a + b) / 2]
        axis.set_major_locator(FixedLocator([min(inside, key=lambda v: abs(v - (a + b) / 2))]))
    ax.tick_params(labelsize="small", pad=1)


def _limits3d(ax: Any, lo: np.ndarray, hi: np.ndarray) -> None:
    """A 3D view's limits ``[lo, hi]`` per axis, equal scales, the ticks and the labels."""
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(float(v) for v in hi - lo), zoom=0.85)  # (room for labels)
    _ticks3d(ax, lo, hi)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")


def plane_polygon(
    point: Sequence[float], normal: Sequence[float], lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    """Where the plane through ``point`` square to ``normal`` meets the box ``[lo, hi]``.

    Returns the polygon's vertices (K, 3), K = 3 to 6, in order around it
    (a plane through an edge or a corner only, or missing the box, gives
    K = 0: nothing to draw). The vertices are the plane's crossings of the
    box's twelve edges.

    >>> plane_polygon((0.5, 0.0, 0.0), (1.0, 0.0, 0.0), np.zeros(3), np.ones(3)).shape
    (4, 3)
    """
    p = np.asarray(point, dtype=float)
    n = np.asarray(normal, dtype=float)
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    corners = np.array([[(hi if (k >> a) & 1 else lo)[a] for a in range(3)] for k in range(8)])
    d = (corners - p) @ n
    side = np.sign(d)  # not d[a] * d[b] < 0: that product of two tiny d underflows to 0
    points = [corners[k] for k in range(8) if d[k] == 0.0]
    for a in range(8):
        for b in range(a + 1, 8):
            if bin(a ^ b).count("1") == 1 and side[a] * side[b] < 0.0:  # an edge it crosses
                t = d[a] / (d[a] - d[b])
                points.append(corners[a] + t * (corners[b] - corners[a]))
    if len(points) < 3:
        return np.zeros((0, 3))
    q = np.unique(np.round(np.array(points), 12), axis=0)
    if len(q) < 3:
        return np.zeros((0, 3))
    c = q.mean(axis=0)
    u = q[np.argmax(np.linalg.norm(q - c, axis=1))] - c
    w = np.cross(n, u)
    order = np.argsort(np.arctan2((q - c) @ w, (q - c) @ u))
    return np.asarray(q[order])


def scene_limits3(
    positions: np.ndarray,
    box: float | None,
    path: Path | None = None,
    obstacles: Sequence[Any] = (),
) -> tuple[np.ndarray, np.ndarray]:
    """Per axis, the range a picture of a 3D flight shows: the cube [0, L] in a periodic
    box; in open space every position of ``positions`` (any shape (..., 3)), the
    waypoints of ``path``, the spheres, the cylinders' discs and the plane of a
    half-space square to an axis when it lies within one span of the rest (as the
    browser page does), with a margin."""
    if box:
        return _span3(positions, box)
    from flocknav.scenarios.paths import Waypoints

    pts = [np.asarray(positions, dtype=float).reshape(-1, 3)]
    if isinstance(path, Waypoints) and path.dim == 3:
        pts.append(path.array)
    lo = np.nanmin(np.vstack(pts), axis=0)
    hi = np.nanmax(np.vstack(pts), axis=0)
    span = float(max(hi - lo))
    for o in obstacles:
        if hasattr(o, "normal") and len(o.normal) == 3:
            n, q = np.asarray(o.normal, dtype=float), np.asarray(o.point, dtype=float)
            a = int(np.argmax(np.abs(n)))
            if abs(n[a]) > 1.0 - 1e-9 and lo[a] - span <= q[a] <= hi[a] + span:
                pts.append(np.where(np.arange(3) == a, q[a], np.nan)[None])
    for o in obstacles:
        if hasattr(o, "center") and len(o.center) == 3:
            pts.append(np.array(o.center) + float(o.radius) * np.vstack([-np.ones(3), np.ones(3)]))
        elif hasattr(o, "center_xy"):
            r = float(o.radius)
            z = float(np.nanmean(pts[0][:, 2]))
            pts.append(np.array([[o.center_xy[0] - r, o.center_xy[1] - r, z],
                                 [o.center_xy[0] + r, o.center_xy[1] + r, z]]))  # fmt: skip
    return _span3(np.vstack(pts), None)


def _path3d(ax: Any, path: Path | None, axes: tuple[int, ...] = (0, 1, 2)) -> None:
    """3D waypoints, dashed, their points marked (closed: back to the first); projected on
    ``axes`` (two of them) in a top or side view. Nothing for a constant heading."""
    from flocknav.scenarios.paths import Waypoints

    if not isinstance(path, Waypoints) or path.dim != 3:
        return
    pts = path.array
    if path.closed:
        pts = np.vstack([pts, pts[:1]])
    ax.plot(*(pts[:, a] for a in axes), "k--", lw=0.9, marker="o", ms=2.5, label="path")


def _obstacle2d(ax: Axes, o: Any, axes: tuple[int, int], lo: np.ndarray, hi: np.ndarray) -> None:
    """A 3D obstacle seen in a top (x-y) or side (x-z) view, in grey."""
    from matplotlib.patches import Circle, Rectangle

    a, b = axes
    if hasattr(o, "center") and len(o.center) == 3:  # Sphere: its outline
        ax.add_patch(Circle((o.center[a], o.center[b]), o.radius, color="grey", alpha=0.5))
    elif hasattr(o, "center_xy"):  # Cylinder: a disc from above, a band from the side
        (cx, cy), r = o.center_xy, float(o.radius)
        if b == 1:
            ax.add_patch(Circle((cx, cy), r, color="grey", alpha=0.5))
        else:
            ax.add_patch(Rectangle((cx - r, lo[b]), 2 * r, hi[b] - lo[b], color="grey", alpha=0.5))
    elif hasattr(o, "normal") and len(o.normal) == 3:  # HalfSpace: its plane through the view
        n, p = np.asarray(o.normal, dtype=float), np.asarray(o.point, dtype=float)
        c = 3 - a - b
        rest = n[c] * (0.5 * (lo[c] + hi[c]) - p[c])  # the plane at the middle of the hidden axis
        if abs(n[a]) < 1e-12 and abs(n[b]) < 1e-12:
            return  # parallel to the view
        t = np.linspace(-1.0, 1.0, 2) * 2.0 * float(max(hi - lo))
        mid = p[[a, b]] - n[[a, b]] * rest / float(n[a] ** 2 + n[b] ** 2)
        ax.plot(mid[0] - n[b] * t, mid[1] + n[a] * t, color="grey", lw=3)


def _cube(ax: Axes3D, side: float) -> None:
    """The twelve edges of the cube [0, side]^3."""
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)]) * side
    for a in range(8):
        for b in range(a + 1, 8):
            if np.count_nonzero(corners[a] != corners[b]) == 1:
                ax.plot(*zip(corners[a], corners[b], strict=True), color="black", lw=0.6)


def projection(
    positions: np.ndarray,
    headings: np.ndarray,
    layers: np.ndarray,
    plane: str = "top",
    *,
    box: float | None = None,
    arrow: float | None = None,
    hops: int = 2,
    limits: tuple[np.ndarray, np.ndarray] | None = None,
    obstacles: Sequence[Any] = (),
    path: Path | None = None,
    ax: Axes | None = None,
) -> Axes:
    """A 3D snapshot seen from above (``plane="top"``: x-y) or from the side (``"side"``: x-z).

    Arrows are the headings projected on the plane (short ones point out of it);
    ``obstacles`` and ``path`` as in :func:`quiver3d`, projected (a half-space
    as the line where its plane cuts the view's middle).
    """
    if plane not in _PLANES:
        raise ValueError(f"plane: got {plane!r}, must be one of {', '.join(_PLANES)}")
    ax = _axes(ax)
    (a, b), (xa, ya) = _PLANES[plane]
    pos = np.asarray(positions, dtype=float)
    e = np.asarray(headings, dtype=float)
    lay = np.asarray(layers)
    lo, hi = limits if limits is not None else _span3(pos, box)
    length = arrow if arrow else float(max(hi - lo)) / 20
    styles = layer_styles(hops, ("red", "blue", "purple"))
    for code in sorted(styles, reverse=True):
        sel = lay == code
        if sel.any():
            ax.quiver(pos[sel, a], pos[sel, b], length * e[sel, a], length * e[sel, b],
                      color=styles[code][1], angles="xy", scale_units="xy", scale=1.0,
                      width=0.005 if code == 1 else 0.003)  # fmt: skip
    if box:
        from matplotlib.patches import Rectangle

        ax.add_patch(Rectangle((0, 0), box, box, fill=False, color="black", lw=0.8))
    for o in obstacles:
        _obstacle2d(ax, o, (a, b), lo, hi)
    _path3d(ax, path, (a, b))
    ax.set_xlim(lo[a], hi[a])
    ax.set_ylim(lo[b], hi[b])
    ax.set_aspect("equal")
    ax.set_xlabel(xa)
    ax.set_ylabel(ya)
    ax.set_title(f"{plane} view ({xa}-{ya})", fontsize="medium")
    return ax


def snapshot3d(
    positions: np.ndarray,
    headings: np.ndarray,
    layers: np.ndarray,
    *,
    box: float | None = None,
    arrow: float | None = None,
    title: str | None = None,
    hops: int = 2,
    view: tuple[float, float] = VIEW_3D,
    obstacles: Sequence[Any] = (),
    path: Path | None = None,
    limits: tuple[np.ndarray, np.ndarray] | None = None,
    fig: Figure | None = None,
) -> Figure:
    """A 3D snapshot: arrows coloured by layer in a 3D view, with top (x-y) and side (x-z)
    views beside it; returns the Figure.

    ``positions`` and ``headings`` (unit vectors) are (N, 3); ``box`` the
    periodic cube's side (None: open space, the view fits the drones);
    ``view`` the 3D camera's (elevation, azimuth) in degrees; ``obstacles``
    3D obstacles (spheres, vertical cylinders, half-spaces), drawn in grey in
    every view, and ``path`` 3D waypoints, dashed (see :func:`quiver3d`);
    ``limits`` the (lo, hi) per axis of every view (default: the cube, or the
    drones' bounds). ``fig``: draw into this (empty) figure.
    """
    import matplotlib.pyplot as plt

    fig = fig if fig is not None else plt.figure(figsize=(13, 7.5))
    grid = fig.add_gridspec(2, 2, width_ratios=(1.75, 1.0), hspace=0.3)
    _snapshot3d_panels(fig, grid[:, 0], (grid[0, 1], grid[1, 1]), positions, headings, layers,
                       box=box, arrow=arrow, hops=hops, view=view, obstacles=obstacles,
                       path=path, limits=limits)  # fmt: skip
    if title:
        fig.suptitle(title)
    return fig


def _snapshot3d_panels(
    fig: Figure,
    main: Any,
    sides: tuple[Any, Any],
    positions: np.ndarray,
    headings: np.ndarray,
    layers: np.ndarray,
    *,
    box: float | None,
    arrow: float | None,
    hops: int,
    view: tuple[float, float],
    obstacles: Sequence[Any] = (),
    path: Path | None = None,
    limits: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    pos = np.asarray(positions, dtype=float)
    limits = _span3(pos, box) if limits is None else limits
    ax3 = fig.add_subplot(main, projection="3d")
    quiver3d(pos, headings, layers, box=box, arrow=arrow, hops=hops, limits=limits,
             obstacles=obstacles, path=path, ax=ax3)  # fmt: skip
    ax3.view_init(elev=view[0], azim=view[1])
    for spec, plane in zip(sides, ("top", "side"), strict=True):
        projection(pos, headings, layers, plane, box=box, arrow=arrow, hops=hops, limits=limits,
                   obstacles=obstacles, path=path, ax=fig.add_subplot(spec))  # fmt: skip


def deviation3d(
    steps: np.ndarray,
    headings: np.ndarray,
    reference: np.ndarray | None,
    *,
    alpha: np.ndarray | None = None,
    consistency: np.ndarray | None = None,
    ax: Axes | None = None,
) -> Axes:
    """Each drone's angle to the demanded heading over time in 3D, Deg(k) as an inset.

    ``headings`` is (S, N, 3) unit vectors; ``reference`` the unit ``e_d``,
    or None for the normalised mean heading of each step (VEM); the angle is
    ``atan2(|e_i x e_d|, e_i . e_d)``. ``alpha`` (N,) marks drones drawn in red.
    """
    ax = _axes(ax)
    e = np.asarray(headings, dtype=float)
    if reference is None:
        mean = e.sum(axis=1)
        norm = np.linalg.norm(mean, axis=1, keepdims=True)
        ref = np.where(norm > 0.0, mean / np.where(norm > 0.0, norm, 1.0), [1.0, 0.0, 0.0])
    else:
        ref = np.broadcast_to(np.asarray(reference, dtype=float), (e.shape[0], 3))
    cross = np.linalg.norm(np.cross(e, ref[:, None, :]), axis=-1)
    dev = np.arctan2(cross, np.einsum("snk,sk->sn", e, ref))
    for i in range(e.shape[1]):
        red = alpha is not None and alpha[i]
        ax.plot(steps, dev[:, i], lw=0.6, color="red" if red else _cycle_colour(i))
    ax.set_xlabel("time step k")
    ax.set_ylabel(r"angle$(e_i, e_d)$ (rad)")
    ax.set_ylim(0, math.pi)
    if consistency is not None:
        inset = ax.inset_axes((0.5, 0.5, 0.45, 0.4))
        inset.plot(steps, consistency, color="black", lw=1.0)
        inset.set_title("Deg(k)", fontsize="small")
        inset.tick_params(labelsize="x-small")
        inset.set_ylim(min(0.5, float(np.nanmin(consistency))), 1.0)
    return ax


def trajectories3d(
    positions: np.ndarray,
    layers: np.ndarray,
    *,
    box: float | None = None,
    hops: int = 2,
    view: tuple[float, float] = VIEW_3D,
    ax: Axes3D | None = None,
) -> Axes3D:
    """Each drone's 3D path, coloured by its layer ``layers`` (N,) (e.g. at the last step).

    ``positions`` is (S, N, 3); in the periodic cube (``box``) a path is
    broken where it wraps around.
    """
    if ax is None:
        import matplotlib.pyplot as plt

        ax = plt.figure(figsize=(7, 7)).add_subplot(projection="3d")
    pos = np.asarray(positions, dtype=float)
    lay = np.asarray(layers)
    styles = layer_styles(hops, ("red", "blue", "purple"))
    for code in sorted(styles, reverse=True):
        name, colour = styles[code]
        for n, i in enumerate(np.flatnonzero(lay == code)):
            line = _unwrapped(pos[:, i], box)
            ax.plot(line[:, 0], line[:, 1], line[:, 2], color=colour, lw=0.7,
                    label=f"{name} ({int((lay == code).sum())})" if n == 0 else None)  # fmt: skip
    _frame3d(ax, _span3(pos, box), box, view)
    return ax


def _unwrapped(line: np.ndarray, box: float | None) -> np.ndarray:
    """A drone's path (S, 3), broken (a NaN row) where it wraps around the periodic cube."""
    if not box:
        return line
    jump = np.abs(np.diff(line, axis=0)).max(axis=1) > box / 2
    return np.insert(line, np.flatnonzero(jump) + 1, np.nan, axis=0)


def _frame3d(
    ax: Axes3D, limits: tuple[np.ndarray, np.ndarray], box: float | None,
    view: tuple[float, float],
) -> None:  # fmt: skip
    """The cube (periodic), the limits, equal scales, the camera, the labels and legend."""
    lo, hi = limits
    if box:
        _cube(ax, float(box))
    _limits3d(ax, lo, hi)
    ax.view_init(elev=view[0], azim=view[1])
    if ax.get_legend_handles_labels()[1]:
        ax.legend(loc="upper left", fontsize="small")


def flight_trajectories3d(
    positions: np.ndarray,
    *,
    informed: np.ndarray,
    following: np.ndarray,
    path: Path | None = None,
    obstacles: Sequence[Any] = (),
    box: float | None = None,
    view: tuple[float, float] = VIEW_3D,
    limits: tuple[np.ndarray, np.ndarray] | None = None,
    ax: Axes3D | None = None,
) -> Axes3D:
    """A 3D flight's paths (Figures 9-10 in 3D): informed red, followers blue, detached black.

    ``positions`` is (S, N, 3); ``informed`` and ``following`` bool (N,)
    (the informed drones' group at the end); the path (dashed) and the
    obstacles (grey, as in :func:`quiver3d`) drawn when given; ``limits``
    default to :func:`scene_limits3`. In the periodic cube a path is broken
    where it wraps around.
    """
    if ax is None:
        import matplotlib.pyplot as plt

        ax = plt.figure(figsize=(7, 7)).add_subplot(projection="3d")
    pos = np.asarray(positions, dtype=float)
    informed = np.asarray(informed, dtype=bool)
    following = np.asarray(following, dtype=bool)
    groups = (
        (~informed & ~following, "black", "left the flock"),
        (~informed & following, "blue", "followers"),
        (informed, "red", "informed drone"),
    )
    for sel, colour, label in groups:
        for n, i in enumerate(np.flatnonzero(sel)):
            line = _unwrapped(pos[:, i], box)
            ax.plot(line[:, 0], line[:, 1], line[:, 2], color=colour,
                    lw=1.2 if colour == "red" else 0.7,
                    label=f"{label} ({int(sel.sum())})" if n == 0 else None)  # fmt: skip
    limits = scene_limits3(pos, box, path, obstacles) if limits is None else limits
    for o in obstacles:
        _obstacle3d(ax, o, *limits)
    _path3d(ax, path)
    _frame3d(ax, limits, box, view)
    return ax


def _figure3d(traj: Trajectory, trial: int, i: int, k: int) -> Figure:
    """:func:`figure` of a 3D alignment recording (or of a flight: :func:`_flight_figure3d`)."""
    import matplotlib.pyplot as plt

    from flocknav.trajectory import consistency_series

    if traj.kind != "align":
        return _flight_figure3d(traj, trial, i, k)
    pos, e = traj.positions(trial), traj.directions(trial)
    fig = plt.figure(figsize=(19, 7.5))
    grid = fig.add_gridspec(2, 3, width_ratios=(1.75, 1.0, 1.6), hspace=0.3)
    _snapshot3d_panels(fig, grid[:, 0], (grid[0, 1], grid[1, 1]), pos[-1], e[-1],
                       traj.layer[i, k - 1], box=traj.box, arrow=None, hops=traj.hops,
                       view=VIEW_3D)  # fmt: skip
    right = fig.add_subplot(grid[:, 2])
    deviation3d(traj.steps[:k], e, traj.reference_vector(), alpha=traj.layer[i, 0] == 1,
                consistency=consistency_series(traj, trial), ax=right)  # fmt: skip
    fig.suptitle(f"step {int(traj.steps[k - 1])}")
    return fig


def _flight_figure3d(traj: Trajectory, trial: int, i: int, k: int) -> Figure:
    """:func:`figure` of a 3D flight: the last snapshot in 3D with its top and side views,
    and the flight's 3D trajectories, the obstacles and the path drawn in every view, all
    over the whole flight's extent."""
    import matplotlib.pyplot as plt

    from flocknav.scenarios.serialise import scenario_from_dict

    scenario = scenario_from_dict(traj.config["scenario"])
    params = traj.params
    pos, e = traj.positions(trial), traj.directions(trial)
    limits = scene_limits3(pos, traj.box, scenario.path, scenario.obstacles)
    fig = plt.figure(figsize=(19, 7.5))
    grid = fig.add_gridspec(2, 3, width_ratios=(1.75, 1.0, 1.75), hspace=0.3)
    _snapshot3d_panels(fig, grid[:, 0], (grid[0, 1], grid[1, 1]), pos[-1], e[-1],
                       traj.layer[i, k - 1], box=traj.box, arrow=None, hops=traj.hops,
                       view=VIEW_3D, obstacles=scenario.obstacles, path=scenario.path,
                       limits=limits)  # fmt: skip
    informed = np.arange(pos.shape[1]) < params["informed"]
    following = traj.following[i] if traj.following is not None else informed
    right = fig.add_subplot(grid[:, 2], projection="3d")
    flight_trajectories3d(pos, informed=informed, following=following, path=scenario.path,
                          obstacles=scenario.obstacles, box=traj.box, limits=limits,
                          ax=right)  # fmt: skip
    right.set_title("trajectories", fontsize="medium")
    fig.suptitle(
        f"{traj.kind} 3D: step {int(traj.steps[k - 1])}, k_beta = "
        f"{params['k_beta']:g}, regulation {'on' if params['regulation'] else 'off'}"
    )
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
