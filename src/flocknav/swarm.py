"""Swarm metrics of recorded snapshots (docs/realworld.md section 4).

Flights measure cohesion, connectivity and the closest pair at every step
themselves (``Scenario.swarm_metrics``); the algebraic connectivity, an
eigenvalue problem of O(N^3) a step, is computed here from snapshots, on
request.

>>> import numpy as np
>>> round(algebraic_connectivity(np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]]), radius=0.6), 12)
1.0
"""

from __future__ import annotations

import numpy as np

from flocknav.params import check_length


def interaction_graph(positions: np.ndarray, radius: float, box: float | None = None) -> np.ndarray:
    """The adjacency matrix (bool (N, N)) of links ``0 < d <= radius`` (minimum images in a box).

    ``positions``: (N, 2), or (N, 3) for a 3D flight (the periodic cube of side ``box``).
    """
    check_length("radius", radius)
    if box is not None:
        check_length("box", box)
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"positions: got shape {p.shape}, must be (N, 2) or (N, 3)")
    d = p[None, :, :] - p[:, None, :]
    if box is not None:
        d -= box * np.round(d / box)
    d2 = (d * d).sum(axis=-1)
    adjacency: np.ndarray = (d2 > 0.0) & (d2 <= radius * radius)
    return adjacency


def algebraic_connectivity(
    positions: np.ndarray, radius: float, box: float | None = None
) -> float | np.ndarray:
    """lambda_2 of the Laplacian L = D - A of the interaction graph (links 0 < d <= radius).

    ``positions``: (N, 2), or (T, N, 2) snapshots (then one value a
    snapshot, float64 (T,)); in 3D (N, 3) or (T, N, 3). Zero exactly when
    the graph is disconnected (in exact arithmetic; here up to rounding,
    ~1e-15 N), and 0.0 for fewer than two drones. ``box``: the side of the
    periodic box (None: the open plane).
    """
    p = np.asarray(positions, dtype=float)
    if p.ndim == 3:
        return np.array([algebraic_connectivity(frame, radius, box) for frame in p])
    a = interaction_graph(p, radius, box).astype(float)
    if a.shape[0] < 2:
        return 0.0
    laplacian = np.diag(a.sum(axis=1)) - a
    return float(np.linalg.eigvalsh(laplacian)[1])


__all__ = ["algebraic_connectivity", "interaction_graph"]
