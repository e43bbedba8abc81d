"""The ``colorcal`` command line.

Subcommands: ``demo``, ``simulate``, ``calibrate``, ``apply``, ``batch``,
``drift`` (the last two in `specutils_colorcal.cli_batch`), ``characterize``
(in `specutils_colorcal.cli_characterize`). Exit status 0 on
success, 1 when some frames of a batch failed, 2 for bad input or usage. Errors are
one line on stderr (``colorcal: error: ...``); ``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import traceback
import warnings
from pathlib import Path

__all__ = ["main", "build_parser"]

EXIT_OK, EXIT_PARTIAL, EXIT_USAGE = 0, 1, 2


class _UsageError(Exception):
    """Bad command-line values (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit status 2, always "colorcal: error: ..."
        command = self.prog.partition(" ")[2]
        where = f"{command}: " if command else ""
        self.exit(EXIT_USAGE, f"colorcal: error: {where}{' '.join(message.split())}; see "
                              f"'{self.prog} --help'\n")


# ---------------------------------------------------------------------- option parsing
def _reference(text: str):
    import astropy.units as u

    try:
        parts = [float(p) for p in text.replace(" ", "").split(",")]
    except ValueError:
        raise _UsageError(f"--reference {text!r}: give two wavelengths in Angstrom, "
                          "e.g. --reference 4700,7000") from None
    if len(parts) != 2 or parts[0] == parts[1] or min(parts) <= 0:
        raise _UsageError(f"--reference {text!r}: give two different positive wavelengths "
                          "in Angstrom (first and last pixel), e.g. 4700,7000")
    return parts * u.AA


def _rows(text: str | None):
    if text is None:
        return None
    try:
        start, stop = text.split(":")
        return slice(int(start) if start else None, int(stop) if stop else None)
    except ValueError:
        raise _UsageError(f"--rows {text!r}: give a range A:B of cross-dispersion "
                          "indices, e.g. --rows 100:164") from None


def _quantity(text, unit, option):
    import astropy.units as u

    try:
        q = u.Quantity(text)
    except (TypeError, ValueError):
        raise _UsageError(f"{option} {text!r} is not a number with a unit") from None
    if q.unit == u.dimensionless_unscaled:
        q = q.value * unit
    try:
        return q.to(unit, equivalencies=u.temperature())
    except u.UnitConversionError:
        raise _UsageError(f"{option} {text!r}: unit {q.unit} is not convertible "
                          f"to {unit}") from None


def _print_json(obj) -> None:
    print(json.dumps(obj, indent=None, sort_keys=False, default=float))


# ---------------------------------------------------------------------- simulate
def _cmd_simulate(args) -> int:
    import astropy.units as u

    from .detector import Detector
    from .montecarlo import run_paper_monte_carlo
    from .sensor import resolve_sensor

    sensor = resolve_sensor(args.sensor)
    detector = Detector(well_depth=args.well_depth, read_noise=args.read_noise, bits=args.bits)
    temperature = _quantity(args.temperature, u.K, "--temperature")
    progress = _progress(args.runs, "Monte-Carlo runs", quiet=args.json)
    try:
        result = run_paper_monte_carlo(sensor, detector, runs=args.runs, seed=args.seed,
                                       temperature=temperature, exposures=args.exposures,
                                       pixels_per_colour=args.pixels_per_colour,
                                       progress=progress.update_to)
    finally:
        progress.close()
    summary = result.summary()
    if args.plots is not None:
        from .paper_figures import write_paper_figures

        paths = write_paper_figures(args.plots, sensor, result, detector,
                                    overwrite=args.overwrite, temperature=temperature)
        summary["plots"] = [str(p) for p in paths]
    if args.json:
        _print_json(summary)
        return EXIT_OK
    rows = [
        ("runs", f"{summary['runs']}"),
        ("RV error std over runs", f"{summary['rv_error_std_m_s']:.1f} m/s"),
        ("RV error mean", f"{summary['rv_error_mean_m_s']:.1f} m/s"),
        ("Eq. 14 prediction", f"{summary['rv_error_predicted_m_s']:.1f} m/s"),
        ("std / prediction", f"{summary['ratio_std_to_predicted']:.3f}"),
        ("Cramér-Rao bound", f"{summary['rv_crlb_m_s']:.1f} m/s"),
        ("elapsed", f"{summary['elapsed_s']:.2f} s"),
    ]
    print(f"Paper simulation: {sensor.name}, well {detector.well_depth:g} e-, read noise "
          f"{detector.read_noise:g} e-, {detector.bits} bit, {temperature:g}, "
          f"{args.exposures} exposure(s) x {args.pixels_per_colour} pixel(s) per colour")
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"  {key:<{width}}  {value}")
    for p in summary.get("plots", []):
        print(f"  wrote {p}")
    return EXIT_OK


