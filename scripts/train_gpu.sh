#!/usr/bin/env bash
# One time-boxed training run on a lent CUDA machine (see docs/gpu-training.md). Needs the .npz rasters of
# scripts/prepare_gpu_data.sh in $DATA (run tool: carry ["build/gpu_data"]); imports no rasterio/pyproj/pymavlink.
# Results go to $OUT: <arch>_gpu.pt (fp16 weights, split into .partN files over 15 MiB), val.csv, metrics.csv,
# config.json, stretches.csv, summary.json, train.log (at most 8 files, as the run tool returns).
# Overrides: DEVICE (cuda), ARCH (osfpi), BATCH (32), MINUTES (7), STEPS (instead of MINUTES), BUDGET_S (530:
# hard stop after start), WORKERS (cores - 2), LR, CONFIG_JSON (extra TrainConfig fields), MAX_FILE_MIB (15),
# DATA (build/gpu_data), RUN_DIR (build/gpu_run), OUT (build/gpu_out), PY (.venv/bin/python if there, else python3).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${PY:-}" ]; then
  if [ -x .venv/bin/python ]; then PY=.venv/bin/python; else PY=python3; fi
fi
OUT=${OUT:-build/gpu_out}
BUDGET_S=${BUDGET_S:-530}
mkdir -p "$OUT"
args=(--data "${DATA:-build/gpu_data}" --out "$OUT" --run-dir "${RUN_DIR:-build/gpu_run}" --device "${DEVICE:-cuda}"
      --arch "${ARCH:-osfpi}" --batch "${BATCH:-32}" --minutes "${MINUTES:-7}" --budget-s "$BUDGET_S"
      --max-file-mib "${MAX_FILE_MIB:-15}")
if [ -n "${STEPS:-}" ]; then args+=(--steps "$STEPS"); fi
if [ -n "${WORKERS:-}" ]; then args+=(--workers "$WORKERS"); fi
if [ -n "${LR:-}" ]; then args+=(--lr "$LR"); fi
if [ -n "${CONFIG_JSON:-}" ]; then args+=(--config-json "$CONFIG_JSON"); fi

{ command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
  echo "$(date -u +%FT%TZ) $PY -m model.gpu_train_cli ${args[*]}"; } 2>&1 | tee "$OUT/train.log"
# SIGTERM (--foreground: the trainer only, not its workers) makes the trainer validate, checkpoint and stop,
# should the in-process guard at BUDGET_S not have stopped it first.
PYTHONUNBUFFERED=1 timeout --foreground --signal=TERM --kill-after=20 $((BUDGET_S + 25)) \
  "$PY" -m model.gpu_train_cli "${args[@]}" 2>&1 | tee -a "$OUT/train.log"
