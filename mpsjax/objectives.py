"""Design objectives computed from per-step observables, in ``jax.numpy`` (differentiable; they
also take NumPy arrays).

The probe objectives read the probe pressure box-filtered over each output interval
(``run.output_interval``), as ``series.csv`` and the reported peaks do, so that they can also be
computed afterwards from a run's or a sweep member's series (:func:`evaluate_rows`).

* ``peak:NAME`` — the smooth peak of probe NAME over a time window, by the *log-mean-exp* smooth
  maximum

      smax_tau(x) = tau log( (1/R) sum_k exp(x_k / tau) ),      max(x) - tau log R <= smax <= max(x),

  over the R rows whose mid-time lies in the window.  tau (Pa) is the temperature: as tau -> 0 it
  tends to the true (filtered) maximum, the ``peak_NAME`` column of a sweep; a larger tau averages
  over more of the highest rows and gives a smoother landscape (the derivative is a softmax-weighted
  mean of the rows' derivatives).  Default tau = 50 Pa (about 2 % of the Case 1 peak).  One run's
  raw peak is one impact: a random variable at the particle scale.
* ``cyclepeak:NAME`` — the mean over forcing cycles of each cycle's smooth peak: cycle k spans
  [k T, (k + 1) T), T = 2 pi / motion.frequency, and the cycles that lie wholly inside the window
  count.  Its default window starts after :data:`SKIP_CYCLES` cycles (the start-up transient of an
  impulsive start; ``--window`` moves it).  A mean of several impacts: steadier than ``peak:``.
* ``combined:W1*NAME1+W2*NAME2`` — a weighted sum of the probes' ``cyclepeak`` values (weights
  default 1: ``combined:P1+P2``).  To weigh each probe by the unbaffled tank's value, give its
  inverse as the weight.
* ``force:left`` / ``force:right`` — the time mean over the window of the pressure force on the tank
  face x = 0 / x = L (N per m of width in 2-D, N in 3-D; outward positive).
* ``mean:NAME`` — the time mean of probe NAME over the window (Pa).

The window is [run.peak_after, run.end_time] unless given (``cyclepeak``/``combined``: from
SKIP_CYCLES periods, if later).  JAX is imported on first use, so that parsing an objective (the
command line's checks) does not start it.
"""
from __future__ import annotations

import math
import numbers
from typing import NamedTuple

import numpy as np

from .config import Config, ConfigError
from .schedule import Schedule

DEFAULT_TEMPERATURE = 50.0  # Pa


SKIP_CYCLES = 2  # forcing cycles left out of cyclepeak/combined by default (the start-up transient)
KINDS = ("peak", "cyclepeak", "combined", "mean", "force")


class Objective(NamedTuple):
    """A parsed objective (:func:`parse`, once, at the edge): kind (one of KINDS), index (probe or
    face; combined: -1), text, unit, weights ((P,) per probe; combined only, else None), window
    ((t0, t1) s as given, checked; None: the default :func:`window_of`), temperature (Pa, of the
    smooth maximum)."""

    kind: str
    index: int
    text: str
    unit: str
    weights: tuple | None = None
    window: tuple | None = None
    temperature: float = DEFAULT_TEMPERATURE


def _bad(spec: str, why: str) -> ConfigError:
    return ConfigError("--objective", spec, why)


def parse(cfg: Config, spec: str, window=None, temperature: float = DEFAULT_TEMPERATURE) -> Objective:
    """'peak:P1', 'cyclepeak:P1', 'combined:P1+0.5*P2', 'mean:P2', 'force:left' or 'force:right'
    -> Objective (ConfigError naming --objective otherwise), with its window (s; None: the
    default) and temperature (Pa, > 0; ConfigError naming --window or --temperature)."""
    if not (isinstance(temperature, numbers.Real) and not isinstance(temperature, bool)
            and math.isfinite(temperature) and temperature > 0):
        raise ConfigError("--temperature", temperature, "must be > 0 (Pa)")
    obj = _parse_kind(cfg, spec)._replace(temperature=float(temperature))
    if window is not None:
        window = tuple(float(v) for v in window)
    window_of(cfg, window, obj)  # the window must hold what the objective reads
    return obj._replace(window=window)


