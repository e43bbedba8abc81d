"""The forward model with the lamp flux modelled smoothly along the dispersion.

`specutils_colorcal.forward_model` leaves the flux free at every position: robust to
flux structure of any shape, but each position then only tells the ratio of the two
colours it holds (a Bayer column has red and green, the next green and blue). Here the
flux is ``A(x) = exp(Σ_j β_j S_j(x))``, a cubic B-spline in log flux with knots every
``knot_spacing`` pixels, fitted jointly with λ(x) (and the optional group gains), so
that neighbouring columns also compare red with blue. For a continuum lamp, whose
spectrum seen through a spectrograph is smooth on the scale of a few pixels, this
lowers the Cramér-Rao bound of the zero point by about 30 % for the kai11002-like
sensor. It must not be used where the flux has structure narrower than the knot
spacing (absorption lines of the sky or the Sun, a line lamp): that structure would be
read as colour. The likelihood, weights and convergence rules are those of
`~specutils_colorcal.forward_model.fit_forward`.

Written by hand on numpy and scipy.sparse (the B-spline basis is scipy's).
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.interpolate import BSpline
from scipy.linalg import solveh_banded

from ._models import design_matrix, free_parameters, with_parameters
from .exceptions import CalibrationError
from .forward_model import (ForwardData, ForwardFit, _check_convergence, _check_information,
                            _Evaluator)

__all__ = ["flux_basis", "fit_smooth_flux", "fisher_information_smooth"]


def flux_basis(x, knot_spacing: float) -> sparse.csr_matrix:
    """Cubic B-spline basis over the positions ``x`` with knots every ``knot_spacing``."""
    x = np.asarray(x, dtype=float)
    lo, hi = float(x.min()), float(x.max())
    if not knot_spacing > 0:
        raise ValueError(f"knot_spacing must be > 0 pixels, got {knot_spacing!r}")
    n_interior = max(int(np.floor((hi - lo) / knot_spacing)) - 1, 0)
    interior = np.linspace(lo, hi, n_interior + 2)[1:-1]
    knots = np.concatenate([[lo] * 4, interior, [hi] * 4])
    return BSpline.design_matrix(np.clip(x, lo, hi), knots, 3).tocsr()


class _SmoothModel:
    """Counts, whitened residuals and normal equations for (θ, β, log gains)."""

    def __init__(self, data: ForwardData, sensor, B, S, fit_groups: bool):
        valid = data.valid & (data.valid.sum(axis=0) >= 1)[None, :]
        if not np.any(valid):
            raise CalibrationError("no usable colour sample along the dispersion")
        self.data, self.B, self.S = data, B, S
        self.ev = _Evaluator(data, sensor, valid)
        self.valid = valid
        self.counts = np.where(valid, data.counts, 0.0)
        self.p, self.nb = B.shape[1], S.shape[1]
        self.ng = data.n_groups - 1 if fit_groups else 0

    def split(self, params):
        p, nb = self.p, self.nb
        log_gain = np.zeros(self.data.n_groups)
        if self.ng:
            log_gain[1:] = params[p + nb:]
        return params[:p], params[p:p + nb], log_gain

    def expected(self, params):
        theta, beta, log_gain = self.split(params)
        lam = self.B @ theta
        m, dm = self.ev.shapes(lam, log_gain)
        flux = np.exp(self.S @ beta)
        return lam, flux, m, dm

    def variance(self, flux, m):
        return self.ev.variance(m, flux)

    def residuals(self, flux, m, var):
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(self.valid, 1.0 / np.sqrt(var), 0.0)
        return (self.counts - flux[None, :] * m) * s, s

    def normal_equations(self, flux, m, dm, r, s):
        """The normal equations in blocks: dense (θ, log gains) and banded (β).

        Returns ``(dense, cross, banded, g_dense, g_flux, d_lam)`` where ``banded`` is
        the flux-flux block in the upper banded storage of `scipy.linalg.solveh_banded`.
        """
        mu = flux[None, :] * m
        d_lam = s * flux[None, :] * dm          # whitened dμ/dλ per sample
        d_flux = s * mu                          # whitened dμ/dlog A per sample
        B, S = self.B, self.S
        cols = [d_lam[..., None] * B[None, :, :]]  # (K, n, p): dμ/dθ, whitened
        if self.ng:
            groups = self.data.group
            cols.append(np.stack([np.where(groups == g, d_flux, 0.0)
                                  for g in range(1, self.ng + 1)], axis=-1))
        jd = np.concatenate(cols, axis=-1)      # (K, n, p + ng)
        dense = np.einsum("kni,knj->ij", jd, jd)
        g_dense = np.einsum("kni,kn->i", jd, r)
        cross = np.asarray((S.T @ np.einsum("kni,kn->ni", jd, d_flux)).T)
        bb = (S.T @ sparse.diags(np.sum(d_flux * d_flux, axis=0)) @ S).tocsr()
        banded = np.zeros((4, S.shape[1]))
        for k in range(4):
            banded[3 - k, k:] = bb.diagonal(k)
        g_flux = S.T @ np.sum(d_flux * r, axis=0)
        return dense, cross, banded, g_dense, g_flux, d_lam


def _schur_solve(dense, cross, banded, g_dense, g_flux, damping: float = 0.0):
    """Solve the damped block system; returns (step dense, step flux, Schur matrix).

    The flux block is banded (cubic B-splines overlap 4 knots), so it is eliminated
    with a banded Cholesky solve; only the small (θ, gains) system is dense. This
    keeps every solve O(n) and free of multithreaded BLAS, which on a busy machine
    can make a 250 x 250 dense solve a hundred times slower.
    """
    dense_d = dense + damping * np.diag(np.diag(dense))
    banded_d = banded.copy()
    banded_d[3] *= 1.0 + damping
    rhs = np.column_stack([cross.T, g_flux])
    sol = solveh_banded(banded_d, rhs)
    schur = dense_d - cross @ sol[:, :-1]
    step_dense = np.linalg.solve(schur, g_dense - cross @ sol[:, -1])
    step_flux = sol[:, -1] - sol[:, :-1] @ step_dense
    return step_dense, step_flux, schur


def _initial_parameters(model: _SmoothModel, theta0):
    lam = model.B @ theta0
    m, _ = model.ev.shapes(lam, np.zeros(model.data.n_groups))
    with np.errstate(divide="ignore", invalid="ignore"):
        column = model.counts.sum(axis=0) / np.where(model.valid, m, 0.0).sum(axis=0)
    ok = np.isfinite(column) & (column > 0)
    if not ok.any():
        raise CalibrationError("the frame holds no positive signal along the trace")
    log_flux = np.log(np.where(ok, column, np.nanmedian(column[ok])))
    S = model.S
    # Least squares of log flux on the spline basis (a small regularisation keeps
    # knots without data determined).
    sts = (S.T @ S).tocsr()
    banded = np.zeros((4, S.shape[1]))
    for k in range(4):
        banded[3 - k, k:] = sts.diagonal(k)
    banded[3] += 1e-9
    beta0 = solveh_banded(banded, S.T @ log_flux)
    params = np.concatenate([theta0, beta0, np.zeros(model.ng)])
    return params


def fit_smooth_flux(data: ForwardData, sensor, model0, *, knot_spacing: float = 16.0,
                    fit_groups: bool = False, reference_wavelength=None,
                    search_range: float = 50.0, max_iterations: int = 60,
                    tolerance: float = 1e-7) -> ForwardFit:
    """Fit λ(x), a smooth log flux and optionally the group gains to the colour samples.

    Parameters and result are those of `~specutils_colorcal.forward_model.fit_forward`;
    ``knot_spacing`` is the distance in pixels between the flux spline's knots.
    """
    B = design_matrix(model0, data.x)
    S = flux_basis(data.x, knot_spacing)
    model = _SmoothModel(data, sensor, B, S, fit_groups)
    p = model.p
    params = _initial_parameters(model, free_parameters(model0))
    lam, flux, m, dm = model.expected(params)
    mu_damp, converged, iterations = 1e-3, False, 0
    nb = model.nb

    def full_step(step_dense, step_flux):
        return np.concatenate([step_dense[:p], step_flux, step_dense[p:]])

    for iterations in range(1, max_iterations + 1):
        var = model.variance(flux, m)
        r, s = model.residuals(flux, m, var)
        chi2 = float(np.sum(r * r))
        blocks = model.normal_equations(flux, m, dm, r, s)
        if iterations == 1:
            _check_information(blocks[0][:p, :p])
        try:
            gn = _schur_solve(*blocks[:5])
            gn_move = float(np.max(np.abs(B @ gn[0][:p])))
        except np.linalg.LinAlgError:
            gn_move = np.inf
        accepted = False
        for _ in range(30):
            try:  # r = n - μ, so dr/dp = -J and the step solves (JᵀJ) δ = Jᵀr
                step_dense, step_flux, _ = _schur_solve(*blocks[:5], damping=mu_damp)
            except np.linalg.LinAlgError:
                mu_damp *= 10.0
                continue
            trial = params + full_step(step_dense, step_flux)
            try:
                lam_t, flux_t, m_t, dm_t = model.expected(trial)
            except CalibrationError:
                mu_damp *= 10.0
                continue
            if reference_wavelength is not None and np.max(
                    np.abs(lam_t - reference_wavelength)) > search_range:
                mu_damp *= 10.0
                continue
            r_t, _ = model.residuals(flux_t, m_t, var)
            if float(np.sum(r_t * r_t)) <= chi2 * (1 + 1e-12):
                accepted = True
                break
            mu_damp *= 10.0
        if not accepted:
            converged = gn_move < 10 * tolerance
            break
        moved = float(np.max(np.abs(lam_t - lam)))
        params, lam, flux, m, dm = trial, lam_t, flux_t, m_t, dm_t
        if moved < tolerance and (mu_damp <= 1e-2 or gn_move < 10 * tolerance):
            converged = True
            break
        mu_damp = max(mu_damp / 10.0, 1e-12)
    _check_convergence(lam, reference_wavelength, search_range, iterations, converged,
                       what="the wavelength fit (smooth flux)",
                       advice="try flux='per-position', a lower degree or a closer reference")
    var = model.variance(flux, m)
    r, s = model.residuals(flux, m, var)
    blocks = model.normal_equations(flux, m, dm, r, s)
    d_lam = blocks[5]
    cov_dense = np.linalg.inv(_schur_solve(*blocks[:5])[2])
    theta, _, log_gain = model.split(params)
    log_gain_sigma = np.zeros(data.n_groups)
    if model.ng:
        log_gain_sigma[1:] = np.sqrt(np.diag(cov_dense)[p:])
    n_used = int(model.valid.sum())
    dof = max(n_used - p - nb - model.ng, 1)
    info = np.sum(d_lam * d_lam, axis=0)
    cols = model.valid.any(axis=0) & (info > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        local = np.where(cols, lam + np.sum(d_lam * r, axis=0) / info, np.nan)
        local_sigma = np.where(cols, 1.0 / np.sqrt(info), np.nan)
    return ForwardFit(model=with_parameters(model0, theta), covariance=cov_dense[:p, :p],
                      log_gain=log_gain, log_gain_sigma=log_gain_sigma, flux=flux,
                      chi2=float(np.sum(r * r)), dof=dof, iterations=iterations,
                      converged=True, local_wavelength=local, local_sigma=local_sigma,
                      model_counts=np.where(model.valid, flux[None, :] * m, np.nan),
                      normalized_residual=np.where(model.valid, r, np.nan))


def fisher_information_smooth(data: ForwardData, sensor, model, *, knot_spacing: float = 16.0,
                              fit_groups: bool = False) -> np.ndarray:
    """Fisher information of (θ, log gains) for noise-free ``data`` at ``model``, with
    the smooth flux marginalised (its Schur complement).

    The flux spline is first fitted to the expected counts at the given λ(x).
    """
    B = design_matrix(model, data.x)
    S = flux_basis(data.x, knot_spacing)
    sm = _SmoothModel(data, sensor, B, S, fit_groups)
    params = _initial_parameters(sm, free_parameters(model))
    lam, flux, m, dm = sm.expected(params)
    var = sm.variance(flux, m)
    r, s = sm.residuals(flux, m, var)
    blocks = sm.normal_equations(flux, m, dm, r, s)
    return _schur_solve(*blocks[:5])[2]
