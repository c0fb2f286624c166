"""The ``flocknav`` command line: a thin shell over the Python API.

Bad input is refused before any work starts with one line on stderr and exit
status 2; results go to stdout (``--json`` for machines) and ``--out`` files
are written atomically, so an interrupted run never leaves half a table.
"""

from __future__ import annotations

import inspect
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer
from typer.core import TyperGroup

from flocknav import options as option_table
from flocknav.files import atomic
from flocknav.params import (
    DENSITY_3D,
    AlignmentParams,
    RunParams,
    check_int,
    parse_integer,
    parse_real,
)
from flocknav.resources import cap_workers
from flocknav.setups import BATCH_KEYS, KEYS, build, check_weights

try:  # recent typer vendors its own click
    from typer._click import exceptions as _click_errors
except ImportError:  # pragma: no cover - typer on the click package
    from click import exceptions as _click_errors  # type: ignore[no-redef]


_ALLOWED = {
    "int_parsing": "an integer",
    "float_parsing": "a number",
    "bool_parsing": "true or false",
}


def _parser_message(exc: Exception) -> str:
    """One line for an option-parser error: ``name: got VALUE, must be ...`` where known."""
    message = " ".join(str(getattr(exc, "format_message", exc.__str__)()).split())
    param = getattr(exc, "param", None)
    errors = getattr(exc.__cause__, "errors", None)  # the value typer failed to coerce
    if param is not None and callable(errors):
        first = errors()[0]
        if first.get("type") in _ALLOWED:
            return f"{param.name}: got {first.get('input')!r}, must be {_ALLOWED[first['type']]}"
        refused = first.get("ctx", {}).get("error")
        if first.get("type") == "value_error" and isinstance(refused, ValueError):
            return str(refused)  # a parser's own line (:func:`_strict`)
    return message


class _OneLineErrors(TyperGroup):
    """Option-parser errors as one line (``error: ...``, exit 2), not a usage block.

    A value of the wrong type, an unknown option or a missing argument is
    refused like every other bad input: one line on stderr that names the
    option, the value and what is allowed.
    """

    def main(  # type: ignore[override]
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        **extra: Any,
    ) -> Any:
        def run() -> Any:
            return super(_OneLineErrors, self).main(
                args=args, prog_name=prog_name, complete_var=complete_var,
                standalone_mode=False, **extra,
            )  # fmt: skip

        if not standalone_mode:
            return run()
        try:
            rv = run()
        except _click_errors.ClickException as exc:
            if type(exc).__name__ == "NoArgsIsHelpError":  # "flocknav" alone: the help
                exc.show()
                sys.exit(exc.exit_code)
            ctx = getattr(exc, "ctx", None)
            hint = f" (see {ctx.command_path} --help)" if ctx is not None else ""
            typer.echo(f"error: {_parser_message(exc)}{hint}", err=True)
            sys.exit(2 if isinstance(exc, _click_errors.UsageError) else exc.exit_code)
        except typer.Abort:
            typer.echo("Aborted!", err=True)
            sys.exit(1)
        sys.exit(rv if isinstance(rv, int) else 0)


app = typer.Typer(
    cls=_OneLineErrors,
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    help="Drone swarms with the hierarchical weighting Vicsek model (WVEM) and its baselines.",
)

TABLE_SUFFIXES = (".parquet", ".pq", ".csv")


def _strict(option: option_table.Option) -> Callable[[str], Any] | None:
    """The parser of an integer or number option: ASCII digits only, so that ``--hops 2.0``
    and ``--agents 1_000`` are refused as ``AlignmentParams(hops=2.0)`` is."""
    if option.type is int:
        return lambda text: parse_integer(option.name, text)
    if option.type is float:
        return lambda text: parse_real(option.name, text)
    if option.type is Path:
        return lambda text: _path(option.name, text)
    return None


def _path(name: str, text: str) -> Path:
    """A file or folder name; an empty one is refused (``Path("")`` would be ``.``)."""
    if not text.strip():
        raise ValueError(f"{name}: got {text!r}, must be a file name")
    return Path(text)


def _signature(command: str) -> inspect.Signature:
    """The command's parameters, one per row of the table, for typer to read.

    Options default to None (absent: the config file's value, else the
    table's default, which the help shows), flags to False; required
    arguments and options have no default.
    """
    params = []
    for option in option_table.for_command(command):
        shown = option.shown_default() is not None
        if option.argument:
            info: Any = typer.Argument(help=option.help_text(), show_default=False,
                                       parser=_strict(option))  # fmt: skip
        else:
            names = (*((option.short,) if option.short else ()),
                     *((option.flag,) if option.flag else ()))  # fmt: skip
            if (option.short or option.is_flag) and not option.flag:
                # (a flag has one spelling: off unless given, no --no-quiet)
                names += ("--" + option.name.replace("_", "-"),)
            info = typer.Option(*names, help=option.help_text(), parser=_strict(option),
                                show_default=not shown)  # fmt: skip
        annotation: Any = list[option.type] if option.many else option.type  # type: ignore[name-defined]
        if option.is_flag:
            default: Any = False
        elif option.required:
            default = inspect.Parameter.empty
        else:
            default, annotation = None, annotation | None
        params.append(
            inspect.Parameter(option.name, inspect.Parameter.KEYWORD_ONLY, default=default,
                              annotation=Annotated[annotation, info])
        )  # fmt: skip
    return inspect.Signature(params, return_annotation=None)


def _given(command: str, given: dict[str, Any], *keys: str) -> tuple[Any, ...]:
    """The options ``keys`` of ``command``, each default filled in (built once)."""
    values = _defaults(command, given)
    return tuple(values[k] for k in keys)


def _defaults(command: str, given: dict[str, Any]) -> dict[str, Any]:
    """The options given, and the table's default for each one that was not."""
    return {name: option_table.default(command, name) if value is None else value
            for name, value in given.items()}  # fmt: skip


def _command(command: str, body: Callable[[dict[str, Any]], None]) -> Callable[..., None]:
    """A typer callback of the command's options (from the table) that calls ``body(options)``."""

    def callback(**given: Any) -> None:
        try:
            body(given)
        except KeyboardInterrupt:  # a Ctrl-C the command does not handle itself (before
            _stopped(command, [], "nothing more is written")  # its run, or after it)

    callback.__name__ = callback.__qualname__ = command
    callback.__doc__ = body.__doc__
    callback.__signature__ = _signature(command)  # type: ignore[attr-defined]
    return callback


ALIGN_KEYS = {**KEYS["align"], **BATCH_KEYS}
NAVIGATE_KEYS = {**KEYS["navigate"], **BATCH_KEYS}
AVOID_KEYS = {**KEYS["avoid"], **BATCH_KEYS}


def _fail(message: str) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code=2)


def check_writable(option: str, path: Path, *, folder: bool = False) -> None:
    """Refuse, before any work, an output that could not be written at the end.

    A file output must not be an existing folder (a folder output not a
    file), and the nearest existing folder above it must take a file (probed
    with a temporary file that is removed at once).
    """
    import tempfile

    if path.exists() and path.is_dir() != folder:
        kind, want = ("a file", "a folder") if folder else ("a folder", "a file")
        raise ValueError(f"{option}: {str(path)!r} is {kind}, must be {want}")
    above = path if folder and path.exists() else path.parent
    while not above.exists():
        above = above.parent
    try:
        with tempfile.TemporaryFile(dir=above):
            pass
    except OSError as exc:
        raise ValueError(
            f"{option}: cannot write {str(path)!r} ({str(above)!r}: {exc.strerror or exc})"
        ) from None


