"""NTU RGB+D 120 .skeleton pipeline: parser, body selection, gap filling, smoothing, canonical
form, labels, splits and the data set builder — on small fixture files in the exact format."""
import hashlib
import re
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from actformer import skeleton as sk
from actformer.data.sources import ntu

# A pose built from hand-picked parent->child offsets (metres), so the unit limb vectors are
# known by hand: e.g. SpineMid is 0.3 m straight up from SpineBase -> (0, 1, 0).
OFFSETS = {
    1: (0.0, 0.3, 0.0),     # SpineMid      <- SpineBase
    20: (0.0, 0.25, 0.0),   # SpineShoulder <- SpineMid
    2: (0.0, 0.08, 0.0),    # Neck          <- SpineShoulder
    3: (0.0, 0.12, 0.05),   # Head          <- Neck
    4: (-0.15, -0.2, 0.0),  # ShoulderLeft  <- SpineShoulder  (0.25 m: -0.6, -0.8, 0)
    5: (0.0, -0.28, 0.0),   # ElbowLeft
    6: (0.0, -0.25, 0.0),   # WristLeft
    7: (0.0, -0.06, 0.08),  # HandLeft      (0.1 m: 0, -0.6, 0.8)
    21: (0.0, -0.05, 0.0),  # HandTipLeft   <- HandLeft
    22: (0.03, -0.04, 0.0),  # ThumbLeft    <- HandLeft
    8: (0.15, -0.2, 0.0),   # ShoulderRight <- SpineShoulder  (0.6, -0.8, 0)
    9: (0.0, -0.28, 0.0),
    10: (0.0, -0.25, 0.0),
    11: (0.0, -0.06, 0.0),
    23: (0.0, -0.05, 0.0),
    24: (-0.03, -0.04, 0.0),
    12: (-0.1, 0.0, 0.0),   # HipLeft  <- SpineBase           (-1, 0, 0)
    13: (0.0, -0.4, 0.0),
    14: (0.0, -0.4, 0.0),
    15: (0.0, 0.0, 0.12),   # FootLeft <- AnkleLeft           (0, 0, 1)
    16: (0.1, 0.0, 0.0),
    17: (0.0, -0.4, 0.0),
    18: (0.0, -0.4, 0.0),
    19: (0.0, 0.0, 0.12),
}


def pose(root=(0.0, 0.9, 3.0)):
    j = np.zeros((25, 3))
    j[0] = root
    for c in sk.FK_ORDER[1:]:
        j[c] = j[sk.PARENTS[c]] + OFFSETS[c]
    return j


def unit_offsets():
    u = np.zeros((25, 3))
    for c, o in OFFSETS.items():
        u[c] = np.asarray(o) / np.linalg.norm(o)
    return u


def body_lines(body_id, joints, n_joints=25):
    out = [f"{body_id} 0 1 1 1 1 0 0.01 -0.02 2", str(n_joints)]
    for x, y, z in np.asarray(joints)[:n_joints]:
        out.append(f"{float(x)!r} {float(y)!r} {float(z)!r} 256.1 212.3 960.5 540.2 0.9 0.1 0.2 0.3 2")
    return out


def skeleton_text(frames):
    """frames: list of lists of (body_id, (25, 3) joints)."""
    lines = [str(len(frames))]
    for bodies in frames:
        lines.append(str(len(bodies)))
        for bid, joints in bodies:
            lines += body_lines(bid, joints)
    return "\n".join(lines) + "\n"


def write(path, frames):
    path = Path(path)
    path.write_text(skeleton_text(frames))
    return path


A, B, C = "72057594037931101", "72057594037931102", "72057594037931103"


