"""The extraction's fast paths give what the plain definitions give: the sidebands'
clipped means (`specutils_colorcal.extract.background`), the ADC's floor
(`specutils_colorcal.extract.floor`) and the local profile of a window whose colour
rows are whole rows (`specutils_colorcal.extract.profile`)."""

import numpy as np
import pytest

from specutils_colorcal.extract import ExtractionOptions, background, colors, floor
from specutils_colorcal.extract.profile import slot_fractions, slot_weights


def _clipped_means(values, rows):
    """The definition: per column, the values within 5 robust sigma of the median
    (sigma the 84th percentile less the median, at least 0.5), averaged over groups."""
    med = np.nanquantile(values, 0.5, axis=0)
    scale = np.maximum(np.nan_to_num(np.nanquantile(values, 0.8413, axis=0) - med), 0.5)
    with np.errstate(invalid="ignore"):
        keep = np.abs(values - med) <= 5.0 * scale
    step = max(8, int(np.ceil(values.shape[0] / 4)))
    out = []
    for start in range(0, values.shape[0], step):
        k = keep[start:start + step]
        n = k.sum(axis=0)
        out.append((np.where(k, values[start:start + step], 0).sum(axis=0) / n, n,
                    np.where(k, rows[start:start + step], 0).sum(axis=0) / n))
    return [np.array(item) for item in zip(*out)]


@pytest.mark.parametrize("kind", ["integer", "float", "masked"])
def test_sideband_points_match_the_definition(kind):
    rng = np.random.default_rng(3)
    data = np.round(rng.normal(100.0, 8.0, (80, 300)))
    if kind == "float":
        data = data + rng.uniform(0, 1e-3, data.shape)  # not a float32 value
    data[rng.integers(0, 80, 40), rng.integers(0, 300, 40)] += 500.0  # cosmic rays
    bad = np.zeros(data.shape, bool)
    if kind == "masked":
        bad[rng.integers(0, 80, 60), rng.integers(0, 300, 60)] = True
    base = np.full(300, 10)
    for parity in (0, 1):
        got = background._points(data, bad, base, 64, parity)
        rows = np.arange(10 + parity, 74, 2)
        values = np.where(bad[rows], np.nan, data[rows])
        want = _clipped_means(values, np.broadcast_to(rows[:, None], values.shape))
        for g, w in zip(got, want):
            np.testing.assert_allclose(g, w, rtol=1e-13)
        assert np.any(want[1] < 32)  # some values were clipped


@pytest.mark.parametrize("kind", ["integer", "float", "masked", "flat"])
def test_adc_floor_matches_the_definition(kind):
    rng = np.random.default_rng(5)
    data = np.maximum(np.round(rng.normal(3.0, 4.0, (50, 60))), 0.0)
    if kind == "float":
        data = data * 0.37
    if kind == "flat":
        data = np.full((50, 60), 7.0)
    bad = np.zeros(data.shape, bool)
    if kind == "masked":
        bad[rng.random(data.shape) < 0.2] = True
        data[bad & (data == 0)] = -5.0  # masked values below the floor do not count
    good = np.unique(data[~bad])
    want = (good[0], np.mean(data[~bad] == good[0]),
            min(good[1] - good[0], 1.0) if good.size > 1 else 0.0)
    assert floor.adc_floor(data, bad) == pytest.approx(want, rel=1e-15, abs=0)


