"""Animations of recorded runs: GIF (Pillow) or MP4 (ffmpeg from the imageio-ffmpeg wheel).

Each frame shows the drones coloured by layer, the step, the consistency
degree and the layer counts; a 3D recording is drawn as 3D arrows in the
cube, in a fixed view or one that turns once around the vertical axis over
the animation (``rotate``); a 3D flight's frames also show its obstacles and
path, in one view of the whole flight. Files are written to a temporary name and
renamed when complete, so a failed or interrupted render leaves nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from flocknav.files import atomic
from flocknav.metrics import layer_counts, layer_styles
from flocknav.params import check_int, check_real
from flocknav.trajectory import Trajectory

FORMATS = (".gif", ".mp4")

# The frame rates each writer can honour. A GIF stores each frame's delay in
# centiseconds as a 16-bit number: 10 ms to 655.35 s, so 100 fps at most (a
# shorter delay is stored as 0, which viewers replace by their own) and a
# little over 0.0015 fps at least. ffmpeg takes the rate as a fraction
# (denominator <= 10^6) and stops muxing below about 1e-4 fps; 1000 fps is a
# generous top for any player.
FPS = {".gif": (0.002, 100.0), ".mp4": (0.001, 1000.0)}


def check_output(out: Path, fps: float, stride: int) -> None:
    """Refuse an unknown extension, an fps its writer cannot honour (:data:`FPS`)
    or stride < 1, before any work."""
    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"output: got {str(out)!r}, must end in {' or '.join(FORMATS)}")
    check_real("fps", fps, gt=0.0, limit=None)  # its own range follows
    lo, hi = FPS[suffix]
    if not lo <= fps <= hi:
        raise ValueError(
            f"fps: got {fps!r}, must be from {lo:g} to {hi:g} for {suffix} output "
            f"({'; '.join(f'{k}: {a:g} to {b:g}' for k, (a, b) in FPS.items())})"
        )
    check_int("stride", stride, minimum=1)


def _frame_consistency(headings: np.ndarray, layers: np.ndarray, reference: float | None) -> float:
    from flocknav.metrics import consistency_degree

    alpha = layers == 1
    if reference is None and alpha.any():  # flights: the alpha drones' mean heading
        a = headings[alpha]
        reference = float(np.arctan2(np.sin(a).sum(), np.cos(a).sum()))
    return consistency_degree(headings, reference, alpha=alpha)


def animate(
    traj: Trajectory,
    out: str | Path,
    *,
    trial: int = 0,
    stride: int = 1,
    fps: float = 20.0,
    progress: Callable[[int], None] | None = None,
    rotate: bool = False,
) -> int:
    """Render one trial of ``traj`` to ``out`` (.gif or .mp4); returns the number of frames.

    Every ``stride``-th recorded snapshot becomes a frame, shown at ``fps``
    frames per second; ``progress(done)`` is called after each frame. A 3D
    recording is drawn in 3D; ``rotate`` turns its view once around the
    vertical axis over the animation (else the view is fixed).
    ``ValueError`` before any work for a bad output, fps or stride (see
    :func:`check_output`), an unknown trial or one with no snapshot, or
    ``rotate`` with a 2D recording.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from flocknav.plots import snapshot

    out = Path(out)
    check_output(out, fps, stride)
    check_rotate(traj, rotate)
    picks = list(range(0, traj.check_trial(trial), stride))
    if traj.dim == 3:
        return _animate3d(traj, out, trial, picks, fps, progress, rotate)
    i = traj._index(trial)
    reference = traj.reference()
    box = traj.box
    x, y = traj.x[i], traj.y[i]
    hops = traj.hops
    names = [name for name, _ in layer_styles(hops).values()]
    fig, ax = plt.subplots(figsize=(6, 6), dpi=80)
    try:
        with atomic(out) as tmp, _Writer(tmp, fps) as write:
            for n, s in enumerate(picks):
                ax.clear()
                pos = np.column_stack([x[s], y[s]])
                snapshot(pos, traj.heading[i, s], traj.layer[i, s], box=box, ax=ax, hops=hops)
                if box is None:  # a fixed view of the whole flight
                    ax.set_xlim(np.nanmin(x) - 0.5, np.nanmax(x) + 0.5)
                    ax.set_ylim(np.nanmin(y) - 0.5, np.nanmax(y) + 0.5)
                counts = layer_counts(traj.layer[i, s], hops)
                deg = _frame_consistency(traj.heading[i, s], traj.layer[i, s], reference)
                ax.text(
                    0.02, 0.98,
                    f"step {int(traj.steps[s])}\nDeg = {deg:.4f}\n"
                    "  ".join(f"{name} {c}" for name, c in zip(names, counts, strict=True)),
                    transform=ax.transAxes, va="top", fontsize="small", family="monospace",
                    bbox={"facecolor": "white", "alpha": 0.8, "lw": 0},
                )  # fmt: skip
                fig.canvas.draw()
                write(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())  # type: ignore[attr-defined]
                if progress:
                    progress(n + 1)
    finally:
        plt.close(fig)
    return len(picks)


def check_rotate(traj: Trajectory, rotate: bool) -> None:
    """Refuse ``rotate`` for a 2D recording (only a 3D view turns)."""
    if rotate and traj.dim == 2:
        raise ValueError("rotate: the recording is 2D; only a 3D recording's view can rotate")


