"""Small argument checks shared by the public functions (private)."""

from __future__ import annotations

import numbers

import astropy.units as u
import numpy as np

__all__ = ["as_quantity", "as_wavelength_angstrom", "positive_int", "positive_float"]


def as_quantity(value, unit: u.Unit, name: str, *, equivalencies=None) -> u.Quantity:
    """Return ``value`` as a Quantity in ``unit``.

    A bare number raises `TypeError` (units are required at the public boundary);
    an incompatible unit raises `astropy.units.UnitsError` naming both units.
    """
    if not isinstance(value, u.Quantity) and getattr(value, "unit", None) is not None \
            and hasattr(value, "quantity"):
        value = value.quantity  # a table Column with a unit carries one
    if not isinstance(value, u.Quantity):
        shown = repr(value)
        shown = shown if len(shown) <= 80 else shown[:77] + "..."
        raise TypeError(
            f"{name} must be an astropy Quantity with a unit convertible to {unit}, "
            f"got {type(value).__name__} {shown}; e.g. {name}=... * u.{unit}"
        )
    try:
        return value.to(unit, equivalencies=equivalencies or [])
    except u.UnitConversionError as exc:
        raise u.UnitsError(
            f"{name} has unit {value.unit!s}, which cannot be converted to {unit!s}"
        ) from exc


def as_wavelength_angstrom(value, name: str) -> np.ndarray:
    """A spectral length Quantity as a float array in Å (raises like `as_quantity`)."""
    return np.asarray(as_quantity(value, u.AA, name).value, dtype=float)


def positive_int(value, name: str, *, minimum: int = 1) -> int:
    """Return ``value`` as an int >= ``minimum``, else raise a clear error."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__} {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def positive_float(value, name: str, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a finite float > 0 (or >= 0), else raise a clear error."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__} {value!r}")
    value = float(value)
    if not np.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {bound}, got {value}")
    return value
