"""Clip-end jumps of models, the statistic of issue 11: every class x 8 seeds, the per-frame
largest joint jump at the clip ends (first and last 3 steps) against the middle's.

    .venv/bin/python scripts/diagnostics/clip_ends.py public/models/bandai-1p.onnx runs/x/last.pt [--seeds 8] [--raw]

Prints, per model: the 95th-percentile ratio ends / middle (real motion ~1.0), the worst end jump
over the middle's 95th percentile (a maximum: read it against real windows of the same count),
the share of clips whose ends jump > 1.5x their own middle's 95th percentile (real windows
0-5 %), the middle's 95th percentile itself (so a model cannot look smooth at the ends by jerking
everywhere), and the class whose ends jump most.
"""
import argparse
import json

import numpy as np

from actformer.metrics import edge_jump_share, edge_step_ratio, edge_steps, edge_worst_ratio
from actformer.noise import seeded_noise
from actformer.sampling import load_sampler


def clip_end_stats(path, seeds=8, smooth_root=0.0, raw=False):
    sampler = load_sampler(path, use_ema=not raw, smooth_root=smooth_root)
    per_class, clips = {}, []
    for c, name in enumerate(sampler.class_names):
        noise = seeded_noise(1, seeds, sampler.latent_size, sampler.frames)
        joints = sampler(np.full(seeds, c), noise)
        clips.append(joints)
        per_class[name] = round(edge_step_ratio(joints), 3)
    joints = np.concatenate(clips)
    _, middle = edge_steps(joints)
    worst = max(per_class, key=per_class.get)
    return {"model": str(path), **({"weights": "raw"} if raw else {}), "clips": int(len(joints)),
            "edge_step_ratio": round(edge_step_ratio(joints), 3),
            "edge_worst_ratio": round(edge_worst_ratio(joints), 3),
            "edge_jump_share": round(edge_jump_share(joints), 3),
            "middle_p95_m_per_frame": round(float(np.percentile(middle, 95)), 4),
            "worst_class": [worst, per_class[worst]]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("models", nargs="+", help=".onnx files or checkpoints (EMA weights)")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--smooth-root", type=float, default=0.0, help="root low-pass sigma for checkpoints (an .onnx has its own)")
    ap.add_argument("--raw", action="store_true",
                    help="a checkpoint's trained generator instead of its EMA (decay 0.999 averages ~1,000 steps, "
                         "so a fine-tune's direction shows in the raw weights first)")
    args = ap.parse_args(argv)
    for path in args.models:
        print(json.dumps(clip_end_stats(path, args.seeds, args.smooth_root, args.raw)))


if __name__ == "__main__":
    main()
