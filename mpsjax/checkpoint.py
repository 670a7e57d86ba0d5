"""Checkpoints of a run with orbax-checkpoint, for ``mpsjax run ... --resume``.

Layout: ``DIR/checkpoints/<step>/`` (one folder per checkpoint, named by the run step, counted from
t = 0 after the relaxed start), each an orbax ``CheckpointManager`` step with two items:

* ``state``: the full :class:`mpsjax.step.State` pytree of the batch as a dict, every leaf with a
  leading member axis (positions, velocities, pressure, which warm-starts CG, t, step, and the
  neighbour list ``nbr``: idx, count, max_cell, overflow), saved with ``ocp.args.StandardSave``,
  bit for bit;
* ``meta``: JSON (``ocp.args.JsonSave``, format 5): per member (``members``) its steps done,
  status, message, failure file, snapshot list and running statistics
  (:meth:`mpsjax.records.Record.to_json`, with ``rows`` = series rows written); the members'
  ``labels`` (a sweep's values), the neighbour spec (``Static.spec``: a resumed run rebuilds the
  identical Static and compiled chunk), the resolved config as TOML and cumulative timings.
  Python floats go through JSON as ``repr`` (exact; +-inf as Infinity).

Saves are synchronous: orbax writes each checkpoint to ``<step>.orbax-checkpoint-tmp-*`` and renames
it to ``<step>`` when complete (after writing ``commit_success.txt`` into it), so a killed process
never leaves a half checkpoint under a step name; leftover temporary folders are removed when a
manager is next opened, and :func:`latest` only returns steps whose folder holds the commit file.
Old checkpoints beyond ``run.checkpoint_keep`` are deleted after the new one is finalized.
"""
from __future__ import annotations

import os
from typing import Any

from . import io, neighbors
from .config import Config, ConfigError, to_dict

SUBDIR = "checkpoints"
FORMAT = 5  # 2: a batch of members (state with a leading member axis, per-member records); 3: the neighbour list keeps the positions it was built at (its Verlet skin test); 4: records carry the fluid volume (series.csv's volume column); 5: records carry the substep (series.csv's dt column, summary.json's time_step)
_COMMIT_FILE = "commit_success.txt"  # written by orbax into a checkpoint before its final rename


def directory(out_dir: str) -> str:
    """The checkpoint folder of an output folder: ``out_dir/checkpoints`` (absolute)."""
    return os.path.join(os.path.abspath(out_dir), SUBDIR)


def _ocp():
    import orbax.checkpoint as ocp  # imported on first use: it costs start-up time

    return ocp


class Manager:
    """Synchronous orbax ``CheckpointManager`` over ``out_dir/checkpoints`` keeping ``keep`` steps."""

    def __init__(self, out_dir: str, keep: int = 3):
        ocp = _ocp()
        opts = ocp.CheckpointManagerOptions(max_to_keep=max(1, int(keep)), create=True,
                                            enable_async_checkpointing=False, cleanup_tmp_directories=True)
        self.path = directory(out_dir)
        self._mgr = ocp.CheckpointManager(self.path, options=opts)

    def save(self, step: int, state, meta: dict) -> None:
        """Save ``state`` (a State) and ``meta`` (JSON-able dict) as checkpoint ``step`` and wait until
        it is finalized on disk (renamed from its temporary folder) before returning."""
        ocp = _ocp()
        if int(step) in self._mgr.all_steps():
            return
        self._mgr.save(int(step), args=ocp.args.Composite(state=ocp.args.StandardSave(state_to_tree(state)),
                                                          meta=ocp.args.JsonSave(meta)))
        self._mgr.wait_until_finished()

    def steps(self) -> list[int]:
        """Finalized checkpoint steps, ascending."""
        return _finalized(self.path, self._mgr.all_steps())

    def close(self) -> None:
        self._mgr.close()


def save(out_dir: str, step: int, state, meta: dict, keep: int = 3) -> None:
    """Save one checkpoint into ``out_dir/checkpoints`` (synchronously, keeping the newest ``keep``);
    :class:`Manager` does the same without reopening the folder each time."""
    mgr = Manager(out_dir, keep)
    try:
        mgr.save(step, state, meta)
    finally:
        mgr.close()


