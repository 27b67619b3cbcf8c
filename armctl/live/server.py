"""The live view's server: a Foxglove WebSocket server on its own foxglove-sdk ``Context``,
mirroring everything a :class:`armctl.log.writer.LogWriter` gets.

    live = start_live(parse_address("127.0.0.1:8765"))  # InputError (exit 2): port in use
    live.attach(log)   # every channel, with the log's schema name, encoding and bytes
    ...                # every message: the log's bytes at the log's time
    live.stop()

It is a :class:`armctl.log.writer.LogSink`: the writer calls it from the thread that writes
(the run's log thread; camera previews from the camera writer, at the preview rate), never
from the control loop. ``Channel.log`` hands the bytes to the SDK, whose own threads do the
network I/O; a slow or stuck client loses its oldest data, it never delays the log.

Read-only: no capabilities are advertised (no client publish, services, parameters, asset
fetches): whatever a client sends is refused by the SDK and nothing reaches the run.
Steps, captures, warnings and the exit status go out as server status messages
(:mod:`armctl.live.status`).
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time
from typing import Any

from armctl.errors import InputError
from armctl.live.address import FLAG, LiveAddress
from armctl.live.status import ERROR, INFO, STATUS_TOPICS, WARNING, exit_status, status_of

SERVER_NAME = "armctl"
LAYOUT_DOC = "docs/foxglove/armctl-layout.json"
LINGER_S = 0.25  # at stop, for the SDK's queues to drain to subscribed clients
MISSING_HINT = "needs the foxglove-sdk package: pip install 'armctl[live]'"


def _foxglove() -> Any:
    try:
        import foxglove  # lazy: foxglove's server, an optional dependency, only with --live
    except ImportError:
        raise InputError(MISSING_HINT, field=FLAG) from None
    _quiet(foxglove)
    return foxglove


def _quiet(foxglove: Any) -> None:
    """The SDK prints client trouble (a viewer that vanished, a bad request) to stderr over
    the run's own output; armctl keeps it quiet unless ``FOXGLOVE_LOG_LEVEL`` asks. The
    SDK's setup calls ``logging.basicConfig`` when the root logger has no handler: a
    placeholder handler keeps armctl's logging as it was."""
    root = logging.getLogger()
    placeholder = logging.NullHandler()
    root.addHandler(placeholder)
    try:
        foxglove.set_log_level("CRITICAL")  # the SDK logs nothing at CRITICAL or above
    finally:
        root.removeHandler(placeholder)


def _listener(foxglove: Any, subscribed: threading.Event) -> Any:
    """The SDK's server listener: it only notes that a client subscribed (called from the
    SDK's threads); every other callback is the SDK's do-nothing default."""

    class Subscriptions(foxglove.websocket.ServerListener):
        def on_subscribe(self, client: Any, channel: Any) -> None:
            subscribed.set()

    return Subscriptions()


