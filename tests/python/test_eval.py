"""Evaluation: metrics against closed forms, the ST-GCN recognizer, and the evaluate CLI end to end.

Small and single-threaded: the machine is shared with training runs.
"""
import copy
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from actformer import evaluate as ev
from actformer import metrics
from actformer import recognizer as rz
from actformer.sequence import rotate_y
from actformer.skeleton import NUM_JOINTS, fk, limb_lengths

torch.set_num_threads(1)

# --------------------------------------------------------------------------------------------
# metrics


def test_fid_self_is_zero_and_mean_shift_adds_its_square():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((2000, 8)) @ rng.standard_normal((8, 8))
    assert metrics.fid(x, x) == pytest.approx(0.0, abs=1e-8)
    shift = np.array([0.5, -1.0, 2.0, 0, 0, 0, 0, 0.25])
    # same covariance, so the trace term vanishes and FID is |shift|^2
    assert metrics.fid(x, x + shift) == pytest.approx(shift @ shift, rel=1e-6)
    assert metrics.fid(x, x + 2 * shift) > metrics.fid(x, x + shift)


def test_fid_matches_closed_form_for_gaussians():
    rng = np.random.default_rng(1)
    mu1, mu2 = rng.standard_normal(4), rng.standard_normal(4)
    a, b = rng.uniform(0.5, 2, 4), rng.uniform(0.5, 2, 4)
    # diagonal: tr(S1 + S2 - 2 sqrt(S1 S2)) = sum (sqrt a - sqrt b)^2
    closed = np.sum((mu1 - mu2) ** 2) + np.sum((np.sqrt(a) - np.sqrt(b)) ** 2)
    assert metrics.fid_from_stats(mu1, np.diag(a), mu2, np.diag(b)) == pytest.approx(closed, rel=1e-10)
    # full, non-commuting covariances: agree with scipy's sqrtm of the product
    from scipy.linalg import sqrtm
    m1, m2 = rng.standard_normal((4, 4)), rng.standard_normal((4, 4))
    s1, s2 = m1 @ m1.T + 0.1 * np.eye(4), m2 @ m2.T + 0.1 * np.eye(4)
    ref = np.sum((mu1 - mu2) ** 2) + np.trace(s1 + s2 - 2 * np.real(sqrtm(s1 @ s2)))
    assert metrics.fid_from_stats(mu1, s1, mu2, s2) == pytest.approx(ref, rel=1e-8)
    # the sample estimate converges to the closed form
    x = rng.multivariate_normal(mu1, s1, 40000)
    y = rng.multivariate_normal(mu2, s2, 40000)
    assert metrics.fid(x, y) == pytest.approx(ref, rel=0.05)


def test_diversity_and_multimodality_on_constructed_features():
    rng = np.random.default_rng(2)
    # points of a regular simplex: every pair of distinct samples is exactly d apart
    d = 3.0
    simplex = np.eye(50) * d / np.sqrt(2)
    assert metrics.diversity(simplex, rng, pairs=200) == pytest.approx(d)
    # three classes, each a simplex of its own scale, far apart from each other
    feats, labels = [], []
    for c, dc in enumerate([1.0, 2.0, 6.0]):
        feats.append(np.eye(10) * dc / np.sqrt(2) + 100 * c)
        labels += [c] * 10
    feats = np.concatenate(feats)
    labels = np.array(labels)
    assert metrics.multimodality(feats, labels, rng, pairs_per_class=20) == pytest.approx(3.0)
    # identical samples within a class: zero multimodality
    assert metrics.multimodality(np.repeat(np.eye(3), 5, axis=0), np.repeat(np.arange(3), 5), rng) == 0.0
    # random features: diversity estimates the mean pairwise distance
    x = rng.standard_normal((300, 5))
    full = np.linalg.norm(x[:, None] - x[None], axis=-1)
    expected = full.sum() / (300 * 299)
    est = np.mean([metrics.diversity(x, rng, 200) for _ in range(50)])
    assert est == pytest.approx(expected, rel=0.02)


def test_confidence_interval_on_known_values():
    mean, ci = metrics.mean_ci([1, 2, 3, 4, 5])
    assert mean == 3.0
    assert ci == pytest.approx(1.96 * np.sqrt(2.0) / np.sqrt(5))
    assert metrics.mean_ci([7.0] * 20) == (7.0, 0.0)


def test_accuracy_is_mean_per_class_recall():
    labels = np.array([0] * 8 + [1] * 2)
    pred = np.array([0] * 8 + [0, 1])  # class 0 all right, class 1 half right
    assert metrics.accuracy(pred, labels, 3) == pytest.approx(0.75)  # class 2 absent: ignored
    assert np.isnan(metrics.per_class_recall(pred, labels, 3)[2])


def test_partner_facing_reads_how_the_couple_turns_to_each_other():
    """Two bodies 1 m apart along x: face to face gives 1, back to back -1, one facing the other
    while the other looks along z 0.5; the facing direction is where the feet point."""
    body = np.zeros((25, 3))
    body[[4, 12], 0], body[[8, 16], 0] = 0.2, -0.2     # facing +z: the left side at +x, the right at -x
    body[[15, 19], 2] = 0.15                           # toes ahead of the ankles
    turn = lambda b, deg: rotate_y(b, np.radians(deg))  # about the vertical, as the sequence code turns
    assert np.allclose(metrics.facing_directions(body), [0, 1])
    assert np.allclose(metrics.facing_directions(turn(body, 90)), [1, 0])  # turned to face +x
    def couple(a_deg, b_deg):
        j = np.zeros((1, 2, 4, 25, 3))
        j[0, 0] = turn(body, a_deg)
        j[0, 1] = turn(body, b_deg) + [1.0, 0, 0]
        return j
    assert metrics.partner_facing(couple(90, -90)) == pytest.approx([1.0])
    assert metrics.partner_facing(couple(-90, 90)) == pytest.approx([-1.0])
    assert metrics.partner_facing(couple(90, 0)) == pytest.approx([0.5])
    assert metrics.motion_statistics(couple(90, -90), 30)["partner_facing"] == pytest.approx(1.0)


