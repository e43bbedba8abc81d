"""The ``colorcal characterize`` subcommand.

``colorcal characterize --arc ARC.fits [--continuum CONT.fits ...] --lines LIST|NAME
[--lamp-temperature 3200K | --lamp-spectrum FILE] [--rows A:B] --output SENSOR.ecsv
[--plot QA.png] [--overwrite] [--json]``
"""

from __future__ import annotations

import argparse

from ._common import (EXIT_OK, MAX_DEGREE, UsageError, check_paths, check_range, file_option,
                      parse_quantity, parse_reference, parse_rows, print_json, write_figure)

__all__ = ["add_parsers", "read_lamp_spectrum"]


def read_lamp_spectrum(path):
    """A callable relative photon spectrum from a table file.

    The table (ECSV or any astropy-readable format) needs a ``wavelength`` column
    with a unit and one more numeric column (``flux``, or the first other column):
    the lamp's relative photon spectrum, interpolated linearly. Wavelengths outside
    the table raise a `ValueError` when evaluated.
    """
    import astropy.units as u
    import numpy as np
    from astropy.table import Table

    from .._utils.files import check_text_header

    try:
        check_text_header(path)
        table = Table.read(path, format="ascii.ecsv" if str(path).endswith(".ecsv") else None)
    except Exception as exc:  # noqa: BLE001 - any parse failure is a bad file
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"{path}: not a readable lamp-spectrum table ({reason})") from None
    if "wavelength" not in table.colnames or table["wavelength"].unit is None:
        raise ValueError(f"{path}: the lamp spectrum needs a 'wavelength' column with a unit")
    others = [c for c in table.colnames if c != "wavelength"]
    if not others:
        raise ValueError(f"{path}: the lamp spectrum needs a flux column beside 'wavelength'")
    col = "flux" if "flux" in others else others[0]
    lam = u.Quantity(table["wavelength"]).to_value(u.AA, equivalencies=u.spectral())
    flux = np.asarray(table[col], dtype=float)
    order = np.argsort(lam)
    lam, flux = lam[order], flux[order]

    def spectrum(wavelength):
        x = wavelength.to_value(u.AA)
        if np.min(x) < lam[0] or np.max(x) > lam[-1]:
            raise ValueError(f"{path}: the lamp spectrum covers {lam[0]:g}-{lam[-1]:g} "
                             f"Angstrom, the arc solution {np.min(x):g}-{np.max(x):g}")
        return np.interp(x, lam, flux)

    return spectrum


def _read_lamp(path: str, pattern):
    """A lamp frame: a FITS or raw frame, or the sum of a SER video's frames (a lamp does
    not move: the frames are added as they are)."""
    from ..frames.io import read_bayer_frame
    from ..frames.ser import is_ser
    from ..frames.stack import stack_frames

    if is_ser(path):
        keywords = None if pattern is None else {"BAYERPAT": pattern}
        return stack_frames(path, register=False, keywords=keywords).ccd
    return read_bayer_frame(path, pattern=pattern)


