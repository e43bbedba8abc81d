"""Barycentric correction from a frame's header, by astropy.

`barycentric_correction` reads the target, the mid-exposure time and the site from
the keywords colour-camera software writes, and returns astropy's
`~astropy.coordinates.SkyCoord.radial_velocity_correction` (``kind="barycentric"``)
together with the mid-exposure time as BJD_TDB. Keywords, in the order tried:

==============  ========================================================================
target          ``RA``/``DEC`` (degrees, or sexagesimal strings: RA in hours), else
                ``OBJCTRA``/``OBJCTDEC`` (sexagesimal, N.I.N.A., MaxIm DL); frame from
                ``RADESYS``/``EQUINOX`` (default ICRS)
time            ``DATE-AVG`` (mid-exposure) if present; else ``DATE-OBS`` (start, UTC;
                a date alone is completed by ``TIME-OBS`` or ``UT``) plus half of
                ``EXPTIME`` (or ``EXPOSURE``)
site            ``SITELAT``/``SITELONG`` (degrees east, numbers or sexagesimal strings)
                with ``SITEELEV`` (m, default 0), else ``OBSGEO-B``/``OBSGEO-L``/
                ``OBSGEO-H``; or an explicit ``location`` or ``observatory`` name
==============  ========================================================================

A missing keyword is a `~specutils_colorcal.exceptions.FrameError` naming it.
`apply_barycentric_correction` combines a measured velocity with the correction the
way astropy documents it (``rv + v_corr + rv·v_corr/c``).
"""

from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np

from .._utils.header import keyword
from .._utils.validation import as_quantity
from ..exceptions import FrameError
from ..fit.zero_point import C_M_S

__all__ = ["BarycentricCorrection", "barycentric_correction", "apply_barycentric_correction",
           "observation_midpoint", "target_coordinates", "site_location"]

_SKIP = "or skip the correction (barycentric=False, --no-barycentric)"
_FIX_TARGET = f"add the target's RA and DEC to the header {_SKIP}"
_FIX_SITE = ("add it to the header, give the site (--site LAT,LON,HEIGHT or --observatory) "
             + _SKIP)


@dataclasses.dataclass(frozen=True)
class BarycentricCorrection:
    """A barycentric correction and where it came from.

    Attributes
    ----------
    velocity : `~astropy.units.Quantity`
        The correction to add to a measured (topocentric) velocity, m/s.
    time : `~astropy.time.Time`
        Mid-exposure (UTC).
    bjd_tdb : float
        Mid-exposure as barycentric Julian date (TDB).
    target : `~astropy.coordinates.SkyCoord`
    location : `~astropy.coordinates.EarthLocation`
    """

    velocity: u.Quantity
    time: object
    bjd_tdb: float
    target: object
    location: object


def _angle(value, unit, name):
    from astropy.coordinates import Angle

    try:
        if isinstance(value, str):
            text = value.strip()
            if any(ch in text for ch in ": hdms") or (unit is u.hourangle):
                return Angle(text, unit=unit)
            return Angle(float(text), unit=u.deg)
        return Angle(float(value), unit=u.deg)
    except (TypeError, ValueError) as exc:
        raise FrameError(f"header keyword {name} = {value!r} is not an angle ({exc})") from None


def _pair(header, pairs, what: str, fix: str):
    """((key, key), (value, value)) of the first pair of ``pairs`` in ``header``, or None.

    Half a pair is a `FrameError` naming the missing keyword.
    """
    for first, second in pairs:
        a, b = keyword(header, first), keyword(header, second)
        if a is None and b is None:
            continue
        if a is None or b is None:
            have, missing = (second, first) if a is None else (first, second)
            raise FrameError(f"frame header has {have} but no {missing}: {what} needs "
                             f"both; {fix}")
        return (first, second), (a, b)
    return None


