"""The ``colorcal sensors`` (list, show, predict, rank) and ``colorcal filters`` (design)
subcommands: the sensor library and the instrument planner."""

from __future__ import annotations

from ._common import (ANGSTROM, EXIT_OK, MAX_DEGREE, UsageError, check_paths, check_range,
                      file_option, parse_quantity, print_json, progress_bar, write_figure)
from ..sensor.smooth_modes import SMOOTH_MODES_KEY
from ._parse import (add_option, bit_depth, fraction, lamp_temperature, name_list,
                     non_negative_number, positive_number, row_count, wavelength_pair)

__all__ = ["add_parsers"]


# ---------------------------------------------------------------------- shared options
def _add_setup_options(p, *, geometry: bool = True) -> None:
    add_option(p, "--reference", old=("--range",), required=True, metavar="L0,L1",
               type=wavelength_pair,
               help="wavelengths (Angstrom) at the first and last pixel, e.g. 4700,7000")
    add_option(p, "--lamp-temperature", old=("--lamp",), default="3200K", metavar="T",
               type=lamp_temperature,
               help="lamp blackbody temperature (default 3200K, a halogen lamp)")
    add_option(p, "--well-depth", old=("--well",), type=positive_number, default=60000.0,
               metavar="E", help="full well, electrons (default 60000)")
    p.add_argument("--read-noise", type=non_negative_number, default=30.0, metavar="E",
                   help="electrons (default 30)")
    p.add_argument("--bits", type=bit_depth, default=14, help="ADC bits (default 14)")
    p.add_argument("--rows", type=row_count, default="0:16", metavar="A:B",
                   help="rows across the dispersion summed at every position, as a range "
                   "(default 0:16, 16 rows; 0:2 = the paper's one pixel per colour)")
    p.add_argument("--exposures", type=positive_number, default=1, help="exposures combined "
                   "(per filter in sequential mode; default 1)")
    p.add_argument("--pixels", type=int, default=4008, help="pixels along the dispersion "
                   "(default 4008)")
    p.add_argument("--fill", type=fraction, default=0.9, help="brightest pixel / full well, "
                   "in (0, 1] (default 0.9)")
    p.add_argument("--degree", type=int, default=3, help="degree of λ(x) (default 3)")
    if geometry:
        p.add_argument("--geometry", default="auto",
                       choices=("auto", "bayer", "stacked", "sequential"),
                       help="how the colours sit on the detector (default auto: Bayer, "
                       "the three-layer sensor stacked)")


def _setup_kwargs(args) -> dict:
    """The set-up keywords (`~specutils_colorcal.planner.instrument.make_setup`) of the
    options: the detector and the calibrator's fit options as the objects they are."""
    import astropy.units as u

    from ..detector import Detector
    from ..fit.options import FitOptions

    check_range(args.degree, "--degree", 1, MAX_DEGREE, what="a polynomial degree")
    check_range(args.pixels, "--pixels", 8, 2**20, what="a number of pixels")
    check_range(args.rows, "--rows", 1, 100000, what="a number of rows")
    detector = Detector(well_depth=args.well_depth, read_noise=args.read_noise, bits=args.bits)
    kwargs = dict(lamp=parse_quantity(args.lamp_temperature, u.K, "--lamp-temperature"),
                  detector=detector,
                  rows=args.rows, exposures=args.exposures, n_pixels=args.pixels,
                  fill_fraction=args.fill, fit=FitOptions(degree=args.degree))
    if getattr(args, "geometry", None) is not None:
        kwargs["geometry"] = args.geometry
    return kwargs


def _check_outputs(args, *, inputs=()) -> None:
    check_paths(args, inputs=[("NAME", file_option(getattr(args, "name", None))),
                              *(("--candidates", c) for c in inputs)],
                outputs=[("--output", getattr(args, "output", None)),
                         ("--plot", getattr(args, "plot", None))])


def _plot_and_json(args, summary: dict, make_figure) -> bool:
    """Write ``--plot`` (when asked) and print the ``--json`` summary; True if printed."""
    if args.plot is not None:
        write_figure(make_figure(), args.plot, overwrite=args.overwrite)
        summary["plot"] = args.plot
    if args.json:
        print_json(summary)
    return bool(args.json)


def _fmt_range(reference) -> str:
    lo, hi = reference.to_value("Angstrom")
    return f"{lo:g},{hi:g} {ANGSTROM}"


def _fmt_m_s(value: float) -> str:
    import math

    if math.isnan(value):
        return "-"
    return "not determined" if math.isinf(value) else f"{value:.0f} m/s"


