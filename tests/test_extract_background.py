"""The background under the trace from sidebands, per colour
(`specutils_colorcal.extract.background`)."""

import numpy as np
import pytest

from specutils_colorcal.exceptions import FrameError
from specutils_colorcal.extract import ExtractionOptions, extract_colors
from specutils_colorcal.extract.background import (Background, censored_mean,
                                                   sideband_background, sideband_rows,
                                                   uncensored_level)
from specutils_colorcal.extract.colors import pattern_cell

N_ROWS, N_COLS = 100, 400
WINDOW = np.arange(40, 61)[:, None]  # rows 40-60, at every column
GAIN, READ_NOISE = 2.0, 8.0  # e-/ADU, e-: 4 ADU of read noise


def _truth(offset=3.0):
    """A per-colour background surface (ADU): an offset plus a tinted glow along x that
    slopes gently across the rows."""
    rows, cols = np.mgrid[0:N_ROWS, 0:N_COLS].astype(float)
    glow = 20.0 * np.exp(-0.5 * ((cols - 250.0) / 300.0) ** 2) * (1 + 0.002 * (rows - 50))
    tint = np.where(rows % 2 == 0, np.where(cols % 2 == 0, 1.0, 0.7),
                    np.where(cols % 2 == 0, 0.7, 0.4))  # R, G1 / G2, B of RGGB
    return offset + glow * tint


def _frame(seed, offset=3.0, trace=True):
    rng = np.random.default_rng(seed)
    data = _truth(offset) + rng.normal(0.0, READ_NOISE / GAIN, (N_ROWS, N_COLS))
    if trace:  # a bright trace in the window (its wings end well before the sidebands)
        rows = np.arange(N_ROWS)[:, None]
        data = data + 5000.0 * np.exp(-0.5 * ((rows - 50.0) / 2.5) ** 2)
    return data


# ------------------------------------------------------------------ clipping at the floor
def test_censored_mean_matches_a_simulated_clipped_adc():
    rng = np.random.default_rng(8)
    for level, floor, sigma, step in ((0.0, -2.0, 8.0, 0.0), (1.0, -2.0, 3.0, 1.0),
                                      (30.0, 0.0, 4.0, 1.0)):
        x = rng.normal(level, sigma, 400_000)
        reading = np.where(x < floor + 0.5 * step, floor, x)
        tolerance = 4 * sigma / np.sqrt(x.size)
        assert float(censored_mean(level, floor, sigma, step=step)) == pytest.approx(
            reading.mean(), abs=tolerance)
    # far above the floor the clipping adds nothing; at the floor it adds sigma / sqrt(2 pi)
    assert float(censored_mean(100.0, 0.0, 4.0)) == pytest.approx(100.0, abs=1e-12)
    assert float(censored_mean(0.0, 0.0, 4.0)) == pytest.approx(4.0 / np.sqrt(2 * np.pi))


def test_uncensored_level_inverts_censored_mean():
    floor, step = -2.0, 1.0
    level = np.linspace(-4.0, 40.0, 45) + 0.05  # (not at the kink of max(level, 0))
    sigma = np.sqrt(READ_NOISE**2 / GAIN**2 + np.maximum(level, 0.0) / GAIN + 1.0 / 12.0)
    mean = censored_mean(level, floor, sigma, step=step)
    assert np.all(mean > level)  # clipping only ever raises the mean
    back, slope = uncensored_level(mean, floor, gain=GAIN, read_noise=READ_NOISE, step=step)
    np.testing.assert_allclose(back, level, atol=1e-6)
    # the slope is d level / d mean: 1 far above the floor, > 1 near it
    h = 1e-4
    up, _ = uncensored_level(mean + h, floor, gain=GAIN, read_noise=READ_NOISE, step=step)
    np.testing.assert_allclose(slope, (up - back) / h, rtol=2e-3)
    assert slope[-1] == pytest.approx(1.0, abs=1e-6) and slope[0] > 1.5


