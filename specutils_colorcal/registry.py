"""Wavelength calibrators by name: this package's registry.

`get_calibrator` is the documented way to choose a calibrator by name. Any installed
distribution can offer a calibrator by declaring an entry point in this package's group
``specutils_colorcal.calibrators`` (`ENTRY_POINT_GROUP`); this package declares
``color-fraction = specutils_colorcal:ColorFractionCalibrator``. specreduce's arc-lamp
calibrator, `specreduce.wavecal1d.WavelengthCalibration1D`, is always offered under the
name ``arc-lines``, so a pipeline that asks this registry switches method by changing
one name::

    Calibrator = get_calibrator("arc-lines")        # or "color-fraction"

The registry is this package's: specreduce reads no entry-point group for calibrators
(as of specreduce 1.9), so the switch works through `get_calibrator`, not inside
specreduce. Release 0.1 used the group ``specreduce.wavelength_calibrators``
(`LEGACY_ENTRY_POINT_GROUP`), a name in specreduce's namespace; it is still read for
one release, and a plugin found only there is offered with a `DeprecationWarning`
that asks its package to move to `ENTRY_POINT_GROUP`.

Nothing is imported until a calibrator is requested: `available_calibrators` reads only
the entry-point metadata (unless asked to load), and `get_calibrator` imports just the
one requested. A plugin whose metadata is malformed, or that fails to import, gives a
`~specutils_colorcal.exceptions.ColorCalWarning` naming it instead of breaking the
listing.
"""

from __future__ import annotations

from importlib import import_module, metadata
from typing import Any

from ._utils.warn import warn


__all__ = ["ENTRY_POINT_GROUP", "LEGACY_ENTRY_POINT_GROUP", "available_calibrators",
           "get_calibrator"]

#: Entry-point group holding the wavelength calibrators.
ENTRY_POINT_GROUP = "specutils_colorcal.calibrators"
#: The group of release 0.1, in specreduce's namespace: read for one more release.
LEGACY_ENTRY_POINT_GROUP = "specreduce.wavelength_calibrators"
#: This package's distribution (its own entry of the legacy group, left by an install
#: of 0.1, is read without a warning).
_DISTRIBUTION = "specutils-colorcal"

# Always available, whatever is installed: name -> "module:attribute".
_BUILTIN = {"arc-lines": "specreduce.wavecal1d:WavelengthCalibration1D"}


def _entry_points(group: str = ENTRY_POINT_GROUP):
    """The installed entry points of ``group`` (separate so tests can substitute it)."""
    return metadata.entry_points(group=group)


def _distribution(entry_point) -> str:
    dist = getattr(entry_point, "dist", None)
    name = getattr(dist, "name", None) if dist is not None else None
    return "an unknown distribution" if not name else str(name)


def _legacy(found: dict) -> None:
    """Add the plugins of the 0.1 group whose names the new one does not hold, with a
    DeprecationWarning each (none for this package's own entry, which an install of
    0.1 leaves until the package is reinstalled)."""
    try:
        entry_points = list(_entry_points(LEGACY_ENTRY_POINT_GROUP))
    except Exception:  # the legacy group is a courtesy: unreadable metadata is ignored
        return
    for ep in entry_points:
        try:
            target = _target(ep)
        except Exception:
            continue
        if ep.name in found:
            continue
        if _distribution(ep).lower() != _DISTRIBUTION:  # 0.1's own metadata: silent
            warn(f"the wavelength-calibrator plugin {ep.name!r} ({target}, from "
                 f"{_distribution(ep)}) is declared in the entry-point group "
                 f"{LEGACY_ENTRY_POINT_GROUP!r}, which specreduce does not read and which "
                 "this registry reads only until its next release: declare it in "
                 f"{ENTRY_POINT_GROUP!r} instead", DeprecationWarning)
        found[ep.name] = (target, ep)


