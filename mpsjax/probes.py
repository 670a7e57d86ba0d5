"""Observables recorded every step: wall pressure probes, the fluid front, water-level gauges,
the fluid's volume, and the containment check.

A probe is a point on a wall face, fixed in the tank frame; every function here takes tank-frame
positions (``mpsjax.motion.to_tank_frame`` of the inertial ones), so probes and gauges move with
the tank.  It samples at a point moved
``probe.offset`` l0 (or ``probe.offset_m`` m) into the fluid along the wall's inward normal, and
reads the kernel-weighted (W with radius ``probe.radius`` l0, or ``probe.radius_m`` m),
normalised average of the pressures of the chosen particles (fluid, or fluid and wet wall
particles) around that point (:func:`footprint`).  With no such particle within the radius (a
probe above the water) it reads 0.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .kernels import weight
from .operators import norm


def footprint(cfg) -> tuple[float, float]:
    """(offset, radius), m: the probes' sampling distance from the wall and averaging radius:
    probe.offset_m / probe.radius_m where set (the same region at every l0), else probe.offset /
    probe.radius times l0 (a footprint that shrinks with l0)."""
    pc = cfg.probe
    offset = pc.offset * cfg.l0 if pc.offset_m is None else pc.offset_m
    radius = pc.radius * cfg.l0 if pc.radius_m is None else pc.radius_m
    return float(offset), float(radius)


def sampling_points(cfg, extent: np.ndarray) -> np.ndarray:
    """(P, D) sampling points, m, tank frame: each probe moved :func:`footprint`'s offset along its wall's inward
    normal.  extent: the scene's tank size (D,); a probe on a far face of the config's tank moves
    onto the scene's face (they differ where the config's size is not a whole number of l0)."""
    from .scene import config_extent

    true = config_extent(cfg)
    offset = footprint(cfg)[0]
    pts = []
    for pr in cfg.probes:
        q = np.array(pr.position, float)
        n = np.zeros(cfg.dim)
        # the wall the probe sits on: the face its coordinate touches (first match)
        for a in range(cfg.dim):
            if abs(q[a]) < 1e-9:
                n[a] = 1.0
                break
            if abs(q[a] - true[a]) < 1e-9 or abs(q[a] - extent[a]) < 1e-9:
                q[a] = extent[a]
                n[a] = -1.0
                break
        pts.append(q + offset * n)
    return np.array(pts).reshape(len(pts), cfg.dim)


def probe_pressures(rt, p, consts, st, fluid, wet_wall):
    """(P,) Pa: probe readings. rt: (N, D) m, tank-frame positions (:func:`mpsjax.motion.to_tank_frame`);
    p: (N,) Pa; fluid, wet_wall: (N,) bool."""
    if consts.probe_q.shape[0] == 0:
        return jnp.zeros(0, rt.dtype)
    sel = fluid if st.probe.particles == "fluid" else (fluid | wet_wall)
    d = norm(rt[None, :, :] - consts.probe_q[:, None, :], axis=-1)  # (P, N)
    w = weight(d, st.probe.radius) * sel[None, :]
    ws = jnp.sum(w, axis=1)
    return jnp.where(ws > 0, jnp.sum(w * p[None, :], axis=1) / jnp.where(ws > 0, ws, 1.0), 0.0)


def front_position(rt, fluid):
    """() m: the largest tank-frame x of any fluid particle (0 without fluid). rt: (N, D) m."""
    return jnp.max(jnp.where(fluid, rt[:, 0], 0.0))


def gauge_levels(rt, consts, st, fluid):
    """(G,) m: water level at each gauge x, measured in the tank frame (along the tank's vertical,
    from its bottom): top (centre + l0/2) of the highest fluid
    particle closer than l0 to the gauge's vertical line (a band that always holds a particle
    column), 0 where there is none."""
    if consts.gauge_x.shape[0] == 0:
        return jnp.zeros(0, rt.dtype)
    near = (jnp.abs(rt[None, :, 0] - consts.gauge_x[:, None]) < st.l0) & fluid[None, :]
    top = jnp.max(jnp.where(near, rt[None, :, -1], -jnp.inf), axis=1)
    return jnp.where(jnp.isfinite(top), top + 0.5 * st.l0, 0.0)


def fluid_volume(n_star, surface, fluid, n0, l0: float, dim: int):
    """() m^dim (m^2 per metre of width in 2-D): the fluid's volume, l0^dim * sum over fluid
    particles of v_i, v_i = n0 / n_i inside the fluid and 1 on the free surface.

    A particle of the initial lattice stands for the cell l0^dim; compressed (n_i > n0) it stands
    for less, expanded for more.  A free-surface particle's number density is low because its
    support is cut by the surface, not because it is expanded, so it counts as one cell.  n_star:
    (N,) the step's number density (at the predicted positions r*); surface, fluid: (N,) bool;
    n0: the reference number density."""
    v = jnp.where(surface, 1.0, n0 / jnp.maximum(n_star, 1e-6 * n0))
    return l0**dim * jnp.sum(jnp.where(fluid, v, 0.0))


def outside_tank(rt, st):
    """(N,) bool: tank-frame position rt (N, D), m, beyond a wall face of the tank (no lid: no top face)."""
    ext = jnp.asarray(st.extent, rt.dtype)
    below = jnp.any(rt < 0.0, axis=1)
    above = rt > ext
    if not st.closed:
        above = above.at[:, -1].set(False)
    return below | jnp.any(above, axis=1)
