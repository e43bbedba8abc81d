"""Shared parts of the ``colorcal`` subcommands: option parsing, output, exit codes."""

from __future__ import annotations

import argparse
import json
import sys

__all__ = ["ANGSTROM", "ascii_fallback", "EXIT_OK", "EXIT_PARTIAL", "EXIT_USAGE", "UsageError",
           "Parser", "parse_reference",
           "parse_rows", "parse_quantity", "print_json", "progress_bar", "is_user_error",
           "one_line", "show_warning", "write_figure", "add_calibrator_options",
           "options_from_args", "calibrator_from_args", "trace_options",
           "check_paths", "check_plotting", "check_working_directory", "matplotlib_config",
           "PLOT_OPTIONS", "file_option", "check_range",
           "check_n_workers", "usable_cores",
           "MAX_DEGREE"]

#: Largest polynomial degree of λ(x) an option accepts (a fit of degree 20 already
#: needs thousands of well-exposed pixels; larger ones only cost time before failing).
MAX_DEGREE = 20

EXIT_OK, EXIT_PARTIAL, EXIT_USAGE = 0, 1, 2

#: The one spelling of the Ångström in the commands' text: astropy's unicode unit string
#: (``u.AA.to_string("unicode")``); on a stream that cannot encode it, astropy's plain
#: one, ``Angstrom`` (`ascii_fallback`).
ANGSTROM = "Å"

#: What the text's non-ASCII characters become on a stream that cannot encode them.
_ASCII = {"Å": "Angstrom", "λ": "lambda", "σ": "sigma", "χ": "chi", "Δ": "Delta",
          "μ": "u", "±": "+-", "×": "x", "−": "-", "²": "^2", "°": "deg", "≤": "<=",
          "≥": ">=", "…": "...", "–": "-", "—": "-", "’": "'", "é": "e"}
_ERRORS = "colorcal-ascii"


def _ascii_replace(exc):
    import unicodedata

    if not isinstance(exc, UnicodeEncodeError):
        raise exc
    out = []
    for ch in exc.object[exc.start:exc.end]:
        text = _ASCII.get(ch)
        if text is None:
            base = unicodedata.normalize("NFKD", ch).encode("ascii", "ignore").decode()
            text = base or "?"
        out.append(text)
    return "".join(out), exc.end


def ascii_fallback(*streams) -> None:
    """Let ``streams`` (default stdout and stderr) print what they cannot encode in ASCII
    words (``Å`` -> ``Angstrom``, ``σ`` -> ``sigma``, accents dropped) instead of raising
    `UnicodeEncodeError` (``PYTHONIOENCODING=ascii``, ``LANG=C``). Streams without
    ``reconfigure`` (a test's capture) are left as they are."""
    import codecs

    try:
        codecs.lookup_error(_ERRORS)
    except LookupError:
        codecs.register_error(_ERRORS, _ascii_replace)
    for stream in streams or (sys.stdout, sys.stderr):
        encoding = getattr(stream, "encoding", None)
        if not encoding or not hasattr(stream, "reconfigure"):
            continue
        try:
            "Åλσ".encode(encoding)
        except (UnicodeEncodeError, LookupError):
            stream.reconfigure(errors=_ERRORS)


class UsageError(Exception):
    """Bad command-line values (exit status 2)."""


class Parser(argparse.ArgumentParser):
    """argparse's parser with one-line errors, and required options that an old
    spelling (`~specutils_colorcal.cli._parse.add_option`) may give."""

    def parse_known_args(self, args=None, namespace=None):
        namespace, extras = super().parse_known_args(args, namespace)
        for dest, name in self.__dict__.get("_required_options", ()):
            if getattr(namespace, dest, None) is None:
                self.error(f"the following arguments are required: {name}")
        return namespace, extras

    def error(self, message):  # one line, exit status 2, always "colorcal: error: ..."
        command = self.prog.partition(" ")[2]
        where = f"{command}: " if command else ""
        self.exit(EXIT_USAGE, f"colorcal: error: {where}{' '.join(message.split())}; see "
                              f"'{self.prog} --help'\n")


