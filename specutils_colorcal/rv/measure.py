"""The radial velocity of a spectrum against a template, with its error budget.

`measure_radial_velocity` works in two steps:

1. **coarse** - specutils' `~specutils.analysis.template_correlate` of the line
   depths (one minus the continuum-normalised flux) of spectrum and template on a
   common log-wavelength grid; the peak within ``velocity_range``, refined by a
   parabola, starts the fit (it serves well here: a robust global search);
2. **fine** - a direct least-squares fit of the Doppler-shifted template,
   ``F(x) = P(x) · T(λ(x) / (1 + v/c))`` with a Chebyshev continuum ``P`` in the pixel
   index fitted jointly, weighted by the spectrum's uncertainties, by
   `scipy.optimize.least_squares` (trust-region reflective, analytic Jacobian), with
   sigma clipping of outlying pixels (the model is written here: template_correlate's
   lag grid is the pixel, ~30 km/s on a small spectrograph, and it has no error).

Errors (all in m/s):

* ``rv_err_lines`` - the photon-noise limit of the lines (Bouchy, Pepe & Queloz 2001,
  A&A 374, 733): with ``W_i = λ_i² (∂A_i/∂λ)² / σ_i²`` of the fitted model ``A``,
  ``σ_lines = c / sqrt(Σ W_i) = c / (Q sqrt(N))``, ``Q`` the quality factor and ``N``
  the effective photon count ``Σ (A_i/σ_i)²``;
* ``rv_err_calibration`` - the zero-point error of the wavelength solution *as this
  star's lines see it*: the velocity the fit inherits from an error δλ(x) is the
  ``W``-weighted mean of ``c δλ/λ``, so its variance is ``gᵀ C g`` with
  ``g = c Σ W_i B(x_i)/λ_i / Σ W_i`` (``B`` the solution's design matrix, ``C`` its
  covariance; `~specutils_colorcal.fit.zero_point.velocity_gradient` with weights) - not
  the uniform weighting of the lamp's zero point (the paper's Eq. 14);
* ``rv_err`` - both in quadrature (the fit's flux and λ come from the same photons
  but from orthogonal parts of them: each column's flux is its samples' projection on
  the model, λ the residual left).
"""

from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np

from .._utils.validation import as_quantity, positive_float, positive_int
from ..exceptions import CalibrationError
from ..fit.models import design_matrix, model_wavelengths
from ..fit.zero_point import C_M_S, gradient_sigma, velocity_gradient
from .template import Template, band_mask, continuum_fit, spectrum_arrays

__all__ = ["measure_radial_velocity", "RadialVelocity", "TELLURIC_BANDS"]

#: Default telluric bands masked in the observed frame (Å, air): O₂ γ, O₂ B, H₂O,
#: O₂ A and the strong near-infrared H₂O bands.
TELLURIC_BANDS = [[6270.0, 6330.0], [6860.0, 6960.0], [7160.0, 7340.0],
                  [7590.0, 7710.0], [8120.0, 8350.0], [8950.0, 9800.0]] * u.AA

_FIT_MARGIN = 100e3  # m/s the fine fit may move from the coarse velocity
#: Tolerances of the fine fit (`scipy.optimize.least_squares`): the velocity ends
#: within 0.02 m/s of the least-squares minimum (``benchmarks/rv_fine_fit.py``).
FINE_FIT_TOLERANCES = {"xtol": 1e-10, "ftol": 1e-10, "gtol": 1e-10}


