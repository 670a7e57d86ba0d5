"""Bit-for-bit check of a behaviour-preserving change: every bundled config gives the same
series.csv, byte for byte, on two checkouts, in float64 and float32.

    python experiments/bitwise_check.py [--ref HEAD] [--new PATH] [--end-time 0.025] [--settle-time 0.005]
                                        [--configs study_case2 hydrostatic ...] [--precisions float64 float32]
                                        [--out experiments/results/bitwise_check.md] [--cache DIR] [--keep DIR]

--ref REV is checked out into a temporary ``git worktree add --detach`` (removed at the end, on an
error too); --new is a checkout's root (default: the one holding this script, working tree as it is,
uncommitted edits included).  For each config x precision, each side runs its own CLI in a subprocess,

    python -m mpsjax run SIDE/configs/NAME.toml --set run.end_time=T --set solver.precision=P ... --out DIR

with PYTHONPATH = that side's root and the working directory inside it, so each side imports its
own package (checked first: ``mpsjax.__file__`` and ``mpsjax.config.__file__`` must lie under the
side's root, else exit 2) and reads the config file from its own checkout.  Both sides get the same
overrides (the OVERRIDES column): a short run.end_time, a shorter relaxed start (run.settle_time =
min(the config's, --settle-time); a config without one keeps none), run.peak_after moved inside the
short run, no snapshots, no checkpoints, no progress bar.

Checked, per run: series.csv byte for byte (when it differs: per column the largest absolute and
relative difference, and the first differing row), and summary.json's ``status``, ``steps`` and
``peaks`` exactly.  The table (config, precision, rows, identical, max abs diff, wall s old/new,
overrides) is printed and written to --out (.md) and the .csv beside it.  Exit status 0 when every
run is identical, 1 when any differs (or failed on one side), 2 on a setup error.

The persistent compilation cache (the CLI turns it on; $MPSJAX_CACHE, default ~/.cache/mpsjax/jax)
is shared by both sides: its key includes the HLO, so a changed program compiles anew and an
unchanged one is reused (the 'new' wall time is then mostly the run itself).
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import tomllib

HERE = pathlib.Path(__file__).resolve()
ROOT = HERE.parents[1]
SUMMARY_FIELDS = ("status", "steps", "peaks")
COMMON = {"run.progress": "false", "run.checkpoint_keep": "0", "run.snapshot_times": "[]", "run.snapshot_interval": "0"}
# per-config extra overrides (same on both sides); empty: the global --end-time / --settle-time suffice
PER_CONFIG: dict[str, dict[str, str]] = {}


# ----------------------------------------------------------------------------- comparison (no jax, no runs)
def _floats(text: str) -> tuple[list[str], list[list[float]]]:
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        return [], []
    header, body = rows[0], rows[1:]
    out = []
    for r in body:
        vals = []
        for v in r:
            try:
                vals.append(float(v))
            except ValueError:
                vals.append(float("nan"))
        out.append(vals)
    return header, out


def compare_series(a: str | bytes, b: str | bytes) -> dict:
    """Compare two series.csv texts.  ``identical``: the bytes are equal.  Otherwise also, from
    the parsed numbers: ``columns`` {name: {"max_abs", "max_rel"}} (over the rows both have),
    ``max_abs`` (over all columns), ``first_diff`` ({"row": 0-based data row, "time", "column"}
    or None), ``rows_a``/``rows_b`` and ``note`` (a header or row-count mismatch)."""
    ab = a.encode() if isinstance(a, str) else a
    bb = b.encode() if isinstance(b, str) else b
    ha, ra = _floats(ab.decode("utf-8", "replace"))
    hb, rb = _floats(bb.decode("utf-8", "replace"))
    res = {"identical": ab == bb, "rows_a": len(ra), "rows_b": len(rb), "columns": {}, "max_abs": 0.0,
           "first_diff": None, "note": ""}
    if res["identical"]:
        return res
    notes = []
    if ha != hb:
        notes.append(f"header differs: {ha} vs {hb}")
    if len(ra) != len(rb):
        notes.append(f"rows {len(ra)} vs {len(rb)}")
    cols = [c for c in ha if c in hb]
    ia, ib = {c: ha.index(c) for c in cols}, {c: hb.index(c) for c in cols}
    tcol = "time" if "time" in cols else None
    for c in cols:
        mabs = mrel = 0.0
        for k, (x, y) in enumerate(zip(ra, rb)):
            u = x[ia[c]] if ia[c] < len(x) else float("nan")
            v = y[ib[c]] if ib[c] < len(y) else float("nan")
            same = (u == v) or (math.isnan(u) and math.isnan(v))
            if same:
                continue
            d = abs(u - v) if not (math.isnan(u) or math.isnan(v)) else math.inf
            scale = max(abs(u), abs(v))
            mabs, mrel = max(mabs, d), max(mrel, d / scale if scale > 0 else math.inf)
            fd = res["first_diff"]
            if fd is None or k < fd["row"]:
                res["first_diff"] = {"row": k, "time": x[ia[tcol]] if tcol else None, "column": c, "a": u, "b": v}
        res["columns"][c] = {"max_abs": mabs, "max_rel": mrel}
        res["max_abs"] = max(res["max_abs"], mabs)
    if res["first_diff"] is None and not notes:
        notes.append("numbers equal, text differs (formatting)")
    res["note"] = "; ".join(notes)
    return res


def drop_columns(text: str | bytes, names) -> str | bytes:
    """series.csv text (or bytes) without the columns ``names`` (those the new side adds,
    --new-columns), every other field's bytes kept (the fields hold no commas)."""
    if isinstance(text, bytes):
        return drop_columns(text.decode(), names).encode()
    lines = text.split("\n")
    if not names or not lines or not lines[0]:
        return text
    head = lines[0].split(",")
    drop = {j for j, c in enumerate(head) if c in set(names)}
    return "\n".join(",".join(f for j, f in enumerate(line.split(",")) if j not in drop) if line else line
                     for line in lines)


