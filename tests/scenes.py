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
# gradients part from finite differences over longer horizons), float64.  Shared by test_sweep, test_gradients, test_optimize and the notebook
# test, so they share one compilation.
DESIGN_OVERRIDES = {
    "l0": 0.02, "baffles.0.thickness": 0.02, "baffles.0.height": 0.15, "solver.dt": 1e-3,
    "run.end_time": 0.15, "run.settle_time": 0.05, "run.output_interval": 0.01, "run.peak_after": 0.02,
    "motion.roll_amplitude": 2.0, "solver.precision": "float64", "run.progress": False,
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
