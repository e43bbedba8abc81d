"""Sensor characterisation: measure a colour sensor's F_c(λ) from arcs and a continuum.

The paper's Section 2: the method needs each colour's response far more precisely
than manufacturers publish it, so it is measured once, on any spectrograph with a
traditional calibration. `characterize_sensor` does this in four steps.

1. **Arc wavelength solution** from one or several arc frames, each with its own
   line list (neon, mercury, ...), taken through the same set-up. An approximate
   λ(x) comes first: with a prior curve (``prior=``) from the continuum's colours
   through it (`specutils_colorcal.characterize.bootstrap`: the package's own
   calibrator), else from ``reference=``, else from specreduce's global line
   matching. The lines are then identified against it, measured - blends at the
   spectrograph's resolution fitted as blends, every sample at its own column with
   one amplitude per colour - and one polynomial λ(x) is fitted to all frames, each
   frame after the first with a pixel shift of its own
   (`specutils_colorcal.characterize.lines`, `specutils_colorcal.characterize.joint`).
   Every line is reported, used or rejected with the reason.
2. **Colour counts of the continuum** (several exposures combined with ccdproc's
   `~ccdproc.Combiner`): every sample keeps its own column, mapped to wavelength
   through the arc solution (the first arc frame's geometry: take the continuum
   beside it) and divided by the dispersion ``|dλ/dx|``.
3. **Per-colour models**. Without a prior, each colour's counts per Å, S_c(λ), are
   fitted by a weighted least-squares cubic B-spline with the knot spacing chosen by
   generalised cross-validation (GCV), and F_c = S_c / Σ S_n is formed from the smooth
   models, with first-order uncertainties (`specutils_colorcal.characterize.response`);
   the line-spread function's blur is removed to second order. With a prior, the
   prior's curves are refined in place - shifted and multiplied by a smooth,
   regularised correction per channel, the continuum modelled through the measured
   line-spread function (`specutils_colorcal.characterize.refine`) - over the prior's
   whole range, with errors that grow where nothing measures the correction.
4. **Output**. With a prior: relative QE on the prior's scale. Without: with a known
   lamp spectrum (``lamp``: a blackbody temperature, in photon units via astropy's
   `~astropy.modeling.physical_models.BlackBody`, or a photon spectrum callable),
   QE_c(λ) ∝ S_c(λ) / lamp(λ) on a common relative scale (the largest value is 1);
   without it, the colour fractions themselves (they sum to 1 at every wavelength,
   meta ``quantity: color_fraction``), which is all a
   `~specutils_colorcal.ColorFractionCalibrator` needs. The meta says which
   (``characterized_from``, ``prior``) and where lines constrain λ(x)
   (``constrained_range``: two wavelengths with their unit).

**Arc-lines-only fallback** (``continuum=None``): the paper's variant. The per-colour
amplitudes of each isolated identified line give F_c at that line's wavelength with
its covariance; a weighted regression spline through them (knots again by GCV)
interpolates between lines, and extrapolates by at most one knot spacing beyond the
outermost lines (inside the arcs' range), where its propagated uncertainty grows.

Bad input: arcs with too few identified lines for the degree, a line list that does
not overlap the arcs, frames of different shape or CFA pattern raise clear errors.
Saturated or NaN pixels of the continuum are **masked**: a colour sample with any
excluded pixel is dropped (never rescaled), with a
`~specutils_colorcal.exceptions.ColorCalWarning` giving the count; more than half of
the samples of a colour dropped is an error.
"""


from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np

from .._utils.deprecation import deprecated_keywords
from .._utils.validation import as_quantity, positive_float
from ..bayer.pattern import resolve_pattern, validate_pattern
from ..detector import frame_noise_model
from ..exceptions import CalibrationError, FrameError
from ..extract import ExtractionOptions, extract_colors
from ..lamps.linelists import line_list as read_line_list
from ..sensor.position import GEOMETRY_KEY, geometry_meta
from .arc import LineSearch, arc_spectrum, solve_arc
from .bootstrap import colour_solution
from .joint import identify_arcs
from .lines import measure_lsf, prepare_frame
from .refine import as_prior, from_prior
from .response import (CharacterizationResult, continuum_samples, from_continuum, from_lines,
                       lamp_function)

