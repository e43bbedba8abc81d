"""Atomic output files (private): write to a temporary sibling, then rename."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from .exceptions import OutputExistsError

__all__ = ["atomic_output", "check_output"]


def check_output(path: str | os.PathLike, *, overwrite: bool) -> Path:
    """Return ``path`` as a Path after checking it may be written.

    Raises `OutputExistsError` if it exists and ``overwrite`` is false, and
    `FileNotFoundError`/`PermissionError` naming the directory when it is missing
    or not writable.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise OutputExistsError(f"{path} exists; pass overwrite=True (--overwrite) to replace it")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise FileNotFoundError(f"output directory {parent} does not exist; create it first")
    if not os.access(parent, os.W_OK):
        raise PermissionError(f"output directory {parent} is not writable")
    return path


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, *, overwrite: bool = False):
    """Context manager yielding a temporary path that is renamed to ``path`` on success.

    On any exception the temporary file is removed and ``path`` is untouched, so an
    interrupted write never leaves a half-written output.
    """
    path = check_output(path, overwrite=overwrite)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix + ".part",
                               dir=path.parent)
    os.close(fd)
    os.unlink(tmp)  # writers such as asdf and astropy refuse an existing file
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
