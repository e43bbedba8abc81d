"""Sensor characterisation: measure a colour sensor's F_c(λ) from an arc and a continuum.

The paper's Section 2: the method needs each colour's response far more precisely
than manufacturers publish it, so it is measured once, on any spectrograph with a
traditional calibration. `characterize_sensor` does this in four steps.

1. **Arc wavelength solution** (specreduce's `~specreduce.wavecal1d.WavelengthCalibration1D`).
   The arc's colour samples are summed per column over the rows of both colours.
   On a Bayer mosaic that sum alternates between two colour pairs (R+G, G+B on
   RGGB), which modulates an arc line's profile; with a continuum exposure the
   colour-summed arc is divided by the colour-summed continuum at the same column,
   which removes the modulation exactly (both see the same pair of colours). Lines
   are found by specreduce, a first solution by its global line matching
   (``fit_dispersion``), then every line's centre is refined by a joint fit of its
   samples - each at its own column, with one pixel-integrated Gaussian profile and
   one amplitude per colour - and the final polynomial is fitted by specreduce's
   ``fit_lines`` to these centres with 3-sigma clipping. Its RMS is reported.
2. **Colour counts of the continuum** (several exposures combined with ccdproc's
   `~ccdproc.Combiner`): every sample keeps its own column, mapped to wavelength
   through the arc solution and divided by the dispersion ``|dλ/dx|``.
3. **Smooth per-colour models**. Each column holds only two colours, so a colour
   fraction needs the third from neighbouring columns. Rather than interpolate
   counts between columns (which correlates neighbouring fractions and biases them
   by the curvature of the response), each colour's counts per Å, S_c(λ), are fitted
   by a weighted least-squares cubic B-spline; F_c = S_c / Σ S_n is then formed from
   the smooth models, at any λ. The knot spacing - the smoothing - is chosen from
   the data by generalised cross-validation (GCV) over a ladder of spacings, and
   reported (`CharacterizationResult.smoothing`). Because the fit is linear, the
   coefficients' covariance is exact; uncertainties of F_c follow by first-order
   propagation (the colours are independent pixels), plus the arc solution's own
   wavelength uncertainty times dF_c/dλ. The ratio of smooth models has a bias of
   order Var(S)/S², below 1e-6 here, and the spline's smoothing bias is what GCV
   balances against the noise; the tests check both against the truth.
4. **Output**. With a known lamp spectrum (blackbody ``lamp_temperature``, in
   photon units via astropy's `~astropy.modeling.physical_models.BlackBody`, or a
   ``lamp_spectrum`` callable), QE_c(λ) ∝ S_c(λ) / lamp(λ) on a common relative scale
   (the largest value is 1); without it, the columns are the colour fractions
   themselves (they sum to 1 at every wavelength, meta ``quantity: color_fraction``),
   which is all a `~specutils_colorcal.ColorFractionCalibrator` needs (Eq. 2 of a
   table whose columns sum to 1 returns the columns).

**Arc-lines-only fallback** (``continuum=None``): the paper's variant. The per-colour
amplitudes of each isolated identified line (the joint fit of step 1) give F_c at
that line's wavelength with its covariance; a weighted regression spline through
them (knots again by GCV) interpolates between lines, and extrapolates by at most
one knot spacing beyond the outermost lines (inside the arc's range), where its
propagated uncertainty grows. It is much less precise than
the continuum (tens of points instead of thousands); both report their uncertainty.

Bad input: an arc with too few matched lines for the degree, a line list that does
not overlap the arc, arc and continuum of different shape or CFA pattern raise
clear errors. Saturated or NaN pixels of the continuum are **masked**: a colour
sample with any excluded pixel is dropped (never rescaled), with a
`~specutils_colorcal.exceptions.ColorCalWarning` giving the count; more than half
of the samples of a colour dropped is an error.
"""

from __future__ import annotations

import contextlib
import dataclasses
import warnings
from collections.abc import Callable

import astropy.units as u
import numpy as np
from scipy.interpolate import BSpline
from scipy.optimize import least_squares

from ._validation import as_quantity, positive_float, positive_int
from .exceptions import CalibrationError, ColorCalWarning, FrameError
from .extract import ExtractedColors, extract_colors
from .linelists import line_list as _read_line_list
from .sensor import SensorResponse

__all__ = ["characterize_sensor", "CharacterizationResult", "ArcSolution"]

COLORS = ("R", "G", "B")
_COLOR_OF_LABEL = np.array([0, 1, 1, 2])  # LABELS R, G1, G2, B -> R, G, B
_KNOT_SPACINGS = (20.0, 28.0, 40.0, 56.0, 80.0, 110.0, 160.0, 220.0, 320.0, 450.0)


