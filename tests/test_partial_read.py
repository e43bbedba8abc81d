"""Reading only the rows the calibrator uses (`specutils_colorcal.frames.partial`): the
same solution as of the whole frame, fewer rows read, no HDU's pixels loaded whole."""

import astropy.units as u
import numpy as np
import pytest
from astropy.io import fits

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.frames.calibration import read_reduced_frame
from specutils_colorcal.detector import KAI11002
from specutils_colorcal.extract import ExtractionOptions
from specutils_colorcal.extract.trace import TraceFit, find_trace, find_trace_in_rows
from specutils_colorcal.frames.io import read_bayer_frame
from specutils_colorcal.frames.partial import read_for_fit
from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame

N_COLS, N_ROWS, TRACE_ROWS, Y0 = 600, 3000, 48, 1500


@pytest.fixture(scope="module")
def frame_path(tmp_path_factory):
    """A tall uint16 frame (3000 rows), a tilted trace at rows ~1500, PEDESTAL, a hot pixel."""
    sensor = SensorResponse.builtin("kai11002-like")
    truth = distorted_solutions(1, N_COLS, seed=5)[0]
    sim = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=TRACE_ROWS, seed=5,
                               trace_center=lambda x: 23.0 + 0.0005 * x)
    data = np.full((N_ROWS, N_COLS), 100.0)
    data[Y0:Y0 + TRACE_ROWS] += np.asarray(sim.ccd.data)
    data[40, 17] = 65535  # a hot pixel far from the trace
    header = fits.Header({"BAYERPAT": "RGGB", "GAIN": KAI11002.gain, "RDNOISE": KAI11002.read_noise,
                          "BUNIT": "adu", "PEDESTAL": 100, "SATURATE": 60000})
    path = tmp_path_factory.mktemp("partial") / "tall.fits"
    fits.PrimaryHDU(np.clip(np.rint(data), 0, 65535).astype(np.uint16), header).writeto(path)
    return path


@pytest.fixture(scope="module")
def calibrator():
    return ColorFractionCalibrator("kai11002-like", [4700, 7000] * u.AA)


def _same_solution(a, b):
    np.testing.assert_allclose(a.wavelength().value, b.wavelength().value, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.wavelength_uncertainty().value,
                               b.wavelength_uncertainty().value, rtol=1e-9)
    assert a.meta["window"] == b.meta["window"]
    back_a, back_b = dict(a.meta["background"]), dict(b.meta["background"])
    for key in ("level", "sigma"):
        for colour, value in back_a.pop(key, {}).items():
            assert back_b[key].pop(colour) == pytest.approx(value, rel=1e-9, abs=1e-12)
        back_b.pop(key, None)
    assert back_a == back_b  # method, sidebands, gap, width


def test_trace_found_from_a_few_rows_is_the_whole_frames(frame_path, calibrator):
    whole = read_reduced_frame(frame_path)
    frame, rows, trace = read_for_fit(frame_path, calibrator)
    assert rows is None and isinstance(trace, TraceFit)
    start = frame.meta["CROPY0"]
    assert frame.shape[0] < N_ROWS // 2 and start % 2 == 0  # fewer rows, pattern kept
    _same_solution(calibrator.fit(whole), calibrator.fit(frame, trace=trace))


def test_fixed_rows_read_with_their_sidebands_only(frame_path, calibrator):
    rows = slice(Y0 + 4, Y0 + TRACE_ROWS - 4)
    frame, local, trace = read_for_fit(frame_path, calibrator, rows=rows)
    assert trace is None and frame.shape[0] < N_ROWS // 2
    assert local == slice(rows.start - frame.meta["CROPY0"], rows.stop - frame.meta["CROPY0"])
    whole = calibrator.fit(read_reduced_frame(frame_path), rows=rows)
    part = calibrator.fit(frame, rows=local)
    _same_solution(whole, part)
    assert part.meta["window"] == f"rows {rows.start}:{rows.stop}"


def test_a_stack_takes_the_trace_found_in_each_frame(frame_path, calibrator):
    read = [read_for_fit(frame_path, calibrator) for _ in range(2)]
    stacked = calibrator.fit([f for f, _, _ in read], trace=[t for _, _, t in read])
    whole = read_reduced_frame(frame_path)
    _same_solution(stacked, calibrator.fit([whole, whole]))
    with pytest.raises(ValueError, match="1 traces found for 2 frames"):
        calibrator.fit([f for f, _, _ in read], trace=[read[0][2]])


