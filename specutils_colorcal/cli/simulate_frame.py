"""The ``colorcal simulate-frame`` subcommand: raw frames to try every command on.

``colorcal simulate-frame --kind lamp|arc|filters|star|dark --output NAME.fits [--sensor S]
[--reference L0,L1] [--pixels N] [--rows A:B] [--seed N] [--pattern P]
[--lamp-temperature T] [--lines LIST [--medium M]] [--velocity KM/S] [--date-obs T]
[--hot-pixels N] [--exptime S] [--distorted] [--overwrite] [--json]``

``lamp`` writes one raw Bayer frame of a blackbody lamp (``calibrate``, ``batch``,
``characterize --continuum``), ``arc`` one of an emission-line lamp (``characterize
--arc``; the lines of ``--lines``, e.g. ``mercury`` or ``neon+mercury``, at their
wavelengths and with their relative intensities when the list gives one for every
line), ``filters`` one monochrome frame per filter of the built-in broadband set
(``NAME-<filter>.fits``) and that set (``NAME-filters.ecsv``) for ``calibrate
--filters``, ``star`` one Bayer frame of a synthetic solar-type star moving at
``--velocity`` with the headers ``colorcal rv`` reads (RA, DEC, DATE-OBS, the site) and
its rest-frame template (``NAME-template.fits``, for ``rv --template``), ``dark`` one
dark frame (bias removed) with ``--hot-pixels`` hot pixels at the same places in every
dark of that size (``colorcal badpix``; ``--seed`` changes the noise only). The true
wavelength of every pixel goes to ``NAME-truth.ecsv`` (not for a dark).
"""

from __future__ import annotations

import os

from ._common import (ANGSTROM, EXIT_OK, UsageError, check_paths, check_range, file_option,
                      parse_reference, print_json)
from ._parse import (add_option, lamp_temperature, positive_number, row_count, seed,
                     wavelength_pair)

__all__ = ["add_parsers"]


def _outputs(args) -> dict[str, str]:
    stem, suffix = os.path.splitext(args.output)
    if suffix.lower() not in (".fits", ".fit", ".fts"):
        raise UsageError(f"--output {args.output!r}: give a FITS file name (NAME.fits)")
    out = {} if args.kind == "dark" else {"truth": f"{stem}-truth.ecsv"}
    if args.kind == "star":
        out["template"] = f"{stem}-template{suffix}"
    if args.kind == "filters":
        from ..sequential import FilterSet

        for name in FilterSet.broadband().colors:
            out[f"frame {name}"] = f"{stem}-{name}{suffix}"
        out["filters"] = f"{stem}-filters.ecsv"
    else:
        out["frame"] = args.output
    return out


