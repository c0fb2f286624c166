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
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flocknav.navigation import FlockingParams, Scenario
    from flocknav.scenarios.obstacles import Obstacle

__all__ = [
    "Command",
    "DroneConfig",
    "DroneState",
    "Message",
    "Mission",
    "Reading",
    "announce",
    "arrives",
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
            uniform on [-eta/2, eta/2] (the controller does not draw it).
        max_neighbours: use at most the nearest this many messages received
            in range (:attr:`reach`), by distance then sender id; 0: all.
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

        The controller has no dynamics bounds: params with ``a_max`` or
        ``omega_max`` set are refused. (Faults are the caller's: a failed
        drone stops calling the controller and broadcasting.)
        """
        a_max = getattr(params, "a_max", math.inf)
        if a_max < math.inf:
            raise ValueError(f"a_max: got {a_max}, must be inf (the controller has no dynamics)")
        omega_max = getattr(params, "omega_max", math.pi)
        if omega_max < math.pi:
            raise ValueError(
                f"omega_max: got {omega_max}, must be pi (the controller has no dynamics)"
            )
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


@dataclass(frozen=True)
class Mission:
    """What one drone knows of the task: the path if it knows it, and what it can sense.

    Attributes:
        knows_path: whether the drone is informed (it flies the path as an
            alpha drone).
        waypoints: the path's waypoints, flown in order (docs/model.md 6.1);
            empty: fly the constant ``heading``.
        closed: whether the path loops back to its first waypoint.
        heading: the constant heading flown without waypoints (radians).
        target, arrivals: the current waypoint and the waypoints reached so
            far (the path's bookkeeping, advanced by :func:`step`).
        obstacles: the obstacles the drone can sense (a
            :class:`~flocknav.scenarios.HalfPlane`, ``Disc`` or ``Segment``
            each): :func:`sense` reads them at the drone's position.
    """

    knows_path: bool = False
    waypoints: tuple[tuple[float, float], ...] = ()
    closed: bool = True
    heading: float = 0.0
    target: int = 0
    arrivals: int = 0
    obstacles: tuple[Obstacle, ...] = ()

    def __post_init__(self) -> None:
        _bool("knows_path", self.knows_path)
        _bool("closed", self.closed)
        object.__setattr__(self, "heading", _real("heading", self.heading))
        points = tuple(_pair(f"waypoints[{k}]", p) for k, p in enumerate(self.waypoints))
        object.__setattr__(self, "waypoints", points)
        _int("target", self.target, 0)
        _int("arrivals", self.arrivals, 0)
        if points and self.target >= len(points):
            raise ValueError(f"target: got {self.target}, must be < {len(points)} (the waypoints)")
        from flocknav.scenarios.obstacles import Disc, HalfPlane, Segment

        obstacles = tuple(self.obstacles)
        for k, o in enumerate(obstacles):
            if not isinstance(o, HalfPlane | Disc | Segment):
                raise ValueError(f"obstacles[{k}]: got {o!r}, must be HalfPlane, Disc or Segment")
        object.__setattr__(self, "obstacles", obstacles)

    @classmethod
    def from_scenario(cls, scenario: Scenario, knows_path: bool) -> Mission:
        """The mission of a drone of a :class:`~flocknav.navigation.Scenario` at its start."""
        from flocknav.scenarios.paths import Waypoints

        path = scenario.path
        if isinstance(path, Waypoints):
            return cls(knows_path, path.points, path.closed, 0.0, 0, 0, scenario.obstacles)
        return cls(knows_path, (), True, path.heading, 0, 0, scenario.obstacles)


@dataclass(frozen=True)
class DroneState:
    """One drone at one step: who it is, where, which way, and its mission.

    Attributes:
        drone: the drone's id (messages carry it; a drone ignores its own).
        x, y: its position.
        u, v: its heading as a unit vector (the direction of its last
            velocity); :attr:`heading` is the angle.
        mission: what it knows of the task.
    """

    drone: int
    x: float
    y: float
    u: float
    v: float
    mission: Mission = field(default_factory=Mission)

    def __post_init__(self) -> None:
        _int("drone", self.drone, 0)
        for name in ("x", "y", "u", "v"):
            object.__setattr__(self, name, _real(name, getattr(self, name)))
        norm = math.hypot(self.u, self.v)
        if abs(norm - 1.0) > 1e-9:
            raise ValueError(f"u, v: got ({self.u}, {self.v}), must be a unit vector")
        if not isinstance(self.mission, Mission):
            raise ValueError(f"mission: got {self.mission!r}, must be a Mission")

    @classmethod
    def start(
        cls, drone: int, position: Sequence[float], heading: float, mission: Mission | None = None
    ) -> DroneState:
        """A drone at ``position`` flying the angle ``heading`` (radians)."""
        x, y = _pair("position", position)
        t = _real("heading", heading)
        return cls(drone, x, y, math.cos(t), math.sin(t), Mission() if mission is None else mission)

    @property
    def heading(self) -> float:
        """The heading angle in (-pi, pi]."""
        return math.atan2(self.v, self.u)


@dataclass(frozen=True)
class Message:
    """What a drone broadcasts in one round of a step.

    Attributes:
        sender: the sending drone's id.
        x, y: its position; u, v: its unit heading.
        layer: its layer code as far as it knows: 1 alpha (it knows the
            path, or with regulation detects an obstacle), 2 beta, 3 gamma
            (H = 2), or 1 + its hop count to an alpha drone, up to H + 1.
    """

    sender: int
    x: float
    y: float
    u: float
    v: float
    layer: int

    def __post_init__(self) -> None:
        _int("sender", self.sender, 0)
        for name in ("x", "y", "u", "v"):
            object.__setattr__(self, name, _real(name, getattr(self, name)))
        _int("layer", self.layer, 1)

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
        heading: the fixed avoidance heading, or None to fly along the boundary.
        tangent: a unit vector along the boundary at the nearest point (used
            when ``heading`` is None: the drone takes the sense closer to its
            heading).
    """

    distance: float
    detection: float
    heading: float | None = None
    tangent: tuple[float, float] = (1.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "distance", _real("distance", self.distance))
        object.__setattr__(self, "detection", _real("detection", self.detection, positive=True))
        if self.heading is not None:
            object.__setattr__(self, "heading", _real("heading", self.heading))
        object.__setattr__(self, "tangent", _pair("tangent", self.tangent))


@dataclass(frozen=True)
class Command:
    """What :func:`step` decides for one drone.

    Attributes:
        vx, vy: the velocity command (the displacement of one step).
        layer: the drone's layer code at this step (the one it announced last).
        alpha: whether it flew as an alpha drone (its demanded heading).
        detects: whether it detected an obstacle.
        state: its state at the next step, having flown the command (the
            position moved by ``(vx, vy)``, wrapped in the periodic box; the
            heading the direction of the velocity; the path advanced).
    """

    vx: float
    vy: float
    layer: int
    alpha: bool
    detects: bool
    state: DroneState


def sense(state: DroneState) -> tuple[Reading, ...]:
    """The readings of the mission's obstacles at the drone's position (docs/model.md 6.2).

    A drone with a real sensor builds its :class:`Reading` objects itself and
    passes them to :func:`announce` and :func:`step` instead. (Obstacles are
    not periodic, as in the engine.)
    """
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


def _avoidance(readings: Sequence[Reading], u: float, v: float) -> float | None:
    """The avoidance heading of the nearest detected obstacle, or None when none is detected."""
    best = math.inf
    heading = None
    for r in readings:
        if r.distance <= r.detection and r.distance < best:
            best = r.distance
            if r.heading is not None:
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


def _is_alpha(config: DroneConfig, state: DroneState, avoid: float | None) -> bool:
    return state.mission.knows_path or (config.regulation and avoid is not None)


def _offset(config: DroneConfig, state: DroneState, m: Message) -> tuple[float, float]:
    """``x_i - x_j``: from the sender ``m`` to the drone (minimum image in the box)."""
    box = 0.0 if config.box is None else config.box
    return _minimum_image(state.x - m.x, box), _minimum_image(state.y - m.y, box)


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
        dx, dy = _offset(config, state, m)
        d2 = dx * dx + dy * dy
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
    2 the position noise, 3 and 4 the heading noise. It is the engine's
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
    every round of the step.
    """
    x, y, u, v = message.x, message.y, message.u, message.v
    if sigma_pos > 0.0:
        z1, z2 = _gaussians(key, step, receiver, message.sender, 1)
        x = x + sigma_pos * z1
        y = y + sigma_pos * z2
    if sigma_heading > 0.0:
        z3, _ = _gaussians(key, step, receiver, message.sender, 3)
        u, v = _turn(u, v, sigma_heading * z3)
    return replace(message, x=x, y=y, u=u, v=v)


def announce(
    config: DroneConfig, state: DroneState, readings: Sequence[Reading] | None = None
) -> Message:
    """The first broadcast of a step: layer 1 when the drone is alpha, else H + 1 (unknown).

    A drone is alpha when it knows the path or, with layer regulation, when
    it detects an obstacle (``readings``: its sensor's, default
    :func:`sense`).
    """
    avoid = _avoidance(_readings(state, readings), state.u, state.v)
    layer = 1 if _is_alpha(config, state, avoid) else config.hops + 1
    return Message(state.drone, state.x, state.y, state.u, state.v, layer)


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
        dx, dy = _offset(config, state, m)
        d2 = dx * dx + dy * dy
        if 0.0 < d2 <= r2 and m.layer < best:
            best = m.layer
    return replace(message, layer=min(far, best + 1))


def _demanded(config: DroneConfig, state: DroneState) -> tuple[float, Mission]:
    """The path's heading (docs/model.md 6.1) and the mission with its waypoint advanced."""
    mission = state.mission
    points = mission.waypoints
    if not points:
        return mission.heading, mission
    box = 0.0 if config.box is None else config.box
    p = len(points)
    target, arrivals = mission.target, mission.arrivals
    wx, wy = points[target]
    if math.hypot(_minimum_image(wx - state.x, box), _minimum_image(wy - state.y, box)) <= (
        config.speed
    ):
        arrivals += 1
        if mission.closed:
            target = (target + 1) % p
        elif target + 1 < p:
            target += 1
    if not mission.closed and arrivals >= p:
        heading = state.heading  # the end of an open path: fly on
    else:
        wx, wy = points[target]
        heading = math.atan2(_minimum_image(wy - state.y, box), _minimum_image(wx - state.x, box))
    if (target, arrivals) != (mission.target, mission.arrivals):
        mission = replace(mission, target=target, arrivals=arrivals)
    return heading, mission


def step(
    config: DroneConfig,
    state: DroneState,
    message: Message,
    heard: Sequence[Message],
    turn: float = 0.0,
    readings: Sequence[Reading] | None = None,
) -> Command:
    """The drone's velocity command of this step (eq. 16-19) and its next state.

    ``message`` is the drone's own last broadcast (its layer), ``heard`` the
    messages it received in the last round (its own, if there, is ignored),
    ``turn`` the noise angle of this step (uniform on [-eta/2, eta/2]),
    ``readings`` its obstacle readings (default :func:`sense`; the same as
    given to :func:`announce`). Each neighbour is weighted by the layer its
    message announced.
    """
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
    box = 0.0 if config.box is None else config.box
    nxt = DroneState(state.drone, _wrap(state.x + vx, box), _wrap(state.y + vy, box), a, b, mission)
    return Command(vx, vy, message.layer, alpha, avoid is not None, nxt)
