"""Parameters: frozen, validated dataclasses (docs/model.md sections 1-5, 7, 8.2).

Every field is checked when the object is made; a bad value raises a
``ValueError`` whose one line names the field, the value and what is
allowed. Vary parameters with :func:`dataclasses.replace`, which validates
again.

>>> from flocknav import AlignmentParams
>>> p = AlignmentParams.for_model("vem-alpha", agents=101, box=4.962)
>>> p.model, p.k_alpha, p.informed
('vem-alpha', 1.0, 1)
>>> AlignmentParams(radius=-1)
Traceback (most recent call last):
...
ValueError: radius: got -1, must be a finite number > 0
"""

from __future__ import annotations

import itertools
import math
import numbers
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

from flocknav.space import Box, heading_vector

MODELS = ("vem", "vem-alpha", "wvem")
UPDATES = ("synchronous", "sequential")
BOUNDARIES = ("periodic", "open")
NOISE_MODELS = ("angular", "vectorial", "vectorial-unit")

PAPER_DENSITY = 4.102
# The 3D density with the paper's expected neighbour count (4.102 pi = 12.887
# drones within r = 1): 12.887 / (4 pi / 3) (SPEC section 10).
DENSITY_3D = 3.0766
DIMS = (2, 3)
# The update depends only on the ratios of the layer weights, and the kernels
# get them scaled by a power of two (exact) so that the largest is in [0.5, 1):
# any positive weights work, but ratios below this would underflow the
# weighted heading sums.
MIN_WEIGHT_RATIO = 1e-100
WEIGHT_NAMES = ("k_alpha", "k_beta", "k_gamma")


def check_weights(params: Any) -> None:
    """Refuse layer weights that are not positive, or whose ratios would underflow."""
    for name in WEIGHT_NAMES:
        check_real(name, getattr(params, name), gt=0.0, limit=None)
    check_spread(params, WEIGHT_NAMES, "weight")


def check_spread(params: Any, names: tuple[str, ...], noun: str, *, zero: bool = False) -> None:
    """Refuse values of ``names`` below 1e-100 x the largest of them (0 passes when ``zero``):
    summed together, they would underflow against it."""
    values = {name: float(getattr(params, name)) for name in names}
    top = max(values, key=lambda name: values[name])
    for name, value in values.items():
        if (value > 0.0 or not zero) and value < MIN_WEIGHT_RATIO * values[top]:
            raise ValueError(
                f"{name}: got {getattr(params, name)!r}, must be {'0 or ' if zero else ''}>= "
                f"{MIN_WEIGHT_RATIO:g} x the largest {noun} ({top} = {values[top]:g})"
            )


def layer_weights(*weights: float) -> list[float]:
    """``[0, k_alpha, k_beta, k_gamma]`` (or ``[0, k_0, ..., k_H]``, by hop) scaled
    by the power of two that puts the largest in ``[0.5, 1)``: exact, so the
    weighted means are bit for bit those of the given weights, and tiny or huge
    weights neither underflow nor overflow. Entry ``c`` is the weight of layer
    code ``c`` (hop ``c - 1``).

    >>> layer_weights(10.0, 5.0, 1.0)
    [0.0, 0.625, 0.3125, 0.0625]
    >>> layer_weights(1e-320, 1e-320, 1e-320)
    [0.0, 0.98828125, 0.98828125, 0.98828125]
    """
    exponent = math.frexp(max(weights))[1]
    return [0.0, *(math.ldexp(k, -exponent) for k in weights)]


# The hop-count hierarchy (docs/model.md section 3.1): at most this many hops,
# so that a layer code (hop + 1) fits the int8 of recordings.
MAX_HOPS = 100


# Numbers as the command line, --set and hop_weights texts write them: ASCII
# digits only (``float`` and ``int`` also take other scripts' digits, such as
# full-width ones, and ``1_000``).
_INTEGER = re.compile(r"[+-]?[0-9]+")
_REAL = re.compile(
    r"[+-]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|inf|infinity|nan)", re.IGNORECASE
)


