"""Devices and processes: a 1-D ``"batch"`` mesh for a sweep's members, on one process or many.

A sweep's members are a leading axis ``M`` of every array of a pytree.  They are padded to a
multiple of the global device count (:func:`pad`), placed on the mesh with the member axis split
across the devices (:func:`put` with :func:`batch_sharding`; constants with :func:`replicated`),
run by one jitted, vmapped function, and fetched back to host numpy on every process
(:func:`get`).  One CPU, one GPU, several local devices or several processes run the same code.

Several processes (hosts, or local CPU processes) form one JAX cluster with :func:`initialize`,
called in every process before anything else touches JAX::

    # process i of 2, on one machine
    devices.initialize("127.0.0.1:12345", num_processes=2, process_id=i, cpu_devices=2)
    m = devices.mesh()                       # 4 devices: 2 of process 0, then 2 of process 1
    x, n_pad = devices.pad(members, m.size)  # (M, ...) -> (M + n_pad, ...), a multiple of 4
    xs = devices.put(x, devices.batch_sharding(m))
    cs = devices.put(constants, devices.replicated(m))
    out = devices.unpad(devices.get(step(xs, cs)), n_pad)   # host numpy, the same on every process
    if devices.is_writer(): ...                                # only process 0 writes files

Every process must hold the same full host arrays when it calls :func:`put` (each places only
the slices its own devices own) and must call :func:`put`, the jitted function and :func:`get`
in the same order, since each is a collective program.

This module imports only ``jax`` and ``numpy`` and changes no JAX setting when imported; the
settings :func:`initialize` needs are applied inside it.
"""
from __future__ import annotations

import ipaddress
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P, Sharding

AXIS = "batch"  # the mesh axis name the member axis is split over

__all__ = ["AXIS", "initialize", "mesh", "batch_sharding", "replicated", "pad", "unpad", "put",
           "get", "is_writer"]


def _is_loopback(address: str) -> bool:
    host = address.rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _set_cpu_collectives() -> None:
    """Cross-process collectives for the CPU backend: gloo (over TCP).

    Without them a computation over the devices of several CPU processes fails to run.  Newer
    JAX (0.5 on; 0.10 here) already defaults ``jax_cpu_collectives_implementation`` to
    ``"gloo"``; this keeps an explicit choice (``"mpi"``) and turns gloo on where the option's
    default is ``None`` or where only the older boolean ``jax_cpu_enable_gloo_collectives``
    exists.
    """
    values = jax.config.values
    if "jax_cpu_collectives_implementation" in values:
        if values["jax_cpu_collectives_implementation"] is None:
            jax.config.update("jax_cpu_collectives_implementation", "gloo")
    elif "jax_cpu_enable_gloo_collectives" in values:
        jax.config.update("jax_cpu_enable_gloo_collectives", True)


def initialize(coordinator: str | None = None, num_processes: int | None = None,
               process_id: int | None = None, *, cpu_devices: int | None = None,
               **kwargs: Any) -> None:
    """Join this process to a JAX cluster (``jax.distributed.initialize``).

    Call it in every process, before any other JAX call (even ``jax.devices()``): JAX refuses
    it once a backend exists.  After it, ``jax.devices()`` lists the devices of all processes
    (ordered by process), ``jax.local_devices()`` this process's own.

    Args:
      coordinator: ``"host:port"`` of process 0, which also runs the coordination service there.
        ``None``: what JAX reads itself, ``JAX_COORDINATOR_ADDRESS`` or a detected cluster
        (Slurm, Open MPI, Cloud TPU, Kubernetes).  JAX reads no environment variable for
        ``num_processes`` or ``process_id``: outside such a cluster pass them.  For a loopback
        coordinator (``127.0.0.1:port``, ``localhost:port``) the service binds to that address
        only, not to every interface (JAX's default, ``[::]:port``).
      num_processes: how many processes form the cluster (``None``: detected).
      process_id: this process's index, ``0 <= process_id < num_processes`` (``None``: detected).
      cpu_devices: how many CPU devices this process exposes (``jax_num_cpu_devices``; the same
        as ``--xla_force_host_platform_device_count`` in ``XLA_FLAGS``).  ``None``: unchanged
        (one, unless ``XLA_FLAGS`` says otherwise).
      **kwargs: passed on to ``jax.distributed.initialize`` (``initialization_timeout``,
        ``local_device_ids``, ``coordinator_bind_address``, ...).
    """
    _set_cpu_collectives()
    if cpu_devices is not None:
        jax.config.update("jax_num_cpu_devices", int(cpu_devices))
    if coordinator is not None and _is_loopback(coordinator):
        kwargs.setdefault("coordinator_bind_address", coordinator)
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes,
                               process_id=process_id, **kwargs)


def mesh(devices=None) -> Mesh:
    """A 1-D mesh with axis ``"batch"`` over ``devices`` (default ``jax.devices()``: every
    device of every process, in JAX's global order).  ``mesh(...).size`` is the device count
    the member axis is padded to."""
    devices = jax.devices() if devices is None else list(devices)
    return Mesh(np.array(devices), (AXIS,))


def batch_sharding(mesh: Mesh) -> NamedSharding:
    """Axis 0 (the members, ``M``, a multiple of ``mesh.size``) split over the ``"batch"``
    axis: device ``d`` holds members ``[d * M / D, (d + 1) * M / D)``; other axes whole."""
    return NamedSharding(mesh, P(AXIS))


def replicated(mesh: Mesh) -> NamedSharding:
    """A whole copy on every device of ``mesh`` (constants shared by all members)."""
    return NamedSharding(mesh, P())


