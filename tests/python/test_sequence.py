"""Sequences (docs/contract.md, "Sequences"): parsing, the join maths on synthetic clips, and the
behaviour on the shipped bandai-1p model (continuity, bone lengths, loop, in place, foot cleanup),
the command line and the golden fixture."""
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import REST_POSE

from actformer.noise import seeded_noise
from actformer.sequence import (
    SequenceOptions,
    Step,
    anchor,
    assemble,
    bone_length_error,
    compose,
    contact_runs,
    decompose,
    facing,
    foot_skating,
    frame_anchors,
    frame_facing,
    horizontal_speed,
    join,
    map_onto,
    parse_sequence,
    positions,
    rotate_y,
    run_clips,
    seam_cost,
    sequence_length,
    slerp,
)
from actformer.skeleton import JOINT_NAMES, limb_lengths, to_canonical

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "public" / "models" / "bandai-1p.onnx"
U0 = to_canonical(REST_POSE)
L0 = limb_lengths(REST_POSE)


# --------------------------------------------------------------------------- synthetic motion

def _rot_x(v, a):
    out = np.array(v, dtype=np.float64)
    y, z = v[..., 1], v[..., 2]
    out[..., 1] = y * np.cos(a) - z * np.sin(a)
    out[..., 2] = y * np.sin(a) + z * np.cos(a)
    return out


def walk(frames, heading=0.0, start=(0.0, 0.0), phase=0.0, speed=0.03, t0=0):
    """Canonical [1, F, 25, 3]: a figure walking straight ahead (+z before `heading` turns it),
    legs and arms swinging; frame t of walk(t0=k) is frame t + k of walk(t0=0)."""
    t = np.arange(t0, t0 + frames, dtype=np.float64)
    swing = 0.5 * np.sin(phase + 2 * np.pi * t / 30)[:, None]
    m = np.repeat(U0[None, None], frames, axis=1)
    for joints, sign in (((13, 14), 1.0), ((17, 18), -1.0), ((5, 6), -0.6), ((9, 10), 0.6)):
        for j in joints:
            m[0, :, j] = _rot_x(np.broadcast_to(U0[j], (frames, 3)), sign * swing[:, 0])
    m[0, :, 0] = np.stack([np.zeros(frames), 1.0 + 0.01 * np.cos(2 * swing[:, 0]), speed * t], axis=-1)
    m = rotate_y(m, heading)
    m[0, :, 0, 0] += start[0]
    m[0, :, 0, 2] += start[1]
    return m


class FakeSampler:
    """The Sampler interface over synthetic walks; the noise picks heading, start and phase, the
    class the speed. Records every call."""

    def __init__(self, frames=60):
        self.meta = {"id": "fake", "persons": 1, "frames": frames, "fps": 30, "latent_size": 2,
                     "classes": [{"index": 0, "name": "walk", "label": "walk forward"},
                                 {"index": 1, "name": "stroll", "label": "stroll"}],
                     "limb_lengths": L0.tolist()}
        self.persons, self.frames, self.latent_size = 1, frames, 2
        self.class_names = ["walk", "stroll"]
        self.num_classes = 2
        self.calls = []

    def __call__(self, class_id, noise):
        self.calls.append((np.array(class_id), np.array(noise)))
        clips = [walk(self.frames, heading=float(n[0, 0]), start=(float(n[0, 1]), float(n[0, 2])),
                      phase=float(n[1, 0]), speed=0.02 + 0.01 * int(c)) for c, n in zip(class_id, noise)]
        return positions(np.concatenate(clips), L0)[:, None].astype(np.float32)


@pytest.fixture(scope="module")
def sampler():
    from actformer.sampling import load_sampler
    return load_sampler(MODEL)


def _steps(joints):
    """Per frame step: largest joint displacement (m) and largest horizontal root displacement."""
    j = np.asarray(joints, dtype=np.float64)
    joint = np.linalg.norm(np.diff(j, axis=1), axis=-1).max(axis=(0, 2))
    root = np.linalg.norm(np.diff(j[:, :, 0][..., [0, 2]], axis=1), axis=-1).max(axis=0)
    return joint, root