def parse_integer(name: str, text: str) -> int:
    """An integer written in ASCII digits (``"2.0"``, ``"1_000"``, full-width digits refused).

    >>> parse_integer("hops", " 3 ")
    3
    >>> parse_integer("hops", "2.0")
    Traceback (most recent call last):
    ...
    ValueError: hops: got '2.0', must be an integer
    """
    if not _INTEGER.fullmatch(text.strip()):
        raise ValueError(f"{name}: got {text!r}, must be an integer")
    return int(text)


def parse_real(name: str, text: str) -> float:
    """A number written in ASCII (``1e-3``, ``inf``, ``nan``; not ``1_000``, full-width digits).

    A finite number too large for a float (``1e400``) is refused rather than read as
    inf: infinity (``a_max``'s "no bound") is written ``inf``.

    >>> parse_real("noise", "1e-3"), parse_real("noise", "-inf")
    (0.001, -inf)
    >>> parse_real("a_max", "1e400")
    Traceback (most recent call last):
    ...
    ValueError: a_max: got '1e400', must be a number at most 1.798e+308 in magnitude (it would read as inf; write inf for infinity)
    """  # noqa: E501
    if not _REAL.fullmatch(text.strip()):
        raise ValueError(f"{name}: got {text!r}, must be a number")
    value = float(text)
    if math.isinf(value) and "inf" not in text.lower():
        raise ValueError(
            f"{name}: got {text!r}, must be a number at most {sys.float_info.max:.4g} in "
            "magnitude (it would read as inf; write inf for infinity)"
        )
    return value


def parse_weights(name: str, text: str) -> tuple[float, ...]:
    """``"20,10,5,1"`` as floats (the CLI's and config files' spelling of hop weights).

    >>> parse_weights("hop_weights", "20, 10,5,1")
    (20.0, 10.0, 5.0, 1.0)
    """
    try:
        return tuple(parse_real(name, part) for part in text.split(","))
    except ValueError:
        raise ValueError(
            f"{name}: got {text!r}, must be numbers separated by commas (k_0,k_1,...,k_H)"
        ) from None


def columns(*objects: Any) -> dict[str, Any]:
    """The fields of parameter dataclasses as table columns (one value each).

    Hop weights become one string, ``"20.0,10.0,5.0,1.0"`` (``""``: none),
    which :func:`parse_weights` reads back exactly.

    >>> columns(AlignmentParams(hops=3, hop_weights=(20, 10, 5, 1)))["hop_weights"]
    '20.0,10.0,5.0,1.0'
    """
    out: dict[str, Any] = {}
    for obj in objects:
        for f in fields(obj):
            value = getattr(obj, f.name)
            out[f.name] = ",".join(map(repr, value)) if isinstance(value, tuple) else value
    return out


def _shown(value: Any) -> str:
    """A number as an error message shows it (``repr`` where it is no float)."""
    try:
        return f"{float(value):g}"
    except (TypeError, ValueError, OverflowError):
        return repr(value)


def check_hops(params: Any) -> tuple[float, ...]:
    """Check ``hops`` and ``hop_weights`` and return the hop weights as floats.

    ``hop_weights`` empty: the weights are ``k_alpha, k_beta, k_gamma``, which
    needs ``hops = 2`` (WVEM). Given: ``hops + 1`` weights ``k_0 > k_1 > ... >
    k_H > 0``, and then ``k_alpha, k_beta, k_gamma`` must keep their defaults
    (one set of weights, not two).
    """
    hops = params.hops
    check_int("hops", hops, minimum=1, maximum=MAX_HOPS)
    given = params.hop_weights
    if isinstance(given, str):
        given = parse_weights("hop_weights", given) if given.strip() else ()
    try:
        weights = tuple(given)
    except TypeError:
        raise ValueError(
            f"hop_weights: got {given!r}, must be a sequence of numbers k_0 > ... > k_H > 0"
        ) from None
    if not weights:
        if hops != 2:
            raise ValueError(
                f"hop_weights: got none, but hops = {hops} needs {hops + 1} weights k_0 > ... > "
                f"k_{hops} > 0 (k_alpha, k_beta, k_gamma are the weights of hops = 2)"
            )
        return ()
    shown = ",".join(_shown(w) for w in weights)
    if len(weights) != hops + 1:
        raise ValueError(
            f"hop_weights: got {len(weights)} weights ({shown}), must be hops + 1 = {hops + 1}"
        )
    for h, w in enumerate(weights):
        check_real(f"hop_weights[{h}]", w, gt=0.0, limit=None)
    weights = tuple(float(w) for w in weights)
    if any(a <= b for a, b in itertools.pairwise(weights)):
        raise ValueError(
            f"hop_weights: got {shown}, must be strictly decreasing (k_0 > k_1 > ... > k_H > 0)"
        )
    if weights[-1] < MIN_WEIGHT_RATIO * weights[0]:
        raise ValueError(
            f"hop_weights: got {shown}, k_H must be >= {MIN_WEIGHT_RATIO:g} x k_0 "
            "(summed together, it would underflow against it)"
        )
    defaults = {f.name: f.default for f in fields(params) if f.name in WEIGHT_NAMES}
    for name, default in defaults.items():
        if getattr(params, name) != default:
            raise ValueError(
                f"{name}: got {getattr(params, name)!r}, but hop_weights ({shown}) are the "
                f"weights; give either hop_weights or {', '.join(WEIGHT_NAMES)}"
            )
    return weights


