"""mpsjax.step: the step is a chain of named stage functions; its particle classes."""
import re

import jax
import jax.numpy as jnp
import numpy as np

from mpsjax import config, problem, step
from mpsjax.scene import DUMMY, FLUID, INACTIVE, WALL

STAGES = ("explicit", "solids", "neighbours", "surface", "source", "pressure_equation", "pressure_solve",
          "correction", "regulariser", "observables")


def test_masks_of_classes():
    m = step.masks_of(jnp.array([FLUID, WALL, DUMMY, INACTIVE]))
    np.testing.assert_array_equal(np.asarray(m.fluid), [1, 0, 0, 0])
    np.testing.assert_array_equal(np.asarray(m.solid), [0, 1, 1, 0])
    np.testing.assert_array_equal(np.asarray(m.active), [1, 1, 1, 0])


def test_step_is_the_named_stages():
    """make_step chains the stage functions under jax.named_call, so a profile and the compiled
    program's locations name each stage (lowered only, no compilation)."""
    cfg = config.loads("[tank]\nlength = 0.2\nheight = 0.2\nfill_depth = 0.1\n", {"l0": 0.02})
    prob = problem.build(cfg)
    state = problem.init_state(prob.static, prob.consts, prob.params)
    text = jax.jit(step.make_step(prob.static)).lower(state, prob.params, prob.consts).as_text(debug_info=True)
    scopes = set(re.findall(r'loc\("(?:[^"/]*/)*?([A-Za-z_]+)/', text))
    assert set(STAGES) <= scopes, sorted(set(STAGES) - scopes)


def _source_of(form: str, density_source: str, n_ratio, u_of_r):
    """step.source on a 9 x 9 lattice (l0 = 0.02) with n* = n_ratio n0 everywhere and u* = u_of_r(r):
    (src (N,) Pa/m^2, the lattice's Dn/Dt (N,) 1/s, Static)."""
    from mpsjax import neighbors, operators as ops

    cfg = config.loads("[tank]\nlength = 0.2\nheight = 0.2\nfill_depth = 0.1\n", {"l0": 0.02})
    prob = problem.build(cfg)
    st = prob.static._replace(pressure=prob.static.pressure._replace(source=form, density_source=density_source))
    g = np.meshgrid(*[(np.arange(9) + 0.5) * 0.02] * 2, indexing="ij")
    pos = np.stack([x.ravel() for x in g], axis=1)
    active = np.ones(len(pos), bool)
    spec = neighbors.allocate(pos, active, st.re_lap, pos.min(0) - 0.02, pos.max(0) + 0.02)
    nl = neighbors.build(spec, jnp.asarray(pos), jnp.asarray(active))
    prs = ops.pairs(jnp.asarray(pos), nl.idx, st.re_nd, st.re_lap)
    u = jnp.asarray(u_of_r(pos))
    n_star = jnp.full(len(pos), n_ratio * st.ref.n0_nd)
    z = jnp.zeros(len(pos), bool)
    sf = step.SurfaceState(n_star, jnp.zeros_like(u), z, ~z, ops.divergence(prs, u, 2, st.ref.n0_nd))
    src = step.source(st, prob.params, sf, prs, u, st.dt)
    return np.asarray(src), np.asarray(ops.density_rate(prs, u, st.re_nd)), st, prob.params