def test_motion_statistics_on_constructed_motion():
    fps, T = 30, 61
    t = np.arange(T) / fps
    j = np.zeros((2, 2, T, 25, 3))
    j[:, :, :, 1:, 1] = 1.0                          # a body rigidly over its root
    j[:, 0, :, :, 0] += (0.5 * t)[:, None]            # person 1 walks along x at 0.5 m/s
    j[:, 1, :, :, 2] = 0.8                            # person 2 stands 0.8 m away in z ...
    j[:, 1, :, :, 0] += (0.5 * t)[:, None]            # ... and walks alongside
    s = metrics.motion_statistics(j, fps)
    assert s["root_speed"] == pytest.approx(0.5)
    assert s["joint_speed"] == pytest.approx(0.0, abs=1e-9)   # rigid: no motion relative to the root
    assert s["root_jitter"] == pytest.approx(0.0, abs=1e-6)   # constant velocity
    assert s["partner_distance"] == pytest.approx(np.hypot(0.0, 0.8))
    # a hand swinging at 1 m/s relative to the root; a root shaking +-1 cm every frame
    j[:, :, :, 11, 2] += t * 1.0
    j[:, :, :, 0, 1] += 0.01 * (-1.0) ** np.arange(T)
    s = metrics.motion_statistics(j, fps)
    assert s["root_jitter"] == pytest.approx(0.04 * fps * fps, rel=1e-6)  # |x'' | = 4 cm per frame^2
    assert s["joint_speed"] > 1.0 / 25                       # one joint of 25 moves at >= 1 m/s
    assert "partner_distance" not in metrics.motion_statistics(j[:, :1], fps)
    assert "partner_facing" not in metrics.motion_statistics(j[:, :1], fps)
    with pytest.raises(ValueError, match="joints must be"):
        metrics.motion_statistics(j[..., :2], fps)


# --------------------------------------------------------------------------------------------
# graph


def test_spatial_partitions():
    A = rz.spatial_adjacency(center=20)
    assert A.shape == (3, NUM_JOINTS, NUM_JOINTS)
    np.testing.assert_allclose(A.sum(axis=(0, 1)), 1.0, atol=1e-6)  # columns normalised
    assert np.all(A[0] == np.diag(np.diag(A[0])))  # root subset = the joint itself
    # ElbowLeft (5): ShoulderLeft (4) is nearer SpineShoulder (20), WristLeft (6) farther
    assert A[1, 4, 5] > 0 and A[2, 4, 5] == 0
    assert A[2, 6, 5] > 0 and A[1, 6, 5] == 0
    # the centre itself has no centripetal neighbour
    assert A[1, :, 20].sum() == 0


# --------------------------------------------------------------------------------------------
# synthetic motion: 3 classes that swing different limbs


def _rest_directions():
    r = np.random.default_rng(123)
    u = r.standard_normal((NUM_JOINTS, 3))
    u[:, 1] -= 1.0  # mostly hanging down, like a relaxed body
    return u / np.linalg.norm(u, axis=1, keepdims=True)


REST = _rest_directions()
LENGTHS = np.where(np.arange(NUM_JOINTS) == 0, 0.0, 0.2).astype(np.float32)
CLASS_LIMBS = [[5, 6, 7], [9, 10, 11], [13, 14, 17, 18]]  # left arm, right arm, legs
CLASS_AXES = [0, 1, 2]


def synth_motion(label, frames, rng, persons=1, amplitude=1.5):
    """Canonical (P, frames, 25, 3): a sinusoidal swing of the class's limbs, random phase/speed."""
    out = np.empty((persons, frames, NUM_JOINTS, 3), np.float32)
    t = np.arange(frames)[:, None]
    for p in range(persons):
        u = np.broadcast_to(REST, (frames, NUM_JOINTS, 3)).copy()
        u += 0.05 * rng.standard_normal(u.shape)
        omega, phase = rng.uniform(0.15, 0.3), rng.uniform(0, 2 * np.pi)
        u[:, CLASS_LIMBS[label], CLASS_AXES[label]] += amplitude * np.sin(omega * t + phase)
        u /= np.linalg.norm(u, axis=-1, keepdims=True)
        u[:, 0] = [p * 0.8, 1.0, 0.0]  # root: persons side by side
        u[:, 0] += 0.01 * rng.standard_normal((frames, 3))
        out[p] = u
    return out


def write_synth_dataset(path, persons=1, train_per_class=16, test_per_class=6, frames=(60, 80)):
    from actformer.data.dataset import Take, write_dataset
    rng = np.random.default_rng(7)
    takes, worlds = [], []
    for split, n in (("train", train_per_class), ("test", test_per_class)):
        for c in range(3):
            for i in range(n):
                m = synth_motion(c, int(rng.integers(*frames)), rng, persons)
                takes.append(Take(f"{split}_{c}_{i}", c, split, m))
                worlds.append(fk(m, LENGTHS))
    takes.append(Take("extra", -1, "extra", synth_motion(0, 70, rng, persons)))  # not a class
    meta = {"dataset": f"synth-{persons}p", "persons": persons, "fps": 30,
            "classes": [{"index": c, "name": n, "label": n} for c, n in enumerate(["left", "right", "legs"])]}
    write_dataset(path, takes, meta, worlds)
    from actformer.data.dataset import load_dataset
    return load_dataset(path)


