"""Order parameters and the convergence rule, in plain numpy (docs/model.md section 7).

The compiled trial loop computes the same quantities on the fly; these are
for states and series you hold, and they define what the kernel must match.

Empty input: a swarm has at least one drone, so :func:`consistency_degree`
and :func:`polarisation` refuse an empty ``headings`` with ``ValueError``
(like a swarm of ``agents=0``), as they refuse an ``alpha`` mask of another
shape. An empty series has no run of steps over the threshold, so
:func:`convergence_time` gives None (censored), and :func:`layer_counts` of
no drones is ``[0, 0, 0]``.
"""

from __future__ import annotations

import math

import numpy as np

from flocknav.params import check_int, check_real
from flocknav.state import wrap_angle


def consistency_degree(
    headings: np.ndarray, reference: float | None = None, *, alpha: np.ndarray | None = None
) -> float:
    """Consistency degree Deg (eq. 20-22) of headings against ``reference``.

        Deg = (pi - sum_i |wrap(theta_i - theta_d)| / (N - N_alpha)) / pi

    The sum runs over the non-alpha drones (alpha drones are the reference
    state and add 0 when noise-free). ``reference=None`` is VEM's
    self-consistency: theta_d is the circular mean heading. A swarm with no
    non-alpha drone has Deg = 1. ``ValueError`` if ``headings`` is empty (no
    swarm) or ``alpha`` has another shape.

    >>> consistency_degree(np.array([0.0, 0.0, np.pi / 2]), 0.0)
    0.8333333333333334
    >>> consistency_degree(np.array([1.0, 1.0]))
    1.0
    """
    theta = _headings(headings)
    free = np.ones(theta.shape, bool) if alpha is None else ~np.asarray(alpha, dtype=bool)
    if free.shape != theta.shape:
        raise ValueError(
            f"alpha: got shape {free.shape}, must be the shape of headings {theta.shape}"
        )
    if reference is None:
        reference = math.atan2(np.sin(theta).sum(), np.cos(theta).sum())
    if not free.any():
        return 1.0
    dev = float(np.abs(wrap_angle(theta[free] - reference)).sum())
    return (math.pi - dev / int(free.sum())) / math.pi


def _headings(headings: np.ndarray) -> np.ndarray:
    """Headings as floats; ``ValueError`` for none (a swarm has N >= 1 drones)."""
    theta = np.asarray(headings, dtype=float)
    if theta.size == 0:
        raise ValueError(f"headings: got an empty array (shape {theta.shape}), need >= 1 drone")
    return theta


def polarisation(headings: np.ndarray) -> float:
    """Vicsek order parameter phi = |sum_i (cos theta_i, sin theta_i)| / N.

    ``ValueError`` if ``headings`` is empty: phi of no drones is undefined.

    >>> polarisation(np.array([0.0, np.pi]))  # doctest: +ELLIPSIS
    6.1...e-17
    >>> polarisation(np.array([]))
    Traceback (most recent call last):
    ...
    ValueError: headings: got an empty array (shape (0,)), need >= 1 drone
    """
    theta = _headings(headings)
    return float(math.hypot(np.cos(theta).sum(), np.sin(theta).sum()) / theta.size)


def convergence_time(consistency: np.ndarray, threshold: float, patience: int) -> int | None:
    """Eq. 23 on a recorded series, with the patience rule of docs/model.md section 7.2.

    The first step of the first run of at least ``patience`` consecutive
    steps with Deg >= threshold, or None (censored) if there is none (an
    empty series included). This is exactly where the trial loop stops.

    >>> convergence_time(np.array([0.1, 0.95, 0.2, 0.95, 0.96, 0.97]), 0.9, 3)
    3
    >>> convergence_time(np.array([0.1, 0.95, 0.96]), 0.9, 3) is None
    True
    """
    check_real("threshold", threshold, gt=0.0, lt=1.0)
    check_int("patience", patience, minimum=1)
    streak = 0
    for k, ok in enumerate(np.asarray(consistency) >= threshold):
        streak = streak + 1 if ok else 0
        if streak >= patience:
            return k - patience + 1
    return None


def layer_counts(layers: np.ndarray, hops: int = 2) -> np.ndarray:
    """Drones per layer (alpha, beta, gamma) of a layer array (1, 2, 3; 0, padding, not counted).

    In a hop hierarchy of depth ``hops`` (H), drones per hop 0 .. H (codes 1
    .. H + 1). An empty array counts zeros; ``ValueError`` for any other code.

    >>> layer_counts(np.array([], dtype=np.int8)).tolist()
    [0, 0, 0]
    >>> layer_counts(np.array([1, 4, 5, 5, 2]), hops=4).tolist()
    [1, 1, 0, 1, 2]
    """
    far = hops + 1
    codes = np.asarray(layers, dtype=np.int64).ravel()
    bad = codes[(codes < 0) | (codes > far)]
    if bad.size:
        allowed = "1 (alpha), 2 (beta), 3 (gamma)" if far == 3 else f"1 to {far} (hop + 1)"
        raise ValueError(f"layers: got {int(bad[0])}, must be {allowed} or 0")
    return np.bincount(codes, minlength=far + 1)[1 : far + 1]


# Layer colours: alpha red, beta (hop 1) blue, gamma (the last hop: H, and
# the unconnected) purple, as in the paper's Figure 3; the hops between them
# from this palette.
_HOP_PALETTE = ("#2ca02c", "#ff7f0e", "#8c564b", "#e377c2", "#17becf", "#bcbd22")
PAGE_COLOURS = ("#d62728", "#1f77b4", "#9467bd")


def layer_styles(
    hops: int = 2, colours: tuple[str, str, str] = PAGE_COLOURS
) -> dict[int, tuple[str, str]]:
    """Layer code -> (name, colour) for drawing: alpha, beta, gamma for H = 2,
    else ``hop 0`` (alpha), ``hop 1`` ... ``hop H+`` (H hops or more, or unconnected).
    ``colours``: those of alpha, hop 1 and the last hop.

    >>> layer_styles()
    {1: ('alpha', '#d62728'), 2: ('beta', '#1f77b4'), 3: ('gamma', '#9467bd')}
    >>> [name for name, _ in layer_styles(3).values()]
    ['alpha', 'hop 1', 'hop 2', 'hop 3+']
    """
    styles = {1: ("alpha", colours[0])}
    for h in range(1, hops):
        name = "beta" if hops == 2 else f"hop {h}"
        styles[h + 1] = (name, colours[1] if h == 1 else _HOP_PALETTE[(h - 2) % len(_HOP_PALETTE)])
    styles[hops + 1] = ("gamma" if hops == 2 else f"hop {hops}+", colours[2])
    return styles


def standard_error(values: np.ndarray) -> float:
    """std(ddof = 1) / sqrt(n) of ``values``: the standard error of their mean (NaN for
    fewer than two).

    >>> standard_error(np.array([1.0, 3.0]))
    1.0
    """
    v = np.asarray(values, dtype=float)
    if v.size < 2:
        return math.nan
    return float(v.std(ddof=1) / math.sqrt(v.size))
