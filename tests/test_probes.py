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


def test_footprint_fixed_in_metres():
    """probe.offset_m / probe.radius_m fix the footprint in metres at every l0 (the l0 multiples
    shrink it as l0 shrinks); set to the multiples' values at one l0 they give the same points and
    the same Static radius; a radius below l0 / 2 is refused, naming probe.radius_m."""
    import pytest

    from mpsjax import config, problem

    base = {"probes": [{"name": "R", "position": [0.4, 0.1]}]}
    for l0 in (0.04, 0.02):
        cfg = small_cfg(l0=l0, probe__offset_m=0.06, probe__radius_m=0.084, **base)
        assert probes.footprint(cfg) == (0.06, 0.084)
        np.testing.assert_allclose(probes.sampling_points(cfg, np.array([0.4, 0.4])), [[0.34, 0.1]], atol=1e-12)
        assert problem.build(cfg).static.probe.radius == 0.084
    same = small_cfg(probe__offset_m=1.5 * L0, probe__radius_m=2.1 * L0, probe__offset=4.0, probe__radius=5.0, **base)
    deflt = small_cfg(probe__offset=1.5, **base)
    np.testing.assert_array_equal(probes.sampling_points(same, np.array([0.4, 0.4])),
                                  probes.sampling_points(deflt, np.array([0.4, 0.4])))
    assert probes.footprint(deflt) == (1.5 * L0, 2.1 * L0)
    with pytest.raises(config.ConfigError, match=r"probe\.radius_m .*>= l0 / 2"):
        small_cfg(probe__radius_m=0.01, **base)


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


def test_fluid_volume_counts_cells():
    """l0^D sum of n0/n over interior fluid particles, one cell per free-surface particle, walls
    left out: 3 interior (n = n0, 1.25 n0, 0.8 n0 -> 1, 0.8, 1.25 cells), 2 surface (one of them
    isolated, n = 0: still one cell, not infinity), 1 wall."""
    n0, l0 = 10.0, 0.02
    n = jnp.array([10.0, 12.5, 8.0, 6.0, 0.0, 10.0])
    surface = jnp.array([False, False, False, True, True, False])
    fluid = jnp.array([True, True, True, True, True, False])
    for dim in (2, 3):
        v = float(probes.fluid_volume(n, surface, fluid, n0, l0, dim))
        assert np.isclose(v, (1 + 0.8 + 1.25 + 2) * l0**dim, rtol=1e-6), (dim, v)


def test_fluid_volume_of_a_strained_lattice():
    """A particle inside a square (cubic) lattice of spacing s l0, its number density summed with
    the kernel (kernels.weight_np, re = 2.1 l0): n0/n against the true cell volume s^D.  The
    lattice is the reference (n0/n = 1 at s = 1); strained 2 % either way the estimate moves the
    right way and within 1.6 % (2-D; 0.4 % in 3-D) of s^D: at s = 1.02, 1.0557 against 1.0404 in 2-D
    (the discrete kernel sum falls faster than 1/s^D), 1.0644 against 1.0612 in 3-D.  An estimate
    that used n/n0 moves the wrong way and fails."""
    from mpsjax.kernels import reference

    for dim, tol in ((2, 0.016), (3, 0.004)):
        ref = reference(dim, L0, 2.1, 4.0)
        g = np.arange(-4, 5)
        off = np.array(np.meshgrid(*[g] * dim)).reshape(dim, -1).T
        off = off[np.any(off != 0, axis=1)]
        for s in (0.98, 1.02):
            n = weight_np(np.linalg.norm(off * s * L0, axis=1), 2.1 * L0).sum()
            est = float(probes.fluid_volume(jnp.array([n]), jnp.array([False]), jnp.array([True]), ref.n0_nd, L0, dim))
            cell = (s * L0) ** dim
            assert (est - L0**dim) * (s - 1) > 0, (dim, s, est)
            assert abs(est / cell - 1) < tol, (dim, s, est / L0**dim, s**dim)
