r"""Linear potential-flow reference for a 2-D rectangular tank under small roll and sway.

Geometry and motion
-------------------
Tank frame, metres: ``x`` in [0, L] along the tank, ``z`` vertical, bottom at ``z = 0``, still-water
depth ``h`` (mean free surface at ``z = h``).  A 3-D tank of width B rolled about an axis parallel
to its width has the same 2-D flow, so a 3-D point ``(x, y, z)`` is accepted and ``y`` ignored.
The tank sways by ``X(t)`` (m) along x and rolls by ``theta(t)`` (rad, counter-clockwise in the
(x, z) plane: positive theta lifts the right wall ``x = L``) about the centre ``(x_c, z_c)``; this is
the convention of :mod:`mpsjax.motion`.  Only ``x_c = L/2`` is supported; ``z_c`` is arbitrary and
defaults to ``h`` (the mean free surface, which is also the geometric centre of the reference tank
L = 0.92 m, H = 0.62 m, h = 0.31 m).  Gravity ``g`` points down, the density is ``rho``.

Derivation
----------
With xi = x - L/2, zeta = z - h, zeta_c = z_c - h, k_n = n pi / L and
omega_n^2 = g k_n tanh(k_n h), a point fixed in the tank moves with
u = X' - theta' (zeta - zeta_c), w = theta' xi.  The (absolute) velocity potential is

    Phi = X' xi + theta' Psi(xi, zeta) + sum_n a_n(t) F_n(x, z),
    F_n = cos(k_n x) cosh(k_n (zeta + h)) / cosh(k_n h),
    Psi = xi zeta_c - xi zeta + chi,   chi = sum_{n odd} c_n cos(k_n x) cosh(k_n zeta),
    c_n = 8 L / (n^2 pi^2 k_n sinh(k_n h)),

where Psi (m^2) satisfies Psi_xi = -(zeta - zeta_c) on the walls and Psi_zeta = xi on the
bottom (from the cosine series xi = sum_{n odd} A_n cos(k_n x), A_n = -4 L / (n^2 pi^2)).
The linear free-surface condition in the inertial frame, applied at the mean surface zeta = 0, is
Phi_tt + g Phi_zeta = 0.  Projected on cos(k_m x), with B_m = zeta_c A_m + c_m and C_m = -A_m
(odd m; all three vanish for even m, so only odd modes are excited), it reads

    a_m'' + omega_m^2 a_m = -[X''' A_m + theta''' B_m + g theta' C_m].

Note the *third* derivatives of the motion: Phi_tt contains X''' xi + theta''' Psi.  (A version with
X'' and theta'' on the right is dimensionally inconsistent: a_m is in m^2/s.)  To avoid third
derivatives the modes are integrated in the free-surface potential
phi_m = a_m + X' A_m + theta' B_m (the cos(k_m x) coefficient of Phi at zeta = 0), which obeys

    phi_m'' + 2 damping omega_m phi_m' + omega_m^2 phi_m = F_m,
    F_m = omega_m^2 A_m X' + (omega_m^2 B_m + g A_m) theta'.

The inertial free-surface elevation is eta = -Phi_t / g at zeta = 0, whose modes are -phi_m' / g,
so the optional linear damping ratio ``damping`` damps the free-surface modes, as in the linear
modal theory of Faltinsen & Timokha (2009, *Sloshing*, ch. 5); with damping = 0 the equation is
exactly the one above.  The pressure at a point fixed in the tank at tank-frame (x_p, z_p) is

    p = rho g (h - z_p) - rho g theta (x_p - x_c) - rho Phi_t(x_p, z_p),
    Phi_t = X'' xi_p + theta'' Psi(xi_p, zeta_p) + sum_n a_n' F_n(x_p, z_p),

the middle term being the quasi-static tilt (the probe's inertial height changes by
theta (x_p - x_c)).  For harmonic motion theta = theta0 sin(omega t + roll_phase),
X = X0 sin(omega t + sway_phase) the steady state is solved with complex amplitudes
(``q(t) = Re(q_hat e^{i omega t})``); :func:`linear_response` integrates the modes from a fluid at
rest and flat at t[0] (phi_m = phi_m' = 0) for any sampled motion.

Assumptions: inviscid, irrotational, linear (small theta0, small X0, small wave slope), boundary
conditions applied at the mean positions, no damping unless ``damping`` > 0.  Not valid near
resonance, where the undamped linear response diverges and real sloshing is nonlinear.
``n_modes`` is the highest mode number kept (odd n = 1, 3, ..., n_modes).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


# --------------------------------------------------------------------------- frequencies


def natural_frequency(n, length, depth, g=9.81, width=None, m=0) -> float:
    """Natural angular frequency (rad/s) of sloshing mode (n, m) of a rectangular tank.

    omega^2 = g k tanh(k h), k = pi sqrt((n/L)^2 + (m/B)^2).  n, m: mode numbers (>= 0, not both 0);
    length L, depth h, width B: m (width only needed for m > 0, 3-D); g: m/s^2."""
    if n < 0 or m < 0 or (n == 0 and m == 0):
        raise ValueError(f"mode numbers must be >= 0 and not both 0, got (n, m) = ({n}, {m})")
    if m and width is None:
        raise ValueError("a transverse mode m > 0 needs the tank width")
    k = np.pi * np.hypot(n / length, m / width if m else 0.0)
    return float(np.sqrt(g * k * np.tanh(k * depth)))


# --------------------------------------------------------------------------- modal data


@dataclass(frozen=True)
class _Modes:
    """Odd sloshing modes, arrays (M,): n; k (1/m); omega (rad/s); A (m); B (m^2);
    chi_coef = c_n sinh(k_n h) = 8 L / (n^2 pi^2 k_n) (m^2).  zeta_c = z_c - h (m)."""
    length: float
    depth: float
    zeta_c: float
    g: float
    n: np.ndarray
    k: np.ndarray
    omega: np.ndarray
    A: np.ndarray
    B: np.ndarray
    chi_coef: np.ndarray


def _modes(length, depth, center_z, g, n_modes, center_x=None) -> _Modes:
    """Modal constants for odd modes n <= n_modes; center_z None means the mean free surface."""
    if center_x is not None and not np.isclose(center_x, length / 2, rtol=0, atol=1e-9 * length):
        raise ValueError(f"only a roll centre on the tank's centreline is supported: center_x must be "
                         f"length/2 = {length / 2}, got {center_x}")
    if n_modes < 1:
        raise ValueError(f"n_modes must be >= 1, got {n_modes}")
    zeta_c = 0.0 if center_z is None else float(center_z) - depth
    n = np.arange(1, int(n_modes) + 1, 2, dtype=float)
    k = n * np.pi / length
    A = -4.0 * length / (n * np.pi) ** 2
    chi_coef = 8.0 * length / ((n * np.pi) ** 2 * k)  # c_n sinh(k_n h): avoids overflow of sinh
    c_n = chi_coef * _ch_over_sh(k, 0.0, depth)
    return _Modes(length, depth, zeta_c, g, n, k, np.sqrt(g * k * np.tanh(k * depth)),
                  A, zeta_c * A + c_n, chi_coef)


def _ch_over_ch(k, a, b):
    """cosh(k a) / cosh(k b) for |a| <= b, without overflow. k (M,); a broadcastable."""
    a = np.abs(a)[..., None]
    return np.exp(k * (a - b)) * (1 + np.exp(-2 * k * a)) / (1 + np.exp(-2 * k * b))


def _ch_over_sh(k, a, b):
    """cosh(k a) / sinh(k b) for |a| <= b, b > 0, without overflow. k (M,); a broadcastable."""
    a = np.abs(np.asarray(a, float))[..., None]
    return np.exp(k * (a - b)) * (1 + np.exp(-2 * k * a)) / (1 - np.exp(-2 * k * b))


def _basis(md: _Modes, x, z):
    """F_n(x, z) = cos(k_n x) cosh(k_n z) / cosh(k_n h), shape x.shape + (M,). x, z: m, tank frame."""
    x, z = np.broadcast_arrays(np.asarray(x, float), np.asarray(z, float))
    return np.cos(md.k * x[..., None]) * _ch_over_ch(md.k, z, md.depth)


def _psi(md: _Modes, x, z):
    """Roll potential Psi (m^2) at tank-frame x, z (m, broadcast)."""
    x, z = np.broadcast_arrays(np.asarray(x, float), np.asarray(z, float))
    xi, zeta = x - md.length / 2, z - md.depth
    chi = np.sum(md.chi_coef * np.cos(md.k * x[..., None]) * _ch_over_sh(md.k, zeta, md.depth), axis=-1)
    return xi * (md.zeta_c - zeta) + chi


def roll_potential(x, z, *, length, depth, center_z=None, n_modes=201):
    """Psi (m^2) at tank-frame points x, z (m, broadcast; result has their shape).

    Psi is the potential of unit roll rate: Psi_xi = -(zeta - zeta_c) on the walls, Psi_zeta = xi on
    the bottom, harmonic inside (the series chi is truncated at mode n_modes)."""
    return _psi(_modes(length, depth, center_z, 9.81, n_modes), x, z)


def _point(point):
    """(x_p, z_p), m, from a 2-sequence (x, z) or a 3-sequence (x, y, z)."""
    p = np.asarray(point, float).ravel()
    if p.size not in (2, 3):
        raise ValueError(f"point must be (x, z) or (x, y, z), got {point!r}")
    return p[0], p[-1]


# --------------------------------------------------------------------------- steady state


def _phase_amp(amplitude, phase):
    """Complex amplitude of amplitude * sin(omega t + phase) under the e^{i omega t} convention."""
    return -1j * amplitude * np.exp(1j * phase)


def _steady(omega, roll_amplitude, sway_amplitude, roll_phase, sway_phase, damping, md: _Modes):
    """Complex amplitudes (Theta rad, V m/s = X', W rad/s = theta', a_hat (M,) m^2/s)."""
    theta = _phase_amp(roll_amplitude, roll_phase)
    V = 1j * omega * _phase_amp(sway_amplitude, sway_phase)
    W = 1j * omega * theta
    wm2 = md.omega ** 2
    phi = (wm2 * md.A * V + (wm2 * md.B + md.g * md.A) * W) / (
        wm2 - omega ** 2 + 2j * damping * md.omega * omega)
    return theta, V, W, phi - md.A * V - md.B * W


def _steady_potential_hat(md, st, x, z):
    """Complex amplitude of Phi (m^2/s) at tank-frame x, z (broadcast)."""
    _, V, W, a = st
    return V * (np.asarray(x, float) - md.length / 2) + W * _psi(md, x, z) + _basis(md, x, z) @ a


def _steady_setup(length, depth, omega, roll_amplitude, sway_amplitude, roll_phase, sway_phase,
                  center_z, g, n_modes, damping, center_x):
    if not 0 <= damping < 1:
        raise ValueError(f"damping ratio must be in [0, 1), got {damping}")
    md = _modes(length, depth, center_z, g, n_modes, center_x)
    return md, _steady(omega, roll_amplitude, sway_amplitude, roll_phase, sway_phase, damping, md)


def _pressure_hat(point, rho, **kw):
    """(mean Pa, complex amplitude Pa) of the steady pressure at the tank-frame point."""
    md, st = _steady_setup(**kw)
    xp, zp = _point(point)
    dyn = -rho * md.g * st[0] * (xp - md.length / 2) - rho * 1j * kw["omega"] * _steady_potential_hat(
        md, st, xp, zp)
    return rho * md.g * (md.depth - zp), complex(dyn)


def pressure_harmonic(point, *, length, depth, omega, roll_amplitude=0.0, sway_amplitude=0.0,
                      roll_phase=0.0, sway_phase=0.0, center_z=None, center_x=None, rho=1000.0,
                      g=9.81, n_modes=201, damping=0.0):
    """Steady pressure at a tank-frame point as (mean, amplitude, phase).

    p(t) = mean + amplitude sin(omega t + phase); mean = rho g (h - z_p) (Pa), amplitude >= 0 (Pa),
    phase (rad).  point: (x, z) or (x, y, z), m.  length, depth: m; omega: rad/s; roll_amplitude:
    rad; sway_amplitude: m; phases: rad; center_z: roll-centre height, m (None: depth); center_x:
    None or length/2; rho: kg/m^3; g: m/s^2; damping: modal damping ratio in [0, 1)."""
    mean, p = _pressure_hat(point, rho, length=length, depth=depth, omega=omega,
                            roll_amplitude=roll_amplitude, sway_amplitude=sway_amplitude,
                            roll_phase=roll_phase, sway_phase=sway_phase, center_z=center_z, g=g,
                            n_modes=n_modes, damping=damping, center_x=center_x)
    return mean, abs(p), float(np.angle(1j * p))


def steady_pressure(t, point, *, length, depth, omega, roll_amplitude=0.0, sway_amplitude=0.0,
                    roll_phase=0.0, sway_phase=0.0, center_z=None, center_x=None, rho=1000.0,
                    g=9.81, n_modes=201, damping=0.0) -> np.ndarray:
    """Steady-state pressure p(t) (Pa, shape of t) at a tank-frame point; t in s.

    Keywords as :func:`pressure_harmonic`."""
    mean, amp, phase = pressure_harmonic(
        point, length=length, depth=depth, omega=omega, roll_amplitude=roll_amplitude,
        sway_amplitude=sway_amplitude, roll_phase=roll_phase, sway_phase=sway_phase,
        center_z=center_z, center_x=center_x, rho=rho, g=g, n_modes=n_modes, damping=damping)
    return mean + amp * np.sin(omega * np.asarray(t, float) + phase)


def steady_potential(t, x, z, *, length, depth, omega, roll_amplitude=0.0, sway_amplitude=0.0,
                     roll_phase=0.0, sway_phase=0.0, center_z=None, center_x=None, g=9.81,
                     n_modes=201, damping=0.0) -> np.ndarray:
    """Steady-state velocity potential Phi (m^2/s) at tank-frame x, z (m, broadcast to shape S) and
    times t (s, shape T): result shape T + S.  Keywords as :func:`pressure_harmonic`."""
    md, st = _steady_setup(length, depth, omega, roll_amplitude, sway_amplitude, roll_phase,
                           sway_phase, center_z, g, n_modes, damping, center_x)
    ph = _steady_potential_hat(md, st, x, z)
    e = np.exp(1j * omega * np.asarray(t, float))
    return np.real(np.multiply.outer(e, ph))


def steady_modal_amplitudes(t, *, length, depth, omega, roll_amplitude=0.0, sway_amplitude=0.0,
                            roll_phase=0.0, sway_phase=0.0, center_z=None, center_x=None, g=9.81,
                            n_modes=201, damping=0.0):
    """(n (M,), a (T, M) m^2/s): mode numbers and steady modal amplitudes a_n(t) at times t (s)."""
    md, st = _steady_setup(length, depth, omega, roll_amplitude, sway_amplitude, roll_phase,
                           sway_phase, center_z, g, n_modes, damping, center_x)
    e = np.exp(1j * omega * np.asarray(t, float))
    return md.n.astype(int), np.real(np.multiply.outer(e, st[3]))


def free_surface_elevation(t, x, *, length, depth, omega, roll_amplitude=0.0, sway_amplitude=0.0,
                           roll_phase=0.0, sway_phase=0.0, center_z=None, center_x=None, g=9.81,
                           n_modes=201, damping=0.0, frame="inertial") -> np.ndarray:
    """Steady free-surface elevation (m) above the mean surface at tank-frame x (m, shape S) and
    times t (s, shape T): result shape T + S.

    frame="inertial": eta = -Phi_t / g, height above z = h in the inertial frame; frame="tank":
    eta - theta (x - L/2), height above z = h measured along the tank's vertical (what a gauge
    fixed to the tank reads).  Keywords as :func:`pressure_harmonic`."""
    if frame not in ("inertial", "tank"):
        raise ValueError(f"frame must be 'inertial' or 'tank', got {frame!r}")
    md, st = _steady_setup(length, depth, omega, roll_amplitude, sway_amplitude, roll_phase,
                           sway_phase, center_z, g, n_modes, damping, center_x)
    x = np.asarray(x, float)
    eta = -1j * omega * _steady_potential_hat(md, st, x, depth) / g
    if frame == "tank":
        eta = eta - st[0] * (x - length / 2)
    return np.real(np.multiply.outer(np.exp(1j * omega * np.asarray(t, float)), eta))


# --------------------------------------------------------------------------- time domain


def _uniform_step(t):
    """Time step (s) of a uniform grid t (T,), T >= 2; ValueError otherwise."""
    t = np.asarray(t, float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError("t must be a 1-D array of at least 2 samples")
    dt = np.diff(t)
    if not np.all(dt > 0) or np.ptp(dt) > 1e-6 * dt.mean():
        raise ValueError("t must be uniformly sampled and increasing")
    return dt.mean()


def _integrate_modes(forcing, dt, omega, damping):
    """phi_m'(t) (T, M) for phi'' + 2 damping omega phi' + omega^2 phi = forcing (T, M), from rest.

    Exact for forcing linear over each step (first-order hold): with lambda = -sigma + i omega_d,
    q = phi' + (sigma + i omega_d) phi obeys q' = lambda q + F, solved step by step in closed form."""
    sigma = damping * omega
    omega_d = omega * np.sqrt(1 - damping ** 2)
    lam = -sigma + 1j * omega_d
    z = lam * dt
    E = np.exp(z)
    g0 = np.expm1(z) / lam
    g1 = (np.expm1(z) - z) / (lam * z)
    u = g0 * forcing[:-1] + g1 * np.diff(forcing, axis=0)
    q = np.zeros(forcing.shape, complex)
    for i in range(len(u)):
        q[i + 1] = E * q[i] + u[i]
    return q.real - sigma * q.imag / omega_d


def linear_response(t, point, theta, dtheta, ddtheta, x=None, dx=None, ddx=None, *, length, depth,
                    center_z=None, center_x=None, rho=1000.0, g=9.81, n_modes=41,
                    damping=0.0) -> np.ndarray:
    """Pressure history p(t) (Pa, shape (T,)) at a tank-frame point for any prescribed motion.

    t: (T,) uniform times, s.  theta, dtheta, ddtheta: (T,) roll angle (rad) and its first two
    derivatives (rad/s, rad/s^2); x, dx, ddx: (T,) sway (m, m/s, m/s^2), None meaning 0 (X itself
    does not enter the tank-frame pressure, only its derivatives).  The fluid is at rest and flat
    in the inertial frame at t[0] (a_m = -theta' B_m - X' A_m, a_m' = -theta'' B_m - X'' A_m);
    after an impulsive start (theta'(t[0]) != 0) this is the flow just after the impulse, whose
    pressure spike at t[0] itself is not represented.  Each mode is integrated exactly for
    theta', X' linear between samples (error O(dt^2), stable for any dt).  n_modes: highest mode
    kept (default 41: the higher modes only matter within ~L/n of the free surface).  Other
    keywords as
    :func:`pressure_harmonic`."""
    if not 0 <= damping < 1:
        raise ValueError(f"damping ratio must be in [0, 1), got {damping}")
    dt = _uniform_step(t)
    T = len(t)
    zero = np.zeros(T)
    arrs = [np.asarray(a, float) if a is not None else zero
            for a in (theta, dtheta, ddtheta, x, dx, ddx)]
    if any(a.shape != (T,) for a in arrs):
        raise ValueError(f"motion arrays must all have the shape of t, ({T},)")
    th, dth, ddth, _, dX, ddX = arrs
    md = _modes(length, depth, center_z, g, n_modes, center_x)
    wm2 = md.omega ** 2
    forcing = np.outer(dX, wm2 * md.A) + np.outer(dth, wm2 * md.B + g * md.A)
    dphi = _integrate_modes(forcing, dt, md.omega, damping)
    xp, zp = _point(point)
    F = _basis(md, xp, zp)
    xi = xp - length / 2
    phi_t = ddX * (xi - F @ md.A) + ddth * (_psi(md, xp, zp) - F @ md.B) + dphi @ F
    return rho * g * (depth - zp) - rho * g * th * xi - rho * phi_t


# --------------------------------------------------------------------------- a run against it
# The forced-roll check of linear theory (tests/test_sloshing.py; experiments/roll_regularisers.py
# runs it under other solver settings): the bundled still-water scene rolled 1 degree, each
# left-wall probe with a mirror on the far wall.  These take a Config (the package's config and
# scene modules are imported where used: the functions above stay numpy only).

ROLL_CHECK_PROBES = {"P1": (0.0, 0.06), "P2": (0.0, 0.25)}  # the scene's left-wall probes (x, z), m
ROLL_CHECK_MIRRORS = {"P1": "P1R", "P2": "P2R"}  # each one's mirror at x = L (L = 0.92 m)


def roll_check_config(omega, forced, free, overrides=None, *, l0=0.023, dt=1e-3):
    """The forced-roll check's scene, a Config: configs/hydrostatic.toml (the reference tank,
    L = 0.92 m, 0.31 m of water, P1 and P2 on the left wall, 0.2 s relaxed start, 5 ms rows) at
    l0 (m) and dt (s), float64 (cg_tol 1e-8), with mirror probes P1R, P2R on the far wall, rolled
    1 degree about the tank centre at omega (rad/s), ramped in over 0.5 s, for forced s; with
    free > 0 s the roll stops (ramped out) at forced s and the run goes on free s (the end rounded
    to the 5 ms rows).  overrides: further {dotted key: value}, applied last."""
    from . import config

    over = {"motion.kind": "roll", "motion.roll_amplitude": 1.0, "motion.ramp_time": 0.5, "run.progress": False,
            "solver.precision": "float64", "solver.cg_tol": 1e-8, "l0": l0, "solver.dt": dt,
            "motion.frequency": omega, "run.end_time": round((forced + free) / 0.005) * 0.005}
    for i, (p, q) in enumerate(ROLL_CHECK_PROBES.items()):
        over[f"probes.{2 + i}.name"], over[f"probes.{2 + i}.position"] = ROLL_CHECK_MIRRORS[p], [0.92, q[1]]
    if free > 0:
        over["motion.duration"] = forced
    return config.load(config.bundled()["hydrostatic"], {**over, **(overrides or {})})


def odd_part(series, probe):
    """Half the difference of ``probe`` and its mirror (ROLL_CHECK_MIRRORS) in ``series`` ({column:
    (T,) array}), Pa: the part of the wall pressure odd in x - L/2, which is all of linear
    theory's response to roll about the centre and to sway (the hydrostatic mean is even)."""
    return 0.5 * (np.asarray(series[probe]) - np.asarray(series[ROLL_CHECK_MIRRORS[probe]]))


def sampled_point(cfg, point):
    """(x, z), m: where a left-wall probe at height point[-1] of a 2-D Config reads.  It averages
    the particle pressures with the kernel around a point probe.offset l0 inside the wall, and a
    normalised kernel average of a pressure linear in x is the pressure at the weights' centroid
    (1.13 l0 from the wall on the lattice of the check's scene at l0 = 0.023)."""
    from . import kernels, scene

    sites = scene.fluid_sites(cfg)
    s = np.array([cfg.probe.offset * cfg.l0, point[-1]])
    w = kernels.weight_np(np.linalg.norm(sites - s, axis=1), cfg.probe.radius * cfg.l0)
    return float(w @ sites[:, 0] / w.sum()), point[-1]


def _motion_amplitudes(cfg):
    """(roll rad, sway m) of the Config's motion."""
    m = cfg.motion
    return (np.radians(m.roll_amplitude) if m.kind in ("roll", "roll_sway") else 0.0,
            m.sway_amplitude if m.kind in ("sway", "roll_sway") else 0.0)


def steady_phasor(cfg, point):
    """Complex amplitude (Pa) of the steady linear pressure at tank-frame point for the Config's
    harmonic motion (:func:`pressure_harmonic` at the scene's still-water depth, a whole number of
    rows: :func:`mpsjax.scene.still_water_depth`; roll about the tank centre)."""
    from . import scene

    m = cfg.motion
    roll, sway = _motion_amplitudes(cfg)
    _, amp, ph = pressure_harmonic(point, length=cfg.tank.length, depth=scene.still_water_depth(cfg),
                                   omega=m.frequency, roll_amplitude=roll, sway_amplitude=sway,
                                   roll_phase=np.radians(m.roll_phase), sway_phase=np.radians(m.sway_phase),
                                   center_z=cfg.tank.height / 2, rho=cfg.fluid.density, g=cfg.fluid.gravity)
    return amp * np.exp(1j * ph)


def tilt_phasor(cfg, point):
    """Complex amplitude (Pa) of the quasi-static tilt term -rho g theta(t) (x_p - L/2) at
    tank-frame point: what a free surface that stays flat in the inertial frame (never moves)
    gives there."""
    roll, _ = _motion_amplitudes(cfg)
    return (-cfg.fluid.density * cfg.fluid.gravity * roll * (point[0] - cfg.tank.length / 2)
            * np.exp(1j * np.radians(cfg.motion.roll_phase)))


def forced_phasors(cfg, series, w1):
    """{probe: (simulated, theory, tilt)} complex amplitudes (Pa) at the forcing frequency of a
    run of the check's scene (ROLL_CHECK_PROBES): the odd part (:func:`odd_part`) fitted with a
    free mode at w1 (rad/s) over the forced window (after the ramp in, before any ramp out), and
    :func:`steady_phasor` and :func:`tilt_phasor` at the sampled point (:func:`sampled_point`).
    series: {column: (T,) array} of the run's series.csv."""
    from .analysis import phasor

    m, t = cfg.motion, np.asarray(series["time"])
    end = m.duration - m.ramp_time if m.duration > 0 else np.inf
    win = (t > m.ramp_time) & (t < end)
    out = {}
    for p, q in ROLL_CHECK_PROBES.items():
        qs = sampled_point(cfg, q)
        out[p] = (phasor(t[win], odd_part(series, p)[win], m.frequency, [w1]), steady_phasor(cfg, qs),
                  tilt_phasor(cfg, qs))
    return out


def simulated_natural_frequency(cfg, series):
    """The scene's simulated first natural frequency, rad/s: the free oscillation (after the
    roll stops, from 0.3 s on) of the odd part of P1 in a run of the check's scene with free > 0,
    searched within 0.6-1.4 times theory's at the scene's depth."""
    from . import scene
    from .analysis import dominant_frequency

    w1 = natural_frequency(1, cfg.tank.length, scene.still_water_depth(cfg), cfg.fluid.gravity)
    t = np.asarray(series["time"])
    free = t > cfg.motion.duration + 0.3
    return dominant_frequency(t[free], odd_part(series, "P1")[free], lo=0.6 * w1, hi=1.4 * w1)