def box_for_density(agents: int, density: float | None = None, dim: int = 2) -> float:
    """Side L of the square box (``dim = 3``: the cube) holding ``agents`` drones at ``density``.

    ``density`` None: the paper's 4.102 in 2D, :data:`DENSITY_3D` in 3D.
    Rounded to three decimals, which gives the paper's sizes exactly
    (N = 101, 201, 501 -> L = 4.962, 7, 11.051). In 3D, L = (N / rho)^(1/3).

    >>> [box_for_density(n) for n in (101, 201, 501)]
    [4.962, 7.0, 11.051]
    >>> box_for_density(201, dim=3)
    4.028
    """
    check_dim(dim)
    density = (PAPER_DENSITY if dim == 2 else DENSITY_3D) if density is None else density
    check_int("agents", agents, minimum=1)
    check_real("density", density, gt=0.0, limit=None)
    side = math.sqrt(agents / density) if dim == 2 else (agents / density) ** (1.0 / 3.0)
    box = round(side, 3)
    if not 0.0 < box <= MAX_MAGNITUDE:
        formula = "sqrt(N / density)" if dim == 2 else "(N / density)^(1/3)"
        raise ValueError(
            f"density: got {density!r}, which makes the box side {formula} = {side:g}"
            f" ({box:g} at 3 decimals); it must come out in (0, {MAX_MAGNITUDE:g}]"
        )
    return box


def check_dim(dim: Any) -> None:
    """Refuse a dimension other than 2 or 3.

    >>> check_dim(4)
    Traceback (most recent call last):
    ...
    ValueError: dim: got 4, must be 2 or 3
    """
    if isinstance(dim, bool) or not isinstance(dim, numbers.Integral) or int(dim) not in DIMS:
        raise ValueError(f"dim: got {dim!r}, must be 2 or 3")


# Every integer option is a signed 64-bit integer in the compiled core and in
# the Parquet and netCDF files: larger values are refused up front.
MAX_INT = 2**63 - 1


def check_int(name: str, value: Any, *, minimum: int, maximum: int = MAX_INT) -> None:
    """Refuse anything but an integer in ``[minimum, maximum]`` (bools included).

    >>> check_int("seed", 2**64, minimum=0)
    Traceback (most recent call last):
    ...
    ValueError: seed: got 18446744073709551616, must be an integer from 0 to 9223372036854775807
    """
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Integral)
        or not minimum <= int(value) <= maximum
    ):
        too_small = isinstance(value, numbers.Integral) and value < minimum
        allowed = (
            f">= {minimum}"
            if maximum == MAX_INT and too_small
            else (f"from {minimum} to {maximum}")
        )
        raise ValueError(f"{name}: got {value!r}, must be an integer {allowed}")


# Lengths, speeds, coefficients and coordinates are at most this large in
# magnitude, so that no sum or square of them overflows during a run (1e300
# squared is inf, and a drone at inf has no cell).
MAX_MAGNITUDE = 1e100


