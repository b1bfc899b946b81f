"""NTU RGB+D 120 `.skeleton` files -> canonical ActFormer motion (the paper's preprocessing).

Users bring their own licensed copy of the skeletons (nturgbd_skeletons_s001_to_s017.zip and
nturgbd_skeletons_s018_to_s032.zip); nothing of the data set ships with this project.

File format (text, one record per line, whitespace separated):
    <frame count>
    per frame:  <body count>
      per body: bodyID clippedEdges handLeftConfidence handLeftState handRightConfidence
                handRightState isRestricted leanX leanY trackingState          (10 values)
                <joint count>                                                 (always 25)
                25 x: x y z depthX depthY colorX colorY orientW orientX orientY orientZ
                      trackingState                                           (12 values)
Kinect v2 camera space: metres, x to the right, y up, z depth. The y-up convention is kept as is.
Only bodyID and the joint xyz are used. The parser is strict (`NTUFormatError`, "file:line: ..."):
every value must be a number and the xyz must be finite; NaN/inf are tolerated in the unused
columns (the Kinect SDK writes -inf for projections it cannot map).

Preprocessing (`preprocess_sample`), in order:
1. Body selection: keep the 1 (or 2) bodies tracked longest (most frames present; ties broken by
   the larger motion energy = summed per-coordinate variance over the frames present, then by
   first appearance; energies equal to 1e-12 m^2 tie). A body whose 25 joints are all exactly 0
   counts as absent in that frame.
2. Trim leading/trailing frames where none of the kept bodies is present.
3. Fill frames where a kept body is missing: linear interpolation between present frames, the
   first/last present frame held at the ends.
4. A two-person sample with a single body: `missing_person="drop"` (default) skips it; "duplicate"
   pads the second person with a copy of the first and flags the take (`padded_persons`).
   Zeros are never used (they are no valid pose and give degenerate unit vectors).
5. Gaussian smoothing of joint positions along time, sigma 3 frames (mode "nearest").
6. Canonical form per person (`skeleton.to_canonical`: root position + unit limb vectors), then
   one shift for all persons: the mean root position over frames and persons is subtracted in
   x and z, and y is shifted so the feet are on y = 0 (5th percentile over frames of the lowest
   foot joint) -- the convention of the data set file (actformer.data.format) and of the model
   output ("feet near y=0"). `canonicalize(..., floor=False)` centres y on the mean root instead.

Labels: the 26 two-person actions A050-A060, A106-A120 map to 0..25 in that order; the other 94
actions map to 0..93 in ascending order. Split: the standard NTU-120 cross-subject protocol.
"""
import hashlib
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ... import skeleton as sk
from ..format import Take, common_meta, write_dataset

log = logging.getLogger(__name__)

NUM_JOINTS = sk.NUM_JOINTS
FPS = 30
BODY_INFO_VALUES = 10
JOINT_VALUES = 12

