"""`FitOptions`: what the fit of a wavelength solution is told.

One frozen, validated object holds the estimator, the λ(x) model, how far the solution
may move, the flux model, the group gains (the two colour rows of a narrow trace; the
lamp's drift between sequential exposures), a fitted background and the sensor
nuisances. The calibrator, the batch, the command line and the planner
(`specutils_colorcal.planner`) take the same object.
"""

from __future__ import annotations

import dataclasses
import types
from collections.abc import Mapping

import astropy.units as u
import numpy as np

from .._utils.validation import as_quantity, positive_float, positive_int
from .models import KINDS
from .sensor_terms import DEFAULT_PRIORS, check_nuisances

__all__ = ["FitOptions", "METHODS", "FLUX_MODELS", "ROW_BALANCES"]

#: The estimators: the forward model, the paper's.
METHODS: tuple[str, ...] = ("forward", "paper")
#: How the lamp's flux along the dispersion is modelled.
FLUX_MODELS: tuple[str, ...] = ("per-position", "smooth")
#: Whether the even/odd row gains of a Bayer trace are fitted.
ROW_BALANCES: tuple[str, ...] = ("auto", "fit", "fixed")


def _choice(value, allowed, name: str) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
    return value


def _prior_kind(name: str) -> str:
    return "crosstalk" if name == "crosstalk-slope" else name


def _nuisances(value) -> types.MappingProxyType:
    """name -> 1-sigma prior (the default where None) of the nuisances asked for."""
    if isinstance(value, Mapping):
        names, _ = check_nuisances(list(value), None)
        priors: dict = {}
        for name, prior in value.items():
            if prior is None:
                continue
            kind = _prior_kind(name)
            checked = check_nuisances((), {kind: prior})[1][kind]
            if priors.get(kind, checked) != checked:
                raise ValueError(f"nuisances give crosstalk and crosstalk-slope different "
                                 f"priors ({priors[kind]:g} and {checked:g}); they share one: "
                                 "give it once")
            priors[kind] = checked
    else:
        names, priors = check_nuisances(value, None)
    sigma = dict(DEFAULT_PRIORS, **priors)
    return types.MappingProxyType({n: sigma[_prior_kind(n)] for n in names})