def _parse_kind(cfg: Config, spec: str) -> Objective:
    names = [p.name for p in cfg.probes]
    kind, _, arg = spec.partition(":")
    need = f"probe must be one of {names}" if names else "the config has no [[probes]]"
    if kind in ("cyclepeak", "combined") and (cfg.motion.kind == "none" or cfg.motion.frequency <= 0):
        raise _bad(spec, f"{kind} needs a periodic motion (motion.kind != 'none', motion.frequency > 0) to define cycles")
    if kind in ("peak", "mean", "cyclepeak"):
        if arg not in names:
            raise _bad(spec, need)
        return Objective(kind, names.index(arg), spec, "Pa")
    if kind == "combined":
        w = [0.0] * len(names)
        terms = [t.strip() for t in arg.split("+")]
        if not arg or not all(terms):
            raise _bad(spec, "must be combined:W1*PROBE1+W2*PROBE2 (weights optional, e.g. combined:P1+P2)")
        for t in terms:
            c, _, n = t.rpartition("*")
            if n not in names:
                raise _bad(spec, f"{n!r}: {need}")
            try:
                c = float(c) if c else 1.0
            except ValueError:
                raise _bad(spec, f"weight {c!r} is not a number") from None
            if not (math.isfinite(c) and c > 0):
                raise _bad(spec, f"weight {c!r} must be a finite number > 0")
            w[names.index(n)] += c
        return Objective(kind, -1, spec, "Pa", tuple(w))
    if kind == "force":
        if arg not in ("left", "right"):
            raise _bad(spec, "force face must be 'left' (x = 0) or 'right' (x = L)")
        return Objective(kind, 0 if arg == "left" else 1, spec, "N/m" if cfg.dim == 2 else "N")
    raise _bad(spec, "must be peak:PROBE, cyclepeak:PROBE, combined:W1*PROBE1+W2*PROBE2, mean:PROBE, force:left or force:right")


def period(cfg: Config) -> float:
    """The forcing period T = 2 pi / motion.frequency, s."""
    return 2 * math.pi / cfg.motion.frequency


def smooth_max(x, temperature, mask=None):
    """log-mean-exp smooth maximum of x (R,) over the rows where mask (R,) bool is set, tau in x's
    unit; -> max(x[mask]) as tau -> 0, never above it."""
    import jax
    import jax.numpy as jnp

    x = jnp.asarray(x)
    mask = jnp.ones(x.shape, bool) if mask is None else jnp.asarray(mask)
    top = jnp.max(jnp.where(mask, x, -jnp.inf))
    top = jnp.where(jnp.isfinite(top), top, 0.0)
    top = jax.lax.stop_gradient(top)  # a constant shift of the reduction (exact either way)
    e = jnp.where(mask, jnp.exp((x - top) / temperature), 0.0)
    n = jnp.maximum(jnp.sum(mask), 1)
    return top + temperature * jnp.log(jnp.sum(e) / n)


def interval_means(values, m: int):
    """Box filter: per-step values (S, ...) -> means over consecutive groups of m steps (R, ...),
    R = ceil(S / m) (the last group may be shorter, as in series.csv)."""
    import jax.numpy as jnp

    values = jnp.asarray(values)
    S = values.shape[0]
    R = math.ceil(S / m)
    pad = R * m - S
    v = jnp.concatenate([values, jnp.zeros((pad,) + values.shape[1:], values.dtype)]) if pad else values
    counts = np.full(R, m, float)
    if pad:
        counts[-1] = m - pad
    return jnp.sum(v.reshape((R, m) + values.shape[1:]), axis=1) / jnp.asarray(counts).reshape((R,) + (1,) * (values.ndim - 1))


