"""A noisy black-box optimiser over the numeric options of a set-up (``flocknav tune``).

:func:`tune` searches the numeric keys of ``align``, ``navigate`` or
``avoid`` (the flat keys of :mod:`flocknav.setups`) for the values that
minimise (or maximise) an objective, a statistic of one outcome column over
``trials`` trials, with `Optuna <https://optuna.org>`_ (TPE by default).

* **Common random numbers**: every candidate runs the same trials
  0 .. n-1 from the same root seed, the streams ``SeedSequence(seed,
  spawn_key=(i,))`` of :mod:`flocknav.sweeps` (each evaluation *is* a
  one-point sweep), so candidates are compared on identical initial
  conditions and noise, and evaluating a candidate twice gives the same
  value.
* **Censoring**: a trial that has not converged by ``max_steps`` counts as
  ``max_steps`` in the k_con objectives (``mean_capped`` of
  :mod:`flocknav.experiments.common`), never as missing.
* **Standard errors**: each evaluation records std/sqrt(n) of its per-trial
  values (censored ones as counted); the best candidate is compared with the
  set-up's defaults on the same trials, and the difference's standard error
  is paired (the std of the per-trial differences / sqrt(n)).
* **Resumable**: with a storage (an SQLite file) a rerun continues the
  same study until it holds ``budget`` complete evaluations; a file made
  for another tuning is refused. The sampler of evaluation k is seeded from
  (seed, k), so a resumed study proposes what an uninterrupted one would.

:func:`optimise` is the loop alone, over any ``evaluate`` function (tests
use a synthetic one). Optuna is imported only when a study runs.

>>> space = parse_params("align", "k_alpha,k_beta=2:20", {})
>>> [(p.name, p.low, p.high, p.log) for p in space.params]
[('k_alpha', 1.0, 100.0, True), ('k_beta', 2.0, 20.0, True)]
>>> hop_weights([2.0, 4.0])
(8.0, 4.0, 1.0)
"""

from __future__ import annotations

import json
import math
import os
import time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flocknav import options
from flocknav.metrics import standard_error
from flocknav.params import WEIGHT_NAMES, check_int, parse_integer, parse_real
from flocknav.setups import KEYS, build, check_keys, has_hop_weights

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

KINDS = options.COMMANDS
SAMPLERS = ("tpe", "cmaes", "random")
DIRECTIONS = ("minimize", "maximize")
STUDY_NAME = "flocknav-tune"
# A candidate whose parameters are invalid together (r_rep >= r_att ...) is
# recorded as failed and another is drawn; a run gives up after this many
# failures in a row.
MAX_FAILURES = 20

# Bounds of the keys that have sensible ones: (low, high, log scale).
DEFAULT_BOUNDS: dict[str, tuple[float, float, bool]] = {
    "k_alpha": (1.0, 100.0, True),
    "k_beta": (1.0, 50.0, True),
    "k_gamma": (0.1, 10.0, True),
    "radius": (0.3, 3.0, False),
    "speed": (0.005, 0.3, True),
    "noise": (0.0, 2.0, False),
    "density": (0.5, 10.0, True),
    "c_align": (0.1, 10.0, True),
    "r_align": (0.3, 3.0, False),
    "c_rep": (0.005, 0.5, True),
    "r_rep": (0.1, 1.0, False),
    "c_att": (1e-4, 0.01, True),
    "r_att": (0.5, 3.0, False),
    "v_max": (0.02, 0.5, True),
    "detection": (0.2, 3.0, False),
    "informed": (1.0, 10.0, False),
}
HOP_WEIGHTS = "hop_weights"
HOP_BOUNDS = (1.05, 20.0)  # q_h = k_h / k_{h+1}, log-uniform
HOP_RATIO = "hop_ratio_{}"  # the study's name of ratio q_h


# --- what is tuned --------------------------------------------------------------


@dataclass(frozen=True)
class Param:
    """One tuned key: its bounds and scale (an integer key takes integer values)."""

    name: str
    low: float
    high: float
    log: bool = False
    integer: bool = False

    def __post_init__(self) -> None:
        for bound in ("low", "high"):
            value = getattr(self, bound)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{self.name}: got {bound} {value!r}, must be a number")
            if not math.isfinite(value):
                raise ValueError(f"{self.name}: got {bound} {value!r}, must be a finite number")
            if self.integer and value != int(value):
                raise ValueError(f"{self.name}: got {bound} {value!r}, must be an integer")
            object.__setattr__(self, bound, float(value))
        if not self.low < self.high:
            raise ValueError(
                f"{self.name}: got bounds {self.low:g}:{self.high:g}, must be lo:hi with lo < hi"
            )
        if self.log and self.low <= 0.0:
            raise ValueError(
                f"{self.name}: got bounds {self.low:g}:{self.high:g} on a log scale, "
                "must be > 0 (or add :linear)"
            )

    def distribution(self) -> Any:
        import optuna

        if self.integer:
            return optuna.distributions.IntDistribution(int(self.low), int(self.high), log=self.log)
        return optuna.distributions.FloatDistribution(self.low, self.high, log=self.log)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "low": self.low, "high": self.high, "log": self.log,
                "integer": self.integer}  # fmt: skip


@dataclass(frozen=True)
class HopRatios:
    """``hop_weights`` tuned as ``hops`` ratios q_h = k_h / k_{h+1}, log-uniform in
    [low, high] with low > 1, and k_H = 1: every candidate is strictly decreasing."""

    hops: int
    low: float = HOP_BOUNDS[0]
    high: float = HOP_BOUNDS[1]

    def __post_init__(self) -> None:
        check_int("hops", self.hops, minimum=1)
        Param(HOP_WEIGHTS, self.low, self.high, log=True)  # finite, lo < hi
        if not self.low > 1.0:
            raise ValueError(
                f"{HOP_WEIGHTS}: got ratio bounds {self.low:g}:{self.high:g}, must have lo > 1 "
                "(each weight above the next)"
            )
        object.__setattr__(self, "low", float(self.low))
        object.__setattr__(self, "high", float(self.high))

    @property
    def names(self) -> list[str]:
        return [HOP_RATIO.format(h) for h in range(self.hops)]

    def to_dict(self) -> dict[str, Any]:
        return {"name": HOP_WEIGHTS, "hops": self.hops, "low": self.low, "high": self.high}


