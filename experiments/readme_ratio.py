"""The README's first command on two commits: wall time and step time, as ratios measured in one run.

    python experiments/readme_ratio.py --ref b687f21 --pairs 6 --hlo

Runs ``mpsjax run configs/hydrostatic.toml`` (the README's main job; ``--config`` for another) from
the work tree ("this") and from ``--ref`` checked out into a temporary worktree ("ref"), each side
with PYTHONPATH = its root and its own compilation cache (``MPSJAX_CACHE`` in a temporary folder),
so each side compiles once, in an untimed warm-up, and every timed run reads its own cache: the
times are those of a user's second and later runs (README: "once compiled and cached").

The timed runs come in pairs, in ABBA order (ref, this; this, ref; ...), so that a machine that
speeds up or slows down during the measurement weighs on both sides alike.  For each run:
the command's wall time (process start to exit, s) and summary.json's median step time of full
chunks (ms).  The ratio this / ref is given per pair, and over all pairs as the ratio of the sums;
the last series.csv of the two sides are compared byte for byte, and where they differ, cell by
cell over the columns both have (a version that adds a column keeps the others' numbers).

``--hlo``: also compile each side once more into an empty cache with XLA's dump on
(``--xla_dump_to``), for 0.1 s without a relaxed start, and count the instructions and fusions of
the largest optimised module (the compiled chunk): the same count says the two sides run the
same program, whatever the timings say on a noisy machine.

Rows go to experiments/results/readme_ratio.{md,csv}.  Run it alone on the machine: another job
beside it makes both sides slower by different amounts.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import pathlib
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time

from _common import ROOT, write_table
from bitwise_check import Worktree, check_imports, side_env


def run_once(root: pathlib.Path, config: str, cache: pathlib.Path, out: pathlib.Path) -> dict:
    """One ``mpsjax run`` of config from root into out (replaced): wall s, median step ms."""
    env = side_env(root)
    env["MPSJAX_CACHE"] = str(cache)
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "mpsjax", "run", config, "--out", str(out), "--no-progress"],
                       cwd=root, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"readme_ratio: `mpsjax run {config}` failed in {root} (exit {p.returncode}):\n{p.stderr[-2000:]}")
    s = json.loads((out / "summary.json").read_text())
    return {"wall": wall, "step_ms": 1e3 * s["step_time_s"]["median"]}


def hlo_counts(root: pathlib.Path, config: str, tmp: pathlib.Path, name: str) -> dict:
    """Compile config's run at root with XLA's dump on; instructions and fusions of the largest
    optimised module (the compiled chunk)."""
    dump, env = tmp / f"hlo_{name}", side_env(root)
    env["MPSJAX_CACHE"] = str(tmp / f"hlo_cache_{name}")  # empty: XLA compiles, and dumps
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + f" --xla_dump_to={dump} --xla_dump_hlo_as_text").strip()
    p = subprocess.run([sys.executable, "-m", "mpsjax", "run", config, "--out", str(tmp / f"hlo_out_{name}"),
                        "--no-progress", "--set", "run.end_time=0.1", "--set", "run.settle_time=0.0"],
                       cwd=root, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"readme_ratio: the HLO dump run failed in {root}:\n{p.stderr[-2000:]}")
    biggest = max(dump.glob("*after_optimizations.txt"), key=lambda f: f.stat().st_size)
    ops = re.findall(r"^\s*(?:ROOT )?\S+ = \S+ ([\w-]+)\(", biggest.read_text(), flags=re.M)
    return {"instructions": len(ops), "fusions": ops.count("fusion")}


def compare_series(ref: pathlib.Path, this: pathlib.Path) -> str:
    """'identical' (byte for byte), else how the two series.csv differ: the cells of the columns
    both have (as text), and the columns only one has."""
    if ref.read_bytes() == this.read_bytes():
        return "identical"
    with open(ref, newline="") as f:
        r = list(csv.DictReader(f))
    with open(this, newline="") as f:
        t = list(csv.DictReader(f))
    cr, ct = list(r[0]) if r else [], list(t[0]) if t else []
    common = [c for c in cr if c in ct]
    diff = sum(x[c] != y[c] for x, y in zip(r, t) for c in common) + abs(len(r) - len(t)) * len(common)
    extra = (f"; only this has {', '.join(c for c in ct if c not in cr) or '-'}, only ref has "
             f"{', '.join(c for c in cr if c not in ct) or '-'}")
    return (f"identical in the {len(common)} columns both have ({len(r)} rows){extra}" if not diff
            else f"DIFFERENT: {diff} cells of the {len(common)} common columns differ{extra}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ref", required=True, help="the commit to compare with (e.g. b687f21)")
    ap.add_argument("--pairs", type=int, default=6, help="timed pairs, ABBA order (default 6)")
    ap.add_argument("--config", default="configs/hydrostatic.toml", help="config path, relative to each side's root")
    ap.add_argument("--hlo", action="store_true", help="also count the compiled chunk's HLO instructions on each side")
    ap.add_argument("--out", default=str(ROOT / "experiments" / "results" / "readme_ratio"), help="table stem")
    a = ap.parse_args(argv)
    if a.pairs < 1:
        ap.error("--pairs must be at least 1")
    with Worktree(ROOT, a.ref) as ref_root, tempfile.TemporaryDirectory(prefix="readme_ratio_") as tmp:
        tmp = pathlib.Path(tmp)
        sides = {"ref": ref_root, "this": ROOT}
        for name, root in sides.items():
            check_imports(root)
            run_once(root, a.config, tmp / f"cache_{name}", tmp / f"out_{name}")  # warm-up: compile into the cache
        rows, tot = [], {"ref": [0.0, 0.0], "this": [0.0, 0.0]}
        for k in range(a.pairs):
            order = ("ref", "this") if k % 2 == 0 else ("this", "ref")
            got = {n: run_once(sides[n], a.config, tmp / f"cache_{n}", tmp / f"out_{n}") for n in order}
            for n in got:
                tot[n][0] += got[n]["wall"]
                tot[n][1] += got[n]["step_ms"]
            rows.append({"pair": k + 1, "order": " then ".join(order),
                         "ref wall s": f"{got['ref']['wall']:.2f}", "this wall s": f"{got['this']['wall']:.2f}",
                         "wall ratio": f"{got['this']['wall'] / got['ref']['wall']:.3f}",
                         "ref step ms": f"{got['ref']['step_ms']:.2f}", "this step ms": f"{got['this']['step_ms']:.2f}",
                         "step ratio": f"{got['this']['step_ms'] / got['ref']['step_ms']:.3f}"})
            print(rows[-1], file=sys.stderr)
        ratios = [float(r["wall ratio"]) for r in rows]
        rows.append({"pair": "all", "order": "sums",
                     "ref wall s": f"{tot['ref'][0]:.2f}", "this wall s": f"{tot['this'][0]:.2f}",
                     "wall ratio": f"{tot['this'][0] / tot['ref'][0]:.3f}",
                     "ref step ms": f"{tot['ref'][1]:.2f}", "this step ms": f"{tot['this'][1]:.2f}",
                     "step ratio": f"{tot['this'][1] / tot['ref'][1]:.3f}"})
        same = compare_series(tmp / "out_ref" / "series.csv", tmp / "out_this" / "series.csv")
        sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True).stdout.strip()
        title = (f"`mpsjax run {a.config}` (the README's first command, warm caches): ref {a.ref}, this = work tree at "
                 f"{sha}; {a.pairs} pairs in ABBA order on {platform.node() or 'this machine'} "
                 f"({os.cpu_count()} cores); wall ratio range {min(ratios):.3f}-{max(ratios):.3f}, geometric mean "
                 f"{math.exp(sum(map(math.log, ratios)) / len(ratios)):.3f}; series.csv of the two sides "
                 f"{same}.  Made by experiments/readme_ratio.py.")
        if a.hlo:
            h = {n: hlo_counts(root, a.config, tmp, n) for n, root in sides.items()}
            title += (f"  Compiled chunk (`--hlo`, 0.1 s, no relaxed start): ref {h['ref']['instructions']} optimised HLO "
                      f"instructions, {h['ref']['fusions']} fusions; this {h['this']['instructions']}, "
                      f"{h['this']['fusions']}.")
        write_table(rows, a.out, title=title)
    return 0


if __name__ == "__main__":
    sys.exit(main())
