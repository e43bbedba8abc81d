"""Second-order light: simulated, warned about, fitted (``order2``), blocked by a filter."""

import warnings

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.calibrate.diagnostics import second_order_warning
from specutils_colorcal.detector import Detector
from specutils_colorcal.exceptions import ColorCalWarning, SensorFileError
from specutils_colorcal.fit import FitOptions
from specutils_colorcal.fit.samples import Samples
from specutils_colorcal.fit.sensor_terms import SecondOrder, sensor_terms
from specutils_colorcal.fit.terms import SampleModel
from specutils_colorcal.lamps import ContinuumLamp, blackbody_photons
from specutils_colorcal.simulate import Imperfections, linear_reference, simulate_bayer_frame

RED = [5000.0, 9400.0] * u.AA
N = 1000
TRUTH = linear_reference(N, 5001.0 * u.AA, 9399.0 * u.AA)  # 1 Angstrom off the reference
DETECTOR = Detector(well_depth=3e7, read_noise=30.0, bits=16)  # a bright, stacked lamp
LAMP = ContinuumLamp(temperature=3200 * u.K)


@pytest.fixture(scope="module")
def kai():
    return SensorResponse.builtin("kai11002-like")


def _frame(sensor, efficiency, order_filter=None, **kwargs):
    return simulate_bayer_frame(
        sensor, TRUTH, DETECTOR, n_rows=16, seed=5, temperature=3200 * u.K,
        imperfections=Imperfections(second_order=efficiency, order_filter=order_filter),
        **kwargs)


def _fit(cal, sim):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ColorCalWarning)
        sol = cal.fit(sim.ccd, rows=sim.trace_rows)
    return sol, [str(w.message) for w in caught if "second order" in str(w.message)]


# ------------------------------------------------------------------ the simulator
def test_simulator_adds_half_wavelength_light_through_the_same_curves(kai):
    clean = _frame(kai, 0.0, noise=False)
    dirty = _frame(kai, 0.01, noise=False)
    lam = TRUTH.to_value(u.AA)
    diff = dirty.ccd.data - clean.ccd.data
    assert np.all(diff[:, lam < 7000.0] == 0)  # λ/2 below the table's 3500 Angstrom
    assert np.all(diff[:, lam > 7001.0][sim_rows(clean)] > 0)
    # one blue pixel: ½ ε photons S(λ/2)/S(λ) QE_B(λ/2) x profile, in ADU
    row, col = 9, 901  # RGGB: odd row, odd column is blue
    ratio = (blackbody_photons(lam[col] / 2 * u.AA, 3200 * u.K)
             / blackbody_photons(lam[col] * u.AA, 3200 * u.K))
    qe_b = kai.evaluate_angstrom(np.array([lam[col] / 2]), ["B"])[0][0, 0]
    expected = (0.5 * 0.01 * clean.photons[col] * ratio * qe_b * clean.profile[row]
                / DETECTOR.gain)
    assert diff[row, col] == pytest.approx(expected, rel=1e-9)
    # an order-blocking filter with its cut-on above the red end's λ/2 removes it all
    blocked = _frame(kai, 0.01, order_filter=4750.0, noise=False)
    assert np.array_equal(blocked.ccd.data, clean.ccd.data)
    with pytest.raises(ValueError, match="second_order must be in 0-1"):
        Imperfections(second_order=1.5)


def sim_rows(sim):
    return slice(sim.trace_rows.start + 4, sim.trace_rows.stop - 4)


# ------------------------------------------------------------------ the warning
def _renamed(sensor, name, **meta):
    return SensorResponse(sensor.wavelength, {c: sensor.qe(sensor.wavelength, c)
                                              for c in sensor.colors},
                          name=name, meta=dict(sensor.meta, **meta))


