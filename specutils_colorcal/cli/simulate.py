"""The ``colorcal simulate`` and ``colorcal demo`` subcommands."""

from __future__ import annotations

import warnings

import contextlib
import os
from pathlib import Path

from ._common import (ANGSTROM, EXIT_OK, UsageError, check_paths, check_plotting, file_option,
                      parse_quantity, print_json, progress_bar, write_figure)
from ._parse import (add_option, bit_depth, lamp_temperature, non_negative_number,
                     positive_number, seed)

__all__ = ["add_parsers"]


def _cmd_simulate(args) -> int:
    import astropy.units as u

    from ..detector import Detector
    from ..paper.montecarlo import run_paper_monte_carlo
    from ..sensor import resolve_sensor

    check_paths(args, inputs=[("--sensor", file_option(args.sensor))])
    check_plotting("--plots", args.plots)
    if args.plots is not None and os.path.exists(args.plots) and not os.path.isdir(args.plots):
        raise UsageError(f"--plots {args.plots} is a file, not a directory; give a directory "
                         "(created if missing)")
    sensor = resolve_sensor(args.sensor)
    detector = Detector(well_depth=args.well_depth, read_noise=args.read_noise, bits=args.bits)
    temperature = parse_quantity(args.lamp_temperature, u.K, "--lamp-temperature")
    progress = progress_bar(args.runs, "Monte-Carlo runs", quiet=args.json)
    try:
        result = run_paper_monte_carlo(sensor, detector, runs=args.runs, seed=args.seed,
                                       temperature=temperature, exposures=args.exposures,
                                       pixels_per_colour=args.pixels_per_colour,
                                       progress=progress.update_to)
    finally:
        progress.close()
    summary = result.summary()
    if args.plots is not None:
        from ..paper.figures import FIGURE_NAMES, write_paper_figures

        created = not os.path.isdir(args.plots)
        os.makedirs(args.plots, exist_ok=True)  # only now: every option has been checked
        progress = progress_bar(len(FIGURE_NAMES), "figures", quiet=args.json)
        try:
            paths = write_paper_figures(args.plots, sensor, result, detector,
                                        overwrite=args.overwrite, temperature=temperature,
                                        progress=progress.update_to)
        except BaseException:
            if created:  # a directory made for figures that were not written goes again
                with contextlib.suppress(OSError):
                    os.rmdir(args.plots)
            raise
        finally:
            progress.close()
        summary["plots"] = [str(p) for p in paths]
    if args.json:
        print_json(summary)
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


