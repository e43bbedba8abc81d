"""The sensor file's error carried into a wavelength solution (its systematic error).

A sensor table's errors are written as independent unit-normal modes ``z_m``
(`specutils_colorcal.sensor.uncertainty.error_modes`): the table is the true QE plus
``Σ z_m φ_m(λ)`` (the file's error). The fit does not know ``z``; to first order its
parameters move by

    δθ = -[H⁻¹ Jᵀ J_z]_θ z,

``H = JᵀJ`` the normal matrix of the fitted parameters (λ(x) and the nuisances, their
priors included, the flux profiled out) and ``J_z`` the whitened Jacobian of the
residuals with respect to ``z``. So the solution's systematic covariance is
``A Aᵀ`` with ``A = -[H⁻¹ Jᵀ J_z]_θ`` (`SensorSensitivity`), the error of the
estimator actually used (not of one that would also fit ``z``). A shift σ_s of the
table's wavelength scale moves λ(x) by the same amount at every pixel: one more
column of A, ``-σ_s v`` (``B v = 1``). The error of a sensor's position term
(`specutils_colorcal.sensor.position`) moves λ(x) by its part common to the curves
(degenerate with λ(x)): a few more columns, ``B⁺ Σ_j L_jl u(x)^j`` with ``L L^T``
that common part's covariance (identities -2, -3, ...). Because every mode keeps its
identity, two solutions made with the same sensor file share their modes, and their difference
carries only ``(A₁ - A₂)`` of them: the part of the sensor error common to both epochs
cancels (`specutils_colorcal.solution.differential`).

The cross terms ``Jᵀ J_z`` are formed without ``J_z``: in the per-position model a
column's residuals depend on the responses at that column only, so the derivatives
with respect to one unit offset per channel, weighted by the modes' interpolated
values, give them all at the cost of one evaluation of the model
(`SensorErrorModes` is the same change as a nuisance term, for checks).

The Jacobians are those of the per-position flux model (`ForwardProblem`) at the
solution; for a smooth-flux fit they are evaluated the same way, an approximation (the
smooth flux shares information between neighbouring columns).
"""

from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np

from ..sensor.position import characterized_columns
from ..sensor.uncertainty import error_fingerprint, error_modes
from .forward import ForwardProblem
from .models import design_matrix, free_parameters, model_wavelengths
from .terms import NuisanceTerm

__all__ = ["SensorErrorModes", "SensorSensitivity", "sensor_sensitivity",
           "interpolation_weights", "wavelength_scale_block", "position_block",
           "with_scale_block"]


class SensorErrorModes(NuisanceTerm):
    """Error modes of the sensor file as a response offset (unit-normal priors).

    Parameters
    ----------
    grid : numpy.ndarray, shape (N,)
        Tabulated wavelengths of the modes (Å).
    modes : numpy.ndarray, shape (M, n_columns, N)
        QE change per unit of each mode, per sensor column.
    channel_column : sequence of int
        Index into the modes' columns of each channel of the samples.
    """

    name = "sensor file error"

    def __init__(self, grid, modes, channel_column) -> None:
        self.grid = np.asarray(grid, dtype=float)
        self.modes = np.asarray(modes, dtype=float)
        self.channel_column = np.asarray(channel_column, dtype=int)
        m = self.modes.shape[0]
        super().__init__([f"sensor mode {i}" for i in range(m)], 0.0, prior_sigma=np.ones(m))

    def response_offset(self, params, lam):
        lam = np.asarray(lam, dtype=float)
        grid = self.grid
        index = np.clip(np.searchsorted(grid, lam) - 1, 0, grid.size - 2)
        t = (lam - grid[index]) / (grid[index + 1] - grid[index])
        inside = (lam >= grid[0]) & (lam <= grid[-1])
        # linear interpolation of every mode: (M, columns, n), and its slope
        lo, hi = self.modes[:, :, index], self.modes[:, :, index + 1]
        value = np.where(inside, lo + t * (hi - lo), 0.0)
        slope = np.where(inside, (hi - lo) / (grid[index + 1] - grid[index]), 0.0)
        d = value[:, self.channel_column, :]
        ds = slope[:, self.channel_column, :]
        return (np.tensordot(params, d, axes=1), np.tensordot(params, ds, axes=1), d)


class _ChannelOffsets(NuisanceTerm):
    """A constant added to each channel's response (the unit perturbations)."""

    name = "channel offsets"

    def __init__(self, n_channels: int) -> None:
        super().__init__([f"offset {c}" for c in range(n_channels)], 0.0)

    def response_offset(self, params, lam):
        n_ch = self.n_params
        ones = np.ones((n_ch, np.size(lam)))
        d = np.eye(n_ch)[:, :, None] * ones[None]
        return np.asarray(params)[:, None] * ones, np.zeros_like(ones), d


