"""Plain, obviously-correct numpy versions of the model, to test the kernels against.

Everything is O(N^2) and written as close to the paper's equations as numpy
allows; nothing here is fast or clever on purpose.
"""

from __future__ import annotations

import numpy as np

ALPHA, BETA, GAMMA = 1, 2, 3


def wrap_angle(t: np.ndarray) -> np.ndarray:
    """Wrap to (-pi, pi]; values already there are left untouched."""
    t = np.asarray(t, dtype=float)
    inside = (t > -np.pi) & (t <= np.pi)
    w = np.pi - np.mod(np.pi - t, 2 * np.pi)
    w = np.where(w <= -np.pi, w + 2 * np.pi, w)
    return np.where(inside, t, w)


def displacements(x: np.ndarray, y: np.ndarray, box: float) -> tuple[np.ndarray, np.ndarray]:
    """dx[i, j] = x_j - x_i (minimum image when box > 0)."""
    dx = x[None, :] - x[:, None]
    dy = y[None, :] - y[:, None]
    if box > 0:
        dx = np.where(dx > box / 2, dx - box, np.where(dx < -box / 2, dx + box, dx))
        dy = np.where(dy > box / 2, dy - box, np.where(dy < -box / 2, dy + box, dy))
    return dx, dy


def adjacency(x: np.ndarray, y: np.ndarray, box: float, radius: float) -> np.ndarray:
    """Eq. 4: a_ij = 1 when 0 < |x_j - x_i| <= r."""
    dx, dy = displacements(x, y, box)
    d2 = dx * dx + dy * dy
    return (d2 > 0) & (d2 <= radius * radius)


def layers(
    x: np.ndarray, y: np.ndarray, alpha: np.ndarray, box: float, radius: float
) -> np.ndarray:
    """Eq. 7-8."""
    a = adjacency(x, y, box, radius)
    beta = ~alpha & a[:, alpha].any(axis=1)
    return np.where(alpha, ALPHA, np.where(beta, BETA, GAMMA))


def heading_step(
    x: np.ndarray,
    y: np.ndarray,
    theta: np.ndarray,
    alpha: np.ndarray,
    demanded: np.ndarray,
    box: float,
    radius: float,
    weights: tuple[float, float, float],
    dtheta: np.ndarray,
) -> np.ndarray:
    """Eq. 11-12 with the no-neighbour rule; returns theta(k+1)."""
    a = adjacency(x, y, box, radius)
    layer = layers(x, y, alpha, box, radius)
    c = np.array([0.0, *weights])[layer]
    s_sum = (a * (c * np.sin(theta))[None, :]).sum(axis=1)
    c_sum = (a * (c * np.cos(theta))[None, :]).sum(axis=1)
    lone = (s_sum == 0) & (c_sum == 0)
    new = np.where(alpha, demanded, np.where(lone, theta, np.arctan2(s_sum, c_sum)))
    return wrap_angle(new + dtheta)


def wrap_position(x: np.ndarray, box: float) -> np.ndarray:
    if box <= 0:
        return x
    w = np.mod(x, box)
    return np.where(w >= box, 0.0, w)


def synchronous_step(x, y, theta, alpha, demanded, box, radius, speed, weights, dtheta):
    """One step of eq. 11 then eq. 2-3; returns (x, y, theta) at k+1."""
    new = heading_step(x, y, theta, alpha, demanded, box, radius, weights, dtheta)
    return (
        wrap_position(x + speed * np.cos(new), box),
        wrap_position(y + speed * np.sin(new), box),
        new,
    )


def sequential_step(x, y, theta, alpha, demanded, box, radius, speed, weights, dtheta):
    """Algorithm 1 literally: drone i sees the new state of drones j < i.

    Layers (weights) are those of step k.
    """
    x = x.copy()
    y = y.copy()
    theta = theta.copy()
    layer = layers(x, y, alpha, box, radius)
    c = np.array([0.0, *weights])[layer]
    for i in range(x.shape[0]):
        if alpha[i]:
            t = demanded[i]
        else:
            dx, dy = displacements(x, y, box)
            d2 = dx[i] ** 2 + dy[i] ** 2
            nb = (d2 > 0) & (d2 <= radius * radius)
            s_sum = (c * np.sin(theta))[nb].sum()
            c_sum = (c * np.cos(theta))[nb].sum()
            t = theta[i] if (s_sum == 0 and c_sum == 0) else np.arctan2(s_sum, c_sum)
        theta[i] = wrap_angle(t + dtheta[i])
        x[i] = wrap_position(x[i] + speed * np.cos(theta[i]), box)
        y[i] = wrap_position(y[i] + speed * np.sin(theta[i]), box)
    return x, y, theta


