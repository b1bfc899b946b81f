"""Writers for generated motion: JSON (joints), NPY, and BVH (one file per person, rotations
derived from joint positions). The browser writes the same formats (src/exporters.ts)."""
import io
import json
from pathlib import Path

import numpy as np

from .skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS

# Rest (T-pose) direction of each limb parent -> joint, person facing +z, their left = +x.
_S = 2 ** -0.5
REST_DIRS = np.array([
    [0, 0, 0], [0, 1, 0], [0, 1, 0], [0, 1, 0],                  # root, SpineMid, Neck, Head
    [1, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0],                  # left shoulder .. hand
    [-1, 0, 0], [-1, 0, 0], [-1, 0, 0], [-1, 0, 0],
    [0.96, -0.28, 0], [0, -1, 0], [0, -1, 0], [0, 0, 1],          # left hip .. foot
    [-0.96, -0.28, 0], [0, -1, 0], [0, -1, 0], [0, 0, 1],
    [0, 1, 0], [1, 0, 0], [_S, 0, _S], [-1, 0, 0], [-_S, 0, _S],  # SpineShoulder, hand tips, thumbs
], dtype=np.float64)
REST_DIRS[1:] /= np.linalg.norm(REST_DIRS[1:], axis=1, keepdims=True)
CHILDREN = [[c for c in range(NUM_JOINTS) if PARENTS[c] == j] for j in range(NUM_JOINTS)]


def write_json(path, joints, info):
    """joints [P, T, 25, 3] metres -> {..info, joint_names, parents, joints}."""
    doc = dict(info)
    doc.update(joint_names=JOINT_NAMES, parents=PARENTS, units="metres", up="+y",
               joints=np.round(np.asarray(joints, dtype=np.float64), 5).tolist())
    Path(path).write_text(json.dumps(doc, separators=(",", ":")))


def write_npy(path, joints):
    np.save(path, np.asarray(joints, dtype=np.float32))


def _rotation_between(a, b):
    """Minimal rotation matrices (F, 3, 3) taking unit vector a (3,) to unit vectors b (F, 3)."""
    v = np.cross(a, b)
    c = b @ a
    vx = np.zeros(b.shape[:-1] + (3, 3))
    vx[..., 0, 1], vx[..., 0, 2] = -v[..., 2], v[..., 1]
    vx[..., 1, 0], vx[..., 1, 2] = v[..., 2], -v[..., 0]
    vx[..., 2, 0], vx[..., 2, 1] = -v[..., 1], v[..., 0]
    eye = np.broadcast_to(np.eye(3), vx.shape)
    k = 1.0 / np.maximum(1.0 + c, 1e-9)
    r = eye + vx + vx @ vx * k[..., None, None]
    # b == -a: rotate 180 degrees about any axis perpendicular to a
    opposite = c < -1 + 1e-9
    if opposite.any():
        axis = np.cross(a, [1, 0, 0] if abs(a[0]) < 0.9 else [0, 1, 0])
        axis /= np.linalg.norm(axis)
        r[opposite] = 2 * np.outer(axis, axis) - np.eye(3)
    return r


def _euler_zxy(r):
    """Intrinsic Z-X-Y Euler angles in degrees with R = Rz @ Rx @ Ry (BVH 'Zrotation Xrotation Yrotation')."""
    from scipy.spatial.transform import Rotation
    return Rotation.from_matrix(r.reshape(-1, 3, 3)).as_euler("ZXY", degrees=True).reshape(r.shape[:-2] + (3,))


def bvh_text(joints, fps=30, scale=100.0):
    """One person's joints [T, 25, 3] (metres) -> BVH text in centimetres.

    Every NTU joint with one child rotates to aim at it; a joint with several children (SpineBase,
    SpineShoulder, hands) gets one zero-offset "aim" joint per child, so positions are reproduced
    exactly up to float rounding (twist about each bone is chosen minimal)."""
    joints = np.asarray(joints, dtype=np.float64) * scale
    frames = joints.shape[0]
    lengths = np.zeros(NUM_JOINTS)
    for c in range(1, NUM_JOINTS):
        lengths[c] = np.linalg.norm(joints[:, c] - joints[:, PARENTS[c]], axis=-1).mean()

    # BVH joints: (name, parent bvh index, offset, ntu child aimed at or None, ntu joint or None)
    nodes = []
    def add(name, parent, offset, aim, ntu):
        nodes.append({"name": name, "parent": parent, "offset": np.asarray(offset, float), "aim": aim, "ntu": ntu})
        return len(nodes) - 1

    def build(j, parent):
        offset = np.zeros(3) if parent is None else lengths[j] * REST_DIRS[j]
        kids = CHILDREN[j]
        me = add(JOINT_NAMES[j], parent, offset, kids[0] if len(kids) == 1 else None, j)
        if len(kids) > 1:
            for c in kids:
                aim = add(f"{JOINT_NAMES[j]}_to_{JOINT_NAMES[c]}", me, np.zeros(3), c, None)
                build(c, aim)
        elif kids:
            build(kids[0], me)
        return me
    build(0, None)

    # World rotations: aim joints map the rest direction of their child onto the actual one.
    world = np.broadcast_to(np.eye(3), (len(nodes), frames, 3, 3)).copy()
    for i, n in enumerate(nodes):
        if n["aim"] is not None:
            c = n["aim"]
            d = joints[:, c] - joints[:, PARENTS[c]]
            d /= np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
            world[i] = _rotation_between(REST_DIRS[c], d)
    local = np.empty_like(world)
    for i, n in enumerate(nodes):
        local[i] = world[i] if n["parent"] is None else np.swapaxes(world[n["parent"]], -1, -2) @ world[i]
    euler = _euler_zxy(local)  # (N, F, 3)

    out = io.StringIO()
    out.write("HIERARCHY\n")
    def emit(i, depth):
        n, pad = nodes[i], "  " * depth
        kind = "ROOT" if n["parent"] is None else "JOINT"
        out.write(f"{pad}{kind} {n['name']}\n{pad}{{\n")
        out.write(f"{pad}  OFFSET {n['offset'][0]:.5f} {n['offset'][1]:.5f} {n['offset'][2]:.5f}\n")
        chans = "6 Xposition Yposition Zposition Zrotation Xrotation Yrotation" if n["parent"] is None else "3 Zrotation Xrotation Yrotation"
        out.write(f"{pad}  CHANNELS {chans}\n")
        kids = [k for k, m in enumerate(nodes) if m["parent"] == i]
        for k in kids:
            emit(k, depth + 1)
        if not kids:
            out.write(f"{pad}  End Site\n{pad}  {{\n{pad}    OFFSET 0 0 0\n{pad}  }}\n")
        out.write(f"{pad}}}\n")
    emit(0, 0)
    out.write(f"MOTION\nFrames: {frames}\nFrame Time: {1.0 / fps:.8f}\n")
    for f in range(frames):
        vals = list(joints[f, 0])
        for i in range(len(nodes)):
            vals += list(euler[i, f])
        out.write(" ".join(f"{v:.5f}" for v in vals) + "\n")
    return out.getvalue()


def write_bvh(path, joints, fps=30):
    """joints [P, T, 25, 3]: one BVH per person (`name.bvh` for one person, `name_personK.bvh` else)."""
    joints = np.asarray(joints)
    path = Path(path)
    paths = [path] if joints.shape[0] == 1 else [path.with_name(f"{path.stem}_person{p + 1}{path.suffix}") for p in range(joints.shape[0])]
    for p, target in enumerate(paths):
        target.write_text(bvh_text(joints[p], fps))
    return paths
