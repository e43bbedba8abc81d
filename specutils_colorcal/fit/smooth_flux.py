"""The forward model with the lamp flux modelled smoothly along the dispersion.

`specutils_colorcal.fit.forward` leaves the flux free at every column: robust to flux
structure of any shape, but each column then only tells the ratio of the colours it
holds (a Bayer column has red and green, the next green and blue). Here the flux is
``A(x) = exp(Σ_j β_j S_j(x))``, a cubic B-spline in log flux with knots every
``knot_spacing`` pixels (one spline per exposure of a stack), fitted jointly with λ(x)
and the nuisances, so that neighbouring columns also compare red with blue. For a
continuum lamp, whose spectrum seen through a spectrograph is smooth on the scale of a
few pixels, this lowers the Cramér-Rao bound of the zero point by about 30 % for the
kai11002-like sensor. It must not be used where the flux has structure narrower than
the knot spacing (absorption lines of the sky or the Sun, a line lamp): that structure
would be read as colour. The likelihood, weights and the driver
(`specutils_colorcal.fit.lm`) are those of the per-column fit.

Written by hand on numpy and scipy.sparse (the B-spline basis is scipy's).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import sparse
from scipy.linalg import solveh_banded

from ..exceptions import CalibrationError
from .lm import check_information, run_fit
from .models import design_matrix, free_parameters
from .result import FitResult, assemble_result
from .samples import Samples
from .terms import SampleModel, default_terms

__all__ = ["flux_basis", "fit_smooth_flux", "fisher_information_smooth",
           "SmoothFluxProblem"]


def _basis(x, knot_spacing: float):
    from scipy.interpolate import BSpline

    lo, hi = float(x.min()), float(x.max())
    n_interior = max(int(np.floor((hi - lo) / knot_spacing)) - 1, 0)
    interior = np.linspace(lo, hi, n_interior + 2)[1:-1]
    knots = np.concatenate([[lo] * 4, interior, [hi] * 4])
    return BSpline.design_matrix(np.clip(x, lo, hi), knots, 3).tocsr()


def flux_basis(x, knot_spacing: float, segment=None) -> sparse.csr_matrix:
    """Cubic B-spline basis over the positions ``x`` with knots every ``knot_spacing``.

    With ``segment`` (one exposure index per column, the columns of each exposure
    contiguous) the basis is block-diagonal: one spline per exposure.
    """
    x = np.asarray(x, dtype=float)
    if not knot_spacing > 0:
        raise ValueError(f"knot_spacing must be > 0 pixels, got {knot_spacing!r}")
    if segment is None or np.max(segment) == 0:
        return _basis(x, knot_spacing)
    blocks = [_basis(x[segment == s], knot_spacing) for s in range(int(np.max(segment)) + 1)]
    order = np.argsort(segment, kind="stable")
    if not np.array_equal(order, np.arange(x.size)):
        raise ValueError("the columns of each exposure must be contiguous")
    return sparse.block_diag(blocks, format="csr")


def _banded(matrix: sparse.spmatrix) -> np.ndarray:
    """Upper banded storage (bandwidth 3) of a symmetric sparse matrix."""
    out = np.zeros((4, matrix.shape[0]))
    for k in range(4):
        out[3 - k, k:] = matrix.diagonal(k)
    return out


def _schur_solve(dense, cross, banded, g_dense, g_flux, damping: float = 0.0):
    """Solve the damped block system; returns (step dense, step flux, Schur matrix).

    The flux block is banded (cubic B-splines overlap 4 knots), so it is eliminated
    with a banded Cholesky solve; only the small (θ, nuisances) system is dense. This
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


@dataclasses.dataclass
class _Linearisation:
    problem: SmoothFluxProblem
    var: np.ndarray
    blocks: tuple
    chi2: float

    def step(self, damping: float) -> np.ndarray:
        # r = n - μ, so dr/dp = -J and the step solves (JᵀJ) δ = Jᵀr
        step_dense, step_flux, _ = _schur_solve(*self.blocks[:5], damping=damping)
        return self.problem.full_step(step_dense, step_flux)

    def trial_chi2(self, params) -> float:
        return self.problem.chi2(params, self.var)


