"""The matplotlib pictures of motion (docs/images, `actformer.data --png/--gif`)."""
import numpy as np
from PIL import Image

from actformer.data.render import render_gif, render_strip


def _walk(persons=2, frames=12):
    rng = np.random.default_rng(0)
    j = rng.normal(0, 0.3, (persons, 1, 25, 3)) + np.array([0, 1.0, 0])
    drift = np.linspace(0, 1, frames)[None, :, None, None] * np.array([1.0, 0, 0])
    return j + drift


def test_strip_is_a_png_with_both_views_per_frame(tmp_path):
    path = render_strip(_walk(), tmp_path / "s.png", title="t", n_frames=4)
    with Image.open(path) as im:
        assert im.format == "PNG"
        assert im.width > im.height  # frames side by side, front above side


def test_gif_has_one_frame_per_step(tmp_path):
    path = render_gif(_walk(frames=12), tmp_path / "g.gif", step=3)
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert im.n_frames == 4
