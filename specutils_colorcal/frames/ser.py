"""SER videos (colour planetary and astro cameras) as memory-mapped CFA frames.

The SER format (version 3, Grischa Hahn's specification; written by FireCapture,
SharpCap, Genika, oaCapture, INDI, N.I.N.A. plug-ins, read by Siril, AutoStakkert!,
PIPP) is a 178-byte header followed by the frames, uncompressed, and an optional trailer
of one timestamp per frame:

===========  ======  ======================================================================
offset       bytes   field (little-endian integers)
===========  ======  ======================================================================
0            14      FileID ``"LUCAM-RECORDER"``
14           4       LuID (camera series; unused)
18           4       ColorID: 0 mono, 8-11 Bayer RGGB/GRBG/GBRG/BGGR, 16-19 CYYM/YCMY/
                     YMCY/MYYC, 100 RGB, 101 BGR
22           4       LittleEndian: byte order of 16-bit pixels (see below)
26, 30       4, 4    ImageWidth, ImageHeight (pixels)
34           4       PixelDepthPerPlane (bits, 1-16: 1 byte per pixel up to 8, else 2)
38           4       FrameCount
42, 82, 122  40 x 3  Observer, Instrument, Telescope (text)
162, 170     8, 8    DateTime (local), DateTime_UTC: 100-ns ticks since 0001-01-01
178          ...     the frames, top row first, width x height x bytes each
after them   8 x N   optional: the UTC start of every frame (100-ns ticks since 0001-01-01)
===========  ======  ======================================================================

No maintained Python library reads SER as needed here: ``serfilesreader`` (PyPI, 0.0.8)
and ``planetary-system-stacker`` (PyPI, an application) depend on OpenCV and read whole
frames without memory-mapping, byte-order detection or per-frame timestamps; other
readers are scripts in capture and stacking programs. The reader is therefore written
here with numpy.

**Byte order.** The specification says LittleEndian = 1 means little-endian 16-bit
pixels, but several of the first programs to write SER used the flag inverted (0 for
little-endian), and Siril follows them; files of both kinds exist. `SerVideo` therefore
decides from the data: on a few frames spread over the video it compares the two
readings of the 16-bit words. One whose values exceed the declared pixel depth while the
other's do not is wrong; otherwise the reading whose high bytes vary more smoothly
between neighbouring pixels of one colour is right (the low byte of a real image is
noise, its high byte the image's slow variation). Only when the data cannot tell (a
constant image) is the flag used, read as those programs write it (0: little-endian).
``byteorder=`` overrides all of this, and the decision is recorded in every frame's
``HISTORY``.

Frames are read as `~astropy.nddata.CCDData` in ADU (float64, top-down, ``BAYERPAT`` of
the ColorID) with ``DATE-OBS``/``MJD-OBS`` from the frame's timestamp (or the header's
DateTime_UTC when the file has no trailer), ``SATURATE`` the ADC's top, ``INSTRUME``,
``TELESCOP``, ``OBSERVER`` from the header's text and ``FRAMENUM`` the frame's index. A
SER file has no gain, read noise or exposure time: give them as ``keywords=``. A video of
4 GB is never read whole: the frames are a `numpy.memmap`, converted one at a time, and
a frame's pages are dropped from the process's memory once it is read (`SerVideo.release`).
"""

from __future__ import annotations

import mmap
import numbers
import os
import struct
from pathlib import Path

import numpy as np
from astropy import units as u
from astropy.io import fits
from astropy.nddata import CCDData
from astropy.time import Time

from .._utils.files import atomic_output
from ..bayer.pattern import normalised_meta, validate_pattern
from ..exceptions import FrameError
from .reading import ascii_name, checked_path

__all__ = ["SER_COLOR_IDS", "SER_SUFFIXES", "SerVideo", "read_ser", "write_ser", "is_ser",
           "frame_selection", "ticks_to_time", "time_to_ticks"]

SER_SUFFIXES = (".ser",)
_FILE_ID = b"LUCAM-RECORDER"
_HEADER = struct.Struct("<14s7i40s40s40sqq")
HEADER_BYTES = _HEADER.size  # 178

