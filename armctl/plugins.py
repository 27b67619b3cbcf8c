"""Named implementations imported lazily, extendable by other packages (python-can style).

    BACKENDS = Registry("armctl.backends", {"fake": "armctl.hal.fake:FakeBackend"}, ...)
    BACKENDS.names()        # built-ins and installed plugins, sorted
    BACKENDS.load("fake")   # imports armctl.hal.fake only now; InputError for unknown names

Another package adds an implementation without forking armctl by declaring an entry point in
the group (``pyproject.toml``)::

    [project.entry-points."armctl.backends"]
    mydaq = "mydaq.backend:MyDaqBackend"

Groups: ``armctl.backends`` (pressure backends, :mod:`armctl.hal.registry`), ``armctl.cameras``
(camera backends, :mod:`armctl.cameras.registry`), ``armctl.trackers`` (marker trackers,
:mod:`armctl.trackers`), ``armctl.live_steps`` (live segments such as closed-loop goto steps,
:data:`armctl.runner.setup.LIVE_STEPS`). Built-in names win over plugins of the same name.
Entry points are looked up only when a name is not built in or the full list is asked for.
"""

from __future__ import annotations

import importlib
from typing import Any

from armctl.errors import InputError


class Registry:
    """Names -> ``"module:attribute"`` (or ``"module"``), loaded on first use."""

    def __init__(self, group: str, builtins: dict[str, str], *, what: str, field: str) -> None:
        self.group = group
        self.builtins = builtins
        self.what = what  # "backend", "camera backend", "tracker" (for messages)
        self.field = field  # the CLI flag errors name
        self._plugins: dict[str, Any] | None = None

    def plugins(self) -> dict[str, Any]:
        """Installed entry points of the group (name -> EntryPoint), read once."""
        if self._plugins is None:
            # lazy: the installed plugins are looked up on first use only
            from importlib.metadata import entry_points

            self._plugins = {
                ep.name: ep for ep in entry_points(group=self.group) if ep.name not in self.builtins
            }
        return self._plugins

    def names(self) -> list[str]:
        return sorted({*self.builtins, *self.plugins()})

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and (name in self.builtins or name in self.plugins())

    def load(self, name: str) -> Any:
        """The object registered as ``name``. InputError (naming ``field``) if unknown or if
        a plugin fails to import."""
        target = self.builtins.get(name)
        if target is not None:
            module, _, attr = target.partition(":")
            obj = importlib.import_module(module)
            return getattr(obj, attr) if attr else obj
        ep = self.plugins().get(name)
        if ep is None:
            raise InputError(
                f"unknown {self.what} {name!r} (available: {', '.join(self.names())})",
                field=self.field,
            )
        try:
            return ep.load()
        except Exception as e:  # noqa: BLE001 - a broken plugin is the user's input problem
            raise InputError(
                f"{self.what} {name!r} from plugin {ep.value!r} failed to load: "
                f"{type(e).__name__}: {e}",
                field=self.field,
            ) from None
