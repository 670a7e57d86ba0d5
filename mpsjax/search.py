"""Multi-fidelity search over one design value: coarse levels rule heights out, finer levels run
only what is left, and every level's answer says how sure it is.

A *level* is a particle spacing l0 with its config (time step, plate thickness, precision), a
number of seeds per height and caps on heights and seeds.  The search (:func:`run`):

1. The coarsest level sweeps its whole grid with seeds 1..n (realisations, ``run.seed``).
2. Before each finer level, a surrogate (:mod:`mpsjax.surrogate`: a GP over (value, ln l0) with
   the levels' measured noise) is fitted to every member so far and predicts that level.  Its
   *contenders* are the grid values in the 95 % credible set of the minimiser (posterior draws
   of the landscape at that level: a shift of the whole level cancels), for any objective.  The
   level runs, for each objective, the most probable minimiser and its neighbours one
   ``bracket`` step either side, then further contenders by their probability, up to
   ``max_heights``.  (Within a level's own members, :func:`contenders` rules values out by
   their intervals: the lower end above the best upper end.)
3. After a level's round: while the best evaluated value of an objective lacks an evaluated
   neighbour on a side (inside the bounds), a round adds it (``max_rounds``).  Then, where a
   mean's standard error exceeds a third of the difference it decides (the best against its
   bracketing neighbours: :func:`seeds_needed`), a round adds seeds to those three values, up to
   ``max_seeds``.  What was reached is reported, not assumed.

Every round is one :func:`mpsjax.sweep.sweep` into ``runs/l0_X/round_R`` (resumed from its
checkpoints), and a finished level writes ``levels/l0_X.csv`` (one row per member: l0, value,
seed, round, status, each objective) and ``levels/l0_X.json`` (its plan: the surrogate's
predictions and hyperparameters; its rounds: why, values, seeds, members, wall time).  A restarted search reads finished levels back and
replays the plan of an unfinished one from its finished rounds: the plan depends only on the
members, so it is the same plan.  Objectives are computed afterwards from each member's
series.csv, so one search serves several objectives.
"""
from __future__ import annotations

import csv
import json
import math
import os
import sys
from typing import NamedTuple

import numpy as np

from .config import Config, ConfigError

Z95 = 1.959964  # the two-sided 95 % normal quantile
CREDIBLE_MASS = 0.95  # a finer level's contenders: the surrogate's 95 % credible set of the minimiser


class Level(NamedTuple):
    """One fidelity: spacing l0 (m), its config (everything but the design value and seed),
    seeds per height in the first round, at most max_heights values (brackets may add to them),
    at most max_seeds seeds per value (top-up rounds), at most max_rounds rounds."""

    l0: float
    cfg: Config
    seeds: int = 2
    max_heights: int = 6
    max_seeds: int = 4
    max_rounds: int = 4


# ----------------------------------------------------------------------------- statistics
def t975(dof: int) -> float:
    """Student's t 97.5 % quantile for dof >= 1 degrees of freedom (inf for dof < 1)."""
    if dof < 1:
        return float("inf")
    table = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262,
             10: 2.228, 12: 2.179, 15: 2.131, 20: 2.086, 30: 2.042, 60: 2.000}
    return table[max(k for k in table if k <= dof)] if dof <= 60 else Z95


def level_table(rows: list[dict], spec: str) -> dict:
    """Per value of one level's members (rows with 'value', 'status', spec): 'values' (H,),
    'means' (H,), 'counts' (H,), 'pooled_std' (the within-value std pooled over the level; nan
    without dof), 'dof', 'se' (H,) = pooled_std / sqrt(count)."""
    ok = [r for r in rows if r["status"] == "ok" and math.isfinite(r[spec])]
    v = np.array([r["value"] for r in ok], float)
    J = np.array([r[spec] for r in ok], float)
    u = np.unique(v)
    means = np.array([J[v == x].mean() for x in u])
    counts = np.array([(v == x).sum() for x in u])
    resid = np.concatenate([J[v == x] - J[v == x].mean() for x in u]) if len(u) else np.zeros(0)
    dof = int(np.sum(counts - 1))
    pooled = float(np.sqrt(np.sum(resid ** 2) / dof)) if dof > 0 else float("nan")
    return {"values": u, "means": means, "counts": counts, "pooled_std": pooled, "dof": dof,
            "se": pooled / np.sqrt(np.maximum(counts, 1))}


