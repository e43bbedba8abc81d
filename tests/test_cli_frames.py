"""Raw frames on the command line: bias, dark, flat, mask, PEDESTAL, stacks, badpix,
wrong patterns - what a user with camera files runs, end to end."""

import json

import astropy.units as u
import numpy as np
import pytest
from astropy.io import fits
from astropy.nddata import CCDData

from specutils_colorcal import SensorResponse
from specutils_colorcal.frames.calibration import read_mask, read_reduced_frame
from specutils_colorcal.cli import main
from specutils_colorcal.detector import Detector
from specutils_colorcal.frames.io import read_bayer_frame
from specutils_colorcal.fit.zero_point import velocity_zero_point
from specutils_colorcal.frames.reduce import bad_pixel_mask, reduce_frame, remove_pedestal
from specutils_colorcal.simulate import simulate_bayer_frame
from specutils_colorcal.solution import ColorWavelengthSolution

N_COLS, N_ROWS = 800, 96
BIAS_LEVEL, DARK_RATE = 1000.0, 2.0  # ADU, ADU per second
EXPTIME = 30.0
HOT = [(40, 101), (51, 333), (47, 600)]  # (row, column) of hot pixels, in the trace
DETECTOR = Detector(gain=2.0, read_noise=6.0, well_depth=30000.0, bits=16)
REFERENCE = "4700,7000"


@pytest.fixture(scope="module")
def sensor():
    return SensorResponse.builtin("nikon-d5100")


@pytest.fixture(scope="module")
def truth():
    x = np.arange(N_COLS)
    return (4705.0 + 2.86 * x + 2e-5 * (x - 400.0) ** 2) * u.AA


def _raw(sim_data, rng, *, exptime=EXPTIME, hot=True):
    """A camera's raw frame: signal + bias level + dark current (+ hot pixels) as uint16."""
    data = sim_data + BIAS_LEVEL + DARK_RATE * exptime + rng.normal(0, 1.0, sim_data.shape)
    if hot:
        for r, c in HOT:
            data[r, c] += 3000.0 * exptime / EXPTIME
    return np.clip(np.rint(data), 0, 65535).astype(np.uint16)


def _header(**extra):
    hdr = fits.Header({"BAYERPAT": "RGGB", "GAIN": DETECTOR.gain,
                       "RDNOISE": DETECTOR.read_noise, "BUNIT": "adu"})
    hdr.update(extra)
    return hdr


@pytest.fixture(scope="module")
def camera_files(tmp_path_factory, sensor, truth):
    """Raw light frames, a master bias, a master dark (bias removed, 60 s) and darks."""
    root = tmp_path_factory.mktemp("camera")
    rng = np.random.default_rng(7)
    paths = {"lights": []}
    for i in range(4):
        sim = simulate_bayer_frame(sensor, truth, DETECTOR, n_rows=N_ROWS, seed=100 + i,
                                   trace_sigma=3.0, temperature=3200 * u.K, pedestal=100.0)
        path = root / f"light{i}.fits"
        fits.PrimaryHDU(_raw(np.asarray(sim.ccd.data), rng),
                        _header(EXPTIME=EXPTIME, SATURATE=65535)).writeto(path)
        paths["lights"].append(path)
    bias = BIAS_LEVEL + rng.normal(0, 0.3, (N_ROWS, N_COLS))
    paths["bias"] = root / "bias.fits"
    fits.PrimaryHDU(bias, fits.Header({"BUNIT": "adu"})).writeto(paths["bias"])
    dark = np.full((N_ROWS, N_COLS), DARK_RATE * 60.0)
    for r, c in HOT:
        dark[r, c] += 6000.0  # the hot pixels, at 60 s
    paths["dark"] = root / "dark.fits"
    fits.PrimaryHDU(dark, fits.Header({"BUNIT": "adu", "EXPTIME": 60.0})).writeto(
        paths["dark"])
    paths["darks"] = []
    for i in range(5):
        data = rng.normal(BIAS_LEVEL + DARK_RATE * 60, 3.0, (N_ROWS, N_COLS))
        for r, c in HOT:
            data[r, c] += 6000.0
        path = root / f"dark{i}.fits"
        fits.PrimaryHDU(data.astype(np.float32), _header(EXPTIME=60.0)).writeto(path)
        paths["darks"].append(path)
    return paths


def run(capsys, *argv):
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


