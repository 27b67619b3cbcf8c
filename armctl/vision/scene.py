"""What the markers look like in Foxglove: the scene builders of ``armctl track`` and of
the live stereo tracker (:mod:`armctl.vision.live`).

- :func:`calibration_messages`: ``foxglove.CameraCalibration`` per camera of a stereo file;
- :func:`annotations`: ``foxglove.ImageAnnotations`` (blobs found, markers named) of one camera;
- :func:`marker_scene`: ``foxglove.SceneUpdate``, a sphere per marker seen (:data:`SCENE_TOPIC`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from armctl.log.foxglove import camera_calibration, image_annotations, scene_update_spheres

if TYPE_CHECKING:
    from armctl.vision.track import TrackResult

SCENE_TOPIC = "/markers/scene"  # the measured markers for Foxglove's 3D panel
NAME_COLORS = [(0.2, 0.8, 0.2, 1.0), (0.2, 0.6, 1.0, 1.0), (1.0, 0.3, 0.2, 1.0)]


def calibration_messages(sf: Any, t_ns: int) -> list[tuple[str, dict[str, Any]]]:
    """(topic, foxglove.CameraCalibration) per camera of a stereo file (R and P of the
    unrectified pair: identity and [K|0] for camera 0, [K R | K T] for camera 1)."""
    w, h = sf.image_size
    out = []
    R1 = np.asarray(sf.R, float).reshape(3, 3)
    T1 = np.asarray(sf.T_mm, float)
    for i, c in enumerate(sf.cameras):
        K = np.asarray(c.K, float).reshape(3, 3)
        P = np.hstack([K, np.zeros((3, 1))]) if i == 0 else K @ np.hstack([R1, T1[:, None]])
        msg = camera_calibration(
            t_ns, c.name, w, h, K.ravel().tolist(), d=c.D, p=P.ravel().tolist()
        )
        out.append((f"/camera/{c.name}/calibration", msg))
    return out


def annotations(r: TrackResult, cam: int, t_ns: int, scale: float = 1.0) -> dict[str, Any]:
    """Every blob found (grey circles) and the named markers (coloured, labelled) of one
    camera, in the coordinates of an image ``scale`` times the frame's size."""

    def sc(v: float) -> float:  # a block-mean downscale by 1/scale: pixel centres move too
        return (v + 0.5) * scale - 0.5

    small, big = max(4.0, 24.0 * scale), max(6.0, 36.0 * scale)
    circles = [(sc(x), sc(y), small, (0.7, 0.7, 0.7, 0.8)) for x, y in r.blobs_px[cam]]
    texts = []
    for k, (name, (x, y)) in enumerate(zip(r.names, r.matched_px[cam], strict=True)):
        if np.isfinite(x) and np.isfinite(y):
            col = NAME_COLORS[min(k, len(NAME_COLORS) - 1)]
            circles.append((sc(x), sc(y), big, col))
            texts.append((sc(x) + big / 2, sc(y) - big / 2, name, col))
    return image_annotations(t_ns, circles, texts)


def marker_scene(r: TrackResult, t_ns: int) -> dict[str, Any]:
    """foxglove.SceneUpdate: a sphere per marker seen, labelled, in the arm's base frame."""
    seen = np.isfinite(r.position_mm).all(axis=1)
    return scene_update_spheres(
        t_ns,
        r.position_mm[seen].tolist(),
        labels=[n for n, s in zip(r.names, seen, strict=True) if s],
        entity_id="markers-measured",
    )
