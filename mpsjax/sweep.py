"""Vectorised sweeps: many members (values of one traced parameter) in one compiled call, a thin
caller of the one driver (:func:`mpsjax.simulate.run_batch`).

``sweep(cfg, "baffles.0.height", values, out_dir)`` runs every member to ``run.end_time`` with
``jax.vmap`` over the member axis of the state and :class:`mpsjax.step.Params`; the scene arrays
are shared, so one compilation serves every value (:data:`mpsjax.traced.TRACED` lists the keys
that may be swept; a static key is refused, naming it).  Members are sharded over every device
JAX sees (``mpsjax sweep --distributed`` spans several processes: :mod:`mpsjax.devices`), in
batches that fit memory (``batch`` overrides), and each member gets what a run gets: its own
folder ``OUT/members/NNN/`` (series.csv streamed as it runs, snapshots, failure.vtp,
summary.json, config.toml), checkpoints of the batch (``OUT/batches/NNN/checkpoints``) with
resume, and a progress bar.  A member that fails is frozen and reported; the others finish.

``OUT/sweep.csv`` (one row per finished member: the value, status, peak and raw peak of each probe,
mean wall forces, CG and CFL statistics, volume drift, message) and ``OUT/summary.json`` are rewritten after each
batch.
"""
from __future__ import annotations

import math
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from . import devices as dev, io, memory, outputs, problem as problem_mod, simulate
from .config import Config, ConfigError, to_toml
from .records import SaveAt
from .traced import member_configs


def stack_params(params, key: str, values, seeds=None):
    """Params with a leading member axis (M, ...): ``params`` with ``key`` set to each value (and
    run.seed to seeds[i], when given: (M,))."""
    members = [problem_mod.with_param(params, key, v) for v in values]
    if seeds is not None:
        members = [problem_mod.with_param(p, "run.seed", s) for p, s in zip(members, seeds)]
    return jax.tree.map(lambda *xs: jnp.stack(xs), *members)


