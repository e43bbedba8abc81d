"""The forward model with the flux free at every column, and its least-squares fit.

Every sample k at column x has the expected count (`specutils_colorcal.fit.terms`)

    μ_k(x) = A(x) · m_k(x; θ, ν) + o_k(x; ν),   λ(x; θ) = B(x) θ

where ``A(x)`` is the unknown lamp flux reaching column x (one free number per column,
*profiled out*), ``ν`` the nuisance parameters and ``λ(x; θ)`` the wavelength solution,
linear in θ (`specutils_colorcal.fit.models`).

The counts are fitted by weighted least squares with variances from the model itself
(shot noise ``μ/g`` plus read noise and ADC rounding), i.e. a Gaussian approximation of
the Poisson likelihood, iterated (IRLS) by the one driver of
`specutils_colorcal.fit.lm`. The per-column flux is eliminated by variable projection:
for fixed parameters its best value is linear, ``Â = Σ a ỹ / Σ a²`` in whitened units
(``ỹ`` the counts less the offsets), and the residual left is the part of the data
orthogonal to the model vector - which, with two colours at a column, is just their
ratio. The Gauss-Newton Jacobian of the projected residual (Kaufman's form) is, for any
parameter q, ``J_q = -P⊥(Â ∂a/∂q + ∂õ/∂q)`` with ``P⊥`` removing the component along
``a`` in each column; for λ it is a per-column vector times ``B(x)``, so the normal
matrix is a sum over columns of small outer products and the fit costs O(columns).

Because the flux is free at every column, flux structure of any shape (lamp spectrum,
vignetting, dust, a star's absorption lines) cannot bias λ; and every sample is at its
true position - no 2x2 super-pixel is ever formed. The same matrices evaluated on
noise-free counts give the Fisher information, hence the Cramér-Rao bound of this model
(`fisher_information`).

Written by hand: no library fits a per-column-profiled colour-ratio model; the linear
algebra is numpy's and the interpolation of the sensor curves is scipy's.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .misfit import chi2_limit
from ..exceptions import CalibrationError
from .lm import check_information, run_fit
from .misfit import misfit_covariance
from .models import design_matrix, free_parameters
from .result import FitResult, assemble_result
from .samples import Samples
from .terms import SampleModel, default_terms

__all__ = ["fit_forward", "fisher_information", "ForwardProblem"]


@dataclasses.dataclass
class _Linearisation:
    """The per-column problem linearised at some parameters (weights frozen)."""

    problem: ForwardProblem
    var: np.ndarray
    jtj: np.ndarray
    jtr: np.ndarray
    chi2: float
    flux_new: np.ndarray

    def step(self, damping: float) -> np.ndarray:
        damped = self.jtj + damping * np.diag(np.diag(self.jtj)) if damping else self.jtj
        return -np.linalg.solve(damped, self.jtr)

    def trial_chi2(self, params) -> float:
        return self.problem.chi2(params, self.var)


def _sum_over_samples(x, v):
    """Σ_k x[k] v[:, k]: x (K, n), v (P, K, n) -> (P, n)."""
    out = x[0][None] * v[:, 0]
    for k in range(1, x.shape[0]):
        out += x[k][None] * v[:, k]
    return out


def _single_sample_parts(modes):
    """[(sample k, the parameters acting there, their derivatives (m_k, n_c))] when each
    parameter of a block of offset derivatives (P, K, n_c) acts at one sample k only,
    else None."""
    acts = np.any(modes != 0, axis=2)  # (P, K)
    if np.any(acts.sum(axis=1) > 1):
        return None
    k_of = np.argmax(acts, axis=1)
    return [(k, pos, np.ascontiguousarray(modes[pos, k]))
            for k in range(modes.shape[1]) for pos in [np.flatnonzero(k_of == k)] if pos.size]


def _take_block(doffset, idx, cols):
    """``doffset[np.ix_(idx, samples, cols)]`` (a copy), the columns taken as a strided
    slice when they are evenly spaced (one colour column parity: a fraction of the
    work)."""
    step = int(cols[1] - cols[0]) if cols.size > 1 else 1
    if step > 0 and np.all(np.diff(cols) == step):
        return doffset[:, :, cols[0]:cols[-1] + 1:step][idx]
    return doffset[np.ix_(idx, np.arange(doffset.shape[1]), cols)]


class ForwardProblem:
    """Residuals and Jacobian of the per-column forward model (for `minimise`).

    Parameters
    ----------
    samples : Samples
    sensor : `~specutils_colorcal.SensorResponse`
    model0 : astropy model
        λ(x) family and starting parameters.
    terms : sequence of `~specutils_colorcal.fit.terms.NuisanceTerm`
    """

    def __init__(self, samples: Samples, sensor, model0, terms=()) -> None:
        valid = samples.valid
        valid = valid & (valid.sum(axis=0) >= 2)[None, :]
        if not np.any(valid):
            raise CalibrationError("no position along the dispersion has two usable "
                                   "colour samples")
        self.samples = samples
        self.valid = valid
        self.model0 = model0
        self.B = design_matrix(model0, samples.x)
        self.p = self.B.shape[1]
        self.sample_model = SampleModel(samples, sensor, valid, terms)
        self.y_counts = np.where(valid, samples.counts, 0.0)
        self.flux = None
        self._blocks = None

    @property
    def n_params(self) -> int:
        return self.p + self.sample_model.n_params

    def initial_parameters(self) -> np.ndarray:
        return np.concatenate([free_parameters(self.model0), self.sample_model.initial])

    def wavelength(self, params) -> np.ndarray:
        return self.B @ params[: self.p]

    def shapes(self, params):
        return self.sample_model.shapes(self.wavelength(params), params[self.p:])

    def variance(self, shapes, flux) -> np.ndarray:
        mu = np.maximum(flux[None, :] * shapes.m + shapes.offset, 0.0)
        return mu / self.samples.gain + self.samples.read_var

    def _whiten(self, shapes, var):
        """(s, a, aa, flux, r): the whitening, the whitened model and its square per
        column (1 where 0), the best flux and the projected residual."""
        with np.errstate(divide="ignore", invalid="ignore"):  # excluded samples: var 0
            s = np.where(self.valid, 1.0 / np.sqrt(var), 0.0)
        a = shapes.m * s
        y = (self.y_counts - shapes.offset) * s
        aa = np.sum(a * a, axis=0)
        ok = aa > 0
        aa_safe = np.where(ok, aa, 1.0)
        flux = np.where(ok, np.sum(a * y, axis=0) / aa_safe, 0.0)
        return s, a, aa_safe, flux, y - flux[None, :] * a

    @staticmethod
    def _lambda_derivative(shapes, s, a, aa, flux):
        da = shapes.dm * s
        ada = np.sum(a * da, axis=0)
        return -flux[None, :] * (da - a * (ada / aa)[None, :])

    @staticmethod
    def _nuisance_derivative(shapes, s, flux):
        """The whitened d(model)/dν before the projection, (P, K, n)."""
        v = flux[None, None, :] * shapes.dm_nu * s[None]
        if shapes.doffset_nu is not None:
            v = v + shapes.doffset_nu * s[None]
        return v

    def project(self, shapes, var):
        """Whitened residual r, λ-derivative d, nuisance Jacobian, a, aa, flux."""
        s, a, aa_safe, flux, r = self._whiten(shapes, var)
        d = self._lambda_derivative(shapes, s, a, aa_safe, flux)
        v = self._nuisance_derivative(shapes, s, flux)
        jn = -(v - a[None] * (np.sum(a[None] * v, axis=1) / aa_safe[None])[:, None, :])
        return r, d, jn, a, aa_safe, flux

    def normal_equations(self, params, r, d, jn):
        """JᵀJ and Jᵀr (priors included) for (θ, ν)."""
        B = self.B
        jtj_tt = (B * np.sum(d * d, axis=0)[:, None]).T @ B
        jtr_t = B.T @ np.sum(d * r, axis=0)
        n_nu = jn.shape[0]
        if n_nu == 0:
            return jtj_tt, jtr_t
        p = self.p
        sm = self.sample_model
        nu = params[p:]
        jtj = np.zeros((p + n_nu, p + n_nu))
        jtj[:p, :p] = jtj_tt
        jtj[:p, p:] = B.T @ np.sum(d[None] * jn, axis=1).T
        jtj[p:, :p] = jtj[:p, p:].T
        flat = jn.reshape(n_nu, -1)  # BLAS products: einsum does not use them here
        jtj[p:, p:] = flat @ flat.T + np.diag(sm.prior_weight)
        jtr = np.concatenate([jtr_t, flat @ r.ravel() + sm.prior_gradient(nu)])
        return jtj, jtr

    def _system(self, params, shapes, var):
        """(r, d, JᵀJ, Jᵀr, a, aa, flux): `project` and `normal_equations` in one, the
        nuisance Jacobian never formed.

        With ``V`` the whitened d(model)/dν and ``c = a·V / a·a`` per column, the
        projected Jacobian is ``J = -(V - a c)``; hence ``JᵀJ = V·V - (a·V)(a·V)/a·a``,
        ``dᵀJ = -(d·V - c d·a)`` and ``Jᵀr = -(V·r - c a·r)``: matrix products of
        ``V`` alone.
        """
        s, a, aa, flux, r = self._whiten(shapes, var)
        d = self._lambda_derivative(shapes, s, a, aa, flux)
        B, p, sm = self.B, self.p, self.sample_model
        jtj_tt = (B * np.sum(d * d, axis=0)[:, None]).T @ B
        jtr_t = B.T @ np.sum(d * r, axis=0)
        n_nu = sm.n_params
        if n_nu == 0:
            return r, d, jtj_tt, jtr_t, a, aa, flux
        jtj = np.zeros((p + n_nu, p + n_nu))
        jtj[:p, :p] = jtj_tt
        jtr_n = np.zeros(n_nu)
        blocks = self._column_blocks(shapes)
        da, ar = np.sum(d * a, axis=0), np.sum(a * r, axis=0)
        if blocks is None:
            blocks = [(np.arange(n_nu), slice(None),
                       self._nuisance_derivative(shapes, s, flux), B)]
        else:
            dense = []
            for idx, cols, modes, b, parts in blocks:
                if parts is not None and not np.isin(idx, shapes.dm_nu_rows).any():
                    self._add_single_sample_block(jtj, jtr_n, idx, cols, b, parts,
                                                  s, a, aa, d, r, da, ar)
                else:
                    dense.append((idx, cols, self._block_derivative(shapes, s, flux, idx,
                                                                    cols, modes), b))
            blocks = dense
        for idx, cols, v, b in blocks:  # the columns where these parameters act
            a_c, aa_c = a[:, cols], aa[cols]
            av = _sum_over_samples(a_c, v)  # (P_c, n_c)
            c = av / aa_c[None]
            flat = v.reshape(v.shape[0], -1)
            g = av / np.sqrt(aa_c)[None]
            jtj[p:, p:][np.ix_(idx, idx)] += flat @ flat.T - g @ g.T
            jtj[:p, p:][:, idx] += -(b.T @ (_sum_over_samples(d[:, cols], v)
                                            - c * da[cols]).T)
            jtr_n[idx] += -(flat @ r[:, cols].ravel() - c @ ar[cols])
        jtj[p:, :p] = jtj[:p, p:].T
        jtj[p:, p:] += np.diag(sm.prior_weight)
        jtr = np.concatenate([jtr_t, jtr_n + sm.prior_gradient(params[p:])])
        return r, d, jtj, jtr, a, aa, flux

    def _column_blocks(self, shapes):
        """Classes of columns by the nuisance parameters acting there, [(parameters,
        columns, their offset derivatives, rows of B)], or None (all act everywhere).

        The error modes of a background measured per colour act at one column parity
        each: the blocks skip the zeros. Kept while ``shapes.doffset_nu`` is the same
        array (a constant derivative); found anew for another.
        """
        doffset = shapes.doffset_nu
        if doffset is None or shapes.dm_nu_rows is None:
            return None
        key = (doffset, tuple(shapes.dm_nu_rows))
        if self._blocks is not None and self._blocks[0][0] is doffset \
                and self._blocks[0][1] == key[1]:
            return self._blocks[1]
        support = np.any(doffset != 0, axis=1)  # (P, n)
        support[shapes.dm_nu_rows] = True
        # the columns' signatures (which parameters act) as rows of 64-bit words
        bits = np.packbits(support, axis=0)
        bits = np.concatenate([bits, np.zeros((-bits.shape[0] % 8, bits.shape[1]), np.uint8)])
        words = np.ascontiguousarray(bits.T).view(np.uint64)  # (n, words)
        order = np.lexsort(words.T[::-1])
        ordered = words[order]
        starts = np.flatnonzero(np.r_[True, np.any(ordered[1:] != ordered[:-1], axis=1)])
        blocks = []
        for cols in np.split(order, starts[1:]):
            cols = np.sort(cols)
            idx = np.flatnonzero(support[:, cols[0]])
            if idx.size:
                blocks.append((idx, cols))
        cost = sum(idx.size**2 * cols.size for idx, cols in blocks)
        if cost < 0.5 * support.shape[0] ** 2 * support.shape[1]:  # worth the blocks
            blocks = [(idx, cols, _take_block(doffset, idx, cols),  # (one copy)
                       np.ascontiguousarray(self.B[cols]))
                      for idx, cols in blocks]
            blocks = [block + (_single_sample_parts(block[2]),) for block in blocks]
        else:
            blocks = None
        self._blocks = (key, blocks)
        return blocks

    @staticmethod
    def _add_single_sample_block(jtj, jtr_n, idx, cols, b, parts, s, a, aa, d, r, da, ar):
        """A block's share of JᵀJ and Jᵀr when each of its parameters moves one sample
        of a column only (a background mode acts at one colour row): the products of
        each sample's modes alone (the others' are zeros), the same sums as the block's
        dense form."""
        p = b.shape[1]
        aa_c = aa[cols]
        # with v = modes·s_k at sample k and c = a_k v / a·a: (d_k v - c da) = v e_k,
        # c·ar = v·(a_k ar / a·a), g = v (a_k / √a·a) - row vectors (n_c) applied to v
        rda, rar, ga = da[cols] / aa_c, ar[cols] / aa_c, 1.0 / np.sqrt(aa_c)
        g = np.empty((idx.size, aa_c.size))
        jtj_ba = np.empty((idx.size, p))
        jtr_b = np.empty(idx.size)
        vv = np.zeros((idx.size, idx.size))
        for k, pos, modes in parts:
            a_k = a[k, cols]
            v = modes * s[k, cols][None]  # the whitened derivatives at sample k
            g[pos] = v * (a_k * ga)[None]
            vv[np.ix_(pos, pos)] = v @ v.T
            jtj_ba[pos] = v @ (b * (d[k, cols] - a_k * rda)[:, None])
            jtr_b[pos] = v @ (r[k, cols] - a_k * rar)
        jtj[p:, p:][np.ix_(idx, idx)] += vv - g @ g.T
        jtj[:p, p:][:, idx] -= jtj_ba.T
        jtr_n[idx] -= jtr_b

    @staticmethod
    def _block_derivative(shapes, s, flux, idx, cols, modes):
        """`_nuisance_derivative` of the parameters ``idx`` at the columns ``cols``."""
        s_c = s[:, cols][None]
        v = modes * s_c
        rows = np.flatnonzero(np.isin(idx, shapes.dm_nu_rows))
        if rows.size:
            dm = shapes.dm_nu[idx[rows]][:, :, cols]
            v[rows] = flux[cols][None, None, :] * dm * s_c + v[rows]
        return v

    def chi2(self, params, var) -> float:
        shapes = self.sample_model.shapes(self.wavelength(params), params[self.p:],
                                          derivatives=False)
        r = self._whiten(shapes, var)[4]
        return float(np.sum(r * r)) + self.sample_model.prior_chi2(params[self.p:])

    # ------------------------------------------------------------- the driver's hooks
    def linearise(self, params) -> _Linearisation:
        shapes = self.shapes(params)
        if self.flux is None:  # first flux guess from data-based variances
            guess = np.maximum(self.samples.counts, 1.0) / self.samples.gain \
                + self.samples.read_var
            self.flux = self._whiten(shapes, guess)[3]
        var = self.variance(shapes, self.flux)
        r, _, jtj, jtr, _, _, flux_new = self._system(params, shapes, var)
        chi2 = float(np.sum(r * r)) + self.sample_model.prior_chi2(params[self.p:])
        return _Linearisation(self, var, jtj, jtr, chi2, flux_new)

    def advance(self, lin: _Linearisation) -> None:
        self.flux = lin.flux_new

    def check_first(self, lin: _Linearisation) -> None:
        check_information(lin.jtj[:self.p, :self.p])

    # ------------------------------------------------------------- results
    def information(self, params) -> np.ndarray:
        """JᵀJ at ``params`` with the current flux (the Fisher information there)."""
        shapes = self.shapes(params)
        if self.flux is None:
            guess = np.maximum(self.samples.counts, 1e-9) / self.samples.gain \
                + self.samples.read_var
            self.flux = self._whiten(shapes, guess)[3]
        var = self.variance(shapes, self.flux)
        return self._system(params, shapes, var)[2]

    def gradient(self, params, var) -> np.ndarray:
        """Jᵀr (the gradient of χ²/2, priors included) at ``params``, weights ``var``."""
        r, d, jn = self.project(self.shapes(params), var)[:3]
        return self.normal_equations(params, r, d, jn)[1]

    def misfit_covariance(self, params, var, jtj, cov_full) -> np.ndarray:
        """The sandwich covariance of a fit whose model does not describe its data
        (`specutils_colorcal.fit.misfit`), or ``cov_full`` if it cannot be formed."""
        try:
            cov = misfit_covariance(lambda q: self.gradient(q, var), params, jtj)
        except CalibrationError:  # a difference step left the sensor table
            cov = None
        return cov_full if cov is None else cov

    def result(self, params, iterations: int) -> FitResult:
        """The fit's products at the solution ``params``."""
        p = self.p
        shapes = self.shapes(params)
        var = self.variance(shapes, self.flux)
        r, d, jtj, _, a, aa, flux = self._system(params, shapes, var)
        cov_full = np.linalg.inv(jtj)
        sm = self.sample_model
        n_nu = sm.n_params
        chi2 = float(np.sum(r * r)) + sm.prior_chi2(params[p:])
        valid = self.valid
        n_used = int(valid.sum())
        n_cols = int(np.sum(valid.any(axis=0)))
        # a nuisance with a prior brings its own pseudo-observation (its prior chi2 is in
        # chi2): it takes no degree of freedom (the sidebands' 80 background modes would
        # otherwise lift a correct fit's reduced chi-square by 80/4004 = 2 %)
        dof = max(n_used - n_cols - p - n_nu + sm.n_with_prior, 1)
        if chi2 / dof > chi2_limit(dof):  # the model does not describe the data
            cov_full = self.misfit_covariance(params, var, jtj, cov_full)
        info = np.sum(d * d, axis=0)
        lam = self.wavelength(params)
        cols = valid.any(axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            local = np.where(cols, lam - np.sum(d * r, axis=0) / info, np.nan)
            local_sigma = np.where(cols, 1.0 / np.sqrt(info), np.nan)
            flux_sigma = np.where(cols, 1.0 / np.sqrt(aa), np.nan)
        return assemble_result(self, params, cov_full, chi2=chi2, dof=dof,
                               iterations=iterations, flux=(flux, flux_sigma),
                               local=(local, local_sigma), shapes=shapes, residual=r,
                               flux_model="per-position")


def fit_forward(data: Samples, sensor, model0, *, fit_groups: bool = False,
                reference_wavelength=None, search_range: float = 50.0,
                max_iterations: int = 50, tolerance: float = 1e-7, terms=None) -> FitResult:
    """Fit λ(x) (and the nuisances) to the samples, the flux free at every column.

    Parameters
    ----------
    data : `~specutils_colorcal.fit.samples.Samples`
    sensor : `~specutils_colorcal.SensorResponse`
    model0 : astropy model
        Starting solution (its parameters are the first guess).
    fit_groups : bool
        Fit the gains of groups 1.. (group 0 is the reference); ignored when ``terms``
        is given.
    reference_wavelength : numpy.ndarray, optional
        Reference λ at ``data.x`` (Å); the solution must stay within ``search_range``
        Å of it.
    search_range : float
        Å.
    max_iterations : int
    tolerance : float
        Convergence when no pixel's wavelength moves by more than this (Å).
    terms : sequence of `~specutils_colorcal.fit.terms.NuisanceTerm`, optional
        Nuisance terms; default the group gains (fitted when ``fit_groups``).

    Returns
    -------
    `~specutils_colorcal.fit.result.FitResult`

    Raises
    ------
    CalibrationError
        No usable column, or no information on λ(x).
    ConvergenceError
        No convergence (carries the best model and the iteration count).

    Examples
    --------
    Noise-free samples of a known solution are recovered exactly:

    >>> import numpy as np
    >>> from astropy.modeling import models
    >>> from specutils_colorcal import SensorResponse
    >>> from specutils_colorcal.fit.forward import fit_forward
    >>> from specutils_colorcal.fit.samples import Samples
    >>> sensor = SensorResponse.builtin("kai11002-like")
    >>> x = np.arange(200.0)
    >>> lam = 5000.0 + 2.0 * x
    >>> qe, _ = sensor.evaluate_angstrom(lam, ["R", "G", "B"])
    >>> data = Samples(x=x, counts=1e5 * qe, read_var=np.full((3, 200), 10.0),
    ...                weight=np.ones((3, 200)),
    ...                color_index=np.array([[0], [1], [2]]) * np.ones((3, 200), int),
    ...                group=np.zeros((3, 200), int), gain=1.0, colors=("R", "G", "B"))
    >>> start = models.Polynomial1D(1, c0=5003.0, c1=1.99)
    >>> fit = fit_forward(data, sensor, start)
    >>> [round(float(v), 6) for v in fit.model.parameters]
    [5000.0, 2.0]
    """
    terms = default_terms(data, fit_groups) if terms is None else tuple(terms)
    problem = ForwardProblem(data, sensor, model0, terms)
    return run_fit(problem, reference_wavelength=reference_wavelength,
                   search_range=search_range, max_iterations=max_iterations,
                   tolerance=tolerance)


def fisher_information(data: Samples, sensor, model, *, fit_groups: bool = False,
                       log_gain=None, terms=None) -> np.ndarray:
    """Fisher information of (θ, nuisances) for noise-free ``data`` at ``model``.

    ``data.counts`` must hold the *expected* counts. Returns the information matrix of
    the free parameters (group gains included when ``fit_groups``; ``log_gain`` gives
    the true group gains, fixed when not fitted); its inverse is the Cramér-Rao bound
    of the forward model with the per-column flux as a nuisance.
    """
    terms = default_terms(data, fit_groups, log_gain) if terms is None else tuple(terms)
    problem = ForwardProblem(data, sensor, model, terms)
    params = problem.initial_parameters()
    return problem.information(params)
