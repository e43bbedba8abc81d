"""CFA pattern algebra and the ccdproc-style Bayer steps, against brute-force labels."""

import itertools

import astropy.units as u
import numpy as np
import pytest
from astropy.io import fits
from astropy.nddata import CCDData, StdDevUncertainty, VarianceUncertainty
from astropy.wcs import WCS
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from specutils_colorcal import bayer
from specutils_colorcal.bayer import (COLORS, cfa_labels, color_mask, color_positions,
                                      crop_bayer, flat_correct_bayer, flip_bayer, frame_pattern,
                                      merge_bayer, parent_coordinates, pattern_after_crop,
                                      pattern_after_flip, pattern_after_transpose,
                                      pattern_for_row_order, plane_origin, resolve_pattern,
                                      split_bayer, validate_pattern)
from specutils_colorcal.exceptions import ColorCalWarning, FrameError, PatternError

from _bayer_helpers import PATTERNS, pattern_of, reference_labels, swap_greens

SHAPES = [(6, 8), (6, 9), (7, 8), (7, 9)]
ORDERS = ["TOP-DOWN", "BOTTOM-UP"]


def _index_frame(shape, meta):
    """A frame whose pixel values are their own row-major indices."""
    return CCDData(np.arange(shape[0] * shape[1], dtype=float).reshape(shape), unit="adu",
                   meta=dict(meta))


def _labels_of_values(truth, ccd):
    """Truth label of each pixel of ``ccd``, looked up by its value (an original index)."""
    return truth.ravel()[ccd.data.astype(int)]


# ----------------------------------------------------------------------------- patterns
def test_reference_matches_cfa_labels():
    for pattern, shape in itertools.product(PATTERNS, SHAPES):
        assert_array_equal(cfa_labels(pattern, shape), reference_labels(pattern, shape))


@pytest.mark.parametrize("text", ["rggb", " BGGR ", "grbg", "GbRg"])
def test_validate_pattern_normalises(text):
    assert validate_pattern(text) in PATTERNS


@pytest.mark.parametrize("text, words", [
    ("RGBX", "not supported"), ("GGRGGBGGBGGRBGGGRG", "X-Trans"), ("CYGM", "not supported"),
    ("RRGB", "unknown CFA pattern"), ("GGRB", "unknown CFA pattern")])
def test_validate_pattern_rejects(text, words):
    with pytest.raises(PatternError, match=words):
        validate_pattern(text)


def test_validate_pattern_rejects_non_string():
    with pytest.raises(PatternError, match="must be a string"):
        validate_pattern(3)


