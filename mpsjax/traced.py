"""Which config keys are traced (sweepable, differentiable) and where each lives in
:class:`mpsjax.step.Params`: the one table that decides it, :data:`TRACED`.

Pure Python (no JAX import), so that the command line checks ``--param``, ``--values`` and
``--bounds`` before JAX starts.  Everything else in a config is static: it changes array shapes or
compiled control flow (``dim``, ``l0``, every size, ``solver.dt``, the solver's discrete choices,
precision), and a change recompiles.
"""
from __future__ import annotations

import math

import numpy as np

from .config import Config, ConfigError

# config key -> (path of its leaf in Params, factor from the config's unit to the leaf's)
TRACED = {
    "fluid.density": (("density",), 1.0),
    "fluid.viscosity": (("viscosity",), 1.0),
    "fluid.gravity": (("gravity",), 1.0),
    "solver.gamma": (("gamma",), 1.0),
    "solver.compressibility": (("compressibility",), 1.0),
    "motion.roll_amplitude": (("motion", "roll"), math.pi / 180),
    "motion.sway_amplitude": (("motion", "sway"), 1.0),
    "motion.frequency": (("motion", "omega"), 1.0),
    "motion.roll_phase": (("motion", "roll_phase"), math.pi / 180),
    "motion.sway_phase": (("motion", "sway_phase"), math.pi / 180),
    "motion.ramp_time": (("motion", "ramp_time"), 1.0),
    "motion.duration": (("motion", "duration"), 1.0),
    "baffles.N.x_start": (("baffles", "x_start"), 1.0),
    "baffles.N.length": (("baffles", "length"), 1.0),
    "baffles.N.height": (("baffles", "height"), 1.0),
    "run.seed": (("seed",), 1.0),  # a realisation, not a derivative: its tangent is zero
}

_NEEDS = {"motion.roll_amplitude": ("roll", "roll_sway"), "motion.roll_phase": ("roll", "roll_sway"),
          "motion.sway_amplitude": ("sway", "roll_sway"), "motion.sway_phase": ("sway", "roll_sway")}


def leaf(key: str) -> tuple[tuple, int | None, float]:
    """(leaf path in Params, baffle index or None, unit factor) of a traced key such as
    ``baffles.0.height``; ConfigError naming the key when it is not traced."""
    parts = key.split(".")
    index = None
    if len(parts) == 3 and parts[0] == "baffles" and parts[1].isdigit():
        index, pattern = int(parts[1]), f"baffles.N.{parts[2]}"
    else:
        pattern = key
    if pattern not in TRACED:
        raise ConfigError("--param", key, "must be a traced parameter (this key changes array shapes or compiled "
                                          "control flow): " + ", ".join(TRACED))
    path, factor = TRACED[pattern]
    return path, index, factor


def traced_key(cfg: Config, key: str) -> tuple[tuple, int | None, float]:
    """:func:`leaf` of ``key``, also checked against the config: ConfigError naming the key when it
    has no effect there (a motion amplitude of a motion kind that lacks it, a missing baffle)."""
    parts = key.split(".")
    if len(parts) == 3 and parts[0] == "baffles":
        if not parts[1].isdigit() or int(parts[1]) >= len(cfg.baffles):
            raise ConfigError(key, parts[1], f"baffle index must be in [0, {len(cfg.baffles) - 1}] "
                                             f"(the config has {len(cfg.baffles)} [[baffles]])")
    out = leaf(key)
    m = cfg.motion.kind
    if key.startswith("motion.") and (m == "none" or m not in _NEEDS.get(key, (m,))):
        raise ConfigError("motion.kind", m, f"must be one of {_NEEDS.get(key, ('roll', 'sway', 'roll_sway'))} "
                                            f"for {key} to have an effect")
    return out


def parse_values(spec: str, key: str = "--values") -> list[float]:
    """'a:b:n' -> n values evenly from a to b (inclusive); 'v1,v2,...' -> those values."""
    try:
        if ":" in spec:
            a, b, n = spec.split(":")
            n = int(n)
            if n < 1:
                raise ValueError
            return [float(v) for v in np.linspace(float(a), float(b), n)]
        vals = [float(v) for v in spec.split(",") if v.strip()]
        if not vals or not all(math.isfinite(v) for v in vals):
            raise ValueError
        return vals
    except ValueError:
        raise ConfigError(key, spec, "must be 'start:stop:count' (count >= 1) or a comma-separated list of numbers") from None


def member_configs(cfg: Config, key: str, values) -> list[Config]:
    """The config of each member (validated: a value out of range is a ConfigError naming it)."""
    traced_key(cfg, key)
    return [cfg.with_overrides({key: float(v)}) for v in values]
