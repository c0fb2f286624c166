"""The ``flocknav`` command line: a thin shell over the Python API.

Bad input is refused before any work starts with one line on stderr and exit
status 2; results go to stdout (``--json`` for machines) and ``--out`` files
are written atomically, so an interrupted run never leaves half a table.
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from flocknav.params import PAPER_DENSITY, AlignmentParams, RunParams, box_for_density

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Drone swarms with the hierarchical weighting Vicsek model (WVEM) and its baselines.",
)

TABLE_SUFFIXES = (".parquet", ".pq", ".csv")

# Every option of `align` that a config file may set, with its type.
ALIGN_KEYS: dict[str, type] = {
    "model": str,
    "agents": int,
    "box": float,
    "density": float,
    "radius": float,
    "speed": float,
    "noise": float,
    "k_alpha": float,
    "k_beta": float,
    "k_gamma": float,
    "informed": int,
    "reference": float,
    "update": str,
    "boundary": str,
    "threshold": float,
    "patience": int,
    "max_steps": int,
    "trials": int,
    "seed": int,
    "workers": int,
}
_RUN_KEYS = ("threshold", "patience", "max_steps")


def _fail(message: str) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code=2)


def _check_out(out: Path | None) -> None:
    if out is not None and out.suffix.lower() not in TABLE_SUFFIXES:
        raise ValueError(
            f"out: got {str(out)!r}, must end in {', '.join(TABLE_SUFFIXES)} (Parquet or CSV)"
        )


def write_table(frame: Any, out: Path) -> None:
    """Write a DataFrame as Parquet or CSV (by extension), atomically."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        if out.suffix.lower() == ".csv":
            frame.to_csv(tmp, index=False)
        else:
            frame.to_parquet(tmp, index=False)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)


def resolve_align(
    options: dict[str, Any], config: Path | None
) -> tuple[AlignmentParams, RunParams, dict[str, Any]]:
    """Merge a config file under the given options and build the parameters.

    Returns ``(params, run, batch)`` with batch = trials, seed, workers.
    """
    from flocknav.config import load_config

    given = {k: v for k, v in options.items() if v is not None}
    merged = {**(load_config(config, ALIGN_KEYS) if config else {}), **given}
    model = merged.pop("model", "wvem")
    density = merged.pop("density", None)
    if "box" in merged and density is not None:
        raise ValueError("density: give either box or density, not both")
    agents = merged.get("agents", AlignmentParams.agents)
    if "box" not in merged:
        merged["box"] = box_for_density(agents, PAPER_DENSITY if density is None else density)
    batch: dict[str, Any] = {k: merged.pop(k) for k in ("trials", "seed", "workers") if k in merged}
    run = RunParams(**{k: merged.pop(k) for k in _RUN_KEYS if k in merged})
    params = AlignmentParams.for_model(model, **merged)
    batch.setdefault("trials", 100)
    batch.setdefault("seed", 0)
    batch.setdefault("workers", os.cpu_count() or 1)
    from flocknav.params import check_int

    check_int("trials", batch["trials"], minimum=1)
    check_int("seed", batch["seed"], minimum=0)
    check_int("workers", batch["workers"], minimum=1)
    return params, run, batch


