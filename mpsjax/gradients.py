"""Design gradients: d(objective)/d(traced parameters), by forward or reverse mode.

Each takes the built :class:`mpsjax.problem.Problem` (passed explicitly: its neighbour spec is
regrown as runs need, and the caller keeps the returned one for its next call), a
:class:`mpsjax.design.Design` and a parsed :class:`mpsjax.objectives.Objective`, and returns
one :class:`Gradient` per member with the Problem as it was last regrown.

Both differentiate the whole simulation — relaxed start, every step, the objective — with respect
to the config values of traced keys (:data:`mpsjax.traced.TRACED`; e.g. ``baffles.0.height``
in m, ``motion.frequency`` in rad/s, ``motion.roll_amplitude`` per degree).

* **Forward** (:func:`forward`): ``jax.jvp`` of each chunk, with one tangent direction per
  parameter pushed through alongside the state (``vmap`` over directions; the primal is computed
  once), chunk by chunk on the host as a run goes (the one driver, :func:`mpsjax.simulate.run_batch`).  No tape:
  memory is that of a run plus one tangent state per parameter.  Best for one or a few parameters,
  and it batches over members (several baffle heights, optimiser starts) in the same call.
* **Reverse** (:func:`reverse`): ``jax.value_and_grad`` of the whole run as one compiled function,
  :func:`mpsjax.simulate.rollout` (``lax.scan`` over chunks of ``lax.scan`` over steps).  With ``remat='both'`` (default) each
  chunk and each step is wrapped in ``jax.checkpoint``: the backward pass keeps one state per
  chunk boundary plus one per step of the chunk being re-run, instead of every step's
  intermediates (``remat='none'``); :func:`reverse_memory` reports the compiled peak either way.
  One backward pass gives the derivative for any number of parameters.

The pressure solve is differentiated implicitly: ``lax.custom_linear_solve`` (symmetric) solves
the tangent/adjoint system with the same PCG, never unrolling its iterations.  What is not
differentiable is held constant: the neighbour table (integers), the free-surface flags and the
baffle's hidden fluid sites (piecewise constant), the clamp of negative pressure and the
collision model's switches (derivatives of the branch taken).  So the derivative is that of the
run with those discrete choices frozen; :func:`finite_difference` gives the secant of the full
run to compare (``experiments/gradient_horizon.py`` shows from what horizon they part).
"""
from __future__ import annotations

import functools
import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import objectives, problem as problem_mod, simulate
from .batch import member_strategy
from .config import ConfigError
from .design import Design
from .objectives import Objective
from .problem import Problem
from .records import SaveAt
from .result import Result
from .traced import member_configs

MODES = ("forward", "reverse")
REMAT = simulate.REMAT
# per-step arrays an objective reads; nothing else is recorded by the design runs
OBJECTIVE_SAVE = SaveAt(series=False, snapshots=False, checkpoints=False, steps=("probes", "wall_force"))


class Gradient(NamedTuple):
    """One member's value and gradient: values (K,) the design point (config units), value (the
    objective's unit), grad (K,) d value / d values, or None when status is not 'ok'; status:
    'ok', 'unstable' (a step failed a check) or 'diverged' (the run finished but a tangent left
    the floating-point range); message; steps (run steps done; forward mode); cg_mean (reverse)."""

    values: list
    value: float | None
    grad: list | None
    status: str
    message: str
    steps: int | None = None
    cg_mean: float | None = None


def _checked(values, value, grad, status, message, precision, **kw) -> Gradient:
    """A Gradient whose non-finite derivative (a tangent past the floating-point range) is
    reported as 'diverged' with no gradient, never as NaN."""
    if status == "ok" and not all(math.isfinite(g) for g in grad):
        what = "/".join(sorted({"nan" if math.isnan(g) else "inf" for g in grad if not math.isfinite(g)}))
        return Gradient(values, value, None, "diverged", f"the derivative is not finite ({what}, {precision}) though the "
                        "run finished: most likely the tangent grew past the floating-point range (chaotic growth), "
                        "but a nan can also be a bug; no gradient is reported", **kw)
    return Gradient(values, value, grad if status == "ok" else None, status, message, **kw)


def design_run(problem: Problem, params_b, **kw) -> simulate.BatchResult:
    """run_batch of ``problem`` recording the per-step arrays an objective reads."""
    return simulate.run_batch(problem.cfg, params_b, None, saveat=OBJECTIVE_SAVE, problem=problem, **kw)


def forward(problem: Problem, design: Design, obj: Objective, values=None, *, devices=None, progress: bool = False,
            seeds=None, tangent_restart: int = 0) -> tuple[list[Gradient], Problem]:
    """Forward-mode value and gradient for each member (a row of values (M, K); default the
    config's).  seeds: each member's run.seed (M,) (default the config's); tangent_restart: the
    fluid's tangents restart at zero every this many steps (the windowed estimator,
    :mod:`mpsjax.estimators`; 0: the exact derivative)."""
    cfg = problem.cfg
    params_b, values = design.params(problem.params, values)
    M = values.shape[0]
    if seeds is not None:
        params_b = params_b._replace(seed=jnp.asarray(np.asarray(seeds, float), params_b.seed.dtype))
    run = design_run(problem, params_b, tangents=design.directions(problem.params, M), devices=devices, progress=progress,
                     desc="forward-mode gradient", tangent_restart=tangent_restart)
    out = []
    f = lambda a, b: objectives.evaluate(obj, cfg, a, b)  # noqa: E731
    for i in range(M):
        pr, wf = jnp.asarray(run.steps["probes"][i]), jnp.asarray(run.steps["wall_force"][i])
        dpr, dwf = run.tangents["probes"][:, i], run.tangents["wall_force"][:, i]
        grad = [float(jax.jvp(f, (pr, wf), (jnp.asarray(dpr[k]), jnp.asarray(dwf[k])))[1]) for k in range(len(design.keys))]
        out.append(_checked(values[i].tolist(), float(f(pr, wf)), grad, run.status[i], run.summaries[i]["message"],
                            cfg.solver.precision, steps=int(run.summaries[i]["steps"])))
    return out, problem._replace(static=run.static)