def compare_summary(a: dict, b: dict, fields=SUMMARY_FIELDS) -> list[str]:
    """The fields of two summary.json dicts that differ (exactly, NaN equal to NaN), as 'field: a != b'."""
    out = []
    for f in fields:
        ja, jb = json.dumps(a.get(f), sort_keys=True), json.dumps(b.get(f), sort_keys=True)
        if ja != jb:
            out.append(f"{f}: {ja} != {jb}")
    return out


# ----------------------------------------------------------------------------- running a side
def side_env(root: pathlib.Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(root)
    env.pop("PYTHONSTARTUP", None)
    return env


def check_imports(root: pathlib.Path) -> str:
    """``mpsjax`` (and ``mpsjax.config``) as imported under root's PYTHONPATH must come from root:
    SystemExit(2) otherwise.  Returns mpsjax.__file__."""
    code = "import mpsjax, mpsjax.config as c; print(mpsjax.__file__); print(c.__file__)"
    p = subprocess.run([sys.executable, "-c", code], cwd=root, env=side_env(root), capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"bitwise_check: cannot import mpsjax from {root}:\n{p.stderr}")
    files = p.stdout.split()
    for f in files:
        if not pathlib.Path(f).resolve().is_relative_to(root.resolve()):
            print(f"bitwise_check: error: under PYTHONPATH={root} mpsjax imports from {f}, not from {root}",
                  file=sys.stderr)
            raise SystemExit(2)
    return files[0]


def overrides_for(cfg_path: pathlib.Path, name: str, end_time: float, settle_time: float) -> dict[str, str]:
    """The --set overrides of one config (the same on both sides), from its file on the new side."""
    with open(cfg_path, "rb") as fh:
        d = tomllib.load(fh)
    run = d.get("run", {})
    oi = float(run.get("output_interval", 0.005))
    ov = {"run.end_time": repr(end_time)}
    st = float(run.get("settle_time", 0.0))
    if st > 0:
        ov["run.settle_time"] = repr(min(st, settle_time))
    pa = float(run.get("peak_after", 0.0))
    last_row = end_time - min(oi, end_time) / 2
    if pa > last_row:
        ov["run.peak_after"] = repr(max(0.0, round(last_row / 2 / oi) * oi))
    ov.update(PER_CONFIG.get(name, {}))
    return ov


def run_side(root: pathlib.Path, name: str, precision: str, ov: dict[str, str], out: pathlib.Path,
             timeout: float) -> dict:
    cfg = root / "configs" / f"{name}.toml"
    res = {"rc": None, "wall": None, "series": None, "summary": None, "err": ""}
    if not cfg.exists():
        res["err"] = f"{cfg} missing"
        return res
    cmd = [sys.executable, "-m", "mpsjax", "run", str(cfg)]
    for k, v in {**ov, **COMMON, "solver.precision": precision}.items():
        cmd += ["--set", f"{k}={v}"]
    cmd += ["--out", str(out), "--overwrite"]
    t0 = time.perf_counter()
    try:
        p = subprocess.run(cmd, cwd=root, env=side_env(root), capture_output=True, text=True, timeout=timeout)
        res["rc"] = p.returncode
        if p.returncode not in (0, 3):
            res["err"] = (p.stderr.strip().splitlines() or ["?"])[-1]
    except subprocess.TimeoutExpired:
        res["rc"], res["err"] = "timeout", f"over {timeout:g} s"
    res["wall"] = time.perf_counter() - t0
    if (out / "series.csv").exists():
        res["series"] = (out / "series.csv").read_bytes()
    if (out / "summary.json").exists():
        res["summary"] = json.loads((out / "summary.json").read_text())
    return res


# ----------------------------------------------------------------------------- worktree
class Worktree:
    """``git worktree add --detach`` of rev in a temporary folder; removed on exit (errors included)."""

    def __init__(self, repo: pathlib.Path, rev: str):
        self.repo, self.rev = repo, rev
        p = subprocess.run(["git", "-C", str(repo), "rev-parse", "--verify", f"{rev}^{{commit}}"],
                           capture_output=True, text=True)
        if p.returncode != 0:
            print(f"bitwise_check: error: --ref {rev} is not a commit of {repo}", file=sys.stderr)
            raise SystemExit(2)
        self.sha = p.stdout.strip()
        self.tmp = pathlib.Path(tempfile.mkdtemp(prefix="bitwise_ref_"))
        self.path = self.tmp / "ref"

    def __enter__(self) -> pathlib.Path:
        subprocess.run(["git", "-C", str(self.repo), "worktree", "add", "--detach", str(self.path), self.sha],
                       check=True, capture_output=True, text=True)
        return self.path

    def __exit__(self, *exc):
        subprocess.run(["git", "-C", str(self.repo), "worktree", "remove", "--force", str(self.path)],
                       capture_output=True, text=True)
        shutil.rmtree(self.tmp, ignore_errors=True)
        return False


# ----------------------------------------------------------------------------- table
FIELDS = ["config", "precision", "rows", "identical", "series_identical", "summary_identical", "max_abs_diff",
          "first_diff", "wall_old_s", "wall_new_s", "overrides", "detail"]


def row_of(name, precision, ov, old, new, new_columns=()) -> dict:
    r = {"config": name, "precision": precision, "overrides": " ".join(f"{k.split('.', 1)[1]}={v}" for k, v in ov.items()),
         "wall_old_s": f"{old['wall']:.1f}" if old["wall"] else "", "wall_new_s": f"{new['wall']:.1f}" if new["wall"] else ""}
    errs = [f"{side}: rc {s['rc']} {s['err']}".strip() for side, s in (("old", old), ("new", new)) if s["err"]]
    if old["series"] is None or new["series"] is None:
        r.update(rows="", identical="no", series_identical="no", summary_identical="", max_abs_diff="", first_diff="",
                 detail="; ".join(errs) or "series.csv missing")
        return r
    c = compare_series(old["series"], drop_columns(new["series"], new_columns) if new_columns else new["series"])
    sdiff = compare_summary(old["summary"] or {}, new["summary"] or {})
    if old["rc"] != new["rc"]:
        errs.append(f"rc {old['rc']} vs {new['rc']}")
    fd = c["first_diff"]
    r.update(rows=str(c["rows_a"]) if c["rows_a"] == c["rows_b"] else f"{c['rows_a']}/{c['rows_b']}",
             series_identical="yes" if c["identical"] else "no", summary_identical="no" if sdiff else "yes",
             max_abs_diff="0" if c["identical"] else f"{c['max_abs']:.3g}",
             first_diff="" if fd is None else f"row {fd['row']} t={fd['time']} {fd['column']}",
             detail="; ".join(errs + sdiff + ([c["note"]] if c["note"] else []) +
                              [f"{k}: abs {v['max_abs']:.3g} rel {v['max_rel']:.3g}" for k, v in c["columns"].items()
                               if v["max_abs"] or v["max_rel"]]))
    r["identical"] = "yes" if (c["identical"] and not sdiff and old["rc"] == new["rc"]) else "no"
    return r


def markdown(rows, head: str) -> str:
    cols = ["config", "precision", "rows", "identical", "max abs diff", "wall s old", "wall s new", "overrides", "detail"]
    keys = ["config", "precision", "rows", "identical", "max_abs_diff", "wall_old_s", "wall_new_s", "overrides", "detail"]
    lines = [head, "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(str(r[k]).replace("|", "\\|") for k in keys) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", default="HEAD", help="commit to compare against (default HEAD)")
    ap.add_argument("--new", default=str(ROOT), help="checkout root to test (default: this script's, working tree)")
    ap.add_argument("--end-time", type=float, default=0.025, help="run.end_time, s (default 0.025: one 50-step chunk at dt 5e-4)")
    ap.add_argument("--settle-time", type=float, default=0.005, help="cap on run.settle_time, s (default 0.005)")
    ap.add_argument("--configs", nargs="+", default=None, help="config names (default: every configs/*.toml of --new)")
    ap.add_argument("--precisions", nargs="+", default=["float64", "float32"])
    ap.add_argument("--out", default=str(ROOT / "experiments" / "results" / "bitwise_check.md"),
                    help="Markdown table (the CSV goes beside it, .csv)")
    ap.add_argument("--cache", default=None, help="MPSJAX_CACHE for both sides (default: the CLI's)")
    ap.add_argument("--keep", default=None, help="keep the run folders here (default: a temporary folder, removed)")
    ap.add_argument("--new-columns", nargs="*", default=(), metavar="NAME",
                    help="series.csv columns the new side adds, left out of its file before the comparison")
    ap.add_argument("--timeout", type=float, default=600.0, help="per run, s")
    a = ap.parse_args(argv)

    new = pathlib.Path(a.new).resolve()
    names = a.configs or sorted(p.stem for p in (new / "configs").glob("*.toml"))
    names = [n.removesuffix(".toml") for n in names]
    if a.cache:
        os.environ["MPSJAX_CACHE"] = a.cache
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(130))  # so the worktree is removed on a kill too
    t_all = time.perf_counter()
    work = pathlib.Path(a.keep) if a.keep else pathlib.Path(tempfile.mkdtemp(prefix="bitwise_runs_"))
    rows = []
    try:
        with Worktree(new, a.ref) as refroot:
            for side, root in (("old", refroot), ("new", new)):
                f = check_imports(root)
                print(f"{side}: {root} (mpsjax from {f})", file=sys.stderr)
            for name in names:
                cfg_new = new / "configs" / f"{name}.toml"
                ov = overrides_for(cfg_new if cfg_new.exists() else refroot / "configs" / f"{name}.toml",
                                   name, a.end_time, a.settle_time)
                cfg_same = (cfg_new.exists() and (refroot / "configs" / f"{name}.toml").exists() and
                            cfg_new.read_bytes() == (refroot / "configs" / f"{name}.toml").read_bytes())
                for prec in a.precisions:
                    res = {}
                    for side, root in (("old", refroot), ("new", new)):
                        res[side] = run_side(root, name, prec, ov, work / f"{name}_{prec}_{side}", a.timeout)
                    r = row_of(name, prec, ov, res["old"], res["new"], a.new_columns)
                    if not cfg_same:
                        r["detail"] = "; ".join(x for x in ("config file differs", r["detail"]) if x)
                    rows.append(r)
                    print(f"{name:18s} {prec:8s} rows {r['rows']:>4s} identical {r['identical']:3s} "
                          f"max|d| {r['max_abs_diff']:>8s} wall {r['wall_old_s']}/{r['wall_new_s']} s  {r['detail']}",
                          file=sys.stderr, flush=True)
            ref_sha = subprocess.run(["git", "-C", str(refroot), "rev-parse", "HEAD"], capture_output=True,
                                     text=True).stdout.strip()
    finally:
        if not a.keep:
            shutil.rmtree(work, ignore_errors=True)
    total = time.perf_counter() - t_all
    dirty = subprocess.run(["git", "-C", str(new), "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True).stdout.strip()
    same = sum(r["identical"] == "yes" for r in rows)
    head = (f"# Bit-for-bit check: {a.ref} ({ref_sha[:10]}) against {new}{' (uncommitted changes)' if dirty else ''}\n\n"
            f"`python experiments/bitwise_check.py {' '.join(argv if argv is not None else sys.argv[1:])}`: "
            f"{same} of {len(rows)} runs identical (series.csv bytes and summary.json {', '.join(SUMMARY_FIELDS)}); "
            f"total wall {total:.0f} s.  Every run also had "
            + ", ".join(f"`{k}={v}`" for k, v in COMMON.items()) + " and `solver.precision` as given.")
    md = markdown(rows, head)
    print(md)
    out = pathlib.Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(md)
    with open(out.with_suffix(".csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS)
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {out} and {out.with_suffix('.csv')}", file=sys.stderr)
    return 0 if rows and same == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
