"""The detector and the noise model: well, read noise, gain, ADC (the paper's Eqs. 3, 5, 7).

`Detector` describes a sensor's electronics and simulates its readings;
`detector_keywords` and `frame_noise_model` read the same quantities from a frame's
header (``GAIN``, ``RDNOISE``, ``SATURATE``, ``EXPTIME``) for calibrating it.
"""

from __future__ import annotations

import dataclasses
import numbers

import astropy.units as u
import numpy as np
from astropy.io import fits

from ._utils.header import keyword
from ._utils.validation import positive_float, positive_int
from ._utils.warn import warn
from .exceptions import FrameError

__all__ = ["Detector", "KAI11002", "detector_keywords", "frame_noise_model", "DETECTOR_KEYS",
           "COMBINE_TYPES"]


@dataclasses.dataclass(frozen=True)
class Detector:
    """Electronic properties of a sensor, and its photon-to-ADU conversion.

    Parameters
    ----------
    well_depth : float
        Full-well capacity in electrons.
    read_noise : float
        Read noise in electrons (1 sigma).
    bits : int
        ADC bit depth; the largest ADU is ``2**bits - 1``.
    gain : float, optional
        Electrons per ADU. Default ``well_depth / 2**bits``, so that the ADC's range
        matches the well (the paper's choice).
    dark_current : float
        Electrons per second per pixel.
    linearity_limit : float, optional
        ADU above which the response is no longer linear (a frame's ``LINLIMIT``);
        pixels above it are excluded like saturated ones.

    Examples
    --------
    >>> from specutils_colorcal.detector import Detector
    >>> det = Detector(well_depth=60000, read_noise=30, bits=14)
    >>> round(det.gain, 4)
    3.6621
    >>> round(float(det.noise(10000.0)), 6)   # Eq. 5: sqrt(10000 + 30**2)
    104.403065
    """

    well_depth: float = 60000.0
    read_noise: float = 30.0
    bits: int = 14
    gain: float | None = None
    dark_current: float = 0.0
    linearity_limit: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "well_depth", positive_float(self.well_depth, "well_depth"))
        object.__setattr__(self, "read_noise",
                           positive_float(self.read_noise, "read_noise", allow_zero=True))
        object.__setattr__(self, "bits", positive_int(self.bits, "bits"))
        gain = self.well_depth / 2**self.bits if self.gain is None else self.gain
        object.__setattr__(self, "gain", positive_float(gain, "gain"))
        object.__setattr__(self, "dark_current",
                           positive_float(self.dark_current, "dark_current", allow_zero=True))
        if self.linearity_limit is not None:
            object.__setattr__(self, "linearity_limit",
                               positive_float(self.linearity_limit, "linearity_limit"))

    @property
    def max_adu(self) -> int:
        """The largest value the ADC reports."""
        return 2**self.bits - 1

    @property
    def saturation_adu(self) -> float:
        """ADU from which a pixel is excluded: the full well, the ADC's top or the
        linearity limit, whichever is lowest."""
        limits = [self.max_adu, np.floor(self.well_depth / self.gain)]
        if self.linearity_limit is not None:
            limits.append(self.linearity_limit)
        return float(min(limits))

    def saturation_after_bias(self, pedestal: float) -> float:
        """Saturation level of a frame whose ``pedestal`` ADU bias was subtracted."""
        return float(min(self.max_adu - pedestal, np.floor(self.well_depth / self.gain)))

    def noise(self, electrons, exptime: float = 0.0):
        """Total noise in electrons of a reading (Eq. 5): sqrt(TE + RN² + DC·t)."""
        electrons = np.asarray(electrons, dtype=float)
        return np.sqrt(electrons + self.read_noise**2 + self.dark_current * exptime)

    def variance_adu(self, adu, n_pixels=1):
        """Variance (ADU²) of a sum of ``n_pixels`` readings totalling ``adu``.

        Shot noise, read noise and the ADC's rounding (1/12 ADU² per reading).
        """
        adu = np.asarray(adu, dtype=float)
        n = np.asarray(n_pixels, dtype=float)
        return np.maximum(adu, 0.0) / self.gain + n * (self.read_noise**2 / self.gain**2
                                                       + 1.0 / 12.0)

    def expose(self, electrons, rng, *, exptime: float = 0.0, quantize: bool = True,
               pedestal: float = 0.0, response=None):
        """Simulated ADU for expected electron counts (Eqs. 3 and 7).

        Poisson shot noise on the signal (and dark current), Gaussian read noise,
        clipping at the full well, rounding to integers, then the ADC's range
        ``[0, 2**bits - 1]`` after adding ``pedestal`` ADU (the bias level that real
        cameras add so that read noise around zero signal is not clipped).

        Parameters
        ----------
        electrons : array-like
            Expected photo-electrons per pixel (QE x photons).
        rng : `numpy.random.Generator`
            Source of randomness (seeded by the caller).
        exptime : float
            Exposure time in seconds (for dark current).
        quantize : bool
            Round to whole ADU (the ADC); False keeps floats (for studies).
        pedestal : float
            Bias level (ADU) added before the ADC.
        response : callable, optional
            Collected electrons -> electrons read out (a non-linear well), applied
            after the shot noise and before the read noise.
        """
        mean = np.asarray(electrons, dtype=float) + self.dark_current * exptime
        signal = rng.poisson(mean).astype(float)
        if response is not None:
            signal = response(signal)
        if self.read_noise > 0:
            signal += rng.normal(0.0, self.read_noise, size=signal.shape)
        signal = np.minimum(signal, self.well_depth)
        adu = signal / self.gain + pedestal
        if quantize:
            adu = np.rint(adu)
        return np.clip(adu, 0.0, self.max_adu)


