"""The instrument planner: its bounds are the calibrator's own, agree with an independent
computation in the paper's one-pixel configuration and with simulated calibrations; the
usable sub-ranges and stationary points of measured cameras; degenerate ranges."""

import astropy.units as u
import numpy as np
import pytest
from numpy.testing import assert_allclose

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.detector import Detector
from specutils_colorcal.exceptions import CalibrationError, ColorCalWarning, SensorFileError
from specutils_colorcal.fit.models import design_matrix, model_wavelengths
from specutils_colorcal.planner import (make_setup, predict_precision, rank_sensors,
                                        stationary_points)
from specutils_colorcal.planner.rank import signal_sweep
from specutils_colorcal.paper.precision import crlb_wavelength_sigma
from specutils_colorcal.fit.zero_point import velocity_zero_point, zero_point_sigma
from specutils_colorcal.sequential import FilterSet, sequential_cramer_rao_bound
from specutils_colorcal.simulate import (distorted_solutions, linear_reference,
                                         simulate_bayer_frame, simulate_sequential_frames)
from specutils_colorcal.fit import FitOptions

DET = Detector(well_depth=60000.0, read_noise=30.0, bits=14)


@pytest.fixture(scope="module")
def sony():
    return SensorResponse.builtin("sony-ilce-7m3")


@pytest.mark.parametrize("flux", ["per-position", "smooth"])
def test_bayer_bound_is_the_calibrators_bound_on_a_simulated_frame(sony, flux):
    n = 600
    truth = linear_reference(n, 5000 * u.AA, 6200 * u.AA)
    sim = simulate_bayer_frame(sony, truth, DET, n_rows=24, temperature=3200 * u.K,
                               noise=False)
    cal = ColorFractionCalibrator(sony, [5000, 6200] * u.AA, fit=FitOptions(flux=flux))
    own = cal.cramer_rao_bound(sim.ccd, truth, rows=sim.trace_rows)
    p = predict_precision(sony, [5000, 6200] * u.AA, lamp=3200 * u.K, detector=DET,
                          profile=sim.profile[sim.trace_rows], n_pixels=n, flux=flux)
    assert_allclose(p.zero_point(flux).value, own["rv_zero_point"].value, rtol=2e-3)
    assert_allclose(p.wavelength_sigma(flux).value, own["wavelength"].value, rtol=2e-3)


def test_paper_one_pixel_configuration_against_an_independent_bound(kai_sensor):
    # Stacked colours, one pixel each per location: the bound of each location is the
    # closed form of precision.crlb_wavelength_sigma, and a cubic λ(x) sums them.
    n = 1000
    p = predict_precision(kai_sensor, [4700, 7000] * u.AA, lamp=6000 * u.K, detector=DET,
                          geometry="stacked", rows=1, n_pixels=n)
    lam = linear_reference(n).value
    qe, dqe = kai_sensor.evaluate_angstrom(lam)
    raw = p.setup.photons(kai_sensor)  # the paper's scaling: brightest pixel at 90 %
    assert_allclose(np.nanmax(qe * raw), 0.9 * 60000, rtol=1e-12)
    local = crlb_wavelength_sigma(qe, dqe, raw, read_variance=DET.read_noise**2
                                  + DET.gain**2 / 12)
    assert_allclose(p.local_sigma.value, local, rtol=1e-8)
    truth = p.setup.truth()
    x = np.arange(n, dtype=float)
    B = design_matrix(truth, x)
    info = (B * (1 / local**2)[:, None]).T @ B
    expected = zero_point_sigma(B, model_wavelengths(truth, x), np.linalg.inv(info))
    assert_allclose(p.zero_point().value, expected.value, rtol=1e-6)
    assert list(p.bounds) == ["per-position"]  # the calibrator has no stacked smooth fit
    assert p.paper_sigma.shape == (3, n)


def test_sequential_bound_with_drift_is_the_calibrators():
    filters = FilterSet.broadband()
    n = 500
    truth = linear_reference(n)
    sim = simulate_sequential_frames(filters, truth, DET, n_rows=8, noise=False,
                                     temperature=3200 * u.K)
    cal = ColorFractionCalibrator(filters, [4700, 7000] * u.AA)
    for fit_drift in (True, False):
        own = sequential_cramer_rao_bound(cal, sim.observation(), truth,
                                          rows=sim.trace_rows, fit_drift=fit_drift)
        p = predict_precision(filters, [4700, 7000] * u.AA, detector=DET, n_pixels=n,
                              geometry="sequential", profile=sim.profile[sim.trace_rows],
                              fit=FitOptions(fit_drift=fit_drift))
        assert_allclose(p.zero_point().value, own["rv_zero_point"].value, rtol=2e-3)
    drift = p.bounds["per-position"].drift_sigma
    assert drift is None  # drift known: no drift parameters
    fitted = predict_precision(filters, [4700, 7000] * u.AA, detector=DET, n_pixels=n,
                               geometry="sequential", profile=sim.profile[sim.trace_rows])
    own = sequential_cramer_rao_bound(cal, sim.observation(), truth, rows=sim.trace_rows)
    assert_allclose(fitted.bounds["per-position"].drift_sigma[1:],
                    [own["drift_sigma"][k] for k in "GRI"], rtol=5e-3)