def target_coordinates(header):
    """The target (`~astropy.coordinates.SkyCoord`): ``RA``/``DEC`` or ``OBJCTRA``/``OBJCTDEC``."""
    from astropy.coordinates import SkyCoord

    found = _pair(header, (("RA", "DEC"), ("OBJCTRA", "OBJCTDEC")),
                  "the barycentric correction", _FIX_TARGET)
    if found is None:
        raise FrameError("frame header has no RA/DEC (nor OBJCTRA/OBJCTDEC): the barycentric "
                         f"correction needs the target's coordinates; {_FIX_TARGET}")
    (ra_key, dec_key), (ra, dec) = found
    # numbers are degrees; sexagesimal RA strings are hours (the FITS convention)
    ra_unit = u.hourangle if isinstance(ra, str) and any(c in ra for c in ": h") else u.deg
    ra_angle, dec_angle = _angle(ra, ra_unit, ra_key), _angle(dec, u.deg, dec_key)
    if str(keyword(header, "RADESYS") or "ICRS").strip().upper() == "FK5":
        equinox = keyword(header, "EQUINOX")
        return SkyCoord(ra_angle, dec_angle, frame="fk5",
                        equinox=f"J{float(equinox) if equinox else 2000.0}")
    return SkyCoord(ra_angle, dec_angle, frame="icrs")


def observation_midpoint(header):
    """Mid-exposure `~astropy.time.Time` (UTC) from ``DATE-AVG`` or ``DATE-OBS`` + ``EXPTIME``/2."""
    from astropy.time import Time

    def parse(value, name):
        try:
            return Time(str(value).strip(), scale="utc")
        except ValueError as exc:
            raise FrameError(f"header keyword {name} = {value!r} is not an ISO date "
                             f"({exc})") from None

    avg = keyword(header, "DATE-AVG")
    if avg is not None and str(avg).strip():
        return parse(avg, "DATE-AVG")
    start = keyword(header, "DATE-OBS")
    if start is None or not str(start).strip():
        raise FrameError("frame header has no DATE-OBS: the mid-exposure time needs the "
                         "start of the exposure (ISO, UTC); add DATE-OBS or DATE-AVG")
    text = str(start).strip()
    if "T" not in text:
        clock = keyword(header, "TIME-OBS") or keyword(header, "UT")
        if clock is None:
            raise FrameError(f"DATE-OBS = {text!r} has no time of day and the header has "
                             "no TIME-OBS (nor UT); add the start time")
        text = f"{text}T{str(clock).strip()}"
    exptime = keyword(header, "EXPTIME")
    if exptime is None:
        exptime = keyword(header, "EXPOSURE")
    if exptime is None:
        raise FrameError("frame header has no EXPTIME (nor EXPOSURE): the mid-exposure "
                         "time is DATE-OBS plus half the exposure; add EXPTIME")
    try:
        seconds = float(exptime)
    except (TypeError, ValueError):
        raise FrameError(f"header keyword EXPTIME = {exptime!r} is not a number of "
                         "seconds") from None
    return parse(text, "DATE-OBS") + 0.5 * seconds * u.s


