#!/bin/sh
# The live pipeline's latency and drops: vtest.avi sent by `ffmpeg -re` as
# MPEG-TS over UDP on loopback, at its own 10 fps or sped up to 30 fps, read
# live by `vitped predict` with the shipped pixel model and pose on the CPU.
#
#   tools/live_bench.sh RATE [PREDICT FLAGS...]     # RATE: 10 or 30
#   tools/live_bench.sh 10 --pose-every 2
#
# Needs target/release/vitped (cargo build --release) and vtest.avi
# (Debian: apt-get install opencv-doc). Prints vitped's last line and
# OUT/run.json's counts and latency (docs/PERFORMANCE.md, "Live").
set -eu
rate=${1:?usage: tools/live_bench.sh 10|30 [predict flags]}
shift
video=${VTEST:-/usr/share/doc/opencv-doc/examples/data/vtest.avi}
port=${PORT:-23600}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# The camera's stream, encoded ahead so that encoding does not share the
# two cores with the run: vtest's 795 frames at 10 fps, or the same frames
# 1/30 s apart.
case $rate in
10) scale=1 ;;
30) scale=0.333333333 ;;
*) echo "RATE is 10 or 30" >&2; exit 2 ;;
esac
ffmpeg -v error -itsscale "$scale" -i "$video" -r "$rate" -c:v mpeg2video -q:v 3 \
    -f mpegts "$work/camera.ts"
target/release/vitped predict --backend cpu --weights weights/pixel-jaad_beh.safetensors \
    --pose --no-overlay --stall-timeout 3 --video "udp://127.0.0.1:$port" \
    --out "$work/out" "$@" >"$work/stdout" 2>"$work/stderr" &
run=$!
# vitped's ffmpeg listens before the camera starts.
sleep 4
ffmpeg -v error -re -i "$work/camera.ts" -c copy -f mpegts "udp://127.0.0.1:$port?pkt_size=1316"
wait $run
head -1 "$work/stdout"
python3 - "$work/out/run.json" <<'EOF'
import json, sys
j = json.load(open(sys.argv[1]))
l = j["latency_ms"]
print(f'read {j["frames_read"]}, processed {j["frames_processed"]}, dropped {j["frames_dropped"]} '
      f'({100 * j["frames_dropped"] / j["frames_read"]:.1f} %); latency p50 {l["p50"]:.1f} ms, '
      f'p95 {l["p95"]:.1f}, p99 {l["p99"]:.1f}, max {l["max"]:.1f}')
EOF
