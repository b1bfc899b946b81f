"""Generate motion from a shipped model — the same motion the browser shows for that seed.

    python -m actformer.generate --model public/models/ID.onnx --action NAME --seed S --out F.{json,npy,bvh}

A sequence of clips played as one motion (docs/contract.md, "Sequences"), steps action[:seed[:frames]]:

    python -m actformer.generate --model public/models/ID.onnx --sequence "walk:7,bye,bow:*:40" \\
        [--sequence-seed S] [--candidates K] [--blend B] [--tail N] [--loop] [--in-place] [--foot-cleanup] --out F.json

The golden fixture both implementations of sequences are checked against:

    python -m actformer.generate [--model public/models/ID.onnx] --write-sequence-fixture [PATH]
    (default PATH: tests/fixtures/ID-sequence-golden.json; without --model, every model in
    public/models/manifest.json)
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np

from .motion_io import write_bvh, write_json, write_npy
from .noise import seeded_noise
from .paths import repo_root
from .sampling import load_sampler
from .sequence import SequenceOptions, Step, assemble, compose, format_steps, parse_sequence, positions, run_clips
from .skeleton import fk, to_canonical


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


def generate_sequence(model, text, options):
    """(sampler, compose() result) for the text form of a sequence; ValueError on bad input."""
    sampler = load_sampler(model) if isinstance(model, (str, Path)) else model
    options.check(sampler.frames)
    steps = parse_sequence(text, sampler.meta["classes"], sampler.frames, options.blend)
    return sampler, compose(sampler, steps, options)


# --------------------------------------------------------------------------- golden fixture

# Per shipped model, two small cases: 3 steps each, some of 40 frames, unpinned later steps (so the
# candidate search is exercised), one plain (default tail 4) and one with tail 0 + loop + in place + foot cleanup.
FIXTURE_CASES = {
    "bandai-1p": [("walk:7,bye::40,bow:3:40", dict(seed=11, candidates=4)),
                  ("walk,walk-left:5:40,run:*", dict(seed=21, candidates=4, tail=0, loop=True, in_place=True, foot_cleanup=True))],
    "cmu-2p": [("salsa:7,salsa::40,salsa:3:40", dict(seed=11, candidates=4)),
               ("salsa:*:40,0:5:40,salsa", dict(seed=21, candidates=4, tail=0, loop=True, in_place=True, foot_cleanup=True))],
}


def _generic_cases(classes):
    a, b, c = (classes[i % len(classes)]["name"] for i in range(3))
    return [(f"{a}:7,{b}::40,{c}:3:40", dict(seed=11, candidates=4)),
            (f"{a}:*:40,{b}:5:40,{c}", dict(seed=21, candidates=4, tail=0, loop=True, in_place=True, foot_cleanup=True))]


def _jittered(clip, lengths, rng, jitter):
    """The clip as another runtime might return it: its root and limb directions moved by up to
    `jitter` (m, rad), joints rebuilt by the same float32 FK the graph ends with."""
    m = to_canonical(clip)
    m += rng.uniform(-jitter, jitter, m.shape)
    m[..., 1:, :] /= np.linalg.norm(m[..., 1:, :], axis=-1, keepdims=True)
    return fk(m.astype(np.float32), lengths.astype(np.float32))


def fixture_case(sampler, text, options, trials=3, jitter=1e-5):
    """One fixture case, and how robust it is: (largest change of the model's joints, largest change
    of the output) when the model's output moves by about `jitter` as another runtime's rounding
    might move it. A candidate choice or foot contact on a knife edge shows as a change of the
    output far larger than that of its input (or a different seed: inf)."""
    steps = parse_sequence(text, sampler.meta["classes"], sampler.frames, options.blend)
    lengths = np.asarray(sampler.meta["limb_lengths"], dtype=np.float64)
    clips = run_clips(sampler, steps, options)
    motion, info, _ = assemble(clips, steps, options, lengths, sampler.frames)
    joints = positions(motion, lengths).astype(np.float32)
    rng = np.random.default_rng(0)
    moved_in, moved_out = 0.0, 0.0
    for _ in range(trials):
        noisy = [(s, _jittered(c, lengths, rng, jitter)) for s, c in clips]
        moved_in = max(moved_in, max(float(np.abs(n - c).max()) for (_, n), (_, c) in zip(noisy, clips)))
        m2, info2, _ = assemble(noisy, steps, options, lengths, sampler.frames)
        if [s["seed"] for s in info2] != [s["seed"] for s in info]:
            return None, (moved_in, float("inf"))
        moved_out = max(moved_out, float(np.abs(positions(m2, lengths) - joints).max()))
    opts = {k: getattr(options, k) for k in ("seed", "candidates", "blend", "tail", "loop", "in_place", "foot_cleanup")}
    case = {"sequence": text, "options": opts,
            "steps": [{"class_id": s["class_id"], "seed": s["seed"], "frames": s["frames"]} for s in info],
            "costs": [None if s["cost"] is None else round(s["cost"], 6) for s in info],
            "joints": np.round(joints.astype(np.float64), 5).tolist()}
    return case, (moved_in, moved_out)


def write_sequence_fixture(model, path=None, log=print):
    sampler = load_sampler(model) if isinstance(model, (str, Path)) else model
    model_id = sampler.meta.get("id") or Path(str(model)).stem
    path = Path(path) if path else repo_root() / "tests" / "fixtures" / f"{model_id}-sequence-golden.json"
    cases = []
    for text, kw in FIXTURE_CASES.get(model_id) or _generic_cases(sampler.meta["classes"]):
        case, (moved_in, moved_out) = fixture_case(sampler, text, SequenceOptions(**kw).check(sampler.frames))
        if case is None or moved_out > 3 * moved_in + 1e-6:
            raise ValueError(f"fixture case {text!r}: the output moves {moved_out:.2g} m when the model's joints move "
                             f"{moved_in:.2g} m (a candidate choice or a foot contact is on a knife edge); pick another case")
        log(f"[generate] fixture case {text!r} {kw}: {len(case['joints'][0])} frames, seeds "
            f"{[s['seed'] for s in case['steps']]}; joints moved {moved_in:.2g} m -> output moved {moved_out:.2g} m")
        cases.append(case)
    doc = {"id": model_id, "tolerance_m": 1e-4, "cases": cases}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, separators=(",", ":")))
    return path


# --------------------------------------------------------------------------- command line

SEQUENCE_ONLY = ("sequence_seed", "candidates", "blend", "tail", "loop", "in_place", "foot_cleanup")


def _write(out, joints, info, fps):
    if out.suffix == ".json":
        write_json(out, joints, info)
        return [out]
    if out.suffix == ".npy":
        write_npy(out, joints)
        return [out]
    return write_bvh(out, joints, fps)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", help=".onnx (with its .json) or a training checkpoint")
    what = ap.add_mutually_exclusive_group()
    what.add_argument("--action", help="class name, readable label or index")
    what.add_argument("--sequence", help="steps action[:seed[:frames]] separated by ',', e.g. 'walk:7,bye,bow:*:40'")
    ap.add_argument("--seed", type=int, default=None, help="seed of --action (default 0)")
    ap.add_argument("--sequence-seed", type=int, default=None, help="S: seeds of the unpinned steps (default 0)")
    ap.add_argument("--candidates", type=int, default=None, help="K candidate seeds per unpinned step, 1..32 (default 8)")
    ap.add_argument("--blend", type=int, default=None, help="B frames per transition, 2..16 (default 8)")
    ap.add_argument("--tail", type=int, default=None, help="a step without frames uses T - tail frames, 0..T-2B (default 4)")
    ap.add_argument("--loop", action="store_true", default=None, help="close the sequence into a loop")
    ap.add_argument("--in-place", action="store_true", default=None, help="keep the figure(s) where they start")
    ap.add_argument("--foot-cleanup", action="store_true", default=None, help="pin the feet while they touch the floor")
    ap.add_argument("--out", help="output file: .json, .npy or .bvh (one .bvh per person)")
    ap.add_argument("--write-sequence-fixture", nargs="?", const="", default=None, metavar="PATH",
                    help="write the sequence golden fixture (default tests/fixtures/ID-sequence-golden.json)")
    args = ap.parse_args(argv)

    def fail(msg):
        print(f"[generate] error: {msg}", file=sys.stderr)
        return 2

    if args.write_sequence_fixture is not None:
        if args.action or args.sequence or args.out:
            return fail("--write-sequence-fixture takes only --model (and an optional PATH)")
        if args.model:
            models = [args.model]
        else:
            if args.write_sequence_fixture:
                return fail("--write-sequence-fixture PATH needs --model")
            shipped = repo_root() / "public" / "models"
            models = [shipped / f"{i}.onnx" for i in json.loads((shipped / "manifest.json").read_text())["models"]]
        for model in models:
            try:
                path = write_sequence_fixture(model, args.write_sequence_fixture or None,
                                              log=lambda m: print(m, file=sys.stderr))
            except (ValueError, FileNotFoundError) as e:
                return fail(e)
            print(f"[generate] wrote {path}", file=sys.stderr)
        return 0
    if not args.model:
        return fail("--model is required")
    if not (args.action or args.sequence):
        return fail("give --action NAME (one clip) or --sequence STEPS")
    if not args.out:
        return fail("--out is required")
    out = Path(args.out)
    if out.suffix not in (".json", ".npy", ".bvh"):
        return fail(f"--out {out}: the extension must be .json, .npy or .bvh")
    used = [f"--{k.replace('_', '-')}" for k in SEQUENCE_ONLY if getattr(args, k) is not None]
    if args.action and used:
        return fail(f"{', '.join(used)} apply to --sequence only")
    if args.sequence and args.seed is not None:
        return fail("--seed applies to --action; a sequence takes --sequence-seed and seeds in its steps (walk:7)")

    if args.action:
        seed = 0 if args.seed is None else args.seed
        try:
            sampler, cls, joints = generate(args.model, args.action, seed)
        except (ValueError, FileNotFoundError) as e:
            return fail(e)
        fps = int(sampler.meta.get("fps", 30))
        written = _write(out, joints, {"model": sampler.meta.get("id", Path(args.model).stem), "action": sampler.class_names[cls],
                                       "class_id": cls, "seed": seed, "fps": fps, "persons": sampler.persons,
                                       "frames": sampler.frames}, fps)
        print(f"[generate] {sampler.class_names[cls]} seed {seed}: {', '.join(map(str, written))}", file=sys.stderr)
        return 0

    defaults = SequenceOptions()
    options = SequenceOptions(seed=defaults.seed if args.sequence_seed is None else args.sequence_seed,
                              candidates=defaults.candidates if args.candidates is None else args.candidates,
                              blend=defaults.blend if args.blend is None else args.blend,
                              tail=defaults.tail if args.tail is None else args.tail,
                              loop=bool(args.loop), in_place=bool(args.in_place), foot_cleanup=bool(args.foot_cleanup))
    try:
        sampler, result = generate_sequence(args.model, args.sequence, options)
    except FileNotFoundError as e:
        return fail(e)
    except ValueError as e:
        return fail(f"--sequence: {e}")
    joints = result["joints"]
    fps = int(sampler.meta.get("fps", 30))
    info = {"model": sampler.meta.get("id", Path(args.model).stem), "sequence": args.sequence, "options": result["options"],
            "chosen": format_steps([Step(x["class_id"], x["seed"], x["frames"]) for x in result["steps"]], sampler.meta["classes"]),
            "steps": result["steps"], "fps": fps, "persons": sampler.persons, "frames": int(joints.shape[1])}
    written = _write(out, joints, info, fps)
    chosen = ",".join(f"{s['action']}:{s['seed']}:{s['frames']}" for s in result["steps"])
    print(f"[generate] sequence {chosen} ({joints.shape[1]} frames): {', '.join(map(str, written))}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
