"""Sensor nuisances (gain, shift, crosstalk) fitted with the solution."""

import json
import warnings

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.cli import main
from specutils_colorcal.detector import Detector
from specutils_colorcal.exceptions import ColorCalWarning
from specutils_colorcal.fit.sensor_terms import (ChannelGains, ChannelShifts, ChannelTilts,
                                                 Crosstalk, check_nuisances)
from specutils_colorcal.fit.systematics import SensorErrorModes
from specutils_colorcal.fit.terms import SampleModel
from specutils_colorcal.frames.io import write_bayer_frame
from specutils_colorcal.simulate import Imperfections, simulate_bayer_frame
from specutils_colorcal.extract import ExtractionOptions
from specutils_colorcal.fit import FitOptions

REF = [4700.0, 7000.0] * u.AA
TRUTH = (4700.0 + 2300.0 * np.arange(1000) / 999) * u.AA
DETECTOR = Detector(well_depth=3e7, read_noise=30.0, bits=16)  # a bright, stacked lamp


@pytest.fixture(scope="module")
def nikon():
    return SensorResponse.builtin("nikon-d5100")


def test_jacobians_match_finite_differences(nikon, bayer_samples, check_jacobians):
    """dm/dν and dm/dλ of every new term (and all together) against central differences."""
    samples = bayer_samples(40)
    lam = np.linspace(5003.7, 6497.1, samples.x.size)  # off the table (and mode) knots
    grid = nikon.wavelength.to_value(u.AA)
    rng = np.random.default_rng(4)
    modes = SensorErrorModes(grid, rng.normal(0, 0.01, (3, 3, grid.size)), [0, 1, 1, 2])
    valid = np.ones((4, samples.x.size), bool)
    tilt = ChannelTilts(samples.channels, (4000.0, 7350.0))
    sloped = Crosstalk(samples.channels, wavelength_range=(4000.0, 7350.0))
    cases = [(Crosstalk(samples.channels),), (sloped,), (ChannelGains(samples.channels),),
             (ChannelShifts(samples.colors),), (modes,), (tilt,),
             (modes, sloped, ChannelGains(samples.channels), tilt,
              ChannelShifts(samples.colors))]
    for terms in cases:
        # (the sensor table is PCHIP: its derivative is continuous, so differences agree)
        model = SampleModel(samples, nikon, valid, terms)
        check_jacobians(model, lam, rng.normal(0, 0.03, model.n_params), rtol=1e-5,
                        label=terms)


def test_check_nuisances():
    assert check_nuisances("gain, crosstalk", None) == (("gain", "crosstalk"), {})
    assert check_nuisances(["shift"], {"shift": 2 * u.nm})[1]["shift"] == pytest.approx(20.0)
    with pytest.raises(ValueError, match="unknown nuisance"):
        check_nuisances(["wobble"], None)
    with pytest.raises(ValueError, match="> 0"):
        check_nuisances(["gain"], {"gain": -1.0})
    with pytest.raises(u.UnitsError, match="plain number"):
        check_nuisances(["gain"], {"gain": 1 * u.AA})
    with pytest.raises(ValueError, match="Bayer channels"):
        Crosstalk(("R", "G", "B"))


def _variant(base, kind):
    q = {c: base.qe_table(c).copy() for c in base.colors}
    lam = base.wavelength
    if kind == "shift":  # the G curve is 0.05 nm off
        q["G"] = np.nan_to_num(base.qe(lam + 0.5 * u.AA, "G"), nan=0.0)
    elif kind == "gain":  # 1 % more R than the file says
        q["R"] = 1.01 * q["R"]
    elif kind == "tilt":  # R tilted by 1 % across the table
        t = (lam.value - lam.value.mean()) / (0.5 * np.ptp(lam.value))
        q["R"] = q["R"] * (1.0 + 0.01 * t)
    return SensorResponse(lam, q)


@pytest.mark.parametrize("kind, nuisance, imperfections", [
    ("gain", "gain", None), ("shift", "shift", None), ("tilt", "tilt", None),
    ("clean", "crosstalk", Imperfections(crosstalk=0.001))])
