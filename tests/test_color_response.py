"""A smooth per-colour pixel response along the dispersion: simulated, and fitted by the
``response`` nuisance (a log-gain spline per channel)."""

import warnings

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.detector import Detector
from specutils_colorcal.exceptions import ColorCalWarning
from specutils_colorcal.fit import FitOptions
from specutils_colorcal.fit.sensor_terms import (ChannelGains, ChannelResponse, ChannelTilts,
                                                 check_nuisances, sensor_terms)
from specutils_colorcal.fit.terms import SampleModel
from specutils_colorcal.simulate import Imperfections, simulate_bayer_frame
from specutils_colorcal.simulate.effects import color_response_field

REF = [4700.0, 7000.0] * u.AA
N = 2000
TRUTH = (4700.0 + 2300.0 * np.arange(N) / (N - 1)) * u.AA
BRIGHT = Detector(well_depth=3e7, read_noise=30.0, bits=16)  # a bright, stacked lamp


@pytest.fixture(scope="module")
def nikon():
    return SensorResponse.builtin("nikon-d5100")


def test_field_is_smooth_independent_per_colour_and_seeded():
    f = color_response_field(3000, ("R", "G1", "G2", "B"), 0.0025, 200.0,
                             np.random.default_rng(1))
    again = color_response_field(3000, ("R", "G1", "G2", "B"), 0.0025, 200.0,
                                 np.random.default_rng(1))
    for c in f:
        assert np.mean(f[c]) == pytest.approx(1.0, abs=1e-12)
        assert np.std(f[c]) == pytest.approx(0.0025, rel=1e-9)
        assert np.array_equal(f[c], again[c])
        # smooth: neighbouring columns differ by far less than the RMS
        assert np.std(np.diff(f[c])) < 0.05 * 0.0025
    assert abs(np.corrcoef(f["R"], f["B"])[0, 1]) < 0.5


def test_frame_carries_the_pattern_per_colour(nikon):
    lam = TRUTH[:600]
    plain = simulate_bayer_frame(nikon, lam, n_rows=8, noise=False).ccd.data
    effects = Imperfections(color_response=0.0025, color_response_scale=100.0)
    assert effects.any
    rippled = simulate_bayer_frame(nikon, lam, n_rows=8, noise=False,
                                   imperfections=effects).ccd.data
    ratio = rippled / plain
    # RGGB: row 0 R G1, row 1 G2 B; each colour's factor is the same on all its rows
    assert np.allclose(ratio[0, 0::2], ratio[2, 0::2], rtol=0, atol=1e-12)
    r, g1, g2 = ratio[0, 0::2], ratio[0, 1::2], ratio[1, 0::2]
    assert 0.001 < np.std(r - 1) < 0.004 and 0.001 < np.std(g1 - 1) < 0.004
    assert np.abs(g1 - g2).max() > 1e-3  # the two greens differ


@pytest.mark.parametrize("field, value", [("color_response", -0.001),
                                          ("color_response", 0.5),
                                          ("color_response_scale", 0.0)])
def test_imperfections_refuse_bad_values(field, value):
    with pytest.raises(ValueError, match=f"{field}.*{value!r}"):
        Imperfections(**{field: value})


def test_response_jacobian_matches_finite_differences(nikon, bayer_samples,
                                                      check_jacobians):
    samples = bayer_samples(500)
    lam = np.linspace(5003.7, 6497.1, samples.x.size)
    valid = np.ones((4, samples.x.size), bool)
    rng = np.random.default_rng(3)
    response = ChannelResponse(samples.channels, samples.x)
    assert response.n_basis == 8  # 499 px in 5 intervals of ~100 px
    cases = [(response,), (ChannelGains(samples.channels), ChannelTilts(
        samples.channels, (4000.0, 7350.0)), ChannelResponse(samples.channels, samples.x))]
    for terms in cases:
        model = SampleModel(samples, nikon, valid, terms)
        check_jacobians(model, lam, rng.normal(0, 0.005, model.n_params), rtol=1e-6,
                        floor=0.0, nonzero=True, label=terms)


