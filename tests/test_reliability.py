"""Reliability: every bad input answered clearly, nothing lost, properties tested.

The rows of ``docs/errors.rst`` point at the tests proving them; those not proved in
the other test modules are proved here. Sections:

1. bad inputs not covered elsewhere (unparsable keywords, bool/complex data, line
   lamps, a reference contradicting the data, solution format versions, ...);
2. quality flags (``line_fraction``) in solutions, ASDF files and batch summaries;
3. property-based tests (hypothesis; profiles in ``_hypothesis_profiles``);
4. data safety: inputs never modified, outputs atomic under SIGKILL;
5. every command-line error path: exit status, one line, no traceback.
"""

import copy
import hashlib
import io
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
import warnings
from pathlib import Path

import _hypothesis_profiles  # noqa: F401 - registers and loads the hypothesis profiles
import asdf
import astropy.units as u
import numpy as np
import pytest
from _bayer_helpers import write_camera_fits
from astropy.io import fits
from astropy.modeling import models
from astropy.nddata import CCDData, StdDevUncertainty
from hypothesis import assume, given
from hypothesis import strategies as st

from specutils_colorcal import ColorFractionCalibrator, ColorWavelengthSolution, SensorResponse
from specutils_colorcal.batch import SUMMARY_NAME, calibrate_files, read_summary
from specutils_colorcal.bayer import (bayer_plane, crop_bayer, flat_correct_bayer, flip_bayer,
                                      merge_bayer, split_bayer)
from specutils_colorcal.calibrate.diagnostics import LINE_FRACTION_LIMIT, line_fraction
from specutils_colorcal.cli import main
from specutils_colorcal.exceptions import (ColorCalError, ColorCalWarning, ConvergenceError,
                                           FrameError, SolutionFileError)
from specutils_colorcal.extract import extract_colors
from specutils_colorcal.frames.io import read_bayer_frame, write_bayer_frame
from specutils_colorcal.frames.raw import _frame_from_raw
from specutils_colorcal.simulate import (distorted_solutions, linear_reference,
                                         simulate_bayer_frame)
from specutils_colorcal.solution import FORMAT_VERSION
from specutils_colorcal.fit import FitOptions

REFERENCE = "4700,7000"
PY = sys.executable


def _fluorescent(lam):
    """A fluorescent-tube-like photon spectrum: strong lines on a 2 % continuum."""
    lam = np.asarray(getattr(lam, "value", lam), dtype=float)
    out = np.full(lam.shape, 0.02)
    for centre, height in ((4880, 0.5), (5461, 1.0), (5770, 0.3), (5791, 0.3), (6113, 0.6),
                           (6122, 0.4), (6500, 0.2)):
        out = out + height * np.exp(-0.5 * ((lam - centre) / 5.0) ** 2)
    return out


def _one_line(exc_info) -> str:
    text = str(exc_info.value)
    assert "\n" not in text.strip()
    return text


# ======================================================================== 1. bad inputs
def _header_with_raw_value(keyword, raw_value, **keywords):
    """FITS bytes of a 4x6 RGGB frame whose ``keyword`` card holds ``raw_value`` as is."""
    hdr = fits.Header({"BAYERPAT": "RGGB", "BUNIT": "adu", **keywords})
    hdr[keyword] = 1
    buf = io.BytesIO()
    fits.PrimaryHDU(np.ones((4, 6), np.uint16), hdr).writeto(buf)
    raw = bytearray(buf.getvalue())
    pos = raw.find(keyword.ljust(8).encode() + b"= ")
    raw[pos + 10:pos + 80] = raw_value.ljust(70)[:70].encode("latin-1")
    return bytes(raw)


@pytest.mark.parametrize("keyword", ["BAYERPAT", "GAIN", "EXPTIME", "BUNIT", "ROWORDER",
                                     "XBAYROFF"])
def test_unparsable_keyword_card_is_a_frame_error(tmp_path, keyword):
    path = tmp_path / "card.fits"
    path.write_bytes(_header_with_raw_value(keyword, "abc"))
    with pytest.raises(FrameError, match=f"card.fits HDU 0: keyword {keyword} has an "
                                         "unparsable value") as info:
        read_bayer_frame(path)
    _one_line(info)


def test_unparsable_card_we_do_not_read_is_dropped_with_a_warning(tmp_path):
    path = tmp_path / "other.fits"
    path.write_bytes(_header_with_raw_value("OBSERVER", "not quoted"))
    with pytest.warns(ColorCalWarning, match="dropped unparsable header card.*OBSERVER"):
        ccd = read_bayer_frame(path)
    assert "OBSERVER" not in ccd.meta and ccd.meta["BAYERPAT"] == "RGGB"


@pytest.mark.parametrize("keywords, words", [
    ({"EXPTIME": -1.0}, "EXPTIME = -1.0"), ({"EXPTIME": "soon"}, "EXPTIME = 'soon'"),
    ({"GAIN": "fast"}, "GAIN = 'fast'"), ({"GAIN": 0}, "GAIN = 0"),
    ({"SATURATE": 0}, "SATURATE = 0"), ({"BUNIT": "bananas"}, "BUNIT = 'bananas'"),
])
def test_invalid_gain_exptime_saturate_bunit(tmp_path, keywords, words):
    path = tmp_path / "kw.fits"
    write_camera_fits(path, np.ones((4, 4), np.uint16), BAYERPAT="RGGB",
                      **{"BUNIT": "adu", **keywords})
    with pytest.raises(FrameError, match=f"kw.fits HDU 0: .*{words}") as info:
        read_bayer_frame(path)
    _one_line(info)


class _FakeRaw:
    def __init__(self, visible):
        self.raw_image_visible = visible
        self.raw_pattern = np.array([[0, 1], [3, 2]])
        self.color_desc = b"RGBG"
        self.black_level_per_channel = [0, 0, 0, 0]
        self.white_level = 1000


