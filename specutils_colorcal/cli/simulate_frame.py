"""The ``colorcal simulate-frame`` subcommand: raw frames to try every command on.

``colorcal simulate-frame --kind lamp|arc|filters --output NAME.fits [--sensor S]
[--reference L0,L1] [--pixels N] [--rows N] [--seed N] [--pattern P] [--temperature T]
[--lines LIST [--medium M]] [--distorted] [--overwrite] [--json]``

``lamp`` writes one raw Bayer frame of a blackbody lamp (``calibrate``, ``batch``,
``characterize --continuum``), ``arc`` one of an emission-line lamp (``characterize
--arc``; the lines of ``--lines``, e.g. ``mercury`` or ``neon+mercury``, at their
wavelengths and with their relative intensities when the list gives one for every
line), ``filters`` one monochrome frame per filter of the built-in broadband set
(``NAME-<filter>.fits``) and that set (``NAME-filters.ecsv``) for ``calibrate
--filters``. The true wavelength of every pixel goes to ``NAME-truth.ecsv``.
"""

from __future__ import annotations

import os

from ._common import (EXIT_OK, UsageError, check_paths, check_range, file_option,
                      parse_quantity, parse_reference, print_json)

__all__ = ["add_parsers"]


def _outputs(args) -> dict[str, str]:
    stem, suffix = os.path.splitext(args.output)
    if suffix.lower() not in (".fits", ".fit", ".fts"):
        raise UsageError(f"--output {args.output!r}: give a FITS file name (NAME.fits)")
    out = {"truth": f"{stem}-truth.ecsv"}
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
    check_range(args.seed, "--seed", 0, 2**32 - 1, what="a seed")
    outputs = _outputs(args)
    from ..lamps.linelists import line_list_parts

    check_paths(args, inputs=[("--sensor", file_option(args.sensor)),
                              *(("--lines", file_option(p)) for p in line_list_parts(args.lines))],
                outputs=list(outputs.items()))
    reference = parse_reference(args.reference)
    temperature = parse_quantity(args.temperature, u.K, "--temperature")
    if not 500 <= temperature.value <= 50000:
        raise UsageError(f"--temperature {args.temperature}: give a lamp temperature in "
                         "500 .. 50000 K")
    from ..simulate import distorted_solutions, linear_reference

    if args.distorted:
        truth = distorted_solutions(1, args.pixels, reference[0], reference[1],
                                    crossover_width=min(2000, args.pixels // 2),
                                    seed=args.seed)[0]
    else:
        truth = linear_reference(args.pixels, reference[0], reference[1])
    frames = _simulate(args, truth, temperature)
    for label, ccd in frames:
        header = fits.Header()
        for key, value in ccd.meta.items():
            header[key] = value
        with atomic_output(outputs[label], overwrite=args.overwrite) as tmp:
            fits.PrimaryHDU(np.asarray(ccd.data, dtype=np.float32),
                            header=header).writeto(tmp, checksum=True)
    if args.kind == "filters":
        from ..sequential import FilterSet

        FilterSet.broadband().write(outputs["filters"], overwrite=args.overwrite)
    table = QTable({"x": np.arange(args.pixels) * u.pix, "wavelength": truth.to(u.AA)})
    table.meta["comments"] = [f"true wavelengths of colorcal simulate-frame --kind {args.kind}"]
    with atomic_output(outputs["truth"], overwrite=args.overwrite) as tmp:
        table.write(tmp, format="ascii.ecsv")
    if args.json:
        print_json({"kind": args.kind, "outputs": outputs,
                    "wavelength_range_angstrom": [float(truth[0].to_value(u.AA)),
                                                  float(truth[-1].to_value(u.AA))]})
        return EXIT_OK
    what = "an arc" if args.kind == "arc" else f"a {args.kind}"
    print(f"simulated {what} exposure ({args.pixels} x {args.rows} pixels, "
          f"{truth[0].to_value(u.AA):.2f} .. {truth[-1].to_value(u.AA):.2f} Angstrom, "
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
    sensor = resolve_sensor(args.sensor)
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


def add_parsers(sub) -> None:
    """Register ``simulate-frame`` on the ``colorcal`` subparsers ``sub``."""
    p = sub.add_parser("simulate-frame", help="simulate a raw frame (lamp, arc or "
                       "filters) to try the other commands on")
    p.add_argument("--kind", required=True, choices=("lamp", "arc", "filters"),
                   help="lamp: a Bayer frame of a blackbody lamp; arc: of an emission-line "
                   "lamp; filters: monochrome frames through the built-in broadband filters")
    p.add_argument("--output", required=True, metavar="NAME.fits",
                   help="the frame (filters: NAME-<filter>.fits and NAME-filters.ecsv); "
                   "the true wavelengths go to NAME-truth.ecsv")
    p.add_argument("--sensor", default="kai11002-like", help="built-in name or ECSV file "
                   "(lamp, arc; default kai11002-like)")
    p.add_argument("--reference", default="4700,7000", metavar="L0,L1",
                   help="wavelengths (Angstrom) at the first and last pixel (default "
                   "4700,7000)")
    p.add_argument("--distorted", action="store_true", help="a distorted solution as in "
                   "the paper (ends moved by up to 1 Angstrom) instead of a linear one")
    p.add_argument("--pixels", type=int, default=1000, help="pixels along the dispersion "
                   "(default 1000)")
    p.add_argument("--rows", type=int, default=64, help="rows across it (default 64)")
    p.add_argument("--pattern", default="RGGB", help="CFA pattern written as BAYERPAT "
                   "(lamp, arc; default RGGB)")
    p.add_argument("--temperature", default="6000K", help="lamp blackbody temperature "
                   "(lamp, filters; default 6000K)")
    p.add_argument("--lines", default="neon", help="line list of the arc: built-in name "
                   "(neon, mercury, argon, ...; lamps combine with '+': neon+mercury) or ECSV "
                   "file (default neon); lines at their relative intensities when the list "
                   "gives them")
    p.add_argument("--medium", default=None, choices=("vacuum", "air"),
                   help="medium of an --lines file that does not state it in its meta "
                   "(built-in lists are vacuum; a contradiction is an error)")
    p.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_simulate_frame)
