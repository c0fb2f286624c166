"""Sweeps: same results on every executor, resumable, never mixed, never lost."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from flocknav import sweeps
from flocknav.cli import app
from flocknav.sweeps import SweepSpec, load_spec, read_results, sweep

runner = CliRunner()
SPEC = SweepSpec(
    "align",
    {"agents": 50, "box": 3.5, "max_steps": 3000},
    grid={"k_alpha": [1.0, 10.0], "k_beta": [1.0, 5.0]},
    trials=4,
    chunk=3,
)


def same(a: pd.DataFrame, b: pd.DataFrame) -> bool:
    cols = sorted(a.columns)
    return list(cols) == sorted(b.columns) and a[cols].equals(b[cols])


@pytest.fixture(scope="module")
def reference() -> pd.DataFrame:
    return sweep(SPEC, workers=1)


def test_points_and_rows(reference):
    assert len(SPEC.values()) == 4 and SPEC.chunks == 6
    assert len(reference) == 16 and (reference["status"] == "ok").all()
    assert reference[["point", "trial"]].values.tolist() == [
        [p, t] for p in range(4) for t in range(4)
    ]
    assert {"k_alpha", "k_beta", "max_steps", "model", "k_con", "seed"} <= set(reference)
    assert not [c for c in reference if c.startswith(("param_", "run_"))]
    assert str(reference["k_con"].dtype) == "Int64"


def test_process_pool_dask_and_folder_give_the_same_table(tmp_path, reference):
    assert same(sweep(SPEC, workers=2), reference)
    assert same(sweep(SPEC, tmp_path / "on-disk", workers=2), reference)
    distributed = pytest.importorskip("distributed")
    with distributed.Client(
        distributed.LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None)
    ) as client:
        assert same(sweep(SPEC, executor=client.get_executor()), reference)


def test_folder_is_one_parquet_dataset_and_resumes(tmp_path, reference):
    out = tmp_path / "sweep"
    sweep(SPEC, out, workers=1)
    plain = pd.read_parquet(out).sort_values(["point", "trial"], ignore_index=True)
    pd.testing.assert_frame_equal(plain, reference, check_dtype=False)
    # Corrupt one chunk, delete another, leave a stray temporary file: only those two are redone.
    (out / "chunk-000001.parquet").write_bytes(b"PAR1 truncated")
    (out / "chunk-000004.parquet").unlink()
    (out / ".chunk-000002.parquet.999.tmp").write_bytes(b"half")
    assert sweeps.pending(SPEC, out) == [1, 4]
    seen: list[tuple[int, int]] = []
    table = sweep(SPEC, out, workers=1, progress=lambda d, t: seen.append((d, t)))
    assert same(table, reference) and seen[0] == (4, 6) and seen[-1] == (6, 6)


def test_mixed_points_and_integer_values_still_make_one_dataset(tmp_path):
    # Integers for real keys, and points that set different keys: one schema.
    spec = SweepSpec(
        "navigate",
        grid={"k_beta": [1, 16.0]},
        points=[{"r_align": 1.5}, {"noise": 0.2}],
        trials=1,
        chunk=1,
    )
    assert spec.grid["k_beta"] == [1.0, 16.0]
    out = tmp_path / "mixed"
    table = sweep(spec, out, workers=1)
    plain = pd.read_parquet(out).sort_values(["point", "trial"], ignore_index=True)
    assert {"r_align", "noise", "k_beta"} <= set(plain.columns) and len(plain) == 4
    assert plain["r_align"].isna().tolist() == [False, False, True, True]
    assert plain["noise"].tolist() == [0.1, 0.1, 0.2, 0.2]  # the parameter, default or given
    pd.testing.assert_frame_equal(plain, table, check_dtype=False)
    # An integer-for-float edit of the same sweep is the same sweep.
    again = SweepSpec("navigate", grid={"k_beta": [1.0, 16]},
                      points=[{"r_align": 1.5}, {"noise": 0.2}], trials=1, chunk=1)  # fmt: skip
    assert sweeps.pending(again, out) == []


def test_another_config_or_version_is_refused(tmp_path, monkeypatch):
    out = tmp_path / "sweep"
    sweep(SweepSpec("align", {"agents": 20, "box": 2.2}, trials=1), out, workers=1)
    other = SweepSpec("align", {"agents": 21, "box": 2.2}, trials=1)
    with pytest.raises(ValueError, match="holds the results of another sweep"):
        sweep(other, out, workers=1)
    import flocknav

    monkeypatch.setattr(flocknav, "__version__", "9.9.9")
    with pytest.raises(ValueError, match=r"was written by flocknav 0\.1\.0, this is 9\.9\.9"):
        sweep(SweepSpec("align", {"agents": 20, "box": 2.2}, trials=1), out, workers=1)


def test_a_failing_trial_is_recorded_and_the_sweep_goes_on(monkeypatch):
    real = sweeps._outcome

    def flaky(kind, params, extra, seed, trial):
        if trial == 1:
            raise RuntimeError("boom")
        return real(kind, params, extra, seed, trial)

    monkeypatch.setattr(sweeps, "_outcome", flaky)
    table = sweep(SweepSpec("align", {"agents": 20, "box": 2.2}, trials=3), workers=1)
    assert table["status"].tolist() == ["ok", "failed", "ok"]
    assert table.loc[1, "error"] == "RuntimeError: boom" and pd.isna(table.loc[1, "k_con"])


def test_flight_sweeps():
    table = sweep(SweepSpec("avoid", grid={"regulation": [True, False]}, trials=2), workers=1)
    assert table["regulation"].tolist() == [True, True, False, False]
    assert (table["closest_approach_0"] < 13).all() and (table["status"] == "ok").all()


KILLABLE = """kind = "align"
trials = 40
chunk = 1
[fixed]
agents = 201
box = 7.0
[grid]
k_alpha = [1.0, 10.0]
"""


def test_a_killed_sweep_resumes_to_the_identical_table(tmp_path):
    cfg = tmp_path / "kill.toml"
    cfg.write_text(KILLABLE)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "flocknav", "sweep", str(cfg), "--out", str(out), "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while len(list(out.glob("chunk-*.parquet"))) < 3 and time.time() < deadline:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = sorted(out.glob("chunk-*.parquet"))
    assert 3 <= len(done) < 80, "the sweep should have been killed part-way"
    for f in done:  # every file left behind reads back whole
        assert len(pd.read_parquet(f)) == 1
    result = runner.invoke(app, ["sweep", str(cfg), "--out", str(out), "--workers", "1", "--quiet"])
    assert result.exit_code == 0, result.output
    resumed = read_results(out)
    fresh = sweep(load_spec(cfg), tmp_path / "fresh", workers=2)
    assert same(resumed, fresh)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('kind = "align"\ntrials = 2\nfoo = 1\n', "config: unknown key 'foo'"),
        ("trials = 2\n", "config: "),
        ('kind = "boids"\n', "kind: got 'boids'"),
        ('kind = "align"\n[grid]\nk_alpha = []\n', "grid.k_alpha: got [], must be a non-empty"),
        ('kind = "align"\n[grid]\nk_alpha = 3\n', "grid.k_alpha: got 3"),
        ('kind = "align"\n[grid]\nk_alfa = [1]\n', "grid: unknown key 'k_alfa' for align"),
        ('kind = "align"\n[fixed]\nagents = "ten"\n', "config: fixed.agents = 'ten'"),
        ('kind = "align"\n[grid]\nradius = [1.0, -1.0]\n', "radius: got -1.0"),
        ('kind = "align"\ntrials = 0\n', "trials: got 0"),
        ('kind = "navigate"\n[fixed]\nwall = 3\n', "fixed: unknown key 'wall' for navigate"),
        ('kind = "align"\npoints = 3\n', "config: points = 3, must be a list of tables"),
        ('kind = "align"\npoints = [1]\n', "config: points = [1], must be a list of tables"),
    ],
)
def test_bad_sweep_configs_exit_2_and_write_nothing(tmp_path, text, message):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    out = tmp_path / "out"
    result = runner.invoke(app, ["sweep", str(cfg), "--out", str(out)])
    assert result.exit_code == 2
    assert result.stderr.strip().startswith(f"error: {message}"), result.stderr
    assert not out.exists()


def test_cli_sweep_and_mismatch(tmp_path):
    cfg = tmp_path / "s.toml"
    cfg.write_text('kind = "navigate"\ntrials = 2\n[grid]\nk_beta = [1.0, 16.0]\n')
    out = tmp_path / "nav"
    result = runner.invoke(app, ["sweep", str(cfg), "--out", str(out), "--workers", "2"])
    assert result.exit_code == 0 and "2 points x 2 trials = 4 rows" in result.stdout
    cfg.write_text('kind = "navigate"\ntrials = 3\n[grid]\nk_beta = [1.0, 16.0]\n')
    result = runner.invoke(app, ["sweep", str(cfg), "--out", str(out)])
    assert result.exit_code == 2 and "another sweep" in result.stderr
    assert Path(out / "_sweep.json").exists()


def test_cli_sweep_on_a_local_dask_cluster(tmp_path):
    # The README's `--scheduler local`: the same table as the process pool.
    pytest.importorskip("distributed")
    cfg = tmp_path / "s.toml"
    cfg.write_text('kind = "navigate"\ntrials = 2\n[grid]\nk_beta = [1.0, 16.0]\n')
    pool, dask = tmp_path / "pool", tmp_path / "dask"
    assert (
        runner.invoke(app, ["sweep", str(cfg), "--out", str(pool), "--workers", "1"]).exit_code == 0
    )
    result = runner.invoke(app, ["sweep", str(cfg), "--out", str(dask), "--scheduler", "local",
                                 "--workers", "1"])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "2 points x 2 trials = 4 rows" in result.stdout
    assert same(read_results(dask), read_results(pool))


_REAL_RUN_CHUNK = sweeps.run_chunk
_CRASH_MARKER: list[Path] = []


def _dying_run_chunk(spec, index):
    """The first chunk to find the marker kills its worker outright (as an OOM kill would)."""
    try:
        _CRASH_MARKER[0].unlink()
    except FileNotFoundError:
        return _REAL_RUN_CHUNK(spec, index)
    os._exit(1)


def test_a_dead_worker_is_retried(tmp_path, monkeypatch, reference):
    # Worker processes are forked, so they see the patched function and marker.
    marker = tmp_path / "crash-once"
    marker.write_text("")
    _CRASH_MARKER[:] = [marker]
    monkeypatch.setattr(sweeps, "run_chunk", _dying_run_chunk)
    table = sweep(SPEC, tmp_path / "out", workers=2)
    assert not marker.exists() and same(table, reference)


# --- robustness: bounds, sizes, identity, foreign files, orphans, workers, columns ---

SMALL = {"agents": 20, "box": 2.2, "max_steps": 400}


def _invoke_sweep(tmp_path, text, *extra):
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(text)
    out = tmp_path / "out"
    result = runner.invoke(app, ["sweep", str(cfg), "--out", str(out), "--quiet", *extra])
    return result, out


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('kind = "align"\nseed = 9223372036854775808\n', "seed: got 9223372036854775808"),
        ('kind = "align"\ntrials = 9223372036854775808\n', "trials: got 9223372036854775808"),
        ('kind = "align"\nchunk = 9223372036854775808\n', "chunk: got 9223372036854775808"),
        ('kind = "align"\n[grid]\nk_alpha = [1' + "0" * 400 + "]\n", "grid.k_alpha: got 1000"),
        ('kind = "align"\n[fixed]\nagents = 9223372036854775808\n', "agents: got 92233"),
    ],
)
def test_integers_beyond_int64_are_refused_up_front(tmp_path, text, message):
    result, out = _invoke_sweep(tmp_path, text)
    assert result.exit_code == 2, result.output
    assert result.stderr.startswith(f"error: {message}") and result.stderr.count("\n") == 1
    assert not out.exists()
    with pytest.raises(ValueError, match="seed: got 9223372036854775808"):
        SweepSpec("align", SMALL, seed=2**63)
    with pytest.raises(ValueError, match="trials: got 'x'"):
        SweepSpec("align", SMALL, trials="x")  # type: ignore[arg-type]


BIG_GRID = 'kind = "align"\ntrials = 10\n[grid]\n' + "".join(
    f"{key} = [{', '.join(str(1.0 + i) for i in range(20))}]\n"
    for key in ("k_alpha", "k_beta", "k_gamma", "radius", "speed", "box", "reference", "noise")
)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (BIG_GRID, "memory: sweep of 25600000000 points x 10 trials = 256000000000 rows needs"),
        ('kind = "align"\ntrials = 1000000000000000\n', "memory: sweep of 1 points x 1000000"),
        ('kind = "align"\ntrials = 3000000\nchunk = 1\n', "chunk: got 1, which cuts the 3000000"),
    ],
)
def test_sweeps_too_big_to_hold_or_file_are_refused_before_any_work(
    tmp_path, monkeypatch, text, message
):
    from flocknav import resources

    if message.startswith("chunk"):  # whatever this machine's memory
        monkeypatch.setattr(resources, "available_memory", lambda: 2**50)
    begin = time.perf_counter()
    result, out = _invoke_sweep(tmp_path, text)
    assert result.exit_code == 2, result.output
    assert result.stderr.startswith(f"error: {message}") and result.stderr.count("\n") == 1
    assert not out.exists() and time.perf_counter() - begin < 10


def test_a_huge_grid_is_counted_not_built(monkeypatch):
    spec = load_spec_text(BIG_GRID)
    assert spec.point_count == 20**8 and spec.jobs == 10 * 20**8
    last = spec.point(20**8 - 1)
    assert all(last[k] == 20.0 for k in spec.grid)
    with pytest.raises(IndexError):
        spec.point(20**8)
    with pytest.raises(ValueError, match="memory: sweep of 25600000000 points"):
        sweep(spec, workers=1)


def load_spec_text(text: str, name: str = "spec.toml") -> SweepSpec:
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / name
        path.write_text(text)
        return load_spec(path)


def test_a_sampled_big_sweep_records_an_invalid_point_as_failed(monkeypatch):
    # Above FULL_CHECK points only a sample is built up front: (agents 3,
    # informed 5) is not in it and must become a failed row, not a crash.
    monkeypatch.setattr(sweeps, "FULL_CHECK", 3)
    spec = SweepSpec("align", {"box": 2.2, "max_steps": 200},
                     grid={"agents": [10, 3], "informed": [1, 5]}, trials=1)  # fmt: skip
    table = sweep(spec, workers=1)
    assert table["status"].tolist() == ["ok", "ok", "ok", "failed"]
    assert table.loc[3, "error"] == "ValueError: informed: got 5, must be <= agents (3)"
    assert table.loc[3, ["point", "trial"]].tolist() == [3, 0] and pd.isna(table.loc[3, "k_con"])


ORDER_A = 'kind = "align"\ntrials = 3\nchunk = 2\n[fixed]\nagents = 20\nbox = 2.2\n' + (
    "max_steps = 400\n[grid]\nk_alpha = [2.0, 20.0]\nk_beta = [1.0, 1.5]\n"
)
ORDER_B = 'kind = "align"\nchunk = 2\ntrials = 3\n[fixed]\nmax_steps = 400\nbox = 2.2\n' + (
    "agents = 20\n[grid]\nk_beta = [1.0, 1.5]\nk_alpha = [2.0, 20.0]\n"
)


def test_key_order_in_the_config_does_not_change_the_sweep(tmp_path):
    a, b = load_spec_text(ORDER_A), load_spec_text(ORDER_B)
    assert a == b and a.to_dict() == b.to_dict() and a.digest() == b.digest()
    assert list(a.grid) == ["k_alpha", "k_beta"] and a.values() == b.values()
    # Run with one order, lose some chunks, resume with the other: the table
    # is the uninterrupted one, every (point, trial) once, values per point.
    (tmp_path / "a.toml").write_text(ORDER_A)
    (tmp_path / "b.toml").write_text(ORDER_B)
    out = tmp_path / "out"
    args = ["--out", str(out), "--workers", "1", "--quiet"]
    assert runner.invoke(app, ["sweep", str(tmp_path / "a.toml"), *args]).exit_code == 0
    for index in (1, 4):
        (out / f"chunk-00000{index}.parquet").unlink()
    result = runner.invoke(app, ["sweep", str(tmp_path / "b.toml"), *args])
    assert result.exit_code == 0 and "(4 already done)" in result.stdout, result.output
    table = read_results(out)
    assert not table.duplicated(["point", "trial"]).any() and len(table) == 12
    assert same(table, sweep(b, workers=1))
    assert table.groupby("point")[["k_alpha", "k_beta"]].nunique().eq(1).all().all()
    assert table.drop_duplicates("point")[["k_alpha", "k_beta"]].values.tolist() == [
        [2.0, 1.0], [2.0, 1.5], [20.0, 1.0], [20.0, 1.5]
    ]  # fmt: skip


def test_a_chunk_swapped_for_another_valid_chunk_is_redone(tmp_path):
    spec = load_spec_text(ORDER_A)
    out = tmp_path / "out"
    reference = sweep(spec, out, workers=1)
    # Another chunk of the same sweep (same row count) in the place of chunk 1.
    (out / "chunk-000001.parquet").write_bytes((out / "chunk-000000.parquet").read_bytes())
    # A chunk of another sweep with the same layout (agents 21) in the place of chunk 3.
    other = SweepSpec(**{**spec.to_dict(), "fixed": {**spec.fixed, "agents": 21}})
    sweep(other, tmp_path / "other", workers=1)
    (out / "chunk-000003.parquet").write_bytes(
        (tmp_path / "other" / "chunk-000003.parquet").read_bytes()
    )
    assert sweeps.pending(spec, out) == [1, 3]
    assert len(read_results(out)) == 12 - 4  # never counted
    assert same(sweep(spec, out, workers=1), reference)


def _make_foreign(out: Path, kind: str) -> str:
    if kind == "notes":
        (out / "notes.txt").write_text("remember the milk")
        return "notes.txt"
    if kind == "stray-chunk":
        (out / "chunk-999999.parquet").write_bytes((out / "chunk-000000.parquet").read_bytes())
        return "chunk-999999.parquet"
    (out / "sub").mkdir()
    return "sub"


@pytest.mark.parametrize("kind", ["notes", "stray-chunk", "folder"])
def test_a_folder_with_foreign_files_is_refused_before_any_work(tmp_path, kind):
    spec_text = ORDER_A
    (tmp_path / "a.toml").write_text(spec_text)
    out = tmp_path / "out"
    args = ["sweep", str(tmp_path / "a.toml"), "--out", str(out), "--workers", "1", "--quiet"]
    assert runner.invoke(app, args).exit_code == 0
    assert len(pd.read_parquet(out)) == 12  # the folder reads as one dataset
    (out / "chunk-000002.parquet").unlink()
    name = _make_foreign(out, kind)
    before = sorted(p.name for p in out.iterdir())
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert result.stderr == (
        f"error: out: {str(out)!r} holds {name!r}, which is not a file of this sweep; "
        "use a new or empty folder\n"
    )
    assert sorted(p.name for p in out.iterdir()) == before  # nothing was run
    # The results of the plan are read whatever else is there; a stray is never counted.
    assert len(read_results(out)) == 10


def test_a_folder_that_reproduce_filled_is_refused(tmp_path):
    out = tmp_path / "results"
    out.mkdir()
    for name in ("table1.parquet", "table1.json", "table1.png", "report.md"):
        (out / name).write_text("x")
    result, _ = _invoke_sweep(tmp_path, ORDER_A, "--out", str(out))
    assert result.exit_code == 2
    assert result.stderr.startswith(f"error: out: {str(out)!r} holds 'report.md' (and 3 more)")
    assert sorted(p.name for p in out.iterdir()) == [
        "report.md", "table1.json", "table1.parquet", "table1.png"
    ]  # fmt: skip


def test_this_sweeps_temporary_files_are_not_foreign(tmp_path):
    spec = load_spec_text(ORDER_A)
    out = tmp_path / "out"
    sweep(spec, out, workers=1)
    (out / ".chunk-000001.4242.tmp.parquet").write_bytes(b"half")  # files.atomic's name
    (out / "._sweep.4242.tmp.json").write_text("{")
    assert sweeps.pending(spec, out) == []
    (out / ".chunk-000099.4242.tmp.parquet").write_bytes(b"not of this plan")
    with pytest.raises(ValueError, match=r"holds '\.chunk-000099\.4242\.tmp\.parquet'"):
        sweeps.pending(spec, out)


def test_workers_are_capped_at_the_chunks_and_the_cores(tmp_path, monkeypatch):
    cores = os.cpu_count() or 1
    assert sweeps.plan_workers(1000, 10**6) == (
        4 * cores, f"workers capped at {4 * cores} (4 x {cores} cores)"
    )  # fmt: skip
    assert sweeps.plan_workers(1000, 2) == (2, "workers capped at 2 (chunks to run)")
    assert sweeps.plan_workers(None, 1) == (1, "")
    with pytest.raises(ValueError, match="workers: got 0"):
        sweep(SweepSpec("align", SMALL, trials=1), workers=0)
    asked: list[int] = []
    real = sweeps.ProcessPoolExecutor

    def recording(max_workers, **kwargs):
        asked.append(max_workers)
        return real(max_workers=max_workers, **kwargs)

    monkeypatch.setattr(sweeps, "ProcessPoolExecutor", recording)
    spec = SweepSpec("align", SMALL, grid={"k_beta": [1.0, 2.0]}, trials=2, chunk=2)
    sweep(spec, workers=1000)
    assert asked == [2]
    result, _ = _invoke_sweep(
        tmp_path, 'kind = "align"\ntrials = 4\nchunk = 2\n[fixed]\nagents = 20\nbox = 2.2\n',
        "--workers", "1000",
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert result.stderr == "flocknav sweep: workers capped at 2 (chunks to run)\n"


def test_sweep_tables_have_the_columns_of_the_out_tables():
    from flocknav.navigation import run_flights
    from flocknav.setups import build
    from flocknav.simulate import run_trials

    bookkeeping = {"point", "status", "error"}
    for kind, values in [("align", SMALL), ("navigate", {"agents": 8, "max_steps": 60}),
                         ("avoid", {"agents": 8, "max_steps": 60})]:  # fmt: skip
        table = sweep(SweepSpec(kind, values, trials=2), workers=1)
        params, extra = build(kind, values)
        if kind == "align":
            frame = run_trials(params, extra, trials=2, seed=0, workers=1).to_frame()
        else:
            frame = run_flights(params, extra, trials=2, seed=0, workers=1).to_frame()
        # plus a column per option that is no parameter field (max_steps of a flight)
        assert set(table.columns) - bookkeeping == set(frame.columns) | set(values), kind
        for col in frame.columns:  # the same values too
            assert _plain(table[col]) == _plain(frame[col]), col


def _plain(column: pd.Series) -> list:
    return [None if pd.isna(v) else v for v in column.astype(object)]


def test_options_that_are_not_parameter_fields_get_their_own_column():
    table = sweep(
        SweepSpec("align", {"agents": 20, "max_steps": 300},
                  points=[{"density": 4.0}, {"density": 2.0}, {"box": 3.0}], trials=1),
        workers=1,
    )  # fmt: skip
    assert _plain(table["density"]) == [4.0, 2.0, None]  # as given, empty where not
    assert table["box"].tolist() == [2.236, 3.162, 3.0]
    flights = sweep(SweepSpec("avoid", {"agents": 8, "max_steps": 60},
                              points=[{"wall": 6.0}, {}], trials=1), workers=1)  # fmt: skip
    assert flights["wall"].isna().tolist() == [False, True] and flights["wall"][0] == 6.0


def test_exit_with_parent_without_prctl(tmp_path):
    # The polling watchdog alone (no PR_SET_PDEATHSIG): the child goes when its parent does.
    script = (
        "import os, sys, time\n"
        "from flocknav.sweeps import exit_with_parent\n"
        "parent = os.getpid()\n"
        "pid = os.fork()\n"
        "if pid == 0:\n"
        "    exit_with_parent(parent, prctl=False, every=0.1)\n"
        "    time.sleep(60)\n"
        "    os._exit(0)\n"
        "print(pid, flush=True)\n"
        "time.sleep(60)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True,
                            start_new_session=True)  # fmt: skip
    try:
        child = int(proc.stdout.readline())
        assert _alive(child)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        assert _gone_within([child], 10)
    finally:
        _kill_all([proc.pid])
        proc.stdout.close()


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, ppid) of a process from /proc, or None when there is none."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    state, ppid = text.rsplit(")", 1)[1].split()[:2]
    return state, int(ppid)


def _alive(pid: int) -> bool:
    stat = _stat(pid)
    return stat is not None and stat[0] not in ("Z", "X")


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            stat = _stat(int(entry.name))
            if stat is not None and stat[1] == pid and stat[0] not in ("Z", "X"):
                found.append(int(entry.name))
    return found


def _gone_within(pids: list[int], seconds: float) -> bool:
    deadline = time.time() + seconds
    while any(_alive(p) for p in pids) and time.time() < deadline:
        time.sleep(0.1)
    return not any(_alive(p) for p in pids)


def _kill_all(pids: list[int]) -> None:
    for pid in pids:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)


# Long enough (60 trials of ~0.1 s that never converge) that a signal sent once
# the first chunk is written always lands part-way: shorter ones raced to the end.
STOPPABLE = """kind = "align"
trials = 60
chunk = 1
[fixed]
agents = 60
box = 3.8
noise = 2.0
max_steps = 20000
"""


@pytest.fixture(scope="module")
def stoppable(tmp_path_factory):
    folder = tmp_path_factory.mktemp("stoppable")
    cfg = folder / "stop.toml"
    cfg.write_text(STOPPABLE)
    return cfg, sweep(load_spec(cfg), workers=2)


@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT])
def test_a_stopped_sweep_leaves_no_workers_behind_and_resumes(tmp_path, stoppable, signum):
    cfg, fresh = stoppable
    out = tmp_path / "stopped"
    cmd = [sys.executable, "-m", "flocknav", "sweep", str(cfg), "--out", str(out), "--workers", "2"]

    # (A shell that started these tests in the background ignores SIGINT, and the
    # child would inherit that: the sweep is given Python's default handling.)
    def default_sigint() -> None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=default_sigint)  # fmt: skip
    workers: list[int] = []
    try:
        deadline = time.time() + 120
        while time.time() < deadline and proc.poll() is None:
            workers = _children(proc.pid)
            if len(workers) >= 2 and any(out.glob("chunk-*.parquet")):
                break
            time.sleep(0.05)
        assert len(workers) >= 2, "the sweep's workers should be up"
        os.kill(proc.pid, signum)
        _, stderr = proc.communicate(timeout=30)
        assert _gone_within(workers, 10), "workers outlived the sweep"
    finally:
        _kill_all([proc.pid, *workers])
        proc.communicate()
    done = sorted(out.glob("chunk-*.parquet"))
    assert 1 <= len(done) < 60, "the sweep should have been stopped part-way"
    if signum != signal.SIGKILL:  # stopped cleanly: one line, no traceback
        assert proc.returncode == 128 + signum
        assert "Traceback" not in stderr and stderr.count("\n") == 1, stderr
        assert stderr.startswith(f"flocknav sweep: stopped by {signal.Signals(signum).name}; ")
        assert stderr.rstrip().endswith("run the same command to resume")
    assert len(sweeps.pending(load_spec(cfg), out)) == 60 - len(done)  # every file kept is whole
    result = runner.invoke(app, ["sweep", str(cfg), "--out", str(out), "--workers", "2", "--quiet"])
    assert result.exit_code == 0, result.output
    resumed = read_results(out)
    assert not resumed.duplicated(["point", "trial"]).any() and same(resumed, fresh)


def test_a_key_given_in_two_places_is_refused():
    with pytest.raises(ValueError, match=r"^grid.k_beta: is also set in fixed; give each key"):
        SweepSpec("align", {"k_beta": 1.0}, grid={"k_beta": [2.0, 3.0]})
    with pytest.raises(ValueError, match=r"^grid.k_beta: is also set in points\[1\]"):
        SweepSpec("align", grid={"k_beta": [2.0]}, points=[{"k_alpha": 3.0}, {"k_beta": 4.0}])


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"grid": {"noise": [0.1, 0.3, 0.1]}},
         "grid.noise: got 0.1 more than once in [0.1, 0.3, 0.1]; each value must be new (its "
         "trials would run twice)"),
        ({"grid": {"noise": [1, 1.0]}},  # the same value once a float
         "grid.noise: got 1.0 more than once in [1, 1.0]; each value must be new (its trials "
         "would run twice)"),
        ({"points": [{"noise": 0.1}, {"noise": 0.2}, {"noise": 0.1}]},
         "points[2]: got {'noise': 0.1}, as points[0]; each point must be new (its trials would "
         "run twice)"),
    ],
)  # fmt: skip
def test_a_value_or_point_given_twice_is_refused(kw, message):
    # [grid] noise = [0.1, 0.1] ran the same trials twice, unsaid.
    with pytest.raises(ValueError) as caught:
        SweepSpec("align", {"agents": 20}, **kw)
    assert str(caught.value) == message


def test_a_sweep_file_with_a_value_twice_is_refused_before_any_work(tmp_path):
    config = tmp_path / "dup.toml"
    config.write_text('kind = "align"\ntrials = 1\n[fixed]\nagents = 20\n[grid]\n'
                      "noise = [0.1, 0.1]\n")  # fmt: skip
    result = CliRunner().invoke(app, ["sweep", str(config), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and result.stderr == (
        "error: grid.noise: got 0.1 more than once in [0.1, 0.1]; each value must be new (its "
        "trials would run twice)\n")  # fmt: skip
    assert not (tmp_path / "o").exists()
