"""Camera configuration: the YAML behind ``--camera-config`` and the ``--camera-opt`` overrides.

A file looks like::

    cameras:
      - name: left            # topic /camera/left/...
        serial: "0815-0000"   # optional: omitted -> the n-th connected camera (sorted by serial)
        exposure_us: 10000
        gain_db: 0
        width: 1600
        height: 1200
        pixel_format: Mono8
      - name: right
        serial: "0815-0001"
    trigger: software         # software: one frame per protocol `capture` step; free_run: fps
    fps: 30
    image_format: tiff        # png | tiff (lossless, written under the run folder)
    preview: {factor: 8, rate_hz: 2}

``defaults`` (a mapping of the per-camera fields) applies to every camera; a camera's own
fields win. Without a file the two cameras "left"/"right" of the paper's acA1600-60gc pair
(1600 x 1200) are used. Every error is an :class:`InputError` naming file, line and field.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from armctl.errors import InputError
from armctl.yamlio import parse_yaml, read_yaml_file, validate_data

PixelFormat = Literal[
    "Mono8", "Mono10", "Mono12", "Mono16", "RGB8", "BGR8",
    "BayerRG8", "BayerGB8", "BayerGR8", "BayerBG8",
]  # fmt: skip

#: bytes per pixel as stored (10/12-bit formats are stored unpacked in 16 bits)
BYTES_PER_PIXEL = {
    "Mono8": 1, "Mono10": 2, "Mono12": 2, "Mono16": 2, "RGB8": 3, "BGR8": 3,
    "BayerRG8": 1, "BayerGB8": 1, "BayerGR8": 1, "BayerBG8": 1,
}  # fmt: skip


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Calibration(_Strict):
    """Pinhole calibration (ROS CameraInfo conventions), logged as foxglove.CameraCalibration."""

    K: list[float] = Field(min_length=9, max_length=9, description="3x3 row-major intrinsics")
    D: list[float] = Field(default_factory=list, description="distortion coefficients")
    R: list[float] = Field(
        default_factory=lambda: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        min_length=9,
        max_length=9,
    )
    P: list[float] | None = Field(default=None, min_length=12, max_length=12)
    distortion_model: Literal["plumb_bob", "rational_polynomial", "kannala_brandt", "fisheye62"] = (
        "plumb_bob"
    )

    def projection(self) -> list[float]:
        if self.P is not None:
            return list(self.P)
        k = self.K
        return [k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0]


class FakeOptions(_Strict):
    """Fake backend only: its simulated device clock and fault injection."""

    tick_hz: float = Field(1e9, gt=0, description="device timestamp ticks per second")
    clock_offset_s: float = Field(1000.0, description="device clock reading at host start")
    drift_ppm: float = Field(50.0, ge=-1000, le=1000, description="device clock rate error")
    latency_ms: float = Field(2.0, ge=0, le=1000, description="exposure start -> host receive")
    fail_after_frames: int | None = Field(None, ge=0, description="disappear after N frames")
    fail_after_s: float | None = Field(None, ge=0, description="disappear T s after start")
    drop_every: int | None = Field(None, ge=2, description="silently lose every n-th frame")
    seed: int = 0
    latch: bool = Field(True, description="the device clock can be latched on command")
    timestamps: bool = Field(True, description="frames carry device timestamps")
    board: str | None = Field(
        None, description="board.yaml: film this ChArUco board at known poses, not the arm"
    )
    board_views: int = Field(12, ge=1, le=200, description="board poses before the cycle repeats")


class CameraSettings(_Strict):
    """Per-camera fields (also allowed under ``defaults``)."""

    exposure_us: float | None = Field(None, gt=0, le=10_000_000)
    gain_db: float | None = Field(None, ge=0, le=48)
    width: int | None = Field(None, ge=8, le=16384)
    height: int | None = Field(None, ge=8, le=16384)
    pixel_format: PixelFormat | None = None
    calibration: Calibration | None = None
    fake: FakeOptions | None = None


class CameraConfig(CameraSettings):
    name: str = Field(pattern=r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")
    serial: str | None = None


class Preview(_Strict):
    factor: int = Field(8, ge=1, le=64, description="downscale factor (block mean)")
    rate_hz: float = Field(2.0, ge=0, le=120, description="max previews per second per camera")
    format: Literal["png", "jpeg"] = "png"
    jpeg_quality: int = Field(80, ge=10, le=100)


class CamerasConfig(_Strict):
    cameras: list[CameraConfig] = Field(min_length=1, max_length=8)
    defaults: CameraSettings = Field(default_factory=CameraSettings)
    trigger: Literal["software", "free_run"] = "software"
    fps: float = Field(30.0, gt=0, le=1000, description="free-run frame rate")
    image_format: Literal["png", "tiff"] = "tiff"
    png_level: int = Field(1, ge=0, le=9, description="zlib level for PNG frames")
    preview: Preview | None = Field(default_factory=Preview)
    queue_frames: int = Field(16, ge=1, le=1024, description="bounded writer queue per camera")
    writer_threads: int = Field(2, ge=1, le=16)
    trigger_timeout_s: float = Field(2.0, gt=0, le=60, description="triggered frame overdue")
    stop_grace_s: float = Field(
        0.5,
        ge=0,
        le=60,
        description="at the end of a run, wait at most this long for frames already triggered",
    )
    late_ms: float | None = Field(
        None,
        gt=0,
        description="frame later than this after its trigger is 'late' "
        "(default: one sample period of the run)",
    )
    lost_after_s: float = Field(
        3.0, gt=0, le=600, description="no frame for this long while one is due: camera lost"
    )

    @field_validator("cameras")
    @classmethod
    def _unique(cls, v: list[CameraConfig]) -> list[CameraConfig]:
        seen: set[str] = set()
        for c in v:
            if c.name in seen:
                raise ValueError(f"camera name {c.name!r} used twice")
            seen.add(c.name)
        serials = [c.serial for c in v if c.serial is not None]
        if len(serials) != len(set(serials)):
            raise ValueError("a camera serial is used twice")
        return v

    def resolved(self) -> list[ResolvedCamera]:
        """Every camera with defaults applied and built-in defaults filled in."""
        out = []
        for c in self.cameras:
            d: dict[str, Any] = dict(_BUILTIN)
            d.update({k: v for k, v in self.defaults.model_dump().items() if v is not None})
            d.update({k: v for k, v in c.model_dump().items() if v is not None})
            out.append(ResolvedCamera.model_validate(d))
        return out


_BUILTIN: dict[str, Any] = {
    "exposure_us": 10000.0,
    "gain_db": 0.0,
    "width": 1600,
    "height": 1200,
    "pixel_format": "Mono8",
    "fake": {},
}


class ResolvedCamera(_Strict):
    name: str
    serial: str | None = None
    exposure_us: float
    gain_db: float
    width: int
    height: int
    pixel_format: PixelFormat
    calibration: Calibration | None = None
    fake: FakeOptions

    def settings(self) -> dict[str, Any]:
        """The settings the camera is asked for (a device adds what it reports itself)."""
        return {k: getattr(self, k) for k in REQUESTED_SETTINGS}


#: what :meth:`ResolvedCamera.settings` lists, in this order
REQUESTED_SETTINGS = ("exposure_us", "gain_db", "width", "height", "pixel_format")


def default_config() -> CamerasConfig:
    """The paper's pair: two 1600 x 1200 cameras "left" and "right", software-triggered."""
    return CamerasConfig(cameras=[CameraConfig(name="left"), CameraConfig(name="right")])


