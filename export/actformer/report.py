"""A picture of what a shipped model makes, for the README: one row per action class.

    python -m actformer.report --model public/models/ID.onnx --out docs/images/ID.png \
        [--seed 0] [--frames 6] [--gif [PATH]]

The model is run through `load_sampler`, so an .onnx file gives exactly what the browser runs, with
the browser's seeded noise (docs/contract.md): every row uses seed --seed, as the app would for that
class. Each row shows --frames frames spread over the sequence, all persons in their own colours
(left limbs lighter), ground line at y = 0 with ticks every 0.5 m, one orthographic camera and one
set of axes for the whole row: it looks along the horizontal direction the take spreads least,
turned by --azimuth degrees for some depth, so a walk is seen from the side and a couple side by
side. Only where persons travel far (a fixed view 1.5x wider than the persons) does the camera
follow them sideways, at the same scale (the ground ticks then show the travel). More than 8
classes are laid out in columns of rows (16 classes: 2 x 8). --gif also writes an animated GIF of
the first class with the same camera (default: the PNG's path with .gif).
"""
import argparse
import math
import textwrap
from pathlib import Path

import numpy as np

from .data.render import COLOURS, _draw
from .noise import seeded_noise
from .sampling import load_sampler

MAX_ROWS = 8  # rows per column before the classes wrap into another column
PANEL_W, PANEL_H = 1.05, 1.5  # inches per frame panel
LABEL_H, COL_GAP, MARGIN, HEADER = 0.24, 0.35, 0.12, 0.55


def sample_classes(sampler, seed=0):
    """joints (C, P, T, 25, 3) of every class, each from the noise of `seed` (the app's noise)."""
    C = sampler.num_classes
    noise = np.repeat(seeded_noise(seed, 1, sampler.latent_size, sampler.frames), C, axis=0)
    joints = np.asarray(sampler(np.arange(C, dtype=np.int64), noise), np.float64)
    if not np.isfinite(joints).all():
        raise ValueError("the model's joints are not all finite (a diverged checkpoint?)")
    return joints


def camera(joints, azimuth_deg=20.0):
    """Unit horizontal screen axis (x, z) for joints (..., 25, 3): the principal horizontal spread
    of all joints (across persons and frames), turned by `azimuth_deg`."""
    xz = joints[..., [0, 2]].reshape(-1, 2)
    xz = xz - xz.mean(0)
    w, v = np.linalg.eigh(xz.T @ xz)
    h = v[:, np.argmax(w)]
    if h[0] < 0 or (h[0] == 0 and h[1] < 0):  # a stable sign: as near the front view (+x) as possible
        h = -h
    a = math.radians(azimuth_deg)
    h = np.array([h[0] * math.cos(a) - h[1] * math.sin(a), h[0] * math.sin(a) + h[1] * math.cos(a)])
    return h / np.linalg.norm(h)


def project(joints, h):
    """joints (..., 25, 3) -> (..., 25, 3) with [..., 0] the screen horizontal, [..., 1] = y."""
    out = np.zeros_like(joints)
    out[..., 0] = joints[..., 0] * h[0] + joints[..., 2] * h[1]
    out[..., 1] = joints[..., 1]
    return out


def limits(screen, aspect=PANEL_W / PANEL_H):
    """Shared (xlim, ylim) for a row's projected joints, ground (y = 0) always in view, widened or
    heightened (upwards) to the panel's width / height `aspect` (None: as they come) so metres
    are square."""
    lo, hi = screen.reshape(-1, 3).min(0), screen.reshape(-1, 3).max(0)
    mid = (lo[0] + hi[0]) / 2
    half = max((hi[0] - lo[0]) / 2, 0.45) + 0.08
    bottom = min(lo[1], 0.0) - 0.08
    top = max(hi[1], bottom + 1.0) + 0.08
    if aspect is None:
        pass
    elif 2 * half < aspect * (top - bottom):
        half = aspect * (top - bottom) / 2
    else:
        top = bottom + 2 * half / aspect
    return (mid - half, mid + half), (bottom, top)


def view(screen, aspect=PANEL_W / PANEL_H, track_ratio=1.5):
    """Per-frame x limits and the shared y limits for projected joints (P, F, 25, 3): one scale and
    one ground for all frames. The camera stays put unless the persons travel so far that a fixed
    view would be `track_ratio` times wider than one that follows them; then it follows the
    persons' mean root sideways (the ground ticks show the travel). Returns (xlims, ylim, tracked)."""
    fixed = limits(screen, None)[0]
    centres = screen[:, :, 0, 0].mean(axis=0)  # (F,) the persons' mean root, screen horizontal
    rel = screen.copy()
    rel[..., 0] -= centres[None, :, None]
    follow = limits(rel, None)[0]
    if fixed[1] - fixed[0] > track_ratio * (follow[1] - follow[0]):
        (a, b), ylim = limits(rel, aspect)
        return [(c + a, c + b) for c in centres], ylim, True
    xlim, ylim = limits(screen, aspect)
    return [xlim] * screen.shape[1], ylim, False