# ---------------------------------------------------------------------- paths
def file_option(value):
    """``value`` when it names a file (it exists, or has a directory part or a file
    suffix), else None (a built-in name such as ``kai11002-like`` or ``neon``)."""
    import os

    if value is None:
        return None
    text = str(value)
    if os.path.lexists(text) or os.sep in text or os.path.splitext(text)[1] not in ("",):
        return text
    return None


def check_paths(args=None, *, inputs=(), outputs=(), overwrite=None) -> None:
    """The one check of a subcommand's files, before any work is done.

    ``inputs`` and ``outputs`` are ``(option, path)`` pairs (``None`` paths skipped).
    Every input must be an existing regular file (not a directory, FIFO or device);
    every output must be writable (`~specutils_colorcal._utils.files.check_output`: absent,
    or a regular file with ``--overwrite``) and may not resolve to an input or to
    another output of the same command (symbolic and hard links included). A figure
    (``--plot``, ``--plots``) needs matplotlib: without it, a `UsageError` saying how to
    install it (`check_plotting`).
    """
    from .._utils.files import check_distinct, check_input, check_output

    if overwrite is None:
        overwrite = bool(getattr(args, "overwrite", False))
    inputs = [(label, path) for label, path in inputs if path is not None]
    outputs = [(label, _into_directory(args, label, path, inputs))
               for label, path in outputs if path is not None]
    for label, path in outputs:
        if label in PLOT_OPTIONS:
            check_plotting(label, path)
    for label, path in inputs:
        check_input(path, what=f"input ({label})")
    check_distinct(inputs, outputs)
    for label, path in outputs:
        if str(path) == "":
            raise UsageError(f"{label} '': give a file name")
        _check_not_dangling(label, path)
        check_output(path, overwrite=overwrite)


def _check_not_dangling(label: str, path) -> None:
    """A `UsageError` when the output is a symbolic link to nothing: writing "through"
    it would create a file elsewhere, replacing the link would lose it."""
    import os

    if os.path.islink(path) and not os.path.exists(path):
        raise UsageError(f"{label} {path} is a symbolic link to {os.readlink(path)}, which "
                         "does not exist; give another file name or remove the link")


def check_working_directory() -> None:
    """A `UsageError` when the current directory no longer exists (deleted while the
    shell was in it): relative paths mean nothing there."""
    import os

    try:
        os.getcwd()
    except FileNotFoundError:
        raise UsageError("the current directory no longer exists (it was deleted or "
                         "moved); cd into an existing directory and run again") from None


#: The broken cache or configuration directory of matplotlib that `matplotlib_config`
#: replaced by a temporary one in this process (empty: none replaced, or said already).
_MPL_REPLACED: list[str] = []


def _writable_dir(path: str) -> bool:
    import os

    while not os.path.lexists(path):
        parent = os.path.dirname(path)
        if parent == path:
            return False
        path = parent
    return os.path.isdir(path) and os.access(path, os.W_OK | os.X_OK)


def matplotlib_config() -> None:
    """Before matplotlib is imported: when its cache or configuration directory
    (``$XDG_CACHE_HOME/matplotlib``, ``$XDG_CONFIG_HOME/matplotlib``) cannot be made,
    point ``MPLCONFIGDIR`` at a temporary directory (removed at exit), so that
    matplotlib does not print its many-line warning; `check_plotting` then says so in
    one line. Nothing when ``MPLCONFIGDIR`` is set or matplotlib is loaded already."""
    import atexit
    import os
    import shutil
    import tempfile

    if os.environ.get("MPLCONFIGDIR") or "matplotlib" in sys.modules:
        return
    home = os.path.expanduser("~")
    for variable, default in (("XDG_CACHE_HOME", ".cache"), ("XDG_CONFIG_HOME", ".config")):
        base = os.environ.get(variable) or os.path.join(home, default)
        if not _writable_dir(os.path.join(base, "matplotlib")):
            try:
                tmp = tempfile.mkdtemp(prefix="colorcal-matplotlib-")
            except OSError:
                return
            atexit.register(shutil.rmtree, tmp, ignore_errors=True)
            os.environ["MPLCONFIGDIR"] = tmp
            _MPL_REPLACED[:] = [f"{variable}={base}" if os.environ.get(variable) else base]
            return


#: Options whose value is a figure to write.
PLOT_OPTIONS = ("--plot", "--plots")

