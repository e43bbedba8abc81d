"""A solution's error budget: statistical, systematic (the sensor file) and total.

The statistical covariance is the fit's (photon, read and ADC noise; the nuisances
fitted with the solution marginalised). The systematic covariance is the sensor file's
error carried into the solution (`specutils_colorcal.fit.systematics`); it is known only
for a characterised sensor (one with ``<colour>_err`` columns). For an uncharacterised
sensor it is *unknown* - not zero: `rv_accuracy` is None and the systematic and total
uncertainties raise a `ValueError` that says so.
"""

from __future__ import annotations

import astropy.units as u
import numpy as np

from ..fit.models import design_matrix, model_wavelengths
from ..fit.systematics import SensorSensitivity
from ..fit.zero_point import gradient_sigma, velocity_gradient

__all__ = ["BudgetMixin", "KINDS", "UNKNOWN"]

KINDS = ("statistical", "systematic", "total")
#: What reports say of the systematic error of a solution from an uncharacterised sensor.
UNKNOWN = "systematic: unknown"


def check_systematic(covariance, n_free: int) -> np.ndarray | None:
    """A systematic covariance checked like the statistical one (None stays None)."""
    if covariance is None:
        return None
    cov = np.array(covariance, dtype=float)
    if cov.shape != (n_free, n_free):
        raise ValueError(f"systematic_covariance must have shape ({n_free}, {n_free}), got "
                         f"{cov.shape}")
    if not np.all(np.isfinite(cov)) or np.any(np.diag(cov) < 0):
        raise ValueError("systematic_covariance must be finite with variances >= 0")
    return 0.5 * (cov + cov.T)


def check_sensitivity(sensitivity, n_free: int):
    """A `SensorSensitivity` (from itself or its file form) with ``n_free`` rows, or None."""
    value = SensorSensitivity.from_tree(sensitivity)
    if value is not None and value.matrix.shape[0] != n_free:
        raise ValueError(f"sensor_sensitivity has {value.matrix.shape[0]} rows for "
                         f"{n_free} free parameters")
    return value


def check_nuisances(nuisances) -> dict | None:
    """label -> (value, sigma) pairs as plain floats (None and an empty dict: None)."""
    if nuisances is None or (isinstance(nuisances, dict) and not nuisances):
        return None
    if not isinstance(nuisances, dict):
        raise TypeError(f"nuisances must be a dict or None, got {type(nuisances).__name__}")
    out = {}
    for label, pair in nuisances.items():
        try:
            value, sigma = pair
            out[str(label)] = (float(value), float(sigma))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"nuisances[{label!r}] must be a (value, sigma) pair, "
                             f"got {pair!r}") from exc
    return out