__all__ = ["characterize_sensor", "CHARACTERIZATION_EXTRACTION", "arc_pairs"]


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
    combined.meta["COMBTYPE"] = "average"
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
    "reference": "line_search=LineSearch(reference=...)",
    "degree": "line_search=LineSearch(degree=...)",
}
#: The 0.1 keywords that became fields of `LineSearch`.
_SEARCH_FIELDS = {"line_fwhm": "fwhm", "noise_factor": "noise_factor",
                  "reference": "reference", "degree": "degree"}


def _old_keywords(extraction, line_search, lamp, deprecated):
    """(extraction, line search, lamp temperature, lamp spectrum, medium) with the 0.1
    keywords applied."""
    old = deprecated_keywords("characterize_sensor", deprecated, _SPELLINGS)
    window = {k: old[k] for k in ("pattern", "rows", "dispersion_axis") if k in old}
    if window:
        extraction = extraction.replace(**window)
    search = {field: old[k] for k, field in _SEARCH_FIELDS.items() if k in old}
    if search:
        line_search = dataclasses.replace(line_search, **search)
    temperature, spectrum = old.get("lamp_temperature"), old.get("lamp_spectrum")
    if lamp is not None:
        if temperature is not None or spectrum is not None:
            raise TypeError("give lamp= or lamp_temperature=/lamp_spectrum=, not both")
        if callable(lamp) and not isinstance(lamp, u.Quantity):
            spectrum = lamp
        else:
            temperature = lamp
    return extraction, line_search, temperature, spectrum, old.get("medium")


def arc_pairs(arc, arcs, line_list) -> list:
    """The ``(frame, lines)`` pairs of ``arc``/``line_list`` or ``arcs``, checked."""
    if arcs is None:
        if arc is None:
            raise TypeError("give an arc frame (arc=, with line_list=) or arcs=[(frame, "
                            "lines), ...]")
        if line_list is None:
            raise TypeError("give the arc's line list: line_list= (e.g. 'neon')")
        return [(arc, line_list)]
    if arc is not None or line_list is not None:
        raise TypeError("give either arc= with line_list=, or arcs=[(frame, lines), ...], "
                        "not both")
    pairs = list(arcs)
    if not pairs:
        raise ValueError("arcs is empty; give at least one (frame, lines) pair")
    for k, pair in enumerate(pairs):
        if not (isinstance(pair, (tuple, list)) and len(pair) == 2):
            raise TypeError(f"arcs[{k}] must be a (frame, lines) pair, got "
                            f"{type(pair).__name__}")
    return [tuple(p) for p in pairs]


def _check_frames(arcs, frames, pattern):
    """The common CFA pattern of all frames (same shape, same pattern), checked."""
    first = arcs[0][0]
    _check_frame(first, "arc" if len(arcs) == 1 else "arc #0")
    ref_pattern = _frame_pattern(first, pattern, "arc")
    named = [(f, "arc" if len(arcs) == 1 else f"arc #{k}") for k, (f, _) in enumerate(arcs)]
    named += [(f, "continuum" if len(frames) == 1 else f"continuum #{k}")
              for k, f in enumerate(frames)]
    for f, what in named[1:]:
        _check_frame(f, what)
        if np.shape(f.data) != np.shape(first.data):
            raise FrameError(f"the arc has shape {np.shape(first.data)} but the {what} "
                             f"{np.shape(f.data)}; all must be taken on the same setup")
        pat = _frame_pattern(f, pattern, what)
        if pat != ref_pattern:
            raise FrameError(f"the arc's CFA pattern is {ref_pattern} but the {what}'s "
                             f"{pat}; were they cropped or flipped differently?")
    return ref_pattern


