"""Choose a training step to ship: score every kept checkpoint of a run on the full protocol.

    python -m actformer.select_step RUNS/cmu-2p --data datasets/cmu-2p.npz \\
        --recognizer recognizers/bandai-1p-w16.pt --transfer datasets/bandai-1p.npz

Every `step-N.pt` of the run folder (`train --keep-every`) is evaluated like `actformer.evaluate`
(its defaults: 100 windows per class, 20 rounds). The results go to RUN/select/: step-N.json for each step,
kept and reused on the next call, so new checkpoints cost only their own evaluation; summary.csv;
and steps.png, with FID and diversity plotted over the steps. The step chosen is the lowest FID vs
held-out takes among those that meet every target given: diversity, multimodality, speeds, and, for
couples, partner distance.

Why not a cheaper protocol: on cmu-2p a 50-window, 5-round evaluation ranked the steps of one run
almost in the opposite order to the full one (docs/status.md, twenty-third session). Its FID is
mostly noise.
"""
import argparse
import csv
import json
import math
import re
from pathlib import Path

from tqdm import tqdm

from . import evaluate as ev

STEP_FILE = re.compile(r"^step-(\d+)\.pt$")


def kept_checkpoints(run_dir):
    """[(step, path)] of the run's step-N.pt files, by step."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: no such run folder")
    found = sorted((int(m.group(1)), p) for p in run_dir.iterdir() if (m := STEP_FILE.match(p.name)))
    if not found:
        raise FileNotFoundError(f"{run_dir}: no step-N.pt checkpoints (train with --keep-every N to keep them)")
    return found


def _ratio(results, key):
    g, r = results["generated"].get(key), results["real"].get(key)
    if not g or not r or not r.get("mean"):
        return math.nan
    return g["mean"] / r["mean"]


def summary_row(step, results):
    """The numbers a step is chosen by: FID and the generated/real ratios of the other rows."""
    g = results["generated"]
    return {
        "step": step,
        "fid_heldout": g["fid_heldout"]["mean"],
        "fid_ratio": results["ratio"]["fid_heldout"]["mean"],
        "diversity": _ratio(results, "diversity"),
        "multimodality": _ratio(results, "multimodality"),
        "joint_speed": _ratio(results, "joint_speed"),
        "root_speed": _ratio(results, "root_speed"),
        "partner_distance": _ratio(results, "partner_distance"),
    }


def misses(row, min_diversity, min_multimodality, speed_tolerance, max_partner_ratio):
    """The targets this step misses, by name (empty: it meets them all). NaN rows (e.g. no partner
    distance for one person) are not targets."""
    out = []
    for key, ok in (("diversity", lambda v: v >= min_diversity),
                    ("multimodality", lambda v: v >= min_multimodality),
                    ("joint_speed", lambda v: abs(v - 1) <= speed_tolerance),
                    ("root_speed", lambda v: abs(v - 1) <= speed_tolerance),
                    ("partner_distance", lambda v: v <= max_partner_ratio)):
        v = row[key]
        if not math.isnan(v) and not ok(v):
            out.append(key)
    return out


def choose(rows, **targets):
    """The row with the lowest FID among those that miss no target, or None."""
    ok = [r for r in rows if not misses(r, **targets)]
    return min(ok, key=lambda r: r["fid_heldout"]) if ok else None


def plot_steps(rows, chosen, floor, path, missed):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["step"] for r in rows]
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(steps, [r["fid_heldout"] for r in rows], "o-", color="tab:blue", label="FID vs held-out takes")
    ax.axhline(floor, color="tab:blue", ls=":", label=f"held-out floor ({floor:.1f})")
    missing = [r for r in rows if missed[r["step"]]]
    if missing:
        ax.plot([r["step"] for r in missing], [r["fid_heldout"] for r in missing], "x", ms=10, color="black",
                label="misses a target")
    if chosen:
        ax.plot([chosen["step"]], [chosen["fid_heldout"]], "*", ms=16, color="tab:red",
                label=f"chosen: step {chosen['step']}")
    ax.set_xlabel("training step")
    ax.set_ylabel("FID")
    ax2 = ax.twinx()
    ax2.plot(steps, [100 * r["diversity"] for r in rows], "s--", color="tab:green", ms=4,
             label="diversity, % of real")
    ax2.set_ylabel("diversity, % of real held-out")
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=8, loc="upper left")
    ax.set_title("kept checkpoints on the full protocol")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m actformer.select_step", description=__doc__.split("\n\n")[0])
    p.add_argument("run", help="run folder holding step-N.pt checkpoints")
    p.add_argument("--data", required=True, help="dataset file")
    p.add_argument("--recognizer", required=True, help="recognizer weights")
    p.add_argument("--transfer", metavar="RECOGNIZER_DATASET", help="as in actformer.evaluate")
    p.add_argument("--out-dir", help="where the results go (default RUN/select)")
    p.add_argument("--first", type=int, default=0, help="only steps from this one on")
    p.add_argument("--samples-per-class", type=int, default=ev.EvalConfig.samples_per_class)
    p.add_argument("--repeats", type=int, default=ev.EvalConfig.repeats)
    p.add_argument("--min-diversity", type=float, default=0.8, help="fraction of real (0.8)")
    p.add_argument("--min-multimodality", type=float, default=0.8, help="fraction of real (0.8)")
    p.add_argument("--speed-tolerance", type=float, default=0.25,
                   help="joint and root speed within this fraction of real (0.25)")
    p.add_argument("--max-partner-ratio", type=float, default=1.2,
                   help="couples: partner distance at most this many times real (1.2)")
    p.add_argument("--cache-dir", default=str(ev.default_cache_dir()))
    a = p.parse_args(argv)
    for name in ("samples_per_class", "repeats"):
        if getattr(a, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be at least 1, got {getattr(a, name)}")

    checkpoints = [(s, c) for s, c in kept_checkpoints(a.run) if s >= a.first]
    if not checkpoints:
        p.error(f"{a.run}: no step-N.pt at or after --first {a.first}")
    out_dir = Path(a.out_dir or Path(a.run) / "select")
    out_dir.mkdir(parents=True, exist_ok=True)
    dataset, recognizer, rec_dataset = ev.load_references(a.data, a.recognizer, a.transfer)
    cfg = ev.EvalConfig(samples_per_class=a.samples_per_class, repeats=a.repeats)
    protocol = {"data": dataset.sha256, "samples_per_class": cfg.samples_per_class, "repeats": cfg.repeats,
                "recognizer": str(a.recognizer), "transfer": bool(a.transfer)}

    rows = []
    for step, ckpt in tqdm(checkpoints, desc="checkpoints", unit="ckpt"):
        out = out_dir / f"step-{step}.json"
        results = json.loads(out.read_text()) if out.exists() else None
        if results is not None and results.get("select_protocol") != protocol:
            results = None  # scored on another protocol or dataset: score again
        if results is None:
            sampler = ev._load_sampler(str(ckpt))
            results = ev.evaluate(sampler, dataset, recognizer, cfg, progress=False, transfer=bool(a.transfer),
                                  recognizer_dataset=rec_dataset.name if a.transfer else None,
                                  cache_dir=a.cache_dir)
            results["model"], results["model_step"], results["select_protocol"] = str(ckpt), step, protocol
            out.write_text(json.dumps(results, indent=1))
        rows.append(summary_row(step, results))

    targets = dict(min_diversity=a.min_diversity, min_multimodality=a.min_multimodality,
                   speed_tolerance=a.speed_tolerance, max_partner_ratio=a.max_partner_ratio)
    chosen = choose(rows, **targets)
    missed = {r["step"]: misses(r, **targets) for r in rows}
    with open(out_dir / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]) + ["misses"])
        w.writeheader()
        for r in rows:
            w.writerow({**r, "misses": " ".join(missed[r["step"]])})
    floor = results["real"]["fid_heldout"]["mean"]  # the same real reference for every step
    plot_steps(rows, chosen, floor, out_dir / "steps.png", missed)

    print(f"{'step':>7} {'FID':>6} {'ratio':>6} {'divers.':>8} {'multim.':>8} {'joints':>7} {'root':>6} "
          f"{'partners':>9}  misses")
    pct = lambda v: "n/a" if math.isnan(v) else f"{100 * v:.0f} %"  # noqa: E731
    for r in rows:
        mark = " <-" if chosen and r["step"] == chosen["step"] else ""
        partners = "n/a" if math.isnan(r["partner_distance"]) else f"{r['partner_distance']:.2f}x"
        print(f"{r['step']:>7} {r['fid_heldout']:6.1f} {r['fid_ratio']:6.2f} {pct(r['diversity']):>8} "
              f"{pct(r['multimodality']):>8} {pct(r['joint_speed']):>7} {pct(r['root_speed']):>6} "
              f"{partners:>9}  {' '.join(missed[r['step']]) or '-'}{mark}")
    print(f"held-out floor {floor:.1f}; ratios are generated / real held-out takes")
    if chosen:
        print(f"chosen: step {chosen['step']} (lowest FID among the steps that meet every target); "
              f"chosen on the held-out takes, so its FID there is a little flattered")
    else:
        print("chosen: none: no step meets every target")
    print(f"wrote {out_dir}/summary.csv, steps.png and step-N.json")
    return chosen, rows


if __name__ == "__main__":
    main()