KAI11002 = Detector(well_depth=60000.0, read_noise=30.0, bits=14)
"""The paper's KAI-11002: 60,000 e- well, 30 e- read noise, 14-bit ADC."""


# keyword -> (result key, smallest allowed value, whether that value is allowed)
DETECTOR_KEYS = {
    "GAIN": ("gain", 0.0, False),
    "RDNOISE": ("read_noise", 0.0, True),
    "SATURATE": ("saturate", 0.0, False),
    "EXPTIME": ("exptime", 0.0, True),
    "LINLIMIT": ("linearity_limit", 0.0, False),
    "NCOMBINE": ("ncombine", 1.0, True),
}

#: Largest plausible value of each keyword (larger ones overflow the noise model): no
#: camera has a gain of 10^4 e-/ADU or a read noise of 10^5 e-.
DETECTOR_MAXIMA = {"GAIN": 1e4, "RDNOISE": 1e5, "SATURATE": 1e12, "EXPTIME": 1e8,
                   "LINLIMIT": 1e12, "NCOMBINE": 1e6}
#: Smallest plausible value of a keyword (smaller ones overflow the noise model): no
#: camera has a gain below 10^-4 e-/ADU, and a saturation level below 1 count masks every
#: pixel.
DETECTOR_MINIMA = {"GAIN": 1e-4, "SATURATE": 1.0, "LINLIMIT": 1.0}
DETECTOR_UNITS = {"GAIN": "electrons per ADU", "RDNOISE": "electrons", "SATURATE": "ADU",
                  "EXPTIME": "seconds", "LINLIMIT": "ADU", "NCOMBINE": "frames"}

#: Combination methods a ``COMBTYPE`` keyword may name, and the factor by which each
#: multiplies the variance of one exposure's mean (a median's is pi/2 that of a mean).
COMBINE_TYPES = {"average": 1.0, "mean": 1.0, "median": np.pi / 2, "sum": None}


def _detector_value(key: str, value, minimum: float, inclusive: bool) -> float:
    bound = f">= {minimum:g}" if inclusive else f"> {minimum:g}"
    problem = (f"keyword {key} = {value!r} must be a finite number {bound}; "
               f"fix the header or give the value on the command line")
    if isinstance(value, str):
        try:
            value = float(value.strip())
        except ValueError:
            raise FrameError(problem) from None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise FrameError(problem)
    value = float(value)
    if not np.isfinite(value) or value < minimum or (value == minimum and not inclusive):
        raise FrameError(problem)
    smallest = DETECTOR_MINIMA.get(key)
    if smallest is not None and value < smallest:
        raise FrameError(f"keyword {key} = {value!r} is implausibly small (less than "
                         f"{smallest:g} {DETECTOR_UNITS.get(key, '')}); fix the header or "
                         "give the value on the command line")
    largest = DETECTOR_MAXIMA.get(key)
    if largest is not None and value > largest:
        raise FrameError(f"keyword {key} = {value!r} is implausibly large (more than "
                         f"{largest:g}; {DETECTOR_UNITS.get(key, '')}); fix the header or "
                         "give the value on the command line")
    return value


