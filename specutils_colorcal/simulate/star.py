"""A synthetic solar-type star: a blackbody times absorption lines, Doppler-shifted.

`synthetic_star` draws a seeded line list - a few hundred lines of random wavelength,
central depth (0.05-0.6 before broadening) and intrinsic width (a few tenths of an
Å FWHM), plus the strong solar lines (Hβ, the Mg b triplet, the Na D doublet, Hα) -
and `SyntheticStar` evaluates it at the spectrograph's resolution: each Gaussian line
convolved with a Gaussian line-spread function of ``fwhm`` keeps its equivalent
width, so its observed depth is ``d · σ_line / sqrt(σ_line² + σ_LSF²)``; the lines
multiply. ``photons(velocity)`` is the relative photon spectrum
(`~specutils_colorcal.lamps.photons.blackbody_photons` times the lines) seen at a radial
velocity, the callable that `simulate_bayer_frame`'s ``lamp_spectrum`` takes;
``template()`` the normalised rest-frame spectrum an RV fit uses.
"""

from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np

from .._utils.validation import as_quantity, as_wavelength_angstrom, positive_int
from ..lamps.photons import blackbody_photons
from ..fit.zero_point import C_M_S
from ._common import make_rng

__all__ = ["SyntheticStar", "synthetic_star", "STRONG_LINES"]

#: Strong lines of a solar-type star: (wavelength Å (air), central depth, intrinsic σ Å).
STRONG_LINES = ((4861.33, 0.70, 1.5), (5167.32, 0.60, 0.30), (5172.68, 0.65, 0.30),
                (5183.60, 0.70, 0.30), (5889.95, 0.75, 0.25), (5895.92, 0.70, 0.25),
                (6562.79, 0.80, 1.2))


@dataclasses.dataclass(frozen=True, eq=False)
class SyntheticStar:
    """A synthetic absorption-line star (see the module documentation).

    Attributes
    ----------
    line_wavelength, line_depth, line_sigma : numpy.ndarray
        Rest wavelength (Å), intrinsic central depth and intrinsic Gaussian σ (Å) of
        every line.
    fwhm : float
        FWHM of the spectrograph's Gaussian line-spread function (Å).
    temperature : float
        Blackbody temperature of the continuum (K).
    """

    line_wavelength: np.ndarray
    line_depth: np.ndarray
    line_sigma: np.ndarray
    fwhm: float
    temperature: float

    def normalized(self, wavelength, velocity=0 * u.m / u.s) -> np.ndarray:
        """Continuum-normalised flux at the spectrograph's resolution.

        Parameters
        ----------
        wavelength : `~astropy.units.Quantity`
            Observed wavelengths.
        velocity : `~astropy.units.Quantity`
            Radial velocity of the star (classical Doppler, ``λ = λ₀ (1 + v/c)``).
        """
        lam = as_wavelength_angstrom(wavelength, "wavelength")
        v = as_quantity(velocity, u.m / u.s, "velocity").value
        rest = np.ravel(lam) / (1.0 + v / C_M_S)
        lsf = self.fwhm / np.sqrt(8.0 * np.log(2.0))
        sigma = np.hypot(self.line_sigma, lsf)
        depth = self.line_depth * self.line_sigma / sigma
        out = np.ones(rest.size)
        for start in range(0, rest.size, 4096):  # (chunk x lines) at a time
            r = rest[start:start + 4096, None]
            near = np.abs(r - self.line_wavelength) < 8.0 * sigma
            prof = np.where(near, depth * np.exp(-0.5 * ((r - self.line_wavelength)
                                                         / sigma) ** 2), 0.0)
            out[start:start + 4096] = np.prod(1.0 - prof, axis=1)
        return out.reshape(np.shape(lam))

    def photons(self, velocity=0 * u.m / u.s):
        """The relative photon spectrum at ``velocity``: ``f(wavelength) -> array``."""
        v = as_quantity(velocity, u.m / u.s, "velocity")

        def spectrum(wavelength):
            lam = as_wavelength_angstrom(wavelength, "wavelength")
            rest = lam / (1.0 + v.value / C_M_S)
            return blackbody_photons(rest * u.AA, self.temperature * u.K) \
                * self.normalized(wavelength, v)
        return spectrum

    def template(self, start=4500 * u.AA, stop=7200 * u.AA, step=0.05 * u.AA):
        """The normalised rest-frame spectrum on a uniform grid, as a `~specutils.Spectrum`.

        Examples
        --------
        >>> import astropy.units as u
        >>> from specutils_colorcal.simulate import synthetic_star
        >>> star = synthetic_star(seed=1)
        >>> t = star.template(5880 * u.AA, 5900 * u.AA)
        >>> round(float(t.flux.value.min()), 2)   # Na D2 at 1.4 Angstrom FWHM
        0.67
        """
        from specutils import Spectrum

        lo = as_quantity(start, u.AA, "start").value
        hi = as_quantity(stop, u.AA, "stop").value
        dl = as_quantity(step, u.AA, "step").value
        grid = np.arange(lo, hi + 0.5 * dl, dl)
        return Spectrum(flux=self.normalized(grid * u.AA) * u.one, spectral_axis=grid * u.AA,
                        meta={"name": "synthetic solar-type star"})


def synthetic_star(n_lines: int = 400, *, start=4600 * u.AA, stop=7100 * u.AA,
                   temperature=5800 * u.K, fwhm=1.4 * u.AA, strong_lines: bool = True,
                   rng=None, seed=None) -> SyntheticStar:
    """A seeded synthetic solar-type star.

    Parameters
    ----------
    n_lines : int
        Random lines between ``start`` and ``stop`` (besides the strong lines).
    start, stop : `~astropy.units.Quantity`
        Their wavelength range.
    temperature : `~astropy.units.Quantity`
        Continuum blackbody temperature.
    fwhm : `~astropy.units.Quantity`
        FWHM of the spectrograph's line-spread function (default 1.4 Å, R ≈ 4200 at
        5850 Å: about 2.4 pixels of the 4008-pixel reference solution).
    strong_lines : bool
        Add `STRONG_LINES` (within ``start .. stop``).
    rng, seed :
        Randomness (give one).

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.simulate import synthetic_star
    >>> star = synthetic_star(300, seed=4)
    >>> star.line_wavelength.size, float(star.line_depth.max()) <= 0.8
    (307, True)
    """
    gen = make_rng(rng, seed)
    n = positive_int(n_lines, "n_lines", minimum=0)
    lo = as_quantity(start, u.AA, "start").value
    hi = as_quantity(stop, u.AA, "stop").value
    if not 0 < lo < hi:
        raise ValueError(f"need 0 < start < stop, got {lo} and {hi} Angstrom")
    width = as_quantity(fwhm, u.AA, "fwhm").value
    if not width > 0:
        raise ValueError(f"fwhm must be > 0, got {fwhm}")
    temp = as_quantity(temperature, u.K, "temperature").value
    lam = gen.uniform(lo, hi, n)
    depth = gen.uniform(0.05, 0.6, n)
    sigma = gen.uniform(0.2, 0.5, n) / np.sqrt(8.0 * np.log(2.0))  # FWHM 0.2-0.5 Angstrom
    if strong_lines:
        strong = np.array([s for s in STRONG_LINES if lo <= s[0] <= hi]).reshape(-1, 3)
        lam, depth, sigma = (np.concatenate([a, strong[:, i]])
                             for i, a in enumerate((lam, depth, sigma)))
    order = np.argsort(lam)
    return SyntheticStar(line_wavelength=lam[order], line_depth=depth[order],
                         line_sigma=sigma[order], fwhm=float(width), temperature=float(temp))
