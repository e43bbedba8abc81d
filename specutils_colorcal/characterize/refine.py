"""A prior sensor curve refined in place: prior × a smooth correction per channel.

With ``prior=`` (`~specutils_colorcal.characterize.characterize_sensor`), the sensor
file is not fitted freely: each channel's QE is the prior's, shifted and corrected,

    QE_c(λ) = P_c(λ - Δ_c) · exp(g_c(λ)),

``g_c`` a cubic B-spline over the prior's whole range and ``Δ_c`` a wavelength shift,
and the continuum's counts per Å are modelled as

    S_c(λ) = K_LSF[ T · QE_c ](λ),

``T`` (lamp × spectrograph throughput, common to all channels) a free cubic B-spline
over the measured range and ``K_LSF`` the convolution with the line-spread function
measured on the arc lines (a Gaussian of FWHM ``lsf_fwhm`` pixels times the local
dispersion), so the file holds the sensor's own curves even when the spectrograph
blurs them. The corrections are regularised by a Gaussian prior: every ``g_c`` has
1-sigma ``correction_sigma`` and curvature ``correction_sigma (2π / correction_scale)²``
(a second-difference penalty on its coefficients), every ``Δ_c`` 1-sigma
``shift_sigma``; the common part of the ``g_c`` is the throughput's (only colour
ratios are measured), so the penalty gives it to ``T``. The fit is Gauss-Newton on
the samples' photon and read noise with that prior (a linear problem but for the
exponential and the shifts; a few iterations).

Where the continuum measures the colours, the data fix the correction; beyond, it is
the prior's, and its posterior uncertainty - the file's ``<colour>_err`` - grows
towards ``correction_sigma`` of the QE. The arc solution's own wavelength error is
added where it exceeds its smallest value (outside the lines' span the polynomial
extrapolates), its smallest value is the file's ``wavelength_scale_err``. The errors'
long-range part - correlated over far more than the local ``err_correlation_length``
- is written as explicit smooth modes (``err_smooth_modes``,
`specutils_colorcal.sensor.smooth_modes`), so a zero point averaged over the whole
range is not given an error averaged down.
"""

from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np
from scipy import sparse
from scipy.interpolate import BSpline

from .._utils.validation import as_quantity, positive_float
from ..sensor import SensorResponse, resolve_sensor
from ..sensor.smooth_modes import SMOOTH_MODES_KEY, project_smooth
from ..sensor.uncertainty import ERR_CORRELATION_KEY, SCALE_ERR_KEY
from .arc import COLORS, sorted_by_wavelength
from .lines import FWHM_PER_SIGMA
from .response import CharacterizationResult, ColorSpline, column_table

#: Legendre degree of the smooth error modes a refined file carries (scales of
#: ~(range / degree) ≈ 140 Å over a 3400 Å table; a calibration's λ(x) sees only
#: smoother errors than that).
SMOOTH_DEGREE = 24

__all__ = ["PriorRefinement", "as_prior", "refine_prior", "refined_response",
           "refined_sampler", "from_prior"]


