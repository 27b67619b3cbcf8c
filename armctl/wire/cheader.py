"""The C header of wire protocol v1, generated from :mod:`armctl.wire.protocol`.

The board firmware (firmware/src/) includes ``wire_protocol.h``; this module is its only
source, so the numbers live in one place. Regenerate after changing protocol.py::

    python -m armctl.wire.cheader > firmware/src/wire_protocol.h

tests/test_firmware_header.py fails when the committed header is out of date.
"""

from __future__ import annotations

import sys

from armctl.wire import protocol as P

GUARD = "ARMCTL_WIRE_PROTOCOL_H"

_GROUPS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    (
        "framing",
        "WP_",
        (
            "PROTOCOL_MAJOR",
            "PROTOCOL_MINOR",
            "HEADER_LEN",
            "CRC_LEN",
            "OVERHEAD",
            "MAX_PAYLOAD",
            "MAX_CHANNELS",
            "DKPA_PER_KPA",
        ),
    ),
    ("commands", "WP_CMD_", ()),  # from COMMAND_NAMES
    ("replies", "WP_", ("REPLY_BIT", "ERROR", "READY")),
    (
        "error codes",
        "WP_",
        (
            "ERR_CRC",
            "ERR_UNKNOWN_COMMAND",
            "ERR_BAD_LENGTH",
            "ERR_OUT_OF_RANGE",
            "ERR_WATCHDOG",
            "ERR_BAD_VALUE",
            "DETAIL_NONE",
        ),
    ),
    ("board flags", "WP_", ("BF_WATCHDOG", "BF_RESET", "BF_FAULT", "BF_VENTED")),
    ("channel flags", "WP_", ("CF_OVERPRESSURE", "CF_STUCK", "CF_NO_SUPPLY", "CF_NO_MONITOR")),
    ("CONFIG range", "WP_", ("WATCHDOG_MIN_MS", "WATCHDOG_MAX_MS")),
)


def _define(name: str, value: int, hex_: bool = False) -> str:
    text = f"0x{value:02X}" if hex_ else str(value)
    return f"#define {name:<32} {text}"


def render() -> str:
    """The header's text (deterministic: the same protocol.py gives the same bytes)."""
    out = [
        "/* Wire protocol v1: GENERATED from armctl/wire/protocol.py by",
        " *   python -m armctl.wire.cheader > firmware/src/wire_protocol.h",
        " * Do not edit; tests/test_firmware_header.py checks that it is current. */",
        f"#ifndef {GUARD}",
        f"#define {GUARD}",
        "",
        _define("WP_SYNC0", P.SYNC[0], True),
        _define("WP_SYNC1", P.SYNC[1], True),
    ]
    for title, prefix, names in _GROUPS:
        out.append(f"\n/* {title} */")
        ids = title not in ("framing", "CONFIG range")
        if prefix == "WP_CMD_":
            for cmd, name in P.COMMAND_NAMES.items():
                out.append(_define(prefix + name, cmd, True))
        for name in names:
            short = name.removeprefix("PROTOCOL_")
            out.append(_define(prefix + short, int(getattr(P, name)), ids))
    out.append("\n/* payload length = A + B * n_channels (requests, then replies) */")
    for cmd, name in P.COMMAND_NAMES.items():
        a, b = P._REQUEST_LEN[cmd]
        out.append(_define(f"WP_REQ_{name}_A", a))
        out.append(_define(f"WP_REQ_{name}_B", b))
    for cmd, (a, b) in P._REPLY_LEN.items():
        name = {P.ERROR: "ERROR", P.READY: "READY"}.get(cmd) or P.COMMAND_NAMES[cmd & 0x7F]
        out.append(_define(f"WP_REP_{name}_A", a))
        out.append(_define(f"WP_REP_{name}_B", b))
    out += ["", f"#endif /* {GUARD} */", ""]
    return "\n".join(out)


def main() -> int:
    sys.stdout.write(render())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