# ------------------------------------------------------------------------------- parsing
def test_parse_two_bodies(tmp_path):
    p1, p2 = pose((0.5, 0.9, 3.0)), pose((-0.5, 0.8, 3.2))
    f = write(tmp_path / "S001C001P001R001A050.skeleton",
              [[(A, p1), (B, p2)], [(A, p1 + 0.01)], []])
    skel = ntu.parse_skeleton(f)
    assert skel.num_frames == 3
    assert [len(fr) for fr in skel.frames] == [2, 1, 0]
    assert skel.frames[0][1].body_id == B
    np.testing.assert_array_equal(skel.frames[0][0].joints, p1)
    np.testing.assert_array_equal(skel.frames[0][1].joints, p2)
    np.testing.assert_array_equal(skel.frames[1][0].joints, p1 + 0.01)


def test_parse_accepts_crlf_and_no_final_newline(tmp_path):
    text = skeleton_text([[(A, pose())], [(A, pose())]])
    f = tmp_path / "x.skeleton"
    f.write_bytes(text.rstrip("\n").replace("\n", "\r\n").encode())
    assert ntu.parse_skeleton(f).num_frames == 2


def _lines():
    return skeleton_text([[(A, pose())], [(A, pose()), (B, pose())]]).split("\n")


# Line numbers (1-based) in _lines(): 1 frames, 2 bodies, 3 info, 4 joint count, 5..29 joints,
# 30 bodies (frame 2), 31 info A, 32 count, 33..57 joints A, 58 info B, 59 count, 60..84 joints.
def _mut_truncate(lines):
    return "\n".join(lines[:70]) + "\n", 71, "unexpected end of file"


def _mut_joint_count(lines):
    # body B declares 24 joints and has 24 joint lines
    return "\n".join(lines[:58] + ["24"] + lines[59:83]) + "\n", 59, "joint count is 24"


def _mut_value_count(lines):
    lines = list(lines)
    lines[44] = " ".join(lines[44].split()[:11])
    return "\n".join(lines), 45, "expected 12 values, found 11"


def _mut_info_count(lines):
    lines = list(lines)
    lines[57] = lines[57] + " 7"
    return "\n".join(lines), 58, "expected 10 values, found 11"


def _mut_non_numeric(lines):
    lines = list(lines)
    t = lines[9].split()
    t[4] = "abc"
    lines[9] = " ".join(t)
    return "\n".join(lines), 10, "non-numeric value 'abc'"


def _mut_nan(lines):
    lines = list(lines)
    t = lines[39].split()
    t[1] = "NaN"
    lines[39] = " ".join(t)
    return "\n".join(lines), 40, "NaN"


def _mut_frame_count(lines):
    return "\n".join(["two"] + lines[1:]), 1, "frame count is not an integer"


def _mut_body_count(lines):
    lines = list(lines)
    lines[29] = "x"
    return "\n".join(lines), 30, "body count is not an integer"


def _mut_trailing(lines):
    return "\n".join(lines) + "1 2 3\n", 85, "unexpected data after the last frame"


def _mut_missing_frame(lines):
    return "\n".join(["3"] + lines[1:]), 85, "unexpected end of file: expected body count"


@pytest.mark.parametrize("mutate", [
    _mut_truncate, _mut_joint_count, _mut_value_count, _mut_info_count, _mut_non_numeric,
    _mut_nan, _mut_frame_count, _mut_body_count, _mut_trailing, _mut_missing_frame,
], ids=lambda f: f.__name__[5:])
def test_bad_input_names_file_and_line(tmp_path, mutate):
    text, line, what = mutate(_lines())
    f = tmp_path / "S001C001P001R001A050.skeleton"
    f.write_text(text)
    with pytest.raises(ntu.NTUFormatError) as ei:
        ntu.parse_skeleton(f)
    msg = str(ei.value)
    assert isinstance(ei.value, ValueError)
    assert msg.startswith(f"{f}:{line}: "), msg
    assert what in msg
    assert ei.value.line == line and ei.value.path == str(f)


def test_non_ascii_bytes_name_line(tmp_path):
    f = tmp_path / "bad.skeleton"
    f.write_bytes("\n".join(_lines()[:6]).encode() + b"\xff\n")
    with pytest.raises(ntu.NTUFormatError, match=r"bad\.skeleton:6: non-ASCII"):
        ntu.parse_skeleton(f)


