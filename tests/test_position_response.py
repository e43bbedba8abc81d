"""Colour response that changes with the position on the chip: the sensor's position
term, the simulator's colour shift, the fit with it, and the ``position`` nuisance."""

import warnings

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.detector import KAI11002
from specutils_colorcal.exceptions import ColorCalWarning, SensorFileError
from specutils_colorcal.fit import FitOptions
from specutils_colorcal.fit.models import initial_model
from specutils_colorcal.fit.sensor_terms import (NUISANCES, PositionShifts, SensorPosition,
                                                 check_nuisances)
from specutils_colorcal.fit.systematics import position_block
from specutils_colorcal.fit.zero_point import velocity_zero_point
from specutils_colorcal.sensor.position import META_KEY, PositionResponse
from specutils_colorcal.sensor.uncertainty import error_fingerprint
from specutils_colorcal.simulate import (Imperfections, linear_reference, simulate_arc_frame,
                                         simulate_bayer_frame)

N = 1000
REFERENCE = [4700.0, 7000.0] * u.AA


@pytest.fixture(scope="module")
def sensor():
    return SensorResponse.builtin("nikon-d5100")


@pytest.fixture(scope="module")
def truth():
    return linear_reference(N, 4700 * u.AA, 7000 * u.AA)


def frame(sensor, truth, color_shift=None, *, noise=False, seed=None):
    return simulate_bayer_frame(sensor, truth, KAI11002, n_rows=32, temperature=3200 * u.K,
                                noise=noise, seed=seed,
                                imperfections=Imperfections(color_shift=color_shift))


def fit(sensor, ccd, nuisances=()):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ColorCalWarning)  # the built-in curve's note
        return ColorFractionCalibrator(sensor, REFERENCE,
                                       fit=FitOptions(nuisances=nuisances)).fit(ccd)


def z_score(solution, truth):
    error = velocity_zero_point(solution.wavelength(), truth)
    return float(error / solution.rv_precision)


# ---------------------------------------------------------------- the position term
def test_quadratic_term_values_and_meta_round_trip():
    p = PositionResponse.quadratic({"R": 1 * u.nm, "B": -4 * u.AA}, n_pixels=11)
    assert p.centre == 5.0 and p.half_width == 5.0 and p.degree == 2
    np.testing.assert_allclose(p.shift_angstrom([0, 5, 10, 7.5], "R"), [10, 0, 10, 2.5])
    np.testing.assert_allclose(p.shift_angstrom([0, 5], "G"), [0, 0])  # not named
    np.testing.assert_allclose(p.common(), [0.0, 3.0])
    assert p.shift([0.0], "B").unit == u.AA
    back = PositionResponse.from_meta(p.to_meta())
    assert back == p and back != PositionResponse.quadratic(1 * u.nm, n_pixels=11)


@pytest.mark.parametrize("kwargs, error", [
    (dict(centre=0.0, half_width=0.0, coefficients={"R": [1.0]}), ValueError),
    (dict(centre=np.nan, half_width=1.0, coefficients={"R": [1.0]}), ValueError),
    (dict(centre=0.0, half_width=1.0, coefficients={}), TypeError),
    (dict(centre=0.0, half_width=1.0, coefficients={"R": [np.inf]}), ValueError),
    (dict(centre=0.0, half_width=1.0, coefficients={"R": [1.0], "G": [1.0, 2.0]}),
     ValueError),
    (dict(centre=0.0, half_width=1.0, coefficients={"R": [1.0]}, covariance=np.eye(2)),
     ValueError),
])
def test_bad_position_terms_are_refused(kwargs, error):
    with pytest.raises(error):
        PositionResponse(**kwargs)


def test_edge_shift_needs_a_wavelength():
    with pytest.raises(TypeError, match="Quantity"):
        PositionResponse.quadratic(5.0, n_pixels=10)
    with pytest.raises(u.UnitsError):
        PositionResponse.quadratic(5 * u.s, n_pixels=10)


