"""Every experiment of the paper runs in its quick variant and writes what it documents."""

from __future__ import annotations

import json
import math

import matplotlib

matplotlib.use("Agg")

import pandas as pd
import pytest
from typer.testing import CliRunner

from flocknav.cli import app
from flocknav.experiments import EXPERIMENTS, Settings, resolve_names, write_outcome
from flocknav.experiments.weights import saturation

runner = CliRunner()


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    result = runner.invoke(
        app, ["reproduce", "all", "--quick", "--trials", "3", "--out", str(out), "--quiet"]
    )
    assert result.exit_code == 0, result.output
    return out


def test_every_module_registers_its_experiments():
    import pkgutil

    import flocknav.experiments as pkg

    modules = {m.name for m in pkgutil.iter_modules(pkg.__path__)} - {"common", "report"}
    registered = {fn.__module__.rsplit(".", 1)[1] for fn in EXPERIMENTS.values()}
    assert modules == registered
    assert list(EXPERIMENTS) == [
        "table1",
        *[f"fig{k}" for k in range(3, 11)],
        "vicsek1995",
        "chate2004",
        "hierarchy",
        "robustness",
        "3d-table1",
        "3d-radius",
        "3d-avoid",
        "3d-kbeta",
    ]


@pytest.mark.parametrize("name", list(EXPERIMENTS))
def test_each_experiment_writes_three_files(results, name):
    for suffix in (".parquet", ".json", ".png"):
        assert (results / f"{name}{suffix}").stat().st_size > 0
    table = pd.read_parquet(results / f"{name}.parquet")
    assert len(table) > 0 and "trial" in table.columns


def test_table1_json_has_the_documented_keys(results):
    rows = json.loads((results / "table1.json").read_text())
    keys = {"agents", "box", "model", "trials", "converged_fraction", "mean", "p25", "p50", "p75"}
    assert len(rows) == 9 and all(keys <= set(r) for r in rows)
    assert {r["model"] for r in rows} == {"vem", "vem-alpha", "wvem"}
    assert all(r["trials"] == 3 and 0 <= r["converged_fraction"] <= 1 for r in rows)
    wvem = [r for r in rows if r["model"] == "wvem"]
    assert all(r["reached_reference"] == 1.0 for r in wvem)
    vem = [r for r in rows if r["model"] == "vem"]
    assert all(r["reached_reference"] == 0.0 for r in vem)


def test_fig3_and_fig4_tables_hold_what_their_figures_show(results):
    assert (results / "fig3.parquet").read_bytes() != (results / "fig4.parquet").read_bytes()
    common = {"step", "drone", "trial", "seed", "agents", "reference"}

    # Figure 3: the flock at each snapshot step, one row per drone.
    fig3 = pd.read_parquet(results / "fig3.parquet")
    shown = json.loads((results / "fig3.json").read_text())
    assert common | {"x", "y", "heading", "layer"} <= set(fig3.columns)
    n = int(fig3["agents"].iloc[0])
    assert sorted(fig3["step"].unique().tolist()) == shown["snapshots"]
    assert len(fig3) == n * len(shown["snapshots"])
    for k, counts in shown["layer_counts"].items():
        layers = fig3.loc[fig3["step"] == int(k), "layer"].value_counts()
        assert [int(layers.get(code, 0)) for code in (1, 2, 3)] == list(counts.values())

    # Figure 4: every drone's deviation from the reference at every step, and Deg(k).
    fig4 = pd.read_parquet(results / "fig4.parquet")
    run = json.loads((results / "fig4.json").read_text())
    assert common | {"alpha", "deviation", "consistency"} <= set(fig4.columns)
    assert not {"x", "y", "layer"} & set(fig4.columns)
    assert sorted(fig4["step"].unique().tolist()) == list(range(run["steps"] + 1))
    assert len(fig4) == n * (run["steps"] + 1)
    assert fig4["deviation"].between(0, math.pi).all()
    assert (fig4.loc[fig4["alpha"], "deviation"] == 0).all()  # noise-free: exactly pi/4
    free = fig4[~fig4["alpha"]].groupby("step")
    deg = (math.pi - free["deviation"].mean()) / math.pi  # eq. 22 from the deviations
    assert deg.to_numpy() == pytest.approx(free["consistency"].first().to_numpy(), abs=1e-12)
    assert fig4["consistency"].iloc[-1] == pytest.approx(run["final_consistency"])


