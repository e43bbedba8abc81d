"""Batch calibration of many frames on Dask, and drift monitoring over time.

`calibrate_files` runs one task per frame: read it, calibrate it, write
``DIR/<stem>.asdf`` atomically and return a small summary row (never arrays). The
tasks run on an embedded `distributed.LocalCluster` by default (processes, one thread
each, no dashboard), on an existing cluster given by a `distributed.Client`, a
scheduler address, a scheduler file or ``DASK_SCHEDULER_ADDRESS``, or in-process with
``serial=True``. A frame that fails is recorded with its reason and the batch goes on;
the summary table is written atomically to ``DIR/summary.ecsv`` while the batch runs,
so an interrupted run can be finished with ``resume=True``.

`drift_series` and `plot_drift` turn a summary into the instrument's drift: the
zero point and the dispersion against the time of observation (``DATE-OBS``).
"""

from __future__ import annotations

import math
import os
import sys
import time
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["calibrate_files", "calibrate_frame", "drift_series", "plot_drift",
           "read_summary", "SUMMARY_NAME", "SUMMARY_COLUMNS"]

SUMMARY_NAME = "summary.ecsv"

#: Columns of the summary table: name -> (dtype, unit, description).
SUMMARY_COLUMNS: dict[str, tuple[str, str | None, str]] = {
    "file": ("U", None, "input frame (absolute path)"),
    "solution": ("U", None, "solution file written (empty when failed)"),
    "status": ("U", None, "'ok' or 'failed'"),
    "error": ("U", None, "why the frame failed (empty when ok)"),
    "warnings": ("U", None, "warnings raised while reading and fitting the frame"),
    "date_obs": ("U", None, "DATE-OBS of the frame (ISO, UTC; empty when missing)"),
    "zero_point": ("f8", "m / s", "velocity zero point of the solution vs the reference"),
    "rv_precision": ("f8", "m / s", "1-sigma error of the zero point"),
    "dispersion": ("f8", "Angstrom / pix", "mean dispersion (last - first) / (N - 1)"),
    "dispersion_err": ("f8", "Angstrom / pix", "1-sigma error of the mean dispersion"),
    "dispersion_change_ppm": ("f8", None,
                              "mean dispersion / the reference's - 1, in parts per million"),
    "degree": ("i8", None, "degree of the fitted model (-1 when failed)"),
    "reduced_chi2": ("f8", None, "reduced chi-square of the fit"),
    "masked_fraction": ("f8", None, "fraction of trace pixels excluded"),
    "converged": ("bool", None, "whether the fit converged"),
    "misfit": ("f8", None, "colour-fraction model misfit, sqrt(reduced chi-square)"),
    "snr": ("f8", None, "median signal-to-noise ratio per position along the trace"),
    "line_fraction": ("f8", None, "fraction of positions in emission lines (> 0.01: the "
                      "lamp looks like a line source, not a continuum)"),
    "elapsed": ("f8", "s", "time spent on the frame"),
    "peak_rss": ("f8", "MiB", "peak resident memory of the process that ran the task"),
    "pid": ("i8", None, "process id that ran the task"),
}

_C_M_S = 299792458.0


# ---------------------------------------------------------------------------- the task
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


def _date_obs(meta) -> str:
    value = meta.get("DATE-OBS") if meta is not None else None
    if value is None or str(value).strip() == "":
        return ""
    from astropy.time import Time

    try:
        return Time(str(value).strip(), scale="utc").isot
    except ValueError:
        return ""


def _empty_row(path: str, solution: str) -> dict[str, Any]:
    return {"file": path, "solution": solution, "status": "failed", "error": "",
            "date_obs": "", "zero_point": math.nan, "rv_precision": math.nan,
            "dispersion": math.nan, "dispersion_err": math.nan,
            "dispersion_change_ppm": math.nan, "warnings": "", "degree": -1, "reduced_chi2": math.nan,
            "masked_fraction": math.nan, "converged": False, "misfit": math.nan,
            "snr": math.nan, "line_fraction": math.nan, "elapsed": math.nan,
            "peak_rss": math.nan, "pid": os.getpid()}