def test_sensor_file_carries_the_term(sensor, tmp_path):
    cov = np.diag([0.01, 0.04] * 3)
    p = PositionResponse(2003.5, 2003.5, {"R": (0.1, 5.0), "G": (0.0, 4.0), "B": (-0.1, 3.0)},
                         covariance=cov)
    moved = sensor.with_position(p)
    assert sensor.position is None and META_KEY not in sensor.meta  # input unchanged
    moved.write(tmp_path / "s.ecsv")
    back = SensorResponse.read(tmp_path / "s.ecsv")
    assert back.position == p
    np.testing.assert_array_equal(back.position.covariance, cov)
    assert back.select(["R", "G", "B"]).position == p
    assert back.with_position(None).position is None
    # an old file (no term) reads as before
    sensor.write(tmp_path / "old.ecsv")
    assert SensorResponse.read(tmp_path / "old.ecsv").position is None
    assert error_fingerprint(moved) != error_fingerprint(sensor)


def test_bad_term_in_a_file_is_named(sensor, tmp_path):
    table = sensor.to_table()
    table.meta[META_KEY] = {"centre_pixel": 10.0, "colors": ["R"]}
    table.write(tmp_path / "bad.ecsv", format="ascii.ecsv")
    with pytest.raises(SensorFileError, match="bad.ecsv.*position_response"):
        SensorResponse.read(tmp_path / "bad.ecsv")
    with pytest.raises(ValueError, match="lacks"):
        sensor.with_position(PositionResponse(0.0, 1.0, {"G7": [1.0]}))
    with pytest.raises(TypeError, match="PositionResponse"):
        sensor.with_position({"R": 1.0})


