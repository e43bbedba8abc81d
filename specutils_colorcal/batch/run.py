"""Batch calibration of many frames on Dask: one task per frame, a summary table.

`calibrate_files` runs one task per frame: read it, calibrate it with a configured
`~specutils_colorcal.ColorFractionCalibrator` (every option of which reaches the
workers), write ``DIR/<stem>.asdf`` atomically and return a small summary row (never
arrays). The tasks run on an embedded `distributed.LocalCluster` by default
(processes, one thread each, no dashboard), on an existing cluster given by a
`distributed.Client`, a scheduler address, a scheduler file or
``DASK_SCHEDULER_ADDRESS``, or in-process with ``serial=True``. A frame that fails is
recorded with its reason and the batch goes on; the summary table is written
atomically to ``DIR/summary.ecsv`` while the batch runs, so an interrupted run can be
finished with ``resume=True``.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import astropy.units as u

from .._utils.files import check_distinct, check_output, directory_lock
from .._utils.warn import collect_warnings
from ..exceptions import CalibrationError, OutputExistsError, UnsafePathError
from ..calibrate.calibrator import ColorFractionCalibrator
from ..fit.options import FitOptions
from .._utils.deprecation import deprecated_keywords
from ..bayer.pattern import validate_pattern
from ..frames.calibration import CALIBRATION_KEYS
from ..frames.inputs import check_distinct_exposures, input_changed, input_fingerprint
from ..solution import ColorWavelengthSolution
from .summary import (SUMMARY_COLUMNS, SUMMARY_NAME, date_obs, dispersion_stats, empty_row,
                      read_summary, relative_row, summary_table, write_summary)

__all__ = ["calibrate_files", "calibrate_frame", "Cluster", "run_tasks", "read_task_frame",
           "resume_state"]


def _peak_rss_mib() -> float:
    try:
        import resource

        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return peak / (1024.0 * 1024.0) if sys.platform == "darwin" else peak / 1024.0
    except (ImportError, OSError):  # pragma: no cover - Windows
        try:
            import psutil

            return psutil.Process().memory_info().rss / 2**20
        except ImportError:
            return math.nan


def read_task_frame(path: str, settings: dict[str, Any], calibrator):
    """(frame, rows, trace, dispersion axis) to fit for a batch task's ``settings``.

    Only the rows the fit uses are read, as ``colorcal calibrate`` does
    (`~specutils_colorcal.frames.partial.read_for_fit`): the trace's window and its
    sidebands, the trace found first when no ``rows`` are given; the solution is the one
    of the whole frame. The window is the calibrator's extraction options' unless
    ``settings`` gives ``rows``, ``trace`` or ``dispersion_axis``; ``settings["pattern"]``
    replaces the frames' ``BAYERPAT`` (``"auto"``: the calibrator finds it).
    """
    from ..frames.partial import read_for_fit

    axis = settings.get("dispersion_axis")
    axis = calibrator.extraction_options.dispersion_axis if axis is None else axis
    pattern = settings.get("pattern")
    pattern = None if pattern == "auto" else pattern
    ccd, rows, trace = read_for_fit(path, calibrator, pattern=pattern,
                                    rows=settings.get("rows"), trace=settings.get("trace"),
                                    dispersion_axis=axis,
                                    **(settings.get("calibration") or {}))
    return ccd, rows, trace, axis


def calibrate_frame(path: str, output: str, settings: dict[str, Any]) -> dict[str, Any]:
    """Calibrate one frame and write its solution: the task of `calibrate_files`.

    It never raises for a bad frame: the failure is returned as ``status='failed'``
    with a one-line ``error``. It returns a dict of plain scalars (the keys of
    `SUMMARY_COLUMNS`), small enough to travel back from a Dask worker.

    Parameters
    ----------
    path : str
        Absolute path of the frame (FITS or DSLR raw).
    output : str
        Absolute path of the solution file (ASDF) to write atomically.
    settings : dict
        ``calibrator`` (a configured `~specutils_colorcal.ColorFractionCalibrator`; or
        ``sensor`` and ``reference`` to build a default one), ``calibration`` (how the
        frame is read: `~specutils_colorcal.frames.calibration.read_reduced_frame`'s
        keywords), ``pattern`` (replacing ``BAYERPAT``; ``"auto"``), ``overwrite``,
        ``reference_solution``; ``rows``, ``trace``, ``trace_width``,
        ``dispersion_axis`` replace the calibrator's window.

    Returns
    -------
    dict
        One summary row.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.batch import calibrate_frame
    >>> out = getfixture("tmp_path") / "frame.asdf"
    >>> row = calibrate_frame("/nonexistent/frame.fits", str(out),
    ...                       {"sensor": "kai11002-like", "reference": [4700, 7000] * u.AA})
    >>> row["status"], row["error"].split(":")[0], out.exists()
    ('failed', 'FileNotFoundError', False)
    """
    start = time.perf_counter()
    row = empty_row(path, "")
    try:
        with collect_warnings() as caught:  # this frame's own, whatever other threads do
            fingerprint = input_fingerprint(path)  # the file as it is read
            calibrator = settings.get("calibrator")
            if calibrator is None:
                calibrator = ColorFractionCalibrator(settings["sensor"], settings["reference"])
            ccd, rows, trace, axis = read_task_frame(path, settings, calibrator)
            row["date_obs"] = date_obs(ccd.meta)
            solution = calibrator.fit(ccd, rows=rows, trace=trace,
                                      trace_width=settings.get("trace_width"),
                                      dispersion_axis=axis, source=path,
                                      pattern="auto" if settings.get("pattern") == "auto"
                                      else None)
            solution.meta.update(fingerprint)  # what --resume compares
            solution.write(output, overwrite=bool(settings.get("overwrite", False)))
            reference_path = settings.get("reference_solution")
            if reference_path is not None:
                row.update(relative_row(solution, _reference_solution(reference_path)))
        quality = solution.quality
        accuracy = solution.rv_accuracy
        mean, err, change = dispersion_stats(solution)
        row.update(
            solution=output, status="ok",
            zero_point=float(solution.zero_point().to_value(u.m / u.s)),
            rv_precision=float(solution.rv_precision.to_value(u.m / u.s)),
            rv_accuracy=math.nan if accuracy is None else float(accuracy.to_value(u.m / u.s)),
            dispersion=mean, dispersion_err=err, dispersion_change_ppm=change,
            degree=int(getattr(solution.model, "degree", -1)),
            reduced_chi2=float(quality.get("reduced_chi2", math.nan)),
            masked_fraction=float(quality.get("masked_fraction", math.nan)),
            misfit=float(quality.get("misfit", math.nan)),
            snr=float(quality.get("snr", math.nan)),
            line_fraction=float(quality.get("line_fraction", math.nan)),
            warnings="; ".join(dict.fromkeys(" ".join(str(w.message).split())
                                             for w in caught))[:500],
        )
    except Exception as exc:  # noqa: BLE001 - a bad frame is reported, the batch goes on
        text = " ".join(str(exc).split()) or type(exc).__name__
        row.update(status="failed", solution="",
                   error=f"{type(exc).__name__}: {text}"[:500])
    row["elapsed"] = time.perf_counter() - start
    row["peak_rss"] = _peak_rss_mib()
    row["pid"] = os.getpid()
    return row


def _reference_path(path) -> str | None:
    """The batch's reference solution as an absolute path, read once here to check it."""
    if path is None:
        return None
    path = os.path.abspath(os.fspath(path))
    ColorWavelengthSolution.read(path)  # a bad file is an error before anything runs
    return path