class _NoProgress:
    def update_to(self, done):
        pass

    def close(self):
        pass


class _Progress:
    """tqdm on a terminal, else nothing (quiet for pipes and --json)."""

    def __init__(self, total, desc):
        from tqdm import tqdm

        self._bar = tqdm(total=total, desc=desc, unit="run", leave=False, file=sys.stderr)

    def update_to(self, done):
        self._bar.update(done - self._bar.n)

    def close(self):
        self._bar.close()


def _progress(total, desc, *, quiet=False):
    if quiet or not sys.stderr.isatty():
        return _NoProgress()
    try:
        return _Progress(total, desc)
    except ImportError:
        return _NoProgress()


# ---------------------------------------------------------------------- calibrate
def _calibrator_from_args(args, reference):
    from .calibrator import ColorFractionCalibrator

    return ColorFractionCalibrator(args.sensor, reference, method=args.method,
                                   degree=args.degree, model=args.model, flux=args.flux)


def _read_frame(path: str, pattern: str | None, flat: str | None):
    from .io import read_bayer_frame

    ccd = read_bayer_frame(path, pattern=pattern)
    if flat is not None:
        from .bayer import flat_correct_bayer

        ccd = flat_correct_bayer(ccd, read_bayer_frame(flat, pattern=pattern))
    return ccd


def _cmd_calibrate(args) -> int:
    import astropy.units as u

    from ._fileio import check_output

    reference = _reference(args.reference)
    rows = _rows(args.rows)
    if args.filters is not None:
        return _cmd_calibrate_sequential(args, reference, rows)
    if args.sensor is None:
        raise _UsageError("calibrate needs --sensor (a Bayer frame) or --filters "
                          "(monochrome frames through filters in turn)")
    if len(args.frames) != 1:
        raise _UsageError("calibrate takes one Bayer frame (several frames need --filters "
                          "for sequential-filter mode, or use 'colorcal batch')")
    for out in (args.output, args.plot):
        if out is not None:
            check_output(out, overwrite=args.overwrite)
    calibrator = _calibrator_from_args(args, reference)
    frame = args.frames[0]
    ccd = _read_frame(frame, args.pattern, args.flat)
    solution = calibrator.fit(ccd, rows=rows, dispersion_axis=args.dispersion_axis,
                              source=os.path.abspath(frame))
    return _report_solution(args, solution, reference, u)


def _cmd_calibrate_sequential(args, reference, rows) -> int:
    """Sequential-filter mode: several monochrome frames, each FILTER a --filters column."""
    import astropy.units as u

    from ._fileio import check_output
    from .calibrator import ColorFractionCalibrator
    from .sequential import FilterSet, SequentialFilterObservation, read_filter_frame

    if len(args.frames) < 2:
        raise _UsageError("--filters (sequential-filter mode) needs at least two frames, "
                          "one per filter")
    for option in ("sensor", "pattern", "flat"):
        if getattr(args, option) is not None:
            raise _UsageError(f"--{option} does not apply with --filters (sequential-filter "
                              "mode); drop it")
    for out in (args.output, args.plot):
        if out is not None:
            check_output(out, overwrite=args.overwrite)
    filters = FilterSet.read(args.filters)
    observation = SequentialFilterObservation([read_filter_frame(f) for f in args.frames],
                                              filters=filters)
    calibrator = ColorFractionCalibrator(filters, reference, method=args.method,
                                         degree=args.degree, model=args.model)
    solution = calibrator.fit(observation, rows=rows, dispersion_axis=args.dispersion_axis,
                              source=", ".join(os.path.abspath(f) for f in args.frames))
    return _report_solution(args, solution, reference, u)