# --- --camera-opt KEY=VALUE -------------------------------------------------------------------

_TOP_KEYS = {
    "trigger", "fps", "image_format", "png_level", "queue_frames", "writer_threads",
    "trigger_timeout_s", "stop_grace_s", "late_ms", "lost_after_s",
}  # fmt: skip
_CAM_KEYS = set(CameraSettings.model_fields) - {"calibration", "fake"} | {"serial"}
_FAKE_KEYS = set(FakeOptions.model_fields)
_STRING_KEYS = {"serial", "pixel_format", "trigger", "image_format", "format", "board"}


def apply_options(data: dict[str, Any], options: dict[str, str]) -> dict[str, Any]:
    """Apply ``--camera-opt`` overrides to raw config data (before validation).

    Keys: a top-level field (``trigger=free_run``, ``fps=30``, ``image_format=png``), a
    per-camera field for every camera (``exposure_us=5000``) or one camera
    (``right.exposure_us=5000``), ``preview=off`` / ``preview.factor=4``, and fake-backend
    fields (``fail_after_frames=5``, ``right.fail_after_s=0.5``).
    """
    data = {**data, "cameras": [dict(c) for c in data.get("cameras", [])]}
    names = [c.get("name") for c in data["cameras"]]
    for key, raw in options.items():
        where = f"--camera-opt {key}"
        value: Any = raw if key.rsplit(".", 1)[-1] in _STRING_KEYS else _scalar(raw)
        cam: str | None = None
        field = key
        if "." in key:
            head, rest = key.split(".", 1)
            if head == "preview":
                if not isinstance(data.get("preview"), dict):
                    data["preview"] = {}
                data["preview"] = {**data["preview"], rest: value}
                continue
            if head not in names:
                raise InputError(
                    f"no camera named {head!r} (cameras: {', '.join(map(str, names))})",
                    field=where,
                )
            cam, field = head, rest
        if cam is None and field in _TOP_KEYS:
            data[field] = value
        elif cam is None and field == "preview":
            if str(raw).lower() in ("off", "none", "0", "false", "no"):
                data["preview"] = None
            elif str(raw).lower() in ("on", "true", "yes", "1"):
                data["preview"] = {}
            else:
                raise InputError("expected on or off", field=where)
        elif field in _CAM_KEYS or field in _FAKE_KEYS:
            targets = [c for c in data["cameras"] if cam is None or c.get("name") == cam]
            for c in targets:
                if field in _FAKE_KEYS and field not in _CAM_KEYS:
                    c["fake"] = {**(c.get("fake") or {}), field: value}
                else:
                    c[field] = value
        else:
            raise InputError(
                "unknown camera option (see docs/cameras.md: trigger, fps, image_format, "
                "exposure_us, gain_db, width, height, pixel_format, preview, ...)",
                field=where,
            )
    return data


