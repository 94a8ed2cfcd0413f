"""Atomic file output: write to a temporary file beside the target, then rename over it.

A failed run therefore never leaves a half-written program where a user expects a whole one.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

_UMASK: int | None = None


def file_mode() -> int:
    """The mode ``open()`` would give a new file: 0o666 less the process's umask.

    mkstemp creates its file 0600 and a rename keeps that mode, which would make every output
    private (a DNC share or a CI step run as another user could not read it). The umask can only
    be read by setting it, so it is read once, set straight back, and cached.
    """
    global _UMASK
    if _UMASK is None:
        mask = os.umask(0)
        os.umask(mask)
        _UMASK = mask
    return 0o666 & ~_UMASK


def atomic_write_text(path: str | Path, text) -> None:
    """Write ``text`` (a string, or an iterable of strings written one after another) to
    ``path`` atomically (same-directory temp file, fsync, rename), with the mode a plain
    ``open(path, "w")`` would have given a new file."""
    atomic_write_files({path: text})


def atomic_write_files(files: dict) -> None:
    """Write every ``path: text`` of ``files`` (text as in :func:`atomic_write_text`) to a
    temp file beside its path, and only when all are written rename each over its path: a
    failure while writing any of them leaves none (a long program's reports are written as
    they are formatted, and its program beside them must not land alone)."""
    done: list[tuple[str, Path]] = []
    try:
        for path, text in files.items():
            p = Path(path)
            fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
            done.append((tmp, p))
            if hasattr(os, "fchmod"):
                os.fchmod(fd, file_mode())
            with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
                for part in ([text] if isinstance(text, str) else text):
                    f.write(part)
                f.flush()
                os.fsync(f.fileno())
        for tmp, p in done:
            os.replace(tmp, p)
    except BaseException:
        for tmp, _ in done:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
        raise