@functools.lru_cache(maxsize=4)
def _reference_solution(path: str):
    """The reference solution of a batch, read once per process."""
    return ColorWavelengthSolution.read(path)


def _default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - macOS, Windows
        return max(1, os.cpu_count() or 1)


def _warm_up() -> bool:
    """Calibrate and write one small simulated frame (run on each worker at start-up).

    The first calibration in a process pays for imports, the ASDF extension and
    schema loading and other caches (about a second here); paying it at start-up
    keeps it out of the first frame of every worker.
    """
    import tempfile

    from ..sensor import SensorResponse
    from ..simulate import distorted_solutions, simulate_bayer_frame

    with collect_warnings():  # dropped: the warm-up frame's own warnings are no news
        sensor = SensorResponse.builtin("kai11002-like")
        truth = distorted_solutions(1, 64, seed=0)[0]
        sim = simulate_bayer_frame(sensor, truth, n_rows=8, noise=False)
        solution = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA,
                                           fit=FitOptions(degree=1)).fit(sim.ccd)
        with tempfile.TemporaryDirectory() as tmp:
            solution.write(os.path.join(tmp, "warm-up.asdf"))
    return True


class Cluster:
    """The Dask client of a batch and what to close afterwards.

    The ``client`` given; else one connected to ``scheduler`` (an address or a
    scheduler file, also given as ``client``) or ``DASK_SCHEDULER_ADDRESS``; else an
    embedded
    `distributed.LocalCluster` of ``n_workers`` processes (one thread each, no
    dashboard). Every worker is warmed up (imports, caches) before the first frame.
    """

    def __init__(self, client=None, scheduler=None, n_workers=None):
        if isinstance(client, (str, os.PathLike)):  # an address or a scheduler file
            client, scheduler = None, os.fspath(client)
        self.client, self._owned, self.startup = client, [], 0.0
        if client is not None:
            return
        from distributed import Client

        start = time.perf_counter()
        if scheduler is None:
            scheduler = os.environ.get("DASK_SCHEDULER_ADDRESS") or None
        if scheduler is not None:
            scheduler = str(scheduler)
            if os.path.isfile(scheduler) or scheduler.endswith(".json"):
                self.client = Client(scheduler_file=scheduler)
            else:
                self.client = Client(scheduler)
            self._owned = [self.client]
        else:
            import dask
            from distributed import LocalCluster

            # The workers' statistical profiler samples every task's stack every 10 ms,
            # and Dask's default MALLOC_TRIM_THRESHOLD_ of 64 kB hands every frame-sized
            # array back to the system, so the next frame page-faults it in again; on a
            # small machine each costs a good part of a frame's time.
            environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
            environ["MALLOC_TRIM_THRESHOLD_"] = 256 * 2**20
            with dask.config.set({"distributed.worker.profile.enabled": False,
                                  "distributed.nanny.pre-spawn-environ": environ}):
                cluster = LocalCluster(n_workers=_default_workers() if n_workers is None
                                       else int(n_workers), threads_per_worker=1,
                                       processes=True, dashboard_address=None)
            self.client = Client(cluster)
            self._owned = [self.client, cluster]
        try:  # import the task's modules on every worker now, not in the first task
            self.client.run(_warm_up)
        except Exception as exc:  # noqa: BLE001 - any failure: its workers cannot work
            # A worker that cannot import the package dies, and a batch waiting for
            # workers would wait for ever: say so now, with the workers' own error.
            self.close()
            detail = " ".join(" ".join(str(a) for a in exc.args).split()) or str(exc)
            raise CalibrationError(
                "the Dask workers cannot calibrate a frame: their start-up calibration "
                f"failed with {type(exc).__name__}: {detail[:300]}; "
                "check that the package imports in the workers' environment, or run "
                "with --serial (calibrate_files(serial=True)) to see the error here"
            ) from exc
        self.startup = time.perf_counter() - start

    def close(self):
        """Close what this object started, without the nanny's shutdown warnings."""
        import logging

        loggers = [logging.getLogger(n) for n in ("distributed", "distributed.nanny",
                                                  "distributed.worker", "distributed.core")]
        levels = [lg.level for lg in loggers]
        for lg in loggers:
            lg.setLevel(logging.ERROR)
        try:
            for item in self._owned:
                item.close()
        finally:
            for lg, level in zip(loggers, levels):
                lg.setLevel(level)