@dataclasses.dataclass(frozen=True)
class FitOptions:
    """How the wavelength solution is fitted.

    Every field is checked on construction (a `TypeError` or `ValueError` naming it);
    `replace` gives a changed copy, checked again.

    Parameters
    ----------
    method : {"forward", "paper"}
        The estimator: every colour sample modelled at its true position
        (``forward``, default, `specutils_colorcal.fit.forward`), or the paper's, each
        2x2 cell's colour fractions inverted alone
        (`specutils_colorcal.paper.estimator`; biased on a real mosaic, for
        comparison).
    model : {"chebyshev", "legendre", "polynomial", "spline"}
        Family of λ(x).
    degree : int
        Degree of the polynomial λ(x) (a spline is cubic).
    n_knots : int, optional
        Interior knots of the spline (default 8).
    search_range : `~astropy.units.Quantity`
        How far from the reference the solution may move (default 50 Å).
    flux : {"per-position", "smooth"}
        The lamp's unknown flux along the dispersion: free at every position
        (``per-position``, default: nothing about the lamp assumed, so flux structure
        of any shape cannot bias λ), or a cubic spline in log flux with knots every
        ``flux_knot_spacing`` pixels (`specutils_colorcal.fit.smooth_flux`: about
        30 % lower zero-point error for a continuum lamp, biased by flux structure
        narrower than the knots). Sequential-filter observations always use
        ``per-position``.
    flux_knot_spacing : float
        Knot spacing (pixels) of the smooth flux model.
    row_balance : {"auto", "fit", "fixed"}
        Whether the relative gain of the two colour rows of a Bayer trace is fitted
        (needed for traces narrower than ~2 pixels RMS, where the two rows sample the
        profile differently; ``auto`` fits it only then).
    fit_drift : bool
        Sequential-filter observations: fit one lamp-drift factor per exposure with
        λ(x) (default); False fixes them at 1.
    background_degree : int, optional
        Fit an additive background per colour, a polynomial of this degree along the
        dispersion, with the solution (for frames without room for sidebands: give
        `~specutils_colorcal.extract.ExtractionOptions` ``background="none"`` then);
        default none.
    nuisances : sequence of str or mapping
        Sensor nuisances fitted with the solution, each with a Gaussian prior and
        marginalised into its covariance (`specutils_colorcal.fit.sensor_terms`):
        ``gain`` (a relative gain per channel), ``tilt`` (its linear change across the
        sensor table), ``shift`` (a wavelength shift per sensor curve), ``crosstalk``
        (the nearest-neighbour fraction of a Bayer mosaic), ``crosstalk-slope``
        (and its change with wavelength), ``position`` (the differences between the
        curves' shifts with the position on the chip; their common part stays at the
        sensor file's position term, or 0) and ``order2`` (the efficiency of the
        grating's second order, λ/2 light through the same curves, for the
        calibrator's ``lamp``). A mapping gives each one's 1-sigma prior (None: the
        default, ``gain`` 0.02 in log gain, ``tilt`` 0.02, ``shift`` 0.5 Å and
        ``position`` 5 Å - Quantities too -, ``crosstalk`` 0.05, ``order2`` 0.05); it
        reads back as such a mapping.
    max_iterations : int
        Iterations before the fit is declared not converged.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.fit import FitOptions
    >>> options = FitOptions(degree=4, flux="smooth", nuisances={"shift": 0.2 * u.AA})
    >>> options.degree, options.flux, dict(options.nuisances)
    (4, 'smooth', {'shift': 0.2})
    >>> options.replace(method="paper").method
    'paper'
    >>> FitOptions(row_balance="yes")
    Traceback (most recent call last):
    ...
    ValueError: row_balance must be one of ('auto', 'fit', 'fixed'), got 'yes'
    """

    method: str = "forward"
    model: str = "chebyshev"
    degree: int = 3
    n_knots: int | None = None
    search_range: u.Quantity = 50 * u.AA
    flux: str = "per-position"
    flux_knot_spacing: float = 16.0
    row_balance: str = "auto"
    fit_drift: bool = True
    background_degree: int | None = None
    nuisances: Mapping = ()
    max_iterations: int = 50

    def __post_init__(self):
        def set_(name, value):
            object.__setattr__(self, name, value)

        _choice(self.method, METHODS, "method")
        _choice(self.model, KINDS, "model")
        set_("degree", positive_int(self.degree, "degree", minimum=1))
        if self.n_knots is not None:
            set_("n_knots", positive_int(self.n_knots, "n_knots"))
        search = as_quantity(self.search_range, u.AA, "search_range")
        if search.size != 1 or not (np.isfinite(search.value) and search.value > 0):
            raise ValueError(f"search_range must be one finite wavelength > 0, got "
                             f"{self.search_range!r}")
        set_("search_range", search.reshape(()))
        _choice(self.flux, FLUX_MODELS, "flux")
        set_("flux_knot_spacing", positive_float(self.flux_knot_spacing, "flux_knot_spacing"))
        _choice(self.row_balance, ROW_BALANCES, "row_balance")
        if not isinstance(self.fit_drift, (bool, np.bool_)):
            raise TypeError(f"fit_drift must be True or False, got {self.fit_drift!r}")
        set_("fit_drift", bool(self.fit_drift))
        if self.background_degree is not None:
            set_("background_degree", positive_int(self.background_degree,
                                                   "background_degree", minimum=0))
        set_("nuisances", _nuisances(self.nuisances))
        set_("max_iterations", positive_int(self.max_iterations, "max_iterations"))

    # a read-only mapping does not pickle: its plain copy travels (Dask workers)
    def __getstate__(self):
        state = dict(self.__dict__)
        state["nuisances"] = dict(state["nuisances"])
        return state

    def __setstate__(self, state):
        for name, value in state.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "nuisances", types.MappingProxyType(dict(self.nuisances)))

    def __hash__(self):
        return hash(tuple(dict(self.nuisances).items())) ^ hash(
            (self.method, self.model, self.degree, self.flux, self.max_iterations))

    def replace(self, **changes) -> FitOptions:
        """A copy with some fields changed (checked like the original)."""
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            raise TypeError(f"FitOptions has no field {unknown[0]!r}; the fields are "
                            f"{', '.join(f.name for f in dataclasses.fields(self))}")
        if "nuisances" not in changes:
            changes["nuisances"] = dict(self.nuisances)
        return dataclasses.replace(self, **changes)

    @property
    def nuisance_priors(self) -> dict:
        """The priors of the nuisances fitted, by kind (``crosstalk-slope`` shares
        ``crosstalk``'s), as `~specutils_colorcal.fit.sensor_terms.sensor_terms` takes
        them."""
        return {_prior_kind(n): v for n, v in self.nuisances.items()}

    @property
    def model_degree(self) -> int:
        """The degree of λ(x): ``degree``, or 3 for the (cubic) spline."""
        return 3 if self.model == "spline" else self.degree
