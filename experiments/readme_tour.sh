#!/bin/bash
# The README tour, one command at a time (warm persistent cache of this checkout; run it alone):
#   bash experiments/readme_tour.sh          # writes experiments/results/readme_tour/times.txt and each log
#   bash experiments/readme_tour.sh sweep    # the sweep row alone, float32 (as shipped) and float64: sweep_times.txt, sweep_peaks.csv
cd "$(dirname "$0")/.." && . .venv/bin/activate
OUT=${OUT:-experiments/results/readme_tour}; mkdir -p "$OUT"
t() { local name=$1; shift; local t0=$(date +%s.%N); "$@" > $OUT/$name.log 2>&1; local rc=$?; local t1=$(date +%s.%N); echo "$name rc=$rc $(echo "$t1 - $t0" | bc) s" >> $OUT/times.txt; }
if [ "$1" = "sweep" ]; then  # the sweep row alone, as study_case2 ships (float32) and in float64, each cold then warm
  S="mpsjax sweep configs/study_case2.toml --param baffles.0.height --values 0.08:0.23:4 --set l0=0.02 --set run.end_time=1"
  F64="--set solver.precision=float64 --set solver.cg_tol=1e-8"
  rm -f $OUT/sweep_times.txt
  for v in f32_cold f32_warm f64_cold f64_warm; do
    rm -rf runs/tour_sweep_$v; case $v in f64*) X=$F64;; *) X=;; esac
    [ "${v#*_}" = cold ] && C=$(mktemp -d)  # a fresh persistent cache: cold, then the warm run reuses it
    t0=$(date +%s.%N); MPSJAX_CACHE=$C $S $X --out runs/tour_sweep_$v > $OUT/sweep_$v.log 2>&1; rc=$?; t1=$(date +%s.%N)
    echo "sweep_$v rc=$rc $(echo "$t1 - $t0" | bc) s" >> $OUT/sweep_times.txt
  done
  paste -d, <(cut -d, -f1,3,4 runs/tour_sweep_f32_warm/sweep.csv) <(cut -d, -f3,4 runs/tour_sweep_f64_warm/sweep.csv) \
    | sed '1s/.*/height,peak_P1_f32,peak_P2_f32,peak_P1_f64,peak_P2_f64/' > $OUT/sweep_peaks.csv
  exit 0
fi
rm -f $OUT/times.txt; rm -rf runs/tour_*
t run mpsjax run configs/hydrostatic.toml --out runs/tour_hydrostatic
t plot mpsjax plot runs/tour_hydrostatic
t sweep mpsjax sweep configs/study_case2.toml --param baffles.0.height --values 0.08:0.23:4 --set l0=0.02 --set run.end_time=1 --out runs/tour_sweep
t grad mpsjax grad design_demo --param baffles.0.height --objective peak:P1 --fd 1e-7
t optimize mpsjax optimize design_demo --param baffles.0.height --objective peak:P1 --bounds 0.05,0.28 --starts 3 --iters 8 --out runs/tour_opt
cat > $OUT/snippet.py <<'PY'
import jax
jax.config.update("jax_enable_x64", True)
import mpsjax
cfg = mpsjax.load("study_case2", {"l0": 0.02, "run.end_time": 0.2, "run.settle_time": 0.05})
res = mpsjax.run(cfg, "runs/tour_case2_py")
sw = mpsjax.run_sweep(cfg, "baffles.0.height", [0.1, 0.15, 0.2])
problem = mpsjax.build(cfg)
def objective(h):
    r = mpsjax.rollout(problem, mpsjax.with_param(problem.params, "baffles.0.height", h))
    return r.probes[:, 0].mean()
print(jax.value_and_grad(objective)(0.15))
PY
rm -rf runs/tour_case2_py
t python python $OUT/snippet.py
# what the commands answered, beside their times: the gradient and its difference, the optimiser's best
grep -o '"grad": [^,]*, "stderr"\|"fd": [^,]*, "fd_h": [^,}]*' $OUT/grad.log > $OUT/results.txt
grep -o '"best": {[^}]*}' $OUT/optimize.log | tail -1 >> $OUT/results.txt
tail -1 $OUT/python.log >> $OUT/results.txt
echo done >> $OUT/times.txt
