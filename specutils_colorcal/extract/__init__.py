"""Extraction: from a raw frame to the colour samples the fit uses.

`specutils_colorcal.extract.colors` sums, at every position along the dispersion, the
pixels of each colour row of the trace, each sample at its true position.
"""

from .colors import LABELS, ExtractedColors, extract_colors

__all__ = ["ExtractedColors", "extract_colors", "LABELS"]
