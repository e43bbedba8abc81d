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
    camera would use after characterisation.
"""

from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np

from ..exceptions import SensorFileError

__all__ = ["names", "entry", "LibraryEntry"]


@dataclasses.dataclass(frozen=True)
class LibraryEntry:
    """The table of one built-in sensor: wavelengths, QE per colour, provenance."""

    name: str
    wavelength: u.Quantity
    qe: dict
    meta: dict


_COLOUR_SCIENCE = {"nikon-d5100": "Nikon 5100 (NPL)", "sigma-sd-merrill": "Sigma SDMerill (NPL)"}


def _band(lam_nm, peak, centre, width_blue, width_red, floor):
    """An asymmetric Gaussian band with a floor, in QE units."""
    width = np.where(lam_nm < centre, width_blue, width_red)
    return floor + (peak - floor) * np.exp(-0.5 * ((lam_nm - centre) / width) ** 2)


def _silicon_cutoff(lam_nm):
    """The fall of silicon QE beyond ~700 nm (interline CCD)."""
    return 1.0 / (1.0 + np.exp((lam_nm - 820.0) / 60.0))


def _kai11002_like() -> LibraryEntry:
    """The ``kai11002-like`` table (see the module docstring: an approximation)."""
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
                        {"description": "approximate parametric model of the "
                         "KAI-11002 colour CCD (not the datasheet)"})


def _colour_science(name: str) -> LibraryEntry:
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
    return LibraryEntry(name, lam[keep] * u.nm, qe,
                        {"source": f"colour-science MSDS_CAMERA_SENSITIVITIES"
                         f"['{_COLOUR_SCIENCE[name]}']"})


def names() -> list[str]:
    """All built-in names (the colour-science ones need that package to load)."""
    return ["kai11002-like", *_COLOUR_SCIENCE]


def entry(name: str) -> LibraryEntry:
    """The table of the built-in sensor ``name``."""
    if name == "kai11002-like":
        return _kai11002_like()
    if name in _COLOUR_SCIENCE:
        return _colour_science(name)
    raise SensorFileError(f"unknown built-in sensor {name!r}; choose one of {names()}")
