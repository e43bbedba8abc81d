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
   lamp spectrum (blackbody ``lamp_temperature``, in photon units via astropy's
   `~astropy.modeling.physical_models.BlackBody`, or a ``lamp_spectrum`` callable),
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

from collections.abc import Callable

import warnings

import astropy.units as u
import numpy as np

from .._utils.validation import as_quantity, positive_float, positive_int
from ..bayer.pattern import resolve_pattern, validate_pattern
from ..detector import frame_noise_model
from ..exceptions import CalibrationError, FrameError
from ..extract import extract_colors
from ..lamps.linelists import line_list as read_line_list
from .arc import arc_spectrum, solve_arc
from .bootstrap import colour_solution
from .joint import identify_arcs
from .lines import measure_lsf, prepare_frame
from .refine import as_prior, from_prior
from .response import (CharacterizationResult, continuum_samples, from_continuum, from_lines,
                       lamp_function)

__all__ = ["characterize_sensor", "arc_pairs"]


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
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        combined = Combiner(prepared).average_combine()
    combined.meta = frames[0].meta.copy()
    # A pixel masked in any exposure is masked in the average (no rescaled sums).
    combined.mask = np.any([p.mask for p in prepared], axis=0)
    combined.meta["NCOMBINE"] = len(frames)
    combined.meta["COMBTYPE"] = "average"
    return combined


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
                                                  rows=window["rows"],
                                                  dispersion_axis=window["dispersion_axis"],
                                                  pattern=ex_cont.pattern)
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


def characterize_sensor(arc=None, continuum=None, *, arcs=None, line_list=None, prior=None,
                        lamp_temperature=None, lamp_spectrum: Callable | None = None,
                        pattern: str | None = None, rows=None,
                        reference: u.Quantity | None = None, degree: int = 3,
                        smoothing: u.Quantity | None = None, grid_step=5 * u.AA,
                        medium: str | None = None, line_fwhm: float | None = None,
                        noise_factor: float = 5.0, dispersion_axis: int = 1,
                        name: str | None = None) -> CharacterizationResult:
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
        e.g. ``"neon"``); an ``intensity`` column, when present, ties unresolved blends.
    prior : str, `~specutils_colorcal.SensorResponse` or `PriorRefinement`, optional
        A prior curve of this camera (a built-in name, a file): the lines are found
        through its colours and the result is the prior refined in place (needs
        ``continuum``). Default: the free fit.
    lamp_temperature : `~astropy.units.Quantity`, optional
        Blackbody temperature of the continuum lamp: the output is relative QE (not
        with ``prior``, whose curves give the common shape).
    lamp_spectrum : callable, optional
        Relative photon spectrum of the continuum lamp ``f(wavelength) -> array``
        instead of a blackbody. Without either (and without a prior), the output
        holds colour fractions.
    pattern : str, optional
        CFA pattern (default each frame's ``BAYERPAT``).
    rows : slice or array of int, optional
        Cross-dispersion rows of the trace (default all).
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
    medium : {"vacuum", "air"}, optional
        Medium of the line lists (default their meta, else vacuum). Output is vacuum.
    line_fwhm : float, optional
        FWHM of the arc lines in pixels; default measured on the arcs.
    noise_factor : float
        Detection threshold (noise units) of specreduce's line finding (no prior, no
        reference).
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
        Too few arc lines for ``degree``, a line list not covering the arcs.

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
    ...                           lamp_temperature=3200 * u.K, reference=[4500, 7200] * u.AA)
    >>> bool(res.arc_solution.rms < 0.05 * u.AA)
    True
    >>> err = res.sensor.color_fraction(6000 * u.AA, "G") - truth.color_fraction(6000 * u.AA, "G")
    >>> bool(abs(err) < 0.003)
    True
    """
    pairs = arc_pairs(arc, arcs, line_list)
    degree = positive_int(degree, "degree", minimum=1)
    step = positive_float(float(as_quantity(grid_step, u.AA, "grid_step").value), "grid_step")
    if dispersion_axis not in (0, 1):
        raise ValueError(f"dispersion_axis must be 0 or 1, got {dispersion_axis!r}")
    lamp = lamp_function(lamp_temperature, lamp_spectrum)
    refinement = as_prior(prior)
    if refinement is not None and lamp is not None:
        raise TypeError("with prior= the curves' common shape is the prior's; leave out "
                        "lamp_temperature/lamp_spectrum")
    frames = []
    if continuum is not None:
        frames = [continuum] if hasattr(continuum, "data") else list(continuum)
        if not frames:
            raise ValueError("continuum is an empty sequence; give a frame or None")
    elif lamp is not None:
        raise TypeError("lamp_temperature/lamp_spectrum describe a continuum lamp; give "
                        "continuum= too (the arc-lines-only fallback yields fractions)")
    elif refinement is not None:
        raise TypeError("prior= is refined with the continuum's colours; give continuum= "
                        "too")
    fwhm = None if line_fwhm is None else positive_float(line_fwhm, "line_fwhm")
    cfa = _check_frames(pairs, frames, pattern)
    tables = [read_line_list(lines, medium=medium) for _, lines in pairs]
    # The characterisation's frames are summed over the given rows (default all), as
    # they are: no trace search, background or rejection.
    window = dict(rows=slice(None) if rows is None else rows, background="none",
                  reject=False, dispersion_axis=dispersion_axis, window_drift_limit=None)
    ex_cont, combined, n_exp, samples = None, None, 0, None
    if frames:
        cont_gain, cont_rn, _ = frame_noise_model(frames[0], what="the continuum frame")
        combined = _combine(frames)
        n_exp = len(frames)
        ex_cont = extract_colors(combined, pattern=cfa, **window)
        samples = continuum_samples(ex_cont)
    arc_frames, ex_arcs, spectra = [], [], []
    for k, ((frame, _), table) in enumerate(zip(pairs, tables)):
        what = "the arc frame" if len(pairs) == 1 else f"arc frame #{k}"
        gain, rn, _ = frame_noise_model(frame, what=what)
        ex = extract_colors(frame, pattern=cfa, **window)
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
                                     sigma_px=sigma_px, noise_factor=noise_factor,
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
            "constrained_range": [f"{lo:.2f} Angstrom", f"{hi:.2f} Angstrom"]}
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
