"""Obstacles behind one small interface (docs/model.md section 6.2).

Every obstacle has a detection radius (a drone detects it when its signed
distance is <= the radius) and an avoidance heading: a fixed angle, or
``None`` for "along the boundary, in the sense closer to the drone's
heading". Signed distances are positive in free space, negative inside.
Each kind offers the same small interface: ``kind`` and ``geometry()`` (what
the compiled kernel reads: see :mod:`flocknav.kernels.obstacles`),
``detection``, ``heading``, ``dim`` and ``distance(points)``.

In 3D (docs/3d.md, "3D flights"): :class:`HalfSpace` (a plane with its
outward normal: walls, :func:`ground`), :class:`Sphere` and the vertical
:class:`Cylinder` (axis along z: buildings, trees). Their fixed avoidance
heading is a unit vector, or ``None`` for "along the surface": the drone's
heading projected on the tangent plane at its nearest surface point.

>>> w = wall(13.0)
>>> w.distance(np.array([[12.0, 5.0], [13.5, 0.0]])).tolist()
[1.0, -0.5]
>>> Disc((0.0, 0.0), 1.0).distance(np.array([[3.0, 4.0]])).tolist()
[4.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flocknav.params import check_coordinates, check_real


def _check_common(detection: float, heading: float | None) -> None:
    check_real("obstacle.detection", detection, gt=0.0)
    if heading is not None:
        check_real("obstacle.heading", heading)


def _point(name: str, p: tuple[float, float], unit: bool = False) -> tuple[float, float]:
    """A finite 2-vector; at most 1e100 in magnitude unless ``unit`` (a direction)."""
    q = (float(p[0]), float(p[1]))
    if not all(math.isfinite(c) for c in q):
        raise ValueError(f"{name}: got {p}, coordinates must be finite")
    if not unit:
        check_coordinates(name, q)
    return q


@dataclass(frozen=True)
class HalfPlane:
    """Everything behind a straight boundary through ``point``.

    ``normal`` is a vector (any length > 0) perpendicular to the boundary,
    pointing into free space: the obstacle is where (p - point) . n < 0.
    It is stored normalised.
    """

    point: tuple[float, float]
    normal: tuple[float, float]
    detection: float = 1.0
    heading: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _point("obstacle.point", self.point))
        nx, ny = _point("obstacle.normal", self.normal, unit=True)
        norm = math.hypot(nx, ny)
        if norm == 0.0:
            raise ValueError(f"obstacle.normal: got {self.normal}, must be a non-zero vector")
        object.__setattr__(self, "normal", (nx / norm, ny / norm))
        _check_common(self.detection, self.heading)

    kind = 0
    dim = 2

    def geometry(self) -> tuple[float, float, float, float]:
        return (*self.point, *self.normal)

    def distance(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        g = self.geometry()
        d: np.ndarray = (p[:, 0] - g[0]) * g[2] + (p[:, 1] - g[1]) * g[3]
        return d


def wall(x: float = 13.0, detection: float = 1.0, heading: float | None = math.pi / 2) -> HalfPlane:
    """The paper's infinite wall x = x_obs, with free space at x < x_obs (section 4.3.2)."""
    check_real("obstacle.x", x)
    return HalfPlane((x, 0.0), (-1.0, 0.0), detection, heading)


