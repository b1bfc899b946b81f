"""Sequences: several clips played as one continuous motion (docs/contract.md, "Sequences").

Each step is (the first frames of) one clip of an action. A clip after the first is moved
(position and facing) onto the end of the motion so far and cross-faded in over B frames; a step
without a pinned seed first tries K candidate seeds and keeps the one whose first frames best
continue the motion. Options keep the figure in place, close the motion into a loop, and pin the
feet while they touch the floor.

src/sequence.ts implements the same text; tests/fixtures/<id>-sequence-golden.json (written by
`python -m actformer.generate --model M --write-sequence-fixture`) checks that the two agree.

Layout: parsing, then the pure maths on canonical motion (float64 arrays [P, F, 25, 3]: slot 0 the
root position, slot j the unit direction parent -> j; no model needed), then `compose`, the only
part that runs a model, then statistics for measuring seams.
"""
import math
from dataclasses import asdict, dataclass

import numpy as np

from .noise import seeded_noise
from .skeleton import PARENTS, fk, to_canonical

U32 = 2 ** 32
HIP_L, HIP_R, SHOULDER_L, SHOULDER_R = 12, 16, 4, 8
LEGS = ((12, 13, 14), (16, 17, 18))   # (hip, knee, ankle); the foot (15, 19) keeps its direction
ANKLES = (14, 18)
CONTACT_HEIGHT_M, CONTACT_STEP_M, MIN_RUN, RAMP = 0.06, 0.02, 4, 3
VELOCITY_WEIGHT = 10.0
MAX_STEPS = 64


@dataclass
class Step:
    class_id: int
    seed: int | None = None      # None: choose among candidates
    frames: int | None = None    # None: T - tail frames of the clip


@dataclass
class SequenceOptions:
    seed: int = 0            # S: unpinned step 0 uses S, unpinned step i >= 1 tries S + 16 i + k
    candidates: int = 8      # K, 1 = blending alone
    blend: int = 8           # B frames per transition
    tail: int = 4            # a step without frames uses T - tail: the shipped models' last frames snap
    loop: bool = False
    in_place: bool = False
    foot_cleanup: bool = False

    def check(self, frames=None):
        """Raise ValueError on an option out of range; `frames` (the model's T) bounds the tail."""
        if not (isinstance(self.seed, (int, np.integer)) and 0 <= self.seed < U32):
            raise ValueError(f"sequence seed {self.seed!r}: must be an integer in [0, 4294967295]")
        if not (isinstance(self.candidates, (int, np.integer)) and 1 <= self.candidates <= 32):
            raise ValueError(f"candidates {self.candidates!r}: must be an integer in [1, 32]")
        if not (isinstance(self.blend, (int, np.integer)) and 2 <= self.blend <= 16):
            raise ValueError(f"blend {self.blend!r}: must be an integer in [2, 16] frames")
        top = None if frames is None else frames - 2 * self.blend
        if not (isinstance(self.tail, (int, np.integer)) and 0 <= self.tail and (top is None or self.tail <= top)):
            raise ValueError(f"tail {self.tail!r}: must be an integer in [0, T - 2B]" + ("" if top is None else f" = [0, {top}]"))
        return self


# --------------------------------------------------------------------------- text form

def _find_class(action, classes):
    """Exact name, then name or label ignoring case (names first), then a decimal index."""
    for c in classes:
        if c.get("name") == action:
            return int(c["index"])
    low = action.lower()
    for key in ("name", "label"):
        for c in classes:
            if str(c.get(key, "")).lower() == low:
                return int(c["index"])
    if action.isascii() and action.isdigit() and int(action) < len(classes):
        return int(action)
    return None


