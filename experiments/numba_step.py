"""A whole-step compiled CPU reference of mpsjax's step: the same scheme as plain numba loops.

    python experiments/numba_step.py [--steps 50] [--rounds 5] [--out experiments/results/numba_step]
    python experiments/numba_step.py --check [--steps 20]

numba is not a dependency of mpsjax (``pip install -e '.[bench]'`` for this script only); without it the
script exits with a message.  The loops are ``@numba.njit`` (single-threaded: no ``parallel``, no
``prange``; no ``fastmath``, so the arithmetic is IEEE like XLA's CPU default), written from
mpsjax/step.py and the modules it calls, and meant to answer one question: how far is the JAX
step from a compiled loop over the same particles, the same neighbour list and the same solve?

Scene and settings: the bundled still water (configs/hydrostatic.toml: 2-D, l0 = 0.01, 4,492
particles of 4,608 rows with the padding; no motion, no baffles) with ``solver.precision =
float64`` and ``solver.cg_preconditioner = jacobi`` (the config asks for float32, and 'auto'
would give multigrid at this size), every other setting the config's or the package default:
dt = 1e-3 s, cg_tol = 1e-6 (the config's), cg_max_iter = 1000, warm start.  ``--set KEY=VALUE``
changes the config; the script refuses a setting the loops do not implement (:func:`unsupported`).
Both sides start from the state that ``mpsjax.bench.warmed`` gives (the relaxed start of 0.2 s,
then ``--warm`` s of the run), the numba side from its arrays as numpy float64, its neighbour
list included.

What the numba step does, stage by stage (mpsjax/step.py's names), and which mpsjax option it is:

1. explicit: u* = u + dt (nu lap u + g), r* = r + dt u* for fluid particles, lap u over the last
   step's list at r^n (re_lap, coefficient 2D/(n0 lambda); every neighbour kind takes part).
2. solids: walls and dummies at their rest positions with zero velocity (motion.kind = 'none').
3. neighbourhood: the Verlet list of mpsjax/neighbors.py, kept while no active particle has moved
   more than skin/2 from where it was built (solver.neighbor_skin = 0.3 l0), else rebuilt at r* on
   the same cell grid (cell edge (re_lap + skin)(1 + 1e-3)), with the same two sections: the
   pairs closer than re_nd + skin first (the short list the re_nd operators read), then the rest
   closer than re_lap + skin, each in the same order (cells in itertools.product order, particles
   by index), so the rows equal mpsjax's (``--check`` compares them).  No explicit-stage collision
   (solver.collision_stage = 'final').
4. surface_stage, on the short list at r*: n*, the surface vector F, div u*, and the flags
   'F_or_nd' for fluid and wall particles (|F| > 0.9 |F|0 or n* < 0.9 n0; n* < 0.5 n0 always);
   the unknowns are the fluid and wall particles off the surface.
5. source: 'mixed' with density_source 'compression': (1 - gamma) (rho/dt) div u*
   - gamma (rho/dt^2) max(n* - n0, 0)/n0, gamma = 0.01.
6. pressure_system: the unknown rows assembled as a CSR matrix over the unknowns only: off-diagonal
   c W_ij (re_lap) towards unknown neighbours, diagonal c sum_j W_ij over fluid and wall
   neighbours (dummies stay out), plus, for fluid rows, c max(n0_lap - sum_j W_ij over all
   neighbours, 0) (solver.laplacian_empty = 'zero'), plus rho alpha/dt^2 (alpha = 0); surface
   values P = 0 (solver.surface_pressure = 'zero').  mpsjax's rows of the non-unknown fluid and
   wall particles (identity rows, b = 0, x = 0) are left out: they add zeros to CG's dot products.
   pressure_solve: Jacobi-preconditioned CG (z = (1/diag) r) from the last pressure on the
   unknowns (solver.cg_warm_start), until r.r <= (tol |b|)^2 or 1000 iterations, x = 0 and no
   iteration when b = 0, the same recursion as mpsjax.ppe.pcg; then P = 0 off the unknowns and
   negative P clamped to 0 (solver.clamp_negative).
7. correction, on the short list at r*: the default gradient, solver.gradient = 'diff'
   ((P_j - P_i)) with solver.gradient_correction = true (the corrective matrix
   C_i = [(1/n0) sum_j W r_ij r_ij^T / r_ij^2]^-1 over fluid neighbours, D I where det(D M_i) <=
   0.05) and solver.wall_pressure_in_gradient = 'excluded' (only fluid neighbours, so the walls
   take no part in the gradient): grad P_i = C_i sum_j (P_j - P_i) W r_ij / r_ij^2 / n0;
   u = u* - (dt/rho) grad P, r = r* + dt (u - u*).
8. regularise: DPC (solver.collision_model = 'dpc', final stage, reach 0.95 l0, lambda = 0.1,
   p_min = 0) on the short list at the corrected positions; the damping of Params (0 in the run);
   particle shifting (solver.shifting = 0.002, at most 0.1 l0 a step, tangential only on the
   surface), whose concentration gradient mpsjax evaluates on the pairs at r* (before the
   correction and the collision moved the particles), as here.
9. observe: only what the comparison needs, the CG iterations and residual, the largest fluid
   speed and whether the list was rebuilt.  Skipped, since the scene's step does not need them to
   advance: probes, gauges, the front, the wall force, the volume, the escape and CFL/speed
   checks; also everything of motion, baffles and the other options' branches.

Where it cannot agree bit for bit: XLA's reductions (the pair sums over a row, CG's dot
products over all rows) add in an order of their own, and mpsjax inverts the 2x2 corrective
matrix by LU (jnp.linalg.inv) where the loop uses the adjugate, so the first step differs by
round-off; CG's iteration count can then differ by one where r.r lands within round-off of the
threshold, and the scheme's switches (the surface flags, DPC's approach test, the clamp, the
compression-only source) let a round-off difference grow over many steps.  ``--check`` measures
it; on 2026-12-22 (the default scene and warm-up): the first step within 5.6e-17 m, 4.5e-16 m/s
and 2.1e-14 rho g d of mpsjax (mpsjax against its own second compilation: 0 m, 9e-17 m/s,
3e-16), 2.2e-16 m after 20 steps, 4.3e-12 m and 1.6e-10 m/s after 100, the CG counts equal in
every one of the 100 steps and the neighbour lists identical (exit status 0 when the first step
agrees to 1e-10 m and 1e-6 rho g d, its CG count is the same and the lists are identical).

Modes:

* default (timing): per step, wall and CPU time (time.process_time: every thread of the process)
  of the numba step (after a warm-up call; its compile time is reported apart) beside mpsjax's
  compiled chunk of ``--steps`` steps on the same state and settings, both from the same state in
  each of ``--rounds`` interleaved rounds, medians; the mean CG iterations per step of both.  A
  Markdown table is printed and written with its CSV to ``--out`` (a stem: .md and .csv).  mpsjax's
  compile time is its chunk's (from the persistent compilation cache when that holds it); its step
  also computes the observables the loops skip (stage 9: a few reductions over the particles).
  Which steps a round times matters to both alike: from the default warm state the first 30 steps
  take 25-34 CG iterations, the later ones 50-64, since from the 31st a fluid particle in the
  corner of the left wall and the free surface (n* drifting down through 0.9 n0, the 'F_or_nd'
  rule's number-density test) flips on and off the surface every 2-4 steps; both sides do the
  same iterations (the CG column).
* ``--check``: ``--steps`` steps of both from the same state, each side on its own (no
  resynchronising): per step the largest difference of positions, velocities, and pressures
  (over rho g d, d the fill depth), both CG iteration counts and rebuild flags, the neighbour
  list of mpsjax.neighbors.build against the loop's at each step's positions, and for the first
  step every stage's output against mpsjax's stage functions.  Written to ``<out>_check``.
"""
from __future__ import annotations

