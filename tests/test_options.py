"""The options objects: checked on construction, one spelling for every caller, the 0.1
keywords still working (with a DeprecationWarning naming the new spelling) and giving
the same solutions; the extraction run once with a line-spread function, the nuisance
terms built once per fit."""

from __future__ import annotations

import copy
import pickle
import warnings

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal import ColorFractionCalibrator, ExtractionOptions, FitOptions
from specutils_colorcal.calibrate import calibrator as calibrator_module
from specutils_colorcal.calibrate import prepare as prepare_module
from specutils_colorcal.simulate import Imperfections, distorted_solutions, simulate_bayer_frame

REF = [4700, 7000] * u.AA


@pytest.fixture(scope="module")
def frames(kai_sensor):
    truth = distorted_solutions(1, 600, seed=2)[0]
    plain = simulate_bayer_frame(kai_sensor, truth, seed=3)
    flawed = simulate_bayer_frame(kai_sensor, truth, seed=5, n_rows=160, trace_center=70.3,
                                  trace_sigma=2.5,
                                  imperfections=Imperfections(offset=3.0, cosmic_rays=8))
    return plain, flawed


# ---------------------------------------------------------------------- checked fields
@pytest.mark.parametrize("field, value, error, text", [
    ("pattern", "RGBX", ValueError, "RGBX"),
    ("pattern", 3, TypeError, "pattern"),
    ("rows", "0:10", TypeError, "rows"),
    ("rows", np.array([1.5, 2.5]), TypeError, "rows"),
    ("rows", (16, 48), ValueError, r"2 row indices.*slice\(16, 48\) \(--rows 16:48\)"),
    ("rows", [3, 5, 7], ValueError, "3 row indices.*at least 4"),
    ("trace", -3.0, ValueError, "trace"),
    ("trace", "row 30", TypeError, "trace"),
    ("trace_width", 1, ValueError, "trace_width"),
    ("dispersion_axis", 2, ValueError, "dispersion_axis"),
    ("background", "fit", ValueError, "background"),
    ("background_gap", -1, ValueError, "background_gap"),
    ("background_width", 3, ValueError, "background_width"),
    ("background_smooth", 1.5, TypeError, "background_smooth"),
    ("reject", "yes", TypeError, "reject"),
    ("rejection_threshold", 0.0, ValueError, "rejection_threshold"),
    ("window_drift_limit", -1.0, ValueError, "window_drift_limit"),
])
def test_extraction_options_name_the_bad_field(field, value, error, text):
    with pytest.raises(error, match=text):
        ExtractionOptions(**{field: value})
    with pytest.raises(error, match=text):
        ExtractionOptions().replace(**{field: value})


@pytest.mark.parametrize("field, value, error, text", [
    ("method", "arc", ValueError, "method"),
    ("model", "fourier", ValueError, "model"),
    ("degree", 0, ValueError, "degree"),
    ("n_knots", 2.5, TypeError, "n_knots"),
    ("search_range", 10, TypeError, "search_range"),
    ("search_range", -5 * u.AA, ValueError, "search_range"),
    ("flux", "spline", ValueError, "flux"),
    ("flux_knot_spacing", 0, ValueError, "flux_knot_spacing"),
    ("row_balance", "yes", ValueError, "row_balance"),
    ("fit_drift", 1, TypeError, "fit_drift"),
    ("background_degree", -1, ValueError, "background_degree"),
    ("nuisances", ("gain", "bias"), ValueError, "bias"),
    ("nuisances", {"gain": -0.1}, ValueError, "gain"),
    ("nuisances", {"crosstalk": 0.1, "crosstalk-slope": 0.2}, ValueError, "crosstalk"),
    ("max_iterations", 0, ValueError, "max_iterations"),
])
def test_fit_options_name_the_bad_field(field, value, error, text):
    with pytest.raises(error, match=text):
        FitOptions(**{field: value})


def test_unknown_fields_are_type_errors_naming_them():
    with pytest.raises(TypeError, match="'degre'"):
        FitOptions().replace(degre=3)
    with pytest.raises(TypeError, match="'gap'"):
        ExtractionOptions().replace(gap=3)


def test_options_are_frozen_and_copy_their_arrays():
    rows = np.arange(10, 30)
    options = ExtractionOptions(rows=rows)
    rows[0] = 99
    assert options.rows[0] == 10 and not options.rows.flags.writeable
    with pytest.raises(AttributeError):
        options.background = "none"
    with pytest.raises(AttributeError):
        FitOptions().degree = 5
    with pytest.raises(TypeError):
        FitOptions(nuisances=("gain",)).nuisances["gain"] = 1.0
    assert ExtractionOptions(rows=np.arange(10, 30)) == options
    assert ExtractionOptions(rows=np.arange(10, 31)) != options


