"""`flocknav order`: the steady-state curve from the command line."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import flocknav as fn
from flocknav.cli import app
from flocknav.order import run_order
from flocknav.params import DENSITY_3D

runner = CliRunner()
SMALL = ["order", "--agents", "30", "--transient", "20", "--steps", "30", "--trials", "2",
         "--quiet"]  # fmt: skip
POINT_KEYS = {"noise", "density", "agents", "box", "phi_mean", "phi_sem", "susceptibility",
              "binder"}  # fmt: skip


def invoke(*args: str):
    return runner.invoke(app, list(args))


def test_order_json_gives_one_point_per_noise_and_density(tmp_path):
    out = tmp_path / "order.parquet"
    result = invoke(*SMALL, "--noise", "0.5,2", "--density", "2,4", "--json", "--out", str(out))
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert set(summary) == {"agents", "box", "trials", "seconds", "points"}
    assert summary["agents"] == 30 and summary["trials"] == 2
    points = summary["points"]
    assert [(p["noise"], round(p["density"])) for p in points] == [
        (0.5, 2),
        (2.0, 2),
        (0.5, 4),
        (2.0, 4),
    ]
    assert all(set(p) == POINT_KEYS for p in points)
    # The same numbers as the API: VEM (the command's default model) at that point.
    params = fn.AlignmentParams.for_model("vem", agents=30, box=(30 / 4.0) ** 0.5, noise=2.0)
    api = run_order(params, transient=20, steps=30, trials=2, seed=0).summary()
    assert points[3]["phi_mean"] == pytest.approx(api["phi_mean"], abs=1e-15)
    assert points[3]["binder"] == pytest.approx(api["binder"], abs=1e-15)
    rows = pd.read_parquet(out)
    assert len(rows) == 8 and list(rows["point"]) == [0, 0, 1, 1, 2, 2, 3, 3]
    means = rows.groupby("point")["phi"].mean().to_numpy()
    np.testing.assert_allclose(means, [p["phi_mean"] for p in points], atol=1e-15)


def test_order_text_and_plot(tmp_path):
    plot = tmp_path / "phi.png"
    result = invoke(*SMALL, "--noise", "0,3", "--box", "3", "--include-self",
                    "--noise-model", "vectorial", "--plot", str(plot))  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "noise model vectorial  (each drone counts itself)" in result.output
    assert plot.stat().st_size > 10_000


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--noise", "1,x"], "error: noise: got '1,x', must be numbers separated by commas"),
        (["--noise", ","], "error: noise: got ',', must be at least one number"),
        (["--noise", "1,,2"], "error: noise: got '1,,2', must be numbers separated by commas"),
        (["--noise", "1_0"], "error: noise: got '1_0', must be numbers separated by commas"),
        (["--noise", "1,2,1"], "error: noise: got 1 more than once; each value must be new"),
        (["--transient", str(10**12)], "error: memory: --transient 1000000000000 + --steps 30"),
        (["--noise", "-1"], "error: noise: got -1.0, must be"),
        (["--density", "0"], "error: density: got 0.0, must be"),
        (["--box", "3", "--density", "2"], "error: density: give either box or density"),
        (["--steps", "0"], "error: steps: got 0, must be an integer >= 1"),
        (["--every", "0"], "error: every: got 0, must be an integer >= 1"),
        (["--noise-model", "gauss"], "error: noise_model: got 'gauss', must be one of"),
        (["--model", "wvem", "--informed", "0"], "error: informed: got 0, but model wvem"),
        (["--out", "x.txt"], "error: out: got 'x.txt', must end in"),
    ],
)
def test_bad_order_options_are_refused_in_one_line(args, message):
    result = invoke(*SMALL, *args)
    assert result.exit_code == 2
    assert result.output.startswith(message), result.output
    assert len(result.output.strip().splitlines()) == 1


def test_the_physics_page_examples_run(tmp_path):
    import re
    import subprocess
    import sys
    from pathlib import Path

    page = (Path(__file__).resolve().parents[1] / "docs" / "physics.md").read_text()
    for code in re.findall(r"```python\n(.*?)```", page, flags=re.S):
        exec(compile(code, "docs/physics.md", "exec"), {})
    flat, cube = re.findall(r"```bash\n(.*?)```", page, flags=re.S)
    exe = Path(sys.executable).parent / "flocknav"
    out = {}
    for name, command in (("flat", flat), ("cube", cube)):
        assert command.startswith("flocknav order ")
        done = subprocess.run(command.replace("flocknav", str(exe), 1).split(), cwd=tmp_path,
                              capture_output=True, text=True, check=False)  # fmt: skip
        assert done.returncode == 0, done.stderr
        out[name] = done.stdout
    assert (tmp_path / "phi.png").stat().st_size > 10_000
    assert "noise model angular  (each drone counts itself)" in out["flat"]
    assert "noise model angular  in 3D" in out["cube"]
    phi = [float(line.split()[3]) for line in out["cube"].splitlines()[3:6]]
    assert phi[0] > 0.9 and phi[2] < 0.1  # ordered at eta = 0.5, not at 6 (N = 400)


def test_order_records_every_point_and_writes_its_page(tmp_path):
    from flocknav.trajectory import Trajectory

    record, view = tmp_path / "r.nc", tmp_path / "r.html"
    result = invoke(*SMALL, "--noise", "1,3", "--record", str(record), "--view", str(view),
                    "--record-every", "5")  # fmt: skip
    assert result.exit_code == 0, result.output
    for k, eta in enumerate((1.0, 3.0)):
        traj = Trajectory.read(tmp_path / f"r-point{k}.nc")
        assert traj.x.shape == (2, 10, 30)  # trials, steps 0, 5, ... 45 (< 20 + 30), drones
        assert traj.config["params"]["noise"] == eta
        assert (tmp_path / f"r-point{k}.html").stat().st_size > 10_000
    assert not record.exists() and not view.exists()
    one = tmp_path / "one.nc"
    assert invoke(*SMALL, "--noise", "2", "--record", str(one)).exit_code == 0
    assert Trajectory.read(one).x.shape[0] == 2


def test_order_in_3d_takes_the_3d_density_and_equals_the_api():
    result = invoke("order", "--agents", "40", "--transient", "20", "--steps", "30",
                    "--trials", "2", "--dim", "3", "--noise", "1.5", "--json")  # fmt: skip
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    box = (40 / DENSITY_3D) ** (1 / 3)
    assert summary["box"] == pytest.approx(box, abs=1e-15)
    params = fn.AlignmentParams.for_model("vem", agents=40, box=box, noise=1.5, dim=3)
    api = run_order(params, transient=20, steps=30, trials=2, seed=0).summary()
    assert summary["points"][0]["phi_mean"] == pytest.approx(api["phi_mean"], abs=1e-15)
    assert summary["points"][0]["density"] == pytest.approx(DENSITY_3D, abs=1e-12)
