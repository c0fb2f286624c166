"""Outputs of 3D flights: snapshots, netCDF recordings, figures, animations and pages.

A 3D flight records what a 2D flight does (positions, headings, layers, the scenario
flags s_i, the followers) with 3-vectors, in the layout of a 3D alignment recording, its
3D scenario (path and obstacles) in the file's config; it reads back exactly, draws (the
obstacles and the path in every view), animates and views, and a damaged file is refused
in one line (docs/3d.md, "3D flight outputs").
"""

from __future__ import annotations

import base64
import io
import json
import math
import os
import re
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest
import xarray as xr
from hypothesis import example, given, settings
from hypothesis import strategies as st
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
from typer.testing import CliRunner

from flocknav import plots
from flocknav.animation import animate
from flocknav.cli import app
from flocknav.navigation import (
    Flights,
    FlockingParams,
    Scenario,
    avoidance_scenario,
    run_flight,
    run_flights,
)
from flocknav.params import RunParams
from flocknav.scenarios import Cylinder, Sphere, ground, helix
from flocknav.scenarios.serialise import scenario_from_dict, scenario_to_dict
from flocknav.trajectory import VARIABLES, VARIABLES_3D, Trajectory, consistency_series
from flocknav.viewer import write_view

runner = CliRunner()
PARAMS = FlockingParams(dim=3)
CHROMIUM = Path(os.environ.get("FLOCKNAV_CHROMIUM", "/usr/bin/chromium"))
# A building, a ball and the ground beside the wall's flight (docs/3d.md), 120 steps.
CITY = replace(
    avoidance_scenario(dim=3),
    obstacles=(Cylinder((8.0, 1.0), 1.5), Sphere((11.0, 0.0, 5.0), 1.0), ground()),
    max_steps=120,
)
_HELIX = helix(center=(2.0, 0.0), radius=2.0, altitude=1.0, turns=1.0)
SPIRAL = Scenario(
    path=_HELIX,
    informed_start=_HELIX.points[0],
    max_steps=150,
    start_region=(*(c - 0.8 for c in _HELIX.points[0]), *(c + 0.8 for c in _HELIX.points[0])),
)


@pytest.fixture(scope="module")
def city() -> Trajectory:
    """Two flights past a cylinder, a sphere and the ground, recorded every 3 steps."""
    flights = run_flights(PARAMS, CITY, trials=2, seed=4, workers=1, record_every=3)
    return Trajectory.from_flights(flights, "avoid")


@pytest.fixture(scope="module")
def city_nc(city, tmp_path_factory) -> Path:
    return city.write(tmp_path_factory.mktemp("rec3f") / "city.nc")


def load(path: Path) -> xr.Dataset:
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        return ds.load()


def save(ds: xr.Dataset, path: Path) -> Path:
    for var in ds.variables.values():
        var.encoding = {}
    ds.to_netcdf(path, engine="h5netcdf")
    return path


def without_scene(traj: Trajectory, obstacles: bool = True, path: bool = False) -> Trajectory:
    """The same recording with its obstacles (and path) left out of its config."""
    config = json.loads(json.dumps(traj.config))
    if obstacles:
        config["scenario"]["obstacles"] = []
    if path:
        config["scenario"]["path"] = {"type": "constant", "heading": 0.0, "elevation": 0.0}
    return replace(traj, config=config)


# ---- snapshots (the kernel's) -------------------------------------------------------------


def oracle_layers(pos: np.ndarray, alpha: np.ndarray, radius: float, hops: int) -> np.ndarray:
    """1 + hops to the nearest alpha drone over links 0 < d <= r (capped at H + 1): plain BFS."""
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
    link = (d > 0.0) & (d <= radius)
    layer = np.where(alpha, 1, hops + 1)
    front = alpha.copy()
    for code in range(2, hops + 1):
        front = link[front].any(axis=0) & (layer == hops + 1)
        layer[front] = code
    return layer