def hop_weights(ratios: Sequence[float]) -> tuple[float, ...]:
    """The weights k_0 > ... > k_H = 1 of the ratios q_h = k_h / k_{h+1} (k_0 first).

    >>> hop_weights([1.5, 2.0, 4.0])
    (12.0, 8.0, 4.0, 1.0)
    """
    weights = [1.0]
    for q in reversed(ratios):
        weights.append(weights[-1] * float(q))
    return tuple(reversed(weights))


def format_weights(weights: Sequence[float]) -> str:
    """Weights as the set-up's ``hop_weights`` string: repr floats, comma-separated."""
    return ",".join(repr(float(w)) for w in weights)


@dataclass(frozen=True)
class Space:
    """The tuned keys (in the order given) and, optionally, the hop weights."""

    params: tuple[Param, ...] = ()
    hop: HopRatios | None = None

    def __post_init__(self) -> None:
        if not self.params and self.hop is None:
            raise ValueError("params: got none, must name at least one key to tune")
        names = [p.name for p in self.params]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ValueError(f"params: got {twice[0]!r} twice, must name each key once")
        object.__setattr__(self, "params", tuple(self.params))

    @property
    def names(self) -> list[str]:
        """The set-up keys tuned."""
        return [p.name for p in self.params] + ([HOP_WEIGHTS] if self.hop else [])

    def distributions(self) -> dict[str, Any]:
        """Optuna's distributions, by the study's parameter names."""
        import optuna

        out = {p.name: p.distribution() for p in self.params}
        if self.hop is not None:
            for name in self.hop.names:
                out[name] = optuna.distributions.FloatDistribution(
                    self.hop.low, self.hop.high, log=True
                )
        return out

    def values(self, raw: Mapping[str, Any]) -> dict[str, Any]:
        """A study's parameter values as set-up keys (the ratios as ``hop_weights``)."""
        out: dict[str, Any] = {}
        for p in self.params:
            out[p.name] = int(raw[p.name]) if p.integer else float(raw[p.name])
        if self.hop is not None:
            ratios = [float(raw[name]) for name in self.hop.names]
            out[HOP_WEIGHTS] = format_weights(hop_weights(ratios))
        return out

    def middle(self, at: float = 0.5) -> dict[str, Any]:
        """The candidate at fraction ``at`` of every range (on its scale): 0.5 the middle."""
        raw: dict[str, Any] = {}

        def point(low: float, high: float, log: bool) -> float:
            if log:
                return math.exp(math.log(low) + at * (math.log(high) - math.log(low)))
            return low + at * (high - low)

        for p in self.params:
            mid = point(p.low, p.high, p.log)
            raw[p.name] = min(max(round(mid), int(p.low)), int(p.high)) if p.integer else mid
        if self.hop is not None:
            raw |= {n: point(self.hop.low, self.hop.high, True) for n in self.hop.names}
        return self.values(raw)

    def to_dict(self) -> list[dict[str, Any]]:
        return [p.to_dict() for p in self.params] + ([self.hop.to_dict()] if self.hop else [])


def _number(name: str, text: str) -> float:
    try:
        value = parse_real(name, text)
    except ValueError:
        raise ValueError(f"{name}: got bound {text!r}, must be a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{name}: got bound {text!r}, must be a finite number")
    return value


def parse_params(
    kind: str, params: str | Sequence[str | Param | HopRatios], fixed: Mapping[str, Any]
) -> Space:
    """The space of ``--params``: names, each optionally ``name=lo:hi`` (``:log`` or
    ``:linear`` after the bounds sets the scale), comma-separated or as a list.

    A bare name takes :data:`DEFAULT_BOUNDS`; an integer key is tuned as an
    integer. ``hop_weights`` (with ``hops`` among ``fixed``) is tuned as
    ratios (:class:`HopRatios`, bounds ``1.05:20`` unless given). Anything
    else, or a key that ``fixed`` also sets, is refused in one line.
    """
    if kind not in KINDS:
        raise ValueError(f"kind: got {kind!r}, must be one of {', '.join(KINDS)}")
    items: list[str | Param | HopRatios] = (
        [s.strip() for s in params.split(",")] if isinstance(params, str) else list(params)
    )
    if not items or any(isinstance(s, str) and not s for s in items):
        raise ValueError(f"params: got {params!r}, must be names (name or name=lo:hi), "
                         "comma-separated")  # fmt: skip
    types = KEYS[kind]
    numeric = [k for k, t in types.items() if t in (int, float)]
    found: list[Param] = []
    hop: HopRatios | None = None
    for item in items:
        if isinstance(item, Param | HopRatios):
            name = item.name if isinstance(item, Param) else HOP_WEIGHTS
            spec: list[str] | None = None
        else:
            name, eq, rest = item.partition("=")
            name = name.strip()
            spec = rest.split(":") if eq else None
            if spec is not None and (len(spec) not in (2, 3) or not all(spec)):
                raise ValueError(f"{name}: got bounds {rest!r}, must be lo:hi (or lo:hi:log)")
        if name in fixed:
            raise ValueError(
                f"{name}: is both tuned (--params) and fixed (--set/--config); give it in one place"
            )
        if name == HOP_WEIGHTS:
            hops = fixed.get("hops")
            if HOP_WEIGHTS not in types or isinstance(hops, bool) or not isinstance(hops, int) \
                    or hops < 1:  # fmt: skip
                raise ValueError(
                    f"{HOP_WEIGHTS}: can be tuned only with the hop-count hierarchy on "
                    f"(--set hops=H, an integer >= 1); got hops = {hops!r}"
                )
            if isinstance(item, HopRatios):
                if item.hops != hops:
                    raise ValueError(f"{HOP_WEIGHTS}: got {item.hops} ratios, hops is {hops}")
                hop = item
            elif spec is None:
                hop = HopRatios(hops)
            else:
                if len(spec) == 3 and spec[2] != "log":
                    raise ValueError(f"{HOP_WEIGHTS}: got scale {spec[2]!r}, must be log")
                hop = HopRatios(hops, _number(HOP_WEIGHTS, spec[0]), _number(HOP_WEIGHTS, spec[1]))
            continue
        if name not in types:
            raise ValueError(
                f"{name}: unknown key for {kind}; tunable keys: {', '.join(numeric)}"
                + (f", {HOP_WEIGHTS}" if HOP_WEIGHTS in types else "")
            )
        if types[name] not in (int, float):
            raise ValueError(
                f"{name}: is a {types[name].__name__} key, not numeric; tunable keys: "
                f"{', '.join(numeric)}"
            )
        if isinstance(item, Param):
            if item.integer != (types[name] is int):
                raise ValueError(f"{name}: is a {types[name].__name__} key, got integer = "
                                 f"{item.integer}")  # fmt: skip
            found.append(item)
            continue
        integer = types[name] is int
        if spec is None:
            if name not in DEFAULT_BOUNDS:
                raise ValueError(f"{name}: has no default bounds; give them as {name}=lo:hi")
            low, high, log = DEFAULT_BOUNDS[name]
        else:
            low, high = _number(name, spec[0]), _number(name, spec[1])
            log = DEFAULT_BOUNDS.get(name, (0, 0, False))[2]
            if len(spec) == 3:
                if spec[2] not in ("log", "linear"):
                    raise ValueError(f"{name}: got scale {spec[2]!r}, must be log or linear")
                log = spec[2] == "log"
        found.append(Param(name, low, high, log=log, integer=integer))
    space = Space(tuple(found), hop)
    _check_weight_sets(space, fixed)
    return space


