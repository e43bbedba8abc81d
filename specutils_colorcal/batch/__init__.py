"""Batch calibration on Dask, its summary table, and drift monitoring over time.

`specutils_colorcal.batch.run` runs the frames (one Dask task each),
`specutils_colorcal.batch.summary` holds the summary table,
`specutils_colorcal.batch.drift` turns a summary into the instrument's drift.
All are importable from here; the running part (and the calibrator it imports) is
imported at first use, so that reading a summary or its drift starts quickly.
"""

from importlib import import_module

from .drift import drift_series, plot_drift
from .summary import SUMMARY_COLUMNS, SUMMARY_NAME, read_summary

_RUN = ("calibrate_files", "calibrate_frame")

__all__ = ["calibrate_files", "calibrate_frame", "drift_series", "plot_drift",
           "read_summary", "SUMMARY_NAME", "SUMMARY_COLUMNS"]


def __getattr__(name):
    if name in _RUN:
        value = getattr(import_module(".run", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
