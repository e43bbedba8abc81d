"""Extraction: from a raw frame to the colour samples the fit uses.

`specutils_colorcal.extract.colors` sums, at every position along the dispersion, the
pixels of each colour row of the trace, each sample at its true position, in the stages
of `specutils_colorcal.extract.stages`; `ExtractionOptions`
(`specutils_colorcal.extract.options`) says how.
"""

from .colors import LABELS, ExtractedColors, extract_colors
from .options import ExtractionOptions

__all__ = ["ExtractedColors", "ExtractionOptions", "extract_colors", "LABELS"]
