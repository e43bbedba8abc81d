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
from ..exceptions import CalibrationError
from ..fit.models import design_matrix, model_wavelengths, with_parameters
from ..fit.zero_point import C_M_S
from .precision import color_fraction_sigma
from .systematics import paper_sensitivity

__all__ = ["PaperEstimate", "paper_estimate", "PaperCellFit", "fit_paper_cells"]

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
    """The paper's estimator run on a Bayer mosaic's 2x2 cells, then a smooth fit."""

    model: object
    covariance: np.ndarray
    reduced_chi2: float
    #: How the parameters move with the sensor file's error modes (None: uncharacterised).
    sensitivity: object = None


def fit_paper_cells(samples, sensor, model0, reference, *, n_dispersion: int,
                    search_range) -> PaperCellFit:
    """The paper's estimator on the 2x2 cells of a mosaic, then a weighted smooth fit.

    One location per 2x2 cell at the cell centre: the counts of each colour in the
    cell, the two greens averaged (the paper's one pixel of each colour per location),
    each colour fraction inverted alone (`paper_estimate`), and the model family of
    ``model0`` fitted to those per-pixel wavelengths with weights 1/σ².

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
    n_cells = n_dispersion // 2
    k = len(columns)
    cell_sum = np.zeros((k, n_cells))
    cell_n = np.zeros((k, n_cells))
    cells = np.arange(n_cells)
    for slot in (0, 1):
        for parity in (0, 1):
            cols = cells * 2 + parity
            ci = column_of_channel[samples.color_index[slot, cols]]
            w = samples.weight[slot, cols]
            vals = np.where(w > 0, samples.counts[slot, cols] / np.where(w > 0, w, 1.0),
                            np.nan)
            np.add.at(cell_sum, (ci, cells), np.nan_to_num(vals))
            np.add.at(cell_n, (ci, cells), np.isfinite(vals))
    with np.errstate(invalid="ignore", divide="ignore"):
        cell_counts = cell_sum / cell_n
    xc = np.arange(n_cells) * 2 + 0.5
    lam_c = model_wavelengths(reference, xc)
    est = paper_estimate(sensor, cell_counts, lam_c * u.AA, gain=samples.gain,
                         search_range=search_range)
    lam_k = est.wavelength.to_value(u.AA)
    sig_k = est.sigma_wavelength.to_value(u.AA)
    ok = np.isfinite(lam_k) & np.isfinite(sig_k) & (sig_k > 0)
    xs = np.broadcast_to(xc, lam_k.shape)[ok]
    w = 1.0 / sig_k[ok] ** 2
    B = design_matrix(model0, xs)
    ata = (B * w[:, None]).T @ B
    theta = np.linalg.solve(ata, (B * w[:, None]).T @ lam_k[ok])
    resid = (lam_k[ok] - B @ theta) / sig_k[ok]
    red_chi2 = float(np.sum(resid**2) / max(resid.size - theta.size, 1))
    model = with_parameters(model0, theta)
    color_row = np.broadcast_to(np.arange(k)[:, None], lam_k.shape)[ok]
    sensitivity = paper_sensitivity(full_sensor, columns, lam_k[ok], color_row, B, w, ata,
                                    model, n_dispersion)
    return PaperCellFit(model, np.linalg.inv(ata), red_chi2, sensitivity)
