"""ccdproc-style steps on colour-filter-array frames.

`bayer_plane`, `split_bayer`, `merge_bayer`, `flat_correct_bayer`, `crop_bayer` and
`flip_bayer` take `~astropy.nddata.CCDData`, return new objects (inputs are never
modified) and log their call into ``meta`` like ccdproc's own steps, under keys of at
most eight characters (``bayplane``, ``baymerge``, ``bayflat``, ``baycrop``,
``bayflip``) so the result can be written to FITS. `parent_coordinates` gives every
plane pixel's position in the parent frame.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from astropy import units as u
from astropy.nddata import CCDData, StdDevUncertainty
from ccdproc.log_meta import log_to_metadata

from .._utils.header import delete_keyword, keyword, meta_copy, set_keyword
from .._utils.warn import warn
from ..exceptions import FrameError, PatternError
from .pattern import (COLORS, PATTERN_KEYS, check_axis, check_ccd, check_color, check_integer,
                      color_mask, frame_pattern, normalised_meta, pattern_after_crop,
                      pattern_after_flip, plane_origin, validate_pattern)

__all__ = ["parent_coordinates", "bayer_plane", "split_bayer", "merge_bayer",
           "flat_correct_bayer", "crop_bayer", "flip_bayer"]

# meta keys a colour plane carries (all <= 8 characters, FITS-safe)
_PLANE_KEYS = ("CFACOLOR", "CFAPAT", "CFAROW0", "CFACOL0", "CFASTEP", "CFANROW", "CFANCOL")


def parent_coordinates(plane: CCDData) -> tuple[np.ndarray, np.ndarray]:
    """Parent-frame ``(rows, columns)`` of every pixel of a plane made by `split_bayer`.

    Plane pixel ``[i, j]`` sits at parent ``(CFAROW0 + CFASTEP * i,
    CFACOL0 + CFASTEP * j)``; both arrays have the plane's shape.

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.nddata import CCDData
    >>> from specutils_colorcal.bayer import split_bayer, parent_coordinates
    >>> ccd = CCDData(np.zeros((4, 6)), unit="adu", meta=dict(BAYERPAT="RGGB"))
    >>> rows, cols = parent_coordinates(split_bayer(ccd)["B"])
    >>> cols[0].tolist()
    [1, 3, 5]
    """
    if not isinstance(plane, CCDData):
        raise TypeError(f"plane must be a CCDData, got {type(plane).__name__}")
    try:
        r0, c0, step = (int(keyword(plane.meta, k)) for k in ("CFAROW0", "CFACOL0", "CFASTEP"))
    except TypeError:
        raise FrameError("the plane's meta lacks CFAROW0/CFACOL0/CFASTEP; "
                         "make colour planes with split_bayer") from None
    ny, nx = plane.shape
    rows, cols = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    return r0 + step * rows, c0 + step * cols


def _uncertainty_like(unc, array):
    """An uncertainty of ``unc``'s class holding ``array`` (None if ``unc`` is None)."""
    if unc is None:
        return None
    return unc.__class__(np.array(array, copy=True), unit=unc.unit)


def _stddev(ccd) -> np.ndarray | None:
    """Standard deviation array of ``ccd.uncertainty`` in ``ccd.unit`` (None if absent)."""
    unc = ccd.uncertainty
    if unc is None:
        return None
    if not isinstance(unc, StdDevUncertainty):
        unc = unc.represent_as(StdDevUncertainty)
    values = np.asarray(unc.array, dtype=float)
    if unc.unit is not None and ccd.unit is not None and unc.unit != ccd.unit:
        values = (values * unc.unit).to_value(ccd.unit)
    return values


def _new_ccd(ccd: CCDData, data, *, uncertainty=None, mask=None, meta=None, wcs=None,
             unit=None) -> CCDData:
    return CCDData(np.array(data, copy=True), unit=ccd.unit if unit is None else unit,
                   uncertainty=uncertainty, mask=None if mask is None else np.array(mask),
                   meta=meta, wcs=wcs)