@pytest.mark.parametrize("dtype, words", [(bool, "bool"), (complex, "complex")])
def test_bool_and_complex_data_are_refused(small_frame, reference, dtype, words):
    with pytest.raises(FrameError, match=f"{words}.* cannot be a CFA frame"):
        _frame_from_raw(_FakeRaw(np.zeros((4, 6), dtype)), "cam.dng", None, None)
    ccd = CCDData(np.zeros(small_frame.ccd.shape, dtype), unit="adu",
                  meta=dict(small_frame.ccd.meta))
    with pytest.raises(FrameError, match=f"{words}.* cannot be calibrated"):
        ColorFractionCalibrator("kai11002-like", reference).fit(ccd)


def test_integer_frames_do_not_overflow(kai_sensor, kai_detector, small_truth, reference):
    # uint16 counts in a CCDData given directly (not through read_bayer_frame): the
    # extraction sums in float, so the solution equals that of the float frame. (Clipping
    # the bias-subtracted frame at 0 clips its noise: both fits say so.)
    sim = simulate_bayer_frame(kai_sensor, small_truth, kai_detector, n_rows=16, seed=4)
    counts = np.clip(np.round(sim.ccd.data), 0, 65535)
    as_float = CCDData(counts, unit="adu", meta=dict(sim.ccd.meta))
    as_uint = CCDData(counts.astype(np.uint16), unit="adu", meta=dict(sim.ccd.meta))
    cal = ColorFractionCalibrator(kai_sensor, reference, detector=kai_detector)
    with pytest.warns(ColorCalWarning, match="ADC's floor|trace pixels were excluded"):
        a = cal.fit(as_float)
    with pytest.warns(ColorCalWarning, match="ADC's floor|trace pixels were excluded"):
        b = cal.fit(as_uint)
    np.testing.assert_allclose(b.wavelength().value, a.wavelength().value, rtol=0, atol=1e-9)


def test_all_pixels_nonfinite_is_a_frame_error(tmp_path):
    path = tmp_path / "nan.fits"
    write_camera_fits(path, np.full((4, 6), np.nan, np.float32), BAYERPAT="RGGB", BUNIT="adu")
    with pytest.raises(FrameError, match="nan.fits HDU 0: every pixel is NaN or infinite"):
        read_bayer_frame(path)


def test_missing_gain_is_a_warning(kai_sensor, small_frame, reference):
    meta = {k: v for k, v in small_frame.ccd.meta.items() if k != "GAIN"}
    ccd = CCDData(small_frame.ccd.data, unit="adu", meta=meta)
    with pytest.warns(ColorCalWarning, match="no GAIN keyword.*assuming 1 electron/ADU"):
        sol = ColorFractionCalibrator(kai_sensor, reference).fit(ccd)
    assert sol.meta["gain"] == 1.0


def test_partly_saturated_trace_is_masked_with_a_warning(kai_sensor, small_frame, reference):
    ccd = small_frame.ccd.copy()
    ccd.data[:, :300] = 1e9  # 30 % of the columns above SATURATE
    with pytest.warns(ColorCalWarning, match=r"30% of the trace pixels were excluded"):
        sol = ColorFractionCalibrator(kai_sensor, reference).fit(ccd)
    assert sol.quality["masked_fraction"] == pytest.approx(0.3, abs=0.02)


# -------------------------------------------------------------- line source (fluorescent)
@pytest.fixture(scope="module")
def fluorescent_frame(kai_sensor, kai_detector, small_truth):
    return simulate_bayer_frame(kai_sensor, small_truth, kai_detector, n_rows=32, seed=21,
                                lamp_spectrum=_fluorescent)


def test_line_source_lamp_is_flagged(kai_sensor, fluorescent_frame, reference):
    cal = ColorFractionCalibrator(kai_sensor, reference)
    with pytest.warns(ColorCalWarning, match=r"the lamp looks like a line source \(fluorescent "
                                             r"or arc\), not a continuum: line_fraction = ") \
            as record:
        sol = cal.fit(fluorescent_frame.ccd)
    assert record[0].filename == __file__
    assert sol.quality["line_fraction"] > LINE_FRACTION_LIMIT
    # the paper's estimator flags it too; its cells (one flux for two columns) also do not
    # fit the lamp's narrow lines
    with pytest.warns(ColorCalWarning, match="line source"), \
            pytest.warns(ColorCalWarning, match="paper method's cell model .* fits the data"):
        paper = ColorFractionCalibrator(kai_sensor, reference, fit=FitOptions(method="paper")).fit(
            fluorescent_frame.ccd)
    assert paper.quality["line_fraction"] > LINE_FRACTION_LIMIT