@dataclasses.dataclass(frozen=True)
class PriorRefinement:
    """A prior sensor curve and how far `characterize_sensor` may correct it.

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse` or str
        The prior: a built-in name (``"canon-eos-5d-mark-ii"``), an ECSV file or a
        response, with R, G and B columns.
    correction_sigma : float
        1-sigma prior of each channel's log correction (0.1: ~10 % of the QE): what
        the file's errors grow to where nothing measures the correction.
    correction_scale : `~astropy.units.Quantity`
        Wavelength scale on which the correction may vary (its curvature prior).
    shift_sigma : `~astropy.units.Quantity`
        1-sigma prior of each channel's wavelength shift.
    knot_spacing : `~astropy.units.Quantity`, optional
        Knot spacing of the correction splines (default ``correction_scale / 6``).

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.characterize import PriorRefinement
    >>> p = PriorRefinement("canon-eos-5d-mark-ii", correction_sigma=0.05)
    >>> p.sensor.name, p.knot_spacing_angstrom
    ('canon-eos-5d-mark-ii', 50.0)
    """

    sensor: object
    correction_sigma: float = 0.1
    correction_scale: u.Quantity = 300 * u.AA
    shift_sigma: u.Quantity = 10 * u.AA
    knot_spacing: u.Quantity | None = None

    def __post_init__(self):
        sensor = resolve_sensor(self.sensor)
        missing = [c for c in COLORS if c not in sensor.colors]
        if missing:
            raise ValueError(f"the prior {sensor.label} has no {', '.join(missing)} column(s); "
                             "a Bayer prior needs R, G and B")
        object.__setattr__(self, "sensor", sensor)
        positive_float(self.correction_sigma, "correction_sigma")
        for name in ("correction_scale", "shift_sigma"):
            value = as_quantity(getattr(self, name), u.AA, name)
            positive_float(float(value.value), name)
            object.__setattr__(self, name, value)
        if self.knot_spacing is not None:
            value = as_quantity(self.knot_spacing, u.AA, "knot_spacing")
            positive_float(float(value.value), "knot_spacing")
            object.__setattr__(self, "knot_spacing", value)

    @property
    def knot_spacing_angstrom(self) -> float:
        if self.knot_spacing is None:
            return float(self.correction_scale.to_value(u.AA)) / 6.0
        return float(self.knot_spacing.to_value(u.AA))


def as_prior(prior) -> PriorRefinement | None:
    """``prior=`` as a `PriorRefinement` (a name, file or response gets the defaults)."""
    if prior is None or isinstance(prior, PriorRefinement):
        return prior
    return PriorRefinement(prior)


def _knots(lo, hi, spacing):
    n_int = max(int(np.floor((hi - lo) / spacing)) - 1, 0)
    inner = np.linspace(lo, hi, n_int + 2)[1:-1]
    return np.concatenate([[lo] * 4, inner, [hi] * 4])


def _basis(t, lam):
    lam = np.clip(np.asarray(lam, float), t[0], t[-1])
    return BSpline.design_matrix(lam, t, 3).toarray()


def _convolution(fine, sigma_fine):
    """Row-normalised Gaussian convolution matrix on ``fine`` (variable sigma)."""
    h = float(fine[1] - fine[0])
    half = int(np.ceil(5.0 * np.max(sigma_fine) / h)) + 1
    rows, cols, vals = [], [], []
    idx = np.arange(fine.size)
    for k in range(-half, half + 1):
        j = idx + k
        ok = (j >= 0) & (j < fine.size)
        rows.append(idx[ok])
        cols.append(j[ok])
        vals.append(np.exp(-0.5 * (k * h / sigma_fine[ok]) ** 2))
    K = sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(fine.size, fine.size))
    norm = np.asarray(K.sum(axis=1)).ravel()
    return sparse.diags(1.0 / norm) @ K


def _interpolation(fine, lam):
    """Sparse linear interpolation from ``fine`` to ``lam``."""
    h = float(fine[1] - fine[0])
    pos = np.clip((lam - fine[0]) / h, 0.0, fine.size - 1.000001)
    i = np.floor(pos).astype(int)
    f = pos - i
    rows = np.concatenate([np.arange(lam.size)] * 2)
    return sparse.csr_matrix((np.concatenate([1 - f, f]), (rows, np.concatenate([i, i + 1]))),
                             shape=(lam.size, fine.size))


