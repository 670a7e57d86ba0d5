"""mpsjax.probes on hand-placed particles (no simulation): where a wall probe samples, the
kernel-weighted pressure it reads, the fluid front, the water-level gauges and the containment
check.  (A gauge in a whole run, against the still-water depth: test_hydrostatic.py.)"""
from types import SimpleNamespace

import jax.numpy as jnp
import numpy as np

from mpsjax import probes
from mpsjax.kernels import weight_np
from runs import small_cfg

L0 = 0.04


def test_sampling_points_move_into_the_fluid():
    """Each probe moves probe.offset l0 along its wall's inward normal; one on the config's far
    wall moves onto the scene's far face first (here the config's 0.41 m rounds to 0.40 m)."""
    cfg = small_cfg(tank__length=0.41, probe__offset=1.5,
                    probes=[{"name": "L", "position": [0.0, 0.05]}, {"name": "R", "position": [0.41, 0.1]},
                            {"name": "B", "position": [0.2, 0.0]}])
    q = probes.sampling_points(cfg, np.array([0.40, 0.40]))
    np.testing.assert_allclose(q, [[1.5 * L0, 0.05], [0.40 - 1.5 * L0, 0.1], [0.2, 1.5 * L0]], rtol=0, atol=1e-12)


def _st(radius, particles="fluid"):
    return SimpleNamespace(probe=SimpleNamespace(radius=radius, particles=particles), l0=L0, extent=(0.4, 0.4), closed=False)


def test_probe_reads_the_kernel_weighted_mean():
    """The reading is sum(w p) / sum(w) over the chosen particles within the radius (fluid; with
    'fluid_wall' the wet wall particles too), 0 with none there."""
    rt = np.array([[0.05, 0.1], [0.1, 0.1], [0.02, 0.12], [0.3, 0.3]])
    p = np.array([100.0, 300.0, 50.0, 1e6])
    fluid = np.array([True, True, False, True])
    wet = np.array([False, False, True, False])
    consts = SimpleNamespace(probe_q=jnp.asarray([[0.04, 0.1], [0.35, 0.05]]))
    r = 2.1 * L0
    d = np.linalg.norm(rt - [0.04, 0.1], axis=1)
    w = weight_np(d, r) * fluid
    got = np.asarray(probes.probe_pressures(jnp.asarray(rt), jnp.asarray(p), consts, _st(r), fluid, wet))
    np.testing.assert_allclose(got, [np.sum(w * p) / np.sum(w), 0.0], rtol=1e-12)
    assert w[3] == 0 and w[1] > 0  # the far particle is outside the radius
    w2 = weight_np(d, r) * (fluid | wet)
    got2 = np.asarray(probes.probe_pressures(jnp.asarray(rt), jnp.asarray(p), consts, _st(r, "fluid_wall"), fluid, wet))
    np.testing.assert_allclose(got2[0], np.sum(w2 * p) / np.sum(w2), rtol=1e-12)
    assert got2[0] != got[0]


def test_front_gauges_and_containment():
    """front_x: the largest fluid x; a gauge: the top (centre + l0/2) of the highest fluid
    particle within l0 of its line, 0 with none; outside_tank: beyond a face (the top only when
    the tank is closed)."""
    rt = jnp.asarray([[0.1, 0.1], [0.12, 0.3], [0.39, 0.05], [0.2, 0.45], [-0.01, 0.1]])
    fluid = jnp.asarray([True, True, False, True, True])
    assert float(probes.front_position(rt, fluid)) == 0.2
    consts = SimpleNamespace(gauge_x=jnp.asarray([0.11, 0.39, 0.3]))
    np.testing.assert_allclose(np.asarray(probes.gauge_levels(rt, consts, _st(0.0), fluid)), [0.3 + L0 / 2, 0.0, 0.0])
    assert list(np.asarray(probes.outside_tank(rt, _st(0.0)))) == [False, False, False, False, True]
    closed = SimpleNamespace(**{**vars(_st(0.0)), "closed": True})
    assert list(np.asarray(probes.outside_tank(rt, closed))) == [False, False, False, True, True]