def test_error_pickles():
    import pickle
    e = pickle.loads(pickle.dumps(ntu.NTUFormatError("f.skeleton", 3, "boom")))
    assert str(e) == "f.skeleton:3: boom" and e.line == 3


_VALID = skeleton_text([[(A, pose())], [(A, pose() + 0.1), (B, pose((1, 1, 3)))], []])
_TOKENS = ["", "0", "1", "-1", "25", "24", "2", "nan", "inf", "1e999", "x", "1.5", "-0", "  ",
           "\n", "\r\n", "9" * 30, "0x10", "\t", "1 2", "\x00", "é", "\xff"]


@st.composite
def mutated(draw):
    lines = _VALID.split("\n")
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["del", "dup", "token", "line", "cut", "swap"]))
        i = draw(st.integers(0, len(lines) - 1))
        if kind == "del" and len(lines) > 1:
            del lines[i]
        elif kind == "dup":
            lines.insert(i, lines[i])
        elif kind == "token":
            toks = lines[i].split(" ")
            k = draw(st.integers(0, len(toks) - 1))
            toks[k] = draw(st.sampled_from(_TOKENS) | st.text(max_size=6))
            lines[i] = " ".join(toks)
        elif kind == "line":
            lines.insert(i, draw(st.sampled_from(_TOKENS) | st.text(max_size=20)))
        elif kind == "cut":
            lines[i] = lines[i][: draw(st.integers(0, len(lines[i])))]
            lines = lines[: i + 1]
        elif kind == "swap":
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
    data = "\n".join(lines).encode("utf-8", errors="surrogatepass")
    if draw(st.booleans()):
        data = data[: draw(st.integers(0, len(data)))]
    return data


_FUZZ_DIR = tempfile.TemporaryDirectory()


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_fuzz_parse_only_raises_format_error(data):
    f = Path(_FUZZ_DIR.name) / "S001C001P001R001A050.skeleton"
    f.write_bytes(data)
    try:
        skel = ntu.parse_skeleton(f)
    except ntu.NTUFormatError as e:
        assert re.match(rf"{re.escape(str(f))}:\d+: ", str(e))
        return
    for frame in skel.frames:
        for body in frame:
            assert body.joints.shape == (25, 3) and np.isfinite(body.joints).all()
    ntu.preprocess_sample(skel, 2)  # whatever parsed must also preprocess


# ------------------------------------------------------------------------- preprocessing
def _skel(frames):
    return ntu.Skeleton("<mem>", [[ntu.Body(bid, np.asarray(j, float)) for bid, j in fr]
                                  for fr in frames])


def test_canonical_limb_vectors_hand_computed():
    r1, r2 = np.array([0.6, 0.9, 3.0]), np.array([-0.4, 0.7, 3.4])
    frames = [[(A, pose(r1)), (B, pose(r2))] for _ in range(8)]
    s = ntu.preprocess_sample(_skel(frames), 2)  # default sigma 3
    assert s.motion.dtype == np.float32 and s.motion.shape == (2, 8, 25, 3)
    u = unit_offsets()
    np.testing.assert_allclose(s.motion[:, :, 1:], np.broadcast_to(u[1:], (2, 8, 24, 3)),
                               atol=1e-6)
    np.testing.assert_allclose(s.motion[0, 0, 1], [0, 1, 0], atol=1e-7)
    np.testing.assert_allclose(s.motion[0, 0, 4], [-0.6, -0.8, 0], atol=1e-7)
    np.testing.assert_allclose(s.motion[1, 3, 7], [0, -0.6, 0.8], atol=1e-7)
    np.testing.assert_allclose(s.motion[1, 3, 15], [0, 0, 1], atol=1e-7)
    # one shift for both: x, z centred on the mean root; feet on y = 0. The ankles/feet are 0.8 m
    # below the root, so the lowest foot is person 2's at 0.7 - 0.8 = -0.1 m.
    centre = np.array([(0.6 - 0.4) / 2, -0.1, (3.0 + 3.4) / 2])
    np.testing.assert_allclose(s.motion[0, :, 0], np.broadcast_to(r1 - centre, (8, 3)), atol=1e-6)
    np.testing.assert_allclose(s.motion[1, :, 0], np.broadcast_to(r2 - centre, (8, 3)), atol=1e-6)
    np.testing.assert_allclose(s.motion[0, 0, 0], [0.5, 1.0, -0.2], atol=1e-6)
    # floor=False: the roots are centred in y too (mean root position over frames and persons)
    s2 = ntu.preprocess_sample(_skel(frames), 2, floor=False)
    np.testing.assert_allclose(s2.motion[0, 0, 0], r1 - (r1 + r2) / 2, atol=1e-6)
    np.testing.assert_allclose(s2.motion[:, :, 1:], s.motion[:, :, 1:])
    # FK with the pose's limb lengths gives the (centred) joints back; Y stays up.
    back = sk.fk(s.motion.astype(np.float64), sk.limb_lengths(pose()))
    np.testing.assert_allclose(back[0, 0], pose(r1) - centre, atol=1e-6)
    assert back[0, 0, 3, 1] > back[0, 0, 14, 1]  # head above ankle
    assert abs(back[1, :, sk.FOOT_JOINTS, 1].min()) < 1e-6  # feet on the floor


