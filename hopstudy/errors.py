"""User-facing errors: one line each, naming the file, line and reason."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager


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


class RowErrors:
    """The errors of one file's rows, gathered so that every bad row is reported at once (one line each,
    naming its line, in line order) and nothing of the file is used; `limit` keeps a damaged file's list
    readable."""

    def __init__(self, limit: int = 50):
        self.lines: list[tuple[int, str]] = []
        self.limit = limit

    @contextmanager
    def row(self, line: int = 0) -> Iterator[None]:
        """Run the checks of the row on `line`; a HopstudyError is kept and the caller goes on."""
        try:
            yield
        except HopstudyError as exc:
            self.lines.extend((line, text) for text in str(exc).splitlines() or [type(exc).__name__])

    def __bool__(self) -> bool:
        return bool(self.lines)

    def check(self) -> None:
        """Raise every kept error together, if there is one."""
        if not self.lines:
            return
        ordered = [text for _, text in sorted(self.lines, key=lambda kept: kept[0])]
        shown = ordered[: self.limit]
        if len(ordered) > self.limit:
            shown.append(f"... and {len(ordered) - self.limit} more errors in the rows after these")
        raise HopstudyError("\n".join(shown))
