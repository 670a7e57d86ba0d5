"""mpsjax.problem: from a config to what a compiled run needs.  The speed bound of the checks; the
precision a config's arrays are held in (float32 against float64 on the same short scene; float64
refused without JAX's x64 mode); the seeded lattice jitter of the initial state; and the neighbour
list's options wired into the Static (the short list, the Verlet skin) giving the same compiled
chunk as without them."""
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpsjax import config, neighbors, problem, scene, simulate
from mpsjax.io import read_series
from runs import CONFIGS
from scenes import SMALL_TANK


def test_speed_bound_default():
    """The default speed bound is 3 sqrt(2 g H) plus the walls' largest speed (roll amplitude x
    frequency x farthest corner from the centre).  (A run that passes it stops:
    test_simulate.py::test_runaway_speed_stops.)"""
    from scenes import SMALL_TANK

    still = config.loads(SMALL_TANK)
    assert math.isclose(problem.speed_bound(still, scene.build(still)), 3 * math.sqrt(2 * 9.81 * 0.4), rel_tol=1e-9)
    assert problem.speed_bound(still) == problem.speed_bound(still, scene.build(still))
    rolled = config.load(os.path.join(CONFIGS, "study_case1.toml"), {"solver.speed_max": 0.0})
    assert config.load(os.path.join(CONFIGS, "study_case1.toml")).solver.speed_max == 4.0  # the study configs' own
    r = math.hypot(0.46, 0.31)  # the tank centre to a corner (the extent is rounded to l0 = 0.007: 0.917 x 0.623)
    expect = 3 * math.sqrt(2 * 9.81 * 0.623) + math.radians(8.0) * 4.0 * r
    assert math.isclose(problem.speed_bound(rolled, scene.build(rolled)), expect, rel_tol=5e-3)