TINY = {"width": 8, "stages": (1, 2, 2), "strides": (1, 2, 1), "temporal_kernel": 5, "dropout": 0.0}


class FakeSampler:
    """Draws the synthetic motion of the requested class; noise only seeds it."""
    frames, latent_size = 60, 8
    class_names = ["left", "right", "legs"]
    num_classes = 3

    def __init__(self, persons, lengths, broken=False):
        self.persons, self.lengths, self.broken = persons, lengths, broken
        self.meta = {"training": {"steps": 1234}}

    def __call__(self, class_id, noise):
        assert class_id.dtype == np.int64 and noise.shape == (len(class_id), 8, 60)
        seed = int(abs(noise[:, 0, 0].sum()) * 1e6)
        rng = np.random.default_rng(seed)
        labels = (class_id + 1) % 3 if self.broken else class_id  # broken: wrong class
        m = np.stack([synth_motion(int(c), 60, rng, self.persons) for c in labels])
        return fk(m, self.lengths).astype(np.float32)


@pytest.fixture(scope="module")
def data1(tmp_path_factory):
    return write_synth_dataset(tmp_path_factory.mktemp("d1") / "synth1.npz", persons=1)


@pytest.fixture(scope="module")
def data2(tmp_path_factory):
    return write_synth_dataset(tmp_path_factory.mktemp("d2") / "synth2.npz", persons=2,
                               train_per_class=10, test_per_class=4)


@pytest.fixture(scope="module")
def rec1(data1, tmp_path_factory):
    # lr 0.1 for most of the run: the default decay at 1/8 of the epochs is for NTU-sized epochs
    cfg = rz.RecognizerTrainConfig(epochs=6, batch_size=16, milestones=(0.6, 0.9), model=TINY, device="cpu")
    out = tmp_path_factory.mktemp("r1") / "rec.pt"
    return rz.train_recognizer(data1, cfg, out=out, progress=False), out


# --------------------------------------------------------------------------------------------
# recognizer


def test_real_windows_are_recentred_joint_positions(data1):
    feeder = rz.make_feeder(data1, "train", 60)
    assert all(t.label >= 0 and t.frames >= 60 for t in feeder.takes)  # no extra take
    x, y = rz.sample_windows(feeder, 5, np.random.default_rng(0), takes=np.flatnonzero(feeder.labels == 2))
    assert x.shape == (5, 1, 60, NUM_JOINTS, 3) and np.all(y == 2)
    np.testing.assert_allclose(x[:, :, :, 0, [0, 2]].mean(axis=(1, 2)), 0, atol=1e-5)
    np.testing.assert_allclose(limb_lengths(x)[..., 1:], 0.2, atol=1e-4)
    np.testing.assert_allclose(rz.recentre(x), x, atol=1e-6)  # the Feeder's centring, idempotent


def test_stgcn_shapes_both_variants():
    for mode in ("concat", "person"):
        cfg = rz.RecognizerConfig(num_classes=4, persons=2, mode=mode, **TINY)
        net = rz.STGCN(cfg).eval()
        logits, feats = net(torch.randn(3, 2, 60, NUM_JOINTS, 3))
        assert logits.shape == (3, 4) and feats.shape == (3, cfg.feature_dim) == (3, 16)
    # the paper's stack: 10 blocks, 256-d features, strides 2 at the first 128 and 256 blocks
    full = rz.RecognizerConfig()
    assert full.feature_dim == 256 and len(full.stages) == 10
    assert [full.width * m for m, s in zip(full.stages, full.strides) if s == 2] == [128, 256]


def test_tiny_recognizer_learns_separable_motion(rec1, data1):
    rec, out = rec1
    assert rec.meta["final_test_acc"]["concat"] >= 0.9
    x, y = rz.sample_windows(rz.make_feeder(data1, "test"), 60, np.random.default_rng(5))
    assert metrics.accuracy(rec.predict(x), y, 3) >= 0.9
    # logs written beside the weights
    stem = out.with_suffix("")
    for suffix in (".log.csv", ".log.json", ".curve.png"):
        assert (stem.parent / (stem.name + suffix)).stat().st_size > 0
    assert len(json.loads((stem.parent / (stem.name + ".log.json")).read_text())) == 6


def test_stale_recognizer_is_refused(rec1, data1):
    rec, out = rec1
    loaded = rz.load_recognizer(out, expected_sha256=data1.sha256)
    x, _ = rz.sample_windows(rz.make_feeder(data1, "test"), 4, np.random.default_rng(0))
    np.testing.assert_allclose(loaded.embed(x)["features"], rec.embed(x)["features"], atol=1e-5)
    with pytest.raises(rz.StaleRecognizerError, match="sha256.*[Rr]etrain"):
        rz.load_recognizer(out, expected_sha256="0" * 64)


# --------------------------------------------------------------------------------------------
# evaluate, end to end


