"""What real frames have and ideal simulations lack: `Imperfections` of a simulated frame.

`Imperfections` collects, with the size of each, the effects that real colour-camera
frames show and that a calibrator must survive:

* ``offset`` - a residual offset (ADU) left by an imperfect bias or dark subtraction;
* ``scattered_light`` - smooth diffuse light in the spectrograph, as a fraction of the
  brightest pixel, seen through each pixel's own colour filter;
* ``hot_pixels`` and ``cosmic_rays`` - counts of fixed hot pixels (a dark-current excess,
  present in darks too) and of cosmic-ray hits (1-4 pixel clusters, in this frame only);
* ``crosstalk`` - the fraction of a pixel's photo-electrons that land in each of its four
  nearest neighbours (optical or electrical crosstalk between colours);
* ``nonlinearity`` - the relative loss of signal at the full well of a response that is
  linear up to ``linear_fraction`` of the well and compresses quadratically above it;
  ``declare_linearity_limit`` writes that level as ``LINLIMIT``;
* ``color_shift`` - every colour curve shifted in wavelength with the column (the chief
  ray's angle through dyes and microlenses): an edge shift, quadratic about the frame's
  centre, common to the curves or per curve, or any
  `~specutils_colorcal.sensor.position.PositionResponse` (added to the sensor's own
  position term, if it has one);
* ``second_order`` - the grating's second order: at column x the light of λ(x)/2 of
  the same lamp, times this efficiency, through the same colour curves (no light where
  λ/2 is below the sensor table, or below the cut-on ``order_filter`` of an
  order-blocking filter);
* ``color_response`` and ``color_response_scale`` - a smooth pixel response along the
  dispersion, different for each CFA colour (an unflattened low-frequency PRNU: the
  colour filters' and microlenses' thickness changing across the chip), multiplying
  the light every pixel collects (`color_response_field`);
* ``sky`` and ``sky_gradient`` - the sky of a slitless frame: a level (a fraction of
  the brightest pixel) over the whole frame with a linear gradient along and across the
  dispersion, seen through each pixel's colour filter;
* ``zero_order`` - the zero-order image of a slitless frame (a `ZeroOrder`): a compact
  2-D Gaussian source of a peak (a multiple of the brightest pixel) on or near the
  trace;

and ``pedestal`` (the camera's bias level, which, when low, lets the ADC clip noise at
0) is `~specutils_colorcal.simulate.simulate_bayer_frame`'s own argument. A tilted or
curved trace is its ``trace_center`` given per column.

Each effect draws from its own random stream derived from the frame's, so adding one
leaves the others' draws unchanged.
"""

from __future__ import annotations

import dataclasses

from collections.abc import Mapping

import astropy.units as u
import numpy as np

from .._utils.validation import positive_float
from ..sensor.position import PositionResponse

__all__ = ["Imperfections", "ZeroOrder", "apply_crosstalk", "scattered_light_field",
           "defect_field", "compress", "color_shifts", "second_order_light", "sky_field",
           "zero_order_field",
           "color_response_field"]


@dataclasses.dataclass(frozen=True)
class ZeroOrder:
    """The zero-order image of a slitless frame: a compact 2-D Gaussian source.

    Parameters
    ----------
    peak : float
        Its peak, a multiple of the brightest pixel of the trace (above 1 it saturates).
    column : float
        Its position along the dispersion (pixels).
    offset : float
        Its distance (rows) from the trace's centre at that column.
    sigma : float
        Its RMS size (pixels).

    Examples
    --------
    >>> from specutils_colorcal.simulate import Imperfections, ZeroOrder
    >>> Imperfections(sky=0.03, zero_order=ZeroOrder(3.0, column=250.0)).any
    True
    """

    peak: float
    column: float = 300.0
    offset: float = 0.0
    sigma: float = 2.5

    def __post_init__(self):
        positive_float(self.peak, "peak")
        positive_float(self.sigma, "sigma")


