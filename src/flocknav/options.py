"""The one table of options: name, type, default, help and the field each sets.

From :data:`OPTIONS` come the arguments and options of every command (their
order, flags and help with its ``[default: ...]``), the keys of config files
and sweeps (:mod:`flocknav.setups`) and the batch defaults. A default is read
from the parameter object or function it belongs to (a dataclass default, a
scenario's value, a keyword's default), never typed a second time.

>>> default("align", "agents"), default("navigate", "agents")
(201, 15)
>>> keys("avoid")["wall"]
<class 'float'>
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flocknav.params import DENSITY_3D, PAPER_DENSITY, AlignmentParams, RunParams

COMMANDS = ("align", "navigate", "avoid")
FLIGHTS = ("navigate", "avoid")
# Commands whose options come from the table too, but that are not set-ups of
# config files and sweeps.
OTHERS = ("order", "animate", "view", "plot", "reproduce", "sweep", "tune")

# What an option is for: a key of the set-up, how much to run, where results
# go, or what else a command needs (the file it draws, its frame rate ...).
SETUP, BATCH, OUTPUT, RUN = "setup", "batch", "output", "run"


@dataclass(frozen=True)
class Option:
    """One option of some commands.

    ``default`` reads the default where ``field`` does not name it: a
    parameter class's field (``"FlockingParams.k_beta"``) gives its own
    default (see :meth:`value`), and options without either have none.
    ``shown`` is the help's default when it is not the value itself
    (``pi/4``, ``all cores``). ``flag`` is the CLI spelling where it is not
    ``--name`` with dashes, ``short`` a one-letter spelling besides it.
    ``help`` is a text, or a function that makes it from what it lists (the
    objectives of ``tune``). ``argument``: a positional argument;
    ``required``: one that must be given; ``many``: it takes several values
    (a repeatable option, or an argument of several words). A bool option
    that is not a set-up key is a flag, off unless given.
    """

    name: str
    type: type
    help: str | Callable[[], str]
    commands: tuple[str, ...]
    field: str
    default: Callable[[], Any] | None = None
    shown: str | None = None
    flag: str | None = None
    role: str = SETUP
    short: str | None = None
    argument: bool = False
    required: bool = False
    many: bool = False

    def value(self) -> Any:
        """The default value (None where there is none).

        Without ``default``, an option whose ``field`` is a parameter class's
        field (``"FlockingParams.k_beta"``) and whose help shows no other
        default takes that field's default.
        """
        if self.default is not None:
            return self.default()
        source, _, attr = self.field.partition(".")
        if self.shown is None and source in _SOURCES and attr.isidentifier():
            return getattr(_SOURCES[source](), attr)
        return None

    def shown_default(self) -> str | None:
        """The default as the help shows it, or None where the help shows none (a flag
        shows ``off``)."""
        if self.shown is not None:
            return self.shown
        if self.is_flag:
            return "off"
        value = self.value()
        return None if value is None else format_default(value)

    def describe(self) -> str:
        """The help without its default."""
        return self.help if isinstance(self.help, str) else self.help()

    def help_text(self) -> str:
        """The help as ``--help`` prints it, with its ``[default: ...]`` where there is one."""
        shown = self.shown_default()
        text = self.describe()
        return text if shown is None else f"{text} [default: {shown}]"

    @property
    def is_flag(self) -> bool:
        """An on/off switch, off unless given (a bool set-up key has a config's value instead)."""
        return self.type is bool and self.role != SETUP


def format_default(value: Any) -> str:
    """A default as the help prints it: ``201``, ``0.03``, ``1`` (for 1.0), ``on``."""
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _flocking_params() -> Any:
    from flocknav.navigation import FlockingParams

    return FlockingParams()


# The parameter classes whose field defaults are the options' defaults.
_SOURCES: dict[str, Callable[[], Any]] = {
    "AlignmentParams": AlignmentParams,
    "RunParams": RunParams,
    "FlockingParams": _flocking_params,
}


def _align(name: str) -> Callable[[], Any]:
    return lambda: getattr(AlignmentParams(), name)


def _scenario(kind: str, name: str) -> Callable[[], Any]:
    def read() -> Any:
        from flocknav.navigation import avoidance_scenario, navigation_scenario

        scenario = navigation_scenario() if kind == "navigate" else avoidance_scenario()
        return getattr(scenario, name)

    return read


def _keyword(where: str, name: str) -> Callable[[], Any]:
    """The default of keyword ``name`` of ``where`` (``"module:function"``, a method
    ``"module:Class.method"`` or a dataclass ``"module:Class"``), read when needed."""

    def read() -> Any:
        import importlib

        module, _, path = where.partition(":")
        target: Any = importlib.import_module(module)
        for attr in path.split("."):
            target = getattr(target, attr)
        return inspect.signature(target).parameters[name].default

    return read


def _rectangle(name: str) -> Callable[[], Any]:
    return _keyword("flocknav.scenarios.paths:rectangle", name)


def _wall(read_wall: Callable[[Any], Any]) -> Callable[[], Any]:
    def read() -> Any:
        from flocknav.navigation import avoidance_scenario

        return read_wall(avoidance_scenario().obstacles[0])

    return read


def _altitude() -> Any:
    from flocknav.navigation import ALTITUDE

    return ALTITUDE


def _constant(value: Any) -> Callable[[], Any]:
    return lambda: value


def _steady(name: str) -> Callable[[], Any]:
    return _keyword("flocknav.order:run_order", name)


def _tuned(name: str) -> Callable[[], Any]:
    return _keyword("flocknav.tune:tune", name)


def _listed(names: Any) -> str:
    """``a, b or c``."""
    names = list(names)
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} or {names[-1]}"