def interpolation_weights(grid, lam) -> np.ndarray:
    """The (n, N) linear-interpolation weights of wavelengths ``lam`` on ``grid`` (Å):
    ``hat @ table`` interpolates a table tabulated on ``grid`` (0 outside it)."""
    grid = np.asarray(grid, dtype=float)
    lam = np.asarray(lam, dtype=float)
    index = np.clip(np.searchsorted(grid, lam) - 1, 0, grid.size - 2)
    t = (lam - grid[index]) / (grid[index + 1] - grid[index])
    inside = (lam >= grid[0]) & (lam <= grid[-1])
    cols = np.arange(lam.size)
    hat = np.zeros((lam.size, grid.size))
    hat[cols, index] = np.where(inside, 1.0 - t, 0.0)
    hat[cols, index + 1] += np.where(inside, t, 0.0)
    return hat


def wavelength_scale_block(sensor, model, n_pixels: int) -> np.ndarray | None:
    """The sensitivity column of the table's wavelength-scale error (``-σ_s v`` with
    ``B v = 1``: every pixel moves by σ_s), or None when the sensor states none."""
    scale = sensor.wavelength_scale_uncertainty
    if scale is None or not scale.value > 0:
        return None
    b = design_matrix(model, np.arange(int(n_pixels), dtype=float))
    v = np.linalg.lstsq(b, np.ones(b.shape[0]), rcond=None)[0]
    return -float(scale.to_value(u.AA)) * v[:, None]


def _mode_cross_terms(samples, sensor, model, params, terms, flux, lam, grid, modes,
                      channel_column, B):
    """Jᵀ J_z (fitted parameters x modes) without forming J_z.

    In the per-position model a column's residuals depend on the responses at that
    column only, so one unit offset per channel gives the residuals' derivative with
    respect to any change of the responses there (after the later terms' transforms);
    a mode is such a change, ``φ_m(λ(x))``, linear in the mode's tabulated values
    through the interpolation weights.
    """
    p = B.shape[1]
    n_ch = len(channel_column)
    unit = _ChannelOffsets(n_ch)
    aug = ForwardProblem(samples, sensor, model, (unit,) + tuple(terms))
    aug_params = np.concatenate([params[:p], np.zeros(n_ch), params[p:]])
    shapes = aug.shapes(aug_params)
    var = aug.variance(shapes, flux)
    _, d, jn, _, _, _ = aug.project(shapes, var)
    j_unit, j_nu = jn[:n_ch], jn[n_ch:]
    hat = interpolation_weights(grid, lam)
    cross = np.zeros((p + j_nu.shape[0], modes.shape[0]))
    for ch in range(n_ch):
        d_theta = np.sum(d * j_unit[ch], axis=0)                     # (n,)
        rows = [(B * d_theta[:, None]).T]                            # (p, n)
        if j_nu.shape[0]:
            rows.append(np.einsum("gkn,kn->gn", j_nu, j_unit[ch]))   # (q, n)
        per_grid = np.vstack(rows) @ hat                             # (p + q, N)
        cross += per_grid @ modes[:, channel_column[ch], :].T        # (p + q, M)
    return cross


def _h_matrix(problem, params, flux):
    shapes = problem.shapes(params)
    var = problem.variance(shapes, flux)
    r, d, jn, _, _, _ = problem.project(shapes, var)
    return problem.normal_equations(params, r, d, jn)[0], d, jn, var


@dataclasses.dataclass(frozen=True)
class SensorSensitivity:
    """How a solution's parameters move with the sensor file's error modes.

    Attributes
    ----------
    matrix : numpy.ndarray, shape (p, M)
        ``δθ = matrix @ z`` for unit-normal mode amplitudes ``z`` (the file
        differing from the true response by ``Σ z_m φ_m``; tested for both estimators).
    modes : numpy.ndarray of int, shape (M,)
        Each mode's identity (`~specutils_colorcal.sensor.uncertainty.error_modes`;
        -1 the wavelength-scale shift).
    sensor : str
        The sensor file's `~specutils_colorcal.sensor.uncertainty.error_fingerprint`.
    """

    matrix: np.ndarray
    modes: np.ndarray
    sensor: str

    @property
    def covariance(self) -> np.ndarray:
        """``matrix matrixᵀ``: the systematic covariance of the parameters (Å²)."""
        return self.matrix @ self.matrix.T

    def as_tree(self) -> dict:
        """Plain form for a file."""
        return {"matrix": self.matrix.copy(), "modes": self.modes.copy(),
                "sensor": self.sensor}

    @classmethod
    def from_tree(cls, tree) -> SensorSensitivity | None:
        """Back from `as_tree` (None stays None)."""
        if tree is None:
            return None
        if isinstance(tree, SensorSensitivity):
            return tree
        matrix = np.array(tree["matrix"], dtype=float)
        modes = np.array(tree["modes"], dtype=int)
        if matrix.ndim != 2 or matrix.shape[1] != modes.size:
            raise ValueError(f"sensor sensitivity has {matrix.shape} for {modes.size} modes")
        return cls(matrix, modes, str(tree["sensor"]))


