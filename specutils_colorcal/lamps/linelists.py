"""Arc-lamp line lists: reading, combining, air/vacuum conversion, and the built-in lists.

A line list is an astropy `~astropy.table.Table` (or an ECSV file holding one) with a
``wavelength`` column; `line_list` returns it in **vacuum** wavelengths, sorted. The
medium of the wavelengths given is the list's own ``meta["medium"]`` (``air`` or
``vacuum``); a list that does not state it needs ``medium=`` (``--medium``). A
``medium=`` that contradicts the list's own is an error, not an override (a 1.6 Å
shift at 6000 Å that would otherwise pass unnoticed). A column without a unit is
taken as Å, with a `~specutils_colorcal.exceptions.ColorCalWarning`.

Built-in lists (`available_line_lists`), vacuum wavelengths with relative intensities,
in ``specutils_colorcal/lamps/data/`` (its README and LICENSE give source and licence):

============  =======  ===============  ===================================================
name          lines    range (Å, vac)   source
============  =======  ===============  ===================================================
``neon``      63       4539-9537        PypeIt 2.0.1 ``NeI_lines.dat`` + 15 NIST lines
``mercury``   11       3022-10143       PypeIt ``HgI_lines.dat``
``argon``     155      3950-10884       PypeIt ``ArI_lines.dat``
``krypton``   20       4275-9859        PypeIt ``KrI_lines.dat``
``xenon``     28       4080-10841       PypeIt ``XeI_lines.dat``
``helium``    9        3890-7067        PypeIt ``HeI_lines.dat``
``cadmium``   9        3134-6440        PypeIt ``CdI_lines.dat``
``zinc``      25       3019-7802        PypeIt ``ZnI_lines.dat``
``thar``      6462     3000-10993       PypeIt ``ThAr_lines.dat`` (amplitude >= 100)
``hydrogen``  8        3799-6565        Balmer Hα-H10, computed (see the file's meta)
============  =======  ===============  ===================================================

PypeIt's lists are BSD-3-Clause (Copyright (c) 2018-2023, PypeIt Developers) and keep a
line only when its vacuum wavelength is in the NIST Atomic Spectra Database. Names
combine with ``+`` (``"neon+mercury"``; the ``lamp`` column says which lamp each line
is from); the chemical symbols (``"Ne+Hg"``) are accepted too.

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
from collections.abc import Sequence
from importlib.resources import files
from pathlib import Path

import astropy.units as u
import numpy as np
from astropy.table import Table, vstack

from .._utils.files import check_text_header
from .._utils.warn import warn


__all__ = ["air_to_vacuum", "vacuum_to_air", "line_list", "available_line_lists",
           "line_list_parts"]

_BUILTIN = ("neon", "mercury", "argon", "krypton", "xenon", "helium", "cadmium", "zinc",
            "thar", "hydrogen")
_SYMBOLS = {"ne": "neon", "hg": "mercury", "ar": "argon", "kr": "krypton", "xe": "xenon",
            "he": "helium", "cd": "cadmium", "zn": "zinc", "th-ar": "thar", "h": "hydrogen"}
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
    """Names of the built-in line lists (accepted by `line_list`, combined with ``+``).

    Examples
    --------
    >>> from specutils_colorcal.lamps.linelists import available_line_lists
    >>> available_line_lists()[:3]
    ['neon', 'mercury', 'argon']
    """
    return list(_BUILTIN)


def _builtin_name(text: str) -> str | None:
    key = text.strip().lower()
    key = _SYMBOLS.get(key, key)
    return key if key in _BUILTIN else None


def line_list_parts(source: str | os.PathLike) -> list[str]:
    """The lists a line-list name or path stands for: ``"neon+mercury"`` gives
    ``["neon", "mercury"]``; an existing file is one part even if its name holds ``+``.

    Examples
    --------
    >>> from specutils_colorcal.lamps.linelists import line_list_parts
    >>> line_list_parts("neon+mercury")
    ['neon', 'mercury']
    """
    text = os.fspath(source)
    if os.path.lexists(text) or "+" not in text:
        return [text]
    parts = [p.strip() for p in text.split("+")]
    if any(not p for p in parts):
        raise ValueError(f"line list {text!r}: an empty name between '+' signs; give names "
                         f"such as 'neon+mercury' ({', '.join(_BUILTIN)})")
    return parts


def _read(source) -> tuple[Table, str, str, bool]:
    """(table, label, lamp name, built in) of one list."""
    if isinstance(source, Table):
        name = source.meta.get("name")
        return source, str(name or "line-list table"), str(name or "table"), False
    if not isinstance(source, (str, os.PathLike)):
        raise TypeError(f"line_list takes a Table, a file path or a built-in name "
                        f"({', '.join(_BUILTIN)}), got {type(source).__name__}")
    text = os.fspath(source)
    name = None if os.path.lexists(text) else _builtin_name(text)
    if name is not None:
        path = files("specutils_colorcal.lamps") / "data" / f"{name}.ecsv"
        return Table.read(str(path), format="ascii.ecsv"), name, name, True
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
    return table, str(path), path.stem, False


def _medium(table: Table, label: str, builtin: bool, medium: str | None) -> str:
    """The medium of ``table``'s wavelengths: its own, checked against ``medium``."""
    if medium is not None and not isinstance(medium, str):
        raise TypeError(f"medium must be 'vacuum' or 'air' (a str), got "
                        f"{type(medium).__name__}")
    if medium is not None and medium.lower() not in MEDIA:
        raise ValueError(f"medium must be 'vacuum' or 'air', got {medium!r}")
    stated = table.meta.get("medium")
    if stated is not None:
        stated = str(stated).lower()
        if stated not in MEDIA:
            raise ValueError(f"{label}: meta['medium'] must be 'vacuum' or 'air', got "
                             f"{table.meta['medium']!r}")
    medium = None if medium is None else medium.lower()
    if stated is not None and medium is not None and medium != stated:
        if builtin:
            fix = ("leave medium out (--medium): a built-in list knows its own medium "
                   "and is converted to vacuum as needed")
        else:
            fix = ("correct the list's meta['medium'] if it is wrong, else leave medium "
                   "out (--medium)")
        raise ValueError(f"line list {label!r} has {stated} wavelengths (its meta says "
                         f"medium: {stated}) but medium={medium!r} was given; {fix}")
    if stated is None and medium is None:
        raise ValueError(f"{label}: the list does not say whether its wavelengths are in "
                         "air or vacuum (no meta['medium']); give medium='air' or "
                         "'vacuum' (--medium air|vacuum), or write 'medium: air' (or "
                         "vacuum) in its meta")
    return stated or medium


