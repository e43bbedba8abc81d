"""The wavelength solution: the object, its adapters to the ecosystem, its files.

`specutils_colorcal.solution.core` holds `ColorWavelengthSolution`;
`specutils_colorcal.solution.adapters` its gwcs, specutils and specreduce forms;
`specutils_colorcal.solution.files` its ASDF and FITS files.
"""

from .core import ColorWavelengthSolution
from .files import FORMAT_NAME, FORMAT_VERSION

__all__ = ["ColorWavelengthSolution", "FORMAT_NAME", "FORMAT_VERSION"]
