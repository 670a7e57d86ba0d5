"""Design gradients: d(objective)/d(traced parameters), by forward or reverse mode.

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
import time

import jax
import jax.numpy as jnp
import numpy as np

from . import objectives, problem as problem_mod, simulate
from .config import Config, ConfigError
from .records import SaveAt
from .traced import member_configs, traced_key

MODES = ("forward", "reverse")
REMAT = ("none", "chunk", "step", "both")
# per-step arrays an objective reads; nothing else is recorded by the design runs
OBJECTIVE_SAVE = SaveAt(series=False, snapshots=False, checkpoints=False, steps=("probes", "wall_force"))


def member_params(cfg: Config, keys, values=None):
    """Params of M members (M, ...) with keys set to values (M, K) (default: the config's)."""
    base = problem_mod.params_of(cfg)
    if values is None:
        values = np.array([[float(problem_mod.get_param(base, k)) for k in keys]])
    values = np.atleast_2d(np.asarray(values, float))
    members = []
    for row in values:
        p = base
        for k, v in zip(keys, row):
            p = problem_mod.with_param(p, k, v)
        members.append(p)
    return jax.tree.map(lambda *xs: jnp.stack(xs), *members), values


def directions(cfg: Config, keys, M: int):
    """Tangent Params (K, M, ...): direction k is d(params)/d(value of keys[k]) (unit factors included)."""
    base = problem_mod.params_of(cfg)
    dirs = []
    for k in keys:
        v0 = jnp.asarray(float(problem_mod.get_param(base, k)))
        dirs.append(jax.jvp(lambda v: problem_mod.with_param(base, k, v), (v0,), (jnp.ones_like(v0),))[1])
    d = jax.tree.map(lambda *xs: jnp.stack(xs), *dirs)  # (K, ...)
    return jax.tree.map(lambda x: jnp.broadcast_to(x[:, None], (x.shape[0], M) + x.shape[1:]), d)


_GROWN: dict = {}  # config -> its Problem with the neighbour spec as last regrown (an optimiser's
# iterations then re-allocate once, not in every iteration)


def design_run(cfg: Config, params_b, **kw):
    """run_batch of the per-step objective arrays, with the scene built once per config."""
    prob = _GROWN.get(cfg) or problem_mod.build(cfg)
    run = simulate.run_batch(cfg, params_b, None, saveat=OBJECTIVE_SAVE, problem=prob, **kw)
    _GROWN.clear()  # one scene at a time
    _GROWN[cfg] = prob._replace(static=run.static)
    return run


def forward(cfg: Config, keys, objective: str, values=None, *, window=None,
            temperature: float = objectives.DEFAULT_TEMPERATURE, devices=None, progress: bool = False,
            seeds=None, tangent_restart: int = 0) -> list[dict]:
    """Forward-mode value and gradient for each member (a row of values (M, K); default the
    config's).  seeds: each member's run.seed (M,) (default the config's); tangent_restart: the
    fluid's tangents restart at zero every this many steps (the windowed estimator,
    :mod:`mpsjax.estimators`; 0: the exact derivative).  Returns one dict per member: value,
    grad (K,), status, message, steps."""
    for k in keys:
        traced_key(cfg, k)
    obj = objectives.parse(cfg, objective)
    objectives.window_of(cfg, window, obj)
    params_b, values = member_params(cfg, keys, values)
    M = values.shape[0]
    if seeds is not None:
        params_b = params_b._replace(seed=jnp.asarray(np.asarray(seeds, float), params_b.seed.dtype))
    run = design_run(cfg, params_b, tangents=directions(cfg, keys, M), devices=devices, progress=progress,
               desc="forward-mode gradient", tangent_restart=tangent_restart)
    out = []
    for i in range(M):
        pr, wf = run.steps["probes"][i], run.steps["wall_force"][i]
        dpr, dwf = run.tangents["probes"][:, i], run.tangents["wall_force"][:, i]
        f = lambda a, b: objectives.evaluate(obj, cfg, a, b, window, temperature)
        val = float(f(pr, wf))
        grad = [float(jax.jvp(f, (jnp.asarray(pr), jnp.asarray(wf)), (jnp.asarray(dpr[k]), jnp.asarray(dwf[k])))[1])
                for k in range(len(keys))]
        out.append({"values": values[i].tolist(), "value": val, "grad": grad, "status": run.status[i],
                    "message": run.summaries[i]["message"], "steps": int(run.summaries[i]["steps"])})
    return out


@functools.lru_cache(maxsize=8)
def _total_fn(cfg: Config, st, keys: tuple, objective: str, window, temperature: float, remat: str):
    """theta (K,) -> (objective, aux): :func:`mpsjax.simulate.rollout` with keys set to theta."""
    obj = objectives.parse(cfg, objective)
    _, base, consts, sc = problem_mod.split(cfg, spec=st.spec)
    prob = problem_mod.Problem(cfg, st, base, consts, sc)

    def total(theta):
        params = base
        for k, key in enumerate(keys):
            params = problem_mod.with_param(params, key, theta[k])
        r = simulate.rollout(prob, params, remat=remat)
        value = objectives.evaluate(obj, cfg, r.probes, r.wall_force, window, temperature)
        aux = {"failed": r.failed, "first_bad": r.first_failed, "overflow": r.overflow, "nbr_max": r.nbr_max,
               "cell_max": r.cell_max, "short_max": r.short_max, "far_max": r.far_max, "lap_max": r.lap_max, "cg_mean": jnp.mean(r.cg_iters)}
        return value, aux

    return total


def _vg(cfg, st, keys, objective, window, temperature, remat):
    total = _total_fn(cfg, st, tuple(keys), objective, None if window is None else tuple(window), float(temperature), remat)
    vg = jax.value_and_grad(total, has_aux=True)
    if simulate.member_strategy() == "map":  # a CPU: members one after another (simulate.member_strategy)
        return jax.jit(lambda theta: jax.lax.map(vg, theta))
    return jax.jit(jax.vmap(vg))


def reverse(cfg: Config, keys, objective: str, values=None, *, window=None,
            temperature: float = objectives.DEFAULT_TEMPERATURE, remat: str = "both") -> list[dict]:
    """Reverse-mode value and gradient for each member (rows of values (M, K), vmapped in one
    call).  A neighbour overflow anywhere re-allocates and reruns.  Returns dicts as :func:`forward`."""
    if remat not in REMAT:
        raise ConfigError("--remat", remat, f"must be one of {REMAT}")
    for k in keys:
        traced_key(cfg, k)
    objectives.window_of(cfg, window, objectives.parse(cfg, objective))
    _, values = member_params(cfg, keys, values)
    st = problem_mod.split(cfg)[0]
    theta = jnp.asarray(values, jnp.float64 if cfg.solver.precision == "float64" else jnp.float32)
    while True:
        (val, aux), grad = _vg(cfg, st, keys, objective, window, temperature, remat)(theta)
        aux = jax.device_get(aux)
        if not np.any(aux["overflow"]):
            break
        st = problem_mod.grow(st, aux["nbr_max"], aux["cell_max"], aux["short_max"], aux["far_max"], aux["lap_max"])
    out = []
    for i in range(values.shape[0]):
        bad = bool(aux["failed"][i])
        msg = "" if not bad else (f"a step failed a check (first failing step of the run: {int(aux['first_bad'][i])}; "
                                  "run it with `mpsjax run` for the message)")
        out.append({"values": values[i].tolist(), "value": float(val[i]), "grad": [float(g) for g in np.asarray(grad[i])],
                    "status": "unstable" if bad else "ok", "message": msg, "cg_mean": float(aux["cg_mean"][i])})
    return out


def reverse_memory(cfg: Config, keys, objective: str, remat: str, *, window=None,
                   temperature: float = objectives.DEFAULT_TEMPERATURE) -> dict:
    """Compiled memory of the reverse-mode gradient (one member): XLA's memory analysis of the
    compiled executable (bytes: temp, argument, output, and their total), without running it."""
    st = problem_mod.split(cfg)[0]
    total = _total_fn(cfg, st, tuple(keys), objective, None if window is None else tuple(window), float(temperature), remat)
    f = jax.jit(jax.value_and_grad(total, has_aux=True))
    theta = jnp.asarray([float(problem_mod.get_param(problem_mod.params_of(cfg), k)) for k in keys])
    t0 = time.perf_counter()
    ma = f.lower(theta).compile().memory_analysis()
    c_s = time.perf_counter() - t0
    get = lambda n: int(getattr(ma, n, 0) or 0)
    temp, arg, outb = get("temp_size_in_bytes"), get("argument_size_in_bytes"), get("output_size_in_bytes")
    return {"remat": remat, "temp_bytes": temp, "argument_bytes": arg, "output_bytes": outb,
            "total_bytes": temp + arg + outb, "compile_s": c_s}


def finite_difference(cfg: Config, key: str, objective: str, h: float, *, window=None,
                      temperature: float = objectives.DEFAULT_TEMPERATURE, value=None) -> dict:
    """Central difference (J(v + h) - J(v - h)) / 2h of the full run (both runs in one vmapped
    call), at the config's value of key (or ``value``)."""
    obj = objectives.parse(cfg, objective)
    v0 = float(problem_mod.get_param(problem_mod.params_of(cfg), key)) if value is None else float(value)
    vals = [v0 - h, v0 + h]
    member_configs(cfg, key, vals)
    params_b, _ = member_params(cfg, [key], np.array(vals)[:, None])
    run = design_run(cfg, params_b, progress=False)
    J = [float(objectives.evaluate(obj, cfg, run.steps["probes"][i], run.steps["wall_force"][i], window, temperature))
         for i in (0, 1)]
    return {"value_minus": J[0], "value_plus": J[1], "fd": (J[1] - J[0]) / (2 * h), "h": h, "status": run.status}
