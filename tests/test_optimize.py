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
