"""What the one host driver costs: a run through ``simulate.run_batch`` (a batch of one, as
``simulate.run`` makes it: records, series, checkpoints, progress) against the same steps as one
compiled function, ``simulate.rollout(problem.build(cfg), params, remat="none")`` (the bare
chunks in a ``lax.scan``, no host loop, no records), and optionally against another checkout's
``simulate.run`` (e.g. the version before the driver), in interleaved rounds on one machine.

    python experiments/bench_driver.py [--config hydrostatic] [--end-time 0.3] [--rounds 3]
                                       [--ref-checkout DIR]

Prints a table (seconds per step, relaxed start and run together, compilation excluded; the
median over rounds and the spread) and writes it to experiments/results/bench_driver.md.  The
per-step probes of the driver and of the rollout are compared (the largest difference goes in the
title; tests/test_simulate.py checks they agree).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

import _common


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="hydrostatic")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--ref-checkout", default=None, help="another mpsjax checkout whose simulate.run to time beside")
    _common.add_common_args(ap, out=_common.RESULTS / "bench_driver.md", end_time=0.3)
    a = ap.parse_args(argv)
    _common.setup()
    import jax
    import jax.numpy as jnp

    from mpsjax import config, problem, simulate
    from mpsjax.records import SaveAt
    from mpsjax.schedule import Schedule

    over = {"run.end_time": a.end_time, "run.progress": False, "run.snapshot_times": []}
    cfg = config.load(a.config, over)
    path = config.resolve_path(a.config)
    sched = Schedule.of(cfg)
    prob = problem.build(cfg)
    params_b = jax.tree.map(lambda x: jnp.asarray(x)[None], prob.params)  # a batch of one, as simulate.run
    rollout = jax.jit(lambda p: simulate.rollout(prob, p, remat="none"))
    t0 = time.perf_counter()
    jax.block_until_ready(rollout(prob.params))  # compiles
    rollout_compile_s = time.perf_counter() - t0
    DRIVER, ROLLOUT = "driver (simulate.run_batch, batch of one)", "rollout (one compiled function)"
    times = {DRIVER: [], ROLLOUT: []}
    diff = 0.0
    checkouts = {}
    if a.ref_checkout:  # like for like: both checkouts' simulate.run in fresh subprocesses
        checkouts = {"simulate.run of this checkout, subprocess": str(_common.ROOT),
                     f"simulate.run of {a.ref_checkout}, subprocess": os.path.abspath(a.ref_checkout)}
        for k in checkouts:
            times[k] = []
    for r in range(a.rounds):
        with tempfile.TemporaryDirectory() as d:
            res = simulate.run_batch(cfg, params_b, d, saveat=SaveAt(steps=("probes",)))
        s = res.summaries[0]
        times[DRIVER].append((s["run_time_s"] + s["settle"]["wall_time_s"]) / (s["steps"] + s["settle"]["steps"]))
        t0 = time.perf_counter()
        r_out = jax.block_until_ready(rollout(prob.params))
        times[ROLLOUT].append((time.perf_counter() - t0) / (sched.n_total + sched.settle))
        diff = max(diff, float(np.max(np.abs(np.asarray(r_out.probes) - res.steps["probes"][0]))))
        for k, root in checkouts.items():
            ref = _common.run_in_checkout(root, path, over)
            settle = (ref["settle_s"], sched.settle) if ref["settle_s"] is not None else (0.0, 0)
            times[k].append((ref["run_s"] + settle[0]) / (ref["steps"] + settle[1]))
        print(f"round {r + 1}: " + ", ".join(f"{k.split(',')[0]} {1e3 * v[-1]:.1f} ms" for k, v in times.items()),
              file=sys.stderr, flush=True)
    base = float(np.median(times[ROLLOUT]))
    rows = [{"how": k, "median_ms": 1e3 * float(np.median(v)), "min_ms": 1e3 * min(v), "max_ms": 1e3 * max(v),
             "against_rollout": float(np.median(v)) / base} for k, v in times.items()]
    _common.write_table(rows, [a.out], {
        "how": "how", "s/step, median": ("median_ms", "{:.1f} ms"),
        "min-max": lambda r: f"{r['min_ms']:.1f}-{r['max_ms']:.1f} ms", "against the rollout": ("against_rollout", ".3f")},
        title=f"# The driver's cost ({a.config}, {cfg.run.end_time:g} s after a {cfg.run.settle_time:g} s relaxed start, "
              f"l0 = {cfg.l0:g}, {cfg.solver.precision}, {a.rounds} interleaved rounds, {os.cpu_count()} CPUs; "
              f"per step of relaxed start and run together; the rollout compiled in {rollout_compile_s:.1f} s; "
              f"largest difference of the per-step probes, driver against rollout: {diff:.3g} Pa)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