def _report_solution(args, solution, reference, u) -> int:
    if args.output is not None:
        solution.write(args.output, overwrite=args.overwrite)
    if args.plot is not None:
        from ._fileio import atomic_output

        fig = solution.plot()
        with atomic_output(args.plot, overwrite=args.overwrite) as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    rv = float(solution.rv_precision.to_value(u.m / u.s))
    zp = float(solution.zero_point().to_value(u.m / u.s))
    if args.json:
        obj = {"output": args.output, "rv_precision_m_s": rv, "zero_point_m_s": zp,
               "method": solution.quality.get("method"),
               "reduced_chi2": solution.quality.get("reduced_chi2"), "plot": args.plot}
        if solution.drift is not None:
            obj["mode"] = "sequential"
            obj["drift"] = {k: {"factor": f, "sigma": s} for k, (f, s) in solution.drift.items()}
        _print_json(obj)
        return EXIT_OK
    lam = solution.wavelength()
    print(f"wavelength solution ({solution.meta.get('estimator')}): "
          f"{lam[0].value:.3f} .. {lam[-1].value:.3f} Angstrom over {solution.n_pixels} pixels")
    print(f"  RV precision (zero point, 1 sigma)  {rv:.1f} m/s")
    print(f"  zero point vs reference             {zp:.1f} m/s")
    print(f"  reduced chi-square                  {solution.quality.get('reduced_chi2'):.3f}")
    for name, (factor, sigma) in (solution.drift or {}).items():
        print(f"  drift {name:<29} {factor:.5f} +- {sigma:.5f}")
    if args.output is not None:
        print(f"  wrote {args.output}")
    if args.plot is not None:
        print(f"  wrote {args.plot}")
    return EXIT_OK


# ---------------------------------------------------------------------- apply
def _read_spectrum_fits(path: str):
    import astropy.units as u
    import numpy as np
    from astropy.io import fits

    try:
        with fits.open(path) as hdul:
            for hdu in hdul:
                if hdu.data is None:
                    continue
                if isinstance(hdu, (fits.PrimaryHDU, fits.ImageHDU)) and hdu.data.ndim == 1:
                    unit = u.Unit(hdu.header.get("BUNIT", "adu"), parse_strict="silent")
                    return np.array(hdu.data, dtype=float) * unit, hdu.header.copy()
                if isinstance(hdu, fits.BinTableHDU) and "flux" in hdu.columns.names:
                    col = hdu.columns["flux"]
                    unit = u.Unit(col.unit or "adu", parse_strict="silent")
                    return np.array(hdu.data["flux"], dtype=float) * unit, hdu.header.copy()
    except OSError as exc:
        raise _UsageError(f"{path}: not a readable FITS file ({exc})") from None
    raise _UsageError(f"{path}: no 1-D spectrum (a 1-D image HDU or a table with a 'flux' "
                      "column) found")


def _cmd_apply(args) -> int:
    from specutils import Spectrum

    from ._fileio import atomic_output, check_output
    from .solution import ColorWavelengthSolution

    check_output(args.output, overwrite=args.overwrite)
    solution = ColorWavelengthSolution.read(args.solution)
    flux, header = _read_spectrum_fits(args.spectrum)
    if flux.size != solution.n_pixels:
        raise _UsageError(f"{args.spectrum}: the spectrum has {flux.size} pixels, the "
                          f"solution {solution.n_pixels}; extract it from the same frame")
    spectrum = solution.apply_to_spectrum(Spectrum(flux=flux, meta={"header": header}))
    with atomic_output(args.output, overwrite=args.overwrite) as tmp:
        spectrum.write(tmp, format="tabular-fits")
    if args.json:
        _print_json({"output": args.output, "n_pixels": int(flux.size)})
    else:
        print(f"wrote {args.output}: {flux.size} pixels, "
              f"{spectrum.spectral_axis[0]:.3f} .. {spectrum.spectral_axis[-1]:.3f}")
    return EXIT_OK


