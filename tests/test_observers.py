"""mpsjax.observers: what a run does between chunks besides stepping: the progress bar off a
terminal, where particle snapshots make chunks end.  (Snapshots written and replaced:
test_outputs.py; checkpoints and resume: test_checkpoint.py.)"""
import numpy as np

from mpsjax import observers, simulate
from runs import small_cfg


def test_progress_off_a_terminal_is_a_few_lines(capsys):
    """Off a terminal (pytest captures stderr) the progress bar writes a few lines, not one per
    chunk (here 12 chunks)."""
    s = simulate.run(small_cfg(run__chunk_steps=10), progress=True)
    err = capsys.readouterr().err
    assert s["status"] == "ok" and s["step_time_s"]["chunks"] >= 10
    assert 1 <= err.count("\n") + err.count("\r") <= 4, err
    assert "0.120/0.120 s" in err  # it ends at the run's end time


def test_progress_never_passes_its_end_nor_fills_on_a_failure(capsys):
    """The bar's count is set, not summed: time steps whose sum rounds past the end stop at the
    end without tqdm's 'clamping frac' warning; where every member has failed the bar stays where
    the furthest one got (the bar once read 0.300/0.300 s for a run that stopped at its third step)."""
    import types, warnings

    p = observers.Progress(0.15, enabled=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for k in range(1, 5):
            p.update(k * 0.0375000001)
    assert p.bar.n == 0.15
    p.close()
    p = observers.Progress(0.3, enabled=True)
    run = types.SimpleNamespace(stats={"chunk_times": [0.5]}, M=2, alive=np.array([False, False]),
                                steps_done=np.array([0, 40]), sched=types.SimpleNamespace(dt=1.25e-3, n_total=240),
                                slowest=lambda: 240)
    p.after_chunk(run, None)
    assert p.bar.n == 0.05
    p.close()
    capsys.readouterr()


def test_progress_disabled_writes_nothing(capsys):
    """A disabled Progress ignores updates and closes silently."""
    p = observers.Progress(1.0, enabled=False)
    p.update(0.5, "x")
    p.close()
    assert p.stops(np.zeros(2)) is None and capsys.readouterr().err == ""


def test_snapshots_end_chunks_at_their_steps():
    """Snapshots.stops: each member's next chunk ends at its next snapshot step after the steps it
    has done (none left: no stop)."""
    snaps = observers.Snapshots([0, 50, 100])
    stops = snaps.stops(np.array([0, 49, 50, 100, 120]))
    assert list(stops[:4]) == [50, 50, 100, np.iinfo(np.int64).max] and stops[4] == np.iinfo(np.int64).max
