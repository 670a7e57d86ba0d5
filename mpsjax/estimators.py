"""Gradient estimators of a design objective over long horizons, where the exact derivative of
one run stops meaning anything (the particle dynamics are chaotic: a tangent grows about
55 s^-1, ``experiments/gradient_horizon.py``).

Each estimator returns, per design point h (a value of one traced key), an :class:`Estimate` with ``value``
(the objective's estimate), ``grad`` (d value / d h), ``stderr`` (of grad; None where one
realisation gives no spread), ``dof`` (its degrees of freedom: a 95 % interval is
grad +- t_{0.975, dof} stderr, Student's t, since a few pairs or seeds estimate it),
``value_stderr``, ``cost_forward_runs`` (forward-run equivalents:
primal member-runs, a tangent counted as :data:`TANGENT_COST` of one, by estimator), ``members``, ``status``
and ``warnings``.  Status: 'ok'; 'unstable' (a run failed a check); 'diverged' (the runs
finished but a tangent left the floating-point range: no gradient is reported).

* ``exact`` — forward mode (:func:`mpsjax.gradients.forward`) of the whole run, relaxed start
  included, averaged over ``seeds`` (realisations, ``run.seed``).  Shown to agree with finite
  differences up to about :data:`EXACT_HORIZON_S` of differentiated time; past it the result is
  reported with a warning.
* ``smoothed`` — the derivative of the Gaussian-smoothed objective J_sigma(h) = E[J(h + sigma e, xi)]
  (e ~ N(0, 1), xi the realisation).  n antithetic pairs h +- sigma e_i with stratified |e_i|
  (the half-normal's quantiles (i + 1/2) / n) share a seed within a pair (common random numbers).
  The slope is the least-squares slope of J over the 2n points,

      g = sum_i e_i (J(h + sigma e_i) - J(h - sigma e_i)) / (2 sigma sum_i e_i^2),

  exact for a J quadratic in h (then equal to J_sigma'(h)); its standard error is the pairs'
  jackknife.  Every member of every point runs in one batched call.  Zero-order: no tangent, no
  horizon (Metz et al. 2021; Suh et al. 2022 on zero- against first-order estimates).
* ``windowed`` — forward-mode tangents restarted at zero at every window boundary (W s, from the
  primal state there; the relaxed start is not differentiated): each window's share of the
  objective differentiated and summed, averaged over seeds.  Truncated backpropagation through
  time in forward form: biased (it drops the influence of the parameter on the state a window
  inherits), with a bias that shrinks as W grows while its variance grows past the horizon.
"""
from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np

from . import objectives
from .config import Config, ConfigError
from .traced import member_configs

ESTIMATORS = ("exact", "smoothed", "windowed")
EXACT_HORIZON_S = 1.0  # s of differentiated time (relaxed start + run) within which forward and reverse
# mode were shown to equal finite differences (experiments/gradient_horizon.py: 0.5-2 s, by scene)
TANGENT_COST = {"exact": 0.9, "windowed": 1.8}  # forward-run equivalents of one tangent direction beside
# its primal, measured on the estimator each applies to (Case 2, l0 = 0.03, 10 s, 2 CPU devices, one
# session; primal: the smoothed estimator's 48 members in 1005 s, 20.9 s each): exact, 12 forward-mode
# members in 472 s = 1.88 primal member-runs each; windowed (tangents restarted every window), 12 members
# in 680 / 707 / 721 s at W = 0.5 / 0.25 / 0.1 s = 2.70 / 2.81 / 2.87 each (the restarts' extra work).
# experiments/results/design/README.md's cost table; reverse mode uses the exact figure.
DEFAULT_PAIRS = 4
DEFAULT_WINDOW_S = 0.5


def default_sigma(lo: float, hi: float) -> float:
    """The default smoothing width: a tenth of the parameter's range (lo, hi)."""
    return 0.1 * (hi - lo)