def _log_as(key: str):
    """``log_to_metadata`` logging under ``key`` (<= 8 characters) for a long-named step."""
    def decorate(func):
        public = func.__name__
        func.__name__ = key
        wrapped = log_to_metadata(func)
        wrapped.__name__ = public
        wrapped.__doc__ = wrapped.__doc__.replace(f"{key}(", f"{public}(", 1)
        return wrapped
    return decorate


# --------------------------------------------------------------------------------------
# colour planes
# --------------------------------------------------------------------------------------
def _plane_meta(ccd, pattern, color, r0, c0, step):
    meta = meta_copy(ccd.meta)
    for key in PATTERN_KEYS:
        delete_keyword(meta, key)
    values = (color, pattern, r0, c0, step, ccd.shape[0], ccd.shape[1])
    comments = ("colour of this plane", "CFA pattern of the parent frame",
                "parent row of plane pixel [0, 0]", "parent column of plane pixel [0, 0]",
                "parent pixels per plane pixel", "parent rows", "parent columns")
    for key, value, comment in zip(_PLANE_KEYS, values, comments):
        set_keyword(meta, key, value, comment)
    return meta


@_log_as("bayplane")
def bayer_plane(ccd: CCDData, color: str) -> CCDData:
    """One colour plane of a CFA frame, every pixel at its parent coordinates.

    Parameters
    ----------
    ccd : `~astropy.nddata.CCDData`
        The mosaic; its pattern comes from ``meta`` (see `frame_pattern`).
    color : str
        ``'R'``, ``'G1'``, ``'G2'``, ``'B'``: the plane ``data[r0::2, c0::2]``.
        ``'G'``: both greens in a frame of the parent's shape (``CFASTEP = 1``) whose
        red and blue pixels are masked and NaN. The two greens cannot share one regular
        sub-grid without moving samples off their true positions, so they are kept
        where they are.
    {log}

    Returns
    -------
    `~astropy.nddata.CCDData`
        Data, uncertainty and mask sliced alike; ``meta`` is the parent's without its
        pattern keywords, plus ``CFACOLOR`` (the colour), ``CFAPAT`` (the parent's
        pattern), ``CFAROW0``, ``CFACOL0``, ``CFASTEP`` (plane pixel ``[i, j]`` is parent
        pixel ``(CFAROW0 + CFASTEP*i, CFACOL0 + CFASTEP*j)``, see `parent_coordinates`),
        ``CFANROW``, ``CFANCOL`` (the parent's shape).

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.nddata import CCDData
    >>> from specutils_colorcal.bayer import bayer_plane
    >>> ccd = CCDData(np.arange(12.).reshape(3, 4), unit="adu", meta=dict(BAYERPAT="GRBG"))
    >>> red = bayer_plane(ccd, "R")
    >>> red.data
    array([[ 1.,  3.],
           [ 9., 11.]])
    >>> red.meta["CFAROW0"], red.meta["CFACOL0"], red.meta["CFASTEP"]
    (0, 1, 2)
    """
    check_ccd(ccd)
    color = check_color(color)
    pattern = frame_pattern(ccd)
    unc = ccd.uncertainty
    if color == "G":
        greens = color_mask(pattern, ccd.shape, "G")
        data = np.where(greens, ccd.data, np.nan)
        mask = ~greens if ccd.mask is None else (~greens | ccd.mask)
        new_unc = None if unc is None else _uncertainty_like(
            unc, np.where(greens, unc.array, np.nan))
        meta = _plane_meta(ccd, pattern, "G", 0, 0, 1)
        return _new_ccd(ccd, data, uncertainty=new_unc, mask=mask, meta=meta)
    r0, c0 = plane_origin(pattern, color)
    if r0 >= ccd.shape[0] or c0 >= ccd.shape[1]:
        raise FrameError(f"a frame of shape {ccd.shape} has no {color} pixel")
    cut = (slice(r0, None, 2), slice(c0, None, 2))
    return _new_ccd(
        ccd, ccd.data[cut],
        uncertainty=None if unc is None else _uncertainty_like(unc, unc.array[cut]),
        mask=None if ccd.mask is None else ccd.mask[cut],
        meta=_plane_meta(ccd, pattern, color, r0, c0, 2))


