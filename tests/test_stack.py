"""Registered co-adds (`stack_frames`, ``colorcal stack``) and SER videos on the command
line: whole-CFA-period shifts, bad frames rejected with their reasons, the sum's noise
keywords, the solution of a stack against the joint fit of its frames, and a video given
to calibrate, batch, badpix and characterize."""

import json
import logging

import astropy.units as u
import numpy as np
import pytest
from astropy.io import fits
from astropy.nddata import CCDData
from astropy.time import Time

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.cli import main
from specutils_colorcal.detector import Detector, frame_noise_model
from specutils_colorcal.exceptions import FrameError
from specutils_colorcal.fit.zero_point import velocity_zero_point
from specutils_colorcal.frames import read_reduced_frame, stack_frames, write_ser
from specutils_colorcal.frames.ser import read_ser
from specutils_colorcal.simulate import simulate_bayer_frame
from specutils_colorcal.solution import ColorWavelengthSolution

N_COLS, N_ROWS, N_FRAMES = 400, 96, 10
DETECTOR = Detector(gain=2.0, read_noise=6.0, well_depth=30000.0, bits=16)
PEDESTAL = 100.0
START = Time("2024-02-10T20:00:00", scale="utc")


@pytest.fixture(scope="module")
def sensor():
    return SensorResponse.builtin("nikon-d5100")


@pytest.fixture(scope="module")
def truth():
    x = np.arange(N_COLS)
    return (4720.0 + 5.6 * x + 3e-4 * (x - 200.0) ** 2) * u.AA


@pytest.fixture(scope="module")
def cal(sensor):
    return ColorFractionCalibrator(sensor, [4700, 7000] * u.AA)


def _cube(sensor, truth, n=N_FRAMES, *, seed=0, jitter=3.0, fill=0.25):
    """(uint16 frames as a camera records them, the true trace centres)."""
    rng = np.random.default_rng(seed)
    centres = 48.0 + rng.uniform(-jitter, jitter, n)
    frames = []
    for i, c in enumerate(centres):
        sim = simulate_bayer_frame(sensor, truth, DETECTOR, n_rows=N_ROWS, trace_sigma=2.5,
                                   trace_center=lambda x, c=c: c + 0.004 * (x - 200),
                                   temperature=3200 * u.K, fill_fraction=fill,
                                   seed=1000 * seed + i, pedestal=PEDESTAL)
        frames.append(np.rint(np.asarray(sim.ccd.data) + PEDESTAL))
    return np.clip(frames, 0, 65535).astype(np.uint16), centres


def _ccd(data, i=0):
    return CCDData(np.asarray(data, float), unit="adu",
                   meta={"BAYERPAT": "RGGB", "GAIN": DETECTOR.gain,
                         "RDNOISE": DETECTOR.read_noise, "SATURATE": 65535, "EXPTIME": 0.5,
                         "FILENAME": f"f{i}.fits",
                         "DATE-OBS": (START + i * u.s).isot, "MJD-OBS": (START + i * u.s).mjd})


@pytest.fixture(scope="module")
def jittered(sensor, truth):
    cube, centres = _cube(sensor, truth, seed=3)
    return [_ccd(frame, i) for i, frame in enumerate(cube)], centres


def test_frames_move_by_whole_cfa_periods_and_add_exactly(jittered):
    frames, centres = jittered
    result = stack_frames(frames)
    table = result.table
    np.testing.assert_allclose(table["offset"], centres - np.median(centres), atol=0.15)
    shifts = np.asarray(table["shift"])
    assert np.all(shifts % 2 == 0) and np.ptp(shifts) >= 2  # some frames moved
    np.testing.assert_array_equal(shifts, 2 * np.rint(table["offset"] / 2))
    expected = sum(np.asarray(f.data)[20 + s] for f, s in zip(frames, shifts))
    np.testing.assert_array_equal(result.ccd.data[20], expected)  # no interpolation
    assert result.ccd.meta["BAYERPAT"] == "RGGB" and result.n_combined == N_FRAMES
    edge = max(abs(int(s)) for s in shifts)
    assert result.ccd.mask[:edge].all() and not result.ccd.mask[edge:-edge].any()


