"""Reading and writing colour-camera frames: FITS conventions, DSLR raw, bad input."""

import itertools
import os

import astropy.units as u
import numpy as np
import pytest
from astropy.io import fits
from astropy.nddata import CCDData, StdDevUncertainty
from numpy.testing import assert_array_equal

from specutils_colorcal.bayer import cfa_labels, crop_bayer, flip_bayer
from specutils_colorcal.detector import detector_keywords
from specutils_colorcal.exceptions import (ColorCalWarning, FrameError, OutputExistsError,
                                           PatternError)
from specutils_colorcal.frames.io import read_bayer_frame, write_bayer_frame
from specutils_colorcal.frames.raw import _frame_from_raw

from _bayer_helpers import (PATTERNS, header_twin, make_dng, reference_labels,
                            write_camera_fits)

DETECTOR = {"GAIN": 3.66, "RDNOISE": 30.0, "SATURATE": 16383.0, "EXPTIME": 12.5}


def _camera_frame(shape, seed=0):
    rng = np.random.default_rng(seed)
    return rng.integers(0, 65535, size=shape).astype(np.uint16)


# ------------------------------------------------------------------------ round trips
@pytest.mark.parametrize("pattern", PATTERNS)
@pytest.mark.parametrize("row_order", ["TOP-DOWN", "BOTTOM-UP"])
@pytest.mark.parametrize("shape", [(6, 8), (7, 9)])
def test_write_read_round_trip(tmp_path, pattern, row_order, shape):
    rng = np.random.default_rng(1)
    ccd = CCDData(rng.normal(100, 5, size=shape), unit="electron",
                  uncertainty=StdDevUncertainty(rng.uniform(1, 2, size=shape)),
                  mask=rng.uniform(size=shape) < 0.2,
                  meta={"BAYERPAT": pattern, **DETECTOR, "OBJECT": "lamp"})
    path = write_bayer_frame(ccd, tmp_path / "f.fits", row_order=row_order)
    with fits.open(path) as hdul:
        assert hdul[0].header["ROWORDER"] == row_order
        stored = hdul[0].data
        assert_array_equal(stored, ccd.data[::-1] if row_order == "BOTTOM-UP" else ccd.data)
    back = read_bayer_frame(path)
    assert_array_equal(back.data, ccd.data)
    assert_array_equal(back.mask, ccd.mask)
    assert_array_equal(back.uncertainty.array, ccd.uncertainty.array)
    assert back.unit == u.electron
    assert back.meta["BAYERPAT"] == pattern and back.meta["ROWORDER"] == "TOP-DOWN"
    assert back.meta["OBJECT"] == "lamp"
    for key, value in DETECTOR.items():
        assert back.meta[key] == value
    assert detector_keywords(back.meta) == {"gain": 3.66, "read_noise": 30.0,
                                            "saturate": 16383.0, "exptime": 12.5,
                                            "linearity_limit": None, "ncombine": None}
    # astropy's own reader agrees on the stored layout
    plain = CCDData.read(path)
    assert_array_equal(plain.mask, ccd.mask[::-1] if row_order == "BOTTOM-UP" else ccd.mask)


@pytest.mark.parametrize("pattern", PATTERNS)
@pytest.mark.parametrize("yoff, xoff", [(0, 0), (0, 1), (1, 0), (1, 1)])
@pytest.mark.parametrize("shape", [(6, 8), (7, 8), (6, 9), (7, 9)])
def test_bottom_up_with_offsets_reads_like_top_down_twin(tmp_path, pattern, yoff, xoff, shape):
    top_down = _camera_frame(shape)
    write_camera_fits(tmp_path / "td.fits", top_down, BAYERPAT=pattern, BUNIT="adu")
    twin = header_twin(pattern, yoff, xoff)
    write_camera_fits(tmp_path / "bu.fits", top_down[::-1], BAYERPAT=twin, XBAYROFF=xoff,
                      YBAYROFF=yoff, ROWORDER="BOTTOM-UP", BUNIT="adu")
    a = read_bayer_frame(tmp_path / "td.fits")
    b = read_bayer_frame(tmp_path / "bu.fits")
    assert_array_equal(a.data, top_down.astype(float))
    assert_array_equal(b.data, a.data)
    assert a.meta["BAYERPAT"] == b.meta["BAYERPAT"] == pattern
    assert (b.meta["XBAYROFF"], b.meta["YBAYROFF"], b.meta["ROWORDER"]) == (0, 0, "TOP-DOWN")
    truth = reference_labels(pattern, shape)
    assert_array_equal(cfa_labels(b.meta["BAYERPAT"], shape), truth)
    assert "rows flipped from BOTTOM-UP" in "".join(b.meta["HISTORY"])