def split_bayer(ccd: CCDData, *, combine_greens: bool = False,
                add_keyword=True) -> dict[str, CCDData]:
    """Split a CFA frame into its colour planes (see `bayer_plane`).

    Parameters
    ----------
    ccd : `~astropy.nddata.CCDData`
        The mosaic.
    combine_greens : bool, optional
        If false (default) the keys are ``'R'``, ``'G1'``, ``'G2'``, ``'B'``; if true
        ``'R'``, ``'G'``, ``'B'``, where ``'G'`` holds both greens at their true
        positions in a parent-sized frame with red and blue masked.
    add_keyword : optional
        Passed to `bayer_plane` for each plane (ccdproc's logging argument).

    Returns
    -------
    dict
        Colour -> `~astropy.nddata.CCDData` plane; `merge_bayer` inverts it.

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.nddata import CCDData
    >>> from specutils_colorcal.bayer import split_bayer
    >>> ccd = CCDData(np.arange(16.).reshape(4, 4), unit="adu", meta=dict(BAYERPAT="RGGB"))
    >>> planes = split_bayer(ccd)
    >>> sorted(planes)
    ['B', 'G1', 'G2', 'R']
    >>> planes["G2"].data
    array([[ 4.,  6.],
           [12., 14.]])
    >>> sorted(split_bayer(ccd, combine_greens=True))
    ['B', 'G', 'R']
    """
    check_ccd(ccd)
    if not isinstance(combine_greens, (bool, np.bool_)):
        raise TypeError(f"combine_greens must be True or False, got {combine_greens!r}")
    colors = ("R", "G", "B") if combine_greens else COLORS
    return {c: bayer_plane(ccd, c, add_keyword=add_keyword) for c in colors}


def _plane_info(planes) -> tuple[str, tuple[int, int]]:
    """Parent pattern and shape the planes agree on, or raise."""
    found = set()
    for color, plane in planes.items():
        if not isinstance(plane, CCDData):
            raise TypeError(f"plane {color!r} must be a CCDData, got {type(plane).__name__}")
        keys = [keyword(plane.meta, k) for k in ("CFACOLOR", "CFAPAT", "CFANROW", "CFANCOL")]
        if any(k is None for k in keys):
            raise FrameError(f"plane {color!r} lacks CFACOLOR/CFAPAT/CFANROW/CFANCOL in meta; "
                             "make the planes with split_bayer")
        if keys[0] != color:
            raise FrameError(f"plane under key {color!r} is marked CFACOLOR = {keys[0]!r}")
        found.add((validate_pattern(keys[1]), int(keys[2]), int(keys[3])))
    if len(found) != 1:
        raise FrameError(f"the planes come from different frames (pattern, rows, columns): "
                         f"{sorted(found)}")
    pattern, ny, nx = found.pop()
    return pattern, (ny, nx)


def _merge_sources(planes):
    keys = set(planes)
    if keys == set(COLORS):
        return COLORS
    if keys == {"R", "G", "B"}:
        return ("R", "G", "B")
    raise FrameError(f"merge_bayer needs planes R, G1, G2, B (or R, G, B), got {sorted(keys)}")


def _merge_plane(plane, color, pattern, data, unc, mask):
    """Write ``plane`` into the parent-sized arrays (``unc``/``mask`` may be None)."""
    ny, nx = data.shape
    if color == "G":
        cut = color_mask(pattern, data.shape, "G")
        expected = (ny, nx)
    else:
        r0, c0 = plane_origin(pattern, color)
        cut = (slice(r0, None, 2), slice(c0, None, 2))
        expected = (len(range(r0, ny, 2)), len(range(c0, nx, 2)))
    if plane.shape != expected:
        raise FrameError(f"plane {color!r} has shape {plane.shape}, expected {expected} "
                         f"for a parent of shape {data.shape}")

    def take(values):
        values = np.asarray(values)
        return values[cut] if color == "G" else values

    data[cut] = take(np.asarray(plane.data, dtype=float))
    if unc is not None:
        unc[cut] = take(plane.uncertainty.array)
    if mask is not None and plane.mask is not None:
        mask[cut] = take(plane.mask)


