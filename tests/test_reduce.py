"""Calibration frames (`specutils_colorcal.frames.reduce`) and a raw frame read from disk with
them applied (`specutils_colorcal.frames.calibration`)."""

import astropy.units as u
import numpy as np
import pytest
from astropy.io import fits
from astropy.nddata import CCDData

from specutils_colorcal.frames.calibration import read_mask, read_reduced_frame
from specutils_colorcal.exceptions import FrameError
from specutils_colorcal.frames.reduce import bad_pixel_mask, reduce_frame, remove_pedestal

SHAPE = (20, 30)
BIAS, DARK_RATE = 1000.0, 3.0  # ADU, ADU/s


def _frame(data, **meta):
    meta.setdefault("BAYERPAT", "RGGB")
    return CCDData(np.asarray(data), unit="adu", meta=meta)


def _tint():
    """A per-colour factor of an RGGB mosaic: R 2.0, G 1.0 (both greens), B 0.5."""
    rows, cols = np.indices(SHAPE)
    return np.where(rows % 2 == 0, np.where(cols % 2 == 0, 2.0, 1.0),
                    np.where(cols % 2 == 0, 1.0, 0.5))


# ------------------------------------------------------------------ PEDESTAL
@pytest.mark.parametrize("value", [-100, 100, -100.0, "100"])
def test_remove_pedestal_both_sign_conventions(value):
    raw = _frame(np.full(SHAPE, 150, np.uint16), PEDESTAL=value, SATURATE=65535,
                 LINLIMIT=50000.0)
    out = remove_pedestal(raw)
    assert out.data.dtype == np.float64
    np.testing.assert_array_equal(out.data, 50.0)
    assert out.meta["SATURATE"] == 65435.0 and out.meta["LINLIMIT"] == 49900.0
    assert out.meta["PEDESTAL"] == 0 and "remove_pedestal: 100 subtracted" in str(
        out.meta["HISTORY"])
    # the input is untouched, and a second call removes nothing more
    assert raw.data.dtype == np.uint16 and raw.data[0, 0] == 150
    assert raw.meta["PEDESTAL"] == value and raw.meta["SATURATE"] == 65535
    np.testing.assert_array_equal(remove_pedestal(out).data, 50.0)


def test_remove_pedestal_without_one_is_a_float_copy_and_refuses_a_bad_value():
    raw = _frame(np.arange(6, dtype=np.uint16).reshape(2, 3))
    out = remove_pedestal(raw)
    assert out is not raw and out.data.dtype == np.float64
    np.testing.assert_array_equal(out.data, raw.data)
    out.data[0, 0] = 99.0
    assert raw.data[0, 0] == 0  # a copy, not a view
    with pytest.raises(FrameError, match="PEDESTAL = 'abc' is not a number"):
        remove_pedestal(_frame(np.zeros(SHAPE), PEDESTAL="abc"))
    with pytest.raises(TypeError, match="CCDData"):
        remove_pedestal(np.zeros(SHAPE))


# ------------------------------------------------------------------ reduce_frame
def test_reduce_frame_bias_dark_flat_and_mask(rng):
    signal = 200.0 * _tint()  # a lamp's colours
    prnu = rng.uniform(0.9, 1.1, SHAPE)  # pixel-to-pixel response
    exptime = 20.0
    raw_data = BIAS + DARK_RATE * exptime + signal * prnu
    raw = _frame(raw_data, EXPTIME=exptime)
    bias = CCDData(np.full(SHAPE, BIAS), unit="adu")
    dark = CCDData(np.full(SHAPE, DARK_RATE * 60.0), unit="adu", meta={"EXPTIME": 60.0})
    rows, cols = np.indices(SHAPE)
    lamp = np.array([[1.3, 0.8], [0.8, 0.4]])[rows % 2, cols % 2]  # the flat lamp's colours
    flat = CCDData(5000.0 * lamp * prnu, unit="adu")
    mask = np.zeros(SHAPE, int)
    mask[3, 4] = 7  # non-zero = bad
    raw.mask = np.zeros(SHAPE, bool)
    raw.mask[5, 5] = True
    copies = [x.data.copy() for x in (raw, bias, dark, flat)] + [mask.copy()]
    out = reduce_frame(raw, bias=bias, dark=dark, flat=flat, mask=mask)
    # per colour the PRNU is gone and the lamp's colours kept (R/G = 2, B/G = 0.5),
    # whatever the flat lamp's colours: out = signal * mean of the colour's PRNU
    for p in (0, 1):
        for q in (0, 1):
            plane = out.data[p::2, q::2]
            assert np.ptp(plane) < 0.01 * plane.mean()
            mean_prnu = prnu[p::2, q::2].mean()
            np.testing.assert_allclose(plane, signal[p::2, q::2] * mean_prnu, rtol=1e-9)
    assert out.mask[3, 4] and out.mask[5, 5] and out.mask.sum() == 2
    assert out.data.dtype == np.float64
    for before, after in zip(copies, [x.data for x in (raw, bias, dark, flat)] + [mask]):
        np.testing.assert_array_equal(before, after)  # inputs unmodified
    assert raw.mask.sum() == 1


