"""Seeded simulators: the paper's Section 3 and raw frames with true geometry.

Everything here is deterministic given ``rng`` (a `numpy.random.Generator`) or ``seed``.

* `linear_reference` - the reference solution, linear from ``start`` to ``end``;
* `distorted_solutions` - the paper's random distortion: each end moved by up to
  ±1 Å, a crossover pixel in the middle 2000 keeping the reference wavelength, a
  quadratic through the three points;
* `lamp_photons` - photons per pixel from a blackbody lamp, scaled so the brightest
  pixel of one exposure fills ``fill_fraction`` of the well
  (`specutils_colorcal.lamps.photons`);
* `simulate_paper_observation` - the paper's idealisation, one pixel of each colour
  at every location, all at that location's wavelength;
* `simulate_bayer_frame` - a raw colour-filter-array mosaic with a Gaussian
  cross-dispersion profile, every pixel sampling the wavelength of its own column
  (or row), returned as `~astropy.nddata.CCDData` with the FITS keywords that colour
  cameras write;
* `simulate_sequential_frames` - monochrome frames through filters inserted in turn
  (sequential-filter mode), with exposure times and lamp drift between exposures;
* `simulate_arc_frame` - a raw mosaic of an emission-line lamp, each pixel integrating
  the lines' PSF at its own position (for sensor characterisation);
* `perturbed_response` - another unit of a camera model: a response with each
  channel's gain, tilt, wavelength shift and a ripple changed (for characterisation
  benchmarks); `lsf_blurred_response` - what a blackbody continuum shows through a
  spectrograph's line-spread function;
* `synthetic_star` - a solar-type star (blackbody times a few hundred absorption
  lines at the spectrograph's resolution), Doppler-shifted, for self-calibrated RVs.
"""

from ..lamps.photons import blackbody_photons, lamp_photons
from .effects import Imperfections, ZeroOrder
from .frames import SimulatedFrame, line_positions, simulate_arc_frame, simulate_bayer_frame
from .paper import PaperObservation, simulate_paper_observation
from .sensors import lsf_blurred_response, perturbed_response
from .sequential import SimulatedSequence, simulate_sequential_frames
from .solutions import distorted_solutions, linear_reference
from .star import SyntheticStar, synthetic_star

__all__ = [
    "linear_reference",
    "distorted_solutions",
    "lamp_photons",
    "blackbody_photons",
    "PaperObservation",
    "simulate_paper_observation",
    "SimulatedFrame",
    "simulate_bayer_frame",
    "SimulatedSequence",
    "simulate_sequential_frames",
    "line_positions",
    "simulate_arc_frame",
    "Imperfections",
    "ZeroOrder",
    "perturbed_response",
    "lsf_blurred_response",
    "SyntheticStar",
    "synthetic_star",
]