def _cmd_simulate_frame(args) -> int:
    import astropy.units as u
    import numpy as np
    from astropy.io import fits
    from astropy.table import QTable

    from .._utils.files import atomic_output

    check_range(args.pixels, "--pixels", 16, 20000, what="a number of pixels")
    check_range(args.rows, "--rows", 8, 4096, what="a number of rows")
    check_range(args.hot_pixels, "--hot-pixels", 0, args.pixels * args.rows // 4,
                what="a number of hot pixels")
    check_range(args.velocity, "--velocity", -10000.0, 10000.0, what="a velocity in km/s")
    if args.date_obs is not None:
        _check_date(args.date_obs)
    outputs = _outputs(args)
    from ..lamps.linelists import line_list_parts

    check_paths(args, inputs=[("--sensor", file_option(args.sensor)),
                              *(("--lines", file_option(p)) for p in line_list_parts(args.lines))],
                outputs=list(outputs.items()))
    reference = parse_reference(args.reference)
    temperature = args.lamp_temperature
    from ..simulate import distorted_solutions, linear_reference

    if args.distorted:
        truth = distorted_solutions(1, args.pixels, reference[0], reference[1],
                                    crossover_width=min(2000, args.pixels // 2),
                                    seed=args.seed)[0]
    else:
        truth = linear_reference(args.pixels, reference[0], reference[1])
    frames = _simulate(args, truth, temperature)
    for label, ccd in frames:
        if args.date_obs is not None:  # a series in time (drift, rv)
            ccd.meta["DATE-OBS"] = args.date_obs
        header = fits.Header()
        for key, value in ccd.meta.items():
            header[key] = value
        with atomic_output(outputs[label], overwrite=args.overwrite) as tmp:
            fits.PrimaryHDU(np.asarray(ccd.data, dtype=np.float32),
                            header=header).writeto(tmp, checksum=True)
    if args.kind == "filters":
        from ..sequential import FilterSet

        FilterSet.broadband().write(outputs["filters"], overwrite=args.overwrite)
    if "template" in outputs:
        _write_template(args, outputs["template"])
    if "truth" in outputs:
        table = QTable({"x": np.arange(args.pixels) * u.pix, "wavelength": truth.to(u.AA)})
        table.meta["comments"] = [f"true wavelengths of colorcal simulate-frame --kind "
                                  f"{args.kind}"]
        with atomic_output(outputs["truth"], overwrite=args.overwrite) as tmp:
            table.write(tmp, format="ascii.ecsv")
    if args.json:
        print_json({"kind": args.kind, "outputs": outputs,
                    "wavelength_range_angstrom": [float(truth[0].to_value(u.AA)),
                                                  float(truth[-1].to_value(u.AA))]})
        return EXIT_OK
    what = "an arc" if args.kind == "arc" else f"a {args.kind}"
    span = "" if args.kind == "dark" else (f"{truth[0].to_value(u.AA):.2f} .. "
                                           f"{truth[-1].to_value(u.AA):.2f} {ANGSTROM}, ")
    print(f"simulated {what} exposure ({args.pixels} x {args.rows} pixels, {span}"
          f"seed {args.seed})")
    for label, path in outputs.items():
        print(f"  wrote {path} ({label})")
    return EXIT_OK


def _simulate(args, truth, temperature) -> list:
    import astropy.units as u

    from ..detector import KAI11002
    from ..sensor import resolve_sensor

    if args.kind == "filters":
        from ..sequential import FilterSet
        from ..simulate import simulate_sequential_frames

        sim = simulate_sequential_frames(FilterSet.broadband(), truth, KAI11002,
                                         n_rows=args.rows, temperature=temperature,
                                         seed=args.seed)
        return [(f"frame {f.meta['FILTER']}", f) for f in sim.frames]
    if args.kind == "dark":
        return [("frame", _dark(args))]
    sensor = resolve_sensor(args.sensor)
    if args.kind == "star":
        from ..simulate import simulate_bayer_frame

        sim = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=args.rows,
                                   pattern=args.pattern, fill_fraction=0.5,
                                   lamp_spectrum=_star(args).photons(args.velocity * u.km / u.s),
                                   seed=args.seed)
        sim.ccd.meta.update({**STAR_HEADER, "DATE-OBS": args.date_obs or STAR_DATE,
                             "IMAGETYP": "object",
                             "OBJECT": "synthetic star"})
        return [("frame", sim.ccd)]
    if args.kind == "arc":
        import numpy as np

        from ..lamps.linelists import line_list
        from ..simulate import simulate_arc_frame

        table = line_list(args.lines, medium=args.medium)
        lines = u.Quantity(table["wavelength"]).to(u.AA)
        intensities = None  # equal, unless the list gives every line an intensity
        if "intensity" in table.colnames and not np.ma.is_masked(table["intensity"]):
            intensities = np.asarray(table["intensity"], dtype=float)
        sim = simulate_arc_frame(sensor, truth, KAI11002, lines=lines,
                                 intensities=intensities, n_rows=args.rows,
                                 pattern=args.pattern, seed=args.seed)
    else:
        from ..simulate import simulate_bayer_frame

        sim = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=args.rows,
                                   pattern=args.pattern, temperature=temperature,
                                   seed=args.seed)
    return [("frame", sim.ccd)]


#: Header of a simulated star frame: a target, a site and an exposure, so that ``colorcal
#: rv`` corrects it to the barycentre (DATE-OBS is ``--date-obs``, default `STAR_DATE`).
STAR_DATE = "2024-01-15T22:00:00"
STAR_HEADER = {"RA": 101.2871, "DEC": -16.7161, "EXPTIME": 600.0, "SITELAT": 28.7606,
               "SITELONG": -17.8792, "SITEELEV": 2396.0}


def _check_date(text: str) -> None:
    from astropy.time import Time

    try:
        Time(text, format="isot", scale="utc")
    except ValueError:
        raise UsageError(f"--date-obs {text!r}: give a UTC date and time, e.g. "
                         "2024-01-15T22:00:00") from None


def _star(args):
    """The synthetic star of ``--kind star`` (its lines over the reference and beyond)."""
    import astropy.units as u

    from ..simulate import synthetic_star

    lo, hi = sorted(parse_reference(args.reference).to_value(u.AA))
    n_lines = int(20 + 400 * (hi - lo) / 2500)
    return synthetic_star(n_lines, start=(lo - 100) * u.AA, stop=(hi + 100) * u.AA, seed=7)