def contenders(lcb, ucb) -> np.ndarray:
    """(H,) bool: the values whose lower bound lies at or below the smallest upper bound (those
    that could still be the minimum at this confidence)."""
    lcb, ucb = np.asarray(lcb, float), np.asarray(ucb, float)
    return lcb <= np.min(ucb)


def seeds_needed(std: float, gap: float, fraction: float = 1 / 3) -> int:
    """The seeds per value for a mean's standard error std / sqrt(n) to be at most ``fraction``
    of ``gap`` (the difference it decides): ceil((std / (fraction * gap))^2); a large number when
    gap <= 0."""
    if not (gap > 0 and math.isfinite(std)):
        return 10 ** 6
    return max(1, math.ceil((std / (fraction * gap)) ** 2))


def neighbours(values, best: float) -> tuple[float | None, float | None]:
    """The nearest evaluated value below and above ``best`` (None where there is none)."""
    v = np.asarray(values, float)
    below, above = v[v < best - 1e-9], v[v > best + 1e-9]
    return (float(below.max()) if len(below) else None, float(above.min()) if len(above) else None)


def snap(x: float, grid) -> float:
    grid = np.asarray(grid, float)
    return float(grid[int(np.argmin(np.abs(grid - x)))])


def answer(rows: list[dict], spec: str, bounds) -> dict:
    """One level's answer for one objective: the best evaluated value and its mean with a 95 %
    interval (Student's t on the pooled std), the values not ruled out (their interval's lower
    end at or below the best's upper end), the bracketing neighbours and whether each is higher
    (and by how many standard errors of the difference), and the standard error against the
    difference it decides."""
    t = level_table(rows, spec)
    if not len(t["values"]):
        return {"objective": spec, "best": None}
    i = int(np.argmin(t["means"]))
    q = t975(t["dof"])
    half = q * t["se"]
    lo_b, hi_b = neighbours(t["values"], t["values"][i])
    out = {"objective": spec, "best": float(t["values"][i]), "best_mean": float(t["means"][i]),
           "best_half95": float(half[i]), "pooled_std": t["pooled_std"], "dof": t["dof"],
           "seeds_at_best": int(t["counts"][i]),
           "not_ruled_out": [float(x) for x in t["values"][contenders(t["means"] - half, t["means"] + half)]],
           "values": t["values"].tolist(), "means": t["means"].tolist(), "counts": t["counts"].tolist()}
    gaps = []
    for side, nb in (("below", lo_b), ("above", hi_b)):
        if nb is None:
            out[side] = None
            continue
        j = int(np.argmin(np.abs(t["values"] - nb)))
        d = float(t["means"][j] - t["means"][i])
        se_d = float(math.hypot(t["se"][i], t["se"][j]))
        out[side] = {"value": nb, "mean": float(t["means"][j]), "diff": d, "z": d / se_d if se_d > 0 else float("nan")}
        gaps.append(d)
    out["bracketed"] = all(out[s] is not None and out[s]["diff"] > 0 for s in ("below", "above"))
    out["bracketed_significant"] = all(out[s] is not None and out[s]["z"] >= 2 for s in ("below", "above"))
    gap = min(gaps) if gaps else float("nan")
    out["decided_gap"] = gap
    out["se_over_gap"] = float(t["se"][i] / gap) if gaps and gap > 0 else float("nan")
    out["seeds_needed"] = seeds_needed(t["pooled_std"], gap) if gaps else None
    return out


# ----------------------------------------------------------------------------- members
def member_rows(sweep_dir: str, objectives_: dict, l0: float, round_: int) -> list[dict]:
    """The members of a finished sweep folder: l0, value, seed, round, status and each objective
    (``objectives_``: {spec: parsed Objective}) from its series.csv (nan when not ok)."""
    from . import config as config_mod, io
    from . import objectives as obj_mod

    cfg = config_mod.load(os.path.join(sweep_dir, "config.toml"))
    with open(os.path.join(sweep_dir, "sweep.csv"), encoding="utf-8") as fh:
        table = list(csv.DictReader(fh))
    key = [c for c in table[0] if c not in ("seed", "status")][0] if table else None
    out = []
    for i, r in enumerate(table):
        m = {"l0": l0, "value": float(r[key]), "seed": int(r.get("seed", 0)), "round": round_, "status": r["status"]}
        for spec, obj in objectives_.items():
            m[spec] = float("nan")
        if r["status"] == "ok":
            ser = io.read_series(os.path.join(sweep_dir, "members", f"{i:03d}", "series.csv"))
            P = np.stack([np.asarray(ser[p.name], float) for p in cfg.probes], axis=1)
            t = np.asarray(ser["time"], float)
            for spec, obj in objectives_.items():
                m[spec] = float(obj_mod.evaluate_rows(obj, cfg, P, t))
        out.append(m)
    return out


