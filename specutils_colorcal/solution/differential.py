"""Differential mode: the change of a solution from a reference epoch, and its error.

For radial velocities what matters is the change of λ(x) from one epoch to the next.
A fixed error of the sensor file maps the true wavelength λ to the one the calibration
reports, g(λ); at both epochs the same g applies, so a drift Δλ is reported as
``g(λ + Δλ) - g(λ) ≈ g′(λ) Δλ``: only the residual ``(g′ - 1) Δλ`` remains, however
large ``g(λ) - λ`` is. A wavelength-scale shift of the file has ``g′ = 1`` exactly and
cancels; gain, tilt and crosstalk errors of the file have ``|g′ - 1|`` of the order of
their ``g - λ`` (a few tenths of an Å) divided by the scale on which it varies (a few
hundred Å), about 1e-3.

`RelativeSolution` carries this to first order: the statistical errors of the two
solutions (independent exposures) add, and the sensor file's modes that both reach
enter through the *difference* of their sensitivities,
``(A - A_ref) (A - A_ref)ᵀ`` (`specutils_colorcal.fit.systematics`), which is small
where the two solutions are alike. When the two were made with different sensor files
(or without sensitivities) their systematic covariances add instead; when either is
unknown (an uncharacterised sensor) so is the relative systematic error.
"""

from __future__ import annotations

import astropy.units as u
import numpy as np

from ..fit.models import design_matrix, free_parameters, model_wavelengths
from ..fit.zero_point import C_M_S, gradient_sigma
from .budget import KINDS, UNKNOWN
from .values import as_pixels

__all__ = ["RelativeSolution", "relative_solution"]


def _aligned(matrix, modes, union):
    out = np.zeros((matrix.shape[0], union.size))
    out[:, np.searchsorted(union, modes)] = matrix
    return out