# ---------------------------------------------------------------------- demo
def _cmd_demo(args) -> int:
    import astropy.units as u
    import numpy as np

    from .calibrator import ColorFractionCalibrator, velocity_zero_point
    from .detector import KAI11002
    from .io import write_bayer_frame
    from .sensor import SensorResponse
    from .simulate import distorted_solutions, simulate_bayer_frame

    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    frame_path, sol_path, qa_path = out / "frame.fits", out / "solution.asdf", out / "qa.png"
    from ._fileio import check_output

    for p in (frame_path, sol_path, qa_path):
        check_output(p, overwrite=args.overwrite)
    sensor = SensorResponse.builtin("kai11002-like")
    truth = distorted_solutions(1, seed=args.seed)[0]
    sim = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=64, seed=args.seed)
    write_bayer_frame(sim.ccd, frame_path, overwrite=args.overwrite)
    if not args.json:
        print(f"simulated a KAI-11002-like raw Bayer frame ({sim.pattern}, "
              f"{sim.ccd.shape[1]} x {sim.ccd.shape[0]} pixels) lit by a 6000 K lamp "
              f"-> {frame_path}")
    from .io import read_bayer_frame

    ccd = read_bayer_frame(frame_path)
    reference = [4700, 7000] * u.AA
    # The demo's lamp is a smooth continuum: the smooth-flux model is the best estimator.
    calibrator = ColorFractionCalibrator(sensor, reference, flux="smooth")
    solution = calibrator.fit(ccd, source=str(frame_path.resolve()))
    solution.write(sol_path, overwrite=args.overwrite)
    from ._fileio import atomic_output

    with atomic_output(qa_path, overwrite=args.overwrite) as tmp:
        solution.plot().savefig(tmp, dpi=110, format="png")
    err = solution.wavelength() - truth
    zp = velocity_zero_point(solution.wavelength(), truth)
    summary = {
        "output": str(sol_path), "plot": str(qa_path), "frame": str(frame_path),
        "rv_precision_m_s": float(solution.rv_precision.to_value(u.m / u.s)),
        "zero_point_error_m_s": float(zp.to_value(u.m / u.s)),
        "rms_error_angstrom": float(np.sqrt(np.mean(err.to_value(u.AA) ** 2))),
        "rms_predicted_angstrom": float(np.sqrt(np.mean(
            solution.wavelength_uncertainty().to_value(u.AA) ** 2))),
        "reduced_chi2": float(solution.quality["reduced_chi2"]),
    }
    if args.json:
        _print_json(summary)
        return EXIT_OK
    print(f"calibrated with the colour-fraction {solution.meta['estimator']} model:")
    print(f"  RV precision (zero point, 1 sigma, from the fit)  "
          f"{summary['rv_precision_m_s']:.0f} m/s")
    print(f"  actual zero-point error against the truth         "
          f"{summary['zero_point_error_m_s']:.0f} m/s")
    print(f"  RMS wavelength error: {summary['rms_error_angstrom']:.4f} Angstrom "
          f"(predicted {summary['rms_predicted_angstrom']:.4f})")
    print(f"  wrote {sol_path} and {qa_path}")
    return EXIT_OK


