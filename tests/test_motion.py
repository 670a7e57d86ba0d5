"""Prescribed tank motion (docs/method.md, "Moving tanks"): rigid roll and sway, ramp, stop, clipping at
t < 0. References: rigid-body kinematics (distances preserved, v = theta' e x (r - c) + X'),
and the exact inverse of the pose."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpsjax import config, motion, problem


def _mp(roll=0.1, sway=0.02, omega=4.0, rphase=0.3, sphase=-0.2, ramp=0.0, duration=0.0, center=(0.46, 0.31)):
    return motion.MotionParams(*(jnp.asarray(v, jnp.float64) for v in (roll, sway, omega, rphase, sphase, ramp, duration)),
                               jnp.asarray(center, jnp.float64))


PTS = jnp.asarray(np.random.default_rng(0).uniform(-0.1, 1.0, (50, 2)))


def test_pose_is_rigid_and_inverted_by_to_tank_frame():
    """Rigid motion preserves pairwise distances; to_tank_frame is its exact inverse."""
    mp = _mp()
    for t in (0.0, 0.37, 1.9):
        r = motion.pose(PTS, jnp.asarray(t), mp)
        d0 = np.linalg.norm(PTS[:, None] - PTS[None], axis=-1)
        d1 = np.linalg.norm(r[:, None] - r[None], axis=-1)
        np.testing.assert_allclose(d1, d0, atol=1e-12)
        np.testing.assert_allclose(motion.to_tank_frame(r, jnp.asarray(t), mp), PTS, atol=1e-12)


def test_velocity_is_rigid_body_velocity():
    """v = theta'(t) e_y x (r - c(t)) + X'(t) e_x (c(t) = c + X e_x: the centre sways with the tank),
    checked against central differences of the pose."""
    mp = _mp(ramp=0.5)
    t, h = 0.3, 1e-6
    _, v = motion.solid_state(PTS, t, mp)
    fd = (motion.pose(PTS, jnp.asarray(t + h), mp) - motion.pose(PTS, jnp.asarray(t - h), mp)) / (2 * h)
    np.testing.assert_allclose(v, fd, atol=1e-7)
    # explicit form: theta' (-(z - cz), x - cx) + (X', 0)
    (th, X), (dth, dX) = jax.jvp(lambda tt: motion.angles(tt, mp), (jnp.asarray(t),), (jnp.asarray(1.0),))
    r = motion.pose(PTS, jnp.asarray(t), mp)
    c = np.array([0.46 + float(X), 0.31])
    expect = np.stack([-dth * (r[:, 1] - c[1]) + dX, dth * (r[:, 0] - c[0])], axis=1)
    np.testing.assert_allclose(v, expect, atol=1e-10)


def test_positive_roll_lifts_the_right_wall():
    """theta > 0 is counter-clockwise in the (x, vertical) plane."""
    mp = _mp(roll=0.1, sway=0.0, omega=1.0, rphase=np.pi / 2)  # theta(0) = theta0
    right, left = jnp.asarray([[0.92, 0.31]]), jnp.asarray([[0.0, 0.31]])
    assert float(motion.pose(right, jnp.asarray(0.0), mp)[0, 1]) > 0.31 + 0.04
    assert float(motion.pose(left, jnp.asarray(0.0), mp)[0, 1]) < 0.31 - 0.04


def test_ramp_stop_and_negative_time():
    """The ramp starts at rest (theta = theta' = 0), reaches the full amplitude after ramp_time; the
    motion holds its t = 0 pose for t < 0 and is zero after duration."""
    mp = _mp(roll=0.1, sway=0.0, omega=5.0, rphase=0.0, ramp=0.4, duration=2.0)
    ang = lambda t: motion.angles(jnp.asarray(t), mp)[0]
    dang = lambda t: jax.jvp(ang, (jnp.asarray(t),), (jnp.asarray(1.0),))[1]
    assert abs(float(ang(0.0))) < 1e-15 and abs(float(dang(1e-9))) < 1e-6
    assert float(ang(-0.3)) == 0.0 and float(dang(-0.3)) == 0.0
    np.testing.assert_allclose(float(ang(1.0)), 0.1 * np.sin(5.0), rtol=1e-12)
    assert float(ang(2.5)) == 0.0 and float(dang(2.5)) == 0.0
    # impulsive start without a ramp: theta'(0+) = theta0 omega
    mp0 = _mp(roll=0.1, sway=0.0, omega=5.0, rphase=0.0)
    d0 = jax.jvp(lambda t: motion.angles(t, mp0)[0], (jnp.asarray(1e-6),), (jnp.asarray(1.0),))[1]
    np.testing.assert_allclose(float(d0), 0.5, rtol=1e-6)


def test_gradient_with_respect_to_amplitude_and_frequency():
    """The pose is differentiable in the traced motion parameters (finite, matches differences)."""
    def f(roll, omega):
        mp = _mp(roll=roll, omega=omega, ramp=0.3)
        return jnp.sum(motion.solid_state(PTS, 0.7, mp)[1] ** 2)

    g = jax.grad(f, argnums=(0, 1))(0.1, 4.0)
    h = 1e-6
    np.testing.assert_allclose(g[0], (f(0.1 + h, 4.0) - f(0.1 - h, 4.0)) / (2 * h), rtol=1e-5)
    np.testing.assert_allclose(g[1], (f(0.1, 4.0 + h) - f(0.1, 4.0 - h)) / (2 * h), rtol=1e-5)


def test_3d_roll_keeps_the_width_axis():
    """In 3-D the roll axis is parallel to the width (y): y is unchanged."""
    p3 = jnp.asarray(np.random.default_rng(1).uniform(0, 0.5, (20, 3)))
    mp = _mp(center=(0.46, 0.23, 0.31))
    r = motion.pose(p3, jnp.asarray(0.8), mp)
    np.testing.assert_allclose(r[:, 1], p3[:, 1], atol=1e-14)


def test_grid_covers_the_rolled_tank():
    """The neighbour grid of a rolling scene holds every tank particle at any roll angle."""
    cfg = config.loads('[motion]\nkind = "roll"\nroll_amplitude = 8.0\nfrequency = 4.0\n', {"l0": 0.04})
    st, params, consts, sc = problem.split(cfg)
    lo = np.asarray(st.spec.lo)
    hi = lo + np.asarray(st.spec.n_cells) * st.spec.cell_size
    for th in np.linspace(-np.pi, np.pi, 13):
        mp = params.motion._replace(roll=jnp.asarray(th), omega=jnp.asarray(1.0), roll_phase=jnp.asarray(np.pi / 2))
        r = np.asarray(motion.pose(consts.rest, jnp.asarray(0.0), mp))[sc.kind != 3]
        assert (r >= lo).all() and (r <= hi).all()


@pytest.mark.parametrize("overrides, key", [
    ({"motion.kind": "roll", "motion.frequency": 4.0}, "motion.roll_amplitude"),
    ({"motion.kind": "roll", "motion.roll_amplitude": 8.0}, "motion.frequency"),
    ({"motion.kind": "sway", "motion.frequency": 4.0}, "motion.sway_amplitude"),
    ({"motion.kind": "twist"}, "motion.kind"),
    ({"motion.kind": "roll", "motion.roll_amplitude": 50.0, "motion.frequency": 1.0}, "motion.roll_amplitude"),
    ({"motion.kind": "roll", "motion.roll_amplitude": 8.0, "motion.frequency": 4.0, "motion.center": [0.4, 0.1, 0.3]}, "motion.center"),
    ({"motion.kind": "roll", "motion.roll_amplitude": 8.0, "motion.frequency": 4.0, "motion.ramp_time": 2.0, "motion.duration": 3.0}, "motion.duration"),
    ({"motion.kind": "roll", "motion.roll_amplitude": 45.0, "motion.frequency": 100.0, "solver.dt": 5e-4}, "solver.dt"),
])
def test_bad_motion_is_rejected(overrides, key):
    """Bad motion input names the field and the allowed range."""
    with pytest.raises(config.ConfigError) as e:
        config.loads("", overrides)
    assert e.value.key == key


def test_study_configs_load_in_2d_and_3d():
    """The five study configs load, and --set dim=3 places probes and centre at mid-width."""
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[1] / "configs"
    for name in ("study_validation", "study_case1", "study_case2", "study_case3", "study_case4"):
        c = config.load(str(root / f"{name}.toml"))
        assert c.motion.kind == "roll" and c.motion.roll_amplitude == 8.0 and [p.name for p in c.probes] == ["P1", "P2"]
        c3 = config.load(str(root / f"{name}.toml"), {"dim": 3})
        assert c3.probes[0].position == (0.0, 0.23, 0.06)
        assert config.motion_center(c3) == (0.46, 0.23, 0.31)
    assert config.load(str(root / "study_case4.toml")).baffles[0].height == 0.31