def test_evaluate_separates_good_and_broken_generators(rec1, data1):
    rec, _ = rec1
    cfg = ev.EvalConfig(samples_per_class=12, repeats=3, batch_size=36)
    good = ev.evaluate(FakeSampler(1, data1.limb_lengths), data1, rec, cfg, progress=False)
    bad = ev.evaluate(FakeSampler(1, data1.limb_lengths, broken=True), data1, rec, cfg, progress=False)
    assert good["generated"]["accuracy"]["mean"] >= 0.9
    assert bad["generated"]["accuracy"]["mean"] <= 0.2  # motion of the wrong class
    assert good["real"]["accuracy"]["mean"] >= 0.9
    assert "fid_agg_train" not in good["generated"]  # single person: no aggregate variant
    # the same process as the real data: FID near the real reference, a wrong class still scores
    # a similar FID (it is class-blind) but no accuracy
    assert good["generated"]["fid_train"]["mean"] < 3 * good["real"]["fid_train"]["mean"] + 1.0
    assert good["generated"]["fid_heldout"]["mean"] < 3 * good["real"]["fid_heldout"]["mean"] + 1.0
    assert len(good["generated"]["fid_train"]["values"]) == 3
    # a generator of the same process as the data has clip ends like its middle, as real data
    assert good["generated"]["edge_step_ratio"]["mean"] < 1.3 and good["real"]["edge_step_ratio"]["mean"] < 1.3
    # the real column is the same whatever the generator (it is never scored on generated motion)
    assert good["real"] == bad["real"]


def test_evaluate_cli_two_persons(data2, tmp_path, monkeypatch, capsys):
    rec_path = tmp_path / "rec2.pt"
    monkeypatch.setattr(rz, "load_dataset", lambda p: data2)
    rz.main(["train", "--data", "x.npz", "--out", str(rec_path), "--epochs", "2", "--width", "8",
             "--batch-size", "16"])
    assert "test accuracy" in capsys.readouterr().out
    monkeypatch.setattr(ev, "_load_sampler", lambda p, use_ema=True: FakeSampler(2, data2.limb_lengths))
    out, plot = tmp_path / "res.json", tmp_path / "res.png"
    ev.main(["--model", "fake.onnx", "--data", str(data2.path), "--recognizer", str(rec_path),
             "--out", str(out), "--plot", str(plot), "--samples-per-class", "6", "--repeats", "2",
             "--batch-size", "18"])
    table = capsys.readouterr().out
    assert "FID agg. vs training" in table and "held-out floor" in table and "[" in table
    res = json.loads(out.read_text())
    assert set(res["generated"]) == set(ev.METRICS)  # aggregate FID present for two persons
    assert res["model_step"] == 1234                    # which step was scored
    assert all(np.isfinite(res["generated"][k]["mean"]) for k in ev.METRICS)
    assert res["recognizer"]["variants"] == ["concat", "person"]
    assert len(res["per_class_accuracy"]["generated"]) == 3
    assert plot.stat().st_size > 10_000
    # a recognizer of another dataset is refused before any sampling
    other = write_synth_dataset(tmp_path / "other.npz", persons=2, train_per_class=2, test_per_class=1,
                                frames=(61, 62))
    with pytest.raises(rz.StaleRecognizerError):
        ev.main(["--model", "fake.onnx", "--data", str(other.path), "--recognizer", str(rec_path)])


def test_single_class_dataset_skips_training(tmp_path):
    from actformer.data.dataset import Take, load_dataset, write_dataset
    rng = np.random.default_rng(3)
    takes = [Take(f"t{i}", 0, "train" if i < 4 else "test", synth_motion(0, 70, rng)) for i in range(6)]
    meta = {"dataset": "one", "persons": 1, "fps": 30, "classes": [{"index": 0, "name": "only", "label": "only"}]}
    write_dataset(tmp_path / "one.npz", takes, meta, [fk(t.motion, LENGTHS) for t in takes])
    data = load_dataset(tmp_path / "one.npz")
    with pytest.warns(UserWarning, match="cannot learn"):
        rec = rz.train_recognizer(data, rz.RecognizerTrainConfig(epochs=5, model=TINY), progress=False)
    assert [r["epoch"] for r in rec.meta["history"]] == [0]
    x, _ = rz.sample_windows(rz.make_feeder(data, "test"), 8, rng)
    assert np.isfinite(rec.embed(x)["features"]).all()


# --------------------------------------------------------------------------------------------
# transfer features: a one-class two-person dataset scored by a recognizer of another dataset


def write_one_class_2p(path):
    from actformer.data.dataset import Take, load_dataset, write_dataset
    rng = np.random.default_rng(11)
    takes = []
    for split, n in (("train", 10), ("test", 4)):
        for i in range(n):  # the partners swing different limbs, as a couple dance would
            m = np.concatenate([synth_motion(c, 70, rng, 1) for c in (0, 2)])
            m[1, :, 0, 0] += 0.8
            takes.append(Take(f"{split}_{i}", 0, split, m))
    meta = {"dataset": "synth-2p-1c", "persons": 2, "fps": 30,
            "classes": [{"index": 0, "name": "salsa", "label": "salsa"}]}
    write_dataset(path, takes, meta, [fk(t.motion, LENGTHS) for t in takes])
    return load_dataset(path)


class ReplaySampler:
    """'Generates' real training windows (the best a generator can do); frozen: the first frame of
    each held for all 60 frames (a generator that collapsed to a still pose)."""
    frames, latent_size, persons = 60, 8, 2
    class_names = ["salsa"]
    num_classes = 1
    meta = {}  # no training record, as metadata without one

    def __init__(self, dataset, frozen=False):
        self.feeder, self.frozen = rz.make_feeder(dataset, "train", 60), frozen

    def __call__(self, class_id, noise):
        rng = np.random.default_rng(int(abs(noise[:, 0, 0].sum()) * 1e6))
        x, _ = rz.sample_windows(self.feeder, len(class_id), rng)
        return np.repeat(x[:, :, :1], 60, axis=2) if self.frozen else x


@pytest.fixture(scope="module")
def data2p1c(tmp_path_factory):
    return write_one_class_2p(tmp_path_factory.mktemp("d2p1c") / "synth-2p-1c.npz")


