"""The arc lamp's wavelength solution, for sensor characterisation (step 1).

The arc's colour samples are summed per column over the rows of both colours. On a
Bayer mosaic that sum alternates between two colour pairs (R+G, G+B on RGGB), which
modulates an arc line's profile; with a continuum exposure the colour-summed arc is
divided by the colour-summed continuum at the same column, which removes the
modulation exactly (both see the same pair of colours). Lines are found by specreduce
(`~specreduce.wavecal1d.WavelengthCalibration1D`), a first solution by its global line
matching (``fit_dispersion``), then every line's centre is refined by a joint fit of
its samples - each at its own column, with one pixel-integrated Gaussian profile and
one amplitude per colour - and the final polynomial is fitted by specreduce's
``fit_lines`` to these centres with 3-sigma clipping. Its RMS is reported.
"""

from __future__ import annotations

import contextlib
import dataclasses
import threading
import warnings

import astropy.units as u
import numpy as np
from scipy.optimize import least_squares

from .._utils.validation import as_quantity, positive_float
from ..exceptions import CalibrationError
from ..extract import ExtractedColors

__all__ = ["ArcSolution", "LineSearch", "COLORS", "COLOR_OF_LABEL", "sorted_by_wavelength",
           "flat_samples", "fit_line", "arc_spectrum", "solve_arc", "refine_centres",
           "final_arc_fit"]

COLORS = ("R", "G", "B")
COLOR_OF_LABEL = np.array([0, 1, 1, 2])  # LABELS R, G1, G2, B -> R, G, B

#: specreduce's steps here change process-wide state - numpy's global random state (its
#: line search takes no seed) and the warning filters (its and specutils' chatter) - so
#: characterisations in several threads take them one at a time. (Not thread-safe
#: against other code that uses that state meanwhile: see the docs' thread safety.)
_PROCESS_STATE = threading.RLock()


@dataclasses.dataclass(frozen=True)
class LineSearch:
    """How the arc's lines are found (specreduce's ``find_lines``).

    Parameters
    ----------
    fwhm : float
        Approximate FWHM of the arc lines in pixels.
    noise_factor : float
        Detection threshold in units of the noise.

    Examples
    --------
    >>> from specutils_colorcal.characterize import LineSearch
    >>> LineSearch(fwhm=2.5).noise_factor
    5.0
    """

    fwhm: float = 3.0
    noise_factor: float = 5.0

    def __post_init__(self):
        object.__setattr__(self, "fwhm", positive_float(self.fwhm, "fwhm"))
        object.__setattr__(self, "noise_factor", positive_float(self.noise_factor,
                                                                "noise_factor"))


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


def _gauss_pix(x, x0, sigma):
    from scipy.special import ndtr

    return ndtr((x + 0.5 - x0) / sigma) - ndtr((x - 0.5 - x0) / sigma)


def fit_line(x, colour, counts, var, x0, sigma0):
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


def refine_centres(ex_arc, found, gain, rn, fwhm):
    """Per-line joint per-colour fits: refined centres and per-colour amplitudes."""
    x, colour, counts, npix, full = flat_samples(ex_arc)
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
        results.append(fit_line(x[sel], colour[sel], c, var, x0, sigma0))
    return results


#: An arc solution is refused when its RMS exceeds this many pixels, or when it uses
#: fewer than this fraction of the lines found (a wrong global match fits a few lines).
MAX_ARC_RMS_PIX = 0.5
MIN_ARC_LINE_FRACTION = 0.3


def _gate_arc_solution(model, rms: float, n_used: int, n_found: int, n: int) -> None:
    """Refuse an arc solution that is not one, with its numbers."""
    ends = np.asarray(model(np.array([0.0, n - 1.0])), dtype=float)
    disp = abs(float(ends[1] - ends[0])) / (n - 1)
    rms_px = rms / disp if disp > 0 else np.inf
    bad = []
    if not rms_px <= MAX_ARC_RMS_PIX:
        bad.append(f"RMS {rms:.3g} Angstrom = {rms_px:.2g} pixels (at most "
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


def final_arc_fit(wc, model, found, refined, catalog, disp_abs, degree, n, n_found):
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
        with _PROCESS_STATE, warnings.catch_warnings():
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
    _gate_arc_solution(sol.p2w, rms, int(keep.sum()), n_found, n)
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