class SmoothFluxProblem:
    """Residuals and normal equations for (θ, β, ν) with a smooth log flux."""

    def __init__(self, samples: Samples, sensor, model0, terms=(), *,
                 knot_spacing: float = 16.0) -> None:
        valid = samples.valid & (samples.valid.sum(axis=0) >= 1)[None, :]
        if not np.any(valid):
            raise CalibrationError("no usable colour sample along the dispersion")
        self.samples, self.valid, self.model0 = samples, valid, model0
        self.B = design_matrix(model0, samples.x)
        self.S = flux_basis(samples.x, knot_spacing, samples.segment)
        self.sample_model = SampleModel(samples, sensor, valid, terms)
        self.counts = np.where(valid, samples.counts, 0.0)
        self.p, self.nb = self.B.shape[1], self.S.shape[1]
        self.n_nu = self.sample_model.n_params

    # ------------------------------------------------------------- parameters
    def split(self, params):
        p, nb = self.p, self.nb
        return params[:p], params[p:p + nb], params[p + nb:]

    def full_step(self, step_dense, step_flux):
        return np.concatenate([step_dense[:self.p], step_flux, step_dense[self.p:]])

    def wavelength(self, params) -> np.ndarray:
        return self.B @ params[: self.p]

    def initial_parameters(self, theta0=None) -> np.ndarray:
        theta0 = free_parameters(self.model0) if theta0 is None else theta0
        nu0 = self.sample_model.initial
        shapes = self.sample_model.shapes(self.B @ theta0, nu0)
        with np.errstate(divide="ignore", invalid="ignore"):
            column = (self.counts - shapes.offset).sum(axis=0) / shapes.m.sum(axis=0)
        ok = np.isfinite(column) & (column > 0)
        if not ok.any():
            raise CalibrationError("the frame holds no positive signal along the trace")
        log_flux = np.log(np.where(ok, column, np.nanmedian(column[ok])))
        S = self.S
        # Least squares of log flux on the spline basis (a small regularisation keeps
        # knots without data determined).
        banded = _banded((S.T @ S).tocsr())
        banded[3] += 1e-9
        beta0 = solveh_banded(banded, S.T @ log_flux)
        return np.concatenate([theta0, beta0, nu0])

    # ------------------------------------------------------------- the model
    def expected(self, params):
        theta, beta, nu = self.split(params)
        shapes = self.sample_model.shapes(self.B @ theta, nu)
        return np.exp(self.S @ beta), shapes

    def variance(self, flux, shapes) -> np.ndarray:
        mu = np.maximum(flux[None, :] * shapes.m + shapes.offset, 0.0)
        return mu / self.samples.gain + self.samples.read_var

    def residuals(self, flux, shapes, var):
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(self.valid, 1.0 / np.sqrt(var), 0.0)
        return (self.counts - flux[None, :] * shapes.m - shapes.offset) * s, s

    def chi2(self, params, var) -> float:
        flux, shapes = self.expected(params)
        r, _ = self.residuals(flux, shapes, var)
        return float(np.sum(r * r)) + self.sample_model.prior_chi2(self.split(params)[2])

    def normal_equations(self, params, flux, shapes, r, s):
        """The normal equations in blocks: dense (θ, ν) and banded (β).

        Returns ``(dense, cross, banded, g_dense, g_flux, d_lam)`` where ``banded`` is
        the flux-flux block in the upper banded storage of `scipy.linalg.solveh_banded`.
        """
        mu = flux[None, :] * shapes.m
        d_lam = s * flux[None, :] * shapes.dm      # whitened dμ/dλ per sample
        d_flux = s * mu                             # whitened dμ/dlog A per sample
        B, S = self.B, self.S
        cols = [d_lam[..., None] * B[None, :, :]]   # (K, n, p): dμ/dθ, whitened
        if self.n_nu:
            jn = flux[None, None, :] * shapes.dm_nu
            if shapes.doffset_nu is not None:
                jn = jn + shapes.doffset_nu
            jn = s[None] * jn
            cols.append(np.moveaxis(jn, 0, -1))
        jd = np.concatenate(cols, axis=-1)         # (K, n, p + n_nu)
        dense = np.einsum("kni,knj->ij", jd, jd)
        g_dense = np.einsum("kni,kn->i", jd, r)
        if self.n_nu:
            sm = self.sample_model
            nu = self.split(params)[2]
            dense[self.p:, self.p:] += np.diag(sm.prior_weight)
            g_dense[self.p:] -= sm.prior_gradient(nu)
        cross = np.asarray((S.T @ np.einsum("kni,kn->ni", jd, d_flux)).T)
        banded = _banded((S.T @ sparse.diags(np.sum(d_flux * d_flux, axis=0)) @ S).tocsr())
        g_flux = S.T @ np.sum(d_flux * r, axis=0)
        return dense, cross, banded, g_dense, g_flux, d_lam

    def blocks_at(self, params, var=None):
        flux, shapes = self.expected(params)
        var = self.variance(flux, shapes) if var is None else var
        r, s = self.residuals(flux, shapes, var)
        return flux, shapes, var, r, self.normal_equations(params, flux, shapes, r, s)

    # ------------------------------------------------------------- the driver's hooks
    def linearise(self, params) -> _Linearisation:
        flux, shapes, var, r, blocks = self.blocks_at(params)
        chi2 = float(np.sum(r * r)) + self.sample_model.prior_chi2(self.split(params)[2])
        return _Linearisation(self, var, blocks, chi2)

    def advance(self, lin) -> None:
        """Nothing to carry: the flux is a parameter."""

    def check_first(self, lin) -> None:
        check_information(lin.blocks[0][:self.p, :self.p])

    # ------------------------------------------------------------- results
    def result(self, params, iterations: int) -> FitResult:
        flux, shapes, var, r, blocks = self.blocks_at(params)
        dense, cross, banded, _, _, d_lam = blocks
        schur = _schur_solve(*blocks[:5])[2]
        cov_dense = np.linalg.inv(schur)
        # Marginal covariance of the flux coefficients (for the flux uncertainty).
        bb_inv = solveh_banded(banded, np.eye(self.nb))
        tmp = bb_inv @ cross.T
        cov_beta = bb_inv + tmp @ cov_dense @ tmp.T
        S = self.S
        log_var = np.asarray(S.multiply(S @ cov_beta).sum(axis=1)).ravel()
        nu = self.split(params)[2]
        chi2 = float(np.sum(r * r)) + self.sample_model.prior_chi2(nu)
        n_used = int(self.valid.sum())
        # (a nuisance with a prior takes no degree of freedom: its prior chi2 is in chi2)
        dof = max(n_used - self.p - self.nb - self.n_nu + self.sample_model.n_with_prior, 1)
        lam = self.wavelength(params)
        info = np.sum(d_lam * d_lam, axis=0)
        cols = self.valid.any(axis=0) & (info > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            local = np.where(cols, lam + np.sum(d_lam * r, axis=0) / info, np.nan)
            local_sigma = np.where(cols, 1.0 / np.sqrt(info), np.nan)
        flux_sigma = flux * np.sqrt(np.clip(log_var, 0.0, None))
        # Parameters in the (θ, ν) order of the dense block for the shared assembly.
        theta = self.split(params)[0]
        return assemble_result(self, np.concatenate([theta, nu]), cov_dense, chi2=chi2,
                               dof=dof, iterations=iterations, flux=(flux, flux_sigma),
                               local=(local, local_sigma), shapes=shapes, residual=r,
                               flux_model="smooth")

    def information(self, params) -> np.ndarray:
        """The Fisher information of (θ, ν) with the flux marginalised (Schur complement)."""
        blocks = self.blocks_at(params)[4]
        return _schur_solve(*blocks[:5])[2]


def fit_smooth_flux(data: Samples, sensor, model0, *, knot_spacing: float = 16.0,
                    fit_groups: bool = False, reference_wavelength=None,
                    search_range: float = 50.0, max_iterations: int = 60,
                    tolerance: float = 1e-7, terms=None) -> FitResult:
    """Fit λ(x), a smooth log flux and the nuisances to the samples.

    Parameters and result are those of `~specutils_colorcal.fit.forward.fit_forward`;
    ``knot_spacing`` is the distance in pixels between the flux spline's knots.
    """
    terms = default_terms(data, fit_groups) if terms is None else tuple(terms)
    problem = SmoothFluxProblem(data, sensor, model0, terms, knot_spacing=knot_spacing)
    return run_fit(problem, reference_wavelength=reference_wavelength,
                   search_range=search_range, max_iterations=max_iterations,
                   tolerance=tolerance, what="the wavelength fit (smooth flux)",
                   advice="try flux='per-position', a lower degree or a closer reference")


def fisher_information_smooth(data: Samples, sensor, model, *, knot_spacing: float = 16.0,
                              fit_groups: bool = False, log_gain=None,
                              terms=None) -> np.ndarray:
    """Fisher information of (θ, nuisances) for noise-free ``data`` at ``model``, with
    the smooth flux marginalised (its Schur complement).

    The flux spline is first fitted to the expected counts at the given λ(x).
    """
    terms = default_terms(data, fit_groups, log_gain) if terms is None else tuple(terms)
    problem = SmoothFluxProblem(data, sensor, model, terms, knot_spacing=knot_spacing)
    return problem.information(problem.initial_parameters())