def sensor_sensitivity(samples, sensor, model, nuisance, terms,
                       flux) -> SensorSensitivity | None:
    """How the parameters of a fitted solution move with the sensor file's error.

    Parameters
    ----------
    samples : `~specutils_colorcal.fit.samples.Samples`
        The samples fitted.
    sensor : `~specutils_colorcal.SensorResponse`
    model : astropy model
        The fitted λ(x).
    nuisance : numpy.ndarray
        The fitted nuisance parameters of ``terms``.
    terms : sequence of `~specutils_colorcal.fit.terms.NuisanceTerm`
        The fit's nuisance terms.
    flux : numpy.ndarray, shape (n,)
        The fitted flux per column.

    Returns
    -------
    `SensorSensitivity` or None
        None when the sensor is not characterised (its systematic error is unknown);
        its ``covariance`` is the solution's systematic covariance.
    """
    if not sensor.characterised:
        return None
    terms = tuple(terms)
    theta = free_parameters(model)
    p = theta.size
    flux = np.asarray(flux, dtype=float)
    base = ForwardProblem(samples, sensor, model, terms)
    params = np.concatenate([theta, np.asarray(nuisance, dtype=float)])
    H, _, jn, _ = _h_matrix(base, params, flux)
    lam = base.wavelength(params)
    used = base.valid.any(axis=0)
    columns = tuple(dict.fromkeys(samples.colors))
    channel_column = [columns.index(c) for c in samples.colors]
    grid, modes, ids = error_modes(sensor, columns, float(lam[used].min()),
                                   float(lam[used].max()))
    cross = _mode_cross_terms(samples, sensor, model, params, terms, flux, lam, grid, modes,
                              channel_column, base.B)
    return with_scale_block(-np.linalg.solve(H, cross)[:p], ids, sensor, model,
                            int(np.max(samples.x)) + 1)


def position_block(sensor, model, n_pixels: int) -> np.ndarray | None:
    """The sensitivity columns (p x degree) of the error of the sensor's position term:
    its part common to the curves moves λ(x) by ``Σ_j δa_j u(x)^j``; None when the sensor
    has no position term or no covariance for it.

    A table moved to the centre's response from a characterisation at known columns
    (`~specutils_colorcal.sensor.position.GEOMETRY_KEY`:
    `~specutils_colorcal.characterize.position.sensor_with_position`) moved it by the same
    coefficients at the columns ``x₁(λ)`` where the characterisation saw λ, so the error
    there cancels: λ(x) moves by ``Σ_j δa_j (u(x)^j - u(x₁(λ(x)))^j)`` (zero for a frame
    with the characterisation's λ(x))."""
    position = sensor.position
    if position is None or position.covariance is None:
        return None
    d, n_curves = position.degree, len(position.colors)
    average = np.kron(np.full((1, n_curves), 1.0 / n_curves), np.eye(d))  # (d, d n)
    common = average @ position.covariance @ average.T
    values, vectors = np.linalg.eigh(0.5 * (common + common.T))
    factor = vectors * np.sqrt(np.clip(values, 0.0, None))[None, :]  # L Lᵀ = common
    x = np.arange(int(n_pixels), dtype=float)
    b = design_matrix(model, x)
    basis = position.basis(x)
    seen = characterized_columns(sensor, model_wavelengths(model, x), clip=True)
    if seen is not None:
        basis = basis - position.basis(seen)
    moved = basis.T @ factor  # (n, d): λ(x) change per unit of each column
    return np.linalg.lstsq(b, moved, rcond=None)[0]


def with_scale_block(matrix, ids, sensor, model, n_pixels: int) -> SensorSensitivity:
    """The `SensorSensitivity` of mode columns ``matrix`` (p x M, identities ``ids``),
    with the wavelength-scale column (identity -1) appended when the sensor has one, and
    the position term's columns (identities -2, -3, ...) when it has one with errors."""
    scale = wavelength_scale_block(sensor, model, n_pixels)
    if scale is not None:
        matrix = np.hstack([matrix, scale])
        ids = np.concatenate([ids, [-1]])
    position = position_block(sensor, model, n_pixels)
    if position is not None:
        matrix = np.hstack([matrix, position])
        ids = np.concatenate([ids, -2 - np.arange(position.shape[1])])
    return SensorSensitivity(matrix, np.asarray(ids).astype(int), error_fingerprint(sensor))
