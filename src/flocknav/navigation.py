"""Flocking navigation and obstacle avoidance (docs/model.md sections 5-7; paper 3.2-3.3, 4.3).

Only the informed drones know the path; the others follow by alignment
(eq. 11 with the layer weights), attraction (eq. 16) and repulsion
(eq. 17), with the speed capped at v_max (eq. 18-19). Drones that detect an
obstacle take over as alpha drones when layer regulation is on.

>>> from flocknav.navigation import FlockingParams, avoidance_scenario, run_flight
>>> on = run_flight(FlockingParams(), avoidance_scenario(), seed=0)
>>> off = run_flight(FlockingParams(regulation=False), avoidance_scenario(), seed=0)
>>> on.closest_approach[0] > 0, on.dis[0] > off.dis[0]
(True, True)
"""

from __future__ import annotations

import math
import numbers
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from flocknav.params import (
    BOUNDARIES,
    RunParams,
    check_choice,
    check_dim,
    check_hops,
    check_int,
    check_length,
    check_real,
    check_spread,
    check_weights,
    columns,
    layer_weights,
)
from flocknav.scenarios.obstacles import (
    Cylinder,
    Disc,
    HalfPlane,
    HalfSpace,
    Obstacle,
    Obstacle3,
    Segment,
    Sphere,
    encode,
    encode3,
    wall,
    wall3d,
)
from flocknav.scenarios.paths import ConstantHeading, Path, Waypoints, rectangle, rectangle3d
from flocknav.simulate import Recording, map_trials, trial_seed
from flocknav.space import Box
from flocknav.state import check_given, wrap_angle

if TYPE_CHECKING:
    import pandas as pd


@dataclass(frozen=True)
class FlockingParams:
    """The WVEM-based flocking algorithm (eq. 16-19), with the paper's defaults.

    Attributes:
        agents: number of drones N.
        speed: v0, the speed of the alignment term and of alpha drones.
        radius: interaction radius r: layers (eq. 7) and the follower graph.
        noise: eta; heading noise uniform on [-eta/2, eta/2].
        k_alpha, k_beta, k_gamma: layer weights (eq. 10).
        hops, hop_weights: the hop-count hierarchy (as in
            :class:`~flocknav.params.AlignmentParams`; WVEM is hops = 2).
        c_align, r_align: alignment coefficient and radius (r_align None: r).
        c_rep, r_rep: repulsion coefficient and range (eq. 17).
        c_att, r_att: attraction coefficient and range (eq. 16), r_rep < r_att.
        v_max: speed cap of eq. 19.
        regulation: layer regulation on (a drone that detects an obstacle
            becomes alpha) or off (it keeps its layer and only takes the
            avoidance heading as its alignment heading).
        informed: number of drones that know the path (drones 0 .. informed-1).
        boundary: ``open`` plane (the paper) or ``periodic`` box of side ``box``.
        a_max: the dynamics' acceleration bound (docs/realworld.md): a
            drone's velocity changes by at most a_max dt a step, along the
            straight line towards the desired velocity (inf: no bound).
        omega_max: the largest turn of a step, radians in (0, pi] (pi: no bound).
        dt: the length of a step in seconds (> 0); only a_max dt and the
            times reported in seconds use it.
        hazard: the probability, each step, that a live drone fails (in [0, 1]).
        p_loss: radio (docs/realworld.md section 5): the probability that a
            directed message is lost, independently per message and step.
        delay: a message arrives this many steps after it was sent (>= 0).
        max_neighbours: a drone uses at most the nearest this many of the
            messages it received (None: all).
        sigma_pos, sigma_heading: sensing noise of every received message:
            a Gaussian error of this standard deviation on each coordinate
            of the position, and a Gaussian turn (radians) of the heading
            (in 3D a tilt by a Gaussian angle in a uniform direction).
        dim: 2 (the plane) or 3 (3D flights, docs/3d.md: open space or the
            periodic cube; headings are unit vectors, the noise is uniform on
            the spherical cap of angular radius eta/2). The real-world
            conditions (a_max ... sigma_heading) work in 3D too
            (docs/realworld.md, "In 3D").
    """

    agents: int = 15
    speed: float = 0.1
    radius: float = 1.0
    noise: float = 0.1
    k_alpha: float = 50.0
    k_beta: float = 16.0
    k_gamma: float = 1.0
    hops: int = 2
    hop_weights: tuple[float, ...] = ()
    c_align: float = 1.0
    r_align: float | None = None
    c_rep: float = 0.05
    r_rep: float = 0.7
    c_att: float = 0.001
    r_att: float = 1.0
    v_max: float = 0.1
    regulation: bool = True
    informed: int = 1
    boundary: str = "open"
    box: float | None = None
    a_max: float = math.inf
    omega_max: float = math.pi
    dt: float = 1.0
    hazard: float = 0.0
    p_loss: float = 0.0
    delay: int = 0
    max_neighbours: int | None = None
    sigma_pos: float = 0.0
    sigma_heading: float = 0.0
    dim: int = 2

    def __post_init__(self) -> None:
        check_dim(self.dim)
        object.__setattr__(self, "dim", int(self.dim))
        check_int("agents", self.agents, minimum=1)
        check_int("informed", self.informed, minimum=0)
        if self.informed > self.agents:
            raise ValueError(f"informed: got {self.informed}, must be <= agents ({self.agents})")
        check_real("noise", self.noise, ge=0.0)
        # Speeds and coefficients are 0 or >= 1e-100, like lengths: velocities
        # made of subnormal numbers would lose their direction.
        for name in ("speed", "c_align", "c_rep", "c_att"):
            check_length(name, getattr(self, name), zero=True)
        for name in ("radius", "r_rep", "r_att", "v_max"):
            check_length(name, getattr(self, name))
        check_weights(self)
        object.__setattr__(self, "hop_weights", check_hops(self))
        # Repulsion and attraction are summed in one pass, scaled by the larger
        # coefficient: the smaller must not underflow against it.
        check_spread(self, ("c_rep", "c_att"), "coefficient", zero=True)
        if self.r_align is not None:
            check_length("r_align", self.r_align)
        if self.r_rep >= self.r_att:
            raise ValueError(f"r_rep: got {self.r_rep}, must be < r_att ({self.r_att})")
        if not isinstance(self.regulation, bool):
            raise ValueError(f"regulation: got {self.regulation!r}, must be true or false")
        check_choice("boundary", self.boundary, BOUNDARIES)
        if self.boundary == "periodic":
            if self.box is None:
                raise ValueError("box: got None, a periodic boundary needs the box side")
            check_length("box", self.box)
        elif self.box is not None:
            raise ValueError(f"box: got {self.box}, the open plane has no box (boundary 'open')")
        a_max = self.a_max
        if not isinstance(a_max, numbers.Real) or isinstance(a_max, bool) or not float(a_max) > 0.0:
            raise ValueError(f"a_max: got {a_max!r}, must be a number > 0 (inf: no bound)")
        check_real("omega_max", self.omega_max, gt=0.0, le=math.pi)
        check_real("dt", self.dt, gt=0.0)
        check_real("hazard", self.hazard, ge=0.0, le=1.0)
        check_real("p_loss", self.p_loss, ge=0.0, le=1.0)
        check_int("delay", self.delay, minimum=0)
        k = self.max_neighbours
        if k is not None:
            if not isinstance(k, numbers.Integral) or isinstance(k, bool) or k < 1:
                raise ValueError(f"max_neighbours: got {k!r}, must be an integer >= 1 (None: all)")
            object.__setattr__(self, "max_neighbours", int(k))
        object.__setattr__(self, "delay", int(self.delay))
        check_real("sigma_pos", self.sigma_pos, ge=0.0)
        check_real("sigma_heading", self.sigma_heading, ge=0.0)
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type == "float" or (f.type == "float | None" and value is not None):
                object.__setattr__(self, f.name, float(value))

    @property
    def space(self) -> Box:
        """The periodic box of side ``box``, or the open plane."""
        return Box(self.box)

    @property
    def weights(self) -> tuple[float, ...]:
        """The weights by hop, ``k_0 .. k_H`` (``k_alpha, k_beta, k_gamma`` for H = 2)."""
        return self.hop_weights or (self.k_alpha, self.k_beta, self.k_gamma)

    @property
    def alignment_radius(self) -> float:
        return self.radius if self.r_align is None else self.r_align

    @property
    def radio(self) -> bool:
        """Whether any radio condition is on (loss, delay, a neighbour limit, sensing noise)."""
        return (
            self.p_loss > 0.0
            or self.delay > 0
            or self.max_neighbours is not None
            or self.sigma_pos > 0.0
            or self.sigma_heading > 0.0
        )

    @property
    def limited(self) -> bool:
        """Whether the dynamics bound the velocity change or the turn of a step."""
        return self.a_max < math.inf or self.omega_max < math.pi


