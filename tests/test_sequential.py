"""Sequential-filter mode: monochrome frames through filters inserted in turn."""

import json

import astropy.units as u
import numpy as np
import pytest
from astropy.io import fits
from astropy.nddata import CCDData
from astropy.table import Table

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.calibrate.calibrator import velocity_zero_point
from specutils_colorcal.cli import main
from specutils_colorcal.exceptions import FrameError, SensorFileError
from specutils_colorcal.sequential import sequential_cramer_rao_bound
from specutils_colorcal.sequential import FilterSet, SequentialFilterObservation
from specutils_colorcal.simulate import distorted_solutions, simulate_sequential_frames
from specutils_colorcal.solution import ColorWavelengthSolution

N_PIX = 1000
DRIFT = [1.0, 1.02, 0.98, 1.015]


@pytest.fixture(scope="module")
def filters():
    return FilterSet.broadband()


@pytest.fixture(scope="module")
def truth():
    return distorted_solutions(1, N_PIX, seed=11)[0]


@pytest.fixture(scope="module")
def calibrator(filters):
    return ColorFractionCalibrator(filters, [4700, 7000] * u.AA)


def test_noiseless_recovery_with_drift(filters, truth, calibrator):
    sim = simulate_sequential_frames(filters, truth, n_rows=16, drift=DRIFT, noise=False)
    sol = calibrator.fit(sim.observation())
    assert np.max(np.abs((sol.wavelength() - truth).to_value(u.AA))) < 1e-6
    for name, true in sim.drift.items():
        assert sol.drift[name][0] == pytest.approx(true, rel=1e-9)
    assert sol.drift["B"] == (1.0, 0.0)
    assert sol.quality["mode"] == "sequential" and sol.meta["mode"] == "sequential"


def test_drift_recovered_within_sigma_and_chi2(filters, truth, calibrator):
    sim = simulate_sequential_frames(filters, truth, n_rows=16, drift=DRIFT, seed=3)
    assert len(set(np.round(sim.exptimes.value, 6))) > 1  # unequal exposure times
    sol = calibrator.fit(sim.observation())
    for name, true in sim.drift.items():
        factor, sigma = sol.drift[name]
        if name != "B":
            assert 0 < sigma < 0.02
            assert abs(factor - true) < 3 * sigma
    # The variance model (electrons, exposure time in the weight) is consistent.
    assert sol.quality["reduced_chi2"] == pytest.approx(1.0, abs=0.06)
    zp = velocity_zero_point(sol.wavelength(), truth)
    assert abs(zp) < 4 * sol.rv_precision


def test_qa_residuals_of_four_filters_are_standard_normal(filters, truth, calibrator):
    """Four filters per column leave three residual numbers after the flux; the QA
    residual maps their chi-square to one N(0, 1) number. Taking sqrt(chi-square) kept
    every column away from zero (0.7 % of |r| < 0.3 at a reduced chi-square of 1)."""
    sim = simulate_sequential_frames(filters, truth, n_rows=16, drift=DRIFT, seed=3)
    sol = calibrator.fit(sim.observation())
    r = np.asarray(sol.samples["normalized_residual"], dtype=float)
    r = r[np.isfinite(r)]
    assert r.size > 900
    assert abs(np.mean(r)) < 4 / np.sqrt(r.size)
    assert np.std(r) == pytest.approx(1.0, abs=0.08)
    near = np.mean(np.abs(r) < 0.3)  # 23.6 % for N(0, 1)
    assert 0.19 < near < 0.28


