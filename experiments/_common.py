"""What the experiment scripts share: JAX set-up, the results writer, option spellings, and a run
in another checkout.

``python experiments/NAME.py`` puts this folder first on ``sys.path``, so a script says
``import _common``; the scripts in experiments/peers/ load this file by its path
(:func:`importlib.util.spec_from_file_location`), so no script edits ``sys.path``.  Importing it
imports neither JAX nor mpsjax (a script's ``--help`` stays fast, and ``experiments/peers``'s own
environment, which has no mpsjax, can use the writer).

- :func:`setup`: float64 and the persistent compilation cache;
- :func:`write_table`: one list of rows (dicts) written as CSV and as a Markdown table
  (:func:`markdown_table`, :func:`write_csv` for the parts; :func:`fmt` for one cell),
  :func:`read_rows` / :func:`append_row` for scripts that merge rows over runs;
- :func:`add_common_args`: the options several scripts share, spelled and explained one way;
- :func:`run_in_checkout`: one config through a given checkout's ``simulate.run`` in a fresh process.
"""
from __future__ import annotations

import csv
import json
import math
import os
import pathlib
import subprocess
import sys

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent  # the repository
RESULTS = HERE / "results"  # the committed tables and figures
CONFIGS = ROOT / "configs"  # the bundled configs, as files
DATA = ROOT / "tests" / "data"  # published reference data (read, never imported): tests/data/README.md

# The study configs' solver form (configs/study_*.toml): (P_j + P_i), uncorrected, the walls' solved
# pressure in the gradient, Lee's collision; as --set overrides of the package default.
STUDY_FORM = {"solver.gradient": "sum", "solver.gradient_correction": False, "solver.wall_pressure_in_gradient": "solved",
              "solver.collision_model": "lee"}


def setup(x64: bool = True, cache: bool = True) -> None:
    """Turn on float64 in JAX (``jax_enable_x64``: the configs the scripts run are float64, and
    the library leaves this switch to its caller) and the package's persistent compilation cache
    (``mpsjax.enable_compilation_cache``, public name of the package: ~/.cache/mpsjax/jax, or
    $MPSJAX_CACHE).  Call it before the first JAX array is made."""
    import jax

    if x64:
        jax.config.update("jax_enable_x64", True)
    if cache:
        from mpsjax import enable_compilation_cache

        enable_compilation_cache()


# ----------------------------------------------------------------------------- results


def _keys(rows) -> list[str]:
    """Every key of the rows, in the order first seen."""
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    return keys


