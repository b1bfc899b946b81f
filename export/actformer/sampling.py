"""One way to get joints from a model, whatever its form: a training checkpoint (.pt) or an
exported ONNX file (.onnx + its .json). Evaluation, generation and benchmarks all use this, so
what gets measured is what the browser runs."""
import json
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from .checkpoint import load_generator
from .skeleton import FOOT_JOINTS, NUM_JOINTS, fk


def smoothing_matrix(frames, sigma):
    """[T, T] Gaussian low-pass over time (sigma in frames, cut at 3 sigma), each row summing to 1
    (near the ends the kernel is cut and renormalised, so a standing figure stays where it is)."""
    t = np.arange(frames, dtype=np.float64)
    w = np.exp(-0.5 * ((t[:, None] - t[None, :]) / sigma) ** 2) * (np.abs(t[:, None] - t[None, :]) <= 3 * sigma)
    return torch.as_tensor(w / w.sum(axis=1, keepdims=True), dtype=torch.float32)


class JointsModel(nn.Module):
    """Generator + forward kinematics + ground placement: (class_id, noise) -> joints [B,P,T,25,3].

    This is exactly the graph exported to ONNX. Optional post-filter beyond the paper:
    `smooth_root` / `smooth_limbs` (Gaussian sigma in frames, 0 = off) low-pass the generated root
    trajectory / limb directions over time before forward kinematics: the generators trained here
    shake their roots far more than real motion does (see `metrics.motion_statistics`)."""

    def __init__(self, generator, limb_lengths, ground=True, smooth_root=0.0, smooth_limbs=0.0):
        super().__init__()
        self.generator = generator
        self.register_buffer("limb_lengths", torch.as_tensor(np.asarray(limb_lengths, dtype=np.float32)))
        self.ground = ground
        frames = generator.cfg.frames
        self.smooth_root, self.smooth_limbs = float(smooth_root), float(smooth_limbs)
        for name, sigma in (("root_filter", self.smooth_root), ("limb_filter", self.smooth_limbs)):
            if sigma < 0:
                raise ValueError(f"{name.split('_')[0]} smoothing sigma must be >= 0 frames, got {sigma}")
            self.register_buffer(name, smoothing_matrix(frames, sigma) if sigma > 0 else None)

    def forward(self, class_id, noise):
        motion = self.generator(class_id, noise)                    # [B, P, T, 25, 3] canonical
        if self.root_filter is not None or self.limb_filter is not None:
            b, p, t, v, _ = motion.shape
            root, limbs = motion[..., :1, :].reshape(b, p, t, 3), motion[..., 1:, :].reshape(b, p, t, 3 * (v - 1))
            if self.root_filter is not None:  # [T, T] @ [B, P, T, 3]: one MatMul in ONNX
                root = torch.matmul(self.root_filter, root)
            if self.limb_filter is not None:  # directions: renormalised to unit just below
                limbs = torch.matmul(self.limb_filter, limbs)
            motion = torch.cat([root.view(b, p, t, 1, 3), limbs.view(b, p, t, v - 1, 3)], dim=-2)
        # The generator's limbs are unit up to its 1e-4 epsilon; renormalise so that every bone
        # has exactly the metadata length (what the viewer and the exporters rely on).
        limbs = motion[..., 1:, :]
        motion = torch.cat([motion[..., :1, :], limbs / limbs.norm(dim=-1, keepdim=True).clamp_min(1e-8)], dim=-2)
        joints = fk(motion, self.limb_lengths)
        if self.ground:  # lowest foot over the whole sample (all persons) at y = 0
            feet_y = joints[..., FOOT_JOINTS, 1]
            floor = feet_y.amin(dim=(1, 2, 3), keepdim=True)        # [B, 1, 1, 1]
            joints = joints - torch.stack([torch.zeros_like(floor), floor, torch.zeros_like(floor)], -1)
        return joints


