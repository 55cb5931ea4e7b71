#!/usr/bin/env bash
# Trains (continues) the cpu-profile MATR trunk on a machine with a GPU, in minutes rather than hours:
# the same `mincd-bench pretrain` as on a laptop, Lightning picks the GPU (accelerator auto).
#   [ROOMS=A-B] bash scripts/train_trunk.sh [STEPS] [HOURS]
# STEPS: total steps to reach over every session (default: the committed trunk's steps + 20000);
# HOURS: this call's budget (default 0.1). ROOMS: the block of pretraining rooms it trains on
# (`pretrain.rooms`, docs/trunk.md; default 75-89, the 150 rooms the set grew by last: ~6 min of render +
# prepare on 16 cores, estimated from the 2-core rates; the whole 900-room set would take ~31 min, more
# than a 15-minute lend); ROOMS=all: every room.
# It renders and prepares those rooms and the held-out ones first when they are not there (data/synthetic-pretrain*),
# continues from results/pretrain/cpu/last.ckpt or else from the committed results/trunk/matr-cpu.pt,
# and leaves the new trunk and its record in results/trunk/ (commit both).
set -euo pipefail
cd "$(dirname "$0")/.."
HOURS=${2:-0.1}
bash scripts/bootstrap.sh
STEPS=${1:-$(.venv/bin/python -c 'import json; print(json.load(open("results/trunk/matr-cpu.json"))["steps"] + 20000)')}
CLI=.venv/bin/mincd-bench
export WANDB_MODE=offline
nproc_=$(nproc)
echo "[train_trunk] $(date -u +%FT%TZ) $nproc_ cores; $(.venv/bin/python -c 'import torch; print(torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU: this will train on the CPU")')"
ROOMS=${ROOMS:-75-89}
rooms=()
if [ "$ROOMS" = all ]; then $CLI data default synthetic-pretrain --quiet; else rooms=(--set "pretrain.rooms=$ROOMS"); fi
# loader processes feed the GPU; the profile's cpu default (0) suits 2 cores only
workers=$(( nproc_ > 8 ? 6 : (nproc_ > 2 ? nproc_ - 2 : 0) ))
$CLI pretrain --steps "$STEPS" --hours "$HOURS" --quiet --set data.num_workers=$workers "${rooms[@]}"
ls -l results/trunk/
