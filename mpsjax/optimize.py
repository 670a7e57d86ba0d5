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

Several parameters (:func:`optimize_directions`): the random-direction smoothed estimator
(antithetic pairs along N(0, I) directions with common random numbers,
:func:`mpsjax.estimators.direction_slope`) inside the same projected Adam, in unit coordinates of
the bounds, with the significance rule on the combined z (:func:`mpsjax.estimators.combined_z`);
:func:`evaluate_members` runs members given as rows of values and seeds.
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


# ----------------------------------------------------------------------------- several parameters
def evaluate_members(prob, keys, objs, rows, *, devices=None, progress: bool = False):
    """Objective values of members rows (M, K + 1): the K keys' values and run.seed, all in one
    batched run of ``prob``; objs: one parsed objective, or a sequence of them.  Returns (J (M,),
    or (M, len(objs)) for a sequence; status (M,) strings; the Problem as regrown)."""
    from . import gradients
    from .design import Design

    one = isinstance(objs, objectives.Objective)
    objs = [objs] if one else list(objs)
    rows = np.atleast_2d(np.asarray(rows, float))
    params_b, _ = Design.of(prob.cfg, [*keys, "run.seed"]).params(prob.params, rows)
    run = gradients.design_run(prob, params_b, devices=devices, progress=progress, desc="members")
    J = np.array([[float(objectives.evaluate(o, prob.cfg, run.steps["probes"][i], run.steps["wall_force"][i])) for o in objs]
                  for i in range(len(rows))])
    return (J[:, 0] if one else J), np.array(run.status), prob._replace(static=run.static)


def _latin_starts(S: int, K: int) -> np.ndarray:
    """(S, K) starts in [0, 1]^K: each coordinate takes the S cell centres (s + 1/2) / S once, the
    later coordinates in a fixed shuffled order (a Latin hypercube, the same every time)."""
    rng = np.random.default_rng(0)
    cols = [(np.arange(S) + 0.5) / S] + [rng.permutation(np.arange(S) + 0.5) / S for _ in range(K - 1)]
    return np.stack(cols, axis=1)