def detector_keywords(meta) -> dict[str, float | None]:
    """Detector values from a frame's meta: gain, read noise, saturation, exposure time.

    Parameters
    ----------
    meta : `~astropy.io.fits.Header` or dict-like
        Holds ``GAIN`` (e-/ADU), ``RDNOISE`` (e-), ``SATURATE`` (ADU) and ``EXPTIME``
        (s), each optional.

    Returns
    -------
    dict
        ``{'gain', 'read_noise', 'saturate', 'exptime', 'linearity_limit', 'ncombine'}``
        -> float, or None where the keyword is absent (or blank).

    Raises
    ------
    FrameError
        A value that is not a finite number, or is out of range (gain and saturation
        must be positive, read noise and exposure time not negative); the message
        names the keyword.

    Examples
    --------
    >>> from specutils_colorcal.detector import detector_keywords
    >>> detector_keywords({"GAIN": 3.66, "EXPTIME": 10})
    {'gain': 3.66, 'read_noise': None, 'saturate': None, 'exptime': 10.0, \
'linearity_limit': None, 'ncombine': None}
    """
    if meta is None:
        meta = {}
    if not isinstance(meta, (dict, fits.Header)) and not hasattr(meta, "keys"):
        raise TypeError(f"meta must be a FITS Header or dict-like, got {type(meta).__name__}")
    result = {}
    for key, (name, minimum, inclusive) in DETECTOR_KEYS.items():
        value = keyword(meta, key)
        if value is None or isinstance(value, fits.card.Undefined):
            result[name] = None
        else:
            result[name] = _detector_value(key, value, minimum, inclusive)
    return result


def frame_noise_model(frame, detector=None, *,
                      what: str = "the frame") -> tuple[float, float, float | None]:
    """(gain e-/ADU, read noise e-, exclusion level ADU or None) for calibrating ``frame``.

    From ``detector`` when given, else from the frame's ``GAIN``, ``RDNOISE``,
    ``SATURATE`` and ``LINLIMIT`` keywords (pixels at or above the lower of the last two
    are excluded); a frame in electrons has gain 1. A frame without ``GAIN`` is taken as
    1 electron/ADU with a `ColorCalWarning` (the uncertainties then assume it).

    A frame that combines ``NCOMBINE`` > 1 exposures (as `ccdproc.combine` writes) must
    say how in ``COMBTYPE``: ``average`` (or ``mean``) - the effective gain is N x GAIN and
    the read noise sqrt(N) x RDNOISE; ``median`` - the same with the variance pi/2 larger;
    ``sum`` - the gain stays, the read noise is sqrt(N) x RDNOISE.

    Examples
    --------
    >>> from astropy.nddata import CCDData
    >>> from specutils_colorcal.detector import frame_noise_model
    >>> frame = CCDData([[1.0]], unit="adu", meta={"GAIN": 2.5, "RDNOISE": 7})
    >>> frame_noise_model(frame)
    (2.5, 7.0, None)
    >>> combined = CCDData([[1.0]], unit="adu", meta={"GAIN": 2.5, "RDNOISE": 7,
    ...                                               "NCOMBINE": 4, "COMBTYPE": "average"})
    >>> frame_noise_model(combined)
    (10.0, 14.0, None)
    """
    if detector is not None:
        return detector.gain, detector.read_noise, detector.saturation_adu
    meta = getattr(frame, "meta", None) or {}
    values = detector_keywords(meta)
    gain = values["gain"]
    unit = getattr(frame, "unit", None)
    if unit is not None and unit.is_equivalent(u.electron):
        gain = 1.0
    if gain is None:
        warn(f"{what} has no GAIN keyword and no detector was given; "
             "assuming 1 electron/ADU for the noise model")
        gain = 1.0
    read_noise = float(values["read_noise"] or 0.0)
    n = values["ncombine"]
    if n is not None and n > 1:
        kind = keyword(meta, "COMBTYPE")
        kind = None if kind is None else str(kind).strip().lower()
        if kind not in COMBINE_TYPES:
            raise FrameError(
                f"{what} combines NCOMBINE = {n:g} exposures but does not say how: set "
                f"COMBTYPE to {', '.join(COMBINE_TYPES)} (ccdproc.combine does not write "
                "it), or give a Detector with the combined frame's gain and read noise")
        factor = COMBINE_TYPES[kind]
        if factor is None:  # a sum: n read noises, the gain as it was
            read_noise *= np.sqrt(n)
        else:  # a mean (or median) of n exposures, in ADU of one
            gain *= n / factor
            read_noise *= np.sqrt(n / factor)
    limits = [v for v in (values["saturate"], values["linearity_limit"]) if v is not None]
    return float(gain), float(read_noise), (min(limits) if limits else None)