def test_the_sum_carries_the_noise_model_and_dates(jittered):
    frames, _ = jittered
    meta = stack_frames(frames).ccd.meta
    n = N_FRAMES
    assert meta["NCOMBINE"] == n and meta["COMBTYPE"] == "sum" and meta["GAIN"] == 2.0
    rn = np.sqrt(6.0**2 + (1 - 1 / n) * 2.0**2 / 12)
    assert meta["RDNOISE"] == pytest.approx(rn, rel=1e-12)
    assert meta["EXPTIME"] == pytest.approx(0.5 * n) and meta["SATURATE"] == n * 65535
    gain, read_noise, saturation = frame_noise_model(CCDData([[0.0]], unit="adu", meta=meta))
    # the calibrator's per-pixel variance of the sum = that of N frames, each rounded
    assert read_noise**2 / gain**2 + 1 / 12 == pytest.approx(n * (6.0**2 / 4.0 + 1 / 12))
    assert meta["DATE-OBS"] == frames[0].meta["DATE-OBS"]
    assert meta["DATE-END"] == frames[-1].meta["DATE-OBS"]
    mid = START + (np.arange(n).mean() + 0.25) * u.s
    assert abs((Time(meta["DATE-AVG"]) - mid).sec) < 1e-3


def test_a_stack_gives_the_joint_fit_of_its_frames(jittered, cal, truth):
    """Same solution within its sigma, sigma within 10 % (the stack's flux is one per
    position, the joint fit's one per frame and position)."""
    frames, _ = jittered
    stacked = cal.fit(stack_frames(frames).ccd)
    joint = cal.fit(frames)
    s_stack = stacked.rv_precision.to_value(u.m / u.s)
    s_joint = joint.rv_precision.to_value(u.m / u.s)
    assert s_stack == pytest.approx(s_joint, rel=0.10)
    gap = velocity_zero_point(stacked.wavelength(), joint.wavelength()).to_value(u.m / u.s)
    assert abs(gap) < s_stack
    assert stacked.has_spectrum  # one frame: its spectrum comes with it


def test_bad_frames_are_rejected_with_their_reasons(jittered, caplog):
    frames, _ = jittered
    frames = list(frames)
    cloud = _ccd(frames[2].data * 0.4 + 60, 2)  # clouds: 40 % of the light
    satellite = _ccd(frames[5].data, 5)
    satellite.data[30:70, 100:105] += 800.0  # a streak across the trace
    lost = _ccd(np.roll(frames[7].data, 24, axis=0), 7)  # the trace 24 rows away
    streak = _ccd(frames[8].data, 8)
    streak.data[:, 300:303] += 400.0  # along a column: as much beside the trace as under it
    frames[2], frames[5], frames[7], frames[8] = cloud, satellite, lost, streak
    with caplog.at_level(logging.INFO, logger="specutils_colorcal.frames.stack"):
        result = stack_frames(frames)
    reasons = dict(result.rejected)
    assert set(reasons) == {"f2.fits", "f5.fits", "f7.fits", "f8.fits"}
    assert reasons["f2.fits"].startswith("flux 4") and "clouds" in reasons["f2.fits"]
    assert "columns" in reasons["f5.fits"] and "satellite" in reasons["f5.fits"]
    assert "max_shift" in reasons["f7.fits"]
    assert reasons["f8.fits"].startswith("background in columns 300-349")
    assert result.ccd.meta["NCOMBINE"] == N_FRAMES - 4 and result.ccd.meta["NREJECT"] == 4
    history = " ".join(str(h) for h in result.ccd.meta["HISTORY"])
    assert "rejected f5.fits" in history
    assert sum("rejected" in r.message for r in caplog.records) == 4


def test_unregistered_and_selected_frames(jittered):
    frames, _ = jittered
    result = stack_frames(frames, register=False, select="2:6")
    np.testing.assert_array_equal(result.ccd.data, sum(np.asarray(f.data) for f in frames[2:6]))
    assert list(result.table["frame"]) == [f"f{i}.fits" for i in range(2, 6)]
    calls = []
    stack_frames(frames[:3], progress=lambda done, total: calls.append((done, total)))
    assert calls[-1] == (6, 6) and len(calls) == 6


