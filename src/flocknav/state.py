"""Swarm states and the paper's initial condition (docs/model.md section 8.2)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flocknav.params import MAX_MAGNITUDE, AlignmentParams


def wrap_angle(theta: np.ndarray) -> np.ndarray:
    """Wrap angles to (-pi, pi]; angles already there are left untouched.

    >>> wrap_angle(np.array([0.5, 3 * np.pi / 2, -np.pi])).round(4).tolist()
    [0.5, -1.5708, 3.1416]
    """
    t = np.asarray(theta, dtype=float)
    inside = (t > -math.pi) & (t <= math.pi)
    w = math.pi - np.mod(math.pi - t, 2 * math.pi)
    w = np.where(w <= -math.pi, w + 2 * math.pi, w)
    return np.where(inside, t, w)


@dataclass(frozen=True, eq=False)
class State:
    """The swarm at one step.

    Attributes:
        positions: float64 (N, 2), x_i(k).
        headings: float64 (N,), theta_i(k) in (-pi, pi].
        alpha: bool (N,), the alpha flags.
        demanded: float64 (N,), the heading each alpha drone flies
            (theta^d of eq. 11; ignored for the others).
    """

    positions: np.ndarray
    headings: np.ndarray
    alpha: np.ndarray
    demanded: np.ndarray

    def __post_init__(self) -> None:
        n = self.headings.shape[0]
        shapes = {
            "positions": ((n, 2), self.positions.shape),
            "alpha": ((n,), self.alpha.shape),
            "demanded": ((n,), self.demanded.shape),
        }
        for name, (want, got) in shapes.items():
            if want != got:
                raise ValueError(f"{name}: got shape {got}, must be {want} for {n} drones")
        for name in ("positions", "headings", "demanded"):
            if not np.isfinite(getattr(self, name)).all():
                raise ValueError(f"{name}: got a NaN or infinite value, must be finite")

        for name in ("positions", "headings", "alpha", "demanded"):
            getattr(self, name).setflags(write=False)

    @property
    def agents(self) -> int:
        return int(self.headings.shape[0])


def paper_initial_state(params: AlignmentParams, rng: np.random.Generator) -> State:
    """The initial condition of the paper's section 4.1.

    Draws, in this order, x then y of every drone uniform on [0, L) and
    every heading uniform on [0, 2 pi) (stored wrapped to (-pi, pi]); then
    the informed drones 0 .. informed-1 are put at the corner (0, 0) with the
    reference heading. Nothing else is drawn, so a trial's stream is fully
    determined by its seed.
    """
    x, y, theta = paper_draws(params, rng, wrap_angle(np.array(params.reference)))
    alpha = np.zeros(params.agents, dtype=bool)
    alpha[: params.informed] = True
    demanded = np.where(alpha, theta, 0.0)
    return State(np.column_stack([x, y]), theta, alpha, demanded)


def paper_draws(
    params: AlignmentParams, rng: np.random.Generator, start_heading: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, y and the headings of :func:`paper_initial_state` (the informed drones
    0 .. informed-1 at (0, 0) with ``start_heading``, the wrapped reference)."""
    n, box, m = params.agents, params.box, params.informed
    x = rng.uniform(0.0, box, n)
    y = rng.uniform(0.0, box, n)
    if params.boundary == "periodic":  # uniform() can round up to L itself
        x[x >= box] = 0.0
        y[y >= box] = 0.0
    theta = wrap_angle(rng.uniform(0.0, 2 * math.pi, n))
    x[:m] = 0.0
    y[:m] = 0.0
    theta[:m] = start_heading
    return x, y, theta


def check_given(kind: type[Any], params: Any, state: Any) -> None:
    """Refuse a state given to start a run from, that does not fit ``params``.

    It must be a ``kind`` (:class:`State`, or a flight's ``FlightState``) of
    ``params.agents`` drones, inside ``params.space``, and no farther out than
    1e100 (a run that starts there could overflow).
    """
    if not isinstance(state, kind):
        raise ValueError(f"state: got {type(state).__name__}, must be a {kind.__name__}")
    if state.agents != params.agents:
        raise ValueError(f"state: has {state.agents} drones, params.agents is {params.agents}")
    if not params.space.contains(state.positions):
        raise ValueError(
            f"state: positions must lie in [0, {params.box:g}) in the periodic box of side "
            f"{params.box:g}"
        )
    if (big := float(np.abs(state.positions).max(initial=0.0))) > MAX_MAGNITUDE:
        raise ValueError(
            f"state: positions reach {big:g}, must be at most {MAX_MAGNITUDE:g} in magnitude "
            "(larger values overflow the simulation)"
        )


