"""Sensor nuisances: the ways a sensor file is commonly off, fitted with the solution.

Each is a `~specutils_colorcal.fit.terms.NuisanceTerm` with a Gaussian prior (mean 0),
so that it is marginalised into the solution's covariance:

`ChannelGains` (``"gain"``)
    A relative gain per channel, ``R'_c = exp(ν_c) R_c``: a flat field or dye ageing
    that the file does not hold. The gain common to all channels is the flux's, so only
    the prior fixes it (harmless: it moves nothing). One channel's gain changes its
    colour ratios by a constant factor, which the fit can tell from a change of λ only
    through the curvature of the ratio with λ: it is strongly correlated with λ(x), and
    its prior sets how much precision it costs.
`ChannelTilts` (``"tilt"``)
    A gain per channel that changes linearly with λ across the sensor table,
    ``R'_c = exp(τ_c t(λ)) R_c`` with t from -1 to 1 over the table: a curve measured
    with a tilt (lamp temperature, detector calibration). Its constant part is the
    gain's (fit both to have both); the common tilt of all channels is the flux's.
`ChannelResponse` (``"response"``)
    A log gain per channel that changes smoothly along the dispersion,
    ``R'_c(x) = exp(g_c(x)) R_c`` with ``g_c`` a cubic B-spline in the column with
    knots every ~100 pixels (`RESPONSE_KNOT_SPACING`: half the scale of the patterns
    it is meant for, which knots at that scale leave partly unfitted), the prior 0 ±
    0.0025 the RMS of ``g_c`` it allows: an unflattened low-frequency pixel response
    different per colour (a flat that does not hold the colour filters' variation
    across the chip). The part common to all channels is the
    flux's (only the prior fixes it); the differences change the colour ratios locally,
    as a change of λ(x) would, so the term costs precision - the price of not trusting
    the flat beyond its prior - and it removes the bias such a pattern causes.
`ChannelShifts` (``"shift"``)
    A wavelength shift per sensor curve, channel c seen at ``λ - ν_c`` (curves
    measured with a monochromator off by ``ν_c``). The shift common to all curves is
    *exactly* degenerate with the zero point of λ(x): only its prior bounds it, and the
    zero point's error cannot fall below that prior divided by sqrt(number of curves).
    The differences between the curves' shifts are measured by the data.
`PositionShifts` (``"position"``)
    The curves' shift with the position on the chip, ``s_c(x) = Σ_j a_{c,j} u(x)^j``
    (`specutils_colorcal.sensor.position`): the *differences* between the curves'
    coefficients are fitted (an orthonormal set of contrasts, each with the prior, mean
    the sensor file's own differences or 0); the part common to all curves is exactly
    degenerate with λ(x) and stays at the sensor file's value (0 without a position
    term). `SensorPosition` applies a sensor file's position term, with nothing fitted.
`Crosstalk` (``"crosstalk"``)
    The fraction α of each pixel's signal that reaches each of its four nearest
    neighbours (symmetric), ``R' = (1 - 4α) R + α Σ_nn R_nn``: on a Bayer mosaic R and B
    each have two G1 and two G2 neighbours and each green two R and two B. It mixes the
    colour ratios towards their mean, which changes their slope with λ: it is
    separable from λ(x) for a smooth λ(x), with some correlation. ``"crosstalk-slope"``
    lets the fraction change linearly with λ across the sensor table (optical
    crosstalk grows towards the red), one more parameter with the same prior.
`SecondOrder` (``"order2"``)
    The grating's second order: at column x the pixels also receive light of λ(x)/2,
    ``R'_c(λ) = R_c(λ) + ε · ½ S(λ/2)/S(λ) · R_c(λ/2)``, with ε the second-order
    efficiency relative to the first (one parameter, prior 0 ± 0.05), ``S`` the lamp's
    photon spectrum (`~specutils_colorcal.lamps.ContinuumLamp`; the ½: a pixel spans
    half as many Å in the second order) and ``R_c`` the same curves, with the
    line-spread function at half its width in Å. Zero where λ/2 is below the sensor
    table or the cut-on of an order-blocking filter. It adds blue light to red
    columns, a change of the colour ratios that λ(x) cannot mimic: separable.
"""