# --------------------------------------------------------------------------------------------
# Class tables
# --------------------------------------------------------------------------------------------
# The official NTU RGB+D 120 action names, A001..A120 (ASCII apostrophes).
NTU120_CLASS_NAMES = [
    "drink water", "eat meal/snack", "brushing teeth", "brushing hair", "drop", "pickup",
    "throw", "sitting down", "standing up (from sitting position)", "clapping", "reading",
    "writing", "tear up paper", "wear jacket", "take off jacket", "wear a shoe",
    "take off a shoe", "wear on glasses", "take off glasses", "put on a hat/cap",
    "take off a hat/cap", "cheer up", "hand waving", "kicking something", "reach into pocket",
    "hopping (one foot jumping)", "jump up", "make a phone call/answer phone",
    "playing with phone/tablet", "typing on a keyboard", "pointing to something with finger",
    "taking a selfie", "check time (from watch)", "rub two hands together", "nod head/bow",
    "shake head", "wipe face", "salute", "put the palms together",
    "cross hands in front (say stop)", "sneeze/cough", "staggering", "falling",
    "touch head (headache)", "touch chest (stomachache/heart pain)", "touch back (backache)",
    "touch neck (neckache)", "nausea or vomiting condition",
    "use a fan (with hand or paper)/feeling warm",
    # A050..A060: two-person interactions
    "punching/slapping other person", "kicking other person", "pushing other person",
    "pat on back of other person", "point finger at the other person", "hugging other person",
    "giving something to other person", "touch other person's pocket", "handshaking",
    "walking towards each other", "walking apart from each other",
    # A061..A105
    "put on headphone", "take off headphone", "shoot at the basket", "bounce ball",
    "tennis bat swing", "juggling table tennis balls", "hush (quite)", "flick hair", "thumb up",
    "thumb down", "make ok sign", "make victory sign", "staple book", "counting money",
    "cutting nails", "cutting paper (using scissors)", "snapping fingers", "open bottle",
    "sniff (smell)", "squat down", "toss a coin", "fold paper", "ball up paper",
    "play magic cube", "apply cream on face", "apply cream on hand back", "put on bag",
    "take off bag", "put something into a bag", "take something out of a bag", "open a box",
    "move heavy objects", "shake fist", "throw up cap/hat", "hands up (both hands)",
    "cross arms", "arm circles", "arm swings", "running on the spot",
    "butt kicks (kick backward)", "cross toe touch", "side kick", "yawn", "stretch oneself",
    "blow nose",
    # A106..A120: two-person interactions
    "hit other person with something", "wield knife towards other person",
    "knock over other person (hit with body)", "grab other person's stuff",
    "shoot at other person with a gun", "step on foot", "high-five", "cheers and drink",
    "carry something with other person", "take a photo of other person",
    "follow other person", "whisper in other person's ear",
    "exchange things with other person", "support somebody with hand",
    "finger-guessing game (playing rock-paper-scissors)",
]
assert len(NTU120_CLASS_NAMES) == 120

TWO_PERSON_ACTIONS = list(range(50, 61)) + list(range(106, 121))  # 26 actions, label order
ONE_PERSON_ACTIONS = [a for a in range(1, 121) if a not in TWO_PERSON_ACTIONS]  # 94 actions
assert len(TWO_PERSON_ACTIONS) == 26 and len(ONE_PERSON_ACTIONS) == 94

NTU2P_CLASS_NAMES = [NTU120_CLASS_NAMES[a - 1] for a in TWO_PERSON_ACTIONS]
NTU1P_CLASS_NAMES = [NTU120_CLASS_NAMES[a - 1] for a in ONE_PERSON_ACTIONS]
_LABEL_OF = {1: {a: i for i, a in enumerate(ONE_PERSON_ACTIONS)},
             2: {a: i for i, a in enumerate(TWO_PERSON_ACTIONS)}}

# Standard NTU RGB+D 120 cross-subject protocol: performers used for training.
XSUB_TRAIN_SUBJECTS = frozenset([
    1, 2, 4, 5, 8, 9, 13, 14, 15, 16, 17, 18, 19, 25, 27, 28, 31, 34, 35, 38, 45, 46, 47, 49,
    50, 52, 53, 54, 55, 56, 57, 58, 59, 70, 74, 78, 80, 81, 82, 83, 84, 85, 86, 89, 91, 92, 93,
    94, 95, 97, 98, 100, 103,
])

LICENCE = ("NTU RGB+D 120 Release Agreement (ROSE Lab, Nanyang Technological University): "
           "non-commercial academic research use only; the data may not be redistributed. "
           "Obtain your own copy from https://rose1.ntu.edu.sg/dataset/actionRecognition/.")
ATTRIBUTION = ("J. Liu, A. Shahroudy, M. Perez, G. Wang, L.-Y. Duan, A. C. Kot, \"NTU RGB+D 120: "
               "A Large-Scale Benchmark for 3D Human Activity Understanding\", IEEE TPAMI 2020; "
               "A. Shahroudy, J. Liu, T.-T. Ng, G. Wang, \"NTU RGB+D: A Large Scale Dataset for "
               "3D Human Activity Analysis\", CVPR 2016. ROSE Lab, NTU Singapore.")

MISSING_LIST_GLOB = "*samples_with_missing_skeletons*.txt"

_NAME_RE = re.compile(r"S(\d{3})C(\d{3})P(\d{3})R(\d{3})A(\d{3})")


@dataclass(frozen=True)
class SampleName:
    setup: int
    camera: int
    performer: int
    replication: int
    action: int  # 1..120


