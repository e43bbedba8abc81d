"""Registered co-adds of short exposures: many raw frames (or a SER video) -> one sum.

Bright stars and lamps are often taken as hundreds of short exposures; seeing and
tracking move the trace across the slit by pixels from one to the next. `stack_frames`

1. finds the trace (`~specutils_colorcal.extract.trace.find_trace`) in the mean of a few
   frames spread over the series: the reference;
2. locates it in every frame: the profile of sums of row pairs (each with one row of
   either parity, so the same colours wherever the trace lies) straightened along the
   reference's shape, its background (the median beyond four profile widths) subtracted,
   and its centroid within three widths of the peak, iterated (the centroid that
   `~specutils_colorcal.extract.trace.refine_trace` takes per bin of columns, here over
   every bin at once: a frame's shift is one number); the frame's flux, in each of 8 bins
   of columns, is the sum within three widths of its trace less the mean beyond four (in
   every other column, times two);
3. rejects frames whose trace was not found, lies far from the others' (more than
   ``position_clip`` robust sigma and 2 pixels from their median, or ``max_shift``), or
   whose flux differs from the median - in total (clouds, the star leaving the slit), in
   one bin of columns (a satellite crossing the trace), or in the background of one bin
   (a streak along the columns, beside the trace as under it) - by more than
   ``flux_clip`` robust sigma and ``flux_tolerance`` of the median (of a bin's trace flux,
   for the background); each with its reason, in the result's table, the stack's
   ``HISTORY`` and the ``specutils_colorcal.frames.stack`` logger;
4. moves every frame kept by a whole number of CFA periods (2 rows, along the
   cross-dispersion only: no pixel is interpolated, so none mixes colours, and nothing
   moves along the dispersion, where a shift would change λ(x)), and adds them. Row y of
   the sum is row y of a frame at the median position; the few rows at the edges that
   some frame added does not cover are masked.

The sum keeps the frames' unit and ``GAIN``; ``NCOMBINE`` is the number added and
``COMBTYPE = 'sum'``, so that `~specutils_colorcal.detector.frame_noise_model` gives the
calibrator the sum's noise: shot noise at the frames' gain and sqrt(N) x ``RDNOISE`` of
read noise. ``RDNOISE`` is written as the frames' read noise with the ADC's rounding of
the other N - 1 readings folded in (RN² + (1 - 1/N) GAIN²/12), so that the model's single
1/12 ADU² is N of them. A pixel masked, not finite or at the frames' ``SATURATE`` or
``LINLIMIT`` in any frame added is masked in the sum, whose ``SATURATE`` is N times the
frames'. ``EXPTIME`` is the sum of the exposures, ``DATE-OBS``/``MJD-OBS`` those of the
first frame added, ``DATE-END``/``MJD-END`` of the last, ``DATE-AVG``/``MJD-AVG`` the
mean mid-exposure (each frame's time plus half its ``EXPTIME``; a SER frame's time is
what the capture program stamped).
"""

from __future__ import annotations

import dataclasses
import logging
import numbers
import os
import warnings
from pathlib import Path

import numpy as np
from astropy import units as u
from astropy.io import fits
from astropy.nddata import CCDData
from astropy.table import Table
from astropy.time import Time

from .._utils.header import keyword
from .._utils.validation import positive_float
from ..bayer.pattern import frame_pattern, normalised_meta
from ..detector import detector_keywords
from ..exceptions import FrameError
from ..extract.trace import TraceFit, find_trace, profile_width
from .io import read_bayer_frame
from .ser import SerVideo, frame_selection, is_ser

__all__ = ["StackResult", "stack_frames"]

LOG = logging.getLogger("specutils_colorcal.frames.stack")

#: Frames averaged for the reference trace (at most), and bins of columns measured.
_REFERENCE_FRAMES, _N_BINS = 7, 8


@dataclasses.dataclass(frozen=True)
class StackResult:
    """A registered co-add and what was done to each frame.

    Attributes
    ----------
    ccd : `~astropy.nddata.CCDData`
        The sum (see `specutils_colorcal.frames.stack`).
    table : `~astropy.table.Table`
        One row per frame: ``frame`` (name), ``offset`` (pixels, the trace's position
        from the median), ``shift`` (rows moved), ``flux`` (relative to the median),
        ``used`` (bool) and ``reason`` (why it was rejected, else '').
    """

    ccd: CCDData
    table: Table

    @property
    def n_combined(self) -> int:
        """Frames added."""
        return int(np.count_nonzero(self.table["used"]))

    @property
    def rejected(self) -> list[tuple[str, str]]:
        """(frame, reason) of every frame left out."""
        return [(str(r["frame"]), str(r["reason"])) for r in self.table if not r["used"]]


