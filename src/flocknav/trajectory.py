"""Recorded runs as arrays and netCDF files (dimensions trial, step, drone).

A :class:`Trajectory` holds the snapshots of one or many trials of a run,
with what is needed to draw or animate them later without rerunning: the
parameters, the seed and the whole configuration (as JSON). Trials that
stopped early are padded with NaN positions and headings and layer 0.

>>> import flocknav as fn
>>> trials = fn.run_trials(fn.AlignmentParams(agents=20, box=2.2),
...                        fn.RunParams(record_every=5), trials=2, seed=0, workers=1)
>>> traj = Trajectory.from_trials(trials)
>>> traj.x.shape[:1], traj.x.shape[2]
((2,), 20)
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flocknav.files import atomic

if TYPE_CHECKING:
    import xarray as xr

    from flocknav.navigation import Flights
    from flocknav.simulate import Recording, Trials

KINDS = ("align", "navigate", "avoid")
VARIABLES = ("x", "y", "heading", "layer", "flags")


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Snapshots of T trials at S recorded steps of N drones.

    Attributes:
        kind: ``align``, ``navigate`` or ``avoid``.
        steps: int64 (S,), the recorded step numbers.
        x, y, heading: float64 (T, S, N); NaN after a trial's last step.
        layer, flags: int8 (T, S, N): 1 alpha, 2 beta, 3 gamma (0 after
            the end); scenario flags s_i of eq. 13 (0 for alignment runs).
        trials: int64 (T,), each trial's stream index; last_step: int64 (T,).
        following: bool (T, N) for flights (the informed drone's group at
            the end), else None.
        seed: the root seed.
        config: everything needed to redraw the run, JSON-serialisable:
            ``params`` (the model's parameters) and, for alignment runs,
            ``run``, for flights, ``scenario``.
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

    @property
    def params(self) -> dict[str, Any]:
        return dict(self.config["params"])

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
        x = np.full((t, s, n), np.nan)
        y = np.full((t, s, n), np.nan)
        heading = np.full((t, s, n), np.nan)
        layer = np.zeros((t, s, n), np.int8)
        flags = np.zeros((t, s, n), np.int8)
        for i, rec in enumerate(recordings):
            k = rec.steps.size
            x[i, :k] = rec.positions[..., 0]
            y[i, :k] = rec.positions[..., 1]
            heading[i, :k] = rec.headings
            layer[i, :k] = rec.layers
            if rec.flags is not None:
                flags[i, :k] = rec.flags
        results = batch.results
        return cls(
            kind=kind,
            steps=longest.steps.astype(np.int64),
            x=x,
            y=y,
            heading=heading,
            layer=layer,
            flags=flags,
            trials=np.array([r.trial for r in results], dtype=np.int64),
            last_step=np.array([r.steps for r in results], dtype=np.int64),
            seed=int(batch.seed),
            config=json.loads(json.dumps(config)),
            following=following,
        )

    def to_xarray(self) -> xr.Dataset:
        """An xarray Dataset with dimensions (trial, step, drone)."""
        import xarray as xr

        dims = ("trial", "step", "drone")
        data: dict[str, Any] = {name: (dims, getattr(self, name)) for name in VARIABLES}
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
        with atomic(path) as tmp:
            self.to_xarray().to_netcdf(tmp, engine="h5netcdf")
        return path

    @classmethod
    def read(cls, path: str | Path) -> Trajectory:
        """Read a file written by :meth:`write`; ``ValueError`` if it is not one."""
        import xarray as xr

        path = Path(path)
        if not path.is_file():
            raise ValueError(f"trajectory: no file {str(path)!r}")
        try:
            with xr.open_dataset(path, engine="h5netcdf") as ds:
                ds.load()
        except Exception as exc:  # the engines raise many kinds of errors
            raise ValueError(f"trajectory: {str(path)!r} is not a netCDF file ({exc})") from None
        missing = [v for v in (*VARIABLES, "last_step") if v not in ds]
        if missing or "config" not in ds.attrs or ds.attrs.get("kind") not in KINDS:
            what = ", ".join(missing) if missing else "the kind and config attributes"
            raise ValueError(f"trajectory: {str(path)!r} is not a flocknav trajectory (no {what})")
        following = ds["following"].values.astype(bool) if "following" in ds else None
        return cls(
            kind=str(ds.attrs["kind"]),
            steps=ds["step"].values.astype(np.int64),
            x=ds["x"].values.astype(np.float64),
            y=ds["y"].values.astype(np.float64),
            heading=ds["heading"].values.astype(np.float64),
            layer=ds["layer"].values.astype(np.int8),
            flags=ds["flags"].values.astype(np.int8),
            trials=ds["trial"].values.astype(np.int64),
            last_step=ds["last_step"].values.astype(np.int64),
            seed=int(ds.attrs["seed"]),
            config=json.loads(ds.attrs["config"]),
            following=following,
        )

    def frames(self, trial: int = 0) -> int:
        """Number of recorded snapshots of one trial (its padding excluded)."""
        i = self._index(trial)
        return int(np.isfinite(self.heading[i, :, 0]).sum())

    def _index(self, trial: int) -> int:
        where = np.flatnonzero(self.trials == trial)
        if where.size == 0:
            raise ValueError(f"trial: got {trial}, the file holds trials {self.trials.tolist()}")
        return int(where[0])

    def reference(self) -> float | None:
        """The reference heading of an alignment run (None for VEM)."""
        p = self.params
        if self.kind != "align" or p.get("informed", 0) == 0:
            return None
        return float(p["reference"])


def consistency_series(traj: Trajectory, trial: int = 0) -> np.ndarray:
    """Deg (eq. 22) at each recorded step of one trial, from its headings."""
    from flocknav.metrics import consistency_degree

    i = traj._index(trial)
    k = traj.frames(trial)
    ref = traj.reference()
    alpha = traj.layer[i, :k] == 1
    return np.array([consistency_degree(traj.heading[i, s], ref, alpha=alpha[s]) for s in range(k)])