def parse_sample_name(name):
    """'S001C001P001R001A050[.skeleton]' (a path is fine) -> SampleName. ValueError if malformed."""
    stem = Path(str(name)).name
    if stem.endswith(".skeleton"):
        stem = stem[: -len(".skeleton")]
    m = _NAME_RE.fullmatch(stem)
    if not m:
        raise ValueError(f"not an NTU sample name (SsssCcccPpppRrrrAaaa): {name!r}")
    s = SampleName(*(int(g) for g in m.groups()))
    if not 1 <= s.action <= 120:
        raise ValueError(f"action A{s.action:03d} outside 1..120: {name!r}")
    return s


def is_two_person(action):
    return action in _LABEL_OF[2]


def label_for_action(action, persons):
    """NTU action number (1..120) -> class index in the 1-person (94) or 2-person (26) set,
    or None when the action belongs to the other set."""
    if persons not in (1, 2):
        raise ValueError(f"persons must be 1 or 2, not {persons!r}")
    return _LABEL_OF[persons].get(int(action))


def class_names(persons):
    if persons not in (1, 2):
        raise ValueError(f"persons must be 1 or 2, not {persons!r}")
    return list(NTU1P_CLASS_NAMES if persons == 1 else NTU2P_CLASS_NAMES)


def split_for_performer(performer):
    return "train" if int(performer) in XSUB_TRAIN_SUBJECTS else "test"


# --------------------------------------------------------------------------------------------
# Parsing
# --------------------------------------------------------------------------------------------
class NTUFormatError(ValueError):
    """A malformed .skeleton file; the message starts with "file:line:"."""

    def __init__(self, path, line, message):
        self.path, self.line, self.reason = str(path), int(line), message
        super().__init__(f"{self.path}:{self.line}: {message}")

    def __reduce__(self):  # picklable across worker processes
        return type(self), (self.path, self.line, self.reason)


@dataclass
class Body:
    body_id: str
    joints: np.ndarray  # (25, 3) float64 xyz in metres (Kinect camera space, y up)


@dataclass
class Skeleton:
    path: str
    frames: list  # per frame: list of Body

    @property
    def num_frames(self):
        return len(self.frames)


def parse_skeleton(path):
    """Parse one NTU .skeleton file strictly. Raises NTUFormatError (a ValueError) naming the
    file and line for: truncation, a joint count other than 25, a wrong number of values on a
    line, non-numeric values, NaN/inf joint coordinates, trailing garbage, undecodable bytes."""
    path = str(path)
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise NTUFormatError(path, 0, f"cannot read: {e}") from e
    return parse_skeleton_bytes(data, path)