@pytest.mark.parametrize("kwargs", [{}, {"temperature": 3000 * u.K}, {"fill_fraction": 0.02}])
def test_continuum_lamps_are_not_flagged(kai_sensor, kai_detector, small_truth, reference,
                                         kwargs):
    sim = simulate_bayer_frame(kai_sensor, small_truth, kai_detector, n_rows=32, seed=22,
                               **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sol = ColorFractionCalibrator(kai_sensor, reference).fit(sim.ccd)
    assert sol.quality["line_fraction"] < LINE_FRACTION_LIMIT / 5


def test_line_fraction_statistic():
    x = np.arange(2000.0)
    smooth = 1e4 * (1 + 0.5 * np.sin(x / 400))
    assert line_fraction(smooth) == 0.0
    step = np.where(x < 1000, 1e4, 3e3)  # vignetting edge: the running median keeps it
    assert line_fraction(step) == 0.0
    noisy = np.random.default_rng(3).normal(smooth, 0.1 * smooth)
    assert line_fraction(noisy) < 0.002
    lines = smooth * 0.02 + 1e4 * np.exp(-0.5 * ((x[:, None] - [300, 900, 1500]) / 6)
                                         ** 2).sum(axis=1)
    assert 0.01 < line_fraction(lines) < 0.05
    assert np.isnan(line_fraction([1.0, 2.0]))


# ------------------------------------------------------------ reference direction
def test_reference_contradicting_the_data_direction(kai_sensor, small_frame):
    # The frame's wavelength increases with x; a reference running 7000 -> 4700 Angstrom
    # (legitimate for a mirrored frame, see test_calibrator.py::
    # test_mirrored_frame_gives_mirrored_solution) contradicts it: the fit ends at the
    # edge of the search range and the error says to reverse the reference.
    cal = ColorFractionCalibrator(kai_sensor, [7000, 4700] * u.AA)
    with pytest.raises(ConvergenceError, match=r"edge of the search range.*the wavelength "
                                               r"increases along the dispersion axis, the "
                                               r"opposite of the reference: reverse the "
                                               r"reference \(wavelengths 4700,7000") as info:
        cal.fit(small_frame.ccd)
    _one_line(info)
    # a reference in the right direction but too far off is not blamed on the direction
    far = ColorFractionCalibrator(kai_sensor, [4900, 7200] * u.AA)
    # (7200 Angstrom passes twice the table's blue limit: the second order is named too)
    with pytest.warns(ColorCalWarning, match="second order"), \
            pytest.raises(ConvergenceError) as info:
        far.fit(small_frame.ccd)
    assert "reverse" not in str(info.value)


# ------------------------------------------------------------ solution file versions
@pytest.mark.parametrize("version, words", [
    (0, "format version 0, which no specutils-colorcal release wrote"),
    (-3, "format version -3, which no"),
    ("1", "no valid meta.format_version"),
    (FORMAT_VERSION + 1, "newer.*upgrade"),
])
def test_solution_files_of_incompatible_versions(tmp_path, version, words):
    path = tmp_path / "sol.asdf"
    _random_solution(np.random.default_rng(1)).write(path)
    with asdf.open(path, mode="rw") as af:
        af.tree["meta"]["format_version"] = version
        del af.tree["digest"]  # another writer's file: no digest
        af.update()
    with pytest.raises(SolutionFileError, match=f"sol.asdf .*{words}") as info:
        ColorWavelengthSolution.read(path)
    _one_line(info)


# ===================================================================== 2. quality flags
QUALITY_KEYS = {"iterations", "reduced_chi2", "dof", "masked_fraction", "misfit", "snr",
                "line_fraction"}


def test_quality_flags_are_written_to_the_asdf_file(tmp_path, kai_sensor, fluorescent_frame,
                                                    reference):
    with pytest.warns(ColorCalWarning, match="line source"):
        sol = ColorFractionCalibrator(kai_sensor, reference).fit(fluorescent_frame.ccd)
    assert set(sol.quality) >= QUALITY_KEYS
    path = tmp_path / "sol.asdf"
    sol.write(path)
    with asdf.open(path) as af:
        stored = dict(af.tree["quality"])
    assert stored == sol.quality
    assert ColorWavelengthSolution.read(path).quality == sol.quality


def test_quality_flags_are_in_the_batch_summary(tmp_path, kai_sensor):
    ref = linear_reference(400)
    paths = []
    for i, lamp in enumerate((None, _fluorescent)):
        sim = simulate_bayer_frame(kai_sensor, ref, n_rows=16, seed=30 + i, lamp_spectrum=lamp)
        paths.append(str(write_bayer_frame(sim.ccd, tmp_path / f"f{i}.fits")))
    summary = calibrate_files(paths, ColorFractionCalibrator(kai_sensor, [4700, 7000] * u.AA),
                              output_dir=tmp_path / "out", serial=True)
    assert list(summary["status"]) == ["ok", "ok"], list(summary["error"])
    back = read_summary(tmp_path / "out" / SUMMARY_NAME)
    for name in ("reduced_chi2", "masked_fraction", "misfit", "snr", "line_fraction"):
        assert name in back.colnames
    assert "converged" not in back.colnames  # every row "ok" converged; see "status"
    assert np.all(np.isfinite(back["snr"])) and np.all(back["snr"] > 10)
    assert back["line_fraction"][0] < LINE_FRACTION_LIMIT < back["line_fraction"][1]
    assert "line source" in back["warnings"][1] and "line source" not in back["warnings"][0]
    np.testing.assert_allclose(back["misfit"], np.sqrt(back["reduced_chi2"]))


# ============================================================== 3. property-based tests
# CFA algebra compositions: tests/test_bayer.py::test_compositions_agree_with_label_image
# (hypothesis, derandomized) and test_exhaustive_pattern_algebra.

def _random_chebyshev(draw_or_rng, n_pixels):
    rng = draw_or_rng
    sign = rng.choice([-1.0, 1.0])
    c1 = sign * rng.uniform(300.0, 1500.0)
    c2, c3 = rng.uniform(-0.05, 0.05, 2) * abs(c1)  # |4 c2| + |9 c3| < |c1|: monotonic
    return models.Chebyshev1D(3, c0=rng.uniform(4500.0, 8000.0), c1=c1, c2=c2, c3=c3,
                              domain=(0, n_pixels - 1))


def _random_solution(rng, n_pixels=None, *, with_quality=True):
    n = int(rng.integers(8, 5000)) if n_pixels is None else n_pixels
    model = _random_chebyshev(rng, n)
    a = rng.normal(size=(4, 4))
    cov = 10 ** rng.uniform(-8, -2) * (a @ a.T / 4 + 0.1 * np.eye(4))
    quality = None
    if with_quality:
        quality = {"drift_fitted": bool(rng.integers(2)),
                   "iterations": int(rng.integers(1, 50)),
                   "reduced_chi2": float(rng.uniform(0.5, 3)), "masked_fraction":
                   float(rng.uniform(0, 0.5)), "misfit": float(rng.uniform(0.5, 2)),
                   "snr": float(rng.uniform(10, 1e3)), "line_fraction": float(rng.uniform()),
                   "method": "forward"}
    return ColorWavelengthSolution(model, cov, n_pixels=n, quality=quality,
                                   dispersion_axis=int(rng.integers(2)),
                                   meta={"sensor": "random", "input": "/data/x.fits"})


seeds = st.integers(0, 2**32 - 1)


@given(seed=seeds)
def test_property_gwcs_pixel_world_pixel(seed):
    rng = np.random.default_rng(seed)
    sol = _random_solution(rng, with_quality=False)
    n = sol.n_pixels
    x = np.concatenate([[-0.5, 0.0, n - 1.0, n - 0.5], rng.uniform(-0.5, n - 0.5, 200)])
    world = sol.gwcs.pixel_to_world(x)
    np.testing.assert_allclose(world.to_value(u.AA), sol.model(x), rtol=0, atol=1e-9)
    back = sol.gwcs.world_to_pixel(world)
    assert np.max(np.abs(back - x)) < 1e-6


@pytest.mark.slow
@given(seed=seeds)
def test_property_asdf_round_trip_of_solutions(seed):
    sol = _random_solution(np.random.default_rng(seed))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.asdf"
        sol.write(path)
        back = ColorWavelengthSolution.read(path)
    assert back == sol
    assert back.quality == sol.quality
    np.testing.assert_array_equal(back.covariance, sol.covariance)


@given(seed=seeds, unit=st.sampled_from([u.AA, u.nm, u.um]),
       colors=st.sampled_from([("R", "G", "B"), ("R", "G1", "G2", "B"), ("U", "V"),
                               ("F1", "F2", "F3", "F4", "F5")]))
def test_property_ecsv_round_trip_of_sensors(seed, unit, colors):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 300))
    start, step = rng.uniform(2000, 8000), rng.uniform(0.5, 50)
    lam_aa = start + step * np.arange(n)
    qe = {c: rng.uniform(1e-4, 1.0, n) for c in colors}
    sensor = SensorResponse((lam_aa * u.AA).to(unit), qe, name=f"random-{seed}")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.ecsv"
        sensor.write(path)
        back = SensorResponse.read(path)
    assert back.colors == tuple(colors) and back.name == sensor.name
    np.testing.assert_allclose(back.wavelength.to_value(u.AA), lam_aa, rtol=1e-13)
    for c in colors:
        np.testing.assert_array_equal(back.qe_table(c), qe[c])


