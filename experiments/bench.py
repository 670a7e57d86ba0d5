"""Benchmark table of the compiled MPS step (see mpsjax/bench.py).

    python experiments/bench.py --out experiments/results/bench.csv
"""
import sys

import _common

_common.setup()
from mpsjax import bench  # noqa: E402

if __name__ == "__main__":
    ap = bench.parser()
    ap.set_defaults(out="experiments/results/bench.csv")  # the committed table (mpsjax bench writes to runs/)
    sys.exit(bench.main(ap.parse_args()))
