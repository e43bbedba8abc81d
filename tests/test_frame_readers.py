"""One reader, one set of errors: every bad file gets the same answer from every reader of
frames (Bayer, monochrome, calibration frame, bad-pixel mask, rows only, partial read)."""

import builtins
import importlib
import os
import re
import sys

import astropy.units as u
import numpy as np
import pytest
from astropy.io import fits
from astropy.io.fits.hdu.image import Section

from specutils_colorcal import ColorFractionCalibrator
from specutils_colorcal.exceptions import FrameError, UnsafePathError
from specutils_colorcal.frames import (clear_cache, fits_frame_shape, read_bayer_frame,
                                       read_filter_frame, read_for_fit, read_mask,
                                       read_reduced_frame)

SHAPE = (40, 24)


def _image(shape=SHAPE, seed=0):
    return np.random.default_rng(seed).integers(0, 4000, size=shape).astype(np.uint16)


def _write(path, data, **keywords):
    header = fits.Header({"BAYERPAT": "RGGB", "BUNIT": "adu", "EXPTIME": 10.0,
                          "FILTER": "G", **keywords})
    fits.PrimaryHDU(data, header).writeto(path)
    return path


@pytest.fixture(autouse=True)
def _no_cached_frames():
    clear_cache()
    yield
    clear_cache()


@pytest.fixture
def good(tmp_path):
    """A good frame beside the bad file (for the readers that take a calibration file)."""
    return _write(tmp_path / "good.fits", _image())


@pytest.fixture(scope="module")
def calibrator():
    return ColorFractionCalibrator("kai11002-like", [4700, 7000] * u.AA)


READERS = {
    "bayer": lambda path, good, cal: read_bayer_frame(path),
    "bayer-rows": lambda path, good, cal: read_bayer_frame(path, rows=slice(2, 10)),
    "frame-shape": lambda path, good, cal: fits_frame_shape(path),
    "monochrome": lambda path, good, cal: read_filter_frame(path),
    "reduced": lambda path, good, cal: read_reduced_frame(path),
    "bias": lambda path, good, cal: read_reduced_frame(good, bias=path),
    "dark-rows": lambda path, good, cal: read_reduced_frame(good, dark=path,
                                                            rows=slice(4, 20)),
    "flat": lambda path, good, cal: read_reduced_frame(good, flat=path),
    "mask-file": lambda path, good, cal: read_reduced_frame(good, mask=path),
    "mask": lambda path, good, cal: read_mask(path),
    "partial": lambda path, good, cal: read_for_fit(path, cal, rows=slice(8, 16)),
}


def _truncated(path, keep):
    whole = path.with_name("whole.fits")
    _write(whole, _image((400, 300)))
    raw = whole.read_bytes()
    path.write_bytes(raw[:keep(len(raw))])


def _make_unreadable(path, monkeypatch):
    _write(path, _image())
    path.chmod(0)
    if os.geteuid() == 0:  # root reads any file: refuse this one as the OS would
        real_open = builtins.open

        def guarded(file, *args, **kwargs):
            if isinstance(file, (str, os.PathLike)) and os.fspath(file) == str(path):
                raise PermissionError(13, "Permission denied", str(path))
            return real_open(file, *args, **kwargs)

        monkeypatch.setattr(builtins, "open", guarded)


def _make_complex(path, monkeypatch):
    """FITS images always hold numbers: the reader is shown complex pixels instead."""
    _write(path, _image())
    real = Section.__getitem__

    def complex_pixels(self, key):
        values = real(self, key)
        if os.fspath(self.hdu._file.name) == str(path):
            return np.asarray(values).astype(complex)
        return values

    monkeypatch.setattr(Section, "__getitem__", complex_pixels)


