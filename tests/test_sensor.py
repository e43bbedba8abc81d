"""SensorResponse: Eq. 2 and its derivative, PCHIP shape preservation, ECSV I/O,
built-in sensors and the one-line errors for malformed sensor files."""

import astropy.units as u
import numpy as np
import pytest
from astropy.table import Table
from astropy.tests.helper import assert_quantity_allclose
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from specutils_colorcal.exceptions import SensorFileError
from specutils_colorcal.sensor import SensorResponse, available_sensors, resolve_sensor

# Hand-made curves, linear in wavelength: PCHIP reproduces linear data exactly, so
# Eq. 2 and its derivative have closed forms at every wavelength, not only at nodes.
_A, _B = 0.05, 2.0e-4      # R = A + B (λ - 5000 Å)
_C, _D = 0.40, -1.0e-4     # G = C + D (λ - 5000 Å)
_GRID = np.arange(5000.0, 6001.0, 50.0)


def _linear_sensor():
    dl = _GRID - 5000.0
    return SensorResponse(_GRID * u.AA, {"R": _A + _B * dl, "G": _C + _D * dl}, name="linear")


def _one_line(exc_info):
    message = str(exc_info.value)
    assert "\n" not in message
    return message


def _write_table(path, columns, units=None, meta=None):
    table = Table()
    for name, values in columns.items():
        table[name] = values
        if units and name in units:
            table[name].unit = units[name]
    if meta is not None:
        table.meta.update(meta)
    table.write(path, format="ascii.ecsv")
    return path


# ----------------------------------------------------------------------------- Eq. 2
def test_color_fraction_matches_closed_form_between_nodes():
    sensor = _linear_sensor()
    lam = np.linspace(5000.0, 6000.0, 377)  # mostly between the 50 Å nodes
    dl = lam - 5000.0
    r, g = _A + _B * dl, _C + _D * dl
    assert_allclose(sensor.color_fraction(lam * u.AA, "R"), r / (r + g), rtol=1e-12)
    assert_allclose(sensor.color_fraction(lam * u.AA, "G"), g / (r + g), rtol=1e-12)
    # dF_R/dλ = (B G - R D) / (R + G)^2
    expected = (_B * g - r * _D) / (r + g) ** 2
    assert_quantity_allclose(sensor.color_fraction_derivative(lam * u.AA, "R"),
                             expected / u.AA, rtol=1e-9)
    assert_quantity_allclose(sensor.color_fraction_derivative(lam * u.AA, "G"),
                             -expected / u.AA, rtol=1e-9)


def test_color_fraction_at_nodes_of_three_curves():
    lam = np.arange(400.0, 700.1, 5.0) * u.nm
    rng = np.random.default_rng(5)
    qe = {c: rng.uniform(0.01, 0.5, lam.size) for c in ("R", "G", "B")}
    sensor = SensorResponse(lam, qe)
    total = qe["R"] + qe["G"] + qe["B"]
    frac = sensor.color_fraction(lam)
    assert frac.shape == (3, lam.size)
    for i, c in enumerate(sensor.colors):
        assert_allclose(frac[i], qe[c] / total, rtol=1e-12)
    assert_allclose(sensor.qe(lam, "G"), qe["G"], rtol=1e-12)


def test_fractions_sum_to_one_and_stay_in_unit_interval(kai_sensor):
    lam = np.linspace(3500.0, 9999.0, 5001) * u.AA
    frac = kai_sensor.color_fraction(lam)
    assert_allclose(frac.sum(axis=0), 1.0, rtol=0, atol=1e-12)
    assert frac.min() >= 0.0 and frac.max() <= 1.0
    assert_allclose(kai_sensor.color_fraction_derivative(lam).sum(axis=0).value, 0.0,
                    atol=1e-12)


