"""Linear potential-flow reference (mpsjax.theory) for a rectangular tank under roll and sway."""
import numpy as np
import pytest

from mpsjax import theory

L, h = 0.92, 0.31  # reference tank (height 0.62 m), m
RHO, G = 1000.0, 9.81
GEOM = dict(length=L, depth=h)
W1 = theory.natural_frequency(1, L, h)


def _complex(point, **kw):
    """Complex amplitude amp e^{i phase} of the steady pressure's omega component."""
    _, amp, phase = theory.pressure_harmonic(point, **GEOM, **kw)
    return amp * np.exp(1j * phase)


# ------------------------------------------------------------------ natural frequencies


def test_natural_frequency_reference_tank():
    """omega_1^2 = g k_1 tanh(k_1 h) (Faltinsen & Timokha 2009, Sloshing, ch. 4): 5.128 rad/s."""
    assert W1 == pytest.approx(5.128, abs=1e-3)


def test_natural_frequency_limits():
    """Deep water omega^2 -> g k, shallow water omega -> k sqrt(g h) (linear wave theory)."""
    k = 3 * np.pi / L
    assert theory.natural_frequency(3, L, 5.0) ** 2 == pytest.approx(G * k, rel=1e-3)
    assert theory.natural_frequency(3, L, 1e-3) == pytest.approx(k * np.sqrt(G * 1e-3), rel=1e-3)


def test_natural_frequency_transverse_mode():
    """Mode (0, 1) of an L x B tank is mode 1 of a tank of length B; (1, 1) uses k = pi |(1/L, 1/B)|."""
    B = 0.46
    assert theory.natural_frequency(0, L, h, width=B, m=1) == pytest.approx(
        theory.natural_frequency(1, B, h))
    k = np.pi * np.hypot(1 / L, 1 / B)
    assert theory.natural_frequency(1, L, h, width=B, m=1) == pytest.approx(
        np.sqrt(G * k * np.tanh(k * h)))
    with pytest.raises(ValueError, match="width"):
        theory.natural_frequency(1, L, h, m=1)


# ------------------------------------------------------------------ the boundary-value problem


def test_roll_potential_boundary_conditions():
    """Psi (unit roll-rate potential): Psi_xi = -(zeta - zeta_c) on the walls, Psi_zeta = xi on the
    bottom, Laplacian 0 inside (finite differences; series truncation error ~ 1e-4 L)."""
    zc = 0.45
    psi = lambda x, z: theory.roll_potential(x, z, length=L, depth=h, center_z=zc, n_modes=2001)
    d = 1e-5
    z = np.linspace(0.0, h, 9)
    for xw in (0.0, L):
        s = 1.0 if xw == 0.0 else -1.0  # one-sided, into the fluid
        dpsi = s * (-3 * psi(xw, z) + 4 * psi(xw + s * d, z) - psi(xw + 2 * s * d, z)) / (2 * d)
        np.testing.assert_allclose(dpsi, -(z - zc), atol=1e-4 * L)
    x = np.linspace(0.0, L, 11)
    dpsi = (-3 * psi(x, 0.0) + 4 * psi(x, d) - psi(x, 2 * d)) / (2 * d)
    np.testing.assert_allclose(dpsi, x - L / 2, atol=1e-3 * L)
    X, Z = np.meshgrid(np.linspace(0.1, 0.8, 5), np.linspace(0.05, 0.28, 5))
    d = 1e-3
    lap = (psi(X + d, Z) + psi(X - d, Z) + psi(X, Z + d) + psi(X, Z - d) - 4 * psi(X, Z)) / d ** 2
    assert np.max(np.abs(lap)) < 1e-5


@pytest.mark.parametrize("motion", [dict(roll_amplitude=0.02, center_z=0.1),
                                    dict(sway_amplitude=0.01, sway_phase=0.7)])
