"""Typed design inputs: which traced config keys a design question varies (:class:`Design`),
parsed and checked once, at the edge (the CLI or a script), then passed to the gradients,
estimators and the optimiser, which parse nothing again.  Making and checking a Design does not
import JAX (the CLI checks its arguments before JAX starts)."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .config import Config
from .traced import traced_key


class Design(NamedTuple):
    """The traced keys a design varies, in order (e.g. ``("baffles.0.height",)``): values are
    rows (M, K) in the config's units (degrees for angles)."""

    keys: tuple

    @classmethod
    def of(cls, cfg: Config, keys) -> "Design":
        """The design of ``keys`` (a key or a sequence), each checked against cfg (ConfigError
        naming a key that is not traced or has no effect there)."""
        keys = (keys,) if isinstance(keys, str) else tuple(keys)
        for k in keys:
            traced_key(cfg, k)
        return cls(keys)

    def values_of(self, params) -> np.ndarray:
        """(K,) the design's values in ``params`` (:class:`mpsjax.step.Params`)."""
        from . import problem as problem_mod

        return np.array([float(problem_mod.get_param(params, k)) for k in self.keys])

    def params(self, base, values=None):
        """(Params of M members (M, ...) with the keys set to values (M, K), values (M, K));
        values default to base's own."""
        import jax
        import jax.numpy as jnp

        from . import problem as problem_mod

        values = self.values_of(base)[None] if values is None else np.atleast_2d(np.asarray(values, float))
        members = []
        for row in values:
            p = base
            for k, v in zip(self.keys, row):
                p = problem_mod.with_param(p, k, v)
            members.append(p)
        return jax.tree.map(lambda *xs: jnp.stack(xs), *members), values

    def directions(self, base, M: int):
        """Tangent Params (K, M, ...): direction k is d(params)/d(value of keys[k]) (unit factors
        included)."""
        import jax
        import jax.numpy as jnp

        from . import problem as problem_mod

        dirs = []
        for k in self.keys:
            v0 = jnp.asarray(float(problem_mod.get_param(base, k)))
            dirs.append(jax.jvp(lambda v: problem_mod.with_param(base, k, v), (v0,), (jnp.ones_like(v0),))[1])
        d = jax.tree.map(lambda *xs: jnp.stack(xs), *dirs)  # (K, ...)
        return jax.tree.map(lambda x: jnp.broadcast_to(x[:, None], (x.shape[0], M) + x.shape[1:]), d)
