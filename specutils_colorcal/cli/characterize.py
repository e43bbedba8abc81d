"""The ``colorcal characterize`` subcommand.

``colorcal characterize --arc ARC.fits --lines LIST|NAME [--arc ARC2.fits --lines LIST2 ...]
[--continuum CONT.fits ...] [--prior SENSOR | --lamp-temperature 3200K | --lamp-spectrum
FILE] [--bias BIAS.fits] [--dark DARK.fits] [--mask MASK.fits] [--reference L0,L1]
[--rows A:B] [--position-pair ARC2.fits CONT2.fits ... [--position-lines LIST]
[--position-degree 2]] --output SENSOR.ecsv [--plot QA.png] [--overwrite] [--json]``

Each ``--arc`` takes the ``--lines`` of the same rank (neon with neon, mercury with
mercury); all arcs are fitted jointly, one λ(x) and a pixel shift per arc after the
first.

``--position-pair ARC CONT`` (repeated) adds arc + continuum pairs taken with the
spectrum elsewhere on the chip (grating tilted, camera moved): the table comes from the
first ``--arc`` and ``--continuum`` (the reference pair), each further pair's arc is
solved with ``--position-lines`` (default the first ``--lines``), and the colour
response's shift with the position, common to the curves
(`specutils_colorcal.characterize.pairs`), is written into the sensor file with its
covariance; the table then holds the response at the chip's centre.
"""

from __future__ import annotations

import argparse
import os

from ._common import (ANGSTROM, EXIT_OK, MAX_DEGREE, UsageError, check_paths, check_range,
                      file_option,
                      parse_quantity, parse_reference, parse_rows, print_json, progress_bar,
                      write_figure)
from ._parse import lamp_temperature, position_degree, row_range, wavelength_pair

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


def _read_lamp(path: str, calib: dict):
    """A lamp frame with the calibration files of ``calib`` (pattern, bias, dark, mask)
    applied: a FITS or raw frame, or the sum of a SER video's frames, each reduced (a
    lamp does not move: the frames are added as they are)."""
    from ..frames.calibration import frame_reducer, read_reduced_frame
    from ..frames.ser import is_ser
    from ..frames.stack import stack_frames

    if is_ser(path):
        pattern = calib["pattern"]
        keywords = None if pattern is None else {"BAYERPAT": pattern}
        reduce = frame_reducer(like=path, **calib)
        return stack_frames(path, register=False, keywords=keywords, reduce=reduce).ccd
    return read_reduced_frame(path, **calib)


def _arcs(args):
    """The (arc file, line list) pairs, matched in order."""
    if len(args.arc) != len(args.lines):
        raise UsageError(f"give one --lines per --arc, in the same order (--arc NE.fits "
                         f"--lines neon --arc HG.fits --lines mercury): got {len(args.arc)} "
                         f"--arc and {len(args.lines)} --lines")
    return list(zip(args.arc, args.lines))


def _print_lines(summary) -> None:
    """Every line of every list: used ones in one row per frame, rejected ones with why."""
    arc = summary["arc"]
    frames = {}
    for line in arc.get("lines", []):
        frames.setdefault((line["frame"], line["list"]), []).append(line)
    shifts = arc.get("frame_shifts_pixel", [0.0])
    for (k, name), lines in sorted(frames.items()):
        name = os.path.basename(name) or name
        used = [f"{x['wavelength_angstrom']:.2f}" for x in lines if x["status"] == "used"]
        shift = f", shift {shifts[k]:+.3f} px" if k > 0 else ""
        print(f"  arc #{k} ({name}{shift}): {len(used)} of {len(lines)} lines used: "
              f"{' '.join(used) if used else '-'}")
        for x in lines:
            if x["status"] != "used":
                why = x["reason"] + (f": {x['note']}" if x["note"] else "")
                print(f"    rejected {x['wavelength_angstrom']:.2f} ({why})")


def _check_position_options(args) -> None:
    """The ``--position-*`` options: with pairs, a reference continuum and columns."""
    if not args.position_pair:
        if args.position_lines is not None or args.position_degree is not None:
            raise UsageError("--position-lines/--position-degree describe the position "
                             "pairs; give --position-pair ARC.fits CONT.fits too")
        return
    if not args.continuum:
        raise UsageError("--position-pair needs the reference pair's continuum: give "
                         "--continuum (the pair of the first --arc)")
    if args.dispersion_axis != 1:
        raise UsageError("--position-pair measures the term along the columns; give frames "
                         "dispersed along axis 1 (--dispersion-axis 1)")