def test_potential_solves_linear_sloshing_problem(motion):
    """The steady Phi satisfies the linear BVP it was built for (Faltinsen & Timokha 2009, ch. 5):
    Phi_x = u on the walls, Phi_z = w on the bottom, Phi_tt + g Phi_z = 0 on z = h (finite
    differences in t and z; interior points, where the truncated series converge fast)."""
    omega = 0.8 * W1
    kw = dict(GEOM, omega=omega, n_modes=201, **motion)
    phi = lambda t, x, z: theory.steady_potential(t, x, z, **kw)
    t = np.array([0.3, 1.1])
    th0, X0 = motion.get("roll_amplitude", 0.0), motion.get("sway_amplitude", 0.0)
    dth = th0 * omega * np.cos(omega * t + motion.get("roll_phase", 0.0))
    dX = X0 * omega * np.cos(omega * t + motion.get("sway_phase", 0.0))
    zc = motion.get("center_z", h)
    scale = omega * (th0 * L + X0)  # velocity scale, m/s
    d = 1e-6
    z = np.linspace(0.02, 0.29, 6)
    for xw in (0.0, L):
        s = 1.0 if xw == 0.0 else -1.0
        ux = s * (-3 * phi(t, xw, z) + 4 * phi(t, xw + s * d, z) - phi(t, xw + 2 * s * d, z)) / (2 * d)
        np.testing.assert_allclose(ux, dX[:, None] - dth[:, None] * (z - zc), atol=1e-5 * scale)
    x = np.linspace(0.1, 0.82, 7)
    wz = (-3 * phi(t, x, 0.0) + 4 * phi(t, x, d) - phi(t, x, 2 * d)) / (2 * d)
    np.testing.assert_allclose(wz, dth[:, None] * (x - L / 2), atol=1e-4 * scale)
    dt, dz = 1e-4, 1e-7
    ptt = (phi(t + dt, x, h) - 2 * phi(t, x, h) + phi(t - dt, x, h)) / dt ** 2
    pz = (phi(t, x, h + dz) - phi(t, x, h - dz)) / (2 * dz)
    np.testing.assert_allclose(ptt + G * pz, 0.0, atol=1e-4 * G * scale)


def test_modal_equation_residual():
    """The steady modal amplitudes obey a_m'' + omega_m^2 a_m = -[X''' A_m + theta''' B_m
    + g theta' C_m] (third derivatives of the motion; time derivatives by finite differences)."""
    omega, th0, X0, zc = 1.3 * W1, 0.02, 0.01, 0.2
    kw = dict(GEOM, omega=omega, roll_amplitude=th0, sway_amplitude=X0, sway_phase=0.4,
              center_z=zc, n_modes=9)
    t, d = np.linspace(0.0, 2.0, 7), 1e-4
    n, a = theory.steady_modal_amplitudes(t, **kw)
    _, ap = theory.steady_modal_amplitudes(t + d, **kw)
    _, am = theory.steady_modal_amplitudes(t - d, **kw)
    k = n * np.pi / L
    wm2 = G * k * np.tanh(k * h)
    A = -4 * L / (n * np.pi) ** 2
    B = (zc - h) * A + 8 * L / ((n * np.pi) ** 2 * k * np.sinh(k * h))
    d1th = th0 * omega * np.cos(omega * t)
    d3th = -th0 * omega ** 3 * np.cos(omega * t)
    d3X = -X0 * omega ** 3 * np.cos(omega * t + 0.4)
    lhs = (ap - 2 * a + am) / d ** 2 + wm2 * a
    rhs = -(np.outer(d3X, A) + np.outer(d3th, B) - G * np.outer(d1th, A))
    np.testing.assert_allclose(lhs, rhs, atol=1e-5 * np.max(np.abs(rhs)))


# ------------------------------------------------------------------ limits and resonance


@pytest.mark.parametrize("z", [0.0, 0.15, 0.3])
def test_quasi_static_roll(z):
    """omega -> 0: the inertial free surface stays flat, so the left wall sees the hydrostatic tilt
    rho g theta L/2, in phase with theta, at any depth (quasi-static limit)."""
    _, amp, phase = theory.pressure_harmonic((0.0, z), **GEOM, omega=0.01 * W1, roll_amplitude=0.01)
    assert amp == pytest.approx(RHO * G * 0.01 * L / 2, rel=1e-3)
    assert phase == pytest.approx(0.0, abs=1e-3)


def test_quasi_static_sway():
    """omega -> 0 under sway: p = rho X'' L/2 at the left wall (the fluid accelerates as a rigid
    body), amplitude rho omega^2 X0 L/2 -> 0 like omega^2, in antiphase with X (quasi-static limit)."""
    amps = []
    for w in (0.01 * W1, 0.02 * W1):
        _, amp, phase = theory.pressure_harmonic((0.0, 0.1), **GEOM, omega=w, sway_amplitude=0.01)
        assert amp == pytest.approx(RHO * w ** 2 * 0.01 * L / 2, rel=1e-3)
        assert abs(phase) == pytest.approx(np.pi, abs=1e-3)
        amps.append(amp)
    assert amps[1] / amps[0] == pytest.approx(4.0, rel=1e-3)