# ------------------------------------------------------------------------------ sources
class _Frames:
    """The frames to stack, read as needed: ``rows(i, lo, hi)`` (raw rows, float, NaN where
    unusable) and ``frame(i)`` (the whole frame, reduced)."""

    def __init__(self, frames, select, keywords, reduce):
        self.reduce, self.video = reduce, None
        if isinstance(frames, (str, os.PathLike)) and is_ser(frames):
            frames = SerVideo(frames, keywords=keywords)
            self._own = True
        else:
            self._own = False
        if isinstance(frames, SerVideo):
            self.video = frames
            self.indices = list(frame_selection(select, len(frames), str(frames.path)))
            self.names = [f"{frames.path.name}[{i}]" for i in self.indices]
            self.shape = frames.shape
            self.meta0 = frames.meta(self.indices[0])
            self._values0 = detector_keywords(self.meta0)
            self._limit0 = _limit(self._values0)
            times = frames.timestamps if frames.timestamps is not None else None
            self._mjd = (None if times is None else np.asarray(times.mjd, float))
            return
        self.keywords = dict(keywords or {})
        if isinstance(frames, (str, os.PathLike, CCDData)) or not hasattr(frames, "__len__"):
            raise TypeError("frames must be a SER video (path or SerVideo) or a sequence of "
                            f"CCDData or FITS paths, got {type(frames).__name__}")
        items = list(frames)
        self.indices = list(frame_selection(select, len(items), "frames")) if items else []
        self.items = [items[i] for i in self.indices]
        if not self.items:
            raise ValueError("stack_frames needs at least one frame")
        for k, item in enumerate(self.items):
            if not isinstance(item, (CCDData, str, os.PathLike)):
                raise TypeError(f"frame {self.indices[k]} is a {type(item).__name__}; give "
                                "CCDData or paths of FITS frames")
        self.names = [Path(item).name if not isinstance(item, CCDData)
                      else str(keyword(item.meta, "FILENAME") or f"frame {i}")
                      for i, item in zip(self.indices, self.items)]
        first = self._read(0)
        self.shape, self.meta0 = first.shape, first.meta

    def __len__(self):
        return len(self.indices)

    def _read(self, k, rows=None) -> CCDData:
        item = self.items[k]
        if isinstance(item, CCDData):
            return item
        ccd = read_bayer_frame(item, rows=rows, pattern=self.keywords.get("BAYERPAT"))
        for key, value in self.keywords.items():
            if key != "BAYERPAT":
                ccd.meta[key] = value
        return ccd

    def saturation(self, meta) -> float | None:
        values = detector_keywords(meta)
        limits = [v for v in (values["saturate"], values["linearity_limit"]) if v is not None]
        return min(limits) if limits else None

    def rows(self, k, lo, hi) -> np.ndarray:
        if self.video is not None:
            raw = self.video.data(self.indices[k], slice(lo, hi))
            data = np.array(raw, dtype=float)
            limit = self._limit0
            if limit is not None and raw.max() >= limit:
                data[data >= limit] = np.nan
            self.video.release(self.indices[k])
            return data
        if isinstance(self.items[k], CCDData):
            ccd = self.items[k]
            data = np.array(ccd.data[lo:hi], dtype=float)
            mask = None if ccd.mask is None else np.asarray(ccd.mask[lo:hi], bool)
        else:
            ccd = self._read(k, rows=slice(lo, hi))
            data = np.array(ccd.data, dtype=float)
            mask = None if ccd.mask is None else np.asarray(ccd.mask, bool)
        limit = self.saturation(ccd.meta)
        if mask is not None:
            data[mask] = np.nan
        if limit is not None:
            data[data >= limit] = np.nan
        return data

    @property
    def as_stored(self) -> bool:
        """Whether the frames are added as the integers stored (a video, not reduced)."""
        return self.video is not None and self.reduce is None

    def add(self, k, total, mask, shift, first):
        """Add frame ``k`` moved by ``shift`` rows into ``total`` (masking its unusable
        pixels and the rows it does not cover in ``mask``): (its `info`, the frame if it
        was read as one)."""
        ny = total.shape[0]
        y0, y1 = max(0, -shift), min(ny, ny - shift)
        mask[:y0] = True
        mask[y1:] = True
        if self.as_stored:  # the integers, added as they are
            raw = self.video.data(self.indices[k], slice(y0 + shift, y1 + shift))
            limit = self._limit0
            if limit is not None and raw.max() >= limit:
                mask[y0:y1] |= raw >= limit
            np.add(total[y0:y1], raw, out=total[y0:y1])
            self.video.release(self.indices[k])
            return self.video_info(k), None
        ccd = self.frame(k)
        if first is not None:
            _check_alike(ccd, first, self.names[k])
        data = np.asarray(ccd.data[y0 + shift:y1 + shift], dtype=float)
        bad = ~np.isfinite(data)
        if ccd.mask is not None:
            bad |= np.asarray(ccd.mask[y0 + shift:y1 + shift], bool)
        limit = self.saturation(ccd.meta)
        if limit is not None:
            bad |= data >= limit
        mask[y0:y1] |= bad
        total[y0:y1] += np.where(bad, 0.0, data) if bad.any() else data
        return _info(ccd.meta), ccd

    def video_info(self, k):
        """The `_info` of video frame ``k`` without building its header."""
        info = dict(self._values0)
        if self._mjd is not None:
            info["mjd"], info["date"] = float(self._mjd[self.indices[k]]), None
        else:
            info["mjd"], info["date"] = keyword(self.meta0, "MJD-OBS"), \
                keyword(self.meta0, "DATE-OBS")
        return info

    def frame(self, k) -> CCDData:
        if self.video is not None:
            ccd = self.video.frame(self.indices[k])
        else:
            ccd = self._read(k)
        return ccd if self.reduce is None else self.reduce(ccd)

    def close(self):
        if self._own:
            self.video.close()


