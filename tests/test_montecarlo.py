"""The paper's Monte Carlo (Section 3) and the Fig. 8 signal law."""

import astropy.units as u
import numpy as np
import pytest
from astropy.tests.helper import assert_quantity_allclose
from numpy.testing import assert_allclose, assert_array_equal

from specutils_colorcal.detector import Detector
from specutils_colorcal.paper.montecarlo import run_paper_monte_carlo, signal_sweep
from specutils_colorcal.paper.figures import rv_improvement_factor
from specutils_colorcal.paper.budget import error_budget


@pytest.fixture(scope="module")
def paper_run(kai_sensor):
    return run_paper_monte_carlo(kai_sensor, runs=200, seed=4)


def test_monte_carlo_std_against_eq14(paper_run, kai_sensor):
    result = paper_run
    assert result.runs == 200
    # The paper: 1035 / 1162 = 0.89; Eq. 10 overestimates, so the ratio is below 1.
    assert 0.80 <= result.ratio_to_prediction <= 1.00
    std = result.rv_error_std
    assert abs(result.rv_error_mean) < 3 * std / np.sqrt(result.runs)
    assert_quantity_allclose(std, np.std(result.rv_errors, ddof=1))
    assert_quantity_allclose(result.budget.rv_predicted,
                             error_budget(kai_sensor).rv_predicted, rtol=1e-12)
    # Of the order of the paper's result (0.5-3 km/s with the approximate sensor).
    assert 500 * u.m / u.s < std < 3000 * u.m / u.s
    # No unbiased estimator beats the Cramér-Rao bound (allowing the 5 % sampling
    # error of a 200-run std).
    assert std > 0.9 * result.budget.rv_crlb


def test_summary_and_examples(paper_run):
    summary = paper_run.summary()
    for key in ("runs", "rv_error_std_m_s", "rv_error_mean_m_s", "rv_error_predicted_m_s",
                "rv_crlb_m_s", "elapsed_s"):
        assert key in summary
    assert summary["runs"] == 200
    assert summary["rv_error_std_m_s"] == pytest.approx(paper_run.rv_error_std.value)
    assert summary["rv_error_predicted_m_s"] == pytest.approx(
        paper_run.budget.rv_predicted.value)
    assert summary["elapsed_s"] > 0
    ex = paper_run.examples
    assert ex["true"].shape == (5, 4008) and ex["recovered"].shape == (5, 4008)
    assert ex["estimates"].shape == (3, 5, 4008) and ex["sigma"].shape == (3, 5, 4008)
    # Recovered within a few Å of the truth, and no copy of the reference.
    diff = (ex["recovered"] - ex["true"]).to_value(u.AA)
    assert np.nanmedian(np.abs(diff)) < 2.0
    assert not np.allclose(ex["true"].value, ex["reference"].value[None])


def test_seeded_and_chunked(kai_sensor):
    a = run_paper_monte_carlo(kai_sensor, runs=6, seed=3, n_pixels=500, chunk=4)
    b = run_paper_monte_carlo(kai_sensor, runs=6, seed=3, n_pixels=500, chunk=4)
    c = run_paper_monte_carlo(kai_sensor, runs=6, seed=8, n_pixels=500, chunk=4)
    assert_array_equal(a.rv_errors, b.rv_errors)
    assert not np.array_equal(a.rv_errors, c.rv_errors)
    done = []
    d = run_paper_monte_carlo(kai_sensor, runs=7, seed=np.random.default_rng(1), n_pixels=300,
                              chunk=3, progress=done.append)
    assert done == [3, 6, 7]
    with pytest.warns(DeprecationWarning, match=r"run_paper_monte_carlo\(rng=...\).*seed="):
        e = run_paper_monte_carlo(kai_sensor, runs=7, rng=np.random.default_rng(1),
                                  n_pixels=300, chunk=3)
    assert_array_equal(d.rv_errors, e.rv_errors)  # the generator is the seed
    with pytest.raises(TypeError, match="not both"), pytest.warns(DeprecationWarning):
        run_paper_monte_carlo(kai_sensor, runs=2, seed=1, rng=np.random.default_rng(1))
    with pytest.raises(TypeError, match="'n_pixel'"):
        run_paper_monte_carlo(kai_sensor, runs=2, n_pixel=300)
    with pytest.raises(ValueError, match="runs"):
        run_paper_monte_carlo(kai_sensor, runs=0)


def test_fig8_improvement_in_a_monte_carlo(kai_sensor):
    """350,000 e-, 4 exposures, 20 pixels per colour against the single KAI exposure:
    the ratio of Monte-Carlo stds agrees with the Eq. 14 improvement factor."""
    factor = rv_improvement_factor(kai_sensor)
    single = run_paper_monte_carlo(kai_sensor, runs=100, seed=5)
    improved = run_paper_monte_carlo(
        kai_sensor, Detector(well_depth=350000.0, read_noise=30.0, bits=14), runs=100,
        seed=6, exposures=4, pixels_per_colour=20)
    ratio = float(single.rv_error_std / improved.rv_error_std)
    assert ratio == pytest.approx(factor, rel=0.15)
    assert improved.rv_error_std < 100 * u.m / u.s        # "well under 100 m/s"
    assert 0.75 < improved.ratio_to_prediction < 1.05


def test_signal_sweep_follows_inverse_square_root(kai_sensor):
    wells = np.logspace(4.5, 6.5, 9)
    sweep = signal_sweep(kai_sensor, well_depths=wells)
    assert_allclose(sweep["signal"], 0.9 * wells, rtol=1e-12)
    assert_allclose(sweep["well_depth"], wells)
    log_s = np.log(sweep["signal"])
    slope_pred = np.polyfit(log_s, np.log(sweep["rv_predicted"].value), 1)[0]
    slope_crlb = np.polyfit(log_s, np.log(sweep["rv_crlb"].value), 1)[0]
    assert slope_pred == pytest.approx(-0.5, abs=0.01)
    # The bound includes read noise and rounding, so it is steeper at low signal but
    # follows the shot-noise law here.
    assert slope_crlb == pytest.approx(-0.5, abs=0.03)
    assert np.all(sweep["rv_crlb"] < sweep["rv_predicted"])
    stacked = signal_sweep(kai_sensor, well_depths=wells[:2], exposures=4, pixels_per_colour=20)
    assert_allclose(stacked["signal"], 80 * 0.9 * wells[:2], rtol=1e-12)
    assert_quantity_allclose(stacked["rv_predicted"], sweep["rv_predicted"][:2] / np.sqrt(80),
                             rtol=1e-9)