@pytest.mark.parametrize("motion", [dict(sway_amplitude=0.005),
                                    dict(roll_amplitude=0.01, center_z=0.0),
                                    dict(roll_amplitude=0.01)])
def test_undamped_resonance(motion):
    """Undamped linear response diverges like 1/|omega - omega_1| and flips sign across omega_1
    (single-degree-of-freedom oscillator; Faltinsen & Timokha 2009, ch. 5)."""
    p = lambda f: _complex((0.0, 0.1), omega=f * W1, **motion)
    for s in (-1, 1):
        assert abs(p(1 + s * 1e-4)) / abs(p(1 + s * 1e-3)) == pytest.approx(10.0, rel=0.02)
    assert (p(1 + 1e-3) / p(1 - 1e-3)).real < 0
    if "center_z" in motion or "sway_amplitude" in motion:
        assert abs(p(1 - 1e-3)) > 100 * abs(p(0.5)) and abs(p(1 + 1e-3)) > 100 * abs(p(0.5))
    else:  # roll about the mean free surface excites mode 1 weakly: the tilt term dominates off resonance
        assert abs(p(1 - 1e-3)) > 50 * abs(p(0.5))


def test_damped_resonance_peak():
    """With modal damping ratio zeta the peak at omega_1 is finite and ~ 1/zeta (damped oscillator)."""
    p = lambda zeta: abs(_complex((0.0, 0.1), omega=W1, roll_amplitude=0.01, center_z=0.0,
                                  damping=zeta))
    assert np.isfinite(p(0.01))
    assert p(0.005) / p(0.01) == pytest.approx(2.0, rel=0.02)
    assert p(0.01) / p(0.02) == pytest.approx(2.0, rel=0.02)


def test_mode_one_not_excited_at_special_roll_axis():
    """The tank-frame forcing of mode 1 is g theta + theta'' (zeta_c + (2/k) tanh(k h/2)) (plus
    X''); at omega_1 it vanishes for zeta_c = g/omega_1^2 - (2/k_1) tanh(k_1 h/2) (about 0.09 m
    above the mean surface here), so roll about that axis has no resonance at omega_1."""
    k1 = np.pi / L
    zc = h + G / W1 ** 2 - 2 / k1 * np.tanh(k1 * h / 2)
    p = lambda f: abs(_complex((0.0, 0.1), omega=f * W1, roll_amplitude=0.01, center_z=zc))
    assert p(1 + 1e-5) < 2 * p(0.5) and p(1 - 1e-5) < 2 * p(0.5)


# ------------------------------------------------------------------ closed forms, symmetry


@pytest.mark.parametrize("f", [0.5, 1.5, 3.0])
def test_sway_force_closed_form(f):
    """Horizontal force on a swaying tank, per unit width (Graham & Rodriguez 1952; Faltinsen &
    Timokha 2009, ch. 5): F = -rho L h X'' [1 + sum_odd 8 tanh(k_n h) / (k_n^3 L^2 h)
    omega^2 / (omega_n^2 - omega^2)], from wall pressures integrated over the depth."""
    omega, X0, nm = f * W1, 0.01, 201
    z, wq = np.polynomial.legendre.leggauss(200)
    z, wq = (z + 1) * h / 2, wq * h / 2
    wall = lambda x: np.array([_complex((x, zz), omega=omega, sway_amplitude=X0, n_modes=nm)
                               for zz in z])
    force = np.sum(wq * (wall(L) - wall(0.0)))
    n = np.arange(1, nm + 1, 2)
    k = n * np.pi / L
    wn2 = G * k * np.tanh(k * h)
    series = 1 + np.sum(8 * np.tanh(k * h) / (k ** 3 * L ** 2 * h) * omega ** 2 / (wn2 - omega ** 2))
    expected = RHO * L * h * omega ** 2 * X0 * series  # X'' = -omega^2 X0 sin(omega t): phase 0
    assert force.real == pytest.approx(expected, rel=1e-9)
    assert abs(force.imag) < 1e-9 * abs(expected)


def test_superposition():
    """Linearity: the response to roll + sway is the sum of the responses."""
    kw = dict(omega=0.7 * W1, roll_phase=0.3, sway_phase=-1.1, center_z=0.2)
    both = _complex((L, 0.2), roll_amplitude=0.02, sway_amplitude=0.01, **kw)
    parts = (_complex((L, 0.2), roll_amplitude=0.02, **kw)
             + _complex((L, 0.2), sway_amplitude=0.01, **kw))
    assert abs(both - parts) < 1e-12 * abs(both)