def parse_sequence(text, classes, frames, blend=8):
    """"walk:7,bye,bow:*:40" -> [Step]. `classes`: the model's [{index, name, label}], `frames` its T,
    `blend` the B the frames are checked against ([2B, T]). ValueError names the bad step."""
    if not text or not text.strip():
        raise ValueError("the sequence is empty: give at least one step, e.g. 'walk:7,bow'")
    raw_steps = [r.strip() for r in text.strip().split(",")]
    if len(raw_steps) > MAX_STEPS:
        raise ValueError(f"the sequence has {len(raw_steps)} steps; at most {MAX_STEPS}")
    steps = []
    for i, raw in enumerate(raw_steps):
        where = f"step {i + 1} of {len(raw_steps)} ({raw!r})"
        if raw == "":
            raise ValueError(f"{where} is empty (two commas in a row, or one at an end?)")
        fields = [f.strip() for f in raw.split(":")]
        if len(fields) > 3:
            raise ValueError(f"{where}: too many ':' fields; a step is action[:seed[:frames]]")
        action, seed, count = fields[0], (fields[1] if len(fields) > 1 else ""), (fields[2] if len(fields) > 2 else None)
        if count == "":
            count = None  # an empty frames field: the default
        cls = _find_class(action, classes)
        if cls is None:
            names = ", ".join(c["name"] for c in classes)
            raise ValueError(f"{where}: unknown action {action!r}; choose one of: {names} "
                             f"(or a label, or an index 0..{len(classes) - 1})")
        if seed in ("", "*"):
            seed = None
        elif seed.isascii() and seed.isdigit() and int(seed) < U32:
            seed = int(seed)
        else:
            raise ValueError(f"{where}: seed {seed!r} must be an integer in [0, 4294967295], or empty / * to choose")
        if count is not None:
            if not (count.isascii() and count.isdigit()):
                raise ValueError(f"{where}: frames {count!r} must be a whole number in [{2 * blend}, {frames}]")
            count = int(count)
            _check_frames(count, frames, blend, where)
        steps.append(Step(cls, seed, count))
    return steps


def _check_frames(count, frames, blend, where):
    if not 2 * blend <= count <= frames:
        raise ValueError(f"{where}: frames {count} must lie in [2B, T] = [{2 * blend}, {frames}] "
                         f"(a step is at most one clip; repeat the step for a longer action)")


def format_steps(steps, classes):
    """The text form of steps (class names), e.g. for the JSON a CLI writes."""
    out = []
    for s in steps:
        t = classes[s.class_id]["name"]
        if s.seed is not None or s.frames is not None:
            t += f":{'*' if s.seed is None else s.seed}"
        if s.frames is not None:
            t += f":{s.frames}"
        out.append(t)
    return ",".join(out)


def sequence_length(frames_per_step, blend, loop):
    """N = sum F_i - (n - 1) B, and N - B for a loop."""
    n = sum(frames_per_step) - (len(frames_per_step) - 1) * blend
    return n - blend if loop else n


# --------------------------------------------------------------------------- geometry (float64)

def decompose(joints):
    """Joint positions (..., 25, 3) -> canonical float64: root + unit limb directions (spec step 2)."""
    return to_canonical(np.asarray(joints, dtype=np.float64))


def positions(m, lengths):
    """Canonical (..., 25, 3) -> joint positions by FK with the metadata limb lengths."""
    return fk(np.asarray(m, dtype=np.float64), np.asarray(lengths, dtype=np.float64))


def smoothstep(x):
    return x * x * (3.0 - 2.0 * x)


def rotate_y(v, t):
    """R_y(t) on the last axis: (x, z) -> (x cos t + z sin t, -x sin t + z cos t), y kept."""
    c, s = math.cos(t), math.sin(t)
    out = np.array(v, dtype=np.float64, copy=True)
    out[..., 0] = v[..., 0] * c + v[..., 2] * s
    out[..., 2] = -v[..., 0] * s + v[..., 2] * c
    return out


def frame_anchors(m):
    """(F, 2): per frame, the persons' mean horizontal root (x, z)."""
    return m[:, :, 0][..., [0, 2]].mean(axis=0)


def anchor(pos):
    """Step 3: mean horizontal root over the window's frames and all persons."""
    return pos[:, :, 0][..., [0, 2]].mean(axis=(0, 1))


def facing(pos):
    """Step 3: yaw atan2(-c_z, c_x) of person 0's summed hip + shoulder left-right vector."""
    p = pos[0]
    c = ((p[:, HIP_L] - p[:, HIP_R]) + (p[:, SHOULDER_L] - p[:, SHOULDER_R])).sum(axis=0)
    return math.atan2(-c[2], c[0])


