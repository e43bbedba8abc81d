"""specutils-colorcal: wavelength calibration of spectrographs by colour.

A colour (Bayer) sensor sees, at each position along the dispersion, pixels whose
signal ratio - the colour fraction - depends only on the wavelength falling there.
Characterise the sensor's colour fractions once; afterwards any broadband lamp gives
the wavelength solution with a predictable uncertainty.

The public names below are loaded on first use, so ``import specutils_colorcal``
stays light (the command line starts quickly).
"""

from importlib import import_module

from ._moved import install as _install_moved_modules
from ._version import __version__

_EXPORTS = {
    "SensorResponse": "sensor",
    "available_sensors": "sensor",
    "Detector": "detector",
    "error_budget": "paper.budget",
    "ColorFractionCalibrator": "calibrate",
    "ExtractionOptions": "extract",
    "FitOptions": "fit",
    "FilterSet": "sequential",
    "SequentialFilterObservation": "sequential",
    "ColorWavelengthSolution": "solution",
    "read_bayer_frame": "frames",
    "write_bayer_frame": "frames",
    "characterize_sensor": "characterize",
    "line_list": "lamps",
    "calibrate_files": "batch",
    "get_calibrator": "registry",
    "available_calibrators": "registry",
    "ColorCalWarning": "exceptions",
    "ColorCalError": "exceptions",
}

__all__ = ["__version__", *_EXPORTS]


_install_moved_modules()


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
