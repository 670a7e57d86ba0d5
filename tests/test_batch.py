"""mpsjax.batch: the member axis (no simulation: how a device steps its members, the float part
tangents follow, the compiled functions cached per Static).  A batch of one equal to the rollout,
bit for bit: test_simulate.py; a sweep's members equal separate runs: test_sweep.py."""
import numpy as np

from mpsjax import batch, problem
from mpsjax.config import loads
from mpsjax.step import State
from scenes import SMALL_TANK


def test_member_strategy():
    """A CPU maps its members one after another (vmap gains nothing there); other backends vmap."""
    assert batch.member_strategy("cpu") == "map"
    assert batch.member_strategy("gpu") == "vmap" and batch.member_strategy("tpu") == "vmap"


def test_float_part_and_compiled_cache():
    """float_part is (pos, vel, p, t) of a State; compiled() is built once per (Static, length,
    tangents, single, mesh, strategy) and a new length builds anew."""
    s = State(np.zeros((3, 2)), np.ones((3, 2)), np.zeros(3), np.float64(0.5), np.int32(0), None)
    fp = batch.float_part(s)
    assert len(fp) == 4 and all(a is b for a, b in zip(fp, (s.pos, s.vel, s.p, s.t)))
    st = problem.build(loads(SMALL_TANK)).static
    a = batch.compiled(st, 20, 0, True)
    assert isinstance(a, batch.Compiled)
    assert batch.compiled(st, 20, 0, True) is a and batch.compiled(st, 40, 0, True) is not a