#: ColorID -> (name, CFA pattern of ``data[0:2, 0:2]`` or None where it is no RGB Bayer
#: mosaic).
SER_COLOR_IDS = {0: ("MONO", None), 8: ("BAYER_RGGB", "RGGB"), 9: ("BAYER_GRBG", "GRBG"),
                 10: ("BAYER_GBRG", "GBRG"), 11: ("BAYER_BGGR", "BGGR"),
                 16: ("BAYER_CYYM", None), 17: ("BAYER_YCMY", None),
                 18: ("BAYER_YMCY", None), 19: ("BAYER_MYYC", None),
                 100: ("RGB", None), 101: ("BGR", None)}
_PATTERN_IDS = {pattern: cid for cid, (_, pattern) in SER_COLOR_IDS.items() if pattern}

_REFUSED = {"MONO": "a monochrome video: colour calibration needs a Bayer (RGGB-type) "
                    "camera; for filters in turn use sequential-filter mode with FITS frames",
            "RGB": "already-demosaiced colour (3 planes per pixel): record the raw Bayer "
                   "video instead (turn debayering off in the capture program)",
            "CMY": "a CMY (cyan-magenta-yellow) mosaic, whose colours are not the R, G, B "
                   "of a sensor response file"}

#: 100-ns ticks from 0001-01-01 to 1970-01-01 (the Unix epoch), and to MJD 0.
_TICKS_UNIX = 621_355_968_000_000_000
_MJD_UNIX = 40587
_TICKS_PER_DAY = 864_000_000_000

#: Frames sampled (at most) to decide the byte order, and rows of each.
_SAMPLE_FRAMES, _SAMPLE_ROWS = 5, 64


def is_ser(path) -> bool:
    """Whether ``path`` names a SER video (by its suffix, or its first 14 bytes)."""
    path = Path(path)
    if path.suffix.lower() in SER_SUFFIXES:
        return True
    try:
        with open(path, "rb") as stream:
            return stream.read(len(_FILE_ID)) == _FILE_ID
    except OSError:
        return False


def ticks_to_time(ticks) -> Time | None:
    """SER timestamps (100-ns ticks since 0001-01-01 UTC) as a UTC `~astropy.time.Time`;
    None when every value is 0 (not recorded).

    Examples
    --------
    >>> from specutils_colorcal.frames.ser import ticks_to_time
    >>> ticks_to_time(638_500_000_000_000_000).isot
    '2024-04-29T15:06:40.000000'
    """
    ticks = np.asarray(ticks, dtype=np.int64)
    if not np.any(ticks):
        return None
    days, rest = np.divmod(ticks - _TICKS_UNIX, _TICKS_PER_DAY)
    return Time(days + float(_MJD_UNIX), rest / _TICKS_PER_DAY, format="mjd", scale="utc",
                precision=6)


def time_to_ticks(time) -> np.ndarray:
    """`~astropy.time.Time` -> SER ticks (int64, 100 ns since 0001-01-01 UTC)."""
    mjd = Time(time).utc
    day = np.floor(mjd.jd1 - 2400000.5 + mjd.jd2).astype(np.int64)
    frac = (mjd.jd1 - 2400000.5 - day) + mjd.jd2
    return ((day - _MJD_UNIX) * _TICKS_PER_DAY + _TICKS_UNIX
            + np.rint(frac * _TICKS_PER_DAY).astype(np.int64))


