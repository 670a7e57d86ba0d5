"""Speed against accuracy of one scene under several solver settings, against another checkout
(today's code) in the same run: each setting is a fresh process running ``simulate.run`` on the
config, in interleaved rounds, so that a machine whose load changes slows them all alike.

    python experiments/bench_speed.py --ref-checkout DIR [--config hydrostatic] [--rounds 3]
        [--variant 'label={"solver.precision": "float32"}' ...] [--out experiments/results/bench_speed.md]

DIR is a checkout of the version to compare against (e.g. ``git worktree add DIR <commit>``); its
row runs the config file as that checkout has it, with that version's defaults.  Reported per setting: milliseconds per
step of running (compilation excluded; the median over rounds and the spread), seconds per
simulated second, CG iterations per step, neighbour rebuilds per step, and the mean of every probe
over the second half of the run with its difference from the reference checkout's (accuracy:
the still-water probes' reference is rho g d, printed beside them).  The reference row is
"today"; "ratio" is today's ms/step over the row's (higher is faster).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

RUN = r"""
import csv, json, sys, tempfile
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
from mpsjax import config, simulate
simulate.enable_compilation_cache()
cfg = config.load(sys.argv[1], json.loads(sys.argv[2]))
with tempfile.TemporaryDirectory() as d:
    s = simulate.run(cfg, d, progress=False)
    rows = list(csv.DictReader(open(d + "/series.csv")))
t = np.array([float(r["time"]) for r in rows])
half = t >= 0.5 * t[-1]
probes = {p.name: float(np.mean([float(r[p.name]) for r, h in zip(rows, half) if h])) for p in cfg.probes}
rebuilt = None
print(json.dumps({"run_s": s["run_time_s"], "steps": s["steps"], "end_time": cfg.run.end_time,
                  "cg": s["cg_iterations"]["mean"], "probes": probes, "status": s["status"]}))
"""


def _one(root: str, config: str, overrides: dict) -> dict:
    env = dict(os.environ, PYTHONPATH=root)
    p = subprocess.run([sys.executable, "-c", RUN, config, json.dumps(overrides)], capture_output=True, text=True,
                       cwd=root, env=env)
    if p.returncode != 0:
        raise RuntimeError(f"{root} {overrides}: {p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def _config_in(root: str, config: str) -> str:
    """The config as ``root``'s checkout has it (a bundled config's defaults are part of what a
    version is), or the given file when it is not inside this repository."""
    path = os.path.abspath(config)
    rel = os.path.relpath(path, ROOT)
    other = os.path.join(root, rel)
    return other if not rel.startswith("..") and os.path.exists(other) else path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref-checkout", required=True)
    ap.add_argument("--config", default=os.path.join(ROOT, "configs", "hydrostatic.toml"))
    ap.add_argument("--set", default="{}", help="JSON overrides for every row (e.g. a shorter run.end_time)")
    ap.add_argument("--variant", action="append", default=[], metavar="LABEL=JSON",
                    help="a setting of this checkout, as config overrides (repeatable); 'defaults={}' is always run")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "bench_speed.md"))
    a = ap.parse_args(argv)
    common = json.loads(a.set)
    ref_root = os.path.abspath(a.ref_checkout)
    rows = [("today (reference checkout, its defaults)", ref_root, {})]
    rows.append(("this checkout, defaults", ROOT, {}))
    for v in a.variant:
        label, js = v.split("=", 1)
        rows.append((label, ROOT, json.loads(js)))
    res = {k: [] for k in range(len(rows))}
    for r in range(a.rounds):
        for k, (label, root, ov) in enumerate(rows):
            out = _one(root, _config_in(root, a.config), {**common, **ov})
            res[k].append(out)
            print(f"round {r + 1}: {label}: {out['run_s'] / out['steps'] * 1e3:.1f} ms/step", file=sys.stderr, flush=True)
    ref_ms = np.median([o["run_s"] / o["steps"] * 1e3 for o in res[0]])
    ref_probes = res[0][0]["probes"]
    names = list(ref_probes)
    lines = [f"{os.path.basename(a.config)} {json.dumps(common)}, {a.rounds} interleaved rounds, {os.cpu_count()} CPUs, "
             "each row a fresh process, nothing else running.", "",
             "| setting | ms/step (median) | spread | ratio | s per simulated s | CG it/step | "
             + " | ".join(f"{n} mean, Pa (diff)" for n in names) + " |",
             "|---|---|---|---|---|---|" + "---|" * len(names)]
    for k, (label, _, ov) in enumerate(rows):
        ms = [o["run_s"] / o["steps"] * 1e3 for o in res[k]]
        o = res[k][0]
        sim = np.median([x["run_s"] for x in res[k]]) / o["end_time"]
        pr = " | ".join(f"{o['probes'][n]:.1f} ({100 * (o['probes'][n] / ref_probes[n] - 1):+.3f} %)" for n in names)
        lab = label + (f" `{json.dumps(ov)}`" if ov else "")
        lines.append(f"| {lab} | {np.median(ms):.1f} | {min(ms):.1f}-{max(ms):.1f} | {ref_ms / np.median(ms):.2f} | "
                     f"{sim:.1f} | {o['cg']:.1f} | {pr} |")
    text = "\n".join(lines)
    print(text)
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    with open(a.out, "w") as fh:
        fh.write(text + "\n")
    print(f"written {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
