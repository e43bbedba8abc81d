"""The arc lamp's wavelength solution, for sensor characterisation (step 1).

`ArcSolution` is λ(x) of the first arc frame's pixels with its covariance, the lines
used and rejected, the shift of every other arc frame and the line-spread function
measured. The colour samples of an arc are summed per column over the rows of both
colours (`arc_spectrum`); on a Bayer mosaic that sum alternates between two colour
pairs (R+G, G+B on RGGB), which modulates an arc line's profile, and with a
continuum exposure the colour-summed arc is divided by the colour-summed continuum
at the same column, which removes the modulation exactly. Without a prior curve or
a ``reference``, the approximate solution the identification starts from is
specreduce's global line matching (`solve_arc`:
`~specreduce.wavecal1d.WavelengthCalibration1D` ``find_lines`` and
``fit_dispersion``); the lines are then identified and measured by
`specutils_colorcal.characterize.lines` and fitted by
`specutils_colorcal.characterize.joint`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import threading
import warnings

import astropy.units as u
import numpy as np

from .._utils.progress import report
from .._utils.validation import as_quantity, positive_float, positive_int
from ..exceptions import CalibrationError
from ..extract import ExtractedColors

__all__ = ["ArcSolution", "LineSearch", "COLORS", "COLOR_OF_LABEL", "sorted_by_wavelength",
           "flat_samples", "arc_spectrum", "solve_arc", "gate_arc_solution", "MAX_ARC_RMS_PIX",
           "MIN_ARC_LINE_FRACTION"]

COLORS = ("R", "G", "B")
COLOR_OF_LABEL = np.array([0, 1, 1, 2])  # LABELS R, G1, G2, B -> R, G, B

#: specreduce's steps here change process-wide state - numpy's global random state (its
#: line search takes no seed) and the warning filters (its and specutils' chatter) - so
#: characterisations in several threads take them one at a time. (Not thread-safe
#: against other code that uses that state meanwhile: see the docs' thread safety.)
_PROCESS_STATE = threading.RLock()


@dataclasses.dataclass(frozen=True)
class LineSearch:
    """How the arc's lines are found, identified and fitted.

    Parameters
    ----------
    fwhm : float, optional
        FWHM of the arc lines in pixels; default measured on the arcs.
    noise_factor : float
        Detection threshold in units of the noise of specreduce's ``find_lines`` (used
        without a prior and without ``reference``).
    reference : `~astropy.units.Quantity`, optional
        Approximate wavelengths at the first and last pixel of the first arc: where
        the lines are searched when no prior is given, or when the continuum's colours
        through the prior say nothing (default: specreduce's search over the list's
        range).
    degree : int
        Polynomial degree of the arc solution λ(x).

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.characterize import LineSearch
    >>> LineSearch(fwhm=2.5).noise_factor
    5.0
    >>> LineSearch(reference=[4500, 7200] * u.AA, degree=4).degree
    4
    """

    fwhm: float | None = None
    noise_factor: float = 5.0
    reference: u.Quantity | None = None
    degree: int = 3

    def __post_init__(self):
        if self.fwhm is not None:
            object.__setattr__(self, "fwhm", positive_float(self.fwhm, "fwhm"))
        object.__setattr__(self, "noise_factor", positive_float(self.noise_factor,
                                                                "noise_factor"))
        if self.reference is not None:
            ref = as_quantity(self.reference, u.AA, "reference")
            if ref.size < 2:
                raise ValueError(f"reference must hold the wavelengths of the first and last "
                                 f"pixel, got {self.reference!r}")
            object.__setattr__(self, "reference", ref)
        object.__setattr__(self, "degree", positive_int(self.degree, "degree", minimum=1))


@dataclasses.dataclass(frozen=True)
class ArcSolution:
    """The arc lamp's wavelength solution λ(x) and its quality.

    Attributes
    ----------
    model : `~astropy.modeling.CompoundModel`
        ``Shift(-ref_pixel) | Polynomial1D(degree)``, pixel -> Å (specreduce's form).
    degree : int
    ref_pixel : float
    covariance : numpy.ndarray
        Covariance of the polynomial coefficients (Å², the frames' shifts marginalised).
    line_pixels, line_wavelengths, residuals : numpy.ndarray
        Measured centre (pixel of its own frame), catalogue vacuum wavelength (Å) and
        fit residual (Å) of every line (or blend, by its brightest line) measured;
        ``clipped`` flags those rejected by the 3-sigma clipping (outliers).
    clipped : numpy.ndarray of bool
    rms : `~astropy.units.Quantity`
        RMS of the residuals of the lines kept (Å), each weighted by ``1/σ²`` of its
        centre (σ in Å): faint lines count as much as they are known.
    n_detected : int
        Lines (or blends) measured in the arc frames.
    n_pixels : int
    line_frames : numpy.ndarray of int
        The arc frame of each measured line.
    frame_shifts, frame_shift_errors : `~astropy.units.Quantity`
        Each arc frame's pixel shift against the first (0 for it) and its error: frame
        f sees λ at ``x + s_f`` where the first frame sees it at x.
    lsf_fwhm : `~astropy.units.Quantity`
        FWHM of the line-spread function (pixels), measured on the lines.
    lines : `~astropy.table.Table`
        Every line of every list: ``frame``, ``list``, ``wavelength``, ``intensity``,
        ``status`` (``used`` / ``rejected``), ``reason`` (``blend``, ``not found``,
        ``outlier``, ``outside the frame``), ``note``, ``x``, ``x_err``, ``residual``.
    constrained_range : `~astropy.units.Quantity`
        The wavelengths of the bluest and reddest line used: where lines constrain λ(x).
    """

    model: object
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
    line_frames: np.ndarray | None = None
    frame_shifts: u.Quantity | None = None
    frame_shift_errors: u.Quantity | None = None
    lsf_fwhm: u.Quantity | None = None
    lines: object = None
    constrained_range: u.Quantity | None = None

    @property
    def specreduce_solution(self):
        """The solution as specreduce's `~specreduce.wavesol1d.WavelengthSolution1D`."""
        from specreduce.wavesol1d import WavelengthSolution1D

        with _PROCESS_STATE, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return WavelengthSolution1D(self.model, (0, self.n_pixels - 1), u.AA)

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
        """Plain-type summary (for JSON and metadata), every line with its status."""
        out = {"degree": self.degree, "n_detected": self.n_detected,
               "n_lines": self.n_lines, "n_clipped": int(self.clipped.sum()),
               "rms_angstrom": float(self.rms.to_value(u.AA)),
               "coefficients": [float(c) for c in self.model[1].parameters],
               "ref_pixel": float(self.ref_pixel)}
        if self.frame_shifts is not None:
            out["frame_shifts_pixel"] = [float(v) for v in self.frame_shifts.to_value(u.pix)]
            out["frame_shift_errors_pixel"] = [
                float(v) for v in self.frame_shift_errors.to_value(u.pix)]
        if self.lsf_fwhm is not None:
            out["lsf_fwhm_pixel"] = float(self.lsf_fwhm.to_value(u.pix))
        if self.constrained_range is not None:
            out["constrained_range_angstrom"] = [
                float(v) for v in self.constrained_range.to_value(u.AA)]
        if self.lines is not None:
            out["lines"] = [
                {"frame": int(r["frame"]), "list": str(r["list"]),
                 "wavelength_angstrom": round(float(r["wavelength"]), 4),
                 "status": str(r["status"]), "reason": str(r["reason"]),
                 "note": str(r["note"]),
                 "residual_angstrom": (None if not np.isfinite(r["residual"])
                                       else round(float(r["residual"]), 5))}
                for r in self.lines]
        return out


def sorted_by_wavelength(lam, x):
    """(λ, x) sorted by increasing λ (for np.interp)."""
    order = np.argsort(lam)
    return lam[order], x[order]


def flat_samples(ex: ExtractedColors):
    """Flattened (x, colour index 0..2, counts, n_pixels, full slot) of a frame."""
    x = np.broadcast_to(ex.x, ex.counts.shape)
    colour = COLOR_OF_LABEL[ex.label]
    full = np.max(ex.n_pixels, axis=1, keepdims=True)
    counts = ex.counts / np.where(ex.weight > 0, ex.weight, np.nan)
    return x, colour, counts, ex.n_pixels, np.broadcast_to(full, ex.n_pixels.shape)


def arc_spectrum(ex_arc, ex_cont, gain, rn):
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


def solve_arc(ex_arc, flux, err, catalog, *, degree, reference, fwhm, noise_factor,
              gain, rn):
    from astropy.nddata import StdDevUncertainty
    from scipy import ndimage
    from specreduce.line_matching import find_arc_lines
    from specreduce.wavecal1d import WavelengthCalibration1D
    from specutils import Spectrum

    n = ex_arc.n_dispersion
    x = np.arange(n, dtype=float)
    spec = Spectrum(flux=flux * u.adu, spectral_axis=x * u.pix,
                    uncertainty=StdDevUncertainty(err))
    wc = WavelengthCalibration1D(arc_spectra=spec, line_lists=np.asarray(catalog, float),
                                 unit=u.AA)
    with _PROCESS_STATE, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # specutils' threshold and fit chatter
        try:
            lines = find_arc_lines(spec, fwhm, noise_factor=noise_factor)
        except ValueError as exc:
            raise CalibrationError(f"no arc lines found ({exc})") from None
    # specreduce's find_lines refuses the whole arc when one peak's Gaussian fit runs off
    # the frame (a faint line by a bright one, or at an edge): drop such fits only.
    centres = np.asarray(lines["centroid"].value, dtype=float)
    centres = centres[np.isfinite(centres) & (centres >= 0) & (centres <= n - 1)]
    if centres.size == 0:
        raise CalibrationError(f"no arc lines found above {noise_factor:g} times the noise "
                               "(lower noise_factor=, or expose the arc longer)")
    amplitudes = ndimage.maximum_filter1d(np.asarray(flux, float), 5)[
        np.round(centres).astype(int)]
    wc.observed_lines = np.transpose([centres, amplitudes])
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
    stage = "searching the arc's line pattern (specreduce)"
    for i_try, (wav_b, disp_b) in enumerate(tries):
        report(stage, i_try, len(tries))
        # specreduce derives the higher-order bounds from log10(mean dispersion), which is
        # NaN for a wavelength decreasing with x: give them explicitly (same formula on |d|).
        scale = np.log10(abs(float(np.mean(disp_b))))
        limits = [10 ** (scale - 2 * i) for i in range(2, search_degree + 1)]
        with _PROCESS_STATE, warnings.catch_warnings(), _global_numpy_seed(20261213):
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
    report(stage, len(tries), len(tries))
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


#: An arc solution is refused when its RMS exceeds this many pixels, or when it uses
#: fewer than this fraction of the lines found (a wrong global match fits a few lines).
MAX_ARC_RMS_PIX = 0.5
MIN_ARC_LINE_FRACTION = 0.3


def gate_arc_solution(model, rms: float, n_used: int, n_found: int, n: int) -> None:
    """Refuse an arc solution that is not one, with its numbers."""
    ends = np.asarray(model(np.array([0.0, n - 1.0])), dtype=float)
    disp = abs(float(ends[1] - ends[0])) / (n - 1)
    rms_px = rms / disp if disp > 0 else np.inf
    bad = []
    if not rms_px <= MAX_ARC_RMS_PIX:
        bad.append(f"RMS (weighted) {rms:.3g} Angstrom = {rms_px:.2g} pixels (at most "
                   f"{MAX_ARC_RMS_PIX:g})")
    if n_used < MIN_ARC_LINE_FRACTION * n_found:
        bad.append(f"{n_used} of {n_found} lines matched (at least "
                   f"{MIN_ARC_LINE_FRACTION:.0%})")
    if bad:
        raise CalibrationError(
            f"the arc solution is not trustworthy: {'; '.join(bad)}; it gives "
            f"{min(ends):.1f}-{max(ends):.1f} Angstrom at {disp:.3g} Angstrom/pixel. Give "
            "the approximate wavelengths of the first and last pixel (reference=, "
            "--reference L0,L1), and check the line list belongs to this lamp")
