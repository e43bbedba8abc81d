"""One BLAS thread for the command line, unless the user chose otherwise.

The command line's matrix products are small (a few thousand rows by a few columns in
the fit, a few ten thousand by a few hundred in the background surface). OpenBLAS
spreads them over all cores anyway, and its threads wait for each other actively: on a
machine busy with other work, ``colorcal calibrate --rows`` on a 4008 x 2672 frame took
12.6 s with two threads and 3.6 s with one (the same file written). The thread count
is read when numpy loads, so `single_blas_thread` acts only before that, and not when
``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS`` or ``MKL_NUM_THREADS`` is set. It is
called by `specutils_colorcal.cli.main` (the ``colorcal`` command) when it starts, never
on import; programs that import numpy before calling it keep their BLAS as it is.
"""

from __future__ import annotations

import os
import sys

__all__ = ["single_blas_thread", "THREAD_VARIABLES"]

#: Environment variables that choose the BLAS thread count (any of them set: left alone).
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def single_blas_thread(environ=None, modules=None) -> bool:
    """Set ``OPENBLAS_NUM_THREADS=1`` if numpy is not loaded yet and no thread count is
    chosen; return whether it was set.

    Examples
    --------
    >>> from specutils_colorcal.cli.threads import single_blas_thread
    >>> env = {}
    >>> single_blas_thread(env, modules={})
    True
    >>> env
    {'OPENBLAS_NUM_THREADS': '1'}
    >>> single_blas_thread({"OMP_NUM_THREADS": "4"}, modules={})
    False
    >>> single_blas_thread({}, modules={"numpy": None})
    False
    """
    environ = os.environ if environ is None else environ
    modules = sys.modules if modules is None else modules
    if "numpy" in modules or any(name in environ for name in THREAD_VARIABLES):
        return False
    environ["OPENBLAS_NUM_THREADS"] = "1"
    return True
