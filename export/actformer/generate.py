"""Generate motion from a shipped model — the same motion the browser shows for that seed.

    python -m actformer.generate --model public/models/ID.onnx --action NAME --seed S --out F.{json,npy,bvh}
"""
import argparse
import sys
from pathlib import Path

from .motion_io import write_bvh, write_json, write_npy
from .noise import seeded_noise
from .sampling import load_sampler


def resolve_action(sampler, action):
    """An action by name, readable label or index; a clear error lists the choices."""
    classes = sampler.meta["classes"]
    for c in classes:
        if action in (c["name"], c.get("label")):
            return int(c["index"])
    if str(action).isdigit() and int(action) < len(classes):
        return int(action)
    names = ", ".join(c["name"] for c in classes)
    raise ValueError(f"--action {action!r}: unknown; choose one of: {names} (or an index 0..{len(classes) - 1})")


def generate(model, action, seed):
    sampler = load_sampler(model)
    cls = resolve_action(sampler, action)
    if not 0 <= int(seed) <= 0xFFFFFFFF:
        raise ValueError(f"--seed {seed}: must be an integer in [0, 4294967295]")
    noise = seeded_noise(int(seed), 1, sampler.latent_size, sampler.frames)
    joints = sampler([cls], noise)[0]  # [P, T, 25, 3]
    return sampler, cls, joints


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True, help=".onnx (with its .json) or a training checkpoint")
    ap.add_argument("--action", required=True, help="class name, readable label or index")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True, help="output file: .json, .npy or .bvh (one .bvh per person)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    if out.suffix not in (".json", ".npy", ".bvh"):
        print(f"[generate] --out {out}: the extension must be .json, .npy or .bvh", file=sys.stderr)
        return 2
    try:
        sampler, cls, joints = generate(args.model, args.action, args.seed)
    except (ValueError, FileNotFoundError) as e:
        print(f"[generate] error: {e}", file=sys.stderr)
        return 2
    fps = int(sampler.meta.get("fps", 30))
    if out.suffix == ".json":
        write_json(out, joints, {"model": sampler.meta.get("id", Path(args.model).stem), "action": sampler.class_names[cls],
                                 "class_id": cls, "seed": args.seed, "fps": fps, "persons": sampler.persons,
                                 "frames": sampler.frames})
        written = [out]
    elif out.suffix == ".npy":
        write_npy(out, joints)
        written = [out]
    else:
        written = write_bvh(out, joints, fps)
    print(f"[generate] {sampler.class_names[cls]} seed {args.seed}: {', '.join(map(str, written))}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
