"""`warn`: a `ColorCalWarning` attributed to the user's code, whatever the call depth;
`collect_warnings`: the package's warnings of a block, per thread (private).

A hard-coded ``stacklevel`` is right only for one call path; this walks the stack to
the caller of the outermost frame of the package (so decorators of other libraries
between two package frames, such as ccdproc's logging wrapper, are passed too), and
the warning names the user's line however deep inside the package it was raised.

`warnings.catch_warnings` swaps the process's warning filters and ``showwarning``: two
threads inside it at once record each other's warnings and can leave the process with
the other's filters. The package therefore collects its own warnings through a
`contextvars.ContextVar`: inside `collect_warnings` (or a function wrapped by
`attributed_warnings`) `warn` appends to the list of the current thread's (or asyncio
task's) block instead of issuing, so a fit's warnings are its own whatever runs in
other threads, and whatever the filters say. Other libraries' warnings are not
collected: the package avoids them (arguments, `numpy.errstate`, which is per thread)
rather than silencing them.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import os
import sys
import warnings

from ..exceptions import ColorCalWarning

__all__ = ["attributed_warnings", "collect_warnings", "collected_messages", "warn", "warn_now"]

# The package root (this module lives in its ``_utils`` folder).
_PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep
# Decorators that wrap public functions of the package: frames of theirs right above
# the package's outermost frame are passed too.
_WRAPPERS = (os.path.join("ccdproc", "log_meta.py"), "contextlib.py", "functools.py")

# The list the package's warnings go to in the current context (None: issue them).
_COLLECTED: contextvars.ContextVar[list | None] = contextvars.ContextVar(
    "specutils_colorcal_warnings", default=None)


def _in_package(frame) -> bool:
    return os.path.abspath(frame.f_code.co_filename).startswith(_PACKAGE_DIR)


def _is_wrapper(frame) -> bool:
    return frame.f_code.co_filename.endswith(_WRAPPERS)


def _user_frame(frame) -> tuple[int, object]:
    """(stacklevel relative to ``frame``'s callee, the frame it names): the caller of the
    outermost package frame above ``frame``, wrappers right above it passed."""
    level, outermost = 2, 2
    frames = []
    while frame is not None:
        frames.append(frame)
        if _in_package(frame):
            outermost = level
        frame = frame.f_back
        level += 1
    caller = outermost + 1
    while caller - 2 < len(frames) and _is_wrapper(frames[caller - 2]):
        caller += 1
    return caller, (frames[caller - 2] if caller - 2 < len(frames) else None)


def warn(message: str, category: type[Warning] = ColorCalWarning) -> None:
    """Issue ``message`` as ``category``, attributed to the caller of the package (or
    append it to the current thread's `collect_warnings` list)."""
    caller, frame = _user_frame(sys._getframe(1))  # the caller of warn(): stacklevel 2
    records = _COLLECTED.get()
    if records is None:
        warnings.warn(message, category, stacklevel=caller)
        return
    filename = "sys" if frame is None else frame.f_code.co_filename
    lineno = 1 if frame is None else frame.f_lineno
    records.append(warnings.WarningMessage(category(message), category, filename, lineno))


def warn_now(message: str, category: type[Warning] = ColorCalWarning) -> None:
    """Issue ``message`` as ``category`` now, attributed to the caller of the package, also
    inside a `collect_warnings` block: for notes about the session rather than one fit
    (they would otherwise land in whichever fit's quality came first)."""
    caller, _ = _user_frame(sys._getframe(1))
    warnings.warn(message, category, stacklevel=caller)


@contextlib.contextmanager
def collect_warnings():
    """The package's warnings of a block, in the list yielded instead of issued.

    Only the warnings `warn` gives in this thread (this asyncio task) go to the list,
    as `warnings.WarningMessage` objects naming the user's line; the filters are not
    consulted (nothing is left out) and not changed. Blocks nest: the inner one takes
    the warnings while it runs.

    Examples
    --------
    >>> from specutils_colorcal._utils.warn import collect_warnings, warn
    >>> with collect_warnings() as caught:
    ...     warn("the frame is faint")
    >>> [str(w.message) for w in caught]
    ['the frame is faint']
    """
    records: list = []
    token = _COLLECTED.set(records)
    try:
        yield records
    finally:
        _COLLECTED.reset(token)


def collected_messages() -> list[str] | None:
    """The distinct messages collected so far by the innermost `collect_warnings` block
    of this thread, in order (None outside one)."""
    records = _COLLECTED.get()
    if records is None:
        return None
    return list(dict.fromkeys(str(w.message) for w in records))


def attributed_warnings(func):
    """``func`` with the package's warnings of each call collected while it runs, then
    issued to its caller once each (or to the caller's own `collect_warnings` block), also
    when it raises; inside, `collected_messages` gives the call's warnings so far (a fit
    writes them into its solution)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        records: list = []
        token = _COLLECTED.set(records)
        try:
            return func(*args, **kwargs)
        finally:
            _COLLECTED.reset(token)
            for message, category in dict.fromkeys((str(w.message), w.category)
                                                   for w in records):
                warn(message, category)

    return wrapper
