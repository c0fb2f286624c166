"""Outputs of 3D alignment runs: netCDF recordings, figures, animations and pages (docs/3d.md).

A 3D recording has the 2D variables plus z, elevation (heading is then the azimuth) and
the unit heading ex, ey, ez; it reads back exactly, draws, animates and views, and a
damaged one is refused in one line like a damaged 2D file. 2D files keep their layout
(tests/test_outputs.py, tests/test_damaged_files.py).
"""

from __future__ import annotations

import base64
import json
import math
import re
from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

import flocknav as fn
from flocknav import plots
from flocknav.animation import animate
from flocknav.cli import app
from flocknav.params import box_for_density
from flocknav.resources import run_bytes
from flocknav.state import consistency_3d
from flocknav.trajectory import VARIABLES_3D, Trajectory, consistency_series
from flocknav.viewer import write_view

runner = CliRunner()
AGENTS = 30
PARAMS = fn.AlignmentParams.for_model(
    "wvem", agents=AGENTS, box=box_for_density(AGENTS, dim=3), dim=3, elevation=0.3
)


@pytest.fixture(scope="module")
def trials() -> fn.Trials:
    """Three 3D WVEM trials recorded every 4 steps; they stop at different steps (padding)."""
    return fn.run_trials(PARAMS, fn.RunParams(record_every=4, patience=10), trials=3, seed=1,
                         workers=1)  # fmt: skip


@pytest.fixture(scope="module")
def traj(trials) -> Trajectory:
    return Trajectory.from_trials(trials)


@pytest.fixture(scope="module")
def nc(traj, tmp_path_factory) -> Path:
    return traj.write(tmp_path_factory.mktemp("rec3") / "three.nc")


def load(path: Path) -> xr.Dataset:
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        return ds.load()


def save(ds: xr.Dataset, path: Path) -> Path:
    for var in ds.variables.values():
        var.encoding = {}
    ds.to_netcdf(path, engine="h5netcdf")
    return path


# ---- netCDF -------------------------------------------------------------------------------


def test_a_3d_recording_reads_back_as_the_recording(trials, traj, nc):
    back = Trajectory.read(nc)
    assert back.dim == 3 and traj.dim == 3 and back.params["dim"] == 3
    frames = [r.recording.steps.size for r in trials.results]
    assert len(set(frames)) > 1  # the trials stopped at different steps: there is padding
    for t, result in enumerate(trials.results):
        rec = result.recording
        assert back.frames(t) == rec.steps.size
        assert np.array_equal(back.positions(t), rec.positions)
        assert np.array_equal(back.directions(t), rec.headings)
        assert np.array_equal(back.layer[t, : rec.steps.size], rec.layers)
        assert np.isnan(back.z[t, rec.steps.size :]).all()
    for name in ("steps", "x", "y", "z", "heading", "elevation", "ex", "ey", "ez", "layer"):
        a, b = getattr(traj, name), getattr(back, name)
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), name
    shot = np.isfinite(back.x)
    e = np.stack([back.ex, back.ey, back.ez], axis=-1)[shot]
    assert np.abs(np.linalg.norm(e, axis=-1) - 1.0).max() < 1e-12
    el, az = back.elevation[shot], back.heading[shot]
    again = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1)
    assert np.abs(again - e).max() < 1e-12
    assert back.reference_vector() == pytest.approx(np.array(PARAMS.heading_vector))


def test_the_3d_file_layout(nc):
    ds = load(nc)
    assert list(ds.data_vars) == ["x", "y", "z", "heading", "elevation", "ex", "ey", "ez",
                                  "layer", "flags", "last_step"]  # fmt: skip
    for name in ("x", *VARIABLES_3D):
        assert ds[name].dims == ("trial", "step", "drone") and ds[name].dtype == np.float64
    assert ds.attrs["dim"] == 3 and ds.attrs["elevation"] == pytest.approx(0.3)
    assert json.loads(ds.attrs["config"])["params"]["dim"] == 3


def test_deg_of_a_3d_recording_is_the_trial_loops():
    trials = fn.run_trials(PARAMS, fn.RunParams(record_every=1, record_series=True), trials=1,
                           seed=4, workers=1)  # fmt: skip
    series = trials.results[0].series
    assert series is not None
    deg = consistency_series(Trajectory.from_trials(trials))
    assert deg == pytest.approx(series.consistency, abs=1e-12)


