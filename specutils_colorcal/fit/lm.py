"""One damped Gauss-Newton (Levenberg-Marquardt) driver for every wavelength fit.

A fit supplies a *problem*: its parameters' effect on λ at the samples
(``wavelength(params)``) and, at given parameters, a *linearisation* holding the
chi-square, the damped step for any damping and the chi-square of a trial point with
the weights frozen (iteratively reweighted least squares: the variances come from the
model at the linearisation point). The driver owns everything else, once:

* Marquardt damping ``(JᵀJ + μ diag JᵀJ) δ = -Jᵀr``, raised tenfold until a step lowers
  chi-square (or is refused: outside the sensor table, outside the search range),
  lowered tenfold after each accepted step;
* convergence: no pixel's λ moves by more than ``tolerance`` in a step that was not
  forced small by damping - or, when no step lowers chi-square any more, the undamped
  Gauss-Newton step itself is negligible (the minimum of noise-free data);
* the search-range rule: λ never leaves ``reference ± search_range``, and a solution
  that ends within 5 % of that edge is refused;
* failure: `~specutils_colorcal.exceptions.ConvergenceError` carrying the best
  parameters reached and the iteration count (as gwcs' ``NoConvergence`` does).

Written by hand: scipy's ``least_squares`` has no hook for frozen IRLS weights, banded
Schur-complement steps or the search-range rule.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Protocol

import numpy as np

from ..exceptions import CalibrationError, ConvergenceError
from .models import with_parameters

if TYPE_CHECKING:
    from .result import FitResult

__all__ = ["Linearisation", "Problem", "LMResult", "minimise", "run_fit", "check_information"]

#: Largest number of damping increases tried within one iteration.
_MAX_DAMPING_TRIES = 30


class Linearisation(Protocol):
    """A problem linearised at given parameters (weights frozen there)."""

    chi2: float

    def step(self, damping: float) -> np.ndarray:
        """The step for Marquardt ``damping`` (0: Gauss-Newton); may raise LinAlgError."""

    def trial_chi2(self, params: np.ndarray) -> float:
        """Chi-square at ``params`` with this linearisation's weights; may raise
        `~specutils_colorcal.exceptions.CalibrationError` (e.g. outside the sensor)."""


class Problem(Protocol):
    """What a fit supplies to `minimise`."""

    def wavelength(self, params: np.ndarray) -> np.ndarray:
        """λ (Å) at the samples' positions for ``params``."""

    def linearise(self, params: np.ndarray) -> Linearisation:
        """The linearisation at ``params``."""

    def advance(self, linearisation: Linearisation) -> None:
        """Called when a step from ``linearisation`` was accepted (IRLS state moves on)."""


@dataclasses.dataclass(frozen=True)
class LMResult:
    """Outcome of `minimise`: the parameters, their λ, iterations and final chi-square."""

    params: np.ndarray
    wavelength: np.ndarray
    iterations: int
    chi2: float


def _outside(lam, reference, search_range) -> bool:
    return reference is not None and bool(np.max(np.abs(lam - reference)) > search_range)