@dataclasses.dataclass(frozen=True, eq=False)
class RadialVelocity:
    """The result of `measure_radial_velocity`.

    Attributes
    ----------
    rv : `~astropy.units.Quantity`
        Velocity of the spectrum relative to the template (m/s), in the frame of the
        spectrum's wavelengths (topocentric for an observed frame).
    rv_err_lines : `~astropy.units.Quantity`
        Photon-noise error of the lines (Bouchy et al. 2001), m/s.
    rv_err_calibration : `~astropy.units.Quantity` or None
        Line-weighted zero-point error of the wavelength solution (m/s); None
        without a solution.
    rv_err_fit : `~astropy.units.Quantity`
        The least-squares fit's own error (the continuum marginalised), m/s.
    quality_factor : float
        Bouchy's Q of the spectrum.
    zero_point_lines : `~astropy.units.Quantity` or None
        Line-weighted velocity offset of the solution from its reference solution
        (m/s): what self-calibration changed for this star.
    n_pixels, n_clipped : int
        Pixels in the fit and pixels clipped as outliers.
    reduced_chi2 : float
        Of the fit, with each pixel's noise including the solution's λ uncertainty
        through the line's slope (about 1 when template, noise and solution describe
        the spectrum).
    iterations : int
        Iterations (Jacobian evaluations) of the least-squares fit, summed over the
        clipping rounds.
    initial_velocity : `~astropy.units.Quantity`
        The coarse (cross-correlation or given) velocity the fit started from.
    weights : numpy.ndarray
        Velocity weight of every pixel, summing to 1 (0 where not used).
    template : str
        The template's name.
    """

    rv: u.Quantity
    rv_err_lines: u.Quantity
    rv_err_calibration: u.Quantity | None
    rv_err_fit: u.Quantity
    quality_factor: float
    zero_point_lines: u.Quantity | None
    n_pixels: int
    n_clipped: int
    reduced_chi2: float
    iterations: int
    initial_velocity: u.Quantity
    weights: np.ndarray
    template: str = ""

    @property
    def rv_err(self) -> u.Quantity:
        """Total error: lines and calibration in quadrature (m/s)."""
        if self.rv_err_calibration is None:
            return self.rv_err_lines
        return np.hypot(self.rv_err_lines, self.rv_err_calibration)

    def __repr__(self) -> str:
        cal = ("" if self.rv_err_calibration is None
               else f", calibration {self.rv_err_calibration.to_value(u.m / u.s):.1f}")
        return (f"<RadialVelocity {self.rv.to_value(u.m / u.s):.1f} +- "
                f"{self.rv_err.to_value(u.m / u.s):.1f} m/s (lines "
                f"{self.rv_err_lines.to_value(u.m / u.s):.1f}{cal}), Q={self.quality_factor:.0f}>")


def _check_solution(solution, lam: np.ndarray) -> None:
    from ..solution import ColorWavelengthSolution

    if not isinstance(solution, ColorWavelengthSolution):
        raise TypeError(f"solution must be a ColorWavelengthSolution, got "
                        f"{type(solution).__name__}")
    if solution.quality.get("flux") == "smooth":
        raise ValueError("the solution was fitted with flux='smooth': a star's lines bias "
                         "such a fit and its spectrum has no lines; calibrate with "
                         "flux='per-position'")
    if lam.size != solution.n_pixels:
        raise ValueError(f"the spectrum has {lam.size} pixels, the solution {solution.n_pixels}; "
                         "measure the spectrum of this solution (solution.spectrum())")
    if np.max(np.abs(lam - solution.wavelength().value)) > 1e-6:
        raise ValueError("the spectrum's wavelengths are not this solution's; measure "
                         "solution.spectrum() or apply the solution to the spectrum first")


def _coarse_velocity(lam, flux, good, template: Template, centre, span, degree):
    """Cross-correlation peak (m/s) of line depths within ``centre ± span``."""
    from specutils import Spectrum
    from specutils.analysis import template_correlate

    cont = continuum_fit(lam, flux, degree=degree, good=good)
    depth = np.where(good, 1.0 - flux / cont, 0.0)
    order = np.argsort(lam)
    lo = lam.min() * (1 - (abs(centre) + span) / C_M_S) - 1.0
    hi = lam.max() * (1 + (abs(centre) + span) / C_M_S) + 1.0
    sel = (template.wavelength >= lo) & (template.wavelength <= hi)
    if sel.sum() < 10:
        raise ValueError("the template does not cover the spectrum's wavelengths "
                         f"{lam.min():.1f}-{lam.max():.1f} Angstrom")
    observed = Spectrum(flux=depth[order] * u.one, spectral_axis=lam[order] * u.AA)
    tmpl = Spectrum(flux=(1.0 - template.flux[sel]) * u.one,
                    spectral_axis=template.wavelength[sel] * u.AA)
    corr, lags = template_correlate(observed, tmpl, method="fft")
    corr = np.asarray(corr.value, dtype=float)
    v = np.asarray(lags.to_value(u.m / u.s), dtype=float)
    window = np.abs(v - centre) <= span
    if not window.any():
        raise ValueError("no cross-correlation lag within the velocity range")
    k = int(np.flatnonzero(window)[np.argmax(corr[window])])
    if 0 < k < corr.size - 1:
        c0, c1, c2 = corr[k - 1], corr[k], corr[k + 1]
        denom = c0 - 2.0 * c1 + c2
        if denom < 0:
            return float(v[k] + 0.5 * (c0 - c2) / denom * 0.5 * (v[k + 1] - v[k - 1]))
    return float(v[k])


