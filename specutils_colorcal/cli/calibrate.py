"""The ``colorcal calibrate`` and ``colorcal apply`` subcommands."""

from __future__ import annotations

import os

from ._common import (ANGSTROM, EXIT_OK, UsageError, add_calibrator_options, calibrator_from_args,
                      check_paths, file_option, parse_reference, parse_rows, print_json,
                      write_figure)
from ._frames import add_frame_options, frame_settings
from ._parse import wavelength_pair

__all__ = ["add_parsers", "calibrate_inputs", "WCS_KEYS"]


def _cmd_calibrate(args) -> int:
    import astropy.units as u

    reference = parse_reference(args.reference)
    parse_rows(args.rows)  # a malformed --rows is reported before the files are checked
    if args.filters is not None:
        return _cmd_calibrate_sequential(args, reference)
    if args.sensor is None:
        raise UsageError("calibrate needs --sensor (a Bayer frame) or --filters "
                         "(monochrome frames through filters in turn)")
    check_paths(args, inputs=calibrate_inputs(args),
                outputs=[("--output", args.output), ("--plot", args.plot)])
    _check_output_format(args)
    _check_distinct(args.frames)
    calibrator = calibrator_from_args(args, args.sensor, reference)
    frames, rows, trace = _read_frames(args, calibrator, frame_settings(args))
    solution = calibrator.fit(frames, rows=rows, trace=trace,
                              source=", ".join(os.path.abspath(f) for f in args.frames))
    return _report_solution(args, solution, reference, u)


def _read_frames(args, calibrator, settings):
    """(frame or frames, rows, trace) to fit: of each frame only the rows the fit uses
    (`~specutils_colorcal.frames.partial.read_for_fit`: the solution of the whole frames)."""
    from ..frames.calibration import read_reduced_frame
    from ..extract.trace import TraceFit
    from ..frames.partial import read_for_fit

    rows, trace = calibrator.extraction_options.rows, calibrator.extraction_options.trace
    read = [read_for_fit(f, calibrator, **settings) for f in args.frames]
    if len(read) == 1:
        return read[0]
    frames = [frame for frame, _, _ in read]
    if trace is not None:
        return frames, rows, trace
    if rows is None and all(isinstance(t, TraceFit) for _, _, t in read):
        return frames, None, [t for _, _, t in read]  # the trace found in each
    if rows is not None and len({(r.start, r.stop) for _, r, _ in read}) == 1:
        return frames, read[0][1], None
    del frames, read  # frames read in different ways: all of them whole
    return [read_reduced_frame(f, **settings) for f in args.frames], rows, trace


def calibrate_inputs(args) -> list:
    """The input files of ``calibrate`` and ``batch``: frames, sensor, calibration frames."""
    inputs = [("FRAME", f) for f in args.frames]
    inputs += [("--sensor", file_option(args.sensor)),
               ("--filters", getattr(args, "filters", None))]
    inputs += [(f"--{k}", getattr(args, k, None)) for k in ("bias", "dark", "flat", "mask")]
    return inputs


def _cmd_calibrate_sequential(args, reference) -> int:
    """Sequential-filter mode: several monochrome frames, each FILTER a --filters column."""
    import astropy.units as u

    from ..sequential import FilterSet, SequentialFilterObservation, read_filter_frame

    if len(args.frames) < 2:
        raise UsageError("--filters (sequential-filter mode) needs at least two frames, "
                         "one per filter")
    for option in ("sensor", "pattern", "flat", "bias", "dark", "mask", "linearity_limit"):
        if getattr(args, option) is not None:
            flag = "--" + option.replace("_", "-")
            raise UsageError(f"{flag} does not apply with --filters (sequential-filter "
                             "mode); drop it")
    check_paths(args, inputs=calibrate_inputs(args),
                outputs=[("--output", args.output), ("--plot", args.plot)])
    _check_output_format(args)
    _check_distinct(args.frames)
    filters = FilterSet.read(args.filters)
    observation = SequentialFilterObservation([read_filter_frame(f) for f in args.frames],
                                              filters=filters)
    calibrator = calibrator_from_args(args, filters, reference)
    solution = calibrator.fit(observation,
                              source=", ".join(os.path.abspath(f) for f in args.frames))
    return _report_solution(args, solution, reference, u)


