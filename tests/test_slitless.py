"""Slitless frames: the simulator's sky and zero order (`specutils_colorcal.simulate`), and
the zero-order image found and masked (`specutils_colorcal.extract.compact`)."""

import warnings

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.exceptions import ConvergenceError, UncharacterisedSensorWarning
from specutils_colorcal.extract import ExtractionOptions, extract_colors
from specutils_colorcal.extract.compact import compact_mask, find_compact_sources
from specutils_colorcal.fit.zero_point import velocity_zero_point
from specutils_colorcal.extract import stages
from specutils_colorcal.simulate import Imperfections, ZeroOrder, simulate_bayer_frame
from specutils_colorcal.simulate.effects import sky_field

N_COLS, N_ROWS = 800, 64
SKY = dict(sky=0.03, sky_gradient=(0.4, 0.6))
ZERO = dict(zero_order=ZeroOrder(3.0, column=250.0, offset=1.0, sigma=2.5))


@pytest.fixture(scope="module")
def sensor():
    return SensorResponse.builtin("nikon-d5100")


@pytest.fixture(scope="module")
def truth():
    return (4720.0 + 2.8 * np.arange(N_COLS)) * u.AA


def _sim(sensor, truth, *, seed=1, noise=True, **effects):
    return simulate_bayer_frame(sensor, truth, n_rows=N_ROWS, trace_sigma=3.0,
                                seed=seed if noise else None, noise=noise,
                                temperature=3200 * u.K,
                                imperfections=Imperfections(**effects) if effects else None)


def _calibrator(sensor):
    return ColorFractionCalibrator(sensor, [4720.0, 4720.0 + 2.8 * (N_COLS - 1)] * u.AA)


# ------------------------------------------------------------------ the simulator
def test_sky_field_has_its_level_and_gradients():
    sky = sky_field((5, 9), 50.0, (0.4, -0.6), np.ones((5, 9)))
    assert sky[2, 4] == pytest.approx(50.0)
    assert sky[2, -1] - sky[2, 0] == pytest.approx(0.4 * 50.0)
    assert sky[-1, 4] - sky[0, 4] == pytest.approx(-0.6 * 50.0)


def test_simulated_sky_and_zero_order_sit_where_asked(sensor, truth):
    plain = _sim(sensor, truth, noise=False)
    sky = _sim(sensor, truth, noise=False, **SKY).ccd.data - plain.ccd.data
    peak = float(plain.ccd.data.max())
    # the sky: 3 % of the brightest pixel at the centre (times the colour's tint <= 1),
    # rising along and across the frame (1.5 times that in the far corner)
    assert 0.0 < sky.max() <= 0.03 * peak * 1.5 + 1e-9
    assert sky[-2:, -2:].mean() > sky[:2, :2].mean() * 2.0
    zero = _sim(sensor, truth, noise=False, **ZERO).ccd.data - plain.ccd.data
    row, col = np.unravel_index(np.argmax(zero), zero.shape)
    assert abs(col - 250) <= 1 and abs(row - (plain.trace_center[250] + 1.0)) <= 1
    assert zero.max() > 2.0 * peak
    with pytest.raises(ValueError, match="sky_gradient"):
        Imperfections(sky=0.1, sky_gradient=(3.0, 0.0))
    with pytest.raises(ValueError, match="sigma"):
        ZeroOrder(1.0, sigma=0.0)
    with pytest.raises(TypeError, match="ZeroOrder"):
        Imperfections(zero_order=3.0)


# ------------------------------------------------------------------ finding it
def test_the_zero_order_is_found_and_nothing_else(sensor, truth):
    frame = _sim(sensor, truth, **SKY, **ZERO).ccd.data
    found = find_compact_sources(frame, np.zeros(frame.shape, bool))
    assert len(found) == 1
    source = found[0]
    assert source.column == pytest.approx(250.0, abs=0.5)
    assert source.row == pytest.approx(31.5 + 1.0, abs=0.5)
    assert 2.0 < source.sigma < 3.5 and source.radius > 3 * source.sigma
    # cosmic rays, hot pixels, a sky gradient, a narrow tilted trace: no compact source
    flawed = _sim(sensor, truth, hot_pixels=200, cosmic_rays=200, **SKY).ccd.data
    assert find_compact_sources(flawed, np.zeros(flawed.shape, bool)) == []
    narrow = simulate_bayer_frame(sensor, truth, n_rows=N_ROWS, trace_sigma=0.6, seed=3,
                                  trace_center=lambda x: 30.0 + 0.0052 * x,
                                  temperature=3200 * u.K).ccd.data
    assert find_compact_sources(narrow, np.zeros(narrow.shape, bool)) == []


