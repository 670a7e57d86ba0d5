"""Gradient-based placement: minimise an objective over one traced parameter within bounds.

Projected Adam (``optax.adam`` then ``optax.projections.projection_box`` onto [lo, hi]) from
several starting values at once: every iteration evaluates all starts in one batched simulation
with the chosen gradient estimator (:mod:`mpsjax.estimators`: ``exact`` forward mode,
``smoothed`` antithetic pairs around each start, ``windowed`` restarted tangents), so a 3-start
optimisation costs one batched run per iteration; its cost in forward-run equivalents is
counted and reported.  A start whose run goes unstable keeps its place (zero step) and is
marked in the history.  The answer is the best point evaluated by any start.

The step follows the gradient's significance z = g / stderr (:func:`step_scale`): Adam's
update is taken whole where |z| >= ``min_z`` (default 2), scaled by |z| / min_z where
min_z / 2 <= |z| < min_z, and held (zero) below that, so that a start does not walk on noise;
an estimate without a standard error (one realisation of ``exact``) steps whole and says so.
When every start is held the optimisation stops early: no start has a gradient to follow.  The
history's ``z``, ``step_scale`` and ``action`` columns show each decision.

Outputs (``out_dir``): ``history.csv`` (iteration, start, parameter, objective, gradient, status),
``summary.json``; ``mpsjax optimize`` adds ``history.png`` (parameter and objective against iteration).
"""
from __future__ import annotations

import os
import sys
import time

import numpy as np
import optax

from . import io, objectives
from .config import Config, ConfigError, to_toml
from .traced import member_configs


def parse_bounds(text: str) -> tuple[float, float]:
    """'lo,hi' -> (lo, hi) with lo < hi (ConfigError naming --bounds otherwise)."""
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError("--bounds", text, "must be 'lo,hi' (two numbers)") from None
    if not lo < hi:
        raise ConfigError("--bounds", text, "must have lo < hi")
    return lo, hi


def parse_starts(text: str, bounds: tuple[float, float]):
    """'3' -> 3 (a count >= 1, spread inside the bounds); 'v1,v2,...' -> those values, each inside
    the bounds (ConfigError naming --starts otherwise)."""
    lo, hi = bounds
    t = text.strip()
    if t.isdigit():
        if int(t) < 1:
            raise ConfigError("--starts", text, "must be a count >= 1 or a comma-separated list of values")
        return int(t)
    try:
        vals = [float(v) for v in t.split(",") if v.strip()]
        if not vals:
            raise ValueError
    except ValueError:
        raise ConfigError("--starts", text, "must be a count >= 1 or a comma-separated list of values") from None
    if any(not lo <= v <= hi for v in vals):
        raise ConfigError("--starts", text, f"values must lie in the bounds [{lo:g}, {hi:g}]")
    return vals


MIN_Z = 2.0  # |grad / stderr| at or above which Adam's step is taken whole


def step_scale(status: str, z: float | None, min_z: float = MIN_Z) -> tuple[float, str]:
    """(factor on Adam's update, action) for one start's estimate: status not 'ok' -> (0, 'held:
    STATUS'); z None (no standard error) -> (1, 'step (no stderr)'); |z| >= min_z -> (1,
    'step'); min_z / 2 <= |z| < min_z -> (|z| / min_z, 'shrunk'); below -> (0, 'held: not
    significant'); min_z = 0 turns the rule off."""
    if status != "ok":
        return 0.0, f"held: {status}"
    if z is None or min_z <= 0:
        return 1.0, "step (no stderr)" if z is None else "step"
    a = abs(z)
    if a >= min_z:
        return 1.0, "step"
    if a >= min_z / 2:
        return a / min_z, "shrunk"
    return 0.0, "held: not significant"


