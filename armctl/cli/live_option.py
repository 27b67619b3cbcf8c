"""``--live`` / ``--live-at [HOST:]PORT`` of run, goto and replay: watch in Foxglove.

``--live`` serves on ``127.0.0.1:8765``; ``--live-at HOST:PORT`` on another address (it
implies ``--live``). Two options because the CLI library cannot give one option an optional
value. The server starts before anything is opened (a port in use is exit 2, nothing moved,
no log); the start lines (URL, layout, the warning of a non-loopback bind) go to stderr
once the run is set up. docs/running.md, "Watch it live".
"""

from __future__ import annotations

from typing import Any

import typer

LIVE_HELP = (
    "Watch it live in Foxglove: serve everything the log gets on ws://127.0.0.1:8765 "
    "(read-only; docs/running.md)."
)
LIVE_AT_HELP = (
    "Serve the live view on [HOST:]PORT instead (implies --live; a non-loopback HOST lets "
    "anyone on that network watch)."
)


def live_option() -> Any:
    return typer.Option(False, "--live", help=LIVE_HELP)


def live_at_option() -> Any:
    return typer.Option(None, "--live-at", metavar="[HOST:]PORT", help=LIVE_AT_HELP)


def start_live_server(live: bool, live_at: str | None, release: Any = ()) -> Any:
    """The live server (armctl.live.LiveServer), started and announced, or None without
    --live/--live-at. InputError (exit 2) for a bad address, a port in use or foxglove-sdk
    missing; then the observers in ``release`` (made at set-up, not started) are released."""
    if not live and live_at is None:
        return None
    from armctl.errors import InputError  # lazy: start-up: loaded only when this command runs
    from armctl.live import parse_address, start_live

    try:
        server = start_live(parse_address(live_at))
    except BaseException as e:
        # lazy: start-up: loaded only when this command runs
        from armctl.runner.session import release as release_observers

        release_observers(release)
        if isinstance(e, InputError) and live_at is not None and e.field == "--live":
            e.field = "--live-at"  # the flag the user typed
        raise
    announce(server)
    return server


def announce(server: Any) -> None:
    """The start lines on stderr (nothing without a server)."""
    if server is None:
        return
    from armctl.cli.common import console  # lazy: start-up: loaded only when this command runs

    con = console(stderr=True)
    for line in server.start_lines():
        con.print(line, style="yellow" if line.startswith("warning") else None)


NO_BACKEND_HELP = (
    "With --live: only play the log to the viewer at its recorded timing (--rate, --start, "
    "--end), from when a viewer subscribes; no backend, no new log, nothing moves."
)


def play_to_viewer(
    log: Any,
    live_at: str | None,
    *,
    rate: float,
    start_s: float | None,
    end_s: float | None,
    not_applying: list[str],
) -> dict[str, Any]:
    """``replay LOG --live --no-backend``: the report of playing ``log`` to a new live
    server. ``not_applying``: flags given that a playback cannot honour (InputError)."""
    from armctl.errors import InputError  # lazy: start-up: loaded only when this command runs
    from armctl.live.playback import check_rate, play
    from armctl.log.reader import open_log

    if not_applying:
        raise InputError(
            f"{', '.join(not_applying)} {'does' if len(not_applying) == 1 else 'do'} not apply "
            "to --no-backend (the log is only played to the live viewer)",
            field=not_applying[0],
        )
    check_rate(rate)
    recorded = open_log(log)  # InputError (exit 2) for a missing or non-MCAP file
    server = start_live_server(True, live_at)
    from armctl.cli.common import console  # lazy: start-up: loaded only when this command runs

    console(stderr=True).print("live: waiting for a viewer to subscribe (Ctrl-C to stop)")
    try:
        rep = play(
            recorded, server, rate=rate, start_s=start_s, end_s=end_s,
            wait=server.wait_for_subscriber, url=server.url,
        ).to_dict()
        rep["live"] = server.describe()  # the same field as a run's --json
        return rep
    finally:
        server.stop()


def print_playback(rep: dict[str, Any], con: Any) -> None:
    state = "done" if rep["exit_code"] == 0 else f"stopped ({rep['reason']})"
    con.print(
        f"live playback {state} (exit {rep['exit_code']}): {rep['messages']} messages of "
        f"{rep['topics']} topics, {rep['log_span_s']:.2f} s of the log at x{rep['rate']:g} "
        f"in {rep['duration_s']:.2f} s, served on {rep['url']}"
    )
    if rep.get("truncated"):
        con.print("  the log is truncated: played what it holds")