def test_compact_mask_is_a_disc(sensor, truth):
    frame = _sim(sensor, truth, **ZERO).ccd.data
    source = find_compact_sources(frame, np.zeros(frame.shape, bool))[0]
    mask = compact_mask(frame.shape, [source])
    assert mask.sum() == pytest.approx(np.pi * source.radius**2, rel=0.1)
    assert mask[int(round(source.row)), int(round(source.column))]


def test_extraction_masks_the_zero_order_and_says_so(sensor, truth):
    ccd = _sim(sensor, truth, **SKY, **ZERO).ccd
    ex = extract_colors(ccd)
    assert len(ex.compact_sources) == 1 and ex.n_excluded["masked"] > 50
    assert ex.forward_data(sensor, gain=1.0, read_noise=5.0).meta["masked_sources"][0][
        "column"] == pytest.approx(250.0, abs=0.5)
    # a fixed window finds it too (in the rows it reads), and a frame's own mask stays
    mask = np.zeros(ccd.shape, bool)
    mask[5, 600:610] = True
    ccd.mask = mask
    fixed = extract_colors(ccd, ExtractionOptions(rows=slice(20, 44)))
    assert len(fixed.compact_sources) == 1
    assert fixed.compact_sources[0].column == pytest.approx(250.0, abs=0.5)
    assert not ccd.mask[32, 250]  # (the input is not changed)


def test_clean_frames_have_no_compact_source(sensor, truth):
    """A frame's mask next to the trace (a masked block) is no compact source."""
    ccd = _sim(sensor, truth, hot_pixels=50, cosmic_rays=50).ccd
    mask = np.zeros(ccd.shape, bool)
    mask[25:38, 300:340] = True  # across the trace
    ccd.mask = mask
    ex = extract_colors(ccd)
    assert ex.compact_sources == ()
    assert 0 < ex.n_excluded["masked"] <= mask.sum()


def test_a_slitless_frame_calibrates_once_its_zero_order_is_masked(sensor, truth,
                                                                   monkeypatch):
    ccd = _sim(sensor, truth, **SKY, **ZERO).ccd
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UncharacterisedSensorWarning)
        sol = _calibrator(sensor).fit(ccd)
        with monkeypatch.context() as patch:  # the zero order left in: no convergence
            patch.setattr(stages, "find_compact_sources", lambda data, bad, **kw: [])
            with pytest.raises(ConvergenceError):
                _calibrator(sensor).fit(ccd)
    z = float(velocity_zero_point(sol.wavelength(), truth) / sol.rv_precision)
    assert abs(z) < 3.0 and sol.quality["reduced_chi2"] < 1.15
    (source,) = sol.quality["masked_sources"]
    assert source["column"] == pytest.approx(250.0, abs=0.5)


def test_the_qa_figure_shades_the_masked_columns(sensor, truth):
    pytest.importorskip("matplotlib")
    from matplotlib.patches import Polygon, Rectangle

    ccd = _sim(sensor, truth, **ZERO).ccd
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UncharacterisedSensorWarning)
        sol = _calibrator(sensor).fit(ccd)
    fig = sol.plot()
    spans = [p for p in fig.axes[0].patches if isinstance(p, (Polygon, Rectangle))]
    assert spans
    lo, hi = sorted(spans[0].get_xy()[:, 0])[::len(spans[0].get_xy()) - 1] \
        if isinstance(spans[0], Polygon) else (spans[0].get_x(),
                                               spans[0].get_x() + spans[0].get_width())
    assert lo < 250.0 < hi
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert "compact source masked (zero order)" in labels


def test_the_trace_width_is_measured_under_a_sky_gradient(sensor, truth):
    """A sky rising across the rows is no wider profile: the window and the sidebands
    stay where the trace's width puts them (with the outer parts' median as the
    background: 10.7 and 11.4 px, and a window of every row)."""
    def extract(**sky):
        return extract_colors(simulate_bayer_frame(
            sensor, truth, n_rows=N_ROWS, trace_sigma=3.0, seed=4, temperature=3200 * u.K,
            fill_fraction=0.6, imperfections=Imperfections(**sky) if sky else None).ccd)

    plain = extract()
    across = extract(sky=0.3, sky_gradient=(0.0, 1.0))
    both = extract(sky=0.3, sky_gradient=(0.4, 0.6))
    assert plain.profile_sigma == pytest.approx(3.0, abs=0.05)
    assert across.profile_sigma == pytest.approx(3.0, abs=0.1)
    assert both.profile_sigma < 3.6
    assert "trace found" in across.window and "trace found" in both.window


