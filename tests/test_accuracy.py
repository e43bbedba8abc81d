"""Accuracy, not only precision: the sensor file's error in the solution's budget."""

import json
import warnings

import asdf
import astropy.units as u
import numpy as np
import pytest
from astropy.tests.helper import assert_quantity_allclose

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.cli import main
from specutils_colorcal.exceptions import ColorCalWarning, SensorFileError
from specutils_colorcal.fit.models import design_matrix
from specutils_colorcal.frames.io import write_bayer_frame
from specutils_colorcal.sensor.uncertainty import error_modes
from specutils_colorcal.simulate import simulate_bayer_frame
from specutils_colorcal.solution import FORMAT_VERSION, ColorWavelengthSolution
from specutils_colorcal.solution.files import solution_tree
from specutils_colorcal.fit import FitOptions

REF = [4700.0, 7000.0] * u.AA


def _characterised(base, rel=1e-3, floor=1e-5, length="100 Angstrom", scale=None):
    meta = {} if length is None else {"err_correlation_length": length}
    if scale is not None:
        meta["wavelength_scale_err"] = scale
    unc = {c: rel * base.qe_table(c) + floor for c in base.colors}
    return SensorResponse(base.wavelength, {c: base.qe_table(c) for c in base.colors},
                          uncertainty=unc, name="characterised", meta=meta)


@pytest.fixture(scope="module")
def char_sensor(kai_sensor):
    return _characterised(kai_sensor)


@pytest.fixture(scope="module")
def fits_pair(kai_sensor, char_sensor, small_frame):
    """The same frame calibrated with the uncharacterised and the characterised file."""
    rows = small_frame.trace_rows
    plain = ColorFractionCalibrator(kai_sensor, REF).fit(small_frame.ccd, rows=rows)
    char = ColorFractionCalibrator(char_sensor, REF).fit(small_frame.ccd, rows=rows)
    return plain, char


# ----------------------------------------------------------------- the sensor file
@pytest.mark.parametrize("bad", [np.nan, -0.01])
def test_bad_error_column_is_an_error(kai_sensor, bad):
    unc = {c: np.full(kai_sensor.wavelength.size, 0.01) for c in kai_sensor.colors}
    unc["G"][7] = bad
    with pytest.raises(SensorFileError, match="G_err"):
        SensorResponse(kai_sensor.wavelength, {c: kai_sensor.qe_table(c)
                                               for c in kai_sensor.colors}, uncertainty=unc)


@pytest.mark.parametrize("value", [40.0, "forty", "3 s", "-2 nm"])
def test_bad_uncertainty_meta_is_an_error(kai_sensor, value):
    with pytest.raises(SensorFileError, match="err_correlation_length"):
        _characterised(kai_sensor, length=value)


def test_characterised_status_and_round_trip(tmp_path, kai_sensor):
    sensor = _characterised(kai_sensor, length="4 nm", scale="0.02 nm")
    assert sensor.characterised and sensor.uncertainty_status == "characterised"
    assert_quantity_allclose(sensor.correlation_length, 40 * u.AA)
    assert_quantity_allclose(sensor.wavelength_scale_uncertainty, 0.2 * u.AA)
    path = tmp_path / "s.ecsv"
    sensor.write(path)
    back = SensorResponse.read(path)
    assert back.characterised
    assert_quantity_allclose(back.correlation_length, 40 * u.AA)
    np.testing.assert_allclose(back.qe_uncertainty("R"), sensor.qe_uncertainty("R"))
    # one colour without errors: uncharacterised
    partial = SensorResponse(sensor.wavelength, {c: sensor.qe_table(c) for c in sensor.colors},
                             uncertainty={"R": sensor.qe_uncertainty("R")})
    assert not partial.characterised


def test_builtin_cameras_say_they_are_uncharacterised():
    for name in ("nikon-d5100", "canon-eos-5d-mark-iii", "kai11002-like"):
        sensor = SensorResponse.builtin(name)
        assert sensor.uncertainty_status == "uncharacterised"
        assert "uncharacterised" in sensor.meta["uncertainty"]