def _calibration_settings(calibration) -> tuple[dict, str | None]:
    """(the calibration files as absolute paths and the linearity limit, the pattern
    replacing ``BAYERPAT``) of ``calibrate_files(calibration=...)``."""
    calibration = dict(calibration or {})
    unknown = sorted(set(calibration) - set(CALIBRATION_KEYS) - {"pattern"})
    if unknown:
        raise ValueError(f"calibration has unknown keys {unknown}; use "
                         f"{', '.join(CALIBRATION_KEYS)} and pattern")
    pattern = calibration.pop("pattern", None)
    if pattern is not None:
        pattern = validate_pattern(pattern)
    out = {}
    for key, value in calibration.items():
        if value is None:
            continue
        if key == "linearity_limit":
            out[key] = float(value)
            continue
        if key in ("keywords", "select"):  # header keywords; frames of a SER video
            out[key] = dict(value) if key == "keywords" else value
            continue
        path = os.path.abspath(os.fspath(value))
        if not os.path.isfile(path):
            raise FileNotFoundError(f"the {key} file {value} does not exist")
        out[key] = path
    return out, pattern


#: The keywords of `calibrate_files` in 0.1 and their new spelling.
_SPELLINGS = {
    "sensor": "calibrate_files(frames, ColorFractionCalibrator(sensor, reference))",
    "reference": "calibrate_files(frames, ColorFractionCalibrator(sensor, reference))",
    "degree": "a calibrator with fit=FitOptions(degree=...)",
    "method": "a calibrator with fit=FitOptions(method=...)",
    **{k: f"a calibrator with extraction=ExtractionOptions({k}=...)"
       for k in ("rows", "trace", "trace_width", "dispersion_axis")},
    "pattern": "calibration={'pattern': ...} (replacing BAYERPAT), or a calibrator with "
               "extraction=ExtractionOptions(pattern='auto')",
    "scheduler": "client= (an address or a scheduler file)",
}