def _format(value: float | None, digits: int = 2) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def _report(summary: dict[str, Any], params: AlignmentParams, batch: dict[str, Any]) -> str:
    done = round(summary["converged_fraction"] * summary["trials"])
    reference = (
        "circular mean (self-consistency)"
        if params.informed == 0
        else f"{params.reference:.4f} rad ({params.informed} alpha drone"
        f"{'s' if params.informed > 1 else ''})"
    )
    lines = [
        f"flocknav align: {params.model}  N = {params.agents}  L = {params.box:g}  "
        f"rho = {params.density:.3f}  r = {params.radius:g}  v0 = {params.speed:g}  "
        f"eta = {params.noise:g}",
        f"  weights          k_alpha = {params.k_alpha:g}  k_beta = {params.k_beta:g}  "
        f"k_gamma = {params.k_gamma:g}  ({params.update} update)",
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
    if done < summary["trials"]:
        lines.append(
            "  (statistics over converged trials only; censored trials count as not converged)"
        )
    return "\n".join(lines)


@app.callback()
def _main() -> None:
    """Drone swarms with the hierarchical weighting Vicsek model (WVEM) and its baselines."""


@app.command()
def align(
    model: Annotated[
        str | None, typer.Option(help="vem, vem-alpha or wvem [default: wvem]")
    ] = None,
    agents: Annotated[int | None, typer.Option(help="Number of drones N [default: 201]")] = None,
    box: Annotated[float | None, typer.Option(help="Box side L [default: from --density]")] = None,
    density: Annotated[
        float | None, typer.Option(help=f"Density N/L^2 used for L [default: {PAPER_DENSITY}]")
    ] = None,
    radius: Annotated[float | None, typer.Option(help="Interaction radius r [default: 1]")] = None,
    speed: Annotated[float | None, typer.Option(help="Speed v0 [default: 0.03]")] = None,
    noise: Annotated[float | None, typer.Option(help="Noise intensity eta [default: 0]")] = None,
    k_alpha: Annotated[
        float | None, typer.Option(help="Weight of alpha drones [default: 10]")
    ] = None,
    k_beta: Annotated[float | None, typer.Option(help="Weight of beta drones [default: 5]")] = None,
    k_gamma: Annotated[
        float | None, typer.Option(help="Weight of gamma drones [default: 1]")
    ] = None,
    informed: Annotated[int | None, typer.Option(help="Alpha drones [default: 1; vem: 0]")] = None,
    reference: Annotated[
        float | None, typer.Option(help="Alpha heading / reference, radians [default: pi/4]")
    ] = None,
    update: Annotated[
        str | None, typer.Option(help="synchronous or sequential [default: synchronous]")
    ] = None,
    boundary: Annotated[
        str | None, typer.Option(help="periodic or open [default: periodic]")
    ] = None,
    threshold: Annotated[
        float | None, typer.Option(help="Consistency threshold Deg_d [default: 0.9984]")
    ] = None,
    patience: Annotated[
        int | None, typer.Option(help="Steps Deg must stay above threshold [default: 100]")
    ] = None,
    max_steps: Annotated[int | None, typer.Option(help="Step limit k_max [default: 20000]")] = None,
    trials: Annotated[int | None, typer.Option(help="Independent trials [default: 100]")] = None,
    seed: Annotated[int | None, typer.Option(help="Root seed [default: 0]")] = None,
    workers: Annotated[
        int | None, typer.Option(help="Parallel workers [default: all cores]")
    ] = None,
    out: Annotated[
        Path | None, typer.Option(help="Write one row per trial to FILE (.parquet or .csv)")
    ] = None,
    config: Annotated[
        Path | None, typer.Option(help="TOML file of the same options (underscored keys)")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON")] = False,
    quiet: Annotated[bool, typer.Option(help="No progress bar")] = False,
) -> None:
    """Alignment to the alpha drone in the periodic box (paper section 4.1, Table 1)."""
    options = {k: v for k, v in locals().items() if k in ALIGN_KEYS}
    try:
        _check_out(out)
        params, run, batch = resolve_align(options, config)
    except ValueError as exc:
        raise _fail(str(exc)) from None

    from flocknav.simulate import run_trials

    bar = None
    if not quiet and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=batch["trials"], unit="trial", desc=params.model, file=sys.stderr)
    try:
        result = run_trials(
            params,
            run,
            trials=batch["trials"],
            seed=batch["seed"],
            workers=batch["workers"],
            progress=(lambda done: bar.update(done - bar.n)) if bar else None,
        )
    finally:
        if bar:
            bar.close()
    summary = result.summary()
    if out is not None:
        write_table(result.to_frame(), out)
    if as_json:
        typer.echo(json.dumps({k: _json_number(v) for k, v in summary.items()}))
    else:
        typer.echo(_report(summary, params, batch))
        if out is not None:
            typer.echo(f"  trials written   {out}")


def _json_number(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def main() -> None:
    app()
