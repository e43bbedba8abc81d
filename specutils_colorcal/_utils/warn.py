"""`warn`: a `ColorCalWarning` attributed to the user's code, whatever the call depth.

A hard-coded ``stacklevel`` is right only for one call path; this walks the stack to
the caller of the outermost frame of the package (so decorators of other libraries
between two package frames, such as ccdproc's logging wrapper, are passed too), and
the warning names the user's line however deep inside the package it was raised
(private).
"""

from __future__ import annotations

import os
import sys
import warnings

from ..exceptions import ColorCalWarning

__all__ = ["warn"]

# The package root (this module lives in its ``_utils`` folder).
_PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep
# Decorators that wrap public functions of the package: frames of theirs right above
# the package's outermost frame are passed too.
_WRAPPERS = (os.path.join("ccdproc", "log_meta.py"), "contextlib.py", "functools.py")


def _in_package(frame) -> bool:
    return os.path.abspath(frame.f_code.co_filename).startswith(_PACKAGE_DIR)


def _is_wrapper(frame) -> bool:
    return frame.f_code.co_filename.endswith(_WRAPPERS)


def warn(message: str, category: type[Warning] = ColorCalWarning) -> None:
    """Issue ``message`` as ``category``, attributed to the caller of the package."""
    frame = sys._getframe(1)  # the caller of warn(): stacklevel 2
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
    warnings.warn(message, category, stacklevel=caller)
