"""The ``colorcal batch`` and ``colorcal drift`` subcommands."""

from __future__ import annotations

import argparse
import sys
import time

from ._common import (EXIT_OK, EXIT_PARTIAL, UsageError, add_calibrator_options,
                      calibrator_from_args, check_n_workers, check_paths, choose_serial,
                      parse_reference, parse_rows, print_json, trace_options, write_figure)

from ._frames import add_frame_options, frame_settings
from ._parse import wavelength_pair
from .calibrate import calibrate_inputs

__all__ = ["add_parsers"]


class _BatchProgress:
    """tqdm bar on a terminal; otherwise one log line per frame on stderr."""

    def __init__(self, total_hint: int, *, bar: bool, quiet: bool = False):
        self._bar, self._quiet = None, quiet
        self._start = time.perf_counter()
        if bar:
            try:
                from tqdm import tqdm

                self._bar = tqdm(total=total_hint, desc="frames", unit="frame",
                                 leave=False, file=sys.stderr)
            except ImportError:
                self._bar = None

    def __call__(self, done: int, total: int, row: dict) -> None:
        if self._bar is not None:
            self._bar.total = total
            self._bar.update(done - self._bar.n)
            return
        name = row["file"].rsplit("/", 1)[-1]
        what = (f"zero point {row['zero_point']:.1f} +- {row['rv_precision']:.1f} m/s"
                if row["status"] == "ok" else row["error"])
        print(f"colorcal: [{done}/{total}] {time.perf_counter() - self._start:7.1f} s "
              f"{name} {row['status']}: {what}", file=sys.stderr, flush=True)

    def note(self, text: str) -> None:
        """A one-line note of the batch (where the frames run, a frame redone)."""
        if self._quiet:
            return
        if self._bar is not None:
            self._bar.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _choose_mode(args, scheduler):
    """``serial`` of `calibrate_files`: an explicit choice (``--serial``, a scheduler,
    ``--n-workers``) as `plan_execution` says it, else ``'auto'`` (by measured cost)."""
    from ..batch.plan import plan_execution

    if args.serial or scheduler is not None or args.n_workers is not None:
        return choose_serial(args, len(args.frames), scheduler, verb="calibrating")
    plan = plan_execution(len(args.frames), scheduler=scheduler, measured=True)
    if plan.serial is not None:  # DASK_SCHEDULER_ADDRESS
        if not args.json:
            print(plan.message, file=sys.stderr, flush=True)
        return plan.serial
    return "auto"


def _cmd_batch(args) -> int:
    import os

    from ..batch import SUMMARY_NAME, calibrate_files

    check_paths(args, inputs=[*calibrate_inputs(args),
                              ("--reference-solution", args.reference_solution)])
    if os.path.exists(args.output_dir) and not os.path.isdir(args.output_dir):
        raise UsageError(f"--output-dir {args.output_dir} is a file, not a directory; "
                         "give a directory (created if missing)")
    if args.output_dir == "":
        raise UsageError("--output-dir '': give a directory (created if missing)")
    reference = parse_reference(args.reference)
    parse_rows(args.rows)
    trace_options(args, parse_rows(args.rows))
    if args.scheduler is not None and args.scheduler_file is not None:
        raise UsageError("give --scheduler or --scheduler-file, not both")
    if args.serial and (args.scheduler is not None or args.scheduler_file is not None):
        raise UsageError("--serial runs in this process; drop --scheduler/--scheduler-file")
    check_n_workers(args.n_workers)
    scheduler = args.scheduler if args.scheduler is not None else args.scheduler_file
    calibrator = calibrator_from_args(args, args.sensor, reference)
    serial = _choose_mode(args, scheduler)
    progress = _BatchProgress(len(args.frames), bar=sys.stderr.isatty() and not args.json,
                              quiet=args.json)
    start = time.perf_counter()
    try:
        summary = calibrate_files(
            args.frames, calibrator, output_dir=args.output_dir,
            calibration=frame_settings(args), reference_solution=args.reference_solution,
            client=scheduler, n_workers=args.n_workers, serial=serial,
            overwrite=args.overwrite, resume=args.resume, progress=progress)
    finally:
        progress.close()
    elapsed = time.perf_counter() - start
    failed = [(str(r["file"]), str(r["error"])) for r in summary if r["status"] != "ok"]
    n_ok = len(summary) - len(failed)
    summary_path = f"{args.output_dir.rstrip('/')}/{SUMMARY_NAME}"
    if args.json:
        print_json({"summary": summary_path, "n_frames": len(summary), "n_ok": n_ok,
                    "n_failed": len(failed),
                    "failed": [{"file": f, "error": e} for f, e in failed],
                    "elapsed_s": elapsed, "startup_s": summary.meta.get("startup", 0.0)})
    else:
        print(f"calibrated {n_ok} of {len(summary)} frames in {elapsed:.1f} s "
              f"-> {args.output_dir}")
        for f, e in failed:
            print(f"  failed {f}: {e}")
        print(f"  wrote {summary_path}")
    return EXIT_PARTIAL if failed else EXIT_OK


def _summary_file(path: str) -> str:
    import os

    from ..batch import SUMMARY_NAME

    return os.path.join(path, SUMMARY_NAME) if os.path.isdir(path) else path