@dataclass(frozen=True)
class Scenario:
    """What the flock flies: path, obstacles, start and length (docs/model.md section 8.3).

    A scenario is 2D or 3D (:attr:`dim`: the coordinates of
    ``informed_start``); its path and obstacles must be of the same
    dimension (docs/3d.md, "3D flights").

    Attributes:
        path: what the informed drones follow.
        obstacles: any number of obstacles (2D: HalfPlane, Disc, Segment;
            3D: HalfSpace, Sphere, Cylinder).
        informed_start: where the informed drones start: ``(x, y)``, or
            ``(x, y, z)`` in 3D.
        start_region: ``(x0, y0, x1, y1)`` (3D: ``(x0, y0, z0, x1, y1,
            z1)``): the others start uniform in it.
        start_heading: every drone's initial heading, or None for uniform on
            [0, 2 pi) (3D: the azimuth of a heading in the x-y plane; None:
            uniform on the sphere).
        max_steps: at most this many steps.
        laps: stop after this many laps of a closed path (at the end of an
            open one when > 0); 0 flies ``max_steps`` steps.
        safety: two drones closer than this count as a collision.
        t_dis: Dis (eq. 24) averages the last ``t_dis`` steps.
        failures: ``(drone, step)`` pairs (docs/realworld.md): that drone
            fails at that step (0 .. max_steps), and from then on neither
            moves nor broadcasts; also ``"3:100,5:200"``.
        swarm_metrics: measure the cohesion, the connectivity and the closest
            pair at every step (:class:`FlightSeries`).
    """

    path: Path = field(default_factory=rectangle)
    obstacles: tuple[Any, ...] = ()  # (Obstacle in 2D, Obstacle3 in 3D)
    informed_start: tuple[float, ...] = (0.9585, 0.9585)
    start_region: tuple[float, ...] = (0.0, 0.0, 1.917, 1.917)
    start_heading: float | None = None
    max_steps: int = 5000
    laps: int = 1
    safety: float = 0.1
    t_dis: int = 20
    failures: tuple[tuple[int, int], ...] = ()
    swarm_metrics: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.path, ConstantHeading | Waypoints):
            raise ValueError(f"path: got {self.path!r}, must be ConstantHeading or Waypoints")
        try:
            start = tuple(float(c) for c in self.informed_start)
        except (TypeError, ValueError):
            raise ValueError(
                f"informed_start: got {self.informed_start!r}, must be (x, y) or (x, y, z)"
            ) from None
        if len(start) not in (2, 3):
            raise ValueError(
                f"informed_start: got {self.informed_start!r}, must be (x, y) or (x, y, z)"
            )
        for c in start:
            check_real("informed_start", c)
        object.__setattr__(self, "informed_start", start)
        dim = len(start)
        _check_scenario_dim(self.path, self.obstacles, dim)
        obstacles = tuple(self.obstacles)
        object.__setattr__(self, "obstacles", obstacles)
        region = tuple(float(c) for c in self.start_region)
        if len(region) != 2 * dim or not all(math.isfinite(c) for c in region):
            shape = "(x0, y0, x1, y1)" if dim == 2 else "(x0, y0, z0, x1, y1, z1)"
            raise ValueError(
                f"start_region: got {self.start_region}, must be {2 * dim} finite numbers "
                f"{shape} in {dim}D"
            )
        if not all(region[dim + a] > region[a] for a in range(dim)):
            if dim == 2:
                raise ValueError(
                    f"start_region: got {region}, must be (x0, y0, x1, y1), x1 > x0, y1 > y0"
                )
            raise ValueError(
                f"start_region: got {region}, must be (x0, y0, z0, x1, y1, z1), x1 > x0, "
                "y1 > y0, z1 > z0"
            )
        for c in region:
            check_real("start_region", c)
        object.__setattr__(self, "start_region", region)
        if self.start_heading is not None:
            check_real("start_heading", self.start_heading)
        check_int("max_steps", self.max_steps, minimum=0)
        check_int("laps", self.laps, minimum=0)
        check_length("safety", self.safety, zero=True)
        check_int("t_dis", self.t_dis, minimum=1)
        object.__setattr__(self, "failures", check_failures(self.failures, self.max_steps))
        if not isinstance(self.swarm_metrics, bool):
            raise ValueError(f"swarm_metrics: got {self.swarm_metrics!r}, must be true or false")
        for k, o in enumerate(obstacles):
            if _region_overlaps(region, o):
                raise ValueError(
                    f"start_region: {region} overlaps obstacles[{k}] ({type(o).__name__}); "
                    "drones must start in free space"
                )
            if float(o.distance(np.array([self.informed_start]))[0]) < 0:
                raise ValueError(f"informed_start: {self.informed_start} is inside obstacles[{k}]")

    @property
    def dim(self) -> int:
        """2 or 3: the coordinates of ``informed_start`` (and of the path and obstacles)."""
        return len(self.informed_start)

    def run(self, record_every: int = 0) -> RunParams:
        """The scenario's own run control: ``max_steps`` steps, no consistency stop.

        (The flight also stops at the end of its path: ``laps``.)
        """
        return RunParams(threshold=None, max_steps=self.max_steps, record_every=record_every)


_OBSTACLE_KINDS = {2: (HalfPlane, Disc, Segment), 3: (HalfSpace, Sphere, Cylinder)}


