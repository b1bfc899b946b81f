"""Evaluate a generator against real data with an ST-GCN recognizer (ACTOR / ActFormer metrics,
with references that mean what they say).

One protocol for every column. The classes are those with held-out takes (at least two held-out
and two training takes each; `--classes all` evaluates every class, and all-class numbers are
also reported as their own, separately labelled row). Every statistic uses `samples_per_class`
windows per class, real and generated alike, every window is grounded the same way (lowest foot
of the window at y = 0), and one recognizer scores them all. In each of `repeats` rounds:

  - the held-out takes of each class are split at random into two disjoint halves, X (the
    reference) and Y (the probe), and so are the training takes (X', Y'); within each half the
    takes are resampled with replacement (a bootstrap over takes), then windows are cropped;
  - generated samples are drawn with fresh noise.

Rows (generated | reference, each reference named for what it is):
  fid_heldout   generated vs held-out X  | held-out floor: held-out Y vs held-out X (real motion
                scored against real takes it does not contain; the headline's yardstick)
  fid_train     generated vs training X' | training floor: training Y' vs training X'
  fid_heldout_copy                         training Y' vs held-out X: what a generator that
                copied its training takes exactly would score on the headline (style shift)
  accuracy, diversity, multimodality, motion statistics
                generated                | windows of all held-out takes (bootstrapped over takes)
                and beside them (copy_of_training) the same rows on windows of all training takes:
                what a copy of the training takes would score, so that a gap the split itself
                makes (e.g. held-out couples standing closer than the training couples) shows
  edge_step_ratio  over 8 clips per class: the 95th percentile of the largest joint jump per
                frame in the first and last 3 steps / the same in the middles (real: ~1.0)
  edge_worst_ratio the worst such jump at the ends / the middles' 95th percentile (a maximum,
                so read it against the real windows' value, same count)
  edge_jump_share  the share of those clips whose worst end jump exceeds 1.5x the 95th
                percentile of the clip's own middle (the same test clip by clip; real: 0-5 %)
  ratio         generated / floor per round, for each FID
Intervals: the 2.5-97.5 percentile range of the per-round values, i.e. what a value varies by
when the noise, the crops AND the held-out / training takes are redrawn. They do not cover the
recognizer's own training randomness (one recognizer).

The recognizer must list the takes it was trained on, and none may be held-out (else refused).

Transfer features (--transfer RECOGNIZER_DATASET): a dataset with one class (cmu-2p) cannot train
a recognizer, so a single-person recognizer trained on ANOTHER dataset (e.g. bandai-1p) serves as a
per-person feature extractor: it runs on each person alone (each re-centred on its own root in x,
z) and its features are max-pooled over persons. Accuracy is then null; the features are blind to
where the persons stand relative to each other (partner_distance is reported separately).

    python -m actformer.evaluate --model CHECKPOINT_OR_ONNX --data DATASET --recognizer FILE \
        [--transfer RECOGNIZER_DATASET] [--out results.json] [--plot results.png] \
        [--samples-per-class 100] [--repeats 20] [--classes held-out|all] [--seed 0]
"""
import argparse
import json
import os
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from . import metrics
from .data.format import load_dataset
from .recognizer import ground, load_recognizer, make_feeder, sample_windows
from .sampling import load_sampler

PROTOCOL_VERSION = 2


@dataclass
class EvalConfig:
    samples_per_class: int = 100
    repeats: int = 20
    diversity_pairs: int = 200
    multimodality_pairs: int = 20
    batch_size: int = 100  # generator and recognizer batch
    classes: str = "held-out"  # held-out: classes with >= 2 held-out and >= 2 training takes | all
    edge_clips_per_class: int = 8
    seed: int = 0


