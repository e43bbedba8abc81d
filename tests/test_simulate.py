"""Simulators: reference and distorted solutions, blackbody photons, the paper's
observation and raw Bayer frames, checked against hand computations and statistics."""

import astropy.units as u
import numpy as np
import pytest
from astropy import constants as const
from astropy.tests.helper import assert_quantity_allclose
from numpy.testing import assert_allclose, assert_array_equal

from specutils_colorcal.exceptions import SensorFileError
from specutils_colorcal.simulate import (
    blackbody_photons,
    distorted_solutions,
    lamp_photons,
    linear_reference,
    simulate_bayer_frame,
    simulate_paper_observation,
)


# ----------------------------------------------------------------------------- solutions
def test_linear_reference():
    ref = linear_reference()
    assert ref.shape == (4008,) and ref.unit == u.AA
    assert_quantity_allclose(ref[[0, -1]], [4700.0, 7000.0] * u.AA, rtol=1e-15)
    assert_allclose(np.diff(ref.value), 2300.0 / 4007, rtol=1e-9)
    assert_quantity_allclose(linear_reference(5, 470 * u.nm, 700 * u.nm)[2], 5850 * u.AA)
    with pytest.raises(TypeError, match="Quantity"):
        linear_reference(10, 4700.0, 7000.0)
    with pytest.raises(ValueError, match="n_pixels"):
        linear_reference(1)


def test_distorted_solutions_follow_the_paper():
    runs, n = 1000, 4008
    lam = distorted_solutions(runs, n, seed=2026)
    assert lam.shape == (runs, n) and lam.unit == u.AA
    dev = (lam - linear_reference(n)).to_value(u.AA)
    x = np.arange(n, dtype=float)
    # Ends moved independently, uniformly, by at most 1 Å.
    ends = dev[:, [0, -1]]
    assert np.abs(ends).max() <= 1.0
    assert np.abs(ends).max() > 0.99
    assert abs(ends.mean()) < 3 * np.sqrt(1 / 3 / ends.size)
    assert ends.std() == pytest.approx(1 / np.sqrt(3), rel=0.05)
    assert abs(np.corrcoef(ends[:, 0], ends[:, 1])[0, 1]) < 0.1
    # Exactly a quadratic: fitting degree 2 leaves nothing.
    coeffs = np.polynomial.polynomial.polyfit(x, dev.T, 2)
    fitted = np.polynomial.polynomial.polyval(x, coeffs)
    assert_allclose(fitted, dev, atol=1e-9)
    # A crossover pixel in the middle 2000 keeps the reference wavelength.
    first = (n - 2000) // 2
    crossings = []
    for row in dev:
        zero = np.flatnonzero(np.abs(row) < 1e-9)
        assert zero.size == 1
        assert first <= zero[0] < first + 2000
        crossings.append(zero[0])
    crossings = np.array(crossings)
    assert crossings.min() < first + 100 and crossings.max() > first + 1900


def test_distorted_solutions_options_and_seeding():
    a = distorted_solutions(3, 500, seed=1)
    assert_array_equal(a, distorted_solutions(3, 500, seed=1))
    assert_array_equal(a, distorted_solutions(3, 500, rng=np.random.default_rng(1)))
    assert not np.array_equal(a, distorted_solutions(3, 500, seed=2))
    small = distorted_solutions(200, 500, max_shift=0.1 * u.AA, crossover_width=250, seed=3)
    dev = (small - linear_reference(500)).to_value(u.AA)
    assert np.abs(dev[:, [0, -1]]).max() <= 0.1
    assert np.abs(dev).max() <= 0.1
    zero = np.argmin(np.abs(dev), axis=1)
    assert zero.min() >= 125 and zero.max() < 375
    with pytest.raises(TypeError, match="not both"):
        distorted_solutions(2, seed=1, rng=np.random.default_rng(1))
    with pytest.raises(TypeError, match="Generator"):
        distorted_solutions(2, rng=np.random.RandomState(1))