def _variant_heading(theta, c, s, w, is_alpha, dem, draw, noise_model, eta):
    """One drone's new heading angle under a noise model (docs/physics.md), plainly, and
    its condition number: how much a rounding of the sums (relative to their terms) can
    move it. The angle of a vector v whose components are sums of terms of total size S
    moves by up to ~S / |v| times their relative rounding."""
    cond = 1.0
    if not is_alpha and not (c == 0 and s == 0):
        cond = max(1.0, w / np.hypot(c, s))  # (terms of size k_j, w = sum k_j)
    if noise_model == "angular":
        if is_alpha:
            return wrap_angle(dem + draw), 1.0
        t = theta if (c == 0 and s == 0) else np.arctan2(s, c)
        return wrap_angle(t + draw), cond
    if is_alpha:
        free = np.array([np.cos(dem), np.sin(dem)])
    elif c == 0 and s == 0:
        free = np.array([np.cos(theta), np.sin(theta)])
    else:
        free = np.array([c, s]) / np.hypot(c, s)
    if noise_model == "vectorial" and not is_alpha:
        m = np.array([c, s]) / w if w > 0 else np.array([np.cos(theta), np.sin(theta)])
        cond = 1.0
    else:
        m = free
    z = m + eta * np.array([np.cos(draw), np.sin(draw)])
    if z[0] == 0 and z[1] == 0:
        z = free
    return np.arctan2(z[1], z[0]), cond * max(1.0, (1.0 + eta) / np.hypot(z[0], z[1]))


def variant_sums(x, y, theta, alpha, box, radius, weights, include_self):
    """Sums of eq. 11 (cos, sin) and of the weights, each drone counting itself if asked."""
    a = adjacency(x, y, box, radius)
    if include_self:
        a = a | np.eye(x.shape[0], dtype=bool)
    k = np.array([0.0, *weights])[layers(x, y, alpha, box, radius)]
    return (
        (a * (k * np.cos(theta))[None, :]).sum(axis=1),
        (a * (k * np.sin(theta))[None, :]).sum(axis=1),
        (a * k[None, :]).sum(axis=1),
    )


def variant_step(x, y, theta, alpha, dem, box, radius, speed, weights, draws, variant):
    """One synchronous step of the Vicsek variants: variant = (noise_model, eta, include_self).

    Returns ``x, y, theta`` and the largest condition number of a new heading
    (:func:`_variant_heading`)."""
    noise_model, eta, include_self = variant
    c, s, w = variant_sums(x, y, theta, alpha, box, radius, weights, include_self)
    out = [
        _variant_heading(theta[i], c[i], s[i], w[i], alpha[i], dem[i], draws[i], noise_model, eta)
        for i in range(x.shape[0])
    ]  # fmt: skip
    new = np.array([h for h, _ in out])
    return (wrap_position(x + speed * np.cos(new), box),
            wrap_position(y + speed * np.sin(new), box), new,
            max([1.0] + [k for _, k in out]))  # fmt: skip


def variant_sequential(x, y, theta, alpha, dem, box, radius, speed, weights, draws, variant):
    """Algorithm 1 literally under a variant: drone i sees the new state of drones j < i.

    Returns ``x, y, theta`` and the largest condition number of a new heading."""
    noise_model, eta, include_self = variant
    x, y, theta = x.copy(), y.copy(), theta.copy()
    worst = 1.0
    layer = layers(x, y, alpha, box, radius)
    k = np.array([0.0, *weights])[layer]
    for i in range(x.shape[0]):
        dx, dy = displacements(x, y, box)
        d2 = dx[i] ** 2 + dy[i] ** 2
        nb = (d2 > 0) & (d2 <= radius * radius)
        if include_self:
            nb[i] = True
        c = (k * np.cos(theta))[nb].sum()
        s = (k * np.sin(theta))[nb].sum()
        theta[i], cond = _variant_heading(
            theta[i], c, s, k[nb].sum(), alpha[i], dem[i], draws[i], noise_model, eta
        )
        worst = max(worst, cond)
        x[i] = wrap_position(x[i] + speed * np.cos(theta[i]), box)
        y[i] = wrap_position(y[i] + speed * np.sin(theta[i]), box)
    return x, y, theta, worst


