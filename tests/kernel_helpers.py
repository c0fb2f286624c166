"""Direct calls into the compiled trial kernel, for tests that bypass the API."""

from __future__ import annotations

import numpy as np

from flocknav.kernels.alignment import SEQUENTIAL, SYNCHRONOUS, run_alignment


def kernel_steps(
    x,
    y,
    theta,
    alpha,
    demanded,
    box,
    radius,
    speed,
    weights,
    steps,
    noise=0.0,
    seed=0,
    update="synchronous",
):
    """Run exactly ``steps`` updates (no stopping) and return (x, y, theta)."""
    x = np.array(x, dtype=float)
    y = np.array(y, dtype=float)
    theta = np.array(theta, dtype=float)
    empty = np.empty(0)
    snap = np.empty((0, 0))
    run_alignment(
        x,
        y,
        theta,
        np.asarray(alpha, dtype=bool),
        np.asarray(demanded, dtype=float),
        float(box),
        float(radius),
        float(speed),
        float(noise),
        np.array([0.0, *weights]),
        SEQUENTIAL if update == "sequential" else SYNCHRONOUS,
        np.nan,
        2.0,
        1,
        int(steps),
        np.random.default_rng(seed),
        empty,
        empty,
        np.zeros((0, 3), np.int64),
        0,
        snap,
        snap,
        snap,
        np.empty((0, 0), np.int8),
    )
    return x, y, theta