# ----------------------------------------------------------------------------- photons
def test_blackbody_photons_is_planck_in_photon_units():
    lam = np.array([3000.0, 4700.0, 6000.0, 7000.0, 10000.0]) * u.AA
    t = 6000 * u.K
    # Photon radiance 2 c / λ^4 / (exp(hc / λkT) - 1), per sr.
    x = (const.h * const.c / (lam * const.k_B * t)).decompose().value
    expected = (2 * const.c / lam**4 / np.expm1(x)).to_value(1 / (u.s * u.cm**2 * u.AA))
    assert_allclose(blackbody_photons(lam, t), expected, rtol=1e-10)
    # The photon spectrum of 6000 K peaks near 6100 Å (the energy spectrum near 4830 Å).
    grid = np.linspace(3000.0, 10000.0, 7001) * u.AA
    peak = grid[np.argmax(blackbody_photons(grid, t))].to_value(u.AA)
    assert peak == pytest.approx(3.670e7 / 6000.0, abs=5.0)
    assert_allclose(blackbody_photons(600 * u.nm, 6000 * u.K),
                    blackbody_photons(6000 * u.AA, 6000 * u.K), rtol=1e-14)
    with pytest.raises(ValueError, match="> 0 K"):
        blackbody_photons(lam, -5 * u.K)
    with pytest.raises(TypeError, match="Quantity"):
        blackbody_photons(lam, 6000.0)


@pytest.mark.parametrize("reverse", [False, True])
def test_lamp_photons_fill_ninety_percent(kai_sensor, kai_detector, reverse):
    lam = np.linspace(4700.0, 7000.0, 4008)
    if reverse:
        lam = lam[::-1]
    photons = lamp_photons(lam * u.AA, kai_sensor, kai_detector)
    qe = np.array([kai_sensor.qe(lam * u.AA, c) for c in kai_sensor.colors])
    assert np.max(qe * photons) == pytest.approx(0.9 * 60000, rel=1e-12)
    shape = blackbody_photons(lam * u.AA, 6000 * u.K) * (2300.0 / 4007)
    assert_allclose(photons / shape, (photons / shape)[0], rtol=1e-9)
    assert np.all(photons > 0)
    dim = lamp_photons(lam * u.AA, kai_sensor, kai_detector, fill_fraction=0.45)
    assert_allclose(dim, photons / 2, rtol=1e-12)
    profile = lamp_photons(lam * u.AA, kai_sensor, kai_detector, peak_profile=0.5)
    assert_allclose(profile, photons * 2, rtol=1e-12)


# ----------------------------------------------------------------------------- paper obs.
def test_paper_observation_noiseless_is_qe_times_photons(kai_sensor, kai_detector):
    lam = distorted_solutions(2, 4008, seed=8)
    obs = simulate_paper_observation(kai_sensor, lam, kai_detector, noise=False)
    qe = np.array([kai_sensor.qe(lam, c) for c in kai_sensor.colors])
    assert_allclose(obs.electrons_expected, qe * obs.photons[None], rtol=1e-12)
    assert_allclose(obs.adu, obs.electrons_expected / kai_detector.gain, rtol=1e-12)
    # Without a separate scale solution the brightest pixel is at 90 % of the well.
    assert_allclose(obs.electrons_expected.max(axis=(0, 2)), 54000.0, rtol=1e-12)
    assert obs.adu.shape == (3, 2, 4008) and obs.colors == ("R", "G", "B")
    assert obs.n_readings == 1


def test_paper_observation_scale_wavelength_fixes_the_lamp(kai_sensor, kai_detector):
    ref = linear_reference()
    lam = distorted_solutions(3, seed=9)
    obs = simulate_paper_observation(kai_sensor, lam, kai_detector, noise=False,
                                     scale_wavelength=ref)
    base = simulate_paper_observation(kai_sensor, ref, kai_detector, noise=False)
    # The same lamp brightness in every run: photons differ only by the spectrum and
    # the local dispersion of the distorted solution.
    expected = (base.photons * blackbody_photons(lam, 6000 * u.K)
                / blackbody_photons(ref, 6000 * u.K)
                * np.abs(np.gradient(lam.value, axis=-1)) / np.gradient(ref.value))
    assert_allclose(obs.photons, expected, rtol=1e-9)
    assert_allclose(obs.electrons_expected.max(), 54000.0, rtol=2e-3)


