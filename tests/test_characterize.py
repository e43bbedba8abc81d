"""Sensor characterisation from arc + continuum frames (issue 5)."""

import json
import warnings

import astropy.units as u
import numpy as np
from numpy.testing import assert_array_equal
import pytest
from astropy.table import Table

from specutils_colorcal.characterize import CharacterizationResult, LineSearch, characterize_sensor
from specutils_colorcal.cli import main
from specutils_colorcal.exceptions import CalibrationError, ColorCalWarning, FrameError
from specutils_colorcal.frames.io import write_bayer_frame
from specutils_colorcal.lamps.linelists import line_list
from specutils_colorcal.sensor import SensorResponse
from specutils_colorcal.simulate import (line_positions, linear_reference, simulate_arc_frame,
                                         simulate_bayer_frame)

LAMP = 3200 * u.K
REF_A = [4500, 7200] * u.AA
SEARCH_A = LineSearch(reference=REF_A)
SEARCH_A2 = LineSearch(reference=REF_A, degree=2)


@pytest.fixture(scope="module")
def neon():
    return line_list("neon")


@pytest.fixture(scope="module")
def spectrograph_a():
    """Spectrograph A: 4500-7200 Angstrom over 3000 pixels."""
    return linear_reference(3000, 4500 * u.AA, 7200 * u.AA)


@pytest.fixture(scope="module")
def frames_a(kai_sensor, kai_detector, spectrograph_a, neon):
    rng = np.random.default_rng(5)
    intensities = rng.uniform(0.3, 1.0, len(neon))
    arc = simulate_arc_frame(kai_sensor, spectrograph_a, kai_detector,
                             lines=neon["wavelength"].quantity, intensities=intensities,
                             psf_sigma=1.3, n_rows=32, seed=1)
    cont = simulate_bayer_frame(kai_sensor, spectrograph_a, kai_detector, n_rows=32,
                                temperature=LAMP, fill_fraction=0.9, seed=2)
    return arc, cont


@pytest.fixture(scope="module")
def result_a(frames_a, neon):
    arc, cont = frames_a
    return characterize_sensor(arc.ccd, cont.ccd, line_list=neon, lamp=LAMP,
                               line_search=SEARCH_A)


@pytest.fixture(scope="module")
def small_frames(kai_sensor, kai_detector, neon):
    lam = linear_reference(1200, 4500 * u.AA, 7200 * u.AA)
    arc = simulate_arc_frame(kai_sensor, lam, kai_detector, lines=neon["wavelength"].quantity,
                             psf_sigma=1.1, n_rows=16, seed=3)
    cont = simulate_bayer_frame(kai_sensor, lam, kai_detector, n_rows=16, temperature=LAMP,
                                seed=4)
    return lam, arc, cont


def _band(result, lo=4800.0, hi=6900.0):
    lam = result.wavelength.to_value(u.AA)
    return (lam >= lo) & (lam <= hi)


# ---------------------------------------------------------------------- acceptance
@pytest.mark.slow
def test_continuum_matches_truth_within_0p2_percent(result_a, kai_sensor):
    sel = _band(result_a)
    truth = kai_sensor.color_fraction(result_a.wavelength)
    err = np.abs(result_a.fraction - truth)[:, sel]
    assert err.max() < 0.002
    # ... and the SensorResponse written out says the same.
    got = result_a.sensor.color_fraction(result_a.wavelength[sel])
    assert np.abs(got - truth[:, sel]).max() < 0.002


@pytest.mark.slow
def test_uncertainty_band_covers_truth(result_a, kai_sensor):
    sel = _band(result_a)
    truth = kai_sensor.color_fraction(result_a.wavelength)
    z = np.abs(result_a.fraction - truth)[:, sel] / result_a.fraction_uncertainty[:, sel]
    # Neighbouring grid points are correlated: loose bounds around 68 % and 95 %.
    assert 0.45 < np.mean(z < 1) < 0.9
    assert np.mean(z < 2) > 0.85


