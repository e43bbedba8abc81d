"""The detector: well depth, read noise, gain, ADC (the paper's Eqs. 3, 5 and 7)."""

from __future__ import annotations

import dataclasses

import numpy as np

from ._validation import positive_float, positive_int

__all__ = ["Detector", "KAI11002"]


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

    def __post_init__(self):
        object.__setattr__(self, "well_depth", positive_float(self.well_depth, "well_depth"))
        object.__setattr__(self, "read_noise",
                           positive_float(self.read_noise, "read_noise", allow_zero=True))
        object.__setattr__(self, "bits", positive_int(self.bits, "bits"))
        gain = self.well_depth / 2**self.bits if self.gain is None else self.gain
        object.__setattr__(self, "gain", positive_float(gain, "gain"))
        object.__setattr__(self, "dark_current",
                           positive_float(self.dark_current, "dark_current", allow_zero=True))

    @property
    def max_adu(self) -> int:
        """The largest value the ADC reports."""
        return 2**self.bits - 1

    @property
    def saturation_adu(self) -> float:
        """ADU at which a pixel is saturated: the full well or the ADC's top."""
        return float(min(self.max_adu, np.floor(self.well_depth / self.gain)))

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
               pedestal: float = 0.0):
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
        """
        mean = np.asarray(electrons, dtype=float) + self.dark_current * exptime
        signal = rng.poisson(mean).astype(float)
        if self.read_noise > 0:
            signal += rng.normal(0.0, self.read_noise, size=signal.shape)
        signal = np.minimum(signal, self.well_depth)
        adu = signal / self.gain + pedestal
        if quantize:
            adu = np.rint(adu)
        return np.clip(adu, 0.0, self.max_adu)


KAI11002 = Detector(well_depth=60000.0, read_noise=30.0, bits=14)
"""The paper's KAI-11002: 60,000 e- well, 30 e- read noise, 14-bit ADC."""