def test_a_line_lamps_emission_lines_are_not_masked(sensor, truth):
    """Several compact sources along the trace are a line spectrum, not a zero order."""
    def lines(lam):
        lam = np.asarray(lam, float)
        return 0.02 + sum(np.exp(-0.5 * ((lam - c) / 8.0) ** 2)  # (round: 3 px)
                          for c in (5000.0, 5400.0, 5800.0, 6200.0, 6600.0))

    ccd = simulate_bayer_frame(sensor, truth, n_rows=N_ROWS, trace_sigma=3.0, seed=2,
                               lamp_spectrum=lines).ccd
    assert len(find_compact_sources(ccd.data, np.zeros(ccd.shape, bool), max_sources=9)) > 2
    ex = extract_colors(ccd)
    assert ex.compact_sources == () and ex.n_excluded["masked"] == 0


# ------------------------------------------------------------------ wide zero orders
@pytest.mark.parametrize("sigma", [2.55, 4.25])  # FWHM 6 and 10 px
def test_a_wide_zero_order_on_the_trace_is_found_and_masked(sensor, truth, sigma):
    """A zero order of FWHM 6-10 px centred on the trace (as bright as its peak) lifts
    the medians and the scatter it is measured against: it was missed, and the fit was
    off by -1.4 and -3.4 sigma with reduced chi-square 182 and 475. Measured again
    without its neighbourhood it is found, masked, and the fit is unbiased."""
    ccd = _sim(sensor, truth, **SKY, zero_order=ZeroOrder(1.0, column=400.0, offset=0.0,
                                                          sigma=sigma)).ccd
    (source,) = find_compact_sources(ccd.data, np.zeros(ccd.shape, bool))
    assert source.column == pytest.approx(400.0, abs=1.0)
    assert 0.8 * sigma < source.sigma < 1.6 * sigma and source.radius > 3 * source.sigma
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UncharacterisedSensorWarning)
        sol = _calibrator(sensor).fit(ccd)
    z = float(velocity_zero_point(sol.wavelength(), truth) / sol.rv_precision)
    assert abs(z) < 1.0 and sol.quality["reduced_chi2"] < 1.15
    assert len(sol.quality["masked_sources"]) == 1


def test_the_zero_order_mask_can_be_switched_off_or_forced(sensor, truth):
    """``reject=("outliers",)`` keeps the compact sources in (the extraction of a
    finder that finds none); naming "all-sources" masks every one found, also the five
    lines a line lamp's trace holds."""
    ccd = _sim(sensor, truth, **SKY, **ZERO).ccd
    kept = extract_colors(ccd, ExtractionOptions(reject=("outliers",)))
    assert kept.compact_sources == () and kept.n_excluded["masked"] == 0
    import specutils_colorcal.extract.stages as st
    finder = st.find_compact_sources
    try:
        st.find_compact_sources = lambda data, bad, **kw: []
        none = extract_colors(ccd)
    finally:
        st.find_compact_sources = finder
    assert np.array_equal(kept.counts, none.counts, equal_nan=True)
    assert len(extract_colors(ccd).compact_sources) == 1

    def lines(lam):
        lam = np.asarray(lam, float)
        return 0.02 + sum(np.exp(-0.5 * ((lam - c) / 8.0) ** 2)
                          for c in (5000.0, 5400.0, 5800.0, 6200.0, 6600.0))

    lamp = simulate_bayer_frame(sensor, truth, n_rows=N_ROWS, trace_sigma=3.0, seed=2,
                                lamp_spectrum=lines).ccd
    assert extract_colors(lamp).compact_sources == ()
    forced = extract_colors(lamp, ExtractionOptions(reject=("outliers", "all-sources")))
    assert len(forced.compact_sources) >= 5 and forced.n_excluded["masked"] > 0


@pytest.mark.parametrize("reject, error, needle", [
    (("outliers", "bogus"), ValueError, "reject names 'bogus'"),
    ("bogus", TypeError, "reject must be True, False or names among"),
    (("sources", "all-sources"), ValueError, "both 'sources' and 'all-sources'"),
    (3, TypeError, "reject must be True, False or names among"),
])
def test_reject_is_checked(reject, error, needle):
    with pytest.raises(error, match=needle):
        ExtractionOptions(reject=reject)
    assert ExtractionOptions(reject=["all-sources", "outliers"]).reject == (
        "outliers", "all-sources")
    assert ExtractionOptions(reject=False).source_masking == "auto"
    assert not ExtractionOptions(reject=("sources",)).rejects_outliers


@pytest.mark.parametrize("argv, reject", [
    ([], True), (["--no-reject"], False), (["--compact-sources", "off"], ("outliers",)),
    (["--no-reject", "--compact-sources", "off"], ()),
    (["--compact-sources", "force"], ("outliers", "all-sources")),
])
def test_the_command_line_switches_the_zero_order_mask(argv, reject):
    import argparse

    from specutils_colorcal.cli._common import add_calibrator_options, options_from_args

    parser = argparse.ArgumentParser()
    add_calibrator_options(parser)
    extraction, _ = options_from_args(parser.parse_args(argv))
    assert extraction.reject == reject
