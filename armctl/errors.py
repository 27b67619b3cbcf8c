"""Errors and exit codes shared by the library and the CLI.

Exit codes (documented in the README):
    0   done
    1   failed or aborted (backend fault, interlock, camera loss, ...)
    2   invalid input (bad protocol, arm file, flag value); nothing moved
    129 SIGHUP, 130 SIGINT (Ctrl-C), 143 SIGTERM
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INVALID = 2
EXIT_SIGHUP = 129
EXIT_SIGINT = 130
EXIT_SIGTERM = 143


class ArmctlError(Exception):
    """Base of every error armctl raises on purpose. ``exit_code`` is what the CLI returns."""

    exit_code = EXIT_FAILED


class InputError(ArmctlError):
    """The user's input is invalid. Rendered as one line: ``file:line:col: field: message``."""

    exit_code = EXIT_INVALID

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        line: int | None = None,
        column: int | None = None,
        field: str | None = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.file = file
        self.line = line
        self.column = column
        self.field = field

    def __str__(self) -> str:
        where = ""
        if self.file is not None:
            where = str(self.file)
            if self.line is not None:
                where += f":{self.line}"
                if self.column is not None:
                    where += f":{self.column}"
            where += ": "
        fld = f"{self.field}: " if self.field else ""
        return f"{where}{fld}{self.message}"


class OutOfRangeError(InputError):
    """A value lies outside a calibrated or allowed range (never silently extrapolated)."""


class CommandRejected(ArmctlError):
    """A backend refused a command (out of its range: rejected, never clamped). Raised during
    a run it is a fault, not the user's input: exit 1 through the safe state, log finished."""

    def __init__(self, message: str, *, channel: int | None = None) -> None:
        super().__init__(message)
        self.channel = channel  # 0-based channel of the first refused value


class BackendError(ArmctlError):
    """A pressure backend failed (timeout, lost port, board fault). Runs abort with exit 1."""


class WriteError(ArmctlError):
    """An output could not be written (disk full, file-size limit, I/O error): exit 1."""


class InterlockError(ArmctlError):
    """A measured value crossed a safety limit during a run."""


class RunAborted(ArmctlError):
    """An observer or the log thread reported a fault: the run stops through the safe state."""


class LogWriteFailed(ArmctlError):
    """The log could not be written (disk full, file-size limit, I/O error)."""
