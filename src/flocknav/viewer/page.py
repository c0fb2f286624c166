"""One self-contained HTML page of a run: the player (hand-written JS) and its frames inline.

The frames travel as base64 typed arrays inside a ``<script
type="application/json">`` block: positions quantised to uint16 over the
box (or the bounding box in the open plane), unit headings to int8 per
component, colour codes as uint8, steps as float64, Deg and phi as float32.
That is 7 bytes per drone and frame in 2D (10 in 3D), 4/3 of that in base64.
The page needs no network and no library.
"""

from __future__ import annotations

import base64
import functools
import html
import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flocknav.files import atomic
from flocknav.params import check_int, check_real
from flocknav.viewer.frames import Frames, build, layer_colouring, load, picks

if TYPE_CHECKING:
    from flocknav.trajectory import Trajectory

SUFFIXES = (".html", ".htm")
FORMAT = 1  # the payload's format version (docs/viewer.md)
MEGABYTE = 1_000_000


@dataclass(frozen=True)
class ViewOptions:
    """What goes on a page, checked when made.

    Attributes:
        trial: which trial of the recording.
        every: keep every ``every``-th recorded snapshot.
        max_frames: at most this many frames (the first ones); None: all.
        title: the page's title; None: one made from the run.
        max_size: refuse a page over this many megabytes (10^6 bytes).
    """

    trial: int = 0
    every: int = 1
    max_frames: int | None = None
    title: str | None = None
    max_size: float = 100.0

    def __post_init__(self) -> None:
        check_int("trial", self.trial, minimum=0)
        check_int("every", self.every, minimum=1)
        if self.max_frames is not None:
            check_int("max_frames", self.max_frames, minimum=1)
        if self.title is not None and (
            not isinstance(self.title, str) or len(self.title) > 200 or "\n" in self.title
        ):
            raise ValueError(
                f"title: got {self.title!r:.60}, must be one line of at most 200 characters"
            )
        check_real("max_size", self.max_size, gt=0.0, limit=1e6)