# ---------------------------------------------------------------------- measuring
def _pair_index(shape, centre, reach):
    """(flat index of each pair's first row, rows off the frame, the pairs' offsets from
    ``centre``) of `_straightened` for a frame of ``shape``."""
    ny, nx = shape
    base = np.rint(centre).astype(np.intp)
    k = np.arange(-reach, reach)
    rows = base[None, :] + k[:, None]
    ok = (rows >= 0) & (rows + 1 < ny)
    np.clip(rows, 0, ny - 2, out=rows)
    return rows * nx + np.arange(nx)[None, :], ~ok, rows + 0.5 - centre[None, :]


def _straightened(data, centre, reach, index=None):
    """Pair sums ``d[r] + d[r + 1]`` at rows ``rint(centre) + k`` (k = -reach..reach - 1)
    of every column: (sums, shape (2 reach, columns); the pairs' offsets from ``centre``).
    ``index``: `_pair_index` of the same arguments, computed once for many frames."""
    ny, nx = data.shape
    flat, off, pos = _pair_index(data.shape, centre, reach) if index is None else index
    data = np.ascontiguousarray(data).ravel()
    pairs = data.take(flat) + data.take(flat + nx)
    if off.any():
        pairs[off] = np.nan
    return pairs, pos


def _centroid(profile, pos, sigma, *, peak: bool = False):
    """Background-subtracted centroid (iterated within ±3 sigma of 0, or of the profile's
    peak) of one profile: (offset, flux) or (nan, nan)."""
    ok = np.isfinite(profile)
    if ok.sum() < 6:
        return np.nan, np.nan
    shift = 0.0
    if peak:
        shift = float(pos[np.argmax(np.where(ok, profile, -np.inf))])
    outer = ok & (np.abs(pos - shift) >= 4 * sigma)
    if outer.sum() < 3:
        return np.nan, np.nan
    background = float(np.median(profile[outer]))
    excess = np.where(ok, profile - background, 0.0)
    for _ in range(4):
        inside = np.abs(pos - shift) <= 3 * sigma
        weights = np.clip(excess, 0.0, None) * inside
        if not weights.sum() > 0:
            return np.nan, np.nan
        shift = float(np.sum(weights * pos) / weights.sum())
    return shift, float(np.sum(excess * inside)) / 2.0  # each row is in two pairs