def _report_solution(args, solution, reference, u) -> int:
    from ..solution.files import output_format

    if args.output is not None:
        solution.write(args.output, overwrite=args.overwrite, format=args.format)
    if args.plot is not None:
        write_figure(solution.plot(), args.plot, overwrite=args.overwrite)
    rv = float(solution.rv_precision.to_value(u.m / u.s))
    zp = float(solution.zero_point().to_value(u.m / u.s))
    accuracy = solution.rv_accuracy
    acc = None if accuracy is None else float(accuracy.to_value(u.m / u.s))
    if args.json:
        obj = {"output": args.output, "rv_precision_m_s": rv, "rv_accuracy_m_s": acc,
               "sensor_uncertainty": solution.sensor_uncertainty,
               "nuisances": {k: {"value": v, "sigma": s}
                             for k, (v, s) in solution.nuisances.items()},
               "zero_point_m_s": zp,
               "method": solution.quality.get("method"),
               "reduced_chi2": solution.quality.get("reduced_chi2"), "plot": args.plot,
               "excluded": solution.quality.get("excluded"),
               "pattern": solution.meta.get("pattern"),
               "background": solution.meta.get("background")}
        if solution.drift is not None:
            obj["mode"] = "sequential"
            obj["drift"] = {k: {"factor": f, "sigma": s} for k, (f, s) in solution.drift.items()}
        print_json(obj)
        return EXIT_OK
    lam = solution.wavelength()
    print(f"wavelength solution ({solution.meta.get('estimator')}): "
          f"{lam[0].value:.3f} .. {lam[-1].value:.3f} {ANGSTROM} over {solution.n_pixels} pixels")
    print(f"  RV precision (zero point, 1 sigma)  {rv:.1f} m/s")
    if acc is None:
        print("  RV accuracy (with the sensor file)  unknown (systematic: unknown; the "
              "sensor is uncharacterised)")
    else:
        print(f"  RV accuracy (with the sensor file)  {acc:.1f} m/s")
    spline = {k: v for k, v in solution.nuisances.items() if k.startswith("response ")}
    for label, (value, sigma) in solution.nuisances.items():
        if label not in spline:
            print(f"  {label:<35s} {value:.4g} +- {sigma:.2g}")
    if spline:  # one line, not one per spline coefficient (--json has them all)
        top = max(abs(v) for v, _ in spline.values())
        print(f"  {f'response ({len(spline)} coefficients)':<35s} max |log gain| {top:.2g}")
    print(f"  zero point vs reference             {zp:.1f} m/s")
    print(f"  reduced chi-square                  {solution.quality.get('reduced_chi2'):.3f}")
    for line in _extraction_lines(solution):
        print(line)
    for name, (factor, sigma) in (solution.drift or {}).items():
        print(f"  drift {name:<29} {factor:.5f} +- {sigma:.5f}")
    if args.output is not None:
        fits_export = output_format(args.output, args.format) == "fits"
        print(f"  wrote {args.output}" + (" (the FITS -TAB export)" if fits_export else ""))
    if args.plot is not None:
        print(f"  wrote {args.plot}")
    return EXIT_OK


def _extraction_lines(solution) -> list[str]:
    """What the extraction did: pixels excluded, the background (Bayer frames)."""
    lines = []
    excluded = solution.quality.get("excluded")
    if excluded:
        parts = ", ".join(f"{k} {v}" for k, v in excluded.items())
        lines.append(f"  trace pixels excluded               {parts}")
    background = solution.meta.get("background")
    if isinstance(background, list):  # a stack: the first frame's
        background = background[0] if background else None
    if isinstance(background, dict) and background.get("method") == "sidebands":
        levels = " ".join(f"{k} {v:.2f}" for k, v in background.get("level", {}).items())
        lines.append(f"  background (sidebands, per pixel)   {levels}")
    return lines


#: Header keywords of a FITS spectral WCS on axis 1, dropped by ``apply`` (the output's
#: wavelengths come from the solution's table; stale keys would contradict them).
WCS_KEYS = ("CRVAL1", "CDELT1", "CRPIX1", "CTYPE1", "CUNIT1", "CD1_1", "PC1_1", "CROTA1",
            "CNAME1", "SPECSYS", "WCSAXES", "WAT0_001", "WAT1_001", "DC-FLAG", "DISPAXIS")
