"""Writing small BVH files in the Bandai-Namco convention, for the BVH and dataset tests
(importable from every test module: conftest.py puts this folder on sys.path)."""
import numpy as np


def bandai_like_spec(names_override=None):
    """A tiny Bandai-convention file: the 22 joint names, 6 channels each, 3 frames."""
    spec = [("joint_Root", None, (0, 0, 0)), ("Hips", "joint_Root", (0, 90, 0)), ("Spine", "Hips", (0, 15, 0)),
            ("Chest", "Spine", (0, 10, 0)), ("Neck", "Chest", (0, 16, 0)), ("Head", "Neck", (0, 6, 0))]
    for s, x in (("L", 1), ("R", -1)):  # listed in depth-first order, as write_bvh writes them
        spec += [(f"Shoulder_{s}", "Chest", (x * 5, 13, 0)), (f"UpperArm_{s}", f"Shoulder_{s}", (x * 5, 0, 0)),
                 (f"LowerArm_{s}", f"UpperArm_{s}", (x * 24, 0, 0)), (f"Hand_{s}", f"LowerArm_{s}", (x * 22, 0, 0))]
    for s, x in (("L", 1), ("R", -1)):
        spec += [(f"UpperLeg_{s}", "Hips", (x * 7, -2, 0)), (f"LowerLeg_{s}", f"UpperLeg_{s}", (0, -39, 0)),
                 (f"Foot_{s}", f"LowerLeg_{s}", (0, -41, 0)), (f"Toes_{s}", f"Foot_{s}", (0, -6, 11))]
    if names_override:
        spec = [(names_override.get(n, n), names_override.get(p, p), o) for n, p, o in spec]
    return spec


def write_bvh(spec, motion_rows, frame_time=1 / 30):
    """spec: [(name, parent, offset)] parents first, 6 channels each -> BVH text."""
    children = {}
    for n, p, _ in spec:
        children.setdefault(p, []).append(n)
    off = {n: o for n, _, o in spec}
    out = ["HIERARCHY"]

    def emit(n, depth, root=False):
        ind = "  " * depth
        out.append(f"{ind}{'ROOT' if root else 'JOINT'} {n}")
        out.append(f"{ind}{{")
        out.append(f"{ind}  OFFSET {' '.join(map(str, off[n]))}")
        out.append(f"{ind}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        for c in children.get(n, []):
            emit(c, depth + 1)
        if n not in children:
            out.extend([f"{ind}  End Site", f"{ind}  {{", f"{ind}    OFFSET 0 0 0", f"{ind}  }}"])
        out.append(f"{ind}}}")

    emit(children[None][0], 0, root=True)
    assert [l.split()[1] for l in out if l.split()[0] in ("ROOT", "JOINT")] == [n for n, _, _ in spec]
    out += ["MOTION", f"Frames: {len(motion_rows)}", f"Frame Time: {frame_time:.7f}"]
    out += [" ".join(f"{v:.6f}" for v in row) for row in motion_rows]
    return "\n".join(out) + "\n"


def bandai_motion(spec, frames, seed=0, root=(0.0, 0.0, 0.0)):
    """Rows with each joint's position channels = its offset (Bandai style) and small random rotations."""
    rng = np.random.default_rng(seed)
    rows = []
    for f in range(frames):
        row = []
        for n, _, o in spec:
            pos = np.array(o, float) + (np.array(root) + [0.5 * f, 0, 0] if n == "Hips" else 0)
            rot = rng.normal(0, 4, 3) if n != "joint_Root" else np.zeros(3)
            row += list(pos) + list(rot)
        rows.append(row)
    return rows
