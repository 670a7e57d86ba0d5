"""mpsjax.traced: the table of traced (sweepable, differentiable) config keys and the checks of a
key against a config, before JAX starts (no simulation).  Every key of TRACED reaches a real leaf
of mpsjax.step.Params (problem.with_param / get_param round trip)."""
import math

import numpy as np
import pytest

from mpsjax import problem, traced
from mpsjax.config import ConfigError
from scenes import design_config


def test_leaf_of_a_key():
    """A traced key's leaf path, baffle index and unit factor (degrees to radians for angles); a
    key that changes shapes or compiled control flow is a ConfigError naming it."""
    assert traced.leaf("baffles.1.height") == (("baffles", "height"), 1, 1.0)
    assert traced.leaf("motion.roll_amplitude") == (("motion", "roll"), None, math.pi / 180)
    assert traced.leaf("fluid.density") == (("density",), None, 1.0)
    for key in ("l0", "solver.dt", "baffles.0.thickness", "baffles.x.height"):
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            traced.leaf(key)


def test_traced_key_against_a_config():
    """A baffle the config does not have (ConfigError naming the key) and a motion amplitude or
    phase of a motion kind that lacks it (naming motion.kind) are refused; a roll config's roll
    keys and the frequency are accepted."""
    cfg = design_config()  # one baffle, a roll
    assert cfg.motion.kind == "roll" and len(cfg.baffles) == 1
    for key in ("baffles.0.height", "motion.roll_amplitude", "motion.roll_phase", "motion.frequency", "run.seed"):
        traced.traced_key(cfg, key)
    with pytest.raises(ConfigError) as e:
        traced.traced_key(cfg, "baffles.1.height")
    assert e.value.key == "baffles.1.height"
    for key in ("motion.sway_amplitude", "motion.sway_phase"):
        with pytest.raises(ConfigError, match=key) as e:
            traced.traced_key(cfg, key)
        assert e.value.key == "motion.kind"
    with pytest.raises(ConfigError, match="motion.frequency") as e:
        traced.traced_key(design_config(motion__kind="none"), "motion.frequency")


def test_parse_values_and_member_configs():
    """'a:b:n' is n values from a to b inclusive, 'v1,v2' those values; anything else (no count, a
    count below 1, NaN, nothing) a ConfigError naming --values.  member_configs sets the key in
    each member's config and refuses a value out of its range."""
    assert traced.parse_values("0:1:3") == [0.0, 0.5, 1.0]
    assert traced.parse_values("0.2, 0.1,") == [0.2, 0.1]
    for bad in ("0:1", "0:1:0", "nan", "", "a,b"):
        with pytest.raises(ConfigError, match="--values"):
            traced.parse_values(bad)
    cfg = design_config()
    cs = traced.member_configs(cfg, "baffles.0.height", [0.1, 0.2])
    assert [c.baffles[0].height for c in cs] == [0.1, 0.2] and cs[0].l0 == cfg.l0
    with pytest.raises(ConfigError, match="baffles.0.height"):
        traced.member_configs(cfg, "baffles.0.height", [-1.0])


def test_every_traced_key_reaches_its_params_leaf():
    """For every key of TRACED (baffles.N as baffles.0): with_param sets that one leaf (times its
    unit factor), get_param reads the value back, and no other leaf changes."""
    import jax

    base = problem.params_of(design_config())
    flat0 = [np.asarray(a) for a in jax.tree.leaves(base)]
    for pattern, (path, factor) in traced.TRACED.items():
        key = pattern.replace(".N.", ".0.")
        p = problem.with_param(base, key, 0.375)
        assert float(problem.get_param(p, key)) == pytest.approx(0.375, rel=1e-12), key
        leaf = p
        for name in path:
            leaf = getattr(leaf, name)
        leaf = np.asarray(leaf)
        assert float(leaf[..., 0] if pattern.startswith("baffles") else leaf) == pytest.approx(0.375 * factor, rel=1e-12), key
        changed = [i for i, (a, b) in enumerate(zip(flat0, jax.tree.leaves(p))) if not np.array_equal(a, np.asarray(b))]
        assert len(changed) == 1, (key, changed)