def test_small_monte_carlo_agrees_with_the_prediction(sony):
    """A small version of benchmarks/planner.py: 12 frames, whitened parameter errors."""
    n, n_frames = 1000, 12
    rng = np.random.default_rng(5)
    truths = distorted_solutions(n_frames, n, rng=rng)
    first = simulate_bayer_frame(sony, truths[0], DET, n_rows=32, noise=False)
    rows = first.trace_rows
    p = predict_precision(sony, [4700, 7000] * u.AA, lamp=6000 * u.K, detector=DET,
                          profile=first.profile[rows], n_pixels=n, flux="per-position")
    bound = p.bounds["per-position"]
    B = design_matrix(p.setup.truth(), np.arange(n, dtype=float))
    inv = np.linalg.inv(bound.covariance)
    cal = ColorFractionCalibrator(sony, [4700, 7000] * u.AA)
    zp, white = [], []
    for truth in truths:
        sol = cal.fit(simulate_bayer_frame(sony, truth, DET, n_rows=32, rng=rng).ccd, rows=rows)
        theta = np.linalg.lstsq(B, (sol.wavelength() - truth).to_value(u.AA), rcond=None)[0]
        white.append(theta @ inv @ theta)
        zp.append(velocity_zero_point(sol.wavelength(), truth).value)
    whitened = np.sqrt(np.mean(white) / B.shape[1])
    ratio = np.std(zp, ddof=1) / bound.zero_point
    # 95 % ranges for an estimator at its bound: whitened 0.80-1.19 (48 numbers),
    # std/bound 0.59-1.41 (12 frames).
    assert 0.8 < whitened < 1.19, whitened
    assert 0.59 < ratio < 1.41, ratio


def test_canon_red_leak_is_reported_unusable_with_its_stationary_points():
    p = predict_precision("canon-eos-5d-mark-iii", [4700, 7000] * u.AA, detector=DET)
    assert p.geometry == "bayer" and np.isfinite(p.zero_point().value)
    usable = [r.value for r in p.usable]
    assert usable[0][0] == 4700 and 6200 < usable[0][1] < 6250
    bad = [(r.value, pts) for r, pts in p.unusable if r.value[0] < 6500 < r.value[1]]
    assert len(bad) == 1
    (lo, hi), points = bad[0]
    assert lo < 6400 and hi > 6700
    named = {(pt.color, pt.kind) for pt in points}
    assert ("R", "maximum") in named and ("G", "minimum") in named
    assert all(lo - 5 <= pt.wavelength <= hi + 5 for pt in points)
    assert 0.6 < p.usable_fraction < 0.8


def test_a_range_without_information_is_reported_not_raised(kai_sensor):
    # The Canon's table is constant from 730 nm on: every colour fraction is flat there.
    canon = SensorResponse.builtin("canon-eos-5d-mark-iii")
    p = predict_precision(canon, [7350, 7750] * u.AA, detector=DET, n_pixels=400)
    assert np.isinf(p.zero_point().value) and p.wavelength_sigma() is None
    assert p.usable == [] and p.usable_fraction == 0.0
    assert any("would refuse this range" in note for note in p.notes)
    assert any("no part of the range" in note for note in p.notes)
    flat = [pt for pt in p.stationary if pt.kind == "flat"]
    assert {pt.color for pt in flat} == {"R", "G", "B"}
    assert p.to_dict()["zero_point_per_position_m_s"] == float("inf")
    sim = simulate_bayer_frame(canon, linear_reference(400, 7350 * u.AA, 7750 * u.AA), DET,
                               n_rows=16, seed=1)
    # (7700 Angstrom passes twice the table's blue limit, 3800: the second order is named)
    with pytest.raises(CalibrationError, match="no information"), \
            pytest.warns(ColorCalWarning, match="second order"):  # what the planner foretold
        ColorFractionCalibrator(canon, [7400, 7700] * u.AA,
                                fit=FitOptions(search_range=20 * u.AA)).fit(sim.ccd)


def test_stationary_points_are_where_the_slope_changes_sign(kai_sensor):
    points = stationary_points(kai_sensor, 4700, 7000)
    assert [(p.color, p.kind) for p in points if 5300 < p.wavelength < 6100] == [
        ("G", "maximum"), ("B", "minimum")]
    for p in points:
        if p.kind != "flat":
            slope = kai_sensor.color_fraction_derivative([p.wavelength - 2, p.wavelength + 2]
                                                         * u.AA, p.color).value
            assert slope[0] * slope[1] < 0
            assert (slope[0] > 0) == (p.kind == "maximum")


