"""Traced baffle geometry: where each plate is, as a function of traced parameters.

A baffle's plate is built once on the host (:func:`mpsjax.scene.baffle_sites`) as ``nx`` columns by
``nz`` layers of wall particles.  Its particle count depends only on the config's ``length`` and
``thickness`` (``nx = round(length / l0)``, ``nz = round(thickness / l0)``), which are therefore
static.  Where the plate *is* — its left end ``x_start``, its ``length`` and the ``height`` of its
mid-plane — are traced leaves of :class:`BaffleParams`, so that one compilation serves every value
and ``vmap``/``jvp``/``grad`` act on them:

* each plate particle keeps its along-plate fraction ``u = (i + 1/2) / nx`` and its offset ``dz``
  from the mid-plane (``(k - (nz - 1)/2) l0``); its rest position is
  ``x = x_start + u length``, ``z = height + dz`` (3-D: ``y`` as built).  A traced ``length`` other
  than the config's stretches the columns (spacing ``length / nx``): keep it within a few tenths of
  ``l0`` per column of the config's value, or rebuild with that length (the hidden window, below,
  keeps the config's length too);
* fluid lattice sites in a plate's hidden window are inactive (as
  :func:`mpsjax.scene.overlapped_by_baffle` decides on the host at the config's values): a box of
  whole lattice cells about the plate reaching at least ``l0`` beyond its surface, so it hides the
  same number of sites wherever the plate is.  The fluid volume does not change with the plate's
  position, the result equals a rebuilt scene's, and every value shares one set of array shapes.

The inactive mask is piecewise constant in the parameters (it jumps when the plate crosses a
lattice row): derivatives flow through the plate's particle positions only.
"""
from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .scene import FLUID, INACTIVE


class BaffleParams(NamedTuple):
    """Traced plate placement, one entry per ``[[baffles]]`` table: x_start, length, height: (B,) m."""

    x_start: jnp.ndarray
    length: jnp.ndarray
    height: jnp.ndarray


def params_of(cfg, dtype=jnp.float64) -> BaffleParams:
    """The config's baffle placement as traced arrays (B,), m."""
    vals = [[getattr(b, k) for b in cfg.baffles] for k in BaffleParams._fields]
    return BaffleParams(*(jnp.asarray(np.asarray(v, float), dtype) for v in vals))


def overlapped(x, z, bp: BaffleParams, windows, l0: float):
    """(M,) bool: points (x, z) (M,) m in any plate's hidden window (the scene's test,
    :func:`mpsjax.scene.overlapped_by_baffle`).  windows: (B,) static (Wx, Wz) pairs, m, from
    :func:`mpsjax.scene.hidden_window` (whole lattice cells: a fixed count of sites)."""
    if bp.height.shape[0] == 0:
        return jnp.zeros(x.shape, bool)
    wx = jnp.asarray([w[0] for w in windows], x.dtype)
    wz = jnp.asarray([w[1] for w in windows], x.dtype)
    e = 1e-6 * l0  # as the scene's test: round heights never sit on an edge
    dx = x[:, None] - (bp.x_start + bp.length / 2) - e
    dz = z[:, None] - bp.height - e
    return jnp.any((dx > -wx / 2) & (dx <= wx / 2) & (dz > -wz / 2) & (dz <= wz / 2), axis=1)


def place(kind_base, rest, plate, plate_u, plate_dz, bp: BaffleParams, windows, l0: float):
    """Kinds and rest positions of a scene with its plates at ``bp``.

    kind_base: (N,) int32 kinds with every fluid lattice site FLUID; rest: (N, D) rest positions,
    m (plate rows are overwritten); plate: (N,) int32 baffle index of plate particles, -1 others;
    plate_u, plate_dz: (N,) along-plate fraction and mid-plane offset (m) of plate particles;
    windows: (B,) static (Wx, Wz) hidden windows, m.  Returns (kind (N,) int32, rest (N, D))."""
    if bp.height.shape[0] == 0:
        return kind_base, rest
    b = jnp.maximum(plate, 0)
    on_plate = plate >= 0
    x = bp.x_start[b] + plate_u * bp.length[b]
    z = bp.height[b] + plate_dz
    rest = rest.at[:, 0].set(jnp.where(on_plate, x, rest[:, 0]))
    rest = rest.at[:, -1].set(jnp.where(on_plate, z, rest[:, -1]))
    hidden = (kind_base == FLUID) & overlapped(rest[:, 0], rest[:, -1], bp, windows, l0)
    return jnp.where(hidden, INACTIVE, kind_base).astype(kind_base.dtype), rest
