"""The Python side of the Python <-> browser contract (docs/contract.md): noise, ONNX, metadata,
golden fixtures, and the generate command's files."""
import hashlib
import json
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
import yaml

from actformer import export as E
from actformer import train as T
from actformer.noise import mulberry32, normals, seeded_noise
from actformer.skeleton import JOINT_NAMES, PARENTS

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "public" / "models"
FIXTURES = ROOT / "tests" / "fixtures"


def test_noise_golden_fixture_matches_python():
    golden = json.loads((FIXTURES / "noise-golden.json").read_text())
    assert golden == json.loads(json.dumps(E.noise_golden()))  # regenerating gives the same file
    for case in golden["cases"]:
        stream = mulberry32(case["seed"])
        assert [next(stream) for _ in case["uint32"]] == case["uint32"]
        assert np.abs(normals(case["seed"], len(case["normals"])) - np.array(case["normals"])).max() <= 1e-7
    b = golden["batch_case"]
    assert np.abs(seeded_noise(b["seed"], b["batch"], b["latent_size"], b["frames"]) - np.array(b["noise"])).max() <= 1e-7


def test_noise_is_standard_normal_and_seed_checked():
    x = normals(7, 200_000)
    assert abs(x.mean()) < 0.01 and abs(x.std() - 1) < 0.01
    with pytest.raises(ValueError, match="seed"):
        normals(-1, 4)
    with pytest.raises(ValueError, match="seed"):
        normals(2**32, 4)
    # batch seeds wrap around mod 2^32
    assert np.array_equal(seeded_noise(2**32 - 1, 2, 3, 4)[1], seeded_noise(0, 1, 3, 4)[0])


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    from conftest import make_dataset
    tmp = tmp_path_factory.mktemp("export")
    data = make_dataset(tmp / "d.npz", persons=2, num_classes=3)
    cfg = {"name": "tiny", "data": str(data), "model": {"persons": 2, "num_classes": 3, "embed_dim": 32, "num_heads": 4, "depth": 1},
           "train": {"batch_size": 4, "ema": 0.9}}
    (tmp / "c.yaml").write_text(yaml.safe_dump(cfg))
    assert T.main(["--config", str(tmp / "c.yaml"), "--steps", "2", "--out", str(tmp / "run"), "--no-progress"]) == 0
    meta = E.export(tmp / "run" / "last.pt", tmp / "models" / "tiny", title="Tiny", fixtures_dir=tmp / "fixtures",
                    evaluation={"generated": {"fid_train": {"mean": 1.0}}}, quiet=True)
    return tmp, meta


def test_onnx_file_follows_the_contract(exported):
    tmp, meta = exported
    path = tmp / "models" / "tiny.onnx"
    model = onnx.load(str(path))
    assert not any(init.data_location == onnx.TensorProto.EXTERNAL for init in model.graph.initializer)
    assert max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx")) >= 17
    ins = {i.name: i for i in model.graph.input}
    assert list(ins) == ["class_id", "noise"]
    assert ins["class_id"].type.tensor_type.elem_type == onnx.TensorProto.INT64
    assert ins["noise"].type.tensor_type.elem_type == onnx.TensorProto.FLOAT
    dims = [d.dim_value or d.dim_param for d in ins["noise"].type.tensor_type.shape.dim]
    assert dims[1:] == [120, 60] and isinstance(dims[0], str)   # dynamic batch
    assert [o.name for o in model.graph.output] == ["joints"]
    assert not any("parametrizations" in i.name for i in model.graph.initializer)  # spectral norm folded
    # the GP as a MatMul and FK as one MatMul: onnxruntime-web's Einsum and long op chains are slow
    assert not any(n.op_type == "Einsum" for n in model.graph.node)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    for b in (1, 3):
        out = sess.run(None, {"class_id": np.arange(b) % 3, "noise": seeded_noise(5, b, 120, 60)})[0]
        assert out.shape == (b, 2, 60, 25, 3) and out.dtype == np.float32 and np.isfinite(out).all()
        lengths = np.linalg.norm(out[..., 1:, :] - out[..., PARENTS[1:], :], axis=-1)
        assert np.allclose(lengths, np.array(meta["limb_lengths"][1:]), atol=1e-4)
        feet = out[..., [14, 15, 18, 19], 1]
        assert np.allclose(feet.min(axis=(1, 2, 3)), 0, atol=1e-5)   # ground at y = 0