def test_signal_and_exposures_scale_the_bound(kai_sensor):
    quiet = Detector(well_depth=60000.0, read_noise=0.0, bits=14)
    one = predict_precision(kai_sensor, [4700, 7000] * u.AA, detector=quiet, n_pixels=500,
                            flux="per-position")
    four = predict_precision(kai_sensor, [4700, 7000] * u.AA, detector=quiet, n_pixels=500,
                             exposures=4, flux="per-position")
    assert_allclose(four.zero_point().value, one.zero_point().value / 2, rtol=5e-3)
    deep = predict_precision(kai_sensor, [4700, 7000] * u.AA, n_pixels=500,
                             detector=Detector(well_depth=240000.0, read_noise=0.0, bits=14),
                             flux="per-position")
    assert_allclose(deep.zero_point().value, one.zero_point().value / 2, rtol=5e-3)
    by_dispersion = predict_precision(kai_sensor, [4700, 7000] * u.AA, detector=quiet,
                                      dispersion=2300 / 499 * u.AA, flux="per-position")
    assert by_dispersion.setup.n_pixels == 500
    pitch = make_setup([4700, 7000] * u.AA,
                       dispersion=9 * u.um * (2300 / 4007 / 0.009 * u.AA / u.mm))
    assert pitch.n_pixels == 4008
    sweep = signal_sweep(["kai11002-like"], [4700, 7000] * u.AA, wells=[1e4, 1e5, 1e6],
                         n_pixels=500, detector=quiet)
    values = sweep["bounds"]["kai11002-like"]
    assert_allclose(values[:-1] / values[1:], np.sqrt(10), rtol=5e-3)


def test_rank_orders_by_bound_and_explains_the_sensors_it_cannot_use():
    names = ["sony-ilce-7m3", "sigma-sd-merrill", "kai11002-like"]
    rows = rank_sensors([4700, 7000] * u.AA, names=names, n_pixels=500)
    assert [r.name for r in rows] == ["kai11002-like", "sony-ilce-7m3", "sigma-sd-merrill"]
    assert rows[0].zero_point["per-position"] < rows[1].zero_point["per-position"]
    assert np.isnan(rows[2].zero_point["per-position"]) and "covers 4000-6800" in rows[2].note
    with pytest.raises(SensorFileError, match="neither a built-in"):
        rank_sensors([4700, 7000] * u.AA, names=["sony-ilce-7m9"])


def test_foveon_is_stacked_by_default():
    p = predict_precision("sigma-sd-merrill", [4700, 6500] * u.AA, n_pixels=500)
    assert p.geometry == "stacked"


def test_bad_arguments():
    with pytest.raises(TypeError, match="Quantity"):
        predict_precision("kai11002-like", [4700, 7000])
    with pytest.raises(u.UnitsError, match="s.*Angstrom"):
        predict_precision("kai11002-like", [4700, 7000] * u.s)
    with pytest.raises(TypeError, match="well_depth must be a real number"):
        predict_precision("kai11002-like", [4700, 7000] * u.AA,
                          detector=Detector(well_depth="60000"))
    with pytest.raises(TypeError, match="predict_precision.*'wel'"):
        predict_precision("kai11002-like", [4700, 7000] * u.AA, wel=60000)
    with pytest.raises(ValueError, match="two different positive"):
        make_setup([4700, 4700] * u.AA)
    with pytest.raises(ValueError, match="geometry"):
        make_setup([4700, 7000] * u.AA, geometry="mosaic")
    with pytest.raises(TypeError, match="n_pixels or dispersion"):
        make_setup([4700, 7000] * u.AA, n_pixels=100, dispersion=1 * u.AA)
    with pytest.raises(SensorFileError, match="covers 3500-10000"):
        predict_precision("kai11002-like", [3000, 7000] * u.AA)
    with pytest.raises(ValueError, match="threshold"):
        predict_precision("kai11002-like", [4700, 7000] * u.AA, threshold=2.0)


def test_the_old_set_up_keywords_warn_and_give_the_same_prediction(kai_sensor):
    """The 0.1 keywords of the set-up (the detector's well and read noise, the pixel pitch,
    the fit's degree, model, row balance, knot spacing, drift) name their new spelling and
    predict what the new spelling does."""
    old_keywords = dict(well=30000 * u.electron, read_noise=10 * u.electron,
                        pixel_pitch=9 * u.um, linear_dispersion=100 * u.AA / u.mm,
                        degree=2, model="legendre", row_balance="fit", flux_knot_spacing=24.0)
    with pytest.warns(DeprecationWarning) as caught:
        old = predict_precision(kai_sensor, [4700, 7000] * u.AA, rows=4, **old_keywords)
    assert {str(w.message).split("(")[1].split("=")[0] for w in caught} == set(old_keywords)
    assert all("predict_precision(" in str(w.message) for w in caught)
    new = predict_precision(
        kai_sensor, [4700, 7000] * u.AA, rows=4,
        detector=Detector(well_depth=30000.0, read_noise=10.0, bits=14),
        dispersion=9e-3 * 100.0 * u.AA,
        fit=FitOptions(degree=2, model="legendre", row_balance="fit", flux_knot_spacing=24.0))
    assert new.setup.n_pixels == old.setup.n_pixels
    for flux in ("per-position", "smooth"):
        assert new.zero_point(flux) == old.zero_point(flux)
    with pytest.warns(DeprecationWarning, match=r"make_setup\(fit_drift=...\)"):
        assert make_setup([4700, 7000] * u.AA, fit_drift=False).fit.fit_drift is False
