"""The baffle-height design landscape of the study's Case 2 roll (8 degrees, 4 rad/s, 10 s), and
the gradient estimators checked against it.

Steps (each resumable: a finished step is read back, not rerun; sweeps resume from their
checkpoints), run data under --runs, results under --out:

    python experiments/design_landscape.py sweep --l0 0.03 --heights 0.05:0.30:16 --seeds 3
    python experiments/design_landscape.py sweep --l0 0.02 --heights 0.075,0.125,0.175,0.2,0.25,0.3 --seeds 2
    python experiments/design_landscape.py estimate --estimator smoothed --pairs 4
    python experiments/design_landscape.py estimate --estimator windowed --window-s 0.5 --seeds 2
    python experiments/design_landscape.py estimate --estimator exact --seeds 2
    python experiments/design_landscape.py estimate --heights 0.15 --pairs 8 --name power_0.15
    python experiments/design_landscape.py estimate --heights 0.2 --pairs 16 --name power_0.2   # (POWER)
    python experiments/design_landscape.py optimize --starts 3 --iters 4 --pairs 2
    python experiments/design_landscape.py confirm --l0 0.01
    python experiments/design_landscape.py analyse

The scene is ``configs/study_case2.toml`` (the study's form of the solver) in float32 with
cg_tol 1e-6, at l0 = 0.03 (dt 1.5e-3, the plate one 0.015 m layer) or l0 = 0.02 (dt 1e-3, one
0.014 m layer) or l0 = 0.01 (dt 5e-4): dt proportional to l0, so the CFL number stays the same.
Objectives are computed afterwards from each member's series.csv (5 ms box-filtered rows), so one
sweep serves every objective: cyclepeak:P1, cyclepeak:P2, combined:P1+P2 and the raw peak:P1.

The reference derivative is the slope of a Gaussian-weighted local linear regression of the
landscape's members (width sigma, the estimators' smoothing width), with bootstrap bands
(members resampled within each height); the noise floor is the pooled standard deviation over
seeds.  ``analyse`` writes landscape.csv, estimators.csv, the check table (README.md) and
landscape.png.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

import _common

ROOT = str(_common.ROOT)

KEY = "baffles.0.height"
OBJECTIVES = ("cyclepeak:P1", "cyclepeak:P2", "combined:P1+P2", "peak:P1")
# per resolution: time step and plate thickness (one particle layer)
LEVELS = {0.03: {"solver.dt": 1.5e-3, "baffles.0.thickness": 0.015},
          0.02: {"solver.dt": 1.0e-3, "baffles.0.thickness": 0.014},
          0.01: {"solver.dt": 5.0e-4, "baffles.0.thickness": 0.014}}
EST_HEIGHTS = (0.09, 0.125, 0.15, 0.2, 0.225, 0.26)
# The power check, chosen before it ran (from the 4-pair run and the l0 = 0.03 landscape): heights where
# the reference slope is significant (|z| >= 4) and the 4-pair estimate was not (|z| = 0.34, 1.05), with
# the pairs that (2 s_pair / |slope|)^2 asks for there: 8 at 0.15 m, 16 at 0.2 m.
POWER = ((0.15, 8), (0.2, 16))
# Results edited by hand after their runs (commit 5199c64), with no note at the time; analyse says so
# for as long as the edited file (written before the library reported z) is the one in use.
HAND_EDITED = {"est_exact_l0_0.03.json": "a NaN gradient rewritten as status 'diverged', and 'dof' added",
               "est_windowed_W0.5_l0_0.03.json": "'dof' added"}
SIGMA = 0.025  # m: the smoothing width (a tenth of the 0.05-0.30 m range; 1.5 sweep spacings)


def scene(l0: float, **extra):
    from mpsjax import config

    ov = {"l0": l0, **LEVELS[l0], "solver.precision": "float32", "solver.cg_tol": 1e-6, "run.progress": True}
    ov.update(extra)
    return config.load(os.path.join(ROOT, "configs", "study_case2.toml"), ov)


def parse_list(text: str):
    from mpsjax.traced import parse_values

    return parse_values(text, "--heights")


def tag(l0: float) -> str:
    return f"l0_{l0:g}"


# ----------------------------------------------------------------------------- running
def run_sweep(a, out: str) -> dict:
    """The sweep of --heights with seeds 1..--seeds into out, resumed where out exists."""
    from mpsjax import sweep

    return sweep.sweep(scene(a.l0), KEY, parse_list(a.heights), out, seeds=list(range(1, a.seeds + 1)),
                       resume=os.path.isdir(out))


def step_inputs(a, name: str):
    """(cfg, parsed --objective, path) of a step whose result is the JSON file name under --runs,
    or None when that file exists (a finished step is read back, not rerun)."""
    from mpsjax import objectives

    path = os.path.join(a.runs, name)
    if os.path.exists(path):
        print(f"{path} exists")
        return None
    cfg = scene(a.l0)
    return cfg, objectives.parse(cfg, a.objective), path


def write_json(path: str, data) -> None:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as fh:
        json.dump(data, fh, indent=1)


def cmd_sweep(a) -> None:
    out = os.path.join(a.runs, tag(a.l0))
    res = run_sweep(a, out)
    print(f"sweep {out}: {len(res['members'])} members, {res['failed']} unstable, {res['wall_s']:.0f} s")


def cmd_estimate(a) -> None:
    from mpsjax import estimators, problem

    name = (f"est_{a.estimator}" + (f"_W{a.window_s:g}" if a.estimator == "windowed" else "")
            + (f"_{a.name}" if a.name else "") + f"_{tag(a.l0)}.json")
    if (inputs := step_inputs(a, name)) is None:
        return
    cfg, obj, path = inputs
    heights = parse_list(a.heights) if a.heights else list(EST_HEIGHTS)
    seeds = list(range(1, a.seeds + 1)) if a.seeds else None
    t0 = time.perf_counter()
    res, _ = estimators.estimate(problem.build(cfg), KEY, obj, heights, a.estimator, sigma=SIGMA, pairs=a.pairs,
                                 seeds=seeds, window_s=a.window_s, progress=True)
    out = {"estimator": a.estimator, "objective": a.objective, "l0": a.l0, "window_s": a.window_s,
           "sigma": SIGMA, "wall_s": time.perf_counter() - t0, "points": [r.as_dict() for r in res],
           **({"pairs_label": f"{a.name}, {a.pairs} pairs"} if a.name else {})}
    write_json(path, out)
    print(f"{path}: {out['wall_s']:.0f} s")


def cmd_optimize(a) -> None:
    from mpsjax import optimize

    if (inputs := step_inputs(a, f"opt_{tag(a.l0)}.json")) is None:
        return
    cfg, obj, path = inputs
    res = optimize.optimize(cfg, KEY, obj, (0.05, 0.30), starts=a.starts, iters=a.iters, estimator="smoothed",
                            sigma=SIGMA, pairs=a.pairs, lr=a.lr, progress=True,
                            out_dir=os.path.join(a.runs, f"opt_{tag(a.l0)}"))
    write_json(path, res)
    print(f"{path}: best {res['best']}, {res['cost_forward_runs']} forward-run equivalents")


def cmd_confirm(a) -> None:
    out = os.path.join(a.runs, f"confirm_{tag(a.l0)}")
    res = run_sweep(a, out)
    print(f"confirm {out}: {len(res['members'])} members, {res['wall_s']:.0f} s")


# ----------------------------------------------------------------------------- analysis
def member_objectives(sweep_dir: str) -> list[dict]:
    """Each member of a sweep folder: height, seed, status, and every objective of OBJECTIVES from
    its series.csv (:func:`mpsjax.search.member_rows`)."""
    from mpsjax import config, objectives, search

    cfg = config.load(os.path.join(sweep_dir, "config.toml"))
    rows = search.member_rows(sweep_dir, {s: objectives.parse(cfg, s) for s in OBJECTIVES}, cfg.l0, 0)
    return [{"height": r["value"], "seed": r["seed"], "status": r["status"], **{s: r[s] for s in OBJECTIVES}} for r in rows]


def t975(dof: int) -> float:
    """Student's t 97.5 % quantile for dof degrees of freedom (:func:`mpsjax.search.t975`)."""
    from mpsjax.search import t975 as quantile

    return quantile(dof)


