"""The paper's estimator: invert each colour fraction alone, then combine (baseline).

For every colour c and location x, the observed colour fraction
``F_c(x) = ADU_c / Σ ADU`` (Eq. 4) is matched to the sensor's F_c(λ) by Newton's
method started at the reference wavelength and kept inside ``search_range`` of it;
its uncertainty comes from Eqs. 10 and 11 with the signal estimated from the data;
the per-pixel estimates are combined with weights 1/σ_RV² (Eqs. 12-14). This is
the baseline the `~specutils_colorcal.ColorFractionCalibrator` is compared with:
it treats one pixel of each colour as seeing the same wavelength, which a real
Bayer mosaic does not provide.
"""

from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np

from .._utils.validation import as_quantity, as_wavelength_angstrom, positive_int
from .._utils.warn import warn
from ..exceptions import CalibrationError
from ..fit.models import design_matrix, model_wavelengths, with_parameters
from ..fit.zero_point import C_M_S
from .precision import color_fraction_sigma
from .systematics import paper_sensitivity

__all__ = ["PaperEstimate", "paper_estimate", "PaperCellFit", "fit_paper_cells",
           "common_position_shift", "PAPER_POSITION_TOLERANCE"]

_TABLE_STEP_AA = 0.05


@dataclasses.dataclass(frozen=True)
class PaperEstimate:
    """Per-colour wavelength estimates of the paper's method.

    Attributes
    ----------
    wavelength : `~astropy.units.Quantity`, shape (K, ..., n)
        Estimated wavelength of each colour pixel.
    sigma_wavelength : `~astropy.units.Quantity`, shape (K, ..., n)
        Eq. 11 uncertainty of each estimate (from the measured signal).
    combined : `~astropy.units.Quantity`, shape (..., n)
        Precision-weighted wavelength at each location.
    colors : tuple of str
    """

    wavelength: u.Quantity
    sigma_wavelength: u.Quantity
    combined: u.Quantity
    colors: tuple

    def rv_error(self, true_wavelength) -> u.Quantity:
        """The run's perceived RV error: c(λ̂ - λ)/λ over all colour pixels,
        weighted by 1/σ_RV² (the paper's Section 3), in m/s (shape ``...``)."""
        lam_true = as_wavelength_angstrom(true_wavelength, "true_wavelength")
        est = self.wavelength.to_value(u.AA)
        sig = self.sigma_wavelength.to_value(u.AA)
        rv = C_M_S * (est - lam_true[None, ...]) / lam_true[None, ...]
        w = (lam_true[None, ...] / (C_M_S * sig)) ** 2
        w = np.where(np.isfinite(w), w, 0.0)
        num = np.sum(w * rv, axis=(0, -1))
        den = np.sum(w, axis=(0, -1))
        return num / den * (u.m / u.s)


class _UniformTable:
    """Linear interpolation on a uniform grid by direct indexing (np.interp's binary
    search is the bottleneck of a 1000-run Monte Carlo)."""

    def __init__(self, start: float, step: float, size: int):
        self.start, self.step, self.size = start, step, size

    def locate(self, x):
        pos = (np.asarray(x, dtype=float) - self.start) / self.step
        i = np.clip(np.floor(pos).astype(np.intp), 0, self.size - 2)
        return i, pos - i

    @staticmethod
    def value(table, i, t):
        lo = table[i]
        return lo + t * (table[i + 1] - lo)


