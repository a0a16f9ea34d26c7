#!/usr/bin/env bash
# The detector benchmark, one run: NanoDet-g frames per second on vitped's
# CPU backend and GPU adapter (benches/detector.rs) and on TF.js's pure-JS
# CPU backend on node (tools/tfjs/nanodet_reference.mjs --bench), over the
# same 40 vtest frames (the excerpt's JPEGs, decoded once by ffmpeg into
# PNG so both sides read the same pixels). Decoding is not timed on either
# side. Needs tools/fetch_assets.sh's model cache and node_modules.
#   tools/bench_detector.sh [SECONDS_PER_ROW]
set -euo pipefail
cd "$(dirname "$0")/.."
secs="${1:-10}"
frames=tools/.cache/bench-frames
models=tools/.cache/npm/package/models
[ -f "$models/nanodet.json" ] || { echo "run tools/fetch_assets.sh first (no $models)" >&2; exit 1; }
mkdir -p "$frames"
for f in tests/fixtures/vtest-excerpt/img1/*.jpg; do
    out="$frames/$(basename "${f%.jpg}").png"
    [ -f "$out" ] || ffmpeg -v error -y -i "$f" "$out"
done
cargo build --release --bench detector >/dev/null 2>&1 || cargo build --release --benches
echo "== TF.js (tfjs-backend-cpu, node), ${secs} s"
tfjs=$(node tools/tfjs/nanodet_reference.mjs --model "$models" --bench "$secs" "$frames"/*.png 2>/dev/null | tail -1)
echo "$tfjs"
echo "== vitped (benches/detector.rs), ${secs} s per row"
vit=$(cargo bench --bench detector -- "$frames" "$secs" 2>&1 | tee /dev/stderr | grep '^{')
python3 - "$tfjs" "$vit" <<'PY'
import json, sys
t = json.loads(sys.argv[1])
print(f"\n| runtime | batch | frames/s | × TF.js |\n| --- | --- | --- | --- |")
print(f"| TF.js {t['runtime']} (node {t['node']}) | 1 | {t['frames_per_second']:.2f} | 1.00 |")
for line in sys.argv[2].splitlines():
    r = json.loads(line)
    print(f"| vitped {r['backend']} | {r['batch']} | {r['frames_per_second']:.2f} | {r['frames_per_second'] / t['frames_per_second']:.2f} |")
PY