def test_a_2d_file_has_no_3d_variables(tmp_path):
    trials = fn.run_trials(fn.AlignmentParams(agents=20, box=2.2), fn.RunParams(record_every=5),
                           trials=1, seed=0, workers=1)  # fmt: skip
    path = Trajectory.from_trials(trials).write(tmp_path / "two.nc")
    assert list(load(path).data_vars) == ["x", "y", "heading", "layer", "flags", "last_step"]
    back = Trajectory.read(path)
    assert back.dim == 2 and back.z is None and back.ex is None
    assert back.positions().shape[-1] == 2 and back.directions().shape[-1] == 2


def values(var: str, where: tuple, value: float) -> Callable[[xr.Dataset], xr.Dataset]:
    def damage(ds: xr.Dataset) -> xr.Dataset:
        data = ds[var].values.copy()
        data[where] = value
        ds[var] = (ds[var].dims, data)
        return ds

    return damage


def flip_heading(ds: xr.Dataset) -> xr.Dataset:
    """The same unit vector from an elevation over pi/2: azimuth + pi, elevation pi - el."""
    ds = values("heading", (0, 0, 2), float(ds["heading"][0, 0, 2]) + math.pi)(ds)
    return values("elevation", (0, 0, 2), math.pi - float(ds["elevation"][0, 0, 2]))(ds)


def config_dim(dim: int) -> Callable[[xr.Dataset], xr.Dataset]:
    def damage(ds: xr.Dataset) -> xr.Dataset:
        config = json.loads(ds.attrs["config"])
        config["params"].update(dim=dim, elevation=0.0, update="synchronous")
        ds.attrs["config"] = json.dumps(config)
        return ds

    return damage


DAMAGE: dict[str, tuple[Callable[[xr.Dataset], xr.Dataset], str]] = {
    "no-z": (
        lambda ds: ds.drop_vars("z"),
        "a 3D recording (config params dim 3) has no z; it "
        "needs z, elevation, ex, ey, ez beside x, y and heading",
    ),
    "no-ex-ey-ez": (lambda ds: ds.drop_vars(["ex", "ey", "ez"]), "has no ex, ey, ez"),
    "ez-transposed": (
        lambda ds: ds.assign(ez=ds["ez"].transpose("step", "trial", "drone")),
        "variable ez has dimensions (step, trial, drone), must be (trial, step, drone)",
    ),
    "ex-int": (
        lambda ds: ds.assign(ex=ds["ex"].fillna(0).astype(np.int64)),
        "variable ex has dtype int64, must be floating point",
    ),
    "not-unit": (
        lambda ds: ds.assign(ex=ds["ex"] * 1.01),
        "ex, ey, ez of drone 0 at trial 0 step 0 have length",
    ),
    "zero-vector": (
        lambda ds: ds.assign(ex=ds["ex"] * 0, ey=ds["ey"] * 0, ez=ds["ez"] * 0),
        "have length 0, must be a unit vector",
    ),
    "heading-off": (
        values("heading", (1, 2, 5), 0.123),
        "heading and elevation of drone 5 at trial 1 step 8 do not match its ex, ey, ez",
    ),
    "elevation-off": (
        values("elevation", (0, 3, 4), 0.0),
        "heading and elevation of drone 4 at trial 0 step 12 do not match",
    ),
    "elevation-steep": (flip_heading, "variable elevation: got"),
    "z-nan": (
        values("z", (0, 1, 3), np.nan),
        "x, y, z, heading, elevation, ex, ey and ez of "
        "drone 3 at trial 0 step 4 must be all finite (a snapshot) or all NaN",
    ),
    "ez-inf": (values("ez", (2, 0, 0), np.inf), "drone 0 at trial 2 step 0 must be all finite"),
    "z-in-padding": (
        lambda ds: ds.assign(z=ds["z"].fillna(0.0)),
        "must be all finite (a snapshot) or all NaN (padding)",
    ),
}


@pytest.mark.parametrize("case", list(DAMAGE))
def test_a_damaged_3d_recording_is_refused_in_one_line(nc, tmp_path, case):
    damage, message = DAMAGE[case]
    path = save(damage(load(nc)), tmp_path / f"{case}.nc")
    with pytest.raises(ValueError, match=re.escape(message)) as info:
        Trajectory.read(path)
    text = str(info.value)
    assert "\n" not in text and text.startswith(f"trajectory: {str(path)!r} is damaged: ")
    for command, out in (("plot", "x.png"), ("animate", "x.gif"), ("view", "x.html")):
        result = runner.invoke(app, [command, str(path), "-o", str(tmp_path / out)])
        assert result.exit_code == 2, (command, result.output)
        assert result.stderr == f"error: {text}\n", command
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{case}.nc"]


