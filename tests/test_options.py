"""The one table of options: --help, config keys, sweep keys and defaults all come from it."""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from flocknav import animation, cli, options, plots, setups, sweeps, tune
from flocknav.experiments import Settings
from flocknav.navigation import FlockingParams, avoidance_scenario, navigation_scenario
from flocknav.params import AlignmentParams, RunParams
from flocknav.viewer import ViewOptions

runner = CliRunner()


def help_text(command: str) -> str:
    result = runner.invoke(cli.app, [command, "--help"])
    assert result.exit_code == 0, result.output
    return " ".join(result.stdout.split())  # undo the wrapping of long help lines


def flag(option: options.Option) -> str:
    return option.flag or "--" + option.name.replace("_", "-")


def shown_default(command: str, name: str) -> str:
    """The ``[default: ...]`` that the command's --help prints for option ``name``."""
    opt = options.option(command, name)
    match = re.search(
        re.escape(flag(opt)).replace("/", r"\s*/\s*")
        + r"\s+(?:<\w+>\s+)?"
        + re.escape(opt.help)
        + r" \[default: ([^]]*)\]",
        help_text(command),
    )
    assert match, f"{command} --help has no default for {name}"
    return match.group(1)


@pytest.mark.parametrize("command", options.COMMANDS)
def test_every_option_of_the_table_is_in_its_commands_help(command):
    text = help_text(command)
    for opt in options.for_command(command):
        assert flag(opt).replace("/", " / ") in text, (command, opt.name)
        assert " ".join(opt.help_text().split()) in text, (command, opt.name)
        shown = opt.shown_default()
        if shown is not None:
            assert shown_default(command, opt.name) == shown


@pytest.mark.parametrize("command", options.COMMANDS)
def test_the_help_lists_exactly_the_tables_options_in_order(command):
    result = runner.invoke(cli.app, [command, "--help"])
    listed = re.findall(r"^\s+(--[a-z-]+)", result.stdout, flags=re.MULTILINE)
    expected = [flag(o).split("/")[0] for o in options.for_command(command)]
    assert listed == [*expected, "--help"]


@pytest.mark.parametrize("command", options.COMMANDS)
def test_config_and_sweep_keys_are_the_tables(command):
    table = options.for_command(command)
    setup = {o.name: o.type for o in table if o.role == options.SETUP}
    batch = {o.name: o.type for o in table if o.role == options.BATCH}
    assert setups.KEYS[command] == setup
    assert sweeps.KEYS[command] == setup
    assert batch == setups.BATCH_KEYS
    config_keys = {"align": cli.ALIGN_KEYS, "navigate": cli.NAVIGATE_KEYS, "avoid": cli.AVOID_KEYS}
    assert config_keys[command] == {**setup, **batch}


@pytest.mark.parametrize("command", options.COMMANDS)
def test_a_config_file_takes_every_key_of_the_table_and_names_them_when_refused(tmp_path, command):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("no_such_key = 1\n")
    result = runner.invoke(cli.app, [command, "--config", str(cfg)])
    assert result.exit_code == 2
    allowed = result.stderr.split("allowed keys: ", 1)[1].split(" (see")[0].strip()
    table = options.for_command(command)
    keys = sorted(o.name for o in table if o.role in (options.SETUP, options.BATCH))
    assert allowed.split(", ") == keys


def test_the_flight_keys_shared_by_navigate_and_avoid():
    assert options.shared_keys(options.FLIGHTS) == setups.FLOCK_KEYS
    assert set(setups.FLOCK_KEYS) == set(setups.KEYS["navigate"]) & set(setups.KEYS["avoid"])
    assert set(setups.ALIGN_KEYS) == set(setups.KEYS["align"])


@pytest.mark.parametrize(
    ("command", "name", "value"),
    [
        ("align", "agents", AlignmentParams().agents),
        ("align", "k_alpha", AlignmentParams().k_alpha),
        ("align", "speed", AlignmentParams().speed),
        ("align", "model", AlignmentParams().model),
        ("align", "threshold", RunParams().threshold),
        ("align", "max_steps", RunParams().max_steps),
        ("navigate", "agents", FlockingParams().agents),
        ("navigate", "k_beta", FlockingParams().k_beta),
        ("navigate", "c_att", FlockingParams().c_att),
        ("navigate", "max_steps", navigation_scenario().max_steps),
        ("navigate", "laps", navigation_scenario().laps),
        ("avoid", "noise", FlockingParams().noise),
        ("avoid", "max_steps", avoidance_scenario().max_steps),
        ("avoid", "t_dis", avoidance_scenario().t_dis),
        ("avoid", "wall", avoidance_scenario().obstacles[0].point[0]),
        ("avoid", "safety", avoidance_scenario().safety),
    ],
)
def test_the_help_default_is_the_parameter_objects(command, name, value):
    assert options.default(command, name) == value
    assert shown_default(command, name) == options.format_default(value)


def test_the_defaults_that_are_not_values_are_shown_as_words():
    assert shown_default("align", "reference") == "pi/4"
    assert shown_default("align", "workers") == "all cores"
    assert shown_default("navigate", "regulation") == "on"
    assert options.default("navigate", "regulation") is FlockingParams().regulation


