"""The local cross-dispersion profile, outlier rejection and the ADC floor's bias
(`specutils_colorcal.extract.profile`), and the rejection's count in a solution."""

import warnings

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.detector import Detector
from specutils_colorcal.fit.misfit import chi2_limit
from specutils_colorcal.exceptions import CalibrationError, ColorCalWarning
from specutils_colorcal.extract.background import censored_mean
from specutils_colorcal.extract.profile import (clipping_bias, predict, reject_outliers,
                                                slot_fractions)
from specutils_colorcal.fit.zero_point import velocity_zero_point
from specutils_colorcal.simulate import Imperfections, simulate_bayer_frame
from specutils_colorcal.fit import FitOptions
from specutils_colorcal.extract import ExtractionOptions

H, N = 16, 400
GAIN, READ_NOISE = 2.0, 6.0
ROW0 = 40  # the window's first row (even: parity 0 first)


def _expected(peak=4000.0):
    """A window's expected counts: a Gaussian profile (sigma 2.5 rows) times a flux that
    differs by colour (columns alternate) and varies along the dispersion."""
    rows = np.arange(ROW0, ROW0 + H)[:, None]
    cols = np.arange(N)[None, :]
    profile = np.exp(-0.5 * ((rows - (ROW0 + 7.3)) / 2.5) ** 2)
    flux = peak * (0.6 + 0.4 * np.sin(cols / 60.0) ** 2) * np.where(cols % 2 == 0, 1.0, 0.55)
    colour_row = np.where(rows % 2 == 0, 1.0, 0.8)
    return profile * flux * colour_row


def _noisy(expected, rng):
    electrons = rng.poisson(expected * GAIN) + rng.normal(0.0, READ_NOISE, expected.shape)
    return np.rint(electrons / GAIN)


PARITY = np.broadcast_to((np.arange(ROW0, ROW0 + H) % 2)[:, None], (H, N))
NO_BAD = np.zeros((H, N), bool)


def _slot_sums(values):
    return np.stack([np.sum(np.where(PARITY == s, values, 0.0), axis=0) for s in (0, 1)])


# ------------------------------------------------------------------ the local profile
def test_slot_fractions_are_the_profile_shares_and_sum_to_one(rng):
    expected = _expected()
    exact = slot_fractions(expected, NO_BAD, PARITY)
    np.testing.assert_allclose(_slot_sums(exact), 1.0, atol=1e-12)
    truth = expected / np.where(PARITY == 0, _slot_sums(expected)[0], _slot_sums(expected)[1])
    np.testing.assert_allclose(exact, truth, atol=1e-12)
    noisy = slot_fractions(_noisy(expected, rng), NO_BAD, PARITY)
    np.testing.assert_allclose(_slot_sums(noisy), 1.0, atol=0.01)
    # medians over 11 columns of a colour: within the 2 % allowed for (PROFILE_ERROR)
    assert np.max(np.abs(noisy - truth)) < 0.02 * truth.max()


def test_slot_fractions_skip_incomplete_slots(rng):
    expected = _expected()
    data = _noisy(expected, rng)
    bad = NO_BAD.copy()
    bad[7, 100:140] = True  # a bad column segment at the profile's peak row
    data[7, 100:140] = 1e6
    fractions = slot_fractions(data, bad, PARITY)
    truth = slot_fractions(expected, NO_BAD, PARITY)
    # the bad pixels' share is still known (from the complete slots around), and no other
    # share of those slots is inflated by the missing pixel
    np.testing.assert_allclose(fractions[:, 100:140], truth[:, 100:140],
                               atol=0.02 * truth.max())


# ------------------------------------------------------------------ rejection
def _inject(data, rng, n_hot=40, n_rays=40):
    """Hot pixels (single) and cosmic rays (2-pixel clusters) in the window's middle rows,
    each at least 1500 ADU: 15 sigma at the brightest pixels (shot noise 45 ADU and the
    2 % profile error allowed for, 80 ADU)."""
    out = data.copy()
    hit = set()
    cols = rng.choice(np.arange(2, N - 2), n_hot + n_rays, replace=False)
    for i, c in enumerate(cols):
        r = int(rng.integers(3, H - 4))
        amp = float(np.exp(rng.uniform(np.log(1500.0), np.log(20000.0))))
        cells = [(r, c)] if i < n_hot else [(r, c), (r + 1, c)]
        for rr, cc in cells:
            out[rr, cc] += amp / len(cells)
            hit.add((rr, cc))
    return out, hit


def test_reject_outliers_finds_hot_pixels_and_cosmic_rays(rng):
    expected = _expected()
    clean = _noisy(expected, rng)
    data, hit = _inject(clean, rng)
    fractions = slot_fractions(data, NO_BAD, PARITY)
    bad, n = reject_outliers(data, NO_BAD, PARITY, fractions, gain=GAIN,
                             read_noise=READ_NOISE)
    found = {tuple(p) for p in np.argwhere(bad)}
    assert hit <= found  # every defect
    assert n == len(found) and len(found - hit) <= 0.002 * H * N  # few good pixels more
    assert not NO_BAD.any()  # the input mask is not modified


