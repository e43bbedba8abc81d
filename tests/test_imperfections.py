"""The imperfections of simulated frames (`specutils_colorcal.simulate.effects`) and how
`simulate_bayer_frame` applies them: each effect of the size asked for, and no other."""

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal.detector import Detector
from specutils_colorcal.simulate import Imperfections, simulate_bayer_frame
from specutils_colorcal.simulate.effects import (apply_crosstalk, compress, defect_field,
                                                 scattered_light_field)

N_COLS, N_ROWS = 300, 48
DETECTOR = Detector(gain=2.0, read_noise=6.0, well_depth=30000.0, bits=16)


@pytest.fixture(scope="module")
def truth():
    return (4800.0 + 7.0 * np.arange(N_COLS)) * u.AA


def _frame(kai_sensor, truth, **kwargs):
    kwargs.setdefault("seed", 5)
    return simulate_bayer_frame(kai_sensor, truth, DETECTOR, n_rows=N_ROWS, trace_sigma=3.0,
                                **kwargs)


# ------------------------------------------------------------------ Imperfections
def test_imperfections_are_off_by_default_and_validated():
    assert not Imperfections().any
    for kwargs in ({"offset": -1.0}, {"scattered_light": 1e-3}, {"hot_pixels": 1},
                   {"cosmic_rays": 1}, {"crosstalk": 0.01}, {"nonlinearity": 0.02},
                   {"declare_linearity_limit": True}):
        assert Imperfections(**kwargs).any, kwargs
    with pytest.raises(ValueError, match="crosstalk"):
        Imperfections(crosstalk=0.2)
    with pytest.raises(ValueError, match="linear_fraction"):
        Imperfections(linear_fraction=1.0)
    with pytest.raises(ValueError, match="hot_pixels"):
        Imperfections(hot_pixels=-1)
    with pytest.raises(ValueError, match="scattered_light"):
        Imperfections(scattered_light=-0.1)


# ------------------------------------------------------------------ crosstalk
def test_crosstalk_moves_the_fraction_to_the_four_nearest_neighbours(rng):
    e = rng.uniform(100.0, 1000.0, (9, 11))
    f = 0.03
    out = apply_crosstalk(e, f)
    r, c = 4, 5
    expected = ((1 - 4 * f) * e[r, c]
                + f * (e[r - 1, c] + e[r + 1, c] + e[r, c - 1] + e[r, c + 1]))
    assert out[r, c] == pytest.approx(expected, rel=1e-12)
    # a single pixel's electrons: 1 - 4f stay, f in each side neighbour, none diagonal
    spike = np.zeros((5, 5))
    spike[2, 2] = 1000.0
    one = apply_crosstalk(spike, f)
    assert one[2, 2] == pytest.approx(1000.0 * (1 - 4 * f))
    for rr, cc in ((1, 2), (3, 2), (2, 1), (2, 3)):
        assert one[rr, cc] == pytest.approx(1000.0 * f)
    assert np.all(one[[1, 1, 3, 3], [1, 3, 1, 3]] == 0.0)
    assert one.sum() == pytest.approx(1000.0, rel=1e-12)


def test_crosstalk_conserves_electrons_except_at_the_edges(rng):
    e = np.pad(rng.uniform(100.0, 1000.0, (8, 8)), 1)  # nothing near the edges
    before = e.copy()
    out = apply_crosstalk(e, 0.05)
    assert out.sum() == pytest.approx(e.sum(), rel=1e-12)
    np.testing.assert_array_equal(e, before)  # the input is not modified
    # at an edge the share crossing it is lost: f per edge crossed
    edge = np.zeros((3, 3))
    edge[0, 0] = 100.0
    assert apply_crosstalk(edge, 0.05).sum() == pytest.approx(100.0 * (1 - 2 * 0.05))
    zero = apply_crosstalk(e, 0.0)
    assert zero is not e and np.array_equal(zero, e)


# ------------------------------------------------------------------ scattered light
def test_scattered_light_field_has_the_level_asked_for_and_is_smooth():
    shape = (60, 500)
    field = scattered_light_field(shape, 40.0, np.ones(shape), np.random.default_rng(1))
    assert field.max() == pytest.approx(40.0, rel=1e-12)
    assert field.min() > 0.25 * 40.0  # a broad glow over a crop of the sensor
    assert np.max(np.abs(np.diff(field, axis=1))) < 0.01 * 40.0
    assert np.max(np.abs(np.diff(field, axis=0))) < 0.01 * 40.0
    # tinted: each pixel times its colour weight
    tint = np.tile([[1.0, 0.5], [0.5, 0.25]], (30, 250))
    tinted = scattered_light_field(shape, 40.0, tint, np.random.default_rng(1))
    np.testing.assert_allclose(tinted, field * tint, rtol=1e-12)
    # seeded
    again = scattered_light_field(shape, 40.0, np.ones(shape), np.random.default_rng(1))
    np.testing.assert_array_equal(again, field)


