"""`FilterSet`: the response of each filter of a sequential-filter set."""

from __future__ import annotations

import os
from pathlib import Path

import astropy.units as u
import numpy as np
from astropy.table import Table
from scipy.interpolate import PchipInterpolator

from .._utils.files import check_text_header
from .._utils.validation import as_quantity
from ..exceptions import SensorFileError
from ..sensor.response import SensorResponse

__all__ = ["FilterSet", "resolve_filters", "model_monochrome_qe"]


class FilterSet(SensorResponse):
    """Response of each filter of a sequential-filter set on a monochrome sensor.

    A `~specutils_colorcal.SensorResponse` whose columns are filter names: the
    product of each filter's transmission and the sensor's QE (0-1, or a common
    relative scale). Read and written as ECSV in the sensor layout.

    Examples
    --------
    >>> import astropy.units as u
    >>> from astropy.table import Table
    >>> from specutils_colorcal.sequential import FilterSet
    >>> trans = Table({"wavelength": [5000, 5500, 6000, 6500] * u.AA,
    ...                "blue": [0.9, 0.5, 0.1, 0.0], "red": [0.0, 0.2, 0.6, 0.9]})
    >>> qe = Table({"wavelength": [4000, 8000] * u.AA, "qe": [0.5, 0.5]})
    >>> filters = FilterSet.from_components(trans, qe)
    >>> filters.colors
    ('blue', 'red')
    >>> print(round(float(filters.qe(5000 * u.AA, "blue")), 3))
    0.45
    """

    def __repr__(self) -> str:
        return super().__repr__().replace("<SensorResponse", "<FilterSet", 1)

    @property
    def filter_names(self) -> tuple[str, ...]:
        """The filter names (the table's columns), in order."""
        return self.colors

    @classmethod
    def from_components(cls, transmission_table, sensor_qe, *,
                        name: str | None = None) -> FilterSet:
        """Multiply filter transmissions by the monochrome sensor's QE.

        Parameters
        ----------
        transmission_table : `~astropy.table.Table`, `~specutils_colorcal.SensorResponse` \
or path
            ``wavelength`` (with a unit) and one transmission column (0-1) per filter.
        sensor_qe : `~astropy.table.Table` or path
            ``wavelength`` (with a unit) and exactly one QE column; interpolated (PCHIP)
            onto the transmission grid. Transmission samples outside its range are
            dropped.
        name : str, optional

        Returns
        -------
        FilterSet

        Raises
        ------
        SensorFileError
            A table without ``wavelength``/unit, a QE table with several columns, or
            too little overlap of the two wavelength ranges.
        """
        trans = _as_table(transmission_table, "transmission table")
        qe_tab = _as_table(sensor_qe, "sensor QE table")
        response = SensorResponse.from_table(trans, source="transmission table")
        qe_cols = [c for c in qe_tab.colnames if c != "wavelength" and not c.endswith("_err")]
        if "wavelength" not in qe_tab.colnames or getattr(qe_tab["wavelength"], "unit",
                                                          None) is None:
            raise SensorFileError("sensor QE table: needs a 'wavelength' column with a unit")
        if len(qe_cols) != 1:
            raise SensorFileError(f"sensor QE table: needs exactly one QE column beside "
                                  f"'wavelength', got {qe_cols}")
        lam_qe = u.Quantity(qe_tab["wavelength"]).to_value(u.AA)
        order = np.argsort(lam_qe)
        qe_values = np.asarray(qe_tab[qe_cols[0]], dtype=float)[order]
        interp = PchipInterpolator(lam_qe[order], qe_values, extrapolate=False)
        lam = response.wavelength.to_value(u.AA)
        qe = interp(lam)
        keep = np.isfinite(qe)
        if keep.sum() < 4:
            raise SensorFileError(
                f"the sensor QE table covers {lam_qe.min():g}-{lam_qe.max():g} Angstrom and "
                f"overlaps the transmission table ({lam[0]:g}-{lam[-1]:g} Angstrom) in "
                f"{int(keep.sum())} samples; need at least 4")
        curves = {c: response.qe_table(c)[keep] * np.maximum(qe[keep], 0.0)
                  for c in response.colors}
        label = name if name is not None else "filter set"
        return cls(lam[keep] * u.AA, curves, name=label,
                   meta={"components": "transmission x sensor QE"})

    @classmethod
    def broadband(cls, wavelength=None) -> FilterSet:
        """A built-in set of four broad overlapping filters ``B``, ``G``, ``R``, ``I``.

        Smooth transmission curves (asymmetric Gaussian bands peaking at 0.9 near 4700,
        5450, 6150 and 6850 Å, with a 1 % out-of-band floor) times a smooth monochrome
        QE peaking at 0.6 near 5800 Å; a model set for simulations, not a measured
        product.

        Notes
        -----
        Filter shape matters once the drift is fitted: for bands whose log-ratios are
        nearly linear in λ (equal-width Gaussians), a drift factor and a wavelength
        shift are almost the same signature and the bound with drift grows several-fold;
        the asymmetry and floor here (like real dye filters) keep them apart.

        Parameters
        ----------
        wavelength : `~astropy.units.Quantity`, optional
            Grid (default 3800-8000 Å every 10 Å).

        Examples
        --------
        >>> from specutils_colorcal.sequential import FilterSet
        >>> FilterSet.broadband()
        <FilterSet 'broadband-bgri', colors=['B', 'G', 'R', 'I'], 3800-8000 Angstrom, 421 samples>
        """
        if wavelength is None:
            lam = np.arange(3800.0, 8000.0 + 1e-9, 10.0)
        else:
            lam = np.asarray(as_quantity(wavelength, u.AA, "wavelength").value, dtype=float)
        qe = model_monochrome_qe(lam)
        bands = {"B": (4700.0, 400.0, 300.0), "G": (5450.0, 300.0, 400.0),
                 "R": (6150.0, 240.0, 700.0), "I": (6850.0, 250.0, 800.0)}
        curves = {}
        for name, (centre, blue, red) in bands.items():
            width = np.where(lam < centre, blue, red)
            curves[name] = (0.01 + 0.89 * np.exp(-0.5 * ((lam - centre) / width) ** 2)) * qe
        return cls(lam * u.AA, curves, name="broadband-bgri",
                   meta={"description": "model B/G/R/I broadband filters x monochrome QE"})


