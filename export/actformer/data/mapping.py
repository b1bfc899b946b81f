"""Map BVH skeletons onto the canonical NTU-25 joints (metres, Y up, 30 fps, feet on y = 0).

Three conventions occur in shared/data (detected from the joint names):
* "cmu-daz":   cgspeed Daz-friendly CMU BVH, 43 joints (+ End Sites), centimetres.
* "cmu-mb":    cgspeed MotionBuilder-friendly CMU BVH, 31 joints, CMU units (1 unit = 0.056444 m).
* "bandai":    Bandai-Namco Research Motiondataset-1, 22 joints, centimetres, no fingers.

Each NTU joint is a weighted mean of source joint positions, or (where the source has no such
point: Bandai hands and head top) an extrapolation `pos[base] + R_world[base] @ v`, v a fixed
vector in that joint's local frame, in metres. The local axes were read off the data: Bandai's
hand bone runs along local +x (left) / -x (right) and its thumb side along local +z / -z.
Kinect-like hand points: palm ("Hand") ~4.5 cm past the wrist, hand tip ~15 cm, thumb ~5 cm.
Spine choices: SpineMid = mean(abdomen, chest) (Daz), Spine (MB), mean(Spine, Chest) (Bandai);
SpineShoulder = the neck base; Foot = the toe End Site (Daz) or the toe-base joint (MB, Bandai).
All three files are right-handed and Y up, so named left joints land on the person's left.
"""
import numpy as np

from ..skeleton import FOOT_JOINTS, JOINT_NAMES, NUM_JOINTS
from .bvh import BVHError, forward_kinematics, read_bvh

_DAZ_FINGERS = [f"{s}{f}{k}" for s in "lr" for f in ("Thumb", "Index", "Mid", "Ring", "Pinky") for k in (1, 2)]
_MB_SIDE = ["HipJoint", "UpLeg", "Leg", "Foot", "ToeBase", "Shoulder", "Arm", "ForeArm", "Hand",
            "FingerBase", "HandIndex1"]

CONVENTIONS = {
    "cmu-daz": dict(
        scale=0.01,
        joints=["hip", "abdomen", "chest", "neck", "head", "leftEye", "rightEye",
                *[f"{s}{n}" for s in "lr" for n in ("Collar", "Shldr", "ForeArm", "Hand", "Buttock",
                                                     "Thigh", "Shin", "Foot")], *_DAZ_FINGERS],
        map={
            "SpineBase": {"hip": 1}, "SpineMid": {"abdomen": 0.5, "chest": 0.5},
            "SpineShoulder": {"neck": 1}, "Neck": {"neck": 0.5, "head": 0.5},
            "Head": {"head": 0.5, "leftEye": 0.25, "rightEye": 0.25},
            **{f"{k}{S}": v for s, S in (("l", "Left"), ("r", "Right")) for k, v in (
                ("Shoulder", {f"{s}Shldr": 1}), ("Elbow", {f"{s}ForeArm": 1}), ("Wrist", {f"{s}Hand": 1}),
                ("Hand", {f"{s}Hand": 0.5, f"{s}Mid1": 0.5}), ("HandTip", {f"{s}Mid2_End": 1}),
                ("Thumb", {f"{s}Thumb2_End": 1}), ("Hip", {f"{s}Thigh": 1}), ("Knee", {f"{s}Shin": 1}),
                ("Ankle", {f"{s}Foot": 1}), ("Foot", {f"{s}Foot_End": 1}))},
        }),
    "cmu-mb": dict(
        scale=0.056444,
        joints=["Hips", "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head", "LThumb", "RThumb",
                *[f"{s}{n}" for s in ("Left", "Right") for n in _MB_SIDE if n != "HipJoint"],
                "LHipJoint", "RHipJoint"],
        map={
            "SpineBase": {"Hips": 1}, "SpineMid": {"Spine": 1}, "SpineShoulder": {"Spine1": 1},
            "Neck": {"Neck1": 1}, "Head": {"Head": 0.5, "Head_End": 0.5},
            **{f"{k}{S}": v for S in ("Left", "Right") for k, v in (
                ("Shoulder", {f"{S}Arm": 1}), ("Elbow", {f"{S}ForeArm": 1}), ("Wrist", {f"{S}Hand": 1}),
                ("Hand", {f"{S}HandIndex1": 1}), ("HandTip", {f"{S}HandIndex1_End": 1}),
                ("Thumb", {f"{S[0]}Thumb_End": 1}), ("Hip", {f"{S}UpLeg": 1}), ("Knee", {f"{S}Leg": 1}),
                ("Ankle", {f"{S}Foot": 1}), ("Foot", {f"{S}ToeBase": 1}))},
        }),
    "bandai": dict(
        scale=0.01,
        joints=["joint_Root", "Hips", "Spine", "Chest", "Neck", "Head",
                *[f"{n}_{s}" for s in "LR" for n in ("Shoulder", "UpperArm", "LowerArm", "Hand",
                                                      "UpperLeg", "LowerLeg", "Foot", "Toes")]],
        map={
            "SpineBase": {"Hips": 1}, "SpineMid": {"Spine": 0.5, "Chest": 0.5},
            "SpineShoulder": {"Neck": 1}, "Neck": {"Head": 1},
            "Head": ("Head", (0.12, 0.0, 0.0)),  # head bone continues along local +x
            **{f"{k}{S}": v for s, S, x in (("L", "Left", 1.0), ("R", "Right", -1.0)) for k, v in (
                ("Shoulder", {f"UpperArm_{s}": 1}), ("Elbow", {f"LowerArm_{s}": 1}), ("Wrist", {f"Hand_{s}": 1}),
                ("Hand", (f"Hand_{s}", (0.045 * x, 0.0, 0.0))), ("HandTip", (f"Hand_{s}", (0.15 * x, 0.0, 0.0))),
                ("Thumb", (f"Hand_{s}", (0.03 * x, 0.0, 0.045 * x))), ("Hip", {f"UpperLeg_{s}": 1}),
                ("Knee", {f"LowerLeg_{s}": 1}), ("Ankle", {f"Foot_{s}": 1}), ("Foot", {f"Toes_{s}": 1}))},
        }),
}
for _c in CONVENTIONS.values():
    assert sorted(_c["map"]) == sorted(JOINT_NAMES)


