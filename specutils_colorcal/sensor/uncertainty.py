"""The uncertainty of a sensor file, as independent error modes of its QE columns.

A characterised sensor table holds a 1-sigma error per colour and tabulated wavelength
(the ``<colour>_err`` columns), and optionally in its meta

``err_correlation_length``
    the correlation length L of those errors along λ (a Quantity or a string such as
    ``"40 Angstrom"``): the error of colour c at λᵢ and λⱼ has correlation
    ``exp(-(λᵢ - λⱼ)² / (2 L²))``; without it the errors are independent at each
    tabulated wavelength;
``wavelength_scale_err``
    the 1-sigma error of the table's wavelength scale (a shift common to all curves,
    e.g. the monochromator's calibration).

Errors of different colours are independent. `error_modes` writes the covariance of
each colour's errors as a sum of independent unit-normal modes (its eigenvectors
scaled by the square roots of the eigenvalues, the smallest dropped once all but 1e-6
of the variance is kept), over the part of the table a calibration uses; a fit propagates
each mode into the wavelength solution (`specutils_colorcal.fit.systematics`).
"""

from __future__ import annotations

import astropy.units as u
import numpy as np

from ..exceptions import SensorFileError

__all__ = ["ERR_CORRELATION_KEY", "SCALE_ERR_KEY", "uncertainty_length", "error_modes"]

ERR_CORRELATION_KEY = "err_correlation_length"
SCALE_ERR_KEY = "wavelength_scale_err"

#: Fraction of each colour's error variance the kept modes hold.
KEPT_VARIANCE = 1.0 - 1e-6


def uncertainty_length(meta: dict, key: str, label: str) -> float | None:
    """The length ``meta[key]`` in Å (None when absent), checked.

    Parameters
    ----------
    meta : dict
        A sensor table's meta.
    key : str
        ``err_correlation_length`` or ``wavelength_scale_err``.
    label : str
        How error messages name the table.

    Examples
    --------
    >>> uncertainty_length({"wavelength_scale_err": "0.2 nm"}, "wavelength_scale_err", "t")
    2.0
    """
    value = meta.get(key)
    if value is None:
        return None
    try:
        q = u.Quantity(value)
    except (TypeError, ValueError):
        q = None
    if q is None or q.unit == u.dimensionless_unscaled or not q.unit.is_equivalent(u.AA):
        raise SensorFileError(f"{label}: meta {key} = {value!r} is not a wavelength; give "
                              "it with a unit, e.g. '40 Angstrom' or '4 nm'")
    aa = float(q.to_value(u.AA))
    if not np.isfinite(aa) or aa < 0:
        raise SensorFileError(f"{label}: meta {key} = {value!r} must be finite and >= 0")
    return aa


def error_modes(sensor, columns, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Independent unit-normal error modes of ``columns`` of a characterised sensor.

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse`
        Must be `~specutils_colorcal.SensorResponse.characterised`.
    columns : sequence of str
        The sensor columns a fit uses (each once).
    lo, hi : float
        The wavelength range the fit reaches (Å); tabulated wavelengths farther than
        the interpolation's reach (and 3 correlation lengths) are left out.

    Returns
    -------
    grid : numpy.ndarray, shape (N,)
        The tabulated wavelengths kept (Å).
    modes : numpy.ndarray, shape (M, len(columns), N)
        Mode m changes the QE tables by ``z_m modes[m]``, ``z_m`` independent N(0, 1);
        the sum of ``modes[m] modes[m]ᵀ`` over m is the tables' error covariance.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import SensorResponse
    >>> s = SensorResponse([500, 550, 600, 650] * u.nm, {"G": [.2, .4, .2, .1],
    ...                    "R": [.1, .2, .4, .5]}, uncertainty={"G": [.01] * 4,
    ...                    "R": [.02] * 4})
    >>> grid, modes = error_modes(s, ["G", "R"], 5000.0, 6500.0)
    >>> modes.shape
    (8, 2, 4)
    """
    lam = sensor.wavelength.to_value(u.AA)
    corr = sensor.correlation_length
    length = 0.0 if corr is None else float(corr.to_value(u.AA))
    step = float(np.max(np.diff(lam)))
    pad = max(3.0 * length, 2.0 * step)
    keep = (lam >= lo - pad) & (lam <= hi + pad)
    grid = lam[keep]
    out = []
    for c, column in enumerate(columns):
        sigma = sensor.qe_uncertainty(column)[keep]
        if length > 0:
            d = grid[:, None] - grid[None, :]
            cov = sigma[:, None] * sigma[None, :] * np.exp(-0.5 * (d / length) ** 2)
            w, v = np.linalg.eigh(cov)
            w = np.clip(w[::-1], 0.0, None)
            v = v[:, ::-1]
            total = w.sum()
            if total <= 0:
                continue
            n = int(np.searchsorted(np.cumsum(w) / total, KEPT_VARIANCE) + 1)
            vectors = (v[:, :n] * np.sqrt(w[:n])).T
        else:
            nonzero = np.flatnonzero(sigma > 0)
            vectors = np.zeros((nonzero.size, grid.size))
            vectors[np.arange(nonzero.size), nonzero] = sigma[nonzero]
        block = np.zeros((vectors.shape[0], len(columns), grid.size))
        block[:, c, :] = vectors
        out.append(block)
    modes = np.concatenate(out) if out else np.zeros((0, len(columns), grid.size))
    return grid, modes
