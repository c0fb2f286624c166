"""The browser page of a run (flocknav view): its payload in Python, its player in a real browser.

The browser tests drive Debian's chromium (``apt-get install chromium``; .ci/run installs
it) through Playwright's Python API. Without it they fail, with a message saying so: they
never skip. The 10,000-drone frame rate is a benchmark (benchmarks/bench_viewer.py).
"""

from __future__ import annotations

import base64
import io
import json
import math
import os
import re
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import flocknav as fn
from flocknav.cli import app
from flocknav.navigation import FlockingParams, Scenario, run_flights
from flocknav.scenarios.obstacles import Disc
from flocknav.scenarios.paths import rectangle
from flocknav.trajectory import Trajectory, consistency_series
from flocknav.viewer import PageTooLargeError, page_size, write_view

CHROMIUM = Path(os.environ.get("FLOCKNAV_CHROMIUM", "/usr/bin/chromium"))
runner = CliRunner()
AGENTS, BOX = 40, math.sqrt(40 / fn.PAPER_DENSITY)


# ---- recordings ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def align_traj() -> Trajectory:
    """Two alignment trials of 40 drones, 201 steps recorded every 2 (101 frames)."""
    trials = fn.run_trials(
        fn.AlignmentParams(agents=AGENTS, box=BOX),
        fn.RunParams(threshold=None, max_steps=200, record_every=2),
        trials=2, seed=3, workers=1,
    )  # fmt: skip
    return Trajectory.from_trials(trials)


@pytest.fixture(scope="module")
def align_nc(align_traj, tmp_path_factory) -> Path:
    return align_traj.write(tmp_path_factory.mktemp("rec") / "align.nc")


@pytest.fixture(scope="module")
def flight_traj() -> Trajectory:
    """A flight with a path and a round obstacle beside it."""
    scenario = Scenario(path=rectangle(), obstacles=(Disc((10.0, 5.0), 1.5),), max_steps=80)
    flights = run_flights(FlockingParams(agents=12), scenario, trials=1, seed=0, workers=1,
                          record_every=2)  # fmt: skip
    return Trajectory.from_flights(flights, "navigate")


def with_3d(traj: Trajectory, path: Path) -> Path:
    """The recording as a 3D file: a z variable (a helix) and the elevation of each heading."""
    ds = traj.to_xarray()
    t, s, n = traj.x.shape
    k = np.arange(s)[None, :, None]
    i = np.arange(n)[None, None, :]
    z = np.broadcast_to(np.sin(0.05 * k + i), (t, s, n)) * BOX / 2 + BOX / 2
    elevation = np.broadcast_to(0.3 * np.cos(0.05 * k + i), (t, s, n)).copy()
    snap = np.isfinite(traj.heading)
    ds["z"] = (("trial", "step", "drone"), np.where(snap, z, np.nan))
    ds["elevation"] = (("trial", "step", "drone"), np.where(snap, elevation, np.nan))
    ds.to_netcdf(path, engine="h5netcdf")
    return path


def big_traj(n: int = 10_000, frames: int = 20) -> Trajectory:
    """A synthetic alignment recording of n drones drifting through the box."""
    rng = np.random.default_rng(0)
    box = math.sqrt(n / fn.PAPER_DENSITY)
    start = rng.uniform(0, box, (n, 2))
    theta = np.pi / 4 + 0.3 * rng.standard_normal(n)
    steps = np.arange(frames) * 10
    move = 0.3 * steps[:, None, None] * np.stack([np.cos(theta), np.sin(theta)], -1)[None]
    pos = (start[None] + move) % box
    layer = np.full((frames, n), 3, np.int8)
    layer[:, 0], layer[:, 1:50] = 1, 2
    params = fn.AlignmentParams(agents=n, box=box)
    return Trajectory(
        kind="align", steps=steps, x=pos[None, ..., 0], y=pos[None, ..., 1],
        heading=np.broadcast_to(theta, (1, frames, n)).copy(), layer=layer[None],
        flags=np.zeros((1, frames, n), np.int8), trials=np.array([0]),
        last_step=np.array([steps[-1]]), seed=0,
        config={"params": asdict(params), "run": asdict(fn.RunParams(record_every=10))},
    )  # fmt: skip


