"""Design gradients (mpsjax.gradients) against central finite differences of the same objective.

Reference: the secant (J(h + dh) - J(h - dh)) / (2 dh) of the full nonlinear run, float64, with
dh = 1e-7 m, small enough that no discrete switch (surface flag, hidden site) fires between the
two runs (at dh = 1e-5 they already differ).  Forward and reverse mode must match it within 5 %
over a short horizon (0.15 s after a 0.05 s relaxed start, 2-D, l0 = 0.02; measured: within 1e-8).
Over longer horizons the two part (experiments/gradient_horizon.py)."""
import json
import os

import pytest

from mpsjax import cli, gradients, objectives, problem
from mpsjax.config import ConfigError
from mpsjax.design import Design

from scenes import DESIGN_OVERRIDES, design_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
KEY = "baffles.0.height"


@pytest.fixture(scope="module")
def fd():
    cfg = design_config()
    prob = problem.build(cfg)
    res, regrown = gradients.finite_difference(prob, KEY, objectives.parse(cfg, "peak:P1"), 1e-7)
    # the Problem as regrown is handed back to the caller (gradients keeps none between calls)
    assert isinstance(regrown, problem.Problem) and regrown.cfg == cfg
    assert regrown.static.spec.capacity >= prob.static.spec.capacity
    return res


@pytest.mark.slow  # the default suite's 10-minute budget (docs/measurements.md, the test suite)
def test_forward_mode_matches_finite_difference(fd, capsys):
    """`mpsjax grad ... --mode forward` (in-process): JSON last line with value and grad."""
    args = ["grad", os.path.join(ROOT, "configs", "study_case2.toml"), "--param", KEY, "--objective", "peak:P1"]
    for k, v in DESIGN_OVERRIDES.items():
        args += ["--set", f"{k}={json.dumps(v) if not isinstance(v, bool) else str(v).lower()}"]
    assert cli.main(args) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert fd["status"] == ["ok", "ok"]
    assert out["status"] == "ok" and out["value"] == pytest.approx(0.5 * (fd["value_minus"] + fd["value_plus"]), rel=1e-6)
    assert abs(fd["fd"]) > 100.0  # a real slope (Pa/m), not a flat objective
    assert out["grad"] == pytest.approx(fd["fd"], rel=0.05)


@pytest.mark.slow
def test_reverse_mode_matches_finite_difference(fd):
    """jax.grad of the whole run, with jax.checkpoint on chunks and steps."""
    cfg = design_config()
    (r,), _ = gradients.reverse(problem.build(cfg), Design.of(cfg, [KEY]), objectives.parse(cfg, "peak:P1"))
    assert r.status == "ok"
    assert r.grad[0] == pytest.approx(fd["fd"], rel=0.05)


def test_gradient_errors():
    """The design inputs are checked where they are parsed (Design.of, objectives.parse), before a
    gradient function runs; reverse mode checks --remat."""
    cfg = design_config()
    with pytest.raises(ConfigError, match="--param"):
        Design.of(cfg, ["solver.dt"])
    with pytest.raises(ConfigError, match="--objective"):
        objectives.parse(cfg, "peak:P7")
    with pytest.raises(ConfigError, match="--remat"):
        gradients.reverse(problem.build(cfg), Design.of(cfg, [KEY]), objectives.parse(cfg, "peak:P1"), remat="sometimes")


def test_bundled_design_demo_is_the_tested_scene():
    """configs/design_demo.toml (the README's gradient and placement examples) is the scene these
    tests check against finite differences."""
    from mpsjax import config

    assert config.load("design_demo", {"run.progress": False}) == design_config()


@pytest.mark.slow  # the default suite's 10-minute budget (docs/measurements.md, the test suite)
def test_forward_mode_in_a_motion_parameter_after_a_relaxed_start():
    """d(peak P1)/d(roll amplitude) with run.settle_time > 0.  The amplitude reaches no step of the
    relaxed start (t < 0), so the pressure solve's tangent there has a zero right-hand side; its
    CG, warm-started from the last pressure, used to end in 0/0 and every motion parameter's
    forward-mode derivative came back NaN ('diverged').  Reference: the secant at 1e-6 degrees."""
    key = "motion.roll_amplitude"
    cfg = design_config(l0=0.04, baffles__0__thickness=0.04, run__end_time=0.05, run__settle_time=0.01,
                        run__peak_after=0.01)
    prob = problem.build(cfg)
    obj = objectives.parse(cfg, "peak:P1")
    (g,), _ = gradients.forward(prob, Design.of(cfg, [key]), obj)
    res, _ = gradients.finite_difference(prob, key, obj, 1e-6)
    assert g.status == "ok" and res["status"] == ["ok", "ok"]
    assert abs(res["fd"]) > 0.1  # Pa per degree: a real slope
    assert g.grad[0] == pytest.approx(res["fd"], rel=0.05)