def _bin_flux(pairs, pos, sigma, edges):
    """(background-subtracted flux within ±3 sigma, the background's flux there) of the
    profile of each bin of columns (the straightened pair sums ``pairs`` at offsets
    ``pos``), all bins at once; the background is the mean beyond 4 sigma (each point a
    mean over the bin's columns)."""
    nan = np.isnan(pairs).any()
    width = np.diff(edges)
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows
        if nan:
            profiles = np.stack([np.nanmean(pairs[:, a:b], axis=1)
                                 for a, b in zip(edges[:-1], edges[1:])])
        else:  # the bins' sums in one pass
            profiles = (np.add.reduceat(pairs, edges[:-1], axis=1) / width).T
        offsets = (np.add.reduceat(pos, edges[:-1], axis=1) / width).T
        usable = np.isfinite(profiles)
        outer = usable & (np.abs(offsets) >= 4 * sigma)
        background = (np.sum(np.where(outer, profiles, 0.0), axis=1)
                      / np.count_nonzero(outer, axis=1))
        inner = usable & (np.abs(offsets) <= 3 * sigma)
        excess = np.where(inner, profiles - background[:, None], 0.0)
        flux = np.sum(excess, axis=1) * width  # rows in two pairs, half the columns
        sky = background * np.count_nonzero(inner, axis=1) * width
    bad = (~np.isfinite(background) | (np.count_nonzero(outer, axis=1) < 3)
           | (np.count_nonzero(usable, axis=1) < 6))
    return np.where(bad, np.nan, flux), np.where(bad, np.nan, sky)