def test_snapshots_are_the_kernels_state_and_change_nothing():
    """Recorded step k is the state after k steps (a flight of k steps, bit for bit); the
    last one is the final state; recording leaves every result bit-identical."""
    plain = run_flight(PARAMS, CITY, seed=2)
    rec = run_flight(PARAMS, CITY, seed=2, record_every=1)
    assert plain.recording is None and rec.steps == plain.steps == CITY.max_steps
    for name in ("positions", "headings", "following", "fail_step"):
        assert np.array_equal(getattr(rec, name), getattr(plain, name)), name
    assert rec.dis == plain.dis and rec.closest_approach == plain.closest_approach
    assert rec.min_distance == plain.min_distance and rec.followers == plain.followers
    for name in ("layer_counts", "waypoint", "cross_track", "obstacle_distance"):
        assert np.array_equal(getattr(rec.series, name), getattr(plain.series, name)), name
    r = rec.recording
    assert r.positions.shape == r.headings.shape == (CITY.max_steps + 1, PARAMS.agents, 3)
    assert np.array_equal(r.steps, np.arange(CITY.max_steps + 1))
    assert np.array_equal(r.positions[-1], rec.positions)
    assert np.array_equal(r.headings[-1], rec.headings)
    np.testing.assert_allclose(np.linalg.norm(r.headings, axis=-1), 1.0, atol=1e-12)
    table = r.to_frame()
    assert table.columns.tolist() == ["step", "drone", "x", "y", "z", "ex", "ey", "ez", "layer",
                                      "flag"]  # fmt: skip
    assert np.array_equal(table["ez"].to_numpy(), r.headings[..., 2].ravel())
    for k in (0, 1, 17, 64):
        short = run_flight(PARAMS, replace(CITY, max_steps=k), seed=2)
        assert np.array_equal(r.positions[k], short.positions), k
        assert np.array_equal(r.headings[k], short.headings), k
    # The layer counts of each recorded step are the flight's series.
    counts = np.stack([np.bincount(r.layers[k], minlength=4)[1:] for k in range(len(r.steps))])
    assert np.array_equal(counts, rec.series.layer_counts)
    # Every 7th step is the 7th snapshot of the recording at every step.
    seventh = run_flight(PARAMS, CITY, seed=2, record_every=7).recording
    assert np.array_equal(seventh.steps, np.arange(0, CITY.max_steps + 1, 7))
    for name in ("positions", "headings", "layers", "flags"):
        assert np.array_equal(getattr(seventh, name), getattr(r, name)[::7]), name


def test_recorded_flags_and_layers_are_those_of_the_recorded_positions():
    """s_i = knows the path + 2 detects an obstacle (signed distance <= detection); alpha =
    knows, or detects with regulation on; layers = 1 + hops to alpha (eq. 13-14)."""
    for regulation in (True, False):
        params = replace(PARAMS, regulation=regulation)
        r = run_flight(params, CITY, seed=5, record_every=1).recording
        knows = np.arange(params.agents) < params.informed
        detected_any = False
        for k in range(len(r.steps)):
            pos = r.positions[k]
            near = np.any([o.distance(pos) <= o.detection for o in CITY.obstacles], axis=0)
            detected_any |= bool(near.any())
            assert np.array_equal(r.flags[k], knows + 2 * near), k
            alpha = knows | (near & regulation)
            want = oracle_layers(pos, alpha, params.radius, params.hops)
            assert np.array_equal(r.layers[k], want), k
        assert detected_any  # the flight does meet its obstacles


def test_deg_of_a_3d_flight_recording_is_the_flights():
    """consistency_series of the file: the loop's Deg against the constant heading (avoid)
    or the flock's mean heading (waypoints), alpha (layer 1) drones left out."""
    for scenario, kind in ((CITY, "avoid"), (replace(SPIRAL, max_steps=60), "navigate")):
        run = RunParams(threshold=None, max_steps=scenario.max_steps, record_series=True,
                        record_every=1)  # fmt: skip
        flights = run_flights(PARAMS, scenario, trials=1, seed=1, workers=1, run=run)
        traj = Trajectory.from_flights(flights, kind)
        deg = flights.results[0].series.consistency
        np.testing.assert_allclose(consistency_series(traj), deg, rtol=0, atol=1e-12)
    assert traj.reference_vector() is None  # waypoints: the mean heading
    avoid = Trajectory.from_flights(run_flights(PARAMS, CITY, trials=1, record_every=50), "avoid")
    np.testing.assert_array_equal(avoid.reference_vector(), [1.0, 0.0, 0.0])


# ---- netCDF -------------------------------------------------------------------------------


def test_a_3d_flight_file_reads_back_exactly(city, city_nc):
    back = Trajectory.read(city_nc)
    assert back.dim == 3 and back.kind == "avoid" and back.x.shape[:1] == (2,)
    for name in (*VARIABLES, *VARIABLES_3D, "steps", "trials", "last_step", "following"):
        assert np.array_equal(getattr(back, name), getattr(city, name), equal_nan=True), name
    assert back.config == city.config
    assert scenario_from_dict(back.config["scenario"]) == CITY  # figures redraw from the file
    assert back.flags.max() == 3 and set(np.unique(back.flags)) <= {0, 1, 2, 3}
    ds = load(city_nc)
    assert set(ds.data_vars) == {*VARIABLES, *VARIABLES_3D, "last_step", "following"}
    assert ds.attrs["dim"] == 3 and ds.attrs["kind"] == "avoid"
    scenario = json.loads(ds.attrs["config"])["scenario"]
    assert [o["type"] for o in scenario["obstacles"]] == ["cylinder", "sphere", "half_space"]