def paper_estimate(sensor, adu, reference_wavelength, *, gain: float = 1.0,
                   search_range=20 * u.AA, iterations: int = 8) -> PaperEstimate:
    """Recover λ at every colour pixel by the paper's per-colour inversion.

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse`
    adu : array-like, shape (K, ..., n)
        Counts of each colour (sensor order) at each location.
    reference_wavelength : `~astropy.units.Quantity`, shape (n,) or (..., n)
        Starting guess at each location (the reference solution).
    gain : float
        Electrons per ADU (to turn counts into photo-electrons for Eq. 10).
    search_range : `~astropy.units.Quantity`
        Half-width of the window around the reference searched for a match.
    iterations : int
        Newton steps.

    Examples
    --------
    >>> from specutils_colorcal import SensorResponse
    >>> from specutils_colorcal.simulate import linear_reference, simulate_paper_observation
    >>> from specutils_colorcal.paper import paper_estimate
    >>> sensor = SensorResponse.builtin("kai11002-like")
    >>> ref = linear_reference()
    >>> obs = simulate_paper_observation(sensor, ref, noise=False)
    >>> est = paper_estimate(sensor, obs.adu, ref, gain=60000 / 2**14)
    >>> bool(abs(est.combined - ref).max() < 0.01 * u.AA)
    True
    """
    counts = np.asarray(adu, dtype=float) * float(gain)
    k = len(sensor.colors)
    if counts.shape[0] != k:
        raise ValueError(f"adu has {counts.shape[0]} colours along axis 0; the sensor has {k}")
    ref = as_wavelength_angstrom(reference_wavelength, "reference_wavelength")
    width = as_quantity(search_range, u.AA, "search_range").value
    iterations = positive_int(iterations, "iterations")
    ref = np.broadcast_to(ref, counts.shape[1:])
    lo, hi = ref - width, ref + width
    sensor.check_covers(lo.min() * u.AA, hi.max() * u.AA, what="search range")
    grid = np.arange(lo.min(), hi.max() + _TABLE_STEP_AA, _TABLE_STEP_AA)
    frac_t, dfrac_t = sensor.color_fraction_angstrom(grid)
    qe_t, _ = sensor.evaluate_angstrom(grid)
    qsum_t = qe_t.sum(axis=0)
    total = counts.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        observed = counts / total
    est = np.empty_like(counts)
    sig = np.empty_like(counts)
    table = _UniformTable(grid[0], _TABLE_STEP_AA, grid.size)
    # Weights come from Eq. 10/11 at the reference wavelength (with the measured
    # signal), so that they do not correlate with each estimate's own noise.
    i_ref, t_ref = table.locate(ref)
    qs_ref = table.value(qsum_t, i_ref, t_ref)
    photons = total / qs_ref
    for c in range(k):
        lam = ref.copy()
        for _ in range(iterations):
            i, t = table.locate(lam)
            f = table.value(frac_t[c], i, t)
            df = table.value(dfrac_t[c], i, t)
            with np.errstate(invalid="ignore", divide="ignore"):
                step = (f - observed[c]) / df
            lam = np.clip(lam - np.nan_to_num(step, nan=0.0, posinf=width, neginf=-width),
                          lo, hi)
        with np.errstate(invalid="ignore", divide="ignore"):
            sf = color_fraction_sigma(table.value(qe_t[c], i_ref, t_ref), qs_ref, photons)
            sig[c] = sf / np.abs(table.value(dfrac_t[c], i_ref, t_ref))
        est[c] = lam
    w = np.where(np.isfinite(sig) & (sig > 0), 1.0 / sig**2, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        combined = np.sum(w * est, axis=0) / np.sum(w, axis=0)
    return PaperEstimate(wavelength=est * u.AA, sigma_wavelength=sig * u.AA,
                         combined=combined * u.AA, colors=sensor.colors)


@dataclasses.dataclass(frozen=True)
class PaperCellFit:
    """The paper's estimator run on a Bayer mosaic's 2x2 cells, then a smooth fit.

    ``reduced_chi2`` and ``dof``: the cells' colour fractions against the fitted λ(x),
    the cell approximation's own residual removed (two numbers per cell, less the
    parameters; see `fit_paper_cells`).
    """

    model: object
    covariance: np.ndarray
    reduced_chi2: float
    #: How the parameters move with the sensor file's error modes (None: uncharacterised).
    sensitivity: object = None
    #: Degrees of freedom of ``reduced_chi2`` (two per cell, less the parameters).
    dof: int = 0


@dataclasses.dataclass(frozen=True)
class _Cells:
    """A mosaic's 2x2 cells: mean counts per colour, their variance, the pixels' columns."""

    counts: np.ndarray       # (K, n_cells): mean of counts / profile share per colour
    variance: np.ndarray     # (K, n_cells): variance of that mean (Poisson + additive)
    columns: list            # (colour row, cell, pixel column) of every pixel used
    centre: np.ndarray       # (n_cells,): the cell centre (the location of the estimate)


def _cells(samples, column_of_channel, n_dispersion: int, k: int) -> _Cells:
    n_cells = n_dispersion // 2
    cell_sum = np.zeros((k, n_cells))
    cell_var = np.zeros((k, n_cells))
    cell_n = np.zeros((k, n_cells))
    cells = np.arange(n_cells)
    pixels = []
    for slot in (0, 1):
        for parity in (0, 1):
            cols = cells * 2 + parity
            ci = column_of_channel[samples.color_index[slot, cols]]
            w = samples.weight[slot, cols]
            counts = samples.counts[slot, cols]
            use = (w > 0) & np.isfinite(counts)
            safe_w = np.where(use, w, 1.0)
            vals = np.where(use, counts / safe_w, np.nan)
            var = (np.clip(np.nan_to_num(counts), 0.0, None) / samples.gain
                   + samples.read_var[slot, cols]) / safe_w**2
            np.add.at(cell_sum, (ci, cells), np.nan_to_num(vals))
            np.add.at(cell_var, (ci, cells), np.where(use, var, 0.0))
            np.add.at(cell_n, (ci, cells), use)
            pixels.append((ci[use], cells[use], cols[use]))
    with np.errstate(invalid="ignore", divide="ignore"):
        return _Cells(cell_sum / cell_n, cell_var / cell_n**2, pixels,
                      np.arange(n_cells) * 2 + 0.5)


def _weighted_fit(model0, x, lam, w):
    """θ of the weighted least-squares fit of ``model0``'s family to λ at ``x``."""
    B = design_matrix(model0, x)
    ata = (B * w[:, None]).T @ B
    return np.linalg.solve(ata, (B * w[:, None]).T @ lam), B, ata


def _fraction_chi2(residual, counts, variance):
    """Σ rᵀ C⁻¹ r per cell of fraction residuals (K = 3, summing to 0) with the
    fractions' covariance ``C = J V Jᵀ``, ``J = (I - f 1ᵀ)/T``; rank 2, so two
    colours carry it (the first and the last). Returns the cells' values (NaN: unusable).
    """
    total = counts.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = counts / total
        vsum = variance.sum(axis=0)
        pair = (0, counts.shape[0] - 1)
        cov = np.empty((counts.shape[1], 2, 2))
        for a, i in enumerate(pair):
            for b, j in enumerate(pair):
                cov[:, a, b] = ((i == j) * variance[i] - f[i] * variance[j]
                                - f[j] * variance[i] + f[i] * f[j] * vsum) / total**2
        r = np.stack([residual[pair[0]], residual[pair[1]]], axis=-1)
        det = cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] ** 2
        good = np.isfinite(det) & (det > 0) & np.all(np.isfinite(r), axis=-1)
        det = np.where(good, det, 1.0)
        chi2 = (cov[:, 1, 1] * r[:, 0] ** 2 - 2 * cov[:, 0, 1] * r[:, 0] * r[:, 1]
                + cov[:, 0, 0] * r[:, 1] ** 2) / det
    return np.where(good, chi2, np.nan)


