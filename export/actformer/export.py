"""Export a trained generator to the browser contract (docs/contract.md).

    python -m actformer.export --checkpoint CKPT --out public/models/ID [--title T] [--evaluation results.json]

Writes ID.onnx (one file, opset 18, spectral norm folded, FK inside), ID.fp16.onnx when its joints
stay within 1 mm of fp32, ID.json (metadata), tests/fixtures/ID-golden.json and the shared
tests/fixtures/noise-golden.json, and adds ID to public/models/manifest.json. onnxruntime is checked
against PyTorch before anything is written; every file is written to a temporary name then renamed.
"""
import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import torch

from .checkpoint import atomic_write_bytes, generator_from_checkpoint, load_checkpoint
from .config import NETWORK_FIELDS, from_checkpoint_dict
from .contract import validate_meta
from .data.feeder import Feeder
from .data.format import load_dataset
from .layers import fold_spectral_norm
from .metrics import motion_statistics
from .noise import mulberry32, normals, seeded_noise
from .paths import repo_root, resolve_data_path
from .recognizer import sample_windows
from .sampling import JointsModel, meta_from_checkpoint
from .skeleton import JOINT_NAMES, PARENTS

OPSET = 18          # torch.export's exporter; the TorchScript fallback writes 17
FALLBACK_OPSET = 17
PARITY_TOL_M = 1e-4
FP16_TOL_M = 1e-3
NOISE_SPEC = ("i.i.d. standard normal [B, Z, T]; sample b uses seed (s + b) mod 2^32; mulberry32 uint32 stream; "
              "u = (x + 0.5) / 2^32; Box-Muller pairs r = sqrt(-2 ln u1), n0 = r cos(2 pi u2), n1 = r sin(2 pi u2) "
              "in float64 then float32; filled row-major noise[b, c, t] = deviate c*T + t")


class ExportError(RuntimeError):
    pass


def _json_bytes(obj):
    return (json.dumps(obj, indent=1) + "\n").encode()


def sha256_bytes(data: bytes):
    return hashlib.sha256(data).hexdigest()


def inference_generator(ckpt, use_ema=True, where="checkpoint"):
    """EMA generator when the checkpoint has one, else the trained one with spectral norm folded."""
    gen, _ = generator_from_checkpoint(ckpt, use_ema, where)
    return fold_spectral_norm(gen)


def onnx_bytes(model: torch.nn.Module, persons, latent, frames):
    """One-file ONNX with a dynamic batch. torch.export's exporter (dynamo) gives a graph without
    shape arithmetic (107-183 nodes instead of 426 from the TorchScript exporter), which
    onnxruntime-web opens ~100 ms faster for the fp16 variant; the TorchScript exporter remains
    the fallback if it fails."""
    import copy
    import io
    import logging
    import warnings
    cls = torch.zeros(2, dtype=torch.int64)
    noise = torch.zeros(2, latent, frames)
    onnx_log = logging.getLogger("torch.onnx")
    level = onnx_log.level
    try:
        batch = torch.export.Dim("B", min=1, max=4096)
        onnx_log.setLevel(logging.ERROR)  # "torchvision is not installed" and the like
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # on a copy: torch.export leaves the traced module's tensors as fake-tensor subclasses
            program = torch.onnx.export(copy.deepcopy(model), (cls, noise), input_names=["class_id", "noise"], output_names=["joints"],
                                        dynamic_shapes={"class_id": {0: batch}, "noise": {0: batch}},
                                        opset_version=OPSET, dynamo=True, external_data=False, optimize=True,
                                        verbose=False)
        return program.model_proto.SerializeToString()
    except Exception as e:  # noqa: BLE001 — any exporter failure: say so, use the other exporter
        print(f"[export] torch.export-based ONNX export failed ({type(e).__name__}: {e}); using the TorchScript exporter",
              file=sys.stderr)
    finally:
        onnx_log.setLevel(level)
    buf = io.BytesIO()
    torch.onnx.export(model, (cls, noise), buf, input_names=["class_id", "noise"], output_names=["joints"],
                      dynamic_axes={"class_id": {0: "B"}, "noise": {0: "B"}, "joints": {0: "B"}},
                      opset_version=FALLBACK_OPSET, dynamo=False, do_constant_folding=True)
    return buf.getvalue()


def _opset(data: bytes) -> int:
    import onnx
    return max(o.version for o in onnx.load_from_string(data).opset_import if o.domain in ("", "ai.onnx"))


