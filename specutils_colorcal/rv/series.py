"""RV time series of many science frames, one Dask task per frame (``colorcal rv``).

Each frame is read, calibrated by its own colours (a configured
`~specutils_colorcal.ColorFractionCalibrator`), its spectrum
(`~specutils_colorcal.ColorWavelengthSolution.spectrum`) measured against the template
(`~specutils_colorcal.rv.measure_radial_velocity`) and barycentric-corrected from its
header; the task (`measure_rv_frame`) returns one small row of plain scalars. The
frames run through the batch machinery (`specutils_colorcal.batch.run`): an embedded
`distributed.LocalCluster`, an existing cluster, or in this process (``serial``).

Quality flags (column ``flags``, comma-separated, empty when none):

=======================  =================================================================
``calibration-misfit``   the colour fit's reduced chi-square exceeds 2
``calibration-warning``  the calibration raised a warning (column ``warnings``)
``rv-misfit``            the RV fit's reduced chi-square exceeds 3 (λ errors alone raise it
                         above 1 when they exceed the lines' precision; far above means
                         template mismatch)
``rv-clipped``           more than 1 % of the pixels were clipped as outliers
=======================  =================================================================
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterable
from typing import Any

import astropy.units as u

from .._utils.warn import collect_warnings
from .._utils.deprecation import deprecated_keywords

__all__ = ["RV_COLUMNS", "measure_rv_frame", "measure_rv_files", "rv_table"]

#: Columns of the RV table: name -> (dtype, unit, description).
RV_COLUMNS: dict[str, tuple[str, str | None, str]] = {
    "frame": ("U", None, "input frame (absolute path)"),
    "status": ("U", None, "'ok' or 'failed'"),
    "error": ("U", None, "why the frame failed (empty when ok)"),
    "time": ("f8", "d", "mid-exposure: BJD_TDB, or MJD_UTC without barycentric correction"),
    "rv": ("f8", "m / s", "radial velocity (barycentric unless the table meta says not)"),
    "rv_err": ("f8", "m / s", "total 1-sigma error: lines and calibration in quadrature"),
    "rv_err_lines": ("f8", "m / s", "photon-noise error of the lines (Bouchy et al. 2001)"),
    "rv_err_calibration": ("f8", "m / s", "line-weighted zero-point error of the solution"),
    "rv_topocentric": ("f8", "m / s", "velocity measured against the template"),
    "barycentric_correction": ("f8", "m / s", "astropy's barycentric correction (0 if none)"),
    "zero_point": ("f8", "m / s", "zero point of the frame's solution vs the reference"),
    "zero_point_lines": ("f8", "m / s", "the same, weighted by the lines' velocity weights"),
    "rv_precision": ("f8", "m / s", "uniform-weight zero-point error of the solution"),
    "quality_factor": ("f8", None, "Bouchy quality factor Q of the spectrum"),
    "rv_chi2": ("f8", None, "reduced chi-square of the RV fit"),
    "calibration_chi2": ("f8", None, "reduced chi-square of the colour fit"),
    "snr": ("f8", None, "median signal-to-noise ratio per position along the trace"),
    "n_pixels": ("i8", None, "pixels in the RV fit"),
    "n_clipped": ("i8", None, "pixels clipped as outliers in the RV fit"),
    "flags": ("U", None, "quality flags, comma-separated (see the documentation)"),
    "warnings": ("U", None, "the package's warnings while reading, calibrating, measuring"),
    "elapsed": ("f8", "s", "time spent on the frame"),
}

_CAL_CHI2_LIMIT, _RV_CHI2_LIMIT, _CLIP_LIMIT = 2.0, 3.0, 0.01


def _empty_row(path: str) -> dict[str, Any]:
    row = {name: (math.nan if dtype == "f8" else -1 if dtype == "i8" else "")
           for name, (dtype, _, _) in RV_COLUMNS.items()}
    row.update(frame=path, status="failed")
    return row


def _flags(cal_chi2, result, caught) -> str:
    flags = []
    if cal_chi2 > _CAL_CHI2_LIMIT:
        flags.append("calibration-misfit")
    if caught:
        flags.append("calibration-warning")
    if result.reduced_chi2 > _RV_CHI2_LIMIT:
        flags.append("rv-misfit")
    if result.n_clipped > _CLIP_LIMIT * (result.n_pixels + result.n_clipped):
        flags.append("rv-clipped")
    return ",".join(flags)


def measure_rv_frame(path: str, settings: dict[str, Any]) -> dict[str, Any]:
    """Calibrate one science frame by its colours and measure its RV: the task of
    `measure_rv_files`.

    It never raises for a bad frame: the failure is returned as ``status='failed'``
    with a one-line ``error``.

    Parameters
    ----------
    path : str
        Absolute path of the frame (FITS or DSLR raw).
    settings : dict
        ``calibrator`` (a configured `~specutils_colorcal.ColorFractionCalibrator`),
        ``template`` (a `~specutils_colorcal.rv.Template`), and optionally
        ``calibration``, ``pattern``, ``rows``, ``dispersion_axis`` (as
        `~specutils_colorcal.batch.calibrate_frame` takes them), ``barycentric`` (default True),
        ``location``, ``observatory`` and ``rv_options`` (keywords of
        `~specutils_colorcal.rv.measure_radial_velocity`).

    Returns
    -------
    dict
        One row (the keys of `RV_COLUMNS`).
    """
    from ..batch.run import read_task_frame
    from .barycentric import (apply_barycentric_correction, barycentric_correction,
                              observation_midpoint)
    from .measure import measure_radial_velocity

    start = time.perf_counter()
    row = _empty_row(path)
    try:
        with collect_warnings() as caught:  # this frame's own, whatever other threads do
            ccd, rows, trace, axis = read_task_frame(path, settings, settings["calibrator"])
            if settings.get("barycentric", True):
                correction = barycentric_correction(ccd.meta,
                                                    location=settings.get("location"),
                                                    observatory=settings.get("observatory"))
                when, bc = correction.bjd_tdb, correction.velocity
            else:
                when, bc = float(observation_midpoint(ccd.meta).mjd), 0.0 * (u.m / u.s)
            solution = settings["calibrator"].fit(ccd, rows=rows, trace=trace,
                                                  dispersion_axis=axis, source=path)
            n_cal_warnings = len(caught)
            result = measure_radial_velocity(solution.spectrum(), settings["template"],
                                             solution=solution,
                                             **dict(settings.get("rv_options") or {}))
        m_s = u.m / u.s
        quality = solution.quality
        cal_chi2 = float(quality.get("reduced_chi2", math.nan))
        row.update(
            status="ok", time=when,
            rv=float(apply_barycentric_correction(result.rv, bc).to_value(m_s)),
            rv_err=float(result.rv_err.to_value(m_s)),
            rv_err_lines=float(result.rv_err_lines.to_value(m_s)),
            rv_err_calibration=float(result.rv_err_calibration.to_value(m_s)),
            rv_topocentric=float(result.rv.to_value(m_s)),
            barycentric_correction=float(bc.to_value(m_s)),
            zero_point=float(solution.zero_point().to_value(m_s)),
            zero_point_lines=float(result.zero_point_lines.to_value(m_s)),
            rv_precision=float(solution.rv_precision.to_value(m_s)),
            quality_factor=result.quality_factor, rv_chi2=result.reduced_chi2,
            calibration_chi2=cal_chi2, snr=float(quality.get("snr", math.nan)),
            n_pixels=result.n_pixels, n_clipped=result.n_clipped,
            flags=_flags(cal_chi2, result, caught[:n_cal_warnings]),
            warnings="; ".join(dict.fromkeys(" ".join(str(w.message).split())
                                             for w in caught))[:500])
    except Exception as exc:  # noqa: BLE001 - a bad frame is reported, the series goes on
        text = " ".join(str(exc).split()) or type(exc).__name__
        row.update(status="failed", error=f"{type(exc).__name__}: {text}"[:500])
    row["elapsed"] = time.perf_counter() - start
    return row


def rv_table(rows: list[dict[str, Any]], *, barycentric: bool = True):
    """The RV table (`~astropy.table.Table`, the columns of `RV_COLUMNS`) of task rows."""
    from ..batch.summary import summary_table

    table = summary_table(rows, columns=RV_COLUMNS)
    table.meta["time_system"] = "BJD_TDB" if barycentric else "MJD_UTC"
    table.meta["rv_frame"] = "barycentric" if barycentric else "topocentric"
    table.meta["comments"] = ["specutils-colorcal self-calibrated radial velocities; one row "
                              "per frame"]
    return table


#: The keywords of `measure_rv_files` in 0.1 and their new spelling.
_SPELLINGS = {
    "rows": "a calibrator with extraction=ExtractionOptions(rows=...)",
    "dispersion_axis": "a calibrator with extraction=ExtractionOptions(dispersion_axis=...)",
    "pattern": "calibration={'pattern': ...} (replacing BAYERPAT)",
    "location": "site= (an EarthLocation)",
    "observatory": "site= (an observatory name)",
    "scheduler": "client= (an address or a scheduler file)",
}


def measure_rv_files(paths: Iterable[str | os.PathLike], *, calibrator, template,
                     calibration: dict | None = None, barycentric: bool = True, site=None,
                     rv_options: dict | None = None, client=None, n_workers: int | None = None,
                     serial: bool = False,
                     progress: Callable[[int, int, dict], None] | None = None, **deprecated):
    """Self-calibrated RVs of many science frames, one task per frame.

    Parameters
    ----------
    paths : iterable of str or path-like
        Science frames (FITS or DSLR raw), resolved to absolute paths.
    calibrator : `~specutils_colorcal.ColorFractionCalibrator`
        Configured for the sensor and reference (its extraction options give the
        window); its fit options' ``flux`` must be ``"per-position"``.
    template : `~specutils.Spectrum` or `~specutils_colorcal.rv.Template`
        The RV template (continuum-normalised once here when a Spectrum).
    calibration : dict, optional
        How every frame is read, as for `~specutils_colorcal.batch.calibrate_files`:
        calibration files (``bias``, ``dark``, ``flat``, ``mask``), ``linearity_limit``
        and ``pattern`` (replacing the frames' ``BAYERPAT``).
    barycentric : bool
        Correct to the barycentre from the headers (default); False gives topocentric
        velocities and MJD_UTC times.
    site : `~astropy.coordinates.EarthLocation` or str, optional
        The site (a location, or an observatory name of astropy's registry) instead of
        the headers' (`~specutils_colorcal.rv.barycentric_correction`).
    rv_options : dict, optional
        More keywords of `~specutils_colorcal.rv.measure_radial_velocity`.
    client, n_workers, serial :
        Where the tasks run (as for `~specutils_colorcal.batch.calibrate_files`).
    progress : callable, optional
        Called as ``progress(done, total, row)`` after each frame.
    **deprecated
        The keywords of 0.1 (``rows``, ``dispersion_axis``, ``pattern``, ``location``,
        ``observatory``, ``scheduler``), with a `DeprecationWarning` naming the new
        spelling. Any other keyword is a `TypeError`.

    Returns
    -------
    `~astropy.table.Table`
        One row per frame in the order of ``paths`` (`RV_COLUMNS`); ``meta`` says the
        time system and velocity frame.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import ColorFractionCalibrator
    >>> from specutils_colorcal.rv import measure_rv_files
    >>> from specutils_colorcal.simulate import synthetic_star
    >>> table = measure_rv_files(["/nonexistent.fits"], serial=True,
    ...     calibrator=ColorFractionCalibrator("kai11002-like", [4700, 7000] * u.AA),
    ...     template=synthetic_star(seed=1).template())
    >>> str(table["status"][0]), table["error"][0].split(":")[0]
    ('failed', 'FileNotFoundError')
    """
    from ..batch.run import Cluster, run_tasks
    from ..calibrate.calibrator import ColorFractionCalibrator
    from .template import Template

    old = deprecated_keywords("measure_rv_files", deprecated, _SPELLINGS)
    if not isinstance(calibrator, ColorFractionCalibrator):
        raise TypeError(f"calibrator must be a ColorFractionCalibrator, got "
                        f"{type(calibrator).__name__}")
    fit = calibrator.fit_options
    if fit.flux != "per-position" or fit.method != "forward":
        raise ValueError("self-calibrated RVs need method='forward' with flux='per-position' "
                         "(a smooth flux is biased by the star's lines and has none)")
    window = {k: old[k] for k in ("rows", "dispersion_axis") if old.get(k) is not None}
    if window:
        calibrator = calibrator.replace(
            extraction=calibrator.extraction_options.replace(**window))
    calibration = dict(calibration or {})
    pattern = calibration.pop("pattern", old.get("pattern"))
    location, observatory = old.get("location"), old.get("observatory")
    if site is not None:
        location, observatory = (site, None) if not isinstance(site, str) else (None, site)
    client = old.get("scheduler") if client is None else client
    if not isinstance(template, Template):
        template = Template.from_spectrum(template)
    files = [os.path.abspath(os.fspath(p)) for p in paths]
    if not files:
        raise ValueError("no frames given")
    twice = sorted({f for f in files if files.count(f) > 1})
    if twice:
        raise ValueError(f"frame {twice[0]} is given more than once; give each frame once")
    settings = {"calibrator": calibrator, "template": template, "pattern": pattern,
                "calibration": {k: v for k, v in calibration.items() if v is not None},
                "barycentric": bool(barycentric), "location": location,
                "observatory": observatory, "rv_options": dict(rv_options or {})}
    done: dict[int, dict[str, Any]] = {}
    index = {f: i for i, f in enumerate(files)}

    def record(row):
        done[index[row["frame"]]] = row
        if progress is not None:
            progress(len(done), len(files), row)

    if serial or len(files) == 1 and client is None:
        for f in files:
            record(measure_rv_frame(f, settings))
    else:
        cluster = Cluster(client=client, n_workers=n_workers)
        try:
            run_tasks(cluster.client, measure_rv_frame, [(f, settings) for f in files], record,
                      lambda job, error: dict(_empty_row(job[0]), error=error))
        finally:
            cluster.close()
    return rv_table([done[i] for i in range(len(files))], barycentric=barycentric)
