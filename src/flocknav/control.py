"""One drone's flocking controller: what would run on its companion computer (docs/control.md).

The compiled engine (:mod:`flocknav.kernels.engine`) flies the whole swarm
at once from the central state. This module is the same flocking algorithm
(docs/model.md sections 3-6: layers, eq. 16-19, paths, obstacles, layer
regulation) written for *one* drone that knows only its own state and the
messages it received. It is plain Python (``math`` only): no numba, no
global state, every function pure and every value a frozen dataclass.

One step of the swarm is ``hops`` broadcast rounds and a move
(:attr:`DroneConfig.rounds` relay rounds after the first):

1. every drone broadcasts :func:`announce`: its position, heading and layer
   code as far as it knows it alone (1 when it is alpha, else the last,
   H + 1);
2. ``hops - 1`` times (once for the paper's WVEM, H = 2), every drone
   broadcasts :func:`relay`: its layer from the messages of the round
   before (1 + the smallest layer code received from within 0 < d <= r,
   capped at H + 1), the hop count of a breadth-first search, one hop a
   round;
3. every drone calls :func:`step` with the messages of the last round: the
   velocity command of eq. 16-19, weighting each neighbour by the layer it
   announced, and its state at the next step.

With ideal communication (every message of the step arrives) the layers
are the engine's and the flight is the engine's flight, to rounding (the
sums are added in another order). With lost or late messages each drone
decides from what it has: the hierarchy is decentralised (SPEC section 13).

With a_max or omega_max (:class:`DroneConfig`, docs/realworld.md section 2)
the drone's velocity change and turn of a step are bounded as the engine
bounds them (:func:`bounded_velocity`, alpha drones too): :func:`step` starts
from the drone's own last velocity, :attr:`DroneState.velocity`, which each
command's next state carries (a real drone may pass what its flight
controller measures instead).

In 3D (the 3D engine's flight, ``kernels.space3d.run3``; docs/3d.md) every
position and heading is a 3-vector: a :class:`DroneState` and a
:class:`Message` carry ``z`` and ``w`` (the heading's third component), the
mission's waypoints are (x, y, z), its constant heading a unit 3-vector, its
obstacles 3D, and the noise of a step is the pair ``(c, phi)`` of the
spherical cap (docs/3d.md).

>>> from flocknav.navigation import FlockingParams
>>> config = DroneConfig.from_params(FlockingParams())
>>> alpha = DroneState.start(0, (0.0, 0.0), 0.0, Mission(knows_path=True, heading=0.0))
>>> other = DroneState.start(1, (0.5, 0.0), 1.0, Mission())
>>> first = [announce(config, alpha), announce(config, other)]
>>> final = [relay(config, alpha, first[0], first), relay(config, other, first[1], first)]
>>> [m.layer for m in final]
[1, 2]
>>> command = step(config, other, final[1], final)
>>> command.layer, round(command.state.x, 6)
(2, 0.6)
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, cast

if TYPE_CHECKING:
    from flocknav.navigation import FlockingParams, Scenario
    from flocknav.scenarios.obstacles import Obstacle, Obstacle3

__all__ = [
    "Command",
    "DroneConfig",
    "DroneState",
    "Message",
    "Mission",
    "Reading",
    "announce",
    "arrives",
    "bounded_velocity",
    "link_uniform",
    "received",
    "relay",
    "sense",
    "step",
]


def _real(name: str, value: Any, *, positive: bool = False, zero_ok: bool = False) -> float:
    """``value`` as a finite float; ``positive``: > 0 (or >= 0 with ``zero_ok``)."""
    if not isinstance(value, numbers.Real) or isinstance(value, bool):
        raise ValueError(f"{name}: got {value!r}, must be a number")
    out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"{name}: got {value!r}, must be finite")
    if positive and not (out > 0.0 or (zero_ok and out == 0.0)):
        raise ValueError(f"{name}: got {value!r}, must be {'>= 0' if zero_ok else '> 0'}")
    return out


def _int(name: str, value: Any, minimum: int) -> int:
    if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < minimum:
        raise ValueError(f"{name}: got {value!r}, must be an integer >= {minimum}")
    return int(value)


def _bool(name: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{name}: got {value!r}, must be true or false")
    return value


def _pair(name: str, value: Any) -> tuple[float, float]:
    try:
        a, b = value
    except (TypeError, ValueError):
        raise ValueError(f"{name}: got {value!r}, must be a pair of numbers") from None
    return _real(name, a), _real(name, b)


def _size(value: Any) -> int:
    """The length of a sequence (a point), or -1 for anything else."""
    if isinstance(value, str):
        return -1
    try:
        return len(value)
    except TypeError:
        return -1


def _minimum_image(d: float, box: float) -> float:
    """The engine's minimum image of one displacement component (box 0: the open plane)."""
    if box > 0.0:
        half = 0.5 * box
        if d > half:
            return d - box
        if d < -half:
            return d + box
    return d


def _wrap(x: float, box: float) -> float:
    """The engine's wrap of a coordinate into ``[0, box)`` (box 0: unchanged)."""
    if box <= 0.0 or 0.0 <= x < box:
        return x
    x = x % box
    return 0.0 if x >= box else x


def _turn(a: float, b: float, dt: float) -> tuple[float, float]:
    """The unit vector ``(a, b)`` turned by the angle dt."""
    cd = math.cos(dt)
    sd = math.sin(dt)
    return a * cd - b * sd, a * sd + b * cd


# --- 3D vectors, as the 3D engine computes them (kernels/space3d.py) ---------------

Vector3 = tuple[float, float, float]


def _vector(name: str, value: Any, unit: bool = False) -> Vector3:
    """``value`` as three finite floats; ``unit``: of length 1 (to 1e-9)."""
    try:
        a, b, c = value
    except (TypeError, ValueError):
        raise ValueError(f"{name}: got {value!r}, must be 3 numbers (x, y, z)") from None
    out = (_real(name, a), _real(name, b), _real(name, c))
    if unit and abs(math.sqrt(out[0] ** 2 + out[1] ** 2 + out[2] ** 2) - 1.0) > 1e-9:
        raise ValueError(f"{name}: got {value!r}, must be a unit vector")
    return out


def _unit3(a: float, b: float, c: float, keep: Vector3) -> Vector3:
    """``(a, b, c)`` normalised (scaled first: no underflow); ``keep`` when it is 0."""
    if a == 0.0 and b == 0.0 and c == 0.0:
        return keep
    m = max(abs(a), abs(b), abs(c))
    a /= m
    b /= m
    c /= m
    h = math.sqrt(a * a + b * b + c * c)
    return a / h, b / h, c / h


def _norm3(a: float, b: float, c: float) -> float:
    """``|(a, b, c)|`` without underflow or overflow of the squares."""
    n2 = a * a + b * b + c * c
    if 1e-290 < n2 < 1e290:
        return math.sqrt(n2)
    m = max(abs(a), abs(b), abs(c))
    if m == 0.0:
        return 0.0
    a /= m
    b /= m
    c /= m
    return m * math.sqrt(a * a + b * b + c * c)


def _basis(ux: float, uy: float, uz: float) -> tuple[Vector3, Vector3]:
    """An orthonormal basis of the plane normal to the unit u (Duff et al. 2017)."""
    sign = math.copysign(1.0, uz)
    a = -1.0 / (sign + uz)
    b = ux * uy * a
    return (1.0 + sign * ux * ux * a, sign * b, -sign * ux), (b, sign + uy * uy * a, -uy)