def _check_scenario_dim(path: Path, obstacles: Any, dim: int) -> None:
    """Refuse a path or obstacle of the other dimension than the scenario's, in one line.

    (Their coordinates beyond 1e100 in magnitude they refuse themselves.)"""
    where = f"the scenario is {dim}D (informed_start has {dim} coordinates)"
    if isinstance(path, Waypoints) and path.dim != dim:
        raise ValueError(f"path: got {path.dim}D waypoints, must be {dim}D: {where}")
    if isinstance(path, ConstantHeading) and dim == 2 and path.elevation != 0.0:
        raise ValueError(f"path.elevation: got {path.elevation!r}, must be 0 in 2D: {where}")
    try:
        items = tuple(obstacles)
    except TypeError:
        raise ValueError(f"obstacles: got {obstacles!r}, must be a sequence of obstacles") from None
    names = {2: "HalfPlane, Disc or Segment", 3: "HalfSpace, Sphere or Cylinder"}
    for k, o in enumerate(items):
        if isinstance(o, _OBSTACLE_KINDS[5 - dim]):
            raise ValueError(
                f"obstacles[{k}]: got a {type(o).__name__}, a {5 - dim}D obstacle, must be "
                f"{dim}D ({names[dim]}): {where}"
            )
        if not isinstance(o, _OBSTACLE_KINDS[dim]):
            raise ValueError(f"obstacles: got {o!r}, must be {names[dim]}")


def parse_failures(text: str) -> tuple[tuple[int, int], ...]:
    """``"3:100,5:200"`` as ``((3, 100), (5, 200))`` (drone 3 fails at step 100, ...).

    >>> parse_failures("3:100, 5:200")
    ((3, 100), (5, 200))
    """
    pairs = []
    for part in text.split(","):
        if not part.strip():
            continue
        drone, sep, step = part.partition(":")
        try:
            if not sep:
                raise ValueError
            pairs.append((int(drone), int(step)))
        except ValueError:
            raise ValueError(
                f"failures: got {text!r}, must be DRONE:STEP pairs separated by commas "
                "(e.g. 3:100,5:200)"
            ) from None
    return tuple(pairs)


def check_failures(failures: Any, max_steps: int) -> tuple[tuple[int, int], ...]:
    """The failure schedule as ``(drone, step)`` int pairs, each step in ``[0, max_steps]``."""
    if isinstance(failures, str):
        failures = parse_failures(failures)
    try:
        pairs = [tuple(pair) for pair in failures]
    except TypeError:
        raise ValueError(f"failures: got {failures!r}, must be (drone, step) pairs") from None
    seen: set[int] = set()
    out = []
    for pair in pairs:
        if len(pair) != 2:
            raise ValueError(f"failures: got {pair!r}, must be a (drone, step) pair")
        drone, step = pair
        check_int("failures: drone", drone, minimum=0)
        if not isinstance(step, numbers.Integral) or isinstance(step, bool):
            raise ValueError(f"failures: step of drone {drone}: got {step!r}, must be an integer")
        if not 0 <= int(step) <= max_steps:
            raise ValueError(
                f"failures: step of drone {drone}: got {step}, must be from 0 to max_steps "
                f"({max_steps})"
            )
        if drone in seen:
            raise ValueError(f"failures: drone {drone} is listed twice, must fail once")
        seen.add(int(drone))
        out.append((int(drone), int(step)))
    return tuple(out)


def check_faults(params: FlockingParams, scenario: Scenario) -> None:
    """Refuse a failure schedule naming a drone the flock does not have."""
    for drone, _ in scenario.failures:
        if drone >= params.agents:
            raise ValueError(
                f"failures: drone {drone} is out of range, must be from 0 to agents - 1 "
                f"({params.agents - 1})"
            )


def fail_informed(
    params: FlockingParams, scenario: Scenario, step: int
) -> tuple[tuple[int, int], ...]:
    """The scenario's failures plus the informed drones' (0 .. informed-1) at ``step``."""
    check_int("fail_informed_at", step, minimum=0)
    if params.informed == 0:
        raise ValueError(
            f"fail_informed_at: got {step}, but there is no informed drone (informed = 0)"
        )
    if step > scenario.max_steps:
        raise ValueError(
            f"fail_informed_at: got {step}, must be from 0 to max_steps ({scenario.max_steps})"
        )
    for drone, at in scenario.failures:
        if drone < params.informed:  # (said here: "listed twice" would name one list)
            raise ValueError(
                f"fail_informed_at: got {step}, but failures already has informed drone {drone} "
                f"fail at step {at}; give each drone's failure once"
            )
    return (*scenario.failures, *((d, step) for d in range(params.informed)))


def _region_overlaps(region: tuple[float, ...], o: Obstacle | Obstacle3) -> bool:
    if len(region) == 6:
        lo = np.array(region[:3])
        hi = np.array(region[3:])
        if isinstance(o, HalfSpace):
            corners = np.array([[(lo, hi)[b >> a & 1][a] for a in range(3)] for b in range(8)])
            return bool((o.distance(corners) < 0).any())
        if isinstance(o, Sphere):
            near = np.clip(np.array(o.center), lo, hi)
            return float(np.linalg.norm(near - np.array(o.center))) < o.radius
        assert isinstance(o, Cylinder)
        cx = min(max(o.center_xy[0], lo[0]), hi[0])
        cy = min(max(o.center_xy[1], lo[1]), hi[1])
        return math.hypot(cx - o.center_xy[0], cy - o.center_xy[1]) < o.radius
    x0, y0, x1, y1 = region
    corners = np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
    if isinstance(o, HalfPlane):
        return bool((o.distance(corners) < 0).any())
    if isinstance(o, Disc):
        cx = min(max(o.center[0], x0), x1)
        cy = min(max(o.center[1], y0), y1)
        return math.hypot(cx - o.center[0], cy - o.center[1]) < o.radius
    # A segment overlaps the rectangle when an end is inside or it crosses an edge.
    assert isinstance(o, Segment)
    ends = np.array([o.a, o.b])
    inside = (ends[:, 0] > x0) & (ends[:, 0] < x1) & (ends[:, 1] > y0) & (ends[:, 1] < y1)
    if inside.any():
        return True
    from flocknav.kernels.obstacles import crosses

    g = np.array(o.geometry())
    edges = [*zip(corners, np.roll(corners, -1, axis=0), strict=True)]
    return any(crosses(2, g, p[0], p[1], q[0], q[1]) for p, q in edges)


# 3D flights start in a cube of this side (15 drones at about rho3 = 3.0766).
START_SIDE_3D = 1.7
ALTITUDE = 5.0


# Beyond 2^53 in magnitude neighbouring floats are 2 apart or more: the default
# scenarios' start cube of side 1.7 around the altitude would round to a point.
MAX_ALTITUDE = 2.0**53


def check_altitude(altitude: Any) -> None:
    """Refuse an altitude that is no number, or one too large for a start cube around it."""
    check_real("altitude", altitude)
    if abs(altitude) >= MAX_ALTITUDE:
        raise ValueError(
            f"altitude: got {altitude:g}, must be less than 2^53 = {MAX_ALTITUDE:.5g} in "
            f"magnitude (beyond it the flock's start cube of side {START_SIDE_3D:g} rounds to a "
            "point)"
        )


def navigation_scenario(dim: int = 2, altitude: float = ALTITUDE) -> Scenario:
    """Figure 9: one lap of the 20 x 10 rectangle, uniform start headings.

    ``dim = 3``: the same lap at height ``altitude`` (:func:`rectangle3d`), the flock
    starting in a cube of side 1.7 centred on the informed drone's start,
    headings uniform on the sphere.
    """
    check_dim(dim)
    check_altitude(altitude)
    if dim == 3:
        path = rectangle3d(altitude=altitude)
        start = path.points[0]
        h = START_SIDE_3D / 2
        region = (*(c - h for c in start), *(c + h for c in start))
        return Scenario(path=path, informed_start=start, start_region=region)
    return Scenario()