@dataclasses.dataclass
class _Problem:
    """The refinement's data, bases and prior (everything but the parameters)."""

    prior: PriorRefinement
    lam: np.ndarray
    colour: np.ndarray
    y: np.ndarray
    w: np.ndarray
    fine: np.ndarray
    M: list
    Bt_fine: np.ndarray
    Bg_fine: np.ndarray
    t_t: np.ndarray
    t_g: np.ndarray
    precision: np.ndarray
    qmax: float

    @property
    def n_t(self):
        return self.Bt_fine.shape[1]

    @property
    def n_g(self):
        return self.Bg_fine.shape[1]

    def curves(self, p, lam):
        """(prior shifted, d prior / dλ, exp g) of every channel at ``lam``."""
        beta = p[self.n_t:self.n_t + 3 * self.n_g].reshape(3, self.n_g)
        shifts = p[self.n_t + 3 * self.n_g:]
        Bg = _basis(self.t_g, lam)
        out = []
        lo, hi = self.prior.sensor.wavelength_range.to_value(u.AA)
        for c in range(3):
            at = np.clip(lam - shifts[c], lo, hi)
            q, dq = self.prior.sensor.evaluate_angstrom(at, [COLORS[c]])
            floor = 1e-6 * self.qmax
            out.append((np.maximum(np.nan_to_num(q[0]), floor), np.nan_to_num(dq[0]),
                        np.exp(Bg @ beta[c])))
        return out

    def index(self, c):
        """Parameter indices of channel c's block: throughput, its correction, its shift."""
        n_t, n_g = self.n_t, self.n_g
        return np.concatenate([np.arange(n_t), n_t + c * n_g + np.arange(n_g),
                               [n_t + 3 * n_g + c]])

    def model_and_jacobian(self, p):
        """The model of every sample and, per channel, its Jacobian block (see `index`)."""
        T = np.exp(self.Bt_fine @ p[:self.n_t])
        model = np.empty(self.y.size)
        blocks = []
        for c, (q, dq, e) in enumerate(self.curves(p, self.fine)):
            f = T * q * e
            M = self.M[c]
            model[self.colour == c] = M @ f
            blocks.append(np.hstack([M @ (f[:, None] * self.Bt_fine),
                                     M @ (f[:, None] * self.Bg_fine),
                                     (M @ (-T * dq * e))[:, None]]))
        return model, blocks

    def normal_equations(self, p, model, blocks):
        """(JᵀWJ + prior, JᵀW r - prior p) from the channels' blocks."""
        A = self.precision.copy()
        b = -self.precision @ p
        for c, J in enumerate(blocks):
            sel = self.colour == c
            w = self.w[sel]
            idx = self.index(c)
            Jw = J * w[:, None]
            A[np.ix_(idx, idx)] += J.T @ Jw
            b[idx] += Jw.T @ (self.y[sel] - model[sel])
        return A, b


def _problem(lam, colour, y, var, lsf_sigma_aa, prior: PriorRefinement):
    lo_d, hi_d = float(lam.min()), float(lam.max())
    p_lo, p_hi = (float(v) for v in prior.sensor.wavelength_range.to_value(u.AA))
    sigma_max = float(np.max(lsf_sigma_aa(np.array([lo_d, hi_d]))))
    h = max(min(sigma_max / 3.0, 2.0), 0.25)
    pad = 5.0 * sigma_max + 2 * h
    fine = np.arange(max(lo_d - pad, p_lo), min(hi_d + pad, p_hi) + h, h)
    K = _convolution(fine, lsf_sigma_aa(fine))
    M = [(_interpolation(fine, lam[colour == c]) @ K).tocsr() for c in range(3)]
    t_t = _knots(fine[0], fine[-1], 100.0)
    t_g = _knots(p_lo, p_hi, prior.knot_spacing_angstrom)
    n_g = t_g.size - 4
    spacing = prior.knot_spacing_angstrom
    curvature = prior.correction_sigma * (2 * np.pi / prior.correction_scale.to_value(u.AA)) ** 2
    D = np.diff(np.eye(n_g), 2, axis=0)
    block = np.eye(n_g) / prior.correction_sigma**2 + D.T @ D / (curvature * spacing**2) ** 2
    n_t = t_t.size - 4
    precision = np.zeros((n_t + 3 * n_g + 3,) * 2)
    precision[:n_t, :n_t] = np.eye(n_t) * 1e-8
    for c in range(3):
        s = slice(n_t + c * n_g, n_t + (c + 1) * n_g)
        precision[s, s] = block
    precision[-3:, -3:] = np.eye(3) / prior.shift_sigma.to_value(u.AA) ** 2
    qmax = float(max(np.max(prior.sensor.qe_table(c)) for c in COLORS))
    return _Problem(prior, lam, colour, y, 1.0 / var, fine, M, _basis(t_t, fine),
                    _basis(t_g, fine), t_t, t_g, precision, qmax)