class _Fit:
    """The least-squares problem ``F = P(x) T(λ / (1 + v/c))`` on the used pixels."""

    def __init__(self, lam, flux, sigma, t, template: Template, degree: int):
        from numpy.polynomial import chebyshev

        self.lam, self.flux, self.w = lam, flux, 1.0 / sigma
        self.V = chebyshev.chebvander(t, degree)
        self.template = template

    def parts(self, params):
        v = params[-1]
        rest = self.lam / (1.0 + v / C_M_S)
        value, slope = self.template(rest)
        cont = self.V @ params[:-1]
        model = cont * value
        dv = cont * slope * (-rest / (C_M_S * (1.0 + v / C_M_S)))
        return model, value, dv

    def chi2(self, params) -> float:
        model = self.parts(params)[0]
        return float(np.sum(((self.flux - model) * self.w) ** 2))

    def jacobian(self, params):
        model, value, dv = self.parts(params)
        return np.column_stack([self.V * value[:, None], dv]) * self.w[:, None], \
            (self.flux - model) * self.w, dv

    def start(self, v0: float) -> np.ndarray:
        value = self.template(self.lam / (1.0 + v0 / C_M_S))[0]
        a = np.linalg.lstsq(self.V * (value * self.w)[:, None], self.flux * self.w,
                            rcond=None)[0]
        return np.append(a, v0)

    def residuals(self, params) -> np.ndarray:
        return (self.parts(params)[0] - self.flux) * self.w

    def weighted_jacobian(self, params) -> np.ndarray:
        return self.jacobian(params)[0]

    def solve(self, params, max_evaluations: int):
        """Least squares from ``params``: (params, chi2, iterations, converged).

        scipy's trust-region reflective solver with the analytic Jacobian, each
        parameter scaled by its Jacobian column; it shrinks its step where the template
        ends (NaN residuals), as the former hand-written loop halved it
        (``benchmarks/rv_fine_fit.py`` compares the two).
        """
        from scipy.optimize import least_squares

        if not np.isfinite(self.chi2(params)):
            return params, float("nan"), 0, False
        result = least_squares(self.residuals, params, jac=self.weighted_jacobian,
                               method="trf", x_scale="jac", max_nfev=max_evaluations,
                               **FINE_FIT_TOLERANCES)
        return result.x, 2.0 * float(result.cost), int(result.njev), result.status > 0