def test_local_profile_of_whole_colour_rows_matches_the_general_case():
    rng = np.random.default_rng(7)
    h, n = 20, 240
    grid = np.arange(31, 31 + h)
    shape = np.exp(-0.5 * ((grid - 40.3) / 2.5) ** 2)[:, None]
    block = 1e3 * shape * rng.uniform(0.5, 1.5, n) + rng.normal(0, 3.0, (h, n))
    bad = rng.random((h, n)) < 0.02
    inside = np.ones((h, n), bool)
    row_parity = np.broadcast_to(grid[:, None] % 2, (h, n))  # a parity per row
    full = np.array(row_parity)  # the same parities, as any (h, n) array
    got = slot_fractions(block, bad, row_parity, inside=inside)
    want = slot_fractions(block, bad, full, inside=inside)
    np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-17)
    assert np.ptp(want) > 0.1
    row_index = np.broadcast_to(grid[:, None].astype(float), (h, n))
    np.testing.assert_allclose(
        slot_weights(want, bad, row_parity, row_index, centre=np.full(n, 40.3), sigma=2.5,
                     inside=inside),
        slot_weights(want, bad, full, row_index, centre=np.full(n, 40.3), sigma=2.5,
                     inside=inside), rtol=1e-14)


def test_background_modes_of_whole_rows_match_the_general_case():
    rng = np.random.default_rng(11)
    data = np.round(rng.normal(50.0, 5.0, (120, 200)))
    bad = np.zeros(data.shape, bool)
    window = np.arange(50, 70)[:, None]
    back = background.sideband_background(data, bad, window, np.array([[0, 1], [2, 3]]),
                                          gap=4, width=32, smooth=64)
    used = rng.random((20, 200)) > 0.05
    row_index = np.broadcast_to(window, (20, 200))  # a row index per row
    got = back.slot_modes(used, row_index)
    want = back.slot_modes(used, np.array(row_index))
    np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-14 * np.abs(want).max())
    assert got.shape[0] > 4 and np.abs(want).max() > 0


def test_local_profile_interpolation_of_all_rows_is_np_interp_of_each():
    from specutils_colorcal.extract.profile import _binned_median

    rng = np.random.default_rng(8)
    values = rng.normal(1.0, 0.3, (6, 200))
    values[2, 50:90] = np.nan  # an empty bin: filled from its neighbours
    cols_in = np.arange(1.0, 400.0, 2.0)
    cols_out = np.arange(400.0)
    got = _binned_median(values, 11, cols_out, cols_in)
    # the definition: a median per bin, np.interp of each row between the bins' centres
    centres = cols_in[:198].reshape(18, 11).mean(axis=1)
    centres = np.append(centres, cols_in[198:].mean())
    bins = np.concatenate([values, np.full((6, 9), np.nan)], axis=1).reshape(6, 19, 11)
    with pytest.warns(RuntimeWarning, match="All-NaN"):
        med = np.nanmedian(bins, axis=2)
    known = np.isfinite(med[2])
    med[2] = np.interp(np.arange(19), np.arange(19)[known], med[2, known])
    want = np.array([np.interp(cols_out, centres, row) for row in med])
    np.testing.assert_array_equal(got, want)
    assert np.ptp(got[0]) > 0.05


@pytest.mark.parametrize("case", ["inner", "knots and ends", "not finite"])
def test_interpolation_of_all_rows_at_once_is_np_interp_of_each(case):
    from specutils_colorcal.extract.profile import interp_rows

    rng = np.random.default_rng(5)
    xp = np.cumsum(rng.uniform(0.5, 3.0, 12))
    fp = rng.normal(0.0, 1.0, (5, 12)) * 10.0 ** rng.integers(-3, 4, (5, 1))
    x = np.sort(rng.uniform(xp[0], xp[-1], 300))
    if case != "inner":
        x = np.concatenate([[xp[0] - 5.0, xp[0]], x, xp[3:6], [xp[-1], xp[-1] + 1.0]])
    if case == "not finite":
        fp[1, 4] = np.inf
    got = interp_rows(x, xp, fp)
    want = np.array([np.interp(x, xp, row) for row in fp])
    np.testing.assert_array_equal(got, want)
    assert got.shape == (5, x.size) and np.ptp(got[0]) > 0


