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
import sys

import numpy as np

import _common

ROOT = str(_common.ROOT)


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
    _common.add_common_args(ap, out=_common.RESULTS / "bench_speed.md")
    a = ap.parse_args(argv)
    common = json.loads(a.set)
    ref_root = os.path.abspath(a.ref_checkout)
    settings = [("today (reference checkout, its defaults)", ref_root, {})]
    settings.append(("this checkout, defaults", ROOT, {}))
    for v in a.variant:
        label, js = v.split("=", 1)
        settings.append((label, ROOT, json.loads(js)))
    res = {k: [] for k in range(len(settings))}
    for r in range(a.rounds):
        for k, (label, root, ov) in enumerate(settings):
            out = _common.run_in_checkout(root, _config_in(root, a.config), {**common, **ov})
            res[k].append(out)
            print(f"round {r + 1}: {label}: {out['run_s'] / out['steps'] * 1e3:.1f} ms/step", file=sys.stderr, flush=True)
    ref_ms = np.median([o["run_s"] / o["steps"] * 1e3 for o in res[0]])
    ref_probes = res[0][0]["probes"]
    names = list(ref_probes)
    rows = []
    for k, (label, _, ov) in enumerate(settings):
        ms = [o["run_s"] / o["steps"] * 1e3 for o in res[k]]
        o = res[k][0]
        rows.append({"setting": label + (f" `{json.dumps(ov)}`" if ov else ""), "ms_median": float(np.median(ms)),
                     "ms_min": min(ms), "ms_max": max(ms), "ratio": ref_ms / np.median(ms),
                     "s_per_sim_s": np.median([x["run_s"] for x in res[k]]) / o["end_time"], "cg": o["cg"],
                     **{n: o["probes"][n] for n in names},
                     **{f"{n}_diff_pct": 100 * (o["probes"][n] / ref_probes[n] - 1) for n in names}})
    columns = {"setting": "setting", "ms/step (median)": ("ms_median", ".1f"),
               "spread": lambda r: f"{r['ms_min']:.1f}-{r['ms_max']:.1f}", "ratio": ("ratio", ".2f"),
               "s per simulated s": ("s_per_sim_s", ".1f"), "CG it/step": ("cg", ".1f"),
               **{f"{n} mean, Pa (diff)": (lambda r, n=n: f"{r[n]:.1f} ({r[n + '_diff_pct']:+.3f} %)") for n in names}}
    _common.write_table(rows, [a.out], columns,
                        title=f"{os.path.basename(a.config)} {json.dumps(common)}, {a.rounds} interleaved rounds, "
                              f"{os.cpu_count()} CPUs, each row a fresh process, nothing else running.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
