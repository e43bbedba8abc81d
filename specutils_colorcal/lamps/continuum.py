"""`ContinuumLamp`: what the calibration is told about its broadband lamp.

The fit never needs the lamp's spectrum for first-order light (the flux is free at
every column), but second-order light is: at column x the grating also sends light of
λ(x)/2, whose photons relative to those of λ(x) are the lamp's ``S(λ/2) / S(λ)``, a
ratio no frame of a red set-up can measure (λ/2 falls outside it). The lamp gives that
ratio - a blackbody of ``temperature`` (a halogen or incandescent lamp) or a tabulated
photon spectrum - and, optionally, the cut-on of an order-blocking filter in the light
path (at the lamp, the slit or the camera): no light of λ/2 below it reaches the
detector.
"""

from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np

from .._utils.validation import as_quantity
from .photons import source_photons

__all__ = ["ContinuumLamp", "DEFAULT_LAMP_TEMPERATURE"]

#: The colour temperature assumed when no lamp is declared (a halogen lamp).
DEFAULT_LAMP_TEMPERATURE = 3200 * u.K


@dataclasses.dataclass(frozen=True)
class ContinuumLamp:
    """A broadband calibration lamp, and an order-blocking filter in its light path.

    Parameters
    ----------
    temperature : `~astropy.units.Quantity`
        Colour temperature of a blackbody lamp (default 3200 K, a halogen lamp).
    spectrum : callable, optional
        Relative photon spectrum ``f(wavelength Quantity) -> array`` instead of the
        blackbody (photons per Å, any scale).
    order_filter : `~astropy.units.Quantity`, optional
        Cut-on wavelength of an order-blocking (long-pass) filter: no second-order light
        of λ/2 shorter than it reaches the detector.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.lamps import ContinuumLamp
    >>> lamp = ContinuumLamp(temperature=3200 * u.K, order_filter=495 * u.nm)
    >>> lamp.order_filter
    <Quantity 4950. Angstrom>
    >>> ratio = lamp.second_order_ratio([9000.0, 9400.0])
    >>> [round(float(r), 3) for r in ratio]
    [0.0, 0.0]
    >>> [round(float(r), 3) for r in ContinuumLamp().second_order_ratio([9000.0])]
    [0.108]
    """

    temperature: u.Quantity = DEFAULT_LAMP_TEMPERATURE
    spectrum: object = None
    order_filter: u.Quantity | None = None

    def __post_init__(self):
        temp = as_quantity(self.temperature, u.K, "temperature",
                           equivalencies=u.temperature())
        if temp.size != 1 or not (np.isfinite(temp.value) and temp.value > 0):
            raise ValueError(f"temperature must be one finite temperature > 0 K, got "
                             f"{self.temperature!r}")
        object.__setattr__(self, "temperature", temp.reshape(()))
        if self.spectrum is not None and not callable(self.spectrum):
            raise TypeError(f"spectrum must be a callable f(wavelength) -> photons, got "
                            f"{type(self.spectrum).__name__}")
        if self.order_filter is not None:
            cut = as_quantity(self.order_filter, u.AA, "order_filter",
                              equivalencies=u.spectral())
            if cut.size != 1 or not (np.isfinite(cut.value) and cut.value > 0):
                raise ValueError(f"order_filter must be one positive cut-on wavelength, got "
                                 f"{self.order_filter!r}")
            object.__setattr__(self, "order_filter", cut.reshape(()))

    def photons(self, wavelength_aa) -> np.ndarray:
        """Relative photon spectrum at wavelengths given as floats in Å."""
        lam = np.asarray(wavelength_aa, dtype=float)
        return np.asarray(source_photons(lam, self.temperature, self.spectrum), dtype=float)

    def second_order_ratio(self, wavelength_aa, *, order_filter=None) -> np.ndarray:
        """``S(λ/2) / S(λ)`` at first-order wavelengths λ (Å), zero where λ/2 is below
        the cut-on of this lamp's order-blocking filter or of ``order_filter`` (Å)."""
        lam = np.asarray(wavelength_aa, dtype=float)
        ratio = self.photons(lam / 2.0) / self.photons(lam)
        cut = max(self.cut_on_aa, 0.0 if order_filter is None else float(order_filter))
        return np.where(lam / 2.0 >= cut, ratio, 0.0)

    @property
    def cut_on_aa(self) -> float:
        """The order-blocking filter's cut-on in Å (0 without one)."""
        return 0.0 if self.order_filter is None else float(self.order_filter.value)
