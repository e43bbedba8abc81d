"""The ``colorcal`` command line: the parser and the run (``colorcal`` itself is
`specutils_colorcal.cli.main`, which calls `main` here).

Each subcommand lives in a module of its own (`specutils_colorcal.cli.simulate`:
``demo``, ``simulate``; `specutils_colorcal.cli.calibrate`: ``calibrate``, ``apply``;
`specutils_colorcal.cli.batch`: ``batch``, ``drift``;
`specutils_colorcal.cli.characterize`: ``characterize``;
`specutils_colorcal.cli.sensors`: ``sensors``, ``filters``; `specutils_colorcal.cli.rv`:
``rv``; `specutils_colorcal.cli.badpix`: ``badpix``;
`specutils_colorcal.cli.simulate_frame`: ``simulate-frame``) and registers itself with
``add_parsers``. Exit status 0 on success, 1 when some frames of a batch failed, 2 for
bad input or usage, 130 after Ctrl-C (128 + the signal after SIGTERM/SIGHUP: temporaries
removed, one line). Errors are one line on stderr (``colorcal: error: ...``);
``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading
import traceback
import warnings

from .._utils.files import remove_temporaries
from .._utils.warn import warn
from .._version import __version__
from . import (badpix, batch, calibrate, characterize, rv, sensors, simulate, simulate_frame,
               stack)
from ._common import (EXIT_OK, EXIT_USAGE, Parser, ascii_fallback, check_working_directory,
                      is_user_error, matplotlib_config, one_line, show_warning)
from ._parse import deprecated_spellings

__all__ = ["main", "build_parser", "EXIT_INTERRUPTED"]

#: Exit status after Ctrl-C (128 + SIGINT), as shells report it.
EXIT_INTERRUPTED = 130

_COMMAND_MODULES = (simulate, simulate_frame, calibrate, batch, characterize, sensors, rv,
                    badpix, stack)


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of ``colorcal`` (for documentation and tests)."""
    parser = Parser(prog="colorcal", description="Wavelength calibration by colour.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", parser_class=Parser)
    for module in _COMMAND_MODULES:
        module.add_parsers(sub)
    _fill_help(parser, "")
    return parser


#: Help of the options many subcommands share, and of the few without their own.
_SHARED_HELP = {
    "--overwrite": "replace existing outputs (only regular files, never an input)",
    "--json": "print one JSON object instead of text",
    "--dispersion-axis": "array axis along which the wavelength changes: 1 (columns, "
                         "FITS NAXIS1; default) or 0 (rows)",
    "--plot": "write a QA figure (PNG) here",
    "--output": "write the result here",
    "--seed": "random seed (reproducible runs)",
    "--n-workers": "worker processes of the local Dask cluster (default: the cores)",
    "--scheduler-file": "scheduler file written by 'dask scheduler --scheduler-file'",
    "--flux": "lamp flux model along the dispersion (one of the choices shown)",
    "--threshold": "usable where the information per Angstrom is at least this times its "
                   "median (default 0.1)",
    "--method": "search of the filter sets: auto, exhaustive or exchange",
    "--runs": "Monte-Carlo runs (default 1000)",
    "--bits": "ADC bits (default 14)",
    "--exposures": "exposures combined (default 1)",
    "--pixels-per-colour": "pixels of each colour summed at every position (default 1)",
    "solution": "solution file (ASDF) from 'colorcal calibrate --output'",
    "spectrum": "1-D spectrum (FITS image or table with a 'flux' column) of that frame",
    "frames": "raw frames (FITS or DSLR raw)",
    "summary": "summary.ecsv of a batch (or its directory)",
}


def _fill_help(parser, name) -> None:
    """Give every option without a help text the shared one (``--help`` lists all)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                _fill_help(sub, f"{name} {sub_name}")
        elif action.help is None and not isinstance(action, argparse._HelpAction):
            key = action.option_strings[-1] if action.option_strings else action.dest
            action.help = _SHARED_HELP.get(key)
    if name and "--debug" not in parser._option_string_actions:  # --debug anywhere
        parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                            help="show tracebacks on errors")


def main(argv: list[str] | None = None) -> int:
    """Run ``colorcal`` with ``argv`` (default ``sys.argv[1:]``); return the exit status.

    `specutils_colorcal.cli.main` (the ``colorcal`` command) chooses the BLAS threads
    first, then calls this.
    """
    ascii_fallback()  # a terminal or pipe that cannot encode Å gets "Angstrom"
    parser = build_parser()
    deprecated_spellings()  # of an earlier command line run in this process: not this one's
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a usage error (said in one line), or --help: the status
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    if args.version:
        print(f"colorcal {__version__}")
        return EXIT_OK
    if args.command is None:
        parser.print_usage(sys.stderr)
        names = ", ".join(sorted(parser._subparsers._group_actions[0].choices))
        print(f"colorcal: error: give a subcommand ({names})", file=sys.stderr)
        return EXIT_USAGE
    with _signals_as_exceptions():
        try:
            return _run(args)
        except KeyboardInterrupt:
            remove_temporaries()
            print("colorcal: interrupted; no partial output was left", file=sys.stderr)
            return EXIT_INTERRUPTED
        except Terminated as exc:
            remove_temporaries()
            print(f"colorcal: terminated by signal {exc.signum}; no partial output was left",
                  file=sys.stderr)
            return 128 + exc.signum


def _run(args) -> int:
    try:
        # astropy's logger replaces warnings.showwarning when astropy is first imported;
        # import it first, so that the CLI's own one-line warnings stay in place.
        import astropy  # noqa: F401

        with warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = show_warning
            for message in deprecated_spellings():
                warn(message, DeprecationWarning)
            check_working_directory()
            matplotlib_config()
            return args.func(args)
    except Exception as exc:  # noqa: BLE001 - every failure becomes one line
        if args.debug:
            traceback.print_exc()
        if not is_user_error(exc):
            print(f"colorcal: error: internal error ({type(exc).__name__}: {exc}); rerun "
                  "with --debug and report it", file=sys.stderr)
            return EXIT_USAGE
        print(f"colorcal: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE


class Terminated(BaseException):
    """Raised in the main thread on SIGTERM/SIGHUP, so that every ``finally`` (temporary
    files, locks, clusters) runs before the process exits."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


@contextlib.contextmanager
def _signals_as_exceptions():
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise Terminated(signum)

    previous = {}
    for name in ("SIGTERM", "SIGHUP"):
        signum = getattr(signal, name, None)
        if signum is not None:
            previous[signum] = signal.signal(signum, handler)
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)