def frame_selection(frames, n_frames: int, source: str = "the video") -> range:
    """The frame indices ``frames`` selects of ``n_frames``: None (all), a slice, a range,
    or a ``"START:STOP[:STEP]"`` text (as ``--frames`` takes it).

    Examples
    --------
    >>> from specutils_colorcal.frames.ser import frame_selection
    >>> frame_selection("10:200", 500), frame_selection(slice(None, None, 100), 500)
    (range(10, 200), range(0, 500, 100))
    """
    if frames is None:
        return range(n_frames)
    if isinstance(frames, str):
        parts = frames.split(":")
        try:
            if len(parts) not in (2, 3):
                raise ValueError
            values = [None if not p.strip() else int(p) for p in parts]
        except ValueError:
            raise ValueError(f"frames={frames!r}: give START:STOP or START:STOP:STEP of the "
                             f"{n_frames} frames, e.g. '10:200'") from None
        frames = slice(*values)
    if isinstance(frames, range):
        frames = slice(frames.start, frames.stop, frames.step)
    if not isinstance(frames, slice):
        raise TypeError(f"frames must be a slice, a range or 'START:STOP', got {frames!r}")
    if frames.step is not None and frames.step <= 0:
        raise ValueError(f"frames={frames!r}: the step must be positive")
    chosen = range(n_frames)[frames]
    if len(chosen) == 0:
        raise ValueError(f"{source}: frames={_slice_text(frames)} selects none of its "
                         f"{n_frames} frames (0:{n_frames})")
    return chosen


def _slice_text(s: slice) -> str:
    text = f"{'' if s.start is None else s.start}:{'' if s.stop is None else s.stop}"
    return text + (f":{s.step}" if s.step not in (None, 1) else "")


def _text(raw: bytes) -> str:
    return ascii_name(raw.split(b"\x00", 1)[0].decode("latin-1")).strip()


def _high_byte_roughness(words: np.ndarray) -> float:
    """Mean step of the high bytes between same-colour neighbours (2 apart)."""
    high = (words >> 8).astype(np.int32)
    steps = [np.abs(np.diff(high[:, ::2], axis=1)), np.abs(np.diff(high[::2], axis=0))]
    return float(sum(s.sum() for s in steps) / max(sum(s.size for s in steps), 1))