def _dispersion(solution) -> tuple[float, float, float]:
    """Mean dispersion, its 1-sigma error and its change vs the reference (ppm)."""
    from ._models import design_matrix

    n = solution.n_pixels
    ends = np.array([0.0, n - 1.0])
    lam = solution.wavelength(ends).value
    mean = (lam[1] - lam[0]) / (n - 1)
    b = design_matrix(solution.model, ends)
    g = (b[1] - b[0]) / (n - 1)
    err = float(np.sqrt(max(g @ solution.covariance @ g, 0.0)))
    change = math.nan
    ref = solution.reference_model
    if ref is not None:
        values = ref(ends)
        values = np.asarray(getattr(values, "value", values), dtype=float)
        ref_mean = (values[1] - values[0]) / (n - 1)
        change = 1e6 * (mean / ref_mean - 1.0)
    return float(mean), err, float(change)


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
        ``sensor``, ``reference``, ``rows``, ``dispersion_axis``, ``pattern``,
        ``degree``, ``method``, ``overwrite``.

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
    import astropy.units as u

    start = time.perf_counter()
    row = _empty_row(path, "")
    try:
        from .calibrator import ColorFractionCalibrator
        from .io import read_bayer_frame

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            rows = settings.get("rows")
            axis = settings.get("dispersion_axis", 1)
            # With the trace's rows known, read only those: a full frame is 20x larger.
            read_rows = rows if isinstance(rows, slice) and axis == 1 else None
            ccd = read_bayer_frame(path, pattern=settings.get("pattern"), rows=read_rows)
            row["date_obs"] = _date_obs(ccd.meta)
            calibrator = ColorFractionCalibrator(
                settings["sensor"], settings["reference"],
                method=settings.get("method", "forward"), degree=settings.get("degree", 3))
            solution = calibrator.fit(ccd, rows=None if read_rows is not None else rows,
                                      dispersion_axis=axis, source=path)
            solution.write(output, overwrite=bool(settings.get("overwrite", False)))
        quality = solution.quality
        mean, err, change = _dispersion(solution)
        row.update(
            solution=output, status="ok",
            zero_point=float(solution.zero_point().to_value(u.m / u.s)),
            rv_precision=float(solution.rv_precision.to_value(u.m / u.s)),
            dispersion=mean, dispersion_err=err, dispersion_change_ppm=change,
            degree=int(getattr(solution.model, "degree", settings.get("degree", 3))),
            reduced_chi2=float(quality.get("reduced_chi2", math.nan)),
            masked_fraction=float(quality.get("masked_fraction", math.nan)),
            converged=bool(quality.get("converged", False)),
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


# ---------------------------------------------------------------------------- summary
def _summary_table(rows: list[dict[str, Any]]):
    import astropy.units as u
    from astropy.table import Column, Table

    table = Table()
    for name, (dtype, unit, description) in SUMMARY_COLUMNS.items():
        values = [r.get(name) for r in rows]
        if dtype == "U":
            data = np.array([str(v) for v in values], dtype=str) if values else \
                np.array([], dtype="U1")
        else:
            data = np.array(values, dtype=dtype) if values else np.array([], dtype=dtype)
        table[name] = Column(data, unit=None if unit is None else u.Unit(unit),
                             description=description)
    table.meta["comments"] = ["specutils-colorcal batch summary; one row per frame"]
    return table


def read_summary(path: str | os.PathLike):
    """Read a batch summary written by `calibrate_files`.

    Parameters
    ----------
    path : str or path-like
        ``DIR/summary.ecsv``, or the directory holding it.

    Returns
    -------
    `~astropy.table.Table`

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        Not a batch summary (a column is missing).
    """
    from astropy.table import Table

    path = Path(path)
    if path.is_dir():
        path = path / SUMMARY_NAME
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such batch summary; run 'colorcal batch' first")
    try:
        table = Table.read(path, format="ascii.ecsv")
    except Exception as exc:  # noqa: BLE001 - any parse failure is a bad file
        raise ValueError(f"{path}: not a readable ECSV table ({exc})") from None
    for name in table.colnames:  # ECSV reads empty strings back as masked
        if table[name].dtype.kind == "U" and getattr(table[name], "mask", None) is not None:
            table[name] = table[name].filled("")
    missing = [c for c in ("file", "status", "date_obs", "zero_point", "rv_precision")
               if c not in table.colnames]
    if missing:
        raise ValueError(f"{path}: not a colorcal batch summary (missing columns "
                         f"{', '.join(missing)})")
    return table


def _write_summary(table, path: Path) -> None:
    from ._fileio import atomic_output

    with atomic_output(path, overwrite=True) as tmp:
        table.write(tmp, format="ascii.ecsv")


# ---------------------------------------------------------------------------- clients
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

    import astropy.units as u

    from .calibrator import ColorFractionCalibrator
    from .simulate import distorted_solutions, simulate_bayer_frame

    sensor = "kai11002-like"
    truth = distorted_solutions(1, 64, seed=0)[0]
    from .sensor import resolve_sensor

    sim = simulate_bayer_frame(resolve_sensor(sensor), truth, n_rows=8, noise=False)
    solution = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA, degree=1).fit(sim.ccd)
    with tempfile.TemporaryDirectory() as tmp:
        solution.write(os.path.join(tmp, "warm-up.asdf"))
    return True


