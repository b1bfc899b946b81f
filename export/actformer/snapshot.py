"""Compact resumable snapshot of a live run, small enough to commit (replaces the previous one).

    python -m actformer.snapshot ~/.cache/actformer/runs/NAME/last.pt --out checkpoints/NAME.pt [--with-moments]

fp16 G, D and EMA weights + step, wall time, RNG state, dataset identity and the loss history;
`python -m actformer.train --config NAME --resume checkpoints/NAME.pt` continues from it. Without
--with-moments Adam restarts its running averages there (fresh second moments make the first
updates lr-sized for every weight); with it they are kept compactly (bf16 second moments, ~2x the
snapshot), so the run continues the same optimisation."""
import argparse
import sys
from pathlib import Path

from .checkpoint import atomic_save, load_checkpoint, snapshot


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint")
    ap.add_argument("--out", required=True)
    ap.add_argument("--with-moments", action="store_true", help="keep Adam's running averages (bf16; about 2x larger)")
    args = ap.parse_args(argv)
    try:
        ckpt = load_checkpoint(args.checkpoint)
    except (FileNotFoundError, ValueError) as e:
        print(f"[snapshot] error: {e}", file=sys.stderr)
        return 2
    atomic_save(snapshot(ckpt, args.with_moments), Path(args.out))
    size = Path(args.out).stat().st_size / 1e6
    print(f"[snapshot] step {ckpt['step']} -> {args.out} ({size:.1f} MB)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