def calibrate_files(frames: Iterable[str | os.PathLike],
                    calibrator: ColorFractionCalibrator | None = None, *,
                    output_dir: str | os.PathLike, calibration: dict | None = None,
                    reference_solution: str | os.PathLike | None = None, client=None,
                    n_workers: int | None = None, serial: bool | str = False,
                    overwrite: bool = False, resume: bool = False,
                    progress: Callable[[int, int, dict], None] | None = None, **deprecated):
    """Calibrate many frames with one calibrator, one Dask task each, and write a summary.

    Each frame's solution is written atomically to ``output_dir/<stem>.asdf``; the
    summary (one row per frame, see `SUMMARY_COLUMNS`) to
    ``output_dir/summary.ecsv``, rewritten atomically as frames complete (at most
    every 2 s) and at the end, so an interrupted batch leaves a valid summary of
    what was done and no half-written file.

    Parameters
    ----------
    frames : iterable of str or path-like
        Frames (FITS or DSLR raw); resolved to absolute paths before submission.
        Their file stems must be distinct.
    calibrator : `~specutils_colorcal.ColorFractionCalibrator`
        The configured calibrator every frame is fitted with: all its options - the
        extraction's (the window: rows, trace, dispersion axis, pattern; background,
        rejection) and the fit's (model, degree, flux model, ...), the detector, the
        resolution - reach the workers.
    output_dir : str or path-like
        Directory for the solutions and the summary (created if missing).
    calibration : dict, optional
        How every frame is read: calibration files ``bias``, ``dark``, ``flat``,
        ``mask`` (paths) and ``linearity_limit`` (counts), as
        `~specutils_colorcal.frames.calibration.read_reduced_frame` takes them, and
        ``pattern``, a CFA pattern replacing the frames' ``BAYERPAT`` (their offsets and
        ``ROWORDER`` still apply).
    reference_solution : str or path-like, optional
        A solution file (ASDF) of the reference epoch: each row then holds the frame's
        change from it (the ``relative_*`` columns, `ColorWavelengthSolution.relative_to
        <specutils_colorcal.ColorWavelengthSolution.relative_to>`), the sensor error
        common to both removed.
    client : `distributed.Client` or str, optional
        Use this client (not closed afterwards), or connect to the scheduler at this
        address (``tcp://host:port``) or of this scheduler file (JSON). Default
        ``DASK_SCHEDULER_ADDRESS`` if set, else an embedded `distributed.LocalCluster`
        of ``n_workers`` processes with one thread each and no dashboard.
    n_workers : int, optional
        Workers of the embedded cluster (default: the usable cores).
    serial : bool or 'auto'
        Run in this process, one frame after the other (debugging, tiny batches);
        ``'auto'``: run the first two frames here, then the rest here or on a local
        cluster, whichever their measured time says is sooner
        (`~specutils_colorcal.batch.plan.cluster_pays`: the time of a frame x the
        frames left against a cluster's start-up and the free cores), and tell
        ``progress.note`` which. ``client`` or a scheduler given: that cluster.
    overwrite : bool
        Replace existing solutions; otherwise an existing one is an error before
        anything runs (`~specutils_colorcal.exceptions.OutputExistsError`).
    resume : bool
        Skip frames that are ``ok`` in the existing summary and whose solution file
        exists and records the frame as it is now (each solution's ``meta`` holds its
        input's ``input_size``, ``input_mtime`` and ``input_sha256``); redo the others
        (replacing their outputs), a frame changed since with a note to ``progress``.
    progress : callable, optional
        Called as ``progress(done, total, row)`` after each frame; if it has a
        ``note(text)`` method, that receives one-line notes (where the frames run, a
        frame calibrated again because its input changed).
    **deprecated
        The keywords of 0.1 - ``sensor``, ``reference``, ``degree``, ``method`` (a
        default calibrator), ``rows``, ``trace``, ``trace_width``, ``dispersion_axis``
        (its window), ``pattern``, ``scheduler`` -, with a `DeprecationWarning` naming
        the new spelling. Any other keyword is a `TypeError`.

    Returns
    -------
    `~astropy.table.Table`
        The summary, in the order of ``frames``; ``meta['startup']`` and
        ``meta['shutdown']`` hold the seconds spent starting and closing the cluster
        (0 for ``serial`` or an existing client).

    Raises
    ------
    ValueError
        Duplicate stems, no frames, or bad settings.
    FrameError
        Two frames that are one exposure (one file twice, a link, a copy of its pixels).
    TypeError
        No calibrator, or both a calibrator and ``sensor``/``reference``.
    OutputExistsError
        A solution exists and neither ``overwrite`` nor ``resume`` was given.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import (ColorFractionCalibrator, SensorResponse,
    ...                                 write_bayer_frame)
    >>> from specutils_colorcal.batch import calibrate_files
    >>> from specutils_colorcal.simulate import linear_reference, simulate_bayer_frame
    >>> sensor = SensorResponse.builtin("kai11002-like")
    >>> tmp = getfixture("tmp_path")
    >>> paths = [write_bayer_frame(simulate_bayer_frame(sensor, linear_reference(400),
    ...                                                 n_rows=16, seed=i).ccd,
    ...                            tmp / f"frame{i}.fits") for i in range(2)]
    >>> calibrator = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA)
    >>> summary = calibrate_files(paths, calibrator, output_dir=tmp / "out", serial=True)
    >>> summary["status"].tolist(), sorted(p.name for p in (tmp / "out").iterdir())
    (['ok', 'ok'], ['frame0.asdf', 'frame1.asdf', 'summary.ecsv'])
    """
    old = deprecated_keywords("calibrate_files", deprecated, _SPELLINGS)
    calibrator = _calibrator(calibrator, old)
    client = old.get("scheduler") if client is None else client
    if serial not in (True, False, "auto"):
        raise ValueError(f"serial must be True, False or 'auto', got {serial!r}")
    if serial == "auto" and (client is not None or os.environ.get("DASK_SCHEDULER_ADDRESS")):
        serial = False  # a cluster that runs already costs no start-up
    files = [os.path.abspath(os.fspath(p)) for p in frames]
    if not files:
        raise ValueError("no frames given")
    out = Path(output_dir).absolute()
    stems: dict[str, str] = {}
    for f in files:
        stem = Path(f).stem
        if stem in stems:
            raise ValueError(f"frames {stems[stem]} and {f} have the same stem {stem!r}: "
                             "their solutions would collide; rename one")
        stems[stem] = f
    outputs = [str(out / f"{Path(f).stem}.asdf") for f in files]
    summary_path = out / SUMMARY_NAME
    if out.exists() and not out.is_dir():
        raise UnsafePathError(f"output directory {out} is a file, not a directory; "
                              "choose another path")
    calibration, pattern = _calibration_settings(calibration)
    if old.get("pattern") is not None and old["pattern"] != "auto":
        pattern = validate_pattern(old["pattern"])
    check_distinct([*(("frame", f) for f in files),
                    *((k, v) for k, v in calibration.items()
                      if k in ("bias", "dark", "flat", "mask")),
                    *((("reference solution", reference_solution),) if reference_solution
                      else ())],
                   [*(("solution", o) for o in outputs), ("summary", summary_path)])
    check_distinct_exposures(files)
    if not (overwrite or resume) and out.is_dir():
        for o in outputs + [str(summary_path)]:
            check_output(o, overwrite=False)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        with directory_lock(out):
            return _run_batch(files, outputs, out, summary_path, client=client,
                              n_workers=n_workers, serial=serial, overwrite=overwrite,
                              resume=resume, progress=progress,
                              settings={"calibrator": calibrator, "pattern": pattern,
                                        "overwrite": bool(overwrite or resume),
                                        "calibration": calibration,
                                        "reference_solution":
                                            _reference_path(reference_solution)})
    finally:
        if created:  # a batch that wrote nothing leaves no directory behind
            with contextlib.suppress(OSError):
                out.rmdir()


