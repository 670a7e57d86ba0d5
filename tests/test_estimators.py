"""Long-horizon gradient estimators (mpsjax.estimators).

References: the smoothed estimator's slope is checked against the least-squares slope of the same
points (numpy.polyfit) and against the exact derivative of a Gaussian-smoothed quadratic,
J_sigma(h) = a + b h + c (h^2 + sigma^2), J_sigma' = b + 2 c h; on a simulated scene its members'
objective values are recomputed by an independent sweep of the same points and seeds, and the
central difference of the smoothed objective from those members must equal the estimator's
output.  The windowed estimator with one window spanning the run and no relaxed start must equal
forward-mode exact (nothing to restart); with short windows it must differ."""
import math

import numpy as np
import pytest

from mpsjax import estimators, gradients, objectives, optimize, problem, simulate
from mpsjax.config import ConfigError
from mpsjax.design import Design

from scenes import design_config

KEY, OBJ = "baffles.0.height", "peak:P1"


def test_smoothed_slope_is_the_least_squares_slope_and_exact_for_a_quadratic():
    a, b, c, h, sigma = 1.3, -2.0, 5.0, 0.15, 0.02
    J = lambda x: a + b * x + c * x ** 2  # noqa: E731
    for n in (2, 3, 6):
        eps = estimators.stratified_normals(n)
        assert np.all(eps > 0) and np.all(np.diff(eps) > 0)
        jp, jm = J(h + sigma * eps), J(h - sigma * eps)
        g, se = estimators.smoothed_slope(eps, sigma, jp, jm)
        assert g == pytest.approx(b + 2 * c * h, rel=1e-12)  # the smoothed quadratic's derivative
        assert se == pytest.approx(0.0, abs=1e-9)  # no noise, no spread
        x = np.concatenate([h + sigma * eps, h - sigma * eps])
        assert g == pytest.approx(np.polyfit(x, J(x), 1)[0], rel=1e-10)
    rng = np.random.default_rng(0)  # noise: the jackknife error is of the size of the slope's scatter
    eps = estimators.stratified_normals(8)
    gs = []
    for _ in range(400):
        jp = J(h + sigma * eps) + rng.normal(0, 0.01, 8)
        jm = J(h - sigma * eps) + rng.normal(0, 0.01, 8)
        gs.append(estimators.smoothed_slope(eps, sigma, jp, jm))
    g, se = np.array(gs).T
    assert np.std(g) == pytest.approx(np.median(se), rel=0.35)
    # one pair: a central difference over 2 sigma eps
    g1, _ = estimators.smoothed_slope(eps[:1], sigma, [J(h + sigma * eps[0])], [J(h - sigma * eps[0])])
    assert g1 == pytest.approx((J(h + sigma * eps[0]) - J(h - sigma * eps[0])) / (2 * sigma * eps[0]), rel=1e-12)