def _finalized(path: str, steps) -> list[int]:
    return sorted(int(s) for s in steps if os.path.isfile(os.path.join(path, str(int(s)), _COMMIT_FILE)))


def latest(out_dir: str) -> int | None:
    """The newest finalized checkpoint step in ``out_dir/checkpoints``, or None (no folder, or only
    temporary / incomplete ones).  Opens nothing for writing and creates nothing."""
    path = directory(out_dir)
    if not os.path.isdir(path):
        return None
    steps = [n for n in os.listdir(path) if n.isdigit() and os.path.isdir(os.path.join(path, n))]
    done = _finalized(path, steps)
    return done[-1] if done else None


def _reader(out_dir: str):
    ocp = _ocp()
    return ocp.CheckpointManager(directory(out_dir), options=ocp.CheckpointManagerOptions(
        create=False, enable_async_checkpointing=False))


def read_meta(out_dir: str, step: int) -> dict:
    """The JSON metadata of checkpoint ``step`` (see the module docstring)."""
    ocp = _ocp()
    mgr = _reader(out_dir)
    try:
        meta = mgr.restore(int(step), args=ocp.args.Composite(meta=ocp.args.JsonRestore())).meta
    finally:
        mgr.close()
    if meta.get("format") != FORMAT:
        raise ConfigError("--resume", directory(out_dir), f"checkpoint {step} has format {meta.get('format')!r}, "
                                                          f"this mpsjax reads format {FORMAT}")
    return meta


def restore(out_dir: str, step: int, like):
    """The State saved in checkpoint ``step``, restored onto the shapes, dtypes and device of
    ``like`` (a State or a State of ``jax.ShapeDtypeStruct``; its neighbour list must have the
    checkpoint's capacity: build the template from :func:`spec_from_json` of the metadata)."""
    import jax

    ocp = _ocp()
    dev = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    tmpl = jax.tree.map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=dev), state_to_tree(like))
    mgr = _reader(out_dir)
    try:
        tree = mgr.restore(int(step), args=ocp.args.Composite(state=ocp.args.StandardRestore(tmpl))).state
    finally:
        mgr.close()
    return tree_to_state(tree)


# --------------------------------------------------------------------------- conversions
def state_to_tree(state) -> dict:
    """State (NamedTuple with a NeighborList) -> nested dict of arrays (orbax's item)."""
    d = state._asdict()
    d["nbr"] = d["nbr"]._asdict()
    return d


def tree_to_state(tree: dict):
    """Inverse of :func:`state_to_tree`."""
    from .step import State

    t = dict(tree)
    t["nbr"] = neighbors.NeighborList(**t["nbr"])
    return State(**t)