def test_metadata_and_golden(exported):
    tmp, meta = exported
    on_disk = json.loads((tmp / "models" / "tiny.json").read_text())
    assert on_disk == meta
    for key in ("id", "title", "persons", "frames", "fps", "latent_size", "noise", "classes", "joints", "limb_lengths",
                "dataset", "training", "evaluation", "onnx"):
        assert key in meta, key
    data = (tmp / "models" / "tiny.onnx").read_bytes()
    assert meta["onnx"] == {"file": "tiny.onnx", "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest(), "opset": 18}
    assert [j["name"] for j in meta["joints"]] == JOINT_NAMES and [j["parent"] for j in meta["joints"]] == PARENTS
    assert [c["index"] for c in meta["classes"]] == [0, 1, 2]
    assert meta["training"]["steps"] == 2 and meta["evaluation"]["generated"]["fid_train"]["mean"] == 1.0
    golden = json.loads((tmp / "fixtures" / "tiny-golden.json").read_text())
    sess = ort.InferenceSession(data, providers=["CPUExecutionProvider"])
    for case in golden["cases"]:
        out = sess.run(None, {"class_id": np.array([case["class_id"]]), "noise": seeded_noise(case["seed"], 1, 120, 60)})[0][0]
        assert np.abs(out - np.array(case["joints"])).max() <= 1e-4
    assert json.loads((tmp / "models" / "manifest.json").read_text())["models"] == ["tiny"]


def test_metadata_update_rewrites_only_the_evaluation(exported, tmp_path):
    tmp, meta = exported
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(meta))
    new_eval = {"protocol": {"version": 2}, "generated": {"fid_heldout": {"mean": 3.0, "lo": 2.0, "hi": 4.0}}}
    assert E.main(["--update-metadata", str(path), "--evaluation", str(_write(tmp_path / "e.json", new_eval)),
                   "--selection", "the last step"]) == 0
    after = json.loads(path.read_text())
    assert after["evaluation"] == new_eval and after["training"]["selected_by"] == "the last step"
    assert {k: v for k, v in after.items() if k not in ("evaluation", "training")} == \
        {k: v for k, v in meta.items() if k not in ("evaluation", "training")}
    assert after["training"]["networks"] == {"d_spectral_norm": "layer", "d_flow": "backward", "d_final_pad": 1,
                                             "g_final_norm_sn": True, "init": "paper", "d_pair_features": False}
    assert E.main(["--update-metadata", str(tmp_path / "missing.json")]) == 2
    assert E.main(["--update-metadata", str(_write(tmp_path / "other.json", {"a": 1}))]) == 2


def _write(path, obj):
    path.write_text(json.dumps(obj))
    return path


def test_shipped_snapshots_are_the_shipped_steps():
    """Every shipped number can be recomputed from a clone: checkpoints/<id>.pt is the exact state
    each shipped model was exported from."""
    for meta_path in sorted(MODELS.glob("*.json")):
        if meta_path.name == "manifest.json":
            continue
        meta = json.loads(meta_path.read_text())
        snap = T.load_checkpoint(ROOT / "checkpoints" / f"{meta['id']}.pt")
        assert snap["step"] == meta["training"]["steps"], meta["id"]


def test_export_refuses_a_broken_checkpoint(tmp_path):
    (tmp_path / "bad.pt").write_bytes(b"\x80\x02garbage")
    assert E.main(["--checkpoint", str(tmp_path / "bad.pt"), "--out", str(tmp_path / "m" / "x")]) == 2
    assert not (tmp_path / "m").exists()


