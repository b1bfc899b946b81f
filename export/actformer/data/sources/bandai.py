"""Bandai-Namco Motiondataset-1 recipe: one person, 16 everyday actions in several styles."""
from pathlib import Path

from .common import build_from_bvh, read_tsv

BANDAI_ACK = ("Bandai-Namco-Research-Motiondataset-1, (c) 2022 Bandai Namco Research Inc., licensed under "
              "CC BY-NC 4.0 (https://creativecommons.org/licenses/by-nc/4.0/): attribution required, "
              "non-commercial use only. Converted to the NTU-25 skeleton (changes were made).")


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
    rows = read_tsv(src / "labels.tsv")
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
