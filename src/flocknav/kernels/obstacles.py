"""Compiled obstacle geometry: signed distance, tangent and avoidance heading.

Every obstacle is a kind code and four numbers:

* ``HALF_PLANE``: ``(px, py, nx, ny)``, a point of the boundary and the unit
  normal pointing into free space; the obstacle is ``(p - P) . n < 0``.
* ``DISC``: ``(cx, cy, R, 0)``; the obstacle is ``|p - c| < R``.
* ``SEGMENT``: ``(ax, ay, bx, by)``; a thin wall with no inside.

The signed distance is positive in free space and negative inside.
"""

from __future__ import annotations

import math

from numba import njit

HALF_PLANE = 0
DISC = 1
SEGMENT = 2


@njit(cache=True, nogil=True)
def signed_distance(kind, g, x, y):
    """Distance from ``(x, y)`` to the obstacle's boundary, negative inside."""
    if kind == HALF_PLANE:
        return (x - g[0]) * g[2] + (y - g[1]) * g[3]
    if kind == DISC:
        return math.hypot(x - g[0], y - g[1]) - g[2]
    return point_segment(x, y, g[0], g[1], g[2], g[3])


@njit(cache=True, nogil=True)
def point_segment(px, py, ax, ay, bx, by):
    """Distance from ``(px, py)`` to the segment from ``(ax, ay)`` to ``(bx, by)``."""
    ex = bx - ax
    ey = by - ay
    den = ex * ex + ey * ey
    t = 0.0 if den == 0.0 else min(max(((px - ax) * ex + (py - ay) * ey) / den, 0.0), 1.0)
    return math.hypot(px - ax - t * ex, py - ay - t * ey)


@njit(cache=True, nogil=True)
def tangent(kind, g, x, y):
    """A unit vector along the boundary at the point nearest ``(x, y)``."""
    if kind == HALF_PLANE:
        return -g[3], g[2]
    if kind == DISC:
        dx = x - g[0]
        dy = y - g[1]
        norm = math.hypot(dx, dy)
        if norm == 0.0:
            return 1.0, 0.0
        return -dy / norm, dx / norm
    ex = g[2] - g[0]
    ey = g[3] - g[1]
    norm = math.hypot(ex, ey)
    return ex / norm, ey / norm


@njit(cache=True, nogil=True)
def avoidance_heading(kind, g, fixed, x, y, u, v):
    """The heading a drone at ``(x, y)`` flying ``(u, v)`` takes to avoid the obstacle.

    ``fixed`` (not NaN) is used as it is (the paper's wall: pi/2). Otherwise
    the drone turns along the boundary, in the sense closer to its heading;
    on a tie (heading square to the boundary) it takes the tangent's own
    sense: counter-clockwise round a disc, from a to b along a segment.
    """
    if not math.isnan(fixed):
        return fixed
    tx, ty = tangent(kind, g, x, y)
    if tx * u + ty * v < 0.0:
        tx = -tx
        ty = -ty
    return math.atan2(ty, tx)


@njit(cache=True, nogil=True)
def crosses(kind, g, x0, y0, x1, y1):
    """Whether the move from ``(x0, y0)`` to ``(x1, y1)`` ends inside or crosses the obstacle.

    Inside is a signed distance < 0: a move that ends exactly on a wall or a
    disc's boundary is not one.
    """
    if kind != SEGMENT:
        return signed_distance(kind, g, x1, y1) < 0.0
    # Proper intersections only: a move that ends or starts exactly on the
    # segment, touches an end, or runs along it does not count.
    d1 = (g[2] - g[0]) * (y0 - g[1]) - (g[3] - g[1]) * (x0 - g[0])
    d2 = (g[2] - g[0]) * (y1 - g[1]) - (g[3] - g[1]) * (x1 - g[0])
    d3 = (x1 - x0) * (g[1] - y0) - (y1 - y0) * (g[0] - x0)
    d4 = (x1 - x0) * (g[3] - y0) - (y1 - y0) * (g[2] - x0)
    return d1 * d2 < 0.0 and d3 * d4 < 0.0