def test_generate_writes_files_that_read_back(exported, tmp_path):
    from actformer.data.bvh import forward_kinematics, read_bvh
    from actformer.generate import generate, main
    tmp, meta = exported
    model = str(tmp / "models" / "tiny.onnx")
    _, cls, joints = generate(model, "class1", 9)
    assert cls == 1 and joints.shape == (2, 60, 25, 3)
    assert main(["--model", model, "--action", "Class 1", "--seed", "9", "--out", str(tmp_path / "m.json")]) == 0
    doc = json.loads((tmp_path / "m.json").read_text())
    assert np.abs(np.array(doc["joints"]) - joints).max() < 1e-4 and doc["seed"] == 9
    assert main(["--model", model, "--action", "1", "--seed", "9", "--out", str(tmp_path / "m.npy")]) == 0
    assert np.array_equal(np.load(tmp_path / "m.npy"), joints)
    assert main(["--model", model, "--action", "class1", "--seed", "9", "--out", str(tmp_path / "m.bvh")]) == 0
    for p in range(2):
        bvh = read_bvh(tmp_path / f"m_person{p + 1}.bvh")
        pos = forward_kinematics(bvh) / 100.0
        idx = [bvh.names.index(n) for n in JOINT_NAMES]
        assert np.abs(pos[:, idx] - joints[p]).max() < 0.01   # <= 1 cm
    assert main(["--model", model, "--action", "dance", "--seed", "1", "--out", str(tmp_path / "x.json")]) == 2
    assert main(["--model", model, "--action", "class1", "--seed", "1", "--out", str(tmp_path / "x.txt")]) == 2


def test_smoothing_filter_rows_and_effect():
    from actformer.sampling import smoothing_matrix
    S = smoothing_matrix(60, 2.0).numpy()
    assert np.allclose(S.sum(1), 1, atol=1e-6) and (S >= 0).all()
    assert np.allclose(S @ np.full(60, 0.7), 0.7, atol=1e-6)            # a standing figure stays put
    ramp = np.arange(60) * 0.03                                          # steady walk: kept away from the ends
    assert np.abs(S @ ramp - ramp)[6:-6].max() < 1e-6
    shake = 0.01 * (-1.0) ** np.arange(60)
    assert np.abs(S @ shake)[6:-6].max() < 1e-4                          # frame-to-frame shaking removed


def test_export_with_smoothing_keeps_the_contract(exported, tmp_path):
    from actformer.metrics import motion_statistics
    from actformer.sampling import load_sampler
    tmp, _ = exported
    meta = E.export(tmp / "run" / "last.pt", tmp_path / "models" / "tiny", fixtures_dir=tmp_path / "fixtures",
                    quiet=True, smooth_root=2.0, fp16=False)
    assert meta["postprocess"]["smooth_root_sigma_frames"] == 2.0 and meta["postprocess"]["smooth_limbs_sigma_frames"] == 0.0
    onnx_sampler = load_sampler(tmp_path / "models" / "tiny.onnx")
    torch_sampler = load_sampler(tmp / "run" / "last.pt", smooth_root=2.0)
    plain = load_sampler(tmp / "run" / "last.pt")
    # both kinds say which training step they hold (the evaluation records it)
    assert onnx_sampler.meta["training"]["steps"] == plain.meta["training"]["steps"] == meta["training"]["steps"] > 0
    noise = seeded_noise(4, 3, 120, 60)
    out = onnx_sampler([0, 1, 2], noise)
    assert np.abs(out - torch_sampler([0, 1, 2], noise)).max() <= 1e-4  # the filter is in the graph
    lengths = np.linalg.norm(out[..., 1:, :] - out[..., PARENTS[1:], :], axis=-1)
    assert np.allclose(lengths, np.array(meta["limb_lengths"][1:]), atol=1e-4)
    raw = plain([0, 1, 2], noise)
    assert motion_statistics(out, 30)["root_jitter"] < motion_statistics(raw, 30)["root_jitter"]
    with pytest.raises(ValueError, match="sigma"):
        load_sampler(tmp / "run" / "last.pt", smooth_root=-1)


