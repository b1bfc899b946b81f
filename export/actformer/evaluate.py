"""Evaluate a generator against real data with an ST-GCN recognizer (ACTOR / ActFormer protocol).

Each of `repeats` rounds generates `samples_per_class` 60-frame sequences per class (i.i.d.
normal noise, the model applies its GP prior) and draws as many real windows per class from the
test split. Both sets are scored the same way:
  fid_train / fid_test   FID of the set's features vs the real training / test split statistics
  fid_agg_*              the same with the per-person (max over persons) recognizer, P > 1 only
  accuracy               mean per-class recall of the recognizer (label = conditioning class)
  diversity              mean feature distance of 200 random pairs
  multimodality          mean feature distance of 20 same-class pairs per class
  joint_speed, root_speed, root_jitter, partner_distance
                         motion statistics read off the joints in metres and seconds (no
                         recognizer; metrics.motion_statistics): what the features cannot see
and each is reported as mean +- 95% interval over the rounds (accuracy is null - not applicable - for a
one-class dataset, where it is trivially 1, and with transfer features). The real row is the reference: a
perfect generator matches it (its FID against the test statistics is the crop-to-crop noise floor).

Real windows are the GAN's own: the training Feeder's random crops (takes weighted by their number
of start frames, roots re-centred in x, z). Each split's feature statistics are computed once per
run from about `stat_windows` such crops, class-balanced like the generated set, and each FID
compares the classes both sets have (some classes have no test takes; they are missing from the
real row).

Transfer features (--transfer RECOGNIZER_DATASET): a dataset with one class (cmu-2p) cannot train
a recognizer, so a single-person recognizer trained on ANOTHER dataset (e.g. bandai-1p) serves as a
per-person feature extractor: it runs on each person alone (C = 3, each person re-centred on its
own root in x, z as in its training windows) and its features are max-pooled over persons. These
features feed FID (train and test), diversity and multimodality, for generated and real data
alike; accuracy is null (a foreign recognizer's classes are not the dataset's). The recognizer is
checked against its own training dataset (the file given to --transfer), not the evaluated one,
and the JSON records which it was. The features are blind to where the persons stand relative to
each other.

    python -m actformer.evaluate --model CHECKPOINT_OR_ONNX --data DATASET --recognizer FILE \
        [--transfer RECOGNIZER_DATASET] [--out results.json] [--plot results.png] \
        [--samples-per-class 100] [--repeats 20] [--seed 0]
"""
import argparse
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from actformer import metrics
from actformer.recognizer import load_recognizer, make_feeder, sample_windows


@dataclass
class EvalConfig:
    samples_per_class: int = 100
    repeats: int = 20
    diversity_pairs: int = 200
    multimodality_pairs: int = 20
    batch_size: int = 100  # generator and recognizer batch
    stat_windows: int = 1000  # random windows for each real split's feature statistics
    seed: int = 0


# lower FID is better; accuracy higher; diversity and multimodality should match the real row
METRICS = {
    "fid_train": "FID vs real train",
    "fid_test": "FID vs real test",
    "fid_agg_train": "FID agg. vs train",
    "fid_agg_test": "FID agg. vs test",
    "accuracy": "accuracy",
    "diversity": "diversity",
    "multimodality": "multimodality",
    "joint_speed": "joint speed (m/s)",
    "root_speed": "root speed (m/s)",
    "root_jitter": "root jitter (m/s²)",
    "partner_distance": "partner dist. (m)",
}


class TransferFeatures:
    """A single-person recognizer of another dataset as a per-person feature extractor: joints
    (N, P, T, 25, 3) -> {"features": (N, D)}, the max over persons of each person's features (each
    person re-centred on its own root, like the recognizer's training windows). No logits: its
    classes are not the evaluated dataset's, so there is no accuracy."""

    def __init__(self, recognizer, dataset_name=None):
        if recognizer.persons != 1:
            raise ValueError(f"transfer features need a single-person recognizer; this one was trained on "
                             f"{recognizer.persons}-person data")
        self.recognizer = recognizer
        self.frames = recognizer.frames
        self.dataset_name = dataset_name or f"sha256 {recognizer.dataset_sha256[:12]}"

    @property
    def description(self):
        return f"transfer: per-person {self.dataset_name} ST-GCN, max over persons"

    def embed(self, joints, batch_size=256):
        joints = np.asarray(joints, np.float32)
        n, p = joints.shape[:2]
        per_person = joints.reshape(n * p, 1, *joints.shape[2:])  # Recognizer.embed re-centres each
        feats = self.recognizer.embed(per_person, batch_size)["features"]
        return {"features": feats.reshape(n, p, -1).max(axis=1)}