class BudgetMixin:
    """Uncertainty accessors of `~specutils_colorcal.ColorWavelengthSolution`."""

    def _kind_covariance(self, kind: str) -> np.ndarray:
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        if kind == "statistical":
            return self._covariance
        if self._systematic is None:
            if self._meta.get("sensor_uncertainty") == "characterised":
                why = ("the sensor is characterised but this estimator "
                       f"({self._quality.get('method')!r}) does not propagate its errors; "
                       "use method='forward'")
            else:
                why = (f"the sensor {self._meta.get('sensor', '')!r} is uncharacterised (no "
                       "<colour>_err columns); characterise it in place (colorcal "
                       "characterize) or give a sensor table with errors")
            raise ValueError(f"the {kind} uncertainty is unknown ({UNKNOWN}): {why}, or ask "
                             "for kind='statistical'")
        if kind == "systematic":
            return self._systematic
        return self._covariance + self._systematic

    @property
    def systematic_covariance(self) -> np.ndarray | None:
        """Covariance of the parameters from the sensor file's error (Å², a copy), or
        None when the sensor is uncharacterised (the systematic error is unknown)."""
        return None if self._systematic is None else self._systematic.copy()

    @property
    def sensor_sensitivity(self):
        """How the parameters move with the sensor file's error modes
        (`~specutils_colorcal.fit.systematics.SensorSensitivity`), or None."""
        return self._sensitivity

    @property
    def sensor_uncertainty(self) -> str:
        """``"characterised"`` when the systematic error is known, else
        ``"uncharacterised"``."""
        return "uncharacterised" if self._systematic is None else "characterised"

    @property
    def nuisances(self) -> dict:
        """Fitted sensor nuisances: label -> ``(value, sigma)`` (empty when none)."""
        return {} if self._nuisances is None else dict(self._nuisances)

    def wavelength_uncertainty(self, x=None, *, kind: str = "statistical") -> u.Quantity:
        """1-sigma uncertainty of the wavelength at ``x``.

        ``sqrt(diag(B C Bᵀ))`` with the design matrix ``B`` of the model and ``C`` the
        parameter covariance of ``kind``, computed row by row (the N x N matrix is never
        formed).

        Parameters
        ----------
        x : array-like, optional
            Pixel positions; all pixel centres by default.
        kind : {"statistical", "systematic", "total"}
            The fit's noise alone (default), the sensor file's error, or both.

        Raises
        ------
        ValueError
            ``kind`` is "systematic" or "total" and the sensor is uncharacterised.

        Examples
        --------
        >>> import numpy as np
        >>> from astropy.modeling import models
        >>> from specutils_colorcal.solution import ColorWavelengthSolution
        >>> sol = ColorWavelengthSolution(models.Polynomial1D(1, c0=4000.0, c1=2.0),
        ...                               (np.diag([0.01, 1e-6]), np.diag([0.03, 0.0])),
        ...                               n_pixels=100)
        >>> sol.wavelength_uncertainty([0, 100])
        <Quantity [0.1       , 0.14142136] Angstrom>
        >>> sol.wavelength_uncertainty(0, kind="total")
        <Quantity 0.2 Angstrom>
        """
        cov = self._kind_covariance(kind)
        xs, scalar = self._pixels(x)
        out = np.empty(xs.size)
        chunk = 65536
        for start in range(0, xs.size, chunk):
            b = design_matrix(self._model, xs[start:start + chunk])
            out[start:start + chunk] = np.einsum("ij,jk,ik->i", b, cov, b)
        sigma = np.sqrt(np.clip(out, 0.0, None))
        return (sigma[0] if scalar else sigma) * u.AA

    def zero_point_gradient(self) -> np.ndarray:
        """``g = (c / N) Σ_x B(x) / λ(x)``: the velocity zero point's gradient (m/s per
        unit of each parameter)."""
        x = np.arange(self._n_pixels, dtype=float)
        g = np.zeros(self._covariance.shape[0])
        chunk = 65536
        for start in range(0, x.size, chunk):  # the N x p design matrix in pieces
            xs = x[start:start + chunk]
            g += velocity_gradient(design_matrix(self._model, xs),
                                   model_wavelengths(self._model, xs)) * xs.size
        return g / self._n_pixels

    @property
    def rv_precision(self) -> u.Quantity:
        """1-sigma statistical error of the velocity zero point of the solution, in m/s.

        This is the analogue of the paper's Eq. 14 for a fitted smooth solution: the
        velocity zero point is the uniform mean over all pixels of ``c δλ(x) / λ(x)``,
        linear in the parameter errors with gradient
        ``g = (c / N) Σ_x B(x) / λ(x)``, so its standard deviation is ``sqrt(gᵀ C g)``.
        Unlike Eq. 14, which combines per-pixel errors as if independent, it keeps the
        correlations between pixels that a smooth fitted solution has. It is the
        photon-noise error alone: see `rv_accuracy` for the error that includes the
        sensor file's.

        Examples
        --------
        >>> import numpy as np
        >>> from astropy.modeling import models
        >>> from specutils_colorcal.solution import ColorWavelengthSolution
        >>> sol = ColorWavelengthSolution(models.Polynomial1D(1, c0=5000.0, c1=1e-3),
        ...                               np.diag([0.01, 0.0]), n_pixels=10)
        >>> print(f"{sol.rv_precision:.1f}")  # c * 0.1 Angstrom / 5000 Angstrom
        5995.8 m / s
        """
        return gradient_sigma(self.zero_point_gradient(), self._covariance)

    @property
    def rv_accuracy(self) -> u.Quantity | None:
        """1-sigma total error of the velocity zero point (m/s): the statistical error
        and the sensor file's, or None when the sensor is uncharacterised (the
        systematic error is unknown; never reported as zero).

        Examples
        --------
        >>> import numpy as np
        >>> from astropy.modeling import models
        >>> from specutils_colorcal.solution import ColorWavelengthSolution
        >>> sol = ColorWavelengthSolution(models.Polynomial1D(1, c0=5000.0, c1=1e-3),
        ...                               (np.diag([0.01, 0.0]), np.diag([0.03, 0.0])),
        ...                               n_pixels=10)
        >>> print(f"{sol.rv_accuracy:.1f}")
        11991.7 m / s
        >>> ColorWavelengthSolution(sol.model, sol.covariance, n_pixels=10).rv_accuracy is None
        True
        """
        if self._systematic is None:
            return None
        return gradient_sigma(self.zero_point_gradient(), self._covariance + self._systematic)

    def budget(self) -> dict:
        """The zero point's error budget as plain numbers (m/s; None when unknown).

        Examples
        --------
        >>> import numpy as np
        >>> from astropy.modeling import models
        >>> from specutils_colorcal.solution import ColorWavelengthSolution
        >>> sol = ColorWavelengthSolution(models.Polynomial1D(1, c0=5000.0, c1=1e-3),
        ...                               np.diag([0.01, 0.0]), n_pixels=10)
        >>> sol.budget()["systematic"]
        'systematic: unknown'
        """
        g = self.zero_point_gradient()
        stat = float(self.rv_precision.to_value(u.m / u.s))
        if self._systematic is None:
            return {"statistical_m_s": stat, "systematic_m_s": None, "total_m_s": None,
                    "systematic": UNKNOWN}
        sys_ = float(gradient_sigma(g, self._systematic).to_value(u.m / u.s))
        total = float(self.rv_accuracy.to_value(u.m / u.s))
        return {"statistical_m_s": stat, "systematic_m_s": sys_, "total_m_s": total,
                "systematic": f"systematic: {sys_:.4g} m/s"}
