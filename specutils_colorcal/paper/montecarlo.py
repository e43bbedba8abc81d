"""The paper's Monte-Carlo experiment (Section 3) and its signal sweep (Fig. 8).

`run_paper_monte_carlo` draws ``runs`` random distorted solutions, simulates the
paper's observation (one pixel of each colour per location, a blackbody lamp, shot
and read noise, ADC rounding), recovers the solution with the paper's estimator and
returns the distribution of RV errors beside the Eq. 14 prediction and the
Cramér-Rao bound. The runs are vectorised in chunks.
"""

from __future__ import annotations

import dataclasses
import time

import astropy.units as u
import numpy as np

from .._utils.deprecation import deprecated_keywords
from .._utils.validation import positive_int
from ..detector import Detector
from ..sensor import resolve_sensor
from ..simulate.paper import simulate_paper_observation
from ..simulate.solutions import distorted_solutions, linear_reference
from .budget import ErrorBudget, error_budget
from .estimator import paper_estimate

__all__ = ["MonteCarloResult", "run_paper_monte_carlo", "signal_sweep", "PAPER_SETUP"]


@dataclasses.dataclass(frozen=True)
class MonteCarloResult:
    """Outcome of `run_paper_monte_carlo`.

    Attributes
    ----------
    rv_errors : `~astropy.units.Quantity`
        The perceived RV error of each run (m/s).
    budget : `~specutils_colorcal.paper.precision.ErrorBudget`
        Eq. 10-14 prediction and Cramér-Rao bound of the configuration.
    elapsed : `~astropy.units.Quantity`
        Wall time of the runs.
    examples : dict
        The first few runs in full, for figures: ``true`` and ``recovered``
        wavelengths (Å, shape (k, n)), per-colour ``estimates`` and ``sigma``
        (shape (K, k, n)).
    """

    rv_errors: u.Quantity
    budget: ErrorBudget
    elapsed: u.Quantity
    examples: dict

    @property
    def runs(self) -> int:
        return int(self.rv_errors.size)

    @property
    def rv_error_std(self) -> u.Quantity:
        return np.std(self.rv_errors, ddof=1) if self.runs > 1 else 0 * u.m / u.s

    @property
    def rv_error_mean(self) -> u.Quantity:
        return np.mean(self.rv_errors)

    @property
    def ratio_to_prediction(self) -> float:
        """Monte-Carlo std / Eq. 14 (the paper: 1035 / 1162 = 0.89)."""
        return float(self.rv_error_std / self.budget.rv_predicted)

    def summary(self) -> dict:
        """The JSON-ready summary printed by ``colorcal simulate --json``."""
        return {
            "runs": self.runs,
            "rv_error_std_m_s": float(self.rv_error_std.to_value(u.m / u.s)),
            "rv_error_mean_m_s": float(self.rv_error_mean.to_value(u.m / u.s)),
            "rv_error_predicted_m_s": float(self.budget.rv_predicted.to_value(u.m / u.s)),
            "rv_crlb_m_s": float(self.budget.rv_crlb.to_value(u.m / u.s)),
            "ratio_std_to_predicted": self.ratio_to_prediction,
            "elapsed_s": float(self.elapsed.to_value(u.s)),
        }


#: The paper's set-up (Section 3): the keywords `error_budget` and
#: `run_paper_monte_carlo` take for it, with the paper's values.
PAPER_SETUP = {"start": 4700 * u.AA, "end": 7000 * u.AA, "n_pixels": 4008,
               "temperature": 6000 * u.K, "exposures": 1, "pixels_per_colour": 1,
               "fill_fraction": 0.9}


