#!/usr/bin/env bash
# Mutation check of the evaluation protocol (issue 12): each mutation below builds a reference the
# wrong way in a copy of the package; tests/python/test_eval.py must fail for every one of them.
# Usage: scripts/check_eval_mutations.sh   (prints one line per mutation: "N failed" is the pass)
set -uo pipefail
tree=$(mktemp -d)
trap 'rm -rf "$tree"' EXIT
cd "$(dirname "$0")/.."
run() {
  name=$1; file=$2; old=$3; new=$4
  rm -rf "$tree"/export && cp -r export "$tree"/
  python3 - "$file" "$old" "$new" "$tree" <<'PY'
import sys
p=sys.argv[4]+'/export/actformer/'+sys.argv[1]; s=open(p).read()
assert sys.argv[2] in s, sys.argv[2]
open(p,'w').write(s.replace(sys.argv[2], sys.argv[3]))
PY
  r=$(PYTHONPATH="$tree"/export timeout 600 .venv/bin/python -m pytest tests/python/test_eval.py -q -p no:cacheprovider 2>&1 | tail -1)
  echo "$name: $r"
}
run train-split-floor evaluate.py 'held_y, _ = windows(feeders["test"], hy, S, rr)' 'held_y, _ = windows(feeders["train"], ty, S, rr)'
run train-split-real evaluate.py 'split = feeders["test"] if held_out else feeders["train"]' 'split = feeders["train"]'
run generated-set evaluate.py '("real", real, e_probe, probe_labels, probe)' '("real", real, e_gen, gen_labels, gen)'
run no-intersection evaluate.py 'for prefix, v in fids(e_gen, e_tx).items():' 'for prefix, v in fids(e_gen_all, e_tx).items():'
run recognizer-unseen evaluate.py '        check_recognizer_unseen(recognizer, dataset)
' ''
run biased-cov metrics.py 'np.cov(x, rowvar=False)' 'np.cov(x, rowvar=False, bias=True)'
