"""The CFA-pattern check (`specutils_colorcal.calibrate.pattern_check`) and the chi-square limit
of the poor-fit warning (`specutils_colorcal.fit.misfit.chi2_limit`)."""

import pickle

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.detector import Detector
from specutils_colorcal.calibrate.diagnostics import quality_warnings
from specutils_colorcal.fit.misfit import CHI2_LIMIT, chi2_limit
from specutils_colorcal.exceptions import CalibrationError, ColorCalWarning
from specutils_colorcal.extract import extract_colors
from specutils_colorcal.calibrate.pattern_check import PATTERNS, PatternMismatchError
from specutils_colorcal.simulate import simulate_bayer_frame
from specutils_colorcal.fit import FitOptions

WRONG = ("GRBG", "GBRG", "BGGR")


@pytest.fixture(scope="module")
def setup():
    sensor = SensorResponse.builtin("nikon-d5100")
    truth = (4720.0 + 7.1 * np.arange(320)) * u.AA
    detector = Detector(gain=2.0, read_noise=6.0, well_depth=30000.0, bits=16)
    sim = simulate_bayer_frame(sensor, truth, detector, n_rows=48, trace_sigma=3.0,
                               seed=31, temperature=3200 * u.K)
    # (a fit of the wrong pattern fails; 20 iterations, not 50, keep the tests fast: the
    # right one converges in about 8)
    cal = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA, detector=detector,
                                  fit=FitOptions(max_iterations=20))
    return cal, sim, truth


def _declared(ccd, pattern):
    out = ccd.copy()
    out.meta["BAYERPAT"] = pattern
    return out


@pytest.mark.parametrize("wrong", WRONG)
def test_a_wrong_bayerpat_raises_naming_the_pattern_that_fits(setup, wrong):
    cal, sim, _ = setup
    with pytest.raises(PatternMismatchError) as info:
        cal.fit(_declared(sim.ccd, wrong), rows=sim.trace_rows)
    err = info.value
    assert err.declared == wrong and err.fitting == "RGGB"
    assert set(err.chi2) == set(PATTERNS)
    assert err.chi2["RGGB"] < chi2_limit(300)  # fits (≈ 1)
    assert err.chi2[wrong] > 4 * err.chi2["RGGB"]
    text = str(err)
    assert text.startswith(f"BAYERPAT says {wrong} but the colours fit RGGB")
    assert "colours fit RGGB" in text and "pattern='RGGB'" in text
    assert "--pattern RGGB" in text and "XBAYROFF" in text
    assert isinstance(err, CalibrationError)  # what callers catch


def test_the_error_survives_pickling(setup):
    """A batch runs frames in worker processes: the error crosses a pickle."""
    cal, sim, _ = setup
    with pytest.raises(PatternMismatchError) as info:
        cal.fit(sim.ccd, rows=sim.trace_rows, pattern="BGGR")
    assert str(info.value).startswith("the pattern given is BGGR but the colours fit RGGB")
    back = pickle.loads(pickle.dumps(info.value))
    assert type(back) is PatternMismatchError
    assert str(back) == str(info.value)
    assert (back.declared, back.fitting, back.chi2) == ("BGGR", "RGGB", info.value.chi2)


def test_auto_finds_the_pattern_and_says_when_bayerpat_disagrees(setup):
    cal, sim, truth = setup
    right = cal.fit(sim.ccd, rows=sim.trace_rows)
    quiet = cal.fit(sim.ccd, rows=sim.trace_rows, pattern="auto")  # no warning
    np.testing.assert_allclose(quiet.wavelength().value, right.wavelength().value,
                               atol=1e-9)
    with pytest.warns(ColorCalWarning, match="colours fit RGGB.*pattern='auto'"):
        auto = cal.fit(_declared(sim.ccd, "GBRG"), rows=sim.trace_rows, pattern="auto")
    np.testing.assert_allclose(auto.wavelength().value, right.wavelength().value,
                               atol=1e-9)
    err = (auto.wavelength() - truth).to_value(u.AA)
    assert np.max(np.abs(err) / auto.wavelength_uncertainty().to_value(u.AA)) < 5


def test_the_pattern_is_never_switched_silently(setup):
    """Samples extracted with a wrong pattern: the calibrator raises (it does not
    quietly fit another); the right pattern passes without any check firing."""
    cal, sim, _ = setup
    ex = extract_colors(sim.ccd, rows=sim.trace_rows, pattern="GRBG")
    with pytest.raises(PatternMismatchError, match="RGGB"):
        cal.fit(ex)
    good = cal.fit(extract_colors(sim.ccd, rows=sim.trace_rows))
    assert good.quality["reduced_chi2"] < chi2_limit(good.quality["dof"])


# ------------------------------------------------------------------ chi-square limit
def test_chi2_limit_scales_with_the_degrees_of_freedom():
    for dof in (1, 2, 50, 564, 4000, 8000):
        assert chi2_limit(dof) == pytest.approx(1 + 5 * np.sqrt(2 / dof), rel=1e-12)
    assert chi2_limit(4000) == pytest.approx(1.1118, abs=1e-4)
    assert chi2_limit(0) == chi2_limit(1) == pytest.approx(1 + 5 * np.sqrt(2))
    assert chi2_limit(4000) < chi2_limit(100) < CHI2_LIMIT


def test_the_poor_fit_warning_uses_the_limit_and_names_the_causes():
    base = {"method": "forward", "dof": 4000, "line_fraction": 0.0, "masked_fraction": 0.0}
    quality_warnings(dict(base, reduced_chi2=1.10))  # below 1.112: quiet
    with pytest.warns(ColorCalWarning, match=r"reduced chi-square 1\.13, above 1\.11 for "
                                             r"4000 degrees of freedom") as record:
        quality_warnings(dict(base, reduced_chi2=1.13))  # a fixed limit of 4 missed this
    text = str(record[0].message)
    for cause in ("background", "offset", "crosstalk", "sensor file", "--mask"):
        assert cause in text
    quality_warnings(dict(base, reduced_chi2=1.13, dof=50))  # 1 + 5 sqrt(2/50) = 2: quiet
    quality_warnings({"method": "forward", "reduced_chi2": 3.9})  # no dof: the fixed 4


def test_auto_keeps_the_hint_to_reverse_the_reference(setup):
    """``pattern="auto"`` on a frame whose wavelength runs the other way than the
    reference: every pattern fails, and the error says to reverse the reference (it
    said "no CFA pattern fits", which sends the user to the wrong place)."""
    cal, sim, _ = setup
    mirrored = ColorFractionCalibrator(cal.sensor, [7000, 4700] * u.AA, detector=cal.detector,
                                       fit=FitOptions(max_iterations=20))
    with pytest.raises(CalibrationError, match=r"the opposite of the reference: reverse the "
                                               r"reference \(wavelengths 4700,7000") as info:
        mirrored.fit(sim.ccd, rows=sim.trace_rows, pattern="auto")
    assert "no CFA pattern fits" not in str(info.value)