def wrap_angle(t):
    """To (-pi, pi]."""
    t = math.fmod(t, 2 * math.pi)
    if t > math.pi:
        t -= 2 * math.pi
    elif t <= -math.pi:
        t += 2 * math.pi
    return t


def rigid_map(m, yaw, a_from, a_to):
    """M(x) = R_y(yaw)(x - a_from) + a_to on horizontal roots, R_y(yaw) on directions; y kept."""
    out = rotate_y(m, yaw)                       # directions (and roots, fixed just below)
    root = m[:, :, 0].copy()
    root[..., 0] -= a_from[0]
    root[..., 2] -= a_from[1]
    root = rotate_y(root, yaw)
    root[..., 0] += a_to[0]
    root[..., 2] += a_to[1]
    out[:, :, 0] = root
    return out


def seam_cost(pos_a, pos_c):
    """Step 4: mean root-relative pose distance + 10 x mean per-frame velocity distance + mean
    distance of each person's horizontal place about the persons' anchor (0 for one person), m."""
    pose = (pos_a - pos_a[..., :1, :]) - (pos_c - pos_c[..., :1, :])
    vel = np.diff(pos_a, axis=1) - np.diff(pos_c, axis=1)

    def places(pos):  # [P, B, 2]: each root about the frame's mean root
        r = pos[:, :, 0, [0, 2]]
        return r - r.mean(axis=0, keepdims=True)
    place = places(pos_a) - places(pos_c)
    return float(np.linalg.norm(pose, axis=-1).mean() + VELOCITY_WEIGHT * np.linalg.norm(vel, axis=-1).mean()
                 + np.linalg.norm(place, axis=-1).mean())


def slerp(a, c, w):
    """Unit vectors a, c (..., 3), weight w (broadcasts over ...): slerp; normalised lerp when
    sin(theta) < 1e-6 (nearly parallel, where slerp divides by ~0)."""
    dot = np.clip((a * c).sum(axis=-1, keepdims=True), -1.0, 1.0)
    theta = np.arccos(dot)
    s = np.sin(theta)
    small = s < 1e-6
    safe = np.where(small, 1.0, s)
    out = (np.sin((1 - w) * theta) * a + np.sin(w * theta) * c) / safe
    lerp = (1 - w) * a + w * c
    lerp = lerp / np.linalg.norm(lerp, axis=-1, keepdims=True)
    return np.where(small, lerp, out)


def map_onto(out, clip, lengths, blend):
    """Map a clip so that its frames [0, B) sit on the output's last B frames (steps 3-4).
    Returns (mapped clip, seam cost, yaw phi_A - phi_B)."""
    pos_a = positions(out[:, -blend:], lengths)
    pos_b = positions(clip[:, :blend], lengths)
    yaw = facing(pos_a) - facing(pos_b)
    mapped = rigid_map(clip, yaw, anchor(pos_b), anchor(pos_a))
    return mapped, seam_cost(pos_a, positions(mapped[:, :blend], lengths)), yaw


def blend_onto(out, mapped, blend):
    """Cross-fade the output's last B frames into the mapped clip's first B, then append its
    frames [B, F). w = h((s+1)/(B+1)) never reaches 0 or 1, so both ends of the seam move a little."""
    w = smoothstep((np.arange(blend) + 1.0) / (blend + 1.0))[None, :, None, None]  # [1, B, 1, 1]
    a, c = out[:, -blend:], mapped[:, :blend]
    mixed = np.empty_like(a)
    mixed[:, :, :1] = (1 - w) * a[:, :, :1] + w * c[:, :, :1]
    mixed[:, :, 1:] = slerp(a[:, :, 1:], c[:, :, 1:], w)
    return np.concatenate([out[:, :-blend], mixed, mapped[:, blend:]], axis=1)


def join(out, candidates, lengths, blend):
    """Step 4: join the best-matching candidate (lowest cost, ties to the lower k) onto the output.
    Returns (joined motion, chosen k, costs per candidate, yaw of the chosen map)."""
    best, costs = None, []
    for k, clip in enumerate(candidates):
        mapped, cost, yaw = map_onto(out, clip, lengths, blend)
        costs.append(cost)
        if best is None or cost < best[1]:
            best = (k, cost, mapped, yaw)
    k, _, mapped, yaw = best
    return blend_onto(out, mapped, blend), k, costs, yaw