# ====================================================================== results
@dataclasses.dataclass(frozen=True)
class ArcSolution:
    """The arc lamp's wavelength solution λ(x) and its quality.

    Attributes
    ----------
    model : `~astropy.modeling.CompoundModel`
        ``Shift(-ref_pixel) | Polynomial1D(degree)``, pixel -> Å (specreduce's form).
    specreduce_solution : `~specreduce.wavesol1d.WavelengthSolution1D`
        The solution object returned by specreduce.
    degree : int
    ref_pixel : float
    covariance : numpy.ndarray
        Covariance of the polynomial coefficients (Å², from the line residuals).
    line_pixels, line_wavelengths, residuals : numpy.ndarray
        Refined centre (pixel), catalogue vacuum wavelength (Å) and fit residual (Å)
        of every line used; ``clipped`` flags those rejected by the 3-sigma clipping.
    clipped : numpy.ndarray of bool
    rms : `~astropy.units.Quantity`
        RMS of the residuals of the lines kept (Å).
    n_detected : int
        Lines specreduce found in the arc.
    n_pixels : int
    """

    model: object
    specreduce_solution: object
    degree: int
    ref_pixel: float
    covariance: np.ndarray
    line_pixels: np.ndarray
    line_wavelengths: np.ndarray
    residuals: np.ndarray
    clipped: np.ndarray
    rms: u.Quantity
    n_detected: int
    n_pixels: int

    @property
    def n_lines(self) -> int:
        """Lines used in the final fit."""
        return int(np.count_nonzero(~self.clipped))

    def wavelength(self, x=None) -> u.Quantity:
        """λ at pixel ``x`` (default every pixel)."""
        x = np.arange(self.n_pixels, dtype=float) if x is None else np.asarray(x, float)
        return np.asarray(self.model(x), dtype=float) * u.AA

    def dispersion(self, x=None) -> u.Quantity:
        """dλ/dx (Å per pixel) at ``x``."""
        x = np.arange(self.n_pixels, dtype=float) if x is None else np.asarray(x, float)
        c = self.model[1].parameters
        t = x - self.ref_pixel
        return sum(i * c[i] * t ** (i - 1) for i in range(1, c.size)) * (u.AA / u.pix)

    def wavelength_uncertainty(self, x=None) -> u.Quantity:
        """1-sigma uncertainty of λ(x) from the coefficient covariance (Å)."""
        x = np.arange(self.n_pixels, dtype=float) if x is None else np.asarray(x, float)
        A = np.vander(x - self.ref_pixel, self.degree + 1, increasing=True)
        return np.sqrt(np.einsum("ij,jk,ik->i", A, self.covariance, A)) * u.AA

    def summary(self) -> dict:
        """Plain-type summary (for JSON and metadata)."""
        return {"degree": self.degree, "n_detected": self.n_detected,
                "n_lines": self.n_lines, "n_clipped": int(self.clipped.sum()),
                "rms_angstrom": float(self.rms.to_value(u.AA)),
                "coefficients": [float(c) for c in self.model[1].parameters],
                "ref_pixel": float(self.ref_pixel)}


@dataclasses.dataclass(frozen=True)
class _ColorSpline:
    """A weighted LSQ cubic B-spline (knots ``t``, coefficients, covariance)."""

    t: np.ndarray
    coef: np.ndarray
    cov: np.ndarray

    def basis(self, lam):
        lam = np.asarray(lam, dtype=float)
        inside = (lam >= self.t[0]) & (lam <= self.t[-1])
        return BSpline.design_matrix(lam, self.t, 3, extrapolate=not inside.all()).toarray()

    def value_and_var(self, lam):
        B = self.basis(lam)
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
        ``"continuum"`` or ``"arc-lines"`` (the fallback).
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
    _splines: tuple = dataclasses.field(repr=False, default=())
    _norm: Callable | None = dataclasses.field(repr=False, default=None)

    @property
    def colors(self) -> tuple[str, ...]:
        return COLORS

    def summary(self) -> dict:
        """Plain-type summary (for ``--json`` and logs)."""
        lam = self.wavelength.to_value(u.AA)
        return {"method": self.method, "absolute": self.absolute,
                "wavelength_range_angstrom": [float(lam[0]), float(lam[-1])],
                "n_grid": int(lam.size), "n_exposures": self.n_exposures,
                "n_masked": self.n_masked,
                "knot_spacing_angstrom": float(self.smoothing["knot_spacing"].to_value(u.AA)),
                "smoothing_criterion": self.smoothing["criterion"],
                "median_fraction_uncertainty": float(np.median(self.fraction_uncertainty)),
                "arc": self.arc_solution.summary()}

    def sample_responses(self, n: int, *, seed=None) -> list[SensorResponse]:
        """Responses redrawn within the characterisation's uncertainty.

        Each draw takes every colour's spline coefficients from their joint normal
        distribution (so the errors are correlated along λ, as they are) and shifts
        the wavelength scale by a draw of the arc solution's coefficients. Use them
        to propagate the characterisation's error into a calibration.
        """
        n = positive_int(n, "n")
        rng = np.random.default_rng(seed)
        lam = self.wavelength.to_value(u.AA)
        arc = self.arc_solution
        x_of_lam = np.interp(lam, *_monotone(arc.wavelength().value, np.arange(arc.n_pixels)))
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

    def plot(self, *, figure=None):
        """QA figure: arc-fit residuals, F_c(λ) with its band, fraction residuals.

        Returns
        -------
        `matplotlib.figure.Figure`
        """
        from matplotlib.figure import Figure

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
def _monotone(lam, x):
    """(λ, x) sorted by increasing λ (for np.interp)."""
    order = np.argsort(lam)
    return lam[order], x[order]