class SerVideo:
    """A SER video opened for reading: header checked, frames memory-mapped.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.ser`` file.
    byteorder : {'little', 'big'}, optional
        Byte order of 16-bit pixels; default decided from the data (see the module).
    keywords : dict, optional
        FITS keywords every frame's meta gets, replacing those read (``GAIN``,
        ``RDNOISE``, ``EXPTIME``, ``SATURATE``, ``BUNIT``...: a SER file has none of the
        first three). ``BAYERPAT`` replaces the ColorID's pattern (also of a video
        recorded as MONO by a colour camera).

    Attributes
    ----------
    path : pathlib.Path
    n_frames : int
        Frames in the file (the header's FrameCount).
    shape : tuple of int
        (height, width) of a frame.
    color_id : int
        The header's ColorID; ``pattern`` its CFA pattern.
    bit_depth : int
        PixelDepthPerPlane.
    byteorder : str
        ``'little'`` or ``'big'`` (for 8-bit pixels ``'little'``), and ``byteorder_reason``
        how it was decided.
    observer, instrument, telescope : str
    start_time : `~astropy.time.Time` or None
        DateTime_UTC of the header.
    timestamps : `~astropy.time.Time` or None
        UTC of every frame (the trailer), None without one.

    Raises
    ------
    FrameError
        Not a SER file, a ColorID that is not an RGB Bayer mosaic (named, with what it
        is), a pixel depth outside 1-16, no frames, or a truncated file (the frames it
        holds and the frames its header declares named).

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.frames.ser import SerVideo, write_ser
    >>> path = getfixture("tmp_path") / "video.ser"
    >>> cube = np.random.default_rng(1).integers(0, 4096, (3, 4, 6)).astype(np.uint16)
    >>> _ = write_ser(path, cube, pattern="GRBG", bit_depth=12)
    >>> with SerVideo(path) as video:
    ...     ccd = video.frame(2)
    ...     len(video), video.shape, video.pattern, video.byteorder
    (3, (4, 6), 'GRBG', 'little')
    >>> np.array_equal(ccd.data, cube[2]), ccd.meta["BAYERPAT"], ccd.meta["SATURATE"]
    (True, 'GRBG', 4095)
    """

    def __init__(self, path: str | os.PathLike, *, byteorder: str | None = None,
                 keywords: dict | None = None):
        self.path = checked_path(path, what="SER video")
        self.keywords = _check_keywords(keywords)
        size = self.path.stat().st_size
        with open(self.path, "rb") as stream:
            head = stream.read(HEADER_BYTES)
        if len(head) < HEADER_BYTES or not head.startswith(_FILE_ID):
            raise FrameError(f"{self.path}: not a SER video (no 'LUCAM-RECORDER' header of "
                             f"{HEADER_BYTES} bytes); give a .ser file from a capture program")
        (_, self.lu_id, self.color_id, self._flag, width, height, depth, count, observer,
         instrument, telescope, _local, utc) = _HEADER.unpack(head)
        self.pattern = self._pattern(self.keywords.get("BAYERPAT"))
        if not 1 <= depth <= 16:
            raise FrameError(f"{self.path}: PixelDepthPerPlane = {depth}; a SER video has "
                             "1-16 bits per pixel - the header is corrupt")
        if width < 2 or height < 2:
            raise FrameError(f"{self.path}: frames of {width} x {height} pixels are smaller "
                             "than one 2x2 CFA cell")
        if count <= 0:
            raise FrameError(f"{self.path}: the header declares {count} frames (a capture "
                             "that was interrupted before it closed the file?); nothing to "
                             "read")
        self.bit_depth, self.shape, self.n_frames = depth, (height, width), count
        self._bytes = 1 if depth <= 8 else 2
        frame_bytes = width * height * self._bytes
        end = HEADER_BYTES + count * frame_bytes
        if size < end:
            whole = max(size - HEADER_BYTES, 0) // frame_bytes
            raise FrameError(f"{self.path}: the SER video is truncated: its header declares "
                             f"{count} frames of {width} x {height} x {self._bytes} bytes, the "
                             f"file holds {whole} whole frame{'s' if whole != 1 else ''} "
                             f"({size} of {end} bytes); copy or record it again")
        self.observer, self.instrument, self.telescope = (
            _text(observer), _text(instrument), _text(telescope))
        self.start_time = ticks_to_time(utc) if utc > 0 else None
        self.timestamps = None
        if size >= end + 8 * count:
            trailer = np.fromfile(self.path, dtype="<i8", count=count, offset=end)
            if np.all(trailer > 0):
                self.timestamps = ticks_to_time(trailer)
        self._end = end
        dtype = np.uint8 if self._bytes == 1 else np.dtype("<u2")
        self._words = np.memmap(self.path, dtype=dtype, mode="r", offset=HEADER_BYTES,
                                shape=(count, height, width))
        self._mmap, self._frame_bytes = getattr(self._words, "_mmap", None), frame_bytes
        self.byteorder, self.byteorder_reason = self._decide_byteorder(byteorder)
        if self._bytes == 2 and self.byteorder == "big":
            self._words = self._words.view(np.dtype(">u2"))
        self.saturate = self._saturation()

    # ---------------------------------------------------------------- header
    def _pattern(self, given) -> str:
        name, pattern = SER_COLOR_IDS.get(self.color_id, (None, None))
        if given is not None and name in ("MONO",) + tuple(
                n for n, p in SER_COLOR_IDS.values() if p):
            return validate_pattern(given)  # a colour camera recorded as MONO, say
        if pattern is not None:
            return pattern
        if name is None:
            raise FrameError(f"{self.path}: ColorID {self.color_id} is not a SER colour ID "
                             "(0 mono, 8-11 Bayer RGGB/GRBG/GBRG/BGGR, 16-19 CMY mosaics, "
                             "100/101 RGB/BGR); the header is corrupt")
        kind = "MONO" if name == "MONO" else "RGB" if name in ("RGB", "BGR") else "CMY"
        hint = (" (if the camera is a colour one whose raw video was saved as MONO, give "
                "its pattern: pattern=, --pattern)") if kind == "MONO" else ""
        raise FrameError(f"{self.path}: ColorID {self.color_id} ({name}) is {_REFUSED[kind]}; "
                         f"colour calibration reads Bayer videos, ColorID 8-11{hint}")

    def _decide_byteorder(self, byteorder):
        if byteorder is not None:
            if byteorder not in ("little", "big"):
                raise ValueError(f"byteorder must be 'little' or 'big', got {byteorder!r}")
            if self._bytes == 1:
                return "little", "8-bit pixels: no byte order"
            return byteorder, f"byte order {byteorder}-endian as given"
        if self._bytes == 1:
            return "little", "8-bit pixels: no byte order"
        picks = np.unique(np.linspace(0, self.n_frames - 1, _SAMPLE_FRAMES).astype(int))
        rows = min(self.shape[0], _SAMPLE_ROWS)
        top = (self.shape[0] - rows) // 2 // 2 * 2
        little = np.concatenate([np.asarray(self._words[i, top:top + rows]) for i in picks])
        big = little.byteswap()
        limit = 2**self.bit_depth - 1
        if self.bit_depth < 16:
            over_little, over_big = int((little > limit).sum()), int((big > limit).sum())
            if (over_little == 0) != (over_big == 0):
                order = "little" if over_little == 0 else "big"
                return order, (f"{order}-endian: only that reading fits in the declared "
                               f"{self.bit_depth} bits")
        rough_little, rough_big = _high_byte_roughness(little), _high_byte_roughness(big)
        if abs(rough_little - rough_big) > 0.05 * max(rough_little, rough_big, 1e-12):
            order = "little" if rough_little < rough_big else "big"
            return order, (f"{order}-endian: its high bytes vary smoothly (mean step "
                           f"{min(rough_little, rough_big):.3g} against "
                           f"{max(rough_little, rough_big):.3g})")
        order = "little" if self._flag == 0 else "big"
        return order, (f"{order}-endian from the header's LittleEndian = {self._flag} as "
                       "capture programs write it (0: little-endian); the data could not "
                       "tell")

    def _saturation(self) -> int:
        """The ADC's top: 2**depth - 1, or the word's top when the values exceed it
        (data left-aligned in the 16-bit words)."""
        limit = 2**self.bit_depth - 1
        if self._bytes == 2 and self.bit_depth < 16:
            picks = np.unique(np.linspace(0, self.n_frames - 1, _SAMPLE_FRAMES).astype(int))
            if any(int(np.max(self._words[i])) > limit for i in picks):
                return 65535
        return limit

    # ---------------------------------------------------------------- frames
    def __len__(self) -> int:
        return self.n_frames

    def _index(self, index) -> int:
        if isinstance(index, (bool, np.bool_)) or not isinstance(index, numbers.Integral):
            raise TypeError(f"a frame index must be an integer, got {index!r}")
        i = int(index)
        if not -self.n_frames <= i < self.n_frames:
            raise IndexError(f"{self.path}: frame {i} does not exist; the video has "
                             f"{self.n_frames} frames (0..{self.n_frames - 1})")
        return i % self.n_frames

    def data(self, index: int, rows: slice | None = None) -> np.ndarray:
        """Frame ``index`` (rows ``rows``) as stored: a read-only memory-mapped array of
        integers (no copy)."""
        i = self._index(index)
        return self._words[i] if rows is None else self._words[i, rows]

    def release(self, index: int) -> None:
        """Drop frame ``index``'s pages from this process's memory (the operating system
        keeps them cached): read a frame at a time, a long video never fills the memory
        with mapped pages. `frame` does it after its copy; after `data`, call it when the
        array is no longer used."""
        i = self._index(index)
        if self._mmap is None or not hasattr(mmap, "MADV_DONTNEED"):
            return
        start = HEADER_BYTES + i * self._frame_bytes
        first = start // mmap.PAGESIZE * mmap.PAGESIZE
        try:
            self._mmap.madvise(mmap.MADV_DONTNEED, first, start + self._frame_bytes - first)
        except (OSError, ValueError):
            pass  # only memory use is at stake

    def time(self, index: int) -> Time | None:
        """UTC of frame ``index``: its timestamp, else the header's DateTime_UTC."""
        i = self._index(index)
        return self.timestamps[i] if self.timestamps is not None else self.start_time

    def meta(self, index: int) -> dict:
        """The meta `frame` gives frame ``index`` (no pixels read)."""
        i = self._index(index)
        meta = fits.Header()
        meta["BUNIT"] = "adu"
        meta["SATURATE"] = (self.saturate, "[adu] the ADC's top")
        meta["FRAMENUM"] = (i, "frame index in the SER video (0 first)")
        meta["FILENAME"] = ascii_name(self.path.name)
        for key, value in (("INSTRUME", self.instrument), ("TELESCOP", self.telescope),
                           ("OBSERVER", self.observer)):
            if value:
                meta[key] = value[:68]
        when = self.time(i)
        if when is not None:
            meta["DATE-OBS"] = (when.isot, "UTC, SER timestamp"
                                if self.timestamps is not None else "UTC, SER header")
            meta["MJD-OBS"] = (float(when.mjd), "[d] MJD of DATE-OBS")
            meta["TIMESYS"] = "UTC"
        for key, value in self.keywords.items():
            meta[key] = value
        out = normalised_meta(meta, self.pattern)
        out["HISTORY"] = (f"read_ser: frame {i} of {self.n_frames} in "
                          f"{ascii_name(self.path.name)}, ColorID {self.color_id} "
                          f"({self.pattern}), {self.bit_depth} bits")
        out["HISTORY"] = f"read_ser: {self.byteorder_reason}"[:72]
        if self.timestamps is None:
            out["HISTORY"] = ("read_ser: no per-frame timestamps; DATE-OBS is the header's"
                              if when is not None else "read_ser: no time recorded")
        return out

    def frame(self, index: int, *, rows: slice | None = None) -> CCDData:
        """Frame ``index`` as a float64 `~astropy.nddata.CCDData` in ADU (see the class);
        ``rows`` (a slice of top-down rows with an even start) reads only those."""
        meta = self.meta(index)
        unit = u.Unit(meta.pop("BUNIT", "adu"))
        if rows is not None:
            chosen = range(self.shape[0])[rows]
            if chosen.step != 1 or len(chosen) < 2 or chosen.start % 2:
                raise ValueError(f"rows={rows!r} must select at least 2 consecutive rows "
                                 "from an even row (the CFA pattern stays the frame's)")
            meta["CROPY0"] = chosen.start
        data = np.array(self.data(index, rows), dtype=np.float64)
        self.release(index)
        return CCDData(data, unit=unit, meta=meta)

    def frames(self, frames=None):
        """Iterator over the `frame` of every index ``frames`` selects (see
        `frame_selection`)."""
        for i in frame_selection(frames, self.n_frames, str(self.path)):
            yield self.frame(i)

    def close(self) -> None:
        """Release the memory map."""
        mm = self._mmap
        self._words = self._mmap = None
        if mm is not None:
            try:
                mm.close()
            except (BufferError, ValueError):
                pass  # an array still uses it: freed with the array

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self) -> str:
        return (f"<SerVideo {self.path.name}: {self.n_frames} frames of {self.shape[1]} x "
                f"{self.shape[0]}, {self.pattern}, {self.bit_depth} bits, {self.byteorder}"
                "-endian>")