def check_options(estimator: str, *, sigma=None, pairs=None, window_s=None, seeds=None, mode="forward") -> None:
    """ConfigError naming the option (--estimator, --sigma, --pairs, --window-s, --seeds, --mode)."""
    if estimator not in ESTIMATORS:
        raise ConfigError("--estimator", estimator, f"must be one of {ESTIMATORS}")
    if sigma is not None and not (math.isfinite(sigma) and sigma > 0):
        raise ConfigError("--sigma", sigma, "must be a number > 0 (the parameter's unit)")
    if pairs is not None and (int(pairs) != pairs or pairs < 2):
        raise ConfigError("--pairs", pairs, "must be a whole number >= 2 (a standard error needs two pairs)")
    if window_s is not None and not (math.isfinite(window_s) and window_s > 0):
        raise ConfigError("--window-s", window_s, "must be a number of seconds > 0")
    if seeds is not None and (not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0):
        raise ConfigError("--seeds", seeds, "must be distinct whole numbers >= 0")
    if estimator == "smoothed" and seeds is not None and pairs is not None and len(seeds) != pairs:
        raise ConfigError("--seeds", seeds, f"smoothed: one seed per pair ({pairs} pairs)")
    if mode != "forward" and estimator != "exact":
        raise ConfigError("--mode", mode, f"only the exact estimator has a reverse mode ({estimator} is forward mode)")


def stratified_normals(n: int) -> np.ndarray:
    """|e_i| (n,): the half-normal's quantiles at (i + 1/2) / n, i = 0..n-1 (stratified draws of |N(0, 1)|)."""
    from statistics import NormalDist

    nd = NormalDist()
    return np.array([nd.inv_cdf(0.5 + 0.5 * (i + 0.5) / n) for i in range(n)])


def smoothed_slope(eps, sigma: float, j_plus, j_minus) -> tuple[float, float | None]:
    """(slope, jackknife standard error) of the antithetic pairs: eps (n,), J at h + sigma eps and
    h - sigma eps (n,) each.  slope = sum e (J+ - J-) / (2 sigma sum e^2): the least-squares slope
    of J over the 2n points.  The error is None for one pair."""
    e, jp, jm = (np.asarray(x, float) for x in (eps, j_plus, j_minus))
    num, den = e * (jp - jm), 2 * sigma * e ** 2
    g = num.sum() / den.sum()
    n = len(e)
    if n < 2:
        return float(g), None
    loo = np.array([(num.sum() - num[i]) / (den.sum() - den[i]) for i in range(n)])
    se = float(np.sqrt((n - 1) / n * np.sum((loo - loo.mean()) ** 2)))
    return float(g), se


def random_directions(n: int, K: int, seed: int) -> np.ndarray:
    """(n, K) directions u_i ~ N(0, I_K) for :func:`direction_slope` (numpy's generator at
    ``seed``: the same seed gives the same directions, so a resumed or repeated point is the same)."""
    return np.random.default_rng(seed).standard_normal((n, K))


def direction_slope(U, sigma, j_plus, j_minus):
    """The gradient of the Gaussian-smoothed objective from antithetic pairs along random
    directions: U (n, K) unit-free directions, sigma (K,) the smoothing widths (the parameters'
    units), J at x + sigma*u_i and x - sigma*u_i (n,) each.  The half-differences
    d_i = (J+_i - J-_i) / 2 are regressed on X = U * sigma (least squares, no intercept: the
    antithetic pair cancels the even part of J), g = (X^T X)^-1 X^T d, exact for J quadratic in x;
    with one parameter it is :func:`smoothed_slope`'s slope.  Returns (g (K,), cov (K, K) or None,
    dof): cov = s^2 (X^T X)^-1, s^2 the residuals' mean square over dof = n - K (None where n <= K)."""
    U, sigma = np.atleast_2d(np.asarray(U, float)), np.asarray(sigma, float).reshape(-1)
    d = 0.5 * (np.asarray(j_plus, float) - np.asarray(j_minus, float))
    X = U * sigma[None, :]
    n, K = X.shape
    g, *_ = np.linalg.lstsq(X, d, rcond=None)
    dof = n - K
    if dof < 1:
        return g, None, 0
    s2 = float(np.sum((d - X @ g) ** 2) / dof)
    return g, s2 * np.linalg.inv(X.T @ X), dof