def _check_weight_sets(space: Space, fixed: Mapping[str, Any]) -> None:
    """Refuse hop weights and layer weights together, tuned or fixed: one set of weights."""
    layer = [n for n in space.names if n in WEIGHT_NAMES]
    either = f"tune either {HOP_WEIGHTS} or {', '.join(WEIGHT_NAMES)}"
    if space.hop is not None and layer:
        raise ValueError(f"params: got {HOP_WEIGHTS} and {layer[0]}, must {either} (one set of "
                         "weights)")  # fmt: skip
    if space.hop is not None:
        given = [n for n in WEIGHT_NAMES if n in fixed]
        if given:
            raise ValueError(
                f"{given[0]}: got {fixed[given[0]]!r} (--set/--config) while {HOP_WEIGHTS} is "
                f"tuned, must not be given: the hop weights are the weights"
            )
    hop = fixed.get(HOP_WEIGHTS)
    if layer and has_hop_weights(hop):
        raise ValueError(
            f"{HOP_WEIGHTS}: got {hop!r} (--set/--config) while {layer[0]} is tuned, must not be "
            f"given: {either}"
        )


def parse_set(kind: str, items: Sequence[str]) -> dict[str, Any]:
    """``--set key=value`` options as set-up values of the key's type."""
    if kind not in KINDS:
        raise ValueError(f"kind: got {kind!r}, must be one of {', '.join(KINDS)}")
    out: dict[str, Any] = {}
    for item in items:
        key, eq, text = item.partition("=")
        key, text = key.strip(), text.strip()
        if not eq or not key:
            raise ValueError(f"set: got {item!r}, must be key=value")
        check_keys(kind, {key: None}, "set")
        want = KEYS[kind][key]
        if want is bool:
            flags = {"true": True, "on": True, "1": True, "false": False, "off": False,
                     "0": False}  # fmt: skip
            if text.lower() not in flags:
                raise ValueError(f"{key}: got {text!r}, must be true or false")
            value: Any = flags[text.lower()]
        elif want is int:
            value = parse_integer(key, text)  # (their own one-line refusals)
        elif want is float:
            value = parse_real(key, text)
        else:
            value = text
        if key in out and out[key] != value:
            raise ValueError(f"set: {key} given twice ({out[key]!r} and {value!r}), give it once")
        out[key] = value
    return out


# --- objectives -----------------------------------------------------------------


@dataclass(frozen=True)
class Objective:
    """A statistic of one per-trial column, and whether to minimise or maximise it.

    ``censored``: a trial that did not converge counts as its ``max_steps``.
    ``min_agents``: the fewest drones for which the column is defined (a
    closest pair needs two).
    """

    name: str
    column: str
    direction: str
    statistic: str = "mean"
    censored: bool = False
    help: str = ""
    min_agents: int = 1

    def per_trial(self, frame: pd.DataFrame) -> np.ndarray:
        """The per-trial values (float, in trial order) of a sweep table."""
        import pandas as pd

        column = frame[self.column]
        if self.censored:
            column = column.astype("Float64").fillna(frame["max_steps"].astype("Float64"))
        elif pd.api.types.is_bool_dtype(column):
            column = column.astype(float)
        return np.asarray(column.astype(float).to_numpy(), dtype=float)

    def score(self, values: np.ndarray) -> float:
        if self.statistic == "median":
            return float(np.median(values))
        if self.statistic == "p75":
            return float(np.percentile(values, 75))
        return float(np.mean(values))


def _objectives() -> dict[str, dict[str, Objective]]:
    k = "k_con as max_steps where censored"
    align = [
        Objective("mean_k_con", "k_con", "minimize", "mean", True, f"mean {k}"),
        Objective("median_k_con", "k_con", "minimize", "median", True, f"median {k}"),
        Objective("p75_k_con", "k_con", "minimize", "p75", True, f"75th percentile {k}"),
        Objective("converged", "converged", "maximize", help="fraction of trials converged"),
        Objective("steps", "steps", "minimize", help="mean last step simulated"),
        Objective("consistency", "consistency", "maximize", help="mean final Deg"),
        Objective("reference_consistency", "reference_consistency", "maximize",
                  help="mean final Deg against the reference"),
        Objective("polarisation", "polarisation", "maximize", help="mean final phi"),
    ]  # fmt: skip
    flights = [
        Objective("followers", "followers", "maximize",
                  help="mean followers in the informed drone's group at the end"),
        Objective("min_distance", "min_distance", "maximize",
                  help="mean closest distance between two drones", min_agents=2),
        Objective("drone_collisions", "drone_collisions", "minimize",
                  help="mean pair-steps closer than safety"),
        Objective("obstacle_collisions", "obstacle_collisions", "minimize",
                  help="mean moves that ended in an obstacle"),
        Objective("steps", "steps", "minimize", help="mean last step simulated"),
    ]  # fmt: skip
    avoid = [
        Objective("dis", "dis_0", "maximize",
                  help="mean Dis (eq. 24), the distance kept from the wall"),
        Objective("closest_approach", "closest_approach_0", "maximize",
                  help="mean closest approach to the wall"),
        *flights,
    ]  # fmt: skip
    return {
        "align": {o.name: o for o in align},
        "navigate": {o.name: o for o in flights},
        "avoid": {o.name: o for o in avoid},
    }