def test_transfer_features_are_per_person_max(rec1):
    rec, _ = rec1
    tf = ev.TransferFeatures(rec, "synth-1p")
    assert tf.description == "transfer: per-person synth-1p ST-GCN, max over persons"
    rng = np.random.default_rng(4)
    a = fk(np.stack([synth_motion(0, 60, rng)[0] for _ in range(3)])[:, None], LENGTHS)
    b = fk(np.stack([synth_motion(2, 60, rng)[0] for _ in range(3)])[:, None], LENGTHS)
    b[..., 0] += 5.0  # far off: each person is re-centred on its own root
    pair = np.concatenate([a, b], axis=1)  # (3, 2, 60, 25, 3)
    fa, fb = rec.embed(a)["features"], rec.embed(b)["features"]
    np.testing.assert_allclose(tf.embed(pair)["features"], np.maximum(fa, fb), atol=1e-5)
    np.testing.assert_allclose(tf.embed(pair[:, ::-1])["features"], tf.embed(pair)["features"], atol=1e-6)
    assert "logits" not in tf.embed(pair)
    with pytest.raises(ValueError, match="single-person"):
        ev.TransferFeatures(rz.Recognizer({"concat": rz.STGCN(rz.RecognizerConfig(persons=2, **TINY))},
                                          "0" * 64, ["a"], 60))


def test_transfer_fid_separates_replay_from_frozen_pose(rec1, data2p1c):
    rec, _ = rec1
    cfg = ev.EvalConfig(samples_per_class=40, repeats=2, batch_size=40)
    kw = dict(progress=False, transfer=True, recognizer_dataset="synth-1p")
    good = ev.evaluate(ReplaySampler(data2p1c), data2p1c, rec, cfg, **kw)
    frozen = ev.evaluate(ReplaySampler(data2p1c, frozen=True), data2p1c, rec, cfg, **kw)
    g, f = good["generated"], frozen["generated"]
    assert g["fid_train"]["mean"] < 0.25 * f["fid_train"]["mean"]
    assert g["fid_heldout"]["mean"] < 0.5 * f["fid_heldout"]["mean"]
    assert g["fid_train"]["mean"] < 3 * good["real"]["fid_train"]["mean"] + 1.0  # near the real floor
    assert g["accuracy"] is None and good["real"]["accuracy"] is None  # n/a, not a fake 1
    assert good["per_class_accuracy"] is None and "transfer" in good["accuracy_note"]
    assert "fid_agg_train" not in g  # the transfer features are already per person
    assert all(np.isfinite(g[k]["mean"]) for k in ("diversity", "multimodality"))
    assert good["features"] == "transfer: per-person synth-1p ST-GCN, max over persons"
    assert good["recognizer"]["mode"] == "transfer"
    assert good["recognizer"]["class_names"] == ["left", "right", "legs"]
    assert good["dataset"]["sha256"] == data2p1c.sha256


def test_transfer_cli_checks_the_recognizers_own_dataset(rec1, data1, data2p1c, tmp_path, monkeypatch, capsys):
    _, rec_path = rec1
    monkeypatch.setattr(ev, "_load_sampler", lambda p, use_ema=True: ReplaySampler(data2p1c))
    args = ["--model", "fake.onnx", "--data", str(data2p1c.path), "--recognizer", str(rec_path),
            "--samples-per-class", "20", "--repeats", "2", "--batch-size", "20"]
    # without --transfer the recognizer is checked against the evaluated dataset: stale
    with pytest.raises(rz.StaleRecognizerError):
        ev.main(args)
    # --transfer with a file that is not the recognizer's training data: stale too
    with pytest.raises(rz.StaleRecognizerError):
        ev.main(args + ["--transfer", str(data2p1c.path)])
    out, plot = tmp_path / "res.json", tmp_path / "res.png"
    ev.main(args + ["--transfer", str(data1.path), "--out", str(out), "--plot", str(plot)])
    table = capsys.readouterr().out
    acc_line = next(line for line in table.splitlines() if line.startswith("accuracy "))
    assert acc_line.split()[1:3] == ["n/a", "n/a"]
    assert "features: transfer: per-person synth-1p ST-GCN, max over persons" in table
    res = json.loads(out.read_text())
    assert res["generated"]["accuracy"] is None and res["real"]["accuracy"] is None
    assert res["recognizer"]["dataset_sha256"] == data1.sha256 != res["dataset"]["sha256"]
    assert res["recognizer"]["dataset"] == "synth-1p" and res["recognizer"]["path"] == str(rec_path)
    assert res["features"].startswith("transfer: per-person synth-1p")
    assert np.isfinite(res["generated"]["fid_train"]["mean"])
    assert plot.stat().st_size > 10_000


# --------------------------------------------------------------------------------------------
# the protocol's references: each test fails for one way of building them wrong (issue 12)


def write_styled_dataset(path, heldout_classes=(0, 1, 2)):
    """3 classes; the held-out takes are another style (a smaller swing) than the training takes,
    as Bandai-Namco's held-out styles are; classes outside `heldout_classes` have no held-out takes."""
    from actformer.data.dataset import Take, load_dataset, write_dataset
    rng = np.random.default_rng(21)
    takes = []
    for c in range(3):
        for i in range(8):
            takes.append(Take(f"train_{c}_{i}", c, "train", synth_motion(c, 90, rng, amplitude=1.5)))
        for i in range(4 if c in heldout_classes else 0):
            takes.append(Take(f"test_{c}_{i}", c, "test", synth_motion(c, 90, rng, amplitude=0.5)))
    meta = {"dataset": "synth-styled", "persons": 1, "fps": 30,
            "classes": [{"index": c, "name": n, "label": n} for c, n in enumerate(["left", "right", "legs"])]}
    write_dataset(path, takes, meta, [fk(t.motion, LENGTHS) for t in takes])
    return load_dataset(path)