def test_source_forms_at_rest_and_in_expansion():
    """The source forms of step.source (solver.source), on a lattice whose n* is set by hand:

    * at rest with the fluid expanded by 5 %, the two-sided mixed source ('full') is
      -gamma (rho/dt^2) (n* - n0)/n0 > 0 (a pressure dip that pulls the fluid back), the
      compression-only one is 0 (the diagnosis in docs/formulation.md), and HS and HS + ECS are 0
      (Khayyer & Gotoh 2011: ECS vanishes where nothing moves);
    * in a uniform expansion u = 0.5 r, HS is -(rho / (n0 dt)) Dn/Dt; ECS scales it by
      (1 + 2|e|) where the fluid is already expanded (e = -5 %) and by exactly 1 where it is
      compressed (e = +5 %): it adds only where the error would grow."""
    rest = lambda r: np.zeros_like(r)  # noqa: E731
    src, _, st, params = _source_of("mixed", "full", 0.95, rest)
    rho, gamma, dt = float(params.density), float(params.gamma), st.dt
    np.testing.assert_allclose(src, -gamma * rho / dt**2 * (-0.05), rtol=1e-12)
    assert np.all(src > 0)
    src, *_ = _source_of("mixed", "compression", 0.95, rest)
    np.testing.assert_allclose(src, 0.0, atol=1e-9)
    for form in ("hs", "hs_ecs"):
        src, *_ = _source_of(form, "compression", 0.95, rest)
        np.testing.assert_allclose(src, 0.0, atol=1e-9)
    grow = lambda r: 0.5 * r  # noqa: E731
    hs, rate, st, _ = _source_of("hs", "compression", 0.95, grow)
    assert np.all(rate < 0)
    np.testing.assert_allclose(hs, -rho / (st.ref.n0_nd * dt) * rate, rtol=1e-12)
    ecs, *_ = _source_of("hs_ecs", "compression", 0.95, grow)
    np.testing.assert_allclose(ecs, hs * (1 + 2 * 0.05), rtol=1e-12)
    ecs, *_ = _source_of("hs_ecs", "compression", 1.05, grow)
    np.testing.assert_allclose(ecs, hs, rtol=1e-12)


def _one_step(sets: dict, squeeze: float):
    """One step of a 0.2 x 0.2 m tank filled to 0.1 m (l0 = 0.02, float64, gravity 0, at rest) whose
    fluid lattice is squeezed towards the tank's centre by ``squeeze`` (n > n0 inside):
    (fluid velocities before/after (N_f, D), mean fluid number-density error before/after)."""
    from mpsjax import operators as ops

    cfg = config.loads("[tank]\nlength = 0.2\nheight = 0.2\nfill_depth = 0.1\n",
                       {"l0": 0.02, "fluid.gravity": 0.0, "solver.precision": "float64", "solver.cg_tol": 1e-12,
                        "solver.density_source": "full", "solver.gamma": 0.2, "solver.shifting": 0.0, "solver.speed_max": 50.0,
                        **sets})
    prob = problem.build(cfg)
    st, consts = prob.static, prob.consts
    state = problem.init_state(st, consts, prob.params)
    fluid = np.asarray(consts.kind) == FLUID
    centre = np.asarray(state.pos)[fluid].mean(0)
    pos = np.asarray(state.pos).copy()
    pos[fluid] = centre + (pos[fluid] - centre) * (1.0 - squeeze)
    state = state._replace(pos=jnp.asarray(pos))

    def n_err(s):
        pr = ops.pairs(s.pos, s.nbr.idx, st.re_nd, st.re_lap)
        interior = fluid & (np.asarray(ops.number_density(pr)) > 0.97 * st.ref.n0_nd)
        return float(np.mean(np.asarray(ops.number_density(pr))[interior] / st.ref.n0_nd - 1.0))

    s1, obs = jax.jit(step.make_step(st))(state, prob.params, consts)
    assert int(obs.result) == 0
    return np.asarray(s1.vel)[fluid], n_err(state), n_err(s1)


def test_density_correction_position_moves_positions_only():
    """solver.density_correction = 'position' (issue 24): the density term's pressure moves the
    particles and leaves no velocity behind.  Still, weightless fluid squeezed by 3 %: the
    one-solve step turns the density error into velocity (reference: u* = 0, so any velocity after
    the step is the density term's; measured 1.7 m/s), the two-solve step leaves the velocity at
    exactly 0 and undoes as much of the compression (mean interior error 4.90 % -> 3.02 %,
    against 3.08 % in one solve: within 10 % of the one-solve step's reduction)."""
    u_v, e0, e_v = _one_step({}, 0.03)
    u_p, e0p, e_p = _one_step({"solver.density_correction": "position"}, 0.03)
    assert e0 > 0.01 and abs(e0p - e0) < 1e-12
    assert np.abs(u_v).max() > 1e-3
    assert np.abs(u_p).max() == 0.0
    assert e_v < e0 and abs((e0 - e_p) / (e0 - e_v) - 1) < 0.1


