"""How a step ends: one result code, :class:`Result`, each with its message (compare diffrax's
``RESULTS``).  The step sets one int32 code per step in its :class:`mpsjax.step.Observables`
(:func:`first`: the first failing check, in the order below); codes of several steps combine in
the graph with :func:`update` (the earliest failure is kept, like diffrax's ``update_result``).
The driver (:mod:`mpsjax.simulate`) finds a chunk's first failing step with :func:`first_failed`
and reports it with :func:`message`.

A neighbour-list overflow is not a result: it says nothing about the physics, and the driver
re-allocates and redoes the chunk (:func:`mpsjax.neighbors.overflows`, the one test).

Each message says what was measured and what it may mean; it does not name a cause that the
check has not shown.
"""
from __future__ import annotations

import enum

import jax.numpy as jnp
import numpy as np


class Result(enum.IntEnum):
    """Outcomes of a step, in the order they are tested (0: every check passed)."""

    OK = 0
    NAN = 1
    ESCAPED = 2
    CG = 3
    CFL = 4
    SPEED = 5

    @property
    def hint(self) -> str:
        """What to try."""
        return _HINTS[self]


_HINTS = {
    Result.OK: "",
    Result.NAN: "a smaller solver.dt or a finer l0",
    Result.ESCAPED: "a smaller solver.dt or the collision model",
    Result.CG: "a larger solver.cg_max_iter, solver.compressibility > 0 (closed pockets) or a smaller dt",
    Result.CFL: "a smaller solver.dt, or solver.dt_control = 'cfl' (more solver.max_substeps where it is on)",
    Result.SPEED: "solver.speed_max = 0 (the bound from the scene) or a larger bound if the scene has faster jets; "
                  "if the speed keeps growing, a smaller dt, a finer l0 or another solver.gradient form",
}


def first(checks) -> jnp.ndarray:
    """() int32 code of the first failing check: checks is a sequence of (bool array, Result)
    in test order; OK when none fails."""
    code = jnp.int32(Result.OK)
    for failed, kind in reversed(tuple(checks)):
        code = jnp.where(failed, jnp.int32(kind), code)
    return code


def update(old, new):
    """The combined code of an earlier step's ``old`` and a later step's ``new``: the earlier
    failure wins (elementwise, jnp arrays)."""
    return jnp.where(old != Result.OK, old, new)


def combine(codes, axis: int = 0):
    """The first non-OK code along ``axis`` of an int array of codes (jnp), OK where none."""
    bad = codes != Result.OK
    return jnp.where(jnp.any(bad, axis=axis), jnp.take_along_axis(codes, jnp.argmax(bad, axis=axis, keepdims=True),
                                                                   axis=axis).squeeze(axis), jnp.int32(Result.OK))


def first_failed(codes, n: int) -> int | None:
    """Index of the first failed step among the first n host codes (L,), or None."""
    bad = np.asarray(codes)[:n] != Result.OK
    return int(np.argmax(bad)) if bad.any() else None


def step_obs(obs, i: int) -> dict:
    """One step's observables from stacked ones (a NamedTuple of (S, ...) host arrays), as
    {field: host value}."""
    return {f: np.asarray(getattr(obs, f))[i] for f in obs._fields if f != "demand"}


def describe(kind: Result, obs_i: dict, cg_max_iter: int, cfl_max: float, speed_max: float) -> str:
    """What was measured, with the step's numbers."""
    if kind is Result.NAN:
        return "NaN/Inf in positions or pressure"
    if kind is Result.ESCAPED:
        return (f"{obs_i['escaped']} fluid particle(s) beyond a wall face (first: particle {obs_i['bad_index']} "
                f"at {np.round(obs_i['bad_pos'], 4).tolist()} m)")
    if kind is Result.CG:
        return f"CG did not converge in {cg_max_iter} iterations (residual {obs_i['cg_residual']:.2e})"
    if kind is Result.CFL:
        return f"CFL {obs_i['cfl']:.3f} above solver.cfl_max = {cfl_max:g}"
    if kind is Result.SPEED:
        return (f"largest fluid speed {obs_i['max_speed']:.3g} m/s above the bound {speed_max:.3g} m/s "
                "(solver.speed_max; 0 = 3 sqrt(2 g H) + the walls' speed): faster than the bound allows for this "
                "scene; a jet, or the start of a run-away of the pressure solution")
    raise ValueError(f"{kind!r} is not a failure")


def message(kind: Result, step: int, t: float, obs_i: dict, static) -> str:
    """'unstable at step S (t = T s): what; try hint' for a failure at run step ``step``, time t s;
    static: the run's :class:`mpsjax.step.Static` (for the thresholds it names)."""
    what = describe(kind, obs_i, static.pressure.cg_max_iter, static.checks.cfl_max, static.checks.speed_max)
    return f"unstable at step {step} (t = {t:.4f} s): {what}; try {kind.hint}"
