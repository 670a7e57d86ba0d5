"""The default test suite's wall time on several commits, each from a fresh clone, one after another.

    python experiments/suite_time.py b687f21 HEAD          # b687f21 first, then HEAD
    python experiments/suite_time.py HEAD b687f21          # the other order
    python experiments/suite_time.py --slow HEAD           # then the slow suite, as .ci/run's job does

For each REV, in the order given: ``git clone`` of this repository into a temporary folder,
``git checkout REV``, a new venv with ``pip install -e '.[test]'`` (not timed), the compilation
caches emptied (the clone's ``.cache/`` is new, and ``~/.cache/mpsjax`` is pointed elsewhere with
``MPSJAX_CACHE`` set to an empty folder), then the README's test command, ``python -m pytest -q``
(timed; its ``-n 2`` workers come from that commit's pyproject.toml), with ``--durations=0`` so
that per-test times can be compared.  With ``--slow``, ``python -m pytest -q -m slow`` follows in
the same clone with the caches the default suite left (CI's order).  "peak MB" is the largest
resident size of any one process of the suite (``getrusage(RUSAGE_CHILDREN).ru_maxrss`` of a
wrapper around pytest), not the sum over its workers.  Each suite's log is kept under experiments/results/raw/
(ignored by git); one row per suite is appended to experiments/results/suite_time.jsonl and the
whole table rewritten as suite_time.{md,csv}.

A second suite right after a first runs a few per cent slower on the 2-core machine, so compare
commits over both orders.  Run it alone on the machine.  Standard library only (each suite runs in
its own venv).
"""
from __future__ import annotations

import argparse
import datetime
import os
import pathlib
import re
import shutil
import subprocess
import sys
import tempfile
import time

from _common import RESULTS, ROOT, append_row, read_rows, write_table

ROWS = RESULTS / "suite_time.jsonl"


def sha_of(rev: str) -> str:
    p = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", f"{rev}^{{commit}}"], capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"suite_time: {rev} is not a commit of {ROOT}")
    return p.stdout.strip()


# pytest under a wrapper that prints the largest resident size of its process tree, in kB
_WRAP = ("import resource, subprocess, sys; rc = subprocess.call(sys.argv[1:]); "
         "print('peak_rss_kb', resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); sys.exit(rc)")


def timed_pytest(py: str, clone: pathlib.Path, env: dict, log: pathlib.Path, extra: list[str]) -> dict:
    """Run pytest (with extra arguments) in clone, its output to log; exit, wall s, summary, peak MB."""
    t0 = time.perf_counter()
    with open(log, "w") as fh:
        rc = subprocess.run([py, "-c", _WRAP, py, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--durations=0", *extra],
                            cwd=clone, env=env, stdout=fh, stderr=subprocess.STDOUT).returncode
    wall = time.perf_counter() - t0
    text = log.read_text()
    last = [ln for ln in text.splitlines() if re.search(r"\d+ (passed|failed)", ln)]
    durs = [float(m.group(1)) for m in re.finditer(r"^([\d.]+)s (?:call|setup|teardown)\s", text, flags=re.M)]
    peak = re.findall(r"^peak_rss_kb (\d+)$", text, flags=re.M)
    return {"exit": rc, "wall s": f"{wall:.0f}", "pytest says": last[-1].strip("= ") if last else "(no summary line)",
            "sum of test times s": f"{sum(durs):.0f}", "peak MB": f"{int(peak[-1]) / 1024:.0f}" if peak else None}


def one_suite(rev: str, position: int, revs: list[str], slow: bool = False) -> dict:
    """Clone, install, run the default suite of rev (and then the slow suite, if slow); the row."""
    sha = sha_of(rev)
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="suite_time_"))
    try:
        clone = tmp / "clone"
        subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        subprocess.run(["git", "-C", str(clone), "checkout", "-q", sha], check=True)
        subprocess.run([sys.executable, "-m", "venv", str(clone / ".venv")], check=True)
        py = str(clone / ".venv" / "bin" / "python")
        subprocess.run([py, "-m", "pip", "install", "-q", "-e", ".[test]"], cwd=clone, check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        env = dict(os.environ, MPSJAX_CACHE=str(tmp / "empty_cache"))
        env.pop("PYTHONPATH", None)
        stem = RESULTS / "raw" / f"suite_time_{sha}_{datetime.datetime.now():%Y%m%d_%H%M%S}"
        stem.parent.mkdir(parents=True, exist_ok=True)
        row = {"date": f"{datetime.datetime.now():%Y-%m-%d %H:%M}", "rev": rev, "commit": sha,
               "order": f"{position + 1} of {len(revs)} ({' then '.join(revs)})",
               **timed_pytest(py, clone, env, stem.with_suffix(".log"), [])}
        if slow:
            s = timed_pytest(py, clone, env, stem.with_name(stem.name + "_slow.log"), ["-m", "slow"])
            row.update({f"slow {k}": v for k, v in s.items()})
        row["cores"] = os.cpu_count()
        return row
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("revs", nargs="+", help="commits, run in this order")
    ap.add_argument("--slow", action="store_true", help="after each default suite, the slow suite in the same clone")
    a = ap.parse_args(argv)
    for r in a.revs:
        sha_of(r)  # refuse a bad revision before the first clone
    for i, r in enumerate(a.revs):
        row = one_suite(r, i, a.revs, a.slow)
        print(row, file=sys.stderr)
        append_row(ROWS, row)
        write_table(read_rows(ROWS), RESULTS / "suite_time",  # after each suite, so a cut-off run keeps its rows
                    title="The default suite from a fresh clone of each commit, empty compilation cache "
                          "(made by experiments/suite_time.py; rows accumulate in suite_time.jsonl)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