def payload(html_path: Path) -> dict:
    """The page's data block, with its arrays decoded."""
    text = html_path.read_text()
    block = re.search(r'<script type="application/json" id="flocknav-data">(.*?)</script>', text,
                      flags=re.S)  # fmt: skip
    assert block, "no data block"
    data = json.loads(block.group(1))
    kinds = {"positions": "<u2", "directions": "i1", "steps": "<f8", "deg": "<f4", "phi": "<f4"}
    for name, dtype in kinds.items():
        data[name] = np.frombuffer(base64.b64decode(data[name]), dtype=dtype)
    for c in data["colourings"]:
        c["data"] = np.frombuffer(base64.b64decode(c["data"]), dtype=np.uint8)
    return data


# ---- the payload (no browser) -------------------------------------------------------------


def test_the_page_holds_the_recorded_frames(tmp_path, align_traj):
    page = write_view(align_traj, tmp_path / "a.html", trial=1, every=3, max_frames=20)
    data = payload(page.path)
    i, picked = 1, np.arange(0, 101, 3)[:20]
    assert (page.frames, page.drones, page.dims, page.trial) == (20, AGENTS, 2, 1)
    assert data["frames"] == 20 and data["box"] == pytest.approx(BOX)
    np.testing.assert_array_equal(data["steps"], align_traj.steps[picked])
    pos = data["positions"].reshape(20, AGENTS, 2) / 65535 * BOX
    np.testing.assert_allclose(pos[..., 0], align_traj.x[i, picked], atol=BOX / 65535)
    np.testing.assert_allclose(pos[..., 1], align_traj.y[i, picked], atol=BOX / 65535)
    u = data["directions"].reshape(20, AGENTS, 2) / 127
    theta = align_traj.heading[i, picked]
    np.testing.assert_allclose(u[..., 0], np.cos(theta), atol=0.005)
    np.testing.assert_allclose(u[..., 1], np.sin(theta), atol=0.005)
    layer = data["colourings"][0]
    assert layer["name"] == "layer" and layer["codes"]["1"][0] == "alpha"
    np.testing.assert_array_equal(layer["data"].reshape(20, AGENTS), align_traj.layer[i, picked])
    deg = consistency_series(align_traj, trial=1)[picked]
    np.testing.assert_allclose(data["deg"], deg, rtol=1e-6)
    phi = [fn.polarisation(h) for h in theta]
    np.testing.assert_allclose(data["phi"], phi, rtol=1e-6)
    assert data["alpha"] == 0  # drone 0 is the informed one


def test_a_flight_page_carries_its_path_and_obstacles(tmp_path, flight_traj):
    data = payload(write_view(flight_traj, tmp_path / "f.html").path)
    assert data["box"] is None and data["kind"] == "navigate"
    assert data["scenario"]["path"]["type"] == "waypoints"
    assert data["scenario"]["obstacles"][0] == {
        "type": "disc", "center": [10.0, 5.0], "radius": 1.5, "detection": 1.0, "heading": None,
    }  # fmt: skip
    lo, hi = np.array(data["lo"]), np.array(data["hi"])
    pos = lo + data["positions"].reshape(-1, 12, 2) / 65535 * (hi - lo)
    np.testing.assert_allclose(pos[..., 0], flight_traj.x[0, : data["frames"]], atol=1e-3)