def _experiments_help() -> str:
    """The experiments of ``reproduce``, a run of figures as ``fig3 ... fig10``."""
    import re

    from flocknav.experiments import EXPERIMENTS

    words: list[str] = []
    run: list[str] = []
    for name in [*EXPERIMENTS, ""]:
        if re.fullmatch(r"fig\d+", name):
            run.append(name)
            continue
        if run:
            words.append(f"{run[0]} ... {run[-1]}" if len(run) > 2 else ", ".join(run))
            run = []
        if name:
            words.append(name)
    return f"{', '.join(words)}, or all"


def _params_help() -> str:
    from flocknav.tune import HOP_BOUNDS

    low, high = HOP_BOUNDS
    return (
        "Keys to tune, comma-separated: NAME (default bounds) or NAME=LO:HI[:log|:linear]; "
        f"hop_weights (with --set hops=H) is tuned as H ratios k_h/k_{{h+1}} in {low:g}:{high:g}"
    )


def _objective_help() -> str:
    from flocknav.tune import DEFAULT_OBJECTIVE, OBJECTIVES

    listed = "; ".join(
        f"{kind}: "
        + ", ".join(f"{n} (default)" if n == DEFAULT_OBJECTIVE[kind] else n for n in names)
        for kind, names in OBJECTIVES.items()
    )
    return (
        f"What to optimise: {listed}. A trial that did not converge counts as max_steps in the "
        "k_con objectives"
    )


def _fps_help() -> str:
    from flocknav.animation import FPS

    ranges = ", ".join(f"{lo:g} to {hi:g} for {suffix[1:].upper()}"
                       for suffix, (lo, hi) in FPS.items())  # fmt: skip
    return f"Frames per second: {ranges}"


def _video_help() -> str:
    from flocknav.animation import FPS

    return " or ".join(f"FILE{suffix}" for suffix in FPS)


def _kind_help() -> str:
    return f"The set-up: {_listed(COMMANDS)}"


def _sampler_help() -> str:
    from flocknav.tune import SAMPLERS

    return _listed(SAMPLERS)


