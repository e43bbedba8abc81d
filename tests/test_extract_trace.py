"""Finding and following the trace (`specutils_colorcal.extract.trace`) and the forms a
window may be given in (`specutils_colorcal.extract.window`)."""

import warnings

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.exceptions import ColorCalWarning, FrameError
from specutils_colorcal.extract import ExtractionOptions, extract_colors
from specutils_colorcal.extract.trace import (centroid_drift, find_trace, profile_width,
                                              refine_trace, trace_start)
from specutils_colorcal.extract.window import trace_centres, window_rows
from specutils_colorcal.simulate import Imperfections, simulate_bayer_frame

N_COLS, N_ROWS, SIGMA = 600, 120, 3.0
TILT = np.tan(np.radians(0.5))  # 5.2 rows over the frame


@pytest.fixture(scope="module")
def sensor():
    return SensorResponse.builtin("nikon-d5100")


@pytest.fixture(scope="module")
def truth():
    return (4720.0 + 3.8 * np.arange(N_COLS)) * u.AA


def _sim(sensor, truth, centre, seed=1):
    return simulate_bayer_frame(sensor, truth, n_rows=N_ROWS, trace_sigma=SIGMA,
                                trace_center=centre, seed=seed, temperature=3200 * u.K)


@pytest.fixture(scope="module")
def tilted(sensor, truth):
    return _sim(sensor, truth, 57.0 + TILT * np.arange(N_COLS))


@pytest.fixture(scope="module")
def curved(sensor, truth):
    return _sim(sensor, truth, lambda c: 52.0 + 6e-5 * (c - 300.0) ** 2)


@pytest.fixture(scope="module")
def flat(sensor, truth):
    """A trace parallel to the rows, its centre between rows (0.3 of a row off)."""
    return _sim(sensor, truth, 60.3)


# ------------------------------------------------------------------ find_trace
@pytest.mark.parametrize("name", ["tilted", "curved", "flat"])
def test_find_trace_recovers_the_trace_to_a_fraction_of_a_pixel(name, request):
    sim = request.getfixturevalue(name)
    fit = find_trace(sim.ccd.data)
    err = fit.centre - sim.trace_center
    # noise: ~0.01 px; what a 0.5-px grid of positions would cost a flat trace: 0.25 px
    assert np.max(np.abs(err)) < 0.1, name
    assert abs(np.mean(err)) < 0.07, name
    assert fit.sigma == pytest.approx(SIGMA, rel=0.01)


def test_find_trace_ignores_nan_pixels_and_refuses_empty_frames(tilted):
    data = np.array(tilted.ccd.data, dtype=float)
    data[::7, ::5] = np.nan  # unusable pixels
    fit = find_trace(data)
    assert np.max(np.abs(fit.centre - tilted.trace_center)) < 0.1
    with pytest.raises(FrameError, match="rows="):
        find_trace(np.zeros((4, 400)))
    with pytest.raises(FrameError, match="no trace found") as info:
        find_trace(np.zeros((60, 400)))  # an empty frame
    assert "--rows" in str(info.value) and "--trace" in str(info.value)  # calibrate --trace ROW
    with pytest.raises(FrameError, match="no trace found"):
        find_trace(np.full((60, 400), np.nan))


def test_refine_trace_moves_a_wrong_start_onto_the_trace(tilted, flat):
    for sim in (tilted, flat):
        start = sim.trace_center + 1.2  # a start more than a pixel off
        refined = refine_trace(sim.ccd.data, start, SIGMA)
        assert np.max(np.abs(refined - sim.trace_center)) < 0.1
        assert np.max(np.abs(start - sim.trace_center)) > 1.0  # (the start was moved)


