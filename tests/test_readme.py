"""The README is the front door: its examples must run as written."""

from __future__ import annotations

import fnmatch
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", README, flags=re.S)


def test_readme_has_the_two_quick_start_commands_and_ci_runs_the_test_one():
    bash = [line for block in blocks("bash") for line in block.splitlines()]
    install_and_run = [line for line in bash if "pip install" in line and "flocknav align" in line]
    test = [line for line in bash if 'pip install -e ".[test]"' in line and "pytest" in line]
    assert len(install_and_run) == 1 and len(test) == 1
    assert test[0] in (ROOT / ".ci" / "run").read_text()


@pytest.mark.parametrize("code", blocks("python"))
def test_python_examples_run(code):
    exec(compile(code, "README.md", "exec"), {})


def test_shell_examples_run_in_order(tmp_path):
    # In one scratch folder, in README order (later blocks read what earlier
    # ones wrote), with this interpreter's flocknav first on PATH. Install
    # lines are not rerun: the flocknav commands that follow them are.
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    ran = []
    for block in blocks("bash"):
        if "pip install" in block:
            parts = [p.strip() for line in block.splitlines() for p in line.split("&&")]
            script = "\n".join(p for p in parts if p.startswith("flocknav "))
        else:
            script = block
        if not script.strip():
            continue
        done = subprocess.run(["bash", "-e", "-c", script], capture_output=True, text=True,
                              check=False, cwd=tmp_path, env=env)  # fmt: skip
        assert done.returncode == 0, (script, done.stderr)
        ran.append(done.stdout)
    output = "\n".join(ran)
    assert "converged        100/100" in output  # the quick start's WVEM run
    for figure in ("followers        mean", "Dis (eq. 24)", "frames of trial 0", "report  "):
        assert figure in output
    assert (tmp_path / "runs" / "align.gif").stat().st_size > 10_000
    assert (tmp_path / "results" / "report.md").exists()
    assert len(pd.read_parquet(tmp_path / "runs" / "kalpha")) == 8 * 20
    # The blocks beyond the paper: the viewer, steady states, hops, tune, radio, 3D.
    for written in ("r.html", "phi.png", "hops.png"):
        assert (tmp_path / "runs" / written).stat().st_size > 1_000, written
    for line in ("best - default", "radio            ", "flocknav align: wvem  3D"):
        assert line in output, line
    # Run from a checkout, the examples leave nothing that git would pick up.
    ignored = [p.strip().strip("/") for p in (ROOT / ".gitignore").read_text().splitlines()]
    for written in tmp_path.iterdir():
        assert any(fnmatch.fnmatch(written.name, p) for p in ignored if p), written.name


def test_cluster_how_to_uses_options_that_exist():
    # Not run (they need a cluster): the commands must match the installed CLIs.
    lines = [line.strip() for block in blocks("shell") for line in block.splitlines()]
    helps = {
        "dask scheduler": [sys.executable, "-m", "distributed.cli.dask_scheduler", "--help"],
        "dask worker": [sys.executable, "-m", "distributed.cli.dask_worker", "--help"],
        "flocknav sweep": [sys.executable, "-m", "flocknav", "sweep", "--help"],
    }
    for command, argv in helps.items():
        used = [line for line in lines if line.startswith(command)]
        assert used, command
        text = subprocess.run(argv, capture_output=True, text=True, check=True).stdout
        for line in used:
            for option in re.findall(r"(?<!\S)--[a-z][a-z-]*", line):
                assert option in text, (command, option)
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert any(d.startswith("distributed") for d in extras["optional-dependencies"]["cluster"])
    assert "pip install 'flocknav[cluster]'" in "\n".join(lines)


def test_readme_3d_table_rows_at_n_101_and_201():
    """The README's 3D Table 1 (``reproduce 3d-table1``: trial i of a cell is
    ``run_trial(params, seed=0, trial=i)``) at N = 101 and 201, recomputed; N = 501
    is left to the experiment (it would take a minute here)."""
    from flocknav import AlignmentParams, run_trials
    from flocknav.params import MODELS, box_for_density

    cell = r" \| ([\d.]+)"
    rows = re.findall(r"^\| (\d+) \(([\d.]+)\)" + 4 * cell + "\u00d7", README, flags=re.M)
    assert [r[0] for r in rows] == ["101", "201", "501"]
    for agents, box, *means, ratio in rows[:2]:
        n = int(agents)
        assert f"{box_for_density(n, dim=3):.3f}" == box
        got = {}
        for model, shown in zip(MODELS, means, strict=True):
            params = AlignmentParams.for_model(model, agents=n, box=box_for_density(n, dim=3),
                                               dim=3)  # fmt: skip
            k = run_trials(params, trials=100, seed=0).to_frame()["k_con"]
            assert k.notna().all(), (n, model)  # all 100 converge
            got[model] = k.mean()
            assert abs(got[model] - float(shown)) <= 0.05 + 1e-9, (n, model)  # shown to 0.1
        assert f"{got['vem-alpha'] / got['wvem']:.1f}" == ratio
    assert "converges in all 100 trials: mean k_con 117.8" in README.replace("\n", " ")