def _run_batch(files, outputs, out, summary_path, *, client, n_workers, serial, overwrite,
               resume, progress, settings):
    """The body of `calibrate_files`, with the output directory locked."""
    if not (overwrite or resume):  # again, now that no other batch can write here
        for o in outputs + [str(summary_path)]:
            check_output(o, overwrite=False)
    earlier: list[dict[str, Any]] = []
    done: dict[str, dict[str, Any]] = {}
    listed: set[str] = set()
    if resume and summary_path.exists():
        changed: dict[str, str] = {}
        earlier, done, listed = resume_state(summary_path, files, outputs,
                                             overwrite=overwrite, changed=changed)
        for frame, reason in changed.items():
            _note(progress, f"colorcal: {frame} changed since it was calibrated: {reason}; "
                            "calibrating it again")
    if resume and not overwrite:  # a file the summary does not list as this frame's
        for f, o in zip(files, outputs):
            if f not in listed and os.path.lexists(o) and _solution_input(o) != f:
                raise OutputExistsError(
                    f"{o} exists and is not a solution of {f} (its input is "
                    f"{_solution_input(o) or 'unknown'}); --resume replaces only the "
                    "frame's own solution: pass --overwrite to replace it, or use another "
                    "output directory")
    todo = [(f, o) for f, o in zip(files, outputs) if f not in done]
    had_summary = summary_path.exists()
    total, count = len(files), len(done)
    state = {"last": 0.0}

    def record(row):
        nonlocal count
        done[row["file"]] = row
        count += 1
        if progress is not None:
            progress(count, total, row)
        now = time.monotonic()
        if now - state["last"] > 2.0:
            state["last"] = now
            write_summary(summary_table(earlier + [done[f] for f in files if f in done]),
                          summary_path)

    startup = shutdown = 0.0
    early = None
    try:
        if serial == "auto" and todo:
            early, load = _early_cluster(len(todo), n_workers)
            serial, todo = _measure_first(todo, record, settings, n_workers, progress,
                                          load=load)
        if serial or not todo:
            _discard(early)
            early = None
            for f, o in todo:
                record(calibrate_frame(f, o, settings))
        else:
            cluster = (Cluster(client=client, n_workers=n_workers) if early is None
                       else early.result())
            early = None
            startup = cluster.startup
            try:
                run_tasks(cluster.client, calibrate_frame,
                          [(f, o, settings) for f, o in todo], record,
                          lambda job, error: dict(empty_row(job[0], ""), error=error))
            finally:
                stop = time.perf_counter()
                cluster.close()
                shutdown = time.perf_counter() - stop
    except BaseException:  # interrupted: keep a valid summary of what was done
        _discard(early)
        if done or had_summary:
            write_summary(summary_table(earlier + [done[f] for f in files if f in done]),
                          summary_path)
        raise
    table = summary_table([done[f] for f in files])
    table.meta["startup"] = startup
    table.meta["shutdown"] = shutdown
    write_summary(summary_table(earlier + [done[f] for f in files]), summary_path)
    return table