def test_derivative_matches_finite_differences(kai_sensor):
    lam = np.linspace(4700.0, 7000.0, 97) + 0.37   # avoid the 50 Å knots
    h = 1e-3
    for c in kai_sensor.colors:
        numeric = (kai_sensor.color_fraction((lam + h) * u.AA, c)
                   - kai_sensor.color_fraction((lam - h) * u.AA, c)) / (2 * h)
        assert_allclose(kai_sensor.color_fraction_derivative(lam * u.AA, c).to_value(1 / u.AA),
                        numeric, rtol=1e-5, atol=1e-10)


def test_units_are_honoured():
    sensor = _linear_sensor()
    assert_allclose(sensor.color_fraction(550.0 * u.nm, "R"),
                    sensor.color_fraction(5500.0 * u.AA, "R"), rtol=1e-14)
    assert_quantity_allclose(sensor.wavelength_range, [5000.0, 6000.0] * u.AA)
    with pytest.raises(TypeError, match="Quantity"):
        sensor.color_fraction(5500.0, "R")
    with pytest.raises(u.UnitsError, match="s"):
        sensor.color_fraction(5500.0 * u.s, "R")
    with pytest.raises(KeyError, match="'B'"):
        sensor.color_fraction(5500.0 * u.AA, "B")


def test_outside_the_table_is_nan():
    sensor = _linear_sensor()
    values = sensor.color_fraction([4990.0, 5500.0, 6010.0] * u.AA, "R")
    assert np.isnan(values[0]) and np.isnan(values[2]) and np.isfinite(values[1])


def test_select_renormalises_fractions(kai_sensor):
    two = kai_sensor.select(["G", "R"])
    assert two.colors == ("G", "R")
    lam = np.linspace(5000.0, 6500.0, 31) * u.AA
    g, r = kai_sensor.qe(lam, "G"), kai_sensor.qe(lam, "R")
    assert_allclose(two.color_fraction(lam, "G"), g / (g + r), rtol=1e-12)


def test_qe_table_is_a_copy(kai_sensor):
    table = kai_sensor.qe_table("R")
    table[:] = -1.0
    assert kai_sensor.qe_table("R").min() >= 0.0


# ----------------------------------------------------------------------------- PCHIP
def _assert_no_overshoot(sensor, color, samples, grid_aa):
    dense = np.linspace(grid_aa[0], grid_aa[-1], 40 * (grid_aa.size - 1) + 1)
    values = sensor.qe(dense * u.AA, color)
    index = np.clip(np.searchsorted(grid_aa, dense, side="right") - 1, 0, grid_aa.size - 2)
    lo = np.minimum(samples[index], samples[index + 1])
    hi = np.maximum(samples[index], samples[index + 1])
    tol = 1e-12 * max(1.0, samples.max())
    assert np.all(values >= lo - tol) and np.all(values <= hi + tol)


@settings(derandomize=True, max_examples=50, deadline=None, database=None)
@given(st.lists(st.one_of(st.just(0.0), st.floats(min_value=1e-6, max_value=1.0)),
                min_size=4, max_size=30))
def test_pchip_never_overshoots_between_5nm_samples(samples):
    samples = np.asarray(samples)
    grid = 4000.0 + 50.0 * np.arange(samples.size)   # 5 nm steps
    sensor = SensorResponse(grid * u.AA, {"R": samples, "G": np.full(samples.size, 0.5)})
    _assert_no_overshoot(sensor, "R", samples, grid)


def test_pchip_no_overshoot_on_builtin(kai_sensor):
    grid = kai_sensor.wavelength.to_value(u.AA)
    for c in kai_sensor.colors:
        _assert_no_overshoot(kai_sensor, c, kai_sensor.qe_table(c), grid)


def test_sharp_step_stays_bounded():
    # A spline through a step overshoots; PCHIP must stay in [0, 0.4] and non-negative.
    grid = np.arange(500.0, 560.0, 5.0) * u.nm
    step = np.where(grid < 530 * u.nm, 0.0, 0.4)
    sensor = SensorResponse(grid, {"R": step, "G": np.full(grid.size, 0.2)})
    values = sensor.qe(np.linspace(500, 555, 1101) * u.nm, "R")
    assert values.min() >= 0.0 and values.max() <= 0.4 + 1e-15