def kernel_slope(h, J, at, sigma):
    """Slope at each of ``at`` of a local linear regression of J on h with Gaussian weights of width sigma."""
    out = []
    for x in np.atleast_1d(at):
        w = np.exp(-0.5 * ((h - x) / sigma) ** 2)
        hb = np.sum(w * h) / w.sum()
        jb = np.sum(w * J) / w.sum()
        out.append(np.sum(w * (h - hb) * (J - jb)) / np.sum(w * (h - hb) ** 2))
    return np.array(out)


def kernel_mean(h, J, at, sigma):
    """Local linear regression value at each of ``at`` (the smoothed landscape)."""
    out = []
    for x in np.atleast_1d(at):
        w = np.exp(-0.5 * ((h - x) / sigma) ** 2)
        hb, jb = np.sum(w * h) / w.sum(), np.sum(w * J) / w.sum()
        s = np.sum(w * (h - hb) * (J - jb)) / np.sum(w * (h - hb) ** 2)
        out.append(jb + s * (x - hb))
    return np.array(out)


def bootstrap(h, J, fn, n=1000, seed=0):
    """fn(h, J) over n resamples of the members within each height: (n, ...) array."""
    rng = np.random.default_rng(seed)
    groups = [np.flatnonzero(h == u) for u in np.unique(h)]
    out = []
    for _ in range(n):
        idx = np.concatenate([rng.choice(g, len(g)) for g in groups])
        out.append(fn(h[idx], J[idx]))
    return np.array(out)