@pytest.mark.slow
def test_arc_solution_and_rms(result_a, spectrograph_a):
    arc = result_a.arc_solution
    assert arc.n_lines >= 30
    assert 0 < arc.rms.to_value(u.AA) < 0.02
    err = arc.wavelength() - spectrograph_a
    assert np.abs(err).max() < 5 * arc.wavelength_uncertainty().max() + 0.002 * u.AA
    assert result_a.summary()["arc"]["rms_angstrom"] == pytest.approx(arc.rms.value)


@pytest.mark.slow
def test_absolute_qe_and_metadata(result_a, kai_sensor):
    sensor = result_a.sensor
    assert result_a.absolute and sensor.meta["quantity"] == "relative_qe"
    assert sensor.colors == ("R", "G", "B")
    assert max(sensor.qe_table(c).max() for c in sensor.colors) == pytest.approx(1.0, abs=1e-3)
    # Relative QE: the ratio to the true QE is one common scale.
    lam = [5000, 5500, 6000, 6500] * u.AA
    true = kai_sensor.qe(lam)
    scale = np.max(kai_sensor.qe(result_a.wavelength))
    assert np.abs(sensor.qe(lam) * scale - true).max() < 0.003 * scale
    assert all(sensor.qe_uncertainty(c) is not None for c in sensor.colors)
    assert result_a.smoothing["criterion"] == "GCV"
    assert result_a.smoothing["knot_spacing"].unit == u.AA


@pytest.mark.slow
def test_written_errors_are_what_the_calibrator_reads(result_a, tmp_path):
    """characterize writes <colour>_err, their correlation length (below the spline's
    knot spacing) and the arc's wavelength-scale error; read back, the file is a
    characterised sensor whose errors the calibrator propagates."""
    sensor = result_a.sensor
    assert sensor.characterised
    length = sensor.correlation_length.to_value(u.AA)
    knots = result_a.smoothing["knot_spacing"].to_value(u.AA)
    assert 0.1 * knots < length < knots
    scale = sensor.wavelength_scale_uncertainty.to_value(u.AA)
    arc_sigma = result_a.arc_solution.wavelength_uncertainty().to_value(u.AA)
    assert arc_sigma.min() <= scale <= arc_sigma.max()
    path = tmp_path / "char.ecsv"
    sensor.write(path)
    back = SensorResponse.read(path)
    assert back.characterised
    assert back.correlation_length.to_value(u.AA) == pytest.approx(length, rel=1e-5)
    assert back.wavelength_scale_uncertainty.to_value(u.AA) == pytest.approx(scale, rel=1e-5)


@pytest.mark.slow
def test_fractions_only_without_lamp(small_frames, neon, kai_sensor):
    lam, arc, cont = small_frames
    res = characterize_sensor(arc.ccd, cont.ccd, line_list=neon, line_search=SEARCH_A2)
    assert not res.absolute and res.sensor.meta["quantity"] == "color_fraction"
    total = sum(res.sensor.qe_table(c) for c in res.sensor.colors)
    np.testing.assert_allclose(total, 1.0, atol=1e-9)
    sel = _band(res)
    assert np.abs(res.fraction - kai_sensor.color_fraction(res.wavelength))[:, sel].max() < 0.004


@pytest.mark.slow
def test_arc_lines_only_fallback(frames_a, neon, kai_sensor, result_a):
    arc, _ = frames_a
    res = characterize_sensor(arc.ccd, line_list=neon, line_search=SEARCH_A)
    assert res.method == "arc-lines" and not res.absolute
    assert len(res.measurements) >= 25
    # At the lines themselves the fractions are precise ...
    meas = res.measurements
    for c in ("R", "G", "B"):
        true = kai_sensor.color_fraction(meas["wavelength"].quantity, c)
        z = (meas[f"F_{c}"] - true) / meas[f"F_{c}_err"]
        assert np.mean(np.abs(z) < 3) > 0.9
    # ... between them the interpolation is coarser than the continuum's model.
    sel = _band(res)
    err = np.abs(res.fraction - kai_sensor.color_fraction(res.wavelength))[:, sel]
    assert err.max() < 0.03
    assert np.median(res.fraction_uncertainty) > np.median(result_a.fraction_uncertainty)