def parse_skeleton_bytes(data, path="<bytes>"):
    """parse_skeleton on the file's bytes (or text); `path` names it in errors."""
    if isinstance(data, str):
        text = data
    else:
        try:
            text = bytes(data).decode("ascii")
        except UnicodeDecodeError as e:
            line = bytes(data)[: e.start].count(b"\n") + 1
            raise NTUFormatError(path, line, f"non-ASCII byte 0x{data[e.start]:02x}") from None
    lines = text.split("\n")
    n_lines = len(lines)
    pos = 0  # index of the next line to read

    def err(idx, msg):
        return NTUFormatError(path, idx + 1, msg)

    def next_tokens(what):
        nonlocal pos
        if pos >= n_lines or (pos == n_lines - 1 and not lines[pos].strip()):
            raise err(min(pos, n_lines - 1), f"unexpected end of file: expected {what}")
        toks = lines[pos].split()
        pos += 1
        return toks

    def read_count(what):
        toks = next_tokens(what)
        if len(toks) != 1:
            raise err(pos - 1, f"expected 1 value ({what}), found {len(toks)}")
        try:
            v = int(toks[0])
        except ValueError:
            raise err(pos - 1, f"{what} is not an integer: {toks[0][:40]!r}") from None
        if v < 0:
            raise err(pos - 1, f"{what} is negative: {v}")
        return v

    n_frames = read_count("frame count")
    frames = []
    joint_tokens = []   # flat list of all joint tokens, 12 per joint line
    joint_first_line = []  # per body: index of its first joint line
    bodies_flat = []
    for _ in range(n_frames):
        n_bodies = read_count("body count")
        frame = []
        for _ in range(n_bodies):
            info = next_tokens("body info line (10 values)")
            if len(info) != BODY_INFO_VALUES:
                raise err(pos - 1, f"body info line: expected {BODY_INFO_VALUES} values, "
                                   f"found {len(info)}")
            if not _is_int(info[0]):
                raise err(pos - 1, f"body info line: bodyID is not an integer: {info[0][:40]!r}")
            for t in info[1:]:
                if not _is_number(t):
                    raise err(pos - 1, f"body info line: non-numeric value {t[:40]!r}")
            n_joints = read_count("joint count")
            if n_joints != NUM_JOINTS:
                raise err(pos - 1, f"joint count is {n_joints}, expected {NUM_JOINTS}")
            if pos + NUM_JOINTS > n_lines:
                raise err(n_lines - 1, f"unexpected end of file: expected {NUM_JOINTS} joint lines")
            start = pos
            for k in range(NUM_JOINTS):
                toks = lines[start + k].split()
                if len(toks) != JOINT_VALUES:
                    if not toks and start + k == n_lines - 1:
                        raise err(start + k, "unexpected end of file: expected a joint line")
                    raise err(start + k, f"joint line: expected {JOINT_VALUES} values, "
                                         f"found {len(toks)}")
                joint_tokens += toks
            pos = start + NUM_JOINTS
            body = Body(info[0], None)
            frame.append(body)
            bodies_flat.append(body)
            joint_first_line.append(start)
        frames.append(frame)
    for k in range(pos, n_lines):
        if lines[k].strip():
            raise err(k, "unexpected data after the last frame")

    values = _to_float(joint_tokens, joint_first_line, path)
    values = values.reshape(len(bodies_flat), NUM_JOINTS, JOINT_VALUES)
    xyz = values[:, :, :3]
    bad = ~np.isfinite(xyz)
    if bad.any():
        b, j, _ = np.argwhere(bad)[0]
        raise err(joint_first_line[b] + j, "joint coordinate is NaN or infinite")
    for b, body in enumerate(bodies_flat):
        body.joints = np.array(xyz[b])
    return Skeleton(path, frames)


def _is_int(tok):
    try:
        int(tok)
        return True
    except ValueError:
        return False


def _is_number(tok):
    try:
        float(tok)
        return True
    except ValueError:
        return False


def _to_float(tokens, first_lines, path):
    """Bulk-convert joint tokens; on failure find the offending token's line."""
    if not tokens:
        return np.zeros((0,), np.float64)
    try:
        return np.array(tokens, dtype=np.float64)
    except (ValueError, OverflowError):
        pass
    out = np.empty(len(tokens), np.float64)
    for i, t in enumerate(tokens):
        try:
            out[i] = float(t)
        except (ValueError, OverflowError):
            body, rest = divmod(i, NUM_JOINTS * JOINT_VALUES)
            line = first_lines[body] + rest // JOINT_VALUES
            raise NTUFormatError(path, line + 1, f"joint line: non-numeric value {t[:40]!r}") from None
    return out


def read_missing_list(path):
    """The official missing-skeleton list (NTU_RGBD120_samples_with_missing_skeletons.txt): one
    sample name per line. Blank lines and '#' comments are skipped, a '.skeleton' suffix is
    dropped; other lines that are no sample name are ignored with a warning. Returns a set."""
    names = set()
    with open(path, encoding="utf-8", errors="replace") as f:
        for i, line in enumerate(f, 1):
            s = line.split("#", 1)[0].strip()
            if not s:
                continue
            if s.endswith(".skeleton"):
                s = s[: -len(".skeleton")]
            if _NAME_RE.fullmatch(s):
                names.add(s)
            else:
                log.warning("%s:%d: not a sample name, ignored: %r", path, i, s[:60])
    return names


# --------------------------------------------------------------------------------------------
# Preprocessing
# --------------------------------------------------------------------------------------------
@dataclass
class Track:
    body_id: str
    joints: np.ndarray   # (F, 25, 3), NaN where absent
    present: np.ndarray  # (F,) bool

    @property
    def frames_present(self):
        return int(self.present.sum())

    @property
    def energy(self):
        """Motion energy: summed per-coordinate variance over the frames present."""
        if self.frames_present == 0:
            return 0.0
        return float(self.joints[self.present].var(axis=0).sum())


