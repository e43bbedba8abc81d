"""The paper's per-colour estimator (baseline): exact recovery without noise, Eq. 10/11
uncertainties, the weighted combination and the RV error of a run."""

import astropy.units as u
import numpy as np
import pytest
from astropy.tests.helper import assert_quantity_allclose
from numpy.testing import assert_allclose, assert_array_equal

from specutils_colorcal.exceptions import SensorFileError
from specutils_colorcal.paper import PaperEstimate, paper_estimate
from specutils_colorcal.paper.budget import error_budget
from specutils_colorcal.simulate import (
    distorted_solutions,
    linear_reference,
    simulate_paper_observation,
)

C = 299792458.0


@pytest.fixture(scope="module")
def noiseless(kai_sensor, kai_detector):
    ref = linear_reference()
    truth = distorted_solutions(4, seed=77)
    obs = simulate_paper_observation(kai_sensor, truth, kai_detector, noise=False,
                                     scale_wavelength=ref)
    est = paper_estimate(kai_sensor, obs.adu, ref, gain=kai_detector.gain)
    return ref, truth, obs, est


def test_noiseless_recovers_the_distorted_solution(noiseless):
    ref, truth, obs, est = noiseless
    assert est.combined.shape == truth.shape
    assert est.wavelength.shape == (3,) + truth.shape
    error = np.abs(est.combined - truth).to_value(u.AA)
    assert np.all(np.isfinite(error))
    assert error.max() < 0.01
    # The reference is a poor answer here: the estimator really moved.
    assert np.abs(truth - ref).max() > 0.3 * u.AA
    assert np.all(np.abs(est.rv_error(truth).to_value(u.m / u.s)) < 1.0)


def test_noiseless_per_colour_estimates_in_monotonic_regions(noiseless, kai_sensor):
    ref, truth, obs, est = noiseless
    lam = truth.to_value(u.AA)
    for i, c in enumerate(kai_sensor.colors):
        _, dfrac = kai_sensor.color_fraction_angstrom(lam)
        steep = np.abs(dfrac[i]) > 1e-4          # clearly monotonic, informative
        assert steep.sum() > 1000
        err = np.abs(est.wavelength[i].to_value(u.AA) - lam)[steep]
        assert err.max() < 0.01


def test_sigma_is_eq10_eq11_at_the_reference(kai_sensor, kai_detector):
    ref = linear_reference()
    obs = simulate_paper_observation(kai_sensor, ref, kai_detector, noise=False)
    est = paper_estimate(kai_sensor, obs.adu, ref, gain=kai_detector.gain)
    budget = error_budget(kai_sensor, kai_detector)
    sig = est.sigma_wavelength.to_value(u.AA)
    want = budget.sigma_wavelength.to_value(u.AA)
    useful = want < 50.0
    assert useful.sum() > 5000
    assert_allclose(sig[useful], want[useful], rtol=2e-3)
    # The combination weights by 1/σ²: Eq. 14 from the estimator's own σ agrees.
    w = 1 / sig**2
    assert_allclose(np.sum(w * est.wavelength.to_value(u.AA), axis=0) / np.sum(w, axis=0),
                    est.combined.to_value(u.AA), rtol=1e-12)


def test_gain_scales_sigma_only(kai_sensor, kai_detector):
    ref = linear_reference()
    truth = distorted_solutions(1, seed=3)[0]
    obs = simulate_paper_observation(kai_sensor, truth, kai_detector, seed=4,
                                     scale_wavelength=ref)
    a = paper_estimate(kai_sensor, obs.adu, ref, gain=kai_detector.gain)
    b = paper_estimate(kai_sensor, obs.adu, ref, gain=4 * kai_detector.gain)
    assert_array_equal(a.wavelength, b.wavelength)
    assert_quantity_allclose(b.sigma_wavelength, a.sigma_wavelength / 2, rtol=1e-12)


def test_noisy_estimates_scatter_no_more_than_eq11(kai_sensor, kai_detector):
    ref = linear_reference()
    truth = distorted_solutions(30, seed=5)
    # 80 readings per colour and location keep most pixels in the linear regime.
    obs = simulate_paper_observation(kai_sensor, truth, kai_detector, seed=6,
                                     scale_wavelength=ref, exposures=4, pixels_per_colour=20)
    est = paper_estimate(kai_sensor, obs.adu, ref, gain=kai_detector.gain)
    err = (est.wavelength - truth[None]).to_value(u.AA)
    sig = est.sigma_wavelength.to_value(u.AA)
    good = sig < 1.0                      # linear regime, far from the search bounds
    pull = err[good] / sig[good]
    assert good.sum() > 10_000
    assert abs(pull.mean()) < 0.05
    # Eq. 10 neglects a covariance and overestimates: the pulls scatter less than 1.
    assert 0.6 < pull.std() < 1.0


def test_estimates_stay_inside_the_search_range(kai_sensor, kai_detector):
    ref = linear_reference()
    obs = simulate_paper_observation(kai_sensor, ref, kai_detector, seed=8)
    est = paper_estimate(kai_sensor, obs.adu, ref, gain=kai_detector.gain,
                         search_range=2 * u.AA)
    offset = (est.wavelength - ref[None]).to_value(u.AA)
    assert np.abs(offset).max() <= 2.0 + 1e-9
    assert np.isclose(np.abs(offset).max(), 2.0)    # some poor pixels hit the bound


def test_rv_error_by_hand():
    truth = np.array([[5000.0, 6000.0, 6500.0]]) * u.AA      # shape (1, 3)
    shift = np.array([[[0.1, -0.2, 0.05]], [[0.3, 0.1, 0.0]]])  # (K=2, 1, 3)
    sig = np.array([[[1.0, 2.0, np.inf]], [[0.5, 1.0, 4.0]]])
    est = PaperEstimate(wavelength=(truth.value[None] + shift) * u.AA,
                        sigma_wavelength=sig * u.AA, combined=truth, colors=("R", "G"))
    lam = truth.value[None]
    rv = C * shift / lam
    w = np.where(np.isfinite(sig), (lam / (C * sig)) ** 2, 0.0)
    expected = np.sum(w * rv) / np.sum(w)
    out = est.rv_error(truth)
    assert out.shape == (1,)
    assert_quantity_allclose(out, [expected] * u.m / u.s, rtol=1e-10)


def test_bad_input(kai_sensor, kai_detector):
    ref = linear_reference(100)
    obs = simulate_paper_observation(kai_sensor, ref, kai_detector, noise=False)
    with pytest.raises(ValueError, match="2 colours"):
        paper_estimate(kai_sensor, obs.adu[:2], ref)
    with pytest.raises(SensorFileError, match="search range"):
        paper_estimate(kai_sensor, obs.adu, ref, search_range=2000 * u.AA)
    with pytest.raises(TypeError, match="Quantity"):
        paper_estimate(kai_sensor, obs.adu, ref.value)
    with pytest.raises(ValueError, match="iterations"):
        paper_estimate(kai_sensor, obs.adu, ref, iterations=0)