def _solve(prob: _Problem, iterations: int = 30):
    p = np.zeros(prob.n_t + 3 * prob.n_g + 3)
    # Start: the throughput from the counts over the prior's convolved QE.
    model, blocks = prob.model_and_jacobian(p)
    ratio = np.log(np.clip(prob.y, 1e-12, None) / np.clip(model, 1e-300, None))
    Bt = np.empty((prob.y.size, prob.n_t))
    for c, J in enumerate(blocks):
        sel = prob.colour == c
        Bt[sel] = J[:, :prob.n_t] / np.clip(model[sel], 1e-300, None)[:, None]
    good = prob.y > 0.05 * np.max(prob.y)
    p[:prob.n_t] = np.linalg.lstsq(Bt[good], ratio[good], rcond=None)[0]
    model, blocks = prob.model_and_jacobian(p)

    def objective(model, p):
        r = (prob.y - model) * np.sqrt(prob.w)
        return float(r @ r + p @ prob.precision @ p)

    cost, damping = objective(model, p), 1e-3
    for _ in range(iterations):
        A, b = prob.normal_equations(p, model, blocks)
        step = np.linalg.solve(A + damping * np.diag(np.diag(A)), b)
        trial = p + step
        m_trial, b_trial = prob.model_and_jacobian(trial)
        c_trial = objective(m_trial, trial)
        if c_trial < cost:
            converged = cost - c_trial < 1e-10 * cost
            p, model, blocks, cost = trial, m_trial, b_trial, c_trial
            damping = max(damping / 10.0, 1e-9)
            if converged:
                break
        else:
            damping *= 10.0
            if damping > 1e8:
                break
    info, _ = prob.normal_equations(p, model, blocks)
    resid = (prob.y - model) * np.sqrt(prob.w)
    chi2 = float(resid @ resid) / max(prob.y.size - prob.n_t - 3, 1)
    cov = np.linalg.inv(info) * max(chi2, 1.0)
    return p, cov, model, chi2


