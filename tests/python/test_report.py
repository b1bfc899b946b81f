"""The README picture: python -m actformer.report on an exported ONNX model, and its layout."""
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from PIL import Image

from actformer import export as E
from actformer import report as R
from actformer import train as T
from actformer.data.render import COLOURS

torch.set_num_threads(1)


def _rgb(path):
    return np.asarray(Image.open(path).convert("RGB"), np.int16)


def _has_colour(img, hex_colour, tol=40, min_pixels=20):
    rgb = np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])
    return int((np.abs(img - rgb).max(axis=-1) < tol).sum()) >= min_pixels


@pytest.fixture(scope="module")
def exported_onnx(tmp_path_factory):
    from conftest import make_dataset
    tmp = tmp_path_factory.mktemp("report")
    data = make_dataset(tmp / "d.npz", persons=2, num_classes=3)
    cfg = {"name": "tiny", "data": str(data),
           "model": {"persons": 2, "num_classes": 3, "embed_dim": 32, "num_heads": 4, "depth": 1},
           "train": {"batch_size": 4, "ema": 0.9}}
    (tmp / "c.yaml").write_text(yaml.safe_dump(cfg))
    assert T.main(["--config", str(tmp / "c.yaml"), "--steps", "2", "--out", str(tmp / "run"), "--no-progress"]) == 0
    E.export(tmp / "run" / "last.pt", tmp / "models" / "tiny", title="Tiny", fixtures_dir=tmp / "fixtures",
             fp16=False, quiet=True)
    return tmp / "models" / "tiny.onnx"


def test_report_cli_renders_the_onnx_model(exported_onnx, tmp_path, capsys):
    out = tmp_path / "images" / "tiny.png"
    info = R.main(["--model", str(exported_onnx), "--out", str(out), "--frames", "4", "--seed", "3", "--gif"])
    assert "wrote" in capsys.readouterr().out
    assert info["columns"] == 1 and info["rows"] == 3 and info["frames"] == [0, 20, 39, 59]
    img = _rgb(out)
    assert img.shape[:2] == tuple(info["size_px"][::-1])
    ink = (img < 200).any(axis=-1).mean()
    assert 0.005 < ink < 0.5  # drawn, and not a solid block
    assert _has_colour(img, COLOURS[1])  # person 2 (drawn over person 1 where they overlap)
    gif = Image.open(out.with_suffix(".gif"))
    assert gif.n_frames == 30  # 60 frames at 30 fps shown at 15 fps
    # the picture is the ONNX model's output for the app's seeded noise
    from actformer.sampling import load_sampler
    s = load_sampler(exported_onnx)
    j = R.sample_classes(s, seed=3)
    assert j.shape == (3, 2, 60, 25, 3)
    from actformer.noise import seeded_noise
    # batch 3 vs batch 1: onnxruntime may pick other GEMM paths (measured up to 1.4e-6 m)
    np.testing.assert_allclose(j[1], s(np.array([1]), seeded_noise(3, 1, 120, 60))[0], atol=1e-5)


class WalkingCouples:
    """16 classes of two persons 1 m apart; class c walks along z at c * 0.1 m/s... up to 1.5 m/s."""
    frames, latent_size, persons = 60, 4, 2
    num_classes = 16
    class_names = [f"class{c}" for c in range(16)]
    meta = {"title": "sixteen", "fps": 30,
            "classes": [{"index": c, "name": f"class{c}", "label": f"Class {c} label"} for c in range(16)]}

    def __call__(self, class_id, noise):
        from conftest import REST_POSE
        t = np.arange(60) / 30.0
        out = np.repeat(REST_POSE[None, None, None], len(class_id), 0).repeat(2, 1).repeat(60, 2).copy()
        out[:, 1, ..., 0] += 1.0
        for b, c in enumerate(class_id):
            out[b, :, :, :, 2] += (0.1 * c * t)[None, :, None]
            out[b, :, :, 9:12, 1] += 0.2 * np.sin(2 * np.pi * t)[None, :, None]  # wave an arm
        return out.astype(np.float32)


def test_sixteen_classes_fit_two_columns(tmp_path):
    out = tmp_path / "sixteen.png"
    info = R.render_report(WalkingCouples(), out, n_frames=6)
    assert (info["columns"], info["rows"]) == (2, 8)
    w, h = info["size_px"]
    assert w < 1800 and h < 1800  # one readable README image
    img = _rgb(out)
    assert _has_colour(img, COLOURS[0]) and _has_colour(img, COLOURS[1])  # both persons, own colours
    assert R.layout(8) == (1, 8) and R.layout(9) == (2, 5) and R.layout(1) == (1, 1)