def test_matching_nuisance_removes_the_bias(nikon, kind, nuisance, imperfections):
    """The issue's sensor-file errors, noise-free: without the nuisance the zero point is
    biased by many sigma; with it, |bias| < 1 reported total sigma."""
    sim = simulate_bayer_frame(_variant(nikon, kind), TRUTH, DETECTOR, n_rows=16, seed=5,
                               noise=False, imperfections=imperfections)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ColorCalWarning)  # the misfit without the nuisance
        plain = ColorFractionCalibrator(nikon, REF).fit(sim.ccd, rows=sim.trace_rows)
    fitted = ColorFractionCalibrator(nikon, REF, fit=FitOptions(nuisances=(nuisance,))).fit(
        sim.ccd, rows=sim.trace_rows)
    bias0 = abs(plain.zero_point(TRUTH).to_value(u.m / u.s))
    bias = abs(fitted.zero_point(TRUTH).to_value(u.m / u.s))
    assert bias0 > 3 * plain.rv_precision.to_value(u.m / u.s)
    assert bias < fitted.rv_precision.to_value(u.m / u.s)
    assert fitted.nuisances and all(s > 0 or "crosstalk" in k
                                    for k, (_, s) in fitted.nuisances.items())
    if nuisance == "crosstalk":
        value, sigma = fitted.nuisances["crosstalk fraction"]
        assert abs(value - 0.001) < 3 * sigma + 1e-5
    if nuisance == "shift":  # the data measure the curves' relative shifts
        v = {k.split()[1]: val for k, (val, _) in fitted.nuisances.items()}
        assert v["G"] - 0.5 * (v["R"] + v["B"]) == pytest.approx(-0.5, abs=0.1)


def test_cost_of_each_nuisance_on_a_clean_frame(nikon):
    """No nuisance: as before; gain and crosstalk cost little precision; the shifts'
    common part is the zero point itself, bounded only by its prior."""
    sim = simulate_bayer_frame(nikon, TRUTH, DETECTOR, n_rows=16, seed=6, noise=False)
    sigma = {}
    for nuisances in ((), ("gain",), ("crosstalk",), ("shift",)):
        sol = ColorFractionCalibrator(nikon, REF, fit=FitOptions(nuisances=nuisances)).fit(
            sim.ccd, rows=sim.trace_rows)
        sigma[nuisances] = sol.rv_precision.to_value(u.m / u.s)
    base = sigma[()]
    assert sigma[("gain",)] < 1.2 * base and sigma[("crosstalk",)] < 1.2 * base
    assert sigma[("shift",)] > 3 * base
    tight = ColorFractionCalibrator(nikon, REF,
                                    fit=FitOptions(nuisances={"shift": 0.05 * u.AA})).fit(
        sim.ccd, rows=sim.trace_rows)
    assert tight.rv_precision.to_value(u.m / u.s) < sigma[("shift",)]


def test_cli_nuisance_option(tmp_path, nikon, capsys):
    sim = simulate_bayer_frame(nikon, TRUTH, DETECTOR, n_rows=16, seed=7, noise=False)
    frame = write_bayer_frame(sim.ccd, tmp_path / "f.fits")
    status = main(["calibrate", str(frame), "--sensor", "nikon-d5100", "--reference",
                   "4700,7000", "--nuisance", "gain,crosstalk", "--json"])
    out = capsys.readouterr().out
    assert status == 0
    nuisances = json.loads(out)["nuisances"]
    assert set(nuisances) == {"crosstalk fraction", "gain R", "gain G1", "gain G2", "gain B"}
    assert main(["calibrate", str(frame), "--sensor", "nikon-d5100", "--reference",
                 "4700,7000", "--nuisance", "wobble"]) == 2
    assert "--nuisance" in capsys.readouterr().err


