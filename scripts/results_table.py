"""Rewrite the README's results section from docs/results/<id>.json and public/models/<id>.json.

    .venv/bin/python scripts/results_table.py bandai-1p cmu-2p

Every number stands beside the reference it must be read against, named for what it is
(evaluation protocol v2: actformer/evaluate.py).
"""
import json
import re
import sys
from pathlib import Path

from actformer.config import LEGACY_NETWORKS, ModelConfig

ROOT = Path(__file__).resolve().parents[1]
ROWS = [("fid_heldout", "FID vs held-out takes ↓"), ("fid_train", "FID vs training takes ↓"),
        ("fid_agg_heldout", "aggregate FID vs held-out ↓"), ("accuracy", "accuracy ↑"),
        ("diversity", "diversity →ref"), ("multimodality", "multimodality →ref"),
        ("joint_speed", "joint speed, m/s →ref"), ("root_speed", "root speed, m/s →ref"),
        ("root_jitter", "root jitter, m/s² →ref"), ("partner_distance", "partner distance, m →ref"),
        ("partner_facing", "partners facing each other, cos →ref"),
        ("edge_step_ratio", "clip-end jumps, p95 ends / middle →ref"),
        ("edge_worst_ratio", "clip-end worst jump / middle p95 →ref"),
        ("edge_jump_share", "clips whose ends jump > 1.5× their own middle's p95 ↓")]


def cell(entry, digits=3):
    if not entry or entry.get("mean") is None:
        return "n/a"
    if "lo" in entry:
        return f"{entry['mean']:.{digits}f} [{entry['lo']:.{digits}f}, {entry['hi']:.{digits}f}]"
    return f"{entry['mean']:.{digits}f} ± {entry['ci']:.{digits}f}"


def short_reference(name):
    return name.split(":")[0]


def networks_text(nets, lineage):
    """What the networks were, from the metadata's fields (config.NETWORK_FIELDS), not from one flag;
    a model exported before the fields existed had the legacy networks."""
    official = {k: getattr(ModelConfig(), k) for k in LEGACY_NETWORKS}  # the configs' defaults
    is_legacy = lambda n: not n or all(n.get(k) == v for k, v in LEGACY_NETWORKS.items())  # none: exported before the fields
    if all(nets.get(k) == v for k, v in official.items()):
        text = "the official code's networks"
    elif is_legacy(nets):
        text = ("this project's first (legacy) networks: per-joint spectral norm in D, forward motion flow, "
                "unpadded final conv (issue 11)")
    else:
        parts = [("whole-layer" if nets.get("d_spectral_norm") == "layer" else "per-joint") + " spectral norm in D",
                 ("the official" if nets.get("d_flow") == "backward" else "forward") + " motion flow",
                 ("padded" if nets.get("d_final_pad") else "unpadded") + " final conv",
                 ("the official" if nets.get("init") == "paper" else "PyTorch's") + " initialisation",
                 ("a" if nets.get("g_final_norm_sn") else "no") + " spectral norm on G's final LayerNorm"]
        text = "networks that mix the two: " + ", ".join(parts) + " (issue 11)"
    if nets.get("d_pair_features"):  # beyond the paper: D also reads each person's offset to the partner
        text += ", and a discriminator that also reads each person's offset to the partner (issue 13)"
    # the partner offsets joined D at the last fine-tune whose source lacked them
    joined = max((i for i, src in enumerate(lineage) if not src.get("repair") and not src.get("transfer")
                  and not (src.get("networks") or {}).get("d_pair_features")), default=None) \
        if nets.get("d_pair_features") else None
    for i, src in enumerate(lineage):
        if src.get("repair"):     # python -m actformer.repair: the end frames' positional embeddings
            text += f", its clip ends repaired at step {src['step']:,} ({src['repair']})"
            continue
        if src.get("transfer"):   # train --transfer-from: a single-person model's generator
            text += f", its generator started from the {src['step']:,}-step {src.get('dataset') or 'single-person'} model"
            continue
        text += f", fine-tuned from the {src['step']:,}-step model" + (
            " with the legacy networks" if is_legacy(src.get("networks")) else "") + (
            " (the partner offsets joined its discriminator there)" if i == joined else "")
    return text


