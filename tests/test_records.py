"""mpsjax.records on synthetic per-step observables (no simulation): series.csv's columns, a
chunk's rows as output-interval means at the intervals' midpoints (the interval's largest speed),
a failed chunk keeping only whole intervals of its good steps, the kept per-step arrays, peaks
after run.peak_after, and the statistics' JSON round trip (checkpoints)."""
from types import SimpleNamespace

import numpy as np

from mpsjax import records
from mpsjax.schedule import Schedule
from runs import small_cfg


def _cfg():
    """The small tank with probes P1, P2 and a gauge G (dt = 1e-3, 10-step output intervals)."""
    return small_cfg(probes=[{"name": "P1", "position": [0.0, 0.05]}, {"name": "P2", "position": [0.0, 0.1]}],
                     gauges=[{"name": "G", "x": 0.2}], run__peak_after=0.0)


def _obs(L, P=2, G=1, start=0, substeps=None):
    """Observables of L steps numbered start+1..start+L: probes[k] = (k, 10 k), max_speed = k,
    volume = 0.1 (1 + 0.001 k) m^2, substeps 1 (or the given (L,) counts), ..."""
    k = np.arange(start + 1, start + L + 1, dtype=float)
    return SimpleNamespace(probes=np.stack([k, 10 * k][:P], axis=1), front_x=0.1 * k, gauges=0.01 * k[:, None] * np.ones(G),
                           wall_force=np.stack([k, -k], axis=1), max_speed=k, cg_iters=np.full(L, 4), n_surface=np.full(L, 7.0),
                           rebuilt=np.ones(L, bool), cfl=0.001 * k, cg_residual=np.full(L, 1e-9), escaped=np.zeros(L, int),
                           volume=0.1 * (1 + 0.001 * k), substeps=np.ones(L, int) if substeps is None else substeps)


def test_columns_and_saveat_defaults():
    """The header: time, probes, front_x, gauges, wall forces, max_speed, cg_iters, n_surface, volume; a
    run records series, snapshots and checkpoints and keeps no per-step array unless asked."""
    assert records.columns(_cfg()) == ["time", "P1", "P2", "front_x", "G", "wall_force_left", "wall_force_right",
                                       "max_speed", "cg_iters", "n_surface", "volume", "dt"]
    assert records.SaveAt() == records.SaveAt(series=True, snapshots=True, checkpoints=True, steps=())


def test_substeps_give_the_dt_column_and_time_step_summary():
    """Steps split into substeps (solver.dt_control = 'cfl'): series.csv's dt is each interval's
    mean substep (10 steps of 1e-3 s: 10 substeps -> 1e-3, 20 -> 5e-4, 13 -> 10/13 ms), and
    summary.json's time_step counts them (mean substep, the smallest, the split fraction)."""
    cfg = small_cfg(run__peak_after=0.0, solver__dt_control="cfl", solver__max_substeps=4)
    rec = records.Record(cfg, Schedule.of(cfg).n_total)
    sub = np.ones(30, int)
    sub[10:20], sub[20:23] = 2, 2
    sub[21] = 3
    rec.add(_obs(30, P=1, G=0, substeps=sub), 0, 30, 30, False)
    np.testing.assert_allclose(rec.series()["dt"], [1e-3, 5e-4, 10e-3 / 14], rtol=1e-12)
    ts = rec.summary()["time_step"]
    assert ts["control"] == "cfl" and ts["step"] == 1e-3 and ts["substeps"] == 44 and ts["max_substeps"] == 4
    assert np.isclose(ts["mean_substep"], 30e-3 / 44, rtol=1e-12) and np.isclose(ts["min_substep"], 1e-3 / 3, rtol=1e-12)
    assert np.isclose(ts["split_fraction"], 13 / 30, rtol=1e-12)
    fixed = records.Record(_cfg(), 30)
    fixed.add(_obs(30), 0, 30, 30, False)
    assert fixed.summary()["time_step"]["control"] == "fixed" and fixed.summary()["time_step"]["split_fraction"] == 0.0


