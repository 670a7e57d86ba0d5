"""The one driver (mpsjax.simulate): a run is a batch of one of run_batch, equal bit for bit to the
pure rollout and to the bare compiled chunk in a plain loop; failures (exit code 3, the relaxed
start, a runaway speed) stop a run with a message; a neighbour overflow re-allocates and redoes
the chunk.  Validation against published data and analytic solutions is in test_hydrostatic,
test_dambreak and test_sloshing."""
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpsjax import cli, config, neighbors, problem, simulate
from mpsjax.io import read_series
from mpsjax.records import SaveAt
from mpsjax.result import Result
from mpsjax.schedule import Schedule
from runs import CONFIGS, small_cfg

F64 = {"solver.precision": "float64", "solver.cg_tol": 1e-8}


def test_unstable_run_exit_code_3(tmp_path, capsys):
    """A dam break with dt far too large (CFL well above the limit) stops with exit code 3 and a
    message naming the failure and what to try; the rows before it are kept."""
    code = cli.main(["run", os.path.join(CONFIGS, "dambreak.toml"), "--out", str(tmp_path), "--no-progress",
                     "--set", "solver.dt=2.0e-3", "--set", "solver.cfl_max=0.2", "--set", "run.end_time=0.2"])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "unstable at step" in err and "try" in err
    s = json.load(open(tmp_path / "summary.json"))
    assert s["status"] == "unstable"
    assert os.path.exists(tmp_path / "series.csv")


def test_unstable_relaxed_start_stops(tmp_path, capsys):
    """A failure inside the relaxed start (here CG capped at 1 iteration) stops the run with exit
    code 3 and says so; it does not carry on from the failed state."""
    from scenes import SMALL_TANK

    cfg_path = tmp_path / "small.toml"
    cfg_path.write_text(SMALL_TANK + "\n[run]\nsettle_time = 0.05\nend_time = 0.05\n")
    code = cli.main(["run", str(cfg_path), "--out", str(tmp_path / "out"), "--no-progress", "--set", "solver.cg_max_iter=1"])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "relaxed start" in err and "CG did not converge" in err
    s = json.load(open(tmp_path / "out" / "summary.json"))
    assert s["status"] == "unstable" and s["steps"] == 0
    assert os.path.exists(tmp_path / "out" / "failure.vtp")


def test_runaway_speed_stops(tmp_path, capsys):
    """A run whose fluid passes solver.speed_max stops with exit code 3 and a message naming the
    key (here a bound of 1 mm/s, which the first steps off the lattice pass).  (The default bound
    itself: test_problem.py::test_speed_bound_default.)"""
    from scenes import SMALL_TANK

    cfgf = tmp_path / "tiny.toml"
    cfgf.write_text(SMALL_TANK)
    code = cli.main(["run", str(cfgf), "--out", str(tmp_path / "out"), "--no-progress", "--set", "solver.speed_max=0.001",
                     "--set", "run.end_time=0.05", "--set", "run.settle_time=0.0"])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "solver.speed_max" in err and "largest fluid speed" in err
    assert json.load(open(tmp_path / "out" / "summary.json"))["status"] == "unstable"


def test_neighbor_overflow_reallocates(tmp_path, monkeypatch):
    """A neighbour list sized too small overflows in the compiled loop; the host re-allocates and
    redoes the chunk, and the result equals a run that had enough room from the start."""
    over = {"l0": 0.04, "tank.length": 0.4, "tank.height": 0.4, "tank.fill_depth": 0.2,
            "probes.0.position": [0.0, 0.06], "probes.1.position": [0.4, 0.1], "solver.dt": 1e-3,
            "run.end_time": 0.05, "run.settle_time": 0.0, **F64}
    cfg = config.load(os.path.join(CONFIGS, "hydrostatic.toml"), over)
    ref = simulate.run(cfg, str(tmp_path / "ref"), progress=False)
    real = neighbors.allocate
    monkeypatch.setattr(neighbors, "allocate",
                        lambda *a, **k: real(*a, **{**k, "capacity_factor": 0.5, "min_capacity": 2}))
    small = simulate.run(cfg, str(tmp_path / "small"), progress=False)
    assert small["neighbor_reallocations"] >= 1 and ref["neighbor_reallocations"] == 0
    a, b = read_series(str(tmp_path / "ref" / "series.csv")), read_series(str(tmp_path / "small" / "series.csv"))
    np.testing.assert_allclose(a["P1"], b["P1"], rtol=1e-9)
    np.testing.assert_allclose(a["P2"], b["P2"], rtol=1e-9)


