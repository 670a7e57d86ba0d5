"""Peer benchmark: the WCSPH solver jax-sph 0.1.0 on mpsjax's scenes.

Run with the peer venv's python (built by experiments/peers/setup_jaxsph.sh), from the repo root:

    experiments/peers/.venv/bin/python experiments/peers/jaxsph_bench.py            # everything
    experiments/peers/.venv/bin/python experiments/peers/jaxsph_bench.py --estimate # a few steps per case

The cases are built in jax-sph itself: ``Tank`` below is a ``jax_sph.case_setup.SimulationSetup``
written after jax-sph's own dam-break case (``cases/db.py`` at tag v0.1.0 of github.com/tumaer/jax-sph;
the PyPI wheel ships only the library, not ``cases/``), in SI units instead of db.yaml's
non-dimensional ones. Solver settings are db.yaml's: standard WCSPH ("SPH"), quintic spline kernel
(h = dx, cutoff 3 dx), Tait EoS with gamma = 1 and no background pressure, density evolution,
Adami et al. (2012) generalised wall BC (``is_bc_trick``) on 3 layers of wall particles, no-slip,
artificial viscosity alpha = 0.1, float64, semi-implicit Euler (``jax_sph.integrator.si_euler``).
The time step is jax-sph's own rule (``SimulationSetup.initialize``):
dt = min(cfl h/(c_ref + u_ref), cfl h^2 rho/eta, cfl sqrt(h/g)), cfl = 0.25, c_ref = 10 u_ref,
with u_ref = sqrt(2 g H) as db.yaml does (u_ref = sqrt(2) for g = H = 1 there); db.yaml's
hand-set dt = 3e-4 is left out (it is 0.94x the rule's value at its dx).
The stepping loop is jax-sph's own (``jax_sph.simulate.simulate``): one jitted ``advance`` call
per step from Python, the neighbour list re-allocated when its buffer overflows.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import importlib.util
import inspect
import io
import math
import os
import pathlib
import sys
import time
import warnings


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--estimate", action="store_true", help="a few timed steps per case, no files")
    ap.add_argument("--acc-n", type=int, default=60, help="accuracy resolution, cells per column width")
    ap.add_argument("--T-end", type=float, default=2.55)
    ap.add_argument("--scale-n", type=int, nargs="*", default=[40, 100, 140])
    ap.add_argument("--still-dx", type=float, nargs="*", default=[0.007, 0.0064])
    ap.add_argument("--skip-acc", action="store_true")
    ap.add_argument("--chunk", type=int, default=25, help="timing rows: warm-up steps = chunk, then 7 chunks")
    ap.add_argument("--csv", default=None, help="write rows here instead of results/peers/jaxsph.csv")
    ap.add_argument("--merge", nargs="+", default=None,
                    help="only merge these row CSVs (e.g. from separate --csv runs) into jaxsph.csv")
    return ap


if __name__ == "__main__":  # the options first: --help answers in any environment, jax-sph or not
    ARGS = parser().parse_args()

# jax_md's cell list scatters int64 into int32 under x64 (a FutureWarning per compile, harmless here)
warnings.filterwarnings("ignore", message="scatter inputs have incompatible types")
os.environ.setdefault("JAX_PLATFORMS", "cpu")

# experiments/_common.py, the scripts' shared helper: loaded by its path (sys.path stays as it is;
# it imports no mpsjax, which this environment does not have, until asked for the cache)
_spec = importlib.util.spec_from_file_location("_common", pathlib.Path(__file__).resolve().parents[1] / "_common.py")
_common = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_common)
_common.setup(cache=False)  # float64: jax-sph's default cfg.dtype = "float64" (main.py does this)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

import importlib.metadata as md  # noqa: E402
from jax_sph import integrator, partition, solver  # noqa: E402
from jax_sph.case_setup import SimulationSetup  # noqa: E402
from jax_sph.defaults import set_defaults  # noqa: E402
from jax_sph.integrator import si_euler  # noqa: E402
from jax_sph.jax_md.partition import Sparse  # noqa: E402
from jax_sph.solver import WCSPH  # noqa: E402
from jax_sph.utils import Tag, pos_box_2d, pos_init_cartesian_2d  # noqa: E402

RESULTS = str(_common.RESULTS / "peers")
EXP_CSV = str(_common.DATA / "koshizuka_oka_1996_front_pysph.csv")

G = 9.81
RHO = 1000.0
ETA = 1.0e-3  # jax-sph's `viscosity` is dynamic (dt_viscous = cfl h^2 rho/eta): water, nu = 1e-6 m^2/s
L_DB = 0.146  # Koshizuka & Oka column width


class Tank(SimulationSetup):
    """A closed 2-D tank (L_wall x H_wall) with a block of water L x H in its lower-left corner.

    Follows jax-sph's cases/db.py (v0.1.0) line for line in 2-D: walls from ``pos_box_2d`` with
    ``n_walls`` layers outside the tank, fluid from ``pos_init_cartesian_2d`` offset by n_walls*dx,
    a periodic box ``box_offset`` larger than tank + walls, gravity -g along y, walls at rest.
    """

    def __init__(self, cfg):
        super().__init__(cfg)
        self.offset_vec = np.ones(2) * cfg.solver.n_walls * cfg.case.dx

    def _box_size2D(self, n_walls):
        dx, bo, sp = self.case.dx, self.special.box_offset, self.special
        return np.array([sp.L_wall + 2 * n_walls * dx + bo, sp.H_wall + 2 * n_walls * dx + bo])

    def _box_size3D(self, n_walls):
        raise NotImplementedError

    def _init_walls_2d(self, dx, n_walls):
        sp = self.special
        return pos_box_2d(np.array([sp.L_wall, sp.H_wall]), dx, n_walls)

    def _init_walls_3d(self, dx, n_walls):
        raise NotImplementedError

    def _init_pos2D(self, box_size, dx, n_walls):
        sp = self.special
        r_f = n_walls * dx + pos_init_cartesian_2d(np.array([sp.L, sp.H]), dx)
        r_w = self._init_walls_2d(dx, n_walls)
        tag_f = jnp.full(len(r_f), Tag.FLUID, dtype=int)
        tag_w = jnp.full(len(r_w), Tag.SOLID_WALL, dtype=int)
        return np.concatenate([r_w, r_f]), np.concatenate([tag_w, tag_f])

    def _init_pos3D(self, box_size, dx, n_walls):
        raise NotImplementedError

    def _init_velocity2D(self, r):
        return jnp.zeros_like(r)

    def _init_velocity3D(self, r):
        return jnp.zeros_like(r)

    def _external_acceleration_fn(self, r):
        return jnp.zeros_like(r).at[:, 1].set(-self.case.g_ext_magnitude)

    def _boundary_conditions_fn(self, state):
        m = state["tag"] == Tag.SOLID_WALL
        state["u"] = jnp.where(m[:, None], 0.0, state["u"])
        state["v"] = jnp.where(m[:, None], 0.0, state["v"])
        state["dudt"] = jnp.where(m[:, None], 0.0, state["dudt"])
        state["dvdt"] = jnp.where(m[:, None], 0.0, state["dvdt"])
        state["p"] = jnp.where(m, 0.0, state["p"])
        return state


def make_cfg(name, dx, L_wall, H_wall, L, H):
    cfg = set_defaults(OmegaConf.create({}))
    cfg.config = f"{name}.yaml"  # only its basename is used (the case name)
    cfg.case.source = "jaxsph_bench.Tank"
    cfg.case.dim = 2
    cfg.case.dx = float(dx)
    cfg.case.g_ext_magnitude = G
    cfg.case.u_ref = math.sqrt(2 * G * H)
    cfg.case.viscosity = ETA
    cfg.case.rho_ref = RHO
    cfg.case.special = OmegaConf.create(
        {"L_wall": L_wall, "H_wall": H_wall, "L": L, "H": H,
         # db.yaml: 0.1 with column width 2, i.e. 0.05 column widths; here 5 dx (db.yaml: 0.1 = 5 dx)
         "box_offset": 5 * float(dx)}
    )
    cfg.solver.is_bc_trick = True
    cfg.solver.density_evolution = True
    cfg.solver.artificial_alpha = 0.1
    cfg.solver.dt = None  # jax-sph's CFL rule
    cfg.solver.t_end = 1.0  # only sets sequence_length, which this script does not use
    return cfg


class Sim:
    """Everything ``jax_sph.simulate.simulate`` builds, with its stepping loop split out."""

    def __init__(self, cfg):
        case = Tank(cfg)
        with contextlib.redirect_stdout(io.StringIO()) as out:
            (cfg, box, state, g_ext_fn, bc_fn, nw_fn, eos, key, disp_fn, shift_fn) = case.initialize()
        self.init_log = out.getvalue()
        self.cfg, self.dt = cfg, float(cfg.solver.dt)
        self.c_ref = float(cfg.case.c_ref)
        self.box = box
        sv = WCSPH(disp_fn, eos, g_ext_fn, cfg.case.dx, cfg.case.dim, cfg.solver.dt, cfg.case.c_ref,
                   cfg.solver.eta_limiter, cfg.solver.name, cfg.kernel.name, cfg.solver.is_bc_trick,
                   cfg.solver.density_evolution, cfg.solver.artificial_alpha, cfg.solver.free_slip,
                   cfg.solver.density_renormalize, cfg.solver.heat_conduction)
        forward = sv.forward_wrapper()
        self.neighbor_fn = partition.neighbor_list(
            disp_fn, box, r_cutoff=sv._kernel_fn.cutoff, backend=cfg.nl.backend,
            capacity_multiplier=1.25, mask_self=False, format=Sparse,
            num_particles_max=state["r"].shape[0], num_partitions=cfg.nl.num_partitions,
            pbc=np.array(cfg.case.pbc))
        tag = np.asarray(state["tag"])
        self.fluid = tag == Tag.FLUID
        self.n_fluid, self.n_total = int(self.fluid.sum()), len(tag)
        self.num_particles = (state["tag"] != Tag.PAD_VALUE).sum()
        self.neighbors = self.neighbor_fn.allocate(state["r"], num_particles=self.num_particles)
        self.advance = jax.jit(si_euler(cfg.solver.tvf, forward, shift_fn, bc_fn, nw_fn))
        self.reallocs = 0
        # compile + initialise accelerations (simulate.py: advance(0.0, state, neighbors))
        t0 = time.perf_counter()
        state, self.neighbors = self.advance(0.0, state, self.neighbors)
        state["v"].block_until_ready()
        self.compile_s = time.perf_counter() - t0
        self.state, self.t = state, 0.0

    def step(self):
        s_, n_ = self.advance(self.dt, self.state, self.neighbors)
        if n_.did_buffer_overflow:  # as simulate.py: grow the list and redo the step
            self.neighbors = self.neighbor_fn.allocate(self.state["r"], num_particles=self.num_particles)
            self.reallocs += 1
            s_, n_ = self.advance(self.dt, self.state, self.neighbors)
        self.state, self.neighbors = s_, n_
        self.t += self.dt

    def run(self, n):
        for _ in range(n):
            self.step()
        self.state["r"].block_until_ready()

    def front(self):
        """Largest x of fluid in tank coordinates (the tank's inner left wall at x = 0)."""
        r = np.asarray(self.state["r"])
        return float(r[self.fluid, 0].max() - self.cfg.solver.n_walls * self.cfg.case.dx)

    def escaped(self):
        """Fluid particles outside the tank interior (leaks through walls)."""
        sp, off = self.cfg.case.special, self.cfg.solver.n_walls * self.cfg.case.dx
        r = np.asarray(self.state["r"])[self.fluid] - off
        out = (r[:, 0] < -0.5 * self.cfg.case.dx) | (r[:, 0] > sp.L_wall + 0.5 * self.cfg.case.dx) | \
              (r[:, 1] < -0.5 * self.cfg.case.dx) | (r[:, 1] > sp.H_wall + 0.5 * self.cfg.case.dx)
        return int(out.sum())


def timed_chunks(sim, warm, chunk, nchunks):
    sim.run(warm)
    ts = []
    for _ in range(nchunks):
        t0 = time.perf_counter()
        sim.run(chunk)
        ts.append((time.perf_counter() - t0) / chunk)
    return ts


def row_of(case, dx, sim, per_step, **extra):
    q25, med, q75 = np.percentile(per_step, [25, 50, 75])
    row = {"case": case, "dx": dx, "particles_fluid": sim.n_fluid, "particles_total": sim.n_total,
           "dt": sim.dt, "sound_speed": sim.c_ref, "compile_s": sim.compile_s,
           "s_per_step_median": med, "s_per_step_q25": q25, "s_per_step_q75": q75,
           "wall_s_per_sim_s": med / sim.dt, "timed_chunks": len(per_step),
           "particle_steps_per_s": sim.n_total / med, "neigh_reallocs": sim.reallocs,
           "escaped_fluid": sim.escaped(), "nproc": os.cpu_count(),
           "loadavg_1min": os.getloadavg()[0], "dtype": "float64",
           "jax_sph": md.version("jax-sph"), "jax": jax.__version__}
    row.update(extra)
    return row


def dambreak_sim(n_per_L):
    dx = L_DB / n_per_L
    return dx, Sim(make_cfg("kodb", dx, 4 * L_DB, 3 * L_DB, L_DB, 2 * L_DB))


def tstar(t):
    return t * math.sqrt(2 * G / L_DB)


def load_exp():
    rows = [l for l in open(EXP_CSV) if l.strip() and not l.startswith("#")][1:]
    a = np.array([[float(x) for x in l.split(",")] for l in rows])
    return a[:, 0], a[:, 1]


def dambreak_accuracy(n_per_L, T_end, chunk, log_every_T=0.05):
    dx, sim = dambreak_sim(n_per_L)
    series = [(0.0, sim.front() / L_DB)]
    per_step, t_wall0 = [], time.perf_counter()
    steps_per_log = max(1, int(round(log_every_T / math.sqrt(2 * G / L_DB) / sim.dt)))
    n_total_steps = int(math.ceil(T_end / math.sqrt(2 * G / L_DB) / sim.dt))
    done, since = 0, 0
    print(f"# dambreak accuracy: dx={dx:.6g} fluid={sim.n_fluid} total={sim.n_total} dt={sim.dt:.4g} "
          f"c={sim.c_ref:.4g} steps={n_total_steps} compile={sim.compile_s:.1f}s", flush=True)
    t_chunk = time.perf_counter()
    while done < n_total_steps:
        sim.step()
        done += 1
        since += 1
        if done % steps_per_log == 0 or done == n_total_steps:
            series.append((tstar(sim.t), sim.front() / L_DB))  # front() syncs
        if since == chunk:
            sim.state["r"].block_until_ready()
            now = time.perf_counter()
            per_step.append((now - t_chunk) / chunk)
            t_chunk, since = now, 0
            if len(per_step) % 10 == 0:
                print(f"  T={tstar(sim.t):.3f} Z={series[-1][1]:.3f} {per_step[-1]*1e3:.1f} ms/step "
                      f"elapsed {now - t_wall0:.0f}s", flush=True)
    wall = time.perf_counter() - t_wall0
    Ts, Zs = np.array(series).T
    Te, Ze = load_exp()
    acc = {"T_end": float(Ts[-1]), "run_wall_s": wall, "run_steps": done}
    for Tq, tag in ((1.0, "T1"), (2.0, "T2"), (2.5, "T2.5")):
        if Tq <= Ts[-1] + 1e-9:
            zs, ze = float(np.interp(Tq, Ts, Zs)), float(np.interp(Tq, Te, Ze))
            acc[f"Z_sim_{tag}"], acc[f"Z_exp_{tag}"] = zs, ze
            acc[f"err_pct_{tag}"] = 100 * (zs - ze) / ze
    m = (Te > 0) & (Te <= Ts[-1])
    zi = np.interp(Te[m], Ts, Zs)
    acc["rms_err_pct_exp_points"] = float(np.sqrt(np.mean((100 * (zi - Ze[m]) / Ze[m]) ** 2)))
    # the wall time of the accuracy run, including front read-outs (one host sync each)
    acc["run_wall_s_per_sim_s"] = wall / sim.t
    return row_of("dambreak", dx, sim, per_step, **acc), (Ts, Zs), (Te[m], Ze[m], zi)


def rolling_tank_check():
    """Evidence, from the installed source, that jax-sph 0.1.0 cannot run the rolled tank."""
    fw = inspect.getsource(solver.WCSPH.forward_wrapper)
    adv = inspect.getsource(integrator.si_euler)
    gw = inspect.getsource(solver.gwbc_fn_wrapper)
    facts = {
        "g_ext_fn gets positions only (solver.WCSPH.forward_wrapper: `g_ext = self.g_ext_fn(r)`)":
            "g_ext = self.g_ext_fn(r)" in fw,
        "no time reaches the step (integrator.si_euler: `def advance(dt, state, neighbors)`)":
            "def advance(dt: float, state: Dict, neighbors)" in adv,
        "forward() returns a fixed set of fields (drops any extra key such as a clock)":
            '"nw": nw,' in fw and "state = {" in fw,
        "wall pressure uses g_ext only, no wall acceleration (solver.gwbc_fn_wrapper: "
        "`p_wall_ext = (g_ext * rho_wf_sum).sum(axis=1)`)": "p_wall_ext = (g_ext * rho_wf_sum)" in gw,
    }
    for k, v in facts.items():
        print(f"  [{'confirmed' if v else 'NOT FOUND'}] {k}")
    return all(facts.values())


def _num(v):
    try:
        float(v)
        return True
    except ValueError:
        return False


def fmt(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


COLS = ["case", "dx", "particles_fluid", "particles_total", "dt", "sound_speed", "compile_s",
        "s_per_step_median", "s_per_step_q25", "s_per_step_q75", "wall_s_per_sim_s",
        "err_pct_T1", "err_pct_T2", "err_pct_T2.5"]


def write_rows(rows, quiet=False, path=None):
    """Write experiments/results/peers/jaxsph.csv (called after every row) and print the table."""
    os.makedirs(RESULTS, exist_ok=True)
    path = path or os.path.join(RESULTS, "jaxsph.csv")
    ordered = sorted(rows, key=lambda r: (r["case"], r["particles_total"]))
    text = _common.write_table(ordered, [path], {c: (lambda r, c=c: fmt(r.get(c, ""))) for c in COLS}, echo=False)
    if not quiet:
        print("\n" + text)


def main(a):
    if a.merge:
        rows = []
        for p in a.merge:
            for r in _common.read_rows(p):
                rows.append({k: (float(v) if _num(v) else v) for k, v in r.items() if v != ""})
        for r in rows:
            for k in ("particles_fluid", "particles_total", "timed_chunks", "neigh_reallocs",
                      "escaped_fluid", "nproc", "run_steps"):
                if k in r:
                    r[k] = int(r[k])
        write_rows(rows, path=a.csv)
        return
    print(f"jax-sph {md.version('jax-sph')}, jax {jax.__version__}, python {sys.version.split()[0]}, "
          f"nproc {os.cpu_count()} (shared 2-core machine: other CPU-heavy work runs beside this)", flush=True)

    rows = []
    warm, chunk, nchunks = (5, 5, 3) if a.estimate else (a.chunk, a.chunk, 7)

    print("# rolled tank (Case 1): can jax-sph run it?")
    cannot = rolling_tank_check()
    print("  -> not through jax-sph's API; the still tank is timed instead" if cannot else "  -> check by hand")

    if not a.skip_acc and not a.estimate:
        row, (Ts, Zs), (Te, Ze, zi) = dambreak_accuracy(a.acc_n, a.T_end, chunk=200)
        rows.append(row)
        os.makedirs(RESULTS, exist_ok=True)
        with open(os.path.join(RESULTS, "jaxsph_dambreak_front.csv"), "w", newline="") as f:
            f.write(f"# jax-sph {md.version('jax-sph')} dam break (Koshizuka & Oka 1996 geometry), "
                    f"dx = {row['dx']:.6g} m (L/{a.acc_n}), {row['particles_fluid']} fluid particles; "
                    f"Z = x_front/L (largest fluid-particle x), T = t sqrt(2g/L), L = 0.146 m\n")
            w = csv.writer(f)
            w.writerow(["T", "Z"])
            for T, Z in zip(Ts, Zs):
                w.writerow([f"{T:.5f}", f"{Z:.5f}"])
        print("\n" + _common.markdown_table([{"T": T, "ze": ze, "z": z, "err": 100 * (z - ze) / ze} for T, ze, z in zip(Te, Ze, zi)],
                                            {"T (exp)": ("T", ".3f"), "Z exp": ("ze", ".3f"), "Z jax-sph": ("z", ".3f"),
                                             "err %": ("err", "+.1f")}))

        write_rows(rows, quiet=True, path=a.csv)

    for dx in a.still_dx:
        sim = Sim(make_cfg("still", dx, 0.92, 0.62, 0.92, 0.31))
        ts = timed_chunks(sim, warm, chunk, nchunks)
        rows.append(row_of("still_tank", dx, sim, ts))
        if not a.estimate:
            write_rows(rows, quiet=True, path=a.csv)
        print("  " + ", ".join(f"{k}={fmt(v)}" for k, v in rows[-1].items()), flush=True)

    for n in a.scale_n:
        dx, sim = dambreak_sim(n)
        ts = timed_chunks(sim, warm, chunk, nchunks)
        rows.append(row_of("dambreak", dx, sim, ts, T_end=tstar(sim.t)))
        if not a.estimate:
            write_rows(rows, quiet=True, path=a.csv)
        print("  " + ", ".join(f"{k}={fmt(v)}" for k, v in rows[-1].items()), flush=True)

    if a.estimate:
        dx, sim = dambreak_sim(a.acc_n)
        ts = timed_chunks(sim, warm, chunk, nchunks)
        steps = a.T_end / math.sqrt(2 * G / L_DB) / sim.dt
        print(f"# accuracy run estimate n={a.acc_n}: {np.median(ts)*1e3:.2f} ms/step x {steps:.0f} steps "
              f"= {np.median(ts)*steps/60:.1f} min (compile {sim.compile_s:.1f}s)")
        return

    write_rows(rows, path=a.csv)


if __name__ == "__main__":
    main(ARGS)