@pytest.fixture(scope="module")
def noise_free(kai_sensor, kai_detector):
    wave = distorted_solutions(1, 600, seed=3)[0]  # quadratic: the cubic model holds it
    sim = simulate_bayer_frame(kai_sensor, wave, kai_detector, n_rows=8, noise=False, seed=1)
    meta = dict(sim.ccd.meta)
    meta.pop("SATURATE", None)  # scaling must not push pixels over a saturation level
    calibrator = ColorFractionCalibrator(kai_sensor, [4700, 7000] * u.AA, min_snr=0)
    base = calibrator.fit(CCDData(sim.ccd.data, unit="adu", meta=meta))
    return sim.ccd.data, meta, calibrator, base


# The extremes of the range and one between (not 30 draws of the same property): a
# threshold in ADU (a background or rejection level, a minimum signal) shows at 1 % of
# the signal or at 1000 x it. EXPTIME is not varied: the fit does not read it.
@pytest.mark.parametrize("log_k", [-2.0, 0.37, 3.0])
def test_calibrator_invariant_to_flux_scale(noise_free, log_k):
    data, meta, calibrator, base = noise_free
    scaled = CCDData(data * 10**log_k, unit="adu", meta=meta)
    sol = calibrator.fit(scaled)
    # exact up to the fit's convergence tolerance (a small fraction of its own sigma)
    np.testing.assert_allclose(sol.wavelength().value, base.wavelength().value, rtol=0,
                               atol=1e-3 * base.wavelength_uncertainty().value.min())


# ---------------------------------------------------------------- fuzzed FITS headers
FUZZED_KEYS = ("BAYERPAT", "XBAYROFF", "YBAYROFF", "ROWORDER", "GAIN", "RDNOISE", "SATURATE",
               "EXPTIME", "BUNIT")
_LIKELY = ["RGGB", "bggr", " GRBG ", "GBRG", "XTRANS", "MONO", "", " ", "TOP-DOWN", "BOTTOM-UP",
           "bottom-up", "adu", "electron", "ct / s", "1", "0", "-1", "1.5", "nan", "inf",
           "1e999", "0x10", "True"]
header_values = st.one_of(
    st.none(), st.booleans(), st.integers(-2**63 + 1, 2**63 - 1), st.floats(),
    st.complex_numbers(allow_nan=False, allow_infinity=False, max_magnitude=1e30),
    st.sampled_from(_LIKELY), st.text(st.characters(min_codepoint=32, max_codepoint=126),
                                      max_size=30))
raw_values = st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=70)


def _read_is_ours_or_valid(path):
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ColorCalWarning)
            ccd = read_bayer_frame(path)
    except ColorCalError:
        return
    assert isinstance(ccd, CCDData) and ccd.data.dtype == np.float64
    assert ccd.meta["BAYERPAT"] in ("RGGB", "BGGR", "GRBG", "GBRG")
    assert ccd.meta["ROWORDER"] == "TOP-DOWN"


@given(values=st.fixed_dictionaries({}, optional={k: header_values for k in FUZZED_KEYS}),
       shape=st.sampled_from([(4, 6), (5, 7), (2, 2)]))
def test_fuzz_reader_header_values(values, shape):
    hdr = fits.Header()
    for key, value in values.items():
        if value is None:
            continue
        try:
            hdr[key] = value
        except (ValueError, TypeError):  # FITS cannot hold it (NaN, inf, huge ints)
            assume(False)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fuzz.fits"
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                fits.PrimaryHDU(np.ones(shape, np.uint16), hdr).writeto(path)
        except (ValueError, TypeError, OSError):
            assume(False)
        _read_is_ours_or_valid(path)