def test_selection_keeps_longest_tracked():
    frames = []
    for t in range(6):
        fr = [(B, pose((0, 1, 3)))]                      # B: 6 frames
        if t != 2:
            fr.append((A, pose((1, 1, 3))))              # A: 5 frames
        if t < 2:
            fr.append((C, pose((2, 1, 3))))              # C: 2 frames
        frames.append(fr)
    skel = _skel(frames)
    assert [t.body_id for t in ntu.select_bodies(skel, 2)] == [B, A]
    assert [t.body_id for t in ntu.select_bodies(skel, 1)] == [B]
    s = ntu.preprocess_sample(skel, 2, sigma=0)
    assert s.padded_persons == 0
    np.testing.assert_allclose(s.motion[1, :, 0] - s.motion[0, :, 0],
                               np.broadcast_to([1, 0, 0], (6, 3)), atol=1e-6)


def test_selection_tie_break_by_motion_energy():
    still = [(A, pose((0, 1, 3))) for _ in range(5)]
    moving = [(B, pose((0.1 * t, 1, 3))) for t in range(5)]
    skel = _skel([[a, b] for a, b in zip(still, moving)])
    assert [t.body_id for t in ntu.select_bodies(skel, 1)] == [B]
    assert [t.body_id for t in ntu.select_bodies(skel, 2)] == [B, A]


def test_all_zero_body_counts_as_absent():
    skel = _skel([[(A, pose()), (B, np.zeros((25, 3)))], [(A, pose()), (B, np.zeros((25, 3)))],
                  [(B, pose((1, 1, 3)))]])
    assert [(t.body_id, t.frames_present) for t in ntu.select_bodies(skel, 2)] == [(A, 2), (B, 1)]


def test_missing_frames_are_interpolated_and_ends_held():
    # A at x = 0, 1, _, _, 4, _ (absent in frames 2, 3 and 5); B present everywhere.
    frames = []
    for t in range(6):
        fr = [(B, pose((5, 1, 3)))]
        if t in (0, 1, 4):
            fr.append((A, pose((float(t), 1, 3))))
        frames.append(fr)
    # A is tracked shorter, so it comes second
    s = ntu.preprocess_sample(_skel(frames), 2, sigma=0)
    root_x = s.positions[1, :, 0, 0]
    np.testing.assert_allclose(root_x, [0, 1, 2, 3, 4, 4])
    np.testing.assert_allclose(s.positions[1, :, 3] - s.positions[1, :, 0],
                               np.broadcast_to(pose()[3] - pose()[0], (6, 3)), atol=1e-12)
    # leading end held
    j = np.zeros((4, 25, 3))
    j[:, 0, 0] = [np.nan, 7, np.nan, 9]
    filled = ntu.fill_missing(j, np.array([False, True, False, True]))
    np.testing.assert_allclose(filled[:, 0, 0], [7, 7, 8, 9])


