"""The position term from frames: arc + continuum pairs at other places on the chip.

`characterize_sensor` makes the table from one pair (the *reference* pair); each further
pair, with the spectrum elsewhere on the chip (grating tilted, camera moved), gets its
own arc solution here - its lines identified from the reference pair's arc solution
moved by the shift and stretch that best align the two arcs' lines, so no ``reference``
wavelengths are needed for it - and
`specutils_colorcal.characterize.position.fit_position_response` then measures the term
from all pairs. `position_from_pairs` runs both; the command line's
``colorcal characterize --position-pair ARC CONT`` calls it.

One pair alone cannot measure any part of the term: every wavelength falls on one
column only, so its table ``R_c(λ - s_c(x₁(λ)))`` absorbs any shift ``s_c``, common
part and per-colour differences alike (the table is exact for frames with that pair's
λ(x)). A frame elsewhere on the chip is fitted with the ``position`` nuisance for the
differences; the common part needs a second pair.
"""

from __future__ import annotations

import numpy as np

from ..bayer.pattern import resolve_pattern, validate_pattern
from ..detector import frame_noise_model
from ..exceptions import FrameError
from ..extract import ExtractionOptions, extract_colors
from ..lamps.linelists import line_list as read_line_list
from .arc import ArcSolution, LineSearch, arc_spectrum
from .joint import identify_arcs
from .lines import prepare_frame
from .position import fit_position_response

__all__ = ["pair_arc_solution", "position_from_pairs"]


def _pattern(ccd, extraction, what):
    if extraction.pattern is not None:
        return validate_pattern(extraction.pattern)
    meta = getattr(ccd, "meta", {}) or {}
    if meta.get("BAYERPAT") is None:
        raise FrameError(f"the {what} has no BAYERPAT keyword; give the CFA pattern")
    return resolve_pattern(meta, shape=np.shape(ccd.data), as_stored=True)


def pair_arc_solution(arc, line_list, continuum, reference_arc, *,
                      extraction: ExtractionOptions | None = None,
                      line_search: LineSearch | None = None,
                      what: str = "pair") -> ArcSolution:
    """The arc solution of one pair, its lines found from the continuum's colours.

    Parameters
    ----------
    arc, continuum : `~astropy.nddata.CCDData`
        The pair's arc and continuum frames (bias and dark removed), the spectrum at
        the same place on the chip.
    line_list : `~astropy.table.Table`, path or str
        The arc lamp's lines (e.g. ``"neon"``).
    reference_arc : `~specutils_colorcal.characterize.ArcSolution`
        The reference pair's arc solution: the lines are identified from it, moved
        along the chip by the shift (up to 45 % of the columns) and stretch (up to 3 %)
        that best align the two arcs' lines.
    extraction : `~specutils_colorcal.extract.ExtractionOptions`, optional
        The characterisation's (default
        `~specutils_colorcal.characterize.CHARACTERIZATION_EXTRACTION`).
    line_search : `~specutils_colorcal.characterize.LineSearch`, optional
        The line FWHM and the degree of λ(x) (its ``reference`` is not used).
    what : str
        The pair's name in messages.

    Returns
    -------
    `~specutils_colorcal.characterize.ArcSolution`
    """
    from .sensor import CHARACTERIZATION_EXTRACTION

    extraction = CHARACTERIZATION_EXTRACTION if extraction is None else extraction
    line_search = LineSearch() if line_search is None else line_search
    for ccd, kind in ((arc, "arc"), (continuum, "continuum")):
        if not hasattr(ccd, "data") or np.ndim(ccd.data) != 2:
            raise TypeError(f"the {what}'s {kind} must be a 2-D CCDData frame, got "
                            f"{type(ccd).__name__}")
    if np.shape(arc.data) != np.shape(continuum.data):
        raise FrameError(f"the {what}'s arc has shape {np.shape(arc.data)} but its continuum "
                         f"{np.shape(continuum.data)}; a pair is taken on one set-up")
    window = extraction.replace(pattern=_pattern(arc, extraction, f"{what}'s arc"))
    table = read_line_list(line_list)
    gain, rn, _ = frame_noise_model(arc, what=f"the {what}'s arc")
    ex_cont = extract_colors(continuum, window)
    ex_arc = extract_colors(arc, window)
    flux, err = arc_spectrum(ex_arc, ex_cont, gain, rn)
    label = str(table.meta.get("source_name", "line list"))
    frame = prepare_frame(0, ex_arc, flux, err, gain, rn, table, label)
    if int(reference_arc.n_pixels) != frame.n:
        raise FrameError(f"the {what}'s arc has {frame.n} columns, the reference pair's "
                         f"{reference_arc.n_pixels}; the pairs must be taken on one chip")

    def initial(px):
        return np.asarray(reference_arc.model(np.asarray(px, float)), dtype=float)

    tol = dict(shift_tol=0.45 * frame.n, scale_tol=0.03, window_tol=max(0.01 * frame.n, 6.0))
    solution, _ = identify_arcs([frame], initial, degree=line_search.degree,
                                line_fwhm=line_search.fwhm, **tol)
    return solution