def _frame_pattern(ccd, pattern, what):
    from .bayer import validate_pattern

    meta = getattr(ccd, "meta", {}) or {}
    if pattern is not None:
        return validate_pattern(pattern)
    if meta.get("BAYERPAT") is None:
        raise FrameError(f"the {what} frame has no BAYERPAT keyword; give pattern=")
    return validate_pattern(str(meta["BAYERPAT"]).strip())


def _check_frame(ccd, what):
    if not hasattr(ccd, "data") or not hasattr(ccd, "meta"):
        raise TypeError(f"the {what} must be a CCDData frame, got {type(ccd).__name__}")
    if np.ndim(ccd.data) != 2:
        raise FrameError(f"the {what} must be a 2-D raw mosaic, got shape {np.shape(ccd.data)}")


def _noise_keywords(ccd):
    from .io import detector_keywords

    values = detector_keywords(getattr(ccd, "meta", {}) or {})
    gain = values.get("gain")
    unit = getattr(ccd, "unit", None)
    if unit is not None and unit.is_equivalent(u.electron):
        gain = 1.0
    if gain is None:
        warnings.warn("no GAIN keyword; assuming 1 electron/ADU for the noise model",
                      ColorCalWarning, stacklevel=4)
        gain = 1.0
    return float(gain), float(values.get("read_noise") or 0.0), values.get("saturate")


def _combine(frames):
    """Average-combine continuum exposures with ccdproc's Combiner (masks honoured)."""
    from astropy.nddata import CCDData
    from ccdproc import Combiner

    if len(frames) == 1:
        return frames[0]
    prepared = []
    for f in frames:
        data = np.asarray(f.data, dtype=float)
        mask = ~np.isfinite(data)
        sat = (f.meta or {}).get("SATURATE")
        if sat is not None:
            mask |= data >= float(sat)
        if f.mask is not None:
            mask |= np.asarray(f.mask, dtype=bool)
        prepared.append(CCDData(np.where(mask, 0.0, data), unit=f.unit or u.adu,
                                mask=mask, meta=f.meta.copy()))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        combined = Combiner(prepared).average_combine()
    combined.meta = frames[0].meta.copy()
    # A pixel masked in any exposure is masked in the average (no rescaled sums).
    combined.mask = np.any([p.mask for p in prepared], axis=0)
    combined.meta["NCOMBINE"] = len(frames)
    return combined


def _samples(ex: ExtractedColors):
    """Flattened (x, colour index 0..2, counts, n_pixels, full slot) of a frame."""
    x = np.broadcast_to(ex.x, ex.counts.shape)
    colour = _COLOR_OF_LABEL[ex.label]
    full = np.max(ex.n_pixels, axis=1, keepdims=True)
    counts = ex.counts / np.where(ex.weight > 0, ex.weight, np.nan)
    return x, colour, counts, ex.n_pixels, np.broadcast_to(full, ex.n_pixels.shape)


def _gauss_pix(x, x0, sigma):
    from scipy.special import ndtr

    return ndtr((x + 0.5 - x0) / sigma) - ndtr((x - 0.5 - x0) / sigma)


def _fit_line(x, colour, counts, var, x0, sigma0):
    """Joint fit of one line: common centre and width, one amplitude per colour.

    Returns (x0, sigma, amplitudes (3,), amplitude covariance (3, 3), x0 error) or None.
    """
    present = np.unique(colour)
    if present.size < 3:
        return None
    w = 1.0 / np.sqrt(var)

    def design(p):
        prof = _gauss_pix(x, p[0], p[1])
        return np.stack([np.where(colour == k, prof, 0.0) for k in range(3)], axis=1)

    def resid(p):
        D = design(p)
        amp, *_ = np.linalg.lstsq(D * w[:, None], counts * w, rcond=None)
        return (counts - D @ amp) * w

    try:
        fit = least_squares(resid, [x0, sigma0], bounds=([x0 - 3, 0.3], [x0 + 3, 10.0]),
                            x_scale=[0.1, 0.1])
    except (ValueError, np.linalg.LinAlgError):
        return None
    if not fit.success:
        return None
    D = design(fit.x)
    Dw = D * w[:, None]
    amp, *_ = np.linalg.lstsq(Dw, counts * w, rcond=None)
    chi2 = float(np.sum(fit.fun**2)) / max(x.size - 5, 1)
    try:
        cov_amp = np.linalg.inv(Dw.T @ Dw) * max(chi2, 1.0)
        J = fit.jac
        cov_p = np.linalg.inv(J.T @ J) * max(chi2, 1.0)
    except np.linalg.LinAlgError:
        return None
    if not np.all(amp > 0):
        return None
    return float(fit.x[0]), float(fit.x[1]), amp, cov_amp, float(np.sqrt(cov_p[0, 0]))


