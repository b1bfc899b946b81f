"""Random fixed-length crops of a dataset, in the layout the networks take: (P*3, 25, T).

Channel index = person * 3 + xyz, from the canonical motion (root position + unit limb vectors);
each crop's roots are re-centred around the origin in x and z (one shift for all persons).
An "epoch" is `num_windows` crops: the number of non-overlapping T-frame windows in the split.
"""
import numpy as np
import torch


class Feeder:
    def __init__(self, dataset, split="train", frames=60, class_balanced=False, seed=0, names=None):
        """names: keep only the takes of `split` with these names (a validation carve, a half)."""
        if isinstance(dataset, (str, bytes)) or hasattr(dataset, "__fspath__"):
            from .dataset import load_dataset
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

    def __len__(self):
        return self.num_windows

    def windows_per_class(self):
        out = np.zeros(self.num_classes, dtype=np.int64)
        for t in self.takes:
            out[t.label] += t.frames // self.frames
        return out

    def crop(self, take_index, start):
        """One crop (P*3, 25, T) float32 and its label."""
        t = self.takes[take_index]
        m = np.array(t.motion[:, start:start + self.frames], dtype=np.float32)  # (P, T, 25, 3)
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
        starts = (rng.random(batch_size) * self.starts[takes]).astype(np.int64)
        xs, ys = zip(*(self.crop(int(k), int(s)) for k, s in zip(takes, starts)))
        return torch.from_numpy(np.stack(xs)), torch.tensor(ys, dtype=torch.int64)

    def epoch(self, batch_size, rng=None):
        """Yield ceil(num_windows / batch_size) random batches: one "epoch" of the split."""
        for _ in range(-(-self.num_windows // batch_size)):
            yield self.sample_batch(batch_size, rng if rng is not None else self.rng)