def _approximate(frames, ex_arcs, spectra, catalog, prior, cont, ex_cont, *, reference,
                 degree, sigma_px, noise_factor, gain, rn, window):
    """An approximate λ(x) to identify the lines from, and how far to search around it."""
    n = frames[0].n
    x = np.arange(n, dtype=float)
    if prior is not None:
        try:
            model, how, scatter = colour_solution(cont, ex_cont, prior.sensor,
                                                  extraction=window)
        except CalibrationError:
            if reference is None:
                raise
            model = None  # the colours said nothing: the reference is the fallback
        if model is not None:
            lam = model(x)
            disp = abs(float(lam[-1] - lam[0])) / (n - 1)
            tol = dict(shift_tol=max(150.0, 4 * scatter) / disp, scale_tol=0.03,
                       window_tol=max(80.0, 3 * scatter) / disp)
            return model, how, tol
    if reference is not None:
        ref = as_quantity(reference, u.AA, "reference").value
        lo_ref, hi_ref = float(ref[0]), float(ref[-1])
        cat_lo, cat_hi = float(np.min(catalog)), float(np.max(catalog))
        if max(lo_ref, hi_ref) < cat_lo or min(lo_ref, hi_ref) > cat_hi:
            raise CalibrationError(
                f"the line list covers {cat_lo:.1f}-{cat_hi:.1f} Angstrom (vacuum) but the arc "
                f"spans about {min(lo_ref, hi_ref):.1f}-{max(lo_ref, hi_ref):.1f} Angstrom; "
                "use a line list of this lamp covering the arc")

        def model(px):
            return lo_ref + (hi_ref - lo_ref) * np.asarray(px, float) / (n - 1)

        return model, "reference", dict(shift_tol=0.025 * n, scale_tol=0.05,
                                        window_tol=max(0.01 * n, 4 * sigma_px))
    flux, err = spectra[0]
    _, _, sol, _, _ = solve_arc(ex_arcs[0], flux, err, catalog, degree=degree, reference=None,
                                fwhm=2.3548 * sigma_px, noise_factor=noise_factor,
                                gain=gain, rn=rn)
    return (lambda px: np.asarray(sol(np.asarray(px, float)), dtype=float),
            "specreduce global line matching",
            dict(shift_tol=max(4 * sigma_px, 10.0), scale_tol=0.003,
                 window_tol=max(3 * sigma_px, 6.0)))


