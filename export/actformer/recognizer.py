"""ST-GCN action recognizer (Yan et al., AAAI 2018) for evaluating generated motion.

Its penultimate features (after global pooling) feed FID, diversity and multimodality; its
predictions give the recognition accuracy. One recognizer is trained per dataset on the real
training split and is tied to that dataset by sha256, so a stale one is refused.

Input is joint positions (N, P, T, 25, 3) in metres. Multi-person data gets two variants:
  "concat" - all persons' coordinates stacked on channels (C = 3P, one graph stream). This is the
             main recognizer: accuracy and FID.
  "person" - the same ST-GCN applied to each person with shared weights (C = 3, M = P as in
             ST-GCN's person dimension), features max-pooled over persons. It gives the
             "aggregate" FID the paper reports. Max rather than ST-GCN's mean, so an idle partner
             cannot wash out the actor.
Single-person data trains only "concat" (both variants would be the same network).

Training windows come from the GAN's Feeder (actformer.data.feeder: random crops, takes weighted by
their length, roots re-centred), so the recognizer sees exactly what the generator learns from.

    python -m actformer.recognizer train --data DATASET.npz --out FILE.pt [--epochs N] [--width W]
"""
import argparse
import copy
import csv
import json
import math
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from .data.feeder import Feeder
from .data.format import load_dataset
from .graph import adjacency, hop_distance
from .skeleton import EDGES, FOOT_JOINTS, NUM_JOINTS, fk

# --------------------------------------------------------------------------------------------
# Graph: NTU-25 with the spatial partition strategy


def spatial_adjacency(center=20, num_nodes=NUM_JOINTS, edges=EDGES):
    """(3, V, V) partitions of each joint's 1-hop neighbourhood: root (itself), centripetal
    (neighbour nearer the centre joint), centrifugal (neighbour farther), column-normalised by
    degree (A D^-1) as in the reference code. Unlike that code, the distance to the centre is the
    full graph distance: its max_hop=1 truncation makes most joints 'inf' from the centre and
    folds them into one subset."""
    dist = hop_distance(adjacency(num_nodes, edges))
    hop1 = dist <= 1
    norm = hop1 / hop1.sum(axis=0, keepdims=True)
    depth = dist[:, center]  # distance of each joint to the centre
    root = np.where(dist == 0, norm, 0.0)
    # entry [j, i]: message from neighbour j into joint i
    centripetal = np.where((dist == 1) & (depth[:, None] < depth[None, :]), norm, 0.0)
    centrifugal = np.where((dist == 1) & (depth[:, None] > depth[None, :]), norm, 0.0)
    return np.stack([root, centripetal, centrifugal]).astype(np.float32)


# --------------------------------------------------------------------------------------------
# Model


@dataclass
class RecognizerConfig:
    num_classes: int = 13
    persons: int = 1
    mode: str = "concat"  # "concat" (C = 3P) or "person" (shared per-person net, max over persons)
    width: int = 64  # channels of the first stage; the paper's stack is 64..256
    stages: tuple = (1, 1, 1, 1, 2, 2, 2, 4, 4, 4)  # channel multipliers of the 10 ST-GCN blocks
    strides: tuple = (1, 1, 1, 1, 2, 1, 1, 2, 1, 1)  # temporal strides (2 at the first 128 and 256)
    temporal_kernel: int = 9
    center: int = 20  # SpineShoulder, as in the original NTU config (21 - 1)
    dropout: float = 0.5  # ST-GCN's NTU setting

    @property
    def feature_dim(self):
        return self.width * self.stages[-1]

    @property
    def in_channels(self):
        return 3 * self.persons if self.mode == "concat" else 3

    @property
    def streams(self):  # M, ST-GCN's person dimension
        return 1 if self.mode == "concat" else self.persons