def in_place(m):
    """Step 5: every frame's horizontal roots minus (its frame anchor - frame 0's anchor)."""
    a = frame_anchors(m)
    shift = a - a[0]                              # (F, 2)
    out = m.copy()
    out[:, :, 0, 0] -= shift[None, :, 0]
    out[:, :, 0, 2] -= shift[None, :, 1]
    return out


def close_loop(ext, n, blend, theta):
    """Step 6: frames [B, N) of the extended motion (step 0's clip joined again at N - B), with the
    loop join's turn theta and drift D = anchor(N) - anchor(B) taken back gradually, so that the
    last frame leads into the first as frame N - 1 led into frame N."""
    theta = wrap_angle(theta)
    a = frame_anchors(ext)
    drift = a[n] - a[blend]
    out = ext[:, blend:n].copy()
    count = n - blend
    for k in range(count):
        f = k / count
        frame = rotate_y(out[:, k], -f * theta)   # directions; roots redone about the frame anchor
        ak = a[blend + k]
        root = out[:, k, 0].copy()
        root[:, 0] -= ak[0]
        root[:, 2] -= ak[1]
        root = rotate_y(root, -f * theta)
        root[:, 0] += ak[0] - f * drift[0]
        root[:, 2] += ak[1] - f * drift[1]
        frame[:, 0] = root
        out[:, k] = frame
    return out


def horizontal_speed(x):
    """|x[t+1] - x[t-1]| / 2 per frame on (F, 2) positions, one-sided at the ends."""
    v = np.empty(len(x))
    v[1:-1] = np.linalg.norm(x[2:] - x[:-2], axis=-1) / 2
    v[0] = np.linalg.norm(x[1] - x[0])
    v[-1] = np.linalg.norm(x[-1] - x[-2])
    return v


def contact_runs(ankle):
    """Step 7's contact runs [t0, t1] (inclusive, at least 4 frames) of one ankle's positions (F, 3)."""
    y, xz = ankle[:, 1], ankle[:, [0, 2]]
    contact = (y < y.min() + CONTACT_HEIGHT_M) & (horizontal_speed(xz) < CONTACT_STEP_M)
    runs, t = [], 0
    while t < len(contact):
        if contact[t]:
            t1 = t
            while t1 + 1 < len(contact) and contact[t1 + 1]:
                t1 += 1
            if t1 - t + 1 >= MIN_RUN:
                runs.append((t, t1))
            t = t1 + 1
        else:
            t += 1
    return runs


def contact_weights(ankle):
    """Per frame (weight, hold position (x, z)): 1 inside a run, h((4-k)/4) k = 1..3 frames
    outside it; where ramps overlap the larger weight wins, ties to the earlier run."""
    n = len(ankle)
    weight, hold = np.zeros(n), np.zeros((n, 2))
    for t0, t1 in contact_runs(ankle):
        target = ankle[t0:t1 + 1][:, [0, 2]].mean(axis=0)
        for t in range(max(0, t0 - RAMP), min(n, t1 + RAMP + 1)):
            k = t0 - t if t < t0 else (t - t1 if t > t1 else 0)
            w = 1.0 if k == 0 else smoothstep((RAMP + 1 - k) / (RAMP + 1))
            if w > weight[t]:
                weight[t], hold[t] = w, target
    return weight, hold


def two_bone_ik(hip, knee, target, l1, l2):
    """New (knee, ankle) positions: hip fixed, the ankle towards `target`, the knee bending in the
    plane of the original knee (step 7)."""
    v = target - hip
    dist = np.linalg.norm(v)
    d = min(max(dist, abs(l1 - l2) + 1e-6), l1 + l2 - 1e-6)
    e = v / dist
    cos_a = (l1 * l1 + d * d - l2 * l2) / (2 * l1 * d)
    sin_a = math.sqrt(max(0.0, 1.0 - cos_a * cos_a))
    pole = (knee - hip) - np.dot(knee - hip, e) * e
    size = np.linalg.norm(pole)
    new_knee = knee if size < 1e-9 else hip + l1 * (cos_a * e + sin_a * pole / size)
    return new_knee, hip + d * e


