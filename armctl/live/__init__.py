"""Watch a run live in Foxglove (``--live [HOST:]PORT`` on run, goto and replay).

:mod:`armctl.live.server` mirrors every channel and message of the run's log to a Foxglove
WebSocket server (foxglove-sdk, the ``live`` extra); :mod:`armctl.live.playback` plays a
recorded log to it at its recorded timing (``replay --live --no-backend``);
:mod:`armctl.live.address` parses and judges the address. docs/running.md, "Watch it live".
"""

from armctl.live.address import DEFAULT, LiveAddress, parse_address
from armctl.live.server import LiveServer, live_field, start_live

__all__ = ["DEFAULT", "LiveAddress", "LiveServer", "live_field", "parse_address", "start_live"]