def _around(e: Vector3, ct: float, st: float, phi: float) -> Vector3:
    """``st (cos(phi) t1 + sin(phi) t2) + ct e``: the unit vector at the angle of cosine ``ct``
    and sine ``st`` from the unit e, towards the azimuth phi of e's basis (t1, t2)."""
    ex, ey, ez = e
    t1, t2 = _basis(ex, ey, ez)
    a = st * math.cos(phi)
    b = st * math.sin(phi)
    return (a * t1[0] + b * t2[0] + ct * ex, a * t1[1] + b * t2[1] + ct * ey,
            a * t1[2] + b * t2[2] + ct * ez)  # fmt: skip


def _cap_turn(u: Vector3, c: float, phi: float) -> Vector3:
    """The unit vector at polar angle arccos(c) and azimuth phi around u (the 3D noise)."""
    return _around(u, c, math.sqrt(max(0.0, 1.0 - c * c)), phi)


def _tilt(e: Vector3, t: float, phi: float) -> Vector3:
    """The unit vector at the angle t from the unit e, towards the azimuth phi of the basis."""
    return _around(e, math.cos(t), math.sin(t), phi)


# --- Dynamics: the velocity change and the turn of a step bounded (docs/realworld.md 2) ----


def _bounded2(
    vx: float, vy: float, ox: float, oy: float, hu: float, hv: float, dv_max: float,
    omega_max: float,
) -> tuple[float, float, bool]:  # fmt: skip
    """:func:`bounded_velocity` in 2D, as the engine computes it (``kernels.engine``)."""
    changed = False
    ex = vx - ox
    ey = vy - oy
    e = math.hypot(ex, ey)
    if e > dv_max:  # along the straight line from o, by dv_max
        f = dv_max / e
        vx = ox + ex * f
        vy = oy + ey * f
        changed = True
    if omega_max < math.pi:
        o = math.hypot(ox, oy)
        ru, rv = (ox / o, oy / o) if o > 0.0 else (hu, hv)
        cr = ru * vy - rv * vx
        dp = ru * vx + rv * vy
        if (cr != 0.0 or dp != 0.0) and abs(math.atan2(cr, dp)) > omega_max:
            sp = math.hypot(vx, vy)
            cos_om = math.cos(omega_max)
            sin_om = math.sin(omega_max)
            sw = sin_om if cr >= 0.0 else -sin_om  # (exactly opposite: counter-clockwise)
            vx = sp * (ru * cos_om - rv * sw)
            vy = sp * (ru * sw + rv * cos_om)
            changed = True
    return vx, vy, changed


def _turn_towards(r: Vector3, v: Vector3, cr: float, cos_om: float, sin_om: float) -> Vector3:
    """``v`` turned, at its speed, to the angle omega from the unit ``r`` (``cr = |r x v|``).

    In the plane of r and v, on v's side ((r x v) x r); exactly opposite (cr = 0):
    towards z x r, or for r along z the first vector of r's basis (the 3D engine's).
    """
    rx, ry, rz = r
    vx, vy, vz = v
    sp = _norm3(vx, vy, vz)
    zero = (0.0, 0.0, 0.0)
    if cr > 0.0:
        cx = ry * vz - rz * vy
        cy = rz * vx - rx * vz
        cz = rx * vy - ry * vx
        q = _unit3(cy * rz - cz * ry, cz * rx - cx * rz, cx * ry - cy * rx, zero)
    else:
        q = _unit3(-ry, rx, 0.0, zero)
    if q == zero:
        q = _basis(rx, ry, rz)[0]
    return (sp * (rx * cos_om + q[0] * sin_om), sp * (ry * cos_om + q[1] * sin_om),
            sp * (rz * cos_om + q[2] * sin_om))  # fmt: skip


def _bounded3(
    v: Vector3, o: Vector3, h: Vector3, dv_max: float, omega_max: float
) -> tuple[Vector3, bool]:
    """:func:`bounded_velocity` in 3D, as the 3D engine computes it (``kernels.space3d``)."""
    vx, vy, vz = v
    ox, oy, oz = o
    changed = False
    ex = vx - ox
    ey = vy - oy
    ez = vz - oz
    e = _norm3(ex, ey, ez)
    if e > dv_max:
        f = dv_max / e
        vx = ox + ex * f
        vy = oy + ey * f
        vz = oz + ez * f
        changed = True
    if omega_max < math.pi:
        s = _norm3(ox, oy, oz)
        r = (ox / s, oy / s, oz / s) if s > 0.0 else h
        rx, ry, rz = r
        cr = _norm3(ry * vz - rz * vy, rz * vx - rx * vz, rx * vy - ry * vx)
        dp = rx * vx + ry * vy + rz * vz
        if (cr != 0.0 or dp != 0.0) and math.atan2(cr, dp) > omega_max:
            vx, vy, vz = _turn_towards(r, (vx, vy, vz), cr, math.cos(omega_max),
                                       math.sin(omega_max))  # fmt: skip
            changed = True
    return (vx, vy, vz), changed


def bounded_velocity(
    desired: Sequence[float],
    previous: Sequence[float],
    heading: Sequence[float],
    dv_max: float,
    omega_max: float = math.pi,
) -> tuple[tuple[float, ...], bool]:
    """The desired velocity within the dynamics' bounds: ``(velocity, changed)``.

    The rule of docs/realworld.md section 2 (SPEC section 13), as the
    engines apply it (:func:`step` applies it with the drone's
    :attr:`DroneState.velocity` and :attr:`DroneConfig.dv_max`). ``desired``
    v_des, ``previous`` v(k) and the unit ``heading`` e, all 2D or all 3D:

    1. if ``|v_des - v(k)| > dv_max``: ``v = v(k) + (v_des - v(k)) dv_max /
       |v_des - v(k)|`` (the straight line in velocity space), else v_des;
    2. with r the direction of v(k) (e where v(k) = 0), if the angle
       ``atan2(|r x v|, r . v)`` exceeds ``omega_max``, v is turned back at
       its speed to exactly ``omega_max`` from r, on its side: ``|v|
       (cos(omega_max) r + sin(omega_max) q)``, in 2D q r turned by 90
       degrees towards v (counter-clockwise when v is exactly opposite r),
       in 3D q the unit ``(r x v) x r`` (exactly opposite: z x r
       normalised, or for r along z the first vector of r's basis,
       docs/3d.md).

    So ``|v - v(k)| <= dv_max`` and the turn is at most ``omega_max`` (to
    rounding). ``changed``: whether either bound cut v_des.

    A drone flying +x at 0.1 that wants +y at 0.1, with dv_max = 0.05 (the
    velocity moves 0.05 towards the desired one), then with a turn of at
    most 0.3 rad as well:

    >>> v, changed = bounded_velocity((0.0, 0.1), (0.1, 0.0), (1.0, 0.0), 0.05)
    >>> [round(c, 6) for c in v], changed
    ([0.064645, 0.035355], True)
    >>> v, _ = bounded_velocity((0.0, 0.1), (0.1, 0.0), (1.0, 0.0), 0.05, omega_max=0.3)
    >>> round(math.atan2(v[1], v[0]), 12), round(math.hypot(*v), 6)
    (0.3, 0.073681)
    """
    dim = _size(desired)
    if dim not in (2, 3):
        raise ValueError(f"desired: got {desired!r}, must be 2 or 3 numbers (a velocity)")
    for name, value in (("previous", previous), ("heading", heading)):
        if _size(value) != dim:
            raise ValueError(f"{name}: got {value!r}, must be {dim} numbers like desired")
    d = tuple(_real("desired", c) for c in desired)
    o = tuple(_real("previous", c) for c in previous)
    h = tuple(_real("heading", c) for c in heading)
    dv = float(dv_max) if isinstance(dv_max, numbers.Real) else math.nan
    if not dv >= 0.0 or isinstance(dv_max, bool):
        raise ValueError(f"dv_max: got {dv_max!r}, must be a number >= 0 (inf: no bound)")
    om = _real("omega_max", omega_max)
    if not 0.0 < om <= math.pi:
        raise ValueError(f"omega_max: got {omega_max!r}, must be in (0, pi] radians")
    if dim == 2:
        vx, vy, changed = _bounded2(d[0], d[1], o[0], o[1], h[0], h[1], dv, om)
        return (vx, vy), changed
    v, changed = _bounded3((d[0], d[1], d[2]), (o[0], o[1], o[2]), (h[0], h[1], h[2]), dv, om)
    return v, changed