def test_qa_top_panel_has_one_curve_per_filter(filters, truth, calibrator, tmp_path):
    """The top panel shows each filter's share of the column (observed and model), named
    by the filter; it showed one curve, the first filter's share, labelled 'B/G/R/I'.
    The shares come from the samples table and survive the file."""
    sim = simulate_sequential_frames(filters, truth, n_rows=16, drift=DRIFT, seed=3)
    sol = calibrator.fit(sim.observation())
    shares = np.asarray(sol.samples["fractions_observed"], dtype=float)
    assert shares.shape == (len(sol.samples), 4)
    np.testing.assert_allclose(np.nansum(shares, axis=1), 1.0, rtol=1e-12)
    path = tmp_path / "seq.asdf"
    sol.write(path)
    back = ColorWavelengthSolution.read(path)
    ax = back.plot().axes[0]
    lines = {line.get_label(): line for line in ax.get_lines()}
    names = list(filters.filter_names)
    assert [label for label in lines if label.endswith(" observed")] == \
        [f"{name} observed" for name in names]
    assert [label for label in lines if label.endswith(" model")] == \
        [f"{name} model" for name in names]
    model = np.asarray(sol.samples["fractions_model"], dtype=float)
    for k, name in enumerate(names):
        x, y = lines[f"{name} model"].get_data()
        order = np.argsort(np.asarray(sol.samples["x"], dtype=float))
        np.testing.assert_allclose(y, model[order, k])
    # each filter's model share peaks where that filter transmits: B bluest, I reddest
    peaks = [float(np.asarray(sol.samples["x"])[np.nanargmax(model[:, k])])
             for k in range(4)]
    assert peaks == sorted(peaks)
    assert ax.get_ylabel() == "filter fraction"


def test_without_drift_fitting_the_bias_is_visible(filters, truth, calibrator):
    sim = simulate_sequential_frames(filters, truth, n_rows=16, drift=DRIFT, noise=False)
    with pytest.warns(UserWarning):  # the fit is poor without the drift factors
        sol = ColorFractionCalibrator(filters, [4700, 7000] * u.AA, min_snr=0).fit(
            simulate_sequential_frames(filters, truth, n_rows=16, drift=DRIFT,
                                       seed=5).observation(), fit_drift=False)
    zp = velocity_zero_point(sol.wavelength(), truth)
    assert abs(zp) > 10 * sol.rv_precision
    with pytest.warns(UserWarning, match="fits the data poorly"):
        exact = calibrator.fit(sim.observation(), fit_drift=False)
    assert np.max(np.abs((exact.wavelength() - truth).to_value(u.AA))) > 0.05
    assert exact.quality["drift_fitted"] is False
    assert all(v == (1.0, 0.0) for v in exact.drift.values())


def test_bound_with_drift_is_larger(filters, truth, calibrator):
    sim = simulate_sequential_frames(filters, truth, n_rows=16, noise=False)
    with_drift = calibrator.cramer_rao_bound(sim.observation(), truth)
    without = sequential_cramer_rao_bound(calibrator, sim.observation(), truth,
                                          fit_drift=False)
    assert with_drift["rv_zero_point"] > without["rv_zero_point"] > 0 * u.m / u.s
    assert with_drift["drift_sigma"]["B"] == 0.0 and with_drift["drift_sigma"]["G"] > 0


def test_exposure_time_normalisation(filters, truth, calibrator):
    sim = simulate_sequential_frames(filters, truth, n_rows=16, seed=8)
    frames = [CCDData(f.data, unit="adu", meta={k: v for k, v in f.meta.items()
                                                if k != "EXPTIME"}) for f in sim.frames]
    obs = SequentialFilterObservation(frames, filters=filters, exptimes=sim.exptimes)
    sol = calibrator.fit(obs, fit_drift=False)
    assert sol.quality["reduced_chi2"] == pytest.approx(1.0, abs=0.06)
    assert obs.exptimes.unit == u.s


def test_dispersion_axis_0(filters, truth, calibrator):
    sim = simulate_sequential_frames(filters, truth, n_rows=8, dispersion_axis=0,
                                     drift=DRIFT, noise=False)
    sol = calibrator.fit(sim.observation(), dispersion_axis=0)
    assert np.max(np.abs((sol.wavelength() - truth).to_value(u.AA))) < 1e-6


