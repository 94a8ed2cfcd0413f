"""Progress notes from the pipeline's stages to whoever listens (the command line's display).

Without a listener a note costs one context-variable lookup: the library itself stays silent.
"""
from __future__ import annotations

import contextlib
import contextvars
from typing import Callable, Iterator

#: the listener of the current context: ``fn(stage, done, total)``
_listener: contextvars.ContextVar[Callable[[str, int | None, int | None], None] | None] = \
    contextvars.ContextVar("feedopt_progress", default=None)


def note(stage: str, done: int | None = None, total: int | None = None) -> None:
    """Tell the listener, if any, that ``stage`` is under way (``done`` of ``total`` steps)."""
    fn = _listener.get()
    if fn is not None:
        fn(stage, done, total)


@contextlib.contextmanager
def listening(fn: Callable[[str, int | None, int | None], None]) -> Iterator[None]:
    """Send the notes of everything run inside the block to ``fn``."""
    token = _listener.set(fn)
    try:
        yield
    finally:
        _listener.reset(token)