# ------------------------------------------------------------------ sideband geometry
def test_sideband_rows_lie_beyond_the_gap_on_both_sides():
    idx = np.broadcast_to(WINDOW, (WINDOW.shape[0], N_COLS))
    lower, upper = sideband_rows(idx, N_ROWS, gap=3, width=10)
    assert lower.shape == upper.shape == (10, N_COLS)
    np.testing.assert_array_equal(lower[:, 0], np.arange(27, 37))  # 40 - 3 - 10 ... 36
    np.testing.assert_array_equal(upper[:, 0], np.arange(64, 74))  # 60 + 1 + 3 ... 73
    # clipped at the frame's edge (rows outside are -1) ...
    lower, upper = sideband_rows(idx, 70, gap=3, width=10)
    assert upper[:, 0].tolist() == [64, 65, 66, 67, 68, 69] + [-1] * 4
    # ... and dropped with fewer than 4 rows inside
    bands = sideband_rows(idx, 66, gap=3, width=10)
    assert len(bands) == 1 and bands[0][:, 0].tolist() == list(range(27, 37))
    assert sideband_rows(np.broadcast_to(np.arange(2, 64)[:, None], (62, 50)), 66,
                         gap=3, width=10) == []


def test_a_tilted_window_moves_its_sidebands_along():
    tilt = np.arange(N_COLS) // 40  # 0 ... 9 rows
    idx = WINDOW + tilt[None, :]
    lower, upper = sideband_rows(idx, N_ROWS, gap=3, width=10)
    np.testing.assert_array_equal(lower[0], 27 + tilt)
    np.testing.assert_array_equal(upper[-1], 73 + tilt)


def test_no_room_for_sidebands_is_a_frame_error_naming_the_fix(kai_sensor):
    from astropy.nddata import CCDData

    ccd = CCDData(_frame(1)[30:70], unit="adu", meta={"BAYERPAT": "RGGB", "GAIN": GAIN,
                                                      "RDNOISE": READ_NOISE})
    with pytest.raises(FrameError, match="no room for background sidebands.*--background"):
        extract_colors(ccd, ExtractionOptions(background="sidebands", background_gap=3),
                       rows=slice(4, 37))
    ex = extract_colors(ccd, ExtractionOptions(background_gap=3), rows=slice(4, 37))
    assert ex.background["method"] == "none"  # auto: nothing, quietly


# ------------------------------------------------------------------ the surface
def test_sideband_background_recovers_a_per_colour_surface_within_its_uncertainty():
    """20 frames: the error of the estimate under the window, in units of its stated sigma,
    has an RMS near 1 and no mean (the trace does not leak into the sidebands)."""
    truth = _truth()[40:61]
    labels = pattern_cell("RGGB")
    probe = (slice(None), slice(20, N_COLS - 20, 37))  # away from the spline's ends
    z = []
    for seed in range(20):
        data = _frame(seed)
        bad = np.zeros(data.shape, bool)
        back = sideband_background(data, bad, WINDOW, labels, gap=8, width=24, smooth=200)
        err = back.per_pixel - truth
        z.append((err / np.sqrt(back.variance))[probe])
    z = np.array(z)
    assert np.sqrt(np.mean(z**2)) == pytest.approx(1.0, abs=0.35)
    # the mean of 20 frames: at most 4 sigma of a mean over 20 (correlated pixels)
    assert abs(np.mean(z)) < 4 / np.sqrt(20)
    # the per-pixel error itself is small: a few hundredths of the 4 ADU noise
    assert np.sqrt(np.mean(back.variance)) < 0.25


