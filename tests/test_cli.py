"""The command line: exit codes, JSON, tables, config files, errors without tracebacks."""

from __future__ import annotations

import json
import subprocess
import sys

import pandas as pd
import pytest
from typer.testing import CliRunner

from flocknav.cli import app

runner = CliRunner()
SMALL = ["align", "--agents", "40", "--trials", "3", "--workers", "2", "--quiet"]
JSON_KEYS = {"model", "agents", "box", "trials", "converged_fraction", "mean", "p25", "p50", "p75",
             "seconds"}  # fmt: skip


def invoke(*args: str):
    return runner.invoke(app, list(args))


def test_align_prints_a_summary():
    result = invoke(*SMALL)
    assert result.exit_code == 0, result.output
    assert "k_con mean" in result.output and "converged        3/3" in result.output


def test_align_json_has_the_documented_keys():
    result = invoke(*SMALL, "--json", "--model", "vem-alpha", "--max-steps", "50")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert set(summary) >= JSON_KEYS
    assert summary["model"] == "vem-alpha" and summary["agents"] == 40
    assert summary["box"] == pytest.approx(3.123)
    if summary["converged_fraction"] == 0:
        assert summary["mean"] is None and summary["p50"] is None


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_align_writes_one_row_per_trial(tmp_path, suffix):
    out = tmp_path / f"trials{suffix}"
    result = invoke(*SMALL, "--out", str(out), "--seed", "4")
    assert result.exit_code == 0, result.output
    df = pd.read_parquet(out) if suffix == ".parquet" else pd.read_csv(out)
    assert len(df) == 3 and set(df["seed"]) == {4} and df["trial"].tolist() == [0, 1, 2]
    assert {"k_con", "converged", "k_alpha", "agents", "threshold"} <= set(df.columns)
    assert not list(tmp_path.glob(".*tmp"))


BAD = [
    (["--agents", "0"], "agents: got 0"),
    (["--box", "-1"], "box: got -1.0"),
    (["--radius", "0"], "radius: got 0.0"),
    (["--radius", "nan"], "radius: got nan"),
    (["--speed", "inf"], "speed: got inf"),
    (["--k-alpha", "0"], "k_alpha: got 0.0"),
    (["--k-beta", "-2"], "k_beta: got -2.0"),
    (["--threshold", "1.5"], "threshold: got 1.5"),
    (["--noise", "-1"], "noise: got -1.0"),
    (["--patience", "0"], "patience: got 0"),
    (["--max-steps", "-1"], "max_steps: got -1"),
    (["--trials", "0"], "trials: got 0"),
    (["--workers", "0"], "workers: got 0"),
    (["--model", "boids"], "model: got 'boids'"),
    (["--update", "random"], "update: got 'random'"),
    (["--model", "vem", "--k-alpha", "3"], "k_alpha: got 3.0, but model vem fixes it"),
    (["--box", "7", "--density", "4"], "density: give either box or density"),
    (["--out", "trials.txt"], "out: got 'trials.txt'"),
]


@pytest.mark.parametrize(("args", "message"), BAD)
def test_bad_input_exits_2_with_one_line(args, message):
    result = invoke("align", *args)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {message}"), result.stderr
    assert "Traceback" not in result.output


def test_config_file_maps_onto_options(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text('model = "wvem"\nagents = 40\nk_alpha = 20\nk_beta = 2\ntrials = 2\n'
                   'max_steps = 3000\nseed = 7\n')  # fmt: skip
    result = invoke("align", "--config", str(cfg), "--json", "--quiet")
    assert result.exit_code == 0, result.output
    s = json.loads(result.stdout)
    assert (s["agents"], s["trials"]) == (40, 2)
    # Options given on the command line win over the file.
    result = invoke("align", "--config", str(cfg), "--trials", "1", "--json", "--quiet")
    assert json.loads(result.stdout)["trials"] == 1


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("agentz = 3\n", "config: unknown key 'agentz'"),
        ('agents = "many"\n', "config: agents = 'many'"),
        ("agents = 2.5\n", "config: agents = 2.5"),
        ("radius = true\n", "config: radius = True"),
        ("agents = \n", "config: "),
    ],
)
def test_bad_config_files(tmp_path, text, message):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    result = invoke("align", "--config", str(cfg))
    assert result.exit_code == 2
    assert result.stderr.strip().startswith(f"error: {message}"), result.stderr


def test_unreadable_config(tmp_path):
    result = invoke("align", "--config", str(tmp_path / "missing.toml"))
    assert result.exit_code == 2 and "config: cannot read" in result.stderr


def test_console_script_is_installed():
    done = subprocess.run(
        [sys.executable, "-m", "flocknav", "align", "--agents", "0"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert done.returncode == 2 and done.stderr.strip() == (
        "error: agents: got 0, must be an integer >= 1"
    )