from __future__ import annotations

import astropy.units as u
import numpy as np

from .samples import Samples
from .terms import NuisanceTerm

__all__ = ["ChannelGains", "ChannelTilts", "ChannelResponse", "ChannelShifts", "Crosstalk",
           "PositionShifts", "SensorPosition", "SecondOrder", "NUISANCES",
           "sensor_terms", "DEFAULT_PRIORS", "check_nuisances", "fitted_nuisances"]

#: Names accepted by ``ColorFractionCalibrator(nuisances=...)`` and ``--nuisance``.
NUISANCES = ("gain", "tilt", "response", "shift", "crosstalk", "crosstalk-slope", "position",
             "order2")
#: Default 1-sigma priors: log gain (≈ relative gain), the log gain's change across the
#: sensor table (end to centre), the relative pixel response along the dispersion (each
#: spline coefficient), shift in Å, crosstalk fraction, the position term's coefficient
#: contrasts in Å (a shift difference between curves at the chip's ends), second-order
#: efficiency.
DEFAULT_PRIORS = {"gain": 0.02, "tilt": 0.02, "response": 0.0025, "shift": 0.5,
                  "crosstalk": 0.05, "position": 5.0, "order2": 0.05}
#: Knot spacing (pixels) of the ``"response"`` nuisance's spline along the dispersion.
RESPONSE_KNOT_SPACING = 100.0
#: Wavelength priors (a Quantity accepted).
_WAVELENGTH_PRIORS = ("shift", "position")

_BAYER_NEIGHBOURS = {"R": {"G1": 2, "G2": 2}, "G1": {"R": 2, "B": 2},
                     "G2": {"R": 2, "B": 2}, "B": {"G1": 2, "G2": 2}}


class ChannelGains(NuisanceTerm):
    """A relative (log) gain per channel, prior 0 ± ``prior_sigma``.

    Parameters
    ----------
    channels : sequence of str
        The samples' channels (labels).
    prior_sigma : float
        1-sigma prior of each log gain (≈ the relative gain error).
    """

    name = "gain"

    def __init__(self, channels, prior_sigma: float = DEFAULT_PRIORS["gain"]) -> None:
        self.channels = tuple(channels)
        super().__init__([f"gain {c}" for c in self.channels], 0.0,
                         prior_sigma=float(prior_sigma))

    def transform(self, params, response):
        factor = np.exp(np.asarray(params, dtype=float))[:, None]
        out = factor * response
        d = np.zeros((self.n_params,) + response.shape)
        for c in range(self.n_params):
            d[c, c] = out[c]
        return out, d, lambda a: factor * a


class ChannelTilts(NuisanceTerm):
    """A log-gain slope per channel across the sensor table, prior 0 ± ``prior_sigma``.

    Parameters
    ----------
    channels : sequence of str
        The samples' channels.
    wavelength_range : tuple of float
        The sensor table's first and last wavelength (Å): t = -1 and +1 there.
    prior_sigma : float
        1-sigma prior of each slope (the log gain's change from the centre to an end).
    """

    name = "tilt"

    def __init__(self, channels, wavelength_range,
                 prior_sigma: float = DEFAULT_PRIORS["tilt"]) -> None:
        self.channels = tuple(channels)
        lo, hi = (float(v) for v in wavelength_range)
        self.centre, self.half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        super().__init__([f"tilt {c}" for c in self.channels], 0.0,
                         prior_sigma=float(prior_sigma))

    def transform_at(self, params, response, lam):
        tau = np.asarray(params, dtype=float)[:, None]
        t = (np.asarray(lam, dtype=float) - self.centre) / self.half
        factor = np.exp(tau * t[None, :])
        out = factor * response
        d = np.zeros((self.n_params,) + response.shape)
        for c in range(self.n_params):
            d[c, c] = out[c] * t
        return out, d, lambda a: factor * a, out * (tau / self.half)


