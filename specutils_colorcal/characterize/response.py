"""Smooth per-colour response models from a continuum (or the arc's lines).

Steps 2-4 of `specutils_colorcal.characterize.characterize_sensor`: the continuum's
colour counts per Å, a weighted least-squares cubic B-spline per colour with the knot
spacing chosen by generalised cross-validation (GCV), the colour fractions formed from
the smooth models with first-order uncertainties, and the
`CharacterizationResult`; and the arc-lines-only fallback (`from_lines`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import astropy.units as u
import numpy as np
from scipy.interpolate import BSpline

from .._utils.validation import as_quantity, positive_float, positive_int
from .._utils.warn import warn
from ..exceptions import CalibrationError, FrameError
from ..lamps.photons import blackbody_photons
from ..sensor import SensorResponse
from ..sensor.uncertainty import ERR_CORRELATION_KEY, SCALE_ERR_KEY
from .arc import COLORS, ArcSolution, flat_samples, sorted_by_wavelength

__all__ = ["ColorSpline", "CharacterizationResult", "spline_fit", "choose_spacing",
           "lamp_function", "wavelength_grid", "correlation_length", "fraction_from_splines",
           "continuum_samples", "column_table", "from_continuum", "from_lines",
           "KNOT_SPACINGS"]

KNOT_SPACINGS = (20.0, 28.0, 40.0, 56.0, 80.0, 110.0, 160.0, 220.0, 320.0, 450.0)


@dataclasses.dataclass(frozen=True)
class ColorSpline:
    """A weighted LSQ cubic B-spline (knots ``t``, coefficients, covariance)."""

    t: np.ndarray
    coef: np.ndarray
    cov: np.ndarray

    def basis(self, lam):
        lam = np.asarray(lam, dtype=float)
        inside = (lam >= self.t[0]) & (lam <= self.t[-1])
        return BSpline.design_matrix(lam, self.t, 3, extrapolate=not inside.all()).toarray()

    def value_and_var(self, lam, blur=None):
        """Value and variance at ``lam``; with ``blur`` (σ²/2 of a Gaussian, Å², per
        λ) those of the curve a Gaussian of that σ would blur into this one, to second
        order: ``S - σ²/2 S''``."""
        B = self.basis(lam)
        if blur is not None:
            second = BSpline(self.t, np.eye(self.coef.size), 3, extrapolate=True)
            B = B - np.asarray(blur)[:, None] * second.derivative(2)(np.asarray(lam, float))
        return B @ self.coef, np.einsum("ij,jk,ik->i", B, self.cov, B)


@dataclasses.dataclass(frozen=True)
class CharacterizationResult:
    """A characterised sensor response and everything needed to judge it.

    Attributes
    ----------
    sensor : `~specutils_colorcal.SensorResponse`
        The response on a regular grid, with ``<colour>_err`` uncertainties. Columns
        are relative QE (largest value 1) when ``absolute``, else colour fractions.
    absolute : bool
        True when the lamp spectrum was known (QE columns), False (fraction columns).
    method : str
        ``"continuum"`` (the free fit), ``"prior"`` (a prior curve refined in place)
        or ``"arc-lines"`` (the fallback).
    arc_solution : ArcSolution
    wavelength : `~astropy.units.Quantity`
        The regular grid (vacuum Å).
    fraction, fraction_uncertainty : numpy.ndarray, shape (3, n_grid)
        F_c on the grid (R, G, B) and its 1-sigma uncertainty.
    smoothing : dict
        ``knot_spacing`` (Quantity, Å) chosen, ``criterion`` ("GCV" or "user"), the
        ``candidates`` tried and their ``scores``.
    measurements : `~astropy.table.Table`
        Per-column (continuum) or per-line (fallback) measurements for QA: position,
        wavelength, the colour fractions measured there (the missing colour of a
        column from its neighbours' average) and the smooth model's value.
    n_exposures : int
        Continuum exposures combined.
    n_masked : int
        Continuum colour samples dropped (saturated or non-finite pixels).
    refinement : dict or None
        With a prior: its name, the fitted wavelength shift of each channel (Å, with
        its error), the correction's prior and the fit's reduced chi-square.
    """

    sensor: SensorResponse
    absolute: bool
    method: str
    arc_solution: ArcSolution
    wavelength: u.Quantity
    fraction: np.ndarray
    fraction_uncertainty: np.ndarray
    smoothing: dict
    measurements: object
    n_exposures: int
    n_masked: int
    refinement: dict | None = None
    _splines: tuple = dataclasses.field(repr=False, default=())
    _norm: Callable | None = dataclasses.field(repr=False, default=None)
    _sampler: Callable | None = dataclasses.field(repr=False, default=None)
    _prior: object = dataclasses.field(repr=False, default=None)

    @property
    def colors(self) -> tuple[str, ...]:
        return COLORS

    @property
    def lines(self):
        """Every line of every arc's list: used or rejected, and why (an astropy Table,
        see `ArcSolution.lines <specutils_colorcal.characterize.ArcSolution>`)."""
        return self.arc_solution.lines

    @property
    def constrained_range(self) -> u.Quantity:
        """Bluest and reddest wavelength of the lines used: where lines constrain λ(x)."""
        return self.arc_solution.constrained_range

    def summary(self) -> dict:
        """Plain-type summary (for ``--json`` and logs)."""
        lam = self.wavelength.to_value(u.AA)
        lo, hi = self.constrained_range.to_value(u.AA)
        out = {"method": self.method, "absolute": self.absolute,
               "wavelength_range_angstrom": [float(lam[0]), float(lam[-1])],
               "constrained_range_angstrom": [float(lo), float(hi)],
               "n_grid": int(lam.size), "n_exposures": self.n_exposures,
               "n_masked": self.n_masked,
               "knot_spacing_angstrom": float(self.smoothing["knot_spacing"].to_value(u.AA)),
               "smoothing_criterion": self.smoothing["criterion"],
               "median_fraction_uncertainty": float(np.median(self.fraction_uncertainty)),
               "arc": self.arc_solution.summary()}
        if self.refinement is not None:
            out["refinement"] = self.refinement
        return out

    def sample_responses(self, n: int, *, seed=None) -> list[SensorResponse]:
        """Responses redrawn within the characterisation's uncertainty.

        Each draw takes every colour's spline coefficients from their joint normal
        distribution (so the errors are correlated along λ, as they are) and shifts
        the wavelength scale by a draw of the arc solution's coefficients. Use them
        to propagate the characterisation's error into a calibration.
        """
        n = positive_int(n, "n")
        rng = np.random.default_rng(seed)
        if self._sampler is not None:
            return [self._sampler(rng) for _ in range(n)]
        lam = self.wavelength.to_value(u.AA)
        arc = self.arc_solution
        x_of_lam = np.interp(lam, *sorted_by_wavelength(arc.wavelength().value,
                                                        np.arange(arc.n_pixels)))
        A = np.vander(x_of_lam - arc.ref_pixel, arc.degree + 1, increasing=True)
        out = []
        for _ in range(n):
            dcoef = rng.multivariate_normal(np.zeros(arc.degree + 1), arc.covariance)
            shifted = lam - A @ dcoef
            curves = []
            for spl in self._splines:
                coef = rng.multivariate_normal(spl.coef, spl.cov)
                curves.append(spl.basis(shifted) @ coef)
            curves = np.clip(np.array(curves), 0.0, None)
            if self.absolute:
                curves = curves / self._norm(shifted)[None, :]
            else:
                curves = curves / curves.sum(axis=0, keepdims=True)
            curves = np.clip(curves, 1e-12, None)
            out.append(SensorResponse(self.wavelength, dict(zip(COLORS, curves)),
                                      name=f"{self.sensor.name} (redrawn)",
                                      meta=self.sensor.meta))
        return out

    def plot_qa(self, *, figure=None):
        """QA figure: the curves with their error bands, the line residuals against
        wavelength (every frame, rejected lines marked), the measured colour fractions
        against the model; the span constrained by lines shaded in each panel
        (`specutils_colorcal.characterize.qa.qa_figure`).

        Returns
        -------
        `matplotlib.figure.Figure`
        """
        from .qa import qa_figure

        return qa_figure(self, figure=figure)

    def plot(self, *, figure=None):
        """QA figure: arc-fit residuals, F_c(λ) with its band, fraction residuals.

        Returns
        -------
        `matplotlib.figure.Figure`
        """
        from .._utils.optional import figure_class

        Figure = figure_class("the characterisation figure (CharacterizationResult.plot)")
        fig = Figure(figsize=(8, 9)) if figure is None else figure
        ax1, ax2, ax3 = fig.subplots(3, 1)
        arc = self.arc_solution
        keep = ~arc.clipped
        ax1.axhline(0.0, color="0.6", lw=0.8)
        ax1.plot(arc.line_wavelengths[keep], arc.residuals[keep], "o", ms=4, label="used")
        if arc.clipped.any():
            ax1.plot(arc.line_wavelengths[~keep], arc.residuals[~keep], "x", color="C3",
                     label="clipped")
        ax1.set_xlabel("wavelength (Å)")
        ax1.set_ylabel("arc residual (Å)")
        ax1.set_title(f"arc solution: degree {arc.degree}, {arc.n_lines} lines, "
                      f"RMS {arc.rms.to_value(u.AA):.4f} Å")
        ax1.legend(loc="best", fontsize="small")
        lam = self.wavelength.to_value(u.AA)
        colours = {"R": "C3", "G": "C2", "B": "C0"}
        meas = self.measurements
        for i, c in enumerate(COLORS):
            f, s = self.fraction[i], self.fraction_uncertainty[i]
            ax2.fill_between(lam, f - 2 * s, f + 2 * s, color=colours[c], alpha=0.3, lw=0)
            ax2.plot(lam, f, color=colours[c], lw=1, label=f"F_{c} (band: 2 sigma)")
            ax3.plot(meas["wavelength"], meas[f"F_{c}"] - meas[f"model_{c}"], ".", ms=1.5
                     if self.method == "continuum" else 5, color=colours[c], alpha=0.5)
            ax3.fill_between(lam, -2 * s, 2 * s, color=colours[c], alpha=0.15, lw=0)
        ax2.set_ylabel("colour fraction")
        ax2.set_xlabel("wavelength (Å)")
        ax2.set_title(f"{self.method}: knot spacing "
                      f"{self.smoothing['knot_spacing'].to_value(u.AA):g} Å "
                      f"({self.smoothing['criterion']})")
        ax2.legend(loc="best", fontsize="small")
        ax3.axhline(0.0, color="0.6", lw=0.8)
        ax3.set_ylabel("measured - model")
        ax3.set_xlabel("wavelength (Å)")
        fig.tight_layout()
        return fig


# ====================================================================== helpers


def spline_fit(lam, y, var, spacing, lo, hi):
    """Weighted LSQ cubic B-spline with knots every ``spacing`` Å on [lo, hi]."""
    n_int = max(int(np.floor((hi - lo) / spacing)) - 1, 0)
    inner = np.linspace(lo, hi, n_int + 2)[1:-1]
    t = np.concatenate([[lo] * 4, inner, [hi] * 4])
    B = BSpline.design_matrix(lam, t, 3).toarray()
    w = 1.0 / var
    BtW = B.T * w
    M = BtW @ B
    p = M.shape[0]
    if np.linalg.matrix_rank(M) < p:
        return None
    cov = np.linalg.inv(M)
    coef = cov @ (BtW @ y)
    rss = float(np.sum(w * (y - B @ coef) ** 2))
    n = y.size
    if n <= p:
        return None
    gcv = n * rss / (n - p) ** 2
    chi2 = rss / (n - p)
    return ColorSpline(t=t, coef=coef, cov=cov * max(chi2, 1.0)), gcv, chi2


def choose_spacing(data, lo, hi, smoothing, *, spacings=KNOT_SPACINGS):
    """Fit every colour at each candidate spacing; the smallest summed GCV wins."""
    if smoothing is not None:
        spacing = as_quantity(smoothing, u.AA, "smoothing").value
        spacing = positive_float(float(spacing), "smoothing")
        fits = [spline_fit(*d, spacing, lo, hi) for d in data]
        if any(f is None for f in fits):
            raise CalibrationError(f"smoothing {spacing:g} Angstrom leaves too few samples "
                                   "per spline coefficient; use a larger knot spacing")
        return spacing, fits, {"criterion": "user", "candidates": [spacing], "scores": [np.nan]}
    best, tried, scores = None, [], []
    for spacing in spacings:
        if spacing > (hi - lo):
            break
        fits = [spline_fit(*d, spacing, lo, hi) for d in data]
        if any(f is None for f in fits):
            continue
        score = float(sum(f[1] for f in fits))
        tried.append(spacing)
        scores.append(score)
        if best is None or score < best[0]:
            best = (score, spacing, fits)
    if best is None:
        raise CalibrationError("too few measurements for a smooth response model")
    return best[1], best[2], {"criterion": "GCV", "candidates": tried, "scores": scores}


def lamp_function(lamp_temperature, lamp_spectrum):
    """Relative photon spectrum f(λ Å) -> array, or None."""
    if lamp_temperature is not None and lamp_spectrum is not None:
        raise TypeError("give lamp_temperature or lamp_spectrum, not both")
    if lamp_temperature is not None:
        temp = as_quantity(lamp_temperature, u.K, "lamp_temperature",
                           equivalencies=u.temperature())
        return lambda lam: blackbody_photons(np.asarray(lam) * u.AA, temp)
    if lamp_spectrum is not None:
        if not callable(lamp_spectrum):
            raise TypeError("lamp_spectrum must be a callable f(wavelength Quantity) -> array")

        def f(lam):
            values = np.asarray(lamp_spectrum(np.asarray(lam) * u.AA), dtype=float)
            if values.shape != np.shape(lam) or not np.all(np.isfinite(values)) or \
                    np.any(values <= 0):
                raise ValueError("lamp_spectrum must return finite positive values, one per "
                                 "wavelength")
            return values
        return f
    return None


# ====================================================================== arc solution


def correlation_length(splines, grid) -> float:
    """The correlation length (Å) of the splines' errors on ``grid``.

    The Gaussian correlation ``exp(-d² / (2 L²))`` with the same integral over the lag
    ``d`` as the errors' mean correlation (over all colours and positions): a
    B-spline's errors are anti-correlated beyond about one knot spacing, and matching
    the integral keeps what an average over many wavelengths - a zero point - sees of
    them. What a sensor file records as ``err_correlation_length``.
    """
    step = float(np.median(np.diff(grid)))
    lengths = []
    for spl in splines:
        B = spl.basis(grid)
        cov = B @ spl.cov @ B.T
        sd = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
        corr = cov / np.outer(sd, sd)
        mean = np.array([np.mean(np.diagonal(corr, k)) for k in range(grid.size // 2)])
        integral = step * (1.0 + 2.0 * np.sum(mean[1:]))
        lengths.append(max(integral, 0.0) / np.sqrt(2.0 * np.pi))
    return float(np.mean(lengths))


def wavelength_grid(lo, hi, step):
    first = np.ceil(lo / step) * step
    grid = np.arange(first, hi + 1e-9, step)
    if grid.size < 4:
        raise CalibrationError(f"the measured range {lo:.1f}-{hi:.1f} Angstrom holds fewer "
                               f"than 4 grid steps of {step:g} Angstrom; use a smaller grid_step")
    return grid


def fraction_from_splines(splines, lam, arc_var_lam, blur=None):
    """F_c and its 1-sigma uncertainty from per-colour spline models S_c(λ) (with
    ``blur``, σ²/2 per λ, the line-spread function's blur removed); NaN where no colour's
    spline is above zero."""
    vals, vars_ = zip(*(s.value_and_var(lam, blur) for s in splines))
    S, V = np.clip(np.array(vals), 0.0, None), np.array(vars_)
    T = S.sum(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):  # T = 0: F is NaN, as it says
        F = S / T
        var_f = np.empty_like(F)
        for c in range(3):
            d = (np.eye(3)[c][:, None] - F[c][None, :]) / T[None, :]
            var_f[c] = np.sum(d**2 * V, axis=0)
        h = 0.5
        Fp = np.array([s.value_and_var(lam + h)[0] for s in splines])
        Fm = np.array([s.value_and_var(lam - h)[0] for s in splines])
        dF = (Fp / Fp.sum(0) - Fm / Fm.sum(0)) / (2 * h)
    var_f = var_f + dF**2 * arc_var_lam[None, :]
    return S, V, F, np.sqrt(var_f)


def continuum_samples(ex):
    """Flattened continuum samples and the mask of complete ones (checked, warned)."""
    x, colour, counts, npix, full = (a.ravel() for a in flat_samples(ex))
    finite = np.isfinite(counts) & (npix > 0)
    complete = finite & (npix == full) & (full > 0)
    n_masked = int(np.count_nonzero(~complete))
    for c in range(3):
        total = np.count_nonzero(colour == c)
        bad = np.count_nonzero((colour == c) & ~complete)
        if bad > 0.5 * total:
            raise FrameError(f"{bad} of {total} {COLORS[c]} samples of the continuum hold "
                             "saturated or non-finite pixels; expose it less (or mask fewer)")
    if n_masked:
        warn(f"{n_masked} continuum colour samples (of {counts.size}) hold saturated "
             "or non-finite pixels and were dropped")
    return x, colour, counts, npix, complete, n_masked


def column_table(ex, xs, cs, ys, arc, model_fractions):
    """Per-column QA: the measured fractions (the missing colour from its neighbours)
    beside the model's (``model_fractions``, shape (3, n columns))."""
    from astropy.table import Table

    xs = xs.astype(int)
    col_counts = np.full((3, ex.n_dispersion), np.nan)
    for c in range(3):
        sel = cs == c
        acc = np.zeros(ex.n_dispersion)
        cnt = np.zeros(ex.n_dispersion)
        np.add.at(acc, xs[sel], ys[sel])
        np.add.at(cnt, xs[sel], 1.0)
        have = cnt > 0
        row = np.where(have, acc / np.where(have, cnt, 1), np.nan)
        neigh = 0.5 * (np.roll(row, 1) + np.roll(row, -1))
        neigh[[0, -1]] = np.nan
        col_counts[c] = np.where(have, row, neigh)
    xcol = np.arange(ex.n_dispersion, dtype=float)
    meas = Table({"x": xcol, "wavelength": arc.wavelength(xcol).value * u.AA})
    with np.errstate(invalid="ignore", divide="ignore"):
        fcol = col_counts / col_counts.sum(axis=0)
    for c, name in enumerate(COLORS):
        meas[f"F_{name}"] = fcol[c]
        meas[f"model_{name}"] = model_fractions[c]
    return meas


def _blur(arc, grid):
    """σ²/2 (Å²) of the line-spread function at ``grid`` (None without a measured LSF)."""
    if arc.lsf_fwhm is None:
        return None
    x_grid = np.interp(grid, *sorted_by_wavelength(arc.wavelength().value,
                                                   np.arange(arc.n_pixels, dtype=float)))
    sigma = float(arc.lsf_fwhm.to_value(u.pix)) / 2.3548 * np.abs(arc.dispersion(x_grid).value)
    return 0.5 * sigma**2


def from_continuum(ex, samples, arc, lamp, smoothing, step, gain, rn, n_exp, meta, label):
    """The free fit: per-colour splines of the continuum's counts per Å (GCV knots)."""
    x, colour, counts, npix, complete, n_masked = samples
    lam = arc.wavelength(x).to_value(u.AA)
    disp = np.abs(arc.dispersion(x).value)
    var = (np.maximum(counts, 0.0) / gain + npix * ((rn / gain) ** 2 + 1.0 / 12.0)) / n_exp
    y, vy = counts / disp, var / disp**2
    lo, hi = float(lam.min()), float(lam.max())
    data = [(lam[complete & (colour == c)], y[complete & (colour == c)],
             vy[complete & (colour == c)]) for c in range(3)]
    data = [tuple(a[np.argsort(d[0])] for a in d) for d in data]
    spacing, fits, info = choose_spacing(data, lo, hi, smoothing)
    splines = tuple(f[0] for f in fits)
    grid = wavelength_grid(lo, hi, step)
    x_grid = np.interp(grid, *sorted_by_wavelength(arc.wavelength().value,
                                                   np.arange(arc.n_pixels, dtype=float)))
    arc_var = arc.wavelength_uncertainty(x_grid).value ** 2
    blur = _blur(arc, grid)
    S, V, F, sF = fraction_from_splines(splines, grid, arc_var, blur)
    if blur is not None:
        meta = {**meta, "lsf_removed": "to second order, S - sigma^2/2 S''"}
    norm = None
    if lamp is not None:
        shape = lamp(grid)
        peak = float(np.max(S / shape[None, :]))

        def norm(lam_aa, _peak=peak):  # noqa: F811 - the lamp's QE normalisation, else None
            return lamp(lam_aa) * _peak
        qe = S / norm(grid)[None, :]
        qe_err = np.sqrt(V) / norm(grid)[None, :]
    else:
        qe, qe_err = F, sF
    qe = np.clip(qe, 1e-12, None)
    # The errors' correlation along λ (the splines'), and - for QE normalised by the
    # lamp, whose errors leave the arc's out - the arc's wavelength-scale error; the
    # colour fractions' errors (no lamp) hold the arc's already.
    err_meta = {ERR_CORRELATION_KEY: f"{correlation_length(splines, grid):.6g} Angstrom"}
    if lamp is not None:
        err_meta[SCALE_ERR_KEY] = f"{float(np.sqrt(np.mean(arc_var))):.6g} Angstrom"
    sensor = SensorResponse(grid * u.AA, dict(zip(COLORS, qe)), name=label,
                            uncertainty=dict(zip(COLORS, qe_err)),
                            meta={**meta, "knot_spacing_angstrom": spacing,
                                  "smoothing": info["criterion"], "n_exposures": n_exp,
                                  **err_meta})
    lam_col = arc.wavelength(np.arange(ex.n_dispersion, dtype=float)).value
    model_col = np.array([sp.value_and_var(lam_col)[0] for sp in splines])
    meas = column_table(ex, x[complete], colour[complete], y[complete], arc,
                        model_col / model_col.sum(axis=0))
    smoothing_info = {"knot_spacing": spacing * u.AA, **info}
    return CharacterizationResult(sensor=sensor, absolute=lamp is not None, method="continuum",
                                  arc_solution=arc, wavelength=grid * u.AA, fraction=F,
                                  fraction_uncertainty=sF, smoothing=smoothing_info,
                                  measurements=meas, n_exposures=n_exp, n_masked=n_masked,
                                  _splines=splines, _norm=norm)


def from_lines(arc, features, smoothing, step, meta, label):
    """The arc-lines-only fallback: fractions at each isolated identified line."""
    from astropy.table import Table

    pix, wav, F, sF = [], [], [], []
    for feat in features:
        if feat.status != "measured" or feat.amp is None:
            continue
        amp, cov = feat.amp, feat.amp_cov
        T = amp.sum()
        if not np.all(amp > 0):
            continue
        f = amp / T
        J = (np.eye(3) - f[:, None]) / T  # dF_c/dA_k
        var = np.einsum("ck,kl,cl->c", J, cov, J)
        pix.append(feat.x)
        wav.append(feat.wavelength)
        F.append(f)
        sF.append(np.sqrt(var))
    if len(wav) < 6:
        raise CalibrationError(f"only {len(wav)} isolated arc lines with all three colours; "
                               "the arc-lines-only characterisation needs at least 6 "
                               "(give a continuum exposure)")
    wav, F, sF, pix = np.array(wav), np.array(F).T, np.array(sF).T, np.array(pix)
    order = np.argsort(wav)
    wav, F, sF, pix = wav[order], F[:, order], sF[:, order], pix[order]
    lo, hi = float(wav[0]), float(wav[-1])
    data = [(wav, F[c], np.maximum(sF[c], 1e-6) ** 2) for c in range(3)]
    spacings = tuple(s for s in (100.0, 140.0, 200.0, 280.0, 400.0, 560.0, 800.0)
                     if s <= hi - lo)
    spacing, fits, info = choose_spacing(data, lo, hi, smoothing, spacings=spacings)
    splines = tuple(f[0] for f in fits)
    # The grid reaches one knot spacing beyond the outermost lines (inside the arc's
    # range): the end polynomial pieces extrapolate there and their uncertainty grows.
    arc_lam = arc.wavelength().value
    grid = wavelength_grid(max(lo - spacing, float(arc_lam.min())), min(hi + spacing,
                                                                        float(arc_lam.max())), step)
    x_grid = np.interp(grid, *sorted_by_wavelength(arc_lam, np.arange(arc.n_pixels, dtype=float)))
    arc_var = arc.wavelength_uncertainty(x_grid).value ** 2
    _, _, Fg, sFg = fraction_from_splines(splines, grid, arc_var)
    sensor = SensorResponse(grid * u.AA, dict(zip(COLORS, np.clip(Fg, 1e-12, None))),
                            name=label, uncertainty=dict(zip(COLORS, sFg)),
                            meta={**meta, "knot_spacing_angstrom": spacing,
                                  "smoothing": info["criterion"], "n_exposures": 0,
                                  ERR_CORRELATION_KEY:
                                      f"{correlation_length(splines, grid):.6g} Angstrom"})
    meas = Table({"x": pix, "wavelength": wav * u.AA})
    model = np.array([s.value_and_var(wav)[0] for s in splines])
    model = model / model.sum(axis=0)
    for c, name in enumerate(COLORS):
        meas[f"F_{name}"] = F[c]
        meas[f"F_{name}_err"] = sF[c]
        meas[f"model_{name}"] = model[c]
    return CharacterizationResult(sensor=sensor, absolute=False, method="arc-lines",
                                  arc_solution=arc, wavelength=grid * u.AA, fraction=Fg,
                                  fraction_uncertainty=sFg,
                                  smoothing={"knot_spacing": spacing * u.AA, **info},
                                  measurements=meas, n_exposures=0, n_masked=0,
                                  _splines=splines, _norm=None)