@given(raws=st.fixed_dictionaries({}, optional={k: raw_values for k in FUZZED_KEYS}))
def test_fuzz_reader_raw_header_cards(raws):
    # what a buggy camera driver writes: any printable text after "KEYWORD = "
    hdr = fits.Header({k: 1 for k in raws})
    buf = io.BytesIO()
    fits.PrimaryHDU(np.ones((4, 6), np.uint16), hdr).writeto(buf)
    raw = bytearray(buf.getvalue())
    for key, text in raws.items():
        pos = raw.find(key.ljust(8).encode() + b"= ")
        raw[pos + 10:pos + 80] = text.ljust(70).encode("ascii")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "raw.fits"
        path.write_bytes(bytes(raw))
        _read_is_ours_or_valid(path)


# ======================================================================= 4. data safety
def _digest(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def files(tmp_path_factory, small_frame, kai_sensor):
    """Input files of every command: frames (with DATE-OBS), a flat, a sensor, a spectrum."""
    d = tmp_path_factory.mktemp("in")
    paths = {}
    for i in range(2):
        ccd = small_frame.ccd.copy()
        ccd.meta["DATE-OBS"] = f"2026-02-01T0{i}:00:00"
        ccd.data[0, 0] += i  # two exposures (a copy of one is refused by batch)
        paths[f"frame{i}"] = write_bayer_frame(ccd, d / f"frame{i}.fits")
    flat = CCDData(np.full(small_frame.ccd.shape, 1000.0), unit="adu",
                   meta={"BAYERPAT": small_frame.ccd.meta["BAYERPAT"]})
    paths["flat"] = write_bayer_frame(flat, d / "flat.fits")
    paths["sensor"] = d / "sensor.ecsv"
    kai_sensor.write(paths["sensor"])
    paths["spectrum"] = d / "spec.fits"
    fits.PrimaryHDU(np.linspace(1, 2, small_frame.ccd.shape[1]),
                    fits.Header({"BUNIT": "adu"})).writeto(paths["spectrum"])
    return paths


@pytest.mark.slow
def test_cli_commands_never_modify_their_inputs(tmp_path, files, capsys):
    out = tmp_path / "out"
    (out / "plots").mkdir(parents=True)
    before = {k: (_digest(p), os.stat(p).st_mtime_ns) for k, p in files.items()}
    f0, f1 = str(files["frame0"]), str(files["frame1"])
    commands = [
        ["calibrate", f0, "--sensor", str(files["sensor"]), "--reference", REFERENCE,
         "--flat", str(files["flat"]), "--output", str(out / "s.asdf"), "--plot",
         str(out / "qa.png")],
        ["apply", str(out / "s.asdf"), str(files["spectrum"]), "--output",
         str(out / "spec.fits")],
        ["batch", f0, f1, "--sensor", str(files["sensor"]), "--reference", REFERENCE,
         "--output-dir", str(out / "batch"), "--serial"],
        ["drift", str(out / "batch" / SUMMARY_NAME), "--plot", str(out / "drift.png")],
        ["simulate", "--runs", "5", "--seed", "1", "--sensor", str(files["sensor"]),
         "--plots", str(out / "plots")],
    ]
    for argv in commands:
        solution_before = _digest(out / "s.asdf") if (out / "s.asdf").exists() else None
        summary = out / "batch" / SUMMARY_NAME
        summary_before = _digest(summary) if summary.exists() else None
        status = main(argv)
        _, err = capsys.readouterr()
        assert status == 0, (argv[0], err)
        after = {k: (_digest(p), os.stat(p).st_mtime_ns) for k, p in files.items()}
        assert after == before, argv[0]
        if argv[0] == "apply":
            assert _digest(out / "s.asdf") == solution_before
        if argv[0] == "drift":
            assert _digest(summary) == summary_before


def _snapshot(obj):
    if isinstance(obj, CCDData):
        return (obj.data.copy(), None if obj.mask is None else obj.mask.copy(),
                None if obj.uncertainty is None else obj.uncertainty.array.copy(),
                copy.deepcopy(dict(obj.meta)), obj.unit)
    return np.array(obj, copy=True)


def _same(a, b):
    if isinstance(a, tuple):
        return all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b, equal_nan=True)
    return a == b


def _frame_with_everything(small_frame):
    ccd = small_frame.ccd.copy()
    ccd.mask = np.zeros(ccd.shape, bool)
    ccd.mask[3, 5] = True
    ccd.uncertainty = StdDevUncertainty(np.sqrt(np.abs(ccd.data) + 900.0))
    return ccd


def _write_bottom_up(ccd):
    with tempfile.TemporaryDirectory() as tmp:
        write_bayer_frame(ccd, Path(tmp) / "f.fits", row_order="BOTTOM-UP")


PUBLIC_CALLS = {
    "write_bayer_frame": lambda c, f, s: _write_bottom_up(c),
    "bayer_plane": lambda c, f, s: bayer_plane(c, "R"),
    "split_bayer": lambda c, f, s: split_bayer(c),
    "merge_bayer": lambda c, f, s: merge_bayer(split_bayer(c)),
    "crop_bayer": lambda c, f, s: crop_bayer(c, 1, 20, 3, 500),
    "flip_bayer": lambda c, f, s: flip_bayer(c, 1),
    "flat_correct_bayer": lambda c, f, s: flat_correct_bayer(c, f),
    "extract_colors": lambda c, f, s: extract_colors(c, rows=slice(4, 28)),
    "fit": lambda c, f, s: ColorFractionCalibrator(s, [4700, 7000] * u.AA).fit(c),
    "fit_paper": lambda c, f, s: ColorFractionCalibrator(s, [4700, 7000] * u.AA,
                                                         fit=FitOptions(method="paper")).fit(c),
    "cramer_rao_bound": lambda c, f, s: ColorFractionCalibrator(s, [4700, 7000] * u.AA)
    .cramer_rao_bound(c, linear_reference(c.shape[1])),
}