def test_the_file_holds_each_trials_snapshots_and_padding(tmp_path):
    """Flights of different length: the shorter one's snapshots, then NaN and layer 0."""
    results = (run_flight(PARAMS, replace(CITY, max_steps=41), trial=0, record_every=4),
               run_flight(PARAMS, CITY, trial=1, record_every=4))  # fmt: skip
    flights = Flights(PARAMS, CITY, 0, results, 0.0)
    back = Trajectory.read(Trajectory.from_flights(flights).write(tmp_path / "two.nc"))
    assert back.x.shape == (2, CITY.max_steps // 4 + 1, PARAMS.agents)
    for t, result in enumerate(flights.results):
        k = result.steps // 4 + 1
        assert back.frames(t) == k and back.last_step[t] == result.steps
        assert np.array_equal(back.positions(t), result.recording.positions)
        assert np.array_equal(back.directions(t), result.recording.headings)
        assert np.array_equal(back.following[t], result.following)
        assert np.isnan(back.z[t, k:]).all() and (back.layer[t, k:] == 0).all()


def test_2d_flight_files_keep_their_layout_and_old_ones_read(tmp_path):
    scenario = replace(avoidance_scenario(), max_steps=20)
    flights = run_flights(FlockingParams(), scenario, trials=1, workers=1, record_every=2)
    path = Trajectory.from_flights(flights, "avoid").write(tmp_path / "flat.nc")
    ds = load(path)
    assert set(ds.data_vars) == {*VARIABLES, "last_step", "following"}
    # A file from before 3D flights: no dim in its parameters.
    config = json.loads(ds.attrs["config"])
    del config["params"]["dim"]
    ds.attrs["config"] = json.dumps(config)
    del ds.attrs["dim"]
    old = Trajectory.read(save(ds, tmp_path / "old.nc"))
    assert old.dim == 2 and old.z is None
    assert np.array_equal(old.heading, Trajectory.read(path).heading, equal_nan=True)


def _drop(var: str):
    return lambda ds: ds.drop_vars(var)


def _config(change):
    def damage(ds: xr.Dataset) -> xr.Dataset:
        config = json.loads(ds.attrs["config"])
        change(config)
        ds.attrs["config"] = json.dumps(config)
        return ds

    return damage


def _set(var: str, value, where=(0, 0, 0)):
    def damage(ds: xr.Dataset) -> xr.Dataset:
        values = ds[var].values.copy()
        values[where] = value
        ds[var] = (ds[var].dims, values)
        return ds

    return damage


def _flat_scenario(config: dict) -> None:
    config["scenario"] = scenario_to_dict(avoidance_scenario())


def _sphere_in_2d(config: dict) -> None:
    config["scenario"]["informed_start"] = [0.0, 0.0]
    config["scenario"]["start_region"] = [0.0, 0.0, 1.0, 1.0]


@pytest.mark.parametrize(
    ("damage", "words"),
    [
        (_drop("ez"), "a 3D recording (config params dim 3) has no ez"),
        (_drop("z"), "has no z"),
        (_config(_flat_scenario), "config scenario is 2D (informed_start (0.0959, 0.0959)), "
         "but config params dim is 3"),
        (_config(_sphere_in_2d), "config scenario: obstacles[0]: got a Cylinder, a 3D obstacle"),
        (_config(lambda c: c["scenario"]["obstacles"][1].update(radius=-1.0)),
         "config scenario: obstacles[1].radius: got -1.0"),
        (_config(lambda c: c["scenario"]["path"].update(elevation=3.0)), "path.elevation"),
        (_set("flags", 4), "variable flags: got 4, must be 0 to 3"),
        (_set("following", 2, (0, 0)), "variable following: got 2, must be 0 or 1"),
        (_set("ex", 0.5), "ex, ey, ez of drone 0 at trial 0 step 0 have length"),
        (_set("z", np.nan), "must be all finite (a snapshot) or all NaN (padding)"),
        (_set("layer", 0), "variable layer: got 0 for drone 0 at trial 0 step 0"),
    ],
    ids=["no-ez", "no-z", "2d-scenario", "3d-obstacle-in-2d", "bad-radius", "bad-path",
         "flags", "following", "not-unit", "part-nan", "layer"],
)  # fmt: skip
def test_a_damaged_3d_flight_file_is_refused_in_one_line(city_nc, tmp_path, damage, words):
    bad = save(damage(load(city_nc)), tmp_path / "bad.nc")
    with pytest.raises(ValueError) as excinfo:
        Trajectory.read(bad)
    line = str(excinfo.value)
    assert "\n" not in line and line.startswith(f"trajectory: {str(bad)!r} is damaged: ")
    assert words in line, line
    for command in (["plot", str(bad), "-o", str(tmp_path / "b.png")],
                    ["view", str(bad), "-o", str(tmp_path / "b.html")]):  # fmt: skip
        result = runner.invoke(app, command)
        assert result.exit_code == 2 and result.stderr.count("\n") == 1, result.output
        assert "Traceback" not in result.output
    assert not (tmp_path / "b.png").exists() and not (tmp_path / "b.html").exists()


# ---- figures ------------------------------------------------------------------------------


def grey_pixels(fig) -> int:
    """Pixels of the obstacles' grey (r = g = b, neither white nor black)."""
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)
    flat = (np.ptp(rgb, axis=2) <= 4) & (rgb[..., 0] > 110) & (rgb[..., 0] < 225)
    return int(flat.sum())