OBJECTIVES: dict[str, dict[str, Objective]] = _objectives()
DEFAULT_OBJECTIVE = {"align": "mean_k_con", "navigate": "followers", "avoid": "dis"}


def objective_for(kind: str, name: str | None = None, direction: str | None = None) -> Objective:
    """The objective ``name`` of ``kind`` (its default when None), ``direction`` overriding."""
    if kind not in KINDS:
        raise ValueError(f"kind: got {kind!r}, must be one of {', '.join(KINDS)}")
    name = DEFAULT_OBJECTIVE[kind] if name is None else name
    if name not in OBJECTIVES[kind]:
        raise ValueError(
            f"objective: got {name!r}, must be one of {', '.join(OBJECTIVES[kind])} for {kind}"
        )
    chosen = OBJECTIVES[kind][name]
    if direction is None:
        return chosen
    direction = {"min": "minimize", "max": "maximize"}.get(direction, direction)
    if direction not in DIRECTIONS:
        raise ValueError(f"direction: got {direction!r}, must be minimize or maximize")
    from dataclasses import replace

    return replace(chosen, direction=direction)


def check_objective(kind: str, fixed: Mapping[str, Any], space: Space, goal: Objective) -> None:
    """Refuse, before any work, an objective that no candidate could measure:
    ``min_distance`` (a closest pair) of a single drone."""
    if goal.min_agents <= 1:
        return
    need = f"needs agents >= {goal.min_agents}"
    tuned = next((p for p in space.params if p.name == "agents"), None)
    if tuned is not None:
        if tuned.low < goal.min_agents:
            raise ValueError(
                f"objective: got {goal.name!r}, which {need}, but the bounds of agents start at "
                f"{tuned.low:g}; start them at {goal.min_agents} or choose another objective"
            )
        return
    agents = fixed.get("agents", options.default(kind, "agents"))
    if agents < goal.min_agents:
        raise ValueError(
            f"objective: got {goal.name!r} with agents = {agents}, but it {need} (one drone has "
            "no closest pair); give more agents or choose another objective"
        )


# --- evaluations ----------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Evaluation:
    """An objective value, its standard error std/sqrt(n) and the per-trial values."""

    objective: float
    stderr: float
    values: tuple[float, ...] = ()

    @classmethod
    def of(cls, values: np.ndarray, objective: Objective) -> Evaluation:
        values = np.asarray(values, dtype=float)
        with np.errstate(invalid="ignore", over="ignore"):  # inf is refused as not finite
            return cls(objective.score(values), standard_error(values), tuple(values.tolist()))


@dataclass(frozen=True, eq=False)
class Evaluator:
    """Evaluates candidates of one set-up: each is a one-point sweep of ``trials`` trials
    (:func:`flocknav.sweeps.sweep`), run on ``executor`` or in this process."""

    kind: str
    fixed: Mapping[str, Any]
    objective: Objective
    trials: int = 50
    seed: int = 0
    executor: Any = None
    chunk: int = 0  # trials per chunk; 0: all of them

    def __call__(self, candidate: Mapping[str, Any]) -> Evaluation:
        from flocknav.sweeps import SweepSpec, sweep

        chunk = self.chunk or self.trials
        spec = SweepSpec(self.kind, {**self.fixed, **candidate}, trials=self.trials,
                         seed=self.seed, chunk=min(chunk, self.trials))  # fmt: skip
        frame = sweep(spec, executor=self.executor, workers=1)
        failed = frame[frame["status"] != "ok"]
        if len(failed):
            raise ValueError(f"trial {failed['trial'].iloc[0]}: {failed['error'].iloc[0]}")
        return Evaluation.of(self.objective.per_trial(frame), self.objective)


# --- the study ------------------------------------------------------------------


def storage_url(storage: str | Path | None) -> str | None:
    """An Optuna storage URL: a path becomes ``sqlite:///`` its absolute path."""
    if storage is None:
        return None
    text = str(storage)
    if "://" in text:
        return text
    return f"sqlite:///{Path(text).resolve()}"


@contextmanager
def optuna_quiet() -> Iterator[None]:
    """Silence, around a call into Optuna only, the warnings it gives about itself.

    A short study makes its importances "equal" (``Target and region
    quantiles select the same set of trials``), its samplers note
    experimental and future features and their numerics warn: none of it is
    about the user's set-up, so none of it reaches the terminal. Warnings
    from anywhere else are untouched.
    """
    import optuna

    with warnings.catch_warnings():
        for category in (optuna.exceptions.ExperimentalWarning, FutureWarning, UserWarning,
                         RuntimeWarning):  # fmt: skip
            warnings.simplefilter("ignore", category)
        yield


def make_sampler(name: str, seed: int) -> Any:
    with optuna_quiet():
        return _sampler(name, seed)


def _sampler(name: str, seed: int) -> Any:
    import optuna

    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed)
    if name == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    raise ValueError(f"sampler: got {name!r}, must be one of {', '.join(SAMPLERS)}")


def _sampler_seed(seed: int, k: int) -> int:
    """The sampler seed of the k-th draw: a pure function of (seed, k)."""
    from flocknav.simulate import trial_seed

    return int(trial_seed(seed, k).generate_state(1)[0])


def _plain_json(value: Any) -> Any:
    return json.loads(json.dumps(value, sort_keys=True))


