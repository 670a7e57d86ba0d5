"""Experiment configuration: TOML schema, defaults, ``--set`` overrides and validation.

A config is a nested dict validated against :data:`SCHEMA` into frozen dataclasses
(:class:`Config`).  Every field has a type, an allowed range or set of choices, a default and
a one-line doc; :func:`schema_markdown` renders the table of docs/config.md (:func:`schema_page`).  Every error
is a :class:`ConfigError` naming the dotted key, the value and what is allowed.

Which numbers are *static* (they change array shapes or control flow and cause a recompile)
and which are *traced* (they may be swept or differentiated) is decided in one place:
:data:`mpsjax.traced.TRACED` (the traced keys and their leaves in Params); everything else is
static (:func:`mpsjax.problem.split` builds the Static from it).
"""
from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from typing import Any

__all__ = ["ConfigError", "Config", "load", "loads", "parse_override", "to_toml", "schema_markdown"]


class ConfigError(ValueError):
    """A bad config value: ``key`` is a dotted path such as ``baffles.0.height``."""

    def __init__(self, key: str, value: Any, allowed: str):
        self.key, self.value, self.allowed = key, value, allowed
        super().__init__(f"{key} = {value!r}: {allowed}")


# --------------------------------------------------------------------------- field specs
@dataclass(frozen=True)
class F:
    """One schema field: kind in {'float', 'int', 'bool', 'str', 'vec' (a point), 'list' (numbers)}."""

    kind: str
    default: Any
    doc: str
    lo: float | None = None  # inclusive lower bound
    hi: float | None = None  # inclusive upper bound
    lo_open: bool = False  # lower bound exclusive
    choices: tuple | None = None
    length: tuple[int, ...] | None = None  # allowed vector lengths
    optional: bool = False  # None (absent) is allowed: the field's doc says what it means


def _num(kind, default, doc, lo=None, hi=None, lo_open=False):
    return F(kind, default, doc, lo=lo, hi=hi, lo_open=lo_open)