@_log_as("baymerge")
def merge_bayer(planes: Mapping[str, CCDData]) -> CCDData:
    """Rebuild the CFA mosaic from the planes of `split_bayer` (its inverse).

    Parameters
    ----------
    planes : mapping
        ``'R'``, ``'G1'``, ``'G2'``, ``'B'`` (or ``'R'``, ``'G'``, ``'B'``) ->
        `~astropy.nddata.CCDData` planes with `split_bayer`'s meta.
    {log}

    Returns
    -------
    `~astropy.nddata.CCDData`
        The mosaic; meta from the red plane without the plane keys, with the
        pattern keywords restored. Uncertainty is kept if every plane has one of the
        same class, the mask if any plane has one.

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.nddata import CCDData
    >>> from specutils_colorcal.bayer import split_bayer, merge_bayer
    >>> ccd = CCDData(np.arange(15.).reshape(3, 5), unit="adu", meta=dict(BAYERPAT="BGGR"))
    >>> np.array_equal(merge_bayer(split_bayer(ccd)).data, ccd.data)
    True
    """
    if not isinstance(planes, Mapping):
        raise TypeError(f"planes must be a mapping colour -> CCDData, got "
                        f"{type(planes).__name__}")
    colors = _merge_sources(planes)
    pattern, shape = _plane_info(planes)
    units = {planes[c].unit for c in colors}
    if len(units) != 1:
        raise u.UnitsError(f"the planes have different units: {sorted(map(str, units))}")
    data = np.full(shape, np.nan)
    uncs = [planes[c].uncertainty for c in colors]
    keep_unc = all(x is not None for x in uncs) and len({type(x) for x in uncs}) == 1
    unc = np.full(shape, np.nan) if keep_unc else None
    keep_mask = any(planes[c].mask is not None for c in colors)
    mask = np.zeros(shape, bool) if keep_mask else None
    for color in colors:
        _merge_plane(planes[color], color, pattern, data, unc, mask)
    meta = meta_copy(planes["R"].meta)
    for key in _PLANE_KEYS + ("bayplane",):
        delete_keyword(meta, key)
    return _new_ccd(planes["R"], data, uncertainty=None if unc is None
                    else _uncertainty_like(uncs[0], unc),
                    mask=mask, meta=normalised_meta(meta, pattern))


# --------------------------------------------------------------------------------------
# flat field
# --------------------------------------------------------------------------------------
def _flat_name(flat) -> str:
    source = keyword(flat.meta, "FILENAME") if flat.meta is not None else None
    return f"flat {source}" if source else "flat"


def _plane_norms(flat_data, usable, pattern, normalize, name):
    norms = {}
    for color in COLORS:
        where = color_mask(pattern, flat_data.shape, color)
        if not where.any():
            continue
        good = where & usable
        if not good.any():
            raise FrameError(f"{name} is zero, negative, NaN or masked over its whole {color} "
                             "plane; use a flat lit in every colour (check the lamp and "
                             "BAYERPAT)")
        values = flat_data[good]
        norms[color] = float(np.mean(values) if normalize == "mean" else np.median(values))
    return norms


def _usable(fdata, flat_mask):
    """Flat pixels that may be divided by: finite, positive and not masked."""
    usable = np.isfinite(fdata) & (fdata > 0)
    return usable if flat_mask is None else usable & ~flat_mask


