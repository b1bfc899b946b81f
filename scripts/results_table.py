"""Rewrite the README's results section from docs/results/<id>.json and public/models/<id>.json.

    .venv/bin/python scripts/results_table.py bandai-1p cmu-2p
"""
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ROWS = [("fid_train", "FID vs real train ↓"), ("fid_test", "FID vs real test ↓"), ("fid_agg_train", "aggregate FID vs train ↓"),
        ("accuracy", "accuracy ↑"), ("diversity", "diversity →real"), ("multimodality", "multimodality →real"),
        ("joint_speed", "joint speed, m/s →real"), ("root_speed", "root speed, m/s →real"),
        ("root_jitter", "root jitter, m/s² →real"), ("partner_distance", "partner distance, m →real")]


def cell(entry):
    if not entry or entry.get("mean") is None:
        return "n/a"
    return f"{entry['mean']:.3f} ± {entry['ci']:.3f}"


def section(model_id):
    res = json.loads((ROOT / "docs" / "results" / f"{model_id}.json").read_text())
    meta = json.loads((ROOT / "public" / "models" / f"{model_id}.json").read_text())
    tr = meta["training"]
    p = res.get("protocol", {})
    lines = [f"### `{model_id}` — {meta['title']}", "",
             f"{meta['persons']} person(s), {len(meta['classes'])} classes, {meta['frames']} frames at {meta['fps']} fps. "
             f"Trained {tr['steps']:,} generator steps ({tr['steps'] * 4:,} discriminator steps, batch 64) in "
             f"{tr['wall_time_s'] / 3600:.1f} h on {tr['hardware']}; EMA weights: {tr['ema']}. "
             f"ONNX {meta['onnx']['bytes'] / 1e6:.1f} MB"
             + (f", fp16-weight variant {meta['onnx_fp16']['bytes'] / 1e6:.1f} MB (max {meta['onnx_fp16']['max_abs_diff_m'] * 1000:.2f} mm from fp32)" if "onnx_fp16" in meta else "")
             + ".", "",
             f"Features: {res.get('features', '')}. Protocol: {p.get('samples_per_class')} samples per class, "
             f"{p.get('repeats')} repeats, 95% interval.", "",
             ]
    unfiltered_path = ROOT / "docs" / "results" / f"{model_id}-unfiltered.json"
    unf = json.loads(unfiltered_path.read_text()) if unfiltered_path.exists() else None
    post = meta.get("postprocess") or {}
    sigma = post.get("smooth_root_sigma_frames") or 0
    if sigma:
        jit = post.get("root_jitter_m_s2")
        lines += [f"Post-filter (beyond the paper): the root trajectory is low-passed inside the graph (Gaussian, "
                  f"σ = {sigma:g} frames" + (f", fitted so that the root jitter matches the training data's: "
                  f"{jit['unfiltered']:.1f} → {jit['filtered']:.1f} m/s², data {jit['data']:.1f}" if jit else "")
                  + "). The middle column is the same weights without it, same protocol.", ""]
    if unf:
        lines += ["| metric | generated (shipped) | generated, no post-filter | real test data (reference) |", "|---|---|---|---|"]
    else:
        lines += ["| metric | generated | real test data (reference) |", "|---|---|---|"]
    for key, name in ROWS:
        if key in res["generated"] or key in res["real"]:
            mid = f" {cell(unf['generated'].get(key))} |" if unf else ""
            lines.append(f"| {name} | {cell(res['generated'].get(key))} |{mid} {cell(res['real'].get(key))} |")
    if res.get("accuracy_note"):
        lines += ["", f"Accuracy: {res['accuracy_note']}"]
    lines += ["", f"![{model_id} samples per class](docs/images/{model_id}.png)", "",
              f"Loss curve: `docs/images/{model_id}-loss.png`; metrics chart: `docs/images/{model_id}-metrics.png`.", ""]
    return "\n".join(lines)


def main(ids):
    readme = ROOT / "README.md"
    text = readme.read_text()
    body = "<!-- results:start -->\n## Results (shipped models, measured on the exported ONNX)\n\n" + \
           "Recognizer: `recognizers/bandai-1p-w16.pt`, an ST-GCN narrowed to width 16 (64-d features) so it trains " \
           "on this CPU (see `recognizers/README.md`); FIDs are therefore not comparable with the paper's. " \
           "The real-data column is real test windows scored the same way: the reference to read every number against.\n\n" + \
           "\n".join(section(i) for i in ids) + "<!-- results:end -->"
    if "<!-- results:start -->" in text:
        text = re.sub(r"<!-- results:start -->.*<!-- results:end -->", lambda m: body, text, flags=re.S)
    else:
        text = text.replace("## Python commands", body + "\n\n## Python commands", 1)
    readme.write_text(text)


if __name__ == "__main__":
    main(sys.argv[1:])
