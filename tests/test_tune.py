"""flocknav tune: the optimiser, resume, refusals, common random numbers and the CLI."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from flocknav import sweeps
from flocknav.cli import app
from flocknav.params import parse_weights
from flocknav.tune import (
    HOP_WEIGHTS,
    OBJECTIVES,
    Evaluation,
    Evaluator,
    HopRatios,
    Objective,
    Param,
    Space,
    hop_weights,
    objective_for,
    optimise,
    parse_params,
    parse_set,
    tune,
)

pytest.importorskip("optuna")

runner = CliRunner()
TINY = {"agents": 30, "max_steps": 400}  # a few ms a trial


def bowl(values):
    """A cheap objective with its minimum 0 at x = 1.5, y = -2."""
    x, y = values["x"], values["y"]
    return Evaluation((x - 1.5) ** 2 + (y + 2.0) ** 2, 0.0, (0.0,))


SPACE = Space((Param("x", -5.0, 5.0), Param("y", -5.0, 5.0)))


# --- the optimiser on a synthetic objective -----------------------------------------


def test_optimiser_finds_a_known_minimum():
    study = optimise(SPACE, bowl, budget=80, seed=3)
    assert len(study.trials) == 80
    assert study.best_value < 0.1
    assert study.best_params["x"] == pytest.approx(1.5, abs=0.35)
    assert study.best_params["y"] == pytest.approx(-2.0, abs=0.35)


def test_optimiser_maximises_and_every_sampler_runs():
    def cap(values):
        return Evaluation(-bowl(values).objective, 0.0, (0.0,))

    for sampler in ("tpe", "cmaes", "random"):
        study = optimise(SPACE, cap, budget=25, seed=1, sampler=sampler, direction="maximize")
        assert study.best_value > -2.0, sampler
        again = optimise(SPACE, cap, budget=25, seed=1, sampler=sampler, direction="maximize")
        assert [t.params for t in again.trials] == [t.params for t in study.trials], sampler


def test_resume_continues_the_same_study(tmp_path):
    db = tmp_path / "study.db"
    first = optimise(SPACE, bowl, budget=3, seed=0, storage=db)
    head = [(t.params, t.value) for t in first.trials]
    study = optimise(SPACE, bowl, budget=6, seed=0, storage=db)
    assert len(study.trials) == 6
    assert [(t.params, t.value) for t in study.trials[:3]] == head
    # A resumed study proposes what an uninterrupted one does.
    straight = optimise(SPACE, bowl, budget=6, seed=0)
    assert [t.params for t in straight.trials] == [t.params for t in study.trials]
    # A budget already reached runs nothing.
    assert len(optimise(SPACE, bowl, budget=4, seed=0, storage=db).trials) == 6


def test_a_killed_evaluation_is_redrawn_on_resume(tmp_path):
    """An evaluation left "running" by a killed process is redone, not a spent draw."""
    import optuna

    db = tmp_path / "study.db"
    optimise(SPACE, bowl, budget=2, seed=0, storage=db)
    study = optuna.load_study(study_name="flocknav-tune", storage=f"sqlite:///{db}")
    study.ask(SPACE.distributions())  # as if killed in the middle of evaluation 3
    resumed = optimise(SPACE, bowl, budget=5, seed=0, storage=db)
    straight = optimise(SPACE, bowl, budget=5, seed=0)
    done = [t.params for t in resumed.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert done == [t.params for t in straight.trials]


def test_a_mismatched_study_file_is_refused(tmp_path):
    db = tmp_path / "study.db"
    optimise(SPACE, bowl, budget=2, seed=0, storage=db, spec={"trials": 5})
    with pytest.raises(ValueError, match=r"study: .* holds a tuning with trials = 5, not 6"):
        optimise(SPACE, bowl, budget=2, seed=0, storage=db, spec={"trials": 6})
    with pytest.raises(ValueError, match="holds a tuning with seed = 0, not 1"):
        optimise(SPACE, bowl, budget=2, seed=1, storage=db, spec={"trials": 5})
    other = Space((Param("x", -5.0, 4.0), Param("y", -5.0, 5.0)))
    with pytest.raises(ValueError, match="holds a tuning with params"):
        optimise(other, bowl, budget=2, seed=0, storage=db, spec={"trials": 5})
    junk = tmp_path / "junk.db"
    junk.write_text("not a database")
    with pytest.raises(ValueError, match="study: cannot open"):
        optimise(SPACE, bowl, budget=1, storage=junk)


def test_invalid_candidates_are_recorded_and_skipped():
    def picky(values):
        if values["x"] < 0:
            raise ValueError("x: got a negative value")
        return bowl(values)

    study = optimise(SPACE, picky, budget=10, seed=0)
    done = [t for t in study.trials if t.state.name == "COMPLETE"]
    failed = [t for t in study.trials if t.state.name == "FAIL"]
    assert len(done) == 10 and failed
    assert all(t.user_attrs["error"].startswith("x: got") for t in failed)
    with pytest.raises(ValueError, match="candidates in a row were invalid"):
        optimise(SPACE, lambda v: picky({"x": -1.0, "y": 0.0}), budget=2, seed=0)


def test_an_interrupted_evaluation_is_marked_and_the_rest_kept(tmp_path):
    db = tmp_path / "study.db"
    calls = []

    def stops(values):
        calls.append(values)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return bowl(values)

    with pytest.raises(KeyboardInterrupt):
        optimise(SPACE, stops, budget=5, seed=0, storage=db)
    study = optimise(SPACE, bowl, budget=5, seed=0, storage=db)
    states = [t.state.name for t in study.trials]
    assert states == ["COMPLETE", "COMPLETE", "FAIL", *["COMPLETE"] * 3]
    assert study.trials[2].user_attrs["interrupted"] is True
    # The interrupted draw is drawn again: the same candidates as without the interruption.
    straight = optimise(SPACE, bowl, budget=5, seed=0)
    done = [t.params for t in study.trials if t.state.name == "COMPLETE"]
    assert done == [t.params for t in straight.trials]


# --- the space ------------------------------------------------------------------------


def test_params_take_default_bounds_and_integer_keys_stay_integers():
    space = parse_params("align", "k_alpha,radius,informed=1:3,noise=0.1:1:log", {})
    by = {p.name: p for p in space.params}
    assert (by["k_alpha"].low, by["k_alpha"].high, by["k_alpha"].log) == (1.0, 100.0, True)
    assert (by["radius"].low, by["radius"].high, by["radius"].log) == (0.3, 3.0, False)
    assert by["informed"].integer and not by["k_alpha"].integer
    assert by["noise"].log
    values = space.values({"k_alpha": 3, "radius": 1.0, "informed": 2.0, "noise": 0.5})
    assert isinstance(values["informed"], int) and isinstance(values["k_alpha"], float)
    assert type(space.distributions()["informed"]).__name__ == "IntDistribution"


@pytest.mark.parametrize(
    ("text", "fixed", "message"),
    [
        ("speedy", {}, "speedy: unknown key for align; tunable keys: agents"),
        ("model", {}, "model: is a str key, not numeric"),
        ("include_self", {}, "include_self: is a bool key, not numeric"),
        ("k_alpha=5:1", {}, "k_alpha: got bounds 5:1, must be lo:hi with lo < hi"),
        ("k_alpha=2:2", {}, "k_alpha: got bounds 2:2"),
        ("k_alpha=0:10", {}, "k_alpha: got bounds 0:10 on a log scale, must be > 0"),
        ("k_alpha=1:inf", {}, "k_alpha: got bound 'inf', must be a finite number"),
        ("k_alpha=1:x", {}, "k_alpha: got bound 'x', must be a number"),
        ("k_alpha=1", {}, "k_alpha: got bounds '1', must be lo:hi"),
        ("noise=0:1:cubic", {}, "noise: got scale 'cubic'"),
        ("agents", {}, "agents: has no default bounds; give them as agents=lo:hi"),
        ("agents=10.5:40", {}, "agents: got low 10.5, must be an integer"),
        ("k_alpha", {"k_alpha": 3.0}, "k_alpha: is both tuned (--params) and fixed"),
        ("k_alpha,k_alpha", {}, "params: got 'k_alpha' twice"),
        ("hop_weights", {}, "hop_weights: can be tuned only with the hop-count hierarchy"),
        ("", {}, "params: got ''"),
    ],
)
def test_bad_params_are_refused_in_one_line(text, fixed, message):
    with pytest.raises(ValueError) as info:
        parse_params("align", text, fixed)
    assert str(info.value).startswith(message) and "\n" not in str(info.value)


def test_set_values_take_the_keys_types():
    got = parse_set("align", ["agents=30", "k_alpha=2.5", "model=wvem", "include_self=on"])
    assert got == {"agents": 30, "k_alpha": 2.5, "model": "wvem", "include_self": True}
    with pytest.raises(ValueError, match="agents: got 'x', must be an integer"):
        parse_set("align", ["agents=x"])
    # A number too large for a float: parse_real's own refusal, not a bare "a number".
    with pytest.raises(ValueError, match=r"noise: got '1e400', must be a number at most 1.798e"):
        parse_set("align", ["noise=1e400"])
    with pytest.raises(ValueError, match="regulation: got 'maybe', must be true or false"):
        parse_set("avoid", ["regulation=maybe"])
    with pytest.raises(ValueError, match=r"noise: got 'x', must be a number$"):
        parse_set("align", ["noise=x"])
    with pytest.raises(ValueError, match="set: unknown key 'bogus' for align"):
        parse_set("align", ["bogus=1"])
    with pytest.raises(ValueError, match="set: got 'agents', must be key=value"):
        parse_set("align", ["agents"])


# --- hop weights ----------------------------------------------------------------------


def test_ratios_make_strictly_decreasing_weights_ending_in_one():
    assert hop_weights([2.0, 3.0]) == (6.0, 3.0, 1.0)
    assert hop_weights([1.5]) == (1.5, 1.0)
    rng = np.random.default_rng(0)
    for _ in range(200):
        ratios = np.exp(rng.uniform(math.log(1.05), math.log(20.0), rng.integers(1, 8)))
        w = hop_weights(ratios)
        assert len(w) == len(ratios) + 1 and w[-1] == 1.0
        assert all(a > b for a, b in itertools.pairwise(w))
        assert np.allclose(np.array(w[:-1]) / np.array(w[1:]), ratios)


def test_the_space_passes_hop_weights_as_a_string_of_repr_floats():
    space = Space((), HopRatios(3))
    assert set(space.distributions()) == {"hop_ratio_0", "hop_ratio_1", "hop_ratio_2"}
    values = space.values({"hop_ratio_0": 2.0, "hop_ratio_1": 2.5, "hop_ratio_2": 4.0})
    assert values == {HOP_WEIGHTS: "20.0,10.0,4.0,1.0"}
    assert parse_weights(HOP_WEIGHTS, values[HOP_WEIGHTS]) == (20.0, 10.0, 4.0, 1.0)
    with pytest.raises(ValueError, match="hop_weights: got ratio bounds 1:5, must have lo > 1"):
        HopRatios(2, 1.0, 5.0)


def test_hop_weights_tune_end_to_end():
    space = parse_params("align", "hop_weights=1.1:10", {"hops": 2})
    assert space.hop == HopRatios(2, 1.1, 10.0)
    r = tune("align", {**TINY, "hops": 2}, space, trials=3, budget=3, seed=0)
    weights = parse_weights(HOP_WEIGHTS, r.best[HOP_WEIGHTS])
    assert len(weights) == 3 and weights[-1] == 1.0 and weights[0] > weights[1] > 1.0
    assert math.isfinite(r.default_objective)  # hops = 2: the default is k_alpha, k_beta, k_gamma
    table = r.table()
    assert {"hop_weights", "hop_ratio_0", "hop_ratio_1"} <= set(table.columns)


# --- objectives, censoring, common random numbers ------------------------------------


@pytest.mark.parametrize("kind", ["align", "navigate", "avoid"])
def test_every_objective_is_a_column_of_the_sweep_rows(kind):
    names = sweeps.schema(sweeps.SweepSpec(kind, {}, trials=1)).names
    for objective in OBJECTIVES[kind].values():
        assert objective.column in names, objective.name
        assert objective.direction in ("minimize", "maximize")
    assert objective_for("align").direction == "minimize"
    assert objective_for("navigate").direction == "maximize"
    assert objective_for("avoid", "dis").direction == "maximize"
    assert objective_for("avoid", "dis", "min").direction == "minimize"


def test_censored_trials_count_as_max_steps():
    frame = pd.DataFrame({
        "k_con": pd.array([10, None, 30, None], dtype="Int64"), "max_steps": [100] * 4,
        "converged": [True, False, True, False],
    })  # fmt: skip
    mean = objective_for("align", "mean_k_con")
    values = mean.per_trial(frame)
    assert values.tolist() == [10.0, 100.0, 30.0, 100.0]
    e = Evaluation.of(values, mean)
    assert e.objective == 60.0 and e.stderr == pytest.approx(np.std(values, ddof=1) / 2)
    assert Evaluation.of(values, objective_for("align", "median_k_con")).objective == 65.0
    assert Evaluation.of(values, objective_for("align", "p75_k_con")).objective == 100.0
    converged = objective_for("align", "converged")
    assert Evaluation.of(converged.per_trial(frame), converged).objective == 0.5


def test_a_run_where_nobody_converges_scores_max_steps():
    ev = Evaluator("align", {**TINY, "max_steps": 5}, objective_for("align"), trials=3)
    got = ev({})
    assert got.values == (5.0, 5.0, 5.0) and got.objective == 5.0


def test_common_random_numbers_the_same_candidate_gives_the_same_value():
    ev = Evaluator("align", TINY, objective_for("align"), trials=4, seed=2)
    a, b = ev({"k_alpha": 20.0}), ev({"k_alpha": 20.0})
    assert a.values == b.values and a.objective == b.objective
    # ... and the trials are those of the sweeps (and of flocknav align): streams 0..n-1.
    table = sweeps.sweep(sweeps.SweepSpec("align", {**TINY, "k_alpha": 20.0}, trials=4, seed=2),
                         workers=1)  # fmt: skip
    assert a.values == tuple(objective_for("align").per_trial(table).tolist())
    chunked = Evaluator("align", TINY, objective_for("align"), trials=4, seed=2, chunk=1)
    assert chunked({"k_alpha": 20.0}).values == a.values


def test_tune_compares_the_best_with_the_defaults_on_paired_trials():
    r = tune("align", TINY, "k_alpha,k_beta", trials=4, budget=4, seed=1)
    table = r.table()
    done = table[table["state"] == "complete"]
    assert r.evaluations == len(done) == 4
    assert r.objective == done["objective"].min()
    assert r.default == {"k_alpha": 10.0, "k_beta": 5.0}
    assert r.difference == pytest.approx(r.objective - r.default_objective)
    best = np.array(r.study.best_trial.user_attrs["values"])
    base = np.array(r.study.user_attrs["default"]["values"])
    assert r.difference_stderr == pytest.approx(np.std(best - base, ddof=1) / 2)
    # The default, evaluated on the same trials, is what a plain evaluation gives.
    plain = Evaluator("align", TINY, objective_for("align"), trials=4, seed=1)({})
    assert plain.objective == r.default_objective
    summary = r.summary()
    assert set(summary) >= {"best", "objective", "stderr", "evaluations", "default"}


def test_a_process_pool_gives_the_same_study_as_one_process():
    one = tune("align", TINY, "k_beta", trials=4, budget=3, seed=0, workers=1)
    two = tune("align", TINY, "k_beta", trials=4, budget=3, seed=0, workers=2)
    assert one.table()["objective"].tolist() == two.table()["objective"].tolist()
    assert one.best == two.best


def test_importing_flocknav_does_not_import_optuna():
    code = "import sys, flocknav, flocknav.tune, flocknav.cli; print('optuna' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"


def test_objective_rejects_unknown_names():
    with pytest.raises(ValueError, match="objective: got 'speed', must be one of mean_k_con"):
        objective_for("align", "speed")
    assert isinstance(objective_for("navigate", "followers"), Objective)


# --- the command line -----------------------------------------------------------------

BASE = ["tune", "align", "--set", "agents=30", "--set", "max_steps=400", "--trials", "3",
        "--budget", "3", "--quiet"]  # fmt: skip


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--params", "speedy"], "speedy: unknown key for align"),
        (["--params", "model"], "model: is a str key, not numeric"),
        (["--params", "k_alpha=1:x"], "k_alpha: got bound 'x', must be a number"),
        (["--params", "k_alpha=9:2"], "k_alpha: got bounds 9:2, must be lo:hi with lo < hi"),
        (["--params", "k_alpha", "--budget", "0"], "budget: got 0"),
        (["--params", "hop_weights"], "hop_weights: can be tuned only with"),
        (["--params", "k_alpha", "--set", "k_alpha=2"], "k_alpha: is both tuned"),
        (["--params", "k_alpha", "--set", "model=vem"], "params: the candidate"),
        (["--params", "k_alpha", "--objective", "followers"], "objective: got 'followers'"),
        (["--params", "k_alpha", "--sampler", "grid"], "sampler: got 'grid'"),
        (["--params", "k_alpha", "--out", "x.txt"], "out: got 'x.txt'"),
        (["--params", "k_alpha", "--set", "agents=many"], "agents: got 'many'"),
        (["--params", "k_alpha", "--set", "agents=40"], "set: agents given twice"),
        (["--params", "radius=-1:2"], "params: the bounds of radius reach invalid values"),
        (
            ["--params", "hop_weights=1.01:1e300", "--set", "hops=3"],
            "params: the bounds of hop_weights",
        ),
        (["--params", "k_alpha", "--plot", "s.db", "--study", "s.db"], "plot: got 's.db'"),
    ],
)
def test_cli_bad_inputs_exit_2_with_one_line(args, message):
    result = runner.invoke(app, [*BASE, *args])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {message}"), result.stderr
    assert "Traceback" not in result.output


def test_cli_refuses_a_study_file_of_another_tuning(tmp_path):
    db = tmp_path / "t.db"
    assert runner.invoke(app, [*BASE, "--params", "k_alpha", "--study", str(db)]).exit_code == 0
    result = runner.invoke(app, [*BASE, "--params", "k_beta", "--study", str(db)])
    assert result.exit_code == 2
    assert result.stderr.startswith("error: study: ") and "holds a tuning with params" in (
        result.stderr
    )
    again = runner.invoke(app, [*BASE, "--params", "k_alpha", "--study", str(db), "--budget", "5",
                                "--json"])  # fmt: skip
    assert again.exit_code == 0 and json.loads(again.stdout)["evaluations"] == 5


def test_cli_without_a_traceback_from_a_fresh_process():
    done = subprocess.run([sys.executable, "-m", "flocknav", "tune", "align", "--params",
                           "k_alpha=0:10"], capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines() == [
        "error: k_alpha: got bounds 0:10 on a log scale, must be > 0 (or add :linear)"
    ]


def test_cli_run_writes_json_table_and_figure(tmp_path):
    out, fig = tmp_path / "evals.parquet", tmp_path / "tune.png"
    result = runner.invoke(app, [*BASE, "--params", "k_alpha,k_beta,radius", "--budget", "5",
                                 "--json", "--out", str(out), "--plot", str(fig)])  # fmt: skip
    assert result.exit_code == 0, result.output
    s = json.loads(result.stdout)
    assert set(s) >= {"best", "objective", "stderr", "evaluations", "default", "difference",
                      "difference_stderr"}  # fmt: skip
    assert set(s["best"]) == {"k_alpha", "k_beta", "radius"} and s["evaluations"] == 5
    assert set(s["default"]) >= {"params", "objective", "stderr"}
    table = pd.read_parquet(out)
    assert len(table) == 5 and {"number", "k_alpha", "objective", "stderr", "state",
                                "duration"} <= set(table.columns)  # fmt: skip
    assert s["objective"] == table["objective"].min()
    row = table.loc[table["objective"].idxmin()]
    assert s["best"]["k_alpha"] == row["k_alpha"] and s["stderr"] == row["stderr"]
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = runner.invoke(app, [*BASE, "--params", "k_beta"])
    assert text.exit_code == 0
    assert "best - default" in text.stdout and "counts as max_steps" in text.stdout


def test_cli_flights_tune_their_own_objectives():
    result = runner.invoke(app, ["tune", "avoid", "--params", "k_beta", "--trials", "2",
                                 "--budget", "2", "--set", "max_steps=60", "--json",
                                 "--quiet"])  # fmt: skip
    assert result.exit_code == 0, result.output
    s = json.loads(result.stdout)
    assert s["objective_name"] == "dis" and s["direction"] == "maximize"
    assert s["evaluations"] == 2 and math.isfinite(s["objective"])


def test_cli_config_gives_fixed_options_and_batch_defaults(tmp_path):
    cfg = tmp_path / "tune.toml"
    cfg.write_text("agents = 30\nmax_steps = 400\ntrials = 2\nseed = 3\n")
    result = runner.invoke(app, ["tune", "align", "--config", str(cfg), "--params", "k_beta",
                                 "--budget", "2", "--json", "--quiet"])  # fmt: skip
    assert result.exit_code == 0, result.output
    s = json.loads(result.stdout)
    assert (s["trials"], s["seed"]) == (2, 3)
    cfg.write_text("agents = 30\nrecord_every = 5\n")
    bad = runner.invoke(app, ["tune", "align", "--config", str(cfg), "--params", "k_beta"])
    assert bad.exit_code == 2 and bad.stderr.startswith("error: config: unknown key 'record_every'")


# --- checked once, quietly, in the user's terms --------------------------------------------


def test_the_cli_checks_the_set_up_and_opens_the_study_once(monkeypatch, tmp_path):
    from flocknav import tune as tuning

    calls = {"check_setup": 0, "open_study": 0, "default_values": 0}
    for name in calls:
        real = getattr(tuning, name)

        def counted(*args, _real=real, _name=name, **kwargs):
            calls[_name] += 1
            return _real(*args, **kwargs)

        monkeypatch.setattr(tuning, name, counted)
    result = runner.invoke(app, [*BASE, "--params", "k_beta", "--study", str(tmp_path / "s.db")])
    assert result.exit_code == 0, result.output
    assert calls == {"check_setup": 1, "open_study": 1, "default_values": 1}


def test_prepare_checks_everything_and_run_gives_what_tune_gives():
    from flocknav.tune import Tuning, prepare

    kwargs = {"trials": 2, "budget": 2, "seed": 0, "workers": 1, "storage": None,
              "sampler": "tpe", "direction": None}  # fmt: skip
    plan = prepare("align", TINY, "k_beta", None, **kwargs)
    assert isinstance(plan, Tuning) and plan.defaults == {"k_beta": 5.0}
    assert plan.study.user_attrs["spec"]["kind"] == "align"
    ran = plan.run()
    again = tune("align", TINY, "k_beta", trials=2, budget=2, seed=0)
    assert ran.table()["objective"].tolist() == again.table()["objective"].tolist()
    with pytest.raises(ValueError, match="budget: got 0"):
        prepare("align", TINY, "k_beta", None, **{**kwargs, "budget": 0})


SHORT = ["tune", "align", "--set", "agents=20", "--set", "max_steps=20", "--trials", "2",
         "--quiet"]  # fmt: skip


@pytest.mark.parametrize("sampler", ["tpe", "cmaes"])
def test_optunas_own_warnings_stay_inside_the_tuning(recwarn, tmp_path, sampler):
    # Nobody converges in 20 steps: every evaluation is equal, and so are the
    # importances of the three tuned keys that the figure asks Optuna for.
    import warnings

    filters_before = list(warnings.filters)
    fig = tmp_path / "t.png"
    result = runner.invoke(app, [*SHORT, "--params", "k_alpha,k_beta,radius", "--budget", "4",
                                 "--plot", str(fig), "--sampler", sampler])  # fmt: skip
    assert result.exit_code == 0, result.output
    optuna_said = [str(w.message) for w in recwarn if "optuna" in w.filename
                   or "quantiles" in str(w.message)]  # fmt: skip
    assert optuna_said == [] and fig.exists()
    # Not a global filter: the warning filters are as they were, and a warning of the
    # user's own still reaches them.
    assert warnings.filters == filters_before
    warnings.warn("the user's own", UserWarning, stacklevel=1)
    assert [str(w.message) for w in recwarn][-1] == "the user's own"


def test_the_figure_of_a_short_study_does_not_warn_from_a_fresh_process(tmp_path):
    code = (
        "import warnings; warnings.simplefilter('always');"
        "import matplotlib; matplotlib.use('Agg');"
        "from flocknav.tune import tune, figure;"
        "r = tune('align', {'agents': 20, 'max_steps': 20}, 'k_alpha,k_beta,radius', trials=2,"
        " budget=4); figure(r)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "Warning" not in done.stderr, done.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["navigate", "--set", "agents=1", "--set", "informed=1", "--params", "k_beta",
          "--objective", "min_distance"],
         "objective: got 'min_distance' with agents = 1, but it needs agents >= 2"),
        (["avoid", "--set", "informed=1", "--params", "agents=1:5", "--objective",
          "min_distance"],
         "objective: got 'min_distance', which needs agents >= 2, but the bounds of agents "
         "start at 1"),
    ],
)  # fmt: skip
def test_an_objective_the_set_up_cannot_measure_is_refused_up_front(args, message):
    result = runner.invoke(app, ["tune", *args, "--set", "max_steps=30", "--trials", "2",
                                 "--budget", "2", "--quiet"])  # fmt: skip
    assert result.exit_code == 2, result.output
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert result.stderr.startswith(f"error: {message}"), result.stderr
    assert "narrow the bounds" not in result.stderr
    # Two drones have a closest pair.
    ok = runner.invoke(app, ["tune", "navigate", "--set", "agents=2", "--set", "informed=1",
                             "--set", "max_steps=30", "--params", "k_beta", "--objective",
                             "min_distance", "--trials", "2", "--budget", "1",
                             "--quiet"])  # fmt: skip
    assert ok.exit_code == 0, ok.output


def test_a_study_of_another_command_says_so(tmp_path):
    db = tmp_path / "s.db"
    assert runner.invoke(app, [*BASE, "--params", "k_beta", "--study", str(db)]).exit_code == 0
    result = runner.invoke(app, ["tune", "navigate", "--params", "k_beta", "--set",
                                 "max_steps=30", "--trials", "2", "--budget", "2", "--study",
                                 str(db)])  # fmt: skip
    assert result.exit_code == 2
    assert result.stderr.strip().splitlines() == [
        f"error: study: got {str(db)!r}, a study made for flocknav tune align, not navigate; "
        "use a new --study file (or tune align)"
    ]
    # Another objective of the same command names the objective, not its direction.
    result = runner.invoke(app, [*BASE, "--params", "k_beta", "--study", str(db), "--objective",
                                 "converged"])  # fmt: skip
    assert result.exit_code == 2 and "holds a tuning with objective = " in result.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--params", "hop_weights,k_alpha", "--set", "hops=2"],
         "params: got hop_weights and k_alpha, must tune either hop_weights or k_alpha, "
         "k_beta, k_gamma (one set of weights)"),
        (["--params", "hop_weights", "--set", "hops=2", "--set", "k_beta=3"],
         "k_beta: got 3.0 (--set/--config) while hop_weights is tuned, must not be given"),
        (["--params", "k_gamma", "--set", "hop_weights=3,2,1"],
         "hop_weights: got '3,2,1' (--set/--config) while k_gamma is tuned, must not be given"),
    ],
)  # fmt: skip
def test_two_sets_of_weights_are_refused_in_the_users_terms(args, message):
    result = runner.invoke(app, [*BASE, *args])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {message}"), result.stderr
    assert "candidate" not in lines[0]


def test_the_table_of_evaluations_is_the_records_fields():
    from dataclasses import fields

    from flocknav.tune import Record

    r = tune("align", TINY, "k_beta,informed=1:3", trials=2, budget=3, seed=0)
    table = r.table()
    own = [f.name for f in fields(Record)]
    assert list(table.columns) == [own[0], "k_beta", "informed", *own[1:]]
    assert str(table["number"].dtype) == "int64" and str(table["informed"].dtype) == "Int64"
    for name in ("k_beta", "objective", "stderr", "duration"):
        assert str(table[name].dtype) == "float64", name
    assert (table["state"] == "complete").all() and (table["error"] == "").all()