@dataclass(frozen=True)
class DroneConfig:
    """What every drone of the swarm is configured with: the flocking algorithm's constants.

    Attributes:
        speed: v0, the speed of the alignment term and of an alpha drone (> 0).
        radius: r, the reach of the layers (a beta drone is within r of an
            alpha drone).
        weights: the layer weights by hop, ``(k_0, ..., k_H)``: the paper's
            ``(k_alpha, k_beta, k_gamma)`` for H = 2; each > 0.
        c_align, r_align: eq. 16's alignment coefficient and radius.
        c_rep, r_rep: repulsion coefficient and range (eq. 17).
        c_att, r_att: attraction coefficient and range, r_rep < r_att.
        v_max: the speed cap of eq. 19.
        regulation: layer regulation (eq. 14): a drone that detects an
            obstacle becomes alpha; off, it only aligns with the avoidance
            heading.
        box: the side of the periodic box (displacements are minimum
            images), or None for the open plane (the paper's flights).
        noise: eta; the turn a step's :func:`step` is given should be drawn
            uniform on [-eta/2, eta/2] (the controller does not draw it); in
            3D the pair ``(c, phi)``: c uniform on [cos(eta/2), 1] (on
            [-1, 1] for eta >= 2 pi), phi uniform on [0, 2 pi).
        max_neighbours: use at most the nearest this many messages received
            in range (:attr:`reach`), by distance then sender id; 0: all.
        a_max: the drone's acceleration bound (docs/realworld.md section 2):
            its velocity changes by at most ``a_max * dt`` a step, along the
            straight line towards the desired velocity; > 0, inf: no bound.
        omega_max: the drone's largest turn of a step, radians in (0, pi]
            (pi: no bound).
        dt: the length of a step in seconds (> 0; only ``a_max * dt`` uses
            it).
    """

    speed: float = 0.1
    radius: float = 1.0
    weights: tuple[float, ...] = (50.0, 16.0, 1.0)
    c_align: float = 1.0
    r_align: float = 1.0
    c_rep: float = 0.05
    r_rep: float = 0.7
    c_att: float = 0.001
    r_att: float = 1.0
    v_max: float = 0.1
    regulation: bool = True
    box: float | None = None
    noise: float = 0.1
    max_neighbours: int = 0
    a_max: float = math.inf
    omega_max: float = math.pi
    dt: float = 1.0
    # The weights scaled by the power of two that puts the largest in [0.5, 1)
    # (exact, as the engine's): tiny or huge weights neither under- nor overflow.
    _scaled: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("speed", "c_align", "c_rep", "c_att", "noise"):
            object.__setattr__(
                self, name, _real(name, getattr(self, name), positive=True, zero_ok=True)
            )
        for name in ("radius", "r_align", "r_rep", "r_att", "v_max"):
            object.__setattr__(self, name, _real(name, getattr(self, name), positive=True))
        if self.r_rep >= self.r_att:
            raise ValueError(f"r_rep: got {self.r_rep}, must be < r_att ({self.r_att})")
        _bool("regulation", self.regulation)
        _int("max_neighbours", self.max_neighbours, 0)
        a_max = self.a_max
        if not isinstance(a_max, numbers.Real) or isinstance(a_max, bool) or not float(a_max) > 0.0:
            raise ValueError(f"a_max: got {a_max!r}, must be a number > 0 (inf: no bound)")
        object.__setattr__(self, "a_max", float(a_max))
        omega_max = _real("omega_max", self.omega_max)
        if not 0.0 < omega_max <= math.pi:
            raise ValueError(
                f"omega_max: got {self.omega_max!r}, must be in (0, pi] radians (pi: no bound)"
            )
        object.__setattr__(self, "omega_max", omega_max)
        object.__setattr__(self, "dt", _real("dt", self.dt, positive=True))
        if self.box is not None:
            object.__setattr__(self, "box", _real("box", self.box, positive=True))
        try:
            weights = tuple(self.weights)
        except TypeError:
            raise ValueError(
                f"weights: got {self.weights!r}, must be a sequence of numbers k_0, ..., k_H"
            ) from None
        if len(weights) < 2:
            raise ValueError(f"weights: got {weights!r}, must be at least 2 (k_0, ..., k_H)")
        weights = tuple(_real(f"weights[{h}]", w, positive=True) for h, w in enumerate(weights))
        object.__setattr__(self, "weights", weights)
        exponent = math.frexp(max(weights))[1]
        object.__setattr__(self, "_scaled", tuple(math.ldexp(w, -exponent) for w in weights))

    @classmethod
    def from_params(cls, params: FlockingParams) -> DroneConfig:
        """The configuration of a drone of a :class:`~flocknav.navigation.FlockingParams` flock.

        The dynamics' bounds (``a_max``, ``omega_max``, ``dt``) come along.
        (Faults are the caller's: a failed drone stops calling the
        controller and broadcasting.)
        """
        return cls(
            speed=params.speed,
            radius=params.radius,
            weights=tuple(params.weights),
            c_align=params.c_align,
            r_align=params.alignment_radius,
            c_rep=params.c_rep,
            r_rep=params.r_rep,
            c_att=params.c_att,
            r_att=params.r_att,
            v_max=params.v_max,
            regulation=params.regulation,
            box=params.box,
            noise=params.noise,
            max_neighbours=getattr(params, "max_neighbours", 0) or 0,
            a_max=getattr(params, "a_max", math.inf),
            omega_max=getattr(params, "omega_max", math.pi),
            dt=getattr(params, "dt", 1.0),
        )

    @property
    def hops(self) -> int:
        """H, the depth of the hop hierarchy (2: alpha, beta, gamma)."""
        return len(self.weights) - 1

    @property
    def reach(self) -> float:
        """The farthest a message has an effect: max(radius, r_align, r_att)."""
        return max(self.radius, self.r_align, self.r_att)

    @property
    def rounds(self) -> int:
        """The :func:`relay` rounds of a step after :func:`announce`: H - 1."""
        return len(self.weights) - 2

    @property
    def dv_max(self) -> float:
        """The largest velocity change of a step, ``a_max * dt`` (inf: no bound)."""
        return self.a_max * self.dt

    @property
    def limited(self) -> bool:
        """Whether the dynamics bound anything (``a_max`` finite or ``omega_max`` < pi)."""
        return self.a_max < math.inf or self.omega_max < math.pi