@pytest.mark.parametrize("exposures, pixels", [(1, 1), (4, 5)])
def test_paper_observation_statistics(kai_sensor, kai_detector, exposures, pixels):
    n_runs = 3000
    lam = np.broadcast_to(linear_reference(40).value, (n_runs, 40)) * u.AA
    obs = simulate_paper_observation(kai_sensor, lam, kai_detector, exposures=exposures,
                                     pixels_per_colour=pixels, seed=31)
    n = exposures * pixels
    assert obs.n_readings == n
    g, rn = kai_detector.gain, kai_detector.read_noise
    expected = obs.electrons_expected[:, 0, :] / g
    # Bright enough that full-well clipping and zero clipping never happen.
    assert expected.min() > 10 * np.sqrt(n) * rn / g
    mean = obs.adu.mean(axis=1)
    var = obs.adu.var(axis=1, ddof=1)
    model_var = expected / g + n * (rn**2 / g**2 + 1.0 / 12.0)
    z = (mean - expected) / np.sqrt(model_var / n_runs)
    assert np.abs(z).max() < 5.0
    assert abs(z.mean()) < 5.0 / np.sqrt(z.size)
    ratio = var / model_var
    assert ratio.mean() == pytest.approx(1.0, abs=0.01)   # 120 cells x 0.026 each
    assert np.all(np.abs(ratio - 1) < 0.15)
    if n == 1:
        assert_array_equal(obs.adu, np.rint(obs.adu))


def test_paper_observation_seeding(kai_sensor):
    lam = linear_reference(100)
    a = simulate_paper_observation(kai_sensor, lam, seed=4).adu
    assert_array_equal(a, simulate_paper_observation(kai_sensor, lam, seed=4).adu)
    assert not np.array_equal(a, simulate_paper_observation(kai_sensor, lam, seed=5).adu)
    with pytest.raises(TypeError, match="not both"):
        simulate_paper_observation(kai_sensor, lam, seed=4, rng=np.random.default_rng(4))


# ----------------------------------------------------------------------------- Bayer
def _expected_frame(sensor, lam, photons, profile, pattern, gain, dispersion_axis=1):
    """Each pixel: photons(x) * profile(r) * QE of its own colour at λ(x), in ADU."""
    n = lam.size
    if dispersion_axis == 1:
        rows, cols = np.meshgrid(np.arange(profile.size), np.arange(n), indexing="ij")
        x, r = cols, rows
    else:
        rows, cols = np.meshgrid(np.arange(n), np.arange(profile.size), indexing="ij")
        x, r = rows, cols
    letters = np.array(list(pattern))[2 * (rows % 2) + (cols % 2)]
    qe = {c: sensor.qe(lam * u.AA, c) for c in ("R", "G", "B")}
    out = np.zeros(letters.shape)
    for c, curve in qe.items():
        out = np.where(letters == c, photons[x] * profile[r] * curve[x], out)
    return out / gain


@pytest.mark.parametrize("pattern", ["RGGB", "BGGR", "GRBG", "GBRG"])
def test_bayer_frame_noiseless_pixels(kai_sensor, kai_detector, small_truth, pattern):
    sim = simulate_bayer_frame(kai_sensor, small_truth, kai_detector, pattern=pattern,
                               n_rows=16, noise=False)
    lam = small_truth.to_value(u.AA)
    expected = _expected_frame(kai_sensor, lam, sim.photons, sim.profile, pattern,
                               kai_detector.gain)
    assert sim.ccd.shape == (16, lam.size)
    assert_allclose(sim.ccd.data, expected, rtol=1e-12)
    assert_quantity_allclose(sim.wavelength, small_truth)
    assert sim.pattern == pattern and sim.ccd.meta["BAYERPAT"] == pattern
    # The photons are the lamp seen along the true solution.
    shape = blackbody_photons(small_truth, 6000 * u.K) * np.abs(np.gradient(lam))
    assert_allclose(sim.photons / shape, (sim.photons / shape)[0], rtol=1e-9)


