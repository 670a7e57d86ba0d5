"""mpsjax.design: which traced keys a design varies (Design.of, checked once at the edge, without
JAX), the members' Params it sets (Design.params) and its tangent directions (no simulation)."""
import subprocess
import sys

import numpy as np
import pytest

from mpsjax import problem
from mpsjax.config import ConfigError
from mpsjax.design import Design
from scenes import design_config


def test_of_checks_the_keys():
    """A key or a list of keys, in order; a key that is not traced (here l0) is a ConfigError
    naming it, so is one without effect in this config (a sway amplitude under a roll, a baffle
    the config does not have)."""
    cfg = design_config()
    assert Design.of(cfg, "baffles.0.height") == Design(("baffles.0.height",))
    assert Design.of(cfg, ["baffles.0.height", "motion.frequency"]).keys == ("baffles.0.height", "motion.frequency")
    with pytest.raises(ConfigError, match="l0"):
        Design.of(cfg, ["baffles.0.height", "l0"])
    with pytest.raises(ConfigError, match="motion.sway_amplitude"):
        Design.of(cfg, "motion.sway_amplitude")
    with pytest.raises(ConfigError) as e:
        Design.of(cfg, "baffles.3.height")
    assert e.value.key == "baffles.3.height"


def test_of_does_not_import_jax():
    """Making and checking a Design imports no JAX (the CLI checks its arguments before JAX starts)."""
    code = ("import sys\nfrom mpsjax import config\nfrom mpsjax.design import Design\n"
            "Design.of(config.load('study_case2'), ['baffles.0.height', 'motion.roll_amplitude'])\n"
            "assert 'jax' not in sys.modules, 'jax imported'\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]


def test_params_set_the_values_and_directions_are_unit():
    """Design.params: one member per row of values (config units: degrees for an angle), the
    other leaves as in base; without values, base's own.  Design.directions: the tangent of key k
    is d(params)/d(value k), the unit factor included (pi/180 for degrees)."""
    cfg = design_config()
    base = problem.params_of(cfg)
    d = Design.of(cfg, ["baffles.0.height", "motion.roll_amplitude"])
    assert np.allclose(d.values_of(base), [cfg.baffles[0].height, cfg.motion.roll_amplitude], rtol=1e-12)
    vals = [[0.1, 1.0], [0.2, 3.0]]
    pb, v = d.params(base, vals)
    np.testing.assert_array_equal(v, vals)
    np.testing.assert_allclose(np.asarray(problem.get_param(pb, "baffles.0.height")), [0.1, 0.2], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(pb.motion.roll), np.radians([1.0, 3.0]), rtol=1e-12)
    np.testing.assert_array_equal(np.asarray(pb.density), [base.density] * 2)
    _, v1 = d.params(base)
    assert v1.shape == (1, 2) and np.allclose(v1[0], d.values_of(base), rtol=1e-12)
    dirs = d.directions(base, M=3)
    h = np.asarray(dirs.baffles.height)
    assert h.shape[:2] == (2, 3) and np.all(h[0, :, 0] == 1.0) and np.all(h[1] == 0.0)
    np.testing.assert_allclose(np.asarray(dirs.motion.roll), [[0.0] * 3, [np.pi / 180] * 3], rtol=1e-12)
    assert np.all(np.asarray(dirs.density) == 0.0)