def test_empty_edge_frames_are_trimmed():
    s = ntu.preprocess_sample(_skel([[], [(A, pose())], [(A, pose())], []]), 1, sigma=0)
    assert s.motion.shape == (1, 2, 25, 3)


def test_two_person_sample_with_one_body():
    skel = _skel([[(A, pose())] for _ in range(4)])
    assert ntu.preprocess_sample(skel, 2) is None
    s = ntu.preprocess_sample(skel, 2, missing_person="duplicate")
    assert s.padded_persons == 1 and s.motion.shape == (2, 4, 25, 3)
    np.testing.assert_array_equal(s.motion[0], s.motion[1])
    assert ntu.preprocess_sample(_skel([[], []]), 1) is None
    with pytest.raises(ValueError):
        ntu.preprocess_sample(skel, 2, missing_person="zeros")


def test_smoothing_keeps_constant_constant_and_smooths_noise():
    x = np.broadcast_to(pose(), (40, 25, 3)).copy()
    np.testing.assert_allclose(ntu.smooth(x, 3.0), x, atol=1e-12)
    rng = np.random.default_rng(0)
    noisy = x + rng.normal(0, 0.01, x.shape)
    sm = ntu.smooth(noisy, 3.0)
    assert np.abs(np.diff(sm, axis=0)).mean() < 0.2 * np.abs(np.diff(noisy, axis=0)).mean()
    from scipy.ndimage import gaussian_filter1d
    np.testing.assert_allclose(sm, gaussian_filter1d(noisy, 3.0, axis=0, mode="nearest"))


# ------------------------------------------------------------------------ labels, names
def test_class_mapping():
    assert ntu.label_for_action(50, 2) == 0
    assert ntu.label_for_action(60, 2) == 10
    assert ntu.label_for_action(106, 2) == 11
    assert ntu.label_for_action(120, 2) == 25
    assert ntu.label_for_action(1, 1) == 0
    assert ntu.label_for_action(49, 1) == 48
    assert ntu.label_for_action(61, 1) == 49
    assert ntu.label_for_action(105, 1) == 93
    assert ntu.label_for_action(50, 1) is None and ntu.label_for_action(1, 2) is None
    assert len(ntu.NTU120_CLASS_NAMES) == 120 and len(set(ntu.NTU120_CLASS_NAMES)) == 120
    names2, names1 = ntu.class_names(2), ntu.class_names(1)
    assert len(names2) == 26 and len(names1) == 94
    assert ntu.NTU120_CLASS_NAMES[0] == "drink water"
    assert names2[0] == "punching/slapping other person"
    assert names2[10] == "walking apart from each other"
    assert names2[11] == "hit other person with something"
    assert names2[25] == "finger-guessing game (playing rock-paper-scissors)"
    assert names1[0] == "drink water" and names1[93] == "blow nose"


def test_sample_name_and_split():
    s = ntu.parse_sample_name("S018C002P042R001A106.skeleton")
    assert (s.setup, s.camera, s.performer, s.replication, s.action) == (18, 2, 42, 1, 106)
    assert ntu.split_for_performer(1) == "train" and ntu.split_for_performer(3) == "test"
    assert ntu.split_for_performer(103) == "train" and ntu.split_for_performer(106) == "test"
    assert len(ntu.XSUB_TRAIN_SUBJECTS) == 53
    for bad in ["S001C001P001R001A121", "S001C001P001R001A000", "foo.skeleton", "S1C1P1R1A1"]:
        with pytest.raises(ValueError):
            ntu.parse_sample_name(bad)