def test_the_figure_of_a_3d_flight_draws_snapshot_views_and_trajectories(city):
    fig = plots.figure(city, trial=1)
    ax3, top, side, paths = fig.axes
    assert ax3.name == paths.name == "3d" and top.get_title() == "top view (x-y)"
    assert side.get_ylabel() == "z" and paths.get_title() == "trajectories"
    k = city.frames(1)
    assert fig.get_suptitle().startswith(f"avoid 3D: step {city.last_step[1]}")
    # Obstacles: one grey collection each in both 3D views (the ground a clipped polygon),
    # a disc each of the sphere and cylinder from above, the ground's line from the side.
    for ax in (ax3, paths):
        planes = [c for c in ax.collections if isinstance(c, Poly3DCollection)]
        assert len(planes) >= 3, ax.collections
    assert len(top.patches) == 2 and len(side.patches) == 2 and len(side.get_lines()) == 1
    # The 3D view's arrows are the last snapshot's layers, alpha first in the legend.
    labels = [t.get_text() for t in ax3.get_legend().get_texts()]
    counts = np.bincount(city.layer[1, k - 1], minlength=4)[1:]
    assert labels == [f"{n} ({c})" for n, c in zip(("alpha", "beta", "gamma"), counts,
                                                   strict=True) if c]  # fmt: skip
    # Trajectories: the informed drone red, the others blue (followers) or black.
    colours = [matplotlib.colors.to_hex(line.get_color()) for line in paths.get_lines()]
    assert colours.count("#ff0000") == 1 and len(colours) == city.x.shape[2]
    following = city.following[1]
    assert colours.count("#0000ff") == int(following[1:].sum())
    assert colours.count("#000000") == int((~following[1:]).sum())
    # Every view spans the whole flight and its obstacles; the obstacles' grey is drawn.
    lo, hi = plots.scene_limits3(city.positions(1), None, CITY.path, CITY.obstacles)
    assert ax3.get_xlim() == pytest.approx((lo[0], hi[0]))
    assert lo[1] <= 0.0 - 1.5 and hi[2] >= 6.0  # the sphere and cylinder, the flight
    drawn = grey_pixels(fig)
    plt.close(fig)
    bare = plots.figure(without_scene(city), trial=1)
    assert drawn > grey_pixels(bare) + 20_000
    plt.close(bare)


def test_the_path_is_drawn_in_every_view_of_a_helix_flight():
    flights = run_flights(PARAMS, SPIRAL, trials=1, seed=0, workers=1, record_every=5)
    fig = plots.figure(Trajectory.from_flights(flights))
    for ax in fig.axes:
        (path,) = [line for line in ax.get_lines() if line.get_label() == "path"]
        xy = np.column_stack(path.get_data())
        want = np.array(SPIRAL.path.points)
        plane = {"top view (x-y)": (0, 1), "side view (x-z)": (0, 2)}.get(ax.get_title(), (0, 1))
        np.testing.assert_allclose(xy, want[:, plane])  # an open path: not closed
        if ax.name == "3d":
            np.testing.assert_allclose(path.get_data_3d()[2], want[:, 2])
    plt.close(fig)


