"""What a command prints to stdout and stderr.

Text is written as it is: it carries file names, experiment ids and reasons from raw files, so it is
never read as markup or as `:emoji:` codes. A rich renderable (a table) goes through rich, loaded only
then: importing rich costs a short command a noticeable part of its run.
"""

from __future__ import annotations

import sys
from functools import cached_property
from typing import Any, TextIO


class Console:
    """stdout's or stderr's printer, following `sys.stdout`/`sys.stderr` as they are at each print."""

    def __init__(self, stderr: bool = False):
        self.stderr = stderr

    @property
    def file(self) -> TextIO:
        return sys.stderr if self.stderr else sys.stdout

    @property
    def is_terminal(self) -> bool:
        isatty = getattr(self.file, "isatty", None)
        return bool(isatty and isatty())

    def print(self, *objects: Any, sep: str = " ", end: str = "\n", **_style: Any) -> None:
        """Strings as they are (markup, style and highlighting are not applied); anything else by rich."""
        if all(isinstance(o, str) for o in objects):
            self.file.write(sep.join(objects) + end)
        else:
            self._rich.print(*objects, sep=sep, end=end)

    @cached_property
    def _rich(self):
        from rich.console import Console as RichConsole

        width = None if self.is_terminal else 200
        return RichConsole(stderr=self.stderr, highlight=False, soft_wrap=True, width=width)