# ---------------------------------------------------------------------- sensors list/show
def _cmd_list(args) -> int:
    from ..sensor import library

    rows = [library.summary(name) for name in library.names()]
    if args.json:
        print_json({"n_sensors": len(rows), "sensors": rows})
        return EXIT_OK
    width = max(len(r["name"]) for r in rows)
    print(f"{len(rows)} built-in sensors (colorcal sensors show NAME for one):")
    print(f"  {'name':<{width}}  {'manufacturer':<24} {'model':<28} {'kind':<9} source")
    for r in rows:
        print(f"  {r['name']:<{width}}  {r['manufacturer']:<24} {r['model']:<28} "
              f"{r['kind']:<9} {r['source']}")
    return EXIT_OK


def _cmd_show(args) -> int:
    import astropy.units as u
    import numpy as np

    from ..calibrate.diagnostics import ABSOLUTE_ACCURACY_NOTE
    from ..planner import stationary_points
    from ..sensor import resolve_sensor

    _check_outputs(args)
    sensor = resolve_sensor(args.name)
    lo, hi = sensor.wavelength_range.to_value(u.AA)
    lam = np.linspace(lo, hi, 2000)
    qe = sensor.qe(lam * u.AA)
    peaks = {c: float(lam[np.nanargmax(qe[i])]) for i, c in enumerate(sensor.colors)}
    points = [str(p) for p in stationary_points(sensor, lo, hi)]
    info = {"name": sensor.name, "colors": list(sensor.colors),
            "range_angstrom": [float(lo), float(hi)], "samples": int(sensor.wavelength.size),
            "peak_wavelength_angstrom": peaks, "stationary": points,
            "characterised": sensor.characterised,
            "absolute_accuracy": (None if sensor.characterised else ABSOLUTE_ACCURACY_NOTE),
            "meta": {str(k): _meta_text(sensor, k, v) for k, v in sensor.meta.items()}}
    from ..planner.figures import figure_sensor

    if args.output is not None:
        _write_sensor(sensor, args)
        info["output"] = args.output
    if _plot_and_json(args, info, lambda: figure_sensor(sensor)):
        return EXIT_OK
    print(f"{sensor.name}: colours {', '.join(sensor.colors)}, {lo:g}-{hi:g} {ANGSTROM}, "
          f"{sensor.wavelength.size} samples")
    print("  QE peaks: " + ", ".join(f"{c} {w:.0f} {ANGSTROM}" for c, w in peaks.items()))
    print(f"  stationary colour fractions: {', '.join(points) if points else 'none'}")
    if sensor.characterised:
        print("  characterised: the curves carry 1-sigma errors (rv_accuracy is computed)")
    else:
        print(f"  not characterised: {ABSOLUTE_ACCURACY_NOTE}")
    for key, value in sensor.meta.items():
        print(f"  {key}: {_meta_text(sensor, key, value)}")
    for out in (args.output, args.plot):
        if out is not None:
            print(f"  wrote {out}")
    return EXIT_OK


def _meta_text(sensor, key, value) -> str:
    """A meta value as ``sensors show`` prints it: the smooth error modes summarised
    (their coefficients are thousands of numbers)."""
    modes = sensor.smooth_modes
    if key == SMOOTH_MODES_KEY and modes is not None:
        return (f"{modes.n_modes} smooth error modes (Legendre degree {modes.degree}, "
                f"{modes.lo:g}-{modes.hi:g} {ANGSTROM}, colours {', '.join(modes.colors)})")
    return str(value)


def _write_sensor(sensor, args) -> None:
    """``sensors show --output``: the sensor's curves as an ECSV sensor file (named
    ``--name``), a file of the documented layout to edit or to use as it is."""
    from ..sensor import SensorResponse

    if args.name_as is not None and not args.name_as.strip():
        raise UsageError("--name '': give the sensor a name (or leave out --name)")
    table = sensor.to_table()
    if args.name_as is not None:
        table.meta["name"] = args.name_as.strip()
    SensorResponse.from_table(table).write(args.output, overwrite=args.overwrite)