def test_export_fits_the_root_filter_to_the_training_data(exported, tmp_path):
    from conftest import make_dataset

    from actformer.checkpoint import load_checkpoint
    from actformer.data.dataset import load_dataset
    tmp, _ = exported
    ckpt = load_checkpoint(tmp / "run" / "last.pt")
    gen = E.inference_generator(ckpt)
    limbs = ckpt["dataset"]["limb_lengths"]
    swaying = load_dataset(make_dataset(tmp_path / "sway.npz", persons=2, num_classes=3, frames=120, root_sway=0.3))
    sigma, jit = E.fit_root_smoothing(gen, limbs, swaying, samples=64)
    assert jit["data"] > 0.5 and jit["unfiltered"] > jit["data"]          # an untrained G shakes more
    assert 0 < sigma < 8 and jit["filtered"] == pytest.approx(jit["data"], rel=0.1)
    still = load_dataset(tmp / "d.npz")                                     # roots that never move
    assert E.fit_root_smoothing(gen, limbs, still, samples=64)[0] == 8.0     # as smooth as the cap allows
    # through the exporter: the fitted sigma and the jitters land in the metadata
    meta = E.export(tmp / "run" / "last.pt", tmp_path / "models" / "tiny", fixtures_dir=tmp_path / "fixtures",
                    quiet=True, smooth_root="auto", fp16=False)
    assert meta["postprocess"]["smooth_root_sigma_frames"] > 0 and "fitted" in meta["postprocess"]
    with pytest.raises(SystemExit):  # argparse names the option
        E.main(["--checkpoint", str(tmp / "run" / "last.pt"), "--out", str(tmp_path / "m" / "x"), "--smooth-root", "lots"])


def test_checkpoint_and_onnx_samplers_agree(exported):
    from actformer.sampling import load_sampler
    tmp, _ = exported
    a = load_sampler(tmp / "run" / "last.pt")
    b = load_sampler(tmp / "models" / "tiny.onnx")
    noise = seeded_noise(3, 2, 120, 60)
    assert np.abs(a([0, 2], noise) - b([0, 2], noise)).max() <= 1e-4
    with pytest.raises(ValueError, match="class_id"):
        b([7], noise[:1])


@pytest.mark.parametrize("meta_path", sorted(MODELS.glob("*.json")) and [p for p in sorted(MODELS.glob("*.json")) if p.name != "manifest.json"])
def test_shipped_models_match_their_metadata(meta_path):
    meta = json.loads(meta_path.read_text())
    data = (MODELS / meta["onnx"]["file"]).read_bytes()
    assert hashlib.sha256(data).hexdigest() == meta["onnx"]["sha256"] and len(data) == meta["onnx"]["bytes"]
    assert meta["id"] in json.loads((MODELS / "manifest.json").read_text())["models"]
    golden = json.loads((FIXTURES / f"{meta['id']}-golden.json").read_text())
    sess = ort.InferenceSession(data, providers=["CPUExecutionProvider"])
    case = golden["cases"][0]
    out = sess.run(None, {"class_id": np.array([case["class_id"]]), "noise": seeded_noise(case["seed"], 1, meta["latent_size"], meta["frames"])})[0][0]
    assert np.abs(out - np.array(case["joints"])).max() <= 1e-4


def test_export_falls_back_to_the_torchscript_exporter(monkeypatch, capsys):
    from actformer.config import ModelConfig
    from actformer.generator import Generator
    from actformer.layers import fold_spectral_norm
    from actformer.sampling import JointsModel
    cfg = ModelConfig(persons=1, num_classes=2, embed_dim=32, num_heads=4, depth=1)
    model = JointsModel(fold_spectral_norm(Generator(cfg)), np.full(25, 0.2)).eval()
    real_export = torch.onnx.export

    def no_dynamo(*args, **kwargs):
        if kwargs.get("dynamo"):
            raise RuntimeError("simulated exporter failure")
        return real_export(*args, **kwargs)

    monkeypatch.setattr(torch.onnx, "export", no_dynamo)
    data = E.onnx_bytes(model, 1, cfg.latent_size, cfg.frames)
    assert "simulated exporter failure" in capsys.readouterr().err   # said, not silent
    assert E._opset(data) == E.FALLBACK_OPSET
    noise = seeded_noise(1, 2, cfg.latent_size, cfg.frames)
    got = E.ort_run(data, np.array([0, 1]), noise)
    with torch.no_grad():
        ref = model(torch.tensor([0, 1]), torch.from_numpy(noise)).numpy()
    assert np.abs(got - ref).max() < 1e-4


