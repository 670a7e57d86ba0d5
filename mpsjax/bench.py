"""Benchmark of the compiled step: ``mpsjax bench`` or ``python experiments/bench.py``.

For the reference tank (still water, 0.92 x 0.62, 0.31 m deep, 2-D) at each l0 and precision:
compile time, seconds per step (mean and standard deviation over repeats), particle-steps per
second, CG iterations per step, and the share of a step spent in the neighbour search and in the
pressure solve.  The shares come from timing, on the same state, the neighbour build alone and the
step with the CG capped at one iteration; the solve share is (t_step - t_step_cg1) / t_step scaled
by iterations / (iterations - 1).  Prints a Markdown table and writes it as CSV.
"""
from __future__ import annotations

import argparse
import csv
import os
import platform
import sys
import time
from typing import Any, NamedTuple

import numpy as np

from . import config


class Warm(NamedTuple):
    """A config's compiled chunk and a state a real run reaches (see :func:`warmed`)."""

    fn: Any
    state: Any
    params: Any
    consts: Any
    static: Any
    steps: int
    compile_s: float


def warmed(cfg: config.Config, warm: float, steps: int) -> Warm:
    """The state of ``cfg`` after its relaxed start (run.settle_time) and ``warm`` s of the run, as
    ``simulate.run`` reaches it (neighbour capacities regrown where they overflowed), with its
    compiled ``steps``-step chunk.  Timing from the initial lattice instead measures a state no
    run has: an impulsive start without the relaxed start can blow up in its first steps (the
    8-degree roll at l0 = 0.007, dt = 1e-3 does: 15 km/s after 40 steps, CG exiting after 11
    iterations) and overflowed neighbour lists are truncated.  Raises RuntimeError when that run
    does not finish."""
    import jax
    import jax.numpy as jnp

    from . import problem, simulate
    from .records import SaveAt

    c = cfg.with_overrides({"run.end_time": warm, "run.progress": False, "run.snapshot_times": [],
                            "run.peak_after": 0.0, "run.output_interval": min(cfg.run.output_interval, warm)})
    prob = problem.build(c)
    res = simulate.run_batch(c, jax.tree.map(lambda a: jnp.asarray(a)[None], prob.params), None, problem=prob,
                             saveat=SaveAt(series=False, snapshots=False, checkpoints=False), progress=False)
    if res.status[0] != "ok":
        raise RuntimeError(f"the warm-up run (l0 = {cfg.l0}, dt = {cfg.solver.dt}) did not finish: {res.summaries[0]['message']}")
    st, params, consts = res.static, prob.params, prob.consts
    state = jax.tree.map(lambda a: jnp.asarray(a[0]), res.state)
    fn, compile_s = problem.compiled_chunk(st, steps, state, params, consts)
    return Warm(fn, state, params, consts, st, steps, compile_s)


def timed_chunk(w: Warm) -> tuple[float, dict]:
    """One chunk of ``w`` from its state: (wall seconds per step, observables as numpy, the
    neighbour demand as a field ``demand``).  Raises RuntimeError when the chunk failed (a
    :class:`mpsjax.result.Result` other than OK, or a neighbour overflow): a timing of a broken
    state is not a timing of the solver."""
    import jax
    import jax.numpy as jnp

    from . import neighbors
    from .result import Result

    big = jnp.int32(2**30)
    t0 = time.perf_counter()
    _, obs = jax.block_until_ready(w.fn(w.state, w.params, w.consts, big))
    dt = (time.perf_counter() - t0) / w.steps
    o = {k: (neighbors.Demand(*map(np.asarray, v)) if k == "demand" else np.asarray(v)) for k, v in obs._asdict().items()}
    bad = sorted({Result(int(c)).name for c in o["result"] if c != Result.OK})
    if np.any(neighbors.overflows(w.static.spec, o["demand"])):
        bad.append("neighbour overflow")
    if bad:
        raise RuntimeError(f"the timed chunk failed ({', '.join(bad)}): not timing a broken state")
    return dt, o


FIELDS = ["l0", "precision", "preconditioner", "particles", "fluid", "compile_s", "s_per_step", "s_per_step_std",
          "particle_steps_per_s", "particle_steps_per_s_std", "cg_iters_mean", "rebuilds", "share_neighbors", "share_solve"]


def bench_case(cfg: config.Config, steps: int, repeats: int) -> dict:
    """Time one config from the state after its relaxed start and 0.05 s (:func:`warmed`): returns
    a row of FIELDS (rebuilds: the fraction of the timed steps that rebuilt the neighbour list;
    share_neighbors: those rebuilds' cost, a standalone build times that fraction, over the step's)."""
    import jax
    import jax.numpy as jnp

    from . import neighbors, problem, scene

    w = warmed(cfg, 0.05, steps)
    st, params, consts, state, compile_s = w.static, w.params, w.consts, w.state, w.compile_s
    big = jnp.int32(2**30)
    timed_chunk(w)  # first call after compiling
    times, iters, rebuilds = [], [], []
    for _ in range(repeats):
        t, obs = timed_chunk(w)
        times.append(t)
        iters.append(float(np.mean(obs["cg_iters"])))
        rebuilds.append(float(np.mean(obs["rebuilt"])))
    t_step = float(np.mean(times))
    active = consts.kind != scene.INACTIVE
    build = jax.jit(neighbors.build, static_argnums=0)
    jax.block_until_ready(build(st.spec, state.pos, active))
    t0 = time.perf_counter()
    for _ in range(steps):
        nl = build(st.spec, state.pos, active)
    jax.block_until_ready(nl)
    t_nbr = (time.perf_counter() - t0) / steps
    st1 = st._replace(pressure=st.pressure._replace(cg_max_iter=1))
    fn1, _ = problem.compiled_chunk(st1, steps, state, params, consts)
    jax.block_until_ready(fn1(state, params, consts, big))
    t0 = time.perf_counter()
    jax.block_until_ready(fn1(state, params, consts, big))
    t_cg1 = (time.perf_counter() - t0) / steps
    it = float(np.mean(iters))
    share_solve = max(0.0, (t_step - t_cg1) / t_step * it / max(it - 1.0, 1.0))
    n = int(np.asarray(active).sum())
    pps = [n / t for t in times]
    return {"l0": cfg.l0, "precision": cfg.solver.precision, "preconditioner": st.pressure.cg_preconditioner, "particles": n,
            "fluid": int((np.asarray(consts.kind) == scene.FLUID).sum()), "compile_s": compile_s,
            "s_per_step": t_step, "s_per_step_std": float(np.std(times)), "particle_steps_per_s": float(np.mean(pps)),
            "particle_steps_per_s_std": float(np.std(pps)), "cg_iters_mean": it,
            "rebuilds": float(np.mean(rebuilds)), "share_neighbors": t_nbr * float(np.mean(rebuilds)) / t_step,
            "share_solve": share_solve}


