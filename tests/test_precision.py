"""Error budget: Eqs. 10, 11, 13, 14 and the Cramér-Rao bound, each against an
independent computation."""

import astropy.units as u
import numpy as np
import pytest
from astropy import constants as const
from astropy.tests.helper import assert_quantity_allclose
from numpy.testing import assert_allclose

from specutils_colorcal.detector import Detector
from specutils_colorcal.exceptions import SensorFileError
from specutils_colorcal.paper.budget import error_budget
from specutils_colorcal.paper.precision import (
    color_fraction_sigma,
    combined_rv_sigma,
    crlb_wavelength_sigma,
    rv_sigma,
    wavelength_sigma,
)

C = 299792458.0


# ----------------------------------------------------------------------------- Eq. 10
def test_eq10_by_hand():
    q = np.array([0.1, 0.3, 0.25])
    total = np.array([0.6, 0.9, 0.25])
    s = np.array([1e4, 1e5, 4e6])
    expected = q / (np.sqrt(s) * total) * np.sqrt(1 / q + 1 / total)
    assert_allclose(color_fraction_sigma(q, total, s), expected, rtol=1e-14)
    # 1 / sqrt(S) scaling
    assert_allclose(color_fraction_sigma(0.3, 0.9, 4e5), color_fraction_sigma(0.3, 0.9, 1e5) / 2,
                    rtol=1e-14)


def test_eq10_against_monte_carlo_of_poisson_ratio(rng):
    """F = n_c / Σ n of Poisson counts: Eq. 10 overestimates its scatter because it
    neglects the covariance of numerator and denominator; the covariance-corrected
    propagation F sqrt((1/q - 1/Q)/S) matches the Monte Carlo."""
    qe = np.array([0.30, 0.50, 0.20])
    big_q = qe.sum()
    s = 20_000.0
    draws = 400_000
    counts = rng.poisson(qe[:, None] * s, size=(3, draws)).astype(float)
    frac = counts / counts.sum(axis=0)
    mc_std = frac.std(axis=1, ddof=1)
    eq10 = color_fraction_sigma(qe, big_q, s)
    corrected = qe / big_q * np.sqrt((1 / qe - 1 / big_q) / s)
    assert np.all(mc_std < 0.9 * eq10)               # the direction of Eq. 10's error
    # The std of a sample std is std / sqrt(2 N) = 0.11 %; 1 % leaves room for the
    # second-order terms of the ratio.
    assert_allclose(mc_std, corrected, rtol=0.01)
    assert_allclose(frac.mean(axis=1), qe / big_q, rtol=1e-3)


# ----------------------------------------------------------------------------- Eq. 11/13/14
def test_eq11_by_hand():
    sig_f = np.array([0.002, 0.004, 0.001])
    slope = np.array([1e-3, -2e-3, 0.0]) / u.AA
    out = wavelength_sigma(sig_f, slope)
    assert out.unit == u.AA
    assert_allclose(out[:2].value, [2.0, 2.0], rtol=1e-14)
    assert np.isinf(out[2].value)
    # per nm -> per Å
    assert_quantity_allclose(wavelength_sigma(0.002, 1e-2 / u.nm), 2.0 * u.AA, rtol=1e-14)
    with pytest.raises(TypeError, match="Quantity"):
        wavelength_sigma(0.002, 1e-3)
    with pytest.raises(u.UnitsError, match="cannot be converted"):
        wavelength_sigma(0.002, 1e-3 / u.s)


def test_eq13_by_hand():
    out = rv_sigma([0.1, 1.0] * u.AA, [5000.0, 6000.0] * u.AA)
    assert out.unit == u.m / u.s
    assert_allclose(out.value, [C * 0.1 / 5000.0, C * 1.0 / 6000.0], rtol=1e-14)
    assert_quantity_allclose(rv_sigma(0.01 * u.nm, 500 * u.nm), C * 0.1 / 5000 * u.m / u.s,
                             rtol=1e-14)
    assert_quantity_allclose(rv_sigma(1 * u.AA, 5000 * u.AA), const.c * (1 / 5000),
                             rtol=1e-14)


def test_eq14_by_hand():
    sig = np.array([1000.0, 2000.0, 2000.0, np.inf]) * u.m / u.s
    expected = 1 / np.sqrt(1 / 1000.0**2 + 2 / 2000.0**2)
    assert_quantity_allclose(combined_rv_sigma(sig), expected * u.m / u.s, rtol=1e-14)
    assert_quantity_allclose(combined_rv_sigma([3.0] * 9 * u.km / u.s), 1000 * u.m / u.s,
                             rtol=1e-14)
    with pytest.raises(TypeError):
        combined_rv_sigma([1000.0, 2000.0])


# ----------------------------------------------------------------------------- CRLB
def _fisher_brute_force(sensor, lam0, s0, h_lam=0.02, h_rel=1e-3):
    """Expected Fisher matrix of (λ, ln S) from central finite differences of the
    Poisson log-likelihood of the colour counts.

    For Poisson counts log L(θ) = Σ n_c ln μ_c(θ) - μ_c(θ) is linear in n, so its
    expected Hessian is the Hessian with n replaced by the true means μ_c(θ0)."""
    mu0 = s0 * sensor.qe(lam0 * u.AA)

    def loglike(dlam, dlns):
        mu = s0 * np.exp(dlns) * sensor.qe((lam0 + dlam) * u.AA)
        return np.sum(mu0 * np.log(mu / mu0) - (mu - mu0))

    h = (h_lam, h_rel)
    hess = np.empty((2, 2))
    for i in range(2):
        for j in range(2):
            ei = np.eye(2)[i] * h[i]
            ej = np.eye(2)[j] * h[j]
            hess[i, j] = (loglike(*(ei + ej)) - loglike(*(ei - ej))
                          - loglike(*(-ei + ej)) + loglike(*(-ei - ej))) / (4 * h[i] * h[j])
    return -hess