def test_a_2d_file_that_claims_dim_3_is_refused(tmp_path):
    trials = fn.run_trials(fn.AlignmentParams(agents=20, box=2.2), fn.RunParams(record_every=5),
                           trials=1, seed=0, workers=1)  # fmt: skip
    ds = config_dim(3)(Trajectory.from_trials(trials).to_xarray())
    with pytest.raises(ValueError, match=r"a 3D recording \(config params dim 3\) has no z, "):
        Trajectory.read(save(ds, tmp_path / "claims.nc"))


def test_a_3d_file_that_claims_dim_2_reads_as_2d(nc, tmp_path):
    """Its z, elevation and ex, ey, ez are then only extra variables (the viewer's own 3D)."""
    back = Trajectory.read(save(config_dim(2)(load(nc)), tmp_path / "flat.nc"))
    assert back.dim == 2 and back.z is None


# ---- figures, animations, pages -----------------------------------------------------------


def test_snapshot3d_draws_a_3d_view_with_top_and_side_views(traj):
    pos, e = traj.positions(0), traj.directions(0)
    fig = plots.snapshot3d(pos[-1], e[-1], traj.layer[0, 0], box=traj.box, title="t")
    ax3, top, side = fig.axes
    assert ax3.name == "3d" and top.get_xlabel() == "x" and top.get_ylabel() == "y"
    assert side.get_ylabel() == "z" and top.get_title() == "top view (x-y)"
    labels = [t.get_text() for t in ax3.get_legend().get_texts()]  # alpha first
    counts = np.bincount(traj.layer[0, 0], minlength=4)[1:]
    assert labels == [f"{n} ({c})" for n, c in zip(("alpha", "beta", "gamma"), counts,
                                                   strict=True) if c]  # fmt: skip
    assert len(top.collections) == len(labels)  # one quiver per layer
    plt.close(fig)
    ax = plots.trajectories3d(pos, traj.layer[0, traj.frames(0) - 1], box=traj.box)
    assert ax.name == "3d" and len(ax.get_lines()) >= AGENTS
    plt.close(ax.figure)
    with pytest.raises(ValueError, match="plane: got 'front', must be one of top, side"):
        plots.projection(pos[-1], e[-1], traj.layer[0, 0], "front")


def test_cli_plot_animate_and_view_a_3d_recording(nc, tmp_path):
    out = tmp_path / "f.png"
    result = runner.invoke(app, ["plot", str(nc), "-o", str(out), "--trial", "1"])
    assert result.exit_code == 0, result.output
    assert "trial 1 (align 3D)" in result.stdout and out.stat().st_size > 20_000
    for name, extra in (("a.gif", ["--rotate"]), ("a.mp4", [])):
        result = runner.invoke(app, ["animate", str(nc), "-o", str(tmp_path / name),
                                     "--stride", "3", "--quiet", *extra])  # fmt: skip
        assert result.exit_code == 0, result.output
        assert "(align 3D)" in result.stdout and (tmp_path / name).stat().st_size > 10_000
    result = runner.invoke(app, ["view", str(nc), "-o", str(tmp_path / "v.html")])
    assert result.exit_code == 0, result.output
    assert f"drones, 3D) -> {tmp_path / 'v.html'}" in result.stdout


def test_a_rotating_animation_turns_and_a_2d_one_cannot(traj, tmp_path):
    import imageio.v3 as iio

    assert animate(traj, tmp_path / "r.gif", stride=2, rotate=True) == len(
        range(0, traj.frames(0), 2)
    )
    frames = iio.imread(tmp_path / "r.gif")
    assert frames.ndim == 4 and frames.shape[0] > 3
    fixed = tmp_path / "f.gif"
    animate(traj, fixed, stride=2)
    # The cube's edges move when the view turns, not in a fixed view.
    still = iio.imread(fixed)
    assert np.abs(frames[-1].astype(int) - frames[0]).mean() > np.abs(
        still[-1].astype(int) - still[0]).mean()  # fmt: skip
    trials = fn.run_trials(fn.AlignmentParams(agents=20, box=2.2), fn.RunParams(record_every=5),
                           trials=1, seed=0, workers=1)  # fmt: skip
    flat = Trajectory.from_trials(trials)
    with pytest.raises(ValueError, match="rotate: the recording is 2D"):
        animate(flat, tmp_path / "no.gif", rotate=True)
    path = flat.write(tmp_path / "flat.nc")
    result = runner.invoke(app, ["animate", str(path), "-o", str(tmp_path / "no.gif"), "--rotate"])
    assert result.exit_code == 2 and result.stderr.startswith("error: rotate: the recording is 2D")
    assert not (tmp_path / "no.gif").exists()


