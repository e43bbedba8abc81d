"""Spectral response of a colour sensor: QE per colour, colour fractions (Eq. 2).

`SensorResponse` holds, on a wavelength grid, the quantum efficiency of each kind of
filtered pixel (pixel plus filter, the paper's Section 2) and interpolates it with a
shape-preserving piecewise-cubic Hermite interpolant (PCHIP, `scipy.interpolate`).
PCHIP was chosen over a smoothing spline because a measured QE table is data to be
honoured, not smoothed: PCHIP passes through every sample, never overshoots between
samples (a QE curve sampled every 5 nm stays inside the range of its neighbours, so
it stays >= 0 and a colour fraction stays inside [0, 1]), and it has a continuous
first derivative, which the wavelength fit needs. Smoothing of noisy measurements is
the job of sensor characterisation (`specutils_colorcal.characterize`), which chooses
the smoothing from the data.

The file format is ECSV (GUIDE §3): a ``wavelength`` column with a spectral length
unit, then one float column per colour named by its CFA letter (``R``, ``G``, ``B``,
optionally ``G1``/``G2``), or, for sequential-filter mode, by filter name.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import astropy.units as u
import numpy as np

from .._utils.files import atomic_output, check_text_header
from .._utils.validation import as_wavelength_angstrom
from ..exceptions import SensorFileError
from . import library
from .position import META_KEY, PositionResponse
from .smooth_modes import SmoothModes, smooth_modes_from_meta
from .uncertainty import (ERR_CORRELATION_KEY, SCALE_ERR_KEY, constrained_span,
                          order_filter_cut_on, uncertainty_length)

if TYPE_CHECKING:
    from astropy.table import Table

__all__ = ["SensorResponse", "available_sensors", "resolve_sensor"]

_BAYER_LETTERS = ("R", "G", "G1", "G2", "B")


#: The largest QE value a sensor table (a file) may hold: 0-1, or a common relative
#: scale (percent, relative counts) - not values whose squares overflow.
QE_SCALE_LIMIT = 1e6


class SensorResponse:
    """Quantum efficiency per colour of a sensor, and its colour fractions.

    Parameters
    ----------
    wavelength : `~astropy.units.Quantity`
        Strictly increasing wavelength grid (any spectral length unit).
    qe : mapping of str to array-like
        QE (pixel plus filter, 0-1, or a common relative scale) of each colour on
        ``wavelength``, keyed by CFA letter (``R``, ``G``, ``B``, ``G1``, ``G2``) or by
        filter name. At least two colours are needed.
    name : str, optional
        A name for messages and metadata.
    uncertainty : mapping of str to array-like, optional
        1-sigma uncertainty of each QE column (as measured by characterisation).
    meta : dict, optional
        Free metadata, written to the ECSV header.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import SensorResponse
    >>> sensor = SensorResponse([500, 550, 600, 650] * u.nm,
    ...                         {"G": [0.2, 0.4, 0.2, 0.1], "R": [0.1, 0.2, 0.4, 0.5]})
    >>> sensor.colors
    ('G', 'R')
    >>> print(round(float(sensor.color_fraction(550 * u.nm, "G")), 4))
    0.6667
    """

    def __init__(
        self,
        wavelength: u.Quantity,
        qe: Mapping[str, Sequence[float]],
        *,
        name: str | None = None,
        uncertainty: Mapping[str, Sequence[float]] | None = None,
        meta: dict | None = None,
    ) -> None:
        label = name if name is not None else "sensor response"
        if not isinstance(wavelength, u.Quantity):
            raise SensorFileError(
                f"{label}: wavelength has no unit; give it as a Quantity (e.g. nm or Angstrom)"
            )
        if not wavelength.unit.is_equivalent(u.AA):
            raise SensorFileError(
                f"{label}: wavelength unit {wavelength.unit!s} is not a spectral length "
                "(use Angstrom, nm or um)"
            )
        # copies (np.array), never views: the caller may change its arrays later
        lam = np.array(wavelength.to_value(u.AA), dtype=float)
        if lam.ndim != 1 or lam.size < 4:
            raise SensorFileError(f"{label}: need a 1-D wavelength grid of at least 4 samples")
        if not np.all(np.isfinite(lam)):
            raise SensorFileError(f"{label}: wavelength contains NaN or inf")
        steps = np.diff(lam)
        if np.any(steps == 0):
            dup = lam[1:][steps == 0][0]
            raise SensorFileError(f"{label}: duplicate wavelength {dup:g} Angstrom; remove it")
        if np.any(steps < 0):
            bad = lam[1:][steps < 0][0]
            raise SensorFileError(
                f"{label}: wavelengths must increase; {bad:g} Angstrom follows a larger value "
                "(sort the table by wavelength)"
            )
        if not isinstance(qe, Mapping) or len(qe) < 2:
            raise SensorFileError(
                f"{label}: need QE columns for at least two colours (e.g. R, G, B), "
                f"got {list(qe) if isinstance(qe, Mapping) else qe!r}"
            )
        curves = {}
        for color, values in qe.items():
            arr = np.array(values, dtype=float)
            if arr.shape != lam.shape:
                raise SensorFileError(
                    f"{label}: column {color!r} has {arr.size} values for {lam.size} wavelengths"
                )
            if not np.all(np.isfinite(arr)):
                raise SensorFileError(f"{label}: column {color!r} contains NaN or inf")
            if np.any(arr < 0):
                where = lam[arr < 0][0]
                raise SensorFileError(
                    f"{label}: column {color!r} has negative QE at {where:g} Angstrom; "
                    "QE must be >= 0"
                )
            curves[str(color)] = arr
        unc = None
        if uncertainty is not None:
            unc = {}
            for color, values in uncertainty.items():
                arr = np.array(values, dtype=float)
                if color not in curves or arr.shape != lam.shape:
                    raise SensorFileError(f"{label}: uncertainty column {color!r} does not match")
                bad = ~np.isfinite(arr) | (arr < 0)
                if np.any(bad):
                    where = lam[bad][0]
                    raise SensorFileError(
                        f"{label}: uncertainty column {color}_err is {arr[bad][0]:g} at "
                        f"{where:g} Angstrom; a 1-sigma error must be finite and >= 0 "
                        "(leave the column out if the error is not known)")
                unc[color] = arr
        keep, note = _lit_rows(lam, np.sum(list(curves.values()), axis=0), label)
        self._lam = lam[keep]
        self._qe = {c: v[keep] for c, v in curves.items()}
        self._unc = None if unc is None else {c: v[keep] for c, v in unc.items()}
        lam = self._lam
        self.name = name
        self.meta = dict(meta) if meta is not None else {}
        self._corr = uncertainty_length(self.meta, ERR_CORRELATION_KEY, label)
        self._scale_err = uncertainty_length(self.meta, SCALE_ERR_KEY, label)
        self._order_filter = order_filter_cut_on(self.meta, label)
        if note is not None:
            self.meta["trimmed"] = note
        self._position = _position_term(self.meta, label)
        self._smooth = smooth_modes_from_meta(self.meta, tuple(self._qe), label)
        #: The file the response was read from (set by `read`), named in error messages.
        self.source: str | None = None
        from scipy.interpolate import PchipInterpolator

        self._interp = PchipInterpolator(lam, np.vstack(list(self._qe.values())), axis=1,
                                         extrapolate=False)
        self._dinterp = self._interp.derivative()

    # ------------------------------------------------------------------ basic properties
    @property
    def colors(self) -> tuple[str, ...]:
        """Colour (or filter) names, in table order."""
        return tuple(self._qe)

    @property
    def wavelength(self) -> u.Quantity:
        """The tabulated wavelength grid (Å)."""
        return self._lam.copy() * u.AA

    @property
    def wavelength_range(self) -> u.Quantity:
        """First and last tabulated wavelength (Å)."""
        return np.array([self._lam[0], self._lam[-1]]) * u.AA

    def qe_table(self, color: str) -> np.ndarray:
        """The tabulated QE of ``color`` (a copy)."""
        return self._qe[self._check_color(color)].copy()

    def qe_uncertainty(self, color: str) -> np.ndarray | None:
        """The tabulated QE uncertainty of ``color``, or None if not known."""
        if self._unc is None or color not in self._unc:
            return None
        return self._unc[color].copy()

    @property
    def characterised(self) -> bool:
        """Whether every colour has a 1-sigma error (``<colour>_err``): only then can a
        calibration give the sensor file's share of its error (`rv_accuracy
        <specutils_colorcal.ColorWavelengthSolution.rv_accuracy>`)."""
        return self._unc is not None and all(c in self._unc for c in self._qe)

    @property
    def uncertainty_status(self) -> str:
        """``"characterised"`` or ``"uncharacterised"`` (see `characterised`).

        Examples
        --------
        >>> from specutils_colorcal import SensorResponse
        >>> SensorResponse.builtin("nikon-d5100").uncertainty_status
        'uncharacterised'
        """
        return "characterised" if self.characterised else "uncharacterised"

    @property
    def correlation_length(self) -> u.Quantity | None:
        """Correlation length of the QE errors along λ (Å), or None (independent at
        each tabulated wavelength). From the table meta ``err_correlation_length``."""
        return None if self._corr is None else self._corr * u.AA

    @property
    def smooth_modes(self) -> SmoothModes | None:
        """The long-range part of the QE errors as explicit smooth modes
        (`~specutils_colorcal.sensor.smooth_modes.SmoothModes`, from the meta
        ``err_smooth_modes`` a refined characterisation writes), or None."""
        return self._smooth

    @property
    def constrained_range(self) -> u.Quantity | None:
        """The span where arc lines constrained the characterisation's wavelength scale
        (Å; from the meta ``constrained_range`` that ``colorcal characterize`` writes),
        or None: beyond it the file's wavelength scale is extrapolated."""
        span = constrained_span(self.meta, self.label)
        return None if span is None else np.array(span) * u.AA

    @property
    def order_filter(self) -> u.Quantity | None:
        """Cut-on wavelength (Å) of an order-blocking filter in front of the sensor, or
        None. From the optional table meta ``order_blocking_filter`` (e.g.
        ``"5000 Angstrom"``): below the cut-on no light reaches the pixels, so no
        second-order light of λ/2 shorter than it (`specutils_colorcal.fit.sensor_terms`
        ``"order2"``).

        Examples
        --------
        >>> import astropy.units as u
        >>> from specutils_colorcal import SensorResponse
        >>> s = SensorResponse([400, 500, 600, 700] * u.nm, {"G": [.2, .4, .2, .1],
        ...                    "R": [.1, .2, .4, .5]},
        ...                    meta={"order_blocking_filter": "455 nm"})
        >>> s.order_filter
        <Quantity 4550. Angstrom>
        """
        return None if self._order_filter is None else self._order_filter * u.AA

    @property
    def wavelength_scale_uncertainty(self) -> u.Quantity | None:
        """1-sigma error of the table's wavelength scale (Å; a shift common to all
        curves), or None. From the table meta ``wavelength_scale_err``."""
        return None if self._scale_err is None else self._scale_err * u.AA

    @property
    def position(self) -> PositionResponse | None:
        """The curves' shift with the position on the chip
        (`~specutils_colorcal.sensor.position.PositionResponse`, from the meta
        ``position_response``), or None: the same curves at every column."""
        return self._position

    def with_position(self, position: PositionResponse | None) -> SensorResponse:
        """A copy carrying the position term ``position`` (None: without one).

        Examples
        --------
        >>> import astropy.units as u
        >>> from specutils_colorcal import SensorResponse
        >>> from specutils_colorcal.sensor.position import PositionResponse
        >>> s = SensorResponse.builtin("kai11002-like")
        >>> moved = s.with_position(PositionResponse.quadratic(2 * u.AA, n_pixels=4008))
        >>> s.position is None, moved.position.coefficients["R"]
        (True, (0.0, 2.0))
        """
        if position is not None and not isinstance(position, PositionResponse):
            raise TypeError(f"position must be a PositionResponse or None, got "
                            f"{type(position).__name__}")
        meta = {k: v for k, v in self.meta.items() if k != META_KEY}
        if position is not None:
            unknown = [c for c in position.colors if c not in self._qe]
            if unknown:
                raise ValueError(f"the position term names colour(s) {unknown} that "
                                 f"{self.label} lacks; it has {list(self.colors)}")
            meta[META_KEY] = position.to_meta()
        new = SensorResponse(self.wavelength, self._qe, name=self.name,
                             uncertainty=self._unc, meta=meta)
        new.source = self.source
        return new

    def __repr__(self) -> str:
        lo, hi = self._lam[0], self._lam[-1]
        name = f"{self.name!r}, " if self.name is not None else ""
        return (f"<SensorResponse {name}colors={list(self.colors)}, "
                f"{lo:g}-{hi:g} Angstrom, {self._lam.size} samples>")

    @property
    def label(self) -> str:
        """How messages name this response: its file if read from one, else its name."""
        if self.source is not None:
            return self.source
        return self.name if self.name is not None else "sensor response"

    def _check_color(self, color: str) -> str:
        if color not in self._qe:
            raise KeyError(f"colour {color!r} is not in this sensor; it has {list(self.colors)}")
        return color

    # ------------------------------------------------------------------ evaluation
    def evaluate_angstrom(self, wavelength_aa, colors: Sequence[str] | None = None):
        """QE and dQE/dλ (per Å) of ``colors`` at wavelengths given as floats in Å.

        The fast path used inside fits; the public methods take Quantities.
        Returns two arrays of shape ``(len(colors),) + wavelength_aa.shape``; NaN
        outside the tabulated range.
        """
        lam = np.asarray(wavelength_aa, dtype=float)
        qe = self._interp(lam)
        dqe = self._dinterp(lam)
        if colors is not None:
            index = [self.colors.index(self._check_color(c)) for c in colors]
            qe, dqe = qe[index], dqe[index]
        return qe, dqe

    def qe(self, wavelength: u.Quantity, color: str | None = None) -> np.ndarray:
        """Interpolated QE at ``wavelength`` for one colour, or all (first axis)."""
        lam = as_wavelength_angstrom(wavelength, "wavelength")
        qe, _ = self.evaluate_angstrom(lam, None if color is None else [color])
        return qe[0] if color is not None else qe

    def color_fraction(self, wavelength: u.Quantity, color: str | None = None) -> np.ndarray:
        """Colour fraction F_c(λ) = QE_c / Σ_n QE_n (the paper's Eq. 2).

        Parameters
        ----------
        wavelength : `~astropy.units.Quantity`
            Where to evaluate.
        color : str, optional
            One colour; if omitted, all colours along the first axis.
        """
        lam = as_wavelength_angstrom(wavelength, "wavelength")
        frac, _ = self.color_fraction_angstrom(lam)
        if color is None:
            return frac
        return frac[self.colors.index(self._check_color(color))]

    def color_fraction_derivative(self, wavelength: u.Quantity,
                                  color: str | None = None) -> u.Quantity:
        """dF_c/dλ (per Å) at ``wavelength``, for one colour or all."""
        lam = as_wavelength_angstrom(wavelength, "wavelength")
        _, dfrac = self.color_fraction_angstrom(lam)
        if color is not None:
            dfrac = dfrac[self.colors.index(self._check_color(color))]
        return dfrac / u.AA

    def color_fraction_angstrom(self, wavelength_aa):
        """F_c and dF_c/dλ (per Å) of all colours at float wavelengths in Å."""
        qe, dqe = self.evaluate_angstrom(wavelength_aa)
        total = qe.sum(axis=0)
        dtotal = dqe.sum(axis=0)
        frac = qe / total
        dfrac = (dqe * total - qe * dtotal) / total**2
        return frac, dfrac

    def monotonic_intervals(self, color: str, *, step: u.Quantity = 1 * u.AA,
                            min_slope: u.Quantity = 1e-7 / u.AA) -> list[u.Quantity]:
        """Wavelength intervals where F_c is strictly monotonic.

        Parameters
        ----------
        color : str
            The colour.
        step : `~astropy.units.Quantity`
            Sampling step used to find the turning points.
        min_slope : `~astropy.units.Quantity`
            ``|dF/dλ|`` below this counts as flat (no wavelength information).

        Returns
        -------
        list of `~astropy.units.Quantity`
            ``[lo, hi]`` pairs (Å), in increasing order, each with a constant sign of
            the slope.
        """
        self._check_color(color)
        h = as_wavelength_angstrom(step, "step")
        floor = float(min_slope.to_value(1 / u.AA))
        grid = np.arange(self._lam[0], self._lam[-1] + 0.5 * h, h)
        grid = grid[grid <= self._lam[-1]]
        slope = self.color_fraction_derivative(grid * u.AA, color).value
        sign = np.where(np.abs(slope) > floor, np.sign(slope), 0)
        intervals = []
        start = 0
        for i in range(1, grid.size + 1):
            if i == grid.size or sign[i] != sign[start]:
                if sign[start] != 0 and i - 1 > start:
                    intervals.append(np.array([grid[start], grid[i - 1]]) * u.AA)
                start = i
        return intervals

    def check_covers(self, low: u.Quantity, high: u.Quantity, *, what: str = "reference") -> None:
        """Raise `SensorFileError` unless [low, high] lies inside the tabulated range."""
        lo = float(np.min(as_wavelength_angstrom(u.Quantity([low, high]), what)))
        hi = float(np.max(as_wavelength_angstrom(u.Quantity([low, high]), what)))
        if lo < self._lam[0] or hi > self._lam[-1]:
            label = self.label
            raise SensorFileError(
                f"{label} covers {self._lam[0]:g}-{self._lam[-1]:g} Angstrom but the {what} "
                f"spans {lo:g}-{hi:g} Angstrom; use a sensor table covering it or a "
                f"{what} inside it"
            )

    def select(self, colors: Sequence[str]) -> SensorResponse:
        """A new response with only ``colors`` (in that order)."""
        cols = [self._check_color(c) for c in colors]
        unc = None if self._unc is None else {c: self._unc[c] for c in cols if c in self._unc}
        new = SensorResponse(self.wavelength, {c: self._qe[c] for c in cols}, name=self.name,
                             uncertainty=unc or None, meta=self.meta)
        new.source = self.source
        return new

    def bayer_qe_colors(self) -> dict[str, str]:
        """Map each CFA letter R, G1, G2, B to the column holding its QE.

        A sensor with a single ``G`` column serves both greens.
        """
        missing = [c for c in ("R", "B") if c not in self._qe]
        has_g = "G" in self._qe or ("G1" in self._qe and "G2" in self._qe)
        if missing or not has_g:
            label = self.label
            need = missing + ([] if has_g else ["G (or G1 and G2)"])
            raise SensorFileError(
                f"{label} lacks the colour column(s) {', '.join(need)} needed for a Bayer "
                f"sensor; it has {list(self.colors)}"
            )
        g1 = "G1" if "G1" in self._qe else "G"
        g2 = "G2" if "G2" in self._qe else "G"
        return {"R": "R", "G1": g1, "G2": g2, "B": "B"}

    # ------------------------------------------------------------------ I/O
    def to_table(self) -> Table:
        """The response as an `~astropy.table.Table` in the ECSV layout."""
        from astropy.table import Table

        table = Table()
        table["wavelength"] = self._lam * u.AA
        for color, values in self._qe.items():
            table[color] = values
            if self._unc is not None and color in self._unc:
                table[f"{color}_err"] = self._unc[color]
        table.meta.update(self.meta)
        if self.name is not None:
            table.meta["name"] = self.name
        return table

    @classmethod
    def from_table(cls, table: Table, *, source: str = "table") -> SensorResponse:
        """Build a response from a Table in the ECSV layout (``wavelength`` + colours)."""
        if "wavelength" not in table.colnames:
            raise SensorFileError(
                f"{source}: no 'wavelength' column (columns: {table.colnames}); "
                "the first column must be 'wavelength' with a unit"
            )
        col = table["wavelength"]
        if col.unit is None:
            raise SensorFileError(
                f"{source}: the 'wavelength' column has no unit; give it one "
                "(e.g. 'unit: nm' in the ECSV header)"
            )
        names = [c for c in table.colnames if c != "wavelength" and not c.endswith("_err")]
        for c in names:
            if table[c].dtype.kind not in "fiu":
                raise SensorFileError(f"{source}: column {c!r} is not numeric")
        qe = {c: np.asarray(table[c], dtype=float) for c in names}
        for c, values in qe.items():  # a table, unlike a model built in Python, is data
            if values.size and np.all(values == 0):
                raise SensorFileError(
                    f"{source}: column {c!r} is zero at every wavelength: that colour "
                    "detects no light, so a fit with it has no meaning; fix the column or "
                    "drop it")
            peak = np.nanmax(values) if values.size else 0.0
            if peak > QE_SCALE_LIMIT:
                where = float(u.Quantity(col)[np.nanargmax(values)].to_value(
                    u.AA, equivalencies=u.spectral()))
                raise SensorFileError(
                    f"{source}: column {c!r} reaches {peak:g} at {where:g} Angstrom; "
                    "QE is 0-1 or a common relative scale (percent, counts) below "
                    f"{QE_SCALE_LIMIT:g}: divide the columns by their maximum")
        unc = {c[:-4]: np.asarray(table[c], dtype=float) for c in table.colnames
               if c.endswith("_err") and c[:-4] in qe}
        meta = {k: v for k, v in table.meta.items() if k != "name"}
        name = table.meta.get("name", source)
        try:
            return cls(u.Quantity(col), qe, name=str(name), uncertainty=unc or None, meta=meta)
        except SensorFileError as exc:
            msg = str(exc)
            if not msg.startswith(source):
                msg = f"{source}: {msg.split(': ', 1)[-1]}"
            raise SensorFileError(msg) from None

    @classmethod
    def read(cls, path: str | os.PathLike) -> SensorResponse:
        """Read a response from an ECSV file (GUIDE §3 layout).

        Raises `SensorFileError` naming the file and the problem.
        """
        path = Path(path)
        if not path.is_file():
            raise SensorFileError(f"{path}: no such sensor file")
        from astropy.table import Table

        try:
            check_text_header(path)
            table = Table.read(path, format="ascii.ecsv")
        except Exception as exc:  # noqa: BLE001 - any parse failure is a bad file
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise SensorFileError(f"{path}: not a readable ECSV sensor table ({reason})") from None
        table.meta.setdefault("name", path.stem)
        response = cls.from_table(table, source=str(path))
        response.source = str(path)
        return response

    def write(self, path: str | os.PathLike, *, overwrite: bool = False) -> None:
        """Write the response as ECSV, atomically (temporary file, then rename)."""
        with atomic_output(path, overwrite=overwrite) as tmp:
            self.to_table().write(tmp, format="ascii.ecsv")

    # ------------------------------------------------------------------ built-ins
    @classmethod
    def builtin(cls, name: str) -> SensorResponse:
        """A built-in sensor by name (see `builtin_names`).

        Its ``meta`` says where the table comes from (``source``, and for the measured
        cameras the file, laboratory, date and licence).

        Examples
        --------
        >>> from specutils_colorcal import SensorResponse
        >>> canon = SensorResponse.builtin("canon-eos-5d-mark-iii")
        >>> canon.colors, canon.wavelength_range
        (('R', 'G', 'B'), <Quantity [3800., 7800.] Angstrom>)
        >>> canon.meta["manufacturer"], canon.meta["licence"]
        ('Canon', 'Apache-2.0')
        """
        table = library.entry(name)
        meta = dict(table.meta)
        meta.setdefault("uncertainty", "uncharacterised: the table has no <colour>_err "
                                       "columns (a calibration cannot give its systematic "
                                       "error)")
        return cls(table.wavelength, table.qe, name=table.name, meta=meta)

    @staticmethod
    def builtin_names() -> list[str]:
        """The names `builtin` accepts: the ``kai11002-like`` model, ``nikon-d5100`` and
        ``sigma-sd-merrill`` (colour-science), and the 51 measured cameras shipped with
        the package, in alphabetical order. No table is read.

        Examples
        --------
        >>> from specutils_colorcal import SensorResponse
        >>> names = SensorResponse.builtin_names()
        >>> len(names), names[:4]
        (54, ['kai11002-like', 'nikon-d5100', 'sigma-sd-merrill', 'arashi-vision-insta360-x5'])
        """
        return library.names()


def _lit_rows(lam, total, label):
    """(rows to keep, note or None): all-zero rows at either end are trimmed.

    Measured curves often end in rows where every colour is exactly zero; the colour
    fractions are undefined there, so those rows are dropped and the response's meta
    says so. An all-zero row between lit rows stays an error (a hole in the table).
    """
    dark = ~(total > 0)
    if not dark.any():
        return slice(None), None
    lit = np.flatnonzero(~dark)
    if lit.size == 0:
        raise SensorFileError(f"{label}: every colour has zero QE at every wavelength; "
                              "the table holds no response")
    first, last = int(lit[0]), int(lit[-1])
    inner = np.flatnonzero(dark[first:last + 1])
    if inner.size:
        where = lam[first + inner[0]]
        raise SensorFileError(
            f"{label}: all colours have zero QE at {where:g} Angstrom, inside the table "
            "(between wavelengths where light is detected), so the colour fractions are "
            "undefined there; fix that row or split the table")
    if last - first + 1 < 4:
        raise SensorFileError(f"{label}: only {last - first + 1} wavelength(s) with a "
                              "non-zero response; need at least 4")

    def span(a, b):
        return f"{lam[a]:g} Angstrom" if a == b else f"{lam[a]:g}-{lam[b]:g} Angstrom"

    parts = []
    if first:
        parts.append(f"{first} at the short end ({span(0, first - 1)})")
    if last < lam.size - 1:
        parts.append(f"{lam.size - 1 - last} at the long end ({span(last + 1, lam.size - 1)})")
    note = f"trimmed all-zero rows (every colour 0): {' and '.join(parts)}"
    return slice(first, last + 1), note


def _position_term(meta, label) -> PositionResponse | None:
    """The position term of a sensor's meta, or None (a file without one)."""
    value = meta.get(META_KEY)
    if value is None:
        return None
    if isinstance(value, PositionResponse):
        meta[META_KEY] = value.to_meta()
        return value
    if not isinstance(value, Mapping):
        raise SensorFileError(f"{label}: the meta {META_KEY!r} must be a mapping, got "
                              f"{type(value).__name__}")
    return PositionResponse.from_meta(value, source=label)


def available_sensors() -> list[str]:
    """Names accepted by `SensorResponse.builtin` and the ``--sensor`` option
    (the same as `SensorResponse.builtin_names`)."""
    return library.names()


def resolve_sensor(sensor) -> SensorResponse:
    """A `SensorResponse` from an instance, a built-in name or an ECSV path."""
    if isinstance(sensor, SensorResponse):
        return sensor
    if isinstance(sensor, (str, os.PathLike)):
        text = os.fspath(sensor)
        if text in available_sensors():
            return SensorResponse.builtin(text)
        if Path(text).exists() or text.endswith((".ecsv", ".txt", ".csv")):
            return SensorResponse.read(text)
        raise SensorFileError(f"{text!r} is neither a built-in sensor nor a file: "
                              f"{library.unknown_message(text)}")
    raise TypeError(f"sensor must be a SensorResponse, a built-in name or a path, got {sensor!r}")