class STGCNBlock(nn.Module):
    """Spatial graph conv (K partitions) -> temporal conv, with a residual path."""

    def __init__(self, cin, cout, partitions, kernel, stride, dropout, residual=True):
        super().__init__()
        self.partitions = partitions
        self.gcn = nn.Conv2d(cin, cout * partitions, 1)
        self.tcn = nn.Sequential(
            nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True),
            nn.Conv2d(cout, cout, (kernel, 1), (stride, 1), ((kernel - 1) // 2, 0)),
            nn.BatchNorm2d(cout),
            nn.Dropout(dropout, inplace=True),
        )
        if not residual:
            self.residual = None
        elif cin == cout and stride == 1:
            self.residual = nn.Identity()
        else:
            self.residual = nn.Sequential(nn.Conv2d(cin, cout, 1, (stride, 1)), nn.BatchNorm2d(cout))

    def forward(self, x, A):  # x (N, C, T, V), A (K, V, V)
        n, _, t, v = x.shape
        y = self.gcn(x).view(n, self.partitions, -1, t, v)
        # einsum("nkctv,kvw->nctw") as one GEMM over (partition, joint): faster on CPU
        y = y.permute(0, 2, 3, 1, 4).reshape(n, -1, t, self.partitions * v) @ A.reshape(-1, v)
        y = self.tcn(y)
        if self.residual is not None:
            y = y + self.residual(x)
        return F.relu(y)


class STGCN(nn.Module):
    def __init__(self, config: RecognizerConfig):
        super().__init__()
        self.config = c = config
        assert c.mode in ("concat", "person"), c.mode
        assert len(c.stages) == len(c.strides)
        self.register_buffer("A", torch.from_numpy(spatial_adjacency(c.center)))
        K, V = self.A.shape[:2]
        # data BN normalises every (person, joint, coordinate) channel over batch and time
        self.data_bn = nn.BatchNorm1d(c.streams * V * c.in_channels)
        chans = [c.in_channels] + [c.width * m for m in c.stages]
        self.blocks = nn.ModuleList(
            STGCNBlock(chans[i], chans[i + 1], K, c.temporal_kernel, s,
                       0.0 if i == 0 else c.dropout, residual=i > 0)
            for i, s in enumerate(c.strides))
        self.edge_importance = nn.ParameterList(nn.Parameter(torch.ones(K, V, V)) for _ in self.blocks)
        self.head = nn.Linear(c.feature_dim, c.num_classes)

    def to_streams(self, joints):
        """(N, P, T, V, 3) -> (N, C, T, V, M) for this variant."""
        n, p, t, v, _ = joints.shape
        if self.config.mode == "concat":
            return joints.permute(0, 1, 4, 2, 3).reshape(n, p * 3, t, v, 1)
        return joints.permute(0, 4, 2, 3, 1)

    def forward(self, joints):
        """joints (N, P, T, V, 3) prepared positions -> (logits (N, classes), features (N, D))."""
        x = self.to_streams(joints)
        n, c, t, v, m = x.shape
        x = x.permute(0, 4, 3, 1, 2).reshape(n, m * v * c, t)
        x = self.data_bn(x)
        x = x.view(n, m, v, c, t).permute(0, 1, 3, 4, 2).reshape(n * m, c, t, v)
        for block, importance in zip(self.blocks, self.edge_importance):
            x = block(x, self.A * importance)
        feats = x.mean(dim=(2, 3)).view(n, m, -1).amax(dim=1)  # global pool, then max over persons
        return self.head(feats), feats


# --------------------------------------------------------------------------------------------
# Real windows: the training Feeder's random crops, as joint positions


def recentre(joints):
    """Shift x, z so the mean root over frames and persons is at the origin (the Feeder's
    convention); keeps the persons' relative placement. joints (N, P, T, 25, 3)."""
    joints = np.array(joints, np.float32)
    centre = joints[:, :, :, 0, :].mean(axis=(1, 2))  # (N, 3)
    joints[..., 0] -= centre[:, None, None, None, 0]
    joints[..., 2] -= centre[:, None, None, None, 2]
    return joints


def ground(joints):
    """Lowest foot of each window (all persons, all frames) at y = 0, numpy or torch
    (N, P, T, 25, 3). The exported graph places every generated sample so; real windows (for
    training the recognizer and for every evaluation) are placed the same way."""
    if isinstance(joints, torch.Tensor):
        floor = joints[..., FOOT_JOINTS, 1].amin(dim=(1, 2, 3))
        return joints - torch.stack([torch.zeros_like(floor), floor, torch.zeros_like(floor)], -1)[:, None, None, None]
    j = np.array(joints, np.float32)
    j[..., 1] -= j[..., FOOT_JOINTS, 1].min(axis=(1, 2, 3))[:, None, None, None]
    return j


def make_feeder(dataset, split, frames=60, names=None):
    """The GAN's Feeder on `split` (labelled takes with >= frames frames, optionally only those
    named), or None if it has none."""
    try:
        return Feeder(dataset, split=split, frames=frames, names=names)
    except ValueError:
        return None


def validation_takes(train_feeder, fraction, seed=0):
    """Names of the training takes set aside to choose the recognizer's epoch: per class with at
    least 3 of the feeder's takes, round(fraction * n) of them (at least one), at random."""
    rng = np.random.default_rng(seed)
    usable = train_feeder.takes
    out = []
    for c in sorted({t.label for t in usable}):
        names = sorted(t.name for t in usable if t.label == c)
        if len(names) >= 3 and fraction > 0:
            k = max(1, round(fraction * len(names)))
            out += [names[i] for i in sorted(rng.choice(len(names), size=k, replace=False))]
    return sorted(out)


def feeder_to_joints(x, persons, lengths):
    """Feeder layout (B, P*3, 25, T) canonical -> joint positions (B, P, T, 25, 3), numpy or torch."""
    b, _, v, t = x.shape
    m = x.reshape(b, persons, 3, v, t)
    m = m.permute(0, 1, 4, 3, 2) if isinstance(m, torch.Tensor) else m.transpose(0, 1, 4, 3, 2)
    return fk(m, lengths)


def sample_windows(feeder, n, rng, takes=None):
    """`n` random crops drawn as the Feeder draws them (a take weighs by its number of start
    frames), optionally only from the take indices `takes` -> grounded joints (n, P, T, 25, 3),
    labels (n,)."""
    idx = np.arange(len(feeder.takes)) if takes is None else np.asarray(takes)
    k = rng.choice(idx, size=n, p=feeder.starts[idx] / feeder.starts[idx].sum())
    starts = (rng.random(n) * feeder.starts[k]).astype(np.int64)
    xs, ys = zip(*(feeder.crop(int(a), int(b)) for a, b in zip(k, starts)))
    joints = feeder_to_joints(np.stack(xs), feeder.persons, feeder.dataset.limb_lengths)
    return ground(joints), np.array(ys, np.int64)


# --------------------------------------------------------------------------------------------
# The trained recognizer: one or two variants tied to a dataset hash


class StaleRecognizerError(ValueError):
    pass


class Recognizer:
    def __init__(self, nets, dataset_sha256, class_names, frames, meta=None):
        self.nets = nets  # {"concat": STGCN, optionally "person": STGCN}
        self.dataset_sha256 = dataset_sha256
        self.class_names = list(class_names)
        self.frames = frames
        self.meta = meta or {}
        for net in nets.values():
            net.eval()

    @property
    def num_classes(self):
        return len(self.class_names)

    @property
    def persons(self):
        return self.nets["concat"].config.persons

    @property
    def device(self):
        return self.nets["concat"].A.device

    @torch.no_grad()
    def embed(self, joints, batch_size=256):
        """joints (N, P, T, 25, 3) metres -> {"features": (N, D), "logits": (N, C)} and, with two
        persons or more, "features_agg": (N, D) of the per-person variant. float64 numpy."""
        joints = np.asarray(joints, np.float32)
        assert joints.ndim == 5 and joints.shape[1] == self.persons, joints.shape
        joints = recentre(joints)
        out = {k: [] for k in ("features", "logits", "features_agg")}
        for i in range(0, len(joints), batch_size):
            x = torch.from_numpy(joints[i:i + batch_size]).to(self.device)
            logits, feats = self.nets["concat"](x)
            out["logits"].append(logits.double().cpu().numpy())
            out["features"].append(feats.double().cpu().numpy())
            if "person" in self.nets:
                out["features_agg"].append(self.nets["person"](x)[1].double().cpu().numpy())
        d = self.nets["concat"].config.feature_dim
        res = {k: np.concatenate(v) if v else np.zeros((0, d)) for k, v in out.items()}
        res["logits"] = res["logits"].reshape(len(joints), -1)
        if "person" not in self.nets:
            del res["features_agg"]
        return res

    def predict(self, joints, batch_size=256):
        return self.embed(joints, batch_size)["logits"].argmax(axis=1)

    def save(self, path):
        torch.save({
            "kind": "actformer-recognizer",
            "dataset_sha256": self.dataset_sha256,
            "class_names": self.class_names,
            "frames": self.frames,
            "configs": {k: asdict(n.config) for k, n in self.nets.items()},
            "state_dicts": {k: n.state_dict() for k, n in self.nets.items()},
            "meta": self.meta,
        }, path)


def load_recognizer(path, expected_sha256=None, device="cpu"):
    """Load a saved recognizer; with expected_sha256 (the dataset's), refuse a stale one."""
    ckpt = torch.load(path, map_location=device, weights_only=False)  # our own file: dicts, lists
    if ckpt.get("kind") != "actformer-recognizer":
        raise ValueError(f"{path} is not an ActFormer recognizer checkpoint")
    if expected_sha256 is not None and ckpt["dataset_sha256"] != expected_sha256:
        raise StaleRecognizerError(
            f"recognizer {path} was trained on a dataset with sha256 {ckpt['dataset_sha256'][:16]}..., "
            f"but this dataset has sha256 {expected_sha256[:16]}...; the dataset changed, so its "
            f"features and FID would be meaningless. Retrain it: "
            f"python -m actformer.recognizer train --data DATASET --out {path}")
    nets = {}
    for k, cfg in ckpt["configs"].items():
        cfg = {**cfg, "stages": tuple(cfg["stages"]), "strides": tuple(cfg["strides"])}
        net = STGCN(RecognizerConfig(**cfg)).to(device)
        net.load_state_dict(ckpt["state_dicts"][k])
        nets[k] = net
    return Recognizer(nets, ckpt["dataset_sha256"], ckpt["class_names"], ckpt["frames"], ckpt.get("meta"))


# --------------------------------------------------------------------------------------------
# Training


@dataclass
class RecognizerTrainConfig:
    epochs: int = 80
    batch_size: int = 64
    lr: float = 0.1
    momentum: float = 0.9
    weight_decay: float = 1e-4
    milestones: tuple = (0.125, 0.625)  # fractions of the epochs: 10 and 50 of 80, x0.1 each
    frames: int = 60
    seed: int = 0
    device: str = "auto"
    calibration_windows: int = 512  # training windows for the BatchNorm statistics (precise BN)
    aggregate: bool = True  # also train the per-person ("person") variant when persons > 1
    # The epoch is chosen on validation takes carved from the training split (never on held-out
    # takes): per class with >= 3 training takes, this fraction of them (at least one).
    val_fraction: float = 0.15
    model: dict = field(default_factory=dict)  # RecognizerConfig overrides (width, stages, ...)


def _device(name):
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return name


@torch.no_grad()
def _accuracy(net, joints, labels, batch_size, device):
    """Mean per-class recall on (joints, labels)."""
    if len(labels) == 0:
        return float("nan")
    net.eval()
    pred = np.concatenate([
        net(torch.from_numpy(joints[i:i + batch_size]).to(device))[0].argmax(1).cpu().numpy()
        for i in range(0, len(joints), batch_size)])
    recalls = [np.mean(pred[labels == c] == c) for c in np.unique(labels)]
    return float(np.mean(recalls))


@torch.no_grad()
def recalibrate_bn(net, joints, batch_size, device):
    """Reset BatchNorm running statistics to their exact average over `joints`, with eval-mode
    dropout ("precise BN"). Training never reads them, so this only makes evaluation trustworthy
    after short runs, where momentum 0.1 averages have not forgotten their initial values."""
    bns = [m for m in net.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    net.eval()
    for m in bns:
        m.reset_running_stats()
        m.momentum = None  # cumulative average
        m.train()
    for i in range(0, len(joints), batch_size):
        net(torch.from_numpy(joints[i:i + batch_size]).to(device))
    for m in bns:
        m.momentum = 0.1
    net.eval()


def _train_variant(mode, dataset, cfg, device, progress):
    from tqdm import tqdm

    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    model_cfg = RecognizerConfig(**{"num_classes": len(dataset.class_names), "persons": dataset.persons,
                                    "mode": mode, **cfg.model})
    net = STGCN(model_cfg).to(device)
    opt = torch.optim.SGD(net.parameters(), lr=cfg.lr, momentum=cfg.momentum, nesterov=True,
                          weight_decay=cfg.weight_decay)
    milestones = sorted({max(1, round(f * cfg.epochs)) for f in cfg.milestones})
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones, gamma=0.1)

    all_train = make_feeder(dataset, "train", cfg.frames)
    if all_train is None:
        raise ValueError(f"dataset has no labelled training takes of >= {cfg.frames} frames")
    val_names = set(validation_takes(all_train, cfg.val_fraction, cfg.seed))
    train_names = {t.name for t in all_train.takes} - val_names
    train = make_feeder(dataset, "train", cfg.frames, names=train_names)
    val = make_feeder(dataset, "train", cfg.frames, names=val_names) if val_names else None
    test = make_feeder(dataset, "test", cfg.frames)
    val_x, val_y = (sample_windows(val, max(len(val), len(val.takes)), np.random.default_rng(cfg.seed + 2))
                    if val is not None else (np.zeros((0,)), np.zeros(0, np.int64)))
    # a fixed test set: as many crops as the test split has non-overlapping windows
    test_x, test_y = (sample_windows(test, max(len(test), len(test.takes)), np.random.default_rng(cfg.seed + 1))
                      if test is not None else (np.zeros((0,)), np.zeros(0, np.int64)))
    n_calib = min(cfg.calibration_windows, max(len(train), len(train.takes)))
    lengths = torch.as_tensor(dataset.limb_lengths, dtype=torch.float32, device=device)
    # one class: cross-entropy is identically 0, so only the BatchNorm statistics are fitted
    epochs = cfg.epochs if model_cfg.num_classes > 1 else 0
    steps = math.ceil(len(train) / cfg.batch_size)
    history = []
    best = None  # (val_acc, epoch, state): the epoch kept is the best on validation takes
    bar = tqdm(total=epochs * steps, desc=f"recognizer[{mode}]", disable=not progress, dynamic_ncols=True)
    for epoch in range(max(epochs, 1)):
        net.train()
        tot_loss = tot_correct = seen = 0
        t0 = time.time()
        for xb, yb in (train.epoch(cfg.batch_size, rng) if epochs else []):
            xb, yb = xb.to(device), yb.to(device)
            logits, _ = net(ground(feeder_to_joints(xb, dataset.persons, lengths)))
            loss = F.cross_entropy(logits, yb)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            tot_loss += loss.item() * len(yb)
            tot_correct += (logits.argmax(1) == yb).sum().item()
            seen += len(yb)
            bar.update(1)
        calib, _ = sample_windows(train, n_calib, rng)
        recalibrate_bn(net, calib, 256, device)
        row = {"variant": mode, "epoch": epoch + 1 if epochs else 0, "lr": opt.param_groups[0]["lr"],
               "train_loss": tot_loss / max(seen, 1), "train_acc": tot_correct / seen if seen else float("nan"),
               "val_acc": _accuracy(net, val_x, val_y, 256, device),
               "test_acc": _accuracy(net, test_x, test_y, 256, device), "seconds": time.time() - t0}
        history.append(row)
        score = row["val_acc"] if np.isfinite(row["val_acc"]) else -row["train_loss"]
        if best is None or score >= best[0]:  # ties: the later epoch
            best = (score, row["epoch"], copy.deepcopy(net.state_dict()))
        bar.set_postfix(loss=f"{row['train_loss']:.3f}", train=f"{row['train_acc']:.2f}",
                        val=f"{row['val_acc']:.2f}")
        if epochs:
            sched.step()
    bar.close()
    net.load_state_dict(best[2])
    net.eval()
    chosen = next(r for r in history if r["epoch"] == best[1])
    selection = {"epoch": best[1], "val_acc": chosen["val_acc"], "test_acc": chosen["test_acc"],
                 "rule": "best mean per-class recall on validation takes carved from the training split"
                         if val is not None else "lowest training loss (no validation takes)",
                 "train_takes": sorted(t.name for t in train.takes), "val_takes": sorted(val_names)}
    return net, history, selection


def train_recognizer(dataset, cfg=None, out=None, progress=True):
    """Train the recognizer variants on `dataset`'s training split. With `out` (a .pt path) save
    weights there plus <stem>.log.csv, <stem>.log.json and <stem>.curve.png beside it."""
    cfg = cfg or RecognizerTrainConfig()
    device = _device(cfg.device)
    if len(dataset.class_names) < 2:
        # cross-entropy over one class is identically 0: the weights stay at their random init and
        # only the BatchNorm statistics adapt, so FID uses random-projection features
        warnings.warn(f"dataset has {len(dataset.class_names)} class: the recognizer cannot learn, so "
                      "training is skipped; its features are a random-init ST-GCN's (BatchNorm fitted "
                      "to the data) and accuracy is trivially 1")
    modes = ["concat"] + (["person"] if dataset.persons > 1 and cfg.aggregate else [])
    nets, history, selection = {}, [], {}
    for mode in modes:
        nets[mode], h, selection[mode] = _train_variant(mode, dataset, cfg, device, progress)
        history += h
    sel = selection["concat"]
    # train_takes: what evaluate checks, so that a recognizer that saw held-out takes is refused
    meta = {"train": {**asdict(cfg), "device": device}, "history": history,
            "train_takes": sel["train_takes"], "val_takes": sel["val_takes"],
            "selected": {m: {k: v for k, v in s.items() if not k.endswith("_takes")} for m, s in selection.items()},
            "final_test_acc": {m: s["test_acc"] for m, s in selection.items()}}
    rec = Recognizer(nets, dataset.sha256, dataset.class_names, cfg.frames, meta)
    if out is not None:
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        rec.save(out)
        write_log(history, out)
    return rec


def write_log(history, out):
    out = Path(out)
    stem = out.with_suffix("")
    with open(f"{stem}.log.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(history[0]))
        w.writeheader()
        w.writerows(history)
    Path(f"{stem}.log.json").write_text(json.dumps(history, indent=1))

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_acc, ax_loss) = plt.subplots(1, 2, figsize=(10, 3.8))
    for i, mode in enumerate(dict.fromkeys(r["variant"] for r in history)):
        rows = [r for r in history if r["variant"] == mode]
        ep, color = [r["epoch"] for r in rows], f"C{i}"
        ax_acc.plot(ep, [r["train_acc"] for r in rows], color=color, label=f"{mode} train")
        if "val_acc" in rows[0]:
            ax_acc.plot(ep, [r["val_acc"] for r in rows], ":", color=color, label=f"{mode} validation (chooses the epoch)")
        ax_acc.plot(ep, [r["test_acc"] for r in rows], "--", color=color,
                    label=f"{mode} held-out test (per-class recall)")
        ax_loss.plot(ep, [r["train_loss"] for r in rows], color=color, label=f"{mode}")
    ax_acc.set(xlabel="epoch", ylabel="accuracy", ylim=(0, 1.02), title="ST-GCN recognizer accuracy")
    ax_loss.set(xlabel="epoch", ylabel="cross-entropy", title="training loss")
    ax_acc.legend(fontsize=8)
    ax_loss.legend(fontsize=8)
    ax_acc.grid(alpha=0.3)
    ax_loss.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(f"{stem}.curve.png", dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------------------------
# CLI


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m actformer.recognizer", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train", help="train the ST-GCN recognizer on a dataset's training split")
    t.add_argument("--data", required=True, help="dataset file (.npz)")
    t.add_argument("--out", required=True, help="weights file (.pt); logs and curve go beside it")
    t.add_argument("--epochs", type=int, default=RecognizerTrainConfig.epochs)
    t.add_argument("--batch-size", type=int, default=RecognizerTrainConfig.batch_size)
    t.add_argument("--lr", type=float, default=RecognizerTrainConfig.lr)
    t.add_argument("--milestones", help="epochs where lr drops x0.1, e.g. 10,50 "
                   "(default: 1/8 and 5/8 of --epochs, the paper's 10 and 50 of 80)")
    t.add_argument("--width", type=int, default=RecognizerConfig.width,
                   help="channels of the first stage (64 = the paper's 64..256 stack)")
    t.add_argument("--dropout", type=float, default=RecognizerConfig.dropout)
    t.add_argument("--no-aggregate", action="store_true",
                   help="skip the per-person (max over persons) variant for multi-person data")
    t.add_argument("--device", default="auto")
    t.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--val-fraction", type=float, default=RecognizerTrainConfig.val_fraction,
                   help="training takes per class (>= 3 takes) set aside to choose the epoch")
    a = p.parse_args(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    dataset = load_dataset(a.data)
    milestones = (tuple(int(e) / a.epochs for e in a.milestones.split(",")) if a.milestones
                  else RecognizerTrainConfig.milestones)
    cfg = RecognizerTrainConfig(epochs=a.epochs, batch_size=a.batch_size, lr=a.lr, milestones=milestones,
                      seed=a.seed, device=a.device, val_fraction=a.val_fraction,
                      aggregate=not a.no_aggregate, model={"width": a.width, "dropout": a.dropout})
    rec = train_recognizer(dataset, cfg, out=a.out)
    for mode, sel in rec.meta["selected"].items():
        print(f"{mode}: epoch {sel['epoch']} chosen by {sel['rule']} (validation {sel['val_acc']:.3f}); "
              f"held-out test accuracy (mean per-class recall) {sel['test_acc']:.3f}")
    stem = Path(a.out).with_suffix("")
    print(f"wrote {a.out}, {stem}.log.csv, {stem}.log.json, {stem}.curve.png")


if __name__ == "__main__":
    main()
