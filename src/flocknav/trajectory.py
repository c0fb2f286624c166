"""Recorded runs as arrays and netCDF files (dimensions trial, step, drone).

A :class:`Trajectory` holds the snapshots of one or many trials of a run,
with what is needed to draw or animate them later without rerunning: the
parameters, the seed and the whole configuration (as JSON). Trials that
stopped early are padded with NaN positions and headings and layer 0.

A 3D alignment run (``AlignmentParams.dim == 3``) has the same variables and
dimensions plus ``z``, ``elevation`` (with ``heading`` the azimuth) and the
unit heading's components ``ex, ey, ez`` (docs/3d.md, "Outputs"); so has a
3D flight's (``FlockingParams.dim == 3``), with the flags and ``following``
of a 2D flight and its 3D scenario (path and obstacles) in ``config``
(docs/3d.md, "3D flight outputs").

>>> import flocknav as fn
>>> trials = fn.run_trials(fn.AlignmentParams(agents=20, box=2.2),
...                        fn.RunParams(record_every=5), trials=2, seed=0, workers=1)
>>> traj = Trajectory.from_trials(trials)
>>> traj.x.shape[:1], traj.x.shape[2]
((2,), 20)
"""

from __future__ import annotations

import json
import numbers
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flocknav.files import atomic
from flocknav.space import heading_vector

if TYPE_CHECKING:
    import xarray as xr

    from flocknav.navigation import Flights
    from flocknav.simulate import Recording, Trials