def body_tracks(skel):
    """All bodies of a Skeleton as Tracks over its frames, in order of first appearance. A
    repeated bodyID within one frame keeps its first entry; all-zero joints count as absent."""
    F = skel.num_frames
    tracks = {}
    for t, frame in enumerate(skel.frames):
        for body in frame:
            tr = tracks.get(body.body_id)
            if tr is None:
                tr = tracks[body.body_id] = Track(
                    body.body_id, np.full((F, NUM_JOINTS, 3), np.nan), np.zeros(F, bool))
            if tr.present[t] or not body.joints.any():
                continue
            tr.joints[t] = body.joints
            tr.present[t] = True
    return [tr for tr in tracks.values() if tr.frames_present > 0]


def select_bodies(skel, count):
    """The `count` bodies tracked longest: most frames present, then larger motion energy, then
    first appearance. May return fewer when the file has fewer bodies."""
    tracks = body_tracks(skel)
    order = sorted(range(len(tracks)),
                   key=lambda i: (-tracks[i].frames_present, -round(tracks[i].energy, 12), i))
    return [tracks[i] for i in order[:count]]


def fill_missing(joints, present):
    """(F, 25, 3) joints, (F,) present -> filled copy: linear interpolation between present
    frames, the first/last present frame held at the ends."""
    joints = np.asarray(joints, np.float64)
    present = np.asarray(present, bool)
    if not present.any():
        raise ValueError("no frame present")
    if present.all():
        return joints.copy()
    F = joints.shape[0]
    t = np.arange(F)
    tp = t[present]
    flat = joints[present].reshape(len(tp), -1)
    out = np.empty((F, flat.shape[1]))
    for c in range(flat.shape[1]):
        out[:, c] = np.interp(t, tp, flat[:, c])  # np.interp holds the end values
    return out.reshape(joints.shape)


def smooth(x, sigma=3.0, axis=0):
    """Gaussian smoothing along time (scipy gaussian_filter1d, mode 'nearest'). sigma 0/None:
    a copy."""
    x = np.asarray(x, np.float64)
    if not sigma or x.shape[axis] < 2:
        return x.copy()
    from scipy.ndimage import gaussian_filter1d
    return gaussian_filter1d(x, float(sigma), axis=axis, mode="nearest")


def floor_height(positions, q=5.0):
    """Floor height of a sample (P, F, 25, 3): the q-th percentile over frames of the lowest foot
    joint (the rule of actformer.data.mapping.floor_shift, so all data sets agree)."""
    lowest = np.asarray(positions)[..., sk.FOOT_JOINTS, 1].min(axis=(0, 2))
    return float(np.percentile(lowest, q))


def canonicalize(positions, floor=True):
    """Joint positions (P, F, 25, 3) -> canonical (P, F, 25, 3) float64: per person root + unit
    limb vectors. One shift for all persons keeps their relative placement: the roots are centred
    on their mean over frames and persons in x and z, and y is shifted so the feet are on y = 0
    (`floor_height`), the convention of the data set file (actformer.data.format). floor=False
    centres y on the mean root height too."""
    can = sk.to_canonical(positions)
    shift = can[..., 0, :].reshape(-1, 3).mean(axis=0)
    if floor:
        shift[1] = floor_height(positions)
    can[..., 0, :] -= shift
    return can


@dataclass
class Sample:
    positions: np.ndarray  # (P, F, 25, 3) float64 smoothed joint positions (camera space)
    motion: np.ndarray     # (P, F, 25, 3) float32 canonical, roots centred in x, z, feet y = 0
    padded_persons: int    # persons filled by duplication (0 normally)


def preprocess_sample(skel, persons, sigma=3.0, missing_person="drop", floor=True):
    """Skeleton -> Sample, or None when no body is present or (2 persons, missing_person="drop")
    only one is."""
    if missing_person not in ("drop", "duplicate"):
        raise ValueError(f"missing_person must be 'drop' or 'duplicate', not {missing_person!r}")
    tracks = select_bodies(skel, persons)
    if not tracks or (len(tracks) < persons and missing_person == "drop"):
        return None
    any_present = np.any([tr.present for tr in tracks], axis=0)
    idx = np.flatnonzero(any_present)
    lo, hi = idx[0], idx[-1] + 1
    pos = [fill_missing(tr.joints[lo:hi], tr.present[lo:hi]) for tr in tracks]
    padded = persons - len(pos)
    pos += [pos[0].copy() for _ in range(padded)]
    pos = smooth(np.stack(pos), sigma, axis=1)
    return Sample(pos, canonicalize(pos, floor).astype(np.float32), padded)