def foot_cleanup(m, lengths):
    """Step 7: while an ankle touches the floor, hold it at its mean position (ramped in and out
    over 3 frames) and re-solve hip-knee-ankle by two-bone IK; bone lengths stay exact."""
    out = m.copy()
    pos = positions(m, lengths)
    for p in range(m.shape[0]):
        for hip, knee, ankle in LEGS:
            weight, hold = contact_weights(pos[p, :, ankle])
            l1, l2 = float(lengths[knee]), float(lengths[ankle])
            for t in np.flatnonzero(weight > 0):
                w, x = weight[t], pos[p, t, ankle]
                target = np.array([(1 - w) * x[0] + w * hold[t, 0], x[1], (1 - w) * x[2] + w * hold[t, 1]])
                h = pos[p, t, hip]
                if np.linalg.norm(target - h) < 1e-12:
                    continue  # no direction to reach along: the frame stays as it was
                k_new, a_new = two_bone_ik(h, pos[p, t, knee], target, l1, l2)
                out[p, t, knee] = (k_new - h) / np.linalg.norm(k_new - h)
                out[p, t, ankle] = (a_new - k_new) / np.linalg.norm(a_new - k_new)
    return out


# --------------------------------------------------------------------------- composing

def assemble(clips, steps, options, lengths, frames):
    """The maths of a sequence, no model: clips[i] = (first seed, joints [batch, P, T, 25, 3]) of
    step i (batch 1 for a pinned seed or step 0, else K candidates); a step without frames uses
    T - tail of its clip. Returns (canonical motion
    [P, N, 25, 3] float64, per-step info, junction frames: where each blend starts in the output)."""
    opt = (options if isinstance(options, SequenceOptions) else SequenceOptions(**options)).check(frames)
    b = opt.blend
    lengths = np.asarray(lengths, dtype=np.float64)
    out, info, starts = None, [], []
    for i, (step, (seed0, batch)) in enumerate(zip(steps, clips)):
        count = frames - opt.tail if step.frames is None else step.frames
        _check_frames(count, frames, b, f"step {i + 1}")
        candidates = [decompose(c[:, :count]) for c in batch]
        if i == 0:   # the first clip is used as generated
            out, k, costs, start = candidates[0], 0, [None], 0
            first = candidates[0]
        else:
            start = out.shape[1] - b
            out, k, costs, _ = join(out, candidates, lengths, b)
        starts.append(start)
        info.append({"class_id": int(step.class_id), "seed": int((seed0 + k) % U32), "frames": int(count),
                     "pinned": step.seed is not None, "candidates": len(candidates),
                     "cost": costs[k], "cost0": costs[0]})
    n = out.shape[1]
    theta = None
    if opt.loop:  # step 0's chosen clip once more, no search
        out, _, _, theta = join(out, [first], lengths, b)
    if opt.in_place:
        out = in_place(out)
    if opt.loop:
        out = close_loop(out, n, b, theta)
        starts = [0] + [s - b for s in starts[1:]]
    if opt.foot_cleanup:
        out = foot_cleanup(out, lengths)
    for s, start in zip(info, starts):
        s["start"] = int(start)
    junctions = starts[1:] + ([n - 2 * b] if opt.loop else [])
    return out, info, junctions


def run_clips(sampler, steps, options):
    """The model runs: one clip per pinned step (and for step 0 unpinned, seed S), one batch of K
    candidates with seeds S + 16 i + k for an unpinned later step."""
    opt = options
    out = []
    for i, step in enumerate(steps):
        if step.seed is not None:
            seed, batch = int(step.seed), 1
        elif i == 0:
            seed, batch = int(opt.seed), 1
        else:
            seed, batch = (int(opt.seed) + 16 * i) % U32, int(opt.candidates)
        noise = seeded_noise(seed, batch, sampler.latent_size, sampler.frames)
        out.append((seed, sampler(np.full(batch, step.class_id, dtype=np.int64), noise)))
    return out