# ----------------------------------------------------------------------------- monotonic
def test_monotonic_intervals_of_a_peaked_fraction():
    grid = np.arange(4000.0, 7001.0, 50.0)
    hump = np.exp(-0.5 * ((grid - 5500.0) / 400.0) ** 2)
    sensor = SensorResponse(grid * u.AA, {"G": hump, "R": np.full(grid.size, 0.3)})
    intervals = sensor.monotonic_intervals("G")
    assert len(intervals) == 2
    assert_quantity_allclose(intervals[0][0], 4000 * u.AA)
    assert_quantity_allclose(intervals[1][1], 7000 * u.AA)
    assert abs(intervals[0][1].to_value(u.AA) - 5500.0) <= 2.0
    assert abs(intervals[1][0].to_value(u.AA) - 5500.0) <= 2.0
    # The linear sensor's fractions are monotonic throughout.
    linear = _linear_sensor().monotonic_intervals("R")
    assert len(linear) == 1
    assert_quantity_allclose(linear[0], [5000.0, 6000.0] * u.AA)


# ----------------------------------------------------------------------------- ECSV
def test_ecsv_round_trip(tmp_path):
    lam = np.arange(400.0, 700.1, 5.0) * u.nm
    rng = np.random.default_rng(7)
    qe = {c: rng.uniform(0.01, 0.5, lam.size) for c in ("R", "G", "B")}
    unc = {"G": np.full(lam.size, 0.003)}
    sensor = SensorResponse(lam, qe, name="bench", uncertainty=unc, meta={"origin": "test"})
    path = tmp_path / "bench.ecsv"
    sensor.write(path)
    back = SensorResponse.read(path)
    assert back.colors == ("R", "G", "B")
    assert_quantity_allclose(back.wavelength, lam, rtol=1e-14)
    assert back.wavelength.unit == u.AA
    for c in qe:
        assert_array_equal(back.qe_table(c), qe[c])
    assert_array_equal(back.qe_uncertainty("G"), unc["G"])
    assert back.qe_uncertainty("R") is None
    assert back.name == "bench"
    assert back.meta["origin"] == "test"
    table = Table.read(path, format="ascii.ecsv")
    assert table.colnames[0] == "wavelength" and table["wavelength"].unit == u.AA
    with pytest.raises(FileExistsError, match="exists"):
        sensor.write(path)
    sensor.select(["R", "G"]).write(path, overwrite=True)
    assert SensorResponse.read(path).colors == ("R", "G")


def test_nm_file_is_read_in_angstrom(tmp_path):
    lam_nm = np.arange(450.0, 650.1, 5.0)
    r = np.linspace(0.05, 0.3, lam_nm.size)
    g = np.linspace(0.3, 0.1, lam_nm.size)
    path = _write_table(tmp_path / "nm.ecsv", {"wavelength": lam_nm, "R": r, "G": g},
                        units={"wavelength": u.nm})
    sensor = SensorResponse.read(path)
    assert_quantity_allclose(sensor.wavelength_range, [4500.0, 6500.0] * u.AA)
    assert_allclose(sensor.color_fraction(5000 * u.AA, "R"), r[10] / (r[10] + g[10]),
                    rtol=1e-12)
    assert sensor.name == "nm"