def test_fast_sensitivity_equals_the_mode_terms(nikon):
    """sensor_sensitivity forms Jᵀ J_z from unit channel offsets; the same from the
    error modes as nuisance terms (the augmented normal matrix) agrees to rounding."""
    from specutils_colorcal.fit.forward import ForwardProblem
    from specutils_colorcal.fit.models import free_parameters
    from specutils_colorcal.fit.systematics import sensor_sensitivity
    from specutils_colorcal.calibrate.prepare import prepare_input
    from specutils_colorcal.sensor.uncertainty import error_modes

    char = SensorResponse(nikon.wavelength, {c: nikon.qe_table(c) for c in nikon.colors},
                          uncertainty={c: 2e-3 * nikon.qe_table(c) + 1e-5
                                       for c in nikon.colors},
                          meta={"err_correlation_length": "60 Angstrom"})
    sim = simulate_bayer_frame(nikon, TRUTH, DETECTOR, n_rows=16, seed=8, noise=False)
    cal = ColorFractionCalibrator(char, REF, fit=FitOptions(nuisances=("gain", "crosstalk")))
    prepared = prepare_input(cal, sim.ccd, ExtractionOptions(rows=sim.trace_rows))
    model0, _, lam_ref = cal.initial_model(prepared.n_dispersion)
    terms, samples = cal._terms(prepared), prepared.samples
    result = cal._run(prepared, model0, lam_ref, "per-position", terms)
    fast = sensor_sensitivity(samples, char, result.model, result.nuisance, terms, result.flux)

    theta = free_parameters(result.model)
    p = theta.size
    base = ForwardProblem(samples, char, result.model, terms)
    lam = base.wavelength(np.concatenate([theta, result.nuisance]))
    columns = tuple(dict.fromkeys(samples.colors))
    grid, modes, _ = error_modes(char, columns, lam.min(), lam.max())
    term = SensorErrorModes(grid, modes, [columns.index(c) for c in samples.colors])
    aug = ForwardProblem(samples, char, result.model, (term,) + tuple(terms))
    params = np.concatenate([theta, np.zeros(term.n_params), result.nuisance])
    shapes = aug.shapes(params)
    r, d, jn, _, _, _ = aug.project(shapes, aug.variance(shapes, result.flux))
    jtj = aug.normal_equations(params, r, d, jn)[0]
    z = np.arange(p, p + term.n_params)
    fit = np.r_[np.arange(p), np.arange(p + term.n_params, jtj.shape[0])]
    slow = -np.linalg.solve(jtj[np.ix_(fit, fit)], jtj[np.ix_(fit, z)])[:p]
    np.testing.assert_allclose(fast.matrix, slow, rtol=1e-8, atol=1e-12 * np.abs(slow).max())


def test_resolution_convolves_the_curves(nikon):
    """A frame whose curves are blurred by a line-spread function (FWHM 10 pixels, about
    10 Å sigma): with resolution= the zero-point bias of the unblurred file (~50 σ)
    disappears; the convolved curves keep the table's grid and errors."""
    from specutils_colorcal.sensor.lsf import FWHM_PER_SIGMA, convolved_response

    dispersion = 2300.0 / 999
    sigma = 10.0 / FWHM_PER_SIGMA * dispersion
    blurred = convolved_response(nikon, sigma * u.AA)
    assert np.array_equal(blurred.wavelength, nikon.wavelength)
    assert 0 < np.abs(blurred.qe_table("G") - nikon.qe_table("G")).max() < 0.05
    assert convolved_response(nikon, 0 * u.AA).qe_table("R").tolist() == \
        nikon.qe_table("R").tolist()
    sim = simulate_bayer_frame(blurred, TRUTH, DETECTOR, n_rows=16, seed=9, noise=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ColorCalWarning)
        plain = ColorFractionCalibrator(nikon, REF).fit(sim.ccd, rows=sim.trace_rows)
    lsf = ColorFractionCalibrator(nikon, REF, resolution=10.0).fit(sim.ccd,
                                                                   rows=sim.trace_rows)
    bias0 = abs(plain.zero_point(TRUTH).to_value(u.m / u.s))
    bias = abs(lsf.zero_point(TRUTH).to_value(u.m / u.s))
    assert bias0 > 10 * plain.rv_precision.to_value(u.m / u.s)
    assert bias < 1e-3 * lsf.rv_precision.to_value(u.m / u.s)
    assert lsf.meta["lsf_sigma_angstrom"] == pytest.approx(sigma)
    with pytest.raises(ValueError, match="resolution"):
        ColorFractionCalibrator(nikon, REF, resolution=-1.0)


def test_crosstalk_slope_finds_a_constant_crosstalk(nikon):
    sim = simulate_bayer_frame(nikon, TRUTH, DETECTOR, n_rows=16, seed=10, noise=False,
                               imperfections=Imperfections(crosstalk=0.002))
    sol = ColorFractionCalibrator(nikon, REF, fit=FitOptions(nuisances=("crosstalk-slope",))).fit(
        sim.ccd, rows=sim.trace_rows)
    (a0, s0), (a1, s1) = sol.nuisances["crosstalk fraction"], sol.nuisances["crosstalk slope"]
    assert abs(a0 - 0.002) < 3 * s0 + 1e-5 and abs(a1) < 3 * s1 + 1e-5
    assert abs(sol.zero_point(TRUTH).to_value(u.m / u.s)) < sol.rv_precision.to_value(u.m / u.s)
    with pytest.raises(ValueError, match="nuisance_priors names 'crosstalk-slope'"):
        check_nuisances(["crosstalk-slope"], {"crosstalk-slope": 0.01})