def _vacuum_table(table: Table, label: str, lamp: str, medium: str) -> Table:
    """A copy of ``table`` with ``wavelength`` in vacuum Å (unsorted)."""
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
    if "lamp" not in out.colnames:
        out["lamp"] = [lamp] * len(out)
    return out


def line_list(source, *, medium: str | None = None) -> Table:
    """A line list as a new Table of **vacuum** wavelengths, sorted.

    Parameters
    ----------
    source : `~astropy.table.Table`, path, str or sequence of them
        A table with a ``wavelength`` column, an ECSV (or other astropy-readable)
        file holding one, a built-in name (`available_line_lists`), or several of
        these: ``"neon+mercury"`` or a list such as ``["neon", table]``.
    medium : {"vacuum", "air"}, optional
        Medium of the wavelengths of a list that does not state it in its
        ``meta["medium"]``. A list that states it (every built-in list: vacuum) must
        agree: a contradiction is an error, not an override.

    Returns
    -------
    `~astropy.table.Table`
        A copy (the inputs are not modified) with ``wavelength`` in vacuum Å, sorted,
        duplicates removed, and a ``lamp`` column naming each line's list (unless the
        list has one); meta ``medium: vacuum``, ``original_medium`` and
        ``source_name`` (with ``parts`` for a combination).

    Raises
    ------
    ValueError
        No ``wavelength`` column, non-positive or non-finite values, an unknown
        medium, a medium that contradicts the list's own, or none at all.
    astropy.units.UnitsError
        A ``wavelength`` unit that is not a spectral length.

    Examples
    --------
    >>> from specutils_colorcal.lamps.linelists import line_list
    >>> neon = line_list("neon")
    >>> neon.meta["original_medium"], len(neon)
    ('vacuum', 63)
    >>> print(neon["wavelength"][22].round(2), neon["ion"][22])  # Ne I 5852.49 (air)
    5854.11 Ne I
    >>> both = line_list("neon+mercury")
    >>> len(both), sorted(set(map(str, both["lamp"])))
    (74, ['mercury', 'neon'])
    """
    if isinstance(source, (str, os.PathLike)):
        sources = line_list_parts(source)
    elif isinstance(source, Sequence):
        sources = list(source)
        if not sources:
            raise ValueError("line_list got an empty sequence; give at least one list")
    else:
        sources = [source]
    parts, info = [], []
    for item in sources:
        table, label, lamp, builtin = _read(item)
        if "wavelength" not in table.colnames:
            raise ValueError(f"{label}: no 'wavelength' column (columns: {table.colnames})")
        part_medium = _medium(table, label, builtin, medium)
        parts.append(_vacuum_table(table, label, lamp, part_medium))
        info.append({"name": label, "medium": part_medium,
                     "source": str(table.meta.get("source", label))})
    if len(parts) == 1:
        out = parts[0]
        out.meta = dict(out.meta)
    else:
        out = vstack(parts, join_type="outer", metadata_conflicts="silent")
        out.meta = {"name": "+".join(i["name"] for i in info), "parts": info}
    out.sort("wavelength", kind="stable")
    _, first = np.unique(np.asarray(out["wavelength"]), return_index=True)
    out = out[np.sort(first)]
    media = {i["medium"] for i in info}
    out.meta.update({"medium": "vacuum",
                     "original_medium": media.pop() if len(media) == 1 else "mixed",
                     "source_name": "+".join(i["name"] for i in info)})
    return out