def detect_convention(bvh):
    """Pick the convention whose joint names match; raise naming the missing/unknown joint."""
    names = {n for n, end in zip(bvh.names, bvh.is_end) if not end}
    best = max(CONVENTIONS, key=lambda k: len(names & set(CONVENTIONS[k]["joints"])))
    known = set(CONVENTIONS[best]["joints"])
    if len(names & known) < 5:
        raise BVHError(f"{bvh.path}:0: unknown skeleton (joints {sorted(names)[:8]}...)")
    missing = sorted(known - names)
    if missing:
        raise BVHError(f"{bvh.path}:0: {best} skeleton is missing joint '{missing[0]}'")
    unknown = sorted(names - known)
    if unknown:
        raise BVHError(f"{bvh.path}:0: unknown joint '{unknown[0]}' for the {best} skeleton")
    return best


def bvh_to_ntu(bvh, convention=None):
    """World NTU-25 joints (F, 25, 3) in metres at the file's frame rate."""
    conv = CONVENTIONS[convention or detect_convention(bvh)]
    pos, rot = forward_kinematics(bvh, return_rotations=True)
    pos = pos * conv["scale"]
    out = np.zeros((bvh.num_frames, NUM_JOINTS, 3))
    for j, name in enumerate(JOINT_NAMES):
        spec = conv["map"][name]
        try:
            if isinstance(spec, dict):
                for src, w in spec.items():
                    out[:, j] += w * pos[:, bvh.index(src)]
            else:
                base, v = spec
                b = bvh.index(base)
                out[:, j] = pos[:, b] + rot[:, b] @ np.asarray(v)
        except ValueError as e:  # list.index: a joint the mapping needs is absent
            raise BVHError(f"{bvh.path}:0: missing joint for NTU '{name}': {e}") from None
    return out


def resample(x, fps, target=30.0):
    """Resample along axis 0: decimate when fps is an integer multiple, else linear interpolation."""
    ratio = fps / target
    if abs(ratio - round(ratio)) < 1e-3 and round(ratio) >= 1:
        return x[::int(round(ratio))]
    n = int(np.floor((len(x) - 1) / ratio)) + 1
    t = np.arange(n) * ratio
    i0 = np.minimum(np.floor(t).astype(int), len(x) - 1)
    i1 = np.minimum(i0 + 1, len(x) - 1)
    w = (t - i0).reshape(-1, *([1] * (x.ndim - 1)))
    return (1 - w) * x[i0] + w * x[i1]


def floor_shift(joints, q=5.0):
    """Height of the floor for a take (P, F, 25, 3): q-th percentile over frames of the lowest foot."""
    lowest = joints[..., FOOT_JOINTS, 1].min(axis=(0, 2))  # per frame, over persons and feet
    return float(np.percentile(lowest, q))


def load_take(paths, drop_first=False, fps=30.0):
    """BVH file(s) of one take (one per person, one shared world frame) -> (P, F, 25, 3) metres,
    resampled to `fps`, optional T-pose frame 1 dropped, one vertical shift putting feet on y = 0."""
    people, rates = [], []
    for p in paths:
        b = read_bvh(p)
        j = bvh_to_ntu(b)
        if drop_first:
            j = j[1:]
        if len(j) == 0:
            raise BVHError(f"{p}:0: no motion frames" + (" after dropping the T-pose frame" if drop_first else ""))
        people.append(resample(j, b.fps, fps))
        rates.append(b.fps)
    lens = {len(j) for j in people}
    if len(lens) != 1:
        raise BVHError(f"{paths[0]}:0: persons of one take differ in length {sorted(lens)}")
    joints = np.stack(people)
    joints[..., 1] -= floor_shift(joints)  # same shift for every person keeps relative placement
    return joints, rates