class ChannelResponse(NuisanceTerm):
    """A smooth log gain per channel along the dispersion, RMS prior ``prior_sigma``.

    ``g_c(x) = Σ_j ν_(c,j) B_j(x)``, the cubic B-splines ``B_j`` on uniform knots
    spanning the columns ``x`` (intervals of about ``knot_spacing`` pixels, at least
    one); channel c's response is multiplied by ``exp(g_c(x))``. Each coefficient has
    the prior 0 ± ``prior_sigma / sqrt(mean_x Σ_j B_j(x)²)`` (about 1.45 ``prior_sigma``):
    the prior's RMS of ``g_c`` over the columns is ``prior_sigma``.

    Parameters
    ----------
    channels : sequence of str
        The samples' channels.
    x : array-like
        The samples' columns (their range sets the knots).
    prior_sigma : float
        RMS (over the columns) of the relative response the prior allows.
    knot_spacing : float
        Target knot spacing (pixels).

    Examples
    --------
    >>> import numpy as np
    >>> term = ChannelResponse(("R", "G1", "G2", "B"), np.arange(4008.0))
    >>> term.n_params, term.labels[0], round(float(term.prior_sigma[0]), 5)
    (172, 'response R b0', 0.00362)
    """

    name = "response"

    def __init__(self, channels, x, prior_sigma: float = DEFAULT_PRIORS["response"], *,
                 knot_spacing: float = RESPONSE_KNOT_SPACING) -> None:
        self.channels = tuple(channels)
        x = np.asarray(x, dtype=float)
        if not (np.isfinite(knot_spacing) and knot_spacing > 0):
            raise ValueError(f"knot_spacing must be finite and > 0, got {knot_spacing!r}")
        self.lo, self.hi = float(np.min(x)), float(np.max(x))
        n_int = max(1, int(round((self.hi - self.lo) / float(knot_spacing))))
        inner = np.linspace(self.lo, max(self.hi, self.lo + 1.0), n_int + 1)
        self.knots = np.concatenate([[inner[0]] * 3, inner, [inner[-1]] * 3])
        self.n_basis = n_int + 3
        self.rms = float(prior_sigma)
        self._basis = self.basis(x)
        scale = np.sqrt(np.mean(np.sum(self._basis**2, axis=1)))
        super().__init__([f"response {c} b{j}" for c in self.channels
                          for j in range(self.n_basis)], 0.0,
                         prior_sigma=self.rms / scale)

    def basis(self, x) -> np.ndarray:
        """The B-splines at the columns ``x`` (clipped to the knots), shape (n, J)."""
        from scipy.interpolate import BSpline

        x = np.clip(np.asarray(x, dtype=float), self.knots[0], self.knots[-1])
        return BSpline.design_matrix(x, self.knots, 3).toarray()

    def bind(self, samples: Samples) -> None:
        self._basis = self.basis(samples.x)

    def log_gain(self, params) -> np.ndarray:
        """g_c(x) at the bound columns, shape (Ch, n)."""
        coef = np.asarray(params, dtype=float).reshape(len(self.channels), self.n_basis)
        return coef @ self._basis.T

    def transform(self, params, response):
        factor = np.exp(self.log_gain(params))
        out = factor * response
        n_ch, n_b = len(self.channels), self.n_basis
        d = np.zeros((self.n_params,) + response.shape)
        for c in range(n_ch):
            d[c * n_b:(c + 1) * n_b, c] = self._basis.T * out[c][None, :]
        return out, d, lambda a: factor * a


class ChannelShifts(NuisanceTerm):
    """A wavelength shift (Å) per sensor curve, prior 0 ± ``prior_sigma``.

    Channels that share a curve (``G`` serving G1 and G2) share its shift.

    Parameters
    ----------
    colors : sequence of str
        The sensor column of each channel (`~specutils_colorcal.fit.samples.Samples`
        ``colors``).
    prior_sigma : float
        1-sigma prior of each shift, Å.
    """

    name = "shift"

    def __init__(self, colors, prior_sigma: float = DEFAULT_PRIORS["shift"]) -> None:
        self.colors = tuple(colors)
        self.curves = tuple(dict.fromkeys(self.colors))
        self._map = np.zeros((len(self.curves), len(self.colors)))
        for c, column in enumerate(self.colors):
            self._map[self.curves.index(column), c] = 1.0
        super().__init__([f"shift {c} [Angstrom]" for c in self.curves], 0.0,
                         prior_sigma=float(prior_sigma))

    def channel_shift(self, params):
        return np.asarray(params, dtype=float) @ self._map, self._map.copy()