def batch_size(cfg: Config, st, n_particles: int, members: int, n_dev: int) -> int:
    """Members per batch: as many as the memory estimate allows (a multiple of the device count)."""
    itemsize = np.dtype(problem_mod.state_dtype(cfg.solver.precision)).itemsize
    est = memory.memory_estimate(n_particles, st.spec.capacity, cfg.dim, itemsize, st.spec)
    avail, _ = memory.available_memory(cfg.run.memory_limit)
    per_dev = max(1, int(0.5 * avail // est)) if avail else members
    return max(n_dev, min(members, per_dev * n_dev) // n_dev * n_dev)


COLUMNS_AFTER_PEAKS = ("wall_force_left", "wall_force_right", "cg_mean", "cg_max", "worst_cfl", "escaped_particles",
                       "volume_drift", "active_particles", "message")


def table_row(s: dict, names, seeds: bool = False) -> list[str]:
    """One sweep.csv row of a member summary (``value``, and ``seed`` when seeds are swept, added)."""
    num = lambda v: "" if v is None else repr(float(v))
    p = s["particles"]
    return [repr(s["value"]), *([str(s["seed"])] if seeds else []), s["status"], *[num(s["peaks"][n]) for n in names], *[num(s["peaks_raw"][n]) for n in names],
            num(s["wall_force_mean"]["left"]), num(s["wall_force_mean"]["right"]), repr(s["cg_iterations"]["mean"]),
            str(s["cg_iterations"]["max"]), repr(s["worst_cfl"]), str(s["escaped_particles"]), num(s["volume"]["drift"]),
            str(p["fluid"] + p["wall"] + p["dummy"]), '"' + s["message"].replace('"', "'") + '"']


def write_table(cfg: Config, res: dict, out_dir: str) -> None:
    """sweep.csv and summary.json of the members so far."""
    names = [p.name for p in cfg.probes]
    seeds = res.get("seeds") is not None
    cols = [res["key"], *(["seed"] if seeds else []), "status", *[f"peak_{n}" for n in names], *[f"raw_peak_{n}" for n in names], *COLUMNS_AFTER_PEAKS]
    lines = [",".join(cols)] + [",".join(table_row(s, names, seeds)) for s in res["members"]]
    io.write_text_atomic(os.path.join(out_dir, "sweep.csv"), "\n".join(lines) + "\n")
    io.write_json_atomic(os.path.join(out_dir, "summary.json"), {k: v for k, v in res.items() if k != "series"})


def sweep(cfg: Config, key: str, values, out_dir: str | None = None, *, batch: int | None = None, devices=None,
          progress: bool | None = None, resume: bool = False, overwrite: bool = False, seeds=None) -> dict:
    """Run the config once per value of traced key ``key`` (vmapped, sharded, batched); with
    ``seeds`` (whole numbers >= 0, :data:`run.seed`), once per value and seed: members value-major,
    so that realisations of one design sit together (each member's summary gains 'seed', and
    sweep.csv a seed column).  With
    out_dir, write the outputs of the module docstring there (refused when it already holds a run,
    unless ``overwrite`` or ``resume``).  Returns a dict with 'key', 'values', 'members' (each
    member's summary, as a run's summary.json, plus 'value'), 'series' (per member
    {column: (R,) array}, the columns of a run's series.csv), 'failed' (how many members are not
    'ok'), 'wall_s', 'batch', 'devices'."""
    wall0 = time.perf_counter()
    values = np.asarray(values, float)
    member_seeds = None
    if seeds is not None:
        seeds = [int(v) for v in seeds]
        if not seeds or len(set(seeds)) != len(seeds):
            raise ConfigError("--seeds", seeds, "must be distinct whole numbers >= 0, at least one")
        member_configs(cfg, "run.seed", seeds)  # each seed in range
        member_seeds = np.tile(np.asarray(seeds, int), len(values))
        values = np.repeat(values, len(seeds))
    cfgs = member_configs(cfg, key, values)  # validates every value (ConfigError names key and value)
    if member_seeds is not None:
        cfgs = [c.with_overrides({"run.seed": int(sd)}) for c, sd in zip(cfgs, member_seeds)]
    prob = problem_mod.build(cfg)
    devs = list(devices) if devices is not None else jax.devices()
    if batch is None and jax.process_count() > 1:  # every process must choose the same batches
        batch = len(values)
    bsz = batch or batch_size(cfg, prob.static, prob.consts.rest.shape[0], len(values), len(devs))
    if bsz < 1:
        raise ConfigError("--batch", bsz, "must be >= 1")
    write = out_dir is not None and dev.is_writer()
    if write:
        outputs.claim(out_dir, overwrite=overwrite, resume=resume)
        os.makedirs(out_dir, exist_ok=True)
        io.write_text_atomic(os.path.join(out_dir, "config.toml"), to_toml(cfg))
    res = {"key": key, "values": values.tolist(), "seeds": None if member_seeds is None else member_seeds.tolist(), "members": [], "series": [], "failed": 0, "batch": bsz,
           "devices": [str(d) for d in devs[:max(1, min(len(devs), bsz))]]}
    n_batches = math.ceil(len(values) / bsz)
    for b in range(n_batches):
        b0 = b * bsz
        vals, mc = values[b0: b0 + bsz], cfgs[b0: b0 + bsz]
        sds = None if member_seeds is None else member_seeds[b0: b0 + bsz]
        root = dirs = None
        if out_dir is not None:
            root = os.path.join(out_dir, "batches", f"{b:03d}")
            dirs = [os.path.join(out_dir, "members", f"{b0 + i:03d}") for i in range(len(vals))]
            if write:
                os.makedirs(root, exist_ok=True)
                if not (resume and os.path.exists(os.path.join(root, "config.toml"))):
                    io.write_text_atomic(os.path.join(root, "config.toml"), to_toml(cfg))
        out = simulate.run_batch(cfg, stack_params(prob.params, key, vals, sds), root, member_dirs=dirs, member_cfgs=mc,
                                 saveat=SaveAt(), resume=resume, progress=progress, devices=devs, problem=prob,
                                 labels=[float(v) for v in vals] if sds is None else [[float(v), int(sd)] for v, sd in zip(vals, sds)],
                                 desc=f"batch {b + 1}/{n_batches}" if n_batches > 1 else "sweep")
        if write and root is not None:
            io.write_text_atomic(os.path.join(root, "config.toml"), to_toml(cfg))  # thresholds as given now
        prob = prob._replace(static=out.static)
        for i, v in enumerate(vals):
            s = dict(out.summaries[i], value=float(v))
            if sds is not None:
                s["seed"] = int(sds[i])
            res["members"].append(s)
            res["series"].append(out.series[i])
        res["failed"] = sum(m["status"] != "ok" for m in res["members"])
        res["wall_s"] = time.perf_counter() - wall0
        if write:
            write_table(cfg, res, out_dir)
    return res


run_sweep = sweep  # the package-level name (mpsjax.run_sweep): ``mpsjax.sweep`` is this module