def test_the_size_is_known_before_writing_and_a_large_page_is_refused(tmp_path, align_nc):
    page = write_view(align_nc, tmp_path / "a.html")
    assert page.size == (tmp_path / "a.html").stat().st_size
    assert page_size(101, AGENTS, 2, 0) < page.size < page_size(101, AGENTS, 2, 0) + 60_000
    limit = (page.size - 10_000) / 1e6
    with pytest.raises(PageTooLargeError) as refused:
        write_view(align_nc, tmp_path / "b.html", max_size=limit)
    assert not (tmp_path / "b.html").exists()
    line = str(refused.value)
    assert "\n" not in line and line.startswith("max_size: the page of trial 0 would be")
    every = int(re.search(r"every=(\d+)", line).group(1))
    frames = int(re.search(r"max_frames=(\d+)", line).group(1))
    thinned = write_view(align_nc, tmp_path / "b.html", every=every, max_size=limit)
    assert thinned.size <= limit * 1e6
    smaller = write_view(align_nc, tmp_path / "c.html", max_frames=frames, max_size=limit)
    assert smaller.frames == frames and smaller.size <= limit * 1e6
    assert write_view(align_nc, tmp_path / "d.html", max_frames=frames + 1).size > limit * 1e6


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"every": 0}, "every: got 0, must be an integer >= 1"),
        ({"max_frames": 0}, "max_frames: got 0"),
        ({"trial": 5}, "trial: got 5, the file holds trials [0, 1]"),
        ({"title": "two\nlines"}, "title: got"),
        ({"max_size": 0}, "max_size: got 0"),
        ({"out": "page.png"}, "page.png', must end in .html or .htm"),
    ],
)
def test_bad_options_are_refused_before_any_work(tmp_path, align_nc, kwargs, message):
    out = tmp_path / kwargs.pop("out", "page.html")
    with pytest.raises(ValueError, match=re.escape(message)):
        write_view(align_nc, out, **kwargs)
    assert not list(tmp_path.iterdir())


def test_a_3d_file_needs_z_where_the_snapshots_are(tmp_path, align_traj):
    ds = align_traj.to_xarray()
    ds["z"] = (("trial", "step", "drone"), np.zeros(align_traj.x.shape))  # not NaN in padding
    bad = tmp_path / "bad.nc"
    ds.to_netcdf(bad, engine="h5netcdf")
    # Both trials ran all 201 steps, so there is no padding: this one is fine.
    assert write_view(bad, tmp_path / "ok.html").dims == 3
    ds["z"] = (("trial", "drone", "step"), np.zeros((2, AGENTS, 101)))
    ds.to_netcdf(tmp_path / "bad2.nc", engine="h5netcdf")
    with pytest.raises(ValueError, match="variable z must be floating point with dimensions"):
        write_view(tmp_path / "bad2.nc", tmp_path / "no.html")


def test_cli_view_writes_a_page_and_refuses_one_too_large(tmp_path, align_nc):
    out = tmp_path / "r.html"
    result = runner.invoke(app, ["view", str(align_nc), "-o", str(out), "--every", "2",
                                 "--title", "Run </script> & co"])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "51 frames of trial 0 (40 drones, 2D)" in result.stdout
    text = out.read_text()
    assert "<title>Run &lt;/script&gt; &amp; co</title>" in text
    assert payload(out)["title"] == "Run </script> & co"
    result = runner.invoke(app, ["view", str(align_nc), "-o", str(tmp_path / "x.html"),
                                 "--max-size", "0.05"])  # fmt: skip
    assert result.exit_code == 2
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert "--every" in result.stderr and "--max-frames" in result.stderr
    result = runner.invoke(app, ["view", str(align_nc), "-o", str(tmp_path / "y.html"),
                                 "--trial", "9"])  # fmt: skip
    assert result.exit_code == 2 and "trial: got 9" in result.stderr


@pytest.mark.parametrize("command", ["align", "navigate", "avoid"])
def test_view_option_records_and_writes_the_page_in_one_go(tmp_path, command):
    out = tmp_path / "run.html"
    small = {"align": ["--agents", "30", "--max-steps", "60"],
             "navigate": ["--agents", "8", "--max-steps", "40", "--record-every", "2"],
             "avoid": ["--agents", "8", "--max-steps", "40"]}[command]  # fmt: skip
    result = runner.invoke(app, [command, *small, "--trials", "2", "--workers", "1", "--quiet",
                                 "--view", str(out)])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert f"page             {out}" in result.stdout
    data = payload(out)
    assert data["kind"] == command and data["facts"]["trial"] == 0
    assert not list(tmp_path.glob("*.nc"))  # --view alone writes no recording