def test_snapshot3d_and_quiver3d_take_a_path_and_limits(city):
    pos, e = city.positions(0), city.directions(0)
    limits = (np.array([-5.0, -5.0, -1.0]), np.array([30.0, 20.0, 10.0]))
    fig = plots.snapshot3d(pos[-1], e[-1], city.layer[0, 0], path=helix(), limits=limits,
                           obstacles=CITY.obstacles)  # fmt: skip
    ax3, top, side = fig.axes
    assert ax3.get_zlim() == pytest.approx((-1.0, 10.0)) and top.get_xlim() == (-5.0, 30.0)
    assert side.get_ylim() == (-1.0, 10.0)
    for ax in fig.axes:
        assert any(line.get_label() == "path" for line in ax.get_lines())
    plt.close(fig)


def _polygon_area(poly: np.ndarray) -> float:
    return 0.5 * float(np.linalg.norm(np.cross(poly, np.roll(poly, -1, axis=0)).sum(axis=0)))


def test_plane_polygon_known_cross_sections():
    cube = (np.zeros(3), np.ones(3))
    square = plots.plane_polygon((0.5, 0.2, 0.9), (1.0, 0.0, 0.0), *cube)
    assert square.shape == (4, 3) and _polygon_area(square) == pytest.approx(1.0)
    hexagon = plots.plane_polygon((0.5, 0.5, 0.5), (1.0, 1.0, 1.0), *cube)
    assert hexagon.shape == (6, 3) and _polygon_area(hexagon) == pytest.approx(3 * math.sqrt(3) / 4)
    triangle = plots.plane_polygon((0.25, 0.0, 0.0), (1.0, 1.0, 1.0), *cube)
    assert triangle.shape == (3, 3) and _polygon_area(triangle) == pytest.approx(
        math.sqrt(3) / 2 * 0.25**2)  # fmt: skip
    assert plots.plane_polygon((2.0, 0.0, 0.0), (1.0, 0.0, 0.0), *cube).shape == (0, 3)
    assert plots.plane_polygon((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), *cube).shape == (0, 3)  # a corner


def test_plane_polygon_of_planes_tilted_by_a_hair_off_a_face():
    """Planes tilted off a face by so little that the products of two corners' signed
    distances underflow to 0: they cross the box all the same (the bug found by the
    property test below: such a crossing was missed, the polygon lost a corner)."""
    cube = (np.zeros(3), np.ones(3))
    # z = -1.9e-240 (y - 0.5): the bottom face's half y <= 0.5 (was: nothing).
    half = plots.plane_polygon((0.0, 0.5, 0.0), (0.0, 1.876728174823824e-240, 1.0), *cube)
    assert half.shape == (4, 3) and _polygon_area(half) == pytest.approx(0.5)
    assert half[:, 1].max() == pytest.approx(0.5) and np.abs(half[:, 2]).max() < 1e-200
    # y = 1.2e-38 x - 5.6e-302 z: the whole face y = 0 but a sliver (was: half of it).
    face = plots.plane_polygon((0.0, 0.0, 0.0), (1.2e-38, -1.0, -5.6e-302), *cube)
    assert face.shape == (4, 3) and _polygon_area(face) == pytest.approx(1.0)


_SAMPLES = 20_000


# Components below 1e-300 become 0: a subnormal one loses its digits in the Monte Carlo
# sum below (not in plane_polygon), and the plane is then a face to rounding anyway.
_COMPONENT = st.floats(-1.0, 1.0).map(lambda c: c if abs(c) >= 1e-300 else 0.0)