def write_level(path: str, rows: list[dict], specs) -> None:
    from . import io

    cols = ["l0", "value", "seed", "round", "status", *specs]
    fmt = lambda v: repr(float(v)) if isinstance(v, float) else str(v)  # noqa: E731  (exact round trip: a resumed plan is the same plan)
    lines = [",".join(cols)] + [",".join(fmt(r[c]) for c in cols) for r in rows]
    io.write_text_atomic(path, "\n".join(lines) + "\n")


def read_level(path: str, specs) -> list[dict]:
    with open(path, encoding="utf-8") as fh:
        return [{"l0": float(r["l0"]), "value": float(r["value"]), "seed": int(r["seed"]), "round": int(r["round"]),
                 "status": r["status"], **{s: float(r[s]) for s in specs}} for r in csv.DictReader(fh)]


# ----------------------------------------------------------------------------- planning
def surrogate_of(rows: list[dict], spec: str, bounds):
    """The surrogate (:func:`mpsjax.surrogate.fit`) of objective ``spec`` over members ``rows`` of
    any levels, each member's noise its level's pooled variance over seeds (the largest level's
    where a level has no degrees of freedom)."""
    from . import surrogate

    ok = [r for r in rows if r["status"] == "ok" and math.isfinite(r[spec])]
    noise = {}
    for l0 in sorted({r["l0"] for r in ok}):
        std = level_table([r for r in ok if r["l0"] == l0], spec)["pooled_std"]
        noise[l0] = std ** 2 if math.isfinite(std) else float("nan")
    finite = [v for v in noise.values() if math.isfinite(v)]
    fallback = max(finite) if finite else 1.0
    nv = [noise[r["l0"]] if math.isfinite(noise[r["l0"]]) else fallback for r in ok]
    return surrogate.fit([r["value"] for r in ok], [r["l0"] for r in ok], [r[spec] for r in ok], nv, bounds)


def plan_level(prior: list[dict], level: Level, specs, grid, bracket: float, bounds, coarse_grid=None) -> dict:
    """The first round of a finer level from every member of the coarser levels (``prior``):
    {'values': [...], 'predictions': {spec: {'mean', 'sd', 'p_min' (posterior probability of being
    the minimiser), 'contender'} over grid}, 'hyper'}.  The first objective's most probable
    minimiser and its bracket are always run; the other objectives' and the further contenders
    (by probability) while there is room in max_heights.  The coarsest level (no prior) runs
    ``coarse_grid`` (default: the whole grid)."""
    from . import surrogate

    grid = np.asarray(grid, float)
    if not prior:
        return {"values": [float(x) for x in (grid if coarse_grid is None else coarse_grid)], "predictions": {}, "hyper": {}}
    required, ranked, preds, hyper = [], {}, {}, {}
    for n_spec, spec in enumerate(specs):
        s = surrogate_of(prior, spec, bounds)
        mu, sd = surrogate.predict(s, grid, level.l0)
        con, prob = surrogate.credible_minimisers(s, grid, level.l0, CREDIBLE_MASS)
        preds[spec] = {"mean": mu.tolist(), "sd": sd.tolist(), "p_min": prob.tolist(), "contender": con.tolist()}
        hyper[spec] = s.hyper
        b = float(grid[int(np.argmax(prob))])
        for x in (b, b - bracket, b + bracket):
            if bounds[0] - 1e-9 <= x <= bounds[1] + 1e-9:
                x = snap(x, grid)
                if x not in required and (n_spec == 0 or len(required) < level.max_heights):
                    required.append(x)
        for x, pr, c in zip(grid, prob, con):
            if c:
                ranked[float(x)] = max(ranked.get(float(x), 0.0), float(pr))
    values = list(required)
    for x, _ in sorted(ranked.items(), key=lambda kv: -kv[1]):
        if len(values) >= level.max_heights:
            break
        if x not in values:
            values.append(x)
    return {"values": sorted(values), "predictions": preds, "hyper": hyper}