def _check_keywords(keywords) -> dict:
    if keywords is None:
        return {}
    if not hasattr(keywords, "items"):
        raise TypeError(f"keywords must be a dict of FITS keywords, got {keywords!r}")
    out = {}
    for key, value in keywords.items():
        if not isinstance(key, str) or not 1 <= len(key) <= 8:
            raise ValueError(f"keywords: {key!r} is not a FITS keyword (1-8 characters)")
        if value is not None:
            out[key.upper()] = value
    return out


def read_ser(path: str | os.PathLike, *, byteorder: str | None = None,
             keywords: dict | None = None) -> SerVideo:
    """Open a SER video: `SerVideo` (use it as a context manager).

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.frames.ser import read_ser, write_ser
    >>> path = getfixture("tmp_path") / "video.ser"
    >>> _ = write_ser(path, np.zeros((5, 4, 4), np.uint8) + 7, pattern="BGGR", bit_depth=8)
    >>> with read_ser(path, keywords={"GAIN": 1.5}) as video:
    ...     [f.meta["FRAMENUM"] for f in video.frames("1:5:2")], video.frame(0).meta["GAIN"]
    ([1, 3], 1.5)
    """
    return SerVideo(path, byteorder=byteorder, keywords=keywords)


def _checked_frame(frame, shape, bit_depth: int) -> np.ndarray:
    frame = np.asarray(frame)
    if frame.ndim != 2 or (shape is not None and frame.shape != shape):
        raise ValueError(f"frames must have shape (n, height, width): got a frame of shape "
                         f"{frame.shape}" + ("" if shape is None else f" after {shape}"))
    if frame.dtype.kind not in "ui" or (frame.size and frame.min() < 0):
        raise ValueError("frames must hold non-negative integers")
    if frame.size and int(frame.max()) >= 2**bit_depth:
        raise ValueError(f"frames hold {int(frame.max())}, more than {bit_depth} bits hold")
    return frame