GROUND_TICK_M = 0.5


def _style(ax, xlim, ylim):
    ax.axhline(0, color="0.65", lw=0.8, zorder=0)
    ticks = np.arange(np.ceil(xlim[0] / GROUND_TICK_M), np.floor(xlim[1] / GROUND_TICK_M) + 1) * GROUND_TICK_M
    ax.vlines(ticks, -0.05, 0, color="0.65", lw=0.8, zorder=0)  # fixed in the world: show travel
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal")  # the limits already have the panel's aspect
    ax.set_xticks([])
    ax.set_yticks([])
    for s in ax.spines.values():
        s.set_color("0.85")


def layout(num_classes, max_rows=MAX_ROWS):
    """(columns, rows per column) of the class grid."""
    cols = max(1, math.ceil(num_classes / max_rows))
    return cols, math.ceil(num_classes / cols)


def render_report(sampler, out, seed=0, n_frames=6, title=None, azimuth=20.0, dpi=110, seeds=1):
    """Write the class-by-frame PNG; returns {"columns", "rows", "frames", "size_px"}. With `seeds`
    > 1 every class gets a row per seed (seed, seed + 1, ...): for a one-class model one seed would
    be one sample, whichever it happens to be."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [c.get("label") or c.get("name") for c in sampler.meta["classes"]]
    per_seed = [sample_classes(sampler, seed + k) for k in range(seeds)]  # each (C, P, T, 25, 3)
    joints = np.stack(per_seed, axis=1).reshape(-1, *per_seed[0].shape[1:])  # class-major rows
    labels = [names[c] + (f", seed {seed + k}" if seeds > 1 else "") for c in range(len(names)) for k in range(seeds)]
    C, P, T = joints.shape[:3]
    frames = np.unique(np.linspace(0, T - 1, min(n_frames, T)).round().astype(int))
    cols, rows = layout(C)
    n = len(frames)
    col_w = n * PANEL_W
    row_h = LABEL_H + PANEL_H
    fig_w = 2 * MARGIN + cols * col_w + (cols - 1) * COL_GAP
    rows_view = []  # (screen, xlims, ylim, tracked) of every class
    for c in range(C):
        screen = project(joints[c][:, frames], camera(joints[c], azimuth))  # camera from the whole take
        rows_view.append((screen, *view(screen)))
    any_tracked = any(r[3] for r in rows_view)
    meta = sampler.meta
    head = title or meta.get("title") or meta.get("id") or "model"
    seed_text = f"seed {seed}" if seeds == 1 else f"seeds {seed}-{seed + seeds - 1}"
    sub = (f"{seed_text}, frames {', '.join(map(str, frames))} of {T} ({meta.get('fps', 30)} fps); one camera "
           f"per row, ground at y = 0, ticks every {GROUND_TICK_M:g} m"
           + ("; the camera follows travelling persons" if any_tracked else ""))
    sub = textwrap.wrap(sub, width=max(40, int(fig_w * 15)))  # about 15 characters an inch at 8 pt
    header = HEADER + 0.14 * (len(sub) - 1) + (0.2 if P > 1 else 0.0)
    fig_h = header + rows * row_h + MARGIN
    fig = plt.figure(figsize=(fig_w, fig_h))
    fig.text(0.5, 1 - 0.1 / fig_h, head, ha="center", va="top", fontsize=11, weight="bold")
    fig.text(0.5, 1 - 0.32 / fig_h, "\n".join(sub), ha="center", va="top", fontsize=8, color="0.3",
             linespacing=1.3)
    if P > 1:  # person colour key, on the line below, centred
        key_y = 1 - (0.52 + 0.14 * (len(sub) - 1)) / fig_h
        for p in range(P):
            fig.text(0.5 + (p - (P - 1) / 2) * 0.8 / fig_w, key_y, f"\u2014 person {p + 1}", ha="center",
                     va="top", fontsize=8, color=COLOURS[p % len(COLOURS)], weight="bold")
    for c, (screen, xlims, ylim, _) in enumerate(rows_view):
        col, row = divmod(c, rows)
        x0 = MARGIN + col * (col_w + COL_GAP)
        y0 = fig_h - header - (row + 1) * row_h  # bottom of this row's panels, inches
        fig.text(x0 / fig_w, (y0 + PANEL_H + 0.05) / fig_h, f"{c // seeds}  {labels[c]}", fontsize=9,
                 ha="left", va="bottom", weight="bold", color="0.15")
        for k in range(n):
            ax = fig.add_axes([(x0 + k * PANEL_W) / fig_w, y0 / fig_h, PANEL_W / fig_w, PANEL_H / fig_h])
            _draw(ax, screen[:, k], 0, 1)
            _style(ax, xlims[k], ylim)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    from PIL import Image  # matplotlib's own dependency
    with Image.open(out) as im:
        size = im.size
    return {"columns": cols, "rows": rows, "frames": frames.tolist(), "tracked": any_tracked,
            "size_px": list(size)}


def render_class_gif(sampler, out, class_id=0, seed=0, azimuth=20.0, fps=15, dpi=100):
    """Animated GIF of one class (every frame at `fps`; 30 fps data at 15 = every second frame),
    with the report's camera and one set of axes for the whole take."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    joints = sample_classes(sampler, seed)[class_id]  # (P, T, 25, 3)
    step = max(1, round(sampler.meta.get("fps", 30) / fps))
    screen = project(joints, camera(joints, azimuth))
    xlims, ylim, _ = view(screen, None)  # a long walk: the camera follows
    aspect = float(np.clip((xlims[0][1] - xlims[0][0]) / (ylim[1] - ylim[0]), 0.9, 1.6))  # wider for a couple
    xlims, ylim, _ = view(screen, aspect)
    label = sampler.meta["classes"][class_id].get("label") or sampler.class_names[class_id]
    H, top = 3.2, 0.3  # panel height and title band, inches
    fig = plt.figure(figsize=(aspect * H + 0.1, H + top + 0.05))
    ax = fig.add_axes([0.05 / (aspect * H + 0.1), 0.05 / (H + top + 0.05),
                       aspect * H / (aspect * H + 0.1), H / (H + top + 0.05)])
    frames = range(0, joints.shape[1], step)

    def update(t):
        ax.clear()
        _draw(ax, screen[:, t], 0, 1)
        _style(ax, xlims[t], ylim)
        ax.set_title(f"{label}   seed {seed}   frame {t}", fontsize=8)

    Path(out).parent.mkdir(parents=True, exist_ok=True)
    FuncAnimation(fig, update, frames=frames).save(out, writer=PillowWriter(fps=fps), dpi=dpi)
    plt.close(fig)
    return out