@pytest.mark.parametrize("motion", [dict(roll_amplitude=0.01, center_z=0.5),
                                    dict(sway_amplitude=0.01)])
def test_antisymmetry_of_walls(motion):
    """Roll about the centreline and sway excite only antisymmetric (odd) modes: the right wall's
    omega component is the left wall's with phase + pi (symmetry)."""
    for f in (0.3, 0.9, 2.2):
        left = _complex((0.0, 0.12), omega=f * W1, **motion)
        right = _complex((L, 0.12), omega=f * W1, **motion)
        assert abs(right + left) < 1e-12 * abs(left)


def test_surface_pressure_is_tank_frame_elevation():
    """At the mean surface z = h the linear pressure is rho g times the free-surface elevation
    measured along the tank's vertical (linear hydrostatics across the thin layer)."""
    kw = dict(GEOM, omega=1.2 * W1, roll_amplitude=0.01, sway_amplitude=0.005, center_z=0.4)
    t = np.linspace(0.0, 3.0, 13)
    for x in (0.0, 0.2, 0.7):
        p = theory.steady_pressure(t, (x, h), **kw)
        eta = theory.free_surface_elevation(t, x, frame="tank", **kw)
        np.testing.assert_allclose(p, RHO * G * eta, atol=1e-9 * RHO * G * np.max(np.abs(eta)))
    eta_i = theory.free_surface_elevation(t, np.array([0.0, L]), **kw)
    np.testing.assert_allclose(eta_i[:, 0], -eta_i[:, 1], atol=1e-12)


def test_inputs_validated():
    """Off-centreline roll centre, bad damping and bad points raise ValueError; (x, y, z) is accepted."""
    kw = dict(GEOM, omega=W1 / 2, roll_amplitude=0.01)
    with pytest.raises(ValueError, match="centreline"):
        theory.pressure_harmonic((0.0, 0.1), center_x=0.3, **kw)
    with pytest.raises(ValueError, match="damping"):
        theory.pressure_harmonic((0.0, 0.1), damping=1.5, **kw)
    with pytest.raises(ValueError, match="point"):
        theory.pressure_harmonic((0.0,), **kw)
    assert theory.pressure_harmonic((0.0, 0.3, 0.1), **kw) == theory.pressure_harmonic((0.0, 0.1), **kw)


# ------------------------------------------------------------------ time domain


def _ramped_roll(t, th0, omega, ramp):
    """theta = th0 r(t) sin(omega t), r = (1 - cos(pi t / ramp)) / 2 up to ramp, 1 after; and its
    first two derivatives."""
    on = t < ramp
    a = np.pi / ramp
    r = np.where(on, 0.5 * (1 - np.cos(a * t)), 1.0)
    dr = np.where(on, 0.5 * a * np.sin(a * t), 0.0)
    ddr = np.where(on, 0.5 * a ** 2 * np.cos(a * t), 0.0)
    s, c = np.sin(omega * t), np.cos(omega * t)
    return (th0 * r * s, th0 * (dr * s + r * omega * c),
            th0 * (ddr * s + 2 * dr * omega * c - r * omega ** 2 * s))


@pytest.mark.parametrize("point", [(0.0, 0.1), (L, 0.25)])
def test_linear_response_reaches_steady_state(point):
    """A smoothly ramped roll with damping ratio 0.05, after many decay times 1/(0.05 omega_1),
    matches steady_pressure within 1 % of its amplitude (time integration vs frequency domain)."""
    omega, th0, zeta = 0.8 * W1, 0.01, 0.05
    t = np.arange(0.0, 40.0, 2e-3)
    theta, dtheta, ddtheta = _ramped_roll(t, th0, omega, ramp=5.0)
    p = theory.linear_response(t, point, theta, dtheta, ddtheta, **GEOM, damping=zeta)
    ref = theory.steady_pressure(t, point, **GEOM, omega=omega, roll_amplitude=th0, damping=zeta,
                                 n_modes=41)
    late = t > 30.0
    amp = np.ptp(ref[late]) / 2
    assert np.max(np.abs(p - ref)[late]) < 0.01 * amp


