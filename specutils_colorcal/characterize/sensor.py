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
4. **Output**. With a known lamp spectrum (``lamp``: a blackbody temperature, in
   photon units via astropy's `~astropy.modeling.physical_models.BlackBody`, or a
   photon spectrum callable), QE_c(λ) ∝ S_c(λ) / lamp(λ) on a common relative scale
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


import astropy.units as u
import numpy as np

from .._utils.deprecation import deprecated_keywords
from .._utils.validation import as_quantity, positive_float, positive_int
from ..bayer.pattern import resolve_pattern, validate_pattern
from ..detector import frame_noise_model
from ..exceptions import FrameError
from ..extract import ExtractionOptions, extract_colors
from ..lamps.linelists import line_list as read_line_list
from .arc import LineSearch, arc_spectrum, final_arc_fit, refine_centres, solve_arc
from .response import (CharacterizationResult, continuum_samples, from_continuum, from_lines,
                       lamp_function)

__all__ = ["characterize_sensor", "CHARACTERIZATION_EXTRACTION"]


def _frame_pattern(ccd, pattern, what):
    """The CFA pattern of ``ccd.data[0, 0]``: ``pattern``, or BAYERPAT with its offsets."""
    if pattern is not None:
        return validate_pattern(pattern)
    meta = getattr(ccd, "meta", {}) or {}
    if meta.get("BAYERPAT") is None:
        raise FrameError(f"the {what} frame has no BAYERPAT keyword; give pattern=")
    return resolve_pattern(meta, shape=np.shape(ccd.data), as_stored=True)


def _check_frame(ccd, what):
    if not hasattr(ccd, "data") or not hasattr(ccd, "meta"):
        raise TypeError(f"the {what} must be a CCDData frame, got {type(ccd).__name__}")
    if np.ndim(ccd.data) != 2:
        raise FrameError(f"the {what} must be a 2-D raw mosaic, got shape {np.shape(ccd.data)}")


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
    # numpy.ma's mean and std (ccdproc's nanmean and nanstd warn for a pixel masked in
    # every exposure, which only the process-wide filters could silence; the same values
    # elsewhere); errstate, per thread, for ccdproc's division by the pixels kept
    with np.errstate(divide="ignore", invalid="ignore"):
        combined = Combiner(prepared).average_combine(scale_func=np.ma.mean,
                                                      uncertainty_func=np.ma.std)
    combined.data[np.all([p.mask for p in prepared], axis=0)] = np.nan  # as nanmean's
    combined.meta = frames[0].meta.copy()
    # A pixel masked in any exposure is masked in the average (no rescaled sums).
    combined.mask = np.any([p.mask for p in prepared], axis=0)
    combined.meta["NCOMBINE"] = len(frames)
    return combined


#: The extraction of the characterisation's frames: every row summed as it is (no trace
#: search, background or rejection); give `characterize_sensor` a changed copy
#: (``CHARACTERIZATION_EXTRACTION.replace(rows=slice(40, 60))``).
CHARACTERIZATION_EXTRACTION = ExtractionOptions(rows=slice(None), background="none",
                                                reject=False, window_drift_limit=None)

#: The keywords of `characterize_sensor` in 0.1 and their new spelling.
_SPELLINGS = {
    "lamp_temperature": "lamp= (a temperature)",
    "lamp_spectrum": "lamp= (a photon spectrum f(wavelength))",
    **{k: f"extraction=CHARACTERIZATION_EXTRACTION.replace({k}=...)"
       for k in ("pattern", "rows", "dispersion_axis")},
    "medium": "line_list=line_list(..., medium=...) (specutils_colorcal.lamps)",
    "line_fwhm": "line_search=LineSearch(fwhm=...)",
    "noise_factor": "line_search=LineSearch(noise_factor=...)",
}


def _old_keywords(extraction, line_search, lamp, deprecated):
    """(extraction, line search, lamp temperature, lamp spectrum, medium) with the 0.1
    keywords applied."""
    old = deprecated_keywords("characterize_sensor", deprecated, _SPELLINGS)
    window = {k: old[k] for k in ("pattern", "rows", "dispersion_axis") if k in old}
    if window:
        extraction = extraction.replace(**window)
    search = {k: old[k] for k in ("line_fwhm", "noise_factor") if k in old}
    if search:
        line_search = LineSearch(fwhm=search.get("line_fwhm", line_search.fwhm),
                                 noise_factor=search.get("noise_factor",
                                                         line_search.noise_factor))
    temperature, spectrum = old.get("lamp_temperature"), old.get("lamp_spectrum")
    if lamp is not None:
        if temperature is not None or spectrum is not None:
            raise TypeError("give lamp= or lamp_temperature=/lamp_spectrum=, not both")
        if callable(lamp) and not isinstance(lamp, u.Quantity):
            spectrum = lamp
        else:
            temperature = lamp
    return extraction, line_search, temperature, spectrum, old.get("medium")


