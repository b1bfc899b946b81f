"""What the BVH recipes share: where the raw data lives, the take jobs, one BVH dataset build."""
from pathlib import Path

from ...paths import repo_root
from ..format import Take, canonicalise_take, common_meta, file_sha256, write_dataset
from ..mapping import load_take


def default_src():
    """shared/data next to the repository (…/main/… -> …/shared/data)."""
    here = Path(__file__).resolve()
    for up in here.parents:
        cand = up / "shared" / "data"
        if cand.is_dir():
            return cand
        cand = up.parent / "shared" / "data"
        if cand.is_dir():
            return cand
    return repo_root().parent / "shared" / "data"


def read_tsv(path):
    """Tab-separated table with a header; stray '\r' anywhere (the salsa pairs.tsv has some) is dropped."""
    lines = [l for l in Path(path).read_bytes().decode().replace("\r", "").split("\n") if l.strip()]
    head = lines[0].split("\t")
    return [dict(zip(head, l.split("\t"))) for l in lines[1:]]


def source_record(src, rel):
    return {"path": str(rel), "sha256": file_sha256(Path(src) / rel)}


def progress(items, desc):
    try:
        from tqdm import tqdm
        return tqdm(items, desc=desc, leave=False)
    except ImportError:  # pragma: no cover
        return items


def build_takes(src, jobs, drop_first=False, desc="build", trim=None):
    """jobs: (name, label, split, [BVH paths relative to src, one per person], info[, style]).
    trim(name, label, world joints (P, F, 25, 3)) -> (start, stop) keeps only those frames of a take
    (None: all); the skeleton's limb lengths still come from every frame.
    Returns (takes, world joints per take, source records with SHA-256, {name: [start, stop, frames]}
    of the takes trimmed)."""
    takes, worlds, sources, trims = [], [], [], {}
    for job in progress(jobs, desc):
        name, label, split, rels, info = job[:5]
        joints, _ = load_take([Path(src) / r for r in rels], drop_first=drop_first)
        worlds.append(joints)
        span = trim(name, label, joints) if trim else None
        if span is not None and tuple(span) != (0, joints.shape[1]):
            start, stop = (int(v) for v in span)
            trims[name] = [start, stop, int(joints.shape[1])]
            joints = joints[:, start:stop]
        takes.append(Take(name, label, split, canonicalise_take(joints), job[5] if len(job) > 5 else "", info))
        sources += [source_record(src, r) for r in rels]
    return takes, worlds, sources, trims


def build_from_bvh(out, name, persons, classes, jobs, src, drop_first=False, trim=None, trim_rule=None, **meta):
    """Generic BVH dataset build. classes: [(name, readable label)]; jobs and trim as in
    build_takes (trim_rule: what the trim does, in words, for the metadata); meta: extra JSON keys
    (split_rule, licence, attribution, ...)."""
    takes, worlds, sources, trims = build_takes(src, jobs, drop_first=drop_first, desc=name, trim=trim)
    full = common_meta(name, persons)
    full.update({"classes": [{"index": i, "name": c, "label": l} for i, (c, l) in enumerate(classes)],
                 "extra_takes": [{"name": t.name, "info": t.info, "frames": t.frames} for t in takes if t.label < 0],
                 "sources": sources})
    if trim is not None:
        full["trim"] = {"rule": trim_rule or "", "takes": trims}
    full.update(meta)
    write_dataset(out, takes, full, worlds)
    return out
