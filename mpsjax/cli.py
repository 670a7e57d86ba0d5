"""Command line: ``mpsjax run CONFIG --out DIR [--set KEY=VALUE ...] [--resume | --overwrite]``,
``mpsjax plot DIR``, ``mpsjax sweep``, ``mpsjax grad``, ``mpsjax optimize``, ``mpsjax search`` and
``mpsjax bench``.

CONFIG is a TOML file or the name of a bundled config (``hydrostatic``, ``dambreak``,
``study_validation``, ``study_case1`` ... ``study_case4``; ``mpsjax configs`` lists them).

* ``mpsjax sweep CONFIG --param baffles.0.height --values 0.05:0.31:16 --out DIR``: one vmapped,
  sharded run over the values (DIR/sweep.csv, DIR/members/NNN/, DIR/plot_sweep.png).
* ``mpsjax grad CONFIG --param baffles.0.height --objective peak:P1 [--mode forward|reverse]``:
  prints, as its last line, one JSON object with ``value`` and ``grad``.
* ``mpsjax optimize CONFIG --param baffles.0.height --objective peak:P1 --bounds 0.05,0.30``:
  projected Adam from several starts in one vmapped call per iteration.
* ``mpsjax search CONFIG --param baffles.0.height --values 0.05:0.30:16 --levels 0.03,0.02
  --objective cyclepeak:P1 --out DIR``: the multi-fidelity search (:mod:`mpsjax.search`), level by
  level; the same command continues an interrupted search.

Exit codes: 0 ok, 2 bad input (one line naming the key, the value and what is allowed; also a
run that would not fit in memory, an output folder that already holds a run, or a --resume whose
config differs from DIR's), 3 unstable run (the message says what failed, where, and what to try;
for a sweep: a member failed).

JAX is imported only after the arguments and the config have been checked, so ``--help`` and a
typo answer at once.  The CLI turns on JAX's 64-bit mode (float64 configs need it) and the
persistent compilation cache.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

from . import __version__
from .config import ConfigError, bundled, load, parse_override


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mpsjax", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"mpsjax {__version__}")
    sub = p.add_subparsers(dest="cmd", required=True)

    def common(q, out_required):
        q.add_argument("config", help="TOML config file, or a bundled config's name (mpsjax configs)")
        q.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a dotted key with a TOML value, e.g. --set solver.dt=2.5e-4")
        if out_required is not None:
            q.add_argument("--out", required=out_required, default=None, help="output folder")

    def folder_args(q):
        q.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
        g = q.add_mutually_exclusive_group()
        g.add_argument("--resume", action="store_true",
                       help="continue DIR's run from its latest checkpoint (DIR/config.toml must equal the resolved "
                            "config but for the failure thresholds solver.speed_max and solver.cfl_max); with no "
                            "checkpoint, start from scratch")
        g.add_argument("--overwrite", action="store_true", help="replace the run already in DIR (its outputs are removed)")

    def cpu_devices_arg(q):
        q.add_argument("--cpu-devices", type=int, default=0, metavar="N",
                       help="on a CPU, split the members over N host devices that run at once (default 0: one per "
                            "core, at most one per member; 1: all members vmapped on one device)")

    def objective_args(q):
        q.add_argument("--objective", default="peak:P1",
                       help="peak:PROBE, cyclepeak:PROBE, combined:W1*PROBE1+W2*PROBE2, mean:PROBE, force:left or force:right")
        q.add_argument("--temperature", type=float, default=None, help="smooth-max temperature, Pa (default 50)")
        q.add_argument("--window", default=None, metavar="T0,T1", help="time window, s (default run.peak_after, run.end_time)")
        q.add_argument("--estimator", default="exact", help="exact (forward/reverse mode of the whole run), smoothed "
                       "(slope of the Gaussian-smoothed objective from antithetic pairs), windowed (tangents restarted "
                       "every --window-s); see docs/design.md")
        q.add_argument("--sigma", type=float, default=None, help="smoothed: smoothing width, parameter units "
                       "(default a tenth of the value, or of the bounds' range for optimize)")
        q.add_argument("--pairs", type=int, default=None, help="smoothed: antithetic pairs per point (default 4)")
        q.add_argument("--seeds", default=None, help="realisations (run.seed): a count N (1..N) or s1,s2,...; smoothed: "
                       "one per pair (default 1..pairs); exact, windowed: averaged (default the config's seed)")
        q.add_argument("--window-s", type=float, default=None, help="windowed: window length, s (default 0.5)")

    r = sub.add_parser("run", help="run a config")
    common(r, True)
    folder_args(r)
    pl = sub.add_parser("plot", help="figures of a run or sweep folder (plot_series.png, plot_snapshots.png, plot_sweep.png)")
    pl.add_argument("dir", help="a run folder (series.csv) or a sweep folder (sweep.csv)")
    sub.add_parser("configs", help="list the bundled configs")
    sw = sub.add_parser("sweep", help="vmapped sweep over one traced parameter")
    common(sw, True)
    folder_args(sw)
    sw.add_argument("--param", required=True, help="traced key, e.g. baffles.0.height")
    sw.add_argument("--values", required=True, help="start:stop:count or v1,v2,...")
    sw.add_argument("--seeds", default=None, help="realisations per value (run.seed): a count N (seeds 1..N) or s1,s2,...; "
                                                  "members are every value with every seed")
    sw.add_argument("--batch", type=int, default=None, help="members per compiled call (default: what memory allows)")
    sw.add_argument("--distributed", action="store_true", help="call jax.distributed.initialize() first (several processes)")
    cpu_devices_arg(sw)
    sw.add_argument("--no-plot", action="store_true", help="skip plot_sweep.png")
    g = sub.add_parser("grad", help="objective and its derivative with respect to traced parameters")
    common(g, None)
    g.add_argument("--param", action="append", required=True, help="traced key (repeat for several)")
    objective_args(g)
    g.add_argument("--mode", choices=["forward", "reverse"], default="forward")
    g.add_argument("--remat", choices=["none", "chunk", "step", "both"], default="both", help="reverse mode: jax.checkpoint level")
    g.add_argument("--fd", type=float, default=None, metavar="H", help="also a central finite difference with step H (first --param)")
    g.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    cpu_devices_arg(g)
    o = sub.add_parser("optimize", help="projected Adam over one traced parameter, several starts at once")
    common(o, False)
    o.add_argument("--param", required=True, help="traced key, e.g. baffles.0.height")
    objective_args(o)
    o.add_argument("--bounds", required=True, metavar="LO,HI")
    o.add_argument("--starts", default="3", help="a count (spread inside the bounds) or v1,v2,...")
    o.add_argument("--iters", type=int, default=15)
    o.add_argument("--lr", type=float, default=None, help="Adam step, parameter units (default (hi - lo)/10)")
    o.add_argument("--min-z", type=float, default=2.0,
                   help="take Adam's step whole where |grad/stderr| >= this, scaled down to half of it, held below "
                        "(default %(default)s; 0: off)")
    o.add_argument("--overwrite", action="store_true", help="replace the optimisation already in --out")
    cpu_devices_arg(o)
    se = sub.add_parser("search", help="multi-fidelity search over one traced parameter: a coarse level sweeps the "
                                       "values with seeds, finer levels run only those it could not rule out")
    common(se, True)
    se.add_argument("--param", required=True, help="traced key, e.g. baffles.0.height")
    se.add_argument("--values", required=True, help="the coarsest level's values, evenly spaced: start:stop:count "
                                                    "(count >= 3); finer levels choose from a grid twice as dense")
    se.add_argument("--levels", required=True, metavar="L0,L0,...", help="particle spacing of each level, coarse to fine, "
                                                                        "e.g. 0.03,0.02,0.014")
    se.add_argument("--objective", action="append", default=None, help="repeat for several (the first decides where a "
                    "finer level must bracket): peak:PROBE, cyclepeak:PROBE, combined:W1*PROBE1+W2*PROBE2, mean:PROBE, "
                    "force:left|right (default peak:P1)")
    se.add_argument("--level-set", action="append", default=[], metavar="L0:KEY=VALUE",
                    help="an override for one level only, e.g. 0.03:solver.dt=1.5e-3")
    se.add_argument("--seeds", type=int, default=3, help="realisations per value at the coarsest level (default %(default)s)")
    se.add_argument("--fine-seeds", type=int, default=2, help="realisations per value in a finer level's first round "
                                                              "(default %(default)s)")
    se.add_argument("--max-values", type=int, default=6, help="values a finer level runs at most, brackets aside (default %(default)s)")
    se.add_argument("--max-seeds", type=int, default=4, help="seeds per value at most, after top-up rounds (default %(default)s)")
    se.add_argument("--max-rounds", type=int, default=3, help="rounds per level at most: the first, then brackets and "
                                                              "seed top-ups (default %(default)s)")
    se.add_argument("--no-progress", action="store_true", help="no progress bars on stderr")
    se.add_argument("--overwrite", action="store_true", help="replace the search already in --out (the same "
                    "command without it continues that search)")
    cpu_devices_arg(se)
    from .bench import add_arguments as bench_arguments  # noqa: E402  (argparse only: bench imports jax lazily below)

    bench_arguments(sub.add_parser("bench", help="benchmark the step (see experiments/bench.py)"))
    return p


def cpu_device_count(asked: int, members: int, cores: int | None = None) -> int:
    """How many CPU devices a batch of ``members`` is split over: ``asked`` when > 0, else one per
    core (os.sched_getaffinity, else os.cpu_count), at most one per member.  A single XLA CPU
    computation keeps two cores only partly busy (its threads wait on each other between the
    step's many small kernels); members on separate devices run as separate computations at once
    (experiments/bench_sweep.py measures the throughput)."""
    import os

    if asked > 0:
        return asked
    if cores is None:
        try:
            cores = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            cores = os.cpu_count() or 1
    return max(1, min(cores, members))


def _member_count(args, extra) -> int:
    """Members of a sweep (--values) or an optimisation (--starts), from the validated arguments."""
    if args.cmd == "sweep":
        if not (isinstance(extra, dict) and "values" in extra):
            return 1
        return len(extra["values"]) * len(extra.get("seeds") or [0])
    if args.cmd == "search":
        return len(extra["coarse"]) * args.seeds
    per_point = 1
    if isinstance(extra, dict) and getattr(args, "estimator", "exact") == "smoothed":
        per_point = 2 * extra.get("pairs", 1)
    elif isinstance(extra, dict) and extra.get("seeds"):
        per_point = len(extra["seeds"])
    if isinstance(extra, dict) and "starts" in extra:
        starts = extra["starts"]
        return (starts if isinstance(starts, int) else len(starts)) * per_point
    return per_point


def _error(e: Exception) -> int:
    print(f"mpsjax: error: {e}", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    try:
        parser = _parser()
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse printed a usage line (or --help / --version); bad input is exit code 2
        return int(e.code or 0)
    if args.cmd == "configs":
        for name, path in bundled().items():
            print(f"{name:18s} {path}")
        return 0
    if args.cmd == "plot":
        from . import plot

        try:
            paths = plot.plot_dir(args.dir)
        except (FileNotFoundError, ValueError, ConfigError) as e:
            return _error(e)
        for path in paths:
            print(path)
        return 0
    try:
        if args.cmd == "bench":
            for v in args.l0:
                if not 0.001 <= v <= 0.05:
                    raise ConfigError("--l0", v, "must be a number in [0.001, 0.05]")
        else:
            overrides = dict(parse_override(s) for s in args.set)
            cfg = load(args.config, overrides)
            extra = _check_design_args(args, cfg)
            if args.cmd == "search":
                from .search import claim  # light: no jax

                claim(args.out, extra["record"], overwrite=args.overwrite)
            elif args.cmd in ("run", "sweep", "optimize") and args.out is not None and not getattr(args, "distributed", False):
                from .outputs import claim  # light: no jax

                claim(args.out, overwrite=getattr(args, "overwrite", False), resume=getattr(args, "resume", False))
    except ConfigError as e:
        return _error(e)
    if getattr(args, "distributed", False):  # process 0 claims the output folder (sweep.sweep)
        import os

        from . import devices

        env = lambda k: int(os.environ[k]) if os.environ.get(k) else None
        devices.initialize(os.environ.get("JAX_COORDINATOR_ADDRESS"), env("JAX_NUM_PROCESSES"), env("JAX_PROCESS_ID"))
    import jax  # after validation, so a typo costs no start-up

    jax.config.update("jax_enable_x64", True)
    if args.cmd in ("sweep", "optimize", "grad", "search") and not getattr(args, "distributed", False):
        try:
            jax.config.update("jax_num_cpu_devices", cpu_device_count(args.cpu_devices, _member_count(args, extra)))
        except RuntimeError:  # JAX already started in this process (main() called from Python): its devices stay
            pass
    from . import compilation

    compilation.enable_compilation_cache()
    try:
        if args.cmd == "bench":
            from .bench import main as bench_main

            return bench_main(args)
        if args.cmd == "run":
            return _run(args, cfg)
        if args.cmd == "search":
            return _search(args, extra)
        return _design(args, cfg, extra)
    except ConfigError as e:  # memory refusal, --resume against a different config, ...
        return _error(e)


def _progress(args, cfg) -> bool:
    """The progress bar: run.progress unless --no-progress."""
    return cfg.run.progress and not getattr(args, "no_progress", False)


def _run(args, cfg) -> int:
    from . import simulate

    summary = simulate.run(cfg, args.out, resume=args.resume, overwrite=args.overwrite, progress=_progress(args, cfg))
    if summary["status"] != "ok":
        print(f"mpsjax: {summary['message']}", file=sys.stderr)
        return 3
    peaks = ", ".join(f"{k} {v:.1f} Pa" for k, v in summary["peaks"].items() if v is not None)
    print(f"mpsjax: ok: {summary['steps']} steps, {summary['simulated_time']:.3f} s simulated in "
          f"{summary['wall_time_s']:.1f} s (compile {summary['compile_time_s']:.1f} s), "
          f"{summary['particle_steps_per_s']:.3g} particle-steps/s, CG {summary['cg_iterations']['mean']:.1f} it/step"
          + (f"; peaks {peaks}" if peaks else "") + f"; output in {args.out} (mpsjax plot {args.out})", file=sys.stderr)
    return 0


def parse_seeds(cfg, text: str) -> list[int]:
    """'N' -> seeds 1..N; 's1,s2,...' -> those (distinct whole numbers in run.seed's range);
    ConfigError naming --seeds otherwise."""
    from .traced import member_configs

    t = text.strip()
    try:
        seeds = list(range(1, int(t) + 1)) if t.isdigit() else [int(v) for v in t.split(",") if v.strip()]
    except ValueError:
        seeds = []
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise ConfigError("--seeds", text, "must be a count N >= 1 (seeds 1..N) or distinct whole numbers >= 0, s1,s2,...")
    try:
        member_configs(cfg, "run.seed", seeds)
    except ConfigError as e:
        raise ConfigError("--seeds", text, str(e)) from None
    return seeds


def _check_design_args(args, cfg) -> dict:
    """Validate sweep/grad/optimize arguments before jax is imported (ConfigError naming them)."""
    from . import objectives
    from .design import Design
    from .traced import member_configs, parse_values, traced_key

    extra = {}
    if args.cmd == "search":
        return _check_search_args(args, cfg)
    if args.cmd not in ("sweep", "grad", "optimize"):
        return extra
    keys = args.param if isinstance(args.param, list) else [args.param]
    for k in keys:
        traced_key(cfg, k)
    if args.cmd in ("sweep", "optimize", "grad") and args.cpu_devices < 0:
        raise ConfigError("--cpu-devices", args.cpu_devices, "must be >= 0 (0: one per core)")
    if args.cmd == "sweep":
        extra["values"] = parse_values(args.values)
        member_configs(cfg, keys[0], extra["values"])
        extra["seeds"] = None if args.seeds is None else parse_seeds(cfg, args.seeds)
        if args.batch is not None and args.batch < 1:
            raise ConfigError("--batch", args.batch, "must be >= 1")
        return extra
    window = None
    if args.window is not None:
        try:
            window = tuple(float(v) for v in args.window.split(","))
            if len(window) != 2:
                raise ValueError
        except ValueError:
            raise ConfigError("--window", args.window, "must be 'T0,T1' (seconds)") from None
    temperature = args.temperature if args.temperature is not None else objectives.DEFAULT_TEMPERATURE
    extra["objective"] = objectives.parse(cfg, args.objective, window, temperature)  # parsed once, here
    extra["design"] = Design.of(cfg, keys)
    from . import estimators

    extra["seeds"] = None if args.seeds is None else parse_seeds(cfg, args.seeds)
    pairs = args.pairs
    if args.estimator == "smoothed" and pairs is None:
        pairs = len(extra["seeds"]) if extra["seeds"] else estimators.DEFAULT_PAIRS
    estimators.check_options(args.estimator, sigma=args.sigma, pairs=pairs, window_s=args.window_s,
                             seeds=extra["seeds"], mode=getattr(args, "mode", "forward"))
    for opt, v, only in (("--sigma", args.sigma, "smoothed"), ("--pairs", args.pairs, "smoothed"),
                         ("--window-s", args.window_s, "windowed")):
        if v is not None and args.estimator != only:
            raise ConfigError(opt, v, f"applies to --estimator {only} only (not {args.estimator})")
    extra["pairs"] = pairs or estimators.DEFAULT_PAIRS
    if args.cmd == "grad" and len(keys) > 1 and args.estimator != "exact":
        raise ConfigError("--param", keys, f"--estimator {args.estimator} takes one --param (exact takes several)")
    if args.cmd == "grad" and args.fd is not None and not args.fd > 0:
        raise ConfigError("--fd", args.fd, "must be > 0 (parameter units)")
    if args.cmd == "optimize":
        from .optimize import parse_bounds, parse_starts

        extra["bounds"] = parse_bounds(args.bounds)
        member_configs(cfg, keys[0], list(extra["bounds"]))
        extra["starts"] = parse_starts(args.starts, extra["bounds"])
        if args.iters < 1:
            raise ConfigError("--iters", args.iters, "must be >= 1")
        if args.lr is not None and not args.lr > 0:
            raise ConfigError("--lr", args.lr, "must be > 0 (parameter units)")
        if not args.min_z >= 0:
            raise ConfigError("--min-z", args.min_z, "must be >= 0 (0: every step taken whole)")
    return extra


def _check_search_args(args, cfg) -> dict:
    """`mpsjax search`'s arguments, validated (ConfigError naming them): {'levels': [search.Level],
    'specs', 'coarse', 'grid', 'bounds', 'bracket', 'record' (what the output folder keeps to
    know a continued search from another)}."""
    from . import objectives, search
    from .config import to_toml
    from .traced import member_configs, parse_values, traced_key

    traced_key(cfg, args.param)
    if args.cpu_devices < 0:
        raise ConfigError("--cpu-devices", args.cpu_devices, "must be >= 0 (0: one per core)")
    coarse, grid, bounds, bracket = search.grids_of(parse_values(args.values))
    l0s = search.parse_levels(args.levels)
    sets = search.parse_level_sets(args.level_set, l0s)
    for opt, v, lo in (("--seeds", args.seeds, 2), ("--fine-seeds", args.fine_seeds, 2), ("--max-values", args.max_values, 3),
                       ("--max-seeds", args.max_seeds, 2), ("--max-rounds", args.max_rounds, 1)):
        if v < lo:
            why = {"--seeds": " (a level's noise needs two realisations of a value)",
                   "--fine-seeds": " (a level's noise needs two realisations of a value)",
                   "--max-values": " (the best and a neighbour on each side)"}.get(opt, "")
            raise ConfigError(opt, v, f"must be >= {lo}{why}")
    if args.max_seeds < max(args.seeds, args.fine_seeds):
        raise ConfigError("--max-seeds", args.max_seeds, f"must be >= --seeds and --fine-seeds ({max(args.seeds, args.fine_seeds)})")
    specs = list(dict.fromkeys(args.objective or ["peak:P1"]))
    levels = []
    overrides = dict(parse_override(x) for x in args.set)
    for i, l0 in enumerate(l0s):
        lcfg = load(args.config, {**overrides, "l0": l0, **sets[l0]})
        member_configs(lcfg, args.param, [bounds[0], bounds[1]])
        for sp in specs:
            objectives.parse(lcfg, sp)
        first = args.seeds if i == 0 else args.fine_seeds
        levels.append(search.Level(l0, lcfg, first, len(coarse) if i == 0 else args.max_values, args.max_seeds,
                                   args.max_rounds))
    record = {"config": to_toml(cfg), "param": args.param, "values": coarse.tolist(), "levels": l0s,
              "level_set": {f"{x:g}": v for x, v in sets.items() if v}, "objectives": specs,
              "seeds": args.seeds, "fine_seeds": args.fine_seeds, "max_values": args.max_values,
              "max_seeds": args.max_seeds, "max_rounds": args.max_rounds}
    return {"levels": levels, "specs": specs, "coarse": coarse, "grid": grid, "bounds": bounds, "bracket": bracket,
            "record": record}


def _search(args, extra) -> int:
    """`mpsjax search`: run (or continue) the search; each level's answer on stderr, all of them as
    one JSON line on stdout and in --out/answer.json; exit 3 when a level has no member that ran."""
    import os

    from . import io, search

    t0 = time.perf_counter()
    log = (lambda m: print(f"mpsjax: [{time.perf_counter() - t0:6.0f} s] {m}", file=sys.stderr, flush=True))  # noqa: E731
    res = search.run(extra["levels"], args.param, extra["specs"], extra["grid"], extra["bounds"], extra["bracket"],
                     os.path.join(args.out, "runs"), args.out, coarse_grid=extra["coarse"],
                     progress=not args.no_progress and extra["levels"][0].cfg.run.progress, log=log)
    rep = search.report(res, extra["bounds"])
    for lv in rep:
        for sp, a in lv["answers"].items():
            print(f"mpsjax: l0 = {lv['l0']:g}, {sp}: {search.describe(a)}", file=sys.stderr)
    out = {"param": args.param, "bounds": list(extra["bounds"]), "levels": rep,
           "members": sum(lv["members"] for lv in rep), "wall_s": time.perf_counter() - t0}
    io.write_json_atomic(os.path.join(args.out, "answer.json"), out)
    print(json.dumps(out))
    return 3 if any(lv["members"] == lv["failed"] for lv in rep) else 0


def _design(args, cfg, extra) -> int:
    if args.cmd == "sweep":
        from . import plot, sweep

        res = sweep.sweep(cfg, args.param, extra["values"], args.out, batch=args.batch, resume=args.resume, seeds=extra["seeds"],
                          overwrite=args.overwrite, progress=_progress(args, cfg))
        import jax

        if jax.process_index() == 0 and not args.no_plot:
            plot.plot_sweep(args.out)
        what = (f"{len(extra['values'])} values x {len(extra['seeds'])} seeds" if extra["seeds"] else f"{len(res['values'])} values")
        print(f"mpsjax: sweep of {args.param} over {what} in {res['wall_s']:.1f} s "
              f"(batch {res['batch']}, {len(res['devices'])} device(s)); {res['failed']} unstable; output in {args.out}",
              file=sys.stderr)
        for m in res["members"]:
            if m["status"] != "ok":
                seed = f" (seed {m['seed']})" if "seed" in m else ""
                print(f"mpsjax: {args.param} = {m['value']:g}{seed}: {m['message']}", file=sys.stderr)
        return 3 if res["failed"] else 0
    if args.cmd == "grad":
        return _grad(args, cfg, extra)
    from . import optimize, plot

    res = optimize.optimize(cfg, args.param, extra["objective"], extra["bounds"], extra["starts"], iters=args.iters, lr=args.lr,
                            out_dir=args.out,
                            progress=cfg.run.progress, estimator=args.estimator, sigma=args.sigma, pairs=extra["pairs"],
                            seeds=extra["seeds"], window_s=args.window_s, min_z=args.min_z)
    if args.out is not None:
        import os

        plot.optimizer_history(res, os.path.join(args.out, "history.png"))
    print(json.dumps({"best": res["best"], "final": res["final"], "estimator": res["estimator"],
                      "cost_forward_runs": res["cost_forward_runs"], "warnings": res["warnings"], "stopped": res["stopped"],
                      "wall_s": res["wall_s"]}))
    return 0 if res["best"] is not None else 3


def _grad(args, cfg, extra) -> int:
    """`mpsjax grad`: the estimate (one --param) or the exact gradient (several), as one JSON line;
    exit 3 when it is not 'ok'."""
    from . import estimators, gradients, problem

    t0 = time.perf_counter()
    obj, design = extra["objective"], extra["design"]
    prob = problem.build(cfg)
    meta = {"temperature": obj.temperature, "window": obj.window}
    if len(design.keys) == 1:
        at = float(design.values_of(prob.params)[0])
        (r,), prob = estimators.estimate(prob, design.keys[0], obj, [at], args.estimator, sigma=args.sigma,
                                         pairs=extra["pairs"], seeds=extra["seeds"],
                                         window_s=args.window_s or estimators.DEFAULT_WINDOW_S, mode=args.mode,
                                         progress=_progress(args, cfg))
        d = r.as_dict()
        out = {"param": design.keys[0], "objective": obj.text, **{k: v for k, v in d.items() if k != "samples"},
               **meta, "samples": d["samples"]}
    else:  # exact, several parameters at once (one realisation)
        if args.mode == "forward":
            (r,), prob = gradients.forward(prob, design, obj, progress=_progress(args, cfg))
        else:
            (r,), prob = gradients.reverse(prob, design, obj, remat=args.remat)
        out = {"param": list(design.keys), "objective": obj.text, "estimator": "exact", "mode": args.mode,
               "at": r.values, "value": r.value, "grad": r.grad, "stderr": None,
               "stderr_note": "one realisation: a standard error needs one --param and two or more --seeds",
               "cost_forward_runs": estimators.cost("exact", 1, args.mode, directions=len(design.keys)),
               "warnings": estimators.horizon_warnings(cfg, "exact"), **meta, "status": r.status, "message": r.message}
    for w in out.get("warnings") or []:
        print(f"mpsjax: warning: {w}", file=sys.stderr)
    if out["status"] != "ok":
        print(f"mpsjax: {out['status']}: {out['message']}", file=sys.stderr)
    if args.fd is not None:
        fd, prob = gradients.finite_difference(prob, design.keys[0], obj, args.fd)
        out["fd"], out["fd_h"] = fd["fd"], args.fd
    out["wall_s"] = time.perf_counter() - t0
    print(json.dumps(out))
    return 0 if out["status"] == "ok" else 3


def main_exit() -> None:
    """Console-script entry point: exit with main()'s code."""
    sys.exit(main())


if __name__ == "__main__":
    main_exit()