# ---------------------------------------------------------------- the simulator
def test_simulated_shift_is_the_sensor_term(sensor, truth):
    shifted = frame(sensor, truth, 5 * u.AA).ccd.data
    same = frame(sensor.with_position(PositionResponse.quadratic(5 * u.AA, n_pixels=N)),
                 truth).ccd.data
    plain = frame(sensor, truth).ccd.data
    np.testing.assert_allclose(shifted, same, rtol=1e-12)
    centre = slice(N // 2 - 1, N // 2 + 1)
    np.testing.assert_allclose(shifted[:, centre], plain[:, centre], rtol=1e-5)
    assert np.max(np.abs(shifted[:, :20] - plain[:, :20]) / plain.max()) > 1e-3
    with pytest.raises(TypeError, match="color_shift"):
        Imperfections(color_shift=5.0)


def test_arc_lines_see_the_term(sensor, truth):
    lines = [4800.0, 5852.49, 6900.0] * u.AA
    moved = sensor.with_position(PositionResponse.quadratic(10 * u.AA, n_pixels=N))
    a = simulate_arc_frame(sensor, truth, lines=lines, noise=False).ccd.data
    b = simulate_arc_frame(moved, truth, lines=lines, noise=False).ccd.data
    x = np.interp(lines.value, truth.value, np.arange(N))
    near = lambda c: slice(int(c) - 3, int(c) + 4)  # noqa: E731
    middle, edge = near(x[1]), near(x[0])
    bright = a > 1e-3 * a.max()
    ratio = np.where(bright, b / np.where(bright, a, 1.0), np.nan)  # (a common scale: the
    k = np.nanmedian(ratio[:, middle])                               # peak is normalised)
    np.testing.assert_allclose(ratio[:, middle][bright[:, middle]], k, rtol=1e-3)
    assert np.nanmax(np.abs(ratio[:, edge] / k - 1)) > 0.005


# ---------------------------------------------------------------- the fit
def test_common_shift_is_degenerate_with_the_solution(sensor, truth):
    """A common shift moves λ(x) by exactly the shift, with nothing in the chi-square."""
    sim = frame(sensor, truth, 5 * u.AA)
    solution = fit(sensor, sim.ccd)
    shift = PositionResponse.quadratic(5 * u.AA, n_pixels=N).shift_angstrom(np.arange(N), "G")
    np.testing.assert_allclose((solution.wavelength() - truth).to_value(u.AA), -shift,
                               atol=0.02)
    assert z_score(solution, truth) < -4.0
    assert solution.quality["reduced_chi2"] < 1e-3


def test_right_position_term_removes_the_bias(sensor, truth):
    shifts = {"R": 7 * u.AA, "G": 5 * u.AA, "B": 3 * u.AA}
    ccd = frame(sensor, truth, shifts, noise=True, seed=11).ccd
    plain = z_score(fit(sensor, ccd), truth)
    right = sensor.with_position(PositionResponse.quadratic(shifts, n_pixels=N))
    assert plain < -3.0
    assert abs(z_score(fit(right, ccd), truth)) < 0.5


def test_position_nuisance_fits_the_differences(sensor, truth):
    """Per-colour shifts about a common part the file holds: with the file's common part
    only, biased; with the nuisance, not (and the curves' coefficients come back)."""
    shifts = {"R": 15 * u.AA, "G": 5 * u.AA, "B": -5 * u.AA}
    ccd = frame(sensor, truth, shifts).ccd
    common = sensor.with_position(PositionResponse.quadratic(5 * u.AA, n_pixels=N))
    off = fit(common, ccd)
    assert z_score(off, truth) < -0.5 and off.quality["reduced_chi2"] > 0.1
    solution = fit(common, ccd, ("position",))
    assert abs(z_score(solution, truth)) < 0.25
    assert solution.quality["reduced_chi2"] < 0.02
    labels = [k for k in solution.nuisances if k.startswith("position")]
    assert len(labels) == 4
    term = PositionShifts(("R", "G", "G", "B"), position=common.position)
    nu = np.array([solution.nuisances[k][0] for k in labels])
    got = term.coefficients(nu)
    assert got["R"][1] - got["B"][1] == pytest.approx(20.0, abs=3.0)
    assert np.mean([v[1] for v in got.values()]) == pytest.approx(5.0, abs=1e-9)


def test_sensor_terms_pieces():
    assert "position" in NUISANCES
    names, priors = check_nuisances(["position"], {"position": 0.3 * u.nm})
    assert names == ("position",) and priors == {"position": pytest.approx(3.0)}
    assert dict(FitOptions(nuisances={"position": 2 * u.AA}).nuisances) == {"position": 2.0}
    with pytest.raises(ValueError, match="two sensor curves"):
        PositionShifts(("G", "G"))
    p = PositionResponse.quadratic({"R": 2 * u.AA, "G": 0 * u.AA}, n_pixels=5)
    term = SensorPosition(("R", "G"), p)

    class _S:
        x = np.arange(5.0)
    term.bind(_S())
    shift, d = term.channel_shift(np.zeros(0))
    np.testing.assert_allclose(shift, [[2, 0.5, 0, 0.5, 2], [0] * 5])
    assert d.shape == (0, 2, 5) and term.n_params == 0


def test_position_error_enters_the_systematic_block(sensor):
    cov = np.zeros((6, 6))
    cov[1, 1] = cov[3, 3] = cov[5, 5] = 3.0  # the u² coefficients, independent
    p = PositionResponse(499.5, 499.5, {"R": (0, 0), "G": (0, 0), "B": (0, 0)},
                         covariance=cov)
    model = initial_model("chebyshev", 3, (0.0, N - 1.0))
    block = position_block(sensor.with_position(p), model, N)
    assert position_block(sensor, model, N) is None
    from specutils_colorcal.fit.models import design_matrix
    b = design_matrix(model, np.arange(N, dtype=float))
    var = np.sum((b @ block) ** 2, axis=1)  # the λ(x) variance it gives
    u2 = ((np.arange(N) - 499.5) / 499.5) ** 2
    np.testing.assert_allclose(var, 1.0 * u2**2, atol=1e-6)  # (3 / 3 curves) u⁴


# ---------------------------------------------------------------- characterisation
def test_term_measured_from_pairs_at_three_positions():
    """Pairs with the spectrum at three places: the table of the first holds the shift
    of its own columns; the common term comes back and the calibrations are unbiased."""
    from specutils_colorcal.characterize.position import fit_position_response

    d5100 = SensorResponse.builtin("nikon-d5100")
    fine = np.arange(4100.0, 7300.0, 5.0)  # (a table interpolated finer than the shift)
    true = SensorResponse(fine * u.AA, {c: d5100.evaluate_angstrom(fine, [c])[0][0]
                                        for c in d5100.colors}, name="fine")
    term = PositionResponse.quadratic(5 * u.AA, n_pixels=N)
    lam0 = linear_reference(N, 4900 * u.AA, 6900 * u.AA)
    step = 2000 / (N - 1) * u.AA
    arcs = [lam0, lam0 - 200 * step, lam0 + 150 * step]
    x0 = np.interp(fine, lam0.value, np.arange(N))  # where pair 0 saw each λ
    table = SensorResponse(fine * u.AA, {c: np.nan_to_num(true.evaluate_angstrom(
        fine - term.shift_angstrom(x0, c), [c])[0][0]) for c in true.colors}, name="pair 0")
    moved = true.with_position(term)
    continua = [frame(moved, lam).ccd for lam in arcs]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ColorCalWarning)
        before = [z_score(ColorFractionCalibrator(table, [a[0].value, a[-1].value] * u.AA)
                          .fit(ccd), a) for ccd, a in zip(continua, arcs)]
        sensor, solutions = fit_position_response(table, continua, arcs)
    assert max(abs(z) for z in before) > 3.0
    for c in ("R", "G", "B"):
        np.testing.assert_allclose(sensor.position.coefficients[c], [0.0, 5.0], atol=0.1)
    assert sensor.position.covariance.shape == (6, 6)
    for solution, lam in zip(solutions, arcs):
        assert abs(z_score(solution, lam)) < 0.1
    with pytest.raises(ValueError, match="already has a position term"):
        fit_position_response(sensor, continua, arcs)