def _spline_fit(lam, y, var, spacing, lo, hi):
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
    return _ColorSpline(t=t, coef=coef, cov=cov * max(chi2, 1.0)), gcv, chi2


def _choose_spacing(data, lo, hi, smoothing, *, spacings=_KNOT_SPACINGS):
    """Fit every colour at each candidate spacing; the smallest summed GCV wins."""
    if smoothing is not None:
        spacing = as_quantity(smoothing, u.AA, "smoothing").value
        spacing = positive_float(float(spacing), "smoothing")
        fits = [_spline_fit(*d, spacing, lo, hi) for d in data]
        if any(f is None for f in fits):
            raise CalibrationError(f"smoothing {spacing:g} Angstrom leaves too few samples "
                                   "per spline coefficient; use a larger knot spacing")
        return spacing, fits, {"criterion": "user", "candidates": [spacing], "scores": [np.nan]}
    best, tried, scores = None, [], []
    for spacing in spacings:
        if spacing > (hi - lo):
            break
        fits = [_spline_fit(*d, spacing, lo, hi) for d in data]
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


def _lamp_function(lamp_temperature, lamp_spectrum):
    """Relative photon spectrum f(λ Å) -> array, or None."""
    if lamp_temperature is not None and lamp_spectrum is not None:
        raise TypeError("give lamp_temperature or lamp_spectrum, not both")
    if lamp_temperature is not None:
        from .simulate import blackbody_photons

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
def _arc_spectrum(ex_arc, ex_cont, gain, rn):
    """Colour-summed 1-D arc flux and uncertainty per column (continuum-normalised)."""
    counts = np.where(np.isfinite(ex_arc.counts), ex_arc.counts, 0.0)
    flux = counts.sum(axis=0)
    var = np.maximum(flux, 0.0) / gain + ex_arc.n_pixels.sum(axis=0) * (rn / gain) ** 2 + 1.0
    if ex_cont is not None:
        cont = np.nansum(ex_cont.counts, axis=0)
        good = (cont > 0) & np.all(np.isfinite(ex_cont.counts), axis=0)
        norm = np.where(good, np.median(cont[good]) / np.where(good, cont, 1.0), 0.0)
        flux, var = flux * norm, var * norm**2
    return flux, np.sqrt(var)


def _arc_solution(ex_arc, flux, err, catalog, *, degree, reference, fwhm, noise_factor,
                  gain, rn):
    from astropy.nddata import StdDevUncertainty
    from specreduce.wavecal1d import WavelengthCalibration1D
    from specutils import Spectrum

    n = ex_arc.n_dispersion
    x = np.arange(n, dtype=float)
    spec = Spectrum(flux=flux * u.adu, spectral_axis=x * u.pix,
                    uncertainty=StdDevUncertainty(err))
    wc = WavelengthCalibration1D(arc_spectra=spec, line_lists=np.asarray(catalog, float),
                                 unit=u.AA)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # specutils' threshold and fit chatter
        try:
            wc.find_lines(fwhm, noise_factor=noise_factor)
        except ValueError as exc:
            raise CalibrationError(f"no arc lines found ({exc})") from None
    found = np.asarray(wc.observed_line_locations[0].data, dtype=float)
    found = np.sort(found[np.isfinite(found)])
    n_found = found.size
    need = degree + 2
    if n_found < need:
        raise CalibrationError(f"the arc shows {n_found} line(s); a degree-{degree} solution "
                               f"needs at least {need} (lower degree= or expose the arc longer)")
    cat_lo, cat_hi = float(np.min(catalog)), float(np.max(catalog))
    # Global search for the first solution (specreduce's differential evolution).
    if reference is not None:
        ref = as_quantity(reference, u.AA, "reference").value
        lo_ref, hi_ref = float(ref[0]), float(ref[-1])
        if max(lo_ref, hi_ref) < cat_lo or min(lo_ref, hi_ref) > cat_hi:
            raise CalibrationError(
                f"the line list covers {cat_lo:.1f}-{cat_hi:.1f} Angstrom (vacuum) but the arc "
                f"spans about {min(lo_ref, hi_ref):.1f}-{max(lo_ref, hi_ref):.1f} Angstrom; "
                "use a line list of this lamp covering the arc")
        centre = 0.5 * (lo_ref + hi_ref)
        disp = (hi_ref - lo_ref) / (n - 1)
        tries = [((centre - 0.02 * abs(hi_ref - lo_ref), centre + 0.02 * abs(hi_ref - lo_ref)),
                  tuple(sorted((0.95 * disp, 1.05 * disp))))]
    else:
        span = cat_hi - cat_lo
        dmax = 1.2 * span / (0.5 * n)
        tries = [((cat_lo, cat_hi), (0.05 * dmax, dmax)), ((cat_lo, cat_hi), (-dmax, -0.05 * dmax))]
    best = None
    pix_tol = 2.0
    search_degree = min(degree, 2)
    for wav_b, disp_b in tries:
        # specreduce derives the higher-order bounds from log10(mean dispersion), which is
        # NaN for a wavelength decreasing with x: give them explicitly (same formula on |d|).
        scale = np.log10(abs(float(np.mean(disp_b))))
        limits = [10 ** (scale - 2 * i) for i in range(2, search_degree + 1)]
        with warnings.catch_warnings(), _global_numpy_seed(20261213):
            warnings.simplefilter("ignore")
            sol = wc.fit_dispersion(wav_b, disp_b, degree=search_degree, popsize=20,
                                    higher_order_limits=limits or None,
                                    max_distance=5 * abs(np.mean(disp_b)), refine_fit=False)
        model = sol.p2w
        lam_found = np.asarray(model(found), dtype=float)
        d = np.min(np.abs(lam_found[:, None] - np.asarray(catalog)[None, :]), axis=1)
        disp_abs = abs(float(np.mean(disp_b)))
        n_match = int(np.sum(d < pix_tol * disp_abs))
        if best is None or n_match > best[0]:
            best = (n_match, model, disp_abs)
    n_match, model, disp_abs = best
    if n_match < need:
        raise CalibrationError(
            f"only {n_match} of the {n_found} arc lines match the line list "
            f"({cat_lo:.1f}-{cat_hi:.1f} Angstrom vacuum); a degree-{degree} solution needs "
            f"at least {need}; check the list belongs to this lamp and covers the arc (reference=)")
    return wc, found, model, disp_abs, n_found


