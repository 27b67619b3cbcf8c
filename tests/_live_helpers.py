"""A real Foxglove WebSocket client for the live-view tests (``websockets``, subprotocol
``foxglove.sdk.v1``): reads serverInfo/advertise, subscribes, decodes the binary frames
(opcode 1, u32 subscription id, u64 log time, payload) and collects status messages."""

from __future__ import annotations

import json
import re
import socket
import struct
import time
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"
_HEAD = struct.Struct("<BIQ")


def decode_frame(frame: bytes) -> tuple[int, int, bytes]:
    """``(subscription id, log time ns, payload)`` of a server MessageData frame."""
    opcode, sub, t = _HEAD.unpack_from(frame)
    assert opcode == 1, f"unexpected binary opcode {opcode}"
    return sub, t, frame[_HEAD.size :]


class LiveClient:
    def __init__(self, port: int, host: str = "127.0.0.1", timeout: float = 10.0) -> None:
        self.ws = connect(  # a server that is gone never answers a close: do not wait long
            f"ws://{host}:{port}", subprotocols=[SUBPROTOCOL], open_timeout=timeout,
            close_timeout=0.5,
        )
        self.ws.__enter__()
        self.server_info: dict[str, Any] = {}
        self.channels: dict[str, dict[str, Any]] = {}  # topic -> advertised channel
        self.by_sub: dict[int, str] = {}  # subscription id -> topic
        self.frames: dict[str, list[tuple[int, bytes]]] = {}  # topic -> [(log time, payload)]
        self.statuses: list[dict[str, Any]] = []
        self.texts: list[dict[str, Any]] = []  # every text message, in order
        self.arrivals: dict[str, list[int]] = {}  # topic -> monotonic ns of each frame
        self.closed = False
        self.auto_subscribe = False  # subscribe to every channel as it is advertised
        self.resubscribed = 0

    # ------------------------------------------------------------------ reading
    def pump(self, timeout: float) -> bool:
        """Handle one message (False on timeout or when the server closed)."""
        try:
            msg = self.ws.recv(timeout=timeout)
        except TimeoutError:
            return False
        except ConnectionClosed:
            self.closed = True
            return False
        if isinstance(msg, bytes):
            sub, t, payload = decode_frame(msg)
            topic = self.by_sub[sub]
            self.frames.setdefault(topic, []).append((t, payload))
            self.arrivals.setdefault(topic, []).append(time.time_ns())
            return True
        obj = json.loads(msg)
        self.texts.append(obj)
        op = obj.get("op")
        if op == "serverInfo":
            self.server_info = obj
        elif op == "advertise":
            for ch in obj["channels"]:
                self.channels[ch["topic"]] = ch
            if self.auto_subscribe:
                self.subscribe([ch["topic"] for ch in obj["channels"]])
        elif op == "status":
            self.statuses.append(obj)
            self._resubscribe(obj.get("message", ""))
        return True

    def until(self, cond: Any, timeout: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout
        while not cond():
            left = deadline - time.monotonic()
            if left <= 0 or self.closed:
                return bool(cond())
            self.pump(min(left, 0.2))
        return True

    def drain(self, quiet_s: float = 0.3, timeout: float = 10.0) -> None:
        """Read until nothing arrives for ``quiet_s``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and self.pump(quiet_s):
            pass

    # ------------------------------------------------------------------ asking
    def subscribe(self, topics: list[str] | None = None) -> None:
        """Subscribe to ``topics`` (default every advertised one; each topic once)."""
        subs = []
        done = set(self.by_sub.values())
        for topic in topics if topics is not None else list(self.channels):
            if topic in done:
                continue
            sid = len(self.by_sub) + 1
            self.by_sub[sid] = topic
            subs.append({"id": sid, "channelId": self.channels[topic]["id"]})
        if subs:
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def _resubscribe(self, message: str) -> None:
        """foxglove-sdk 0.30 can answer a subscription sent right after the channel's
        advertise with "Unknown channel ID: N" while the run registers more channels (a
        race in the SDK, docs/running.md): ask again, as a user reconnecting would."""
        m = re.fullmatch(r"Unknown channel ID: (\d+)", message)
        if not m:
            return
        cid = int(m.group(1))
        subs = [{"id": sid, "channelId": cid} for sid, topic in self.by_sub.items()
                if self.channels.get(topic, {}).get("id") == cid]
        if subs:
            self.resubscribed += 1
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def send_json(self, obj: dict[str, Any]) -> None:
        self.ws.send(json.dumps(obj))

    def send_binary(self, data: bytes) -> None:
        self.ws.send(data)

    def close(self) -> None:
        self.ws.close()

    def abort(self) -> None:
        """Drop the TCP connection without a closing handshake."""
        self.ws.socket.shutdown(socket.SHUT_RDWR)
        self.ws.socket.close()


def port_free(port: int, host: str = "127.0.0.1") -> bool:
    """Whether a new server could listen on ``port`` (SO_REUSEADDR, as servers bind)."""
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        s.bind((host, port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port
