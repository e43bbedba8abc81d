"""The forward model of a colour-calibration exposure and its least-squares fit.

Every colour sample k at position x along the dispersion (a column's summed red
pixels, say) has the expected count

    μ_k(x) = A(x) · γ_g(k) · W_k(x) · QE_c(k,x)(λ(x; θ))

where ``A(x)`` is the unknown lamp flux reaching position x (one free number per
position, *profiled out*), ``W_k`` the share of the cross-dispersion profile held
by the sample's pixels, ``γ`` optional group gains (the row-parity balance of a
narrow trace; the lamp drift between exposures in sequential-filter mode), and
``λ(x; θ) = B(x) θ`` the wavelength solution, linear in θ (`._models`).

The counts are fitted by weighted least squares with variances from the model
itself (shot noise ``μ/g`` plus read noise and ADC rounding), i.e. a Gaussian
approximation of the Poisson likelihood, iterated (IRLS). The per-position flux is
eliminated by variable projection: for fixed θ its best value is linear,
``Â = Σ a y / Σ a²`` in whitened units, and the residual left is the part of the data
orthogonal to the model vector - which, with two colours at a position, is just
their ratio. The Gauss-Newton Jacobian of the projected residual (Kaufman's form)
has, per sample, ``d_k = -Â (∂a_k - a_k (aᵀ∂a)/(aᵀa))``, so the normal matrix is a
sum over positions of small outer products: the fit costs O(n_positions).

Because the flux is free at every position, flux structure of any shape (lamp
spectrum, vignetting, dust) cannot bias λ; and every sample is at its true position
- no 2x2 super-pixel is ever formed. The same matrices evaluated on noise-free
counts give the Fisher information, hence the Cramér-Rao bound of this model
(`fisher_information`).

Written by hand: no library fits a per-position-profiled colour-ratio model; the
linear algebra is numpy's and the interpolation of the sensor curves is scipy's.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._models import design_matrix, free_parameters, with_parameters
from .exceptions import CalibrationError, ConvergenceError

__all__ = ["ForwardData", "ForwardFit", "fit_forward", "fisher_information"]


@dataclasses.dataclass(frozen=True)
class ForwardData:
    """Colour samples prepared for the forward fit (all arrays shape (K, n) but ``x``).

    Attributes
    ----------
    x : numpy.ndarray, shape (n,)
        Position of each column (pixel index along the dispersion).
    counts : numpy.ndarray
        Summed ADU of sample slot k at column x; NaN where there is none.
    read_var : numpy.ndarray
        Additive variance (ADU²) of each sample: pixels x (RN²/g² + 1/12).
    weight : numpy.ndarray
        Profile share ``W`` of each sample (1 when all its pixels are used).
    color_index : numpy.ndarray of int
        Index into ``colors`` of each sample's colour.
    group : numpy.ndarray of int
        Gain group of each sample (0 .. n_groups-1).
    gain : float
        Electrons per ADU.
    colors : tuple of str
        Sensor columns the colour indices refer to.
    n_groups : int
    """

    x: np.ndarray
    counts: np.ndarray
    read_var: np.ndarray
    weight: np.ndarray
    color_index: np.ndarray
    group: np.ndarray
    gain: float
    colors: tuple
    n_groups: int = 1

    @property
    def valid(self) -> np.ndarray:
        """Samples that enter the fit."""
        return np.isfinite(self.counts) & (self.weight > 0)


@dataclasses.dataclass(frozen=True)
class ForwardFit:
    """Result of `fit_forward`.

    Attributes
    ----------
    model : astropy model
        Fitted λ(x) (pixel -> Å).
    covariance : numpy.ndarray
        Covariance of the model's free parameters (group gains marginalised).
    log_gain : numpy.ndarray
        Fitted log group gains (group 0 fixed at 0).
    log_gain_sigma : numpy.ndarray
        Their 1-sigma uncertainties (0 for group 0 and for fixed gains).
    flux : numpy.ndarray, shape (n,)
        Profiled flux per column, in ADU per unit QE.
    chi2, dof : float, int
    iterations : int
    converged : bool
    local_wavelength, local_sigma : numpy.ndarray, shape (n,)
        Per-column wavelength estimates from that column alone and their sigma (Å).
    model_counts : numpy.ndarray, shape (K, n)
    normalized_residual : numpy.ndarray, shape (K, n)
    """

    model: object
    covariance: np.ndarray
    log_gain: np.ndarray
    log_gain_sigma: np.ndarray
    flux: np.ndarray
    chi2: float
    dof: int
    iterations: int
    converged: bool
    local_wavelength: np.ndarray
    local_sigma: np.ndarray
    model_counts: np.ndarray
    normalized_residual: np.ndarray


def _gather(table, index):
    """table (C, n), index (K, n) -> (K, n) with table[index[k, x], x]."""
    return np.take_along_axis(table, index, axis=0)


class _Evaluator:
    """Projected residuals and Jacobian pieces of the forward model at given parameters."""

    def __init__(self, data: ForwardData, sensor, valid):
        self.data = data
        self.sensor = sensor
        self.valid = valid
        self.y_counts = np.where(valid, data.counts, 0.0)

    def shapes(self, lam, log_gain):
        qe, dqe = self.sensor.evaluate_angstrom(lam, self.data.colors)
        if not (np.all(np.isfinite(qe)) and np.all(np.isfinite(dqe))):
            raise CalibrationError(
                "the wavelength solution moved outside the sensor table "
                f"({self.sensor.wavelength_range[0]:.1f} - {self.sensor.wavelength_range[1]:.1f})"
            )
        gamma = np.exp(log_gain)[self.data.group]
        w = np.where(self.valid, self.data.weight * gamma, 0.0)
        m = w * _gather(qe, self.data.color_index)
        dm = w * _gather(dqe, self.data.color_index)
        return m, dm

    def variance(self, m, flux):
        mu = np.maximum(flux[None, :] * m, 0.0)
        return mu / self.data.gain + self.data.read_var

    def project(self, m, dm, var):
        """Whitened residuals r, dλ-derivatives d, group-derivatives e, flux, weights."""
        with np.errstate(divide="ignore", invalid="ignore"):  # excluded samples: var 0
            s = np.where(self.valid, 1.0 / np.sqrt(var), 0.0)
        a = m * s
        da = dm * s
        y = self.y_counts * s
        aa = np.sum(a * a, axis=0)
        ok = aa > 0
        aa_safe = np.where(ok, aa, 1.0)
        flux = np.where(ok, np.sum(a * y, axis=0) / aa_safe, 0.0)
        r = y - flux[None, :] * a
        ada = np.sum(a * da, axis=0)
        d = -flux[None, :] * (da - a * (ada / aa_safe)[None, :])
        return r, d, a, aa_safe, flux

    def group_derivatives(self, a, aa, flux):
        data = self.data
        e = np.zeros((data.n_groups - 1,) + a.shape)
        for g in range(1, data.n_groups):
            in_g = data.group == g
            s_g = np.sum(np.where(in_g, a * a, 0.0), axis=0)
            e[g - 1] = -flux[None, :] * (np.where(in_g, a, 0.0) - a * (s_g / aa)[None, :])
        return e


def _normal_equations(B, r, d, e):
    """JᵀJ and Jᵀr for the parameters (θ, log gains)."""
    wd = np.sum(d * d, axis=0)
    jtj_tt = (B * wd[:, None]).T @ B
    jtr_t = B.T @ np.sum(d * r, axis=0)
    ng = e.shape[0]
    if ng == 0:
        return jtj_tt, jtr_t
    p = B.shape[1]
    jtj = np.zeros((p + ng, p + ng))
    jtj[:p, :p] = jtj_tt
    de = np.sum(d[None] * e, axis=1)  # (ng, n)
    jtj[:p, p:] = B.T @ de.T
    jtj[p:, :p] = jtj[:p, p:].T
    jtj[p:, p:] = np.einsum("gkn,hkn->gh", e, e)
    jtr = np.concatenate([jtr_t, np.einsum("gkn,kn->g", e, r)])
    return jtj, jtr


def _check_information(jtj, what="the wavelength solution"):
    diag = np.diag(jtj)
    if not np.all(np.isfinite(jtj)) or np.any(diag <= 0):
        raise CalibrationError(
            f"the data carry no information on {what}: the colour fractions of the "
            "sensor do not change with wavelength over the reference range, or no "
            "position has two usable colours"
        )
    scale = 1.0 / np.sqrt(diag)
    cond = np.linalg.cond(jtj * scale[:, None] * scale[None, :])
    if not np.isfinite(cond) or cond > 1e13:
        raise CalibrationError(
            f"{what} is not determined by the data (normal matrix condition {cond:.2g}); "
            "lower the degree or use a sensor whose colour fractions change over the range"
        )


def _check_convergence(lam, reference_wavelength, search_range: float, iterations: int,
                       converged: bool, *, advice: str, what: str = "the wavelength fit"):
    """Raise `ConvergenceError` for a fit stuck at the search range's edge or unconverged."""
    if reference_wavelength is not None and np.max(
            np.abs(lam - reference_wavelength)) > 0.95 * search_range:
        raise ConvergenceError(
            f"{what} did not converge: after {iterations} iterations the solution sits at "
            f"the edge of the search range (±{search_range:g} Angstrom around the "
            "reference); widen search_range or give a closer reference")
    if not converged:
        raise ConvergenceError(f"{what} did not converge after {iterations} iterations; "
                               f"{advice}")