def members_of(a, l0: float, folder: str) -> list[dict]:
    """The members of the sweep folder, or, where it is not on this machine, the rows of the
    committed landscape.csv at that l0 (written by an earlier analyse from the same series)."""
    if os.path.isfile(os.path.join(folder, "sweep.csv")):
        return member_objectives(folder)
    path = os.path.join(a.out, "landscape.csv")
    if not os.path.isfile(path):
        return []
    import csv

    rows = [r for r in csv.DictReader(open(path)) if abs(float(r["l0"]) - l0) < 1e-12]
    if rows:
        print(f"{folder}: not here; l0 = {l0:g} members read from {path}", file=sys.stderr)
    return [{"height": float(r["height"]), "seed": int(r["seed"]), "status": r["status"],
             **{spec: float(r[spec]) for spec in OBJECTIVES}} for r in rows]


def landscape_stats(mem, spec):
    ok = [m for m in mem if m["status"] == "ok"]
    h = np.array([m["height"] for m in ok])
    J = np.array([m[spec] for m in ok])
    u = np.unique(h)
    means = np.array([J[h == x].mean() for x in u])
    counts = np.array([(h == x).sum() for x in u])
    resid = np.concatenate([J[h == x] - J[h == x].mean() for x in u])
    dof = int(np.sum(counts - 1))
    pooled = float(np.sqrt(np.sum(resid ** 2) / dof)) if dof > 0 else float("nan")
    return h, J, u, means, counts, pooled


