"""Offscreen rendering: the PNG writer, and `g1stack robot render` producing a picture with the robot in it."""

from __future__ import annotations

import os
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from g1stack.sim.png import PNG_SIGNATURE, encode_png, read_png_size


def _decode_png(data: bytes) -> np.ndarray:
    """Decode the PNGs ``encode_png`` writes (8-bit RGB, one IDAT, filter 0). Shape: (height, width, 3)."""
    width, height = read_png_size(data)
    assert data[24:26] == bytes([8, 2]), "8-bit RGB"
    idat_len = int.from_bytes(data[33:37], "big")
    assert data[37:41] == b"IDAT"
    rows = np.frombuffer(zlib.decompress(data[41 : 41 + idat_len]), dtype=np.uint8).reshape(height, 1 + 3 * width)
    assert np.all(rows[:, 0] == 0), "filter type 0 on every row"
    return rows[:, 1:].reshape(height, width, 3)


def test_png_round_trip() -> None:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, size=(7, 5, 3), dtype=np.uint8)
    data = encode_png(image)
    assert data.startswith(PNG_SIGNATURE)
    assert read_png_size(data) == (5, 7)
    np.testing.assert_array_equal(_decode_png(data), image)
    with pytest.raises(ValueError, match="uint8"):
        encode_png(image.astype(np.float32))


def test_png_is_readable_by_pillow_when_installed(tmp_path: Path) -> None:
    image_module = pytest.importorskip("PIL.Image")
    image = np.zeros((4, 6, 3), dtype=np.uint8)
    image[1, 2] = (255, 10, 20)
    path = tmp_path / "x.png"
    path.write_bytes(encode_png(image))
    with image_module.open(path) as img:
        np.testing.assert_array_equal(np.asarray(img.convert("RGB")), image)


def _neutral_fraction(rgb: np.ndarray) -> float:
    """Fraction of grey/silver pixels: the robot's materials; the sky, floor and haze are all blue-tinted."""
    px = rgb.astype(np.int32)
    neutral = (np.abs(px[..., 0] - px[..., 2]) < 20) & (np.abs(px[..., 0] - px[..., 1]) < 20) & (px.max(-1) > 40)
    return float(neutral.mean())


@pytest.mark.slow
def test_robot_render_writes_a_png_with_the_robot(tmp_path: Path) -> None:
    out = tmp_path / "nested" / "g1.png"
    # A fresh interpreter, as a user runs it: the command must pick an offscreen MUJOCO_GL itself.
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}
    proc = subprocess.run(
        [sys.executable, "-m", "g1stack", "robot", "render", "-o", str(out), "--width", "320", "--height", "240"],
        capture_output=True,
        text=True,
        env=env,
        check=False,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == str(out)
    assert proc.stderr == ""  # in particular no GL error at interpreter exit (renderer closed)
    data = out.read_bytes()
    assert data.startswith(PNG_SIGNATURE)
    assert read_png_size(data) == (320, 240)
    rgb = _decode_png(data)
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 100  # not a blank or flat image
    centre, left, right = rgb[:, 107:213], rgb[:, :64], rgb[:, -64:]
    assert _neutral_fraction(centre) > 0.05, "no robot in the middle of the picture"
    assert _neutral_fraction(left) < 0.01
    assert _neutral_fraction(right) < 0.01
