#!/usr/bin/env bash
# Trains the four shipped models (weights/*.safetensors) from their configs
# (weights/*.json, chosen on JAAD's val split by tools/sweep.py), writes the
# Keras-predictions fixtures that tests/shipped.rs checks, and evaluates each
# on the test split with the engine. Usage: tools/train_shipped.sh [JAAD_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
JAAD="${1:-../shared/jaad}"
PY="${PYTHON:-tools/.venv/bin/python}"
export KERAS_BACKEND=jax
cargo build --release
mkdir -p tests/fixtures/keras_predictions
# name  subset  dropout (training only; the sweep's choice)
while read -r name subset dropout; do
  [ -z "$name" ] && continue
  "$PY" tools/train.py --config "weights/$name.json" --jaad "$JAAD" --subset "$subset" \
    --out "weights/$name.safetensors" --seed 0 --dropout "$dropout" --verbose 0 \
    --fixture "tests/fixtures/keras_predictions/$name.safetensors"
  target/release/vitped eval --jaad "$JAAD" --subset "$subset" --split test \
    --weights "weights/$name.safetensors" --backend cpu --json > "weights/$name.test.json"
  cat "weights/$name.test.json"
done <<'TABLE'
bbox-only-jaad_all  all  0.0
bbox-only-jaad_beh  beh  0.1
nonvisual-jaad_all  all  0.0
nonvisual-jaad_beh  beh  0.1
TABLE