def open_study(storage: str | Path | None, spec: Mapping[str, Any], direction: str) -> Any:
    """The study ``STUDY_NAME`` in ``storage`` (new, or the one there if it is for ``spec``).

    A storage holding a study of another spec, or trials without a spec, is
    refused in one line naming the first option that differs.
    """
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    url = storage_url(storage)
    want = _plain_json(dict(spec))
    try:
        with optuna_quiet():
            study = optuna.create_study(
                storage=url,
                study_name=STUDY_NAME,
                direction=optuna.study.StudyDirection[direction.upper()],
                load_if_exists=True,
            )
    except Exception as exc:  # not an SQLite file, a locked or unreadable one ...
        text = " ".join(str(exc).split(" [SQL")[0].split())[:200]
        what = f"{type(exc).__name__}: {text}"
        raise ValueError(
            f"study: cannot open {str(storage)!r} as an Optuna study ({what})"
        ) from None
    found = study.user_attrs.get("spec")
    if found is None:
        if study.trials:
            raise ValueError(
                f"study: {str(storage)!r} holds a study that flocknav tune did not make; "
                "use a new file"
            )
        study.set_user_attr("spec", want)
        return study
    if found != want:
        if found.get("kind") != want.get("kind"):
            raise ValueError(
                f"study: got {str(storage)!r}, a study made for flocknav tune "
                f"{found.get('kind')}, not {want.get('kind')}; use a new --study file (or "
                f"tune {found.get('kind')})"
            )
        # What a reader changes first: the objective decides the direction, and so on.
        first = ("objective", "params", "fixed", "direction", "trials", "seed", "sampler")
        keys = [*first, *sorted((set(found) | set(want)) - set(first))]
        key = next(k for k in keys if found.get(k) != want.get(k))
        raise ValueError(
            f"study: {str(storage)!r} holds a tuning with {key} = "
            f"{json.dumps(found.get(key))}, not {json.dumps(want.get(key))}; use a new --study "
            "file (or the options it was made with)"
        )
    return study


def completed(study: Any) -> list[Any]:
    """The study's complete evaluations, in order."""
    import optuna

    return list(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))


def optimise(
    space: Space,
    evaluate: Callable[[dict[str, Any]], Evaluation],
    *,
    budget: int,
    seed: int = 0,
    storage: str | Path | None = None,
    sampler: str = "tpe",
    direction: str = "minimize",
    spec: Mapping[str, Any] | None = None,
    study: Any = None,
    progress: Callable[[int, int, float | None], None] | None = None,
) -> Any:
    """Run the study until it holds ``budget`` complete evaluations; returns the Optuna study.

    ``evaluate(values)`` gets the candidate as set-up values
    (:meth:`Space.values`) and returns its :class:`Evaluation`; one that
    raises ``ValueError`` (an invalid combination) is recorded as failed with
    its error, and another candidate is drawn. Each complete evaluation
    keeps ``stderr``, ``values`` (per trial) and ``setup`` as user attrs.
    The sampler of the k-th draw is seeded from (seed, k), k counting the
    evaluations that finished (not those interrupted), so a resumed study
    draws what an uninterrupted one would. Ctrl-C marks the running
    evaluation failed (``interrupted``) and re-raises; the others are kept.
    ``progress(done, budget, best)`` follows the complete evaluations.
    """
    import optuna

    check_int("budget", budget, minimum=1)
    check_int("seed", seed, minimum=0)
    make_sampler(sampler, 0)  # the name is known
    if direction not in DIRECTIONS:
        raise ValueError(f"direction: got {direction!r}, must be minimize or maximize")
    if study is None:
        full = {"params": space.to_dict(), "seed": seed, "sampler": sampler,
                "direction": direction, **(spec or {})}  # fmt: skip
        study = open_study(storage, full, direction)
    distributions = space.distributions()
    fail = optuna.trial.TrialState.FAIL
    failures = 0
    # An evaluation still "running" in the file was cut off by a killed process (one
    # tuning a study at a time): it counts as interrupted, and its candidate is redrawn.
    for stale in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study._storage.set_trial_user_attr(stale._trial_id, "interrupted", True)
        _tell(study, stale.number, state=fail)

    while True:
        trials = study.get_trials(deepcopy=False)
        done = sum(t.state == optuna.trial.TrialState.COMPLETE for t in trials)
        if progress:
            progress(min(done, budget), budget, float(study.best_value) if done else None)
        if done >= budget:
            return study
        if failures >= MAX_FAILURES:
            raise ValueError(
                f"params: {failures} candidates in a row were invalid (the last: "
                f"{trials[-1].user_attrs.get('error')}); narrow the bounds"
            )
        draws = sum(not t.user_attrs.get("interrupted", False) for t in trials)
        study.sampler = make_sampler(sampler, _sampler_seed(seed, draws))
        with optuna_quiet():
            trial = study.ask(distributions)
        values = space.values(trial.params)
        try:
            result = evaluate(values)
        except KeyboardInterrupt:
            trial.set_user_attr("interrupted", True)
            _tell(study, trial, state=fail)
            raise
        except ValueError as exc:
            trial.set_user_attr("error", str(exc))
            trial.set_user_attr("setup", values)
            _tell(study, trial, state=fail)
            failures += 1
            continue
        if not math.isfinite(result.objective):
            trial.set_user_attr("error", f"objective: got {result.objective}, not finite")
            trial.set_user_attr("setup", values)
            _tell(study, trial, state=fail)
            failures += 1
            continue
        failures = 0
        trial.set_user_attr("stderr", result.stderr)
        trial.set_user_attr("values", list(result.values))
        trial.set_user_attr("setup", values)
        _tell(study, trial, result.objective)


def _tell(study: Any, trial: Any, value: float | None = None, **state: Any) -> None:
    """``study.tell``, whose sampler hook may warn about itself (:func:`optuna_quiet`)."""
    with optuna_quiet():
        study.tell(trial, value, **state)


