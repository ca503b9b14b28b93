"""User-facing errors: one line naming the file, line and reason."""

from __future__ import annotations


class HopstudyError(Exception):
    """An error the user can act on; the CLI prints it as one line and exits non-zero."""


class WarehouseBusy(HopstudyError):
    """Another hopstudy process holds the warehouse."""


class NoWarehouse(HopstudyError):
    """No warehouse where the command looked (only `plan`, `demo` and `import` make one)."""


class WarehouseWriteError(HopstudyError):
    """A write to the warehouse failed (disk full, I/O error, a value the table refuses); nothing was written."""


def at(path: object, line: int | None, reason: str) -> HopstudyError:
    """Build an error message of the form `path:line: reason` (line omitted when unknown)."""
    where = f"{path}:{line}" if line is not None else f"{path}"
    return HopstudyError(f"{where}: {reason}")


def first_line(exc: BaseException) -> str:
    """An exception's message cut to its first line (its type's name when the message is empty)."""
    lines = str(exc).strip().splitlines()
    return lines[0] if lines else type(exc).__name__