class _Cluster:
    """The client to use and what to close afterwards."""

    def __init__(self, client=None, scheduler=None, n_workers=None):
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
        except Exception:  # noqa: BLE001 - a worker that cannot import fails its tasks
            pass
        self.startup = time.perf_counter() - start

    def close(self):
        for item in self._owned:
            item.close()


# ---------------------------------------------------------------------------- batch
def _resolve_sensor(sensor):
    if isinstance(sensor, (str, os.PathLike)) and os.path.isfile(sensor):
        return os.path.abspath(sensor)
    return sensor


def calibrate_files(paths: Iterable[str | os.PathLike], *, sensor, reference,
                    output_dir: str | os.PathLike, client=None, scheduler: str | None = None,
                    n_workers: int | None = None, serial: bool = False,
                    overwrite: bool = False, resume: bool = False, rows=None,
                    dispersion_axis: int = 1, pattern: str | None = None, degree: int = 3,
                    method: str = "forward",
                    progress: Callable[[int, int, dict], None] | None = None):
    """Calibrate many frames, one Dask task each, and write a summary table.

    Each frame's solution is written atomically to ``output_dir/<stem>.asdf``; the
    summary (one row per frame, see `SUMMARY_COLUMNS`) to
    ``output_dir/summary.ecsv``, rewritten atomically as frames complete (at most
    every 2 s) and at the end, so an interrupted batch leaves a valid summary of
    what was done and no half-written file.

    Parameters
    ----------
    paths : iterable of str or path-like
        Frames (FITS or DSLR raw); resolved to absolute paths before submission.
        Their file stems must be distinct.
    sensor : `~specutils_colorcal.SensorResponse` or str
        The sensor response, a built-in name or an ECSV file.
    reference : `~astropy.units.Quantity` pair or astropy model
        The nominal solution (see `~specutils_colorcal.ColorFractionCalibrator`).
    output_dir : str or path-like
        Directory for the solutions and the summary (created if missing).
    client : `distributed.Client`, optional
        Use this client (not closed afterwards).
    scheduler : str, optional
        A scheduler address (``tcp://host:port``) or a scheduler file (JSON) of an
        existing cluster. Default ``DASK_SCHEDULER_ADDRESS`` if set, else an
        embedded `distributed.LocalCluster` of ``n_workers`` processes with one
        thread each and no dashboard.
    n_workers : int, optional
        Workers of the embedded cluster (default: the usable cores).
    serial : bool
        Run in this process, one frame after the other (debugging, tiny batches).
    overwrite : bool
        Replace existing solutions; otherwise an existing one is an error before
        anything runs (`~specutils_colorcal.exceptions.OutputExistsError`).
    resume : bool
        Skip frames that are ``ok`` in the existing summary and whose solution file
        exists; redo the others (replacing their outputs).
    rows : slice, optional
        Cross-dispersion rows of the trace.
    dispersion_axis : int
        1 (columns, default) or 0.
    pattern : str, optional
        CFA pattern replacing the frames' ``BAYERPAT``.
    degree : int
        Degree of the fitted model.
    method : {"forward", "paper"}
        The estimator.
    progress : callable, optional
        Called as ``progress(done, total, row)`` after each frame.

    Returns
    -------
    `~astropy.table.Table`
        The summary, in the order of ``paths``; ``meta['startup']`` and
        ``meta['shutdown']`` hold the seconds spent starting and closing the cluster
        start-up time in seconds (0 for ``serial`` or an existing client).

    Raises
    ------
    ValueError
        Duplicate stems, no frames, or bad settings.
    OutputExistsError
        A solution exists and neither ``overwrite`` nor ``resume`` was given.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import SensorResponse, write_bayer_frame
    >>> from specutils_colorcal.batch import calibrate_files
    >>> from specutils_colorcal.simulate import linear_reference, simulate_bayer_frame
    >>> sensor = SensorResponse.builtin("kai11002-like")
    >>> tmp = getfixture("tmp_path")
    >>> paths = [write_bayer_frame(simulate_bayer_frame(sensor, linear_reference(400),
    ...                                                 n_rows=16, seed=i).ccd,
    ...                            tmp / f"frame{i}.fits") for i in range(2)]
    >>> summary = calibrate_files(paths, sensor=sensor, reference=[4700, 7000] * u.AA,
    ...                           output_dir=tmp / "out", serial=True)
    >>> summary["status"].tolist(), sorted(p.name for p in (tmp / "out").iterdir())
    (['ok', 'ok'], ['frame0.asdf', 'frame1.asdf', 'summary.ecsv'])
    """
    from ._fileio import check_output
    from .calibrator import ColorFractionCalibrator

    files = [os.path.abspath(os.fspath(p)) for p in paths]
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
    sensor = _resolve_sensor(sensor)
    # Validate the settings once here (clear error before any task runs).
    ColorFractionCalibrator(sensor, reference, method=method, degree=degree)
    out.mkdir(parents=True, exist_ok=True)
    summary_path = out / SUMMARY_NAME

    done: dict[str, dict[str, Any]] = {}
    if resume and summary_path.exists():
        old = read_summary(summary_path)
        for r in old:
            row = {name: r[name] for name in old.colnames if name in SUMMARY_COLUMNS}
            row = {k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()}
            if row["status"] == "ok" and row["file"] in stems.values() \
                    and os.path.isfile(str(row.get("solution", ""))):
                done[row["file"]] = row
    if not (overwrite or resume):
        for o in outputs + [str(summary_path)]:
            check_output(o, overwrite=False)
    settings = {"sensor": sensor, "reference": reference, "rows": rows,
                "dispersion_axis": dispersion_axis, "pattern": pattern, "degree": degree,
                "method": method, "overwrite": True if (overwrite or resume) else False}
    todo = [(f, o) for f, o in zip(files, outputs) if f not in done]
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
            _write_summary(_summary_table([done[f] for f in files if f in done]),
                           summary_path)

    startup = shutdown = 0.0
    try:
        if serial or not todo:
            for f, o in todo:
                record(calibrate_frame(f, o, settings))
        else:
            cluster = _Cluster(client=client, scheduler=scheduler, n_workers=n_workers)
            startup = cluster.startup
            try:
                _run_distributed(cluster.client, todo, settings, record)
            finally:
                stop = time.perf_counter()
                cluster.close()
                shutdown = time.perf_counter() - stop
    except BaseException:  # interrupted: keep a valid summary of what was done
        _write_summary(_summary_table([done[f] for f in files if f in done]), summary_path)
        raise
    table = _summary_table([done[f] for f in files])
    table.meta["startup"] = startup
    table.meta["shutdown"] = shutdown
    _write_summary(table, summary_path)
    return table