class SensorPosition(NuisanceTerm):
    """A sensor file's position term applied as it is (no parameter).

    Parameters
    ----------
    colors : sequence of str
        The sensor column of each channel.
    position : `~specutils_colorcal.sensor.position.PositionResponse`
    """

    name = "sensor position"

    def __init__(self, colors, position) -> None:
        self.colors = tuple(colors)
        self.position = position
        self._shift = None
        super().__init__([], 0.0)

    def bind(self, samples: Samples) -> None:
        x = np.asarray(samples.x, dtype=float)
        self._shift = np.stack([self.position.shift_angstrom(x, c) for c in self.colors])

    def channel_shift(self, params):
        return self._shift, np.zeros((0,) + self._shift.shape)


class PositionShifts(NuisanceTerm):
    """The differences between the curves' position shifts, prior ``prior_sigma`` (Å).

    Per power ``u^j`` of the position (`~specutils_colorcal.sensor.position`), the
    curves' coefficients are ``a_j = common_j + Q ν_j`` with ``Q`` an orthonormal basis
    of the contrasts (columns summing to zero): ``ν`` is fitted with the prior 0 ±
    ``prior_sigma`` about the sensor file's own contrasts, ``common`` (degenerate with
    λ(x)) kept at the file's value.

    Parameters
    ----------
    colors : sequence of str
        The sensor column of each channel.
    prior_sigma : float
        1-sigma prior (Å) of each contrast coefficient.
    position : `~specutils_colorcal.sensor.position.PositionResponse`, optional
        The sensor file's position term (its centre, half width, degree and values);
        without it the chip's half width from the samples' columns and degree 2.
    """

    name = "position"

    def __init__(self, colors, prior_sigma: float = DEFAULT_PRIORS["position"], *,
                 position=None) -> None:
        self.colors = tuple(colors)
        self.curves = tuple(dict.fromkeys(self.colors))
        n = len(self.curves)
        if n < 2:
            raise ValueError("the position nuisance needs two sensor curves or more")
        self.position = position
        self.degree = 2 if position is None else position.degree
        # orthonormal contrasts: the null space of the all-ones row
        self._q = np.linalg.svd(np.ones((1, n)))[2][1:].T  # (n, n - 1)
        values = np.zeros((n, self.degree))
        if position is not None:
            for i, c in enumerate(self.curves):
                if c in position.coefficients:
                    values[i] = position.coefficients[c]
        self._common = values.mean(axis=0)  # (degree,)
        mean = (self._q.T @ (values - self._common)).T.ravel()  # (degree * (n-1),)
        labels = [f"position contrast {k + 1} u^{j + 1} [Angstrom]"
                  for j in range(self.degree) for k in range(n - 1)]
        super().__init__(labels, mean, prior_mean=mean, prior_sigma=float(prior_sigma))
        self._map = np.zeros((n, len(self.colors)))
        for c, column in enumerate(self.colors):
            self._map[self.curves.index(column), c] = 1.0
        self._basis = None

    def bind(self, samples: Samples) -> None:
        x = np.asarray(samples.x, dtype=float)
        if self.position is not None:
            centre, half = self.position.centre, self.position.half_width
        else:
            lo, hi = float(np.min(x)), float(np.max(x))
            centre, half = 0.5 * (lo + hi), max(0.5 * (hi - lo), 1.0)
        t = (x - centre) / half
        self._basis = np.stack([t ** (j + 1) for j in range(self.degree)])  # (degree, n)
        # d shift_channel / d ν_{j,k} = (Q[:, k] @ map) * u^j
        rows = []
        for j in range(self.degree):
            for k in range(self._q.shape[1]):
                rows.append((self._q[:, k] @ self._map)[:, None] * self._basis[j][None, :])
        self._d = np.stack(rows)  # (P, Ch, n)
        common = (self._common @ self._basis)[None, :]  # (1, n)
        self._fixed = np.broadcast_to(common, (len(self.colors), x.size))

    def channel_shift(self, params):
        nu = np.asarray(params, dtype=float)
        return self._fixed + np.tensordot(nu, self._d, axes=1), self._d

    def coefficients(self, params) -> dict:
        """Sensor column -> coefficients (Å) of ``u, u², ...`` at ``params``."""
        nu = np.asarray(params, dtype=float).reshape(self.degree, -1)  # (degree, n-1)
        values = self._common[None, :] + (self._q @ nu.T)  # (n, degree)
        return {c: tuple(float(v) for v in values[i]) for i, c in enumerate(self.curves)}


