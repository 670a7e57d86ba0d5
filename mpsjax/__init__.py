"""mpsjax: a differentiable Moving Particle Semi-implicit (MPS) solver in JAX for sloshing tanks.

The public API for notebooks and scripts (each name is loaded on first use, so that
``import mpsjax`` neither starts JAX nor changes any JAX setting)::

    import jax
    jax.config.update("jax_enable_x64", True)   # for float64 configs (the CLI does this itself)
    import mpsjax

    cfg = mpsjax.load("study_case2", {"l0": 0.02})       # a bundled config, or a path
    res = mpsjax.run(cfg, "runs/case2")                  # summary dict + res["series"], res["state"]
    sw = mpsjax.run_sweep(cfg, "baffles.0.height", [0.1, 0.2])   # one vmapped call
    problem = mpsjax.build(cfg)                          # scene, Static, Params, Consts
    f = lambda h: mpsjax.rollout(problem, mpsjax.with_param(problem.params, "baffles.0.height", h)).probes.max()
    jax.grad(f)(0.15)

See docs/api.md.
"""
from __future__ import annotations

import importlib

__version__ = "0.2.0"

# public name -> module that defines it
_API = {
    "load": "config", "loads": "config", "Config": "config", "ConfigError": "config", "bundled": "config",
    "TRACED": "traced",
    "build": "problem", "Problem": "problem", "with_param": "problem", "get_param": "problem",
    "params_of": "problem", "enable_compilation_cache": "compilation",
    "run": "simulate", "run_batch": "simulate", "rollout": "simulate", "Rollout": "simulate", "BatchResult": "simulate",
    "SaveAt": "records",
    "run_sweep": "sweep",
    "Result": "result", "Schedule": "schedule", "Design": "design", "Objective": "objectives",
    "objectives": None, "design": None, "estimators": None, "gradients": None, "optimize": None, "theory": None, "analysis": None, "plot": None,
    "io": None, "devices": None, "sweep": None, "simulate": None, "problem": None, "config": None,
}

__all__ = sorted(_API) + ["__version__"]


def __getattr__(name: str):
    if name not in _API:
        raise AttributeError(f"module 'mpsjax' has no attribute {name!r}")
    mod = importlib.import_module(f".{_API[name] or name}", __name__)
    return mod if _API[name] is None else getattr(mod, name)


def __dir__():
    return __all__
