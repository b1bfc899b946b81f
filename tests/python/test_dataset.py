"""Dataset files (deterministic, atomic), canonical form, the real builds and the feeder."""
import hashlib
import os
from pathlib import Path

import numpy as np
import pytest
import torch
from bvh_helpers import bandai_like_spec, bandai_motion, write_bvh

from actformer.data.bvh import BVHError
from actformer.data.dataset import build, build_from_bvh, default_src, load_dataset
from actformer.data.feeder import Feeder
from actformer.skeleton import fk, limb_lengths, to_canonical

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[2]



def _write(path, frames, seed, root=(0.0, 0.0, 0.0)):
    spec = bandai_like_spec()
    path.write_text(write_bvh(spec, bandai_motion(spec, frames, seed, root)))
    return path.name


def tiny(tmp_path, out="tiny.npz", persons=1, labels=(0, 0, 1, -1), frames=(90, 70, 130, 20)):
    """A small dataset from BVH files this test writes (Bandai convention, 30 fps)."""
    src = tmp_path / "src"
    src.mkdir(exist_ok=True)
    jobs = []
    for k, (lab, n) in enumerate(zip(labels, frames)):
        rels = [_write(src / f"t{k}_p{p}.bvh", n, seed=10 * k + p, root=(120.0 * p, 0.0, 60.0 * p))
                for p in range(persons)]
        jobs.append((f"take{k}", lab, "extra" if lab < 0 else ("test" if k == 1 else "train"), rels, f"toy {k}"))
    ncls = max(labels) + 1
    return build_from_bvh(tmp_path / out, "tiny", persons, [(f"c{i}", f"class {i}") for i in range(ncls)],
                          jobs, src, split_rule="take1 -> test", licence="test", attribution="test")


def test_build_is_deterministic_and_loads(tmp_path):
    a = tiny(tmp_path, "a.npz")
    b = tiny(tmp_path, "b.npz")
    assert a.read_bytes() == b.read_bytes()
    ds = load_dataset(a)
    assert ds.sha256 == hashlib.sha256(a.read_bytes()).hexdigest()
    assert ds.persons == 1 and ds.class_names == ["c0", "c1"] and ds.fps == 30
    assert ds.limb_lengths.dtype == np.float32 and ds.limb_lengths.shape == (25,) and ds.limb_lengths[0] == 0
    assert [t.name for t in ds.takes] == ["take0", "take1", "take2", "take3"]
    assert [t.split for t in ds.takes] == ["train", "test", "train", "extra"]
    t = ds.takes[0]
    assert t.motion.shape == (1, 90, 25, 3) and t.motion.dtype == np.float32 and t.label == 0
    assert ds.meta["extra_takes"][0]["name"] == "take3"
    assert {"path", "sha256"} <= set(ds.meta["sources"][0])
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


def test_canonical_form(tmp_path):
    ds = load_dataset(tiny(tmp_path))
    for t in ds.takes:
        norms = np.linalg.norm(t.motion[..., 1:, :], axis=-1)
        np.testing.assert_allclose(norms, 1, atol=1e-6)  # unit limb vectors
        roots = t.motion[..., 0, :]
        np.testing.assert_allclose(roots[..., [0, 2]].mean(axis=(0, 1)), 0, atol=1e-5)  # centred in x, z
        j = ds.joints(t)
        # a rigid source skeleton: bone lengths constant over time, and FK/canonical round trip
        assert limb_lengths(j).std(axis=1).max() < 1e-5
        np.testing.assert_allclose(to_canonical(j), t.motion, atol=1e-5)
        np.testing.assert_allclose(fk(to_canonical(j), ds.limb_lengths), j, atol=1e-5)
        feet = j[..., [14, 15, 18, 19], 1].min(axis=-1)
        assert abs(np.percentile(feet, 5)) < 1e-4  # feet on the floor


def test_two_persons_keep_relative_placement(tmp_path):
    ds = load_dataset(tiny(tmp_path, persons=2, labels=(0, 0), frames=(64, 61)))
    for t in ds.takes:
        j = ds.joints(t)
        gap = j[1, :, 0] - j[0, :, 0]  # person B was placed +1.2 m in x and +0.6 m in z in the files
        assert np.abs(gap[:, [0, 2]] - [1.2, 0.6]).max() < 0.05
        np.testing.assert_allclose(gap[:, 1], 0, atol=0.05)