def test_camera_looks_across_the_motion_and_follows_long_walks():
    # a couple side by side along x: the screen axis is x (turned by the azimuth)
    rng = np.random.default_rng(0)
    pts = np.zeros((2, 10, 25, 3))
    pts[1, ..., 0] = 1.0
    pts[..., 1] = rng.uniform(0, 1.7, pts.shape[:-1])
    h = R.camera(pts, azimuth_deg=0.0)
    np.testing.assert_allclose(np.abs(h), [1, 0], atol=1e-9)
    h20 = R.camera(pts, azimuth_deg=20.0)
    assert np.degrees(np.arccos(abs(h20 @ h))) == pytest.approx(20.0)
    # a walk along z: seen from the side (screen axis along z)
    walk = np.zeros((1, 60, 25, 3))
    walk[..., 2] = np.linspace(0, 3, 60)[:, None]
    walk[..., 0] = rng.uniform(-0.2, 0.2, walk.shape[:-1])
    assert abs(R.camera(walk, 0.0)[1]) > 0.99
    # a 3 m walk is followed, shifting the same-size window; standing in place is not
    screen = R.project(walk + rng.uniform(0, 0.3, walk.shape), R.camera(walk, 0.0))
    xlims, ylim, tracked = R.view(screen)
    widths = {round(b - a, 9) for a, b in xlims}
    assert tracked and len(widths) == 1 and abs(xlims[-1][0] - xlims[0][0]) > 2.5
    assert ylim[0] < 0 and (xlims[0][1] - xlims[0][0]) / (ylim[1] - ylim[0]) == pytest.approx(R.PANEL_W / R.PANEL_H)
    xlims, _, tracked = R.view(screen[:, :1].repeat(60, axis=1))
    assert not tracked and len(set(xlims)) == 1


def _script(name):
    import importlib.util
    path = Path(__file__).resolve().parents[2] / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_results_table_names_the_networks_from_their_fields():
    """The README's sentence on the networks follows the metadata's five fields: a fine-tune that
    mixes the two forms must not be called legacy (or official), and says what it came from."""
    rt = _script("results_table")
    official = {"d_spectral_norm": "layer", "d_flow": "backward", "d_final_pad": 1, "g_final_norm_sn": True,
                "init": "paper"}
    legacy = {"d_spectral_norm": "joint", "d_flow": "forward", "d_final_pad": 0, "g_final_norm_sn": False,
              "init": "torch"}
    mixed = dict(legacy, d_flow="backward", d_final_pad=1)
    assert rt.networks_text(official, []) == "the official code's networks"
    assert "legacy" in rt.networks_text(legacy, []) and "legacy" in rt.networks_text({}, [])
    text = rt.networks_text(mixed, [{"step": 6875, "networks": legacy}])
    assert "per-joint spectral norm" in text and "the official motion flow" in text and "padded final conv" in text
    assert text.endswith("fine-tuned from the 6,875-step model with the legacy networks")
    text = rt.networks_text(mixed, [{"step": 8000, "networks": mixed, "transfer": "single-person generator",
                                     "dataset": "bandai-1p"}])
    assert text.endswith("its generator started from the 8,000-step bandai-1p model") and "fine-tuned" not in text
    # the partner offsets (issue 13) are named, and where a fine-tune added them
    pair = dict(mixed, d_pair_features=True)
    text = rt.networks_text(pair, [{"step": 4529, "networks": mixed}])
    assert "reads each person's offset to the partner" in text
    assert text.endswith("fine-tuned from the 4,529-step model (the partner offsets joined its discriminator there)")
    assert "partner" not in rt.networks_text(dict(mixed, d_pair_features=False), [{"step": 1, "networks": mixed}])
    assert not rt.networks_text(pair, [{"step": 1, "networks": pair}]).endswith("there)")
    text = rt.networks_text(pair, [{"step": 3801, "networks": mixed}, {"step": 4529, "networks": mixed},
                                   {"step": 4600, "networks": pair, "repair": "fit"}])
    assert text.count("joined") == 1 and "4,529-step model (the partner offsets joined" in text
    assert text.endswith("its clip ends repaired at step 4,600 (fit)")


def test_results_table_shows_the_training_takes_beside_the_held_out_reference(tmp_path, monkeypatch):
    """An evaluation that scored the rows on the training takes too gets their column (the copy's
    FID moves into it); one without them keeps the separate copy row."""
    import json
    import shutil
    rt = _script("results_table")
    root = Path(__file__).resolve().parents[2]
    res = json.loads((root / "docs" / "results" / "cmu-2p.json").read_text())
    (tmp_path / "docs" / "results").mkdir(parents=True)
    (tmp_path / "public" / "models").mkdir(parents=True)
    shutil.copy(root / "public" / "models" / "cmu-2p.json", tmp_path / "public" / "models")
    monkeypatch.setattr(rt, "ROOT", tmp_path)
    entry = lambda m: {"mean": m, "lo": m - 0.01, "hi": m + 0.01, "values": [m]}
    res["copy_of_training"] = {"fid_heldout": entry(13.9), "partner_distance": entry(0.8)}
    (tmp_path / "docs" / "results" / "cmu-2p.json").write_text(json.dumps(res))
    text = rt.section("cmu-2p")
    assert "| a copy of the training takes |" in text
    partner = next(line for line in text.splitlines() if line.startswith("| partner distance"))
    assert partner.endswith("| 0.800 [0.790, 0.810] |") and "real held-out takes" in partner
    fid = next(line for line in text.splitlines() if line.startswith("| FID vs held-out takes ↓"))
    assert fid.endswith("| 13.900 [13.890, 13.910] |")
    assert "| FID vs held-out takes of a copy" not in text
    res["copy_of_training"] = {"fid_heldout": entry(13.9)}  # an older evaluation: the row, no column
    (tmp_path / "docs" / "results" / "cmu-2p.json").write_text(json.dumps(res))
    text = rt.section("cmu-2p")
    assert "| a copy of the training takes |" not in text and "| FID vs held-out takes of a copy" in text


