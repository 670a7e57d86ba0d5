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
to); ``sample_argmin(s, grid, l0, n)`` -> draws of the minimiser over a grid.
"""
from __future__ import annotations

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


def inputs(values, l0s, bounds, l0_ref: float) -> np.ndarray:
    """(N, 2) GP inputs of design values (N,) at spacings l0s (N,) (m): (u, v) of the docstring."""
    lo, hi = bounds
    values = np.asarray(values, float)
    l0s = np.broadcast_to(np.asarray(l0s, float), values.shape)
    return np.stack([(values - lo) / (hi - lo), np.log(l0_ref / l0s)], axis=1).astype(np.float32)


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

    k_u = tinygp.transforms.Subspace(0, tinygp.kernels.ExpSquared(scale=h["lu"]))
    k_v = tinygp.transforms.Subspace(1, tinygp.kernels.ExpSquared(scale=h["lv"]))
    mean = lambda x: h["c0"] + h["c1"] * x[1]  # noqa: E731
    kernel = h["amp"] ** 2 * k_u * k_v + h["off"] ** 2 * k_v
    return tinygp.GaussianProcess(kernel, jnp.asarray(X), diag=jnp.asarray(noise), mean=mean)


def fit(values, l0s, y, noise_var, bounds, *, l0_ref: float | None = None, steps: int = FIT_STEPS) -> Surrogate:
    """Fit the surrogate to members: design values (N,), their l0 (N,) m, objective values y (N,)
    (e.g. Pa), each member's noise variance (N,) (y's unit squared: its level's pooled variance
    over seeds), within bounds (lo, hi).  l0_ref defaults to the largest l0 (the coarsest level).
    Needs N >= 3 finite values (ValueError otherwise)."""
    import jax
    import jax.numpy as jnp
    import optax

    values, l0s, y = (np.asarray(a, float) for a in (values, l0s, y))
    noise_var = np.broadcast_to(np.asarray(noise_var, float), y.shape)
    ok = np.isfinite(y) & np.isfinite(noise_var)
    if ok.sum() < 3:
        raise ValueError(f"the surrogate needs at least 3 finite members, got {int(ok.sum())}")
    values, l0s, y, noise_var = values[ok], l0s[ok], y[ok], noise_var[ok]
    l0_ref = float(np.max(l0s)) if l0_ref is None else float(l0_ref)
    y_mean, y_std = float(np.mean(y)), float(np.std(y)) or 1.0
    X = inputs(values, l0s, bounds, l0_ref)
    ys = ((y - y_mean) / y_std).astype(np.float32)
    noise = np.maximum(noise_var / y_std ** 2, 1e-4).astype(np.float32)

    def loss(theta):
        return -_gp(_hyper(theta), X, noise).log_probability(jnp.asarray(ys))

    opt = optax.adam(0.05)

    @jax.jit
    def run(theta):
        def body(carry, _):
            th, st = carry
            g = jax.grad(loss)(th)
            upd, st = opt.update(g, st, th)
            return (optax.apply_updates(th, upd), st), None

        (th, _), _ = jax.lax.scan(body, (theta, opt.init(theta)), None, length=steps)
        return th, loss(th)

    best = None
    for lu0 in (0.0, -0.6):  # two starts of the design length scale (long and short): the better one
        theta = {"amp": jnp.float32(0.0), "off": jnp.float32(0.0), "lu": jnp.float32(lu0), "lv": jnp.float32(0.0),
                 "c0": jnp.float32(0.0), "c1": jnp.float32(0.0)}
        th, nll = run(theta)
        if best is None or float(nll) < best[1]:
            best = (th, float(nll))
    hyper = {k: float(v) for k, v in _hyper(best[0]).items()}
    hyper["neg_log_likelihood"] = best[1]
    return Surrogate(hyper, X, ys, noise, tuple(float(b) for b in bounds), l0_ref, y_mean, y_std)


def _conditioned(s: Surrogate, values, l0):
    import jax.numpy as jnp

    h = {k: jnp.float32(s.hyper[k]) for k in ("amp", "off", "lu", "lv", "c0", "c1")}
    Xt = inputs(values, l0, s.bounds, s.l0_ref)
    return _gp(h, s.X, s.noise).condition(jnp.asarray(s.y), jnp.asarray(Xt)).gp


def predict(s: Surrogate, values, l0: float):
    """Latent mean (M,) and standard deviation (M,) of the objective at design values (M,) and
    spacing l0, in the objective's unit (the noise-free landscape: what the mean over many seeds
    would be)."""
    gp = _conditioned(s, values, l0)
    mu = np.asarray(gp.loc, float) * s.y_std + s.y_mean
    sd = np.sqrt(np.maximum(np.asarray(gp.variance, float), 0.0)) * s.y_std
    return mu, sd


def sample_argmin(s: Surrogate, grid, l0: float, n: int = 2000, seed: int = 0) -> np.ndarray:
    """n draws of the minimiser over ``grid`` (M,) of the latent landscape at l0 (posterior
    samples): (n,) design values.  Their spread is the uncertainty of 'the best value'."""
    import jax

    grid = np.asarray(grid, float)
    draws = np.asarray(_conditioned(s, grid, l0).sample(jax.random.PRNGKey(seed), (n,)))
    return grid[np.argmin(draws, axis=1)]


def credible_minimisers(s: Surrogate, grid, l0: float, mass: float = 0.95, n: int = 2000, seed: int = 0):
    """The smallest set of grid values (M,) that holds ``mass`` of the posterior probability of
    being the minimiser at l0: (bool mask (M,), probability (M,)).  A shift common to a whole
    level cancels here, where it would widen every value's own interval."""
    grid = np.asarray(grid, float)
    am = sample_argmin(s, grid, l0, n, seed)
    prob = np.array([np.mean(np.isclose(am, g)) for g in grid])
    order = np.argsort(-prob, kind="stable")
    keep = np.zeros(len(grid), bool)
    keep[order[: int(np.searchsorted(np.cumsum(prob[order]), mass - 1e-12) + 1)]] = True
    return keep & (prob > 0), prob
