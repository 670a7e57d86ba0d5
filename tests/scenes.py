"""Small scenes shared by several test modules (one place, so they share compilations too)."""

from mpsjax import config

# a 0.4 x 0.4 tank, 0.2 m of water, l0 = 0.04: a few hundred particles, fast to compile and run
SMALL_TANK = """
dim = 2
l0 = 0.04
[tank]
length = 0.4
height = 0.4
fill_depth = 0.2
[solver]
dt = 1e-3
"""

# the reference study's Case 2 (configs/study_case2.toml: baffle on the left wall) coarsened for
# design tests: l0 = 0.02 (about 700 fluid particles), a 2-degree roll, 0.15 s after a 0.05 s
# relaxed start (short: the equivalence and gradient checks need no settled pressure, and design
# gradients part from finite differences over longer horizons), float64 at the package's CG
# tolerance (the config ships float32 at 1e-6).  Shared by test_sweep, test_gradients, test_optimize and the notebook
# test, so they share one compilation.
DESIGN_OVERRIDES = {
    "l0": 0.02, "baffles.0.thickness": 0.02, "baffles.0.height": 0.15, "solver.dt": 1e-3,
    "run.end_time": 0.15, "run.settle_time": 0.05, "run.output_interval": 0.01, "run.peak_after": 0.02,
    "motion.roll_amplitude": 2.0, "solver.precision": "float64", "solver.cg_tol": 1e-8, "run.progress": False,
    # the package's default gradient form: the 2-degree roll needs nothing else, and the design
    # tests' measured landscape (the optimiser against a fine sweep) is this form's; the study
    # configs' (P_j + P_i) form, for the 8-degree roll, makes peak P1 over 0.15 s rougher in the
    # baffle height (the optimiser from 3 starts, 8 iterations, then misses the sweep's best by 2 spacings)
    **config.DEFAULT_GRADIENT_FORM,
}


def design_config(**extra):
    """configs/study_case2.toml with DESIGN_OVERRIDES (and extra overrides, dotted keys as kwargs
    with '__' for '.')."""
    import os

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    ov = dict(DESIGN_OVERRIDES)
    ov.update({k.replace("__", "."): v for k, v in extra.items()})
    return config.load(os.path.join(root, "configs", "study_case2.toml"), ov)


def pressure_system(scale=1.0):
    """The pressure equation's pieces on SMALL_TANK at its lattice (positions times scale):
    (Static, Pairs, unknown (N,) bool, fw (N, K) weights of the fluid and wall neighbours).
    Shared by test_ppe and test_multigrid."""
    from mpsjax import operators as ops, problem, scene, surface

    st, params, consts, sc = problem.split(config.loads(SMALL_TANK))
    state = problem.init_state(st, consts)
    kind = consts.kind
    pos = consts.rest * scale
    pr = ops.pairs(pos, state.nbr.idx, st.re_nd, st.re_lap)
    fluid, wall = kind == scene.FLUID, kind == scene.WALL
    n = ops.number_density(pr)
    surf = surface.flags(ops.surface_vector(pr, 2, st.ref.n0_nd), n, fluid, wall, st.surface, st.ref)
    unknown = (fluid | wall) & ~surf
    kj = ops.gather(kind, pr.j)
    fw = (((kj == scene.FLUID) | (kj == scene.WALL)) & pr.valid).astype(pos.dtype)
    return st, pr, unknown, fw


def pressure_gradient_and_fd(precond_of=None):
    """d/dtheta of sum(c * P(theta)) on SMALL_TANK, theta in the source, the diagonal and the
    particle positions (through the kernel weights): (the jax.grad value, a function theta ->
    loss, its central difference). precond_of(st, pos, pr, unknown, diag, off) gives the
    preconditioner (default: the Jacobi diagonal).  Shared by test_ppe and test_multigrid."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from mpsjax import operators as ops, ppe, problem

    st0, pr0, unknown, fw = pressure_system()
    n = unknown.shape[0]
    rng = np.random.default_rng(1)
    b0 = jnp.where(unknown, jnp.asarray(rng.normal(size=n)) * 1e5, 0.0)
    c = jnp.asarray(rng.normal(size=n))
    st, params, consts, _ = problem.split(config.loads(SMALL_TANK))
    idx = problem.init_state(st, consts).nbr.idx

    def loss(theta):
        pos = consts.rest * (1.0 + 0.01 * theta)
        pr = ops.pairs(pos, idx, st.re_nd, st.re_lap)
        off, diag = ppe.operator_weights(pr, unknown, fw, st.ref.lap_coef, 1e3 * theta**2)
        matvec = ppe.matvec_of(pr.j, unknown, off, diag)
        prec = diag if precond_of is None else precond_of(st, pos, pr, unknown, diag, off)
        p, _ = ppe.solve(matvec, b0 * (1.0 + theta), jnp.zeros(n), prec, 1e-13, 5000)
        return jnp.sum(c * p)

    theta, h = 0.3, 1e-4
    fd = (float(loss(theta + h)) - float(loss(theta - h))) / (2 * h)
    return float(jax.grad(loss)(theta)), loss, fd