def test_view_option_refuses_a_page_that_could_be_too_large(tmp_path):
    result = runner.invoke(app, ["align", "--agents", "20000", "--view", str(tmp_path / "v.html")])
    assert result.exit_code == 2 and result.stderr.startswith("error: view: the page of trial 0")
    assert "--record-every" in result.stderr and not list(tmp_path.iterdir())
    result = runner.invoke(app, ["avoid", "--view", str(tmp_path / "v.gif")])
    assert result.exit_code == 2 and "view: got" in result.stderr


# ---- the player (headless Chromium) -------------------------------------------------------


@pytest.fixture(scope="module")
def browser():
    if not CHROMIUM.exists():
        pytest.fail(
            f"the browser tests need Chromium at {CHROMIUM}: apt-get install chromium "
            "(.ci/run does), or set FLOCKNAV_CHROMIUM to its path"
        )
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.fail("the browser tests need Playwright: pip install -e '.[test]'")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM))
        yield b
        b.close()


class Opened:
    """A page open in the browser, with what it logged and asked for."""

    def __init__(self, browser, path: Path) -> None:
        self.errors: list[str] = []
        self.requests: list[str] = []
        self.context = browser.new_context(viewport={"width": 1000, "height": 900})
        self.page = self.context.new_page()
        self.page.on("console", lambda m: m.type == "error" and self.errors.append(m.text))
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.route("**/*", self._route)
        self.page.goto(path.resolve().as_uri())
        self.page.wait_for_function("window.flocknav !== undefined")

    def _route(self, route) -> None:
        url = route.request.url
        if url.startswith("file:"):
            route.continue_()
        else:  # the page must ask for nothing beyond itself
            self.requests.append(url)
            route.abort()

    def js(self, expression: str, arg=None):
        return self.page.evaluate(expression, arg)

    def counter(self) -> str:
        return self.page.inner_text("#counter")

    def seek_with_slider(self, frame: int) -> None:
        self.page.locator("#slider").evaluate(
            "(el, v) => { el.value = String(v); el.dispatchEvent(new Event('input')); }", frame
        )
        self.page.wait_for_function(f"window.flocknav.frame() === {frame}")
        self.next_frame()

    def next_frame(self) -> None:
        """Wait until the player has drawn (two animation frames)."""
        self.js("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")

    def canvas_image(self, selector: str = "#view"):
        from PIL import Image

        return Image.open(io.BytesIO(self.page.locator(selector).screenshot())).convert("RGB")

    def close(self) -> None:
        assert not self.errors, self.errors
        assert not self.requests, self.requests
        self.context.close()


@pytest.fixture
def opened(browser, tmp_path):
    pages: list[Opened] = []

    def open_page(source, **kwargs) -> Opened:
        path = source if isinstance(source, Path) and source.suffix == ".html" else (
            write_view(source, tmp_path / f"p{len(pages)}.html", **kwargs).path
        )  # fmt: skip
        pages.append(Opened(browser, path))
        return pages[-1]

    yield open_page
    for p in pages:
        p.close()  # no console error, no request beyond the file


def test_the_page_loads_with_no_errors_and_a_legend(opened, align_nc, align_traj):
    view = opened(align_nc)
    assert view.js("[window.flocknav.frames, window.flocknav.drones, window.flocknav.dims]") == [
        101, AGENTS, 2]  # fmt: skip
    assert view.page.title() == f"flocknav align: wvem N = {AGENTS}, trial 0"
    legend = view.page.inner_text("#legend-items")
    counts = np.bincount(align_traj.layer[0, 0], minlength=4)
    for name, count in zip(("alpha", "beta", "gamma"), counts[1:], strict=True):
        assert re.search(rf"{name}\s+{count}\b", legend), legend
    assert "periodic box L = 3.123" in view.page.inner_text("#scene-items")
    assert view.counter() == "step 0 \u00b7 frame 1 / 101"