@_log_as("bayflat")
def flat_correct_bayer(ccd: CCDData, flat: CCDData, *, min_value: float | None = None,
                       normalize: str = "mean") -> CCDData:
    """Flat-field a CFA frame with a flat normalised per colour plane.

    Each colour plane of ``flat`` (R, G1, G2, B) is divided by its own mean (or
    median), so the flat removes the pixel-to-pixel response while the global colour
    response of the science frame -- which carries the wavelength information -- is
    kept. (ccdproc's ``flat_correct`` normalises by one global mean, which would
    imprint the flat lamp's colour onto the frame.)

    Parameters
    ----------
    ccd : `~astropy.nddata.CCDData`
        The science frame (pattern from its meta, see `frame_pattern`).
    flat : `~astropy.nddata.CCDData`
        The flat, same shape and pattern (a flat without ``BAYERPAT`` is taken to
        share the frame's).
    min_value : float, optional
        As in ccdproc: flat values below it are raised to it before normalising.
    normalize : {{'mean', 'median'}}, optional
        Statistic of each colour plane the flat is divided by.
    {log}

    Returns
    -------
    `~astropy.nddata.CCDData`
        ``ccd / normalised_flat`` with the unit of ``ccd``. Flat pixels that are
        NaN, infinite, not positive or masked are not divided by: the result keeps
        the frame's value there and masks it. The uncertainty (a
        `~astropy.nddata.StdDevUncertainty`) propagates both frames' uncertainties
        (the error of the plane statistics is neglected, as in ccdproc). ``meta``
        records the plane statistics as ``FLATNR``, ``FLATNG1``, ``FLATNG2``,
        ``FLATNB``.

    Raises
    ------
    FrameError
        Shapes differ, or the flat is unusable over a whole colour plane.
    PatternError
        The flat's pattern differs from the frame's.

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.nddata import CCDData
    >>> from specutils_colorcal.bayer import flat_correct_bayer
    >>> flat = CCDData(np.array([[2., 4.], [4., 8.]]) * [[1.0, 1.1], [0.9, 1.0]],
    ...                unit="adu", meta=dict(BAYERPAT="RGGB"))
    >>> sci = CCDData(np.full((2, 2), 100.), unit="adu", meta=dict(BAYERPAT="RGGB"))
    >>> flat_correct_bayer(sci, flat).data  # one pixel per colour: response removed
    array([[100., 100.],
           [100., 100.]])
    """
    check_ccd(ccd)
    check_ccd(flat, "flat")
    name = _flat_name(flat)
    if flat.shape != ccd.shape:
        raise FrameError(f"{name} has shape {flat.shape} but the frame has {ccd.shape}; "
                         "use a flat taken with the same binning and region of interest")
    if normalize not in ("mean", "median"):
        raise ValueError(f"normalize must be 'mean' or 'median', got {normalize!r}")
    pattern = frame_pattern(ccd)
    if keyword(flat.meta, "BAYERPAT") is not None and frame_pattern(flat) != pattern:
        raise PatternError(f"{name} has CFA pattern {frame_pattern(flat)} at data[0, 0] but "
                           f"the frame has {pattern}; crop or flip them alike")
    fdata = np.array(flat.data, dtype=float)
    flat_mask = None if flat.mask is None else np.asarray(flat.mask, bool)
    _plane_norms(fdata, _usable(fdata, flat_mask), pattern, normalize, name)  # dead planes
    if min_value is not None:
        fdata = np.where(np.isfinite(fdata) & (fdata < float(min_value)), float(min_value),
                         fdata)
    usable = _usable(fdata, flat_mask)
    norms = _plane_norms(fdata, usable, pattern, normalize, name)
    scale = np.ones(ccd.shape)
    for color, value in norms.items():
        where = color_mask(pattern, ccd.shape, color)
        scale[where] = value
    nflat = np.where(usable, fdata / scale, 1.0)
    data = np.asarray(ccd.data, dtype=float)
    out = data / nflat
    sigma_d, sigma_f = _stddev(ccd), _stddev(flat)
    variance = None
    if sigma_d is not None:
        variance = (sigma_d / nflat) ** 2
    if sigma_f is not None:
        term = np.where(usable, data * (sigma_f / scale) / nflat**2, 0.0) ** 2
        variance = term if variance is None else variance + term
    mask = ~usable
    if ccd.mask is not None:
        mask |= np.asarray(ccd.mask, bool)
    meta = normalised_meta(ccd.meta, pattern)
    for color, value in norms.items():
        set_keyword(meta, f"FLATN{color}", value, f"{normalize} of the flat's {color} plane")
    return _new_ccd(ccd, out, mask=mask, meta=meta, wcs=ccd.wcs,
                    uncertainty=None if variance is None
                    else StdDevUncertainty(np.sqrt(variance)))