@pytest.mark.slow
def test_two_exposures_combined(small_frames, kai_sensor, kai_detector, neon):
    lam, arc, cont = small_frames
    cont2 = simulate_bayer_frame(kai_sensor, lam, kai_detector, n_rows=16, temperature=LAMP,
                                 seed=14)
    one = characterize_sensor(arc.ccd, cont.ccd, line_list=neon, lamp=LAMP,
                              line_search=SEARCH_A2,
                              smoothing=80 * u.AA)
    two = characterize_sensor(arc.ccd, [cont.ccd, cont2.ccd], line_list=neon,
                              lamp=LAMP, line_search=SEARCH_A2,
                              smoothing=80 * u.AA)
    assert two.n_exposures == 2 and one.n_exposures == 1
    ratio = np.median(two.fraction_uncertainty / one.fraction_uncertainty)
    assert 0.6 < ratio < 0.8  # 1/sqrt(2), plus the shared arc term
    assert two.smoothing["criterion"] == "user"


@pytest.mark.slow
def test_sample_responses_scatter_as_the_reported_uncertainty_and_plot(result_a):
    draws = result_a.sample_responses(4, seed=1)
    assert len(draws) == 4 and all(isinstance(d, SensorResponse) for d in draws)
    lam = result_a.wavelength
    band = _band(result_a)
    # each draw's colour fractions about the result, in units of its reported 1 sigma
    z = np.array([[(d.color_fraction(lam[band], c) - result_a.fraction[i, band])
                   / result_a.fraction_uncertainty[i, band] for i, c in enumerate("RGB")]
                  for d in draws])
    # ~100 error correlation lengths (22 Å) per colour and draw: the RMS is 1 within
    # ~5 % (0.89 for these draws); an error scaled by 0.7 or 1.4 is out
    assert 0.75 < np.sqrt(np.mean(z**2)) < 1.25
    assert abs(np.mean(z)) < 0.2
    # correlated along λ as the splines' errors are: alike 5 Å apart, not 200 Å apart
    step = float(np.diff(lam.value)[0])
    near, far = int(round(5 / step)), int(round(200 / step))
    assert np.mean(z[..., :-near] * z[..., near:]) / np.mean(z**2) > 0.9
    assert abs(np.mean(z[..., :-far] * z[..., far:]) / np.mean(z**2)) < 0.3
    again = result_a.sample_responses(1, seed=1)[0]  # seeded
    np.testing.assert_array_equal(again.color_fraction(lam, "G"), draws[0].color_fraction(lam, "G"))
    from matplotlib.figure import Figure

    fig = result_a.plot()
    assert isinstance(fig, Figure) and len(fig.axes) == 3


@pytest.mark.slow
def test_inputs_not_modified(small_frames, neon):
    lam, arc, cont = small_frames
    before_arc, before_cont = arc.ccd.data.copy(), cont.ccd.data.copy()
    meta_before = dict(cont.ccd.meta)
    table = Table(neon, copy=True)
    characterize_sensor(arc.ccd, cont.ccd, line_list=table, line_search=SEARCH_A2,
                        smoothing=80 * u.AA)
    np.testing.assert_array_equal(arc.ccd.data, before_arc)
    np.testing.assert_array_equal(cont.ccd.data, before_cont)
    assert dict(cont.ccd.meta) == meta_before
    np.testing.assert_array_equal(table["wavelength"], neon["wavelength"])


# ---------------------------------------------------------------------- bad input
def test_too_few_lines_for_degree(kai_sensor, kai_detector, neon):
    lam = linear_reference(800, 5000 * u.AA, 6000 * u.AA)
    arc = simulate_arc_frame(kai_sensor, lam, kai_detector,
                             lines=neon["wavelength"].quantity[[9, 17, 25]], n_rows=8, seed=5)
    with pytest.raises(CalibrationError, match="degree-3 solution needs at least 5"):
        characterize_sensor(arc.ccd, line_list=neon,
                            line_search=LineSearch(reference=[5000, 6000] * u.AA, degree=3))


@pytest.mark.slow
def test_line_list_outside_arc(small_frames):
    lam, arc, cont = small_frames
    far = Table({"wavelength": [8000.0, 8100.0, 8300.0, 8500.0, 8800.0, 9000.0] * u.AA},
                meta={"medium": "vacuum"})
    with pytest.raises(CalibrationError, match="line list covers"):
        characterize_sensor(arc.ccd, cont.ccd, line_list=far, line_search=SEARCH_A)
    # Without a reference: too few identified lines, or a solution refused as untrustworthy.
    with pytest.raises(CalibrationError, match="line list .*needs at least|check the line list "
                                               "belongs to this lamp"):
        characterize_sensor(arc.ccd, cont.ccd, line_list=far)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["saturated", "nan"])