def _cmd_characterize(args) -> int:
    import astropy.units as u

    from ..characterize import CHARACTERIZATION_EXTRACTION, characterize_sensor
    from ..lamps.linelists import line_list, line_list_parts

    if args.lamp_temperature is not None and args.lamp_spectrum is not None:
        raise UsageError("give --lamp-temperature or --lamp-spectrum, not both")
    if (args.lamp_temperature is not None or args.lamp_spectrum is not None) \
            and not args.continuum:
        raise UsageError("--lamp-temperature/--lamp-spectrum describe the continuum lamp; "
                         "give --continuum too")
    check_paths(args, inputs=[("--arc", args.arc), *(("--continuum", c) for c in args.continuum),
                              *(("--lines", file_option(p)) for p in line_list_parts(args.lines)),
                              ("--lamp-spectrum", args.lamp_spectrum)],
                outputs=[("--output", args.output), ("--plot", args.plot)])
    check_range(args.degree, "--degree", 1, MAX_DEGREE, what="a polynomial degree")
    temperature = (None if args.lamp_temperature is None
                   else parse_quantity(args.lamp_temperature, u.K, "--lamp-temperature"))
    spectrum = None if args.lamp_spectrum is None else read_lamp_spectrum(args.lamp_spectrum)
    reference = None if args.reference is None else parse_reference(args.reference)
    arc = _read_lamp(args.arc, args.pattern)
    continuum = [_read_lamp(p, args.pattern) for p in args.continuum] or None
    extraction = CHARACTERIZATION_EXTRACTION.replace(rows=parse_rows(args.rows),
                                                     dispersion_axis=args.dispersion_axis)
    lines = args.lines if args.medium is None else line_list(args.lines, medium=args.medium)
    result = characterize_sensor(arc, continuum, line_list=lines,
                                 lamp=temperature if temperature is not None else spectrum,
                                 extraction=extraction, reference=reference,
                                 degree=args.degree, name=args.name)
    fig = result.plot() if args.plot is not None else None
    # Write both outputs only once everything has been computed; each atomically.
    result.sensor.write(args.output, overwrite=args.overwrite)
    if fig is not None:
        write_figure(fig, args.plot, overwrite=args.overwrite)
    summary = {**result.summary(), "output": args.output, "plot": args.plot}
    if args.json:
        print_json(summary)
        return EXIT_OK
    arc_s = summary["arc"]
    print(f"characterised {args.arc} ({summary['method']}, "
          f"{'relative QE' if summary['absolute'] else 'colour fractions'})")
    print(f"  arc solution: degree {arc_s['degree']}, {arc_s['n_lines']} of "
          f"{arc_s['n_detected']} lines, RMS {arc_s['rms_angstrom']:.4f} Angstrom")
    lo, hi = summary["wavelength_range_angstrom"]
    print(f"  response: {lo:.1f}-{hi:.1f} Angstrom, knot spacing "
          f"{summary['knot_spacing_angstrom']:g} Angstrom ({summary['smoothing_criterion']}), "
          f"median sigma(F) {summary['median_fraction_uncertainty']:.2e}")
    print(f"  wrote {args.output}" + (f" and {args.plot}" if args.plot else ""))
    return EXIT_OK


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``characterize`` on the ``colorcal`` subparsers ``sub``."""
    p = sub.add_parser("characterize",
                       help="measure a sensor's colour response from an arc and a continuum")
    p.add_argument("--arc", required=True, metavar="ARC.fits", help="arc-lamp raw frame")
    p.add_argument("--continuum", nargs="+", default=[], metavar="CONT.fits",
                   help="continuum-lamp raw frame(s), average-combined (default: arc-lines "
                   "only)")
    p.add_argument("--lines", required=True, metavar="LIST",
                   help="line list (ECSV with a 'wavelength' column) or built-in name "
                   "(neon, mercury, argon, krypton, xenon, helium, cadmium, zinc, thar, "
                   "hydrogen); lamps combine with '+': neon+mercury")
    p.add_argument("--medium", default=None, choices=("vacuum", "air"),
                   help="medium of an --lines file that does not state it in its meta "
                   "(built-in lists are vacuum; a contradiction is an error)")
    p.add_argument("--lamp-temperature", default=None, metavar="T",
                   help="continuum lamp blackbody temperature, e.g. 3200K")
    p.add_argument("--lamp-spectrum", default=None, metavar="FILE",
                   help="continuum lamp relative photon spectrum (table: wavelength, flux)")
    p.add_argument("--reference", default=None, metavar="L0,L1",
                   help="approximate wavelengths (Angstrom) at the first and last pixel")
    p.add_argument("--rows", default=None, help="cross-dispersion range A:B of the trace")
    p.add_argument("--dispersion-axis", type=int, choices=(0, 1), default=1)
    p.add_argument("--pattern", default=None, help="CFA pattern (default: BAYERPAT)")
    p.add_argument("--degree", type=int, default=3, help="arc solution polynomial degree")
    p.add_argument("--name", default=None, help="sensor name written to the file")
    p.add_argument("--output", required=True, metavar="SENSOR.ecsv")
    p.add_argument("--plot", default=None, metavar="QA.png")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_characterize)