def test_build_uses_the_tables_defaults():
    params, run = setups.build("align", {})
    assert params.agents == options.default("align", "agents") and params.model == "wvem"
    assert run.max_steps == options.default("align", "max_steps")
    flock, scenario = setups.build("avoid", {})
    assert flock == FlockingParams()
    assert scenario.obstacles == avoidance_scenario().obstacles


def test_unknown_commands_and_options_are_refused():
    with pytest.raises(ValueError, match="command: got 'fly'"):
        options.for_command("fly")
    with pytest.raises(KeyError, match="no option 'wall'"):
        options.option("navigate", "wall")


# --- every command: animate, view, plot, reproduce, sweep and tune too -----------------------

ALL_COMMANDS = options.COMMANDS + options.OTHERS


def listed_flags(command: str) -> list[str]:
    """The long flags of the command's --help, in order (``-o, --output`` gives --output)."""
    result = runner.invoke(cli.app, [command, "--help"])
    assert result.exit_code == 0, result.output
    # (options start two spaces in; wrapped help lines further)
    return re.findall(r"^  (?:-\w, )?(--[a-z-]+)", result.stdout, flags=re.MULTILINE)


def test_every_command_of_the_cli_is_in_the_table():
    assert sorted(c.callback.__name__ for c in cli.app.registered_commands) == sorted(ALL_COMMANDS)


@pytest.mark.parametrize("command", ALL_COMMANDS)
def test_every_command_takes_exactly_the_tables_rows_in_order(command):
    rows = options.for_command(command)
    callback = next(c.callback for c in cli.app.registered_commands if c.callback.__name__ ==
                    command)  # fmt: skip
    # The command's parameters are the table's rows, nothing typed beside them.
    assert list(inspect.signature(callback).parameters) == [o.name for o in rows]
    expected = [
        (o.flag or "--" + o.name.replace("_", "-")).split("/")[0] for o in rows if not o.argument
    ]
    assert listed_flags(command) == [*expected, "--help"]
    text = help_text(command)
    for o in rows:
        assert " ".join(o.help_text().split()) in text, (command, o.name)
        if o.short:
            assert f"{o.short}, --{o.name}" in text


@pytest.mark.parametrize(
    ("command", "name", "value"),
    [
        ("animate", "trial", 0),
        ("animate", "stride", inspect.signature(animation.animate).parameters["stride"].default),
        ("animate", "fps", inspect.signature(animation.animate).parameters["fps"].default),
        ("view", "every", ViewOptions().every),
        ("view", "max_size", ViewOptions().max_size),
        ("plot", "trial", inspect.signature(plots.figure).parameters["trial"].default),
        ("reproduce", "seed", Settings().seed),
        ("reproduce", "out", Path("results")),
        ("sweep", "out", Path("sweep")),
        ("tune", "kind", "align"),
        ("tune", "trials", inspect.signature(tune.tune).parameters["trials"].default),
        ("tune", "budget", inspect.signature(tune.tune).parameters["budget"].default),
        ("tune", "seed", inspect.signature(tune.tune).parameters["seed"].default),
        ("tune", "sampler", inspect.signature(tune.tune).parameters["sampler"].default),
    ],
)
def test_the_other_commands_defaults_are_the_apis_and_their_help_shows_them(command, name, value):
    assert options.default(command, name) == value
    opt = options.option(command, name)
    assert f"[default: {options.format_default(value)}]" in " ".join(opt.help_text().split())
    assert " ".join(opt.help_text().split()) in help_text(command)


@pytest.mark.parametrize(
    ("command", "name", "shown"),
    [
        ("animate", "rotate", "a fixed view"),
        ("view", "max_frames", "all"),
        ("view", "title", "from the run"),
        ("reproduce", "trials", "each experiment's own"),
        ("reproduce", "workers", "all cores"),
        ("sweep", "workers", "all cores"),
        ("tune", "study", "none, in memory"),
    ],
)
def test_the_other_commands_defaults_that_are_words(command, name, shown):
    assert options.option(command, name).shown_default() == shown
    assert f"[default: {shown}]" in help_text(command)


def test_the_lists_in_the_help_come_from_what_they_list():
    from flocknav.animation import FPS
    from flocknav.experiments import EXPERIMENTS

    text = help_text("reproduce")
    for name in EXPERIMENTS:
        if not name.startswith("fig"):
            assert name in text, name
    assert "fig3 ... fig10" in text
    text = help_text("tune")
    for kind, objectives in tune.OBJECTIVES.items():
        assert f"{kind}: " in text and all(o in text for o in objectives)
    assert f"in {tune.HOP_BOUNDS[0]:g}:{tune.HOP_BOUNDS[1]:g}" in text
    assert "tpe, cmaes or random [default: tpe]" in text
    text = help_text("animate")
    assert all(f"{lo:g} to {hi:g}" in text for lo, hi in FPS.values())


def test_a_flag_is_off_unless_given_and_shows_one_default():
    text = help_text("animate")
    assert "[default: a fixed view]" in text and "no-rotate]" not in text
    rows = [o for c in ALL_COMMANDS for o in options.for_command(c) if o.is_flag]
    assert {o.name for o in rows} >= {"quiet", "as_json", "rotate", "quick"}
    assert all(o.value() in (None, False) for o in rows)