# ---------------------------------------------------------------------- sensors predict
def _cmd_predict(args) -> int:
    from ..planner import predict_precision

    _check_outputs(args)
    flux = ("per-position", "smooth") if args.flux == "both" else (args.flux,)
    p = predict_precision(args.name, args.reference, threshold=args.threshold,
                          flux=flux, **_setup_kwargs(args))
    summary = p.to_dict()
    if _plot_and_json(args, summary, p.plot):
        return EXIT_OK
    s, det = p.setup, p.setup.detector
    print(f"{p.sensor.name} ({p.geometry}), {s.start:g}-{s.end:g} {ANGSTROM} over {s.n_pixels} "
          f"pixels ({s.dispersion:.3f} {ANGSTROM}/pixel), {s.lamp_label}")
    print(f"  detector: well {det.well_depth:g} e-, read noise {det.read_noise:g} e-, "
          f"{det.bits} bit; {s.rows} rows x {s.exposures:g} exposure(s), brightest pixel "
          f"{100 * s.fill_fraction:g} % of the well")
    print("  Cramér-Rao bound (the calibrator's own model):")
    for flux_model, bound in p.bounds.items():
        rms = summary[f"rms_wavelength_sigma_{flux_model.replace('-', '_')}_angstrom"]
        print(f"    {flux_model + ' flux':<20} zero point {_fmt_m_s(bound.zero_point):>14}"
              f"   RMS σ(λ) per pixel {rms:.4f} {ANGSTROM}")
    print(f"  usable ({100 * p.usable_fraction:.0f} % of the range; information per {ANGSTROM} "
          f">= {p.threshold:g} x its median): "
          + (", ".join(f"{r[0].value:.0f}-{r[1].value:.0f} {ANGSTROM}" for r in p.usable)
             or "none"))
    for rng, points in p.unusable:
        why = ", ".join(str(pt) for pt in points) or "colour fractions change slowly"
        print(f"  unusable {rng[0].value:.0f}-{rng[1].value:.0f} {ANGSTROM}: {why}")
    for note in p.notes:
        print(f"  note: {note}")
    if args.plot is not None:
        print(f"  wrote {args.plot}")
    return EXIT_OK


# ---------------------------------------------------------------------- sensors rank
def _cmd_rank(args) -> int:
    from ..planner import rank_sensors
    from ..sensor import SensorResponse

    names = SensorResponse.builtin_names() if args.sensors is None else args.sensors
    progress = progress_bar(len(names), "sensors", quiet=args.json)
    try:
        rows = rank_sensors(args.reference, names=names, flux=args.flux,
                            threshold=args.threshold, progress=progress.update_to,
                            **_setup_kwargs(args))
    finally:
        progress.close()
    if args.json:
        print_json({"flux": args.flux, "range_angstrom": args.reference.value.tolist(),
                    "ranking": [r.to_dict() for r in rows]})
        return EXIT_OK
    width = max(len(r.name) for r in rows)
    print(f"{len(rows)} sensors ranked by the bound on the zero point ({args.flux} flux), "
          f"{_fmt_range(args.reference)}, {args.lamp_temperature:g} lamp, well "
          f"{args.well_depth:g} e-, read noise "
          f"{args.read_noise:g} e-, {args.rows} rows x {args.exposures:g} exposure(s):")
    print(f"  {'#':>3}  {'sensor':<{width}}  {'per-position':>14}  {'smooth':>14}  usable")
    for i, r in enumerate(rows, start=1):
        usable = f"{100 * r.usable_fraction:.0f} %" if r.geometry != "-" else "-"
        print(f"  {i:>3}  {r.name:<{width}}  {_fmt_m_s(r.zero_point['per-position']):>14}  "
              f"{_fmt_m_s(r.zero_point['smooth']):>14}  {usable:>6}"
              + (f"  ({r.note})" if r.note else ""))
    return EXIT_OK