def test_red_set_up_is_warned_once_with_its_range_and_remedy(kai):
    """Once per process (a sensor of its own name, so that no other test warned of its
    set-up before): every fit's quality says it, none has it among its warnings."""
    sensor = _renamed(kai, "kai-second-order-once")
    sim = _frame(kai, 0.0, noise=False)
    cal = ColorFractionCalibrator(sensor, RED)
    first, said = _fit(cal, sim)
    again, said_again = _fit(cal, sim)
    assert len(said) == 1 and said_again == []
    assert "5000.0-9400.0 Angstrom" in said[0] and "3500.0-4700.0 Angstrom" in said[0]
    assert "order-blocking filter" in said[0] and 'nuisances=("order2",)' in said[0]
    for sol in (first, again):
        assert sol.quality["second_order_light"] == [7000.0, 9400.0]
        assert not any("second order" in m for m in sol.quality["warnings"])
    # a reference that stays short of twice the blue limit is not warned about
    assert not second_order_warning(kai, 4700.0, 7000.0)


def test_no_blue_set_up_frame_is_told_of_second_order_light(kai):
    """Clean frames of blue set-ups (4700-7000 Angstrom: below twice either table's blue
    limit) get neither the warning nor the quality entry."""
    blue = [4700.0, 7000.0] * u.AA
    truth = linear_reference(N, 4701.0 * u.AA, 6999.0 * u.AA)
    for sensor in (kai, SensorResponse.builtin("nikon-d5100")):
        sim = simulate_bayer_frame(sensor, truth, DETECTOR, n_rows=16, seed=6,
                                   temperature=3200 * u.K)
        sol, said = _fit(ColorFractionCalibrator(sensor, blue), sim)
        assert said == [] and "second_order_light" not in sol.quality


def test_declared_filter_or_fitted_order_silences_the_warning(kai):
    sim = _frame(kai, 0.0, noise=False)
    filtered = _renamed(kai, "kai-with-filter", order_blocking_filter="4750 Angstrom")
    for cal in (ColorFractionCalibrator(filtered, RED),
                ColorFractionCalibrator(kai, RED, lamp=ContinuumLamp(order_filter=475 * u.nm)),
                ColorFractionCalibrator(kai, RED, fit=FitOptions(nuisances=("order2",)))):
        _, said = _fit(cal, sim)
        assert said == []
    # a filter whose cut-on lets part through still warns, naming what it passes
    with pytest.warns(ColorCalWarning, match=r"cut-on of the order-blocking filter, 4000\.0 "
                      r"Angstrom: at 8000\.0-9400\.0 Angstrom .* 4000\.0-4700\.0"):
        second_order_warning(kai, 5000.0, 9400.0, cut_on=4000.0, once=False)


# ------------------------------------------------------------------ the nuisance
def test_order2_removes_the_bias_and_measures_the_efficiency(kai):
    sim = _frame(kai, 0.01, noise=False)
    plain, _ = _fit(ColorFractionCalibrator(kai, RED), sim)
    fitted, said = _fit(ColorFractionCalibrator(kai, RED, lamp=LAMP,
                                                fit=FitOptions(nuisances=("order2",))), sim)
    sigma = fitted.rv_precision.to_value(u.m / u.s)
    bias0 = plain.zero_point(TRUTH).to_value(u.m / u.s)
    bias = fitted.zero_point(TRUTH).to_value(u.m / u.s)
    assert bias0 < -1.0 * plain.rv_precision.to_value(u.m / u.s)  # biased blue, uncorrected
    assert abs(bias) < 0.05 * sigma and said == []
    value, err = fitted.nuisances["second-order efficiency"]
    assert value == pytest.approx(0.01, abs=2e-4) and 0 < err < 0.01


def test_a_declared_filter_removes_the_term(kai):
    cal = ColorFractionCalibrator(kai, RED, lamp=ContinuumLamp(order_filter=4800 * u.AA),
                                  fit=FitOptions(nuisances=("order2",)))
    sol, _ = _fit(cal, _frame(kai, 0.0, noise=False))
    assert "second-order efficiency" not in sol.nuisances
    assert cal._second_order(N) is None
    assert ColorFractionCalibrator(kai, RED, fit=FitOptions(nuisances=("order2",))) \
        ._second_order(N) is not None