@pytest.mark.parametrize("n_rows", [32, 33, 64])
def test_bayer_frame_brightest_pixel_at_ninety_percent(kai_sensor, kai_detector, n_rows):
    sim = simulate_bayer_frame(kai_sensor, linear_reference(1000), kai_detector,
                               n_rows=n_rows, noise=False)
    assert sim.ccd.data.max() * kai_detector.gain == pytest.approx(54000.0, rel=1e-3)


def test_bayer_frame_header(small_frame, kai_detector):
    meta = small_frame.ccd.meta
    for key in ("BAYERPAT", "XBAYROFF", "YBAYROFF", "ROWORDER", "GAIN", "RDNOISE",
                "SATURATE", "EXPTIME", "BUNIT"):
        assert key in meta
    assert meta["BAYERPAT"] == "RGGB"
    assert meta["XBAYROFF"] == 0 and meta["YBAYROFF"] == 0
    assert meta["ROWORDER"] == "TOP-DOWN"
    assert meta["GAIN"] == pytest.approx(kai_detector.gain)
    assert meta["RDNOISE"] == pytest.approx(30.0)
    assert meta["SATURATE"] == pytest.approx(kai_detector.saturation_after_bias(100.0))
    assert meta["EXPTIME"] == pytest.approx(1.0)
    assert meta["BUNIT"].lower() == "adu"
    assert small_frame.ccd.unit == u.adu
    assert small_frame.ccd.shape == (32, 1000)
    assert small_frame.dispersion_axis == 1
    rows = np.arange(32)[small_frame.trace_rows]      # centre 15.5 +- 4 sigma of 4 rows
    assert rows[0] == 0 and rows[-1] == 31


def test_bayer_frame_profile_and_trace(kai_sensor, kai_detector, small_truth):
    sim = simulate_bayer_frame(kai_sensor, small_truth, kai_detector, n_rows=32,
                               trace_sigma=2.0, noise=False)
    rows = np.arange(32)
    assert_allclose(sim.profile, np.exp(-0.5 * ((rows - 15.5) / 2.0) ** 2), rtol=1e-14)
    inside = rows[sim.trace_rows]
    assert inside[0] <= 15.5 - 8 and inside[-1] >= 15.5 + 8       # covers +-4 sigma
    assert inside[0] >= 15.5 - 8 - 2 and inside[-1] <= 15.5 + 8 + 2
    off = simulate_bayer_frame(kai_sensor, small_truth, kai_detector, n_rows=32,
                               trace_center=10.0, trace_sigma=2.0, noise=False)
    assert np.argmax(off.ccd.data[:, 500]) in (9, 10, 11)
    assert off.profile[10] == 1.0


def test_bayer_frame_dispersion_axis_zero_is_the_transpose(kai_sensor, kai_detector,
                                                           small_truth):
    lam = small_truth
    for pattern, transposed in (("RGGB", "RGGB"), ("GRBG", "GBRG"), ("BGGR", "BGGR")):
        along_cols = simulate_bayer_frame(kai_sensor, lam, kai_detector, pattern=pattern,
                                          n_rows=16, noise=False)
        along_rows = simulate_bayer_frame(kai_sensor, lam, kai_detector, pattern=transposed,
                                          n_rows=16, noise=False, dispersion_axis=0)
        assert along_rows.ccd.shape == (lam.size, 16)
        assert along_rows.dispersion_axis == 0
        assert_allclose(along_rows.ccd.data, along_cols.ccd.data.T, rtol=1e-12)
        expected = _expected_frame(kai_sensor, lam.value, along_rows.photons,
                                   along_rows.profile, transposed, kai_detector.gain,
                                   dispersion_axis=0)
        assert_allclose(along_rows.ccd.data, expected, rtol=1e-12)
    with pytest.raises(ValueError, match="dispersion_axis"):
        simulate_bayer_frame(kai_sensor, lam, kai_detector, dispersion_axis=2, noise=False)