def test_profile_width_measures_the_simulated_sigma(sensor, truth, tilted):
    assert profile_width(tilted.ccd.data, tilted.trace_center) == pytest.approx(SIGMA,
                                                                                rel=0.005)
    wide = simulate_bayer_frame(sensor, truth, n_rows=N_ROWS, trace_sigma=5.0,
                                trace_center=60.0, seed=3, temperature=3200 * u.K)
    assert profile_width(wide.ccd.data, wide.trace_center) == pytest.approx(5.0, rel=0.01)
    # about a straight centre the tilted profile looks wider (at most sqrt(9 + 5.2**2 / 12)
    # = 3.35; less, as the lamp is brighter at the red end where the trace is high)
    straight = np.full(N_COLS, np.mean(tilted.trace_center))
    assert 1.04 * SIGMA < profile_width(tilted.ccd.data, straight) < 3.36
    assert np.isnan(profile_width(np.zeros((3, 50)), np.ones(50)))


def test_centroid_drift_of_a_tilted_trace_in_a_fixed_window(tilted, flat):
    rows = slice(40, 90)  # holds the whole tilted trace (57 to 62, +- 4 sigma)
    block = tilted.ccd.data[rows]
    bad = np.zeros(block.shape, bool)
    # bins' centres span 15/16 of the columns
    expected = TILT * (N_COLS - 1) * 15 / 16
    assert centroid_drift(block, bad) == pytest.approx(expected, rel=0.1)
    flat_block = flat.ccd.data[rows]
    assert centroid_drift(flat_block, np.zeros(flat_block.shape, bool)) < 0.2
    # an unusable pixel counts as empty, not as a huge value
    hot = flat_block.copy()
    hot[25, 100] = 1e9
    mask = np.zeros(hot.shape, bool)
    mask[25, 100] = True
    assert centroid_drift(hot, mask) < 0.2
    assert centroid_drift(flat_block[:3], np.zeros((3, N_COLS), bool)) == 0.0


def test_a_fixed_window_on_a_tilted_trace_warns(sensor, tilted, flat):
    cal = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA)
    with pytest.warns(ColorCalWarning, match=r"the trace moves by [4-6]\.\d\d pixels"):
        cal.fit(tilted.ccd, rows=slice(40, 90))
    cal.fit(flat.ccd, rows=slice(40, 81))  # no warning (filterwarnings = error)
    ex = extract_colors(tilted.ccd, ExtractionOptions(window_drift_limit=None),
                        rows=slice(40, 90))
    assert ex.trace_center is None  # rows given: no trace recorded
    found = extract_colors(tilted.ccd)  # the trace found and followed: no warning
    assert "trace found" in found.window
    assert np.max(np.abs(found.trace_center - tilted.trace_center)) < 0.1


# ------------------------------------------------------------------ window forms
def test_trace_centres_accepts_arrays_lists_and_specreduce_traces():
    from astropy.nddata import NDData
    from specreduce.tracing import ArrayTrace, FlatTrace

    values = 20.0 + 0.01 * np.arange(50)
    image = NDData(np.zeros((40, 50)), unit="adu")
    for form in (values, list(values), tuple(values), np.ma.masked_array(values),
                 ArrayTrace(image, values)):
        np.testing.assert_allclose(trace_centres(form, 50), values, atol=1e-12)
    np.testing.assert_array_equal(trace_centres(FlatTrace(image, 17.5), 50), 17.5)
    np.testing.assert_array_equal(trace_centres(12.0, 5), 12.0)
    np.testing.assert_allclose(trace_centres(lambda c: 20.0 + 0.01 * c, 50), values)
    with pytest.raises(FrameError, match="49 positions; the frame has 50"):
        trace_centres(values[:49], 50)
    with pytest.raises(FrameError, match="NaN or masked"):
        trace_centres(np.ma.masked_array(values, mask=values > 20.4), 50)
    with pytest.raises(TypeError, match="specreduce trace"):
        trace_centres({"centre": 3}, 50)


