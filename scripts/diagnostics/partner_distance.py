"""Where do a two-person model's partners stand? Share of clips by their mean partner distance
(horizontal, root to root), generated (seeds 0..N-1, class 0 unless --class-id) against random real
windows of the training and the held-out takes. The evaluation's partner distance is one mean; this
shows whether a gap is the bulk or a tail of couples standing apart. A diagnostic for docs/status.md.

    .venv/bin/python scripts/diagnostics/partner_distance.py public/models/cmu-2p.onnx [--data datasets/cmu-2p.npz]
"""
import argparse

import numpy as np

from actformer.data.feeder import Feeder
from actformer.data.format import load_dataset
from actformer.metrics import partner_distances
from actformer.noise import seeded_noise
from actformer.recognizer import sample_windows
from actformer.sampling import load_sampler

BANDS = [(0, 0.5), (0.5, 0.8), (0.8, 1.2), (1.2, 1.6), (1.6, np.inf)]


def line(name, d):
    shares = "  ".join(f"[{a:g}, {b:g}) {np.mean((d >= a) & (d < b)) * 100:3.0f} %" for a, b in BANDS)
    return f"{name:22s} mean {d.mean():.2f} m   {shares}"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", help="exported .onnx (its .json beside it) or a training checkpoint .pt")
    ap.add_argument("--data", default="datasets/cmu-2p.npz")
    ap.add_argument("--clips", type=int, default=256)
    ap.add_argument("--windows", type=int, default=1000)
    ap.add_argument("--class-id", type=int, default=0)
    args = ap.parse_args()
    s = load_sampler(args.model)
    if s.meta["persons"] < 2:
        raise SystemExit(f"{args.model}: a one-person model has no partner")
    noise = np.concatenate([seeded_noise(i, 1, s.meta["latent_size"], s.meta["frames"]) for i in range(args.clips)])
    print(line("generated", partner_distances(s(np.full(args.clips, args.class_id, np.int64), noise))))
    ds = load_dataset(args.data)
    for split, name in (("train", "real training windows"), ("test", "real held-out windows")):
        real, _ = sample_windows(Feeder(ds, split=split, frames=s.meta["frames"]), args.windows, np.random.default_rng(0))
        print(line(name, partner_distances(real)))


if __name__ == "__main__":
    main()
