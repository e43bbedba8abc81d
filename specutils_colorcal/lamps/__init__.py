"""Lamps: their spectra in photons and the line lists of arc lamps.

=================  ==============================================================
``photons``        a lamp's photon spectrum (astropy's BlackBody, or a table)
``continuum``      `ContinuumLamp`: the calibration lamp told to the fit (second order)
``linelists``      line lists of arc lamps (ten built in, combined with +), air/vacuum
=================  ==============================================================
"""

from .continuum import ContinuumLamp
from .linelists import air_to_vacuum, available_line_lists, line_list, vacuum_to_air
from .photons import blackbody_photons, lamp_photons, source_photons

__all__ = ["ContinuumLamp", "blackbody_photons", "source_photons", "lamp_photons", "line_list",
           "available_line_lists", "air_to_vacuum", "vacuum_to_air"]
