"""Repair a trained generator's clip ends: the positional embeddings of its last frames.

    python -m actformer.repair CKPT --out OUT.pt [--frames 2]

Why: the generators first trained with this project's legacy discriminator (whose unpadded final
conv never judged a clip's last ~5 frames) learnt last-frame positional embeddings that step far
from their neighbours (bandai-1p: 0.93 between frames 57 and 58, against 0.2-0.4 for every other
pair), and that step is where most of their clip-end jumps come from. The faithful discriminator
corrects them only slowly: its signal at a clip's end is weak, and even with the clip reflected
in time (train --d-time-reflect) the share of jumping clips stayed at ~0.25 for 240 steps. Setting
the last frames' embeddings to the frame before's: bandai-1p 25 % -> 9 % of clips jumping, cmu-2p
25 % -> 5 %, FID unchanged (docs/status.md, thirteenth session).

This sets the embedding of the last K frames to that of frame T-K-1, in G and in its EMA, keeps
everything else (discriminator, Adam's moments, RNG state, history) and records the repair in the
lineage, so `train --resume OUT.pt` fine-tunes from it and the export's metadata names it.
"""
import argparse
import copy
import sys
from pathlib import Path

from .checkpoint import atomic_save, lineage_entry, load_checkpoint
from .config import ConfigError, from_checkpoint_dict


def position_steps(pos_embed):
    """[T+1, P, D] (class token first) -> [T-1]: the distance between neighbouring frames'
    embeddings, the largest over persons."""
    pe = pos_embed.detach().float()[1:]
    return (pe[1:] - pe[:-1]).norm(dim=-1).amax(dim=-1)


def repair_end_positions(ckpt, frames=2, source="checkpoint"):
    """A copy of `ckpt` whose generators (G and G_ema) give their last `frames` frames the
    positional embedding of the frame before them, with the repair added to the lineage."""
    cfg = from_checkpoint_dict(ckpt["config"], where=f"{source}: config")
    total = cfg.model.frames
    if not 1 <= frames <= total // 4:
        raise ConfigError(f"--frames must be between 1 and {total // 4} for {total}-frame clips (got {frames})")
    out = copy.copy(ckpt)
    keep = total - frames - 1                                     # the frame whose embedding they take
    for key in ("G", "G_ema"):
        if out.get(key) is None:
            continue
        state = dict(out[key])
        pe = state["pos_embed"].clone()
        pe[keep + 2:] = pe[keep + 1]                              # row = frame + 1 (class token first)
        state["pos_embed"] = pe
        out[key] = state
    out["lineage"] = list(ckpt.get("lineage", [])) + [lineage_entry(
        ckpt, source, cfg.model, repair=f"positional embeddings of frames {keep + 1}-{total - 1} set to frame {keep}'s")]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint")
    ap.add_argument("--out", required=True, help="where the repaired checkpoint goes (never the input file)")
    ap.add_argument("--frames", type=int, default=2, help="how many of the last frames to repair (default 2)")
    args = ap.parse_args(argv)
    if Path(args.out).resolve() == Path(args.checkpoint).resolve():
        print("[repair] error: --out must differ from the checkpoint (it is kept as it is)", file=sys.stderr)
        return 2
    try:
        ckpt = load_checkpoint(args.checkpoint)
        fixed = repair_end_positions(ckpt, args.frames, source=args.checkpoint)
    except (FileNotFoundError, ValueError, ConfigError) as e:
        print(f"[repair] error: {e}", file=sys.stderr)
        return 2
    key = "G_ema" if ckpt.get("G_ema") is not None else "G"
    before, after = position_steps(ckpt[key]["pos_embed"]), position_steps(fixed[key]["pos_embed"])
    median = float(before.median())
    n = len(before)
    print(f"[repair] {key} positional-embedding step between neighbouring frames (median {median:.2f}):", file=sys.stderr)
    for i in range(n - args.frames - 3, n):
        print(f"  frames {i}->{i + 1}: {float(before[i]):.2f} -> {float(after[i]):.2f}", file=sys.stderr)
    atomic_save(fixed, Path(args.out))
    print(f"[repair] step {ckpt['step']}: {fixed['lineage'][-1]['repair']} -> {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