def write_ser(path: str | os.PathLike, frames, *, pattern: str = "RGGB",
              bit_depth: int = 16, byteorder: str = "little", endian_flag: int | None = None,
              timestamps=None, start_time=None, observer: str = "", instrument: str = "",
              telescope: str = "", overwrite: bool = False) -> Path:
    """Write a SER video of Bayer frames (for tests, examples and simulations).

    Parameters
    ----------
    path : str or os.PathLike
        Written to a temporary file and renamed.
    frames : array-like, shape (n, height, width), or an iterable of 2-D frames
        Non-negative integer counts (< 2**bit_depth); an iterable (a generator) is
        written one frame at a time.
    pattern : str
        CFA pattern of every frame's ``[0:2, 0:2]`` (the ColorID written).
    bit_depth : int
        PixelDepthPerPlane, 1-16 (one byte per pixel up to 8).
    byteorder : {'little', 'big'}
        Byte order of 16-bit pixels.
    endian_flag : int, optional
        The LittleEndian header value; default as most capture programs write it
        (0 for little-endian data, 1 for big-endian).
    timestamps : `~astropy.time.Time`, optional
        One per frame: written as the trailer.
    start_time : `~astropy.time.Time`, optional
        DateTime and DateTime_UTC (default the first timestamp, else 0).
    observer, instrument, telescope : str
        Header text (40 characters at most).
    overwrite : bool

    Returns
    -------
    pathlib.Path
    """
    if not isinstance(bit_depth, numbers.Integral) or not 1 <= bit_depth <= 16:
        raise ValueError(f"bit_depth must be 1..16, got {bit_depth!r}")
    if byteorder not in ("little", "big"):
        raise ValueError(f"byteorder must be 'little' or 'big', got {byteorder!r}")
    color_id = _PATTERN_IDS[validate_pattern(pattern)]
    flag = (0 if byteorder == "little" else 1) if endian_flag is None else int(endian_flag)
    ticks = None if timestamps is None else time_to_ticks(timestamps).reshape(-1)
    start = (start_time if start_time is not None
             else None if timestamps is None else Time(timestamps).reshape(-1)[0])
    start_ticks = 0 if start is None else int(time_to_ticks(start).reshape(-1)[0])
    texts = [str(t).encode("latin-1", "replace")[:40]
             for t in (observer, instrument, telescope)]
    dtype = np.uint8 if bit_depth <= 8 else np.dtype("<u2" if byteorder == "little"
                                                     else ">u2")
    shape, n = None, 0
    with atomic_output(path, overwrite=overwrite) as tmp:
        with open(tmp, "wb") as stream:
            stream.write(bytes(HEADER_BYTES))  # written when the frames are counted
            for frame in frames:  # one at a time: a long video is never held whole
                frame = _checked_frame(frame, shape, bit_depth)
                shape = frame.shape
                stream.write(np.ascontiguousarray(frame, dtype=dtype).tobytes())
                n += 1
            if n == 0:
                raise ValueError("frames must hold at least one frame, shape (n, height, "
                                 "width)")
            if ticks is not None:
                if ticks.size != n:
                    raise ValueError(f"give one timestamp per frame ({n}), got {ticks.size}")
                stream.write(ticks.astype("<i8").tobytes())
            stream.seek(0)
            stream.write(_HEADER.pack(_FILE_ID, 0, color_id, flag, shape[1], shape[0],
                                      int(bit_depth), n, *texts, start_ticks, start_ticks))
    return Path(path)
