"""mpsjax.step: the step is a chain of named stage functions; its particle classes."""
import re

import jax
import jax.numpy as jnp
import numpy as np

from mpsjax import config, problem, step
from mpsjax.scene import DUMMY, FLUID, INACTIVE, WALL

STAGES = ("explicit", "solids", "neighbours", "surface", "source", "pressure_equation", "pressure_solve",
          "correction", "regulariser", "observables")


def test_masks_of_classes():
    m = step.masks_of(jnp.array([FLUID, WALL, DUMMY, INACTIVE]))
    np.testing.assert_array_equal(np.asarray(m.fluid), [1, 0, 0, 0])
    np.testing.assert_array_equal(np.asarray(m.solid), [0, 1, 1, 0])
    np.testing.assert_array_equal(np.asarray(m.active), [1, 1, 1, 0])


def test_step_is_the_named_stages():
    """make_step chains the stage functions under jax.named_call, so a profile and the compiled
    program's locations name each stage (lowered only, no compilation)."""
    cfg = config.loads("[tank]\nlength = 0.2\nheight = 0.2\nfill_depth = 0.1\n", {"l0": 0.02})
    prob = problem.build(cfg)
    state = problem.init_state(prob.static, prob.consts, prob.params)
    text = jax.jit(step.make_step(prob.static)).lower(state, prob.params, prob.consts).as_text(debug_info=True)
    scopes = set(re.findall(r'loc\("(?:[^"/]*/)*?([A-Za-z_]+)/', text))
    assert set(STAGES) <= scopes, sorted(set(STAGES) - scopes)
