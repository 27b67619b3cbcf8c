"""The protocol's ``cameras:`` block merged with ``armctl run``'s camera flags.

    cameras:
      backend: fake                 # fake | basler (required in the block)
      config: cameras.yaml          # optional, relative to the protocol file
      options: {left.exposure_us: 5000, trigger: free_run}   # optional, like --camera-opt

Precedence, field by field: ``--cameras`` replaces ``backend`` (``--cameras none`` turns the
protocol's cameras off), ``--camera-config`` replaces ``config``, and ``--camera-opt K=V``
replaces the protocol's option ``K`` (the other protocol options stay). Without the block and
without ``--cameras`` a run has no cameras.

:func:`resolve_cameras` validates the result (the camera config file and every option)
without touching a device; a problem that comes from the protocol is an InputError naming
the protocol's file, line and field.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from armctl.cameras.config import load_camera_config
from armctl.errors import InputError
from armctl.protocol.protocol_file import ProtocolFile
from armctl.yamlio import _fmt_loc

_AFTER = " (after --camera-opt)"


@dataclass(frozen=True)
class CameraSetup:
    """The effective camera setup of a run (what the run's metadata records)."""

    backend: str = "none"  # none | fake | basler
    config: Path | None = None  # None: the built-in pair left/right
    options: dict[str, str] = field(default_factory=dict)
    #: where each part came from: "protocol", "command line" or "default"
    source: dict[str, str] = field(default_factory=dict)

    @property
    def enabled(self) -> bool:
        return self.backend != "none"

    def meta(self) -> dict[str, Any]:
        return {
            "backend": self.backend,
            "config": "" if self.config is None else str(self.config.resolve()),
            "options": dict(self.options),
            "source": dict(self.source),
        }


def option_text(value: Any) -> str:
    """A YAML option value as the text ``--camera-opt K=V`` would give."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def _option_loc(key: str) -> tuple[str, ...]:
    return ("cameras", "options", key)


def _at_option(pf: ProtocolFile, key: str, message: str) -> InputError:
    loc = _option_loc(key)
    line, col = pf.marks.get((*loc, "__key__")) or pf.where(loc)
    return InputError(message, file=pf.file, line=line, column=col, field=_fmt_loc(loc))


def _protocol_config(pf: ProtocolFile, rel: str) -> Path:
    p = pf.resolve_path(rel)
    if not p.exists():
        raise pf.error(
            f"camera config file {rel!r} not found (looked for {p})", ("cameras", "config")
        )
    if p.is_dir():
        raise pf.error(f"camera config file {rel!r} is a directory ({p})", ("cameras", "config"))
    return p


def resolve_cameras(
    pf: ProtocolFile,
    cameras: str | None = None,
    camera_config: str | Path | None = None,
    camera_opts: dict[str, str] | None = None,
    *,
    check: bool = True,
) -> CameraSetup:
    """The effective cameras of a run of ``pf`` with the command line's camera flags
    (``cameras=None``: not given). With ``check`` the camera configuration is loaded and
    validated (no device is touched). Raises InputError."""
    spec = pf.model.cameras
    cli_opts = {str(k): str(v) for k, v in (camera_opts or {}).items()}
    # lazy: the camera registry imports numpy; a protocol loads without it
    from armctl.cameras.registry import check_camera_kind

    kind = None if cameras is None else check_camera_kind(str(cameras))
    if kind == "none":
        if camera_config is not None or cli_opts:
            raise InputError(
                "--camera-config/--camera-opt given but --cameras is none", field="--cameras"
            )
        return CameraSetup(source={"backend": "command line" if spec else "default"})
    if kind is None and spec is None:
        if camera_config is not None or cli_opts:
            raise InputError(
                "--camera-config/--camera-opt need --cameras fake|basler "
                "(or a cameras: block in the protocol)",
                field="--cameras",
            )
        return CameraSetup(source={"backend": "default"})

    source: dict[str, str] = {}
    backend = kind if kind is not None else spec.backend  # type: ignore[union-attr]
    source["backend"] = "command line" if kind is not None else "protocol"
    config: Path | None = None
    if camera_config is not None:
        config = Path(camera_config)
        source["config"] = "command line"
    elif spec is not None and spec.config is not None:
        config = _protocol_config(pf, spec.config)
        source["config"] = "protocol"
    else:
        source["config"] = "default"
    proto_opts = {}
    if spec is not None:
        proto_opts = {str(k): option_text(v) for k, v in spec.options.items()}
    options = {k: v for k, v in proto_opts.items() if k not in cli_opts}
    from_protocol = set(options)
    options.update(cli_opts)
    for k in options:
        source[f"options.{k}"] = "protocol" if k in from_protocol else "command line"
    setup = CameraSetup(backend, config, options, source)
    if check:
        _check(pf, setup, from_protocol)
    return setup


def _check(pf: ProtocolFile, setup: CameraSetup, from_protocol: set[str]) -> None:
    """Load the camera configuration; blame the option (or file) that breaks it."""
    try:
        load_camera_config(setup.config, setup.options)
        return
    except InputError as e:
        first = e
    load_camera_config(setup.config, {})  # the file itself: its own file, line and field
    items = list(setup.options.items())
    for i in range(1, len(items) + 1):
        try:
            load_camera_config(setup.config, dict(items[:i]))
        except InputError as e:
            key = items[i - 1][0]
            if key not in from_protocol:
                raise  # a --camera-opt: named as such
            msg = e.message.removesuffix(_AFTER)
            if e.field and not e.field.startswith("--camera-opt"):
                msg += f" (camera config field {e.field})"
            raise _at_option(pf, key, msg) from None
    raise first  # pragma: no cover - some prefix of the options fails when all of them do


def check_options_syntax(pf: ProtocolFile) -> None:
    """Option keys are non-empty text and values single YAML scalars (load-time check)."""
    spec = pf.model.cameras
    if spec is None:
        return
    for key, value in spec.options.items():
        if not str(key).strip():
            raise _at_option(pf, key, "a camera option needs a name")
        if isinstance(value, (dict, list)):
            raise _at_option(
                pf,
                key,
                "a camera option takes one value (text, number, true/false or null), "
                "written like --camera-opt KEY=VALUE: use dotted keys (left.exposure_us: 5000)",
            )