def test_one_pair_measures_no_part_of_the_term(sensor, truth):
    """Every wavelength of one pair falls on one column: a table holding the shift of
    those columns makes the same frames as the shifted curves, whatever the shift (per
    colour too), so one pair says nothing about it."""
    from specutils_colorcal.characterize.pairs import position_from_pairs

    term = PositionResponse.quadratic({"R": 9 * u.AA, "G": 5 * u.AA, "B": -3 * u.AA},
                                      n_pixels=N)
    grid = np.arange(4100.0, 7300.0, 1.0)
    x1 = np.interp(grid, truth.value, np.arange(N))
    table = SensorResponse(grid * u.AA, {c: sensor.evaluate_angstrom(
        grid - term.shift_angstrom(x1, c), [c])[0][0] for c in sensor.colors}, name="pair")
    shifted = frame(sensor.with_position(term), truth).ccd.data
    absorbed = frame(table, truth).ccd.data
    plain = frame(sensor, truth).ccd.data
    scale = plain.max()
    assert np.max(np.abs(shifted - absorbed)) / scale < 2e-4  # the table's interpolation
    assert np.max(np.abs(shifted - plain)) / scale > 20 * np.max(np.abs(shifted - absorbed)) \
        / scale
    with pytest.raises(ValueError, match="two or more pairs"):
        position_from_pairs(table, (truth, None), [], line_list="neon")


def test_paper_method_applies_the_common_part(sensor, truth):
    def z(response, ccd):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ColorCalWarning)
            solution = ColorFractionCalibrator(response, REFERENCE,
                                               fit=FitOptions(method="paper")).fit(ccd)
        return z_score(solution, truth), solution

    term = PositionResponse.quadratic(5 * u.AA, n_pixels=N)
    baseline, _ = z(sensor, frame(sensor, truth).ccd)  # the estimator's own bias
    ccd = frame(sensor, truth, 5 * u.AA).ccd
    plain, _ = z(sensor, ccd)
    right, solution = z(sensor.with_position(term), ccd)
    assert abs(plain - baseline) > 10.0
    assert abs(right - baseline) < 0.5
    assert not any("applies only" in w for w in solution.quality["warnings"])
    per_colour = PositionResponse.quadratic({"R": 7 * u.AA, "G": 5 * u.AA, "B": 3 * u.AA},
                                            n_pixels=N)
    _, solution = z(sensor.with_position(per_colour), frame(sensor, truth, {
        "R": 7 * u.AA, "G": 5 * u.AA, "B": 3 * u.AA}).ccd)
    assert any("method='paper' applies only the part" in w and "2 Angstrom" in w
               for w in solution.quality["warnings"])


def _with_geometry(sensor, lam):
    from specutils_colorcal.sensor.position import GEOMETRY_KEY, geometry_meta

    coef = np.polynomial.polynomial.polyfit(np.arange(lam.size) - 0.5 * (lam.size - 1),
                                            lam.to_value(u.AA), 1)
    return SensorResponse(sensor.wavelength, {c: sensor.qe_table(c) for c in sensor.colors},
                          name="characterised here",
                          meta={GEOMETRY_KEY: geometry_meta(lam.size, 0.5 * (lam.size - 1),
                                                            coef)})


