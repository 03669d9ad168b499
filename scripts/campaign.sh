#!/usr/bin/env bash
# The training campaign's stretch routine (see docs/training-campaign.md).
#   scripts/campaign.sh start [CONFIG]   train in the background (nice), resuming from the newest checkpoint
#   scripts/campaign.sh status [CONFIG]  the last metrics and learning-curve rows
#   scripts/campaign.sh stop [CONFIG]    SIGTERM -> checkpoint + committed snapshot, then wait for the exit
set -euo pipefail
cd "$(dirname "$0")/.."
cmd=${1:-status}
config=${2:-model/configs/campaign_osfpi_s.json}
py=.venv/bin/python
[ -x "$py" ] || { echo "campaign: run 'make setup' first (no .venv)" >&2; exit 2; }
run_dir=$("$py" -c "import json,sys; from model.campaign import resolve_out_dir; print(resolve_out_dir(json.load(open(sys.argv[1]))['out_dir']))" "$config")
mkdir -p "$run_dir"
pidfile="$run_dir/train.pid"
running() { [ -f "$pidfile" ] && kill -0 "$(cat "$pidfile")" 2>/dev/null; }
case "$cmd" in
  start)
    if running; then echo "campaign: already running (pid $(cat "$pidfile"))"; exit 0; fi
    nohup nice -n "${NICE:-5}" .venv/bin/navsvc -v train --config "$config" --resume auto >>"$run_dir/train.log" 2>&1 &
    echo $! >"$pidfile"
    echo "campaign: started pid $! -> $run_dir (log: $run_dir/train.log)";;
  status)
    running && echo "campaign: running (pid $(cat "$pidfile"))" || echo "campaign: not running"
    tail -n 3 "$run_dir/metrics.csv" 2>/dev/null || true
    tail -n 3 "$run_dir/val.csv" 2>/dev/null || true;;
  stop)
    if ! running; then echo "campaign: not running"; exit 0; fi
    pid=$(cat "$pidfile"); kill -TERM "$pid"
    echo "campaign: SIGTERM sent to $pid; waiting for the checkpoint and snapshot"
    while kill -0 "$pid" 2>/dev/null; do sleep 2; done
    rm -f "$pidfile"; tail -n 2 "$run_dir/train.log";;
  *) echo "usage: scripts/campaign.sh start|status|stop [CONFIG]" >&2; exit 2;;
esac