class SplitReplay:
    """'Generates' windows of one split's takes, per class (frozen classes hold their first frame)."""
    frames, latent_size, persons = 60, 8, 1
    class_names = ["left", "right", "legs"]

    def __init__(self, dataset, split, frozen_classes=()):
        self.feeder, self.frozen = rz.make_feeder(dataset, split, 60), set(frozen_classes)
        self.lengths = dataset.limb_lengths

    def __call__(self, class_id, noise):
        rng = np.random.default_rng(int(abs(noise[:, 0, 0].sum()) * 1e6))
        out = []
        for c in class_id:
            takes = np.flatnonzero(self.feeder.labels == c)
            x, _ = rz.sample_windows(self.feeder, 1, rng, takes=takes)
            out.append(np.repeat(x[:, :, :1], 60, axis=2) if int(c) in self.frozen else x)
        return np.concatenate(out)


@pytest.fixture(scope="module")
def styled(tmp_path_factory):
    data = write_styled_dataset(tmp_path_factory.mktemp("styled") / "styled.npz")
    cfg = rz.RecognizerTrainConfig(epochs=4, batch_size=16, milestones=(0.6, 0.9), model=TINY, device="cpu")
    return data, rz.train_recognizer(data, cfg, progress=False)


CFG = ev.EvalConfig(samples_per_class=16, repeats=3, batch_size=48)


def test_held_out_floor_comes_from_held_out_takes(styled):
    """A copy of the training takes is far from held-out takes of another style, and the floor
    (held-out vs disjoint held-out takes) must show it: built from training windows, the floor
    would be as large as the copy's FID and the ratio near 1."""
    data, rec = styled
    copy = ev.evaluate(SplitReplay(data, "train"), data, rec, CFG, progress=False)
    oracle = ev.evaluate(SplitReplay(data, "test"), data, rec, CFG, progress=False)
    assert copy["ratio"]["fid_heldout"]["mean"] > 3
    assert oracle["ratio"]["fid_heldout"]["mean"] < 2.5
    assert copy["copy_of_training"]["fid_heldout"]["mean"] > 3 * copy["real"]["fid_heldout"]["mean"]
    # and the training floor from training takes: the copy sits on it
    assert copy["ratio"]["fid_train"]["mean"] < 2.5
    # the real column of the other rows is held-out motion too (a smaller swing than training's)
    speed = {s: metrics.motion_statistics(rz.sample_windows(rz.make_feeder(data, s), 200, np.random.default_rng(1))[0], 30)
             ["joint_speed"] for s in ("train", "test")}
    assert speed["test"] < 0.92 * speed["train"]   # measured 1.05 against 1.22 m/s
    real = copy["real"]["joint_speed"]["mean"]
    assert abs(real - speed["test"]) < 0.3 * abs(real - speed["train"])


def test_scores_cover_only_classes_with_held_out_takes(tmp_path):
    """Class 2 has no held-out takes: a generator that fails only there scores like a good one on
    the protocol (both columns cover the same classes), and the all-class row shows the failure."""
    data = write_styled_dataset(tmp_path / "partial.npz", heldout_classes=(0, 1))
    rec = rz.train_recognizer(data, rz.RecognizerTrainConfig(epochs=4, batch_size=16, milestones=(0.6, 0.9), model=TINY,
                                                   device="cpu"), progress=False)
    good = ev.evaluate(SplitReplay(data, "train"), data, rec, CFG, progress=False)
    bad2 = ev.evaluate(SplitReplay(data, "train", frozen_classes=(2,)), data, rec, CFG, progress=False)
    bad0 = ev.evaluate(SplitReplay(data, "train", frozen_classes=(0,)), data, rec, CFG, progress=False)
    p = good["protocol"]
    assert p["class_names"] == ["left", "right"]
    assert p["windows"]["generated"] == p["windows"]["real_probe"] == p["windows"]["reference"] == 2 * 16
    assert good["per_class_accuracy"]["generated"][2] is None and good["per_class_accuracy"]["real"][2] is None
    assert bad2["generated"]["fid_train"]["mean"] == pytest.approx(good["generated"]["fid_train"]["mean"], rel=0.5)
    assert bad0["generated"]["fid_train"]["mean"] > 3 * good["generated"]["fid_train"]["mean"]
    assert bad2["all_classes"]["generated"]["fid_train"]["mean"] > 2 * good["all_classes"]["generated"]["fid_train"]["mean"]
    assert good["all_classes"]["class_names"] == ["left", "right", "legs"]


def test_a_recognizer_that_saw_held_out_takes_is_refused(styled):
    data, rec = styled
    sel = rec.meta["selected"]["concat"]
    assert not set(rec.meta["train_takes"]) & {t.name for t in data.takes if t.split == "test"}
    assert rec.meta["val_takes"] and not set(rec.meta["val_takes"]) & set(rec.meta["train_takes"])
    assert "validation" in sel["rule"] and 1 <= sel["epoch"] <= 4
    cheat = rz.Recognizer(rec.nets, rec.dataset_sha256, rec.class_names, rec.frames,
                          {**rec.meta, "train_takes": rec.meta["train_takes"] + ["test_1_2"]})
    with pytest.raises(ValueError, match="held-out take"):
        ev.evaluate(SplitReplay(data, "train"), data, cheat, CFG, progress=False)
    unknown = rz.Recognizer(rec.nets, rec.dataset_sha256, rec.class_names, rec.frames,
                            {k: v for k, v in rec.meta.items() if k != "train_takes"})
    with pytest.raises(ValueError, match="does not list the takes"):
        ev.evaluate(SplitReplay(data, "train"), data, unknown, CFG, progress=False)


