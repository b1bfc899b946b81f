#!/usr/bin/env bash
# Ship a trained model: compact snapshot, ONNX export, evaluation of the exported ONNX (what the
# browser runs), the metrics and what selected the step written into its metadata, README picture.
# Usage: [EXPORT_ARGS="--smooth-root auto"] [EVAL_ARGS="--repeats 10"] [SELECTION="why this step"] \
#        scripts/ship-model.sh ID CONFIG TITLE RECOGNIZER [TRANSFER_DATASET]
#   e.g. scripts/ship-model.sh bandai-1p bandai_1p "Bandai-Namco: 16 actions" recognizers/bandai-1p.pt
set -euo pipefail
cd "$(dirname "$0")/.."
id=$1 config=$2 title=$3 recognizer=$4 transfer=${5:-}
py=.venv/bin/python
run=${ACTFORMER_RUNS:-$HOME/.cache/actformer/runs}/$id
data=datasets/$id.npz
mkdir -p checkpoints docs/images docs/results
ckpt=$run/last.pt
[ -f "$ckpt" ] || ckpt=checkpoints/$id.pt
$py -m actformer.snapshot "$ckpt" --out checkpoints/$id.pt
$py -m actformer.export --checkpoint "$ckpt" --out public/models/$id --title "$title" ${EXPORT_ARGS:-}
extra=()
[ -n "$transfer" ] && extra=(--transfer "$transfer")
$py -m actformer.evaluate --model public/models/$id.onnx --data "$data" --recognizer "$recognizer" "${extra[@]}" \
  --out docs/results/$id.json --plot docs/images/$id-metrics.png ${EVAL_ARGS:-}
# A post-filter in the graph (EXPORT_ARGS="--smooth-root auto|SIGMA"): also measure the same weights
# without it, same protocol, so the README can show what the filter does.
if [[ "${EXPORT_ARGS:-}" == *--smooth-root* ]]; then
  $py -m actformer.evaluate --model "$ckpt" --data "$data" --recognizer "$recognizer" "${extra[@]}" \
    --out docs/results/$id-unfiltered.json ${EVAL_ARGS:-}
else
  rm -f docs/results/$id-unfiltered.json
fi
$py -m actformer.export --update-metadata public/models/$id.json --evaluation docs/results/$id.json \
  --selection "${SELECTION:-the last step of the run when it was shipped (no selection among steps)}"
$py -m actformer.report --model public/models/$id.onnx --out docs/images/$id.png --gif docs/images/$id.gif
cp "$run/loss.png" docs/images/$id-loss.png 2>/dev/null || true
cp "$run/log.csv" docs/results/$id-train-log.csv 2>/dev/null || true