# lower FID is better; accuracy higher; the rest should match the reference
METRICS = {
    "fid_heldout": "FID vs held-out takes",
    "fid_train": "FID vs training takes",
    "fid_agg_heldout": "FID agg. vs held-out",
    "fid_agg_train": "FID agg. vs training",
    "accuracy": "accuracy",
    "diversity": "diversity",
    "multimodality": "multimodality",
    "joint_speed": "joint speed (m/s)",
    "root_speed": "root speed (m/s)",
    "root_jitter": "root jitter (m/s²)",
    "partner_distance": "partner dist. (m)",
    "partner_facing": "partners facing",
    "edge_step_ratio": "clip-end jumps (p95)",
    "edge_worst_ratio": "clip-end worst jump",
    "edge_jump_share": "clips jumping at the ends",
}

REFERENCE_NAMES = {
    "fid_heldout": "held-out floor: held-out takes vs disjoint held-out takes",
    "fid_train": "training floor: training takes vs disjoint training takes",
    "fid_agg_heldout": "held-out floor (per-person features)",
    "fid_agg_train": "training floor (per-person features)",
    "fid_heldout_copy": "a copy of the training takes, scored vs held-out takes",
    "default": "real held-out takes",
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


class EmbeddingCache:
    """Features of real windows kept on disk between evaluations. Each round crops the same real
    windows for every model (the rounds are seeded), and scoring them is ~6/7 of a round's time,
    so a second model on the same protocol only pays for its own samples. Content-addressed: the
    key is a hash of the windows' bytes, the extractor's weights and this torch version, so an
    entry can only be the features of exactly those windows (a stale entry is never hit)."""

    def __init__(self, folder, extractor):
        import hashlib

        import torch
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        h = hashlib.sha256(f"{type(extractor).__name__} torch {torch.__version__}".encode())
        nets = getattr(getattr(extractor, "recognizer", extractor), "nets", None)
        if not nets:  # keyed on the type alone, another extractor's features could be served
            raise TypeError(f"{type(extractor).__name__}: the cache needs an extractor with recognizer nets to key on")
        for name in sorted(nets):
            for key, value in nets[name].state_dict().items():
                h.update(f"{name}.{key}".encode())
                h.update(value.detach().cpu().contiguous().numpy().tobytes())
        self.fingerprint = h.hexdigest()
        self.extractor, self.hits, self.misses = extractor, 0, 0

    def embed(self, joints, batch_size=256):
        import hashlib
        import zipfile
        joints = np.ascontiguousarray(joints, np.float32)
        key = hashlib.sha256(f"{self.fingerprint} {joints.shape}".encode() + joints.tobytes()).hexdigest()
        path = self.folder / f"{key}.npz"
        if path.exists():
            try:
                with np.load(path) as z:
                    out = {k: z[k] for k in z.files}
                self.hits += 1
                return out
            except (OSError, ValueError, EOFError, zipfile.BadZipFile):
                pass  # a truncated entry (an evaluation killed mid-write): compute it again
        out = self.extractor.embed(joints, batch_size)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, **out)
        tmp.replace(path)
        self.misses += 1
        return out


def default_cache_dir():
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "actformer" / "eval-cache"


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


def protocol_classes(feeders, num_classes, rule):
    """Class ids the protocol scores: with >= 2 held-out and >= 2 training takes (two disjoint
    halves each), or (`all`) every class with >= 2 training takes, scored against training takes
    only (the training floor needs two halves; the all-class row covers single-take classes)."""
    def counts(f):
        return np.bincount(f.labels, minlength=num_classes) if f is not None else np.zeros(num_classes, int)
    train, test = counts(feeders["train"]), counts(feeders["test"])
    if rule == "all":
        return np.flatnonzero(train >= 2)
    if rule != "held-out":
        raise ValueError(f"classes must be held-out|all, got {rule!r}")
    keep = np.flatnonzero((train >= 2) & (test >= 2))
    if len(keep) == 0:
        raise ValueError("no class has two held-out and two training takes, so there is no held-out floor; "
                         "use --classes all (generated vs training takes only)")
    return keep