@contextlib.contextmanager
def _global_numpy_seed(seed: int):
    """Seed numpy's global random state for a block, then restore it.

    specreduce's line search (`scipy.optimize.differential_evolution`) draws from the
    global state and takes no seed; this makes the arc solution reproducible without
    changing the caller's random state.
    """
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def _refine_centres(ex_arc, found, gain, rn, fwhm):
    """Per-line joint per-colour fits: refined centres and per-colour amplitudes."""
    x, colour, counts, npix, full = _samples(ex_arc)
    x, colour, counts, npix, full = (a.ravel() for a in (x, colour, counts, npix, full))
    ok = np.isfinite(counts) & (npix == full) & (npix > 0)
    sigma0 = fwhm / 2.3548
    half = max(3.0 * sigma0 + 1.5, 3.0)
    results = []
    for i, x0 in enumerate(found):
        # Skip blends: another detected line inside the window.
        others = np.delete(found, i)
        if others.size and np.min(np.abs(others - x0)) < 2 * half:
            results.append(None)
            continue
        sel = ok & (np.abs(x - x0) <= half)
        if np.count_nonzero(sel) < 8:
            results.append(None)
            continue
        c = counts[sel]
        var = np.maximum(c, 0.0) / gain + npix[sel] * (rn / gain) ** 2 + npix[sel] / 12.0 + 1.0
        results.append(_fit_line(x[sel], colour[sel], c, var, x0, sigma0))
    return results


def _final_arc_fit(wc, model, found, refined, catalog, disp_abs, degree, n, n_found):
    """Match refined centres to the catalogue and fit with specreduce's fit_lines."""
    cat = np.asarray(catalog, dtype=float)
    centres = np.array([r[0] if r is not None else f for r, f in zip(refined, found)])
    lam = np.asarray(model(centres), dtype=float)
    idx = np.argmin(np.abs(lam[:, None] - cat[None, :]), axis=1)
    dist = np.abs(lam - cat[idx])
    ok = dist < 2.0 * disp_abs
    # One observed line per catalogue line: keep the nearest.
    for j in np.unique(idx[ok]):
        same = np.flatnonzero(ok & (idx == j))
        if same.size > 1:
            ok[same[np.argsort(dist[same])[1:]]] = False
    pix, wav = centres[ok], cat[idx[ok]]
    line_ids = np.flatnonzero(ok)
    need = degree + 2
    if pix.size < need:
        raise CalibrationError(
            f"only {pix.size} of the {n_found} arc lines were identified in the line list "
            f"({cat.min():.1f}-{cat.max():.1f} Angstrom vacuum); a degree-{degree} solution "
            f"needs at least {need}: check the list belongs to this lamp and covers the arc, "
            "or lower degree=")
    clipped = np.zeros(pix.size, dtype=bool)
    for _ in range(5):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sol = wc.fit_lines(pix[~clipped], wav[~clipped], degree=degree,
                               refine_fit=False)
        resid = wav - np.asarray(sol.p2w(pix), dtype=float)
        rms = float(np.sqrt(np.mean(resid[~clipped] ** 2)))
        new = np.abs(resid) > 3.0 * max(rms, 1e-6)
        if (~new).sum() < need or np.array_equal(new, clipped):
            break
        clipped = new
    keep = ~clipped
    p = degree + 1
    A = np.vander(pix[keep] - wc.ref_pixel, p, increasing=True)
    dof = max(keep.sum() - p, 1)
    s2 = float(np.sum(resid[keep] ** 2)) / dof
    cov = np.linalg.inv(A.T @ A) * s2
    arc = ArcSolution(model=sol.p2w, specreduce_solution=sol, degree=degree,
                      ref_pixel=float(wc.ref_pixel), covariance=cov, line_pixels=pix,
                      line_wavelengths=wav, residuals=resid, clipped=clipped,
                      rms=rms * u.AA, n_detected=n_found, n_pixels=n)
    return arc, line_ids[keep]


