"""How seamless are sequences? For each shipped model: random sequences of 5 unpinned steps
(fixed seeds), composed with K=8 candidates and with K=1 (blending alone), measured at every
junction against windows of the real training data of the same length.

    OMP_NUM_THREADS=1 .venv/bin/python scripts/diagnostics/sequence_seams.py [--sequences 20] [--steps 5]

Per junction (actformer.sequence.seam_report): the blend's B frames and 3 on either side; peaks of
the joint speed (m/s) and acceleration (m/s^2) over joints and persons, the root's horizontal speed
(m/s) and the facing turn rate (deg/s). The bound is the 99th percentile of the same peaks over all
windows of that length in datasets/<id>.npz (30 fps), so about 99% of real windows lie within it;
the generated clips' own windows (away from their first and last 3 frames) are shown beside it.
Foot skating: mean horizontal ankle speed (m/s) over contact frames (the foot cleanup's detection).
"""
import argparse
from pathlib import Path

import numpy as np

from actformer.data.format import load_dataset
from actformer.noise import seeded_noise
from actformer.sampling import load_sampler
from actformer.sequence import SequenceOptions, Step, bone_length_error, compose, foot_skating, seam_report, window_peaks

ROOT = Path(__file__).resolve().parents[2]
METRICS = ("speed", "accel", "root", "turn")
UNITS = {"speed": "m/s", "accel": "m/s^2", "root": "m/s", "turn": "deg/s"}


def window_stats(motions, length, fps, stride=4, skip=0):
    """Peaks of every window of `length` frames (every `stride` frames, `skip` frames kept off
    each end) of each motion [P, F, 25, 3]: {metric: array}."""
    out = {m: [] for m in METRICS}
    for j in motions:
        for s in range(skip, j.shape[1] - length - skip + 1, stride):
            peaks = window_peaks(j, np.arange(s, s + length), fps)
            for m in METRICS:
                out[m].append(peaks[m])
    return {m: np.array(v) for m, v in out.items()}


def skating(motions, fps):
    """Mean over all contact frames of several motions (m/s)."""
    total, frames = 0.0, 0
    for j in motions:
        v, n = foot_skating(j, fps)
        if n:
            total, frames = total + v * n, frames + n
    return total / max(frames, 1), frames