def split_takes(feeder, classes, rng):
    """Per class, a random partition of the feeder's takes into disjoint halves X (reference,
    the larger on odd counts) and Y (probe), each resampled with replacement: {class: take indices}."""
    x, y = {}, {}
    for c in classes:
        idx = rng.permutation(np.flatnonzero(feeder.labels == c))
        if len(idx) < 2:
            raise ValueError(f"class {c} has {len(idx)} take(s) in the {feeder.split} split; two halves need 2")
        half = (len(idx) + 1) // 2
        x[c] = rng.choice(idx[:half], size=half, replace=True)
        y[c] = rng.choice(idx[half:], size=len(idx) - half, replace=True)
    return x, y


def windows(feeder, takes_by_class, per_class, rng):
    """`per_class` grounded windows of each class, cropped from the given (resampled) takes."""
    xs, ys = [], []
    for c, takes in takes_by_class.items():
        x, y = sample_windows(feeder, per_class, rng, takes=takes)
        xs.append(x)
        ys.append(y)
    return np.concatenate(xs), np.concatenate(ys)  # sample_windows grounds each window


def check_recognizer_unseen(recognizer, dataset):
    """A recognizer that saw held-out takes would flatter whatever resembles them: refuse it."""
    seen = recognizer.meta.get("train_takes")
    if seen is None:
        raise ValueError("the recognizer does not list the takes it was trained on, so it cannot be shown "
                         "to be blind to the held-out takes; retrain it (python -m actformer.recognizer train)")
    held_out = {t.name for t in dataset.takes if t.split == "test"}
    overlap = sorted(held_out & set(seen))
    if overlap:
        raise ValueError(f"the recognizer was trained on {len(overlap)} held-out take(s) ({overlap[:3]}...): "
                         "its scores would favour them; train it on the training split only")


def fids(emb_a, emb_b):
    """FID of two embedded sets, on the plain features and (own multi-person recognizer) the
    per-person aggregate features."""
    out = {"": metrics.fid(emb_a["features"], emb_b["features"])}
    if "features_agg" in emb_a:
        out["agg_"] = metrics.fid(emb_a["features_agg"], emb_b["features_agg"])
    return out


def accuracy(emb, labels, num_classes):
    if "logits" not in emb or num_classes < 2:
        return None, np.full(num_classes, np.nan)  # one class: trivially 1; foreign recognizer
    recall = metrics.per_class_recall(emb["logits"].argmax(1), labels, num_classes)
    return float(np.nanmean(recall)), recall


def first_per_class(labels, k):
    return np.concatenate([np.flatnonzero(labels == c)[:k] for c in np.unique(labels)])


def summarise(rows):
    """{metric: {"mean", "lo", "hi", "values"}} over rounds (lo, hi: 2.5 / 97.5 percentiles)."""
    out = {}
    keys = dict.fromkeys(k for r in rows for k in r)
    for k in keys:
        vals = [r.get(k) for r in rows]
        if all(v is None for v in vals):
            out[k] = None  # not applicable
            continue
        v = np.asarray([x for x in vals if x is not None and np.isfinite(x)], np.float64)
        if len(v) == 0:
            out[k] = None
            continue
        lo, hi = np.percentile(v, [2.5, 97.5])
        out[k] = {"mean": float(v.mean()), "lo": float(lo), "hi": float(hi), "values": [float(x) for x in v]}
    return out