def test_reject_outliers_keeps_a_clean_frame(rng):
    data = _noisy(_expected(), rng)
    fractions = slot_fractions(data, NO_BAD, PARITY)
    bad, n = reject_outliers(data, NO_BAD, PARITY, fractions, gain=GAIN,
                             read_noise=READ_NOISE)
    assert n == int(bad.sum()) and n <= 0.001 * H * N
    # a lower threshold rejects more (the threshold is used)
    _, n_low = reject_outliers(data, NO_BAD, PARITY, fractions, gain=GAIN,
                               read_noise=READ_NOISE, threshold=2.5)
    assert n_low > 10 * max(n, 1)


def test_predict_uses_the_usable_pixels_only(rng):
    expected = _expected()
    fractions = slot_fractions(expected, NO_BAD, PARITY)
    spoiled = expected.copy()
    spoiled[7, :] = 1e6
    bad = NO_BAD.copy()
    bad[7, :] = True
    np.testing.assert_allclose(predict(spoiled, bad, PARITY, fractions), expected, rtol=1e-9)


# ------------------------------------------------------------------ the ADC's floor
def test_clipping_bias_matches_a_clipped_adc():
    """A faint window read by an ADC clipping at -2 ADU (a camera offset of 2): the bias
    predicted per pixel is the excess of the clipped mean over the true level."""
    rng = np.random.default_rng(11)
    floor = -2.0
    expected = _expected(peak=8.0)
    sigma = np.sqrt(READ_NOISE**2 / GAIN**2 + np.maximum(expected, 0.0) / GAIN + 1 / 12)
    reads = np.stack([np.maximum(_noisy(expected, rng), floor) for _ in range(400)])
    measured_excess = reads.mean(axis=0) - expected
    one = reads[0]
    fractions = slot_fractions(expected, NO_BAD, PARITY)  # the profile, known
    bias = clipping_bias(one, NO_BAD, PARITY, fractions, np.zeros((H, N)), floor=floor,
                         gain=GAIN, read_noise=READ_NOISE, step=1.0)
    exact = censored_mean(expected, floor, sigma, step=1.0) - expected
    assert np.all(bias >= 0) and exact.max() > 0.3  # clipping matters here
    # the prediction from one frame, its level from smoothed slot totals, vs the exact one
    assert np.median(np.abs(bias - exact)) < 0.1 * exact.max()
    # and the exact one vs 400 simulated reads (their mean: 0.15 ADU of noise)
    assert np.sqrt(np.mean((exact - measured_excess) ** 2)) < 0.2
    # far above the floor nothing is added
    bright = clipping_bias(_expected(), NO_BAD, PARITY, fractions, np.zeros((H, N)),
                           floor=floor, gain=GAIN, read_noise=READ_NOISE, step=1.0)
    assert np.max(bright[6:9]) < 1e-6


# ------------------------------------------------------------------ in the calibrator
@pytest.fixture(scope="module")
def defect_frames():
    sensor = SensorResponse.builtin("nikon-d5100")
    truth = (4720.0 + 3.8 * np.arange(600)) * u.AA
    detector = Detector(gain=2.0, read_noise=6.0, well_depth=30000.0, bits=16)
    common = dict(n_rows=120, trace_sigma=3.0, seed=21, temperature=3200 * u.K)
    clean = simulate_bayer_frame(sensor, truth, detector, **common)
    defects = Imperfections(hot_pixels=300, cosmic_rays=300)
    spoiled = simulate_bayer_frame(sensor, truth, detector, **common, imperfections=defects)
    return sensor, truth, clean, spoiled


def test_the_solution_counts_the_rejected_pixels(defect_frames):
    sensor, truth, clean, spoiled = defect_frames
    cal = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA)
    sol_clean = cal.fit(clean.ccd, rows=slice(45, 76))
    sol = cal.fit(spoiled.ccd, rows=slice(45, 76))
    # 600 defects over 120 rows: ~155 in the 31 window rows, a few below the threshold
    assert 60 <= sol.quality["excluded"]["rejected"] <= 250
    assert sol_clean.quality["excluded"]["rejected"] <= 5
    for s in (sol, sol_clean):
        err = (s.wavelength() - truth).to_value(u.AA)
        assert np.max(np.abs(err) / s.wavelength_uncertainty().to_value(u.AA)) < 5.0
    # without the rejection the same frame does not even converge
    without = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA,
                                      extraction=ExtractionOptions(reject=False),
                                      fit=FitOptions(max_iterations=20))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ColorCalWarning)
        with pytest.raises(CalibrationError):
            without.fit(spoiled.ccd, rows=slice(45, 76))