@dataclasses.dataclass(frozen=True)
class Imperfections:
    """The imperfections of a simulated frame (all off by default).

    Parameters
    ----------
    offset : float
        Residual offset (ADU) added to every pixel after the bias is removed.
    scattered_light : float
        Peak of the smooth scattered-light field as a fraction of the brightest pixel.
    hot_pixels, cosmic_rays : int
        Numbers of hot pixels and of cosmic-ray hits over the whole frame.
    crosstalk : float
        Fraction (0-0.1) of each pixel's electrons moved to each nearest neighbour.
    nonlinearity : float
        Relative signal lost at the full well (e.g. 0.02); 0 for a linear sensor.
    linear_fraction : float
        Fraction of the well up to which the response is linear.
    declare_linearity_limit : bool
        Write the linear limit as ``LINLIMIT`` (ADU) in the frame's header.
    color_shift : Quantity, mapping or PositionResponse, optional
        The colour curves' wavelength shift with the column: a Quantity (the shift of
        every curve at the frame's ends, quadratic about its centre), a mapping sensor
        column -> such a Quantity (a different shift per curve), or a
        `~specutils_colorcal.sensor.position.PositionResponse`.
    second_order : float
        Second-order efficiency ε (0-1) relative to the first order: a pixel at λ(x)
        also receives light of λ(x)/2, ε times the photons the lamp gives over the
        pixel's second-order width (half its first-order width in Å;
        `second_order_light`). 0: no second order (an order-blocking filter).
    order_filter : float, optional
        Cut-on (Å) of an order-blocking filter: no second-order light of λ/2 below it.
    sky : float
        Sky level at the frame's centre, a fraction of the brightest pixel.
    sky_gradient : tuple of float
        Relative change of the sky from one edge of the frame to the other, along and
        across the dispersion (e.g. ``(0.4, 0.6)``: 0.8-1.2 and 0.7-1.3 times the level).
    zero_order : ZeroOrder, optional
        The zero-order image of a slitless frame.
    color_response : float
        Relative RMS (e.g. 0.0025) of a smooth response along the dispersion drawn
        independently for each CFA colour (R, G1, G2, B) and multiplying all the light
        its pixels collect, before the noise (`color_response_field`), from its own
        random stream of the frame's (a noise-free frame: one fixed draw); 0: none.
    color_response_scale : float
        The pattern's scale (pixels): the FWHM of the Gaussian that smooths it.

    Examples
    --------
    >>> from specutils_colorcal.simulate import Imperfections
    >>> Imperfections(offset=3.0, hot_pixels=300).offset
    3.0
    >>> import astropy.units as u
    >>> Imperfections(color_shift=0.5 * u.nm).color_shift
    <Quantity 0.5 nm>
    """

    offset: float = 0.0
    scattered_light: float = 0.0
    hot_pixels: int = 0
    cosmic_rays: int = 0
    crosstalk: float = 0.0
    nonlinearity: float = 0.0
    linear_fraction: float = 0.8
    declare_linearity_limit: bool = False
    color_shift: object = None
    second_order: float = 0.0
    order_filter: float | None = None
    sky: float = 0.0
    sky_gradient: tuple = (0.0, 0.0)
    zero_order: ZeroOrder | None = None
    color_response: float = 0.0
    color_response_scale: float = 200.0

    def __post_init__(self):
        if len(self.sky_gradient) != 2 or max(abs(float(g)) for g in self.sky_gradient) >= 2:
            raise ValueError("sky_gradient must be two relative changes in (-2, 2), got "
                             f"{self.sky_gradient!r}")
        if self.zero_order is not None and not isinstance(self.zero_order, ZeroOrder):
            raise TypeError("zero_order must be a ZeroOrder(peak, column, offset, sigma), "
                            f"got {type(self.zero_order).__name__}")
        shift = self.color_shift
        if shift is not None and not isinstance(shift, (u.Quantity, Mapping,
                                                        PositionResponse)):
            raise TypeError(f"color_shift must be a wavelength Quantity, a mapping colour -> "
                            f"Quantity or a PositionResponse, got {type(shift).__name__}")
        if isinstance(shift, (u.Quantity, Mapping)):
            PositionResponse.quadratic(shift, n_pixels=3)  # checks the units and values
        if not 0.0 <= float(self.second_order) <= 1.0:
            raise ValueError(f"second_order must be in 0-1, got {self.second_order!r}")
        if self.order_filter is not None:
            positive_float(self.order_filter, "order_filter")
        if not 0.0 <= float(self.color_response) < 0.2:
            raise ValueError(f"color_response must be a relative RMS in 0-0.2, got "
                             f"{self.color_response!r}")
        positive_float(self.color_response_scale, "color_response_scale")
        for name in ("scattered_light", "nonlinearity", "sky"):
            positive_float(getattr(self, name), name, allow_zero=True)
        if not 0.0 <= float(self.crosstalk) <= 0.1:
            raise ValueError(f"crosstalk must be in 0-0.1, got {self.crosstalk!r}")
        if not 0.0 < float(self.linear_fraction) < 1.0:
            raise ValueError(f"linear_fraction must be in (0, 1), got {self.linear_fraction!r}")
        for name in ("hot_pixels", "cosmic_rays"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")

    @property
    def any(self) -> bool:
        """Whether any imperfection is switched on."""
        return bool(self.offset or self.scattered_light or self.hot_pixels
                    or self.cosmic_rays or self.crosstalk or self.nonlinearity
                    or self.declare_linearity_limit or self.second_order or self.sky
                    or self.zero_order is not None or bool(self.color_response))


def color_shifts(sensor, color_shift, n: int) -> dict:
    """Sensor column -> shift (Å) of its curve at every column ``0 .. n-1``: the
    sensor's position term plus ``color_shift`` (see `Imperfections`); empty if none.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import SensorResponse
    >>> from specutils_colorcal.simulate.effects import color_shifts
    >>> s = color_shifts(SensorResponse.builtin("kai11002-like"), {"R": 1 * u.nm}, 5)
    >>> list(s), [round(float(v), 9) for v in s["R"]]
    (['R'], [10.0, 2.5, 0.0, 2.5, 10.0])
    """
    terms = [] if sensor.position is None else [sensor.position]
    if isinstance(color_shift, PositionResponse):
        terms.append(color_shift)
    elif color_shift is not None:
        terms.append(PositionResponse.quadratic(color_shift, n_pixels=n,
                                                colors=sensor.colors))
    x = np.arange(n, dtype=float)
    out: dict = {}
    for term in terms:
        for color in term.colors:
            out[color] = out.get(color, 0.0) + term.shift_angstrom(x, color)
    return out


def color_response_field(n: int, letters, rms: float, scale: float, rng) -> dict:
    """CFA letter -> a smooth response factor at every column ``0 .. n-1``.

    For each letter (in the order given, one draw each) white noise along the
    dispersion smoothed by a Gaussian of FWHM ``scale`` pixels (reflected at the ends),
    its mean removed and scaled to the relative RMS ``rms``: the factor is 1 plus it.

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.simulate.effects import color_response_field
    >>> f = color_response_field(4008, "RB", 0.0025, 200.0, np.random.default_rng(1))
    >>> [round(float(np.std(f[c])), 6) for c in "RB"], bool(np.all(f["R"] != f["B"]))
    ([0.0025, 0.0025], True)
    """
    from scipy.ndimage import gaussian_filter1d

    sigma = float(scale) / (2.0 * np.sqrt(2.0 * np.log(2.0)))
    out = {}
    for letter in letters:
        smooth = gaussian_filter1d(rng.standard_normal(int(n)), sigma, mode="reflect")
        smooth = smooth - smooth.mean()
        out[letter] = 1.0 + float(rms) * smooth / np.sqrt(np.mean(smooth**2))
    return out


def apply_crosstalk(electrons, fraction: float) -> np.ndarray:
    """Move ``fraction`` of every pixel's electrons to each of its 4 nearest neighbours.

    Electrons leaving the frame's edge are lost (as they are on a sensor).

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.simulate.effects import apply_crosstalk
    >>> out = apply_crosstalk(np.pad([[100.0]], 1), 0.05)
    >>> [round(float(v), 6) for v in (out[1, 1], out[0, 1], out.sum())]
    [80.0, 5.0, 100.0]
    """
    e = np.asarray(electrons, dtype=float)
    if not fraction:
        return e.copy()
    out = (1.0 - 4.0 * fraction) * e
    out[1:, :] += fraction * e[:-1, :]
    out[:-1, :] += fraction * e[1:, :]
    out[:, 1:] += fraction * e[:, :-1]
    out[:, :-1] += fraction * e[:, 1:]
    return out


def scattered_light_field(shape, level: float, color_weight, rng) -> np.ndarray:
    """A smooth scattered-light field (electrons), peak ``level``, tinted per colour.

    A broad glow on the sensor's scale: a 2-D Gaussian of 1200 x 1000 pixels (along and
    across the dispersion) whose centre lies up to 800 pixels from the frame's centre
    (a frame is a crop of a larger sensor), with a gentle random gradient, times each
    pixel's colour weight (the colour's mean QE over the lamp, so every colour row sees
    a different level).
    """
    ny, nx = shape
    y = (np.arange(ny) - 0.5 * (ny - 1))[:, None]
    x = (np.arange(nx) - 0.5 * (nx - 1))[None, :]
    x0, y0 = rng.uniform(-800.0, 800.0, 2)
    gx, gy = rng.uniform(-0.3, 0.3, 2) / 2000.0
    glow = np.exp(-0.5 * (((x - x0) / 1200.0) ** 2 + ((y - y0) / 1000.0) ** 2))
    field = glow * (1.0 + gx * x + gy * y)
    return level * field / field.max() * color_weight


def defect_field(shape, n_hot: int, n_cosmic: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """(hot-pixel electrons, cosmic-ray electrons) over a frame of ``shape``.

    Hot pixels: log-uniform 300-30,000 e- at random pixels. Cosmic rays: log-uniform
    1,000-50,000 e- spread over a 1-4 pixel cluster at a random position.
    """
    ny, nx = shape
    hot = np.zeros(shape)
    if n_hot:
        where = rng.choice(ny * nx, size=int(n_hot), replace=False)
        hot.flat[where] = np.exp(rng.uniform(np.log(300.0), np.log(3e4), int(n_hot)))
    cosmic = np.zeros(shape)
    for _ in range(int(n_cosmic)):
        r, c = rng.integers(0, ny), rng.integers(0, nx)
        total = np.exp(rng.uniform(np.log(1e3), np.log(5e4)))
        size = int(rng.integers(1, 5))
        cells = [(r, c)] + [(r + dr, c + dc) for dr, dc in
                            rng.permutation([(0, 1), (1, 0), (1, 1)])[: size - 1]]
        share = rng.dirichlet(np.ones(len(cells)))
        for (rr, cc), s in zip(cells, share):
            if rr < ny and cc < nx:
                cosmic[rr, cc] += total * s
    return hot, cosmic


def compress(electrons, well: float, loss: float, linear_fraction: float) -> np.ndarray:
    """A response linear up to ``linear_fraction * well`` and quadratic above it,
    losing ``loss`` of the signal at the full well."""
    e = np.asarray(electrons, dtype=float)
    if not loss:
        return e
    knee = linear_fraction * well
    a = loss * well / (well - knee) ** 2
    excess = np.clip(e - knee, 0.0, None)
    return e - a * excess**2


def second_order_light(sensor, lam, photons, efficiency: float, ratio,
                       order_filter: float | None = None) -> dict:
    """Second-order electrons per CFA letter along the dispersion (at the profile's peak).

    At column x the first order brings ``photons(x)`` of λ(x); the second order brings
    ``efficiency · photons(x) · ratio(x) / 2`` photons of λ(x)/2, ``ratio = S(λ/2) /
    S(λ)`` from the lamp's photon spectrum S and the ½ because the pixel spans half as
    many Å in the second order; each is detected with its colour's QE at λ/2 (the same
    curves). Zero where λ/2 is outside the sensor table or below ``order_filter`` (Å).

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal import SensorResponse
    >>> from specutils_colorcal.simulate.effects import second_order_light
    >>> s = SensorResponse.builtin("kai11002-like")
    >>> lam = np.array([6000.0, 8000.0, 9000.0])
    >>> e = second_order_light(s, lam, np.ones(3), 0.01, np.ones(3))
    >>> [round(float(v), 5) for v in e["B"]]
    [0.0, 0.00069, 0.00161]
    """
    lam = np.asarray(lam, dtype=float)
    half = lam / 2.0
    cut = 0.0 if order_filter is None else float(order_filter)
    lo, hi = (float(v) for v in sensor.wavelength_range.value)
    lit = (half >= max(lo, cut)) & (half <= hi)
    flux = 0.5 * float(efficiency) * np.asarray(photons, float) * np.asarray(ratio, float)
    out = {}
    for letter, column in sensor.bayer_qe_colors().items():
        qe = np.zeros_like(lam)
        if lit.any():
            qe[lit] = sensor.evaluate_angstrom(half[lit], [column])[0][0]
        out[letter] = flux * qe
    return out


def sky_field(shape, level: float, gradient, color_weight) -> np.ndarray:
    """A slitless frame's sky (electrons): ``level`` at the centre of a frame of
    ``shape`` (cross-dispersion, dispersion), a linear ``gradient`` (relative change
    edge to edge along, across the dispersion), times each pixel's colour weight.

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.simulate.effects import sky_field
    >>> sky = sky_field((3, 5), 100.0, (0.4, 0.0), np.ones((3, 5)))
    >>> [round(float(v), 6) for v in sky[1]]
    [80.0, 90.0, 100.0, 110.0, 120.0]
    """
    ny, nx = shape
    y = (np.arange(ny) - 0.5 * (ny - 1)) / max(ny - 1, 1)
    x = (np.arange(nx) - 0.5 * (nx - 1)) / max(nx - 1, 1)
    along, across = (float(g) for g in gradient)
    field = 1.0 + along * x[None, :] + across * y[:, None]
    return level * np.clip(field, 0.0, None) * color_weight


def zero_order_field(shape, peak: float, column: float, row: float, sigma: float,
                     color_weight) -> np.ndarray:
    """A zero-order image (electrons): a 2-D Gaussian of ``peak`` at (``row``,
    ``column``) and RMS ``sigma`` pixels, times each pixel's colour weight."""
    ny, nx = shape
    y = (np.arange(ny) - float(row))[:, None]
    x = (np.arange(nx) - float(column))[None, :]
    return peak * np.exp(-0.5 * (x * x + y * y) / float(sigma) ** 2) * color_weight
