"""A small, strict BVH reader with vectorised forward kinematics.

Format notes (the parts that vary between exporters):
* CHANNELS may list position and rotation channels in any order, on any joint. Position channels
  *replace* the matching OFFSET component (the Blender reading; the Bandai-Namco files carry the
  bone offset in every joint's position channels, so adding would double it).
* Rotations are intrinsic in the listed order: R = R_c1 @ R_c2 @ R_c3, and a joint's world
  transform is parent_world @ [R | t]. Angles are degrees.
* "End Site" blocks become joints with no channels, named "<parent>_End" (so mappings can use them).
* Lines may end in CRLF; .bvh.gz is read transparently.
Every problem raises BVHError (a ValueError) whose message starts with "file:line:".
"""
import gzip
import math
import zlib
from dataclasses import dataclass, field

import numpy as np


class BVHError(ValueError):
    pass


@dataclass
class BVH:
    names: list            # joint names, parents before children (End Sites included)
    parents: list          # parent index per joint, -1 for the root(s)
    offsets: np.ndarray    # (J, 3) rest offsets from the parent, in file units
    channels: list         # per joint: list of channel names, e.g. ["Zrotation", "Xrotation", ...]
    frame_time: float      # seconds per frame
    motion: np.ndarray     # (F, C) float64, all channel values in file order
    path: str = "<string>"
    channel_index: list = field(default_factory=list)  # per joint: column of its first channel
    is_end: list = field(default_factory=list)          # per joint: True for End Sites

    @property
    def num_frames(self):
        return self.motion.shape[0]

    @property
    def fps(self):
        return 1.0 / self.frame_time

    def index(self, name):
        return self.names.index(name)


def read_bvh(path):
    """Parse a .bvh or .bvh.gz file."""
    path = str(path)
    try:
        if path.endswith(".gz"):
            with gzip.open(path, "rb") as f:
                raw = f.read()
        else:
            with open(path, "rb") as f:
                raw = f.read()
    except (OSError, EOFError, zlib.error) as e:  # missing file, corrupt gzip (BadGzipFile is an OSError)
        raise BVHError(f"{path}:0: cannot read: {e}") from e
    return parse_bvh(raw.decode("utf-8", errors="replace"), path)


_AXES = {"X": 0, "Y": 1, "Z": 2}
_CHANNELS = {f"{a}{kind}" for a in "XYZ" for kind in ("position", "rotation")}