def _position_term(args, result, continuum, calib, bar):
    """The sensor of ``result`` with the position term of the ``--position-pair`` pairs
    (the reference pair: the first ``--arc`` and the ``continuum`` frame read from the
    first ``--continuum``), and its summary."""
    import astropy.units as u
    import numpy as np

    from ..characterize import CHARACTERIZATION_EXTRACTION, LineSearch
    from ..characterize.pairs import position_from_pairs
    from ..extract import ExtractionOptions

    pairs = []
    n_steps = len(args.position_pair) + 1
    for k, (arc, cont) in enumerate(args.position_pair):
        bar.stage(f"reading {os.path.basename(arc)} and {os.path.basename(cont)}", k, n_steps)
        pairs.append((_read_lamp(arc, calib), _read_lamp(cont, calib)))
    bar.stage("measuring the position term", n_steps - 1, n_steps)
    rows = parse_rows(args.rows)
    from ..lamps.linelists import line_list

    lines = args.position_lines if args.position_lines is not None else args.lines[0]
    if args.medium is not None:
        lines = line_list(lines, medium=args.medium)
    reference = (result.arc_solution, continuum)
    degree = 2 if args.position_degree is None else args.position_degree
    sensor, arcs, _ = position_from_pairs(
        result.sensor, reference, pairs, line_list=lines, degree=degree,
        extraction=CHARACTERIZATION_EXTRACTION.replace(rows=rows, pattern=args.pattern),
        line_search=LineSearch(fwhm=args.line_fwhm, degree=args.degree),
        calibration_extraction=ExtractionOptions(rows=rows, pattern=args.pattern))
    bar.stage("measuring the position term", n_steps, n_steps)
    term = sensor.position
    coef = np.asarray(term.coefficients[term.colors[0]])
    d = term.degree
    err = np.sqrt(np.diag(term.covariance)[:d])
    edges = np.array([[(-1.0) ** j for j in range(1, d + 1)], [1.0] * d])
    edge_err = np.sqrt(np.einsum("ij,jk,ik->i", edges, term.covariance[:d, :d], edges))
    centre = arcs[0].wavelength(np.array([0.5 * (arcs[0].n_pixels - 1)]))
    moved = [float(np.interp(centre.to_value(u.AA)[0], *_monotonic(a))) for a in arcs]
    summary = {"pairs": len(arcs), "degree": d, "colors": list(term.colors),
               "centre_pixel": term.centre, "half_width_pixel": term.half_width,
               "coefficients_angstrom": [float(v) for v in coef],
               "coefficient_errors_angstrom": [float(v) for v in err],
               "edge_shift_angstrom": [float(v) for v in edges @ coef],
               "edge_shift_errors_angstrom": [float(v) for v in edge_err],
               "pair_offsets_pixel": [round(m - moved[0], 2) for m in moved],
               "pair_arc_rms_angstrom": [float(a.rms.to_value(u.AA)) for a in arcs]}
    return sensor, summary


def _monotonic(arc):
    """(λ, x) of an arc solution at every column, λ increasing (for `numpy.interp`)."""
    import astropy.units as u
    import numpy as np

    lam = arc.wavelength().to_value(u.AA)
    x = np.arange(lam.size, dtype=float)
    order = np.argsort(lam)
    return lam[order], x[order]


def _print_position(summary) -> None:
    lo, hi = summary["edge_shift_angstrom"]
    lo_e, hi_e = summary["edge_shift_errors_angstrom"]
    offsets = ", ".join(f"{v:+.1f}" for v in summary["pair_offsets_pixel"][1:])
    powers = ", ".join(f"u^{j + 1}: {c:+.3f} ± {e:.3f}" for j, (c, e) in enumerate(
        zip(summary["coefficients_angstrom"], summary["coefficient_errors_angstrom"])))
    print(f"  position term from {summary['pairs']} pairs (offsets {offsets} px): shift of "
          f"the curves {lo:+.3f} ± {lo_e:.3f} {ANGSTROM} at the first column, "
          f"{hi:+.3f} ± {hi_e:.3f} {ANGSTROM} at the last ({powers} {ANGSTROM}; u = (x - "
          f"{summary['centre_pixel']:g}) / {summary['half_width_pixel']:g})")