def test_covariance_is_unbiased():
    mu, cov = metrics.gaussian_stats(np.array([[0.0, 1.0], [2.0, 1.0], [4.0, 4.0]]))
    np.testing.assert_allclose(mu, [2.0, 2.0])
    np.testing.assert_allclose(cov, [[4.0, 3.0], [3.0, 3.0]])  # sums of squares / (n - 1)


def test_intervals_cover_the_choice_of_takes(styled, tmp_path):
    """When held-out takes differ from each other, which of them are drawn moves FID: the
    per-round spread must show it (a noise-only interval would not)."""
    data, rec = styled
    from actformer.data.dataset import Take, load_dataset, write_dataset
    rng = np.random.default_rng(5)
    takes = [t for t in data.takes if t.split == "train"]
    for c in range(3):  # two held-out takes like the training style, two far from it
        for i, amp in enumerate((1.5, 1.5, 0.2, 0.2)):
            takes.append(Take(f"test_{c}_{i}", c, "test", synth_motion(c, 90, rng, amplitude=amp)))
    meta = {"dataset": "synth-mixed", "persons": 1, "fps": 30, "classes": [{"index": c, "name": n, "label": n}
                                                                           for c, n in enumerate(["left", "right", "legs"])]}
    write_dataset(tmp_path / "mixed.npz", takes, meta, [fk(t.motion, LENGTHS) for t in takes])
    mixed = load_dataset(tmp_path / "mixed.npz")
    cheat = rz.Recognizer(rec.nets, mixed.sha256, rec.class_names, rec.frames, rec.meta)
    res = ev.evaluate(SplitReplay(mixed, "train"), mixed, cheat, ev.EvalConfig(samples_per_class=16, repeats=8,
                                                                               batch_size=48), progress=False)
    v = np.array(res["generated"]["fid_heldout"]["values"])
    assert v.max() > 2 * v.min()
    assert res["generated"]["fid_heldout"]["hi"] - res["generated"]["fid_heldout"]["lo"] > 0.3 * v.mean()


def test_all_classes_rule_keeps_classes_that_have_two_halves():
    """--classes all scores every class whose training takes split into two halves (a class with
    one training take has no training floor; the all-class row still covers it)."""
    class F:
        def __init__(self, labels):
            self.labels = np.array(labels)
    feeders = {"train": F([0, 0, 1, 2, 2, 2]), "test": F([0, 0, 2])}
    assert ev.protocol_classes(feeders, 3, "all").tolist() == [0, 2]
    assert ev.protocol_classes(feeders, 3, "held-out").tolist() == [0]


def test_embedding_cache_gives_the_same_results_and_only_real_features(rec1, data1, tmp_path):
    """The cache must change nothing but the time: a second evaluation reads every real set from
    it, results equal to the uncached run; generated samples are never cached (they differ per
    model); an entry cut short is scored again; another recognizer's features are not reused."""
    rec, _ = rec1
    cfg = ev.EvalConfig(samples_per_class=8, repeats=2, batch_size=24)
    plain = ev.evaluate(FakeSampler(1, data1.limb_lengths), data1, rec, cfg, progress=False)
    first = ev.evaluate(FakeSampler(1, data1.limb_lengths), data1, rec, cfg, progress=False, cache_dir=tmp_path)
    entries = sorted(tmp_path.glob("*.npz"))
    assert len(entries) == 2 * 7  # per round: training X', Y', held-out X, Y, probe, training probe, all training takes
    second = ev.evaluate(FakeSampler(1, data1.limb_lengths, broken=True), data1, rec, cfg, progress=False,
                         cache_dir=tmp_path)
    assert sorted(tmp_path.glob("*.npz")) == entries  # nothing new: the generated motion is not kept
    assert first["generated"] == plain["generated"] and first["real"] == plain["real"]
    assert second["real"] == plain["real"]
    assert second["generated"]["accuracy"]["mean"] < 0.5  # its own samples were scored
    entries[0].write_bytes(entries[0].read_bytes()[:100])
    again = ev.evaluate(FakeSampler(1, data1.limb_lengths), data1, rec, cfg, progress=False, cache_dir=tmp_path)
    assert again["real"] == plain["real"]
    other = copy.deepcopy(rec)
    with torch.no_grad():
        next(other.nets["concat"].parameters()).add_(1.0)
    assert ev.EmbeddingCache(tmp_path, other).fingerprint != ev.EmbeddingCache(tmp_path, rec).fingerprint


def test_edge_jump_share_holds_each_clip_to_its_own_middle():
    """A clip that pops at its last frame counts; a fast clip that is equally fast throughout does
    not (the worst jump over all clips would flag it against the slow ones); nothing counts for
    smooth motion."""
    t = np.arange(60, dtype=np.float64)
    pose = np.repeat(np.linspace(0, 1, 25)[:, None], 3, axis=1)  # (25, 3)
    def clip(speed, pop=0.0):
        j = pose[None] + (speed * np.sin(t / 9.0))[:, None, None]  # (60, 25, 3)
        j[-1] += pop
        return j[None]  # (1 person, 60, 25, 3)
    slow, fast, popping = clip(0.1), clip(2.0), clip(0.1, pop=0.5)
    mostly_slow = np.stack([slow] * 30 + [fast])
    assert metrics.edge_jump_share(mostly_slow) == 0.0
    assert metrics.edge_worst_ratio(mostly_slow) > 1.5  # the pooled maximum flags the fast clip
    assert metrics.edge_jump_share(np.stack([slow, fast, popping, slow])) == 0.25
    with pytest.raises(ValueError, match="joints must be"):
        metrics.edge_jump_share(np.zeros((2, 1, 8, 25, 3)))