def parse_bvh(text, path="<string>"):
    """Parse BVH text. `path` is only used in error messages."""
    lines = text.splitlines()  # handles \n, \r\n and \r

    def fail(lineno, msg):
        raise BVHError(f"{path}:{lineno}: {msg}")

    # Tokenise the hierarchy: (token, line number), up to the MOTION line.
    toks, motion_line = [], None
    for i, line in enumerate(lines, 1):
        parts = line.split()
        if parts and parts[0] == "MOTION":
            motion_line = i
            break
        toks += [(t, i) for t in parts]
    if motion_line is None:
        fail(len(lines), "no MOTION section")
    names, parents, offsets, channels, ends = [], [], [], [], []
    pos, stack = 0, []  # stack of open joint indices

    def take(expect=None):
        nonlocal pos
        if pos >= len(toks):
            fail(motion_line, f"hierarchy ends early (expected {expect or 'more'})")
        t, ln = toks[pos]
        pos += 1
        if expect is not None and t != expect:
            fail(ln, f"expected '{expect}', got '{t}'")
        return t, ln

    def number():
        t, ln = take()
        try:
            v = float(t)
        except ValueError:
            fail(ln, f"expected a number, got '{t}'")
        if not math.isfinite(v):
            fail(ln, f"non-finite number '{t}'")
        return v

    t, ln = take("HIERARCHY")
    while pos < len(toks):
        t, ln = take()
        if t in ("ROOT", "JOINT"):
            if t == "ROOT" and stack:
                fail(ln, "ROOT inside another joint")
            if t == "JOINT" and not stack:
                fail(ln, "JOINT outside a ROOT")
            name, _ = take()
            if name in names:
                fail(ln, f"duplicate joint name '{name}'")
            end = False
        elif t == "End":
            take("Site")
            if not stack:
                fail(ln, "End Site outside a joint")
            base = names[stack[-1]] + "_End"
            name, k = base, 1
            while name in names:
                k += 1
                name = f"{base}{k}"
            end = True
        elif t == "}":
            if not stack:
                fail(ln, "unbalanced '}'")
            stack.pop()
            continue
        else:
            fail(ln, f"unexpected token '{t}' in hierarchy")
        take("{")
        take("OFFSET")
        off = [number() for _ in range(3)]
        chans = []
        if not end:
            t2, ln2 = take("CHANNELS")
            nt, nln = take()
            if not (nt.isascii() and nt.isdigit()):
                fail(nln, f"bad channel count '{nt}'")
            for _ in range(int(nt)):
                c, cln = take()
                if c not in _CHANNELS:
                    fail(cln, f"unknown channel '{c}'")
                chans.append(c)
        names.append(name)
        parents.append(stack[-1] if stack else -1)
        offsets.append(off)
        channels.append(chans)
        ends.append(end)
        stack.append(len(names) - 1)
        if end:  # End Site: its block must close right away
            take("}")
            stack.pop()
    if stack:
        fail(motion_line, f"unclosed joint '{names[stack[-1]]}'")
    if not names:
        fail(motion_line, "no joints")

    # MOTION header: "Frames: N" and "Frame Time: t" (possibly ending in \r, handled by split).
    i = motion_line  # index of the line after MOTION (0-based)

    def header(prefix, nwords):
        nonlocal i
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            fail(i, f"missing '{prefix}' line")
        parts = lines[i].split()
        if parts[:nwords] != prefix.split() or len(parts) != nwords + 1:
            fail(i + 1, f"expected '{prefix} <value>', got '{lines[i].strip()[:60]}'")
        i += 1
        return parts[nwords], i

    nf, ln = header("Frames:", 1)
    if not (nf.isascii() and nf.isdigit()):
        fail(ln, f"bad frame count '{nf}'")
    nframes = int(nf)
    ft, ln = header("Frame Time:", 2)
    try:
        frame_time = float(ft)
    except ValueError:
        fail(ln, f"bad frame time '{ft}'")
    if not (math.isfinite(frame_time) and frame_time > 0):
        fail(ln, f"frame time must be positive, got '{ft}'")

    ncols = sum(len(c) for c in channels)
    rows, row_lines = [], []
    for j in range(i, len(lines)):
        parts = lines[j].split()
        if not parts:
            continue
        if len(rows) == nframes:
            fail(j + 1, f"more motion lines than the declared {nframes} frames")
        if len(parts) != ncols:
            fail(j + 1, f"expected {ncols} values, got {len(parts)}")
        rows.append(parts)
        row_lines.append(j + 1)
    if len(rows) < nframes:
        fail(len(lines), f"truncated: {len(rows)} motion lines, {nframes} frames declared")
    try:
        motion = np.array(rows, dtype=np.float64).reshape(nframes, ncols)
    except ValueError:  # find the offending line for the message
        for parts, ln in zip(rows, row_lines):
            try:
                np.array(parts, dtype=np.float64)
            except ValueError:
                fail(ln, "non-numeric value in motion line")
        fail(row_lines[0], "non-numeric value in motion line")
    bad = ~np.isfinite(motion)
    if bad.any():
        r = int(np.argwhere(bad)[0, 0])
        fail(row_lines[r], "NaN or infinite value in motion line")

    index, c = [], 0
    for ch in channels:
        index.append(c)
        c += len(ch)
    return BVH(names, parents, np.array(offsets, dtype=np.float64).reshape(-1, 3), channels,
               frame_time, motion, path, index, ends)


def _axis_rotation(axis, deg):
    """(F,) angles in degrees about one axis -> (F, 3, 3)."""
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    i = _AXES[axis]
    j, k = (i + 1) % 3, (i + 2) % 3
    R[..., i, i] = 1.0
    R[..., j, j] = c
    R[..., j, k] = -s
    R[..., k, j] = s
    R[..., k, k] = c
    return R


def local_transforms(bvh):
    """Per-joint local rotations (F, J, 3, 3) and translations (F, J, 3)."""
    F, J = bvh.num_frames, len(bvh.names)
    rot = np.broadcast_to(np.eye(3), (F, J, 3, 3)).copy()
    trans = np.broadcast_to(bvh.offsets, (F, J, 3)).copy()
    for j, chans in enumerate(bvh.channels):
        R = None
        for k, ch in enumerate(chans):
            col = bvh.motion[:, bvh.channel_index[j] + k]
            axis = ch[0]
            if ch.endswith("position"):
                trans[:, j, _AXES[axis]] = col
            else:
                Rk = _axis_rotation(axis, col)
                R = Rk if R is None else R @ Rk
        if R is not None:
            rot[:, j] = R
    return rot, trans


def forward_kinematics(bvh, return_rotations=False):
    """World joint positions (F, J, 3) in file units (and world rotations (F, J, 3, 3) if asked)."""
    rot, trans = local_transforms(bvh)
    F, J = rot.shape[:2]
    grot = np.empty_like(rot)
    gpos = np.empty((F, J, 3))
    for j, p in enumerate(bvh.parents):  # parents come before children
        if p < 0:
            grot[:, j] = rot[:, j]
            gpos[:, j] = trans[:, j]
        else:
            grot[:, j] = grot[:, p] @ rot[:, j]
            gpos[:, j] = gpos[:, p] + np.einsum("fab,fb->fa", grot[:, p], trans[:, j])
    return (gpos, grot) if return_rotations else gpos
