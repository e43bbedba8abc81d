"""Checks and comparisons of a solution's parts (its model, samples, drift, meta)."""

from __future__ import annotations

import copy
import numbers
import os
from typing import Any

import astropy.units as u
import numpy as np
from astropy.modeling import Model
from astropy.modeling.spline import Spline1D
from astropy.table import Table

from ..fit.models import design_matrix

__all__ = ["plain", "check_meta", "RESERVED_META_KEYS", "as_pixels", "check_model",
           "check_samples", "check_drift",
           "models_equal", "values_equal", "tables_equal", "reference_wavelengths",
           "SAMPLE_COLUMNS", "SHARE_COLUMNS"]

SAMPLE_COLUMNS = ("x", "colors", "wavelength_estimate", "wavelength_estimate_err",
                  "fraction_observed", "fraction_model", "normalized_residual")
#: Optional columns: every sample's share of its column, shape (rows, K).
SHARE_COLUMNS = ("fractions_observed", "fractions_model")
#: Keys of a solution file's ``meta`` that the file itself fills (its layout).
RESERVED_META_KEYS = ("format", "format_version")


def plain(value: Any, what: str) -> Any:
    """``value`` with numpy scalars, paths and tuples made plain (ASDF-friendly)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (numbers.Integral, np.integer)):
        return int(value)
    if isinstance(value, (numbers.Real, np.floating)):
        return float(value)
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if isinstance(value, dict):
        return {str(k): plain(v, f"{what}[{k!r}]") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(plain(v, what) for v in value)
    if isinstance(value, np.ndarray):
        return value.copy()
    return copy.deepcopy(value)


def check_meta(meta: dict, what: str = "meta") -> None:
    """Refuse a solution ``meta`` with a key that is not a string, at any depth
    (`TypeError`), or with a key of `RESERVED_META_KEYS` (`ValueError`)."""
    def keys(value, where):
        if isinstance(value, dict):
            for key, item in value.items():
                if not isinstance(key, str):
                    raise TypeError(f"{where} has the key {key!r} ({type(key).__name__}); "
                                    "a solution file keeps string keys only: use "
                                    f"{str(key)!r}")
                keys(item, f"{where}[{key!r}]")
        elif isinstance(value, (list, tuple)):
            for item in value:
                keys(item, where)

    keys(meta, what)
    reserved = [key for key in RESERVED_META_KEYS if key in meta]
    if reserved:
        raise ValueError(f"{what}[{reserved[0]!r}] is reserved: the solution file writes "
                         "its layout there; keep the value under another key")


def as_pixels(x) -> tuple[np.ndarray, bool]:
    if isinstance(x, u.Quantity):
        try:
            x = x.to_value(u.pix)
        except u.UnitConversionError as exc:
            raise u.UnitsError(f"pixel positions must be in pix or unitless, got {x.unit}") from exc
    arr = np.asarray(x, dtype=float)
    return np.atleast_1d(arr), arr.ndim == 0


def check_model(model, what: str, *, supported: bool = True) -> Model:
    if not isinstance(model, Model):
        raise TypeError(f"{what} must be an astropy model, got {type(model).__name__}")
    if model.n_inputs != 1 or model.n_outputs != 1:
        raise ValueError(f"{what} must map one pixel coordinate to one wavelength")
    if supported:
        design_matrix(model, [0.0])  # raises TypeError for unsupported model classes
    value = model(0.0)
    if isinstance(value, u.Quantity):
        raise TypeError(f"{what} must work in plain floats (pixel -> Angstrom), "
                        "without units inside")
    return model.copy()


def check_samples(samples) -> Table | None:
    if samples is None:
        return None
    if not isinstance(samples, Table):
        raise TypeError(f"samples must be an astropy Table or None, got "
                        f"{type(samples).__name__}")
    missing = [c for c in SAMPLE_COLUMNS if c not in samples.colnames]
    if missing:
        raise ValueError(f"samples lacks the columns {missing}; it needs {SAMPLE_COLUMNS}")
    for name in ("wavelength_estimate", "wavelength_estimate_err"):
        col = samples[name]
        unit = getattr(col, "unit", None)
        if unit is None or not u.Unit(unit).is_equivalent(u.AA, u.spectral()):
            raise u.UnitsError(f"samples column {name!r} must have a spectral length "
                               f"unit (convertible to {u.AA}), got {unit}")
    shapes = [np.shape(samples[name]) for name in SHARE_COLUMNS if name in samples.colnames]
    if shapes and (len(shapes) != 2 or shapes[0] != shapes[1] or len(shapes[0]) != 2):
        raise ValueError(f"samples columns {SHARE_COLUMNS} must come together, each of "
                         f"shape (rows, samples per column), got shapes {shapes}")
    return samples.copy(copy_data=True)


def models_equal(a: Model | None, b: Model | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    if type(a) is not type(b):
        return False
    if isinstance(a, Spline1D):
        return (a.degree == b.degree and np.array_equal(a.t, b.t)
                and np.array_equal(a.c, b.c))
    same = np.array_equal(a.parameters, b.parameters)
    for attr in ("domain", "window"):
        if hasattr(a, attr):
            same = same and tuple(getattr(a, attr) or ()) == tuple(getattr(b, attr) or ())
    return bool(same)


def values_equal(a: Any, b: Any) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(values_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(values_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, (np.ndarray, u.Quantity)) or isinstance(b, (np.ndarray, u.Quantity)):
        try:
            return bool(np.all(a == b)) and np.shape(a) == np.shape(b)
        except (TypeError, ValueError, u.UnitsError):
            return False
    return bool(a == b)


def tables_equal(a: Table | None, b: Table | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    if a.colnames != b.colnames or len(a) != len(b):
        return False
    for name in a.colnames:
        ca, cb = a[name], b[name]
        if getattr(ca, "unit", None) != getattr(cb, "unit", None):
            return False
        if not np.array_equal(np.asarray(ca), np.asarray(cb)):
            return False
    return True


def check_drift(drift) -> dict | None:
    if drift is None:
        return None
    if not isinstance(drift, dict):
        raise TypeError(f"drift must be a dict or None, got {type(drift).__name__}")
    out = {}
    for name, value in drift.items():
        try:
            factor, sigma = value
            out[str(name)] = (float(factor), float(sigma))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"drift[{name!r}] must be a (factor, sigma) pair of numbers, "
                             f"got {value!r}") from exc
    return out


def reference_wavelengths(reference, x) -> np.ndarray:
    """Wavelengths (Å) of a reference at pixels ``x``: a solution, a model or a Quantity.

    The solution case is anything with a ``wavelength(x)`` method.
    """
    if hasattr(reference, "wavelength") and callable(reference.wavelength) \
            and not isinstance(reference, Model):
        return reference.wavelength(x).to_value(u.AA)
    if isinstance(reference, Model):
        lam_ref = reference(x)
        if isinstance(lam_ref, u.Quantity):
            lam_ref = lam_ref.to_value(u.AA, equivalencies=u.spectral())
        return np.asarray(lam_ref, dtype=float)
    if isinstance(reference, u.Quantity):
        try:
            lam_ref = reference.to_value(u.AA, equivalencies=u.spectral())
        except u.UnitConversionError as exc:
            raise u.UnitsError(f"reference wavelengths must be a spectral length, got "
                               f"{reference.unit} (not convertible to {u.AA})") from exc
        lam_ref = np.broadcast_to(np.asarray(lam_ref, dtype=float), x.shape) \
            if np.ndim(lam_ref) == 0 else np.asarray(lam_ref, dtype=float)
        if lam_ref.shape != x.shape:
            raise ValueError(f"reference has {lam_ref.size} wavelengths, the solution "
                             f"{x.size} pixels")
        return lam_ref
    raise TypeError("reference must be an astropy model, a wavelength Quantity or a "
                    f"ColorWavelengthSolution, got {type(reference).__name__}")
