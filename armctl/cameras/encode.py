"""Lossless image files without extra dependencies: PNG (zlib) and baseline TIFF (uncompressed).

Both take a numpy array (h, w) or (h, w, 3), uint8 or uint16, and return the file's bytes.
16-bit PNG samples are big-endian (as the PNG spec requires); TIFF is written little-endian.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np


def _chunk(kind: bytes, data: bytes) -> bytes:
    return (
        struct.pack(">I", len(data))
        + kind
        + data
        + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    )


def _shape(img: np.ndarray) -> tuple[int, int, int, int]:
    if img.ndim == 2:
        h, w = img.shape
        ch = 1
    elif img.ndim == 3 and img.shape[2] in (1, 3):
        h, w, ch = img.shape
    else:
        raise ValueError(f"unsupported image shape {img.shape}")
    if img.dtype == np.uint8:
        bits = 8
    elif img.dtype == np.uint16:
        bits = 16
    else:
        raise ValueError(f"unsupported image dtype {img.dtype}")
    return h, w, ch, bits


def encode_png(img: np.ndarray, level: int = 1) -> bytes:
    """PNG with filter type 0 on every row (fast; level 1 is a good speed/size trade)."""
    h, w, ch, bits = _shape(img)
    a = img.reshape(h, w * ch)
    if bits == 16:
        a = a.astype(">u2", copy=False).view(np.uint8).reshape(h, w * ch * 2)
    raw = np.empty((h, a.shape[1] + 1), dtype=np.uint8)
    raw[:, 0] = 0
    raw[:, 1:] = a
    color = 0 if ch == 1 else 2
    ihdr = struct.pack(">IIBBBBB", w, h, bits, color, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + _chunk(b"IHDR", ihdr)
        + _chunk(b"IDAT", zlib.compress(memoryview(raw.reshape(-1)), level))
        + _chunk(b"IEND", b"")
    )


def encode_tiff(img: np.ndarray) -> bytes:
    """Baseline little-endian TIFF, one uncompressed strip."""
    header, pixels = tiff_parts(img)
    return header + bytes(pixels)


def tiff_parts(img: np.ndarray) -> tuple[bytes, memoryview]:
    """The TIFF as (header, pixel buffer): written one after the other without copying the
    pixels (a copy of a 2 MB frame would hold the GIL while the control loop waits)."""
    h, w, ch, bits = _shape(img)
    data = np.ascontiguousarray(img).astype("<u2" if bits == 16 else np.uint8, copy=False)
    pixels = memoryview(data.reshape(-1).view(np.uint8))
    n_tags = 11
    ifd_offset = 8
    ifd_size = 2 + n_tags * 12 + 4
    extra_offset = ifd_offset + ifd_size
    # BitsPerSample needs an out-of-line array for 3 channels; resolution rationals too
    extra = b""
    if ch == 3:
        bps_value = extra_offset + len(extra)
        extra += struct.pack("<HHH", bits, bits, bits)
    else:
        bps_value = bits
    xres = extra_offset + len(extra)
    extra += struct.pack("<II", 72, 1)
    yres = extra_offset + len(extra)
    extra += struct.pack("<II", 72, 1)
    strip_offset = extra_offset + len(extra)
    SHORT, LONG, RATIONAL = 3, 4, 5
    tags = [
        (256, LONG, 1, w),  # ImageWidth
        (257, LONG, 1, h),  # ImageLength
        (258, SHORT, ch, bps_value),  # BitsPerSample
        (259, SHORT, 1, 1),  # Compression: none
        (262, SHORT, 1, 2 if ch == 3 else 1),  # Photometric: RGB / BlackIsZero
        (273, LONG, 1, strip_offset),  # StripOffsets
        (277, SHORT, 1, ch),  # SamplesPerPixel
        (278, LONG, 1, h),  # RowsPerStrip
        (279, LONG, 1, len(pixels)),  # StripByteCounts
        (282, RATIONAL, 1, xres),  # XResolution
        (283, RATIONAL, 1, yres),  # YResolution
    ]
    assert len(tags) == n_tags
    ifd = struct.pack("<H", n_tags)
    for tag, typ, count, value in tags:
        if typ == SHORT and count == 1:
            ifd += struct.pack("<HHIHH", tag, typ, count, value, 0)
        else:
            ifd += struct.pack("<HHII", tag, typ, count, value)
    ifd += struct.pack("<I", 0)
    return b"II*\x00" + struct.pack("<I", ifd_offset) + ifd + extra, pixels


def downscale(img: np.ndarray, factor: int) -> np.ndarray:
    """Block-mean downscale by an integer factor (crops the remainder); keeps the dtype."""
    if factor <= 1:
        return img
    h, w = img.shape[:2]
    h2, w2 = h // factor, w // factor
    a = img[: h2 * factor, : w2 * factor]
    shape = (h2, factor, w2, factor) + a.shape[2:]
    return a.reshape(shape).mean(axis=(1, 3)).astype(img.dtype)


def to_preview8(img: np.ndarray, pixel_format: str) -> np.ndarray:
    """8-bit view for previews: 16-bit scaled down, BGR swapped to RGB."""
    if img.dtype == np.uint16:
        shift = {"Mono10": 2, "Mono12": 4}.get(pixel_format, 8)
        img = (img >> shift).astype(np.uint8)
    if pixel_format == "BGR8" and img.ndim == 3:
        img = img[..., ::-1]
    return img
