"""Sensor characterisation: measure a colour sensor's F_c(λ) from arcs and a continuum.

`specutils_colorcal.characterize.lines` and `specutils_colorcal.characterize.joint`
identify and measure the arc lines of one or several lamps and fit one λ(x)
(`specutils_colorcal.characterize.arc` holds the solution), starting from the
continuum's colours through a prior curve (`specutils_colorcal.characterize.bootstrap`)
or a reference; `specutils_colorcal.characterize.response` builds the free per-colour
models and `specutils_colorcal.characterize.refine` refines a prior curve in place;
`specutils_colorcal.characterize.qa` draws the QA figure; `characterize_sensor`
(`specutils_colorcal.characterize.sensor`) runs them.
"""

from .arc import ArcSolution, LineSearch
from .refine import PriorRefinement
from .response import CharacterizationResult
from .sensor import CHARACTERIZATION_EXTRACTION, characterize_sensor

__all__ = ["characterize_sensor", "CharacterizationResult", "ArcSolution", "LineSearch",
           "CHARACTERIZATION_EXTRACTION", "PriorRefinement"]