@settings(max_examples=60, deadline=None, database=None)
@given(
    st.lists(_COMPONENT, min_size=3, max_size=3).filter(lambda n: math.hypot(*n) > 0.1),
    st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3),
    st.lists(st.floats(0.5, 3.0), min_size=3, max_size=3),
)
@example([0.0, 1.876728174823824e-240, 1.0], [0.0, 0.5, 0.0], [1.0, 1.0, 1.0])  # the bug
@example([1.175494351e-38, -1.0, -5.622827969508623e-302], [0.0] * 3, [1.0] * 3)
@example([0.0, 1.0, 1.0], [0.0, 4.2457676076588344e-13, 0.0], [1.0, 2.0, 1.0])  # a sliver
def test_plane_polygon_lies_on_the_plane_inside_the_box_convex_and_ordered(normal, at, size):
    lo, hi = np.zeros(3), np.array(size)
    n = np.array(normal) / np.linalg.norm(normal)
    point = np.array(at) * hi
    poly = plots.plane_polygon(point, n, lo, hi)
    assert poly.shape[0] == 0 or 3 <= poly.shape[0] <= 6
    if poly.shape[0] > 0:
        assert np.abs((poly - point) @ n).max() < 1e-9  # on the plane
        assert (poly >= lo - 1e-9).all() and (poly <= hi + 1e-9).all()  # in the box
        # Convex and in order around: every turn the same way about the normal (turns
        # measured against the largest: a plane a hair off an edge cuts a sliver, whose
        # turns are all tiny, about its width).
        turns = np.cross(np.roll(poly, -1, axis=0) - poly, np.roll(poly, -2, axis=0) - poly) @ n
        big = np.abs(turns) > 1e-6 * np.abs(turns).max()
        assert (np.sign(turns[big]) == np.sign(turns[big][0])).all()
    # Its area is the box's cross-section: of random points of a square of the plane
    # around the point (side 2|hi|, so it covers the box's cross-section), the share in
    # the box is the polygon's area over the square's. Each point's offset from the
    # point is added to (point - face) before the sign is taken, so a plane a hair off a
    # face is still told apart from the face. The number in the box is binomial (n, p),
    # p = area / square: it must lie within 5 standard deviations of n p, plus 3 points
    # (a one-in-a-million chance to fail for a right area, for tiny p too).
    rng = np.random.default_rng(0)
    u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(n, u)
    radius = float(np.linalg.norm(hi))
    a, b = rng.uniform(-radius, radius, (2, _SAMPLES))
    off = a[:, None] * u + b[:, None] * w
    hits = (((point - lo) + off >= 0.0) & ((point - hi) + off <= 0.0)).all(axis=1).sum()
    p = min((_polygon_area(poly) if poly.shape[0] else 0.0) / (2 * radius) ** 2, 1.0)
    assert abs(hits - _SAMPLES * p) <= 5.0 * math.sqrt(_SAMPLES * p * (1.0 - p)) + 3.0


# ---- animations and pages -----------------------------------------------------------------


def test_an_animation_of_a_3d_flight_shows_its_obstacles_fixed_or_turning(city, tmp_path):
    import imageio.v3 as iio

    assert animate(city, tmp_path / "fixed.gif", stride=10) == len(range(0, city.frames(0), 10))
    animate(city, tmp_path / "turn.gif", stride=10, rotate=True)
    animate(without_scene(city), tmp_path / "bare.gif", stride=10)
    fixed, turn, bare = (iio.imread(tmp_path / f"{n}.gif").astype(int)
                         for n in ("fixed", "turn", "bare"))  # fmt: skip
    assert fixed.shape == turn.shape and fixed.shape[0] == 5

    def grey(frames):
        return ((np.ptp(frames, axis=-1) <= 4) & (frames[..., 0] > 110)
                & (frames[..., 0] < 225)).sum(axis=(1, 2))  # fmt: skip

    assert (grey(fixed) > grey(bare) + 5_000).all()  # every frame shows the obstacles
    # The drones move; a fixed view keeps the scene, a turning one moves it.
    assert np.abs(fixed[-1] - fixed[0]).mean() < np.abs(turn[-1] - turn[0]).mean()


def payload(path: Path) -> dict:
    block = re.search(r'id="flocknav-data">(.*?)</script>', path.read_text(), flags=re.S)
    assert block
    return json.loads(block.group(1))


def test_a_3d_flight_page_holds_its_scene_and_the_flights_deg(city, city_nc, tmp_path):
    page = write_view(city_nc, tmp_path / "p.html", trial=1)
    k = city.frames(1)
    assert (page.dims, page.frames, page.drones) == (3, k, PARAMS.agents)
    data = payload(page.path)
    assert data["kind"] == "avoid" and data["dims"] == 3 and data["box"] is None
    assert data["scenario"] == {"path": city.config["scenario"]["path"],
                                "obstacles": city.config["scenario"]["obstacles"]}  # fmt: skip
    # The scene box takes in the drones, the sphere and the cylinder's disc and the ground.
    lo, hi = np.array(data["lo"]), np.array(data["hi"])
    pos = city.positions(1)
    assert (lo <= pos.min(axis=(0, 1))).all() and (hi >= pos.max(axis=(0, 1))).all()
    assert lo[1] < 1.0 - 1.5 and lo[2] < 0.0 and hi[2] > 6.0
    q = np.frombuffer(base64.b64decode(data["positions"]), "<u2").reshape(k, -1, 3)
    back = lo + q / 65535.0 * (hi - lo)
    assert np.abs(back - pos).max() <= (hi - lo).max() / 65535
    deg = np.frombuffer(base64.b64decode(data["deg"]), "<f4")
    assert deg == pytest.approx(consistency_series(city, 1), abs=1e-6)
    assert write_view(city, tmp_path / "q.html", trial=1).path.read_bytes() == (
        page.path.read_bytes())  # fmt: skip


@pytest.fixture(scope="module")
def browser():
    if not CHROMIUM.exists():
        pytest.fail(f"the browser tests need Chromium at {CHROMIUM}: apt-get install chromium")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM))
        yield b
        b.close()


