"""Calibrate: a broadband exposure in, a wavelength solution out.

=================  ==============================================================
``calibrator``     `ColorFractionCalibrator`: configuration, prepare -> fit -> assemble
``prepare``        every accepted input turned into the fit's samples
``assemble``       a fit's result as a `~specutils_colorcal.solution.ColorWavelengthSolution`
``pattern_check``  the CFA pattern tried against the data, stacks checked
``diagnostics``    quality warnings: line lamps, poor fits, reversed references
=================  ==============================================================
"""

from .calibrator import ColorFractionCalibrator

__all__ = ["ColorFractionCalibrator"]
