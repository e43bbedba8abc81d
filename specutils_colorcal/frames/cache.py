"""The calibration-file cache: bias, dark, flat and mask files read once per process.

`~specutils_colorcal.frames.calibration.read_reduced_frame` reduces every frame of a
batch with the same master bias, dark, flat and bad-pixel mask; it reads each of them
(the rows asked for) once and keeps it here for the next frame. The cache

* is bounded in bytes: `DEFAULT_LIMIT` (512 MiB: the bias, dark, flat and mask of a
  20-megapixel frame in float64), changed with `set_cache_limit`; the least recently
  used entries go first, and an entry larger than the limit is not kept;
* is keyed by the file's path and state on disk (device, inode, size, modification
  time), so a file rewritten or replaced under its name is read again, and the entry of
  its old state is dropped;
* holds read-only arrays and hands out a new `~astropy.nddata.CCDData` around them (its
  own meta) each time, so no caller can change what the next one gets;
* is cleared by `clear_cache` (in a notebook after remaking a master frame in place
  within the file system's timestamp resolution, or to give the memory back), and
  described by `cache_info`.

Each process has its own: a Dask worker process keeps its calibration frames between
the frames it reduces; ``client.run(specutils_colorcal.frames.clear_cache)`` clears them
all (and ``client.run(set_cache_limit, n)`` bounds them). The cache is safe to use from
several threads (a lock guards it; two threads missing together both read the file).
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import NamedTuple

import numpy as np
from astropy.nddata import CCDData

__all__ = ["DEFAULT_LIMIT", "CacheInfo", "FileCache", "file_state", "clear_cache",
           "cache_info", "set_cache_limit", "CALIBRATION_FILES"]

#: Bytes the calibration-file cache holds at most unless `set_cache_limit` says otherwise.
DEFAULT_LIMIT = 512 * 2**20


class CacheInfo(NamedTuple):
    """What the cache holds and how it served (`cache_info`)."""

    hits: int
    misses: int
    entries: int
    nbytes: int
    limit: int


def file_state(path: str) -> tuple[int, int, int, int] | None:
    """(device, inode, size, modification time in ns) of a file; None when it cannot be
    stat'ed (the reader then raises its own error)."""
    try:
        info = os.stat(path)
    except (OSError, ValueError):
        return None
    return info.st_dev, info.st_ino, info.st_size, info.st_mtime_ns


def _arrays(value) -> list[np.ndarray]:
    if isinstance(value, np.ndarray):
        return [value]
    arrays = [value.data, value.mask]
    if value.uncertainty is not None:
        arrays.append(value.uncertainty.array)
    return [a for a in arrays if isinstance(a, np.ndarray)]


def _frozen(array):
    """``array`` read-only, owning its memory (a view of a buffer that is writable
    elsewhere could be made writable again)."""
    if array is None:
        return None
    array = np.asarray(array)
    if array.base is not None:
        array = array.copy()
    array.flags.writeable = False
    return array


def _freeze(value):
    """What the cache stores of ``value`` (an ndarray or CCDData): its arrays read-only."""
    if isinstance(value, np.ndarray):
        return _frozen(value)
    unc = value.uncertainty
    return CCDData(_frozen(value.data), unit=value.unit, mask=_frozen(value.mask),
                   uncertainty=None if unc is None
                   else unc.__class__(_frozen(unc.array), unit=unc.unit),
                   meta=value.meta, wcs=value.wcs)


def _hand_out(value):
    """What a caller gets: views of the read-only arrays (a view cannot be made writable
    again), in a CCDData of its own with a copy of the meta."""
    if isinstance(value, np.ndarray):
        return value.view()
    unc = value.uncertainty
    return CCDData(value.data.view(), unit=value.unit,
                   mask=None if value.mask is None else value.mask.view(),
                   uncertainty=None if unc is None else unc.__class__(unc.array.view(),
                                                                      unit=unc.unit),
                   meta=value.meta.copy(), wcs=value.wcs)


