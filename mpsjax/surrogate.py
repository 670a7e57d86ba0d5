"""A Gaussian-process surrogate of a noisy design objective over (design value, resolution).

The multi-fidelity search (:mod:`mpsjax.search`) runs members at several particle spacings l0
and asks, before it runs the next finer level, which design values that level could still find
best.  The surrogate answers from every member run so far: a Gaussian process over

    x = (u, v),   u = (value - lo) / (hi - lo)   (the design value, 0..1 over the bounds)
                  v = ln(l0_ref / l0)            (the resolution: 0 at the coarsest level)

with the kernel  a^2 exp(-(du)^2 / 2 lu^2) exp(-(dv)^2 / 2 lv^2) + b^2 exp(-(dv)^2 / 2 lv^2):
levels close in ln l0 share their landscape (the first term), and each level may sit higher or
lower as a whole (the second: an offset common to every design value of a level, so that an
unknown level shift does not blur which value is lowest), a mean linear in v (the levels' mean
moves, e.g. P1 rises 11-16 % from l0 = 0.03 to 0.01), and a known per-member noise
variance (each level's pooled variance over seeds: the realisations' scatter, not fitted).  The
hyperparameters (a, b, lu, lv and the mean's two coefficients) maximise the marginal likelihood
(``optax.adam`` on their logarithms, bounded); the objective is standardised first.

The GP itself (kernels, Cholesky conditioning, likelihood, posterior samples) is tinygp's
(Foreman-Mackey et al., a small JAX library): no home-made linear algebra here.  Everything runs
in float32 on standardised data, with the measured noise on the diagonal (noise / range is
0.05-0.2 in the study's landscape, so the system is well conditioned).

``fit(values, l0s, y, noise_var, bounds)`` -> :class:`Surrogate`; ``predict(s, values, l0)`` ->
the latent mean and standard deviation (the noise-free objective: what more seeds would average
to); ``sample_argmin(s, grid, l0, n)`` -> draws of the minimiser over a grid;
``thompson_batch(s, candidates, l0, q, exclude)`` -> the next q candidates to run.

Several design parameters (K of them: e.g. a baffle's height and length) take values (N, K) and
bounds [(lo, hi)] * K: u becomes the K unit coordinates, with one length scale each (an ARD
squared exponential), and grids are (M, K) rows.  One parameter keeps the (N,) / (lo, hi) forms.
"""
from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

# bounds of the hyperparameters (standardised units): the design length scale in units of the
# bounds' range (0.03: about the study's finest feature of 0.01 m over 0.25 m; 2: a straight
# line), the resolution length scale in ln l0 (0.1: levels independent; 10: one landscape)
LU_BOUNDS = (0.03, 2.0)
LV_BOUNDS = (0.1, 10.0)
AMP_BOUNDS = (0.05, 4.0)  # the landscape's own scale, standardised: about 1
OFFSET_BOUNDS = (0.01, 10.0)
FIT_STEPS = 400


class Surrogate(NamedTuple):
    """A fitted surrogate: hyperparameters (dict of floats), the training inputs X (N, 2) and
    standardised targets (N,), the noise variances (N,) (standardised), the bounds (lo, hi), the
    reference l0 (the coarsest level), and the standardisation (y_mean, y_std), in the
    objective's unit."""

    hyper: dict
    X: np.ndarray
    y: np.ndarray
    noise: np.ndarray
    bounds: tuple
    l0_ref: float
    y_mean: float
    y_std: float


def design_bounds(bounds) -> np.ndarray:
    """(K, 2) bounds of K design parameters from (lo, hi) (K = 1) or [(lo, hi)] * K."""
    b = np.asarray(bounds, float).reshape(-1, 2)
    if np.any(b[:, 1] <= b[:, 0]):
        raise ValueError(f"each design bound needs lo < hi, got {b.tolist()}")
    return b


def inputs(values, l0s, bounds, l0_ref: float) -> np.ndarray:
    """(N, K + 1) GP inputs of design values (N,) or (N, K) at spacings l0s (N,) (m): the K unit
    coordinates u and v of the docstring."""
    b = design_bounds(bounds)
    values = np.asarray(values, float).reshape(-1, len(b))
    l0s = np.broadcast_to(np.asarray(l0s, float), values.shape[:1])
    u = (values - b[:, 0]) / (b[:, 1] - b[:, 0])
    return np.concatenate([u, np.log(l0_ref / l0s)[:, None]], axis=1).astype(np.float32)


def _squash(z, lohi):
    """Unconstrained z -> a value inside (lo, hi), log-uniform."""
    import jax.numpy as jnp

    lo, hi = math.log(lohi[0]), math.log(lohi[1])
    return jnp.exp(lo + (hi - lo) * (0.5 + 0.5 * jnp.tanh(z)))


def _hyper(theta) -> dict:
    return {"amp": _squash(theta["amp"], AMP_BOUNDS), "off": _squash(theta["off"], OFFSET_BOUNDS),
            "lu": _squash(theta["lu"], LU_BOUNDS),
            "lv": _squash(theta["lv"], LV_BOUNDS), "c0": theta["c0"], "c1": theta["c1"]}


