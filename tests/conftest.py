"""Test set-up: float64 available, JAX's persistent compilation cache on (compile once per shape
across test runs), and the reference data folder tests/data (see its README.md)."""
import os
import pathlib

import jax
import pytest

jax.config.update("jax_enable_x64", True)

ROOT = pathlib.Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"


def pytest_configure(config):
    from mpsjax.compilation import enable_compilation_cache

    enable_compilation_cache(os.environ.get("MPSJAX_CACHE") or str(ROOT / ".cache" / "jax"))
    config.addinivalue_line("markers", "slow: longer validations (3-D); run with -m slow")


@pytest.fixture(scope="session")
def shared_data():
    """The published reference data bundled with the repository (tests/data)."""
    return DATA