SECTIONS: dict[str, dict[str, F]] = {
    "": {
        "dim": F("int", 2, "spatial dimension (2: x-vertical plane; 3: x, y across the width, z vertical)", choices=(2, 3)),
        "l0": _num("float", 0.01, "initial particle spacing, m", lo=0.0, hi=1.0, lo_open=True),
    },
    "tank": {
        "length": _num("float", 0.92, "inner length along x, m", lo=0.0, lo_open=True),
        "width": _num("float", 0.46, "inner width along y (3-D only), m", lo=0.0, lo_open=True),
        "height": _num("float", 0.62, "inner height, m", lo=0.0, lo_open=True),
        "fill_depth": _num("float", 0.31, "still-water depth of the default fill, m (0: no default fill; use [[blocks]])", lo=0.0),
        "closed": F("bool", True, "tank has a lid (a wall at the top)"),
    },
    "fluid": {
        "density": _num("float", 1000.0, "density, kg/m^3", lo=1.0, hi=1e5),
        "viscosity": _num("float", 1.0e-6, "kinematic viscosity, m^2/s", lo=0.0, hi=1.0),
        "gravity": _num("float", 9.81, "gravitational acceleration (downwards along the vertical axis), m/s^2", lo=0.0, hi=100.0),
    },
    "solver": {
        "dt": _num("float", 5e-4, "time step, s (with dt_control = 'cfl': the step of the records and the largest substep)", lo=0.0, hi=0.1, lo_open=True),
        "dt_control": F("str", "fixed", "'fixed': every step is dt; 'cfl': each step of dt is split into k equal substeps, k the smallest whole number with (max|u| + g dt) (dt/k) / l0 <= cfl_target and nu (dt/k) / l0^2 <= 0.2, at most max_substeps (a new k compiles nothing)", choices=("fixed", "cfl")),
        "cfl_target": _num("float", 0.2, "dt_control = 'cfl': the Courant number a substep aims at (below cfl_max, which stays the failure check)", lo=0.0, hi=1.0, lo_open=True),
        "substep_gamma": F("str", "scaled", "dt_control = 'cfl': the source's gamma in a substep of h = dt/k: 'constant' (gamma), or 'scaled' (gamma / k^2, so that the density term gamma (rho/h^2) (n*-n0)/n0 keeps its whole-step size when a step splits)", choices=("constant", "scaled")),
        "max_substeps": _num("int", 4, "dt_control = 'cfl': most substeps per step (the smallest substep is dt / max_substeps)", lo=1, hi=64),
        "gamma": _num("float", 0.01, "weight of the number-density source term (0: pure divergence; 1: original MPS)", lo=0.0, hi=1.0),
        "re_nd": _num("float", 2.1, "kernel radius for number density, gradient, divergence, surface, in l0", lo=1.0, hi=4.0, lo_open=True),
        "re_lap": _num("float", 4.0, "kernel radius for the Laplacian (viscosity, pressure equation), in l0", lo=1.0, hi=6.0, lo_open=True),
        "surface_threshold": _num("float", 0.9, "free surface when |F| > threshold * |F|0", lo=0.0, hi=2.0, lo_open=True),
        "surface_nd_beta": _num("float", 0.90, "number-density test threshold beta: 'n* < beta n0'", lo=0.0, hi=1.0),
        "surface_fluid": F("str", "F_or_nd", "free-surface rule for fluid particles: |F| test only, both tests, or either", choices=("F", "F_and_nd", "F_or_nd")),
        "surface_wall": F("str", "F_or_nd", "free-surface (dry) rule for wall particles: |F| test only, or either test", choices=("F", "F_or_nd")),
        "source": F("str", "mixed", "form of the pressure equation's source: 'mixed' (1 - gamma) (rho/dt) div u* - gamma (rho/dt^2) dn/n0 (dn as density_source says); 'hs' the higher-order source -(rho/(n0 dt)) Dn/Dt (Khayyer & Gotoh 2009); 'hs_ecs' HS with the error-compensating term (Khayyer & Gotoh 2011). gamma and density_source act only with 'mixed'", choices=("mixed", "hs", "hs_ecs")),
        "density_source": F("str", "compression", "number-density part of the source: 'full' n*-n0, 'compression' max(n*-n0, 0), 'interior' full except within re_nd of the surface", choices=("full", "compression", "interior")),
        "cg_tol": _num("float", 1e-8, "relative residual at which CG stops", lo=0.0, hi=0.1, lo_open=True),
        "cg_max_iter": _num("int", 1000, "CG iteration cap (hitting it is a reported failure)", lo=1, hi=100000),
        "cg_warm_start": F("bool", True, "start CG from the last step's pressure (false: from zero)"),
        "cg_preconditioner": F("str", "auto", "CG preconditioner: the diagonal ('jacobi'), a multigrid V-cycle, none, or 'auto': multigrid from 4,000 active particles, else Jacobi", choices=("auto", "jacobi", "multigrid", "none")),
        "precision": F("str", "float64", "floating-point precision: 'float64' or 'float32' throughout, or 'mixed' (positions, velocities, pressure and the clock in float64; the pair geometry, the pair sums and the pressure solve in float32: set cg_tol as for float32, 1e-5 to 1e-6)", choices=("float32", "float64", "mixed")),
        "gradient": F("str", "diff", "pressure-gradient pair term: 'sum' (P_j+P_i), 'min' (P_j-min P), 'diff' (P_j-P_i), 'cmps' (P_i+P_j-Pmin_i-Pmin_j)", choices=("sum", "min", "diff", "cmps")),
        "gradient_correction": F("bool", True, "multiply the gradient by the corrective matrix (exact for linear fields)"),
        "wall_pressure_in_gradient": F("str", "excluded", "wall particles' pressure in the fluid gradient: solved, zero, excluded, or 'repulsive' (solved, pair term max(P_j - P_i, 0))", choices=("solved", "zero", "excluded", "repulsive")),
        "surface_pressure": F("str", "zero", "Dirichlet pressure of free-surface fluid particles, Pa: 'zero', or 'hydrostatic' rho g (l0/2) n_z (n the outward surface normal)", choices=("zero", "hydrostatic")),
        "laplacian": F("str", "standard", "pressure equation's Laplacian: 'standard' 2D/(n0 lambda) sum_j (P_j - P_i) W(r_ij, re_lap), or 'hl', the higher-order Laplacian of Khayyer & Gotoh (2010), weight W'' + (D - 3) W'/r of the same kernel and radius, scaled to be exact for |x|^2 on the lattice, or 'projection', the divergence composed with its adjoint gradient over re_nd (an exact projection; the gradient is then (P_j + P_i), uncorrected, over every neighbour)", choices=("standard", "hl", "projection")),
        "laplacian_empty": F("str", "zero", "pressure Laplacian of a fluid particle whose support the free surface cuts: 'ignore' the empty space, or count it as P = 0 ('zero')", choices=("ignore", "zero")),
        "density_correction": F("str", "velocity", "where the density term's pressure goes: into the velocity and the position ('velocity', one solve) or into the position only ('position', a second solve)", choices=("velocity", "position")),
        "pressure_split": F("str", "none", "solve for P itself ('none') or for P - rho g . r ('hydrostatic'): gravity is then balanced by the exact gradient of the hydrostatic field, and the pressure equation carries only the rest", choices=("none", "hydrostatic")),
        "clamp_negative": F("bool", True, "set negative pressures to zero after the solve"),
        "compressibility": _num("float", 0.0, "alpha, Pa^-1: adds rho*alpha/dt^2 to the diagonal (0: incompressible)", lo=0.0, hi=1e-6),
        "collision": F("bool", True, "collision (anti-penetration) model for close fluid pairs"),
        "collision_stage": F("str", "final", "when the collision model acts: after the explicit part, after the pressure correction, or both", choices=("explicit", "final", "both")),
        "collision_distance": _num("float", 0.8, "Lee collision distance: approaching pairs closer than this exchange momentum, in l0 (collision_model 'lee')", lo=0.0, hi=1.0, lo_open=True),
        "restitution": _num("float", 0.2, "collision restitution coefficient (collision_model 'lee')", lo=0.0, hi=1.0),
        "collision_model": F("str", "dpc", "collision model: 'lee' (Lee et al. 2011, restitution), 'dpc' (dynamic particle collision, Jandaghian et al. 2021; final stage) or 'ds' (dynamic stabilization, Tsuruta, Khayyer & Gotoh 2013; final stage)", choices=("lee", "dpc", "ds")),
        "dpc_lambda": _num("float", 0.1, "DPC background-pressure coefficient lambda: the push on separating pairs, lambda |P_i + P_j| (collision_model 'dpc')", lo=0.0, hi=1.0),
        "dpc_p_min": _num("float", 0.0, "DPC smallest background pressure, Pa (collision_model 'dpc')", lo=0.0, hi=1e6),
        "dpc_distance": _num("float", 0.95, "DPC reach, in l0: pairs closer than this interact, with the kernel weight of this radius (collision_model 'dpc')", lo=0.1, hi=1.0),
        "ds_distance": _num("float", 0.9, "DS reach, in l0: pairs closer than this are pushed back to it within one step (collision_model 'ds')", lo=0.1, hi=1.0),
        "shifting": _num("float", 0.002, "particle-shifting coefficient A: dr = -A l0^2 grad C each step (0 disables)", lo=0.0, hi=1.0),
        "shifting_form": F("str", "sum", "the shifting's concentration gradient: 'sum' (D/n0) sum_j r_ij W / r_ij^2, or 'diff', the gradient of the number density field ((n_j - n_i)/n0 in the pair term)", choices=("sum", "diff")),
        "shifting_max": _num("float", 0.1, "largest shift per step, in l0", lo=0.0, hi=1.0),
        "wall_layers": _num("int", 0, "solid layers solved in the pressure equation (0: as many as re_lap reaches)", lo=0, hi=10),
        "dummy_layers": _num("int", 0, "solid layers outside them, in number density only (0: as many as re_nd reaches)", lo=0, hi=10),
        "neighbor_skin": _num("float", 0.3, "Verlet skin of the neighbour list beyond re_lap, in l0: rebuilt when a particle has moved half of it (0: every step)", lo=0.0, hi=2.0),
        "speed_max": _num("float", 0.0, "a step whose largest fluid speed exceeds this, m/s, is a reported failure (0: 3 sqrt(2 g H) + the walls' largest speed)", lo=0.0, hi=1e4),
        "cfl_max": _num("float", 0.5, "a step with max|u| dt / l0 above this is a reported failure", lo=0.0, hi=10.0, lo_open=True),
    },
    "probe": {
        "radius": _num("float", 2.1, "probe averaging radius, in l0", lo=0.5, hi=6.0),
        "offset": _num("float", 1.0, "sampling point moved this far into the fluid along the wall normal, in l0", lo=0.0, hi=5.0),
        "particles": F("str", "fluid", "particles averaged: 'fluid' or 'fluid_wall' (fluid and wet wall particles)", choices=("fluid", "fluid_wall")),
        "radius_m": F("float", None, "averaging radius in metres, fixed at every l0 (unset: radius times l0, a footprint that shrinks with l0; a convergence study fixes it); at least l0 / 2", lo=0.0, hi=1.0, lo_open=True, optional=True),
        "offset_m": F("float", None, "sampling point's distance from the wall in metres, fixed at every l0 (unset: offset times l0)", lo=0.0, hi=1.0, optional=True),
    },
    "motion": {
        "kind": F("str", "none", "prescribed tank motion: roll theta0 sin(omega t + phase) about motion.center, sway x0 sin(omega t + phase) along x, roll_sway both", choices=("none", "roll", "sway", "roll_sway")),
        "roll_amplitude": _num("float", 0.0, "roll amplitude theta0, degrees (positive roll lifts the wall at x = L)", lo=0.0, hi=45.0),
        "sway_amplitude": _num("float", 0.0, "sway amplitude x0, m", lo=0.0, hi=10.0),
        "frequency": _num("float", 0.0, "angular frequency omega of roll and sway, rad/s", lo=0.0, hi=1000.0),
        "roll_phase": _num("float", 0.0, "roll phase, degrees", lo=-360.0, hi=360.0),
        "sway_phase": _num("float", 0.0, "sway phase, degrees", lo=-360.0, hi=360.0),
        "center": F("vec", None, "roll centre, tank frame, m ([x, z] or [x, y, z]; a 2-D value sits at mid-width in 3-D); unset: the tank's centre", length=(2, 3), optional=True),
        "ramp_time": _num("float", 0.0, "smooth (cosine) ramp of the amplitude from 0 over this time, s (0: impulsive start)", lo=0.0, hi=1e4),
        "duration": _num("float", 0.0, "motion stops at this time, s, ramped down over ramp_time (0: never; then free oscillation)", lo=0.0, hi=1e4),
    },
    "run": {
        "end_time": _num("float", 1.0, "simulated time, s", lo=0.0, hi=1e4, lo_open=True),
        "output_interval": _num("float", 0.005, "series row interval, s: each row is the mean of the per-step values over it (box filter)", lo=0.0, hi=100.0, lo_open=True),
        "settle_time": _num("float", 0.0, "relaxed start: damped steps before t = 0 (not in the series), s", lo=0.0, hi=100.0),
        "settle_damping": _num("float", 0.02, "fraction of fluid velocity removed per settle step", lo=0.0, hi=1.0),
        "chunk_steps": _num("int", 0, "steps per compiled chunk between host checks (0: about 100, a whole number of output intervals)", lo=0, hi=100000),
        "progress": F("bool", True, "progress bar on stderr"),
        "peak_after": _num("float", 0.0, "reported peaks (summary.json) are over t >= this, s (e.g. to leave out an impulsive start)", lo=0.0, hi=1e4),
        "snapshot_times": F("list", (), "times of particle snapshots (ParaView .vtp, indexed by snapshots.pvd), s, each at the nearest output-interval boundary"),
        "snapshot_interval": _num("float", 0.0, "a snapshot every this many seconds as well, s (0: none)", lo=0.0, hi=1e4),
        "checkpoint_every": _num("float", 0.0, "simulated time between checkpoints for --resume, s, at the next chunk boundary (0: every 100 output intervals); one at the end", lo=0.0, hi=1e4),
        "checkpoint_wall": _num("float", 0.0, "also a checkpoint at the next chunk boundary after this much wall time since the last, s (0: off)", lo=0.0, hi=1e6),
        "checkpoint_keep": _num("int", 3, "checkpoints kept (older ones are deleted; 0: no checkpoints, so no --resume)", lo=0, hi=1000),
        "seed": _num("int", 0, "realisation: a seed > 0 jitters the initial fluid lattice by run.jitter l0 per coordinate, reproducibly; 0: the plain lattice", lo=0, hi=16777215),
        "jitter": _num("float", 1e-3, "amplitude of the seeded lattice jitter (run.seed > 0), in l0", lo=0.0, hi=0.1),
        "memory_limit": _num("float", 0.0, "memory the run may use, GB: a larger estimated working set is refused before compiling (0: the free device or host memory)", lo=0.0, hi=1e6),
    },
}

