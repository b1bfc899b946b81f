"""Repair a trained generator's clip ends: the positional embeddings of its first and last frames.

    python -m actformer.repair CKPT --out OUT.pt [--method fit|copy] [--frames K] [--iters N]

Why: the generators first trained with this project's legacy discriminator (whose unpadded final
conv never judged a clip's last ~5 frames) learnt last-frame positional embeddings that step far
from their neighbours (bandai-1p: 0.93 between frames 57 and 58, against 0.2-0.4 for every other
pair), and that step is where most of their clip-end jumps come from. The faithful discriminator
corrects them only slowly: its signal at a clip's end is weak, and even with the clip reflected
in time (train --d-time-reflect) the share of jumping clips stayed at ~0.25 for 240 steps.

Two repairs, both touching only the positional embeddings of the end frames:
- `fit` (default): the embeddings of the first and last K = 3 frames are fitted, everything else
  frozen, so that the motion runs on through the ends: the loss is the joints' squared
  acceleration at the ends over the middle's, plus 10x the squared change of the other frames'
  output (they are to stay as they were). 300 Adam steps on 64 fresh latents each (seeded),
  ~2-3 min per generator on one core. bandai-1p: clips jumping at an end 25 % -> 5 %, worst end
  jump / middle p95 2.7 -> 1.5 (512 clips; docs/status.md, fourteenth session).
- `copy`: the last K = 2 frames take the embedding of the frame before them. Cheaper, but the
  figure stops for those frames (ends at 0.6-0.8x the middle's speed): bandai-1p 25 % -> 9 %.

Both repair G and its EMA, keep everything else (discriminator, Adam's moments, RNG state, history)
and record the repair in the lineage, so `train --resume OUT.pt` fine-tunes from it and the
export's metadata names it.
"""
import argparse
import copy
import sys
from pathlib import Path

import numpy as np
import torch

from .checkpoint import atomic_save, generator_from_checkpoint, lineage_entry, load_checkpoint
from .config import ConfigError, from_checkpoint_dict
from .sampling import JointsModel, meta_from_checkpoint


def position_steps(pos_embed):
    """[T+1, P, D] (class token first) -> [T-1]: the distance between neighbouring frames'
    embeddings, the largest over persons."""
    pe = pos_embed.detach().float()[1:]
    return (pe[1:] - pe[:-1]).norm(dim=-1).amax(dim=-1)


def _config_and_clip_length(ckpt, frames, source):
    """(Config, frames per clip) of `ckpt`, with the number of end frames to repair checked against it."""
    cfg = from_checkpoint_dict(ckpt["config"], where=f"{source}: config")
    total = cfg.model.frames
    if not 1 <= frames <= total // 4:
        raise ConfigError(f"--frames must be between 1 and {total // 4} for {total}-frame clips (got {frames})")
    return cfg, total


def repair_end_positions(ckpt, frames=2, source="checkpoint"):
    """A copy of `ckpt` whose generators (G and G_ema) give their last `frames` frames the
    positional embedding of the frame before them, with the repair added to the lineage."""
    cfg, total = _config_and_clip_length(ckpt, frames, source)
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


