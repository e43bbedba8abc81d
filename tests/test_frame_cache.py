"""The calibration-file cache: bounded in bytes, keyed by the file's state, read-only,
clearable (`specutils_colorcal.frames.cache`)."""

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from astropy.io import fits
from astropy.nddata import CCDData

from specutils_colorcal.frames import (cache_info, clear_cache, read_reduced_frame,
                                       set_cache_limit)
from specutils_colorcal.frames.cache import DEFAULT_LIMIT, FileCache

SHAPE = (16, 12)


@pytest.fixture(autouse=True)
def _empty_cache():
    clear_cache()
    yield
    clear_cache()
    set_cache_limit(DEFAULT_LIMIT)


class Reader:
    """``read()`` for FileCache.get: the file's array, counting the reads."""

    def __init__(self, path):
        self.path, self.count = path, 0

    def __call__(self):
        self.count += 1
        return np.load(self.path)


def _save(path, value, shape=(10, 10)):
    np.save(path, np.full(shape, float(value)))
    return path


def test_the_cache_is_bounded_in_bytes_least_recently_used_out(tmp_path):
    cache = FileCache(limit=3 * 800)  # three 10x10 float64 arrays
    paths = [_save(tmp_path / f"{i}.npy", i) for i in range(4)]
    readers = [Reader(p) for p in paths]
    for path, read in zip(paths[:3], readers):
        cache.get(path, "all", read)
    cache.get(paths[0], "all", readers[0])  # 0 used again: 1 is now the oldest
    cache.get(paths[3], "all", readers[3])
    info = cache.info()
    assert (info.entries, info.nbytes, info.limit) == (3, 2400, 2400)
    assert [r.count for r in readers] == [1, 1, 1, 1]
    for i in (2, 0, 3):  # kept: no read
        assert cache.get(paths[i], "all", readers[i])[0, 0] == float(i)
    assert [r.count for r in readers] == [1, 1, 1, 1]
    assert cache.get(paths[1], "all", readers[1])[0, 0] == 1.0  # read again, 2 out
    cache.get(paths[2], "all", readers[2])
    assert [r.count for r in readers] == [1, 2, 2, 1]
    assert cache.info().nbytes <= 2400
    big = Reader(_save(tmp_path / "big.npy", 9, shape=(20, 20)))  # 3200 bytes > limit
    cache.get(big.path, "all", big)
    cache.get(big.path, "all", big)
    assert big.count == 2 and cache.info().nbytes <= 2400
    assert cache.set_limit(800) == 2400 and cache.info().entries == 1
    cache.clear()
    assert cache.info() == (0, 0, 0, 0, 800)


def test_a_changed_or_replaced_file_is_read_again(tmp_path):
    cache = FileCache()
    path = _save(tmp_path / "bias.npy", 1)
    read = Reader(path)
    assert cache.get(path, "all", read)[0, 0] == 1.0
    state = os.stat(path)
    _save(path, 2)  # rewritten in place, same size: the new modification time tells
    os.utime(path, ns=(state.st_atime_ns, state.st_mtime_ns + 10**9))
    assert cache.get(path, "all", read)[0, 0] == 2.0
    assert read.count == 2 and cache.info().entries == 1  # the old state's entry dropped
    # replaced by another file of the same size and modification time: the inode tells
    other = _save(tmp_path / "other.npy", 3)
    os.utime(other, ns=(state.st_atime_ns, os.stat(path).st_mtime_ns))
    os.replace(other, path)
    assert cache.get(path, "all", read)[0, 0] == 3.0 and read.count == 3
    # another key (other rows) of the same file is another entry
    cache.get(path, ("rows", 0, 4), lambda: np.load(path)[0:4])
    assert cache.info().entries == 2