def window_of(cfg: Config, window=None, obj: Objective | None = None) -> tuple[float, float]:
    """The objective's window (s): given, or [run.peak_after, run.end_time] (cyclepeak and
    combined: from SKIP_CYCLES forcing periods, if later); checked.  A cycle objective's window
    must hold a whole cycle."""
    if window is None:
        a, b = cfg.run.peak_after, cfg.run.end_time
        if obj is not None and obj.kind in ("cyclepeak", "combined"):
            a = max(a, SKIP_CYCLES * period(cfg))
    else:
        a, b = window
    where = "--window" if window is not None else "run.end_time"
    if not (0 <= a < b <= cfg.run.end_time + 1e-12):
        raise ConfigError(where, f"{a:g},{b:g}", f"must satisfy 0 <= start < end <= run.end_time = {cfg.run.end_time:g}")
    if obj is not None and obj.kind in ("cyclepeak", "combined") and not cycles(cfg, (a, b)):
        T = period(cfg)
        raise ConfigError(where, f"{a:g},{b:g}", f"holds no whole forcing cycle (T = {T:.4g} s, the first "
                                                 f"{SKIP_CYCLES} left out by default): lengthen the run or widen the window")
    return float(a), float(b)


def cycles(cfg: Config, window) -> list[tuple[float, float]]:
    """The forcing cycles [k T, (k + 1) T) that lie wholly inside window (a, b), s."""
    T = period(cfg)
    a, b = window
    k0, k1 = math.ceil(a / T - 1e-9), math.floor(b / T + 1e-9)
    return [(k * T, (k + 1) * T) for k in range(k0, k1)]


def row_times(cfg: Config, S: int) -> np.ndarray:
    """Mid-times (R,) s of the output intervals of S steps (the ``time`` column of series.csv)."""
    return np.array(Schedule.of(cfg).row_times(S))


def evaluate_rows(obj: Objective, cfg: Config, rows, t_mid):
    """A probe objective (peak, cyclepeak, combined, mean) from output-interval rows (R, P) Pa
    with mid-times t_mid (R,) s: the series.csv columns of the probes.  Differentiable in rows."""
    import jax.numpy as jnp

    rows, t_mid = jnp.asarray(rows), np.asarray(t_mid, float)
    a, b = window_of(cfg, obj.window, obj)
    temperature = obj.temperature

    def smax(x, lo, hi):
        mask = (t_mid >= lo) & (t_mid <= hi) if hi >= b else (t_mid >= lo) & (t_mid < hi)
        if not mask.any():
            raise ConfigError("--window", f"{lo:g},{hi:g}", "holds no output interval: widen it")
        return smooth_max(x, temperature, mask)

    if obj.kind == "peak":
        return smax(rows[:, obj.index], a, b)
    if obj.kind == "mean":
        mask = (t_mid >= a) & (t_mid <= b)
        return jnp.sum(jnp.where(mask, rows[:, obj.index], 0.0)) / max(int(mask.sum()), 1)
    cyc = cycles(cfg, (a, b))
    per = lambda i: sum(smax(rows[:, i], lo, hi) for lo, hi in cyc) / len(cyc)  # noqa: E731
    if obj.kind == "cyclepeak":
        return per(obj.index)
    if obj.kind == "combined":
        return sum(w * per(i) for i, w in enumerate(obj.weights) if w)
    raise ConfigError("--objective", obj.text, "is not a probe objective (force: needs the per-step wall force)")


def evaluate(obj: Objective, cfg: Config, probes, wall_force):
    """The objective's value from per-step probes (S, P) Pa and wall_force (S, 2) (steps 1..S at
    t = k dt).  Differentiable in both."""
    import jax.numpy as jnp

    dt = cfg.solver.dt
    if obj.kind in ("peak", "cyclepeak", "combined"):
        m = Schedule.of(cfg).interval
        S = probes.shape[0]
        return evaluate_rows(obj, cfg, interval_means(jnp.asarray(probes), m), row_times(cfg, S))
    a, b = window_of(cfg, obj.window, obj)
    x = jnp.asarray(probes)[:, obj.index] if obj.kind == "mean" else jnp.asarray(wall_force)[:, obj.index]
    t = (1 + np.arange(x.shape[0])) * dt
    mask = (t >= a) & (t <= b)
    return jnp.sum(jnp.where(mask, x, 0.0)) / max(int(mask.sum()), 1)