def shot(browser, page: Path, frame: int) -> tuple[np.ndarray, str, list[str]]:
    """The canvas at ``frame``, the scene legend and the errors the page logged."""
    from PIL import Image

    context = browser.new_context(viewport={"width": 1000, "height": 900})
    tab = context.new_page()
    errors: list[str] = []
    tab.on("console", lambda m: m.type == "error" and errors.append(m.text))
    tab.on("pageerror", lambda e: errors.append(str(e)))
    tab.route("**/*", lambda r: r.continue_() if r.request.url.startswith("file:") else (
        errors.append(r.request.url), r.abort()))  # fmt: skip
    tab.goto(page.resolve().as_uri())
    tab.wait_for_function("window.flocknav !== undefined")
    assert tab.evaluate("window.flocknav.dims") == 3
    tab.evaluate(f"window.flocknav.seek({frame})")
    image = Image.open(io.BytesIO(tab.locator("#view").screenshot())).convert("RGB")
    legend = tab.inner_text("#scene-items")
    tab.click("#play")
    tab.wait_for_function(f"window.flocknav.frame() > {frame}")
    context.close()
    return np.asarray(image).astype(int), legend, errors


def test_the_player_draws_a_3d_flights_obstacles_and_path(browser, city, tmp_path):
    grey_of = lambda rgb: int(((np.ptp(rgb, axis=2) <= 4) & (rgb[..., 0] > 150)  # noqa: E731
                               & (rgb[..., 0] < 235)).sum())  # fmt: skip
    rgb, legend, errors = shot(browser, write_view(city, tmp_path / "c.html").path, 10)
    assert not errors and "obstacle" in legend and "constant heading" in legend
    bare, _, errors = shot(browser, write_view(without_scene(city), tmp_path / "b.html").path, 10)
    assert not errors
    assert grey_of(rgb) > grey_of(bare) + 5_000, (grey_of(rgb), grey_of(bare))
    flights = run_flights(PARAMS, SPIRAL, trials=1, seed=0, workers=1, record_every=5)
    spiral = Trajectory.from_flights(flights)
    rgb, legend, errors = shot(browser, write_view(spiral, tmp_path / "s.html").path, 5)
    assert not errors and "path (waypoints)" in legend
    teal = (np.abs(rgb - [42, 157, 143]) < 25).all(axis=2)  # #2a9d8f: the dashed path
    assert teal.sum() > 300, teal.sum()


# ---- the command line ---------------------------------------------------------------------