def test_direction_slope_recovers_a_gradient_and_its_error():
    """The random-direction estimator: one parameter, the same slope as smoothed_slope; two, exact
    for a quadratic (the antithetic pair cancels the even part) and, with noise of known spread,
    95 % intervals (Student's t on dof = n - K) that cover the true gradient about 95 % of the time.
    Reference: the analytic gradient of J."""
    eps = estimators.stratified_normals(5)
    jp, jm = 1 + 2 * (0.1 + 0.02 * eps) ** 2, 1 + 2 * (0.1 - 0.02 * eps) ** 2
    g1, _ = estimators.smoothed_slope(eps, 0.02, jp, jm)
    g, cov, dof = estimators.direction_slope(eps[:, None], [0.02], jp, jm)
    assert g[0] == pytest.approx(g1, rel=1e-12) and dof == 4
    x0, sig = np.array([0.26, 0.30]), np.array([0.01, 0.016])
    A = np.array([[4.0e4, 1.0e4], [1.0e4, 2.0e4]])
    J = lambda x: 3000 + (x - [0.25, 0.32]) @ A @ (x - [0.25, 0.32]) / 2  # noqa: E731
    true = A @ (x0 - [0.25, 0.32])
    U = estimators.random_directions(6, 2, 3)
    g, cov, dof = estimators.direction_slope(U, sig, [J(x0 + sig * u) for u in U], [J(x0 - sig * u) for u in U])
    assert g == pytest.approx(true, rel=1e-9) and dof == 4 and np.abs(cov).max() < 1e-12
    assert estimators.random_directions(6, 2, 3) == pytest.approx(U)  # the same seed, the same directions
    rng = np.random.default_rng(1)
    hits, zs = 0, []
    for trial in range(400):
        U = estimators.random_directions(8, 2, 100 + trial)
        jp = [J(x0 + sig * u) + rng.normal(0, 30.0) for u in U]
        jm = [J(x0 - sig * u) + rng.normal(0, 30.0) for u in U]
        g, cov, dof = estimators.direction_slope(U, sig, jp, jm)
        se = np.sqrt(np.diag(cov))
        hits += int(abs(g[0] - true[0]) <= 2.447 * se[0])  # t(0.975, 6)
        zs.append(estimators.combined_z(g - true, cov, dof))  # the null: calibrated like a normal z
    assert 0.91 <= hits / 400 <= 0.99
    assert 0.015 <= np.mean(np.array(zs) >= 1.96) <= 0.09
    assert estimators.combined_z([3.0], [[1.0]]) == pytest.approx(3.0, rel=1e-5) and estimators.combined_z([1.0], None) is None
    # one slope on dof = 4: the t distribution's 97.5 % point 2.776 is z = 1.96
    assert estimators.combined_z([2.776], [[1.0]], 4) == pytest.approx(1.96, abs=2e-3)
    assert estimators.direction_slope(U[:2], sig, [0, 0], [0, 0])[1] is None  # n <= K: no error


@pytest.fixture(scope="module")
def smoothed_run():
    cfg = design_config()
    res, prob = estimators.estimate(problem.build(cfg), KEY, objectives.parse(cfg, OBJ), [0.12, 0.2], "smoothed",
                                    sigma=0.01, pairs=2)
    return cfg, res, prob


@pytest.mark.slow  # the default suite's 10-minute budget (docs/measurements.md, the test suite)
def test_smoothed_estimator_equals_central_difference_of_its_members(smoothed_run):
    """The members are rerun by a sweep (same heights, same seeds); the least-squares slope of the
    smoothed objective over them, a weighted central difference, equals the estimator's."""
    cfg, res, prob = smoothed_run
    for est in res:
        r = est.as_dict()  # the JSON shape: the options (sigma, pairs, seeds) at the top level
        assert r["sigma"] == est.options["sigma"] and r["z"] == est.z
        eps = np.asarray(r["samples"]["eps"])
        pts = [(r["at"] + s * r["sigma"] * e, seed) for e, seed in zip(eps, r["seeds"]) for s in (1, -1)]
        params, _ = Design.of(cfg, [KEY, "run.seed"]).params(prob.params, np.array(pts))
        run = simulate.run_batch(cfg, params, saveat=gradients.OBJECTIVE_SAVE)
        obj = objectives.parse(cfg, OBJ)
        J = np.array([float(objectives.evaluate(obj, cfg, run.steps["probes"][i], run.steps["wall_force"][i]))
                      for i in range(len(pts))]).reshape(-1, 2)
        np.testing.assert_allclose(J[:, 0], r["samples"]["plus"], rtol=1e-9)
        np.testing.assert_allclose(J[:, 1], r["samples"]["minus"], rtol=1e-9)
        cd = np.sum(eps * (J[:, 0] - J[:, 1])) / (2 * r["sigma"] * np.sum(eps ** 2))
        assert r["grad"] == pytest.approx(cd, rel=1e-9)
        assert r["value"] == pytest.approx(J.mean(), rel=1e-9)
        assert r["cost_forward_runs"] == 4 and r["status"] == "ok"
        assert r["stderr"] is not None and math.isfinite(r["stderr"]) and r["stderr"] >= 0


