"""Scene generation: lattice, wall layers, baffles, padding, 2-D and 3-D from the same code."""
import numpy as np

from mpsjax import config, scene

BASE = "dim = 2\nl0 = 0.02\n[tank]\nlength = 0.92\nheight = 0.62\nfill_depth = 0.3\n"


def test_counts_and_layers_2d():
    """Fluid fills the cells below the fill depth; 3 wall + 2 dummy layers surround the tank."""
    c = config.loads(BASE)
    s = scene.build(c)
    k = s.kind
    assert (k == scene.FLUID).sum() == 46 * 15
    assert s.n_wall_layers == 3 and s.n_dummy_layers == 2
    wall, dummy = s.pos[k == scene.WALL], s.pos[k == scene.DUMMY]
    assert wall[:, 1].min() > -3 * 0.02 and dummy[:, 1].min() < -4 * 0.02
    assert len(k) % scene.PAD_MULTIPLE == 0
    f = s.pos[k == scene.FLUID]
    assert f.min() > 0 and f[:, 0].max() < 0.92 and f[:, 1].max() < 0.3


def test_baffle_heights_share_shapes():
    """Scenes that differ only in baffle height have identical array sizes; overlapped fluid is inactive."""
    shapes, active = set(), []
    for h in (0.1, 0.2, 0.31, 0.5):
        c = config.loads(BASE + f"[[baffles]]\nheight = {h}\nlength = 0.3\nthickness = 0.04\n")
        s = scene.build(c)
        shapes.add(s.pos.shape)
        active.append(int((s.kind == scene.FLUID).sum()))
        b = s.pos[s.body == 1]
        assert len(b) == 15 * 2 and np.allclose(b[:, 1].mean(), h)
        f = s.pos[s.kind == scene.FLUID]
        near = (f[:, 0] < 0.3 + 0.02) & (np.abs(f[:, 1] - h) < 0.02 + 0.02 - 1e-9)
        assert not near.any()
    assert len(shapes) == 1
    assert active[-1] == 46 * 15 and active[0] < active[-1]


def test_3d_scene():
    """The same code builds the 3-D tank: walls on all six faces (closed), fluid on the lattice."""
    c = config.loads(BASE.replace("dim = 2", "dim = 3").replace("l0 = 0.02", "l0 = 0.04") + "width = 0.2\n")
    s = scene.build(c)
    f = s.pos[s.kind == scene.FLUID]
    assert s.pos.shape[1] == 3 and len(f) == 23 * 5 * 7
    w = s.pos[s.kind == scene.WALL]
    assert w[:, 1].min() < 0 and w[:, 1].max() > 0.2 and w[:, 2].max() > 0.62


def test_blocks():
    """A dam-break column block replaces the default fill."""
    c = config.loads("dim = 2\nl0 = 0.0073\n[tank]\nlength = 0.584\nheight = 0.438\nfill_depth = 0.0\n"
                     "[[blocks]]\nlower = [0.0, 0.0]\nupper = [0.146, 0.292]\n")
    s = scene.build(c)
    assert (s.kind == scene.FLUID).sum() == 20 * 40