@dataclass(frozen=True)
class Mission:
    """What one drone knows of the task: the path if it knows it, and what it can sense.

    Attributes:
        knows_path: whether the drone is informed (it flies the path as an
            alpha drone).
        waypoints: the path's waypoints, flown in order (docs/model.md 6.1),
            (x, y), or (x, y, z) in 3D, all of one dimension; empty: fly the
            constant ``heading``.
        closed: whether the path loops back to its first waypoint.
        heading: the constant heading flown without waypoints (radians); in
            3D a unit 3-vector, or an angle: the azimuth of a heading in the
            x-y plane.
        target, arrivals: the current waypoint and the waypoints reached so
            far (the path's bookkeeping, advanced by :func:`step`).
        obstacles: the obstacles the drone can sense (a
            :class:`~flocknav.scenarios.HalfPlane`, ``Disc`` or ``Segment``
            each; in 3D a ``HalfSpace``, ``Sphere`` or ``Cylinder``):
            :func:`sense` reads them at the drone's position.
    """

    knows_path: bool = False
    waypoints: tuple[tuple[float, ...], ...] = ()
    closed: bool = True
    heading: float | Vector3 = 0.0
    target: int = 0
    arrivals: int = 0
    obstacles: tuple[Obstacle | Obstacle3, ...] = ()

    def __post_init__(self) -> None:
        _bool("knows_path", self.knows_path)
        _bool("closed", self.closed)
        if isinstance(self.heading, numbers.Real):
            object.__setattr__(self, "heading", _real("heading", self.heading))
        else:
            object.__setattr__(self, "heading", _vector("heading", self.heading, unit=True))
        points: tuple[tuple[float, ...], ...] = ()
        if self.waypoints:
            three = _size(self.waypoints[0]) == 3
            points = tuple(
                (_vector if three else _pair)(f"waypoints[{k}]", p)
                for k, p in enumerate(self.waypoints)
            )
        object.__setattr__(self, "waypoints", points)
        _int("target", self.target, 0)
        _int("arrivals", self.arrivals, 0)
        if points and self.target >= len(points):
            raise ValueError(f"target: got {self.target}, must be < {len(points)} (the waypoints)")
        from flocknav.scenarios.obstacles import (
            Cylinder,
            Disc,
            HalfPlane,
            HalfSpace,
            Segment,
            Sphere,
        )

        obstacles = tuple(self.obstacles)
        for k, o in enumerate(obstacles):
            if not isinstance(o, HalfPlane | Disc | Segment | HalfSpace | Sphere | Cylinder):
                raise ValueError(
                    f"obstacles[{k}]: got {o!r}, must be HalfPlane, Disc or Segment (2D), "
                    "HalfSpace, Sphere or Cylinder (3D)"
                )
        object.__setattr__(self, "obstacles", obstacles)

    @classmethod
    def from_scenario(cls, scenario: Scenario, knows_path: bool) -> Mission:
        """The mission of a drone of a :class:`~flocknav.navigation.Scenario` at its start."""
        from flocknav.scenarios.paths import Waypoints

        path = scenario.path
        if isinstance(path, Waypoints):
            return cls(knows_path, path.points, path.closed, 0.0, 0, 0, scenario.obstacles)
        heading = path.vector if scenario.dim == 3 else path.heading
        return cls(knows_path, (), True, heading, 0, 0, scenario.obstacles)

    def check_dim(self, dim: int) -> None:
        """Refuse, in one line, waypoints, a heading or obstacles of another dimension."""
        if self.waypoints and len(self.waypoints[0]) != dim:
            raise ValueError(
                f"mission.waypoints: got {len(self.waypoints[0])}D points, must be {dim}D like "
                "the drone"
            )
        if dim == 2 and not isinstance(self.heading, float):
            raise ValueError(f"mission.heading: got {self.heading!r}, must be an angle in 2D")
        for k, o in enumerate(self.obstacles):
            if o.dim != dim:
                raise ValueError(
                    f"mission.obstacles[{k}]: got a {o.dim}D {type(o).__name__}, must be {dim}D "
                    "like the drone"
                )


@dataclass(frozen=True)
class DroneState:
    """One drone at one step: who it is, where, which way, and its mission.

    Attributes:
        drone: the drone's id (messages carry it; a drone ignores its own).
        x, y: its position.
        u, v: its heading as a unit vector (the direction of its last
            velocity); :attr:`heading` is the angle.
        mission: what it knows of the task.
        z, w: in 3D, the third coordinate of the position and of the unit
            heading ``(u, v, w)``; None (both) in 2D.
        velocity: its velocity v(k) of the last step, ``(vx, vy)`` (in 3D
            ``(vx, vy, vz)``): what the dynamics' bounds
            (:attr:`DroneConfig.a_max`, ``omega_max``) start from. A drone
            passes what its flight controller measures; None: ``min(speed,
            v_max)`` along the heading (the engine's v(0)). Each
            :attr:`Command.state` carries the velocity flown.
    """

    drone: int
    x: float
    y: float
    u: float
    v: float
    mission: Mission = field(default_factory=Mission)
    z: float | None = None
    w: float | None = None
    velocity: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        _int("drone", self.drone, 0)
        for name in ("x", "y", "u", "v"):
            object.__setattr__(self, name, _real(name, getattr(self, name)))
        _third(self)
        if self.w is None:
            norm = math.hypot(self.u, self.v)
            if abs(norm - 1.0) > 1e-9:
                raise ValueError(f"u, v: got ({self.u}, {self.v}), must be a unit vector")
        elif abs(math.sqrt(self.u**2 + self.v**2 + self.w**2) - 1.0) > 1e-9:
            raise ValueError(f"u, v, w: got ({self.u}, {self.v}, {self.w}), must be a unit vector")
        if not isinstance(self.mission, Mission):
            raise ValueError(f"mission: got {self.mission!r}, must be a Mission")
        self.mission.check_dim(self.dim)
        if self.velocity is not None:
            if _size(self.velocity) != self.dim:
                want = "(vx, vy)" if self.dim == 2 else "(vx, vy, vz)"
                raise ValueError(
                    f"velocity: got {self.velocity!r}, must be {self.dim} numbers {want} like "
                    "the drone, or None"
                )
            out = tuple(_real("velocity", c) for c in self.velocity)
            object.__setattr__(self, "velocity", out)

    @classmethod
    def start(
        cls,
        drone: int,
        position: Sequence[float],
        heading: float | Sequence[float],
        mission: Mission | None = None,
        velocity: Sequence[float] | None = None,
    ) -> DroneState:
        """A drone at ``position`` flying the angle ``heading`` (radians).

        In 3D: ``position`` (x, y, z) and ``heading`` a unit 3-vector.
        ``velocity``: its current velocity (None: min(speed, v_max) along
        the heading), for the dynamics' bounds.
        """
        mission = Mission() if mission is None else mission
        vel: Any = velocity  # (checked by the constructor)
        if _size(position) == 3:
            x, y, z = _vector("position", position)
            u, v, w = _vector("heading", heading, unit=True)
            return cls(drone, x, y, u, v, mission, z, w, vel)
        x, y = _pair("position", position)
        t = _real("heading", heading)
        return cls(drone, x, y, math.cos(t), math.sin(t), mission, velocity=vel)

    @property
    def dim(self) -> int:
        """2, or 3 for a drone in 3D (``z`` and ``w`` given)."""
        return 2 if self.z is None else 3

    @property
    def heading(self) -> float:
        """The heading angle in (-pi, pi] (in 3D: the azimuth of the unit heading)."""
        return math.atan2(self.v, self.u)

    @property
    def position(self) -> tuple[float, ...]:
        """``(x, y)``, or ``(x, y, z)`` in 3D."""
        return (self.x, self.y) if self.z is None else (self.x, self.y, self.z)

    @property
    def direction(self) -> tuple[float, ...]:
        """The unit heading ``(u, v)``, or ``(u, v, w)`` in 3D."""
        return (self.u, self.v) if self.w is None else (self.u, self.v, self.w)