def test_frames_that_cannot_be_stacked_are_refused(jittered):
    frames, _ = jittered
    other = _ccd(frames[1].data)
    other.meta["GAIN"] = 1.0
    with pytest.raises(FrameError, match="GAIN 1.0, the first frame 2.0"):
        stack_frames([frames[0], other])
    small = _ccd(frames[1].data[:80])
    with pytest.raises(FrameError, match="shape"):
        stack_frames([frames[0], small], register=False)
    flat = [_ccd(np.full((N_ROWS, N_COLS), 100.0)) for _ in range(2)]
    with pytest.raises(FrameError, match="no trace found.*--no-register"):
        stack_frames(flat)
    with pytest.raises(TypeError, match="SER video"):
        stack_frames(frames[0])
    with pytest.raises(ValueError, match="max_shift"):
        stack_frames(frames, max_shift=-1)


@pytest.fixture(scope="module")
def video(tmp_path_factory, sensor, truth):
    """A SER video of the jittered frames (big-endian, the flag as the specification has
    it) and the same frames as FITS files."""
    root = tmp_path_factory.mktemp("video")
    cube, _ = _cube(sensor, truth, seed=5)
    times = START + np.arange(len(cube)) * 0.5 * u.s
    path = write_ser(root / "star.ser", cube, pattern="RGGB", bit_depth=16, byteorder="big",
                     endian_flag=0, timestamps=times, instrument="ASI462MC")
    fits_paths = []
    for i, frame in enumerate(cube):
        header = fits.Header({"BAYERPAT": "RGGB", "BUNIT": "adu", "SATURATE": 65535,
                              "GAIN": 2.0, "RDNOISE": 6.0, "EXPTIME": 0.5,
                              "DATE-OBS": times[i].isot, "MJD-OBS": times[i].mjd})
        fits_paths.append(root / f"frame{i:02d}.fits")
        fits.PrimaryHDU(frame, header).writeto(fits_paths[-1])
    return path, fits_paths, cube


def test_a_video_stacks_like_its_frames(video):
    path, fits_paths, cube = video
    keywords = {"GAIN": 2.0, "RDNOISE": 6.0, "EXPTIME": 0.5}
    from_video = stack_frames(path, keywords=keywords)
    from_fits = stack_frames(fits_paths)
    np.testing.assert_array_equal(from_video.ccd.data, from_fits.ccd.data)
    np.testing.assert_array_equal(from_video.table["shift"], from_fits.table["shift"])
    for key in ("NCOMBINE", "RDNOISE", "GAIN", "EXPTIME", "SATURATE", "DATE-AVG"):
        assert from_video.ccd.meta[key] == pytest.approx(from_fits.ccd.meta[key]) \
            if key != "DATE-AVG" else \
            abs((Time(from_video.ccd.meta[key]) - Time(from_fits.ccd.meta[key])).sec) < 1e-3
    assert from_video.table["frame"][3] == "star.ser[3]"
    with read_ser(path) as opened:  # a SerVideo is taken as it is
        assert stack_frames(opened, select="0:4", register=False).n_combined == 4


def _solution(path):
    return ColorWavelengthSolution.read(path)


def test_calibrate_a_video_equals_calibrate_of_its_frames_stacked(video, tmp_path, capsys):
    path, fits_paths, _ = video
    common = ["--sensor", "nikon-d5100", "--reference", "4700,7000"]
    stack_path = tmp_path / "stack.fits"
    assert main(["stack", *map(str, fits_paths), "--output", str(stack_path),
                 "--table", str(tmp_path / "frames.ecsv")]) == 0
    out = capsys.readouterr().out
    assert f"stacked {len(fits_paths)} of {len(fits_paths)} frames" in out
    assert main(["calibrate", str(stack_path), *common,
                 "--output", str(tmp_path / "a.asdf")]) == 0
    assert main(["calibrate", str(path), *common, "--gain", "2", "--read-noise", "6",
                 "--exptime", "0.5", "--output", str(tmp_path / "b.asdf"), "--json"]) == 0
    a, b = _solution(tmp_path / "a.asdf"), _solution(tmp_path / "b.asdf")
    np.testing.assert_allclose(a.wavelength().value, b.wavelength().value, rtol=0, atol=1e-9)
    assert a.rv_precision.to_value(u.m / u.s) == pytest.approx(
        b.rv_precision.to_value(u.m / u.s), rel=1e-9)