def plan_round(rows: list[dict], level: Level, specs, grid, bracket: float, bounds, round_: int) -> dict | None:
    """The next round of a level from its members so far: missing bracket neighbours first, then
    seeds for the best and its neighbours where se > gap / 3 (up to max_seeds); None when done.
    Returns {'values': [...], 'seeds': {value: [seeds]}, 'why': text}."""
    if round_ >= level.max_rounds:
        return None
    grid = np.asarray(grid, float)
    answers = [answer(rows, spec, bounds) for spec in specs]
    missing = []
    for a in answers:
        if a["best"] is None:
            continue
        for side, sign in (("below", -1), ("above", 1)):
            x = a["best"] + sign * bracket
            if a[side] is None and bounds[0] - 1e-9 <= x <= bounds[1] + 1e-9 and snap(x, grid) not in missing:
                missing.append(snap(x, grid))
    if missing:
        return {"values": missing, "seeds": {x: list(range(1, level.seeds + 1)) for x in missing},
                "why": "bracket: an evaluated neighbour on both sides of the best"}
    top = {}
    for a in answers:
        need = a.get("seeds_needed")
        if a["best"] is None or need is None:
            continue
        target = min(need, level.max_seeds)
        for x in [a["best"]] + [a[s]["value"] for s in ("below", "above") if a[s]]:
            have = sorted(r["seed"] for r in rows if abs(r["value"] - x) < 1e-9)
            if len(have) < target:
                start = max(have) + 1 if have else 1
                top[x] = max(top.get(x, []), list(range(start, start + target - len(have))), key=len)
    if top:
        return {"values": sorted(top), "seeds": top, "why": "seeds: standard error above a third of the decided gap"}
    return None


# ----------------------------------------------------------------------------- set-up (the command line's)
def grids_of(values, refine: int = 2):
    """From the coarsest level's values (evenly spaced, at least 3): (coarse (H,), grid
    (refine (H - 1) + 1,) the values a finer level may run, bounds (lo, hi), bracket = the coarse
    spacing).  ConfigError naming --values otherwise."""
    v = np.asarray(values, float)
    if len(v) < 3 or np.any(np.diff(v) <= 0) or not np.allclose(np.diff(v), v[1] - v[0], rtol=1e-6, atol=0.0):
        raise ConfigError("--values", list(values), "must be at least 3 increasing, evenly spaced values "
                                                    "(start:stop:count, count >= 3): the coarsest level's grid")
    coarse = np.round(v, 9)
    grid = np.round(np.linspace(v[0], v[-1], refine * (len(v) - 1) + 1), 9)
    return coarse, grid, (float(v[0]), float(v[-1])), float(v[1] - v[0])


def parse_levels(text: str) -> list[float]:
    """'0.03,0.02,...' -> the levels' l0 (m), coarse to fine; ConfigError naming --levels otherwise."""
    try:
        l0s = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        l0s = []
    if not l0s or any(not (0.001 <= x <= 0.1) for x in l0s) or any(b >= a for a, b in zip(l0s, l0s[1:])):
        raise ConfigError("--levels", text, "must be particle spacings l0 in [0.001, 0.1] m, coarse to fine "
                                            "(decreasing), e.g. 0.03,0.02")
    return l0s


def parse_level_sets(texts, l0s) -> dict:
    """['L0:KEY=VALUE', ...] -> {l0: {key: value}} for levels in ``l0s``; ConfigError naming
    --level-set otherwise."""
    from .config import parse_override

    out = {x: {} for x in l0s}
    for t in texts:
        head, sep, rest = t.partition(":")
        try:
            x = float(head)
        except ValueError:
            sep = ""
        if not sep:
            raise ConfigError("--level-set", t, "must be L0:KEY=VALUE, L0 one of --levels")
        match = [y for y in l0s if abs(y - x) <= 1e-9]
        if not match:
            raise ConfigError("--level-set", t, f"names l0 = {x:g}, which is not one of --levels {', '.join(f'{y:g}' for y in l0s)}")
        try:
            k, v = parse_override(rest)
        except ConfigError:
            raise ConfigError("--level-set", t, "must be L0:KEY=VALUE, KEY a dotted config key, VALUE a TOML value") from None
        out[match[0]][k] = v
    return out


