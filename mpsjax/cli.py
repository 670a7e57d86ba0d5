"""Command line: ``mpsjax run CONFIG --out DIR [--set KEY=VALUE ...] [--resume]``, ``mpsjax sweep``,
``mpsjax grad``, ``mpsjax optimize`` and ``mpsjax bench``.

* ``mpsjax sweep CONFIG --param baffles.0.height --values 0.05:0.31:16 --out DIR``: one vmapped,
  sharded run over the values (sweep.csv, series/, sweep.png; :mod:`mpsjax.sweep`).
* ``mpsjax grad CONFIG --param baffles.0.height --objective peak:P1 [--mode forward|reverse]``:
  prints, as its last line, one JSON object with ``value`` (the objective) and ``grad`` (its
  derivative per unit of the parameter) at the config's value (:mod:`mpsjax.gradients`).
* ``mpsjax optimize CONFIG --param baffles.0.height --objective peak:P1 --bounds 0.05,0.30``:
  projected Adam from several starts in one vmapped call per iteration (:mod:`mpsjax.optimize`).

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
                        "config but for the failure thresholds solver.speed_max and solver.cfl_max); with no "
                        "checkpoint, start from scratch")
    def common(q, out_required):
        q.add_argument("config", help="TOML config file")
        q.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a dotted key (as for run)")
        if out_required is not None:
            q.add_argument("--out", required=out_required, default=None, help="output folder")

    def objective_args(q):
        q.add_argument("--objective", default="peak:P1", help="peak:PROBE, mean:PROBE, force:left or force:right")
        q.add_argument("--temperature", type=float, default=None, help="smooth-max temperature, Pa (default 50)")
        q.add_argument("--window", default=None, metavar="T0,T1", help="time window, s (default run.peak_after, run.end_time)")

    sw = sub.add_parser("sweep", help="vmapped sweep over one traced parameter")
    common(sw, True)
    sw.add_argument("--param", required=True, help="traced key, e.g. baffles.0.height")
    sw.add_argument("--values", required=True, help="start:stop:count or v1,v2,...")
    sw.add_argument("--batch", type=int, default=None, help="members per compiled call (default: what memory allows)")
    sw.add_argument("--distributed", action="store_true", help="call jax.distributed.initialize() first (multi-host)")
    sw.add_argument("--no-plot", action="store_true", help="skip sweep.png")
    g = sub.add_parser("grad", help="objective and its derivative with respect to traced parameters")
    common(g, None)
    g.add_argument("--param", action="append", required=True, help="traced key (repeat for several)")
    objective_args(g)
    g.add_argument("--mode", choices=["forward", "reverse"], default="forward")
    g.add_argument("--remat", choices=["none", "chunk", "step", "both"], default="both", help="reverse mode: jax.checkpoint level")
    g.add_argument("--fd", type=float, default=None, metavar="H", help="also a central finite difference with step H (first --param)")
    o = sub.add_parser("optimize", help="projected Adam over one traced parameter, several starts at once")
    common(o, False)
    o.add_argument("--param", required=True, help="traced key, e.g. baffles.0.height")
    objective_args(o)
    o.add_argument("--bounds", required=True, metavar="LO,HI")
    o.add_argument("--starts", default="3", help="a count (spread inside the bounds) or v1,v2,...")
    o.add_argument("--iters", type=int, default=15)
    o.add_argument("--lr", type=float, default=None, help="Adam step, parameter units (default (hi - lo)/10)")
    from .bench import add_arguments as bench_arguments

    bench_arguments(sub.add_parser("bench", help="benchmark the step (see experiments/bench.py)"))
    return p




def main(argv=None) -> int:
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse already printed a usage line; bad input is exit code 2
        return int(e.code or 0)
    try:
        if args.cmd == "bench":
            for v in args.l0:
                if not 0.001 <= v <= 0.05:
                    raise ConfigError("--l0", v, "must be a number in [0.001, 0.05]")
        else:
            overrides = dict(parse_override(s) for s in args.set)
            cfg = load(args.config, overrides)
            extra = _check_design_args(args, cfg)
    except ConfigError as e:
        print(f"mpsjax: error: {e}", file=sys.stderr)
        return 2
    from . import simulate  # imports jax: after validation, so a typo costs no start-up

    simulate.enable_compilation_cache()
    if args.cmd == "bench":
        from .bench import main as bench_main

        return bench_main(args)
    if args.cmd in ("sweep", "grad", "optimize"):
        try:
            return _design(args, cfg, extra)
        except ConfigError as e:
            print(f"mpsjax: error: {e}", file=sys.stderr)
            return 2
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


def _check_design_args(args, cfg) -> dict:
    """Validate sweep/grad/optimize arguments before jax is imported (ConfigError naming them)."""
    from .config import ConfigError as CE

    extra = {}
    if args.cmd not in ("sweep", "grad", "optimize"):
        return extra
    from . import objectives  # light: numpy and jax.numpy only on use

    keys = args.param if isinstance(args.param, list) else [args.param]
    from .simulate import traced_key

    for k in keys:
        traced_key(cfg, k)
    if args.cmd == "sweep":
        from .sweep import member_configs, parse_values

        extra["values"] = parse_values(args.values)
        member_configs(cfg, keys[0], extra["values"])
        if args.batch is not None and args.batch < 1:
            raise CE("--batch", args.batch, "must be >= 1")
        return extra
    objectives.parse(cfg, args.objective)
    if args.temperature is not None and not args.temperature > 0:
        raise CE("--temperature", args.temperature, "must be > 0 (Pa)")
    extra["temperature"] = args.temperature if args.temperature is not None else objectives.DEFAULT_TEMPERATURE
    if args.window is not None:
        try:
            w = tuple(float(v) for v in args.window.split(","))
            assert len(w) == 2
        except (ValueError, AssertionError):
            raise CE("--window", args.window, "must be 'T0,T1' (seconds)") from None
        extra["window"] = objectives.window_of(cfg, w)
    else:
        extra["window"] = None
    if args.cmd == "grad" and args.fd is not None and not args.fd > 0:
        raise CE("--fd", args.fd, "must be > 0 (parameter units)")
    if args.cmd == "optimize":
        from .optimize import parse_bounds
        from .sweep import member_configs

        extra["bounds"] = parse_bounds(args.bounds)
        member_configs(cfg, keys[0], list(extra["bounds"]))
        extra["starts"] = int(args.starts) if args.starts.strip().isdigit() else [float(v) for v in args.starts.split(",")]
        if args.iters < 1:
            raise CE("--iters", args.iters, "must be >= 1")
    return extra


def _design(args, cfg, extra) -> int:
    import json
    import time

    if args.cmd == "sweep":
        if args.distributed:
            import jax

            jax.distributed.initialize()
        from . import sweep

        res = sweep.sweep(cfg, args.param, extra["values"], args.out, batch=args.batch, progress=True, plot=not args.no_plot)
        bad = [m for m in res["members"] if m["status"] != "ok"]
        print(f"mpsjax: sweep of {args.param} over {len(res['values'])} values in {res['wall_s']:.1f} s "
              f"(batch {res['batch']}, {len(res['devices'])} device(s)); {len(bad)} unstable; output in {args.out}", file=sys.stderr)
        for m in bad:
            print(f"mpsjax: {args.param} = {m['value']:g}: {m['message']}", file=sys.stderr)
        return 0
    if args.cmd == "grad":
        from . import gradients

        t0 = time.perf_counter()
        kw = dict(window=extra["window"], temperature=extra["temperature"])
        if args.mode == "forward":
            r = gradients.forward(cfg, args.param, args.objective, **kw)[0]
        else:
            r = gradients.reverse(cfg, args.param, args.objective, remat=args.remat, **kw)[0]
        out = {"param": args.param[0] if len(args.param) == 1 else args.param, "objective": args.objective,
               "mode": args.mode, "at": r["values"][0] if len(args.param) == 1 else r["values"],
               "value": r["value"], "grad": r["grad"][0] if len(args.param) == 1 else r["grad"],
               "temperature": extra["temperature"], "window": extra["window"], "status": r["status"], "message": r["message"]}
        if args.fd is not None:
            fd = gradients.finite_difference(cfg, args.param[0], args.objective, args.fd, **kw)
            out["fd"], out["fd_h"] = fd["fd"], args.fd
        out["wall_s"] = time.perf_counter() - t0
        print(json.dumps(out))
        return 0 if r["status"] == "ok" else 3
    from . import optimize

    res = optimize.optimize(cfg, args.param, args.objective, extra["bounds"], extra["starts"], iters=args.iters, lr=args.lr,
                            window=extra["window"], temperature=extra["temperature"], out_dir=args.out, progress=True)
    print(json.dumps({"best": res["best"], "final": res["final"], "wall_s": res["wall_s"]}))
    return 0 if res["best"] is not None else 3


if __name__ == "__main__":
    sys.exit(main())


def main_exit() -> None:
    """Console-script entry point: exit with main()'s code."""
    sys.exit(main())
