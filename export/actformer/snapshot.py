"""Compact resumable snapshot of a live run, small enough to commit (replaces the previous one).

    python -m actformer.snapshot ~/.cache/actformer/runs/NAME/last.pt --out checkpoints/NAME.pt [--with-moments]

fp16 G, D and EMA weights + step, wall time, RNG state, dataset identity and the loss history;
`python -m actformer.train --config NAME --resume checkpoints/NAME.pt` continues from it (Adam's
moments restart unless --with-moments was given)."""
import argparse
import sys
from pathlib import Path

from .checkpoint import atomic_save, load_checkpoint, snapshot


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint")
    ap.add_argument("--out", required=True)
    ap.add_argument("--with-moments", action="store_true", help="keep the optimiser state (about 2x larger)")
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
