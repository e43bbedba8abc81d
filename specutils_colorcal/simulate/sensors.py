"""Sensor responses for simulations: another unit of a model, a lamp seen through an LSF.

`perturbed_response` multiplies each channel of a response by a gain, a linear tilt
across the table (t from -1 to 1, as the ``tilt`` nuisance,
`specutils_colorcal.fit.sensor_terms`) and a sinusoidal ripple of a given period and
random phase, and shifts each channel in wavelength - the differences seen between
two measurements of one model (two units, two laboratories). The signs of the gain,
tilt and shift of each channel and the ripple's phase are drawn from ``seed``.

`lsf_blurred_response` is what a continuum exposure through a spectrograph with a
Gaussian line-spread function records: at each position the lamp's photons of every
wavelength spread by the LSF, each detected with its own wavelength's QE, i.e. the
LSF convolved with lamp × QE (not lamp × the convolved QE); divided by the lamp, so
that `~specutils_colorcal.simulate.simulate_bayer_frame` with the same blackbody
reproduces it.
"""

from __future__ import annotations

import astropy.units as u
import numpy as np

from .._utils.validation import as_quantity, positive_float
from ._common import make_rng

__all__ = ["perturbed_response", "lsf_blurred_response"]


def perturbed_response(sensor, *, gain: float = 0.02, tilt: float = 0.03,
                       shift=5 * u.AA, ripple: float = 0.05, ripple_scale=300 * u.AA,
                       step=10 * u.AA, seed=None, rng=None, name: str | None = None):
    """``sensor`` as another unit of its model might be: gain, tilt, shift, ripple.

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse`
    gain, tilt : float
        Relative size of each channel's gain change and of its tilt at the ends of
        the table (signs random).
    shift : `~astropy.units.Quantity`
        Size of each channel's wavelength shift (sign random).
    ripple : float
        Amplitude of each channel's sinusoidal ripple (relative), period
        ``ripple_scale``, random phase.
    step : `~astropy.units.Quantity`
        Sampling of the returned table.
    seed, rng :
        Randomness (give one).
    name : str, optional
        Default ``"<sensor name> (perturbed)"``.

    Returns
    -------
    `~specutils_colorcal.SensorResponse`
        Uncharacterised (no errors), on the input's range.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import SensorResponse
    >>> from specutils_colorcal.simulate import perturbed_response
    >>> truth = SensorResponse.builtin("canon-eos-5d-mark-ii")
    >>> other = perturbed_response(truth, seed=1)
    >>> other.name
    'canon-eos-5d-mark-ii (perturbed)'
    >>> ratio = other.qe(5500 * u.AA, "G") / truth.qe(5500 * u.AA, "G")
    >>> bool(0.85 < ratio < 1.15)
    True
    """
    from ..sensor import SensorResponse

    gen = make_rng(rng, seed)
    shift_aa = float(as_quantity(shift, u.AA, "shift").value)
    scale = positive_float(float(as_quantity(ripple_scale, u.AA, "ripple_scale").value),
                           "ripple_scale")
    dl = positive_float(float(as_quantity(step, u.AA, "step").value), "step")
    lo, hi = (float(v) for v in sensor.wavelength_range.to_value(u.AA))
    lam = np.arange(lo, hi + 0.5 * dl, dl)
    lam = lam[lam <= hi]
    t = (lam - 0.5 * (lo + hi)) / (0.5 * (hi - lo))
    qe = {}
    for c in sensor.colors:
        s_gain, s_tilt, s_shift = gen.choice([-1.0, 1.0], 3)
        phase = gen.uniform(0.0, 2.0 * np.pi)
        at = np.clip(lam - s_shift * shift_aa, lo, hi)
        base = np.nan_to_num(sensor.qe(at * u.AA, c))
        factor = ((1.0 + s_gain * gain) * (1.0 + s_tilt * tilt * t)
                  * (1.0 + ripple * np.sin(2.0 * np.pi * lam / scale + phase)))
        qe[c] = np.clip(base * factor, 0.0, None)
    label = name if name is not None else f"{sensor.name} (perturbed)"
    return SensorResponse(lam * u.AA, qe, name=label,
                          meta={"perturbed_from": str(sensor.name), "gain": gain,
                                "tilt": tilt, "shift_angstrom": shift_aa, "ripple": ripple,
                                "ripple_scale_angstrom": scale})


def lsf_blurred_response(sensor, sigma, *, temperature):
    """The response a blackbody continuum shows through a Gaussian LSF of ``sigma``.

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse`
    sigma : `~astropy.units.Quantity`
        The LSF's Gaussian sigma as a wavelength.
    temperature : `~astropy.units.Quantity`
        The lamp's blackbody temperature (use the same in `simulate_bayer_frame`).

    Returns
    -------
    `~specutils_colorcal.SensorResponse`
        ``K_σ[B_T · QE_c] / B_T`` (B_T in photons) on a grid of σ/5 (at most 2 Å) over
        the input's range: the blur of the input's interpolated curves, interpolated
        finely enough that the simulator sees it as it is.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import SensorResponse
    >>> from specutils_colorcal.simulate import lsf_blurred_response
    >>> s = SensorResponse.builtin("kai11002-like")
    >>> b = lsf_blurred_response(s, 5 * u.AA, temperature=3200 * u.K)
    >>> change = b.qe(5500 * u.AA, "G") / s.qe(5500 * u.AA, "G") - 1
    >>> bool(0 < abs(change) < 0.01)
    True
    """
    from scipy.ndimage import gaussian_filter1d

    from ..lamps.photons import blackbody_photons
    from ..sensor import SensorResponse

    width = positive_float(float(as_quantity(sigma, u.AA, "sigma").value), "sigma")
    lo, hi = (float(v) for v in sensor.wavelength_range.to_value(u.AA))
    step = min(width / 5.0, 2.0)
    lam = np.arange(lo, hi + 0.5 * step, step)
    lam = lam[lam <= hi]
    lamp = np.asarray(blackbody_photons(lam * u.AA, temperature), dtype=float)
    qe, _ = sensor.evaluate_angstrom(lam)
    blurred = gaussian_filter1d(np.nan_to_num(qe) * lamp, width / step, axis=1,
                                mode="nearest") / lamp
    return SensorResponse(lam * u.AA, dict(zip(sensor.colors, np.clip(blurred, 0.0, None))),
                          name=sensor.name, meta={**sensor.meta, "lsf_blurred_with":
                                                  f"{width:g} Angstrom",
                                                  "lamp_temperature": str(temperature)})