# ------------------------------------------------------------------ defects
def test_defect_field_counts_and_ranges():
    shape = (50, 400)
    hot, cosmic = defect_field(shape, 120, 0, np.random.default_rng(3))
    assert np.count_nonzero(hot) == 120 and not cosmic.any()
    assert hot[hot > 0].min() >= 300.0 and hot.max() <= 3e4
    hot, cosmic = defect_field(shape, 0, 80, np.random.default_rng(4))
    assert not hot.any() and cosmic.min() == 0.0 and cosmic.max() <= 5e4


def test_cosmic_rays_are_log_uniform_1e3_to_5e4_electrons_over_1_to_4_pixels():
    from scipy import stats

    # one ray per field: its electrons are the field's sum (rays at the last row or
    # column lose the part that leaves the frame: 1 % of them here)
    rng = np.random.default_rng(5)
    totals, sizes = [], []
    for _ in range(400):
        cosmic = defect_field((200, 200), 0, 1, rng)[1]
        totals.append(cosmic.sum())
        sizes.append(np.count_nonzero(cosmic))
    totals, sizes = np.array(totals), np.array(sizes)
    assert totals.max() <= 5e4 * (1 + 1e-12)
    assert np.mean(totals >= 1e3) > 0.97
    u01 = np.log(totals[totals >= 1e3] / 1e3) / np.log(50.0)  # uniform on [0, 1]
    assert stats.kstest(u01, "uniform").pvalue > 1e-3
    assert set(sizes) <= {1, 2, 3, 4} and abs(np.mean(sizes) - 2.5) < 0.25
    assert all(np.mean(sizes == k) > 0.15 for k in (1, 2, 3, 4))


# ------------------------------------------------------------------ non-linearity
def test_compress_is_linear_below_the_knee_and_loses_the_fraction_at_the_well():
    well, loss, knee = 30000.0, 0.02, 0.8
    e = np.linspace(0.0, well, 3001)
    out = compress(e, well, loss, knee)
    below = e <= knee * well
    np.testing.assert_array_equal(out[below], e[below])
    assert np.all(out[~below] < e[~below])
    assert out[-1] == pytest.approx(well * (1 - loss), rel=1e-12)
    assert np.all(np.diff(out) > 0)  # still monotonic: a reading maps back to one level
    np.testing.assert_array_equal(compress(e, well, 0.0, knee), e)


# ------------------------------------------------------------------ in a frame
def test_offset_is_added_to_every_pixel_and_nothing_else(kai_sensor, truth):
    clean = _frame(kai_sensor, truth).ccd.data
    shifted = _frame(kai_sensor, truth, imperfections=Imperfections(offset=3.0)).ccd.data
    np.testing.assert_allclose(shifted - clean, 3.0, atol=1e-9)
    ideal = _frame(kai_sensor, truth, noise=False).ccd.data
    ideal_shifted = _frame(kai_sensor, truth, noise=False,
                           imperfections=Imperfections(offset=-2.5)).ccd.data
    np.testing.assert_allclose(ideal_shifted - ideal, -2.5, atol=1e-9)


def test_a_low_pedestal_clips_the_noise_at_zero(kai_sensor, truth):
    dark_rows = slice(0, 8)  # far from the trace: read noise only (3 ADU rms)
    low = _frame(kai_sensor, truth, pedestal=2.0).ccd
    high = _frame(kai_sensor, truth, pedestal=100.0).ccd
    assert low.data.min() == -2.0 and high.data.min() > -100.0
    at_floor = np.mean(low.data[dark_rows] == -2.0)
    # P(noise <= -1.5 ADU) for 3 ADU rms: 0.31 (rounding, then clipping)
    assert at_floor == pytest.approx(0.31, abs=0.04)
    assert np.mean(high.data[dark_rows] <= -2.0) == pytest.approx(0.31, abs=0.04)
    assert low.meta["SATURATE"] == pytest.approx(high.meta["SATURATE"])  # the well limits