def avoidance_scenario(dim: int = 2, altitude: float = ALTITUDE) -> Scenario:
    """Figure 10: the wall x = 13, informed drone flying east, 300 steps.

    ``dim = 3``: the wall as a vertical half-space (:func:`wall3d`, fixed
    avoidance heading +y), the flock flying east at height ``altitude`` from a
    cube of side 1.7 (x, y from 0; z around the altitude), the informed drone
    at its corner.
    """
    check_dim(dim)
    check_altitude(altitude)
    if dim == 3:
        h = START_SIDE_3D / 2
        return Scenario(
            path=ConstantHeading(0.0),
            obstacles=(wall3d(13.0, detection=1.0, heading=(0.0, 1.0, 0.0)),),
            informed_start=(0.0959, 0.0959, altitude),
            start_region=(0.0, 0.0, altitude - h, START_SIDE_3D, START_SIDE_3D, altitude + h),
            start_heading=0.0,
            max_steps=300,
            laps=0,
        )
    return Scenario(
        path=ConstantHeading(0.0),
        obstacles=(wall(13.0, detection=1.0, heading=math.pi / 2),),
        informed_start=(0.0959, 0.0959),
        start_heading=0.0,
        max_steps=300,
        laps=0,
    )


@dataclass(frozen=True, eq=False)
class FlightSeries:
    """Per-step measurements of a flight, steps 0 .. last.

    Attributes:
        layer_counts: int64 (K, H + 1), drones in layers alpha, beta, gamma
            (for H = 2; by hop 0 .. H in a hop hierarchy).
        waypoint: int64 (K,), the first informed drone's current waypoint
            (-1 without informed drones; 0 for a constant heading).
        cross_track: float64 (K,), distance of the flock's centroid to the path
            (a constant heading's path is the line along it through the first
            informed drone's start, or without informed drones through the
            flock's starting centroid).
        obstacle_distance: float64 (K, M), mean signed distance of the
            drones to each obstacle.
        consistency, polarisation: float64 (K,), Deg (eq. 20-22; the
            reference is a constant heading, or for waypoints the flock's
            circular mean) and the polarisation, when the run control asked
            for them (``record_series``); else None. They count every drone,
            a failed one with the heading it had when it failed.
        alive: int64 (K,), the drones that have not failed (docs/realworld.md);
            None where the series was made without it.
        cohesion, connectivity, separation: float64 (K,), with the
            scenario's ``swarm_metrics`` (else None), over the live drones:
            their mean distance to their centroid, the fraction of them in
            the largest connected component of the interaction graph
            (0 < d <= r), and the smallest distance of two of them (pairs
            within max(r, r_align, r_att, safety); inf if none).
        delivered, lost: int64 (K,), with radio conditions (else None): the
            messages in range (docs/realworld.md section 5) that arrived, and
            that were lost, over all receivers at each step.
    """

    layer_counts: np.ndarray
    waypoint: np.ndarray
    cross_track: np.ndarray
    obstacle_distance: np.ndarray
    consistency: np.ndarray | None = None
    polarisation: np.ndarray | None = None
    alive: np.ndarray | None = None
    cohesion: np.ndarray | None = None
    connectivity: np.ndarray | None = None
    separation: np.ndarray | None = None
    delivered: np.ndarray | None = None
    lost: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class FlightState:
    """A flight at one step: all that the next step needs.

    Attributes:
        positions: float64 (N, 2); headings: float64 (N,), the direction of
            each drone's velocity. In 3D: positions (N, 3) and headings
            (N, 3), unit vectors.
        target, arrivals: int64 (N,), each informed drone's current waypoint
            and how many waypoints it has reached (zeros at the start).
        velocities: float64 (N, 2) ((N, 3) in 3D), each drone's velocity at
            this step, which the dynamics' bounds start from
            (docs/realworld.md); None: min(v0, v_max) along its heading.
        failed: bool (N,), the drones that have failed (None: none).
    """

    positions: np.ndarray
    headings: np.ndarray
    target: np.ndarray
    arrivals: np.ndarray
    velocities: np.ndarray | None = None
    failed: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = self.headings.shape[0]
        three = np.ndim(self.headings) == 2
        if three and np.shape(self.headings) != (n, 3):
            raise ValueError(
                f"headings: got shape {np.shape(self.headings)}, must be (N,) angles or (N, 3) "
                "unit vectors"
            )
        d = 3 if three else 2
        shapes = [("positions", (n, d)), ("target", (n,)), ("arrivals", (n,))]
        shapes += [(name, want) for name, want in (("velocities", (n, d)), ("failed", (n,)))
                   if getattr(self, name) is not None]  # fmt: skip
        for name, want in shapes:
            got = np.shape(getattr(self, name))
            if got != want:
                raise ValueError(f"{name}: got shape {got}, must be {want} for {n} drones")
        floats = ("positions", "headings", "velocities")
        for name in (f for f in floats if getattr(self, f) is not None):
            values = np.asarray(getattr(self, name), dtype=float)
            if not np.isfinite(values).all():
                raise ValueError(f"{name}: got a NaN or infinite value, must be finite")
            object.__setattr__(self, name, values.copy())
        if three and n:
            norms = np.linalg.norm(self.headings, axis=1)
            if float(np.abs(norms - 1.0).max()) > 1e-9:
                raise ValueError(
                    f"headings: got vectors of length {float(norms.max()):g} or other than 1, "
                    "must be unit vectors"
                )
        for name in ("target", "arrivals"):
            values = np.asarray(getattr(self, name))
            if values.dtype.kind not in "iu" or (values < 0).any():
                raise ValueError(f"{name}: got {values!r}, must be integers >= 0")
            object.__setattr__(self, name, values.astype(np.int64))
        if self.failed is not None:
            failed = np.asarray(self.failed)
            if failed.dtype != np.bool_:
                raise ValueError(f"failed: got dtype {failed.dtype}, must be bool")
            object.__setattr__(self, "failed", failed.copy())
        for name in ("positions", "headings", "target", "arrivals", "velocities", "failed"):
            if getattr(self, name) is not None:
                getattr(self, name).setflags(write=False)

    @property
    def agents(self) -> int:
        return int(self.headings.shape[0])

    @property
    def dim(self) -> int:
        """2, or 3 for a 3D flight's state (headings as unit vectors)."""
        return 3 if self.headings.ndim == 2 else 2