def _note(progress, text: str) -> None:
    """Give ``text`` to ``progress.note`` when the progress callback has one."""
    note = getattr(progress, "note", None)
    if callable(note):
        note(text)


#: Frames from which ``serial="auto"`` starts the local cluster while it times the first
#: frames here, when the machine has a free core for every worker: so many frames pay
#: for a cluster on free cores whatever their time, and its start then overlaps the
#: measuring instead of following it.
EARLY_CLUSTER_FRAMES = 64


def _early_cluster(n_frames: int, n_workers):
    """(a future of the local `Cluster` started in a thread now, or None; the processes
    running before it, for `~specutils_colorcal.batch.plan.cluster_pays`, which must not
    count the cluster's own start as others' work). A cluster only for
    `EARLY_CLUSTER_FRAMES` frames or more on a machine with a free core per worker."""
    from .plan import busy_now, usable_cores

    if n_frames < EARLY_CLUSTER_FRAMES:
        return None, None
    load = busy_now()
    workers = _default_workers() if n_workers is None else int(n_workers)
    if usable_cores() - max(load - 1.0, 0.0) < workers:
        return None, load
    import concurrent.futures

    pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="colorcal-cluster")
    future = pool.submit(Cluster, n_workers=workers)
    pool.shutdown(wait=False)
    return future, load


