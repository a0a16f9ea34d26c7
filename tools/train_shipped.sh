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
# name  subset  dropout (training only)  lr  init (- for none): the choices made on val
# (weights/tuning/); the jaad_beh models start from the jaad_all ones, so the
# jaad_all lines must come first.
while read -r name subset dropout lr init; do
  [ -z "$name" ] && continue
  extra=()
  [ "$init" != "-" ] && extra=(--init "weights/$init.safetensors")
  "$PY" tools/train.py --config "weights/$name.json" --jaad "$JAAD" --subset "$subset" \
    --out "weights/$name.safetensors" --seed 0 --dropout "$dropout" --lr "$lr" --verbose 0 \
    --fixture "tests/fixtures/keras_predictions/$name.safetensors" "${extra[@]}"
  target/release/vitped eval --jaad "$JAAD" --subset "$subset" --split test \
    --weights "weights/$name.safetensors" --backend cpu --json > "weights/$name.test.json"
  cat "weights/$name.test.json"
done <<'TABLE'
bbox-only-jaad_all  all  0.0  3e-4  -
nonvisual-jaad_all  all  0.0  3e-4  -
bbox-only-jaad_beh  beh  0.0  3e-5  bbox-only-jaad_all
nonvisual-jaad_beh  beh  0.0  3e-5  nonvisual-jaad_all
TABLE
