"""The three set-ups (align, navigate, avoid) from flat option dicts.

One place maps the flat keys that command options, config files and sweep
grids use (``agents``, ``k_alpha``, ``max_steps``, ``wall`` ...) onto the
parameter objects, so all three agree. Values are checked by the parameter
objects themselves; unknown keys are an error.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from flocknav import options
from flocknav.params import (
    DENSITY_3D,
    WEIGHT_NAMES,
    AlignmentParams,
    RunParams,
    box_for_density,
    check_real,
)

# The set-ups of config files and sweeps: the three commands, and the steady
# states of flocknav order (one noise and one density a point).
KINDS = (*options.COMMANDS, "order")

# The flat keys come from the one table of options (flocknav.options).
# Keys that say how much to run rather than what: not part of a set-up.
BATCH_KEYS: dict[str, type] = options.batch_keys()
ALIGN_KEYS: dict[str, type] = options.keys("align")
# The keys that navigate and avoid share.
FLOCK_KEYS: dict[str, type] = options.shared_keys(options.FLIGHTS)
KEYS: dict[str, dict[str, type]] = {kind: options.keys(kind) for kind in options.COMMANDS}
# A sweep point of order has one noise and one density (the command takes lists).
KEYS["order"] = {k: float if k in ("noise", "density") else t
                 for k, t in options.keys("order").items()}  # fmt: skip
_ORDER_RUN_KEYS = ("transient", "steps", "every")
_RUN_KEYS = ("threshold", "patience", "max_steps")
_SCENARIO_KEYS = ("max_steps", "safety", "laps", "t_dis", "swarm_metrics")


def check_keys(kind: str, values: dict[str, Any], where: str) -> None:
    """Refuse keys that the set-up does not have."""
    allowed = KEYS[kind]
    unknown = sorted(set(values) - set(allowed))
    if unknown:
        raise ValueError(
            f"{where}: unknown key {unknown[0]!r} for {kind}; allowed keys: {', '.join(allowed)}"
        )


def has_hop_weights(value: Any) -> bool:
    """Whether a ``hop_weights`` value gives weights (None, ``""`` and ``()`` give none)."""
    try:
        return value is not None and len(value.strip() if isinstance(value, str) else value) > 0
    except TypeError:
        return False  # no weights at all: the parameter object refuses it in its own words


def check_weights(values: dict[str, Any]) -> None:
    """Refuse k_alpha, k_beta or k_gamma given together with hop_weights.

    The parameter objects can only see a layer weight that differs from its
    default; here a key that is given at all counts, so ``--k-alpha 10``
    (the default, typed) with ``--hop-weights`` is refused too.
    """
    hop = values.get("hop_weights")
    if not has_hop_weights(hop):
        return  # the layer weights are k_alpha, k_beta, k_gamma
    for name in WEIGHT_NAMES:
        if name in values:
            raise ValueError(
                f"{name}: got {values[name]!r} together with hop_weights {hop!r}; give either "
                f"hop_weights or {', '.join(WEIGHT_NAMES)}"
            )


def build(kind: str, values: dict[str, Any]) -> tuple[Any, Any]:
    """The set-up's objects.

    ``(AlignmentParams, RunParams)`` for align, ``(FlockingParams, Scenario)``
    for navigate and avoid, and ``(AlignmentParams, run)`` for order, where
    run holds its ``transient``, ``steps`` and ``every``.
    """
    if kind not in KINDS:
        raise ValueError(f"kind: got {kind!r}, must be one of {', '.join(KINDS)}")
    check_keys(kind, values, "options")
    check_weights(values)
    values = dict(values)
    if kind == "align":
        return _align(values)
    if kind == "order":
        return _order(values)
    return _flight(kind, values)


def _order(values: dict[str, Any]) -> tuple[AlignmentParams, dict[str, int]]:
    """A steady-state point: the model (``vem`` by default) and its run.

    The box is sqrt(N / density) unrounded when only the density is given.
    """
    from flocknav.order import box_at, check_order_run

    run = {k: values.pop(k, options.default("order", k)) for k in _ORDER_RUN_KEYS}
    check_order_run(**run)
    model = values.pop("model", options.default("order", "model"))
    density = values.pop("density", None)
    if "box" in values and density is not None:
        raise ValueError("density: give either box or density, not both")
    if "box" not in values:
        dim = values.get("dim", 2)
        if density is None:
            density = DENSITY_3D if dim == 3 else float(options.default("order", "density"))
        values["box"] = box_at(values.get("agents", options.default("order", "agents")), density,
                               dim)  # fmt: skip
    return AlignmentParams.for_model(model, **values), run


def _align(values: dict[str, Any]) -> tuple[AlignmentParams, RunParams]:
    model = values.pop("model", options.default("align", "model"))
    density = values.pop("density", None)
    if "box" in values and density is not None:
        raise ValueError("density: give either box or density, not both")
    if "box" not in values:
        agents = values.get("agents", options.default("align", "agents"))
        # (None: the paper's density in 2D, DENSITY_3D in 3D)
        values["box"] = box_for_density(agents, density, values.get("dim", 2))
    run = RunParams(**{k: values.pop(k) for k in _RUN_KEYS if k in values})
    return AlignmentParams.for_model(model, **values), run


def _flight(kind: str, values: dict[str, Any]) -> tuple[Any, Any]:
    import math

    from flocknav.navigation import FlockingParams, avoidance_scenario, navigation_scenario
    from flocknav.params import check_dim

    dim = values.get("dim", 2)
    check_dim(dim)
    altitude = values.pop("altitude", None)
    if altitude is not None:
        from flocknav.navigation import check_altitude

        if dim != 3:
            raise ValueError(f"altitude: got {altitude!r}, only 3D flights have one (use dim 3)")
        check_altitude(altitude)
    height = {} if altitude is None else {"altitude": altitude}
    if kind == "navigate":
        from flocknav.scenarios.paths import rectangle, rectangle3d

        size = {k: values.pop(k) for k in ("width", "height") if k in values}
        if dim == 3:
            scenario = navigation_scenario(3, **height)
            scenario = replace(scenario, path=rectangle3d(**size, **height))
        else:
            scenario = replace(navigation_scenario(), path=rectangle(**size))
    else:
        from flocknav.scenarios.obstacles import wall, wall3d

        given = {k: values.pop(k) for k in ("wall", "detection", "avoid_heading") if k in values}
        for key, value in given.items():  # refused under the option's own name
            check_real(key, value, gt=0.0 if key == "detection" else None)
        x, detection, heading = (
            given.get(k, options.default("avoid", k))
            for k in ("wall", "detection", "avoid_heading")
        )
        region = avoidance_scenario(dim, **height).start_region
        if x < region[dim]:  # (refused under its own name, not as the start region's)
            raise ValueError(
                f"wall: got {x!r}, must be at x >= {region[dim]:g}: the flock starts in x from "
                f"{region[0]:g} to {region[dim]:g}, on the free side of the wall"
            )
        if dim == 3:  # the wall as a vertical half-space; the heading an azimuth
            aim = (math.cos(heading), math.sin(heading), 0.0)
            obstacle3 = wall3d(x, detection=detection, heading=aim)
            scenario = replace(avoidance_scenario(3, **height), obstacles=(obstacle3,))
        else:
            obstacle = wall(x, detection=detection, heading=heading)
            scenario = replace(avoidance_scenario(), obstacles=(obstacle,))
    scenario = replace(scenario, **{k: values.pop(k) for k in _SCENARIO_KEYS if k in values})
    failures = values.pop("failures", None)
    informed_at = values.pop("fail_informed_at", None)
    params = FlockingParams(**values)
    if failures is not None:
        scenario = replace(scenario, failures=failures)
    if informed_at is not None:
        from flocknav.navigation import fail_informed

        scenario = replace(scenario, failures=fail_informed(params, scenario, informed_at))
    from flocknav.navigation import check_faults, check_radio

    check_faults(params, scenario)
    check_radio(params, scenario.max_steps)
    return params, scenario