#: The suffix of the file an output option writes into a directory given with a
#: trailing slash (``--output out/``: ``out/<input's stem><suffix>``), per subcommand.
DIRECTORY_SUFFIXES = {("calibrate", "--output"): ".asdf", ("calibrate", "--plot"): ".png",
                      ("apply", "--output"): ".fits", ("stack", "--output"): ".fits",
                      ("badpix", "--output"): ".fits", ("rv", "--output"): ".ecsv",
                      ("rv", "--plot"): ".png", ("characterize", "--output"): ".ecsv",
                      ("characterize", "--plot"): ".png"}
#: The inputs whose name an output in a directory takes, the first present.
_NAMING_INPUTS = ("SPECTRUM", "FRAME", "SCIENCE", "DARK", "--arc")


def _into_directory(args, label: str, path, inputs) -> str:
    """``path``, or for one ending with a separator (a directory), the file inside it
    named after the command's main input (`DIRECTORY_SUFFIXES`); ``args`` updated."""
    from pathlib import Path

    from .._utils.files import names_directory, output_in_directory

    if not names_directory(path):
        return path
    suffix = DIRECTORY_SUFFIXES.get((getattr(args, "command", None), label))
    named = [p for want in _NAMING_INPUTS for lab, p in inputs if lab == want]
    if suffix is None or not named:
        raise UsageError(f"{label} {path}: names a directory (it ends with '{path[-1]}'); "
                         "give a file name")
    inside = output_in_directory(path, Path(named[0]).stem + suffix, what=label)
    dest = label.lstrip("-").replace("-", "_")
    if args is not None and getattr(args, dest, None) == path:
        setattr(args, dest, inside)
    return inside


def check_plotting(option: str, value) -> None:
    """A `UsageError` when ``option value`` asks for a figure and matplotlib is missing."""
    from .._utils.optional import PLOT_INSTALL, plotting_available

    if value is not None and not plotting_available():
        raise UsageError(f"{option} {value}: figures need matplotlib, which is not "
                         f"installed; install it with: {PLOT_INSTALL} (or leave out {option})")
    if value is not None and _MPL_REPLACED:
        from .._utils.warn import warn

        warn(f"matplotlib's cache directory cannot be made under {_MPL_REPLACED[0]} (not a "
             "writable directory): it is kept in a temporary one for this run; set "
             "MPLCONFIGDIR or fix it to keep it")
        _MPL_REPLACED.clear()


def check_range(value, option: str, low, high, *, what: str = "") -> None:
    """A `UsageError` unless ``low <= value <= high`` (``None`` bounds are open)."""
    import math

    def fmt(v):
        return str(v) if isinstance(v, int) else f"{v:g}"

    bad = isinstance(value, float) and not math.isfinite(value)
    if bad or (low is not None and value < low) or (high is not None and value > high):
        if low is not None and high is not None:
            span = f"{fmt(low)} .. {fmt(high)}"
        else:
            span = f">= {fmt(low)}" if low is not None else f"<= {fmt(high)}"
        raise UsageError(f"{option} {fmt(value)}: give {what or 'a value'} in {span}")


def usable_cores() -> int:
    """The cores this process may run on."""
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - macOS, Windows
        return max(1, os.cpu_count() or 1)


def choose_serial(args, n_frames: int, scheduler, *, verb: str) -> bool:
    """Whether a many-frame command (``batch``, ``rv``) runs in this process; says on
    stderr what it starts (not with ``--json``). The rule:
    `specutils_colorcal.batch.plan.plan_execution`."""
    from ..batch.plan import plan_execution

    plan = plan_execution(n_frames, serial=args.serial, scheduler=scheduler,
                          n_workers=args.n_workers, default_workers=usable_cores(), verb=verb)
    if plan.message and not args.json:
        print(plan.message, file=sys.stderr, flush=True)
    return plan.serial


def check_n_workers(n_workers) -> None:
    """``--n-workers``: 1 .. 4 x the usable cores (more only add memory), or None."""
    if n_workers is None:
        return
    cores = usable_cores()
    if n_workers < 1:
        raise UsageError(f"--n-workers {n_workers}: give a positive number of workers")
    if n_workers > 4 * cores:
        raise UsageError(f"--n-workers {n_workers}: this machine has {cores} usable cores; "
                         f"give at most {4 * cores} workers (each is a process with its own "
                         "memory)")


