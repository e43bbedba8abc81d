"""The long-range part of a sensor file's errors, as explicit smooth error modes.

A local kernel with one correlation length (``err_correlation_length``) describes
errors that decorrelate over a few tens of Å. A curve refined from a prior
(`specutils_colorcal.characterize.refine`) also has errors that stay correlated over
hundreds or thousands of Å: its per-channel wavelength shifts and the regularised
correction where the continuum measures the colours weakly (the red end, where the
fractions flatten). Averaged over a calibration's range - as the zero point of λ(x)
is - local modes with one short length understate those (by 20-30 % on a refined
Canon EOS 5D Mark II). A file can therefore carry, in its meta,

``err_smooth_modes``
    a mapping with ``basis: legendre``, ``range`` (two wavelengths with a unit),
    ``degree`` D, ``colors`` (the columns the modes describe) and ``coefficients``
    (one row per mode, ``len(colors) × (D + 1)`` numbers): mode k changes colour c's
    QE by ``QE_c(λ) Σ_j coefficients[k][c (D + 1) + j] P_j(t)`` with ``P_j`` the
    Legendre polynomials and ``t`` the wavelength mapped linearly from ``range`` onto
    [-1, 1], the mode's amplitude a unit normal.

The ``<colour>_err`` columns stay the total 1-sigma error; the smooth modes are the
part of it that they explain, and `~specutils_colorcal.sensor.uncertainty.error_modes`
gives the local modes only the rest of the variance. Files without the key are read
as before.
"""

from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np
from numpy.polynomial import legendre

from ..exceptions import SensorFileError

__all__ = ["SMOOTH_MODES_KEY", "SmoothModes", "smooth_modes_from_meta", "project_smooth"]

SMOOTH_MODES_KEY = "err_smooth_modes"
#: Largest Legendre degree a file may give (higher degrees are not "smooth").
MAX_DEGREE = 60


@dataclasses.dataclass(frozen=True)
class SmoothModes:
    """Smooth error modes of a sensor file's QE columns (see the module docstring).

    Parameters
    ----------
    lo, hi : float
        The Legendre basis's wavelength range (Å).
    degree : int
        The highest Legendre degree.
    colors : tuple of str
        The columns the modes describe, in coefficient order.
    coefficients : numpy.ndarray, shape (K, len(colors) * (degree + 1))
        Each mode's relative QE change (d ln QE) as Legendre coefficients per colour.

    Examples
    --------
    >>> import numpy as np
    >>> m = SmoothModes(4000.0, 7000.0, 1, ("R", "G"), np.array([[0.01, 0, 0, 0]]))
    >>> m.relative(np.array([4000.0, 7000.0]), "R").round(3).tolist()
    [[0.01, 0.01]]
    >>> m.relative(np.array([5000.0]), "B").tolist()
    [[0.0]]
    """

    lo: float
    hi: float
    degree: int
    colors: tuple[str, ...]
    coefficients: np.ndarray

    @property
    def n_modes(self) -> int:
        """The number of modes K."""
        return int(self.coefficients.shape[0])

    def relative(self, wavelength: np.ndarray, color: str) -> np.ndarray:
        """Each mode's relative QE change of ``color`` at ``wavelength`` (Å): (K, n);
        zero for a colour the modes do not describe and outside their range."""
        lam = np.asarray(wavelength, dtype=float)
        out = np.zeros((self.n_modes, lam.size))
        if color not in self.colors:
            return out
        c = self.colors.index(color)
        m = self.degree + 1
        inside = (lam >= self.lo) & (lam <= self.hi)
        t = 2.0 * (lam[inside] - self.lo) / (self.hi - self.lo) - 1.0
        out[:, inside] = self.coefficients[:, c * m:(c + 1) * m] @ legendre.legvander(
            t, self.degree).T
        return out

    def to_meta(self, digits: int = 6) -> dict:
        """The ``err_smooth_modes`` meta mapping (coefficients to ``digits``
        significant digits)."""
        return {"basis": "legendre",
                "range": [f"{self.lo:.6f} Angstrom", f"{self.hi:.6f} Angstrom"],
                "degree": int(self.degree), "colors": list(self.colors),
                "coefficients": [[float(f"{v:.{digits}g}") for v in row]
                                 for row in self.coefficients]}


def _range(value, label) -> tuple[float, float]:
    try:
        lo, hi = (float(u.Quantity(v).to_value(u.AA)) for v in value)
    except (TypeError, ValueError, u.UnitsError):
        raise SensorFileError(f"{label}: meta {SMOOTH_MODES_KEY}['range'] = {value!r} is not "
                              "two wavelengths with a unit, e.g. ['3800 Angstrom', "
                              "'7200 Angstrom']") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo < hi):
        raise SensorFileError(f"{label}: meta {SMOOTH_MODES_KEY}['range'] = {value!r} must be "
                              "two increasing positive wavelengths")
    return lo, hi


