"""The sensor file's error carried through the paper's estimator (its systematic error).

The paper's estimator inverts each colour fraction alone at every location,
``F_c(λ_i) = f_i``, then fits the smooth model to those wavelengths with weights
``w_i`` (`~specutils_colorcal.paper.estimator.fit_paper_cells`). A change ``δQ_k(λ)``
of the QE tables changes the fraction of colour c by
``δF_c = (δQ_c - F_c Σ_k δQ_k) / Σ_k Q_k``, so the inverted wavelength moves by
``δλ_i = -δF_c(λ_i) / F_c′(λ_i)`` and the fitted parameters by
``δθ = (BᵀWB)⁻¹ BᵀW δλ``. With the table's errors written as unit-normal modes
(`~specutils_colorcal.sensor.uncertainty.error_modes`) this is the same
`~specutils_colorcal.fit.systematics.SensorSensitivity` as the forward fit's, with the
same mode identities: solutions of either estimator made with one sensor file share
them, and a change between epochs cancels what is common.

Written by hand (numpy): the derivative of an inversion no library performs.
"""

from __future__ import annotations

import numpy as np

from ..fit.systematics import SensorSensitivity, interpolation_weights, with_scale_block
from ..sensor.uncertainty import error_modes

__all__ = ["paper_sensitivity"]


def paper_sensitivity(sensor, columns, wavelength, color_row, design, weight, normal,
                      model, n_pixels: int) -> SensorSensitivity | None:
    """How the paper estimator's fitted parameters move with the sensor file's error.

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse`
        The sensor file as given (its mode identities and fingerprint are used).
    columns : sequence of str
        The sensor columns inverted (``R, G, B``), in the order of ``color_row``.
    wavelength : numpy.ndarray, shape (n,)
        Each inverted wavelength (Å).
    color_row : numpy.ndarray of int, shape (n,)
        The index into ``columns`` of the colour each was inverted from.
    design : numpy.ndarray, shape (n, p)
        The smooth model's design matrix at each location.
    weight : numpy.ndarray, shape (n,)
        The fit's weights (1/σ²).
    normal : numpy.ndarray, shape (p, p)
        ``BᵀWB``.
    model : astropy model
        The fitted λ(x).
    n_pixels : int
        Pixels along the dispersion (for the wavelength-scale column).

    Returns
    -------
    `~specutils_colorcal.fit.systematics.SensorSensitivity` or None
        None when the sensor is not characterised (its systematic error is unknown).

    Examples
    --------
    >>> import astropy.units as u
    >>> import numpy as np
    >>> from astropy.modeling import models
    >>> from specutils_colorcal import SensorResponse
    >>> base = SensorResponse.builtin("kai11002-like")
    >>> sensor = SensorResponse(base.wavelength, {c: base.qe_table(c) for c in "RGB"},
    ...                         uncertainty={c: 1e-3 + 0 * base.qe_table(c) for c in "RGB"})
    >>> lam = np.tile(np.linspace(5000.0, 6500.0, 50), 3)
    >>> rows = np.repeat(np.arange(3), 50)
    >>> B = np.vander(np.tile(np.arange(50.0), 3), 2, increasing=True)
    >>> s = paper_sensitivity(sensor, "RGB", lam, rows, B, np.ones(150), B.T @ B,
    ...                       models.Polynomial1D(1, c0=5000.0, c1=30.0), 50)
    >>> s.matrix.shape[0], bool(np.all(np.isfinite(s.matrix)))
    (2, True)
    """
    if not sensor.characterised:
        return None
    columns = tuple(columns)
    lam = np.asarray(wavelength, dtype=float)
    row = np.asarray(color_row, dtype=int)
    qe, dqe = sensor.select(columns).evaluate_angstrom(lam)          # (K, n)
    qsum = qe.sum(axis=0)
    n = np.arange(lam.size)
    frac = qe[row, n] / qsum
    dfrac = (dqe[row, n] - frac * dqe.sum(axis=0)) / qsum
    grid, modes, ids = error_modes(sensor, columns, float(lam.min()), float(lam.max()))
    hat = interpolation_weights(grid, lam)                            # (n, N)
    with np.errstate(divide="ignore", invalid="ignore"):
        coef = np.where(dfrac != 0, -np.asarray(weight, dtype=float) / (dfrac * qsum), 0.0)
    weighted = np.asarray(design, dtype=float) * coef[:, None]         # (n, p)
    cross = np.zeros((weighted.shape[1], modes.shape[0]))
    for k in range(len(columns)):  # δλ_i ∝ Σ_k (1[k = c_i] - F_c) δQ_k(λ_i)
        factor = (row == k).astype(float) - frac
        cross += ((weighted * factor[:, None]).T @ hat) @ modes[:, k, :].T
    return with_scale_block(np.linalg.solve(normal, cross), ids, sensor, model, n_pixels)