def optimize(cfg: Config, key: str, obj: objectives.Objective, bounds: tuple[float, float], starts=3, *, iters: int = 15,
             lr: float | None = None, out_dir: str | None = None, progress: bool = False, estimator: str = "exact",
             sigma: float | None = None, pairs: int | None = None, seeds=None, window_s: float | None = None,
             min_z: float = MIN_Z) -> dict:
    """Minimise objective ``obj`` (parsed, :func:`mpsjax.objectives.parse`) over traced ``key`` in
    ``bounds`` from ``starts`` (a count, spread evenly inside the bounds, or a list of values).
    lr: Adam's step (default (hi - lo) / 10, in the parameter's unit); estimator and its options:
    :func:`mpsjax.estimators.estimate` (sigma defaults to a tenth of the bounds' range); min_z:
    the significance rule of :func:`step_scale` (0: off).  The scene is built once; its
    neighbour buffers, regrown by one iteration, serve the next.  Returns {'best': {'value',
    'param'}, 'history': [rows], 'final': [...], 'cost_forward_runs', 'warnings', 'stopped'
    (why it stopped before ``iters``, or None)}."""
    from . import estimators, problem as problem_mod

    lo, hi = bounds
    estimators.check_options(estimator, sigma=sigma, pairs=pairs, window_s=window_s, seeds=seeds)
    if estimator == "smoothed" and sigma is None:
        sigma = estimators.default_sigma(lo, hi)
    opts = dict(sigma=sigma, pairs=pairs or estimators.DEFAULT_PAIRS, seeds=seeds,
                window_s=window_s or estimators.DEFAULT_WINDOW_S)
    member_configs(cfg, key, [lo, hi])  # the bounds themselves must be valid configs
    if isinstance(starts, (int, np.integer)):
        if starts < 1:
            raise ConfigError("--starts", starts, "must be >= 1")
        x = lo + (hi - lo) * (np.arange(starts) + 0.5) / starts
    else:
        x = np.asarray(starts, float)
        if np.any((x < lo) | (x > hi)):
            raise ConfigError("--starts", list(x), f"must lie in the bounds [{lo:g}, {hi:g}]")
    if iters < 1:
        raise ConfigError("--iters", iters, "must be >= 1")
    if not min_z >= 0:
        raise ConfigError("--min-z", min_z, "must be >= 0 (0: every step taken whole)")
    lr = (hi - lo) / 10 if lr is None else lr
    opt = optax.adam(lr)
    state = opt.init(x)
    history, wall0, cost, warnings, stopped = [], time.perf_counter(), 0.0, [], None
    prob = problem_mod.build(cfg)
    for it in range(iters + 1):  # the last evaluation is of the final point (no step after it)
        res, prob = estimators.estimate(prob, key, obj, x, estimator, progress=progress, **opts)
        g = np.array([r.grad if r.status == "ok" else 0.0 for r in res])
        decisions = [step_scale(r.status, r.z, min_z) for r in res] if it < iters else [(0.0, "final")] * len(res)
        cost += sum(r.cost_forward_runs for r in res)
        for w in res[0].warnings:
            if w not in warnings:
                warnings.append(w)
        for s, (r, (f, act)) in enumerate(zip(res, decisions)):
            history.append({"iteration": it, "start": s, "param": float(x[s]), "objective": r.value,
                            "grad": r.grad, "stderr": r.stderr, "z": r.z, "step_scale": f, "action": act,
                            "status": r.status, "cost_forward_runs": cost})
        if progress:
            el = time.perf_counter() - wall0
            eta = el / (it + 1) * (iters - it)
            print(f"mpsjax: optimize iteration {it}/{iters} ({el:.0f} s, ETA {eta:.0f} s, {cost:g} forward-run "
                  "equivalents so far): " + ", ".join(
                      f"{key}={v:.4f} J={'unstable' if r.value is None else format(r.value, '.1f')}" for v, r in zip(x, res)),
                  file=sys.stderr, flush=True)
        if it == iters:
            break
        scale = np.array([f for f, _ in decisions])
        if not scale.any():
            stopped = (f"iteration {it}: no start has a significant gradient (|z| < {min_z / 2:g} or not ok): "
                       "held where they are")
            if progress:
                print(f"mpsjax: optimize stopped: {stopped}", file=sys.stderr, flush=True)
            for h in history[-len(res):]:
                h["action"] += "; stopped"
            break
        upd, state = opt.update(g, state, x)
        x = np.asarray(optax.projections.projection_box(x + scale * np.asarray(upd), lo, hi))
    ok = [h for h in history if h["status"] in ("ok", "diverged") and h["objective"] is not None]
    best = min(ok, key=lambda h: h["objective"]) if ok else None
    out = {"key": key, "objective": obj.text, "bounds": [lo, hi], "iterations": iters, "lr": lr,
           "temperature": obj.temperature, "window": obj.window, "estimator": estimator, "estimator_options": opts, "cost_forward_runs": cost,
           "warnings": warnings, "best": best, "history": history, "min_z": min_z, "stopped": stopped,
           "final": [h for h in history if h["iteration"] == history[-1]["iteration"]], "wall_s": time.perf_counter() - wall0}
    if out_dir is not None:
        write_outputs(cfg, out, out_dir)
    return out


def write_outputs(cfg: Config, res: dict, out_dir: str) -> None:
    """history.csv, summary.json and config.toml under out_dir (the CLI adds history.png)."""
    os.makedirs(out_dir, exist_ok=True)
    cols = ["iteration", "start", "param", "objective", "grad", "stderr", "z", "step_scale", "action", "status",
            "cost_forward_runs"]
    cell = lambda v: v if isinstance(v, str) else ("" if v is None else repr(v))  # noqa: E731
    lines = [",".join(cols)] + [",".join(cell(h[c]) for c in cols) for h in res["history"]]
    io.write_text_atomic(os.path.join(out_dir, "history.csv"), "\n".join(lines) + "\n")
    io.write_text_atomic(os.path.join(out_dir, "config.toml"), to_toml(cfg))
    io.write_json_atomic(os.path.join(out_dir, "summary.json"), {k: v for k, v in res.items() if k != "history"})