def consistency_degree(theta: np.ndarray, alpha: np.ndarray, reference: float | None) -> float:
    """Eq. 20-22; reference None: the circular mean (VEM). Alpha drones left out."""
    if reference is None:
        reference = float(np.arctan2(np.sin(theta).sum(), np.cos(theta).sum()))
    free = ~alpha
    if not free.any():
        return 1.0
    dev = np.abs(wrap_angle(theta[free] - reference)).sum()
    return float((np.pi - dev / free.sum()) / np.pi)


def polarisation(theta: np.ndarray) -> float:
    return float(np.hypot(np.cos(theta).sum(), np.sin(theta).sum()) / theta.shape[0])


def flocking_step(
    x,
    y,
    theta,
    knows,
    detects,
    avoid,
    demanded,
    box,
    radius,
    speed,
    weights,
    coefficients,
    regulation,
    dtheta,
):
    """One step of the flocking algorithm (docs/model.md section 5.2, eq. 16-19), O(N^2).

    ``detects`` and ``avoid`` are each drone's obstacle detection and
    avoidance heading; ``demanded`` the path heading of the drones that know
    the path. Returns (x, y, theta) at k+1.
    """
    c_align, r_align, c_rep, r_rep, c_att, r_att, v_max = coefficients
    alpha = knows | (detects if regulation else False)
    demanded = np.where(detects, avoid, demanded)
    layer = layers(x, y, alpha, box, radius)
    c = np.array([0.0, *weights])[layer]
    dx, dy = displacements(x, y, box)  # x_j - x_i
    d = np.hypot(dx, dy)
    seen = (d > 0) & (d <= r_align)
    s_sum = (seen * (c * np.sin(theta))[None, :]).sum(axis=1)
    c_sum = (seen * (c * np.cos(theta))[None, :]).sum(axis=1)
    lone = (s_sum == 0) & (c_sum == 0)
    t_align = np.where(lone, theta, np.arctan2(s_sum, c_sum))
    t_align = np.where(detects & ~alpha, avoid, t_align)
    t_align = wrap_angle(t_align + dtheta)
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = np.where(d > 0, -dx / d, 0.0)  # x_ij / d_ij, pointing from j to i
        uy = np.where(d > 0, -dy / d, 0.0)
    rep = (d > 0) & (d <= r_rep)
    att = (d > r_rep) & (d <= r_att)
    f_rep = np.where(rep, (r_rep - d) / r_rep, 0.0)
    f_att = np.where(att, (r_rep - d) / (r_att - r_rep), 0.0)
    vx = (
        c_align * speed * np.cos(t_align)
        + c_rep * (f_rep * ux).sum(1)
        + c_att * (f_att * ux).sum(1)
    )
    vy = (
        c_align * speed * np.sin(t_align)
        + c_rep * (f_rep * uy).sum(1)
        + c_att * (f_att * uy).sum(1)
    )
    norm = np.hypot(vx, vy)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(norm > 0, np.minimum(norm, v_max) / norm, 0.0)
    vx, vy = vx * scale, vy * scale
    new = np.where(norm > 0, np.arctan2(vy, vx), theta)
    t_alpha = wrap_angle(demanded + dtheta)
    cap = min(speed, v_max)
    vx = np.where(alpha, cap * np.cos(t_alpha), vx)
    vy = np.where(alpha, cap * np.sin(t_alpha), vy)
    new = np.where(alpha, t_alpha, new)
    return wrap_position(x + vx, box), wrap_position(y + vy, box), new


# ---------------------------------------------------------------------------
# Flights: initial state, paths, obstacles and measurements (docs/model.md
# sections 6-8). Paths and obstacles are read from their public attributes
# (Waypoints.points/closed, ConstantHeading.heading, HalfPlane.point/normal,
# Disc.center/radius, Segment.a/b, detection, heading), never from the
# kernel's encoding.