_AXIS_COLUMNS = ("wavelength", "spectral_axis", "wave", "lambda", "frequency")


def _flux_unit(text, path, where):
    import astropy.units as u

    unit = u.Unit(text, parse_strict="silent")
    if isinstance(unit, u.UnrecognizedUnit):
        raise UsageError(f"{path}: {where} {str(text)!r} is not a unit astropy knows; fix "
                         "the header (e.g. BUNIT = 'adu' or 'electron')")
    return unit


def _numeric(values, path, what):
    import numpy as np

    values = np.asarray(values)
    if values.dtype.kind not in "biuf":
        raise UsageError(f"{path}: the {what} holds {values.dtype.kind!r}-type values, not "
                         "numbers; give a numeric flux")
    return np.array(values, dtype=float)


def _read_spectrum_fits(path: str):
    """(flux, uncertainty or None, header, old wavelength axis or None) of a 1-D spectrum
    FITS file: the first 1-D image HDU (an ``UNCERT`` image of the same length is its
    1-sigma uncertainty) or table with a ``flux`` column (``uncertainty`` column)."""
    import os

    from astropy.io import fits

    try:
        # astropy's own warnings (a truncated file too) go to the process's filters; the
        # truncation is refused from the HDUs' extents
        with fits.open(path, lazy_load_hdus=False) as hdul:
            size = os.path.getsize(path)
            expected = max((info["datLoc"] + info["datSpan"]
                            for info in (hdu.fileinfo() for hdu in hdul) if info), default=0)
            if expected > size:
                raise ValueError(f"the file is truncated: it holds {size} bytes, its headers "
                                 f"announce {expected}")
            for hdu in hdul:
                if hdu.data is None:
                    continue
                header = hdu.header.copy()
                if isinstance(hdu, (fits.PrimaryHDU, fits.ImageHDU)) and hdu.data.ndim == 1:
                    unit = _flux_unit(header.get("BUNIT", "adu"), path, "BUNIT")
                    flux = _numeric(hdu.data, path, "image") * unit
                    unc = None
                    if "UNCERT" in hdul and hdul["UNCERT"].data is not None \
                            and hdul["UNCERT"].data.shape == hdu.data.shape:
                        unc = _numeric(hdul["UNCERT"].data, path, "UNCERT image")
                    axis = next((k for k in ("CTYPE1", "CRVAL1", "CDELT1", "CD1_1")
                                 if k in header), None)
                    return flux, unc, header, axis
                if isinstance(hdu, fits.BinTableHDU) and "flux" in hdu.columns.names:
                    col = hdu.columns["flux"]
                    unit = _flux_unit(col.unit or "adu", path, "the flux column's unit")
                    flux = _numeric(hdu.data["flux"], path, "flux column") * unit
                    unc = None
                    if "uncertainty" in hdu.columns.names:
                        unc = _numeric(hdu.data["uncertainty"], path, "uncertainty column")
                    axis = next((c for c in hdu.columns.names
                                 if c.lower() in _AXIS_COLUMNS), None)
                    return flux, unc, header, axis
    except (OSError, ValueError, TypeError, IndexError, Warning) as exc:  # (Warning: as error)
        if isinstance(exc, UsageError):
            raise
        reason = " ".join(str(exc).split())[:200]
        raise UsageError(f"{path}: not a readable FITS file, or a truncated one ({reason}); "
                         "copy or write it again") from None
    raise UsageError(f"{path}: no 1-D spectrum (a 1-D image HDU or a table with a 'flux' "
                     "column) found")


