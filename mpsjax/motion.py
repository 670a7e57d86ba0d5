"""Prescribed rigid motion of the solids (walls, dummies, baffles).

Only ``kind = "none"`` (a tank at rest) exists so far; rolling and swaying tanks (issue 3) add
kinds here.  Every function maps body-frame positions to inertial positions and velocities at a
time t, so probes and gauges (fixed in the tank) use the same transform.
"""
from __future__ import annotations

import jax.numpy as jnp


def solid_state(rest, t, params):
    """Positions (N, D), m, and velocities (N, D), m/s, at time t (s) of points with body-frame
    positions ``rest`` (N, D).  A tank at rest: positions unchanged, velocity zero."""
    del t, params
    return rest, jnp.zeros_like(rest)


def to_tank_frame(pos, t, params):
    """Inertial positions (N, D) -> tank-frame positions at time t (the inverse of solid_state)."""
    del t, params
    return pos