@pytest.mark.parametrize("length", [None, "150 Angstrom"])
def test_error_modes_rebuild_the_covariance(kai_sensor, length):
    sensor = _characterised(kai_sensor, rel=0.01, length=length)
    grid, modes, ids = error_modes(sensor, ("R", "G"), 5000.0, 6000.0)
    assert grid.min() < 5000.0 < 6000.0 < grid.max() and grid.max() < 7000.0
    assert ids.size == modes.shape[0] == np.unique(ids).size
    sigma = sensor.qe_uncertainty("G")[np.isin(sensor.wavelength.value, grid)]
    cov = np.einsum("mi,mj->ij", modes[:, 1], modes[:, 1])
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), sigma, rtol=2e-2)
    assert np.all(modes[:, 0] * modes[:, 1] == 0)  # colours independent
    if length is None:
        assert np.count_nonzero(cov - np.diag(np.diag(cov))) == 0
    else:
        i = np.argmin(abs(grid - 5500.0))
        rho = cov[i, i + 3] / np.sqrt(cov[i, i] * cov[i + 3, i + 3])  # 150 Angstrom apart
        assert abs(rho - np.exp(-0.5)) < 0.05


# ----------------------------------------------------------------- the solution
def test_uncharacterised_sensor_gives_unknown_not_zero(fits_pair):
    plain, _ = fits_pair
    assert plain.rv_accuracy is None
    assert plain.systematic_covariance is None
    assert plain.sensor_uncertainty == "uncharacterised"
    assert plain.budget()["systematic"] == "systematic: unknown"
    for kind in ("systematic", "total"):
        with pytest.raises(ValueError, match="systematic: unknown"):
            plain.wavelength_uncertainty(kind=kind)
    with pytest.raises(ValueError, match="kind must be one of"):
        plain.wavelength_uncertainty(kind="sensor")


def test_characterised_sensor_adds_a_systematic_error(fits_pair):
    plain, char = fits_pair
    # precision unchanged (same fit), accuracy larger
    assert_quantity_allclose(char.rv_precision, plain.rv_precision, rtol=1e-9)
    assert_quantity_allclose(char.wavelength(), plain.wavelength(), atol=1e-9 * u.AA)
    assert char.rv_accuracy > 1.05 * char.rv_precision
    stat = char.wavelength_uncertainty(kind="statistical")
    sys_ = char.wavelength_uncertainty(kind="systematic")
    total = char.wavelength_uncertainty(kind="total")
    assert_quantity_allclose(total, np.hypot(stat, sys_), rtol=1e-9)
    b = char.budget()
    assert b["total_m_s"] == pytest.approx(np.hypot(b["statistical_m_s"], b["systematic_m_s"]),
                                           rel=1e-9)


def test_systematic_error_is_linear_in_the_file_errors(kai_sensor, small_frame, fits_pair):
    _, char = fits_pair
    double = ColorFractionCalibrator(_characterised(kai_sensor, rel=2e-3, floor=2e-5),
                                     REF).fit(small_frame.ccd, rows=small_frame.trace_rows)
    assert_quantity_allclose(double.wavelength_uncertainty(kind="systematic"),
                             2 * char.wavelength_uncertainty(kind="systematic"), rtol=1e-6)


def test_wavelength_scale_error_shifts_every_pixel(kai_sensor, small_frame):
    sensor = _characterised(kai_sensor, rel=0.0, floor=0.0, scale="0.3 Angstrom")
    sol = ColorFractionCalibrator(sensor, REF).fit(small_frame.ccd, rows=small_frame.trace_rows)
    assert_quantity_allclose(sol.wavelength_uncertainty(kind="systematic"), 0.3 * u.AA,
                             rtol=1e-6)