import argparse
import collections
import datetime
import math
import os
import platform
import sys
import time

import numpy as np

import _common

try:
    import numba
except ImportError:  # the script says so in main(); the functions below stay plain Python
    numba = None

_common.setup()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from mpsjax import bench, config, neighbors, scene  # noqa: E402
from mpsjax import step as mps_step  # noqa: E402

FLUID, WALL, DUMMY, INACTIVE = scene.FLUID, scene.WALL, scene.DUMMY, scene.INACTIVE
NUMBA_MISSING = ("numba_step.py needs numba, which is not a dependency of mpsjax: "
                 "pip install -e '.[bench]' (numba, into the environment that has mpsjax)")


def njit(f):
    """numba.njit, single-threaded and without fastmath (a no-op without numba: main() stops first)."""
    return numba.njit(cache=False, fastmath=False, parallel=False, nogil=False)(f) if numba is not None else f


# ----------------------------------------------------------------------------- the loops

# the step's constants (python floats and ints), computed as mpsjax's expressions compute them
StepConstants = collections.namedtuple("StepConstants", [
    "dt", "rho", "nu", "g", "damping", "re_nd", "re_lap", "lap_coef", "n0_nd", "n0_lap", "c_nd",
    "f_thr", "nd_thr", "iso_thr", "src_a", "src_b", "diag_extra", "tol", "maxiter", "warm", "clamp",
    "reach", "lam", "p_min", "shift_c", "shift_max", "det_min",
    "lo0", "lo1", "cell", "nc0", "nc1", "cut2", "near2", "skin_half2"])


@njit
def weight(r, re):
    """mpsjax.kernels.weight: re / (0.85 r + 0.15 re) - 1 for r < re, else 0."""
    if r < re:
        return re / (0.85 * r + 0.15 * re) - 1.0
    return 0.0


@njit
def build_list(pos, kind, c, ks, kf):
    """The neighbour list at pos (N, 2) as mpsjax.neighbors.build makes it: (idx (N, ks + kf) int32,
    sentinel N past each row's entries; sn (N,) short entries, idx[i, :sn]; nn (N,) all entries,
    the far ones at idx[i, sn:nn]; overflow: a section held more than its capacity)."""
    n = pos.shape[0]
    ncell = c.nc0 * c.nc1
    cid = np.full(n, -1, np.int64)
    start = np.zeros(ncell + 1, np.int64)
    hi0, hi1 = c.nc0 - 1.0, c.nc1 - 1.0
    for i in range(n):
        if kind[i] != INACTIVE:
            a = min(max(np.floor((pos[i, 0] - c.lo0) / c.cell), 0.0), hi0)
            b = min(max(np.floor((pos[i, 1] - c.lo1) / c.cell), 0.0), hi1)
            cid[i] = int(a) * c.nc1 + int(b)
            start[cid[i] + 1] += 1
    for q in range(ncell):
        start[q + 1] += start[q]
    fill = start[:ncell].copy()
    order = np.empty(start[ncell], np.int64)
    for i in range(n):  # by index within a cell (a stable sort by cell)
        if cid[i] >= 0:
            order[fill[cid[i]]] = i
            fill[cid[i]] += 1
    idx = np.full((n, ks + kf), n, np.int32)
    sn = np.zeros(n, np.int32)
    nn = np.zeros(n, np.int32)
    far = np.empty(kf, np.int32)
    overflow = False
    for i in range(n):
        if cid[i] < 0:
            continue
        a, b = cid[i] // c.nc1, cid[i] % c.nc1
        xi, yi = pos[i, 0], pos[i, 1]
        s = 0
        f = 0
        for o0 in range(-1, 2):
            a1 = a + o0
            if a1 < 0 or a1 >= c.nc0:
                continue
            for o1 in range(-1, 2):
                b1 = b + o1
                if b1 < 0 or b1 >= c.nc1:
                    continue
                cc = a1 * c.nc1 + b1
                for q in range(start[cc], start[cc + 1]):
                    j = order[q]
                    if j == i:
                        continue
                    dx = pos[j, 0] - xi
                    dy = pos[j, 1] - yi
                    r2 = dx * dx + dy * dy
                    if r2 < c.cut2:
                        if r2 < c.near2:
                            if s < ks:
                                idx[i, s] = j
                            s += 1
                        else:
                            if f < kf:
                                far[f] = j
                            f += 1
        if s > ks or f > kf:
            overflow = True
            s, f = min(s, ks), min(f, kf)
        for q in range(f):
            idx[i, s + q] = far[q]
        sn[i] = s
        nn[i] = s + f
    return idx, sn, nn, overflow