def test_linear_response_sway_and_roll():
    """Ramped roll + sway together (damping ratio 0.1): the late-time history matches the steady
    state within 1 % of its amplitude (time integration vs frequency domain)."""
    omega, zeta = 1.4 * W1, 0.1
    t = np.arange(0.0, 20.0, 2e-3)
    th = _ramped_roll(t, 0.01, omega, ramp=3.0)
    X = _ramped_roll(t, 0.004, omega, ramp=3.0)
    p = theory.linear_response(t, (0.0, 0.2), *th, *X, **GEOM, center_z=0.5, damping=zeta)
    ref = theory.steady_pressure(t, (0.0, 0.2), **GEOM, omega=omega, roll_amplitude=0.01,
                                 sway_amplitude=0.004, center_z=0.5, damping=zeta, n_modes=41)
    late = t > 15.0
    assert np.max(np.abs(p - ref)[late]) < 0.01 * np.ptp(ref[late]) / 2


def test_linear_response_at_rest_is_hydrostatic():
    """No motion: p = rho g (h - z_p) exactly."""
    t = np.linspace(0.0, 1.0, 101)
    zero = np.zeros_like(t)
    p = theory.linear_response(t, (0.3, 0.05), zero, zero, zero, **GEOM)
    np.testing.assert_array_equal(p, RHO * G * (h - 0.05))


# ------------------------------------------------------------------ the forced-roll check's helpers
# (mpsjax.theory's roll_check_config ... forced_phasors: the scene and fit of tests/test_sloshing.py
# and experiments/roll_regularisers.py), on synthetic series: no simulation is run


def test_roll_check_config_is_the_scene_it_says():
    """configs/hydrostatic.toml at l0 = 0.023, dt = 1e-3, float64 (cg_tol 1e-8), the mirror probes
    P1R, P2R at x = L, a 1-degree roll about the tank centre at omega ramped in over 0.5 s; with
    free > 0 it stops at forced s, the end rounded to the 5 ms rows; overrides applied last."""
    import math

    w1 = theory.natural_frequency(1, L, 0.299)
    cfg = theory.roll_check_config(4.0, 3.0, 2.5 * 2 * math.pi / w1)
    assert cfg.l0 == 0.023 and cfg.solver.dt == 1e-3 and cfg.dim == 2
    assert cfg.solver.precision == "float64" and cfg.solver.cg_tol == 1e-8 and not cfg.run.progress
    assert (cfg.tank.length, cfg.tank.height, cfg.tank.fill_depth) == (L, 0.62, h)
    assert cfg.run.settle_time == 0.2 and cfg.run.output_interval == 0.005
    m = cfg.motion
    assert m.kind == "roll" and m.roll_amplitude == 1.0 and m.roll == pytest.approx(math.radians(1.0), rel=1e-15)
    assert m.frequency == 4.0 and m.ramp_time == 0.5 and m.duration == 3.0
    from mpsjax import config

    assert config.motion_center(cfg) == (L / 2, 0.31)  # the tank centre (H / 2 = h)
    assert cfg.run.end_time == pytest.approx(3.0 + 2.5 * 2 * math.pi / w1, abs=0.0025)
    assert abs(cfg.run.end_time / 0.005 - round(cfg.run.end_time / 0.005)) < 1e-9
    names = {p.name: tuple(p.position) for p in cfg.probes}
    assert list(names) == ["P1", "P2", "P1R", "P2R"]
    for p, q in theory.ROLL_CHECK_PROBES.items():
        assert names[p] == tuple(q) and names[theory.ROLL_CHECK_MIRRORS[p]] == (L, q[1])
    # forced only: no stop, the end at forced; overrides win over the check's own settings
    cfg2 = theory.roll_check_config(2.0, 3.2, 0.0, {"solver.cg_tol": 1e-9, "motion.ramp_time": 0.4}, l0=0.02, dt=5e-4)
    assert cfg2.motion.duration == 0.0 and cfg2.run.end_time == pytest.approx(3.2)
    assert cfg2.solver.cg_tol == 1e-9 and cfg2.motion.ramp_time == 0.4 and cfg2.motion.frequency == 2.0
    assert cfg2.l0 == 0.02 and cfg2.solver.dt == 5e-4


def test_odd_part_and_sampled_point():
    """odd_part is half a probe minus its mirror (the even part drops out); sampled_point is where
    a left-wall probe reads on the check's lattice: 1.13 l0 (P1), 1.12 l0 (P2) inside the wall, at
    the probe's height."""
    t = np.linspace(0, 1, 11)
    d = {"P1": 5.0 + t + 2 * np.sin(t), "P1R": 5.0 + t - 2 * np.sin(t)}
    np.testing.assert_allclose(theory.odd_part(d, "P1"), 2 * np.sin(t), atol=1e-14)
    cfg = theory.roll_check_config(4.0, 3.0, 0.0)
    for p, frac in (("P1", 1.13), ("P2", 1.12)):
        x, z = theory.sampled_point(cfg, theory.ROLL_CHECK_PROBES[p])
        assert z == theory.ROLL_CHECK_PROBES[p][1] and x / cfg.l0 == pytest.approx(frac, abs=0.005)