def test_rv_accuracy_covers_the_sensor_file_error(kai_sensor):
    """Calibrate with the file frames made with true responses drawn from its errors:
    the zero-point errors' z-scores against rv_accuracy have an RMS near 1 (a budget
    without the systematic term gives z-scores many times larger)."""
    char = _characterised(kai_sensor, rel=3e-3, floor=3e-5)
    grid, modes, _ = error_modes(char, char.colors, 0.0, 1e5)
    rng = np.random.default_rng(7)
    truth = (4700.0 + 2300.0 * np.arange(1000) / 999) * u.AA
    cal = ColorFractionCalibrator(char, REF)
    z, z_stat = [], []
    for i in range(16):
        dq = np.tensordot(rng.normal(size=modes.shape[0]), modes, axes=1)
        true = SensorResponse(char.wavelength, {c: np.clip(char.qe_table(c) + dq[k], 1e-9, None)
                                                for k, c in enumerate(char.colors)})
        sim = simulate_bayer_frame(true, truth, n_rows=16, seed=100 + i)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ColorCalWarning)  # poor fit: the file is off
            sol = cal.fit(sim.ccd, rows=sim.trace_rows)
        err = sol.zero_point(truth).to_value(u.m / u.s)
        z.append(err / sol.rv_accuracy.to_value(u.m / u.s))
        z_stat.append(err / sol.rv_precision.to_value(u.m / u.s))
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.55 < rms < 1.45, z
    assert np.sqrt(np.mean(np.square(z_stat))) > 2.0


# ----------------------------------------------------------------- files, CLI, plot
def test_file_keeps_the_budget(tmp_path, fits_pair):
    plain, char = fits_pair
    assert FORMAT_VERSION >= 3
    for sol in (plain, char):
        path = tmp_path / f"{sol.sensor_uncertainty}.asdf"
        sol.write(path)
        back = ColorWavelengthSolution.read(path)
        assert back == sol
        with asdf.open(path) as af:
            assert af.tree["meta"]["format_version"] == FORMAT_VERSION
            assert af.tree["sensor_uncertainty"] == sol.sensor_uncertainty
            if sol.rv_accuracy is None:
                assert af.tree["rv_accuracy"] is None
            else:
                assert_quantity_allclose(af.tree["rv_accuracy"], sol.rv_accuracy)
    assert_quantity_allclose(back.rv_accuracy, char.rv_accuracy)


def test_fits_export_keeps_the_accuracy(tmp_path, fits_pair):
    from astropy.io import fits

    _, char = fits_pair
    char.write_fits(tmp_path / "s.fits")
    with fits.open(tmp_path / "s.fits") as hdul:
        assert hdul[0].header["RVACC"] == pytest.approx(char.rv_accuracy.to_value(u.m / u.s))
        assert hdul[0].header["RVACC"] > hdul[0].header["RVPREC"]


def test_version_2_file_still_reads(tmp_path, fits_pair):
    _, char = fits_pair
    tree = solution_tree(char)
    for key in ("rv_accuracy", "systematic_covariance", "sensor_uncertainty", "nuisances",
                "sensor_sensitivity"):
        del tree[key]
    tree["meta"]["format_version"] = 2
    path = tmp_path / "v2.asdf"
    asdf.AsdfFile(tree).write_to(path)
    back = ColorWavelengthSolution.read(path)
    assert back.rv_accuracy is None and back.sensor_uncertainty == "uncharacterised"
    assert_quantity_allclose(back.rv_precision, char.rv_precision)
    assert back.nuisances == {}


def test_reads_a_version_2_file():
    """A file written by the release before format 3 (tests/data/solution_v2.asdf)."""
    from pathlib import Path

    path = Path(__file__).parent / "data" / "solution_v2.asdf"
    with asdf.open(path) as af:
        assert af.tree["meta"]["format_version"] == 2 and "rv_accuracy" not in af.tree
        rv = af.tree["rv_precision"]
    sol = ColorWavelengthSolution.read(path)
    assert sol.rv_accuracy is None and sol.sensor_uncertainty == "uncharacterised"
    assert sol.has_spectrum and sol.nuisances == {}
    assert_quantity_allclose(sol.rv_precision, rv)
    with pytest.raises(ValueError, match="systematic: unknown"):
        sol.wavelength_uncertainty(kind="total")