def test_reduce_frame_scales_the_dark_by_exposure_time_without_wraparound():
    raw = _frame(np.full(SHAPE, 1005, np.uint16), EXPTIME=10.0)
    bias = CCDData(np.full(SHAPE, 1000.0), unit="adu")
    dark = CCDData(np.full(SHAPE, 40.0), unit="adu", meta={"EXPTIME": 40.0})
    out = reduce_frame(raw, bias=bias, dark=dark)
    np.testing.assert_allclose(out.data, 5.0 - 10.0)  # -5: below zero, not 65531
    only_bias = reduce_frame(raw, bias=CCDData(np.full(SHAPE, 1010, np.uint16), unit="adu"))
    np.testing.assert_allclose(only_bias.data, -5.0)
    # a PEDESTAL on the frame and on the bias: each removed once
    ped = _frame(np.full(SHAPE, 1105, np.uint16), EXPTIME=10.0, PEDESTAL=-100)
    ped_bias = CCDData(np.full(SHAPE, 1100.0), unit="adu", meta={"PEDESTAL": 100})
    np.testing.assert_allclose(reduce_frame(ped, bias=ped_bias).data, 5.0)


def test_reduce_frame_refuses_mismatched_calibration_frames():
    raw = _frame(np.ones(SHAPE), EXPTIME=1.0)
    with pytest.raises(FrameError, match="has no EXPTIME"):
        reduce_frame(raw, dark=CCDData(np.ones(SHAPE), unit="adu"))
    with pytest.raises(FrameError, match=r"bias has shape \(20, 20\).*same binning"):
        reduce_frame(raw, bias=CCDData(np.ones((20, 20)), unit="adu"))
    with pytest.raises(u.UnitsError, match="electron.*adu"):
        reduce_frame(raw, bias=CCDData(np.ones(SHAPE), unit="electron"))
    with pytest.raises(FrameError, match="mask has shape"):
        reduce_frame(raw, mask=np.zeros((2, 2), bool))
    # a bias in another unit that converts is converted
    milli = CCDData(np.full(SHAPE, 500.0), unit=u.Unit("adu") / 1000)
    np.testing.assert_allclose(reduce_frame(raw, bias=milli).data, 0.5)


# ------------------------------------------------------------------ bad pixels from darks
def _darks(n, rng, hot, noisy=()):
    frames = []
    for i in range(n):
        data = rng.normal(BIAS + DARK_RATE * 60.0, 4.0, (60, 80))
        for r, c in hot:
            data[r, c] += 80.0  # 20 sigma: a hot pixel in every dark
        for r, c in noisy:
            data[r, c] += 300.0 * (i % 2)  # a random-telegraph pixel
        frames.append(CCDData(data, unit="adu", meta={"EXPTIME": 60.0}))
    return frames


def test_bad_pixel_mask_finds_hot_and_noisy_pixels(rng):
    hot = [(3, 7), (30, 41), (59, 79), (0, 0)]
    noisy = [(12, 12), (44, 3)]
    darks = _darks(5, rng, hot, noisy)
    before = [d.data.copy() for d in darks]
    mask = bad_pixel_mask(darks)
    assert mask.dtype == bool and mask.shape == (60, 80)
    found = {tuple(p) for p in np.argwhere(mask)}
    assert set(hot) | set(noisy) <= found
    assert len(found) <= len(hot) + len(noisy) + 2  # 5 sigma: few false alarms in 4800
    for b, d in zip(before, darks):
        np.testing.assert_array_equal(b, d.data)
    # the median of 5 darks is robust to a cosmic ray in one
    darks[2].data[20, 20] += 5000.0
    assert not bad_pixel_mask(darks, threshold=1000.0)[20, 20]
    # one dark: hot pixels only (no scatter to measure)
    single = {tuple(p) for p in np.argwhere(bad_pixel_mask(_darks(1, rng, hot)))}
    assert set(hot) <= single and len(single) <= len(hot) + 2


def test_bad_pixel_mask_checks_its_input(rng):
    with pytest.raises(ValueError, match="at least one dark"):
        bad_pixel_mask([])
    darks = _darks(2, rng, [])
    darks[1] = CCDData(np.zeros((10, 10)), unit="adu")
    with pytest.raises(FrameError, match="dark 1 has shape"):
        bad_pixel_mask(darks)
    with pytest.raises(ValueError, match="threshold"):
        bad_pixel_mask(_darks(2, rng, []), threshold=-1.0)


