"""The GPU check: one table of what a GPU user waits for and what a run holds, in one short script.

    python experiments/gpu_check.py [--size full|small] [--steps 20] [--members 64]
                                    [--out experiments/results/gpu_check_<platform>.md]

Still water in the reference tank (configs/hydrostatic.toml: 0.92 x 0.62 m, 0.31 m deep, 0.46 m
wide in 3-D; float32, cg_tol 1e-5, dt 1e-3, the config's multigrid/Jacobi choice) at each size of
--size:

- ``full`` (a GPU; under 8 minutes on one): 2-D at l0 = 0.01 (4,492 particles) and 0.0026
  (48,146), 3-D at l0 = 0.01 (280,072 particles, 131,192 of them fluid), and a sweep of --members
  (64) realisations (run.seed 1..M) of the 2-D l0 = 0.01 tank;
- ``small`` (a CPU, and the test in tests/test_bench.py): 2-D at l0 = 0.04 and 0.02, 3-D at
  l0 = 0.08, and a sweep of 4 members at l0 = 0.04, each timed after 5 ms of relaxed start and
  5 ms of run.

Per scene: the cold compile time of its chunk (the persistent compilation cache is off in this
script, so it is what a first run pays), ms per step over --steps steps after 0.03 s of run (from
a 0.02 s relaxed start, :func:`mpsjax.bench.warmed`; small sizes: 5 ms each), CG iterations per step, the fraction of
steps that rebuilt the Verlet neighbour list, and the peak memory so far (the device's
``peak_bytes_in_use`` where it reports one, else the host process's largest resident set, which
includes everything imported).  The sweep row: ms per chunk step of all M members in one compiled
call (``mpsjax.batch.compiled``, vmapped on a GPU, lax.map'ed on a CPU), and the throughput in
member-steps per second against one member alone on the driver's unbatched path, both from their
initial lattices.  Prints the table and writes it as Markdown
(and CSV beside it).
"""
from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import time

import _common

_common.setup(x64=False, cache=False)  # float32 runs; a cold compile is what the table reports
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from mpsjax import bench, config, problem, scene  # noqa: E402
from mpsjax.batch import compiled, member_strategy  # noqa: E402

SIZES = {
    "full": {"scenes": [(2, 0.01), (2, 0.0026), (3, 0.01)], "sweep_l0": 0.01, "members": 64, "settle": 0.02, "warm": 0.03},
    "small": {"scenes": [(2, 0.04), (2, 0.02), (3, 0.08)], "sweep_l0": 0.04, "members": 4, "settle": 0.005, "warm": 0.005},
}
BASE = {"solver.precision": "float32", "solver.cg_tol": 1e-5, "solver.dt": 1e-3, "run.progress": False,
        "run.snapshot_times": []}


def scene_config(dim: int, l0: float, settle: float = 0.02) -> config.Config:
    """configs/hydrostatic.toml at l0 in 2-D or 3-D (its probes at mid-width in 3-D), a relaxed
    start of ``settle`` s."""
    over = {**BASE, "l0": l0, "dim": dim, "run.settle_time": settle}
    if dim == 3:
        over.update({"probes.0.position": [0.0, 0.23, 0.06], "probes.1.position": [0.0, 0.23, 0.25]})
    return config.load("hydrostatic", over)


def peak_memory_mb() -> tuple[float, str]:
    """(MB, what): the first device's peak bytes in use, or the host process's largest resident set."""
    stats = jax.devices()[0].memory_stats() or {}
    if "peak_bytes_in_use" in stats:
        return stats["peak_bytes_in_use"] / 2**20, "device peak"
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "host max RSS"


def scene_row(dim: int, l0: float, steps: int, settle: float, warm: float) -> dict:
    """The row of one scene (see the module docstring): timed after ``settle`` s of relaxed start
    and ``warm`` s of run."""
    cfg = scene_config(dim, l0, settle)
    w = bench.warmed(cfg, warm, steps)
    bench.timed_chunk(w)  # the first call after compiling
    t, obs = bench.timed_chunk(w)
    mem, what = peak_memory_mb()
    n = int(np.sum(np.asarray(w.consts.kind) != scene.INACTIVE))
    return {"case": f"{dim}-D still water, l0 = {l0:g}", "particles": n, "members": 1, "compile_s": round(w.compile_s, 1),
            "ms_per_step": round(1e3 * t, 2), "cg_iters": round(float(np.mean(obs["cg_iters"])), 1),
            "rebuild_rate": round(float(np.mean(obs["rebuilt"])), 3), "member_steps_per_s": round(1 / t, 1),
            "throughput_vs_one": 1.0, "peak_memory_MB": round(mem, 0), "memory": what}