def _cell_chi2(cells: _Cells, sensor, model0, model, refit) -> tuple[float, int]:
    """Reduced chi-square of the paper's solution: the cells against the fitted λ(x).

    Each cell's observed colour fractions ``f = ADU_c / Σ ADU`` are compared with the
    sensor's fractions at the fitted wavelength of the cell centre, ``F_c(λ̂(x))``, with
    the fractions' covariance from the counts' Poisson and additive variance (two
    numbers per cell: the three fractions sum to 1). The estimator's one wavelength per
    cell leaves a residual of its own (the cell's pixels sit at different wavelengths;
    `~specutils_colorcal.ColorFractionCalibrator` with ``method="forward"`` has none):
    the same estimator run on the noise-free cells of the fitted λ(x) gives it, and it
    is subtracted, so that a frame matching the sensor scatters about 1 with
    ``sqrt(2/dof)`` whatever its signal and dispersion, and a sensor file that does not
    match the camera shows.

    Parameters
    ----------
    cells : _Cells
    sensor : `~specutils_colorcal.SensorResponse`
        The three columns inverted, in the cells' colour order.
    model0, model : astropy models
        The λ(x) family and the fitted solution.
    refit : callable
        ``refit(counts) -> model``: the estimator (inversion and weighted fit, the
        data's weights) applied to other cell counts.

    Returns
    -------
    reduced_chi2, dof : float, int
    """
    lam_px = model_wavelengths(model, np.arange(2 * cells.centre.size, dtype=float))
    qe_px, _ = sensor.evaluate_angstrom(lam_px)
    expected = np.zeros_like(cells.counts)
    n_px = np.zeros_like(cells.counts)
    for ci, cell, cols in cells.columns:
        np.add.at(expected, (ci, cell), qe_px[ci, cols])
        np.add.at(n_px, (ci, cell), 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        expected = expected / n_px
        expected = expected / expected.sum(axis=0) * cells.counts.sum(axis=0)
    own = refit(expected)  # the cell approximation alone, at the fitted solution
    frac, _ = sensor.color_fraction_angstrom(model_wavelengths(model, cells.centre))
    frac_own, _ = sensor.color_fraction_angstrom(model_wavelengths(own, cells.centre))
    with np.errstate(invalid="ignore", divide="ignore"):
        residual = (cells.counts / cells.counts.sum(axis=0) - frac) - (
            expected / expected.sum(axis=0) - frac_own)
    per_cell = _fraction_chi2(residual, cells.counts, cells.variance)
    used = np.isfinite(per_cell)
    dof = max(2 * int(used.sum()) - len(model0.parameters), 1)
    return float(np.sum(per_cell[used]) / dof), dof


def fit_paper_cells(samples, sensor, model0, reference, *, n_dispersion: int,
                    search_range) -> PaperCellFit:
    """The paper's estimator on the 2x2 cells of a mosaic, then a weighted smooth fit.

    One location per 2x2 cell at the cell centre: the counts of each colour in the
    cell, the two greens averaged (the paper's one pixel of each colour per location),
    each colour fraction inverted alone (`paper_estimate`), and the model family of
    ``model0`` fitted to those per-pixel wavelengths with weights 1/σ².

    The misfit (``reduced_chi2``) compares each cell's observed colour fractions with
    the sensor's at the fitted wavelength of the cell centre, with the fractions'
    covariance from the counts' Poisson and additive variance; the residual the
    one-wavelength-per-cell approximation leaves on the noise-free cells of the fitted
    solution is subtracted first, so a frame that matches the sensor scatters about 1 by
    ``sqrt(2 / dof)`` and a sensor file that does not match the camera shows.

    Parameters
    ----------
    samples : `~specutils_colorcal.fit.samples.Samples`
        A Bayer frame's samples (two slots per column).
    sensor : `~specutils_colorcal.SensorResponse`
        With R, G and B columns.
    model0 : astropy model
        λ(x) family.
    reference : astropy model
        The reference solution (pixel -> Å), the starting point of every inversion.
    n_dispersion : int
    search_range : `~astropy.units.Quantity`
    """
    columns = tuple(dict.fromkeys(samples.colors))
    if len(columns) != 3:
        raise CalibrationError("method='paper' needs a sensor with R, G and B columns")
    full_sensor, sensor = sensor, sensor.select(columns)
    column_of_channel = np.array([columns.index(c) for c in samples.colors])
    k = len(columns)
    cells = _cells(samples, column_of_channel, n_dispersion, k)
    xc = cells.centre
    # the sensor's position term: the inversions in the table's wavelengths (the curves
    # at the chip's centre), the solution moved back by the shift common to the curves
    common = common_position_shift(full_sensor, columns, xc)
    lam_c = model_wavelengths(reference, xc) - common
    est = paper_estimate(sensor, cells.counts, lam_c * u.AA, gain=samples.gain,
                         search_range=search_range)
    lam_k = est.wavelength.to_value(u.AA)
    sig_k = est.sigma_wavelength.to_value(u.AA)
    ok = np.isfinite(lam_k) & np.isfinite(sig_k) & (sig_k > 0)
    xs = np.broadcast_to(xc, lam_k.shape)[ok]
    w = 1.0 / sig_k[ok] ** 2
    theta, B, ata = _weighted_fit(model0, xs, lam_k[ok], w)
    model = with_parameters(model0, theta)

    def refit(counts):
        lam = paper_estimate(sensor, counts, lam_c * u.AA, gain=samples.gain,
                             search_range=search_range).wavelength.to_value(u.AA)[ok]
        use = np.isfinite(lam)
        if use.sum() <= len(theta):  # nothing to refit: no correction
            return model
        return with_parameters(model0, _weighted_fit(model0, xs[use], lam[use], w[use])[0])

    red_chi2, dof = _cell_chi2(cells, sensor, model0, model, refit)
    color_row = np.broadcast_to(np.arange(k)[:, None], lam_k.shape)[ok]
    sensitivity = paper_sensitivity(full_sensor, columns, lam_k[ok], color_row, B, w, ata,
                                    model, n_dispersion)
    if np.any(common):
        moved = (lam_k + np.broadcast_to(common, lam_k.shape))[ok]
        model = with_parameters(model0, _weighted_fit(model0, xs, moved, w)[0])
    return PaperCellFit(model, np.linalg.inv(ata), red_chi2, sensitivity, dof)


#: The largest difference (Å) between a curve's position shift and the curves' common
#: one that ``method="paper"`` leaves out without a warning.
PAPER_POSITION_TOLERANCE = 0.01


def common_position_shift(sensor, columns, x) -> np.ndarray:
    """The shift (Å) common to the curves ``columns`` of the sensor's position term at
    the positions ``x`` (zeros without a term), the one part the paper's estimator
    applies: each colour fraction inverted alone at one location per cell cannot hold a
    shift per curve. A warning when the curves' shifts differ by more than
    `PAPER_POSITION_TOLERANCE`.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import SensorResponse
    >>> from specutils_colorcal.sensor.position import PositionResponse
    >>> s = SensorResponse.builtin("kai11002-like")
    >>> s = s.with_position(PositionResponse.quadratic(4 * u.AA, n_pixels=11))
    >>> common_position_shift(s, "RGB", [0.0, 5.0]).tolist()
    [4.0, 0.0]
    """
    x = np.asarray(x, dtype=float)
    position = sensor.position
    if position is None:
        return np.zeros(x.shape)
    shifts = np.stack([position.shift_angstrom(x, c) for c in columns])
    common = shifts.mean(axis=0)
    spread = float(np.max(np.abs(shifts - common))) if shifts.size else 0.0
    if spread > PAPER_POSITION_TOLERANCE:
        warn(f"method='paper' applies only the part of {sensor.label}'s position term common "
             f"to the curves (one location per cell, each colour inverted alone); the "
             f"curves' own shifts, up to {spread:.3g} Angstrom from it, are left out: use "
             "method='forward' for the whole term")
    return common