def _scalar(raw: str) -> Any:
    low = raw.strip().lower()
    if low in ("null", "none"):
        return None
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(raw)
    except ValueError:
        pass
    try:
        return float(raw)
    except ValueError:
        return raw


def load_camera_config(
    path: str | Path | None, options: dict[str, str] | None = None
) -> CamerasConfig:
    """Load and validate ``path`` (None: the default pair), then apply ``--camera-opt``."""
    options = dict(options or {})
    if path is None:
        data: dict[str, Any] = default_config().model_dump(exclude_unset=True)
        data["cameras"] = [{"name": "left"}, {"name": "right"}]
        marks: dict = {}
        file = None
    else:
        file = str(path)
        text = read_yaml_file(path, "camera config file")
        data, marks = parse_yaml(text, file=file)
        if not isinstance(data, dict):
            raise InputError("expected a mapping with a 'cameras' list", file=file, line=1)
    if options:
        data = apply_options(data, options)
        try:
            return CamerasConfig.model_validate(data)
        except ValidationError as e:
            err = e.errors(include_url=False)[0]
            loc = "".join(f"[{x}]" if isinstance(x, int) else f".{x}" for x in err["loc"])
            loc = loc.lstrip(".")
            raise InputError(f"{err['msg']} (after --camera-opt)", file=file, field=loc) from None
    cfg = validate_data(data, marks, CamerasConfig, file=file)
    try:
        cfg.resolved()
    except ValidationError as e:  # pragma: no cover - defaults are always complete
        raise InputError(str(e), file=file) from None
    return cfg
