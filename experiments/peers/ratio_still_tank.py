"""mpsjax against jax-sph on the reference tank, timed in one run: the speed ratio of issue 6.

    python experiments/peers/ratio_still_tank.py [--rounds 3] [--dx 0.007] [--mps-dt 5e-4 7.5e-4]
                                                 [--preconditioner jacobi multigrid]
                                                 [--mps-config study_case1|hydrostatic] [--precision float64]

Like for like (issue 25: both float64, the same still tank and particle count):
``--mps-config hydrostatic --precision float64`` puts mpsjax's bundled still tank
(configs/hydrostatic.toml, the same 0.92 x 0.62 m tank and 0.31 m of water) at l0 = dx beside
jax-sph's, both in float64.

jax-sph cannot roll a tank (experiments/peers/README.md says why), so its side is the still
reference tank (0.92 x 0.62 m, 0.31 m of water) at dx = l0, at the time step its own rule gives
(the acoustic limit, 6.45e-5 s at dx = 0.007); mpsjax's side is Case 1 (8-degree roll at
omega = 4 rad/s) at the same l0 and fluid count, float32, at the time steps in --mps-dt, each with
every CG preconditioner in --preconditioner.

The two are timed in alternating rounds on the same machine: each round runs jax-sph's timing row
(`jaxsph_bench.py`: 25 warm-up steps, 7 chunks of 25 steps, median s/step) in its own environment
(experiments/peers/.venv, made by setup_jaxsph.sh) as a subprocess, then times chunks of every
mpsjax setting in this process (compiled once, before the first round, from the state a real run
reaches after the config's 0.5 s relaxed start and 0.1 s of the roll).  A busy machine slows both sides of a round alike, so the per-round ratio is what is
reported, with its spread over rounds.

Writes experiments/results/peers/ratio_still_tank.{csv,md}.
"""
from __future__ import annotations

import argparse
import os
import pathlib
import subprocess
import sys
import tempfile

import numpy as np

import importlib.util

# experiments/_common.py, the scripts' shared helper: loaded by its path (sys.path stays as it is)
_spec = importlib.util.spec_from_file_location("_common", pathlib.Path(__file__).resolve().parents[1] / "_common.py")
_common = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_common)

_common.setup()
from mpsjax import bench, config, scene  # noqa: E402

PEER_PY = _common.HERE / "peers" / ".venv" / "bin" / "python"
RES = _common.RESULTS / "peers"