@pytest.mark.parametrize("row_order", ["TOP-DOWN", "BOTTOM-UP"])
def test_crops_and_flips_survive_files(tmp_path, row_order):
    ccd = CCDData(np.arange(63.0).reshape(7, 9), unit="adu", meta={"BAYERPAT": "GRBG"})
    truth = reference_labels("GRBG", (7, 9)).ravel()
    for i, (y0, x0, axis) in enumerate(itertools.product((0, 1), (0, 1), (0, 1))):
        out = flip_bayer(crop_bayer(ccd, y0, 7, x0, 8), axis)
        path = write_bayer_frame(out, tmp_path / f"c{i}.fits", row_order=row_order)
        back = read_bayer_frame(path)
        assert_array_equal(back.data, out.data)
        assert_array_equal(cfa_labels(back.meta["BAYERPAT"], back.shape),
                           truth[back.data.astype(int)])


def test_camera_integers_become_float64_without_wraparound(tmp_path):
    data = np.array([[0, 65535, 40000], [1, 2, 3]], dtype=np.uint16)
    write_camera_fits(tmp_path / "u16.fits", data, BAYERPAT="RGGB", BUNIT="adu")
    with fits.open(tmp_path / "u16.fits") as hdul:
        assert hdul[0].header["BZERO"] == 32768
    ccd = read_bayer_frame(tmp_path / "u16.fits")
    assert ccd.data.dtype == np.float64
    assert_array_equal(ccd.data, data.astype(float))
    assert "BZERO" not in ccd.meta and "BITPIX" not in ccd.meta


# ----------------------------------------------------------------------- conventions
def test_unit_sources(tmp_path):
    data = _camera_frame((4, 4))
    write_camera_fits(tmp_path / "e.fits", data, BAYERPAT="RGGB", BUNIT="electron")
    write_camera_fits(tmp_path / "none.fits", data, BAYERPAT="RGGB")
    write_camera_fits(tmp_path / "bad.fits", data, BAYERPAT="RGGB", BUNIT="bananas")
    assert read_bayer_frame(tmp_path / "e.fits").unit == u.electron
    with pytest.warns(ColorCalWarning, match="none.fits.*no BUNIT.*adu") as record:
        assert read_bayer_frame(tmp_path / "none.fits").unit == u.adu
    assert record[0].filename == __file__
    assert read_bayer_frame(tmp_path / "none.fits", unit="electron").unit == u.electron
    assert read_bayer_frame(tmp_path / "none.fits", unit=u.ct).unit == u.ct
    with pytest.raises(FrameError, match="bad.fits.*BUNIT = 'bananas'"):
        read_bayer_frame(tmp_path / "bad.fits")
    with pytest.raises(ValueError, match="unit='parsec per potato'"):
        read_bayer_frame(tmp_path / "e.fits", unit="parsec per potato")
    with pytest.raises(TypeError, match="unit must be"):
        read_bayer_frame(tmp_path / "e.fits", unit=3)