# --- the result -----------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TuneResult:
    """What a tuning found, and how it compares with the set-up's defaults.

    Attributes:
        kind, objective_name, direction: what was tuned for.
        best: the best candidate's tuned values (set-up keys, as ``--set`` takes them).
        objective, stderr: its objective and std/sqrt(n) of its per-trial values.
        evaluations: complete evaluations in the study.
        default: the tuned keys' default values (those of ``fixed`` and the set-up).
        default_objective, default_stderr: the defaults evaluated on the same trials.
        difference, difference_stderr: best - default and its paired standard error
            (std of the per-trial differences / sqrt(n)).
        default_error: why there is no default (NaN above), where the fixed
            options alone are no set-up (``hops = 3`` has no default weights).
        trials, seed: the common trials 0 .. trials-1 of the root seed.
        seconds: wall time of this run (resumed evaluations not included).
        study: the Optuna study.
    """

    kind: str
    objective_name: str
    direction: str
    best: dict[str, Any]
    objective: float
    stderr: float
    evaluations: int
    default: dict[str, Any]
    default_objective: float
    default_stderr: float
    difference: float
    difference_stderr: float
    trials: int
    seed: int
    seconds: float
    space: Space
    study: Any = field(repr=False)
    default_error: str = ""

    def table(self) -> pd.DataFrame:
        """One row per evaluation: number, the tuned values, objective, stderr, state,
        duration (seconds) and the error of a failed one."""
        return evaluations_table(self.study, self.space)

    def summary(self) -> dict[str, Any]:
        """The ``--json`` summary (non-finite numbers as None)."""
        out = {
            "kind": self.kind,
            "objective_name": self.objective_name,
            "direction": self.direction,
            "best": self.best,
            "objective": self.objective,
            "stderr": self.stderr,
            "evaluations": self.evaluations,
            "default": {
                "params": self.default,
                "objective": self.default_objective,
                "stderr": self.default_stderr,
                **({"error": self.default_error} if self.default_error else {}),
            },
            "difference": self.difference,
            "difference_stderr": self.difference_stderr,
            "trials": self.trials,
            "seed": self.seed,
            "seconds": self.seconds,
        }
        finite: dict[str, Any] = _finite(out)
        return finite


