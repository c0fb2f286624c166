"""Parameter sweeps that never lose a result (a grid, or lists, times n trials).

A sweep is a set-up (``align``, ``navigate`` or ``avoid``), fixed values,
and the points to vary: the cartesian product of ``grid`` (key -> list),
combined with each entry of ``points`` (explicit dicts). Every point runs
the same trials 0 .. n-1 (stream ``SeedSequence(seed, spawn_key=(i,))``), so
points are compared on the same initial conditions.

The jobs (point, trial) are cut into chunks; each chunk is a pure function
of the sweep's spec and its index (:func:`run_chunk`), so any
``concurrent.futures.Executor`` can run it (a process pool by default, a
Dask cluster through ``Client.get_executor()``) with the same results.
Each finished chunk is written atomically as ``chunk-NNNNNN.parquet`` into
the result folder, beside ``_sweep.json`` (the resolved spec and the
package version); pandas and pyarrow read the folder as one Parquet dataset
(files starting with ``_`` or ``.`` are skipped). Rerunning the same sweep
into the same folder skips finished chunks and redoes missing or corrupt
ones, so a killed sweep loses at most the chunks in flight. A trial that
raises is recorded as failed, with its error, and the sweep goes on.

>>> spec = SweepSpec("align", {"agents": 30, "box": 2.7}, grid={"k_beta": [1.0, 5.0]},
...                  trials=2, chunk=3)
>>> table = sweep(spec, workers=1)
>>> table[["k_beta", "trial", "status"]].values.tolist()
[[1.0, 0, 'ok'], [1.0, 1, 'ok'], [5.0, 0, 'ok'], [5.0, 1, 'ok']]
"""

from __future__ import annotations

import itertools
import json
import math
import tomllib
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flocknav.files import atomic
from flocknav.params import check_int
from flocknav.setups import KEYS, KINDS, build, check_keys

if TYPE_CHECKING:
    import pandas as pd

SPEC_FILE = "_sweep.json"
RETRIES = 3  # times a broken process pool is rebuilt before the sweep gives up


@dataclass(frozen=True)
class SweepSpec:
    """What to sweep; validated when made (every point is built once up front).

    Attributes:
        kind: ``align``, ``navigate`` or ``avoid``.
        fixed: values shared by every point (flat option keys of the kind).
        grid: key -> list of values; the points are their cartesian product.
        points: explicit points (dicts), each combined with every grid point.
        trials: trials per point; seed: the root seed.
        chunk: jobs (point, trial) per result file.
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
        if isinstance(self.points, Mapping | str) or not isinstance(self.points, Sequence):
            raise ValueError(f"points: got {self.points!r}, must be a list of tables")
        for k, point in enumerate(self.points):
            if not isinstance(point, Mapping):
                raise ValueError(f"points[{k}]: got {point!r}, must be a table of values")
        # Integers given for real-valued keys become floats, so that equal
        # sweeps compare equal and every chunk file has one schema.
        types = KEYS[self.kind]
        object.__setattr__(self, "fixed", _floats(dict(self.fixed), types))
        object.__setattr__(
            self, "grid", {k: [_float(v, types.get(k)) for v in vs] if isinstance(vs, list | tuple)
                           else vs for k, vs in dict(self.grid).items()}
        )  # fmt: skip
        object.__setattr__(self, "points", [_floats(dict(p), types) for p in self.points])
        check_int("trials", self.trials, minimum=1)
        check_int("seed", self.seed, minimum=0)
        check_int("chunk", self.chunk, minimum=1)
        check_keys(self.kind, dict(self.fixed), "fixed")
        check_keys(self.kind, dict(self.grid), "grid")
        for key, values in self.grid.items():
            if isinstance(values, str) or not isinstance(values, Sequence) or len(values) == 0:
                raise ValueError(f"grid.{key}: got {values!r}, must be a non-empty list")
        for k, point in enumerate(self.points):
            check_keys(self.kind, dict(point), f"points[{k}]")
        for point_values in self.values():
            build(self.kind, point_values)  # every point's parameters are valid

    def values(self) -> list[dict[str, Any]]:
        """The option values of every point, in order."""
        keys = list(self.grid)
        grid = [dict(zip(keys, combo, strict=True)) for combo in itertools.product(
            *(self.grid[k] for k in keys))]  # fmt: skip
        explicit = [dict(p) for p in self.points] or [{}]
        return [{**self.fixed, **p, **g} for p in explicit for g in grid]

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["fixed"] = dict(self.fixed)
        d["grid"] = {k: list(v) for k, v in self.grid.items()}
        d["points"] = [dict(p) for p in self.points]
        return d

    @property
    def jobs(self) -> int:
        return len(self.values()) * self.trials

    @property
    def chunks(self) -> int:
        return -(-self.jobs // self.chunk)


def _float(value: Any, want: type | None) -> Any:
    if want is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def _floats(values: dict[str, Any], types: Mapping[str, type]) -> dict[str, Any]:
    return {k: _float(v, types.get(k)) for k, v in values.items()}


def load_spec(path: str | Path) -> SweepSpec:
    """Read a sweep from TOML: ``kind``, ``trials``, ``seed``, ``chunk``, ``[fixed]``,
    ``[grid]`` and ``[[points]]``; unknown keys and wrong types are errors."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"config: cannot read {str(path)!r}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"config: {str(path)!r} is not valid TOML: {exc}") from None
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