def _cmd_apply(args) -> int:
    import warnings

    import astropy.units as u

    from .._utils.files import atomic_output
    from ..exceptions import ColorCalWarning
    from ..solution import ColorWavelengthSolution

    check_paths(args, inputs=[("SOLUTION", args.solution), ("SPECTRUM", args.spectrum)],
                outputs=[("--output", args.output)])
    solution = ColorWavelengthSolution.read(args.solution)
    flux, unc, header, axis = _read_spectrum_fits(args.spectrum)
    if flux.size != solution.n_pixels:
        raise UsageError(f"{args.spectrum}: the spectrum has {flux.size} pixels, the "
                         f"solution {solution.n_pixels}; extract it from the same frame")
    if axis is not None:
        warnings.warn(ColorCalWarning(
            f"{args.spectrum} has a wavelength axis already ({axis}); it is replaced by "
            f"the solution {args.solution}"), stacklevel=1)
    for key in WCS_KEYS:
        header.remove(key, ignore_missing=True, remove_all=True)
    if args.linear:
        return _apply_linear(args, solution, flux, unc, header)
    given = [flag for flag, value in (("--step", args.step), ("--object", args.object),
                                      ("--observer", args.observer),
                                      ("--site-name", args.site_name),
                                      ("--instrument", args.instrument),
                                      ("--exptime", args.exptime)) if value is not None]
    if given:
        raise UsageError(f"{', '.join(given)} apply to the --linear output; give --linear")
    lam = solution.wavelength().to(u.AA)
    with atomic_output(args.output, overwrite=args.overwrite) as tmp:
        _write_spectrum_table(tmp, lam, flux, unc, header)
    if args.json:
        print_json({"output": args.output, "n_pixels": int(flux.size), "format": "table"})
    else:
        print(f"wrote {args.output}: {flux.size} pixels, {lam[0].value:.3f} {ANGSTROM} .. "
              f"{lam[-1].value:.3f} {ANGSTROM}")
    return EXIT_OK


def _write_spectrum_table(path, wavelength, flux, unc, header) -> None:
    """``apply``'s table: the file specutils' ``tabular-fits`` writer makes of the
    spectrum on the solution (``header`` in the primary HDU, a ``DATA`` table of
    ``wavelength``, ``flux`` and ``uncertainty``; ``Spectrum.read`` reads it back),
    written with astropy alone: importing specutils (ndcube, matplotlib) took most of
    ``apply``'s start-up."""
    import numpy as np
    from astropy.io import fits

    columns = [fits.Column(name="wavelength", format="D", unit=wavelength.unit.to_string(),
                           array=np.asarray(wavelength.value, dtype=float)),
               fits.Column(name="flux", format="D", unit=flux.unit.to_string("fits"),
                           array=np.asarray(flux.value, dtype=float))]
    if unc is not None:
        columns.append(fits.Column(name="uncertainty", format="D",
                                   unit=flux.unit.to_string("fits"),
                                   array=np.asarray(unc, dtype=float)))
    primary = fits.PrimaryHDU(header=header)
    table = fits.BinTableHDU.from_columns(columns, name="DATA")
    fits.HDUList([primary, table]).writeto(path)


def _apply_linear(args, solution, flux, unc, header) -> int:
    """``apply --linear``: the spectrum resampled onto a linear grid, a 1-D FITS image
    with the BeSS keywords."""
    import astropy.units as u

    from ..solution.linear import bess_keywords, resample_linear, write_linear_fits

    step = None
    if args.step is not None:
        if not args.step > 0:
            raise UsageError(f"--step {args.step:g}: give the grid's step in Angstrom, > 0")
        step = args.step * u.AA
    try:
        keywords = bess_keywords(header, objname=args.object, observer=args.observer,
                                 site=args.site_name, instrument=args.instrument,
                                 exptime=args.exptime)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    spectrum = resample_linear(solution, flux, unc, step=step)
    for key in ("GAIN", "RDNOISE", "NCOMBINE", "DATE-AVG", "MJD-OBS", "MJD-AVG"):
        if key in header and key not in keywords:
            keywords[key] = header[key]
    keywords["HISTORY"] = (f"colorcal apply --linear: {os.path.basename(args.solution)}, "
                           "flux-conserving")[:72]
    write_linear_fits(spectrum, args.output, header=keywords, overwrite=args.overwrite)
    lam = spectrum.spectral_axis.to_value(u.AA)
    if args.json:
        print_json({"output": args.output, "n_pixels": int(flux.size), "format": "linear",
                    "n_bins": int(lam.size), "crval1": float(lam[0]),
                    "cdelt1": float(lam[1] - lam[0])})
    else:
        print(f"wrote {args.output}: {lam.size} bins of {lam[1] - lam[0]:.4f} {ANGSTROM}, "
              f"{lam[0]:.3f} .. {lam[-1]:.3f} {ANGSTROM} (from {flux.size} pixels)")
    return EXIT_OK