def real_windows_per_class(feeder, per_class, rng):
    """`per_class` random windows of every class the split has."""
    xs, ys = [], []
    for c in np.unique(feeder.labels):
        x, y = sample_windows(feeder, per_class, rng, takes=np.flatnonzero(feeder.labels == c))
        xs.append(x)
        ys.append(y)
    return np.concatenate(xs), np.concatenate(ys)


def real_features(feeder, recognizer, n, rng, batch_size=256):
    """Recognizer features of about `n` random windows of a split, class-balanced like the
    generated set (else a perfect generator of an imbalanced data set would not reach the real
    reference). Returns {"features", ["features_agg"], "labels"}."""
    if feeder is None:
        return None
    classes = np.unique(feeder.labels)
    joints, labels = real_windows_per_class(feeder, math.ceil(n / len(classes)), rng)
    emb = recognizer.embed(joints, batch_size)
    return {**{k: emb[k] for k in ("features", "features_agg") if k in emb}, "labels": labels}


def generate(sampler, class_ids, rng, batch_size, bar=None):
    """Sample the generator for each class id; noise i.i.d. N(0, 1) from `rng`."""
    out = []
    for i in range(0, len(class_ids), batch_size):
        cid = np.asarray(class_ids[i:i + batch_size], np.int64)
        noise = rng.standard_normal((len(cid), sampler.latent_size, sampler.frames), dtype=np.float32)
        out.append(np.asarray(sampler(cid, noise), np.float32))
        if bar is not None:
            bar.update(1)
    return np.concatenate(out)


def score(emb, labels, refs, num_classes, cfg, rng):
    """All metrics of one embedded set; returns (scalar metrics, per-class recall). Without logits
    (transfer features) or with one class, accuracy is None and the recall all nan."""
    res = {}
    for split in ("train", "test"):
        ref = refs.get(split)
        if ref is None:
            continue
        # compare the classes both sets have: some classes have no test takes
        common = np.intersect1d(np.unique(labels), np.unique(ref["labels"]))
        keep, keep_ref = np.isin(labels, common), np.isin(ref["labels"], common)
        for feat, key in (("features", f"fid_{split}"), ("features_agg", f"fid_agg_{split}")):
            if feat in emb:
                res[key] = metrics.fid(emb[feat][keep], ref[feat][keep_ref])
    if "logits" in emb and num_classes > 1:
        recall = metrics.per_class_recall(emb["logits"].argmax(1), labels, num_classes)
        res["accuracy"] = float(np.nanmean(recall))
    else:  # one class: trivially 1; foreign recognizer: its classes are not these
        recall = np.full(num_classes, np.nan)
        res["accuracy"] = None
    res["diversity"] = metrics.diversity(emb["features"], rng, cfg.diversity_pairs)
    res["multimodality"] = metrics.multimodality(emb["features"], labels, rng, cfg.multimodality_pairs)
    return res, recall


