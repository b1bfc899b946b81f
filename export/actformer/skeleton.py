"""The one canonical skeleton: NTU RGB+D (Kinect v2) 25 joints, metres, Y up, 30 fps.

Canonical motion of one person and frame is a (25, 3) array: slot 0 is the root (SpineBase)
position, slot j > 0 the unit vector from PARENTS[j] to joint j (the paper's representation).
Joint positions come back by forward kinematics with per-dataset mean limb lengths.
"""
import numpy as np

JOINT_NAMES = [
    "SpineBase", "SpineMid", "Neck", "Head",
    "ShoulderLeft", "ElbowLeft", "WristLeft", "HandLeft",
    "ShoulderRight", "ElbowRight", "WristRight", "HandRight",
    "HipLeft", "KneeLeft", "AnkleLeft", "FootLeft",
    "HipRight", "KneeRight", "AnkleRight", "FootRight",
    "SpineShoulder", "HandTipLeft", "ThumbLeft", "HandTipRight", "ThumbRight",
]
NUM_JOINTS = 25
ROOT = 0

# (parent, child) limbs, in the order the ActFormer/NTU preprocessing lists them.
LIMBS = [
    (2, 3), (20, 2), (20, 8), (8, 9), (9, 10), (10, 11), (11, 23), (11, 24), (1, 20), (0, 1),
    (0, 16), (16, 17), (17, 18), (18, 19), (0, 12), (12, 13), (13, 14), (14, 15), (20, 4),
    (4, 5), (5, 6), (6, 7), (7, 21), (7, 22),
]
PARENTS = [-1] * NUM_JOINTS
for _p, _c in LIMBS:
    PARENTS[_c] = _p

# Undirected edges of the NTU-25 graph (the discriminator and the recognizer use them).
EDGES = sorted((min(p, c), max(p, c)) for p, c in LIMBS)


def _fk_order():
    order, frontier = [ROOT], [ROOT]
    while frontier:
        nxt = [c for p in frontier for c in range(NUM_JOINTS) if PARENTS[c] == p]
        order += nxt
        frontier = nxt
    return order


FK_ORDER = _fk_order()  # parents before children
assert sorted(FK_ORDER) == list(range(NUM_JOINTS))

# Left <-> right joint pairs: a mirror image swaps them (and negates x).
LEFT_RIGHT = [(4, 8), (5, 9), (6, 10), (7, 11), (12, 16), (13, 17), (14, 18), (15, 19), (21, 23), (22, 24)]
MIRROR_PERMUTATION = list(range(NUM_JOINTS))
for _l, _r in LEFT_RIGHT:
    MIRROR_PERMUTATION[_l], MIRROR_PERMUTATION[_r] = _r, _l
assert all(PARENTS[MIRROR_PERMUTATION[j]] == (-1 if PARENTS[j] < 0 else MIRROR_PERMUTATION[PARENTS[j]])
           for j in range(NUM_JOINTS)), "mirroring must map the skeleton onto itself"

# Feet (ankles and foot joints) — used to put the ground at y = 0.
FOOT_JOINTS = [14, 15, 18, 19]


def to_canonical(joints, eps=1e-8):
    """Joint positions (..., 25, 3) -> canonical (..., 25, 3): root position + unit limb vectors."""
    joints = np.asarray(joints, dtype=np.float64)
    out = np.empty_like(joints)
    out[..., 0, :] = joints[..., 0, :]
    child = np.arange(1, NUM_JOINTS)
    parent = np.array(PARENTS[1:])
    vec = joints[..., child, :] - joints[..., parent, :]
    norm = np.linalg.norm(vec, axis=-1, keepdims=True)
    out[..., 1:, :] = vec / np.maximum(norm, eps)
    return out


def limb_lengths(joints):
    """Per-limb lengths (..., 25) from joint positions; entry 0 (root) is 0."""
    joints = np.asarray(joints, dtype=np.float64)
    lengths = np.zeros(joints.shape[:-1])
    for c in range(1, NUM_JOINTS):
        lengths[..., c] = np.linalg.norm(joints[..., c, :] - joints[..., PARENTS[c], :], axis=-1)
    return lengths


def fk(canonical, lengths):
    """Canonical (..., 25, 3) + limb lengths (25,) -> joint positions (..., 25, 3). numpy or torch."""
    try:
        import torch
        if isinstance(canonical, torch.Tensor):
            return _fk_torch(canonical, lengths)
    except ImportError:  # pragma: no cover
        pass
    canonical = np.asarray(canonical)
    lengths = np.asarray(lengths, dtype=canonical.dtype)
    pos = np.empty_like(canonical)
    pos[..., 0, :] = canonical[..., 0, :]
    for j in FK_ORDER[1:]:
        pos[..., j, :] = pos[..., PARENTS[j], :] + lengths[j] * canonical[..., j, :]
    return pos


def _ancestor_mask():
    """(25, 25) A[j, i] = 1 when joint i is j or one of its ancestors."""
    a = np.zeros((NUM_JOINTS, NUM_JOINTS), dtype=np.float32)
    for j in range(NUM_JOINTS):
        i = j
        while i >= 0:
            a[j, i] = 1.0
            i = PARENTS[i]
    return a


ANCESTOR_MASK = _ancestor_mask()


def _fk_torch(canonical, lengths):
    # Forward kinematics as one matrix product: position j = root + sum of the scaled limb vectors
    # on its path, i.e. (A * [1, l_1, ..., l_24]) @ canonical. In ONNX this is one MatMul with a
    # constant instead of a 24-step chain of small ops. (No module-level tensor cache: under
    # torch.export it would capture a fake tensor.)
    import torch
    if not isinstance(lengths, torch.Tensor):
        lengths = torch.from_numpy(np.asarray(lengths, dtype=np.float32))
    lengths = lengths.to(canonical.dtype).to(canonical.device)
    scale = torch.cat([torch.ones_like(lengths[:1]), lengths[1:]])
    mask = torch.from_numpy(ANCESTOR_MASK).to(canonical.dtype).to(canonical.device)
    return torch.matmul(mask * scale, canonical)