def compose(sampler, steps, options=None):
    """Compose a sequence. Returns {joints float32 [P, N, 25, 3], steps: [{class_id, action, seed,
    frames, pinned, candidates, cost, cost0, start}], junctions, options}. `cost` is the seam cost
    of the chosen clip and `cost0` that of candidate 0 (None for step 0); `start` is the step's
    first output frame (where its blend begins)."""
    opt = (options or SequenceOptions()).check(sampler.frames)
    if not steps:
        raise ValueError("the sequence is empty: give at least one step")
    for i, s in enumerate(steps):
        if not 0 <= int(s.class_id) < sampler.num_classes:
            raise ValueError(f"step {i + 1}: class {s.class_id} is not in [0, {sampler.num_classes - 1}]")
        if s.seed is not None and not 0 <= int(s.seed) < U32:
            raise ValueError(f"step {i + 1}: seed {s.seed} must be in [0, 4294967295]")
        if s.frames is not None:
            _check_frames(int(s.frames), sampler.frames, opt.blend, f"step {i + 1}")
    lengths = np.asarray(sampler.meta["limb_lengths"], dtype=np.float64)
    motion, info, junctions = assemble(run_clips(sampler, steps, opt), steps, opt, lengths, sampler.frames)
    for s in info:
        s["action"] = sampler.class_names[s["class_id"]]
    return {"joints": positions(motion, lengths).astype(np.float32), "steps": info, "junctions": junctions,
            "options": asdict(opt)}


# --------------------------------------------------------------------------- measuring seams

def frame_facing(joints):
    """Per-frame facing yaw (F,) of person 0 from joints [P, F, 25, 3]."""
    p = joints[0]
    c = (p[:, HIP_L] - p[:, HIP_R]) + (p[:, SHOULDER_L] - p[:, SHOULDER_R])
    return np.arctan2(-c[:, 2], c[:, 0])


def window_peaks(joints, frames, fps):
    """Peaks over the given consecutive frame indices (may wrap, for a loop) of joints [P, N, 25, 3]:
    joint speed (m/s) and acceleration (m/s^2), max over joints and persons; root horizontal speed
    (m/s); facing turn rate (deg/s)."""
    x = np.asarray(joints, dtype=np.float64)[:, frames]
    vel = np.diff(x, axis=1)
    acc = np.diff(x, n=2, axis=1)
    yaw = np.diff(np.unwrap(frame_facing(x)))
    return {"speed": float(np.linalg.norm(vel, axis=-1).max() * fps),
            "accel": float(np.linalg.norm(acc, axis=-1).max() * fps * fps),
            "root": float(np.linalg.norm(vel[:, :, 0][..., [0, 2]], axis=-1).max() * fps),
            "turn": float(np.degrees(np.abs(yaw)).max() * fps)}


def seam_report(joints, junctions, blend, fps=30, loop=False, margin=3):
    """Per junction, the peaks (window_peaks) over the blend frames and `margin` frames on either
    side: window [j - margin, j + B + margin). For a loop the motion wraps (the last junction's
    window runs into frame 0)."""
    n = joints.shape[1]
    report = []
    for j in junctions:
        idx = np.arange(j - margin, j + blend + margin)
        idx = idx % n if loop else idx[(idx >= 0) & (idx < n)]
        report.append({"frame": int(j), **window_peaks(joints, idx, fps)})
    return report


def bone_length_error(joints, lengths):
    """Largest |bone length - L| over the motion (m)."""
    j = np.asarray(joints, dtype=np.float64)
    bones = np.linalg.norm(j[..., 1:, :] - j[..., PARENTS[1:], :], axis=-1)
    return float(np.abs(bones - np.asarray(lengths, dtype=np.float64)[1:]).max())


def foot_skating(joints, fps=30):
    """(mean horizontal ankle speed in m/s over contact frames (step 7's detection, runs >= 4
    frames), contact frames). Speeds are |x[t+1] - x[t-1]| / 2 per frame, times fps."""
    j = np.asarray(joints, dtype=np.float64)
    speeds = []
    for p in range(j.shape[0]):
        for a in ANKLES:
            v = horizontal_speed(j[p, :, a][:, [0, 2]])
            for t0, t1 in contact_runs(j[p, :, a]):
                speeds.append(v[t0:t1 + 1])
    if not speeds:
        return float("nan"), 0
    speeds = np.concatenate(speeds)
    return float(speeds.mean() * fps), int(len(speeds))