def test_crosstalk_and_scattered_light_in_a_noiseless_frame(kai_sensor, truth):
    ideal = _frame(kai_sensor, truth, noise=False).ccd.data
    mixed = _frame(kai_sensor, truth, noise=False,
                   imperfections=Imperfections(crosstalk=0.02)).ccd.data
    np.testing.assert_allclose(mixed, apply_crosstalk(ideal, 0.02), rtol=1e-12, atol=1e-12)
    glow = _frame(kai_sensor, truth, noise=False,
                  imperfections=Imperfections(scattered_light=0.01)).ccd.data - ideal
    assert glow.min() > 0
    assert glow.max() == pytest.approx(0.01 * ideal.max(), rel=1e-6)
    # tinted per colour: the four pixels of a cell see different levels
    cell = glow[20:22, 150:152]
    assert np.ptp(cell) > 0.05 * cell.max()


def test_hot_pixels_and_cosmic_rays_in_a_frame(kai_sensor, truth):
    """On a faint frame (3 ADU of noise) every hot pixel (>= 150 ADU) stands out."""
    faint = {"fill_fraction": 0.002}
    ideal = _frame(kai_sensor, truth, noise=False, **faint).ccd.data
    hot = _frame(kai_sensor, truth, imperfections=Imperfections(hot_pixels=50), **faint)
    assert np.count_nonzero(hot.ccd.data - ideal > 60.0) == 50
    rays = _frame(kai_sensor, truth, imperfections=Imperfections(cosmic_rays=40), **faint)
    n_hit = np.count_nonzero(rays.ccd.data - ideal > 60.0)
    assert 30 <= n_hit <= 160  # 1-4 pixels a hit (the faintest shares hide in the noise)
    assert np.count_nonzero(_frame(kai_sensor, truth, **faint).ccd.data - ideal > 60.0) == 0
    with pytest.raises(ValueError, match="noise=True"):
        _frame(kai_sensor, truth, noise=False, imperfections=Imperfections(cosmic_rays=3))


def test_nonlinearity_and_the_linearity_limit_keyword(kai_sensor, truth):
    effects = Imperfections(nonlinearity=0.03, linear_fraction=0.7)
    ideal = _frame(kai_sensor, truth, noise=False).ccd.data
    bent = _frame(kai_sensor, truth, noise=False, imperfections=effects).ccd
    knee_adu = 0.7 * DETECTOR.well_depth / DETECTOR.gain
    low = ideal < knee_adu
    np.testing.assert_allclose(bent.data[low], ideal[low], rtol=1e-12)
    assert np.all(bent.data[~low] < ideal[~low]) and (~low).any()
    assert "LINLIMIT" not in bent.meta
    declared = _frame(kai_sensor, truth, noise=False, imperfections=Imperfections(
        nonlinearity=0.03, linear_fraction=0.7, declare_linearity_limit=True)).ccd
    assert declared.meta["LINLIMIT"] == pytest.approx(knee_adu)
    np.testing.assert_array_equal(declared.data, bent.data)


def test_each_effect_keeps_its_own_random_stream(kai_sensor, truth):
    """Adding scattered light or cosmic rays does not move the hot pixels."""
    faint = {"fill_fraction": 0.002}
    ideal = _frame(kai_sensor, truth, noise=False, **faint).ccd.data

    def hot_pixels(**effects):
        data = _frame(kai_sensor, truth, imperfections=Imperfections(hot_pixels=30, **effects),
                      **faint).ccd.data
        return {tuple(p) for p in np.argwhere(data - ideal > 60.0)}

    alone = hot_pixels()
    assert len(alone) == 30
    assert hot_pixels(scattered_light=0.001) == alone
    assert alone <= hot_pixels(cosmic_rays=5)


def test_the_declared_linearity_limit_excludes_pixels_like_saturation(kai_sensor, truth):
    from specutils_colorcal.extract import ExtractionOptions, extract_colors

    effects = Imperfections(nonlinearity=0.03, linear_fraction=0.7,
                            declare_linearity_limit=True)
    ccd = _frame(kai_sensor, truth, imperfections=effects).ccd
    rows = slice(10, 38)
    ex = extract_colors(ccd, ExtractionOptions(background="none"), rows=rows)
    above = int(np.sum(ccd.data[rows] >= ccd.meta["LINLIMIT"]))
    assert above > 0 and ex.n_excluded["saturated"] == above
    undeclared = ccd.copy()
    del undeclared.meta["LINLIMIT"]
    plain = extract_colors(undeclared, ExtractionOptions(background="none"), rows=rows)
    assert plain.n_excluded["saturated"] == int(np.sum(ccd.data[rows] >= ccd.meta["SATURATE"]))