class Crosstalk(NuisanceTerm):
    """Nearest-neighbour crosstalk fraction of a Bayer mosaic, prior ``0 ± prior_sigma``.

    Parameters
    ----------
    channels : sequence of str
        Must be the Bayer channels ``R``, ``G1``, ``G2``, ``B`` (in any order).
    prior_sigma : float
        1-sigma prior of the fraction (0-0.1 is the physical range).
    wavelength_range : tuple of float, optional
        With it the fraction changes linearly with λ, ``α(λ) = α₀ + α₁ t(λ)`` with t
        from -1 to 1 over this range (Å): a second parameter, same prior.
    """

    name = "crosstalk"

    def __init__(self, channels, prior_sigma: float = DEFAULT_PRIORS["crosstalk"], *,
                 wavelength_range=None) -> None:
        channels = tuple(channels)
        if sorted(channels) != sorted(_BAYER_NEIGHBOURS):
            raise ValueError(f"crosstalk needs the Bayer channels R, G1, G2, B; the samples "
                             f"have {list(channels)} (sequential-filter frames have none)")
        mix = np.zeros((4, 4))
        for i, c in enumerate(channels):
            for other, count in _BAYER_NEIGHBOURS[c].items():
                mix[i, channels.index(other)] = count
        self._mix = mix - 4.0 * np.eye(4)
        self.sloped = wavelength_range is not None
        labels = ["crosstalk fraction"]
        if self.sloped:
            lo, hi = (float(v) for v in wavelength_range)
            self.centre, self.half = 0.5 * (lo + hi), 0.5 * (hi - lo)
            labels.append("crosstalk slope")
        super().__init__(labels, 0.0, prior_sigma=float(prior_sigma))

    def bind(self, samples: Samples) -> None:
        if len(samples.channels) != 4:
            raise ValueError("crosstalk needs four Bayer channels")

    def transform_at(self, params, response, lam):
        mixed = self._mix @ response
        if not self.sloped:
            alpha = float(params[0])
            extra, d = None, mixed[None]
        else:
            t = (np.asarray(lam, dtype=float) - self.centre) / self.half
            alpha = (params[0] + params[1] * t)[None, :]
            extra = (params[1] / self.half) * mixed
            d = np.stack([mixed, mixed * t[None, :]])

        def linear(a, _m=self._mix, _alpha=alpha):
            return a + _alpha * np.tensordot(_m, a, axes=1)

        return response + alpha * mixed, d, linear, extra