def check_real(
    name: str,
    value: Any,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    limit: float | None = MAX_MAGNITUDE,
) -> None:
    """Refuse anything but a finite real number in the given range.

    ``limit`` bounds its magnitude too (None: any finite number).
    """
    bounds = []
    if gt is not None:
        bounds.append(f"> {gt:g}")
    if ge is not None:
        bounds.append(f">= {ge:g}")
    if lt is not None:
        bounds.append(f"< {lt:g}")
    if le is not None:
        bounds.append(f"<= {le:g}")
    allowed = "a finite number" + (" " + " and ".join(bounds) if bounds else "")
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if ok:
        try:
            v = float(value)
        except OverflowError:  # an integer beyond the floats
            v = math.inf
        ok = (
            math.isfinite(v)
            and (gt is None or v > gt)
            and (ge is None or v >= ge)
            and (lt is None or v < lt)
            and (le is None or v <= le)
        )
    if not ok:
        raise ValueError(f"{name}: got {value!r}, must be {allowed}")
    if limit is not None and abs(float(value)) > limit:
        raise ValueError(
            f"{name}: got {value!r}, must be at most {limit:g} in magnitude (larger values "
            "overflow the simulation)"
        )


def check_coordinates(name: str, coordinates: Sequence[float]) -> None:
    """Refuse a coordinate beyond MAX_MAGNITUDE (1e100) in magnitude, in one line: the
    distances to a point that far overflow the flight (as the options are refused).

    >>> check_coordinates("obstacle.center", (0.0, 1e300))
    Traceback (most recent call last):
    ...
    ValueError: obstacle.center: got 1e+300, must be at most 1e+100 in magnitude (larger values overflow the simulation)
    """  # noqa: E501
    for c in coordinates:
        if abs(c) > MAX_MAGNITUDE:
            raise ValueError(
                f"{name}: got {c:g}, must be at most {MAX_MAGNITUDE:g} in magnitude "
                "(larger values overflow the simulation)"
            )


# Interaction lengths are at least this large: the kernels compare squared
# distances, and the square of a length below ~1e-154 underflows to 0.
MIN_LENGTH = 1e-100


def check_length(name: str, value: Any, *, zero: bool = False) -> None:
    """A distance (or a speed, a coefficient): finite, > 0 (or 0 when ``zero``),
    and in [1e-100, 1e100].

    >>> check_length("radius", 1e-200)
    Traceback (most recent call last):
    ...
    ValueError: radius: got 1e-200, must be at least 1e-100 (its square would underflow to 0)
    """
    check_real(name, value, ge=0.0 if zero else None, gt=None if zero else 0.0)
    if 0.0 < float(value) < MIN_LENGTH:
        raise ValueError(
            f"{name}: got {value!r}, must be {'0 or ' if zero else ''}at least {MIN_LENGTH:g}"
            " (its square would underflow to 0)"
        )


def check_choice(name: str, value: Any, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name}: got {value!r}, must be one of {', '.join(choices)}")