def _run_distributed(client, todo, settings, record) -> None:
    from distributed import as_completed

    futures = {}
    for f, o in todo:
        future = client.submit(calibrate_frame, f, o, settings, retries=2,
                               pure=False, key=f"colorcal-{Path(f).stem}-{os.urandom(4).hex()}")
        futures[future] = (f, o)
    for future in as_completed(futures):
        f, o = futures[future]
        try:
            row = future.result()
        except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker after retries
            row = _empty_row(f, "")
            row["error"] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"[:500]
        record(row)
        future.release()


# ---------------------------------------------------------------------------- drift
def drift_series(summary):
    """Zero point and dispersion of the ``ok`` frames of a batch against time.

    Parameters
    ----------
    summary : `~astropy.table.Table`, str or path-like
        A summary from `calibrate_files`, or its file (or directory).

    Returns
    -------
    `~astropy.table.QTable`
        Sorted by time, one row per ``ok`` frame with a ``DATE-OBS``: ``time``
        (`~astropy.time.Time`), ``hours`` since the first frame, ``file``,
        ``zero_point`` and ``zero_point_err`` (m/s), ``dispersion_change_ppm`` and
        ``dispersion_change_ppm_err`` (parts per million of the reference's mean
        dispersion; NaN when the summary lacks them). ``meta``
        holds the weighted linear drift rate of the zero point, ``zero_point_slope``
        and ``zero_point_slope_err`` (m/s per hour), and ``n_skipped`` (frames failed
        or without ``DATE-OBS``).

    Raises
    ------
    ValueError
        No ``ok`` frame with a ``DATE-OBS``.

    Examples
    --------
    >>> from astropy.table import Table
    >>> from specutils_colorcal.batch import drift_series
    >>> t = Table({"file": ["a.fits", "b.fits", "c.fits"], "status": ["ok"] * 3,
    ...            "date_obs": ["2026-01-01T00:00:00", "2026-01-01T02:00:00",
    ...                         "2026-01-01T01:00:00"],
    ...            "zero_point": [0.0, 20.0, 10.0], "rv_precision": [1.0, 1.0, 1.0]})
    >>> d = drift_series(t)
    >>> d["hours"].value.round(6).tolist(), round(d.meta["zero_point_slope"], 6)
    ([0.0, 1.0, 2.0], 10.0)
    """
    import astropy.units as u
    from astropy.table import QTable, Table
    from astropy.time import Time

    table = summary if isinstance(summary, Table) else read_summary(summary)
    status = np.array([str(s) for s in table["status"]])
    dates = np.array([str(s).strip() for s in table["date_obs"]])
    use = (status == "ok") & (dates != "") & (dates != "--")
    if not use.any():
        raise ValueError("no calibrated frame with a DATE-OBS in the summary; drift "
                         "needs the time of each observation")
    sub = table[use]
    times = Time(list(dates[use]), scale="utc")
    order = np.argsort(times.jd)
    sub, times = sub[order], times[order]

    def values(name):
        if name not in sub.colnames:
            return np.full(len(sub), np.nan)
        return np.asarray(getattr(sub[name], "value", sub[name]), dtype=float)

    out = QTable()
    out["time"] = times
    out["hours"] = (times - times[0]).to_value(u.h) * u.h
    out["file"] = [str(f) for f in sub["file"]]
    out["zero_point"] = values("zero_point") * (u.m / u.s)
    out["zero_point_err"] = values("rv_precision") * (u.m / u.s)
    disp, disp_err = values("dispersion"), values("dispersion_err")
    with np.errstate(invalid="ignore", divide="ignore"):
        out["dispersion_change_ppm"] = values("dispersion_change_ppm")
        out["dispersion_change_ppm_err"] = 1e6 * disp_err / np.abs(disp)
    slope, slope_err = _weighted_slope(out["hours"].value, out["zero_point"].value,
                                       out["zero_point_err"].value)
    out.meta["zero_point_slope"] = slope
    out.meta["zero_point_slope_err"] = slope_err
    out.meta["slope_unit"] = "m / s / h"
    out.meta["n_skipped"] = int((~use).sum())
    return out