def test_what_the_cache_hands_out_cannot_change_it(tmp_path):
    cache = FileCache()
    path = _save(tmp_path / "mask.npy", 0)
    array = cache.get(path, "all", Reader(path))
    with pytest.raises(ValueError, match="read-only"):
        array[0, 0] = 5
    with pytest.raises(ValueError):
        array.flags.writeable = True  # a view of a read-only array stays read-only
    frame = CCDData(np.zeros(SHAPE), unit="adu", mask=np.zeros(SHAPE, bool),
                    meta={"EXPTIME": 10.0})
    first = cache.get(path, "frame", lambda: frame)
    with pytest.raises(ValueError, match="read-only"):
        first.data[0, 0] = 99.0
    with pytest.raises(ValueError, match="read-only"):
        first.mask[0, 0] = True
    first.meta["EXPTIME"] = 1.0  # its own meta
    first.data = np.ones(SHAPE)  # and its own CCDData
    again = cache.get(path, "frame", lambda: pytest.fail("read again"))
    assert again is not first and again.meta["EXPTIME"] == 10.0
    assert not again.data.any() and not again.mask.any()


def test_a_bad_limit_is_refused():
    with pytest.raises(TypeError, match="whole number of bytes"):
        set_cache_limit(1.5e8)
    with pytest.raises(ValueError, match=">= 0 bytes"):
        set_cache_limit(-1)


# ------------------------------------------------------------- through read_reduced_frame
@pytest.fixture
def files(tmp_path):
    rng = np.random.default_rng(3)
    raw = rng.integers(1000, 3000, SHAPE).astype(np.uint16)
    fits.PrimaryHDU(raw, fits.Header({"BAYERPAT": "RGGB", "BUNIT": "adu",
                                      "EXPTIME": 30.0})).writeto(tmp_path / "raw.fits")
    fits.PrimaryHDU(np.full(SHAPE, 1000.0, np.float32),
                    fits.Header({"BUNIT": "adu"})).writeto(tmp_path / "bias.fits")
    mask = np.zeros(SHAPE, np.uint8)
    mask[2, 3] = 1
    fits.PrimaryHDU(mask).writeto(tmp_path / "mask.fits")
    return {k: tmp_path / f"{k}.fits" for k in ("raw", "bias", "mask")}, raw


def test_mutating_a_reduced_frame_does_not_change_the_next(files):
    paths, raw = files
    kwargs = {"bias": paths["bias"], "mask": paths["mask"]}
    first = read_reduced_frame(paths["raw"], **kwargs)
    expected_data, expected_mask = first.data.copy(), first.mask.copy()
    np.testing.assert_allclose(expected_data, raw - 1000.0)
    first.data[:] = -1.0  # the caller's frame is writable, and its own
    first.mask[:] = True
    assert cache_info().entries == 2 and cache_info().misses == 2
    second = read_reduced_frame(paths["raw"], **kwargs)
    assert cache_info().hits == 2  # served from the cache
    np.testing.assert_array_equal(second.data, expected_data)
    np.testing.assert_array_equal(second.mask, expected_mask)
    assert second.data.flags.writeable and second.mask.flags.writeable


def test_clear_cache_and_the_limit_through_the_public_functions(files):
    paths, _ = files
    read_reduced_frame(paths["raw"], bias=paths["bias"], mask=paths["mask"])
    info = cache_info()
    assert info.entries == 2 and info.nbytes == SHAPE[0] * SHAPE[1] * (8 + 1)
    clear_cache()
    assert cache_info()[:4] == (0, 0, 0, 0)
    read_reduced_frame(paths["raw"], bias=paths["bias"])
    assert cache_info().misses == 1 and cache_info().entries == 1
    assert set_cache_limit(0) == DEFAULT_LIMIT  # keep nothing
    assert cache_info().entries == 0
    read_reduced_frame(paths["raw"], bias=paths["bias"])
    assert cache_info().entries == 0 and cache_info().misses == 2


def test_threads_share_the_cache(files):
    paths, raw = files
    with ThreadPoolExecutor(4) as pool:
        frames = list(pool.map(lambda _: read_reduced_frame(paths["raw"], bias=paths["bias"]),
                               range(16)))
    for frame in frames:
        np.testing.assert_allclose(frame.data, raw - 1000.0)
    info = cache_info()
    assert info.entries == 1 and info.hits + info.misses == 16 and info.misses <= 4
