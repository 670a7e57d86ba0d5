"""mpsjax.memory: the working-set estimate and the check before compiling (no simulation; the
CLI's refusal of a run too large for run.memory_limit: test_checkpoint.py)."""
import pytest

from mpsjax import memory, neighbors
from mpsjax.config import ConfigError
from runs import small_cfg

SPEC = neighbors.NeighborSpec(dim=2, cutoff=0.1, lo=(0.0, 0.0), n_cells=(10, 12), cell_size=0.1, cell_capacity=8,
                              capacity=30)


def test_estimate_grows_with_the_problem():
    """More particles, a larger neighbour capacity, 3-D and float64 each need more; the cell grid
    of a spec adds 2 int32 tables of n_cells x cell_capacity."""
    est = memory.memory_estimate
    base = est(1000, 30, 2, 4)
    assert 0 < base < est(2000, 30, 2, 4) and base < est(1000, 60, 2, 4)
    assert base < est(1000, 30, 3, 4) < est(1000, 30, 3, 8)
    assert est(2000, 30, 2, 4) > 1.9 * base  # linear in n
    assert est(1000, 30, 2, 4, SPEC) - base == 2 * 4 * 10 * 12 * 8


def test_available_memory_from_the_limit():
    """run.memory_limit (GB) wins over what the device or host reports."""
    assert memory.available_memory(2.0) == (2_000_000_000, "run.memory_limit")
    b, source = memory.available_memory()
    assert source != "run.memory_limit" and (b is None or b > 0)


def test_check_refuses_what_does_not_fit(monkeypatch):
    """A state over run.memory_limit is a ConfigError naming run.memory_limit; without a limit,
    over what is free, one naming l0; `states` members per device multiply the need."""
    n, d = 1000, 2
    need = memory.memory_estimate(n, SPEC.capacity, d, 8, SPEC)
    with pytest.raises(ConfigError) as e:
        memory.check_memory(small_cfg(run__memory_limit=need / 2e9), SPEC, n, d, 8)
    assert e.value.key == "run.memory_limit"
    monkeypatch.setattr(memory, "available_memory", lambda limit_gb=0.0: (int(1.5 * need), "test"))
    cfg = small_cfg()
    assert memory.check_memory(cfg, SPEC, n, d, 8) == (need, int(1.5 * need))
    with pytest.raises(ConfigError) as e:
        memory.check_memory(cfg, SPEC, n, d, 8, states=2)
    assert e.value.key == "l0" and "2 state(s) per device" in str(e.value)