@pytest.mark.parametrize("command", ["navigate", "avoid"])
def test_cli_3d_flights_record_plot_and_view(command, tmp_path):
    files = {"record": tmp_path / "r.nc", "plot": tmp_path / "r.png", "view": tmp_path / "r.html"}
    options = [a for k, v in files.items() for a in (f"--{k}", str(v))]
    extra = ["--max-steps", "150"] if command == "navigate" else []
    result = runner.invoke(app, [command, "--dim", "3", "--trials", "2", "--workers", "1",
                                 "--record-every", "5", "--quiet", *extra, *options])  # fmt: skip
    assert result.exit_code == 0, result.output
    for line in ("trajectory       ", "page             ", "figure           "):
        assert line in result.stdout
    back = Trajectory.read(files["record"])
    assert back.dim == 3 and back.kind == command and back.x.shape[:2] == (2, 31 if extra else 61)
    assert scenario_from_dict(back.config["scenario"]).dim == 3
    from PIL import Image

    image = np.asarray(Image.open(files["plot"]).convert("RGB")).astype(int)
    assert (image.sum(axis=2) < 600).mean() > 0.01  # far from blank
    assert payload(files["view"])["dims"] == 3
    out = tmp_path / "a.gif"
    result = runner.invoke(app, ["animate", str(files["record"]), "-o", str(out), "--stride", "10",
                                 "--rotate", "--quiet"])  # fmt: skip
    assert result.exit_code == 0 and f"({command} 3D)" in result.stdout, result.output
    result = runner.invoke(app, ["plot", str(files["record"]), "-o", str(tmp_path / "p.png")])
    assert result.exit_code == 0 and f"({command} 3D)" in result.stdout, result.output


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["avoid", "--dim", "3", "--record", "x.txt"], "record: got 'x.txt', must end in .nc"),
        (["avoid", "--dim", "3", "--view", "x.png"], "view: got 'x.png', must end in .html"),
        (["avoid", "--dim", "3", "--plot", "x.nc"], "plot"),
        (["avoid", "--dim", "3", "--record", "x.nc", "--record-every", "0"], "record_every"),
        (["avoid", "--dim", "3", "--agents", "3000", "--max-steps", "20000", "--view", "x.html"],
         "view: the page of trial 0 could be up to"),
    ],
)  # fmt: skip
def test_bad_3d_flight_outputs_are_refused_before_any_work(args, words, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and words in lines[0], result.output
    assert not list(tmp_path.iterdir())


def test_bad_3d_flight_recordings_are_refused_in_python(city, tmp_path):
    with pytest.raises(ValueError, match="record_every: got -1, must be an integer >= 0"):
        run_flight(PARAMS, CITY, record_every=-1)
    unrecorded = run_flights(PARAMS, CITY, trials=1, workers=1)
    with pytest.raises(ValueError, match="flights: were run without record_every"):
        Trajectory.from_flights(unrecorded)
    with pytest.raises(ValueError, match="memory: 1 flight of 200000 drones over 100000000 steps"
                       " recorded every 1 needs about"):  # fmt: skip
        big = replace(avoidance_scenario(3), start_region=(0.0, 0.0, 0.0, 12.0, 90.0, 90.0),
                      max_steps=100_000_000)  # fmt: skip
        run_flight(replace(PARAMS, agents=200_000), big, record_every=1)
    with pytest.raises(ValueError, match="trial: got 7, the file holds trials"):
        plots.figure(city, trial=7)


def test_the_docs_example_of_3d_flight_outputs_runs(tmp_path, monkeypatch, capsys):
    docs = (Path(__file__).resolve().parents[1] / "docs" / "3d.md").read_text()
    section = docs[docs.index("## 3D flight outputs") :]
    section = section[: section.index("\n## ", 1)]
    (code,) = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "docs/3d.md", "exec"), {})
    assert capsys.readouterr().out == "(101, 15, 3) (101, 15, 3)\n"
    for name in ("city.nc", "city.png", "city.gif", "city.html"):
        assert (tmp_path / name).stat().st_size > 20_000, name
    assert (Path(__file__).resolve().parents[1] / "docs" / "3d-flight.png").stat().st_size < 300_000


@pytest.mark.parametrize("panel", ["arrows", "paths"])
@pytest.mark.parametrize(
    "span",
    [(17.5, 55.0, 8.0), (25.0, 12.0, 3.0), (2.6, 2.6, 2.6), (1.0, 1.0, 40.0), (1e3, 1.0, 1.0)],
)
def test_3d_tick_labels_do_not_overlap_and_stay_in_the_frame(span, panel):
    # The 3D animation's frames (6.5 in at 80 dpi) showed "9 8 7 ... 1" on top of each
    # other along a short z axis and "-2.5 0.0 2.5 ... 15.0" crowding a short x axis;
    # so did the trajectories panel of a 3D flight's figure.
    fig = plt.figure(figsize=(6.5, 6.5), dpi=80)
    ax = fig.add_subplot(projection="3d")
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.02, top=1.0)  # as animate does
    lo, hi = np.zeros(3), np.array(span)
    rng = np.random.default_rng(0)
    if panel == "arrows":
        plots.quiver3d(rng.uniform(lo, hi, (20, 3)), np.tile([1.0, 0.0, 0.0], (20, 1)),
                       np.ones(20, dtype=int), limits=(lo, hi), ax=ax)  # fmt: skip
        ax.view_init(*plots.VIEW_3D)
    else:
        paths = lo + (hi - lo) * np.linspace(0.0, 1.0, 30)[:, None, None] * np.ones((1, 4, 3))
        plots.flight_trajectories3d(paths, informed=np.arange(4) == 0, limits=(lo, hi),
                                    following=np.ones(4, dtype=bool), ax=ax)  # fmt: skip
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    frame = fig.bbox
    seen: list[object] = []
    for axis, (a, b) in zip((ax.xaxis, ax.yaxis, ax.zaxis), zip(lo, hi, strict=True),
                            strict=True):  # fmt: skip
        # (the ticks as drawn: get_majorticklabels() would move them back to 2D places)
        labels = [t.label1 for t in axis.majorTicks
                  if a - 1e-9 <= t.get_loc() <= b + 1e-9 and t.label1.get_text()]  # fmt: skip
        assert len(labels) >= (1 if plots.tick_bins(span)[len(seen)] == 0 else 2)
        seen.append(axis)
        boxes = [t.get_window_extent(renderer) for t in labels]
        for k, box in enumerate(boxes):
            assert frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0
            for other in boxes[k + 1 :]:
                assert not box.overlaps(other), [t.get_text() for t in labels]
    plt.close(fig)
