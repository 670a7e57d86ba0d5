#!/usr/bin/env bash
# Build a separate virtual environment for the peer solver jax-sph 0.1.0 (github.com/tumaer/jax-sph),
# so that its old, pinned jax never meets mpsjax's own environment.
#
#   bash experiments/peers/setup_jaxsph.sh        # rerunnable: it deletes and rebuilds the venv
#
# Choices, from jax-sph 0.1.0's wheel metadata (pip download jax-sph==0.1.0 --no-deps):
#   Requires-Python: >=3.9,<=3.11   Requires-Dist: jax[cpu]==0.4.29, jaxlib==0.4.29, absl-py>=2.1.0,
#   h5py>=3.9.0, jraph>=0.0.6.dev0, matscipy>=0.8.0, omegaconf>=2.3.0, pandas>=2.1.4, pyvista>=0.42.2
# * Python: `python3` on PATH here is pyenv's 3.11.7; /usr/bin/python3.11 is Debian's 3.11.2 (no other
#   python3.x, no uv). Either is inside what jax 0.4.29 supports (3.9-3.12, cp311 wheels exist), so no
#   older interpreter is needed; the venv is built from /usr/bin/python3.11 (a system interpreter that
#   does not move with pyenv; override with PYTHON=...). jax-sph's "<=3.11" is, in PEP 440, <= 3.11.0,
#   which excludes every 3.11.x patch release although the author meant "3.11.x"; so jax-sph itself is
#   installed with --no-deps --ignore-requires-python and its dependencies are installed here by hand.
# * jax/jaxlib: exactly the pinned 0.4.29 (cp311 manylinux wheel exists; CPU only, no GPU here).
# * numpy 1.26.4 (the last 1.x) and scipy < 1.14: jax-sph 0.1.0 (April 2024) and jax 0.4.29 were
#   made and tested against NumPy 1.x; holding NumPy 1.x is the conservative choice and keeps pip
#   from pulling NumPy 2 through h5py/pandas/pyvista. jax-sph uses scipy.spatial.KDTree.
# * matplotlib: imported by jax_sph/visualize.py but not declared; installed so that import works.
# * pyvista (and its vtk) is imported at top level by jax_sph/io_state.py, which simulate.py uses,
#   so it is required even though the benchmark writes no VTK files.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
PY="${PYTHON:-/usr/bin/python3.11}"
VENV="$HERE/.venv"
rm -rf "$VENV"
"$PY" -m venv "$VENV"
PIP="$VENV/bin/python -m pip"
$PIP install -q --upgrade pip
$PIP install -q \
  "jax[cpu]==0.4.29" "jaxlib==0.4.29" "numpy==1.26.4" "scipy>=1.9,<1.14" "ml_dtypes>=0.2,<0.5" \
  "absl-py>=2.1.0" "h5py>=3.9.0" "jraph>=0.0.6.dev0" "matscipy>=0.8.0" "omegaconf>=2.3.0" \
  "pandas>=2.1.4" "pyvista>=0.42.2" "matplotlib"
$PIP install -q --no-deps --ignore-requires-python "jax-sph==0.1.0"
"$VENV/bin/python" - <<'PY'
import jax, jaxlib, numpy, importlib.metadata as md
import jax_sph.simulate, jax_sph.case_setup, jax_sph.solver  # noqa: F401  (imports must work)
print("python", __import__("sys").version.split()[0], "jax", jax.__version__, "jaxlib", jaxlib.__version__,
      "numpy", numpy.__version__, "jax-sph", md.version("jax-sph"))
PY
