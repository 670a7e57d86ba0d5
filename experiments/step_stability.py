"""Is the step itself unstable in still water?  The spectrum of one step's Jacobian, per variant.

    python experiments/step_stability.py [--l0 0.02] [--before 1.0] [--only full full0.003 ...]
                                         [--freeze none|pressure|source|gradient|shifting|...] [--attribute] [--set KEY=VALUE ...]
                                         [--out experiments/results/step_stability.csv]

Still water (configs/hydrostatic.toml, float64, cg_tol 1e-10) under each variant of
experiments/still_water.py's VARIANTS is run through its relaxed start and then --before s of
plain steps with mpsjax's own step function (``mpsjax.step.make_step``).  At that state the step
map z -> z' on the fluid particles' positions and velocities, z = (x, u) of shape (4 N_f,) in
2-D, is differentiated exactly (``jax.jvp``, one basis direction at a time, batched by
``lax.map``; the pressure solve's tangent is the adjoint solve of ``lax.custom_linear_solve``, not
CG unrolled), with the walls, the neighbour list, the free-surface flags, the clamp and the
collision model's branch held as the state has them.  The eigenvalues of that (4 N_f x 4 N_f)
Jacobian say what a small disturbance does per step: |lambda| > 1 grows, by |lambda| a step.

Per variant: the spectral radius, the count of eigenvalues above 1 + 1e-6, the e-folding time of
the largest (dt / ln |lambda|, s), its eigenvector's dt |u| / |x| (small: a creeping
displacement, not an oscillation), the spectral radii of the position and velocity blocks
(jxx: positions with the velocities held; juu: velocities with the positions held, the
projection's own), and where its eigenvector lives (the rms depth below the
still surface and the share of its weight within 2 l0 of the free surface and of a wall).  A step
with no eigenvalue above 1 does not grow a disturbance of this state by itself: growth seen in a
run then comes from what the linearisation holds fixed (neighbour changes, the surface flags'
switching, the collision model's switch) or from a state further from rest.

--freeze takes one stage's response out of the Jacobian, to find which stage feeds a growing
mode: 'pressure' holds the solved pressure at its value in the state (the disturbance moves the
particles through a fixed P field: advection, viscosity, the gradient's geometry, shifting);
'source' holds the pressure equation's right-hand side (its operator still moves with the
particles); 'gradient' holds the pressure gradient (the pressure force) at its value, both its
pressure's response and its geometry's; 'shifting' holds the shifting displacement.  It wraps that function (FREEZE) in
``lax.stop_gradient`` while the Jacobian is traced (the value of the step is unchanged; only its
derivative loses that path).  'divergence', 'density' and 'cmatrix' hold the source's velocity
divergence, the number density (the source's density term) and the gradient's corrective matrix.

--attribute adds, per variant, the share of the largest eigenvalue's growth that flows through
each FREEZE path (:func:`attribution`; one more Jacobian per path).
"""
from __future__ import annotations

import argparse
import contextlib
import math
import sys

import numpy as np

import _common

_common.setup()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from mpsjax import config, problem, step as step_mod  # noqa: E402
from mpsjax.scene import FLUID  # noqa: E402

import still_water  # noqa: E402

# --freeze: the functions whose outputs are held, as (module, name) pairs (a path's function under
# each form of the step: solver.laplacian = 'projection' has its own gradient and divergence);
# mpsjax.step calls each through its module when traced
FREEZE = {"pressure": [(step_mod, "pressure_solve")], "source": [(step_mod, "source")],
          "gradient": [(step_mod.ops, "pressure_gradient"), (step_mod.ops, "constraint_gradient")],
          "shifting": [(step_mod.reg, "shift")],
          "divergence": [(step_mod.ops, "divergence"), (step_mod.ops, "density_rate")],
          "density": [(step_mod.ops, "number_density")], "cmatrix": [(step_mod.ops, "correction_matrix")]}