# ---------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of ``colorcal`` (for documentation and tests)."""
    parser = _Parser(prog="colorcal", description="Wavelength calibration by colour.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)

    p = sub.add_parser("demo", help="simulate a raw Bayer frame and calibrate it")
    p.add_argument("--output-dir", default="colorcal-demo", help="where to write (default "
                   "./colorcal-demo)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("simulate", help="rerun the paper's Monte-Carlo simulation")
    p.add_argument("--sensor", default="kai11002-like", help="built-in name or ECSV file")
    p.add_argument("--runs", type=int, default=1000)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--well-depth", type=float, default=60000.0, help="electrons")
    p.add_argument("--read-noise", type=float, default=30.0, help="electrons")
    p.add_argument("--bits", type=int, default=14)
    p.add_argument("--temperature", default="6000K", help="lamp blackbody, e.g. 3200K")
    p.add_argument("--exposures", type=int, default=1)
    p.add_argument("--pixels-per-colour", type=int, default=1)
    p.add_argument("--plots", default=None, metavar="DIR", help="write Figs. 3, 4, 6, 7, 8")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("calibrate", help="wavelength solution of a broadband exposure")
    p.add_argument("frames", nargs="+", metavar="FRAME")
    p.add_argument("--sensor", default=None, help="built-in name or ECSV file (Bayer frame)")
    p.add_argument("--filters", default=None, metavar="FILTERS.ecsv",
                   help="filter-set ECSV: sequential-filter mode, one monochrome FRAME per "
                   "filter (its FILTER keyword names the column)")
    p.add_argument("--reference", required=True, help="L0,L1 in Angstrom at the first and "
                   "last pixel")
    p.add_argument("--rows", default=None, help="cross-dispersion range A:B of the trace")
    p.add_argument("--dispersion-axis", type=int, choices=(0, 1), default=1)
    p.add_argument("--pattern", default=None, help="CFA pattern (default: BAYERPAT)")
    p.add_argument("--flat", default=None, help="flat-field frame (per-colour normalised)")
    p.add_argument("--degree", type=int, default=3)
    p.add_argument("--model", default="chebyshev",
                   choices=("chebyshev", "legendre", "polynomial", "spline"))
    p.add_argument("--method", default="forward", choices=("forward", "paper"))
    p.add_argument("--flux", default="per-position", choices=("per-position", "smooth"),
                   help="lamp flux along the dispersion: free at every position "
                   "(robust, default) or a smooth spline (continuum lamps: ~30%% lower "
                   "error)")
    p.add_argument("--output", default=None, metavar="SOLUTION.asdf")
    p.add_argument("--plot", default=None, metavar="QA.png")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_calibrate)

    p = sub.add_parser("apply", help="attach a solution to a 1-D spectrum file")
    p.add_argument("solution", metavar="SOLUTION.asdf")
    p.add_argument("spectrum", metavar="SPECTRUM.fits")
    p.add_argument("--output", required=True, metavar="OUT.fits")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_apply)

    from .cli_batch import add_parsers as _add_batch_parsers  # batch, drift

    _add_batch_parsers(sub)
    from .cli_characterize import add_parsers as _add_characterize_parsers  # characterize

    _add_characterize_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``colorcal`` with ``argv`` (default ``sys.argv[1:]``); return the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.version:
        from . import __version__

        print(f"colorcal {__version__}")
        return EXIT_OK
    if args.command is None:
        parser.print_usage(sys.stderr)
        print("colorcal: error: give a subcommand (demo, simulate, calibrate, apply, "
              "batch, drift, characterize)",
              file=sys.stderr)
        return EXIT_USAGE
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = _show_warning
            return args.func(args)
    except Exception as exc:  # noqa: BLE001 - every failure becomes one line
        if args.debug:
            traceback.print_exc()
        if not _is_user_error(exc):
            print(f"colorcal: error: internal error ({type(exc).__name__}: {exc}); rerun "
                  "with --debug and report it", file=sys.stderr)
            return EXIT_USAGE
        print(f"colorcal: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE


def _is_user_error(exc) -> bool:
    import astropy.units as u

    from .exceptions import ColorCalError

    return isinstance(exc, (_UsageError, ColorCalError, ValueError, TypeError, OSError,
                            KeyError, u.UnitsError))


def _one_line(exc) -> str:
    text = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
    return " ".join(text.split()) or type(exc).__name__


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"colorcal: warning: {' '.join(str(message).split())}", file=sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