def test_partner_distance_diagnostic_measures_each_clip_root_to_root_on_the_ground():
    pd = _script("diagnostics/partner_distance")
    j = np.zeros((2, 2, 5, 25, 3))
    j[0, 1, :, :, 0] = 1.0                                   # 1 m apart along x, the whole clip
    j[1, 1, :, :, 2] = np.linspace(0, 4, 5)[:, None]          # walking away along z: 0..4 m, mean 2
    j[:, 1, :, :, 1] = 5.0                                    # height does not count
    assert np.allclose(pd.partner_distances(j), [1.0, 2.0])    # metrics.partner_distances, per clip
    text = pd.line("x", np.array([0.3, 0.6, 1.0, 1.3, 2.0]))
    assert "mean 1.04 m" in text and text.count(" 20 %") == 5


class OneClassCouple(WalkingCouples):
    """One class; each seed's noise moves the couple to its own place (so rows differ by seed)."""
    num_classes = 1
    class_names = ["salsa"]
    meta = {"title": "couple", "fps": 30, "classes": [{"index": 0, "name": "salsa", "label": "Salsa"}]}

    def __call__(self, class_id, noise):
        out = super().__call__(class_id, noise)
        return out + np.asarray(noise, np.float32)[:, 0, 0][:, None, None, None, None]


def test_one_class_model_shows_a_row_per_seed(tmp_path, monkeypatch, capsys):
    """One seed of a one-class model is one sample: the CLI's default shows four seeds, each row
    that seed's sample (the app's noise), labelled with it."""
    s = OneClassCouple()
    monkeypatch.setattr(R, "_load_sampler", lambda path: s)
    info = R.main(["--model", "x.onnx", "--out", str(tmp_path / "c.png"), "--seed", "5"])
    assert (info["columns"], info["rows"]) == (1, 4)
    assert "1 classes x 4 seed(s)" in capsys.readouterr().out
    rows = [R.sample_classes(s, seed)[0] for seed in (5, 6, 7, 8)]
    assert all(not np.allclose(rows[0], r) for r in rows[1:])
    assert R.main(["--model", "x.onnx", "--out", str(tmp_path / "d.png"), "--seeds", "2"])["rows"] == 2
    with pytest.raises(SystemExit):
        R.main(["--model", "x.onnx", "--out", str(tmp_path / "e.png"), "--seeds", "0"])


def test_ab_curves_orders_each_run_by_step_and_names_a_file_without_one(tmp_path):
    import json
    curves = _script("ab_curves")
    metric = lambda m: {"mean": m, "lo": m - 1, "hi": m + 1, "values": [m]}  # noqa: E731
    keys = ["fid_heldout", "diversity", "joint_speed", "partner_distance", "edge_worst_ratio", "multimodality"]

    def result(path, step, fid, model="run/last.pt"):
        res = {"generated": {k: metric(fid) for k in keys}, "real": {k: metric(1.0) for k in keys},
               "protocol": {"samples_per_class": 50, "repeats": 5}, "model": model}
        if step is not None:
            res["model_step"] = step
        path.write_text(json.dumps(res))
        return str(path)

    late = result(tmp_path / "a2.json", 1500, 90.0)
    early = result(tmp_path / "a1.json", None, 100.0, model="run/step-800.pt")   # step from the name
    runs = curves.load_runs([f"a={late},{early}"])
    assert [s for s, _ in runs[0][1]] == [800, 1500]
    out = tmp_path / "c.png"
    curves.main(["--out", str(out), f"a={late},{early}", f"b={late}"])
    assert Image.open(out).size[0] > 800
    nameless = result(tmp_path / "x.json", None, 1.0)
    with pytest.raises(SystemExit, match="x.json"):
        curves.load_runs([f"a={nameless}"])
    # a fixed model as a dotted line: the mark needs no step, and its value is drawn on each panel
    marked = tmp_path / "m.png"
    curves.main(["--out", str(marked), "--mark", f"shipped={nameless}", f"a={late},{early}"])
    assert Image.open(marked).size == Image.open(out).size
    assert curves.load_marks([f"shipped={nameless}"])[0][1]["generated"]["fid_heldout"]["mean"] == 1.0
    with pytest.raises(SystemExit, match="--mark 'shipped'"):
        curves.load_marks(["shipped"])