def initial_flight_state(n, informed, region, informed_start, start_heading, rng):
    """Section 8.2: x then y of every drone uniform in ``region``, then the headings
    (uniform on [0, 2 pi), none drawn when ``start_heading`` is set); then the
    informed drones 0 .. informed-1 are put at ``informed_start``."""
    x0, y0, x1, y1 = region
    x = rng.uniform(x0, x1, n)
    y = rng.uniform(y0, y1, n)
    if start_heading is None:
        theta = wrap_angle(rng.uniform(0.0, 2 * np.pi, n))
    else:
        theta = np.full(n, float(wrap_angle(np.array(start_heading))))
    x[:informed] = informed_start[0]
    y[:informed] = informed_start[1]
    return x, y, theta


def minimum_image_vector(dx, dy, box):
    """A displacement brought into [-L/2, L/2] on each axis (unchanged when box = 0)."""
    dx = np.asarray(dx, dtype=float)
    dy = np.asarray(dy, dtype=float)
    if box > 0:
        dx = np.where(dx > box / 2, dx - box, np.where(dx < -box / 2, dx + box, dx))
        dy = np.where(dy > box / 2, dy - box, np.where(dy < -box / 2, dy + box, dy))
    return dx, dy


class PathFollower:
    """Section 6.1 for the drones that know the path, one step at a time.

    Each informed drone has its own current waypoint (``target``) and count
    of ``arrivals``. At every step it first advances when it is within one
    step of its waypoint (distance <= v0; a closed path loops, an open one
    stays at its last waypoint), then steers straight at it; once an open
    path's last waypoint is reached it keeps flying its current heading.
    Distances to waypoints are minimum-image in the periodic box (section 1).
    """

    def __init__(self, path, knows, speed, box=0.0):
        self.knows = np.asarray(knows, dtype=bool)
        self.speed = float(speed)
        self.box = float(box)
        n = self.knows.shape[0]
        self.target = np.zeros(n, dtype=np.int64)
        self.arrivals = np.zeros(n, dtype=np.int64)
        if hasattr(path, "points"):
            self.points = np.array(path.points, dtype=float).reshape(-1, 2)
            self.closed = bool(path.closed)
            self.heading = None
        else:
            self.points = None
            self.closed = False
            self.heading = float(path.heading)

    def _to(self, w, x, y):
        dx, dy = minimum_image_vector(self.points[w, 0] - x, self.points[w, 1] - y, self.box)
        return float(dx), float(dy)

    def demanded(self, x, y, theta):
        """Advance, then the path heading of every informed drone (0 for the others)."""
        out = np.zeros(self.knows.shape[0])
        if self.points is None:
            out[self.knows] = self.heading
            return out
        p = self.points.shape[0]
        for i in np.flatnonzero(self.knows):
            w = int(self.target[i])
            if np.hypot(*self._to(w, x[i], y[i])) <= self.speed:
                self.arrivals[i] += 1
                if self.closed:
                    self.target[i] = (w + 1) % p
                elif w + 1 < p:
                    self.target[i] = w + 1
            if not self.closed and self.arrivals[i] >= p:
                out[i] = theta[i]  # the end of an open path: fly on
            else:
                dx, dy = self._to(int(self.target[i]), x[i], y[i])
                out[i] = np.arctan2(dy, dx)
        return out

    def finished(self, laps, lead):
        """Section 6.1's stopping rule for the first informed drone ``lead``."""
        if self.points is None or laps <= 0 or lead < 0:
            return False
        p = self.points.shape[0]
        need = 1 + p * laps if self.closed else p
        return bool(self.arrivals[lead] >= need)


def flight_cross_track(cx, cy, path, start):
    """Section 7.5: the centroid's distance to the nearest leg of a waypoint path,
    or to the line along a constant heading through ``start``."""
    if not hasattr(path, "points"):
        t = path.heading
        return abs((cx - start[0]) * np.sin(t) - (cy - start[1]) * np.cos(t))
    pts = np.array(path.points, dtype=float).reshape(-1, 2)
    if pts.shape[0] == 1:
        return float(np.hypot(cx - pts[0, 0], cy - pts[0, 1]))
    ends = np.roll(pts, -1, axis=0) if path.closed else pts[1:]
    starts = pts if path.closed else pts[:-1]
    best = np.inf
    for a, b in zip(starts, ends, strict=True):
        e = b - a
        den = e @ e  # a leg of length 0 is a point
        t = 0.0 if den == 0 else np.clip(((cx - a[0]) * e[0] + (cy - a[1]) * e[1]) / den, 0, 1)
        best = min(best, float(np.hypot(cx - a[0] - t * e[0], cy - a[1] - t * e[1])))
    return best