# ----------------------------------------------------------------------------- the one driver
# the small tank in 30-step chunks: the relaxed start (30 steps) and the run (120) span chunks
CHUNKED = {"run__chunk_steps": 30}


@pytest.fixture(scope="module")
def rolled():
    """(cfg, Problem, Rollout as numpy) of the small tank: simulate.rollout with remat='none', jitted."""
    cfg = small_cfg(**CHUNKED)
    prob = problem.build(cfg)
    r = jax.jit(lambda p: simulate.rollout(prob, p, remat="none"))(prob.params)
    return cfg, prob, jax.tree.map(np.asarray, r)


def _plain_loop(cfg):
    """The bare compiled chunk of mpsjax.problem driven by a plain loop over a config's steps (the
    relaxed start with its damped params, the clock set to 0, then the run), with none of the
    driver's records, files or checks.  Returns (final State, per-step probes (S, P))."""
    prob = problem.build(cfg)
    sc = Schedule.of(cfg)
    state = problem.init_state(prob.static, prob.consts, prob.params, sc.t0)
    fn, _ = problem.compiled_chunk(prob.static, sc.chunk, state, prob.params, prob.consts)
    p_s = problem.settle_params(cfg, prob.params)
    while int(state.step) < sc.settle:
        state, _ = fn(state, p_s, prob.consts, jnp.int32(sc.settle))
    state = state._replace(t=jnp.zeros_like(state.t), step=jnp.int32(0))
    probes = []
    while int(state.step) < sc.n_total:
        k = int(state.step)
        state, obs = fn(state, prob.params, prob.consts, jnp.int32(sc.n_total))
        probes.append(np.asarray(obs.probes)[: min(sc.chunk, sc.n_total - k)])
    return state, np.concatenate(probes)


def test_batch_of_one_is_bitwise_the_rollout(rolled):
    """A run (a batch of one through run_batch) equals, bit for bit, the pure rollout
    (simulate.rollout(problem.build(cfg), params, remat='none')): its series rows are the
    rollout's per-step probes averaged over each output interval; and its series and final state
    equal the bare compiled chunk of mpsjax.problem driven by a plain loop (positions, pressures)."""
    cfg, _, r = rolled
    res = simulate.run(cfg)
    state, probes = _plain_loop(cfg)
    m = Schedule.of(cfg).interval
    assert res["status"] == "ok" and r.probes.shape == probes.shape
    rows = lambda pr: np.array([pr[a: a + m].mean(axis=0) for a in range(0, pr.shape[0], m)])[:, 0]  # noqa: E731
    np.testing.assert_array_equal(res["series"]["P1"], rows(r.probes))
    np.testing.assert_array_equal(res["series"]["P1"], rows(probes))
    np.testing.assert_array_equal(np.asarray(res["state"].pos), np.asarray(state.pos))
    np.testing.assert_array_equal(np.asarray(res["state"].p), np.asarray(state.p))