# ====================================================================== main entry
def characterize_sensor(arc, continuum=None, *, line_list, lamp_temperature=None,
                        lamp_spectrum: Callable | None = None, pattern: str | None = None,
                        rows=None, reference: u.Quantity | None = None, degree: int = 3,
                        smoothing: u.Quantity | None = None, grid_step=5 * u.AA,
                        medium: str | None = None, line_fwhm: float = 3.0,
                        noise_factor: float = 5.0, dispersion_axis: int = 1,
                        name: str | None = None) -> CharacterizationResult:
    """Measure a colour sensor's response F_c(λ) from an arc and a continuum exposure.

    Parameters
    ----------
    arc : `~astropy.nddata.CCDData`
        Raw Bayer mosaic of an emission-line lamp (bias/dark subtracted).
    continuum : `~astropy.nddata.CCDData` or sequence of them, optional
        Raw mosaic(s) of a continuum lamp through the same setup; several are
        average-combined with ccdproc's `~ccdproc.Combiner`. Without it the
        arc-lines-only fallback is used.
    line_list : `~astropy.table.Table`, path or str
        The lamp's lines (see `specutils_colorcal.linelists.line_list`; e.g. ``"neon"``).
    lamp_temperature : `~astropy.units.Quantity`, optional
        Blackbody temperature of the continuum lamp: the output is relative QE.
    lamp_spectrum : callable, optional
        Relative photon spectrum of the continuum lamp ``f(wavelength) -> array``
        instead of a blackbody. Without either, the output holds colour fractions.
    pattern : str, optional
        CFA pattern (default each frame's ``BAYERPAT``).
    rows : slice or array of int, optional
        Cross-dispersion rows of the trace (default all).
    reference : `~astropy.units.Quantity`, optional
        Approximate wavelengths at the first and last pixel; narrows the arc's
        global line matching (default: search the line list's whole range).
    degree : int
        Polynomial degree of the arc solution.
    smoothing : `~astropy.units.Quantity`, optional
        Knot spacing of the response splines; default chosen by GCV.
    grid_step : `~astropy.units.Quantity`
        Step of the output wavelength grid.
    medium : {"vacuum", "air"}, optional
        Medium of the line list (default its meta, else vacuum). Output is vacuum.
    line_fwhm : float
        Approximate FWHM of the arc lines in pixels (line finding).
    noise_factor : float
        Detection threshold in units of the noise (specreduce ``find_lines``).
    dispersion_axis : int
        1: dispersion along columns (default), 0: along rows.
    name : str, optional
        Name of the characterised sensor.

    Returns
    -------
    CharacterizationResult

    Raises
    ------
    FrameError
        Frames of different shape or pattern, no pattern, too many masked samples.
    CalibrationError
        Too few arc lines for ``degree``, the line list not covering the arc.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import SensorResponse
    >>> from specutils_colorcal.linelists import line_list
    >>> from specutils_colorcal.simulate import (linear_reference, simulate_arc_frame,
    ...                                          simulate_bayer_frame)
    >>> from specutils_colorcal.characterize import characterize_sensor
    >>> truth = SensorResponse.builtin("kai11002-like")
    >>> lam = linear_reference(1500, 4500 * u.AA, 7200 * u.AA)
    >>> neon = line_list("neon")
    >>> arc = simulate_arc_frame(truth, lam, lines=neon["wavelength"].quantity, seed=1,
    ...                          n_rows=24, psf_sigma=1.2)
    >>> cont = simulate_bayer_frame(truth, lam, n_rows=24, temperature=3200 * u.K, seed=2)
    >>> res = characterize_sensor(arc.ccd, cont.ccd, line_list=neon,
    ...                           lamp_temperature=3200 * u.K, reference=[4500, 7200] * u.AA)
    >>> bool(res.arc_solution.rms < 0.05 * u.AA)
    True
    >>> err = res.sensor.color_fraction(6000 * u.AA, "G") - truth.color_fraction(6000 * u.AA, "G")
    >>> bool(abs(err) < 0.003)
    True
    """
    _check_frame(arc, "arc")
    degree = positive_int(degree, "degree", minimum=1)
    step = positive_float(float(as_quantity(grid_step, u.AA, "grid_step").value), "grid_step")
    if dispersion_axis not in (0, 1):
        raise ValueError(f"dispersion_axis must be 0 or 1, got {dispersion_axis!r}")
    lamp = _lamp_function(lamp_temperature, lamp_spectrum)
    lines = _read_line_list(line_list, medium=medium)
    catalog = np.asarray(lines["wavelength"].quantity.to_value(u.AA), dtype=float)
    arc_pattern = _frame_pattern(arc, pattern, "arc")
    frames = []
    if continuum is not None:
        frames = [continuum] if hasattr(continuum, "data") else list(continuum)
        if not frames:
            raise ValueError("continuum is an empty sequence; give a frame or None")
        for k, f in enumerate(frames):
            what = "continuum" if len(frames) == 1 else f"continuum #{k}"
            _check_frame(f, what)
            if np.shape(f.data) != np.shape(arc.data):
                raise FrameError(f"the arc has shape {np.shape(arc.data)} but the {what} "
                                 f"{np.shape(f.data)}; both must be taken on the same setup")
            pat = _frame_pattern(f, pattern, what)
            if pat != arc_pattern:
                raise FrameError(f"the arc's CFA pattern is {arc_pattern} but the {what}'s "
                                 f"{pat}; were they cropped or flipped differently?")
    elif lamp is not None:
        raise TypeError("lamp_temperature/lamp_spectrum describe a continuum lamp; give "
                        "continuum= too (the arc-lines-only fallback yields fractions)")
    gain, rn, _ = _noise_keywords(arc)
    fwhm = positive_float(line_fwhm, "line_fwhm")
    ex_arc = extract_colors(arc, pattern=arc_pattern, rows=rows,
                            dispersion_axis=dispersion_axis)
    ex_cont, n_exp = None, 0
    cont_gain, cont_rn = gain, rn
    if frames:
        cont_gain, cont_rn, _ = _noise_keywords(frames[0])
        combined = _combine(frames)
        n_exp = len(frames)
        ex_cont = extract_colors(combined, pattern=arc_pattern, rows=rows,
                                 dispersion_axis=dispersion_axis)
        samples = _continuum_samples(ex_cont)
    flux, err = _arc_spectrum(ex_arc, ex_cont, gain, rn)
    wc, found, model, disp_abs, n_found = _arc_solution(
        ex_arc, flux, err, catalog, degree=degree, reference=reference, fwhm=fwhm,
        noise_factor=noise_factor, gain=gain, rn=rn)
    refined = _refine_centres(ex_arc, found, gain, rn, fwhm)
    arc_sol, used = _final_arc_fit(wc, model, found, refined, catalog, disp_abs, degree,
                                   ex_arc.n_dispersion, n_found)
    meta = {"quantity": "relative_qe" if lamp is not None else "color_fraction",
            "medium": "vacuum", "characterized_from": "continuum" if frames else "arc-lines",
            "arc_rms_angstrom": float(arc_sol.rms.to_value(u.AA)),
            "arc_degree": degree, "arc_lines": arc_sol.n_lines,
            "line_list": str(lines.meta.get("source_name", "line list"))}
    if lamp_temperature is not None:
        meta["lamp_temperature_K"] = float(as_quantity(lamp_temperature, u.K, "t",
                                                       equivalencies=u.temperature()).value)
    label = name if name is not None else "characterized sensor"
    if frames:
        return _from_continuum(ex_cont, samples, arc_sol, lamp, smoothing, step, cont_gain, cont_rn,
                               n_exp, meta, label)
    return _from_lines(arc_sol, refined, used, smoothing, step, meta, label)