def _third(obj: Any) -> None:
    """Check ``z`` and ``w`` of a state or message: both None (2D) or both finite (3D)."""
    if (obj.z is None) != (obj.w is None):
        raise ValueError(
            f"z, w: got ({obj.z!r}, {obj.w!r}), must both be numbers (3D) or both None (2D)"
        )
    if obj.z is not None:
        object.__setattr__(obj, "z", _real("z", obj.z))
        object.__setattr__(obj, "w", _real("w", obj.w))


@dataclass(frozen=True)
class Message:
    """What a drone broadcasts in one round of a step.

    Attributes:
        sender: the sending drone's id.
        x, y: its position; u, v: its unit heading.
        layer: its layer code as far as it knows: 1 alpha (it knows the
            path, or with regulation detects an obstacle), 2 beta, 3 gamma
            (H = 2), or 1 + its hop count to an alpha drone, up to H + 1.
        z, w: in 3D, the third coordinate of the position and of the unit
            heading; None (both) in 2D.
    """

    sender: int
    x: float
    y: float
    u: float
    v: float
    layer: int
    z: float | None = None
    w: float | None = None

    def __post_init__(self) -> None:
        _int("sender", self.sender, 0)
        for name in ("x", "y", "u", "v"):
            object.__setattr__(self, name, _real(name, getattr(self, name)))
        _int("layer", self.layer, 1)
        _third(self)

    @property
    def dim(self) -> int:
        """2, or 3 for a 3D message."""
        return 2 if self.z is None else 3

    @property
    def alpha(self) -> bool:
        """Whether the sender is an alpha drone."""
        return self.layer == 1


@dataclass(frozen=True)
class Reading:
    """One obstacle as a drone senses it at one step (docs/model.md 6.2).

    Attributes:
        distance: the signed distance to its boundary (negative inside).
        detection: it is detected when ``distance <= detection``.
        heading: the fixed avoidance heading, or None to fly along the
            boundary (in 3D a unit 3-vector or None).
        tangent: a unit vector along the boundary at the nearest point (used
            when ``heading`` is None: the drone takes the sense closer to its
            heading).
        normal: in 3D (None in 2D), the outward unit normal of the surface at
            its nearest point: the drone flies along the surface by
            projecting its heading on the tangent plane (docs/3d.md).
    """

    distance: float
    detection: float
    heading: float | Vector3 | None = None
    tangent: tuple[float, float] = (1.0, 0.0)
    normal: Vector3 | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "distance", _real("distance", self.distance))
        object.__setattr__(self, "detection", _real("detection", self.detection, positive=True))
        three = self.normal is not None
        if three:
            object.__setattr__(self, "normal", _vector("normal", self.normal, unit=True))
        if self.heading is not None:
            if three:
                object.__setattr__(self, "heading", _vector("heading", self.heading, unit=True))
            else:
                object.__setattr__(self, "heading", _real("heading", self.heading))
        object.__setattr__(self, "tangent", _pair("tangent", self.tangent))


@dataclass(frozen=True)
class Command:
    """What :func:`step` decides for one drone.

    Attributes:
        vx, vy: the velocity command (the displacement of one step; within
            the dynamics' bounds when :class:`DroneConfig` sets them).
        layer: the drone's layer code at this step (the one it announced last).
        alpha: whether it flew as an alpha drone (its demanded heading).
        detects: whether it detected an obstacle.
        state: its state at the next step, having flown the command (the
            position moved by ``(vx, vy)``, wrapped in the periodic box; the
            heading the direction of the velocity; the path advanced; its
            ``velocity`` the command).
        vz: in 3D, the third component of the velocity command (None in 2D).
    """

    vx: float
    vy: float
    layer: int
    alpha: bool
    detects: bool
    state: DroneState
    vz: float | None = None


def sense(state: DroneState) -> tuple[Reading, ...]:
    """The readings of the mission's obstacles at the drone's position (docs/model.md 6.2).

    A drone with a real sensor builds its :class:`Reading` objects itself and
    passes them to :func:`announce` and :func:`step` instead. (Obstacles are
    not periodic, as in the engine.) In 3D the readings carry the surface's
    outward ``normal`` (a sphere's at its centre: +z; a cylinder's on its
    axis: +x, as the 3D engine's).
    """
    if state.dim == 3:
        return _sense3(state)
    out = []
    x, y = state.x, state.y
    for o in state.mission.obstacles:
        g = o.geometry()
        if o.kind == 0:  # half-plane: (point, unit normal into free space)
            d = (x - g[0]) * g[2] + (y - g[1]) * g[3]
            t = (-g[3], g[2])
        elif o.kind == 1:  # disc: (centre, radius)
            dx = x - g[0]
            dy = y - g[1]
            d = math.hypot(dx, dy) - g[2]
            norm = math.hypot(dx, dy)
            t = (1.0, 0.0) if norm == 0.0 else (-dy / norm, dx / norm)
        else:  # segment: (a, b)
            ex = g[2] - g[0]
            ey = g[3] - g[1]
            den = ex * ex + ey * ey
            s = 0.0 if den == 0.0 else min(max(((x - g[0]) * ex + (y - g[1]) * ey) / den, 0.0), 1.0)
            d = math.hypot(x - g[0] - s * ex, y - g[1] - s * ey)
            norm = math.hypot(ex, ey)
            t = (ex / norm, ey / norm)
        out.append(Reading(d, o.detection, o.heading, t))
    return tuple(out)


def _sense3(state: DroneState) -> tuple[Reading, ...]:
    out = []
    x, y, z = state.x, state.y, float(state.z or 0.0)
    for o in state.mission.obstacles:
        g = o.geometry()
        normal: Vector3
        if o.kind == 0:  # half-space: (point, unit normal into free space)
            d = (x - g[0]) * g[3] + (y - g[1]) * g[4] + (z - g[2]) * g[5]
            normal = (g[3], g[4], g[5])
        elif o.kind == 1:  # sphere: (centre, radius)
            dx, dy, dz = x - g[0], y - g[1], z - g[2]
            d = math.sqrt(dx * dx + dy * dy + dz * dz) - g[3]
            normal = _unit3(dx, dy, dz, (0.0, 0.0, 1.0))
        else:  # vertical cylinder: (centre x, y, radius)
            d = math.hypot(x - g[0], y - g[1]) - g[2]
            a, b, _ = _unit3(x - g[0], y - g[1], 0.0, (1.0, 0.0, 0.0))
            normal = (a, b, 0.0)
        out.append(Reading(d, o.detection, o.heading, normal=normal))
    return tuple(out)