@dataclass(frozen=True, eq=False)
class FlightResult:
    """The outcome of one flight (docs/model.md section 7).

    Attributes:
        trial, seed: the stream (see :func:`flocknav.trial_seed`).
        steps: the last step simulated.
        followers: non-informed drones in the informed drone's connected
            component of the interaction graph (edges d <= r) at the end.
        following: bool (N,), the drones in that component (informed ones included).
        dis: per obstacle, Dis of eq. 24: the mean signed distance of all
            drones over the last t_dis steps (x_obs - x_i for the paper's wall).
        closest_approach: per obstacle, the minimum signed distance of any
            drone over the run (> 0: nobody reached it).
        obstacle_collisions: drone moves that ended inside (or crossed) an obstacle.
        drone_collisions: pair-steps with two live drones closer than ``safety``.
        min_distance: the smallest distance between two live drones over the
            run (pairs within max(r, r_align, r_att, safety); inf if none came
            closer).
        positions, headings: the final state, (N, 2) and (N,); in 3D (N, 3)
            and (N, 3), unit vectors.
        series: per-step measurements; recording: snapshots when asked for.
        final: the final state with the path bookkeeping, to fly on from.
        failed: drones failed by the end (docs/realworld.md).
        failed_collisions: pair-steps with a live drone closer than
            ``safety`` to a failed one.
        cohesion, connectivity: with the scenario's ``swarm_metrics`` (else
            NaN), at the last step, over the live drones: the mean distance
            to their centroid and the fraction of them in the largest
            connected component of the interaction graph (0 < d <= r; NaN
            when none is live). See :class:`FlightSeries`.
        cohesion_mean, connectivity_min: the mean cohesion and the lowest
            connectivity over the steps (NaN without ``swarm_metrics``).
        fail_step: int64 (N,), the step each drone failed at (-1: never).
        messages_delivered, messages_lost: with radio conditions, the
            messages in range delivered and lost over the flight (0 without:
            nothing is counted).
        duration: the flight's length in seconds, ``steps`` x ``dt``.
    """

    trial: int
    seed: int
    steps: int
    followers: int
    following: np.ndarray
    dis: tuple[float, ...]
    closest_approach: tuple[float, ...]
    obstacle_collisions: int
    drone_collisions: int
    min_distance: float
    positions: np.ndarray
    headings: np.ndarray
    series: FlightSeries
    recording: Recording | None = None
    final: FlightState | None = None
    failed: int = 0
    failed_collisions: int = 0
    cohesion: float = math.nan
    connectivity: float = math.nan
    cohesion_mean: float = math.nan
    connectivity_min: float = math.nan
    fail_step: np.ndarray | None = None
    messages_delivered: int = 0
    messages_lost: int = 0
    duration: float = math.nan

    # The fields that make a flight's row in every table; their types give the
    # columns' types (per-obstacle results are added as dis_k, closest_approach_k).
    OUTCOME: ClassVar[tuple[str, ...]] = (
        "steps", "followers", "min_distance", "drone_collisions", "obstacle_collisions",
        "failed", "failed_collisions", "cohesion", "connectivity", "cohesion_mean",
        "connectivity_min", "messages_delivered", "messages_lost", "duration",
    )  # fmt: skip

    def outcome(self) -> dict[str, Any]:
        """The flight's scalar results as one table row (per-obstacle ones aside)."""
        return {name: getattr(self, name) for name in self.OUTCOME}

    @property
    def crossed(self) -> bool:
        """Whether any drone ever reached or crossed an obstacle."""
        return self.obstacle_collisions > 0 or any(c < 0 for c in self.closest_approach)


def initial_flock(
    params: FlockingParams, scenario: Scenario, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, 2) and headings (N,) at step 0.

    Draws x then y of every drone uniform in the start region, then (unless
    ``start_heading`` is set) every heading uniform on [0, 2 pi); the
    informed drones are then put at ``informed_start``.
    """
    n = params.agents
    if scenario.dim == 3:
        return _initial_flock3(params, scenario, rng)
    x0, y0, x1, y1 = scenario.start_region
    pos = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)])
    if scenario.start_heading is None:
        theta = wrap_angle(rng.uniform(0.0, 2 * math.pi, n))
    else:
        theta = np.full(n, float(wrap_angle(np.array(scenario.start_heading))))
    pos[: params.informed] = scenario.informed_start
    return pos, theta


def _initial_flock3(
    params: FlockingParams, scenario: Scenario, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`initial_flock` in 3D: x, then y, then z of every drone uniform in the start
    region; then (unless ``start_heading``, an azimuth in the x-y plane) every heading's
    cos(polar) uniform on [-1, 1], then every azimuth uniform on [0, 2 pi)."""
    from flocknav.state import unit_vectors

    n = params.agents
    r = scenario.start_region
    pos = np.column_stack([rng.uniform(r[a], r[3 + a], n) for a in range(3)])
    if scenario.start_heading is None:
        cos_polar = rng.uniform(-1.0, 1.0, n)
        headings = unit_vectors(cos_polar, rng.uniform(0.0, 2 * math.pi, n))
    else:
        h = float(scenario.start_heading)
        headings = np.tile([math.cos(h), math.sin(h), 0.0], (n, 1))
    pos[: params.informed] = scenario.informed_start
    return pos, headings


def _component(
    positions: np.ndarray,
    radius: float,
    box: float | None,
    roots: np.ndarray,
    live: np.ndarray | None = None,
) -> np.ndarray:
    """The drones connected to any of ``roots`` through links of length <= radius.

    Failed drones (not ``live``) are in no component and lead nobody.
    """
    from flocknav.neighbours import components, neighbours

    if live is None:
        label = components(*neighbours(positions, radius, box))
        return np.isin(label, label[roots])
    label = np.full(positions.shape[0], -1, np.int64)
    if live.any():
        label[live] = components(*neighbours(positions[live], radius, box))
    following: np.ndarray = np.isin(label, label[roots & live]) & live
    return following


def flight_run(scenario: Scenario, run: RunParams | None, record_every: int) -> RunParams:
    """The run control of a flight: ``run``, or the scenario's (:meth:`Scenario.run`).

    ``record_every`` is a shorthand for the scenario's run recorded that often;
    given with ``run`` as well, it is refused (it belongs in ``run``).
    """
    check_int("record_every", record_every, minimum=0)
    if run is None:
        return scenario.run(record_every)
    if not isinstance(run, RunParams):
        raise ValueError(f"run: got {run!r}, must be a RunParams")
    if record_every:
        raise ValueError(
            f"record_every: got {record_every} as well as run; give it in run "
            f"(RunParams.record_every) instead"
        )
    return run