# ---------------------------------------------------------------------------- library
def test_remove_pedestal_handles_both_sign_conventions():
    for value in (-100, 100):
        frame = CCDData(np.array([[150.0]]), unit="adu",
                        meta={"PEDESTAL": value, "LINLIMIT": 40000.0})
        out = remove_pedestal(frame)
        assert out.data[0, 0] == 50.0 and out.meta["LINLIMIT"] == 39900.0
        assert out.meta["PEDESTAL"] == 0
        assert frame.data[0, 0] == 150.0  # the input is untouched
    assert remove_pedestal(remove_pedestal(frame)).data[0, 0] == 50.0  # never twice


def test_read_bayer_frame_removes_pedestal(tmp_path):
    path = tmp_path / "f.fits"
    fits.PrimaryHDU(np.full((4, 4), 140, np.uint16),
                    _header(PEDESTAL=-100, SATURATE=65535)).writeto(path)
    ccd = read_bayer_frame(path)
    assert np.all(ccd.data == 40.0) and ccd.meta["SATURATE"] == 65435.0


def test_reduce_frame_has_ccdproc_semantics_without_wraparound():
    raw = CCDData(np.array([[990, 1100]], np.uint16), unit="adu",
                  meta={"BAYERPAT": "RGGB", "EXPTIME": 10.0})
    bias = CCDData(np.full((1, 2), 1000.0), unit="adu")
    dark = CCDData(np.array([[20.0, 40.0]]), unit="adu", meta={"EXPTIME": 20.0})
    out = reduce_frame(raw, bias=bias, dark=dark)
    np.testing.assert_allclose(out.data, [[-20.0, 80.0]])  # below zero, not 65516
    assert raw.data.dtype == np.uint16 and raw.data[0, 0] == 990


def test_reduce_frame_errors_name_the_fix():
    raw = CCDData(np.ones((2, 2)), unit="adu", meta={"BAYERPAT": "RGGB"})
    with pytest.raises(ValueError, match="EXPTIME"):
        reduce_frame(raw, dark=CCDData(np.ones((2, 2)), unit="adu"))
    with pytest.raises(ValueError, match="same binning"):
        reduce_frame(raw, bias=CCDData(np.ones((2, 4)), unit="adu"))
    with pytest.raises(u.UnitsError, match="electron"):
        reduce_frame(raw, bias=CCDData(np.ones((2, 2)), unit="electron"))


def test_bad_pixel_mask_finds_hot_and_noisy_pixels(camera_files):
    darks = [read_bayer_frame(p) for p in camera_files["darks"]]
    mask = bad_pixel_mask(darks)
    assert all(mask[r, c] for r, c in HOT)
    assert mask.sum() == len(HOT)
    # a flickering pixel: normal level, large scatter between the darks
    noisy = [d.copy() for d in darks]
    for i, d in enumerate(noisy):
        d.data[10, 10] += 200.0 * (-1) ** i
    assert bad_pixel_mask(noisy)[10, 10] and not bad_pixel_mask(darks)[10, 10]


# ---------------------------------------------------------------------------- CLI
def test_badpix_writes_a_mask_that_calibrate_reads(tmp_path, capsys, camera_files):
    out = tmp_path / "mask.fits"
    status, stdout, err = run(capsys, "badpix", *camera_files["darks"], "--output", out,
                              "--json")
    assert status == 0, err
    assert json.loads(stdout)["n_bad"] == len(HOT)
    mask = read_mask(out)
    assert mask.shape == (N_ROWS, N_COLS) and all(mask[r, c] for r, c in HOT)
    status, _, err = run(capsys, "badpix", *camera_files["darks"], "--output", out)
    assert status == 2 and "--overwrite" in err