class SecondOrder(NuisanceTerm):
    """Second-order light of efficiency ε (one parameter), prior ``0 ± prior_sigma``.

    Parameters
    ----------
    colors : sequence of str
        The sensor column of each channel (the samples' ``colors``).
    sensor : `~specutils_colorcal.SensorResponse`
        The curves seen by the second order (with the line-spread function at half
        its first-order width in Å, when there is one).
    lamp : `~specutils_colorcal.lamps.ContinuumLamp`
        The lamp's photon spectrum (the ratio ``S(λ/2)/S(λ)``) and its filter.
    prior_sigma : float
        1-sigma prior of ε.
    order_filter : float, optional
        Cut-on (Å) of an order-blocking filter declared elsewhere (the sensor file).

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal import SensorResponse
    >>> from specutils_colorcal.lamps import ContinuumLamp
    >>> s = SensorResponse.builtin("kai11002-like")
    >>> term = SecondOrder(("R", "G", "G", "B"), s, ContinuumLamp())
    >>> off, dlam, dnu = term.response_offset([0.01], np.array([6000.0, 9000.0]))
    >>> off.shape, bool(off[3, 0] == 0 and off[3, 1] > 0)
    ((4, 2), True)
    """

    name = "order2"

    def __init__(self, colors, sensor, lamp, prior_sigma: float = DEFAULT_PRIORS["order2"],
                 *, order_filter: float | None = None) -> None:
        self.colors = tuple(colors)
        self.curves = tuple(dict.fromkeys(self.colors))
        self._rows = [self.curves.index(c) for c in self.colors]
        self.sensor = sensor
        lo, hi = (float(v) for v in sensor.wavelength_range.value)
        cut = max(lamp.cut_on_aa, 0.0 if order_filter is None else float(order_filter))
        self.blue_limit = max(lo, cut)  # the shortest λ/2 that reaches the pixels
        self._half_range = (self.blue_limit, hi)
        # S(λ/2)/S(λ) on a 1 Å grid over the first-order λ whose λ/2 is detected
        self._grid = np.arange(2.0 * self.blue_limit, 2.0 * hi + 1.0, 1.0)
        self._ratio = lamp.second_order_ratio(self._grid, order_filter=order_filter)
        self._dratio = np.gradient(self._ratio, self._grid)
        super().__init__(["second-order efficiency"], 0.0, prior_sigma=float(prior_sigma))

    def shape(self, lam):
        """(½ S(λ/2)/S(λ) R_c(λ/2) (Ch, n), its λ-derivative (Ch, n)) at first-order λ."""
        lam = np.asarray(lam, dtype=float)
        half = 0.5 * lam
        lit = (half >= self._half_range[0]) & (half <= self._half_range[1])
        n_ch = len(self.colors)
        base, dbase = np.zeros((n_ch, lam.size)), np.zeros((n_ch, lam.size))
        if lit.any():
            q, dq = self.sensor.evaluate_angstrom(half[lit], self.curves)
            q, dq = q[self._rows], dq[self._rows]
            ratio = np.interp(lam[lit], self._grid, self._ratio, left=0.0, right=0.0)
            dratio = np.interp(lam[lit], self._grid, self._dratio, left=0.0, right=0.0)
            base[:, lit] = 0.5 * ratio * q
            dbase[:, lit] = 0.5 * (dratio * q + 0.5 * ratio * dq)
        return base, dbase

    def response_offset(self, params, lam):
        eps = float(params[0])
        base, dbase = self.shape(lam)
        return eps * base, eps * dbase, base[None]


