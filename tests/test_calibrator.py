"""ColorFractionCalibrator: accuracy, invariances and every refusal."""

import astropy.units as u
import numpy as np
import pytest
from astropy.nddata import CCDData

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.bayer import PATTERNS
from specutils_colorcal.calibrate.calibrator import velocity_zero_point
from specutils_colorcal.exceptions import (CalibrationError, ColorCalWarning,
                                           ConvergenceError, SensorFileError)
from specutils_colorcal.extract import extract_colors
from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame
from specutils_colorcal.fit import FitOptions


def noiseless(sensor, truth, detector, **kw):
    return simulate_bayer_frame(sensor, truth, detector, noise=False, **kw)


@pytest.mark.parametrize("pattern", PATTERNS)
def test_noiseless_frame_recovers_truth_for_every_pattern(kai_sensor, kai_detector, small_truth,
                                                          reference, pattern):
    sim = noiseless(kai_sensor, small_truth, kai_detector, pattern=pattern, n_rows=16)
    sol = ColorFractionCalibrator(kai_sensor, reference, detector=kai_detector).fit(sim.ccd)
    np.testing.assert_allclose(sol.wavelength().value, small_truth.value, atol=1e-6)


def test_dispersion_axis_0_and_decreasing_wavelength(kai_sensor, kai_detector, small_truth):
    truth = small_truth[::-1]
    sim = noiseless(kai_sensor, truth, kai_detector, dispersion_axis=0, n_rows=12)
    cal = ColorFractionCalibrator(kai_sensor, [7000, 4700] * u.AA, detector=kai_detector)
    sol = cal.fit(sim.ccd, dispersion_axis=0)
    np.testing.assert_allclose(sol.wavelength().value, truth.value, atol=1e-6)


def test_converges_from_several_angstrom_away(kai_sensor, kai_detector):
    truth = distorted_solutions(1, 1000, max_shift=6 * u.AA, seed=4)[0] + 3 * u.AA
    sim = noiseless(kai_sensor, truth, kai_detector, n_rows=16)
    sol = ColorFractionCalibrator(kai_sensor, [4700, 7000] * u.AA,
                                  detector=kai_detector).fit(sim.ccd)
    np.testing.assert_allclose(sol.wavelength().value, truth.value, atol=1e-6)


def test_noisy_frame_is_consistent_with_its_own_uncertainty(kai_sensor, small_frame,
                                                            small_truth, reference):
    sol = ColorFractionCalibrator(kai_sensor, reference).fit(small_frame.ccd,
                                                             rows=small_frame.trace_rows)
    err = (sol.wavelength() - small_truth).value
    sigma = sol.wavelength_uncertainty().value
    assert np.max(np.abs(err) / sigma) < 5
    assert 0.8 < sol.quality["reduced_chi2"] < 1.2
    zp = velocity_zero_point(sol.wavelength(), small_truth)
    assert abs(zp) < 5 * sol.rv_precision


def test_paper_method_is_biased_on_a_real_mosaic(kai_sensor, kai_detector, small_truth,
                                                 reference):
    sim = noiseless(kai_sensor, small_truth, kai_detector, n_rows=16)
    sol = ColorFractionCalibrator(kai_sensor, reference, detector=kai_detector,
                                  fit=FitOptions(method="paper")).fit(sim.ccd)
    err = np.abs((sol.wavelength() - small_truth).value)
    assert err.max() > 0.01  # the 2x2-cell simplification costs more than 0.01 Å
    assert sol.quality["method"] == "paper"


def _green_off_by(sensor, factor):
    """The sensor file of a lab whose green is ``factor`` too high (a file that does not
    match the camera)."""
    scale = {c: factor if c == "G" else 1.0 for c in sensor.colors}
    return SensorResponse(sensor.wavelength,
                          {c: sensor.qe_table(c) * scale[c] for c in sensor.colors})