def cmd_analyse(a) -> None:
    import matplotlib

    from mpsjax import estimators

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(a.out, exist_ok=True)
    main_dir = os.path.join(a.runs, tag(a.l0))
    mem = members_of(a, a.l0, main_dir)
    lines = []
    md = lambda rows, columns: lines.append(_common.markdown_table(rows, columns))  # noqa: E731
    # the landscape table, and the finer resolution's members where that sweep has finished
    conv_dir = os.path.join(a.runs, tag(0.02))
    conv = members_of(a, 0.02, conv_dir) if a.l0 != 0.02 else []
    _common.write_csv([{"l0": f"{l0:g}", "height": f"{m['height']:g}", "seed": m["seed"], "status": m["status"],
                        **{s: f"{m.get(s, float('nan')):.2f}" for s in OBJECTIVES}}
                       for l0, mm in ((a.l0, mem), (0.02, conv)) for m in mm],
                      os.path.join(a.out, "landscape.csv"), ["l0", "height", "seed", "status", *OBJECTIVES])
    lines.append(f"## Landscape: Case 2, l0 = {a.l0:g}, {len(mem)} member-runs of 10 s\n")
    summary, land = {}, []
    for spec in OBJECTIVES:
        h, J, u, means, counts, pooled = landscape_stats(mem, spec)
        ib, iw = int(np.argmin(means)), int(np.argmax(means))
        summary[spec] = {"best": float(u[ib]), "best_mean": float(means[ib]), "pooled_std": pooled,
                         "se_mean": pooled / math.sqrt(counts.mean()), "heights": u.tolist(), "means": means.tolist()}
        land.append({"objective": spec, "best": u[ib], "best_mean": means[ib], "worst": u[iw], "worst_mean": means[iw],
                     "pooled": pooled, "noise_ratio": pooled / (means.max() - means.min())})
    md(land, [("objective", "objective"), ("best height (mean curve), m", ("best", ".3f")), ("its mean, Pa", ("best_mean", ".0f")),
              ("worst height, m", ("worst", ".3f")), ("its mean, Pa", ("worst_mean", ".0f")),
              ("noise floor (pooled std over seeds), Pa", ("pooled", ".0f")),
              ("noise / (max - min of the mean curve)", ("noise_ratio", ".2f"))])
    if conv:
        lines.append(f"\nConvergence: the same objectives at l0 = 0.02 ({len(conv)} member-runs), means over seeds:\n")
        rows = []
        for spec in OBJECTIVES[:3]:
            h2, J2, u2, m2, _, _ = landscape_stats(conv, spec)
            for x, v in zip(u2, m2):
                ref = np.array(summary[spec]["means"])[np.isclose(summary[spec]["heights"], x)]
                main = ref[0] if len(ref) else float(kernel_mean(*landscape_stats(mem, spec)[:2], [x], SIGMA)[0])
                rows.append({"objective": spec, "height": f"{x:.3f}", "main": f"{main:.0f}", "fine": f"{v:.0f}",
                             "diff": f"{100 * (v - main) / main:+.1f}"})
            rank_main = np.argsort([kernel_mean(*landscape_stats(mem, spec)[:2], [x], SIGMA)[0] for x in u2])
            rows.append({"objective": spec, "height": "ranking of these heights (lowest first)",
                         "main": ", ".join(f"{u2[i]:.3f}" for i in rank_main),
                         "fine": ", ".join(f"{u2[i]:.3f}" for i in np.argsort(m2)), "diff": ""})
        md(rows, {"objective": "objective", "height, m": "height", f"l0 = {a.l0:g} mean": "main", "l0 = 0.02 mean": "fine",
                  "difference, %": "diff"})

    # the estimators against the reference slope
    spec = a.objective
    h, J, u, means, counts, pooled = landscape_stats(mem, spec)
    est_rows, est_files = [], {}
    for d in (a.out, a.runs):  # the committed copies, then this machine's runs (which replace them)
        for f in sorted(os.listdir(d)) if os.path.isdir(d) else []:
            if f.startswith("est_") and f.endswith(f"_{tag(a.l0)}.json"):
                est_files[f] = os.path.join(d, f)
    for f, path in sorted(est_files.items()):
        e = json.load(open(path))
        if e["objective"] != spec:
            continue
        label = e["estimator"] + (f" W={e['window_s']:g} s" if e["estimator"] == "windowed" else "") + (
            f" ({e['pairs_label']})" if e.get("pairs_label") else "")
        for p in e["points"]:  # the cost as the library counts it now (runs stored before a re-measured constant)
            p["cost_forward_runs"] = estimators.cost(e["estimator"], p["members"], p.get("mode", "forward"))
            if p.get("grad") is not None and p.get("stderr"):
                p["z"] = p["grad"] / p["stderr"]
            est_rows.append((label, p))
    at = np.array(sorted({p["at"] for _, p in est_rows})) if est_rows else np.array(EST_HEIGHTS)
    ref = kernel_slope(h, J, at, SIGMA)
    boot = bootstrap(h, J, lambda hh, jj: kernel_slope(hh, jj, at, SIGMA))
    ref_se = boot.std(axis=0)
    lo, hi = np.percentile(boot, [2.5, 97.5], axis=0)
    lines.append(f"\n## Estimators against the landscape's smoothed slope ({spec}, sigma = {SIGMA} m)\n")
    lines.append("Reference: slope of the Gaussian-weighted local linear fit of all members (width sigma), "
                 "95 % bootstrap band. An estimator's interval is grad +- t(0.975, dof) standard errors, Student's t over its "
                 "pairs or seeds (none: a point).\n")
    verdict, csv_rows, md_rows = {}, [], []
    for label, p in est_rows:
        k = int(np.argmin(np.abs(at - p["at"])))
        g, se = p["grad"], p["stderr"]
        checked = abs(ref[k]) > 2 * ref_se[k]
        v = verdict.setdefault(label, {"checked": 0, "sign_ok": 0, "overlap": 0, "n": 0, "cost": 0.0})
        v["n"] += 1
        v["checked"] += int(checked)
        v["cost"] += p["cost_forward_runs"]
        if g is None:  # no gradient (the tangent overflowed, or the runs failed): fails both checks
            sign_ok, overlap = False, False
        else:
            sign_ok = (np.sign(g) == np.sign(ref[k])) if checked else None
            half = t975(p.get("dof", 0)) * se if se is not None else 0.0
            overlap = bool(g + half >= lo[k] and g - half <= hi[k])
            v["sign_ok"] += int(bool(sign_ok))
            v["overlap"] += int(overlap)
        z = p.get("z")
        sig = z is not None and abs(z) >= 2
        v["significant"] = v.get("significant", 0) + int(bool(checked and sig))
        v["sign_sig_ok"] = v.get("sign_sig_ok", 0) + int(bool(checked and sig and sign_ok))
        csv_rows.append({"estimator": label, "height": f"{p['at']:g}", "ref_slope": f"{ref[k]:.1f}", "ref_lo": f"{lo[k]:.1f}",
                         "ref_hi": f"{hi[k]:.1f}", "ref_z": f"{ref[k] / ref_se[k]:.2f}", "grad": "" if g is None else f"{g:.1f}",
                         "stderr": "" if g is None or se is None else f"{se:.1f}", "z": "" if z is None else f"{z:.2f}",
                         "sign_checked": int(checked),
                         "sign_ok": "" if sign_ok is None else int(sign_ok), "overlap": int(overlap),
                         "cost": f"{p['cost_forward_runs']:g}"})
        md_rows.append({"estimator": label, "height": f"{p['at']:.3f}",
                        "ref": f"{ref[k]:.0f} [{lo[k]:.0f}, {hi[k]:.0f}] (z {ref[k] / ref_se[k]:+.1f})",
                        "grad": f"none ({p['status']})" if g is None else f"{g:.0f}",
                        "stderr": "-" if g is None or se is None else f"{se:.0f}",
                        "z": "-" if z is None else f"{z:+.2f}",
                        "sign": ("NO" if checked else "-") if g is None else ("-" if sign_ok is None else ("yes" if sign_ok else "NO")),
                        "overlap": "yes" if overlap else "NO", "cost": f"{p['cost_forward_runs']:g}"})
    _common.write_csv(csv_rows, os.path.join(a.out, "estimators.csv"),
                      ["estimator", "height", "ref_slope", "ref_lo", "ref_hi", "ref_z", "grad", "stderr", "z", "sign_checked",
                       "sign_ok", "overlap", "cost"])
    md(md_rows, {"estimator": "estimator", "height, m": "height", "reference slope, Pa/m [95 %] (z)": "ref",
                 "estimate, Pa/m": "grad", "stderr": "stderr", "z = estimate / stderr": "z",
                 "sign ok (where reference beyond 2 se)": "sign",
                 "intervals overlap": "overlap", "cost, forward-run equivalents": "cost"})
    lines.append("")
    md([{"estimator": label, **v} for label, v in verdict.items()], {
        "estimator": "estimator", "points": "n", "sign agreement where checked": lambda v: f"{v['sign_ok']}/{v['checked']}",
        "of those, estimate significant (|z| >= 2) and right": lambda v: f"{v['sign_sig_ok']}/{v['checked']}",
        "interval overlap": lambda v: f"{v['overlap']}/{v['n']} ({100 * v['overlap'] / v['n']:.0f} %)",
        "cost per point, forward-run equivalents": lambda v: f"{v['cost'] / v['n']:g}"})
    for f, path in sorted(est_files.items()):
        e = json.load(open(path))
        if f in HAND_EDITED and not any("z" in p for p in e["points"]):
            lines.append(f"\nRecords: `{f}` was edited by hand after its run (commit 5199c64: {HAND_EDITED[f]}); "
                         "rerun its `estimate` command to replace it.\n")
    lines.append("\nRandom signs would agree at all of 4 checked heights one time in 16: agreement counts only where "
                 "the estimate itself is significant. Costs are the library's count (estimators.TANGENT_COST: a tangent is "
                 "0.9 primal member-runs in exact and 1.8 in windowed, measured on the runs of commit 5199c64 alone on the "
                 "2 cores: 12 exact members 472 s, 12 windowed 680-721 s, 48 primal 1,005 s). The re-runs of exact and "
                 "windowed W = 0.5 s and the power check ran later beside other work, and time nothing; the re-runs "
                 "reproduce the stored values and gradients bitwise.\n")
    # how many pairs a significant sign needs at this noise floor (the smoothed estimator's per-pair spread)
    need = []
    for label, p in est_rows:
        if p.get("pairs") and p.get("stderr") and p.get("grad") is not None:
            k = int(np.argmin(np.abs(at - p["at"])))
            s_pair = p["stderr"] * math.sqrt(p["pairs"])
            if abs(ref[k]) > 2 * ref_se[k]:
                need.append({"estimator": label, "height": f"{p['at']:.3f}", "ref": f"{ref[k]:.0f}", "s_pair": f"{s_pair:.0f}",
                             "pairs": p["pairs"], "need": math.ceil((2 * s_pair / abs(ref[k])) ** 2)})
    if need:
        lines.append("Pairs for a significant sign (|z| >= 2 at the reference slope): n >= (2 s_pair / |slope|)^2, s_pair "
                     "= stderr sqrt(pairs) from the run (itself an estimate from its pairs):\n")
        md(need, {"estimator": "estimator", "height, m": "height", "reference slope, Pa/m": "ref",
                  "per-pair spread s_pair, Pa/m": "s_pair", "pairs run": "pairs", "pairs needed": "need"})

    # the optimiser
    opt_path = os.path.join(a.runs, f"opt_{tag(a.l0)}.json")
    if not os.path.exists(opt_path):  # the committed copy
        opt_path = os.path.join(a.out, f"opt_{tag(a.l0)}.json")
    if os.path.exists(opt_path):
        o = json.load(open(opt_path))
        best_mean = summary[o["objective"]]["best"]
        spacing = float(np.diff(u).mean())
        finals = [f_["param"] for f_ in o["final"]]
        lines.append(f"\n## Placement: `optimize --estimator smoothed` ({o['objective']}) from {len(finals)} starts\n")
        lines.append(f"Final heights {', '.join(f'{x:.3f}' for x in finals)} m; best evaluated {o['best']['param']:.3f} m; "
                     f"the landscape's best (mean curve) {best_mean:.3f} m, sweep spacing {spacing:.4f} m. "
                     f"Cost: {o['cost_forward_runs']:g} forward-run equivalents against the sweep's {len(mem)}.")
        within = [abs(x - best_mean) <= spacing + 1e-9 for x in finals]
        lines.append(f"Starts that end within one spacing of the best: {sum(within)}/{len(within)}.")
        steps = [h for h in o["history"] if h["iteration"] < o["iterations"] and h.get("grad") is not None and h.get("stderr")]
        weak = [h for h in steps if abs(h["grad"] / h["stderr"]) < 2]
        lines.append(f"Gradients that steered a step: {len(steps)}; of them {len(weak)} had |z| = |g / stderr| < 2 "
                     + ("(this run predates the significance rule: Adam stepped on all of them). " if "min_z" not in o else
                        f"(held or shrunk by the significance rule, min_z = {o['min_z']:g}). ")
                     + "Per start: " + "; ".join(
                         f"start {s_}: " + " -> ".join(f"{h['param']:.3f} (J {h['objective']:.0f}, z {h['grad'] / h['stderr']:+.1f})"
                                                       for h in o["history"] if h["start"] == s_ and h.get("stderr"))
                         for s_ in sorted({h["start"] for h in o["history"]})) + ".")
        summary["optimize"] = {"finals": finals, "best": o["best"], "cost": o["cost_forward_runs"], "within": within}
    # the confirmation of the chosen height and its neighbours at a finer resolution
    for l0c in (0.01,):
        cdir = os.path.join(a.runs, f"confirm_{tag(l0c)}")
        if not os.path.isfile(os.path.join(cdir, "sweep.csv")):
            lines.append(f"\n## Confirmation at l0 = {l0c:g}\n")
            lines.append("Superseded by the multi-fidelity search, which runs l0 = 0.02, 0.014 and 0.01 with seeds and "
                         "brackets: [../design_search/](../design_search/README.md). (The earlier confirmation, 3 member-runs "
                         "of one realisation each at 0.233, 0.25 and 0.267 m, is in git history, commit 5199c64.)")
            continue
        cm = member_objectives(cdir)
        wall = json.load(open(os.path.join(cdir, "summary.json")))["wall_s"]
        lines.append(f"\n## Confirmation at l0 = {l0c:g}: the chosen height and its two neighbours\n")
        lines.append(f"{len(cm)} member-runs of 10 s (seed {', '.join(str(m['seed']) for m in cm)}), {wall / 60:.1f} min "
                     f"on 2 cores. One realisation each: its noise is about the landscape's noise floor.\n")
        conf, rows = {}, []
        for cspec in OBJECTIVES[:3]:
            hh = np.array([m["height"] for m in cm if m["status"] == "ok"])
            jj = np.array([m[cspec] for m in cm if m["status"] == "ok"])
            hs, Js, us, ms, _, _ = landscape_stats(mem, cspec)
            coarse = [float(ms[np.argmin(np.abs(us - x))]) for x in hh]
            r_f = ", ".join(f"{hh[i]:.3f}" for i in np.argsort(jj))
            r_c = ", ".join(f"{hh[i]:.3f}" for i in np.argsort(coarse))
            rows += [{"objective": cspec, "height": x, "fine": v, "coarse": c, "rank_fine": r_f, "rank_coarse": r_c}
                     for x, v, c in zip(hh, jj, coarse)]
            conf[cspec] = {"heights": hh.tolist(), "fine": jj.tolist(), "coarse": coarse, "same_ranking": r_f == r_c,
                          "best_fine": float(hh[np.argmin(jj)])}
        md(rows, {"objective": "objective", "height, m": ("height", ".3f"), f"l0 = {l0c:g}": ("fine", ".0f"),
                  f"l0 = {a.l0:g}, mean over seeds": ("coarse", ".0f"), f"ranking at l0 = {l0c:g} (lowest first)": "rank_fine",
                  f"ranking at l0 = {a.l0:g}": "rank_coarse"})
        summary["confirm"] = {"l0": l0c, "wall_s": wall, "objectives": conf}
    with open(os.path.join(a.out, "summary.json"), "w") as fh:
        json.dump({"objectives": summary, "estimators": verdict}, fh, indent=1)
    with open(os.path.join(a.out, "README.md"), "w") as fh:
        fh.write("# Design landscape (written by `python experiments/design_landscape.py analyse`)\n\n" + "\n".join(lines) + "\n")
    print("\n".join(lines))

    # the figure: landscape with bands, and the slopes
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 8), sharex=True)
    grid = np.linspace(u.min(), u.max(), 200)
    a1.plot(h, J, ".", color="0.6", ms=4, label="members (seeds)")
    se_mean = pooled / np.sqrt(counts)
    a1.errorbar(u, means, yerr=1.96 * se_mean, fmt="o", color="C0", ms=4, capsize=2, label="mean over seeds, 95 %")
    kb = bootstrap(h, J, lambda hh, jj: kernel_mean(hh, jj, grid, SIGMA), n=300)
    a1.fill_between(grid, *np.percentile(kb, [2.5, 97.5], axis=0), color="C0", alpha=0.2)
    a1.plot(grid, kernel_mean(h, J, grid, SIGMA), "C0-", label=f"smoothed (sigma {SIGMA} m), 95 % bootstrap")
    if conv:
        h2, J2, u2, m2, _, _ = landscape_stats(conv, spec)
        a1.plot(u2, m2, "s", color="C3", ms=5, label="l0 = 0.02, mean over seeds")
    a1.set_ylabel(f"{spec}, Pa")
    a1.set_title(f"Case 2 roll, baffle height: l0 = {a.l0:g}, {len(mem)} member-runs of 10 s")
    a1.legend(fontsize=8)
    a1.grid(alpha=0.3)
    kb = bootstrap(h, J, lambda hh, jj: kernel_slope(hh, jj, grid, SIGMA), n=300)
    a2.fill_between(grid, *np.percentile(kb, [2.5, 97.5], axis=0), color="C0", alpha=0.2)
    a2.plot(grid, kernel_slope(h, J, grid, SIGMA), "C0-", label="reference slope (landscape)")
    sl = kernel_slope(h, J, grid, SIGMA)
    ylim = (min(-3 * np.abs(sl).max(), -1), 3 * np.abs(sl).max() + 1)
    for j, label in enumerate(verdict):
        pts = [(p["at"], p["grad"], p["stderr"] or 0.0) for lb, p in est_rows if lb == label and p["grad"] is not None]
        if not pts:
            a2.plot([], [], " ", label=f"{label}: no gradient (tangent overflow)")
            continue
        x, g, s = (np.array(v) for v in zip(*pts))
        off = (j - len(verdict) / 2) * 0.002
        off_axis = int(np.sum((g < ylim[0]) | (g > ylim[1])))
        a2.errorbar(x + off, g, yerr=s, fmt="o", ms=4, capsize=2, color=f"C{j + 1}",
                    label=label + " (+- 1 stderr)" + (f"; {off_axis} of {len(g)} off the axis" if off_axis else ""))
    a2.axhline(0, color="k", lw=0.5)
    a2.set_ylim(*ylim)
    a2.set_xlabel("baffle height, m")
    a2.set_ylabel("d/dh, Pa/m")
    a2.legend(fontsize=8)
    a2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "landscape.png"), dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("step", choices=["sweep", "estimate", "optimize", "confirm", "analyse"])
    ap.add_argument("--l0", type=float, default=0.03, choices=sorted(LEVELS))
    ap.add_argument("--heights", default=None, help="start:stop:count or a list (sweep default 0.05:0.30:16)")
    ap.add_argument("--seeds", type=int, default=None, help="realisations per height (seeds 1..N)")
    ap.add_argument("--estimator", default="smoothed")
    ap.add_argument("--objective", default="cyclepeak:P1")
    ap.add_argument("--pairs", type=int, default=4)
    ap.add_argument("--name", default=None, help="estimate: a label in the result's file name (e.g. power)")
    ap.add_argument("--window-s", type=float, default=0.5)
    ap.add_argument("--starts", type=int, default=3)
    ap.add_argument("--iters", type=int, default=4)
    ap.add_argument("--lr", type=float, default=None)
    ap.add_argument("--runs", default=os.environ.get("MPSJAX_DESIGN_RUNS", os.path.join(ROOT, "runs", "design")))
    _common.add_common_args(ap, out=_common.RESULTS / "design")
    ap.add_argument("--cpu-devices", type=int, default=0, help="host CPU devices (0: one per core)")
    a = ap.parse_args(argv)
    import jax

    from mpsjax.cli import cpu_device_count

    try:  # members split over one CPU device per core (ignored on a GPU; fails once JAX has started)
        jax.config.update("jax_num_cpu_devices", cpu_device_count(a.cpu_devices, 64))
    except RuntimeError:
        pass
    _common.setup(x64=False)  # the scene is float32
    if a.step == "sweep":
        a.heights = a.heights or "0.05:0.30:16"
        a.seeds = a.seeds or 3
    if a.step == "confirm":
        a.seeds = a.seeds or 1
    {"sweep": cmd_sweep, "estimate": cmd_estimate, "optimize": cmd_optimize, "confirm": cmd_confirm,
     "analyse": cmd_analyse}[a.step](a)
    return 0


if __name__ == "__main__":
    sys.exit(main())
