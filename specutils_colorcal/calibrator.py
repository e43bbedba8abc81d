"""`ColorFractionCalibrator`: a broadband exposure on a colour sensor -> λ(x).

Two estimators:

``method="forward"`` (default)
    Every colour sample is modelled at its true position with the flux at each
    position profiled out (`specutils_colorcal.forward_model`), and λ(x) is a smooth
    model (Chebyshev, Legendre or power series of chosen degree, or a cubic spline)
    fitted to all colours jointly by iteratively reweighted least squares with the
    photon, read and ADC noise of each sample. It converges from the reference
    solution for distortions of several Å and reports failure clearly otherwise.
``method="paper"``
    The paper's estimator, for comparison: 2x2 cells treated as one location at the
    cell centre, each colour fraction inverted alone (`specutils_colorcal.paper`),
    then the smooth model fitted to those per-pixel wavelengths. On a real mosaic
    the colours of a cell sit at different wavelengths, which biases it.
"""

from __future__ import annotations

import warnings

import astropy.units as u
import numpy as np
from astropy.modeling import Model

from . import _models
from ._validation import as_quantity, positive_float, positive_int
from .detector import Detector
from .exceptions import CalibrationError, ColorCalWarning, ConvergenceError, FrameError
from .extract import LABELS, ExtractedColors, extract_colors
from .forward_model import ForwardData, fisher_information, fit_forward
from .precision import C_M_S
from .sensor import resolve_sensor
from .smooth_flux import fisher_information_smooth, fit_smooth_flux

__all__ = ["ColorFractionCalibrator", "line_fraction"]

METHODS = ("forward", "paper")
FLUX_MODELS = ("per-position", "smooth")


def _reference_model(reference, n_pixels: int):
    """An astropy model pixel -> Å (floats) from the accepted reference forms."""
    if hasattr(reference, "model") and isinstance(getattr(reference, "model"), Model):
        return reference.model  # an earlier ColorWavelengthSolution
    if isinstance(reference, Model):
        return reference
    if isinstance(reference, u.Quantity) and reference.shape == (2,):
        lo, hi = as_quantity(reference, u.AA, "reference").value
        if lo == hi:
            raise ValueError(f"reference wavelengths at the first and last pixel are equal "
                             f"({lo:g} Angstrom); give two different values")
        from astropy.modeling.models import Polynomial1D

        slope = (hi - lo) / (n_pixels - 1)
        return Polynomial1D(1, c0=lo, c1=slope)
    if isinstance(reference, (tuple, list)) and len(reference) == 2:
        return _reference_model(u.Quantity(list(reference)), n_pixels)
    raise TypeError(
        "reference must be a pair of wavelengths (Quantity) at the first and last pixel, "
        f"an astropy model (pixel -> Angstrom) or a ColorWavelengthSolution; got {reference!r}"
    )


#: `line_fraction` above which a lamp is reported as a line source.
LINE_FRACTION_LIMIT = 0.01