# ---------------------------------------------------------------------- filters design
def _cmd_design(args) -> int:
    from ..sequential import FilterSet, design_filter_set, foveon_filters
    from ..sequential.catalogue import combine_candidates, default_catalogue

    _check_outputs(args, inputs=args.candidates or ())
    if args.n < 2:
        raise UsageError(f"--n {args.n}: a filter set needs at least 2 filters")
    wavelength_range = args.reference
    families = [f.strip() for f in args.families.split(",") if f.strip()]
    sets = [default_catalogue(wavelength_range, families=families)] if families else []
    sets += list(args.candidates or [])
    if not sets:
        raise UsageError("no candidates: give --families and/or --candidates FILE.ecsv")
    catalogue = combine_candidates(*sets)
    compare = {"broadband": FilterSet.broadband(), "sigma-sd-merrill": foveon_filters()}
    progress = progress_bar(None, "bounds", quiet=args.json)
    try:
        kwargs = _setup_kwargs(args)
        design = design_filter_set(catalogue, args.n, wavelength_range,
                                   fit_drift=not args.no_drift, method=args.method,
                                   compare=compare, progress=progress.update_to, **kwargs)
    finally:
        progress.close()
    design.write(args.output, overwrite=args.overwrite)
    summary = design.to_dict()
    summary.update({"output": args.output, "candidates": len(catalogue.colors)})
    if _plot_and_json(args, summary, design.plot):
        return EXIT_OK
    s = design.setup
    print(f"{args.n} of {len(catalogue.colors)} candidate filters, {s.start:g}-{s.end:g} "
          f"{ANGSTROM}, "
          f"{s.lamp_label}, well {s.detector.well_depth:g} e-, read noise "
          f"{s.detector.read_noise:g} e-, lamp drift {'fitted' if s.fit_drift else 'known'} "
          f"({design.method} search, {design.evaluations} bounds):")
    print(f"  chosen: {', '.join(design.filters.colors)} (information on λ over "
          f"{100 * design.usable_fraction:.0f} % of the range)")
    budget = summary["total_exposures"]
    print(f"  bound on the zero point, {budget:g} exposures in all (each filling "
          f"{100 * s.fill_fraction:g} % of the well):")
    for label, value in design.comparison.items():
        gain = "" if label == "designed" else f"   (designed set {design.gain(label):.2f} x lower)"
        print(f"    {label:<18} {_fmt_m_s(value):>14}{gain}")
    skipped = [k for k in compare if k not in design.comparison]
    for label in skipped:
        print(f"    {label:<18} {'-':>14}   (does not cover the range)")
    print(f"  wrote {args.output}" + (f" and {args.plot}" if args.plot else ""))
    return EXIT_OK


# ---------------------------------------------------------------------- registration
def add_parsers(sub) -> None:
    """Register ``sensors`` and ``filters`` on the ``colorcal`` subparsers ``sub``."""
    from ._common import Parser

    sensors = sub.add_parser("sensors", help="the built-in sensors and the instrument "
                             "planner (list, show, predict, rank)")
    ssub = sensors.add_subparsers(dest="sensors_command", parser_class=Parser, required=True)
    p = ssub.add_parser("list", help="list the built-in sensors")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_list)

    p = ssub.add_parser("show", help="one sensor's curves, provenance and stationary points")
    p.add_argument("name", help="built-in name or ECSV file")
    p.add_argument("--plot", default=None, metavar="SENSOR.png", help="QE and colour "
                   "fractions")
    p.add_argument("--output", default=None, metavar="SENSOR.ecsv",
                   help="write the sensor's curves here (an ECSV sensor file to edit or use)")
    p.add_argument("--name", dest="name_as", default=None, metavar="TEXT",
                   help="the name written into --output (default: the sensor's)")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_show)

    p = ssub.add_parser("predict", help="the predicted precision of a sensor in a set-up")
    p.add_argument("name", help="built-in name or ECSV file")
    _add_setup_options(p)
    p.add_argument("--flux", default="both", choices=("both", "per-position", "smooth"))
    p.add_argument("--threshold", type=float, default=0.1, help="usable where the "
                   "information per Å is at least this times its median (default 0.1)")
    p.add_argument("--plot", default=None, metavar="PREDICTION.png")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_predict)

    p = ssub.add_parser("rank", help="rank the built-in sensors for a set-up, best first")
    _add_setup_options(p)
    p.add_argument("--sensors", default=None, type=name_list, metavar="A,B,...",
                   help="rank only these "
                   "(default: every built-in)")
    p.add_argument("--flux", default="per-position", choices=("per-position", "smooth"))
    p.add_argument("--threshold", type=float, default=0.1)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_rank)

    filters = sub.add_parser("filters", help="filter sets for the sequential-filter mode "
                             "(design)")
    fsub = filters.add_subparsers(dest="filters_command", parser_class=Parser, required=True)
    p = fsub.add_parser("design", help="choose the filters with the lowest bound")
    p.add_argument("--n", type=int, required=True, help="filters in the set")
    _add_setup_options(p, geometry=False)
    p.add_argument("--output", required=True, metavar="FILTERS.ecsv")
    p.add_argument("--families", default="gaussian,tophat,edge", help="parametric "
                   "candidate families spanning the range (default gaussian,tophat,edge; "
                   "'' for none)")
    p.add_argument("--candidates", nargs="+", default=None, metavar="FILE.ecsv",
                   help="more candidates: filter sets (transmission x QE) as ECSV")
    p.add_argument("--no-drift", action="store_true", help="design for a stable lamp "
                   "(no drift nuisance)")
    p.add_argument("--method", default="auto", choices=("auto", "exhaustive", "exchange"))
    p.add_argument("--plot", default=None, metavar="FILTERS.png")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_design)