def test_a_frame_moved_along_the_chip_is_told(sensor, truth):
    from specutils_colorcal.sensor.position import characterized_columns, moved_columns

    step = (truth[1] - truth[0])
    elsewhere = _with_geometry(sensor, truth + 100 * step)  # it saw λ 100 px to the left
    here = _with_geometry(sensor, truth)
    assert moved_columns(elsewhere, truth.value) == pytest.approx(100.0, abs=0.01)
    assert moved_columns(here, truth.value) == pytest.approx(0.0, abs=0.01)
    assert moved_columns(sensor, truth.value) is None  # a built-in curve: not known
    assert np.isnan(characterized_columns(here, [1000.0])[0])
    assert characterized_columns(here, [1000.0], clip=True)[0] == 0.0
    ccd = frame(sensor, truth).ccd
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ColorCalWarning)
        moved = ColorFractionCalibrator(elsewhere, REFERENCE).fit(ccd)
        same = ColorFractionCalibrator(here, REFERENCE).fit(ccd)
        term = ColorFractionCalibrator(elsewhere.with_position(
            PositionResponse.quadratic(1 * u.AA, n_pixels=N)), REFERENCE).fit(ccd)
    told = [w for w in moved.quality["warnings"] if "up to 100 columns" in w]
    assert told and "characterize --position-pair" in told[0]
    for solution in (same, term):
        assert not any("columns from where" in w for w in solution.quality["warnings"])


def test_term_error_cancels_where_the_table_was_measured(sensor):
    """A table moved to the centre's response with the term's coefficients: their error
    moves λ(x) only as far as the frame's columns differ from the characterisation's."""
    cov = np.zeros((6, 6))
    cov[1, 1] = cov[3, 3] = cov[5, 5] = 3.0
    p = PositionResponse(499.5, 499.5, {"R": (0, 0), "G": (0, 0), "B": (0, 0)},
                         covariance=cov)
    model = initial_model("chebyshev", 3, (0.0, N - 1.0))
    from astropy.modeling.fitting import LinearLSQFitter

    x = np.arange(N, dtype=float)
    lam = np.linspace(4700.0, 7000.0, N)
    model = LinearLSQFitter()(model, x, lam)
    here = _with_geometry(sensor, lam * u.AA).with_position(p)
    away = _with_geometry(sensor, (lam + 200 * (lam[1] - lam[0])) * u.AA).with_position(p)
    from specutils_colorcal.fit.models import design_matrix

    b = design_matrix(model, x)
    assert np.max(np.abs(b @ position_block(here, model, N))) < 1e-6
    var_away = np.sum((b @ position_block(away, model, N)) ** 2, axis=1)
    var_plain = np.sum((b @ position_block(sensor.with_position(p), model, N)) ** 2, axis=1)
    assert 0.01 < np.max(var_away) < np.max(var_plain)


def test_offsets_of_windows_are_checked():
    from specutils_colorcal.characterize.position import measure_position_response

    lam = np.linspace(5000.0, 6000.0, 100) * u.AA

    class _Solution:
        n_pixels = 100

    with pytest.raises(ValueError, match="one offset per solution"):
        measure_position_response([_Solution(), _Solution()], [lam, lam], offsets=[0])
    with pytest.raises(ValueError, match="lie on the chip"):
        measure_position_response([_Solution(), _Solution()], [lam, lam], offsets=[0, 5])


def test_pairs_that_share_too_little_or_differ_in_shape_are_refused(sensor):
    from astropy.nddata import CCDData

    from specutils_colorcal.characterize.pairs import pair_arc_solution
    from specutils_colorcal.characterize.position import fit_position_response
    from specutils_colorcal.exceptions import FrameError

    narrow = SensorResponse(np.arange(5000.0, 6001.0, 5.0) * u.AA,
                            {c: sensor.evaluate_angstrom(np.arange(5000.0, 6001.0, 5.0),
                                                         [c])[0][0] for c in "RGB"})
    ccd = CCDData(np.ones((8, 400)), unit="adu", meta={"BAYERPAT": "RGGB"})
    inside = np.linspace(5100.0, 5900.0, 400) * u.AA
    with pytest.raises(ValueError, match="pair 1 puts 5850.0-6650.0 Angstrom.*too little"):
        fit_position_response(narrow, [ccd, ccd], [inside, inside + 750 * u.AA])
    with pytest.raises(FrameError, match="pair #1's arc has shape"):
        pair_arc_solution(ccd, "neon", CCDData(np.ones((8, 200)), unit="adu"), None,
                          what="pair #1")
