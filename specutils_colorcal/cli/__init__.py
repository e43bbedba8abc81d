"""The ``colorcal`` command line (`main`, `build_parser`); one module per subcommand."""

from ._common import EXIT_OK, EXIT_PARTIAL, EXIT_USAGE
from .main import build_parser, main

__all__ = ["main", "build_parser", "EXIT_OK", "EXIT_PARTIAL", "EXIT_USAGE"]