# ---------------------------------------------------------------------- option parsing
def parse_reference(text, option: str = "--reference"):
    """``--reference L0,L1`` as a Quantity (the value itself when argparse parsed it
    already: `~specutils_colorcal.cli._parse.wavelength_pair`)."""
    import astropy.units as u

    from ._parse import wavelength_pair

    if isinstance(text, u.Quantity):
        return text
    try:
        return wavelength_pair(text)
    except argparse.ArgumentTypeError as exc:
        raise UsageError(f"{option} {exc}") from None


def parse_rows(text):
    """``--rows A:B`` as a slice (None when not given; the slice itself when argparse
    parsed it already: `~specutils_colorcal.cli._parse.row_range`)."""
    from ._parse import row_range

    if text is None or isinstance(text, slice):
        return text
    try:
        return row_range(text)
    except argparse.ArgumentTypeError as exc:
        raise UsageError(f"--rows {exc}") from None


def parse_quantity(text, unit, option):
    import astropy.units as u

    if isinstance(text, u.Quantity):
        return text.to(unit, equivalencies=u.temperature())
    try:
        q = u.Quantity(text)
    except (TypeError, ValueError):
        raise UsageError(f"{option} {text!r} is not a number with a unit") from None
    if q.unit == u.dimensionless_unscaled:
        q = q.value * unit
    try:
        return q.to(unit, equivalencies=u.temperature())
    except u.UnitConversionError:
        raise UsageError(f"{option} {text!r}: unit {q.unit} is not convertible "
                         f"to {unit}") from None


def print_json(obj) -> None:
    print(json.dumps(obj, indent=None, sort_keys=False, default=float))


class NoProgress:
    def update_to(self, done):
        pass

    def describe(self, text):
        pass

    def stage(self, text, done, total):
        pass

    def close(self):
        pass


class Progress:
    """tqdm on a terminal, else nothing (quiet for pipes and --json)."""

    def __init__(self, total, desc, *, unit="run"):
        from tqdm import tqdm

        self._bar = tqdm(total=total, desc=desc, unit=unit, leave=False, file=sys.stderr)

    def update_to(self, done):
        self._bar.update(done - self._bar.n)

    def describe(self, text):
        """Say what the step now running does (the bar's description)."""
        self._bar.set_description_str(text)

    def stage(self, text, done, total):
        """``done`` of ``total`` of the inner step ``text``: a new step restarts the bar
        (a listener of `specutils_colorcal._utils.progress.reporting_to`)."""
        if text != self._bar.desc or total != self._bar.total:
            self._bar.reset(total=total)
            self._bar.set_description_str(text)
        self._bar.update(done - self._bar.n)

    def close(self):
        self._bar.close()


def progress_bar(total, desc, *, quiet=False, unit="run"):
    """A tqdm bar on standard error when it is a terminal (``update_to(done)``,
    ``describe(text)``, ``close()``), else one that shows nothing (pipes, ``--json``)."""
    if quiet or not sys.stderr.isatty():
        return NoProgress()
    try:
        return Progress(total, desc, unit=unit)
    except ImportError:
        return NoProgress()


def is_user_error(exc) -> bool:
    import astropy.units as u

    from ..exceptions import ColorCalError

    return isinstance(exc, (UsageError, ColorCalError, ValueError, TypeError, OSError,
                            KeyError, u.UnitsError))


def one_line(exc) -> str:
    text = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
    return " ".join(text.split()) or type(exc).__name__


def show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"colorcal: warning: {' '.join(str(message).split())}", file=sys.stderr)


def write_figure(figure, path: str, *, overwrite: bool) -> None:
    """Save a matplotlib figure as PNG to ``path``, atomically."""
    from .._utils.files import atomic_output

    with atomic_output(path, overwrite=overwrite) as tmp:
        figure.savefig(tmp, dpi=110, format="png")


