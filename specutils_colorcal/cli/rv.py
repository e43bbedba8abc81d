"""The ``colorcal rv`` subcommand: self-calibrated radial velocities of science frames."""

from __future__ import annotations

import sys

from ._common import (EXIT_OK, EXIT_PARTIAL, UsageError, add_calibrator_options,
                      calibrator_from_args, check_n_workers, check_paths, choose_serial,
                      file_option, parse_reference, print_json, progress_bar, write_figure)
from ._frames import add_frame_options, frame_settings
from ._parse import positive_length, positive_velocity, wavelength_pair

__all__ = ["add_parsers"]


def _wavelength_unit(text: str):
    import argparse

    import astropy.units as u

    try:
        unit = u.Unit(text)
        unit.to(u.AA)
    except (ValueError, u.UnitsError):
        raise argparse.ArgumentTypeError(f"{text!r}: give a wavelength unit, e.g. Angstrom "
                                         "or nm") from None
    return unit


def _parse_site(text: str):
    import astropy.units as u
    from astropy.coordinates import EarthLocation

    try:
        parts = [float(p) for p in text.replace(" ", "").split(",")]
    except ValueError:
        parts = []
    if len(parts) not in (2, 3) or not -90 <= parts[0] <= 90:
        raise UsageError(f"--site {text!r}: give LAT,LON[,HEIGHT] in degrees (east positive) "
                         "and metres, e.g. --site 28.7606,-17.8792,2396")
    height = parts[2] if len(parts) == 3 else 0.0
    return EarthLocation.from_geodetic(lon=parts[1] * u.deg, lat=parts[0] * u.deg,
                                       height=height * u.m)


def _read_template(args):
    """The `~specutils_colorcal.rv.Template` of ``--template``, checked: a wavelength unit
    stated (or ``--template-unit``), a flux with lines, and the spectrum's range covered."""
    import astropy.units as u
    import numpy as np

    from ..rv import Template, read_template
    from ..rv.template import stated_unit

    unit = stated_unit(args.template)
    if unit is None and args.template_unit is None:
        raise UsageError(f"--template {args.template}: its wavelengths have no unit; give "
                         "--template-unit (Angstrom, nm, ...) or write the unit into the file "
                         "(TUNITn of the wavelength column, CUNIT1 of an image)")
    if args.template_unit is not None and unit and u.Unit(unit) != args.template_unit:
        raise UsageError(f"--template-unit {args.template_unit}: the template states "
                         f"{unit}; leave out --template-unit")
    spectrum = read_template(args.template, unit=args.template_unit)
    flux = np.asarray(u.Quantity(spectrum.flux).value, dtype=float)
    finite = flux[np.isfinite(flux)]
    if finite.size < 10 or np.ptp(finite) <= 0 or np.max(np.abs(finite)) == 0:
        what = "zero" if finite.size and np.max(np.abs(finite)) == 0 else "constant"
        raise UsageError(f"--template {args.template}: its flux is {what} (or has under 10 "
                         "finite samples); an RV template needs a spectrum with lines")
    try:
        template = Template.from_spectrum(spectrum, normalize=not args.template_normalized,
                                          fwhm=args.template_fwhm, name=args.template)
    except ValueError as exc:
        raise UsageError(f"--template {args.template}: {exc}") from None
    _check_coverage(args, template)
    return template


def _check_coverage(args, template) -> None:
    """A `UsageError` when the template does not cover the frames' ``--reference`` range
    (widened by ``--velocity-range``): no frame could be measured."""
    c_km_s = 299792.458
    lo, hi = sorted(args.reference.to_value("Angstrom"))
    span = float(args.velocity_range.to_value("km/s")) / c_km_s
    t_lo, t_hi = template.range
    if t_hi < lo * (1 - span) or t_lo > hi * (1 + span):
        raise UsageError(f"--template {args.template} covers {t_lo:.1f}-{t_hi:.1f} "
                         f"Angstrom, the frames (--reference) {lo:.1f}-{hi:.1f}: give a "
                         "template of these wavelengths")


def _options(args):
    """(calibrator, template, rv options, location) of the command line, checked."""
    if args.method != "forward" or args.flux != "per-position":
        raise UsageError("rv fits the forward model with a per-position flux (a smooth flux "
                         "is biased by the star's lines): leave out --method and --flux")
    if args.site is not None and args.observatory is not None:
        raise UsageError("give --site or --observatory, not both")
    if args.no_barycentric and (args.site is not None or args.observatory is not None):
        raise UsageError("--no-barycentric skips the correction; drop --site/--observatory")
    if args.scheduler is not None and args.scheduler_file is not None:
        raise UsageError("give --scheduler or --scheduler-file, not both")
    if args.serial and (args.scheduler is not None or args.scheduler_file is not None):
        raise UsageError("--serial runs in this process; drop --scheduler/--scheduler-file")
    if args.continuum_degree < 0:
        raise UsageError(f"--continuum-degree {args.continuum_degree}: give 0 or more")
    calibrator = calibrator_from_args(args, args.sensor, parse_reference(args.reference))
    template = _read_template(args)
    options = {"continuum_degree": args.continuum_degree,
               "velocity_range": args.velocity_range}
    if args.no_telluric_mask:
        options["telluric_bands"] = None
    location = None if args.site is None else _parse_site(args.site)
    return calibrator, template, options, location


