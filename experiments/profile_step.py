"""Profile of one step: where the time goes, measured on one state in one run.

    python experiments/profile_step.py [--config configs/study_case1.toml] [--l0 0.007]
        [--precision float32] [--out experiments/results/profile_step.csv]

The scene is run for ``--warm`` simulated seconds (the rolled tank from an impulsive start, so
the particles are off the lattice and moving), then, on that state:

- the whole step (a compiled chunk of ``--steps`` steps; median and quartiles of ``--repeats``);
- the same step without the short neighbour list (re_nd operators over the full re_lap list);
- the same step with CG capped at one iteration: the difference is the pressure solve;
- the same step with CG started from zero instead of the last pressure, without the Jacobi
  preconditioner, and with neither (their CG iterations per step beside their cost);
- the neighbour build, the pair geometry over the full list, one pressure matrix-vector product
  in JAX, and the same product as a compiled
  numba loop over the same neighbour table and weights (if numba is installed; it is not a
  dependency of mpsjax: ``pip install -e '.[bench]'`` to get this row).

Prints a Markdown table and writes it as CSV (one row per item: ms median, q25, q75, share of
the step).  Every number comes from the same process, so the ratios hold even on a busy machine.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

import _common

_common.setup()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from mpsjax import bench, config, neighbors, operators as ops, problem, scene  # noqa: E402


def _times(fn, repeats: int, per: int = 1):
    """Median, q25, q75 of fn() wall time in ms (divided by per), after one warm call."""
    jax.block_until_ready(fn())
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append((time.perf_counter() - t0) / per * 1e3)
    return float(np.median(ts)), float(np.percentile(ts, 25)), float(np.percentile(ts, 75))


def _numba_matvec():
    try:
        import numba
    except ImportError:
        return None

    @numba.njit(fastmath=True, cache=False)
    def matvec(x, w, j, out):
        n, k = w.shape
        for i in range(n):
            s = 0.0
            for q in range(k):
                jj = j[i, q]
                if jj < n:
                    s += w[i, q] * x[jj]
            out[i] = s
    return matvec


def profile(cfg: config.Config, steps: int, repeats: int, warm: float) -> tuple[list[dict], dict]:
    """Rows (item, ms, q25, q75, share) and facts (particles, K, Ks, CG iterations)."""
    wm = bench.warmed(cfg, warm, steps)  # the state a real run reaches: relaxed start, then warm s
    st, params, consts, state = wm.static, wm.params, wm.consts, wm.state
    big = jnp.int32(2**30)
    bench.timed_chunk(wm)  # refuses a failing chunk
    rows = []

    def add(item, t):
        rows.append({"item": item, "ms": t[0], "q25": t[1], "q75": t[2]})

    # the step variants, compiled first and then timed in interleaved rounds (one chunk of each per
    # round), so that a machine whose load changes during the profile slows them all alike
    with_cg = lambda **kw: st._replace(pressure=st.pressure._replace(**kw))  # noqa: E731 (the step with these CG options)
    variants = [("step (warm-started Jacobi CG, the default)", st),
                ("step without the short section", st._replace(spec=st.spec._replace(short_capacity=0, short_cutoff=0.0))),
                ("step rebuilding the neighbour list every step", st._replace(spec=st.spec._replace(skin=0.0))),
                ("step with CG capped at 1 iteration", with_cg(cg_max_iter=1)),
                ("step, CG from zero, Jacobi", with_cg(cg_warm_start=False)),
                ("step, CG warm-started, no preconditioner", with_cg(cg_preconditioner="none")),
                ("step, CG from zero, no preconditioner", with_cg(cg_warm_start=False, cg_preconditioner="none"))]
    fns, iters = [], []
    for _, stv in variants:
        fnv, _ = problem.compiled_chunk(stv, steps, state, params, consts)
        iters.append(float(np.mean(np.asarray(jax.block_until_ready(fnv(state, params, consts, big))[1].cg_iters))))
        fns.append(fnv)
    ts = [[] for _ in variants]
    for _ in range(repeats):
        for k, fnv in enumerate(fns):
            t0 = time.perf_counter()
            jax.block_until_ready(fnv(state, params, consts, big))
            ts[k].append((time.perf_counter() - t0) / steps * 1e3)
    stats = [(float(np.median(v)), float(np.percentile(v, 25)), float(np.percentile(v, 75))) for v in ts]
    t_step, cg = stats[0], iters[0]
    for k, (label, _) in enumerate(variants):
        if k == 3:  # the capped step only serves the solve's share
            continue
        add(label if k in (0, 1, 2) else f"{label} ({iters[k]:.1f} CG iterations)", stats[k])
        if k == 2:
            solve = (t_step[0] - stats[3][0]) * cg / max(cg - 1.0, 1.0)
            rows.append({"item": f"pressure solve ({cg:.1f} CG iterations)", "ms": solve, "q25": float("nan"), "q75": float("nan")})

    active = consts.kind != scene.INACTIVE
    build = jax.jit(neighbors.build, static_argnums=0)
    add("neighbour build", _times(lambda: build(st.spec, state.pos, active), repeats * 4))
    nl = build(st.spec, state.pos, active)
    pairs = jax.jit(lambda p, i: ops.pairs(p, i, st.re_nd, st.re_lap))
    add("pair geometry, full list", _times(lambda: pairs(state.pos, nl.idx), repeats * 4))
    pr = pairs(state.pos, nl.idx)
    w = pr.w_lap
    x = state.p

    def mv(x, w, j):
        return jnp.sum(w * ops.gather(x, j), axis=1)

    jmv = jax.jit(mv)
    add("pressure matvec, JAX", _times(lambda: jmv(x, w, nl.idx), repeats * 40))
    nb = _numba_matvec()
    if nb is not None:
        xn, wn, jn = (np.asarray(a) for a in (x, w, nl.idx))
        out = np.empty_like(xn)
        nb(xn, wn, jn, out)
        assert np.allclose(out, np.asarray(jmv(x, w, nl.idx)), rtol=1e-4, atol=1e-3 * float(np.abs(out).max() + 1))
        add("pressure matvec, numba loop", _times(lambda: nb(xn, wn, jn, out), repeats * 40))
    for r in rows:
        r["share"] = r["ms"] / t_step[0]
    out = jax.block_until_ready(fns[0](state, params, consts, big))[1]
    facts = {"particles": int(np.asarray(active).sum()), "K": st.spec.capacity, "Ks": st.spec.short_capacity,
             "cg_iters": cg, "rebuilds": float(np.mean(np.asarray(out.rebuilt))), "device": jax.devices()[0].platform, "cpus": os.cpu_count()}
    return rows, facts


def title(facts) -> str:
    """The line above the table: the scene and its solver's counts."""
    return (f"{facts['particles']} particles, K = {facts['K']}, Ks = {facts['Ks']}, {facts['cg_iters']:.1f} CG "
            f"iterations/step, neighbour rebuilds in {100 * facts['rebuilds']:.0f} % of the steps, "
            f"{facts['device']} ({facts['cpus']} CPUs)")


COLUMNS = {"item": "item", "ms (median)": ("ms", ".3g"),
           "q25-q75": lambda r: "" if np.isnan(r["q25"]) else f"{r['q25']:.3g}-{r['q75']:.3g}",
           "share of the step": lambda r: f"{100 * r['share']:.0f} %"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(_common.CONFIGS / "study_case1.toml"))
    _common.add_common_args(ap, l0=0.007, precision="float32", out=_common.RESULTS / "profile_step.csv")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--warm", type=float, default=0.1, help="simulated seconds before profiling")
    a = ap.parse_args(argv)
    cfg = config.load(a.config).with_overrides({
        "l0": a.l0, "solver.precision": a.precision,
        "solver.cg_tol": 1e-5 if a.precision == "float32" else 1e-8,
        # the package's default numerics (the study configs carry the (P_j + P_i) gradient form)
        **config.DEFAULT_GRADIENT_FORM})
    rows, facts = profile(cfg, a.steps, a.repeats, a.warm)
    _common.write_table(rows, [a.out], COLUMNS, title=title(facts), csv_columns=["item", "ms", "q25", "q75", "share"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
