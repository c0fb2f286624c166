"""Sweeps: same results on every executor, resumable, never mixed, never lost."""

from __future__ import annotations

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
    assert {"k_alpha", "k_beta", "param_k_alpha", "run_max_steps", "k_con", "seed"} <= set(
        reference
    )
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
    assert plain["noise"].isna().tolist() == [True, True, False, False]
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
    assert (table["closest_approach"] < 13).all() and (table["status"] == "ok").all()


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
