"""Basler cameras through pypylon (``pip install armctl[basler]``), imported lazily.

pylon's camera emulation (``PYLON_CAMEMU=2`` before pypylon is imported) provides two
cameras, serials 0815-0000/0815-0001, with software triggering; it reports timestamp 0 on
every grab result, which this backend detects and reports as "no device timestamps" (frame
times then come from the host, see :mod:`armctl.cameras.clock`).
"""

from __future__ import annotations

import contextlib
import threading
import time
from typing import Any

from armctl.cameras.base import CameraError, CameraLost, DeviceInfo, Frame
from armctl.cameras.config import ResolvedCamera
from armctl.hal.portlock import claim_device

_LOCK = threading.Lock()

# armctl pixel format -> node symbol candidates (USB3/ace2 names, then GigE names)
_PIXEL = {
    "Mono8": ("Mono8",),
    "Mono10": ("Mono10",),
    "Mono12": ("Mono12",),
    "Mono16": ("Mono16",),
    "RGB8": ("RGB8", "RGB8Packed"),
    "BGR8": ("BGR8", "BGR8Packed"),
    "BayerRG8": ("BayerRG8",),
    "BayerGB8": ("BayerGB8",),
    "BayerGR8": ("BayerGR8",),
    "BayerBG8": ("BayerBG8",),
}


def _pylon():
    try:
        # lazy: pypylon, an optional dependency (Basler cameras only)
        from pypylon import genicam, pylon
    except ImportError as e:
        raise CameraError(
            f"the basler backend needs pypylon ({e}); install it with: pip install 'armctl[basler]'"
        ) from None
    return pylon, genicam


def list_devices() -> list[DeviceInfo]:
    pylon, _ = _pylon()
    with _LOCK:
        devs = pylon.TlFactory.GetInstance().EnumerateDevices()
    out = []
    for d in devs:
        out.append(
            DeviceInfo(
                serial=str(d.GetSerialNumber()),
                model=str(d.GetModelName()),
                vendor=str(d.GetVendorName()) if hasattr(d, "GetVendorName") else "Basler",
                backend="basler",
                name=str(d.GetUserDefinedName()),
                extra={
                    "device_class": str(d.GetDeviceClass()),
                    "friendly_name": str(d.GetFriendlyName()),
                },
            )
        )
    return sorted(out, key=lambda i: i.serial)


def _node(nodemap, *names: str):
    for n in names:
        try:
            node = nodemap.GetNode(n)
        except Exception:  # noqa: BLE001 - genicam raises its own types
            node = None
        if node is not None:
            try:
                # lazy: pypylon, an optional dependency (Basler cameras only)
                from pypylon import genicam

                if genicam.IsAvailable(node):
                    return node
            except Exception:  # noqa: BLE001
                continue
    return None