def _check_out(out: Path | None) -> None:
    if out is None:
        return
    if out.suffix.lower() not in TABLE_SUFFIXES:
        raise ValueError(
            f"out: got {str(out)!r}, must end in {', '.join(TABLE_SUFFIXES)} (Parquet or CSV)"
        )
    check_writable("out", out)


def write_table(frame: Any, out: Path) -> None:
    """Write a DataFrame as Parquet or CSV (by extension), atomically."""
    with atomic(out) as tmp:
        if out.suffix.lower() == ".csv":
            frame.to_csv(tmp, index=False)
        else:
            frame.to_parquet(tmp, index=False)


def _merge(options: dict[str, Any], config: Path | None, keys: dict[str, type]) -> dict[str, Any]:
    """The options given on the command line, over those of the config file."""
    from flocknav.config import load_config

    given = {k: v for k, v in options.items() if k in keys and v is not None}
    return {**(load_config(config, keys) if config else {}), **given}


def _batch(merged: dict[str, Any], command: str) -> dict[str, Any]:
    """Pop trials, seed, workers and record_every (with their defaults) and check them."""
    batch = {key: merged.pop(key, option_table.default(command, key)) for key in BATCH_KEYS}
    check_int("trials", batch["trials"], minimum=1)
    check_int("seed", batch["seed"], minimum=0)
    if batch["workers"] is not None:
        check_int("workers", batch["workers"], minimum=1)
    check_int("record_every", batch["record_every"], minimum=1)
    batch["workers"], note = cap_workers(batch["workers"], batch["trials"])
    if note:
        typer.echo(f"note: {note}", err=True)
    return batch


FIGURE_SUFFIXES = (".png", ".pdf", ".svg")


def require(option: str, extra: str, *modules: str) -> None:
    """Refuse an option whose optional dependencies are not installed."""
    import importlib.util

    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if missing:
        raise ValueError(
            f"{option}: needs {', '.join(missing)}; install it with pip install 'flocknav[{extra}]'"
        )


def _check_files(out: Path | None, record: Path | None, plot: Path | None) -> None:
    """Refuse output paths of the wrong kind, or without their libraries, before any work."""
    _check_out(out)
    if record is not None:
        if record.suffix.lower() != ".nc":
            raise ValueError(f"record: got {str(record)!r}, must end in .nc (netCDF)")
        check_writable("record", record)
        require("record", "io", "xarray", "h5netcdf", "h5py")
    if plot is not None:
        _check_figure("plot", plot)


def _check_view(view: Path | None, frames: int, drones: int, dims: int = 2) -> None:
    """Refuse a ``--view`` page of the wrong kind, or one that could be too large, before work."""
    if view is None:
        return
    from flocknav.viewer import check_output, check_run_page

    check_output(view, "view")
    check_writable("view", view)
    check_run_page(frames, drones, "--record-every", dims=dims)


def _check_figure(option: str, path: Path) -> None:
    if path.suffix.lower() not in FIGURE_SUFFIXES:
        raise ValueError(f"{option}: got {str(path)!r}, must end in {', '.join(FIGURE_SUFFIXES)}")
    check_writable(option, path)
    require(option, "plot", "matplotlib")


def save_figure(fig: Any, path: Path) -> None:
    """Save a matplotlib figure atomically."""
    import matplotlib.pyplot as plt

    try:
        with atomic(path) as tmp:
            fig.savefig(tmp, dpi=100, bbox_inches="tight")
    finally:
        plt.close(fig)


def _attempt(option: str, path: Path, write: Callable[[], object], errors: list[str]) -> bool:
    """Write one output after the run; a failure (a full disk, a folder gone) becomes a
    line in ``errors`` instead of losing the other outputs and the summary."""
    try:
        write()
    except ValueError as exc:  # (the writer's own line: "record: cannot write ...")
        errors.append(str(exc))
        return False
    except OSError as exc:
        errors.append(_cannot_write(option, path, exc))
        return False
    return True


def _cannot_write(option: str, path: Path, exc: OSError) -> str:
    """The line for an output that failed to be written: the system's reason, on one line."""
    reason = " ".join(str(exc.strerror or exc).split())
    return f"{option}: cannot write {str(path)!r} ({reason[:200]})"


def _report_errors(command: str, errors: list[str]) -> None:
    """After the summary: the outputs that could not be written, then exit status 1."""
    if not errors:
        return
    for line in errors:
        typer.echo(f"error: {line}", err=True)
    typer.echo(f"flocknav {command}: {len(errors)} output{'s' if len(errors) > 1 else ''} "
               "not written; everything else was", err=True)  # fmt: skip
    raise typer.Exit(code=1)


def _write_failed(option: str, path: Path, exc: OSError) -> typer.Exit:
    """One line for the output of a command that only writes it (plot, view, animate),
    when the writing fails (a full disk): exit status 1, not the traceback."""
    typer.echo(f"error: {_cannot_write(option, path, exc)}", err=True)
    return typer.Exit(code=1)


def _write_files(
    record: Path | None,
    plot: Path | None,
    recorded: Any,
    plot_run: Callable[[], Any],
    view: Path | None = None,
    errors: list[str] | None = None,
) -> list[str]:
    """Write the trajectory file, the figure and the page; returns lines that say so.

    ``recorded`` is the run's Trajectory (None unless recorded); the figure is
    drawn from it, at its ``--record-every`` (as ``flocknav plot`` draws it from
    the file). Without one, ``plot_run`` reruns trial 0 recorded at every step,
    and the figure's line says so. An output that cannot be written is skipped
    with a line in ``errors``.
    """
    errors = [] if errors is None else errors
    lines = []
    if record is not None and _attempt("record", record, lambda: recorded.write(record), errors):
        lines.append(f"  trajectory       {record}")
    if view is not None:
        from flocknav.viewer import write_view

        pages: list[Any] = []
        if _attempt("view", view, lambda: pages.append(
                write_view(recorded, view, trial=int(recorded.trials[0]))), errors):  # fmt: skip
            page = pages[0]
            frames = f"{page.frames} frame{'' if page.frames == 1 else 's'}"
            lines.append(f"  page             {view} ({frames} of trial {page.trial})")
    if plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        from flocknav.plots import figure

        traj = recorded if recorded is not None else plot_run()
        rerun = "" if recorded is not None else " (trial 0 rerun, recorded at every step)"

        def draw() -> None:
            save_figure(figure(traj, int(traj.trials[0])), plot)

        if _attempt("plot", plot, draw, errors):
            lines.append(f"  figure           {plot}{rerun}")
    return lines


def resolve_align(
    options: dict[str, Any], config: Path | None
) -> tuple[AlignmentParams, RunParams, dict[str, Any]]:
    """Merge a config file under the given options and build the parameters.

    Returns ``(params, run, batch)`` with batch = trials, seed, workers, record_every.
    """
    merged = _merge(options, config, ALIGN_KEYS)
    batch = _batch(merged, "align")
    params, run = build("align", merged)
    return params, run, batch


def _format(value: float | None, digits: int = 2) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def weights_text(params: Any) -> str:
    """``k_alpha = 10  k_beta = 5  k_gamma = 1``, or a hop hierarchy's ``H = 3: k = 20,10,5,1``."""
    if params.hop_weights:
        return f"hops H = {params.hops}: k_0..k_H = {','.join(f'{w:g}' for w in params.weights)}"
    return f"k_alpha = {params.k_alpha:g}  k_beta = {params.k_beta:g}  k_gamma = {params.k_gamma:g}"