# ----------------------------------------------------------------------------- built-ins
def test_kai11002_like_builtin(kai_sensor):
    assert "kai11002-like" in available_sensors()
    assert kai_sensor.colors == ("R", "G", "B")
    kai_sensor.check_covers(4700 * u.AA, 7000 * u.AA)
    lam = np.linspace(4700.0, 7000.0, 2301) * u.AA
    frac = kai_sensor.color_fraction(lam)
    assert np.all(np.isfinite(frac))
    assert frac.min() >= 0.0 and frac.max() <= 1.0
    assert_allclose(frac.sum(axis=0), 1.0, atol=1e-12)
    assert "approximate" in kai_sensor.meta["description"]
    assert resolve_sensor("kai11002-like").colors == kai_sensor.colors
    assert resolve_sensor(kai_sensor) is kai_sensor
    # Each colour peaks where its filter is (blue < green < red).
    peaks = [lam[np.argmax(kai_sensor.qe(lam, c))].to_value(u.AA) for c in ("B", "G", "R")]
    assert peaks[0] < peaks[1] < peaks[2]


def test_nikon_d5100_builtin():
    pytest.importorskip("colour")
    sensor = SensorResponse.builtin("nikon-d5100")
    assert sensor.colors == ("R", "G", "B")
    lo, hi = sensor.wavelength_range.to_value(u.AA)
    assert lo <= 4700.0 and hi >= 7000.0
    lam = np.linspace(lo, hi, 3001) * u.AA
    frac = sensor.color_fraction(lam)
    assert frac.min() >= 0.0 and frac.max() <= 1.0
    assert_allclose(frac.sum(axis=0), 1.0, atol=1e-12)
    # The measured red fraction turns over somewhere: more than one monotonic interval.
    assert len(sensor.monotonic_intervals("R")) >= 2


def test_sigma_sd_merrill_builtin():
    pytest.importorskip("colour")
    sensor = resolve_sensor("sigma-sd-merrill")
    assert sensor.colors == ("R", "G", "B")
    lo, hi = sensor.wavelength_range.to_value(u.AA)
    frac = sensor.color_fraction(np.linspace(lo, hi, 501) * u.AA)
    assert_allclose(frac.sum(axis=0), 1.0, atol=1e-12)
    assert "colour-science" in sensor.meta["source"]


def test_colour_science_missing_is_a_clear_error(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "colour", None)
    with pytest.raises(SensorFileError, match="colour-science") as info:
        SensorResponse.builtin("nikon-d5100")
    _one_line(info)


def test_unknown_builtin_and_path():
    with pytest.raises(SensorFileError, match="unknown built-in sensor 'nope'"):
        SensorResponse.builtin("nope")
    with pytest.raises(SensorFileError, match="neither a built-in"):
        resolve_sensor("nope")
    with pytest.raises(TypeError, match="SensorResponse"):
        resolve_sensor(3)


# ----------------------------------------------------------------------------- bad input
_LAM = np.arange(450.0, 650.1, 5.0)
_QR = np.linspace(0.05, 0.3, _LAM.size)
_QG = np.linspace(0.3, 0.1, _LAM.size)
_QB = np.linspace(0.2, 0.01, _LAM.size)


@pytest.mark.parametrize("columns, units, problem", [
    ({"wavelength": _LAM, "R": _QR, "G": _QG}, {}, "no unit"),
    ({"wavelength": _LAM[::-1], "R": _QR, "G": _QG}, {"wavelength": u.nm}, "must increase"),
    ({"wavelength": np.r_[_LAM[:5], _LAM[4:-1]], "R": _QR, "G": _QG}, {"wavelength": u.nm},
     "duplicate wavelength 470"),
    ({"wavelength": _LAM, "R": np.r_[_QR[:3], -0.01, _QR[4:]], "G": _QG}, {"wavelength": u.nm},
     "negative QE at 4650 Angstrom"),
    ({"wavelength": _LAM, "R": _QR * 1e300, "G": _QG}, {"wavelength": u.nm},
     "'R' reaches 3e\\+299 at 6500 Angstrom; QE is 0-1 or a common relative scale"),
    ({"wavelength": _LAM, "R": _QR}, {"wavelength": u.nm}, "at least two colours"),
    ({"wavelength": _LAM, "R": _QR, "G": np.array(["x"] * _LAM.size)}, {"wavelength": u.nm},
     "'G' is not numeric"),
    ({"wavelength": _LAM, "R": _QR, "G": _QG}, {"wavelength": u.s}, "not a spectral length"),
    ({"lambda": _LAM, "R": _QR, "G": _QG}, {"lambda": u.nm}, "no 'wavelength' column"),
])
def test_bad_sensor_files(tmp_path, columns, units, problem):
    path = _write_table(tmp_path / "bad.ecsv", columns, units)
    with pytest.raises(SensorFileError, match=problem) as info:
        SensorResponse.read(path)
    message = _one_line(info)
    assert message.startswith(str(path))


