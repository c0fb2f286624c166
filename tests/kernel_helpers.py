"""Direct calls into the compiled engine, for tests that bypass the API."""

from __future__ import annotations

import math

import numpy as np

from flocknav.kernels import engine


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
    noise_model="angular",
    include_self=False,
):
    """Run exactly ``steps`` alignment updates (no stopping) and return (x, y, theta)."""
    x = np.array(x, dtype=float)
    y = np.array(y, dtype=float)
    theta = np.array(theta, dtype=float)
    zeros = np.zeros(x.size, np.int64)
    snap = np.zeros((0, x.size))
    flag = np.zeros((0, x.size), np.int8)
    engine.run(
        (x, y, theta, np.asarray(alpha, dtype=bool), np.asarray(demanded, dtype=float), zeros,
         zeros.copy()),
        (engine.VICSEK, engine.SEQUENTIAL if update == "sequential" else engine.SYNCHRONOUS,
         float(box), float(radius), float(speed), float(noise), np.array([0.0, *weights]),
         np.zeros(7), False, engine.NOISE_MODELS[noise_model], include_self),
        engine.no_path(),
        engine.no_obstacles(),
        (int(steps), 0, math.nan, 1, math.nan, 0.0),
        np.random.default_rng(seed),
        (*engine.no_series(), np.zeros((0, 3), np.int64), *engine.no_flight_measures()),
        (snap, snap, snap, flag, flag),
    )  # fmt: skip
    return x, y, theta


def flight_steps(
    x,
    y,
    theta,
    knows,
    *,
    steps=1,
    box=0.0,
    radius=1.0,
    speed=0.1,
    noise=0.0,
    seed=0,
    weights=(50.0, 16.0, 1.0),
    coefficients=(1.0, 1.0, 0.05, 0.7, 0.001, 1.0, 0.1),
    regulation=True,
    heading=0.0,
    waypoints=None,
    closed=True,
    laps=0,
    obstacles=(),
):
    """Run the engine's flight for ``steps`` steps from a given state; returns (x, y, theta)."""
    from flocknav.scenarios.obstacles import encode

    x = np.array(x, dtype=float)
    y = np.array(y, dtype=float)
    theta = np.array(theta, dtype=float)
    wp = np.zeros((0, 2)) if waypoints is None else np.asarray(waypoints, dtype=float)
    k = steps + 1
    m = len(obstacles)
    snap = np.zeros((0, x.size))
    flag = np.zeros((0, x.size), np.int8)
    engine.run(
        (x, y, theta, np.asarray(knows, dtype=bool), np.full(x.size, float(heading)),
         np.zeros(x.size, np.int64), np.zeros(x.size, np.int64)),
        (engine.FLOCKING, engine.SYNCHRONOUS, float(box), float(radius), float(speed),
         float(noise), np.array([0.0, *weights]), np.array(coefficients, dtype=float),
         regulation, engine.ANGULAR, False),
        (wp, closed, math.nan if waypoints is not None else float(heading), laps),
        encode(tuple(obstacles)),
        (steps, 0, math.nan, 1, math.nan, 0.1),
        np.random.default_rng(seed),
        (*engine.no_series(), np.zeros((k, 3), np.int64), np.zeros(k, np.int64), np.zeros(k),
         np.zeros((k, m)), np.zeros(m), np.zeros(3)),
        (snap, snap, snap, flag, flag),
    )  # fmt: skip
    return x, y, theta
