"""The one table of options: name, type, default, help and the field each sets.

From :data:`OPTIONS` come the CLI options of ``align``, ``navigate`` and
``avoid`` (their order, flags and help with its ``[default: ...]``), the keys
of config files and sweeps (:mod:`flocknav.setups`) and the batch defaults.
A default is read from the parameter object it belongs to (a dataclass
default or a scenario's value), never typed a second time.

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
OTHERS = ("order",)

# What an option is for: a key of the set-up, how much to run, or where results go.
SETUP, BATCH, OUTPUT = "setup", "batch", "output"


@dataclass(frozen=True)
class Option:
    """One option of some commands.

    ``default`` reads the default where ``field`` does not name it: a
    parameter class's field (``"FlockingParams.k_beta"``) gives its own
    default (see :meth:`value`), and options without either have none.
    ``shown`` is the help's default when it is not the value itself
    (``pi/4``, ``all cores``). ``flag`` is the CLI spelling where it is not
    ``--name`` with dashes.
    """

    name: str
    type: type
    help: str
    commands: tuple[str, ...]
    field: str
    default: Callable[[], Any] | None = None
    shown: str | None = None
    flag: str | None = None
    role: str = SETUP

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
        """The default as the help shows it, or None where the help shows none."""
        if self.shown is not None:
            return self.shown
        value = self.value()
        return None if value is None else format_default(value)

    def help_text(self) -> str:
        shown = self.shown_default()
        return self.help if shown is None else f"{self.help} [default: {shown}]"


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


def _rectangle(name: str) -> Callable[[], Any]:
    def read() -> Any:
        from flocknav.scenarios.paths import rectangle

        return inspect.signature(rectangle).parameters[name].default

    return read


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
    def read() -> Any:
        from flocknav.order import run_order

        return inspect.signature(run_order).parameters[name].default

    return read


_A = ("align",)
_AO = ("align", "order")
_O = ("order",)
_ALL = COMMANDS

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
    Option("density", str, "Densities N/L^2 used for L, comma-separated", _O,
           "box_for_density(density)", _constant(f"{PAPER_DENSITY:g}")),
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
    Option("dim", int, "2 (the plane) or 3 (the cube, or open space)", _A,
           "AlignmentParams.dim"),
    Option("elevation", float, "Elevation of the alpha heading above the x-y plane, radians "
           "(dim 3)", _A, "AlignmentParams.elevation"),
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
    # how much to run
    Option("trials", int, "Independent trials", _A, "trials", _constant(100), role=BATCH),
    Option("trials", int, "Independent trials per point", _O, "trials", _steady("trials"),
           role=BATCH),
    Option("trials", int, "Independent flights", FLIGHTS, "trials", _constant(10), role=BATCH),
    Option("seed", int, "Root seed", _ALL + _O, "seed", _constant(0), role=BATCH),
    Option("workers", int, "Parallel workers", _ALL + _O, "workers", shown="all cores",
           role=BATCH),
    # where the results go
    Option("out", Path, "Write one row per trial to FILE (.parquet or .csv)", _A, "out",
           role=OUTPUT),
    Option("out", Path, "One row per flight (.parquet or .csv)", FLIGHTS, "out", role=OUTPUT),
    Option("out", Path, "One row per trial and point: its time averages of phi, phi^2, phi^4 "
           "(.parquet or .csv)", _O, "out", role=OUTPUT),
    Option("config", Path, "TOML file of the same options (underscored keys)", _A, "config",
           role=OUTPUT),
    Option("config", Path, "TOML file of the same options", FLIGHTS, "config", role=OUTPUT),
    Option("as_json", bool, "Print the summary as JSON", _ALL + _O, "as_json", flag="--json",
           role=OUTPUT),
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
    Option("plot", Path, "Draw trial 0's figure to FILE (.png, .pdf, .svg)", _ALL, "plot",
           role=OUTPUT),
    Option("view", Path, "Write trial 0 as a browser page to FILE.html (recorded every "
           "--record-every steps)", _ALL, "view", role=OUTPUT),
    Option("plot", Path, "Draw phi against eta with error bars, chi and G to FILE", _O, "plot",
           role=OUTPUT),
    Option("quiet", bool, "No progress bar", _ALL + _O, "quiet", role=OUTPUT),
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
