"""What does a trained two-person discriminator look at? Mean D logit on real training windows as
they are, with the partners pushed apart or pulled together along their separation, frozen in their
first frame, and on generated windows. A diagnostic for docs/status.md, not a test.

    .venv/bin/python scripts/diagnostics/probe_discriminator.py checkpoints/cmu-2p.pt [--data datasets/cmu-2p.npz]
"""
import argparse

import numpy as np
import torch

from actformer.checkpoint import generator_from_checkpoint, load_checkpoint
from actformer.config import from_checkpoint_dict
from actformer.data.feeder import Feeder
from actformer.discriminator import Discriminator
from actformer.generator import motion_to_channels


def partner_offset(x):
    """Mean (x, z) offset of person 2's root from person 1's over the window: [B, 2]."""
    return x[:, [3, 5], 0, :].mean(-1) - x[:, [0, 2], 0, :].mean(-1)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint")
    ap.add_argument("--data", help="dataset (default: the checkpoint config's)")
    ap.add_argument("--windows", type=int, default=128)
    args = ap.parse_args()
    torch.set_num_threads(1)
    ckpt = load_checkpoint(args.checkpoint)
    cfg = from_checkpoint_dict(ckpt["config"])
    if cfg.model.persons != 2:
        raise SystemExit(f"{args.checkpoint}: the probe is for two-person models (this one has {cfg.model.persons})")
    disc = Discriminator(cfg.model)
    disc.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in ckpt["D"].items()}, strict=False)
    disc.eval()
    feeder = Feeder(args.data or cfg.data, "train", cfg.model.frames, seed=1)
    x, y = feeder.sample_batch(args.windows, np.random.default_rng(1))

    def logit(batch):
        with torch.no_grad():
            return disc(batch, y).mean().item()

    off = partner_offset(x)
    unit = off / off.norm(dim=1, keepdim=True)
    print(f"real windows: mean partner distance {off.norm(dim=1).mean():.2f} m, D {logit(x):+.2f}")
    for extra in (-0.3, 0.5, 1.0, 1.5):
        moved = x.clone()
        shift = unit * extra / 2  # each partner moves half of it, away from the other
        moved[:, 0, 0] -= shift[:, :1]
        moved[:, 2, 0] -= shift[:, 1:]
        moved[:, 3, 0] += shift[:, :1]
        moved[:, 5, 0] += shift[:, 1:]
        print(f"real, partners {extra:+.1f} m further apart: D {logit(moved):+.2f}")
    print(f"real, frozen in the first frame: D {logit(x[..., :1].expand_as(x).clone()):+.2f}")
    gen, _ = generator_from_checkpoint(ckpt)
    with torch.no_grad():
        fake = motion_to_channels(gen(y, torch.randn(args.windows, cfg.model.latent_size, cfg.model.frames)))
    print(f"generated: mean partner distance {partner_offset(fake).norm(dim=1).mean():.2f} m, D {logit(fake):+.2f}")


if __name__ == "__main__":
    main()