@dataclass(frozen=True)
class AlignmentParams:
    """One model of the Vicsek family and the paper's initial condition.

    The model is fixed by who is informed and by the weights (docs/model.md section 4.1):
    VEM has no alpha drone; VEM-alpha has alpha drones and equal weights;
    WVEM has alpha drones and layer weights ``k_alpha > k_beta > k_gamma``.
    :meth:`for_model` builds each from its name; :attr:`model` names it back.
    Defaults are the paper's section 4.1 set-up (WVEM, N = 201, L = 7).

    Attributes:
        agents: number of drones N (>= 1).
        box: side L of the periodic box (the initial square in the open plane).
        radius: interaction radius r (eq. 4).
        speed: constant speed v0 (eq. 2).
        noise: noise intensity eta; dtheta is uniform on [-eta/2, eta/2].
        k_alpha, k_beta, k_gamma: weights of alpha, beta, gamma drones (eq. 10).
        hops: the hop-count hierarchy's depth H (docs/model.md section 3.1):
            a drone's layer is its number of hops to the nearest alpha drone
            in the interaction graph, capped at H. WVEM is H = 2.
        hop_weights: the weights ``k_0 > k_1 > ... > k_H > 0`` by hop (a
            sequence, or ``"20,10,5,1"``); empty: ``k_alpha, k_beta,
            k_gamma``, which needs H = 2.
        informed: number of alpha drones (0 for VEM). They are drones
            0 .. informed-1, start at the corner (0, 0) and fly ``reference``.
        reference: heading of the alpha drones, the reference state theta_d of
            eq. 20. VEM's reference is the flock's circular mean instead.
        update: ``"synchronous"`` (eq. 11 as written) or ``"sequential"``
            (Algorithm 1 literally, drones in label order, in place).
        boundary: ``"periodic"`` box (paper sections 4.1-4.2) or ``"open"`` plane.
        noise_model: ``"angular"`` (the paper: the new heading turned by
            dtheta), ``"vectorial"`` (Gregoire & Chate 2004: eta times a
            uniform random unit vector added to the weighted mean of the
            neighbours' headings) or ``"vectorial-unit"`` (pyvicsek: added to
            the noise-free new heading); docs/physics.md compares them.
        include_self: each drone counts itself among its neighbours, with its
            own layer's weight (Vicsek et al. 1995, pyvicsek); the paper
            (eq. 4) does not.
        dim: 2 (the plane) or 3 (the periodic cube of side ``box``, or open
            space; docs/3d.md). 3D runs are synchronous.
        elevation: in 3D, the elevation of the alpha drones' heading above
            the x-y plane, in [-pi/2, pi/2] (``reference`` is its azimuth);
            it must be 0 in 2D.
    """

    agents: int = 201
    box: float = 7.0
    radius: float = 1.0
    speed: float = 0.03
    noise: float = 0.0
    k_alpha: float = 10.0
    k_beta: float = 5.0
    k_gamma: float = 1.0
    hops: int = 2
    hop_weights: tuple[float, ...] = ()
    informed: int = 1
    reference: float = math.pi / 4
    update: str = "synchronous"
    boundary: str = "periodic"
    noise_model: str = "angular"
    include_self: bool = False
    dim: int = 2
    elevation: float = 0.0

    def __post_init__(self) -> None:
        check_int("agents", self.agents, minimum=1)
        check_length("box", self.box)
        check_length("radius", self.radius)
        check_length("speed", self.speed, zero=True)
        check_real("noise", self.noise, ge=0.0)
        check_weights(self)
        object.__setattr__(self, "hop_weights", check_hops(self))
        check_int("informed", self.informed, minimum=0)
        if self.informed > self.agents:
            raise ValueError(f"informed: got {self.informed}, must be <= agents ({self.agents})")
        check_real("reference", self.reference)
        check_choice("update", self.update, UPDATES)
        check_choice("boundary", self.boundary, BOUNDARIES)
        check_choice("noise_model", self.noise_model, NOISE_MODELS)
        if not isinstance(self.include_self, bool):
            raise ValueError(f"include_self: got {self.include_self!r}, must be true or false")
        check_dim(self.dim)
        check_real("elevation", self.elevation, ge=-math.pi / 2, le=math.pi / 2)
        if self.dim == 2 and self.elevation != 0.0:
            raise ValueError(
                f"elevation: got {self.elevation!r}, must be 0 with dim 2 (the plane has no "
                "elevation; use dim 3)"
            )
        if self.dim == 3 and self.update != "synchronous":
            raise ValueError(
                f"update: got {self.update!r}, must be synchronous with dim 3 (the sequential "
                "update is 2D only)"
            )
        # Plain Python numbers, so that equal parameters compare and hash equal.
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type == "float":
                object.__setattr__(self, f.name, float(value))
            elif f.type == "int":
                object.__setattr__(self, f.name, int(value))

    @classmethod
    def for_model(cls, model: str, **overrides: Any) -> AlignmentParams:
        """The named model (``vem``, ``vem-alpha``, ``wvem``) with the paper's settings.

        VEM has no alpha drone and VEM-alpha has all weights 1 (docs/model.md section
        4), so their weights cannot be overridden; asking to is an error
        rather than being silently ignored.
        """
        check_choice("model", model, MODELS)
        hops, hop_weights = overrides.get("hops", 2), overrides.get("hop_weights")
        if model != "wvem" and (hops != 2 or hop_weights):
            name, value = ("hops", hops) if hops != 2 else ("hop_weights", hop_weights)
            raise ValueError(
                f"{name}: got {value!r}, but model {model} has equal weights (use model wvem "
                "for a hop hierarchy)"
            )
        fixed: dict[str, Any] = {}
        if model == "vem":
            fixed = {"informed": 0, "k_alpha": 1.0, "k_beta": 1.0, "k_gamma": 1.0}
        elif model == "vem-alpha":
            fixed = {"k_alpha": 1.0, "k_beta": 1.0, "k_gamma": 1.0}
        for name in fixed:
            if name in overrides and overrides[name] != fixed[name]:
                raise ValueError(
                    f"{name}: got {overrides[name]!r}, but model {model} fixes it at "
                    f"{fixed[name]:g} (use model wvem to set weights)"
                )
        params = cls(**{**overrides, **fixed})
        if model != "vem" and params.informed == 0:
            raise ValueError(f"informed: got 0, but model {model} needs >= 1 alpha drone")
        return params

    @property
    def model(self) -> str:
        """The model this is: ``vem``, ``vem-alpha`` or ``wvem``."""
        if self.informed == 0:
            return "vem"
        if len(set(self.weights)) == 1:
            return "vem-alpha"
        return "wvem"

    @property
    def weights(self) -> tuple[float, ...]:
        """The weights by hop, ``k_0 .. k_H`` (``k_alpha, k_beta, k_gamma`` for H = 2)."""
        return self.hop_weights or (self.k_alpha, self.k_beta, self.k_gamma)

    @property
    def space(self) -> Box:
        """The periodic box of side ``box``, or the open plane."""
        return Box(self.box if self.boundary == "periodic" else None)

    @property
    def density(self) -> float:
        """rho = N / L^2 (N / L^3 in 3D; inf when that underflows to 0)."""
        volume = self.box**self.dim
        return self.agents / volume if volume > 0.0 else math.inf

    @property
    def heading_vector(self) -> tuple[float, float, float]:
        """The alpha drones' demanded heading in 3D: ``(cos el cos az, cos el sin az, sin el)``
        with az = ``reference`` and el = ``elevation``."""
        return heading_vector(self.reference, self.elevation)


