"""The command line: exit codes, JSON, tables, config files, errors without tracebacks."""

from __future__ import annotations

import json
import math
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
    # No update at all: nobody converges, and the statistics are null.
    result = invoke(*SMALL, "--json", "--max-steps", "0", "--patience", "1", "--model", "vem-alpha")
    none = json.loads(result.stdout)
    assert none["converged_fraction"] == 0.0
    assert none["mean"] is None and none["p25"] is None and none["p75"] is None


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_align_writes_one_row_per_trial(tmp_path, suffix):
    out = tmp_path / f"trials{suffix}"
    result = invoke(*SMALL, "--out", str(out), "--seed", "4")
    assert result.exit_code == 0, result.output
    df = pd.read_parquet(out) if suffix == ".parquet" else pd.read_csv(out)
    assert len(df) == 3 and set(df["seed"]) == {4} and df["trial"].tolist() == [0, 1, 2]
    assert {"k_con", "converged", "k_alpha", "agents", "threshold"} <= set(df.columns)
    assert not list(tmp_path.glob(".*"))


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


def test_navigate_json_keys_and_table(tmp_path):
    out = tmp_path / "flights.csv"
    result = invoke("navigate", "--trials", "3", "--json", "--quiet", "--out", str(out))
    assert result.exit_code == 0, result.output
    s = json.loads(result.stdout)
    assert {"trials", "followers_mean", "followers_min", "followers_max", "agents"} <= set(s)
    assert s["trials"] == 3 and s["agents"] == 15 and 0 <= s["followers_min"] <= 14
    assert len(pd.read_csv(out)) == 3


@pytest.mark.parametrize("flag", ["--regulation", "--no-regulation"])
def test_avoid_json_keys(flag):
    result = invoke("avoid", flag, "--trials", "2", "--json", "--quiet")
    assert result.exit_code == 0, result.output
    s = json.loads(result.stdout)
    assert {"trials", "dis_mean", "closest_approach_min", "crossed", "collisions"} <= set(s)
    assert s["regulation"] is (flag == "--regulation")


def test_flight_commands_print_their_figures():
    result = invoke("navigate", "--trials", "2", "--quiet")
    assert result.exit_code == 0 and "followers        mean" in result.output
    result = invoke("avoid", "--trials", "2", "--quiet")
    assert result.exit_code == 0 and "Dis (eq. 24)" in result.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["navigate", "--r-rep", "1.5"], "r_rep: got 1.5, must be < r_att (1.0)"),
        (["navigate", "--c-att", "-1"], "c_att: got -1.0"),
        (["navigate", "--width", "0"], "width: got 0.0"),
        (["navigate", "--trials", "0"], "trials: got 0"),
        (["avoid", "--wall", "1"], "wall: got 1.0, must be at x >= 1.917: the flock starts"),
        (["avoid", "--detection", "0"], "detection: got 0.0"),
        (["avoid", "--v-max", "nan"], "v_max: got nan"),
        (["avoid", "--out", "x.json"], "out: got 'x.json'"),
    ],
)
def test_flight_commands_refuse_bad_input(args, message):
    result = invoke(*args)
    assert result.exit_code == 2
    assert result.stderr.strip().startswith(f"error: {message}"), result.stderr


def test_flight_config_file(tmp_path):
    cfg = tmp_path / "fly.toml"
    cfg.write_text("k_beta = 1\ntrials = 2\nregulation = false\n")
    result = invoke("avoid", "--config", str(cfg), "--json", "--quiet")
    assert result.exit_code == 0, result.output
    s = json.loads(result.stdout)
    assert s["trials"] == 2 and s["regulation"] is False
    cfg.write_text("wall = 13\nlaps = 2\n")
    result = invoke("avoid", "--config", str(cfg))
    assert result.exit_code == 2 and "unknown key 'laps'" in result.stderr


def test_help_shows_the_defaults():
    result = invoke("align", "--help")
    assert result.exit_code == 0 and "[default: 201]" in result.stdout
    assert "[default: wvem]" in result.stdout


@pytest.mark.parametrize("command", ["align", "navigate"])
def test_unwritable_outputs_are_refused_before_any_work(tmp_path, command):
    folder = tmp_path / "taken.csv"
    folder.mkdir()
    result = invoke(command, "--trials", "1", "--out", str(folder))
    assert result.exit_code == 2 and result.stderr.startswith(f"error: out: '{folder}' is a folder")
    result = invoke(command, "--trials", "1", "--plot", "/proc/flocknav/figure.png")
    assert result.exit_code == 2 and "plot: cannot write" in result.stderr
    result = invoke("reproduce", "fig7", "--out", str(tmp_path / "x.csv"), "--quick")
    assert result.exit_code == 0  # a new folder may have any name
    (tmp_path / "file").write_text("")
    result = invoke("reproduce", "fig7", "--out", str(tmp_path / "file"))
    assert result.exit_code == 2 and "is a file" in result.stderr


