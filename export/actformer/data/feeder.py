"""Random fixed-length crops of a dataset, in the layout the networks take: (P*3, 25, T).

Channel index = person * 3 + xyz, from the canonical motion (root position + unit limb vectors);
each crop's roots are re-centred around the origin in x and z (one shift for all persons).
An "epoch" is `num_windows` crops: the number of non-overlapping T-frame windows in the split.

Scene augmentation (off unless asked; it changes what the generator learns to make, so each option
is one that keeps a scene plausible): a left-right mirror image of the whole scene, a turn of the
whole scene about the vertical, and a playback-speed change by resampling a longer or shorter crop.
"""
from dataclasses import dataclass

import numpy as np
import torch

from ..skeleton import MIRROR_PERMUTATION
from .format import load_dataset


@dataclass
class SceneAugment:
    mirror: float = 0.0   # probability of a left-right mirror image (x negated, left/right joints swapped)
    rotate: float = 0.0   # the whole scene turned about the vertical by up to this many degrees
    speed: float = 0.0    # playback speed changed by up to this fraction (0.15: 0.85x to 1.15x)

    def __bool__(self):
        return bool(self.mirror or self.rotate or self.speed)


def mirror_scene(m):
    """(P, T, 25, 3) canonical motion -> its mirror image: x negated for the roots and every limb
    vector, left and right joints swapped (the skeleton maps onto itself)."""
    out = m[:, :, MIRROR_PERMUTATION].copy()
    out[..., 0] *= -1.0
    return out


def rotate_scene(m, angle):
    """Turn (P, T, 25, 3) canonical motion about the vertical (y) axis through the origin."""
    c, s = np.cos(angle), np.sin(angle)
    out = m.copy()
    out[..., 0] = c * m[..., 0] + s * m[..., 2]
    out[..., 2] = -s * m[..., 0] + c * m[..., 2]
    return out


def resample_time(m, frames):
    """(P, L, 25, 3) canonical motion -> `frames` frames over the same time span: roots linearly
    interpolated, limb vectors interpolated and renormalised to unit length."""
    src = np.linspace(0.0, m.shape[1] - 1, frames)
    i0 = np.floor(src).astype(np.int64).clip(0, m.shape[1] - 1)
    i1 = (i0 + 1).clip(0, m.shape[1] - 1)
    w = (src - i0)[None, :, None, None].astype(m.dtype)
    out = (1 - w) * m[:, i0] + w * m[:, i1]
    limbs = out[:, :, 1:]
    out[:, :, 1:] = limbs / np.maximum(np.linalg.norm(limbs, axis=-1, keepdims=True), 1e-8)
    return out