def test_paper_method_checks_its_chi_square(kai_sensor, reference):
    # A bright frame with a steep dispersion (2.3 Å/pixel): the paper's one wavelength
    # per 2x2 cell leaves a residual of its own (uncorrected, the cells' chi-square is
    # ~1.3 here, above the limit); the check removes it, so the clean frame does not
    # warn (filterwarnings=error) and scatters about 1 ...
    truth = distorted_solutions(1, 1000, seed=1003, crossover_width=500)[0]
    sim = simulate_bayer_frame(kai_sensor, truth, n_rows=64, seed=5003)
    sol = ColorFractionCalibrator(kai_sensor, reference,
                                  fit=FitOptions(method="paper")).fit(sim.ccd)
    quality = sol.quality
    assert quality["dof"] == 2 * 500 - 4 and "iterations" not in quality
    assert abs(quality["reduced_chi2"] - 1) < 4 * np.sqrt(2 / quality["dof"])
    assert quality["misfit"] == pytest.approx(np.sqrt(quality["reduced_chi2"]))
    # ... while a sensor file whose green is 5 % off warns, as the forward fit does
    bad = ColorFractionCalibrator(_green_off_by(kai_sensor, 1.05), reference,
                                  fit=FitOptions(method="paper"))
    with pytest.warns(ColorCalWarning, match=r"paper method's cell model .* fits the data "
                                             r"poorly .* above 1.22 for 996 degrees"):
        poor = bad.fit(sim.ccd)
    assert poor.quality["reduced_chi2"] > 3
    with pytest.warns(ColorCalWarning, match="colour-fraction model fits the data poorly"):
        ColorFractionCalibrator(_green_off_by(kai_sensor, 1.05), reference).fit(sim.ccd)


def test_flux_scale_and_gain_do_not_change_the_solution(kai_sensor, kai_detector,
                                                        small_truth, reference):
    cal = ColorFractionCalibrator(kai_sensor, reference, detector=kai_detector)
    bright = simulate_bayer_frame(kai_sensor, small_truth, kai_detector, n_rows=32, seed=5)
    faint = simulate_bayer_frame(kai_sensor, small_truth, kai_detector, n_rows=32, seed=6,
                                 fill_fraction=0.3)
    a = cal.fit(bright.ccd, rows=bright.trace_rows)
    b = cal.fit(faint.ccd, rows=faint.trace_rows)
    diff = velocity_zero_point(a.wavelength(), b.wavelength())
    combined = np.hypot(a.rv_precision, b.rv_precision)
    assert abs(diff) < 4 * combined
    assert b.rv_precision > a.rv_precision  # fainter is less precise ...
    ratio = float(b.rv_precision / a.rv_precision)
    assert 1.4 < ratio < 2.2  # ... by about sqrt(0.9 / 0.3) = 1.73
    # The same electrons in ADU of half the gain (the noise model from GAIN, RDNOISE and
    # SATURATE in the header): the same solution and precision, which a fit reading ADU
    # as electrons, or ignoring GAIN, would not give (its precision moves by sqrt(2)).
    from_header = ColorFractionCalibrator(kai_sensor, reference)
    meta = dict(bright.ccd.meta)
    finer = CCDData(2.0 * bright.ccd.data, unit="adu",
                    meta={**meta, "GAIN": meta["GAIN"] / 2, "SATURATE": 2 * meta["SATURATE"]})
    c = from_header.fit(bright.ccd, rows=bright.trace_rows)
    d = from_header.fit(finer, rows=bright.trace_rows)
    np.testing.assert_allclose(c.wavelength().value, a.wavelength().value, atol=1e-9)
    np.testing.assert_allclose(d.wavelength().value, c.wavelength().value, atol=1e-6)
    # up to the quantisation noise (1/12 ADU², a finer ADU at half the gain): 1.4e-4
    assert d.rv_precision.value == pytest.approx(c.rv_precision.value, rel=1e-3)
    assert d.quality["reduced_chi2"] == pytest.approx(c.quality["reduced_chi2"], rel=1e-3)


def test_mirrored_frame_gives_mirrored_solution(kai_sensor, small_frame, reference):
    from specutils_colorcal.bayer import pattern_after_flip

    ccd = small_frame.ccd
    mirrored = CCDData(ccd.data[:, ::-1].copy(), unit=ccd.unit, meta=dict(ccd.meta))
    mirrored.meta["BAYERPAT"] = pattern_after_flip(ccd.meta["BAYERPAT"], 1, ccd.shape[1])
    a = ColorFractionCalibrator(kai_sensor, reference).fit(ccd, rows=small_frame.trace_rows)
    b = ColorFractionCalibrator(kai_sensor, reference[::-1]).fit(mirrored,
                                                                 rows=small_frame.trace_rows)
    np.testing.assert_allclose(b.wavelength().value, a.wavelength().value[::-1], atol=1e-5)
    np.testing.assert_allclose(b.wavelength_uncertainty().value,
                               a.wavelength_uncertainty().value[::-1], rtol=1e-4)


