"""Pixels above the linear part of the response.

A sensor whose response compresses above a knee a few per cent below the header's
``SATURATE`` biases the colour fractions of the brightest pixels. Without a linearity
limit declared (``LINLIMIT``), the extraction excludes the pixels whose level is at or
above `LINEAR_FRACTION` (0.95) of the saturation, decided by the level about each pixel
so that the pixels kept are not cut through their noise.
"""

from __future__ import annotations

import warnings

import astropy.units as u
import numpy as np
import pytest
from astropy.nddata import CCDData

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.detector import KAI11002, Detector
from specutils_colorcal.extract import extract_colors
from specutils_colorcal.extract.stages import LINEAR_FRACTION, above_linear
from specutils_colorcal.fit.zero_point import velocity_zero_point
from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame

REFERENCE = [4700.0, 7000.0] * u.AA
N_COLUMNS = 1200


def _knee(ccd, above=0.05, linlimit=None):
    """``ccd`` through a response linear up to a knee K and compressing smoothly above it,
    ``SATURATE`` written ``above`` over K and reached by the brightest pixels (and
    ``LINLIMIT`` as ``linlimit`` times it)."""
    soft = 1.2 * above
    knee = 0.9 * KAI11002.well_depth / KAI11002.gain / (1 + soft * np.arctanh(above / soft))
    data = np.asarray(ccd.data, dtype=float)
    out = np.where(data > knee, knee * (1 + soft * np.tanh((data / knee - 1) / soft)), data)
    meta = ccd.meta.copy()
    meta["SATURATE"] = float(np.floor((1 + above) * knee))
    if linlimit is not None:
        meta["LINLIMIT"] = linlimit * meta["SATURATE"]
    return CCDData(np.minimum(out, meta["SATURATE"]), unit="adu", meta=meta)


@pytest.fixture(scope="module")
def frames():
    sensor = SensorResponse.builtin("nikon-d5100")
    truth = distorted_solutions(1, N_COLUMNS, *REFERENCE, seed=4)[0]
    sim = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=64, noise=False,
                               temperature=3200 * u.K)
    return sensor, truth, sim.ccd


def _zero_point(sensor, truth, ccd, detector=None):
    cal = ColorFractionCalibrator(sensor, REFERENCE, detector=detector)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (the built-in curve's note)
        sol = cal.fit(ccd)
    return float(velocity_zero_point(sol.wavelength(), truth) / sol.rv_precision), sol


def test_a_knee_below_saturate_biases_the_fit_unless_the_top_is_excluded(frames):
    """Noise-free frames: the knee 5 % below SATURATE moves the zero point by more than
    half a sigma with every pixel up to SATURATE used (LINLIMIT = SATURATE declared: the
    old behaviour), and by less than 0.05 sigma with the default."""
    sensor, truth, linear = frames
    z0, _ = _zero_point(sensor, truth, linear)
    z_all, _ = _zero_point(sensor, truth, _knee(linear, linlimit=1.0))
    z_default, sol = _zero_point(sensor, truth, _knee(linear))
    assert abs(z_all - z0) > 0.5
    assert abs(z_default - z0) < 0.05
    assert sol.quality["excluded"]["saturated"] > 0


def test_a_harder_knee_leaves_part_of_the_bias(frames):
    """A knee 10 % below SATURATE: the default removes most of the bias, not all."""
    sensor, truth, linear = frames
    z0, _ = _zero_point(sensor, truth, linear)
    z_all, _ = _zero_point(sensor, truth, _knee(linear, above=0.10, linlimit=1.0))
    z_default, _ = _zero_point(sensor, truth, _knee(linear, above=0.10))
    assert 0.05 < abs(z_default - z0) < 0.3 * abs(z_all - z0)


def test_a_clean_frame_exposed_to_90_percent_of_the_well_loses_no_pixel():
    """The default excludes nothing in a frame whose brightest pixel is at 90 % of the
    well (the extraction is the one of LINLIMIT = SATURATE, bit for bit)."""
    sensor = SensorResponse.builtin("kai11002-like")
    truth = distorted_solutions(1, 600, seed=3)[0]
    ccd = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=64, seed=8).ccd
    default = extract_colors(ccd)
    top = ccd.copy()
    top.meta["LINLIMIT"] = top.meta["SATURATE"]
    full = extract_colors(top)
    assert default.n_excluded == full.n_excluded
    assert np.array_equal(default.counts, full.counts, equal_nan=True)