def test_read_missing_list(tmp_path):
    f = tmp_path / "NTU_RGBD120_samples_with_missing_skeletons.txt"
    f.write_text("# comment\nS001C002P005R002A008\n\n  S001C002P006R001A008  \r\n"
                 "S018C001P001R001A050.skeleton\nnot a name\n")
    assert ntu.read_missing_list(f) == {
        "S001C002P005R002A008", "S001C002P006R001A008", "S018C001P001R001A050"}


# ------------------------------------------------------------------------------ builder
def _wave(root, frames=10, amp=0.05):
    out = []
    for t in range(frames):
        j = pose(root)
        j[7] += (0, amp * np.sin(t), 0)  # hand moves
        out.append(j)
    return out


def _make_src(tmp_path):
    src = tmp_path / "nturgb+d_skeletons"
    src.mkdir()
    two = lambda: [[(A, a), (B, b)] for a, b in zip(_wave((0.5, 0.9, 3)), _wave((-0.5, 0.9, 3)))]
    write(src / "S001C001P001R001A050.skeleton", two())          # train, label 0
    write(src / "S018C001P003R001A120.skeleton", two())          # test, label 25
    write(src / "S001C001P002R001A055.skeleton", two())          # in the missing list
    write(src / "S001C001P001R001A058.skeleton",                 # one body only
          [[(A, j)] for j in _wave((0, 0.9, 3))])
    sub = src / "part2"
    sub.mkdir()
    write(sub / "S019C003P008R002A001.skeleton", [[(A, j)] for j in _wave((0, 1, 3))])
    write(sub / "S019C003P008R002A061.skeleton", [[(A, j), (B, j + 1)] for j in _wave((0, 1, 3))])
    (src / "NTU_RGBD120_samples_with_missing_skeletons.txt").write_text("S001C001P002R001A055\n")
    return src


def test_build_two_person(tmp_path):
    src = _make_src(tmp_path)
    spec = ntu.build_ntu_dataset(src, None, 2, progress=False)
    assert set(spec) == {"name", "persons", "fps", "class_names", "takes", "limb_lengths",
                         "sources", "licence", "attribution", "stats"}
    assert spec["stats"] == {"files": 3, "missing_listed": 1, "dropped": 1, "malformed": 0,
                             "padded": 0, "sigma": 3.0}
    assert spec["persons"] == 2 and spec["fps"] == 30 and len(spec["class_names"]) == 26
    takes = {t["name"]: t for t in spec["takes"]}
    assert set(takes) == {"S001C001P001R001A050", "S018C001P003R001A120"}
    assert takes["S001C001P001R001A050"]["label"] == 0
    assert takes["S001C001P001R001A050"]["split"] == "train"
    assert takes["S018C001P003R001A120"]["label"] == 25
    assert takes["S018C001P003R001A120"]["split"] == "test"
    for t in spec["takes"]:
        assert t["motion"].dtype == np.float32 and t["motion"].shape == (2, 10, 25, 3)
        assert set(t) == {"name", "label", "split", "motion"}
    lim = np.asarray(spec["limb_lengths"])
    assert lim.shape == (25,) and lim[0] == 0
    ref = sk.limb_lengths(pose())
    ref_hand = np.mean([sk.limb_lengths(j) for j in _wave((0, 0, 0))], axis=0)
    np.testing.assert_allclose(lim[[1, 2, 3, 12, 15]], ref[[1, 2, 3, 12, 15]], rtol=1e-5)
    assert abs(lim[7] - ref_hand[7]) < 0.01  # smoothed wave, roughly the raw mean
    files = {s["file"]: s["sha256"] for s in spec["sources"]}
    assert "S001C001P002R001A055.skeleton" not in files            # missing-listed: not read
    assert "S001C001P001R001A058.skeleton" in files                  # read, then dropped
    data = (src / "S001C001P001R001A050.skeleton").read_bytes()
    assert files["S001C001P001R001A050.skeleton"] == hashlib.sha256(data).hexdigest()
    assert "NTU" in spec["licence"] and "Shahroudy" in spec["attribution"]

    padded = ntu.build_ntu_dataset(src, None, 2, missing_person="duplicate", progress=False)
    t = {t["name"]: t for t in padded["takes"]}["S001C001P001R001A058"]
    assert t["padded_persons"] == 1 and t["label"] == 8