def test_calibrate_raw_frame_with_bias_dark_and_mask(tmp_path, capsys, camera_files, truth):
    mask = tmp_path / "mask.fits"
    assert run(capsys, "badpix", *camera_files["darks"], "--output", mask)[0] == 0
    out = tmp_path / "sol.asdf"
    status, stdout, err = run(
        capsys, "calibrate", camera_files["lights"][0], "--sensor", "nikon-d5100",
        "--reference", REFERENCE, "--bias", camera_files["bias"], "--dark",
        camera_files["dark"], "--mask", mask, "--output", out, "--json")
    assert status == 0, err
    result = json.loads(stdout)
    assert result["excluded"]["masked"] == len(HOT)
    sol = ColorWavelengthSolution.read(out)
    error = velocity_zero_point(sol.wavelength(), truth)
    assert abs(error) < 4 * sol.rv_precision
    # without the bias and dark the frame holds a 1060 ADU offset: the sidebands take it
    status, stdout, err = run(capsys, "calibrate", camera_files["lights"][0], "--sensor",
                              "nikon-d5100", "--reference", REFERENCE, "--mask", mask,
                              "--json")
    assert status == 0, err
    unbiased = json.loads(stdout)
    assert abs(unbiased["zero_point_m_s"] - error.to_value(u.m / u.s)) \
        < 2 * unbiased["rv_precision_m_s"]
    # with the background turned off the fit fails, and says what to do
    status, stdout, err = run(capsys, "calibrate", camera_files["lights"][0], "--sensor",
                              "nikon-d5100", "--reference", REFERENCE, "--background",
                              "none")
    assert status == 2
    assert "No background was subtracted" in err and "--bias" in err


def test_calibrate_text_output_names_exclusions_and_background(capsys, camera_files):
    status, stdout, err = run(capsys, "calibrate", camera_files["lights"][0], "--sensor",
                              "nikon-d5100", "--reference", REFERENCE, "--bias",
                              camera_files["bias"], "--dark", camera_files["dark"])
    assert status == 0, err
    assert "trace pixels excluded" in stdout and "rejected" in stdout
    assert "background (sidebands" in stdout


def test_hot_pixels_are_rejected_without_a_mask(capsys, camera_files):
    status, stdout, err = run(capsys, "calibrate", camera_files["lights"][0], "--sensor",
                              "nikon-d5100", "--reference", REFERENCE, "--bias",
                              camera_files["bias"], "--json")
    assert status == 0, err
    assert json.loads(stdout)["excluded"]["rejected"] >= len(HOT)


def test_calibrate_stacks_several_frames(tmp_path, capsys, camera_files):
    common = ("--sensor", "nikon-d5100", "--reference", REFERENCE, "--bias",
              camera_files["bias"], "--dark", camera_files["dark"], "--json")
    status, single, err = run(capsys, "calibrate", camera_files["lights"][0], *common)
    assert status == 0, err
    status, stacked, err = run(capsys, "calibrate", *camera_files["lights"], *common)
    assert status == 0, err
    ratio = json.loads(single)["rv_precision_m_s"] / json.loads(stacked)["rv_precision_m_s"]
    assert ratio == pytest.approx(2.0, rel=0.15)


def test_wrong_bayerpat_names_the_pattern_that_fits(tmp_path, capsys, camera_files):
    status, _, err = run(capsys, "calibrate", camera_files["lights"][0], "--sensor",
                         "nikon-d5100", "--reference", REFERENCE, "--bias",
                         camera_files["bias"], "--pattern", "GBRG")
    assert status == 2
    assert "colours fit RGGB" in err and "--pattern RGGB" in err
    assert err.count("\n") == 1
    status, stdout, err = run(capsys, "calibrate", camera_files["lights"][0], "--sensor",
                              "nikon-d5100", "--reference", REFERENCE, "--bias",
                              camera_files["bias"], "--pattern", "auto", "--json")
    assert status == 0, err
    assert json.loads(stdout)["pattern"] == "RGGB"


def test_linearity_limit_option_excludes_pixels(camera_files):
    frame = read_reduced_frame(camera_files["lights"][0], bias=camera_files["bias"],
                               linearity_limit=5000.0)
    assert frame.meta["LINLIMIT"] == 5000.0
    bright = int(np.sum(frame.data >= 5000.0))
    assert bright > 0


def test_calibration_options_are_refused_in_sequential_mode(capsys, camera_files):
    status, _, err = run(capsys, "calibrate", *camera_files["lights"][:2], "--filters",
                         "x.ecsv", "--reference", REFERENCE, "--bias", camera_files["bias"])
    assert status == 2 and "--bias does not apply" in err


def test_batch_applies_calibration_frames(tmp_path, capsys, camera_files):
    status, stdout, err = run(capsys, "batch", *camera_files["lights"][:2], "--sensor",
                              "nikon-d5100", "--reference", REFERENCE, "--output-dir",
                              tmp_path / "out", "--serial", "--bias", camera_files["bias"],
                              "--dark", camera_files["dark"], "--json")
    assert status == 0, err
    assert json.loads(stdout)["n_ok"] == 2
    sol = ColorWavelengthSolution.read(tmp_path / "out" / "light0.asdf")
    assert sol.quality["excluded"]["rejected"] < 50