def run_flight(
    params: FlockingParams,
    scenario: Scenario | None = None,
    *,
    seed: int = 0,
    trial: int = 0,
    record_every: int = 0,
    state: FlightState | None = None,
    run: RunParams | None = None,
) -> FlightResult:
    """Fly one trial of ``scenario`` (default: the paper's navigation lap).

    ``seed`` and ``trial`` pick the stream (see :func:`flocknav.trial_seed`);
    the start is drawn from it (:func:`initial_flock`) unless ``state`` is
    given (e.g. the ``final`` of an earlier flight, to fly on), and the noise
    always comes from it. ``run`` (default: :meth:`Scenario.run`) says how
    many steps at most, whether to stop once the headings are consistent,
    and what to record; ``record_every`` alone records the scenario's run.
    """
    scenario = navigation_scenario(params.dim) if scenario is None else scenario
    check_int("seed", seed, minimum=0)
    check_int("trial", trial, minimum=0)
    check_flight_dim(params, scenario)
    run = flight_run(scenario, run, record_every)
    check_flights_memory(params, scenario, 1, 1, run)
    rng = np.random.default_rng(trial_seed(seed, trial))
    if state is None:
        state = start_state(params, scenario, rng)
    else:
        check_flight_state(params, state)
    n = params.agents
    knows = np.arange(n) < params.informed
    flown = (fly3 if params.dim == 3 else fly)(params, scenario, state, rng, run)
    final, last, deg, phi, counts, waypoint, track, mean_distance, closest, totals, snaps = flown[
        :11
    ]
    extra: dict[str, Any] = flown[11]
    m = len(scenario.obstacles)
    end = last + 1
    fail_step = extra["fail_step"]
    live = None if final.failed is None else ~final.failed
    if params.dim == 3:
        following = extra["following"]
    elif live is None:  # (the plain flight's call, as benchmarks/bench_engine.py replaces it)
        following = _component(final.positions, params.radius, params.box, knows)
    else:
        following = _component(final.positions, params.radius, params.box, knows, live)
    dis = tuple(float(v) for v in mean_distance[max(0, end - scenario.t_dis) : end].mean(axis=0))
    if params.dim == 3:
        recording = recording3(snaps, run.record_every, last)
    else:
        recording = Recording.from_buffers(snaps, run.record_every, last, flags=True)
    steps = np.arange(end)
    alive = n - np.searchsorted(np.sort(fail_step[fail_step >= 0]), steps, side="right")
    swarm = extra["swarm"]
    sent, lost = (None if a is None else a[:end] for a in extra["radio"])
    series = FlightSeries(
        counts[:end], waypoint[:end], track[:end], mean_distance[:end],
        deg[:end] if run.record_series else None, phi[:end] if run.record_series else None,
        alive.astype(np.int64), *(None if a is None else a[:end] for a in swarm),
    )  # fmt: skip
    series = replace(series, delivered=sent, lost=lost)
    cohesion, connectivity = series.cohesion, series.connectivity
    return FlightResult(
        trial=trial,
        seed=seed,
        steps=int(last),
        followers=int((following & ~knows).sum()),
        following=following,
        dis=dis if m else (),
        closest_approach=tuple(float(c) for c in closest),
        obstacle_collisions=int(totals[2]),
        drone_collisions=int(totals[1]),
        min_distance=float(totals[0]),
        positions=final.positions,
        headings=final.headings,
        series=series,
        recording=recording,
        final=final,
        failed=int((fail_step >= 0).sum()),
        failed_collisions=int(extra["wrecks"]),
        cohesion=math.nan if cohesion is None else float(cohesion[-1]),
        connectivity=math.nan if connectivity is None else float(connectivity[-1]),
        cohesion_mean=_mean(cohesion),
        connectivity_min=math.nan if connectivity is None else float(np.min(connectivity)),
        fail_step=fail_step,
        messages_delivered=0 if sent is None else int(sent.sum()),
        messages_lost=0 if lost is None else int(lost.sum()),
        duration=int(last) * params.dt,
    )  # fmt: skip


def _mean(values: np.ndarray | None) -> float:
    """The mean of the finite values (NaN if there are none)."""
    if values is None or not np.isfinite(values).any():
        return math.nan
    return float(values[np.isfinite(values)].mean())


def start_state(
    params: FlockingParams, scenario: Scenario, rng: np.random.Generator
) -> FlightState:
    """The flight's state at step 0, drawn from ``rng`` (:func:`initial_flock`)."""
    pos, theta = initial_flock(params, scenario, rng)
    if not params.space.contains(pos):
        raise ValueError(
            f"start_region: drones must start inside the periodic box [0, {params.box:g}); "
            f"got start_region {scenario.start_region} and informed_start "
            f"{scenario.informed_start}"
        )
    zeros = np.zeros(params.agents, np.int64)
    return FlightState(pos, theta, zeros, zeros)


def check_flight_state(params: FlockingParams, state: FlightState) -> None:
    """Refuse a given state that does not fit ``params``."""
    check_given(FlightState, params, state)
    if state.dim != params.dim:
        raise ValueError(
            f"state: got a {state.dim}D state, must be {params.dim}D like params (dim {params.dim})"
        )


def check_flight_dim(params: FlockingParams, scenario: Scenario) -> None:
    """Refuse a scenario of the other dimension than ``params``."""
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario: got {scenario!r}, must be a Scenario")
    if scenario.dim != params.dim:
        raise ValueError(
            f"scenario: got a {scenario.dim}D scenario (informed_start {scenario.informed_start}),"
            f" must be {params.dim}D like params (dim {params.dim})"
        )


def _conditions(
    params: FlockingParams,
    scenario: Scenario,
    state: FlightState,
    k_cap: int,
    force: bool = False,
    rng: np.random.Generator | None = None,
) -> tuple[Any, ...] | None:
    """The engine's ``real`` record (docs/realworld.md), or None when every condition is off.

    None compiles the plain flight (bit for bit the flight of docs/model.md).
    ``force`` (for tests) gives the record anyway, with a fault schedule of
    no failure: every stage of the conditions then runs. ``rng`` (the
    flight's) gives the radio's key (:func:`radio_key`) when radio is on.
    """
    if not (
        force
        or params.limited
        or params.hazard > 0.0
        or scenario.failures
        or scenario.swarm_metrics
        or (state.failed is not None and state.failed.any())
        or params.radio
    ):
        return None
    from flocknav.kernels import engine

    n = params.agents
    cap = min(params.speed, params.v_max)
    if state.velocities is not None:
        vel = np.array(state.velocities, dtype=float)
    elif params.dim == 3:
        vel = cap * np.array(state.headings, dtype=float)
    else:
        vel = cap * np.column_stack([np.cos(state.headings), np.sin(state.headings)])
    faults = force or params.hazard > 0.0 or bool(scenario.failures) or state.failed is not None
    fail_at = np.full(n if faults else 0, engine.NEVER, np.int64)
    for drone, step in scenario.failures:
        fail_at[drone] = step
    if state.failed is not None:
        fail_at[state.failed] = 0
    series = k_cap if scenario.swarm_metrics else 0
    radio = k_cap if params.radio else 0
    settings = np.array(
        [
            1.0 if params.radio else 0.0,
            params.p_loss,
            float(params.delay),
            float(params.max_neighbours or 0),  # (0: all)
            params.sigma_pos,
            params.sigma_heading,
        ]
    )
    if params.radio and rng is None:
        raise ValueError("rng: got None, radio conditions need the flight's rng for their key")
    key = np.array([radio_key(rng) if params.radio and rng is not None else 0], np.uint64)
    dynamics: tuple[Any, ...] = (
        (params.a_max * params.dt, params.omega_max, np.ascontiguousarray(vel))  # (3D: (N, 3))
        if params.dim == 3
        else (params.a_max * params.dt, params.omega_max, np.ascontiguousarray(vel[:, 0]),
              np.ascontiguousarray(vel[:, 1]))
    )  # fmt: skip
    return (
        dynamics,
        (fail_at, params.hazard, np.zeros(1)),
        (np.full(series, math.nan), np.full(series, math.nan), np.full(series, math.inf)),
        (settings, key, np.zeros(radio, np.int64), np.zeros(radio, np.int64)),
    )  # fmt: skip


def radio_key(rng: np.random.Generator) -> int:
    """The key of a flight's radio hash (docs/realworld.md section 5), from its ``rng``.

    The first 64-bit word of ``rng``'s next spawned child (``Generator.spawn``):
    a function of the flight's seed that leaves ``rng``'s own stream (the start,
    the noise and the hazard draws) where it is.
    """
    return int(rng.spawn(1)[0].integers(0, 2**64, dtype=np.uint64))


def check_radio(params: FlockingParams, max_steps: int) -> None:
    """Refuse a message delay longer than the flight (``max_steps``)."""
    if params.delay > max_steps:
        raise ValueError(f"delay: got {params.delay}, must be <= max_steps ({max_steps})")


def _measures(params: FlockingParams, scenario: Scenario, run: RunParams) -> tuple[Any, ...]:
    """The engine's ``measures`` buffers of a flight (2D or 3D): ``deg, phi, counts,
    waypoint, track, mean_distance, closest, totals``, one row a step 0 .. max_steps."""
    m = len(scenario.obstacles)
    k_cap = run.max_steps + 1
    series = k_cap if run.record_series else 0
    return (np.zeros(series), np.zeros(series), np.zeros((k_cap, params.hops + 1), np.int64),
            np.zeros(k_cap, np.int64), np.zeros(k_cap), np.zeros((k_cap, m)), np.zeros(m),
            np.zeros(3))  # fmt: skip