def test_rollout_equals_the_driver(rolled):
    """The pure rollout (for jax.grad of one's own objective) gives the driver's per-step probes,
    with no failure (Result.OK, first_failed -1) and no neighbour overflow (neighbors.overflows of
    its demand)."""
    cfg, prob, r = rolled
    res = simulate.run_batch(cfg, jax.tree.map(lambda a: a[None], prob.params), problem=prob,
                             saveat=SaveAt(series=False, steps=("probes",)))
    assert int(r.result) == Result.OK and int(r.first_failed) == -1
    assert not bool(neighbors.overflows(prob.static.spec, r.demand))
    np.testing.assert_allclose(np.asarray(r.probes), res.steps["probes"][0], rtol=1e-10, atol=1e-8)


def test_rollout_demand_stops_at_the_first_failure():
    """simulate.demand_until_failure, the rollout's (reverse mode's) neighbour demand: the steps up
    to and including the first failed one count, the later ones (a blown-up state's hundreds of
    neighbours) do not, and none of a phase after a failed phase; reference: the demand by hand."""
    ok, bad = int(Result.OK), int(Result.SPEED)
    dem = neighbors.Demand(*(jnp.array([3, 5, 400, 900]) for _ in range(5)))
    peak = simulate.demand_until_failure(jnp.array([ok, bad, bad, ok]), dem, jnp.int32(ok))
    assert all(int(a) == 5 for a in peak)
    assert all(int(a) == 900 for a in simulate.demand_until_failure(jnp.array([ok] * 4), dem, jnp.int32(ok)))
    assert all(int(a) == 0 for a in simulate.demand_until_failure(jnp.array([ok] * 4), dem, jnp.int32(bad)))


SWAY = {"motion.kind": "sway", "motion.frequency": 6.0, "solver.precision": "float64", "solver.cg_tol": 1e-8}


@pytest.mark.slow  # the default suite's 10-minute budget (docs/measurements.md, the test suite)
def test_cfl_control_splits_steps_into_the_fixed_steps():
    """solver.dt_control = 'cfl' on the small swaying tank (float64): steps of 2e-3 s forced into two
    substeps (cfl_target 1e-4) are the fixed run at 1e-3 s, to rounding (final positions within
    1e-12 m; the substeps' clock restarts from each step's start); series.csv's dt reads 1e-3 and
    summary.json's time_step says every step was split.  A step that needs no split is the fixed
    step bit for bit (the cfl control at 1e-3 s, nothing reaching cfl_target 0.2).  With
    solver.substep_gamma = 'scaled' the split steps are the fixed 1e-3 s run at gamma / 4."""
    sw = dict(SWAY, **{"motion.sway_amplitude": 0.02})
    fixed = simulate.run(_small(sw, {"solver.dt": 1e-3}))
    split = simulate.run(_small(sw, {"solver.dt": 2e-3, "solver.dt_control": "cfl", "solver.cfl_target": 1e-4,
                                     "solver.max_substeps": 2, "solver.substep_gamma": "constant"}))
    assert fixed["status"] == split["status"] == "ok"
    np.testing.assert_allclose(np.asarray(split["state"].pos), np.asarray(fixed["state"].pos), rtol=0, atol=1e-12)
    np.testing.assert_allclose(split["series"]["dt"], 1e-3, rtol=1e-12)
    ts = split["time_step"]
    assert ts["control"] == "cfl" and ts["step"] == 2e-3 and ts["split_fraction"] == 1.0
    assert ts["substeps"] == 2 * split["steps"] and split["steps"] * 2 == fixed["steps"]
    same = simulate.run(_small(sw, {"solver.dt": 1e-3, "solver.dt_control": "cfl"}))
    assert same["time_step"]["split_fraction"] == 0.0
    np.testing.assert_array_equal(np.asarray(same["state"].pos), np.asarray(fixed["state"].pos))
    np.testing.assert_array_equal(same["series"]["P1"], fixed["series"]["P1"])
    # solver.substep_gamma = 'scaled': a step split in two has gamma / 4 in its substeps
    scaled = simulate.run(_small(sw, {"solver.dt": 2e-3, "solver.dt_control": "cfl", "solver.cfl_target": 1e-4,
                                      "solver.max_substeps": 2, "solver.substep_gamma": "scaled"}))
    quarter = simulate.run(_small(sw, {"solver.dt": 1e-3, "solver.gamma": 0.01 / 4}))
    np.testing.assert_allclose(np.asarray(scaled["state"].pos), np.asarray(quarter["state"].pos), rtol=0, atol=1e-12)
    assert np.abs(np.asarray(scaled["state"].pos) - np.asarray(fixed["state"].pos)).max() > 1e-9