def _cmd_rv(args) -> int:
    import numpy as np

    from .._utils.files import atomic_output
    from ..rv import measure_rv_files, plot_rv_series

    check_paths(args, inputs=[*(("SCIENCE", f) for f in args.frames),
                              ("--sensor", file_option(args.sensor)),
                              ("--template", args.template)],
                outputs=[("--output", args.output), ("--plot", args.plot)])
    from ..frames.inputs import check_distinct_exposures

    check_distinct_exposures(args.frames)
    check_n_workers(args.n_workers)
    calibrator, template, options, location = _options(args)
    scheduler = args.scheduler if args.scheduler is not None else args.scheduler_file
    serial = choose_serial(args, len(args.frames), scheduler, verb="measuring")
    bar = progress_bar(len(args.frames), "frames", quiet=args.json)
    try:
        table = measure_rv_files(
            args.frames, calibrator=calibrator, template=template,
            calibration=frame_settings(args), barycentric=not args.no_barycentric,
            site=location if location is not None else args.observatory,
            rv_options=options, client=scheduler, n_workers=args.n_workers, serial=serial,
            progress=lambda done, total, row: bar.update_to(done))
    finally:
        bar.close()
    if args.output is not None:
        with atomic_output(args.output, overwrite=args.overwrite) as tmp:
            table.write(tmp, format="ascii.ecsv")
    ok = np.array([str(s) == "ok" for s in table["status"]], dtype=bool)
    if args.plot is not None and ok.any():
        write_figure(plot_rv_series(table), args.plot, overwrite=args.overwrite)
    failed = [(str(r["frame"]), str(r["error"])) for r in table if str(r["status"]) != "ok"]
    rows = [{"frame": str(r["frame"]), "time": float(r["time"]), "rv_m_s": float(r["rv"]),
             "rv_err_m_s": float(r["rv_err"]), "rv_err_lines_m_s": float(r["rv_err_lines"]),
             "rv_err_calibration_m_s": float(r["rv_err_calibration"]),
             "flags": str(r["flags"])} for r in table[ok]]
    if args.json:
        print_json({"output": args.output, "plot": args.plot if ok.any() else None,
                    "time_system": table.meta["time_system"],
                    "rv_frame": table.meta["rv_frame"], "n_frames": len(table),
                    "n_ok": int(ok.sum()), "n_failed": len(failed),
                    "failed": [{"frame": f, "error": e} for f, e in failed], "frames": rows})
        return EXIT_PARTIAL if failed else EXIT_OK
    print(f"{table.meta['rv_frame']} radial velocities of {int(ok.sum())} of {len(table)} "
          f"frames (time {table.meta['time_system']}):")
    for r in rows:
        name = r["frame"].rsplit("/", 1)[-1]
        print(f"  {name:<28} {r['time']:.5f}  {r['rv_m_s']:10.1f} +- {r['rv_err_m_s']:7.1f} m/s "
              f"(lines {r['rv_err_lines_m_s']:.1f}, calibration "
              f"{r['rv_err_calibration_m_s']:.1f}){'  ' + r['flags'] if r['flags'] else ''}")
    for f, e in failed:
        print(f"  failed {f}: {e}")
    for out in (args.output, args.plot if ok.any() else None):
        if out is not None:
            print(f"  wrote {out}")
    if failed:
        print(f"colorcal: {len(failed)} of {len(table)} frames failed", file=sys.stderr)
    return EXIT_PARTIAL if failed else EXIT_OK


def add_parsers(sub) -> None:
    """Register ``rv`` on the ``colorcal`` subparsers ``sub``."""
    p = sub.add_parser("rv", help="self-calibrated radial velocities of science frames")
    p.add_argument("frames", nargs="+", metavar="SCIENCE.fits")
    p.add_argument("--sensor", required=True, help="built-in name or ECSV file")
    p.add_argument("--reference", required=True, type=wavelength_pair, metavar="L0,L1",
                   help="L0,L1 in Angstrom at the first and last pixel")
    p.add_argument("--template", required=True, metavar="T.fits",
                   help="rest-frame template: a 1-D spectrum specutils reads (FITS table "
                   "with wavelength and flux columns, or a 1-D image with a spectral WCS)")
    p.add_argument("--template-unit", default=None, type=_wavelength_unit, metavar="UNIT",
                   help="unit of the template's wavelengths when the file states none "
                   "(Angstrom, nm, ...; a file without one is refused)")
    p.add_argument("--template-fwhm", default=None, type=positive_length, metavar="ANGSTROM",
                   help="broaden the template by a Gaussian of this FWHM first (to the "
                   "spectrograph's resolution)")
    p.add_argument("--template-normalized", action="store_true",
                   help="the template is continuum-normalised already")
    p.add_argument("--output", default=None, metavar="rv.ecsv")
    p.add_argument("--plot", default=None, metavar="rv.png")
    add_calibrator_options(p, estimators=False)
    add_frame_options(p)
    p.add_argument("--continuum-degree", type=int, default=5,
                   help="degree of the continuum fitted with the velocity (default 5)")
    p.add_argument("--velocity-range", default="500", metavar="KM/S", type=positive_velocity,
                   help="half-width of the cross-correlation search (default 500 km/s)")
    p.add_argument("--no-telluric-mask", action="store_true",
                   help="keep the telluric bands (O2, H2O) in the fit")
    p.add_argument("--observatory", default=None, metavar="NAME",
                   help="site from astropy's registry (needs it cached or a network)")
    p.add_argument("--site", default=None, metavar="LAT,LON,HEIGHT",
                   help="site in degrees (east positive) and metres, instead of the "
                   "headers' SITELAT/SITELONG/SITEELEV")
    p.add_argument("--no-barycentric", action="store_true",
                   help="topocentric velocities and MJD_UTC times (no RA/DEC needed)")
    p.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="address of a running Dask scheduler (default: a local cluster)")
    p.add_argument("--scheduler-file", default=None, metavar="FILE")
    p.add_argument("--n-workers", type=int, default=None, metavar="N")
    p.add_argument("--serial", action="store_true", help="run in this process, no Dask")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_rv)
