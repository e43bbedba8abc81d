"""Built-in sensor responses, by name: the tables behind `SensorResponse.builtin`.

This module only provides the tables (`entry`); `~specutils_colorcal.sensor.response.
SensorResponse.builtin` builds the response from them.

``kai11002-like``
    An approximate parametric model of the ON Semiconductor (Kodak) KAI-11002 colour
    CCD's red, green and blue QE curves (pixel plus filter), sampled every 5 nm from
    350 to 1000 nm. It is **an approximation, not the datasheet**: the manufacturer's
    tables are not available offline, so the peaks (blue ~0.33 near 460 nm, green
    ~0.37 near 535 nm, red ~0.30 near 615 nm), widths and the filters' near-infrared
    leak were modelled to resemble the published curves. It reproduces the relations
    of the paper (the error budget, its scaling with signal) but not its exact figures.
``nikon-d5100``, ``sigma-sd-merrill``
    Measured camera sensitivities (NPL) from the colour-science package
    (``MSDS_CAMERA_SENSITIVITIES``), available when ``colour-science`` is installed
    (extra ``colour``). Each curve is normalised to its own peak there, so these are
    relative responses; colour fractions from them are what a calibration of that
    camera would use after characterisation. The Sigma SD Merrill is a three-layer
    (Foveon) sensor: its three curves are the layers under every pixel.
the 51 measured cameras (``canon-eos-5d-mark-iii``, ``sony-ilce-7m3``, ...)
    Relative raw R, G, B sensitivities, 380-780 nm every 5 nm, shipped in the package
    (`specutils_colorcal.sensor.cameras`: the Academy Software Foundation's
    rawtoaces-data, Apache-2.0). Their meta holds the provenance of each file.

Tables are built only when a name is asked for: `names` and `summary` read no table
(the command line's start-up and ``colorcal sensors list`` stay fast).
"""

from __future__ import annotations

import dataclasses
import difflib

import numpy as np

from ..exceptions import SensorFileError
from .cameras import camera_header, camera_names, camera_table

__all__ = ["names", "entry", "summary", "unknown_message", "LibraryEntry"]


@dataclasses.dataclass(frozen=True)
class LibraryEntry:
    """The table of one built-in sensor: wavelengths, QE per colour, provenance."""

    name: str
    wavelength: object
    qe: dict
    meta: dict


_COLOUR_SCIENCE = {"nikon-d5100": "Nikon 5100 (NPL)", "sigma-sd-merrill": "Sigma SDMerill (NPL)"}
_KAI_DESCRIPTION = "approximate parametric model of the KAI-11002 colour CCD (not the datasheet)"
_COLOUR_SCIENCE_SUMMARY = {
    "nikon-d5100": ("Nikon", "D5100", "measured relative R, G, B sensitivities (NPL)"),
    "sigma-sd-merrill": ("Sigma", "SD Merrill",
                         "measured relative sensitivities of the three Foveon layers (NPL)"),
}


def _band(lam_nm, peak, centre, width_blue, width_red, floor):
    """An asymmetric Gaussian band with a floor, in QE units."""
    width = np.where(lam_nm < centre, width_blue, width_red)
    return floor + (peak - floor) * np.exp(-0.5 * ((lam_nm - centre) / width) ** 2)


def _silicon_cutoff(lam_nm):
    """The fall of silicon QE beyond ~700 nm (interline CCD)."""
    return 1.0 / (1.0 + np.exp((lam_nm - 820.0) / 60.0))


def _kai11002_like() -> LibraryEntry:
    """The ``kai11002-like`` table (see the module docstring: an approximation)."""
    import astropy.units as u

    lam = np.arange(350.0, 1000.0 + 1e-9, 5.0)
    cut = _silicon_cutoff(lam)
    # The dye filters of green and blue transmit again in the near infrared.
    leak = 0.12 / (1.0 + np.exp(-(lam - 720.0) / 25.0)) * cut
    qe = {
        "R": _band(lam, 0.30, 615.0, 24.0, 90.0, 0.004) * cut,
        "G": _band(lam, 0.37, 535.0, 32.0, 45.0, 0.006) + leak,
        "B": _band(lam, 0.33, 460.0, 45.0, 32.0, 0.005) + leak,
    }
    return LibraryEntry("kai11002-like", lam * u.nm, qe,
                        {"description": _KAI_DESCRIPTION,
                         "source": "specutils-colorcal's own model (sensor.library)"})


