"""Paths for the informed drones (docs/model.md section 6.1).

An informed drone steers straight at its current waypoint,
theta^d = atan2(w - x); once within one step (distance <= v0) it advances
to the next; a closed path loops. A constant heading is a path of its own.

In 3D (docs/3d.md, "3D flights") the waypoints have three coordinates and
the drone steers at them in 3D: :func:`rectangle3d` (the paper's lap at an
altitude) and :func:`helix` (a climbing helix); a constant heading may then
also climb (``elevation``).

>>> rectangle().points[2]
(20.9585, 10.9585)
>>> rectangle3d(altitude=5.0).points[2]
(20.9585, 10.9585, 5.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flocknav.params import check_coordinates, check_real
from flocknav.space import heading_vector


@dataclass(frozen=True)
class ConstantHeading:
    """Fly ``heading`` (radians) for ever: the alpha drone of sections 4.1-4.2."""

    heading: float = math.pi / 4
    elevation: float = 0.0

    def __post_init__(self) -> None:
        check_real("path.heading", self.heading)
        object.__setattr__(self, "heading", float(self.heading))
        check_real("path.elevation", self.elevation, ge=-math.pi / 2, le=math.pi / 2)
        object.__setattr__(self, "elevation", float(self.elevation))

    @property
    def vector(self) -> tuple[float, float, float]:
        """The unit heading in 3D: ``(cos el cos az, cos el sin az, sin el)``."""
        return heading_vector(self.heading, self.elevation)


@dataclass(frozen=True)
class Waypoints:
    """A polyline of waypoints, flown in order; ``closed`` loops back to the first.

    Attributes:
        points: the waypoints (x, y), or (x, y, z) in 3D, all of one
            dimension; at least one.
        closed: whether the last waypoint leads back to the first.
    """

    points: tuple[Any, ...]  # (x, y) or (x, y, z) float tuples
    closed: bool = True

    def __post_init__(self) -> None:
        try:
            pts = tuple(tuple(float(c) for c in p) for p in self.points)
        except (TypeError, ValueError):
            raise ValueError(
                f"path.points: got {self.points!r}, must be (x, y) or (x, y, z) points"
            ) from None
        if len(pts) < 1:
            raise ValueError("path.points: got no waypoint, must have at least one")
        dim = len(pts[0])
        for k, p in enumerate(pts):
            if len(p) not in (2, 3) or len(p) != dim:
                raise ValueError(
                    f"path.points[{k}]: got {p}, must have {dim if dim in (2, 3) else '2 or 3'} "
                    "coordinates like the first waypoint (2D: x, y; 3D: x, y, z)"
                )
        for k, p in enumerate(pts):
            if not all(math.isfinite(c) for c in p):
                raise ValueError(f"path.points[{k}]: got {p}, coordinates must be finite")
            check_coordinates(f"path.points[{k}]", p)
        if not isinstance(self.closed, bool):
            raise ValueError(f"path.closed: got {self.closed!r}, must be true or false")
        if self.closed and self.length == 0.0 and len(pts) > 1:
            raise ValueError("path.points: a closed path must have non-zero length")
        if self.closed and len(pts) == 1:
            raise ValueError("path.points: a closed path needs at least two distinct waypoints")
        object.__setattr__(self, "points", pts)

    @property
    def dim(self) -> int:
        """2 or 3: the waypoints' coordinates."""
        return len(self.points[0])

    @property
    def array(self) -> np.ndarray:
        """float64 (P, 2), or (P, 3) in 3D."""
        return np.array(self.points, dtype=float).reshape(-1, self.dim)

    @property
    def length(self) -> float:
        """Length of one pass (one lap if closed)."""
        pts = np.array([tuple(float(c) for c in p) for p in self.points], dtype=float)
        pts = pts.reshape(len(self.points), -1)
        if self.closed:
            pts = np.vstack([pts, pts[:1]])
        return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


Path = ConstantHeading | Waypoints


def rectangle(
    corner: tuple[float, float] = (0.9585, 0.9585), width: float = 20.0, height: float = 10.0
) -> Waypoints:
    """The paper's lap (docs/model.md section 6.1), counter-clockwise from ``corner``."""
    check_real("width", width, gt=0.0)
    check_real("height", height, gt=0.0)
    x, y = corner
    return Waypoints(((x, y), (x + width, y), (x + width, y + height), (x, y + height)))


def rectangle3d(
    corner: tuple[float, float] = (0.9585, 0.9585),
    width: float = 20.0,
    height: float = 10.0,
    altitude: float = 5.0,
) -> Waypoints:
    """The paper's lap (:func:`rectangle`) flown in 3D at height ``altitude``."""
    check_real("altitude", altitude)
    flat = rectangle(corner, width, height)
    return Waypoints(tuple((x, y, float(altitude)) for x, y in flat.points))


def helix(
    center: tuple[float, float] = (10.9585, 5.9585),
    radius: float = 5.0,
    altitude: float = 5.0,
    climb: float = 2.0,
    turns: float = 2.0,
    per_turn: int = 16,
) -> Waypoints:
    """A climbing helix: an open path round the vertical axis through ``center``.

    It starts at ``center + (0, -radius)`` at height ``altitude`` and turns
    counter-clockwise seen from above, ``turns`` times, climbing ``climb``
    a turn, with ``per_turn`` waypoints a turn (the last at the top).
    """
    from flocknav.params import check_int

    check_real("radius", radius, gt=0.0)
    check_real("altitude", altitude)
    check_real("climb", climb)
    check_real("turns", turns, gt=0.0)
    check_int("per_turn", per_turn, minimum=3)
    cx, cy = (float(c) for c in center)
    count = max(math.ceil(turns * per_turn), 1)
    points = []
    for k in range(count + 1):
        t = turns * k / count  # turns done at waypoint k
        a = -math.pi / 2 + 2.0 * math.pi * t
        points.append((cx + radius * math.cos(a), cy + radius * math.sin(a), altitude + climb * t))
    return Waypoints(tuple(points), closed=False)
