"""Install footprint of mpsjax for a given orbax-checkpoint range, in a fresh venv.

For each run: a new venv in a temporary folder, then a timed ``pip install <repo>`` (the main install,
no test extra) with the ``--orbax`` requirement added on the same command line (pip must satisfy both
it and pyproject.toml's range).  Reported: installed distributions (``pip list`` less pip and
setuptools), the venv's size on disk (MB = 10^6 bytes, allocated blocks), the install's wall time,
the resolved orbax-checkpoint, and whether gcsfs / google-cloud-storage / grpcio / aiohttp came in.

Timing: by default the pip cache is primed first (an untimed ``pip download`` of the same
requirements), so the timed install reads every wheel from the cache and the time is install work
(resolve, unpack, build mpsjax's wheel), not download speed; ``--cold`` times an install with
``--no-cache-dir`` instead (downloads included; these vary from run to run).

``--check``: in that venv, write a checkpoint of a tiny State with ``mpsjax.checkpoint.Manager``
into ``CKPT_DIR/<label>`` and restore it (bit for bit, metadata too), then restore every checkpoint
that other labels wrote into CKPT_DIR (other orbax versions: the format is the same if they load).
Two mpsjax checkpoint formats (``mpsjax.checkpoint.FORMAT``) refuse each other by design, so compare
commits of one format: b687f21 and 3cddc78 both write format 3 (the rows in install_size.md);
format 4 (the volume in the records) starts after 3cddc78.
``--pytest``: then install pytest + hypothesis into it and run tests/test_checkpoint.py there.

Rows go to experiments/results/install_size.{md,csv}, one per label (a rerun replaces its row).
The before/after comparison installs each commit as it was (``--rev``), so each uses its own
pyproject.toml: b687f21 left orbax-checkpoint unbounded, this version bounds it::

    python experiments/install_size.py --label before --rev b687f21 --check --pytest
    python experiments/install_size.py --label after --rev 3cddc78 --check --pytest
    python experiments/install_size.py --label before --rev b687f21 --check   # restores "after"'s checkpoint
    python experiments/install_size.py --label trial --orbax 'orbax-checkpoint==0.12.13'   # try another range

Standard library only; run it with any Python 3.11+ (the new venv uses the same interpreter base).
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "experiments", "results")
HEAVY = ("gcsfs", "google-cloud-storage", "grpcio", "aiohttp")
COLUMNS = ["label", "source", "orbax requirement", "orbax-checkpoint", "jax", "packages", "venv MB", "install s",
           "pip cache", "gcsfs/gcs/grpcio/aiohttp", "round trip", "restores", "test_checkpoint.py"]

# Run inside the new venv: argv = ckpt_root, label.  Prints one JSON line.
CHECK = r'''
import json, os, sys
import numpy as np, jax, jax.numpy as jnp
import orbax.checkpoint
from mpsjax import checkpoint, neighbors
from mpsjax.step import State

root, label = sys.argv[1], sys.argv[2]
jax.config.update("jax_enable_x64", True)
n, k = 5, 3
nbr = neighbors.NeighborList(idx=jnp.arange(n * k, dtype=jnp.int32).reshape(1, n, k) % n,
                             count=jnp.full((1, n), k, jnp.int32), max_cell=jnp.array([4], jnp.int32),
                             overflow=jnp.array([False]), ref=jnp.linspace(0.0, 1.0, 2 * n).reshape(1, n, 2),
                             near=jnp.zeros((1, n), jnp.int32))
state = State(pos=jnp.linspace(-1.0, 1.0, 2 * n).reshape(1, n, 2) / 3.0, vel=jnp.full((1, n, 2), 1e-17),
              p=jnp.array([[1.5, -0.0, 1e300, 2.0 ** -1074, 7.0]]), t=jnp.array([0.1]),
              step=jnp.array([500], jnp.int32), nbr=nbr)
meta = {"format": checkpoint.FORMAT, "x": 0.1, "members": [{"status": "ok"}]}

def same(out):
    got, m = checkpoint.restore(out, 500, state), checkpoint.read_meta(out, 500)
    a, b = jax.tree.leaves(checkpoint.state_to_tree(state)), jax.tree.leaves(checkpoint.state_to_tree(got))
    return (m == meta and len(a) == len(b)
            and all(x.dtype == y.dtype and np.array_equal(np.asarray(x).view(np.uint8), np.asarray(y).view(np.uint8))
                    for x, y in zip(a, b)))

mine = os.path.join(root, label)
if os.path.isdir(mine):
    import shutil; shutil.rmtree(mine)
checkpoint.Manager(mine, keep=2).save(500, state, meta)
res = {"round_trip": same(mine), "restores": {}}
for other in sorted(os.listdir(root)):
    if other != label and checkpoint.latest(os.path.join(root, other)) == 500:
        try:
            res["restores"][other] = same(os.path.join(root, other))
        except Exception as e:
            res["restores"][other] = f"{type(e).__name__}: {e}"[:120]
print(json.dumps(res))
'''


def run(cmd, **kw):
    return subprocess.run(cmd, check=True, text=True, capture_output=True, **kw)


def du_mb(path: str) -> float:
    """Allocated size of a folder (each hard-linked inode once), in MB."""
    seen, total = set(), 0
    for d, _, files in os.walk(path):
        for f in files:
            st = os.lstat(os.path.join(d, f))
            if (st.st_dev, st.st_ino) not in seen:
                seen.add((st.st_dev, st.st_ino))
                total += st.st_blocks * 512
    return total / 1e6


def source_copy(tmp: str, rev: str) -> str:
    """The repo copied to tmp/src: the work tree, or ``git archive REV`` when rev is given (pip builds a
    local folder in place: this keeps ROOT clean; tests run from the copy too)."""
    dst = os.path.join(tmp, "src")
    if rev:
        os.makedirs(dst)
        tar = subprocess.run(["git", "-C", ROOT, "archive", rev], check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", dst], input=tar, check=True)
    else:
        shutil.copytree(ROOT, dst, ignore=shutil.ignore_patterns(".git", ".venv", "build", "*.egg-info", "results",
                                                                 "__pycache__", ".*cache", ".hypothesis"))
    return dst


def measure(args) -> dict:
    tmp = tempfile.mkdtemp(prefix="mpsjax-install-")
    try:
        venv = os.path.join(tmp, "venv")
        run([sys.executable, "-m", "venv", venv])
        py = os.path.join(venv, "bin", "python")
        src = source_copy(tmp, args.rev)
        reqs = [src] + ([args.orbax] if args.orbax else [])
        if args.cold:
            flags = ["--no-cache-dir"]
        else:
            flags = []
            run([py, "-m", "pip", "download", "-q", "-d", os.path.join(tmp, "dl")] + reqs)
        t0 = time.perf_counter()
        run([py, "-m", "pip", "install", "-q"] + flags + reqs)
        seconds = time.perf_counter() - t0
        dists = {d["name"].lower(): d["version"]
                 for d in json.loads(run([py, "-m", "pip", "list", "--format", "json"]).stdout)}
        size = du_mb(venv)  # measured before --check / --pytest add anything
        row = {"label": args.label, "source": args.rev or "work tree", "orbax requirement": args.orbax or "(pyproject.toml)",
               "orbax-checkpoint": dists.get("orbax-checkpoint", "-"), "jax": dists.get("jax", "-"),
               "packages": len([d for d in dists if d not in ("pip", "setuptools")]),
               "venv MB": f"{size:.0f}", "install s": f"{seconds:.1f}",
               "pip cache": "none (--no-cache-dir)" if args.cold else "warm (primed)",
               "gcsfs/gcs/grpcio/aiohttp": " ".join("y" if h in dists else "n" for h in HEAVY),
               "round trip": "-", "restores": "-", "test_checkpoint.py": "-"}
        if args.check:
            os.makedirs(args.ckpt_dir, exist_ok=True)
            out = subprocess.run([py, "-c", CHECK, args.ckpt_dir, args.label], text=True, capture_output=True,
                                 cwd=tmp, env={**os.environ, "JAX_PLATFORMS": "cpu"})
            if out.returncode:
                row["round trip"] = "error: " + (out.stderr.strip().splitlines() or ["?"])[-1][:100]
            else:
                res = json.loads(out.stdout.strip().splitlines()[-1])
                row["round trip"] = "ok" if res["round_trip"] is True else "FAIL"
                row["restores"] = " ".join(f"{k}:{'ok' if v is True else 'FAIL'}" for k, v in res["restores"].items()) \
                    or "(none yet)"
                for k, v in res["restores"].items():
                    if v is not True:
                        print(f"restore of {k}: {v}", file=sys.stderr)
        if args.pytest:
            run([py, "-m", "pip", "install", "-q", "pytest", "hypothesis"])
            out = subprocess.run([py, "-m", "pytest", "-q", "-p", "no:xdist", "-p", "no:cacheprovider", "-o", "addopts=",
                                  os.path.join("tests", "test_checkpoint.py")], text=True, capture_output=True,
                                 cwd=src, env={**os.environ, "JAX_PLATFORMS": "cpu"})
            last = (out.stdout.strip().splitlines() or [f"exit {out.returncode}"])[-1]
            row["test_checkpoint.py"] = last.strip("= ")
            if out.returncode:
                print(out.stdout[-4000:] + out.stderr[-4000:], file=sys.stderr)
        return row
    finally:
        if args.keep:
            print(f"venv kept in {tmp}", file=sys.stderr)
        else:
            shutil.rmtree(tmp, ignore_errors=True)


def save(row: dict) -> str:
    path_csv, path_md = os.path.join(RESULTS, "install_size.csv"), os.path.join(RESULTS, "install_size.md")
    rows = []
    if os.path.exists(path_csv):
        with open(path_csv, newline="", encoding="utf-8") as fh:
            rows = [r for r in csv.DictReader(fh) if r.get("label") != row["label"]]
    rows.append(row)
    os.makedirs(RESULTS, exist_ok=True)
    with open(path_csv, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, COLUMNS)
        w.writeheader()
        w.writerows({c: r.get(c, "-") for c in COLUMNS} for r in rows)
    md = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    md += ["| " + " | ".join(str(r.get(c, "-")) for c in COLUMNS) + " |" for r in rows]
    text = "\n".join(md) + "\n"
    with open(path_md, "w", encoding="utf-8") as fh:
        fh.write(f"Fresh venv + `pip install <repo>` (Python {sys.version.split()[0]}); "
                 "made by experiments/install_size.py\n\n" + text)
    return text


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--label", required=True, help="row name (a rerun with the same label replaces the row)")
    ap.add_argument("--orbax", default="", help="extra requirement, e.g. 'orbax-checkpoint>=0.5,<0.12.12'")
    ap.add_argument("--cold", action="store_true", help="time with --no-cache-dir (downloads included)")
    ap.add_argument("--check", action="store_true", help="checkpoint round trip + restore other labels' checkpoints")
    ap.add_argument("--pytest", action="store_true", help="run tests/test_checkpoint.py in the venv")
    ap.add_argument("--ckpt-dir", default=os.path.join(tempfile.gettempdir(), "mpsjax-install-size-ckpt"),
                    help="where --check keeps one checkpoint per label (default: %(default)s)")
    ap.add_argument("--rev", default="", help="install (and test) git revision REV instead of the work tree")
    ap.add_argument("--keep", action="store_true", help="keep the temporary venv")
    args = ap.parse_args(argv)
    print(save(measure(args)), end="")


if __name__ == "__main__":
    main()
