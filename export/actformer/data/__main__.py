"""python -m actformer.data build NAME [--src DIR] [--out FILE]
   python -m actformer.data show FILE [--png OUT.png] [--gif OUT.gif] [--take NAME] [--class NAME]"""
import argparse
import sys

from .build import build
from .format import load_dataset


def summary(ds, frames=60):
    """Readable summary: classes, takes, windows and hours per class and split, extra takes."""
    m = ds.meta
    lines = [f"{ds.name}: {ds.persons} person(s), {ds.num_classes} classes, {len(ds.takes)} takes, "
             f"{m['fps']} fps, sha256 {ds.sha256[:16]}", f"split: {m.get('split_rule', '?')}"]
    lines.append(f"{'class':<14} {'label':<28} " + " ".join(f"{s + ' takes/frames/win/min':>28}" for s in ("train", "test")))
    for c in m["classes"]:
        row = f"{c['name']:<14} {c['label'][:28]:<28} "
        for split in ("train", "test"):
            ts = [t for t in ds.takes if t.label == c["index"] and t.split == split]
            f = sum(t.frames for t in ts)
            w = sum(t.frames // frames for t in ts)
            row += f"{len(ts):>9} {f:>7} {w:>5} {f / ds.fps / 60:>5.2f}"
        lines.append(row)
    total = sum(t.frames for t in ds.takes)
    lines.append(f"total: {total} frames = {total / ds.fps / 3600:.3f} h per person; "
                 f"{sum(t.frames // frames for t in ds.takes if t.label >= 0)} {frames}-frame windows in classes")
    for t in ds.takes:
        if t.label < 0:
            lines.append(f"extra take (label -1, not a class): {t.name}, {t.frames} frames "
                         f"({t.frames / ds.fps:.1f} s) — {t.info}")
    lines.append(f"limb lengths (m): {[round(float(x), 3) for x in ds.limb_lengths]}")
    lines.append(f"licence: {m.get('licence')}\nattribution: {m.get('attribution')}")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m actformer.data")
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="build a processed dataset .npz")
    b.add_argument("name", help="cmu-2p, bandai-1p, ntu120-2p or ntu120-1p")
    b.add_argument("--src", default=None, help="source data folder (default: ../shared/data of the repo)")
    b.add_argument("--out", default=None, help="output .npz (default: datasets/NAME.npz)")
    s = sub.add_parser("show", help="summarise a dataset and render a sample")
    s.add_argument("file")
    s.add_argument("--png")
    s.add_argument("--gif")
    s.add_argument("--take")
    s.add_argument("--class", dest="cls")
    s.add_argument("--frames", type=int, default=60, help="window length for the stats and the render")
    a = ap.parse_args(argv)
    if a.cmd == "build":
        try:
            out = build(a.name, a.src, a.out)
        except ValueError as e:  # an unknown name, a bad source file: the message says which
            sys.exit(f"error: {e}")
        print(summary(load_dataset(out)))
        print(f"wrote {out}")
        return
    ds = load_dataset(a.file)
    print(summary(ds, a.frames))
    if a.png or a.gif:
        takes = ds.takes
        if a.take:
            takes = [t for t in takes if t.name == a.take]
        if a.cls:
            takes = [t for t in takes if t.label >= 0 and ds.class_names[t.label] == a.cls]
        if not takes:
            sys.exit("no take matches --take/--class")
        t = takes[0]
        joints = ds.joints(t)
        start = max(0, (t.frames - a.frames) // 2)
        clip = joints[:, start:start + a.frames]
        cls = ds.class_names[t.label] if t.label >= 0 else "extra"
        title = f"{ds.name} · {t.name} ({cls}) · frames {start}-{start + clip.shape[1] - 1}"
        from .render import render_gif, render_strip
        if a.png:
            print("wrote", render_strip(clip, a.png, title=title))
        if a.gif:
            print("wrote", render_gif(joints[:, start:start + 4 * a.frames], a.gif, title=title))


if __name__ == "__main__":
    main()