def characterize_sensor(arc, continuum=None, *, line_list, lamp=None,
                        extraction: ExtractionOptions | None = None,
                        reference: u.Quantity | None = None, degree: int = 3,
                        smoothing: u.Quantity | None = None, grid_step=5 * u.AA,
                        line_search: LineSearch | None = None, name: str | None = None,
                        **deprecated) -> CharacterizationResult:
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
        The lamp's lines (see `specutils_colorcal.lamps.linelists.line_list`, which
        also says their medium; e.g. ``"neon"`` or ``"neon+mercury"``).
    lamp : `~astropy.units.Quantity` or callable, optional
        The continuum lamp: a blackbody temperature, or a relative photon spectrum
        ``f(wavelength) -> array``; the output is relative QE. Without it, the output
        holds colour fractions.
    extraction : `~specutils_colorcal.extract.ExtractionOptions`, optional
        How the frames are summed: default `CHARACTERIZATION_EXTRACTION` (every row, no
        background or rejection; its ``rows``, ``pattern`` of ``data[0, 0]`` - default
        each frame's ``BAYERPAT`` - and ``dispersion_axis`` are the ones to change).
        Without ``rows`` or ``trace``, every row is summed.
    reference : `~astropy.units.Quantity`, optional
        Approximate wavelengths at the first and last pixel; narrows the arc's
        global line matching (default: search the line list's whole range).
    degree : int
        Polynomial degree of the arc solution.
    smoothing : `~astropy.units.Quantity`, optional
        Knot spacing of the response splines; default chosen by GCV.
    grid_step : `~astropy.units.Quantity`
        Step of the output wavelength grid.
    line_search : `~specutils_colorcal.characterize.LineSearch`, optional
        How the arc's lines are found (their FWHM, the detection threshold).
    name : str, optional
        Name of the characterised sensor.
    **deprecated
        The keywords of 0.1 (``lamp_temperature``, ``lamp_spectrum``, ``pattern``,
        ``rows``, ``dispersion_axis``, ``medium``, ``line_fwhm``, ``noise_factor``),
        with a `DeprecationWarning` naming the new spelling. Any other keyword is a
        `TypeError`.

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
    >>> from specutils_colorcal.lamps.linelists import line_list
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
    ...                           lamp=3200 * u.K, reference=[4500, 7200] * u.AA)
    >>> bool(res.arc_solution.rms < 0.05 * u.AA)
    True
    >>> err = res.sensor.color_fraction(6000 * u.AA, "G") - truth.color_fraction(6000 * u.AA, "G")
    >>> bool(abs(err) < 0.003)
    True
    """
    extraction = CHARACTERIZATION_EXTRACTION if extraction is None else extraction
    if not isinstance(extraction, ExtractionOptions):
        raise TypeError(f"extraction must be ExtractionOptions, got {type(extraction).__name__}")
    line_search = LineSearch() if line_search is None else line_search
    if not isinstance(line_search, LineSearch):
        raise TypeError(f"line_search must be a LineSearch, got {type(line_search).__name__}")
    extraction, line_search, lamp_temperature, lamp_spectrum, medium = _old_keywords(
        extraction, line_search, lamp, deprecated)
    if extraction.rows is None and extraction.trace is None:
        extraction = extraction.replace(rows=slice(None))
    pattern = extraction.pattern
    _check_frame(arc, "arc")
    degree = positive_int(degree, "degree", minimum=1)
    step = positive_float(float(as_quantity(grid_step, u.AA, "grid_step").value), "grid_step")
    lamp = lamp_function(lamp_temperature, lamp_spectrum)
    lines = read_line_list(line_list, medium=medium)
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
        raise TypeError("lamp describes a continuum lamp; give continuum= too (the "
                        "arc-lines-only fallback yields fractions)")
    gain, rn, _ = frame_noise_model(arc, what="the arc frame")
    fwhm = line_search.fwhm
    window = extraction.replace(pattern=arc_pattern)
    ex_arc = extract_colors(arc, window)
    ex_cont, n_exp = None, 0
    cont_gain, cont_rn = gain, rn
    if frames:
        cont_gain, cont_rn, _ = frame_noise_model(frames[0], what="the continuum frame")
        combined = _combine(frames)
        n_exp = len(frames)
        ex_cont = extract_colors(combined, window)
        samples = continuum_samples(ex_cont)
    flux, err = arc_spectrum(ex_arc, ex_cont, gain, rn)
    wc, found, model, disp_abs, n_found = solve_arc(
        ex_arc, flux, err, catalog, degree=degree, reference=reference, fwhm=fwhm,
        noise_factor=line_search.noise_factor, gain=gain, rn=rn)
    refined = refine_centres(ex_arc, found, gain, rn, fwhm)
    arc_sol, used = final_arc_fit(wc, model, found, refined, catalog, disp_abs, degree,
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
        return from_continuum(ex_cont, samples, arc_sol, lamp, smoothing, step, cont_gain, cont_rn,
                              n_exp, meta, label)
    return from_lines(arc_sol, refined, used, smoothing, step, meta, label)