@pytest.mark.parametrize("title", ["<!--<script>x", "a </script><script>alert(1)</script> & b"])
def test_a_title_that_looks_like_markup_neither_breaks_nor_injects(opened, align_nc, title):
    view = opened(align_nc, title=title)
    assert view.page.title() == title
    assert view.js("window.flocknav.frames") == 101  # the player ran: the data block is intact
    assert view.counter() == "step 0 \u00b7 frame 1 / 101"


def test_the_step_counter_advances_while_playing_and_stops_on_pause(opened, align_nc):
    view = opened(align_nc)
    view.page.select_option("#speed", "60")
    view.page.click("#play")
    view.page.wait_for_function("window.flocknav.frame() >= 5")
    assert view.page.inner_text("#play") == "Pause"
    first = view.counter()  # still advancing:
    view.page.wait_for_function("t => document.getElementById('counter').textContent !== t",
                                arg=first)  # fmt: skip
    view.page.click("#play")
    view.next_frame()
    paused = view.counter()
    view.page.wait_for_timeout(300)
    assert view.counter() == paused and view.js("window.flocknav.playing()") is False
    view.page.keyboard.press("ArrowRight")  # one step on
    view.next_frame()
    frame = int(re.search(r"frame (\d+)", paused).group(1))
    assert f"frame {frame + 1} / 101" in view.counter()


def test_the_slider_seeks_to_a_given_step(opened, align_nc, align_traj):
    view = opened(align_nc)
    view.seek_with_slider(37)
    assert view.counter() == f"step {align_traj.steps[37]} \u00b7 frame 38 / 101"
    view.page.focus("#slider")
    view.page.keyboard.press("End")
    view.next_frame()
    assert view.counter() == f"step {align_traj.steps[100]} \u00b7 frame 101 / 101"


def cursor_column(image) -> float:
    """The mean x of the chart cursor's orange pixels."""
    rgb = np.asarray(image).astype(int)
    orange = (rgb[..., 0] > 230) & (abs(rgb[..., 1] - 127) < 30) & (rgb[..., 2] < 60)
    cols = np.flatnonzero(orange.sum(axis=0) > 20)
    assert cols.size, "no cursor in the chart"
    return float(cols.mean())


def test_the_deg_chart_cursor_moves_with_the_frame(opened, align_nc):
    view = opened(align_nc)
    xs = []
    for frame in (0, 25, 100):
        view.seek_with_slider(frame)
        xs.append(cursor_column(view.canvas_image("#chart")))
    assert xs[0] < xs[1] < xs[2]
    assert (xs[1] - xs[0]) / (xs[2] - xs[0]) == pytest.approx(0.25, abs=0.02)
    # Clicking the chart seeks there.
    box = view.page.locator("#chart").bounding_box()
    view.page.mouse.click(box["x"] + xs[1], box["y"] + box["height"] / 2)
    view.next_frame()
    assert view.js("window.flocknav.frame()") == 25


def expected_pixel(view: Opened, x: float, y: float) -> tuple[float, float]:
    """Where the 2D view puts a point of the box: it fits [0, L]^2 with a 4% margin, centred."""
    box = view.page.locator("#view").bounding_box()
    w, h = box["width"], box["height"]
    s = 0.92 * min(w, h) / BOX
    return w / 2 + (x - BOX / 2) * s, h / 2 - (y - BOX / 2) * s


def red_centre(image, px: float, py: float, r: int = 20) -> tuple[float, float] | None:
    """The centre of the alpha-red (#d62728) pixels within r of (px, py), or None."""
    rgb = np.asarray(image).astype(int)
    x0, y0 = max(round(px) - r, 0), max(round(py) - r, 0)
    patch = rgb[y0 : round(py) + r + 1, x0 : round(px) + r + 1]
    red = (patch[..., 0] > 180) & (patch[..., 1] < 90) & (patch[..., 2] < 90)
    if red.sum() < 10:
        return None
    ys, xs = np.nonzero(red)
    return x0 + xs.mean(), y0 + ys.mean()


