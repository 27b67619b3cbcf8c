"""Where calibration images come from: two folders matched by file-name order, or a run log."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from armctl.errors import InputError
from armctl.log.reader import open_log
from armctl.vision.track import log_frames

DEFAULT_NAMES = ("left", "right")  # the default camera pair's names (armctl.cameras.config)
IMAGE_EXT = {".png", ".tif", ".tiff", ".bmp", ".jpg", ".jpeg", ".pgm"}


def _images(folder: Path) -> list[Path]:
    if not folder.is_dir():
        raise InputError("not a folder of images", file=str(folder))
    files = sorted(f for f in folder.iterdir() if f.suffix.lower() in IMAGE_EXT)
    if not files:
        raise InputError("no images (png, tif, bmp, jpg) in this folder", file=str(folder))
    return files


def load_image(path: Path) -> np.ndarray:
    import cv2  # lazy: cv2 (~0.2 s), only when images are read

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError("cannot read this image", file=str(path))
    return img


def image_pairs(
    sources: list[Path], cameras: list[str] | None = None
) -> tuple[list[tuple[str, list[np.ndarray]]], list[str], list[str]]:
    """[(view name, [img0, img1])], camera names, serials from two folders or one log.
    InputError for mismatched counts or sizes."""
    if len(sources) == 1 and sources[0].suffix.lower() == ".mcap":
        return _from_log(sources[0], cameras)
    if len(sources) != 2:
        raise InputError(
            f"expected CAM0_DIR CAM1_DIR or one LOG.mcap, got {len(sources)} argument(s)"
        )
    a, b = _images(sources[0]), _images(sources[1])
    if len(a) != len(b):
        raise InputError(
            f"{sources[0]} has {len(a)} images and {sources[1]} {len(b)}: pairs are matched "
            "by file-name order, so both need the same count"
        )
    pairs = []
    size = None
    for fa, fb in zip(a, b, strict=True):
        imgs = [load_image(fa), load_image(fb)]
        for f, im in zip((fa, fb), imgs, strict=True):
            s = im.shape[:2]
            if size is None:
                size = s
            elif s != size:
                raise InputError(
                    f"image is {s[1]}x{s[0]}, the others {size[1]}x{size[0]} "
                    "(calibration images must all have one size)",
                    file=str(f),
                )
        pairs.append((fa.stem, imgs))
    return pairs, list(DEFAULT_NAMES), ["", ""]


def _from_log(path: Path, cameras: list[str] | None) -> tuple[list, list[str], list[str]]:
    lf = log_frames(open_log(path), cameras)
    pairs = []
    for fp in lf.pairs:
        if any(f is None for f in fp.files):
            continue
        pairs.append((f"{fp.trigger_id}:{fp.label}", [load_image(f) for f in fp.files]))
    if not pairs:
        raise InputError("no complete frame pair on disk in this log", file=str(path))
    sizes = {im.shape[:2] for _, ims in pairs for im in ims}
    if len(sizes) > 1:
        raise InputError(f"the log's frames have different sizes: {sorted(sizes)}", file=str(path))
    return pairs, lf.cameras, lf.serials
