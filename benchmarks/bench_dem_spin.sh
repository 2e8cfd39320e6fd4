#!/bin/bash
# 2-thread slab_silo phase B (N = 20 000) for several OpenMP barrier wait settings, quiet and
# beside one busy process; current figures in docs/validation.md (DEM speed).
cd "$(dirname "$0")/.."
P=benchmarks/_work/slab_silo_N20000_settled.h5
one() { # label env...
  local label=$1; shift
  env OPENBLAS_NUM_THREADS=1 "$@" .venv/bin/python benchmarks/bench_dem_slab_silo.py --worker $P 2 5000 | python3 -c "import json,sys; d=json.loads(sys.stdin.read().splitlines()[-1]); print('$label', round(d['particle_steps_per_s']/1e6,3))"
}
echo "# quiet"; for r in 1 2; do one passive; one spin1000 GOMP_SPINCOUNT=1000; one spin3000 GOMP_SPINCOUNT=3000; one spin10000 GOMP_SPINCOUNT=10000; one spin30000 GOMP_SPINCOUNT=30000; done
echo "# one competing busy process"; yes > /dev/null & Y=$!
for r in 1 2; do one passive; one spin3000 GOMP_SPINCOUNT=3000; one spin10000 GOMP_SPINCOUNT=10000; one spin30000 GOMP_SPINCOUNT=30000; done
kill $Y