def test_nonfinite_pixels_are_masked_with_a_count(tmp_path):
    data = np.ones((4, 6), np.float32)
    data[0, 1], data[2, 2], data[3, 5] = np.nan, np.inf, -np.inf
    write_camera_fits(tmp_path / "nan.fits", data, BAYERPAT="BGGR", BUNIT="adu")
    with pytest.warns(ColorCalWarning, match="3 NaN or infinite pixels masked") as record:
        ccd = read_bayer_frame(tmp_path / "nan.fits")
    assert record[0].filename == __file__  # points at the caller
    assert ccd.mask.sum() == 3 and ccd.mask[0, 1] and ccd.mask[3, 5]
    clean = tmp_path / "clean.fits"
    write_camera_fits(clean, np.ones((4, 6)), BAYERPAT="BGGR", BUNIT="adu")
    assert read_bayer_frame(clean).mask is None


def test_meta_history_and_pattern_override(tmp_path):
    write_camera_fits(tmp_path / "f.fits", _camera_frame((4, 6)), BAYERPAT="RGGB",
                      XBAYROFF=1, BUNIT="adu", **DETECTOR)
    ccd = read_bayer_frame(tmp_path / "f.fits")
    assert ccd.meta["BAYERPAT"] == "GRBG"
    assert ccd.meta["FILENAME"] == "f.fits"
    assert "read_bayer_frame: f.fits HDU 0, BAYERPAT GRBG" in "".join(ccd.meta["HISTORY"])
    assert read_bayer_frame(tmp_path / "f.fits", pattern="BGGR").meta["BAYERPAT"] == "GBRG"


def test_first_image_extension_and_hdu_choice(tmp_path):
    data = _camera_frame((4, 6))
    hdr = fits.Header({"BAYERPAT": "GBRG", "BUNIT": "adu"})
    table = fits.BinTableHDU.from_columns([fits.Column("a", "E", array=[1.0])])
    fits.HDUList([fits.PrimaryHDU(header=fits.Header({"GAIN": 2.0})), table,
                  fits.ImageHDU(data, hdr, name="SCI")]).writeto(tmp_path / "ext.fits")
    ccd = read_bayer_frame(tmp_path / "ext.fits")
    assert_array_equal(ccd.data, data)
    assert ccd.meta["GAIN"] == 2.0 and ccd.meta["BAYERPAT"] == "GBRG"
    assert_array_equal(read_bayer_frame(tmp_path / "ext.fits", hdu="SCI").data, data)
    assert_array_equal(read_bayer_frame(tmp_path / "ext.fits", hdu=2).data, data)
    with pytest.raises(FrameError, match="ext.fits: HDU 1 is not an image"):
        read_bayer_frame(tmp_path / "ext.fits", hdu=1)
    with pytest.raises(FrameError, match="no HDU 'NOPE'"):
        read_bayer_frame(tmp_path / "ext.fits", hdu="NOPE")
    with pytest.raises(TypeError, match="hdu must be"):
        read_bayer_frame(tmp_path / "ext.fits", hdu=1.5)


def test_unknown_suffix_is_sniffed(tmp_path):
    path = tmp_path / "frame.img"
    data = _camera_frame((4, 6))
    write_camera_fits(path, data, BAYERPAT="GBRG", BUNIT="adu", **DETECTOR)
    ccd = read_bayer_frame(path)  # FITS by its first bytes, not by its name
    assert_array_equal(ccd.data, data)
    assert ccd.meta["BAYERPAT"] == "GBRG" and ccd.meta["GAIN"] == DETECTOR["GAIN"]
    assert "HDU 0" in "".join(ccd.meta["HISTORY"])


# -------------------------------------------------------------------------- bad input
def _one_line(info):
    assert "\n" not in str(info.value)
    return str(info.value)


