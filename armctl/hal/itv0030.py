"""The ITV0030 serial board backend (work in progress: see docs/wire-protocol.md)."""

from __future__ import annotations

from armctl.errors import InputError


class Itv0030Backend:
    name = "itv0030"
    OPTIONS: dict = {}

    def __init__(self, rig, port: str | None = None, **_kw) -> None:
        if not port:
            raise InputError("backend itv0030 needs --port (a device path or URL)", field="--port")
        raise InputError("backend itv0030 is not finished yet", field="--backend")
