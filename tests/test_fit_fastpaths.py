"""The forward fit's fast paths give what the plain definitions give: the normal
equations of the background modes, each acting at one colour row, summed per row
(`specutils_colorcal.fit.forward`), against the full nuisance Jacobian formed."""

from __future__ import annotations

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.detector import KAI11002
from specutils_colorcal.fit import forward
from specutils_colorcal.calibrate.prepare import prepare_input
from specutils_colorcal.simulate import Imperfections, linear_reference, simulate_bayer_frame
from specutils_colorcal.extract import ExtractionOptions


@pytest.fixture(scope="module")
def problem():
    sensor = SensorResponse.builtin("kai11002-like")
    sim = simulate_bayer_frame(sensor, linear_reference(600), KAI11002, n_rows=160,
                               trace_center=80.0, trace_sigma=4.0, seed=3,
                               imperfections=Imperfections(offset=3.0))
    cal = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA,
                                  extraction=ExtractionOptions(background_smooth=128))
    prepared = prepare_input(cal, sim.ccd, cal.extraction_options.with_window(rows=slice(64, 96)))
    assert prepared.samples.offset_modes.shape[0] > 8  # the background's modes
    model0 = cal.initial_model(prepared.n_dispersion)[0]
    return forward.ForwardProblem(prepared.samples, sensor, model0, cal._terms(prepared))


def _systems(problem):
    params = problem.initial_parameters()
    params[problem.p:] = np.linspace(-0.5, 0.5, params.size - problem.p)  # not the prior's
    shapes = problem.shapes(params)
    flux = problem._whiten(shapes, problem.samples.read_var + 1e3)[3]
    var = problem.variance(shapes, flux)
    got = problem._system(params, shapes, var)
    r, d, jn = problem.project(shapes, var)[:3]
    return got, problem.normal_equations(params, r, d, jn)


def test_background_modes_summed_per_colour_row_match_the_full_jacobian(problem):
    (_, _, jtj, jtr, _, _, _), (want_jtj, want_jtr) = _systems(problem)
    blocks = problem._blocks[1]
    assert blocks is not None and all(block[4] is not None for block in blocks)
    assert sum(len(block[4]) for block in blocks) == 4  # two colour rows x two parities
    np.testing.assert_allclose(jtj, want_jtj, rtol=1e-11, atol=1e-12 * np.abs(want_jtj).max())
    np.testing.assert_allclose(jtr, want_jtr, rtol=1e-11, atol=1e-12 * np.abs(want_jtr).max())
    p = problem.p
    assert np.abs(jtj[:p, p:]).max() > 0
    assert np.abs(jtj[p:, p:] - np.eye(jtj.shape[0] - p)).max() > 0  # more than the priors


def test_modes_acting_at_both_colour_rows_take_the_dense_form():
    modes = np.zeros((3, 2, 5))
    modes[0, 0] = 1.0
    modes[1, 1, 2:] = 2.0
    parts = forward._single_sample_parts(modes)
    assert [(k, pos.tolist()) for k, pos, _ in parts] == [(0, [0, 2]), (1, [1])]
    np.testing.assert_array_equal(parts[1][2], modes[[1], 1])
    modes[2, :, 0] = 1.0  # one parameter moving both samples of a column
    assert forward._single_sample_parts(modes) is None


def test_the_sensor_response_kept_for_the_last_point_is_the_one_computed(problem):
    sm = problem.sample_model
    params = problem.initial_parameters()
    lam, nu = problem.wavelength(params), params[problem.p:]
    first = sm.shapes(lam, nu)
    again = sm.shapes(lam.copy(), nu.copy())  # the same point: the response kept
    moved = sm.shapes(lam + 0.5, nu)  # another point: computed anew
    sm._response_cache = None
    fresh = sm.shapes(lam + 0.5, nu)
    for name in ("m", "dm", "dm_nu", "offset", "doffset_nu", "dm_nu_rows"):
        np.testing.assert_array_equal(getattr(again, name), getattr(first, name))
        np.testing.assert_array_equal(getattr(moved, name), getattr(fresh, name))
    assert np.abs(moved.m - first.m).max() > 0


@pytest.mark.parametrize("cols", [[1, 3, 5, 7], [0, 2, 3, 7], [4], [2, 5, 8]])
def test_block_of_offset_derivatives_is_the_plain_fancy_index(cols):
    doffset = np.random.default_rng(1).normal(size=(5, 2, 9))
    idx, cols = np.array([0, 2, 3]), np.array(cols)
    want = doffset[np.ix_(idx, np.arange(2), cols)]
    got = forward._take_block(doffset, idx, cols)
    np.testing.assert_array_equal(got, want)
    assert got.shape == want.shape and not np.shares_memory(got, doffset)


def test_the_offsets_kept_for_the_last_point_are_the_ones_computed(problem):
    sm = problem.sample_model
    params = problem.initial_parameters()
    lam, nu = problem.wavelength(params), params[problem.p:]
    other = nu + np.linspace(-0.3, 0.3, nu.size)
    for point in (nu, nu.copy(), other, other.copy(), nu):
        got = sm.shapes(lam, point, derivatives=False).offset
        again = sm.shapes(lam, point).offset
        want = sum(np.where(sm.valid, term.offset(point[sl])[0], 0.0)
                   for term, sl in zip(sm.terms, sm._slices)
                   if term.offset(point[sl]) is not None)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(again, want)
    assert np.abs(sm.shapes(lam, other).offset - sm.shapes(lam, nu).offset).max() > 0
