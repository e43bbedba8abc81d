"""Failures that name their cause (`specutils_colorcal.calibrate.failure`): each frame
that a fit cannot take as it is, diagnosed before any advice to widen search_range."""

import warnings

import astropy.units as u
import numpy as np
import pytest
from astropy.nddata import CCDData

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.calibrate import failure
from specutils_colorcal.detector import Detector
from specutils_colorcal.exceptions import ColorCalWarning, ConvergenceError
from specutils_colorcal.extract import extract_colors
from specutils_colorcal.fit import FitOptions
from specutils_colorcal.simulate import Imperfections, simulate_bayer_frame

TRUTH = (4720.0 + 1.5 * np.arange(1500)) * u.AA
DETECTOR = Detector(gain=2.0, read_noise=6.0, well_depth=30000.0, bits=16)


@pytest.fixture(scope="module")
def nikon():
    return SensorResponse.builtin("nikon-d5100")


def _frame(sensor, **kwargs):
    kwargs = {"n_rows": 64, "trace_sigma": 2.0, "seed": 3, "temperature": 3200 * u.K,
              **kwargs}
    return simulate_bayer_frame(sensor, TRUTH, DETECTOR, **kwargs)


def _failure(sensor, ccd, reference=(4700, 7000)):
    cal = ColorFractionCalibrator(sensor, list(reference) * u.AA)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ColorCalWarning)
        with pytest.raises(ConvergenceError) as info:
            cal.fit(ccd)
    text = str(info.value)
    assert "widen search_range" not in text and ". Found: (1) " in text
    return text


def _zero_order(sim, *, row, column, sigma, contrast):
    """A compact (round Gaussian) source ``contrast`` times the frame's peak."""
    data = np.asarray(sim.ccd.data, dtype=float)
    r, c = np.mgrid[:data.shape[0], :data.shape[1]]
    blob = np.exp(-0.5 * (((r - row) / sigma) ** 2 + ((c - column) / sigma) ** 2))
    return CCDData(data + contrast * data.max() * blob, unit="adu", meta=sim.ccd.meta)


def test_a_clean_frame_has_no_cause(nikon):
    """No diagnosis fires on clean frames: level, tilted (0.5 deg, sigma 2 px), with 100
    hot pixels and 300 cosmic rays (up to 7 pixels each)."""
    for kwargs in ({}, {"trace_center": lambda c: 20 + np.tan(np.radians(0.5)) * c},
                   {"imperfections": Imperfections(hot_pixels=100, cosmic_rays=300)}):
        sim = _frame(nikon, **kwargs)
        ex = extract_colors(sim.ccd)
        data = np.asarray(sim.ccd.data)
        assert failure.narrow_tilted_trace(ex) is None
        assert failure.compact_sources(data, ex) is None
        assert failure.wrong_orientation(data, 1) is None
    assert failure.second_order(nikon, 4700.0, 7000.0) is None


def test_a_zero_order_on_the_trace_is_masked_or_named_with_its_column(nikon):
    """A slitless frame's zero-order image on the trace (20 x the spectrum's peak, sigma
    2 px, at column 500): the extraction masks it and the fit converges, listing it in
    ``quality["masked_sources"]``; were the fit to fail, the diagnosis names where to
    mask."""
    sim = _frame(nikon)
    ccd = _zero_order(sim, row=31.5, column=500, sigma=2.0, contrast=20.0)
    cal = ColorFractionCalibrator(nikon, [4700, 7000] * u.AA)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ColorCalWarning)
        sol = cal.fit(ccd)
    columns = [float(m["column"]) for m in sol.quality["masked_sources"]]
    assert any(abs(c - 500) < 3 for c in columns), columns
    found = failure.compact_sources(np.asarray(ccd.data), extract_colors(sim.ccd))
    assert found is not None and "column(s) 500" in str(found) and "mask it" in str(found)
    # beside the trace (in a sideband), fainter: still found
    beside = _zero_order(sim, row=40.0, column=800, sigma=1.5, contrast=3.0)
    found = failure.compact_sources(np.asarray(beside.data), extract_colors(sim.ccd))
    assert found is not None and "column(s) 800" in str(found)