def test_a_zero_clipped_camera_is_warned_about_and_corrected():
    """A camera offset of 2 ADU (3 ADU of noise): ~30 % of the dark pixels read the floor.
    The calibrator says so, corrects the clipped means, and stays unbiased."""
    sensor = SensorResponse.builtin("nikon-d5100")
    truth = (4720.0 + 3.8 * np.arange(600)) * u.AA
    detector = Detector(gain=2.0, read_noise=6.0, well_depth=30000.0, bits=16)
    sim = simulate_bayer_frame(sensor, truth, detector, n_rows=120, trace_sigma=3.0,
                               seed=23, temperature=3200 * u.K, pedestal=2.0)
    cal = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA)
    with pytest.warns(ColorCalWarning, match=r"\d+\.\d+% of the frame's pixels sit at the "
                                             r"ADC's floor \(-2\)"):
        sol = cal.fit(sim.ccd)
    z = velocity_zero_point(sol.wavelength(), truth) / sol.rv_precision
    assert abs(float(z)) < 4.0
    assert sol.quality["reduced_chi2"] < chi2_limit(sol.quality["dof"])


@pytest.mark.parametrize("case", ["tilted 1 deg", "scattered light"])
def test_clean_frames_lose_no_pixels_to_the_rejection(case):
    """A window that follows a tilted trace steps by a row every 57 columns, and scattered
    light (up to 50 ADU here) carries its photon noise: neither makes clean pixels
    outliers. (The profile of a row held over part of the frame was filled with its
    median elsewhere, and the rejection's noise lacked the background's photon noise:
    53 and 65 clean pixels of these frames were rejected.)"""
    sensor = SensorResponse.builtin("nikon-d5100")
    truth = (4720.0 + 1.5 * np.arange(1500)) * u.AA
    detector = Detector(gain=2.0, read_noise=6.0, well_depth=30000.0, bits=16)
    kwargs = (dict(trace_center=lambda c: 45.0 + np.tan(np.radians(1.0)) * c)
              if case.startswith("tilted") else
              dict(trace_center=60.0, imperfections=Imperfections(scattered_light=0.004)))
    sim = simulate_bayer_frame(sensor, truth, detector, n_rows=120, trace_sigma=3.0,
                               seed=25, temperature=3200 * u.K, **kwargs)
    sol = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA).fit(sim.ccd)
    assert sol.quality["excluded"]["rejected"] <= 3
    z = velocity_zero_point(sol.wavelength(), truth) / sol.rv_precision
    assert abs(float(z)) < 4.0


@pytest.mark.parametrize("zeros", ["rounded", "set to 0"])
def test_exact_zeros_off_a_noise_free_trace_are_not_clipping(zeros):
    """A noise-free frame whose background is exactly 0 (rounded to whole ADU, or set to
    0 below 1 ADU): 28 % of the pixels sit at 0 in runs, not scattered like clipped
    noise. No ADC-floor warning and no correction (which moved it by -50 km/s, 2.2 sigma,
    when the zeros were taken for clipped noise of the header's RDNOISE)."""
    from astropy.nddata import CCDData

    sensor = SensorResponse.builtin("nikon-d5100")
    truth = (4720.0 + 3.8 * np.arange(600)) * u.AA
    detector = Detector(gain=2.0, read_noise=6.0, well_depth=30000.0, bits=16)
    sim = simulate_bayer_frame(sensor, truth, detector, n_rows=32, trace_sigma=3.0,
                               temperature=3200 * u.K, noise=False)
    data = np.asarray(sim.ccd.data)
    data = np.rint(data) if zeros == "rounded" else np.where(data < 1.0, 0.0, data)
    assert 0.25 < np.mean(data == 0) < 0.5  # the floor check's range
    cal = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        sol = cal.fit(CCDData(data, unit="adu", meta=sim.ccd.meta))
    assert not [w for w in seen if "ADC's floor" in str(w.message)]
    z = velocity_zero_point(sol.wavelength(), truth) / sol.rv_precision
    assert abs(float(z)) < 0.5


def test_the_floor_check_tells_clipped_noise_from_runs_of_zeros():
    """`noise_is_cut`: noise of 0.3-6 ADU clipped at 0 is clipped noise (the changes along
    a row are those of independent draws), a smooth signal cut at 0 is not."""
    from specutils_colorcal.extract.floor import noise_at_floor, noise_is_cut

    rng = np.random.default_rng(7)
    no_bad = np.zeros((48, 300), bool)
    level = np.linspace(-3.0, 8.0, 48)[:, None] * np.ones((1, 300))
    for sigma in (0.3, 1.0, 6.0):
        clipped = np.maximum(np.rint(level * sigma + rng.normal(0.0, sigma, level.shape)), 0)
        changes, expected, _ = noise_at_floor(clipped, no_bad, 0.0)
        assert changes / expected == pytest.approx(1.0, abs=0.15)
        assert noise_is_cut(clipped, no_bad, 0.0)
    smooth = np.maximum(np.rint(level * 2.0 + np.linspace(-4.0, 4.0, 300)), 0.0)
    assert not noise_is_cut(smooth, no_bad, 0.0)
    # pixels left out count neither way: the clipped half of a frame still reads clipped
    half = no_bad.copy()
    half[:, 150:] = True
    assert noise_is_cut(np.where(half, 0.0, clipped), half, 0.0)