def _grid(lo, hi, step):
    first = np.ceil(lo / step) * step
    grid = np.arange(first, hi + 1e-9, step)
    if grid.size < 4:
        raise CalibrationError(f"the measured range {lo:.1f}-{hi:.1f} Angstrom holds fewer "
                               f"than 4 grid steps of {step:g} Angstrom; use a smaller grid_step")
    return grid


def _fraction_from_splines(splines, lam, arc_var_lam):
    """F_c and its 1-sigma uncertainty from per-colour spline models S_c(λ)."""
    vals, vars_ = zip(*(s.value_and_var(lam) for s in splines))
    S, V = np.clip(np.array(vals), 0.0, None), np.array(vars_)
    T = S.sum(axis=0)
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


def _continuum_samples(ex):
    """Flattened continuum samples and the mask of complete ones (checked, warned)."""
    x, colour, counts, npix, full = (a.ravel() for a in _samples(ex))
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
        warnings.warn(f"{n_masked} continuum colour samples (of {counts.size}) hold saturated "
                      "or non-finite pixels and were dropped", ColorCalWarning, stacklevel=4)
    return x, colour, counts, npix, complete, n_masked


def _from_continuum(ex, samples, arc, lamp, smoothing, step, gain, rn, n_exp, meta, label):
    from astropy.table import Table

    x, colour, counts, npix, complete, n_masked = samples
    lam = arc.wavelength(x).to_value(u.AA)
    disp = np.abs(arc.dispersion(x).value)
    var = (np.maximum(counts, 0.0) / gain + npix * ((rn / gain) ** 2 + 1.0 / 12.0)) / n_exp
    y, vy = counts / disp, var / disp**2
    lo, hi = float(lam.min()), float(lam.max())
    data = [(lam[complete & (colour == c)], y[complete & (colour == c)],
             vy[complete & (colour == c)]) for c in range(3)]
    data = [tuple(a[np.argsort(d[0])] for a in d) for d in data]
    spacing, fits, info = _choose_spacing(data, lo, hi, smoothing)
    splines = tuple(f[0] for f in fits)
    grid = _grid(lo, hi, step)
    x_grid = np.interp(grid, *_monotone(arc.wavelength().value,
                                        np.arange(arc.n_pixels, dtype=float)))
    arc_var = arc.wavelength_uncertainty(x_grid).value ** 2
    S, V, F, sF = _fraction_from_splines(splines, grid, arc_var)
    norm = None
    if lamp is not None:
        shape = lamp(grid)
        peak = float(np.max(S / shape[None, :]))

        def norm(lam_aa, _peak=peak):
            return lamp(lam_aa) * _peak
        qe = S / norm(grid)[None, :]
        qe_err = np.sqrt(V) / norm(grid)[None, :]
    else:
        qe, qe_err = F, sF
    qe = np.clip(qe, 1e-12, None)
    sensor = SensorResponse(grid * u.AA, dict(zip(COLORS, qe)), name=label,
                            uncertainty=dict(zip(COLORS, qe_err)),
                            meta={**meta, "knot_spacing_angstrom": spacing,
                                  "smoothing": info["criterion"], "n_exposures": n_exp})
    # Per-column QA: the measured fractions, the missing colour from neighbours.
    col_counts = np.full((3, ex.n_dispersion), np.nan)
    xs, cs, ys = x[complete].astype(int), colour[complete], y[complete]
    np.add.at(col_counts, (cs, xs), 0.0)
    for c in range(3):
        sel = cs == c
        acc = np.zeros(ex.n_dispersion)
        cnt = np.zeros(ex.n_dispersion)
        np.add.at(acc, xs[sel], ys[sel])
        np.add.at(cnt, xs[sel], 1.0)
        have = cnt > 0
        row = np.where(have, acc / np.where(have, cnt, 1), np.nan)
        missing = ~have
        neigh = 0.5 * (np.roll(row, 1) + np.roll(row, -1))
        neigh[[0, -1]] = np.nan
        col_counts[c] = np.where(missing, neigh, row)
    xcol = np.arange(ex.n_dispersion, dtype=float)
    lam_col = arc.wavelength(xcol).value
    meas = Table({"x": xcol, "wavelength": lam_col * u.AA})
    with np.errstate(invalid="ignore", divide="ignore"):
        fcol = col_counts / col_counts.sum(axis=0)
    model_col = np.array([s.value_and_var(lam_col)[0] for s in splines])
    model_col = model_col / model_col.sum(axis=0)
    for c, name in enumerate(COLORS):
        meas[f"F_{name}"] = fcol[c]
        meas[f"model_{name}"] = model_col[c]
    smoothing_info = {"knot_spacing": spacing * u.AA, **info}
    return CharacterizationResult(sensor=sensor, absolute=lamp is not None, method="continuum",
                                  arc_solution=arc, wavelength=grid * u.AA, fraction=F,
                                  fraction_uncertainty=sF, smoothing=smoothing_info,
                                  measurements=meas, n_exposures=n_exp, n_masked=n_masked,
                                  _splines=splines, _norm=norm)