def position_from_pairs(sensor, reference, pairs, *, line_list, degree: int = 2,
                        iterations: int = 3, extraction: ExtractionOptions | None = None,
                        line_search: LineSearch | None = None, fit=None,
                        calibration_extraction: ExtractionOptions | None = None):
    """The sensor with its position term, from the reference pair and further pairs.

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse`
        The table characterised from the reference pair (no position term).
    reference : (`~specutils_colorcal.characterize.ArcSolution`, `~astropy.nddata.CCDData`)
        The reference pair's arc solution and continuum frame.
    pairs : sequence of (`~astropy.nddata.CCDData`, `~astropy.nddata.CCDData`)
        One or more further (arc, continuum) pairs, the spectrum elsewhere on the chip.
    line_list : `~astropy.table.Table`, path or str
        The lines of the further pairs' arcs.
    degree : int
        Highest power of the normalised position in the term.
    iterations : int
        Rounds of `~specutils_colorcal.characterize.position.fit_position_response`.
    extraction, line_search : optional
        How the pairs' arcs are extracted and their lines found (see
        `pair_arc_solution`).
    fit, calibration_extraction : optional
        `~specutils_colorcal.fit.FitOptions` and
        `~specutils_colorcal.extract.ExtractionOptions` of the continua's calibrations.

    Returns
    -------
    (`~specutils_colorcal.SensorResponse`, list of ArcSolution, list of solutions)
        The table moved to the centre's response with the term (and its covariance)
        attached; every pair's arc solution (the reference's first) and its continuum's
        calibration with the new sensor.

    Raises
    ------
    ValueError
        No further pair: one pair cannot measure the term (see the module notes).
    """
    pairs = [tuple(p) for p in pairs]
    if not pairs:
        raise ValueError("the position term needs two or more pairs at different places on "
                         "the chip: one pair's table absorbs the whole shift (common part "
                         "and per-colour differences); add an arc + continuum pair with the "
                         "spectrum moved along the dispersion")
    if any(len(p) != 2 for p in pairs):
        raise TypeError("pairs must be (arc, continuum) frame pairs")
    ref_arc, ref_cont = reference
    arcs, continua = [ref_arc], [ref_cont]
    for k, (arc, cont) in enumerate(pairs, start=1):
        arcs.append(pair_arc_solution(arc, line_list, cont, ref_arc, extraction=extraction,
                                      line_search=line_search, what=f"pair #{k}"))
        continua.append(cont)
    moved, solutions = fit_position_response(sensor, continua, arcs, degree=degree,
                                             iterations=iterations, fit=fit,
                                             extraction=calibration_extraction)
    return moved, arcs, solutions