def line_fraction(flux) -> float:
    """Fraction of positions whose flux is a narrow peak above the continuum.

    ``flux`` is the flux at each position along the dispersion (the forward model's
    profiled flux, `~specutils_colorcal.forward_model.ForwardFit.flux`). Its
    continuum is a running median over 1/20 of the positions (at least 9); a
    position counts as a line when its flux exceeds twice that continuum *and* the
    continuum by more than 5 robust standard deviations of the flux about it
    (1.4826 x MAD, so noise alone does not count). A smooth continuum -- a
    blackbody, a halogen lamp, vignetting, even a sharp step (the median keeps
    edges) -- scores ~0; a fluorescent or arc lamp, whose light is concentrated in
    emission lines on a weak continuum, scores the fraction of positions in its
    lines (a few per cent or more). NaN for fewer than 9 usable positions.

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.calibrator import line_fraction
    >>> x = np.arange(1000.)
    >>> line_fraction(1000 + x)
    0.0
    >>> lines = 10 + 1000 * np.exp(-0.5 * ((x[:, None] - [200, 500, 800]) / 3) ** 2).sum(1)
    >>> 0.01 < line_fraction(lines) < 0.1
    True
    """
    from scipy.ndimage import median_filter

    values = np.asarray(flux, dtype=float).ravel()
    values = values[np.isfinite(values)]
    if values.size < 9:
        return float("nan")
    base = median_filter(values, size=max(9, (values.size // 20) | 1), mode="nearest")
    excess = values - base
    sigma = 1.4826 * float(np.median(np.abs(excess - np.median(excess))))
    return float(np.mean(excess > np.maximum(base, 5.0 * sigma)))


def _column_line_fraction(ex: ExtractedColors) -> float:
    """`line_fraction` of the raw column sums, taken per column parity.

    Neighbouring columns of a mosaic hold different colours (red and green, then green
    and blue), so their sums alternate in level; each parity alone follows the lamp.
    """
    total = np.nansum(ex.counts, axis=0)
    usable = np.isfinite(ex.counts).all(axis=0)
    parts = [line_fraction(total[p::2][usable[p::2]]) for p in (0, 1)]
    return float(np.nanmean(parts)) if np.any(np.isfinite(parts)) else float("nan")


def _model_wavelengths(model, x) -> np.ndarray:
    values = model(x)
    if isinstance(values, u.Quantity):
        values = values.to_value(u.AA)
    return np.asarray(values, dtype=float)


class ColorFractionCalibrator:
    """Wavelength calibration from the colour fractions of a broadband exposure.

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse` or str
        The sensor's characterised response (or a built-in name / ECSV path).
    reference : `~astropy.units.Quantity` pair, astropy model, or solution
        The nominal solution used as the starting guess: wavelengths at the first and
        last pixel, a model pixel -> Å, or an earlier `ColorWavelengthSolution`.
    detector : `~specutils_colorcal.detector.Detector`, optional
        Gain, read noise and saturation; default from the frame's ``GAIN``,
        ``RDNOISE``, ``SATURATE`` keywords.
    method : {"forward", "paper"}
        Estimator (see the module documentation).
    degree : int
        Degree of the polynomial λ(x) (for ``model="spline"``: the spline degree).
    model : {"chebyshev", "legendre", "polynomial", "spline"}
        Family of λ(x).
    n_knots : int, optional
        Interior knots of the spline.
    search_range : `~astropy.units.Quantity`
        How far from the reference the solution may move.
    row_balance : {"auto", "fit", "fixed"}
        Whether to fit the relative weight of the two colour rows of the trace
        (needed only for traces narrower than ~2 pixels RMS, where the two rows sample
        the profile differently); ``auto`` fits it only then.
    min_snr : float
        Refuse a frame whose median signal-to-noise per position is lower.
    flux : {"per-position", "smooth"}
        How the lamp's unknown flux along the dispersion is handled. ``per-position``
        (default) leaves it free at every position: nothing about the lamp is
        assumed, so flux structure of any shape (absorption lines of the sky or the
        Sun included) cannot bias λ. ``smooth`` models log flux as a cubic spline
        with knots every ``flux_knot_spacing`` pixels (`specutils_colorcal.smooth_flux`),
        which lets neighbouring positions compare all colours: for a continuum lamp
        about 30 % lower zero-point error, but biased by flux structure narrower than
        the knot spacing.
    flux_knot_spacing : float
        Knot spacing (pixels) of the smooth flux model. (Sequential-filter
        observations hold every filter at every position and always use
        ``per-position``.)

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import ColorFractionCalibrator, SensorResponse
    >>> from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame
    >>> sensor = SensorResponse.builtin("kai11002-like")
    >>> truth = distorted_solutions(1, 1000, seed=2)[0]
    >>> sim = simulate_bayer_frame(sensor, truth, seed=3)
    >>> cal = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA)
    >>> solution = cal.fit(sim.ccd, rows=sim.trace_rows)
    >>> err = solution.wavelength() - truth
    >>> bool(abs(err).max() < 5 * solution.wavelength_uncertainty().max())
    True
    """

    def __init__(self, sensor, reference, *, detector: Detector | None = None,
                 method: str = "forward", degree: int = 3, model: str = "chebyshev",
                 n_knots: int | None = None, search_range=50 * u.AA,
                 row_balance: str = "auto", min_snr: float = 10.0,
                 max_iterations: int = 50, flux: str = "per-position",
                 flux_knot_spacing: float = 16.0) -> None:
        self.sensor = resolve_sensor(sensor)
        self.reference = reference
        _reference_model(reference, 2)  # validate the form early
        if detector is not None and not isinstance(detector, Detector):
            raise TypeError(f"detector must be a Detector, got {type(detector).__name__}")
        self.detector = detector
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        self.method = method
        self.degree = positive_int(degree, "degree", minimum=1)
        if model not in _models.KINDS:
            raise ValueError(f"model must be one of {_models.KINDS}, got {model!r}")
        self.model_kind = model
        self.n_knots = n_knots
        self.search_range = as_quantity(search_range, u.AA, "search_range")
        if row_balance not in ("auto", "fit", "fixed"):
            raise ValueError(f"row_balance must be 'auto', 'fit' or 'fixed', got {row_balance!r}")
        self.row_balance = row_balance
        self.min_snr = positive_float(min_snr, "min_snr", allow_zero=True)
        self.max_iterations = positive_int(max_iterations, "max_iterations")
        if flux not in FLUX_MODELS:
            raise ValueError(f"flux must be one of {FLUX_MODELS}, got {flux!r}")
        self.flux = flux
        self.flux_knot_spacing = positive_float(flux_knot_spacing, "flux_knot_spacing")

    def __repr__(self) -> str:
        return (f"<ColorFractionCalibrator sensor={self.sensor.name!r} method={self.method!r} "
                f"model={self.model_kind!r} degree={self.degree}>")

    # ------------------------------------------------------------------ helpers
    def _detector_values(self, ccd):
        """(gain e-/ADU, read noise e-, saturation ADU or None) for ``ccd``."""
        from .io import frame_noise_model

        return frame_noise_model(ccd, self.detector, stacklevel=4)

    def _initial_model(self, n_pixels: int):
        ref = _reference_model(self.reference, n_pixels)
        x = np.arange(n_pixels, dtype=float)
        lam_ref = _model_wavelengths(ref, x)
        lo, hi = float(lam_ref.min()), float(lam_ref.max())
        if not np.all(np.isfinite(lam_ref)) or lo <= 0:
            raise ValueError("the reference solution gives non-positive or NaN wavelengths")
        span = self.search_range.value
        self.sensor.check_covers(max(lo - span, 1.0) * u.AA, (hi + span) * u.AA,
                                 what="reference (with its search range)")
        degree = 3 if self.model_kind == "spline" else self.degree
        model0 = _models.initial_model(self.model_kind, degree, (0.0, n_pixels - 1.0),
                                       n_knots=self.n_knots)
        B = _models.design_matrix(model0, x)
        theta, *_ = np.linalg.lstsq(B, lam_ref, rcond=None)
        return _models.with_parameters(model0, theta), ref, lam_ref

    def _forward_data(self, ex: ExtractedColors, gain: float, read_noise: float) -> ForwardData:
        mapping = self.sensor.bayer_qe_colors()
        colors = tuple(dict.fromkeys(mapping[label] for label in LABELS))
        lut = np.array([colors.index(mapping[label]) for label in LABELS])
        read_var = ex.n_pixels * (read_noise**2 / gain**2 + 1.0 / 12.0)
        return ForwardData(x=ex.x, counts=ex.counts, read_var=read_var, weight=ex.weight,
                           color_index=lut[ex.label], group=np.array([[0], [1]]) * np.ones_like(
                               ex.label), gain=gain, colors=colors, n_groups=2)

    def _fit_groups(self, ex: ExtractedColors) -> bool:
        if self.row_balance == "auto":
            return ex.profile_sigma < 2.0
        return self.row_balance == "fit"

    def _extract(self, data, pattern, rows, trace, trace_width, dispersion_axis, saturation):
        if isinstance(data, ExtractedColors):
            return data
        if not hasattr(data, "data"):
            raise TypeError("fit() takes a CCDData frame or ExtractedColors, got "
                            f"{type(data).__name__}")
        return extract_colors(data, pattern=pattern, rows=rows, trace=trace,
                              trace_width=trace_width, dispersion_axis=dispersion_axis,
                              saturation=saturation)

    # ------------------------------------------------------------------ fitting
    def fit(self, data, *, pattern: str | None = None, rows=None, trace=None,
            trace_width: int = 32, dispersion_axis: int = 1, source: str | None = None,
            fit_drift: bool = True):
        """Fit the wavelength solution of a broadband exposure.

        Parameters
        ----------
        data : `~astropy.nddata.CCDData`, `~specutils_colorcal.extract.ExtractedColors` \
or `~specutils_colorcal.sequential.SequentialFilterObservation`
            The raw mosaic (after bias, dark and flat) or samples already extracted;
            or monochrome frames through filters inserted in turn (sequential-filter
            mode, `~specutils_colorcal.sequential.fit_sequential`; the sensor is then
            the filter set and only ``rows``, ``dispersion_axis``, ``source`` and
            ``fit_drift`` apply).
        pattern : str, optional
            CFA pattern; default the frame's ``BAYERPAT``.
        rows, trace, trace_width :
            Cross-dispersion window (see `~specutils_colorcal.extract.extract_colors`).
        dispersion_axis : int
            1 (columns, default) or 0.
        source : str, optional
            Name of the input (file) recorded in the solution's meta.
        fit_drift : bool
            Sequential-filter mode only: fit one lamp-drift factor per exposure
            jointly with λ(x) (default); False fixes them at 1.

        Returns
        -------
        `~specutils_colorcal.ColorWavelengthSolution`

        Raises
        ------
        CalibrationError
            Frame too faint (the SNR found is reported), no usable pixels, no
            wavelength information, or no convergence (`ConvergenceError`).
        """
        from .sequential import SequentialFilterObservation, fit_sequential

        if isinstance(data, SequentialFilterObservation):
            return fit_sequential(self, data, rows=rows, dispersion_axis=dispersion_axis,
                                  fit_drift=fit_drift, source=source)
        self.sensor.bayer_qe_colors()
        gain, read_noise, saturation = (self._detector_values(data) if hasattr(data, "data")
                                        else self._detector_values(None))
        ex = self._extract(data, pattern, rows, trace, trace_width, dispersion_axis, saturation)
        self._check_usable(ex, gain, read_noise)
        model0, ref_model, lam_ref = self._initial_model(ex.n_dispersion)
        fdata = self._forward_data(ex, gain, read_noise)
        if self.method == "paper":
            return self._fit_paper(ex, fdata, model0, ref_model, lam_ref, gain, source)
        fit_groups = self._fit_groups(ex)
        try:
            result = self._run_fit(fdata, model0, fit_groups, lam_ref[ex.x.astype(int)])
        except ConvergenceError as exc:
            if self._reference_reversed(fdata, lam_ref):
                way = "increases" if lam_ref[-1] < lam_ref[0] else "decreases"
                raise ConvergenceError(
                    f"{exc}. The colours say the wavelength {way} along the dispersion axis, "
                    "the opposite of the reference: reverse the reference (wavelengths "
                    f"{lam_ref[-1]:g},{lam_ref[0]:g} at the first and last pixel instead of "
                    f"{lam_ref[0]:g},{lam_ref[-1]:g}) or flip the frame") from None
            raise
        return self._solution(ex, fdata, result, ref_model, gain, read_noise, fit_groups,
                              source)

    def _reference_reversed(self, fdata: ForwardData, lam_ref: np.ndarray) -> bool:
        """Whether the colour ratios match the mirrored reference far better than it."""
        x = fdata.x.astype(int)
        ok = np.isfinite(fdata.counts).all(axis=0) & (fdata.weight > 0).all(axis=0)
        if ok.sum() < 10:
            return False
        c = fdata.counts[:, ok]
        with np.errstate(invalid="ignore", divide="ignore"):
            observed = c[0] / (c[0] + c[1])
        cols = np.arange(int(ok.sum()))

        def misfit(lam):
            qe, _ = self.sensor.evaluate_angstrom(lam[x[ok]], fdata.colors)
            q0 = qe[fdata.color_index[0, ok], cols] * fdata.weight[0, ok]
            q1 = qe[fdata.color_index[1, ok], cols] * fdata.weight[1, ok]
            with np.errstate(invalid="ignore", divide="ignore"):
                return float(np.nanmedian(np.abs(observed - q0 / (q0 + q1))))

        direct, mirrored = misfit(lam_ref), misfit(lam_ref[::-1])
        return bool(np.isfinite(direct) and np.isfinite(mirrored) and mirrored < 0.25 * direct)

    def _run_fit(self, fdata, model0, fit_groups, reference_wavelength):
        kwargs = dict(fit_groups=fit_groups, reference_wavelength=reference_wavelength,
                      search_range=self.search_range.value,
                      max_iterations=self.max_iterations)
        if self.flux == "smooth":
            return fit_smooth_flux(fdata, self.sensor, model0,
                                   knot_spacing=self.flux_knot_spacing, **kwargs)
        return fit_forward(fdata, self.sensor, model0, **kwargs)

    def _check_usable(self, ex: ExtractedColors, gain: float, read_noise: float) -> None:
        usable = np.isfinite(ex.counts) & (ex.weight > 0)
        both = usable.all(axis=0)
        if not both.any():
            parts = ", ".join(f"{v} {k}" for k, v in ex.n_excluded.items() if v) or "none usable"
            raise CalibrationError(
                f"no position along the dispersion has both colour rows usable "
                f"({parts} of {ex.n_trace_pixels} trace pixels); check the trace rows, "
                "the exposure level (saturation) and the frame's NaNs"
            )
        signal = np.nansum(np.where(usable, ex.counts, 0.0), axis=0)[both] * gain
        var = signal + ex.n_pixels.sum(axis=0)[both] * read_noise**2
        snr = float(np.median(signal / np.sqrt(np.maximum(var, 1e-30))))
        self._last_snr = snr
        if snr < self.min_snr:
            raise CalibrationError(
                f"frame too faint for a solution: median SNR per position {snr:.3g} "
                f"(need >= {self.min_snr:g}); expose longer or sum more rows"
            )

    def _solution(self, ex, fdata, result, ref_model, gain, read_noise, fit_groups, source):
        from astropy.table import Table

        from . import __version__
        from .solution import ColorWavelengthSolution

        valid = np.isfinite(result.local_wavelength)
        x = ex.x[valid]
        c0 = fdata.counts[0, valid]
        c1 = fdata.counts[1, valid]
        m0 = result.model_counts[0, valid]
        m1 = result.model_counts[1, valid]
        res = result.normalized_residual[:, valid]
        names = np.array(LABELS)
        samples = Table()
        samples["x"] = x
        samples["colors"] = [f"{a}/{b}" for a, b in zip(names[ex.label[0, valid]],
                                                         names[ex.label[1, valid]])]
        samples["wavelength_estimate"] = result.local_wavelength[valid] * u.AA
        samples["wavelength_estimate_err"] = result.local_sigma[valid] * u.AA
        with np.errstate(invalid="ignore", divide="ignore"):
            samples["fraction_observed"] = c0 / (c0 + c1)
            samples["fraction_model"] = m0 / (m0 + m1)
        if self.flux == "smooth":
            # Two independent residuals per column: their normalised sum is N(0, 1).
            samples["normalized_residual"] = np.sum(res, axis=0) / np.sqrt(res.shape[0])
        else:
            # With the column's flux profiled out its two residuals are one number.
            samples["normalized_residual"] = np.sign(res[0]) * np.sqrt(np.sum(res**2, axis=0))
        red_chi2 = result.chi2 / result.dof
        quality = {
            "converged": bool(result.converged),
            "iterations": int(result.iterations),
            "reduced_chi2": float(red_chi2),
            "masked_fraction": float(ex.masked_fraction),
            "misfit": float(np.sqrt(max(red_chi2, 0.0))),
            "snr": float(self._last_snr),
            "method": self.method,
            "row_balance": float(np.exp(result.log_gain[1])) if fit_groups else 1.0,
            "flux": self.flux,
            "line_fraction": line_fraction(result.flux[valid]),
        }
        self._warn_quality(quality)
        meta = {
            "sensor": str(self.sensor.name),
            "reference": repr(ref_model),
            "estimator": f"{self.method} ({self.model_kind}, degree {self.degree}, "
                         f"{self.flux} flux)",
            "package_version": __version__,
            "input": "" if source is None else str(source),
            "pattern": ex.pattern,
            "window": ex.window,
            "gain": gain,
            "read_noise": read_noise,
        }
        return ColorWavelengthSolution(result.model, result.covariance,
                                       n_pixels=ex.n_dispersion,
                                       dispersion_axis=ex.dispersion_axis, samples=samples,
                                       quality=quality, meta=meta, reference_model=ref_model)

    @staticmethod
    def _warn_quality(quality: dict) -> None:
        if quality["reduced_chi2"] > 4.0:
            warnings.warn(
                f"the colour-fraction model fits the data poorly (reduced chi-square "
                f"{quality['reduced_chi2']:.3g}): the lamp may not be a smooth continuum "
                "(a fluorescent or line lamp?), the sensor response may not match, or the "
                "frame was not bias/flat corrected; the uncertainties are unreliable",
                ColorCalWarning, stacklevel=4)
        ColorFractionCalibrator._warn_line_source(quality, stacklevel=5)
        if quality["masked_fraction"] > 0.2:
            warnings.warn(f"{quality['masked_fraction']:.0%} of the trace pixels were "
                          "excluded (saturated, NaN or masked)", ColorCalWarning, stacklevel=4)

    @staticmethod
    def _warn_line_source(quality: dict, *, stacklevel: int = 4) -> None:
        fraction = quality.get("line_fraction")
        if fraction is not None and fraction > LINE_FRACTION_LIMIT:
            warnings.warn(
                f"the lamp looks like a line source (fluorescent or arc), not a continuum: "
                f"line_fraction = {fraction:.3g} of the positions are narrow flux peaks above "
                f"the continuum (limit {LINE_FRACTION_LIMIT:g}); the solution is unreliable "
                "where the light is in lines - use an incandescent or halogen lamp",
                ColorCalWarning, stacklevel=stacklevel)

    def _fit_paper(self, ex, fdata, model0, ref_model, lam_ref, gain, source):
        """The paper's estimator on 2x2 cells, then a weighted smooth fit."""
        from . import __version__
        from .paper import paper_estimate
        from .solution import ColorWavelengthSolution

        sensor = self.sensor.select(fdata.colors)
        if len(fdata.colors) != 3:
            raise CalibrationError("method='paper' needs a sensor with R, G and B columns")
        n_cells = ex.n_dispersion // 2
        k = len(fdata.colors)
        # One location per 2x2 cell: the counts of each colour in the cell, the two
        # greens averaged (the paper's one pixel of each colour per location).
        cell_sum = np.zeros((k, n_cells))
        cell_n = np.zeros((k, n_cells))
        cells = np.arange(n_cells)
        for slot in (0, 1):
            for parity in (0, 1):
                cols = cells * 2 + parity
                ci = fdata.color_index[slot, cols]
                w = ex.weight[slot, cols]
                vals = np.where(w > 0, ex.counts[slot, cols] / np.where(w > 0, w, 1.0), np.nan)
                np.add.at(cell_sum, (ci, cells), np.nan_to_num(vals))
                np.add.at(cell_n, (ci, cells), np.isfinite(vals))
        with np.errstate(invalid="ignore", divide="ignore"):
            cell_counts = cell_sum / cell_n
        xc = np.arange(n_cells) * 2 + 0.5
        lam_c = _model_wavelengths(ref_model, xc)
        est = paper_estimate(sensor, cell_counts, lam_c * u.AA, gain=gain,
                             search_range=self.search_range)
        lam_k = est.wavelength.to_value(u.AA)
        sig_k = est.sigma_wavelength.to_value(u.AA)
        ok = np.isfinite(lam_k) & np.isfinite(sig_k) & (sig_k > 0)
        xs = np.broadcast_to(xc, lam_k.shape)[ok]
        w = 1.0 / sig_k[ok] ** 2
        B = _models.design_matrix(model0, xs)
        ata = (B * w[:, None]).T @ B
        theta = np.linalg.solve(ata, (B * w[:, None]).T @ lam_k[ok])
        cov = np.linalg.inv(ata)
        model = _models.with_parameters(model0, theta)
        resid = (lam_k[ok] - B @ theta) / sig_k[ok]
        red_chi2 = float(np.sum(resid**2) / max(resid.size - theta.size, 1))
        quality = {"converged": True, "iterations": 1, "reduced_chi2": red_chi2,
                   "masked_fraction": float(ex.masked_fraction),
                   "misfit": float(np.sqrt(red_chi2)), "snr": float(self._last_snr),
                   "method": "paper", "row_balance": 1.0,
                   "line_fraction": _column_line_fraction(ex)}
        self._warn_line_source(quality)
        meta = {"sensor": str(self.sensor.name), "reference": repr(ref_model),
                "estimator": f"paper ({self.model_kind}, degree {self.degree})",
                "package_version": __version__, "input": "" if source is None else str(source),
                "pattern": ex.pattern, "window": ex.window, "gain": gain}
        return ColorWavelengthSolution(model, cov, n_pixels=ex.n_dispersion,
                                       dispersion_axis=ex.dispersion_axis, quality=quality,
                                       meta=meta, reference_model=ref_model)

    # ------------------------------------------------------------------ error budget
    def cramer_rao_bound(self, expected, true_wavelength, *, rows=None, trace=None,
                         trace_width: int = 32, dispersion_axis: int = 1,
                         pattern: str | None = None) -> dict:
        """The Cramér-Rao bound of this calibrator's model for a noise-free frame.

        Parameters
        ----------
        expected : `~astropy.nddata.CCDData` or \
`~specutils_colorcal.sequential.SequentialFilterObservation`
            The frame's *expected* counts (e.g. ``simulate_bayer_frame(noise=False)``),
            or noise-free filter frames (then
            `~specutils_colorcal.precision.sequential_cramer_rao_bound` with the drift
            nuisances).
        true_wavelength : `~astropy.units.Quantity`
            The true λ at every pixel along the dispersion.
        rows, trace, trace_width, dispersion_axis, pattern :
            As for `fit`.

        Returns
        -------
        dict
            ``rv_zero_point``: bound on the velocity zero point (m/s, the quantity
            `ColorWavelengthSolution.rv_precision` estimates), ``wavelength``: bound on
            λ at every pixel (Å), ``covariance``: of the model parameters.
        """
        from .sequential import SequentialFilterObservation

        if isinstance(expected, SequentialFilterObservation):
            from .precision import sequential_cramer_rao_bound

            return sequential_cramer_rao_bound(self, expected, true_wavelength, rows=rows,
                                               dispersion_axis=dispersion_axis)
        gain, read_noise, saturation = self._detector_values(expected)
        ex = self._extract(expected, pattern, rows, trace, trace_width, dispersion_axis,
                           saturation)
        model0, _, _ = self._initial_model(ex.n_dispersion)
        lam_true = as_quantity(true_wavelength, u.AA, "true_wavelength").value
        x_all = np.arange(ex.n_dispersion, dtype=float)
        B_all = _models.design_matrix(model0, x_all)
        theta, *_ = np.linalg.lstsq(B_all, lam_true, rcond=None)
        truth = _models.with_parameters(model0, theta)
        fdata = self._forward_data(ex, gain, read_noise)
        fit_groups = self._fit_groups(ex)
        if self.flux == "smooth":
            info = fisher_information_smooth(fdata, self.sensor, truth, fit_groups=fit_groups,
                                             knot_spacing=self.flux_knot_spacing)
        else:
            info = fisher_information(fdata, self.sensor, truth, fit_groups=fit_groups)
        cov = np.linalg.inv(info)[: theta.size, : theta.size]
        lam = B_all @ theta
        g = C_M_S * np.mean(B_all / lam[:, None], axis=0)
        sigma_lam = np.sqrt(np.einsum("ij,jk,ik->i", B_all, cov, B_all))
        return {"rv_zero_point": float(np.sqrt(g @ cov @ g)) * (u.m / u.s),
                "wavelength": sigma_lam * u.AA, "covariance": cov}


def velocity_zero_point(wavelength, true_wavelength) -> u.Quantity:
    """c · mean((λ - λ_true)/λ_true): the velocity zero-point error of a solution."""
    lam = as_quantity(wavelength, u.AA, "wavelength").value
    true = as_quantity(true_wavelength, u.AA, "true_wavelength").value
    if lam.shape != true.shape:
        raise FrameError(f"shapes differ: {lam.shape} and {true.shape}")
    return C_M_S * np.mean((lam - true) / true) * (u.m / u.s)