def _colour_science(name: str) -> LibraryEntry:
    import astropy.units as u

    # colour-science switches numpy to its legacy print format on import; keep the
    # user's (and our doctests') print options as they were.
    printoptions = np.get_printoptions()
    try:
        from colour import MSDS_CAMERA_SENSITIVITIES
    except ImportError:
        raise SensorFileError(
            f"built-in sensor {name!r} needs colour-science: "
            "pip install 'specutils-colorcal[colour]'"
        ) from None
    finally:
        np.set_printoptions(**printoptions)
    msds = MSDS_CAMERA_SENSITIVITIES[_COLOUR_SCIENCE[name]]
    values = np.asarray(msds.values, dtype=float)
    labels = [str(label).lower() for label in msds.labels]
    letters = {"red": "R", "green": "G", "blue": "B"}
    qe = {letters[label]: np.clip(values[:, i], 0.0, None) for i, label in enumerate(labels)}
    qe = {c: qe[c] for c in ("R", "G", "B")}
    lam = np.asarray(msds.wavelengths, dtype=float)
    # Keep the longest contiguous range where the camera detects light at all.
    lit = np.concatenate([[0], (np.sum(list(qe.values()), axis=0) > 0).astype(int), [0]])
    edges = np.flatnonzero(np.diff(lit))
    starts, stops = edges[::2], edges[1::2]
    longest = int(np.argmax(stops - starts))
    keep = slice(starts[longest], stops[longest])
    qe = {c: v[keep] for c, v in qe.items()}
    manufacturer, model, description = _COLOUR_SCIENCE_SUMMARY[name]
    return LibraryEntry(name, lam[keep] * u.nm, qe,
                        {"source": f"colour-science MSDS_CAMERA_SENSITIVITIES"
                         f"['{_COLOUR_SCIENCE[name]}']", "manufacturer": manufacturer,
                         "model": model, "description": description,
                         "licence": "BSD-3-Clause (colour-science)", "units": "relative",
                         **({"layout": "stacked"} if name == "sigma-sd-merrill" else {})})


def names() -> list[str]:
    """All built-in names: the model, the two colour-science cameras (they need that
    package to load), then the 51 shipped cameras in alphabetical order."""
    return ["kai11002-like", *_COLOUR_SCIENCE, *camera_names()]


def summary(name: str) -> dict[str, str]:
    """What ``colorcal sensors list`` shows of ``name``, without reading its table.

    Keys ``name``, ``manufacturer``, ``model``, ``kind`` (``model`` or ``measured``),
    ``source`` and ``laboratory``.
    """
    if name == "kai11002-like":
        return {"name": name, "manufacturer": "ON Semiconductor (Kodak)",
                "model": "KAI-11002 (approximate model)", "kind": "model",
                "source": "specutils-colorcal", "laboratory": "-"}
    if name in _COLOUR_SCIENCE:
        manufacturer, model, _ = _COLOUR_SCIENCE_SUMMARY[name]
        return {"name": name, "manufacturer": manufacturer, "model": model,
                "kind": "measured", "source": "colour-science (extra 'colour')",
                "laboratory": "NPL"}
    if name not in camera_names():
        raise SensorFileError(unknown_message(name))
    header = camera_header(name)
    lab = header.get("laboratory", "None")
    if lab in ("", "None"):
        lab = header.get("document_creator", "-")
    return {"name": name, "manufacturer": header.get("manufacturer", ""),
            "model": header.get("model", ""), "kind": "measured",
            "source": "rawtoaces-data (Apache-2.0)", "laboratory": lab}


def entry(name: str) -> LibraryEntry:
    """The table of the built-in sensor ``name``."""
    if name == "kai11002-like":
        return _kai11002_like()
    if name in _COLOUR_SCIENCE:
        return _colour_science(name)
    if name in camera_names():
        import astropy.units as u

        lam, qe, meta = camera_table(name)
        return LibraryEntry(name, lam * u.nm, qe, meta)
    raise SensorFileError(unknown_message(name))


def unknown_message(name: str) -> str:
    """The error text for a name that is not built in (with the nearest names)."""
    close = difflib.get_close_matches(str(name).lower(), names(), n=3, cutoff=0.6)
    hint = f"did you mean {', '.join(map(repr, close))}? " if close else ""
    return (f"unknown built-in sensor {name!r}; {hint}'colorcal sensors list' (or "
            f"SensorResponse.builtin_names()) lists all {len(names())}")
