"""The PNG/TIFF encoders, read back with Pillow (an independent decoder)."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from armctl.cameras.encode import downscale, encode_png, encode_tiff
from armctl.cameras.fake import synth_image


def _decode(data: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(data)))


@pytest.mark.parametrize("fmt", ["Mono8", "Mono12", "Mono16", "RGB8"])
@pytest.mark.parametrize("enc", ["png", "tiff"])
def test_roundtrip(fmt, enc):
    img = synth_image(3, 11, 160, 120, fmt)
    data = encode_png(img, 1) if enc == "png" else encode_tiff(img)
    assert data[:4] == (b"\x89PNG" if enc == "png" else b"II*\x00")
    back = _decode(data)
    assert back.shape == img.shape
    np.testing.assert_array_equal(back.astype(np.int64), img.astype(np.int64))


def test_png_compresses_and_levels_agree():
    img = synth_image(0, 0, 320, 240, "Mono8")
    fast, small = encode_png(img, 1), encode_png(img, 9)
    assert len(small) <= len(fast) < img.nbytes
    np.testing.assert_array_equal(_decode(fast), _decode(small))


def test_downscale_block_mean():
    img = np.arange(16, dtype=np.uint8).reshape(4, 4)
    out = downscale(img, 2)
    assert out.tolist() == [[2, 4], [10, 12]]  # floor of the 2x2 means 2.5, 4.5, 10.5, 12.5
    assert downscale(img, 1) is img
    assert downscale(np.zeros((9, 7, 3), np.uint8), 4).shape == (2, 1, 3)


def test_rejects_unsupported():
    with pytest.raises(ValueError):
        encode_png(np.zeros((4, 4), np.float32))
    with pytest.raises(ValueError):
        encode_tiff(np.zeros((4, 4, 2), np.uint8))
