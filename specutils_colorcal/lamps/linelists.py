"""Arc-lamp line lists: reading, air/vacuum conversion, and the built-in lists.

A line list is an astropy `~astropy.table.Table` (or an ECSV file holding one) with a
``wavelength`` column. Wavelengths are taken as **vacuum** unless the table's meta
says ``medium: air`` or the caller passes ``medium="air"``; air wavelengths are
converted to vacuum with `air_to_vacuum`. A column without a unit is taken as Å,
with a `~specutils_colorcal.exceptions.ColorCalWarning`.

Built-in lists (`available_line_lists`):

``neon``
    51 bright Ne I lines between 4537 and 7439 Å, observed **air** wavelengths from
    the NIST Atomic Spectra Database (public-domain physical data); the file
    ``specutils_colorcal/data/neon.ecsv`` records the source and licence in its meta.

Air/vacuum conversion
---------------------
specutils' `specutils.utils.wcs_utils.vac_to_air` and
`~specutils.utils.wcs_utils.air_to_vac`, with the refractive index of standard dry
air of Morton (2000, ApJS 130, 403, his Eq. 8; the IAU standard, from Edlén 1953 and
Birch & Downs 1994)::

    n(σ) - 1 = 8.34254e-5 + 2.406147e-2 / (130 - σ²) + 1.5998e-4 / (38.9 - σ²)

with σ = 10⁴ / λ_vac (λ in Å, σ in µm⁻¹); ``λ_air = λ_vac / n``. The inverse,
`air_to_vacuum`, is N. Piskunov's inverted fit of the same formula (VALD3; specutils'
``scheme="Piskunov"``): a round trip returns the wavelength to better than 1e-8 Å
over 2000-25000 Å. Below 2000 Å wavelengths are vacuum by convention and returned
unchanged.
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path

import astropy.units as u
import numpy as np
from astropy.table import Table

from .._utils.files import check_text_header
from .._utils.warn import warn


__all__ = ["air_to_vacuum", "vacuum_to_air", "line_list", "available_line_lists"]

_BUILTIN = ("neon",)
MEDIA = ("vacuum", "air")
#: Below this (Å) wavelengths are vacuum by convention (and Morton's formula not valid).
_UV_LIMIT = 2000.0


def _angstrom(wavelength, name):
    if not isinstance(wavelength, u.Quantity):
        raise TypeError(f"{name} must be a Quantity with a length unit, got "
                        f"{type(wavelength).__name__}")
    return np.asarray(wavelength.to_value(u.AA, equivalencies=u.spectral()), dtype=float)


def vacuum_to_air(wavelength: u.Quantity) -> u.Quantity:
    """Air wavelength of vacuum ``wavelength`` (Morton 2000 standard air).

    specutils' `~specutils.utils.wcs_utils.vac_to_air` with ``method="Morton2000"``.
    Valid above 2000 Å; shorter wavelengths are returned unchanged (they are quoted in
    vacuum by convention).

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.lamps.linelists import vacuum_to_air
    >>> print(vacuum_to_air(6564.614 * u.AA).round(3))
    6562.801 Angstrom
    """
    from specutils.utils.wcs_utils import vac_to_air

    lam = _angstrom(wavelength, "wavelength")
    air = vac_to_air(np.maximum(lam, _UV_LIMIT) * u.AA, method="Morton2000").to_value(u.AA)
    return np.where(lam > _UV_LIMIT, air, lam) * u.AA


def air_to_vacuum(wavelength: u.Quantity) -> u.Quantity:
    """Vacuum wavelength of air ``wavelength`` (inverse of `vacuum_to_air`).

    specutils' `~specutils.utils.wcs_utils.air_to_vac` with ``scheme="Piskunov"``, the
    inversion of Morton's formula; wavelengths up to 2000 Å are returned unchanged.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.lamps.linelists import air_to_vacuum, vacuum_to_air
    >>> print(air_to_vacuum(6562.801 * u.AA).round(3))
    6564.614 Angstrom
    >>> lam = [4000.0, 5500.0, 7500.0] * u.AA
    >>> bool(abs(vacuum_to_air(air_to_vacuum(lam)) - lam).max() < 1e-8 * u.AA)
    True
    """
    from specutils.utils.wcs_utils import air_to_vac

    lam = _angstrom(wavelength, "wavelength")
    vac = air_to_vac(np.maximum(lam, _UV_LIMIT) * u.AA, scheme="Piskunov").to_value(u.AA)
    return np.where(lam > _UV_LIMIT, vac, lam) * u.AA


def available_line_lists() -> list[str]:
    """Names of the built-in line lists (accepted by `line_list`)."""
    return list(_BUILTIN)


def _read(source) -> tuple[Table, str]:
    if isinstance(source, Table):
        return source, source.meta.get("name", "line list")
    if isinstance(source, (str, os.PathLike)):
        text = os.fspath(source)
        if text.lower() in _BUILTIN:
            path = files("specutils_colorcal") / "data" / f"{text.lower()}.ecsv"
            return Table.read(str(path), format="ascii.ecsv"), text.lower()
        path = Path(text)
        if not path.is_file():
            raise FileNotFoundError(f"line list {text!r}: no such file and not a built-in "
                                    f"list ({', '.join(_BUILTIN)})")
        try:
            check_text_header(path)
            fmt = "ascii.ecsv" if path.suffix.lower() == ".ecsv" else None
            table = Table.read(path, format=fmt) if fmt else Table.read(path)
        except Exception as exc:  # noqa: BLE001 - any parse failure is a bad file
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ValueError(f"{path}: not a readable line-list table ({reason})") from None
        return table, str(path)
    raise TypeError(f"line_list takes a Table, a file path or a built-in name "
                    f"({', '.join(_BUILTIN)}), got {type(source).__name__}")


def line_list(source, *, medium: str | None = None) -> Table:
    """A line list as a new Table of **vacuum** wavelengths, sorted.

    Parameters
    ----------
    source : `~astropy.table.Table`, path or str
        A table with a ``wavelength`` column, an ECSV (or other astropy-readable)
        file holding one, or a built-in name (`available_line_lists`).
    medium : {"vacuum", "air"}, optional
        Medium of the wavelengths given; default the table's ``meta["medium"]``,
        else vacuum.

    Returns
    -------
    `~astropy.table.Table`
        A copy (the input is not modified) with ``wavelength`` in vacuum Å, sorted,
        duplicates removed; meta ``medium: vacuum``, ``original_medium`` and ``source``.

    Raises
    ------
    ValueError
        No ``wavelength`` column, non-positive or non-finite values, an unknown medium.
    astropy.units.UnitsError
        A ``wavelength`` unit that is not a spectral length.

    Examples
    --------
    >>> from specutils_colorcal.lamps.linelists import line_list
    >>> neon = line_list("neon")
    >>> neon.meta["original_medium"], neon.meta["medium"], len(neon)
    ('air', 'vacuum', 51)
    >>> print(neon["wavelength"][25].round(2))  # Ne I 5852.49 (air)
    5854.11
    """
    table, label = _read(source)
    if "wavelength" not in table.colnames:
        raise ValueError(f"{label}: no 'wavelength' column (columns: {table.colnames})")
    if medium is None:
        medium = str(table.meta.get("medium", "vacuum")).lower()
    if medium not in MEDIA:
        raise ValueError(f"{label}: medium must be 'vacuum' or 'air', got {medium!r}")
    col = table["wavelength"]
    if col.unit is None:
        warn(f"{label}: the 'wavelength' column has no unit; taking Angstrom")
        lam = np.asarray(col, dtype=float) * u.AA
    else:
        try:
            lam = u.Quantity(col).to(u.AA, equivalencies=u.spectral())
        except u.UnitConversionError:
            raise u.UnitsError(f"{label}: wavelength unit {col.unit} is not a spectral "
                               "length (use Angstrom or nm)") from None
    values = np.asarray(lam.value, dtype=float)
    if values.size == 0:
        raise ValueError(f"{label}: the line list is empty")
    if not np.all(np.isfinite(values)) or np.any(values <= 0):
        raise ValueError(f"{label}: wavelengths must be finite and positive")
    if medium == "air":
        lam = air_to_vacuum(lam)
    out = Table(table, copy=True)
    out["wavelength"] = lam.to(u.AA)
    out.sort("wavelength")
    _, first = np.unique(np.asarray(out["wavelength"]), return_index=True)
    out = out[np.sort(first)]
    out.meta = dict(table.meta)
    out.meta.update({"medium": "vacuum", "original_medium": medium, "source_name": label})
    return out