KINDS = ("align", "navigate", "avoid")
VARIABLES = ("x", "y", "heading", "layer", "flags")
# The variables a 3D recording adds: z, the heading's elevation (``heading`` is
# then its azimuth) and the unit heading's components.
VARIABLES_3D = ("z", "elevation", "ex", "ey", "ez")
# How far a 3D file's ex, ey, ez may be from a unit vector, and from the vector
# of its azimuth and elevation.
UNIT_TOLERANCE = 1e-6
# No run's drone goes farther than this (starts and speeds are at most 1e100,
# steps at most 2^63), and the figures' squared distances stay finite below it.
MAX_POSITION = 1e150


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Snapshots of T trials at S recorded steps of N drones.

    Attributes:
        kind: ``align``, ``navigate`` or ``avoid``.
        steps: int64 (S,), the recorded step numbers.
        x, y, heading: float64 (T, S, N); NaN after a trial's last step.
        layer, flags: int8 (T, S, N): 1 alpha, 2 beta, 3 gamma (in a hop
            hierarchy of depth H, 1 + the hop count, 1 to H + 1; 0 after
            the end); scenario flags s_i of eq. 13 (0 for alignment runs).
        trials: int64 (T,), each trial's stream index; last_step: int64 (T,).
        following: bool (T, N) for flights (the informed drone's group at
            the end), else None.
        seed: the root seed.
        config: everything needed to redraw the run, JSON-serialisable:
            ``params`` (the model's parameters) and, for alignment runs,
            ``run``, for flights, ``scenario``.
        z, elevation, ex, ey, ez: float64 (T, S, N) in 3D, else None: the
            height, the heading's elevation above the x-y plane (``heading``
            is its azimuth) and the unit heading
            ``(cos el cos az, cos el sin az, sin el)``.
    """

    kind: str
    steps: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    layer: np.ndarray
    flags: np.ndarray
    trials: np.ndarray
    last_step: np.ndarray
    seed: int
    config: dict[str, Any]
    following: np.ndarray | None = None
    z: np.ndarray | None = None
    elevation: np.ndarray | None = None
    ex: np.ndarray | None = None
    ey: np.ndarray | None = None
    ez: np.ndarray | None = None

    @property
    def params(self) -> dict[str, Any]:
        return dict(self.config["params"])

    @property
    def dim(self) -> int:
        """3 for a 3D recording (it has ``z``), else 2."""
        return 2 if self.z is None else 3

    def positions(self, trial: int = 0) -> np.ndarray:
        """The recorded positions of one trial, (k, N, 2) or (k, N, 3), its padding excluded."""
        i, k = self._index(trial), self.frames(trial)
        axes = [self.x, self.y] + ([] if self.z is None else [self.z])
        return np.stack([a[i, :k] for a in axes], axis=-1)

    def directions(self, trial: int = 0) -> np.ndarray:
        """The unit headings of one trial, (k, N, 2) (cos, sin) or (k, N, 3) (ex, ey, ez)."""
        i, k = self._index(trial), self.frames(trial)
        if self.ex is None or self.ey is None or self.ez is None:
            theta = self.heading[i, :k]
            return np.stack([np.cos(theta), np.sin(theta)], axis=-1)
        return np.stack([self.ex[i, :k], self.ey[i, :k], self.ez[i, :k]], axis=-1)

    @property
    def hops(self) -> int:
        """The hop hierarchy's depth H (2 for WVEM and files older than hops)."""
        return int(self.params.get("hops", 2))

    @property
    def box(self) -> float | None:
        """Side of the periodic box, None in the open plane."""
        p = self.params
        if p.get("boundary") == "periodic":
            return float(p["box"])
        return None

    @classmethod
    def from_trials(cls, trials: Trials) -> Trajectory:
        """From alignment trials run with ``RunParams(record_every=m)``."""
        recordings = [r.recording for r in trials.results]
        if any(r is None for r in recordings):
            raise ValueError("trials: were run without record_every; nothing was recorded")
        config = {"params": asdict(trials.params), "run": asdict(trials.run)}
        return cls._stack("align", [r for r in recordings if r is not None], trials, config, None)

    @classmethod
    def from_flights(cls, flights: Flights, kind: str = "navigate") -> Trajectory:
        """From flights run with ``record_every > 0``."""
        from flocknav.scenarios.serialise import scenario_to_dict

        recordings = [r.recording for r in flights.results]
        if any(r is None for r in recordings):
            raise ValueError("flights: were run without record_every; nothing was recorded")
        config = {"params": asdict(flights.params), "scenario": scenario_to_dict(flights.scenario)}
        following = np.array([r.following for r in flights.results], dtype=bool)
        return cls._stack(
            kind, [r for r in recordings if r is not None], flights, config, following
        )

    @classmethod
    def _stack(
        cls,
        kind: str,
        recordings: list[Recording],
        batch: Any,
        config: dict[str, Any],
        following: np.ndarray | None,
    ) -> Trajectory:
        longest = max(recordings, key=lambda r: r.steps.size)
        t, s, n = len(recordings), longest.steps.size, longest.headings.shape[1]
        three_d = longest.positions.shape[-1] == 3
        names = ("x", "y", "heading") + (VARIABLES_3D if three_d else ())
        data = {name: np.full((t, s, n), np.nan) for name in names}
        layer = np.zeros((t, s, n), np.int8)
        flags = np.zeros((t, s, n), np.int8)
        for i, rec in enumerate(recordings):
            k = rec.steps.size
            data["x"][i, :k] = rec.positions[..., 0]
            data["y"][i, :k] = rec.positions[..., 1]
            if three_d:
                e = rec.headings
                data["z"][i, :k] = rec.positions[..., 2]
                for a, name in enumerate(("ex", "ey", "ez")):
                    data[name][i, :k] = e[..., a]
                data["heading"][i, :k] = np.arctan2(e[..., 1], e[..., 0])
                data["elevation"][i, :k] = np.arctan2(e[..., 2], np.hypot(e[..., 0], e[..., 1]))
            else:
                data["heading"][i, :k] = rec.headings
            layer[i, :k] = rec.layers
            if rec.flags is not None:
                flags[i, :k] = rec.flags
        results = batch.results
        return cls(
            kind=kind,
            steps=longest.steps.astype(np.int64),
            layer=layer,
            flags=flags,
            trials=np.array([r.trial for r in results], dtype=np.int64),
            last_step=np.array([r.steps for r in results], dtype=np.int64),
            seed=int(batch.seed),
            config=json.loads(json.dumps(config)),
            following=following,
            **data,
        )

    def to_xarray(self) -> xr.Dataset:
        """An xarray Dataset with dimensions (trial, step, drone)."""
        import xarray as xr

        dims = ("trial", "step", "drone")
        names: tuple[str, ...] = VARIABLES
        if self.z is not None:  # 3D: x, y, z, heading, elevation, ex, ey, ez, layer, flags
            names = ("x", "y", "z", "heading", "elevation", "ex", "ey", "ez", "layer", "flags")
        data: dict[str, Any] = {name: (dims, getattr(self, name)) for name in names}
        data["last_step"] = (("trial",), self.last_step)
        if self.following is not None:
            data["following"] = (("trial", "drone"), self.following.astype(np.int8))
        attrs: dict[str, Any] = {"kind": self.kind, "seed": self.seed}
        for name, value in self.params.items():
            if value is None:
                continue
            attrs[name] = int(value) if isinstance(value, bool) else value
        attrs["config"] = json.dumps(self.config, sort_keys=True)
        from flocknav import __version__

        attrs["flocknav_version"] = __version__
        return xr.Dataset(
            data,
            coords={
                "trial": self.trials,
                "step": self.steps,
                "drone": np.arange(self.x.shape[2]),
            },
            attrs=attrs,
        )

    def write(self, path: str | Path) -> Path:
        """Write a netCDF file (atomically: no partial file is ever left)."""
        path = Path(path)
        if path.suffix.lower() != ".nc":
            raise ValueError(f"record: got {str(path)!r}, must end in .nc (netCDF)")
        data = self.to_xarray()
        check_disk_space("record", path, data.nbytes)
        with atomic(path) as tmp:
            data.to_netcdf(tmp, engine="h5netcdf")
        return path

    @classmethod
    def read(cls, path: str | Path) -> Trajectory:
        """Read a file written by :meth:`write`, checked whole before anything is drawn.

        Everything is checked up front: the variables and their dimensions
        and dtypes, the attributes (``kind``, ``seed``, the JSON ``config``
        and the parameters in it), the sizes (at least one trial, step and
        drone; as many drones as ``agents``) and the values (every trial has
        its snapshots first and NaN padding after, layers 1 to 3, steps
        increasing). A 3D recording (config params ``dim`` 3) must also have
        ``z``, ``elevation``, ``ex``, ``ey``, ``ez``, finite exactly where its
        snapshots are, unit vectors matching the azimuth ``heading`` and the
        ``elevation`` (to :data:`UNIT_TOLERANCE`); a flight's scenario must be
        of the dimension of its params. Any problem, in a damaged
        file or a foreign one, is one ``ValueError`` line naming the file and
        what is wrong with it.
        """
        path = Path(path)
        return cls(**_parse(_load(path), repr(str(path))))

    def frames(self, trial: int = 0) -> int:
        """Number of recorded snapshots of one trial (its padding excluded)."""
        i = self._index(trial)
        return int(np.isfinite(self.heading[i, :, 0]).sum())

    def check_trial(self, trial: int = 0) -> int:
        """:meth:`frames` of one trial; ``ValueError`` if it is unknown or has none to draw."""
        k = self.frames(trial)
        if k == 0:
            raise ValueError(
                f"trial: got {trial}, which holds no recorded snapshot (all its headings are "
                "NaN); nothing to draw"
            )
        return k

    def _index(self, trial: int) -> int:
        where = np.flatnonzero(self.trials == trial)
        if where.size == 0:
            raise ValueError(f"trial: got {trial}, the file holds trials {self.trials.tolist()}")
        return int(where[0])

    def reference(self) -> float | None:
        """The reference heading of an alignment run (None for VEM); its azimuth in 3D."""
        p = self.params
        if self.kind != "align" or p.get("informed", 0) == 0:
            return None
        return float(p["reference"])

    def reference_vector(self) -> np.ndarray | None:
        """The unit ``e_d`` that Deg measures against in 3D, as the run's loop does: a 3D
        alignment run's demanded heading, a 3D flight's constant heading (None for VEM,
        a flight along waypoints, and in 2D)."""
        if self.dim == 2:
            return None
        if self.kind != "align":
            path = self.config["scenario"]["path"]
            if path.get("type") != "constant":
                return None
            az, el = float(path["heading"]), float(path.get("elevation", 0.0))
        else:
            demanded = self.reference()
            if demanded is None:
                return None
            az, el = demanded, float(self.params.get("elevation", 0.0))
        return np.array(heading_vector(az, el))