def test_cli_json_rv_accuracy(tmp_path, small_frame, char_sensor, capsys):
    frame = tmp_path / "frame.fits"
    write_bayer_frame(small_frame.ccd, frame)
    sensor_file = tmp_path / "char.ecsv"
    char_sensor.write(sensor_file)
    results = {}
    for sensor in ("kai11002-like", str(sensor_file)):
        status = main(["calibrate", str(frame), "--sensor", sensor, "--reference",
                       "4700,7000", "--json"])
        out = capsys.readouterr().out
        assert status == 0
        results[sensor] = json.loads(out)
    assert results["kai11002-like"]["rv_accuracy_m_s"] is None
    assert results["kai11002-like"]["sensor_uncertainty"] == "uncharacterised"
    char = results[str(sensor_file)]
    assert char["rv_accuracy_m_s"] > char["rv_precision_m_s"] > 0
    status = main(["calibrate", str(frame), "--sensor", "kai11002-like", "--reference",
                   "4700,7000"])
    assert "systematic: unknown" in capsys.readouterr().out


def test_qa_plot_shows_both_bands(fits_pair):
    plain, char = fits_pair
    fig = char.plot()
    ax_sig, ax_dev = fig.axes[2], fig.axes[3]
    assert "accuracy" in ax_sig.get_title()
    labels = [t.get_text() for t in ax_dev.get_legend().get_texts()]
    assert "fit ±1σ total" in labels and "fit ±1σ statistical" in labels
    assert "systematic: unknown" in plain.plot().axes[2].get_title()


# ----------------------------------------------------------------- differential mode
def test_drift_survives_a_wrong_sensor_file(kai_sensor):
    """Two epochs (0.3 Å shift + 20 ppm dispersion) with true responses drawn from the
    file's errors: the absolute zero points are off by up to ~rv_accuracy, the change is
    recovered within the residual systematic error of the change, which is far smaller."""
    char = _characterised(kai_sensor, rel=3e-3, floor=3e-5)
    _, modes, _ = error_modes(char, char.colors, 0.0, 1e5)
    rng = np.random.default_rng(3)
    cal = ColorFractionCalibrator(char, REF)
    l1 = 4700.0 + 2300.0 * np.arange(1000) / 999
    l2 = l1 + 0.3 + 20e-6 * (l1 - l1[500])
    true_zp = np.mean((l2 - l1) / l1) * 299792458.0
    abs_err, rel_err, rel_sys = [], [], []
    for i in range(5):
        dq = np.tensordot(rng.normal(size=modes.shape[0]), modes, axes=1)
        true = SensorResponse(char.wavelength, {c: np.clip(char.qe_table(c) + dq[k], 1e-9, None)
                                                for k, c in enumerate(char.colors)})
        sols = []
        for lam, seed in ((l1, 10 + i), (l2, 50 + i)):
            sim = simulate_bayer_frame(true, lam * u.AA, n_rows=16, seed=seed, noise=False)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ColorCalWarning)
                sols.append(cal.fit(sim.ccd, rows=sim.trace_rows))
        change = sols[1].relative_to(sols[0])
        assert change.cancelled
        summary = change.summary()
        abs_err.append(sols[0].zero_point(l1 * u.AA).to_value(u.m / u.s))
        rel_err.append(summary["zero_point_m_s"] - true_zp)
        rel_sys.append(summary["zero_point_systematic_m_s"])
        assert change.dispersion_change_ppm == pytest.approx(20.0, abs=8.0)
        assert summary["zero_point_total_m_s"] == pytest.approx(
            np.hypot(summary["zero_point_err_m_s"], rel_sys[-1]), rel=1e-9)
    rel_err, rel_sys, abs_err = map(np.array, (rel_err, rel_sys, abs_err))
    assert np.all(np.abs(rel_err) < 4 * rel_sys), (rel_err, rel_sys)
    assert np.sqrt(np.mean(abs_err**2)) > 50 * np.sqrt(np.mean(rel_err**2))
    assert np.all(rel_sys < 0.01 * sols[0].rv_accuracy.to_value(u.m / u.s))