@dataclass(frozen=True)
class RunParams:
    """How long a run goes, when it stops and what it records (docs/model.md section 7.2).

    The one run control of alignment trials and flights (a flight's default
    is its scenario's, :meth:`flocknav.navigation.Scenario.run`: its
    ``max_steps``, no consistency stop).

    Attributes:
        threshold: Deg_d of eq. 23, in (0, 1); None: never stop on it.
        patience: a run stops once Deg >= threshold has held for this many
            consecutive steps; k_con is the first of them.
        max_steps: at most this many updates; a trial that has not settled by
            then is censored ("not converged", no k_con).
        record_series: keep Deg and polarisation (and for trials the layer
            counts; flights always keep them) of every step.
        record_every: keep positions, headings and layers every this many
            steps (0: never).
    """

    threshold: float | None = 0.9984
    patience: int = 100
    max_steps: int = 20_000
    record_series: bool = False
    record_every: int = 0

    def __post_init__(self) -> None:
        if self.threshold is not None:
            check_real("threshold", self.threshold, gt=0.0, lt=1.0)
        check_int("patience", self.patience, minimum=1)
        check_int("max_steps", self.max_steps, minimum=0)
        if not isinstance(self.record_series, bool):
            raise ValueError(f"record_series: got {self.record_series!r}, must be true or false")
        check_int("record_every", self.record_every, minimum=0)
        if self.threshold is not None:
            object.__setattr__(self, "threshold", float(self.threshold))
        object.__setattr__(self, "patience", int(self.patience))
        object.__setattr__(self, "max_steps", int(self.max_steps))
        object.__setattr__(self, "record_every", int(self.record_every))

    def control(self, reference: float = math.nan, safety: float = 0.0) -> tuple[Any, ...]:
        """The engine's ``control`` record (see ``flocknav.kernels.engine.run``).

        ``reference``: theta_d of eq. 20 (NaN: the circular mean); ``safety``:
        a flight's drone collision distance.
        """
        threshold = math.nan if self.threshold is None else self.threshold
        return (self.max_steps, self.record_every, threshold, self.patience, reference, safety)