@pytest.fixture(scope="module")
def frames(filters, truth):
    return simulate_sequential_frames(filters, truth, n_rows=8, noise=False).frames


def test_bad_shapes(frames, filters):
    bad = list(frames)
    bad[2] = CCDData(frames[2].data[:, :-1], unit="adu", meta=frames[2].meta)
    with pytest.raises(FrameError, match="differ in shape.*frame 2"):
        SequentialFilterObservation(bad, filters=filters)


def test_unknown_filter(frames, filters):
    bad = [f.copy() for f in frames]
    bad[1].meta["FILTER"] = "Halpha"
    with pytest.raises(FrameError, match="frame 1: filter 'Halpha' is not in the filter set"):
        SequentialFilterObservation(bad, filters=filters)


def test_duplicate_filter(frames, filters):
    with pytest.raises(FrameError, match="both through filter 'G'.*rejected.*co-add"):
        SequentialFilterObservation(frames, filters=filters,
                                    filter_names=["B", "G", "G", "I"])


def test_missing_exptime_and_filter(frames, filters):
    bad = [f.copy() for f in frames]
    del bad[3].meta["EXPTIME"]
    with pytest.raises(FrameError, match="frame 3 .*no EXPTIME.*exptimes="):
        SequentialFilterObservation(bad, filters=filters)
    bad = [f.copy() for f in frames]
    del bad[0].meta["FILTER"]
    with pytest.raises(FrameError, match="frame 0 has no FILTER"):
        SequentialFilterObservation(bad, filters=filters)
    with pytest.raises(FrameError, match="at least two frames"):
        SequentialFilterObservation(frames[:1], filters=filters)


def test_misaligned_frames_warn(filters, truth):
    sim = simulate_sequential_frames(filters, truth, n_rows=32, noise=False)
    shifted = list(sim.frames)
    shifted[1] = CCDData(np.roll(sim.frames[1].data, 3, axis=0), unit="adu",
                         meta=sim.frames[1].meta)
    obs = SequentialFilterObservation(shifted, filters=filters)
    with pytest.warns(UserWarning, match="not aligned"):
        obs.extract()


def test_filter_set_components_and_ecsv(tmp_path):
    trans = Table({"wavelength": np.linspace(400, 800, 41) * u.nm})
    lam = np.asarray(trans["wavelength"])
    trans["B"] = np.exp(-0.5 * ((lam - 480) / 40) ** 2)
    trans["R"] = np.exp(-0.5 * ((lam - 620) / 60) ** 2)
    qe = Table({"wavelength": [350, 600, 900] * u.nm, "qe": [0.3, 0.6, 0.2]})
    fs = FilterSet.from_components(trans, qe, name="test set")
    assert fs.qe_table("B")[8] == pytest.approx(trans["B"][8] * fs.qe(480 * u.nm, "B")
                                                / trans["B"][8], rel=1e-12)
    path = tmp_path / "filters.ecsv"
    fs.write(path)
    back = FilterSet.read(path)
    assert isinstance(back, FilterSet) and back.colors == ("B", "R")
    np.testing.assert_allclose(back.qe_table("R"), fs.qe_table("R"))
    with pytest.raises(SensorFileError, match="exactly one QE column"):
        FilterSet.from_components(trans, Table({"wavelength": [1, 2] * u.um, "a": [1, 1],
                                                "b": [1, 1]}))


def test_calibrator_accepts_filter_set_but_bayer_frame_needs_rgb(filters):
    from specutils_colorcal.simulate import simulate_bayer_frame

    other = FilterSet(filters.wavelength, {f"F{i}": filters.qe_table(c)
                                           for i, c in enumerate(filters.colors)})
    cal = ColorFractionCalibrator(other, [4700, 7000] * u.AA)
    sim = simulate_bayer_frame(SensorResponse.builtin("kai11002-like"),
                               distorted_solutions(1, 200, seed=1)[0], n_rows=8, seed=1)
    with pytest.raises(SensorFileError, match="needed for a Bayer"):
        cal.fit(sim.ccd)