def test_every_pattern_gives_the_same_answer_on_the_same_scene(kai_sensor, kai_detector,
                                                               small_truth, reference):
    zps = []
    for i, pattern in enumerate(PATTERNS):
        sim = simulate_bayer_frame(kai_sensor, small_truth, kai_detector, pattern=pattern,
                                   n_rows=32, seed=40 + i)
        sol = ColorFractionCalibrator(kai_sensor, reference).fit(sim.ccd, rows=sim.trace_rows)
        zps.append(velocity_zero_point(sol.wavelength(), small_truth).value)
        sigma = sol.rv_precision.value
    assert np.ptp(zps) < 6 * sigma


def test_narrow_trace_needs_the_row_balance(kai_sensor, kai_detector, small_truth, reference):
    sim = noiseless(kai_sensor, small_truth, kai_detector, n_rows=8, trace_sigma=0.6,
                    trace_center=3.0)
    auto = ColorFractionCalibrator(kai_sensor, reference, detector=kai_detector).fit(sim.ccd)
    np.testing.assert_allclose(auto.wavelength().value, small_truth.value, atol=1e-5)
    assert auto.quality["row_balance"] != pytest.approx(1.0, abs=1e-3)
    fixed = ColorFractionCalibrator(kai_sensor, reference, detector=kai_detector,
                                    fit=FitOptions(row_balance="fixed"))
    # Ignoring the unequal sampling of the two colour rows drives the fit far away.
    with pytest.raises(ConvergenceError, match="edge of the search range"):
        fixed.fit(sim.ccd)


def test_masked_pixels_are_excluded_without_bias(kai_sensor, kai_detector, small_truth,
                                                 reference, rng):
    sim = noiseless(kai_sensor, small_truth, kai_detector, n_rows=24)
    mask = rng.random(sim.ccd.shape) < 0.03
    ccd = CCDData(sim.ccd.data, unit="adu", mask=mask, meta=sim.ccd.meta)
    sol = ColorFractionCalibrator(kai_sensor, reference, detector=kai_detector).fit(ccd)
    assert sol.quality["masked_fraction"] == pytest.approx(mask.mean(), rel=1e-9)
    np.testing.assert_allclose(sol.wavelength().value, small_truth.value, atol=2e-3)


def test_specreduce_trace_window_equals_rows(kai_sensor, kai_detector, small_frame, reference):
    from specreduce.tracing import FlatTrace

    ccd = small_frame.ccd
    trace = FlatTrace(ccd, (ccd.shape[0] - 1) / 2)
    centre = int(np.rint((ccd.shape[0] - 1) / 2))
    a = extract_colors(ccd, trace=trace, trace_width=20)
    b = extract_colors(ccd, rows=slice(centre - 10, centre + 11))
    np.testing.assert_array_equal(a.counts, b.counts)  # the same pixels
    np.testing.assert_array_equal(a.n_pixels, b.n_pixels)
    # the profile's centre is given by the trace and measured in the rows window: the
    # solutions agree to a small fraction of their uncertainty
    cal = ColorFractionCalibrator(kai_sensor, reference, detector=kai_detector)
    sa, sb = cal.fit(a), cal.fit(b)
    diff = np.abs(sa.wavelength().value - sb.wavelength().value)
    assert np.max(diff / sa.wavelength_uncertainty().value) < 0.1


def test_fit_matches_its_cramer_rao_bound(kai_sensor, kai_detector, small_truth, reference):
    sim = noiseless(kai_sensor, small_truth, kai_detector, n_rows=32)
    cal = ColorFractionCalibrator(kai_sensor, reference, detector=kai_detector)
    bound = cal.cramer_rao_bound(sim.ccd, small_truth)
    sol = cal.fit(sim.ccd)
    assert sol.rv_precision.value == pytest.approx(bound["rv_zero_point"].value, rel=1e-3)
    np.testing.assert_allclose(sol.wavelength_uncertainty().value, bound["wavelength"].value,
                               rtol=1e-3)


def test_spline_model_fits_a_high_order_distortion(kai_sensor, kai_detector, reference):
    x = np.arange(1000.0)
    truth = (np.linspace(4700, 7000, 1000) + 0.8 * np.sin(x / 60.0)) * u.AA
    sim = noiseless(kai_sensor, truth, kai_detector, n_rows=16)
    cal = ColorFractionCalibrator(kai_sensor, reference, detector=kai_detector,
                                  fit=FitOptions(model="spline", n_knots=40))
    sol = cal.fit(sim.ccd)
    assert np.max(np.abs((sol.wavelength() - truth).value)) < 0.02


