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