def smooth_modes_from_meta(meta: dict, colors, label: str) -> SmoothModes | None:
    """The `SmoothModes` of a sensor's meta, or None when it has none; a malformed
    mapping raises `~specutils_colorcal.exceptions.SensorFileError` naming the field.

    Examples
    --------
    >>> meta = {"err_smooth_modes": {"basis": "legendre", "degree": 0,
    ...         "range": ["400 nm", "700 nm"], "colors": ["G"], "coefficients": [[0.02]]}}
    >>> smooth_modes_from_meta(meta, ("R", "G"), "t").n_modes
    1
    """
    value = meta.get(SMOOTH_MODES_KEY)
    if value is None:
        return None
    if isinstance(value, SmoothModes):
        return value
    where = f"{label}: meta {SMOOTH_MODES_KEY}"
    if not isinstance(value, dict) or value.get("basis") != "legendre":
        raise SensorFileError(f"{where} must be a mapping with basis: legendre, range, degree, "
                              f"colors and coefficients; got {value!r:.80}")
    degree = value.get("degree")
    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)) \
            or not 0 <= degree <= MAX_DEGREE:
        raise SensorFileError(f"{where}['degree'] = {degree!r} must be an integer in "
                              f"0..{MAX_DEGREE}")
    names = value.get("colors")
    # (a selection of the table's colours keeps the meta: modes of colours it dropped
    # are ignored, but at least one must be the table's)
    if not isinstance(names, (list, tuple)) or not names \
            or not any(str(c) in colors for c in names) or len(set(names)) != len(names):
        raise SensorFileError(f"{where}['colors'] = {names!r} must list distinct columns of "
                              f"the table ({', '.join(colors)})")
    try:
        coef = np.array(value.get("coefficients"), dtype=float)
    except (TypeError, ValueError):
        coef = np.zeros((0, 0))
    width = len(names) * (int(degree) + 1)
    if coef.ndim != 2 or coef.shape[1] != width or not np.all(np.isfinite(coef)):
        raise SensorFileError(f"{where}['coefficients'] must be rows of {width} finite numbers "
                              f"({len(names)} colours x degree {degree} + 1), got shape "
                              f"{coef.shape}")
    lo, hi = _range(value.get("range"), label)
    return SmoothModes(lo, hi, int(degree), tuple(str(c) for c in names), coef)


def project_smooth(rows: np.ndarray, cov: np.ndarray, grid: np.ndarray, sigma: np.ndarray,
                   colors, degree: int, *, rtol: float = 1e-10) -> SmoothModes:
    """The smooth modes of errors ``δ ln QE_c(λ) = rows[c] @ δp``, ``δp ~ N(0, cov)``.

    Each colour's error is projected onto Legendre polynomials of degree ≤ ``degree``
    over ``grid`` (least squares weighted by ``1 / sigma²``, the errors' own size, so
    the poorly measured ends do not drive the fit of the rest); the projection's
    covariance, diagonalised, gives the modes (those above ``rtol`` of the largest).

    Parameters
    ----------
    rows : numpy.ndarray, shape (C, N, P)
        d ln QE_c(λ_i) / d p.
    cov : numpy.ndarray, shape (P, P)
        The parameters' covariance.
    grid : numpy.ndarray, shape (N,)
        The wavelengths (Å).
    sigma : numpy.ndarray, shape (C, N)
        The 1-sigma of ``rows @ δp`` (the weights).
    colors : sequence of str
    degree : int

    Examples
    --------
    >>> import numpy as np
    >>> grid = np.linspace(4000, 7000, 31)
    >>> rows = np.ones((1, 31, 1))            # one parameter: a common relative offset
    >>> m = project_smooth(rows, np.array([[1e-4]]), grid, np.full((1, 31), 0.01), ["G"], 3)
    >>> m.n_modes, float(abs(m.relative(grid, "G")[0]).round(4).max())
    (1, 0.01)
    """
    n_col = len(colors)
    t = 2.0 * (grid - grid[0]) / (grid[-1] - grid[0]) - 1.0
    P = legendre.legvander(t, degree)                                    # (N, m)
    proj = []
    for c in range(n_col):
        w = 1.0 / np.clip(sigma[c], 1e-300, None) ** 2
        A = np.linalg.solve(P.T @ (P * w[:, None]), (P * w[:, None]).T)  # (m, N)
        proj.append(A @ rows[c])                                         # (m, P)
    J = np.vstack(proj)                                                  # (C m, P)
    cb = J @ cov @ J.T
    values, vectors = np.linalg.eigh(0.5 * (cb + cb.T))
    keep = values > rtol * max(float(values.max()), 1e-300)
    coef = (vectors[:, keep] * np.sqrt(values[keep])[None, :]).T[::-1]  # largest first
    return SmoothModes(float(grid[0]), float(grid[-1]), int(degree), tuple(colors), coef)