# ---------------------------------------------------------------------- refusals
def test_reference_outside_sensor_range(kai_sensor, small_frame):
    cal = ColorFractionCalibrator(kai_sensor, [9000, 12000] * u.AA)
    with pytest.raises(SensorFileError, match="covers .* but the reference"):
        cal.fit(small_frame.ccd)


def test_sensor_without_wavelength_information(small_frame, reference):
    lam = np.linspace(3000, 11000, 50) * u.AA
    flat = SensorResponse(lam, {"R": np.full(50, 0.2), "G": np.full(50, 0.4),
                                "B": np.full(50, 0.1)}, name="flat")
    # (a table from 3000 Angstrom: the reference's red end passes twice its blue limit)
    with pytest.raises(CalibrationError, match="no information"), \
            pytest.warns(ColorCalWarning, match="second order"):
        ColorFractionCalibrator(flat, reference).fit(small_frame.ccd,
                                                     rows=small_frame.trace_rows)


def test_frame_too_faint_reports_snr(kai_sensor, kai_detector, small_truth, reference):
    sim = simulate_bayer_frame(kai_sensor, small_truth, kai_detector, n_rows=8,
                               fill_fraction=2e-5, seed=3)
    with pytest.raises(CalibrationError, match=r"too faint.*SNR per position [0-9.]+"):
        ColorFractionCalibrator(kai_sensor, reference).fit(sim.ccd)


@pytest.mark.parametrize("value", [np.nan, 1e9])
def test_trace_saturated_or_nan_throughout(kai_sensor, small_frame, reference, value):
    ccd = small_frame.ccd
    bad = CCDData(np.full(ccd.shape, value), unit="adu", meta=ccd.meta)
    with pytest.raises(CalibrationError, match="no position .* usable"):
        ColorFractionCalibrator(kai_sensor, reference).fit(bad)


def test_fit_that_cannot_converge(kai_sensor, kai_detector, small_truth):
    sim = noiseless(kai_sensor, small_truth + 30 * u.AA, kai_detector, n_rows=8)
    cal = ColorFractionCalibrator(kai_sensor, [4700, 7000] * u.AA, detector=kai_detector,
                                  fit=FitOptions(search_range=5 * u.AA))
    with pytest.raises(ConvergenceError, match="did not converge.*search range"):
        cal.fit(sim.ccd)


def test_bad_constructor_arguments(kai_sensor, reference):
    with pytest.raises(TypeError, match="reference must be"):
        ColorFractionCalibrator(kai_sensor, 4700)
    with pytest.raises(ValueError, match="method"):
        ColorFractionCalibrator(kai_sensor, reference, fit=FitOptions(method="arc"))
    with pytest.raises(TypeError, match="Quantity"):
        ColorFractionCalibrator(kai_sensor, reference, fit=FitOptions(search_range=10))
    with pytest.raises(ValueError, match="equal"):
        ColorFractionCalibrator(kai_sensor, [5000, 5000] * u.AA)


def test_input_frame_is_not_modified(kai_sensor, small_frame, reference):
    before = small_frame.ccd.data.copy()
    meta = dict(small_frame.ccd.meta)
    ColorFractionCalibrator(kai_sensor, reference).fit(small_frame.ccd)
    np.testing.assert_array_equal(small_frame.ccd.data, before)
    assert dict(small_frame.ccd.meta) == meta


def test_extraction_counts_excluded_pixels(small_frame):
    ccd = small_frame.ccd
    data = ccd.data.copy()
    data[5, 10] = np.nan
    data[6, 11] = np.inf
    data[7, 12] = 1e9
    mask = np.zeros(ccd.shape, bool)
    mask[8, 13] = True
    ex = extract_colors(CCDData(data, unit="adu", mask=mask, meta=ccd.meta))
    assert ex.n_excluded == {"masked": 1, "saturated": 1, "nonfinite": 2, "rejected": 0}


def test_paper_method_does_not_call_a_continuum_a_line_lamp(kai_sensor, reference):
    # Neighbouring columns hold different colours, so their raw sums alternate in level;
    # that alternation must not read as emission lines.
    truth = distorted_solutions(1, 4008, seed=2)[0]
    sim = simulate_bayer_frame(kai_sensor, truth, n_rows=64, seed=3)
    sol = ColorFractionCalibrator(kai_sensor, reference,
                                  fit=FitOptions(method="paper")).fit(sim.ccd)
    assert sol.quality["line_fraction"] < 0.005
