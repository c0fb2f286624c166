"""The engine: one compiled loop for alignment trials and flights.

An alignment trial (paper eq. 1-12, 20-23) and a flight (eq. 13-19) are two
configurations of the same loop. Every step is this pipeline of stages over
one state, kept sorted by cell (rows ``X, Y, U, V, TH`` of
:mod:`flocknav.kernels.stages`, one drone a column):

1. **cells**: the cell list, and the drones counting-sorted by cell
   (:func:`~flocknav.kernels.stages.resort`); ``ids`` maps the sorted order
   to drone labels;
2. **scenario flags** (eq. 13) and **layer regulation** (eq. 14-15): which
   drones detect an obstacle, and whether they become alpha;
3. **path**: each informed drone's demanded heading (its constant heading,
   or at its waypoint), avoidance outranking it (eq. 15);
4. **layers** (eq. 7-8), or the hop hierarchy's hop counts: a breadth-first
   search from the alpha drones;
5. **measurements**: consistency and polarisation (eq. 20-22), layer counts,
   the path's and obstacles' measures, the pair statistics (with the
   flocking sums, in the same pass) and the snapshots;
6. **stop**: eq. 23 with patience, the end of the path, or ``max_steps``;
7. **noise**: one uniform draw a drone, in label order (none when eta = 0);
8. **velocity**: ``VICSEK`` (eq. 11-12 at constant speed v0; synchronous,
   or ``SEQUENTIAL``: Algorithm 1 in label order, in place), or
   ``FLOCKING`` (eq. 16-19: alignment, repulsion, attraction, capped at
   v_max; the followers' all at once in :func:`follower_velocities`, a
   loop that vectorises);
9. **move**: eq. 2-3, the periodic wrap, and obstacle crossings counted (a
   plain flight's followers that stay inside the box in one loop that
   vectorises, :func:`move_followers`).

Stages a configuration does not use cost nothing: no obstacles, no path, no
series (zero-length arrays switch an output off).

**Real-world conditions** (docs/realworld.md; flights only) come as one more,
optional record, ``real``. Left out (None), numba compiles the loop without
them: the plain flight is the one above, bit for bit and as fast. Given:

* **dynamics**: after stage 8, a drone's new velocity is clamped to within
  ``dv_max`` (= a_max dt) of its previous velocity along the straight line
  from it to the desired one, then turned back (at the same speed) to within
  ``omega_max`` of the previous velocity's direction (of the heading, where
  the previous velocity is 0); alpha drones too;
* **faults**: a drone fails at step ``fail_at[i]`` (by label): from that step
  on it is masked out of every neighbour stage (layers, the pair sums: its
  position reads as +inf there, like the band's pads), it neither moves nor
  turns, and each step the pairs of a live drone and a failed one closer
  than ``safety`` are counted. With ``hazard > 0``, every live drone draws
  one uniform in stage 7 (after the noise, in label order) and fails at the
  next step when the draw is < hazard;
* **swarm metrics** of every step (each off when of length 0): cohesion,
  the fraction of live drones in the largest component of the interaction
  graph, and the closest live pair within reach;
* **radio** (docs/realworld.md section 5): every drone knows of the others
  only through their broadcasts. Stage 4 becomes
  :func:`~flocknav.kernels.radio.radio_receive`: the step's broadcasts
  (position, heading, layer code of every round) go into a ring buffer of
  the last ``delay + 1`` steps by label, and each live drone receives the
  messages of step k - delay (none before step ``delay``), each lost when a
  counter-based hash of (key, step, receiver, sender) is < p_loss, the
  received position and heading perturbed by the sensing noise (the same
  hash), keeping those in range (0 < d <= max(r, r_align, r_att)) and of
  them the nearest ``max_neighbours``; the layers are then H - 1 relay
  rounds over the kept messages (round r from the senders' round r - 1 of
  step k - delay), each drone's own. Stage 4 also takes the alignment,
  repulsion and attraction sums from the kept messages, each weighted by the
  layer its sender broadcast (with a delay message by message as they are
  kept; without one from the lists after the layers,
  :func:`~flocknav.kernels.radio.radio_sums`; when every message is kept
  without sensing noise and H = 2, in each receiver's vectorised pass, with
  no list of messages); the pair pass of stage 5 then counts the pair
  statistics alone (collisions, the closest pair: physical;
  :func:`~flocknav.kernels.radio.pair_stats`). No draw is taken from
  ``rng``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flocknav.kernels.alignment import (
    ANGULAR,
    VECTORIAL,
    VECTORIAL_UNIT,
    alpha_heading,
    consistency,
    heading_sum,
    noisy_heading,
    normalise,
    sequential_sweep,
    synchronous_sums,
)
from flocknav.kernels.flocking import (
    CA,
    CLOSE,
    FX,
    FY,
    NSUM,
    SA,
    ZERO,
    all_sums,
    cross_track,
    largest_component,
    live_cohesion,
    wreck_pairs,
)
from flocknav.kernels.grid import grid_shape, is_small_box, minimum_image, wrap_coordinate
from flocknav.kernels.obstacles import avoidance_heading, crosses, signed_distance
from flocknav.kernels.radio import pair_stats, radio_receive, radio_work, stats_band
from flocknav.kernels.stages import (
    NROW,
    TH,
    U,
    V,
    X,
    Y,
    angle,
    layers,
    resort,
    turn,
)

__all__ = ["ANGULAR", "FLOCKING", "NEVER", "NOISE_MODELS", "SEQUENTIAL", "SYNCHRONOUS",
           "VECTORIAL", "VECTORIAL_UNIT", "VICSEK", "bounded_velocity", "no_flight_measures",
           "no_obstacles", "no_path", "no_series", "run"]  # fmt: skip

# ``fail_at`` of a drone that never fails.
NEVER = 2**62

# The noise models by name (AlignmentParams.noise_model).
NOISE_MODELS = {"angular": ANGULAR, "vectorial": VECTORIAL, "vectorial-unit": VECTORIAL_UNIT}

# Velocity models (stage 8).
VICSEK = 0
FLOCKING = 1
# Update orders of the VICSEK velocity.
SYNCHRONOUS = 0
SEQUENTIAL = 1
# Rows of follower_velocities' output: a follower's new unit heading and
# velocity, and whether they are its own (else the velocity stage's code).
A, B, VX, VY, EXACT = 0, 1, 2, 3, 4
NFOLLOW = 5
MOVED = 2.0  # EXACT of a follower that move_followers moved
CHUNK = 512  # drones a call (its rows stay in cache until the velocity stage reads them)


def no_path() -> tuple[np.ndarray, bool, float, int]:
    """The ``path`` record of a run without waypoints or a measured path."""
    return np.zeros((0, 2)), False, math.nan, 0


def no_obstacles() -> tuple[np.ndarray, ...]:
    """The ``obstacles`` record of a run without obstacles."""
    return np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros(0), np.zeros(0)


def no_series() -> tuple[np.ndarray, ...]:
    """``deg, phi``, switched off (the first two ``measures``)."""
    return np.zeros(0), np.zeros(0)


def no_flight_measures() -> tuple[np.ndarray, ...]:
    """The last five ``measures`` (waypoint ... totals), switched off."""
    return np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 0)), np.zeros(0), np.zeros(0)


@njit(cache=True, nogil=True)
def run(drones, model, path, obstacles, control, rng, measures, snapshots, real=None):
    """Run one trial or flight in place; returns ``(last_step, k_con)``.

    The inputs come as seven records (tuples), plus the noise generator:

    drones, arrays labelled by drone (N drones): ``(x, y, theta, informed,
        demanded, target, arrivals)``. x, y, theta: float64 (N,), the state
        at step 0, overwritten with the state at ``last_step``; theta is the
        heading (a flight's direction of velocity). informed: bool (N,), the
        alpha drones of an alignment trial, the drones that know the path in
        a flight. demanded: float64 (N,), each informed drone's constant
        heading (theta^d of eq. 11; unused with waypoints). target,
        arrivals: int64 (N,), each informed drone's current waypoint and the
        waypoints it has reached, updated in place.
    model: ``(velocity, update, box, radius, speed, noise, weights,
        coefficients, regulation, noise_model, include_self)``. velocity:
        VICSEK or FLOCKING; update: SYNCHRONOUS or SEQUENTIAL (VICSEK only);
        noise_model: ANGULAR, VECTORIAL or VECTORIAL_UNIT and include_self:
        a drone counts itself among its neighbours (VICSEK only; see
        docs/physics.md). box: side of the periodic
        box, 0.0 for the open plane (see ``flocknav.space.Box``). radius:
        interaction radius r (layers; VICSEK alignment). weights: float64
        (H + 2,), ``[unused, k_0, ..., k_H]`` by layer code (hop + 1): the
        hop hierarchy of depth H, ``[unused, k_alpha, k_beta, k_gamma]`` for
        WVEM (H = 2). coefficients (FLOCKING):
        float64 (7,), ``c_align, r_align, c_rep, r_rep, c_att, r_att, v_max``
        of eq. 16-19. regulation: detecting drones become alpha (eq. 14).
    path (docs/model.md section 6.1): ``(wp, closed, heading, laps)``:
        waypoints float64 (P, 2), P = 0 for none (the informed drones then
        fly ``demanded``), closed or open; heading: the constant heading the
        cross-track is measured from (NaN with waypoints). A flight stops
        after ``laps`` laps of a closed path or at the end of an open one
        (laps > 0).
    obstacles (M): ``(kind, geometry, detection, fixed)``: int64 (M,),
        float64 (M, 4), detection radii (M,), fixed avoidance headings (NaN:
        along the boundary).
    control: ``(max_steps, every, threshold, patience, reference, safety)``:
        at most ``max_steps`` updates; snapshots every ``every`` steps (0:
        none); eq. 23 with patience (threshold NaN: never stop on it): stop
        once Deg >= threshold held for ``patience`` consecutive steps
        (``k_con`` is the first of them; -1 if it never happens); reference:
        theta_d of eq. 20, NaN for the circular mean (VEM); safety: the drone
        collision distance (FLOCKING).
    rng: numpy Generator for the noise.
    measures, one row per step 0 .. max_steps, each off when of length 0:
        ``(deg, phi, counts, waypoint, track, mean_distance, closest,
        totals)``: deg, phi float64 (K,) consistency degree and
        polarisation (each on its own); counts int64 (K, H + 1) layer counts; waypoint int64 (K,)
        the first informed drone's target; track float64 (K,) cross-track
        distance of the centroid; mean_distance float64 (K, M) mean signed
        distance of the drones to each obstacle; closest float64 (M,):
        closest approach to each obstacle (min signed distance over drones
        and steps); totals float64 (3,) (FLOCKING): minimum distance between
        two drones (pairs within max(r, r_align, r_att, safety); inf if
        none), drone pair-steps closer than ``safety``, and drone moves that
        ended inside (or crossed) an obstacle.
    snapshots every ``every`` steps: ``(x, y, heading, layer, flag)``:
        positions, headings, layers (int8) and scenario flags s_i (int8,
        1 informed + 2 detecting; off when of length 0), each (max_steps //
        every + 1, N).
    real (FLOCKING only; None: none of these): ``((dv_max, omega_max, vel_x,
        vel_y), (fail_at, hazard, wrecks), (cohesion, connectivity,
        separation))``. dv_max: the largest velocity change of a step (a_max
        dt; inf: none); omega_max: the largest turn of a step (pi: none);
        vel_x, vel_y: float64 (N,), each drone's velocity at step 0,
        overwritten with the last step's. fail_at: int64 (N,), the step each
        drone fails at (larger than any step: never; length 0: no faults),
        updated in place by the hazard; hazard: the per-step failure
        probability; wrecks: float64 (1,), gets the pair-steps of a live and
        a failed drone closer than ``safety``. cohesion, connectivity,
        separation: float64 (K,) per step (each off when of length 0): the
        live drones' mean distance to their centroid (per axis the circular
        mean in a periodic box), the fraction of them in the largest
        component of the interaction graph (0 < d <= radius), and the
        smallest distance of two live drones within reach (inf if none).
        The fourth record, radio: ``(settings, key, delivered, lost)``:
        settings float64 (6,) ``(on, p_loss, delay, max_neighbours,
        sigma_pos, sigma_heading)`` (on = 0: no radio; max_neighbours 0:
        all); key uint64 (1,), the hash's key; delivered, lost int64 (K,)
        per step (off when of length 0): the messages in range that arrived
        and that were lost, over all receivers.
    """
    x, y, theta, informed, demanded, target, arrivals = drones
    velocity, update, box, radius, speed, noise, weights, coefficients, regulation = model[:9]
    noise_model, include_self = model[9], model[10]
    wp, closed, path_heading, laps = path
    ob_kind, ob_geom, ob_detect, ob_fixed = obstacles
    max_steps, every, threshold, patience, reference, safety = control
    deg_out, phi_out, counts, waypoint, track, mean_distance, closest, totals = measures
    snap_x, snap_y, snap_th, snap_layer, snap_flag = snapshots
    n = x.shape[0]
    m_obs = ob_kind.shape[0]
    flocking = velocity == FLOCKING
    # Real-world conditions: all off unless ``real`` is given (then compiled apart).
    dv_max = math.inf
    omega_max = math.pi
    vel_x = np.zeros(0)
    vel_y = np.zeros(0)
    fail_at = np.zeros(0, np.int64)
    hazard = 0.0
    wrecks = np.zeros(1)
    coh_out = np.zeros(0)
    con_out = np.zeros(0)
    sep_out = np.zeros(0)
    radio_set = np.zeros(6)
    radio_key = np.zeros(1, np.uint64)
    sent_out = np.zeros(0, np.int64)
    lost_out = np.zeros(0, np.int64)
    if real is not None:
        dynamics, faults_in, swarm_out, radio_in = real
        dv_max, omega_max, vel_x, vel_y = dynamics
        fail_at, hazard, wrecks = faults_in
        coh_out, con_out, sep_out = swarm_out
        radio_set, radio_key, sent_out, lost_out = radio_in
    limited = flocking and (dv_max < math.inf or omega_max < math.pi)
    turning = omega_max < math.pi
    cos_om = math.cos(omega_max)
    sin_om = math.sin(omega_max)
    faults = flocking and fail_at.shape[0] > 0
    record_coh = coh_out.shape[0] > 0
    record_con = con_out.shape[0] > 0
    record_sep = sep_out.shape[0] > 0
    gone = np.zeros(n if faults else 0, np.bool_)  # by sorted position: failed by step k
    hold = np.empty(n if faults else 0)
    label = np.empty(n if record_con else 0, np.int64)
    n_gone = 0
    wreck_pairs_seen = 0.0
    hops = weights.shape[0] - 2  # H: weights are [unused, k_0, ..., k_H]
    # Radio (messages): the broadcasts of the last delay + 1 steps by slot and
    # label, each receiver's kept messages (csr) and the senders' grid.
    radio = flocking and radio_set[0] > 0.0
    delay = int(radio_set[2]) if radio else 0
    slots = delay + 1 if radio else 0
    nr_ = n if radio else 0
    ring = (np.zeros((slots, nr_)), np.zeros((slots, nr_)), np.zeros((slots, nr_)),
            np.zeros((slots, nr_)), np.zeros((slots, nr_), np.bool_),
            np.full((slots, hops, nr_), hops + 1, np.int64))  # fmt: skip
    cap0 = 16 * nr_ + 16
    csr = (np.zeros(nr_ + 1, np.int64), np.empty(cap0, np.int64), np.empty(cap0),
           np.empty(cap0), np.empty(cap0), np.empty(cap0), np.empty(cap0))  # fmt: skip
    work = radio_work(nr_)
    band = stats_band(nr_)  # (the radio's pair statistics)
    record_radio = sent_out.shape[0] > 0
    sequential = not flocking and update == SEQUENTIAL
    if flocking:  # (the noise variants are the alignment models')
        noise_model = ANGULAR
        include_self = False
    vectorial = noise_model != ANGULAR
    # The sorted state and the buffers it is sorted into.
    st = np.empty((NROW, n))
    for i in range(n):
        st[X, i] = x[i]
        st[Y, i] = y[i]
        st[U, i] = math.cos(theta[i])
        st[V, i] = math.sin(theta[i])
        st[TH, i] = theta[i]
    kn = informed.copy()
    ids = np.arange(n)
    st_to = np.empty_like(st)
    kn_to = np.empty_like(kn)
    ids_to = np.empty_like(ids)
    cell = np.empty(n, np.int64)
    start = np.empty(2, np.int64)
    runs = (np.empty(9, np.int64), np.empty(9, np.int64), np.empty(9), np.empty(9))
    # Per sorted position, recomputed every step.
    regulated = np.zeros(n, np.bool_)
    detects = np.zeros(n, np.bool_)
    avoid = np.zeros(n)
    dem = np.zeros(n)
    layer = np.empty(n, np.int64)
    queue = np.empty(n, np.int64)  # the hop search's
    tally = np.zeros((4, hops + 1), np.int64)  # the layer counts' (_layer_counts)
    wu = np.zeros(n)
    wv = np.zeros(n)
    nu = np.empty(n)
    nv = np.empty(n)
    nw = np.empty(n if vectorial else 0)  # the weights' sums W_i
    w_self = np.empty(n if vectorial else 0)
    inv = np.empty(n if sequential else 0, np.int64)
    sums = np.empty((NSUM, n if flocking else 0))
    # A flight's noise turns (draw, cos, sin) and the followers' velocities
    # (rows A ... EXACT), for one chunk of drones at a time (cache-sized).
    turns = np.zeros((3, CHUNK if flocking else 0))
    follow = np.empty((NFOLLOW, CHUNK if flocking else 0))
    # By label.
    noisy = noise > 0.0
    draws = np.zeros(n)
    half = 0.5 * noise
    # Angular noise: dtheta uniform on [-eta/2, eta/2]; vectorial: the direction
    # of the random unit vector xi, uniform on [0, 2 pi).
    lo_draw, hi_draw = (0.0, 2.0 * math.pi) if vectorial else (-half, half)
    # Stage parameters. c_rep and c_att go into the pass scaled by the power of
    # two that puts the larger in [0.5, 1) (exact), and the sums are scaled back
    # after: tiny coefficients then neither underflow in the pass nor lose
    # their ratio.
    c_align = r_align = 0.0
    v_max = speed
    radio_reach = radius
    e_f = 0
    forces = (0.0, 0.0, 0.0, 0.0)
    # A sequential sweep must also find drones that moved earlier in the sweep.
    reach = radius + speed if sequential else radius
    if flocking:
        c_align, r_align, c_rep, r_rep, c_att, r_att, v_max = (
            coefficients[0], coefficients[1], coefficients[2], coefficients[3],
            coefficients[4], coefficients[5], coefficients[6],
        )  # fmt: skip
        reach = max(radius, r_align, r_att, safety)
        radio_reach = max(radius, r_align, r_att)
        e_f = math.frexp(max(c_rep, c_att))[1]
        forces = (r_rep, r_att, math.ldexp(c_rep, -e_f) / r_rep,
                  math.ldexp(c_att, -e_f) / (r_att - r_rep))  # fmt: skip
    ra2 = r_align * r_align
    scale_back = math.ldexp(1.0, e_f)  # (|e_f| <= 333: exact, and x * 2^e_f == ldexp(x, e_f))
    reach2 = reach * reach
    s2 = safety * safety
    best2 = math.inf  # the smallest squared distance of a pair within reach so far
    close_pairs = 0.0
    hits = 0.0
    self_close = 1.0 if s2 > 0.0 else 0.0  # each drone is "closer than safety" to itself
    ref_u = math.cos(reference)
    ref_v = math.sin(reference)
    stop_on_deg = not math.isnan(threshold)
    record_deg = deg_out.shape[0] > 0
    record_phi = phi_out.shape[0] > 0
    distance_sum = np.zeros(m_obs)
    for mo in range(m_obs):
        closest[mo] = math.inf
    p_count = wp.shape[0]
    lead = -1
    for i in range(n):
        if informed[i]:
            lead = i
            break
    # A constant heading's path is the line through the informed drone's
    # start, or with no informed drone through the flock's starting centroid.
    x_start = x[lead] if lead >= 0 else (np.mean(x) if n else 0.0)
    y_start = y[lead] if lead >= 0 else (np.mean(y) if n else 0.0)
    streak = 0
    k_first = 0
    k_con = -1
    k = 0
    while True:
        # 1. Cells.
        grid = grid_shape(st[X], st[Y], box, reach)
        mx, my = grid[0], grid[1]
        brute = is_small_box(mx, box)
        if not brute:
            if start.shape[0] < mx * my + 1:
                start = np.empty(mx * my + 1, np.int64)
            resort(st, kn, ids, grid, cell, start, st_to, kn_to, ids_to)
            st, st_to = st_to, st
            kn, kn_to = kn_to, kn
            ids, ids_to = ids_to, ids
        px = st[X]
        py = st[Y]
        u = st[U]
        v = st[V]
        # Faults: the drones failed by step k.
        if faults:
            n_gone = 0
            for p in range(n):
                g = fail_at[ids[p]] <= k
                gone[p] = g
                if g:
                    n_gone += 1
        masked = n_gone > 0
        # 2. Scenario flags and regulation.
        if m_obs > 0:
            distance_sum[:] = 0.0
            for p in range(n):
                best = math.inf
                detects[p] = False
                for mo in range(m_obs):
                    d = signed_distance(ob_kind[mo], ob_geom[mo], px[p], py[p])
                    closest[mo] = min(closest[mo], d)
                    distance_sum[mo] += d
                    if d <= ob_detect[mo] and d < best:
                        best = d
                        detects[p] = True
                        avoid[p] = avoidance_heading(
                            ob_kind[mo], ob_geom[mo], ob_fixed[mo], px[p], py[p], u[p], v[p]
                        )
                regulated[p] = kn[p] or (regulation and detects[p])
                if masked and gone[p]:  # a failed drone detects nothing and leads nobody
                    detects[p] = False
                    regulated[p] = False
        elif masked:
            for p in range(n):
                regulated[p] = kn[p] and not gone[p]
        alpha = regulated if m_obs > 0 or masked else kn  # the alpha drones of this step
        # 3. Path: the informed drones' demanded headings (docs/model.md section 6.1).
        for p in range(n):
            if not kn[p] or (masked and gone[p]):
                continue
            i = ids[p]
            if p_count == 0:
                dem[p] = demanded[i]
                continue
            w = target[i]
            reach_x = minimum_image(wp[w, 0] - px[p], box)
            if math.hypot(reach_x, minimum_image(wp[w, 1] - py[p], box)) <= speed:
                arrivals[i] += 1
                if closed:
                    target[i] = (w + 1) % p_count
                elif w + 1 < p_count:
                    target[i] = w + 1
            w = target[i]
            if not closed and arrivals[i] >= p_count:
                dem[p] = angle(st, p)  # end of an open path: fly on
            else:
                dx = minimum_image(wp[w, 0] - px[p], box)
                dy = minimum_image(wp[w, 1] - py[p], box)
                dem[p] = math.atan2(dy, dx)
        if m_obs > 0:
            for p in range(n):
                if detects[p] and alpha[p]:
                    dem[p] = avoid[p]  # avoidance outranks navigation (eq. 15)
        # 4. Layers (failed drones masked out: no one reaches them).
        src = 0
        if radio:  # each drone's, from the messages it kept (slot src: step k - delay)
            dst = k % slots
            src = (k + 1) % slots if delay > 0 else dst
            settings = (radio_set[1], radio_set[4], radio_set[5], int(radio_set[3]),
                        radio_reach, radius, radio_key[0], hops + 1)  # fmt: skip
            csr, work, sent_k, lost_k, n_alpha = radio_receive(
                st, ids, alpha, gone, ring, src, dst, k, settings, box, csr, work,
                (weights, ra2, forces, sums),
            )  # fmt: skip
            final = ring[5][dst, hops - 1]
            for p in range(n):
                layer[p] = final[ids[p]]
            if record_radio:
                sent_out[k] = sent_k
                lost_out[k] = lost_k
        else:
            if masked:
                for p in range(n):
                    if gone[p]:
                        hold[p] = px[p]
                        px[p] = math.inf
            n_alpha = layers(st, alpha, layer, box, radius, hops, grid, start, brute, runs, queue)
            if masked:
                for p in range(n):
                    if gone[p]:
                        px[p] = hold[p]
        # 5. Measurements of step k.
        deg = 0.0
        if stop_on_deg or record_deg:
            exact = record_deg or k >= max_steps
            deg, phi = consistency(st, alpha, n_alpha, ref_u, ref_v, threshold, exact)
            if record_deg:
                deg_out[k] = deg
            if record_phi:
                phi_out[k] = phi
        elif record_phi:  # the polarisation alone (steady-state runs)
            phi_out[k] = heading_sum(st)[2] / n
        if counts.shape[0] > 0:
            _layer_counts(layer, gone, masked, tally, counts[k])
        if waypoint.shape[0] > 0:
            cxs = 0.0
            cys = 0.0
            for p in range(n):
                cxs += px[p]
                cys += py[p]
            waypoint[k] = target[lead] if lead >= 0 else -1
            track[k] = cross_track(cxs / n, cys / n, wp, closed, path_heading, x_start, y_start)
            for mo in range(m_obs):
                mean_distance[k, mo] = distance_sum[mo] / n
        if every > 0 and k % every == 0:
            row = k // every
            flags = snap_flag.shape[0] > 0
            for p in range(n):
                i = ids[p]
                snap_x[row, i] = px[p]
                snap_y[row, i] = py[p]
                snap_th[row, i] = angle(st, p)
                snap_layer[row, i] = layer[p]
                if flags:
                    snap_flag[row, i] = (1 if kn[p] else 0) + (2 if detects[p] else 0)
        if flocking:
            # Every pair term of the step in one pass: alignment, repulsion,
            # attraction (eq. 16-17), and the closest pairs and collisions.
            if not radio:  # (with radio, the pairs' statistics alone)
                for p in range(n):
                    w = weights[layer[p]]
                    wu[p] = w * u[p]
                    wv[p] = w * v[p]
            if masked:
                for p in range(n):
                    if gone[p]:
                        hold[p] = px[p]
                        px[p] = math.inf
            if radio:  # (the pairs' statistics alone, from positions alone)
                step2, band = pair_stats(st, box, grid, start, brute, reach2, s2,
                                         math.inf if record_sep else best2, sums, band)  # fmt: skip
            else:
                step2 = all_sums(
                    st, wu, wv, box, grid, start, brute, ra2, forces, reach2, s2,
                    math.inf if record_sep else best2, sums,
                )  # fmt: skip
            close, live, same = _pair_counts(sums, gone, masked)
            close_pairs += 0.5 * (close - live * self_close)  # each pair seen from both ends
            if same:  # another drone at the same point
                step2 = 0.0
            best2 = min(best2, step2)
            if masked:
                for p in range(n):
                    if gone[p]:
                        px[p] = hold[p]
                if s2 > 0.0:
                    wreck_pairs_seen += wreck_pairs(st, gone, box, s2, grid, start, brute, runs)
            if record_sep:
                sep_out[k] = math.sqrt(step2)
            if record_coh:
                coh_out[k] = live_cohesion(st, gone, box)
            if record_con:
                con_out[k] = (
                    largest_component(st, gone, box, radius, grid, start, brute, runs, label, queue)
                    / (n - n_gone)
                    if n_gone < n
                    else math.nan
                )
        # 6. Stop.
        if stop_on_deg:
            if deg >= threshold:
                if streak == 0:
                    k_first = k
                streak += 1
                if streak >= patience:
                    k_con = k_first
                    break
            else:
                streak = 0
        finished = False
        if lead >= 0 and p_count > 0 and laps > 0:
            need = 1 + p_count * laps if closed else p_count
            finished = arrivals[lead] >= need
        if k >= max_steps or finished:
            break
        # 7. Noise.
        if noisy:
            for i in range(n):
                draws[i] = rng.uniform(lo_draw, hi_draw)
        if hazard > 0.0:  # each live drone fails at the next step with probability hazard
            for i in range(n):
                if fail_at[i] > k and rng.uniform(0.0, 1.0) < hazard:
                    fail_at[i] = k + 1
        # 8. Velocity.
        if sequential:
            for p in range(n):
                inv[ids[p]] = p
            sequential_sweep(
                st, alpha, inv, layer, (weights, box, radius, speed, include_self),
                (noise_model, noise, draws if noisy else draws[:0], dem), grid, start, brute, runs,
            )  # fmt: skip
            k += 1
            continue
        if not flocking:
            for p in range(n):
                w = weights[layer[p]]
                wu[p] = w * u[p]
                wv[p] = w * v[p]
                if vectorial:
                    w_self[p] = w
            synchronous_sums(st, wu, wv, w_self, box, radius, grid, start, brute, (nu, nv, nw))
            if include_self:
                for p in range(n):
                    nu[p] += wu[p]
                    nv[p] += wv[p]
                    if vectorial:
                        nw[p] += w_self[p]
            if not vectorial:
                normalise(nu, nv, u, v)
            if not vectorial and m_obs == 0:  # the plain Vicsek move, in one tight loop
                for p in range(n):
                    if alpha[p]:
                        draw = draws[ids[p]] if noisy else 0.0
                        a, b, st[TH, p] = alpha_heading(dem[p], noise_model, noise, draw)
                    else:
                        a = nu[p]
                        b = nv[p]
                        if noisy:
                            a, b = turn(a, b, draws[ids[p]])
                        st[TH, p] = math.nan
                    xn = px[p] + speed * a
                    yn = py[p] + speed * b
                    if box > 0.0:
                        xn = wrap_coordinate(xn, box)
                        yn = wrap_coordinate(yn, box)
                    px[p] = xn
                    py[p] = yn
                    u[p] = a
                    v[p] = b
                k += 1
                continue
        cap = min(speed, v_max)
        c0 = 0  # the first drone of the chunk in follow
        # A follower's move needs nothing of stage 9 but the wrap (no dynamics,
        # no obstacle, no failed drone): move_followers then does it.
        plain_move = flocking and not limited and m_obs == 0 and not masked
        for p in range(n):
            if flocking and p % CHUNK == 0:  # the followers of the next chunk, all at once
                c0 = p
                p1 = min(p + CHUNK, n)
                if noisy:
                    for q in range(p, p1):  # (the gather alone: its loads overlap)
                        turns[0, q - p] = draws[ids[q]]
                    for q in range(p1 - p):
                        turns[1, q] = math.cos(turns[0, q])
                        turns[2, q] = math.sin(turns[0, q])
                follower_velocities(sums, u, v, turns, c_align * speed, scale_back, v_max,
                                    follow, p, p1)  # fmt: skip
                if plain_move:
                    move_followers(st, alpha, detects, box, follow, p, p1)
            if plain_move and follow[EXACT, p - c0] == MOVED:  # (moved by move_followers)
                continue
            if masked and gone[p]:  # a failed drone neither moves nor turns
                continue
            # (a flight's draws[ids[p]], or 0.0 without noise, gathered with its chunk)
            draw = turns[0, p - c0] if flocking else (draws[ids[p]] if noisy else 0.0)
            if alpha[p]:  # flies its demanded heading at v0 (capped at v_max)
                a, b, th = alpha_heading(dem[p], noise_model, noise, draw)
                vx = cap * a
                vy = cap * b
            elif not flocking:  # eq. 11-12: the new heading with its noise, at v0
                if vectorial:
                    a, b = noisy_heading(nu[p], nv[p], nw[p], u[p], v[p], noise_model, noise, draw)
                else:  # (the sums are normalised already)
                    a = nu[p]
                    b = nv[p]
                    if draw != 0.0:
                        a, b = turn(a, b, draw)
                th = math.nan
                vx = speed * a
                vy = speed * b
            elif not detects[p] and follow[EXACT, p - c0] != 0.0:  # (the common case, done)
                a = follow[A, p - c0]
                b = follow[B, p - c0]
                vx = follow[VX, p - c0]
                vy = follow[VY, p - c0]
                th = math.nan
            else:  # the cases follower_velocities leaves (in the same arithmetic)
                # Eq. 16: the alignment direction as a unit vector turned by the noise.
                sa = sums[SA, p]
                ca = sums[CA, p]
                if detects[p]:
                    t_al = avoid[p] + draw  # regulation off: avoidance as alignment heading
                    a = math.cos(t_al)
                    b = math.sin(t_al)
                else:
                    if sa == 0.0 and ca == 0.0:
                        a = u[p]
                        b = v[p]
                    else:
                        h = _length(sa, ca)
                        a = ca / h
                        b = sa / h
                    if draw != 0.0:
                        a, b = turn(a, b, draw)
                vx = c_align * speed * a + sums[FX, p] * scale_back
                vy = c_align * speed * b + sums[FY, p] * scale_back
                norm = _length(vx, vy)
                if norm > 0.0:  # (divisions, not 1 / norm: a subnormal norm has no reciprocal)
                    a = vx / norm
                    b = vy / norm
                    if norm > v_max:  # (else the cap's factor is norm / norm = 1 exactly)
                        scale = v_max / norm
                        vx *= scale
                        vy *= scale
                    th = math.nan  # the angle of (a, b), taken when needed
                else:  # no velocity: the heading is kept
                    a = u[p]
                    b = v[p]
                    th = st[TH, p]
            if limited:  # dynamics: the velocity change and the turn of a step bounded
                i = ids[p]
                vx, vy, changed = bounded_velocity(
                    vx, vy, vel_x[i], vel_y[i], u[p], v[p], dv_max, turning, omega_max,
                    cos_om, sin_om,
                )  # fmt: skip
                if changed:
                    norm = math.hypot(vx, vy)
                    if norm > 0.0:
                        a = vx / norm
                        b = vy / norm
                        th = math.nan
                    else:
                        a = u[p]
                        b = v[p]
                        th = st[TH, p]
                vel_x[i] = vx
                vel_y[i] = vy
            # 9. Move (every sum was taken before: the update stays synchronous).
            xn = px[p] + vx
            yn = py[p] + vy
            for mo in range(m_obs):
                if crosses(ob_kind[mo], ob_geom[mo], px[p], py[p], xn, yn):
                    hits += 1.0
            if box > 0.0:
                xn = wrap_coordinate(xn, box)
                yn = wrap_coordinate(yn, box)
            px[p] = xn
            py[p] = yn
            u[p] = a
            v[p] = b
            st[TH, p] = th
        k += 1
    for p in range(n):
        i = ids[p]
        x[i] = st[X, p]
        y[i] = st[Y, p]
        theta[i] = angle(st, p)
    if totals.shape[0] > 0:
        totals[0] = math.sqrt(best2)
        totals[1] = close_pairs
        totals[2] = hits
    wrecks[0] = wreck_pairs_seen
    return k, k_con


@njit(cache=True, nogil=True)
def _layer_counts(layer, gone, masked, tally, row):
    """Add the drones of each layer code (1 ... H + 1) to ``row`` (failed drones: in none).

    Four tallies side by side (by position mod 4): an increment of one count
    then does not wait on the previous one (~5 cycles a drone otherwise, when
    most drones are in the same layer).
    """
    tally[:, :] = 0
    for p in range(layer.shape[0]):
        if not (masked and gone[p]):
            tally[p & 3, layer[p] - 1] += 1
    for c in range(row.shape[0]):
        row[c] += tally[0, c] + tally[1, c] + tally[2, c] + tally[3, c]


@njit(cache=True, nogil=True, fastmath={"reassoc"})
def _pair_counts(sums, gone, masked):
    """The pair statistics of a step: ``(close, live, same)``.

    close: the sum of row ``CLOSE`` over the live drones, live: their number,
    same: whether one has another drone at its point (row ``ZERO`` > 1). The
    rows hold whole numbers, so every order of summation gives the same
    (exact) sum, and it may be vectorised (``reassoc``).
    """
    close = 0.0
    live = 0.0
    same = 0.0
    for p in range(sums.shape[1]):
        on = not (masked and gone[p])
        close += sums[CLOSE, p] if on else 0.0
        live += 1.0 if on else 0.0
        same += 1.0 if on and sums[ZERO, p] > 1.0 else 0.0
    return close, live, same > 0.0


# A length sqrt(a^2 + b^2) is taken as such where the sum of squares is a
# normal float well inside the range (then within a rounding of hypot's, and
# several times faster); otherwise by hypot (tiny or huge squares would
# underflow or overflow).
_SQUARES_LO = 2.0**-960
_SQUARES_HI = 2.0**960


@njit(cache=True, nogil=True)
def _length(a, b):
    """``|(a, b)|``: ``sqrt(a * a + b * b)`` where that cannot underflow or overflow, else hypot."""
    q = a * a + b * b
    if _SQUARES_LO < q < _SQUARES_HI:
        return math.sqrt(q)
    return math.hypot(a, b)


@njit(cache=True, nogil=True, error_model="numpy")
def follower_velocities(sums, u, v, turns, c_speed, scale_back, v_max, out, p0, p1):
    """Eq. 16-19 for drones ``p0:p1`` as followers that detect no obstacle, in one loop.

    The engine's velocity stage for such a drone, in the same operations (so
    bit for bit the same numbers), but for all drones at once: without its
    branches (selects instead) and without numba's zero-division checks
    (``error_model="numpy"``) the loop vectorises, and the square roots and
    divisions of different drones overlap instead of waiting on each other.
    ``sums``: the pair sums (rows ``SA ... FY``) and ``u, v``: the unit
    headings, by sorted position; ``turns``: each drone's noise draw and its
    cosine and sine (all 0: no noise), by position in the chunk (``p - p0``),
    as ``out``; ``c_speed = c_align v0``; ``scale_back``: the power of two
    the repulsion and attraction sums were scaled by. Writes the new unit
    heading and velocity (rows ``A, B, VX, VY``) and ``EXACT``: 0.0 where the
    engine must take the drone itself (a length whose squares could underflow
    or overflow, where hypot is needed, or no velocity at all).
    """
    for p in range(p0, p1):
        k = p - p0
        sa = sums[SA, p]
        ca = sums[CA, p]
        q = sa * sa + ca * ca
        h = math.sqrt(q)
        none = (sa == 0.0) & (ca == 0.0)  # no neighbour: the heading is kept
        a = u[p] if none else ca / h
        b = v[p] if none else sa / h
        cd = turns[1, k]
        sd = turns[2, k]
        turned = turns[0, k] != 0.0
        at = a * cd - b * sd  # (turn's arithmetic)
        bt = a * sd + b * cd
        a = at if turned else a
        b = bt if turned else b
        vx = c_speed * a + sums[FX, p] * scale_back
        vy = c_speed * b + sums[FY, p] * scale_back
        q2 = vx * vx + vy * vy
        norm = math.sqrt(q2)
        exact = (none | ((q > _SQUARES_LO) & (q < _SQUARES_HI))) & (
            (q2 > _SQUARES_LO) & (q2 < _SQUARES_HI)
        )
        scale = v_max / norm
        capped = norm > v_max
        out[A, k] = vx / norm
        out[B, k] = vy / norm
        out[VX, k] = vx * scale if capped else vx
        out[VY, k] = vy * scale if capped else vy
        out[EXACT, k] = 1.0 if exact else 0.0


@njit(cache=True, nogil=True, error_model="numpy")
def move_followers(s, alpha, detects, box, follow, p0, p1):
    """Stage 9 for the followers of ``p0:p1`` that :func:`follower_velocities` did, in one loop.

    A drone that is no alpha drone, detects no obstacle, has ``EXACT`` set,
    and whose move ends inside the box (``[0, box)`` on both axes; anywhere in
    the open plane) moves by its velocity (``follow`` rows ``VX, VY``) and
    takes its new unit heading (rows ``A, B``; its angle NaN: taken when
    needed), exactly as the engine's move would (the wrap leaves such a
    position as it is); its ``EXACT`` becomes ``MOVED``, and the engine's
    loop skips it. The others are left to that loop, untouched. Only for a
    flight without dynamics, obstacles or failed drones. Without branches
    (selects) the loop vectorises.
    """
    lo = 0.0 if box > 0.0 else -math.inf
    hi = box if box > 0.0 else math.inf
    for p in range(p0, p1):
        k = p - p0
        xn = s[X, p] + follow[VX, k]
        yn = s[Y, p] + follow[VY, k]
        done = ((follow[EXACT, k] != 0.0) & (not alpha[p]) & (not detects[p]) & (xn >= lo)
                & (xn < hi) & (yn >= lo) & (yn < hi))  # fmt: skip
        s[X, p] = xn if done else s[X, p]
        s[Y, p] = yn if done else s[Y, p]
        s[U, p] = follow[A, k] if done else s[U, p]
        s[V, p] = follow[B, k] if done else s[V, p]
        s[TH, p] = math.nan if done else s[TH, p]
        follow[EXACT, k] = MOVED if done else follow[EXACT, k]


@njit(cache=True, nogil=True)
def bounded_velocity(vx, vy, ox, oy, hu, hv, dv_max, turning, omega_max, cos_om, sin_om):
    """The desired velocity ``(vx, vy)`` within the dynamics' bounds; ``(vx, vy, changed)``.

    ``(ox, oy)`` is the previous velocity and ``(hu, hv)`` the unit heading
    (the direction the turn is measured from where the previous velocity is
    0). First ``|v - o| <= dv_max``: the velocity moves from ``o`` towards
    the desired one along the straight line, at most ``dv_max``; then a turn
    of more than ``omega_max`` from the previous direction is cut to
    ``omega_max`` (counter-clockwise when exactly opposite), at the same
    speed. Turning back towards ``o`` at the same speed only brings the
    velocity closer to ``o``: both bounds hold.
    """
    changed = False
    ex = vx - ox
    ey = vy - oy
    e = math.hypot(ex, ey)
    if e > dv_max:
        f = dv_max / e
        vx = ox + ex * f
        vy = oy + ey * f
        changed = True
    if turning:
        o = math.hypot(ox, oy)
        ru, rv = (ox / o, oy / o) if o > 0.0 else (hu, hv)
        cr = ru * vy - rv * vx
        dp = ru * vx + rv * vy
        if (cr != 0.0 or dp != 0.0) and abs(math.atan2(cr, dp)) > omega_max:
            sp = math.hypot(vx, vy)
            sw = sin_om if cr >= 0.0 else -sin_om
            vx = sp * (ru * cos_om - rv * sw)
            vy = sp * (ru * sw + rv * cos_om)
            changed = True
    return vx, vy, changed
