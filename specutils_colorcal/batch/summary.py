"""The batch summary: one row per frame, written atomically as the batch runs."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import astropy.units as u
import numpy as np
from astropy.table import Column, Table

from .._utils.files import atomic_output, check_text_header
from ..fit.models import design_matrix, model_wavelengths

__all__ = ["SUMMARY_NAME", "SUMMARY_COLUMNS", "RELATIVE_COLUMNS", "relative_row",
           "empty_row", "summary_table", "read_summary",
           "write_summary", "date_obs", "dispersion_stats", "parse_utc"]

SUMMARY_NAME = "summary.ecsv"

#: Columns of the summary table: name -> (dtype, unit, description).
SUMMARY_COLUMNS: dict[str, tuple[str, str | None, str]] = {
    "file": ("U", None, "input frame (absolute path)"),
    "solution": ("U", None, "solution file written (empty when failed)"),
    "status": ("U", None, "'ok' or 'failed'"),
    "error": ("U", None, "why the frame failed (empty when ok)"),
    "warnings": ("U", None, "the package's warnings while reading and fitting the frame"),
    "date_obs": ("U", None, "DATE-OBS of the frame (ISO, UTC; empty when missing)"),
    "zero_point": ("f8", "m / s", "velocity zero point of the solution vs the reference"),
    "rv_precision": ("f8", "m / s", "1-sigma error of the zero point"),
    "rv_accuracy": ("f8", "m / s", "1-sigma total error of the zero point, the sensor "
                    "file's included (NaN: the sensor is uncharacterised, unknown)"),
    "dispersion": ("f8", "Angstrom / pix", "mean dispersion (last - first) / (N - 1)"),
    "dispersion_err": ("f8", "Angstrom / pix", "1-sigma error of the mean dispersion"),
    "dispersion_change_ppm": ("f8", None,
                              "mean dispersion / the reference's - 1, in parts per million"),
    "relative_zero_point": ("f8", "m / s", "zero-point change from the reference solution "
                            "(NaN without one)"),
    "relative_zero_point_err": ("f8", "m / s", "1-sigma statistical error of the change"),
    "relative_zero_point_accuracy": ("f8", "m / s", "1-sigma total error of the change, the "
                                     "sensor error common to both removed (NaN: unknown)"),
    "relative_dispersion_ppm": ("f8", None, "mean dispersion change from the reference "
                                "solution, parts per million"),
    "relative_dispersion_ppm_err": ("f8", None, "1-sigma error of that change, ppm"),
    "degree": ("i8", None, "degree of the fitted model (-1 when failed)"),
    "reduced_chi2": ("f8", None, "reduced chi-square of the fit"),
    "masked_fraction": ("f8", None, "fraction of trace pixels excluded"),
    "misfit": ("f8", None, "colour-fraction model misfit, sqrt(reduced chi-square)"),
    "snr": ("f8", None, "median signal-to-noise ratio per position along the trace"),
    "line_fraction": ("f8", None, "fraction of positions in emission lines (> 0.01: the "
                      "lamp looks like a line source, not a continuum)"),
    "elapsed": ("f8", "s", "time spent on the frame"),
    "peak_rss": ("f8", "MiB", "peak resident memory of the process that ran the task"),
    "pid": ("i8", None, "process id that ran the task"),
}


RELATIVE_COLUMNS = ("relative_zero_point", "relative_zero_point_err",
                    "relative_zero_point_accuracy", "relative_dispersion_ppm",
                    "relative_dispersion_ppm_err")


def relative_row(solution, reference) -> dict[str, float]:
    """The relative columns of a summary row: ``solution`` against ``reference``."""
    change = solution.relative_to(reference)

    def value(q):
        return math.nan if q is None else float(q.to_value(u.m / u.s))

    return {"relative_zero_point": value(change.zero_point),
            "relative_zero_point_err": value(change.zero_point_error("statistical")),
            "relative_zero_point_accuracy": value(change.zero_point_error("total")),
            "relative_dispersion_ppm": change.dispersion_change_ppm,
            "relative_dispersion_ppm_err": change.dispersion_change_error_ppm()}


def parse_utc(text: str):
    """An `~astropy.time.Time` (UTC) of an ISO date, with or without a UTC offset
    (``2026-02-01T23:10:00+02:00``, ``...Z``); `ValueError` naming it otherwise."""
    import datetime

    from astropy.time import Time

    text = str(text).strip()
    try:
        return Time(text, scale="utc")
    except ValueError:
        pass
    try:
        moment = datetime.datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        raise ValueError(f"{text!r} is not an ISO date and time (e.g. "
                         "2026-02-01T21:03:00, optionally with a UTC offset)") from None
    if moment.tzinfo is not None:
        moment = moment.astimezone(datetime.timezone.utc).replace(tzinfo=None)
    return Time(moment, scale="utc")


def date_obs(meta) -> str:
    value = meta.get("DATE-OBS") if meta is not None else None
    if value is None or str(value).strip() == "":
        return ""
    try:
        return parse_utc(value).isot
    except ValueError:
        return ""


def empty_row(path: str, solution: str) -> dict[str, Any]:
    return {"file": path, "solution": solution, "status": "failed", "error": "",
            "date_obs": "", "zero_point": math.nan, "rv_precision": math.nan,
            "rv_accuracy": math.nan, **{k: math.nan for k in RELATIVE_COLUMNS},
            "dispersion": math.nan, "dispersion_err": math.nan,
            "dispersion_change_ppm": math.nan, "warnings": "", "degree": -1,
            "reduced_chi2": math.nan,
            "masked_fraction": math.nan, "misfit": math.nan,
            "snr": math.nan, "line_fraction": math.nan, "elapsed": math.nan,
            "peak_rss": math.nan, "pid": os.getpid()}


def dispersion_stats(solution) -> tuple[float, float, float]:
    """Mean dispersion, its 1-sigma error and its change vs the reference (ppm)."""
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
        values = model_wavelengths(ref, ends)
        ref_mean = (values[1] - values[0]) / (n - 1)
        change = 1e6 * (mean / ref_mean - 1.0)
    return float(mean), err, float(change)


def summary_table(rows: list[dict[str, Any]], *, columns=SUMMARY_COLUMNS):
    """A table of task rows: one column per entry of ``columns`` (name -> dtype, unit,
    description)."""
    table = Table()
    for name, (dtype, unit, description) in columns.items():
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
    path = Path(path)
    if path.is_dir():
        path = path / SUMMARY_NAME
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such batch summary; run 'colorcal batch' first")
    try:
        check_text_header(path)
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


def write_summary(table, path: Path) -> None:
    with atomic_output(path, overwrite=True) as tmp:
        table.write(tmp, format="ascii.ecsv")
