"""Projected-Adam placement (mpsjax.optimize) against a fine sweep of the same objective.

Reference: the fine sweep itself — the optimiser's best point, from three starts, must lie within
one sweep spacing of the height at which the sweep's objective is lowest."""
import numpy as np
import pytest

from mpsjax import gradients, objectives, optimize, problem, simulate
from mpsjax.config import ConfigError
from mpsjax.design import Design

from scenes import design_config

KEY, OBJ, BOUNDS = "baffles.0.height", "peak:P1", (0.05, 0.28)


def fine_sweep(cfg, n=12):
    vals = np.linspace(*BOUNDS, n)
    params, _ = Design.of(cfg, [KEY]).params(problem.build(cfg).params, vals[:, None])
    run = simulate.run_batch(cfg, params, saveat=gradients.OBJECTIVE_SAVE)
    obj = objectives.parse(cfg, OBJ)
    J = [float(objectives.evaluate(obj, cfg, run.steps["probes"][i], run.steps["wall_force"][i])) for i in range(n)]
    return vals, np.array(J)


@pytest.mark.slow
def test_optimizer_lands_near_best_of_fine_sweep(tmp_path):
    cfg = design_config()
    vals, J = fine_sweep(cfg)
    spacing = vals[1] - vals[0]
    res = optimize.optimize(cfg, KEY, objectives.parse(cfg, OBJ), BOUNDS, starts=3, iters=8, out_dir=str(tmp_path))
    best = res["best"]
    assert best is not None and abs(best["param"] - vals[np.argmin(J)]) <= spacing + 1e-9, (vals, J, best)
    assert best["objective"] <= J.min() + 0.02 * abs(J.min())
    assert (tmp_path / "history.csv").exists()


def test_optimizer_input_errors():
    cfg = design_config()
    obj = objectives.parse(cfg, OBJ)
    with pytest.raises(ConfigError, match="--bounds"):
        optimize.parse_bounds("0.3,0.1")
    with pytest.raises(ConfigError, match="baffles.0.height"):
        optimize.optimize(cfg, KEY, obj, (0.05, 0.9))
    with pytest.raises(ConfigError, match="--starts"):
        optimize.optimize(cfg, KEY, obj, BOUNDS, starts=[0.01])


def test_step_scale_follows_the_gradients_significance():
    assert optimize.step_scale("ok", 3.0) == (1.0, "step")
    assert optimize.step_scale("ok", -1.5) == (pytest.approx(0.75), "shrunk")
    assert optimize.step_scale("ok", 0.4) == (0.0, "held: not significant")
    assert optimize.step_scale("ok", None) == (1.0, "step (no stderr)")
    assert optimize.step_scale("unstable", 9.0) == (0.0, "held: unstable")
    assert optimize.step_scale("ok", 0.1, min_z=0) == (1.0, "step")


def test_optimizer_holds_on_noise_and_stops_when_no_start_is_significant(tmp_path, monkeypatch):
    """The optimiser's trace with an estimator of known z: start 0 has a significant slope, start 1
    none; once start 0 is at the bound's flat part nothing is significant and it stops early."""
    from mpsjax import estimators

    calls = []

    def fake(prob, key, obj, x, estimator, **kw):
        calls.append(np.array(x, float))
        out = []
        for v in x:  # J = (v - 0.1)^2 for v > 0.1, flat (noise only) below; stderr 0.01
            g = 2 * (v - 0.1) * 100 if v > 0.1 + 1e-3 else 0.001
            out.append(estimators.Estimate(float(v), estimator, float(max(v - 0.1, 0) ** 2), g, 0.01, g / 0.01, 3, 0.0, "ok",
                                           "", 8, 8.0, [], {}))
        return out, prob

    monkeypatch.setattr(estimators, "estimate", fake)
    cfg = design_config()
    res = optimize.optimize(cfg, KEY, objectives.parse(cfg, OBJ), BOUNDS, starts=[0.2, 0.08], iters=30, lr=0.05,
                            estimator="smoothed", out_dir=str(tmp_path))
    h = res["history"]
    first = [r for r in h if r["iteration"] == 0]
    assert first[0]["action"] == "step" and first[1]["action"].startswith("held")
    assert all(r["param"] == pytest.approx(0.08) for r in h if r["start"] == 1)  # never moved on noise
    assert res["stopped"] is not None and "no start has a significant gradient" in res["stopped"]
    assert len(calls) < 31  # stopped before the 30 iterations
    header = (tmp_path / "history.csv").read_text().splitlines()[0].split(",")
    assert {"z", "step_scale", "action"} <= set(header)
    with pytest.raises(ConfigError, match="--min-z"):
        optimize.optimize(cfg, KEY, objectives.parse(cfg, OBJ), BOUNDS, min_z=-1)


def test_random_direction_optimizer_walks_to_a_two_parameter_minimum_and_holds_on_noise():
    """optimize_directions on an analytic landscape of (height, length) with a minimum at
    (0.25, 0.32) m and seeded noise shared within a pair (common random numbers): from two starts
    it ends nearer the minimum than it began, inside the bounds, with members counted as
    (iterations + 1) x starts x 2 pairs; on noise alone every start is held and it stops.
    Reference: the landscape's known minimum."""
    cfg = design_config()
    keys = ["baffles.0.height", "baffles.0.length"]
    bounds = [(0.20, 0.30), (0.24, 0.36)]
    A = np.array([[4.0e5, 0.0], [0.0, 2.0e5]])
    best = np.array([0.25, 0.32])
    calls = []

    def landscape(noise):
        def evaluate(rows):
            calls.append(len(rows))
            x, seed = rows[:, :2], rows[:, 2]
            common = np.array([np.random.default_rng(int(s)).normal(0, noise) for s in seed])  # per seed: CRN
            J = 3000 + 0.5 * np.einsum("mi,ij,mj->m", x - best, A, x - best) + common
            return J, np.array(["ok"] * len(rows))
        return evaluate

    obj = objectives.parse(cfg, "mean:P1")
    res = optimize.optimize_directions(cfg, keys, obj, bounds, starts=[[0.21, 0.25], [0.29, 0.35]], iters=12, pairs=4,
                                       lr=0.1, evaluate=landscape(5.0))
    first = [h for h in res["history"] if h["iteration"] == 0]
    last = res["final"]
    for a, b in zip(first, last):
        assert np.linalg.norm(np.subtract(b["x"], best)) < 0.5 * np.linalg.norm(np.subtract(a["x"], best)), (a["x"], b["x"])
        assert all(lo <= v <= hi for v, (lo, hi) in zip(b["x"], bounds))
    assert res["members"] == sum(calls) == 13 * 2 * 2 * 4 and first[0]["action"] == "step"
    rng = np.random.default_rng(7)

    def noise_only(rows):  # no slope at all: independent noise of 50 Pa
        return 3000 + rng.normal(0, 50, len(rows)), np.array(["ok"] * len(rows))

    flat = optimize.optimize_directions(cfg, keys, obj, bounds, starts=2, iters=5, pairs=4, evaluate=noise_only)
    assert flat["stopped"] is not None and len(flat["history"]) < 6 * 2
    assert all(h["action"].startswith("held") for h in flat["history"] if h["iteration"] == flat["history"][-1]["iteration"])
    with pytest.raises(ConfigError, match="pairs"):
        optimize.optimize_directions(cfg, keys, obj, bounds, pairs=2, evaluate=landscape(0.0))
