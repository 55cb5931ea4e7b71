#!/usr/bin/env bash
# GPU check: on a machine with a CUDA GPU, installs what it needs (scripts/bootstrap.sh keeps pip's
# CUDA build of torch where nvidia-smi sees a GPU), renders and prepares a small synthetic dataset
# (one 7-Scenes-style room, 3 sequences of 50 frames), runs one smoke training on the GPU (with the
# TensorBoard logger), then the paper-profile training-step benchmark of the four methods on the GPU
# (benchmarks/gpu.py), and writes results/bench/gpu.{json,md}.
#
#   scripts/gpu_check.sh            # on the GPU machine
#   scripts/gpu_check.sh --dry-run  # print what it would run, run nothing (any machine)
#
# Environment: VENV (default .venv), GPU_CHECK_DIR (data and the smoke run; default data/gpu-check),
# GPU_CHECK_STEPS (timed steps per method, default 3), GPU_CHECK_WORKERS (render processes, default 8).
set -euo pipefail
cd "$(dirname "$0")/.."
dry=0
case "${1:-}" in
  --dry-run) dry=1 ;;
  "") ;;
  *) echo "error: $1: expected no argument or --dry-run" >&2; exit 2 ;;
esac
VENV=${VENV:-.venv}
WORK=${GPU_CHECK_DIR:-data/gpu-check}
STEPS=${GPU_CHECK_STEPS:-3}
WORKERS=${GPU_CHECK_WORKERS:-8}
CLI="$VENV/bin/mincd-bench"
PY="$VENV/bin/python"
run() {  # print, then run unless --dry-run
  echo "+ $*"
  if [[ $dry == 0 ]]; then "$@"; fi
}

if [[ $dry == 0 ]] && ! { command -v nvidia-smi >/dev/null && nvidia-smi -L >/dev/null 2>&1; }; then
  echo "gpu_check: no CUDA GPU on this machine (nvidia-smi -L failed); nothing measured" >&2
  exit 3
fi
run scripts/bootstrap.sh
run "$PY" -c "import torch; assert torch.cuda.is_available(), 'this torch build has no CUDA'; print(torch.cuda.get_device_name(0))"
run "$CLI" data synth --dataset 7scenes --scenes office --frames 150 --sequences 3 --workers "$WORKERS" \
  --out "$WORK/raw" --quiet
run "$CLI" data prepare "$WORK/raw" --out "$WORK/prepared" --fragment-stride 5 --voxel 0.02 --val-every 6
run env MINCD_RESULTS="$WORK/results" "$CLI" run --method matr --train office --test office \
  --data "$WORK/prepared" --profile smoke --accelerator gpu --devices 1 --logger tensorboard --force
record=$(ls "$WORK"/results/runs/*/record.json 2>/dev/null | head -n 1 || true)
if [[ $dry == 1 ]]; then record="$WORK/results/runs/<run-id>/record.json"; fi
run "$PY" benchmarks/gpu.py --data "$WORK/prepared" --device cuda --profile paper --steps "$STEPS" \
  --smoke-record "$record"
if [[ $dry == 1 ]]; then echo "gpu_check: dry run, nothing run"; else echo "gpu_check: wrote results/bench/gpu.json and gpu.md"; fi
