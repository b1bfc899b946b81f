"""Shared test helpers: small synthetic datasets in the real file format, one CPU thread.
Helper modules beside this file (bvh_helpers.py) are importable by name in any import mode."""
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

torch.set_num_threads(1)
sys.path.insert(0, str(Path(__file__).parent))

# A rough standing NTU-25 pose (metres, Y up), used to build synthetic motion.
REST_POSE = np.array([
    [0, 1.00, 0], [0, 1.25, 0], [0, 1.55, 0], [0, 1.65, 0],            # spine base/mid, neck, head
    [0.18, 1.48, 0], [0.20, 1.20, 0], [0.22, 0.95, 0], [0.22, 0.90, 0],  # left arm
    [-0.18, 1.48, 0], [-0.20, 1.20, 0], [-0.22, 0.95, 0], [-0.22, 0.90, 0],
    [0.09, 0.95, 0], [0.10, 0.52, 0], [0.10, 0.08, 0], [0.10, 0.0, 0.1],  # left leg
    [-0.09, 0.95, 0], [-0.10, 0.52, 0], [-0.10, 0.08, 0], [-0.10, 0.0, 0.1],
    [0, 1.50, 0], [0.22, 0.82, 0], [0.25, 0.90, 0.03], [-0.22, 0.82, 0], [-0.25, 0.90, 0.03],
], dtype=np.float64)


def synthetic_joints(persons, frames, label, rng, root_sway=0.0):
    """(P, F, 25, 3) world joints: class `label` waves the arms at its own frequency; with
    `root_sway` (m) every body also sways sideways at 0.5 Hz."""
    t = np.arange(frames) / 30.0
    out = np.repeat(REST_POSE[None, None], persons, 0).repeat(frames, 1).copy()
    out[:, :, :, 0] += root_sway * np.sin(2 * np.pi * 0.5 * t)[None, :, None]
    freq = 0.5 + label
    for p in range(persons):
        out[p, :, :, 0] += 0.8 * p - 0.4 * (persons - 1)
        phase = rng.uniform(0, 2 * np.pi)
        for arm in (range(5, 8), range(9, 12), (21, 22, 23, 24)):
            for j in arm:
                out[p, :, j, 1] += 0.15 * np.sin(2 * np.pi * freq * t + phase)
    return out


def make_dataset(path, persons=1, num_classes=2, takes_per_class=3, frames=90, seed=0, root_sway=0.0):
    from actformer.data.format import Take, canonicalise_take, common_meta, write_dataset
    rng = np.random.default_rng(seed)
    takes, worlds = [], []
    for c in range(num_classes):
        for k in range(takes_per_class):
            joints = synthetic_joints(persons, frames, c, rng, root_sway)
            worlds.append(joints)
            split = "test" if k == takes_per_class - 1 and takes_per_class > 1 else "train"
            takes.append(Take(f"c{c}_t{k}", c, split, canonicalise_take(joints)))
    meta = common_meta("synthetic", persons)
    meta.update(classes=[{"index": c, "name": f"class{c}", "label": f"Class {c}"} for c in range(num_classes)],
                sources=[], licence="test data", attribution="synthetic")
    write_dataset(path, takes, meta, worlds)
    return path


@pytest.fixture
def tiny_dataset(tmp_path):
    return lambda **kw: make_dataset(tmp_path / f"tiny-{len(list(tmp_path.iterdir()))}.npz", **kw)


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    """Caches the code keeps under ~/.cache (evaluation features) go to a test folder instead."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path_factory.mktemp("xdg-cache")))
