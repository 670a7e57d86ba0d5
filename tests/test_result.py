"""How a step ends (mpsjax.result): the Result codes, their hints, how codes of checks, steps and
members combine (the earliest failure wins), and the messages, which name the measured values and
the thresholds of the run's Static.  No simulation is run."""
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
import pytest

from mpsjax import config, problem, result
from mpsjax.result import Result

from scenes import SMALL_TANK

FAILURES = [Result.NAN, Result.ESCAPED, Result.CG, Result.CFL, Result.SPEED]


def test_codes_and_hints():
    """OK is 0 and the failures follow in test order; OK has no hint, every failure one naming
    the config key to change."""
    assert [int(r) for r in Result] == [0, 1, 2, 3, 4, 5] and list(Result)[1:] == FAILURES
    assert Result.OK.hint == ""
    keys = {Result.NAN: "solver.dt", Result.ESCAPED: "solver.dt", Result.CG: "solver.cg_max_iter",
            Result.CFL: "solver.dt", Result.SPEED: "solver.speed_max"}
    for r in FAILURES:
        assert r.hint and keys[r] in r.hint, (r, r.hint)
    assert Result(np.int32(3)) is Result.CG  # host codes come back as numpy ints


def test_first_is_the_first_failing_check_in_order():
    """first(checks): OK when none fails, else the code of the first failing check in the given
    order (not the largest nor the last), elementwise over arrays of checks."""
    f, t = jnp.bool_(False), jnp.bool_(True)
    assert int(result.first([])) == Result.OK
    assert int(result.first([(f, Result.NAN), (f, Result.CG)])) == Result.OK
    assert int(result.first([(f, Result.NAN), (t, Result.CG), (t, Result.CFL)])) == Result.CG
    assert int(result.first([(t, Result.SPEED), (t, Result.NAN)])) == Result.SPEED  # order given, not value
    code = result.first([(jnp.array([False, True, False]), Result.ESCAPED),
                         (jnp.array([False, True, True]), Result.CFL)])
    assert code.dtype == jnp.int32
    np.testing.assert_array_equal(np.asarray(code), [Result.OK, Result.ESCAPED, Result.CFL])


def test_update_keeps_the_first_failure():
    """update(old, new): an earlier failure is kept whatever comes later; after OK, the new code."""
    for old in Result:
        for new in Result:
            got = int(result.update(jnp.int32(old), jnp.int32(new)))
            assert got == (new if old == Result.OK else old), (old, new, got)
    old = jnp.array([0, 3, 0, 5], jnp.int32)
    new = jnp.array([0, 1, 4, 2], jnp.int32)
    np.testing.assert_array_equal(np.asarray(result.update(old, new)), [0, 3, 4, 5])


def test_combine_over_an_axis():
    """combine(codes, axis): along the axis the first non-OK code (not the largest), OK where every
    code is OK; the other axes are kept."""
    codes = jnp.array([[0, 0, 0, 0],   # step 0 of 4 members
                       [0, 4, 0, 0],   # step 1
                       [0, 1, 3, 0],   # step 2
                       [0, 0, 5, 2]], jnp.int32)
    np.testing.assert_array_equal(np.asarray(result.combine(codes, axis=0)), [0, 4, 3, 2])
    np.testing.assert_array_equal(np.asarray(result.combine(codes)), [0, 4, 3, 2])  # axis 0 by default
    np.testing.assert_array_equal(np.asarray(result.combine(codes, axis=1)), [0, 4, 1, 5])
    assert int(result.combine(jnp.zeros(7, jnp.int32))) == Result.OK
    assert int(result.combine(jnp.array([0, 0, 2, 1], jnp.int32))) == Result.ESCAPED
    # the same as folding update step by step
    folded = codes[0]
    for row in codes[1:]:
        folded = result.update(folded, row)
    np.testing.assert_array_equal(np.asarray(result.combine(codes, axis=0)), np.asarray(folded))


