"""The member axis: a config's compiled functions over M members (a run is a batch of one, a
sweep a batch of many, forward-mode gradients a batch with tangents), as the driver
(:mod:`mpsjax.simulate`) calls them.  :func:`compiled` builds and caches them per Static."""
from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from jax import lax
from jax.sharding import PartitionSpec as P

from . import devices as dev, neighbors, scene as scene_mod
from .problem import init_state, make_chunk
from .step import State, Static, resolve

MEMBERS = "members"  # the name of the member axis of a batch
B, BT = P(dev.AXIS), P(None, dev.AXIS)  # members split over the mesh (tangents: their axis 1)


class Compiled(NamedTuple):
    """jit'ed functions over a member axis M (T tangent directions):

    init(params (M,), consts, t0) -> State (M,); chunk(state, params, consts, stops (M,)[, d_fl,
    d_par]) -> (state, Observables (M, L, ...)[, tangents]); rebuild(state, params, consts) ->
    state with fresh neighbour lists; init_tangent(params, d_par (T, M), consts, t0) -> (T, M, N, D)
    position tangents; kinds(params, consts) -> (M, N) particle kinds with the plates placed."""

    init: Callable
    chunk: Callable
    rebuild: Callable
    init_tangent: Callable
    kinds: Callable


def float_part(s: State):
    """The floating-point part of a State that tangents follow: (pos, vel, p, t)."""
    return (s.pos, s.vel, s.p, s.t)


def member_strategy(backend: str | None = None) -> str:
    """How a device steps the members it holds: 'vmap' (one batched computation: a GPU runs the
    members in parallel) or 'map' (``lax.map``: one member after another, each the unbatched
    step).  On a CPU, vmap gains nothing from parallel hardware and costs much (CG's batched
    loop runs to the slowest member, batched gathers): 2 members vmapped took 2.6 times one
    member (study Case 2, l0 = 0.01; experiments/bench_sweep.py), so CPUs map.  Parallelism on a
    CPU comes from splitting members over host devices (``--cpu-devices``)."""
    return "map" if (backend or jax.default_backend()) == "cpu" else "vmap"


def _tangent_chunk(one_chunk):
    """chunk_tan(state, params, consts, stop, d_fl (T, ...), d_par (T, ...)) -> (state, obs,
    tangents of (probes, wall_force)): one_chunk pushed forward along T directions (jvp, vmapped
    over the directions; the primal does not depend on the direction: the first one's is kept)."""

    def chunk_tan(state, params, consts, stop, d_fl, d_par):
        def fun(fl, par):
            s_in = state._replace(pos=fl[0], vel=fl[1], p=fl[2], t=fl[3])
            s_out, obs = one_chunk(s_in, par, consts, stop)
            return (float_part(s_out), (obs.probes, obs.wall_force)), (s_out, obs)

        def one(dfl, dpar):
            _, tan, aux = jax.jvp(fun, (float_part(state), params), (dfl, dpar), has_aux=True)
            return tan, aux

        tans, aux = jax.vmap(one)(d_fl, d_par)
        s_out, obs = jax.tree.map(lambda a: a[0], aux)
        return s_out, obs, tans

    return chunk_tan


def _over_members(chunk, chunk_m, n_tan: int, strategy: str):
    """(f, (in_specs, out_specs)): the chunk over the member axis, vmapped or lax.map'ed."""
    if n_tan == 0:
        specs = (B, B, P(), B), B
        if strategy == "vmap":
            return jax.vmap(chunk_m, in_axes=(0, 0, None, 0), axis_name=MEMBERS), specs

        def f(state, params, consts, stop):
            return lax.map(lambda a: chunk(a[0], a[1], consts, a[2]), (state, params, stop))

        return f, specs
    specs = (B, B, P(), B, BT, BT), (B, B, BT)
    chunk_tan = _tangent_chunk(chunk_m if strategy == "vmap" else chunk)
    if strategy == "vmap":
        return jax.vmap(chunk_tan, in_axes=(0, 0, None, 0, 1, 1), out_axes=(0, 0, 1), axis_name=MEMBERS), specs

    def f_tan(state, params, consts, stop, d_fl, d_par):
        front = lambda t: jax.tree.map(lambda a: jnp.moveaxis(a, 1, 0), t)  # noqa: E731 (T, M) -> (M, T)
        s_, o_, tans = lax.map(lambda a: chunk_tan(a[0], a[1], consts, a[2], a[3], a[4]),
                               (state, params, stop, front(d_fl), front(d_par)))
        return s_, o_, jax.tree.map(lambda a: jnp.moveaxis(a, 0, 1), tans)

    return f_tan, specs


@functools.lru_cache(maxsize=16)
def compiled(st: Static, length: int, n_tan: int, single: bool, mesh=None, strategy: str = "vmap") -> Compiled:
    """The :class:`Compiled` functions of ``st`` with ``length``-step chunks.  single (M = 1, no
    tangents): the chunk is the unbatched one, the member axis only squeezed and restored, so a
    run is bitwise the unbatched run at its speed.  n_tan > 0: the chunk also pushes n_tan
    tangent directions of (state floats, params) through (jvp).  mesh: with several devices the
    chunk runs under ``jax.shard_map``: each device steps its own members as its own computation,
    with no cross-device step, so that devices on one host run at once.  strategy: how each
    device steps its members (:func:`member_strategy`)."""
    chunk = make_chunk(st, length)
    # members rebuild their neighbour lists together (a batched lax.cond would run both branches)
    chunk_m = make_chunk(st, length, axis_name=MEMBERS)

    def init(params, consts, t0):
        return init_state(st, consts, params, t0)

    def rebuild(state, params, consts):
        kind = resolve(consts, params, st).kind
        return state._replace(nbr=neighbors.build(st.spec, state.pos, kind != scene_mod.INACTIVE))

    def init_tangent(params, d_par, consts, t0):
        # the initial positions depend on params (plates placed, pose at t = 0): their tangent
        return jax.vmap(lambda dp: jax.jvp(lambda q: init(q, consts, t0).pos, (params,), (dp,))[1])(d_par)

    if single:
        sq = lambda tree: jax.tree.map(lambda a: a[0], tree)  # noqa: E731
        ex = lambda tree: jax.tree.map(lambda a: a[None], tree)  # noqa: E731
        v_chunk = jax.jit(lambda s, p, c, n: ex(chunk(sq(s), sq(p), c, n[0])))
    else:
        f, specs = _over_members(chunk, chunk_m, n_tan, strategy)
        if mesh is not None and mesh.size > 1:
            f = jax.shard_map(f, mesh=mesh, in_specs=specs[0], out_specs=specs[1], check_vma=False)
        v_chunk = jax.jit(f)
    return Compiled(jax.jit(jax.vmap(init, in_axes=(0, None, None))), v_chunk,
                    jax.jit(jax.vmap(rebuild, in_axes=(0, 0, None))),
                    jax.jit(jax.vmap(init_tangent, in_axes=(0, 1, None, None), out_axes=1)),
                    jax.jit(jax.vmap(lambda params, consts: resolve(consts, params, st).kind, in_axes=(0, None))))