def evaluate(sampler, dataset, recognizer, cfg=None, progress=True, transfer=False, recognizer_dataset=None,
             cache_dir=None):
    """Run the protocol; returns the results dict (what --out writes). With `transfer`, `recognizer`
    is a single-person recognizer of another dataset (named `recognizer_dataset`) used as a
    per-person feature extractor (TransferFeatures); accuracy is then null. With `cache_dir`, the
    real windows' features are kept there (EmbeddingCache): same results, faster the next time."""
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
        check_recognizer_unseen(recognizer, dataset)
        extractor = recognizer
    frames = sampler.frames
    if frames != recognizer.frames:
        raise ValueError(f"model makes {frames} frames, the recognizer was trained on {recognizer.frames}")
    C, S = len(dataset.class_names), cfg.samples_per_class
    feeders = {s: make_feeder(dataset, s, frames) for s in ("train", "test")}
    if feeders["train"] is None:
        raise ValueError(f"dataset has no labelled training takes of >= {frames} frames")
    classes = protocol_classes(feeders, C, cfg.classes)
    held_out = cfg.classes == "held-out"
    all_classes = np.flatnonzero(np.bincount(feeders["train"].labels, minlength=C) > 0)
    emb = lambda j: extractor.embed(j, cfg.batch_size)
    cache = EmbeddingCache(cache_dir, extractor) if cache_dir else None
    emb_real = (lambda j: cache.embed(j, cfg.batch_size)) if cache else emb

    rows = {"generated": [], "real": [], "copy": [], "ratio": [], "all_generated": [], "all_train": []}
    recalls = {"generated": [], "real": []}
    bar = tqdm(total=cfg.repeats, desc="evaluation rounds", disable=not progress, dynamic_ncols=True)
    for r in range(cfg.repeats):
        rr = np.random.default_rng([cfg.seed, r + 1])  # each round reproducible on its own
        class_ids = np.repeat(all_classes, S)
        gen_all = ground(generate(sampler, class_ids, rr, cfg.batch_size))
        in_protocol = np.isin(class_ids, classes)
        gen, gen_labels = gen_all[in_protocol], class_ids[in_protocol]
        e_gen_all = emb(gen_all)
        e_gen = {k: v[in_protocol] for k, v in e_gen_all.items()}

        tx, ty = split_takes(feeders["train"], classes, rr)
        train_x, _ = windows(feeders["train"], tx, S, rr)
        train_y, _ = windows(feeders["train"], ty, S, rr)
        e_tx, e_ty = emb_real(train_x), emb_real(train_y)
        if held_out:
            hx, hy = split_takes(feeders["test"], classes, rr)
            held_x, _ = windows(feeders["test"], hx, S, rr)
            held_y, _ = windows(feeders["test"], hy, S, rr)
            e_hx, e_hy = emb_real(held_x), emb_real(held_y)
        # the real column of the non-FID rows: all of the split's takes (bootstrapped), so that
        # variety across takes counts as it does for generated samples (a half has one take a class)
        split = feeders["test"] if held_out else feeders["train"]
        everything = {c: rr.choice(np.flatnonzero(split.labels == c), size=int((split.labels == c).sum()), replace=True)
                      for c in classes}
        probe, probe_labels = windows(split, everything, S, rr)
        e_probe = emb_real(probe)
        if held_out:  # the same rows on the training takes (own stream: the other rows' draws stay put)
            rc = np.random.default_rng([cfg.seed, r + 1, 1])
            tr = feeders["train"]
            every_train = {c: rc.choice(np.flatnonzero(tr.labels == c), size=int((tr.labels == c).sum()), replace=True)
                           for c in classes}
            train_probe, train_probe_labels = windows(tr, every_train, S, rc)
            e_train_probe = emb_real(train_probe)

        g, real, copy, ratio = {}, {}, {}, {}
        for prefix, v in fids(e_gen, e_tx).items():
            g[f"fid_{prefix}train"] = v
        for prefix, v in fids(e_ty, e_tx).items():
            real[f"fid_{prefix}train"] = v
        if held_out:
            for prefix, v in fids(e_gen, e_hx).items():
                g[f"fid_{prefix}heldout"] = v
            for prefix, v in fids(e_hy, e_hx).items():
                real[f"fid_{prefix}heldout"] = v
            copy["fid_heldout"] = fids(e_ty, e_hx)[""]
        for k in g:
            if k.startswith("fid"):
                ratio[k] = g[k] / max(real[k], 1e-12)
        sets = [("generated", g, e_gen, gen_labels, gen), ("real", real, e_probe, probe_labels, probe)]
        if held_out:
            sets.append(("copy", copy, e_train_probe, train_probe_labels, train_probe))
        for who, d, e, labels, joints in sets:
            d["accuracy"], rec = accuracy(e, labels, C)
            if who != "copy":
                recalls[who].append(rec)
            d["diversity"] = metrics.diversity(e["features"], rr, cfg.diversity_pairs)
            d["multimodality"] = metrics.multimodality(e["features"], labels, rr, cfg.multimodality_pairs)
            d.update(metrics.motion_statistics(joints, dataset.fps))
            clips = joints[first_per_class(labels, cfg.edge_clips_per_class)]
            d["edge_step_ratio"] = metrics.edge_step_ratio(clips)
            d["edge_worst_ratio"] = metrics.edge_worst_ratio(clips)
            d["edge_jump_share"] = metrics.edge_jump_share(clips)
        rows["generated"].append(g)
        rows["real"].append(real)
        rows["copy"].append(copy)
        rows["ratio"].append(ratio)

        # every class the training split has, generated vs all training takes (labelled apart)
        train_all, train_all_labels = windows(feeders["train"], {c: np.flatnonzero(feeders["train"].labels == c)
                                                                 for c in all_classes}, S, rr)
        e_train_all = emb_real(train_all)
        acc_all, _ = accuracy(e_gen_all, class_ids, C)
        rows["all_generated"].append({"fid_train": fids(e_gen_all, e_train_all)[""], "accuracy": acc_all,
                                      "diversity": metrics.diversity(e_gen_all["features"], rr, cfg.diversity_pairs),
                                      "multimodality": metrics.multimodality(e_gen_all["features"], class_ids, rr,
                                                                             cfg.multimodality_pairs)})
        rows["all_train"].append({"diversity": metrics.diversity(e_train_all["features"], rr, cfg.diversity_pairs),
                                  "multimodality": metrics.multimodality(e_train_all["features"], train_all_labels,
                                                                         rr, cfg.multimodality_pairs)})
        bar.update(1)
        head = rows["generated"][-1].get("fid_heldout", rows["generated"][-1]["fid_train"])
        bar.set_postfix(fid=f"{head:.2f}")
    bar.close()
    if cache and progress:
        print(f"[evaluate] real windows' features: {cache.hits} sets from {cache.folder}, {cache.misses} scored",
              file=sys.stderr)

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
        features = ("ST-GCN trained on this dataset's training takes (all persons on channels; 'agg': "
                    "per-person, max over persons)" if dataset.persons > 1 else
                    "ST-GCN trained on this dataset's training takes")
        rec_info = {"mode": "own", "dataset_sha256": recognizer.dataset_sha256}
    names = [dataset.class_names[c] for c in classes]
    n_windows = S * len(classes)
    return {
        "protocol": {**asdict(cfg), "version": PROTOCOL_VERSION, "frames": frames,
                     "class_ids": [int(c) for c in classes], "class_names": names,
                     "class_rule": ("classes with >= 2 held-out and >= 2 training takes" if held_out
                                    else "every class with >= 2 training takes (no held-out floor)"),
                     "windows": {"generated": n_windows, "real_probe": n_windows, "reference": n_windows,
                                 "real_other_rows": n_windows,
                                 "all_classes_generated": S * len(all_classes)},
                     "grounding": "lowest foot of each window at y = 0, generated and real alike",
                     "interval": "2.5-97.5 percentile of the per-round values; each round redraws the "
                                 "generator noise, the crops, the random halves of the held-out and training "
                                 "takes and a bootstrap of the takes within each half (not the recognizer)",
                     "noise": "i.i.d. N(0,1) from numpy default_rng([seed, round])"},
        "generated": summarise(rows["generated"]),
        "real": summarise(rows["real"]),
        "reference_names": {k: REFERENCE_NAMES.get(k, REFERENCE_NAMES["default"]) for k in METRICS},
        "copy_of_training": summarise(rows["copy"]),
        "ratio": summarise(rows["ratio"]),
        "all_classes": {"class_names": [dataset.class_names[c] for c in all_classes],
                        "note": "every class, generated vs all training takes (some classes have no held-out "
                                "takes); a separate row, not comparable with the protocol's columns",
                        "generated": summarise(rows["all_generated"]),
                        "training_takes": summarise(rows["all_train"])},
        "per_class_accuracy": None if accuracy_na else {
            "class_names": list(dataset.class_names),
            "generated": class_means(recalls["generated"]),
            "real": class_means(recalls["real"])},
        "accuracy_note": accuracy_na,
        "features": features,
        "dataset": {"sha256": dataset.sha256, "persons": dataset.persons, "classes": C,
                    "takes": {s: (len(f.takes) if f is not None else 0) for s, f in feeders.items()}},
        "recognizer": {**rec_info, "variants": list(recognizer.nets),
                       "feature_dim": recognizer.nets["concat"].config.feature_dim,
                       "selected": recognizer.meta.get("selected"),
                       "test_accuracy": recognizer.meta.get("final_test_acc")},
    }


