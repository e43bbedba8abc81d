"""Self-calibrated radial velocities: λ(x) from a star's colours, the velocity from its lines.

* `measure_radial_velocity` (`specutils_colorcal.rv.measure`) - the velocity of a
  spectrum against a template, with the photon-noise error of the lines and the
  line-weighted calibration error of its wavelength solution;
* `Template`, `read_template`, `normalize_continuum` (`specutils_colorcal.rv.template`);
* `barycentric_correction`, `apply_barycentric_correction`
  (`specutils_colorcal.rv.barycentric`) - astropy's correction from header keywords;
* `measure_rv_files`, `measure_rv_frame` (`specutils_colorcal.rv.series`) - a time
  series of frames, one Dask task each, and `plot_rv_series` (`specutils_colorcal.rv.plot`).
"""

from .barycentric import (BarycentricCorrection, apply_barycentric_correction,
                          barycentric_correction)
from .measure import TELLURIC_BANDS, RadialVelocity, measure_radial_velocity
from .plot import plot_rv_series
from .series import RV_COLUMNS, measure_rv_files, measure_rv_frame, rv_table
from .template import Template, normalize_continuum, read_template

__all__ = ["measure_radial_velocity", "RadialVelocity", "TELLURIC_BANDS", "Template",
           "read_template", "normalize_continuum", "barycentric_correction",
           "BarycentricCorrection", "apply_barycentric_correction", "measure_rv_files",
           "measure_rv_frame", "rv_table", "RV_COLUMNS", "plot_rv_series"]
