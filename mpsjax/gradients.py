"""Design gradients: d(objective)/d(traced parameters), by forward or reverse mode.

Both differentiate the whole simulation — relaxed start, every step, the objective — with respect
to the config values of traced keys (:data:`mpsjax.simulate.TRACED`; e.g. ``baffles.0.height``
in m, ``motion.frequency`` in rad/s, ``motion.roll_amplitude`` per degree).

* **Forward** (:func:`forward`): ``jax.jvp`` of each chunk, with one tangent direction per
  parameter pushed through alongside the state (``vmap`` over directions; the primal is computed
  once), chunk by chunk on the host as a run goes (:func:`mpsjax.sweep.run_members`).  No tape:
  memory is that of a run plus one tangent state per parameter.  Best for one or a few parameters,
  and it batches over members (several baffle heights, optimiser starts) in the same call.
* **Reverse** (:func:`reverse`): ``jax.value_and_grad`` of the whole run as one compiled function
  (``lax.scan`` over chunks of ``lax.scan`` over steps).  With ``remat='both'`` (default) each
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

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import neighbors, objectives, simulate, sweep
from .config import Config, ConfigError
from .step import Static, failed

MODES = ("forward", "reverse")
REMAT = ("none", "chunk", "step", "both")


def _base(cfg: Config, keys, values=None):
    """Params of M members (M, ...) with keys set to values (M, K) (default: the config's)."""
    base = simulate.params_of(cfg)
    if values is None:
        values = np.array([[float(simulate.get_param(base, cfg, k)) for k in keys]])
    values = np.atleast_2d(np.asarray(values, float))
    members = []
    for row in values:
        p = base
        for k, v in zip(keys, row):
            p = simulate.with_param(p, cfg, k, v)
        members.append(p)
    return jax.tree.map(lambda *xs: jnp.stack(xs), *members), values


def directions(cfg: Config, keys, M: int):
    """Tangent Params (K, M, ...): direction k is d(params)/d(value of keys[k]) (unit factors included)."""
    base = simulate.params_of(cfg)
    dirs = []
    for k in keys:
        v0 = jnp.asarray(float(simulate.get_param(base, cfg, k)))
        dirs.append(jax.jvp(lambda v: simulate.with_param(base, cfg, k, v), (v0,), (jnp.ones_like(v0),))[1])
    d = jax.tree.map(lambda *xs: jnp.stack(xs), *dirs)  # (K, ...)
    return jax.tree.map(lambda x: jnp.broadcast_to(x[:, None], (x.shape[0], M) + x.shape[1:]), d)


def forward(cfg: Config, keys, objective: str, values=None, *, window=None,
            temperature: float = objectives.DEFAULT_TEMPERATURE, devices=None, progress: bool = False) -> list[dict]:
    """Forward-mode value and gradient for each member (a row of values (M, K); default the
    config's).  Returns one dict per member: value, grad (K,), status, message, steps."""
    for k in keys:
        simulate.traced_key(cfg, k)
    obj = objectives.parse(cfg, objective)
    objectives.window_of(cfg, window)
    params_b, values = _base(cfg, keys, values)
    M = values.shape[0]
    run = sweep.run_members(cfg, params_b, tangents=directions(cfg, keys, M), devices=devices, progress=progress)
    out = []
    for i in range(M):
        pr, wf = run.obs["probes"][i], run.obs["wall_force"][i]
        dpr, dwf = run.tangents["probes"][:, i], run.tangents["wall_force"][:, i]
        f = lambda a, b: objectives.evaluate(obj, cfg, a, b, window, temperature)
        val = float(f(pr, wf))
        grad = [float(jax.jvp(f, (jnp.asarray(pr), jnp.asarray(wf)), (jnp.asarray(dpr[k]), jnp.asarray(dwf[k])))[1])
                for k in range(len(keys))]
        out.append({"values": values[i].tolist(), "value": val, "grad": grad, "status": run.status[i],
                    "message": run.message[i], "steps": int(run.steps[i])})
    return out


@functools.lru_cache(maxsize=8)
def _total_fn(cfg: Config, st: Static, keys: tuple, objective: str, window, temperature: float, remat: str):
    """theta (K,) -> (objective, aux): the whole run (relaxed start included) as one function."""
    obj = objectives.parse(cfg, objective)
    dt = cfg.solver.dt
    n_total, settle, _, L = simulate.step_counts(cfg)
    chunk = simulate.make_chunk(st, L, remat=remat in ("step", "both"))
    _, base, consts, _ = simulate.split(cfg, spec=st.spec)

    def phase(state, params, n_chunks, stop):
        def body(s, _):
            s, o = chunk(s, params, consts, jnp.int32(stop))
            return s, (o.probes, o.wall_force, failed(o), o.overflow, o.nbr_max, o.cell_max, o.cg_iters, o.short_max)

        if remat in ("chunk", "both"):
            body = jax.checkpoint(body)
        return lax.scan(body, state, None, length=n_chunks)

    def total(theta):
        params = base
        for k, key in enumerate(keys):
            params = simulate.with_param(params, cfg, key, theta[k])
        state = simulate.init_state(st, consts, params, -settle * dt)
        bad_s = over_s = jnp.asarray(False)
        nmax_s = cmax_s = smax_s = jnp.int32(0)
        if settle:
            p_s = params._replace(damping=jnp.asarray(cfg.run.settle_damping, params.damping.dtype))
            state, o = phase(state, p_s, math.ceil(settle / L), settle)
            bad_s, over_s = jnp.any(o[2]), jnp.any(o[3])
            nmax_s, cmax_s, smax_s = jnp.max(o[4]), jnp.max(o[5]), jnp.max(o[7])
            state = state._replace(t=jnp.zeros_like(state.t), step=jnp.int32(0))
        state, o = phase(state, params, math.ceil(n_total / L), n_total)
        probes = o[0].reshape((-1,) + o[0].shape[2:])[:n_total]
        wf = o[1].reshape((-1, 2))[:n_total]
        bad = o[2].reshape(-1)[:n_total]
        value = objectives.evaluate(obj, cfg, probes, wf, window, temperature)
        aux = {"failed": bad_s | jnp.any(bad), "first_bad": jnp.where(jnp.any(bad), jnp.argmax(bad) + 1, -1),
               "overflow": over_s | jnp.any(o[3]), "nbr_max": jnp.maximum(nmax_s, jnp.max(o[4])),
               "cell_max": jnp.maximum(cmax_s, jnp.max(o[5])), "cg_mean": jnp.mean(o[6].reshape(-1)[:n_total]),
               "short_max": jnp.maximum(smax_s, jnp.max(o[7]))}
        return value, aux

    return total


def _vg(cfg, st, keys, objective, window, temperature, remat):
    total = _total_fn(cfg, st, tuple(keys), objective, None if window is None else tuple(window), float(temperature), remat)
    return jax.jit(jax.vmap(jax.value_and_grad(total, has_aux=True)))


def reverse(cfg: Config, keys, objective: str, values=None, *, window=None,
            temperature: float = objectives.DEFAULT_TEMPERATURE, remat: str = "both") -> list[dict]:
    """Reverse-mode value and gradient for each member (rows of values (M, K), vmapped in one
    call).  A neighbour overflow anywhere re-allocates and reruns.  Returns dicts as :func:`forward`."""
    if remat not in REMAT:
        raise ConfigError("--remat", remat, f"must be one of {REMAT}")
    for k in keys:
        simulate.traced_key(cfg, k)
    objectives.parse(cfg, objective)
    objectives.window_of(cfg, window)
    _, values = _base(cfg, keys, values)
    st, _, _, _ = simulate.split(cfg)
    theta = jnp.asarray(values, jnp.float64 if cfg.solver.precision == "float64" else jnp.float32)
    while True:
        (val, aux), grad = _vg(cfg, st, keys, objective, window, temperature, remat)(theta)
        aux = jax.device_get(aux)
        if not np.any(aux["overflow"]):
            break
        spec = neighbors.grow(st.spec, neighbors.NeighborList(None, aux["nbr_max"], aux["cell_max"], None),
                              short_max=aux["short_max"])
        st = st._replace(spec=spec)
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
    st, _, _, _ = simulate.split(cfg)
    total = _total_fn(cfg, st, tuple(keys), objective, None if window is None else tuple(window), float(temperature), remat)
    f = jax.jit(jax.value_and_grad(total, has_aux=True))
    theta = jnp.asarray([float(simulate.get_param(simulate.params_of(cfg), cfg, k)) for k in keys])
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
    v0 = float(simulate.get_param(simulate.params_of(cfg), cfg, key)) if value is None else float(value)
    vals = [v0 - h, v0 + h]
    sweep.member_configs(cfg, key, vals)
    run = sweep.run_members(cfg, sweep.stack_params(cfg, key, vals))
    J = [float(objectives.evaluate(obj, cfg, run.obs["probes"][i], run.obs["wall_force"][i], window, temperature)) for i in (0, 1)]
    return {"value_minus": J[0], "value_plus": J[1], "fd": (J[1] - J[0]) / (2 * h), "h": h, "status": run.status}
