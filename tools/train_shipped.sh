#!/usr/bin/env bash
# Trains the shipped models (weights/*.safetensors) from their configs
# (weights/*.json and weights/tuning/configs/, chosen on JAAD's val split by
# tools/sweep.py: weights/tuning/), writes the Keras-predictions fixtures that
# tests/shipped.rs checks, and evaluates each shipped file on the test split
# with the engine. Ensemble members that are not shipped on their own go to
# tools/.cache/shipped/. Usage: [ONLY=REGEX] tools/train_shipped.sh [JAAD_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
JAAD="${1:-../shared/jaad}"
PY="${PYTHON:-tools/.venv/bin/python}"
MEMBERS=tools/.cache/shipped
export KERAS_BACKEND=jax
cargo build --release
mkdir -p tests/fixtures/keras_predictions "$MEMBERS"

# Evaluates a shipped file on the test split (the README's table).
evaluate() {
  local name=$1 subset=$2
  target/release/vitped eval --jaad "$JAAD" --subset "$subset" --split test \
    --weights "weights/$name.safetensors" --backend cpu --json > "weights/$name.test.json"
  cat "weights/$name.test.json"
}

# out  config  subset  lr  init (- for none)  class weights  fixture (yes/no)
# Rows run in order: an init must be made by an earlier row. `weights/X` rows
# are shipped; the jaad_beh models start from jaad_all ones.
while read -r out config subset lr init weights fixture; do
  [ -z "$out" ] && continue
  # ONLY=REGEX remakes just the rows whose output matches (the rest stay as they are).
  if [ -n "${ONLY:-}" ] && ! [[ "$out" =~ $ONLY ]]; then continue; fi
  extra=()
  [ "$init" != "-" ] && extra+=(--init "$init")
  [ "$fixture" = yes ] && extra+=(--fixture "tests/fixtures/keras_predictions/$(basename "$out")")
  "$PY" tools/train.py --config "$config" --jaad "$JAAD" --subset "$subset" \
    --out "$out" --seed 0 --lr "$lr" --class-weights "$weights" --verbose 0 "${extra[@]}"
  case "$out" in weights/*) evaluate "$(basename "$out" .safetensors)" "$subset" ;; esac
done <<TABLE
weights/bbox-only-jaad_all.safetensors  weights/bbox-only-jaad_all.json  all  3e-4  -  balanced  yes
weights/nonvisual-jaad_all.safetensors  weights/nonvisual-jaad_all.json  all  3e-4  -  balanced  yes
weights/bbox-only-jaad_beh.safetensors  weights/bbox-only-jaad_beh.json  beh  3e-5  weights/bbox-only-jaad_all.safetensors  balanced  yes
weights/nonvisual-jaad_beh.safetensors  weights/nonvisual-jaad_beh.json  beh  3e-5  weights/nonvisual-jaad_all.safetensors  balanced  yes
weights/scene-jaad_all.safetensors  weights/scene-jaad_all.json  all  3e-4  -  balanced  yes
$MEMBERS/scene-causal-jaad_all.safetensors  weights/tuning/configs/scene-causal.json  all  3e-4  -  balanced  no
$MEMBERS/scene-noweights-jaad_all.safetensors  weights/tuning/configs/scene.json  all  3e-4  -  none  no
$MEMBERS/context-jaad_all.safetensors  weights/tuning/configs/context.json  all  3e-4  -  balanced  no
$MEMBERS/context-speedcode-jaad_all.safetensors  weights/tuning/configs/context-speedcode.json  all  3e-4  -  balanced  no
weights/context-jaad_beh.safetensors  weights/context-jaad_beh.json  beh  3e-4  $MEMBERS/context-jaad_all.safetensors  balanced  yes
$MEMBERS/context-jaad_beh-lr3e-5.safetensors  weights/tuning/configs/context.json  beh  3e-5  $MEMBERS/context-jaad_all.safetensors  balanced  no
$MEMBERS/context-speedcode-jaad_beh-lr3e-5.safetensors  weights/tuning/configs/context-speedcode.json  beh  3e-5  $MEMBERS/context-speedcode-jaad_all.safetensors  balanced  no
$MEMBERS/context-speedcode-jaad_beh.safetensors  weights/tuning/configs/context-speedcode.json  beh  3e-4  $MEMBERS/context-speedcode-jaad_all.safetensors  balanced  no
$MEMBERS/pixel-scene-jaad_all.safetensors  weights/tuning/configs/pixel-scene.json  all  3e-4  -  balanced  no
weights/pixel-jaad_beh.safetensors  weights/pixel-jaad_beh.json  beh  3e-4  $MEMBERS/pixel-scene-jaad_all.safetensors  balanced  yes
TABLE

# The paper's Ours 7: frozen members, the combine sigmoid fitted on train.
if [ -n "${ONLY:-}" ] && ! [[ ours7 =~ $ONLY ]]; then exit 0; fi
"$PY" tools/train_ensemble.py --jaad "$JAAD" --subset all --name "ours-7 (scene models), jaad_all" \
  --members weights/scene-jaad_all.safetensors "$MEMBERS/scene-causal-jaad_all.safetensors" \
  "$MEMBERS/scene-noweights-jaad_all.safetensors" \
  --out weights/ours7-jaad_all.safetensors --fixture tests/fixtures/keras_predictions/ours7-jaad_all.safetensors
evaluate ours7-jaad_all all
"$PY" tools/train_ensemble.py --jaad "$JAAD" --subset beh --name "ours-7 (context models), jaad_beh" \
  --members "$MEMBERS/context-jaad_beh-lr3e-5.safetensors" "$MEMBERS/context-speedcode-jaad_beh-lr3e-5.safetensors" \
  "$MEMBERS/context-speedcode-jaad_beh.safetensors" weights/context-jaad_beh.safetensors \
  --out weights/ours7-jaad_beh.safetensors --fixture tests/fixtures/keras_predictions/ours7-jaad_beh.safetensors
evaluate ours7-jaad_beh beh