@pytest.mark.parametrize("name", list(PUBLIC_CALLS))
def test_public_functions_do_not_modify_their_inputs(name, small_frame, kai_sensor):
    ccd = _frame_with_everything(small_frame)
    flat = CCDData(np.random.default_rng(2).uniform(900, 1100, ccd.shape), unit="adu",
                   meta={"BAYERPAT": ccd.meta["BAYERPAT"]}, mask=np.zeros(ccd.shape, bool))
    before = (_snapshot(ccd), _snapshot(flat))
    qe_before = {c: kai_sensor.qe_table(c).copy() for c in kai_sensor.colors}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ColorCalWarning)
        PUBLIC_CALLS[name](ccd, flat, kai_sensor)
    assert _same(_snapshot(ccd), before[0]) and _same(_snapshot(flat), before[1])
    for c in kai_sensor.colors:
        np.testing.assert_array_equal(kai_sensor.qe_table(c), qe_before[c])


def test_solution_and_sensor_functions_do_not_modify_their_arrays(kai_sensor):
    from specutils import Spectrum

    rng = np.random.default_rng(4)
    model = _random_chebyshev(rng, 100)
    cov = np.eye(4) * 1e-6
    cov_before = cov.copy()
    sol = ColorWavelengthSolution(model, cov, n_pixels=100)
    cov[0, 0] = 99.0  # the solution holds its own copy
    assert sol.covariance[0, 0] == 1e-6
    cov[0, 0] = cov_before[0, 0]
    x = np.linspace(0, 99, 7)
    x_before = x.copy()
    sol.wavelength(x), sol.wavelength_uncertainty(x), sol.dispersion(x)
    np.testing.assert_array_equal(x, x_before)
    flux = np.linspace(1, 2, 100) * u.adu
    spectrum = Spectrum(flux=flux.copy())
    sol.apply_to_spectrum(spectrum)
    np.testing.assert_array_equal(spectrum.flux, flux)
    lam = np.linspace(4000, 8000, 50) * u.AA
    qe = {"R": np.linspace(0.1, 0.5, 50), "G": np.full(50, 0.3), "B": np.linspace(0.5, 0.1, 50)}
    saved = {k: v.copy() for k, v in qe.items()}
    sensor = SensorResponse(lam, qe)
    qe["R"][0] = 7.0
    assert sensor.qe_table("R")[0] == 0.1
    qe["R"][0] = saved["R"][0]
    probe = np.linspace(4500, 7500, 11) * u.AA
    probe_before = probe.copy()
    sensor.color_fraction(probe), sensor.qe(probe)
    np.testing.assert_array_equal(probe, probe_before)
    for k in qe:
        np.testing.assert_array_equal(qe[k], saved[k])


_SLOW_WRITER = textwrap.dedent("""
    import sys, time
    from specutils_colorcal._utils.files import atomic_output
    with atomic_output(sys.argv[1]) as tmp:
        with open(tmp, "wb") as stream:
            for i in range(100000):
                stream.write(b"#ASDF 1.0.0 " * 20000)
                stream.flush()
                if i == 3:
                    print("writing", flush=True)
                time.sleep(0.01)
""")


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_killed_writer_leaves_no_partial_output(tmp_path):
    target = tmp_path / "solution.asdf"
    proc = subprocess.Popen([PY, "-c", _SLOW_WRITER, str(target)], stdout=subprocess.PIPE,
                            text=True)
    try:
        assert proc.stdout.readline().strip() == "writing"
        temporaries = [p for p in tmp_path.iterdir() if p != target]
        assert len(temporaries) == 1 and temporaries[0].stat().st_size > 0
    finally:
        proc.kill()
        proc.wait(timeout=30)
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    assert not target.exists()
    # a stale temporary may remain: hidden, named after the output, never read back
    for p in tmp_path.iterdir():
        assert p.name.startswith(".solution.asdf.") and p.name.endswith(".asdf.part")
    # and it does not stop the next write
    ColorWavelengthSolution(models.Polynomial1D(1, c0=5000.0, c1=1.0), np.eye(2) * 1e-8,
                            n_pixels=10).write(target)
    assert ColorWavelengthSolution.read(target).n_pixels == 10


def test_killed_cli_run_leaves_no_partial_output(tmp_path, files):
    # a whole 'colorcal calibrate' killed at a random moment: either the finished
    # solution or nothing at the final path, never a truncated file
    target = tmp_path / "sol.asdf"
    argv = [PY, "-m", "specutils_colorcal.cli", "calibrate", str(files["frame0"]), "--sensor",
            "kai11002-like", "--reference", REFERENCE, "--output", str(target)]
    for delay in (0.7, 2.0):
        if target.exists():
            target.unlink()
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(delay)
        proc.kill()
        proc.wait(timeout=60)
        if target.exists():
            assert ColorWavelengthSolution.read(target).n_pixels == 1000
        assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".part")
                and not p.name.startswith(".")] == []