@functools.lru_cache(maxsize=8)
def _total_fn(cfg, st, keys: tuple, obj: Objective, remat: str):
    """theta (K,) -> (objective, (rollout's result code, first failing step, demand, mean CG
    iterations)): :func:`mpsjax.simulate.rollout` of cfg's scene on Static st with keys set to theta
    (cached by the hashable config and Static)."""
    _, base, consts, sc = problem_mod.split(cfg, spec=st.spec)
    problem = Problem(cfg, st, base, consts, sc)

    def total(theta):
        params = problem.params
        for k, key in enumerate(keys):
            params = problem_mod.with_param(params, key, theta[k])
        r = simulate.rollout(problem, params, remat=remat)
        return objectives.evaluate(obj, cfg, r.probes, r.wall_force), (r.result, r.first_failed, r.demand,
                                                                       jnp.mean(r.cg_iters))

    return total


def _vg(problem: Problem, keys, obj: Objective, remat: str):
    vg = jax.value_and_grad(_total_fn(problem.cfg, problem.static, tuple(keys), obj, remat), has_aux=True)
    if member_strategy() == "map":  # a CPU: members one after another (batch.member_strategy)
        return jax.jit(lambda theta: jax.lax.map(vg, theta))
    return jax.jit(jax.vmap(vg))


def reverse(problem: Problem, design: Design, obj: Objective, values=None, *,
            remat: str = "both") -> tuple[list[Gradient], Problem]:
    """Reverse-mode value and gradient for each member (rows of values (M, K), vmapped in one
    call).  A neighbour overflow anywhere re-allocates (:func:`mpsjax.problem.regrow`) and reruns; the
    demand counts the steps up to each member's first failure only (simulate.demand_until_failure)."""
    if remat not in REMAT:
        raise ConfigError("--remat", remat, f"must be one of {REMAT}")
    cfg = problem.cfg
    _, values = design.params(problem.params, values)
    theta = jnp.asarray(values, problem_mod.state_dtype(cfg.solver.precision))
    while True:
        (val, (code, first_bad, demand, cg)), grad = _vg(problem, design.keys, obj, remat)(theta)
        st = problem_mod.regrow(problem.static, jax.device_get(demand))
        if st is None:
            break
        problem = problem._replace(static=st)
    code, first_bad = np.asarray(code), np.asarray(first_bad)
    out = []
    for i in range(values.shape[0]):
        bad = int(code[i]) != Result.OK
        msg = "" if not bad else (f"{Result(int(code[i])).name}: a step failed a check (first failing step of the run: "
                                  f"{int(first_bad[i])}; run it with `mpsjax run` for the message)")
        out.append(_checked(values[i].tolist(), float(val[i]), [float(g) for g in np.asarray(grad[i])],
                            "unstable" if bad else "ok", msg, cfg.solver.precision, cg_mean=float(np.asarray(cg)[i])))
    return out, problem


def reverse_memory(problem: Problem, design: Design, obj: Objective, remat: str) -> dict:
    """Compiled memory of the reverse-mode gradient (one member): XLA's memory analysis of the
    compiled executable (bytes: temp, argument, output, and their total), without running it."""
    f = jax.jit(jax.value_and_grad(_total_fn(problem.cfg, problem.static, design.keys, obj, remat), has_aux=True))
    theta = jnp.asarray(design.values_of(problem.params))
    t0 = time.perf_counter()
    ma = f.lower(theta).compile().memory_analysis()
    c_s = time.perf_counter() - t0
    get = lambda n: int(getattr(ma, n, 0) or 0)  # noqa: E731
    temp, arg, outb = get("temp_size_in_bytes"), get("argument_size_in_bytes"), get("output_size_in_bytes")
    return {"remat": remat, "temp_bytes": temp, "argument_bytes": arg, "output_bytes": outb,
            "total_bytes": temp + arg + outb, "compile_s": c_s}


def finite_difference(problem: Problem, key: str, obj: Objective, h: float, *, value=None) -> tuple[dict, Problem]:
    """Central difference (J(v + h) - J(v - h)) / 2h of the full run (both runs in one batched
    call), at the config's value of key (or ``value``)."""
    cfg = problem.cfg
    design = Design.of(cfg, [key])
    v0 = float(design.values_of(problem.params)[0]) if value is None else float(value)
    vals = [v0 - h, v0 + h]
    member_configs(cfg, key, vals)
    params_b, _ = design.params(problem.params, np.array(vals)[:, None])
    run = design_run(problem, params_b, progress=False)
    J = [float(objectives.evaluate(obj, cfg, run.steps["probes"][i], run.steps["wall_force"][i])) for i in (0, 1)]
    return ({"value_minus": J[0], "value_plus": J[1], "fd": (J[1] - J[0]) / (2 * h), "h": h, "status": run.status},
            problem._replace(static=run.static))