def _from_lines(arc, refined, used, smoothing, step, meta, label):
    """The arc-lines-only fallback: fractions at each isolated identified line."""
    from astropy.table import Table

    pix, wav, F, sF = [], [], [], []
    keep = ~arc.clipped
    for j, (p, w) in zip(used, zip(arc.line_pixels[keep], arc.line_wavelengths[keep])):
        r = refined[j]
        if r is None:
            continue
        amp, cov = r[2], r[3]
        T = amp.sum()
        f = amp / T
        J = (np.eye(3) - f[:, None]) / T  # dF_c/dA_k
        var = np.einsum("ck,kl,cl->c", J, cov, J)
        pix.append(p)
        wav.append(w)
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
    spacing, fits, info = _choose_spacing(data, lo, hi, smoothing, spacings=spacings)
    splines = tuple(f[0] for f in fits)
    # The grid reaches one knot spacing beyond the outermost lines (inside the arc's
    # range): the end polynomial pieces extrapolate there and their uncertainty grows.
    arc_lam = arc.wavelength().value
    grid = _grid(max(lo - spacing, float(arc_lam.min())), min(hi + spacing,
                                                              float(arc_lam.max())), step)
    x_grid = np.interp(grid, *_monotone(arc_lam, np.arange(arc.n_pixels, dtype=float)))
    arc_var = arc.wavelength_uncertainty(x_grid).value ** 2
    _, _, Fg, sFg = _fraction_from_splines(splines, grid, arc_var)
    sensor = SensorResponse(grid * u.AA, dict(zip(COLORS, np.clip(Fg, 1e-12, None))),
                            name=label, uncertainty=dict(zip(COLORS, sFg)),
                            meta={**meta, "knot_spacing_angstrom": spacing,
                                  "smoothing": info["criterion"], "n_exposures": 0})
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
