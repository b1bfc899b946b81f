"""BVH reader, forward kinematics and the NTU-25 mapping."""
import gzip

import numpy as np
import pytest
from bvh_helpers import bandai_like_spec, bandai_motion, write_bvh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from actformer.data.bvh import BVHError, forward_kinematics, parse_bvh, read_bvh
from actformer.data.mapping import bvh_to_ntu, detect_convention, resample

SIMPLE = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
  JOINT Chest
  {
    OFFSET 1 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 1 0 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
1 2 3 0 0 0 0 0 0
1 2 3 90 0 0 90 0 0
"""


def test_fk_known_positions():
    b = parse_bvh(SIMPLE)
    assert b.names == ["Hips", "Chest", "Chest_End"] and b.parents == [-1, 0, 1]
    assert b.num_frames == 2 and abs(b.fps - 30) < 1e-3
    p = forward_kinematics(b)
    np.testing.assert_allclose(p[0], [[1, 2, 3], [2, 2, 3], [3, 2, 3]], atol=1e-12)
    # frame 2: root yaw +90 sends +x to -z; the chest's roll +90 then sends +x to +y
    np.testing.assert_allclose(p[1], [[1, 2, 3], [1, 2, 2], [1, 3, 2]], atol=1e-12)


@pytest.mark.parametrize("order", ["XYZ", "ZXY", "ZYX", "YXZ", "XZY", "YZX"])
def test_channel_orders_are_intrinsic(order):
    angles = [30.0, -50.0, 75.0]
    text = SIMPLE.replace("Yrotation Xrotation Zrotation", " ".join(f"{a}rotation" for a in order))
    text = text.replace("1 2 3 90 0 0 90 0 0", "0 0 0 " + " ".join(map(str, angles)) + " 0 0 0")
    b = parse_bvh(text)
    _, rot = forward_kinematics(b, return_rotations=True)
    expect = Rotation.from_euler(order, angles, degrees=True).as_matrix()  # upper case = intrinsic
    np.testing.assert_allclose(rot[1, 0], expect, atol=1e-12)
    np.testing.assert_allclose(forward_kinematics(b)[1, 1], expect @ [1, 0, 0], atol=1e-12)


def test_crlf_and_gzip(tmp_path):
    a = forward_kinematics(parse_bvh(SIMPLE))
    crlf = tmp_path / "x.bvh.gz"
    with gzip.open(crlf, "wb") as f:
        f.write(SIMPLE.replace("\n", "\r\n").encode())
    np.testing.assert_array_equal(forward_kinematics(read_bvh(crlf)), a)


def test_position_channels_replace_offset():
    text = SIMPLE.replace("CHANNELS 3 Zrotation Xrotation Yrotation",
                          "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
    text = text.replace("1 2 3 0 0 0 0 0 0", "1 2 3 0 0 0 5 0 0 0 0 0").replace("1 2 3 90 0 0 90 0 0", "1 2 3 0 0 0 1 0 0 0 0 0")
    p = forward_kinematics(parse_bvh(text))
    np.testing.assert_allclose(p[:, 1], [[6, 2, 3], [2, 2, 3]])


@pytest.mark.parametrize("text, line, what", [
    (SIMPLE.replace("1 2 3 90 0 0 90 0 0\n", ""), None, "truncated"),
    (SIMPLE.replace("1 2 3 90 0 0 90 0 0", "1 2 3 90 0 0 90 0"), 20, "expected 9 values"),
    (SIMPLE.replace("1 2 3 90 0 0 90 0 0", "1 2 3 nan 0 0 90 0 0"), 20, "NaN"),
    (SIMPLE.replace("1 2 3 90 0 0 90 0 0", "1 2 3 inf 0 0 90 0 0"), 20, "NaN or infinite"),
    (SIMPLE.replace("1 2 3 90 0 0 90 0 0", "1 2 3 x 0 0 90 0 0"), 20, "non-numeric"),
    (SIMPLE.replace("  }\n}\nMOTION", "  }\nMOTION"), None, "unclosed"),
    (SIMPLE.replace("OFFSET 1 0 0\n    CHANNELS", "OFFSET 1 0\n    CHANNELS"), 9, "expected a number"),
    (SIMPLE.replace("Zrotation Xrotation", "Wrotation Xrotation"), 9, "unknown channel"),
    (SIMPLE.replace("Frames: 2", "Frames: two"), 17, "frame count"),
    (SIMPLE.replace("Frame Time: 0.0333333", "Frame Time: 0"), 18, "positive"),
])
def test_errors_name_file_and_line(text, line, what):
    with pytest.raises(BVHError, match=what) as e:
        parse_bvh(text, "take.bvh")
    assert str(e.value).startswith("take.bvh:")
    if line is not None:
        assert str(e.value).startswith(f"take.bvh:{line}:")


def test_unreadable_file(tmp_path):
    bad = tmp_path / "bad.bvh.gz"
    bad.write_bytes(b"not gzip")
    with pytest.raises(BVHError, match="bad.bvh.gz"):
        read_bvh(bad)


def test_mapping_units_and_convention():
    spec = bandai_like_spec()
    b = parse_bvh(write_bvh(spec, bandai_motion(spec, 3)), "bandai.bvh")
    assert detect_convention(b) == "bandai"
    j = bvh_to_ntu(b)
    assert j.shape == (3, 25, 3)
    assert 0.85 < j[0, 0, 1] < 0.95  # hips 90 cm -> metres
    assert j[0, 2, 1] > j[0, 20, 1] > j[0, 1, 1] > j[0, 0, 1]  # neck above spine (this toy's bones run along y,
    # the real Bandai head bone along local x, which the head extrapolation assumes)
    assert j[0, 4, 0] > 0 > j[0, 8, 0]  # left shoulder on +x, as in the file


def test_unknown_and_missing_joint_names():
    spec = bandai_like_spec({"Hand_L": "Paw_L"})
    b = parse_bvh(write_bvh(spec, bandai_motion(spec, 2)), "odd.bvh")
    with pytest.raises(BVHError, match=r"odd\.bvh.*(Hand_L|Paw_L)"):
        bvh_to_ntu(b)
    with pytest.raises(BVHError, match="unknown skeleton"):
        bvh_to_ntu(parse_bvh(SIMPLE, "simple.bvh"))


def test_resample():
    x = np.arange(13, dtype=float)[:, None]
    np.testing.assert_array_equal(resample(x, 120, 30)[:, 0], [0, 4, 8, 12])
    np.testing.assert_allclose(resample(x, 45, 30)[:, 0], np.arange(0, 12.01, 1.5))


# ------------------------------------------------------------------ fuzz: only BVHError, never anything else

_FUZZ_BASE = SIMPLE.splitlines()


@st.composite
def mutated_bvh(draw):
    lines = list(_FUZZ_BASE)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["drop", "dup", "edit", "insert", "swap"]))
        i = draw(st.integers(0, len(lines) - 1)) if lines else 0
        if op == "drop" and lines:
            del lines[i]
        elif op == "dup" and lines:
            lines.insert(i, lines[i])
        elif op == "swap" and len(lines) > 1:
            k = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[k] = lines[k], lines[i]
        elif op == "edit" and lines:
            toks = lines[i].split() or [""]
            k = draw(st.integers(0, len(toks) - 1))
            toks[k] = draw(st.sampled_from(["", "{", "}", "nan", "-inf", "1e999", "JOINT", "End", "Site",
                                            "CHANNELS", "99999999", "-3", "0", "²", "\x00", "Frames:", "MOTION"])
                           | st.text(max_size=6))
            lines[i] = " ".join(toks)
        else:
            lines.insert(i, draw(st.text(max_size=30)))
    return draw(st.sampled_from(["\n", "\r\n", "\r"])).join(lines)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(mutated_bvh(), st.text(max_size=200)))
def test_fuzz_parser_only_raises_bvherror(text):
    try:
        b = parse_bvh(text, "fuzz.bvh")
    except BVHError:
        return
    p = forward_kinematics(b)
    assert p.shape == (b.num_frames, len(b.names), 3)
