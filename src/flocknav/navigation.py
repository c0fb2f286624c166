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
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from flocknav.params import (
    BOUNDARIES,
    RunParams,
    check_choice,
    check_hops,
    check_int,
    check_length,
    check_real,
    check_spread,
    check_weights,
    columns,
    layer_weights,
)
from flocknav.scenarios.obstacles import Disc, HalfPlane, Obstacle, Segment, encode, wall
from flocknav.scenarios.paths import ConstantHeading, Path, Waypoints, rectangle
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

    def __post_init__(self) -> None:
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


@dataclass(frozen=True)
class Scenario:
    """What the flock flies: path, obstacles, start and length (docs/model.md section 8.3).

    Attributes:
        path: what the informed drones follow.
        obstacles: any number of obstacles.
        informed_start: where the informed drones start.
        start_region: ``(x0, y0, x1, y1)``: the others start uniform in it.
        start_heading: every drone's initial heading, or None for uniform on
            [0, 2 pi).
        max_steps: at most this many steps.
        laps: stop after this many laps of a closed path (at the end of an
            open one when > 0); 0 flies ``max_steps`` steps.
        safety: two drones closer than this count as a collision.
        t_dis: Dis (eq. 24) averages the last ``t_dis`` steps.
    """

    path: Path = field(default_factory=rectangle)
    obstacles: tuple[Obstacle, ...] = ()
    informed_start: tuple[float, float] = (0.9585, 0.9585)
    start_region: tuple[float, float, float, float] = (0.0, 0.0, 1.917, 1.917)
    start_heading: float | None = None
    max_steps: int = 5000
    laps: int = 1
    safety: float = 0.1
    t_dis: int = 20

    def __post_init__(self) -> None:
        if not isinstance(self.path, ConstantHeading | Waypoints):
            raise ValueError(f"path: got {self.path!r}, must be ConstantHeading or Waypoints")
        obstacles = tuple(self.obstacles)
        for o in obstacles:
            if not isinstance(o, HalfPlane | Disc | Segment):
                raise ValueError(f"obstacles: got {o!r}, must be HalfPlane, Disc or Segment")
        object.__setattr__(self, "obstacles", obstacles)
        sx, sy = (float(c) for c in self.informed_start)
        for name, c in (("informed_start", sx), ("informed_start", sy)):
            check_real(name, c)
        object.__setattr__(self, "informed_start", (sx, sy))
        region = tuple(float(c) for c in self.start_region)
        if len(region) != 4 or not all(math.isfinite(c) for c in region):
            raise ValueError(f"start_region: got {self.start_region}, must be 4 finite numbers")
        if not (region[2] > region[0] and region[3] > region[1]):
            raise ValueError(
                f"start_region: got {region}, must be (x0, y0, x1, y1), x1 > x0, y1 > y0"
            )
        object.__setattr__(self, "start_region", region)
        if self.start_heading is not None:
            check_real("start_heading", self.start_heading)
        check_int("max_steps", self.max_steps, minimum=0)
        check_int("laps", self.laps, minimum=0)
        check_length("safety", self.safety, zero=True)
        check_int("t_dis", self.t_dis, minimum=1)
        for k, o in enumerate(obstacles):
            if _region_overlaps(region, o):
                raise ValueError(
                    f"start_region: {region} overlaps obstacles[{k}] ({type(o).__name__}); "
                    "drones must start in free space"
                )
            if float(o.distance(np.array([self.informed_start]))[0]) < 0:
                raise ValueError(f"informed_start: {self.informed_start} is inside obstacles[{k}]")

    def run(self, record_every: int = 0) -> RunParams:
        """The scenario's own run control: ``max_steps`` steps, no consistency stop.

        (The flight also stops at the end of its path: ``laps``.)
        """
        return RunParams(threshold=None, max_steps=self.max_steps, record_every=record_every)


def _region_overlaps(region: tuple[float, ...], o: Obstacle) -> bool:
    x0, y0, x1, y1 = region
    corners = np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
    if isinstance(o, HalfPlane):
        return bool((o.distance(corners) < 0).any())
    if isinstance(o, Disc):
        cx = min(max(o.center[0], x0), x1)
        cy = min(max(o.center[1], y0), y1)
        return math.hypot(cx - o.center[0], cy - o.center[1]) < o.radius
    # A segment overlaps the rectangle when an end is inside or it crosses an edge.
    ends = np.array([o.a, o.b])
    inside = (ends[:, 0] > x0) & (ends[:, 0] < x1) & (ends[:, 1] > y0) & (ends[:, 1] < y1)
    if inside.any():
        return True
    from flocknav.kernels.obstacles import crosses

    g = np.array(o.geometry())
    edges = [*zip(corners, np.roll(corners, -1, axis=0), strict=True)]
    return any(crosses(2, g, p[0], p[1], q[0], q[1]) for p, q in edges)