def scaling(rows: list[dict]) -> list[str]:
    """Per precision and preconditioner: how the cost per particle-step grows from the smallest to
    the largest scene (with the CG iterations beside it, since they grow with resolution). Lines
    of text."""
    out = []
    for prec, pc in sorted({(r["precision"], r.get("preconditioner", "jacobi")) for r in rows}):
        rs = sorted((r for r in rows if r["precision"] == prec and r.get("preconditioner", "jacobi") == pc),
                    key=lambda r: r["particles"])
        if len(rs) < 2:
            continue
        a, b = rs[0], rs[-1]
        ratio = a["particle_steps_per_s"] / b["particle_steps_per_s"]
        out.append(f"{prec}, {pc}: cost per particle-step grows {ratio:.2f} times from {a['particles']} to {b['particles']} "
                   f"particles; CG iterations per step {a['cg_iters_mean']:.1f} -> {b['cg_iters_mean']:.1f}")
    return out


def table(rows: list[dict]) -> str:
    """Markdown table of benchmark rows."""
    head = ("| l0 | precision | preconditioner | particles (fluid) | compile s | ms/step (std) | particle-steps/s (std) | "
            "CG it/step | rebuilds/step | neighbours | solve |\n|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        lines.append(f"| {r['l0']:g} | {r['precision']} | {r.get('preconditioner', 'jacobi')} | {r['particles']} ({r['fluid']}) | {r['compile_s']:.1f} | "
                     f"{1e3 * r['s_per_step']:.1f} ({1e3 * r['s_per_step_std']:.1f}) | "
                     f"{r['particle_steps_per_s']:.3g} ({r['particle_steps_per_s_std']:.2g}) | {r['cg_iters_mean']:.1f} | "
                     f"{r.get('rebuilds', 1.0):.2f} | "
                     f"{100 * r['share_neighbors']:.0f} % | {100 * r['share_solve']:.0f} % |")
    return "\n".join(lines)


def main(args) -> int:
    """Run the benchmark grid of args (l0 list, precision list, steps, repeats, out)."""
    import jax


    base = config.load(getattr(args, "config", None) or "hydrostatic")
    rows = []
    for l0 in args.l0:
        for prec in args.precision:
            for pc in getattr(args, "preconditioner", None) or [base.solver.cg_preconditioner]:
                over = {"l0": l0, "solver.precision": prec, "solver.cg_tol": 1e-8 if prec == "float64" else 1e-5,
                        "solver.cg_preconditioner": pc}
                if getattr(args, "dt", 0):
                    over["solver.dt"] = args.dt
                cfg = base.with_overrides(over)
                rows.append(bench_case(cfg, args.steps, args.repeats))
                print(f"done l0={l0} {prec} {pc}", file=sys.stderr, flush=True)
    dev = jax.devices()[0]
    print(f"device: {dev.platform} ({dev.device_kind}), {os.cpu_count()} CPUs, {platform.processor() or platform.machine()}")
    print(table(rows))
    for line in scaling(rows):
        print(line)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS)
        w.writeheader()
        w.writerows(rows)
    print(f"written {args.out}", file=sys.stderr)
    return 0


def add_arguments(ap: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The benchmark's options (shared by this script and ``mpsjax bench``)."""
    ap.add_argument("--config", default=None, help="scene (default configs/hydrostatic.toml)")
    ap.add_argument("--out", default=os.path.join("runs", "bench", "bench.csv"),
                    help="CSV file for the table (default runs/bench/bench.csv)")
    ap.add_argument("--l0", type=float, nargs="+", default=[0.01, 0.007])
    ap.add_argument("--precision", nargs="+", default=["float32", "float64"], choices=["float32", "float64", "mixed"])
    ap.add_argument("--preconditioner", nargs="+", default=None, choices=["jacobi", "multigrid", "none"],
                    help="CG preconditioners to compare, one row each (default: the config's)")
    ap.add_argument("--steps", type=int, default=50, help="timed steps per repeat")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--dt", type=float, default=5e-4, help="time step, s (default 5e-4, the study's; 0: the config's)")
    return ap


def parser():
    return add_arguments(argparse.ArgumentParser(description=__doc__.splitlines()[0]))


if __name__ == "__main__":
    from . import compilation

    compilation.enable_compilation_cache()
    sys.exit(main(parser().parse_args()))