def _correlation_length(rows, cov, grid, inside) -> float:
    """The errors' correlation length (Å) over the measured range: the Gaussian
    ``exp(-d² / 2L²)`` with the integral over the lag of their mean correlation, as
    `~specutils_colorcal.characterize.response.correlation_length` for free splines."""
    step = float(np.median(np.diff(grid)))
    lengths = []
    for r in rows:
        sub = r[inside]
        C = sub @ cov @ sub.T
        sd = np.sqrt(np.clip(np.diag(C), 1e-300, None))
        corr = C / np.outer(sd, sd)
        mean = np.array([np.mean(np.diagonal(corr, k)) for k in range(sub.shape[0] // 2)])
        lengths.append(max(step * (1.0 + 2.0 * np.sum(mean[1:])), 0.0) / np.sqrt(2 * np.pi))
    return float(np.mean(lengths))


def refine_prior(samples, arc, prior: PriorRefinement, step, gain, rn, n_exp):
    """The refined curves on the prior's whole range: (grid, qe, qe_err, meta, extra)."""
    x, colour, counts, npix, complete, _ = samples
    lam = arc.wavelength(x).to_value(u.AA)
    disp = np.abs(arc.dispersion(x).value)
    var = (np.maximum(counts, 0.0) / gain + npix * ((rn / gain) ** 2 + 1.0 / 12.0)) / n_exp
    sel = complete
    lam, colour, y, var = lam[sel], colour[sel], (counts / disp)[sel], (var / disp**2)[sel]
    xs = np.arange(arc.n_pixels, dtype=float)
    lam_x, x_sorted = sorted_by_wavelength(arc.wavelength().value, xs)
    sigma_px = float(arc.lsf_fwhm.to_value(u.pix)) / FWHM_PER_SIGMA

    def lsf_sigma_aa(lam_aa):
        px = np.interp(lam_aa, lam_x, x_sorted)
        return sigma_px * np.abs(arc.dispersion(px).value)

    prob = _problem(lam, colour, y, var, lsf_sigma_aa, prior)
    p, cov, model, chi2 = _solve(prob)
    p_lo, p_hi = (float(v) for v in prior.sensor.wavelength_range.to_value(u.AA))
    first = np.ceil(p_lo / step) * step
    grid = np.arange(first, p_hi + 1e-9, step)
    curves = prob.curves(p, grid)
    qe = np.array([q * e for q, _, e in curves])
    Bg = _basis(prob.t_g, grid)
    n_t, n_g = prob.n_t, prob.n_g
    # d ln QE_c / d params, less the fraction-weighted mean over the channels: a factor
    # common to all channels (the throughput's) changes no colour ratio.
    rows = np.zeros((3, grid.size, p.size))
    for c, (q, dq, _) in enumerate(curves):
        rows[c][:, n_t + c * n_g + np.arange(n_g)] = Bg
        rows[c][:, n_t + 3 * n_g + c] = -dq / q
    frac = qe / qe.sum(axis=0)
    rows = rows - np.einsum("kn,knp->np", frac, rows)[None]
    var_ln = np.einsum("cnp,pq,cnq->cn", rows, cov, rows)
    qe_err2 = qe**2 * var_ln
    # The arc's wavelength error where it exceeds its smallest value (in the data).
    lo_d, hi_d = float(lam.min()), float(lam.max())
    inside = (grid >= lo_d) & (grid <= hi_d)
    x_grid = np.interp(grid, lam_x, x_sorted)
    arc_var = arc.wavelength_uncertainty(x_grid).value ** 2
    scale_var = float(np.min(arc_var[inside])) if inside.any() else 0.0
    dqe = np.gradient(qe, grid, axis=1)
    qe_err2 = qe_err2 + np.where(inside, dqe**2 * (arc_var - scale_var), 0.0)
    # the fractions' errors: d ln F_c is the gauge-fixed d ln QE_c exactly; plus the arc's
    dfrac = np.gradient(frac, grid, axis=1)
    frac_err = np.sqrt(frac**2 * var_ln + np.where(inside, dfrac**2 * arc_var, 0.0))
    peak = float(np.max(qe))
    splines = tuple(ColorSpline(t=prob.t_g, coef=p[n_t + c * n_g:n_t + (c + 1) * n_g],
                                cov=cov[n_t + c * n_g:n_t + (c + 1) * n_g,
                                        n_t + c * n_g:n_t + (c + 1) * n_g]) for c in range(3))
    shifts = p[n_t + 3 * n_g:]
    shift_err = np.sqrt(np.diag(cov)[n_t + 3 * n_g:])
    meta = {"prior": str(prior.sensor.name), "correction_sigma": prior.correction_sigma,
            "correction_scale_angstrom": float(prior.correction_scale.to_value(u.AA)),
            "correction_knot_spacing_angstrom": prior.knot_spacing_angstrom,
            "prior_shifts_angstrom": {c: [round(float(s), 4), round(float(e), 4)]
                                      for c, s, e in zip(COLORS, shifts, shift_err)},
            "refinement_reduced_chi2": round(chi2, 4),
            "measured_range": [f"{lo_d:.2f} Angstrom", f"{hi_d:.2f} Angstrom"],
            SCALE_ERR_KEY: f"{np.sqrt(scale_var):.6g} Angstrom"}
    meta[ERR_CORRELATION_KEY] = f"{_correlation_length(rows, cov, grid, inside):.6g} Angstrom"
    # the errors' long-range part (shifts, the regularised correction) as explicit modes
    meta[SMOOTH_MODES_KEY] = project_smooth(rows, cov, grid, np.sqrt(var_ln), COLORS,
                                            SMOOTH_DEGREE).to_meta()
    extra = {"problem": prob, "params": p, "cov": cov, "splines": splines, "peak": peak,
             "model": model, "chi2": chi2, "fraction_err": frac_err}
    return grid, qe / peak, np.sqrt(qe_err2) / peak, meta, extra


def refined_response(grid, qe, qe_err, meta, label):
    """The `SensorResponse` of a refinement."""
    return SensorResponse(grid * u.AA, dict(zip(COLORS, np.clip(qe, 1e-12, None))), name=label,
                          uncertainty=dict(zip(COLORS, qe_err)), meta=meta)


def refined_sampler(extra, grid, arc, sensor):
    """A function ``rng -> SensorResponse`` redrawing a refinement within its errors:
    the parameters from their joint normal distribution, the wavelength scale from the
    arc solution's coefficients (as `CharacterizationResult.sample_responses` does)."""
    prob, p, cov, peak = extra["problem"], extra["params"], extra["cov"], extra["peak"]
    x_of_lam = np.interp(grid, *sorted_by_wavelength(arc.wavelength().value,
                                                     np.arange(arc.n_pixels, dtype=float)))
    A = np.vander(x_of_lam - arc.ref_pixel, arc.degree + 1, increasing=True)
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    L = vecs * np.sqrt(np.clip(vals, 0.0, None))[None, :]

    def draw(rng):
        dcoef = rng.multivariate_normal(np.zeros(arc.degree + 1), arc.covariance)
        shifted = grid - A @ dcoef
        params = p + L @ rng.standard_normal(p.size)
        qe = np.array([q * e for q, _, e in prob.curves(params, shifted)]) / peak
        return SensorResponse(grid * u.AA, dict(zip(COLORS, np.clip(qe, 1e-12, None))),
                              name=f"{sensor.name} (redrawn)", meta=sensor.meta)

    return draw


def from_prior(samples, arc, refinement, step, gain, rn, n_exp, meta, label, ex):
    """A prior curve refined in place (`specutils_colorcal.characterize.refine`)."""
    x, colour, counts, npix, complete, n_masked = samples
    grid, qe, qe_err, rmeta, extra = refine_prior(samples, arc, refinement, step, gain, rn,
                                                  n_exp)
    sensor = refined_response(grid, qe, qe_err, {**meta, **rmeta}, label)
    F = qe / qe.sum(axis=0)
    disp = np.abs(arc.dispersion(x).value)
    y = counts / disp
    model = np.full(counts.size, np.nan)
    model[complete] = extra["model"]
    mcol = column_table(ex, x[complete], colour[complete], model[complete], arc,
                        np.zeros((3, ex.n_dispersion)))
    model_fractions = np.array([mcol[f"F_{c}"] for c in COLORS])
    meas = column_table(ex, x[complete], colour[complete], y[complete], arc, model_fractions)
    refinement_info = {k: rmeta[k] for k in ("prior", "prior_shifts_angstrom",
                                             "correction_sigma", "correction_scale_angstrom",
                                             "refinement_reduced_chi2")}
    smoothing = {"knot_spacing": refinement.knot_spacing_angstrom * u.AA,
                 "criterion": "prior refinement", "candidates": [], "scores": []}
    return CharacterizationResult(
        sensor=sensor, absolute=True, method="prior", arc_solution=arc,
        wavelength=grid * u.AA, fraction=F, fraction_uncertainty=extra["fraction_err"],
        smoothing=smoothing, measurements=meas, n_exposures=n_exp, n_masked=n_masked,
        refinement=refinement_info, _splines=extra["splines"],
        _sampler=refined_sampler(extra, grid, arc, sensor), _prior=refinement.sensor)