def test_continuum_bad_columns_masked(small_frames, neon, kai_sensor, kind):
    lam, arc, cont = small_frames
    bad = cont.ccd.copy()
    value = bad.meta["SATURATE"] if kind == "saturated" else np.nan
    bad.data[:, 300:320] = value
    with pytest.warns(ColorCalWarning, match="dropped"):
        res = characterize_sensor(arc.ccd, bad, line_list=neon, line_search=SEARCH_A2)
    if kind == "nan":
        assert res.n_masked == 40  # 20 columns x 2 colour samples
    else:  # the saturated block is also a compact bright patch: masked with its margin
        assert 40 <= res.n_masked <= 100
    sel = _band(res)
    assert np.abs(res.fraction - kai_sensor.color_fraction(res.wavelength))[:, sel].max() < 0.005


def test_continuum_mostly_saturated_is_an_error(small_frames, neon):
    lam, arc, cont = small_frames
    bad = cont.ccd.copy()
    bad.data[:] = bad.meta["SATURATE"]
    with pytest.raises(FrameError, match="saturated or non-finite"):
        characterize_sensor(arc.ccd, bad, line_list=neon, line_search=SEARCH_A)


def test_shape_and_pattern_mismatch(small_frames, neon, kai_sensor, kai_detector):
    lam, arc, cont = small_frames
    other = simulate_bayer_frame(kai_sensor, lam[:1000], kai_detector, n_rows=16, seed=6)
    with pytest.raises(FrameError, match="shape"):
        characterize_sensor(arc.ccd, other.ccd, line_list=neon, line_search=SEARCH_A)
    flipped = simulate_bayer_frame(kai_sensor, lam, kai_detector, n_rows=16, pattern="GRBG",
                                   seed=7)
    with pytest.raises(FrameError, match="pattern"):
        characterize_sensor(arc.ccd, flipped.ccd, line_list=neon, line_search=SEARCH_A)


def test_argument_errors(small_frames, neon):
    lam, arc, cont = small_frames
    with pytest.raises(TypeError, match="not both"), pytest.warns(DeprecationWarning):
        characterize_sensor(arc.ccd, cont.ccd, line_list=neon, lamp=LAMP,
                            lamp_spectrum=lambda w: np.ones(w.shape))
    with pytest.raises(TypeError, match="unexpected keyword argument 'row'"):
        characterize_sensor(arc.ccd, cont.ccd, line_list=neon, row=slice(0, 8))
    with pytest.raises(TypeError, match="continuum"):
        characterize_sensor(arc.ccd, line_list=neon, lamp=LAMP)
    with pytest.raises(TypeError, match="Quantity"):
        characterize_sensor(arc.ccd, cont.ccd, line_list=neon, grid_step=5)
    with pytest.raises(TypeError, match="CCDData"):
        characterize_sensor(np.zeros((4, 4)), line_list=neon)


# ---------------------------------------------------------------------- simulator
def test_simulate_arc_frame_geometry(kai_sensor, kai_detector):
    lam = linear_reference(200, 5000 * u.AA, 5199 * u.AA)
    sim = simulate_arc_frame(kai_sensor, lam, kai_detector, lines=[5050.3, 5150.0] * u.AA,
                             psf_sigma=1.5, noise=False, n_rows=4)
    x = np.arange(200)
    prof = sim.photons
    near = np.abs(x - 50.3) < 8
    centroid = np.sum(x[near] * prof[near]) / np.sum(prof[near])
    assert centroid == pytest.approx(50.3, abs=1e-3)
    assert line_positions([5050.3] * u.AA, lam)[0] == pytest.approx(50.3)
    # Each pixel records its own colour's QE at the line wavelength (RGGB row 0: R G R G).
    data = sim.ccd.data
    qe = kai_sensor.qe(5050.3 * u.AA)  # R, G, B in table order
    red = data[0, 50] / sim.photons[50]
    green = data[0, 51] / sim.photons[51]
    assert red / green == pytest.approx(qe[0] / qe[1], rel=1e-9)
    assert sim.ccd.meta["IMAGETYP"] == "ARC"
    with pytest.raises(ValueError, match="no line"):
        simulate_arc_frame(kai_sensor, lam, lines=[8000] * u.AA)