def _discard(early) -> None:
    """Close a cluster started early that the batch does not use."""
    if early is None:
        return
    with contextlib.suppress(Exception):  # noqa: BLE001 - it failed to start: nothing to close
        early.result().close()


def _measure_first(todo, record, settings, n_workers, progress, *, load=None):
    """Run the first frames here and choose where the rest run by their measured cost
    (`~specutils_colorcal.batch.plan.cluster_pays`, with ``load`` the processes running
    before, default now): (serial, the frames left)."""
    from .plan import cluster_pays

    if len(todo) <= 2:
        _note(progress, f"colorcal: {len(todo)} frames: calibrating them in this process "
                        "(a local Dask cluster's start-up would not pay for so few; give "
                        "--n-workers N to start one)")
    times = []
    for f, o in todo[:2]:  # the first pays for imports and caches: the second is timed
        row = calibrate_frame(f, o, settings)
        times.append(float(row["elapsed"]))
        record(row)
    rest = todo[2:]
    if not rest:
        return True, rest
    faster, t_serial, t_cluster = cluster_pays(min(times), len(rest), n_workers=n_workers,
                                               load=load)
    where = ("a local Dask cluster" if faster
             else "this process (give --n-workers N to start a cluster anyway)")
    _note(progress, f"colorcal: a frame takes {min(times):.2f} s: the other {len(rest)} "
                    f"in {where} (estimated {t_serial:.0f} s here, {t_cluster:.0f} s on a "
                    "local cluster with its start-up)")
    return not faster, rest


def _solution_meta(path: str) -> dict | None:
    """The ``meta`` of a solution file, or None when it does not open as a solution."""
    from ..solution import ColorWavelengthSolution

    try:
        return dict(ColorWavelengthSolution.read(path).meta)
    except Exception:  # noqa: BLE001 - damaged, truncated, not ours: not a kept solution
        return None


def _solution_input(path: str) -> str | None:
    """The input frame a solution file was fitted to (its ``meta['input']``), or None
    when it does not open as a solution."""
    meta = _solution_meta(path)
    return None if meta is None else (str(meta.get("input", "")) or None)