def test_first_failed_among_the_first_n():
    """first_failed(codes, n): the 0-based index of the first non-OK code among the first n, None
    when they are all OK (failures at or beyond n do not count)."""
    codes = np.array([0, 0, 0, 3, 1, 0], np.int32)
    assert result.first_failed(codes, 6) == 3 and result.first_failed(codes, 4) == 3
    assert result.first_failed(codes, 3) is None and result.first_failed(codes, 0) is None
    assert result.first_failed(jnp.asarray(codes), 5) == 3  # device arrays too
    assert result.first_failed(np.array([5, 0]), 2) == 0
    assert result.first_failed(np.zeros(4, np.int32), 4) is None


class _Obs(NamedTuple):
    max_speed: np.ndarray
    cfl: np.ndarray
    cg_residual: np.ndarray
    escaped: np.ndarray
    bad_index: np.ndarray
    bad_pos: np.ndarray
    result: np.ndarray
    demand: tuple


def _obs():
    """Three steps' stacked observables (host arrays)."""
    return _Obs(max_speed=np.array([0.5, 1.25, 7.891]), cfl=np.array([0.1, 0.2, 0.61234]),
                cg_residual=np.array([1e-9, 2e-9, 3.456e-3]), escaped=np.array([0, 0, 2], np.int32),
                bad_index=np.array([-1, -1, 17], np.int32),
                bad_pos=np.array([[0.0, 0.0], [0.0, 0.0], [0.123456, -0.0101]]),
                result=np.array([0, 0, 2], np.int32), demand=(np.zeros(3), np.zeros(3)))


def test_step_obs_picks_one_step():
    """step_obs(obs, i): {field: value at step i} of every field but the neighbour demand."""
    o = result.step_obs(_obs(), 2)
    assert set(o) == set(_Obs._fields) - {"demand"}
    assert o["max_speed"] == 7.891 and o["escaped"] == 2 and o["bad_index"] == 17 and o["result"] == Result.ESCAPED
    np.testing.assert_array_equal(o["bad_pos"], [0.123456, -0.0101])
    assert result.step_obs(_obs(), 0)["cfl"] == 0.1


def test_describe_names_the_measured_values():
    """describe(kind, obs_i, ...): what was measured, with the step's numbers and the thresholds;
    OK is not a failure."""
    o = result.step_obs(_obs(), 2)
    assert "NaN" in result.describe(Result.NAN, o, 100, 0.5, 3.0)
    esc = result.describe(Result.ESCAPED, o, 100, 0.5, 3.0)
    assert "2 fluid particle(s) beyond a wall face" in esc and "particle 17" in esc and "[0.1235, -0.0101]" in esc
    cg = result.describe(Result.CG, o, 123, 0.5, 3.0)
    assert "123 iterations" in cg and "3.46e-03" in cg
    cfl = result.describe(Result.CFL, o, 100, 0.45, 3.0)
    assert "CFL 0.612" in cfl and "solver.cfl_max = 0.45" in cfl
    sp = result.describe(Result.SPEED, o, 100, 0.5, 3.25)
    assert "7.89 m/s" in sp and "3.25 m/s" in sp and "solver.speed_max" in sp
    with pytest.raises(ValueError):
        result.describe(Result.OK, o, 100, 0.5, 3.0)


def test_message_names_step_time_values_and_the_static_thresholds():
    """message(kind, step, t, obs_i, static): 'unstable at step S (t = T s): what; try hint', the
    thresholds read from the run's Static (pressure.cg_max_iter, checks.cfl_max, checks.speed_max)."""
    cfg = config.loads(SMALL_TANK, {"solver.cg_max_iter": 77, "solver.cfl_max": 0.35, "solver.speed_max": 2.5})
    st = problem.split(cfg)[0]
    assert (st.pressure.cg_max_iter, st.checks.cfl_max, st.checks.speed_max) == (77, 0.35, 2.5)
    o = result.step_obs(_obs(), 2)
    for kind in FAILURES:
        msg = result.message(kind, 12, 0.0123456, o, st)
        assert msg.startswith("unstable at step 12 (t = 0.0123 s): "), msg
        assert msg.endswith("; try " + kind.hint), msg
        assert result.describe(kind, o, 77, 0.35, 2.5) in msg
    assert "77 iterations" in result.message(Result.CG, 3, 0.1, o, st)
    assert "solver.cfl_max = 0.35" in result.message(Result.CFL, 3, 0.1, o, st)
    assert "2.5 m/s" in result.message(Result.SPEED, 3, 0.1, o, st)