def _load_sampler(path):  # looked up at call time so tests can swap it
    return load_sampler(path)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m actformer.report", description=__doc__.split("\n")[0])
    p.add_argument("--model", required=True, help="exported public/models/ID.onnx (or a .pt checkpoint)")
    p.add_argument("--out", required=True, help="PNG, e.g. docs/images/ID.png")
    p.add_argument("--seed", type=int, default=0, help="noise seed (the app's), the same for every class")
    p.add_argument("--frames", type=int, default=6, help="frames per row, spread over the sequence")
    p.add_argument("--azimuth", type=float, default=20.0,
                   help="camera turn (degrees) away from the row's least-spread view direction")
    p.add_argument("--title", help="figure title (default: the model's title)")
    p.add_argument("--seeds", type=int, default=None,
                   help="rows per class, seeds --seed, --seed + 1, ... (default: 4 for a one-class model, else 1)")
    p.add_argument("--gif", nargs="?", const="", default=None, metavar="PATH",
                   help="also write an animated GIF of the first class (default PATH: --out with .gif)")
    a = p.parse_args(argv)
    if not 0 <= a.seed < 2**32:
        p.error("--seed must be a uint32")
    if a.seeds is not None and not 1 <= a.seeds <= 16:
        p.error("--seeds must be 1 to 16")
    sampler = _load_sampler(a.model)
    seeds = a.seeds or (4 if sampler.num_classes == 1 else 1)
    info = render_report(sampler, a.out, seed=a.seed, n_frames=a.frames, title=a.title, azimuth=a.azimuth,
                         seeds=seeds)
    print(f"wrote {a.out} ({info['size_px'][0]}x{info['size_px'][1]} px, {sampler.num_classes} classes x {seeds} seed(s) in "
          f"{info['columns']} column(s), frames {info['frames']})")
    if a.gif is not None:
        gif = a.gif or str(Path(a.out).with_suffix(".gif"))
        render_class_gif(sampler, gif, class_id=0, seed=a.seed, azimuth=a.azimuth)
        print(f"wrote {gif}")
    return info


if __name__ == "__main__":
    main()
