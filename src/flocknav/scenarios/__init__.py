"""What the informed drones fly and what stands in the way: paths and obstacles.

Paths (docs/model.md section 6.1): :class:`ConstantHeading` and :class:`Waypoints` (open or
closed polylines; :func:`rectangle` is the paper's lap). Obstacles (docs/model.md section
6.2) share one small interface (signed distance, avoidance heading):
:class:`HalfPlane` (and :func:`wall`, the paper's x = 13), :class:`Disc`,
:class:`Segment`. In 3D (docs/3d.md): :class:`HalfSpace` (:func:`ground`,
:func:`wall3d`), :class:`Sphere`, :class:`Cylinder`; 3D waypoints
(:func:`rectangle3d`, :func:`helix`).
"""

from flocknav.scenarios.obstacles import (
    Cylinder,
    Disc,
    HalfPlane,
    HalfSpace,
    Obstacle,
    Obstacle3,
    Segment,
    Sphere,
    ground,
    wall,
    wall3d,
)
from flocknav.scenarios.paths import ConstantHeading, Path, Waypoints, helix, rectangle, rectangle3d

__all__ = [
    "ConstantHeading",
    "Cylinder",
    "Disc",
    "HalfPlane",
    "HalfSpace",
    "Obstacle",
    "Obstacle3",
    "Path",
    "Segment",
    "Sphere",
    "Waypoints",
    "ground",
    "helix",
    "rectangle",
    "rectangle3d",
    "wall",
    "wall3d",
]