def add_parsers(sub) -> None:
    """Register ``calibrate`` and ``apply`` on the ``colorcal`` subparsers ``sub``."""
    p = sub.add_parser("calibrate", help="wavelength solution of a broadband exposure")
    p.add_argument("frames", nargs="+", metavar="FRAME",
                   help="raw frame(s); several Bayer frames of one set-up are fitted "
                   "jointly into one solution")
    p.add_argument("--sensor", default=None, help="built-in name or ECSV file (Bayer frame)")
    p.add_argument("--filters", default=None, metavar="FILTERS.ecsv",
                   help="filter-set ECSV: sequential-filter mode, one monochrome FRAME per "
                   "filter (its FILTER keyword names the column)")
    p.add_argument("--reference", required=True, type=wavelength_pair, metavar="L0,L1",
                   help="L0,L1 in Angstrom at the first and "
                   "last pixel")
    add_calibrator_options(p)
    add_frame_options(p)
    p.add_argument("--output", default=None, metavar="SOLUTION.asdf")
    p.add_argument("--format", default=None, choices=("asdf", "fits"),
                   help="of --output: asdf, the solution (default; every subcommand reads "
                   "it), or fits, its FITS -TAB export for FITS readers (the default for a "
                   ".fits name, with a warning unless given)")
    p.add_argument("--plot", default=None, metavar="QA.png")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_calibrate)

    p = sub.add_parser("apply", help="attach a solution to a 1-D spectrum file")
    p.add_argument("solution", metavar="SOLUTION.asdf")
    p.add_argument("spectrum", metavar="SPECTRUM.fits")
    p.add_argument("--output", required=True, metavar="OUT.fits")
    form = p.add_mutually_exclusive_group()
    form.add_argument("--table", action="store_true",
                      help="a binary table: wavelength, flux, uncertainty per pixel (default)")
    form.add_argument("--linear", action="store_true",
                      help="a 1-D FITS image on a linear wavelength grid (CRVAL1, CDELT1), "
                      "flux-conserving, with the BeSS keywords: for ISIS, BASS, VSpec, BeSS")
    p.add_argument("--step", type=float, default=None, metavar="ANGSTROM",
                   help="step of the --linear grid (default the mean dispersion)")
    p.add_argument("--object", default=None, metavar="NAME",
                   help="OBJNAME (default the header's OBJNAME or OBJECT)")
    p.add_argument("--observer", default=None, metavar="NAME",
                   help="OBSERVER (default the header's)")
    p.add_argument("--site-name", default=None, metavar="NAME",
                   help="BSS_SITE, the observing site (default the header's BSS_SITE, "
                   "SITENAME or OBSERVAT)")
    p.add_argument("--instrument", default=None, metavar="TEXT",
                   help="BSS_INST (default the header's BSS_INST, or TELESCOP + INSTRUME "
                   "+ DETNAM)")
    p.add_argument("--exptime", type=float, default=None, metavar="S",
                   help="EXPTIME, the total exposure (default the header's)")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_apply)


def _check_output_format(args) -> None:
    """The format of ``--output`` (before the fit): a contradiction with ``--format`` is
    a usage error; a ``.fits`` name without ``--format fits`` writes the FITS export,
    which no subcommand reads back as a solution: one warning says so and how to choose."""
    from pathlib import Path

    from .._utils.warn import warn
    from ..solution.files import SUFFIXES, output_format

    if args.output is None:
        if args.format is not None:
            raise UsageError(f"--format {args.format} is the format of --output; give "
                             "--output too")
        return
    try:
        kind = output_format(args.output, args.format)
    except ValueError as exc:
        text = str(exc).replace(f"format={args.format!r}", f"--format {args.format}")
        for name in SUFFIXES:
            text = text.replace(f"format={name!r}", f"--format {name}")
        raise UsageError(f"--output {text.replace(' (or no format)', ' (or no --format)')}") \
            from None
    if kind == "fits" and args.format is None:
        stem = Path(args.output).stem
        warn(f"--output {args.output}: a .fits name writes the solution's FITS -TAB export "
             "(wavelengths for FITS readers), which apply and --reference-solution (batch, "
             "drift) do not read (only the ASDF solution holds the fit); "
             f"name it {stem}.asdf for the solution, or give --format fits to write the "
             "export without this warning")


def _check_distinct(frames) -> None:
    """The same exposure twice in one fit refused (imported here: the frames package is
    not needed by ``apply`` or ``drift``, whose parsers are built from this module)."""
    from ..frames.inputs import check_distinct_exposures

    check_distinct_exposures(frames)