class PageTooLargeError(ValueError):
    """A page over ``max_size``: says how large, and which options would shrink it."""

    def __init__(self, size: int, frames: int, drones: int, options: ViewOptions, fit: int,
                 snapshots: int) -> None:  # fmt: skip
        self.size, self.frames, self.drones, self.fit = size, frames, drones, fit
        self.options, self.snapshots = options, snapshots
        super().__init__(self.message(cli=False))

    def message(self, cli: bool) -> str:
        """The one-line refusal, naming the options as the CLI (``--every``) or the API does."""

        def name(option: str, value: Any = None) -> str:
            flag = f"--{option.replace('_', '-')}" if cli else option
            return flag if value is None else f"{flag} {value}" if cli else f"{flag}={value}"

        head = (
            f"max_size: the page of trial {self.options.trial} would be "
            f"{self.size / MEGABYTE:.3g} MB ({self.frames} frames x {self.drones} drones), "
            f"over the limit of {self.options.max_size:g} MB"
        )
        if self.fit < 1:
            return f"{head}; even one frame does not fit: raise {name('max_size')}"
        every = max(self.options.every + 1, -(-self.snapshots // self.fit))
        return (
            f"{head}; shrink it with {name('every', every)} or {name('max_frames', self.fit)}, "
            f"or raise {name('max_size')}"
        )


def check_output(out: str | Path, name: str = "output") -> Path:
    """The page's path, refused unless it ends in .html or .htm."""
    path = Path(out)
    if path.suffix.lower() not in SUFFIXES:
        raise ValueError(f"{name}: got {str(path)!r}, must end in .html or .htm")
    return path


def check_run_page(
    frames: int, drones: int, every_option: str, max_size: float = 100.0, dims: int = 2
) -> None:
    """Refuse, before a run, a ``--view`` page whose largest possible size is over ``max_size``.

    ``frames`` is the most snapshots trial 0 can record (max_steps // record_every + 1);
    ``dims`` 3 for a 3D run.
    """
    size = page_size(frames, drones, dims, len(b"".join(_shell(""))) + 4096)
    if size > max_size * MEGABYTE:
        raise ValueError(
            f"view: the page of trial 0 could be up to {size / MEGABYTE:.3g} MB ({frames} "
            f"snapshots x {drones} drones), over the limit of {max_size:g} MB; raise "
            f"{every_option} or lower --max-steps, or --record FILE.nc and then flocknav view "
            "with --every or --max-frames"
        )


def write_view(
    source: Trajectory | str | Path,
    out: str | Path,
    *,
    trial: int = 0,
    every: int = 1,
    max_frames: int | None = None,
    title: str | None = None,
    max_size: float = 100.0,
) -> Page:
    """Write one trial of a recording as a self-contained HTML player; returns what it wrote.

    ``source`` is a :class:`~flocknav.trajectory.Trajectory` or a ``.nc``
    file written by ``--record``. Every ``every``-th snapshot becomes a frame,
    the first ``max_frames`` of them. ``ValueError`` before any work for a
    bad option or output, an unknown trial, or a page over ``max_size``
    megabytes (:class:`PageTooLargeError`, naming the options that would shrink it).

    >>> import tempfile, flocknav as fn
    >>> from flocknav.trajectory import Trajectory
    >>> trials = fn.run_trials(fn.AlignmentParams(agents=20, box=2.2),
    ...                        fn.RunParams(record_every=5), trials=1, seed=0, workers=1)
    >>> page = write_view(Trajectory.from_trials(trials), Path(tempfile.mkdtemp()) / "r.html")
    >>> page.drones, page.size < 200_000
    (20, True)
    """
    options = ViewOptions(trial, every, max_frames, title, max_size)
    path = check_output(out)
    traj, z, elevation = load(source)
    snapshots = traj.check_trial(options.trial)
    chosen = picks(snapshots, options.every, options.max_frames)
    n, dims = int(traj.x.shape[2]), 2 if z is None else 3
    fixed = _fixed_size(traj, options, dims)
    size = page_size(len(chosen), n, dims, fixed)
    if size > options.max_size * MEGABYTE:
        per_frame = page_size(2, n, dims, 0) - page_size(1, n, dims, 0)
        room = options.max_size * MEGABYTE - page_size(0, n, dims, fixed)
        fit = int(room // per_frame) if room > 0 else 0
        while fit > 0 and page_size(fit, n, dims, 0) > room:
            fit -= 1
        raise PageTooLargeError(size, len(chosen), n, options, fit, snapshots)
    frames = build(traj, chosen, options.trial, snapshots, z, elevation)
    text = render(frames, options, _title(traj, options))
    with atomic(path) as tmp:
        tmp.write_bytes(text)
    return Page(path, frames.count, frames.drones, frames.dims, len(text), options.trial)


@dataclass(frozen=True)
class Page:
    """A written page: where, how many frames of how many drones, its size in bytes."""

    path: Path
    frames: int
    drones: int
    dims: int
    size: int
    trial: int


def _title(traj: Trajectory, options: ViewOptions) -> str:
    if options.title is not None:
        return options.title
    from flocknav.viewer.frames import _model

    what = f"{_model(traj)} " if traj.kind == "align" else ""
    return f"flocknav {traj.kind}: {what}N = {traj.x.shape[2]}, trial {options.trial}"


def _b64_len(nbytes: int) -> int:
    return 4 * ((nbytes + 2) // 3)


def page_size(frames: int, drones: int, dims: int, fixed: int) -> int:
    """The page's size in bytes: ``fixed`` (player and metadata) plus the arrays in base64."""
    per = drones * frames
    arrays = (per * dims * 2, per * dims, per, frames * 8, frames * 4, frames * 4)
    return fixed + sum(_b64_len(b) for b in arrays)


def _fixed_size(traj: Trajectory, options: ViewOptions, dims: int) -> int:
    """The size of the page without its arrays (as :func:`render` makes it)."""
    head, tail = _shell(_title(traj, options))
    meta = _meta_text(
        _meta(
            traj.kind,
            _title(traj, options),
            0,
            int(traj.x.shape[2]),
            dims,
            [0.0] * dims,
            [1.0] * dims,
            traj.box,
            traj.config.get("scenario"),
            {},
            -1,
            options,
            {"layer": ""},
        )
    )
    # The numbers (frames, bounds, alpha, meta) take at most this many more bytes.
    return len(head) + len(tail) + len(meta.encode()) + 400


def _encode(array: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(array).tobytes()).decode("ascii")


def bounds(frames: Frames) -> tuple[np.ndarray, np.ndarray]:
    """Per axis, the range positions are quantised over: [0, L] in the box (z too, in 3D,
    widened to the drones' range if it leaves it), else min to max; a 3D flight's in open
    space also takes in its waypoints, spheres and cylinders' discs (the scene the page's
    orbit view fits and clips half-spaces and cylinders to: :func:`scene_bounds3`)."""
    pos = frames.positions
    lo = pos.min(axis=(0, 1)).astype(np.float64)
    hi = pos.max(axis=(0, 1)).astype(np.float64)
    if frames.dims == 3 and frames.box is None and frames.scenario is not None:
        lo, hi = scene_bounds3(lo, hi, frames.scenario)
    if frames.box is not None:
        lo[:2], hi[:2] = 0.0, frames.box
        if frames.dims == 3:  # the cube [0, L]^3 (a z outside it widens the range)
            lo[2], hi[2] = min(lo[2], 0.0), max(hi[2], frames.box)
    same = hi - lo <= 1e-12 * np.maximum(1.0, np.abs(lo))
    hi[same] = lo[same] + 1.0
    return lo, hi


def scene_bounds3(
    lo: np.ndarray, hi: np.ndarray, scenario: dict[str, Any]
) -> tuple[np.ndarray, np.ndarray]:
    """The drones' range ``[lo, hi]`` widened to a 3D flight's scene: its waypoints, each
    sphere, each cylinder's disc (along x and y: it is unbounded along z), and the plane of
    a half-space square to an axis when it lies within one span of the range (its point
    kept in sight, as the 2D view does); then 5 % of the largest span each side."""
    lo, hi = lo.astype(np.float64), hi.astype(np.float64)
    points: list[np.ndarray] = []
    path = scenario.get("path") or {}
    if path.get("type") == "waypoints":
        points += [np.asarray(w, dtype=float) for w in path["points"]]
    span = float(max(hi - lo))
    for o in scenario.get("obstacles", []):
        if o.get("type") == "sphere":
            c, r = np.asarray(o["center"], dtype=float), float(o["radius"])
            points += [c - r, c + r]
        elif o.get("type") == "cylinder":
            (x, y), r = o["center_xy"], float(o["radius"])
            points += [np.array([x - r, y - r, np.nan]), np.array([x + r, y + r, np.nan])]
        elif o.get("type") == "half_space":
            n, q = np.asarray(o["normal"], dtype=float), np.asarray(o["point"], dtype=float)
            a = int(np.argmax(np.abs(n)))
            if abs(n[a]) > 1.0 - 1e-9 and lo[a] - span <= q[a] <= hi[a] + span:
                points.append(np.where(np.arange(3) == a, q[a], np.nan))
    for p in points:
        lo, hi = np.fmin(lo, p), np.fmax(hi, p)  # (NaN: no bound on that axis)
    pad = 0.05 * float(max(hi - lo))
    return lo - pad, hi + pad


def quantise(frames: Frames) -> dict[str, np.ndarray]:
    """The typed arrays of a page (little-endian, as the browser reads them)."""
    lo, hi = bounds(frames)
    q = np.rint((frames.positions - lo) / (hi - lo) * 65535.0)
    arrays = {
        "positions": np.clip(q, 0, 65535).astype("<u2"),
        "directions": np.clip(np.rint(frames.directions * 127.0), -127, 127).astype(np.int8),
        "steps": frames.steps.astype("<f8"),
        "deg": frames.deg.astype("<f4"),
        "phi": frames.phi.astype("<f4"),
    }
    for name, codes in frames.colourings.items():
        arrays[f"colour:{name}"] = codes.astype(np.uint8)
    return arrays


def _meta(
    kind: str,
    title: str,
    count: int,
    drones: int,
    dims: int,
    lo: list[float],
    hi: list[float],
    box: float | None,
    scenario: dict[str, Any] | None,
    facts: dict[str, Any],
    alpha: int,
    options: ViewOptions,
    colours: dict[str, str],
) -> dict[str, Any]:
    colourings = []
    for name, data in colours.items():
        spec = (layer_colouring(int(facts.get("hops", 2))) if name == "layer"
                else {"name": name, "codes": {}})  # fmt: skip
        colourings.append({**spec, "data": data})
    drawn = None
    if scenario is not None:
        drawn = {"path": scenario.get("path"), "obstacles": scenario.get("obstacles", [])}
        # Keys sorted: a Trajectory and its file (config written sorted) give the same page.
        drawn = json.loads(json.dumps(drawn, sort_keys=True))
    return {
        "format": FORMAT,
        "title": title,
        "kind": kind,
        "frames": count,
        "drones": drones,
        "dims": dims,
        "lo": lo,
        "hi": hi,
        "box": box,
        "scenario": drawn,
        "facts": facts,
        "alpha": alpha,
        "every": options.every,
        "colourings": colourings,
    }


def _meta_text(meta: dict[str, Any]) -> str:
    # Inside a script block, "</script" ends it and "<!--" changes how it is
    # parsed: "<", ">" and "&" (only ever inside JSON strings) become \u
    # escapes, which JSON reads back as the same characters.
    text = json.dumps(meta, ensure_ascii=True, separators=(",", ":"), allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


@functools.cache
def _asset(name: str) -> str:
    return resources.files("flocknav.viewer").joinpath(name).read_text(encoding="utf-8")


def _shell(title: str) -> tuple[bytes, bytes]:
    """The page before and after its data block (the template split at its data marker)."""
    head, _, tail = _asset("page.html").partition("FLOCKNAV_DATA")
    head = head.replace("/*FLOCKNAV_CSS*/", _asset("player.css"))
    head = head.replace("FLOCKNAV_TITLE", html.escape(title))
    tail = tail.replace("/*FLOCKNAV_JS*/", _asset("player.js"))
    return head.encode("utf-8"), tail.encode("utf-8")


def render(frames: Frames, options: ViewOptions, title: str) -> bytes:
    """The whole page, as bytes (UTF-8)."""
    arrays = quantise(frames)
    lo, hi = bounds(frames)
    first = frames.colourings["layer"][0] if frames.count else np.zeros(0)
    alpha = int(np.flatnonzero(first == 1)[0]) if (first == 1).any() else -1
    facts = {k: v for k, v in frames.meta.items() if v is not None}
    if frames.snapshots:
        facts["snapshots"] = frames.snapshots
    meta = _meta(
        frames.kind, title, frames.count, frames.drones, frames.dims,
        [float(v) for v in lo], [float(v) for v in hi], frames.box, frames.scenario, facts,
        alpha, options, {name: "" for name in frames.colourings},
    )  # fmt: skip
    for entry in meta["colourings"]:
        entry["data"] = _encode(arrays[f"colour:{entry['name']}"])
    for name in ("positions", "directions", "steps", "deg", "phi"):
        meta[name] = _encode(arrays[name])
    _check_finite(meta)
    head, tail = _shell(title)
    return head + _meta_text(meta).encode("ascii") + tail


def _check_finite(meta: dict[str, Any]) -> None:
    for key in ("lo", "hi"):
        if not all(math.isfinite(v) for v in meta[key]):
            raise ValueError(f"positions: the bounds {meta[key]} are not finite")