def run_paper_monte_carlo(sensor="kai11002-like", detector: Detector | None = None, *,
                          runs: int = 1000, seed=None, max_shift=1 * u.AA,
                          search_range=20 * u.AA, chunk: int = 100, n_examples: int = 5,
                          progress=None, **setup) -> MonteCarloResult:
    """Repeat the paper's simulation ``runs`` times.

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse` or str
    detector : `~specutils_colorcal.detector.Detector`, optional
        Default the paper's KAI-11002.
    runs : int
    seed : int or `numpy.random.Generator`, optional
        Randomness: a seed, or the generator to draw from.
    max_shift : `~astropy.units.Quantity`
        Largest move of either end in the random distortion.
    search_range : `~astropy.units.Quantity`
        Window of the per-colour inversion.
    chunk : int
        Runs simulated at once (memory ~ chunk x n_pixels x 100 bytes).
    n_examples : int
        Runs kept in full for figures.
    progress : callable, optional
        Called with the number of runs done after each chunk.
    **setup
        The paper's set-up, as `~specutils_colorcal.paper.budget.error_budget` takes
        it (`PAPER_SETUP` holds the defaults): ``start``, ``end`` and ``n_pixels`` (the
        linear reference solution), ``temperature`` (the blackbody lamp),
        ``exposures`` and ``pixels_per_colour`` (readings combined per colour and
        location), ``fill_fraction`` (brightest pixel of one exposure / full well).
        ``rng=`` (0.1) is ``seed=``, with a `DeprecationWarning`; any other keyword is
        a `TypeError`.

    Examples
    --------
    >>> from specutils_colorcal.paper.montecarlo import run_paper_monte_carlo
    >>> result = run_paper_monte_carlo(runs=50, seed=1)
    >>> bool(0.6 < result.ratio_to_prediction < 1.2)
    True
    """
    unknown = sorted(set(setup) - set(PAPER_SETUP) - {"rng"})
    if unknown:
        raise TypeError(f"run_paper_monte_carlo() got an unexpected keyword argument "
                        f"{unknown[0]!r}; the set-up takes {', '.join(PAPER_SETUP)}")
    rng = deprecated_keywords("run_paper_monte_carlo", {"rng": setup.pop("rng")},
                              {"rng": "seed= (a seed or a Generator)"})["rng"] \
        if "rng" in setup else None
    if rng is not None and seed is not None:
        raise TypeError("give rng or seed, not both")
    rng = np.random.default_rng(seed if rng is None else rng)
    setup = {**PAPER_SETUP, **setup}
    start, end, n_pixels = setup["start"], setup["end"], setup["n_pixels"]
    sensor = resolve_sensor(sensor)
    detector = Detector() if detector is None else detector
    runs = positive_int(runs, "runs")
    chunk = positive_int(chunk, "chunk")
    budget = error_budget(sensor, detector, **setup)
    ref = linear_reference(n_pixels, start, end)
    t0 = time.perf_counter()
    errors = []
    examples = {}
    done = 0
    while done < runs:
        n = min(chunk, runs - done)
        lam = distorted_solutions(n, n_pixels, start, end, max_shift=max_shift, rng=rng)
        obs = simulate_paper_observation(sensor, lam, detector,
                                         temperature=setup["temperature"],
                                         exposures=setup["exposures"],
                                         pixels_per_colour=setup["pixels_per_colour"],
                                         fill_fraction=setup["fill_fraction"],
                                         scale_wavelength=ref, rng=rng)
        est = paper_estimate(sensor, obs.adu, ref, gain=detector.gain,
                             search_range=search_range)
        errors.append(est.rv_error(lam).to_value(u.m / u.s))
        if done == 0 and n_examples:
            k = min(n_examples, n)
            examples = {"true": lam[:k], "recovered": est.combined[:k],
                        "estimates": est.wavelength[:, :k], "sigma": est.sigma_wavelength[:, :k],
                        "reference": ref}
        done += n
        if progress is not None:
            progress(done)
    elapsed = (time.perf_counter() - t0) * u.s
    return MonteCarloResult(rv_errors=np.concatenate(errors) * (u.m / u.s), budget=budget,
                            elapsed=elapsed, examples=examples)


def signal_sweep(sensor="kai11002-like", *, well_depths=None, read_noise: float = 30.0,
                 bits: int = 14, exposures: int = 1, pixels_per_colour: int = 1,
                 **budget_kwargs) -> dict:
    """Predicted RV error against signal (the paper's Fig. 8), from Eq. 14 and the CRLB.

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse` or str
    well_depths : array-like, optional
        Full wells in electrons (default 10^4 .. 10^7, log spaced).
    read_noise, bits :
        Detector properties kept fixed over the sweep.
    exposures, pixels_per_colour : int
        Readings combined.

    Returns
    -------
    dict
        ``signal`` (electrons at the brightest pixel, combined), ``rv_predicted`` and
        ``rv_crlb`` (m/s Quantities).
    """
    wells = np.logspace(4, 7, 25) if well_depths is None else np.asarray(well_depths, float)
    sensor = resolve_sensor(sensor)
    pred, crlb, signal = [], [], []
    for well in wells:
        det = Detector(well_depth=float(well), read_noise=read_noise, bits=bits)
        b = error_budget(sensor, det, exposures=exposures, pixels_per_colour=pixels_per_colour,
                         **budget_kwargs)
        pred.append(b.rv_predicted.to_value(u.m / u.s))
        crlb.append(b.rv_crlb.to_value(u.m / u.s))
        signal.append(0.9 * well * exposures * pixels_per_colour)
    return {"signal": np.array(signal), "rv_predicted": np.array(pred) * (u.m / u.s),
            "rv_crlb": np.array(crlb) * (u.m / u.s), "well_depth": wells}