def test_missing_and_unreadable_files(tmp_path):
    missing = tmp_path / "absent.ecsv"
    with pytest.raises(SensorFileError, match="no such sensor file") as info:
        SensorResponse.read(missing)
    assert str(missing) in _one_line(info)
    garbage = tmp_path / "garbage.ecsv"
    garbage.write_text("this is not\nan ECSV table\n")
    with pytest.raises(SensorFileError, match="not a readable ECSV") as info:
        SensorResponse.read(garbage)
    assert str(garbage) in _one_line(info)


def test_missing_bayer_colour_names_the_file(tmp_path):
    path = _write_table(tmp_path / "two.ecsv", {"wavelength": _LAM, "R": _QR, "G": _QG},
                        {"wavelength": u.nm})
    sensor = SensorResponse.read(path)
    with pytest.raises(SensorFileError, match="lacks the colour column.* B") as info:
        sensor.bayer_qe_colors()
    assert str(path) in _one_line(info)
    full = SensorResponse(_LAM * u.nm, {"R": _QR, "G1": _QG, "G2": _QG * 0.9, "B": _QB})
    assert full.bayer_qe_colors() == {"R": "R", "G1": "G1", "G2": "G2", "B": "B"}
    single = SensorResponse(_LAM * u.nm, {"R": _QR, "G": _QG, "B": _QB})
    assert single.bayer_qe_colors() == {"R": "R", "G1": "G", "G2": "G", "B": "B"}


def test_reference_outside_range_names_the_file(tmp_path):
    # The file keeps the sensor's own name in its header; the error must still name
    # the file the user gave.
    sensor = SensorResponse(_LAM * u.nm, {"R": _QR, "G": _QG, "B": _QB}, name="narrow")
    path = tmp_path / "narrow-sensor.ecsv"
    sensor.write(path)
    back = SensorResponse.read(path)
    back.check_covers(4600 * u.AA, 6400 * u.AA)
    with pytest.raises(SensorFileError, match="covers 4500-6500 Angstrom but the reference "
                                              "spans 4700-7000") as info:
        back.check_covers(4700 * u.AA, 7000 * u.AA)
    assert str(path) in _one_line(info)
    with pytest.raises(SensorFileError, match="4000-6000"):
        back.check_covers(6000 * u.AA, 4000 * u.AA)


def test_constructor_rejections():
    with pytest.raises(SensorFileError, match="no unit"):
        SensorResponse(_LAM, {"R": _QR, "G": _QG})
    with pytest.raises(SensorFileError, match="at least 4 samples"):
        SensorResponse(_LAM[:3] * u.nm, {"R": _QR[:3], "G": _QG[:3]})
    with pytest.raises(SensorFileError, match="NaN"):
        SensorResponse(_LAM * u.nm, {"R": np.r_[np.nan, _QR[1:]], "G": _QG})
    with pytest.raises(SensorFileError, match="'G' has 3 values"):
        SensorResponse(_LAM * u.nm, {"R": _QR, "G": _QG[:3]})
    with pytest.raises(SensorFileError, match="zero QE"):
        SensorResponse(_LAM * u.nm, {"R": np.zeros(_LAM.size), "G": np.zeros(_LAM.size)})