def fly(
    params: FlockingParams,
    scenario: Scenario,
    state: FlightState,
    rng: np.random.Generator,
    run: RunParams,
) -> tuple[Any, ...]:
    """Run a flight on the engine from ``state`` until ``run`` or the path stops it.

    Returns ``(final, last, deg, phi, counts, waypoint, track, mean_distance,
    closest, totals, snapshots, extra)``: the final :class:`FlightState`, the
    last step, the engine's measurement arrays (see ``kernels.engine.run``),
    and the real-world conditions' results (docs/realworld.md): ``extra``
    holds ``fail_step`` (int64 (N,), -1: never), ``wrecks`` (pair-steps near
    a failed drone) and ``swarm`` (cohesion, connectivity and separation
    per step, or Nones).
    """
    from flocknav.kernels import engine

    check_faults(params, scenario)
    n = params.agents
    x = state.positions[:, 0].copy()
    y = state.positions[:, 1].copy()
    theta = state.headings.copy()
    target = state.target.copy()
    arrivals = state.arrivals.copy()
    knows = np.arange(n) < params.informed
    box = params.space.kernel
    path = scenario.path
    if isinstance(path, Waypoints):
        wp, closed, heading = path.array, path.closed, math.nan
        if box > 0.0 and ((wp < 0.0) | (wp >= box)).any():
            raise ValueError(
                f"path: got waypoints {path.points}, which must lie in [0, {box:g}) in the "
                f"periodic box of side {box:g}"
            )
        if (target >= len(wp)).any():
            raise ValueError(f"state: target must be < {len(wp)}, the path's waypoints")
    else:
        wp, closed, heading = np.zeros((0, 2)), False, path.heading
    k_cap = run.max_steps + 1
    deg, phi, counts, waypoint, track, mean_distance, closest, totals = _measures(
        params, scenario, run
    )
    snaps = Recording.buffers(run.max_steps, run.record_every, n)
    coefficients = np.array(
        [params.c_align, params.alignment_radius, params.c_rep, params.r_rep, params.c_att,
         params.r_att, params.v_max]
    )  # fmt: skip
    weights = np.array(layer_weights(*params.weights))
    demanded = np.full(n, 0.0 if math.isnan(heading) else heading)
    check_radio(params, run.max_steps)
    real = _conditions(params, scenario, state, k_cap, rng=rng)
    last, _ = engine.run(
        (x, y, theta, knows, demanded, target, arrivals),
        (engine.FLOCKING, engine.SYNCHRONOUS, box, params.radius, params.speed, params.noise,
         weights, coefficients, params.regulation, engine.ANGULAR, False),
        (wp, closed, heading, scenario.laps),
        encode(tuple(o for o in scenario.obstacles if isinstance(o, HalfPlane | Disc | Segment))),
        run.control(heading, scenario.safety),
        rng,
        (deg, phi, counts, waypoint, track, mean_distance, closest, totals),
        tuple(snaps),
        real,
    )  # fmt: skip
    extra: dict[str, Any] = {"fail_step": np.full(n, -1, np.int64), "wrecks": 0.0,
                             "swarm": (None, None, None), "radio": (None, None)}  # fmt: skip
    velocities, failed = _condition_results(params, scenario, real, int(last), extra)
    final = FlightState(np.column_stack([x, y]), theta, target, arrivals, velocities, failed)
    return (final, int(last), deg, phi, counts, waypoint, track, mean_distance, closest, totals,
            snaps, extra)  # fmt: skip


