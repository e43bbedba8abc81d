"""Sequential-filter mode: a monochrome sensor and colour filters inserted in turn.

`specutils_colorcal.sequential.filters` holds `FilterSet` (the response of each filter
times the sensor's QE), `specutils_colorcal.sequential.observation` the observation
(`SequentialFilterObservation`: one frame per filter) and its Cramér-Rao bound,
`specutils_colorcal.sequential.catalogue` candidate filters (Gaussian, top-hat, edge)
and `specutils_colorcal.sequential.design` the filter-set designer.
"""

from ..frames.monochrome import read_filter_frame
from .catalogue import (combine_candidates, default_catalogue, edge_filters,
                        gaussian_filters, tophat_filters)
from .design import FilterDesign, compare_filter_sets, design_filter_set, foveon_filters
from .filters import FilterSet
from .observation import (SequentialFilterObservation, drift_factors, fit_sequential,
                          sequential_cramer_rao_bound)

__all__ = ["FilterSet", "SequentialFilterObservation", "fit_sequential",
           "sequential_cramer_rao_bound", "read_filter_frame", "drift_factors",
           "design_filter_set", "FilterDesign", "compare_filter_sets", "foveon_filters",
           "gaussian_filters", "tophat_filters", "edge_filters", "default_catalogue",
           "combine_candidates"]