# ================================================================ 5. command-line errors
@pytest.fixture(scope="module")
def bad(tmp_path_factory, files, small_frame):
    """Bad inputs for the command line, by name (never changed by the tests)."""
    d = tmp_path_factory.mktemp("bad")
    out = {}
    out["half"] = d / "half.fits"
    out["half"].write_bytes(Path(files["frame0"]).read_bytes()[:5000])
    out["nopat"] = d / "nopat.fits"
    write_camera_fits(out["nopat"], np.ones((8, 10), np.uint16), BUNIT="adu")
    out["cube"] = d / "cube.fits"
    write_camera_fits(out["cube"], np.ones((5, 8, 10), np.uint16), BAYERPAT="RGGB",
                      BUNIT="adu")
    out["gaincard"] = d / "gaincard.fits"
    out["gaincard"].write_bytes(_header_with_raw_value("GAIN", "fast"))
    out["faint"] = d / "faint.fits"
    faint = small_frame.ccd.copy()
    faint.data = faint.data * 1e-4
    write_bayer_frame(faint, out["faint"])
    out["smallflat"] = d / "smallflat.fits"
    write_bayer_frame(CCDData(np.ones((8, 10)), unit="adu", meta={"BAYERPAT": "RGGB"}),
                      out["smallflat"])
    dead = np.full(small_frame.ccd.shape, 1000.0)
    dead[0::2, 0::2] = 0.0  # the R plane of RGGB
    out["deadflat"] = d / "deadflat.fits"
    write_bayer_frame(CCDData(dead, unit="adu", meta={"BAYERPAT": "RGGB"}), out["deadflat"])
    out["sensor_unitless"] = d / "unitless.ecsv"
    out["sensor_unitless"].write_text(
        "# %ECSV 1.0\n# ---\n# datatype:\n# - {name: wavelength, datatype: float64}\n"
        "# - {name: R, datatype: float64}\n# - {name: G, datatype: float64}\n"
        "# - {name: B, datatype: float64}\nwavelength R G B\n"
        + "".join(f"{w} 0.1 0.2 0.3\n" for w in range(4000, 8000, 100)))
    out["notsol"] = d / "notsol.asdf"
    asdf.AsdfFile({"data": [1, 2, 3]}).write_to(out["notsol"])
    out["oldsol"] = d / "oldsol.asdf"
    _random_solution(np.random.default_rng(2), 1000).write(out["oldsol"])
    with asdf.open(out["oldsol"], mode="rw") as af:
        af.tree["meta"]["format_version"] = 0
        del af.tree["digest"]  # another writer's file: no digest
        af.update()
    out["goodsol"] = d / "goodsol.asdf"
    _random_solution(np.random.default_rng(3), 1000).write(out["goodsol"])
    out["shortspec"] = d / "shortspec.fits"
    fits.PrimaryHDU(np.ones(10)).writeto(out["shortspec"])
    out["text"] = d / "notes.txt"
    out["text"].write_text("not a table\n")
    out["exists"] = d / "exists.out"
    out["exists"].write_text("keep me")
    out["readonly"] = d / "readonly"
    out["readonly"].mkdir()
    out["readonly"].chmod(0o500)
    out["plots"] = d / "plots"
    out["plots"].mkdir()
    (out["plots"] / "fig3_color_fractions.png").write_bytes(b"keep")
    out["summary"] = d / "summary.ecsv"
    out["summary"].write_text("# %ECSV 1.0\n# ---\n# datatype:\n# - {name: a, datatype: int64}\n"
                              "a\n1\n")
    yield out
    out["readonly"].chmod(0o700)


_CAL = ["--sensor", "kai11002-like", "--reference", REFERENCE]
CLI_ERRORS = [
    # (argv with {placeholders}, needle in the error line, exit status)
    pytest.param(["calibrate", "{half}", *_CAL],
                 "half.fits: the FITS file is truncated", 2, id="calibrate-truncated"),
    pytest.param(["calibrate", "{nopat}", *_CAL],
                 "no BAYERPAT keyword", 2, id="calibrate-no-bayerpat"),
    pytest.param(["calibrate", "{frame0}", *_CAL, "--pattern", "XTRANS"],
                 "'XTRANS'", 2, id="calibrate-xtrans"),
    pytest.param(["calibrate", "{cube}", *_CAL],
                 "cube.fits HDU 0: the image has shape (5, 8, 10)", 2, id="calibrate-cube"),
    pytest.param(["calibrate", "{gaincard}", *_CAL],
                 "keyword GAIN has an unparsable value", 2, id="calibrate-unparsable-gain"),
    pytest.param(["calibrate", "{faint}", *_CAL],
                 "too faint for a solution: median SNR", 2, id="calibrate-too-faint"),
    pytest.param(["calibrate", "{frame0}", *_CAL, "--flat", "{smallflat}"],
                 "flat smallflat.fits has shape (8, 10)", 2, id="calibrate-flat-shape"),
    pytest.param(["calibrate", "{frame0}", *_CAL, "--flat", "{deadflat}"],
                 "whole R plane", 2, id="calibrate-flat-dead-plane"),
    pytest.param(["calibrate", "{frame0}", "--sensor", "{sensor_unitless}", "--reference",
                 REFERENCE],
                 "unitless.ecsv", 2, id="calibrate-sensor-unitless"),
    pytest.param(["calibrate", "{frame0}", "--sensor", "kai11002-like", "--reference",
                 "7000,4700"],
                 "reverse the reference", 2, id="calibrate-reversed-reference"),
    pytest.param(["calibrate", "{frame0}", *_CAL, "--output", "{exists}"],
                 "--overwrite", 2, id="calibrate-output-exists"),
    pytest.param(["calibrate", "{frame0}", *_CAL, "--output", "{missingdir}/s.asdf"],
                 "does not exist", 2, id="calibrate-output-dir-missing"),
    pytest.param(["calibrate", "{frame0}", *_CAL, "--output", "{readonly}/s.asdf"],
                 "not writable", 2, id="calibrate-output-dir-readonly"),
    pytest.param(["calibrate", "{frame0}", *_CAL, "--plot", "{exists}"],
                 "--overwrite", 2, id="calibrate-output-exists-plot"),
    pytest.param(["calibrate", "{frame0}", "--reference", REFERENCE],
                 "--sensor", 2, id="calibrate-no-sensor"),
    pytest.param(["calibrate", "{frame0}", *_CAL, "--degree", "0"],
                 "degree", 2, id="calibrate-bad-degree"),
    pytest.param(["apply", "{notsol}", "{spectrum}", "--output", "{tmp}/o.fits"],
                 "notsol.asdf is not a specutils-colorcal solution", 2, id="apply-not-ours"),
    pytest.param(["apply", "{oldsol}", "{spectrum}", "--output", "{tmp}/o.fits"],
                 "format version 0", 2, id="apply-version-0"),
    pytest.param(["apply", "{tmp}/absent.asdf", "{spectrum}", "--output", "{tmp}/o.fits"],
                 "absent.asdf", 2, id="apply-missing-solution"),
    pytest.param(["apply", "{goodsol}", "{shortspec}", "--output", "{tmp}/o.fits"],
                 "the spectrum has 10 pixels, the solution 1000", 2, id="apply-wrong-length"),
    pytest.param(["apply", "{goodsol}", "{text}", "--output", "{tmp}/o.fits"],
                 "notes.txt", 2, id="apply-not-fits"),
    pytest.param(["apply", "{goodsol}", "{spectrum}", "--output", "{exists}"],
                 "--overwrite", 2, id="apply-output-exists"),
    pytest.param(["batch", "{frame0}", "{half}", *_CAL, "--output-dir", "{tmp}/b", "--serial"],
                 "failed", 1, id="batch-partial-failure"),
    pytest.param(["batch", "{frame0}", *_CAL, "--output-dir", "{tmp}/b", "--n-workers", "0"],
                 "--n-workers", 2, id="batch-n-workers"),
    pytest.param(["batch", "{frame0}", "{frame0}", *_CAL, "--output-dir", "{tmp}/b", "--serial"],
                 "same stem", 2, id="batch-same-stem"),
    pytest.param(["batch", "{frame0}", "--sensor", "{sensor_unitless}", "--reference", REFERENCE,
                 "--output-dir", "{tmp}/b", "--serial"],
                 "unitless.ecsv", 2, id="batch-sensor-unitless"),
    pytest.param(["drift", "{tmp}/nosummary.ecsv"],
                 "no such batch summary", 2, id="drift-missing-summary"),
    pytest.param(["drift", "{text}"],
                 "notes.txt: not a readable ECSV table", 2, id="drift-not-ecsv"),
    pytest.param(["drift", "{summary}"],
                 "not a colorcal batch summary", 2, id="drift-not-a-summary"),
    pytest.param(["simulate", "--runs", "3", "--sensor", "{sensor_unitless}"],
                 "unitless.ecsv", 2, id="simulate-sensor-unitless"),
    pytest.param(["simulate", "--runs", "3", "--plots", "{plots}"],
                 "--overwrite", 2, id="simulate-plots-exist"),
    pytest.param(["simulate", "--runs", "3", "--bits", "0"],
                 "bits", 2, id="simulate-bad-bits"),
    pytest.param(["demo", "--output-dir", "{exists}"],
                 "exists.out", 2, id="demo-output-dir-is-a-file"),
    pytest.param(["calibrate"],
                 "calibrate: the following arguments are required: FRAME", 2, id="calibrate-usage"),
    pytest.param(["nosuchcommand"],
                 "invalid choice", 2, id="unknown-subcommand"),
]


