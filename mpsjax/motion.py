"""Prescribed rigid motion of the tank and everything fixed to it (walls, dummies, baffles,
probes, gauges) — docs/method.md, "Moving tanks".

The pose at time t (s) maps a tank-frame (body) point s, m, to the inertial point

    r = c + R(theta(t)) (s - c) + X(t) e_x,

with R the rotation in the (x, vertical) plane (the roll axis is parallel to the tank width in
3-D) and c the roll centre.  Positive theta is counter-clockwise in the (x, vertical) plane: it
lifts the wall at x = L.  The histories are

    theta(t) = e(t) theta0 sin(omega t + phi_roll),    X(t) = e(t) X0 sin(omega t + phi_sway),

with the envelope e(t) = ramp(t) ramp(duration - t) (the second factor only when a duration is
set): ramp(s) = (1 - cos(pi s / T)) / 2 for 0 < s < T (T = ramp_time), 1 beyond, 0 before.  With
T = 0 the motion starts (and stops) abruptly: theta0 sin(omega t) starts with angular velocity
theta0 omega, an impulsive start that the fluid answers with a pressure spike.

Time is clipped at 0: before t = 0 (the relaxed start of a run, which runs at negative time)
the tank holds its t = 0 pose.  Velocities are the exact time derivative of the pose (``jax.jvp``),
so they are consistent with the positions for any envelope.

Every amplitude, the frequency, phases, ramp and centre are traced leaves of
:class:`mpsjax.step.Params` (a :class:`MotionParams`), so they can be swept with ``vmap`` or
differentiated.  Which motion is present at all is static (``Static.moving``).

The pose functions take NumPy or JAX arrays and compute with the library of their arguments, so
that the plots draw the tank with the solver's own pose without importing JAX
(:func:`params_of` gives NumPy parameters of a config).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .config import Config, motion_center


def _xp(*arrays):
    """The array library of the arguments: jax.numpy if any is a JAX array or tracer, else NumPy."""
    for a in arrays:
        for leaf in (a if isinstance(a, tuple) else (a,)):
            if type(leaf).__module__.startswith(("jax", "jaxlib")):
                import jax.numpy as jnp

                return jnp
    return np


class MotionParams(NamedTuple):
    """Traced motion parameters (arrays). roll: rad; sway: m; omega: rad/s; phases: rad; ramp_time,
    duration: s (duration <= 0: forever); center: (D,) roll centre, tank frame, m."""

    roll: object
    sway: object
    omega: object
    roll_phase: object
    sway_phase: object
    ramp_time: object
    duration: object
    center: object


def params_of(cfg: Config, dtype=np.float64, xp=np) -> MotionParams:
    """The motion parameters of a config (angles in rad; the amplitudes in effect for its kind,
    :attr:`mpsjax.config.Motion.roll`), as arrays of ``xp`` (NumPy or jax.numpy) in ``dtype``."""
    m = cfg.motion
    vals = (m.roll, m.sway, m.frequency, math.radians(m.roll_phase), math.radians(m.sway_phase), m.ramp_time, m.duration)
    return MotionParams(*(xp.asarray(v, dtype) for v in vals), xp.asarray(motion_center(cfg), dtype))


def _ramp(s, T, xp):
    """Smooth 0 -> 1 ramp over s in [0, T] (cosine); a step at 0 when T = 0."""
    T_safe = xp.where(T > 0, T, 1.0)
    smooth = 0.5 * (1.0 - xp.cos(xp.pi * xp.clip(s / T_safe, 0.0, 1.0)))
    return xp.where(s <= 0, 0.0, xp.where(T > 0, smooth, 1.0))


def envelope(t, mp: MotionParams):
    """() envelope e(t) in [0, 1] (time already clipped at 0 by the caller)."""
    xp = _xp(t, tuple(mp))
    e = _ramp(t, mp.ramp_time, xp)
    stop = _ramp(mp.duration - t, mp.ramp_time, xp)
    # the start ramp makes e(0) = 0 only when T > 0; at t = 0 sin(phase) decides the pose
    e = xp.where(mp.ramp_time > 0, e, 1.0)
    return xp.where(mp.duration > 0, e * stop, e)


def angles(t, mp: MotionParams):
    """(theta rad, X m) at time t (s), with t clipped at 0."""
    xp = _xp(t, tuple(mp))
    tau = xp.maximum(t, 0.0)
    e = envelope(tau, mp)
    return (e * mp.roll * xp.sin(mp.omega * tau + mp.roll_phase),
            e * mp.sway * xp.sin(mp.omega * tau + mp.sway_phase))


def _rotate(v, theta, xp):
    """Rotate vectors v (N, D) by theta in the (x, vertical) plane."""
    c, s = xp.cos(theta), xp.sin(theta)
    x, z = v[:, 0], v[:, -1]
    cols = [v[:, k] for k in range(v.shape[1])]
    cols[0], cols[-1] = c * x - s * z, s * x + c * z
    return xp.stack(cols, axis=1)


def _shift_x(v, X, xp):
    """v (N, D) moved by X along x."""
    return xp.stack([v[:, 0] + X] + [v[:, k] for k in range(1, v.shape[1])], axis=1)


def pose(body, t, mp: MotionParams):
    """Inertial positions (N, D), m, of tank-frame points ``body`` (N, D) at time t (s)."""
    xp = _xp(body, t, tuple(mp))
    theta, X = angles(t, mp)
    c = mp.center.astype(body.dtype)
    r = c + _rotate(body - c, theta.astype(body.dtype), xp)
    return _shift_x(r, X.astype(body.dtype), xp)


def solid_state(rest, t, mp: MotionParams | None):
    """Positions (N, D), m, and velocities (N, D), m/s, at time t (s) of points with tank-frame
    positions ``rest`` (N, D).  ``mp = None``: a tank at rest."""
    import jax
    import jax.numpy as jnp

    if mp is None:
        return rest, jnp.zeros_like(rest)
    t = jnp.asarray(t, rest.dtype)
    return jax.jvp(lambda tt: pose(rest, tt, mp), (t,), (jnp.ones_like(t),))


def to_tank_frame(pos, t, mp: MotionParams | None):
    """Inertial positions (N, D), m -> tank-frame positions at time t (the inverse of pose)."""
    if mp is None:
        return pos
    xp = _xp(pos, t, tuple(mp))
    theta, X = angles(t, mp)
    c = mp.center.astype(pos.dtype)
    return c + _rotate(_shift_x(pos, -X.astype(pos.dtype), xp) - c, -theta.astype(pos.dtype), xp)


def reach(body_extreme, center, roll_max, sway_max):
    """Host helper: (lo, hi) (D,) bounds, m, that points within ``body_extreme`` (lo, hi) of the
    tank frame stay inside for any roll up to roll_max (rad) and sway up to sway_max (m)."""
    lo, hi = (np.asarray(a, float) for a in body_extreme)
    c = np.asarray(center, float)
    lo2, hi2 = lo.copy(), hi.copy()
    if roll_max > 0:
        corners = np.array([[x, z] for x in (lo[0], hi[0]) for z in (lo[-1], hi[-1])]) - c[[0, -1]]
        radius = float(np.max(np.linalg.norm(corners, axis=1)))
        lo2[[0, -1]] = np.minimum(lo[[0, -1]], c[[0, -1]] - radius)
        hi2[[0, -1]] = np.maximum(hi[[0, -1]], c[[0, -1]] + radius)
    lo2[0] -= sway_max
    hi2[0] += sway_max
    return lo2, hi2
