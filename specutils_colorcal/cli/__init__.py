"""The ``colorcal`` command line (`main`, `build_parser`); one module per subcommand.

Imported before numpy (as the ``colorcal`` command does), it makes BLAS use one thread
unless a thread count is chosen (`specutils_colorcal.cli.threads`).
"""

from .threads import single_blas_thread

single_blas_thread()

from ._common import EXIT_OK, EXIT_PARTIAL, EXIT_USAGE  # noqa: E402 - after the threads
from .main import build_parser, main  # noqa: E402

__all__ = ["main", "build_parser", "EXIT_OK", "EXIT_PARTIAL", "EXIT_USAGE"]