def test_relative_without_cancellation_or_knowledge(kai_sensor, small_frame, fits_pair):
    plain, char = fits_pair
    unknown = char.relative_to(plain)
    assert unknown.systematic_covariance is None and not unknown.cancelled
    assert unknown.zero_point_error("total") is None
    with pytest.raises(ValueError, match="systematic: unknown"):
        unknown.delta_uncertainty(kind="total")
    other = ColorFractionCalibrator(_characterised(kai_sensor, rel=2e-3), REF).fit(
        small_frame.ccd, rows=small_frame.trace_rows)
    added = other.relative_to(char)  # different files: the errors add, none cancels
    assert not added.cancelled
    np.testing.assert_allclose(added.systematic_covariance,
                               other.systematic_covariance + char.systematic_covariance,
                               rtol=1e-6, atol=1e-14)
    same = char.relative_to(char)
    assert same.cancelled and np.abs(same.systematic_covariance).max() < 1e-20
    assert_quantity_allclose(same.delta_wavelength(), 0 * u.AA, atol=1e-12 * u.AA)
    assert_quantity_allclose(same.delta_uncertainty(), np.sqrt(2) * char.wavelength_uncertainty())
    with pytest.raises(TypeError, match="ColorWavelengthSolution"):
        char.relative_to("reference.asdf")
    shorter = ColorWavelengthSolution(char.model, char.covariance, n_pixels=char.n_pixels - 1)
    with pytest.raises(ValueError, match="covers 999 pixels"):
        char.relative_to(shorter)


@pytest.mark.parametrize("method", ["forward", "paper"])
def test_sensitivity_predicts_a_changed_sensor_file(kai_sensor, char_sensor, method):
    """Both estimators: a file that differs from the true response by Σ z_m φ_m moves
    the solution by ``A z`` (z along the mean wavelength's most sensitive direction, 3
    of its σ: a sign or scale error, or no propagation, fails this)."""
    truth = (4700.0 + 2300.0 * np.arange(1000) / 999) * u.AA
    sim = simulate_bayer_frame(kai_sensor, truth, n_rows=16, seed=1, noise=False)
    cal = ColorFractionCalibrator(char_sensor, REF, fit=FitOptions(method=method))
    sol = cal.fit(sim.ccd, rows=sim.trace_rows)
    assert sol.rv_accuracy > 1.05 * sol.rv_precision
    sens = sol.sensor_sensitivity
    grid, modes, ids = error_modes(char_sensor, char_sensor.colors, 0.0, 1e5)
    b_mean = design_matrix(sol.model, np.arange(1000.0)).mean(axis=0)
    g = b_mean @ sens.matrix                     # mean λ per unit of each mode
    z = 3.0 * g / np.linalg.norm(g)
    zfull = dict(zip(sens.modes, z))
    dq = np.tensordot([zfull.get(i, 0.0) for i in ids], modes, axes=1)
    changed = SensorResponse(char_sensor.wavelength,
                             {c: char_sensor.qe_table(c) + dq[k]
                              for k, c in enumerate(char_sensor.colors)})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ColorCalWarning)  # the file no longer matches
        moved = ColorFractionCalibrator(changed, REF, fit=FitOptions(method=method)).fit(
            sim.ccd, rows=sim.trace_rows)
    actual = float(np.mean((moved.wavelength() - sol.wavelength()).to_value(u.AA)))
    predicted = float(g @ z)
    assert predicted == pytest.approx(3.0 * np.linalg.norm(g))
    assert actual == pytest.approx(predicted, rel=0.15)