def test_prior_is_the_rms_of_the_response(bayer_samples):
    samples = bayer_samples(2000)
    (term,) = sensor_terms(samples, ["response"], {"response": 0.004})
    rng = np.random.default_rng(5)
    draws = [term.log_gain(rng.normal(0, term.prior_sigma)) for _ in range(100)]
    assert np.sqrt(np.mean(np.square(draws))) == pytest.approx(0.004, rel=0.03)


def test_response_removes_the_bias_of_a_rippled_frame(nikon):
    """Noise-free, a bright frame: the ripple moves the zero point by many σ; with the
    nuisance it is within 0.5 σ of its (inflated, honest) reported σ."""
    sim = simulate_bayer_frame(nikon, TRUTH, BRIGHT, n_rows=16, noise=False,
                               temperature=3200 * u.K,
                               imperfections=Imperfections(color_response=0.0025))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ColorCalWarning)  # the misfit without the nuisance
        plain = ColorFractionCalibrator(nikon, REF).fit(sim.ccd, rows=sim.trace_rows)
    fitted = ColorFractionCalibrator(nikon, REF, fit=FitOptions(nuisances=("response",))).fit(
        sim.ccd, rows=sim.trace_rows)
    z_plain = float(plain.zero_point(TRUTH) / plain.rv_precision)
    z_fitted = float(fitted.zero_point(TRUTH) / fitted.rv_precision)
    assert abs(z_plain) > 5
    assert abs(z_fitted) < 0.5
    assert fitted.rv_precision > plain.rv_precision  # the price of the degeneracy
    assert fitted.quality["reduced_chi2"] < 0.1 * plain.quality["reduced_chi2"]
    assert sum(k.startswith("response R ") for k in fitted.nuisances) == 23


@pytest.mark.parametrize("value", [0.0, -0.0025, np.nan, np.inf])
def test_bad_response_priors_are_refused(value):
    with pytest.raises(ValueError, match=f"nuisance_priors\\['response'\\].*got {value}"):
        check_nuisances(["response"], {"response": value})
    with pytest.raises(ValueError, match=f"got {value}"):
        FitOptions(nuisances={"response": value})


def test_response_options():
    assert dict(FitOptions(nuisances=("response",)).nuisances) == {"response": 0.0025}
    assert dict(FitOptions(nuisances={"response": 0.001}).nuisances) == {"response": 0.001}
    with pytest.raises(u.UnitsError, match="plain number"):
        check_nuisances(["response"], {"response": 0.1 * u.AA})
    with pytest.raises(ValueError, match="knot_spacing must be finite and > 0, got 0"):
        ChannelResponse(("R", "B"), np.arange(10.0), knot_spacing=0)


def test_cli_takes_the_response_nuisance(tmp_path, nikon, capsys):
    import json

    from specutils_colorcal.cli import main
    from specutils_colorcal.frames.io import write_bayer_frame

    sim = simulate_bayer_frame(nikon, TRUTH[:800], BRIGHT, n_rows=16, noise=False)
    frame = write_bayer_frame(sim.ccd, tmp_path / "f.fits")
    status = main(["calibrate", str(frame), "--sensor", "nikon-d5100", "--reference",
                   "4700,5620", "--rows", f"{sim.trace_rows.start}:{sim.trace_rows.stop}",
                   "--nuisance", "response", "--json"])
    assert status == 0
    nuisances = json.loads(capsys.readouterr().out)["nuisances"]
    assert len(nuisances) == 4 * 11  # 799 px: 8 intervals of ~100 px, 11 splines each
    assert all(entry["sigma"] > 0 for entry in nuisances.values())
    status = main(["calibrate", str(frame), "--sensor", "nikon-d5100", "--reference",
                   "4700,5620", "--rows", f"{sim.trace_rows.start}:{sim.trace_rows.stop}",
                   "--nuisance", "response"])
    out = capsys.readouterr().out
    assert status == 0 and "response (44 coefficients)" in out and "response R b0" not in out