def test_training_takes_column_is_what_a_copy_of_them_scores(styled):
    """Beside the held-out reference, every non-FID row is also scored on the training takes: a
    replay of the training takes must land on that column, and the held-out takes (another style,
    a third of the swing) must stand apart from it, so a gap the split makes is told from the model's."""
    data, rec = styled
    copy = ev.evaluate(SplitReplay(data, "train"), data, rec, CFG, progress=False)
    g, train, held = copy["generated"], copy["copy_of_training"], copy["real"]
    for k in ("diversity", "multimodality", "joint_speed", "root_speed"):
        assert abs(g[k]["mean"] / train[k]["mean"] - 1) < 0.1, k
    assert train["diversity"]["mean"] > 2 * held["diversity"]["mean"]  # the wider swing
    assert len(train["joint_speed"]["values"]) == CFG.repeats
    assert "training takes" in ev.format_table(copy)


# --------------------------------------------------------------------------------------------
# choosing the step to ship (actformer.select_step)

class FrozenSampler(FakeSampler):
    """Every clip of a class the same, whatever the noise: a collapsed generator (no multimodality)."""

    def __call__(self, class_id, noise):
        fixed = np.full_like(noise[:1], 1e-3)
        return np.concatenate([super(FrozenSampler, self).__call__(class_id[i:i + 1], fixed)
                               for i in range(len(class_id))])


def test_select_step_rules_on_constructed_rows():
    from actformer import select_step as sel
    targets = dict(min_diversity=0.8, min_multimodality=0.8, speed_tolerance=0.25, max_partner_ratio=1.2)
    row = lambda step, fid, **kw: {"step": step, "fid_heldout": fid, "fid_ratio": fid / 20,  # noqa: E731
                                   **{"diversity": 0.9, "multimodality": 0.9, "joint_speed": 1.0,
                                      "root_speed": 1.0, "partner_distance": 1.1, **kw}}
    rows = [row(100, 20.0, partner_distance=1.3), row(200, 22.0, joint_speed=0.7), row(300, 25.0),
            row(400, 24.0, diversity=0.95)]
    assert sel.misses(rows[0], **targets) == ["partner_distance"]
    assert sel.misses(rows[1], **targets) == ["joint_speed"]
    assert sel.choose(rows, **targets)["step"] == 400     # the lowest FID that meets every target
    assert sel.misses(row(5, 1.0, partner_distance=float("nan")), **targets) == []  # one person: no target
    assert sel.choose(rows[:2], **targets) is None


def test_select_step_scores_every_kept_checkpoint_and_skips_a_collapsed_one(rec1, data1, tmp_path, monkeypatch,
                                                                             capsys):
    from actformer import select_step as sel
    _, rec_path = rec1
    run = tmp_path / "run"
    run.mkdir()
    for name in ("step-100.pt", "step-200.pt", "step-300.pt", "last.pt", "step-x.pt"):
        (run / name).write_bytes(b"")
    loaded = []

    def load(path, **_):
        loaded.append(Path(path).name)
        return FrozenSampler(1, data1.limb_lengths) if "200" in path else FakeSampler(1, data1.limb_lengths)

    monkeypatch.setattr(ev, "_load_sampler", load)
    args = [str(run), "--data", str(data1.path), "--recognizer", str(rec_path), "--samples-per-class", "8",
            "--repeats", "2", "--cache-dir", str(tmp_path / "cache")]
    chosen, rows = sel.main(args)
    assert [r["step"] for r in rows] == [100, 200, 300] and sorted(loaded) == ["step-100.pt", "step-200.pt",
                                                                               "step-300.pt"]
    frozen = rows[1]
    assert frozen["multimodality"] < 0.1 and "multimodality" in sel.misses(frozen, 0.8, 0.8, 0.25, 1.2)
    assert chosen["step"] in (100, 300)
    assert chosen["fid_heldout"] == min(rows[0]["fid_heldout"], rows[2]["fid_heldout"])
    out = capsys.readouterr().out
    assert f"chosen: step {chosen['step']}" in out and "held-out floor" in out
    sel_dir = run / "select"
    assert (sel_dir / "steps.png").stat().st_size > 10_000
    assert len((sel_dir / "summary.csv").read_text().splitlines()) == 4
    saved = json.loads((sel_dir / "step-300.json").read_text())
    assert saved["model_step"] == 300 and saved["select_protocol"]["repeats"] == 2
    # a second call reuses the saved scores: nothing is loaded again, the same step is chosen
    loaded.clear()
    again, _ = sel.main(args)
    assert loaded == [] and again == chosen
    # another protocol scores again; --first skips the earlier steps
    _, rows = sel.main(args[:-4] + ["--repeats", "3", "--first", "250", "--cache-dir", str(tmp_path / "cache")])
    assert [r["step"] for r in rows] == [300] and loaded == ["step-300.pt"]


def test_select_step_names_what_is_missing(tmp_path):
    from actformer import select_step as sel
    with pytest.raises(FileNotFoundError, match="no such run folder"):
        sel.kept_checkpoints(tmp_path / "nope")
    with pytest.raises(FileNotFoundError, match="--keep-every"):
        sel.kept_checkpoints(tmp_path)