def test_sweep_summaries(results):
    fig5 = json.loads((results / "fig5.json").read_text())
    assert {"points", "optimum", "saturation"} <= set(fig5)
    assert fig5["optimum"] in [p["k_alpha"] for p in fig5["points"]]
    fig6 = json.loads((results / "fig6.json").read_text())
    assert {"points", "optimum_a", "optimum_b"} <= set(fig6)
    fig8 = json.loads((results / "fig8.json").read_text())
    assert fig8["optimal_radius"] in [p["radius"] for p in fig8["points"]]
    small = [p for p in fig8["points"] if p["radius"] <= 0.3]
    assert all(p["converged_fraction"] < 1 for p in small)  # clusters, no global alignment


def test_flight_summaries(results):
    fig9 = json.loads((results / "fig9.json").read_text())
    assert set(fig9["followers_mean"]) == {"1", "16"}
    fig10 = json.loads((results / "fig10.json").read_text())
    assert set(fig10["dis"]) == {"on", "off"} and set(fig10["closest_approach"]) == {"on", "off"}
    assert fig10["closest_approach"]["on"] > 0


def test_classic_summaries(results):
    vicsek = json.loads((results / "vicsek1995.json").read_text())
    assert set(vicsek["phi_eta"]) == {"40", "100"} and vicsek["beta_published"] == 0.45
    low, *_, high = vicsek["phi_eta"]["100"]
    assert low["phi"] > high["phi"]  # ordered at low noise
    chate = json.loads((results / "chate2004.json").read_text())
    assert set(chate["sizes"]) == {"64", "128"} and isinstance(chate["dip_seen"], bool)
    rows = pd.read_parquet(results / "chate2004.parquet")
    assert set(rows["noise_model"]) == {"vectorial"} and set(rows["speed"]) == {0.5}


def test_power_law_fit_recovers_a_known_curve():
    from flocknav.experiments.classic import fit_power_law

    eta = [0.2 * k for k in range(25)]
    phi = [0.5 * (3.2 - e) ** 0.4 if e < 3.2 else 0.01 for e in eta]
    chi = [10.0 if abs(e - 3.2) < 1e-9 else 1.0 for e in eta]  # the peak at eta_c
    fit = fit_power_law(eta, phi, chi)
    assert fit is not None
    assert fit["eta_c"] == pytest.approx(3.2, abs=1e-12)
    assert fit["beta"] == pytest.approx(0.4, abs=1e-9)
    assert fit["points"] == 8  # 1.6 <= eta < 3.2
    assert fit_power_law([1.0, 2.0], [0.5, 0.4], [1.0, 2.0]) is None


def test_report_gathers_everything(results):
    report = (results / "report.md").read_text()
    for name in EXPERIMENTS:
        assert f"]({name}.png)" in report
    assert "| 201 | 7 | wvem | 238.57 |" in report
    assert "Drones per layer (alpha / beta / gamma) in the snapshots: k = 0: 1 / " in report
    assert "the 1995 abstract quotes beta ~ 0.45" in report or "Too few ordered" in report
    assert "Binder cumulant minimum" in report


def test_saturation_rule():
    found = saturation([1, 2, 3, 4, 5], [100.0, 60.0, 52.0, 50.0, 51.0])
    assert found["optimum"] == 4 and found["saturation"] == 3
    assert saturation([1], [None])["optimum"] is None


def test_names_are_checked():
    assert resolve_names(["fig3", "all"])[0] == "fig3"
    with pytest.raises(ValueError, match="names: got 'fig2'"):
        resolve_names(["fig2"])
    result = runner.invoke(app, ["reproduce", "fig11"])
    assert result.exit_code == 2 and result.stderr.startswith("error: names: got 'fig11'")
    result = runner.invoke(app, ["reproduce", "fig3", "--trials", "0"])
    assert result.exit_code == 2 and "trials: got 0" in result.stderr