def test_term_derivatives_match_finite_differences(kai):
    n = 30
    index = np.array([[0], [3], [1], [2]]) * np.ones((4, n), int)
    samples = Samples(x=np.arange(n, dtype=float), counts=np.ones((4, n)),
                      read_var=np.ones((4, n)), weight=np.full((4, n), 0.7),
                      color_index=index, group=np.zeros((4, n), int), gain=1.0,
                      colors=("R", "G", "G", "B"), channels=("R", "G1", "G2", "B"))
    lam = np.linspace(7203.3, 9301.7, n)
    model = SampleModel(samples, kai, np.ones((4, n), bool),
                        (SecondOrder(samples.colors, kai, LAMP),))
    nu = np.array([0.02])
    shapes = model.shapes(lam, nu)
    h = 1e-5
    fd = (model.shapes(lam, nu + h).m - model.shapes(lam, nu - h).m) / (2 * h)
    assert np.allclose(shapes.dm_nu[0], fd, rtol=1e-6, atol=1e-12)
    assert np.abs(shapes.dm_nu[0]).max() > 0
    h = 1e-3
    fd_lam = (model.shapes(lam + h, nu).m - model.shapes(lam - h, nu).m) / (2 * h)
    assert np.abs(shapes.dm - fd_lam).max() < 1e-3 * np.abs(fd_lam).max()


def test_options_and_inputs_are_checked(kai):
    assert dict(FitOptions(nuisances={"order2": 0.02}).nuisances) == {"order2": 0.02}
    assert dict(FitOptions(nuisances=("order2",)).nuisances) == {"order2": 0.05}
    samples = Samples(x=np.arange(3.0), counts=np.ones((4, 3)), read_var=np.ones((4, 3)),
                      weight=np.ones((4, 3)),
                      color_index=np.arange(4)[:, None] * np.ones((1, 3), int),
                      group=np.zeros((4, 3), int), gain=1.0, colors=("R", "G", "G", "B"),
                      channels=("R", "G1", "G2", "B"))
    with pytest.raises(ValueError, match="needs the sensor and the lamp"):
        sensor_terms(samples, ["order2"])
    with pytest.raises(TypeError, match="lamp must be a ContinuumLamp"):
        ColorFractionCalibrator(kai, RED, lamp=3200 * u.K)
    with pytest.raises(ValueError, match="temperature must be"):
        ContinuumLamp(temperature=-5 * u.K)
    with pytest.raises(ValueError, match="order_filter must be"):
        ContinuumLamp(order_filter=[4000, 5000] * u.AA)
    with pytest.raises(TypeError, match="spectrum must be a callable"):
        ContinuumLamp(spectrum=3.0)


def test_lsf_reaches_the_second_order_at_half_its_width(kai):
    cal = ColorFractionCalibrator(kai, RED, resolution=3.0,
                                  fit=FitOptions(nuisances=("order2",)))
    framed = cal._for_frames(N)
    first = framed.sensor.meta["lsf_sigma_angstrom"]
    assert framed._order2_sensor.meta["lsf_sigma_angstrom"] == pytest.approx(0.5 * first)


# ------------------------------------------------------------------ the sensor file
def test_sensor_file_field_is_optional_and_checked(kai, tmp_path):
    path = tmp_path / "plain.ecsv"
    kai.write(path)
    assert SensorResponse.read(path).order_filter is None  # files without it still read
    meta = dict(kai.meta, order_blocking_filter="475 nm")
    with_filter = SensorResponse(kai.wavelength,
                                 {c: kai.qe(kai.wavelength, c) for c in kai.colors},
                                 meta=meta)
    path = tmp_path / "filter.ecsv"
    with_filter.write(path)
    assert SensorResponse.read(path).order_filter == 4750.0 * u.AA
    with pytest.raises(SensorFileError, match="order_blocking_filter.*'5000 Angstrom'"):
        SensorResponse(kai.wavelength, {c: kai.qe(kai.wavelength, c) for c in kai.colors},
                       meta={"order_blocking_filter": "red"})