def _cmd_drift(args) -> int:
    import math

    import os

    from ..batch import drift_series, plot_drift

    summary_file = _summary_file(args.summary)
    check_paths(args, inputs=[("SUMMARY", summary_file if os.path.lexists(summary_file)
                               else None),
                              ("--reference-solution", args.reference_solution)],
                outputs=[("--plot", args.plot)])
    series = drift_series(args.summary, reference_solution=args.reference_solution)
    slope = series.meta["zero_point_slope"]
    slope_err = series.meta["zero_point_slope_err"]
    zp = series["zero_point"].value
    hours = float(series["hours"][-1].value)
    result = {"summary": args.summary, "n_frames": len(series),
              "n_skipped": series.meta["n_skipped"],
              "first": series["time"][0].isot, "last": series["time"][-1].isot,
              "zero_point_first_m_s": float(zp[0]), "zero_point_last_m_s": float(zp[-1]),
              "zero_point_slope_m_s_per_h": slope,
              "zero_point_slope_err_m_s_per_h": slope_err,
              "zero_point_drift_m_s": slope * hours if math.isfinite(slope) else slope,
              "relative_to": series.meta["relative_to"],
              "relative": [_relative_entry(r) for r in series],
              "plot": args.plot}
    if args.plot is not None:
        fig = plot_drift(series)
        write_figure(fig, args.plot, overwrite=args.overwrite)
    if args.json:
        print_json(result)
        return EXIT_OK
    print(f"drift over {len(series)} frames ({result['first'][:19]} .. "
          f"{result['last'][:19]}, {hours:.2f} h; {result['n_skipped']} skipped)")
    print(f"  zero point: {zp[0]:.1f} -> {zp[-1]:.1f} m/s; linear drift "
          f"{slope:.3g} +- {slope_err:.2g} m/s per hour "
          f"({result['zero_point_drift_m_s']:.1f} m/s over the series)")
    rel = series["relative_zero_point"].value
    if math.isfinite(float(rel[-1])):
        acc = series["relative_zero_point_accuracy"].value[-1]
        acc_text = (f"{acc:.1f} m/s" if math.isfinite(float(acc))
                    else "unknown (systematic: unknown)")
        print(f"  change of the last frame from {series.meta['relative_to']}: "
              f"{rel[-1]:.1f} +- {series['relative_zero_point_err'].value[-1]:.1f} m/s "
              f"(statistical; total {acc_text}), dispersion "
              f"{series['relative_dispersion_ppm'][-1]:.2f} +- "
              f"{series['relative_dispersion_ppm_err'][-1]:.2f} ppm")
    if args.plot is not None:
        print(f"  wrote {args.plot}")
    return EXIT_OK


def _relative_entry(row) -> dict:
    """One frame's change from the reference epoch, JSON-ready (null: unknown)."""
    import math

    def plain(name):
        value = float(getattr(row[name], "value", row[name]))
        return value if math.isfinite(value) else None

    return {"file": str(row["file"]), "zero_point_m_s": plain("relative_zero_point"),
            "zero_point_err_m_s": plain("relative_zero_point_err"),
            "zero_point_accuracy_m_s": plain("relative_zero_point_accuracy"),
            "dispersion_change_ppm": plain("relative_dispersion_ppm"),
            "dispersion_change_err_ppm": plain("relative_dispersion_ppm_err")}


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``batch`` and ``drift`` on the ``colorcal`` subparsers ``sub``."""
    p = sub.add_parser("batch", help="calibrate many frames (on Dask) and summarise them")
    p.add_argument("frames", nargs="+", metavar="FRAME")
    p.add_argument("--sensor", required=True, help="built-in name or ECSV file")
    p.add_argument("--reference", required=True, type=wavelength_pair, metavar="L0,L1",
                   help="L0,L1 in Angstrom at the first and "
                   "last pixel")
    p.add_argument("--output-dir", required=True, metavar="DIR",
                   help="where to write <frame stem>.asdf and summary.ecsv")
    add_calibrator_options(p)
    add_frame_options(p)
    p.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="address of a running Dask scheduler, e.g. tcp://host:8786 "
                   "(default: DASK_SCHEDULER_ADDRESS, else a local cluster)")
    p.add_argument("--scheduler-file", default=None, metavar="FILE",
                   help="scheduler file written by 'dask scheduler --scheduler-file'")
    p.add_argument("--n-workers", type=int, default=None, metavar="N",
                   help="worker processes of the local cluster (default: the cores)")
    p.add_argument("--serial", action="store_true", help="run in this process, no Dask "
                   "(default: the first frames are timed, and the rest run here or on a "
                   "local cluster, whichever is sooner)")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--reference-solution", default=None, metavar="REF.asdf",
                   help="a solution of the reference epoch: the summary gains each frame's "
                        "change from it (relative_* columns)")
    p.add_argument("--resume", action="store_true",
                   help="skip frames already calibrated ('ok' in DIR/summary.ecsv)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_batch)

    p = sub.add_parser("drift", help="zero point and dispersion of a batch against time")
    p.add_argument("summary", metavar="SUMMARY.ecsv")
    p.add_argument("--reference-solution", default=None, metavar="REF.asdf",
                   help="report the changes from this solution (default: the batch's "
                        "reference solution, else the first frame)")
    p.add_argument("--plot", default=None, metavar="DRIFT.png")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_drift)