@pytest.mark.parametrize("lam0", [4812.3, 5377.7, 5912.1, 6488.9])
def test_crlb_against_numerical_fisher(kai_sensor, lam0):
    s0 = 2.0e5
    fisher = _fisher_brute_force(kai_sensor, lam0, s0)
    brute = np.sqrt(np.linalg.inv(fisher)[0, 0])
    qe, dqe = kai_sensor.evaluate_angstrom(np.array([lam0]))
    analytic = crlb_wavelength_sigma(qe, dqe, s0)[0]
    assert_allclose(analytic, brute, rtol=1e-6)
    # The flux is a nuisance: the bound is above the known-flux bound 1/sqrt(I_λλ).
    assert analytic > 1 / np.sqrt(fisher[0, 0])


def test_crlb_below_eq10_and_increases_with_read_noise(kai_sensor):
    lam = np.linspace(4800.0, 6900.0, 50)
    qe, dqe = kai_sensor.evaluate_angstrom(lam)
    s = np.full(lam.size, 1e5)
    bound = crlb_wavelength_sigma(qe, dqe, s)
    noisy = crlb_wavelength_sigma(qe, dqe, s, read_variance=900.0)
    assert np.all(noisy > bound)
    # Any single colour's Eq. 10/11 error is no better than the joint bound.
    frac, dfrac = kai_sensor.color_fraction_angstrom(lam)
    eq11 = color_fraction_sigma(qe, qe.sum(axis=0), s) / np.abs(dfrac)
    assert np.all(bound <= eq11.min(axis=0))
    # 1/sqrt(S) scaling without read noise
    assert_allclose(crlb_wavelength_sigma(qe, dqe, 4 * s), bound / 2, rtol=1e-12)


# ----------------------------------------------------------------------------- budget
def _planck_photons(lam_aa, temperature_k):
    """Photon spectral radiance ∝ λ^-4 / (exp(hc/λkT) - 1), written out by hand."""
    hc_over_k = (const.h * const.c / const.k_B).to_value(u.AA * u.K)
    return lam_aa**-4 / np.expm1(hc_over_k / (lam_aa * temperature_k))


def test_error_budget_end_to_end_by_hand(kai_sensor, kai_detector):
    budget = error_budget(kai_sensor, kai_detector)
    lam = np.linspace(4700.0, 7000.0, 4008)
    qe = np.array([kai_sensor.qe(lam * u.AA, c) for c in kai_sensor.colors])
    raw = _planck_photons(lam, 6000.0)
    photons = raw * 0.9 * 60000.0 / np.max(qe * raw)
    assert_allclose(budget.photons, photons, rtol=1e-9)
    assert_allclose(np.max(qe * budget.photons), 54000.0, rtol=1e-12)
    total = qe.sum(axis=0)
    sig_f = qe / (np.sqrt(photons) * total) * np.sqrt(1 / qe + 1 / total)
    assert_allclose(budget.sigma_fraction, sig_f, rtol=1e-9)
    h = 1e-3
    frac_p = np.array([kai_sensor.color_fraction((lam + h) * u.AA, c) for c in "RGB"])
    frac_m = np.array([kai_sensor.color_fraction((lam - h) * u.AA, c) for c in "RGB"])
    slope = (frac_p - frac_m) / (2 * h)
    sig_rv = C * (sig_f / np.abs(slope)) / lam
    expected = 1 / np.sqrt(np.sum(1 / sig_rv**2))
    assert_quantity_allclose(budget.rv_predicted, expected * u.m / u.s, rtol=1e-4)
    assert budget.colors == ("R", "G", "B")
    assert budget.sigma_wavelength.shape == (3, 4008)
    # The exact bound is below Eq. 14 (Eq. 10 overestimates), and not absurdly so.
    assert 0.5 < budget.ratio_crlb_to_predicted < 1.0
    assert 500 * u.m / u.s < budget.rv_predicted < 3000 * u.m / u.s


def test_error_budget_scales_with_readings(kai_sensor, kai_detector):
    one = error_budget(kai_sensor, kai_detector)
    many = error_budget(kai_sensor, kai_detector, exposures=4, pixels_per_colour=20)
    assert_allclose(many.photons, 80 * one.photons, rtol=1e-12)
    assert_quantity_allclose(many.rv_predicted, one.rv_predicted / np.sqrt(80), rtol=1e-12)
    assert many.rv_crlb < one.rv_crlb / np.sqrt(80) * 1.05


def test_error_budget_rejects_bad_input(kai_sensor):
    with pytest.raises(ValueError, match="exposures"):
        error_budget(kai_sensor, exposures=0)
    with pytest.raises(TypeError, match="pixels_per_colour"):
        error_budget(kai_sensor, pixels_per_colour=2.5)
    with pytest.raises(SensorFileError, match="covers"):
        error_budget(kai_sensor, start=2000 * u.AA)
    with pytest.raises(TypeError, match="Quantity"):
        error_budget(kai_sensor, start=4700.0)
    assert error_budget("kai11002-like", Detector()).rv_predicted == \
        error_budget(kai_sensor).rv_predicted