def test_the_pixels_kept_are_not_cut_through_their_noise():
    """A flat field 1 % below the linear level, 1 % noise: a cut on each pixel's own
    counts would drop the 16 % it lifts above the level and leave the rest biased low;
    the level about each pixel keeps them all (and the mean unbiased), and a pixel far
    above (a sharp feature) is excluded by its own counts."""
    rng = np.random.default_rng(5)
    level, gain = 10000.0, 1.0
    block = rng.normal(0.99 * level, 100.0, (20, 2000))
    block[10, 1001] = 2 * level
    out = above_linear(block, np.isfinite(block), level, gain, 0.0)
    assert out[10, 1001]
    kept = block[~out]
    assert out.mean() < 0.02
    assert abs(kept.mean() - 0.99 * level) < 5.0  # (a cut on the counts: -29)
    assert (block >= level).mean() > 0.1  # (what a cut on the counts would have dropped)
    assert above_linear(block + 0.05 * level, np.isfinite(block), level, gain, 0.0).all()


def test_a_declared_linearity_limit_replaces_the_fraction(frames):
    """With LINLIMIT (or a Detector's linearity_limit) the fraction is not applied: the
    declared limit is the level, on the counts."""
    sensor, truth, linear = frames
    ccd = _knee(linear)
    declared = _knee(linear, linlimit=0.99)
    ex = extract_colors(declared)
    limit = declared.meta["LINLIMIT"]
    assert ex.n_excluded["saturated"] == int(np.sum(declared.data >= limit)) > 0
    default = extract_colors(ccd)
    assert default.n_excluded["saturated"] > 2 * ex.n_excluded["saturated"]
    det = Detector(well_depth=KAI11002.well_depth, read_noise=KAI11002.read_noise, bits=14,
                   linearity_limit=limit)
    _, sol = _zero_point(sensor, truth, ccd, detector=det)
    assert sol.quality["excluded"]["saturated"] == ex.n_excluded["saturated"]


def test_extract_colors_takes_the_fraction(frames):
    """``extract_colors(linear_fraction=...)``: 1 uses every pixel below the saturation
    (as LINLIMIT = SATURATE), a lower one excludes more; bad values are named."""
    _, _, linear = frames
    ccd = _knee(linear, above=0.10)
    top = ccd.copy()
    top.meta["LINLIMIT"] = top.meta["SATURATE"]
    assert extract_colors(ccd, linear_fraction=1.0).n_excluded == \
        extract_colors(top).n_excluded
    assert extract_colors(ccd, linear_fraction=0.9).n_excluded["saturated"] > \
        extract_colors(ccd).n_excluded["saturated"]
    for value, error in ((1.5, ValueError), (0.0, ValueError), ("0.9", TypeError)):
        with pytest.raises(error, match="linear_fraction"):
            extract_colors(ccd, linear_fraction=value)


def test_the_default_fraction():
    assert LINEAR_FRACTION == 0.95


def test_the_command_line_checks_the_linearity_limit(tmp_path, capsys):
    from specutils_colorcal.cli import main

    code = main(["calibrate", str(tmp_path / "x.fits"), "--sensor", "kai11002-like",
                 "--reference", "4700,7000", "--linearity-limit", "nan"])
    assert code == 2
    assert "argument --linearity-limit: nan: give a positive number" in capsys.readouterr().err
