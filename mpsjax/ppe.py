"""The pressure Poisson equation: matrix-free operator, Jacobi (or multigrid) preconditioner, PCG.

Written as A P = b over all N particles: rows of the unknowns (fluid and wall particles that are
not on the free surface) hold

    (A P)_i = c sum_j W_ij m_j (P_i - u_j P_j) + (rho alpha / dt^2) P_i,   c = 2D / (n0 lambda),

with m_j = 1 for fluid and wall neighbours (Dirichlet surface ones included, P = 0) and u_j = 1
for unknown neighbours; every other row is the identity with b_i = 0, so P_i = 0.  A is
symmetric (W_ij = W_ji) and positive definite once every connected group of unknowns touches a
Dirichlet particle (or alpha > 0).

The solve runs inside ``lax.custom_linear_solve(symmetric=True)``, so derivatives with respect
to b and to anything the operator closes over (positions, through W) come from solving the
adjoint system, not from unrolling CG.  ``jax.scipy.sparse.linalg.cg`` reports neither the
iteration count nor the residual, which every solve here must report, so the PCG loop is ours.
"""
from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from . import neighbors
from .operators import Pairs, constraint_gradient, constraint_rate, gather


class SolveInfo(NamedTuple):
    """iterations: () int32; residual: () float, final ||b - A x|| / ||b|| (0 when b = 0)."""

    iterations: jnp.ndarray
    residual: jnp.ndarray


def operator_weights(pr: Pairs, unknown, solid_or_fluid_j, coef: float, diag_extra, empty_zero=None, n0_lap: float = 0.0):
    """The matrix A of the pressure equation as (off-diagonal weights, diagonal).

    pr: pair geometry; unknown: (N,) bool; solid_or_fluid_j: (N, K) float mask of neighbours that
    enter the Laplacian (fluid and wall, not dummy); coef: 2D/(n0 lambda), 1/m^2;
    diag_extra: () rho alpha / dt^2, 1/m^2 * (kg/m^3 / Pa) scaling.  empty_zero: (N,) bool rows
    whose empty support (space with no particle of any kind: beyond the free surface) counts as
    P = 0 neighbours: their diagonal gains c max(n0_lap - sum_j W_ij over *all* neighbours, 0).
    Dummy neighbours are particles, not empty space: they stay out of both sums (a no-flux
    boundary, as without the option).

    Returns (off (N, K): c W_ij towards unknown neighbours, 0 elsewhere, so that an unknown row is
    (A x)_i = diag_i x_i - sum_j off_ij x_j; diag (N,): 1 on the identity rows of non-unknowns).
    """
    w = pr.w_lap * solid_or_fluid_j
    unk_f = unknown.astype(w.dtype)
    off = coef * w * gather(unk_f, pr.j)
    wsum = jnp.sum(w, axis=1)
    if empty_zero is not None:
        empty = jnp.maximum(n0_lap - jnp.sum(pr.w_lap, axis=1), 0.0)
        wsum = jnp.where(empty_zero, wsum + empty, wsum)
    diag = jnp.where(unknown, coef * wsum + diag_extra, 1.0)
    return off, diag


def matvec_of(j, unknown, off, diag) -> Callable:
    """x -> A x for the weights of :func:`operator_weights` over the neighbour table j (N, K)."""

    def matvec(x):
        return jnp.where(unknown, diag * x - jnp.sum(off * gather(x, j), axis=1), x)

    return matvec


def restrict(rows, j, unknown, off, diag, capacity: int = 0):
    """The system of :func:`operator_weights` on a subset of its rows and, with ``capacity``, on
    its nonzero columns only.

    rows: (R,) int32, the particles that may be unknowns (every other row is an identity row with
    b = 0, P = 0, and no unknown row couples to it); capacity: Kc, the slots kept per row for the
    nonzero off-diagonal weights (0: all K).  Returns (j_r (R, Kc) neighbour indices into the R
    rows, the sentinel R for empty slots; unknown (R,); off (R, Kc); diag (R,); count (R,) int32 the
    nonzero weights per row, above Kc when the capacity overflowed and the system is incomplete):
    the same matrix on R instead of N unknowns and Kc instead of K slots, so that CG loops over the
    fluid and wall particles and their coupled neighbours only."""
    n, r = unknown.shape[0], rows.shape[0]
    to_row = jnp.full((n + 1,), r, jnp.int32).at[rows].set(jnp.arange(r, dtype=jnp.int32))
    j_r, off_r = to_row[j[rows]], off[rows]
    nz = off_r != 0
    count = jnp.sum(nz, axis=1, dtype=jnp.int32)
    if capacity:
        j_r, off_r = neighbors.compact((j_r, off_r), nz, capacity, (r, 0))
    return j_r, unknown[rows], off_r, diag[rows], count


def make_operator(pr: Pairs, unknown, solid_or_fluid_j, coef: float, diag_extra, empty_zero=None, n0_lap: float = 0.0):
    """The matvec x -> A x and its diagonal (arguments as :func:`operator_weights`).
    Returns (matvec, diag (N,))."""
    off, diag = operator_weights(pr, unknown, solid_or_fluid_j, coef, diag_extra, empty_zero, n0_lap)
    return matvec_of(pr.j, unknown, off, diag), diag