def add_calibrator_options(parser, *, estimators: bool = True) -> None:
    """Every option of a `~specutils_colorcal.ColorFractionCalibrator`, each defined here
    once (``calibrate``, ``batch``, ``rv``): the window (``--rows``, ``--trace``,
    ``--trace-width``, ``--dispersion-axis``, ``--pattern``), the rest of the extraction
    (``--background*``, ``--no-reject``, ``--rejection-threshold``,
    ``--compact-sources``), the fit
    (``--degree``, ``--model``, ``--method``, ``--flux``, ``--search-range``,
    ``--nuisance``) and ``--resolution``; `options_from_args` turns them into the
    options objects. Without ``estimators`` (``rv``), ``--method`` and ``--flux`` are
    not offered: the command has one estimator."""
    from ._parse import positive_length, row_range

    parser.add_argument("--rows", default=None, type=row_range,
                        help="cross-dispersion range A:B of the trace")
    parser.add_argument("--trace", default=None, metavar="ROW",
                        help="a straight trace along the dispersion at this row (instead of "
                        "finding it, or of --rows)")
    parser.add_argument("--trace-width", type=int, default=None, metavar="ROWS",
                        help="full width of the window summed about --trace (default: from "
                        "the profile)")
    parser.add_argument("--dispersion-axis", type=int, choices=(0, 1), default=1)
    parser.add_argument("--pattern", default=None,
                        help="CFA pattern replacing BAYERPAT, or 'auto': the one the colours "
                        "fit")
    parser.add_argument("--degree", type=int, default=3,
                        help="degree of the λ(x) polynomial (default 3)")
    parser.add_argument("--model", default="chebyshev",
                        choices=("chebyshev", "legendre", "polynomial", "spline"),
                        help="family of λ(x) (default chebyshev)")
    if estimators:
        parser.add_argument("--method", default="forward", choices=("forward", "paper"),
                            help="estimator: the forward model (default) or the paper's")
        parser.add_argument("--flux", default="per-position",
                            choices=("per-position", "smooth"),
                            help="lamp flux along the dispersion: free at every position "
                            "(robust, default) or a smooth spline (continuum lamps: ~30%% "
                            "lower error)")
    else:  # one estimator (rv): not offered, but an explicit other one is told why not
        parser.add_argument("--method", default="forward", help=argparse.SUPPRESS)
        parser.add_argument("--flux", default="per-position", help=argparse.SUPPRESS)
    parser.add_argument("--search-range", default="50", metavar="ANGSTROM",
                        type=positive_length,
                        help="how far the solution may move from the reference, in "
                        "Angstrom (default 50)")
    parser.add_argument("--background", default="auto",
                        choices=("auto", "sidebands", "fit", "none"),
                        help="background under the trace: measured in sidebands beside it "
                        "when the frame has room (auto, default), sidebands (required), "
                        "fitted as an offset per colour (fit), or none")
    parser.add_argument("--background-gap", type=int, default=None, metavar="ROWS",
                        help="rows between the trace window and a sideband (default: 6 "
                        "profile sigma from the trace centre)")
    parser.add_argument("--background-width", type=int, default=None, metavar="ROWS",
                        help="rows in each sideband (default: the room there, up to 256)")
    parser.add_argument("--no-reject", action="store_true",
                        help="keep every pixel (no rejection of cosmic rays and hot pixels)")
    parser.add_argument("--rejection-threshold", type=float, default=5.0, metavar="SIGMA",
                        help="outlier rejection threshold in sigma (default 5)")
    parser.add_argument("--compact-sources", default="auto", choices=("auto", "off", "force"),
                        help="compact sources on or beside the trace (a slitless frame's "
                        "zero-order image): found and masked when at most two (auto, "
                        "default), kept in (off), or every one found masked (force)")
    parser.add_argument("--nuisance", default=None, metavar="LIST",
                        help="sensor nuisances fitted with the solution, comma-separated "
                        "among gain, tilt, response, shift, crosstalk, crosstalk-slope, "
                        "position, order2 (each with a prior, marginalised into the errors; "
                        "response: a smooth per-colour pixel response along the dispersion; "
                        "order2: second-order light of a 3200 K lamp; default none)")
    parser.add_argument("--resolution", type=float, default=None, metavar="PIXELS",
                        help="FWHM of the line-spread function in pixels: the sensor curves "
                        "are convolved with it before the fit (default none)")