def test_background_fields(kai_sensor):
    data = _frame(3)
    bad = np.zeros(data.shape, bool)
    labels = pattern_cell("RGGB")
    back = sideband_background(data, bad, WINDOW, labels, gap=8, width=24, smooth=200)
    assert isinstance(back, Background)
    assert back.per_pixel.shape == back.variance.shape == back.slope.shape == (21, N_COLS)
    assert back.n_bands == 2 and np.all(back.variance > 0) and np.all(back.slope == 1.0)
    assert set(back.level) == {"R", "G1", "G2", "B"}
    truth = _truth()[40:61]
    for name, (p, q) in {"R": (0, 0), "G1": (0, 1), "G2": (1, 0), "B": (1, 1)}.items():
        # level: the median over the window's pixels of that colour (rows 40-60: row 40
        # has parity 0)
        expected = np.median(truth[p::2, q::2])
        assert back.level[name] == pytest.approx(expected, abs=0.3), name
    assert {(s["p"], s["q"]) for s in back.surfaces} == {(0, 0), (0, 1), (1, 0), (1, 1)}
    # the rows asked for: the background at other rows than the window's
    rows = np.broadcast_to(np.arange(10, 14)[:, None], (4, N_COLS))
    other = sideband_background(data, bad, WINDOW, labels, rows=rows, gap=8, width=24,
                                smooth=200)
    assert other.per_pixel.shape == (4, N_COLS)
    np.testing.assert_allclose(other.per_pixel, _truth()[10:14], atol=1.0)
    # one side only: one band, a constant across the rows
    top = sideband_background(data[:72], bad[:72], WINDOW, labels, gap=8, width=24,
                              smooth=200)
    assert top.n_bands == 1
    assert sideband_background(data[30:70], bad[30:70], WINDOW - 30, labels, gap=8,
                               width=24) is None


def test_sideband_background_ignores_bad_and_hot_pixels():
    data = _frame(4)
    labels = pattern_cell("RGGB")
    bad = np.zeros(data.shape, bool)
    bad[20, :] = True  # a bad row, masked
    clean = sideband_background(data, bad, WINDOW, labels, gap=8, width=24, smooth=200)
    spoiled = data.copy()
    spoiled[20, :] = 1e6
    rng = np.random.default_rng(5)
    rows = np.concatenate([rng.integers(16, 32, 150), rng.integers(69, 85, 150)])
    cols = rng.integers(0, N_COLS, 300)
    spoiled[rows, cols] += rng.uniform(200.0, 5000.0, 300)  # hot pixels, cosmic rays
    hit = sideband_background(spoiled, bad, WINDOW, labels, gap=8, width=24, smooth=200)
    sigma = np.sqrt(clean.variance)
    # one of 300 such pixels left in would move its column's point by >= 200 / 24 ADU
    # (the 300 pixels taken out change the estimate by a fraction of its own noise)
    z = np.abs(hit.per_pixel - clean.per_pixel) / sigma
    assert np.max(z) < 1.0 and np.sqrt(np.mean(z**2)) < 0.3


def test_clipped_sidebands_are_corrected_with_the_floor():
    """A camera offset so low that the noise is clipped: given the floor, the level is
    the unclipped one; without it, the clipped mean (too high by 0.8 ADU)."""
    rng = np.random.default_rng(6)
    level, floor = 0.0, -2.0
    sigma_adu = READ_NOISE / GAIN
    data = np.rint(level + rng.normal(0.0, sigma_adu, (N_ROWS, N_COLS)))
    data = np.maximum(data, floor)
    bad = np.zeros(data.shape, bool)
    labels = pattern_cell("RGGB")
    naive = sideband_background(data, bad, WINDOW, labels, gap=8, width=24, smooth=200)
    fixed = sideband_background(data, bad, WINDOW, labels, gap=8, width=24, smooth=200,
                                floor=floor, step=1.0, gain=GAIN, read_noise=READ_NOISE)
    clipped = float(censored_mean(level, floor, np.sqrt(sigma_adu**2 + level / GAIN + 1 / 12),
                                  step=1.0))
    assert np.median(naive.per_pixel) == pytest.approx(clipped, abs=0.1)
    assert clipped - level > 0.7
    assert np.median(fixed.per_pixel) == pytest.approx(level, abs=0.15)
    assert np.all(fixed.slope > 1.0)


