"""Progress of the long steps inside a library call, told to whoever listens.

A function whose parameter list is the physics of its problem (`characterize_sensor`)
has no room for a progress callback in every inner step. Its inner steps call
`report` instead; inside `reporting_to(callback)` each report calls
``callback(stage, done, total)`` (the command line's tqdm bar), elsewhere it does
nothing. The listener is a `contextvars.ContextVar`: per thread, like the collected
warnings of `specutils_colorcal._utils.warn`.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Callable, Iterator

__all__ = ["report", "reporting_to"]

_LISTENER: contextvars.ContextVar[Callable | None] = contextvars.ContextVar(
    "specutils_colorcal_progress", default=None)


@contextlib.contextmanager
def reporting_to(callback: Callable[[str, int, int | None], None]) -> Iterator[None]:
    """Within the block, every `report` of this thread calls ``callback``."""
    token = _LISTENER.set(callback)
    try:
        yield
    finally:
        _LISTENER.reset(token)


def report(stage: str, done: int, total: int | None = None) -> None:
    """``done`` of ``total`` units of ``stage`` (what runs, in a few words) are done."""
    listener = _LISTENER.get()
    if listener is not None:
        listener(stage, done, total)
