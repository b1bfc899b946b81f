"""A/B table of training runs: the discriminator's loss from each run's log and the evaluation
metrics from each run's `actformer.evaluate` JSON, side by side (markdown).

    .venv/bin/python scripts/ab_table.py NAME=RUN_DIR:RESULTS.json [NAME=RUN_DIR:RESULTS.json ...]

loss_d and d_real - d_fake are averaged over the last 10% of the logged steps.
"""
import csv
import json
import sys
from pathlib import Path

KEYS = [("fid_heldout", "FID vs held-out ↓"), ("fid_train", "FID vs training ↓"), ("accuracy", "accuracy ↑"),
        ("diversity", "diversity"), ("multimodality", "multimodality"), ("joint_speed", "joint speed m/s"),
        ("root_jitter", "root jitter m/s²"), ("partner_distance", "partner distance m"),
        ("edge_step_ratio", "clip-end jumps (p95 ratio)"), ("edge_worst_ratio", "clip-end worst jump")]


def tail_mean(rows, key):
    tail = rows[-max(1, len(rows) // 10):]
    return sum(float(r[key]) for r in tail) / len(tail)


def fmt(m):
    return "n/a" if not m else f"{m['mean']:.3f} [{m['lo']:.3f}, {m['hi']:.3f}]"


def main(args):
    runs = []
    for arg in args:
        name, rest = arg.split("=", 1)
        run_dir, results = rest.rsplit(":", 1)
        rows = list(csv.DictReader(open(Path(run_dir) / "log.csv")))
        runs.append((name, rows, json.loads(Path(results).read_text())))
    lines = ["| | " + " | ".join(n for n, _, _ in runs) + " | reference |", "|---|" + "---|" * (len(runs) + 1)]
    lines.append("| generator steps | " + " | ".join(r[-1]["step"] for _, r, _ in runs) + " | |")
    lines.append("| loss_d (last 10%) | " + " | ".join(f"{tail_mean(r, 'loss_d'):.3f}" for _, r, _ in runs) + " | |")
    lines.append("| d_real − d_fake (last 10%) | " + " | ".join(
        f"{tail_mean(r, 'd_real') - tail_mean(r, 'd_fake'):.2f}" for _, r, _ in runs) + " | |")
    for key, label in KEYS:
        if not any(key in res["generated"] for _, _, res in runs):
            continue
        ref = runs[0][2]["real"].get(key)
        lines.append(f"| {label} | " + " | ".join(fmt(res["generated"].get(key)) for _, _, res in runs) +
                     f" | {fmt(ref)} |")
    print("\n".join(lines))


if __name__ == "__main__":
    main(sys.argv[1:])