TABLES: dict[str, dict[str, F]] = {
    "blocks": {
        "lower": F("vec", None, "lower corner of a fluid box, tank frame, m ([x, z] or [x, y, z]; in 3-D a 2-D box spans the whole width)", length=(2, 3)),
        "upper": F("vec", None, "upper corner of the box, m; the box is filled on the l0 lattice", length=(2, 3)),
    },
    "baffles": {
        "x_start": _num("float", 0.0, "x of the plate's left end, m (0: attached to the left wall)", lo=0.0),
        "length": _num("float", 0.3, "plate length along x, m", lo=0.0, lo_open=True),
        "thickness": _num("float", 0.014, "plate thickness, m (particle layers: round(thickness / l0), at least 1)", lo=0.0, lo_open=True),
        "height": _num("float", None, "height of the plate's mid-plane above the bottom, m", lo=0.0, lo_open=True),
    },
    "probes": {
        "name": F("str", None, "column name in series.csv"),
        "position": F("vec", None, "point on a wall face, tank frame, m ([x, z] or [x, y, z]; in 3-D a 2-D point sits at mid-width)", length=(2, 3)),
    },
    "gauges": {
        "name": F("str", None, "column name in series.csv (water level, m)"),
        "x": _num("float", None, "x of the gauge, m", lo=0.0),
    },
}


