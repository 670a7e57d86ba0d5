"""mpsjax.schedule: the step counts of a config (Schedule.of), against counts worked out by hand
(no simulation)."""
import pytest

from mpsjax.schedule import CHUNK_STEPS, Schedule
from runs import small_cfg


def test_counts_of_a_known_config():
    """dt = 1e-3, 0.12 s run, 0.03 s relaxed start, 0.01 s rows: 120 run steps, 30 of the relaxed
    start, 10 per interval, chunks of 100 (CHUNK_STEPS, a multiple of 10), a checkpoint every 100
    intervals, and the initial state at t0 = -30 dt."""
    cfg = small_cfg()
    assert cfg.solver.dt == 1e-3 and CHUNK_STEPS == 100
    s = Schedule.of(cfg)
    assert (s.dt, s.n_total, s.settle, s.interval, s.chunk, s.checkpoint_every) == (1e-3, 120, 30, 10, 100, 1000)
    assert s.t0 == -30 * 1e-3
    assert s.chunks(120) == 2 and s.chunks(100) == 1 and s.chunks(30) == 1 and s.chunks(0) == 0
    assert Schedule.of(small_cfg(run__settle_time=0.0)).t0 == 0.0


def test_chunks_round_up_to_whole_intervals():
    """run.chunk_steps is rounded up to a whole number of output intervals; the default chunk is
    the multiple of the interval at or above CHUNK_STEPS; an interval of dt is 1 step;
    run.checkpoint_every in seconds becomes steps."""
    assert Schedule.of(small_cfg(run__chunk_steps=35)).chunk == 40
    assert Schedule.of(small_cfg(run__chunk_steps=30)).chunk == 30
    assert Schedule.of(small_cfg(run__output_interval=0.03)).chunk == 120  # 30 x ceil(100 / 30)
    fine = Schedule.of(small_cfg(run__output_interval=1e-3))
    assert fine.interval == 1 and fine.chunk == CHUNK_STEPS
    assert Schedule.of(small_cfg(run__checkpoint_every=0.05)).checkpoint_every == 50


def test_row_times_and_snapshot_steps():
    """Rows at the midpoints of the output intervals (a last partial interval's own midpoint);
    snapshot times rounded to interval boundaries, snapshot_interval every so many intervals,
    within [0, n_total]."""
    s = Schedule.of(small_cfg())
    assert s.row_times(25) == pytest.approx([0.005, 0.015, 0.0225], rel=1e-12)
    assert len(s.row_times(120)) == 12 and s.row_times(120)[-1] == pytest.approx(0.115, rel=1e-12)
    cfg = small_cfg(run__snapshot_times=[0.0, 0.051, 0.5], run__snapshot_interval=0.04)
    assert Schedule.of(cfg).snapshot_steps(cfg) == [0, 40, 50, 80, 120]