def test_patience_longer_than_the_run_is_pointed_out():
    result = invoke(*SMALL, "--patience", "500", "--max-steps", "100")
    assert result.exit_code == 0 and "no trial can converge" in result.stdout


def test_version():
    result = invoke("--version")
    assert result.exit_code == 0 and result.stdout.strip() == "flocknav 0.1.0"


# --- numbers are written in ASCII digits, integers without a point --------------------------


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["align", "--hops", "2.0"], "hops: got '2.0', must be an integer"),
        (["navigate", "--hops", "3.0"], "hops: got '3.0', must be an integer"),
        (["order", "--hops", "2.0"], "hops: got '2.0', must be an integer"),
        (["align", "--agents", "1_000"], "agents: got '1_000', must be an integer"),
        (["align", "--trials", "\uff13"], "trials: got '\uff13', must be an integer"),
        (["align", "--noise", "1_0"], "noise: got '1_0', must be a number"),
        (["avoid", "--wall", "\uff11\uff13"], "wall: got '\uff11\uff13', must be a number"),
        (["order", "--noise", "0,\uff11"], "noise: got '0,\uff11', must be numbers"),
        (["align", "--hops", "3", "--hop-weights", "\uff120,10,5,1"], "hop_weights: got '"),
        (["align", "--hops", "3", "--hop-weights", "2_0,10,5,1"], "hop_weights: got '2_0"),
        (["animate", "x.nc", "-o", "x.gif", "--stride", "2.0"], "stride: got '2.0'"),
        (["view", "x.nc", "-o", "x.html", "--max-size", "1_0"], "max_size: got '1_0'"),
        (["tune", "--params", "k_beta", "--budget", "2.0"], "budget: got '2.0'"),
        (["tune", "--params", "k_beta", "--set", "hops=2.0"], "hops: got '2.0', must be an"),
        (["tune", "--params", "k_beta", "--set", "k_alpha=1_0"], "k_alpha: got '1_0', must be"),
        (["tune", "--params", "k_beta=1_0:20"], "k_beta: got bound '1_0', must be a number"),
    ],
)
def test_numbers_that_are_no_plain_ascii_numbers_are_refused_in_one_line(args, message):
    result = invoke(*args)
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {message}"), result.stderr


def test_the_cli_and_the_parameters_refuse_the_same_hops():
    from flocknav.params import AlignmentParams, parse_integer, parse_real, parse_weights

    with pytest.raises(ValueError, match=r"hops: got 2\.0"):
        AlignmentParams(hops=2.0)
    assert parse_integer("hops", " 3 ") == 3 and parse_real("noise", "-1e-3") == -0.001
    assert math.isnan(parse_real("noise", "nan")) and parse_real("speed", "inf") == math.inf
    for text in ("2.0", "1_000", "\uff12", "0x10", "", "1e3"):
        with pytest.raises(ValueError, match=f"hops: got {text!r}, must be an integer"):
            parse_integer("hops", text)
    for text in ("1_000", "\uff12", "0x10", "", "e5", "."):
        with pytest.raises(ValueError, match="must be a number"):
            parse_real("noise", text)
    with pytest.raises(ValueError, match="hop_weights: got '20,10,5,\uff11'"):
        parse_weights("hop_weights", "20,10,5,\uff11")


# --- k_alpha, k_beta, k_gamma given with hop_weights, at their defaults or not -------------


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (["align", "--k-alpha", "10", "--hops", "3", "--hop-weights", "20,10,5,1"], "k_alpha"),
        (["navigate", "--k-beta", "5", "--hops", "3", "--hop-weights", "20,10,5,1"], "k_beta"),
        (["avoid", "--k-gamma", "1", "--hop-weights", "3,2,1"], "k_gamma"),
        (["order", "--model", "wvem", "--k-alpha", "10", "--hop-weights", "3,2,1"], "k_alpha"),
    ],
)
def test_layer_weights_typed_at_their_defaults_with_hop_weights_are_refused(args, name):
    result = invoke(*args, "--trials", "1", "--quiet")
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {name}: got "), result.stderr
    assert "give either hop_weights or k_alpha, k_beta, k_gamma" in lines[0]


