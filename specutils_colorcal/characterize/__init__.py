"""Sensor characterisation: measure a colour sensor's F_c(λ) from an arc and a continuum.

`specutils_colorcal.characterize.arc` solves the arc lamp (specreduce's line finding and
matching, centres refined per colour); `specutils_colorcal.characterize.response` builds
the smooth per-colour models and their uncertainties; `characterize_sensor`
(`specutils_colorcal.characterize.sensor`) runs both.
"""

from .arc import ArcSolution, LineSearch
from .response import CharacterizationResult
from .sensor import CHARACTERIZATION_EXTRACTION, characterize_sensor

__all__ = ["characterize_sensor", "CharacterizationResult", "ArcSolution", "LineSearch",
           "CHARACTERIZATION_EXTRACTION"]