def test_the_solution_records_the_background_per_colour():
    """A residual offset of 5 ADU: the solution's meta gives it for every colour, and the
    solution is unbiased."""
    import astropy.units as u

    from specutils_colorcal import ColorFractionCalibrator, SensorResponse
    from specutils_colorcal.fit.zero_point import velocity_zero_point
    from specutils_colorcal.simulate import Imperfections, simulate_bayer_frame

    sensor = SensorResponse.builtin("nikon-d5100")
    truth = (4720.0 + 3.8 * np.arange(600)) * u.AA
    sim = simulate_bayer_frame(sensor, truth, n_rows=120, trace_sigma=3.0, seed=4,
                               temperature=3200 * u.K,
                               imperfections=Imperfections(offset=5.0))
    sol = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA).fit(sim.ccd)
    record = sol.meta["background"]
    assert record["method"] == "sidebands" and record["sidebands"] == 2
    assert set(record["level"]) == {"R", "G1", "G2", "B"}
    for name, level in record["level"].items():
        # 8 ADU of noise per pixel (30 e- at 3.7 e-/ADU), thousands of sideband pixels
        assert 0 < record["sigma"][name] < 0.3
        assert level == pytest.approx(5.0, abs=3 * record["sigma"][name]), name
    z = velocity_zero_point(sol.wavelength(), truth) / sol.rv_precision
    assert abs(float(z)) < 4.0


@pytest.mark.parametrize("clipped", [False, True])
def test_the_modes_carry_the_stated_variance_of_every_pixel(clipped):
    """The estimate's uncertainty in its two forms: per pixel (``variance``) and as unit
    modes of slot sums (``slot_modes``). A slot of one pixel: the modes' variance is that
    pixel's, exactly (also with the slope of the ADC floor's correction)."""
    labels = pattern_cell("RGGB")
    if clipped:
        rng = np.random.default_rng(12)
        data = np.maximum(np.rint(rng.normal(0.0, READ_NOISE / GAIN, (N_ROWS, N_COLS))), -2)
        extra = dict(floor=-2.0, step=1.0, gain=GAIN, read_noise=READ_NOISE)
    else:
        data, extra = _frame(7), {}
    bad = np.zeros(data.shape, bool)
    back = sideband_background(data, bad, WINDOW, labels, gap=8, width=24, smooth=200,
                               **extra)
    assert np.all(back.slope > 1.0) if clipped else np.all(back.slope == 1.0)
    rows = np.broadcast_to(WINDOW, (21, N_COLS))
    for r in (9, 10):  # one row of each parity: one pixel per slot and column
        used = np.zeros((21, N_COLS), bool)
        used[r] = True
        modes = back.slot_modes(used, rows)
        var = np.sum(modes**2, axis=0)[(WINDOW[r, 0]) % 2]
        np.testing.assert_allclose(var, back.variance[r], rtol=1e-6)


def test_sidebands_beside_a_given_trace_clear_its_wings():
    """A trace given (trace=) with a window narrower than its wings (±16 rows about a
    profile of sigma 8): the sidebands start 6 sigma from the trace, as for a trace
    found, and measure no background where there is none (with a 3-row gap they sat at
    2.4 sigma and read the wings, 0.3-0.6 ADU, as background)."""
    import astropy.units as u

    from specutils_colorcal import SensorResponse
    from specutils_colorcal.detector import Detector
    from specutils_colorcal.simulate import simulate_bayer_frame

    sim = simulate_bayer_frame(SensorResponse.builtin("nikon-d5100"),
                               (4705 + 5.7 * np.arange(400)) * u.AA,
                               Detector(gain=2.0, read_noise=6.0, well_depth=30000.0,
                                        bits=16), n_rows=200, trace_sigma=8.0, seed=2,
                               temperature=3200 * u.K)
    ex = extract_colors(sim.ccd, trace=99.5, trace_width=32)
    record = ex.background
    assert record["gap"] >= 6 * 8 - 16 - 1
    for name, level in record["level"].items():
        assert abs(level) < 3 * record["sigma"][name] + 0.02, name