class RelativeSolution:
    """The change Δλ(x) of a solution from a reference solution, with its covariance.

    Made by `ColorWavelengthSolution.relative_to
    <specutils_colorcal.ColorWavelengthSolution.relative_to>`; see the module
    documentation for the error model. Parameters and covariances are in the basis of
    the later solution's model (the reference is projected onto it by least squares
    over the pixels).

    Attributes
    ----------
    covariance : numpy.ndarray
        Statistical covariance of the change's parameters (the two solutions' added).
    systematic_covariance : numpy.ndarray or None
        The sensor file's residual share, or None when unknown.
    cancelled : bool
        Whether the sensor error common to both epochs was removed (same sensor file,
        both with sensitivities).
    """

    def __init__(self, solution, reference) -> None:
        n = solution.n_pixels
        if reference.n_pixels != n:
            raise ValueError(f"the reference solution covers {reference.n_pixels} pixels, "
                             f"this one {n}; a change needs the same pixels")
        x = np.arange(n, dtype=float)
        model, ref_model = solution.model, reference.model
        b = design_matrix(model, x)
        b_ref = design_matrix(ref_model, x)
        proj = np.linalg.lstsq(b, b_ref, rcond=None)[0]   # reference params -> ours
        self._n = n
        self._model = model
        self._lam_ref = model_wavelengths(ref_model, x)
        self._delta = model_wavelengths(model, x) - self._lam_ref
        self._theta = free_parameters(model) - proj @ free_parameters(ref_model)
        self.covariance = solution.covariance + proj @ reference.covariance @ proj.T
        self.cancelled = False
        sys_a, sys_b = solution.systematic_covariance, reference.systematic_covariance
        sa, sb = solution.sensor_sensitivity, reference.sensor_sensitivity
        if sys_a is None or sys_b is None:
            self.systematic_covariance = None
        elif sa is not None and sb is not None and sa.sensor == sb.sensor:
            union = np.union1d(sa.modes, sb.modes)
            diff = (_aligned(sa.matrix, sa.modes, union)
                    - proj @ _aligned(sb.matrix, sb.modes, union))
            self.systematic_covariance = diff @ diff.T
            self.cancelled = True
        else:
            self.systematic_covariance = sys_a + proj @ sys_b @ proj.T
        self._gz = solution.zero_point_gradient()
        self._gd = (b[-1] - b[0]) / (n - 1)
        self._ref_disp = (self._lam_ref[-1] - self._lam_ref[0]) / (n - 1)

    def _cov(self, kind: str) -> np.ndarray | None:
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        if kind == "statistical":
            return self.covariance
        if self.systematic_covariance is None:
            return None
        if kind == "systematic":
            return self.systematic_covariance
        return self.covariance + self.systematic_covariance

    def delta_wavelength(self, x=None) -> u.Quantity:
        """Δλ(x) = λ(x) - λ_ref(x) at pixels ``x`` (all by default), in Å."""
        if x is None:
            return self._delta.copy() * u.AA
        xs, scalar = as_pixels(x)
        lam = model_wavelengths(self._model, xs) - np.interp(
            xs, np.arange(self._n, dtype=float), self._lam_ref)
        return (lam[0] if scalar else lam) * u.AA

    def delta_uncertainty(self, x=None, *, kind: str = "statistical") -> u.Quantity:
        """1-sigma error of Δλ(x) (Å); ``kind`` as for
        `~specutils_colorcal.ColorWavelengthSolution.wavelength_uncertainty`.

        Raises
        ------
        ValueError
            The systematic part is unknown (an uncharacterised sensor).
        """
        cov = self._cov(kind)
        if cov is None:
            raise ValueError(f"the {kind} error of the change is unknown ({UNKNOWN}): a "
                             "solution was made with an uncharacterised sensor")
        xs = np.arange(self._n, dtype=float) if x is None else as_pixels(x)[0]
        b = design_matrix(self._model, xs)
        sigma = np.sqrt(np.clip(np.einsum("ij,jk,ik->i", b, cov, b), 0.0, None))
        return (sigma[0] if x is not None and np.ndim(x) == 0 else sigma) * u.AA

    def delta_covariance(self, x=None, *, kind: str = "statistical") -> u.Quantity:
        """The covariance matrix of Δλ at pixels ``x`` (Å², N x N: give few pixels)."""
        cov = self._cov(kind)
        if cov is None:
            raise ValueError(f"the {kind} covariance of the change is unknown ({UNKNOWN})")
        xs = np.arange(self._n, dtype=float) if x is None else as_pixels(x)[0]
        b = design_matrix(self._model, xs)
        return b @ cov @ b.T * u.AA**2

    @property
    def zero_point(self) -> u.Quantity:
        """The velocity zero-point change, ``c mean(Δλ / λ_ref)`` (m/s)."""
        return float(C_M_S * np.mean(self._delta / self._lam_ref)) * (u.m / u.s)

    def zero_point_error(self, kind: str = "statistical") -> u.Quantity | None:
        """1-sigma error of `zero_point` (m/s), None when ``kind`` is unknown."""
        cov = self._cov(kind)
        return None if cov is None else gradient_sigma(self._gz, cov)

    @property
    def dispersion_change_ppm(self) -> float:
        """The change of the mean dispersion, in parts per million of the reference's."""
        return float(1e6 * (self._delta[-1] - self._delta[0]) / (self._n - 1) / self._ref_disp)

    def dispersion_change_error_ppm(self, kind: str = "statistical") -> float | None:
        """1-sigma error of `dispersion_change_ppm`, None when ``kind`` is unknown."""
        cov = self._cov(kind)
        if cov is None:
            return None
        return float(1e6 * np.sqrt(max(self._gd @ cov @ self._gd, 0.0))
                     / abs(self._ref_disp))

    def summary(self) -> dict:
        """Plain numbers: the changes and their errors (None when unknown)."""
        def value(q):
            return None if q is None else float(q.to_value(u.m / u.s))

        return {"zero_point_m_s": value(self.zero_point),
                "zero_point_err_m_s": value(self.zero_point_error("statistical")),
                "zero_point_systematic_m_s": value(self.zero_point_error("systematic")),
                "zero_point_total_m_s": value(self.zero_point_error("total")),
                "dispersion_change_ppm": self.dispersion_change_ppm,
                "dispersion_change_err_ppm": self.dispersion_change_error_ppm(),
                "sensor_error_cancelled": self.cancelled}

    def __repr__(self) -> str:
        total = self.zero_point_error("total")
        text = UNKNOWN if total is None else f"total {total.to_value(u.m / u.s):.4g} m/s"
        return (f"<RelativeSolution zero point {self.zero_point.to_value(u.m / u.s):.4g} +- "
                f"{self.zero_point_error().to_value(u.m / u.s):.3g} m/s ({text}), "
                f"dispersion {self.dispersion_change_ppm:.4g} ppm>")


def relative_solution(solution, reference) -> RelativeSolution:
    """`RelativeSolution` of ``solution`` from ``reference`` (both solutions)."""
    for what, value in (("solution", solution), ("reference", reference)):
        if not hasattr(value, "sensor_sensitivity"):
            raise TypeError(f"{what} must be a ColorWavelengthSolution, got "
                            f"{type(value).__name__}")
    return RelativeSolution(solution, reference)
