"""What does a trained two-person discriminator look at? Mean D logit on real training windows as
they are, with the partners pushed apart or pulled together along their separation, frozen in their
first frame, and on generated windows, moved alike; and the slope of D along that push at each
window (what the generator's gradient follows: > 0 on generated couples means D pulls them apart).
A diagnostic for docs/status.md, not a test.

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
from actformer.train import partner_offset, push_partners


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

    print(f"real windows: mean partner distance {partner_offset(x).norm(dim=1).mean():.2f} m, D {logit(x):+.2f}")
    for extra in (-0.3, 0.5, 1.0, 1.5):  # each partner moves half of it, along their separation
        moved = push_partners(x, torch.full((x.shape[0],), extra))
        print(f"real, partners {extra:+.1f} m further apart: D {logit(moved):+.2f}")
    print(f"real, frozen in the first frame: D {logit(x[..., :1].expand_as(x).clone()):+.2f}")
    gen, _ = generator_from_checkpoint(ckpt)
    with torch.no_grad():
        fake = motion_to_channels(gen(y, torch.randn(args.windows, cfg.model.latent_size, cfg.model.frames)))
    print(f"generated: mean partner distance {partner_offset(fake).norm(dim=1).mean():.2f} m, D {logit(fake):+.2f}")
    for extra in (-0.3, -0.15, 0.15, 0.5, 1.0):
        print(f"generated, partners {extra:+.2f} m further apart: D {logit(push_partners(fake, torch.full((x.shape[0],), extra))):+.2f}")
    for name, batch in (("real", x), ("generated", fake)):
        metres = torch.zeros(batch.shape[0], requires_grad=True)
        (slope,) = torch.autograd.grad(disc(push_partners(batch, metres), y).sum(), metres)
        print(f"{name}: dD/d(push apart) {slope.mean():+.2f} per m, > 0 at {(slope > 0).float().mean():.0%} of the windows")


if __name__ == "__main__":
    main()
