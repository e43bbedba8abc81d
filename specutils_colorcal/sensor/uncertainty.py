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
each colour's errors as a sum of independent unit-normal modes, local in λ (a kernel
per tabulated wavelength), over the part of the table a calibration uses; a fit
propagates each mode into the wavelength solution
(`specutils_colorcal.fit.systematics`).
"""

from __future__ import annotations

import hashlib

import astropy.units as u
import numpy as np

from ..exceptions import SensorFileError

__all__ = ["ERR_CORRELATION_KEY", "SCALE_ERR_KEY", "CONSTRAINED_KEY", "ORDER_FILTER_KEY",
           "uncertainty_length", "constrained_span", "order_filter_cut_on", "error_modes",
           "error_fingerprint"]

ERR_CORRELATION_KEY = "err_correlation_length"
SCALE_ERR_KEY = "wavelength_scale_err"
#: Meta key of the span (two wavelengths with a unit) where arc lines constrained a
#: characterisation's wavelength scale (`colorcal characterize` writes it).
CONSTRAINED_KEY = "constrained_range"
#: Meta key of the cut-on wavelength of an order-blocking (long-pass) filter in front of
#: the sensor (optional; files without it have none).
ORDER_FILTER_KEY = "order_blocking_filter"


def order_filter_cut_on(meta: dict, label: str) -> float | None:
    """``meta["order_blocking_filter"]`` (a cut-on wavelength) in Å, or None when absent.

    One wavelength with a unit: a Quantity or a string such as ``"5000 Angstrom"``.

    Examples
    --------
    >>> order_filter_cut_on({"order_blocking_filter": "495 nm"}, "t")
    4950.0
    >>> order_filter_cut_on({}, "t") is None
    True
    """
    value = meta.get(ORDER_FILTER_KEY)
    if value is None:
        return None
    try:
        cut_on = float(u.Quantity(value).to_value(u.AA, equivalencies=u.spectral()))
    except (TypeError, ValueError, u.UnitsError):
        raise SensorFileError(f"{label}: meta {ORDER_FILTER_KEY} = {value!r} is not one "
                              "wavelength with a unit, e.g. '5000 Angstrom'") from None
    if not (np.isfinite(cut_on) and cut_on > 0):
        raise SensorFileError(f"{label}: meta {ORDER_FILTER_KEY} = {value!r} must be a "
                              "positive wavelength")
    return round(cut_on, 6)


def constrained_span(meta: dict, label: str) -> tuple[float, float] | None:
    """``meta["constrained_range"]`` as (low, high) in Å, or None when absent.

    Two wavelengths with a unit: a Quantity pair or two strings such as
    ``["4047.71 Angstrom", "6931.38 Angstrom"]``.

    Examples
    --------
    >>> constrained_span({"constrained_range": ["404.771 nm", "6931.38 Angstrom"]}, "t")
    (4047.71, 6931.38)
    """
    value = meta.get(CONSTRAINED_KEY)
    if value is None:
        return None
    try:
        q = (u.Quantity(value) if isinstance(value, u.Quantity)
             else u.Quantity([u.Quantity(v) for v in value]))
        lo, hi = (float(v) for v in q.to_value(u.AA))
    except (TypeError, ValueError, u.UnitsError):
        raise SensorFileError(f"{label}: meta {CONSTRAINED_KEY} = {value!r} is not two "
                              "wavelengths with a unit, e.g. ['4047.7 Angstrom', "
                              "'6931.4 Angstrom']") from None
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 0 or hi <= lo:
        raise SensorFileError(f"{label}: meta {CONSTRAINED_KEY} = {value!r} must be two "
                              "increasing positive wavelengths")
    return round(lo, 6), round(hi, 6)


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
    >>> uncertainty_length({"wavelength_scale_err": "2 Angstrom"}, "wavelength_scale_err", "t")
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


def error_fingerprint(sensor) -> str:
    """A short hash of a sensor's tables and errors: two solutions whose sensor files
    have the same fingerprint share their sensor-file error (it cancels in their
    difference)."""
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(sensor.wavelength.to_value(u.AA)).tobytes())
    for column in sensor.colors:
        h.update(column.encode())
        h.update(np.ascontiguousarray(sensor.qe_table(column)).tobytes())
        err = sensor.qe_uncertainty(column)
        if err is not None:
            h.update(np.ascontiguousarray(err).tobytes())
    for value in (sensor.correlation_length, sensor.wavelength_scale_uncertainty):
        h.update(repr(None if value is None else float(value.to_value(u.AA))).encode())
    smooth = getattr(sensor, "smooth_modes", None)
    if smooth is not None:  # (files without them keep their fingerprint)
        h.update(np.ascontiguousarray(smooth.coefficients).tobytes())
        h.update(repr((smooth.lo, smooth.hi, smooth.degree, smooth.colors)).encode())
    position = getattr(sensor, "position", None)
    if position is not None:  # (files without one keep their fingerprint)
        h.update(repr(sorted(position.to_meta().items())).encode())
    return h.hexdigest()[:16]


def error_modes(sensor, columns, lo: float, hi: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Independent unit-normal error modes of ``columns`` of a characterised sensor.

    Mode j of colour c is centred on the tabulated wavelength λⱼ:
    ``φ_cj(λᵢ) = σ_c(λᵢ) wᵢⱼ / sqrt(Σⱼ wᵢⱼ²)`` with ``wᵢⱼ = exp(-(λᵢ - λⱼ)² / L²)``, so
    that the modes rebuild each point's variance exactly and - on a grid finer than L -
    the correlation ``exp(-(λᵢ - λₖ)² / (2 L²))``; without a correlation length
    ``w`` is the identity (independent errors). Each mode is local and has a fixed
    identity (colour, tabulated wavelength), so solutions over different ranges with
    the same file share the modes they both reach. A file with smooth modes
    (`~specutils_colorcal.sensor.smooth_modes`, meta ``err_smooth_modes``) adds them
    after the local ones (identities ``len(sensor.colors) * n_table + k``), and the
    local modes carry only the variance the smooth ones leave.

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse`
        Must be `~specutils_colorcal.SensorResponse.characterised`.
    columns : sequence of str
        The sensor columns a fit uses (each once).
    lo, hi : float
        The wavelength range the fit reaches (Å); modes that do not reach it are
        left out.

    Returns
    -------
    grid : numpy.ndarray, shape (N,)
        The tabulated wavelengths kept (Å).
    modes : numpy.ndarray, shape (M, len(columns), N)
        Mode m changes the QE tables by ``z_m modes[m]``, ``z_m`` independent N(0, 1);
        the sum of ``modes[m] modes[m]ᵀ`` over m is the tables' error covariance.
    ids : numpy.ndarray of int, shape (M,)
        Each mode's identity: ``colour index in sensor.colors * n_table + j``.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import SensorResponse
    >>> s = SensorResponse([500, 550, 600, 650] * u.nm, {"G": [.2, .4, .2, .1],
    ...                    "R": [.1, .2, .4, .5]}, uncertainty={"G": [.01] * 4,
    ...                    "R": [.02] * 4})
    >>> grid, modes, ids = error_modes(s, ["G", "R"], 5000.0, 6500.0)
    >>> modes.shape, ids.tolist()
    ((8, 2, 4), [0, 1, 2, 3, 4, 5, 6, 7])
    """
    lam = sensor.wavelength.to_value(u.AA)
    corr = sensor.correlation_length
    length = 0.0 if corr is None else float(corr.to_value(u.AA))
    step = float(np.max(np.diff(lam)))
    pad = 2.0 * step
    reach = 4.0 * length
    keep = (lam >= lo - pad) & (lam <= hi + pad)
    grid = lam[keep]
    centres = np.flatnonzero((lam >= lo - pad - reach) & (lam <= hi + pad + reach))
    if length > 0:
        w_all = np.exp(-((grid[:, None] - lam[None, :]) / length) ** 2)   # (N, N_all)
        norm = np.sqrt(np.sum(w_all**2, axis=1))
        weights = (w_all[:, centres] / norm[:, None]).T                   # (J, N)
    else:
        weights = (lam[centres][:, None] == grid[None, :]).astype(float)
    smooth = getattr(sensor, "smooth_modes", None)
    out, ids = [], []
    glob = np.zeros((0 if smooth is None else smooth.n_modes, len(columns), grid.size))
    for c, column in enumerate(columns):
        sigma = sensor.qe_uncertainty(column)[keep]
        if smooth is not None:  # the smooth modes explain part of the variance
            glob[:, c, :] = smooth.relative(grid, column) * sensor.qe_table(column)[keep]
            sigma = np.sqrt(np.clip(sigma**2 - np.sum(glob[:, c, :] ** 2, axis=0), 0.0, None))
        vectors = weights * sigma[None, :]
        used = np.any(vectors != 0, axis=1)
        block = np.zeros((int(used.sum()), len(columns), grid.size))
        block[:, c, :] = vectors[used]
        out.append(block)
        ids.append(sensor.colors.index(column) * lam.size + centres[used])
    if smooth is not None:  # identities after every local mode's
        out.append(glob)
        ids.append(len(sensor.colors) * lam.size + np.arange(smooth.n_modes))
    modes = np.concatenate(out) if out else np.zeros((0, len(columns), grid.size))
    return grid, modes, np.concatenate(ids).astype(int) if ids else np.zeros(0, int)