def test_a_layer_weight_in_a_config_file_with_hop_weights_is_refused(tmp_path):
    from flocknav import setups

    cfg = tmp_path / "c.toml"
    cfg.write_text("k_alpha = 10.0\nhops = 3\n")
    result = invoke("align", "--config", str(cfg), "--hop-weights", "20,10,5,1")
    assert result.exit_code == 2
    assert result.stderr.startswith("error: k_alpha: got 10.0 together with hop_weights")
    # ... and a sweep point or a tune set-up, which are built the same way.
    with pytest.raises(ValueError, match=r"k_gamma: got 1\.0 together with hop_weights"):
        setups.build("navigate", {"k_gamma": 1.0, "hop_weights": "3,2,1"})
    # No hop weights (none, or empty): the layer weights are the weights.
    assert setups.build("align", {"k_alpha": 10.0, "hop_weights": ""})[0].k_alpha == 10.0


# --- --scheduler --------------------------------------------------------------------------


@pytest.mark.parametrize("address", ["", " ", "tcp://", "host", "local "])
def test_a_scheduler_that_is_no_address_is_refused_before_any_work(tmp_path, address):
    spec = tmp_path / "s.toml"
    spec.write_text('kind = "align"\ntrials = 1\n[fixed]\nagents = 10\nmax_steps = 5\n')
    for args in (["sweep", str(spec), "--out", str(tmp_path / "out")],
                 ["tune", "--params", "k_beta", "--budget", "1"]):  # fmt: skip
        result = invoke(*args, "--scheduler", address)
        assert result.exit_code == 2, result.output
        lines = result.stderr.strip().splitlines()
        assert lines == [
            f"error: scheduler: got {address!r}, must be a Dask scheduler address HOST:PORT "
            "(such as tcp://10.0.0.5:8786) or local for a LocalCluster"
        ]
    assert not (tmp_path / "out").exists()


def test_there_is_no_progress_bar_for_one_trial(monkeypatch, capsys):
    # One flight showed a bar stuck at 0/1 that jumped to 1/1 at the end (nothing
    # counts the steps within one trial): now there is none; two or more get one.
    import io

    import flocknav.cli

    terminal = io.StringIO()
    terminal.isatty = lambda: True  # type: ignore[method-assign]
    monkeypatch.setattr(sys, "stderr", terminal)
    with flocknav.cli._progress(1, "navigate", quiet=False) as progress:
        assert progress is None
    assert terminal.getvalue() == ""
    with flocknav.cli._progress(3, "navigate", quiet=False) as progress:
        assert progress is not None
        progress(2)
    assert "2/3" in terminal.getvalue()
    with flocknav.cli._progress(3, "navigate", quiet=True) as progress:
        assert progress is None


@pytest.mark.parametrize(
    ("command", "module", "name"),
    [("align", "flocknav.simulate", "run_trials"),
     ("navigate", "flocknav.navigation", "run_flights")],
)  # fmt: skip
def test_plot_draws_from_the_recording_without_a_second_run(tmp_path, monkeypatch, command,
                                                            module, name):  # fmt: skip
    # --plot with --record-every 5 reran trial 0 recorded at every step, unsaid. It now
    # draws from the recording (as `flocknav plot FILE.nc` does); without one it reruns
    # trial 0 and says so.
    import importlib

    target = importlib.import_module(module)
    real = getattr(target, name)
    calls: list[int] = []

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(target, name, counted)
    base = [command, "--agents", "20", "--trials", "2", "--max-steps", "40", "--workers", "1",
            "--quiet"]  # fmt: skip
    png, nc = tmp_path / "a.png", tmp_path / "a.nc"
    result = invoke(*base, "--record", str(nc), "--record-every", "5", "--plot", str(png))
    assert result.exit_code == 0, result.output
    assert len(calls) == 1 and png.stat().st_size > 1000
    assert f"  figure           {png}\n" in result.stdout
    again = tmp_path / "again.png"
    assert invoke("plot", str(nc), "-o", str(again)).exit_code == 0
    import imageio.v3 as iio

    assert (iio.imread(again) == iio.imread(png)).all()  # the same figure
    calls.clear()
    result = invoke(*base, "--plot", str(png))
    assert result.exit_code == 0, result.output
    assert len(calls) == 2
    assert f"  figure           {png} (trial 0 rerun, recorded at every step)" in result.stdout