def evaluate(sampler, dataset, recognizer, cfg=None, progress=True, transfer=False, recognizer_dataset=None):
    """Run the protocol; returns the results dict (what --out writes). With `transfer`, `recognizer`
    is a single-person recognizer of another dataset (named `recognizer_dataset`) used as a
    per-person feature extractor (TransferFeatures); accuracy is then null."""
    from tqdm import tqdm

    cfg = cfg or EvalConfig()
    if list(sampler.class_names) != list(dataset.class_names):
        raise ValueError(f"model classes {list(sampler.class_names)} differ from the dataset's "
                         f"{list(dataset.class_names)}")
    if sampler.persons != dataset.persons:
        raise ValueError(f"persons: model {sampler.persons}, dataset {dataset.persons}")
    if transfer:
        extractor = TransferFeatures(recognizer, recognizer_dataset)
    else:
        if list(recognizer.class_names) != list(dataset.class_names):
            raise ValueError("recognizer classes differ from the dataset's (a recognizer of another "
                             "dataset can only give transfer features: --transfer)")
        if recognizer.persons != dataset.persons:
            raise ValueError(f"persons: recognizer {recognizer.persons}, dataset {dataset.persons}")
        extractor = recognizer
    frames = sampler.frames
    if frames != recognizer.frames:
        raise ValueError(f"model makes {frames} frames, the recognizer was trained on {recognizer.frames}")
    C, S = len(dataset.class_names), cfg.samples_per_class
    rng = np.random.default_rng(cfg.seed)

    feeders = {s: make_feeder(dataset, s, frames) for s in ("train", "test")}
    if feeders["train"] is None:
        raise ValueError(f"dataset has no labelled training takes of >= {frames} frames")
    refs = {s: real_features(f, extractor, max(cfg.stat_windows, len(f)), rng, cfg.batch_size)
            for s, f in feeders.items() if f is not None}
    real_split = "test" if feeders["test"] is not None else "train"

    class_ids = np.repeat(np.arange(C), S)
    rows = {"generated": [], "real": []}
    recalls = {"generated": [], "real": []}
    bar = tqdm(total=cfg.repeats * math.ceil(len(class_ids) / cfg.batch_size), desc="sampling",
               disable=not progress, dynamic_ncols=True)
    for r in range(cfg.repeats):
        rr = np.random.default_rng([cfg.seed, r + 1])  # each round reproducible on its own
        gen = generate(sampler, class_ids, rr, cfg.batch_size, bar)
        m, rec = score(extractor.embed(gen, cfg.batch_size), class_ids, refs, C, cfg, rr)
        m.update(metrics.motion_statistics(gen, dataset.fps))
        rows["generated"].append(m)
        recalls["generated"].append(rec)
        real, real_labels = real_windows_per_class(feeders[real_split], S, rr)
        m, rec = score(extractor.embed(real, cfg.batch_size), real_labels, refs, C, cfg, rr)
        m.update(metrics.motion_statistics(real, dataset.fps))
        rows["real"].append(m)
        recalls["real"].append(rec)
        acc = [x["accuracy"] for x in rows["generated"] if x["accuracy"] is not None]
        bar.set_postfix(fid=f"{np.mean([x['fid_train'] for x in rows['generated']]):.2f}",
                        acc=f"{np.mean(acc):.2f}" if acc else "n/a")
    bar.close()

    def summarise(rs):
        out = {}
        for k in METRICS:
            vals = [x[k] for x in rs if k in x]
            if vals and all(v is None for v in vals):
                out[k] = None  # not applicable
            elif vals:
                mean, ci = metrics.mean_ci(vals)
                out[k] = {"mean": mean, "ci": ci, "values": [float(v) for v in vals]}
        return out

    def class_means(rs):
        a = np.array(rs)
        return [None if np.all(np.isnan(a[:, c])) else float(np.nanmean(a[:, c])) for c in range(C)]

    accuracy_na = None
    if transfer:
        accuracy_na = "not applicable: transfer features from a recognizer of another dataset"
    elif C < 2:
        accuracy_na = "not applicable: one class (trivially 1)"
    if transfer:
        features = extractor.description
        rec_info = {"mode": "transfer", "dataset": extractor.dataset_name,
                    "dataset_sha256": recognizer.dataset_sha256, "class_names": list(recognizer.class_names),
                    "persons": recognizer.persons, "centring": "each person re-centred on its own root (x, z)"}
    else:
        features = ("ST-GCN trained on this dataset (all persons on channels; 'agg': per-person, "
                    "max over persons)" if dataset.persons > 1 else "ST-GCN trained on this dataset")
        rec_info = {"mode": "own", "dataset_sha256": recognizer.dataset_sha256}
    return {
        "generated": summarise(rows["generated"]),
        "real": summarise(rows["real"]),
        "per_class_accuracy": None if accuracy_na else {
            "class_names": list(dataset.class_names),
            "generated": class_means(recalls["generated"]),
            "real": class_means(recalls["real"])},
        "accuracy_note": accuracy_na,
        "features": features,
        "protocol": {**asdict(cfg), "frames": frames, "interval": "95%: 1.96 std / sqrt(repeats)",
                     "real_reference": f"{S} random windows per class of the {real_split} split "
                                       f"(classes {sorted(set(feeders[real_split].labels.tolist()))})",
                     "real_statistics": f"about {cfg.stat_windows} random windows per split (at least "
                                        "its non-overlapping windows), class-balanced, once per run; "
                                        "each FID uses the classes both sets have",
                     "noise": "i.i.d. N(0,1) from numpy default_rng([seed, round])"},
        "dataset": {"sha256": dataset.sha256, "persons": dataset.persons, "classes": C,
                    "windows": {s: (len(f) if f is not None else 0) for s, f in feeders.items()}},
        "recognizer": {**rec_info, "variants": list(recognizer.nets),
                       "feature_dim": recognizer.nets["concat"].config.feature_dim,
                       "test_accuracy": recognizer.meta.get("final_test_acc")},
    }