def test_stack_command_on_a_video(video, tmp_path, capsys):
    path = video[0]
    out_path = tmp_path / "s.fits"
    assert main(["stack", str(path), "--frames", "2:8", "--gain", "2", "--output",
                 str(out_path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["n_frames"] == 6 and report["n_combined"] == 6 and report["rejected"] == []
    header = fits.getheader(out_path)
    assert header["NCOMBINE"] == 6 and header["GAIN"] == 2.0 and header["INSTRUME"] == "ASI462MC"
    assert main(["stack", str(path), str(path), "--output", str(tmp_path / "x.fits")]) == 2
    assert "one SER video" in capsys.readouterr().err
    assert main(["stack", str(path), "--output", str(out_path)]) == 2  # exists
    capsys.readouterr()


def test_a_video_with_a_bias_video_is_reduced_frame_by_frame(video, tmp_path):
    path, _, cube = video
    bias = write_ser(tmp_path / "bias.ser", np.full((3,) + cube.shape[1:], 90, np.uint16),
                     bit_depth=16)
    reduced = read_reduced_frame(path, bias=bias, keywords={"GAIN": 2.0})
    raw = read_reduced_frame(path, keywords={"GAIN": 2.0})
    good = ~(reduced.mask | raw.mask)
    n = reduced.meta["NCOMBINE"]
    np.testing.assert_allclose(reduced.data[good], raw.data[good] - n * 90.0)
    part = read_reduced_frame(path, rows=slice(40, 60), select="0:4", keywords={"GAIN": 2.0})
    assert part.shape == (20, N_COLS) and part.meta["CROPY0"] == 40
    assert part.meta["NCOMBINE"] == 4
    with pytest.raises(ValueError, match="frames of a SER video"):
        read_reduced_frame(video[1][0], select="0:4")


def test_batch_takes_a_video(video, tmp_path, capsys):
    path = video[0]
    status = main(["batch", str(path), "--sensor", "nikon-d5100", "--reference", "4700,7000",
                   "--output-dir", str(tmp_path / "out"), "--serial", "--gain", "2",
                   "--read-noise", "6", "--frames", "0:6", "--json"])
    out, err = capsys.readouterr()
    report = json.loads(out)
    assert status == 0 and report["n_ok"] == 1


def test_badpix_takes_a_video_of_darks(tmp_path, capsys):
    rng = np.random.default_rng(2)
    darks = np.clip(rng.normal(200, 4, (8, 32, 48)), 0, None).astype(np.uint16)
    darks[:, 5, 7] += 900
    path = write_ser(tmp_path / "darks.ser", darks, bit_depth=12)
    assert main(["badpix", str(path), "--output", str(tmp_path / "mask.fits"),
                 "--frames", "0:5", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["n_darks"] == 5 and report["n_bad"] == 1
    assert fits.getdata(tmp_path / "mask.fits")[5, 7] == 1


def test_characterize_reads_a_lamp_video_as_its_sum(tmp_path):
    from specutils_colorcal.cli.characterize import _read_lamp

    cube = np.arange(3 * 8 * 10, dtype=np.uint16).reshape(3, 8, 10)
    path = write_ser(tmp_path / "arc.ser", cube, pattern="BGGR", bit_depth=12)
    ccd = _read_lamp(str(path), dict(pattern=None, bias=None, dark=None, mask=None))
    np.testing.assert_array_equal(ccd.data, cube.sum(axis=0))
    assert ccd.meta["BAYERPAT"] == "BGGR" and ccd.meta["NCOMBINE"] == 3
