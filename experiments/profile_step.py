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
  dependency of mpsjax: ``pip install numba`` to get this row).

Prints a Markdown table and writes it as CSV (one row per item: ms median, q25, q75, share of
the step).  Every number comes from the same process, so the ratios hold even on a busy machine.
"""
from __future__ import annotations

import argparse
import csv
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import jax
jax.config.update("jax_enable_x64", True)  # float64 configs: a script sets it, the library does not
from mpsjax import bench, config, neighbors, operators as ops, scene, simulate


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
    variants = [("step (warm-started Jacobi CG, the default)", st),
                ("step without the short section", st._replace(spec=st.spec._replace(short_capacity=0, short_cutoff=0.0))),
                ("step rebuilding the neighbour list every step", st._replace(spec=st.spec._replace(skin=0.0))),
                ("step with CG capped at 1 iteration", st._replace(cg_max_iter=1)),
                ("step, CG from zero, Jacobi", st._replace(cg_warm_start=False)),
                ("step, CG warm-started, no preconditioner", st._replace(cg_preconditioner="none")),
                ("step, CG from zero, no preconditioner", st._replace(cg_warm_start=False, cg_preconditioner="none"))]
    fns, iters = [], []
    for _, stv in variants:
        fnv, _ = simulate.compiled_chunk(stv, steps, state, params, consts)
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


def table(rows, facts) -> str:
    head = (f"{facts['particles']} particles, K = {facts['K']}, Ks = {facts['Ks']}, {facts['cg_iters']:.1f} CG "
            f"iterations/step, neighbour rebuilds in {100 * facts['rebuilds']:.0f} % of the steps, "
            f"{facts['device']} ({facts['cpus']} CPUs)\n\n"
            "| item | ms (median) | q25-q75 | share of the step |\n|---|---|---|---|")
    lines = [head]
    for r in rows:
        q = "" if np.isnan(r["q25"]) else f"{r['q25']:.3g}-{r['q75']:.3g}"
        lines.append(f"| {r['item']} | {r['ms']:.3g} | {q} | {100 * r['share']:.0f} % |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/study_case1.toml")
    ap.add_argument("--l0", type=float, default=0.007)
    ap.add_argument("--precision", default="float32", choices=["float32", "float64"])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--warm", type=float, default=0.1, help="simulated seconds before profiling")
    ap.add_argument("--out", default="experiments/results/profile_step.csv")
    a = ap.parse_args(argv)
    simulate.enable_compilation_cache()
    cfg = config.load(a.config).with_overrides({
        "l0": a.l0, "solver.precision": a.precision,
        "solver.cg_tol": 1e-5 if a.precision == "float32" else 1e-8,
        # the package's default numerics (the study configs carry the (P_j + P_i) gradient form)
        **config.DEFAULT_GRADIENT_FORM})
    rows, facts = profile(cfg, a.steps, a.repeats, a.warm)
    print(table(rows, facts))
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    with open(a.out, "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=["item", "ms", "q25", "q75", "share"])
        wr.writeheader()
        wr.writerows(rows)
    print(f"written {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