def _report(
    summary: dict[str, Any], params: AlignmentParams, run: RunParams, batch: dict[str, Any]
) -> str:
    done = round(summary["converged_fraction"] * summary["trials"])
    reference = (
        "circular mean (self-consistency)"
        if params.informed == 0
        else f"{params.reference:.4f} rad ({params.informed} alpha drone"
        f"{'s' if params.informed > 1 else ''})"
    )
    if params.dim == 3 and params.informed > 0:
        reference += f", elevation {params.elevation:.4f} rad"
    lines = [
        f"flocknav align: {params.model}  {'3D  ' if params.dim == 3 else ''}N = {params.agents}"
        f"  L = {params.box:g}  rho = {params.density:.3f}  r = {params.radius:g}  "
        f"v0 = {params.speed:g}  eta = {params.noise:g}",
        f"  weights          {weights_text(params)}  ({params.update} update)",
        f"  reference        {reference}",
        f"  trials           {summary['trials']} (seed {batch['seed']}, "
        f"{batch['workers']} worker{'s' if batch['workers'] > 1 else ''})",
        f"  converged        {done}/{summary['trials']} "
        f"({100 * summary['converged_fraction']:.0f}%)",
        f"  k_con mean       {_format(summary['mean'])}",
        f"  k_con p25/50/75  {_format(summary['p25'])} / {_format(summary['p50'])} / "
        f"{_format(summary['p75'])}",
        f"  reached ref.     {100 * summary['reached_reference']:.0f}% of trials end with "
        f"Deg >= threshold against the reference {params.reference:.4f}",
        f"  wall time        {summary['seconds']:.2f} s",
    ]
    if run.patience > run.max_steps + 1:
        lines.append("  note: patience > max_steps + 1, so no trial can converge")
    if done < summary["trials"]:
        lines.append(
            "  (statistics over converged trials only; censored trials count as not converged)"
        )
    return "\n".join(lines)


def _version(value: bool) -> None:
    if value:
        from flocknav import __version__

        typer.echo(f"flocknav {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version")
    ] = False,
) -> None:
    """Drone swarms with the hierarchical weighting Vicsek model (WVEM) and its baselines."""