def report(result: dict, bounds) -> list[dict]:
    """Each level's answers (:func:`answer`) for each objective of a :func:`run` result:
    [{'l0', 'members', 'failed', 'answers': {spec: answer}}], coarse to fine."""
    out = []
    for lv in result["levels"]:
        rows = lv["rows"]
        out.append({"l0": lv["l0"], "members": len(rows), "failed": sum(r["status"] != "ok" for r in rows),
                    "answers": {s: answer(rows, s, bounds) for s in result["specs"]}})
    return out


SEARCH_OWNED = ("levels", "runs", "search.json", "answer.json")


def claim(out: str, record: dict, *, overwrite: bool = False) -> None:
    """Make ``out`` ready for the search that ``record`` describes (its config and settings):
    a new or empty folder, or one holding the same search (continued); one holding another search,
    or other files, is a ConfigError naming --out unless ``overwrite`` (which removes only what a
    search wrote there).  Writes out/search.json."""
    import shutil

    if os.path.exists(out) and not os.path.isdir(out):
        raise ConfigError("--out", out, "is a file, not a folder")
    entries = sorted(os.listdir(out)) if os.path.isdir(out) else []
    path = os.path.join(out, "search.json")
    if entries and not overwrite:
        if not os.path.isfile(path):
            raise ConfigError("--out", out, f"is not empty ({', '.join(entries[:3])}{', ...' if len(entries) > 3 else ''}) "
                                            "and holds no search: choose another folder, or give --overwrite")
        with open(path, encoding="utf-8") as fh:
            old = json.load(fh)
        differ = [k for k in sorted(set(old) | set(record)) if old.get(k) != record.get(k)]
        if differ:
            raise ConfigError("--out", out, f"holds a search with other settings ({', '.join(differ)}): give --overwrite "
                                            "to replace it, or its own command to continue it")
        return
    if overwrite:
        for n in SEARCH_OWNED:
            q = os.path.join(out, n)
            if os.path.isdir(q):
                shutil.rmtree(q)
            elif os.path.exists(q):
                os.remove(q)
    os.makedirs(out, exist_ok=True)
    with open(path + ".tmp", "w", encoding="utf-8") as fh:
        json.dump(record, fh, indent=1)
    os.replace(path + ".tmp", path)


def describe(a: dict) -> str:
    """One line of an :func:`answer` for a person: the best value with its 95 % interval, the
    neighbours and how far above it they are (in standard errors of the difference), what is
    not ruled out, and the seeds the one-third rule asks for."""
    if a.get("best") is None:
        return "no member ran"
    parts = [f"best {a['best']:.4g}: {a['best_mean']:.5g} +/- {a['best_half95']:.3g} (95 %, {a['seeds_at_best']} seeds)"]
    for side in ("below", "above"):
        nb = a[side]
        parts.append(f"{side} {nb['value']:.4g}: {nb['diff']:+.4g} (z {nb['z']:.1f})" if nb else f"nothing evaluated {side}")
    parts.append("bracketed" + (" significantly (z >= 2 both sides)" if a["bracketed_significant"] else
                                " (not significantly)") if a["bracketed"] else "not bracketed")
    parts.append("not ruled out: " + ", ".join(f"{x:.4g}" for x in a["not_ruled_out"]))
    if a.get("seeds_needed") is not None:
        parts.append(f"seeds for se <= gap / 3: {a['seeds_needed'] if a['seeds_needed'] < 10 ** 6 else 'no gap'}")
    return "; ".join(parts)


# ----------------------------------------------------------------------------- running
def _run_round(level: Level, key: str, values, seeds: dict, out: str, progress: bool):
    """One round: a sweep per distinct seed list (values with the same list share a call)."""
    from . import sweep as sweep_mod

    groups = {}
    for x in values:
        groups.setdefault(tuple(seeds[x]), []).append(x)
    dirs = []
    for g, (sd, vals) in enumerate(sorted(groups.items())):
        d = os.path.join(out, f"group_{g}")
        done = os.path.isfile(os.path.join(d, "summary.json")) and _finished(d, len(vals) * len(sd))
        if not done:
            sweep_mod.sweep(level.cfg, key, vals, d, seeds=list(sd), resume=os.path.isdir(d), progress=progress)
        dirs.append(d)
    return dirs