def format_table(results):
    lines = [f"{'metric':<20} {'generated':>22} {'real (reference)':>22}"]
    for k, name in METRICS.items():
        if k not in results["generated"]:
            continue
        g, r = results["generated"][k], results["real"].get(k)
        cell = lambda m: "n/a" if m is None else f"{m['mean']:.3f} ± {m['ci']:.3f}"
        lines.append(f"{name:<20} {cell(g):>22} {cell(r):>22}")
    if results.get("features"):
        lines.append(f"features: {results['features']}")
    if results.get("accuracy_note"):
        lines.append(f"accuracy: {results['accuracy_note']}")
    return "\n".join(lines)


def plot_results(results, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k in METRICS if k in results["generated"]]
    pc = results.get("per_class_accuracy")
    n_classes = len(pc["class_names"]) if pc else 0
    fig = plt.figure(figsize=(max(10, 1.8 * len(keys), 0.16 * n_classes), 7.5 if pc else 3.8))
    gs = fig.add_gridspec(2 if pc else 1, len(keys), height_ratios=[1, 1.2] if pc else [1])
    colors = {"generated": "tab:blue", "real": "tab:gray"}
    for i, k in enumerate(keys):
        ax = fig.add_subplot(gs[0, i])
        for j, who in enumerate(("generated", "real")):
            m = results[who].get(k)
            if m is not None:
                ax.bar(j, m["mean"], yerr=m["ci"], color=colors[who], capsize=4)
        if all(results[who].get(k) is None for who in ("generated", "real")):
            # not applicable (one class, or transfer features): say so rather than draw a fake bar
            ax.text(0.5, 0.5, "n/a", transform=ax.transAxes, ha="center", va="center", fontsize=14,
                    color="0.45")
            ax.set_yticks([])
        ax.set_xticks([0, 1], ["gen", "real"])
        ax.set_xlim(-0.6, 1.6)
        ax.set_title(METRICS[k], fontsize=9)
        ax.tick_params(labelsize=8)
        ax.grid(axis="y", alpha=0.3)
    if pc:
        ax = fig.add_subplot(gs[1, :])
        x = np.arange(n_classes)
        for off, who in ((-0.2, "generated"), (0.2, "real")):
            vals = [np.nan if v is None else v for v in pc[who]]
            ax.bar(x + off, vals, 0.4, color=colors[who], label=who)
            for xi, v in zip(x, vals):  # tell "no data" (no test takes) apart from recall 0
                if np.isnan(v):
                    ax.text(xi + off, 0.02, "n/a", rotation=90, ha="center", va="bottom", fontsize=7,
                            color=colors[who])
        ax.set_xticks(x, pc["class_names"], rotation=45, ha="right", fontsize=8)
        ax.set(ylabel="recall", ylim=(0, 1.05))
        ax.set_title("per-class recognition accuracy", loc="left", fontsize=10)
        ax.legend(fontsize=8, ncol=2, loc="lower right", bbox_to_anchor=(1, 1))
        ax.grid(axis="y", alpha=0.3)
    p = results["protocol"]
    title = (f"generated vs real: {p['samples_per_class']} samples/class, {p['repeats']} repeats, "
             f"mean ± 95% CI")
    notes = []
    if str(results.get("features", "")).startswith("transfer"):
        notes.append(results["features"])
    if results.get("accuracy_note"):
        notes.append(f"accuracy {results['accuracy_note']}")
    if notes:
        title += "\n" + "; ".join(notes)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# loaders are looked up at call time so tests can swap them