def _target(entry_point) -> str:
    """``module:attribute`` of an entry point; ValueError if it is malformed."""
    module, attr = entry_point.module, entry_point.attr
    if not module or not attr:
        raise ValueError(f"value {entry_point.value!r} is not of the form 'module:attribute'")
    return f"{module}:{attr}"


def _plugins() -> dict[str, tuple[str, Any]]:
    """name -> (target, entry point or None) for the built-ins and valid plugins."""
    found: dict[str, tuple[str, Any]] = {name: (target, None)
                                         for name, target in _BUILTIN.items()}
    try:
        entry_points = list(_entry_points())
    except Exception as exc:  # broken distribution metadata must not break the listing
        warn(f"could not read the {ENTRY_POINT_GROUP!r} entry points ({exc}); only "
             f"the built-in calibrators {sorted(_BUILTIN)} are offered")
        return found
    for ep in entry_points:
        try:
            target = _target(ep)
        except Exception as exc:
            warn(f"ignoring the wavelength-calibrator plugin {ep.name!r}: {exc}")
            continue
        if ep.name in found:
            if found[ep.name][0] != target:
                warn(f"ignoring the wavelength-calibrator plugin {ep.name!r} -> "
                     f"{target}: the name is already taken by {found[ep.name][0]}")
            continue
        found[ep.name] = (target, ep)
    _legacy(found)
    return found


def _load(name: str, target: str, entry_point) -> Any:
    if entry_point is not None:
        return entry_point.load()
    module, attr = target.split(":")
    obj = import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def available_calibrators(*, load: bool = False) -> dict[str, str]:
    """The wavelength calibrators that can be requested by name.

    Parameters
    ----------
    load : bool, optional
        Import every calibrator to check that it works; those that fail are dropped
        with a `~specutils_colorcal.exceptions.ColorCalWarning`. By default only the
        entry-point metadata is read (nothing is imported).

    Returns
    -------
    dict
        Calibrator name -> ``"module:attribute"`` it loads, sorted by name. Always holds
        ``"arc-lines"`` (specreduce's arc-lamp calibrator).

    Examples
    --------
    >>> from specutils_colorcal.registry import available_calibrators
    >>> available_calibrators()["arc-lines"]
    'specreduce.wavecal1d:WavelengthCalibration1D'
    """
    out = {}
    for name, (target, ep) in sorted(_plugins().items()):
        if load:
            try:
                _load(name, target, ep)
            except Exception as exc:
                warn(f"the wavelength-calibrator plugin {name!r} ({target}) fails to "
                     f"load and is not offered: {type(exc).__name__}: {exc}")
                continue
        out[name] = target
    return out


def get_calibrator(name: str) -> Any:
    """The calibrator class registered under ``name``, imported on this call.

    Parameters
    ----------
    name : str
        A name from `available_calibrators`, e.g. ``"color-fraction"`` or
        ``"arc-lines"``.

    Returns
    -------
    type
        The calibrator class (for example `specreduce.wavecal1d.WavelengthCalibration1D`).

    Raises
    ------
    TypeError
        If ``name`` is not a string.
    ValueError
        If no calibrator has that name, or its plugin fails to import (the message
        gives the reason); the message lists the available names. A broken plugin of
        another name never affects this call.

    Examples
    --------
    >>> from specutils_colorcal.registry import get_calibrator
    >>> get_calibrator("arc-lines")
    <class 'specreduce.wavecal1d.WavelengthCalibration1D'>
    """
    if not isinstance(name, str):
        raise TypeError(f"calibrator name must be a string, got {type(name).__name__}")
    plugins = _plugins()
    if name not in plugins:
        raise ValueError(f"no wavelength calibrator named {name!r}; available: "
                         f"{', '.join(sorted(plugins))}")
    target, ep = plugins[name]
    try:
        return _load(name, target, ep)
    except Exception as exc:
        others = ", ".join(n for n in sorted(plugins) if n != name)
        raise ValueError(f"the wavelength calibrator {name!r} ({target}) cannot be loaded "
                         f"({type(exc).__name__}: {exc}); reinstall the package that "
                         f"provides it, or use one of: {others}") from exc