def test_truncated_and_corrupt_fits(tmp_path):
    good = tmp_path / "good.fits"
    write_camera_fits(good, _camera_frame((100, 120)), BAYERPAT="RGGB", BUNIT="adu")
    raw = good.read_bytes()
    (tmp_path / "half.fits").write_bytes(raw[:len(raw) // 2])
    (tmp_path / "header.fits").write_bytes(raw[:2880])
    (tmp_path / "junk.fits").write_bytes(b"not a FITS file at all " * 200)
    for name in ("half.fits", "header.fits"):
        with pytest.raises(FrameError, match=f"{name}.*truncated") as info:
            read_bayer_frame(tmp_path / name)
        _one_line(info)
    with pytest.raises(FrameError, match="junk.fits: not a readable FITS file") as info:
        read_bayer_frame(tmp_path / "junk.fits")
    _one_line(info)


def test_no_image_hdu(tmp_path):
    table = fits.BinTableHDU.from_columns([fits.Column("a", "E", array=[1.0])])
    fits.HDUList([fits.PrimaryHDU(), table]).writeto(tmp_path / "tab.fits")
    with pytest.raises(FrameError, match="tab.fits: no 2-D image HDU") as info:
        read_bayer_frame(tmp_path / "tab.fits")
    _one_line(info)


@pytest.mark.parametrize("shape, words", [
    ((5, 8, 10), "3-D.*cube"), ((3, 8, 10), "already-demosaiced RGB"),
    ((8, 10, 3), "already-demosaiced RGB"), ((10,), "1-D"), ((1, 10), "smaller than one 2x2")])
def test_cube_rgb_and_thin_images(tmp_path, shape, words):
    path = tmp_path / "img.fits"
    write_camera_fits(path, np.zeros(shape, np.uint16), BAYERPAT="RGGB", BUNIT="adu")
    with pytest.raises(FrameError, match=f"img.fits HDU 0: .*{words}") as info:
        read_bayer_frame(path)
    _one_line(info)


@pytest.mark.parametrize("keywords, error, words", [
    ({}, FrameError, "no BAYERPAT keyword.*pattern='RGGB'"),
    ({"BAYERPAT": "MONO"}, FrameError, "monochrome"),
    ({"BAYERPAT": "RGBW"}, PatternError, "BAYERPAT.*not supported"),
    ({"BAYERPAT": "GGRB"}, PatternError, "BAYERPAT.*unknown CFA pattern"),
    ({"BAYERPAT": "RGGB", "XBAYROFF": "x"}, FrameError, "XBAYROFF = 'x'"),
    ({"BAYERPAT": "RGGB", "ROWORDER": "SIDEWAYS"}, FrameError, "ROWORDER = 'SIDEWAYS'"),
    ({"BAYERPAT": "RGGB", "GAIN": -1.0}, FrameError, "GAIN = -1.0"),
    ({"BAYERPAT": "RGGB", "RDNOISE": "lots"}, FrameError, "RDNOISE = 'lots'"),
])
def test_bad_keywords(tmp_path, keywords, error, words):
    path = tmp_path / "kw.fits"
    write_camera_fits(path, _camera_frame((4, 4)), BUNIT="adu", **keywords)
    with pytest.raises(error, match=f"kw.fits HDU 0: .*{words}") as info:
        read_bayer_frame(path)
    _one_line(info)


def test_missing_bayerpat_with_pattern_argument(tmp_path):
    path = tmp_path / "nopat.fits"
    write_camera_fits(path, _camera_frame((4, 4)), BUNIT="adu")
    assert read_bayer_frame(path, pattern="gbrg").meta["BAYERPAT"] == "GBRG"
    with pytest.raises(PatternError, match="pattern='XTRANS'"):
        read_bayer_frame(path, pattern="XTRANS")


def test_bool_and_complex_frames_cannot_be_written(tmp_path):
    for data, words in ((np.zeros((4, 4), bool), "boolean"), (np.zeros((4, 4), complex),
                                                              "complex")):
        with pytest.raises(FrameError, match=words):
            write_bayer_frame(CCDData(data, unit="adu", meta={"BAYERPAT": "RGGB"}),
                              tmp_path / "x.fits")
    assert not (tmp_path / "x.fits").exists()


def test_path_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.fits: no such file"):
        read_bayer_frame(tmp_path / "missing.fits")
    with pytest.raises(TypeError, match="path must be"):
        read_bayer_frame(42)


# --------------------------------------------------------------------------- writing
def test_write_is_atomic_and_refuses_overwrite(tmp_path):
    ccd = CCDData(np.ones((4, 4)), unit="adu", meta={"BAYERPAT": "RGGB"})
    path = write_bayer_frame(ccd, tmp_path / "out.fits")
    first = path.read_bytes()
    doubled = CCDData(ccd.data * 2, unit="adu", meta=ccd.meta)
    with pytest.raises(OutputExistsError, match="overwrite"):
        write_bayer_frame(doubled, path)
    assert path.read_bytes() == first
    write_bayer_frame(doubled, path, overwrite=True)
    assert read_bayer_frame(path).data[0, 0] == 2.0
    assert sorted(os.listdir(tmp_path)) == ["out.fits"]
    with pytest.raises(FrameError, match="row_order"):
        write_bayer_frame(ccd, tmp_path / "o2.fits", row_order="LEFT")
    with pytest.raises(TypeError, match="overwrite"):
        write_bayer_frame(ccd, tmp_path / "o3.fits", overwrite="yes")
    with pytest.raises(TypeError, match="CCDData"):
        write_bayer_frame(np.ones((4, 4)), tmp_path / "o4.fits")


def test_write_resolves_bottom_up_meta(tmp_path):
    # a CCDData as astropy reads a BOTTOM-UP file: rows as stored, keywords kept
    stored = np.arange(30.0).reshape(5, 6)
    ccd = CCDData(stored, unit="adu", meta={"BAYERPAT": "RGGB", "ROWORDER": "BOTTOM-UP",
                                            "YBAYROFF": 1})
    back = read_bayer_frame(write_bayer_frame(ccd, tmp_path / "w.fits"))
    truth = reference_labels("RGGB", (5, 6), 1, 0)[::-1].ravel()
    assert_array_equal(cfa_labels(back.meta["BAYERPAT"], back.shape),
                       truth[back.data.astype(int)])


# ---------------------------------------------------------------- detector keywords
def test_detector_keywords_values_and_errors():
    assert detector_keywords({}) == dict.fromkeys(("gain", "read_noise", "saturate",
                                                   "linearity_limit", "ncombine",
                                                   "exptime"))
    assert detector_keywords(None)["gain"] is None
    out = detector_keywords(fits.Header({"GAIN": "1.5", "RDNOISE": 0, "EXPTIME": 0}))
    assert out == {"gain": 1.5, "read_noise": 0.0, "saturate": None, "exptime": 0.0,
                   "linearity_limit": None, "ncombine": None}
    assert detector_keywords({"gain": 2})["gain"] == 2.0
    for meta, key in [({"GAIN": 0}, "GAIN"), ({"SATURATE": np.nan}, "SATURATE"),
                      ({"EXPTIME": -1}, "EXPTIME"), ({"RDNOISE": True}, "RDNOISE"),
                      ({"GAIN": "abc"}, "GAIN"), ({"GAIN": [1]}, "GAIN")]:
        with pytest.raises(FrameError, match=f"keyword {key} = .* must be a finite number"):
            detector_keywords(meta)
    with pytest.raises(TypeError, match="meta"):
        detector_keywords(3)


# --------------------------------------------------------------------------- DSLR raw
@pytest.fixture(scope="module")
def dng_tools():
    pytest.importorskip("rawpy")
    pytest.importorskip("tifffile")


def _raw_truth_labels(pattern, full_shape, margin):
    """Label of every pixel of the full raw array, the CFA anchored at the ActiveArea."""
    top, left = margin
    return reference_labels(pattern, full_shape, (-top) % 2, (-left) % 2)


@pytest.mark.parametrize("pattern", PATTERNS)
@pytest.mark.parametrize("margin", [(0, 0), (1, 0), (0, 1), (1, 1), (3, 2)])
@pytest.mark.parametrize("shape", [(24, 26), (25, 27)])
def test_dng_frames(tmp_path, dng_tools, pattern, margin, shape):
    black = (60, 61, 62, 63)
    full = make_dng(tmp_path / "f.dng", pattern, shape, margin, black=black, white=4000)
    ccd = read_bayer_frame(tmp_path / "f.dng")
    top, left = ccd.meta["RAWYOFF"], ccd.meta["RAWXOFF"]
    ny, nx = ccd.shape
    assert top >= margin[0] and left >= margin[1]
    assert top + ny <= margin[0] + shape[0] and left + nx <= margin[1] + shape[1]
    truth = _raw_truth_labels(pattern, full.shape, margin)[top:top + ny, left:left + nx]
    labels = cfa_labels(ccd.meta["BAYERPAT"], ccd.shape)
    assert_array_equal(labels, truth)
    # the black level rawpy reports for each pixel's colour was subtracted
    import rawpy
    with rawpy.imread(str(tmp_path / "f.dng")) as raw:
        per_channel = np.array(raw.black_level_per_channel)
        colors = raw.raw_colors_visible.copy()
    assert ccd.data.dtype == np.float64
    assert_array_equal(ccd.data, full[top:top + ny, left:left + nx] - per_channel[colors])
    if margin == (0, 0):  # BlackLevel cell anchored at data[0, 0]: positional truth
        assert_array_equal(ccd.data[:2, :2],
                           full[:2, :2] - np.array(black).reshape(2, 2))
    assert ccd.meta["SATURATE"] == 4000 - 63 and ccd.meta["WHITELVL"] == 4000
    assert ccd.unit == u.adu
    assert sorted(ccd.meta[f"BLACK{c}"] for c in ("R", "G1", "G2", "B")) == list(black)
    assert "raw_image_visible" in "".join(ccd.meta["HISTORY"])


def test_raw_with_an_unknown_suffix_is_sniffed(tmp_path, dng_tools):
    make_dng(tmp_path / "f.dng", "GRBG", (24, 26), (1, 0))
    (tmp_path / "f.img").write_bytes((tmp_path / "f.dng").read_bytes())
    named, sniffed = read_bayer_frame(tmp_path / "f.dng"), read_bayer_frame(tmp_path / "f.img")
    assert_array_equal(sniffed.data, named.data)  # through rawpy (TIFF magic), not FITS
    for key in ("BAYERPAT", "RAWXOFF", "RAWYOFF", "SATURATE", "WHITELVL"):
        assert sniffed.meta[key] == named.meta[key]
    assert "raw_image_visible" in "".join(sniffed.meta["HISTORY"])


def test_dng_pattern_override_warns(tmp_path, dng_tools):
    make_dng(tmp_path / "f.dng", "RGGB", (24, 26), (0, 0))
    assert read_bayer_frame(tmp_path / "f.dng", pattern="RGGB").meta["BAYERPAT"] == "RGGB"
    with pytest.warns(ColorCalWarning, match="pattern='BGGR' overrides the file's RGGB") as rec:
        assert read_bayer_frame(tmp_path / "f.dng", pattern="BGGR").meta["BAYERPAT"] == "BGGR"
    assert rec[0].filename == __file__
    with pytest.raises(ValueError, match="hdu= applies to FITS"):
        read_bayer_frame(tmp_path / "f.dng", hdu=0)


def test_corrupt_raw_file(tmp_path, dng_tools):
    (tmp_path / "bad.nef").write_bytes(b"\x00" * 5000)
    with pytest.raises(FrameError, match="bad.nef: rawpy cannot read") as info:
        read_bayer_frame(tmp_path / "bad.nef")
    _one_line(info)


class FakeRaw:
    """The attributes of an open ``rawpy.RawPy`` the reader uses."""

    def __init__(self, visible, raw_pattern, color_desc=b"RGBG", black=(0, 0, 0, 0),
                 white=1000, colors=None):
        self.raw_image_visible = visible
        self.raw_pattern = raw_pattern
        self.color_desc = color_desc
        self.black_level_per_channel = list(black)
        self.white_level = white
        if colors is not None:
            self.raw_colors_visible = colors


def test_fake_raw_object_paths():
    visible = np.arange(24, dtype=np.uint16).reshape(4, 6)
    good = FakeRaw(visible, np.array([[2, 3], [1, 0]]), black=(10, 20, 30, 40))
    ccd = _frame_from_raw(good, "cam.cr2", None, None)
    assert ccd.meta["BAYERPAT"] == "BGGR"
    assert ccd.data[0, 0] == 0 - 30 and ccd.data[1, 1] == 7 - 10
    visible[0, 0] = 999  # the frame holds its own copy
    assert ccd.data[0, 0] == -30
    xtrans = FakeRaw(visible, np.zeros((6, 6), int))
    with pytest.raises(PatternError, match="cam.raf: a 6x6 .*X-Trans.*not supported"):
        _frame_from_raw(xtrans, "cam.raf", None, None)
    with pytest.raises(FrameError, match="monochrome"):
        _frame_from_raw(FakeRaw(visible, None), "mono.dng", None, None)
    with pytest.raises(PatternError, match="GMCY"):
        _frame_from_raw(FakeRaw(visible, np.array([[0, 1], [2, 3]]), b"GMCY"), "c.crw",
                        None, None)
    with pytest.raises(FrameError, match="already-demosaiced RGB"):
        _frame_from_raw(FakeRaw(np.zeros((4, 6, 3)), np.array([[0, 1], [3, 2]])), "lin.dng",
                        None, None)
    irregular = np.tile(np.array([[0, 1], [3, 2]]), (2, 3))
    irregular[2, 2] = 2
    with pytest.raises(PatternError, match="2x2 period"):
        _frame_from_raw(FakeRaw(visible, np.array([[0, 1], [3, 2]]), colors=irregular),
                        "odd.arw", None, None)


@pytest.mark.parametrize("row_order", ["TOP-DOWN", "BOTTOM-UP"])
@pytest.mark.parametrize("rows", [slice(3, 11), slice(0, 2), slice(5, None)])
def test_reading_rows_equals_cropping_the_whole_frame(tmp_path, row_order, rows):
    rng = np.random.default_rng(7)
    data = rng.integers(0, 1000, (13, 10)).astype(float)
    mask = rng.random((13, 10)) < 0.1
    ccd = CCDData(data, unit="adu", mask=mask, uncertainty=StdDevUncertainty(np.sqrt(data)),
                  meta={"BAYERPAT": "GBRG", "GAIN": 2.0})
    path = tmp_path / "frame.fits"
    write_bayer_frame(ccd, path, row_order=row_order)
    whole = read_bayer_frame(path)
    part = read_bayer_frame(path, rows=rows)
    y0, y1, _ = rows.indices(13)
    expected = crop_bayer(whole, y0, y1, 0, 10)
    np.testing.assert_array_equal(part.data, expected.data)
    np.testing.assert_array_equal(part.mask, expected.mask)
    np.testing.assert_array_equal(part.uncertainty.array, expected.uncertainty.array)
    assert part.meta["BAYERPAT"] == expected.meta["BAYERPAT"]
    assert part.meta["CROPY0"] == y0


def test_reading_rows_rejects_bad_selections(tmp_path):
    path = tmp_path / "frame.fits"
    write_bayer_frame(CCDData(np.ones((6, 6)), unit="adu", meta={"BAYERPAT": "RGGB"}), path)
    with pytest.raises(ValueError, match="at least 2 consecutive rows"):
        read_bayer_frame(path, rows=slice(0, 6, 2))
    with pytest.raises(TypeError, match="slice"):
        read_bayer_frame(path, rows=[1, 2])