def sensor_terms(samples: Samples, nuisances, priors=None, wavelength_range=None, *,
                 position=None, second_order=None) -> tuple:
    """The sensor nuisance terms named in ``nuisances`` for ``samples``, in the order
    crosstalk (in the pixels), gain, tilt and response (after), shift and position (of the curves),
    second order.

    A sensor's position term (``position``) is applied as it is (`SensorPosition`), or,
    with the ``"position"`` nuisance, as the prior of `PositionShifts`.

    Parameters
    ----------
    samples : `~specutils_colorcal.fit.samples.Samples`
    nuisances : sequence of str
        Among `NUISANCES`.
    priors : dict, optional
        Name -> 1-sigma prior replacing `DEFAULT_PRIORS`.
    wavelength_range : tuple of float, optional
        The sensor table's range (Å), needed for ``"tilt"``.
    position : `~specutils_colorcal.sensor.position.PositionResponse`, optional
        The sensor file's position term (`SensorResponse.position
        <specutils_colorcal.SensorResponse.position>`).
    second_order : tuple, optional
        ``(sensor, lamp, order_filter)`` for ``"order2"`` (`SecondOrder`); without it
        ``"order2"`` is a `ValueError`.

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.fit.samples import Samples
    >>> s = Samples(x=np.arange(3.0), counts=np.ones((4, 3)), read_var=np.ones((4, 3)),
    ...             weight=np.ones((4, 3)), color_index=np.arange(4)[:, None] * np.ones((1, 3),
    ...             int), group=np.zeros((4, 3), int), gain=1.0, colors=("R", "G", "G", "B"),
    ...             channels=("R", "G1", "G2", "B"))
    >>> [t.labels for t in sensor_terms(s, ["shift", "crosstalk"])]
    [('crosstalk fraction',), ('shift R [Angstrom]', 'shift G [Angstrom]', 'shift B [Angstrom]')]
    """
    sigma = dict(DEFAULT_PRIORS)
    sigma.update(priors or {})
    names = set(nuisances)
    terms = []
    if "crosstalk" in names or "crosstalk-slope" in names:
        terms.append(Crosstalk(samples.channels, sigma["crosstalk"],
                               wavelength_range=wavelength_range
                               if "crosstalk-slope" in names else None))
    if "gain" in names:
        terms.append(ChannelGains(samples.channels, sigma["gain"]))
    if "tilt" in names:
        terms.append(ChannelTilts(samples.channels, wavelength_range, sigma["tilt"]))
    if "response" in names:
        terms.append(ChannelResponse(samples.channels, samples.x, sigma["response"],
                                     knot_spacing=RESPONSE_KNOT_SPACING))
    if "shift" in names:
        terms.append(ChannelShifts(samples.colors, sigma["shift"]))
    if "position" in names:
        terms.append(PositionShifts(samples.colors, sigma["position"], position=position))
    elif position is not None:
        terms.append(SensorPosition(samples.colors, position))
    if "order2" in names:
        if second_order is None:
            raise ValueError("the 'order2' nuisance needs the sensor and the lamp: give "
                             "second_order=(sensor, lamp, order_filter)")
        sensor, lamp, cut = second_order
        terms.append(SecondOrder(samples.colors, sensor, lamp, sigma["order2"],
                                 order_filter=cut))
    return tuple(terms)


def check_nuisances(nuisances, priors) -> tuple[tuple[str, ...], dict]:
    """(names, priors) checked: names among `NUISANCES` (a comma-separated string is
    accepted), priors positive (a shift prior may be a Quantity)."""
    if isinstance(nuisances, str):
        nuisances = [n.strip() for n in nuisances.split(",") if n.strip()]
    if nuisances is None:
        nuisances = ()
    names = tuple(dict.fromkeys(str(n) for n in nuisances))
    unknown = [n for n in names if n not in NUISANCES]
    if unknown:
        raise ValueError(f"unknown nuisance(s) {unknown}; choose among {list(NUISANCES)}")
    if priors is not None and not isinstance(priors, dict):
        raise TypeError(f"nuisance_priors must be a dict, got {type(priors).__name__}")
    out = {}
    for name, value in (priors or {}).items():
        if name not in DEFAULT_PRIORS:
            raise ValueError(f"nuisance_priors names {name!r}; choose among "
                             f"{list(DEFAULT_PRIORS)} (crosstalk-slope takes crosstalk's)")
        if isinstance(value, u.Quantity):
            if name not in _WAVELENGTH_PRIORS:
                raise u.UnitsError(f"the {name} prior is a plain number, got {value}")
            value = value.to_value(u.AA)
        value = float(value)
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"nuisance_priors[{name!r}] must be finite and > 0, got {value}")
        out[name] = value
    return names, out


def fitted_nuisances(result, terms) -> dict:
    """label -> (value, sigma) of the sensor nuisances among ``terms`` in a fit result."""
    kinds = (ChannelGains, ChannelTilts, ChannelResponse, ChannelShifts, Crosstalk,
             PositionShifts, SecondOrder)
    labels = {label for t in terms if isinstance(t, kinds)
              for label in t.labels}
    sigma = result.nuisance_sigma
    return {label: (float(result.nuisance[i]), float(sigma[i]))
            for i, label in enumerate(result.nuisance_labels) if label in labels}