def characterize_sensor(arc=None, continuum=None, *, arcs=None, line_list=None,
                        prior=None, lamp=None, extraction: ExtractionOptions | None = None,
                        smoothing: u.Quantity | None = None, grid_step=5 * u.AA,
                        line_search: LineSearch | None = None, name: str | None = None,
                        **deprecated) -> CharacterizationResult:
    """Measure a colour sensor's response from arc and continuum exposures.

    Parameters
    ----------
    arc : `~astropy.nddata.CCDData`, optional
        Raw Bayer mosaic of an emission-line lamp (bias/dark subtracted), with
        ``line_list``; or give ``arcs``.
    continuum : `~astropy.nddata.CCDData` or sequence of them, optional
        Raw mosaic(s) of a continuum lamp through the same setup (beside the first
        arc); several are average-combined with ccdproc's `~ccdproc.Combiner`.
        Without it the arc-lines-only fallback is used.
    arcs : sequence of (`~astropy.nddata.CCDData`, line list) pairs, optional
        Several arc frames, each with its own lamp's list, fitted jointly (one λ(x),
        a pixel shift per frame after the first).
    line_list : `~astropy.table.Table`, path or str
        The lamp's lines of ``arc`` (see `specutils_colorcal.lamps.linelists.line_list`;
        e.g. ``"neon"`` or ``"neon+mercury"``, which also says their medium); an
        ``intensity`` column, when present, ties unresolved blends.
    prior : str, `~specutils_colorcal.SensorResponse` or `PriorRefinement`, optional
        A prior curve of this camera (a built-in name, a file): the lines are found
        through its colours and the result is the prior refined in place (needs
        ``continuum``). Default: the free fit.
    lamp : `~astropy.units.Quantity` or callable, optional
        The continuum lamp: a blackbody temperature, or a relative photon spectrum
        ``f(wavelength) -> array``; the output is relative QE (not with ``prior``,
        whose curves give the common shape). Without it (and without a prior), the
        output holds colour fractions.
    extraction : `~specutils_colorcal.extract.ExtractionOptions`, optional
        How the frames are summed: default `CHARACTERIZATION_EXTRACTION` (every row, no
        background or rejection; its ``rows``, ``pattern`` of ``data[0, 0]`` - default
        each frame's ``BAYERPAT`` - and ``dispersion_axis`` are the ones to change).
        Without ``rows`` or ``trace``, every row is summed.
    reference : `~astropy.units.Quantity`, optional
        Approximate wavelengths at the first and last pixel of the first arc: where
        the lines are searched when no prior is given, or when the continuum's colours
        through the prior say nothing (default: specreduce's search over the list's
        range).
    degree : int
        Polynomial degree of the arc solution.
    smoothing : `~astropy.units.Quantity`, optional
        Knot spacing of the free fit's response splines; default chosen by GCV.
    grid_step : `~astropy.units.Quantity`
        Step of the output wavelength grid.
    line_search : `~specutils_colorcal.characterize.LineSearch`, optional
        How the arc's lines are found and fitted: their FWHM (default measured on the
        arcs), the detection threshold of specreduce's line finding (no prior, no
        reference), the approximate ``reference`` wavelengths and the ``degree`` of
        λ(x).
    name : str, optional
        Name of the characterised sensor.
    **deprecated
        The keywords of 0.1 (``lamp_temperature``, ``lamp_spectrum``, ``pattern``,
        ``rows``, ``dispersion_axis``, ``medium``, ``line_fwhm``, ``noise_factor``,
        ``reference``, ``degree``),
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
        Too few arc lines for ``degree``, a line list not covering the arcs.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import SensorResponse
    >>> from specutils_colorcal.lamps.linelists import line_list
    >>> from specutils_colorcal.simulate import (linear_reference, simulate_arc_frame,
    ...                                          simulate_bayer_frame)
    >>> from specutils_colorcal.characterize import LineSearch, characterize_sensor
    >>> truth = SensorResponse.builtin("kai11002-like")
    >>> lam = linear_reference(1500, 4500 * u.AA, 7200 * u.AA)
    >>> neon = line_list("neon")
    >>> arc = simulate_arc_frame(truth, lam, lines=neon["wavelength"].quantity, seed=1,
    ...                          n_rows=24, psf_sigma=1.2)
    >>> cont = simulate_bayer_frame(truth, lam, n_rows=24, temperature=3200 * u.K, seed=2)
    >>> res = characterize_sensor(arc.ccd, cont.ccd, line_list=neon, lamp=3200 * u.K,
    ...     line_search=LineSearch(reference=[4500, 7200] * u.AA))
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
    pairs = arc_pairs(arc, arcs, line_list)
    degree, reference = line_search.degree, line_search.reference
    step = positive_float(float(as_quantity(grid_step, u.AA, "grid_step").value), "grid_step")
    lamp = lamp_function(lamp_temperature, lamp_spectrum)
    refinement = as_prior(prior)
    if refinement is not None and lamp is not None:
        raise TypeError("with prior= the curves' common shape is the prior's; leave out "
                        "lamp=")
    frames = []
    if continuum is not None:
        frames = [continuum] if hasattr(continuum, "data") else list(continuum)
        if not frames:
            raise ValueError("continuum is an empty sequence; give a frame or None")
    elif lamp is not None:
        raise TypeError("lamp describes a continuum lamp; give continuum= too (the "
                        "arc-lines-only fallback yields fractions)")
    elif refinement is not None:
        raise TypeError("prior= is refined with the continuum's colours; give continuum= "
                        "too")
    fwhm = line_search.fwhm
    cfa = _check_frames(pairs, frames, pattern)
    tables = [read_line_list(lines, medium=medium) for _, lines in pairs]
    window = extraction.replace(pattern=cfa)
    ex_cont, combined, n_exp, samples = None, None, 0, None
    if frames:
        cont_gain, cont_rn, _ = frame_noise_model(frames[0], what="the continuum frame")
        combined = _combine(frames)
        n_exp = len(frames)
        ex_cont = extract_colors(combined, window)
        samples = continuum_samples(ex_cont)
    arc_frames, ex_arcs, spectra = [], [], []
    for k, ((frame, _), table) in enumerate(zip(pairs, tables)):
        what = "the arc frame" if len(pairs) == 1 else f"arc frame #{k}"
        gain, rn, _ = frame_noise_model(frame, what=what)
        ex = extract_colors(frame, window)
        flux, err = arc_spectrum(ex, ex_cont, gain, rn)
        label = str(table.meta.get("source_name", "line list"))
        arc_frames.append(prepare_frame(k, ex, flux, err, gain, rn, table, label))
        ex_arcs.append(ex)
        spectra.append((flux, err))
    catalog = np.concatenate([f.wavelengths for f in arc_frames])
    sigma_px = measure_lsf(arc_frames, fwhm)
    gain0, rn0, _ = frame_noise_model(pairs[0][0], what="the arc frame")
    initial, how, tol = _approximate(arc_frames, ex_arcs, spectra, catalog, refinement,
                                     combined, ex_cont, reference=reference, degree=degree,
                                     sigma_px=sigma_px, noise_factor=line_search.noise_factor,
                                     gain=gain0, rn=rn0, window=window)
    arc_sol, features = identify_arcs(arc_frames, initial, degree=degree, line_fwhm=fwhm, **tol)
    lo, hi = arc_sol.constrained_range.to_value(u.AA)
    meta = {"quantity": "relative_qe" if (lamp is not None or refinement is not None)
            else "color_fraction", "medium": "vacuum",
            "characterized_from": ("prior refined with the continuum" if refinement is not None
                                   else "continuum" if frames else "arc-lines"),
            "arc_rms_angstrom": float(arc_sol.rms.to_value(u.AA)),
            "arc_degree": degree, "arc_lines": arc_sol.n_lines,
            "arc_frames": len(pairs), "line_list": " + ".join(f.label for f in arc_frames),
            "line_identification": f"from an approximate solution by {how}",
            "lsf_fwhm_pixel": round(float(arc_sol.lsf_fwhm.to_value(u.pix)), 4),
            "constrained_range": [f"{lo:.2f} Angstrom", f"{hi:.2f} Angstrom"],
            GEOMETRY_KEY: geometry_meta(arc_sol.n_pixels, arc_sol.ref_pixel,
                                        arc_sol.model[1].parameters)}
    if len(pairs) > 1:
        meta["frame_shifts_pixel"] = [round(float(v), 4)
                                      for v in arc_sol.frame_shifts.to_value(u.pix)]
    if lamp_temperature is not None:
        meta["lamp_temperature_K"] = float(as_quantity(lamp_temperature, u.K, "t",
                                                       equivalencies=u.temperature()).value)
    label = name if name is not None else "characterized sensor"
    if refinement is not None:
        return from_prior(samples, arc_sol, refinement, step, cont_gain, cont_rn, n_exp, meta,
                          label, ex_cont)
    if frames:
        return from_continuum(ex_cont, samples, arc_sol, lamp, smoothing, step, cont_gain,
                              cont_rn, n_exp, meta, label)
    return from_lines(arc_sol, features, smoothing, step, meta, label)