def run_chunk(spec: dict[str, Any], index: int) -> list[dict[str, Any]]:
    """The rows of chunk ``index`` of the sweep ``spec`` (a :meth:`SweepSpec.to_dict`).

    A plain function of plain data, so that any executor (processes, a Dask
    cluster) can run it.
    """
    s = SweepSpec(**spec)
    points = s.values()
    blank = _BLANK[s.kind]
    rows = []
    for job in range(index * s.chunk, min((index + 1) * s.chunk, s.jobs)):
        p, trial = divmod(job, s.trials)
        params, extra = build(s.kind, points[p])
        row: dict[str, Any] = {"point": p, "trial": trial, "seed": s.seed, **points[p], **blank}
        row |= {f"param_{k}": v for k, v in asdict(params).items()}
        if s.kind == "align":
            row |= {f"run_{k}": v for k, v in asdict(extra).items()}
        try:
            row |= _outcome(s.kind, params, extra, s.seed, trial)
            row |= {"status": "ok", "error": ""}
        except Exception as exc:  # recorded, not fatal: the sweep goes on
            row |= {"status": "failed", "error": f"{type(exc).__name__}: {exc}"}
        rows.append(row)
    return rows


# Every row has every outcome column (a failed trial keeps these), so that
# all chunk files share one schema.
_BLANK: dict[str, dict[str, Any]] = {
    "align": {"converged": False, "k_con": None, "steps": -1, "consistency": math.nan,
              "reference_consistency": math.nan},
    "navigate": {"steps": -1, "followers": -1, "min_distance": math.nan, "drone_collisions": -1,
                 "obstacle_collisions": -1, "dis": math.nan, "closest_approach": math.nan},
}  # fmt: skip
_BLANK["avoid"] = _BLANK["navigate"]


def _outcome(kind: str, params: Any, extra: Any, seed: int, trial: int) -> dict[str, Any]:
    from flocknav.navigation import run_flight
    from flocknav.simulate import run_trial

    if kind == "align":
        return run_trial(params, extra, seed=seed, trial=trial).outcome()
    f = run_flight(params, extra, seed=seed, trial=trial)
    return {
        **f.outcome(),
        "dis": f.dis[0] if f.dis else math.nan,
        "closest_approach": f.closest_approach[0] if f.dis else math.nan,
    }


_ARROW = {"int": "int64", "float": "float64", "float | None": "float64", "bool": "bool",
          "str": "string", "int | None": "int64"}  # fmt: skip
_OUTCOME_TYPES: dict[str, dict[str, str]] = {
    "align": {"converged": "bool", "k_con": "int64", "steps": "int64", "consistency": "float64",
              "reference_consistency": "float64"},
    "navigate": {"steps": "int64", "followers": "int64", "min_distance": "float64",
                 "drone_collisions": "int64", "obstacle_collisions": "int64", "dis": "float64",
                 "closest_approach": "float64"},
}  # fmt: skip
_OUTCOME_TYPES["avoid"] = _OUTCOME_TYPES["navigate"]


def schema(spec: SweepSpec) -> Any:
    """The one Arrow schema of every chunk of ``spec`` (so the folder is one dataset)."""
    import pyarrow as pa

    from flocknav.navigation import FlockingParams
    from flocknav.params import AlignmentParams, RunParams

    names = {"int": "int", "float": "float", "str": "str", "bool": "bool"}
    cols: list[tuple[str, str]] = [("point", "int64"), ("trial", "int64"), ("seed", "int64")]
    used = {k for p in spec.values() for k in p}
    cols += [(k, _ARROW[names[t.__name__]]) for k, t in KEYS[spec.kind].items() if k in used]
    cols += list(_OUTCOME_TYPES[spec.kind].items())
    model = AlignmentParams if spec.kind == "align" else FlockingParams
    cols += [(f"param_{f.name}", _ARROW[str(f.type)]) for f in fields(model)]
    if spec.kind == "align":
        cols += [(f"run_{f.name}", _ARROW[str(f.type)]) for f in fields(RunParams)]
    cols += [("status", "string"), ("error", "string")]
    return pa.schema([(name, pa.type_for_alias(t)) for name, t in cols])