def test_sidebands_beyond_the_rows_read_count_those_rows_as_unusable():
    # Sidebands wider than 256 rows reach past the rows the extraction reads (the window
    # +- 256 + gap + 48 rows: 93 - 1007 here); those rows are unusable whatever they hold.
    from astropy.nddata import CCDData

    rng = np.random.default_rng(4)
    data = np.round(rng.normal(20.0, 3.0, (1200, 200)))
    data[400:700] += 50.0 * np.exp(-0.5 * ((np.arange(400, 700) - 550) / 40.0) ** 2)[:, None]
    nan_beyond, raised_beyond = data.copy(), data.copy()
    nan_beyond[:93] = np.nan
    raised_beyond[:93] += 4.0  # usable values would move the lower sideband's level

    def extract(frame):
        return colors.extract_colors(CCDData(frame, unit="adu"), ExtractionOptions(
            pattern="RGGB", rows=slice(400, 700), reject=False, background_gap=3,
            background_width=390, window_drift_limit=None))

    a, b = extract(nan_beyond), extract(raised_beyond)
    assert a.background["method"] == "sidebands" and a.background["sidebands"] == 2
    assert a.background["level"] == b.background["level"]
    np.testing.assert_array_equal(a.counts, b.counts)
    assert a.n_excluded == b.n_excluded


def _plain_slot_fractions(block, bad, parity, inside, half=5):
    """The local profile as plain expressions (no arrays written in place)."""
    from specutils_colorcal.extract.profile import _binned_median

    def sums(values):
        return np.stack([np.sum(np.where(parity == s, values, 0.0), axis=0) for s in (0, 1)])

    def per_pixel(per_slot):
        return np.where(parity == 0, per_slot[0][None, :], per_slot[1][None, :])

    good = np.where(bad | ~inside, 0.0, block)
    slot_sum = per_pixel(sums(good))
    incomplete = per_pixel(sums((bad & inside).astype(float))) > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(bad | ~inside | (slot_sum <= 0), np.nan, good / slot_sum)
    complete = np.where(incomplete, np.nan, share)
    share = np.where(np.isfinite(complete).any(axis=1)[:, None], complete, share)
    cols = np.arange(share.shape[1], dtype=float)
    estimate, total_weight = np.zeros_like(share), np.zeros_like(share)
    for q in (0, 1):
        sub = cols[q::2]
        prof = np.clip(np.nan_to_num(_binned_median(share[:, q::2], 2 * half + 1, cols, sub)),
                       0.0, None)
        totals = np.where(np.isfinite(share[:, q::2]), slot_sum[:, q::2], np.nan)
        weight = np.clip(np.nan_to_num(_binned_median(totals, 2 * half + 1, cols, sub)), 0.0,
                         None)
        estimate += weight * prof
        total_weight += weight
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total_weight > 0, estimate / total_weight, 0.0)


@pytest.mark.parametrize("first", [0, 1])
def test_local_profile_written_in_place_is_the_plain_definition(first):
    from specutils_colorcal.extract import profile

    rng = np.random.default_rng(12 + first)
    h, n = 16, 180
    grid = np.arange(first, first + h)
    shape = np.exp(-0.5 * ((grid - first - 7.6) / 2.0) ** 2)[:, None]
    block = 1e3 * shape * rng.uniform(0.5, 1.5, n) + rng.normal(0, 3.0, (h, n))
    bad = rng.random((h, n)) < 0.03
    bad[2, :] = True  # no complete slot in these rows: their shares from incomplete ones
    inside = np.ones((h, n), bool)
    inside[:, 60:90] = np.arange(h)[:, None] > 1  # a window that steps
    row_parity = np.broadcast_to(grid[:, None] % 2, (h, n))
    want = _plain_slot_fractions(block, bad, np.array(row_parity), inside)
    for parity in (row_parity, np.array(row_parity)):  # the rows sliced, or any parities
        np.testing.assert_array_equal(profile.slot_fractions(block, bad, parity,
                                                             inside=inside), want)
    assert np.ptp(want) > 0.1
    assert [s.start for s in profile.parity_rows(row_parity[:, 0])] == [first, 1 - first]
    np.testing.assert_array_equal(profile.parity_rows(np.array([1, 1, 0]))[0], [False, False, True])