_A = ("align",)
_AO = ("align", "order")
_O = ("order",)
_ALL = COMMANDS
_DRAW = ("animate", "view", "plot")  # the commands that read a recorded run
_T = ("tune",)
_DASK = ("sweep", "tune")
_ANIMATE = "flocknav.animation:animate"
_VIEW = "flocknav.viewer:ViewOptions"

OPTIONS: tuple[Option, ...] = (
    # align: AlignmentParams (through AlignmentParams.for_model) and RunParams
    Option("model", str, "vem, vem-alpha or wvem", _A, "AlignmentParams.for_model(model)",
           _align("model")),
    Option("model", str, "vem, vem-alpha or wvem", _O, "AlignmentParams.for_model(model)",
           _constant("vem")),
    Option("agents", int, "Number of drones N", _AO, "AlignmentParams.agents"),
    Option("box", float, "Box side L", _AO, "AlignmentParams.box", shown="from --density"),
    Option("density", float, "Density N/L^2 (N/L^3 with --dim 3) used for L", _A,
           "box_for_density(density)", _constant(PAPER_DENSITY),
           shown=f"{PAPER_DENSITY:g}; dim 3: {DENSITY_3D:g}"),
    Option("density", str, "Densities N/L^2 (N/L^3 with --dim 3) used for L, comma-separated",
           _O, "box_for_density(density)", _constant(f"{PAPER_DENSITY:g}"),
           shown=f"{PAPER_DENSITY:g}; dim 3: {DENSITY_3D:g}"),
    Option("radius", float, "Interaction radius r", _AO, "AlignmentParams.radius"),
    Option("speed", float, "Speed v0", _AO, "AlignmentParams.speed"),
    Option("noise", float, "Noise intensity eta", _A, "AlignmentParams.noise"),
    Option("noise", str, "Noise intensities eta, comma-separated", _O, "AlignmentParams.noise",
           _constant(f"{AlignmentParams().noise:g}")),
    Option("noise_model", str, "angular, vectorial or vectorial-unit", _AO,
           "AlignmentParams.noise_model"),
    Option("include_self", bool, "Each drone counts itself among its neighbours", _AO,
           "AlignmentParams.include_self", flag="--include-self/--no-include-self"),
    Option("k_alpha", float, "Weight of alpha drones", _AO, "AlignmentParams.k_alpha"),
    Option("k_beta", float, "Weight of beta drones", _AO, "AlignmentParams.k_beta"),
    Option("k_gamma", float, "Weight of gamma drones", _AO, "AlignmentParams.k_gamma"),
    Option("hops", int, "Hop hierarchy depth H: layers are hops to an alpha drone, capped at H",
           _AO, "AlignmentParams.hops"),
    Option("hop_weights", str, "Weights k_0,k_1,...,k_H by hop, decreasing", _AO,
           "AlignmentParams.hop_weights", shown="k_alpha,k_beta,k_gamma"),
    Option("informed", int, "Alpha drones", _AO, "AlignmentParams.informed",
           shown="1; vem: 0"),
    Option("reference", float, "Alpha heading / reference, radians", _AO,
           "AlignmentParams.reference", shown="pi/4"),
    Option("update", str, "synchronous or sequential", _AO, "AlignmentParams.update"),
    Option("boundary", str, "periodic or open", _AO, "AlignmentParams.boundary"),
    Option("dim", int, "2 (the plane) or 3 (the cube, or open space)", _AO,
           "AlignmentParams.dim"),
    Option("elevation", float, "Elevation of the alpha heading above the x-y plane, radians "
           "(dim 3)", _AO, "AlignmentParams.elevation"),
    # order: the steady-state run
    Option("transient", int, "Steps discarded before sampling", _O, "run_order(transient)",
           _steady("transient")),
    Option("steps", int, "Steps sampled after the transient", _O, "run_order(steps)",
           _steady("steps")),
    Option("every", int, "Sample phi every this many steps", _O, "run_order(every)",
           _steady("every")),
    Option("threshold", float, "Consistency threshold Deg_d", _A, "RunParams.threshold"),
    Option("patience", int, "Steps Deg must stay above threshold", _A, "RunParams.patience"),
    Option("max_steps", int, "Step limit k_max", _A, "RunParams.max_steps"),
    # navigate and avoid: FlockingParams
    Option("agents", int, "Number of drones N", FLIGHTS, "FlockingParams.agents"),
    Option("speed", float, "Speed v0", FLIGHTS, "FlockingParams.speed"),
    Option("radius", float, "Interaction radius r", FLIGHTS, "FlockingParams.radius"),
    Option("noise", float, "Noise intensity eta", FLIGHTS, "FlockingParams.noise"),
    Option("k_alpha", float, "Weight of alpha drones", FLIGHTS, "FlockingParams.k_alpha"),
    Option("k_beta", float, "Weight of beta drones", FLIGHTS, "FlockingParams.k_beta"),
    Option("k_gamma", float, "Weight of gamma drones", FLIGHTS, "FlockingParams.k_gamma"),
    Option("hops", int, "Hop hierarchy depth H: layers are hops to an alpha drone, capped at H",
           FLIGHTS, "FlockingParams.hops"),
    Option("hop_weights", str, "Weights k_0,k_1,...,k_H by hop, decreasing", FLIGHTS,
           "FlockingParams.hop_weights", shown="k_alpha,k_beta,k_gamma"),
    Option("c_align", float, "Alignment coefficient", FLIGHTS, "FlockingParams.c_align"),
    Option("r_align", float, "Alignment radius", FLIGHTS, "FlockingParams.r_align", shown="r"),
    Option("c_rep", float, "Repulsion coefficient", FLIGHTS, "FlockingParams.c_rep"),
    Option("r_rep", float, "Repulsion range", FLIGHTS, "FlockingParams.r_rep"),
    Option("c_att", float, "Attraction coefficient", FLIGHTS, "FlockingParams.c_att"),
    Option("r_att", float, "Attraction range", FLIGHTS, "FlockingParams.r_att"),
    Option("v_max", float, "Speed cap v_max", FLIGHTS, "FlockingParams.v_max"),
    Option("informed", int, "Drones that know the path", FLIGHTS, "FlockingParams.informed"),
    Option("regulation", bool, "Layer regulation", FLIGHTS, "FlockingParams.regulation",
           flag="--regulation/--no-regulation"),
    Option("dim", int, "2 (the plane) or 3 (3D flights: docs/3d.md)", FLIGHTS,
           "FlockingParams.dim"),
    Option("altitude", float, "Height of the 3D flight (dim 3)", FLIGHTS,
           "navigation_scenario(altitude)", _altitude),
    # navigate and avoid: real-world conditions (docs/realworld.md)
    Option("a_max", float, "Acceleration bound: |v(k+1) - v(k)| <= a_max dt a step (inf: none)",
           FLIGHTS, "FlockingParams.a_max"),
    Option("omega_max", float, "Largest turn of a step, radians in (0, pi] (pi: none)", FLIGHTS,
           "FlockingParams.omega_max", shown="pi"),
    Option("dt", float, "Step length in seconds (for a_max dt and times)", FLIGHTS,
           "FlockingParams.dt"),
    Option("hazard", float, "Per-step probability that a live drone fails", FLIGHTS,
           "FlockingParams.hazard"),
    Option("failures", str, "Drones that fail: DRONE:STEP pairs, separated by commas", FLIGHTS,
           "Scenario.failures", shown="none"),
    Option("fail_informed_at", int, "The informed drones fail at this step", FLIGHTS,
           "Scenario.failures", shown="never"),
    Option("swarm_metrics", bool, "Measure cohesion, connectivity and the closest pair every "
           "step", FLIGHTS, "Scenario.swarm_metrics", _scenario("navigate", "swarm_metrics"),
           flag="--swarm-metrics/--no-swarm-metrics"),
    # navigate and avoid: radio (docs/realworld.md section 5)
    Option("p_loss", float, "Probability that a directed message is lost, per message and step",
           FLIGHTS, "FlockingParams.p_loss"),
    Option("delay", int, "Messages arrive this many steps after they were sent", FLIGHTS,
           "FlockingParams.delay"),
    Option("max_neighbours", int, "Use at most the nearest K received messages",
           FLIGHTS, "FlockingParams.max_neighbours", shown="all"),
    Option("sigma_pos", float, "Gaussian error (per axis) of received positions", FLIGHTS,
           "FlockingParams.sigma_pos"),
    Option("sigma_heading", float, "Gaussian error (radians) of received headings", FLIGHTS,
           "FlockingParams.sigma_heading"),
    # the scenarios
    Option("width", float, "Rectangle width", ("navigate",), "rectangle(width)",
           _rectangle("width")),
    Option("height", float, "Rectangle height", ("navigate",), "rectangle(height)",
           _rectangle("height")),
    Option("laps", int, "Laps of the rectangle", ("navigate",), "Scenario.laps",
           _scenario("navigate", "laps")),
    Option("wall", float, "Wall position x_obs", ("avoid",), "wall(x)",
           _wall(lambda w: w.point[0])),
    Option("detection", float, "Detection radius", ("avoid",), "wall(detection)",
           _wall(lambda w: w.detection)),
    Option("avoid_heading", float, "Avoidance heading, radians", ("avoid",), "wall(heading)",
           _wall(lambda w: w.heading), shown="pi/2"),
    Option("t_dis", int, "Steps averaged in Dis", ("avoid",), "Scenario.t_dis",
           _scenario("avoid", "t_dis")),
    Option("max_steps", int, "Step limit", ("navigate",), "Scenario.max_steps",
           _scenario("navigate", "max_steps")),
    Option("max_steps", int, "Steps to fly", ("avoid",), "Scenario.max_steps",
           _scenario("avoid", "max_steps")),
    Option("safety", float, "Drone collision distance", FLIGHTS, "Scenario.safety",
           _scenario("navigate", "safety")),
    # animate, view and plot: the recorded run they read and what they make of it
    Option("trajectory", Path, "A trajectory file written by --record", _DRAW,
           "Trajectory.read(path)", role=RUN, argument=True, required=True),
    Option("output", Path, _video_help, ("animate",), "animate(out)", role=OUTPUT, short="-o",
           required=True),
    Option("output", Path, "FILE.html", ("view",), "write_view(out)", role=OUTPUT, short="-o",
           required=True),
    Option("output", Path, "FILE.png, .pdf or .svg", ("plot",), "figure(traj)", role=OUTPUT,
           short="-o", required=True),
    Option("trial", int, "Which trial of the file", _DRAW, "Trajectory.check_trial(trial)",
           _keyword("flocknav.trajectory:Trajectory.check_trial", "trial"), role=RUN),
    Option("stride", int, "Use every stride-th snapshot", ("animate",), "animate(stride)",
           _keyword(_ANIMATE, "stride"), role=RUN),
    Option("fps", float, _fps_help, ("animate",), "animate(fps)", _keyword(_ANIMATE, "fps"),
           role=RUN),
    Option("rotate", bool, "3D recordings: turn the view once around the vertical axis",
           ("animate",), "animate(rotate)", shown="a fixed view", role=RUN),
    Option("every", int, "Use every m-th snapshot", ("view",), "ViewOptions.every",
           _keyword(_VIEW, "every"), role=RUN),
    Option("max_frames", int, "At most this many frames (the first)", ("view",),
           "ViewOptions.max_frames", shown="all", role=RUN),
    Option("title", str, "The page's title", ("view",), "ViewOptions.title",
           shown="from the run", role=RUN),
    Option("max_size", float, "Refuse a page over this many MB", ("view",),
           "ViewOptions.max_size", _keyword(_VIEW, "max_size"), role=RUN),
    # reproduce, sweep and tune: what they run
    Option("names", str, _experiments_help, ("reproduce",), "resolve_names(names)", role=RUN,
           argument=True, many=True),
    Option("config", Path, "TOML sweep: kind, trials, [fixed], [grid]", ("sweep",),
           "load_spec(path)", role=RUN, argument=True, required=True),
    Option("kind", str, _kind_help, _T, "tune(kind)", _constant("align"), role=RUN,
           argument=True),
    Option("params", str, _params_help, _T, "tune(params)", role=RUN, required=True),
    Option("set", str, "A fixed option KEY=VALUE of the set-up (repeatable)", _T, "tune(fixed)",
           role=RUN, many=True),
    Option("objective", str, _objective_help, _T, "tune(objective)", role=RUN),
    Option("direction", str, "minimize or maximize", _T, "tune(direction)",
           shown="the objective's: k_con, steps and collisions minimised, the rest maximised",
           role=RUN),
    Option("sampler", str, _sampler_help, _T, "tune(sampler)", _tuned("sampler"), role=RUN),
    # how much to run
    Option("trials", int, "Independent trials", _A, "trials", _constant(100), role=BATCH),
    Option("trials", int, "Independent trials per point", _O, "trials", _steady("trials"),
           role=BATCH),
    Option("trials", int, "Independent flights", FLIGHTS, "trials", _constant(10), role=BATCH),
    Option("quick", bool, "Fewer trials and coarser grids", ("reproduce",), "Settings.quick",
           role=BATCH),
    Option("trials", int, "Trials per point (overrides)", ("reproduce",), "Settings.trials",
           shown="each experiment's own", role=BATCH),
    Option("trials", int, "Trials per evaluation, the same 0..n-1 for every candidate", _T,
           "tune(trials)", _tuned("trials"), role=BATCH),
    Option("budget", int, "Complete evaluations the study should hold (a rerun resumes)", _T,
           "tune(budget)", _tuned("budget"), role=BATCH),
    Option("seed", int, "Root seed of the trials and of the sampler", _T, "tune(seed)",
           _tuned("seed"), role=BATCH),
    Option("seed", int, "Root seed", (*_ALL, *_O, "reproduce"), "seed", _constant(0),
           role=BATCH),
    Option("workers", int, "Parallel workers", (*_ALL, *_O, "reproduce"), "workers",
           shown="all cores", role=BATCH),
    Option("workers", int, "Local processes", _DASK, "workers", shown="all cores", role=BATCH),
    Option("scheduler", str, "Dask scheduler ADDRESS, or 'local' for a LocalCluster", _DASK,
           "executor", role=BATCH),
    # where the results go
    Option("out", Path, "Write one row per trial to FILE (.parquet or .csv)", _A, "out",
           role=OUTPUT),
    Option("out", Path, "One row per flight (.parquet or .csv)", FLIGHTS, "out", role=OUTPUT),
    Option("out", Path, "One row per trial and point: its time averages of phi, phi^2, phi^4 "
           "(.parquet or .csv)", _O, "out", role=OUTPUT),
    Option("config", Path, "TOML file of the same options (underscored keys)", _A, "config",
           role=OUTPUT),
    Option("config", Path, "TOML file of the same options", FLIGHTS, "config", role=OUTPUT),
    Option("config", Path, "TOML file of the same options (underscored keys; one noise and one "
           "density, as a sweep point has)", _O, "config", role=OUTPUT),
    Option("out", Path, "Result folder", ("reproduce",), "write_outcome(folder)",
           _constant(Path("results")), role=OUTPUT),
    Option("out", Path, "Result folder (resumes when rerun)", ("sweep",), "sweep(out)",
           _constant(Path("sweep")), role=OUTPUT),
    Option("config", Path, "TOML file of fixed options (the set-up's keys; trials, seed, "
           "workers as defaults)", _T, "config", role=OUTPUT),
    Option("study", Path, "Optuna SQLite file FILE.db: the study resumes when rerun", _T,
           "tune(storage)", shown="none, in memory", role=OUTPUT),
    Option("out", Path, "One row per evaluation to FILE (.parquet or .csv)", _T, "out",
           role=OUTPUT),
    Option("plot", Path, "Draw the history and the objective over the two most important "
           "parameters to FILE (.png, .pdf, .svg)", _T, "plot", role=OUTPUT),
    Option("as_json", bool, "Print the summary as JSON", (*_ALL, *_O, "tune"), "as_json",
           flag="--json", role=OUTPUT),
    Option("record", Path, "Record snapshots of every trial to FILE.nc (netCDF)", _ALL, "record",
           role=OUTPUT),
    Option("record", Path, "Record snapshots of every trial to FILE.nc (one FILE-pointK.nc a "
           "point when there are several)", _O, "record", role=OUTPUT),
    Option("view", Path, "Write trial 0 as a browser page to FILE.html (one a point, named "
           "like --record's)", _O, "view", role=OUTPUT),
    Option("record_every", int, "Snapshot period in steps for --record", _A,
           "RunParams.record_every", _constant(10), role=BATCH),
    Option("record_every", int, "Snapshot period in steps for --record and --view", _O,
           "RunParams.record_every", _constant(10), role=BATCH),
    Option("record_every", int, "Snapshot period in steps for --record", FLIGHTS,
           "run_flights(record_every)", _constant(1), role=BATCH),
    Option("plot", Path, "Draw trial 0's figure to FILE (.png, .pdf, .svg): from the run's "
           "snapshots if it records any (for a file or a page), else trial 0 is rerun recorded "
           "at every step", _ALL, "plot", role=OUTPUT),
    Option("view", Path, "Write trial 0 as a browser page to FILE.html (recorded every "
           "--record-every steps)", _ALL, "view", role=OUTPUT),
    Option("plot", Path, "Draw phi against eta with error bars, chi and G to FILE", _O, "plot",
           role=OUTPUT),
    Option("quiet", bool, "No progress bar", (*_ALL, *_O, "animate", "reproduce", "sweep", "tune"),
           "quiet", role=OUTPUT),
)  # fmt: skip