def _preconditioner(precond) -> Callable:
    """r -> z: precond is a diagonal (N,) (Jacobi: z = r / diag) or a callable."""
    if callable(precond):
        return precond
    inv_d = 1.0 / precond
    return lambda r: inv_d * r


def pcg(matvec: Callable, b, x0, precond, tol, maxiter: int):
    """Preconditioned conjugate gradients from x0 until ||r|| <= tol ||b||.

    b, x0: (N,); precond: the Jacobi diagonal (N,), or a callable r -> M^-1 r (symmetric positive
    definite, e.g. :func:`mpsjax.multigrid.apply`). Returns (x, SolveInfo).
    """
    psolve = _preconditioner(precond)
    bnorm = jnp.sqrt(jnp.vdot(b, b))
    thresh = (tol * bnorm) ** 2
    # b = 0 (e.g. the tangent of a parameter that does not reach this step: a motion parameter
    # during the relaxed start): x = 0 with no iteration.  From a nonzero warm start the loop
    # would chase ||r|| <= 0 and end in 0/0.
    x0 = jnp.where(bnorm > 0, x0, jnp.zeros_like(x0))
    r0 = b - matvec(x0)
    z0 = psolve(r0)
    rz0 = jnp.vdot(r0, z0)

    def cond(c):
        _, r, _, _, k = c
        return (jnp.vdot(r, r) > thresh) & (k < maxiter)

    def body(c):
        x, r, p, rz, k = c
        ap = matvec(p)
        alpha = rz / jnp.vdot(p, ap)
        x = x + alpha * p
        r = r - alpha * ap
        z = psolve(r)
        rz_new = jnp.vdot(r, z)
        p = z + (rz_new / rz) * p
        return x, r, p, rz_new, k + 1

    x, r, _, _, k = lax.while_loop(cond, body, (x0, r0, z0, rz0, jnp.int32(0)))
    res = jnp.where(bnorm > 0, jnp.sqrt(jnp.vdot(r, r)) / jnp.where(bnorm > 0, bnorm, 1.0), 0.0)
    return x, SolveInfo(k, res)


def solve(matvec: Callable, b, x0, precond, tol, maxiter: int):
    """Solve A x = b (A symmetric positive definite, given by matvec) differentiably.

    x0 is a warm start (not differentiated); precond as :func:`pcg` (a diagonal is held out of
    differentiation here; a callable's data by whoever builds it, as :func:`mpsjax.multigrid.build`
    does: a preconditioner changes how CG converges, not the solution).
    Returns (x (N,), SolveInfo).
    """
    x0 = lax.stop_gradient(x0)
    if not callable(precond):
        precond = lax.stop_gradient(precond)

    def _solve(mv, rhs):
        return pcg(mv, rhs, x0, precond, tol, maxiter)

    return lax.custom_linear_solve(matvec, b, _solve, symmetric=True, has_aux=True)


def dense_matrix(matvec: Callable, n: int, dtype=jnp.float64):
    """The matrix of a matvec, column by column (for tests on small scenes). (n, n)."""
    return jax.vmap(matvec, out_axes=1)(jnp.eye(n, dtype=dtype))



def projection_operator(pr: Pairs, e, unknown, fluid, coef: float, diag_extra):
    """The pressure equation of the exact projection (solver.laplacian = 'projection'): J J^T,
    J = dC/dx the Jacobian of the number-density constraint C_i = n_i / n0 - 1 with respect to
    the fluid particles' positions (:func:`mpsjax.operators.constraint_weights` gives its pair
    vectors e, 1/m).

    J v is the rate of C along the fluid's velocities v (:func:`mpsjax.operators.constraint_rate`)
    and c J^T P the pressure gradient (:func:`mpsjax.operators.constraint_gradient`; coef c =
    Reference.proj_coef makes it exact for a linear P on the lattice), so

        (A P)_i = c (J J^T P)_i + (rho alpha / dt^2) P_i    (unknown rows, 1/m^2 Pa),

    symmetric positive semi-definite by construction, and the correction u = u* - (dt/rho) c J^T P
    is the orthogonal projection (in the fluid's velocities) of u* onto the fields with the rate
    the source asks: its eigenvalues are 0 and 1, it never amplifies a velocity, and its density
    part is a Newton step onto n = n0.  Rows with no fluid particle in reach (J_i = 0) are
    identity rows: P = 0.  unknown, fluid: (N,) bool.

    Returns (matvec (N,) -> (N,), diagonal (N,) for Jacobi, unknown (N,) bool as used).
    """
    fl = fluid.astype(pr.r2.dtype)
    fl_j = gather(fl, pr.j)
    esum = tuple(jnp.sum(ek, axis=1) for ek in e)
    diag_jj = jnp.sum(fl_j * sum(ek * ek for ek in e), axis=1) + fl * sum(s * s for s in esum)  # |row i of J|^2
    unknown = unknown & fluid & (diag_jj > 0)  # one constraint per interior fluid particle: J has full row rank
    diag = jnp.where(unknown, coef * diag_jj + diag_extra, 1.0)

    def matvec(x):
        g = constraint_gradient(pr, e, jnp.where(unknown, x, 0.0))
        return jnp.where(unknown, diag_extra * x + coef * constraint_rate(pr, e, g * fl[:, None]), x)

    return matvec, diag, unknown