def test_steady_and_tilt_phasors_of_the_check():
    """steady_phasor is pressure_harmonic for the config's motion at the scene's still-water depth
    (13 rows of 0.023 m: 0.299 m), tilt_phasor its quasi-static term -rho g theta0 (x - L/2); at
    omega = 4 rad/s at the sampled points: 97.9 and 96.5 Pa, of which the tilt is 74.3 Pa
    (the numbers of tests/test_sloshing.py); a sway config has no tilt."""
    import math

    cfg = theory.roll_check_config(4.0, 3.0, 2.0)
    for p, amp in (("P1", 97.9), ("P2", 96.5)):
        q = theory.sampled_point(cfg, theory.ROLL_CHECK_PROBES[p])
        th, tilt = theory.steady_phasor(cfg, q), theory.tilt_phasor(cfg, q)
        _, a, phase = theory.pressure_harmonic(q, length=L, depth=0.299, omega=4.0, roll_amplitude=math.radians(1.0),
                                               center_z=0.31, rho=RHO, g=G)
        assert th == pytest.approx(a * np.exp(1j * phase), rel=1e-12)
        assert abs(th) == pytest.approx(amp, abs=0.05) and abs(tilt) == pytest.approx(74.3, abs=0.05)
        assert tilt == pytest.approx(-RHO * G * math.radians(1.0) * (q[0] - L / 2), rel=1e-12)
    sway = theory.roll_check_config(4.0, 3.0, 0.0, {"motion.kind": "sway", "motion.sway_amplitude": 0.005})
    assert theory.tilt_phasor(sway, (0.03, 0.06)) == 0
    assert abs(theory.steady_phasor(sway, (0.03, 0.06))) > 10


def test_forced_phasors_recover_a_synthetic_signal():
    """forced_phasors fits the odd part over the forced window only (after the ramp in, before the
    ramp out), with the free mode at w1 alongside: on a synthetic series (per probe a known
    amplitude and phase at omega, a free mode at w1, an even drift common to the probe and its
    mirror, and other signals outside the window) it returns that complex amplitude to 1e-9, with
    theory's and the tilt's at the sampled point; simulated_natural_frequency finds the free
    oscillation's frequency after the roll stops."""
    cfg = theory.roll_check_config(4.0, 3.0, 2.0)
    m = cfg.motion
    t = (np.arange(int(round(cfg.run.end_time / 0.005))) + 0.5) * 0.005
    w1 = 5.2
    inside = (t > m.ramp_time) & (t < m.duration - m.ramp_time)
    want = {"P1": 60.0 * np.exp(0.3j), "P2": 45.0 * np.exp(-1.1j)}
    d = {"time": t}
    for i, (p, a) in enumerate(want.items()):
        odd = abs(a) * np.sin(4.0 * t + np.angle(a)) + (20 + i) * np.sin(w1 * t + 0.7)
        odd = np.where(inside, odd, 300.0 * np.sin(9.0 * t))  # what the window must leave out
        even = 2000.0 + 30.0 * t ** 2 + 15 * np.sin(2.5 * t)
        d[p], d[theory.ROLL_CHECK_MIRRORS[p]] = even + odd, even - odd
    ph = theory.forced_phasors(cfg, d, w1)
    assert set(ph) == set(theory.ROLL_CHECK_PROBES)
    for p, (sim, th, tilt) in ph.items():
        q = theory.sampled_point(cfg, theory.ROLL_CHECK_PROBES[p])
        assert abs(sim - want[p]) < 1e-9 * abs(want[p]), (p, sim, want[p])
        assert th == theory.steady_phasor(cfg, q) and tilt == theory.tilt_phasor(cfg, q)
    # the free oscillation of the odd part of P1 after the stop (from duration + 0.3 s on)
    free = t > m.duration
    d2 = {**d, "P1": np.where(free, 40.0 * np.sin(5.15 * t), 500.0 * np.sin(3.0 * t)), "P1R": np.zeros_like(t)}
    assert theory.simulated_natural_frequency(cfg, d2) == pytest.approx(5.15, rel=1e-4)