def spec_to_json(spec: neighbors.NeighborSpec) -> dict:
    """NeighborSpec -> JSON-able dict (tuples as lists; plain ints and floats)."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in spec._asdict().items()}


def spec_from_json(d: dict) -> neighbors.NeighborSpec:
    """Inverse of :func:`spec_to_json`: the identical (equal, equally hashed) NeighborSpec."""
    return neighbors.NeighborSpec(dim=int(d["dim"]), cutoff=float(d["cutoff"]), lo=tuple(float(x) for x in d["lo"]),
                                  n_cells=tuple(int(x) for x in d["n_cells"]), cell_size=float(d["cell_size"]),
                                  cell_capacity=int(d["cell_capacity"]), capacity=int(d["capacity"]),
                                  short_cutoff=float(d.get("short_cutoff", 0.0)),
                                  short_capacity=int(d.get("short_capacity", 0)), skin=float(d.get("skin", 0.0)),
                                  lap_capacity=int(d.get("lap_capacity", 0)))


# --------------------------------------------------------------------------- resume checks
def _flat(d: Any, prefix: str = "") -> dict:
    if isinstance(d, dict):
        out = {}
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    if isinstance(d, list) and d and all(isinstance(x, dict) for x in d):
        out = {f"{prefix}.#": len(d)}
        for i, v in enumerate(d):
            out.update(_flat(v, f"{prefix}.{i}"))
        return out
    return {prefix: d}


# The failure thresholds: they stop a run, they do not change its trajectory, so a resumed run may
# change them (a run stopped by a bound judged too tight continues from its checkpoint), and the
# progress bar.
THRESHOLDS = ("solver.speed_max", "solver.cfl_max")
RESUME_MAY_CHANGE = THRESHOLDS + ("run.progress",)


def config_differences(old: Config, new: Config, ignore=()) -> list[tuple[str, Any, Any]]:
    """Every differing dotted key of two configs as (key, old value, new value), in schema order;
    keys in ``ignore`` are not compared.  A different number of [[probes]] (etc.) is reported as
    key ``probes`` with the two counts."""
    a, b = _flat(to_dict(old)), _flat(to_dict(new))
    out = []
    for k in list(a) + [k for k in b if k not in a]:
        if k in ignore:
            continue
        if a.get(k, "<unset>") != b.get(k, "<unset>"):
            out.append(((k.removesuffix(".#") if k.endswith(".#") else k), a.get(k, "<unset>"), b.get(k, "<unset>")))
    return out


def config_difference(old: Config, new: Config, ignore=()) -> tuple[str, Any, Any] | None:
    """The first of :func:`config_differences`, or None when the configs agree."""
    diffs = config_differences(old, new, ignore)
    return diffs[0] if diffs else None


def changed_thresholds(out_dir: str, cfg: Config) -> list[str]:
    """The keys of THRESHOLDS whose value in ``cfg`` differs from out_dir/config.toml's."""
    from .config import load

    changed = {k for k, _, _ in config_differences(load(os.path.join(out_dir, "config.toml")), cfg)}
    return [k for k in THRESHOLDS if k in changed]


def check_config(out_dir: str, cfg: Config, meta: dict | None = None) -> None:
    """Raise ConfigError (exit code 2) unless ``out_dir/config.toml`` (and the checkpoint's copy in
    ``meta``, if given) is the resolved ``cfg`` but for RESUME_MAY_CHANGE; the message names the
    first differing key."""
    from .config import load, loads

    path = os.path.join(out_dir, "config.toml")
    try:
        old = load(path)
    except ConfigError as e:
        raise ConfigError("--resume", path, f"cannot continue: the run's config.toml does not load ({e})") from None
    sources = [(old, path)]
    if meta is not None and "config" in meta:
        sources.append((loads(meta["config"]), f"the checkpoint in {directory(out_dir)}"))
    for prev, where in sources:
        diffs = config_differences(prev, cfg, ignore=RESUME_MAY_CHANGE)
        if diffs:
            key, was, now = diffs[0]
            n = len(diffs)
            raise ConfigError(key, now, f"differs from {where}, where it is {was!r} ({n} key(s) differ): "
                                        "--resume continues a run only with the same resolved config "
                                        f"(but for {', '.join(RESUME_MAY_CHANGE)})")


def resume_series(path: str, columns, rows: int) -> io.SeriesWriter:
    """Cut ``path`` (a series CSV) back to its header and first ``rows`` complete rows (written
    atomically) and return a SeriesWriter appending to it.  Raises ConfigError when the header is
    not ``columns`` or fewer rows are there."""
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.read().split("\n")
    except OSError as e:
        raise ConfigError("--resume", path, f"cannot be read: {e.strerror}") from None
    header = ",".join(columns)
    complete = lines[:-1]  # the text after the last newline is an unfinished row (or "")
    if not complete or complete[0] != header:
        raise ConfigError("--resume", path, f"header is not {header!r}")
    if len(complete) - 1 < rows:
        raise ConfigError("--resume", path, f"has {len(complete) - 1} complete rows; the checkpoint needs {rows}")
    io.write_text_atomic(path, "\n".join(complete[: rows + 1]) + "\n")
    return io.SeriesWriter(path, columns, append=True)


__all__ = ["SUBDIR", "directory", "Manager", "save", "latest", "read_meta", "restore", "check_config",
           "config_difference", "resume_series", "spec_to_json", "spec_from_json", "state_to_tree",
           "tree_to_state"]