@njit
def explicit(pos, vel, kind, rest, idx, nn, c):
    """Stages 1-2: (u*, r*) (N, 2); fluid from viscosity and gravity over the list at r^n,
    walls and dummies at rest, inactive rows unchanged."""
    n = pos.shape[0]
    us = vel.copy()
    rs = pos.copy()
    for i in range(n):
        k = kind[i]
        if k == FLUID:
            xi, yi, ui, vi = pos[i, 0], pos[i, 1], vel[i, 0], vel[i, 1]
            lx = 0.0
            ly = 0.0
            for q in range(nn[i]):
                j = idx[i, q]
                dx = pos[j, 0] - xi
                dy = pos[j, 1] - yi
                w = weight(math.sqrt(dx * dx + dy * dy), c.re_lap)
                lx += w * (vel[j, 0] - ui)
                ly += w * (vel[j, 1] - vi)
            us[i, 0] = ui + c.dt * (c.nu * (c.lap_coef * lx) + 0.0)
            us[i, 1] = vi + c.dt * (c.nu * (c.lap_coef * ly) - c.g)
            rs[i, 0] = xi + c.dt * us[i, 0]
            rs[i, 1] = yi + c.dt * us[i, 1]
        elif k == WALL or k == DUMMY:
            us[i, 0] = 0.0
            us[i, 1] = 0.0
            rs[i, 0] = rest[i, 0]
            rs[i, 1] = rest[i, 1]
    return us, rs


@njit
def stale(rs, ref, kind, c):
    """mpsjax.neighbors.stale: some active particle moved more than skin/2 since the build."""
    moved = 0.0
    for i in range(rs.shape[0]):
        if kind[i] != INACTIVE:
            dx = rs[i, 0] - ref[i, 0]
            dy = rs[i, 1] - ref[i, 1]
            moved = max(moved, dx * dx + dy * dy)
    return not moved <= c.skin_half2


@njit
def surface(rs, us, kind, idx, sn, c):
    """Stage 4 on the short list at r* (fluid and wall rows; dummies are never unknowns): n*,
    F (N, 2), div u*, the surface flags, the unknowns, and the shifting's sum_j W r_ij / r_ij^2."""
    n = rs.shape[0]
    nd = np.zeros(n)
    fv = np.zeros((n, 2))
    div = np.zeros(n)
    gc = np.zeros((n, 2))
    surf = np.zeros(n, np.bool_)
    unknown = np.zeros(n, np.bool_)
    for i in range(n):
        k = kind[i]
        if k != FLUID and k != WALL:
            continue
        xi, yi, ui, vi = rs[i, 0], rs[i, 1], us[i, 0], us[i, 1]
        s = 0.0
        fx = 0.0
        fy = 0.0
        dv = 0.0
        gx = 0.0
        gy = 0.0
        for q in range(sn[i]):
            j = idx[i, q]
            dx = rs[j, 0] - xi
            dy = rs[j, 1] - yi
            r2 = dx * dx + dy * dy
            r = math.sqrt(r2)
            w = weight(r, c.re_nd)
            s += w
            t = w * (1.0 / r)
            fx += t * dx
            fy += t * dy
            dv += ((us[j, 0] - ui) * dx + (us[j, 1] - vi) * dy) / r2 * w
            t = w / r2
            gx += t * dx
            gy += t * dy
        nd[i] = s
        fv[i, 0] = -c.c_nd * fx
        fv[i, 1] = -c.c_nd * fy
        div[i] = c.c_nd * dv
        gc[i, 0] = gx
        gc[i, 1] = gy
        f2 = fv[i, 0] * fv[i, 0] + fv[i, 1] * fv[i, 1]
        fn = math.sqrt(f2) if f2 > 0 else 0.0
        surf[i] = (fn > c.f_thr) or (s < c.nd_thr) or (s < c.iso_thr)  # 'F_or_nd' for fluid and wall
        unknown[i] = not surf[i]
    return nd, fv, div, gc, surf, unknown


@njit
def source(nd, div, unknown, c):
    """Stage 5: the source (N,) Pa/m^2, 'mixed' with a compression-only density term (0 off the unknowns)."""
    n = nd.shape[0]
    src = np.zeros(n)
    for i in range(n):
        if unknown[i]:
            dn = max(nd[i] - c.n0_nd, 0.0)
            src[i] = c.src_a * div[i] - c.src_b * dn / c.n0_nd
    return src


@njit
def assemble(rs, kind, idx, nn, unknown, src, p_prev, c):
    """Stage 6: the pressure equation on the unknowns: (rowptr, col, val) CSR of the off-diagonal
    weights c W_ij (the matrix is diag x - sum off x_j), diag, b, the warm start x0, and each
    unknown's particle index."""
    n = rs.shape[0]
    row = np.full(n, -1, np.int64)
    nu = 0
    for i in range(n):
        if unknown[i]:
            row[i] = nu
            nu += 1
    cap = 0
    for i in range(n):
        if unknown[i]:
            cap += nn[i]
    rowptr = np.zeros(nu + 1, np.int64)
    col = np.empty(cap, np.int32)
    val = np.empty(cap)
    diag = np.empty(nu)
    b = np.empty(nu)
    x0 = np.empty(nu)
    back = np.empty(nu, np.int64)
    nz = 0
    for i in range(n):
        u = row[i]
        if u < 0:
            continue
        xi, yi = rs[i, 0], rs[i, 1]
        wsum = 0.0
        wall_ = 0.0
        for q in range(nn[i]):
            j = idx[i, q]
            dx = rs[j, 0] - xi
            dy = rs[j, 1] - yi
            w = weight(math.sqrt(dx * dx + dy * dy), c.re_lap)
            wall_ += w
            kj = kind[j]
            if kj == FLUID or kj == WALL:
                wsum += w
                if unknown[j] and w != 0.0:
                    col[nz] = row[j]
                    val[nz] = c.lap_coef * w
                    nz += 1
        if kind[i] == FLUID:  # laplacian_empty = 'zero': the empty support counts as P = 0
            wsum = wsum + max(c.n0_lap - wall_, 0.0)
        diag[u] = c.lap_coef * wsum + c.diag_extra
        b[u] = -src[i]
        x0[u] = p_prev[i] if c.warm else 0.0
        back[u] = i
        rowptr[u + 1] = nz
    return rowptr, col, val, diag, b, x0, back


