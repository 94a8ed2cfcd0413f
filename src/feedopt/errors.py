"""User-facing errors: anything a user can fix by editing an input file or an option.

The CLI prints these as one line and exits 1; any other exception is a bug in feedopt.
"""
from __future__ import annotations


class FeedoptError(Exception):
    """An error in the user's input or options, with a message that says how to fix it."""


class InputError(FeedoptError):
    """An error located in an input file, formatted as ``file:line: message``."""

    def __init__(self, path: str, line: int | None, message: str):
        self.path = str(path)
        self.line = line
        self.message = message
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")

    def __reduce__(self):
        # rebuilt from its own arguments (it crosses from `--jobs` workers to the parent)
        return (type(self), (self.path, self.line, self.message))