@dataclass(frozen=True)
class Disc:
    """A round obstacle of ``radius`` around ``center``."""

    center: tuple[float, float]
    radius: float
    detection: float = 1.0
    heading: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _point("obstacle.center", self.center))
        check_real("obstacle.radius", self.radius, gt=0.0)
        _check_common(self.detection, self.heading)

    kind = 1
    dim = 2

    def geometry(self) -> tuple[float, float, float, float]:
        return (*self.center, self.radius, 0.0)

    def distance(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        d: np.ndarray = np.hypot(p[:, 0] - self.center[0], p[:, 1] - self.center[1]) - self.radius
        return d


@dataclass(frozen=True)
class Segment:
    """A thin straight wall from ``a`` to ``b``; crossing it counts as a collision."""

    a: tuple[float, float]
    b: tuple[float, float]
    detection: float = 1.0
    heading: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "a", _point("obstacle.a", self.a))
        object.__setattr__(self, "b", _point("obstacle.b", self.b))
        if self.a == self.b:
            raise ValueError(f"obstacle.b: got {self.b}, a segment needs two distinct ends")
        _check_common(self.detection, self.heading)

    kind = 2
    dim = 2

    def geometry(self) -> tuple[float, float, float, float]:
        return (*self.a, *self.b)

    def distance(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        a = np.array(self.a)
        e = np.array(self.b) - a
        t = np.clip(((p - a) @ e) / (e @ e), 0.0, 1.0)
        return np.asarray(np.hypot(*(p - a - t[:, None] * e).T))


def _vector3(name: str, v: tuple[float, ...], unit: bool) -> tuple[float, float, float]:
    """A finite 3-vector: normalised when ``unit`` (then it must not be zero), else at
    most 1e100 in magnitude."""
    try:
        q = tuple(float(c) for c in v)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: got {v!r}, must be 3 numbers (x, y, z)") from None
    if len(q) != 3:
        raise ValueError(f"{name}: got {v!r}, must be 3 numbers (x, y, z)")
    if not all(math.isfinite(c) for c in q):
        raise ValueError(f"{name}: got {v}, coordinates must be finite")
    if unit:
        norm = math.hypot(*q)  # (the sum of squares overflowed for (1e200, 1e200, 0))
        if not norm > 0.0:
            raise ValueError(f"{name}: got {v}, must be a non-zero vector")
        q = (q[0] / norm, q[1] / norm, q[2] / norm)
    else:
        check_coordinates(name, q)
    return q[0], q[1], q[2]


def _check_common3(obj: Any) -> None:
    check_real("obstacle.detection", obj.detection, gt=0.0)
    heading = obj.heading
    if heading is not None:
        object.__setattr__(obj, "heading", _vector3("obstacle.heading", heading, unit=True))


def _points3(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points: got shape {p.shape}, must be (M, 3)")
    return p


@dataclass(frozen=True)
class HalfSpace:
    """Everything behind a plane through ``point`` (3D; walls, the ground).

    ``normal`` (any length > 0, stored normalised) points into free space:
    the obstacle is where (p - point) . n < 0. ``heading``: a fixed
    avoidance heading (a 3-vector, stored normalised) or None: along the
    surface.
    """

    point: tuple[float, float, float]
    normal: tuple[float, float, float]
    detection: float = 1.0
    heading: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vector3("obstacle.point", self.point, unit=False))
        object.__setattr__(self, "normal", _vector3("obstacle.normal", self.normal, unit=True))
        _check_common3(self)

    kind = 0
    dim = 3

    def geometry(self) -> tuple[float, ...]:
        return (*self.point, *self.normal)

    def distance(self, points: np.ndarray) -> np.ndarray:
        p = _points3(points)
        return np.asarray((p - np.array(self.point)) @ np.array(self.normal))


@dataclass(frozen=True)
class Sphere:
    """A ball of ``radius`` around ``center`` (3D)."""

    center: tuple[float, float, float]
    radius: float
    detection: float = 1.0
    heading: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vector3("obstacle.center", self.center, unit=False))
        check_real("obstacle.radius", self.radius, gt=0.0)
        object.__setattr__(self, "radius", float(self.radius))
        _check_common3(self)

    kind = 1
    dim = 3

    def geometry(self) -> tuple[float, ...]:
        return (*self.center, self.radius, 0.0, 0.0)

    def distance(self, points: np.ndarray) -> np.ndarray:
        p = _points3(points)
        return np.asarray(np.linalg.norm(p - np.array(self.center), axis=1) - self.radius)


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder (axis along z, infinite) of ``radius`` around ``center_xy`` (3D)."""

    center_xy: tuple[float, float]
    radius: float
    detection: float = 1.0
    heading: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_xy", _point("obstacle.center_xy", self.center_xy))
        check_real("obstacle.radius", self.radius, gt=0.0)
        object.__setattr__(self, "radius", float(self.radius))
        _check_common3(self)

    kind = 2
    dim = 3

    def geometry(self) -> tuple[float, ...]:
        return (*self.center_xy, self.radius, 0.0, 0.0, 0.0)

    def distance(self, points: np.ndarray) -> np.ndarray:
        p = _points3(points)
        cx, cy = self.center_xy
        return np.asarray(np.hypot(p[:, 0] - cx, p[:, 1] - cy) - self.radius)


def ground(z: float = 0.0, detection: float = 1.0,
           heading: tuple[float, float, float] | None = None) -> HalfSpace:  # fmt: skip
    """The ground: the half-space below the plane at height ``z`` (free space above)."""
    check_real("obstacle.z", z)
    return HalfSpace((0.0, 0.0, z), (0.0, 0.0, 1.0), detection, heading)


def wall3d(
    x: float = 13.0,
    detection: float = 1.0,
    heading: tuple[float, float, float] | None = (0.0, 1.0, 0.0),
) -> HalfSpace:
    """The paper's wall x = x_obs in 3D (a vertical plane), free space at x < x_obs."""
    check_real("obstacle.x", x)
    return HalfSpace((x, 0.0, 0.0), (-1.0, 0.0, 0.0), detection, heading)


Obstacle = HalfPlane | Disc | Segment
Obstacle3 = HalfSpace | Sphere | Cylinder


def encode(obstacles: tuple[Obstacle, ...]) -> tuple[np.ndarray, ...]:
    """Arrays for the kernel: kinds, geometry (M, 4), detection radii, fixed headings."""
    m = len(obstacles)
    kinds = np.array([o.kind for o in obstacles], dtype=np.int64)
    geom = np.array([o.geometry() for o in obstacles], dtype=float).reshape(m, 4)
    detect = np.array([o.detection for o in obstacles], dtype=float)
    fixed = np.array([math.nan if o.heading is None else o.heading for o in obstacles], dtype=float)
    return kinds, geom, detect, fixed


def encode3(obstacles: tuple[Obstacle3, ...]) -> tuple[np.ndarray, ...]:
    """Arrays for the 3D kernel: kinds, geometry (M, 6), detection radii, fixed headings (M, 3).

    (A heading row of NaN: along the surface.)
    """
    m = len(obstacles)
    kinds = np.array([o.kind for o in obstacles], dtype=np.int64)
    geom = np.array([o.geometry() for o in obstacles], dtype=float).reshape(m, 6)
    detect = np.array([o.detection for o in obstacles], dtype=float)
    fixed = np.array([(math.nan,) * 3 if o.heading is None else o.heading for o in obstacles],
                     dtype=float).reshape(m, 3)  # fmt: skip
    return kinds, geom, detect, fixed