def test_outcome_files_are_replaced_atomically(tmp_path):
    outcome = EXPERIMENTS["fig7"](Settings(quick=True))
    write_outcome(outcome, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig7.json", "fig7.parquet", "fig7.png"]


def test_beyond_the_paper_reports_with_one_trial(tmp_path):
    """One trial a point has no standard error: the report says so instead of failing."""
    result = runner.invoke(
        app, ["reproduce", "hierarchy", "robustness", "--quick", "--trials", "1", "--out",
              str(tmp_path), "--quiet"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    report = (tmp_path / "report.md").read_text()
    assert "# flocknav: beyond the paper" in report
    assert "no error with one trial" in report and "± n/a" in report


def test_a_stopped_reproduce_keeps_the_finished_experiments(tmp_path):
    """SIGTERM during an experiment: the finished ones and their report stay, and it says
    what is left to run."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "r"
    proc = subprocess.Popen(
        [sys.executable, "-m", "flocknav", "reproduce", "fig3", "hierarchy", "--out", str(out),
         "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while not (out / "fig3.png").exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(1.0)  # hierarchy is under way (it runs for minutes)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "stopped by SIGTERM during hierarchy" in err
    assert "run flocknav reproduce hierarchy for the rest" in err
    assert (out / "report.md").exists() and not (out / "hierarchy.json").exists()


def _capped_means(frame, keys, cap):
    """Mean k_con per point from the raw rows, a run that never converged counted as ``cap``."""
    k = frame["k_con"].where(frame["converged"], cap).astype(float)
    return k.groupby([frame[c] for c in keys]).mean().to_dict()


def test_3d_summaries_agree_with_their_rows(results):
    """The 3D experiments' JSON summaries are what their Parquet rows give."""
    kbeta = json.loads((results / "3d-kbeta.json").read_text())
    rows = pd.read_parquet(results / "3d-kbeta.parquet")
    means = _capped_means(rows, ["dim_value", "k_beta_value"], kbeta["max_steps"])
    assert kbeta["boxes"] == {"2": 7.0, "3": 4.028}
    for d in (2, 3):
        part = kbeta[f"{d}d"]
        got = {p["k_beta"]: p["mean_capped"] for p in part["points"]}
        assert got == pytest.approx({b: m for (dd, b), m in means.items() if dd == d})
        assert part["optimum"] == min(got, key=got.__getitem__)
        assert part["optimum_mean"] == pytest.approx(min(got.values()))
        assert part["k_beta_1_mean"] == pytest.approx(got[1.0])
        assert part["gain_over_k_beta_1"] == pytest.approx(1 - min(got.values()) / got[1.0])
        assert part["spread"] == pytest.approx(max(got.values()) / min(got.values()))
        assert set(rows.loc[rows["dim_value"] == d, "dim"]) == {d}
    table = json.loads((results / "3d-table1.json").read_text())
    rows = pd.read_parquet(results / "3d-table1.parquet")
    for row in table:
        mine = rows[(rows["agents"] == row["agents"]) & (rows["model"] == row["model"])]
        assert len(mine) == row["trials"] and set(mine["dim"]) == {3}
        converged = mine.loc[mine["converged"], "k_con"]
        assert row["converged_fraction"] == pytest.approx(len(converged) / len(mine))
        if len(converged):
            assert row["mean"] == pytest.approx(converged.mean())
            assert row["ratio_to_2d"] == pytest.approx(row["mean"] / row["paper_2d_mean"])
    radius = json.loads((results / "3d-radius.json").read_text())
    rows = pd.read_parquet(results / "3d-radius.parquet")
    means = _capped_means(rows, ["radius_value"], radius["k_max"])
    got = {p["radius"]: p["mean_capped"] for p in radius["points"]}
    assert got == pytest.approx(means)
    assert radius["optimal_radius"] == min(got, key=got.__getitem__)
    avoid = json.loads((results / "3d-avoid.json").read_text())
    rows = pd.read_parquet(results / "3d-avoid.parquet")
    for d in (2, 3):
        for on in (True, False):
            mine = rows[(rows["dim_value"] == d) & (rows["regulation_value"] == on)]
            s = avoid[f"{d}d-{'on' if on else 'off'}"]
            assert len(mine) == avoid["trials"] and set(mine["dim"]) == {d}
            assert s["dis_mean"] == pytest.approx(mine["dis_0"].mean())
            assert s["closest_approach_min"] == pytest.approx(mine["closest_approach_0"].min())
            assert s["followers_mean"] == pytest.approx(mine["followers"].mean())
            assert s["drone_collisions"] == mine["drone_collisions"].sum()