def test_trim_keeps_the_span_and_records_it(tmp_path):
    """A recipe's trim keeps only its frames of a take (and says so in the metadata); the skeleton
    and the untrimmed takes stay as they were."""
    full = load_dataset(tiny(tmp_path, "full.npz"))
    src = tmp_path / "src"
    jobs = [(f"take{k}", lab, "extra" if lab < 0 else ("test" if k == 1 else "train"), [f"t{k}_p0.bvh"], f"toy {k}")
            for k, lab in enumerate((0, 0, 1, -1))]
    out = build_from_bvh(tmp_path / "trim.npz", "tiny", 1, [("c0", "class 0"), ("c1", "class 1")], jobs, src,
                         trim=lambda name, label, joints: (10, 70) if name == "take0" else None,
                         trim_rule="toy rule", split_rule="take1 -> test", licence="test", attribution="test")
    ds = load_dataset(out)
    assert ds.meta["trim"] == {"rule": "toy rule", "takes": {"take0": [10, 70, 90]}}
    assert [t.frames for t in ds.takes] == [60, 70, 130, 20]
    np.testing.assert_array_equal(ds.limb_lengths, full.limb_lengths)
    np.testing.assert_allclose(ds.joints(ds.takes[0])[:, :, 1:] - ds.joints(ds.takes[0])[:, :, :1],
                               full.joints(full.takes[0])[:, 10:70, 1:] - full.joints(full.takes[0])[:, 10:70, :1],
                               atol=1e-5)  # the same poses, re-centred on the kept frames
    np.testing.assert_array_equal(ds.takes[2].motion, full.takes[2].motion)


def test_dance_span_cuts_the_walk_in_and_out():
    from actformer.data.sources.cmu import dance_span
    t = np.arange(100)
    gap = np.where(t < 20, 2.0 - t * 0.06, np.where(t >= 80, 0.6 + (t - 80) * 0.07, 0.6))  # meet, dance, part
    gap[50] = 1.5  # an open turn in the middle stays
    joints = np.zeros((2, 100, 25, 3))
    joints[1, :, :, 0] = gap[:, None]
    joints[:, :, :, 1] = 5.0  # height does not count
    start, stop = dance_span(joints, reach=1.2)
    assert (start, stop) == (np.flatnonzero(gap <= 1.2)[0], np.flatnonzero(gap <= 1.2)[-1] + 1) == (14, 89)
    with pytest.raises(ValueError, match="never come within 0.5 m"):
        dance_span(joints, reach=0.5)