def _cmd_demo(args) -> int:
    import astropy.units as u
    import numpy as np

    from .._utils.files import check_output
    from .._utils.optional import PLOT_INSTALL, plotting_available
    from .._utils.warn import warn
    from ..calibrate.calibrator import ColorFractionCalibrator
    from ..detector import KAI11002
    from ..exceptions import UncharacterisedSensorWarning
    from ..fit.options import FitOptions
    from ..frames.io import read_bayer_frame, write_bayer_frame
    from ..fit.zero_point import velocity_zero_point
    from ..sensor import SensorResponse
    from ..simulate import distorted_solutions, simulate_bayer_frame

    # the demo's frame is drawn from the built-in curve itself: the note on another
    # unit of the camera model does not apply to it
    warnings.filterwarnings("ignore", category=UncharacterisedSensorWarning)
    out = Path(args.output_dir)
    if str(args.output_dir) == "":
        raise UsageError("--output-dir '': give a directory (created if missing)")
    if out.exists() and not out.is_dir():
        raise UsageError(f"--output-dir {out} is a file, not a directory; give a directory "
                         "(created if missing)")
    frame_path, sol_path, qa_path = out / "frame.fits", out / "solution.asdf", out / "qa.png"
    if not plotting_available():  # the frame and the solution all the same, and a note
        qa_path = None
    outputs = [p for p in (frame_path, sol_path, qa_path) if p is not None]
    if out.is_dir():
        check_paths(args, outputs=[("frame", frame_path), ("solution", sol_path),
                                   ("plot", qa_path)])
    sensor = SensorResponse.builtin("kai11002-like")
    truth = distorted_solutions(1, seed=args.seed)[0]
    sim = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=64, seed=args.seed)
    out.mkdir(parents=True, exist_ok=True)  # only now: nothing is created on a bad option
    for p in outputs:
        check_output(p, overwrite=args.overwrite)
    write_bayer_frame(sim.ccd, frame_path, overwrite=args.overwrite)
    if not args.json:
        print(f"simulated a KAI-11002-like raw Bayer frame ({sim.pattern}, "
              f"{sim.ccd.shape[1]} x {sim.ccd.shape[0]} pixels) lit by a 6000 K lamp "
              f"-> {frame_path}")
    ccd = read_bayer_frame(frame_path)
    reference = [4700, 7000] * u.AA
    # The demo's lamp is a smooth continuum: the smooth-flux model is the best estimator.
    calibrator = ColorFractionCalibrator(sensor, reference, fit=FitOptions(flux="smooth"))
    solution = calibrator.fit(ccd, source=str(frame_path.resolve()))
    solution.write(sol_path, overwrite=args.overwrite)
    if qa_path is not None:
        from ..solution.qa_plot import plot_solution_qa

        write_figure(plot_solution_qa(solution, truth=truth), str(qa_path),
                     overwrite=args.overwrite)
    else:
        warn(f"the QA figure {out / 'qa.png'} is not drawn: figures need matplotlib, which "
             f"is not installed; install it with: {PLOT_INSTALL}")
    err = solution.wavelength() - truth
    zp = velocity_zero_point(solution.wavelength(), truth)
    summary = {
        "output": str(sol_path), "plot": None if qa_path is None else str(qa_path),
        "frame": str(frame_path),
        "rv_precision_m_s": float(solution.rv_precision.to_value(u.m / u.s)),
        "zero_point_error_m_s": float(zp.to_value(u.m / u.s)),
        "rms_error_angstrom": float(np.sqrt(np.mean(err.to_value(u.AA) ** 2))),
        "rms_predicted_angstrom": float(np.sqrt(np.mean(
            solution.wavelength_uncertainty().to_value(u.AA) ** 2))),
        "reduced_chi2": float(solution.quality["reduced_chi2"]),
    }
    if args.json:
        print_json(summary)
        return EXIT_OK
    print(f"calibrated with the colour-fraction {solution.meta['estimator']} model:")
    print(f"  RV precision (zero point, 1 sigma, from the fit)  "
          f"{summary['rv_precision_m_s']:.0f} m/s")
    print(f"  actual zero-point error against the truth         "
          f"{summary['zero_point_error_m_s']:.0f} m/s")
    print(f"  RMS wavelength error: {summary['rms_error_angstrom']:.4f} {ANGSTROM} "
          f"(predicted {summary['rms_predicted_angstrom']:.4f})")
    print(f"  wrote {sol_path}" + ("" if qa_path is None else f" and {qa_path}"))
    return EXIT_OK


def add_parsers(sub) -> None:
    """Register ``demo`` and ``simulate`` on the ``colorcal`` subparsers ``sub``."""
    p = sub.add_parser("demo", help="simulate a raw Bayer frame and calibrate it")
    p.add_argument("--output-dir", default="colorcal-demo", help="where to write (default "
                   "./colorcal-demo)")
    p.add_argument("--seed", type=seed, default=1)
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("simulate", help="rerun the paper's Monte-Carlo simulation")
    p.add_argument("--sensor", default="kai11002-like", help="built-in name or ECSV file")
    p.add_argument("--runs", type=int, default=1000)
    p.add_argument("--seed", type=seed, default=None)
    p.add_argument("--well-depth", type=positive_number, default=60000.0, help="electrons")
    p.add_argument("--read-noise", type=non_negative_number, default=30.0, help="electrons")
    p.add_argument("--bits", type=bit_depth, default=14)
    add_option(p, "--lamp-temperature", old=("--temperature",), default="6000K", metavar="T",
               type=lamp_temperature, help="lamp blackbody, e.g. 3200K (default 6000K)")
    p.add_argument("--exposures", type=int, default=1)
    p.add_argument("--pixels-per-colour", type=int, default=1)
    p.add_argument("--plots", default=None, metavar="DIR",
                   help="write Figs. 3, 4, 6, 7, 8 into DIR (created if missing)")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_simulate)
