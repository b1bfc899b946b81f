"""GAN training: hinge loss, Adam (lr 2e-4, betas (0, 0.999)), 4 discriminator steps per
generator step, batch 64, random 60-frame crops.

    python -m actformer.train --config cmu_2p [--data FILE] [--resume [CKPT]] [--steps N] [--out DIR]

Live checkpoints go to ~/.cache/actformer/runs/<name>/ (outside the work tree): written to a
temporary file then renamed, every `checkpoint_every` cycles and on SIGTERM/SIGINT; with
`--keep-every N` every N-th cycle's checkpoint also stays as step-N.pt, to evaluate later. `--resume`
continues bit-exactly from a full checkpoint, or from a compact fp16 snapshot (see `snapshot`).
Multi-process: `torchrun --nproc_per_node N -m actformer.train ...` (gloo on CPU, nccl on GPU).
"""
import argparse
import csv
import json
import math
import os
import platform
import shutil
import signal
import sys
import time
from contextlib import nullcontext
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

# checkpoint reading lives in checkpoint.py; its names stay importable from here for old scripts
from .checkpoint import (  # noqa: F401
    atomic_save,
    atomic_write,
    effective_state,
    expand_moments,
    generator_from_checkpoint,
    lineage_entry,
    load_checkpoint,
    load_generator,
    plain_generator,
    snapshot,
)
from .config import (
    LEGACY_NETWORKS,
    Config,
    ConfigError,
    discriminator_networks,
    from_checkpoint_dict,
    load_config,
    to_dict,
    use_legacy_networks,
    validate,
)
from .data.feeder import Feeder, SceneAugment
from .data.format import load_dataset
from .discriminator import Discriminator, widen_for_pair_features
from .generator import Generator, motion_to_channels
from .layers import reconverge_spectral_norms
from .paths import resolve_data_path
from .transfer import check_transferable, single_to_multi_person

RUNS_DIR = Path(os.environ.get("ACTFORMER_RUNS", Path.home() / ".cache" / "actformer" / "runs"))


class DivergenceError(RuntimeError):
    pass


# ---------------------------------------------------------------------------------------------
# Augmentation, EMA

def augment(x, persons, p, gen):
    """Differentiable augmentation of discriminator inputs (Zhao et al. 2020, DiffAugment), for
    canonical channels x [B, P*3, 25, T]: each sample is turned about the vertical axis by up to
    30 degrees and shifted on the ground by up to 0.5 m (all persons together), each transform with
    probability p. Both are linear in x, so the generator's gradients pass through; with p < 1 the
    real distribution stays identifiable (the transforms do not leak into the generator)."""
    if p <= 0:
        return x
    b = x.shape[0]
    u = torch.rand(b, 6, generator=gen).to(x.device)
    theta = (u[:, 0] * 2 - 1) * (math.pi / 6) * (u[:, 1] < p)
    shift = (u[:, 2:4] * 2 - 1) * 0.5 * (u[:, 4:5] < p)
    v = x.reshape(b, persons, 3, x.shape[2], x.shape[3])
    cos, sin = theta.cos().view(b, 1, 1, 1), theta.sin().view(b, 1, 1, 1)
    vx, vy, vz = v[:, :, 0], v[:, :, 1], v[:, :, 2]
    root = torch.zeros_like(vx)
    root[:, :, 0] = 1.0                                             # slot 0 is the root position
    rx = cos * vx + sin * vz + shift[:, 0].view(b, 1, 1, 1) * root
    rz = -sin * vx + cos * vz + shift[:, 1].view(b, 1, 1, 1) * root
    return torch.stack([rx, vy, rz], 2).reshape(x.shape)


def partner_offset(x):
    """Canonical two-person channels x [B, 6, 25, T] -> [B, 2]: the mean (x, z) offset of person 2's
    root from person 1's over the window."""
    return x[:, [3, 5], 0, :].mean(-1) - x[:, [0, 2], 0, :].mean(-1)


def partner_distance(x):
    """Canonical two-person channels x [B, 6, 25, T] -> [B]: the horizontal distance between the
    partners' roots, averaged over the window (metrics.partner_distance's measure, per clip)."""
    return (x[:, [3, 5], 0, :] - x[:, [0, 2], 0, :]).norm(dim=1).mean(-1)


def wasserstein_1d(a, b):
    """1-D Wasserstein-1 distance between two equal-sized samples: sorted, paired, mean |difference|.
    Its gradient moves each value of `a` toward the value of `b` of its rank."""
    return (a.sort().values - b.sort().values).abs().mean()


def distance_wasserstein(fake, real):
    """wasserstein_1d of two equal-sized batches' partner distances (metres)."""
    return wasserstein_1d(partner_distance(fake), partner_distance(real))


def partner_facing(x):
    """Canonical two-person channels x [B, 6, 25, T] -> [B]: how squarely the partners face each other
    (metrics.partner_facing's measure, per clip: the cosine between each one's facing direction and
    the direction to the partner's root, over both and the window). The facing direction is read off
    the unit limb directions across shoulders and hips (the metric weighs them by their lengths)."""
    b, _, _, t = x.shape
    p = x.view(b, 2, 3, 25, t)
    across = (p[:, :, :, 8] - p[:, :, :, 4] + p[:, :, :, 16] - p[:, :, :, 12])[:, :, [0, 2]]  # [B, 2, 2, T]
    forward = torch.stack([across[:, :, 1], -across[:, :, 0]], 2)
    forward = forward / forward.norm(dim=2, keepdim=True).clamp_min(1e-6)
    root = p[:, :, [0, 2], 0]                                   # [B, 2, 2, T]
    to_partner = root.flip(1) - root
    to_partner = to_partner / to_partner.norm(dim=2, keepdim=True).clamp_min(1e-6)
    return (forward * to_partner).sum(2).mean((1, 2))