def fit_end_positions(ckpt, frames=3, iters=300, lr=6e-3, seed=0, batch=64, source="checkpoint", log=None):
    """A copy of `ckpt` whose generators (G and G_ema) have the positional embeddings of their
    first and last `frames` frames fitted so that the motion runs smoothly through the clip ends
    (see the module docstring), with the repair added to the lineage."""
    cfg, total = _config_and_clip_length(ckpt, frames, source)
    if iters < 1:
        raise ConfigError(f"--iters must be >= 1 (got {iters})")
    lengths = np.asarray(meta_from_checkpoint(ckpt, cfg)["limb_lengths"], np.float32)
    if not lengths.any():  # a checkpoint without its dataset's bone lengths: unit bones
        lengths = np.ones_like(lengths)
    rows = list(range(1, frames + 1)) + list(range(total + 1 - frames, total + 1))  # row = frame + 1
    out = copy.copy(ckpt)
    for key in ("G_ema", "G"):
        if ckpt.get(key) is None:
            continue
        gen, _ = generator_from_checkpoint(ckpt, use_ema=key == "G_ema", where=source)
        model = JointsModel(gen, lengths, ground=False).eval()  # the ground shift is constant in time
        reference = copy.deepcopy(model)
        for p in model.parameters():
            p.requires_grad_(False)
        pe = gen.pos_embed
        pe.requires_grad_(True)
        only_ends = torch.zeros(pe.shape[0], 1, 1)
        only_ends[rows] = 1.0
        opt = torch.optim.Adam([pe], lr=lr)
        rng = np.random.default_rng(seed)
        classes = torch.as_tensor(np.arange(batch) % cfg.model.num_classes)
        kept = slice(frames, total - frames)
        margin = 10 if total >= 30 else frames + 1  # the middle's acceleration: frames well clear of both ends
        for it in range(iters):
            noise = torch.as_tensor(rng.standard_normal((batch, cfg.model.latent_size, total)).astype(np.float32))
            with torch.no_grad():
                before = reference(classes, noise)
            joints = model(classes, noise)
            acc = (joints[:, :, 2:] - 2 * joints[:, :, 1:-1] + joints[:, :, :-2]).pow(2).sum(-1)  # centred at 1..T-2
            middle = acc[:, :, margin:-margin].mean().detach()
            ends = 0.5 * (acc[:, :, :frames + 1].mean() + acc[:, :, -(frames + 1):].mean())
            drift = (joints[:, :, kept] - before[:, :, kept]).pow(2).sum(-1).mean()
            loss = (ends + 10.0 * drift) / middle
            opt.zero_grad()
            loss.backward()
            pe.grad.mul_(only_ends)  # Adam moves nothing whose gradient stays zero
            opt.step()
            if log is not None and (it % 50 == 0 or it == iters - 1):
                log(f"[repair] {key} step {it}: end / middle acceleration {float(ends.detach() / middle):.2f}, "
                    f"other frames moved {float(drift.detach().sqrt()):.4f} m rms")
        state = dict(ckpt[key])
        fitted = state["pos_embed"].clone()
        fitted[rows] = pe.detach()[rows].to(fitted.dtype)
        state["pos_embed"] = fitted
        out[key] = state
    out["lineage"] = list(ckpt.get("lineage", [])) + [lineage_entry(
        ckpt, source, cfg.model,
        repair=f"positional embeddings of frames 0-{frames - 1} and {total - frames}-{total - 1} fitted "
               f"for smooth clip ends ({iters} steps, seed {seed})")]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint")
    ap.add_argument("--out", required=True, help="where the repaired checkpoint goes (never the input file)")
    ap.add_argument("--method", choices=("fit", "copy"), default="fit",
                    help="fit: fit the end frames' embeddings for smooth motion (default); copy: the last frames take the embedding before them")
    ap.add_argument("--frames", type=int, default=None, help="how many frames at each end to repair (fit: 3, copy: 2 last frames)")
    ap.add_argument("--iters", type=int, default=300, help="fit: Adam steps (default 300)")
    ap.add_argument("--seed", type=int, default=0, help="fit: seed of the latents it fits on (default 0)")
    ap.add_argument("--threads", type=int, default=0, help="fit: CPU threads (default: PyTorch's choice)")
    args = ap.parse_args(argv)
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    if Path(args.out).resolve() == Path(args.checkpoint).resolve():
        print("[repair] error: --out must differ from the checkpoint (it is kept as it is)", file=sys.stderr)
        return 2
    frames = args.frames if args.frames is not None else (3 if args.method == "fit" else 2)
    try:
        ckpt = load_checkpoint(args.checkpoint)
        if args.method == "fit":
            fixed = fit_end_positions(ckpt, frames, args.iters, seed=args.seed, source=args.checkpoint,
                                      log=lambda m: print(m, file=sys.stderr, flush=True))
        else:
            fixed = repair_end_positions(ckpt, frames, source=args.checkpoint)
    except (FileNotFoundError, ValueError, ConfigError) as e:
        print(f"[repair] error: {e}", file=sys.stderr)
        return 2
    key = "G_ema" if ckpt.get("G_ema") is not None else "G"
    before, after = position_steps(ckpt[key]["pos_embed"]), position_steps(fixed[key]["pos_embed"])
    median = float(before.median())
    n = len(before)
    print(f"[repair] {key} positional-embedding step between neighbouring frames (median {median:.2f}):", file=sys.stderr)
    # the steps the repair touched, and their neighbours: both ends for fit, the last end for copy
    shown = [*range(frames + 1), *range(n - frames - 1, n)] if args.method == "fit" else range(n - frames - 3, n)
    for i in shown:
        print(f"  frames {i}->{i + 1}: {float(before[i]):.2f} -> {float(after[i]):.2f}", file=sys.stderr)
    atomic_save(fixed, Path(args.out))
    print(f"[repair] step {ckpt['step']}: {fixed['lineage'][-1]['repair']} -> {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