def test_window_rows_follows_the_trace_and_checks_its_input():
    centre = 20.0 + 0.1 * np.arange(30)  # 20.0 to 22.9
    idx, got, text = window_rows(60, 30, trace=centre, half=4)
    assert idx.shape == (9, 30) and text == "trace ±4"
    np.testing.assert_array_equal(idx[4], np.rint(centre).astype(int))
    np.testing.assert_array_equal(idx[0], np.rint(centre).astype(int) - 4)
    np.testing.assert_array_equal(got, centre)
    idx, got, text = window_rows(60, 30, rows=slice(10, 20))
    assert idx.shape == (10, 1) and got is None and text == "rows 10:20"
    idx, _, _ = window_rows(60, 30, rows=np.array([5, 6, 9]))
    assert idx[:, 0].tolist() == [5, 6, 9]
    with pytest.raises(TypeError, match="not both"):
        window_rows(60, 30, rows=slice(1, 5), trace=centre, half=2)
    with pytest.raises(FrameError, match="runs off the frame"):
        window_rows(24, 30, trace=centre, half=4)
    with pytest.raises(TypeError, match="integer indices"):
        window_rows(60, 30, rows=[1.5, 2.5])
    with pytest.raises(FrameError, match="outside the frame"):
        window_rows(60, 30, rows=np.array([58, 59, 60]))
    with pytest.raises(FrameError, match="at least 2"):
        window_rows(60, 30, rows=slice(3, 4))


def test_fit_takes_the_trace_in_every_documented_form(sensor, tilted):
    """An array, a list, a function of the column, a specreduce trace: ``trace=`` as a
    numpy array was a TypeError (``ndarray.trace`` is a method), and so was a function."""
    from astropy.nddata import NDData
    from specreduce.tracing import ArrayTrace

    cal = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA)
    centre = np.asarray(tilted.trace_center)
    by_array = cal.fit(tilted.ccd, trace=centre, trace_width=26)
    by_list = cal.fit(tilted.ccd, trace=list(centre), trace_width=26)
    by_function = cal.fit(tilted.ccd, trace=lambda c: 57.0 + TILT * c, trace_width=26)
    traced = ArrayTrace(NDData(tilted.ccd.data, unit="adu"), centre)
    by_object = cal.fit(tilted.ccd, trace=traced, trace_width=26)
    lam = by_array.wavelength()
    for other in (by_list, by_object, by_function):
        np.testing.assert_allclose(other.wavelength().value, lam.value, rtol=0, atol=1e-9)
    err = (lam - tilted.wavelength).to_value(u.AA)
    sigma = by_array.wavelength_uncertainty().to_value(u.AA)
    assert np.max(np.abs(err) / sigma) < 5.0


# ------------------------------------------------- the start vs specreduce's FitTrace
def _fittrace_start(cells, *, bins=16):
    """The start `find_trace` used before: specreduce's FitTrace on the cell sums."""
    from astropy.modeling import models
    from astropy.nddata import NDData
    from specreduce.tracing import FitTrace

    image = NDData(np.nan_to_num(cells), mask=~np.isfinite(cells), unit="adu")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # astropy's fitters' chatter
        fit = FitTrace(image, bins=bins, peak_method="gaussian",
                       trace_model=models.Polynomial1D(2))
    return np.ma.filled(np.ma.asarray(fit.trace, dtype=float), np.nan)


def _frame(sensor, truth, kind):
    centres = {"tilt 1 deg": 57.0 + np.tan(np.radians(1.0)) * np.arange(N_COLS),
               "curved": lambda c: 52.0 + 6e-5 * (c - 300.0) ** 2}
    if kind == "hot pixels + cosmic rays":
        return simulate_bayer_frame(sensor, truth, n_rows=N_ROWS, trace_sigma=SIGMA,
                                    trace_center=lambda c: 55.0 + 0.004 * c, seed=4,
                                    temperature=3200 * u.K,
                                    imperfections=Imperfections(hot_pixels=60,
                                                                cosmic_rays=60))
    return _sim(sensor, truth, centres.get(kind, 60.3), seed=5)