def _wall(d) -> float:
    """A sweep folder's wall time, s (its summary.json; 0 where there is none)."""
    try:
        with open(os.path.join(d, "summary.json"), encoding="utf-8") as fh:
            return float(json.load(fh).get("wall_s", 0.0))
    except (OSError, TypeError, ValueError):
        return 0.0


def _finished(d: str, n: int) -> bool:
    try:
        with open(os.path.join(d, "sweep.csv"), encoding="utf-8") as fh:
            return sum(1 for _ in fh) - 1 >= n
    except OSError:
        return False


def run(levels, key: str, specs, grid, bounds, bracket: float, runs: str, out: str, *, coarse_grid=None,
        progress: bool = True, log=print) -> dict:
    """Run (or resume) the search: ``levels`` coarse to fine (:class:`Level`), design ``key`` over
    ``grid`` (the values a finer level may run; the coarsest runs ``coarse_grid``, default the
    grid) inside ``bounds``, objectives ``specs`` (objective strings), bracket step ``bracket``
    (the design unit), member runs under ``runs`` and level CSVs under ``out``/levels.  Returns
    {'levels': [{l0, rows, plan, rounds}], 'specs'}."""
    from . import io, objectives as obj_mod

    if not levels:
        raise ConfigError("levels", levels, "must hold at least one level")
    l0s = [lv.l0 for lv in levels]
    if any(b >= a for a, b in zip(l0s, l0s[1:])):
        raise ConfigError("levels", l0s, "must run coarse to fine (l0 decreasing)")
    os.makedirs(os.path.join(out, "levels"), exist_ok=True)
    prior, result = [], {"levels": [], "specs": list(specs)}
    for level in levels:
        tag = f"l0_{level.l0:g}"
        csv_path = os.path.join(out, "levels", f"{tag}.csv")
        objs = {s: obj_mod.parse(level.cfg, s) for s in specs}
        rounds = []
        json_path = csv_path[:-4] + ".json"
        if os.path.isfile(csv_path):
            rows = read_level(csv_path, specs)
            log(f"search: {tag} read back ({len(rows)} members)")
            meta = json.load(open(json_path)) if os.path.isfile(json_path) else {}
            rounds = meta.get("rounds", [])
            # the plan as it was run; refitted only where the level file does not keep it
            plan = meta.get("plan") or plan_level(prior, level, specs, grid, bracket, bounds, coarse_grid)
        else:
            plan = plan_level(prior, level, specs, grid, bracket, bounds, coarse_grid)
            rows, r = [], 0
            spec_r = {"values": plan["values"], "seeds": {x: list(range(1, level.seeds + 1)) for x in plan["values"]},
                      "why": "the coarsest level's grid" if not prior else "the surrogate's contenders and brackets"}
            while spec_r is not None:
                log(f"search: {tag} round {r} ({spec_r['why']}): " + ", ".join(
                    f"{x:.4f}x{len(spec_r['seeds'][x])}" for x in spec_r["values"]))
                rdir = os.path.join(runs, tag, f"round_{r}")
                wall = 0.0
                for d in _run_round(level, key, spec_r["values"], spec_r["seeds"], rdir, progress):
                    rows += member_rows(d, objs, level.l0, r)
                    wall += _wall(d)
                rounds.append({"round": r, "why": spec_r["why"], "values": spec_r["values"],
                               "seeds": {f"{x:g}": list(sd) for x, sd in spec_r["seeds"].items()},
                               "members": sum(len(sd) for sd in spec_r["seeds"].values()), "wall_s": wall})
                r += 1
                spec_r = plan_round(rows, level, specs, grid, bracket, bounds, r)
            write_level(csv_path, rows, specs)
            io.write_json_atomic(json_path, {"l0": level.l0, "plan": plan, "rounds": rounds,
                                             "note": "wall_s: the sweeps' own wall time (a resumed sweep counts "
                                                     "only the time after its resume)"})
            log(f"search: {tag} finished, {len(rows)} members -> {csv_path}")
        failed = sum(r_["status"] != "ok" for r_ in rows)
        if failed:
            print(f"search: {tag}: {failed} member(s) not ok (left out of the statistics)", file=sys.stderr)
        result["levels"].append({"l0": level.l0, "rows": rows, "plan": plan, "rounds": rounds})
        prior = prior + rows
    return result