@njit
def pcg(rowptr, col, val, diag, b, x, tol, maxiter):
    """Stage 6b, mpsjax.ppe.pcg with the Jacobi preconditioner: x (in place) from the warm start
    until r.r <= (tol |b|)^2 or maxiter; returns (iterations, ||r|| / ||b||)."""
    m = b.shape[0]
    bb = 0.0
    for i in range(m):
        bb += b[i] * b[i]
    bnorm = math.sqrt(bb)
    thresh = (tol * bnorm) ** 2
    if not bnorm > 0:
        x[:] = 0.0
    inv_d = 1.0 / diag
    r = np.empty(m)
    z = np.empty(m)
    p = np.empty(m)
    ap = np.empty(m)
    rz = 0.0
    rr = 0.0
    for i in range(m):
        acc = 0.0
        for q in range(rowptr[i], rowptr[i + 1]):
            acc += val[q] * x[col[q]]
        r[i] = b[i] - (diag[i] * x[i] - acc)
        z[i] = inv_d[i] * r[i]
        p[i] = z[i]
        rz += r[i] * z[i]
        rr += r[i] * r[i]
    k = 0
    while rr > thresh and k < maxiter:
        pap = 0.0
        for i in range(m):
            acc = 0.0
            for q in range(rowptr[i], rowptr[i + 1]):
                acc += val[q] * p[col[q]]
            ap[i] = diag[i] * p[i] - acc
            pap += p[i] * ap[i]
        alpha = rz / pap
        rz_new = 0.0
        rr = 0.0
        for i in range(m):
            x[i] = x[i] + alpha * p[i]
            r[i] = r[i] - alpha * ap[i]
            z[i] = inv_d[i] * r[i]
            rz_new += r[i] * z[i]
            rr += r[i] * r[i]
        beta = rz_new / rz
        for i in range(m):
            p[i] = z[i] + beta * p[i]
        rz = rz_new
        k += 1
    res = math.sqrt(rr) / bnorm if bnorm > 0 else 0.0
    return k, res


@njit
def correction(rs, us, p, kind, idx, sn, c):
    """Stage 7 on the short list at r*: the corrected (P_j - P_i) gradient over fluid neighbours;
    (u, r) of the fluid moved, the rest as they were."""
    n = rs.shape[0]
    uc = us.copy()
    rc = rs.copy()
    fac = c.dt / c.rho
    for i in range(n):
        if kind[i] != FLUID:
            continue
        xi, yi, pi = rs[i, 0], rs[i, 1], p[i]
        m00 = 0.0
        m01 = 0.0
        m10 = 0.0
        m11 = 0.0
        vx = 0.0
        vy = 0.0
        for q in range(sn[i]):
            j = idx[i, q]
            if kind[j] != FLUID:
                continue
            dx = rs[j, 0] - xi
            dy = rs[j, 1] - yi
            r2 = dx * dx + dy * dy
            w = weight(math.sqrt(r2), c.re_nd)
            t = w / r2
            m00 += t * dx * dx
            m01 += t * dx * dy
            m10 += t * dy * dx
            m11 += t * dy * dy
            t = (p[j] - pi) * w / r2
            vx += t * dx
            vy += t * dy
        m00 /= c.n0_nd
        m01 /= c.n0_nd
        m10 /= c.n0_nd
        m11 /= c.n0_nd
        if (2.0 * m00) * (2.0 * m11) - (2.0 * m01) * (2.0 * m10) > c.det_min:
            det = m00 * m11 - m01 * m10
            gx = (m11 / det * vx - m01 / det * vy) / c.n0_nd
            gy = (-m10 / det * vx + m00 / det * vy) / c.n0_nd
        else:  # too few or collinear neighbours: D I, the plain operator
            gx = 2.0 * vx / c.n0_nd
            gy = 2.0 * vy / c.n0_nd
        uc[i, 0] = us[i, 0] - fac * gx
        uc[i, 1] = us[i, 1] - fac * gy
        rc[i, 0] = rs[i, 0] + c.dt * (uc[i, 0] - us[i, 0])
        rc[i, 1] = rs[i, 1] + c.dt * (uc[i, 1] - us[i, 1])
    return uc, rc


@njit
def regularise(rc, uc, p, kind, idx, sn, fv, surf, gc, c):
    """Stage 8: DPC on the short list at the corrected positions, the damping, then the shift
    (from the r* sums of :func:`surface`); (u, r)."""
    n = rc.shape[0]
    pmax = 0.0
    for i in range(n):
        if kind[i] == FLUID:
            pmax = max(pmax, p[i])
    hi = max(c.lam * pmax, c.p_min)
    reach2 = c.reach * c.reach
    cdt = -(c.dt / c.rho)
    un = uc.copy()
    rn = rc.copy()
    for i in range(n):
        if kind[i] != FLUID:
            continue
        xi, yi, ui, vi = rc[i, 0], rc[i, 1], uc[i, 0], uc[i, 1]
        dux = 0.0
        duy = 0.0
        for q in range(sn[i]):
            j = idx[i, q]
            dx = rc[j, 0] - xi
            dy = rc[j, 1] - yi
            r2 = dx * dx + dy * dy
            if not r2 < reach2:
                continue
            x = c.reach / math.sqrt(r2) - 1.0
            chi = math.sqrt(x) if x > 0 else 0.0
            vd = (uc[j, 0] - ui) * dx + (uc[j, 1] - vi) * dy
            if vd < 0:  # approaching: loses its normal relative velocity
                share = 1.0 if (kind[j] == WALL or kind[j] == DUMMY) else 0.5
                cf = min(chi, 1.0) * share * vd / r2
            else:  # separating: the background pressure pushes
                pb = chi * min(max(c.lam * abs(p[i] + p[j]), c.p_min), hi)
                cf = cdt * pb / r2
            dux += cf * dx
            duy += cf * dy
        un[i, 0] = (1.0 - c.damping) * (ui + dux)
        un[i, 1] = (1.0 - c.damping) * (vi + duy)
        rn[i, 0] = xi + c.dt * dux
        rn[i, 1] = yi + c.dt * duy
        if c.shift_c != 0.0:
            drx = c.shift_c * (c.c_nd * gc[i, 0])
            dry = c.shift_c * (c.c_nd * gc[i, 1])
            if surf[i]:
                f2 = fv[i, 0] * fv[i, 0] + fv[i, 1] * fv[i, 1]
                fl = max(math.sqrt(f2) if f2 > 0 else 0.0, 1e-30)
                nx = fv[i, 0] / fl
                ny = fv[i, 1] / fl
                d = drx * nx + dry * ny
                drx = drx - d * nx
                dry = dry - d * ny
            m2 = drx * drx + dry * dry
            mag = math.sqrt(m2) if m2 > 0 else 0.0
            s = min(1.0, c.shift_max / max(mag, 1e-30))
            rn[i, 0] = rn[i, 0] + drx * s
            rn[i, 1] = rn[i, 1] + dry * s
    return un, rn


