"""The calibrator's Fisher information for a planned set-up: bounds and local information.

`zero_point_bound` inverts the Fisher information of the calibrator's forward model
(`~specutils_colorcal.fit.forward.fisher_information` with the flux free at every
position, or `~specutils_colorcal.fit.smooth_flux.fisher_information_smooth` with a
smooth flux) for the noise-free samples of a `~specutils_colorcal.planner.instrument.Setup`,
with the nuisances it fits (row balance, lamp drift) marginalised, and turns it into
the bound on the velocity zero point with `~specutils_colorcal.fit.zero_point.zero_point_sigma`
and the bound on λ at every pixel. A range where the data carry no (or degenerate)
information on λ(x) - the calibrator's own check, `~specutils_colorcal.fit.lm.
check_information`, would refuse it - gives an infinite bound and the reason instead of
an error. `local_information` is the information on λ of each position alone (its flux
free), the quantity the usable sub-ranges are read from.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..exceptions import CalibrationError
from ..fit.forward import ForwardProblem, fisher_information
from ..fit.lm import check_information
from ..fit.models import design_matrix, model_wavelengths
from ..fit.smooth_flux import fisher_information_smooth
from ..fit.zero_point import zero_point_sigma

__all__ = ["Bound", "zero_point_bound", "local_information"]


@dataclasses.dataclass(frozen=True)
class Bound:
    """The Cramér-Rao bound of one flux model for one set-up.

    Attributes
    ----------
    flux : str
        ``per-position`` or ``smooth``.
    zero_point : float
        Bound on the velocity zero point (m/s); ``inf`` when λ(x) is not determined.
    wavelength_sigma : numpy.ndarray or None
        Bound on λ of the fitted solution at every pixel (Å).
    covariance : numpy.ndarray or None
        Of the λ(x) model's parameters (nuisances marginalised).
    drift_sigma : numpy.ndarray or None
        Sequential geometry with drift: bound on each exposure's relative lamp factor
        (the first exposure is the reference, 0).
    reason : str or None
        Why the bound is infinite.
    """

    flux: str
    zero_point: float
    wavelength_sigma: np.ndarray | None = None
    covariance: np.ndarray | None = None
    drift_sigma: np.ndarray | None = None
    reason: str | None = None

    @property
    def determined(self) -> bool:
        return bool(np.isfinite(self.zero_point))


def _information(samples, terms, sensor, truth, flux, knot_spacing):
    if flux == "smooth":
        return fisher_information_smooth(samples, sensor, truth, terms=terms,
                                         knot_spacing=knot_spacing)
    return fisher_information(samples, sensor, truth, terms=terms)


def zero_point_bound(samples, terms, sensor, setup, flux: str = "per-position") -> Bound:
    """The bound of ``flux`` for the expected ``samples`` of ``setup`` (see the module)."""
    truth = setup.truth()
    x = np.arange(setup.n_pixels, dtype=float)
    B = design_matrix(truth, x)
    p = B.shape[1]
    try:
        info = _information(samples, terms, sensor, truth, flux, setup.flux_knot_spacing)
        check_information(info[:p, :p])
        full = np.linalg.inv(info)
        if not np.all(np.isfinite(full)) or np.any(np.diag(full) <= 0):
            raise np.linalg.LinAlgError("not positive definite")
    except CalibrationError as exc:
        return Bound(flux, np.inf, reason=f"the calibrator would refuse this range: {exc}")
    except np.linalg.LinAlgError:
        return Bound(flux, np.inf, reason="singular Fisher information: the colour "
                     "fractions carry no information on λ(x) over this range, or it cannot "
                     "be told from the nuisances")
    cov = full[:p, :p]
    lam = model_wavelengths(truth, x)
    zp = float(zero_point_sigma(B, lam, cov).value)
    sigma = np.sqrt(np.clip(np.einsum("ij,jk,ik->i", B, cov, B), 0.0, None))
    drift = None
    if samples.n_groups > 1 and samples.meta.get("geometry") == "sequential" \
            and full.shape[0] > p:
        drift = np.concatenate([[0.0], np.sqrt(np.diag(full)[p:p + samples.n_groups - 1])])
    return Bound(flux, zp, sigma, cov, drift)


def local_information(samples, terms, sensor, setup) -> np.ndarray:
    """Information on λ (Å⁻²) of every position alone, its flux free (per pixel)."""
    truth = setup.truth()
    problem = ForwardProblem(samples, sensor, truth, terms)
    params = problem.initial_parameters()
    problem.information(params)  # sets the per-position flux from the expected counts
    shapes = problem.shapes(params)
    var = problem.variance(shapes, problem.flux)
    d = problem.project(shapes, var)[1]
    return np.sum(d * d, axis=0)
