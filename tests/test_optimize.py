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
