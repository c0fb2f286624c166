"""What a run will need, checked against what the machine has, before any work.

A run that cannot fit in memory is refused in one line that says how much it
would need, instead of failing with a traceback after minutes of work.
"""

from __future__ import annotations

import contextlib
import math
import os


def available_memory() -> int | None:
    """Bytes of memory available to new allocations now, or None if unknown.

    Linux: ``MemAvailable`` of ``/proc/meminfo``; elsewhere the free physical
    pages that ``os.sysconf`` reports. A limit on the process's address space
    (``ulimit -v``) lowers it to what is left under the limit.
    """
    avail: int | None = None
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        with contextlib.suppress(ValueError, OSError, AttributeError):
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    left = _address_space_left()
    if left is not None:
        avail = left if avail is None else min(avail, left)
    return avail


def _address_space_left() -> int | None:
    """Bytes left under the soft ``RLIMIT_AS`` (None: no limit, or unknown)."""
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft == resource.RLIM_INFINITY:
            return None
        with open("/proc/self/statm", encoding="ascii") as fh:
            used = int(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
        return max(soft - used, 0)
    except (ImportError, OSError, ValueError, IndexError, AttributeError):
        return None


# Local workers (threads or processes) per core at most: more only contend.
WORKERS_PER_CORE = 4


def cap_workers(requested: int | None, jobs: int, unit: str = "trials") -> tuple[int, str]:
    """Workers for ``jobs`` jobs, and a note when fewer than ``requested`` are used.

    At most one per job and WORKERS_PER_CORE per core; ``None`` asks for one
    per core.

    >>> cap_workers(1000, 5000)[1].startswith("workers capped at")
    True
    >>> cap_workers(4, 2, "chunks to run")
    (2, 'workers capped at 2 (chunks to run)')
    """
    cores = os.cpu_count() or 1
    count = min(cores if requested is None else requested, WORKERS_PER_CORE * cores)
    note = ""
    if requested is not None and count < requested:
        note = f"workers capped at {count} ({WORKERS_PER_CORE} x {cores} cores)"
    if jobs < count:
        count = max(1, jobs)
        if requested is not None and count < requested:
            note = f"workers capped at {count} ({unit})"
    return count, note


def size_text(n: float) -> str:
    """``n`` bytes in binary units: ``size_text(3 * 2**30)`` is ``'3.0 GiB'``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError  # pragma: no cover


ALWAYS_ALLOWED = 256 * 2**20


def check_memory(what: str, needed: float) -> None:
    """Refuse a run whose estimated memory ``needed`` (bytes) exceeds what is available.

    Runs that need at most 256 MiB always pass.

    ``what`` names the run and the options that size it, e.g. ``"trials = 10^12"``.
    """
    # A small run is never refused (nor is the memory looked up for it): the
    # check is for sizes that cannot fit, not for a moment when other
    # programs hold the memory.
    if needed <= ALWAYS_ALLOWED:
        return
    avail = available_memory()
    if avail is not None and needed > avail:
        raise ValueError(
            f"memory: {what} needs about {size_text(needed)}, more than the "
            f"{size_text(avail)} available"
        )


# Bytes the compiled kernels hold per drone while a trial runs (state, its
# sorted copy, weights, sums, noise draws, layers: measured about 185 for
# alignment at N = 2e6), with a margin; flights keep a few more per drone.
KERNEL_BYTES_PER_DRONE = 256
FLIGHT_BYTES_PER_DRONE = 384
# A finished trial's Python objects (result, state and arrays), besides their data.
TRIAL_OVERHEAD = 4096


def grid_cells(agents: int, box: float, cell_min: float, dim: int = 2) -> float:
    """Upper bound on the cells of the kernels' cell list (see ``kernels.grid``;
    ``dim`` 3: the cubes of ``kernels.space3d``)."""
    root = math.sqrt if dim == 2 else math.cbrt
    if box > 0.0:
        side = min(box / cell_min, root(max(64 * agents, 1 << 16)))
        return float(max(int(side), 1)) ** dim
    return (root(4.0 * agents) + 2.0) ** dim


# Bytes per drone of one snapshot: kept (x, y, heading: 8 each, layer, flag; in
# 3D x, y, z and the unit heading ex, ey, ez: 8 each, layer), with a margin,
# and the kernel's snapshot buffers while a trial runs.
SNAPSHOT_BYTES = {2: (34.0, 16.0), 3: (57.0, 49.0)}


def run_bytes(
    agents: int,
    trials: int,
    workers: int,
    *,
    kept_per_trial: float,
    working_per_drone: float,
    cells: float,
    frames: int,
    dim: int = 2,
) -> float:
    """Bytes a batch of trials needs at most.

    Every trial keeps ``kept_per_trial`` bytes plus its snapshots (``frames``
    of ``agents`` drones: positions, heading, layer, flag; in 3D positions
    and unit headings (N, 3) and layer, :data:`SNAPSHOT_BYTES`); each of the
    ``min(workers, trials)`` trials in flight also holds the kernel's working
    memory and its snapshot buffers.

    >>> run_bytes(1000, 1, 1, kept_per_trial=0.0, working_per_drone=0.0, cells=0.0,
    ...           frames=10, dim=3) - run_bytes(1000, 1, 1, kept_per_trial=0.0,
    ...           working_per_drone=0.0, cells=0.0, frames=10)
    560000.0
    """
    kept, buffers = SNAPSHOT_BYTES[dim]
    in_flight = min(workers, trials)
    snapshot = frames * agents * kept
    working = agents * working_per_drone + cells * 8.0 + frames * agents * buffers
    return trials * (TRIAL_OVERHEAD + kept_per_trial + snapshot) + in_flight * working