def test_bayer_frame_decreasing_wavelength(kai_sensor, kai_detector, small_truth):
    up = simulate_bayer_frame(kai_sensor, small_truth, kai_detector, pattern="RGGB",
                              n_rows=16, noise=False)
    # Flipping an even-width RGGB frame left-right gives a GRBG frame.
    down = simulate_bayer_frame(kai_sensor, small_truth[::-1], kai_detector, pattern="GRBG",
                                n_rows=16, noise=False)
    assert_allclose(down.ccd.data, up.ccd.data[:, ::-1], rtol=1e-12)
    assert_quantity_allclose(down.wavelength, small_truth[::-1])
    expected = _expected_frame(kai_sensor, small_truth.value[::-1], down.photons,
                               down.profile, "GRBG", kai_detector.gain)
    assert_allclose(down.ccd.data, expected, rtol=1e-12)
    assert np.all(down.photons > 0)


def test_bayer_frame_noise_statistics(kai_sensor, kai_detector, small_truth, small_frame):
    clean = simulate_bayer_frame(kai_sensor, small_truth, kai_detector, n_rows=32, noise=False)
    g = kai_detector.gain
    expected = clean.ccd.data
    assert expected.max() * g < kai_detector.well_depth
    variance = expected / g + 30.0**2 / g**2 + 1.0 / 12.0   # shot + read² + rounding
    z = (small_frame.ccd.data - expected) / np.sqrt(variance)
    assert abs(z.mean()) < 5 / np.sqrt(z.size)
    assert z.std() == pytest.approx(1.0, rel=0.02)
    # The bright core alone (shot-noise dominated) behaves the same.
    core = expected > 1000
    assert z[core].std() == pytest.approx(1.0, rel=0.03)
    assert_array_equal(small_frame.ccd.data, np.rint(small_frame.ccd.data))
    # Bias-subtracted: the dark wings scatter around zero, below it too.
    assert small_frame.ccd.data.min() < 0


def test_bayer_frame_seeding_and_response(kai_sensor, kai_detector, small_truth):
    a = simulate_bayer_frame(kai_sensor, small_truth, kai_detector, n_rows=8, seed=5)
    b = simulate_bayer_frame(kai_sensor, small_truth, kai_detector, n_rows=8, seed=5)
    c = simulate_bayer_frame(kai_sensor, small_truth, kai_detector, n_rows=8, seed=6)
    assert_array_equal(a.ccd.data, b.ccd.data)
    assert not np.array_equal(a.ccd.data, c.ccd.data)
    response = np.random.default_rng(1).uniform(0.9, 1.1, (8, small_truth.size))
    clean = simulate_bayer_frame(kai_sensor, small_truth, kai_detector, n_rows=8, noise=False)
    prnu = simulate_bayer_frame(kai_sensor, small_truth, kai_detector, n_rows=8, noise=False,
                                pixel_response=response)
    assert_allclose(prnu.ccd.data, clean.ccd.data * response, rtol=1e-12)
    with pytest.raises(ValueError, match="pixel_response"):
        simulate_bayer_frame(kai_sensor, small_truth, kai_detector, n_rows=8, noise=False,
                             pixel_response=response[:4])


def test_bayer_frame_rejects_uncovered_solution(kai_sensor):
    two = kai_sensor.select(["R", "G"])
    with pytest.raises(SensorFileError, match="lacks the colour column"):
        simulate_bayer_frame(two, linear_reference(100), noise=False)
    with pytest.raises(SensorFileError, match="simulated solution"):
        simulate_bayer_frame(kai_sensor, linear_reference(100, 2000 * u.AA, 3000 * u.AA),
                             noise=False)
