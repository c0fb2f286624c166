"""Parameter sweeps that never lose a result (a grid, or lists, times n trials).

A sweep is a set-up (``align``, ``navigate`` or ``avoid``), fixed values,
and the points to vary: the cartesian product of ``grid`` (key -> list),
combined with each entry of ``points`` (explicit dicts). Every point runs
the same trials 0 .. n-1 (stream ``SeedSequence(seed, spawn_key=(i,))``), so
points are compared on the same initial conditions.

A sweep is what it says, not how it is written: the keys of ``fixed``,
``grid`` and of every point are kept sorted, so a config that lists them in
another order is the same sweep, with the same point numbers. Point ``p`` is
explicit point ``p // G`` (in list order; one empty point when there are
none) combined with grid point ``p % G`` of the ``G`` grid points, which run
through the product of the grid's lists taken in sorted key order, the last
key varying fastest and every list in its given order. (The order of a
list's values, or of the points, is part of the sweep.)

One row per job (point, trial), with the columns of the ``--out`` table of
``flocknav align`` (or ``navigate``/``avoid``): ``trial``, ``seed``,
(``model``), the outcome and every parameter under its plain field name;
then ``point`` (the number above), one column per option of the sweep that
is not a parameter field (``density``, ``wall``, ``laps`` ...: the value the
point gave, empty where it gave none) and ``status``/``error``.

The jobs, in (point, trial) order, are cut into chunks; each chunk is a pure
function of the sweep's spec and its index (:func:`run_chunk`), so any
``concurrent.futures.Executor`` can run it (a process pool by default, a
Dask cluster through ``Client.get_executor()``) with the same results.
Each finished chunk is written atomically as ``chunk-NNNNNN.parquet`` into
the result folder, beside ``_sweep.json`` (the resolved spec and the
package version); pandas and pyarrow read the folder as one Parquet dataset
(files starting with ``_`` or ``.`` are skipped). Every chunk file carries
the sweep's digest in its Parquet metadata and the (point, trial) of each of
its rows, and counts as done only if both match the plan: rerunning the same
sweep into the same folder skips finished chunks and redoes missing,
corrupt or foreign ones, so a killed sweep loses at most the chunks in
flight. A folder holding anything but this sweep's own files is refused
before any work. A trial that raises is recorded as failed, with its error,
and the sweep goes on.

>>> spec = SweepSpec("align", {"agents": 30, "box": 2.7}, grid={"k_beta": [1.0, 5.0]},
...                  trials=2, chunk=3)
>>> table = sweep(spec, workers=1)
>>> table[["point", "k_beta", "trial", "status"]].values.tolist()
[[0, 1.0, 0, 'ok'], [0, 1.0, 1, 'ok'], [1, 5.0, 0, 'ok'], [1, 5.0, 1, 'ok']]
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
import numbers
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import (
    FIRST_COMPLETED,
    Executor,
    Future,
    ProcessPoolExecutor,
    wait,
)
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flocknav.files import atomic
from flocknav.params import check_int, columns
from flocknav.resources import cap_workers, check_memory
from flocknav.setups import KEYS, KINDS, build, check_keys

if TYPE_CHECKING:
    import pandas as pd

SPEC_FILE = "_sweep.json"
RETRIES = 3  # times a broken process pool is rebuilt before the sweep gives up
# Chunk files are chunk-NNNNNN.parquet: six digits, and a folder one can list.
MAX_CHUNKS = 1_000_000
# Up to this many points every point is built (checked) up front; a bigger
# sweep is checked on a sample (every explicit point and grid value) and a
# point that turns out invalid is recorded as failed.
FULL_CHECK = 10_000
DIGEST_KEY = b"flocknav.sweep"  # Parquet metadata: the digest of the sweep a chunk is from


@dataclass(frozen=True)
class SweepSpec:
    """What to sweep; validated when made (the points are built up front, see FULL_CHECK).

    Attributes:
        kind: ``align``, ``navigate``, ``avoid`` or ``order`` (steady states:
            one row per trial with its time averages of phi, phi^2, phi^4;
            :func:`flocknav.order.summarise_table` gives each point's
            observables).
        fixed: values shared by every point (flat option keys of the kind).
        grid: key -> list of values; the points are their cartesian product.
        points: explicit points (dicts), each combined with every grid point.
        trials: trials per point; seed: the root seed.
        chunk: jobs (point, trial) per result file.

    Keys are kept sorted (see the module docstring for the point order) and
    integers given for real-valued keys become floats, so equal sweeps
    compare equal however they were written.
    """

    kind: str
    fixed: Mapping[str, Any] = field(default_factory=dict)
    grid: Mapping[str, Sequence[Any]] = field(default_factory=dict)
    points: Sequence[Mapping[str, Any]] = ()
    trials: int = 10
    seed: int = 0
    chunk: int = 20

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind: got {self.kind!r}, must be one of {', '.join(KINDS)}")
        for name in ("trials", "seed", "chunk"):
            check_int(name, getattr(self, name), minimum=0 if name == "seed" else 1)
        for name in ("fixed", "grid"):
            if not isinstance(getattr(self, name), Mapping):
                raise ValueError(f"{name}: got {getattr(self, name)!r}, must be a table")
        if isinstance(self.points, Mapping | str) or not isinstance(self.points, Sequence):
            raise ValueError(f"points: got {self.points!r}, must be a list of tables")
        for k, point in enumerate(self.points):
            if not isinstance(point, Mapping):
                raise ValueError(f"points[{k}]: got {point!r}, must be a table of values")
        for key, values in self.grid.items():
            if isinstance(values, str) or not isinstance(values, Sequence) or len(values) == 0:
                raise ValueError(f"grid.{key}: got {values!r}, must be a non-empty list")
        check_keys(self.kind, dict(self.fixed), "fixed")
        check_keys(self.kind, dict(self.grid), "grid")
        for k, point in enumerate(self.points):
            check_keys(self.kind, dict(point), f"points[{k}]")
        for where, keys in [("fixed", self.fixed), *((f"points[{k}]", p) for k, p in
                                                     enumerate(self.points))]:  # fmt: skip
            both = sorted(set(keys) & set(self.grid))
            if both:
                raise ValueError(
                    f"grid.{both[0]}: is also set in {where}; give each key in one place"
                )
        types = KEYS[self.kind]
        given = {key: list(values) for key, values in self.grid.items()}
        object.__setattr__(self, "fixed", _canonical(self.fixed, types, "fixed"))
        object.__setattr__(self, "grid", {
            key: [_plain(f"grid.{key}", v, types[key]) for v in self.grid[key]]
            for key in sorted(self.grid)
        })  # fmt: skip
        object.__setattr__(self, "points", [
            _canonical(p, types, f"points[{k}]") for k, p in enumerate(self.points)
        ])  # fmt: skip
        for key, values in self.grid.items():  # (compared as the values they run with)
            first: dict[Any, int] = {}
            for k, v in enumerate(values):
                if first.setdefault(_same(v), k) != k:
                    raise ValueError(
                        f"grid.{key}: got {v!r} more than once in {given[key]!r}; each value "
                        "must be new (its trials would run twice)"
                    )
        first = {}
        for k, point in enumerate(self.points):
            if (j := first.setdefault(_same(tuple(point.items())), k)) != k:  # (keys sorted)
                raise ValueError(
                    f"points[{k}]: got {dict(point)!r}, as points[{j}]; each point must be new "
                    "(its trials would run twice)"
                )
        for chosen in self._sample():
            build(self.kind, chosen)  # the points' parameters are valid

    @property
    def point_count(self) -> int:
        """The number of points (computed, not built)."""
        return max(1, len(self.points)) * self._grid_count

    @property
    def _grid_count(self) -> int:
        return math.prod(len(v) for v in self.grid.values())

    def point(self, index: int) -> dict[str, Any]:
        """The option values of point ``index`` (keys sorted)."""
        if not 0 <= index < self.point_count:
            raise IndexError(f"point {index} of a sweep of {self.point_count} points")
        explicit, rest = divmod(index, self._grid_count)
        chosen: dict[str, Any] = {}
        for key in reversed(list(self.grid)):  # the last key varies fastest
            rest, i = divmod(rest, len(self.grid[key]))
            chosen[key] = self.grid[key][i]
        values = {**self.fixed, **(self.points[explicit] if self.points else {}), **chosen}
        return dict(sorted(values.items()))

    def values(self) -> list[dict[str, Any]]:
        """The option values of every point, in order (all of them, in memory:
        for a big sweep use :attr:`point_count` and :meth:`point`)."""
        check_memory(f"listing {self.point_count} points", self.point_count * 2048.0)
        return [self.point(p) for p in range(self.point_count)]

    def _sample(self) -> Iterator[dict[str, Any]]:
        """Every point of a small sweep; for a big one, each explicit point and
        each grid value at least once (at most FULL_CHECK in all)."""
        if self.point_count <= FULL_CHECK:
            yield from (self.point(p) for p in range(self.point_count))
            return
        first = {k: v[0] for k, v in self.grid.items()}
        explicit = list(self.points) or [{}]
        cover = itertools.chain(
            ({**self.fixed, **e, **first} for e in explicit),
            ({**self.fixed, **explicit[0], **first, k: v}
             for k, vs in self.grid.items() for v in vs[1:]),
        )  # fmt: skip
        yield from itertools.islice(cover, FULL_CHECK)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (keys sorted): ``SweepSpec(**spec.to_dict()) == spec``."""
        return {
            "kind": self.kind,
            "fixed": dict(self.fixed),
            "grid": {k: list(v) for k, v in self.grid.items()},
            "points": [dict(p) for p in self.points],
            "trials": self.trials,
            "seed": self.seed,
            "chunk": self.chunk,
        }

    def digest(self) -> str:
        """A hash of the spec and the package version: the sweep a chunk file is from."""
        from flocknav import __version__

        text = json.dumps({"spec": self.to_dict(), "flocknav_version": __version__}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()

    @property
    def jobs(self) -> int:
        return self.point_count * self.trials

    @property
    def chunks(self) -> int:
        return -(-self.jobs // self.chunk)

    def chunk_jobs(self, index: int) -> range:
        """The jobs (``point * trials + trial``) of chunk ``index``."""
        return range(index * self.chunk, min((index + 1) * self.chunk, self.jobs))


def _same(value: Any) -> Any:
    """A key under which equal values (0.0 and -0.0, 1 and 1.0 ...) are the same."""
    try:
        hash(value)
    except TypeError:
        return repr(value)
    return value


def _plain(name: str, value: Any, want: type) -> Any:
    """A value as a plain Python scalar of the key's type where it is one
    (integers for real keys become floats), so that equal sweeps compare equal."""
    if want is float and isinstance(value, numbers.Real) and not isinstance(value, bool):
        try:
            return float(value)
        except OverflowError:
            raise ValueError(f"{name}: got {value!r}, must be a finite number") from None
    if want is int and isinstance(value, numbers.Integral) and not isinstance(value, bool):
        return int(value)
    if want is str and isinstance(value, str):
        return str(value)
    return value


def _canonical(values: Mapping[str, Any], types: Mapping[str, type], where: str) -> dict[str, Any]:
    return {k: _plain(f"{where}.{k}", values[k], types[k]) for k in sorted(values)}


def load_spec(path: str | Path) -> SweepSpec:
    """Read a sweep from TOML: ``kind``, ``trials``, ``seed``, ``chunk``, ``[fixed]``,
    ``[grid]`` and ``[[points]]``; unknown keys and wrong types are errors."""
    from flocknav.config import read_toml

    path = Path(path)
    data = read_toml(path)
    allowed = {"kind", "trials", "seed", "chunk", "fixed", "grid", "points"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ValueError(
            f"config: unknown key {unknown[0]!r} in {str(path)!r}; "
            f"allowed: {', '.join(sorted(allowed))}"
        )
    if "kind" not in data:
        raise ValueError(f"config: {str(path)!r} has no kind (one of {', '.join(KINDS)})")
    kind = data["kind"]
    if kind not in KINDS:
        raise ValueError(f"kind: got {kind!r}, must be one of {', '.join(KINDS)}")
    types = KEYS[kind]
    for section in ("fixed", "grid"):
        if not isinstance(data.get(section, {}), dict):
            raise ValueError(f"config: [{section}] must be a table")
    for key, value in data.get("fixed", {}).items():
        _check_type(f"fixed.{key}", value, types.get(key))
    for key, values in data.get("grid", {}).items():
        if not isinstance(values, list):
            raise ValueError(f"grid.{key}: got {values!r}, must be a non-empty list")
        for v in values:
            _check_type(f"grid.{key}", v, types.get(key))
    points = data.get("points", [])
    if not isinstance(points, list) or not all(isinstance(p, dict) for p in points):
        raise ValueError(f"config: points = {points!r}, must be a list of tables ([[points]])")
    for k, point in enumerate(points):
        for key, value in point.items():
            _check_type(f"points[{k}].{key}", value, types.get(key))
    for key in ("trials", "seed", "chunk"):
        if key in data:
            _check_type(key, data[key], int)
    return SweepSpec(
        kind=kind,
        fixed=data.get("fixed", {}),
        grid=data.get("grid", {}),
        points=data.get("points", []),
        **{k: data[k] for k in ("trials", "seed", "chunk") if k in data},
    )


def _check_type(name: str, value: Any, want: type | None) -> None:
    if want is None:
        return  # unknown keys are reported by SweepSpec with the allowed ones
    if want is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
    else:
        ok = isinstance(value, want) and (want is bool or not isinstance(value, bool))
    if not ok:
        raise ValueError(f"config: {name} = {value!r}, must be of type {want.__name__}")


# --- what a chunk holds --------------------------------------------------------

_ARROW = {"int": "int64", "float": "float64", "float | None": "float64", "bool": "bool",
          "str": "string", "int | None": "int64",
          "tuple[float, ...]": "string"}  # fmt: skip


def _outcome_types(kind: str) -> list[tuple[str, str]]:
    """The outcome columns of a trial or flight row, typed from the result dataclass."""
    from flocknav.navigation import FlightResult
    from flocknav.order import OrderPoint
    from flocknav.simulate import TrialResult

    if kind == "order":  # a trial's time averages of phi, phi^2, phi^4 (float64 moments)
        return [(name, "float64") for name in OrderPoint.MOMENTS]
    result = TrialResult if kind == "align" else FlightResult
    types = {f.name: str(f.type) for f in fields(result)}
    return [(name, _ARROW[types[name]]) for name in result.OUTCOME]


def _obstacles(kind: str) -> int:
    """How many obstacles the set-up's scenario has (``dis_k``, ``closest_approach_k``)."""
    return 0 if kind in ("align", "order") else len(build(kind, {})[1].obstacles)


def _models(kind: str) -> list[Any]:
    """The parameter dataclasses whose fields are columns (as in the ``--out`` tables)."""
    from flocknav.navigation import FlockingParams
    from flocknav.params import AlignmentParams, RunParams

    if kind == "order":
        return [AlignmentParams]
    return [AlignmentParams, RunParams] if kind == "align" else [FlockingParams]


def _base_columns(kind: str) -> list[tuple[str, str]]:
    """Name and Arrow type of the columns every sweep of ``kind`` has, but status/error."""
    cols: list[tuple[str, str]] = [("point", "int64"), ("trial", "int64"), ("seed", "int64")]
    if kind in ("align", "order"):
        cols.append(("model", "string"))
    cols += _outcome_types(kind)
    for k in range(_obstacles(kind)):
        cols += [(f"dis_{k}", "float64"), (f"closest_approach_{k}", "float64")]
    cols += [(f.name, _ARROW[str(f.type)]) for model in _models(kind) for f in fields(model)]
    if kind == "order":
        from flocknav.order import OrderPoint

        types = {f.name: str(f.type) for f in fields(OrderPoint)}
        cols += [(name, _ARROW[types[name]]) for name in OrderPoint.RUN]
    return cols


def _extra_keys(spec: SweepSpec) -> list[str]:
    """The sweep's option keys that are not parameter fields (``density``, ``wall`` ...)."""
    used = set(spec.fixed) | set(spec.grid) | {k for p in spec.points for k in p}
    return sorted(used - {name for name, _ in _base_columns(spec.kind)})


def schema(spec: SweepSpec) -> Any:
    """The one Arrow schema of every chunk of ``spec`` (so the folder is one dataset).

    Its metadata holds the sweep's :meth:`SweepSpec.digest`.
    """
    import pyarrow as pa

    cols = _base_columns(spec.kind)
    cols += [(k, _ARROW[KEYS[spec.kind][k].__name__]) for k in _extra_keys(spec)]
    cols += [("status", "string"), ("error", "string")]
    return pa.schema(
        [(name, pa.type_for_alias(t)) for name, t in cols],
        metadata={DIGEST_KEY: spec.digest().encode()},
    )


@functools.lru_cache(maxsize=8)
def _spec_of(text: str) -> tuple[SweepSpec, list[str]]:
    """A spec from its JSON and its extra keys, made (and checked) once per process."""
    spec = SweepSpec(**json.loads(text))
    return spec, _extra_keys(spec)


def run_chunk(spec: dict[str, Any], index: int) -> list[dict[str, Any]]:
    """The rows of chunk ``index`` of the sweep ``spec`` (a :meth:`SweepSpec.to_dict`).

    A plain function of plain data, so that any executor (processes, a Dask
    cluster) can run it. A point whose parameters are invalid, or a trial
    that raises, gives a row with ``status = "failed"`` and the error.
    """
    s, extra = _spec_of(json.dumps(spec, sort_keys=True))
    rows = []
    built: dict[int, Any] = {}  # a chunk holds consecutive trials of few points
    for job in s.chunk_jobs(index):
        p, trial = divmod(job, s.trials)
        values = s.point(p)
        row: dict[str, Any] = {"point": p, "trial": trial, "seed": s.seed}
        row |= {k: values.get(k) for k in extra}
        if p not in built:
            try:
                built[p] = build(s.kind, values)
            except Exception as exc:  # a point of a big, sampled sweep: recorded, not fatal
                built[p] = exc
        if isinstance(built[p], Exception):
            bad = built[p]
            rows.append(row | {"status": "failed", "error": f"{type(bad).__name__}: {bad}"})
            continue
        params, setup = built[p]
        if s.kind == "align":
            row |= {"model": params.model, **columns(params, setup)}
        elif s.kind == "order":
            row |= {"model": params.model, **columns(params), **setup}
        else:
            row |= columns(params)
        try:
            row |= _outcome(s.kind, params, setup, s.seed, trial)
            row |= {"status": "ok", "error": ""}
        except Exception as exc:  # recorded, not fatal: the sweep goes on
            row |= {"status": "failed", "error": f"{type(exc).__name__}: {exc}"}
        rows.append(row)  # outcome columns a failed trial lacks are written empty
    return rows


def _outcome(kind: str, params: Any, extra: Any, seed: int, trial: int) -> dict[str, Any]:
    from flocknav.navigation import run_flight
    from flocknav.simulate import run_trial

    if kind == "align":
        r = run_trial(params, extra, seed=seed, trial=trial)
        return r.outcome()
    if kind == "order":
        from flocknav.order import OrderPoint, trial_moments

        got = trial_moments(params, **extra, seed=seed, trial=trial)
        return {name: float(value) for name, value in zip(OrderPoint.MOMENTS, got, strict=True)}
    f = run_flight(params, extra, seed=seed, trial=trial)
    out = f.outcome()
    for k in range(len(extra.obstacles)):
        out |= {f"dis_{k}": f.dis[k], f"closest_approach_{k}": f.closest_approach[k]}
    return out


def _frame(table: Any) -> pd.DataFrame:
    """An Arrow table as pandas, integers nullable (``k_con`` is <NA> where censored)."""
    import pandas as pd
    import pyarrow as pa

    frame: pd.DataFrame = table.to_pandas(types_mapper={pa.int64(): pd.Int64Dtype()}.get)
    return frame


# --- sizes and workers ----------------------------------------------------------


def check_size(spec: SweepSpec, *, in_memory: bool = False) -> None:
    """Refuse, before any work, a sweep whose table would not fit in memory (it is
    read back whole at the end) or that would need more than MAX_CHUNKS files."""
    import pyarrow as pa

    cols = schema(spec)
    row = sum(64 if pa.types.is_string(f.type) else 8 for f in cols)
    per_value = 100  # a value in a row dict (chunks in flight; the table when in memory)
    needed = spec.jobs * 2.0 * row  # Arrow, then pandas
    needed += min(spec.chunk, spec.jobs) * len(cols) * per_value * (os.cpu_count() or 1)
    if in_memory:
        needed += spec.jobs * len(cols) * float(per_value)
    check_memory(
        f"sweep of {spec.point_count} points x {spec.trials} trials = {spec.jobs} rows", needed
    )
    if spec.chunks > MAX_CHUNKS:
        raise ValueError(
            f"chunk: got {spec.chunk}, which cuts the {spec.jobs} rows into {spec.chunks} "
            f"files, more than {MAX_CHUNKS}; use chunk >= {-(-spec.jobs // MAX_CHUNKS)}"
        )


def plan_workers(requested: int | None, chunks: int) -> tuple[int, str]:
    """Local workers for ``chunks`` chunks to run, and a note when fewer than asked
    (:func:`flocknav.resources.cap_workers`)."""
    if requested is not None:
        check_int("workers", requested, minimum=1)
    return cap_workers(requested, chunks, "chunks to run")


# --- the result folder ----------------------------------------------------------

_CHUNK = re.compile(r"chunk-(\d{6})\.parquet")
# Temporary files of files.atomic (".{stem}.{pid}.tmp{suffix}"), and the older
# ".{name}.{pid}.tmp" spelling.
_TEMP = re.compile(
    r"\.(?:chunk-(\d{6})(?:\.parquet)?|_sweep(?:\.json)?)\.\d+\.tmp(?:\.parquet|\.json)?"
)


def _own(name: str, chunks: int) -> bool:
    """Whether ``name`` is a file this sweep writes into its folder."""
    if name == SPEC_FILE:
        return True
    match = _CHUNK.fullmatch(name) or _TEMP.fullmatch(name)
    if match is None:
        return False
    return match.group(1) is None or int(match.group(1)) < chunks


def _chunk_path(out: Path, index: int) -> Path:
    return out / f"chunk-{index:06d}.parquet"


def _chunk_done(path: Path, spec: SweepSpec, index: int, want: Any) -> bool:
    """A chunk file of this sweep (digest, schema) holding exactly chunk ``index``'s jobs."""
    import numpy as np
    import pyarrow.parquet as pq

    jobs = spec.chunk_jobs(index)
    try:
        with open(path, "rb") as fh:
            f = pq.ParquetFile(fh)
            got = f.schema_arrow
            if (got.metadata or {}).get(DIGEST_KEY) != want.metadata[DIGEST_KEY]:
                return False
            if not got.remove_metadata().equals(want.remove_metadata()):
                return False
            if f.metadata.num_rows != len(jobs):
                return False
            keys = f.read(columns=["point", "trial"])
        job = np.arange(jobs.start, jobs.stop, dtype=np.int64)
        return bool(
            np.array_equal(keys.column("point").to_numpy(), job // spec.trials)
            and np.array_equal(keys.column("trial").to_numpy(), job % spec.trials)
        )
    except Exception:  # missing, truncated, not Parquet, nulls: redo it
        return False


def _write_chunk(path: Path, rows: list[dict[str, Any]], want: Any) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    with atomic(path) as tmp:
        pq.write_table(pa.Table.from_pylist(rows, schema=want), tmp)


def _recorded(out: Path) -> dict[str, Any] | None:
    """The folder's ``_sweep.json``, or None (absent, unreadable or not a sweep's)."""
    marker = out / SPEC_FILE
    if not marker.exists():
        return None
    try:
        found = json.loads(marker.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return {}
    return found if isinstance(found, dict) else {}


def _check_version(out: Path, found: dict[str, Any]) -> None:
    from flocknav import __version__

    if found.get("flocknav_version") != __version__:
        raise ValueError(
            f"out: {str(out)!r} was written by flocknav {found.get('flocknav_version')}, "
            f"this is {__version__}; use a new folder - results are never mixed"
        )


def _listing(out: Path) -> list[str]:
    try:
        return sorted(os.listdir(out))
    except OSError as exc:
        raise ValueError(f"out: cannot list {str(out)!r}: {exc.strerror or exc}") from None


def pending(spec: SweepSpec, out: Path) -> list[int]:
    """The chunks of ``spec`` still to run in ``out`` (read only).

    Refuses a folder that holds another sweep, or any file that is not one of
    this sweep's (``_sweep.json``, the plan's ``chunk-NNNNNN.parquet`` and
    their temporary files), so results are never mixed. A chunk file counts
    only if it is this sweep's and holds exactly its chunk's jobs.
    """
    out = Path(out)
    if not out.exists():
        return list(range(spec.chunks))
    if not out.is_dir():
        raise ValueError(f"out: {str(out)!r} exists and is not a folder")
    found = _recorded(out)
    if found is not None:
        if found.get("spec") != json.loads(json.dumps(spec.to_dict())):
            raise ValueError(
                f"out: {str(out)!r} holds the results of another sweep; "
                "use a new folder (or the original config) - results are never mixed"
            )
        _check_version(out, found)
    names = _listing(out)
    foreign = [n for n in names if not _own(n, spec.chunks) or not (out / n).is_file()]
    if foreign:
        more = f" (and {len(foreign) - 1} more)" if len(foreign) > 1 else ""
        raise ValueError(
            f"out: {str(out)!r} holds {foreign[0]!r}{more}, which is not a file of this "
            "sweep; use a new or empty folder"
        )
    chunks = {int(m.group(1)) for n in names if (m := _CHUNK.fullmatch(n))}
    if found is None and chunks:
        raise ValueError(
            f"out: {str(out)!r} holds chunk files but no {SPEC_FILE}; use a new folder"
        )
    want = schema(spec)
    done = {i for i in chunks if _chunk_done(_chunk_path(out, i), spec, i, want)}
    return [i for i in range(spec.chunks) if i not in done]


def _claim(spec: SweepSpec, out: Path) -> None:
    """Write the folder's ``_sweep.json`` (the resolved spec and the version) if absent."""
    from flocknav import __version__

    marker = out / SPEC_FILE
    if marker.exists():
        return
    with atomic(marker) as tmp:
        tmp.write_text(
            json.dumps({"spec": spec.to_dict(), "flocknav_version": __version__}, indent=2)
        )


# --- running --------------------------------------------------------------------


def sweep(
    spec: SweepSpec,
    out: str | Path | None = None,
    *,
    executor: Executor | None = None,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> pd.DataFrame:
    """Run a sweep and return its table, one row per (point, trial).

    With ``out`` the chunks are written there as they finish and a rerun
    resumes. ``executor`` runs the chunks (any ``concurrent.futures``
    executor); by default a process pool of ``workers`` processes (all
    cores; at most one per chunk to run and WORKERS_PER_CORE per core), or
    the calling thread when that is one. Pool workers exit when this process
    dies. ``progress(done, total)`` counts chunks.
    """
    check_size(spec, in_memory=out is None)
    plan_workers(workers, spec.chunks)  # refuses workers < 1 before any work
    folder = Path(out) if out is not None else None
    todo = list(range(spec.chunks))
    if folder:
        todo = pending(spec, folder)
        _claim(spec, folder)
    data = spec.to_dict()
    want = schema(spec)
    done: dict[int, list[dict[str, Any]]] = {}
    finished = spec.chunks - len(todo)

    def keep(index: int, rows: list[dict[str, Any]]) -> None:
        nonlocal finished
        if folder:
            _write_chunk(_chunk_path(folder, index), rows, want)
        else:
            done[index] = rows
        finished += 1
        if progress:
            progress(finished, spec.chunks)

    if progress:
        progress(finished, spec.chunks)
    count = plan_workers(workers, len(todo))[0]
    if executor is not None:
        _run_on(executor, data, todo, keep, window=1024)
    elif count == 1:
        for index in todo:
            keep(index, run_chunk(data, index))
    else:
        for attempt in range(RETRIES + 1):
            try:
                _run_pool(count, data, todo, keep)
                break
            except BrokenProcessPool:
                if attempt == RETRIES:
                    raise
                # Retry the chunks that did not make it (to disk).
                todo = pending(spec, folder) if folder else [i for i in todo if i not in done]
                count = plan_workers(count, len(todo))[0]
    if folder:
        table = read_results(folder)
        if len(table) != spec.jobs:
            raise ValueError(
                f"out: {str(folder)!r} holds {len(table)} of the sweep's {spec.jobs} rows: "
                "its chunk files changed while the sweep ran; run it again to redo them"
            )
        return table
    import pyarrow as pa

    rows = [row for i in sorted(done) for row in done[i]]
    return _frame(pa.Table.from_pylist(rows, schema=want))


def _run_pool(
    workers: int,
    data: dict[str, Any],
    todo: list[int],
    keep: Callable[[int, list[dict[str, Any]]], None],
) -> None:
    """Run the chunks on a process pool whose workers die with this process.

    On any exception (KeyboardInterrupt included) the queued chunks are
    cancelled and the workers killed at once; finished chunks are kept.
    """
    pool = ProcessPoolExecutor(
        max_workers=workers, initializer=_worker_init, initargs=(os.getpid(),)
    )
    try:
        _run_on(pool, data, todo, keep, window=2 * workers)
    except BaseException:
        _kill(pool)
        raise
    pool.shutdown()


def _kill(pool: ProcessPoolExecutor) -> None:
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        p.kill()
    for p in processes:
        p.join(timeout=5)


def _run_on(
    executor: Executor,
    data: dict[str, Any],
    todo: list[int],
    keep: Callable[[int, list[dict[str, Any]]], None],
    *,
    window: int,
) -> None:
    """Run the chunks ``todo``, at most ``window`` submitted at a time, keeping each
    as it finishes; on any exception the chunks not yet finished are cancelled."""
    queue = iter(todo)
    running: dict[Future[list[dict[str, Any]]], int] = {}

    def submit() -> None:
        index = next(queue, None)
        if index is not None:
            running[executor.submit(run_chunk, data, index)] = index

    try:
        for _ in range(window):
            submit()
        while running:
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in sorted(finished, key=running.__getitem__):
                index = running.pop(future)
                keep(index, future.result())
                submit()
    except BaseException:
        for future in running:
            future.cancel()
        raise


PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _worker_init(parent: int) -> None:
    """Initializer of the pool's workers: the parent handles Ctrl-C (the workers
    ignore SIGINT, and die on SIGTERM), and a worker exits when the parent dies."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    exit_with_parent(parent)


def exit_with_parent(parent: int, *, prctl: bool = True, every: float = 0.5) -> None:
    """Make this process exit when process ``parent`` is gone.

    On Linux the kernel sends SIGKILL when the parent dies
    (``PR_SET_PDEATHSIG``, unless ``prctl`` is false); everywhere a daemon
    thread checks every ``every`` seconds that this process's parent is
    still the one it had and that ``parent`` exists, and calls ``os._exit``
    otherwise.
    """
    if prctl and sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # no libc prctl: the thread still watches
            pass
    ppid = os.getppid()

    def gone() -> bool:
        if os.getppid() != ppid:
            return True  # reparented: the parent died
        try:
            os.kill(parent, 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            pass
        return False

    if gone():
        os._exit(1)

    def watch() -> None:
        while not gone():
            time.sleep(every)
        os._exit(1)

    threading.Thread(target=watch, name="flocknav-exit-with-parent", daemon=True).start()


def read_results(out: str | Path) -> pd.DataFrame:
    """The table of a sweep folder, in (point, trial) order.

    Reads only the chunk files its ``_sweep.json`` plans that hold what they
    should (a finished sweep's every row; a partial one's finished chunks).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    folder = Path(out)
    found = _recorded(folder)
    if not found or not isinstance(found.get("spec"), dict):
        raise ValueError(f"out: {str(out)!r} holds no sweep (no readable {SPEC_FILE})")
    _check_version(folder, found)
    try:
        spec = SweepSpec(**found["spec"])
    except (TypeError, ValueError):
        raise ValueError(f"out: {str(out)!r} holds an unreadable {SPEC_FILE}") from None
    want = schema(spec)
    present = sorted(int(m.group(1)) for n in _listing(folder) if (m := _CHUNK.fullmatch(n)))
    tables = [
        pq.read_table(_chunk_path(folder, i))
        for i in present
        if i < spec.chunks and _chunk_done(_chunk_path(folder, i), spec, i, want)
    ]
    if not tables:
        raise ValueError(f"out: {str(out)!r} holds no results")
    frame = _frame(pa.concat_tables(tables))
    return frame.sort_values(["point", "trial"], ignore_index=True)
