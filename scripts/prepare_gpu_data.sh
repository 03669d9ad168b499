#!/usr/bin/env bash
# Run HERE (where rasterio is) before scripts/train_gpu.sh: writes the training maps and the held-out map as
# small .npz ground rasters into $DATA (ignored, travels as the run tool's carry) and checks that the working tree
# plus $DATA fits the 64 MiB that travels to the GPU machine. Overrides: M_PER_PX, JPEG_QUALITY, MAX_MB, DATA.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
MAPS=${MAPS:-../shared/data/orthophotos}
DATA=${DATA:-build/gpu_data}
M_PER_PX=${M_PER_PX:-0.5}        # the network sees 0.47-1.2 m/px (satellite) and 0.6-1.5 m/px (UAV)
JPEG_QUALITY=${JPEG_QUALITY:-85}
MAX_MB=${MAX_MB:-40}             # 64 MiB minus the working tree (~21 MB) and a margin

"$PY" -m model.data.npz_maps "$MAPS/train" --val "$MAPS/val/swiss_susch.tif" --out "$DATA" \
  --m-per-px "$M_PER_PX" --jpeg-quality "$JPEG_QUALITY" --max-mb "$MAX_MB"

data_b=$(du -sb "$DATA" | cut -f1)
tree_b=$(git ls-files -z --cached --others --exclude-standard | xargs -0 stat -c %s 2>/dev/null | awk '{s += $1} END {print s + 0}')
total_b=$((data_b + tree_b))
limit_b=$((64 * 1024 * 1024))
awk -v t="$tree_b" -v d="$data_b" -v l="$limit_b" -v dir="$DATA" 'BEGIN {
  printf "travels: working tree %.1f MB + %s %.1f MB = %.1f MB (limit %.1f MB)\n", t / 1e6, dir, d / 1e6, (t + d) / 1e6, l / 1e6 }'
if [ "$total_b" -gt $((limit_b - 2 * 1024 * 1024)) ]; then
  echo "error: over the transfer limit (less than 2 MiB left): raise M_PER_PX or lower JPEG_QUALITY" >&2
  exit 1
fi