#: (case, error, words after the path, how to make the file)
CASES = [
    ("missing", FileNotFoundError, "no such file", lambda p, mp: None),
    ("directory", UnsafePathError, "is a directory, not a regular file", lambda p, mp: p.mkdir()),
    ("unreadable", PermissionError, r"cannot be read \(Permission denied\)", _make_unreadable),
    ("not-fits", FrameError, "not a readable FITS file",
     lambda p, mp: p.write_bytes(b"not a FITS file at all " * 200)),
    ("truncated-data", FrameError, "the FITS file is truncated",
     lambda p, mp: _truncated(p, lambda n: n // 2)),
    ("truncated-after-header", FrameError, "the FITS file is truncated",
     lambda p, mp: _truncated(p, lambda n: 2880)),
    ("no-image", FrameError, r"no 2-D image HDU \(HDUs: PrimaryHDU, BinTableHDU\)",
     lambda p, mp: fits.HDUList([fits.PrimaryHDU(), fits.BinTableHDU.from_columns(
         [fits.Column("a", "E", array=[1.0])])]).writeto(p)),
    ("cube", FrameError, r"HDU 0: .*\(3-D\)", lambda p, mp: _write(p, _image((5, 40, 24)))),
    ("one-d", FrameError, r"HDU 0: .*\(1-D\)", lambda p, mp: _write(p, _image((40,)))),
    ("complex", FrameError, "HDU 0: complex128 data cannot be a", _make_complex),
]


@pytest.mark.parametrize("reader", sorted(READERS))
@pytest.mark.parametrize("case, error, words, make", CASES, ids=[c[0] for c in CASES])
def test_every_reader_gives_the_same_error_naming_the_file(tmp_path, monkeypatch, good,
                                                           calibrator, reader, case, error,
                                                           words, make):
    path = tmp_path / "bad.fits"
    make(path, monkeypatch)
    with pytest.raises(error) as info:
        READERS[reader](path, good, calibrator)
    message = str(info.value)
    assert type(info.value) is error, f"{type(info.value).__name__}: {message}"
    assert message.startswith(str(path)), message  # names the file, first
    assert "\n" not in message
    assert re.search(words, message[len(str(path)):]), message


@pytest.mark.parametrize("reader", ["bayer", "bayer-rows", "monochrome", "bias", "mask",
                                    "partial"])
@pytest.mark.parametrize("cut", [100, 3000], ids=["padding", "last-rows"])
def test_a_truncated_file_is_refused_though_astropy_reads_its_rows(tmp_path, good, calibrator,
                                                                   reader, cut):
    """The end of the file cut off (its padding, or the last rows' pixels too): astropy
    only warns and reads the first rows from it; every reader refuses the file."""
    path = tmp_path / "short.fits"
    _truncated(path, lambda n: n - cut)
    with pytest.warns(Warning, match="truncated"):
        with fits.open(path, memmap=False) as hdul:
            assert np.asarray(hdul[0].section[0:2]).shape == (2, 300)
    with pytest.raises(FrameError, match="short.fits: the FITS file is truncated"):
        READERS[reader](path, good, calibrator)


def test_the_monochrome_reader_keeps_its_behaviour(tmp_path):
    data = _image()
    path = tmp_path / "mono.fits"
    header = fits.Header({"FILTER": "R", "EXPTIME": 5.0, "GAIN": 1.5})
    stored = data.astype(np.float32)
    stored[3, 4] = np.nan  # masked, silently (as before)
    fits.PrimaryHDU(stored, header).writeto(path)
    frame = read_filter_frame(path)
    np.testing.assert_array_equal(frame.data, stored.astype(float))
    assert frame.data.dtype == np.float64 and frame.unit == u.adu
    assert frame.mask.sum() == 1 and frame.mask[3, 4]
    assert frame.meta["FILTER"] == "R" and frame.meta["GAIN"] == 1.5
    # uint16 through BZERO: the counts, not the stored integers; an extension by name
    ext = tmp_path / "ext.fits"
    fits.HDUList([fits.PrimaryHDU(), fits.ImageHDU(data, fits.Header({"BUNIT": "electron"}),
                                                   name="SCI")]).writeto(ext)
    for hdu in (None, 1, "SCI"):
        frame = read_filter_frame(ext, hdu=hdu)
        np.testing.assert_array_equal(frame.data, data.astype(float))
        assert frame.unit == u.electron and "BZERO" not in frame.meta
    with pytest.raises(FrameError, match=r"ext.fits: HDU 0 is not an image with data"):
        read_filter_frame(ext, hdu=0)
    fits.PrimaryHDU(data, fits.Header({"BUNIT": "bananas"})).writeto(tmp_path / "b.fits")
    with pytest.raises(FrameError, match=r"b.fits HDU 0: keyword BUNIT = 'bananas' is not a "
                                         r"unit astropy knows; fix the header$"):
        read_filter_frame(tmp_path / "b.fits")


def test_the_monochrome_reader_returns_rows_top_down_as_the_bayer_reader(tmp_path):
    """A bottom-up monochrome frame (ROWORDER = 'BOTTOM-UP') is flipped, as a Bayer frame
    is, so that rows= and the trace mean the same rows in both modes; a ROWORDER that is
    neither is refused naming the file."""
    data = _image()
    fits.PrimaryHDU(data[::-1], fits.Header({"FILTER": "G", "ROWORDER": "BOTTOM-UP"})
                    ).writeto(tmp_path / "up.fits")
    frame = read_filter_frame(tmp_path / "up.fits")
    np.testing.assert_array_equal(frame.data, data.astype(float))
    assert frame.meta["ROWORDER"] == "TOP-DOWN"
    fits.PrimaryHDU(data, fits.Header({"ROWORDER": "SIDEWAYS"})).writeto(tmp_path / "s.fits")
    with pytest.raises(FrameError, match=r"s.fits.*ROWORDER"):
        read_filter_frame(tmp_path / "s.fits")


def test_a_mask_is_read_in_its_own_type_top_down(tmp_path):
    mask = np.zeros(SHAPE, np.int32)
    mask[2, 3] = -7  # any non-zero value is bad
    mask[30, 1] = 1
    fits.PrimaryHDU(mask[::-1], fits.Header({"ROWORDER": "bottom-up"})).writeto(
        tmp_path / "m.fits")
    out = read_mask(tmp_path / "m.fits")
    assert out.dtype == bool and out.shape == SHAPE
    np.testing.assert_array_equal(out, mask != 0)
    np.testing.assert_array_equal(read_mask(tmp_path / "m.fits", rows=slice(2, 31)),
                                  (mask != 0)[2:31])


def test_the_old_import_path_still_finds_the_moved_names(monkeypatch):
    monkeypatch.delitem(sys.modules, "specutils_colorcal.io", raising=False)
    with pytest.warns(DeprecationWarning, match="specutils_colorcal.io moved"):
        old = importlib.import_module("specutils_colorcal.io")
    from specutils_colorcal.frames import monochrome, raw, reading

    assert old.read_filter_frame is monochrome.read_filter_frame
    assert old.RAW_SUFFIXES is raw.RAW_SUFFIXES and old.ascii_name is reading.ascii_name
    assert old.read_bayer_frame is read_bayer_frame
    assert {"read_filter_frame", "RAW_SUFFIXES", "detector_keywords"} <= set(old.__all__)