def test_options_travel_to_workers():
    fit = FitOptions(degree=4, nuisances={"shift": 0.2 * u.AA, "gain": None})
    extraction = ExtractionOptions(trace=np.linspace(30, 31, 50), trace_width=12)
    for obj in (fit, extraction):
        again = pickle.loads(pickle.dumps(obj))
        assert again == obj and copy.deepcopy(obj) == obj
    assert dict(pickle.loads(pickle.dumps(fit)).nuisances) == {"shift": 0.2, "gain": 0.02}


def test_a_window_of_one_frame_replaces_the_options_window():
    options = ExtractionOptions(trace=40.0, trace_width=10, background="none")
    frame = options.with_window(rows=slice(5, 25))
    assert frame.rows == slice(5, 25) and frame.trace is None
    assert frame.trace_width == 10 and frame.background == "none"
    assert options.with_window() is options
    with pytest.raises(TypeError, match="rows or trace"):
        options.with_window(rows=slice(0, 4), trace=3.0)


# ---------------------------------------------------------------------- the 0.1 keywords
OLD_AND_NEW = [
    (dict(method="paper"), dict(fit=FitOptions(method="paper"))),
    (dict(flux="smooth", degree=4, search_range=30 * u.AA),
     dict(fit=FitOptions(flux="smooth", degree=4, search_range=30 * u.AA))),
    (dict(model="spline", n_knots=5, max_iterations=30),
     dict(fit=FitOptions(model="spline", n_knots=5, max_iterations=30))),
    (dict(background="fit", background_degree=1),
     dict(extraction=ExtractionOptions(background="none"), fit=FitOptions(background_degree=1))),
    (dict(background="sidebands", background_gap=6, background_width=20,
          background_smooth=128, reject=False),
     dict(extraction=ExtractionOptions(background="sidebands", background_gap=6,
                                       background_width=20, background_smooth=128,
                                       reject=False))),
    (dict(nuisances=("gain", "crosstalk-slope"), nuisance_priors={"crosstalk": 0.02}),
     dict(fit=FitOptions(nuisances={"gain": None, "crosstalk-slope": 0.02}))),
    (dict(rejection_threshold=4.0, row_balance="fit"),
     dict(extraction=ExtractionOptions(rejection_threshold=4.0),
          fit=FitOptions(row_balance="fit"))),
]


@pytest.mark.parametrize("old, new", OLD_AND_NEW)
def test_the_old_keywords_warn_and_give_the_same_solution(kai_sensor, frames, old, new):
    _, flawed = frames
    with pytest.warns(DeprecationWarning) as caught:
        before = ColorFractionCalibrator(kai_sensor, REF, **old)
    for name, warning in zip(old, caught):
        text = str(warning.message)
        assert f"ColorFractionCalibrator({name}=...) is deprecated" in text
        assert "FitOptions" in text or "ExtractionOptions" in text
    after = ColorFractionCalibrator(kai_sensor, REF, **new)
    assert before.fit_options == after.fit_options
    assert before.extraction_options == after.extraction_options
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the paper's misfit, a clipped search
        a = before.fit(flawed.ccd, rows=slice(55, 86))
        b = after.fit(flawed.ccd, rows=slice(55, 86))
    np.testing.assert_array_equal(a.model.parameters, b.model.parameters)
    np.testing.assert_array_equal(a.covariance, b.covariance)


def test_an_unknown_keyword_is_a_type_error_naming_it(kai_sensor):
    with pytest.raises(TypeError, match="unexpected keyword argument 'degre'"):
        ColorFractionCalibrator(kai_sensor, REF, degre=3)
    with pytest.raises(TypeError, match="fit must be FitOptions"):
        ColorFractionCalibrator(kai_sensor, REF, fit={"degree": 3})


def test_the_old_attributes_read_through_the_options(kai_sensor):
    cal = ColorFractionCalibrator(kai_sensor, REF, fit=FitOptions(degree=4, background_degree=1),
                                  extraction=ExtractionOptions(background="none"))
    with pytest.warns(DeprecationWarning, match="fit_options"):
        assert cal.degree == 4
    with pytest.warns(DeprecationWarning):
        assert cal.background == "fit" and cal.model_kind == "chebyshev"
    with pytest.raises(AttributeError, match="no attribute 'colour'"):
        cal.colour  # noqa: B018


def test_the_calibrator_pickles_with_its_options(kai_sensor):
    cal = ColorFractionCalibrator(kai_sensor, REF, resolution=2.0,
                                  fit=FitOptions(nuisances=("shift",)),
                                  extraction=ExtractionOptions(rows=slice(20, 44)))
    again = pickle.loads(pickle.dumps(cal))
    assert again.fit_options == cal.fit_options
    assert again.extraction_options == cal.extraction_options
    assert again.replace(min_snr=3.0).min_snr == 3.0 and again.resolution == 2.0


