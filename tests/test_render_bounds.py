"""Renders of any allowed size: drawn in tiles within bounded memory, or refused in one line."""

import numpy as np
import pytest
from PIL import Image

from bodyshape_app.render import memory
from bodyshape_app.render import scene as render
from bodyshape_app.cli.commands import main
from hostile import assert_clean_exit, run_cli


def test_a_tiled_render_has_the_requested_size_and_shows_the_body(tmp_path, monkeypatch):
    # A small tile makes this image 3 x 3 tiles without a big, slow render.
    monkeypatch.setattr(render, "TILE_SIDE", 256)
    out = tmp_path / "tall.png"
    assert main(["render", "--model", "male", "--size", "700x760", "-o", str(out)]) == 0
    image = np.asarray(Image.open(out).convert("RGB")).astype(int)
    assert image.shape == (760, 700, 3)
    # Skin (red well above blue; the floor and background are grey), in the
    # middle of the image, where the body stands.
    body = image[..., 0] - image[..., 2] > 40
    assert body.mean() > 0.02
    rows, cols = np.nonzero(body)
    assert 250 < cols.mean() < 450 and 200 < rows.mean() < 560


def test_a_tiled_render_matches_one_window(tmp_path, monkeypatch):
    one = tmp_path / "one.png"
    assert main(["render", "--model", "female", "--size", "400x600", "-o", str(one)]) == 0
    monkeypatch.setattr(render, "TILE_SIDE", 200)
    tiled = tmp_path / "tiled.png"
    assert main(["render", "--model", "female", "--size", "400x600", "-o", str(tiled)]) == 0
    a = np.asarray(Image.open(one).convert("RGB")).astype(int)
    b = np.asarray(Image.open(tiled).convert("RGB")).astype(int)
    assert a.shape == b.shape
    # Same scene, same framing: all but the antialiased edges agree.
    assert (np.abs(a - b).max(axis=2) > 40).mean() < 0.02


@pytest.mark.slow
def test_an_image_beyond_the_memory_is_one_line(tmp_path):
    """Under a 2 GiB address-space cap an 8192 x 8192 render cannot fit: refused before VTK."""
    proc = run_cli("bodyshape_app.cli", "render", "--model", "male", "--size", "8192x8192",
                   "-o", str(tmp_path / "big.png"), memory=2 << 30)
    assert_clean_exit(proc)
    assert proc.returncode == 2 and "choose a smaller --size" in proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_memory_estimate_counts_tiles(monkeypatch):
    monkeypatch.setattr(memory, "available_memory", lambda: 10 << 30)
    memory.check_render_memory((8192, 8192), [2048, 2048])
    monkeypatch.setattr(memory, "available_memory", lambda: 1 << 30)
    with pytest.raises(render.BodyShapeError, match="8192x8192 needs about"):
        memory.check_render_memory((8192, 8192), [2048, 2048])