# --------------------------------------------------------------------------- parsing

CLASSES = [{"index": 0, "name": "walk", "label": "walk"}, {"index": 1, "name": "bye", "label": "wave goodbye (one hand)"},
           {"index": 2, "name": "bow", "label": "bow"}]


@pytest.mark.parametrize("text, steps", [
    ("walk", [Step(0)]),
    ("walk:7", [Step(0, 7)]),
    ("walk:*:40", [Step(0, None, 40)]),
    ("walk::40", [Step(0, None, 40)]),
    ("walk:", [Step(0)]),
    ("walk:4294967295:16", [Step(0, 4294967295, 16)]),
    ("2", [Step(2)]),
    ("wave goodbye (one hand):3", [Step(1, 3)]),
    ("walk:7,bye,bow:*:40,1::60", [Step(0, 7), Step(1), Step(2, None, 40), Step(1, None, 60)]),
    # as the page reads it: spaces around steps and fields, names and labels in any case, empty frames
    (" Walk : 7 , WAVE GOODBYE (one hand) ,bow:1:", [Step(0, 7), Step(1), Step(2, 1)]),
])
def test_parse_good_forms(text, steps):
    assert parse_sequence(text, CLASSES, frames=60, blend=8) == steps


@pytest.mark.parametrize("text, words", [
    ("", ["empty"]),
    ("walk,,bow", ["step 2 of 3", "empty"]),
    ("walk,", ["step 2 of 2", "empty"]),
    ("walk,dance:3", ["step 2 of 2", "'dance:3'", "unknown action 'dance'", "walk, bye, bow"]),
    ("3", ["step 1", "unknown action '3'"]),
    ("Wlak", ["unknown action 'Wlak'"]),
    ("walk:x", ["step 1", "seed 'x'", "[0, 4294967295]"]),
    ("walk:-1", ["seed '-1'"]),
    ("bow,walk:4294967296", ["step 2", "seed '4294967296'"]),
    ("walk:1:10", ["step 1", "frames 10", "[16, 60]"]),
    ("walk,bye:1:61", ["step 2", "frames 61"]),
    ("walk:1:4o", ["step 1", "frames '4o'"]),
    (",".join(["walk"] * 65), ["65 steps", "at most 64"]),
    ("walk:1:40:2", ["step 1", "too many"]),
])
def test_parse_bad_forms_name_the_step(text, words):
    with pytest.raises(ValueError) as e:
        parse_sequence(text, CLASSES, frames=60, blend=8)
    for w in words:
        assert w in str(e.value)


def test_options_are_checked():
    for bad in (dict(candidates=0), dict(candidates=33), dict(blend=1), dict(blend=17), dict(seed=-1), dict(seed=2 ** 32),
                dict(tail=-1), dict(tail=2.0)):
        with pytest.raises(ValueError):
            SequenceOptions(**bad).check()
    SequenceOptions(tail=44).check(frames=60)
    with pytest.raises(ValueError, match=r"tail 45.*\[0, 44\]"):
        SequenceOptions(tail=45).check(frames=60)


# --------------------------------------------------------------------------- the maths, synthetic

def test_slerp_is_unit_and_hits_the_ends():
    rng = np.random.default_rng(0)
    a, c = rng.normal(size=(2, 50, 3))
    a /= np.linalg.norm(a, axis=-1, keepdims=True)
    c /= np.linalg.norm(c, axis=-1, keepdims=True)
    for w in (0.0, 0.3, 1.0):
        s = slerp(a, c, w)
        assert np.allclose(np.linalg.norm(s, axis=-1), 1.0)
    assert np.allclose(slerp(a, c, 0.0), a) and np.allclose(slerp(a, c, 1.0), c)
    assert np.allclose(slerp(a, a, 0.4), a)                                  # parallel: normalised lerp
    half = slerp(a, c, 0.5)                                                   # equal angles to both ends
    assert np.allclose((half * a).sum(-1), (half * c).sum(-1))


