"""The checks of a solution file without a content digest (older versions, other writers).

A file the package writes carries a digest of its bytes
(`~specutils_colorcal.solution.digest`); one without it can only be checked for
consistency: `check_semantics` refuses, naming the field, a model whose coefficients are
not finite or whose ``domain`` is not the recorded pixel range ``0 .. n_pixels - 1``, a
``wcs`` whose bounding box or wavelengths disagree with ``model`` and ``n_pixels``,
non-finite or negative uncertainties, a ``quality`` with a non-integer ``dof`` or a
non-finite number, and per-pixel arrays of another length than ``n_pixels``.
"""

from __future__ import annotations

import numbers

import astropy.units as u
import numpy as np
from astropy.modeling import Model

from ..exceptions import SolutionFileError

__all__ = ["check_semantics", "DOMAIN_TOLERANCE", "WCS_TOLERANCE"]

#: How far (pixels) a model's domain may lie from the recorded ``0 .. n_pixels - 1``.
DOMAIN_TOLERANCE = 0.5
#: Largest difference (Å) between ``model`` and the ``wcs`` of one file.
WCS_TOLERANCE = 1e-6
#: ``quality`` keys that are counts.
_COUNTS = ("dof", "iterations")


def _refuse(path, field: str, why: str) -> SolutionFileError:
    return SolutionFileError(f"{path}: {field} {why}; the file is damaged or was edited "
                             "(it has no content digest to tell): write it again")


def _leaves(model: Model):
    if hasattr(model, "traverse_postorder"):
        return [m for m in model.traverse_postorder() if not hasattr(m, "op")
                or m.op is None]
    return [model]


def _check_model(path, model, n: int, field: str) -> None:
    if not isinstance(model, Model):
        raise _refuse(path, field, f"is a {type(model).__name__}, not an astropy model")
    params = np.asarray(model.parameters, dtype=float)
    if not np.all(np.isfinite(params)):
        raise _refuse(path, f"{field} coefficients", "are not all finite")
    for leaf in _leaves(model):
        domain, window = getattr(leaf, "domain", None), getattr(leaf, "window", None)
        if domain is None:
            continue
        domain = np.asarray(domain, dtype=float)
        window = None if window is None else np.asarray(window, dtype=float)
        if domain.shape != (2,) or not np.all(np.isfinite(domain)) or domain[1] <= domain[0]:
            raise _refuse(path, f"{field}.domain", f"= {domain.tolist()} is not an "
                          "increasing pair of finite numbers")
        if window is not None and window.shape == (2,) and np.array_equal(domain, window):
            continue  # no mapping: a power series in the pixel itself
        if window is not None and not np.array_equal(window, [-1.0, 1.0]):
            raise _refuse(path, f"{field}.window", f"= {window.tolist()} is not the "
                          "[-1, 1] the package fits in")
        if np.max(np.abs(domain - [0.0, n - 1.0])) > DOMAIN_TOLERANCE:
            raise _refuse(path, f"{field}.domain", f"= {domain.tolist()} is not the "
                          f"recorded pixel range [0, {n - 1}] (n_pixels = {n})")


def _check_wcs(path, wcs, model, n: int) -> None:
    transform = getattr(wcs, "forward_transform", None)
    if not isinstance(transform, Model):
        raise _refuse(path, "wcs", f"is a {type(wcs).__name__}, not a gwcs with a transform")
    try:
        box = tuple(float(v) for v in np.ravel(transform.bounding_box.bounding_box()))
    except (NotImplementedError, AttributeError, TypeError, ValueError):
        box = None
    if box is None or not np.allclose(box, (-0.5, n - 0.5), rtol=0, atol=1e-9):
        raise _refuse(path, "wcs bounding box", f"{box} is not the pixel range "
                      f"(-0.5, {n - 0.5}) of n_pixels = {n}")
    x = np.arange(n, dtype=float)
    with np.errstate(all="ignore"):
        lam_wcs = np.asarray(transform(x, with_bounding_box=False), dtype=float)
        lam = np.asarray(model(x), dtype=float)
    scale = WCS_TOLERANCE + 1e-12 * np.max(np.abs(lam), initial=0.0)
    if lam_wcs.shape != lam.shape or not np.all(np.abs(lam_wcs - lam) <= scale):
        raise _refuse(path, "model", "and wcs give different wavelengths")