def jaxsph_round(dx: float) -> dict:
    """One jax-sph timing row of the still tank at dx (a subprocess in the peer's venv)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "row.csv")
        cmd = [str(PEER_PY), str(_common.HERE / "peers" / "jaxsph_bench.py"), "--skip-acc",
               "--scale-n", "--still-dx", str(dx), "--csv", out]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        row = _common.read_rows(out)[0]
    return {k: float(row[k]) for k in ("s_per_step_median", "dt", "particles_fluid", "particles_total")}


def mps_live(l0: float, dts: list[float], steps: int, precision: str = "float32",
             warm: float = 0.1, preconditioners=("jacobi",), name: str = "study_case1") -> tuple[dict, dict]:
    """(live, failed): config ``name`` (Case 1's roll, or the still tank) at l0 for each (dt, CG
    preconditioner), compiled, from its state after the config's relaxed start and ``warm`` s into
    the run (bench.warmed: the state a real run
    reaches); failed maps a setting whose warm-up run stopped to why."""
    live, failed = {}, {}
    for dt, pc in [(dt, pc) for dt in dts for pc in preconditioners]:
        cfg = config.load(str(_common.CONFIGS / f"{name}.toml"),
                          {"l0": l0, "solver.dt": dt, "run.progress": False, "solver.precision": precision,
                           "solver.cg_tol": 1e-5 if precision == "float32" else 1e-8, "solver.cg_preconditioner": pc})
        n_steps = max(1, int(round(steps * 5e-4 / dt)))  # the same simulated time per chunk
        try:
            w = bench.warmed(cfg, warm, n_steps)
        except RuntimeError as e:  # this dt is beyond what the scene's stability allows: say so
            print(f"mpsjax dt = {dt:g}, {pc}: {e}", flush=True)
            failed[(dt, pc)] = str(e).split(": ", 1)[-1].split(";")[0]
            continue
        kinds = np.asarray(w.consts.kind)
        live[(dt, pc)] = dict(w=w, fluid=int((kinds == scene.FLUID).sum()), total=int((kinds != scene.INACTIVE).sum()))
    return live, failed


def mps_round(live: dict) -> dict:
    """(wall seconds per simulated second, CG iterations per step) of each mpsjax setting (keyed
    (dt, preconditioner)): the faster of two chunks (bench.timed_chunk refuses a chunk that failed)."""
    out = {}
    for key, v in live.items():
        (t1, _), (t2, obs) = bench.timed_chunk(v["w"]), bench.timed_chunk(v["w"])
        out[key] = (min(t1, t2) / key[0], float(np.mean(obs["cg_iters"])))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--dx", type=float, default=0.007, help="particle spacing of both, m (mpsjax's l0)")
    ap.add_argument("--mps-dt", type=float, nargs="+", default=[5e-4, 7.5e-4])
    ap.add_argument("--steps", type=int, default=40, help="mpsjax steps per timed chunk at dt = 5e-4")
    ap.add_argument("--preconditioner", nargs="+", default=["jacobi"], choices=("jacobi", "multigrid"))
    ap.add_argument("--mps-config", default="study_case1", choices=("study_case1", "hydrostatic"),
                    help="mpsjax's side: Case 1's 8-degree roll, or the same still tank as jax-sph's")
    _common.add_common_args(ap, precision="float32", out=RES / "ratio_still_tank")
    a = ap.parse_args(argv)
    if not PEER_PY.exists():
        print(f"error: {PEER_PY} not found: run `bash experiments/peers/setup_jaxsph.sh` first", file=sys.stderr)
        return 2
    live, failed = mps_live(a.dx, a.mps_dt, a.steps, a.precision, preconditioners=a.preconditioner, name=a.mps_config)
    rows = []
    for r in range(a.rounds):
        load0 = os.getloadavg()[0]
        js = jaxsph_round(a.dx)
        js_cost = js["s_per_step_median"] / js["dt"]
        mp = mps_round(live)
        for key, (cost, cg) in mp.items():
            rows.append({"round": r + 1, "mps_dt": key[0], "mps_preconditioner": key[1], "mps_wall_s_per_sim_s": cost, "mps_cg_per_step": cg,
                         "jaxsph_dt": js["dt"], "jaxsph_wall_s_per_sim_s": js_cost, "ratio": js_cost / cost,
                         "mps_fluid": live[key]["fluid"], "mps_total": live[key]["total"],
                         "jaxsph_fluid": int(js["particles_fluid"]), "jaxsph_total": int(js["particles_total"]),
                         "mps_config": a.mps_config, "mps_precision": a.precision, "loadavg_1min": load0})
            print(f"round {r + 1}: mpsjax dt={key[0]:g} {key[1]} {cost:8.1f} wall s/sim s, CG {cg:.1f} it/step | jax-sph dt={js['dt']:.3g} "
                  f"{js_cost:8.1f} | ratio {js_cost / cost:5.1f}x (load {load0:.1f})", flush=True)
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    _common.write_csv(rows, a.out + ".csv")
    summary = [{"dt": key[0], "pc": key[1], "mps": f"unstable: {why}"} for key, why in failed.items()]
    for key in live:
        rs = [x for x in rows if (x["mps_dt"], x["mps_preconditioner"]) == key]
        rat = [x["ratio"] for x in rs]
        summary.append({"dt": key[0], "pc": key[1], "mps": f"{np.median([x['mps_wall_s_per_sim_s'] for x in rs]):.1f}",
                        "js_dt": f"{rs[0]['jaxsph_dt']:.3g}", "js": f"{np.median([x['jaxsph_wall_s_per_sim_s'] for x in rs]):.0f}",
                        "ratio": f"{np.median(rat):.1f}x ({min(rat):.1f}-{max(rat):.1f})",
                        "cg": f"{np.mean([x['mps_cg_per_step'] for x in rs]):.1f}",
                        "n": f"{rs[0]['mps_fluid']} / {rs[0]['jaxsph_fluid']}; {rs[0]['mps_total']} / {rs[0]['jaxsph_total']}"})
    _common.write_table(summary, [a.out + ".md"], {
        "mpsjax dt, s": ("dt", "g"), "CG preconditioner": "pc", "mpsjax wall s / sim s (median)": "mps", "jax-sph dt, s": "js_dt",
        "jax-sph wall s / sim s (median)": "js", "ratio, median (min-max over rounds)": "ratio", "mpsjax CG it/step": "cg",
        "particles mpsjax / jax-sph (fluid; total)": "n"}, missing="",
        title=f"# mpsjax {'Case 1' if a.mps_config == 'study_case1' else 'still tank'} ({a.precision}, configs/{a.mps_config}.toml) against jax-sph's still tank (float64), "
              f"dx = l0 = {a.dx:g} m, {a.rounds} alternating rounds on one machine")
    return 0


if __name__ == "__main__":
    sys.exit(main())