def payload(path: Path) -> dict:
    text = path.read_text()
    block = re.search(r'id="flocknav-data">(.*?)</script>', text, flags=re.S)
    assert block
    return json.loads(block.group(1))


def test_a_3d_page_holds_the_3d_headings_and_the_runs_deg(traj, nc, tmp_path):
    page = write_view(nc, tmp_path / "p.html", trial=2)
    k = traj.frames(2)
    assert (page.dims, page.frames, page.drones) == (3, k, AGENTS)
    data = payload(page.path)
    assert data["dims"] == 3 and data["lo"] == [0.0] * 3 and data["hi"] == [traj.box] * 3
    dirs = np.frombuffer(base64.b64decode(data["directions"]), np.int8).reshape(k, AGENTS, 3)
    assert np.abs(dirs / 127.0 - traj.directions(2)).max() <= 0.5 / 127 + 1e-9
    deg = np.frombuffer(base64.b64decode(data["deg"]), "<f4")
    assert deg == pytest.approx(consistency_series(traj, 2), abs=1e-6)
    e = traj.directions(2)
    assert deg[0] == pytest.approx(
        consistency_3d(e[0], traj.reference_vector(), traj.layer[2, 0] == 1), abs=1e-6)  # fmt: skip
    # A Trajectory object gives the same page as its file.
    again = write_view(traj, tmp_path / "q.html", trial=2)
    assert again.path.read_bytes() == page.path.read_bytes()


def test_cli_align_3d_records_plots_and_views(tmp_path):
    files = {"record": tmp_path / "r.nc", "plot": tmp_path / "r.png", "view": tmp_path / "r.html"}
    options = [a for k, v in files.items() for a in (f"--{k}", str(v))]
    result = runner.invoke(app, ["align", "--dim", "3", "--agents", "40", "--trials", "2",
                                 "--max-steps", "60", "--record-every", "5", "--workers", "1",
                                 "--quiet", *options])  # fmt: skip
    assert result.exit_code == 0, result.output
    for path in files.values():
        assert path.stat().st_size > 5_000, path
    back = Trajectory.read(files["record"])
    assert back.dim == 3 and back.x.shape[:1] == (2,) and back.positions().shape[-1] == 3
    assert "trajectory       " in result.stdout and "page             " in result.stdout


def test_the_memory_estimate_counts_3d_snapshots():
    def estimate(dim: int) -> float:
        return run_bytes(1000, 2, 1, kept_per_trial=0.0, working_per_drone=0.0, cells=0.0,
                         frames=100, dim=dim)  # fmt: skip

    # Kept: x, y, z, ex, ey, ez and the layer (49 bytes) against x, y, heading, layer, flag (26).
    assert estimate(3) / estimate(2) > 49 / 26
    big = fn.AlignmentParams(agents=200_000, box=box_for_density(200_000, dim=3), dim=3)
    with pytest.raises(ValueError, match=r"memory: 1 trial of 200000 drones recorded every 1 of "
                       r"100000000 steps needs about"):  # fmt: skip
        fn.run_trial(big, fn.RunParams(record_every=1, max_steps=100_000_000))


def test_snapshot3d_draws_3d_obstacles_in_every_view(traj):
    """Spheres, vertical cylinders and half-spaces (duck-typed, as flocknav.scenarios.obstacles
    defines them) become grey surfaces in 3D and outlines in the top and side views."""
    from types import SimpleNamespace as Shape

    obstacles = [Shape(center=(1.0, 1.0, 1.0), radius=0.5), Shape(center_xy=(2.0, 2.0), radius=0.3),
                 Shape(point=(0.0, 0.0, 0.2), normal=(0.0, 0.0, 1.0))]  # fmt: skip
    pos, e = traj.positions(0), traj.directions(0)
    fig = plots.snapshot3d(pos[0], e[0], traj.layer[0, 0], box=traj.box, obstacles=obstacles)
    ax3, top, side = fig.axes
    assert len(ax3.collections) == 3 + len(np.unique(traj.layer[0, 0]))  # 3 surfaces, the arrows
    assert len(top.patches) == 1 + 2  # the box, the sphere's and the cylinder's discs
    assert len(side.patches) == 1 + 2 and len(side.get_lines()) == 1  # the ground's line
    plt.close(fig)