@pytest.mark.parametrize("kind", ["tilt 1 deg", "curved", "flat", "hot pixels + cosmic rays"])
def test_trace_agrees_with_the_one_from_a_fittrace_start(sensor, truth, kind, monkeypatch):
    import specutils_colorcal.extract.trace as trace_module

    sim = _frame(sensor, truth, kind)
    data = np.asarray(sim.ccd.data, dtype=float)
    ours = find_trace(data)
    cells = 4.0 * data.reshape(N_ROWS // 2, 2, N_COLS // 2, 2).mean(axis=(1, 3))
    ours_start = trace_start(cells, bins=8)
    specreduce_start = _fittrace_start(cells, bins=8)
    assert np.max(np.abs(ours_start - specreduce_start)) < 0.5  # cells (1 cell = 2 rows)
    monkeypatch.setattr(trace_module, "trace_start", _fittrace_start)
    theirs = find_trace(data)
    # the two refinements from either start end within 0.05 px of each other (0.004 -
    # 0.038 px on these frames; the refinements are not iterated to convergence), on
    # average within 0.01 px, and ours no farther from the truth
    assert np.max(np.abs(ours.centre - theirs.centre)) < 0.05, kind
    assert abs(np.mean(ours.centre - theirs.centre)) < 0.01, kind
    assert ours.sigma == pytest.approx(theirs.sigma, abs=0.005)
    worst = np.max(np.abs(ours.centre - sim.trace_center))
    assert worst < 0.1 and worst <= np.max(np.abs(theirs.centre - sim.trace_center)) + 0.005


def test_trace_start_ignores_cosmic_rays_and_hot_columns():
    rows, cols = np.mgrid[0:60, 0:400]
    image = 10 + 500 * np.exp(-0.5 * ((rows - (25 + 0.01 * cols)) / 1.5) ** 2)
    image[5, ::37] = 1e6  # cosmic rays far from the trace
    image[50, 100:103] = 1e5  # a few hot columns in one bin
    start = trace_start(image, bins=8)
    assert np.max(np.abs(start - (25 + 0.01 * np.arange(400)))) < 0.3
    assert np.all(np.isnan(trace_start(np.full((60, 400), 7.0), bins=8)))  # no peak


def test_cell_sums_are_four_times_the_cells_nan_mean():
    from specutils_colorcal.extract.trace import _cell_sums

    rng = np.random.default_rng(3)
    data = rng.lognormal(5.0, 2.0, (101, 257))  # odd sizes: the last row, column dropped
    with_nan = data.copy()
    with_nan[::7, ::5] = np.nan
    with_nan[10:12, 20:22] = np.nan  # a whole cell
    for d in (data, with_nan):
        cells = d[:100, :256].reshape(50, 2, 128, 2)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            expected = 4.0 * np.nanmean(cells, axis=(1, 3))
        assert np.array_equal(_cell_sums(d), expected, equal_nan=True)  # bit for bit


def _plain_centroid_drift(block, bad, n_bins=16):
    data = np.where(bad, 0.0, block)
    pair = data[:-1] + data[1:]
    pos = np.arange(pair.shape[0]) + 0.5
    edges = np.linspace(0, pair.shape[1], n_bins + 1).astype(int)
    centres = []
    for a, b in zip(edges[:-1], edges[1:]):
        prof = np.clip(pair[:, a:b].sum(axis=1) - np.median(pair[:, a:b].sum(axis=1)), 0, None)
        if prof.sum() > 0:
            centres.append(np.sum(prof * pos) / prof.sum())
    return float(np.ptp(centres)) if len(centres) > 1 else 0.0


@pytest.mark.parametrize("empty", [False, True])
def test_centroid_drift_of_all_bins_at_once_is_the_per_bin_definition(tilted, empty):
    block = np.array(tilted.ccd.data[25:89], float)
    bad = np.zeros(block.shape, bool)
    bad[5:9, 100:140] = True
    if empty:  # a bin without signal above its median is left out
        block[:, :block.shape[1] // 16] = 7.0
    got = centroid_drift(block, bad)
    assert got == _plain_centroid_drift(block, bad)
    assert got > 0.5


def test_refine_trace_on_a_flat_start_is_the_per_bin_profiles(tilted, monkeypatch):
    from specutils_colorcal.extract import trace as trace_mod

    block = np.array(tilted.ccd.data[25:89], float)
    block[3:6, 200:260] = np.nan
    start = np.full(block.shape[1], 31.7)
    got = refine_trace(block, start, 3.0, n_bins=8)
    monkeypatch.setattr(trace_mod, "_flat_pair_bins", lambda *a: None)  # per bin as before
    want = refine_trace(block, start, 3.0, n_bins=8)
    np.testing.assert_array_equal(got, want)
    assert np.ptp(got) > 0.5