def _cmd_characterize(args) -> int:
    import astropy.units as u

    from .._utils.progress import reporting_to
    from ..characterize import CHARACTERIZATION_EXTRACTION, LineSearch, characterize_sensor
    from ..lamps.linelists import line_list, line_list_parts

    if args.lamp_temperature is not None and args.lamp_spectrum is not None:
        raise UsageError("give --lamp-temperature or --lamp-spectrum, not both")
    if (args.lamp_temperature is not None or args.lamp_spectrum is not None) \
            and not args.continuum:
        raise UsageError("--lamp-temperature/--lamp-spectrum describe the continuum lamp; "
                         "give --continuum too")
    if args.prior is not None and not args.continuum:
        raise UsageError("--prior is refined with the continuum's colours; give --continuum")
    if args.prior is not None and (args.lamp_temperature is not None
                                   or args.lamp_spectrum is not None):
        raise UsageError("--prior gives the curves' common shape; leave out "
                         "--lamp-temperature/--lamp-spectrum")
    _check_position_options(args)
    pairs = _arcs(args)
    check_paths(args, inputs=[*(("--arc", a) for a, _ in pairs),
                              *(("--continuum", c) for c in args.continuum),
                              *(("--position-pair", f) for pair in args.position_pair
                                for f in pair),
                              *(("--position-lines", file_option(part)) for part in
                                ([] if args.position_lines is None
                                 else line_list_parts(args.position_lines))),
                              *(("--lines", file_option(part)) for _, lines in pairs
                                for part in line_list_parts(lines)),
                              ("--prior", file_option(args.prior)),
                              ("--lamp-spectrum", args.lamp_spectrum),
                              ("--bias", args.bias), ("--dark", args.dark),
                              ("--mask", args.mask)],
                outputs=[("--output", args.output), ("--plot", args.plot)])
    from ..frames.inputs import check_distinct_exposures

    check_distinct_exposures([a for a, _ in pairs] + [a for a, _ in args.position_pair],
                             what="arc")
    check_distinct_exposures(args.continuum + [c for _, c in args.position_pair],
                             what="continuum frame")
    check_range(args.degree, "--degree", 1, MAX_DEGREE, what="a polynomial degree")
    temperature = (None if args.lamp_temperature is None
                   else parse_quantity(args.lamp_temperature, u.K, "--lamp-temperature"))
    spectrum = None if args.lamp_spectrum is None else read_lamp_spectrum(args.lamp_spectrum)
    reference = None if args.reference is None else parse_reference(args.reference)
    calib = dict(pattern=args.pattern, bias=args.bias, dark=args.dark, mask=args.mask)
    # on a terminal: each frame read, then the fit's long steps as they run, the figure
    bar = progress_bar(len(pairs) + len(args.continuum), "characterize", quiet=args.json,
                       unit="step")
    position = None
    try:
        arcs, continuum = [], []
        for a, lines in pairs:
            bar.describe(f"reading {os.path.basename(a)}")
            arcs.append((_read_lamp(a, calib), lines if args.medium is None
                         else line_list(lines, medium=args.medium)))
            bar.update_to(len(arcs))
        for p in args.continuum:
            bar.describe(f"reading {os.path.basename(p)}")
            continuum.append(_read_lamp(p, calib))
            bar.update_to(len(arcs) + len(continuum))
        extraction = CHARACTERIZATION_EXTRACTION.replace(rows=parse_rows(args.rows),
                                                         dispersion_axis=args.dispersion_axis)
        search = LineSearch(fwhm=args.line_fwhm, reference=reference, degree=args.degree)
        bar.describe("fitting the lines and the response")
        with reporting_to(bar.stage):  # the long inner steps: line search, line fits
            result = characterize_sensor(
                arcs=arcs, continuum=continuum or None, prior=args.prior,
                lamp=temperature if temperature is not None else spectrum,
                extraction=extraction, line_search=search, name=args.name)
        sensor = result.sensor
        if args.position_pair:
            sensor, position = _position_term(args, result, continuum[0], calib, bar)
        fig = None
        if args.plot is not None:
            bar.stage("drawing the QA figure", 0, 1)
            fig = result.plot_qa()
    finally:
        bar.close()
    # Write both outputs only once everything has been computed; each atomically.
    sensor.write(args.output, overwrite=args.overwrite)
    if fig is not None:
        write_figure(fig, args.plot, overwrite=args.overwrite)
    summary = {**result.summary(), "output": args.output, "plot": args.plot}
    if position is not None:
        summary["position"] = position
    if args.json:
        print_json(summary)
        return EXIT_OK
    arc_s = summary["arc"]
    what = ("prior " + str(args.prior) + " refined in place" if result.method == "prior"
            else summary["method"])
    print(f"characterised {', '.join(a for a, _ in pairs)} ({what}, "
          f"{'relative QE' if summary['absolute'] else 'colour fractions'})")
    lo, hi = summary["constrained_range_angstrom"]
    print(f"  arc solution: degree {arc_s['degree']}, {arc_s['n_lines']} of "
          f"{arc_s['n_detected']} lines (or blends) measured, RMS "
          f"{arc_s['rms_angstrom']:.4f} {ANGSTROM}, line FWHM {arc_s['lsf_fwhm_pixel']:.2f} px; "
          f"constrained by lines over {lo:.1f}-{hi:.1f} {ANGSTROM}")
    _print_lines(summary)
    lo, hi = summary["wavelength_range_angstrom"]
    print(f"  response: {lo:.1f}-{hi:.1f} {ANGSTROM}, knot spacing "
          f"{summary['knot_spacing_angstrom']:g} {ANGSTROM} ({summary['smoothing_criterion']}), "
          f"median sigma(F) {summary['median_fraction_uncertainty']:.2e}")
    if position is not None:
        _print_position(position)
    print(f"  wrote {args.output}" + (f" and {args.plot}" if args.plot else ""))
    return EXIT_OK


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``characterize`` on the ``colorcal`` subparsers ``sub``."""
    p = sub.add_parser("characterize",
                       help="measure a sensor's colour response from an arc and a continuum")
    p.add_argument("--arc", required=True, action="append", metavar="ARC.fits",
                   help="arc-lamp raw frame; repeat for several lamps, each with its "
                   "--lines (matched in order)")
    p.add_argument("--continuum", nargs="+", default=[], metavar="CONT.fits",
                   help="continuum-lamp raw frame(s), average-combined (default: arc-lines "
                   "only)")
    p.add_argument("--lines", required=True, action="append", metavar="LIST",
                   help="line list of the --arc of the same rank (ECSV with a 'wavelength' "
                   "column, optional 'intensity') or built-in name (neon, mercury, argon, "
                   "krypton, xenon, helium, cadmium, zinc, thar, hydrogen); lamps combine "
                   "with '+': neon+mercury")
    p.add_argument("--prior", default=None, metavar="SENSOR",
                   help="a prior curve of this camera (built-in name, e.g. "
                   "canon-eos-5d-mark-ii, or ECSV file): the lines are found through its "
                   "colours and it is refined in place (needs --continuum)")
    p.add_argument("--bias", default=None, metavar="BIAS.fits",
                   help="master bias, subtracted from every frame")
    p.add_argument("--dark", default=None, metavar="DARK.fits",
                   help="master dark (bias removed), scaled by EXPTIME and subtracted")
    p.add_argument("--mask", default=None, metavar="MASK.fits",
                   help="bad-pixel mask (non-zero = bad; see 'colorcal badpix')")
    p.add_argument("--line-fwhm", type=float, default=None, metavar="PIX",
                   help="FWHM of the arc lines in pixels (default: measured)")
    p.add_argument("--medium", default=None, choices=("vacuum", "air"),
                   help="medium of an --lines file that does not state it in its meta "
                   "(built-in lists are vacuum; a contradiction is an error)")
    p.add_argument("--lamp-temperature", default=None, metavar="T", type=lamp_temperature,
                   help="continuum lamp blackbody temperature, e.g. 3200K")
    p.add_argument("--lamp-spectrum", default=None, metavar="FILE",
                   help="continuum lamp relative photon spectrum (table: wavelength, flux)")
    p.add_argument("--reference", default=None, metavar="L0,L1", type=wavelength_pair,
                   help="approximate wavelengths (Angstrom) at the first and last pixel "
                   "(without --prior; default: a global search of the line list)")
    p.add_argument("--rows", default=None, type=row_range,
                   help="cross-dispersion range A:B of the trace")
    p.add_argument("--dispersion-axis", type=int, choices=(0, 1), default=1)
    p.add_argument("--position-pair", nargs=2, action="append", default=[],
                   metavar=("ARC.fits", "CONT.fits"),
                   help="an arc + continuum pair taken with the spectrum elsewhere on the "
                   "chip (grating tilted, camera moved); repeat for more: the colour "
                   "response's shift with the position is measured against the first "
                   "--arc and --continuum and written into the sensor file")
    p.add_argument("--position-lines", default=None, metavar="LIST",
                   help="line list of the --position-pair arcs (default: the first "
                   "--lines)")
    p.add_argument("--position-degree", default=None, type=position_degree, metavar="N",
                   help="highest power of the position u = (x - centre) / half width in "
                   "the term (default 2: a linear and a quadratic part)")
    p.add_argument("--pattern", default=None, help="CFA pattern (default: BAYERPAT)")
    p.add_argument("--degree", type=int, default=3, help="arc solution polynomial degree")
    p.add_argument("--name", default=None, help="sensor name written to the file")
    p.add_argument("--output", required=True, metavar="SENSOR.ecsv")
    p.add_argument("--plot", default=None, metavar="QA.png")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_characterize)
