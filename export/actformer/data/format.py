"""The processed dataset file: one deterministic .npz per dataset (the builders are data/sources/).

Arrays in the .npz (no pickles):
  motion      (P, N, 25, 3) float32  canonical motion of all takes concatenated along frames
  take_start  (T,) int64, take_frames (T,) int64   where each take lies in `motion`
  take_name, take_split, take_style, take_info  (T,) str;  take_label (T,) int64 (-1 = extra take)
  meta        uint8 bytes of a JSON object (dataset, persons, fps, joints, limb_lengths, classes, ...)
Canonical motion (see skeleton.py): slot 0 = root position, slots 1.. = unit limb vectors; per take the
roots are centred around the origin in x and z (one shift for all persons), y kept (feet at y = 0).
The zip is written with fixed timestamps and order, so a rebuild is byte-for-byte identical.
"""
import hashlib
import io
import json
import os
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..skeleton import JOINT_NAMES, PARENTS, fk, limb_lengths, to_canonical

FPS = 30


@dataclass
class Take:
    name: str
    label: int          # class index, or -1 for an extra take that is not a class
    split: str          # 'train', 'test' or 'extra'
    motion: np.ndarray  # (P, F, 25, 3) float32 canonical
    style: str = ""
    info: str = ""

    @property
    def frames(self):
        return self.motion.shape[1]


class Dataset:
    def __init__(self, meta, takes, sha256="", path=None):
        self.meta, self.takes, self.sha256, self.path = meta, takes, sha256, path
        self.class_names = [c["name"] for c in meta["classes"]]
        self.limb_lengths = np.asarray(meta["limb_lengths"], dtype=np.float32)
        self.persons = int(meta["persons"])
        self.fps = int(meta["fps"])
        self.name = meta["dataset"]

    @property
    def num_classes(self):
        return len(self.class_names)

    def split(self, split):
        return [t for t in self.takes if t.split == split]

    def joints(self, take):
        """World joint positions (P, F, 25, 3) of a take, by FK with the dataset's mean limb lengths."""
        return fk(take.motion, self.limb_lengths)

    def __repr__(self):
        return f"Dataset({self.name!r}, persons={self.persons}, classes={self.num_classes}, takes={len(self.takes)})"


# --------------------------------------------------------------------------- file format

def _npy_bytes(arr):
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(arr), allow_pickle=False)
    return buf.getvalue()


def write_npz(path, arrays):
    """Deterministic, atomic .npz: fixed zip timestamps and order; temp file + os.replace."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            with zipfile.ZipFile(f, "w") as zf:
                for key, arr in arrays.items():  # insertion order is the file order
                    zi = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                    zi.compress_type = zipfile.ZIP_DEFLATED
                    zi.external_attr = 0o644 << 16
                    zf.writestr(zi, _npy_bytes(arr), compresslevel=9)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def canonicalise_take(joints):
    """World joints (P, F, 25, 3) -> canonical float32, roots centred in x and z over the take."""
    joints = np.array(joints, dtype=np.float64)
    centre = joints[:, :, 0, :].reshape(-1, 3).mean(axis=0)
    joints[..., 0] -= centre[0]
    joints[..., 2] -= centre[2]
    return to_canonical(joints).astype(np.float32)


def write_dataset(path, takes, meta, joints_for_lengths):
    """takes: list of Take with canonical motion; joints_for_lengths: list of (P, F, 25, 3) world joints
    (the mean limb lengths are taken over all their frames)."""
    persons = {t.motion.shape[0] for t in takes}
    assert len(persons) == 1, f"mixed person counts {persons}"
    lengths = np.concatenate([limb_lengths(j).reshape(-1, len(JOINT_NAMES)) for j in joints_for_lengths])
    meta = dict(meta)
    meta["limb_lengths"] = [round(float(x), 6) for x in lengths.mean(axis=0)]
    meta["limb_lengths"][0] = 0.0
    frames = np.array([t.frames for t in takes], dtype=np.int64)
    arrays = {
        "motion": np.concatenate([t.motion for t in takes], axis=1).astype(np.float32),
        "take_start": np.concatenate([[0], np.cumsum(frames)[:-1]]).astype(np.int64),
        "take_frames": frames,
        "take_name": np.array([t.name for t in takes], dtype=str),
        "take_label": np.array([t.label for t in takes], dtype=np.int64),
        "take_split": np.array([t.split for t in takes], dtype=str),
        "take_style": np.array([t.style for t in takes], dtype=str),
        "take_info": np.array([t.info for t in takes], dtype=str),
        "meta": np.frombuffer(json.dumps(meta, indent=1, sort_keys=True).encode(), dtype=np.uint8),
    }
    write_npz(path, arrays)


def file_sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def load_dataset(path):
    """Load a dataset .npz written by write_dataset -> Dataset (.meta, .takes, .class_names, ...)."""
    path = str(path)
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(bytes(z["meta"]).decode())
        motion = z["motion"]
        cols = {k: z[k] for k in ("take_start", "take_frames", "take_name", "take_label", "take_split",
                                  "take_style", "take_info")}
    takes = []
    for i in range(len(cols["take_name"])):
        s, n = int(cols["take_start"][i]), int(cols["take_frames"][i])
        takes.append(Take(str(cols["take_name"][i]), int(cols["take_label"][i]), str(cols["take_split"][i]),
                          motion[:, s:s + n], str(cols["take_style"][i]), str(cols["take_info"][i])))
    return Dataset(meta, takes, file_sha256(path), path)


def common_meta(name, persons):
    """The meta keys every dataset file has (a builder adds classes, sources, licence, ...)."""
    return {
        "dataset": name, "persons": persons, "fps": FPS, "format_version": 1,
        "joints": [{"index": i, "name": n, "parent": p} for i, (n, p) in enumerate(zip(JOINT_NAMES, PARENTS))],
        "representation": "canonical: slot 0 root position (m), slots 1..24 unit vectors parent->joint; "
                          "roots centred in x,z per take; feet on y=0 (5th percentile of the lowest foot)",
        "build_command": f"python -m actformer.data build {name} --src <shared/data> --out datasets/{name}.npz",
    }