def test_build_one_person_and_missing_list_argument(tmp_path):
    src = _make_src(tmp_path)
    extra = tmp_path / "more_missing.txt"
    extra.write_text("S019C003P008R002A061\n")
    spec = ntu.build_ntu_dataset(src, None, 1, missing_list=extra, progress=False)
    assert [t["name"] for t in spec["takes"]] == ["S019C003P008R002A001"]
    t = spec["takes"][0]
    assert t["label"] == 0 and t["split"] == "train" and t["motion"].shape == (1, 10, 25, 3)
    np.testing.assert_allclose(t["motion"][0, :, 0].mean(axis=0)[[0, 2]], 0, atol=1e-6)  # x, z
    np.testing.assert_allclose(t["motion"][0, :, 0, 1], 0.8, atol=1e-6)  # feet 0.8 m below root
    spec = ntu.build_ntu_dataset(src, None, 1, progress=False)
    assert [t["label"] for t in spec["takes"]] == [0, 49]


def test_build_errors(tmp_path):
    src = _make_src(tmp_path)
    bad = src / "S001C001P001R001A051.skeleton"
    bad.write_text("2\n1\n")
    with pytest.raises(ntu.NTUFormatError, match=re.escape(str(bad)) + ":"):
        ntu.build_ntu_dataset(src, None, 2, progress=False)
    spec = ntu.build_ntu_dataset(src, None, 2, on_error="skip", progress=False)
    assert len(spec["takes"]) == 2
    with pytest.raises(ValueError):
        ntu.build_ntu_dataset(src, None, 3)
    with pytest.raises(FileNotFoundError):
        ntu.build_ntu_dataset(tmp_path / "nope", None, 2)


def test_build_parallel_matches_serial(tmp_path):
    src = _make_src(tmp_path)
    a = ntu.build_ntu_dataset(src, None, 2, progress=False)
    b = ntu.build_ntu_dataset(src, None, 2, workers=2, progress=False)
    assert [t["name"] for t in a["takes"]] == [t["name"] for t in b["takes"]]
    for x, y in zip(a["takes"], b["takes"]):
        np.testing.assert_array_equal(x["motion"], y["motion"])


def test_build_writes_dataset_file(tmp_path):
    from actformer.data.dataset import load_dataset
    src = _make_src(tmp_path)
    out = tmp_path / "out" / "ntu120-2p.npz"
    spec = ntu.build_ntu_dataset(src, out, 2, missing_person="duplicate", progress=False)
    assert out.exists()
    assert [p.name for p in out.parent.iterdir()] == [out.name]  # no temp files left
    ds = load_dataset(out)
    assert ds.persons == 2 and ds.fps == 30 and ds.name == "ntu120-2p"
    assert ds.num_classes == 26
    assert ds.meta["classes"][0] == {"index": 0, "name": "A050",
                                     "label": "punching/slapping other person"}
    assert ds.meta["classes"][25]["name"] == "A120"
    np.testing.assert_allclose(ds.limb_lengths, spec["limb_lengths"], atol=2e-6)
    assert len(ds.meta["sources"]) == 3 and set(ds.meta["sources"][0]) == {"path", "sha256"}
    assert "cross-subject" in ds.meta["split_rule"] and ds.meta["licence"] == ntu.LICENCE
    by_name = {t.name: t for t in ds.takes}
    for t in spec["takes"]:
        got = by_name[t["name"]]
        assert (got.label, got.split) == (t["label"], t["split"])
        np.testing.assert_array_equal(got.motion, t["motion"])
    assert "padded" in by_name["S001C001P001R001A058"].info
    assert "padded" not in by_name["S001C001P001R001A050"].info
    # a rebuild is byte-for-byte identical
    first = out.read_bytes()
    ntu.build_ntu_dataset(src, out, 2, missing_person="duplicate", progress=False)
    assert out.read_bytes() == first