def _load_sampler(path, use_ema=True, **smoothing):
    from actformer.sampling import load_sampler
    return load_sampler(path, use_ema=use_ema, **smoothing)


def _load_dataset(path):
    from actformer.data.dataset import load_dataset
    return load_dataset(path)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m actformer.evaluate",
                                description="FID / accuracy / diversity / multimodality of a generator")
    p.add_argument("--model", required=True, help="training checkpoint (.pt) or exported .onnx")
    p.add_argument("--data", required=True, help="dataset file")
    p.add_argument("--recognizer", required=True, help="recognizer weights from actformer.recognizer train")
    p.add_argument("--transfer", metavar="RECOGNIZER_DATASET",
                   help="transfer features: the recognizer is a single-person one trained on this OTHER "
                        "dataset file (checked by sha256), run on each person, max over persons; "
                        "accuracy n/a. For one-class multi-person data such as cmu-2p")
    p.add_argument("--out", help="results JSON")
    p.add_argument("--plot", help="results PNG")
    p.add_argument("--samples-per-class", type=int, default=EvalConfig.samples_per_class)
    p.add_argument("--repeats", type=int, default=EvalConfig.repeats)
    p.add_argument("--batch-size", type=int, default=EvalConfig.batch_size)
    p.add_argument("--stat-windows", type=int, default=EvalConfig.stat_windows,
                   help="real windows per split for the FID statistics")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-ema", action="store_true", help="a .pt checkpoint's trained generator instead of its EMA")
    p.add_argument("--smooth-root", type=float, default=0.0, metavar="SIGMA",
                   help="a .pt checkpoint: low-pass the root trajectory (Gaussian sigma, frames), as "
                        "export --smooth-root would bake into the ONNX graph")
    p.add_argument("--smooth-limbs", type=float, default=0.0, metavar="SIGMA",
                   help="a .pt checkpoint: the same for the limb directions")
    p.add_argument("--device", default="cpu", help="recognizer device")
    a = p.parse_args(argv)
    smoothing = {k: v for k, v in (("smooth_root", a.smooth_root), ("smooth_limbs", a.smooth_limbs)) if v}
    if smoothing and Path(a.model).suffix == ".onnx":
        p.error("--smooth-root/--smooth-limbs apply to .pt checkpoints; an exported .onnx has its filter in its graph")

    dataset = _load_dataset(a.data)
    rec_dataset = _load_dataset(a.transfer) if a.transfer else dataset
    # the stale check is against the data the recognizer was trained on: in transfer mode, its own
    recognizer = load_recognizer(a.recognizer, expected_sha256=rec_dataset.sha256, device=a.device)
    sampler = _load_sampler(a.model, use_ema=not a.no_ema, **smoothing)
    cfg = EvalConfig(samples_per_class=a.samples_per_class, repeats=a.repeats,
                     batch_size=a.batch_size, stat_windows=a.stat_windows, seed=a.seed)
    results = evaluate(sampler, dataset, recognizer, cfg, transfer=bool(a.transfer),
                       recognizer_dataset=rec_dataset.name if a.transfer else None)
    results["recognizer"]["path"] = str(a.recognizer)
    results["model"] = str(a.model)
    if smoothing:
        results["postprocess"] = smoothing
    print(format_table(results))
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(results, indent=1))
        print(f"wrote {a.out}")
    if a.plot:
        Path(a.plot).parent.mkdir(parents=True, exist_ok=True)
        plot_results(results, a.plot)
        print(f"wrote {a.plot}")
    return results


if __name__ == "__main__":
    main()