@pytest.mark.parametrize("pattern", PATTERNS)
@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("yoff, xoff", [(0, 0), (0, 1), (1, 0), (1, 1)])
def test_exhaustive_pattern_algebra(pattern, order, yoff, xoff):
    """Every pattern x offsets x row order x odd/even sizes x crop parity x flip."""
    for shape in SHAPES:
        ny, nx = shape
        top_down = reference_labels(pattern, shape, yoff, xoff)
        stored = top_down[::-1] if order == "BOTTOM-UP" else top_down
        header = {"BAYERPAT": pattern, "XBAYROFF": xoff, "YBAYROFF": yoff, "ROWORDER": order}
        p_top = resolve_pattern(header, shape=shape)
        p_stored = resolve_pattern(header, shape=shape, as_stored=True)
        assert_array_equal(cfa_labels(p_top, shape), top_down)
        assert_array_equal(cfa_labels(p_stored, shape), stored)
        assert pattern_for_row_order(p_top, order, ny) == p_stored
        assert pattern_for_row_order(p_stored, order, ny) == p_top
        ccd = _index_frame(shape, header)
        assert frame_pattern(ccd) == p_stored
        for y0, x0 in itertools.product(range(4), range(4)):
            y1, x1 = ny - y0 % 2, nx - (x0 // 2)
            cut = stored[y0:y1, x0:x1]
            p_cut = pattern_after_crop(p_stored, y0, x0)
            assert p_cut == pattern_of(cut)
            assert_array_equal(cfa_labels(p_cut, cut.shape), cut)
            ccd_cut = crop_bayer(ccd, y0, y1, x0, x1)
            assert_array_equal(cfa_labels(ccd_cut.meta["BAYERPAT"], cut.shape),
                               _labels_of_values(stored, ccd_cut))
            for axis in (0, 1):
                flipped = np.flip(cut, axis)
                p_flip = pattern_after_flip(p_cut, axis, cut.shape[axis])
                assert_array_equal(cfa_labels(p_flip, cut.shape), flipped)
                ccd_flip = flip_bayer(ccd_cut, axis)
                assert_array_equal(cfa_labels(ccd_flip.meta["BAYERPAT"], cut.shape),
                                   _labels_of_values(stored, ccd_flip))
            transposed = swap_greens(cut.T)
            assert_array_equal(cfa_labels(pattern_after_transpose(p_cut), cut.T.shape),
                               transposed)


def test_flip_parity_rule():
    for pattern in PATTERNS:
        for n in (4, 5):
            expected = pattern if n % 2 else pattern_of(reference_labels(pattern, (4, 4))[::-1])
            assert pattern_after_flip(pattern, 0, n) == expected


def test_pattern_algebra_argument_errors():
    with pytest.raises(TypeError, match="y0 must be an integer"):
        pattern_after_crop("RGGB", 1.0, 0)
    with pytest.raises(ValueError, match="axis must be 0"):
        pattern_after_flip("RGGB", 2, 10)
    with pytest.raises(ValueError, match="length must be >= 1"):
        pattern_after_flip("RGGB", 0, 0)
    with pytest.raises(FrameError, match="row_order"):
        pattern_for_row_order("RGGB", "UPSIDE", 10)


# ------------------------------------------------------------------------ hypothesis
OPS = st.sampled_from(["crop", "flip0", "flip1", "transpose"])


@settings(derandomize=True, max_examples=50, deadline=None)
@given(pattern=st.sampled_from(PATTERNS), ny=st.integers(2, 11), nx=st.integers(2, 11),
       ops=st.lists(OPS, min_size=1, max_size=6), data=st.data())
def test_compositions_agree_with_label_image(pattern, ny, nx, ops, data):
    labels = reference_labels(pattern, (ny, nx))
    current = pattern
    ccd = _index_frame((ny, nx), {"BAYERPAT": pattern})
    truth = labels.copy()
    for op in ops:
        h, w = labels.shape
        if op == "crop":
            y0 = data.draw(st.integers(0, h - 2))
            x0 = data.draw(st.integers(0, w - 2))
            y1 = data.draw(st.integers(y0 + 2, h))
            x1 = data.draw(st.integers(x0 + 2, w))
            labels = labels[y0:y1, x0:x1]
            current = pattern_after_crop(current, y0, x0)
            ccd = crop_bayer(ccd, y0, y1, x0, x1)
        elif op.startswith("flip"):
            axis = int(op[-1])
            current = pattern_after_flip(current, axis, labels.shape[axis])
            labels = np.flip(labels, axis)
            ccd = flip_bayer(ccd, axis)
        else:
            labels = swap_greens(labels.T)
            current = pattern_after_transpose(current)
            # no transpose step: transpose the frame by hand, green names swap with it
            ccd = CCDData(ccd.data.T.copy(), unit="adu",
                          meta={"BAYERPAT": pattern_after_transpose(ccd.meta["BAYERPAT"])})
            truth = swap_greens(truth)
        assert_array_equal(cfa_labels(current, labels.shape), labels)
        assert_array_equal(cfa_labels(ccd.meta["BAYERPAT"], ccd.shape),
                           _labels_of_values(truth, ccd))


# --------------------------------------------------------------- resolving keywords
def test_resolve_pattern_keywords_and_overrides():
    hdr = fits.Header({"BAYERPAT": "RGGB", "XBAYROFF": 1, "YBAYROFF": 0})
    assert resolve_pattern(hdr, shape=(10, 10)) == "GRBG"
    assert resolve_pattern(hdr, shape=(10, 10), pattern="BGGR") == "GBRG"
    assert resolve_pattern({"bayerpat": "gbrg"}, shape=(4, 4)) == "GBRG"
    assert resolve_pattern({}, shape=(4, 4), pattern="RGGB") == "RGGB"
    assert resolve_pattern({"BAYERPAT": "RGGB", "XBAYROFF": "1"}, shape=(4, 4)) == "GRBG"
    assert resolve_pattern({"BAYERPAT": "RGGB", "YBAYROFF": 3.0}, shape=(4, 4)) == "GBRG"


@pytest.mark.parametrize("header, error, words", [
    ({}, FrameError, "no BAYERPAT keyword.*pattern='RGGB'"),
    ({"BAYERPAT": "MONO"}, FrameError, "monochrome"),
    ({"BAYERPAT": "RGBX"}, PatternError, "keyword BAYERPAT.*not supported"),
    ({"BAYERPAT": "RRGB"}, PatternError, "keyword BAYERPAT.*unknown"),
    ({"BAYERPAT": "RGGB", "XBAYROFF": "one"}, FrameError, "XBAYROFF"),
    ({"BAYERPAT": "RGGB", "YBAYROFF": 0.5}, FrameError, "YBAYROFF"),
    ({"BAYERPAT": "RGGB", "ROWORDER": "LEFT-RIGHT"}, FrameError, "ROWORDER"),
])
def test_resolve_pattern_errors(header, error, words):
    with pytest.raises(error, match=words) as info:
        resolve_pattern(header, shape=(4, 4), as_stored=True)
    assert "\n" not in str(info.value)


def test_resolve_pattern_argument_errors():
    with pytest.raises(PatternError, match="pattern='XYZW'"):
        resolve_pattern({}, shape=(4, 4), pattern="XYZW")
    with pytest.raises(TypeError, match="header"):
        resolve_pattern(["BAYERPAT"], shape=(4, 4))
    with pytest.raises(FrameError, match="2-D"):
        resolve_pattern({"BAYERPAT": "RGGB"}, shape=(3, 4, 4))


# ------------------------------------------------------------------- masks, positions
@pytest.mark.parametrize("pattern", PATTERNS)
@pytest.mark.parametrize("shape", SHAPES)
def test_color_masks_and_positions(pattern, shape):
    ref = reference_labels(pattern, shape)
    total = np.zeros(shape, int)
    for color in COLORS:
        mask = color_mask(pattern, shape, color)
        assert_array_equal(mask, ref == color)
        rows, cols = color_positions(pattern, shape, color)
        assert all(ref[r, c] == color for r, c in zip(rows, cols))
        assert len(rows) == (ref == color).sum()
        r0, c0 = plane_origin(pattern, color)
        assert ref[r0, c0] == color
        total += mask
    assert_array_equal(total, 1)
    green = color_mask(pattern, shape, "G")
    assert_array_equal(green, np.char.startswith(ref, "G"))


def test_color_errors():
    with pytest.raises(ValueError, match="unknown colour"):
        color_mask("RGGB", (4, 4), "Y")
    with pytest.raises(TypeError, match="color"):
        color_mask("RGGB", (4, 4), 1)
    with pytest.raises(ValueError, match="unknown colour"):
        plane_origin("RGGB", "G")


# -------------------------------------------------------------------- split and merge
def _frame(shape, pattern, seed=0, *, meta=None, unc=True, mask=True):
    rng = np.random.default_rng(seed)
    data = rng.normal(1000, 30, size=shape)
    return CCDData(data, unit="adu",
                   uncertainty=StdDevUncertainty(rng.uniform(1, 3, size=shape)) if unc else None,
                   mask=(rng.uniform(size=shape) < 0.1) if mask else None,
                   meta=meta or {"BAYERPAT": pattern, "GAIN": 2.0})


@pytest.mark.parametrize("pattern", PATTERNS)
@pytest.mark.parametrize("shape", SHAPES)
def test_split_merge_round_trip(pattern, shape):
    ccd = _frame(shape, pattern)
    before = (ccd.data.copy(), ccd.uncertainty.array.copy(), ccd.mask.copy(), dict(ccd.meta))
    for combine in (False, True):
        planes = split_bayer(ccd, combine_greens=combine)
        back = merge_bayer(planes)
        assert_array_equal(back.data, ccd.data)
        assert_array_equal(back.uncertainty.array, ccd.uncertainty.array)
        assert_array_equal(back.mask, ccd.mask)
        assert back.unit == ccd.unit
        assert back.meta["BAYERPAT"] == pattern and back.meta["GAIN"] == 2.0
        assert "baymerge" in back.meta and "CFACOLOR" not in back.meta
    assert_array_equal(ccd.data, before[0])
    assert_array_equal(ccd.uncertainty.array, before[1])
    assert_array_equal(ccd.mask, before[2])
    assert dict(ccd.meta) == before[3]


@pytest.mark.parametrize("pattern", PATTERNS)
def test_split_planes_sit_at_true_positions(pattern):
    shape = (7, 9)
    ccd = _frame(shape, pattern)
    ref = reference_labels(pattern, shape)
    planes = split_bayer(ccd)
    assert sorted(planes) == sorted(COLORS)
    for color, plane in planes.items():
        rows, cols = parent_coordinates(plane)
        assert np.all(ref[rows, cols] == color)
        assert_array_equal(plane.data, ccd.data[rows, cols])
        assert_array_equal(plane.uncertainty.array, ccd.uncertainty.array[rows, cols])
        assert_array_equal(plane.mask, ccd.mask[rows, cols])
        r, c = color_positions(pattern, shape, color)
        assert_array_equal(rows.ravel(), r)
        assert_array_equal(cols.ravel(), c)
        meta = plane.meta
        assert meta["CFACOLOR"] == color and meta["CFAPAT"] == pattern
        assert (meta["CFANROW"], meta["CFANCOL"], meta["CFASTEP"]) == (7, 9, 2)
        assert "BAYERPAT" not in meta and "bayplane" in meta
        assert all(len(key) <= 8 for key in meta)
    green = split_bayer(ccd, combine_greens=True)["G"]
    assert green.shape == shape and green.meta["CFASTEP"] == 1
    is_green = np.char.startswith(ref, "G")
    assert_array_equal(green.mask, ~is_green | ccd.mask)
    assert_array_equal(green.data[is_green], ccd.data[is_green])
    assert np.isnan(green.data[~is_green]).all()


def test_split_uses_meta_row_order():
    # a frame as CCDData.read returns a BOTTOM-UP file: rows as stored
    ccd = _frame((6, 8), "RGGB", meta={"BAYERPAT": "RGGB", "ROWORDER": "BOTTOM-UP"})
    red = split_bayer(ccd)["R"]
    assert (red.meta["CFAROW0"], red.meta["CFACOL0"]) == (1, 0)
    assert merge_bayer(split_bayer(ccd)).meta["BAYERPAT"] == "GBRG"


def test_split_merge_without_uncertainty_and_variance():
    ccd = _frame((5, 6), "GRBG", unc=False, mask=False)
    back = merge_bayer(split_bayer(ccd))
    assert back.uncertainty is None and back.mask is None
    ccd.uncertainty = VarianceUncertainty(np.full(ccd.shape, 4.0))
    back = merge_bayer(split_bayer(ccd))
    assert isinstance(back.uncertainty, VarianceUncertainty)


def test_merge_errors():
    ccd = _frame((6, 8), "RGGB")
    planes = split_bayer(ccd)
    with pytest.raises(FrameError, match="needs planes"):
        merge_bayer({k: planes[k] for k in ("R", "G1", "B")})
    other = split_bayer(_frame((6, 10), "RGGB"))
    with pytest.raises(FrameError, match="different frames"):
        merge_bayer({**planes, "B": other["B"]})
    with pytest.raises(FrameError, match="CFACOLOR"):
        merge_bayer({**planes, "B": planes["R"]})
    with pytest.raises(TypeError, match="mapping"):
        merge_bayer([planes["R"]])
    with pytest.raises(TypeError, match="CCDData"):
        merge_bayer({**planes, "B": planes["B"].data})
    bare = CCDData(np.zeros((3, 4)), unit="adu")
    with pytest.raises(FrameError, match="split_bayer"):
        merge_bayer({**planes, "B": bare})
    wrong_unit = planes["B"].copy()
    wrong_unit.unit = u.electron
    with pytest.raises(u.UnitsError, match="different units"):
        merge_bayer({**planes, "B": wrong_unit})
    with pytest.raises(FrameError, match="lacks CFAROW0"):
        parent_coordinates(bare)
    with pytest.raises(TypeError, match="combine_greens"):
        split_bayer(ccd, combine_greens="yes")


# ------------------------------------------------------------------------- bad frames
@pytest.mark.parametrize("step", [
    lambda c: split_bayer(c), lambda c: crop_bayer(c, 0, 2, 0, 2), lambda c: flip_bayer(c, 0),
    lambda c: flat_correct_bayer(c, c)])
@pytest.mark.parametrize("data, words", [
    (np.zeros((4, 4), bool), "boolean"), (np.zeros((4, 4), complex), "complex"),
    (np.zeros((2, 4, 4)), "2-D mosaic")])
def test_steps_reject_bad_data(step, data, words):
    ccd = CCDData(data, unit="adu", meta={"BAYERPAT": "RGGB"})
    with pytest.raises(FrameError, match=words):
        step(ccd)


def test_steps_reject_non_ccddata_and_missing_pattern():
    with pytest.raises(TypeError, match="CCDData"):
        split_bayer(np.zeros((4, 4)))
    with pytest.raises(FrameError, match="no BAYERPAT"):
        crop_bayer(CCDData(np.zeros((4, 4)), unit="adu"), 0, 2, 0, 2)
    with pytest.raises(FrameError, match="monochrome"):
        split_bayer(CCDData(np.zeros((4, 4)), unit="adu", meta={"BAYERPAT": "MONO"}))


# ---------------------------------------------------------------------- crop and flip
def test_crop_flip_carry_uncertainty_mask_and_meta():
    ccd = _frame((6, 8), "BGGR")
    ccd.meta["EXPTIME"] = 5.0
    cut = crop_bayer(ccd, 1, 6, 3, 8)
    assert_array_equal(cut.data, ccd.data[1:6, 3:8])
    assert_array_equal(cut.uncertainty.array, ccd.uncertainty.array[1:6, 3:8])
    assert_array_equal(cut.mask, ccd.mask[1:6, 3:8])
    assert cut.meta["EXPTIME"] == 5.0 and cut.meta["BAYERPAT"] == "RGGB"
    assert (cut.meta["XBAYROFF"], cut.meta["YBAYROFF"], cut.meta["ROWORDER"]) == (0, 0,
                                                                                  "TOP-DOWN")
    assert cut.meta["baycrop"].startswith("ccd=<CCDData>, y0=1")
    flipped = flip_bayer(cut, 1)
    assert_array_equal(flipped.data, cut.data[:, ::-1])
    assert_array_equal(flipped.uncertainty.array, cut.uncertainty.array[:, ::-1])
    assert_array_equal(flipped.mask, cut.mask[:, ::-1])
    assert flipped.meta["BAYERPAT"] == "RGGB"  # 5 columns: odd, unchanged
    assert "bayflip" in flipped.meta
    assert ccd.meta["BAYERPAT"] == "BGGR" and "baycrop" not in ccd.meta


def test_crop_keeps_wcs_and_flip_drops_it_with_warning():
    ccd = _frame((6, 8), "RGGB")
    ccd.wcs = WCS(naxis=2)
    assert crop_bayer(ccd, 0, 4, 0, 4).wcs is not None
    with pytest.warns(ColorCalWarning, match="dropped the frame's WCS") as record:
        assert flip_bayer(ccd, 0).wcs is None
    assert record[0].filename == __file__


def test_steps_with_fits_header_meta_log_short_keys():
    hdr = fits.Header({"BAYERPAT": "RGGB", "ROWORDER": "BOTTOM-UP"})
    ccd = CCDData(np.ones((4, 6)), unit="adu", meta=hdr)
    out = flip_bayer(crop_bayer(ccd, 1, 4, 0, 6), 0)
    assert out.meta["BAYFLIP"] and out.meta["BAYCROP"]
    assert all(len(key) <= 8 for key in out.meta)
    assert out.meta["BAYERPAT"] == pattern_of(
        reference_labels("RGGB", (4, 6))[::-1][1:4][::-1])


@pytest.mark.parametrize("args, error, words", [
    ((0, 0, 0, 4), ValueError, "0 <= y0 < y1"), ((0, 4, 3, 9), ValueError, "x1 <= 8"),
    ((-1, 4, 0, 4), ValueError, "0 <= y0"), ((0.5, 4, 0, 4), TypeError, "y0 must be an int")])
def test_crop_errors(args, error, words):
    with pytest.raises(error, match=words):
        crop_bayer(_frame((6, 8), "RGGB"), *args)


def test_flip_errors():
    with pytest.raises(ValueError, match="axis must be 0"):
        flip_bayer(_frame((6, 8), "RGGB"), 2)


def test_logging_can_be_switched_off():
    out = crop_bayer(_frame((6, 8), "RGGB"), 0, 2, 0, 2, add_keyword=False)
    assert "baycrop" not in out.meta


# ---------------------------------------------------------------------------- flat
def _response(pattern, shape, values):
    out = np.zeros(shape)
    for color, value in values.items():
        out[color_mask(pattern, shape, color)] = value
    return out


COLOR_RESPONSE = {"R": 0.45, "G1": 1.0, "G2": 0.97, "B": 0.3}


@pytest.mark.parametrize("pattern", PATTERNS)
@pytest.mark.parametrize("normalize", ["mean", "median"])
def test_flat_removes_prnu_and_keeps_colour_response(pattern, normalize):
    shape = (20, 31)
    rng = np.random.default_rng(4)
    prnu = 1 + 0.01 * rng.standard_normal(shape)
    lamp = _response(pattern, shape, {"R": 2.0, "G1": 1.0, "G2": 1.0, "B": 0.5})
    flat = CCDData(20000 * lamp * prnu, unit="adu", meta={"BAYERPAT": pattern})
    colour = _response(pattern, shape, COLOR_RESPONSE)
    sci = CCDData(5000 * colour * prnu, unit="adu", meta={"BAYERPAT": pattern, "GAIN": 1.3})
    out = flat_correct_bayer(sci, flat, normalize=normalize)
    stat = np.mean if normalize == "mean" else np.median
    for color in COLORS:
        where = color_mask(pattern, shape, color)
        # the plane's pixel response is gone; what is left is the colour's own level
        expected = 5000 * COLOR_RESPONSE[color] * stat(prnu[where])
        assert_allclose(out.data[where], expected, rtol=1e-12)
        assert out.meta[f"FLATN{color}"] == pytest.approx(stat(flat.data[where]))
    assert out.unit == u.adu and out.meta["GAIN"] == 1.3 and "bayflat" in out.meta
    assert not out.mask.any()
    # ccdproc's global normalisation would have imprinted the lamp's colour instead
    import ccdproc
    glob = ccdproc.flat_correct(sci, flat)
    red, blue = (color_mask(pattern, shape, c) for c in ("R", "B"))
    ratio_ours = out.data[red].mean() / out.data[blue].mean()
    ratio_glob = glob.data[red].mean() / glob.data[blue].mean()
    assert ratio_ours == pytest.approx(COLOR_RESPONSE["R"] / COLOR_RESPONSE["B"], rel=0.01)
    assert ratio_glob == pytest.approx(ratio_ours * 0.5 / 2.0, rel=0.01)


def test_flat_uncertainty_propagation():
    shape = (6, 8)
    rng = np.random.default_rng(5)
    fdata = rng.uniform(0.8, 1.2, size=shape) * 1000
    fsig = rng.uniform(1, 5, size=shape)
    sdata = rng.uniform(100, 200, size=shape)
    ssig = rng.uniform(1, 3, size=shape)
    flat = CCDData(fdata, unit="adu", uncertainty=StdDevUncertainty(fsig),
                   meta={"BAYERPAT": "RGGB"})
    sci = CCDData(sdata, unit="adu", uncertainty=VarianceUncertainty(ssig**2),
                  meta={"BAYERPAT": "RGGB"})
    out = flat_correct_bayer(sci, flat)
    norm = np.zeros(shape)
    for color in COLORS:
        where = color_mask("RGGB", shape, color)
        norm[where] = fdata[where].mean()
    n = fdata / norm
    expected = np.sqrt((ssig / n) ** 2 + (sdata * (fsig / norm) / n**2) ** 2)
    assert isinstance(out.uncertainty, StdDevUncertainty)
    assert_allclose(out.uncertainty.array, expected, rtol=1e-12)
    assert_allclose(out.data, sdata / n, rtol=1e-12)
    only_flat = flat_correct_bayer(CCDData(sdata, unit="adu", meta={"BAYERPAT": "RGGB"}), flat)
    assert_allclose(only_flat.uncertainty.array, sdata * (fsig / norm) / n**2, rtol=1e-12)
    assert flat_correct_bayer(only_flat, CCDData(fdata, unit="adu")).uncertainty is not None


def test_flat_bad_pixels_are_masked_not_divided():
    shape = (6, 8)
    fdata = np.full(shape, 100.0)
    fdata[0, 0], fdata[2, 3], fdata[5, 7], fdata[1, 1] = 0.0, np.nan, -3.0, np.inf
    fmask = np.zeros(shape, bool)
    fmask[4, 4] = True
    flat = CCDData(fdata, unit="adu", mask=fmask, meta={"BAYERPAT": "RGGB"})
    sci_data = np.arange(48.0).reshape(shape)
    sci = CCDData(sci_data, unit="adu", meta={"BAYERPAT": "RGGB"})
    before = fdata.copy()
    out = flat_correct_bayer(sci, flat)   # no RuntimeWarning from a division by zero
    bad = np.zeros(shape, bool)
    bad[0, 0] = bad[2, 3] = bad[5, 7] = bad[1, 1] = bad[4, 4] = True
    assert_array_equal(out.mask, bad)
    assert_array_equal(out.data, sci_data)
    assert_array_equal(flat.data, before, strict=True)
    # min_value raises small values (zeros included) as ccdproc does
    out = flat_correct_bayer(sci, flat, min_value=50.0)
    assert not out.mask[0, 0] and out.mask[2, 3] and not out.mask[5, 7]


def test_flat_min_value_keeps_negative_floor_masked():
    flat = CCDData(np.array([[0.0, 2.0], [2.0, 2.0]] * 2), unit="adu",
                   meta={"BAYERPAT": "RGGB"})
    flat.data[0, 0] = 1.0
    flat.data[2, 0] = -1.0
    sci = CCDData(np.ones((4, 2)), unit="adu", meta={"BAYERPAT": "RGGB"})
    out = flat_correct_bayer(sci, flat, min_value=-0.5)
    assert out.mask[2, 0] and not out.mask[0, 0]


@pytest.mark.parametrize("dead", ["R", "G1", "G2", "B"])
@pytest.mark.parametrize("value", [0.0, np.nan])
def test_flat_dead_colour_plane(dead, value):
    shape = (6, 8)
    fdata = np.full(shape, 100.0)
    fdata[color_mask("GBRG", shape, dead)] = value
    flat = CCDData(fdata, unit="adu", meta={"BAYERPAT": "GBRG", "FILENAME": "flat_001.fits"})
    sci = CCDData(np.ones(shape), unit="adu", meta={"BAYERPAT": "GBRG"})
    with pytest.raises(FrameError, match=f"flat flat_001.fits is zero.*whole {dead} plane"):
        flat_correct_bayer(sci, flat)


def test_flat_errors():
    sci = CCDData(np.ones((6, 8)), unit="adu", meta={"BAYERPAT": "RGGB"})
    with pytest.raises(FrameError, match=r"shape \(6, 6\) but the frame has \(6, 8\)"):
        flat_correct_bayer(sci, CCDData(np.ones((6, 6)), unit="adu"))
    with pytest.raises(PatternError, match="flat has CFA pattern GRBG"):
        flat_correct_bayer(sci, CCDData(np.ones((6, 8)), unit="adu", meta={"BAYERPAT": "GRBG"}))
    with pytest.raises(ValueError, match="normalize must be"):
        flat_correct_bayer(sci, sci, normalize="mode")
    with pytest.raises(TypeError, match="flat must be an astropy CCDData"):
        flat_correct_bayer(sci, np.ones((6, 8)))


def test_module_exports():
    for name in bayer.__all__:
        assert hasattr(bayer, name)