@pytest.mark.parametrize("kind", ["integer", "float32", "float", "large", "nan"])
def test_sideband_columns_sorted_as_integers_are_np_sort(kind):
    rng = np.random.default_rng(21)
    values = np.round(rng.normal(3.0, 8.0, (40, 70)))
    values[5, 7] = -0.0
    if kind == "float32":
        values = values + 0.25  # a float32 holds it, an int32 does not
    if kind == "float":
        values = values + 1e-3
    if kind == "large":
        values[3, 3] = 3e9  # beyond an int32
    complete = kind != "nan"
    if not complete:
        values[rng.random(values.shape) < 0.1] = np.nan
    got = background._sorted_columns(values, complete)
    want = np.sort(values, axis=0)
    np.testing.assert_array_equal(got, want)
    assert got.shape == values.shape and np.ptp(np.nan_to_num(want[:, 0])) > 0


def test_background_of_whole_rows_is_evaluated_as_at_every_column():
    rng = np.random.default_rng(22)
    data = np.round(rng.normal(50.0, 5.0, (120, 200))) + np.linspace(0, 3, 200)
    bad = np.zeros(data.shape, bool)
    window = np.arange(50, 70)[:, None]
    labels = np.array([[0, 1], [2, 3]])
    rows = np.broadcast_to(window, (20, 200))  # a row index per row
    got = background.sideband_background(data, bad, window, labels, rows=rows, gap=4,
                                         width=32, smooth=64)
    want = background.sideband_background(data, bad, window, labels, rows=np.array(rows),
                                          gap=4, width=32, smooth=64)
    np.testing.assert_array_equal(got.per_pixel, want.per_pixel)
    np.testing.assert_array_equal(got.variance, want.variance)
    assert np.ptp(want.per_pixel) > 0.5 and np.all(want.variance > 0)


@pytest.mark.parametrize("first", [0, 1])
def test_rejection_of_whole_colour_rows_matches_the_general_case(first):
    from specutils_colorcal.extract.profile import reject_outliers

    rng = np.random.default_rng(30 + first)
    h, n = 14, 150
    grid = np.arange(first, first + h)
    shape = np.exp(-0.5 * ((grid - first - 6.5) / 2.0) ** 2)[:, None]
    expected = 2e3 * shape * rng.uniform(0.8, 1.2, n)
    block = expected + rng.normal(0.0, np.sqrt(expected + 25.0))
    hits = rng.integers(0, h, 12), rng.integers(0, n, 12)
    block[hits] += 3e3  # cosmic rays
    bad = rng.random((h, n)) < 0.02
    row_parity = np.broadcast_to(grid[:, None] % 2, (h, n))
    fractions = slot_fractions(block, bad, row_parity)
    extra = rng.uniform(0.0, 4.0, (h, n))
    got = reject_outliers(block, bad, row_parity, fractions, gain=1.0, read_noise=5.0,
                          extra_var=extra)
    want = reject_outliers(block, bad, np.array(row_parity), fractions, gain=1.0,
                           read_noise=5.0, extra_var=extra)
    np.testing.assert_array_equal(got[0], want[0])
    assert got[1] == want[1] >= 10 and np.mean(got[0][hits]) > 0.8  # rays rejected