def _align(options: dict[str, Any]) -> None:
    """Alignment to the alpha drone in the periodic box (paper section 4.1, Table 1)."""
    out, config, record, plot = (options[k] for k in ("out", "config", "record", "plot"))
    as_json, quiet, page = options["as_json"], options["quiet"], options["view"]
    recording = record is not None or page is not None
    from dataclasses import replace

    from flocknav.simulate import check_trials_memory, run_trials

    try:
        _check_files(out, record, plot)
        params, run, batch = resolve_align(options, config)
        every = batch["record_every"]
        _check_view(page, run.max_steps // every + 1, params.agents, params.dim)
        check_trials_memory(params, replace(run, record_every=every) if recording else run,
                            batch["trials"], batch["workers"])  # fmt: skip
        if plot is not None and not recording:  # trial 0 again, recorded at every step
            check_trials_memory(params, replace(run, record_every=1), 1, 1)
    except ValueError as exc:
        raise _fail(str(exc)) from None
    from flocknav.trajectory import Trajectory

    _compile_notice("align", dim=params.dim)
    with _stoppable() as stopped_by:
        try:
            with _progress(batch["trials"], params.model, quiet) as progress:
                result = run_trials(
                    params, replace(run, record_every=every) if recording else run,
                    trials=batch["trials"], seed=batch["seed"], workers=batch["workers"],
                    progress=progress,
                )  # fmt: skip
        except KeyboardInterrupt:
            _stopped("align", stopped_by, "nothing is kept (the trials' table and files are "
                     "written when all trials have run)")  # fmt: skip
    summary = result.summary()
    errors: list[str] = []
    files = _write_files(
        record, plot, Trajectory.from_trials(result) if recording else None,
        lambda: Trajectory.from_trials(run_trials(
            params, replace(run, record_every=1), trials=1, seed=batch["seed"], workers=1)),
        page, errors,
    )  # fmt: skip
    _emit(summary, result.to_frame(), out, as_json,
          lambda: "\n".join([_report(summary, params, run, batch), *files]), errors,
          "align")  # fmt: skip


align = app.command("align")(_command("align", _align))


def _floats(option: str, text: str) -> list[float]:
    """A comma-separated list of numbers (``0,0.5,1``), refused in one line if it is not one."""
    parts = [v.strip() for v in text.split(",")]
    if not any(parts):
        raise ValueError(f"{option}: got {text!r}, must be at least one number")
    try:
        return [parse_real(option, v) for v in parts]
    except ValueError as exc:
        if "would read as inf" in str(exc):  # a number, too large for a float: say so
            raise
        raise ValueError(f"{option}: got {text!r}, must be numbers separated by commas") from None


def _order(options: dict[str, Any]) -> None:
    """Steady-state order parameter phi, its error, susceptibility and Binder cumulant.

    Every --noise (and --density) given makes one point of a curve; each point
    runs --trials trials from the paper's initial condition, discards
    --transient steps and averages phi over the next --steps steps.
    """
    from flocknav.order import (
        box_at,
        check_order_memory,
        check_order_run,
        grid_points,
        run_curve,
    )
    from flocknav.simulate import check_trials_memory

    table = option_table.for_command("order")
    given = {o.name: options[o.name] for o in table if o.role != option_table.OUTPUT}
    if options["config"] is not None:  # under the options given, as for align
        from flocknav.config import load_config

        try:
            keys = {**KEYS["order"], **{k: option_table.option("order", k).type
                                        for k in BATCH_KEYS}}  # fmt: skip
            for key, value in load_config(options["config"], keys).items():
                if given.get(key) is None:  # (noise and density: one number, as a string)
                    given[key] = repr(value) if key in ("noise", "density") else value
        except ValueError as exc:
            raise _fail(str(exc)) from None
    # The model's options as given (the model fills in the rest); the run's
    # and the batch's with their defaults.
    own = ("model", "noise", "density", "transient", "steps", "every", "trials", "seed",
           "record_every")  # fmt: skip
    values = {k: v for k, v in given.items() if v is not None}
    values.update({k: option_table.default("order", k) for k in own if given[k] is None})
    values.setdefault("workers", None)
    values.setdefault("box", None)
    out, plot, as_json, quiet = (options[k] for k in ("out", "plot", "as_json", "quiet"))
    record, view = options["record"], options["view"]
    try:
        _check_files(out, record, plot)
        check_weights(values)
        noises = _floats("noise", str(values.pop("noise")))
        density = values.pop("density")
        if given["density"] is None and values.get("dim") == 3:
            density = f"{DENSITY_3D:g}"
        densities = _floats("density", str(density))
        if given["box"] is not None and given["density"] is not None:
            raise ValueError("density: give either box or density, not both")
        run = {k: values.pop(k) for k in ("transient", "steps", "every")}
        check_order_run(**run)
        record_every = values.pop("record_every")
        check_int("record_every", record_every, minimum=1)
        batch = {k: values.pop(k) for k in ("trials", "seed", "workers")}
        check_int("trials", batch["trials"], minimum=1)
        check_int("seed", batch["seed"], minimum=0)
        if batch["workers"] is not None:
            check_int("workers", batch["workers"], minimum=1)
        model = values.pop("model")
        box = values.pop("box")
        if box is None:  # (each point's box is set from its density below)
            box = box_at(values.get("agents", option_table.default("order", "agents")),
                         densities[0], values.get("dim", 2))  # fmt: skip
        base = AlignmentParams.for_model(model, **values, box=box)
        points = grid_points(base, noises, None if given["box"] is not None else densities)
        check_order_memory(base, run["transient"], run["steps"], batch["workers"], batch["trials"])
        # --record and --view rerun each point's trials recorded (the same streams).
        recorded_run = RunParams(threshold=None, max_steps=run["transient"] + run["steps"] - 1,
                                 record_every=record_every)  # fmt: skip
        if record is not None or view is not None:
            check_trials_memory(base, recorded_run, batch["trials"], batch["workers"])
        _check_view(view, recorded_run.max_steps // record_every + 1, base.agents, base.dim)
    except ValueError as exc:
        raise _fail(str(exc)) from None
    _compile_notice("order", dim=base.dim)
    finished: list[Any] = []
    out_error: list[str] = []  # (the last failure to write --out, if it failed)

    def keep(point: Any) -> None:  # every finished point is in --out at once
        finished.append(point)
        if out is not None:
            out_error.clear()
            _attempt("out", out, lambda: write_table(_order_rows(finished), out), out_error)

    with _stoppable() as stopped_by:
        try:
            with _progress(len(points) * batch["trials"], "order", quiet) as progress:
                curve = run_curve(points, **run, **batch, progress=progress, done=keep)
        except KeyboardInterrupt:
            done = len(finished)
            hint = "" if out is not None else " (give --out FILE to keep the finished points)"
            kept = f"{done} of {len(points)} points had finished; nothing is kept{hint}"
            if done and out is not None and not out_error:
                kept = f"the {done} of {len(points)} points that had finished are in {out}"
            _stopped("order", stopped_by, kept)
    rows = [point.summary() for point in curve]
    seconds = sum(point.seconds for point in curve)
    points_json = [{k: _json_number(v) for k, v in row.items()} for row in rows]
    summary = {"agents": base.agents, "box": curve[0].params.box, "trials": batch["trials"],
               "seconds": seconds, "points": points_json}  # fmt: skip
    trials_text = f"{batch['trials']} trial{'s' if batch['trials'] > 1 else ''}"
    lines = [
        f"flocknav order: {base.model}  N = {base.agents}  v0 = {base.speed:g}  "
        f"r = {base.radius:g}  noise model {base.noise_model}"
        f"{'  (each drone counts itself)' if base.include_self else ''}"
        f"{'  in 3D' if base.dim == 3 else ''}",
        f"  {trials_text} a point; transient {run['transient']}, then "
        f"{run['steps']} steps sampled every {run['every']}",
        "      noise  density      box     phi_mean   phi_sem  susceptibility   binder",
    ]
    for row in rows:
        sem = "-" if row["phi_sem"] is None else f"{row['phi_sem']:.4f}"
        lines.append(
            f"  {row['noise']:9.4g} {row['density']:8.4g} {row['box']:8.4g}     "
            f"{row['phi_mean']:.4f}  {sem:>8}  {row['susceptibility']:14.4g}  "
            f"{row['binder']:7.4f}"
        )
    lines.append(f"  wall time        {seconds:.2f} s")
    errors = list(out_error)
    if record is not None or view is not None:
        with _stoppable() as stopped_by:
            try:
                lines += _order_recordings(curve, recorded_run, batch, record, view, errors)
            except KeyboardInterrupt:
                kept = (f"the whole curve is in {out}" if out is not None and not errors
                        else "the curve was not written (no --out)")  # fmt: skip
                _stopped("order", stopped_by, f"{kept}; the recordings are not all written")
    if plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        from flocknav.plots import order_curve

        if _attempt("plot", plot, lambda: save_figure(order_curve(rows), plot), errors):
            lines.append(f"  figure           {plot}")
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        typer.echo("\n".join(lines))
        if out is not None and not out_error:
            typer.echo(f"  trials written   {out}")
    _report_errors("order", errors)


def _order_recordings(
    curve: list[Any], run: RunParams, batch: dict[str, Any], record: Path | None,
    view: Path | None, errors: list[str],
) -> list[str]:  # fmt: skip
    """Each point's trials recorded (``--record``) and trial 0 as a page (``--view``; with
    ``--view`` alone only trial 0 is rerun).

    With several points, point K's files are FILE-pointK.nc and FILE-pointK.html.
    """
    from flocknav.simulate import run_trials
    from flocknav.trajectory import Trajectory

    def named(path: Path | None, k: int) -> Path | None:
        if path is None or len(curve) == 1:
            return path
        return path.with_name(f"{path.stem}-point{k}{path.suffix}")

    lines = []
    for k, point in enumerate(curve):
        trials = run_trials(point.params, run, trials=batch["trials"] if record else 1,
                            seed=batch["seed"], workers=batch["workers"])  # fmt: skip
        lines += _write_files(named(record, k), None, Trajectory.from_trials(trials),
                              lambda: None, named(view, k), errors)  # fmt: skip
    return lines


def _order_rows(curve: list[Any]) -> Any:
    """One row per trial and point of a curve (``point`` numbers them in order)."""
    import pandas as pd

    return pd.concat([p.to_frame().assign(point=k) for k, p in enumerate(curve)],
                     ignore_index=True)  # fmt: skip


order = app.command("order")(_command("order", _order))


def _compile_notice(command: str, kinds: tuple[str, ...] = (), dim: int = 2) -> None:
    """Say on stderr that a first run compiles its kernels (numba caches them after).

    ``kinds`` are the set-ups the command runs (``align`` and/or flights);
    by default the command's own. ``dim`` 3: the 3D engine's kernels.
    """
    from flocknav.kernels import uncached
    from flocknav.kernels.neighbours import neighbour_lists

    flights = any(kind not in ("align", "order") for kind in kinds or (command,))
    if dim == 3:  # one compiled loop for 3D trials and flights
        from flocknav.kernels.space3d import run3

        cold = uncached(run3)
    else:
        from flocknav.kernels.engine import run

        cold = uncached(run, *((neighbour_lists,) if flights else ()))
    if cold:
        typer.echo(
            f"flocknav {command}: compiling the kernels (once; about 30-90 s, cached for later"
            " runs)",
            err=True,
        )


@contextmanager
def _progress(total: int, desc: str, quiet: bool) -> Iterator[Callable[..., None] | None]:
    """A tqdm bar on stderr (only on a terminal and unless quiet), as a progress callback.

    The callback takes the number done and, optionally, a new total. There is no bar
    for a total of one (one trial, flight, chunk or frame): it could only jump from 0
    to 1 at the end, as nothing counts the steps within one.
    """
    if quiet or not sys.stderr.isatty() or total == 1:
        yield None
        return
    from tqdm import tqdm

    unit = {"frames": "frame", "chunks": "chunk"}.get(desc, "trial")
    bar = tqdm(total=total or None, unit=unit, desc=desc, file=sys.stderr)

    def update(done: int, new_total: int | None = None) -> None:
        if new_total is not None and bar.total != new_total:
            bar.reset(total=new_total)
        bar.update(done - bar.n)

    try:
        yield update
    finally:
        bar.close()


def _emit(
    summary: dict[str, Any],
    frame: Any,
    out: Path | None,
    as_json: bool,
    text: Callable[[], str],
    errors: list[str] | None = None,
    command: str = "",
) -> None:
    """Write the table (if asked), then print the summary as JSON or text; then the
    outputs that could not be written (``errors``), if any, and exit status 1."""
    errors = [] if errors is None else errors
    written = out is not None and _attempt("out", out, lambda: write_table(frame, out), errors)
    if as_json:
        typer.echo(json.dumps({k: _json_number(v) for k, v in summary.items()}))
    else:
        typer.echo(text())
        if written:
            typer.echo(f"  trials written   {out}")
    _report_errors(command, errors)


def _json_number(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def main() -> None:
    """The ``flocknav`` program. A run stopped by a signal (exit status 130 or 143) ends
    at once, its line said: threads still at work (compiling the kernels, which no
    signal interrupts) are not waited for, so a second Ctrl-C meets no thread join."""
    import threading

    try:
        app()
    except SystemExit as exc:
        if exc.code in (130, 143) and any(
            t.is_alive() and not t.daemon for t in threading.enumerate()
            if t is not threading.main_thread()
        ):  # fmt: skip
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(int(exc.code))
        raise


def _resolve_flight(
    kind: str, options: dict[str, Any], config: Path | None
) -> tuple[Any, dict[str, Any]]:
    """``(params, batch)`` for a flight command; batch holds the scenario too."""
    merged = _merge(options, config, NAVIGATE_KEYS if kind == "navigate" else AVOID_KEYS)
    batch = _batch(merged, kind)
    params, scenario = build(kind, merged)
    from flocknav.navigation import check_flights_memory

    recording = options.get("record") is not None or options.get("view") is not None
    every = batch["record_every"] if recording else 0
    _check_view(options.get("view"), scenario.max_steps // batch["record_every"] + 1,
                params.agents, params.dim)  # fmt: skip
    check_flights_memory(params, scenario, batch["trials"], batch["workers"], scenario.run(every))
    if options.get("plot") is not None and not recording:  # trial 0 again, every step
        check_flights_memory(params, scenario, 1, 1, scenario.run(1))
    from flocknav.scenarios.paths import ConstantHeading

    record = options.get("record")
    if record is not None and (scenario.laps == 0 or isinstance(scenario.path, ConstantHeading)):
        # Every flight flies max_steps steps: the file's size is known before any work.
        from flocknav.trajectory import check_disk_space, recording_bytes

        frames = scenario.max_steps // batch["record_every"] + 1
        size = recording_bytes(batch["trials"], frames, params.agents, params.dim)
        check_disk_space("record", record, size)
    return params, {**batch, "scenario": scenario}


# The real-world conditions a flight header shows when they are not at their default.
_CONDITIONS = ("a_max", "omega_max", "dt", "hazard", "p_loss", "delay", "max_neighbours",
               "sigma_pos", "sigma_heading")  # fmt: skip


def _flight_header(command: str, params: Any, batch: dict[str, Any]) -> list[str]:
    from dataclasses import fields

    defaults = {f.name: f.default for f in fields(params)}
    changed = [f"{k} = {option_table.format_default(getattr(params, k))}" for k in _CONDITIONS
               if getattr(params, k) != defaults[k]]  # fmt: skip
    failures = batch["scenario"].failures
    if failures:
        changed.append("failures " + ",".join(f"{d}:{k}" for d, k in failures))
    return [
        f"flocknav {command}: {'3D  ' if params.dim == 3 else ''}N = {params.agents}  "
        f"v0 = {params.speed:g}  r = {params.radius:g}  eta = {params.noise:g}  "
        f"{weights_text(params)}  "
        f"regulation {'on' if params.regulation else 'off'}",
        *([f"  conditions       {'  '.join(changed)}  (docs/realworld.md)"] if changed else []),
        f"  trials           {batch['trials']} (seed {batch['seed']}, {batch['workers']} worker"
        f"{'s' if batch['workers'] > 1 else ''})",
    ]


def _condition_lines(s: dict[str, Any]) -> list[str]:
    """The radio's and the failures' totals, where there were any."""
    lines = []
    sent = s["messages_delivered"] + s["messages_lost"]
    if sent:
        share = 100 * s["messages_lost"] / sent
        lines.append(f"  radio            {s['messages_delivered']} messages delivered, "
                     f"{s['messages_lost']} lost ({share:.1f} %)")  # fmt: skip
    if s["failed"]:
        lines.append(f"  failures         {s['failed']} drones failed; {s['failed_collisions']} "
                     "pair-steps of a live drone closer than safety to a failed one")  # fmt: skip
    return lines


def _navigate(options: dict[str, Any]) -> None:
    """Flocking navigation: only drone 0 knows the rectangular path (paper 4.3.1, Figure 9)."""
    out, config, record, plot = (options[k] for k in ("out", "config", "record", "plot"))
    as_json, quiet = options["as_json"], options["quiet"]
    try:
        _check_files(out, record, plot)
        params, batch = _resolve_flight("navigate", options, config)
    except ValueError as exc:
        raise _fail(str(exc)) from None
    paths = (out, record, plot, options["view"])
    _fly("navigate", params, batch, paths, as_json, quiet, _navigate_report)


navigate = app.command("navigate")(_command("navigate", _navigate))


def _navigate_report(params: Any, batch: dict[str, Any], s: dict[str, Any]) -> list[str]:
    path = batch["scenario"].path
    x0, y0 = path.points[0][:2]
    w = path.points[1][0] - x0
    h = path.points[2][1] - y0
    start = ", ".join(f"{c:g}" for c in path.points[0])
    height = f" at altitude {path.points[0][2]:g}" if len(path.points[0]) == 3 else ""
    return [
        f"  path             rectangle {w:g} x {h:g}{height} from ({start}), "
        f"{batch['scenario'].laps} lap(s)",
        _followers_line(params, s),
    ]


def _followers_line(params: Any, s: dict[str, Any]) -> str:
    return (
        f"  followers        mean {s['followers_mean']:.2f} of {params.agents - params.informed} "
        f"(min {s['followers_min']}, max {s['followers_max']}) in the informed drone's "
        "group at the end"
    )


def _avoid(options: dict[str, Any]) -> None:
    """Obstacle avoidance at the wall x = 13, with or without layer regulation (paper 4.3.2)."""
    out, config, record, plot = (options[k] for k in ("out", "config", "record", "plot"))
    as_json, quiet = options["as_json"], options["quiet"]
    try:
        _check_files(out, record, plot)
        params, batch = _resolve_flight("avoid", options, config)
    except ValueError as exc:
        raise _fail(str(exc)) from None
    paths = (out, record, plot, options["view"])
    _fly("avoid", params, batch, paths, as_json, quiet, _avoid_report)


avoid = app.command("avoid")(_command("avoid", _avoid))


def _avoid_report(params: Any, batch: dict[str, Any], s: dict[str, Any]) -> list[str]:
    scenario = batch["scenario"]
    w = scenario.obstacles[0]
    heading = (
        "along the surface"
        if w.heading is None
        else f"({', '.join(f'{c + 0.0:.4f}' for c in w.heading)})"
        if isinstance(w.heading, tuple)
        else f"{w.heading:.4f}"
    )
    # (Dis averages what there is when the flight is shorter than t_dis.)
    span = min(scenario.t_dis, scenario.max_steps + 1)
    over = f"{span} steps" + ("" if span == scenario.t_dis else f" (all; t_dis = {scenario.t_dis})")
    return [
        f"  obstacle         wall x = {w.point[0]:g} (detected within {w.detection:g}, "
        f"avoidance heading {heading})",
        f"  Dis (eq. 24)     {s['dis_mean']:.4f}  mean distance to the wall over the last "
        f"{over}, averaged over trials",
        f"  closest approach {s['closest_approach_min']:.4f}  (min over drones, steps and trials;"
        " > 0: nobody reached the wall)",
        f"  crossed          {s['crossed']} of {s['trials']} trials; {s['collisions']} moves ended "
        "beyond the wall",
        _followers_line(params, s),
    ]


def _fly(
    command: str,
    params: Any,
    batch: dict[str, Any],
    paths: tuple[Path | None, Path | None, Path | None, Path | None],
    as_json: bool,
    quiet: bool,
    details: Callable[[Any, dict[str, Any], dict[str, Any]], list[str]],
) -> None:
    from flocknav.navigation import run_flights
    from flocknav.trajectory import Trajectory

    out, record, plot, page = paths
    recording = record is not None or page is not None
    scenario = batch["scenario"]
    _compile_notice(command, dim=params.dim)
    finished: dict[int, Any] = {}  # trial -> FlightResult, as each flight ends
    begin = time.perf_counter()
    with _stoppable() as stopped_by:
        try:
            with _progress(batch["trials"], command, quiet) as progress:
                flights = run_flights(
                    params,
                    scenario,
                    trials=batch["trials"],
                    seed=batch["seed"],
                    workers=batch["workers"],
                    record_every=batch["record_every"] if recording else 0,
                    progress=progress,
                    done=lambda result: finished.__setitem__(result.trial, result),
                )
        except KeyboardInterrupt:
            kept = _keep_flights(command, params, batch, finished, (out, record),
                                 time.perf_counter() - begin)  # fmt: skip
            _stopped(command, stopped_by, kept)
    s = flights.summary()
    errors: list[str] = []
    files = _write_files(
        record, plot, Trajectory.from_flights(flights, command) if recording else None,
        lambda: Trajectory.from_flights(run_flights(
            params, scenario, trials=1, seed=batch["seed"], workers=1, record_every=1), command),
        page, errors,
    )  # fmt: skip

    def text() -> str:
        lines = [
            *_flight_header(command, params, batch),
            *details(params, batch, s),
            f"  closest drones   {s['min_distance']:.4f}  ({s['drone_collisions']} pair-steps "
            f"closer than {scenario.safety:g})",
            *_condition_lines(s),
            f"  wall time        {s['seconds']:.2f} s",
            *files,
        ]
        return "\n".join(lines)

    _emit(s, flights.to_frame(), out, as_json, text, errors, command)


def _keep_flights(
    command: str,
    params: Any,
    batch: dict[str, Any],
    finished: dict[int, Any],
    paths: tuple[Path | None, Path | None],
    seconds: float,
) -> str:
    """Write the flights that finished before a stop (trials 0 .. k-1: they start in order)
    to ``--out`` and ``--record``; returns what was kept, in words."""
    from flocknav.navigation import Flights
    from flocknav.trajectory import Trajectory

    done = 0
    while done in finished:
        done += 1
    total = batch["trials"]
    wanted = any(p is not None for p in paths)
    if not done or not wanted:
        hint = "" if wanted else " (give --out FILE to keep the finished flights' rows)"
        return f"{done} of {total} flights had finished; nothing is kept{hint}"
    flights = Flights(params, batch["scenario"], batch["seed"],
                      tuple(finished[i] for i in range(done)), seconds)  # fmt: skip
    errors: list[str] = []
    written = []
    out, record = paths
    if out is not None and _attempt("out", out, lambda: write_table(flights.to_frame(), out),
                                    errors):  # fmt: skip
        written.append(str(out))
    if record is not None and _attempt(
        "record", record, lambda: Trajectory.from_flights(flights, command).write(record), errors
    ):
        written.append(str(record))
    for line in errors:
        typer.echo(f"error: {line}", err=True)
    where = f"are in {' and '.join(written)}" if written else "could not be written"
    trials = "trial 0" if done == 1 else f"trials 0 to {done - 1}"
    return f"the {done} of {total} flights that had finished ({trials}) {where}"


def _animate(options: dict[str, Any]) -> None:
    """Render a recorded run to a GIF or MP4, coloured by layer, with Deg(k) and layer counts.

    A 3D recording is drawn as 3D arrows in the cube, in a fixed view or (--rotate) a turning one.
    """
    trajectory, output, trial, stride, fps, rotate, quiet = _given(
        "animate", options, "trajectory", "output", "trial", "stride", "fps", "rotate", "quiet"
    )
    from flocknav.animation import animate as render
    from flocknav.animation import check_output, check_rotate
    from flocknav.trajectory import Trajectory

    try:
        check_output(output, fps, stride)
        check_writable("output", output)
        require("animate", "video", "matplotlib", "xarray", "h5netcdf", "imageio", "imageio_ffmpeg")
        traj = Trajectory.read(trajectory)
        check_rotate(traj, rotate)
        frames = len(range(0, traj.check_trial(trial), stride))
    except ValueError as exc:
        raise _fail(str(exc)) from None
    try:
        with _progress(frames, "frames", quiet) as progress:
            done = render(traj, output, trial=trial, stride=stride, fps=fps, progress=progress,
                          rotate=rotate)  # fmt: skip
    except OSError as exc:
        raise _write_failed("output", output, exc) from None
    dims = " 3D" if traj.dim == 3 else ""
    typer.echo(f"flocknav animate: {done} frame{'' if done == 1 else 's'} of trial {trial} "
               f"({traj.kind}{dims}) -> {output}")  # fmt: skip


animate = app.command("animate")(_command("animate", _animate))


def _view(options: dict[str, Any]) -> None:
    """Write a recorded run as one self-contained HTML page: a player that opens offline."""
    trajectory, output, trial, every, max_frames, title, max_size = _given(
        "view", options, "trajectory", "output", "trial", "every", "max_frames", "title", "max_size"
    )
    from flocknav.viewer import PageTooLargeError, ViewOptions, check_output, write_view

    try:
        ViewOptions(trial, every, max_frames, title, max_size)
        check_output(output)
        check_writable("output", output)
        require("view", "io", "xarray", "h5netcdf", "h5py")
        page = write_view(trajectory, output, trial=trial, every=every, max_frames=max_frames,
                          title=title, max_size=max_size)  # fmt: skip
    except PageTooLargeError as exc:
        raise _fail(exc.message(cli=True)) from None
    except ValueError as exc:
        raise _fail(str(exc)) from None
    except OSError as exc:
        raise _write_failed("output", output, exc) from None
    typer.echo(
        f"flocknav view: {page.frames} frame{'' if page.frames == 1 else 's'} of trial "
        f"{page.trial} ({page.drones} drones, "
        f"{page.dims}D) -> {output} ({page.size / 1e6:.2f} MB)"
    )


view = app.command("view")(_command("view", _view))


def _reproduce(options: dict[str, Any]) -> None:
    """Rerun the paper's experiments: NAME.parquet, NAME.json, NAME.png and report.md in OUT."""
    names, quick, trials, seed, workers, out, quiet = _given(
        "reproduce", options, "names", "quick", "trials", "seed", "workers", "out", "quiet"
    )
    from flocknav.experiments import EXPERIMENTS, Settings, resolve_names, write_outcome
    from flocknav.experiments.report import write_report

    try:
        chosen = resolve_names(list(names or []))
        if trials is not None:
            check_int("trials", trials, minimum=1)
            from flocknav.resources import check_memory

            # Each experiment keeps a row per trial of each of its points (100 at most).
            check_memory(f"reproduce with {trials} trials a point", trials * 100 * 2048.0)
        check_int("seed", seed, minimum=0)
        if workers is not None:
            check_int("workers", workers, minimum=1)
        require("reproduce", "all", "matplotlib")
        if "hierarchy" in chosen:
            require("reproduce", "tune", "optuna")
        check_writable("out", out, folder=True)
    except ValueError as exc:
        raise _fail(str(exc)) from None
    import matplotlib

    matplotlib.use("Agg")
    _compile_notice("reproduce", ("align", "navigate"))
    finished: list[str] = []
    stopped_by: list[int] = []
    _stop_on_sigterm(stopped_by)
    try:
        for name in chosen:
            begin = time.perf_counter()
            with _progress(0, name, quiet) as bar:
                settings = Settings(quick=quick, trials=trials, seed=seed, workers=workers,
                                    progress=bar)  # fmt: skip
                outcome = EXPERIMENTS[name](settings)
            try:
                write_outcome(outcome, out)
            except OSError as exc:
                kept = f"; the finished ({', '.join(finished)}) are in {out}" if finished else ""
                typer.echo(f"error: out: cannot write {name}'s results to {str(out)!r} "
                           f"({exc.strerror or exc}){kept}", err=True)  # fmt: skip
                raise typer.Exit(code=1) from None
            finished.append(name)
            seconds = time.perf_counter() - begin
            typer.echo(f"{name:7s} {seconds:7.1f} s  -> {out / name}.{{parquet,json,png}}")
    except KeyboardInterrupt:
        import signal

        signum = stopped_by[0] if stopped_by else int(signal.SIGINT)
        if finished:
            write_report(out, finished, quick)
        rest = [n for n in chosen if n not in finished]
        typer.echo(
            f"flocknav reproduce: stopped by {signal.Signals(signum).name} during {rest[0]}; "
            + (
                f"the finished ({', '.join(finished)}) and their report are in {out}; "
                if finished
                else ""
            )
            + f"run flocknav reproduce {' '.join(rest)} for the rest",
            err=True,
        )
        raise typer.Exit(code=128 + signum) from None
    finally:
        _stop_on_sigterm(None)
    report = write_report(out, chosen, quick)
    typer.echo(f"report  {report}")


reproduce = app.command("reproduce")(_command("reproduce", _reproduce))


_PREVIOUS_SIGTERM: list[Any] = []


def _stop_on_sigterm(stopped_by: list[int] | None) -> None:
    """Make SIGTERM interrupt like SIGINT (KeyboardInterrupt), appending its number to
    ``stopped_by``; ``None`` puts the previous handler back. (Only the main thread can.)"""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return
    if stopped_by is None:
        if _PREVIOUS_SIGTERM:
            signal.signal(signal.SIGTERM, _PREVIOUS_SIGTERM.pop())
        return

    def stop(signum: int, frame: Any) -> None:
        stopped_by.append(signum)
        raise KeyboardInterrupt

    _PREVIOUS_SIGTERM.append(signal.signal(signal.SIGTERM, stop))


@contextmanager
def _stoppable() -> Iterator[list[int]]:
    """While the block runs, SIGTERM interrupts as SIGINT does (KeyboardInterrupt), once:
    a second SIGTERM ends the process at once. Yields the list that receives the
    signal's number. (Only the main thread can set handlers; elsewhere nothing changes.)"""
    import signal
    import threading

    stopped_by: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield stopped_by
        return

    def stop(signum: int, frame: Any) -> None:
        if stopped_by:  # (asked twice: no more waiting for the trials under way)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGTERM)
        stopped_by.append(signum)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield stopped_by
    finally:
        signal.signal(signal.SIGTERM, previous)


def _stopped(command: str, stopped_by: list[int], kept: str) -> NoReturn:
    """Say in one line that the run was stopped and what it kept; exit 128 + the signal."""
    import signal

    signum = stopped_by[0] if stopped_by else int(signal.SIGINT)
    typer.echo(f"flocknav {command}: stopped by {signal.Signals(signum).name}; {kept}", err=True)
    raise typer.Exit(code=128 + signum)


def check_scheduler(address: str) -> None:
    """Refuse, before any work, a ``--scheduler`` that is no address at all.

    An address is ``local`` or HOST:PORT, optionally after a protocol
    (``tcp://10.0.0.5:8786``; ``inproc://`` ones have no port); whether
    something listens there is found when it is reached.
    """
    protocol, _, rest = address.rpartition("://")
    host, colon, port = rest.rpartition(":")
    network = protocol in ("", "tcp", "tls", "ucx", "ws", "wss")
    has_port = bool(colon and host and port.isascii() and port.isdigit())
    plain = bool(rest) and not any(c.isspace() for c in address)
    if address != "local" and not (plain and (has_port or not network)):
        raise ValueError(
            f"scheduler: got {address!r}, must be a Dask scheduler address HOST:PORT (such as "
            "tcp://10.0.0.5:8786) or local for a LocalCluster"
        )


def _dask_executor(address: str, workers: int | None) -> Any:
    """A concurrent.futures executor on a Dask cluster (``local`` starts a LocalCluster).

    ``address`` has passed :func:`check_scheduler` (both callers check it before any work).
    """
    require("scheduler", "cluster", "distributed")
    from distributed import Client

    try:
        if address == "local":
            # The client owns the cluster (closing it closes the cluster), and
            # its worker processes exit when this process dies.
            client = Client(  # type: ignore[no-untyped-call]
                n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                dashboard_address=None,
            )  # fmt: skip
        else:
            client = Client(address, timeout=10)  # type: ignore[no-untyped-call]
    except (OSError, TimeoutError, ValueError) as exc:
        reason = " ".join(str(exc).split())
        raise ValueError(f"scheduler: got {address!r}, cannot reach it: {reason}") from None
    return client


def _sweep(options: dict[str, Any]) -> None:
    """Sweep a grid of parameters times n trials; results are written chunk by chunk.

    SIGINT or SIGTERM stops it at once (exit status 130 or 143), keeping the
    finished chunks: the same command resumes.
    """
    config, out, workers, scheduler, quiet = _given(
        "sweep", options, "config", "out", "workers", "scheduler", "quiet"
    )

    from flocknav.sweeps import check_size, load_spec, pending, plan_workers, sweep

    begin = time.perf_counter()
    client = None
    try:
        if scheduler is not None:
            check_scheduler(scheduler)
        if workers is not None:
            check_int("workers", workers, minimum=1)
        spec = load_spec(config)
        check_size(spec)
        check_writable("out", out, folder=True)
        todo = pending(spec, out)
        count, note = plan_workers(workers, len(todo))
        if scheduler is not None:
            client = _dask_executor(scheduler, count if scheduler == "local" else workers)
    except ValueError as exc:
        raise _fail(str(exc)) from None
    if note and scheduler in (None, "local"):
        typer.echo(f"flocknav sweep: {note}", err=True)
    if todo:
        _compile_notice("sweep", (spec.kind,))
    finished = [spec.chunks - len(todo)]
    stopped_by: list[int] = []
    try:
        _stop_on_sigterm(stopped_by)
        with _progress(spec.chunks, "chunks", quiet) as bar:

            def progress(done: int, total: int) -> None:
                finished[0] = done
                if bar is not None:
                    bar(done, total)

            table = sweep(
                spec, out, workers=count, progress=progress,
                executor=client.get_executor() if client is not None else None,
            )  # fmt: skip
    except KeyboardInterrupt:
        _stopped("sweep", stopped_by, f"{finished[0]} of {spec.chunks} chunks are in {out}; "
                 "run the same command to resume")  # fmt: skip
    except ValueError as exc:
        raise _fail(str(exc)) from None
    finally:
        _stop_on_sigterm(None)
        if client is not None:
            client.close()
    failed = int((table["status"] != "ok").sum())
    typer.echo(
        f"flocknav sweep: {spec.kind}, {spec.point_count} points x {spec.trials} trials = "
        f"{len(table)} rows in {spec.chunks} chunks ({spec.chunks - len(todo)} already done) "
        f"-> {out}  ({time.perf_counter() - begin:.1f} s, {failed} failed)"
    )


sweep = app.command("sweep")(_command("sweep", _sweep))


def _plot(options: dict[str, Any]) -> None:
    """Draw a recorded run's natural figure without rerunning it."""
    trajectory, output, trial = _given("plot", options, "trajectory", "output", "trial")
    from flocknav.trajectory import Trajectory

    try:
        _check_figure("output", output)
        require("plot", "io", "xarray", "h5netcdf")
        traj = Trajectory.read(trajectory)
        traj.check_trial(trial)
    except ValueError as exc:
        raise _fail(str(exc)) from None
    import matplotlib

    matplotlib.use("Agg")
    from flocknav.plots import figure

    try:
        save_figure(figure(traj, trial), output)
    except OSError as exc:
        raise _write_failed("output", output, exc) from None
    typer.echo(f"flocknav plot: trial {trial} ({traj.kind}{' 3D' if traj.dim == 3 else ''}) "
               f"-> {output}")  # fmt: skip


plot = app.command("plot")(_command("plot", _plot))


# The batch keys a tune config file may hold besides the set-up's (as defaults).
_TUNE_BATCH = ("trials", "seed", "workers")


def _tune(options: dict[str, Any]) -> None:
    """Tune numeric options of a set-up with Optuna on common random numbers.

    Every candidate runs the same trials 0..n-1 of --seed; the set-up's
    defaults for the tuned keys are evaluated once on them too, and the best
    is reported against them (a paired standard error). A trial that did not
    converge counts as max_steps in the k_con objectives. SIGINT or SIGTERM
    stops it, keeping the finished evaluations in --study: the same command
    resumes.
    """

    typed = {k: options[k] for k in _TUNE_BATCH}  # over the config file's, when there is one
    options = _defaults("tune", {k: v for k, v in options.items() if k not in _TUNE_BATCH})
    kind, config, study, out, plot, sampler, scheduler, as_json, quiet = (
        options[k]
        for k in ("kind", "config", "study", "out", "plot", "sampler", "scheduler", "as_json",
                  "quiet")
    )  # fmt: skip
    client = None
    try:
        require("tune", "tune", "optuna")
        if sampler == "cmaes":
            require("sampler", "tune", "cmaes")
        from flocknav import tune as tuning

        if kind not in tuning.KINDS:
            raise ValueError(f"kind: got {kind!r}, must be one of {', '.join(tuning.KINDS)}")
        if scheduler is not None:
            check_scheduler(scheduler)
        fixed: dict[str, Any] = {}
        batch: dict[str, Any] = {}
        if config is not None:
            from flocknav.config import load_config

            types = {k: option_table.option("tune", k).type for k in _TUNE_BATCH}
            given = load_config(config, {**KEYS[kind], **types})
            batch = {k: given.pop(k) for k in _TUNE_BATCH if k in given}
            fixed = given
        fixed |= tuning.parse_set(kind, list(options["set"] or []))
        # The command line over the config file over the table's defaults.
        trials, seed, workers = (
            typed[k] if typed[k] is not None else batch.get(k, option_table.default("tune", k))
            for k in _TUNE_BATCH
        )
        budget = options["budget"]
        _check_out(out)
        if plot is not None:
            _check_figure("plot", plot)
        if study is not None:
            check_writable("study", study)
            for option, path in (("out", out), ("plot", plot)):
                if path is not None and path.resolve() == study.resolve():
                    raise ValueError(
                        f"{option}: got {str(path)!r}, the --study file itself; give another file"
                    )
        # Everything else is checked once, by prepare, which opens the study.
        plan = tuning.prepare(
            kind, fixed, options["params"], options["objective"], trials=trials, budget=budget,
            seed=seed, workers=workers, storage=study, sampler=sampler,
            direction=options["direction"],
        )  # fmt: skip
        if scheduler is not None:
            client = _dask_executor(scheduler, workers)
    except ValueError as exc:
        raise _fail(str(exc)) from None
    _compile_notice("tune", (kind,))
    stopped_by: list[int] = []
    _stop_on_sigterm(stopped_by)
    bar = None
    if not quiet and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=budget, unit="eval", desc="tune", file=sys.stderr)

    def progress(done: int, total: int, best: float | None) -> None:
        if bar is not None:
            bar.update(done - bar.n)
            if best is not None:
                bar.set_postfix_str(f"best {best:.4g}")

    try:
        result = plan.run(executor=client.get_executor() if client is not None else None,
                          progress=progress)  # fmt: skip
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        if study is None:
            kept = "nothing is kept (no --study file); give --study FILE.db to make it resumable"
        else:
            done = len(tuning.completed(plan.study))
            kept = f"{done} of {budget} evaluations are in {study}; run the same command to resume"
        _stopped("tune", stopped_by, kept)
    except ValueError as exc:
        raise _fail(str(exc)) from None
    finally:
        if bar is not None:
            bar.close()
        _stop_on_sigterm(None)
        if client is not None:
            client.close()
    lines = _tune_report(result, sampler, study)
    if out is not None:
        write_table(result.table(), out)
        lines.append(f"  evaluations      {out}")
    if plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        save_figure(tuning.figure(result), plot)
        lines.append(f"  figure           {plot}")
    if as_json:
        typer.echo(json.dumps({**result.summary(), "study": None if study is None else str(study)}))
        return
    typer.echo("\n".join(lines))


tune = app.command("tune")(_command("tune", _tune))


def _tune_report(result: Any, sampler: str, study: Path | None) -> list[str]:
    def values(chosen: dict[str, Any]) -> str:
        return "  ".join(
            f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}" for k, v in chosen.items()
        )

    def pm(value: float, error: float) -> str:
        return f"{value:.4g} +- {'n/a' if not math.isfinite(error) else f'{error:.2g}'}"

    best = result.study.best_trial.number
    lines = [
        f"flocknav tune: {result.kind}, {result.objective_name} ({result.direction}) over "
        f"{', '.join(result.space.names)}  ({sampler}, seed {result.seed})",
        f"  trials           {result.trials} per evaluation, the same for every candidate "
        f"(trials 0..{result.trials - 1} of seed {result.seed})",
        f"  evaluations      {result.evaluations}"
        + (f" in {study}" if study is not None else " (in memory)"),
        f"  best             {values(result.best)}  (evaluation {best})",
        f"  objective        {pm(result.objective, result.stderr)}",
    ]
    if result.default_error:
        lines.append(f"  default          none ({result.default_error})")
    else:
        lines += [
            f"  default          {values(result.default)}: "
            f"{pm(result.default_objective, result.default_stderr)}",
            f"  best - default   {pm(result.difference, result.difference_stderr)}  (paired: "
            "the same trials)",
        ]
    if result.objective_name.endswith("k_con"):
        lines.append("  (a trial that did not converge counts as max_steps)")
    lines.append(f"  wall time        {result.seconds:.2f} s")
    return lines