def test_inference_bench_reports_every_runtime(exported, capsys):
    """`bench infer` times onnxruntime on the file and its fp16 variant against PyTorch (numbers, not
    a timing assertion) and its ratio is the ratio of the times it prints."""
    from actformer.bench import main
    tmp, meta = exported
    main(["infer", "--model", str(tmp / "models" / "tiny.onnx"), "--checkpoint", str(tmp / "run" / "last.pt"),
          "--cycles", "1", "--threads", "1"])
    out = json.loads(capsys.readouterr().out)
    assert out["onnxruntime_bytes"] == meta["onnx"]["bytes"] and out["threads"] == 1
    assert ("onnxruntime_fp16_bytes" in out) == bool(meta.get("onnx_fp16"))
    for b in (1, 8):
        for name in ("onnxruntime", "pytorch") + (("onnxruntime_fp16",) if meta.get("onnx_fp16") else ()):
            assert out[f"{name}_ms_per_sample_B{b}"] > 0
        ratio = out[f"pytorch_ms_per_sample_B{b}"] / out[f"onnxruntime_ms_per_sample_B{b}"]
        assert abs(out[f"pytorch_over_onnxruntime_B{b}"] - ratio) < 0.01 + 0.01 * ratio


def _edited(meta, case):
    import copy
    out = copy.deepcopy(meta)
    path = case.get("set") or case.get("delete")
    node = out
    for key in path[:-1]:
        node = node.setdefault(key, {}) if isinstance(node, dict) else node[key]
    if "set" in case:
        node[path[-1]] = case["value"]
    else:
        del node[path[-1]]
    return out


def test_metadata_contract_cases_fail_with_their_errors():
    """The edits in tests/fixtures/meta-contract-cases.json break the schema and each names its
    path; vitest runs the same cases through src/schema.ts. Shipped metadata conforms."""
    from actformer.contract import ContractError, validate_meta
    spec = json.loads((FIXTURES / "meta-contract-cases.json").read_text())
    base = json.loads((MODELS / f"{spec['base']}.json").read_text())
    validate_meta(base)
    for case in spec["cases"]:
        with pytest.raises(ContractError) as err:
            validate_meta(_edited(base, case), where="edited")
        assert case["error"] in str(err.value), (case, str(err.value))


def test_export_refuses_metadata_that_breaks_the_contract(exported, tmp_path):
    tmp, meta = exported
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(meta))
    bad_eval = _write(tmp_path / "bad.json", {"generated": [1, 2]})
    assert E.main(["--update-metadata", str(path), "--evaluation", str(bad_eval)]) == 2
    assert json.loads(path.read_text()) == meta    # nothing written


def test_training_bench_times_the_reference_and_the_trainer(capsys):
    """`bench train` runs the straightforward reference and the optimised trainer on synthetic crops
    (it once broke silently when the trainer started importing its feeder by name) and its ratios
    are the ratios of the times it prints."""
    from actformer.bench import main
    main(["train", "--config", "bandai_1p", "--cycles", "1", "--warmup", "0", "--threads", "1",
          "--batch-size", "2", "--no-bf16"])
    out = json.loads(capsys.readouterr().out)
    assert out["batch"] == 2 and out["threads"] == 1
    secs = out["seconds_per_cycle"]
    assert set(secs) == {"reference_fp32", "optimised_fp32"} and all(v > 0 for v in secs.values())
    ratio = secs["reference_fp32"] / secs["optimised_fp32"]
    assert abs(out["speedup_vs_reference"]["optimised_fp32"] - ratio) < 0.02 + 0.02 * ratio
    # same maths, less work: the trainer skips D's weight gradients in the G step
    gflop = out["gflop_per_cycle"]
    assert 0 < gflop["optimised_fp32"] < gflop["reference_fp32"]
    assert out["matmul_gflop_per_s"] > 0
    # the bound takes every flop at the matmul's rate, so it is above what was reached
    assert out["speedup_bound_fp32"] >= out["speedup_vs_reference"]["optimised_fp32"]


def test_flop_count_of_a_grouped_conv_backward_is_that_of_its_forward_per_gradient():
    """PyTorch's formula counts a grouped conv's weight gradient as if it were dense; the bench's
    counts each gradient (input, weight) at the forward's cost, so its FLOP/s are not inflated."""
    from actformer.bench import count_flops
    conv = torch.nn.Conv1d(25 * 12, 25 * 64, 5, padding=2, groups=25)
    x = torch.randn(8, 25 * 12, 60)
    forward = 2 * 8 * 60 * (25 * 64) * 12 * 5
    assert count_flops(lambda: conv(x)) == forward
    assert count_flops(lambda: conv(x).sum().backward()) == 2 * forward          # weight grad only
    x.requires_grad_(True)
    assert count_flops(lambda: conv(x).sum().backward()) == 3 * forward          # + input grad