def for_command(command: str) -> tuple[Option, ...]:
    """The command's options, in the order its --help lists them."""
    if command not in COMMANDS + OTHERS:
        known = ", ".join(COMMANDS + OTHERS)
        raise ValueError(f"command: got {command!r}, must be one of {known}")
    return tuple(o for o in OPTIONS if command in o.commands)


def option(command: str, name: str) -> Option:
    """The command's option ``name``."""
    for o in for_command(command):
        if o.name == name:
            return o
    raise KeyError(f"{command} has no option {name!r}")


def default(command: str, name: str) -> Any:
    """The default of the command's option ``name`` (None where there is none)."""
    return option(command, name).value()


def keys(command: str, role: str = SETUP) -> dict[str, type]:
    """Key -> type of the command's options of ``role``, in table order.

    For the flights, the keys both share come first, then the command's own.
    """
    own = keys_of(command, role)
    if command not in FLIGHTS:
        return own
    return {**shared_keys(FLIGHTS, role), **own}


def keys_of(command: str, role: str) -> dict[str, type]:
    """Key -> type of the command's options of ``role``, in table order."""
    return {o.name: o.type for o in for_command(command) if o.role == role}


def shared_keys(commands: tuple[str, ...], role: str = SETUP) -> dict[str, type]:
    """The keys of ``role`` that all ``commands`` have, in the first one's order."""
    first = keys_of(commands[0], role)
    return {k: t for k, t in first.items() if all(k in keys_of(c, role) for c in commands)}


def batch_keys() -> dict[str, type]:
    """The batch keys (trials, seed, workers, record_every), the same for every command."""
    return shared_keys(COMMANDS, BATCH)


__all__ = [
    "BATCH",
    "COMMANDS",
    "FLIGHTS",
    "OPTIONS",
    "OTHERS",
    "OUTPUT",
    "SETUP",
    "Option",
    "batch_keys",
    "default",
    "for_command",
    "format_default",
    "keys",
    "option",
    "shared_keys",
]
