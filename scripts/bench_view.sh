#!/usr/bin/env bash
# The live view's cost to the frame path: `rpf demo --no-video` N times without and N
# times with `rpf view` and a headless chromium showing the page, alternating; prints
# each run's main rate (target states per second), success and frames reid never answered.
#   scripts/bench_view.sh [N=3]
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
n=${1:-3}
out=$(mktemp -d)
trap 'pkill -f "rpf-bench-view-" 2>/dev/null || true; rm -rf "$out"' EXIT
for i in $(seq 1 "$n"); do
  for mode in without with; do
    port=$((7480 + i)); http=$((8480 + i)); robot=bv$i$mode
    if [ "$mode" = with ]; then
      ( while ! (echo > /dev/tcp/127.0.0.1/$port) 2>/dev/null; do sleep 0.2; done
        exec -a rpf-bench-view-$i ./target/release/rpf --log warn view --robot "$robot" --mode client \
            --connect tcp/127.0.0.1:$port --bind 127.0.0.1:$http --duration 60 2>/dev/null ) &
      ( sleep 2; timeout 55 chromium --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
            --disable-background-networking --disable-component-update --disable-sync \
            --user-data-dir="$out/chromium-$i" --remote-debugging-port=0 "http://127.0.0.1:$http/" >/dev/null 2>&1 || true ) &
    fi
    rate=$(./target/release/rpf --log warn demo --router tcp/127.0.0.1:$port --robot "$robot" --no-video \
        --interval 1000 --out "$out/$robot" 2>/dev/null | grep -o 'at [0-9.]* Hz' || true)
    pkill -f "rpf-bench-view-$i" 2>/dev/null || true
    pkill -f "$out/chromium-$i" 2>/dev/null || true
    wait 2>/dev/null || true
    printf '%s run %d: %s, success %s, no output %s frames\n' "$mode" "$i" "$rate" \
        "$(python3 -c 'import json,sys; print("%.3f" % json.load(open(sys.argv[1]))["metrics"]["success_rate"])' "$out/$robot/summary.json")" \
        "$(grep -c '"no-output"' "$out/$robot/frames.jsonl" || true)"
    sleep 2
  done
done