@pytest.mark.slow  # the default suite's 10-minute budget (docs/measurements.md, the test suite)
def test_every_estimator_reports_a_standard_error_and_its_cost(smoothed_run):
    _, sm, prob = smoothed_run
    obj = objectives.parse(prob.cfg, OBJ)
    (ex,), prob = estimators.estimate(prob, KEY, obj, [0.15], "exact", seeds=[1, 2])
    (wi,), prob = estimators.estimate(prob, KEY, obj, [0.15], "windowed", seeds=[1, 2], window_s=0.05)
    for r in (sm[0], ex, wi):
        assert r.status == "ok" and math.isfinite(r.grad) and math.isfinite(r.stderr) and r.stderr > 0
        assert r.cost_forward_runs > 0 and "warnings" in r.as_dict()
    assert ex.cost_forward_runs == 2 * (1 + estimators.TANGENT_COST["exact"])
    assert wi.cost_forward_runs == 2 * (1 + estimators.TANGENT_COST["windowed"]) > ex.cost_forward_runs
    (one,), prob = estimators.estimate(prob, KEY, obj, [0.15], "exact")  # one realisation: no spread to report
    assert one.stderr is None and "--seeds" in one.stderr_note
    assert not ex.warnings  # 0.2 s differentiated: inside the horizon
    long = design_config(run__end_time=1.2)
    with pytest.raises(ConfigError, match="--pairs"):
        estimators.estimate(problem.build(long), KEY, objectives.parse(long, OBJ), [0.15], "smoothed", pairs=1)
    w = estimators.differentiated_time(long, "exact", None)
    assert w == pytest.approx(1.25) and w > estimators.EXACT_HORIZON_S


@pytest.mark.slow  # the default suite's 10-minute budget (docs/measurements.md, the test suite)
def test_windowed_with_one_window_is_exact_and_restarts_change_it():
    cfg = design_config(run__settle_time=0.0)
    design, obj, prob = Design.of(cfg, [KEY]), objectives.parse(cfg, OBJ), problem.build(cfg)
    (ex,), prob = gradients.forward(prob, design, obj, [[0.15]])
    (whole,), prob = gradients.forward(prob, design, obj, [[0.15]], tangent_restart=10 ** 6)
    (short,), prob = gradients.forward(prob, design, obj, [[0.15]], tangent_restart=20)
    assert whole.value == ex.value and whole.grad[0] == pytest.approx(ex.grad[0], rel=1e-12)
    assert short.value == ex.value and abs(short.grad[0] - ex.grad[0]) > 1e-3 * abs(ex.grad[0])


@pytest.mark.slow  # 24 forward runs, about 74 s of a worker's time: kept out of the 10-minute default suite
def test_optimizer_with_the_smoothed_estimator_stays_in_bounds_and_counts_cost(tmp_path):
    cfg = design_config()
    lo, hi = 0.1, 0.2
    res = optimize.optimize(cfg, KEY, objectives.parse(cfg, OBJ), (lo, hi), starts=[0.11, 0.19], iters=2,
                            estimator="smoothed", pairs=2,
                            sigma=0.01, lr=0.2, out_dir=str(tmp_path),  # a large step: the bounds must hold it
                            min_z=0)  # every step whole (the significance rule: test_optimize)
    assert all(lo <= h["param"] <= hi for h in res["history"])
    assert res["cost_forward_runs"] == 3 * 2 * 4  # 3 evaluations x 2 starts x 2 pairs x 2 sides
    assert res["best"] is not None and res["best"]["stderr"] is not None
    assert "cost_forward_runs" in (tmp_path / "history.csv").read_text().splitlines()[0]