# --------------------------------------------------------------------------------------
# geometry
# --------------------------------------------------------------------------------------
def _bounds(start, stop, size, name):
    start, stop = check_integer(start, f"{name}0"), check_integer(stop, f"{name}1")
    if not 0 <= start < stop <= size:
        raise ValueError(f"crop {name}0={start}, {name}1={stop} must satisfy "
                         f"0 <= {name}0 < {name}1 <= {size}")
    return start, stop


@_log_as("baycrop")
def crop_bayer(ccd: CCDData, y0: int, y1: int, x0: int, x1: int) -> CCDData:
    """Crop a CFA frame to rows ``y0:y1`` and columns ``x0:x1``, keeping the pattern right.

    Parameters
    ----------
    ccd : `~astropy.nddata.CCDData`
        The mosaic.
    y0, y1, x0, x1 : int
        Python slice bounds, ``0 <= y0 < y1 <= rows`` and likewise for columns.
    {log}

    Returns
    -------
    `~astropy.nddata.CCDData`
        Data, uncertainty, mask and WCS cropped; ``BAYERPAT`` names the new
        ``data[0, 0]`` (an odd ``y0`` or ``x0`` changes it).

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.nddata import CCDData
    >>> from specutils_colorcal.bayer import crop_bayer
    >>> ccd = CCDData(np.zeros((6, 8)), unit="adu", meta=dict(BAYERPAT="RGGB"))
    >>> crop_bayer(ccd, 1, 5, 2, 7).meta["BAYERPAT"]
    'GBRG'
    """
    check_ccd(ccd)
    pattern = frame_pattern(ccd)
    y0, y1 = _bounds(y0, y1, ccd.shape[0], "y")
    x0, x1 = _bounds(x0, x1, ccd.shape[1], "x")
    cut = ccd[y0:y1, x0:x1]
    unc = cut.uncertainty
    return _new_ccd(ccd, cut.data,
                    uncertainty=None if unc is None else _uncertainty_like(unc, unc.array),
                    mask=cut.mask, wcs=cut.wcs,
                    meta=normalised_meta(ccd.meta, pattern_after_crop(pattern, y0, x0)))


@_log_as("bayflip")
def flip_bayer(ccd: CCDData, axis: int) -> CCDData:
    """Flip a CFA frame along ``axis`` (0: rows, 1: columns), keeping the pattern right.

    Parameters
    ----------
    ccd : `~astropy.nddata.CCDData`
        The mosaic.
    axis : int
        0 reverses the row order, 1 the column order (e.g. to make wavelength
        increase with x).
    {log}

    Returns
    -------
    `~astropy.nddata.CCDData`
        Data, uncertainty and mask flipped; ``BAYERPAT`` names the new ``data[0, 0]``
        (it changes when that axis has an even length). A WCS cannot be flipped
        and is dropped with a `~specutils_colorcal.exceptions.ColorCalWarning`.

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.nddata import CCDData
    >>> from specutils_colorcal.bayer import flip_bayer
    >>> ccd = CCDData(np.zeros((6, 8)), unit="adu", meta=dict(BAYERPAT="RGGB"))
    >>> flip_bayer(ccd, 1).meta["BAYERPAT"]
    'GRBG'
    >>> flip_bayer(ccd[:5], 0).meta["BAYERPAT"]
    'RGGB'
    """
    check_ccd(ccd)
    axis = check_axis(axis)
    pattern = pattern_after_flip(frame_pattern(ccd), axis, ccd.shape[axis])
    if ccd.wcs is not None:
        warn("flip_bayer dropped the frame's WCS (a flipped WCS is not supported)")
    unc = ccd.uncertainty
    return _new_ccd(ccd, np.flip(ccd.data, axis),
                    uncertainty=None if unc is None
                    else _uncertainty_like(unc, np.flip(unc.array, axis)),
                    mask=None if ccd.mask is None else np.flip(ccd.mask, axis),
                    meta=normalised_meta(ccd.meta, pattern))