def _time_members(prob, members: int, steps: int) -> tuple[float, float, object]:
    """(compile s, s per chunk step, observables) of ``members`` realisations (run.seed 1..M) in
    one compiled chunk call from their initial lattices (still water: nothing to blow up), timed on
    the second call; one member runs the driver's unbatched path, as a run does."""
    seeds = jnp.arange(1, members + 1, dtype=jnp.float32)
    params_b = jax.tree.map(lambda a: jnp.broadcast_to(a, (members,) + jnp.shape(a)), prob.params)._replace(seed=seeds)
    fns = compiled(prob.static, steps, 0, members == 1, None, member_strategy())
    state = fns.init(params_b, prob.consts, jnp.float32(0.0))
    stops = jnp.full((members,), 2**30, jnp.int32)
    t0 = time.perf_counter()
    state, obs = jax.block_until_ready(fns.chunk(state, params_b, prob.consts, stops))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    _, obs = jax.block_until_ready(fns.chunk(state, params_b, prob.consts, stops))
    t = (time.perf_counter() - t0) / steps
    codes = np.asarray(obs.result)
    if np.any(codes != 0):
        raise RuntimeError(f"the sweep's timed chunk failed (codes {sorted(set(codes.ravel().tolist()))})")
    return compile_s, t, obs


def sweep_row(l0: float, members: int, steps: int) -> dict:
    """The sweep's row: M members against one, both from their initial lattices (:func:`_time_members`)."""
    prob = problem.build(scene_config(2, l0))
    _, t1, _ = _time_members(prob, 1, steps)
    compile_s, t, obs = _time_members(prob, members, steps)
    mem, what = peak_memory_mb()
    rate = members / t
    return {"case": f"sweep of {members} seeds, 2-D l0 = {l0:g} ({member_strategy()})",
            "particles": int(np.sum(np.asarray(prob.consts.kind) != scene.INACTIVE)), "members": members,
            "compile_s": round(compile_s, 1), "ms_per_step": round(1e3 * t, 2),
            "cg_iters": round(float(np.mean(obs.cg_iters)), 1), "rebuild_rate": round(float(np.mean(obs.rebuilt)), 3),
            "member_steps_per_s": round(rate, 1), "throughput_vs_one": round(rate * t1, 2),
            "peak_memory_MB": round(mem, 0), "memory": what}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", choices=tuple(SIZES), default="full" if jax.default_backend() == "gpu" else "small")
    ap.add_argument("--steps", type=int, default=20, help="timed steps per scene (default %(default)s)")
    ap.add_argument("--members", type=int, default=None, help="sweep members (default 64 full, 4 small)")
    ap.add_argument("--out", default=None, help="Markdown table (default experiments/results/gpu_check_<platform>.md)")
    a = ap.parse_args(argv)
    size = SIZES[a.size]
    dev = jax.devices()[0]
    out = a.out or _common.RESULTS / f"gpu_check_{dev.platform}.md"
    t_start = time.perf_counter()
    rows = []
    for dim, l0 in size["scenes"]:
        rows.append(scene_row(dim, l0, a.steps, size["settle"], size["warm"]))
        print(rows[-1], file=sys.stderr, flush=True)
    rows.append(sweep_row(size["sweep_l0"], a.members or size["members"], a.steps))
    total = time.perf_counter() - t_start
    title = (f"GPU check ({a.size} sizes) on {dev.platform} ({dev.device_kind}), {os.cpu_count()} CPUs, "
             f"{platform.processor() or platform.machine()}, jax {jax.__version__}; float32; {a.steps} timed steps a "
             f"scene; {total:.0f} s in all.  Command: python experiments/gpu_check.py --size {a.size}")
    _common.write_table(rows, out, title=title)
    return 0


if __name__ == "__main__":
    sys.exit(main())