@njit
def step(pos, vel, p_prev, kind, rest, idx, sn, nn, ref, c, ks, kf):
    """One step: (pos, vel, p, idx, sn, nn, ref, iterations, residual, max fluid speed, rebuilt,
    overflow, stages): stages holds u*, r*, n*, F, div, flags, unknowns, src, u, r after the
    correction (for ``--check``)."""
    us, rs = explicit(pos, vel, kind, rest, idx, nn, c)
    rebuilt = stale(rs, ref, kind, c)
    overflow = False
    if rebuilt:
        idx, sn, nn, overflow = build_list(rs, kind, c, ks, kf)
        ref = rs.copy()
    nd, fv, div, gc, surf, unknown = surface(rs, us, kind, idx, sn, c)
    src = source(nd, div, unknown, c)
    rowptr, col, val, diag, b, x, back = assemble(rs, kind, idx, nn, unknown, src, p_prev, c)
    iters, res = pcg(rowptr, col, val, diag, b, x, c.tol, c.maxiter)
    p = np.zeros(pos.shape[0])
    for u in range(x.shape[0]):
        p[back[u]] = max(x[u], 0.0) if c.clamp else x[u]
    uc, rc = correction(rs, us, p, kind, idx, sn, c)
    un, rn = regularise(rc, uc, p, kind, idx, sn, fv, surf, gc, c)
    vmax = 0.0
    for i in range(pos.shape[0]):
        if kind[i] == FLUID:
            vmax = max(vmax, un[i, 0] * un[i, 0] + un[i, 1] * un[i, 1])
    stages = (us, rs, nd, fv, div, surf, unknown, src, uc, rc)
    return rn, un, p, idx, sn, nn, ref, iters, res, math.sqrt(vmax), rebuilt, overflow, stages


# ----------------------------------------------------------------------------- the host side

NState = collections.namedtuple("NState", "pos vel p idx sn nn ref")


def unsupported(cfg: config.Config) -> list[str]:
    """The settings of cfg that the loops do not implement, as 'key = value (the loops implement ...)'."""
    s = cfg.solver
    need = [("dim", cfg.dim, 2), ("motion.kind", cfg.motion.kind, "none"), ("baffles (count)", len(cfg.baffles), 0),
            ("solver.precision", s.precision, "float64"), ("solver.dt_control", s.dt_control, "fixed"),
            ("solver.source", s.source, "mixed"), ("solver.density_source", s.density_source, "compression"),
            ("solver.gradient", s.gradient, "diff"), ("solver.gradient_correction", s.gradient_correction, True),
            ("solver.wall_pressure_in_gradient", s.wall_pressure_in_gradient, "excluded"),
            ("solver.laplacian_empty", s.laplacian_empty, "zero"),
            ("solver.cg_preconditioner", s.cg_preconditioner, "jacobi"),
            ("solver.surface_pressure", s.surface_pressure, "zero"), ("solver.surface_fluid", s.surface_fluid, "F_or_nd"),
            ("solver.surface_wall", s.surface_wall, "F_or_nd"), ("solver.collision", s.collision, True),
            ("solver.collision_model", s.collision_model, "dpc"), ("solver.collision_stage", s.collision_stage, "final")]
    bad = [f"{k} = {v!r} (the loops implement {w!r})" for k, v, w in need if v != w]
    if not s.neighbor_skin > 0:
        bad.append(f"solver.neighbor_skin = {s.neighbor_skin!r} (the loops implement a skin > 0)")
    if not s.re_nd < s.re_lap:
        bad.append(f"solver.re_nd = {s.re_nd!r} (the loops implement re_nd < re_lap: a short list)")
    return bad


class NumbaStep:
    """The numba step for one mpsjax scene (its Static, Params and Consts)."""

    def __init__(self, st, params, consts):
        f = lambda a: float(np.asarray(a))  # noqa: E731
        spec, ref, rg, po, sf = st.spec, st.ref, st.regulariser, st.pressure, st.surface
        rho, g, gamma, dt = f(params.density), f(params.gravity), f(params.gamma), float(st.dt)
        self.c = StepConstants(
            dt=dt, rho=rho, nu=f(params.viscosity), g=g, damping=f(params.damping), re_nd=float(st.re_nd),
            re_lap=float(st.re_lap), lap_coef=ref.lap_coef, n0_nd=ref.n0_nd, n0_lap=ref.n0_lap, c_nd=st.dim / ref.n0_nd,
            f_thr=sf.threshold * ref.f0, nd_thr=sf.nd_beta * ref.n0_nd, iso_thr=0.5 * ref.n0_nd,
            src_a=(1.0 - gamma) * rho / dt, src_b=gamma * rho / (dt * dt),
            diag_extra=rho * f(params.compressibility) / (dt * dt), tol=float(po.cg_tol), maxiter=int(po.cg_max_iter),
            warm=bool(po.cg_warm_start), clamp=bool(po.clamp_negative), reach=float(rg.dpc_distance),
            lam=float(rg.dpc_lambda), p_min=float(rg.dpc_p_min), shift_c=-rg.shifting * st.l0 ** 2,
            shift_max=float(rg.shifting_max), det_min=0.05,
            lo0=float(spec.lo[0]), lo1=float(spec.lo[1]), cell=float(spec.cell_size), nc0=int(spec.n_cells[0]),
            nc1=int(spec.n_cells[1]), cut2=spec.cutoff * spec.cutoff,
            near2=(spec.short_cutoff + spec.skin) * (spec.short_cutoff + spec.skin), skin_half2=(0.5 * spec.skin) ** 2)
        self.kind = np.array(consts.kind, np.int32, order="C")
        self.rest = np.array(consts.rest, np.float64, order="C")
        self.spec_ks = spec.short_capacity  # the short section of mpsjax's lists
        self.ks, self.kf = spec.short_capacity, spec.capacity - spec.short_capacity  # the loops' (grown on overflow)
        self.regrown = 0

    def state_of(self, s) -> NState:
        """An mpsjax State as the loops' arrays (its neighbour list in their layout, the same rows)."""
        n = s.pos.shape[0]
        idx = np.asarray(s.nbr.idx)
        short, far = idx[:, :self.spec_ks], idx[:, self.spec_ks:]
        sn = np.sum(short < n, axis=1).astype(np.int32)
        fn = np.sum(far < n, axis=1).astype(np.int32)
        out = np.full((n, max(self.ks + self.kf, idx.shape[1])), n, np.int32)
        for i in range(n):
            out[i, :sn[i]] = short[i, :sn[i]]
            out[i, sn[i]:sn[i] + fn[i]] = far[i, :fn[i]]
        # writable copies: numba compiles a read-only array (np.asarray of a JAX array) as another type
        c64 = lambda a: np.array(a, np.float64, order="C")  # noqa: E731
        return NState(c64(s.pos), c64(s.vel), c64(s.p), out, sn, (sn + fn).astype(np.int32), c64(s.nbr.ref))

    def build(self, pos):
        """The loops' list at pos (for the check against mpsjax.neighbors.build): (idx, sn, nn, overflow)."""
        return build_list(np.array(pos, np.float64, order="C"), self.kind, self.c, self.ks, self.kf)

    def __call__(self, s: NState):
        """One step: (NState, info {iterations, residual, max_speed, rebuilt, stages})."""
        while True:
            out = step(s.pos, s.vel, s.p, self.kind, self.rest, s.idx, s.sn, s.nn, s.ref, self.c, self.ks, self.kf)
            if not out[11]:
                break
            # a section overflowed: larger sections and the step again (mpsjax regrows its spec)
            self.ks, self.kf = int(math.ceil(1.5 * self.ks)), int(math.ceil(1.5 * self.kf))
            self.regrown += 1
            s = s._replace(ref=np.full_like(s.ref, np.inf))  # forces the rebuild
        pos, vel, p, idx, sn, nn, ref, iters, res, vmax, rebuilt, _, stages = out
        return NState(pos, vel, p, idx, sn, nn, ref), {"iterations": int(iters), "residual": float(res),
                                                       "max_speed": float(vmax), "rebuilt": bool(rebuilt),
                                                       "stages": stages}