def test_join_removes_a_rigid_offset():
    """A clip that continues the motion but was generated elsewhere, facing elsewhere: the join
    puts it back, and the result is the uninterrupted walk."""
    b, full = 8, walk(112)
    out = full[:, :60]
    clip = rotate_y(walk(60, t0=52), 0.9)
    clip[:, :, 0, 0] += 3.0
    clip[:, :, 0, 2] -= 2.0
    joined, k, costs, yaw = join(out, [clip], L0, b)
    assert joined.shape[1] == 60 + 60 - b and k == 0
    assert costs[0] < 1e-9 and abs(yaw + 0.9) < 1e-9
    assert np.abs(positions(joined, L0) - positions(full, L0)).max() < 1e-9


def test_mapped_clip_continues_at_the_anchor_and_facing():
    b = 8
    out = walk(60, heading=0.4, start=(1.0, -2.0))
    other = walk(60, heading=-2.5, start=(-4.0, 7.0), phase=1.3)
    mapped, _, _ = map_onto(out, other, L0, b)
    pa, pc = positions(out[:, -b:], L0), positions(mapped[:, :b], L0)
    assert np.allclose(anchor(pa), anchor(pc), atol=1e-12)
    assert abs(np.angle(np.exp(1j * (facing(pa) - facing(pc))))) < 1e-12
    # a rigid map: poses unchanged up to the yaw, heights unchanged
    assert np.allclose(mapped[:, :, 0, 1], other[:, :, 0, 1])
    assert np.allclose(np.linalg.norm(np.diff(mapped[:, :, 0], axis=1), axis=-1),
                       np.linalg.norm(np.diff(other[:, :, 0], axis=1), axis=-1))


def test_join_picks_the_lowest_cost_ties_to_the_lower_k():
    b, full = 8, walk(112)
    out = full[:, :60]
    good = walk(60, t0=52, heading=2.0, start=(5.0, 5.0))      # the exact continuation, moved
    poor = [walk(60, t0=52, phase=p) for p in (0.8, 2.0, 3.0)]
    _, k, costs, _ = join(out, [poor[0], poor[1], good, poor[2]], L0, b)
    assert k == 2 and costs[2] < 1e-9 and min(costs[:2] + costs[3:]) > 1e-3
    _, k, costs, _ = join(out, [poor[1], poor[0], poor[0]], L0, b)
    assert k == 1 and costs[1] == costs[2]
    # the cost: zero for the same window, positive for a different one
    pa = positions(out[:, -b:], L0)
    assert seam_cost(pa, pa) == 0.0 and seam_cost(pa, positions(poor[0][:, :b], L0)) > 0


def test_compose_runs_the_candidates_the_contract_names():
    s = FakeSampler()
    opt = SequenceOptions(seed=4294967290, candidates=5, blend=6)
    steps = [Step(0), Step(1, 123, 40), Step(0, None, 30)]
    r = compose(s, steps, opt)
    # one run per step: step 0 unpinned -> seed S alone; pinned -> that seed alone; later -> K
    batches = [(len(c), n) for c, n in s.calls]
    assert [b for b, _ in batches] == [1, 1, 5]
    assert np.array_equal(s.calls[0][1], seeded_noise(4294967290, 1, 2, 60))
    assert np.array_equal(s.calls[1][1], seeded_noise(123, 1, 2, 60))
    assert np.array_equal(s.calls[2][1], seeded_noise((4294967290 + 32) % 2 ** 32, 5, 2, 60))
    assert [x["seed"] for x in r["steps"][:2]] == [4294967290, 123]        # a pinned seed is kept
    # the chosen candidate of step 2 is the lowest cost against the output so far
    clips = [(seed, s(c, n)) for (seed, _), (c, n) in zip(run_clips(FakeSampler(), steps, opt), s.calls)]
    so_far, _, _ = assemble(clips[:2], steps[:2], opt, L0, 60)
    costs = [map_onto(so_far, decompose(c[:, :30]), L0, 6)[1] for c in clips[2][1]]
    k = int(np.argmin(costs))
    assert r["steps"][2]["seed"] == (4294967290 + 32 + k) % 2 ** 32
    assert r["steps"][2]["cost"] == pytest.approx(min(costs), abs=1e-12)
    assert r["steps"][2]["cost0"] == pytest.approx(costs[0], abs=1e-12)
    assert r["joints"].shape == (1, 56 + 40 + 30 - 2 * 6, 25, 3) and r["joints"].dtype == np.float32   # T - tail = 56
    assert [x["start"] for x in r["steps"]] == [0, 50, 84] and r["junctions"] == [50, 84]


