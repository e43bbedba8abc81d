"""The expected counts of the samples, and the nuisance terms that plug into them.

Every sample k at column x has the expected count

    μ_k(x) = A(x) · m_k(x) + o_k(x),    m_k(x) = W_k(x) · Π γ · R_ch(k)(λ(x))

where ``A(x)`` is the flux (free per column, or smooth), ``W_k`` the profile share,
``R_ch`` the response of the sample's channel (the sensor column, seen through the
response terms), ``γ`` sample-level gain factors and ``o_k`` additive offsets.

A *nuisance term* is one object with a few free parameters, an optional Gaussian prior
on them, and up to four hooks, each optional:

``channel_shift(params)``
    A wavelength shift (Å) per channel: channel c's response is evaluated at
    ``λ - shift_c`` (a sensor curve that is off in wavelength); per channel and column
    for a shift that changes with the position on the chip.
``response_offset(params, λ)``
    An additive change of the channel responses at the wavelengths λ (the error modes
    of a sensor file: `specutils_colorcal.fit.systematics.SensorErrorModes`), applied
    after the shifts and before the transforms.
``transform(params, R)``
    A change of the channel responses that is linear in ``R`` (a gain per channel,
    crosstalk between neighbouring pixels), with its derivative; ``transform_at(params,
    R, λ)`` for one that also depends on λ (a gain tilt), with the extra λ-derivative.
``sample_factor(params)``
    A factor per sample (the row-parity balance of a narrow trace; the lamp drift
    between the exposures of sequential-filter mode: `GroupGains`).
``offset(params)``
    An additive count per sample (a background level).

`SampleModel` combines the terms and returns ``m``, ``dm/dλ``, ``dm/dν``, ``o`` and
``do/dν`` for any λ and nuisance vector ν; the fits (`specutils_colorcal.fit.forward`,
`specutils_colorcal.fit.smooth_flux`) take their Jacobians from it, so a new nuisance
is one class here and nothing else.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from ..exceptions import CalibrationError
from .samples import Samples

__all__ = ["NuisanceTerm", "GroupGains", "BackgroundLevels", "MeasuredOffsets", "SampleModel",
           "Shapes", "default_terms", "group_factors"]


class NuisanceTerm:
    """Base class of the nuisance terms (see the module documentation).

    Subclasses set ``name``, ``labels`` (one per free parameter), ``initial`` and
    optionally ``prior_mean``/``prior_sigma`` (``inf`` means no prior), and override
    the hooks they need. Hooks receive the term's own parameter vector.
    """

    name: str = "nuisance"
    #: True when `offset`'s derivative is one array that never changes (the model may
    #: then keep it, masked, from one call to the next).
    constant_offset_derivative: bool = False

    def __init__(self, labels, initial, *, prior_mean=None, prior_sigma=None) -> None:
        self.labels = tuple(str(label) for label in labels)
        n = len(self.labels)
        self.initial = np.broadcast_to(np.asarray(initial, dtype=float), (n,)).copy()
        self.prior_mean = (np.zeros(n) if prior_mean is None
                           else np.broadcast_to(np.asarray(prior_mean, float), (n,)).copy())
        self.prior_sigma = (np.full(n, np.inf) if prior_sigma is None
                            else np.broadcast_to(np.asarray(prior_sigma, float), (n,)).copy())

    @property
    def n_params(self) -> int:
        return len(self.labels)

    def bind(self, samples: Samples) -> None:
        """Called once with the samples before any hook (for index tables)."""

    # Hooks: each returns None when the term does not act that way.
    def channel_shift(self, params):
        """(shift (Ch,) in Å, d shift / d params (P, Ch)) or None; or, for a shift that
        changes along the dispersion, (shift (Ch, n), d shift / d params (P, Ch, n))."""
        return None

    def response_offset(self, params, lam):
        """(offset (Ch, n), d offset / dλ (Ch, n), d offset / d params (P, Ch, n)) or None."""
        return None

    def transform(self, params, response):
        """(response' (Ch, n), d response' / d params (P, Ch, n), linear map) or None.

        ``linear map`` applies the same (linear in R) change to any array shaped like
        ``response`` (derivatives with respect to λ and to earlier terms)."""
        return None

    def transform_at(self, params, response, lam):
        """`transform` for a change that depends on λ too: (response', d/d params,
        linear map, extra d response'/dλ (Ch, n) or None). By default `transform`."""
        hook = self.transform(params, response)
        return None if hook is None else (*hook, None)

    def sample_factor(self, params):
        """(factor (K, n), d factor / d params (P, K, n)) or None."""
        return None

    def offset(self, params):
        """(offset (K, n) counts, d offset / d params (P, K, n)) or None."""
        return None


class GroupGains(NuisanceTerm):
    """A gain per sample group, group 0 the reference: ``γ_g = exp(ν_g)``.

    The row-parity balance of a narrow trace (two groups: the even and odd colour
    rows), or the lamp drift between the exposures of sequential-filter mode (one group
    per frame). With ``free=False`` the gains are fixed at ``log_gain`` and no parameter
    is fitted.

    Parameters
    ----------
    n_groups : int
    log_gain : array-like, optional
        Starting (or fixed) log gains of groups 0..n-1; group 0's is taken as 0.
    free : bool
    names : sequence of str, optional
        Group names for the labels.
    """

    name = "group gains"

    def __init__(self, n_groups: int, *, log_gain=None, free: bool = True, names=None):
        self.n_groups = int(n_groups)
        lg = np.zeros(self.n_groups) if log_gain is None else np.asarray(log_gain, float)
        self.log_gain = lg - lg[0]
        self.free = bool(free) and self.n_groups > 1
        names = [f"group {g}" for g in range(self.n_groups)] if names is None else list(names)
        labels = [f"log gain {n}" for n in names[1:]] if self.free else []
        super().__init__(labels, self.log_gain[1:] if self.free else [])

    def bind(self, samples: Samples) -> None:
        self._group = samples.group
        self._members = [samples.group == g for g in range(1, self.n_groups)]

    def full_log_gain(self, params) -> np.ndarray:
        """Log gain of every group (group 0 first, 0) for this term's ``params``."""
        lg = self.log_gain.copy()
        if self.free:
            lg[1:] = params
        return lg

    def sample_factor(self, params):
        lg = self.full_log_gain(params)
        if not self.free and not np.any(lg):
            return None
        factor = np.exp(lg)[self._group]
        if not self.free:
            return factor, np.zeros((0,) + factor.shape)
        d = np.stack([np.where(member, factor, 0.0) for member in self._members])
        return factor, d


class BackgroundLevels(NuisanceTerm):
    """An additive background per channel, a Chebyshev polynomial along the dispersion.

    ``o_k(x) = n_k(x) Σ_j ν_(c,j) T_j(t(x))``: the sample's pixel count times the
    channel's per-pixel level, ``t`` the column mapped onto [-1, 1]. For frames without
    room for background sidebands: the level is fitted with the solution. It is
    separable from the flux (multiplicative) through the colour ratio's change with the
    flux along the dispersion; a smooth background costs precision, not accuracy.

    Parameters
    ----------
    n_channels : int
        Channels of the samples (4 for a Bayer frame: R, G1, G2, B).
    degree : int
        Polynomial degree along the dispersion.
    names : sequence of str, optional
        Channel names for the labels.
    prior_sigma : array-like, optional
        1-sigma prior on every channel's coefficients (counts per pixel), one value per
        channel: a background already measured and subtracted (from sidebands) is a
        term with prior mean 0 and its measurement's uncertainty, so that the
        uncertainty - correlated along the dispersion - reaches the covariance.
    """

    name = "background"
    constant_offset_derivative = True

    def __init__(self, n_channels: int, degree: int = 2, *, names=None, prior_sigma=None):
        self.n_channels = int(n_channels)
        self.degree = int(degree)
        names = [f"channel {c}" for c in range(self.n_channels)] if names is None \
            else list(names)
        labels = [f"background {name} c{j}" for name in names for j in range(degree + 1)]
        sigma = None if prior_sigma is None else np.repeat(
            np.broadcast_to(np.asarray(prior_sigma, float), (self.n_channels,)), degree + 1)
        super().__init__(labels, 0.0, prior_sigma=sigma)

    def bind(self, samples: Samples) -> None:
        x = samples.x
        lo, hi = float(np.min(x)), float(np.max(x))
        t = 2.0 * (x - lo) / max(hi - lo, 1.0) - 1.0
        basis = np.polynomial.chebyshev.chebvander(t, self.degree)  # (n, degree+1)
        d = np.zeros((self.n_params,) + samples.counts.shape)
        for c in range(self.n_channels):
            member = samples.color_index == c
            for j in range(self.degree + 1):
                d[c * (self.degree + 1) + j] = np.where(member, samples.n_pixels, 0.0) \
                    * basis[:, j][None, :]
        self._d = d

    def offset(self, params):
        return np.tensordot(params, self._d, axes=1), self._d


class MeasuredOffsets(NuisanceTerm):
    """The uncertainty of an additive offset already measured and subtracted.

    The samples' ``offset_modes`` M (m, K, n) describe the error left by a subtracted
    background as ``Σ_m z_m M[m]`` with independent unit normals ``z``: the term's
    parameters are the ``z`` (prior 0 ± 1), so that the error - correlated along the
    dispersion as the background's spline makes it - is marginalised into the
    solution's covariance exactly.

    Parameters
    ----------
    n_modes : int
        Modes of the samples it is bound to.
    """

    name = "measured background"
    constant_offset_derivative = True

    def __init__(self, n_modes: int):
        n_modes = int(n_modes)
        super().__init__([f"background mode {m}" for m in range(n_modes)], 0.0,
                         prior_sigma=np.ones(n_modes))

    def bind(self, samples: Samples) -> None:
        modes = samples.offset_modes
        if modes is None or modes.shape[0] != self.n_params:
            raise ValueError(f"the samples hold {0 if modes is None else modes.shape[0]} "
                             f"offset modes, the term {self.n_params}")
        self._d = np.asarray(modes, dtype=float)

    def offset(self, params):
        return np.tensordot(params, self._d, axes=1), self._d


@dataclasses.dataclass(frozen=True)
class Shapes:
    """The model per unit flux at given (λ, ν), for the valid samples.

    ``m``, ``dm`` (dm/dλ) and ``offset`` have shape (K, n); ``dm_nu`` and ``doffset_nu``
    (P, K, n), P the free nuisance parameters (zeros where a term does not act).
    Without offset terms ``offset`` is the scalar 0 and ``doffset_nu`` None.
    ``dm_nu_rows``: the parameters whose ``dm_nu`` may not be zero (None: any).
    ``doffset_nu`` may be one array shared by successive calls, and ``dm_nu`` a read-only
    view of zeros when no term acts through the model: never modify them.
    """

    m: np.ndarray
    dm: np.ndarray
    dm_nu: np.ndarray
    offset: np.ndarray
    doffset_nu: np.ndarray
    dm_nu_rows: np.ndarray | None = None


class SampleModel:
    """The expected counts per unit flux of some samples, with nuisance terms.

    Parameters
    ----------
    samples : `~specutils_colorcal.fit.samples.Samples`
    sensor : `~specutils_colorcal.SensorResponse`
        Must hold the columns ``samples.colors``.
    valid : numpy.ndarray of bool, shape (K, n)
        Samples that enter the fit (the others get zero model and derivatives).
    terms : sequence of `NuisanceTerm`
    """

    def __init__(self, samples: Samples, sensor, valid, terms=()) -> None:
        self.samples = samples
        self.sensor = sensor
        self.valid = valid
        self.terms = tuple(terms)
        self._slices = []
        start = 0
        for term in self.terms:
            term.bind(samples)
            self._slices.append(slice(start, start + term.n_params))
            start += term.n_params
        self.n_params = start
        self.labels = tuple(label for term in self.terms for label in term.labels)
        self.initial = (np.concatenate([t.initial for t in self.terms]) if self.terms
                        else np.zeros(0))
        self.prior_mean = (np.concatenate([t.prior_mean for t in self.terms]) if self.terms
                           else np.zeros(0))
        sigma = (np.concatenate([t.prior_sigma for t in self.terms]) if self.terms
                 else np.zeros(0))
        with np.errstate(divide="ignore"):
            self.prior_weight = np.where(np.isfinite(sigma), 1.0 / sigma**2, 0.0)
        self._channel_of_sample = samples.color_index
        self._offset_cache = None
        self._offsets_cache = None
        self._response_cache = None
        self._response_terms = any(
            getattr(type(term), hook) is not getattr(NuisanceTerm, hook)
            for term in self.terms
            for hook in ("channel_shift", "response_offset", "transform", "transform_at"))

    # ---------------------------------------------------------------- priors
    @property
    def n_with_prior(self) -> int:
        """Nuisance parameters with a (finite) prior: each adds its prior's
        pseudo-observation to the chi-square as well as a parameter, so it takes no
        degree of freedom."""
        return int(np.count_nonzero(self.prior_weight > 0))

    def prior_chi2(self, nu) -> float:
        """Σ ((ν - ν₀)/σ)² over the nuisance parameters with a prior."""
        if not self.n_params:
            return 0.0
        return float(np.sum(self.prior_weight * (nu - self.prior_mean) ** 2))

    def prior_gradient(self, nu) -> np.ndarray:
        """(ν - ν₀)/σ² (the gradient of half the prior chi-square)."""
        return self.prior_weight * (nu - self.prior_mean)

    def term_slice(self, term: NuisanceTerm) -> slice:
        """Where ``term``'s parameters sit in the nuisance vector."""
        return self._slices[self.terms.index(term)]

    def term_params(self, nu, term: NuisanceTerm) -> np.ndarray:
        """The part of ``nu`` belonging to ``term``."""
        return nu[self.term_slice(term)]

    # ---------------------------------------------------------------- the model
    def _response(self, lam, nu):
        """Channel responses (Ch, n), d/dλ, d/dν (P, Ch, n), and the rows of d/dν that
        may not be zero; kept for the last (λ, ν) asked (a fit's trial step is the next
        linearisation's point: the same numbers, not computed twice). The arrays are
        shared: callers read them only."""
        cached = self._response_cache
        if cached is not None and np.array_equal(cached[0], lam) \
                and np.array_equal(cached[1], nu):
            qe, dqe, dnu, acting = cached[2]
            return qe, dqe, dnu, acting.copy()
        qe, dqe, dnu, acting = self._response_at(lam, nu)
        self._response_cache = (np.array(lam), np.array(nu), (qe, dqe, dnu, acting.copy()))
        return qe, dqe, dnu, acting

    def _response_at(self, lam, nu):
        colors = self.samples.colors
        n_ch = len(colors)
        shift = np.zeros(n_ch)
        dshift = []  # (slice, d shift / d params (P_t, Ch))
        for term, sl in zip(self.terms, self._slices):
            hook = term.channel_shift(nu[sl])
            if hook is not None:
                shift = _added_shift(shift, hook[0])
                dshift.append((sl, hook[1]))
        if np.any(shift):
            qe = np.empty((n_ch, lam.size))
            dqe = np.empty((n_ch, lam.size))
            for c, column in enumerate(colors):
                q, dq = self.sensor.evaluate_angstrom(lam - shift[c], [column])
                qe[c], dqe[c] = q[0], dq[0]
        else:
            unique = tuple(dict.fromkeys(colors))
            qe, dqe = self.sensor.evaluate_angstrom(lam, unique)
            if len(unique) < n_ch:
                rows = [unique.index(c) for c in colors]
                qe, dqe = qe[rows], dqe[rows]
        if not (np.all(np.isfinite(qe)) and np.all(np.isfinite(dqe))):
            lo, hi = self.sensor.wavelength_range.value
            raise CalibrationError(
                f"the wavelength solution moved outside the sensor table ({lo:.1f} - {hi:.1f})")
        acting = np.zeros(self.n_params, bool)  # the rows of dnu that may not be zero
        dnu = np.zeros((self.n_params,) + qe.shape) if self._response_terms \
            else np.broadcast_to(0.0, (self.n_params,) + qe.shape)  # no term acts here
        for sl, d in dshift:
            dnu[sl] -= (d if d.ndim == 3 else d[:, :, None]) * dqe[None, :, :]
            acting[sl] = True
        for term, sl in zip(self.terms, self._slices):
            hook = term.response_offset(nu[sl], lam)
            if hook is not None:
                qe, dqe = qe + hook[0], dqe + hook[1]
                dnu[sl] = dnu[sl] + hook[2]
                acting[sl] = True
        for term, sl in zip(self.terms, self._slices):
            hook = term.transform_at(nu[sl], qe, lam)
            if hook is None:
                continue
            qe, dq_term, linear, extra = hook
            dqe = linear(dqe) if extra is None else linear(dqe) + extra
            for row in np.flatnonzero(acting):  # a linear map keeps the zero rows zero
                dnu[row] = linear(dnu[row])
            dnu[sl] = dnu[sl] + dq_term
            acting[sl] = True
        return qe, dqe, dnu, acting

    def shapes(self, lam, nu, *, derivatives: bool = True) -> Shapes:
        """m, dm/dλ, dm/dν, o, do/dν at wavelengths ``lam`` (per column) and ``nu``
        (``derivatives=False``: ``dm_nu`` and ``doffset_nu`` None, for a chi-square)."""
        nu = np.asarray(nu, dtype=float)
        qe, dqe, dqe_nu, acting = self._response(lam, nu)
        index = self._channel_of_sample
        w = np.where(self.valid, self.samples.weight, 0.0)
        factor = np.ones_like(w)
        dfactor = []
        for term, sl in zip(self.terms, self._slices):
            hook = term.sample_factor(nu[sl])
            if hook is not None:
                factor = factor * hook[0]
                dfactor.append((sl, hook[1] / np.where(hook[0] != 0, hook[0], 1.0)))
        w = w * factor
        r = np.take_along_axis(qe, index, axis=0)
        m = w * r
        dm = w * np.take_along_axis(dqe, index, axis=0)
        offset, hooks = self._offsets(nu)
        if not derivatives:
            return Shapes(m=m, dm=dm, dm_nu=None, offset=offset, doffset_nu=None)
        dm_nu = np.zeros((self.n_params,) + m.shape) if acting.any() or dfactor \
            else np.broadcast_to(0.0, (self.n_params,) + m.shape)  # (read-only) zeros
        for p in np.flatnonzero(acting):
            if np.any(dqe_nu[p]):
                dm_nu[p] = w * np.take_along_axis(dqe_nu[p], index, axis=0)
        for sl, relative in dfactor:
            dm_nu[sl] = dm_nu[sl] + relative * m[None]
            acting[sl] = True
        doffset = self._offset_derivative(hooks) if hooks else None
        return Shapes(m=m, dm=dm, dm_nu=dm_nu, offset=offset, doffset_nu=doffset,
                      dm_nu_rows=np.flatnonzero(acting))

    def _offsets(self, nu):
        """(the summed offset (K, n), zero at the invalid samples, or the scalar 0; the
        terms' [(term, slice, d offset / d params)]) at ``nu``, kept for the last ``nu``
        asked (a trial step is the next linearisation's point). Shared: read only."""
        cached = self._offsets_cache
        if cached is not None and np.array_equal(cached[0], nu):
            return cached[1], list(cached[2])
        offset, hooks = 0.0, []
        for term, sl in zip(self.terms, self._slices):
            hook = term.offset(nu[sl])
            if hook is not None:
                offset = offset + np.where(self.valid, hook[0], 0.0)
                hooks.append((term, sl, hook[1]))
        self._offsets_cache = (np.array(nu), offset, list(hooks))
        return offset, hooks

    def _offset_derivative(self, hooks):
        """d offset / dν (P, K, n), zero at the invalid samples; one array kept from call
        to call when every offset term's derivative is constant."""
        constant = all(term.constant_offset_derivative for term, _, _ in hooks)
        cached = self._offset_cache
        if constant and cached is not None and len(cached[0]) == len(hooks) and all(
                a is b for a, (_, _, b) in zip(cached[0], hooks)):
            return cached[1]
        doffset = np.zeros((self.n_params,) + self.valid.shape)
        for _, sl, derivative in hooks:  # (added in place: no second array of this size)
            np.add(doffset[sl], np.where(self.valid[None], derivative, 0.0), out=doffset[sl])
        if constant:
            self._offset_cache = ([d for _, _, d in hooks], doffset)
        return doffset


def _added_shift(shift, more) -> np.ndarray:
    """Two channel shifts summed: per channel (Ch,), or per channel and column (Ch, n)."""
    more = np.asarray(more, dtype=float)
    if shift.ndim != more.ndim:
        shift, more = (shift[:, None], more) if shift.ndim == 1 else (shift, more[:, None])
    return shift + more


def default_terms(samples: Samples, fit_groups: bool, log_gain=None):
    """The group-gain term every fit has (fitted or fixed), as a one-element tuple."""
    if samples.n_groups <= 1 and log_gain is None:
        return ()
    return (GroupGains(samples.n_groups, log_gain=log_gain, free=fit_groups),)


def group_factors(drift, names) -> np.ndarray:
    """Gain factor per group from None (all 1), a mapping name -> factor, or a sequence.

    Used for the true lamp drift of sequential-filter frames (one group per filter).
    """
    if drift is None:
        return np.ones(len(names))
    if isinstance(drift, Mapping):
        unknown = [k for k in drift if k not in names]
        if unknown:
            raise ValueError(f"drift names filter(s) {unknown} not among {list(names)}")
        values = np.array([float(drift.get(n, 1.0)) for n in names])
    else:
        values = np.asarray(drift, dtype=float)
        if values.shape != (len(names),):
            raise ValueError(f"drift must give one factor per filter ({len(names)}), "
                             f"got {values.size}")
    if not np.all(np.isfinite(values) & (values > 0)):
        raise ValueError(f"drift factors must be finite and > 0, got {values.tolist()}")
    return values
