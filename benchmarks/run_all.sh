#!/usr/bin/env bash
# The benchmark session we run on a GPU machine (also works on CPU): throughput table, then a
# sweep over the bundled objects plus N random ones with evaluation. Results go to $OUT (or ./bench_out).
set -u
OUT=${OUT:-bench_out}; mkdir -p "$OUT"
NRAND=${NRAND:-12}; GRASPS=${GRASPS:-64}; BATCHES=${BATCHES:-"64 256 1024 4096 8192"}
export PYTHONUNBUFFERED=1
python3 -c "import jax, mujoco; print('jax', jax.__version__, 'mujoco', mujoco.__version__, jax.devices())"
python3 benchmarks/throughput.py --batches $BATCHES --chunk 20 --quality-n 256 \
  --json "$OUT/throughput.json" 2>&1 | grep -v "Failed to import" | tee "$OUT/throughput.log"
python3 benchmarks/make_objects.py --out /tmp/random_objects --n "$NRAND"
SWEEP=/tmp/sweep_out
python3 -m graspd_jax.sweep --bundled /tmp/random_objects --out "$SWEEP" --grasps "$GRASPS" \
  2>&1 | grep -v "Failed to import" | tail -60 | tee "$OUT/sweep.log"
cp "$SWEEP/summary.csv" "$SWEEP/run.json" "$OUT/" 2>/dev/null
python3 - "$SWEEP" "$OUT" <<'PY'
import json, sys, csv, pathlib
rows = [json.loads(l) for l in open(pathlib.Path(sys.argv[1]) / "grasps.jsonl")]
keys = ["sim_success", "contact_area_cm2", "max_penetration_mm", "epsilon"]
agg = {k: sum(float(r[k]) for r in rows) / max(len(rows), 1) for k in keys}
agg["grasps"] = len(rows)
json.dump(agg, open(pathlib.Path(sys.argv[2]) / "sweep_means.json", "w"), indent=1)
print("per-grasp means:", agg)
PY