class BaslerCamera:
    def __init__(self, cfg: ResolvedCamera, device: DeviceInfo) -> None:
        self.cfg = cfg
        self.info = device
        # one camera, one process: claimed when matched (before any log exists), released
        # by close(); another armctl process is PortInUse, exit 2 (armctl.hal.portlock)
        self._claim = claim_device(
            "camera-basler", device.serial, f"camera {cfg.name} ({device.serial})", "--cameras"
        )
        self.tick_hz: float | None = None
        self._cam = None
        self._mode = "software"
        self._applied: dict[str, Any] = {}
        self._latch_nodes: tuple[Any, Any] | None = None
        self._saw_timestamp = False

    def open(self) -> None:
        pylon, genicam = _pylon()
        try:
            with _LOCK:
                tl = pylon.TlFactory.GetInstance()
                di = pylon.DeviceInfo()
                di.SetSerialNumber(self.info.serial)
                cam = pylon.InstantCamera(tl.CreateFirstDevice(di))
            cam.Open()
        except genicam.GenericException as e:
            raise CameraError(
                f"camera {self.cfg.name} ({self.info.serial}): cannot open: {e}"
            ) from None
        self._cam = cam
        try:
            self._configure(genicam)
        except genicam.GenericException as e:
            self.close()
            raise CameraError(f"camera {self.cfg.name}: cannot configure: {e}") from None

    def _set(self, genicam, field: str, names: tuple[str, ...], value: Any) -> None:
        node = _node(self._cam.GetNodeMap(), *names)
        if node is None:
            raise CameraError(f"camera {self.cfg.name}: has no {'/'.join(names)} ({field})")
        if not genicam.IsWritable(node):
            raise CameraError(f"camera {self.cfg.name}: {names[0]} is not writable ({field})")
        if isinstance(value, float) and hasattr(node, "GetInc") and not hasattr(node, "GetEntries"):
            try:
                lo, hi = node.GetMin(), node.GetMax()
            except Exception:  # noqa: BLE001
                lo, hi = None, None
            if lo is not None and not lo <= value <= hi:
                raise CameraError(
                    f"camera {self.cfg.name}: {field}={value} outside the device range [{lo}, {hi}]"
                )
        node.SetValue(value)

    def _configure(self, genicam) -> None:
        c = self.cfg
        nm = self._cam.GetNodeMap()
        fmt = _node(nm, "PixelFormat")
        symbols = list(fmt.GetSymbolics()) if fmt is not None else []
        chosen = next((s for s in _PIXEL[c.pixel_format] if s in symbols), None)
        if chosen is None:
            raise CameraError(
                f"camera {c.name}: pixel_format {c.pixel_format} not supported "
                f"(device offers {', '.join(symbols)})"
            )
        fmt.SetValue(chosen)
        for off in ("OffsetX", "OffsetY"):
            n = _node(nm, off)
            if n is not None and genicam.IsWritable(n):
                n.SetValue(0)
        for field, names, value in (
            ("width", ("Width",), int(c.width)),
            ("height", ("Height",), int(c.height)),
        ):
            node = _node(nm, *names)
            if node is None or not (node.GetMin() <= value <= node.GetMax()):
                lim = f"[{node.GetMin()}, {node.GetMax()}]" if node is not None else "?"
                raise CameraError(
                    f"camera {c.name}: {field}={value} outside the device range {lim}"
                )
            node.SetValue(value)
        self._set(genicam, "exposure_us", ("ExposureTime", "ExposureTimeAbs"), float(c.exposure_us))
        gain = _node(nm, "Gain")
        if gain is not None and genicam.IsWritable(gain):
            self._set(genicam, "gain_db", ("Gain",), float(c.gain_db))
        elif c.gain_db:
            raise CameraError(f"camera {c.name}: gain_db set but the device has no Gain in dB")
        tick = _node(nm, "GevTimestampTickFrequency")
        if tick is not None:
            self.tick_hz = float(tick.GetValue())
        else:
            self.tick_hz = 1e9  # USB3/ace2 timestamps count ns
        latch = _node(nm, "TimestampLatch", "GevTimestampControlLatch")
        value = _node(nm, "TimestampLatchValue", "GevTimestampValue")
        if latch is not None and value is not None:
            self._latch_nodes = (latch, value)

    def start(self, trigger: str, fps: float) -> None:
        pylon, genicam = _pylon()
        nm = self._cam.GetNodeMap()
        self._mode = trigger
        sel = _node(nm, "TriggerSelector")
        if sel is not None:
            sel.SetValue("FrameStart")
        if trigger == "software":
            _node(nm, "TriggerMode").SetValue("On")
            _node(nm, "TriggerSource").SetValue("Software")
        else:
            _node(nm, "TriggerMode").SetValue("Off")
            en = _node(nm, "AcquisitionFrameRateEnable")
            if en is not None:
                en.SetValue(True)
            self._set(
                genicam, "fps", ("AcquisitionFrameRate", "AcquisitionFrameRateAbs"), float(fps)
            )
        self._applied = self._read_settings()
        self._cam.StartGrabbing(pylon.GrabStrategy_OneByOne)

    def trigger(self) -> int:
        pylon, genicam = _pylon()
        cam = self._cam
        try:
            if cam.IsCameraDeviceRemoved():
                raise CameraLost(f"camera {self.cfg.name} ({self.info.serial}) removed")
            cam.WaitForFrameTriggerReady(1000, pylon.TimeoutHandling_Return)
            t0 = time.monotonic_ns()
            cam.ExecuteSoftwareTrigger()
            t1 = time.monotonic_ns()
        except genicam.GenericException as e:
            raise CameraLost(f"camera {self.cfg.name}: trigger failed: {e}") from None
        return (t0 + t1) // 2  # the command reaches the device during the call

    def grab(self, timeout_s: float) -> Frame | None:
        pylon, genicam = _pylon()
        cam = self._cam
        try:
            if cam.IsCameraDeviceRemoved():
                raise CameraLost(f"camera {self.cfg.name} ({self.info.serial}) removed")
            if not cam.IsGrabbing():
                raise CameraLost(f"camera {self.cfg.name}: acquisition stopped")
            res = cam.RetrieveResult(max(1, int(timeout_s * 1000)), pylon.TimeoutHandling_Return)
        except genicam.GenericException as e:
            raise CameraLost(f"camera {self.cfg.name}: grab failed: {e}") from None
        t = time.monotonic_ns()
        if res is None or not res.IsValid():
            return None
        try:
            if not res.GrabSucceeded():
                return Frame(
                    image=None,  # type: ignore[arg-type]
                    t_receive_ns=t,
                    block_id=int(res.BlockID),
                    device_ticks=None,
                    extra={"error": f"{res.ErrorCode:#x} {res.ErrorDescription}"},
                )
            img = res.GetArray().copy()
            ts = int(res.TimeStamp)
            if ts:
                self._saw_timestamp = True
            return Frame(
                image=img,
                t_receive_ns=t,
                block_id=int(res.BlockID),
                device_ticks=ts if (ts or self._saw_timestamp) else None,
            )
        finally:
            res.Release()

    def check(self) -> None:
        try:
            removed = self._cam is not None and self._cam.IsCameraDeviceRemoved()
        except Exception as e:  # noqa: BLE001
            raise CameraLost(f"camera {self.cfg.name}: {e}") from None
        if removed:
            raise CameraLost(f"camera {self.cfg.name} ({self.info.serial}) removed")

    def latch(self) -> tuple[int, int] | None:
        if self._latch_nodes is None:
            return None
        latch, value = self._latch_nodes
        try:
            t0 = time.monotonic_ns()
            latch.Execute()
            t1 = time.monotonic_ns()
            return int(value.GetValue()), (t0 + t1) // 2
        except Exception:  # noqa: BLE001
            return None

    def _read_settings(self) -> dict[str, Any]:
        nm = self._cam.GetNodeMap()
        out: dict[str, Any] = {}
        for key, names in (
            ("exposure_us", ("ExposureTime", "ExposureTimeAbs")),
            ("gain_db", ("Gain",)),
            ("width", ("Width",)),
            ("height", ("Height",)),
            ("pixel_format", ("PixelFormat",)),
            ("fps", ("ResultingFrameRate", "ResultingFrameRateAbs")),
        ):
            node = _node(nm, *names)
            if node is not None:
                with contextlib.suppress(Exception):
                    out[key] = node.GetValue()
        if "pixel_format" in out:
            out["pixel_format"] = self.cfg.pixel_format
        return out

    def settings(self) -> dict[str, Any]:
        return dict(self._applied) or self._read_settings()

    def stop(self) -> None:
        try:
            if self._cam is not None and self._cam.IsGrabbing():
                self._cam.StopGrabbing()
        except Exception:  # noqa: BLE001
            pass

    def close(self) -> None:
        self.stop()
        try:
            if self._cam is not None:
                self._cam.Close()
        except Exception:  # noqa: BLE001
            pass
        claim, self._claim = self._claim, None
        if claim is not None:
            claim.release()