@pytest.mark.parametrize("whole", [True, False])
def test_slot_weights_written_in_place_are_the_plain_definition(whole):
    rng = np.random.default_rng(40)
    h, n = 12, 90
    fractions = rng.uniform(0.0, 0.2, (h, n))
    bad = rng.random((h, n)) < 0.05
    inside = np.ones((h, n), bool) if whole else rng.random((h, n)) < 0.9
    parity = np.broadcast_to(np.arange(h)[:, None] % 2, (h, n))
    rows = np.broadcast_to(np.arange(h, dtype=float)[:, None], (h, n))
    centre = 5.5 + 0.3 * np.sin(np.arange(n) / 9.0)

    def sums(values):
        return np.stack([np.sum(np.where(parity == s, values, 0.0), axis=0) for s in (0, 1)])

    full = sums(np.where(inside, fractions, 0.0))
    kept = sums(np.where(bad | ~inside, 0.0, fractions))
    n_all, n_kept = sums(inside.astype(float)), sums((inside & ~bad).astype(float))
    want = np.where(full > 0, kept / full, np.where(n_all > 0, n_kept / n_all, 0.0))
    share = sums(np.where(inside, np.exp(-0.5 * ((rows - centre[None, :]) / 2.5) ** 2), 0.0))
    want = want * share / share.mean(axis=0, keepdims=True)
    got = slot_weights(fractions, bad, parity, rows, centre=centre, sigma=2.5, inside=inside)
    np.testing.assert_allclose(got, want, rtol=1e-14)
    assert np.ptp(want) > 0.05


def test_spline_basis_kept_between_fits_is_the_one_computed():
    from scipy.interpolate import BSpline

    cols = np.arange(1.0, 900.0, 2.0)
    knots = np.concatenate([[1.0] * 4, [300.0, 600.0], [899.0] * 4])
    first = background.spline_basis(cols, knots)
    again = background.spline_basis(cols.copy(), knots.copy())
    want = BSpline.design_matrix(np.clip(cols, 1.0, 899.0), knots, 3).toarray()
    assert again is first and not first.flags.writeable  # kept, and safe from writes
    np.testing.assert_array_equal(first, want)
    other = background.spline_basis(cols[:-1], knots)  # other columns: computed anew
    np.testing.assert_array_equal(other, want[:-1])


@pytest.mark.parametrize("n_y", [1, 2, 3])
def test_sideband_surface_normal_equations_are_the_separable_definition(n_y):
    rng = np.random.default_rng(n_y)
    bx = rng.uniform(0.0, 1.0, (300, 7)) * (rng.random((300, 7)) < 0.5)
    s = rng.uniform(0.1, 2.0, (300, n_y, n_y))
    s = s + s.transpose(0, 2, 1)  # (as the powers' products are)
    got = background._separable_normal(bx, s)
    want = np.einsum("ci,ckl,cj->ikjl", bx, s, bx).reshape(7 * n_y, 7 * n_y)
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=0)
    assert np.abs(got - got.T).max() <= 1e-13 * np.abs(got).max()


@pytest.mark.parametrize("n_y", [1, 2])
def test_sideband_surface_variance_terms_are_the_plain_quadratic_form(n_y):
    rng = np.random.default_rng(10 + n_y)
    bx = rng.uniform(0.0, 1.0, (200, 6)) * (rng.random((200, 6)) < 0.6)
    root = rng.normal(size=(6 * n_y, 6 * n_y))
    cov = (root @ root.T).reshape(6, n_y, 6, n_y)
    got = background._basis_quadratic(bx, cov)
    want = np.einsum("ci,ikjl,cj->ckl", bx, cov, bx)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-13 * np.abs(want).max())
    assert got.shape == (200, n_y, n_y) and np.abs(want).max() > 0


@pytest.mark.parametrize("bad", [None, np.nan, np.inf, -np.inf])
def test_values_made_finite_are_nan_to_num(bad):
    from specutils_colorcal.extract import profile

    values = np.random.default_rng(3).normal(size=(4, 9))
    if bad is not None:
        values[1, 2] = bad
    want = np.nan_to_num(values)
    for finite in (profile._finite, background._finite):
        got = finite(values.copy())
        np.testing.assert_array_equal(got, want)
        assert np.isfinite(got).all()