def section(model_id):
    res = json.loads((ROOT / "docs" / "results" / f"{model_id}.json").read_text())
    meta = json.loads((ROOT / "public" / "models" / f"{model_id}.json").read_text())
    tr = meta["training"]
    p = res["protocol"]
    net_text = networks_text(tr.get("networks") or {}, tr.get("finetuned_from") or [])
    lines = [f"### `{model_id}` — {meta['title']}", "",
             f"{meta['persons']} person{'s' if meta['persons'] > 1 else ''}, {len(meta['classes'])} class{'es' if len(meta['classes']) > 1 else ''}, {meta['frames']} frames at {meta['fps']} fps. "
             f"Trained {tr['steps']:,} generator steps ({tr['steps'] * 4:,} discriminator steps, batch 64) in "
             f"{tr['wall_time_s'] / 3600:.1f} h on {tr['hardware']} with {net_text}; EMA weights: {tr['ema']}. "
             f"ONNX {meta['onnx']['bytes'] / 1e6:.1f} MB"
             + (f", fp16-weight variant {meta['onnx_fp16']['bytes'] / 1e6:.1f} MB (max {meta['onnx_fp16']['max_abs_diff_m'] * 1000:.2f} mm from fp32)" if "onnx_fp16" in meta else "")
             + ".", ""]
    if tr.get("selected_by"):
        lines += [f"Shipped step selected by: {tr['selected_by'].rstrip('.')}.", ""]
    lines += [f"Features: {res.get('features', '')}. Classes: {len(p['class_names'])} ({p['class_rule']}: "
              f"{', '.join(p['class_names'])}); {p['samples_per_class']} windows per class in every set, "
              f"{p['repeats']} rounds. Intervals: {p['interval']}.", ""]
    unfiltered_path = ROOT / "docs" / "results" / f"{model_id}-unfiltered.json"
    unf = json.loads(unfiltered_path.read_text()) if unfiltered_path.exists() else None
    post = meta.get("postprocess") or {}
    sigma = post.get("smooth_root_sigma_frames") or 0
    if sigma:
        jit = post.get("root_jitter_m_s2")
        lines += [f"Post-filter (beyond the paper): the root trajectory is low-passed inside the graph (Gaussian, "
                  f"σ = {sigma:g} frames" + (f", fitted on the training takes so that the root jitter matches theirs: "
                  f"{jit['unfiltered']:.1f} → {jit['filtered']:.1f} m/s², data {jit['data']:.1f}" if jit else "")
                  + ")." + (" The 'no post-filter' column is the same weights without it, same protocol." if unf else
                            " Its effect on the same weights was measured under the earlier protocol (docs/status.md)."), ""]
    copies = res.get("copy_of_training") or {}
    # evaluations since the twenty-first session score every non-FID row on the training takes too:
    # a column, so that what the split itself does (held-out takes unlike the training takes) shows
    train_column = any(k != "fid_heldout" for k in copies)
    head = "| metric | generated (shipped) |" + (" generated, no post-filter |" if unf else "") + \
           " reference | the reference is | generated / reference |" + \
           (" a copy of the training takes |" if train_column else "")
    lines += [head, "|" + "---|" * (5 + bool(unf) + train_column)]
    for key, name in ROWS:
        if key not in res["generated"]:
            continue
        ratio = res.get("ratio", {}).get(key)
        mid = f" {cell(unf['generated'].get(key))} |" if unf else ""
        last = f" {cell(copies[key]) if copies.get(key) else ''} |" if train_column else ""
        lines.append(f"| {name} | {cell(res['generated'].get(key))} |{mid} {cell(res['real'].get(key))} | "
                     f"{short_reference(res['reference_names'][key])} | {cell(ratio, 2) if ratio else ''} |{last}")
    copy = copies.get("fid_heldout")
    if train_column:
        lines += ["", "A copy of the training takes: what a generator that reproduced its training takes exactly "
                      "would score in each row (windows of all training takes; for FID, scored against the held-out "
                      "takes): the part of a gap that the split itself makes."]
    elif copy:
        lines.append("| FID vs held-out takes of a copy of the training takes |" + (" |" if unf else "") +
                     f" | {cell(copy)} | what a generator that reproduced its training takes exactly would score "
                     f"(the held-out styles' shift) | |")
    a = res.get("all_classes")
    if a and len(a["class_names"]) > len(p["class_names"]):  # else the same classes as the table
        g, t = a["generated"], a["training_takes"]
        lines += ["", f"All {len(a['class_names'])} class{'es' if len(a['class_names']) > 1 else ''}, generated vs all training takes (a separate row: some "
                      f"classes have no held-out takes): FID {cell(g['fid_train'])}, accuracy {cell(g['accuracy'])}, "
                      f"diversity {cell(g['diversity'])} (training takes {cell(t['diversity'])}), multimodality "
                      f"{cell(g['multimodality'])} (training takes {cell(t['multimodality'])})."]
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
           "on this CPU, its epoch chosen on validation takes carved from the training split (see " \
           "`recognizers/README.md`); FIDs are therefore not comparable with the paper's. Read each generated number " \
           "against the reference in its row: for FID a *floor*, real takes scored against disjoint real takes " \
           "(held-out vs held-out for the headline, training vs training), with the same classes, window counts, " \
           "grounding and recognizer on both sides.\n\n" + \
           "\n".join(section(i) for i in ids) + "<!-- results:end -->"
    if "<!-- results:start -->" in text:
        text = re.sub(r"<!-- results:start -->.*<!-- results:end -->", lambda m: body, text, flags=re.S)
    else:
        text = text.replace("## Python commands", body + "\n\n## Python commands", 1)
    readme.write_text(text)


if __name__ == "__main__":
    main(sys.argv[1:])
