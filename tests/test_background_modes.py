"""The subtracted background's uncertainty as modes of the sample sums, into the fit."""

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.extract import extract_colors
from specutils_colorcal.fit.samples import Samples
from specutils_colorcal.fit.terms import MeasuredOffsets
from specutils_colorcal.simulate import Imperfections, simulate_bayer_frame
from specutils_colorcal.extract import ExtractionOptions


@pytest.fixture(scope="module")
def sensor():
    return SensorResponse.builtin("nikon-d5100")


@pytest.fixture(scope="module")
def frame(sensor):
    x = np.arange(600)
    truth = (4720 + 3.8 * x) * u.AA
    return simulate_bayer_frame(sensor, truth, n_rows=120, trace_sigma=3.0, seed=4,
                                temperature=3200 * u.K,
                                imperfections=Imperfections(offset=5.0)).ccd


def test_modes_give_the_variance_of_the_summed_background(frame):
    ex = extract_colors(frame)
    modes = ex.background_modes
    assert modes is not None and modes.shape[1:] == ex.counts.shape
    var_modes = np.sum(modes**2, axis=0)
    # the estimate's error is the same for the pixels of a slot (fully correlated across
    # a few rows): the sum's sigma is n times the per-pixel one
    n = ex.n_pixels
    per_pixel = ex.background["sigma"]
    sigma_pix = np.array([[per_pixel[["R", "G1", "G2", "B"][k]] for k in row]
                          for row in ex.label])
    ratio = np.sqrt(var_modes) / (n * sigma_pix)
    assert np.median(ratio) == pytest.approx(1.0, rel=0.2)  # "sigma" is the median
    assert ratio[:, :4].mean() > 1.3 * np.median(ratio)  # a spline knows less at its ends
    # a mode acts on one colour only
    for m in modes:
        labels = set(ex.label[m != 0].tolist())
        assert len(labels) == 1


def test_modes_scale_to_electrons_and_stack_block_diagonally():
    modes = np.arange(12.0).reshape(2, 2, 3)
    one = Samples(x=np.arange(3.0), counts=np.ones((2, 3)), read_var=np.ones((2, 3)),
                  weight=np.ones((2, 3)), color_index=np.array([[0] * 3, [1] * 3]),
                  group=np.zeros((2, 3), int), gain=2.0, colors=("R", "G"),
                  offset_modes=modes)
    np.testing.assert_allclose(one.in_electrons().offset_modes, 2 * modes)
    both = Samples.concatenate([one, one])
    assert both.offset_modes.shape == (4, 2, 6)
    np.testing.assert_allclose(both.offset_modes[:2, :, :3], 2 * modes)
    np.testing.assert_allclose(both.offset_modes[:2, :, 3:], 0.0)
    np.testing.assert_allclose(both.offset_modes[2:, :, 3:], 2 * modes)
    with pytest.raises(ValueError, match="offset_modes"):
        Samples(x=np.arange(3.0), counts=np.ones((2, 3)), read_var=np.ones((2, 3)),
                weight=np.ones((2, 3)), color_index=np.zeros((2, 3), int),
                group=np.zeros((2, 3), int), gain=1.0, colors=("R",),
                offset_modes=np.ones((2, 2, 4)))


def test_term_has_unit_priors_and_checks_its_modes():
    term = MeasuredOffsets(3)
    np.testing.assert_array_equal(term.prior_sigma, 1.0)
    samples = Samples(x=np.arange(3.0), counts=np.ones((2, 3)), read_var=np.ones((2, 3)),
                      weight=np.ones((2, 3)), color_index=np.zeros((2, 3), int),
                      group=np.zeros((2, 3), int), gain=1.0, colors=("R",),
                      offset_modes=np.ones((2, 2, 3)))
    with pytest.raises(ValueError, match="2 offset modes, the term 3"):
        term.bind(samples)


def test_background_uncertainty_reaches_the_solution(sensor, frame):
    """The same frame with the background measured, or known to be zero (the offset
    removed by hand): the first solution's error is larger by the background's part."""
    cal = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA)
    measured = cal.fit(frame)
    known = frame.copy()
    known.data = frame.data - 5.0
    exact = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA,
                                    extraction=ExtractionOptions(background="none")).fit(known)
    assert measured.meta["background"]["method"] == "sidebands"
    assert 1.01 < measured.rv_precision / exact.rv_precision < 1.5


def test_background_modes_take_no_degree_of_freedom(sensor, frame):
    """Each mode has a unit prior whose chi-square is in the fit's: a parameter and a
    pseudo-observation, no degree of freedom. The dof are those of the fit without the
    modes (two samples a column less its flux, less the 4 polynomial coefficients);
    counting the modes would lift a correct fit's reduced chi-square by m / dof."""
    solution = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA).fit(frame)
    assert extract_colors(frame).background_modes.shape[0] >= 8
    assert solution.quality["dof"] == 2 * 600 - 600 - 4