def measure_radial_velocity(spectrum, template, *, solution=None, initial_velocity=None,
                            velocity_range=500 * u.km / u.s, continuum_degree: int = 5,
                            telluric_bands=TELLURIC_BANDS, exclude=None, clip: float = 5.0,
                            max_iterations: int = 50) -> RadialVelocity:
    """The radial velocity of ``spectrum`` against ``template`` and its error budget.

    Parameters
    ----------
    spectrum : `~specutils.Spectrum`
        A 1-D spectrum with wavelengths and flux uncertainties, e.g.
        ``solution.spectrum()`` of a science exposure calibrated by its own colours.
    template : `~specutils.Spectrum` or `~specutils_colorcal.rv.Template`
        The star's (or a similar star's) spectrum in its rest frame, at the
        spectrograph's resolution; a `~specutils.Spectrum` is continuum-normalised
        first (`Template.from_spectrum`).
    solution : `~specutils_colorcal.ColorWavelengthSolution`, optional
        The wavelength solution of ``spectrum``: gives ``rv_err_calibration`` and
        ``zero_point_lines``; the spectrum must be on it (``solution.spectrum()``).
    initial_velocity : `~astropy.units.Quantity`, optional
        Start the fit here instead of at the cross-correlation peak.
    velocity_range : `~astropy.units.Quantity`
        Half-width of the cross-correlation search around ``initial_velocity`` (or 0).
    continuum_degree : int
        Degree of the Chebyshev continuum fitted jointly (default 5).
    telluric_bands : `~astropy.units.Quantity`, shape (m, 2), or None
        Observed-frame bands left out (default `TELLURIC_BANDS`); None keeps them.
    exclude : `~astropy.units.Quantity`, shape (m, 2), optional
        More observed-frame bands to leave out (emission lines, bad columns).
    clip : float
        Pixels more than ``clip`` sigma (scaled by the fit's reduced chi-square) from
        the model are left out, iteratively; a pixel's sigma includes the solution's
        λ uncertainty there times the line's slope, so the flanks of strong lines are
        not clipped for the calibration's error.
    max_iterations : int
        Evaluations of the model allowed to the least-squares fit per clipping round
        (`scipy.optimize.least_squares`' ``max_nfev``; a fit takes about 5).

    Returns
    -------
    RadialVelocity

    Raises
    ------
    TypeError
        ``spectrum`` or ``template`` of the wrong type; a bare number where a
        velocity is required.
    ValueError
        No flux uncertainties, too few usable pixels, a template that does not cover
        the spectrum, a spectrum not on ``solution``.
    CalibrationError
        The fit does not converge.

    Examples
    --------
    A template shifted by 3 km/s, with noise:

    >>> import numpy as np, astropy.units as u
    >>> from astropy.nddata import StdDevUncertainty
    >>> from specutils import Spectrum
    >>> from specutils_colorcal.rv import measure_radial_velocity
    >>> rng = np.random.default_rng(1)
    >>> centres = rng.uniform(5010, 5990, 150)
    >>> def lines(lam):
    ...     return 1 - 0.4 * np.exp(-0.5 * ((lam[:, None] - centres) / 0.6) ** 2).sum(1)
    >>> grid = np.linspace(5000, 6000, 20001)
    >>> template = Spectrum(flux=lines(grid) * u.one, spectral_axis=grid * u.AA)
    >>> lam = np.linspace(5000, 6000, 2000)
    >>> flux = 1e4 * lines(lam / (1 + 3000 / 299792458.0))
    >>> flux += rng.normal(0, 100, lam.size)
    >>> spec = Spectrum(flux=flux * u.electron, spectral_axis=lam * u.AA,
    ...                 uncertainty=StdDevUncertainty(np.full(lam.size, 100.0)))
    >>> rv = measure_radial_velocity(spec, template, telluric_bands=None)
    >>> bool(abs(rv.rv - 3 * u.km / u.s) < 3 * rv.rv_err), rv.rv_err_calibration is None
    (True, True)
    """
    lam, flux, sigma, mask = spectrum_arrays(spectrum)
    if sigma is None:
        raise ValueError("the spectrum has no uncertainty: the photon-noise error needs "
                         "one (solution.spectrum() has it; else give a StdDevUncertainty)")
    if not isinstance(template, Template):
        meta = getattr(template, "meta", None) or {}
        template = Template.from_spectrum(template, name=str(meta.get("name", "")))
    degree = positive_int(continuum_degree, "continuum_degree", minimum=0)
    clip = positive_float(clip, "clip")
    max_iterations = positive_int(max_iterations, "max_iterations")
    span = as_quantity(velocity_range, u.m / u.s, "velocity_range").value
    centre = 0.0 if initial_velocity is None else \
        float(as_quantity(initial_velocity, u.m / u.s, "initial_velocity").value)
    lam_sigma = np.zeros(lam.size)
    if solution is not None:
        _check_solution(solution, lam)
        lam_sigma = solution.wavelength_uncertainty().to_value(u.AA)
    good = (~mask & np.isfinite(lam) & np.isfinite(flux) & np.isfinite(sigma) & (sigma > 0)
            & band_mask(lam, telluric_bands) & band_mask(lam, exclude))
    if good.sum() < 5 * (degree + 2):
        raise ValueError(f"only {int(good.sum())} usable pixels (finite flux and sigma, "
                         "outside the telluric and excluded bands); check the spectrum")
    v0 = (_coarse_velocity(lam, flux, good, template, centre, span, degree)
          if initial_velocity is None else centre)
    start = v0
    lo, hi = template.range
    good &= ((lam / (1.0 + (v0 + _FIT_MARGIN) / C_M_S) >= lo)
             & (lam / (1.0 + (v0 - _FIT_MARGIN) / C_M_S) <= hi))
    x = np.arange(lam.size, dtype=float)
    if good.sum() < 5 * (degree + 2):
        raise ValueError(f"the template ({lo:.1f}-{hi:.1f} Angstrom) covers only "
                         f"{int(good.sum())} usable pixels of the spectrum")
    used = good.copy()
    first, last = float(x[good].min()), float(x[good].max())
    n_clipped, total_iterations = 0, 0
    for rounds in range(1, 7):  # clipping rounds
        fit = _Fit(lam[used], flux[used], sigma[used],
                   2.0 * (x[used] - first) / max(last - first, 1.0) - 1.0, template, degree)
        params, chi2, iterations, converged = fit.solve(fit.start(v0), max_iterations)
        total_iterations += iterations
        if abs(params[-1] - v0) > _FIT_MARGIN:
            raise CalibrationError(f"the RV fit ran to {params[-1] / 1e3:.1f} km/s, far from "
                                   f"the cross-correlation peak {v0 / 1e3:.1f} km/s; check "
                                   "the template and initial_velocity")
        dof = max(int(used.sum()) - params.size, 1)
        model, _, dv = fit.parts(params)
        # the noise of a pixel, with the solution's λ error seen through the line's slope
        noise = np.hypot(sigma[used], dv * C_M_S / lam[used] * lam_sigma[used])
        chi2 = float(np.sum(((flux[used] - model) / noise) ** 2))
        bad = np.abs(flux[used] - model) / noise / np.sqrt(max(chi2 / dof, 1.0)) > clip
        if not bad.any() or rounds == 6:
            break
        idx = np.flatnonzero(used)
        used[idx[bad]] = False
        n_clipped += int(bad.sum())
        v0 = float(params[-1])
    if not converged:
        raise CalibrationError(f"the RV fit did not converge in {max_iterations} evaluations "
                               f"(at {params[-1]:.1f} m/s); check the template")
    jw, _, dv = fit.jacobian(params)
    cov = np.linalg.pinv(jw.T @ jw)
    info = (dv * fit.w) ** 2               # Bouchy's W_i / c², per (m/s)²
    sigma_lines = 1.0 / np.sqrt(np.sum(info))
    n_eff = float(np.sum((model * fit.w) ** 2))
    weights = np.zeros(lam.size)
    weights[used] = info / np.sum(info)
    sigma_cal = zero_point = None
    if solution is not None:
        xs = x[used]
        design = design_matrix(solution.model, xs)
        grad = velocity_gradient(design, lam[used], weights=info)
        sigma_cal = gradient_sigma(grad, solution.covariance)
        ref = solution.reference_model
        if ref is not None:
            lam_ref = model_wavelengths(ref, xs)
            zero_point = C_M_S * np.average((lam[used] - lam_ref) / lam_ref,
                                            weights=info) * (u.m / u.s)
    return RadialVelocity(
        rv=float(params[-1]) * (u.m / u.s), rv_err_lines=sigma_lines * (u.m / u.s),
        rv_err_calibration=sigma_cal, rv_err_fit=float(np.sqrt(cov[-1, -1])) * (u.m / u.s),
        quality_factor=float(C_M_S * np.sqrt(np.sum(info)) / np.sqrt(n_eff)),
        zero_point_lines=zero_point, n_pixels=int(used.sum()), n_clipped=n_clipped,
        reduced_chi2=float(chi2 / dof), iterations=total_iterations,
        initial_velocity=float(start) * (u.m / u.s), weights=weights, template=template.name)