class Feeder:
    def __init__(self, dataset, split="train", frames=60, class_balanced=False, seed=0, names=None, scene=None):
        """names: keep only the takes of `split` with these names (a validation carve, a half).
        scene: a SceneAugment for the batches of sample_batch (None: the takes as recorded)."""
        if isinstance(dataset, (str, bytes)) or hasattr(dataset, "__fspath__"):
            dataset = load_dataset(dataset)
        self.dataset, self.split, self.frames = dataset, split, frames
        self.class_balanced = class_balanced
        self.takes = [t for t in dataset.takes if t.split == split and t.label >= 0 and t.frames >= frames
                      and (names is None or t.name in names)]
        if not self.takes:
            which = f"'{split}' takes" + (f" named {sorted(names)[:5]}..." if names is not None else "")
            raise ValueError(f"{dataset.name}: no {which} with a label and >= {frames} frames")
        self.persons = dataset.persons
        self.num_classes = dataset.num_classes
        self.labels = np.array([t.label for t in self.takes], dtype=np.int64)
        # crops start uniformly over all valid start frames: a take weighs by its number of starts
        self.starts = np.array([t.frames - frames + 1 for t in self.takes], dtype=np.int64)
        self.num_windows = int(sum(t.frames // frames for t in self.takes))
        self.rng = np.random.default_rng(seed)
        self.scene = scene if scene else None

    def __len__(self):
        return self.num_windows

    def windows_per_class(self):
        out = np.zeros(self.num_classes, dtype=np.int64)
        for t in self.takes:
            out[t.label] += t.frames // self.frames
        return out

    def crop(self, take_index, start, length=None, mirror=False, angle=0.0):
        """One crop (P*3, 25, T) float32 and its label: `length` recorded frames from `start`
        (resampled to T when it is not T), mirrored and turned as asked, roots re-centred."""
        t = self.takes[take_index]
        length = length or self.frames
        m = np.array(t.motion[:, start:start + length], dtype=np.float32)  # (P, L, 25, 3)
        if length != self.frames:
            m = resample_time(m, self.frames)
        if mirror:
            m = mirror_scene(m)
        if angle:
            m = rotate_scene(m, angle).astype(np.float32)
        centre = m[:, :, 0, :].reshape(-1, 3).mean(axis=0)
        m[:, :, 0, 0] -= centre[0]
        m[:, :, 0, 2] -= centre[2]
        x = m.transpose(0, 3, 2, 1).reshape(self.persons * 3, m.shape[2], self.frames)  # (P*3, 25, T)
        return x, int(t.label)

    def _pick_takes(self, n, rng):
        if self.class_balanced:  # uniform class, then a take of it by its number of starts
            present = np.unique(self.labels)
            cls = rng.choice(present, size=n)
            out = np.empty(n, dtype=np.int64)
            for c in present:
                idx = np.flatnonzero(self.labels == c)
                sel = cls == c
                out[sel] = rng.choice(idx, size=int(sel.sum()), p=self.starts[idx] / self.starts[idx].sum())
            return out
        return rng.choice(len(self.takes), size=n, p=self.starts / self.starts.sum())

    def sample_batch(self, batch_size, rng=None):
        """(x float32 [B, P*3, 25, T], y int64 [B]). rng: np.random.Generator, torch.Generator, an int
        seed, or None (the feeder's own generator, seeded at construction)."""
        if rng is None:
            rng = self.rng
        elif isinstance(rng, torch.Generator):  # derive a numpy generator from the torch one
            rng = np.random.default_rng(int(torch.randint(0, 2**62, (1,), generator=rng)))
        elif not isinstance(rng, np.random.Generator):
            rng = np.random.default_rng(rng)
        takes = self._pick_takes(batch_size, rng)
        if not self.scene:  # the same random stream as before scene augmentation existed
            starts = (rng.random(batch_size) * self.starts[takes]).astype(np.int64)
            xs, ys = zip(*(self.crop(int(k), int(s)) for k, s in zip(takes, starts)))
            return torch.from_numpy(np.stack(xs)), torch.tensor(ys, dtype=torch.int64)
        sc = self.scene
        u = rng.random((batch_size, 4))
        frames_of = np.array([t.frames for t in self.takes])[takes]
        lengths = np.rint(self.frames * (1 + sc.speed * (2 * u[:, 0] - 1))).astype(np.int64)
        lengths = np.minimum(lengths, frames_of)           # a short take plays at most at its own length
        starts = (u[:, 1] * (frames_of - lengths + 1)).astype(np.int64)
        mirror = u[:, 2] < sc.mirror
        angles = np.deg2rad(sc.rotate) * (2 * u[:, 3] - 1)
        xs, ys = zip(*(self.crop(int(k), int(s), int(n), bool(f), float(a))
                       for k, s, n, f, a in zip(takes, starts, lengths, mirror, angles)))
        return torch.from_numpy(np.stack(xs)), torch.tensor(ys, dtype=torch.int64)

    def epoch(self, batch_size, rng=None):
        """Yield ceil(num_windows / batch_size) random batches: one "epoch" of the split."""
        for _ in range(-(-self.num_windows // batch_size)):
            yield self.sample_batch(batch_size, rng if rng is not None else self.rng)