def push_partners(x, metres):
    """Canonical two-person channels x [B, 6, 25, T] with the partners moved `metres` [B] further
    apart on the ground, each half of it, along their mean separation over the window (where they
    stand on one spot: along x). Only the root slot carries positions, so the poses stay as they were."""
    off = partner_offset(x)
    dist = off.norm(dim=1, keepdim=True)
    unit = torch.where(dist > 1e-3, off / dist.clamp_min(1e-3), torch.tensor([1.0, 0.0], device=x.device))
    shift = (unit * metres.view(-1, 1) / 2).unsqueeze(-1)                    # [B, 2, 1]
    moved = x.clone()
    moved[:, [0, 2], 0] -= shift
    moved[:, [3, 5], 0] += shift
    return moved


def r1_penalty(d_real, x_real):
    """E |grad_x D(x)|^2 over real inputs x (which must require grad): the R1 gradient penalty,
    kept in the graph so that the discriminator's update descends it."""
    (grad,) = torch.autograd.grad(d_real.sum(), x_real, create_graph=True)
    return grad.float().square().flatten(1).sum(1).mean()


def mode_seeking_ratio(x1, x2, z1, z2):
    """MSGAN's diversity ratio (Mao et al. 2019, their code's form): mean |x1 - x2| over mean
    |z1 - z2|, over the whole paired batch. The generator is penalised by its inverse, so latents
    far apart may not collapse onto one clip."""
    return (x1 - x2).abs().mean() / (z1 - z2).abs().mean()


def time_reflect(x, gen=None):
    """[B, ..., T] -> [B, ..., 2T]: each clip beside itself played backwards, in a random order per
    sample (clip first, or its reverse first; clip first for all without `gen`). The discriminator's
    input gradient at a clip's first and last 3 frames is 0.3-0.5x its middle's (zero-padded strided
    convolutions), and a trained one barely sees a jump there (docs/status.md); in the reflected clip
    the ends sit in the middle. Invertible, and applied alike to real and generated clips, so the
    distribution the generator is pushed towards is the same."""
    backward = x.flip(-1)
    if gen is None:
        return torch.cat([x, backward], -1)
    reverse_first = (torch.rand(x.shape[0], generator=gen) < 0.5).to(x.device).view(-1, *([1] * (x.dim() - 1)))
    return torch.cat([torch.where(reverse_first, backward, x), torch.where(reverse_first, x, backward)], -1)


@torch.no_grad()
def update_ema(ema: Generator, gen: Generator, decay: float):
    eff = effective_state(gen)
    for name, tensor in ema.state_dict().items():
        if tensor.dtype.is_floating_point:
            tensor.lerp_(eff[name].to(tensor.dtype), 1.0 - decay)
        else:
            tensor.copy_(eff[name])


def native_bf16(device):
    """Whether bf16 autocast runs on bf16 hardware here: a CUDA GPU with bf16, or a CPU whose oneDNN
    has bf16 kernels (AVX-512 BF16, AMX). Elsewhere torch emulates bf16: a cmu-2p cycle measured
    101 s against 8 s in fp32 on an AVX2-only CPU, so there bf16 is not worth asking for."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    return device.type == "cpu" and bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


def hardware_string():
    if torch.cuda.is_available():
        return torch.cuda.get_device_name(0)
    try:  # the CPU's model name on Linux (training speed depends on it: AVX2 vs AVX-512/AMX)
        name = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name"))
    except (OSError, StopIteration):
        name = platform.processor() or platform.machine()
    return f"{name} CPU, {os.cpu_count()} cores"


# ---------------------------------------------------------------------------------------------
# The trainer

def _cast_like(state, ref):
    """A state dict with every tensor in the dtype of `ref`'s (fp16 snapshots into fp32 modules)."""
    return {k: (v.to(ref[k].dtype) if torch.is_tensor(v) else v) for k, v in state.items()}