def trace_options(args, rows):
    """(trace, trace_width) of ``--trace ROW`` and ``--trace-width ROWS``."""
    import math

    if args.trace is None:
        if args.trace_width is not None:
            raise UsageError("--trace-width needs --trace ROW (or give --rows A:B)")
        return None, None
    if rows is not None:
        raise UsageError("give --rows A:B or --trace ROW, not both")
    try:
        centre = float(args.trace)
    except ValueError:
        centre = math.nan
    if not math.isfinite(centre) or centre < 0:
        raise UsageError(f"--trace {args.trace!r}: give the row (cross-dispersion index) of "
                         "the trace's centre, e.g. --trace 31.5")
    if args.trace_width is not None and not 2 <= args.trace_width <= 100000:
        raise UsageError(f"--trace-width {args.trace_width}: give a number of rows >= 2")
    return centre, args.trace_width


def _reject(args):
    """``reject`` of ``--no-reject`` and ``--compact-sources``."""
    sources = getattr(args, "compact_sources", "auto")
    if sources == "auto":
        return not args.no_reject
    words = () if args.no_reject else ("outliers",)
    return words + (("all-sources",) if sources == "force" else ())


def options_from_args(args):
    """(`~specutils_colorcal.extract.ExtractionOptions`,
    `~specutils_colorcal.fit.FitOptions`) of the calibrator options, checked (a
    `UsageError` naming the option).

    ``--pattern auto`` is the extraction's ``pattern="auto"``; a pattern given replaces
    the frames' ``BAYERPAT`` when they are read (their offsets and ``ROWORDER`` still
    apply: `~specutils_colorcal.cli._frames.frame_settings`), not the extraction's.
    """
    import astropy.units as u

    from ..extract import ExtractionOptions
    from ..fit.options import FitOptions

    check_range(args.degree, "--degree", 1, MAX_DEGREE, what="a polynomial degree")
    if args.method == "paper" and args.flux != "per-position":
        raise UsageError(f"--flux {args.flux} applies to the forward model only: the paper's "
                         "estimator has no flux model; drop --flux or use --method forward")
    check_range(args.rejection_threshold, "--rejection-threshold", 1e-3, 1e6,
                what="a threshold in sigma")
    for option in ("background_gap", "background_width"):
        value = getattr(args, option)
        if value is not None:
            check_range(value, "--" + option.replace("_", "-"), 0 if option.endswith("gap")
                        else 1, 100000, what="a number of rows")
    search = args.search_range
    if not isinstance(search, u.Quantity):  # a namespace not made by the parser
        search = parse_quantity(search, u.AA, "--search-range")
    rows = parse_rows(args.rows)
    trace, trace_width = trace_options(args, rows)
    auto = args.pattern is not None and args.pattern.strip().lower() == "auto"
    fit_background = args.background == "fit"
    extraction = ExtractionOptions(
        pattern="auto" if auto else None, rows=rows, trace=trace, trace_width=trace_width,
        dispersion_axis=args.dispersion_axis,
        background="none" if fit_background else args.background,
        background_gap=args.background_gap, background_width=args.background_width,
        reject=_reject(args), rejection_threshold=args.rejection_threshold)
    fit = FitOptions(method=args.method, degree=args.degree, model=args.model, flux=args.flux,
                     search_range=search, background_degree=2 if fit_background else None,
                     nuisances=_nuisances(args.nuisance))
    return extraction, fit


def calibrator_from_args(args, sensor, reference):
    """The `~specutils_colorcal.ColorFractionCalibrator` the options describe."""
    from ..calibrate.calibrator import ColorFractionCalibrator

    extraction, fit = options_from_args(args)
    return ColorFractionCalibrator(sensor, reference, resolution=args.resolution,
                                   extraction=extraction, fit=fit)


def _nuisances(text) -> tuple[str, ...]:
    from ..fit.sensor_terms import NUISANCES

    if text is None:
        return ()
    names = tuple(n.strip() for n in str(text).split(",") if n.strip())
    unknown = [n for n in names if n not in NUISANCES]
    if unknown or not names:
        raise UsageError(f"--nuisance {text!r}: give a comma-separated list among "
                         f"{', '.join(NUISANCES)}")
    return names