@pytest.mark.slow  # the default suite's 10-minute budget (docs/measurements.md, the test suite)
def test_cfl_control_members_split_alone():
    """Two members of one batch (sway 5 mm and 40 mm, cfl_target 0.006, up to 4 substeps): the
    gentle one never splits and the fast one does, each member equals its own run (final
    positions within 1e-12 m), and the pure rollout (its substeps in a scan, for reverse mode)
    gives the driver's per-step probes (its substeps in a while loop)."""
    cfgs = [_small(SWAY, {"motion.sway_amplitude": a, "solver.dt": 2e-3, "solver.dt_control": "cfl",
                          "solver.cfl_target": 0.006, "solver.max_substeps": 4}) for a in (0.005, 0.04)]
    singles = [simulate.run(c) for c in cfgs]
    assert singles[0]["time_step"]["split_fraction"] == 0.0 and singles[1]["time_step"]["split_fraction"] > 0.5
    params_b = jax.tree.map(lambda *a: jnp.stack(a), *[problem.params_of(c) for c in cfgs])
    res = simulate.run_batch(cfgs[0], params_b, saveat=SaveAt(series=False, steps=("probes", "substeps")))
    for i in range(2):
        assert res.summaries[i]["time_step"]["substeps"] == singles[i]["time_step"]["substeps"]
        np.testing.assert_allclose(res.state.pos[i], np.asarray(singles[i]["state"].pos), rtol=0, atol=1e-12)
    r = simulate.rollout(problem.build(cfgs[1]), problem.params_of(cfgs[1]), remat="none")
    np.testing.assert_allclose(np.asarray(r.probes), res.steps["probes"][1], rtol=1e-9, atol=1e-6)


@pytest.mark.slow  # reverse mode through a whole run (the slow suite holds the reverse-mode tests)
def test_cfl_control_gradients_through_the_substeps():
    """Derivatives through split steps (steps of 2e-3 s forced into two substeps, float64):
    d(mean P1)/d(fluid.density) by the driver's forward mode (tangents through its
    lax.while_loop) equals jax.jvp and jax.grad of the pure rollout (its substeps in a scan with
    lax.cond, which reverse mode differentiates) to 1e-6 relative (reverse mode differentiates CG
    implicitly; measured 1.4e-8)."""
    from mpsjax import gradients, objectives
    from mpsjax.design import Design

    cfg = _small(dict(SWAY, **{"motion.sway_amplitude": 0.02}),
                 {"solver.dt": 2e-3, "solver.dt_control": "cfl", "solver.cfl_target": 1e-4, "solver.max_substeps": 2})
    prob = problem.build(cfg)
    obj = objectives.parse(cfg, "mean:P1")
    g, _ = gradients.forward(prob, Design.of(cfg, "fluid.density"), obj)
    assert g[0].status == "ok" and g[0].grad[0] > 0

    def f(rho):
        r = simulate.rollout(prob, problem.with_param(prob.params, "fluid.density", rho), remat="none")
        return objectives.evaluate(obj, cfg, r.probes, r.wall_force)

    val, tan = jax.jvp(f, (1000.0,), (1.0,))
    np.testing.assert_allclose([float(val), float(tan), float(jax.grad(f)(1000.0))], [g[0].value, g[0].grad[0], g[0].grad[0]],
                               rtol=1e-6)


def _small(base: dict, extra: dict):
    """small_cfg with dotted-key overrides."""
    return small_cfg(**{k.replace(".", "__"): v for k, v in {**base, **extra}.items()})