def _finite(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


@dataclass(frozen=True)
class Record:
    """One evaluation as a row of :meth:`TuneResult.table`; its fields are the table's
    columns and their types (the tuned keys' values go after ``number``).

    Attributes:
        number: the evaluation's number in the study (0, 1, ...).
        objective, stderr: its objective and std/sqrt(n) (NaN unless complete).
        state: ``complete``, ``fail`` (an invalid candidate, or ``interrupted``) ...
        duration: seconds it ran.
        error: why it failed (empty when it did not).
    """

    number: int
    objective: float
    stderr: float
    state: str
    duration: float
    error: str

    @classmethod
    def of(cls, trial: Any) -> Record:
        stderr = trial.user_attrs.get("stderr")
        interrupted = "interrupted" if trial.user_attrs.get("interrupted") else ""
        return cls(
            number=trial.number,
            objective=math.nan if trial.value is None else float(trial.value),
            stderr=math.nan if stderr is None else float(stderr),
            state=trial.state.name.lower(),
            duration=math.nan if trial.duration is None else trial.duration.total_seconds(),
            error=trial.user_attrs.get("error", interrupted),
        )


_DTYPES = {"int": "int64", "float": "float64", "str": "object"}


def evaluations_table(study: Any, space: Space) -> pd.DataFrame:
    """Every evaluation of a study, in order (see :meth:`TuneResult.table`): the fields of
    :class:`Record`, with the tuned values (and the hop ratios) after ``number``."""
    import pandas as pd

    first, *rest = [f.name for f in fields(Record)]
    ratios = space.hop.names if space.hop else []
    rows = []
    for t in study.get_trials(deepcopy=False):
        record = Record.of(t)
        setup = t.user_attrs.get("setup") or {}
        row: dict[str, Any] = {first: getattr(record, first)}
        for p in space.params:
            row[p.name] = setup.get(p.name, t.params.get(p.name))
        if space.hop is not None:
            row[HOP_WEIGHTS] = setup.get(HOP_WEIGHTS)
            row |= {name: t.params.get(name) for name in ratios}
        rows.append(row | {name: getattr(record, name) for name in rest})
    table = pd.DataFrame(rows, columns=[first, *space.names, *ratios, *rest])
    tuned = {p.name: "Int64" if p.integer else "float64" for p in space.params}
    tuned |= {name: "float64" for name in ratios}
    types = {f.name: _DTYPES[str(f.type)] for f in fields(Record)}
    return table.astype({**types, **tuned})


def default_values(kind: str, fixed: Mapping[str, Any], space: Space) -> dict[str, Any]:
    """The values the tuned keys take when not tuned: those of ``fixed`` and the set-up.

    Raises ``ValueError`` where ``fixed`` alone is no set-up (``hops = 3``
    has no default ``hop_weights``): then there is no default to compare with.
    """
    objects = build(kind, dict(fixed))
    out: dict[str, Any] = {}
    for name in space.names:
        value = fixed.get(name)
        if value is None:
            for obj in objects:
                if hasattr(obj, name):
                    value = getattr(obj, name)
                    break
            else:
                value = options.default(kind, name)
        if name == "r_align" and value is None:
            value = objects[0].radius  # the alignment radius is r
        if name == HOP_WEIGHTS:
            if not value:  # none given: the weights are k_alpha, k_beta, k_gamma
                value = getattr(objects[0], "weights", ())
            if isinstance(value, Sequence) and not isinstance(value, str):
                value = format_weights(value)
        out[name] = value
    return out


def tune(
    kind: str,
    fixed: Mapping[str, Any] | None,
    params: str | Sequence[str | Param | HopRatios] | Space,
    objective: str | None = None,
    *,
    trials: int = 50,
    budget: int = 30,
    seed: int = 0,
    workers: int | None = 1,
    storage: str | Path | None = None,
    sampler: str = "tpe",
    direction: str | None = None,
    executor: Any = None,
    progress: Callable[[int, int, float | None], None] | None = None,
) -> TuneResult:
    """Tune ``params`` of set-up ``kind`` for ``objective`` over ``budget`` evaluations.

    ``fixed`` holds the set-up keys that are not tuned; ``params`` is a
    ``--params`` text, a list of names/:class:`Param`, or a :class:`Space`.
    Each evaluation runs trials 0 .. trials-1 of ``seed`` (common random
    numbers), on ``executor`` (any ``concurrent.futures`` executor, e.g. a
    Dask client's), else on one process pool of ``workers`` processes kept
    for the whole study (None: all cores; 1: this process). The defaults are
    evaluated once on the same trials (kept in the study, so a resume does not
    rerun them). With ``storage`` (an SQLite file or URL) the study resumes.
    This is ``prepare(...).run(...)``: :func:`prepare` checks everything first.

    >>> r = tune("align", {"agents": 20, "box": 2.2, "max_steps": 300}, "k_beta=1:9",
    ...          trials=2, budget=2)
    >>> r.evaluations, sorted(r.best), bool(r.objective <= r.table()["objective"].max())
    (2, ['k_beta'], True)
    """
    plan = prepare(
        kind, fixed, params, objective, trials=trials, budget=budget, seed=seed,
        workers=workers, storage=storage, sampler=sampler, direction=direction,
    )  # fmt: skip
    return plan.run(executor=executor, progress=progress)


def prepare(
    kind: str,
    fixed: Mapping[str, Any] | None,
    params: str | Sequence[str | Param | HopRatios] | Space,
    objective: str | None,
    *,
    trials: int,
    budget: int,
    seed: int,
    workers: int | None,
    storage: str | Path | None,
    sampler: str,
    direction: str | None,
) -> Tuning:
    """A :class:`Tuning`, checked in full before any work (the arguments as :func:`tune`'s).

    Everything is checked once, here: the set-up and its fixed keys, the
    space, the objective (and that the set-up can measure it), the batch, the
    sampler, and the study file, which is opened (a file made for another
    tuning is refused). Raises ``ValueError`` with one line.
    """
    if kind not in KINDS:
        raise ValueError(f"kind: got {kind!r}, must be one of {', '.join(KINDS)}")
    fixed = dict(fixed or {})
    check_keys(kind, fixed, "fixed")
    space = params if isinstance(params, Space) else parse_params(kind, params, fixed)
    goal = objective_for(kind, objective, direction)
    check_int("trials", trials, minimum=1)
    check_int("budget", budget, minimum=1)
    check_int("seed", seed, minimum=0)
    make_sampler(sampler, 0)
    if workers is not None:
        check_int("workers", workers, minimum=1)
    check_setup(kind, fixed, space)
    check_objective(kind, fixed, space, goal)
    try:
        defaults: dict[str, Any] | None = default_values(kind, fixed, space)
        no_default = ""
    except ValueError as exc:  # the fixed options alone are no set-up: nothing to compare with
        defaults, no_default = None, str(exc)
    study = open_study(
        storage, study_spec(kind, fixed, space, goal, trials, seed, sampler), goal.direction
    )
    return Tuning(kind, fixed, space, goal, trials, budget, seed, workers, sampler, study,
                  defaults, no_default)  # fmt: skip


@dataclass(frozen=True, eq=False)
class Tuning:
    """A checked tuning with its study open (made by :func:`prepare`); :meth:`run` runs it.

    Attributes:
        kind, fixed, space: the set-up, its fixed keys and what is tuned.
        goal: the objective, with its direction.
        trials, budget, seed, workers, sampler: as :func:`tune` takes them.
        study: the Optuna study (in memory, or in the storage given).
        defaults: the tuned keys' default values, None where ``fixed`` alone
            is no set-up (``no_default`` says why).
    """

    kind: str
    fixed: dict[str, Any]
    space: Space
    goal: Objective
    trials: int
    budget: int
    seed: int
    workers: int | None
    sampler: str
    study: Any = field(repr=False)
    defaults: dict[str, Any] | None = None
    no_default: str = ""

    def run(
        self,
        executor: Any = None,
        progress: Callable[[int, int, float | None], None] | None = None,
    ) -> TuneResult:
        """Evaluate the defaults (once a study) and optimise until the budget is complete."""
        from concurrent.futures import ProcessPoolExecutor

        from flocknav.sweeps import _kill, _worker_init, plan_workers

        begin = time.perf_counter()
        study, trials = self.study, self.trials
        pool = None
        if executor is None:
            count = plan_workers(self.workers, trials)[0]
            if count > 1:
                pool = ProcessPoolExecutor(count, initializer=_worker_init,
                                           initargs=(os.getpid(),))  # fmt: skip
        else:
            count = self.workers or os.cpu_count() or 1
        evaluate = Evaluator(self.kind, self.fixed, self.goal, trials, self.seed, executor or pool,
                             chunk=-(-trials // (2 * count)) if count > 1 else trials)  # fmt: skip
        try:
            baseline = study.user_attrs.get("default")
            if baseline is None and self.defaults is None:
                baseline = {"error": self.no_default}
                study.set_user_attr("default", baseline)
            elif baseline is None:
                got = evaluate({})
                baseline = {"objective": got.objective, "stderr": got.stderr,
                            "values": list(got.values)}  # fmt: skip
                study.set_user_attr("default", baseline)
            optimise(self.space, evaluate, budget=self.budget, seed=self.seed,
                     sampler=self.sampler, direction=self.goal.direction, study=study,
                     progress=progress)  # fmt: skip
        except BaseException:
            if pool is not None:
                _kill(pool)
            raise
        if pool is not None:
            pool.shutdown()
        best = study.best_trial
        ours = np.array(best.user_attrs["values"], dtype=float)
        theirs = np.array(baseline.get("values", [math.nan] * len(ours)), dtype=float)
        nan = math.nan
        difference_stderr = standard_error(ours - theirs)
        return TuneResult(
            kind=self.kind,
            objective_name=self.goal.name,
            direction=self.goal.direction,
            best=dict(best.user_attrs["setup"]),
            objective=float(best.value),
            stderr=float(best.user_attrs["stderr"]),
            evaluations=len(completed(study)),
            default=self.defaults or {},
            default_objective=float(baseline.get("objective", nan)),
            default_stderr=float(baseline.get("stderr", nan)),
            difference=float(best.value) - float(baseline.get("objective", nan)),
            difference_stderr=difference_stderr,
            default_error=baseline.get("error", ""),
            trials=trials,
            seed=self.seed,
            seconds=time.perf_counter() - begin,
            space=self.space,
            study=study,
        )


def study_spec(
    kind: str,
    fixed: Mapping[str, Any],
    space: Space,
    objective: Objective,
    trials: int,
    seed: int,
    sampler: str,
) -> dict[str, Any]:
    """What a study file is for (kept as its ``spec`` user attr; a rerun must match it)."""
    from flocknav import __version__
    from flocknav.sweeps import _canonical

    canonical = _canonical(fixed, KEYS[kind], "fixed")  # sorted and typed, as sweeps keep them
    return {"kind": kind, "fixed": canonical, "params": space.to_dict(),
            "objective": objective.name, "direction": objective.direction, "trials": trials,
            "seed": seed, "sampler": sampler, "flocknav_version": __version__}  # fmt: skip


def check_setup(kind: str, fixed: Mapping[str, Any], space: Space) -> None:
    """Refuse, before any work, fixed options and a space that make no valid set-up
    anywhere inside the bounds (tried at 10, 30, 50, 70 and 90% of every range: a bad
    fixed value, a model that fixes the tuned weights, weights and hop_weights
    together ...), and bounds whose ends leave a key's own valid range (agents < 1,
    r_rep >= a fixed r_att, infinite hop weights). Other invalid candidates (r_rep >=
    r_att, both tuned) are fine: they are recorded as failed and skipped."""
    middle = space.middle()
    try:
        build(kind, {**fixed, **middle})
    except ValueError as exc:
        for at in (0.1, 0.3, 0.7, 0.9):
            try:
                build(kind, {**fixed, **space.middle(at)})
                break
            except ValueError:
                pass
        else:
            _refuse_fixed(kind, fixed, middle, exc)
    for name in space.names:
        _check_ends(kind, fixed, space, name, space.names)


def _refuse_fixed(kind: str, fixed: Mapping[str, Any], middle: Mapping[str, Any],
                  exc: ValueError) -> None:  # fmt: skip
    """Refuse the fixed options, or the space, that make no valid set-up anywhere."""
    try:
        build(kind, dict(fixed))
    except ValueError:
        raise exc from None  # the fixed options are at fault
    raise ValueError(
        f"params: the candidate {middle} at the middle of the bounds is not a valid "
        f"{kind} set-up ({exc})"
    ) from None


def _check_ends(kind: str, fixed: Mapping[str, Any], space: Space, name: str,
                names: list[str]) -> None:  # fmt: skip
    """Refuse bounds of ``name`` whose ends are outside its own valid range (an error that
    names it and no other tuned key), the other keys at the middle of their bounds."""
    others = [n for n in names if n != name]
    for at in (0.0, 1.0):
        ends = space.middle(0.5)
        ends[name] = space.middle(at)[name]
        try:
            build(kind, {**fixed, **ends})
        except ValueError as exc:
            text = str(exc)
            if text.startswith(name) and not any(o in text for o in others):
                raise ValueError(
                    f"params: the bounds of {name} reach invalid values ({text}); keep them "
                    "inside its valid range"
                ) from None


# --- the figure -----------------------------------------------------------------


def figure(result: TuneResult) -> Figure:
    """The optimisation history (each evaluation and the running best, the default
    dashed) and the objective over the two most important tuned parameters."""
    import matplotlib.pyplot as plt

    table = result.table()
    done = table[table["state"] == "complete"]
    fig, (history, scatter) = plt.subplots(1, 2, figsize=(11, 4.2))
    values = done["objective"].to_numpy(dtype=float)
    running = (np.minimum if result.direction == "minimize" else np.maximum).accumulate(values)
    history.plot(done["number"], values, "o", ms=4, alpha=0.6, label="evaluation")
    history.step(done["number"], running, where="post", color="C3", label="best so far")
    history.axhline(result.default_objective, color="0.4", ls="--", label="default")
    history.set_xlabel("evaluation")
    history.set_ylabel(result.objective_name)
    history.set_title(f"{result.kind}: {result.objective_name} ({result.direction})")
    history.legend(fontsize=8)
    names = _important(result)
    log = {p.name: p.log for p in result.space.params}
    log |= {n: True for n in (result.space.hop.names if result.space.hop else [])}
    x = done[names[0]].to_numpy(dtype=float)
    y = done[names[1]].to_numpy(dtype=float) if len(names) > 1 else values
    points = scatter.scatter(x, y, c=values, cmap="viridis", s=22)
    best = done.loc[done["number"] == result.study.best_trial.number]
    scatter.plot(best[names[0]], best[names[1]] if len(names) > 1 else best["objective"],
                 "*", color="C3", ms=14, label="best")  # fmt: skip
    scatter.set_xlabel(names[0])
    scatter.set_ylabel(names[1] if len(names) > 1 else result.objective_name)
    from matplotlib.ticker import NullFormatter

    if log.get(names[0]):
        scatter.set_xscale("log")
        scatter.xaxis.set_minor_formatter(NullFormatter())
    if len(names) > 1 and log.get(names[1]):
        scatter.set_yscale("log")
        scatter.yaxis.set_minor_formatter(NullFormatter())
    if values.size and values.min() > 0 and values.max() > 20 * values.min():
        history.set_yscale("log")  # k_con spans decades
    fig.colorbar(points, ax=scatter, label=result.objective_name)
    scatter.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _important(result: TuneResult) -> list[str]:
    """The study's parameter names, most important first (Optuna's importances
    where they can be computed)."""
    names = [p.name for p in result.space.params]
    names += result.space.hop.names if result.space.hop else []
    if len(names) <= 2:
        return names
    try:
        import optuna

        with optuna_quiet():
            ranked = list(optuna.importance.get_param_importances(result.study))
        return ranked[:2] if len(ranked) >= 2 else names[:2]
    except Exception:  # too few evaluations, constant objective ...
        return names[:2]


__all__ = [
    "DEFAULT_BOUNDS",
    "DEFAULT_OBJECTIVE",
    "OBJECTIVES",
    "Evaluation",
    "Evaluator",
    "HopRatios",
    "Objective",
    "Param",
    "Record",
    "Space",
    "TuneResult",
    "Tuning",
    "check_objective",
    "default_values",
    "figure",
    "format_weights",
    "hop_weights",
    "objective_for",
    "open_study",
    "optimise",
    "optuna_quiet",
    "parse_params",
    "parse_set",
    "prepare",
    "study_spec",
    "tune",
]