def test_synthetic_sequence_is_continuous_and_exact():
    s = FakeSampler()
    for opt in (SequenceOptions(seed=3, candidates=4), SequenceOptions(seed=3, candidates=4, loop=True)):
        r = compose(s, [Step(0), Step(1, None, 40), Step(0), Step(1, 9, 30)], opt)
        joint, root = _steps(r["joints"])
        inside = np.ones(len(joint), bool)
        for j in r["junctions"]:
            inside[max(0, j - 1):j + opt.blend + 1] = False
        for x in (joint, root):
            assert x[~inside].max() <= 3 * np.median(x[inside])
        assert bone_length_error(r["joints"], L0) < 1e-5


# --------------------------------------------------------------------------- the shipped model

def test_length_and_bone_lengths(sampler):
    lengths = np.asarray(sampler.meta["limb_lengths"])
    steps = parse_sequence("walk:1,bye::40,bow:*:40", sampler.meta["classes"], 60)
    for kw, n in ((dict(), 120), (dict(loop=True, in_place=True, foot_cleanup=True), 112), (dict(blend=16), 104),
                  (dict(tail=0), 124), (dict(tail=20, loop=True), 96)):
        opt = SequenceOptions(**kw)
        r = compose(sampler, steps, opt)
        assert r["joints"].shape == (1, n, 25, 3) and n == sequence_length([60 - opt.tail, 40, 40], opt.blend, opt.loop)
        assert r["steps"][0]["frames"] == 60 - opt.tail
        assert bone_length_error(r["joints"], lengths) < 1e-5


def test_the_first_clip_is_used_as_generated(sampler):
    r = compose(sampler, [Step(0, 5, 40), Step(6)], SequenceOptions())
    clip = sampler([0], seeded_noise(5, 1, sampler.latent_size, sampler.frames))[0]
    assert np.abs(r["joints"][:, :40 - 8] - clip[:, :40 - 8]).max() < 1e-5


def test_no_jumps_at_junctions(sampler):
    for text in ("walk:1,walk::40,walk:*:40,walk", "run:2,run,run"):
        for k in (8, 1):
            opt = SequenceOptions(seed=3, candidates=k)
            r = compose(sampler, parse_sequence(text, sampler.meta["classes"], 60), opt)
            joint, root = _steps(r["joints"])     # the default tail leaves out the model's snapping last frames
            inside = np.ones(len(joint), bool)
            for j in r["junctions"]:
                inside[max(0, j - 1):j + opt.blend + 1] = False
            for x in (joint, root):
                assert x[~inside].max() <= 3 * np.median(x[inside]), (text, k)


def test_candidate_search_lowers_the_seam_cost(sampler):
    r = compose(sampler, parse_sequence("walk:1,bow,bye,run", sampler.meta["classes"], 60), SequenceOptions(seed=5))
    for s in r["steps"][1:]:
        assert s["cost"] <= s["cost0"] and s["candidates"] == 8
    assert sum(s["cost"] for s in r["steps"][1:]) < sum(s["cost0"] for s in r["steps"][1:])


def test_loop_closes(sampler):
    opt = SequenceOptions(seed=2, loop=True)
    r = compose(sampler, parse_sequence("walk:1,walk::40,walk:*:40", sampler.meta["classes"], 60), opt)
    j = r["joints"].astype(np.float64)
    joint, root = _steps(j)
    wrap = np.concatenate([j[:, -1:], j[:, :1]], axis=1)
    wjoint, wroot = _steps(wrap)
    assert wjoint[0] <= 3 * np.median(joint) and wroot[0] <= 3 * np.median(root)
    assert wjoint[0] <= joint.max() and wroot[0] <= root.max()
    yaw = frame_facing(j)
    turn = np.abs(np.angle(np.exp(1j * np.diff(yaw))))
    assert abs(np.angle(np.exp(1j * (yaw[0] - yaw[-1])))) <= max(3 * np.median(turn), turn.max())
    # and without the loop correction the ends are metres apart: the walk travels
    r2 = compose(sampler, parse_sequence("walk:1,walk::40,walk:*:40", sampler.meta["classes"], 60), SequenceOptions(seed=2))
    assert np.linalg.norm(r2["joints"][0, -1, 0] - r2["joints"][0, 0, 0]) > 10 * wroot[0]