def cell(m, digits=3):
    if m is None:
        return "n/a"
    return f"{m['mean']:.{digits}f} [{m['lo']:.{digits}f}, {m['hi']:.{digits}f}]"


def format_table(results):
    lines = [f"{'metric':<22} {'generated':>26} {'reference':>26} {'ratio':>8}  reference is"]
    for k, name in METRICS.items():
        if k not in results["generated"]:
            continue
        g, r = results["generated"][k], results["real"].get(k)
        ratio = results["ratio"].get(k)
        line = (f"{name:<22} {cell(g):>26} {cell(r):>26} {ratio['mean'] if ratio else float('nan'):>8.2f}  "
                f"{results['reference_names'][k]}")
        train = results.get("copy_of_training", {}).get(k)
        if train and k != "fid_heldout":
            line += f"; training takes {cell(train)}"
        lines.append(line)
    copy = results.get("copy_of_training", {}).get("fid_heldout")
    if copy:
        lines.append(f"{'copy of training':<22} {'':>26} {cell(copy):>26} {'':>8}  {REFERENCE_NAMES['fid_heldout_copy']}")
    a = results["all_classes"]
    lines.append(f"all {len(a['class_names'])} classes vs training takes: FID {cell(a['generated']['fid_train'])}, "
                 f"accuracy {cell(a['generated']['accuracy'])}, diversity {cell(a['generated']['diversity'])} "
                 f"(training takes {cell(a['training_takes']['diversity'])})")
    p = results["protocol"]
    lines.append(f"classes: {', '.join(p['class_names'])} ({p['class_rule']}); {p['samples_per_class']} windows per "
                 f"class in every set; intervals: {p['interval']}")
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
    fig = plt.figure(figsize=(max(10, 1.6 * len(keys), 0.16 * n_classes), 7.5 if pc else 3.8))
    gs = fig.add_gridspec(2 if pc else 1, len(keys), height_ratios=[1, 1.2] if pc else [1])
    colors = {"generated": "tab:blue", "real": "tab:gray"}
    for i, k in enumerate(keys):
        ax = fig.add_subplot(gs[0, i])
        for j, who in enumerate(("generated", "real")):
            m = results[who].get(k)
            if m is not None:
                ax.bar(j, m["mean"], yerr=[[m["mean"] - m["lo"]], [m["hi"] - m["mean"]]], color=colors[who], capsize=4)
        if all(results[who].get(k) is None for who in ("generated", "real")):
            ax.text(0.5, 0.5, "n/a", transform=ax.transAxes, ha="center", va="center", fontsize=14, color="0.45")
            ax.set_yticks([])
        ref = "floor" if k.startswith("fid") else "real"
        ax.set_xticks([0, 1], ["gen", ref])
        ax.set_xlim(-0.6, 1.6)
        ax.set_title(METRICS[k], fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(axis="y", alpha=0.3)
    if pc:
        ax = fig.add_subplot(gs[1, :])
        x = np.arange(n_classes)
        for off, who, label in ((-0.2, "generated", "generated"), (0.2, "real", "real held-out takes")):
            vals = [np.nan if v is None else v for v in pc[who]]
            ax.bar(x + off, vals, 0.4, color=colors[who], label=label)
            for xi, v in zip(x, vals):  # tell "not in the protocol" apart from recall 0
                if np.isnan(v):
                    ax.text(xi + off, 0.02, "n/a", rotation=90, ha="center", va="bottom", fontsize=7, color=colors[who])
        ax.set_xticks(x, pc["class_names"], rotation=45, ha="right", fontsize=8)
        ax.set(ylabel="recall", ylim=(0, 1.05))
        ax.set_title("per-class recognition accuracy (protocol classes)", loc="left", fontsize=10)
        ax.legend(fontsize=8, ncol=2, loc="lower right", bbox_to_anchor=(1, 1))
        ax.grid(axis="y", alpha=0.3)
    p = results["protocol"]
    title = (f"generated vs real, {len(p['class_names'])} classes with held-out takes: {p['samples_per_class']} windows "
             f"per class, {p['repeats']} rounds, bars: 2.5-97.5 percentile over rounds (noise, crops, takes)\n"
             f"FID references are floors: real takes vs disjoint real takes")
    notes = []
    if str(results.get("features", "")).startswith("transfer"):
        notes.append(results["features"])
    if results.get("accuracy_note"):
        notes.append(f"accuracy {results['accuracy_note']}")
    if notes:
        title += "\n" + "; ".join(notes)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# loaders are looked up at call time so tests can swap them


def load_references(data, recognizer, transfer=None, device="cpu"):
    """(dataset, recognizer, the recognizer's own dataset) for the CLIs. The stale check is against
    the data the recognizer was trained on: in transfer mode, the other dataset's."""
    dataset = load_dataset(data)
    rec_dataset = load_dataset(transfer) if transfer else dataset
    return dataset, load_recognizer(recognizer, expected_sha256=rec_dataset.sha256, device=device), rec_dataset


def _load_sampler(path, use_ema=True, **smoothing):
    return load_sampler(path, use_ema=use_ema, **smoothing)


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
    p.add_argument("--classes", choices=["held-out", "all"], default=EvalConfig.classes,
                   help="held-out: the classes with held-out takes (two or more, and two training takes), "
                        "scored against held-out floors; all: every class, against training takes only")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-ema", action="store_true", help="a .pt checkpoint's trained generator instead of its EMA")
    p.add_argument("--smooth-root", type=float, default=0.0, metavar="SIGMA",
                   help="a .pt checkpoint: low-pass the root trajectory (Gaussian sigma, frames), as "
                        "export --smooth-root would bake into the ONNX graph")
    p.add_argument("--smooth-limbs", type=float, default=0.0, metavar="SIGMA",
                   help="a .pt checkpoint: the same for the limb directions")
    p.add_argument("--device", default="cpu", help="recognizer device")
    p.add_argument("--cache-dir", default=str(default_cache_dir()),
                   help="where the real windows' features are kept between evaluations (same results; "
                        "~40 MB a round)")
    p.add_argument("--no-cache", action="store_true", help="score the real windows again, keep nothing")
    a = p.parse_args(argv)
    smoothing = {k: v for k, v in (("smooth_root", a.smooth_root), ("smooth_limbs", a.smooth_limbs)) if v}
    if smoothing and Path(a.model).suffix == ".onnx":
        p.error("--smooth-root/--smooth-limbs apply to .pt checkpoints; an exported .onnx has its filter in its graph")

    dataset, recognizer, rec_dataset = load_references(a.data, a.recognizer, a.transfer, device=a.device)
    sampler = _load_sampler(a.model, use_ema=not a.no_ema, **smoothing)
    cfg = EvalConfig(samples_per_class=a.samples_per_class, repeats=a.repeats,
                     batch_size=a.batch_size, classes=a.classes, seed=a.seed)
    results = evaluate(sampler, dataset, recognizer, cfg, transfer=bool(a.transfer),
                       recognizer_dataset=rec_dataset.name if a.transfer else None,
                       cache_dir=None if a.no_cache else a.cache_dir)
    results["recognizer"]["path"] = str(a.recognizer)
    results["model"] = str(a.model)
    # which training step was scored (from the checkpoint, or the ONNX file's metadata)
    results["model_step"] = sampler.meta.get("training", {}).get("steps")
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