def test_failed_build_leaves_nothing(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    (src / "bad.bvh").write_text("HIERARCHY\nROOT x\n{\n")
    out = tmp_path / "out.npz"
    with pytest.raises(BVHError):
        build_from_bvh(out, "bad", 1, [("a", "a")], [("t", 0, "train", ["bad.bvh"], "")], src)
    assert os.listdir(tmp_path) == ["src"]


def test_feeder(tmp_path):
    ds = load_dataset(tiny(tmp_path, labels=(0, 0, 1, -1, 1, 1), frames=(90, 70, 130, 200, 300, 61)))
    f = Feeder(ds, "train", frames=60, seed=3)
    assert [t.name for t in f.takes] == ["take0", "take2", "take4", "take5"]  # no test/extra/short takes
    assert f.num_windows == 1 + 2 + 5 + 1 == len(f)
    x, y = f.sample_batch(16, 7)
    assert x.shape == (16, 3, 25, 60) and x.dtype == torch.float32 and y.dtype == torch.int64
    x2, y2 = f.sample_batch(16, np.random.default_rng(7))
    assert torch.equal(x, x2) and torch.equal(y, y2)
    g = torch.Generator().manual_seed(1)
    xa, _ = f.sample_batch(4, g)
    xb, _ = f.sample_batch(4, torch.Generator().manual_seed(1))
    assert torch.equal(xa, xb)
    assert torch.equal(Feeder(ds, seed=5).sample_batch(8)[0], Feeder(ds, seed=5).sample_batch(8)[0])
    # crops are re-centred in x and z; channels are (person, xyz) and limbs are unit vectors
    np.testing.assert_allclose(x[:, [0, 2], 0, :].mean(-1), 0, atol=1e-5)
    np.testing.assert_allclose(x[:, :, 1:, :].norm(dim=1), 1, atol=1e-5)
    # class balance: class 0 has 1/8 of the start frames, balanced sampling evens it out
    yb = Feeder(ds, class_balanced=True).sample_batch(2000, 0)[1]
    yu = Feeder(ds, class_balanced=False).sample_batch(2000, 0)[1]
    assert abs((yb == 0).float().mean() - 0.5) < 0.05
    assert (yu == 0).float().mean() < 0.2
    assert sum(1 for _ in f.epoch(4)) == 3
    with pytest.raises(ValueError):
        Feeder(ds, "test", frames=90)


def test_feeder_two_persons_one_class(tmp_path):
    ds = load_dataset(tiny(tmp_path, persons=2, labels=(0, 0), frames=(64, 61)))
    assert ds.num_classes == 1
    f = Feeder(ds, "train")
    x, y = f.sample_batch(5, 0)
    assert x.shape == (5, 6, 25, 60) and (y == 0).all()
    full = ds.takes[0].motion  # channel p*3 + c is person p, axis c
    s = next(s for s in range(5) if torch.allclose(x[0, 4, 5], torch.from_numpy(full[1, s:s + 60, 5, 1])))
    assert torch.allclose(x[0, 0, 7], torch.from_numpy(full[0, s:s + 60, 7, 0]))


def test_show_cli_renders_png(tmp_path, capsys):
    from actformer.data.__main__ import main
    path = tiny(tmp_path)
    png = tmp_path / "s.png"
    main(["show", str(path), "--png", str(png), "--class", "c1", "--frames", "30"])
    out = capsys.readouterr().out
    assert "extra take" in out and "take3" in out and png.stat().st_size > 1000


SRC = default_src()


@pytest.mark.skipif(not (SRC / "cmu_salsa_pairs").is_dir(), reason="shared/data not present")
def test_real_cmu_build(tmp_path):
    out = build("cmu-2p", SRC, tmp_path / "cmu-2p.npz")
    committed = ROOT / "datasets" / "cmu-2p.npz"
    if committed.exists():
        assert out.read_bytes() == committed.read_bytes(), "datasets/cmu-2p.npz is stale: rebuild it"
    ds = load_dataset(out)
    assert ds.persons == 2 and ds.class_names == ["salsa"]
    assert {t.split for t in ds.takes if t.label == 0} == {"train", "test"}
    extra = [t for t in ds.takes if t.label < 0]
    assert [t.name for t in extra] == ["shake-hands_1819_01"] and extra[0].frames == 76
    j = ds.joints(ds.takes[0])
    assert 1.2 < np.median(j[:, :, 3, 1]) < 1.9  # heads up, metres
    gap = np.linalg.norm(j[1, :, 0, [0, 2]] - j[0, :, 0, [0, 2]], axis=0)
    assert 0.3 < np.median(gap) < 1.2  # partners dance close together
    salsa = [t for t in ds.takes if t.label == 0]
    assert set(ds.meta["trim"]["takes"]) == {t.name for t in salsa}  # every take has a walk-in to cut
    for t in salsa:  # the walk-in and walk-out are cut: each take starts and ends with the partners close
        j = ds.joints(t)
        gap = np.linalg.norm(j[1, :, 0][:, [0, 2]] - j[0, :, 0][:, [0, 2]], axis=-1)
        assert gap[0] <= 1.2 and gap[-1] <= 1.2 and np.median(gap) < 0.8, t.name
        assert t.frames == ds.meta["trim"]["takes"][t.name][1] - ds.meta["trim"]["takes"][t.name][0]
    for t in (ds.takes[0], extra[0]):  # Daz and MotionBuilder skeletons: left is the person's left
        j = ds.joints(t)
        for p in range(2):
            fwd = np.cross(j[p, :, 12] - j[p, :, 16], [0, 1, 0])
            toes = j[p, :, [15, 19]].mean(0) - j[p, :, [14, 18]].mean(0)
            assert np.median(np.sum(fwd * toes, axis=1)) > 0


@pytest.mark.skipif(not (SRC / "bandai_namco_motiondataset1").is_dir(), reason="shared/data not present")
def test_real_bandai_build(tmp_path):
    out = build("bandai-1p", SRC, tmp_path / "bandai-1p.npz")
    committed = ROOT / "datasets" / "bandai-1p.npz"
    if committed.exists():
        assert out.read_bytes() == committed.read_bytes(), "datasets/bandai-1p.npz is stale: rebuild it"
    ds = load_dataset(out)
    assert ds.persons == 1 and len(ds.class_names) == 16 and ds.class_names[0] == "walk"
    assert {t.style for t in ds.takes if t.split == "test"} == {"happy", "old"}
    assert "CC BY-NC 4.0" in ds.meta["licence"] and "Bandai Namco" in ds.meta["attribution"]
    j = ds.joints(next(t for t in ds.takes if t.name == "walk_normal_001"))
    assert 1.3 < np.median(j[0, :, 3, 1]) < 1.8
    # the person's left is on their left: (left hip - right hip) x up points forward, the way the toes point
    fwd = np.cross(j[0, :, 12] - j[0, :, 16], [0, 1, 0])
    toes = j[0, :, [15, 19]].mean(0) - j[0, :, [14, 18]].mean(0)
    assert np.median(np.sum(fwd * toes, axis=1)) > 0


def test_unknown_dataset_name():
    with pytest.raises(ValueError, match="unknown dataset 'nope'"):
        build("nope")


def _symmetric_lengths(data):
    from actformer.skeleton import MIRROR_PERMUTATION
    lengths = np.asarray(data.limb_lengths, dtype=np.float64)
    return (lengths + lengths[MIRROR_PERMUTATION]) / 2


def test_mirror_and_turn_keep_the_scene_a_scene(tiny_dataset):
    """A mirrored scene is the mirror image of the joint positions (x negated, left and right
    swapped); twice is the identity. A turn keeps every distance, heights and the partner distance."""
    from actformer.data.feeder import mirror_scene, rotate_scene
    from actformer.skeleton import MIRROR_PERMUTATION
    data = load_dataset(tiny_dataset(persons=2))
    m = np.asarray(data.takes[0].motion[:, :40], dtype=np.float64)        # (2, 40, 25, 3)
    lengths = _symmetric_lengths(data)
    pos, mpos = fk(m, lengths), fk(mirror_scene(m), lengths)
    reflected = pos[:, :, MIRROR_PERMUTATION] * np.array([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(mpos, reflected, atol=1e-9)
    np.testing.assert_allclose(mirror_scene(mirror_scene(m)), m)
    turned = fk(rotate_scene(m, 0.7), lengths)
    np.testing.assert_allclose(turned[..., 1], pos[..., 1], atol=1e-9)
    partner = lambda p: np.linalg.norm(p[0, :, 0] - p[1, :, 0], axis=-1)
    np.testing.assert_allclose(partner(turned), partner(pos), atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(turned[:, :, 7] - turned[:, :, 19], axis=-1),
                               np.linalg.norm(pos[:, :, 7] - pos[:, :, 19], axis=-1), atol=1e-9)


def test_speed_resampling_scales_velocity_and_keeps_unit_limbs():
    from actformer.data.feeder import resample_time
    rng = np.random.default_rng(0)
    m = rng.normal(size=(2, 69, 25, 3))
    m[:, :, 1:] /= np.linalg.norm(m[:, :, 1:], axis=-1, keepdims=True)
    m[:, :, 0] = np.arange(69)[None, :, None] * np.array([0.01, 0.0, 0.02])   # a straight walk
    out = resample_time(m, 60)                                                # 69 recorded frames in 60: 1.15x
    np.testing.assert_allclose(np.linalg.norm(out[:, :, 1:], axis=-1), 1.0, atol=1e-9)
    step = np.diff(out[0, :, 0], axis=0)
    np.testing.assert_allclose(step, np.broadcast_to(np.array([0.01, 0.0, 0.02]) * 68 / 59, step.shape), atol=1e-12)
    np.testing.assert_allclose(out[:, [0, -1]], m[:, [0, -1]], atol=1e-12)


def test_feeder_scene_augmentation(tiny_dataset):
    """Off, the feeder draws exactly the batches it drew before the option existed; on, every
    window is still a valid scene (unit limbs, roots centred) and about the asked share is mirrored."""
    from actformer.data.feeder import SceneAugment
    data = load_dataset(tiny_dataset(persons=2, frames=120))
    plain = Feeder(data, "train", frames=60, seed=1)
    off = Feeder(data, "train", frames=60, seed=1, scene=SceneAugment())
    a, b = plain.sample_batch(16, 5), off.sample_batch(16, 5)
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    on = Feeder(data, "train", frames=60, seed=1, scene=SceneAugment(mirror=0.5, rotate=180, speed=0.15))
    x, y = on.sample_batch(256, 5)
    v = x.view(256, 2, 3, 25, 60).permute(0, 1, 4, 3, 2).numpy()             # (B, P, T, 25, 3)
    np.testing.assert_allclose(np.linalg.norm(v[..., 1:, :], axis=-1), 1.0, atol=1e-5)
    np.testing.assert_allclose(v[:, :, :, 0, [0, 2]].mean(axis=(1, 2)), 0.0, atol=1e-5)
    # synthetic persons stand side by side along x, person 0 on the left: a mirror puts it right
    # (turns are up to 180 degrees, so look at the sign of the partner offset's x only without turns)
    mir = Feeder(data, "train", frames=60, seed=1, scene=SceneAugment(mirror=0.5))
    w = mir.sample_batch(256, 5)[0].view(256, 2, 3, 25, 60)
    flipped = (w[:, 0, 0, 0].mean(-1) > w[:, 1, 0, 0].mean(-1)).float().mean().item()
    assert 0.35 < flipped < 0.65