def test_library_sets_no_jax_flag_and_float64_needs_x64():
    """import mpsjax (and its driver) leaves jax_enable_x64 alone; a float64 or mixed config then
    gets a clear ConfigError naming solver.precision, not silently float32 arrays."""
    import subprocess
    import sys

    code = ("import jax, mpsjax, mpsjax.simulate\n"
            "assert not jax.config.jax_enable_x64, 'x64 turned on by import'\n"
            "cfg = mpsjax.load('hydrostatic', {'solver.precision': 'float64'})\n"
            "try:\n    mpsjax.build(cfg)\nexcept mpsjax.ConfigError as e:\n    print('ERR', e)\n"
            "try:\n    mpsjax.build(cfg.with_overrides({'solver.precision': 'mixed'}))\n"
            "except mpsjax.ConfigError as e:\n    print('ERR', e)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "ERR solver.precision = 'float64'" in r.stdout and "jax_enable_x64" in r.stdout
    assert "ERR solver.precision = 'mixed'" in r.stdout


def test_float32_and_mixed_match_float64(tmp_path):
    """The same short scene (still water, l0 = 0.02, 0.1 s) in float32, mixed and float64: probe
    means agree within 1 %, and each run's particle state (positions, velocities, pressures, time,
    the neighbour list's reference positions) is held in its state precision (float64 under
    'mixed'): a float32 run that silently ran in float64 (or the reverse) fails.  No two runs are
    bitwise equal (a 'mixed' run that silently ran all in float64 or all in float32 fails)."""
    res, pos = {}, {}
    for prec in ("float32", "mixed", "float64"):
        cfg = config.load(os.path.join(CONFIGS, "hydrostatic.toml"),
                          {"l0": 0.02, "run.end_time": 0.1, "run.settle_time": 0.0, "solver.precision": prec,
                           "solver.cg_tol": 1e-8 if prec == "float64" else 1e-5})
        s = simulate.run(cfg, str(tmp_path / prec), progress=False)
        assert s["status"] == "ok"
        st = s["state"]
        held = np.dtype("float32" if prec == "float32" else "float64")
        floats = [a for a in jax.tree.leaves(st) if np.issubdtype(np.asarray(a).dtype, np.floating)]
        assert len(floats) >= 4  # pos, vel, p, t (and the list's reference positions)
        assert all(np.asarray(a).dtype == held for a in floats), [np.asarray(a).dtype for a in floats]
        assert all(np.asarray(a).dtype == held for a in (st.pos, st.vel, st.p, st.t))
        pos[prec] = np.asarray(st.pos, np.float64)
        d = read_series(str(tmp_path / prec / "series.csv"))
        res[prec] = np.array([np.mean(d["P1"]), np.mean(d["P2"])])
    np.testing.assert_allclose(res["float32"], res["float64"], rtol=0.01)
    np.testing.assert_allclose(res["mixed"], res["float64"], rtol=0.01)
    assert not np.array_equal(pos["float32"], pos["float64"])
    assert not np.array_equal(pos["mixed"], pos["float64"])
    assert not np.array_equal(pos["mixed"].astype(np.float32), pos["float32"].astype(np.float32))


def test_mixed_precision_does_its_pair_work_in_float32():
    """Under solver.precision = 'mixed' the step's (N, K) pair arithmetic is float32 and its CG
    runs on float32 vectors, while under 'float64' it is float64: counted in the step's jaxpr
    (multiplications and divisions on (N, K) arrays; the float64 ones left under 'mixed' are at
    most a tenth: the position differences are taken in float64 before the cast)."""
    from mpsjax import step

    def count(prec):
        cfg = config.load(os.path.join(CONFIGS, "hydrostatic.toml"), {"l0": 0.03, "solver.precision": prec})
        pb = problem.build(cfg)
        jp = jax.make_jaxpr(step.make_step(pb.static))(problem.init_state(pb.static, pb.consts, pb.params), pb.params,
                                                       pb.consts)
        n, k = pb.consts.kind.shape[0], pb.static.spec.capacity
        seen = {"float32": 0, "float64": 0}

        def walk(j):
            for e in j.eqns:
                if e.primitive.name in ("mul", "div"):
                    a = e.outvars[0].aval
                    if a.shape == (n, k) or (len(a.shape) == 2 and a.shape[0] == n and a.shape[1] >= 8):
                        seen[str(a.dtype)] = seen.get(str(a.dtype), 0) + 1
                for v in e.params.values():
                    for q in (v if isinstance(v, (list, tuple)) else [v]):
                        if hasattr(q, "jaxpr"):
                            walk(q.jaxpr)
                        elif hasattr(q, "eqns"):
                            walk(q)

        walk(jp.jaxpr)
        return seen

    mixed, f64 = count("mixed"), count("float64")
    assert f64["float32"] == 0 and f64["float64"] > 20, f64
    assert mixed["float32"] >= 0.9 * f64["float64"], (mixed, f64)
    assert mixed["float64"] <= 0.1 * f64["float64"], (mixed, f64)


def test_seed_jitters_the_lattice_reproducibly():
    """run.seed: the same seed reproduces a run bitwise, in a run and as one member of a swept
    batch; another seed is another realisation (final positions differ by more than the jitter
    itself, the particle dynamics amplifying it); seed 0 is the unperturbed lattice; only fluid
    particles move, by at most run.jitter l0 per coordinate."""
    from mpsjax import sweep
    from scenes import SMALL_TANK

    cfg = config.loads(SMALL_TANK).with_overrides({"run.end_time": 0.03, "run.progress": False})
    st, params, consts, _ = problem.split(cfg)
    pos0 = np.asarray(problem.init_state(st, consts, params).pos)
    pos1 = np.asarray(problem.init_state(st, consts, params._replace(seed=params.seed + 1)).pos)
    fluid = np.asarray(consts.kind) == scene.FLUID
    d = np.abs(pos1 - pos0)
    assert np.all(d[~fluid] == 0) and 0 < d[fluid].max() <= cfg.run.jitter * cfg.l0 * (1 + 1e-6)
    a, b = (np.asarray(simulate.run(cfg.with_overrides({"run.seed": s}))["state"].pos) for s in (3, 3))
    c = np.asarray(simulate.run(cfg.with_overrides({"run.seed": 4}))["state"].pos)
    z = np.asarray(simulate.run(cfg)["state"].pos)
    assert np.array_equal(a, b)
    assert np.abs(a - c).max() > cfg.run.jitter * cfg.l0 and np.abs(a - z).max() > 0
    res = sweep.sweep(cfg, "run.seed", [3, 4], progress=False)  # realisations as a swept key
    run3 = simulate.run(cfg.with_overrides({"run.seed": 3}))["series"]["max_speed"]
    s3, s4 = (np.asarray(res["series"][i]["max_speed"]) for i in (0, 1))
    np.testing.assert_allclose(s3, run3, rtol=1e-9, atol=0)
    assert np.abs(s3 - s4).max() > 1e-6


def test_short_list_changes_nothing():
    """The re_nd operators over the short list give the same step as over the full list (float64):
    the short list is an optimisation, not an approximation."""
    from scenes import SMALL_TANK

    cfg = config.loads(SMALL_TANK, {"solver.precision": "float64", "run.settle_time": 0.0})
    prep = problem.prepare(cfg)
    st, params, consts, state = prep.static, prep.params, prep.consts, prep.state
    assert st.spec.short_capacity > 0
    st0 = st._replace(spec=st.spec._replace(short_capacity=0, short_cutoff=0.0))
    out = []
    for s in (st, st0):
        fn, _ = problem.compiled_chunk(s, 30, state, params, consts)
        out.append(jax.device_get(fn(state, params, consts, jnp.int32(30))))
    (a, oa), (b, ob) = out
    assert float(np.max(oa.max_speed)) > 1e-3  # the water moves (the lattice start relaxes)
    np.testing.assert_allclose(a.pos, b.pos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.p, b.p, rtol=1e-9, atol=1e-6)


@pytest.mark.parametrize("scene_name", ["small tank", pytest.param("rolled tank with a baffle", marks=pytest.mark.slow)])  # slow: the 10-minute budget
def test_verlet_skin_changes_nothing(scene_name):
    """A neighbour list kept while no particle has moved half its skin (Verlet 1967) gives the
    same steps as one rebuilt every step (float64; reference: solver.neighbor_skin = 0), with
    fewer builds and no overflow (neighbors.overflows of each step's demand): the skin is an
    optimisation, not an approximation."""
    from scenes import SMALL_TANK, design_config

    if scene_name == "small tank":
        base = config.loads(SMALL_TANK, {"solver.precision": "float64", "run.settle_time": 0.0})
    else:
        base = design_config(run__settle_time=0.0)
    out, specs = [], []
    for skin in (0.3, 0.0):
        prep = problem.prepare(base.with_overrides({"solver.neighbor_skin": skin}))
        fn, _ = problem.compiled_chunk(prep.static, 60, prep.state, prep.params, prep.consts)
        out.append(jax.device_get(fn(prep.state, prep.params, prep.consts, jnp.int32(60))))
        specs.append(prep.static.spec)
    (a, oa), (b, ob) = out
    assert float(np.max(oa.max_speed)) > 1e-3  # the water moves
    assert not np.any(neighbors.overflows(specs[0], oa.demand)) and not np.any(neighbors.overflows(specs[1], ob.demand))
    assert np.all(ob.rebuilt) and int(np.sum(oa.rebuilt)) < 60
    np.testing.assert_allclose(a.pos, b.pos, rtol=0, atol=1e-10)
    np.testing.assert_allclose(a.p, b.p, rtol=1e-7, atol=1e-4)
    np.testing.assert_allclose(oa.probes, ob.probes, rtol=1e-7, atol=1e-4)


def test_regrow_only_when_a_buffer_overflows():
    """problem.regrow, the one regrow helper of the driver and reverse mode: None while the demand
    fits the Static's spec; otherwise the same Static but for a spec that holds the demand (per
    member and per step: the largest entry counts)."""
    st = problem.split(config.loads(SMALL_TANK))[0]
    s = st.spec
    fits = neighbors.Demand(*(np.array([[1, 2], [2, 1]]) for _ in range(5)))
    assert problem.regrow(st, fits) is None
    over = fits._replace(cell=np.array([[1, s.cell_capacity + 7], [2, 1]]))
    grown = problem.regrow(st, over)
    assert grown is not None and grown._replace(spec=s) == st
    assert grown.spec.cell_capacity >= s.cell_capacity + 7
    assert not np.any(neighbors.overflows(grown.spec, neighbors.Demand(*(a.max() for a in over))))
    assert problem.regrow(grown, over) is None


def test_regrow_ignores_the_steps_after_a_failure():
    """problem.regrow with the steps' result codes: a member's demand after its first failed step
    does not count (a blown-up state asks for hundreds of neighbours there: Case 1 at l0 = 0.007,
    float32, steps of 1.25e-3 re-allocated from 78 to 1,204 slots after the failure at its third
    step), the failing step's own demand does (its list may have overflowed), and another member's
    overflow still regrows.  Shapes (members, steps), as the driver's chunk gives them."""
    from mpsjax.result import Result

    st = problem.split(config.loads(SMALL_TANK))[0]
    K = st.spec.cell_capacity  # the cell occupancy: the one buffer overflows() tests with or without sections
    ok, bad = int(Result.OK), int(Result.CFL)
    demand = neighbors.Demand(*(np.ones((2, 4), np.int64) for _ in range(5)))
    after = demand._replace(cell=np.array([[1, 1, 1, 10 * K], [1, 1, 1, 1]]))
    codes = np.array([[ok, bad, bad, bad], [ok, ok, ok, ok]])
    assert problem.regrow(st, after) is not None  # without the codes: the old behaviour
    assert problem.regrow(st, after, codes) is None
    at_failure = demand._replace(cell=np.array([[1, 10 * K, 1, 1], [1, 1, 1, 1]]))
    assert problem.regrow(st, at_failure, codes).spec.cell_capacity >= 10 * K
    other = demand._replace(cell=np.array([[1, 1, 1, 10 * K], [1, 1, 1, 2 * K]]))
    grown = problem.regrow(st, other, codes)
    assert 2 * K <= grown.spec.cell_capacity < 10 * K
    assert problem.regrow(st, neighbors.Demand(*(a.T for a in after)), codes.T, steps_axis=0) is None