# --------------------------------------------------------------------------------------------
# Data set
# --------------------------------------------------------------------------------------------
def _process_file(args):
    path, persons, sigma, missing_person = args
    with open(path, "rb") as f:
        data = f.read()
    sha = hashlib.sha256(data).hexdigest()
    sample = preprocess_sample(parse_skeleton_bytes(data, path), persons, sigma, missing_person)
    return path, sha, sample


def _find_files(src_dir):
    files, seen = [], {}
    for p in sorted(Path(src_dir).rglob("*.skeleton"), key=lambda q: (q.name, str(q))):
        if p.name in seen:
            log.warning("duplicate sample %s (also %s), ignored", p, seen[p.name])
            continue
        seen[p.name] = p
        files.append(p)
    return files


def build_ntu_dataset(src_dir, out_path=None, persons=2, missing_list=None, sigma=3.0,
                      missing_person="drop", workers=1, on_error="raise", progress=True):
    """Process every NTU .skeleton under src_dir (recursively) into a data set description.

    persons 1: the 94 single-person actions; persons 2: the 26 two-person ones. Samples named in
    a missing-skeleton list are skipped: `missing_list` (a path or a list of paths) and any
    `*samples_with_missing_skeletons*.txt` in src_dir. on_error "raise" (default) stops at the
    first malformed file, "skip" logs it and goes on. Returns a plain dict
    {name, persons, fps, class_names, takes [{name, label, split, motion (P, F, 25, 3) float32}],
    limb_lengths (25,) float32, sources [{file, sha256}], licence, attribution, stats {files,
    missing_listed, dropped, malformed, padded, sigma}}; a padded take also has
    padded_persons. When out_path is given the data set file is written there (`write_spec`).
    workers > 1 parses in that many processes."""
    if persons not in (1, 2):
        raise ValueError(f"persons must be 1 or 2, not {persons!r}")
    if on_error not in ("raise", "skip"):
        raise ValueError(f"on_error must be 'raise' or 'skip', not {on_error!r}")
    src_dir = Path(src_dir)
    if not src_dir.is_dir():
        raise FileNotFoundError(f"not a directory: {src_dir}")
    lists = sorted(src_dir.glob(MISSING_LIST_GLOB))
    if missing_list is not None:
        lists += [Path(missing_list)] if isinstance(missing_list, (str, os.PathLike)) \
            else [Path(p) for p in missing_list]
    missing = set()
    for p in lists:
        missing |= read_missing_list(p)

    jobs, skipped_missing = [], 0
    for p in _find_files(src_dir):
        s = parse_sample_name(p.name)  # a .skeleton file with another name is an error
        if label_for_action(s.action, persons) is None:
            continue
        if p.name[: -len(".skeleton")] in missing:
            skipped_missing += 1
            continue
        jobs.append((str(p), persons, sigma, missing_person))
    if not jobs:
        raise FileNotFoundError(f"no NTU {persons}-person .skeleton files in {src_dir}")

    from tqdm import tqdm
    bar = dict(total=len(jobs), desc=f"NTU-120 {persons}P", unit="file", disable=not progress)
    takes, sources = [], []
    len_sum, len_count = np.zeros(NUM_JOINTS), 0
    dropped, failed = [], []

    def consume(results):
        nonlocal len_sum, len_count
        for path, sha, sample in results:
            name = Path(path).name[: -len(".skeleton")]
            sources.append({"file": Path(path).name, "sha256": sha})
            if sample is None:
                dropped.append(name)
                continue
            s = parse_sample_name(name)
            real = sample.positions[: persons - sample.padded_persons]
            lengths = sk.limb_lengths(real).reshape(-1, NUM_JOINTS)
            len_sum += lengths.sum(axis=0)
            len_count += lengths.shape[0]
            take = {"name": name, "label": label_for_action(s.action, persons),
                    "split": split_for_performer(s.performer), "motion": sample.motion}
            if sample.padded_persons:
                take["padded_persons"] = sample.padded_persons
            takes.append(take)

    def results_iter(it):
        for r in tqdm(it, **bar):
            if isinstance(r, NTUFormatError):
                if on_error == "raise":
                    raise r
                log.warning("skipped malformed file: %s", r)
                failed.append(r.path)
                continue
            yield r

    if workers and workers > 1:
        import multiprocessing as mp
        with mp.get_context("spawn").Pool(workers) as pool:
            consume(results_iter(pool.imap(_guarded_process, jobs, chunksize=8)))
    else:
        consume(results_iter(map(_guarded_process, jobs)))

    if not takes:
        raise ValueError(f"no usable {persons}-person sample in {src_dir}")
    log.info("NTU-120 %dP: %d takes; skipped %d (missing list), %d (%s), %d malformed",
             persons, len(takes), skipped_missing, len(dropped),
             "single body" if persons == 2 else "no body", len(failed))
    limb = (len_sum / max(len_count, 1)).astype(np.float32)
    limb[0] = 0.0
    stats = {"files": len(sources), "missing_listed": skipped_missing, "dropped": len(dropped),
             "malformed": len(failed), "padded": sum(1 for t in takes if "padded_persons" in t),
             "sigma": sigma}
    spec = {
        "name": f"ntu120-{persons}p",
        "persons": persons,
        "fps": FPS,
        "class_names": class_names(persons),
        "takes": takes,
        "limb_lengths": limb,
        "sources": sources,
        "licence": LICENCE,
        "attribution": ATTRIBUTION,
        "stats": stats,
    }
    if out_path is not None:
        write_spec(spec, out_path)
    return spec