@contextlib.contextmanager
def frozen(stage: str | None):
    """While active, the functions ``FREEZE[stage]`` return their outputs through
    ``lax.stop_gradient``: the same values, no derivative along that path (None: no change)."""
    if stage in (None, "none"):
        yield
        return
    saved = [(mod, name, getattr(mod, name)) for mod, name in FREEZE[stage]]
    for mod, name, orig in saved:
        setattr(mod, name, lambda *a, _f=orig, **k: jax.tree.map(jax.lax.stop_gradient, _f(*a, **k)))
    try:
        yield
    finally:
        for mod, name, orig in saved:
            setattr(mod, name, orig)


def still_state(cfg, before: float):
    """(f, z0): cfg's still water after its relaxed start and ``before`` s of plain steps, as the
    step map f: z (2 D N_f,) -> z' of one step of ``mpsjax.step.make_step`` on the fluid particles'
    positions and velocities z = (x, u) (m, m/s; everything else as the state has it), and z0, the
    state's own z."""
    prep = problem.prepare(cfg)
    st, params, consts, state = prep.static, prep.params, prep.consts, prep.state
    step_fn = step_mod.make_step(st)  # its stages are looked up when traced, so frozen() reaches them
    step = jax.jit(step_fn)
    settle = problem.settle_params(cfg, params)
    for _ in range(int(round(cfg.run.settle_time / cfg.solver.dt))):
        state, _obs = step(state, settle, consts)
    for _ in range(int(round(before / cfg.solver.dt))):
        state, _obs = step(state, params, consts)
    fl = jnp.asarray(np.flatnonzero(np.asarray(consts.kind) == FLUID))
    nf, d = fl.size, state.pos.shape[1]

    def f(z):
        x, u = z[: nf * d].reshape(nf, d), z[nf * d:].reshape(nf, d)
        s1, _ = step_fn(state._replace(pos=state.pos.at[fl].set(x), vel=state.vel.at[fl].set(u)), params, consts)
        return jnp.concatenate([s1.pos[fl].ravel(), s1.vel[fl].ravel()])

    return f, jnp.concatenate([state.pos[fl].ravel(), state.vel[fl].ravel()])


def jacobian(f, z0, batch: int = 64, freeze: str | None = None) -> np.ndarray:
    """J = df/dz at z0, (n, n) for z0 of shape (n,): one jvp per basis direction, ``batch`` at a
    time; freeze: a path of FREEZE whose response J leaves out (module docstring)."""
    eye = jnp.eye(z0.size, dtype=z0.dtype)
    with frozen(freeze):
        # batches of jax.vmap from a Python loop: a lax.map over them hung in XLA's CPU runtime
        # (idle, never returning) once the step held two pressure solves
        jv = jax.jit(jax.vmap(lambda v: jax.jvp(f, (z0,), (v,))[1]))
        pad = -z0.size % batch
        e = jnp.concatenate([eye, jnp.zeros((pad, z0.size), z0.dtype)]) if pad else eye
        cols = np.concatenate([np.asarray(jv(e[i:i + batch])) for i in range(0, e.shape[0], batch)])[: z0.size]
    return cols.T


def spectrum_row(jac, pos, l0: float, dt: float) -> dict:
    """The spectral summary of one step Jacobian (see the module docstring)."""
    lam, vec = np.linalg.eig(jac)
    mag = np.abs(lam)
    k = int(np.argmax(mag))
    nf = pos.shape[0]
    v = vec[:, k]
    w = np.abs(v[: 2 * nf]).reshape(nf, 2) ** 2 + np.abs(v[2 * nf:]).reshape(nf, 2) ** 2
    w = w.sum(1) / w.sum()
    top = pos[:, 1].max()
    depth = top - pos[:, 1]
    near_wall = (pos[:, 0] < pos[:, 0].min() + 2 * l0) | (pos[:, 0] > pos[:, 0].max() - 2 * l0) | \
                (pos[:, 1] < pos[:, 1].min() + 2 * l0)
    rho = float(mag[k])
    n = 2 * nf
    vx, vu = np.linalg.norm(v[:n]), np.linalg.norm(v[n:])
    blocks = {f"{name}_radius": round(float(np.max(np.abs(np.linalg.eigvals(b)))), 7)
              for name, b in (("jxx", jac[:n, :n]), ("juu", jac[n:, n:]))}
    return {"fluid": nf, "spectral_radius": round(rho, 7), "above_1": int(np.sum(mag > 1 + 1e-6)),
            "mode_dt_u_over_x": round(float(dt * vu / vx), 5) if vx > 0 else None, **blocks,
            "largest_arg_deg": round(math.degrees(float(np.angle(lam[k]))), 2),
            "efold_s": round(dt / math.log(rho), 3) if rho > 1 else None,
            "mode_rms_depth_m": round(float(np.sqrt(np.sum(w * depth**2))), 4),
            "mode_surface_share": round(float(np.sum(w[depth < 2 * l0])), 3),
            "mode_wall_share": round(float(np.sum(w[near_wall])), 3)}


