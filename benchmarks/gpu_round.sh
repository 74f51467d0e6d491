#!/usr/bin/env bash
# One GPU lease's figures for issue 10, most needed first, each step time-boxed so that a
# 10-minute call returns what finished (every script writes its file as it goes).
#   OUT=out bash benchmarks/gpu_round.sh [agree|pipeline|profile|throughput ...]
# (default: agree pipeline; also quality, ablation, repeat, detcost: see their comments). mujoco,
# mujoco-mjx, trimesh, clarabel, coacd, libigl, websockets must be importable (on a bare GPU machine: pip install --target from carried wheels, then
# PYTHONPATH). Learned on one H200 (2026-12-21): the optimiser compiles in ~25-30 s a batch
# size; the first object of a sweep or agreement run pays ~130-160 s (both stages, evaluation);
# MJX with every hand-hand pair did not finish one sphere (12 grasps, quick protocol) in 250 s,
# hence --self-margin off first (no hand-hand pair: ~10x fewer contact slots).
# The agreement's halves can run apart: SIMS=mujoco on a CPU writes GRASPS_FILE (grasps per
# (object, size)); SIMS=mjx GRASPS_FILE=that on the GPU; SIZES keeps the (object, size) pairs.
# The MuJoCo C half of 10 objects x 104 grasps is done (benchmarks/results/agree29_*; 2-core
# CPU, 545 of 1040 held); its MJX half for sphere, box, cylinder, capsule, cone, bottle, banana (H100,
# benchmarks/results/mjx_agreement_h100.md: ~120-220 s an object of 104 grasps since the block
# Hessian, compilation ~94 s of it; bottle 252 s, banana 426 s in session 33); the other three,
# one object a call; session 34: torus (11 pieces) and mug (24) did not finish 104 grasps in
# 540 s on an H100: split them, GRASPS=52 GRASP_OFFSET=0, then GRASP_OFFSET=52 (each writes
# agreement_from<offset>.json; --merge adds the halves up); the bowl's pairs are at
# SIZES=0.12 (T_AGREE=570):
#   OBJ=torus SIZES=0.16 GRASPS=104 SIMS=mjx \
#   GRASPS_FILE=$PWD/benchmarks/results/agree29_grasps.npz bash benchmarks/gpu_round.sh agree
# then: python benchmarks/mjx_agreement.py --merge benchmarks/results/agree29_mujoco_cpu.json \
#   benchmarks/results/agree30_mjx_h100_cylinder.json benchmarks/results/agree31_mjx_h100_*.json \
#   benchmarks/results/agree32_mjx_h100_*.json $OUT/agreement.json --out merged.json
set -u
OUT=${OUT:-bench_out}; mkdir -p "$OUT"
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
RES=${RES:-/tmp/gpu_round_res}
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-/tmp/jax_cache}
OBJ=${OBJ:-sphere,box,cylinder,capsule,cone,pyramid,wedge,torus,banana,bottle,plate,bowl,mug}
log() { grep -v "Failed to import" | tee "$OUT/$1"; }
# quality.py's rows kept in $RES across the calls of one warm machine, for the quality and
# ablation steps: seed_rows NAME SEED copies a carried rows file into an empty $RES (a fresh
# machine); quality_resumed NAME LOG SECONDS ARGS... runs quality.py --resume --overlap into
# $RES/NAME.jsonl, NAME_grasps.jsonl and NAME.log; return_rows NAME copies them to $OUT.
seed_rows() { mkdir -p "$RES"; [ -s "$RES/$1.jsonl" ] || [ -z "$2" ] || cp "$2" "$RES/$1.jsonl"; }
quality_resumed() {
  local name=$1 logname=$2 secs=$3; shift 3
  timeout "$secs" python3 benchmarks/quality.py --candidates 4 "$@" \
    --jsonl "$RES/$name.jsonl" --grasps-jsonl "$RES/${name}_grasps.jsonl" \
    --resume --overlap ${QARGS:-} 2>&1 | tee -a "$RES/$name.log" | log "$logname"
}
return_rows() {
  cp "$RES/$1.jsonl" "$RES/$1.log" "$OUT/"
  gzip -c "$RES/$1_grasps.jsonl" > "$OUT/$1_grasps.jsonl.gz"
}
python3 -c "import jax, mujoco; print('jax', jax.__version__, 'mujoco', mujoco.__version__, jax.devices())" | log env.txt
for step in ${@:-agree pipeline}; do
  case $step in
    agree)  # MJX against MuJoCo C, the same grasps; each object one size in turn
      (cd benchmarks && timeout "${T_AGREE:-420}" python3 mjx_agreement.py --objects "$OBJ" \
        --sizes "${SIZES:-0.12,0.16,0.2,0.24}" --size-cycle --grasps "${GRASPS:-80}" \
        --steps 400 --self-margin "${SELF_MARGIN:-off}" --simulators "${SIMS:-mujoco,mjx}" \
        ${WARM:+--warm} ${GRASP_OFFSET:+--grasp-offset "$GRASP_OFFSET"} \
        --grasps-file "${GRASPS_FILE:-$OUT/grasps.npz}" \
        --out "$OUT/agreement${GRASP_OFFSET:+_from$GRASP_OFFSET}.json") 2>&1 \
        | log "agreement${GRASP_OFFSET:+_from$GRASP_OFFSET}.log" ;;
    pipeline)  # PIPE_ARGS: more pipeline.py flags (e.g. --collision-every 4 --no-deterministic)
      timeout "${T_PIPE:-300}" python3 benchmarks/pipeline.py --objects 13 --grasps 64 \
        --candidates 1 --steps 400 --mjx "${MJX:-0}" ${PIPE_ARGS:-} \
        --json "$OUT/pipeline.json" 2>&1 \
        | log pipeline.log ;;
    profile)
      timeout "${T_PROF:-300}" python3 benchmarks/step_profile.py --batch 4096 \
        --json "$OUT/step_profile.json" 2>&1 | log step_profile.log ;;
    throughput)  # THR_CE: collision_every settings K or K_F (main stage K, final stage F,
      # default 1), one process each (default "1"); THR_BATCHES; THR_ARGS: more
      # throughput.py flags (e.g. --final-stage)
      for ce in ${THR_CE:-1}; do
        k=${ce%%_*}; f=${ce#*_}; [ "$f" != "$ce" ] || f=1
        timeout "${T_THR:-200}" python3 benchmarks/throughput.py \
          --batches ${THR_BATCHES:-1024 4096 8192} --steps 400 --chunk 20 --quality-n 0 \
          --set "{\"optim\": {\"collision_every\": $k}, \"final\": {\"collision_every\": $f}}" \
          ${THR_ARGS:-} --json "$OUT/throughput_ce$ce.json" 2>&1 | log "throughput_ce$ce.log"
      done ;;
    quality)  # issue 8's table: the bundled objects x SIZES x 64 grasps, 4 candidates, 800 steps.
      # Rows and grasps gather in $RES, kept across calls on a warm machine: --resume goes on
      # where the last call stopped; --overlap evaluates a pair while the next is optimised.
      # QOBJ: a subset of the objects (default all); each call returns the whole table so far.
      # QARGS: more quality.py flags, e.g. --no-deterministic (XLA's defaults: ~7x faster
      # optimiser on an H200, not reproducible; quality43.md).
      # QSEED: a quality_gpu.jsonl of an earlier call (carried in the tree), copied into an
      # empty $RES so that --resume goes on from it on a fresh machine too. QGRASPS, QSTEPS:
      # grasps a pair and steps (default 64 and 800).
      seed_rows quality_gpu "${QSEED:-}"
      quality_resumed quality_gpu "quality_${TAG:-a}.log" "${T_QUAL:-560}" --objects "${QOBJ:-}" \
        --sizes "${SIZES:-0.12,0.16,0.2,0.24}" --grasps "${QGRASPS:-64}" --steps "${QSTEPS:-800}"
      return_rows quality_gpu ;;
    ablation)  # issue 8's ablations: each change switched off alone, one process each (each
      # compiles its own steps), on QOBJ x SIZES (default all 13 at 24 cm) x QGRASPS (32).
      # Rows gather in $RES/ablation_gpu.jsonl (--resume goes on where the last call stopped;
      # ASEED seeds it on a fresh machine); the call stops starting ablations at T_ABL s.
      seed_rows ablation_gpu "${ASEED:-}"
      end=$(( $(date +%s) + ${T_ABL:-540} ))
      for ab in ${ABL:-none score_screen mirror_squeeze no_final mesh_sdf no_pregrasp no_fingertips}; do
        left=$(( end - $(date +%s) )); [ "$left" -gt 30 ] || break
        quality_resumed ablation_gpu "ablation_${TAG:-a}_$ab.log" "$left" --objects "${QOBJ:-}" \
          --sizes "${SIZES:-0.24}" --grasps "${QGRASPS:-32}" --steps "${QSTEPS:-800}" \
          --ablations "$ab"
      done
      return_rows ablation_gpu ;;
    detcost)  # the deterministic flags' cost, flag by flag (each variant its own process)
      timeout "${T_DET:-400}" python3 benchmarks/determinism_cost.py --batch 256 --steps 400 \
        --timeout 95 --json "$OUT/determinism_cost.json" 2>&1 | log determinism_cost.log ;;
    repeat)  # same seed, new process: sphere 12 cm again, its grasps against the table's
      rm -f "$RES/repeat.jsonl" "$RES/repeat_grasps.jsonl"
      timeout "${T_REP:-200}" python3 benchmarks/quality.py --objects sphere --sizes 0.12 \
        --grasps 64 --candidates 4 --steps 800 --jsonl "$RES/repeat.jsonl" \
        --grasps-jsonl "$RES/repeat_grasps.jsonl" 2>&1 | log repeat.log
      python3 benchmarks/same_grasps.py "$RES/quality_gpu_grasps.jsonl" \
        "$RES/repeat_grasps.jsonl" --object sphere --size 0.12 2>&1 | log same_grasps.txt ;;
  esac
done