def combined_z(g, cov, dof: int | None = None) -> float | None:
    """The gradient's significance as one number, comparable with one parameter's |g| / stderr:
    the normal z with the same two-sided p-value as Hotelling's T^2 = g^T cov^-1 g of K slopes
    estimated on ``dof`` degrees of freedom (T^2 / K against F(K, dof); dof None: T^2 against
    chi^2(K)).  With K = 1 and dof None it is |g| / stderr.  None without a covariance."""
    if cov is None:
        return None
    from statistics import NormalDist

    import jax.scipy.special as jsp

    g = np.atleast_1d(np.asarray(g, float))
    K = len(g)
    try:
        t2 = float(max(0.0, g @ np.linalg.solve(np.atleast_2d(cov), g)))
    except np.linalg.LinAlgError:
        return None
    if dof is None:
        p = float(jsp.gammaincc(K / 2.0, t2 / 2.0))
    else:
        p = float(jsp.betainc(dof / 2.0, K / 2.0, dof / (dof + t2))) if t2 > 0 else 1.0
    if p <= 0.0:
        return float("inf")
    return float(-NormalDist().inv_cdf(p / 2.0)) if p < 1.0 else 0.0  # the lower tail: exact for small p


def _mean_se(x) -> tuple[float, float | None]:
    x = np.asarray(x, float)
    return float(x.mean()), (float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else None)


def cost(estimator: str, members: int, mode: str = "forward", directions: int = 1) -> float:
    """Forward-run equivalents of one point's members: smoothed, one per member; exact and
    windowed, a primal and one tangent per direction per member (reverse mode: a forward pass,
    its recomputation and a backward pass of about a tangent's cost, for any number of
    directions)."""
    if estimator == "smoothed":
        return float(members)
    if mode == "reverse":
        return members * (2.0 + TANGENT_COST["exact"])
    return members * (1.0 + directions * TANGENT_COST[estimator])


def horizon_warnings(cfg: Config, estimator: str, window_s: float | None = None) -> list[str]:
    """The warning (a list of 0 or 1 lines) that exact or windowed tangents are carried past
    EXACT_HORIZON_S."""
    horizon = differentiated_time(cfg, estimator, window_s)
    if estimator not in ("exact", "windowed") or horizon <= EXACT_HORIZON_S + 1e-12:
        return []
    what = "the relaxed start and the run" if estimator == "exact" else "each window"
    return [f"{estimator}: tangents are carried over {horizon:g} s ({what}), past the {EXACT_HORIZON_S:g} s "
            "within which exact gradients were shown to equal finite differences: chaotic growth makes "
            "this derivative that of one realisation, not of the design (use --estimator smoothed)"]


def differentiated_time(cfg: Config, estimator: str, window_s: float | None) -> float:
    """Seconds of dynamics a tangent is carried over: exact, the relaxed start and the run;
    windowed, one window."""
    if estimator == "windowed":
        return min(window_s, cfg.run.end_time)
    return cfg.run.settle_time + cfg.run.end_time


