"""The processed dataset file: one deterministic .npz per dataset, and the builders for the BVH ones.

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

from ..skeleton import JOINT_NAMES, PARENTS, limb_lengths, to_canonical

FPS = 30
CMU_ACK = ("The data used in this project was obtained from mocap.cs.cmu.edu. "
           "The database was created with funding from NSF EIA-0196217.")
BANDAI_ACK = ("Bandai-Namco-Research-Motiondataset-1, (c) 2022 Bandai Namco Research Inc., licensed under "
              "CC BY-NC 4.0 (https://creativecommons.org/licenses/by-nc/4.0/): attribution required, "
              "non-commercial use only. Converted to the NTU-25 skeleton (changes were made).")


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
        from ..skeleton import fk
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


# --------------------------------------------------------------------------- builders (BVH sources)

def default_src():
    """shared/data next to the repository (…/main/export/actformer/data -> …/shared/data)."""
    here = Path(__file__).resolve()
    for up in here.parents:
        cand = up / "shared" / "data"
        if cand.is_dir():
            return cand
        cand = up.parent / "shared" / "data"
        if cand.is_dir():
            return cand
    return here.parents[4] / "shared" / "data"


def _read_tsv(path):
    """Tab-separated table with a header; stray '\r' anywhere (the salsa pairs.tsv has some) is dropped."""
    lines = [l for l in Path(path).read_bytes().decode().replace("\r", "").split("\n") if l.strip()]
    head = lines[0].split("\t")
    return [dict(zip(head, l.split("\t"))) for l in lines[1:]]


def _source(src, rel):
    return {"path": str(rel), "sha256": file_sha256(Path(src) / rel)}


def _progress(items, desc):
    try:
        from tqdm import tqdm
        return tqdm(items, desc=desc, leave=False)
    except ImportError:  # pragma: no cover
        return items


def _common_meta(name, persons):
    return {
        "dataset": name, "persons": persons, "fps": FPS, "format_version": 1,
        "joints": [{"index": i, "name": n, "parent": p} for i, (n, p) in enumerate(zip(JOINT_NAMES, PARENTS))],
        "representation": "canonical: slot 0 root position (m), slots 1..24 unit vectors parent->joint; "
                          "roots centred in x,z per take; feet on y=0 (5th percentile of the lowest foot)",
        "build_command": f"python -m actformer.data build {name} --src <shared/data> --out datasets/{name}.npz",
    }


def build_takes(src, jobs, drop_first=False, desc="build"):
    """jobs: (name, label, split, [BVH paths relative to src, one per person], info[, style]).
    Returns (takes, world joints per take, source records with SHA-256)."""
    from .mapping import load_take
    takes, worlds, sources = [], [], []
    for job in _progress(jobs, desc):
        name, label, split, rels, info = job[:5]
        joints, _ = load_take([Path(src) / r for r in rels], drop_first=drop_first)
        worlds.append(joints)
        takes.append(Take(name, label, split, canonicalise_take(joints), job[5] if len(job) > 5 else "", info))
        sources += [_source(src, r) for r in rels]
    return takes, worlds, sources


def build_from_bvh(out, name, persons, classes, jobs, src, drop_first=False, **meta):
    """Generic BVH dataset build. classes: [(name, readable label)]; jobs as in build_takes;
    meta: extra JSON keys (split_rule, licence, attribution, ...)."""
    takes, worlds, sources = build_takes(src, jobs, drop_first=drop_first, desc=name)
    full = _common_meta(name, persons)
    full.update({"classes": [{"index": i, "name": c, "label": l} for i, (c, l) in enumerate(classes)],
                 "extra_takes": [{"name": t.name, "info": t.info, "frames": t.frames} for t in takes if t.label < 0],
                 "sources": sources})
    full.update(meta)
    write_dataset(out, takes, full, worlds)
    return out


CMU_TEST_SALSA = ("salsa_13", "salsa_14", "salsa_15")


def build_cmu_2p(src, out):
    """Two persons: CMU salsa (subjects 60+61, one class) + the shake-hands take (18+19) as an extra."""
    src = Path(src)
    pairs = _read_tsv(src / "cmu_salsa_pairs" / "pairs.tsv")
    jobs = [(r["pair_id"], 0, "test" if r["pair_id"] in CMU_TEST_SALSA else "train",
             [Path("cmu_salsa_pairs") / r["file_A"], Path("cmu_salsa_pairs") / r["file_B"]],
             f"CMU {r['cmu_trial_A']} + {r['cmu_trial_B']}: {r['description']}") for r in pairs]
    for r in _read_tsv(src / "cmu_interaction_pairs" / "pairs.tsv"):
        jobs.append((f"{r['label']}_{r['pair_id']}", -1, "extra",
                     [Path("cmu_interaction_pairs") / "bvh" / f"{r['trial_A']}.bvh.gz",
                      Path("cmu_interaction_pairs") / "bvh" / f"{r['trial_B']}.bvh.gz"],
                     f"CMU {r['trial_A']} + {r['trial_B']}: {r['label']} (extra take, not a class)"))
    return build_from_bvh(
        out, "cmu-2p", 2, [("salsa", "salsa dance (couple)")], jobs, src, drop_first=True,  # frame 1 = T-pose
        split_rule="by take: salsa_13, salsa_14, salsa_15 -> test, the other 11 salsa takes -> train; "
                   "the shake-hands take (2.5 s, too short to learn and test a class) is kept as an "
                   "extra take with label -1 and split 'extra'",
        source_notes="CMU 60/61 salsa (cgspeed Daz BVH, cm) via papagina/Auto_Conditioned_RNN_motion@fbb7f64; "
                     "CMU 18_01/19_01 (cgspeed MotionBuilder BVH, 0.056444 m/unit) via "
                     "jeroenvanboxtel/BioMotionToolbox@55d5487. 120 fps -> 30 fps by taking every 4th frame "
                     "after dropping the T-pose frame 1.",
        licence="CMU Graphics Lab Motion Capture Database terms (mocap.cs.cmu.edu): free for all uses, "
                "including research and inclusion in commercial products; the data may not be resold "
                "directly, even in converted form; acknowledgement requested",
        attribution=CMU_ACK)


BANDAI_TEST_STYLES = ("happy", "old")
BANDAI_READABLE = {
    "walk": "walk", "run": "run", "dash": "dash", "walk-back": "walk backwards", "walk-left": "walk to the left",
    "walk-right": "walk to the right", "bow": "bow", "bye": "wave goodbye (one hand)",
    "byebye": "wave goodbye (both hands)", "guide": "guide (show the way)", "respond": "respond (raise a hand)",
    "call": "call someone over", "punch": "punch", "kick": "kick", "slash": "slash (sword)",
    "dance-short": "dance (short)",
}


def build_bandai_1p(src, out):
    """One person: Bandai-Namco Motiondataset-1, the 16 contents as classes, style as metadata."""
    src = Path(src) / "bandai_namco_motiondataset1"
    rows = _read_tsv(src / "labels.tsv")
    present = {r["content"] for r in rows}
    order = [l.strip().removeprefix("dataset-1_") for l in open(src / "cfg" / "content_label.txt") if l.strip()]
    classes = [c for c in order if c in present]  # cfg order; dance-long is absent from the snapshot
    assert len(classes) == 16, classes
    jobs = []
    for r in sorted(rows, key=lambda r: r["file"]):
        name = Path(r["file"]).name.removeprefix("dataset-1_").removesuffix(".bvh.gz")
        split = "test" if r["style"] in BANDAI_TEST_STYLES else "train"
        jobs.append((name, classes.index(r["content"]), split, [Path("bandai_namco_motiondataset1") / r["file"]],
                     f"content {r['content']}, style {r['style']}", r["style"]))
    return build_from_bvh(
        out, "bandai-1p", 1, [(c, BANDAI_READABLE[c]) for c in classes], jobs, src.parent,
        styles=sorted({r["style"] for r in rows}),
        split_rule=f"by take: styles {', '.join(BANDAI_TEST_STYLES)} -> test, all other styles -> train "
                   "(contents that only exist in the normal style are train-only)",
        source_notes="BandaiNamcoResearchInc/Bandai-Namco-Research-Motiondataset@74ead3b, "
                     "dataset/Bandai-Namco-Research-Motiondataset-1 (30 fps, cm). No fingers: hand, hand tip, "
                     "thumb and head centre are extrapolated in the hand/head joint frames.",
        licence="CC BY-NC 4.0 (non-commercial)",
        attribution=BANDAI_ACK)


def _ntu(persons):
    def build(src, out):
        from .ntu import build_ntu_dataset  # written separately; imported only when asked for
        build_ntu_dataset(src, out, persons)  # writes `out`; returns the spec dict
        return out
    return build


BUILDERS = {"cmu-2p": build_cmu_2p, "bandai-1p": build_bandai_1p, "ntu120-2p": _ntu(2), "ntu120-1p": _ntu(1)}


def build(name, src=None, out=None):
    if name not in BUILDERS:
        raise ValueError(f"unknown dataset {name!r}; choose from {', '.join(BUILDERS)}")
    src = Path(src) if src else default_src()
    out = Path(out) if out else Path("datasets") / f"{name}.npz"
    return BUILDERS[name](src, out)
