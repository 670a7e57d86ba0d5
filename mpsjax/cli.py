"""Command line: ``mpsjax run CONFIG --out DIR [--set KEY=VALUE ...] [--resume]`` and ``mpsjax bench``.

Exit codes: 0 ok, 2 bad input (one line naming the key, the value and what is allowed; also a
run that would not fit in memory, or a --resume whose config differs from DIR's), 3 unstable run
(the summary's message says what failed, where, and what to try).
"""
from __future__ import annotations

import argparse
import sys

from .config import ConfigError, load, parse_override


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mpsjax", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a TOML config")
    r.add_argument("config", help="TOML config file")
    r.add_argument("--out", required=True, help="output folder (series.csv, summary.json, config.toml)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a dotted key with a TOML value, e.g. --set solver.dt=2.5e-4")
    r.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    r.add_argument("--resume", action="store_true",
                   help="continue DIR's run from its latest checkpoint (DIR/config.toml must equal the resolved "
                        "config); with no checkpoint, start from scratch")
    b = sub.add_parser("bench", help="benchmark the step (see experiments/bench.py)")
    b.add_argument("--config", default=None, help="scene (default configs/hydrostatic.toml)")
    b.add_argument("--out", default="experiments/results/bench.csv", help="CSV file for the table")
    b.add_argument("--l0", type=float, nargs="+", default=[0.01, 0.007])
    b.add_argument("--precision", nargs="+", default=["float32", "float64"], choices=["float32", "float64"])
    b.add_argument("--steps", type=int, default=50, help="timed steps per repeat")
    b.add_argument("--repeats", type=int, default=5)
    return p




def main(argv=None) -> int:
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse already printed a usage line; bad input is exit code 2
        return int(e.code or 0)
    try:
        if args.cmd == "run":
            overrides = dict(parse_override(s) for s in args.set)
            cfg = load(args.config, overrides)
        elif args.cmd == "bench":
            for v in args.l0:
                if not 0.001 <= v <= 0.05:
                    raise ConfigError("--l0", v, "must be a number in [0.001, 0.05]")
    except ConfigError as e:
        print(f"mpsjax: error: {e}", file=sys.stderr)
        return 2
    from . import simulate  # imports jax: after validation, so a typo costs no start-up

    simulate.enable_compilation_cache()
    if args.cmd == "bench":
        from .bench import main as bench_main

        return bench_main(args)
    try:
        summary = simulate.run(cfg, args.out, progress=False if args.no_progress else None, resume=args.resume)
    except ConfigError as e:  # memory refusal, or --resume against a different config
        print(f"mpsjax: error: {e}", file=sys.stderr)
        return 2
    if summary["status"] != "ok":
        print(f"mpsjax: {summary['message']}", file=sys.stderr)
        return 3
    peaks = ", ".join(f"{k} {v:.1f} Pa" for k, v in summary["peaks"].items())
    print(f"mpsjax: ok: {summary['steps']} steps, {summary['simulated_time']:.3f} s simulated in "
          f"{summary['wall_time_s']:.1f} s (compile {summary['compile_time_s']:.1f} s), "
          f"{summary['particle_steps_per_s']:.3g} particle-steps/s, CG {summary['cg_iterations']['mean']:.1f} it/step"
          + (f"; peaks {peaks}" if peaks else "") + f"; output in {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())


def main_exit() -> None:
    """Console-script entry point: exit with main()'s code."""
    sys.exit(main())