def resume_state(summary_path: Path, files: list[str], outputs: list[str], *,
                 overwrite: bool = False,
                 changed: dict | None = None) -> tuple[list[dict], dict[str, dict], set[str]]:
    """What ``resume=True`` keeps from an earlier summary: (rows of frames not in this
    run, kept as they are; rows of this run's frames already done; this run's frames
    the summary lists).

    A row is done when it is ``ok``, its solution file still opens as a solution of
    that frame (a damaged or replaced file is calibrated again) and the frame is still
    the file that solution records (its size and SHA-256,
    `~specutils_colorcal.frames.inputs.input_changed`): a frame changed since is not
    done, and ``changed`` (a dict, when given) receives why. A frame of this run with
    the stem of another frame of the summary would replace that frame's solution: a
    `ValueError` unless ``overwrite`` (which drops the earlier row).
    """
    old = read_summary(summary_path)
    mine = {Path(f).stem: (f, o) for f, o in zip(files, outputs)}
    earlier, done, listed = [], {}, set()
    for r in old:
        row = {name: r[name] for name in old.colnames if name in SUMMARY_COLUMNS}
        row = {k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()}
        stem = Path(str(row["file"])).stem
        if stem not in mine:
            earlier.append(row)
            continue
        frame, output = mine[stem]
        if row["file"] != frame:
            if overwrite:
                continue
            raise ValueError(
                f"{frame} has the stem {stem!r} of {row['file']}, calibrated by an earlier "
                f"batch into {output}: resuming would replace that solution; rename the "
                "frame, use another output directory, or pass --overwrite (overwrite=True) "
                "to replace it")
        listed.add(frame)
        if row["status"] != "ok" or str(row.get("solution", "")) != output:
            continue
        meta = _solution_meta(output)
        if meta is None or str(meta.get("input", "")) != frame:
            continue
        reason = input_changed(frame, meta)
        if reason is None:
            done[frame] = row
        elif changed is not None:
            changed[frame] = reason
    return earlier, done, listed


def _calibrator(calibrator, old: dict) -> ColorFractionCalibrator:
    """The calibrator of a batch: the one given, or (0.1) a default one of ``sensor`` and
    ``reference``; the 0.1 window keywords applied to its extraction options."""
    sensor, reference = old.get("sensor"), old.get("reference")
    if calibrator is not None:
        if sensor is not None or reference is not None or "degree" in old or "method" in old:
            raise TypeError("give calibrator= or sensor=/reference= (with degree=, method=), "
                            "not both")
        if not isinstance(calibrator, ColorFractionCalibrator):
            raise TypeError(f"calibrator must be a ColorFractionCalibrator, got "
                            f"{type(calibrator).__name__}")
    elif sensor is None or reference is None:
        raise TypeError("give calibrator (a configured ColorFractionCalibrator)")
    else:
        degree, method = old.get("degree"), old.get("method")
        calibrator = ColorFractionCalibrator(sensor, reference, fit=FitOptions(
            degree=3 if degree is None else degree,
            method="forward" if method is None else method))
    window = {k: old[k] for k in ("rows", "trace", "trace_width", "dispersion_axis")
              if old.get(k) is not None}
    if old.get("pattern") == "auto":
        window["pattern"] = "auto"
    if window:
        calibrator = calibrator.replace(
            extraction=calibrator.extraction_options.replace(**window))
    return calibrator


def run_tasks(client, task, jobs, record, failed_row) -> None:
    """Run ``task(*job)`` on ``client`` for every job, one task each, as they complete.

    ``jobs`` are argument tuples whose first item is the frame's path (it names the
    task); ``record(row)`` receives each task's returned row, and a task that raised on
    the cluster (e.g. ``KilledWorker`` after two retries) is recorded as
    ``failed_row(job, "<Type>: <message>")``.
    """
    from distributed import as_completed

    futures = {}
    for job in jobs:
        future = client.submit(task, *job, retries=2, pure=False,
                               key=f"colorcal-{Path(job[0]).stem}-{os.urandom(4).hex()}")
        futures[future] = job
    for future in as_completed(futures):
        job = futures[future]
        try:
            row = future.result()
        except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker after retries
            row = failed_row(job, f"{type(exc).__name__}: {' '.join(str(exc).split())}"[:500])
        record(row)
        future.release()