class Estimate(NamedTuple):
    """One design point's estimate: at (the key's value), estimator; value (the objective's
    estimate), grad (d value / d h) and stderr (its standard error; None where one realisation
    gives no spread), z = grad / stderr (None without a stderr), dof (a 95 % interval is grad +-
    t_{0.975, dof} stderr), value_stderr; status ('ok', 'unstable', 'diverged') and message;
    members (member-runs), cost_forward_runs (forward-run equivalents), warnings; options (sigma,
    pairs, seeds, mode, window_s as used); samples (the per-member values and gradients); stderr_note (why no stderr, if so);
    wall_s (this point's share of the wall time)."""

    at: float
    estimator: str
    value: float | None
    grad: float | None
    stderr: float | None
    z: float | None
    dof: int | None
    value_stderr: float | None
    status: str
    message: str
    members: int
    cost_forward_runs: float
    warnings: list
    options: dict
    samples: dict | None = None
    stderr_note: str = ""
    wall_s: float = 0.0

    def as_dict(self) -> dict:
        """JSON-able: the fields, with the options spread out at the top level."""
        d = self._asdict()
        d.update(d.pop("options"))
        return d


def _estimate(at, estimator, options, members, cost_, warnings, *, status, message="", value=None, grad=None, stderr=None,
              dof=None, value_stderr=None, samples=None, note="") -> Estimate:
    z = grad / stderr if (grad is not None and stderr) else None
    return Estimate(float(at), estimator, value, grad, stderr, z, dof, value_stderr, status, message, members, cost_,
                    list(warnings), options, samples, note)


def estimate(problem, key: str, obj, at, estimator: str = "exact", *, sigma: float | None = None,
             pairs: int = DEFAULT_PAIRS, seeds=None, window_s: float = DEFAULT_WINDOW_S, mode: str = "forward",
             devices=None, progress: bool = False) -> tuple[list[Estimate], object]:
    """The estimator's value and gradient of objective ``obj`` (a parsed
    :class:`mpsjax.objectives.Objective`) with respect to traced ``key`` at each design point of
    ``at`` (M,), all points' members in one batched run of ``problem`` (a
    :class:`mpsjax.problem.Problem`).  sigma: the smoothing width (default a tenth of the key's
    largest value, at least 1e-3); pairs, seeds (default: smoothed 1..pairs, one per pair; exact
    and windowed [config's run.seed]); window_s: the windowed estimator's window, s.  Returns
    (one :class:`Estimate` per point, the Problem as regrown)."""
    at = np.atleast_1d(np.asarray(at, float))
    check_options(estimator, sigma=sigma, pairs=pairs, window_s=window_s, seeds=seeds, mode=mode)
    wall0 = time.perf_counter()
    if estimator == "smoothed":
        out, problem = _smoothed(problem, key, obj, at, sigma, pairs, seeds, devices, progress)
    else:
        out, problem = _seeded(problem, key, obj, at, estimator, seeds, window_s, mode, devices, progress)
    wall = time.perf_counter() - wall0
    return [r._replace(wall_s=wall / len(out)) for r in out], problem


def _smoothed(problem, key, obj, at, sigma, pairs, seeds, devices, progress):
    """The smoothed estimator at each point of at: antithetic pairs in one batched run."""
    from . import gradients  # JAX from here on
    from .design import Design

    cfg = problem.cfg
    warnings = horizon_warnings(cfg, "smoothed")
    sigma = sigma if sigma is not None else max(1e-3, 0.1 * float(np.abs(at).max()))
    eps = stratified_normals(pairs)
    sd = list(seeds) if seeds is not None else list(range(1, pairs + 1))
    rows = np.array([[h + s * sigma * e, seed] for h in at for e, seed in zip(eps, sd) for s in (1.0, -1.0)])
    try:
        member_configs(cfg, key, rows[:, 0])
    except ConfigError as e:
        raise ConfigError("--sigma", sigma, f"takes a member outside {key}'s valid range ({e})") from None
    params_b, _ = Design.of(cfg, [key, "run.seed"]).params(problem.params, rows)
    run = gradients.design_run(problem, params_b, devices=devices, progress=progress, desc="smoothed estimator")
    J = np.array([float(objectives.evaluate(obj, cfg, run.steps["probes"][i], run.steps["wall_force"][i]))
                  for i in range(len(rows))]).reshape(len(at), pairs, 2)
    status = np.array(run.status).reshape(len(at), pairs, 2)
    opts = {"sigma": sigma, "pairs": pairs, "seeds": sd}
    out = []
    for j, h in enumerate(at):
        ok = (status[j] == "ok").all(axis=1)
        args = (h, "smoothed", opts, 2 * pairs, cost("smoothed", 2 * pairs), warnings)
        if ok.sum() < 2:
            out.append(_estimate(*args, status="unstable", message=f"{int((~ok).sum())} of {pairs} pairs had an unstable member"))
            continue
        g, se = smoothed_slope(eps[ok], sigma, J[j, ok, 0], J[j, ok, 1])
        v, vse = _mean_se(J[j, ok].mean(axis=1))
        out.append(_estimate(*args, status="ok", value=v, grad=g, stderr=se, value_stderr=vse, dof=int(ok.sum()) - 1,
                             message="" if ok.all() else f"{int((~ok).sum())} pair(s) left out: a member was unstable",
                             samples={"plus": J[j, :, 0].tolist(), "minus": J[j, :, 1].tolist(), "eps": eps.tolist()}))
    return out, problem._replace(static=run.static)


