"""The spectrograph's line-spread function folded into a sensor's response.

At pixel x the sensor sees not one wavelength but the lamp's light spread by the
line-spread function (LSF) around λ(x). For a smooth lamp each colour then records
its QE convolved with the LSF: `convolved_response` returns that response on the
table's own wavelengths (so that its errors and their modes keep their grid). The
change of the curves is of second order, about ``σ² QE″ / 2``, but the zero point is
sensitive to it: on the Nikon D5100 table (50 Å steps) an LSF of 3 pixels FWHM
(σ = 2.9 Å at 2.3 Å/pixel) changes the curves by about 1e-4 and moves the zero point
by 3.3 km/s (4.6 σ of a bright frame), one of 10 pixels by 37 km/s.
"""

from __future__ import annotations

import astropy.units as u
import numpy as np

from .._utils.validation import as_quantity

__all__ = ["FWHM_PER_SIGMA", "convolved_response"]

#: FWHM of a Gaussian in units of its sigma, 2 sqrt(2 ln 2).
FWHM_PER_SIGMA = 2.0 * np.sqrt(2.0 * np.log(2.0))


def convolved_response(sensor, sigma: u.Quantity):
    """``sensor`` with every QE curve convolved with a Gaussian LSF of ``sigma`` (Å).

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse`
    sigma : `~astropy.units.Quantity`
        The LSF's Gaussian sigma as a wavelength (FWHM / 2.355).

    Returns
    -------
    `~specutils_colorcal.SensorResponse`
        On the same tabulated wavelengths, with the same uncertainties and meta
        (``meta["lsf_sigma_angstrom"]`` added). The curves are evaluated on a grid a
        tenth of sigma fine, convolved (nearest-value edges) and sampled back.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import SensorResponse
    >>> from specutils_colorcal.sensor.lsf import convolved_response
    >>> s = SensorResponse.builtin("nikon-d5100")
    >>> blurred = convolved_response(s, 20 * u.AA)
    >>> blurred.meta["lsf_sigma_angstrom"], blurred.wavelength.size == s.wavelength.size
    (20.0, True)
    """
    from scipy.ndimage import gaussian_filter1d

    from .response import SensorResponse

    width = float(as_quantity(sigma, u.AA, "sigma").value)
    if not (np.isfinite(width) and width >= 0):
        raise ValueError(f"the line-spread sigma must be finite and >= 0, got {width} Angstrom")
    lam = sensor.wavelength.to_value(u.AA)
    if width == 0:
        return sensor.select(sensor.colors)
    step = min(width / 10.0, float(np.min(np.diff(lam))) / 4.0)
    fine = np.arange(lam[0], lam[-1] + 0.5 * step, step)
    fine = fine[fine <= lam[-1]]
    qe, _ = sensor.evaluate_angstrom(fine)
    blurred = gaussian_filter1d(np.nan_to_num(qe), width / step, axis=1, mode="nearest")
    curves = {c: np.clip(np.interp(lam, fine, blurred[i]), 0.0, None)
              for i, c in enumerate(sensor.colors)}
    unc = {c: sensor.qe_uncertainty(c) for c in sensor.colors
           if sensor.qe_uncertainty(c) is not None}
    meta = dict(sensor.meta)
    meta["lsf_sigma_angstrom"] = width
    out = SensorResponse(sensor.wavelength, curves, name=sensor.name, uncertainty=unc or None,
                         meta=meta)
    out.source = sensor.source
    return out