def _write_template(args, path: str) -> None:
    """The star's rest-frame template, a FITS table (wavelength in Å, normalised flux)."""
    import astropy.units as u
    from astropy.table import QTable

    from .._utils.files import atomic_output

    lo, hi = sorted(parse_reference(args.reference).to_value(u.AA))
    spectrum = _star(args).template((lo - 100) * u.AA, (hi + 100) * u.AA)
    table = QTable({"wavelength": u.Quantity(spectrum.spectral_axis).to(u.AA),
                    "flux": spectrum.flux})
    with atomic_output(path, overwrite=args.overwrite) as tmp:
        table.write(tmp, format="fits")


def _dark(args):
    """A dark frame (bias removed): dark current, read noise, and ``--hot-pixels`` hot
    pixels whose places and levels depend on the frame's size only (one camera)."""
    import astropy.units as u
    import numpy as np
    from astropy.nddata import CCDData

    from ..detector import KAI11002
    from ..simulate.effects import defect_field
    from ..simulate._common import frame_meta

    shape = (args.rows, args.pixels)
    hot, _ = defect_field(shape, args.hot_pixels, 0, np.random.default_rng(shape))
    expected = 0.05 * args.exptime + hot * args.exptime / 60.0  # e-: 0.05 e-/s, hot /min
    pedestal = 100.0
    adu = KAI11002.expose(expected, np.random.default_rng(args.seed),
                          pedestal=pedestal) - pedestal
    meta = frame_meta(args.pattern, KAI11002, pedestal, args.exptime * u.s, "dark", "dark")
    return CCDData(adu.astype(np.float32), unit="adu", meta=meta)


def add_parsers(sub) -> None:
    """Register ``simulate-frame`` on the ``colorcal`` subparsers ``sub``."""
    p = sub.add_parser("simulate-frame", help="simulate a raw frame (lamp, arc or "
                       "filters) to try the other commands on")
    p.add_argument("--kind", required=True, choices=("lamp", "arc", "filters", "star", "dark"),
                   help="lamp: a Bayer frame of a blackbody lamp; arc: of an emission-line "
                   "lamp; filters: monochrome frames through the built-in broadband filters; "
                   "star: a Bayer frame of a star and its template NAME-template.fits; "
                   "dark: a dark frame with hot pixels")
    p.add_argument("--output", required=True, metavar="NAME.fits",
                   help="the frame (filters: NAME-<filter>.fits and NAME-filters.ecsv); "
                   "the true wavelengths go to NAME-truth.ecsv")
    p.add_argument("--sensor", default="kai11002-like", help="built-in name or ECSV file "
                   "(lamp, arc; default kai11002-like)")
    p.add_argument("--reference", default="4700,7000", metavar="L0,L1", type=wavelength_pair,
                   help="wavelengths (Angstrom) at the first and last pixel (default "
                   "4700,7000)")
    p.add_argument("--distorted", action="store_true", help="a distorted solution as in "
                   "the paper (ends moved by up to 1 Angstrom) instead of a linear one")
    p.add_argument("--pixels", type=int, default=1000, help="pixels along the dispersion "
                   "(default 1000)")
    p.add_argument("--rows", type=row_count, default="0:64", metavar="A:B",
                   help="rows across it, as a range (default 0:64, 64 rows)")
    p.add_argument("--pattern", default="RGGB", help="CFA pattern written as BAYERPAT "
                   "(lamp, arc; default RGGB)")
    add_option(p, "--lamp-temperature", old=("--temperature",), default="6000K", metavar="T",
               type=lamp_temperature,
               help="lamp blackbody temperature (lamp, filters; default 6000K)")
    p.add_argument("--velocity", default=0.0, type=float, metavar="KM/S",
                   help="radial velocity of the star (star; default 0)")
    p.add_argument("--date-obs", default=None, metavar="ISOT",
                   help="DATE-OBS written into the frame (UTC; a star frame has "
                   "2024-01-15T22:00:00 by default, the others none)")
    p.add_argument("--hot-pixels", default=3, type=int, metavar="N",
                   help="hot pixels of the dark (dark; default 3)")
    p.add_argument("--exptime", default=60.0, type=positive_number, metavar="S",
                   help="exposure time of the dark in seconds (dark; default 60)")
    p.add_argument("--lines", default="neon", help="line list of the arc: built-in name "
                   "(neon, mercury, argon, ...; lamps combine with '+': neon+mercury) or ECSV "
                   "file (default neon); lines at their relative intensities when the list "
                   "gives them")
    p.add_argument("--medium", default=None, choices=("vacuum", "air"),
                   help="medium of an --lines file that does not state it in its meta "
                   "(built-in lists are vacuum; a contradiction is an error)")
    p.add_argument("--seed", type=seed, default=1, help="random seed (default 1)")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_simulate_frame)