def model_monochrome_qe(wavelength_aa) -> np.ndarray:
    """A smooth model QE of a monochrome sensor: 0.6 at 5800 Å, a Gaussian of 1600 Å sigma.

    The QE behind `FilterSet.broadband` and the parametric filter families of
    `specutils_colorcal.sequential.catalogue` (a model, not a product's datasheet).

    Examples
    --------
    >>> from specutils_colorcal.sequential.filters import model_monochrome_qe
    >>> print(round(float(model_monochrome_qe(5800.0)), 3))
    0.6
    """
    lam = np.asarray(wavelength_aa, dtype=float)
    return 0.6 * np.exp(-0.5 * ((lam - 5800.0) / 1600.0) ** 2)


def _as_table(value, what: str) -> Table:
    if isinstance(value, SensorResponse):
        return value.to_table()
    if isinstance(value, Table):
        return value
    if isinstance(value, (str, os.PathLike)):
        path = Path(value)
        if not path.is_file():
            raise SensorFileError(f"{path}: no such {what} file")
        try:
            check_text_header(path)
            return Table.read(path, format="ascii.ecsv")
        except Exception as exc:  # noqa: BLE001 - any parse failure is a bad file
            raise SensorFileError(f"{path}: not a readable ECSV {what} "
                                  f"({str(exc).splitlines()[0] if str(exc) else exc!r})") from None
    raise TypeError(f"{what} must be an astropy Table, a SensorResponse or a path, "
                    f"got {type(value).__name__}")


def resolve_filters(filters) -> SensorResponse:
    if isinstance(filters, SensorResponse):
        return filters
    if isinstance(filters, (str, os.PathLike)):
        return FilterSet.read(filters)
    raise TypeError(f"filters must be a FilterSet (or SensorResponse) or an ECSV path, "
                    f"got {type(filters).__name__}")