def consistency_series(traj: Trajectory, trial: int = 0) -> np.ndarray:
    """Deg (eq. 22) at each recorded step of one trial, from its headings.

    In 3D, Deg of docs/3d.md (the mean angle to ``e_d``, or to the normalised
    mean heading for VEM), as the trial loop computes it.
    """
    from flocknav.metrics import consistency_degree
    from flocknav.state import consistency_3d

    i = traj._index(trial)
    k = traj.frames(trial)
    alpha = traj.layer[i, :k] == 1
    if traj.dim == 3:
        e = traj.directions(trial)
        vec = traj.reference_vector()
        return np.array([consistency_3d(e[s], vec, alpha[s]) for s in range(k)])
    ref = traj.reference()
    return np.array([consistency_degree(traj.heading[i, s], ref, alpha=alpha[s]) for s in range(k)])


# What read() checks: each variable's dimensions and dtype kinds (following is optional).
DIMS = ("trial", "step", "drone")
_SHAPES: dict[str, tuple[tuple[str, ...], str]] = {
    "x": (DIMS, "f"),
    "y": (DIMS, "f"),
    "heading": (DIMS, "f"),
    "layer": (DIMS, "iu"),
    "flags": (DIMS, "iu"),
    "last_step": (("trial",), "iu"),
    "following": (("trial", "drone"), "iub"),
}
_DTYPES = {"f": "floating point", "iu": "integer", "iub": "integer or boolean"}
_INT64 = int(np.iinfo(np.int64).max)
# The JSON values a dataclass field of each annotation takes, and their names.
_JSON: dict[str, tuple[Callable[[Any], bool], str]] = {
    "int": (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
    "float": (lambda v: isinstance(v, int | float) and not isinstance(v, bool), "a number"),
    "str": (lambda v: isinstance(v, str), "a string"),
    "bool": (lambda v: isinstance(v, bool), "true or false"),
    "None": (lambda v: v is None, "null"),
    "tuple[float, ...]": (
        lambda v: isinstance(v, list) and all(_JSON["float"][0](w) for w in v),
        "a list of numbers",
    ),
}
# Parameter fields newer than the first recordings: a file without them reads
# with their defaults (the hierarchy of WVEM, the plane).
_NEWER_FIELDS = ("hops", "hop_weights", "dim", "elevation")


def recording_bytes(trials: int, frames: int, drones: int, dim: int = 2) -> float:
    """The data of a recording of ``trials`` x ``frames`` snapshots of ``drones`` (what
    ``to_xarray().nbytes`` gives): per drone and snapshot x, y, heading (3D: also z,
    elevation, ex, ey, ez) in float64, the layer and the flags; the coordinates, each
    trial's last step and a flight's ``following``."""
    per = (3 if dim == 2 else 8) * 8.0 + 2.0
    return (
        trials * frames * drones * per + 8.0 * (trials + frames + drones) + trials * (8.0 + drones)
    )


def check_disk_space(option: str, path: Path, data_bytes: float) -> None:
    """Refuse to write ``data_bytes`` (and a margin for the file's own structure) to
    ``path`` when its disk has less free: a netCDF writer that runs out of space part-way
    can crash the process, and would lose the file anyway."""
    import shutil

    from flocknav.resources import size_text

    needed = 1.05 * data_bytes + (1 << 16)  # (HDF5's own structure: some 20 kB, 4 %)
    above = path.absolute().parent
    while not above.exists():
        above = above.parent
    free = shutil.disk_usage(above).free
    if needed > free:
        raise ValueError(
            f"{option}: cannot write {str(path)!r}: it needs about {size_text(needed)}, and only "
            f"{size_text(free)} are free on the disk of {str(above)!r}"
        )


def _one_line(exc: BaseException) -> str:
    """An exception's message on one line (a KeyError's without its quotes)."""
    text = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
    line = " ".join(str(text).split()) or type(exc).__name__
    return line if len(line) <= 200 else line[:197] + "..."


def _show(value: Any) -> str:
    """A short one-line repr of a value read from a file."""
    if isinstance(value, np.generic):
        value = value.item()
    elif isinstance(value, np.ndarray):
        value = value.tolist()
    text = " ".join(repr(value).split())
    return text if len(text) <= 60 else text[:57] + "..."


def _ignore(_: Any) -> None:
    return None


def _load(path: Path) -> xr.Dataset:
    """The whole file in memory, or a ``ValueError`` naming it."""
    import sys
    import warnings

    import xarray as xr

    name = repr(str(path))
    if not path.is_file():
        kind = " (a folder)" if path.is_dir() else " (not a regular file)" if path.exists() else ""
        raise ValueError(f"trajectory: no file {name}{kind}")
    try:
        with path.open("rb") as fh:
            head = fh.read(4)
    except OSError as exc:
        raise ValueError(f"trajectory: cannot read {name} ({exc.strerror or exc})") from None
    if head in (b"CDF\x01", b"CDF\x02", b"CDF\x05"):  # classic, 64-bit offset, 64-bit data
        raise ValueError(
            f"trajectory: {name} is a netCDF-3 file; flocknav trajectories are netCDF-4 "
            "(HDF5), as written by --record"
        )
    ds: xr.Dataset | None = None
    problem = ""
    # A file h5py opens but h5netcdf then fails on leaves a half-built File
    # whose finaliser raises when the exception is dropped (at the end of the
    # except clause): silence that, it would print a traceback; and the
    # warnings of a foreign file's odd attributes.
    hook = sys.unraisablehook
    sys.unraisablehook = _ignore
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                with xr.open_dataset(path, engine="h5netcdf") as opened:
                    ds = opened.load()
            except Exception as exc:  # the engines raise many kinds of errors
                problem = _one_line(exc)
    finally:
        sys.unraisablehook = hook
    if ds is None:
        raise ValueError(f"trajectory: {name} is not a netCDF file ({problem})")
    return ds


def _parse(ds: xr.Dataset, name: str) -> dict[str, Any]:
    """The fields of a Trajectory from a loaded dataset, every one checked."""

    def damaged(what: str) -> ValueError:
        return ValueError(f"trajectory: {name} is damaged: {what}")

    missing = [v for v in (*VARIABLES, "last_step") if v not in ds.data_vars]
    if missing:
        raise ValueError(
            f"trajectory: {name} is not a flocknav trajectory (no {', '.join(missing)})"
        )
    absent = [a for a in ("kind", "config") if a not in ds.attrs]
    if absent:
        raise ValueError(
            f"trajectory: {name} is not a flocknav trajectory (no {' or '.join(absent)} attribute)"
        )

    # Variables: dimensions and dtypes; sizes.
    arrays: dict[str, np.ndarray] = {}
    for var, (dims, kinds) in _SHAPES.items():
        if var not in ds.data_vars:
            continue
        da = ds[var]
        if da.dims != dims:
            got = ", ".join(str(d) for d in da.dims)
            raise damaged(f"variable {var} has dimensions ({got}), must be ({', '.join(dims)})")
        if da.dtype.kind not in kinds:
            raise damaged(f"variable {var} has dtype {da.dtype}, must be {_DTYPES[kinds]}")
        arrays[var] = np.asarray(da.values)
    for coord in ("trial", "step"):
        if coord not in ds.coords or ds[coord].dims != (coord,):
            raise damaged(f"coordinate {coord} is missing")
        if ds[coord].dtype.kind not in "iu":
            raise damaged(f"coordinate {coord} has dtype {ds[coord].dtype}, must be integer")
    sizes = {d: int(ds.sizes[d]) for d in DIMS}
    for d, what in zip(DIMS, ("trial", "recorded step", "drone"), strict=True):
        if sizes[d] == 0:
            raise damaged(f"dimension {d} has size 0 (no {what}), must be >= 1")
    trials = np.asarray(ds["trial"].values)
    steps = np.asarray(ds["step"].values)
    for coord, values in (("trial", trials), ("step", steps)):
        if int(values.min()) < 0 or int(values.max()) > _INT64:
            bad = values[(values < 0) | (values > _INT64)][0]
            raise damaged(f"coordinate {coord} holds {_show(bad)}, must be integers >= 0")
    if np.unique(trials).size != trials.size:
        raise damaged(f"coordinate trial holds a trial twice ({_show(trials)})")
    if (np.diff(steps.astype(np.int64)) <= 0).any():
        raise damaged(f"coordinate step must increase, got {_show(steps)}")
    trials, steps = trials.astype(np.int64), steps.astype(np.int64)

    # Attributes: kind, seed, config and the parameters in it.
    kind = ds.attrs["kind"]
    if not isinstance(kind, str) or kind not in KINDS:
        raise damaged(f"attribute kind: got {_show(kind)}, must be one of {', '.join(KINDS)}")
    if "seed" not in ds.attrs:
        raise damaged("attribute seed is missing (the root seed, an integer >= 0)")
    seed = ds.attrs["seed"]
    if (
        isinstance(seed, bool | np.bool_)
        or not isinstance(seed, numbers.Integral)
        or not 0 <= int(seed) <= _INT64
    ):
        raise damaged(f"attribute seed: got {_show(seed)}, must be an integer from 0 to {_INT64}")
    text = ds.attrs["config"]
    if not isinstance(text, str):
        raise damaged(f"attribute config: got {_show(text)}, must be a JSON string")
    try:
        config = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise damaged(f"attribute config is not valid JSON ({_one_line(exc)})") from None
    sections = ("params", "run") if kind == "align" else ("params", "scenario")
    _check_keys(config, sections, "attribute config", damaged)
    if kind == "align":
        from flocknav.params import AlignmentParams, RunParams

        params: Any = _build(config["params"], AlignmentParams, "config params", damaged)
        _build(config["run"], RunParams, "config run", damaged)
    else:
        from flocknav.navigation import FlockingParams, Scenario
        from flocknav.scenarios.serialise import scenario_from_dict

        params = _build(config["params"], FlockingParams, "config params", damaged)
        scenario = config["scenario"]
        _check_keys(scenario, tuple(f.name for f in fields(Scenario)), "config scenario", damaged)
        if not isinstance(scenario["path"], dict):
            raise damaged(f"config scenario: path: got {_show(scenario['path'])}, must be a JSON "
                          "object")  # fmt: skip
        obstacles = scenario.get("obstacles", [])
        if not isinstance(obstacles, list) or not all(isinstance(o, dict) for o in obstacles):
            raise damaged(f"config scenario: obstacles: got {_show(obstacles)}, must be a list of "
                          "JSON objects")  # fmt: skip
        try:
            built = scenario_from_dict(scenario)
        except Exception as exc:  # anything the scenario's classes refuse
            raise damaged(f"config scenario: {_one_line(exc)}") from None
        if built.dim != params.dim:
            raise damaged(
                f"config scenario is {built.dim}D (informed_start {_show(built.informed_start)})"
                f", but config params dim is {params.dim}; they must match"
            )
    if params.agents != sizes["drone"]:
        raise damaged(
            f"config params agents: got {params.agents}, but the variables hold "
            f"{sizes['drone']} drones"
        )

    # 3D: z, elevation and the unit heading ex, ey, ez (files of a 2D run ignore them).
    three_d = getattr(params, "dim", 2) == 3
    if three_d:
        absent = [v for v in VARIABLES_3D if v not in ds.data_vars]
        if absent:
            raise damaged(
                f"a 3D recording (config params dim 3) has no {', '.join(absent)}; it needs "
                f"{', '.join(VARIABLES_3D)} beside x, y and heading"
            )
        for var in VARIABLES_3D:
            da = ds[var]
            if da.dims != DIMS:
                got = ", ".join(str(d) for d in da.dims)
                raise damaged(f"variable {var} has dimensions ({got}), must be ({', '.join(DIMS)})")
            if da.dtype.kind != "f":
                raise damaged(f"variable {var} has dtype {da.dtype}, must be floating point")
            arrays[var] = np.asarray(da.values)

    # Values: snapshots first, then NaN padding; layers, flags, last steps.
    names = ("x", "y", "z", "heading", "elevation", "ex", "ey", "ez") if three_d else (
        "x", "y", "heading")  # fmt: skip
    floats = {v: arrays[v].astype(np.float64) for v in names}
    x, y, heading = floats["x"], floats["y"], floats["heading"]
    finite = np.logical_and.reduce([np.isfinite(a) for a in floats.values()])
    padding = np.logical_and.reduce([np.isnan(a) for a in floats.values()])
    if not (finite | padding).all():
        t, s, d = np.argwhere(~(finite | padding))[0]
        listed = f"{', '.join(names[:-1])} and {names[-1]}"
        raise damaged(
            f"{listed} of drone {d} at trial {trials[t]} step {steps[s]} must be all "
            "finite (a snapshot) or all NaN (padding)"
        )
    for var in ("x", "y", "z") if three_d else ("x", "y"):
        big = finite & (np.abs(np.where(finite, floats[var], 0.0)) > MAX_POSITION)
        if big.any():
            t, s, d = np.argwhere(big)[0]
            raise damaged(
                f"variable {var}: got {floats[var][t, s, d]:g} for drone {d} at trial "
                f"{trials[t]} step {steps[s]}, must be at most {MAX_POSITION:g} in magnitude "
                "(no run goes that far)"
            )
    if three_d:
        _check_unit(floats, trials, steps, damaged)
    shot = np.all(finite, axis=2)
    if not (shot | padding.all(axis=2)).all():
        t, s = np.argwhere(~(shot | padding.all(axis=2)))[0]
        raise damaged(
            f"the snapshot of trial {trials[t]} at step {steps[s]} is part NaN; every drone "
            "must be finite (a snapshot) or every drone NaN (padding)"
        )
    frames = shot.sum(axis=1)
    if (frames == 0).any():
        t = int(np.flatnonzero(frames == 0)[0])
        raise damaged(f"trial {trials[t]} holds no recorded snapshot (all its headings are NaN)")
    early = shot != (np.arange(sizes["step"]) < frames[:, None])
    if early.any():
        t, s = np.argwhere(early)[0]
        raise damaged(
            f"trial {trials[t]} has NaN padding at step {steps[s]} before a later snapshot; "
            "snapshots must come first"
        )
    layer, flags = arrays["layer"], arrays["flags"]
    far = params.hops + 1
    bad_layer = np.where(shot[..., None], (layer < 1) | (layer > far), layer != 0)
    if bad_layer.any():
        t, s, d = np.argwhere(bad_layer)[0]
        allowed = (
            ("1 (alpha), 2 (beta) or 3 (gamma)" if far == 3 else f"1 to {far} (hop + 1)")
            if shot[t, s]
            else "0 (padding)"
        )
        raise damaged(
            f"variable layer: got {_show(layer[t, s, d])} for drone {d} at trial {trials[t]} "
            f"step {steps[s]}, must be {allowed}"
        )
    if int(flags.min()) < 0 or int(flags.max()) > 3:
        bad = flags[(flags < 0) | (flags > 3)][0]
        raise damaged(f"variable flags: got {_show(bad)}, must be 0 to 3 (eq. 13)")
    last = arrays["last_step"]
    if int(last.min()) < 0 or int(last.max()) > _INT64:
        bad = last[(last < 0) | (last > _INT64)][0]
        raise damaged(f"variable last_step: got {_show(bad)}, must be an integer >= 0")
    last = last.astype(np.int64)
    seen = steps[frames - 1]
    after = np.where(frames < sizes["step"], steps[np.minimum(frames, sizes["step"] - 1)], _INT64)
    wrong = (last < seen) | ((last >= after) & (frames < sizes["step"]))
    if wrong.any():
        t = int(np.flatnonzero(wrong)[0])
        raise damaged(
            f"variable last_step: got {last[t]} for trial {trials[t]}, whose snapshots end at "
            f"step {seen[t]}, so it must be >= {seen[t]}"
            + (f" and < {after[t]}" if frames[t] < sizes["step"] else "")
        )
    following = None
    if "following" in arrays:
        f = arrays["following"]
        if f.dtype.kind != "b" and not np.isin(f, (0, 1)).all():
            raise damaged(f"variable following: got {_show(f[~np.isin(f, (0, 1))][0])}, "
                          "must be 0 or 1")  # fmt: skip
        following = f.astype(bool)
    return {
        "kind": kind,
        "steps": steps,
        "x": x,
        "y": y,
        "heading": heading,
        "layer": layer.astype(np.int8),
        "flags": flags.astype(np.int8),
        "trials": trials,
        "last_step": last,
        "seed": int(seed),
        "config": config,
        "following": following,
        **{v: floats[v] for v in VARIABLES_3D if three_d},
    }


def _check_unit(
    floats: dict[str, np.ndarray],
    trials: np.ndarray,
    steps: np.ndarray,
    damaged: Callable[[str], ValueError],
) -> None:
    """Refuse a 3D file whose ex, ey, ez are not unit vectors, or not those of its angles."""
    shot = np.isfinite(floats["x"])
    e = np.stack([floats[v] for v in ("ex", "ey", "ez")], axis=-1)
    norm = np.linalg.norm(e, axis=-1)
    off = np.where(shot, np.abs(norm - 1.0), 0.0) > UNIT_TOLERANCE
    if off.any():
        t, s, d = np.argwhere(off)[0]
        raise damaged(
            f"ex, ey, ez of drone {d} at trial {trials[t]} step {steps[s]} have length "
            f"{norm[t, s, d]:.9g}, must be a unit vector (within {UNIT_TOLERANCE:g})"
        )
    el, az = floats["elevation"], floats["heading"]
    steep = np.where(shot, np.abs(el), 0.0) > np.pi / 2 + 1e-12
    if steep.any():
        t, s, d = np.argwhere(steep)[0]
        raise damaged(
            f"variable elevation: got {_show(el[t, s, d])} for drone {d} at trial {trials[t]} "
            f"step {steps[s]}, must be from -pi/2 to pi/2"
        )
    angles = heading_vector(az, el)
    apart = np.where(shot, np.abs(angles - e).max(axis=-1, initial=0.0), 0.0)
    if (apart > UNIT_TOLERANCE).any():
        t, s, d = np.argwhere(apart > UNIT_TOLERANCE)[0]
        raise damaged(
            f"heading and elevation of drone {d} at trial {trials[t]} step {steps[s]} do not "
            "match its ex, ey, ez (must be its azimuth and elevation: e = (cos el cos az, "
            "cos el sin az, sin el))"
        )


def _check_keys(
    data: Any, keys: tuple[str, ...], what: str, damaged: Callable[[str], ValueError]
) -> None:
    """Refuse anything but a JSON object with exactly ``keys``."""
    if not isinstance(data, dict):
        raise damaged(f"{what}: got {_show(data)}, must be a JSON object")
    missing = [k for k in keys if k not in data]
    if missing:
        raise damaged(f"{what} has no {missing[0]!r}; it must have {', '.join(keys)}")
    unknown = sorted(str(k) for k in set(data) - set(keys))
    if unknown:
        raise damaged(f"{what}: unknown key {unknown[0]!r}; allowed: {', '.join(keys)}")


def _build(data: Any, cls: type, what: str, damaged: Callable[[str], ValueError]) -> Any:
    """``cls(**data)`` from a JSON object with every field of ``cls``, or a ``damaged`` error."""
    if isinstance(data, dict):  # (a file older than a field reads with its default)
        data = {f.name: f.default for f in fields(cls) if f.name in _NEWER_FIELDS} | data
    _check_keys(data, tuple(f.name for f in fields(cls)), what, damaged)
    for f in fields(cls):  # JSON types first: the classes check values, not types
        kinds = [k.strip() for k in str(f.type).split("|")]
        value = data[f.name]
        if any(k not in _JSON for k in kinds) or (value is None and "None" in kinds):
            continue
        if not any(_JSON[k][0](value) for k in kinds if k != "None"):
            allowed = " or ".join(_JSON[k][1] for k in kinds)
            raise damaged(f"{what}: {f.name}: got {_show(value)}, must be {allowed}")
    try:
        return cls(**data)
    except Exception as exc:  # the classes check their values; some raise TypeError
        raise damaged(f"{what}: {_one_line(exc)}") from None
