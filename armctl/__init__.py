"""armctl: run, log, replay and predict experiments on a pneumatic multi-segment soft arm.

The CLI (``armctl``) is a thin layer over this library; everything it does can be imported.
Units at every interface: mm, kPa, s, rad. Log times are int nanoseconds. Chamber order is
segment-major: s1c1, s1c2, s1c3, s2c1, ...
"""

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    # lazy: registry-style attribute: import armctl stays cheap for the CLI
    from armctl.log.reader import open_log

from armctl.version import __version__

__all__ = ["__version__", "open_log"]


def __getattr__(name: str) -> object:
    """``armctl.open_log`` (:func:`armctl.log.reader.open_log`), imported on first use so that
    ``import armctl`` stays cheap for the CLI."""
    if name == "open_log":
        # lazy: registry-style attribute: import armctl stays cheap for the CLI
        from armctl.log.reader import open_log

        return open_log
    raise AttributeError(f"module 'armctl' has no attribute {name!r}")