def _condition_results(
    params: FlockingParams,
    scenario: Scenario,
    real: tuple[Any, ...] | None,
    last: int,
    extra: dict[str, Any],
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The conditions' results of a flight (2D or 3D) into ``extra``; returns the final
    state's ``(velocities, failed)`` (None where the flight has none)."""
    if real is None:
        return None, None
    dynamics, (fail_at, _, wrecks), swarm, (_, _, sent, lost) = real
    velocities = failed = None
    if params.radio:
        extra["radio"] = (sent, lost)
    if fail_at.shape[0]:
        failed = fail_at <= last
        extra["fail_step"] = np.where(failed, fail_at, -1)
    if params.limited:
        velocities = np.array(dynamics[2]) if params.dim == 3 else np.column_stack(dynamics[2:])
        if failed is not None:
            velocities[failed] = 0.0
    extra["wrecks"] = float(wrecks[0])
    if scenario.swarm_metrics:
        extra["swarm"] = swarm
    return velocities, failed


def fly3(
    params: FlockingParams,
    scenario: Scenario,
    state: FlightState,
    rng: np.random.Generator,
    run: RunParams,
) -> tuple[Any, ...]:
    """:func:`fly` in 3D (``kernels.space3d.run3``, its ``FLOCKING`` configuration; docs/3d.md).

    The same tuple as :func:`fly`'s, the real-world conditions' results
    included (docs/realworld.md, "In 3D"); ``extra`` holds ``following`` (bool
    (N,), the informed drones' connected component at the end, failed drones
    left out) too.
    """
    from flocknav.kernels import space3d

    check_faults(params, scenario)
    n = params.agents
    pos = np.array(state.positions, dtype=float)
    e = np.array(state.headings, dtype=float)
    target = state.target.copy()
    arrivals = state.arrivals.copy()
    knows = np.arange(n) < params.informed
    box = params.space.kernel
    path = scenario.path
    demanded = np.zeros((n, 3))
    if isinstance(path, Waypoints):
        wp, closed, heading = path.array, path.closed, np.full(3, math.nan)
        if box > 0.0 and ((wp < 0.0) | (wp >= box)).any():
            raise ValueError(
                f"path: got waypoints {path.points}, which must lie in [0, {box:g}) in the "
                f"periodic cube of side {box:g}"
            )
        if (target >= len(wp)).any():
            raise ValueError(f"state: target must be < {len(wp)}, the path's waypoints")
        reference = np.full(3, math.nan)
    else:
        wp, closed, heading = np.zeros((0, 3)), False, np.array(path.vector)
        demanded[:] = heading
        reference = heading.copy()
    deg, phi, counts, waypoint, track, mean_distance, closest, totals = _measures(
        params, scenario, run
    )
    following = np.zeros(n, np.bool_)
    coefficients = np.array(
        [params.c_align, params.alignment_radius, params.c_rep, params.r_rep, params.c_att,
         params.r_att, params.v_max]
    )  # fmt: skip
    weights = np.array(layer_weights(*params.weights))
    threshold = math.nan if run.threshold is None else run.threshold
    obstacles = tuple(o for o in scenario.obstacles if isinstance(o, HalfSpace | Sphere | Cylinder))
    snaps = snapshot_buffers3(run.max_steps, run.record_every, n)
    check_radio(params, run.max_steps)
    real = _conditions(params, scenario, state, run.max_steps + 1, rng=rng)
    last, _ = space3d.run3(
        (pos, e, knows, demanded, target, arrivals),
        (space3d.FLOCKING, box, params.radius, params.speed, params.noise, weights,
         coefficients, params.regulation, space3d.ANGULAR, False),
        (wp, closed, heading, scenario.laps),
        encode3(obstacles),
        (run.max_steps, run.record_every, threshold, run.patience, reference, scenario.safety),
        rng,
        (deg, phi, counts, waypoint, track, mean_distance, closest, totals, following),
        snaps,
        real,
    )  # fmt: skip
    extra: dict[str, Any] = {"fail_step": np.full(n, -1, np.int64), "wrecks": 0.0,
                             "swarm": (None, None, None), "radio": (None, None),
                             "following": following}  # fmt: skip
    velocities, failed = _condition_results(params, scenario, real, int(last), extra)
    final = FlightState(pos, e, target, arrivals, velocities, failed)
    return (final, int(last), deg, phi, counts, waypoint, track, mean_distance, closest, totals,
            snaps, extra)  # fmt: skip


def snapshot_buffers3(max_steps: int, every: int, n: int) -> tuple[np.ndarray, ...]:
    """Zeroed snapshot buffers of a 3D flight (``kernels.space3d.run3``), none when 0.

    ``(pos, e, layer, flag)``: float64 (S, N, 3) twice, int8 (S, N) twice, with
    S = max_steps // every + 1.
    """
    s = max_steps // every + 1 if every else 0
    return (np.zeros((s, n, 3)), np.zeros((s, n, 3)), np.zeros((s, n), np.int8),
            np.zeros((s, n), np.int8))  # fmt: skip


def recording3(snaps: tuple[np.ndarray, ...], every: int, last: int) -> Recording | None:
    """The snapshots ``run3`` wrote into :func:`snapshot_buffers3` up to step ``last``."""
    if not every:
        return None
    taken = last // every + 1
    pos, e, layer, flag = (b[:taken].copy() for b in snaps)
    return Recording(np.arange(taken) * every, pos, e, layer, flag)


@dataclass(frozen=True, eq=False)
class Flights:
    """Many flights of one set-up, in trial order."""

    params: FlockingParams
    scenario: Scenario
    seed: int
    results: tuple[FlightResult, ...]
    seconds: float

    def summary(self) -> dict[str, Any]:
        """Followers (mean, min, max) and, with obstacles, Dis and the closest approach."""
        followers = np.array([r.followers for r in self.results])
        out: dict[str, Any] = {
            "trials": len(self.results),
            "agents": self.params.agents,
            "regulation": self.params.regulation,
            "followers_mean": float(followers.mean()),
            "followers_min": int(followers.min()),
            "followers_max": int(followers.max()),
            "min_distance": min(r.min_distance for r in self.results),
            "drone_collisions": sum(r.drone_collisions for r in self.results),
            "failed": sum(r.failed for r in self.results),
            "failed_collisions": sum(r.failed_collisions for r in self.results),
            "messages_delivered": sum(r.messages_delivered for r in self.results),
            "messages_lost": sum(r.messages_lost for r in self.results),
            "cohesion_mean": _mean(np.array([r.cohesion for r in self.results])),
            "connectivity_mean": _mean(np.array([r.connectivity for r in self.results])),
        }  # fmt: skip
        if self.scenario.obstacles:
            out["dis_mean"] = float(np.mean([r.dis[0] for r in self.results]))
            out["closest_approach_min"] = min(r.closest_approach[0] for r in self.results)
            out["crossed"] = sum(r.crossed for r in self.results)
            out["collisions"] = sum(r.obstacle_collisions for r in self.results)
        out["seconds"] = self.seconds
        return out

    def to_frame(self) -> pd.DataFrame:
        """One row per flight: stream, outcome and every model parameter."""
        import pandas as pd

        rows = pd.DataFrame(
            [{"trial": r.trial, "seed": self.seed, **r.outcome()} for r in self.results]
        )
        for k in range(len(self.scenario.obstacles)):
            rows[f"dis_{k}"] = [r.dis[k] for r in self.results]
            rows[f"closest_approach_{k}"] = [r.closest_approach[k] for r in self.results]
        for name, value in columns(self.params).items():
            rows[name] = value
        return rows


def check_flights_memory(
    params: FlockingParams,
    scenario: Scenario,
    trials: int,
    workers: int | None,
    run: RunParams,
) -> None:
    """Refuse, in one line, a batch of flights that cannot fit in the memory available."""
    import os

    from flocknav.resources import FLIGHT_BYTES_PER_DRONE, check_memory, grid_cells, run_bytes

    n = params.agents
    steps = run.max_steps
    record_every = run.record_every
    frames = steps // record_every + 1 if record_every else 0
    # A step's measures: the layer counts (H + 1), waypoint, cross-track, the
    # distance to each obstacle, Deg and phi, the radio's two counts and the
    # swarm metrics' three values.
    per_step = (
        8.0 * (params.hops + 1) + 16.0 + 8.0 * len(scenario.obstacles)
        + (16.0 if run.record_series else 0.0) + (16.0 if params.radio else 0.0)
        + (24.0 if scenario.swarm_metrics else 0.0)
    )  # fmt: skip
    series = (steps + 1) * per_step
    # The radio's ring of the last delay + 1 steps' broadcasts: per drone and
    # slot the sent position and heading (3 + 3 floats in 3D), a flag and the
    # relay rounds' H hops.
    ring = (params.delay + 1) * (49.0 + 8.0 * params.hops) if params.radio else 0.0
    reach = max(params.radius, params.alignment_radius, params.r_att, scenario.safety)
    needed = run_bytes(
        n, trials, (os.cpu_count() or 1) if workers is None else workers,
        kept_per_trial=40.0 * n + series, working_per_drone=FLIGHT_BYTES_PER_DRONE + ring,
        cells=grid_cells(n, params.space.kernel, reach, params.dim), frames=frames,
        dim=params.dim,
    )  # fmt: skip
    what = f"{trials} flight{'s' if trials > 1 else ''} of {n} drones over {steps} steps"
    if frames:
        what += f" recorded every {record_every}"
    if params.radio and params.delay:
        what += f" with messages delayed {params.delay} steps"
    check_memory(what, needed)


def run_flights(
    params: FlockingParams,
    scenario: Scenario | None = None,
    *,
    trials: int = 10,
    seed: int = 0,
    workers: int | None = None,
    record_every: int = 0,
    progress: Callable[[int], None] | None = None,
    run: RunParams | None = None,
    done: Callable[[FlightResult], None] | None = None,
) -> Flights:
    """``trials`` independent flights on ``workers`` threads; identical whatever ``workers``.

    ``run`` is each flight's run control (default: the scenario's);
    ``record_every > 0`` alone keeps snapshots (see :func:`run_flight`).
    ``done(result)``, if given, receives each flight as soon as it has
    finished (from the thread that flew it), so that a caller can keep the
    finished ones if the batch is stopped: flights start in trial order, and
    those under way when it stops still finish.
    """
    check_int("seed", seed, minimum=0)
    scenario = navigation_scenario(params.dim) if scenario is None else scenario
    check_flight_dim(params, scenario)
    control = flight_run(scenario, run, record_every)
    check_int("trials", trials, minimum=1)
    check_flights_memory(params, scenario, trials, workers, control)
    begin = time.perf_counter()

    def one(i: int) -> FlightResult:
        result = run_flight(params, scenario, seed=seed, trial=i, run=control)
        if done is not None:
            done(result)
        return result

    results = map_trials(one, trials, workers, progress)
    return Flights(params, scenario, seed, tuple(results), time.perf_counter() - begin)