def _obstacle_kind(o):
    if hasattr(o, "normal"):
        return "half_plane"
    if hasattr(o, "center"):
        return "disc"
    return "segment"


def signed_distance(o, x, y):
    """Section 6.2: distance to the boundary, positive in free space, negative inside."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    kind = _obstacle_kind(o)
    if kind == "half_plane":
        (px, py), (nx, ny) = o.point, o.normal
        return (x - px) * nx + (y - py) * ny
    if kind == "disc":
        return np.hypot(x - o.center[0], y - o.center[1]) - o.radius
    (ax, ay), (bx, by) = o.a, o.b
    ex, ey = bx - ax, by - ay
    t = np.clip(((x - ax) * ex + (y - ay) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
    return np.hypot(x - ax - t * ex, y - ay - t * ey)


def boundary_tangent(o, x, y):
    """A unit vector along the boundary at the point nearest (x, y), counter-clockwise
    (the normal turned by +pi/2; for a segment, from a to b)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    kind = _obstacle_kind(o)
    if kind == "half_plane":
        nx, ny = o.normal
        return np.full(x.shape, -ny), np.full(x.shape, nx)
    if kind == "disc":
        rx, ry = x - o.center[0], y - o.center[1]
        norm = np.hypot(rx, ry)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(norm > 0, -ry / norm, 1.0), np.where(norm > 0, rx / norm, 0.0)
    e = np.subtract(o.b, o.a)
    e = e / np.hypot(*e)
    return np.full(x.shape, e[0]), np.full(x.shape, e[1])


def avoidance_heading(o, x, y, theta):
    """Section 6.2: the fixed heading, or along the boundary in the sense closer to
    the drone's heading theta (counter-clockwise on a tie)."""
    x = np.asarray(x, dtype=float)
    if o.heading is not None:
        return np.full(x.shape, float(o.heading))
    tx, ty = boundary_tangent(o, x, y)
    flip = tx * np.cos(theta) + ty * np.sin(theta) < 0
    return np.arctan2(np.where(flip, -ty, ty), np.where(flip, -tx, tx))


def obstacle_flags(obstacles, x, y, theta):
    """Detection and avoidance heading of every drone (section 6.2).

    Returns ``(detects, avoid, distances)``: a drone detects an obstacle when
    its signed distance is <= the detection radius; of those in range, the
    nearest (the first on a tie) gives the avoidance heading. ``distances`` is
    (M, N).
    """
    n = np.asarray(x).shape[0]
    dist = np.array([signed_distance(o, x, y) for o in obstacles]).reshape(len(obstacles), n)
    detects = np.zeros(n, dtype=bool)
    avoid = np.zeros(n)
    best = np.full(n, np.inf)
    for m, o in enumerate(obstacles):
        take = (dist[m] <= o.detection) & (dist[m] < best)
        avoid = np.where(take, avoidance_heading(o, x, y, theta), avoid)
        best = np.where(take, dist[m], best)
        detects |= take
    return detects, avoid, dist


def move_collides(o, x0, y0, x1, y1):
    """Section 7.6: the move (x0, y0) -> (x1, y1) ends inside the obstacle or, for a
    segment, properly crosses it."""
    if _obstacle_kind(o) != "segment":
        return signed_distance(o, x1, y1) < 0

    def orient(px, py, qx, qy, rx, ry):
        return (qx - px) * (ry - py) - (qy - py) * (rx - px)

    (ax, ay), (bx, by) = o.a, o.b
    sides = orient(ax, ay, bx, by, x0, y0) * orient(ax, ay, bx, by, x1, y1)
    ends = orient(x0, y0, x1, y1, ax, ay) * orient(x0, y0, x1, y1, bx, by)
    return (sides < 0) & (ends < 0)


def pair_distances_squared(x, y, box):
    """d_ij^2 of every unordered pair i < j (minimum image when box > 0)."""
    dx, dy = displacements(np.asarray(x, dtype=float), np.asarray(y, dtype=float), box)
    i, j = np.triu_indices(np.asarray(x).shape[0], k=1)
    return dx[i, j] * dx[i, j] + dy[i, j] * dy[i, j]


