"""The smooth-flux forward model: exact on noise-free data, at its bound, and its limits."""

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal import ColorFractionCalibrator
from specutils_colorcal.calibrate.calibrator import velocity_zero_point
from specutils_colorcal.exceptions import ColorCalWarning
from specutils_colorcal.simulate import simulate_bayer_frame
from specutils_colorcal.fit.smooth_flux import flux_basis
from specutils_colorcal.fit import FitOptions


def test_flux_basis_partition_of_unity():
    S = flux_basis(np.arange(1000.0), 16)
    np.testing.assert_allclose(np.asarray(S.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    assert S.shape[1] == 1000 // 16 - 1 + 4
    with pytest.raises(ValueError, match="knot_spacing"):
        flux_basis(np.arange(10.0), 0)


def test_noiseless_frame_recovers_truth(kai_sensor, kai_detector, small_truth, reference):
    sim = simulate_bayer_frame(kai_sensor, small_truth, kai_detector, n_rows=16, noise=False)
    cal = ColorFractionCalibrator(kai_sensor, reference, detector=kai_detector,
                                  fit=FitOptions(flux="smooth"))
    sol = cal.fit(sim.ccd)
    np.testing.assert_allclose(sol.wavelength().value, small_truth.value, atol=1e-5)
    assert sol.quality["flux"] == "smooth"
    bound = cal.cramer_rao_bound(sim.ccd, small_truth)
    assert sol.rv_precision.value == pytest.approx(bound["rv_zero_point"].value, rel=2e-3)


def test_smooth_flux_is_more_precise_on_a_continuum(kai_sensor, small_frame, small_truth,
                                                    reference):
    per = ColorFractionCalibrator(kai_sensor, reference).fit(small_frame.ccd,
                                                             rows=small_frame.trace_rows)
    smooth = ColorFractionCalibrator(kai_sensor, reference, fit=FitOptions(flux="smooth")).fit(
        small_frame.ccd, rows=small_frame.trace_rows)
    ratio = float(smooth.rv_precision / per.rv_precision)
    assert 0.55 < ratio < 0.85
    err = (smooth.wavelength() - small_truth).value
    assert np.max(np.abs(err) / smooth.wavelength_uncertainty().value) < 5
    assert 0.8 < smooth.quality["reduced_chi2"] < 1.25


def test_structure_narrower_than_the_knots_biases_only_the_smooth_model(
        kai_sensor, kai_detector, small_truth, reference):
    def lamp(lam):
        # A 6000 K-like continuum with narrow absorption lines (a sky or solar spectrum)
        lam = lam.to_value(u.AA)
        lines = np.zeros_like(lam)
        for centre in np.arange(4800, 6900, 97.0):
            lines += 0.6 * np.exp(-0.5 * ((lam - centre) / 3.0) ** 2)
        return (lam / 5500.0) ** -4 * (1.0 - np.clip(lines, 0, 0.9))

    sim = simulate_bayer_frame(kai_sensor, small_truth, kai_detector, n_rows=16, noise=False,
                               lamp_spectrum=lamp)
    per = ColorFractionCalibrator(kai_sensor, reference, detector=kai_detector).fit(sim.ccd)
    np.testing.assert_allclose(per.wavelength().value, small_truth.value, atol=1e-5)
    smooth = ColorFractionCalibrator(kai_sensor, reference, detector=kai_detector,
                                     fit=FitOptions(flux="smooth"))
    # The narrow lines are read as colour: the solution is biased and the misfit says so.
    with pytest.warns(ColorCalWarning, match="fits the data poorly"):
        sol = smooth.fit(sim.ccd)
    assert sol.quality["reduced_chi2"] > 20
    assert abs(velocity_zero_point(sol.wavelength(), small_truth)) > 100 * u.m / u.s
    assert abs(velocity_zero_point(per.wavelength(), small_truth)) < 1 * u.m / u.s


def test_bad_flux_option(kai_sensor, reference):
    with pytest.raises(ValueError, match="flux must be one of"):
        ColorFractionCalibrator(kai_sensor, reference, fit=FitOptions(flux="spline"))


@pytest.mark.parametrize("decreasing", [False, True])
@pytest.mark.parametrize("axis", [1, 0])
def test_both_axes_and_directions_with_the_row_balance(kai_sensor, kai_detector, small_truth,
                                                       decreasing, axis):
    # 12 rows give a profile narrower than 2 pixels RMS, so the row balance is fitted too;
    # at the minimum the fit must stop even while damped steps still shave chi-square.
    truth = small_truth[::-1] if decreasing else small_truth
    reference = [7000, 4700] * u.AA if decreasing else [4700, 7000] * u.AA
    sim = simulate_bayer_frame(kai_sensor, truth, kai_detector, n_rows=12, noise=False,
                               dispersion_axis=axis)
    cal = ColorFractionCalibrator(kai_sensor, reference, detector=kai_detector,
                                  fit=FitOptions(flux="smooth"))
    sol = cal.fit(sim.ccd, dispersion_axis=axis)
    np.testing.assert_allclose(sol.wavelength().value, truth.value, atol=1e-5)
    assert sol.quality["iterations"] < 20


def test_qa_residuals_are_standard_normal(kai_sensor, small_frame, reference):
    for flux in ("per-position", "smooth"):
        sol = ColorFractionCalibrator(kai_sensor, reference, fit=FitOptions(flux=flux)).fit(
            small_frame.ccd, rows=small_frame.trace_rows)
        res = np.asarray(sol.samples["normalized_residual"])
        assert abs(np.mean(res)) < 0.1
        assert 0.85 < np.std(res) < 1.15
        assert np.mean(np.abs(res) < 0.5) > 0.3  # not pushed away from zero
