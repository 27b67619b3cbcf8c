"""A PNG's physical pixel size (its ``pHYs`` chunk): what makes a print at 100 % true to size.

OpenCV's PNG encoder writes no ``pHYs`` chunk, so viewers and printers fall back to 72 or
96 dpi and a board printed "at 100 %" comes out at the wrong scale. :func:`with_dpi` puts
the chunk right after ``IHDR`` (the PNG specification wants it before the first ``IDAT``);
:func:`read_dpi` reads it back. The unit is the metre: ``round(dpi / 0.0254)`` pixels per
metre, so 300 dpi is stored as 11811 px/m (299.9994 dpi, 0.2 um over a 100 mm print).
"""

from __future__ import annotations

import struct
import zlib

SIGNATURE = b"\x89PNG\r\n\x1a\n"
INCH_M = 0.0254


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _chunks(png: bytes) -> list[tuple[bytes, int, int]]:
    """(type, start, end) of every chunk (end: past its CRC). ValueError if not a PNG."""
    if not png.startswith(SIGNATURE):
        raise ValueError("not a PNG (bad signature)")
    out, pos = [], len(SIGNATURE)
    while pos + 8 <= len(png):
        (n,) = struct.unpack(">I", png[pos : pos + 4])
        end = pos + 12 + n
        if end > len(png):
            raise ValueError("truncated PNG chunk")
        out.append((png[pos + 4 : pos + 8], pos, end))
        pos = end
    return out


def with_dpi(png: bytes, dpi: float) -> bytes:
    """``png`` with a ``pHYs`` chunk of ``dpi`` in both directions (any old one replaced)."""
    if not dpi > 0:
        raise ValueError(f"dpi must be > 0, got {dpi!r}")
    chunks = _chunks(png)
    if not chunks or chunks[0][0] != b"IHDR":
        raise ValueError("PNG does not start with IHDR")
    ppm = int(round(dpi / INCH_M))
    phys = _chunk(b"pHYs", struct.pack(">IIB", ppm, ppm, 1))  # unit 1: the metre
    body = b"".join(png[s:e] for kind, s, e in chunks[1:] if kind != b"pHYs")
    ihdr_end = chunks[0][2]
    return png[:ihdr_end] + phys + body


def read_dpi(png: bytes) -> tuple[float, float] | None:
    """(x, y) dots per inch from the ``pHYs`` chunk, or None without one (or without a unit)."""
    for kind, s, e in _chunks(png):
        if kind == b"pHYs":
            x, y, unit = struct.unpack(">IIB", png[s + 8 : e - 4])
            return (x * INCH_M, y * INCH_M) if unit == 1 else None
    return None