def component(x, y, box, radius, roots):
    """Section 7.5: the drones connected to any of ``roots`` by links 0 < d <= r."""
    a = adjacency(np.asarray(x, dtype=float), np.asarray(y, dtype=float), box, radius)
    seen = np.asarray(roots, dtype=bool).copy()
    frontier = seen.copy()
    while frontier.any():
        reached = a[frontier].any(axis=0) & ~seen
        seen |= reached
        frontier = reached
    return seen


def replay_flight(positions, headings, params, scenario, rng):
    """Replay a recorded flight (every step recorded) one step at a time.

    ``positions`` (S, N, 2) and ``headings`` (S, N) are the recorded steps
    0 .. S-1; ``params`` and ``scenario`` are read by attribute (a
    FlockingParams and a Scenario); ``rng`` must stand just after the initial
    state's draws. From the recorded state at every step k this computes what
    step k measures (flags, layers, counts, waypoint, cross-track, obstacle
    distances, pairs) and, with the noise drawn in label order, the oracle's
    prediction of step k+1 (:func:`flocking_step`). It stops where the flight
    must stop (``stop``), or at the end of the recording (``stop`` None).
    """
    n = params.agents
    box = float(params.box or 0.0)
    knows = np.arange(n) < params.informed
    obstacles = tuple(scenario.obstacles)
    m = len(obstacles)
    follower = PathFollower(scenario.path, knows, params.speed, box)
    weights = (params.k_alpha, params.k_beta, params.k_gamma)
    coefficients = (params.c_align, params.alignment_radius, params.c_rep, params.r_rep,
                    params.c_att, params.r_att, params.v_max)  # fmt: skip
    reach = max(params.radius, params.alignment_radius, params.r_att, scenario.safety)
    lead = 0 if params.informed > 0 else -1
    x0, y0 = positions[0, :, 0], positions[0, :, 1]
    start = (x0[lead], y0[lead]) if lead >= 0 else (x0.mean(), y0.mean())
    out = {
        "flags": [], "layers": [], "counts": [], "waypoint": [], "cross_track": [],
        "obstacle_distance": [], "predicted": [], "detecting_followers": 0,
        "closest": np.full(m, np.inf), "obstacle_collisions": 0, "drone_collisions": 0,
        "collisions_by_obstacle": np.zeros(m, dtype=np.int64),
        "min_distance": np.inf, "targets": [], "arrivals_by_step": [], "arrivals": None,
        "stop": None,
    }  # fmt: skip
    for k in range(positions.shape[0]):
        x, y, theta = positions[k, :, 0], positions[k, :, 1], headings[k]
        detects, avoid, dist = obstacle_flags(obstacles, x, y, theta)
        demanded = follower.demanded(x, y, theta)
        alpha = knows | (detects & params.regulation)
        layer = layers(x, y, alpha, box, params.radius)
        out["flags"].append(knows.astype(int) + 2 * detects)
        out["layers"].append(layer)
        out["counts"].append(np.bincount(layer, minlength=4)[1:])
        out["waypoint"].append(int(follower.target[lead]) if lead >= 0 else -1)
        out["targets"].append(follower.target.copy())
        out["arrivals_by_step"].append(follower.arrivals.copy())
        out["cross_track"].append(flight_cross_track(x.mean(), y.mean(), scenario.path, start))
        out["obstacle_distance"].append(dist.mean(axis=1))
        out["detecting_followers"] += int((detects & ~knows).sum())
        if m:
            out["closest"] = np.minimum(out["closest"], dist.min(axis=1))
        d2 = pair_distances_squared(x, y, box)
        out["drone_collisions"] += int((d2 < scenario.safety * scenario.safety).sum())
        near = d2[d2 <= reach * reach]
        if near.size:
            out["min_distance"] = min(out["min_distance"], float(np.sqrt(near.min())))
        if k >= scenario.max_steps or follower.finished(scenario.laps, lead):
            out["stop"] = k
            break
        if k + 1 == positions.shape[0]:
            break
        eta = params.noise
        dtheta = rng.uniform(-eta / 2, eta / 2, n) if eta > 0 else np.zeros(n)
        out["predicted"].append(
            flocking_step(x, y, theta, knows, detects, avoid, demanded, box, params.radius,
                          params.speed, weights, coefficients, params.regulation, dtheta)
        )  # fmt: skip
        ex, ey = minimum_image_vector(positions[k + 1, :, 0] - x, positions[k + 1, :, 1] - y, box)
        for j, o in enumerate(obstacles):
            out["collisions_by_obstacle"][j] += int(move_collides(o, x, y, x + ex, y + ey).sum())
    out["obstacle_collisions"] = int(out["collisions_by_obstacle"].sum())
    out["arrivals"] = follower.arrivals.copy()
    return out