class Trainer:
    def __init__(self, cfg: Config, dataset, out_dir: Path, rank=0, world_size=1, device="cpu"):

        self.cfg, self.dataset, self.out_dir = cfg, dataset, Path(out_dir)
        self.rank, self.world_size, self.device = rank, world_size, torch.device(device)
        m, t = cfg.model, cfg.train
        if dataset.persons != m.persons:
            raise ConfigError(f"config {cfg.name}: model.persons={m.persons} but dataset {dataset.path} has {dataset.persons} person(s)")
        if dataset.num_classes != m.num_classes:
            raise ConfigError(f"config {cfg.name}: model.num_classes={m.num_classes} but dataset {dataset.path} has {dataset.num_classes} classes {dataset.class_names}")
        scene = SceneAugment(mirror=t.scene_mirror, rotate=t.scene_rotate, speed=t.scene_speed)
        self.feeder = Feeder(dataset, split="train", frames=m.frames, class_balanced=t.class_balanced, seed=t.seed + rank,
                             scene=scene)
        torch.manual_seed(t.seed)  # identical initial weights on every rank
        self.G = Generator(m).to(self.device)
        self.D = Discriminator(m).to(self.device)
        self.G_ema = plain_generator(m).to(self.device) if t.ema > 0 else None
        if self.G_ema is not None:
            self.G_ema.load_state_dict(effective_state(self.G))
            self.G_ema.eval().requires_grad_(False)
        self.G_train, self.D_train = self.G, self.D
        if world_size > 1:
            if t.r1 > 0:  # DDP does not support the double backward that R1 needs
                raise ConfigError("train.r1 (--r1) needs a single process: DistributedDataParallel cannot take R1's double backward")
            from torch.nn.parallel import DistributedDataParallel as DDP
            ids = [self.device.index] if self.device.type == "cuda" else None
            self.G_train = DDP(self.G, device_ids=ids)
            self.D_train = DDP(self.D, device_ids=ids)
        # fused Adam: the same update rule in one kernel (6x faster step on CPU than the loop version)
        betas = tuple(float(b) for b in t.betas)
        self.opt_g = torch.optim.Adam(self.G.parameters(), lr=t.lr_g, betas=betas, fused=True)
        self.opt_d = torch.optim.Adam(self.D.parameters(), lr=t.lr_d, betas=betas, fused=True)
        self.gen = torch.Generator().manual_seed(t.seed * 1000003 + rank)  # noise + fake labels
        self.np_rng = np.random.default_rng(t.seed + 7919 * rank)        # real crops
        # Fake labels follow the real class frequencies (uniform when sampling is class-balanced).
        counts = self.feeder.windows_per_class().astype(np.float64)
        present = (counts > 0).astype(np.float64)
        self.label_probs = torch.tensor(present / present.sum() if t.class_balanced else counts / counts.sum())
        self.step, self.wall_time = 0, 0.0
        self.history = []
        self.lineage = []  # the runs whose weights this one started from (fine-tunes)
        # train.bf16 asks for bf16 where the hardware has it; emulated bf16 would be ~13x slower
        self.bf16 = bool(t.bf16 and native_bf16(self.device))
        if t.bf16 and not self.bf16 and rank == 0:
            print(f"[train] bf16 asked for, but this {self.device.type} has no bf16 kernels "
                  f"(capability {torch.backends.cpu.get_cpu_capability()}): training in fp32", file=sys.stderr)
        self.autocast = (torch.autocast(self.device.type, dtype=torch.bfloat16) if self.bf16 else nullcontext())

    # --- one cycle: d_steps discriminator updates, then one generator update -------------------
    def _fake_labels(self, n):
        return torch.multinomial(self.label_probs, n, replacement=True, generator=self.gen).to(self.device)

    def _noise(self, n):
        m = self.cfg.model
        return torch.randn(n, m.latent_size, m.frames, generator=self.gen).to(self.device)

    def cycle(self):
        t, b = self.cfg.train, self.cfg.train.batch_size
        d_stats, neg_values = [], []
        r1_value = None
        for i in range(t.d_steps):
            x_real, y_real = self.feeder.sample_batch(b, self.np_rng)
            x_real, y_real = x_real.to(self.device), y_real.to(self.device)
            # R1 (Mescheder et al. 2018), lazily: on the cycle's last D step only, weighted by
            # d_steps so that its average strength is gamma (StyleGAN2's lazy regularisation).
            r1_now = t.r1 > 0 and i == t.d_steps - 1
            x_real.requires_grad_(r1_now)
            y_fake = self._fake_labels(b)
            with torch.no_grad(), self.autocast:  # batch-64 G calls: faster on CPU than one of 256
                fake = motion_to_channels(self.G_train(y_fake, self._noise(b))).float()
            parts, labels = [x_real, fake], [y_real, y_fake]
            if t.negative_pairs > 0:  # real couples pushed apart, to be called fake
                n = b // 2
                lo, hi = t.negative_push_min, t.negative_push_max
                apart = lo + (hi - lo) * torch.rand(n, generator=self.gen).to(self.device)
                parts.append(push_partners(x_real[:n].detach(), apart))
                labels.append(y_real[:n])
            x_d = augment(torch.cat(parts), self.cfg.model.persons, t.augment, self.gen)
            if t.d_time_reflect:
                x_d = time_reflect(x_d, self.gen)
            with self.autocast:  # real, fake (and negative pairs) in one discriminator pass
                logits = self.D_train(x_d, torch.cat(labels)).float()
            d_real, d_fake, d_neg = logits[:b], logits[b:2 * b], logits[2 * b:]
            loss_d = F.relu(1.0 - d_real).mean() + F.relu(1.0 + d_fake).mean()
            loss = loss_d
            if t.negative_pairs > 0:
                loss = loss + t.negative_pairs * F.relu(1.0 + d_neg).mean()
                neg_values.append(d_neg.mean().item())
            if r1_now:
                r1 = r1_penalty(d_real, x_real)
                loss = loss + 0.5 * t.r1 * t.d_steps * r1   # on top of the negative pairs' term, if any
                r1_value = r1.item()
            self.opt_d.zero_grad(set_to_none=True)
            loss.backward()
            self.opt_d.step()
            d_stats.append((loss_d.item(), d_real.mean().item(), d_fake.mean().item()))
        # Generator step: D is used without DDP and without parameter grads (it is not updated).
        self.D.requires_grad_(False)
        half = b // 2
        y = self._fake_labels(half).repeat(2) if t.mode_seeking > 0 else self._fake_labels(b)
        z = self._noise(b)
        ms_value = None
        with self.autocast:
            motion = motion_to_channels(self.G_train(y, z)).float()
            fake = augment(motion, self.cfg.model.persons, t.augment, self.gen)
            if t.d_time_reflect:
                fake = time_reflect(fake, self.gen)
            loss_g = -self.D(fake, y).float().mean()
        loss = loss_g
        dist_gap = facing_gap = None
        if t.distance_match > 0 or t.facing_match > 0:
            x_ref, _ = self.feeder.sample_batch(b, self.np_rng)
            x_ref = x_ref.to(self.device)
        if t.distance_match > 0:
            d_fake, d_ref = partner_distance(motion), partner_distance(x_ref)
            loss = loss + t.distance_match * wasserstein_1d(d_fake, d_ref)
            dist_gap = (d_fake.mean() - d_ref.mean()).item()
        if t.facing_match > 0:
            f_fake, f_ref = partner_facing(motion), partner_facing(x_ref)
            loss = loss + t.facing_match * wasserstein_1d(f_fake, f_ref)
            facing_gap = (f_fake.mean() - f_ref.mean()).item()
        if t.mode_seeking > 0:
            ratio = mode_seeking_ratio(motion[:half], motion[half:], z[:half], z[half:])
            loss = loss + t.mode_seeking / (ratio + 1e-5)
            ms_value = ratio.item()
        self.opt_g.zero_grad(set_to_none=True)
        loss.backward()
        self.opt_g.step()
        self.D.requires_grad_(True)
        if self.G_ema is not None:
            update_ema(self.G_ema, self.G, t.ema)
        self.step += 1
        ld, dr, df = (float(np.mean(v)) for v in zip(*d_stats))
        lg = loss_g.item()
        if not all(math.isfinite(v) for v in (ld, lg, dr, df)):
            raise DivergenceError(f"step {self.step}: non-finite loss (loss_d={ld}, loss_g={lg}); "
                                  f"training stopped, the last good checkpoint in {self.out_dir} is kept")
        stats = {"step": self.step, "loss_d": ld, "loss_g": lg, "d_real": dr, "d_fake": df}
        if r1_value is not None:
            stats["r1"] = r1_value   # E|grad_x D(x_real)|^2, before the gamma weight
        if neg_values:
            stats["d_neg"] = float(np.mean(neg_values))  # mean D logit on the pushed-apart real couples
        if ms_value is not None:
            stats["ms_ratio"] = ms_value  # mean |G(z1) - G(z2)| / mean |z1 - z2| over the paired halves
        if dist_gap is not None:
            stats["dist_gap"] = dist_gap  # generated minus real mean partner distance in this step's batches (m)
        if facing_gap is not None:
            stats["facing_gap"] = facing_gap  # generated minus real mean partner facing (cosine)
        return stats

    # --- checkpoints ------------------------------------------------------------------------------
    def state(self):
        return {
            "format": "actformer-checkpoint-v1",
            "config": to_dict(self.cfg),
            "step": self.step,
            "wall_time": self.wall_time,
            "G": self.G.state_dict(),
            "D": self.D.state_dict(),
            "G_ema": self.G_ema.state_dict() if self.G_ema is not None else None,
            "opt_g": self.opt_g.state_dict(),
            "opt_d": self.opt_d.state_dict(),
            "rng": {"torch": self.gen.get_state(), "numpy": self.np_rng.bit_generator.state},
            "dataset": {"path": str(self.dataset.path), "name": self.dataset.name, "sha256": self.dataset.sha256,
                        "class_names": list(self.dataset.class_names),
                        "limb_lengths": [float(v) for v in self.dataset.limb_lengths],
                        "persons": self.dataset.persons, "meta": self.dataset.meta},
            "hardware": hardware_string(),
            "history": self.history,
            "lineage": self.lineage,
        }

    def _load_generators(self, ckpt):
        """G and its EMA from a checkpoint (an EMA missing there starts as G's effective weights)."""
        self.G.load_state_dict(_cast_like(ckpt["G"], self.G.state_dict()))
        if self.G_ema is not None:
            if ckpt.get("G_ema") is not None:
                self.G_ema.load_state_dict(_cast_like(ckpt["G_ema"], self.G_ema.state_dict()))
            else:
                self.G_ema.load_state_dict(effective_state(self.G))

    def load_state(self, ckpt, source="checkpoint"):
        self._load_generators(ckpt)
        self.D.load_state_dict(_cast_like(ckpt["D"], self.D.state_dict()))
        if ckpt.get("opt_g") is not None:
            self.opt_g.load_state_dict(expand_moments(ckpt["opt_g"]))
            self.opt_d.load_state_dict(expand_moments(ckpt["opt_d"]))
            # the learning rates are this run's (--lr-g/--lr-d may change them), not the saved ones
            for opt, lr in ((self.opt_g, self.cfg.train.lr_g), (self.opt_d, self.cfg.train.lr_d)):
                for group in opt.param_groups:
                    group["lr"] = lr
        elif self.rank == 0:
            print(f"[train] {source} has no optimiser moments: Adam restarts its running averages", file=sys.stderr)
        self.step, self.wall_time = int(ckpt["step"]), float(ckpt.get("wall_time", 0.0))
        self.history = list(ckpt.get("history", []))
        self.lineage = list(ckpt.get("lineage", []))
        self.gen.set_state(ckpt["rng"]["torch"])
        if self.rank == 0 or self.world_size == 1:
            self.np_rng.bit_generator.state = ckpt["rng"]["numpy"]

    def start_from_weights(self, ckpt, source="checkpoint"):
        """A fine-tune: this run's networks take `ckpt`'s weights (G, its EMA, D), while the
        optimisers and random streams start afresh from this config's seed. The discriminator may
        have another form than the one it was trained in (e.g. the official code's whole-layer
        spectral norm, flow and padding over legacy weights): its raw weights carry over (same
        shapes) and its spectral-norm estimates are re-converged for the new form. The step count
        and loss history go on, so the run reports the training its weights have had in total."""
        self._load_generators(ckpt)
        ref = self.D.state_dict()
        sn_buffers = {k for k in ref if k.endswith((".u", ".v")) and ".parametrizations." in k}
        weights = {k: v for k, v in ckpt["D"].items() if k not in sn_buffers}
        src_model = from_checkpoint_dict(ckpt["config"], where=f"{source}: config").model
        if self.cfg.model.d_pair_features and not src_model.d_pair_features:
            weights = widen_for_pair_features(weights, self.cfg.model.persons)
        missing = sorted(set(ref) - sn_buffers - set(weights))
        if missing:
            raise ConfigError(f"--finetune-from {source}: its discriminator lacks {missing[:4]}; it was built for another model")
        self.D.load_state_dict({**_cast_like(weights, ref), **{k: ref[k] for k in sn_buffers}})
        reconverge_spectral_norms(self.D, power_iterations=200)
        self.step, self.wall_time = int(ckpt["step"]), float(ckpt.get("wall_time", 0.0))
        self.history = list(ckpt.get("history", []))
        self.lineage = list(ckpt.get("lineage", [])) + [lineage_entry(ckpt, source, src_model)]

    def start_from_single_person(self, ckpt, source="checkpoint"):
        """A transfer (transfer.py): the multi-person generator and its EMA start from a single-person
        model's weights; the discriminator, optimisers and step count start afresh."""
        src_cfg = from_checkpoint_dict(ckpt["config"], where=f"{source}: config")
        check_transferable(src_cfg.model, self.cfg.model, source)
        src_classes, dst_classes = list(ckpt["dataset"]["class_names"]), list(self.dataset.class_names)
        person_init = self.G.pos_embed.detach()[:1, :, self.cfg.model.embed_dim // 2:].clone()
        self.G.load_state_dict(single_to_multi_person(ckpt["G"], src_classes, self.G.state_dict(), dst_classes,
                                                      person_init))
        if self.G_ema is not None:
            src_ema = ckpt.get("G_ema") or effective_state(generator_from_checkpoint(ckpt, use_ema=False)[0])
            self.G_ema.load_state_dict(single_to_multi_person(src_ema, src_classes, effective_state(self.G), dst_classes,
                                                              person_init))
        self.lineage = list(ckpt.get("lineage", [])) + [lineage_entry(
            ckpt, source, src_cfg.model, transfer="single-person generator", dataset=ckpt["dataset"].get("name"))]

    def save(self, path=None):
        if self.rank != 0:
            return None
        path = Path(path or self.out_dir / "last.pt")
        atomic_save(self.state(), path)
        return path

    def keep(self, saved):
        """OUT/step-N.pt: the checkpoint `saved` (save()'s path) kept when later ones replace it. A
        hard link where the file system has them (save() replaces its file by a rename, so the link
        keeps this step's file and costs no space), else a copy."""
        if saved is None:                                         # not rank 0: save() wrote nothing
            return None
        kept = self.out_dir / f"step-{self.step}.pt"
        kept.unlink(missing_ok=True)
        try:
            os.link(saved, kept)
        except OSError:
            shutil.copyfile(saved, kept)
        return kept

    def ranks_in_sync(self):
        """All ranks hold identical G and D weights (per-tensor float64 sums gathered and compared)."""
        import torch.distributed as dist
        sums = torch.stack([p.detach().double().sum() for p in list(self.G.parameters()) + list(self.D.parameters())])
        gathered = [torch.zeros_like(sums) for _ in range(self.world_size)]
        dist.all_gather(gathered, sums)
        return float(max((g - gathered[0]).abs().max() for g in gathered))

    def write_log_and_plot(self):
        if self.rank != 0 or not self.history:
            return
        def write_csv(tmp):
            with open(tmp, "w", newline="") as f:
                # a resumed run may log a column its start did not (r1 switched on): union of keys
                fields = list(dict.fromkeys(k for h in self.history for k in h))
                w = csv.DictWriter(f, fieldnames=fields, restval="")
                w.writeheader()
                w.writerows(self.history)
        atomic_write(self.out_dir / "log.csv", write_csv)
        plot_losses(self.history, self.out_dir / "loss.png", title=f"{self.cfg.name}: GAN losses")


def plot_losses(history, path, title="losses"):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    steps = [h["step"] for h in history]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    def smooth(v, k=max(1, len(history) // 50)):
        v = np.asarray(v, dtype=np.float64)
        return np.convolve(v, np.ones(k) / k, mode="valid") if len(v) > k else v
    for key in ("loss_d", "loss_g"):
        v = [h[key] for h in history]
        axes[0].plot(steps[len(steps) - len(smooth(v)):], smooth(v), label=key)
    for key in ("d_real", "d_fake"):
        v = [h[key] for h in history]
        axes[1].plot(steps[len(steps) - len(smooth(v)):], smooth(v), label=key)
    axes[0].set_title("hinge losses"), axes[1].set_title("mean D logits")
    for ax in axes:
        ax.set_xlabel("generator step"), ax.legend(), ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    tmp = Path(path).with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, path)


def total_cycles(cfg: Config, feeder):
    """Cycles for `epochs` passes over the training windows (an epoch = num_windows real samples
    seen by the discriminator)."""
    per_epoch = max(1, math.ceil(feeder.num_windows / (cfg.train.batch_size * cfg.train.d_steps)))
    return cfg.train.epochs * per_epoch


# ---------------------------------------------------------------------------------------------

def parse_args(argv=None):
    ap = argparse.ArgumentParser(description="Train ActFormer (GAN).")
    ap.add_argument("--config", help="packaged config name (cmu_2p, bandai_1p, ntu120_2p, ...) or YAML path; "
                                     "not needed with --resume CKPT or --finetune-from CKPT (the checkpoint holds it)")
    ap.add_argument("--data", help="dataset .npz (default: the config's data entry)")
    ap.add_argument("--resume", nargs="?", const="auto", help="resume from CKPT, or from OUT/last.pt when no path is given")
    ap.add_argument("--steps", type=int, help="train until this many generator steps in total (default: from epochs)")
    ap.add_argument("--out", help=f"run folder (default {RUNS_DIR}/<config name>)")
    ap.add_argument("--bf16", dest="bf16", action="store_true", default=None, help="bf16 autocast where the hardware has bf16 (CUDA, CPU AVX-512 BF16 / AMX; fp32 elsewhere)")
    ap.add_argument("--no-bf16", dest="bf16", action="store_false")
    ap.add_argument("--threads", type=int, help="torch intra-op threads")
    ap.add_argument("--checkpoint-every", type=int)
    ap.add_argument("--keep-every", type=int, help="also keep every N-th cycle's checkpoint as OUT/step-N.pt "
                    "(a multiple of --checkpoint-every; 0 = last.pt only)")
    ap.add_argument("--batch-size", type=int)
    ap.add_argument("--seed", type=int)
    ap.add_argument("--augment", type=float, help="probability of each discriminator-input augmentation (0 = off)")
    ap.add_argument("--scene-mirror", type=float, help="probability of mirroring a real scene left-right (0 = off)")
    ap.add_argument("--scene-rotate", type=float, help="turn real scenes about the vertical by up to this many degrees")
    ap.add_argument("--scene-speed", type=float, help="change real scenes' playback speed by up to this fraction (0.15)")
    ap.add_argument("--lr-g", type=float, help="generator learning rate (the paper: 2e-4)")
    ap.add_argument("--lr-d", type=float, help="discriminator learning rate (the paper: 2e-4)")
    ap.add_argument("--r1", type=float, help="R1 gradient penalty weight gamma on real windows (0 = off, the paper)")
    ap.add_argument("--mode-seeking", type=float, metavar="LAMBDA",
                    help="mode-seeking term (MSGAN) of this weight in the generator loss: the batch's halves share "
                         "labels and pay LAMBDA / (|G(z1)-G(z2)| / |z1-z2|) (0 = off, the paper; also on resume)")
    ap.add_argument("--negative-pairs", type=float, metavar="WEIGHT",
                    help="the discriminator is also shown real couples pushed further apart (--negative-push), as fake, "
                         "with this weight (negative data augmentation; two-person models; 0 = off, the paper; "
                         "also on resume)")
    ap.add_argument("--distance-match", type=float, metavar="WEIGHT",
                    help="the generator also pays WEIGHT x the 1-D Wasserstein distance (m) between its clips' partner "
                         "distances and a real batch's (two-person models; 0 = off, the paper; also on resume)")
    ap.add_argument("--facing-match", type=float, metavar="WEIGHT",
                    help="the generator also pays WEIGHT x the 1-D Wasserstein distance between how squarely its "
                         "clips' partners face each other (cosine) and a real batch's (two-person models; 0 = off, "
                         "the paper; also on resume)")
    ap.add_argument("--negative-push", type=float, nargs=2, metavar=("MIN", "MAX"),
                    help="how far the negative pairs' partners are pushed apart, uniformly MIN..MAX metres "
                         "(0.4 1.5; smaller = harder negatives; also on resume)")
    ap.add_argument("--d-time-reflect", action="store_true", default=None,
                    help="the discriminator reads each clip followed by its time-reversed copy, so that the "
                         "clip's last frames are judged like its middle (off by default, the paper)")
    ap.add_argument("--d-steps", type=int, help="discriminator steps per generator step (the paper: 4)")
    ap.add_argument("--networks", choices=["paper", "legacy"],
                    help="paper: the official code's networks (the configs' default); legacy: this project's first "
                         "networks (per-joint spectral norm, forward flow, unpadded final conv, PyTorch init). "
                         "A fresh run only: a resumed run keeps its checkpoint's networks")
    ap.add_argument("--d-spectral-norm", choices=["layer", "joint"],
                    help="with --finetune-from: the discriminator's spectral norm per layer (the paper) or per joint "
                         "(this project's first gain), whatever --networks sets for the rest")
    ap.add_argument("--pair-features", action="store_true",
                    help="the discriminator also reads each person's offset to the partner (model.d_pair_features): "
                         "a fresh run, or with --finetune-from (the new inputs' weights start at zero)")
    ap.add_argument("--finetune-from", metavar="CKPT",
                    help="start a new run from CKPT's weights (fresh optimisers and random streams, the step count goes on); "
                         "with --networks the discriminator takes that form, the generator keeps CKPT's")
    ap.add_argument("--transfer-from", metavar="CKPT",
                    help="with --config of a multi-person model: start its generator from a single-person "
                         "model's weights (T-Formers and the rest; fresh I-Formers and discriminator; transfer.py)")
    ap.add_argument("--device", default=None, help="cpu or cuda (default: cuda when available)")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--minutes", type=float, default=None,
                    help="stop (saving the checkpoint) after this much wall-clock time, e.g. a short GPU lease")
    return ap.parse_args(argv)


def out_of_time(deadline, world_size, device):
    """Past the wall-clock deadline? With several ranks, rank 0's clock decides for all, so that
    every rank stops after the same step (a rank stopping alone would leave the others waiting)."""
    late = time.time() >= deadline
    if world_size > 1 and deadline != math.inf:
        import torch.distributed as dist
        flag = torch.tensor([float(late)], device=device)
        dist.broadcast(flag, src=0)
        late = bool(flag.item())
    return late


def main(argv=None):
    args = parse_args(argv)
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    device = args.device or ("cuda" if torch.cuda.is_available() else "cpu")
    if world_size > 1:
        import torch.distributed as dist
        backend = "nccl" if device == "cuda" else "gloo"
        dist.init_process_group(backend)
        if device == "cuda":
            local = int(os.environ.get("LOCAL_RANK", "0"))
            torch.cuda.set_device(local)
            device = f"cuda:{local}"

    resume_ckpt = base_ckpt = None
    out_dir = Path(args.out) if args.out else None
    if args.minutes is not None and not args.minutes > 0:
        raise ConfigError(f"--minutes must be > 0 (got {args.minutes:g})")
    if args.resume == "auto" and not args.config and out_dir is not None and (out_dir / "last.pt").exists():
        args.resume = str(out_dir / "last.pt")     # the run folder's checkpoint holds its config
    if not args.config and not args.finetune_from and args.resume in (None, "auto"):
        raise ConfigError("--config is needed (a packaged config name or a YAML file) unless --resume CKPT, "
                          "--resume with an --out that holds last.pt, or --finetune-from CKPT gives it")
    if args.finetune_from and args.resume:
        raise ConfigError("--finetune-from starts a new run from a checkpoint's weights and --resume continues a run: give one")
    if args.transfer_from and (args.resume or args.finetune_from or not args.config):
        raise ConfigError("--transfer-from starts a new multi-person run: it needs --config (the target) and "
                          "neither --resume nor --finetune-from")
    if args.finetune_from:
        base_ckpt = load_checkpoint(args.finetune_from)
        cfg = from_checkpoint_dict(base_ckpt["config"], where=f"{args.finetune_from}: config")
    elif args.resume and args.resume != "auto":
        resume_ckpt = load_checkpoint(args.resume)
        cfg = from_checkpoint_dict(resume_ckpt["config"], where=f"{args.resume}: config")
    else:
        cfg = load_config(args.config)
    transfer_ckpt = load_checkpoint(args.transfer_from) if args.transfer_from else None
    if transfer_ckpt is not None:
        # the generator's form is the source's (its weights were trained so); the discriminator's the config's
        src_model = from_checkpoint_dict(transfer_ckpt["config"], where=f"{args.transfer_from}: config").model
        cfg.model.g_final_norm_sn = src_model.g_final_norm_sn
    out_dir = out_dir or RUNS_DIR / cfg.name
    if args.resume == "auto":
        last = out_dir / "last.pt"
        if last.exists():
            resume_ckpt = load_checkpoint(last)
            cfg = from_checkpoint_dict(resume_ckpt["config"], where=f"{last}: config")
        elif rank == 0:
            print(f"[train] --resume: no {last} yet, starting fresh", file=sys.stderr)
    # command-line settings win over the config, also over a resumed checkpoint's
    for key, value in (("bf16", args.bf16), ("threads", args.threads), ("checkpoint_every", args.checkpoint_every),
                       ("keep_every", args.keep_every), ("batch_size", args.batch_size), ("seed", args.seed),
                       ("augment", args.augment),
                       ("d_steps", args.d_steps), ("lr_g", args.lr_g), ("lr_d", args.lr_d), ("r1", args.r1),
                       ("mode_seeking", args.mode_seeking), ("negative_pairs", args.negative_pairs),
                       ("distance_match", args.distance_match), ("facing_match", args.facing_match),
                       ("d_time_reflect", args.d_time_reflect), ("scene_mirror", args.scene_mirror),
                       ("scene_rotate", args.scene_rotate), ("scene_speed", args.scene_speed)):
        if value is not None:
            setattr(cfg.train, key, value)
    if args.negative_push is not None:
        cfg.train.negative_push_min, cfg.train.negative_push_max = args.negative_push
    if args.networks is not None and base_ckpt is not None:
        discriminator_networks(cfg.model, args.networks)
    elif args.networks is not None:
        if resume_ckpt is not None:
            # cfg came from the checkpoint; the command line changes only cfg.train
            if (args.networks == "legacy") != all(getattr(cfg.model, k) == v for k, v in LEGACY_NETWORKS.items()):
                raise ConfigError(f"--networks {args.networks}: the checkpoint being resumed was trained with other "
                                  f"networks; its weights cannot change architecture (start a fresh run)")
        elif args.networks == "legacy":
            use_legacy_networks(cfg)
    if args.d_spectral_norm is not None:
        if base_ckpt is None:
            raise ConfigError("--d-spectral-norm changes the discriminator's form: only with --finetune-from CKPT")
        cfg.model.d_spectral_norm = args.d_spectral_norm
    if args.pair_features and not cfg.model.d_pair_features:
        if resume_ckpt is not None:
            raise ConfigError("--pair-features changes the discriminator's input: start a fresh run, or "
                              "--finetune-from CKPT (the new inputs start at zero weight)")
        cfg.model.d_pair_features = True
    validate(cfg)  # the command line is checked like a config file ("train.d_steps must be >= 1")
    if cfg.train.threads:
        torch.set_num_threads(cfg.train.threads)

    recorded = (resume_ckpt or base_ckpt or {}).get("dataset", {}).get("path")
    if recorded and not Path(recorded).exists():
        recorded = None   # trained in another checkout or on another machine: the config's data, here
    data_path = resolve_data_path(cfg, args.data or recorded)
    dataset = load_dataset(data_path)
    known = resume_ckpt or base_ckpt
    if known is not None and known["dataset"]["sha256"] != dataset.sha256 and rank == 0:
        print(f"[train] warning: dataset {data_path} differs from the one the checkpoint was trained on", file=sys.stderr)
    trainer = Trainer(cfg, dataset, out_dir, rank, world_size, device)
    if resume_ckpt is not None:
        trainer.load_state(resume_ckpt, source=args.resume)
    elif base_ckpt is not None:
        trainer.start_from_weights(base_ckpt, source=args.finetune_from)
    elif transfer_ckpt is not None:
        trainer.start_from_single_person(transfer_ckpt, source=args.transfer_from)
    target = args.steps if args.steps is not None else total_cycles(cfg, trainer.feeder)
    if rank == 0:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "config.json").write_text(json.dumps(to_dict(cfg), indent=1))
        print(f"[train] {cfg.name}: {Path(dataset.path).name} ({trainer.feeder.num_windows} windows), step {trainer.step} -> {target}, "
              f"bf16={trainer.bf16}, world={world_size}, out={out_dir}", file=sys.stderr)

    stop = {"flag": False}
    def on_signal(signum, frame):
        stop["flag"] = True
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    try:
        from tqdm import tqdm
        bar = tqdm(total=target, initial=trainer.step, disable=args.no_progress or rank != 0, dynamic_ncols=True, unit="step")
    except ImportError:  # pragma: no cover
        bar = None
    t_last = time.time()
    deadline = t_last + 60 * args.minutes if args.minutes is not None else math.inf
    try:
        while trainer.step < target and not stop["flag"] and not out_of_time(deadline, world_size, trainer.device):
            stats = trainer.cycle()
            now = time.time()
            trainer.wall_time += now - t_last
            stats["wall_time"] = round(trainer.wall_time, 2)
            stats["samples_per_s"] = round(cfg.train.batch_size * world_size * (cfg.train.d_steps + 1) / max(now - t_last, 1e-9), 1)
            t_last = now
            trainer.history.append(stats)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(d=f"{stats['loss_d']:.3f}", g=f"{stats['loss_g']:.3f}", sps=stats["samples_per_s"])
            if trainer.step % cfg.train.checkpoint_every == 0:
                saved = trainer.save()
                trainer.write_log_and_plot()
                if cfg.train.keep_every and trainer.step % cfg.train.keep_every == 0:
                    trainer.keep(saved)
    except DivergenceError as e:
        print(f"[train] {e}", file=sys.stderr)
        trainer.write_log_and_plot()
        return 3
    finally:
        if bar is not None:
            bar.close()
    path = trainer.save()
    trainer.write_log_and_plot()
    if rank == 0:
        why = "stopped by signal" if stop["flag"] else "done" if trainer.step >= target else f"time limit ({args.minutes:g} min) reached"
        print(f"[train] {why} at step {trainer.step}; checkpoint {path}", file=sys.stderr)
    if world_size > 1:
        import torch.distributed as dist
        diff = trainer.ranks_in_sync()
        if rank == 0:
            print(f"[train] {world_size} ranks in sync: max |weight-sum diff| = {diff:.3g}", file=sys.stderr)
        # Tear down in step: a rank that destroys its group while a peer's last collective is still
        # completing can leave gloo's worker thread joinable, and the peer aborts at exit (SIGABRT).
        del trainer
        dist.barrier()
        dist.destroy_process_group()
        if diff != 0.0:
            return 4
    return 0


if __name__ == "__main__":
    sys.exit(main())