@dataclass(frozen=True, eq=False)
class State3:
    """The swarm at one step of a 3D trial (docs/3d.md).

    Attributes:
        positions: float64 (N, 3), x_i(k).
        headings: float64 (N, 3), the unit headings e_i(k).
        alpha: bool (N,), the alpha flags.
        demanded: float64 (N, 3), the unit heading each alpha drone flies
            (ignored for the others).
    """

    positions: np.ndarray
    headings: np.ndarray
    alpha: np.ndarray
    demanded: np.ndarray

    def __post_init__(self) -> None:
        n = self.alpha.shape[0] if self.alpha.ndim == 1 else -1
        shapes = {
            "alpha": ((n,), self.alpha.shape),
            "positions": ((n, 3), self.positions.shape),
            "headings": ((n, 3), self.headings.shape),
            "demanded": ((n, 3), self.demanded.shape),
        }
        for name, (want, got) in shapes.items():
            if want != got:
                raise ValueError(f"{name}: got shape {got}, must be {want} for {n} drones")
        for name in ("positions", "headings", "demanded"):
            if not np.isfinite(getattr(self, name)).all():
                raise ValueError(f"{name}: got a NaN or infinite value, must be finite")
        for name in ("headings", "demanded"):
            norms = np.linalg.norm(getattr(self, name), axis=1)
            rows = norms if name == "headings" else norms[self.alpha]
            if rows.size and float(np.abs(rows - 1.0).max()) > 1e-9:
                raise ValueError(f"{name}: got vectors of length {float(rows.max()):g} or "
                                 "other than 1, must be unit vectors")  # fmt: skip
        for name in ("positions", "headings", "alpha", "demanded"):
            getattr(self, name).setflags(write=False)

    @property
    def agents(self) -> int:
        return int(self.alpha.shape[0])


def unit_vectors(cos_polar: np.ndarray, azimuth: np.ndarray) -> np.ndarray:
    """Unit vectors (N, 3) of the given cosines of the polar angle (from +z) and azimuths."""
    c = np.asarray(cos_polar, dtype=float)
    s = np.sqrt(np.maximum(0.0, 1.0 - c * c))
    return np.column_stack([s * np.cos(azimuth), s * np.sin(azimuth), c])


def initial_state_3d(params: AlignmentParams, rng: np.random.Generator) -> State3:
    """The paper's initial condition in 3D (SPEC section 10).

    Draws, in this order, x, then y, then z of every drone uniform on [0, L);
    then the cosine of every heading's polar angle uniform on [-1, 1], then
    every azimuth uniform on [0, 2 pi) (headings uniform on the sphere). The
    informed drones 0 .. informed-1 are then put at the origin with the
    demanded heading :attr:`AlignmentParams.heading_vector`.
    """
    n = params.agents
    pos = np.column_stack([rng.uniform(0.0, params.box, n) for _ in range(3)])
    if params.boundary == "periodic":  # uniform() can round up to L itself
        pos[pos >= params.box] = 0.0
    cos_polar = rng.uniform(-1.0, 1.0, n)
    azimuth = rng.uniform(0.0, 2 * math.pi, n)
    e = unit_vectors(cos_polar, azimuth)
    alpha = np.zeros(n, dtype=bool)
    alpha[: params.informed] = True
    pos[alpha] = 0.0
    demanded = np.zeros((n, 3))
    demanded[alpha] = params.heading_vector
    e[alpha] = demanded[alpha]
    return State3(pos, e, alpha, demanded)


def initial_state(params: AlignmentParams, rng: np.random.Generator) -> State | State3:
    """The paper's initial condition in ``params.dim`` dimensions (2D or 3D, as above)."""
    return initial_state_3d(params, rng) if params.dim == 3 else paper_initial_state(params, rng)


def consistency_3d(
    headings: np.ndarray, reference: np.ndarray | None, alpha: np.ndarray | None = None
) -> float:
    """Deg in any dimension: 1 - mean over non-alpha drones of angle(e_i, e_d) / pi.

    angle = atan2(|e_i x e_d|, e_i . e_d); ``reference`` None: VEM's
    normalised mean heading ((1, 0, 0) if the mean is 0).
    """
    e = np.asarray(headings, dtype=float)
    if reference is None:
        total = e.sum(axis=0)
        norm = float(np.linalg.norm(total))
        ref = total / norm if norm > 0.0 else np.array([1.0, 0.0, 0.0])
    else:
        ref = np.asarray(reference, dtype=float)
    free = np.ones(len(e), bool) if alpha is None else ~np.asarray(alpha, dtype=bool)
    if not free.any():
        return 1.0
    cross = np.linalg.norm(np.cross(e[free], ref), axis=1)
    dev = float(np.arctan2(cross, e[free] @ ref).sum())
    return (math.pi - dev / int(free.sum())) / math.pi


def polarisation_3d(headings: np.ndarray) -> float:
    """phi = |mean e_i|."""
    return float(np.linalg.norm(np.asarray(headings, dtype=float).mean(axis=0)))
