"""mpsjax.compilation: the persistent compilation cache's set-up and the clock that reports
compile time apart from running time (tiny jitted functions; the session's own cache settings
are left as conftest.py made them)."""
import jax
import jax.numpy as jnp

from mpsjax import compilation


def test_enable_compilation_cache(tmp_path, monkeypatch):
    """The cache folder is created and given to JAX with the thresholds that let small entries in;
    without a path it is $MPSJAX_CACHE (then ~/.cache/mpsjax/jax)."""
    calls = []
    monkeypatch.setattr(jax.config, "update", lambda k, v: calls.append((k, v)))
    path = str(tmp_path / "a" / "cache")
    assert compilation.enable_compilation_cache(path) == path and (tmp_path / "a" / "cache").is_dir()
    assert calls == [("jax_compilation_cache_dir", path), ("jax_persistent_cache_min_compile_time_secs", 0.5),
                     ("jax_persistent_cache_min_entry_size_bytes", 0)]
    monkeypatch.setenv("MPSJAX_CACHE", str(tmp_path / "env"))
    assert compilation.enable_compilation_cache() == str(tmp_path / "env") and (tmp_path / "env").is_dir()


def test_compile_clock_counts_compiling_only():
    """Compiling a new function inside the clock adds to it; calling it again (compiled) adds
    nothing; after the clock closes, compiling elsewhere adds nothing."""
    with compilation.CompileClock() as clock:
        f = jax.jit(lambda x: jnp.sin(x) * 3.25 + 1.0)
        f(jnp.ones(5)).block_until_ready()
        first = clock.total
        f(jnp.ones(5)).block_until_ready()
        assert first > 0 and clock.total == first
    jax.jit(lambda x: jnp.cos(x) - 7.5)(jnp.ones(5)).block_until_ready()
    assert clock.total == first