def _gp(h: dict, X, noise):
    import jax.numpy as jnp
    import tinygp

    K = X.shape[1] - 1
    if K == 1:
        k_u = tinygp.transforms.Subspace(0, tinygp.kernels.ExpSquared(scale=jnp.reshape(h["lu"], ())))
    else:  # ARD: the first K coordinates, each over its own length scale (a (K, K + 1) projection)
        proj = jnp.concatenate([jnp.diag(1.0 / jnp.asarray(h["lu"])), jnp.zeros((K, 1), jnp.float32)], axis=1)
        k_u = tinygp.transforms.Linear(proj, tinygp.kernels.ExpSquared())
    k_v = tinygp.transforms.Subspace(K, tinygp.kernels.ExpSquared(scale=h["lv"]))
    mean = lambda x: h["c0"] + h["c1"] * x[K]  # noqa: E731
    kernel = h["amp"] ** 2 * k_u * k_v + h["off"] ** 2 * k_v
    return tinygp.GaussianProcess(kernel, jnp.asarray(X), diag=jnp.asarray(noise), mean=mean)


PAD_NOISE = 1.0e6  # standardised noise variance of fit(pad=...)'s inert members: their weight is 1e-6


@functools.lru_cache(maxsize=None)
def _fit_loop(steps: int):
    """The jitted marginal-likelihood fit: (theta, X, ys, noise) -> (theta, nll) after ``steps``
    Adam steps (one compilation per input shape, shared by every fit)."""
    import jax
    import jax.numpy as jnp
    import optax

    opt = optax.adam(0.05)

    def loss(theta, X, ys, noise):
        return -_gp(_hyper(theta), X, noise).log_probability(ys)

    @jax.jit
    def run(theta, X, ys, noise):
        def body(carry, _):
            th, st = carry
            g = jax.grad(loss)(th, X, ys, noise)
            upd, st = opt.update(g, st, th)
            return (optax.apply_updates(th, upd), st), None

        (th, _), _ = jax.lax.scan(body, (theta, opt.init(theta)), None, length=steps)
        return th, loss(th, X, ys, noise)

    return run


def fit(values, l0s, y, noise_var, bounds, *, l0_ref: float | None = None, steps: int = FIT_STEPS,
        pad: int | None = None) -> Surrogate:
    """Fit the surrogate to members: design values (N,) (or (N, K) for K parameters), their l0 (N,)
    m, objective values y (N,) (e.g. Pa), each member's noise variance (N,) (y's unit squared: its
    level's pooled variance over seeds), within bounds (lo, hi) (or [(lo, hi)] * K).  l0_ref
    defaults to the largest l0 (the coarsest level).  Needs N >= 3 finite values (ValueError
    otherwise).  pad: fit with N padded to a multiple of pad by inert members (noise PAD_NOISE), so
    that a search whose N grows by a few each round compiles once per multiple (the recorded
    neg_log_likelihood then holds the pads' near-constant terms too)."""
    import jax.numpy as jnp

    b = design_bounds(bounds)
    K = len(b)
    y = np.asarray(y, float)
    values = np.asarray(values, float).reshape(len(y), K)
    l0s = np.broadcast_to(np.asarray(l0s, float), y.shape)
    noise_var = np.broadcast_to(np.asarray(noise_var, float), y.shape)
    ok = np.isfinite(y) & np.isfinite(noise_var) & np.all(np.isfinite(values), axis=1)
    if ok.sum() < 3:
        raise ValueError(f"the surrogate needs at least 3 finite members, got {int(ok.sum())}")
    values, l0s, y, noise_var = values[ok], l0s[ok], y[ok], noise_var[ok]
    l0_ref = float(np.max(l0s)) if l0_ref is None else float(l0_ref)
    y_mean, y_std = float(np.mean(y)), float(np.std(y)) or 1.0
    X = inputs(values, l0s, bounds, l0_ref)
    ys = ((y - y_mean) / y_std).astype(np.float32)
    noise = np.maximum(noise_var / y_std ** 2, 1e-4).astype(np.float32)

    run = _fit_loop(steps)
    Xf, ysf, noisef = X, ys, noise
    if pad:  # inert members (zero target, a huge noise) up to a multiple of pad: one compilation per size
        n_pad = -len(ys) % int(pad)
        Xf = np.concatenate([X, np.zeros((n_pad, X.shape[1]), np.float32)])
        ysf = np.concatenate([ys, np.zeros(n_pad, np.float32)])
        noisef = np.concatenate([noise, np.full(n_pad, PAD_NOISE, np.float32)])

    best = None
    for lu0 in (0.0, -0.6):  # two starts of the design length scale (long and short): the better one
        theta = {"amp": jnp.float32(0.0), "off": jnp.float32(0.0), "lu": jnp.full((K,), lu0, jnp.float32), "lv": jnp.float32(0.0),
                 "c0": jnp.float32(0.0), "c1": jnp.float32(0.0)}
        th, nll = run(theta, jnp.asarray(Xf), jnp.asarray(ysf), jnp.asarray(noisef))
        if best is None or float(nll) < best[1]:
            best = (th, float(nll))
    hyper = {k: (np.asarray(v, float).tolist() if np.ndim(v) else float(v)) for k, v in _hyper(best[0]).items()}
    if K == 1:
        hyper["lu"] = hyper["lu"][0]
    hyper["neg_log_likelihood"] = best[1]
    bounds_out = tuple(map(float, b[0])) if K == 1 else tuple(tuple(map(float, r)) for r in b)
    return Surrogate(hyper, X, ys, noise, bounds_out, l0_ref, y_mean, y_std)