def _measure(band, centre, sigma, reach, wide, edges, step, index=None):
    """(offset of the frame's trace from ``centre``, flux in each bin of ``edges``) of the
    rows ``band``; offset NaN when no trace is seen. The trace is looked for ``wide`` rows
    about ``centre`` in every ``step``-th column (an even step: columns of one parity, so
    every pair sum holds the same two colours wherever the trace lies), its flux summed
    ``reach`` rows about it in every other column (times 2); ``index``: the `_pair_index`
    of that search, the same for every frame."""
    sub, sub_centre = band[:, ::step], centre[::step]
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows
        pairs, pos = _straightened(sub, sub_centre, wide, index)
        grid = np.nanmean(pairs, axis=1) if np.isnan(pairs).any() else pairs.mean(axis=1)
    offset, _ = _centroid(grid, np.mean(pos, axis=1), sigma, peak=True)
    if not np.isfinite(offset):
        return np.nan, np.full(len(edges) - 1, np.nan), np.full(len(edges) - 1, np.nan)
    pairs, pos = _straightened(band[:, ::2], centre[::2] + offset, reach)
    return (offset, *_bin_flux(pairs, pos, sigma, edges // 2))


def _reference(frames, trace, band_reach):
    """(centre at every column, sigma) of the trace in the mean of a few frames (or the
    ``trace`` given)."""
    ny, nx = frames.shape
    if isinstance(trace, TraceFit):
        return np.asarray(trace.centre, float), float(trace.sigma)
    if trace is not None:
        centre = np.broadcast_to(np.asarray(trace, dtype=float), (nx,)).copy()
        if not np.all(np.isfinite(centre)) or centre.min() < 0 or centre.max() > ny - 1:
            raise ValueError(f"trace={trace!r} is not a row (or one per column) of the "
                             f"{ny}-row frames")
        picks = [0]
    else:
        picks = np.unique(np.linspace(0, len(frames) - 1, _REFERENCE_FRAMES).astype(int))
    if frames.as_stored:  # a video's integers: their mean (a saturated pixel is bright)
        total = np.zeros((ny, nx), np.uint32)
        for k in picks:
            np.add(total, frames.video.data(frames.indices[int(k)]), out=total)
            frames.video.release(frames.indices[int(k)])
        mean = total / float(len(picks))
    else:
        mean, count = np.zeros((ny, nx)), np.zeros((ny, nx), np.int32)
        for k in picks:
            data = frames.rows(int(k), 0, ny)
            good = ~np.isnan(data)
            np.add(mean, data, out=mean, where=good)
            count += good
        with np.errstate(invalid="ignore", divide="ignore"):
            mean /= count
        mean[count == 0] = np.nan
        del count
    if trace is not None:
        return centre, profile_width(mean, centre, reach=band_reach)
    try:
        found = find_trace(np.where(np.isfinite(mean), mean, np.nan))
    except FrameError as exc:
        raise FrameError(f"no trace found in the mean of frames {list(picks)}: {exc}; give "
                         "trace= (--trace), or register=False (--no-register) to add the "
                         "frames as they are") from None
    return found.centre, found.sigma


@dataclasses.dataclass
class _Measured:
    offset: np.ndarray
    flux: np.ndarray      # total
    bins: np.ndarray      # (frames, bins)
    sky: np.ndarray       # the background's flux in the trace's window, (frames, bins)


def _measure_all(frames, centre, sigma, max_shift, tick):
    ny, nx = frames.shape
    reach = int(np.ceil(6 * sigma)) + 2
    wide = reach + max_shift
    lo = max(int(np.floor(centre.min())) - wide - 2, 0) // 2 * 2
    hi = min(int(np.ceil(centre.max())) + wide + 3, ny)
    edges = np.linspace(0, nx, _N_BINS + 1).astype(int)
    n = len(frames)
    offset, bins = np.full(n, np.nan), np.full((n, _N_BINS), np.nan)
    sky = np.full((n, _N_BINS), np.nan)
    step = 2 * max(1, nx // 512)
    search = centre[::step] - lo
    index = _pair_index((hi - lo, search.size), search, wide)
    for k in range(n):
        offset[k], bins[k], sky[k] = _measure(frames.rows(k, lo, hi), centre - lo, sigma,
                                              reach, wide, edges, step, index)
        tick()
    return _Measured(offset, np.sum(bins, axis=1), bins, sky), edges


def _robust(values):
    med = float(np.median(values))
    return med, 1.4826 * float(np.median(np.abs(values - med)))


def _reject(m, edges, *, max_shift, flux_tolerance, flux_clip, position_clip):
    """Reasons ('' to keep) for every frame, and offsets from the median position."""
    n = m.offset.size
    reasons = ["" for _ in range(n)]
    located = np.isfinite(m.offset)
    for k in np.flatnonzero(~located):
        reasons[k] = "no trace found in the frame"
    if not located.any():
        return reasons, np.zeros(n)
    centre, spread = _robust(m.offset[located])
    offsets = m.offset - centre
    limit = max(position_clip * spread, 2.0)
    for k in np.flatnonzero(located):
        if abs(offsets[k]) > max_shift:
            reasons[k] = (f"trace {offsets[k]:+.1f} px from the median position, more than "
                          f"max_shift = {max_shift} px")
        elif abs(offsets[k]) > limit:
            reasons[k] = (f"trace {offsets[k]:+.1f} px from the median position (> "
                          f"{limit:.1f} px, {position_clip:g} robust sigma)")
        elif not (np.isfinite(m.flux[k]) and m.flux[k] > 0):
            reasons[k] = "no flux measured at the trace"
    found = np.array([not r for r in reasons])
    if not found.any():
        return reasons, offsets
    level, level_spread = _robust(m.flux[found])
    allowed = max(flux_clip * level_spread, flux_tolerance * level)
    ratio = m.bins[found] / m.flux[found][:, None]
    shape, shape_spread = np.median(ratio, axis=0), 1.4826 * np.median(
        np.abs(ratio - np.median(ratio, axis=0)), axis=0)
    shape_allowed = np.maximum(flux_clip * shape_spread, flux_tolerance * shape)
    # a streak along the columns raises the background of a few bins, beside the trace
    # as under it: the background of each bin less the frame's median over the bins
    sky = m.sky[found]
    bump = sky - np.nanmedian(sky, axis=1)[:, None]
    bump_level = np.nanmedian(bump, axis=0)
    bump_spread = 1.4826 * np.nanmedian(np.abs(bump - bump_level), axis=0)
    typical = float(np.median(m.bins[found]))  # a bin's trace flux, over bins and frames
    bump_allowed = np.maximum(flux_clip * bump_spread, flux_tolerance * abs(typical))
    for j, k in enumerate(np.flatnonzero(found)):
        if reasons[k]:
            continue
        if abs(m.flux[k] - level) > allowed:
            reasons[k] = (f"flux {m.flux[k] / level:.0%} of the median (clouds, the star "
                          "out of the slit?)" if m.flux[k] < level else
                          f"flux {m.flux[k] / level:.0%} of the median (a satellite, an "
                          "aircraft?)")
            continue
        off = np.abs(ratio[j] - shape) - shape_allowed
        if np.any(off > 0):
            b = int(np.argmax(off))
            reasons[k] = (f"flux in columns {edges[b]}-{edges[b + 1] - 1} "
                          f"{ratio[j, b] / shape[b]:.0%} of the median share (a satellite, "
                          "a cosmic-ray shower?)")
            continue
        off = np.abs(bump[j] - bump_level) - bump_allowed
        if np.any(off > 0):
            b = int(np.argmax(off))
            reasons[k] = (f"background in columns {edges[b]}-{edges[b + 1] - 1} "
                          f"{bump[j, b] / typical:+.0%} of a bin's trace flux (a satellite, "
                          "an aircraft?)")
    return reasons, offsets


# ------------------------------------------------------------------------------ adding
def _check_alike(ccd, first, name):
    if ccd.shape != first.shape:
        raise FrameError(f"{name} has shape {ccd.shape}, the first frame {first.shape}; "
                         "stack frames of one camera set-up")
    if ccd.unit != first.unit:
        raise FrameError(f"{name} is in {ccd.unit}, the first frame in {first.unit}; "
                         "stack frames in one unit")
    if frame_pattern(ccd) != frame_pattern(first):
        raise FrameError(f"{name} has BAYERPAT {frame_pattern(ccd)}, the first frame "
                         f"{frame_pattern(first)}; stack frames of one camera set-up")
    a, b = detector_keywords(ccd.meta)["gain"], detector_keywords(first.meta)["gain"]
    if (a is None) != (b is None) or (a is not None and abs(a - b) > 1e-6 * b):
        raise FrameError(f"{name} has GAIN {a}, the first frame {b}; stack frames of one "
                         "gain setting")


def _info(meta) -> dict:
    """What the sum's header needs of a frame: its detector values, MJD and date."""
    info = detector_keywords(meta)
    info["mjd"], info["date"] = keyword(meta, "MJD-OBS"), keyword(meta, "DATE-OBS")
    return info


def _sum(frames, keep, shifts, tick):
    """(sum, mask, infos, first frame's meta, unit) of the frames ``keep`` moved by
    ``shifts`` rows: row y of the sum holds row y + shift of each frame; rows some frame
    does not cover are masked. A video's integers are added as integers (exactly, and at
    half the memory traffic of floats)."""
    exact = frames.as_stored and len(keep) * 65535 < 2**32
    total = np.zeros(frames.shape, np.uint32 if exact else np.float64)
    mask = np.zeros(frames.shape, bool)
    first = None
    infos = []
    for k in keep:
        info, ccd = frames.add(k, total, mask, shifts[k], first)
        if first is None and ccd is not None:
            first = ccd
        infos.append(info)
        tick()
    total = total.astype(np.float64) if exact else total
    if first is None:  # a video added as stored
        meta = frames.meta0
        return total, mask, infos, meta, u.Unit(meta.get("BUNIT", "adu"))
    return total, mask, infos, first.meta, first.unit


def _stack_meta(values, first, n):
    meta = fits.Header()
    src = normalised_meta(first, str(keyword(first, "BAYERPAT")))
    for card in (src.cards if isinstance(src, fits.Header) else src.items()):
        key, value = (card.keyword, card.value) if isinstance(src, fits.Header) else card
        if key in ("HISTORY", "COMMENT", "FRAMENUM", "CROPY0", "LINLIMIT", ""):
            continue
        if not isinstance(value, (str, numbers.Number, bool)):
            continue
        if len(key) > 8 or not key.replace("-", "").replace("_", "").isalnum():
            meta["HISTORY"] = f"{key}: {value}"[:72]  # ccdproc's step records
        else:
            meta[key.upper()] = value
    gain, rn = values[0]["gain"], [v["read_noise"] for v in values]
    meta["NCOMBINE"] = (n, "frames added")
    meta["COMBTYPE"] = ("sum", "the frames are summed (registered)")
    if all(r is not None for r in rn):
        rn2 = float(np.mean(np.square(rn)))
        if gain is not None:
            rn2 += (1.0 - 1.0 / n) * gain**2 / 12.0
        meta["RDNOISE"] = (float(np.sqrt(rn2)), "[e-] per frame, with N ADC roundings")
    sat = [frame_limit for frame_limit in (_limit(v) for v in values)]
    if all(s is not None for s in sat):
        meta["SATURATE"] = (n * float(min(sat)), "[adu] N x the frames' (masked there)")
    else:
        meta.remove("SATURATE", ignore_missing=True)
    exptimes = [v["exptime"] for v in values]
    if all(t is not None for t in exptimes):
        meta["EXPTIME"] = (float(np.sum(exptimes)), "[s] sum of the frames' exposures")
    mjd = [v["mjd"] for v in values]
    dates = [v["date"] if v["date"] is not None
             else Time(v["mjd"], format="mjd", scale="utc", precision=6).isot
             if isinstance(v["mjd"], numbers.Real) else None for v in (values[0], values[-1])]
    if all(isinstance(v, numbers.Real) for v in mjd):
        meta["DATE-OBS"] = (dates[0], "UTC, first frame")
        meta["MJD-OBS"] = (float(mjd[0]), "[d] MJD, first frame")
        meta["DATE-END"] = (dates[-1], "UTC, last frame")
        meta["MJD-END"] = (float(mjd[-1]), "[d] MJD, last frame")
        half = (0.5 * np.asarray(exptimes, float) / 86400.0
                if all(t is not None for t in exptimes) else np.zeros(len(mjd)))
        mid = Time(float(np.mean(np.asarray(mjd, float) + half)), format="mjd", scale="utc",
                   precision=6)
        meta["MJD-AVG"] = (float(mid.mjd), "[d] mean mid-exposure")
        meta["DATE-AVG"] = (mid.isot, "UTC, mean mid-exposure")
    return meta


def _limit(values):
    limits = [v for v in (values["saturate"], values["linearity_limit"]) if v is not None]
    return min(limits) if limits else None


def _progress(progress, total):
    """A ``tick()`` and a ``close()`` for ``progress``: None, True (tqdm) or a callable
    ``progress(done, total)``."""
    if progress is None or progress is False:
        return (lambda: None), (lambda: None)
    if callable(progress):
        done = [0]

        def tick():
            done[0] += 1
            progress(done[0], total)

        return tick, (lambda: None)
    try:
        from tqdm import tqdm
    except ImportError:
        return (lambda: None), (lambda: None)
    bar = tqdm(total=total, desc="stacking", unit="frame", leave=False)
    return (lambda: bar.update(1)), bar.close


def stack_frames(frames, *, select=None, reduce=None, keywords: dict | None = None,
                 trace=None, register: bool = True, max_shift: int = 16,
                 flux_tolerance: float = 0.25, flux_clip: float = 5.0,
                 position_clip: float = 5.0, progress=None) -> StackResult:
    """Register and add short exposures of one set-up (see `specutils_colorcal.frames.stack`).

    Parameters
    ----------
    frames : SER video or sequence
        A `~specutils_colorcal.frames.ser.SerVideo` or the path of a ``.ser`` file, or a
        sequence of raw frames (`~astropy.nddata.CCDData` or FITS paths, read with
        `~specutils_colorcal.frames.io.read_bayer_frame`).
    select : slice, range or str, optional
        The frames to use (``slice(10, 200)``, ``"10:200"``); default all.
    reduce : callable, optional
        ``reduce(ccd) -> ccd`` applied to every frame before it is added (bias, dark,
        flat: `~specutils_colorcal.frames.reduce.reduce_frame`); the trace is located on
        the raw frames.
    keywords : dict, optional
        Keywords replacing those of every frame read from a file (``GAIN``, ``RDNOISE``,
        ``EXPTIME``..., which a SER video lacks; ``BAYERPAT`` the pattern to read with),
        see `~specutils_colorcal.frames.ser.SerVideo`.
    trace : float, array or `~specutils_colorcal.extract.trace.TraceFit`, optional
        The reference trace (its row, or one per column); default found.
    register : bool
        False: add the frames as they are, none moved or rejected (darks, flats).
    max_shift : int
        Largest offset (pixels) of a frame's trace from the median kept.
    flux_tolerance : float
        Relative flux difference (total, or in a bin of columns) always tolerated.
    flux_clip, position_clip : float
        Rejection thresholds in robust sigma (1.4826 x the median absolute deviation).
    progress : bool or callable, optional
        True: a tqdm bar (if tqdm is installed); a callable gets ``(done, total)``.

    Returns
    -------
    StackResult

    Raises
    ------
    FrameError
        No trace in the reference, every frame rejected, frames of different shapes,
        units, patterns or gains.

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.nddata import CCDData
    >>> from specutils_colorcal.frames import stack_frames
    >>> rows, cols = np.mgrid[0:64, 0:256]
    >>> def frame(centre, scale=1.0):
    ...     data = 10 + scale * 2000 * np.exp(-0.5 * ((rows - centre) / 2.5) ** 2)
    ...     return CCDData(data, unit="adu", meta={"BAYERPAT": "RGGB", "GAIN": 2.0,
    ...                                             "RDNOISE": 5.0})
    >>> frames = [frame(30), frame(32.2), frame(29.6), frame(31, scale=0.3)]
    >>> result = stack_frames(frames)
    >>> result.table["shift"].tolist(), result.n_combined, result.ccd.meta["NCOMBINE"]
    ([0, 2, 0, 0], 3, 3)
    >>> result.rejected
    [('frame 3', 'flux 30% of the median (clouds, the star out of the slit?)')]
    """
    for name, value in (("max_shift", max_shift),):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 0:
            raise ValueError(f"{name} must be a whole number of pixels >= 0, got {value!r}")
    flux_tolerance = positive_float(flux_tolerance, "flux_tolerance", allow_zero=True)
    flux_clip = positive_float(flux_clip, "flux_clip")
    position_clip = positive_float(position_clip, "position_clip")
    if reduce is not None and not callable(reduce):
        raise TypeError(f"reduce must be a callable ccd -> ccd, got {reduce!r}")
    source = _Frames(frames, select, keywords, reduce)
    try:
        n = len(source)
        tick, close = _progress(progress, 2 * n if register else n)
        try:
            if register:
                centre, sigma = _reference(source, trace, 40)
                measured, edges = _measure_all(source, centre, sigma, int(max_shift), tick)
                reasons, offsets = _reject(measured, edges, max_shift=int(max_shift),
                                           flux_tolerance=flux_tolerance,
                                           flux_clip=flux_clip, position_clip=position_clip)
            else:
                measured = _Measured(np.zeros(n), np.ones(n), np.ones((n, 1)),
                                     np.zeros((n, 1)))
                reasons, offsets = ["" for _ in range(n)], np.zeros(n)
            keep = [k for k in range(n) if not reasons[k]]
            if not keep:
                raise FrameError(f"every one of the {n} frames was rejected (first: "
                                 f"{source.names[0]}: {reasons[0]}); check the frames, or "
                                 "loosen flux_tolerance/position_clip")
            shifts = {k: (2 * int(np.rint(offsets[k] / 2.0)) if register else 0)
                      for k in range(n) if np.isfinite(offsets[k])}
            total, mask, infos, first, unit = _sum(source, keep, shifts, tick)
        finally:
            close()
    finally:
        source.close()
    level = float(np.median(measured.flux[keep])) if register else 1.0
    table = Table({"frame": source.names,
                   "offset": np.where(np.isfinite(offsets), offsets, np.nan),
                   "shift": [shifts.get(k, 0) for k in range(n)],
                   "flux": measured.flux / level if register else np.ones(n),
                   "used": [not r for r in reasons], "reason": reasons})
    meta = _stack_meta(infos, first, len(keep))
    meta["NREJECT"] = (n - len(keep), "frames rejected")
    meta["HISTORY"] = (f"stack_frames: {len(keep)} of {n} frames added"
                       + (", moved by whole CFA periods" if register else ", unregistered"))
    for k, reason in enumerate(reasons):
        if reason:
            LOG.info("%s rejected: %s", source.names[k], reason)
            meta["HISTORY"] = f"rejected {source.names[k]}: {reason}"[:72]
    ccd = CCDData(total, unit=unit, mask=mask if mask.any() else None, meta=meta)
    return StackResult(ccd=ccd, table=table)