def fmt(v, spec=None, missing: str = "–") -> str:
    """One cell: ``missing`` for None, NaN or an infinity; else ``str(v)`` without a spec, or
    ``v`` formatted by spec (a format spec ``".3f"`` or a ``str.format`` template ``"{:+.1f} %"``)."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return missing
    if spec is None:
        return str(v)
    return spec.format(v) if "{" in spec else format(v, spec)


def _getter(col, missing: str):
    if callable(col):
        return col
    key, spec = col if isinstance(col, tuple) else (col, None)
    return lambda r: fmt(r.get(key), spec, missing)


def markdown_table(rows: list[dict], columns=None, missing: str = "–") -> str:
    """A Markdown table of ``rows`` (no trailing newline).

    columns: None (every key, in the order first seen, as its own header); a dict {header: what};
    or a list whose items are a key or a (header, what) pair (two columns may share a header).
    what is a key, a (key, spec) pair or a callable(row) -> str; spec is a format spec (``".3f"``)
    or a ``str.format`` template (``"{:+.1f} %"``).  A missing key, None, NaN or an infinity reads
    ``missing``; other values without a spec read ``str(value)``."""
    if columns is None:
        columns = _keys(rows)
    pairs = list(columns.items()) if isinstance(columns, dict) else [c if isinstance(c, tuple) else (c, c) for c in columns]
    get = [_getter(what, missing) for _, what in pairs]
    lines = ["| " + " | ".join(h for h, _ in pairs) + " |", "|" + "---|" * len(pairs)]
    lines += ["| " + " | ".join(g(r) for g in get) + " |" for r in rows]
    return "\n".join(lines)


def write_csv(rows: list[dict], path, columns=None) -> None:
    """``rows`` as CSV (``csv.DictWriter``: a header, then one line a row, values as ``str``;
    missing keys and None empty).  columns: the fields in order (default every key, in the order
    first seen); keys not among them are left out."""
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(columns or _keys(rows)), restval="", extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def _targets(paths) -> list[pathlib.Path]:
    if isinstance(paths, (str, os.PathLike)):
        stem = str(paths)
        for suffix in (".csv", ".md"):
            stem = stem.removesuffix(suffix)
        return [pathlib.Path(stem + ".csv"), pathlib.Path(stem + ".md")]
    return [pathlib.Path(p) for p in paths]


def write_table(rows: list[dict], paths, columns=None, title: str | None = None, *, csv_columns=None,
                missing: str = "–", echo: bool = True) -> str:
    """Write one list of rows as CSV and as Markdown; return the Markdown text.

    paths: a stem (``experiments/results/x``; a ``.csv`` or ``.md`` ending is dropped) for
    ``x.csv`` and ``x.md``, or a list of paths, each written by its ending (``.csv``: the CSV,
    :func:`write_csv` with ``csv_columns``; ``.md``: the Markdown).  columns, missing: the
    Markdown's (:func:`markdown_table`); title: text above the table, a blank line between.
    Folders are made as needed.  echo: print the Markdown, and the paths written to stderr."""
    text = markdown_table(rows, columns, missing)
    if title:
        text = f"{title}\n\n{text}"
    written = []
    for p in _targets(paths):
        p.parent.mkdir(parents=True, exist_ok=True)
        if p.suffix == ".csv":
            write_csv(rows, p, csv_columns)
        elif p.suffix == ".md":
            p.write_text(text + "\n")
        else:
            raise ValueError(f"{p}: a table is written as .csv or .md")
        written.append(str(p))
    if echo:
        print(text)
        print("written " + ", ".join(written), file=sys.stderr)
    return text


def read_rows(path) -> list[dict]:
    """The rows of a ``.csv`` (values as strings) or ``.jsonl`` file (one JSON object a line)."""
    path = pathlib.Path(path)
    with open(path, newline="") as fh:
        if path.suffix == ".jsonl":
            return [json.loads(line) for line in fh if line.strip()]
        return list(csv.DictReader(fh))


def cached_row(cache, fresh: bool, compute) -> dict:
    """The row cached in the JSON file ``cache`` (a run's own folder), or ``compute()``'s, written
    there first when there is none or ``fresh`` asks for a rerun."""
    cache = pathlib.Path(cache)
    if cache.exists() and not fresh:
        return json.loads(cache.read_text())
    row = compute()
    cache.write_text(json.dumps(row))
    return row


def run_row(cache, head: dict, run, measure, *, fresh: bool = False, reanalyse: bool = False) -> dict:
    """One run's row, cached in the JSON file ``cache`` inside the run's folder: ``head`` (the
    fields that name the run) and ``measure(summary)``, where ``run()`` makes the run and returns
    its summary dict.  A cached row is reused unless ``fresh``; with ``reanalyse`` and the folder's
    summary.json kept, the row is measured again from that folder without running."""
    cache = pathlib.Path(cache)
    summary = cache.parent / "summary.json"
    if reanalyse and cache.exists() and summary.exists():
        row = {**head, **measure(json.loads(summary.read_text()))}
        cache.write_text(json.dumps(row))
        return row
    return cached_row(cache, fresh, lambda: {**head, **measure(run())})


def variant_row(cache, selected: bool, config_path, over: dict, head: dict, out: str, measure, *,
                fresh: bool = False, reanalyse: bool = False):
    """One variant's row of a script that runs configs under named variants (``--only``): when not
    ``selected``, its cached row if there is one (else None); otherwise the config at config_path
    with ``over`` run into ``out`` (``simulate.run``) and measured, ``measure(cfg, out, summary)``,
    cached as :func:`run_row` does."""
    cache = pathlib.Path(cache)
    if not selected:
        return json.loads(cache.read_text()) if cache.exists() else None
    from mpsjax import config, simulate

    cfg = config.load(str(config_path), over)
    return run_row(cache, head, lambda: simulate.run(cfg, out, progress=False, overwrite=True),
                   lambda s: measure(cfg, out, s), fresh=fresh, reanalyse=reanalyse)


def cyclepeak_fields(cfg, out: str, status: str, names=("P1", "P2")):
    """(the run's series {column: array}, {"cyclepeak_<name>_Pa": value or None}, messages): the
    cycle-peak means (mpsjax.objectives "cyclepeak:<name>") of the run's series.csv in out, over
    the time it ran (a stopped run's rows only); a run too short for a whole cycle gets None and
    its ConfigError as a message."""
    import numpy as np

    from mpsjax import config, objectives
    from mpsjax.io import read_series

    d = {k: np.asarray(v, float) for k, v in read_series(os.path.join(out, "series.csv")).items()}
    t = d["time"]
    ran = cfg.with_overrides({"run.end_time": float(t[-1])}) if status != "ok" and t.size else cfg
    rows = np.stack([d[p.name] for p in cfg.probes], axis=1) if t.size else None
    fields, messages = {}, []
    for name in names:
        fields[f"cyclepeak_{name}_Pa"] = None
        try:
            obj = objectives.parse(ran, f"cyclepeak:{name}")
            fields[f"cyclepeak_{name}_Pa"] = round(float(objectives.evaluate_rows(obj, ran, rows, t)), 1)
        except config.ConfigError as e:  # too short a run for a whole cycle
            messages.append(str(e))
    return d, fields, messages


def write_rows(rows: list, out) -> int:
    """Write the rows (if any) to the CSV ``out`` and its Markdown twin, and say so; returns 0 (an
    exit code for a script's ``main``)."""
    if rows:
        out = pathlib.Path(out)
        write_table(rows, out, echo=False)
        print(f"wrote {out} and {out.with_suffix('.md')}")
    return 0


def append_row(path, row: dict) -> None:
    """Append one row to a ``.jsonl`` file (rows that accumulate over runs; :func:`read_rows`)."""
    pathlib.Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as fh:
        fh.write(json.dumps(row) + "\n")


# ----------------------------------------------------------------------------- options


def add_common_args(ap, *, out=None, l0=None, end_time=None, precision="", only=None, work=None,
                    fresh: bool = False, sets: bool = False):
    """Add the options that several scripts share to the argparse parser ``ap``; each keyword
    that is given adds its option with that default:

    out: ``--out`` (where the results go: a file, a stem or a folder, as the script's docstring says);
    l0: ``--l0``, m (a list: ``nargs="+"``, one run each);
    end_time: ``--end-time``, simulated s;
    precision: ``--precision`` float32 / float64 (None: the config's);
    only: ``--only NAME ...``, the names it chooses from (default: all);
    work: ``--work``, the folder of run directories (and cached rows);
    fresh: ``--fresh``, rerun where a cached result exists;
    sets: ``--set KEY=VALUE``, repeatable config override, as ``mpsjax run --set`` (default None).

    Returns ``ap``."""
    if out is not None:
        ap.add_argument("--out", default=str(out), help="where the results go (default %(default)s)")
    if l0 is not None:
        many = isinstance(l0, (list, tuple))
        ap.add_argument("--l0", type=float, nargs="+" if many else None, default=list(l0) if many else l0,
                        help="particle spacing, m" + (" (one run each)" if many else "") + " (default %(default)s)")
    if end_time is not None:
        ap.add_argument("--end-time", type=float, default=end_time, help="simulated time, s (default %(default)s)")
    if precision != "":
        ap.add_argument("--precision", choices=("float32", "float64", "mixed"), default=precision,
                        help="float precision (default %(default)s" + (": the config's)" if precision is None else ")"))
    if only is not None:
        ap.add_argument("--only", nargs="*", default=None, choices=list(only), metavar="NAME",
                        help="run only these (default all): " + ", ".join(only))
    if work is not None:
        ap.add_argument("--work", default=str(work), help="run directories (default %(default)s)")
    if fresh:
        ap.add_argument("--fresh", action="store_true", help="rerun even where a cached result exists")
    if sets:
        ap.add_argument("--set", action="append", default=None, metavar="KEY=VALUE",
                        help="config override, as mpsjax run --set (repeatable)")
    return ap


# ----------------------------------------------------------------------------- other checkouts

# One run in a fresh process of whichever mpsjax is first on PYTHONPATH; prints a JSON line.  It
# must also run an older checkout, whose package has no public enable_compilation_cache, hence
# the fallback import.
_CHILD = r"""
import csv, json, sys, tempfile
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
try:
    from mpsjax import enable_compilation_cache
except ImportError:
    from mpsjax.simulate import enable_compilation_cache
from mpsjax import config, simulate
enable_compilation_cache()
cfg = config.load(sys.argv[1], json.loads(sys.argv[2]))
with tempfile.TemporaryDirectory() as d:
    s = simulate.run(cfg, d, progress=False)
    rows = list(csv.DictReader(open(d + "/series.csv")))
t = np.array([float(r["time"]) for r in rows])
half = t >= 0.5 * t[-1]
probes = {p.name: float(np.mean([float(r[p.name]) for r, h in zip(rows, half) if h])) for p in cfg.probes}
print(json.dumps({"run_s": s["run_time_s"], "steps": s["steps"], "end_time": cfg.run.end_time,
                  "settle_s": s.get("settle", {}).get("wall_time_s"), "wall_s": s["wall_time_s"],
                  "compile_s": s["compile_time_s"], "cg": s["cg_iterations"]["mean"], "probes": probes,
                  "status": s["status"]}))
"""


def run_in_checkout(root, config: str, overrides: dict) -> dict:
    """Run ``config`` (a path) with ``overrides`` ({dotted key: value}) through the
    ``simulate.run`` of the mpsjax checkout at ``root``, in a fresh process (float64 on, its
    compilation cache on).  Returns {"run_s", "steps", "end_time", "settle_s", "wall_s",
    "compile_s" (s), "cg" (mean CG iterations per step), "probes" ({name: mean over the second
    half of the run, Pa}), "status"}; RuntimeError with the end of its stderr when it fails."""
    root = os.path.abspath(root)
    p = subprocess.run([sys.executable, "-c", _CHILD, config, json.dumps(overrides)], capture_output=True,
                       text=True, cwd=root, env=dict(os.environ, PYTHONPATH=root))
    if p.returncode != 0:
        raise RuntimeError(f"{root} {overrides}: {p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])
