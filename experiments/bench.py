"""Benchmark table of the compiled MPS step (see mpsjax/bench.py).

    python experiments/bench.py --out experiments/results/bench.csv
"""
import sys

from mpsjax import bench, simulate

if __name__ == "__main__":
    simulate.enable_compilation_cache()
    sys.exit(bench.main(bench._parser().parse_args()))