def fit_forward(data: ForwardData, sensor, model0, *, fit_groups: bool = False,
                reference_wavelength=None, search_range: float = 50.0,
                max_iterations: int = 50, tolerance: float = 1e-7) -> ForwardFit:
    """Fit λ(x) (and optionally the group gains) to the colour samples.

    Parameters
    ----------
    data : ForwardData
    sensor : `~specutils_colorcal.SensorResponse`
    model0 : astropy model
        Starting solution (its parameters are the first guess).
    fit_groups : bool
        Fit the gains of groups 1.. (group 0 is the reference).
    reference_wavelength : numpy.ndarray, optional
        Reference λ at ``data.x`` (Å); the solution must stay within
        ``search_range`` Å of it.
    search_range : float
        Å.
    max_iterations : int
    tolerance : float
        Convergence when no pixel's wavelength moves by more than this (Å).
    """
    valid = data.valid
    per_col = valid.sum(axis=0)
    valid = valid & (per_col >= 2)[None, :]
    if not np.any(valid):
        raise CalibrationError("no position along the dispersion has two usable colour samples")
    ev = _Evaluator(data, sensor, valid)
    B = design_matrix(model0, data.x)
    theta = free_parameters(model0)
    p = theta.size
    ng = data.n_groups - 1 if fit_groups else 0
    log_gain = np.zeros(data.n_groups)
    lam = B @ theta
    m, dm = ev.shapes(lam, log_gain)
    # First flux guess from data-based variances.
    _, _, _, _, flux = ev.project(m, dm, np.maximum(data.counts, 1.0) / data.gain
                                  + data.read_var)
    mu = 1e-3
    converged = False
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        var = ev.variance(m, flux)
        r, d, a, aa, flux_new = ev.project(m, dm, var)
        e = ev.group_derivatives(a, aa, flux_new) if ng else np.zeros((0,) + r.shape)
        chi2 = float(np.sum(r * r))
        jtj, jtr = _normal_equations(B, r, d, e)
        if iterations == 1:
            _check_information(jtj[:p, :p])
        accepted = False
        try:
            gn_step = -np.linalg.solve(jtj, jtr)
            gn_move = float(np.max(np.abs(B @ gn_step[:p])))
        except np.linalg.LinAlgError:
            gn_move = np.inf
        for _ in range(30):
            damped = jtj + mu * np.diag(np.diag(jtj))
            try:
                step = -np.linalg.solve(damped, jtr)
            except np.linalg.LinAlgError:
                mu *= 10.0
                continue
            theta_try = theta + step[:p]
            log_gain_try = log_gain.copy()
            if ng:
                log_gain_try[1:] += step[p:]
            lam_try = B @ theta_try
            if reference_wavelength is not None and np.max(
                    np.abs(lam_try - reference_wavelength)) > search_range:
                mu *= 10.0
                continue
            try:
                m_try, dm_try = ev.shapes(lam_try, log_gain_try)
            except CalibrationError:
                mu *= 10.0
                continue
            r_try, *_ = ev.project(m_try, dm_try, var)
            chi2_try = float(np.sum(r_try * r_try))
            if chi2_try <= chi2 * (1 + 1e-12):
                accepted = True
                break
            mu *= 10.0
        if not accepted:
            # No step lowers chi-square: at the minimum if the full Gauss-Newton step
            # is negligible (noise-free data end here), otherwise stuck.
            converged = gn_move < 10 * tolerance
            break
        moved = float(np.max(np.abs(lam_try - lam)))
        theta, log_gain, lam, m, dm = theta_try, log_gain_try, lam_try, m_try, dm_try
        flux = flux_new
        # A tiny step counts as convergence only if it was not forced tiny by damping,
        # or if even the undamped Gauss-Newton step is negligible (at the minimum).
        if moved < tolerance and (mu <= 1e-2 or gn_move < 10 * tolerance):
            converged = True
            break
        mu = max(mu / 10.0, 1e-12)
    _check_convergence(lam, reference_wavelength, search_range, iterations, converged,
                       advice="try a lower degree or a closer reference")
    # Final quantities at the solution.
    var = ev.variance(m, flux)
    r, d, a, aa, flux = ev.project(m, dm, var)
    e = ev.group_derivatives(a, aa, flux) if ng else np.zeros((0,) + r.shape)
    jtj, _ = _normal_equations(B, r, d, e)
    cov_full = np.linalg.inv(jtj)
    cov = cov_full[:p, :p]
    log_gain_sigma = np.zeros(data.n_groups)
    if ng:
        log_gain_sigma[1:] = np.sqrt(np.diag(cov_full)[p:])
    chi2 = float(np.sum(r * r))
    n_used = int(valid.sum())
    n_cols = int(np.sum(valid.any(axis=0)))
    dof = max(n_used - n_cols - p - ng, 1)
    info = np.sum(d * d, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        local = lam - np.sum(d * r, axis=0) / info
        local_sigma = 1.0 / np.sqrt(info)
    cols = valid.any(axis=0)
    local = np.where(cols, local, np.nan)
    local_sigma = np.where(cols, local_sigma, np.nan)
    model_counts = np.where(valid, flux[None, :] * m, np.nan)
    norm_res = np.where(valid, r, np.nan)
    return ForwardFit(model=with_parameters(model0, theta), covariance=cov,
                      log_gain=log_gain, log_gain_sigma=log_gain_sigma, flux=flux, chi2=chi2,
                      dof=dof, iterations=iterations, converged=True,
                      local_wavelength=local, local_sigma=local_sigma,
                      model_counts=model_counts, normalized_residual=norm_res)


def fisher_information(data: ForwardData, sensor, model, *, fit_groups: bool = False,
                       log_gain=None) -> np.ndarray:
    """Fisher information of (θ, log gains) for noise-free ``data`` at ``model``.

    ``data.counts`` must hold the *expected* counts. Returns the information matrix of
    the free parameters (group gains included when ``fit_groups``); its inverse is the
    Cramér-Rao bound of the forward model with the per-position flux as a nuisance.
    """
    valid = data.valid & (data.valid.sum(axis=0) >= 2)[None, :]
    ev = _Evaluator(data, sensor, valid)
    B = design_matrix(model, data.x)
    lam = B @ free_parameters(model)
    lg = np.zeros(data.n_groups) if log_gain is None else np.asarray(log_gain, dtype=float)
    m, dm = ev.shapes(lam, lg)
    _, _, _, _, flux = ev.project(m, dm, np.maximum(data.counts, 1e-9) / data.gain
                                  + data.read_var)
    var = ev.variance(m, flux)
    r, d, a, aa, flux = ev.project(m, dm, var)
    ng = data.n_groups - 1 if fit_groups else 0
    e = ev.group_derivatives(a, aa, flux) if ng else np.zeros((0,) + r.shape)
    jtj, _ = _normal_equations(B, r, d, e)
    return jtj
