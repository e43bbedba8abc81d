"""Colour response that changes across the chip: each curve shifted with the position.

Behind a fast lens the chief ray reaches the edge of the chip at an angle; the filter
dyes and the microlenses then pass a slightly different band than at the centre, and
every colour curve moves in wavelength by an amount that grows smoothly from the optical
centre (tenths of a nm to ~1 nm at the corners of a DSLR behind an f/2-f/4 lens). The
sensor file describes this as a polynomial without constant term in the normalised
position ``u = (x - centre) / half_width``::

    R_c(λ; x) = R_c(λ - s_c(x)),    s_c(x) = Σ_{j=1..d} a_{c,j} u(x)^j   (Å)

so the table itself is the response at the centre. The part common to all curves is
*exactly* degenerate with λ(x) (a pixel whose curves are all shifted by s sees the same
colours as one at λ + s): no fit of one frame can see it, only a characterisation made
along the same light path and pixels measures it. The differences between the curves'
shifts change the colour ratios and are measured by the data (the ``"position"``
nuisance, `specutils_colorcal.fit.sensor_terms.PositionShifts`).

A `PositionResponse` is carried in the sensor file's meta under ``position_response``
(`SensorResponse.position <specutils_colorcal.SensorResponse.position>`); files without
it read as before.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import astropy.units as u
import numpy as np

from ..exceptions import SensorFileError

__all__ = ["PositionResponse", "META_KEY", "GEOMETRY_KEY", "MOVED_TOLERANCE",
           "geometry_meta", "characterized_columns", "moved_columns"]

#: The sensor file's meta key holding the position term.
META_KEY = "position_response"
#: The sensor file's meta key holding where the characterisation saw each wavelength
#: (its arc solution: ``n_pixels``, ``ref_pixel``, ``coefficients_angstrom`` of
#: ``λ(x) = Σ c_i (x - ref_pixel)^i``).
GEOMETRY_KEY = "characterized_geometry"
#: A frame whose wavelengths sit more than this fraction of the characterisation's
#: columns from where it saw them is "moved along the chip" (`moved_columns`).
MOVED_TOLERANCE = 0.02


@dataclasses.dataclass(frozen=True)
class PositionResponse:
    """Wavelength shift of each colour curve with the position along the dispersion.

    Parameters
    ----------
    centre : float
        Optical centre (pixel index along the dispersion of the raw frame).
    half_width : float
        Pixels from the centre to where ``u = 1`` (the chip's half width).
    coefficients : mapping of str to sequence of float
        Per sensor column (``R``, ``G``, ``B``...), the shift coefficients (Å) of
        ``u, u², ...``; a column not named is not shifted.
    covariance : array-like, optional
        Covariance (Å²) of the coefficients, flattened column by column in the order of
        ``coefficients`` (``R u, R u², G u, ...``).

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.sensor.position import PositionResponse
    >>> p = PositionResponse.quadratic(5 * u.AA, n_pixels=4008)
    >>> p.coefficients["G"], float(p.shift_angstrom([0.0, 2003.5], "G")[1])
    ((0.0, 5.0), 0.0)
    >>> PositionResponse.from_meta(p.to_meta()) == p
    True
    """

    centre: float
    half_width: float
    coefficients: Mapping
    covariance: np.ndarray | None = None

    def __post_init__(self):
        centre, half = float(self.centre), float(self.half_width)
        if not np.isfinite(centre):
            raise ValueError(f"centre must be a finite pixel position, got {self.centre!r}")
        if not (np.isfinite(half) and half > 0):
            raise ValueError(f"half_width must be finite and > 0 pixels, got "
                             f"{self.half_width!r}")
        if not isinstance(self.coefficients, Mapping) or not self.coefficients:
            raise TypeError("coefficients must be a non-empty mapping colour -> "
                            f"coefficients (Å), got {self.coefficients!r}")
        coeffs = {}
        for color, values in self.coefficients.items():
            arr = np.atleast_1d(np.asarray(values, dtype=float))
            if arr.ndim != 1 or not arr.size or not np.all(np.isfinite(arr)):
                raise ValueError(f"coefficients[{color!r}] must be finite numbers (Å) of "
                                 f"u, u², ..., got {values!r}")
            coeffs[str(color)] = tuple(float(v) for v in arr)
        degrees = {len(v) for v in coeffs.values()}
        if len(degrees) != 1:
            raise ValueError(f"every colour needs as many coefficients; got {degrees}")
        object.__setattr__(self, "centre", centre)
        object.__setattr__(self, "half_width", half)
        object.__setattr__(self, "coefficients", coeffs)
        if self.covariance is not None:
            n = self.n_coefficients
            cov = np.array(self.covariance, dtype=float)
            if cov.shape != (n, n) or not np.all(np.isfinite(cov)) \
                    or not np.allclose(cov, cov.T, rtol=1e-8, atol=0.0):
                raise ValueError(f"covariance must be a finite symmetric {n} x {n} array "
                                 f"(Å², the coefficients in order), got shape {cov.shape}")
            cov.setflags(write=False)
            object.__setattr__(self, "covariance", cov)

    def __eq__(self, other):
        if not isinstance(other, PositionResponse):
            return NotImplemented
        same_cov = (self.covariance is None and other.covariance is None) or (
            self.covariance is not None and other.covariance is not None
            and np.array_equal(self.covariance, other.covariance))
        return (self.centre, self.half_width, self.coefficients) == (
            other.centre, other.half_width, other.coefficients) and same_cov

    __hash__ = None

    # ---------------------------------------------------------------- constructors
    @classmethod
    def quadratic(cls, edge_shift, *, n_pixels: int, centre: float | None = None,
                  colors=("R", "G", "B")) -> PositionResponse:
        """Each curve shifted by ``edge_shift (u²)``: quadratic about the centre.

        Parameters
        ----------
        edge_shift : `~astropy.units.Quantity` or mapping of str to Quantity
            Shift at ``u = ±1`` (the ends of a chip centred on ``centre``): one for every
            colour of ``colors``, or one per colour.
        n_pixels : int
            Pixels along the dispersion; the half width is ``(n_pixels - 1) / 2``.
        centre : float, optional
            The optical centre (default the chip's middle, ``(n_pixels - 1) / 2``).
        colors : sequence of str
            Sensor columns shifted (with one ``edge_shift``).
        """
        if isinstance(edge_shift, Mapping):
            shifts = {str(c): _angstrom(v, f"edge_shift[{c!r}]") for c, v in edge_shift.items()}
        else:
            value = _angstrom(edge_shift, "edge_shift")
            shifts = {str(c): value for c in colors}
        half = (int(n_pixels) - 1) / 2.0
        return cls(half if centre is None else float(centre), half,
                   {c: (0.0, s) for c, s in shifts.items()})

    # ---------------------------------------------------------------- evaluation
    @property
    def colors(self) -> tuple[str, ...]:
        """The sensor columns with coefficients, in order."""
        return tuple(self.coefficients)

    @property
    def degree(self) -> int:
        """The highest power of ``u``."""
        return len(next(iter(self.coefficients.values())))

    @property
    def n_coefficients(self) -> int:
        return self.degree * len(self.coefficients)

    def basis(self, x) -> np.ndarray:
        """``u^j`` for j = 1..degree at the positions ``x`` (pixels): shape (degree, n)."""
        t = (np.asarray(x, dtype=float) - self.centre) / self.half_width
        return np.stack([t ** j for j in range(1, self.degree + 1)])

    def shift_angstrom(self, x, color: str) -> np.ndarray:
        """The shift (Å) of ``color``'s curve at the positions ``x`` (0 if not named)."""
        if color not in self.coefficients:
            return np.zeros(np.shape(x), dtype=float)
        return np.asarray(self.coefficients[color]) @ self.basis(x)

    def shift(self, x, color: str) -> u.Quantity:
        """The shift of ``color``'s curve at the pixel positions ``x``, as a Quantity."""
        return self.shift_angstrom(x, color) * u.AA

    def common(self) -> np.ndarray:
        """The coefficients (Å) of the shift common to the named curves (their mean),
        the part degenerate with λ(x)."""
        return np.mean(np.array(list(self.coefficients.values())), axis=0)

    # ---------------------------------------------------------------- file form
    def to_meta(self) -> dict:
        """The plain (YAML-able) form written to the sensor file's meta."""
        out = {"centre_pixel": self.centre, "half_width_pixel": self.half_width,
               "unit": "Angstrom", "colors": list(self.colors),
               "coefficients": [list(v) for v in self.coefficients.values()]}
        if self.covariance is not None:
            out["covariance"] = [[float(v) for v in row] for row in self.covariance]
        return out

    @classmethod
    def from_meta(cls, meta, *, source: str = "sensor file") -> PositionResponse:
        """A position term from its `to_meta` form (`SensorFileError` if malformed)."""
        try:
            if u.Unit(meta.get("unit", "Angstrom")) != u.AA:
                scale = u.Unit(meta["unit"]).to(u.AA)
            else:
                scale = 1.0
            coeffs = {str(c): np.asarray(v, dtype=float) * scale
                      for c, v in zip(meta["colors"], meta["coefficients"], strict=True)}
            cov = meta.get("covariance")
            return cls(float(meta["centre_pixel"]), float(meta["half_width_pixel"]), coeffs,
                       None if cov is None else np.asarray(cov, dtype=float) * scale**2)
        except (KeyError, TypeError, ValueError, AttributeError, u.UnitsError) as exc:
            raise SensorFileError(
                f"{source}: the meta {META_KEY!r} is not a position term ({exc}); it needs "
                "centre_pixel, half_width_pixel, colors and coefficients (Angstrom)") from None


def _angstrom(value, name: str) -> float:
    if not isinstance(value, u.Quantity):
        raise TypeError(f"{name} must be a wavelength Quantity (e.g. 0.5 * u.nm), got "
                        f"{value!r}")
    out = float(value.to_value(u.AA))
    if not np.isfinite(out):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return out


# -------------------------------------------------------------------- the geometry
def geometry_meta(n_pixels: int, ref_pixel: float, coefficients) -> dict:
    """The plain form of a characterisation's λ(x) stored under `GEOMETRY_KEY`.

    Examples
    --------
    >>> geometry_meta(100, 49.5, [5500.0, 2.0])["coefficients_angstrom"]
    [5500.0, 2.0]
    """
    return {"n_pixels": int(n_pixels), "ref_pixel": float(ref_pixel),
            "coefficients_angstrom": [float(c) for c in coefficients]}


def characterized_columns(sensor, wavelength, *, clip: bool = False) -> np.ndarray | None:
    """The column where the characterisation saw each wavelength (Å; NaN outside its
    columns, or with ``clip`` the nearest end's), or None when the sensor file does not
    say (a built-in curve, a file from before 0.2)."""
    meta = getattr(sensor, "meta", {}) or {}
    geometry = meta.get(GEOMETRY_KEY)
    if not isinstance(geometry, Mapping):
        return None
    try:
        n = int(geometry["n_pixels"])
        coef = np.asarray(geometry["coefficients_angstrom"], dtype=float)
        x = np.arange(n, dtype=float)
        lam = np.polynomial.polynomial.polyval(x - float(geometry["ref_pixel"]), coef)
    except (KeyError, TypeError, ValueError):
        return None
    if n < 2 or not np.all(np.isfinite(lam)) or np.any(np.diff(lam) == 0):
        return None
    order = np.argsort(lam)
    outside = None if clip else np.nan
    return np.interp(np.asarray(wavelength, dtype=float), lam[order], x[order],
                     left=outside, right=outside)


def moved_columns(sensor, wavelength) -> float | None:
    """How far (columns, the largest) a frame with ``wavelength`` (Å at each of its
    columns 0, 1, ...) has its wavelengths from where the characterisation saw them;
    None when the file does not say or they share no wavelength."""
    lam = np.asarray(wavelength, dtype=float)
    seen = characterized_columns(sensor, lam)
    if seen is None:
        return None
    inside = np.isfinite(seen)
    if not np.any(inside):
        return None
    return float(np.max(np.abs(np.arange(lam.size)[inside] - seen[inside])))