@pytest.mark.parametrize("argv, needle, status", CLI_ERRORS)
def test_cli_error_paths(argv, needle, status, tmp_path, files, bad, capsys, monkeypatch):
    if "{readonly}" in " ".join(argv) and os.access(bad["readonly"], os.W_OK):
        # permission bits do not stop root (as in test_fileio.py::test_unwritable_directory)
        import specutils_colorcal._utils.files as fileio

        access = os.access
        monkeypatch.setattr(fileio.os, "access", lambda path, mode: False if Path(path) ==
                            bad["readonly"] else access(path, mode))
    names = {**{k: str(v) for k, v in files.items()}, **{k: str(v) for k, v in bad.items()},
             "tmp": str(tmp_path), "missingdir": str(tmp_path / "no" / "such")}
    argv = [a.format(**names) for a in argv]
    before = {p: _digest(p) for p in [*files.values(), *bad.values()] if Path(p).is_file()}
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse usage errors
        code = exc.code
    out, err = capsys.readouterr()
    assert code == status, err
    lines = err.strip().splitlines()
    errors = [line for line in lines if line.startswith("colorcal: error:")]
    if status == 2:
        assert len(errors) == 1 and lines[-1] == errors[0], err
        assert needle in errors[0], errors[0]
        assert "internal error" not in errors[0]
    else:  # partial batch failure: the failed frame is named on stdout, no error line
        assert errors == [] and needle in out and "half.fits" in out
    assert "Traceback" not in err and "Traceback" not in out
    others = [line for line in lines if line not in errors]
    assert all(line.startswith(("colorcal: warning:", "colorcal: [", "usage:", "  "))
               for line in others), others
    after = {p: _digest(p) for p in before}
    assert after == before  # no input touched, no existing output overwritten


def test_cli_debug_shows_the_traceback_of_a_bad_frame(files, bad, capsys):
    code = main(["--debug", "calibrate", str(bad["gaincard"]), *_CAL])
    _, err = capsys.readouterr()
    assert code == 2 and "Traceback" in err and "FrameError" in err
    assert err.strip().splitlines()[-1].startswith("colorcal: error:")


def test_cli_unexpected_failure_is_one_line_asking_for_a_report(monkeypatch, capsys):
    import specutils_colorcal.cli.simulate as cli_simulate

    def broken(args):
        raise ZeroDivisionError("division by zero")

    monkeypatch.setattr(cli_simulate, "_cmd_demo", broken)
    assert main(["demo"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("colorcal: error: internal error (ZeroDivisionError: division by "
                          "zero); rerun with --debug and report it")


def _white_led(lam):
    """A white LED: the blue die's peak (450 nm) and the phosphor's broad band."""
    nm = lam.to_value(u.nm)
    return np.exp(-0.5 * ((nm - 450) / 10) ** 2) + 0.6 * np.exp(-0.5 * ((nm - 570) / 55) ** 2)


def test_a_noisy_white_led_is_not_a_line_source():
    """Noisy white-LED frames (5 % of the well): the faint red end's noise, of the size of
    the flux there, is not lines (a single noise for all positions flagged 5-7 % of the
    positions, every frame of this set). The benchmark (benchmarks/robustness.py
    --cases lamps) measures the rate over 100 frames."""
    from specutils_colorcal.detector import KAI11002

    sensor = SensorResponse.builtin("nikon-d5100")
    truths = distorted_solutions(3, 4008, seed=5)
    cal = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA)
    for i, truth in enumerate(truths):
        sim = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=48, seed=100 + i,
                                   lamp_spectrum=_white_led, fill_fraction=0.05)
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            sol = cal.fit(sim.ccd)
        assert not [w for w in seen if "line source" in str(w.message)]
        assert sol.quality["line_fraction"] < LINE_FRACTION_LIMIT / 5