def _seeded(problem, key, obj, at, estimator, seeds, window_s, mode, devices, progress):
    """The exact or windowed estimator at each point of at: the mean over seeds of forward (or
    reverse) mode gradients, every member in one batched run."""
    from . import gradients  # JAX from here on
    from .design import Design

    cfg = problem.cfg
    sd = list(seeds) if seeds is not None else [int(cfg.run.seed)]
    rows = np.array([[h, s] for h in at for s in sd])
    if mode == "reverse":
        res, problem = gradients.reverse(problem, Design.of(cfg, [key, "run.seed"]), obj, rows)
    else:
        restart = 0
        if estimator == "windowed":
            restart = int(round(window_s / cfg.solver.dt))
            if restart < 1:
                raise ConfigError("--window-s", window_s, f"must be at least one step (solver.dt = {cfg.solver.dt:g} s)")
        res, problem = gradients.forward(problem, Design.of(cfg, [key]), obj, rows[:, :1], devices=devices,
                                         progress=progress, seeds=rows[:, 1], tangent_restart=restart)
    opts = {"seeds": sd, "mode": mode, **({"window_s": window_s} if estimator == "windowed" else {})}
    warnings, horizon, n = horizon_warnings(cfg, estimator, window_s), differentiated_time(cfg, estimator, window_s), len(sd)
    out = []
    for j, h in enumerate(at):
        rs = res[j * n: (j + 1) * n]
        args = (h, estimator, opts, n, cost(estimator, n, mode), warnings)
        finished = [r for r in rs if r.status in ("ok", "diverged")]
        ok = [r for r in rs if r.status == "ok"]
        samples = {"grad": [r.grad[0] if r.grad is not None else None for r in rs], "value": [r.value for r in rs]}
        if not finished:
            out.append(_estimate(*args, status="unstable", message=rs[0].message))
        elif len(ok) < len(finished):  # the runs finished; their derivative is not finite
            v, vse = _mean_se([r.value for r in finished])
            bad = [r.message for r in finished if r.status == "diverged"]
            out.append(_estimate(*args, status="diverged", value=v, value_stderr=vse, samples=samples,
                                 message=f"{len(bad)} of {len(finished)} realisation(s) finished with a derivative that is not "
                                         f"finite over {horizon:g} s of differentiated time ({bad[0]})"))
        else:
            g, se = _mean_se([r.grad[0] for r in ok])
            v, vse = _mean_se([r.value for r in ok])
            out.append(_estimate(*args, status="ok", value=v, grad=g, stderr=se, value_stderr=vse, dof=len(ok) - 1,
                                 samples=samples, message="" if len(ok) == n else f"{n - len(ok)} seed(s) left out: unstable",
                                 note="" if se is not None else "one realisation: give two or more --seeds for a standard error"))
    return out, problem