def _guarded_process(job):
    try:
        return _process_file(job)
    except NTUFormatError as e:
        return e


def spec_meta(spec):
    """The data set file's meta JSON object (actformer.data.format) for a build_ntu_dataset dict."""
    persons, st = spec["persons"], spec["stats"]
    actions = TWO_PERSON_ACTIONS if persons == 2 else ONE_PERSON_ACTIONS
    meta = common_meta(spec["name"], persons)
    meta.update({
        "build_command": f"python -m actformer.data build {spec['name']} "
                         f"--src <folder with the NTU .skeleton files> --out datasets/{spec['name']}.npz",
        "classes": [{"index": i, "name": f"A{a:03d}", "label": n}
                    for i, (a, n) in enumerate(zip(actions, spec["class_names"]))],
        "extra_takes": [],
        "split_rule": "NTU RGB+D 120 cross-subject: performers "
                      + ", ".join(str(p) for p in sorted(XSUB_TRAIN_SUBJECTS))
                      + " -> train, all others -> test",
        "sources": [{"path": s["file"], "sha256": s["sha256"]} for s in spec["sources"]],
        "source_notes": (
            f"NTU RGB+D 120 .skeleton files (Kinect v2, 30 fps, metres, y up): {st['files']} read, "
            f"{st['missing_listed']} skipped by the missing-skeleton list, {st['dropped']} dropped "
            f"({'fewer than 2 bodies' if persons == 2 else 'no body'}), {st['malformed']} malformed "
            f"skipped, {st['padded']} with a padded (duplicated) second person. Kept the {persons} "
            f"longest-tracked bodies (ties: motion energy), gaps interpolated linearly (ends held), "
            f"Gaussian smoothing sigma {st['sigma']} frames along time."),
        "licence": spec["licence"],
        "attribution": spec["attribution"],
    })
    return meta


def write_spec(spec, out_path):
    """Write a build_ntu_dataset dict as the data set file (actformer.data.format.write_dataset:
    deterministic .npz, temp file + os.replace)."""
    info_padded = "; second person padded with a copy of the first (only one body tracked)"
    takes = []
    for t in spec["takes"]:
        n = parse_sample_name(t["name"])
        info = (f"NTU-120 setup {n.setup}, camera {n.camera}, performer {n.performer}, "
                f"replication {n.replication}, action A{n.action:03d}"
                + (info_padded if t.get("padded_persons") else ""))
        takes.append(Take(t["name"], int(t["label"]), t["split"], t["motion"], "", info))
    # write_dataset takes the mean limb lengths over the frames of the joints it is given: one
    # straight chain of unit vectors scaled by our (already averaged) lengths reproduces them.
    chain = np.zeros((1, 1, NUM_JOINTS, 3))
    chain[..., 1:, 1] = 1.0
    joints = sk.fk(chain, np.asarray(spec["limb_lengths"], np.float64))
    write_dataset(out_path, takes, spec_meta(spec), [joints])
    return out_path