def _axis_size(leaves, axis: int) -> int:
    sizes = {np.shape(x)[axis] for x in leaves}
    if len(sizes) != 1:
        raise ValueError(f"leaves differ in their size along axis {axis}: {sorted(sizes)}")
    return sizes.pop()


def pad(tree, n: int, axis: int = 0):
    """Pad the member axis to a multiple of ``n`` by repeating the first member.

    Args:
      tree: pytree of arrays, each ``(..., M, ...)`` with the same ``M`` on ``axis``.
      n: the multiple (the device count, ``mesh.size``).
      axis: the member axis (0: ``(M, ...)``).

    Returns:
      ``(padded, n_pad)``: each leaf ``(..., M + n_pad, ...)``, its last ``n_pad`` entries on
      ``axis`` copies of entry 0 (a real member, so a padded slot computes nothing unusual);
      ``n_pad = -M mod n`` (0: the leaves are returned as they are).  Host leaves stay numpy,
      JAX arrays stay JAX arrays.
    """
    leaves = jax.tree.leaves(tree)
    if not leaves:
        return tree, 0
    m = _axis_size(leaves, axis)
    if m == 0:
        raise ValueError("cannot pad an empty member axis")
    n_pad = -m % int(n)
    if n_pad == 0:
        return tree, 0

    def one(x):
        xp = jax.numpy if isinstance(x, jax.Array) else np
        x = xp.asarray(x)
        first = xp.take(x, xp.zeros(n_pad, dtype=np.int32), axis=axis)
        return xp.concatenate([x, first], axis=axis)

    return jax.tree.map(one, tree), n_pad


def unpad(tree, n_pad: int, axis: int = 0):
    """Drop the last ``n_pad`` members (what :func:`pad` added) of every leaf on ``axis``:
    ``(..., M + n_pad, ...) -> (..., M, ...)``."""
    if n_pad == 0:
        return tree

    def one(x):
        index = [slice(None)] * np.ndim(x)
        index[axis] = slice(0, np.shape(x)[axis] - n_pad)
        return x[tuple(index)]

    return jax.tree.map(one, tree)


def _identity(x):
    return x


def put(tree, sharding):
    """Host arrays -> global JAX arrays laid out by ``sharding`` (multi-process safe).

    Args:
      tree: pytree of host arrays (numpy, scalars, fully addressable JAX arrays), the whole
        global array in every process, the same everywhere.  Under :func:`batch_sharding` each
        leaf is ``(M, ...)`` with ``M`` a multiple of the device count (:func:`pad` first).
      sharding: one ``jax.sharding.Sharding`` for every leaf, or a pytree of them that is a
        prefix of ``tree``, each for the whole subtree below it (e.g.
        ``{"members": batch_sharding(m), "constants": replicated(m)}``).

    Returns:
      the same pytree of ``jax.Array`` with the leaves' shapes, the given sharding, each
      process's devices holding only their slices (``jax.make_array_from_callback``).  Dtypes
      are JAX's canonical ones (float64 becomes float32 unless ``jax_enable_x64``).  A global
      array that spans other processes' devices is resharded by a jitted identity instead.
    """
    def one(x, s):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            return jax.jit(_identity, out_shardings=s)(x)
        x = np.asarray(x)
        dtype = jax.dtypes.canonicalize_dtype(x.dtype)
        if dtype != x.dtype:
            x = x.astype(dtype)
        return jax.make_array_from_callback(x.shape, s, lambda index: x[index])

    def subtree(s, sub):
        return jax.tree.map(lambda x: one(x, s), sub)

    if isinstance(sharding, Sharding):
        return subtree(sharding, tree)
    return jax.tree.map(subtree, sharding, tree, is_leaf=lambda s: isinstance(s, Sharding))


def _replicated_like(s: Sharding) -> Sharding:
    if isinstance(s, NamedSharding):
        return NamedSharding(s.mesh, P(), memory_kind=s.memory_kind)
    return NamedSharding(Mesh(np.array(s._device_assignment), ("all",)), P())


def get(tree):
    """Global JAX arrays -> host numpy arrays, the whole arrays, on every process.

    Args:
      tree: pytree of ``jax.Array`` (any sharding, e.g. :func:`batch_sharding`'s ``(M, ...)``),
        numpy arrays or scalars.

    Returns:
      the same pytree of ``numpy.ndarray`` with the global shapes.  Leaves that span other
      processes' devices are gathered (all of them in one jitted program, replicated out, like
      ``multihost_utils.process_allgather(x, tiled=True)``), which every process must call;
      replicated and local leaves are copied without communication.  Host leaves are returned
      as they are (``process_allgather`` would stack or concatenate each process's copy).
    """
    leaves, treedef = jax.tree.flatten(tree)
    out: list = [None] * len(leaves)
    gather = []
    for i, x in enumerate(leaves):
        if not isinstance(x, jax.Array):
            out[i] = np.asarray(x)
        elif x.is_fully_addressable:
            out[i] = np.asarray(x)
        elif x.is_fully_replicated:
            out[i] = np.asarray(x.addressable_data(0))
        else:
            gather.append(i)
    if gather:
        xs = [leaves[i] for i in gather]
        try:
            ys = jax.jit(_identity, out_shardings=[_replicated_like(x.sharding) for x in xs])(xs)
        except ValueError:  # leaves on different device sets: gather them one by one
            from jax.experimental import multihost_utils
            ys = [multihost_utils.process_allgather(x, tiled=True) for x in xs]
        for i, y in zip(gather, ys):
            out[i] = np.asarray(y.addressable_data(0) if isinstance(y, jax.Array) else y)
    return jax.tree.unflatten(treedef, out)


def is_writer() -> bool:
    """True in the process that writes files (process 0; the only process when there is one)."""
    return jax.process_index() == 0