def test_rows_are_interval_means_at_midpoints():
    """25 steps in 10-step intervals: three rows (the last a 5-step partial interval) at the
    midpoints Schedule.row_times gives; each column the interval mean, max_speed its largest."""
    cfg = _cfg()
    sched = Schedule.of(cfg)
    rec = records.Record(cfg, sched.n_total, keep_steps=("probes",))
    rows = rec.add(_obs(25), 0, 25, 25, False)
    assert len(rows) == 3 and rec.rows == rows
    s = rec.series()
    np.testing.assert_allclose(s["time"], sched.row_times(25), rtol=1e-12)
    np.testing.assert_allclose(s["time"], [0.005, 0.015, 0.0225], rtol=1e-12)
    np.testing.assert_allclose(s["P1"], [5.5, 15.5, 23.0])
    np.testing.assert_allclose(s["P2"], [55.0, 155.0, 230.0])
    np.testing.assert_allclose(s["max_speed"], [10, 20, 25])
    np.testing.assert_allclose(s["wall_force_right"], [-5.5, -15.5, -23.0])
    np.testing.assert_allclose(s["G"], [0.055, 0.155, 0.23])
    assert np.all(s["cg_iters"] == 4) and np.all(s["n_surface"] == 7)
    kept = rec.steps_array("probes")
    assert kept.shape == (sched.n_total, 2) and np.all(kept[:25, 0] == np.arange(1, 26)) and np.all(kept[25:] == 0)
    summ = rec.summary()
    assert summ["steps"] == 25 and summ["series_rows"] == 3 and summ["cg_iterations"] == {"mean": 4.0, "max": 4}
    assert summ["peaks"] == {"P1": 23.0, "P2": 230.0} and summ["peaks_raw"] == {"P1": 25.0, "P2": 250.0}
    assert summ["final_max_speed"] == 25.0 and np.isclose(summ["worst_cfl"], 0.025, rtol=1e-12, atol=0)
    # volume: interval means in the series; drift from the first step (k = 1) to the last (k = 25)
    np.testing.assert_allclose(s["volume"], 0.1 * (1 + 0.001 * np.array([5.5, 15.5, 23.0])), rtol=1e-12)
    v = summ["volume"]
    assert np.isclose(v["first_step"], 0.1001, rtol=1e-12) and np.isclose(v["last_step"], 0.1025, rtol=1e-12)
    assert np.isclose(v["drift"], 1.025 / 1.001 - 1, rtol=1e-9) and np.isclose(v["max_abs_drift"], v["drift"], rtol=1e-9)
    assert v["unit"] == "m^2 per m of width"


def test_failed_chunk_keeps_whole_intervals_of_good_steps():
    """A chunk that failed after 25 good steps makes rows of its two whole intervals only; the
    statistics count the 25 good steps; a next chunk's rows carry on from its first step."""
    cfg = _cfg()
    rec = records.Record(cfg, Schedule.of(cfg).n_total)
    assert len(rec.add(_obs(30), 0, 25, 30, True)) == 2
    assert rec.summary()["steps"] == 25 and rec.summary()["final_max_speed"] == 25.0
    assert np.isclose(rec.summary()["volume"]["last_step"], 0.1025, rtol=1e-12)  # the last good step, not step 30
    empty = records.Record(cfg, Schedule.of(cfg).n_total).summary()["volume"]
    assert empty["first_step"] is None and empty["drift"] is None and empty["max_abs_drift"] is None
    rec2 = records.Record(cfg, Schedule.of(cfg).n_total)
    rec2.add(_obs(20), 0, 20, 20, False)
    rec2.add(_obs(20, start=20), 20, 20, 20, False)
    np.testing.assert_allclose(rec2.series()["time"], [0.005, 0.015, 0.025, 0.035], rtol=1e-12)
    np.testing.assert_allclose(rec2.series()["P1"], [5.5, 15.5, 25.5, 35.5])


def test_peaks_after_peak_after_and_json_round_trip():
    """Peaks count only output intervals (and raw steps) at t >= run.peak_after; to_json /
    load_json restore the statistics (a -inf peak included) and the rows."""
    cfg = small_cfg(run__peak_after=0.1)
    rec = records.Record(cfg, Schedule.of(cfg).n_total)
    rec.add(_obs(50, P=1, G=0), 0, 50, 50, False)
    assert rec.summary()["peaks"] == {"P1": None} and rec.summary()["peaks_raw"] == {"P1": None}
    d = rec.to_json()
    back = records.Record(cfg, Schedule.of(cfg).n_total)
    back.load_json(d, rec.rows)
    assert back.summary() == rec.summary() and back.rows == rec.rows
    rec.add(_obs(20, P=1, G=0, start=100), 100, 20, 20, False)  # steps 101..120: t = 0.101..0.12 s
    assert rec.summary()["peaks"] == {"P1": 115.5} and rec.summary()["peaks_raw"] == {"P1": 120.0}