def measure(model_id, sequences, steps, blend=8, margin=3):
    sampler = load_sampler(ROOT / "public" / "models" / f"{model_id}.onnx")
    fps, lengths = int(sampler.meta["fps"]), np.asarray(sampler.meta["limb_lengths"])
    data = load_dataset(ROOT / "datasets" / f"{model_id}.npz")
    real = [data.joints(t) for t in data.takes]
    length = blend + 2 * margin
    real_w = window_stats(real, length, fps)
    bound = {m: float(np.percentile(real_w[m], 99)) for m in METRICS}
    # the model's own motion, away from its clip ends
    clips = []
    for c in range(sampler.num_classes):
        clips += list(sampler(np.full(8, c), seeded_noise(1000, 8, sampler.latent_size, sampler.frames)))
    model_w = window_stats(clips, length, fps, skip=3)

    rng = np.random.default_rng(0)
    plans = [([Step(int(c)) for c in rng.integers(0, sampler.num_classes, steps)], int(rng.integers(0, 10 ** 6)))
             for _ in range(sequences)]
    res = {}
    for k in (8, 1):
        peaks, costs, costs0, bone, outs = {m: [] for m in METRICS}, [], [], 0.0, []
        for plan, seed in plans:
            r = compose(sampler, plan, SequenceOptions(seed=seed, candidates=k, blend=blend))
            for rep in seam_report(r["joints"], r["junctions"], blend, fps, margin=margin):
                for m in METRICS:
                    peaks[m].append(rep[m])
            costs += [s["cost"] for s in r["steps"][1:]]
            costs0 += [s["cost0"] for s in r["steps"][1:]]
            bone = max(bone, bone_length_error(r["joints"], lengths))
            outs.append(r["joints"])
        res[k] = {"peaks": {m: np.array(v) for m, v in peaks.items()}, "cost": float(np.mean(costs)),
                  "cost0": float(np.mean(costs0)), "bone": bone, "outs": outs}
    cleaned = [compose(sampler, plan, SequenceOptions(seed=seed, candidates=8, blend=blend, foot_cleanup=True))["joints"]
               for plan, seed in plans]
    bone_clean = max(bone_length_error(j, lengths) for j in cleaned)

    n_j = len(res[8]["peaks"]["speed"])
    print(f"\n=== {model_id}: {sequences} sequences x {steps} unpinned steps of T - tail = "
          f"{sampler.frames - SequenceOptions().tail} frames, B = {blend}, "
          f"{n_j} junctions; window = {length} frames (blend + {margin} each side)")
    print(f"real windows: {len(real_w['speed'])} from {len(real)} takes; model windows: {len(model_w['speed'])} "
          f"from {len(clips)} clips (frames 3..{sampler.frames - 3})")
    print(f"{'peak per window':<22}{'real p99':>10}{'model p99':>11}{'K=8 med':>10}{'K=8 p90':>10}{'K=8 max':>10}"
          f"{'<=bound K=8':>13}{'K=1 med':>10}{'K=1 max':>10}{'<=bound K=1':>13}")
    for m in METRICS:
        p8, p1 = res[8]["peaks"][m], res[1]["peaks"][m]
        print(f"{m + ' (' + UNITS[m] + ')':<22}{bound[m]:>10.2f}{np.percentile(model_w[m], 99):>11.2f}"
              f"{np.median(p8):>10.2f}{np.percentile(p8, 90):>10.2f}{p8.max():>10.2f}{np.mean(p8 <= bound[m]):>13.0%}"
              f"{np.median(p1):>10.2f}{p1.max():>10.2f}{np.mean(p1 <= bound[m]):>13.0%}")
    both8 = np.mean((res[8]["peaks"]["speed"] <= bound["speed"]) & (res[8]["peaks"]["accel"] <= bound["accel"]))
    both1 = np.mean((res[1]["peaks"]["speed"] <= bound["speed"]) & (res[1]["peaks"]["accel"] <= bound["accel"]))
    real_both = np.mean((real_w["speed"] <= bound["speed"]) & (real_w["accel"] <= bound["accel"]))
    model_both = np.mean((model_w["speed"] <= bound["speed"]) & (model_w["accel"] <= bound["accel"]))
    print(f"junctions within both the speed and acceleration bound: K=8 {both8:.0%}, K=1 {both1:.0%} "
          f"(real windows {real_both:.0%}, model windows {model_both:.0%})")
    c8, c1, c0 = res[8]["cost"], res[1]["cost"], res[8]["cost0"]
    print(f"mean seam cost: K=8 {c8:.4f}, K=1 {c1:.4f} ({(1 - c8 / c1):.0%} lower with the search); "
          f"paired, candidate 0 on the same K=8 output {c0:.4f} ({(1 - c8 / c0):.0%} lower)")
    print(f"bone length error (max |bone - L|, m): K=8 {res[8]['bone']:.1e}, K=1 {res[1]['bone']:.1e}, "
          f"with foot cleanup {bone_clean:.1e}")
    rs, rn = skating(real, fps)
    bs, bn = skating(res[8]["outs"], fps)
    as_, an = skating(cleaned, fps)
    print(f"foot skating (mean ankle speed in contact, m/s): real {rs:.3f} ({rn} contact frames), "
          f"sequences {bs:.3f} ({bn}) -> after cleanup {as_:.3f} ({an})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", nargs="+", default=["bandai-1p", "cmu-2p"])
    ap.add_argument("--sequences", type=int, default=20)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--blend", type=int, default=8)
    args = ap.parse_args(argv)
    for m in args.models:
        measure(m, args.sequences, args.steps, args.blend)


if __name__ == "__main__":
    main()