@pytest.mark.parametrize("extraction", [
    ExtractionOptions(background_gap=40, background_width=120),
    ExtractionOptions(trace_width=24, background_gap=8, background_width=24),
    ExtractionOptions(rows=slice(Y0 + 2, Y0 + TRACE_ROWS - 2), background_gap=200,
                      background_width=256),
    ExtractionOptions(rows=slice(Y0 + 6, Y0 + TRACE_ROWS - 6), background="sidebands",
                      rejection_threshold=4.0),
], ids=["wide sidebands", "narrow window", "far sidebands", "rows"])
def test_a_non_default_geometry_reads_what_its_extraction_uses(frame_path, extraction):
    """The rows read follow the extraction's own options (its window, gap and width):
    the solution is the whole frame's, for geometries far from the defaults."""
    cal = ColorFractionCalibrator("kai11002-like", [4700, 7000] * u.AA, extraction=extraction)
    frame, rows, trace = read_for_fit(frame_path, cal)
    assert "CROPY0" in frame.meta and frame.shape[0] < N_ROWS
    part = cal.fit(frame, rows=rows, trace=trace)
    whole = cal.fit(read_reduced_frame(frame_path))
    _same_solution(whole, part)
    if extraction.background_width is not None:
        assert whole.meta["background"]["width"] == extraction.background_width
    if extraction.rows is not None:  # exactly the rows the options say the extraction reads
        chosen = range(N_ROWS)[extraction.rows]
        start, stop = extraction.rows_read(chosen.start, chosen.stop - 1, N_ROWS, sigma=None,
                                           half=(len(chosen) - 1) // 2)
        assert (frame.meta["CROPY0"], frame.shape[0]) == (start, stop - start)
    if extraction.trace_width is not None:
        assert whole.meta["window"] == f"trace found ±{extraction.trace_width // 2}"


def test_the_rows_read_grow_with_the_sidebands():
    default = ExtractionOptions().rows_read(1500, 1548, N_ROWS, sigma=2.0, half=24)
    far = ExtractionOptions(background_gap=600, background_width=256).rows_read(
        1500, 1548, N_ROWS, sigma=2.0, half=24)
    assert far[0] < default[0] and far[1] > default[1]
    assert 1500 - far[0] >= 600 + 256 and far[1] - 1548 >= 600 + 256


def test_what_cannot_be_read_in_part_is_read_whole(frame_path, calibrator, tmp_path):
    frame, rows, trace = read_for_fit(frame_path, calibrator, dispersion_axis=0)
    assert frame.shape == (N_ROWS, N_COLS) and "CROPY0" not in frame.meta
    flat = np.zeros((N_ROWS, N_COLS), np.uint16)  # no trace to find: every row is used
    fits.PrimaryHDU(flat, fits.Header({"BAYERPAT": "RGGB", "BUNIT": "adu"})).writeto(
        tmp_path / "flat.fits")
    frame, rows, trace = read_for_fit(tmp_path / "flat.fits", calibrator)
    assert frame.shape == (N_ROWS, N_COLS) and trace is None


def test_find_trace_in_rows_matches_find_trace_with_bad_pixels():
    rng = np.random.default_rng(3)
    rows, cols = np.mgrid[0:300, 0:900]
    frame = 800 * np.exp(-0.5 * ((rows - (140 + 0.02 * cols)) / 2.5) ** 2)
    frame += rng.normal(0, 2.0, frame.shape)
    frame[rng.random(frame.shape) < 0.002] = np.nan
    calls = []

    def read(a, b):
        calls.append(b - a)
        return frame[a:b]

    fit = find_trace_in_rows(read, frame.shape, chunk_rows=20)
    ref = find_trace(frame)
    np.testing.assert_allclose(fit.centre, ref.centre, rtol=0, atol=1e-9)
    assert fit.sigma == pytest.approx(ref.sigma, rel=1e-12)
    assert max(calls) < frame.shape[0] // 2  # never the whole frame at once


def test_rows_are_read_without_loading_the_whole_image(frame_path, monkeypatch):
    from astropy.io.fits.hdu.image import _ImageBaseHDU

    loaded = []
    original = _ImageBaseHDU.data.fget

    def spy(self):
        loaded.append(self.name)
        return original(self)

    monkeypatch.setattr(_ImageBaseHDU, "data", property(spy, _ImageBaseHDU.data.fset))
    part = read_bayer_frame(frame_path, rows=slice(10, 20))
    assert part.shape == (10, N_COLS) and not loaded
    monkeypatch.undo()
    whole = read_bayer_frame(frame_path)
    np.testing.assert_array_equal(part.data, whole.data[10:20])