def test_solution_roundtrip_keeps_drift(filters, truth, calibrator, tmp_path):
    sim = simulate_sequential_frames(filters, truth, n_rows=8, drift=DRIFT, noise=False)
    sol = calibrator.fit(sim.observation())
    sol.write(tmp_path / "s.asdf")
    back = ColorWavelengthSolution.read(tmp_path / "s.asdf")
    assert back.drift.keys() == sol.drift.keys()
    assert back.drift["G"][0] == pytest.approx(1.02)


def _write_frames(tmp_path, filters, truth):
    sim = simulate_sequential_frames(filters, truth, n_rows=16, drift=DRIFT, seed=21)
    paths = []
    for frame in sim.frames:
        header = fits.Header()
        for key, value in frame.meta.items():
            header[key] = value
        path = tmp_path / f"frame_{frame.meta['FILTER']}.fits"
        fits.PrimaryHDU(frame.data.astype(np.float32), header=header).writeto(path)
        paths.append(str(path))
    fpath = tmp_path / "filters.ecsv"
    filters.write(fpath)
    return sim, paths, str(fpath)


def test_cli_end_to_end(tmp_path, capsys, filters, truth):
    sim, paths, fpath = _write_frames(tmp_path, filters, truth)
    out = tmp_path / "solution.asdf"
    status = main(["calibrate", *paths, "--filters", fpath, "--reference", "4700,7000",
                   "--rows", "0:16", "--output", str(out), "--json"])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    result = json.loads(captured.out)
    assert result["mode"] == "sequential"
    assert set(result["drift"]) == {"B", "G", "R", "I"}
    g = result["drift"]["G"]
    assert abs(g["factor"] - 1.02) < 4 * g["sigma"]
    sol = ColorWavelengthSolution.read(out)
    assert sol.meta["mode"] == "sequential"
    assert abs(velocity_zero_point(sol.wavelength(), truth)) < 5 * sol.rv_precision
    # Text output and refusal to overwrite.
    status = main(["calibrate", *paths, "--filters", fpath, "--reference", "4700,7000",
                   "--output", str(out)])
    assert status == 2 and "exists" in capsys.readouterr().err


def test_cli_errors(tmp_path, capsys, filters, truth):
    sim, paths, fpath = _write_frames(tmp_path, filters, truth)
    status = main(["calibrate", paths[0], "--filters", fpath, "--reference", "4700,7000"])
    err = capsys.readouterr().err
    assert status == 2 and "at least two frames" in err and err.count("\n") == 1
    status = main(["calibrate", paths[0], paths[0], "--filters", fpath,
                   "--reference", "4700,7000"])
    err = capsys.readouterr().err
    assert status == 2 and "given twice" in err  # one exposure twice, refused first
    status = main(["calibrate", *paths, "--reference", "4700,7000"])
    assert status == 2 and "--sensor" in capsys.readouterr().err


def test_qa_of_a_table_without_filter_shares(filters, truth, calibrator):
    """Samples tables of earlier releases have only the first share: the figure still
    draws it; the share columns must come together, each (rows, samples per column)."""
    sim = simulate_sequential_frames(filters, truth, n_rows=16, drift=DRIFT, seed=3)
    sol = calibrator.fit(sim.observation())
    old = sol.samples
    old.remove_columns(["fractions_observed", "fractions_model"])
    legacy = ColorWavelengthSolution(sol.model, sol.covariance, n_pixels=sol.n_pixels,
                                     samples=old, reference_model=sol.reference_model)
    labels = [line.get_label() for line in legacy.plot().axes[0].get_lines()]
    assert labels == ["B / (B + G + R + I) observed", "B / (B + G + R + I) model"]
    half = sol.samples
    half.remove_column("fractions_model")
    with pytest.raises(ValueError, match="must come together"):
        ColorWavelengthSolution(sol.model, sol.covariance, n_pixels=sol.n_pixels,
                                samples=half)