def test_in_place_keeps_the_anchor(sampler):
    steps = parse_sequence("walk:1,run::40,walk-left:*", sampler.meta["classes"], 60)
    for kw in (dict(in_place=True), dict(in_place=True, loop=True), dict(in_place=True, loop=True, foot_cleanup=True)):
        r = compose(sampler, steps, SequenceOptions(seed=4, **kw))
        a = frame_anchors(r["joints"].astype(np.float64))
        assert np.abs(a - a[0]).max() < 1e-5, kw
    free = compose(sampler, steps, SequenceOptions(seed=4))
    a = frame_anchors(free["joints"].astype(np.float64))
    assert np.abs(a - a[0]).max() > 1.0                                        # it does travel otherwise


def test_foot_cleanup_pins_the_ankles(sampler):
    lengths = np.asarray(sampler.meta["limb_lengths"])
    steps = parse_sequence("walk:1,walk::40,walk:*,walk-right", sampler.meta["classes"], 60)
    raw = compose(sampler, steps, SequenceOptions(seed=7))["joints"].astype(np.float64)
    clean = compose(sampler, steps, SequenceOptions(seed=7, foot_cleanup=True))["joints"].astype(np.float64)
    before, after, touched = [], [], np.zeros(raw.shape[1], bool)
    for a in (14, 18):
        for t0, t1 in contact_runs(raw[0, :, a]):
            before.append(horizontal_speed(raw[0, :, a][:, [0, 2]])[t0 + 1:t1])
            after.append(horizontal_speed(clean[0, :, a][:, [0, 2]])[t0 + 1:t1])
            touched[max(0, t0 - 3):t1 + 4] = True
    before, after = np.concatenate(before), np.concatenate(after)
    assert len(before) > 20 and after.mean() < 0.2 * before.mean()
    assert foot_skating(clean)[0] < foot_skating(raw)[0]
    assert bone_length_error(clean, lengths) < 1e-5
    # only the legs move, and only around contacts
    others = [j for j in range(25) if j not in (13, 14, 15, 17, 18, 19)]
    assert np.abs(clean[:, :, others] - raw[:, :, others]).max() < 1e-6
    assert np.abs(clean[:, ~touched] - raw[:, ~touched]).max() < 1e-6


def test_deterministic(sampler):
    steps = parse_sequence("walk,bye::40,bow:*:40", sampler.meta["classes"], 60)
    opt = SequenceOptions(seed=9, candidates=4, loop=True, in_place=True, foot_cleanup=True)
    a, b = compose(sampler, steps, opt), compose(sampler, steps, opt)
    assert np.array_equal(a["joints"], b["joints"]) and a["steps"] == b["steps"]


# --------------------------------------------------------------------------- command line and fixture

def test_cli_writes_a_sequence(tmp_path):
    from actformer.data.bvh import forward_kinematics, read_bvh
    from actformer.generate import main
    args = ["--model", str(MODEL), "--sequence", "walk:7,bye::40,bow", "--sequence-seed", "3", "--candidates", "4",
            "--blend", "6", "--tail", "2", "--loop", "--in-place", "--foot-cleanup"]
    assert main(args + ["--out", str(tmp_path / "s.json")]) == 0
    doc = json.loads((tmp_path / "s.json").read_text())
    n = 58 + 40 + 58 - 2 * 6 - 6
    assert np.array(doc["joints"]).shape == (1, n, 25, 3) and doc["frames"] == n
    assert [s["seed"] for s in doc["steps"]][0] == 7 and doc["steps"][1]["seed"] in range(3 + 16, 3 + 20)
    assert doc["chosen"] == f"walk:7:58,bye:{doc['steps'][1]['seed']}:40,bow:{doc['steps'][2]['seed']}:58"
    assert doc["options"] == {"seed": 3, "candidates": 4, "blend": 6, "tail": 2, "loop": True, "in_place": True,
                              "foot_cleanup": True}
    assert main(args + ["--out", str(tmp_path / "s.npy")]) == 0
    assert np.abs(np.load(tmp_path / "s.npy") - np.array(doc["joints"])).max() < 1e-4
    assert main(args + ["--out", str(tmp_path / "s.bvh")]) == 0
    bvh = read_bvh(tmp_path / "s.bvh")
    pos = forward_kinematics(bvh) / 100.0
    idx = [bvh.names.index(name) for name in JOINT_NAMES]
    assert bvh.num_frames == n and np.abs(pos[:, idx] - np.array(doc["joints"][0])).max() < 0.01


