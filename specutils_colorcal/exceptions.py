"""Exception and warning classes of specutils-colorcal.

Every error the package raises on purpose derives from :class:`ColorCalError`, and
also from the builtin class that describes it (``ValueError`` for bad values,
``RuntimeError`` for a calibration that cannot be completed), so callers may catch
either. The command line turns any of them into a one-line message and exit status 2.
"""

from __future__ import annotations

from astropy.utils.exceptions import AstropyUserWarning

__all__ = [
    "ColorCalWarning",
    "ColorCalError",
    "SensorFileError",
    "PatternError",
    "FrameError",
    "CalibrationError",
    "ConvergenceError",
    "UncharacterisedSensorWarning",
    "SolutionFileError",
    "OutputExistsError",
    "UnsafePathError",
    "OutputLockedError",
]


class ColorCalWarning(AstropyUserWarning):
    """A result was computed but something about it is suspicious; the text says what."""


class UncharacterisedSensorWarning(ColorCalWarning):
    """A calibration rests on a sensor curve measured on another unit of the camera model.

    Issued once per sensor and process by `~specutils_colorcal.ColorFractionCalibrator`:
    absolute wavelengths can then be off by many Å (see
    `~specutils_colorcal.calibrate.diagnostics.ABSOLUTE_ACCURACY_NOTE`); differential
    results are not affected. Silence it with ``warnings.filterwarnings("ignore",
    category=UncharacterisedSensorWarning)`` once you know.
    """


class ColorCalError(Exception):
    """Base class of the errors raised by specutils-colorcal."""


class SensorFileError(ColorCalError, ValueError):
    """A sensor response (file or table) is malformed; the message names it and the fix."""


class PatternError(ColorCalError, ValueError):
    """A colour-filter-array pattern is unknown, unsupported or inconsistent."""


class FrameError(ColorCalError, ValueError):
    """An image frame cannot be used: wrong layout, type, keywords or content."""


class CalibrationError(ColorCalError, RuntimeError):
    """A wavelength solution cannot be computed from the data given."""


class ConvergenceError(CalibrationError):
    """The wavelength-solution fit did not converge.

    Like gwcs' ``NoConvergence``, it carries what was reached: ``params`` (the fit's
    parameter vector at the end), ``model`` (the λ(x) model there, when the fit knows
    it) and ``iterations``.
    """

    def __init__(self, message: str = "", *, params=None, model=None,
                 iterations: int | None = None) -> None:
        super().__init__(message)
        self.params = params
        self.model = model
        self.iterations = iterations

    def __reduce__(self):  # picklable (Dask sends errors between processes)
        return (type(self), (str(self),), dict(self.__dict__))


class SolutionFileError(ColorCalError, ValueError):
    """A file is not a specutils-colorcal solution, or one of an incompatible version."""


class OutputExistsError(ColorCalError, FileExistsError):
    """An output file exists and overwriting was not requested."""


class UnsafePathError(ColorCalError, ValueError):
    """A path cannot be used safely: an input that is not a regular file (a directory,
    FIFO or device), or an output that is not one, or that is also an input or another
    output of the same command."""


class OutputLockedError(ColorCalError, RuntimeError):
    """An output directory is in use by another process (its lock file is held)."""