def case(args) -> config.Config:
    """The config: --config with float64, Jacobi and the --set overrides."""
    over = {"solver.precision": "float64", "solver.cg_preconditioner": "jacobi"}
    for item in args.set or []:
        k, v = config.parse_override(item)
        over[k] = v
    return config.load(args.config, over)


def warmed(cfg, args, steps):
    """bench.warmed of cfg (the state after the relaxed start and --warm s), checked as supported."""
    bad = unsupported(cfg)
    if bad:
        sys.exit("numba_step.py: the loops do not implement " + "; ".join(bad))
    t0 = time.perf_counter()
    wm = bench.warmed(cfg, args.warm, steps)
    if not wm.static.spec.short_capacity:
        sys.exit("numba_step.py: the neighbour list has no short section (re_nd + skin >= re_lap)")
    print(f"warmed state after {time.perf_counter() - t0:.1f} s (mpsjax chunk compiled in {wm.compile_s:.1f} s)",
          file=sys.stderr, flush=True)
    return wm


# ----------------------------------------------------------------------------- --check


def jax_stages(st):
    """mpsjax's substep (step._make_substep, fixed dt, no motion) returning its stages' outputs."""
    S = mps_step

    def f(state, params, consts):
        dt = jnp.asarray(st.dt, state.pos.dtype)
        consts = S.resolve(consts, params, st)
        mk = S.masks_of(consts.kind)
        t1 = state.t + dt
        u_star, r_star = S.explicit(state, params, mk, st, dt)
        u_star, r_star = S.solids(consts, t1, None, mk, u_star, r_star)
        hood, u_star, r_star = S.neighbourhood(st, state.nbr, consts.kind, mk, u_star, r_star, dt)
        sf = S.surface_stage(st, hood.prs, mk, u_star)
        src = S.source(st, params, sf, hood.prs, u_star, dt)
        sys_ = S.pressure_system(st, params, consts, hood, sf, mk, src, state.p, r_star, dt)
        p, info = S.pressure_solve(st, sys_, sf.unknown, state.p)
        u_c, r_c = S.correction(st, hood, sf, mk, p, params, u_star, r_star, dt)
        u_new, r_new = S.regularise(st, hood, sf, mk, p, params, u_c, r_c, dt)
        return {"u*": u_star, "r*": r_star, "n*": sf.n_star, "F": sf.fvec, "div u*": sf.div, "surface": sf.surface,
                "unknown": sf.unknown, "src": src, "p": p, "cg": info.iterations, "u corrected": u_c,
                "r corrected": r_c, "u": u_new, "r": r_new, "rebuilt": hood.rebuilt}

    return jax.jit(f)