def _frame(table: Any) -> pd.DataFrame:
    """An Arrow table as pandas, integers nullable (``k_con`` is <NA> where censored)."""
    import pandas as pd
    import pyarrow as pa

    frame: pd.DataFrame = table.to_pandas(types_mapper={pa.int64(): pd.Int64Dtype()}.get)
    return frame


def _chunk_path(out: Path, index: int) -> Path:
    return out / f"chunk-{index:06d}.parquet"


def _chunk_done(path: Path, rows: int) -> bool:
    """A chunk file that reads back with the right number of rows."""
    import pyarrow.parquet as pq

    try:
        return bool(pq.read_metadata(path).num_rows == rows)
    except Exception:  # missing, truncated, not Parquet: redo it
        return False


def _write_chunk(path: Path, rows: list[dict[str, Any]], spec: SweepSpec) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    with atomic(path) as tmp:
        pq.write_table(pa.Table.from_pylist(rows, schema=schema(spec)), tmp)


def pending(spec: SweepSpec, out: Path) -> list[int]:
    """The chunks of ``spec`` still to run in ``out`` (read only).

    Refuses a folder that holds another sweep, so results are never mixed.
    """
    marker = out / SPEC_FILE
    if marker.exists():
        try:
            found = json.loads(marker.read_text())
        except (OSError, json.JSONDecodeError):
            found = None
        if found is None or found.get("spec") != json.loads(json.dumps(spec.to_dict())):
            raise ValueError(
                f"out: {str(out)!r} holds the results of another sweep; "
                "use a new folder (or the original config) - results are never mixed"
            )
        from flocknav import __version__

        if found.get("flocknav_version") != __version__:
            raise ValueError(
                f"out: {str(out)!r} was written by flocknav {found.get('flocknav_version')}, "
                f"this is {__version__}; use a new folder - results are never mixed"
            )
    elif out.exists() and any(out.glob("chunk-*.parquet")):
        raise ValueError(
            f"out: {str(out)!r} holds chunk files but no {SPEC_FILE}; use a new folder"
        )
    elif out.exists() and not out.is_dir():
        raise ValueError(f"out: {str(out)!r} exists and is not a folder")
    return [
        i for i in range(spec.chunks)
        if not _chunk_done(_chunk_path(out, i), min(spec.chunk, spec.jobs - i * spec.chunk))
    ]  # fmt: skip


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
    cores), or the calling thread when ``workers == 1``. ``progress(done,
    total)`` counts chunks.
    """

    folder = Path(out) if out is not None else None
    todo = list(range(spec.chunks))
    if folder:
        todo = pending(spec, folder)
        _claim(spec, folder)
    data = spec.to_dict()
    done: dict[int, list[dict[str, Any]]] = {}
    finished = spec.chunks - len(todo)

    def keep(index: int, rows: list[dict[str, Any]]) -> None:
        nonlocal finished
        if folder:
            _write_chunk(_chunk_path(folder, index), rows, spec)
        else:
            done[index] = rows
        finished += 1
        if progress:
            progress(finished, spec.chunks)

    if progress:
        progress(finished, spec.chunks)
    if executor is None and (workers == 1 or not todo):
        for index in todo:
            keep(index, run_chunk(data, index))
    elif executor is not None:
        _run_on(executor, data, todo, keep)
    else:
        for attempt in range(RETRIES + 1):
            try:
                with ProcessPoolExecutor(max_workers=workers) as pool:
                    _run_on(pool, data, todo, keep)
                break
            except BrokenProcessPool:
                if attempt == RETRIES:
                    raise
                # Retry the chunks that did not make it (to disk).
                todo = pending(spec, folder) if folder else [i for i in todo if i not in done]
    if folder:
        return read_results(folder)
    import pyarrow as pa

    rows = [row for i in sorted(done) for row in done[i]]
    return _frame(pa.Table.from_pylist(rows, schema=schema(spec)))


def _run_on(
    executor: Executor,
    data: dict[str, Any],
    todo: list[int],
    keep: Callable[[int, list[dict[str, Any]]], None],
) -> None:
    futures = {executor.submit(run_chunk, data, i): i for i in todo}
    for future in as_completed(futures):
        keep(futures[future], future.result())


def read_results(out: str | Path) -> pd.DataFrame:
    """The table of a sweep folder (read as one Parquet dataset), in (point, trial) order."""
    import pyarrow.parquet as pq

    if not list(Path(out).glob("chunk-*.parquet")):
        raise ValueError(f"out: {str(out)!r} holds no results")
    frame = _frame(pq.read_table(out))
    return frame.sort_values(["point", "trial"], ignore_index=True)