class FileCache:
    """Values read from files, bounded in bytes, least recently used out first.

    Parameters
    ----------
    limit : int
        Bytes of array data held at most.

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.frames.cache import FileCache
    >>> path = getfixture("tmp_path") / "bias.npy"
    >>> np.save(path, np.zeros((4, 4)))
    >>> cache = FileCache(limit=1024)
    >>> a = cache.get(path, "whole", lambda: np.load(path))
    >>> b = cache.get(path, "whole", lambda: np.load(path))
    >>> a.flags.writeable, cache.info().hits, cache.info().nbytes
    (False, 1, 128)
    """

    def __init__(self, limit: int = DEFAULT_LIMIT):
        self._lock = threading.Lock()
        self._entries: OrderedDict = OrderedDict()  # key -> (value, nbytes)
        self._nbytes = self._hits = self._misses = 0
        self._limit = _limit(limit)

    def get(self, path, key: Hashable, read: Callable[[], object]):
        """The value ``read()`` gives for the file ``path`` in its current state (and
        ``key``: what was read of it), from the cache when it holds it."""
        name = os.path.abspath(os.fspath(path))
        state = file_state(name)
        full = (name, key, state)
        with self._lock:
            found = self._entries.get(full) if state is not None else None
            if found is not None:
                self._entries.move_to_end(full)
                self._hits += 1
                return _hand_out(found[0])
            self._misses += 1
        value = _freeze(read())
        if state is None:
            return _hand_out(value)
        size = sum(a.nbytes for a in _arrays(value))
        with self._lock:
            for old in [k for k in self._entries if k[:2] == (name, key) and k != full]:
                self._drop(old)  # the file's earlier state
            if full not in self._entries and size <= self._limit:
                self._entries[full] = (value, size)
                self._nbytes += size
            self._evict()
        return _hand_out(value)

    def _drop(self, key) -> None:
        _, size = self._entries.pop(key)
        self._nbytes -= size

    def _evict(self) -> None:
        while self._nbytes > self._limit and self._entries:
            self._drop(next(iter(self._entries)))

    def clear(self) -> None:
        """Forget every entry (and the counts)."""
        with self._lock:
            self._entries.clear()
            self._nbytes = self._hits = self._misses = 0

    def info(self) -> CacheInfo:
        with self._lock:
            return CacheInfo(self._hits, self._misses, len(self._entries), self._nbytes,
                             self._limit)

    def set_limit(self, limit: int) -> int:
        """Set the limit (entries beyond it go at once); return the previous one."""
        limit = _limit(limit)
        with self._lock:
            previous, self._limit = self._limit, limit
            self._evict()
        return previous


def _limit(limit) -> int:
    if isinstance(limit, bool) or not isinstance(limit, (int, np.integer)):
        raise TypeError(f"the cache limit must be a whole number of bytes, got {limit!r}")
    if limit < 0:
        raise ValueError(f"the cache limit must be >= 0 bytes (0: keep nothing), got {limit}")
    return int(limit)


#: The process's cache of calibration files (`~specutils_colorcal.frames.calibration`).
CALIBRATION_FILES = FileCache()


def clear_cache() -> None:
    """Forget the calibration frames and masks kept between frames (every one of this
    process), giving their memory back.

    Examples
    --------
    >>> from specutils_colorcal.frames import cache_info, clear_cache
    >>> clear_cache()
    >>> cache_info().entries, cache_info().nbytes
    (0, 0)
    """
    CALIBRATION_FILES.clear()


def cache_info() -> CacheInfo:
    """Hits, misses, entries and bytes of the calibration-file cache, and its limit.

    Examples
    --------
    >>> from specutils_colorcal.frames import cache_info
    >>> cache_info().limit == 512 * 2**20
    True
    """
    return CALIBRATION_FILES.info()


def set_cache_limit(nbytes: int) -> int:
    """Bound the calibration-file cache to ``nbytes`` (0: keep nothing); the least
    recently used entries beyond it are dropped at once. Returns the previous limit.

    Examples
    --------
    >>> from specutils_colorcal.frames import set_cache_limit
    >>> previous = set_cache_limit(2 * 2**30)  # 2 GiB: a 60-megapixel bias, dark and flat
    >>> _ = set_cache_limit(previous)
    """
    return CALIBRATION_FILES.set_limit(nbytes)