def minimise(problem: Problem, params0, *, reference_wavelength=None,
             search_range: float = np.inf, max_iterations: int = 50,
             tolerance: float = 1e-7, what: str = "the wavelength fit",
             advice: str = "try a lower degree or a closer reference",
             search_advice: str = ("widen search_range (--search-range) or give a closer "
                                   "reference (--reference)"),
             first_check=None) -> LMResult:
    """Minimise a problem's chi-square from ``params0``.

    Parameters
    ----------
    problem : Problem
    params0 : array-like
        Starting parameters.
    reference_wavelength : numpy.ndarray, optional
        Reference λ at the samples (Å); the solution must stay within ``search_range``.
    search_range : float
        Å.
    max_iterations : int
    tolerance : float
        Convergence when no sample's wavelength moves by more than this (Å).
    what, advice, search_advice : str
        Wording of the `ConvergenceError`.
    first_check : callable, optional
        Called with the first linearisation (e.g. to refuse a fit without
        information) before any step.

    Returns
    -------
    LMResult

    Raises
    ------
    ConvergenceError
        Not converged within ``max_iterations``, or stuck at the search range's edge;
        ``exc.params`` are the best parameters reached, ``exc.iterations`` the count.
    """
    params = np.asarray(params0, dtype=float).copy()
    lam = problem.wavelength(params)
    damping, converged, iterations, chi2 = 1e-3, False, 0, np.inf
    for iterations in range(1, max_iterations + 1):
        lin = problem.linearise(params)
        chi2 = lin.chi2
        if iterations == 1 and first_check is not None:
            first_check(lin)
        try:
            gn_move = float(np.max(np.abs(problem.wavelength(params + lin.step(0.0)) - lam)))
        except np.linalg.LinAlgError:
            gn_move = np.inf
        accepted = False
        for _ in range(_MAX_DAMPING_TRIES):
            try:
                trial = params + lin.step(damping)
            except np.linalg.LinAlgError:
                damping *= 10.0
                continue
            lam_trial = problem.wavelength(trial)
            if _outside(lam_trial, reference_wavelength, search_range):
                damping *= 10.0
                continue
            try:
                chi2_trial = lin.trial_chi2(trial)
            except CalibrationError:
                damping *= 10.0
                continue
            if chi2_trial <= chi2 * (1 + 1e-12):
                accepted = True
                break
            damping *= 10.0
        if not accepted:
            # No step lowers chi-square: at the minimum if the full Gauss-Newton step
            # is negligible (noise-free data end here), otherwise stuck.
            converged = gn_move < 10 * tolerance
            break
        moved = float(np.max(np.abs(lam_trial - lam)))
        problem.advance(lin)
        params, lam, chi2 = trial, lam_trial, chi2_trial
        # A tiny step counts as convergence only if it was not forced tiny by damping,
        # or if even the undamped Gauss-Newton step is negligible (at the minimum).
        if moved < tolerance and (damping <= 1e-2 or gn_move < 10 * tolerance):
            converged = True
            break
        damping = max(damping / 10.0, 1e-12)
    if reference_wavelength is not None and np.max(
            np.abs(lam - reference_wavelength)) > 0.95 * search_range:
        raise ConvergenceError(
            f"{what} did not converge: after {iterations} iterations the solution sits at "
            f"the edge of the search range (±{search_range:g} Angstrom around the "
            f"reference); {search_advice}", params=params, iterations=iterations)
    if not converged:
        raise ConvergenceError(f"{what} did not converge after {iterations} iterations; "
                               f"{advice}", params=params, iterations=iterations)
    return LMResult(params=params, wavelength=lam, iterations=iterations, chi2=float(chi2))


def check_information(jtj, what="the wavelength solution") -> None:
    """Refuse a normal matrix that carries no (or degenerate) information on λ(x)."""
    diag = np.diag(jtj)
    if not np.all(np.isfinite(jtj)) or np.any(diag <= 0):
        raise CalibrationError(
            f"the data carry no information on {what}: the colour fractions of the "
            "sensor do not change with wavelength over the reference range, or no "
            "position has two usable colours"
        )
    scale = 1.0 / np.sqrt(diag)
    cond = np.linalg.cond(jtj * scale[:, None] * scale[None, :])
    if not np.isfinite(cond) or cond > 1e13:
        raise CalibrationError(
            f"{what} is not determined by the data (normal matrix condition {cond:.2g}); "
            "lower the degree or use a sensor whose colour fractions change over the range"
        )


def run_fit(problem, *, reference_wavelength=None, search_range: float = 50.0,
            max_iterations: int = 50, tolerance: float = 1e-7, what="the wavelength fit",
            advice="try a lower degree or a closer reference") -> FitResult:
    """Minimise ``problem`` with the one driver and return its `FitResult`."""
    p = problem.p
    try:
        lm = minimise(problem, problem.initial_parameters(),
                      reference_wavelength=reference_wavelength, search_range=search_range,
                      max_iterations=max_iterations, tolerance=tolerance, what=what,
                      advice=advice, first_check=problem.check_first)
    except ConvergenceError as exc:
        if exc.params is not None:
            exc.model = with_parameters(problem.model0, exc.params[:p])
        raise
    return problem.result(lm.params, lm.iterations)