def check(args) -> int:
    cfg = case(args)
    wm = warmed(cfg, args, 1)
    st, params, consts = wm.static, wm.params, wm.consts
    kind = np.asarray(consts.kind)
    fluid = kind == FLUID
    solved = (kind == FLUID) | (kind == WALL)
    scale = float(params.density) * float(params.gravity) * cfg.tank.fill_depth  # rho g d, Pa
    nb = NumbaStep(st, params, consts)
    s_j = wm.state
    s_n = nb.state_of(s_j)

    # the neighbour builder against mpsjax's at the list's own build positions
    build_j = jax.jit(neighbors.build, static_argnums=0)
    active = jnp.asarray(kind != INACTIVE)

    def same_list(pos) -> bool:
        ref_list = nb.state_of(s_j._replace(nbr=build_j(st.spec, jnp.asarray(pos), active)))
        idx, sn, nn, over = nb.build(np.asarray(pos))
        return bool(not over and np.array_equal(sn, ref_list.sn) and np.array_equal(nn, ref_list.nn)
                    and all(np.array_equal(idx[i, :nn[i]], ref_list.idx[i, :nn[i]]) for i in range(len(nn))))

    lists_equal = [same_list(np.asarray(s_j.nbr.ref))]

    # the first step, stage by stage
    t0 = time.perf_counter()
    s1_n, info = nb(s_n)
    print(f"numba compile + first step {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    stages_j = {k: np.asarray(v) for k, v in jax_stages(st)(s_j, params, consts).items()}
    names = ("u*", "r*", "n*", "F", "div u*", "surface", "unknown", "src", "u corrected", "r corrected")
    stages_n = dict(zip(names, info["stages"]))
    stages_n.update({"p": s1_n.p, "u": s1_n.vel, "r": s1_n.pos})
    stage_rows = []
    unknown = stages_j["unknown"]  # the source is read on the unknowns only (the loops compute no other)
    for name, mask in [("u*", fluid), ("r*", fluid), ("n*", solved), ("F", solved), ("div u*", solved),
                       ("surface", solved), ("unknown", solved), ("src", unknown), ("p", solved),
                       ("u corrected", fluid), ("r corrected", fluid), ("u", fluid), ("r", fluid)]:
        a, b = stages_j[name][mask], stages_n[name][mask]
        if a.dtype == bool:
            stage_rows.append({"stage output": name, "rows compared": int(mask.sum()), "max abs diff": float(np.sum(a != b)),
                               "max abs value": float(np.sum(a)), "unit": "flags differing / set"})
            continue
        d = float(np.max(np.abs(a - b)))
        stage_rows.append({"stage output": name, "rows compared": int(mask.sum()), "max abs diff": d,
                           "max abs value": float(np.max(np.abs(a))), "unit": _UNITS.get(name, "")})
    stage_rows.append({"stage output": "CG iterations", "rows compared": 1,
                       "max abs diff": float(abs(int(stages_j["cg"]) - info["iterations"])),
                       "max abs value": float(stages_j["cg"]), "unit": "iterations"})

    # N steps, each side on its own; the real mpsjax step (make_step), not the copy above
    step_j = jax.jit(mps_step.make_step(st))
    sj, sn_ = s_j, s_n
    rows = []
    for k in range(args.steps):
        sj, obs = step_j(sj, params, consts)
        sn_, inf = nb(sn_)
        if k == 0:  # the stage copy against the step itself: XLA's own round-off between two compilations
            self_diff = [float(np.max(np.abs(np.asarray(x) - stages_j[name])[mask])) for x, name, mask in
                         ((sj.pos, "r", fluid), (sj.vel, "u", fluid), (sj.p, "p", solved))]
            self_diff[2] /= scale
        pj, vj, prj = np.asarray(sj.pos), np.asarray(sj.vel), np.asarray(sj.p)
        lists_equal.append(same_list(sn_.pos))
        carried = nb.state_of(sj)
        rows.append({"step": k + 1,
                     "max |dr|, m": float(np.max(np.abs(pj - sn_.pos)[fluid])),
                     "max |du|, m/s": float(np.max(np.abs(vj - sn_.vel)[fluid])),
                     "max |dP| / rho g d": float(np.max(np.abs(prj - sn_.p)[solved])) / scale,
                     "CG mpsjax": int(obs.cg_iters), "CG numba": inf["iterations"],
                     "rebuilt mpsjax": bool(obs.rebuilt), "rebuilt numba": inf["rebuilt"],
                     "same list": bool(np.array_equal(carried.sn, sn_.sn) and np.array_equal(carried.nn, sn_.nn) and all(
                         np.array_equal(carried.idx[i, :m], sn_.idx[i, :m]) for i, m in enumerate(sn_.nn))),
                     "max speed, m/s": inf["max_speed"],
                     "mpsjax ok": int(obs.result) == 0 and not bool(neighbors.overflows(st.spec, obs.demand))})
    n = int(np.sum(kind != INACTIVE))
    title = (f"`python experiments/numba_step.py --check --steps {args.steps}{_sets(args)}`: {n} particles, "
             f"l0 = {cfg.l0:g} m, "
             f"dt = {st.dt:g} s, float64, Jacobi CG tol {st.pressure.cg_tol:g}; from the state after the relaxed start "
             f"and {args.warm:g} s (bench.warmed); rho g d = {scale:.1f} Pa; {_machine()}.  "
             f"Neighbour lists identical to mpsjax.neighbors.build at the {len(lists_equal)} positions tried: "
             f"{sum(lists_equal)}/{len(lists_equal)}.  mpsjax against itself (the stage functions below, jitted as "
             f"one function, against mpsjax.step.make_step, jitted) after the first step: max |dr| = {self_diff[0]:.2g} m, "
             f"max |du| = {self_diff[1]:.2g} m/s, max |dP| / rho g d = {self_diff[2]:.2g}.")
    text_stages = _common.markdown_table(stage_rows, {"first step: stage output": "stage output", "rows": "rows compared",
                                                      "max abs diff": ("max abs diff", ".3g"),
                                                      "max abs value": ("max abs value", ".4g"), "unit": "unit"})
    base = _stem(args.out) + "_check"
    _common.write_table(rows, base, {
        "step": "step", "max \\|dr\\|, m": ("max |dr|, m", ".2e"), "max \\|du\\|, m/s": ("max |du|, m/s", ".2e"),
        "max \\|dP\\| / rho g d": ("max |dP| / rho g d", ".2e"), "CG mpsjax": "CG mpsjax", "CG numba": "CG numba",
        "rebuilt (mpsjax, numba)": lambda r: f"{int(r['rebuilt mpsjax'])}, {int(r['rebuilt numba'])}",
        "same list": lambda r: "yes" if r["same list"] else "no",
        "max speed, m/s": ("max speed, m/s", ".3g")}, title=title + "\n\n" + text_stages + "\n\nper step:")
    # the verdict: the first step to round-off (positions within 1e-10 m, pressure within 1e-6 rho g d, the same
    # CG count), the lists identical throughout, mpsjax's steps sound; later CG counts may differ by round-off
    first = rows[0]
    ok = (first["max |dr|, m"] <= 1e-10 and first["max |dP| / rho g d"] <= 1e-6 and first["CG mpsjax"] == first["CG numba"]
          and all(lists_equal) and all(r["same list"] and r["mpsjax ok"] for r in rows))
    same_cg = sum(r["CG mpsjax"] == r["CG numba"] for r in rows)
    print(f"check {'passed' if ok else 'FAILED'}: after {len(rows)} steps "
          f"max |dr| = {max(r['max |dr|, m'] for r in rows):.2g} m, "
          f"max |du| = {max(r['max |du|, m/s'] for r in rows):.2g} m/s, max |dP| / rho g d = "
          f"{max(r['max |dP| / rho g d'] for r in rows):.2g}; CG counts equal in {same_cg}/{len(rows)} steps; "
          f"lists identical: {all(lists_equal) and all(r['same list'] for r in rows)}; mpsjax steps sound: "
          f"{all(r['mpsjax ok'] for r in rows)}", file=sys.stderr)
    return 0 if ok else 1


_UNITS = {"u*": "m/s", "r*": "m", "n*": "", "F": "", "div u*": "1/s", "src": "Pa/m^2", "p": "Pa", "u corrected": "m/s",
          "r corrected": "m", "u": "m/s", "r": "m"}


# ----------------------------------------------------------------------------- timing


def _machine() -> str:
    cores = os.cpu_count()
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = cores
    return (f"{platform.processor() or platform.machine()}, {cores} cores ({usable} usable), jax {jax.__version__} "
            f"({jax.devices()[0].platform}), numba {numba.__version__}, "
            f"{datetime.datetime.now().astimezone().strftime('%Y-%m-%d %H:%M %Z')}")


def _sets(args) -> str:
    """The command line's --set and --warm options, as typed (for a table's title)."""
    out = "".join(f" --set {item}" for item in args.set or [])
    return out + (f" --warm {args.warm:g}" if args.warm != 0.05 else "")


def _stem(out) -> str:
    out = str(out)
    for suffix in (".csv", ".md"):
        out = out.removesuffix(suffix)
    return out


def timing(args) -> int:
    cfg = case(args)
    wm = warmed(cfg, args, args.steps)
    st, params, consts = wm.static, wm.params, wm.consts
    nb = NumbaStep(st, params, consts)
    s0 = nb.state_of(wm.state)
    t0 = time.perf_counter()
    s1, _ = nb(s0)
    first = time.perf_counter() - t0
    nb(nb(s1)[0])  # a step of the state a step returns as well (one compilation serves both)
    t0 = time.perf_counter()
    nb(s0)
    numba_compile = first - (time.perf_counter() - t0)  # the first call less a compiled one
    big = jnp.int32(2 ** 30)
    jax.block_until_ready(wm.fn(wm.state, wm.params, wm.consts, big))  # the first call after compiling

    def run_jax():
        w0, c0 = time.perf_counter(), time.process_time()
        _, obs = jax.block_until_ready(wm.fn(wm.state, wm.params, wm.consts, big))
        w1, c1 = time.perf_counter(), time.process_time()
        if np.any(np.asarray(obs.result) != 0) or np.any(neighbors.overflows(st.spec, obs.demand)):
            raise RuntimeError("the mpsjax chunk failed or overflowed: not timing a broken state")
        return (w1 - w0) / args.steps, (c1 - c0) / args.steps, float(np.mean(np.asarray(obs.cg_iters))), \
            float(np.mean(np.asarray(obs.rebuilt)))

    def run_numba():
        s, it, rb = s0, 0, 0
        w0, c0 = time.perf_counter(), time.process_time()
        for _ in range(args.steps):
            s, inf = nb(s)
            it += inf["iterations"]
            rb += inf["rebuilt"]
        w1, c1 = time.perf_counter(), time.process_time()
        if not np.all(np.isfinite(s.pos)):
            raise RuntimeError("the numba steps went non-finite")
        return (w1 - w0) / args.steps, (c1 - c0) / args.steps, it / args.steps, rb / args.steps

    res = {"mpsjax": [], "numba": []}
    for r in range(args.rounds):  # interleaved: a changing load slows both alike
        res["mpsjax"].append(run_jax())
        res["numba"].append(run_numba())
        print(f"round {r + 1}/{args.rounds}: mpsjax {1e3 * res['mpsjax'][-1][0]:.2f} ms/step, "
              f"numba {1e3 * res['numba'][-1][0]:.2f} ms/step", file=sys.stderr, flush=True)
    med = {k: np.median(np.asarray(v), axis=0) for k, v in res.items()}
    q = {k: (np.percentile(np.asarray(v)[:, 0], 25), np.percentile(np.asarray(v)[:, 0], 75)) for k, v in res.items()}
    n = int(np.sum(np.asarray(consts.kind) != INACTIVE))
    rows = []
    for name, label, compile_s in (("mpsjax", "mpsjax step (JAX, compiled chunk)", wm.compile_s),
                                   ("numba", "numba loops (single thread)", numba_compile)):
        m = med[name]
        rows.append({"implementation": label, "particles": n, "steps": args.steps, "rounds": args.rounds,
                     "wall_ms": 1e3 * m[0], "wall_q25_ms": 1e3 * q[name][0], "wall_q75_ms": 1e3 * q[name][1],
                     "cpu_ms": 1e3 * m[1], "cpu_over_wall": m[1] / m[0], "cg_iters": m[2], "rebuilds": m[3],
                     "wall_vs_numba": m[0] / med["numba"][0], "cpu_vs_numba": m[1] / med["numba"][1],
                     "compile_s": compile_s, "cores": os.cpu_count(),
                     "date": datetime.date.today().isoformat()})
    title = (f"`python experiments/numba_step.py --steps {args.steps} --rounds {args.rounds}{_sets(args)}`: "
             f"{os.path.basename(str(args.config))}, l0 = {cfg.l0:g} m, {n} particles, dt = {st.dt:g} s, float64, "
             f"Jacobi CG tol "
             f"{st.pressure.cg_tol:g}, from the state after the relaxed start and {args.warm:g} s; per step, medians of "
             f"{args.rounds} interleaved rounds of {args.steps} steps from the same state; CPU = time.process_time "
             f"(all threads); {_machine()}.")
    _common.write_table(rows, _stem(args.out), {
        "implementation": "implementation", "wall ms/step": ("wall_ms", ".2f"),
        "q25-q75": lambda r: f"{r['wall_q25_ms']:.2f}-{r['wall_q75_ms']:.2f}", "CPU ms/step": ("cpu_ms", ".2f"),
        "CPU / wall": ("cpu_over_wall", ".2f"), "wall / numba": ("wall_vs_numba", ".2f"),
        "CPU / numba": ("cpu_vs_numba", ".2f"), "CG it/step": ("cg_iters", ".1f"), "rebuilds/step": ("rebuilds", ".2f"),
        "compile s": ("compile_s", ".1f")}, title=title)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(_common.CONFIGS / "hydrostatic.toml"),
                    help="scene (default configs/hydrostatic.toml); float64 and Jacobi CG are set on it")
    ap.add_argument("--steps", type=int, default=None, help="steps per round (default 50) or checked (default 20)")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved timing rounds (default %(default)s)")
    ap.add_argument("--warm", type=float, default=0.05, help="simulated s after the relaxed start (default %(default)s)")
    ap.add_argument("--check", action="store_true", help="compare the two steps instead of timing them")
    # --out: a stem (.md and .csv; --check writes <stem>_check.md and .csv)
    _common.add_common_args(ap, out=_common.RESULTS / "numba_step", sets=True)
    a = ap.parse_args(argv)
    if numba is None:
        print(NUMBA_MISSING, file=sys.stderr)
        return 2
    if a.steps is None:
        a.steps = 20 if a.check else 50
    return check(a) if a.check else timing(a)


if __name__ == "__main__":
    sys.exit(main())