# --------------------------------------------------------------------------- dataclasses
def _dc(name: str, spec: dict[str, F]):
    ns = {"__annotations__": {k: Any for k in spec}}
    for k, f in spec.items():
        ns[k] = field(default=f.default)
    return dataclass(frozen=True)(type(name, (), ns))


Tank = _dc("Tank", SECTIONS["tank"])
Fluid = _dc("Fluid", SECTIONS["fluid"])
Solver = _dc("Solver", SECTIONS["solver"])
ProbeOptions = _dc("ProbeOptions", SECTIONS["probe"])
class Motion(_dc("Motion", SECTIONS["motion"])):
    """The [motion] section, with the amplitudes in effect for its kind."""

    @property
    def roll(self) -> float:
        """The roll amplitude in effect, rad: motion.roll_amplitude for 'roll' and 'roll_sway', else 0."""
        return math.radians(self.roll_amplitude) if self.kind in ("roll", "roll_sway") else 0.0

    @property
    def sway(self) -> float:
        """The sway amplitude in effect, m: motion.sway_amplitude for 'sway' and 'roll_sway', else 0."""
        return self.sway_amplitude if self.kind in ("sway", "roll_sway") else 0.0


Run = _dc("Run", SECTIONS["run"])
Block = _dc("Block", TABLES["blocks"])
Baffle = _dc("Baffle", TABLES["baffles"])
Probe = _dc("Probe", TABLES["probes"])
Gauge = _dc("Gauge", TABLES["gauges"])

_SECTION_CLS = {"tank": Tank, "fluid": Fluid, "solver": Solver, "probe": ProbeOptions, "motion": Motion, "run": Run}
_TABLE_CLS = {"blocks": Block, "baffles": Baffle, "probes": Probe, "gauges": Gauge}


@dataclass(frozen=True)
class Config:
    """A validated experiment. Lengths in metres, times in seconds (see :func:`schema_markdown`)."""

    dim: int = 2
    l0: float = 0.01
    tank: Any = field(default_factory=Tank)
    fluid: Any = field(default_factory=Fluid)
    solver: Any = field(default_factory=Solver)
    probe: Any = field(default_factory=ProbeOptions)
    motion: Any = field(default_factory=Motion)
    run: Any = field(default_factory=Run)
    blocks: tuple = ()
    baffles: tuple = ()
    probes: tuple = ()
    gauges: tuple = ()

    def with_overrides(self, overrides: dict[str, Any]) -> "Config":
        """Return the config with dotted-path overrides applied and re-validated."""
        return from_dict(_set_all(to_dict(self), overrides))


# --------------------------------------------------------------------------- value checks
def _describe(f: F) -> str:
    if f.choices is not None:
        return "must be one of " + ", ".join(repr(c) for c in f.choices)
    if f.kind == "bool":
        return "must be true or false"
    if f.kind == "str":
        return "must be a non-empty string"
    if f.kind == "list":
        return "must be a list of numbers >= 0"
    if f.kind == "vec":
        return f"must be a list of {' or '.join(map(str, f.length))} numbers"
    what = "an integer" if f.kind == "int" else "a number"
    parts = []
    if f.lo is not None:
        parts.append(f"{'>' if f.lo_open else '>='} {f.lo:g}")
    if f.hi is not None:
        parts.append(f"<= {f.hi:g}")
    return f"must be {what}" + (" " + " and ".join(parts) if parts else "")


def _is_num(v) -> bool:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    # an int beyond float range (TOML ints are unbounded) would overflow float(v) later
    return abs(v) <= _FLOAT_MAX if isinstance(v, int) else math.isfinite(v)


_FLOAT_MAX = 1.7976931348623157e308


def _check(key: str, f: F, v: Any) -> Any:
    bad = ConfigError(key, v, _describe(f))
    if v is None and f.optional:
        return None
    if v is None:
        raise ConfigError(key, v, "is required: " + _describe(f)[5:])
    if f.kind == "bool":
        if not isinstance(v, bool):
            raise bad
        return v
    if f.kind == "str":
        if not isinstance(v, str) or not v or (f.choices and v not in f.choices):
            raise bad
        return v
    if f.kind in ("int", "float"):
        if not _is_num(v) or (f.kind == "int" and not (isinstance(v, int) or float(v).is_integer())):
            raise bad
        v = int(v) if f.kind == "int" else float(v)
        if f.choices is not None and v not in f.choices:
            raise bad
        if f.lo is not None and (v < f.lo or (f.lo_open and v == f.lo)):
            raise bad
        if f.hi is not None and v > f.hi:
            raise bad
        return v
    if f.kind == "list":
        if not isinstance(v, (list, tuple)) or not all(_is_num(x) and x >= 0 for x in v):
            raise bad
        return tuple(sorted(float(x) for x in v))
    if f.kind == "vec":
        if not isinstance(v, (list, tuple)) or len(v) not in f.length or not all(_is_num(x) for x in v):
            raise bad
        return tuple(float(x) for x in v)
    raise AssertionError(f.kind)