def attribution(jac, frozen_jacs: dict) -> dict:
    """Which path carries the growth: with v and w the right and left eigenvectors of jac's
    largest |lambda|, lambda - 1 = w^H (J - I) v / w^H v exactly, and the part of it that flows
    through path s is w^H (J - J_s) v / w^H v, J_s the Jacobian with s frozen (its response and
    what that response moves later in the same step).  Returns {'via_<s>': that, per step}, and
    'rest' = lambda - 1 - via_gradient (the kinematics, viscosity and shifting: what is left
    with the pressure force held)."""
    lam, vec = np.linalg.eig(jac)
    k = int(np.argmax(np.abs(lam)))
    lam_l, vec_l = np.linalg.eig(jac.T)
    kl = int(np.argmin(np.abs(lam_l - lam[k])))
    v, w = vec[:, k], vec_l[:, kl]
    den = w @ v
    out = {f"via_{s}": round(float(np.real(w @ ((jac - js) @ v) / den)), 6) for s, js in frozen_jacs.items()}
    if "gradient" in frozen_jacs:
        out["rest"] = round(float(np.real(lam[k] - 1)) - out["via_gradient"], 6)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _common.add_common_args(ap, l0=0.02, only=still_water.VARIANTS, out=_common.RESULTS / "step_stability.csv", sets=True)
    ap.add_argument("--before", type=float, default=1.0, help="plain steps after the relaxed start, s")
    ap.add_argument("--freeze", choices=("none", *FREEZE), default="none", help="leave one stage's response out of the Jacobian")
    ap.add_argument("--attribute", action="store_true",
                    help="also split the largest eigenvalue's growth by path (one Jacobian per FREEZE path)")
    a = ap.parse_args(argv)
    if a.attribute and a.freeze != "none":
        ap.error("--attribute compares the full Jacobian with one path frozen at a time: leave --freeze out")
    rows = []
    for name, (label, ov) in still_water.VARIANTS.items():
        if a.only and name not in a.only:
            continue
        sets = dict(config.parse_override(x) for x in a.set or [])  # on top of the variant's own change
        over = {"l0": a.l0, "run.progress": False, "run.snapshot_times": [], "solver.precision": "float64",
                "solver.cg_tol": 1e-10, **ov, **sets}
        cfg = config.load(str(_common.CONFIGS / "hydrostatic.toml"), over)
        f, z0 = still_state(cfg, a.before)
        jac = jacobian(f, z0, freeze=a.freeze)
        pos, vel = (h.reshape(-1, cfg.dim) for h in np.split(np.asarray(z0), 2))
        speed, dt = float(np.max(np.linalg.norm(vel, axis=1))), cfg.solver.dt
        row = {"variant": name, "label": label, "l0": a.l0, "dt": dt, "before_s": a.before,
               **({"freeze": a.freeze} if a.freeze != "none" else {}),
               **({"set": " ".join(a.set)} if a.set else {}),
               "state_max_speed_cm_s": round(100 * speed, 3), **spectrum_row(jac, pos, a.l0, dt)}
        if a.attribute:
            row.update(attribution(jac, {s: jacobian(f, z0, freeze=s) for s in FREEZE}))
        rows.append(row)
        print(row, flush=True)
    return _common.write_rows(rows, a.out)


if __name__ == "__main__":
    sys.exit(main())