def _caption(step: int, deg: float, counts: np.ndarray, names: list[str]) -> str:
    return f"step {step}\nDeg = {deg:.4f}\n" + "  ".join(
        f"{name} {c}" for name, c in zip(names, counts, strict=True)
    )


def _animate3d(
    traj: Trajectory,
    out: Path,
    trial: int,
    picks: list[int],
    fps: float,
    progress: Callable[[int], None] | None,
    rotate: bool,
) -> int:
    """:func:`animate` of a 3D recording: 3D arrows in a fixed or turning view (a flight's
    with its obstacles and path); Deg against :meth:`Trajectory.reference_vector`."""
    import matplotlib.pyplot as plt

    from flocknav.plots import VIEW_3D, quiver3d, scene_limits3
    from flocknav.state import consistency_3d

    i = traj._index(trial)
    pos, e = traj.positions(trial), traj.directions(trial)
    path, obstacles = None, ()
    if traj.kind != "align":
        from flocknav.scenarios.serialise import scenario_from_dict

        scenario = scenario_from_dict(traj.config["scenario"])
        path, obstacles = scenario.path, scenario.obstacles
    limits = scene_limits3(pos, traj.box, path, obstacles)  # one view for the whole run
    reference = traj.reference_vector()
    hops = traj.hops
    names = [name for name, _ in layer_styles(hops).values()]
    fig = plt.figure(figsize=(6.5, 6.5), dpi=80)
    ax: Any = fig.add_subplot(projection="3d")
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.02, top=1.0)
    try:
        with atomic(out) as tmp, _Writer(tmp, fps) as write:
            for n, s in enumerate(picks):
                ax.clear()
                lay = traj.layer[i, s]
                quiver3d(pos[s], e[s], lay, box=traj.box, hops=hops, limits=limits,
                         obstacles=obstacles, path=path, ax=ax)  # fmt: skip
                turn = 360.0 * n / len(picks) if rotate else 0.0
                ax.view_init(elev=VIEW_3D[0], azim=VIEW_3D[1] + turn)
                deg = consistency_3d(e[s], reference, lay == 1)
                ax.text2D(
                    0.02, 0.02, _caption(int(traj.steps[s]), deg, layer_counts(lay, hops), names),
                    transform=ax.transAxes, va="bottom", fontsize="small", family="monospace",
                    bbox={"facecolor": "white", "alpha": 0.8, "lw": 0},
                )  # fmt: skip
                fig.canvas.draw()
                write(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())  # type: ignore[attr-defined]
                if progress:
                    progress(n + 1)
    finally:
        plt.close(fig)
    return len(picks)


def check_mp4(path: Path) -> None:
    """Raise ``OSError`` unless ``path`` is a whole MP4 file: top-level boxes that fill
    it exactly, among them ``moov`` (which ffmpeg writes last) and ``mdat``."""
    size = path.stat().st_size
    seen: set[bytes] = set()
    with path.open("rb") as fh:
        at = 0
        while at < size:
            fh.seek(at)
            head = fh.read(16)
            if len(head) < 8:
                break
            length, kind = int.from_bytes(head[:4], "big"), head[4:8]
            if length == 1 and len(head) == 16:  # a 64-bit size
                length = int.from_bytes(head[8:16], "big")
            elif length == 0:  # to the end of the file
                length = size - at
            if length < 8:
                break
            seen.add(kind)
            at += length
    if at != size or not {b"moov", b"mdat"} <= seen:
        raise OSError(f"ffmpeg did not finish the video ({size} bytes, incomplete: is the disk "
                      "full?)")  # fmt: skip


class _Writer:
    """Frames to a GIF (Pillow, via imageio) or an MP4 (imageio-ffmpeg's ffmpeg)."""

    def __init__(self, path: Path, fps: float) -> None:
        self.path = path
        self.fps = fps
        self.frames: list[np.ndarray] = []
        self.ffmpeg: Any = None

    def __enter__(self) -> Callable[[np.ndarray], None]:
        return self.add

    def add(self, frame: np.ndarray) -> None:
        if self.path.suffix.lower() == ".gif":
            self.frames.append(frame)
            return
        if self.ffmpeg is None:
            import imageio_ffmpeg

            h, w = frame.shape[:2]
            self.ffmpeg = imageio_ffmpeg.write_frames(
                str(self.path), (w, h), fps=self.fps, macro_block_size=1,
                output_params=["-loglevel", "error"],
            )  # fmt: skip
            self.ffmpeg.send(None)
        self.ffmpeg.send(np.ascontiguousarray(frame))

    def __exit__(self, *exc: object) -> None:
        if self.ffmpeg is not None:
            self.ffmpeg.close()
            if exc[0] is None:  # (ffmpeg's own failure, a full disk, is not raised)
                check_mp4(self.path)
        elif self.frames and exc[0] is None:
            import imageio.v3 as iio

            # Encoded in memory, then written: a full disk is then a plain OSError
            # (Pillow's writer, failing on the file, fails again when collected).
            data = iio.imwrite("<bytes>", np.stack(self.frames), extension=".gif",
                               duration=1000.0 / self.fps, loop=0)  # fmt: skip
            self.path.write_bytes(data)
