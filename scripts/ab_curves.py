"""Metric curves of training runs over their steps: one line per run, one panel per metric, the
real reference of each metric drawn beside it (a band for the FID floor). Reads the
`actformer.evaluate` JSON files of each run's evaluated steps.

    .venv/bin/python scripts/ab_curves.py --out PNG [--mark NAME=FILE ...] NAME=FILE[,FILE...] [...]

--mark draws one model's values as a dotted line on every panel (e.g. the shipped model, scored on
the same protocol), so a run's curve can be read against what it has to beat.

The step of each file is its `model_step` (written by the evaluation); files from before it have
the step in the model's file name (step-N.pt).
"""
import argparse
import json
import re
import sys
from pathlib import Path

PANELS = [("fid_heldout", "FID vs held-out takes ↓", "held-out floor"), ("diversity", "diversity", "real"),
          ("joint_speed", "joint speed, m/s", "real"), ("partner_distance", "partner distance, m", "real"),
          ("edge_worst_ratio", "worst clip-end jump / middle p95", "real"),
          ("multimodality", "multimodality", "real")]


def step_of(path, res):
    if res.get("model_step") is not None:
        return int(res["model_step"])
    m = re.search(r"step-(\d+)\.(pt|onnx)$", str(res.get("model", "")))
    if not m:
        sys.exit(f"ab_curves: {path}: no model_step and no step-N in its model path ({res.get('model')!r})")
    return int(m.group(1))


def load_runs(args):
    runs = []
    for arg in args:
        if "=" not in arg:
            sys.exit(f"ab_curves: {arg!r}: expected NAME=FILE[,FILE...]")
        name, files = arg.split("=", 1)
        points = []
        for f in files.split(","):
            res = json.loads(Path(f).read_text())
            points.append((step_of(f, res), res))
        runs.append((name, sorted(points, key=lambda p: p[0])))
    return runs


def load_marks(args):
    marks = []
    for arg in args:
        name, sep, f = arg.partition("=")
        if not sep or not f or "," in f:
            sys.exit(f"ab_curves: --mark {arg!r}: expected NAME=FILE (one file)")
        marks.append((name, json.loads(Path(f).read_text())))
    return marks


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="PNG to write")
    ap.add_argument("--title", default="")
    ap.add_argument("--mark", action="append", default=[], metavar="NAME=FILE",
                    help="a fixed model's results (e.g. the shipped one), drawn as a dotted line")
    ap.add_argument("runs", nargs="+", metavar="NAME=FILE[,FILE...]")
    a = ap.parse_args(argv)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    runs, marks = load_runs(a.runs), load_marks(a.mark)
    results = [res for _, pts in runs for _, res in pts] + [res for _, res in marks]
    panels = [p for p in PANELS if all(p[0] in res["generated"] and res["generated"][p[0]] for res in results)]
    cols = 3 if len(panels) > 4 else 2
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
    for ax, (key, label, ref_name) in zip(axes.flat, panels):
        for name, pts in runs:
            steps = [s for s, _ in pts]
            m = [res["generated"][key] for _, res in pts]
            mean = [v["mean"] for v in m]
            err = [[v["mean"] - v["lo"] for v in m], [v["hi"] - v["mean"] for v in m]]
            ax.errorbar(steps, mean, yerr=err, marker="o", capsize=3, label=name)
        for i, (name, res) in enumerate(marks):
            ax.axhline(res["generated"][key]["mean"], color=f"C{len(runs) + i}", ls=":", lw=1.5, label=name)
        ref = runs[0][1][-1][1]["real"][key]   # the real column is the same for every model
        ax.axhspan(ref["lo"], ref["hi"], color="0.85", zorder=0)
        ax.axhline(ref["mean"], color="0.4", ls="--", lw=1, label=ref_name)
        ax.set_title(label, fontsize=10)
        ax.set_xlabel("generator step", fontsize=8)
        ax.tick_params(labelsize=8)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=8)
    proto = runs[0][1][-1][1].get("protocol", {})
    fig.suptitle(a.title or f"{proto.get('samples_per_class', '?')} windows per class, {proto.get('repeats', '?')} rounds; "
                 "bars: 2.5–97.5 % of rounds; grey: real", fontsize=10)
    fig.tight_layout()
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=110)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