def _avoidance3(readings: Sequence[Reading], e: Vector3) -> Vector3 | None:
    """The 3D avoidance heading of the nearest detected obstacle (docs/3d.md), or None.

    Its fixed heading, or the heading projected on the tangent plane (its length
    squared <= 1e-24: the tangent direction closest to +z; that 0 too: the first
    vector of the plane's basis).
    """
    best = math.inf
    heading: Vector3 | None = None
    for r in readings:
        if r.distance <= r.detection and r.distance < best:
            best = r.distance
            if r.normal is None:
                raise ValueError("readings: got a 2D reading (no normal), must be 3D (the drone)")
            if r.heading is not None:
                heading = cast(Vector3, r.heading)  # (a unit 3-vector: Reading checks)
                continue
            nx, ny, nz = r.normal
            ex, ey, ez = e
            d = ex * nx + ey * ny + ez * nz
            tx, ty, tz = ex - d * nx, ey - d * ny, ez - d * nz
            if tx * tx + ty * ty + tz * tz > 1e-24:
                heading = _unit3(tx, ty, tz, (0.0, 0.0, 1.0))
                continue
            tx, ty, tz = -nz * nx, -nz * ny, 1.0 - nz * nz
            if tx * tx + ty * ty + tz * tz > 1e-24:
                heading = _unit3(tx, ty, tz, (0.0, 0.0, 1.0))
                continue
            heading = _basis(nx, ny, nz)[0]
    return heading


def _avoidance(readings: Sequence[Reading], u: float, v: float) -> float | None:
    """The avoidance heading of the nearest detected obstacle, or None when none is detected."""
    best = math.inf
    heading = None
    for r in readings:
        if r.distance <= r.detection and r.distance < best:
            best = r.distance
            if r.normal is not None:
                raise ValueError("readings: got a 3D reading (a normal), must be 2D like the drone")
            if isinstance(r.heading, float):
                heading = r.heading
            else:
                tx, ty = r.tangent
                if tx * u + ty * v < 0.0:
                    tx = -tx
                    ty = -ty
                heading = math.atan2(ty, tx)
    return heading


def _readings(state: DroneState, readings: Sequence[Reading] | None) -> Sequence[Reading]:
    return sense(state) if readings is None else readings


def _avoid(state: DroneState, readings: Sequence[Reading] | None) -> Any:
    """The avoidance heading (an angle, or a 3-vector in 3D), or None when none is detected."""
    readings = _readings(state, readings)
    if state.dim == 3:
        return _avoidance3(readings, (state.u, state.v, float(state.w or 0.0)))
    return _avoidance(readings, state.u, state.v)


def _is_alpha(config: DroneConfig, state: DroneState, avoid: Any) -> bool:
    return state.mission.knows_path or (config.regulation and avoid is not None)


def _offset(config: DroneConfig, state: DroneState, m: Message) -> tuple[float, ...]:
    """``x_i - x_j``: from the sender ``m`` to the drone (minimum image in the box).

    In 3D three components (a message of the other dimension is refused).
    """
    box = 0.0 if config.box is None else config.box
    if m.z is None and state.z is None:
        return _minimum_image(state.x - m.x, box), _minimum_image(state.y - m.y, box)
    if m.z is None or state.z is None:
        raise ValueError(
            f"heard: a {m.dim}D message of drone {m.sender}, must be {state.dim}D like the drone"
        )
    return (_minimum_image(state.x - m.x, box), _minimum_image(state.y - m.y, box),
            _minimum_image(state.z - m.z, box))  # fmt: skip


def _square(d: tuple[float, ...]) -> float:
    """``|d|^2`` of a 2D or 3D offset, as the engines add it."""
    if len(d) == 2:
        return d[0] * d[0] + d[1] * d[1]
    return d[0] * d[0] + d[1] * d[1] + d[2] * d[2]


def _kept(config: DroneConfig, state: DroneState, heard: Sequence[Message]) -> Sequence[Message]:
    """The messages a drone uses: all, or with ``max_neighbours`` K the nearest K in range.

    In range: another drone's message at 0 < d <= :attr:`DroneConfig.reach`;
    the nearest by the received position (squared distance, then sender id).
    """
    limit = config.max_neighbours
    if limit == 0:
        return heard
    reach = config.reach
    near = []
    for m in heard:
        if m.sender == state.drone:
            continue
        d2 = _square(_offset(config, state, m))
        if d2 > 0.0 and math.sqrt(d2) <= reach:
            near.append((d2, m.sender, m))
    near.sort(key=lambda t: (t[0], t[1]))
    return [m for _, _, m in near[:limit]]


# --- The radio's random decisions (docs/realworld.md section 5) -------------------
# The engine's counter-based hash, in Python: the same bits.

_MASK = (1 << 64) - 1
_GOLDEN = 0x9E3779B97F4A7C15


def _mix(z: int) -> int:
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return z ^ (z >> 31)


def _chain(h: int, value: int) -> int:
    return _mix(((h ^ value) + _GOLDEN) & _MASK)


def _uniform(h: int) -> float:
    return (h >> 11) * 2.0**-53


def link_uniform(key: int, step: int, receiver: int, sender: int, stream: int) -> float:
    """The radio's uniform in [0, 1) of one message: a hash of its five integers.

    ``key``: the flight's (:func:`flocknav.navigation.radio_key`); ``step``:
    the step the message is received at; ``stream``: 0 the loss draw, 1 and
    2 the position noise, 3 and 4 the heading noise (in 3D also 5 and 6 the
    position's z, 7 the heading tilt's direction). It is the engine's
    function (``kernels.radio.link_uniform``), bit for bit.
    """
    h = _chain(_chain(_chain(_chain(key & _MASK, step), receiver), sender), stream)
    return _uniform(h)


def _gaussians(key: int, step: int, receiver: int, sender: int, stream: int) -> tuple[float, float]:
    """A standard normal pair (Box-Muller) from streams ``stream`` and ``stream + 1``."""
    u1 = 1.0 - link_uniform(key, step, receiver, sender, stream)
    u2 = link_uniform(key, step, receiver, sender, stream + 1)
    rho = math.sqrt(-2.0 * math.log(u1))
    return rho * math.cos(2.0 * math.pi * u2), rho * math.sin(2.0 * math.pi * u2)


def arrives(key: int, step: int, receiver: int, sender: int, p_loss: float) -> bool:
    """Whether ``sender``'s message reaches ``receiver`` at ``step`` (lost with p_loss)."""
    return not (p_loss > 0.0 and link_uniform(key, step, receiver, sender, 0) < p_loss)


def received(
    message: Message,
    key: int,
    step: int,
    receiver: int,
    sigma_pos: float = 0.0,
    sigma_heading: float = 0.0,
) -> Message:
    """``message`` as ``receiver`` senses it at ``step``: the engine's sensing noise.

    The position gets ``sigma_pos`` times a standard normal pair, the heading
    is turned by ``sigma_heading`` times a standard normal angle; the same for
    every round of the step. In 3D (docs/realworld.md, "In 3D") the position
    gets ``sigma_pos (z1, z2, z5)`` (z5: the first normal of streams 5 and 6)
    and the heading is tilted by the angle ``sigma_heading z3`` towards the
    azimuth ``2 pi u7`` of its basis plane.
    """
    if message.z is not None:
        return _received3(message, key, step, receiver, sigma_pos, sigma_heading)
    x, y, u, v = message.x, message.y, message.u, message.v
    if sigma_pos > 0.0:
        z1, z2 = _gaussians(key, step, receiver, message.sender, 1)
        x = x + sigma_pos * z1
        y = y + sigma_pos * z2
    if sigma_heading > 0.0:
        z3, _ = _gaussians(key, step, receiver, message.sender, 3)
        u, v = _turn(u, v, sigma_heading * z3)
    return replace(message, x=x, y=y, u=u, v=v)