def site_location(header, *, location=None, observatory: str | None = None):
    """The observatory's `~astropy.coordinates.EarthLocation`.

    An explicit ``location`` first, then ``observatory`` (astropy's site registry,
    `~astropy.coordinates.EarthLocation.of_site`, which needs the registry in the
    astropy cache or a network connection), then the header (``SITELAT``/``SITELONG``/
    ``SITEELEV``, else ``OBSGEO-B``/``OBSGEO-L``/``OBSGEO-H``).
    """
    from astropy.coordinates import EarthLocation

    if location is not None:
        if not isinstance(location, EarthLocation):
            raise TypeError(f"location must be an astropy EarthLocation, got "
                            f"{type(location).__name__}")
        return location
    if observatory is not None:
        try:
            return EarthLocation.of_site(str(observatory))
        except Exception as exc:  # noqa: BLE001 - offline: URLError; unknown: its own type
            text = " ".join(str(exc).split())[:200]
            raise FrameError(
                f"observatory {observatory!r} not found in astropy's site registry "
                f"({type(exc).__name__}: {text}); the registry is downloaded on first use, "
                "so without a network give the site as --site LAT,LON,HEIGHT (degrees east, "
                "metres) or in SITELAT/SITELONG/SITEELEV") from None
    found = _pair(header, (("SITELAT", "SITELONG"), ("OBSGEO-B", "OBSGEO-L")), "the site",
                  _FIX_SITE)
    if found is None:
        raise FrameError("frame header has no SITELAT/SITELONG (nor OBSGEO-B/OBSGEO-L): the "
                         f"barycentric correction needs the observatory; {_FIX_SITE}")
    (lat_key, lon_key), (lat, lon) = found
    h_key = "SITEELEV" if lat_key == "SITELAT" else "OBSGEO-H"
    height = keyword(header, h_key)
    try:
        h = 0.0 if height is None else float(height)
    except (TypeError, ValueError):
        raise FrameError(f"header keyword {h_key} = {height!r} is not a height in "
                         "metres") from None
    return EarthLocation.from_geodetic(lon=_angle(lon, u.deg, lon_key),
                                       lat=_angle(lat, u.deg, lat_key), height=h * u.m)


def barycentric_correction(header, *, location=None, observatory: str | None = None,
                           target=None) -> BarycentricCorrection:
    """The barycentric correction of a frame from its header (see the module table).

    Parameters
    ----------
    header : `~astropy.io.fits.Header` or dict
        The frame's header (``CCDData.meta``).
    location : `~astropy.coordinates.EarthLocation`, optional
        The site, instead of the header's.
    observatory : str, optional
        A site name of astropy's registry, instead of the header's.
    target : `~astropy.coordinates.SkyCoord`, optional
        The target, instead of the header's.

    Returns
    -------
    BarycentricCorrection

    Raises
    ------
    FrameError
        A keyword is missing or unreadable (the message names it).

    Examples
    --------
    >>> from specutils_colorcal.rv import barycentric_correction
    >>> header = {"RA": 101.2871, "DEC": -16.7161, "DATE-OBS": "2024-01-15T22:00:00",
    ...           "EXPTIME": 600.0, "SITELAT": 28.7606, "SITELONG": -17.8792,
    ...           "SITEELEV": 2396.0}
    >>> bc = barycentric_correction(header)
    >>> bc.time.isot, round(float(bc.velocity.to_value("km/s")), 3)
    ('2024-01-15T22:05:00.000', -4.107)
    """
    from astropy.coordinates import SkyCoord

    if target is not None and not isinstance(target, SkyCoord):
        raise TypeError(f"target must be a SkyCoord, got {type(target).__name__}")
    coord = target_coordinates(header) if target is None else target
    time = observation_midpoint(header)
    site = site_location(header, location=location, observatory=observatory)
    velocity = coord.radial_velocity_correction(kind="barycentric", obstime=time,
                                                location=site).to(u.m / u.s)
    bjd = time.tdb + time.light_travel_time(coord, kind="barycentric", location=site)
    return BarycentricCorrection(velocity=velocity, time=time, bjd_tdb=float(bjd.jd),
                                 target=coord, location=site)


def apply_barycentric_correction(rv, correction) -> u.Quantity:
    """``rv + v_corr + rv · v_corr / c``: a measured velocity made barycentric (m/s).

    ``correction`` is a `BarycentricCorrection` or a velocity Quantity.

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.rv import apply_barycentric_correction
    >>> apply_barycentric_correction(1000 * u.m / u.s, 20 * u.km / u.s).round(3)
    <Quantity 21000.067 m / s>
    """
    v = as_quantity(rv, u.m / u.s, "rv").value
    corr = correction.velocity if isinstance(correction, BarycentricCorrection) else correction
    c = as_quantity(corr, u.m / u.s, "correction").value
    return np.asarray(v + c + v * c / C_M_S) * (u.m / u.s)
