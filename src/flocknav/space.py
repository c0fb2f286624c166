"""The space the drones fly in: a periodic square box, or the open plane.

:class:`Box` is the one place where the compiled kernels' convention for it
is made (a float side, 0.0 for the open plane); parameter objects give
theirs as ``params.space``. :func:`heading_vector` is the one place where a
3D heading is made from its azimuth and elevation.

>>> Box(7.0).kernel, Box().kernel, Box(7.0).periodic
(7.0, 0.0, True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import overload

import numpy as np


@dataclass(frozen=True)
class Box:
    """A periodic square ``[0, side)^2``, or the open plane when ``side`` is None."""

    side: float | None = None

    @property
    def periodic(self) -> bool:
        return self.side is not None

    @property
    def kernel(self) -> float:
        """The side as the kernels take it: the box side, or 0.0 for the open plane."""
        return 0.0 if self.side is None else float(self.side)

    def contains(self, positions: np.ndarray) -> bool:
        """Whether every position lies in the box (always, in the open plane)."""
        if self.side is None:
            return True
        return bool(((positions >= 0.0) & (positions < self.side)).all())


@overload
def heading_vector(azimuth: float, elevation: float) -> tuple[float, float, float]: ...
@overload
def heading_vector(azimuth: np.ndarray, elevation: np.ndarray) -> np.ndarray: ...
def heading_vector(
    azimuth: float | np.ndarray, elevation: float | np.ndarray
) -> tuple[float, float, float] | np.ndarray:
    """The unit heading ``(cos el cos az, cos el sin az, sin el)`` in 3D (docs/3d.md).

    ``azimuth`` (az) is the angle in the x-y plane from +x, ``elevation`` (el)
    the angle above that plane, in radians. Floats give a tuple of floats
    (``math``); arrays (broadcast together) an array with a last axis of 3.

    >>> heading_vector(0.0, 0.0), heading_vector(0.0, math.pi / 2)[2]
    ((1.0, 0.0, 0.0), 1.0)
    >>> heading_vector(np.zeros(2), np.zeros(2)).shape
    (2, 3)
    """
    if isinstance(azimuth, np.ndarray) or isinstance(elevation, np.ndarray):
        az, el = np.broadcast_arrays(np.asarray(azimuth, float), np.asarray(elevation, float))
        ce = np.cos(el)
        return np.stack([ce * np.cos(az), ce * np.sin(az), np.sin(el)], axis=-1)
    ce = math.cos(elevation)
    return (ce * math.cos(azimuth), ce * math.sin(azimuth), math.sin(elevation))
