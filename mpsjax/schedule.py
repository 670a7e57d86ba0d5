"""The run's schedule: every step count that follows from a config, computed once
(:meth:`Schedule.of`) and read by the driver, the records, the objectives and the rollout."""
from __future__ import annotations

import math
from typing import NamedTuple

from .config import Config

CHUNK_STEPS = 100  # the default compiled chunk, steps (rounded up to whole output intervals)


class Schedule(NamedTuple):
    """Step counts of a config's run, at dt = solver.dt (s):

    n_total: steps from t = 0 to run.end_time; settle: steps of the relaxed start
    (run.settle_time), run before t = 0; interval: steps per output interval (run.output_interval,
    at least 1); chunk: steps per compiled chunk (run.chunk_steps or about CHUNK_STEPS, a
    multiple of interval); checkpoint_every: steps between checkpoints (run.checkpoint_every, or
    100 output intervals)."""

    dt: float
    n_total: int
    settle: int
    interval: int
    chunk: int
    checkpoint_every: int

    @classmethod
    def of(cls, cfg: Config) -> "Schedule":
        dt = cfg.solver.dt
        m = max(1, int(round(cfg.run.output_interval / dt)))
        chunk = cfg.run.chunk_steps or m * math.ceil(CHUNK_STEPS / m)
        every = max(1, int(round(cfg.run.checkpoint_every / dt))) if cfg.run.checkpoint_every > 0 else 100 * m
        return cls(dt, int(round(cfg.run.end_time / dt)), int(round(cfg.run.settle_time / dt)), m,
                   m * math.ceil(chunk / m), every)

    @property
    def t0(self) -> float:
        """The time of the initial state, s: minus the relaxed start's whole steps (0 without one)."""
        return -self.settle * self.dt

    def chunks(self, steps: int) -> int:
        """Chunks that cover ``steps`` steps."""
        return math.ceil(steps / self.chunk)

    def row_times(self, steps: int) -> list[float]:
        """Midpoints, s, of the output intervals covering run steps 1..steps (a last partial
        interval included), as series.csv's ``time``."""
        m = self.interval
        return [(k * m + min((k + 1) * m, steps)) / 2 * self.dt for k in range(math.ceil(steps / m))]

    def snapshot_steps(self, cfg: Config) -> list[int]:
        """Sorted step numbers (multiples of the output interval, in [0, n_total]) at which particle
        snapshots are written: run.snapshot_times rounded to the nearest output-interval
        boundary, and every run.snapshot_interval."""
        m, dt = self.interval, self.dt
        ks = {int(round(t / (m * dt))) * m for t in cfg.run.snapshot_times}
        if cfg.run.snapshot_interval > 0:
            every = max(m, int(round(cfg.run.snapshot_interval / (m * dt))) * m)
            ks |= set(range(0, self.n_total + 1, every))
        return sorted(k for k in ks if 0 <= k <= self.n_total)