def navigation_scenario() -> Scenario:
    """Figure 9: one lap of the 20 x 10 rectangle, uniform start headings."""
    return Scenario()


def avoidance_scenario() -> Scenario:
    """Figure 10: the wall x = 13, informed drone flying east, 300 steps."""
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
            for them (``record_series``); else None.
    """

    layer_counts: np.ndarray
    waypoint: np.ndarray
    cross_track: np.ndarray
    obstacle_distance: np.ndarray
    consistency: np.ndarray | None = None
    polarisation: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class FlightState:
    """A flight at one step: all that the next step needs.

    Attributes:
        positions: float64 (N, 2); headings: float64 (N,), the direction of
            each drone's velocity.
        target, arrivals: int64 (N,), each informed drone's current waypoint
            and how many waypoints it has reached (zeros at the start).
    """

    positions: np.ndarray
    headings: np.ndarray
    target: np.ndarray
    arrivals: np.ndarray

    def __post_init__(self) -> None:
        n = self.headings.shape[0]
        for name, want in (("positions", (n, 2)), ("target", (n,)), ("arrivals", (n,))):
            got = np.shape(getattr(self, name))
            if got != want:
                raise ValueError(f"{name}: got shape {got}, must be {want} for {n} drones")
        for name in ("positions", "headings"):
            values = np.asarray(getattr(self, name), dtype=float)
            if not np.isfinite(values).all():
                raise ValueError(f"{name}: got a NaN or infinite value, must be finite")
            object.__setattr__(self, name, values.copy())
        for name in ("target", "arrivals"):
            values = np.asarray(getattr(self, name))
            if values.dtype.kind not in "iu" or (values < 0).any():
                raise ValueError(f"{name}: got {values!r}, must be integers >= 0")
            object.__setattr__(self, name, values.astype(np.int64))
        for name in ("positions", "headings", "target", "arrivals"):
            getattr(self, name).setflags(write=False)

    @property
    def agents(self) -> int:
        return int(self.headings.shape[0])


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
        drone_collisions: pair-steps with two drones closer than ``safety``.
        min_distance: the smallest distance between two drones over the run
            (pairs within max(r, r_align, r_att, safety); inf if none came closer).
        positions, headings: the final state, (N, 2) and (N,).
        series: per-step measurements; recording: snapshots when asked for.
        final: the final state with the path bookkeeping, to fly on from.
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

    # The fields that make a flight's row in every table; their types give the
    # columns' types (per-obstacle results are added as dis_k, closest_approach_k).
    OUTCOME: ClassVar[tuple[str, ...]] = (
        "steps", "followers", "min_distance", "drone_collisions", "obstacle_collisions",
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
    x0, y0, x1, y1 = scenario.start_region
    pos = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)])
    if scenario.start_heading is None:
        theta = wrap_angle(rng.uniform(0.0, 2 * math.pi, n))
    else:
        theta = np.full(n, float(wrap_angle(np.array(scenario.start_heading))))
    pos[: params.informed] = scenario.informed_start
    return pos, theta


def _component(
    positions: np.ndarray, radius: float, box: float | None, roots: np.ndarray
) -> np.ndarray:
    """The drones connected to any of ``roots`` through links of length <= radius."""
    from flocknav.neighbours import components, neighbours

    label = components(*neighbours(positions, radius, box))
    return np.isin(label, label[roots])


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
    scenario = navigation_scenario() if scenario is None else scenario
    check_int("seed", seed, minimum=0)
    check_int("trial", trial, minimum=0)
    run = flight_run(scenario, run, record_every)
    check_flights_memory(params, scenario, 1, 1, run)
    rng = np.random.default_rng(trial_seed(seed, trial))
    if state is None:
        state = start_state(params, scenario, rng)
    else:
        check_flight_state(params, state)
    n = params.agents
    knows = np.arange(n) < params.informed
    flown = fly(params, scenario, state, rng, run)
    final, last, deg, phi, counts, waypoint, track, mean_distance, closest, totals, snaps = flown
    m = len(scenario.obstacles)
    end = last + 1
    following = _component(final.positions, params.radius, params.box, knows)
    dis = tuple(float(v) for v in mean_distance[max(0, end - scenario.t_dis) : end].mean(axis=0))
    recording = Recording.from_buffers(snaps, run.record_every, last, flags=True)
    series = FlightSeries(
        counts[:end], waypoint[:end], track[:end], mean_distance[:end],
        deg[:end] if run.record_series else None, phi[:end] if run.record_series else None,
    )  # fmt: skip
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
    )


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


def fly(
    params: FlockingParams,
    scenario: Scenario,
    state: FlightState,
    rng: np.random.Generator,
    run: RunParams,
) -> tuple[Any, ...]:
    """Run a flight on the engine from ``state`` until ``run`` or the path stops it.

    Returns ``(final, last, deg, phi, counts, waypoint, track, mean_distance,
    closest, totals, snapshots)``: the final :class:`FlightState`, the last
    step, and the engine's measurement arrays (see ``kernels.engine.run``).
    """
    from flocknav.kernels import engine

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
    m = len(scenario.obstacles)
    k_cap = run.max_steps + 1
    series = k_cap if run.record_series else 0
    deg = np.zeros(series)
    phi = np.zeros(series)
    counts = np.zeros((k_cap, params.hops + 1), np.int64)
    waypoint = np.zeros(k_cap, np.int64)
    track = np.zeros(k_cap)
    mean_distance = np.zeros((k_cap, m))
    closest = np.zeros(m)
    totals = np.zeros(3)
    snaps = Recording.buffers(run.max_steps, run.record_every, n)
    coefficients = np.array(
        [params.c_align, params.alignment_radius, params.c_rep, params.r_rep, params.c_att,
         params.r_att, params.v_max]
    )  # fmt: skip
    weights = np.array(layer_weights(*params.weights))
    demanded = np.full(n, 0.0 if math.isnan(heading) else heading)
    last, _ = engine.run(
        (x, y, theta, knows, demanded, target, arrivals),
        (engine.FLOCKING, engine.SYNCHRONOUS, box, params.radius, params.speed, params.noise,
         weights, coefficients, params.regulation, engine.ANGULAR, False),
        (wp, closed, heading, scenario.laps),
        encode(scenario.obstacles),
        run.control(heading, scenario.safety),
        rng,
        (deg, phi, counts, waypoint, track, mean_distance, closest, totals),
        tuple(snaps),
    )  # fmt: skip
    final = FlightState(np.column_stack([x, y]), theta, target, arrivals)
    return (final, int(last), deg, phi, counts, waypoint, track, mean_distance, closest, totals,
            snaps)  # fmt: skip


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
        }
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
    per_step = 40.0 + 8.0 * len(scenario.obstacles) + (16.0 if run.record_series else 0.0)
    series = (steps + 1) * per_step
    reach = max(params.radius, params.alignment_radius, params.r_att, scenario.safety)
    needed = run_bytes(
        n, trials, (os.cpu_count() or 1) if workers is None else workers,
        kept_per_trial=40.0 * n + series, working_per_drone=FLIGHT_BYTES_PER_DRONE,
        cells=grid_cells(n, params.space.kernel, reach), frames=frames,
    )  # fmt: skip
    what = f"{trials} flight{'s' if trials > 1 else ''} of {n} drones over {steps} steps"
    if frames:
        what += f" recorded every {record_every}"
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
) -> Flights:
    """``trials`` independent flights on ``workers`` threads; identical whatever ``workers``.

    ``run`` is each flight's run control (default: the scenario's);
    ``record_every > 0`` alone keeps snapshots (see :func:`run_flight`).
    """
    check_int("seed", seed, minimum=0)
    scenario = navigation_scenario() if scenario is None else scenario
    control = flight_run(scenario, run, record_every)
    check_int("trials", trials, minimum=1)
    check_flights_memory(params, scenario, trials, workers, control)
    begin = time.perf_counter()
    results = map_trials(
        lambda i: run_flight(params, scenario, seed=seed, trial=i, run=control),
        trials,
        workers,
        progress,
    )
    return Flights(params, scenario, seed, tuple(results), time.perf_counter() - begin)