def _finite(path, field: str, value, *, n: int | None = None, nan: bool = False,
            unit=None) -> None:
    if value is None:
        return
    try:
        arr = (u.Quantity(value).to_value(unit) if unit is not None
               else np.asarray(value, dtype=float))
    except (TypeError, ValueError, u.UnitsError) as exc:
        raise _refuse(path, field, f"is not a number{'' if unit is None else ' in ' + str(unit)}"
                      f" ({exc})") from None
    if n is not None and np.shape(arr) != (n,):
        raise _refuse(path, field, f"has shape {np.shape(arr)}, not ({n},) for n_pixels = {n}")
    bad = np.isinf(arr) if nan else ~np.isfinite(arr)
    if np.any(bad):
        raise _refuse(path, field, "holds " + ("infinite" if nan else "non-finite")
                      + " values")
    if unit is not None and field != "spectrum_flux" and np.any(arr < 0):
        raise _refuse(path, field, "holds negative values")


def _check_quality(path, quality) -> None:
    if quality is None:
        return
    if not isinstance(quality, dict):
        raise _refuse(path, "quality", f"is a {type(quality).__name__}, not a mapping")
    for key, value in quality.items():
        field = f"quality[{key!r}]"
        if key in _COUNTS:
            if isinstance(value, (bool, np.bool_)) or not isinstance(
                    value, (numbers.Integral, np.integer)) or value < 0:
                raise _refuse(path, field, f"= {value!r} is not a count (an integer >= 0)")
        elif isinstance(value, (numbers.Real, np.floating)) and not isinstance(
                value, (bool, np.bool_)):
            if not np.isfinite(value):
                raise _refuse(path, field, f"= {value!r} is not finite")
            if key == "reduced_chi2" and value < 0:
                raise _refuse(path, field, f"= {value!r} is negative")


def check_semantics(path, tree: dict) -> None:
    """Refuse (`SolutionFileError`, naming the field) a solution tree without a digest
    whose parts disagree with one another or hold impossible values.

    ``n_pixels`` and ``covariance`` are checked before
    (`~specutils_colorcal.solution.integrity.check_solution_tree`).

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.modeling import models
    >>> from specutils_colorcal.solution.semantic import check_semantics
    >>> model = models.Chebyshev1D(1, c0=5000.0, c1=100.0, domain=(0, 199))
    >>> check_semantics("a.asdf", {"model": model, "n_pixels": 1000})
    Traceback (most recent call last):
    ...
    specutils_colorcal.exceptions.SolutionFileError: a.asdf: model.domain = [0.0, 199.0] \
is not the recorded pixel range [0, 999] (n_pixels = 1000); the file is damaged or was \
edited (it has no content digest to tell): write it again
    >>> check_semantics("a.asdf", {"model": model, "n_pixels": 200})
    """
    n = int(tree["n_pixels"])
    model = tree.get("model")
    _check_model(path, model, n, "model")
    if tree.get("reference_model") is not None:
        reference = tree["reference_model"]
        if not isinstance(reference, Model) or not np.all(np.isfinite(reference.parameters)):
            raise _refuse(path, "reference_model", "is not a model with finite coefficients")
    if tree.get("wcs") is not None:
        _check_wcs(path, tree["wcs"], model, n)
    _finite(path, "wavelength_uncertainty", tree.get("wavelength_uncertainty"), n=n,
            unit=u.AA)
    for key in ("rv_precision", "rv_accuracy"):
        _finite(path, key, tree.get(key), unit=u.m / u.s)
    _finite(path, "systematic_covariance", tree.get("systematic_covariance"))
    flux, sigma = tree.get("spectrum_flux"), tree.get("spectrum_uncertainty")
    for key, value in (("spectrum_flux", flux), ("spectrum_uncertainty", sigma)):
        if value is not None:
            _finite(path, key, getattr(value, "value", value), n=n, nan=True)
    _check_quality(path, tree.get("quality"))
    for key in ("drift", "nuisances"):
        pairs = tree.get(key)
        if pairs is not None and not isinstance(pairs, dict):
            raise _refuse(path, key, f"is a {type(pairs).__name__}, not a mapping")
        for label, pair in (pairs or {}).items():
            _finite(path, f"{key}[{label!r}]", pair)
