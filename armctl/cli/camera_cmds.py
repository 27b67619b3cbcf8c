"""``armctl cameras``: list the cameras each backend can see."""

from __future__ import annotations

import typer

from armctl.cli.common import JSON_HELP, emit


def register(app: typer.Typer) -> None:
    @app.command("cameras", short_help="List connected cameras per backend.")
    def cameras(
        backend: str = typer.Option(
            "all", "--backend", help="fake, basler or all (basler needs armctl[basler])."
        ),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        """List connected cameras (serial, model, vendor) per backend.

        JSON: {"ok", "cameras": [{backend, serial, model, vendor, name, ...}], "count",
        "backends": {name: {"available": bool, "error": str|null, "count": int}}}.
        Exit 1 if a backend asked for by name is unavailable.
        """
        # lazy: start-up: loaded only when this command runs
        from armctl.cameras.base import CameraError
        from armctl.cameras.registry import REGISTRY, list_devices
        from armctl.errors import EXIT_FAILED, InputError

        known = REGISTRY.names()
        names = known if backend == "all" else [backend]
        for n in names:
            if n not in known:
                raise InputError(
                    f"unknown camera backend {n!r} (choose from: {', '.join(known)}, all)",
                    field="--backend",
                )

        found: list[dict] = []
        status: dict[str, dict] = {}
        for n in names:
            try:
                devs = list_devices(n)
            except CameraError as e:
                status[n] = {"available": False, "error": str(e), "count": 0}
                continue
            except Exception as e:  # noqa: BLE001 - a driver failure is reported, not raised
                status[n] = {"available": False, "error": f"{type(e).__name__}: {e}", "count": 0}
                continue
            status[n] = {"available": True, "error": None, "count": len(devs)}
            found.extend(d.as_dict() for d in devs)
        failed = backend != "all" and not status[backend]["available"]
        obj = {"ok": not failed, "cameras": found, "count": len(found), "backends": status}

        def human(con) -> None:  # noqa: ANN001
            from rich.table import Table  # lazy: start-up: loaded only when this command runs

            t = Table("backend", "serial", "model", "vendor", "name")
            for c in found:
                t.add_row(c["backend"], c["serial"], c["model"], c["vendor"], c["name"])
            con.print(t)
            for n, st in status.items():
                if not st["available"]:
                    con.print(f"{n}: unavailable: {st['error']}")

        emit(obj, as_json, human)
        if failed:
            raise typer.Exit(EXIT_FAILED)