# ------------------------------------------------------------------ from disk
@pytest.fixture
def files(tmp_path):
    """A raw uint16 RGGB frame with PEDESTAL, a bias and a dark without BAYERPAT, a
    mask written bottom-up."""
    rng = np.random.default_rng(9)
    signal = np.rint(100.0 * _tint() + rng.uniform(0, 5, SHAPE))
    raw = (signal + BIAS + DARK_RATE * 30.0 + 100).astype(np.uint16)
    hdr = fits.Header({"BAYERPAT": "RGGB", "EXPTIME": 30.0, "PEDESTAL": -100,
                       "GAIN": 2.0, "BUNIT": "adu"})
    paths = {"raw": tmp_path / "raw.fits", "bias": tmp_path / "bias.fits",
             "dark": tmp_path / "dark.fits", "mask": tmp_path / "mask.fits"}
    fits.PrimaryHDU(raw, hdr).writeto(paths["raw"])
    fits.PrimaryHDU(np.full(SHAPE, BIAS, np.float32),
                    fits.Header({"BUNIT": "adu"})).writeto(paths["bias"])
    fits.PrimaryHDU(np.full(SHAPE, DARK_RATE * 60.0, np.float32),
                    fits.Header({"BUNIT": "adu", "EXPTIME": 60.0})).writeto(paths["dark"])
    mask = np.zeros(SHAPE, np.uint8)
    mask[2, 3] = 1  # row 2 counted from the top
    fits.PrimaryHDU(mask[::-1], fits.Header({"ROWORDER": "BOTTOM-UP"})).writeto(
        paths["mask"])
    return paths, signal


def test_read_reduced_frame_applies_the_files(files):
    paths, signal = files
    frame = read_reduced_frame(paths["raw"], bias=paths["bias"], dark=paths["dark"],
                               mask=paths["mask"], linearity_limit=4000.0)
    np.testing.assert_allclose(frame.data, signal, atol=1e-4)
    assert frame.mask[2, 3] and frame.mask.sum() == 1
    assert frame.meta["LINLIMIT"] == 4000.0 and frame.meta["BAYERPAT"] == "RGGB"
    # rows: the same rows of every file (an odd first row changes the pattern)
    part = read_reduced_frame(paths["raw"], rows=slice(1, 9), bias=paths["bias"],
                              dark=paths["dark"], mask=paths["mask"])
    np.testing.assert_allclose(part.data, signal[1:9], atol=1e-4)
    assert part.mask[1, 3] and part.mask.sum() == 1
    plain = read_reduced_frame(paths["raw"])  # only the PEDESTAL removed
    np.testing.assert_allclose(plain.data, signal + BIAS + DARK_RATE * 30.0)
    with pytest.raises(ValueError, match="linearity_limit"):
        read_reduced_frame(paths["raw"], linearity_limit=-5.0)


def test_read_mask(files, tmp_path):
    paths, _ = files
    mask = read_mask(paths["mask"])
    assert mask.dtype == bool and mask[2, 3] and mask.sum() == 1
    assert read_mask(paths["mask"], rows=slice(2, 4))[0, 3]
    (tmp_path / "not.fits").write_text("no FITS here")
    with pytest.raises(FrameError, match="not.fits: not a readable FITS file"):
        read_mask(tmp_path / "not.fits")
    fits.HDUList([fits.PrimaryHDU()]).writeto(tmp_path / "empty.fits")
    with pytest.raises(FrameError, match="no 2-D image HDU"):
        read_mask(tmp_path / "empty.fits")


def test_a_calibration_file_rewritten_under_its_name_is_read_again(files):
    """Calibration frames are kept between frames of a batch; a master bias remade under
    the same name (in the same session) must not be served from that cache."""
    import os

    paths, signal = files
    first = read_reduced_frame(paths["raw"], bias=paths["bias"])
    np.testing.assert_allclose(first.data, signal + DARK_RATE * 30.0, atol=1e-4)
    before = os.stat(paths["bias"]).st_mtime_ns
    fits.PrimaryHDU(np.full(SHAPE, BIAS + 50.0, np.float32),
                    fits.Header({"BUNIT": "adu"})).writeto(paths["bias"], overwrite=True)
    os.utime(paths["bias"], ns=(before + 10**9, before + 10**9))  # a second later
    again = read_reduced_frame(paths["raw"], bias=paths["bias"])
    np.testing.assert_allclose(again.data, signal + DARK_RATE * 30.0 - 50.0, atol=1e-4)
    assert read_reduced_frame(paths["raw"], mask=paths["mask"]).mask[2, 3]
    mask = np.zeros(SHAPE, np.uint8)
    mask[5, 6] = 1
    before = os.stat(paths["mask"]).st_mtime_ns
    fits.PrimaryHDU(mask).writeto(paths["mask"], overwrite=True)
    os.utime(paths["mask"], ns=(before + 10**9, before + 10**9))
    remasked = read_reduced_frame(paths["raw"], mask=paths["mask"])
    assert remasked.mask[5, 6] and remasked.mask.sum() == 1
