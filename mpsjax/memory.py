"""Memory: the estimate of a step's working set and the check, before compiling, that a run's
states fit in what the device or host has free."""
from __future__ import annotations

import math
import os

import jax

from . import neighbors
from .config import Config, ConfigError


def memory_estimate(n: int, k: int, d: int, itemsize: int, spec: neighbors.NeighborSpec | None = None) -> int:
    """Bytes of a step's working set with n particle slots, neighbour capacity k, dimension d and
    itemsize-byte floats, counted generously: the state (positions, velocities, pressure, the
    (n, k) neighbour list; twice, as the scan's carry in and out), the constants, ~20 (n, k) and
    ~4 (n, k, d) pair arrays the step materialises (kernel weights, distances, offsets, gradient
    and Laplacian terms), ~30 (n, d) per-particle arrays (CG vectors, temporaries) and the cell grid."""
    nk = n * k
    state = 2 * (2 * n * d * itemsize + n * itemsize + nk * 4 + n * 4)
    consts = 2 * n * 4 + n * d * itemsize
    pairs = 20 * nk * itemsize + 4 * nk * d * itemsize + 2 * nk * 4
    particles = 30 * n * d * itemsize
    grid = 2 * 4 * math.prod(spec.n_cells) * spec.cell_capacity if spec is not None else 0
    return int(state + consts + pairs + particles + grid)


def available_memory(limit_gb: float = 0.0) -> tuple[int | None, str]:
    """(bytes, where from) a run may use: ``limit_gb`` GB when > 0; else the free memory of JAX's
    first device when it reports one (GPU: bytes_limit - bytes_in_use); else the host's
    MemAvailable (/proc/meminfo) or available physical pages; (None, ...) when nothing is known."""
    if limit_gb > 0:
        return int(limit_gb * 1e9), "run.memory_limit"
    try:
        ms = jax.devices()[0].memory_stats()
    except Exception:  # some backends do not implement it
        ms = None
    if ms and "bytes_limit" in ms:
        return int(ms["bytes_limit"]) - int(ms.get("bytes_in_use", 0)), f"free memory of {jax.devices()[0].device_kind}"
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024, "host MemAvailable"
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"), "host available pages"
    except (ValueError, OSError, AttributeError):
        return None, "unknown"


def check_memory(cfg: Config, spec: neighbors.NeighborSpec, n: int, d: int, itemsize: int,
                 states: int = 1) -> tuple[int, int | None]:
    """(estimate of one state, available) bytes for n particle slots of dimension d in
    itemsize-byte floats, ``states`` states per device (members, each with its tangents);
    ConfigError (exit code 2) naming run.memory_limit or l0 when they do not fit."""
    est = memory_estimate(n, spec.capacity, d, itemsize, spec)
    avail, source = available_memory(cfg.run.memory_limit)
    if avail is not None and est * states > avail:
        key, val = ("run.memory_limit", cfg.run.memory_limit) if cfg.run.memory_limit > 0 else ("l0", cfg.l0)
        per = f", {states} state(s) per device," if states > 1 else ""
        raise ConfigError(key, val, f"{n} particles x neighbour capacity {spec.capacity} ({d}-D, {cfg.solver.precision}){per} "
                                    f"need an estimated {est * states} bytes ({est * states / 1e9:.3g} GB) but {avail} bytes "
                                    f"({avail / 1e9:.3g} GB) are available ({source}); use a coarser l0, a smaller scene, "
                                    "fewer members per batch, float32, or set run.memory_limit")
    return est, avail
