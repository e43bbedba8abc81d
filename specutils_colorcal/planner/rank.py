"""`rank_sensors`: every built-in sensor's predicted precision for one set-up, best first;
`signal_sweep`: the bound of a few sensors against the signal (the paper's Fig. 8)."""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from ..exceptions import SensorFileError
from ..sensor import SensorResponse, resolve_sensor
from .predict import FLUX_MODELS, predict_setup
from .instrument import make_setup, setup_keywords

__all__ = ["RankedSensor", "rank_sensors", "signal_sweep"]


@dataclasses.dataclass(frozen=True)
class RankedSensor:
    """One row of the ranking.

    ``zero_point`` maps each flux model to its bound (m/s; inf where λ(x) is not
    determined, NaN where the sensor could not be used, ``note`` says why).
    """

    name: str
    geometry: str
    zero_point: dict
    usable_fraction: float
    note: str = ""

    def to_dict(self) -> dict:
        out = {"name": self.name, "geometry": self.geometry}
        out.update({f"zero_point_{f.replace('-', '_')}_m_s": v
                    for f, v in self.zero_point.items()})
        out["usable_fraction"] = self.usable_fraction
        out["note"] = self.note
        return out


def rank_sensors(wavelength_range, *, names=None, flux: str = "per-position",
                 threshold: float = 0.1, progress=None, **options) -> list[RankedSensor]:
    """Rank sensors by the bound on the velocity zero point for one set-up, best first.

    Parameters
    ----------
    wavelength_range : `~astropy.units.Quantity`
        First and last pixel's wavelength (as `predict_precision`).
    names : sequence of str, optional
        Sensors (built-in names or ECSV paths); default every built-in
        (`SensorResponse.builtin_names`).
    flux : {"per-position", "smooth"}
        The flux model ranked by; both bounds are reported.
    threshold : float
        As `predict_precision` (for the usable fraction).
    progress : callable, optional
        Called with the number of sensors done after each.
    **options
        The set-up, as `predict_precision` takes it (``lamp``, ``detector``, ``rows``,
        ``exposures``, ..., ``fit``).

    Returns
    -------
    list of RankedSensor
        Sensors whose bound is determined first (ascending), then the others (a
        sensor that does not cover the range, or needs colour-science where it is
        not installed, is listed last with the reason).

    Raises
    ------
    SensorFileError
        A name that is neither built in nor a file.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.planner import rank_sensors
    >>> rows = rank_sensors([4700, 7000] * u.AA, names=["kai11002-like", "sony-ilce-7m3",
    ...                                               "canon-eos-5d-mark-iii"])
    >>> [r.name for r in rows]
    ['kai11002-like', 'canon-eos-5d-mark-iii', 'sony-ilce-7m3']
    """
    if flux not in FLUX_MODELS:
        raise ValueError(f"flux must be one of {FLUX_MODELS}, got {flux!r}")
    setup = make_setup(wavelength_range, **setup_keywords("rank_sensors", options))
    names = SensorResponse.builtin_names() if names is None else list(names)
    for name in names:  # a typing mistake is an error, not a row
        if isinstance(name, str) and name not in SensorResponse.builtin_names() \
                and not os.path.exists(name):
            resolve_sensor(name)
    rows = []
    for i, name in enumerate(names):
        try:
            p = predict_setup(name, setup, threshold=threshold)
        except SensorFileError as exc:
            rows.append(RankedSensor(str(name), "-", {f: np.nan for f in FLUX_MODELS}, 0.0,
                                     note=" ".join(str(exc).split())))
        else:
            zp = {f: p.bounds[f].zero_point if f in p.bounds else np.nan for f in FLUX_MODELS}
            note = "; ".join([b.reason for b in p.bounds.values() if b.reason]
                             + ([f"{p.sensor.meta['cfa']} mosaic, predicted as Bayer"]
                                if p.geometry == "bayer" and "cfa" in p.sensor.meta else []))
            rows.append(RankedSensor(p.sensor.name, p.geometry, zp, p.usable_fraction, note))
        if progress is not None:
            progress(i + 1)

    def key(row):
        value = row.zero_point[flux]
        if not np.isfinite(value):  # NaN / inf: fall back on the other model, then last
            other = [v for v in row.zero_point.values() if np.isfinite(v)]
            return (1, min(other) if other else np.inf, row.name)
        return (0, value, row.name)

    return sorted(rows, key=key)


def signal_sweep(names, wavelength_range, *, wells=None, flux: str = "per-position",
                 improved: dict | None = None, **options) -> dict:
    """The zero-point bound of some sensors against the signal (the paper's Fig. 8).

    The signal grows with the well depth (the brightest pixel always at the set-up's
    ``fill_fraction`` of it); the read noise and the rest of the set-up stay.

    Parameters
    ----------
    names : sequence of str
        Sensors (built-in names or ECSV paths).
    wavelength_range : `~astropy.units.Quantity`
    wells : sequence of float, optional
        Well depths (electrons); default 3,000 to 1,000,000.
    flux : {"per-position", "smooth"}
    improved : dict, optional
        Set-up changes for a second marker per sensor (the paper's faint symbols: e.g.
        ``{"exposures": 4, "rows": 40}``, four exposures and 20 pixels of each colour).
    **options
        The set-up, as `predict_precision` (``lamp``, ``detector``, ``rows``, ...).

    Returns
    -------
    dict
        ``signal`` (electrons per position: the brightest pixel's level times the
        rows' profile sum times the exposures), ``bounds`` (name -> bounds, m/s),
        ``marker`` (the set-up's own ``signal`` and ``bounds``), ``improved`` (the same
        for ``improved``), ``title``; `~specutils_colorcal.planner.figures.
        figure_signal_sweep` plots it.
    """
    if flux not in FLUX_MODELS:
        raise ValueError(f"flux must be one of {FLUX_MODELS}, got {flux!r}")
    options = setup_keywords("signal_sweep", options)
    base = make_setup(wavelength_range, **options)
    wells = np.geomspace(3e3, 1e6, 12) if wells is None else np.asarray(wells, dtype=float)

    def signal(setup):
        return (setup.fill_fraction * setup.detector.well_depth * setup.profile.sum()
                * setup.exposures)

    def bound(name, setup):
        return predict_setup(name, setup, flux=flux).bounds[flux].zero_point

    out = {"signal": np.array([signal(base.replace(detector=dataclasses.replace(
        base.detector, well_depth=float(w), gain=None))) for w in wells]), "bounds": {}}
    out["marker"] = {"signal": signal(base), "bounds": {}}
    extra = None if improved is None else make_setup(
        wavelength_range, **{**options, **setup_keywords("signal_sweep", dict(improved))})
    if extra is not None:
        out["improved"] = {"signal": signal(extra), "bounds": {}}
    for name in names:
        out["bounds"][name] = np.array([bound(name, base.replace(
            detector=dataclasses.replace(base.detector, well_depth=float(w), gain=None)))
            for w in wells])
        out["marker"]["bounds"][name] = bound(name, base)
        if extra is not None:
            out["improved"]["bounds"][name] = bound(name, extra)
    det = base.detector
    out["title"] = (f"{base.start:g}-{base.end:g} Å, {base.lamp_label}, read noise "
                    f"{det.read_noise:g} e-, {flux} flux\ndots: well {det.well_depth:g} e-, "
                    f"{base.rows} rows x {base.exposures:g} exposure(s)"
                    + ("" if extra is None else f"; faint: {extra.rows} rows x "
                       f"{extra.exposures:g} exposures"))
    return out