def _unknown(key: str, name: str, valid) -> ConfigError:
    close = difflib.get_close_matches(name, list(valid), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return ConfigError(key, name, "unknown key" + hint + "; allowed: " + ", ".join(sorted(valid)))


def _build_section(prefix: str, spec: dict[str, F], cls, raw: Any, required_default_none: bool):
    if not isinstance(raw, dict):
        raise ConfigError(prefix, raw, "must be a table")
    for k in raw:
        if k not in spec:
            raise _unknown(f"{prefix}.{k}", k, spec)
    vals = {}
    for k, f in spec.items():
        v = raw.get(k, f.default)
        if v is None and not required_default_none:
            vals[k] = None
            continue
        vals[k] = _check(f"{prefix}.{k}", f, v)
    return cls(**vals)


def from_dict(d: dict) -> Config:
    """Validate a nested dict (as read from TOML) into a :class:`Config`."""
    if not isinstance(d, dict):
        raise ConfigError("<root>", d, "must be a table")
    top = SECTIONS[""]
    valid = set(top) | set(_SECTION_CLS) | set(_TABLE_CLS)
    for k in d:
        if k not in valid:
            raise _unknown(k, k, valid)
    kw: dict[str, Any] = {k: _check(k, f, d.get(k, f.default)) for k, f in top.items()}
    for name, cls in _SECTION_CLS.items():
        kw[name] = _build_section(name, SECTIONS[name], cls, d.get(name, {}), True)
    for name, cls in _TABLE_CLS.items():
        raw = d.get(name, [])
        if not isinstance(raw, list) or not all(isinstance(t, dict) for t in raw):
            raise ConfigError(name, raw, f"must be an array of tables ([[{name}]])")
        items = []
        for i, t in enumerate(raw):
            spec = TABLES[name]
            for k in t:
                if k not in spec:
                    raise _unknown(f"{name}.{i}.{k}", k, spec)
            vals = {}
            for k, f in spec.items():
                v = t.get(k, f.default)
                vals[k] = _check(f"{name}.{i}.{k}", f, v)
            items.append(cls(**vals))
        kw[name] = tuple(items)
    cfg = _lift_to_3d(Config(**kw))
    _check_consistency(cfg)
    return cfg


def _lift_to_3d(c: Config) -> Config:
    """In 3-D, 2-D ([x, z]) positions from a 2-D file: probes and the roll centre are placed at
    mid-width, fluid blocks span the whole width.  So ``--set dim=3`` runs a 2-D file in 3-D."""
    if c.dim != 3:
        return c
    B = c.tank.width

    def lift(v, y):
        return (v[0], y, v[1]) if v is not None and len(v) == 2 else v

    probes = tuple(replace(p, position=lift(p.position, B / 2)) for p in c.probes)
    blocks = tuple(replace(b, lower=lift(b.lower, 0.0), upper=lift(b.upper, B)) for b in c.blocks)
    motion = replace(c.motion, center=lift(c.motion.center, B / 2))
    return replace(c, probes=probes, blocks=blocks, motion=motion)


def _check_consistency(c: Config) -> None:
    """Cross-field checks: geometry inside the tank, probes on walls, resolution, time step."""
    t, l0, D = c.tank, c.l0, c.dim
    if t.fill_depth > t.height:
        raise ConfigError("tank.fill_depth", t.fill_depth, f"must be <= tank.height = {t.height:g}")
    dims = {"length": t.length, "height": t.height} | ({"width": t.width} if D == 3 else {})
    for k, v in dims.items():
        if v < 4 * l0:
            raise ConfigError(f"tank.{k}", v, f"must be at least 4 * l0 = {4 * l0:g} (l0 too coarse for the tank)")
        if v / l0 > 5000:
            raise ConfigError("l0", l0, f"gives {v / l0:.0f} particles along tank.{k}; allowed at most 5000")
    if t.fill_depth == 0 and not c.blocks:
        raise ConfigError("tank.fill_depth", 0.0, "is 0 and no [[blocks]] are given: the scene would hold no fluid")
    s = c.solver
    if s.re_lap < s.re_nd:
        raise ConfigError("solver.re_lap", s.re_lap, f"must be >= solver.re_nd = {s.re_nd:g}")
    final_only = {"dpc": "it reads the solved pressure", "ds": "it acts on the corrected positions"}
    if s.collision_model in final_only and s.collision and s.collision_stage != "final":
        raise ConfigError("solver.collision_stage", s.collision_stage, f"must be 'final' with solver.collision_model = "
                          f"'{s.collision_model}' ({final_only[s.collision_model]})")
    if s.laplacian == "projection" and s.cg_preconditioner == "multigrid":
        raise ConfigError("solver.cg_preconditioner", s.cg_preconditioner, "must be 'jacobi', 'none' or 'auto' with "
                          "solver.laplacian = 'projection' (its operator has no assembled matrix for the multigrid)")
    if s.density_correction == "position":
        if s.source != "mixed":
            raise ConfigError("solver.density_correction", s.density_correction, "'position' needs solver.source = "
                              f"'mixed' (the density term it moves is the mixed source's), not '{s.source}'")
        if s.laplacian == "projection" or s.pressure_split != "none":
            raise ConfigError("solver.density_correction", s.density_correction, "'position' is built for the standard "
                              "and 'hl' Laplacians with solver.pressure_split = 'none' only")
    if s.dt_control == "cfl" and s.cfl_target >= s.cfl_max:
        raise ConfigError("solver.cfl_target", s.cfl_target, f"must be < solver.cfl_max = {s.cfl_max:g} (the failure check)")
    _check_motion(c)
    g = c.fluid.gravity
    wall_speed = _wall_speed(c)
    if g > 0 or wall_speed > 0:
        # expected speed: free fall over the tank height (dam break / sloshing bound) plus the
        # largest speed of a wall point under the prescribed motion
        v = math.sqrt(2 * g * t.height) + wall_speed
        bound = 1.0 * l0 / v
        k = s.max_substeps if s.dt_control == "cfl" else 1  # the smallest substep is dt / k
        if s.dt / k > bound:
            what = (f"solver.max_substeps ({k}) * " if k > 1 else "") + "l0 / (sqrt(2 g H) + largest wall speed"
            raise ConfigError("solver.dt", s.dt, f"must be <= {what} {wall_speed:.3g} m/s) = {k * bound:.3g} s (CFL 1 at the "
                                                 f"free-fall speed over the tank height{', for the smallest substep' if k > 1 else ''})")
    if c.run.output_interval < s.dt:
        raise ConfigError("run.output_interval", c.run.output_interval, f"must be >= solver.dt = {s.dt:g}")
    last_row = c.run.end_time - min(c.run.output_interval, c.run.end_time) / 2  # mid-time of the last series row
    if c.run.peak_after > last_row + 1e-12:
        raise ConfigError("run.peak_after", c.run.peak_after,
                          f"must be <= run.end_time - run.output_interval / 2 = {last_row:g} s: the peak window "
                          "[run.peak_after, run.end_time] would hold no output interval (peaks of nothing)")
    ext = [t.length] + ([t.width] if D == 3 else []) + [t.height]
    inside = "must lie inside the tank: " + " x ".join(f"[0, {e:g}]" for e in ext)
    for i, b in enumerate(c.blocks):
        for k in ("lower", "upper"):
            v = getattr(b, k)
            if len(v) != D:
                raise ConfigError(f"blocks.{i}.{k}", list(v), f"must have {D} coordinates in {D}-D")
            if any(p < -1e-12 or p > e + 1e-12 for p, e in zip(v, ext)):
                raise ConfigError(f"blocks.{i}.{k}", list(v), inside)
        if any(u - lo_ < l0 for lo_, u in zip(b.lower, b.upper)):
            raise ConfigError(f"blocks.{i}.upper", list(b.upper), f"must exceed blocks.{i}.lower by at least l0 = {l0:g} on every axis")
    for i, b in enumerate(c.baffles):
        if b.x_start + b.length > t.length + 1e-12:
            raise ConfigError(f"baffles.{i}.length", b.length, f"x_start + length must be <= tank.length = {t.length:g}")
        if b.thickness > b.length:
            raise ConfigError(f"baffles.{i}.thickness", b.thickness, f"must be <= the plate length {b.length:g}")
        if b.thickness < 0.5 * l0:
            raise ConfigError(f"baffles.{i}.thickness", b.thickness, f"must be >= l0 / 2 = {l0 / 2:g} (one particle layer)")
        if b.height - b.thickness / 2 < l0 or b.height + b.thickness / 2 > t.height - l0:
            raise ConfigError(f"baffles.{i}.height", b.height,
                              f"plate must clear the bottom and top by l0: {l0 + b.thickness / 2:g} <= height <= {t.height - l0 - b.thickness / 2:g}")
    names = set()
    for kind, items in (("probes", c.probes), ("gauges", c.gauges)):
        for i, p in enumerate(items):
            if p.name in names or p.name in ("time", "front_x"):
                raise ConfigError(f"{kind}.{i}.name", p.name, "must be unique and not 'time' or 'front_x'")
            names.add(p.name)
    if c.probe.radius_m is not None and c.probe.radius_m < 0.5 * l0:
        raise ConfigError("probe.radius_m", c.probe.radius_m, f"must be >= l0 / 2 = {l0 / 2:g} m (or unset: probe.radius "
                                                              "times l0), so that a probe in the fluid averages a particle")
    for i, p in enumerate(c.probes):
        _check_probe(c, i, p.position)
    for i, g_ in enumerate(c.gauges):
        if g_.x > t.length:
            raise ConfigError(f"gauges.{i}.x", g_.x, f"must be <= tank.length = {t.length:g}")


def motion_center(c: Config) -> tuple:
    """The roll centre, tank frame, m: motion.center or the tank's geometric centre."""
    if c.motion.center is not None:
        return tuple(c.motion.center)
    t = c.tank
    return (t.length / 2, t.width / 2, t.height / 2) if c.dim == 3 else (t.length / 2, t.height / 2)


def _wall_speed(c: Config) -> float:
    """Largest speed of a tank point under the motion (ignoring the ramp), m/s."""
    m = c.motion
    if m.kind == "none":
        return 0.0
    roll, sway = m.roll, m.sway
    cx, cz = motion_center(c)[0], motion_center(c)[-1]
    t = c.tank
    radius = max(math.hypot(x - cx, z - cz) for x in (0.0, t.length) for z in (0.0, t.height))
    return m.frequency * (roll * radius + sway)


def _check_motion(c: Config) -> None:
    m = c.motion
    if m.kind == "none":
        return
    if m.frequency <= 0:
        raise ConfigError("motion.frequency", m.frequency, f"must be > 0 rad/s for motion.kind = {m.kind!r}")
    if m.kind in ("roll", "roll_sway") and m.roll_amplitude <= 0:
        raise ConfigError("motion.roll_amplitude", m.roll_amplitude, f"must be > 0 degrees for motion.kind = {m.kind!r}")
    if m.kind in ("sway", "roll_sway") and m.sway_amplitude <= 0:
        raise ConfigError("motion.sway_amplitude", m.sway_amplitude, f"must be > 0 m for motion.kind = {m.kind!r}")
    if m.center is not None and len(m.center) != c.dim:
        raise ConfigError("motion.center", list(m.center), f"must have {c.dim} coordinates in {c.dim}-D")
    if m.duration > 0 and m.duration < 2 * m.ramp_time:
        raise ConfigError("motion.duration", m.duration, f"must be 0 (never stop) or >= 2 * motion.ramp_time = {2 * m.ramp_time:g} s")


def _check_probe(c: Config, i: int, pos) -> None:
    t, D = c.tank, c.dim
    key = f"probes.{i}.position"
    if len(pos) != D:
        raise ConfigError(key, list(pos), f"must have {D} coordinates in {D}-D")
    ext = [t.length] + ([t.width] if D == 3 else []) + [t.height]
    tol = 1e-9
    if any(p < -tol or p > e + tol for p, e in zip(pos, ext)):
        raise ConfigError(key, list(pos), "must lie inside the tank: " + " x ".join(f"[0, {e:g}]" for e in ext))
    on_wall = any(abs(p) < tol or abs(p - e) < tol for p, e in zip(pos, ext))
    if not on_wall:
        raise ConfigError(key, list(pos), "must lie on a wall face (one coordinate 0 or the tank's extent)")


# --------------------------------------------------------------------------- loading
def loads(text: str, overrides: dict[str, Any] | None = None, source: str = "<string>") -> Config:
    """Parse TOML text, apply dotted overrides, validate."""
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(source, "<file>", f"is not valid TOML: {e}") from None
    return from_dict(_set_all(d, overrides or {}))


def bundled() -> dict[str, str]:
    """The configs shipped with the package: {name: path} (``hydrostatic``, ``study_case1``, ...),
    from the installed ``mpsjax.configs`` (the repository's configs/ folder)."""
    import importlib.resources
    import os

    try:
        root = importlib.resources.files("mpsjax.configs")
        names = {p.name for p in root.iterdir() if p.name.endswith(".toml")}
        found = {n[:-5]: str(root / n) for n in names}
    except (ModuleNotFoundError, TypeError, FileNotFoundError, NotADirectoryError):
        found = {}
    here = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs")
    if not found and os.path.isdir(here):  # a source checkout that is not installed
        found = {n[:-5]: os.path.join(here, n) for n in os.listdir(here) if n.endswith(".toml")}
    return dict(sorted(found.items()))


def resolve_path(path: str) -> str:
    """``path`` itself when it exists, else the bundled config of that name (``hydrostatic`` or
    ``hydrostatic.toml``); ConfigError naming CONFIG and listing the bundled names otherwise."""
    import os

    if os.path.exists(path):
        return path
    name = os.path.basename(path).removesuffix(".toml")
    found = bundled()
    if os.sep not in path and name in found:
        return found[name]
    raise ConfigError("CONFIG", str(path), "cannot be read: no such file" + (f" (nor a bundled config: {', '.join(found)})" if found else ""))


def load(path: str, overrides: dict[str, Any] | None = None) -> Config:
    """Read and validate a TOML config file (a path, or the name of a bundled config: :func:`bundled`)."""
    path = resolve_path(str(path))
    try:
        with open(path, "rb") as fh:
            text = fh.read().decode("utf-8")
    except OSError as e:
        raise ConfigError("CONFIG", str(path), f"cannot be read: {e.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError("CONFIG", str(path), "must be UTF-8 text") from None
    return loads(text, overrides, source=str(path))


def parse_override(item: str) -> tuple[str, Any]:
    """``'solver.dt=1e-4'`` -> ``('solver.dt', 0.0001)``; VALUE is a TOML value (bare words are strings)."""
    if "=" not in item:
        raise ConfigError("--set", item, "must be KEY=VALUE with KEY a dotted path and VALUE a TOML value")
    key, text = item.split("=", 1)
    key = key.strip()
    if not key:
        raise ConfigError("--set", item, "must be KEY=VALUE with a non-empty KEY")
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text.strip()  # bare word: a string, e.g. --set solver.precision=float32
    return key, value


def _set_all(d: dict, overrides: dict[str, Any]) -> dict:
    import copy

    d = copy.deepcopy(d)
    for key, value in overrides.items():
        _set(d, key, value)
    return d


def _set(d: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    cur: Any = d
    path = []
    for n, p in enumerate(parts[:-1]):
        path.append(p)
        here = ".".join(path)
        if isinstance(cur, list):
            if not p.isdigit() or int(p) > len(cur):
                raise ConfigError(here, p, f"index must be an integer 0..{len(cur)} (len(list) appends a new entry)")
            if int(p) == len(cur):
                cur.append({})
            cur = cur[int(p)]
            continue
        if not isinstance(cur, dict):
            raise ConfigError(here, p, "has no sub-keys")
        if p not in cur:
            if n == 0 and p in _TABLE_CLS:
                cur[p] = []
            elif n == 0 and p in _SECTION_CLS:
                cur[p] = {}
            else:
                valid = (set(SECTIONS[""]) | set(_SECTION_CLS) | set(_TABLE_CLS)) if n == 0 else set()
                raise _unknown(here, p, valid or {"<existing keys>"})
        cur = cur[p]
    last = parts[-1]
    if isinstance(cur, list):
        raise ConfigError(key, value, "is a list of tables: set one field, e.g. " + key + ".0.<field>")
    if not isinstance(cur, dict):
        raise ConfigError(key, value, "has no sub-keys")
    cur[last] = value


def to_dict(c: Config) -> dict:
    """A plain nested dict (TOML-able) of every resolved field."""
    out: dict[str, Any] = {"dim": c.dim, "l0": c.l0}
    for name in _SECTION_CLS:
        sec = getattr(c, name)
        out[name] = {f.name: (list(v) if isinstance(v, tuple) else v) for f in fields(sec)
                     if (v := getattr(sec, f.name)) is not None}
    for name in _TABLE_CLS:
        out[name] = [{f.name: (list(v) if isinstance(v, tuple) else v) for f in fields(t)
                      if (v := getattr(t, f.name)) is not None} for t in getattr(c, name)]
    return out


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(type(v))


def to_toml(c: Config) -> str:
    """The resolved config as TOML text; ``loads(to_toml(c)) == c``."""
    d = to_dict(c)
    lines = ["# resolved mpsjax config (every field, defaults filled in)",
             f"dim = {d['dim']}", f"l0 = {_toml_value(d['l0'])}", ""]
    for name in _SECTION_CLS:
        lines.append(f"[{name}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in d[name].items()]
        lines.append("")
    for name in _TABLE_CLS:
        for t in d[name]:
            lines.append(f"[[{name}]]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in t.items()]
            lines.append("")
    return "\n".join(lines)


def defaults(*keys: str) -> dict[str, Any]:
    """The schema defaults of dotted top-level or section keys (``"solver.gradient"``), as an
    override dict for :func:`load`."""
    out = {}
    for key in keys:
        sec, _, name = key.rpartition(".")
        spec = SECTIONS.get(sec)
        if spec is None or name not in spec:
            raise KeyError(f"{key}: not a schema field of a section")
        out[key] = spec[name].default
    return out


# the formulation, as the package defaults it: the pressure-gradient form and the collision model.
# The study configs override them with the study's form ((P_j + P_i), uncorrected, Lee's collision),
# and the benchmarks, the stability map and the design tests pin them back with this.
GRADIENT_FORM_KEYS = ("solver.gradient", "solver.gradient_correction", "solver.wall_pressure_in_gradient",
                      "solver.collision_model")
DEFAULT_GRADIENT_FORM = defaults(*GRADIENT_FORM_KEYS)


def schema_markdown() -> str:
    """The schema as a Markdown table (key, default, allowed, meaning)."""
    rows = ["| key | default | allowed | meaning |", "| --- | --- | --- | --- |"]
    for sec, spec in list(SECTIONS.items()) + [(f"{k}.N", v) for k, v in TABLES.items()]:
        for k, f in spec.items():
            key = f"{sec}.{k}" if sec else k
            rows.append(f"| `{key}` | {('unset' if f.optional else 'required') if f.default is None else _toml_value(f.default)} | "
                        f"{_describe(f).removeprefix('must be ')} | {f.doc} |")
    return "\n".join(rows)


_PAGE_INTRO = """\
Lengths in m, times in s, SI throughout. Axes: x along the tank, the last axis vertical (`[x, z]`
in 2-D, `[x, y, z]` in 3-D). The tank's inner box is [0, L] x [0, H] (and [0, B] across in 3-D);
the bottom is at z = 0 and the left wall at x = 0.

A baffle's `height` is the height of the plate's **mid-plane** above the bottom. The default plate
is attached to the left wall (`x_start = 0`); a plate centred in the tank is one line away
(`x_start = 0.31` for a 0.3 m plate in the 0.92 m tank). `[[blocks]]` replace the default fill
(`tank.fill_depth`) with boxes of fluid.

A config is a TOML file. On the command line, `--set KEY=VALUE` overrides one key (a dotted key
as in the table, with an index for a list entry: `baffles.0.height`; an index equal to the list's
length appends an entry). A bad value or an unknown key stops the run before anything is computed
(exit code 2), naming the key, the value and what is allowed."""

_PAGE_CHECKS = """\
Cross-field checks (each failure is exit code 2, naming the key): the fill is not deeper than the
tank, and there is some fluid (a fill or `[[blocks]]`); every tank extent is at least 4 l0 and at
most 5000 l0; blocks and baffles lie inside the tank, a block is at least l0 on every axis, and a
baffle is thinner than it is long, at least l0/2 thick and clears the bottom and the lid by l0;
probes lie on a wall face and have as many coordinates as `dim`, gauges lie inside the tank, and
probe and gauge names are unique (and not `time` or `front_x`); `solver.dt` is at most
l0 / (sqrt(2 g H) + the walls' largest speed) (CFL 1 at the free-fall speed over the tank height;
with `dt_control = "cfl"` the smallest substep, dt / max_substeps, is); `cfl_target < cfl_max`;
`re_lap >= re_nd`; `collision_model = "dpc"` or `"ds"` acts only at `collision_stage = "final"`; `output_interval >= dt`; `run.peak_after` leaves at least one output interval
in the peak window."""

_PAGE_STATIC = """\
Static and traced keys: `dim`, `l0`, every size (they fix the particle count), the solver's
discrete choices, `solver.dt`, the CG tolerance and cap, the precision and the neighbour capacity
are static: each value is one compilation. `fluid.density`, `fluid.viscosity`, `fluid.gravity`,
`solver.gamma`, `solver.compressibility` (and the relaxed start's damping) are traced leaves of
`Params`, and so are the motion's amplitudes, frequency, phases, ramp, duration and centre and the
baffles' `x_start`, `length` and `height`: one compilation serves every value, and `vmap`, `jvp`
and `grad` act on them. `run.seed` (the realisation) is traced too, so that one batch holds
several realisations; its derivative is zero. Only `motion.kind` of the motion is static. The traced keys are the ones
`mpsjax sweep`, `grad` and `optimize` accept; a static key given to them is refused with exit
code 2, naming it. One table decides which keys are traced: `TRACED` in `mpsjax/traced.py` (also
`mpsjax.TRACED`)."""


def _escape_cell_pipes(line: str) -> str:
    """Escape the ``|`` inside a table row's cells (``|F|``, ``max|u|``) so that Markdown does not
    split the cell there; a cell separator has a space (or the line's end) on both sides."""
    import re

    return re.sub(r"(?<=\S)\||\|(?=\S)", r"\\|", line)


def schema_page() -> str:
    """The config reference page, docs/config.md: the conventions, the table of
    :func:`schema_markdown`, the cross-field checks and which keys are static or traced.
    ``python -m mpsjax.config > docs/config.md`` regenerates it (tests/test_config.py checks it)."""
    table = "\n".join(_escape_cell_pipes(line) for line in schema_markdown().splitlines())
    return "\n\n".join([
        "# Config schema",
        "<!-- Generated by `python -m mpsjax.config > docs/config.md` from mpsjax/config.py; "
        "do not edit by hand. -->",
        _PAGE_INTRO, table, _PAGE_CHECKS, _PAGE_STATIC]) + "\n"


def main() -> None:
    """``python -m mpsjax.config``: print the config reference page (docs/config.md)."""
    import sys

    sys.stdout.write(schema_page())


if __name__ == "__main__":
    main()
