"""Compile time, the part of a user's wait that is not simulation: JAX's persistent compilation
cache (:func:`enable_compilation_cache`) and the clock that reports compile time apart from
running time (:class:`CompileClock`)."""
from __future__ import annotations

import os

import jax

_COMPILE_EVENTS = ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/jaxpr_to_mlir_module_duration",
                   "/jax/core/compile/backend_compile_duration")


def enable_compilation_cache(path: str | None = None) -> str:
    """Turn on JAX's persistent compilation cache (default ~/.cache/mpsjax/jax, or $MPSJAX_CACHE)."""
    path = path or os.environ.get("MPSJAX_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "mpsjax", "jax")
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


class CompileClock:
    """Seconds JAX spends tracing, lowering and compiling (its ``jax.monitoring`` duration events;
    a persistent-cache hit counts its retrieval) while the context is open, so that a run's
    compile time is reported apart from its running time."""

    def __init__(self):
        self.total = 0.0

    def __call__(self, event: str, duration: float, **_):
        if event in _COMPILE_EVENTS:
            self.total += duration

    def __enter__(self):
        jax.monitoring.register_event_duration_secs_listener(self)
        return self

    def __exit__(self, *exc):
        jax.monitoring.unregister_event_duration_listener(self)