def to_fp16(data: bytes, min_elements=1024):
    """Half-size model: large float initialisers stored as fp16 and cast back to fp32 at load, so
    the arithmetic stays fp32 (full fp16 compute drifts by millimetres through 60 frames of FK)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper
    model = onnx.load_from_string(data)
    graph = model.graph
    casts, keep = [], []
    for init in graph.initializer:
        if init.data_type == TensorProto.FLOAT and np.prod(init.dims) >= min_elements:
            arr = numpy_helper.to_array(init).astype(np.float16)
            half = numpy_helper.from_array(arr, init.name + "__fp16")
            keep.append(half)
            casts.append(helper.make_node("Cast", [half.name], [init.name], to=TensorProto.FLOAT, name=init.name + "__cast"))
        else:
            keep.append(init)
    del graph.initializer[:]
    graph.initializer.extend(keep)
    nodes = list(graph.node)
    del graph.node[:]
    graph.node.extend(casts + nodes)
    onnx.checker.check_model(model)
    return model.SerializeToString()


def ort_run(data: bytes, class_id, noise):
    import onnxruntime as ort
    sess = ort.InferenceSession(data, providers=["CPUExecutionProvider"])
    return sess.run(["joints"], {"class_id": class_id, "noise": noise})[0]


def golden_cases(num_classes, count=3):
    classes = sorted({0, num_classes // 2, num_classes - 1})
    seeds = [0, 42, 4294967295]
    return [(classes[i % len(classes)], seeds[i % len(seeds)]) for i in range(count)]


def noise_golden():
    seeds = [0, 1, 42, 123456789, 4294967295]
    return {
        "prng": "mulberry32", "transform": "box-muller",
        "cases": [{"seed": s,
                   "uint32": [v for v, _ in zip(mulberry32(s), range(8))],
                   "normals": [float(v) for v in normals(s, 16)]} for s in seeds],
        "batch_case": {"seed": 4294967294, "batch": 3, "latent_size": 2, "frames": 3,
                       "noise": seeded_noise(4294967294, 3, 2, 3).tolist()},
    }


def fit_root_smoothing(gen, limb_lengths, dataset, samples=500, seed=0, max_sigma=8.0, iterations=10):
    """The root low-pass sigma (frames) at which the generator's root jitter (metrics.motion_statistics)
    matches the training data's: the filter removes the shaking the data does not have, no more.
    Returns (sigma, {"data": .., "unfiltered": .., "filtered": ..} root jitter in m/s^2)."""

    feeder = Feeder(dataset, split="train", frames=gen.cfg.frames)
    real, _ = sample_windows(feeder, 1000, np.random.default_rng(seed))
    target = motion_statistics(real, dataset.fps)["root_jitter"]
    rng = np.random.default_rng(seed)
    cls = torch.from_numpy(rng.integers(0, gen.cfg.num_classes, samples))
    noise = torch.from_numpy(rng.standard_normal((samples, gen.cfg.latent_size, gen.cfg.frames), dtype=np.float32))

    def jitter(sigma):
        with torch.no_grad():
            out = JointsModel(gen, limb_lengths, smooth_root=sigma).eval()(cls, noise).numpy()
        return motion_statistics(out, dataset.fps)["root_jitter"]

    raw = jitter(0.0)
    if raw <= target:  # no smoother than the data already
        return 0.0, {"data": target, "unfiltered": raw, "filtered": raw}
    lo, hi = 0.0, max_sigma  # jitter falls as sigma grows: bisect
    for _ in range(iterations):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if jitter(mid) > target else (lo, mid)
    sigma = round((lo + hi) / 2, 2)
    return sigma, {"data": target, "unfiltered": raw, "filtered": jitter(sigma)}


def export(checkpoint, out_prefix, title=None, evaluation=None, fixtures_dir=None, manifest=None, fp16=True,
           use_ema=True, quiet=False, smooth_root=0.0, smooth_limbs=0.0, selection=None):
    log = (lambda *a: None) if quiet else (lambda *a: print("[export]", *a, file=sys.stderr))
    ckpt = load_checkpoint(checkpoint)
    cfg = from_checkpoint_dict(ckpt["config"], where=f"{checkpoint}: config")
    m = cfg.model
    out_prefix = Path(out_prefix)
    model_id = out_prefix.name
    fixtures_dir = Path(fixtures_dir or repo_root() / "tests" / "fixtures")
    manifest = Path(manifest or out_prefix.parent / "manifest.json")
    base_meta = meta_from_checkpoint(ckpt, cfg)
    gen = inference_generator(ckpt, use_ema=use_ema, where=str(checkpoint))
    fitted = None
    if smooth_root == "auto":
        dataset = load_dataset(resolve_data_path(cfg, (ckpt.get("dataset") or {}).get("path")))
        if dataset.sha256 != (ckpt.get("dataset") or {}).get("sha256"):
            raise ExportError(f"{dataset.path} is not the dataset {checkpoint} was trained on (sha256 differs); "
                              "--smooth-root auto fits the filter to the training data")
        smooth_root, fitted = fit_root_smoothing(gen, base_meta["limb_lengths"], dataset)
        log(f"root smoothing fitted: sigma {smooth_root} frames (root jitter: training data {fitted['data']:.2f}, "
            f"generated {fitted['unfiltered']:.2f} -> {fitted['filtered']:.2f} m/s^2)")
    model = JointsModel(gen, base_meta["limb_lengths"], smooth_root=smooth_root, smooth_limbs=smooth_limbs).eval()

    data = onnx_bytes(model, m.persons, m.latent_size, m.frames)
    import onnx
    onnx.checker.check_model(onnx.load_from_string(data))
    log(f"{model_id}.onnx: {len(data) / 1e6:.2f} MB")

    # Parity: onnxruntime against PyTorch on the golden cases (and a batch of them at once).
    cases = golden_cases(m.num_classes)
    cls = np.array([c for c, _ in cases], dtype=np.int64)
    noise = np.concatenate([seeded_noise(s, 1, m.latent_size, m.frames) for _, s in cases])
    with torch.no_grad():
        ref = model(torch.from_numpy(cls), torch.from_numpy(noise)).numpy()
    got = ort_run(data, cls, noise)
    diff = float(np.abs(ref - got).max())
    if not np.isfinite(ref).all() or diff > PARITY_TOL_M:
        raise ExportError(f"onnxruntime differs from PyTorch by {diff:.2e} m (> {PARITY_TOL_M}); nothing written")
    log(f"onnxruntime vs PyTorch: max |diff| = {diff:.2e} m")

    half = None
    if fp16:
        half = to_fp16(data)
        hdiff = float(np.abs(ort_run(half, cls, noise) - got).max())
        log(f"fp16 weights: {len(half) / 1e6:.2f} MB, max |diff| vs fp32 = {hdiff * 1000:.3f} mm")
        if hdiff > FP16_TOL_M:
            log("fp16 model exceeds 1 mm: not shipped")
            half = None

    dmeta = (ckpt.get("dataset") or {}).get("meta") or {}
    meta = {
        "id": model_id,
        "title": title or model_id,
        "persons": m.persons, "frames": m.frames, "fps": int(dmeta.get("fps", 30)), "latent_size": m.latent_size,
        "noise": {"prng": "mulberry32", "transform": "box-muller", "shape": ["B", m.latent_size, m.frames], "spec": NOISE_SPEC},
        "classes": base_meta["classes"],
        "joints": [{"index": i, "name": n, "parent": PARENTS[i]} for i, n in enumerate(JOINT_NAMES)],
        "limb_lengths": [round(float(v), 6) for v in base_meta["limb_lengths"]],
        "dataset": {"name": dmeta.get("dataset", (ckpt.get("dataset") or {}).get("name", "")),
                    "sha256": (ckpt.get("dataset") or {}).get("sha256", ""),
                    "licence": dmeta.get("licence", ""), "attribution": dmeta.get("attribution", "")},
        "training": {"steps": int(ckpt["step"]), "wall_time_s": round(float(ckpt.get("wall_time", 0.0)), 1),
                     "hardware": ckpt.get("hardware", ""), "ema": bool(use_ema and ckpt.get("G_ema") is not None),
                     "config": cfg.name, "networks": {k: getattr(m, k) for k in NETWORK_FIELDS},
                     **({"finetuned_from": ckpt["lineage"]} if ckpt.get("lineage") else {}),
                     **({"selected_by": selection} if selection else {})},
        "postprocess": {"smooth_root_sigma_frames": float(smooth_root), "smooth_limbs_sigma_frames": float(smooth_limbs),
                        "note": "Gaussian low-pass over time inside the graph, before forward kinematics; 0 = off (the paper's output)",
                        **({"root_jitter_m_s2": {k: round(v, 3) for k, v in fitted.items()},
                            "fitted": "sigma chosen so that the root jitter matches the training data's"} if fitted else {})},
        "evaluation": evaluation or {},
        "onnx": {"file": f"{model_id}.onnx", "bytes": len(data), "sha256": sha256_bytes(data), "opset": _opset(data)},
    }
    if half is not None:
        meta["onnx_fp16"] = {"file": f"{model_id}.fp16.onnx", "bytes": len(half), "sha256": sha256_bytes(half),
                             "max_abs_diff_m": round(hdiff, 7)}
    golden = {"id": model_id, "tolerance_m": PARITY_TOL_M,
              "cases": [{"class_id": int(c), "seed": int(s), "joints": np.round(got[i], 6).tolist()} for i, (c, s) in enumerate(cases)]}

    validate_meta(meta, where=f"{model_id}.json")   # before anything is written: nothing half-updated
    atomic_write_bytes(out_prefix.with_suffix(".onnx"), data)
    fp16_path = out_prefix.with_name(f"{model_id}.fp16.onnx")
    if half is not None:
        atomic_write_bytes(fp16_path, half)
    elif fp16_path.exists():
        fp16_path.unlink()
    atomic_write_bytes(out_prefix.with_suffix(".json"), _json_bytes(meta))
    atomic_write_bytes(fixtures_dir / f"{model_id}-golden.json", json.dumps(golden, separators=(",", ":")).encode())
    atomic_write_bytes(fixtures_dir / "noise-golden.json", _json_bytes(noise_golden()))
    ids = json.loads(manifest.read_text()).get("models", []) if manifest.exists() else []
    if model_id not in ids:
        ids.append(model_id)
    atomic_write_bytes(manifest, _json_bytes({"models": ids}))
    log(f"wrote {out_prefix}.onnx/.json, {fixtures_dir / (model_id + '-golden.json')}, manifest {manifest}")
    return meta


def update_metadata(meta_path, evaluation=None, selection=None):
    """Rewrite only the metadata beside a shipped model: its evaluation and what selected the
    shipped training step. The ONNX file, its hash and the golden fixtures stay as they are."""
    meta_path = Path(meta_path)
    if not meta_path.exists():
        raise FileNotFoundError(f"model metadata {meta_path} does not exist")
    meta = json.loads(meta_path.read_text())
    if "onnx" not in meta or "training" not in meta:
        raise ValueError(f"{meta_path} is not an actformer model metadata file (no 'onnx'/'training')")
    if evaluation is not None:
        meta["evaluation"] = evaluation
    if selection is not None:
        meta["training"]["selected_by"] = selection
    validate_meta(meta, where=str(meta_path))
    atomic_write_bytes(meta_path, _json_bytes(meta))
    return meta


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", help="training checkpoint or snapshot (.pt)")
    ap.add_argument("--out", help="output prefix, e.g. public/models/cmu-2p")
    ap.add_argument("--update-metadata", metavar="META_JSON",
                    help="only rewrite this shipped model's metadata (--evaluation, --selection); no export")
    ap.add_argument("--selection", help="what selected the shipped training step (recorded in the metadata)")
    ap.add_argument("--title")
    ap.add_argument("--evaluation", help="JSON written by actformer.evaluate, embedded in the metadata")
    ap.add_argument("--fixtures", help="folder for golden fixtures (default tests/fixtures)")
    ap.add_argument("--no-fp16", action="store_true")
    ap.add_argument("--no-ema", action="store_true", help="export the trained generator instead of its EMA")
    ap.add_argument("--smooth-root", default="0", metavar="SIGMA|auto",
                    help="bake a low-pass of the root trajectory into the graph (Gaussian sigma in frames; "
                         "0 = off, the paper's output; auto = the sigma at which the root jitter matches the "
                         "training data's); measure its effect with evaluate --smooth-root")
    ap.add_argument("--smooth-limbs", type=float, default=0.0, metavar="SIGMA", help="the same for the limb directions")
    args = ap.parse_args(argv)
    if args.update_metadata:
        evaluation = json.loads(Path(args.evaluation).read_text()) if args.evaluation else None
        try:
            update_metadata(args.update_metadata, evaluation, args.selection)
        except (FileNotFoundError, ValueError) as e:
            print(f"[export] error: {e}", file=sys.stderr)
            return 2
        return 0
    if not args.checkpoint or not args.out:
        ap.error("--checkpoint and --out are required (or --update-metadata META_JSON)")
    if args.smooth_root != "auto":
        try:
            args.smooth_root = float(args.smooth_root)
        except ValueError:
            ap.error(f"--smooth-root: expected a number of frames or 'auto', got {args.smooth_root!r}")
    evaluation = None
    if args.evaluation:
        evaluation = json.loads(Path(args.evaluation).read_text())
    try:
        export(args.checkpoint, args.out, args.title, evaluation, args.fixtures, fp16=not args.no_fp16, use_ema=not args.no_ema,
               smooth_root=args.smooth_root, smooth_limbs=args.smooth_limbs, selection=args.selection)
    except (ExportError, FileNotFoundError, ValueError) as e:
        print(f"[export] error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
