"""Narrow tilted traces (`specutils_colorcal.extract.narrow`): a profile narrower than a
pixel whose centre crosses the colour rows, modelled per colour row."""

import warnings

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.exceptions import UncharacterisedSensorWarning
from specutils_colorcal.extract import extract_colors
from specutils_colorcal.extract.narrow import fit_narrow_profile, sampled_shares
from specutils_colorcal.extract.profile import slot_weights
from specutils_colorcal.fit.zero_point import velocity_zero_point
from specutils_colorcal.simulate import simulate_bayer_frame

N_COLS, N_ROWS = 800, 48
TILT = np.tan(np.radians(0.3))  # 4.2 rows over the frame


@pytest.fixture(scope="module")
def sensor():
    return SensorResponse.builtin("nikon-d5100")


@pytest.fixture(scope="module")
def truth():
    return (4720.0 + 2.8 * np.arange(N_COLS)) * u.AA


def _centre(x):
    return 21.3 + TILT * (np.asarray(x) - 400.0)


def _sim(sensor, truth, sigma, *, seed=5, centre=_centre):
    return simulate_bayer_frame(sensor, truth, n_rows=N_ROWS, trace_sigma=sigma,
                                trace_center=centre, seed=seed, temperature=3200 * u.K)


def test_sampled_shares_is_the_gaussian_at_each_row():
    share = sampled_shares(np.arange(4), np.array([1.25]), 0.7)
    expect = np.exp(-0.5 * ((np.arange(4) - 1.25) / 0.7) ** 2)
    np.testing.assert_allclose(share[:, 0], expect, rtol=1e-12)


@pytest.mark.parametrize("sigma", [0.6, 0.9])
def test_extraction_measures_centre_and_width_of_a_narrow_tilted_trace(sensor, truth, sigma):
    sim = _sim(sensor, truth, sigma)
    ex = extract_colors(sim.ccd)
    # the width measured by moments alone is off by several per cent at 0.6 px
    assert ex.profile_sigma == pytest.approx(sigma, abs=3e-3)
    assert np.max(np.abs(ex.trace_center - sim.trace_center)) < 0.01


def test_weights_follow_each_colour_rows_share(sensor, truth):
    """The two colour rows' weights are the sampled profile's shares: their ratio swings
    by a factor of 2.5 as the centre crosses the rows."""
    sim = _sim(sensor, truth, 0.6)
    ex = extract_colors(sim.ccd)
    rows = np.arange(N_ROWS)
    share = sampled_shares(rows, sim.trace_center, 0.6)
    even, odd = share[0::2].sum(axis=0), share[1::2].sum(axis=0)
    # (the columns without a saturated or rejected pixel)
    good = np.all(ex.n_pixels == np.median(ex.n_pixels, axis=1, keepdims=True), axis=0)
    assert good.sum() > 0.4 * N_COLS
    ratio = ex.weight[0] / ex.weight[1]
    expect = even / odd
    assert np.ptp(np.log(expect[good])) > 0.7  # the effect is large (a factor of 2.5)
    np.testing.assert_allclose(ratio[good], expect[good], rtol=2e-3)


def test_a_straight_narrow_trace_is_left_to_the_row_balance(sensor, truth):
    sim = _sim(sensor, truth, 0.6, centre=21.3)
    block = np.asarray(sim.ccd.data, float)
    cell = np.array([[0, 1], [2, 3]])
    fitted = fit_narrow_profile(block, np.ones(block.shape, bool), np.arange(N_ROWS), cell,
                                np.full(N_COLS, 21.3), 0.6, gain=1.0, read_noise=5.0)
    assert fitted is None
    # (and a wide profile is not modelled either)
    assert fit_narrow_profile(block, np.ones(block.shape, bool), np.arange(N_ROWS), cell,
                              _centre(np.arange(N_COLS)), 2.5, gain=1.0,
                              read_noise=5.0) is None


def test_slot_weights_sampled_counts_the_excluded_pixels_share():
    rows = np.broadcast_to(np.arange(6)[:, None], (6, 3)).astype(float)
    parity = np.broadcast_to((np.arange(6) % 2)[:, None], (6, 3))
    centre = np.array([2.0, 2.5, 3.0])
    bad = np.zeros((6, 3), bool)
    bad[2, 0] = True  # the peak of column 0's even row
    w = slot_weights(np.ones((6, 3)), bad, parity, rows, centre=centre, sigma=0.6,
                     sampled=True)
    share = sampled_shares(np.arange(6), centre, 0.6)
    full = np.stack([share[0::2].sum(axis=0), share[1::2].sum(axis=0)])
    np.testing.assert_allclose(w[:, 1:], full[:, 1:] / full[:, 1:].mean(axis=0), rtol=1e-12)
    assert w[0, 0] == pytest.approx((full[0, 0] - 1.0) / full[:, 0].mean(), rel=1e-12)


@pytest.mark.parametrize("sigma", [0.6, 0.9])
def test_narrow_tilted_trace_calibrates_unbiased_with_chi2_near_one(sensor, truth, sigma):
    cal = ColorFractionCalibrator(sensor, [4720.0, 4720.0 + 2.8 * (N_COLS - 1)] * u.AA)
    z, chi2 = [], []
    for seed in (11, 12, 13):
        sim = _sim(sensor, truth, sigma, seed=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UncharacterisedSensorWarning)
            sol = cal.fit(sim.ccd)
        err = velocity_zero_point(sol.wavelength(), truth)
        z.append(float(err / sol.rv_precision))
        chi2.append(sol.quality["reduced_chi2"])
    # before the per-row model: no convergence (0.6 px) or chi-square ~3-7 (0.9 px)
    assert max(chi2) < 1.15, chi2
    assert abs(np.mean(z)) < 2.0 and max(np.abs(z)) < 3.5, z
