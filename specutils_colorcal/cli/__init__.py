"""The ``colorcal`` command line: `main` (the ``colorcal`` command) and `build_parser`.

The parser, the error handling and the exit codes are in `specutils_colorcal.cli.app`,
one module per subcommand beside it. Importing this package has no effect on the process
(it imports neither numpy nor the subcommands); `main`, before it imports them, makes
BLAS use one thread unless a thread count is chosen (`specutils_colorcal.cli.threads`).
"""

from __future__ import annotations

from .threads import single_blas_thread

__all__ = ["main", "build_parser", "EXIT_OK", "EXIT_PARTIAL", "EXIT_USAGE"]

_FROM_APP = ("build_parser",)
_FROM_COMMON = ("EXIT_OK", "EXIT_PARTIAL", "EXIT_USAGE")


def main(argv: list[str] | None = None) -> int:
    """Run ``colorcal`` with ``argv`` (default ``sys.argv[1:]``); return the exit status.

    The ``colorcal`` command. When numpy is not loaded yet and none of
    ``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS`` and ``MKL_NUM_THREADS`` is set, it sets
    ``OPENBLAS_NUM_THREADS=1`` first (kept for the process and its children, as the
    command's own setting); a program that has imported numpy keeps its BLAS as it is.

    Examples
    --------
    >>> from specutils_colorcal.cli import main
    >>> status = main(["--version"])  # doctest: +ELLIPSIS
    colorcal ...
    >>> status
    0
    """
    single_blas_thread()
    from .app import main as run

    return run(argv)


def __getattr__(name):
    if name in _FROM_APP:
        from .app import build_parser

        return build_parser
    if name in _FROM_COMMON:
        from ._common import EXIT_OK, EXIT_PARTIAL, EXIT_USAGE

        return {"EXIT_OK": EXIT_OK, "EXIT_PARTIAL": EXIT_PARTIAL,
                "EXIT_USAGE": EXIT_USAGE}[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