def is_alpha_at(image, px: float, py: float) -> bool:
    """The alpha arrow is drawn at (px, py): its triangle's centroid is the drone's position."""
    centre = red_centre(image, px, py)
    return centre is not None and math.hypot(centre[0] - px, centre[1] - py) < 2.0


def test_a_screenshot_shows_the_alpha_drone_at_its_recorded_position(opened, align_nc,
                                                                      align_traj):  # fmt: skip
    view = opened(align_nc)
    x, y = align_traj.x[0, :, 0], align_traj.y[0, :, 0]
    assert align_traj.layer[0, 60, 0] == 1
    view.seek_with_slider(60)
    image = view.canvas_image()
    assert is_alpha_at(image, *expected_pixel(view, x[60], y[60]))
    # And not where it was 40 frames before (80 steps: 2.4 units away, or wrapped round).
    assert red_centre(image, *expected_pixel(view, x[20], y[20]), r=5) is None
    view.seek_with_slider(20)
    assert is_alpha_at(view.canvas_image(), *expected_pixel(view, x[20], y[20]))


def test_click_a_drone_to_follow_it_zoom_and_pan(opened, align_nc, align_traj):
    view = opened(align_nc)
    view.seek_with_slider(10)
    px, py = expected_pixel(view, align_traj.x[0, 10, 0], align_traj.y[0, 10, 0])
    box = view.page.locator("#view").bounding_box()
    view.page.mouse.click(box["x"] + px, box["y"] + py)
    view.next_frame()
    assert view.js("window.flocknav.followed()") == 0
    assert "Following drone 0 (alpha)" in view.page.inner_text("#follow-info")
    # Following keeps the drone at the centre while it plays on.
    view.seek_with_slider(50)
    centre = view.js("window.flocknav.view()")
    assert (centre["cx"], centre["cy"]) == pytest.approx(
        (align_traj.x[0, 50, 0], align_traj.y[0, 50, 0]), abs=1e-3)  # fmt: skip
    view.page.mouse.move(box["x"] + 200, box["y"] + 200)
    scale = centre["scale"]
    view.page.mouse.wheel(0, -400)
    view.page.wait_for_function(f"window.flocknav.view().scale > {scale * 1.5}")
    view.page.keyboard.press("Escape")
    view.next_frame()
    assert view.js("window.flocknav.followed()") == -1
    before = view.js("window.flocknav.view()")
    view.page.mouse.move(box["x"] + 300, box["y"] + 300)
    view.page.mouse.down()
    view.page.mouse.move(box["x"] + 360, box["y"] + 330, steps=4)
    view.page.mouse.up()
    after = view.js("window.flocknav.view()")
    assert after["cx"] < before["cx"] and after["cy"] > before["cy"]  # dragged right and down
    view.page.click("#follow-alpha")
    view.next_frame()
    assert view.js("window.flocknav.followed()") == 0


def test_a_flight_page_draws_its_path_and_obstacle(opened, flight_traj):
    view = opened(flight_traj)
    scene = view.page.inner_text("#scene-items")
    assert "path (waypoints)" in scene and "obstacle" in scene and "periodic" not in scene
    rgb = np.asarray(view.canvas_image()).astype(int)
    teal = (abs(rgb - [42, 157, 143]) < 25).all(axis=2)  # #2a9d8f
    grey = (abs(rgb[..., 0] - rgb[..., 1]) < 6) & (rgb[..., 0] > 180) & (rgb[..., 0] < 235)
    assert teal.sum() > 200 and grey.sum() > 500  # the dashed path, the shaded disc
    view.page.check("#trails")
    view.seek_with_slider(30)