@pytest.mark.parametrize("args", [
    ["--sequence", "walk,dance"],
    ["--sequence", "walk:x"],
    ["--sequence", "walk:1:10"],
    ["--sequence", ""],
    ["--sequence", "walk", "--candidates", "0"],
    ["--sequence", "walk", "--blend", "40"],
    ["--sequence", "walk", "--seed", "3"],
    ["--sequence", "walk", "--tail", "45"],
    ["--action", "walk", "--loop"],
    ["--action", "walk", "--tail", "2"],
    ["--sequence", "walk", "--action", "walk"],
])
def test_cli_rejects_bad_input(tmp_path, capsys, args):
    from actformer.generate import main
    out = tmp_path / "bad.json"
    try:
        rc = main(["--model", str(MODEL), *args, "--out", str(out)])
    except SystemExit as e:       # argparse's own errors (mutually exclusive options)
        rc = e.code
    assert rc == 2 and not out.exists() and list(tmp_path.iterdir()) == []
    assert capsys.readouterr().err.strip()


@pytest.mark.parametrize("model_id", ["bandai-1p", "cmu-2p"])
def test_golden_fixture_is_current(model_id):
    """The fixture the TypeScript side is checked against matches what this code computes now."""
    from actformer.sampling import load_sampler
    path = ROOT / "tests" / "fixtures" / f"{model_id}-sequence-golden.json"
    doc = json.loads(path.read_text())
    s = load_sampler(ROOT / "public" / "models" / f"{model_id}.onnx")
    assert doc["id"] == model_id and len(doc["cases"]) == 2 and path.stat().st_size < 420_000
    assert {c["options"]["loop"] for c in doc["cases"]} == {False, True}
    for case in doc["cases"]:
        opt = SequenceOptions(**case["options"])
        steps = parse_sequence(case["sequence"], s.meta["classes"], s.frames, opt.blend)
        assert len(steps) == 3 and any(st.seed is None for st in steps[1:]) and opt.candidates == 4
        r = compose(s, steps, opt)
        assert [{"class_id": x["class_id"], "seed": x["seed"], "frames": x["frames"]} for x in r["steps"]] == case["steps"]
        assert np.abs(r["joints"] - np.array(case["joints"])).max() < 2e-5


def test_cli_writes_the_fixture(tmp_path):
    from actformer.generate import main
    out = tmp_path / "f.json"
    assert main(["--model", str(MODEL), "--write-sequence-fixture", str(out)]) == 0
    got, want = (json.loads(f.read_text()) for f in (out, ROOT / "tests" / "fixtures" / "bandai-1p-sequence-golden.json"))
    # the same cases, steps and seeds; the numbers to the last rounded digit (onnxruntime's sums may
    # round the fifth decimal the other way from run to run)
    strip = lambda doc: {**doc, "cases": [{k: v for k, v in c.items() if k not in ("joints", "costs")} for c in doc["cases"]]}
    assert strip(got) == strip(want)
    for g, w in zip(got["cases"], want["cases"]):
        assert np.abs(np.array(g["joints"]) - np.array(w["joints"])).max() <= 2e-5
        assert [c is None for c in g["costs"]] == [c is None for c in w["costs"]]
        assert np.allclose([c or 0 for c in g["costs"]], [c or 0 for c in w["costs"]], atol=1e-5)
    assert main(["--write-sequence-fixture", str(out)]) == 2                  # a path needs a model