def _weighted_slope(t, y, err) -> tuple[float, float]:
    good = np.isfinite(t) & np.isfinite(y) & np.isfinite(err) & (err > 0)
    if good.sum() < 2 or np.ptp(t[good]) == 0:
        return math.nan, math.nan
    w = 1.0 / err[good] ** 2
    a = np.vstack([np.ones(good.sum()), t[good]]).T
    cov = np.linalg.inv(a.T @ (a * w[:, None]))
    beta = cov @ (a.T @ (w * y[good]))
    return float(beta[1]), float(np.sqrt(cov[1, 1]))


def plot_drift(summary, ax=None):
    """Plot the zero point and the dispersion change against time, with error bars.

    Uses matplotlib's object API (no pyplot state), so it is safe in scripts,
    servers and notebooks alike.

    Parameters
    ----------
    summary : `~astropy.table.Table`, str or path-like
        A batch summary (see `drift_series`), or the table `drift_series` returned.
    ax : `~matplotlib.axes.Axes` or pair of Axes, optional
        Where to draw: one Axes gets the zero point only; a pair gets the zero point
        and the dispersion change. Default a new figure with two panels.

    Returns
    -------
    `~matplotlib.figure.Figure`

    Examples
    --------
    >>> from astropy.table import Table
    >>> from specutils_colorcal.batch import plot_drift
    >>> t = Table({"file": ["a", "b"], "status": ["ok", "ok"],
    ...            "date_obs": ["2026-01-01T00:00:00", "2026-01-01T01:00:00"],
    ...            "zero_point": [0.0, 5.0], "rv_precision": [1.0, 1.0]})
    >>> fig = plot_drift(t)
    >>> len(fig.axes)
    2
    """
    from astropy.table import Table

    data = summary if (isinstance(summary, Table) and "hours" in summary.colnames) \
        else drift_series(summary)
    if ax is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(7.5, 5.5), layout="constrained")
        axes = list(fig.subplots(2, 1, sharex=True))
    else:
        axes = list(ax) if isinstance(ax, (list, tuple, np.ndarray)) else [ax]
        fig = axes[0].figure
    t = data["hours"].value
    zp, zp_err = data["zero_point"].value, data["zero_point_err"].value
    axes[0].errorbar(t, zp, yerr=zp_err, fmt="o", ms=3, capsize=2, label="frames")
    slope = data.meta.get("zero_point_slope", math.nan)
    if np.isfinite(slope):
        w = 1.0 / zp_err**2
        intercept = np.sum(w * (zp - slope * t)) / np.sum(w)
        axes[0].plot(t, intercept + slope * t, "-", color="C1",
                     label=f"linear drift {slope:.3g} ± "
                           f"{data.meta.get('zero_point_slope_err', math.nan):.2g} m/s/h")
        axes[0].legend(loc="best", fontsize="small")
    axes[0].set_ylabel("zero point vs reference [m/s]")
    axes[0].set_title(f"Drift from colour: {len(data)} frames from "
                      f"{data['time'][0].isot[:19]}")
    if len(axes) > 1:
        dc = np.asarray(data["dispersion_change_ppm"], dtype=float)
        dc_err = np.asarray(data["dispersion_change_ppm_err"], dtype=float)
        axes[1].errorbar(t, dc, yerr=dc_err, fmt="s", ms=3, capsize=2, color="C2")
        axes[1].set_ylabel("dispersion change [ppm]")
    axes[-1].set_xlabel("hours since first frame")
    for a in axes:
        a.grid(True, alpha=0.3)
    return fig