def test_a_3d_page_rotates_when_dragged(opened, align_traj, tmp_path):
    view = opened(with_3d(align_traj, tmp_path / "three.nc"))
    assert view.js("window.flocknav.dims") == 3
    view.seek_with_slider(30)
    before_cam = view.js("window.flocknav.camera()")
    before = np.asarray(view.canvas_image()).astype(int)
    box = view.page.locator("#view").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    view.page.mouse.move(cx, cy)
    view.page.mouse.down()
    view.page.mouse.move(cx + 150, cy + 40, steps=6)
    view.page.mouse.up()
    view.next_frame()
    after_cam = view.js("window.flocknav.camera()")
    assert after_cam["yaw"] == pytest.approx(before_cam["yaw"] + 1.5, abs=0.05)
    assert after_cam["pitch"] == pytest.approx(before_cam["pitch"] + 0.4, abs=0.05)
    after = np.asarray(view.canvas_image()).astype(int)
    changed = (abs(after - before).sum(axis=2) > 60).mean()
    assert changed > 0.005, changed  # the cube and the drones moved on screen
    assert view.js("window.flocknav.frame()") == 30  # rotating is not seeking
    view.page.click("#play")
    view.page.wait_for_function("window.flocknav.frame() > 32")


def test_a_3d_runs_page_plays_with_trails(opened, tmp_path):
    """A page of a real 3D alignment run (flocknav align --dim 3): its drones in the cube."""
    trials = fn.run_trials(
        fn.AlignmentParams(agents=AGENTS, box=2.4, dim=3, elevation=0.4),
        fn.RunParams(threshold=None, max_steps=60, record_every=2),
        trials=1, seed=0, workers=1,
    )  # fmt: skip
    view = opened(Trajectory.from_trials(trials))
    assert view.js("[window.flocknav.dims, window.flocknav.frames]") == [3, 31]
    view.page.check("#trails")
    view.seek_with_slider(20)
    rgb = np.asarray(view.canvas_image()).astype(int)
    purple = (abs(rgb - [148, 103, 189]) < 30).all(axis=2)  # #9467bd: the gamma drones
    assert purple.sum() > 50
    view.page.click("#play")
    view.page.wait_for_function("window.flocknav.frame() > 22")


@pytest.mark.parametrize(
    ("params", "frames"),
    [
        ({"model": "vem"}, 1),  # no alpha drone, one frame
        ({"boundary": "open"}, 30),  # no box: the view fits the drones
    ],
    ids=["vem-one-frame", "open-plane"],
)
def test_pages_without_alpha_box_or_frames_to_play(opened, params, frames):
    model = params.pop("model", "wvem")
    trials = fn.run_trials(
        fn.AlignmentParams.for_model(model, agents=25, box=2.5, **params),
        fn.RunParams(threshold=None, max_steps=frames - 1, record_every=1),
        trials=1, seed=1, workers=1,
    )  # fmt: skip
    view = opened(Trajectory.from_trials(trials))
    assert view.page.is_disabled("#follow-alpha") == (model == "vem")
    view.page.click("#play")
    view.page.wait_for_function(f"window.flocknav.frame() === {frames - 1}")
    view.page.check("#trails")
    view.page.uncheck("#arrows")
    view.next_frame()
    assert view.counter().endswith(f"frame {frames} / {frames}")


def test_a_page_of_10000_drones_loads_and_plays(opened, tmp_path):
    view = opened(big_traj(), title="ten thousand")
    assert view.js("window.flocknav.drones") == 10_000
    view.page.select_option("#speed", "max")
    view.page.click("#play")
    view.page.wait_for_function("window.flocknav.frame() === 19 && !window.flocknav.playing()")
    assert view.counter() == "step 190 \u00b7 frame 20 / 20"
    assert view.js("window.flocknav.stats().draws") >= 20


EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "example-view.html"


def test_the_example_page_is_small_and_carries_the_current_player():
    # Regenerate it as docs/viewer.md says when the player changes.
    from importlib import resources

    text = EXAMPLE.read_text()
    assert EXAMPLE.stat().st_size < 1_000_000
    player = resources.files("flocknav.viewer").joinpath("player.js").read_text()
    assert player in text, "docs/example-view.html is stale: regenerate it (docs/viewer.md)"
    data = payload(EXAMPLE)
    assert data["kind"] == "align" and data["drones"] == 201


def test_the_example_page_plays(opened):
    view = opened(EXAMPLE)
    view.page.click("#play")
    view.page.wait_for_function("window.flocknav.frame() > 3")