class LiveServer:
    """A running live view (see the module docstring). Made by :func:`start_live`."""

    def __init__(
        self,
        foxglove: Any,
        context: Any,
        server: Any,
        address: LiveAddress,
        subscribed: threading.Event | None = None,
    ) -> None:
        self._fx = foxglove
        self._subscribed = subscribed or threading.Event()
        self._context = context
        self._server = server
        self.address = address
        self.port = int(server.port)
        self._channels: dict[str, Any] = {}
        self._levels = {
            INFO: foxglove.StatusLevel.Info,
            WARNING: foxglove.StatusLevel.Warning,
            ERROR: foxglove.StatusLevel.Error,
        }
        self._lock = threading.Lock()  # channels are made from more than one writing thread
        self.stopped = False
        self._app_url: str | None = None
        self.messages = 0  # messages handed to the SDK
        self.statuses = 0

    # ------------------------------------------------------------------ where
    @property
    def url(self) -> str:
        return self.address.url(self.port)

    def app_url(self) -> str:
        """The Foxglove web app opening this server, else the ws:// URL (asked once: also
        known once the server has stopped)."""
        if self._app_url is None:
            url = None
            with contextlib.suppress(Exception):
                url = self._server.app_url()
            self._app_url = url or self.url
        return self._app_url

    def describe(self) -> dict[str, str]:
        """The ``live`` field of ``run``/``goto``/``replay --json``: where it was served."""
        return {"url": self.url, "app_url": self.app_url()}

    def start_lines(self) -> list[str]:
        """What a run prints when the server is up: the URL, the layout, the warning of a
        non-loopback bind."""
        lines = [
            f"live: {self.url} (read-only), open {self.app_url()}",
            f"live: in Foxglove, Layout > Import from file... > {LAYOUT_DOC}",
        ]
        warn = self.address.exposed_warning(self.port)
        return [warn, *lines] if warn else lines

    # ------------------------------------------------------------------ LogSink
    def attach(self, log: Any) -> None:
        """Mirror ``log`` (a LogWriter) from now on, with the channels it has already."""
        log.add_sink(self)

    def on_channel(
        self,
        topic: str,
        schema_name: str,
        schema_encoding: str,
        schema_data: bytes,
        message_encoding: str,
        metadata: dict[str, str],
    ) -> None:
        from foxglove.channel import Channel  # lazy: foxglove's server, only with --live

        with self._lock:
            if topic in self._channels or self.stopped:
                return
            schema = self._fx.Schema(name=schema_name, encoding=schema_encoding, data=schema_data)
            self._channels[topic] = Channel(
                topic,
                schema=schema,
                message_encoding=message_encoding,
                context=self._context,
                metadata=dict(metadata),
            )

    def on_message(self, topic: str, data: bytes, log_time_ns: int) -> None:
        ch = self._channels.get(topic)
        if ch is None:
            return
        ch.log(data, log_time=log_time_ns)
        self.messages += 1
        if topic in STATUS_TOPICS:
            st = status_of(topic, data)
            if st is not None:
                self.status(*st)

    def on_close(self, status: dict[str, str]) -> None:
        self.status(*exit_status(status))

    def wait_for_subscriber(self, poll_s: float = 0.1) -> None:
        """Block until a client has subscribed to a channel (a playback with nobody watching
        would be lost). Wakes every ``poll_s`` so signals reach the main thread."""
        while not self._subscribed.wait(poll_s):
            pass

    # ------------------------------------------------------------------ status, stop
    def status(self, message: str, level: str = INFO, status_id: str | None = None) -> None:
        """A line in Foxglove's problems panel (the same id replaces the previous line)."""
        if self.stopped:
            return
        self._server.publish_status(message, self._levels.get(level, self._levels[INFO]),
                                    id=status_id)
        self.statuses += 1

    def stop(self, linger_s: float = LINGER_S) -> None:
        """Close the channels and the server (the port is free when this returns). Once a
        client has subscribed, the SDK is first given ``linger_s`` to send what it holds
        (the last samples, the exit status). Idempotent."""
        with self._lock:
            if self.stopped:
                return
            self.stopped = True
        if self._subscribed.is_set() and linger_s > 0:
            time.sleep(linger_s)
        with self._lock:
            channels, self._channels = list(self._channels.values()), {}
        for ch in channels:
            with contextlib.suppress(Exception):
                ch.close()
        self._server.stop()
        _wait_unbound(self.address.host, self.port)

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def live_field(server: LiveServer | None) -> dict[str, str] | None:
    """``{"url": ws://..., "app_url": ...}`` of a run's live server, None without one."""
    return None if server is None else server.describe()


def _wait_unbound(host: str, port: int, timeout_s: float = 2.0) -> None:
    """The SDK closes its listening socket on its own thread: wait until a new server could
    bind the port (a run that ends can be followed by another on the same port at once)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket(family) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind(("127.0.0.1" if host == "localhost" else host, port))
                return
            except OSError:
                time.sleep(0.005)


def start_live(address: LiveAddress, *, name: str = SERVER_NAME) -> LiveServer:
    """Start the server (before the backend opens and the log exists). InputError (exit 2)
    when foxglove-sdk is missing or the port cannot be bound (in use, not allowed, an
    address this machine does not have)."""
    fx = _foxglove()
    context = fx.Context()
    subscribed = threading.Event()
    try:
        server = fx.start_server(
            name=name,
            host=address.host,
            port=address.port,
            capabilities=[],  # read-only: no client publish, services, parameters, assets
            server_listener=_listener(fx, subscribed),
            context=context,
        )
    except RuntimeError as e:
        why = str(e).removeprefix("FoxgloveError: ")
        if "in use" in why:
            why = f"port {address.port} is in use (another run or viewer?): pick another port"
        raise InputError(f"cannot serve on {address.url()}: {why}", field=FLAG) from None
    return LiveServer(fx, context, server, address, subscribed)
