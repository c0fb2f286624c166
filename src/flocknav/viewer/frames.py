"""What a page shows: the picked frames of one trial, in plain arrays (docs/viewer.md).

A :class:`Frames` is the viewer's whole input, independent of the file it
came from: positions and unit headings of N drones at F frames (2D, or 3D
when the recording has a ``z`` variable), the codes of each colouring (by
layer today; a later hop hierarchy adds its own), the recorded step of each
frame, Deg(k) and phi(k) per frame, and the scene (periodic box, path,
obstacles) from the recording's ``config``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flocknav.space import heading_vector

if TYPE_CHECKING:
    from flocknav.trajectory import Trajectory

# Each colouring: its variable, and per code its name, colour and drawing size
# (1 when absent). Codes are uint8 per drone and frame; code 0 (padding) is not drawn.
# The layer colouring's codes are 1 + the hop count in a hop hierarchy.


def layer_colouring(hops: int = 2) -> dict[str, Any]:
    """The ``layer`` colouring: alpha, beta, gamma (or hop 0 .. H), alpha drawn larger."""
    from flocknav.metrics import layer_styles

    codes = {str(c): [name, colour, *([1.6] if c == 1 else [])]
             for c, (name, colour) in layer_styles(hops).items()}  # fmt: skip
    return {"name": "layer", "codes": codes}


LAYER_COLOURING: dict[str, Any] = layer_colouring()


@dataclass(frozen=True, eq=False)
class Frames:
    """The F frames of one trial that a page shows.

    Attributes:
        kind: ``align``, ``navigate`` or ``avoid``.
        steps: int64 (F,), the recorded step of each frame.
        positions: float64 (F, N, D), D = 2 or 3.
        directions: float64 (F, N, D), unit headings.
        colourings: name -> uint8 (F, N) codes (``layer``: 1 alpha, 2 beta, 3 gamma;
            1 + the hop count in a hop hierarchy, whose depth is ``meta["hops"]``).
        deg, phi: float64 (F,): consistency degree (eq. 22) and polarisation.
        box: the periodic box side, or None in the open plane.
        scenario: the flight's scenario as a dict (path, obstacles), or None.
        trial: the trial's index in its file; snapshots: its recorded snapshots
            (before ``every`` and ``max_frames`` picked F of them).
        meta: a few facts for the page's header (model, N, seed ...).
    """

    kind: str
    steps: np.ndarray
    positions: np.ndarray
    directions: np.ndarray
    colourings: dict[str, np.ndarray]
    deg: np.ndarray
    phi: np.ndarray
    box: float | None
    scenario: dict[str, Any] | None
    trial: int
    snapshots: int
    meta: dict[str, Any]

    @property
    def count(self) -> int:
        return int(self.steps.size)

    @property
    def drones(self) -> int:
        return int(self.positions.shape[1])

    @property
    def dims(self) -> int:
        return int(self.positions.shape[2])


def picks(snapshots: int, every: int, max_frames: int | None) -> range:
    """The snapshot indices a page shows: every ``every``-th, the first ``max_frames`` of them."""
    chosen = range(0, snapshots, every)
    return chosen if max_frames is None else chosen[:max_frames]


def load(source: Trajectory | str | Path) -> tuple[Trajectory, np.ndarray | None, Any]:
    """The trajectory, and its ``z`` and 3D headings where the recording has them.

    A path is read with :meth:`Trajectory.read` (every check, those of a 3D
    recording included); a file of a 2D run may still carry its own ``z``
    and ``elevation`` variables (docs/viewer.md, "3D recordings"), read and
    checked here. A Trajectory object is taken as it is (its ``z`` and
    ``elevation``: those of a 3D run).
    """
    from flocknav.trajectory import Trajectory

    if isinstance(source, Trajectory):
        return source, source.z, source.elevation
    if not isinstance(source, str | Path):
        raise ValueError(
            f"trajectory: got {type(source).__name__}, must be a Trajectory or a .nc path"
        )
    path = Path(source)
    traj = Trajectory.read(path)
    if traj.dim == 3:
        return traj, traj.z, traj.elevation
    z, elevation = _read_3d(path, traj)
    return traj, z, elevation


def _read_3d(path: Path, traj: Trajectory) -> tuple[np.ndarray | None, np.ndarray | None]:
    import xarray as xr

    # Trajectory.read has checked the file; only z and elevation are read here.
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        found = {n: ds[n].load() for n in ("z", "elevation") if n in ds.data_vars}
    out: list[np.ndarray | None] = []
    for name in ("z", "elevation"):
        if name not in found:
            out.append(None)
            continue
        da = found[name]
        if da.dims != ("trial", "step", "drone") or da.dtype.kind != "f":
            raise ValueError(
                f"trajectory: {str(path)!r} is damaged: variable {name} must be floating point "
                f"with dimensions (trial, step, drone), got {da.dtype} {da.dims}"
            )
        values = np.asarray(da.values, dtype=np.float64)
        snapshot = np.isfinite(traj.heading)
        if not np.array_equal(np.isfinite(values), snapshot):
            raise ValueError(
                f"trajectory: {str(path)!r} is damaged: variable {name} must be finite exactly "
                "where heading is (the snapshots) and NaN in the padding"
            )
        out.append(values)
    z, elevation = out
    if elevation is not None and z is None:
        raise ValueError(
            f"trajectory: {str(path)!r} is damaged: it has elevation but no z (3D needs both)"
        )
    return z, elevation


def build(
    traj: Trajectory,
    chosen: range,
    trial: int,
    snapshots: int,
    z: np.ndarray | None = None,
    elevation: np.ndarray | None = None,
) -> Frames:
    """The frames ``chosen`` (snapshot indices) of ``trial``, with Deg and phi per frame."""
    i = traj._index(trial)
    idx = np.asarray(chosen, dtype=np.int64)
    theta = traj.heading[i, idx]
    layer = traj.layer[i, idx].astype(np.uint8)
    coords = [traj.x[i, idx], traj.y[i, idx]]
    native = traj.dim == 3 and z is traj.z  # a 3D run: its unit headings and its 3D Deg
    if z is None:
        directions = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    elif native:
        coords.append(z[i, idx])
        directions = traj.directions(trial)[idx]
    else:
        coords.append(z[i, idx])
        lift = np.zeros_like(theta) if elevation is None else elevation[i, idx]
        directions = heading_vector(theta, lift)
    if native:
        deg, phi = order_series_3d(directions, layer == 1, traj.reference_vector())
    else:
        deg, phi = order_series(theta, directions, layer == 1, traj.reference(),
                                three_d=z is not None)  # fmt: skip
    meta = {
        "model": _model(traj),
        "agents": int(traj.x.shape[2]),
        "seed": traj.seed,
        "trial": trial,
        "reference": traj.reference(),
        "hops": traj.hops if traj.hops != 2 else None,
    }
    return Frames(
        kind=traj.kind,
        steps=traj.steps[idx].astype(np.int64),
        positions=np.stack(coords, axis=-1),
        directions=directions,
        colourings={"layer": layer},
        deg=deg,
        phi=phi,
        box=traj.box,
        scenario=traj.config.get("scenario"),
        trial=trial,
        snapshots=snapshots,
        meta=meta,
    )


def _model(traj: Trajectory) -> str | None:
    if traj.kind != "align":
        return None
    from flocknav.params import AlignmentParams

    return AlignmentParams(**traj.params).model


def order_series(
    theta: np.ndarray,
    directions: np.ndarray,
    alpha: np.ndarray,
    reference: float | None,
    *,
    three_d: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Deg(k) and phi(k) of each frame (F, N).

    2D: :func:`flocknav.metrics.consistency_degree` against ``reference``
    (None: the circular mean), alpha drones excluded, and
    :func:`flocknav.metrics.polarisation`. 3D headings of a 2D run's file
    (its own ``z`` and ``elevation``): phi = |mean unit heading|, Deg = 1 -
    mean angle to the mean heading / pi over the non-alpha drones (a 3D
    run's frames use :func:`order_series_3d`).
    """
    from flocknav.metrics import consistency_degree, polarisation

    frames = theta.shape[0]
    deg = np.empty(frames)
    phi = np.empty(frames)
    for k in range(frames):
        if not three_d:
            deg[k] = consistency_degree(theta[k], reference, alpha=alpha[k])
            phi[k] = polarisation(theta[k])
            continue
        u = directions[k]
        mean = u.sum(axis=0)
        phi[k] = float(np.linalg.norm(mean)) / u.shape[0]
        free = ~alpha[k]
        norm = float(np.linalg.norm(mean))
        if not free.any() or norm == 0.0:
            deg[k] = 1.0 if not free.any() else 0.5
            continue
        cos = np.clip(u[free] @ (mean / norm), -1.0, 1.0)
        deg[k] = 1.0 - float(np.arccos(cos).mean()) / math.pi
    return deg, phi


def order_series_3d(
    directions: np.ndarray, alpha: np.ndarray, reference: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """Deg(k) and phi(k) of each frame of a 3D run, as its trial loop computes them.

    :func:`flocknav.state.consistency_3d` against the demanded heading
    ``reference`` (None: the normalised mean heading, VEM), alpha drones
    excluded, and :func:`flocknav.state.polarisation_3d` (docs/3d.md).
    """
    from flocknav.state import consistency_3d, polarisation_3d

    deg = np.array(
        [consistency_3d(u, reference, a) for u, a in zip(directions, alpha, strict=True)]
    )
    phi = np.array([polarisation_3d(u) for u in directions])
    return deg.reshape(-1), phi.reshape(-1)
