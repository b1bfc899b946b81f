#!/usr/bin/env bash
# Train a committed snapshot on for a fixed wall-clock time wherever this runs (made for a short GPU
# lease: ten minutes there are worth more steps than a day of a 2-core CPU), and leave in OUT what
# the CPU continues from: the snapshot with Adam's moments (in parts of at most 15 MiB when it is
# larger, so that a lease's file limit lets it back), the loss log and plot, and burst.json (device,
# steps, seconds per step).
#
#   scripts/train-burst.sh checkpoints/ab13/cmu-2p.pt 7 "$OUT" [more train options]
#   cat OUT/cmu-2p.pt.part-* > checkpoints/ab13/cmu-2p.pt     # back here, when it came in parts
#   .venv/bin/python -m actformer.train --config cmu_2p --resume checkpoints/ab13/cmu-2p.pt --steps N
#
# The data is the dataset file the snapshot's config names (datasets/, committed). Python: .venv's where there is
# one, else python3 with torch installed (the GPU machines have it).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -lt 3 ]; then
  echo "usage: scripts/train-burst.sh SNAPSHOT MINUTES OUT [train options]" >&2
  exit 2
fi
snap=$1 minutes=$2 out=$3
shift 3
[ -f "$snap" ] || { echo "train-burst: no snapshot $snap" >&2; exit 2; }
py=python3
[ -x .venv/bin/python ] && py=.venv/bin/python
export PYTHONPATH="$PWD/export${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1
name=$(basename "$snap" .pt)
run=$(mktemp -d "${TMPDIR:-/tmp}/train-burst.XXXXXX")
mkdir -p "$out"
# the config comes from the snapshot, the dataset from its config (datasets/ here); --steps is only
# an upper bound
$py -m actformer.train --resume "$snap" --steps 100000000 --minutes "$minutes" \
  --checkpoint-every 100000000 --out "$run" --no-progress "$@" 2>&1 | tee "$out/train.txt"
$py -m actformer.snapshot "$run/last.pt" --out "$out/$name.pt" --with-moments
cp "$run/log.csv" "$run/loss.png" "$out/"
$py - "$snap" "$out/$name.pt" "$out/burst.json" <<'PY'
import json, sys, torch
from actformer.checkpoint import load_checkpoint
a, b = (load_checkpoint(p) for p in sys.argv[1:3])
steps = b["step"] - a["step"]
secs = b["wall_time"] - a["wall_time"]
dev = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "cpu"
json.dump({"snapshot": sys.argv[1], "device": dev, "from_step": a["step"], "to_step": b["step"],
           "seconds": round(secs, 1), "seconds_per_step": round(secs / max(steps, 1), 4)}, open(sys.argv[3], "w"), indent=1)
print(f"[train-burst] {dev}: steps {a['step']} -> {b['step']} in {secs:.0f} s ({secs / max(steps, 1):.3f} s/step)")
PY
part=$(( ${BURST_PART_KB:-15360} * 1024 ))   # 15 MiB: a lease brings back files of at most 16 MiB
if [ "$(stat -c %s "$out/$name.pt")" -gt "$part" ]; then
  split -b "$part" -d "$out/$name.pt" "$out/$name.pt.part-"
  rm "$out/$name.pt"
fi
rm -rf "$run"
ls -l "$out"