def _received3(
    message: Message, key: int, step: int, receiver: int, sigma_pos: float, sigma_heading: float
) -> Message:
    x, y, z = message.x, message.y, float(message.z or 0.0)
    e: Vector3 = (message.u, message.v, float(message.w or 0.0))
    if sigma_pos > 0.0:
        z1, z2 = _gaussians(key, step, receiver, message.sender, 1)
        z5, _ = _gaussians(key, step, receiver, message.sender, 5)
        x = x + sigma_pos * z1
        y = y + sigma_pos * z2
        z = z + sigma_pos * z5
    if sigma_heading > 0.0:
        z3, _ = _gaussians(key, step, receiver, message.sender, 3)
        phi = 2.0 * math.pi * link_uniform(key, step, receiver, message.sender, 7)
        e = _tilt(e, sigma_heading * z3, phi)
    return replace(message, x=x, y=y, z=z, u=e[0], v=e[1], w=e[2])


def announce(
    config: DroneConfig, state: DroneState, readings: Sequence[Reading] | None = None
) -> Message:
    """The first broadcast of a step: layer 1 when the drone is alpha, else H + 1 (unknown).

    A drone is alpha when it knows the path or, with layer regulation, when
    it detects an obstacle (``readings``: its sensor's, default
    :func:`sense`).
    """
    avoid = _avoid(state, readings)
    layer = 1 if _is_alpha(config, state, avoid) else config.hops + 1
    return Message(state.drone, state.x, state.y, state.u, state.v, layer, state.z, state.w)


def relay(
    config: DroneConfig, state: DroneState, message: Message, heard: Sequence[Message]
) -> Message:
    """One more round of the hop search: ``message`` (the drone's last) with its new layer.

    An alpha drone keeps layer 1; any other takes 1 + the smallest layer
    received in ``heard`` (the round before's messages) from within
    ``0 < d <= radius``, capped at H + 1 (H + 1 when nobody is heard). Its
    own message, if among ``heard``, is ignored. After ``config.rounds``
    relays (H - 1) every layer is the breadth-first search's of the engine
    when every message arrived.
    """
    if message.layer == 1:
        return message
    heard = _kept(config, state, heard)
    far = config.hops + 1
    r2 = config.radius * config.radius
    best = far
    for m in heard:
        if m.sender == state.drone:
            continue
        d2 = _square(_offset(config, state, m))
        if 0.0 < d2 <= r2 and m.layer < best:
            best = m.layer
    return replace(message, layer=min(far, best + 1))


def _demanded(config: DroneConfig, state: DroneState) -> tuple[float, Mission]:
    """The path's heading (docs/model.md 6.1) and the mission with its waypoint advanced."""
    mission = state.mission
    points = mission.waypoints
    if not points:
        return cast(float, mission.heading), mission  # (an angle in 2D: DroneState checks)
    box = 0.0 if config.box is None else config.box
    wx, wy = points[mission.target]
    d = math.hypot(_minimum_image(wx - state.x, box), _minimum_image(wy - state.y, box))
    mission, ended = _advanced(mission, d <= config.speed)
    if ended:
        heading = state.heading  # the end of an open path: fly on
    else:
        wx, wy = points[mission.target]
        heading = math.atan2(_minimum_image(wy - state.y, box), _minimum_image(wx - state.x, box))
    return heading, mission


def _advanced(mission: Mission, arrived: bool) -> tuple[Mission, bool]:
    """The mission with its waypoint advanced when ``arrived`` at the target (docs/model.md
    6.1), and whether an open path has ended (every waypoint reached: fly on)."""
    p = len(mission.waypoints)
    target, arrivals = mission.target, mission.arrivals
    if arrived:
        arrivals += 1
        if mission.closed:
            target = (target + 1) % p
        elif target + 1 < p:
            target += 1
    if (target, arrivals) != (mission.target, mission.arrivals):
        mission = replace(mission, target=target, arrivals=arrivals)
    return mission, not mission.closed and arrivals >= p


def _demanded3(config: DroneConfig, state: DroneState) -> tuple[Vector3, Mission]:
    """:func:`_demanded` in 3D: the unit heading at the waypoint (docs/3d.md, "3D flights")."""
    mission = state.mission
    points = mission.waypoints
    e: Vector3 = (state.u, state.v, float(state.w or 0.0))
    if not points:
        h = mission.heading
        if isinstance(h, float):  # an azimuth in the x-y plane
            return (math.cos(h), math.sin(h), 0.0), mission
        return h, mission
    box = 0.0 if config.box is None else config.box
    z = float(state.z or 0.0)
    wx, wy, wz = points[mission.target]
    dx = _minimum_image(wx - state.x, box)
    dy = _minimum_image(wy - state.y, box)
    dz = _minimum_image(wz - z, box)
    mission, ended = _advanced(mission, math.sqrt(dx * dx + dy * dy + dz * dz) <= config.speed)
    if ended:
        heading = e  # the end of an open path: fly on
    else:
        wx, wy, wz = points[mission.target]
        heading = _unit3(_minimum_image(wx - state.x, box), _minimum_image(wy - state.y, box),
                         _minimum_image(wz - z, box), e)  # fmt: skip
    return heading, mission


def _previous3(config: DroneConfig, state: DroneState, e: Vector3) -> Vector3:
    """v(k) of a 3D drone: its velocity, or min(v0, v_max) along its heading ``e``."""
    if state.velocity is None:
        cap = min(config.speed, config.v_max)
        return cap * e[0], cap * e[1], cap * e[2]
    vx, vy, vz = state.velocity
    return vx, vy, vz


def _noise3(turn: Any) -> tuple[float, float] | None:
    """A 3D step's noise: None for none (0), else the cap's pair ``(c, phi)``, c in [-1, 1]."""
    if isinstance(turn, numbers.Real) and not isinstance(turn, bool) and turn == 0.0:
        return None
    c, phi = _pair("turn", turn)
    if not -1.0 <= c <= 1.0:
        raise ValueError(f"turn: got c = {c!r}, must be the cosine of the polar angle, in [-1, 1]")
    return c, phi