# ---------------------------------------------------------------------- work done once
def _count(monkeypatch, module, name):
    calls = []
    original = getattr(module, name)

    def counted(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(module, name, counted)
    return calls


def test_a_line_spread_function_extracts_once(kai_sensor, frames, monkeypatch):
    plain, _ = frames
    cal = ColorFractionCalibrator(kai_sensor, REF, resolution=2.5)
    extractions = _count(monkeypatch, prepare_module, "extract_colors")
    solution = cal.fit(plain.ccd, rows=plain.trace_rows)
    assert len(extractions) == 1
    assert solution.meta["lsf_sigma_angstrom"] > 0  # the convolved sensor was fitted
    cal.cramer_rao_bound(simulate_bayer_frame(kai_sensor, distorted_solutions(1, 600, seed=2)[0],
                                              noise=False).ccd,
                         distorted_solutions(1, 600, seed=2)[0], rows=plain.trace_rows)
    assert len(extractions) == 2


def test_the_nuisance_terms_are_built_once_per_fit(kai_sensor, frames, monkeypatch):
    plain, _ = frames
    cal = ColorFractionCalibrator(kai_sensor, REF, fit=FitOptions(nuisances=("gain",)))
    built = _count(monkeypatch, calibrator_module, "sensor_terms")
    cal.fit(plain.ccd, rows=plain.trace_rows)
    assert len(built) == 1
    del built[:]
    cal.fit(plain.ccd, rows=plain.trace_rows, pattern="auto")  # four patterns: four inputs
    assert len(built) == 4


# ---------------------------------------------------------------------- batch and rv
def test_the_batch_takes_a_configured_calibrator_and_warns_about_the_old_keywords(
        kai_sensor, tmp_path):
    from specutils_colorcal import write_bayer_frame
    from specutils_colorcal.batch import calibrate_files
    from specutils_colorcal.simulate import linear_reference

    paths = [write_bayer_frame(simulate_bayer_frame(kai_sensor, linear_reference(300),
                                                    n_rows=40, seed=i).ccd,
                               tmp_path / f"frame{i}.fits") for i in range(2)]
    calibrator = ColorFractionCalibrator(kai_sensor, REF, fit=FitOptions(degree=2),
                                         extraction=ExtractionOptions(rows=slice(8, 32)))
    new = calibrate_files(paths, calibrator, output_dir=tmp_path / "new", serial=True)
    with pytest.warns(DeprecationWarning) as caught:
        old = calibrate_files(paths, sensor=kai_sensor, reference=REF, degree=2,
                              rows=slice(8, 32), output_dir=tmp_path / "old", serial=True)
    assert {str(w.message).split("(")[1].split("=")[0] for w in caught} == \
        {"sensor", "reference", "degree", "rows"}
    assert list(new["status"]) == ["ok", "ok"]
    np.testing.assert_array_equal(new["zero_point"], old["zero_point"])
    np.testing.assert_array_equal(new["rv_precision"], old["rv_precision"])
    with pytest.raises(TypeError, match="unexpected keyword argument 'row'"):
        calibrate_files(paths, calibrator, output_dir=tmp_path / "x", row=slice(8, 32))
    with pytest.raises(TypeError, match="give calibrator"):
        calibrate_files(paths, output_dir=tmp_path / "x")


def test_measure_rv_files_refuses_an_unknown_keyword(kai_sensor):
    from specutils_colorcal.rv import measure_rv_files

    with pytest.raises(TypeError, match="unexpected keyword argument 'locaton'"):
        measure_rv_files(["/nonexistent.fits"], calibrator=ColorFractionCalibrator(
            kai_sensor, REF), template=None, locaton="here")


def test_the_solution_takes_its_systematic_covariance_in_a_pair():
    from astropy.modeling import models

    from specutils_colorcal import ColorWavelengthSolution

    model, cov, sys_cov = models.Polynomial1D(1, c0=5000.0, c1=1.0), np.eye(2) * 1e-6, \
        np.diag([0.03, 0.0])
    new = ColorWavelengthSolution(model, (cov, sys_cov), n_pixels=10)
    with pytest.warns(DeprecationWarning, match=r"systematic_covariance=.*covariance=\("):
        old = ColorWavelengthSolution(model, cov, n_pixels=10, systematic_covariance=sys_cov)
    assert new == old and new.rv_accuracy == old.rv_accuracy
    np.testing.assert_array_equal(new.covariance, cov)
    assert ColorWavelengthSolution(model, cov, n_pixels=10).rv_accuracy is None
    with pytest.raises(TypeError, match="once"), pytest.warns(DeprecationWarning):
        ColorWavelengthSolution(model, (cov, sys_cov), n_pixels=10, systematic_covariance=sys_cov)
    # a 2 x 2 covariance given as rows is a matrix, not a pair
    rows = ColorWavelengthSolution(model, ((1e-6, 0.0), (0.0, 1e-6)), n_pixels=10)
    assert rows.rv_accuracy is None