def test_a_narrow_tilted_trace_is_named(nikon):
    """sigma 0.6 px tilted 0.3 deg: the centre crosses 7.8 rows over 1500 columns. (The
    fit itself fails in ~2 minutes here, every CFA pattern tried: the diagnosis of its
    extraction is tested.) The same tilt with sigma 2 px is not blamed."""
    narrow = _frame(nikon, trace_sigma=0.6,
                    trace_center=lambda c: 30.0 + np.tan(np.radians(0.3)) * c)
    found = failure.narrow_tilted_trace(extract_colors(narrow.ccd))
    assert found is not None
    text = str(found)
    assert "profile sigma 0.6" in text and "tilted by 0.30 deg" in text
    assert "rotate the camera" in text and "widen the trace" in text
    wide = _frame(nikon, trace_center=lambda c: 30.0 + np.tan(np.radians(0.3)) * c)
    assert failure.narrow_tilted_trace(extract_colors(wide.ccd)) is None


def test_a_vertical_dispersion_is_named(nikon):
    """The spectrum along the columns (axis 0) fitted as along the rows: the light covers
    half of axis 0 and an eighth of axis 1."""
    data = np.asarray(_frame(nikon, trace_sigma=3.0, dispersion_axis=0).ccd.data)
    found = failure.wrong_orientation(data, 1)
    assert found is not None and "dispersion_axis=0 (--dispersion-axis 0)" in str(found)
    assert failure.wrong_orientation(data, 0) is None  # the right axis: nothing to say


def test_no_room_for_sidebands_with_scattered_light_is_named(nikon):
    """20 rows, a trace of sigma 2.5 px and 2 % scattered light: no sidebands fit, the
    scattered light stays in the samples and the fit fails."""
    sim = _frame(nikon, n_rows=20, trace_sigma=2.5,
                 imperfections=Imperfections(scattered_light=0.02))
    text = _failure(nikon, sim.ccd)
    assert "No background was subtracted" in text and "background_degree=2" in text


def test_strong_second_order_light_is_named():
    """A red set-up (7200-9750 Angstrom) with 30 % second-order light of half the
    wavelength: the reference reaches beyond twice the sensor's blue limit (3500 Å)."""
    kai = SensorResponse.builtin("kai11002-like")
    truth = (7200.0 + 1.7 * np.arange(1500)) * u.AA
    common = dict(n_rows=48, trace_sigma=3.0, noise=False, temperature=3200 * u.K)
    first = simulate_bayer_frame(kai, truth, DETECTOR, **common)
    second = simulate_bayer_frame(kai, truth / 2, DETECTOR, **common)
    rng = np.random.default_rng(2)
    electrons = (np.asarray(first.ccd.data) + 0.3 * np.asarray(second.ccd.data)) * 2.0
    data = np.rint((rng.poisson(electrons) + rng.normal(0.0, 6.0, electrons.shape)) / 2.0)
    text = _failure(kai, CCDData(data, unit="adu", meta=first.ccd.meta), (7200, 9750))
    assert "beyond twice the sensor's blue limit (3500 Angstrom)" in text
    assert "order-blocking (long-pass) filter cutting below 4875 Angstrom" in text


def test_auto_pattern_names_the_cause_too(nikon):
    """``pattern="auto"``: every pattern fails on a frame with no room for sidebands and
    scattered light, and the error names that cause, not "no CFA pattern fits"."""
    sim = _frame(nikon, n_rows=20, trace_sigma=2.5,
                 imperfections=Imperfections(scattered_light=0.02))
    cal = ColorFractionCalibrator(nikon, [4700, 7000] * u.AA,
                                  fit=FitOptions(max_iterations=10))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ColorCalWarning)
        with pytest.raises(ConvergenceError) as info:
            cal.fit(sim.ccd, pattern="auto")
    text = str(info.value)
    assert "no CFA pattern fits" not in text and "widen search_range" not in text
    assert "No background was subtracted" in text