def rounded_position_error(a, b, box):
    a = np.asarray(a, dtype=float)
    d = np.abs(a - np.asarray(b, dtype=float))
    if box > 0:
        d = np.minimum(d, box - d)
    # Less a few units in the last place of the coordinate, or of the box side for
    # a drone that wrapped round: a coordinate near 1e6 is only known to ~1e-10.
    return np.maximum(d - 4 * np.spacing(np.maximum(np.abs(a), box)), 0.0)


def check_flight(result, params, scenario, tol=1e-10, angle_tol=None):
    """Assert that a FlightResult recorded at every step (``record_every=1``) is the
    oracle's flight: the initial draws, every step predicted from the one before
    (positions to ``tol``, headings to ``angle_tol``, default ``tol``), every
    per-step measurement and every total. Returns the replay
    (:func:`replay_flight`) so that a test can check what its case exercised.
    """
    angle_tol = tol if angle_tol is None else angle_tol
    rec = result.recording
    assert rec is not None and rec.flags is not None
    n = params.agents
    box = float(params.box or 0.0)
    assert rec.positions.shape == (result.steps + 1, n, 2)
    assert (rec.steps == np.arange(result.steps + 1)).all()
    rng = np.random.default_rng(np.random.SeedSequence(result.seed, spawn_key=(result.trial,)))
    x0, y0, th0 = initial_flight_state(
        n, params.informed, scenario.start_region, scenario.informed_start,
        scenario.start_heading, rng,
    )  # fmt: skip
    assert (rec.positions[0, :, 0] == x0).all() and (rec.positions[0, :, 1] == y0).all()
    assert (rec.headings[0] == th0).all()
    out = replay_flight(rec.positions, rec.headings, params, scenario, rng)
    assert out["stop"] == result.steps, (out["stop"], result.steps)
    for k, (px, py, pt) in enumerate(out["predicted"]):
        ex = rounded_position_error(rec.positions[k + 1, :, 0], px, box).max()
        ey = rounded_position_error(rec.positions[k + 1, :, 1], py, box).max()
        et = np.abs(wrap_angle(rec.headings[k + 1] - pt)).max()
        assert max(ex, ey) < tol and et < angle_tol, (k + 1, ex, ey, et)
    series = result.series
    assert (rec.flags == np.array(out["flags"])).all()
    assert (rec.layers == np.array(out["layers"])).all()
    assert (series.layer_counts == np.array(out["counts"])).all()
    assert series.waypoint.tolist() == out["waypoint"]
    # Centroids and mean distances are sums over drones: their rounding grows
    # with the coordinates.
    scale = tol * max(1.0, float(np.abs(rec.positions).max()))
    np.testing.assert_allclose(series.cross_track, out["cross_track"], rtol=0, atol=scale)
    m = len(scenario.obstacles)
    want = np.array(out["obstacle_distance"]).reshape(len(out["obstacle_distance"]), m)
    np.testing.assert_allclose(series.obstacle_distance, want, rtol=0, atol=scale)
    np.testing.assert_allclose(result.closest_approach, out["closest"], rtol=0, atol=scale)
    dis = want[max(0, want.shape[0] - scenario.t_dis) :].mean(axis=0) if m else ()
    np.testing.assert_allclose(result.dis, dis, rtol=0, atol=scale)
    assert result.obstacle_collisions == out["obstacle_collisions"]
    assert result.drone_collisions == out["drone_collisions"]
    if np.isinf(out["min_distance"]):
        assert np.isinf(result.min_distance)
    else:
        assert abs(result.min_distance - out["min_distance"]) < tol
    final = rec.positions[-1]
    assert (result.positions == final).all() and (result.headings == rec.headings[-1]).all()
    knows = np.arange(n) < params.informed
    following = component(final[:, 0], final[:, 1], box, params.radius, knows)
    assert (result.following == following).all()
    assert result.followers == int((following & ~knows).sum())
    return out
