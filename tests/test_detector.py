"""Detector: gain, Eq. 5 noise, ADU variance and the Eqs. 3/7 exposure statistics."""

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from specutils_colorcal.detector import KAI11002, Detector


def test_default_gain_is_well_over_two_to_the_bits():
    det = Detector(well_depth=60000, read_noise=30, bits=14)
    assert det.gain == pytest.approx(60000 / 16384, rel=1e-15)
    assert det.max_adu == 16383
    assert det.saturation_adu == 16383.0         # well / gain = 16384 > ADC top
    assert Detector(well_depth=350000, bits=16).gain == pytest.approx(350000 / 65536)
    explicit = Detector(well_depth=60000, read_noise=30, bits=14, gain=2.0)
    assert explicit.gain == 2.0
    assert explicit.saturation_adu == 16383.0    # the ADC saturates before the well
    deep_adc = Detector(well_depth=10000, read_noise=5, bits=16, gain=1.0)
    assert deep_adc.saturation_adu == 10000.0    # the well saturates first
    assert deep_adc.saturation_after_bias(100.0) == 10000.0
    assert Detector(well_depth=60000, bits=14, gain=1.0).saturation_after_bias(100) == 16283
    assert KAI11002 == Detector(well_depth=60000.0, read_noise=30.0, bits=14)


def test_eq5_noise_by_hand():
    det = Detector(well_depth=60000, read_noise=30, bits=14, dark_current=2.5)
    te = np.array([0.0, 100.0, 10000.0, 54000.0])
    assert_allclose(det.noise(te), np.sqrt(te + 900.0), rtol=1e-15)
    assert_allclose(det.noise(te, exptime=40.0), np.sqrt(te + 900.0 + 100.0), rtol=1e-15)


def test_variance_adu_by_hand():
    det = Detector(well_depth=60000, read_noise=30, bits=14)
    g = det.gain
    adu = np.array([0.0, 1000.0, 14000.0])
    assert_allclose(det.variance_adu(adu), adu / g + 900.0 / g**2 + 1 / 12, rtol=1e-14)
    assert_allclose(det.variance_adu(adu, n_pixels=20),
                    adu / g + 20 * (900.0 / g**2 + 1 / 12), rtol=1e-14)
    # A negative reading (below the bias) carries no shot noise.
    assert_allclose(det.variance_adu(-5.0), 900.0 / g**2 + 1 / 12, rtol=1e-14)


@pytest.mark.parametrize("electrons", [50.0, 3000.0, 40000.0])
def test_expose_mean_and_variance(electrons):
    det = Detector(well_depth=60000, read_noise=30, bits=14)
    rng = np.random.default_rng(101)
    n = 200_000
    adu = det.expose(np.full(n, electrons), rng, pedestal=200.0) - 200.0
    g = det.gain
    var = (electrons + 900.0) / g**2 + 1.0 / 12.0    # shot + read², plus rounding
    assert abs(adu.mean() - electrons / g) < 5 * np.sqrt(var / n)
    # The sample variance has relative std sqrt(2/n) = 0.3 %.
    assert adu.var(ddof=1) == pytest.approx(var, rel=0.02)
    assert_array_equal(adu, np.rint(adu))


def test_expose_without_rounding_and_without_read_noise():
    det = Detector(well_depth=60000, read_noise=0, bits=14)
    rng = np.random.default_rng(3)
    adu = det.expose(np.full(100_000, 1000.0), rng, quantize=False)
    # Pure Poisson in electrons: variance equals the mean (in e-).
    electrons = adu * det.gain
    assert_allclose(electrons, np.rint(electrons), atol=1e-9)
    assert electrons.var(ddof=1) == pytest.approx(1000.0, rel=0.03)
    assert not np.all(adu == np.rint(adu))


def test_expose_clips_at_full_well_and_adc():
    det = Detector(well_depth=60000, read_noise=30, bits=14)
    rng = np.random.default_rng(4)
    adu = det.expose(np.full(1000, 2 * det.well_depth), rng)
    assert np.all(adu == det.max_adu)
    small_adc = Detector(well_depth=60000, read_noise=30, bits=14, gain=1.0)
    assert np.all(small_adc.expose(np.full(10, 30000.0), rng) == 16383.0)


def test_pedestal_keeps_noise_around_zero():
    det = Detector(well_depth=60000, read_noise=30, bits=14)
    rng = np.random.default_rng(5)
    clipped = det.expose(np.zeros(50_000), rng)
    assert clipped.min() == 0.0 and clipped.mean() > 2.0     # half the noise lost
    biased = det.expose(np.zeros(50_000), rng, pedestal=100.0) - 100.0
    assert abs(biased.mean()) < 5 * np.sqrt((900 / det.gain**2 + 1 / 12) / 50_000)
    assert biased.min() < -10.0


def test_dark_current_adds_signal():
    det = Detector(well_depth=60000, read_noise=0, bits=14, dark_current=10.0)
    rng = np.random.default_rng(6)
    adu = det.expose(np.full(100_000, 500.0), rng, exptime=30.0, quantize=False)
    assert (adu * det.gain).mean() == pytest.approx(800.0, rel=0.005)
    assert (adu * det.gain).var(ddof=1) == pytest.approx(800.0, rel=0.03)


def test_expose_is_reproducible_with_a_seed():
    det = Detector()
    a = det.expose(np.full(100, 2000.0), np.random.default_rng(9))
    b = det.expose(np.full(100, 2000.0), np.random.default_rng(9))
    c = det.expose(np.full(100, 2000.0), np.random.default_rng(10))
    assert_array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("kwargs, error", [
    ({"well_depth": -1.0}, ValueError),
    ({"well_depth": 0.0}, ValueError),
    ({"well_depth": np.nan}, ValueError),
    ({"well_depth": np.inf}, ValueError),
    ({"well_depth": True}, TypeError),
    ({"well_depth": "60000"}, TypeError),
    ({"read_noise": -3.0}, ValueError),
    ({"read_noise": np.nan}, ValueError),
    ({"read_noise": False}, TypeError),
    ({"bits": 0}, ValueError),
    ({"bits": 14.0}, TypeError),
    ({"bits": True}, TypeError),
    ({"gain": -2.0}, ValueError),
    ({"gain": 0.0}, ValueError),
    ({"gain": np.nan}, ValueError),
    ({"gain": True}, TypeError),
    ({"dark_current": -0.1}, ValueError),
    ({"dark_current": np.nan}, ValueError),
])
def test_detector_rejects_bad_values(kwargs, error):
    with pytest.raises(error, match=next(iter(kwargs))):
        Detector(**kwargs)


def test_detector_is_immutable():
    det = Detector()
    with pytest.raises(dataclasses.FrozenInstanceError):
        det.gain = 1.0
    assert Detector(read_noise=0).read_noise == 0.0
