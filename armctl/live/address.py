"""Where the live view listens: ``--live [HOST:]PORT`` (default ``127.0.0.1:8765``).

Loopback by default. Any other address must be typed out (``--live 0.0.0.0:8765``) and the
run prints a one-line warning (:data:`EXPOSED_WARNING`): the server has no authentication, so
anyone who can reach that address can watch.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass

from armctl.errors import InputError

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
DEFAULT = f"{DEFAULT_HOST}:{DEFAULT_PORT}"
FLAG = "--live"


@dataclass(frozen=True)
class LiveAddress:
    host: str  # an IP literal, or "localhost"
    port: int  # 0: a free port, read back from the server

    @property
    def loopback(self) -> bool:
        if self.host == "localhost":
            return True
        return ipaddress.ip_address(self.host).is_loopback

    def url(self, port: int | None = None) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port if port is None else port}"

    def exposed_warning(self, port: int | None = None) -> str | None:
        """The one-line warning of a non-loopback bind, else None."""
        if self.loopback:
            return None
        return (
            f"warning: --live {self.host}: the live view is served without authentication on "
            f"{self.url(port)}: anyone on that network can watch this run (read-only)"
        )


def parse_address(text: str | None) -> LiveAddress:
    """``PORT``, ``HOST:PORT`` or ``[IPv6]:PORT`` (None or empty: the default)."""
    text = (text or "").strip() or DEFAULT
    if text.startswith("["):  # [::1]:8765
        host, sep, port = text[1:].partition("]:")
        if not sep:
            raise _bad(text)
    elif text.count(":") == 1:
        host, _, port = text.partition(":")
        host = host or DEFAULT_HOST
    elif ":" not in text:
        host, port = DEFAULT_HOST, text
    else:
        raise _bad(text)
    if host != "localhost":
        try:
            host = str(ipaddress.ip_address(host))
        except ValueError:
            raise InputError(
                f"{host!r} is not an IP address (give 127.0.0.1, 0.0.0.0 or an interface's "
                "address)",
                field=FLAG,
            ) from None
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise InputError(f"port must be a number 0-65535, got {port!r}", field=FLAG)
    return LiveAddress(host, int(port))


def _bad(text: str) -> InputError:
    return InputError(f"expected [HOST:]PORT (e.g. {DEFAULT}), got {text!r}", field=FLAG)