# ---------------------------------------------------------------------- command line
@pytest.mark.slow
def test_cli_end_to_end(tmp_path, small_frames, capsys):
    lam, arc, cont = small_frames
    arc_file = write_bayer_frame(arc.ccd, tmp_path / "arc.fits")
    cont_file = write_bayer_frame(cont.ccd, tmp_path / "cont.fits")
    out, qa = tmp_path / "sensor.ecsv", tmp_path / "qa.png"
    argv = ["characterize", "--arc", str(arc_file), "--continuum", str(cont_file),
            "--lines", "neon", "--lamp-temperature", "3200K", "--reference", "4500,7200",
            "--degree", "2", "--output", str(out), "--plot", str(qa), "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["method"] == "continuum" and summary["absolute"]
    assert summary["arc"]["rms_angstrom"] < 0.05
    sensor = SensorResponse.read(out)
    assert sensor.qe_uncertainty("G") is not None
    assert qa.stat().st_size > 10000
    # An existing output is not overwritten without --overwrite.
    stamp = out.read_bytes()
    assert main(argv) == 2
    assert "exists" in capsys.readouterr().err
    assert out.read_bytes() == stamp
    assert main(argv + ["--overwrite"]) == 0
    capsys.readouterr()


def test_cli_failure_writes_nothing(tmp_path, small_frames, capsys):
    lam, arc, cont = small_frames
    arc_file = write_bayer_frame(arc.ccd, tmp_path / "arc.fits")
    far = tmp_path / "far.ecsv"
    Table({"wavelength": [8000.0, 8200.0, 8400.0, 8600.0, 8800.0] * u.AA},
          meta={"medium": "vacuum"}).write(far)
    out, qa = tmp_path / "sensor.ecsv", tmp_path / "qa.png"
    code = main(["characterize", "--arc", str(arc_file), "--lines", str(far), "--reference",
                 "4500,7200", "--output", str(out), "--plot", str(qa)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("colorcal: error:") and len(err.strip().splitlines()) == 1
    assert sorted(tmp_path.iterdir()) == sorted([arc_file, far])
    assert main(["characterize", "--arc", str(arc_file), "--lines", "neon",
                 "--lamp-temperature", "3200K", "--output", str(out)]) == 2
    assert "--continuum" in capsys.readouterr().err


@pytest.mark.slow
def test_result_type(result_a):
    assert isinstance(result_a, CharacterizationResult)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        json.dumps(result_a.summary())


def test_the_old_keywords_warn_and_characterize_alike(small_frames, neon):
    """The 0.1 keywords (the lamp's temperature, the rows, the line search) name their new
    spelling and give the same sensor."""
    from specutils_colorcal.characterize import CHARACTERIZATION_EXTRACTION, LineSearch

    lam, arc, cont = small_frames
    with pytest.warns(DeprecationWarning) as caught:
        old = characterize_sensor(arc.ccd, cont.ccd, line_list=neon, lamp_temperature=LAMP,
                                  reference=REF_A, degree=2, rows=slice(2, 14), line_fwhm=2.5)
    assert {str(w.message).split("(")[1].split("=")[0] for w in caught} == \
        {"lamp_temperature", "rows", "line_fwhm", "reference", "degree"}
    new = characterize_sensor(arc.ccd, cont.ccd, line_list=neon, lamp=LAMP,
                              line_search=LineSearch(fwhm=2.5, reference=REF_A, degree=2),
                              extraction=CHARACTERIZATION_EXTRACTION.replace(rows=slice(2, 14)))
    grid = np.linspace(4800, 7000, 23) * u.AA
    for colour in ("R", "G", "B"):
        assert_array_equal(new.sensor.color_fraction(grid, colour),
                           old.sensor.color_fraction(grid, colour))
    assert_array_equal(new.arc_solution.model.parameters, old.arc_solution.model.parameters)