def optimize_directions(cfg: Config, keys, obj: objectives.Objective, bounds, starts=2, *, iters: int = 3,
                        pairs: int = 4, sigma=None, lr: float = 0.1, seeds=None, min_z: float = MIN_Z,
                        direction_seed: int = 0, out_dir: str | None = None, progress: bool = False,
                        evaluate=None) -> dict:
    """Minimise ``obj`` over several traced ``keys`` (K) inside ``bounds`` ([(lo, hi)] per key)
    with the random-direction smoothed estimator inside projected Adam.

    The optimiser works in unit coordinates y = (x - lo) / (hi - lo).  At each iteration every
    start's point gets ``pairs`` antithetic pairs y +- sigma_y u_i (u_i ~ N(0, I_K),
    :func:`mpsjax.estimators.random_directions` at a seed from direction_seed, the iteration and
    the start), each pair sharing a realisation (run.seed from ``seeds``, default 1..pairs, the
    same for every start and iteration: common random numbers); all starts' members run in one
    batched call.  The gradient is :func:`mpsjax.estimators.direction_slope`'s, its significance
    :func:`mpsjax.estimators.combined_z`, and :func:`step_scale` takes Adam's step whole, shrunk or
    held on it.  sigma: the smoothing widths in unit coordinates (a number or (K,), default 0.1,
    a tenth of each range); lr: Adam's step in unit coordinates.  ``evaluate(rows (M, K + 1)) ->
    (J (M,), status (M,))`` replaces the runs (a test's analytic landscape).

    Returns {'keys', 'best' (the history row with the lowest objective estimate), 'history'
    (one row per iteration and start: x (K,), objective (the mean over its 2 pairs members: the
    smoothed objective), objective_se, grad (K,) and grad_se (K,) in the keys' units, z, dof,
    step_scale, action, status, members so far), 'final', 'members' (member-runs), 'stopped'}."""
    from . import estimators

    keys = list(keys)
    K = len(keys)
    lo, hi = (np.array([b[i] for b in bounds], float) for i in (0, 1))
    if len(bounds) != K or np.any(hi <= lo):
        raise ConfigError("bounds", bounds, f"must be one (lo, hi) with lo < hi for each of the {K} keys")
    for k, (a, b) in zip(keys, bounds):
        member_configs(cfg, k, [a, b])
    if pairs < K + 1:
        raise ConfigError("pairs", pairs, f"must be >= {K + 1} (a standard error of {K} slopes needs K + 1 pairs)")
    if iters < 1:
        raise ConfigError("iters", iters, "must be >= 1")
    span = hi - lo
    sig = np.broadcast_to(np.asarray(0.1 if sigma is None else sigma, float), (K,)).copy()
    y = _latin_starts(int(starts), K) if np.ndim(starts) == 0 else (np.atleast_2d(np.asarray(starts, float)) - lo) / span
    if np.any((y < 0) | (y > 1)):
        raise ConfigError("starts", starts, "must lie inside the bounds")
    sd = list(seeds) if seeds is not None else list(range(1, pairs + 1))
    if len(sd) != pairs:
        raise ConfigError("seeds", seeds, f"one per pair ({pairs})")
    prob = None
    if evaluate is None:
        from . import problem as problem_mod

        prob = problem_mod.build(cfg)

        def evaluate(rows):
            nonlocal prob
            J, st, prob = evaluate_members(prob, keys, obj, rows, progress=progress)
            return J, st

    opt = optax.adam(lr)
    state = opt.init(y)
    history, members, stopped, wall0 = [], 0, None, time.perf_counter()
    S = len(y)
    for it in range(iters + 1):
        U = np.stack([estimators.random_directions(pairs, K, 7919 * direction_seed + 1009 * it + s) for s in range(S)])
        xp = lo + span * np.clip(y[:, None, :] + sig * U, 0.0, 1.0)  # (S, pairs, K): clipped into the bounds
        xm = lo + span * np.clip(y[:, None, :] - sig * U, 0.0, 1.0)
        seeds_col = np.broadcast_to(np.asarray(sd, float)[None, :, None], (S, pairs, 1))
        rows = np.concatenate([np.concatenate([xp, seeds_col], -1), np.concatenate([xm, seeds_col], -1)], axis=1)
        J, status = evaluate(rows.reshape(-1, K + 1))
        members += rows.shape[0] * rows.shape[1]
        J, status = np.asarray(J, float).reshape(S, 2, pairs), np.asarray(status).reshape(S, 2, pairs)
        g_y = np.zeros((S, K))
        scale = np.zeros(S)
        for s in range(S):
            ok = (status[s] == "ok").all(axis=0) & np.isfinite(J[s]).all(axis=0)
            Xp, Xm = (xp[s][ok] - lo) / span - y[s], (xm[s][ok] - lo) / span - y[s]
            row = {"iteration": it, "start": s, "x": (lo + span * y[s]).tolist(), "members": members}
            if ok.sum() < K + 1:
                row.update(objective=None, objective_se=None, grad=None, grad_se=None, z=None, dof=0, step_scale=0.0,
                           action="held: unstable", status="unstable")
                history.append(row)
                continue
            # the realised offsets (clipped at a bound) are the regressors: X = (y +- sigma u) - y
            eff = 0.5 * (Xp - Xm)  # (n, K): the pair's half-separation
            g, cov, dof = estimators.direction_slope(eff, np.ones(K), J[s, 0, ok], J[s, 1, ok])
            z = estimators.combined_z(g, cov, dof)
            v = 0.5 * (J[s, 0, ok] + J[s, 1, ok])
            f, act = step_scale("ok", z, min_z) if it < iters else (0.0, "final")
            g_y[s], scale[s] = g, f
            row.update(objective=float(v.mean()), objective_se=float(v.std(ddof=1) / np.sqrt(len(v))),
                       grad=(g / span).tolist(), grad_se=(np.sqrt(np.diag(cov)) / span).tolist() if cov is not None else None,
                       z=z, dof=dof, step_scale=f, action=act, status="ok")
            history.append(row)
        if progress:
            print(f"mpsjax: optimize iteration {it}/{iters} ({time.perf_counter() - wall0:.0f} s, {members} member-runs): "
                  + "; ".join(f"x={np.round(h['x'], 4).tolist()} J={h['objective'] if h['objective'] is None else round(h['objective'], 1)}"
                              f" z={h['z'] if h['z'] is None else round(h['z'], 2)}" for h in history[-S:]),
                  file=sys.stderr, flush=True)
        if it == iters:
            break
        if not scale.any():
            stopped = f"iteration {it}: no start has a significant gradient (combined z < {min_z / 2:g} or not ok)"
            for h in history[-S:]:
                h["action"] += "; stopped"
            break
        upd, state = opt.update(g_y, state, y)
        y = np.clip(y + scale[:, None] * np.asarray(upd), 0.0, 1.0)  # the box projection in unit coordinates
    ok = [h for h in history if h["objective"] is not None]
    best = min(ok, key=lambda h: h["objective"]) if ok else None
    out = {"keys": keys, "objective": obj.text if hasattr(obj, "text") else str(obj), "bounds": [list(b) for b in bounds],
           "iterations": iters, "pairs": pairs, "sigma_unit": sig.tolist(), "lr_unit": lr, "seeds": sd, "min_z": min_z,
           "best": best, "history": history, "final": [h for h in history if h["iteration"] == history[-1]["iteration"]],
           "members": members, "stopped": stopped, "wall_s": time.perf_counter() - wall0}
    if out_dir is not None:
        os.makedirs(out_dir, exist_ok=True)
        io.write_json_atomic(os.path.join(out_dir, "optimize_directions.json"), out)
    return out