def test_substep_count_meets_the_cfl_and_viscous_limits():
    """step.substep_count (solver.dt_control = 'cfl'): the smallest k in [1, max_substeps] with
    (max fluid |u| + g dt) (dt/k) / l0 <= cfl_target and nu (dt/k) / l0^2 <= 0.2 (step.VISCOUS_NUMBER);
    solid particles' speeds do not count.  l0 = 0.02, dt = 1e-3, cfl_target 0.2: at rest (g dt =
    0.00981 m/s) k = 1; a fluid particle at 9.99 m/s needs (9.99 + 0.00981) 1e-3 / 0.004 = 2.5 -> 3;
    at 100 m/s the cap 8; viscosity 1 m^2/s alone needs 1e-3 / (0.2 * 4e-4) = 12.5 -> the cap."""
    cfg = config.loads("[tank]\nlength = 0.2\nheight = 0.2\nfill_depth = 0.1\n",
                       {"l0": 0.02, "solver.dt": 1e-3, "solver.dt_control": "cfl", "solver.max_substeps": 8})
    prob = problem.build(cfg)
    assert prob.static.time_step == step.TimeStepOptions("cfl", 0.2, 8)
    state = problem.init_state(prob.static, prob.consts, prob.params)
    fluid = prob.consts.kind == FLUID
    k = lambda s, p=prob.params: int(step.substep_count(prob.static, s, p, fluid))  # noqa: E731
    assert k(state) == 1
    i_f, i_w = int(np.argmax(np.asarray(fluid))), int(np.argmin(np.asarray(fluid)))
    fast = lambda i, v: state._replace(vel=state.vel.at[i, 0].set(v))  # noqa: E731
    assert k(fast(i_f, 9.99)) == 3 and k(fast(i_f, 100.0)) == 8 and k(fast(i_w, 100.0)) == 1
    assert k(state, prob.params._replace(viscosity=jnp.asarray(1.0))) == 8
    assert problem.build(config.loads("[tank]\nlength = 0.2\nheight = 0.2\nfill_depth = 0.1\n", {"l0": 0.02})
                         ).static.time_step == step.TimeStepOptions("fixed", 0.2, 1)


def test_hydrostatic_split_keeps_an_isolated_particles_weight():
    """solver.pressure_split = 'hydrostatic' takes gravity out of u* and gives it back through the
    exact gradient of P_h; a particle lifted clear of the water (no neighbour) has no gradient,
    and must still fall: after one step its vertical speed is -g dt, as without the split
    (reference: free fall)."""
    from mpsjax import scene

    for sets in ({}, {"solver.pressure_split": "hydrostatic"}):
        cfg = config.loads("[tank]\nlength = 0.2\nheight = 0.3\nfill_depth = 0.1\n", {"l0": 0.02, "solver.precision": "float64", **sets})
        prob = problem.build(cfg)
        st, consts = prob.static, prob.consts
        state = problem.init_state(st, consts, prob.params)
        fl = np.flatnonzero(np.asarray(consts.kind) == scene.FLUID)
        i = fl[np.argmax(np.asarray(state.pos)[fl, 1])]
        pos = np.asarray(state.pos).copy()
        pos[i] = [0.1, 0.22]
        s1, obs = jax.jit(step.make_step(st))(state._replace(pos=jnp.asarray(pos)), prob.params, consts)
        assert int(obs.result) == 0
        np.testing.assert_allclose(float(s1.vel[i, 1]), -9.81 * st.dt, rtol=1e-12)


def test_projection_steps_under_mixed_precision():
    """solver.laplacian = 'projection' under 'mixed' precision (float32 solve, float64 state):
    one step of a small tank ends OK, its pressure finite and, with the clamp, nowhere negative
    (the wall values extrapolated before the clamp)."""
    cfg = config.loads("[tank]\nlength = 0.2\nheight = 0.2\nfill_depth = 0.1\n",
                       {"l0": 0.02, "solver.precision": "mixed", "solver.laplacian": "projection"})
    prob = problem.build(cfg)
    state = problem.init_state(prob.static, prob.consts, prob.params)
    s1, obs = jax.jit(step.make_step(prob.static))(state, prob.params, prob.consts)
    p = np.asarray(s1.p)
    assert int(obs.result) == 0 and np.all(np.isfinite(p)) and p.min() >= 0.0 and p.max() > 0.0