def _step3(
    config: DroneConfig,
    state: DroneState,
    message: Message,
    heard: Sequence[Message],
    turn: Any,
    readings: Sequence[Reading] | None,
) -> Command:
    """:func:`step` in 3D (the 3D engine's eq. 16-19, ``kernels.space3d.run3``)."""
    noise = _noise3(turn)
    avoid = _avoid(state, readings)
    alpha = _is_alpha(config, state, avoid)
    mission = state.mission
    e: Vector3 = (state.u, state.v, float(state.w or 0.0))
    if alpha:  # the demanded heading (avoidance outranks the path), at min(v0, v_max)
        demanded, mission = _demanded3(config, state) if mission.knows_path else (e, mission)
        if avoid is not None:
            demanded = avoid
        a = demanded
        if noise is not None:
            a = _cap_turn(a, *noise)
        cap = min(config.speed, config.v_max)
        vx, vy, vz = cap * a[0], cap * a[1], cap * a[2]
    else:
        far = config.hops + 1
        ra2 = config.r_align * config.r_align
        r_rep, r_att = config.r_rep, config.r_att
        k_rep = config.c_rep / r_rep
        k_att = config.c_att / (r_att - r_rep)
        ax = ay = az = fx = fy = fz = 0.0
        for m in _kept(config, state, heard):
            if m.sender == state.drone:
                continue
            if not 1 <= m.layer <= far:
                raise ValueError(f"heard: layer {m.layer} of drone {m.sender}, must be 1 .. {far}")
            dx, dy, dz = _offset(config, state, m)
            d2 = dx * dx + dy * dy + dz * dz
            if d2 == 0.0:  # no direction: no force, not aligned with
                continue
            if d2 <= ra2:
                w = config._scaled[m.layer - 1]
                ax += w * m.u
                ay += w * m.v
                az += w * float(m.w or 0.0)
            d = math.sqrt(d2)
            if d <= r_att:  # repulsion (d <= r_rep, away) or attraction (towards)
                f = (r_rep - d) / d * (k_rep if d <= r_rep else k_att)
                fx += f * dx
                fy += f * dy
                fz += f * dz
        # Regulation off and detecting: the avoidance heading as the alignment heading.
        a = avoid if avoid is not None else _unit3(ax, ay, az, e)
        if noise is not None:
            a = _cap_turn(a, *noise)
        va = config.c_align * config.speed
        vx, vy, vz = va * a[0] + fx, va * a[1] + fy, va * a[2] + fz
        norm = _norm3(vx, vy, vz)
        if norm > 0.0:  # eq. 19: the speed capped at v_max; the heading is the velocity's
            scale = min(norm, config.v_max) / norm
            a = (vx / norm, vy / norm, vz / norm)
            vx *= scale
            vy *= scale
            vz *= scale
        else:  # no velocity: the heading is kept
            a = e
    if config.limited:  # dynamics: the velocity change and the turn of a step bounded
        (vx, vy, vz), changed = _bounded3((vx, vy, vz), _previous3(config, state, e), e,
                                          config.dv_max, config.omega_max)  # fmt: skip
        if changed:  # the heading is the velocity flown's (kept when it is 0)
            norm = _norm3(vx, vy, vz)
            a = (vx / norm, vy / norm, vz / norm) if norm > 0.0 else e
    box = 0.0 if config.box is None else config.box
    z = float(state.z or 0.0)
    nxt = DroneState(state.drone, _wrap(state.x + vx, box), _wrap(state.y + vy, box), a[0], a[1],
                     mission, _wrap(z + vz, box), a[2], (vx, vy, vz))  # fmt: skip
    return Command(vx, vy, message.layer, alpha, avoid is not None, nxt, vz)


def step(
    config: DroneConfig,
    state: DroneState,
    message: Message,
    heard: Sequence[Message],
    turn: float | tuple[float, float] = 0.0,
    readings: Sequence[Reading] | None = None,
) -> Command:
    """The drone's velocity command of this step (eq. 16-19) and its next state.

    ``message`` is the drone's own last broadcast (its layer), ``heard`` the
    messages it received in the last round (its own, if there, is ignored),
    ``turn`` the noise angle of this step (uniform on [-eta/2, eta/2]),
    ``readings`` its obstacle readings (default :func:`sense`; the same as
    given to :func:`announce`). Each neighbour is weighted by the layer its
    message announced.

    In 3D (a state with ``z``): ``turn`` is 0 (no noise) or the step's draw
    ``(c, phi)`` of the spherical cap (:class:`DroneConfig`'s ``noise``): the
    new heading is ``sqrt(1 - c^2) (cos(phi) t1 + sin(phi) t2) + c u`` around
    the noise-free one u (docs/3d.md); the command has ``vz`` too.

    Dynamics (a :class:`DroneConfig` with ``a_max`` or ``omega_max`` set,
    docs/realworld.md section 2): the velocity above (eq. 16-19, or an
    alpha drone's) is the desired one; the command is
    :func:`bounded_velocity` of it from the drone's
    :attr:`DroneState.velocity` v(k) (None: min(v0, v_max) along its
    heading), alpha drones too. The heading becomes the command's direction
    (kept when it is 0). ``command.state.velocity`` is the command, the
    v(k) of the next step.
    """
    if state.dim == 3:
        return _step3(config, state, message, heard, turn, readings)
    turn = _real("turn", turn)
    avoid = _avoidance(_readings(state, readings), state.u, state.v)
    alpha = _is_alpha(config, state, avoid)
    mission = state.mission
    u, v = state.u, state.v
    if alpha:  # the demanded heading (avoidance outranks the path), at min(v0, v_max)
        demanded, mission = _demanded(config, state) if mission.knows_path else (0.0, mission)
        if avoid is not None:
            demanded = avoid
        a = math.cos(demanded)
        b = math.sin(demanded)
        if turn != 0.0:
            a, b = _turn(a, b, turn)
        cap = min(config.speed, config.v_max)
        vx = cap * a
        vy = cap * b
    else:
        far = config.hops + 1
        ra2 = config.r_align * config.r_align
        r_rep, r_att = config.r_rep, config.r_att
        k_rep = config.c_rep / r_rep
        k_att = config.c_att / (r_att - r_rep)
        sa = ca = fx = fy = 0.0
        for m in _kept(config, state, heard):
            if m.sender == state.drone:
                continue
            if not 1 <= m.layer <= far:
                raise ValueError(f"heard: layer {m.layer} of drone {m.sender}, must be 1 .. {far}")
            dx, dy = _offset(config, state, m)
            d2 = dx * dx + dy * dy
            if d2 == 0.0:  # no direction: no force, not aligned with
                continue
            if d2 <= ra2:
                w = config._scaled[m.layer - 1]
                ca += w * m.u
                sa += w * m.v
            d = math.sqrt(d2)
            if d <= r_att:  # repulsion (d <= r_rep, away) or attraction (towards)
                f = (r_rep - d) / d * (k_rep if d <= r_rep else k_att)
                fx += f * dx
                fy += f * dy
        if avoid is not None:  # regulation off: the avoidance heading as alignment heading
            a = math.cos(avoid + turn)
            b = math.sin(avoid + turn)
        else:
            if sa == 0.0 and ca == 0.0:  # nobody to align with: keep the heading
                a, b = u, v
            else:
                h = math.hypot(sa, ca)
                a = ca / h
                b = sa / h
            if turn != 0.0:
                a, b = _turn(a, b, turn)
        vx = config.c_align * config.speed * a + fx
        vy = config.c_align * config.speed * b + fy
        norm = math.hypot(vx, vy)
        if norm > 0.0:  # eq. 19: the speed capped at v_max; the heading is the velocity's
            scale = min(norm, config.v_max) / norm
            a = vx / norm
            b = vy / norm
            vx *= scale
            vy *= scale
        else:  # no velocity: the heading is kept
            a, b = u, v
    if config.limited:  # dynamics: the velocity change and the turn of a step bounded
        if state.velocity is None:  # the engine's v(0): min(v0, v_max) along the heading
            cap = min(config.speed, config.v_max)
            ox, oy = cap * u, cap * v
        else:
            ox, oy = state.velocity
        vx, vy, changed = _bounded2(vx, vy, ox, oy, u, v, config.dv_max, config.omega_max)
        if changed:  # the heading is the velocity flown's (kept when it is 0)
            norm = math.hypot(vx, vy)
            if norm > 0.0:
                a = vx / norm
                b = vy / norm
            else:
                a, b = u, v
    box = 0.0 if config.box is None else config.box
    nxt = DroneState(state.drone, _wrap(state.x + vx, box), _wrap(state.y + vy, box), a, b, mission,
                     velocity=(vx, vy))  # fmt: skip
    return Command(vx, vy, message.layer, alpha, avoid is not None, nxt)