class Sampler:
    """sampler(class_id int64 [B], noise float32 [B, Z, T]) -> joints float32 [B, P, T, 25, 3]."""

    def __init__(self, meta, run, torch_model=None):
        self.meta = meta
        self.persons, self.frames = int(meta["persons"]), int(meta["frames"])
        self.latent_size = int(meta["latent_size"])
        self.class_names = [c["name"] for c in meta["classes"]]
        self.num_classes = len(self.class_names)
        self.limb_lengths = np.asarray(meta["limb_lengths"], dtype=np.float32)
        self._run, self._torch = run, torch_model

    def __call__(self, class_id, noise):
        class_id = np.asarray(class_id, dtype=np.int64)
        noise = np.asarray(noise, dtype=np.float32)
        if noise.shape[1:] != (self.latent_size, self.frames) or noise.shape[0] != class_id.shape[0]:
            raise ValueError(f"noise must be [B, {self.latent_size}, {self.frames}] with B = len(class_id); got {noise.shape}")
        if class_id.size and (class_id.min() < 0 or class_id.max() >= self.num_classes):
            raise ValueError(f"class_id must be in [0, {self.num_classes - 1}], got {class_id.tolist()}")
        return self._run(class_id, noise)

    def torch_model(self):
        if self._torch is None:
            raise ValueError("this sampler wraps an ONNX file; load the checkpoint for a PyTorch model")
        return self._torch


def meta_from_checkpoint(ckpt, cfg):
    data = ckpt.get("dataset", {})
    names = data.get("class_names") or [str(i) for i in range(cfg.model.num_classes)]
    dmeta = data.get("meta") or {}
    labels = {c.get("name"): c.get("label", c.get("name")) for c in dmeta.get("classes", [])}
    return {
        "persons": cfg.model.persons, "frames": cfg.model.frames, "latent_size": cfg.model.latent_size,
        "classes": [{"index": i, "name": n, "label": labels.get(n, n)} for i, n in enumerate(names)],
        "limb_lengths": data.get("limb_lengths") or [0.0] * NUM_JOINTS,
    }


def load_sampler(path, use_ema=True, batch_limit=256, smooth_root=0.0, smooth_limbs=0.0):
    """A Sampler for a checkpoint (.pt) or an exported .onnx. The smoothing options apply to
    checkpoints; an .onnx file has its post-filter (if any) in its graph."""
    path = Path(path)
    if path.suffix == ".onnx":
        import onnxruntime as ort
        meta_path = path.with_suffix(".json")
        if path.name.endswith(".fp16.onnx"):
            meta_path = path.with_name(path.name[: -len(".fp16.onnx")] + ".json")
        if not meta_path.exists():
            raise FileNotFoundError(f"{path}: metadata {meta_path} missing (the exporter writes both)")
        meta = json.loads(meta_path.read_text())
        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])

        def run(class_id, noise):
            outs = [sess.run(["joints"], {"class_id": class_id[i:i + batch_limit], "noise": noise[i:i + batch_limit]})[0]
                    for i in range(0, len(class_id), batch_limit)]
            return np.concatenate(outs) if outs else np.zeros((0, meta["persons"], meta["frames"], 25, 3), np.float32)
        return Sampler(meta, run)

    gen, cfg, ckpt = load_generator(path, use_ema=use_ema)
    meta = {**meta_from_checkpoint(ckpt, cfg), "training": {"steps": int(ckpt["step"])}}  # as an export's
    model = JointsModel(gen, meta["limb_lengths"], smooth_root=smooth_root, smooth_limbs=smooth_limbs).eval()

    def run(class_id, noise):
        with torch.no_grad():
            outs = [model(torch.from_numpy(class_id[i:i + batch_limit]), torch.from_numpy(noise[i:i + batch_limit])).numpy()
                    for i in range(0, len(class_id), batch_limit)]
        return np.concatenate(outs)
    return Sampler(meta, run, model)