SAMPLE_JITTER = 1e-4  # standardised variance added to the posterior's diagonal for draws (float32 Cholesky
                      # of a smooth kernel over a dense 2-D grid; a standard deviation of 1 % of y's)


def _conditioned(s: Surrogate, values, l0, jitter: float | None = None):
    import jax.numpy as jnp

    h = {k: jnp.asarray(s.hyper[k], jnp.float32) for k in ("amp", "off", "lu", "lv", "c0", "c1")}
    Xt = inputs(values, l0, s.bounds, s.l0_ref)
    diag = None if jitter is None else jnp.full(len(Xt), jitter, jnp.float32)
    return _gp(h, s.X, s.noise).condition(jnp.asarray(s.y), jnp.asarray(Xt), diag=diag).gp


def predict(s: Surrogate, values, l0: float):
    """Latent mean (M,) and standard deviation (M,) of the objective at design values (M,) (or
    (M, K)) and spacing l0, in the objective's unit (the noise-free landscape: what the mean over
    many seeds would be)."""
    gp = _conditioned(s, values, l0)
    mu = np.asarray(gp.loc, float) * s.y_std + s.y_mean
    sd = np.sqrt(np.maximum(np.asarray(gp.variance, float), 0.0)) * s.y_std
    return mu, sd


def _draws(s: Surrogate, grid, l0: float, n: int, seed: int) -> np.ndarray:
    """(n, M) posterior draws of the latent landscape (standardised) over grid (M,) or (M, K)."""
    import jax

    grid = np.asarray(grid, float)
    jitter = None if grid.ndim == 1 else SAMPLE_JITTER  # one parameter: as before (26-point grids draw fine)
    d = np.array(_conditioned(s, grid, l0, jitter).sample(jax.random.PRNGKey(seed), (n,)))
    if not np.all(np.isfinite(d)):
        raise FloatingPointError("posterior draws are not finite (the grid's covariance is not positive definite in float32)")
    return d


def sample_argmin(s: Surrogate, grid, l0: float, n: int = 2000, seed: int = 0) -> np.ndarray:
    """n draws of the minimiser over ``grid`` (M,) (or (M, K)) of the latent landscape at l0
    (posterior samples): (n,) design values (or (n, K)).  Their spread is the uncertainty of 'the
    best value'."""
    grid = np.asarray(grid, float)
    return grid[np.argmin(_draws(s, grid, l0, n, seed), axis=1)]


def minimiser_probability(s: Surrogate, grid, l0: float, n: int = 2000, seed: int = 0) -> np.ndarray:
    """(M,) posterior probability that each grid point (M,) or row (M, K) is the landscape's
    minimiser at l0 (from n posterior draws)."""
    idx = np.argmin(_draws(s, grid, l0, n, seed), axis=1)
    return np.bincount(idx, minlength=len(np.asarray(grid))) / n


def credible_minimisers(s: Surrogate, grid, l0: float, mass: float = 0.95, n: int = 2000, seed: int = 0):
    """The smallest set of grid values (M,) (or rows (M, K)) that holds ``mass`` of the posterior
    probability of being the minimiser at l0: (bool mask (M,), probability (M,)).  A shift common
    to a whole level cancels here, where it would widen every value's own interval."""
    prob = minimiser_probability(s, grid, l0, n, seed)
    order = np.argsort(-prob, kind="stable")
    keep = np.zeros(len(prob), bool)
    keep[order[: int(np.searchsorted(np.cumsum(prob[order]), mass - 1e-12) + 1)]] = True
    return keep & (prob > 0), prob


def thompson_batch(s: Surrogate, candidates, l0: float, q: int, exclude=None, n: int = 2000, seed: int = 0) -> list[int]:
    """Indices of the next q candidates (M,) or (M, K) to run at l0, by batch Thompson sampling:
    each of n posterior draws votes for its minimiser among the candidates not in ``exclude``
    ((M,) bool: e.g. those already run), and the q with the most votes are taken (fewer if fewer
    get a vote).  Where the minimiser is likely among the excluded ones, few votes are cast: see
    :func:`minimiser_probability` for the stopping side."""
    cand = np.asarray(candidates, float)
    ex = np.zeros(len(cand), bool) if exclude is None else np.asarray(exclude, bool)
    if ex.all():
        return []
    d = _draws(s, cand, l0, n, seed)
    d[:, ex] = np.inf
    votes = np.bincount(np.argmin(d, axis=1), minlength=len(cand)).astype(float)
    votes[ex] = -1.0
    order = np.argsort(-votes, kind="stable")
    return [int(i) for i in order[:q] if votes[i] > 0]
