"""The instrument planner: how well will a sensor calibrate, over which range, with what?

* `predict_precision` - the Cramér-Rao bound of the calibrator's model for a sensor and
  a set-up (range, lamp, detector, trace, exposures), the usable sub-ranges and the
  stationary points of the colour fractions (`specutils_colorcal.planner.predict`);
* `rank_sensors` - every built-in sensor ranked for one set-up
  (`specutils_colorcal.planner.rank`);
* `make_setup` / `Setup` - the set-up and the noise-free samples it would record
  (`specutils_colorcal.planner.instrument`);
* figures like the paper's Figs. 7 and 8 (`specutils_colorcal.planner.figures`).

Filter sets for the sequential-filter mode are designed by
`specutils_colorcal.sequential.design`, on the same bounds.
"""

from .information import Bound
from .predict import (Prediction, StationaryPoint, predict_precision, predict_setup,
                      stationary_points)
from .rank import RankedSensor, rank_sensors, signal_sweep
from .instrument import GEOMETRIES, Setup, make_setup

__all__ = ["predict_precision", "predict_setup", "Prediction", "StationaryPoint",
           "stationary_points", "rank_sensors", "RankedSensor", "signal_sweep", "Setup",
           "make_setup",
           "GEOMETRIES", "Bound"]
