"""Sequential-filter mode: a monochrome sensor and colour filters inserted in turn.

`specutils_colorcal.sequential.filters` holds `FilterSet` (the response of each filter
times the sensor's QE), `specutils_colorcal.sequential.observation` the observation
(`SequentialFilterObservation`: one frame per filter) and its Cramér-Rao bound.
"""

from ..io import read_filter_frame
from .filters import FilterSet
from .observation import (SequentialFilterObservation, drift_factors, fit_sequential,
                          sequential_cramer_rao_bound)

__all__ = ["FilterSet", "SequentialFilterObservation", "fit_sequential",
           "sequential_cramer_rao_bound", "read_filter_frame", "drift_factors"]
