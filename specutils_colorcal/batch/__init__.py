"""Batch calibration on Dask, its summary table, and drift monitoring over time.

`specutils_colorcal.batch.run` runs the frames (one Dask task each),
`specutils_colorcal.batch.summary` holds the summary table,
`specutils_colorcal.batch.drift` turns a summary into the instrument's drift.
"""

from .drift import drift_series, plot_drift
from .run import calibrate_files, calibrate_frame
from .summary import SUMMARY_COLUMNS, SUMMARY_NAME, read_summary

__all__ = ["calibrate_files", "calibrate_frame", "drift_series", "plot_drift",
           "read_summary", "SUMMARY_NAME", "SUMMARY_COLUMNS"]
