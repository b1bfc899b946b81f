"""Render NTU-25 joint sequences (real or generated) as a PNG strip or a GIF (matplotlib, Agg).

Each frame is drawn as a front view (x right, y up) and, below it, a side view (z right, y up),
with the person's left limbs in a lighter shade so left/right mix-ups are visible. One colour per person.
"""
import numpy as np

from ..skeleton import LIMBS

COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd"]  # one per person
LIGHT = ["#8fbbd9", "#eb9394", "#95d095", "#c9b3de"]
_LEFT = {4, 5, 6, 7, 12, 13, 14, 15, 21, 22}  # NTU left-side joints


def _draw(ax, joints_t, a, b):
    """joints_t (P, 25, 3); draw axes a (horizontal) and b (vertical)."""
    for p, J in enumerate(joints_t):
        for i, j in LIMBS:
            c = LIGHT[p % 4] if j in _LEFT else COLOURS[p % 4]
            ax.plot([J[i, a], J[j, a]], [J[i, b], J[j, b]], color=c, lw=1.6, solid_capstyle="round")
        ax.plot(J[3, a], J[3, b], "o", color=COLOURS[p % 4], ms=3.5)


def _bounds(joints):
    """One frame box for the whole clip: centre and half-size (at least a 1.9 m person)."""
    lo, hi = joints.reshape(-1, 3).min(0), joints.reshape(-1, 3).max(0)
    return lo, (lo + hi) / 2, max((hi - lo).max() / 2, 0.9) + 0.05


def _panel(ax, joints_t, a, lo, mid, half):
    """One view of one frame: horizontal axis a, y up, floor line, fixed box, no ticks."""
    _draw(ax, joints_t, a, 1)
    ax.axhline(0, color="0.7", lw=0.8)
    ax.set_xlim(mid[a] - half, mid[a] + half)
    ax.set_ylim(min(lo[1], 0) - 0.05, min(lo[1], 0) + 2 * half)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def _figure(joints, frames, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    joints = np.asarray(joints, dtype=np.float64)
    lo, mid, half = _bounds(joints)
    fig, axes = plt.subplots(2, len(frames), figsize=(1.9 * len(frames), 4.2), squeeze=False)
    for k, t in enumerate(frames):
        for row, (a, name) in enumerate(((0, "front (x)"), (2, "side (z)"))):
            ax = axes[row, k]
            _panel(ax, joints[:, t], a, lo, mid, half)
            if row == 0:
                ax.set_title(f"frame {t}", fontsize=8)
            if k == 0:
                ax.set_ylabel(name, fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig, plt


def render_strip(joints, path, title="", n_frames=8):
    """joints (P, T, 25, 3) or (T, 25, 3) metres, Y up -> PNG with n_frames evenly spaced frames."""
    joints = np.asarray(joints)
    if joints.ndim == 3:
        joints = joints[None]
    T = joints.shape[1]
    frames = np.unique(np.linspace(0, T - 1, min(n_frames, T)).round().astype(int))
    fig, plt = _figure(joints, frames, title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def render_gif(joints, path, title="", fps=15, step=2):
    """joints (P, T, 25, 3) -> animated GIF (front and side view), every `step`-th frame."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim == 3:
        joints = joints[None]
    lo, mid, half = _bounds(joints)
    fig, axes = plt.subplots(1, 2, figsize=(6, 3.4))
    frames = range(0, joints.shape[1], step)

    def update(t):
        for ax, a in zip(axes, (0, 2)):
            ax.clear()
            _panel(ax, joints[:, t], a, lo, mid, half)
        axes[0].set_title("front (x, y)", fontsize=8)
        axes[1].set_title("side (z, y)", fontsize=8)
        fig.suptitle(f"{title}  frame {t}", fontsize=9)

    anim = FuncAnimation(fig, update, frames=frames)
    anim.save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path
