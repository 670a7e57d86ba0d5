"""The MPS weight function and the reference constants of a perfect lattice.

W(r) = re / (0.85 r + 0.15 re) - 1 for 0 <= r < re, else 0 (Zhang & Wan; finite at r = 0,
W(0) = 17/3).  Reference constants come from a square (2-D) or cubic (3-D) lattice of spacing
l0 with full support, never from the scene (docs/method.md, "Kernel and reference constants").
"""
from __future__ import annotations

import itertools
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np


def weight(r, re):
    """Kernel weight. r: distances, m (any shape); re: radius, m. Returns same shape, unitless."""
    return jnp.where(r < re, re / (0.85 * r + 0.15 * re) - 1.0, 0.0)


def weight_derivative(r, re):
    """dW/dr of :func:`weight`, 1/m: -0.85 re / (0.85 r + 0.15 re)^2 inside re, 0 beyond.
    r: distances, m (any shape); re: radius, m."""
    return jnp.where(r < re, -0.85 * re / (0.85 * r + 0.15 * re) ** 2, 0.0)


def _hl(r, re, dim: int, xp):
    """W''(r) + (dim - 3) W'(r) / r inside re, 0 beyond, in array module xp (jnp or np)."""
    q = 0.85 * r + 0.15 * re
    return xp.where(r < re, 2.0 * 0.85**2 * re / q**3 + (dim - 3) * (-0.85 * re / q**2) / r, 0.0)


def hl_weight(r, re, dim: int):
    """Weight of the higher-order Laplacian (Khayyer & Gotoh 2010; 3-D 2012) for the package's
    kernel: W''(r) + (dim - 3) W'(r) / r inside re, 0 beyond, 1/m^2.  r: distances, m (> 0);
    re: radius, m.  (For W = re/r - 1 it is (5 - dim) re / r^3, the paper's form.)"""
    return _hl(r, re, dim, jnp)


def hl_weight_np(r, re, dim: int):
    """NumPy twin of :func:`hl_weight` for host-side set-up (r > 0)."""
    return _hl(np.asarray(r, dtype=float), re, dim, np)


def weight_np(r, re):
    """NumPy twin of :func:`weight` for host-side set-up."""
    r = np.asarray(r, dtype=float)
    return np.where(r < re, re / (0.85 * r + 0.15 * re) - 1.0, 0.0)


def weight_derivative_np(r, re):
    """NumPy twin of :func:`weight_derivative` for host-side set-up."""
    r = np.asarray(r, dtype=float)
    return np.where(r < re, -0.85 * re / (0.85 * r + 0.15 * re) ** 2, 0.0)


class Reference(NamedTuple):
    """Reference constants (python floats, so they are static).

    n0_nd: number density at re_nd; n0_lap: number density at re_lap; lam: lambda of re_lap, m^2;
    f0: |F| of a particle on the flat free surface of a half-space lattice (re_nd), unitless;
    lap_coef: 2D / (n0_lap * lam), 1/m^2;
    n0_hl: sum of :func:`hl_weight` over the lattice at re_lap, 1/m^2; hl_coef: 2D / sum(r^2 hl_weight),
    unitless, so that the higher-order Laplacian c sum_j (phi_j - phi_i) W_hl is exact for |x|^2 on
    the lattice, as lap_coef makes the standard one (solver.laplacian = 'hl');
    proj_coef: D n0_nd / sum_j |W'(r_j)| r_j at re_nd, unitless, so that proj_coef J^T, the
    constraint gradient of solver.laplacian = 'projection', is exact for a linear field on the
    lattice.
    """

    n0_nd: float
    n0_lap: float
    lam: float
    f0: float
    lap_coef: float
    n0_hl: float
    hl_coef: float
    proj_coef: float


def _offsets(dim: int, reach: int) -> np.ndarray:
    """Integer lattice offsets in [-reach, reach]^dim except the origin, (M, dim)."""
    rng = range(-reach, reach + 1)
    pts = np.array([p for p in itertools.product(rng, repeat=dim) if any(p)], dtype=float)
    return pts


def reference(dim: int, l0: float, re_nd: float, re_lap: float) -> Reference:
    """Constants for radii re_nd, re_lap given in units of l0 (e.g. 2.1, 4.0)."""
    reach = int(np.ceil(max(re_nd, re_lap))) + 1
    off = _offsets(dim, reach) * l0
    r = np.linalg.norm(off, axis=1)
    w_nd = weight_np(r, re_nd * l0)
    w_lap = weight_np(r, re_lap * l0)
    n0_nd = float(w_nd.sum())
    n0_lap = float(w_lap.sum())
    lam = float((w_lap * r**2).sum() / w_lap.sum())
    # half space: neighbours with vertical offset <= 0 (the flat free surface of the lattice)
    half = off[:, -1] <= 0
    f = (dim / n0_nd) * ((-off[half]) / r[half, None] * w_nd[half, None]).sum(axis=0)
    f0 = float(np.linalg.norm(f))
    w_hl = hl_weight_np(r, re_lap * l0, dim)
    dw = -weight_derivative_np(r, re_nd * l0)  # |W'|
    return Reference(n0_nd, n0_lap, lam, f0, 2.0 * dim / (n0_lap * lam), float(w_hl.sum()),
                     float(2.0 * dim / (w_hl * r**2).sum()), float(dim * n0_nd / (dw * r).sum()))


def layers_needed(re: float) -> int:
    """Solid layers a radius re (in l0) reaches past a wall face from the first fluid row.

    Fluid rows sit at (k + 1/2) l0 from the face and solid layer k at -(k - 1/2) l0, so the first
    fluid row sees layer k at distance k l0: the layers with k < re.
    """
    return int(np.ceil(re - 1e-9)) - 1
