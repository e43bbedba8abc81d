"""Which CFA pattern the colours fit: the check behind a failed or poor Bayer fit.

A wrong ``BAYERPAT`` (or Bayer offsets, or ``ROWORDER``) gives every sample the wrong
colour; the fit then fails or ends far from the data, and its own error would point
at the search range or the reference. The samples do not depend on the pattern, only
the colour each is given (`~specutils_colorcal.extract.ExtractedColors.with_pattern`),
so the other three patterns are tried on the same extraction, each with a full fit.
The check never switches silently: it raises `PatternMismatchError` naming the pattern
that fits; ``pattern="auto"`` asks for the best-fitting one instead (`best_pattern`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..fit.misfit import CHI2_LIMIT
from ..exceptions import CalibrationError
from .prepare import relabel, single_frames

__all__ = ["PATTERNS", "PatternMismatchError", "PatternTrial", "try_patterns",
           "check_pattern", "check_stack", "stack_text", "best_pattern", "POOR_FIT_CHI2"]

#: The four Bayer patterns, as the pattern of ``data[0, 0]``.
PATTERNS = ("RGGB", "GRBG", "GBRG", "BGGR")

#: Reduced chi-square of a converged fit above which the other patterns are tried.
POOR_FIT_CHI2 = CHI2_LIMIT

#: A pattern "fits" when its reduced chi-square is below this and below a quarter of
#: the declared pattern's.
_FITS_CHI2 = CHI2_LIMIT


class PatternMismatchError(CalibrationError):
    """The colours fit another CFA pattern than the one declared.

    Attributes
    ----------
    declared, fitting : str
        The pattern used (of ``data[0, 0]``) and the one the colours fit.
    chi2 : dict
        Reduced chi-square of every pattern tried (``inf``: the fit failed).
    """

    def __init__(self, message: str, *, declared: str, fitting: str, chi2: dict) -> None:
        super().__init__(message)
        self.declared, self.fitting, self.chi2 = declared, fitting, dict(chi2)

    def __reduce__(self):
        return (_rebuild, (str(self), self.declared, self.fitting, self.chi2))


def _rebuild(message, declared, fitting, chi2):
    return PatternMismatchError(message, declared=declared, fitting=fitting, chi2=chi2)


@dataclasses.dataclass(frozen=True)
class PatternTrial:
    """The fit of one CFA pattern: ``prepared`` input, ``result`` (None when the fit
    failed, with ``error``) and its ``chi2`` (reduced; ``inf`` on failure)."""

    pattern: str
    prepared: object
    result: object | None
    chi2: float
    error: Exception | None = None


def try_patterns(prepared, calibrator, run, patterns=PATTERNS) -> dict:
    """`PatternTrial` of each pattern: the prepared samples relabelled and fitted.

    ``run(prepared)`` is the fit (the calibrator's); a `CalibrationError` it raises is
    recorded as a failed trial.
    """
    trials = {}
    for pattern in patterns:
        candidate = relabel(prepared, calibrator, pattern)
        try:
            result = run(candidate)
        except CalibrationError as exc:
            trials[pattern] = PatternTrial(pattern, candidate, None, np.inf, exc)
            continue
        chi2 = float(result.reduced_chi2)
        trials[pattern] = PatternTrial(pattern, candidate, result,
                                       chi2 if np.isfinite(chi2) else np.inf)
    return trials


def _declared_text(prepared, declared: str) -> str:
    ex = prepared.frames[0][0] if prepared.frames else None
    source = getattr(ex, "pattern_source", None) if ex is not None else None
    return source or f"the pattern {declared}"


def _chi2_text(chi2: float, pattern: str) -> str:
    if not np.isfinite(chi2):
        return f"with {pattern} the fit fails"
    return f"{chi2:.3g} with {pattern}"


def check_pattern(prepared, calibrator, run, declared_chi2: float) -> None:
    """Raise `PatternMismatchError` when another pattern fits the colours.

    Called after the declared pattern's fit failed (``declared_chi2 = inf``) or fitted
    poorly; returns quietly when no other pattern does better (the problem lies
    elsewhere, and the caller's own error or warning stands).
    """
    declared = prepared.frames[0][0].pattern
    others = [p for p in PATTERNS if p != declared]
    trials = try_patterns(prepared, calibrator, run, others)
    best = min(trials.values(), key=lambda t: t.chi2)
    if not (best.chi2 < _FITS_CHI2 and best.chi2 < 0.25 * declared_chi2):
        return
    chi2 = {declared: declared_chi2, **{p: t.chi2 for p, t in trials.items()}}
    raise PatternMismatchError(
        f"{_declared_text(prepared, declared)} but the colours fit {best.pattern} at "
        f"data[0, 0] (reduced chi-square {best.chi2:.3g} with {best.pattern}; "
        f"{_chi2_text(declared_chi2, declared)}): check BAYERPAT, ROWORDER and the Bayer offsets "
        f"(XBAYROFF, YBAYROFF), or pass pattern='{best.pattern}' (--pattern "
        f"{best.pattern}), or pattern='auto' (--pattern auto)",
        declared=declared, fitting=best.pattern, chi2=chi2)


def check_stack(prepared, calibrator, run) -> list[float]:
    """Each frame of a stack whose joint fit failed, fitted alone: its reduced chi-square.

    A frame that fails or fits poorly alone gets the pattern check (`check_pattern`):
    `PatternMismatchError` names the frame (counting from 0) and the pattern its colours
    fit. Otherwise the frames' reduced chi-square values are returned (``inf``: that
    frame's fit failed too), for the caller's message.
    """
    parts = single_frames(prepared, calibrator)
    chi2 = []
    for i, part in enumerate(parts):
        try:
            value = float(run(part).reduced_chi2)
        except CalibrationError:
            value = np.inf
        if not value <= POOR_FIT_CHI2:
            try:
                check_pattern(part, calibrator, run, value)
            except PatternMismatchError as exc:
                raise PatternMismatchError(
                    f"frame {i} of the {len(parts)} stacked (counting from 0): {exc}",
                    declared=exc.declared, fitting=exc.fitting, chi2=exc.chi2) from None
        chi2.append(value)
    return chi2


def stack_text(chi2: list[float]) -> str:
    """What the single-frame fits of a failed stack (`check_stack`) say."""
    failing = [i for i, c in enumerate(chi2) if not c <= POOR_FIT_CHI2]
    if failing:
        return (f"Fitted alone, frame(s) {', '.join(map(str, failing))} (counting from 0) of "
                f"the {len(chi2)} stacked fail or fit poorly too: look at those frames")
    values = ", ".join(f"{c:.3g}" for c in chi2)
    return (f"Every one of the {len(chi2)} stacked frames fits alone (reduced chi-square "
            f"{values}) but not jointly: they do not share one wavelength solution (another "
            "set-up, or the spectrum moved between them); stack only frames of one set-up")


def best_pattern(prepared, calibrator, run) -> PatternTrial:
    """The best-fitting of the four patterns (``pattern="auto"``).

    Raises
    ------
    CalibrationError
        No pattern gives a fit (the last failure's message, with every pattern's).
    """
    trials = try_patterns(prepared, calibrator, run)
    best = min(trials.values(), key=lambda t: t.chi2)
    if best.result is None:
        raise CalibrationError(
            "no CFA pattern fits the colours (tried " + ", ".join(PATTERNS) + f"): "
            f"{best.error}") from best.error
    return best
