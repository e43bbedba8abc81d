"""Filter-set design for the sequential-filter mode: candidate families, the search finds
the known optimum, the bound is the calibrator's, comparisons share one exposure budget."""

import itertools

import astropy.units as u
import numpy as np
import pytest
from numpy.testing import assert_allclose

from specutils_colorcal import ColorFractionCalibrator
from specutils_colorcal.detector import Detector
from specutils_colorcal.planner import make_setup
from specutils_colorcal.sequential import (FilterSet, combine_candidates, compare_filter_sets,
                                           default_catalogue, design_filter_set,
                                           edge_filters, foveon_filters, gaussian_filters,
                                           sequential_cramer_rao_bound, tophat_filters)
from specutils_colorcal.sequential.design import filter_set_bound
from specutils_colorcal.simulate import linear_reference, simulate_sequential_frames

DET = Detector(well_depth=60000.0, read_noise=30.0, bits=14)
RANGE = [4700, 7000] * u.AA


@pytest.fixture(scope="module")
def small_catalogue():
    return combine_candidates(
        gaussian_filters([4800, 5600, 6400] * u.AA, [400, 1200] * u.AA),
        edge_filters([5900] * u.AA, [300] * u.AA))


def test_families():
    g = gaussian_filters([5000, 6000] * u.AA, [400] * u.AA, floor=0.0, peak=1.0,
                         qe=lambda lam: np.ones(lam.shape))
    assert_allclose(g.qe([5000, 5200] * u.AA, "g5000w400"), [1.0, 0.5], rtol=1e-3)
    hat = tophat_filters([5500] * u.AA, [1000, 2000] * u.AA, edge=40 * u.AA, floor=0.0,
                         qe=lambda lam: np.ones(lam.shape))
    assert_allclose(hat.qe([5000, 5500, 6000] * u.AA, "t5500w1000"), [0.45, 0.9, 0.45],
                    rtol=1e-3)
    edges = edge_filters([6000] * u.AA, [200] * u.AA, floor=0.0, qe=lambda lam: np.ones(lam.shape))
    lp = edges.qe([5900, 6000, 6100] * u.AA, "lp6000w200") / 0.9
    assert_allclose(lp, [0.1, 0.5, 0.9], atol=2e-3)  # a 10-90 % rise over 200 Å
    assert_allclose(edges.qe(6000 * u.AA, "sp6000w200"), 0.45, rtol=1e-6)
    assert len(default_catalogue(RANGE, families=("edge",)).colors) == 28 * 4
    with pytest.raises(ValueError, match="families"):
        default_catalogue(RANGE, families=("prism",))
    with pytest.raises(ValueError, match="at least two"):
        gaussian_filters([5000] * u.AA, [400] * u.AA)
    with pytest.raises(ValueError, match="floor < peak"):
        gaussian_filters([5000, 6000] * u.AA, [400] * u.AA, floor=0.95)


def test_combine_renames_duplicates_and_keeps_the_common_range():
    a = gaussian_filters([5000] * u.AA, [400, 800] * u.AA)
    both = combine_candidates(a, a, FilterSet.broadband())
    assert both.colors[:4] == ("g5000w400", "g5000w800", "g5000w400-2", "g5000w800-2")
    assert_allclose(both.wavelength_range.value, [3800, 8000])


def test_the_search_finds_the_known_optimum(small_catalogue):
    """Exhaustive search and the exchange algorithm against every subset, by hand."""
    setup = make_setup(RANGE, detector=DET, geometry="sequential", n_pixels=300)
    values = {c: filter_set_bound(small_catalogue, setup, list(c)).zero_point
              for c in itertools.combinations(small_catalogue.colors, 3)}
    optimum = min(values, key=values.get)
    for method in ("exhaustive", "exchange"):
        design = design_filter_set(small_catalogue, 3, RANGE, detector=DET, method=method,
                                   n_pixels=300, design_pixels=300)
        assert set(design.filters.colors) == set(optimum), method
        assert_allclose(design.bound.zero_point, values[optimum], rtol=1e-9)
    assert design.method == "exchange" and design.evaluations < len(values) + 10


def test_designed_bound_is_the_calibrators_bound_with_drift(small_catalogue):
    design = design_filter_set(small_catalogue, 3, RANGE, detector=DET, n_pixels=400,
                               rows=1)
    truth = linear_reference(400)
    sim = simulate_sequential_frames(design.filters, truth, DET, n_rows=2, trace_sigma=1e4,
                                     noise=False, temperature=3200 * u.K)
    cal = ColorFractionCalibrator(design.filters, RANGE)
    own = sequential_cramer_rao_bound(cal, sim.observation(), truth, rows=slice(0, 1))
    assert_allclose(design.bound.zero_point, own["rv_zero_point"].value, rtol=2e-3)
    names = design.filters.colors
    assert list(names) == sorted(names, key=lambda n: design.filters.qe(
        linear_reference(50).value * u.AA, n).argmax())  # ordered blue to red


def test_drift_costs_and_comparisons_share_one_budget(small_catalogue):
    fitted = design_filter_set(small_catalogue, 3, RANGE, detector=DET, n_pixels=400,
                               compare={"broadband": FilterSet.broadband()})
    known = design_filter_set(small_catalogue, 3, RANGE, detector=DET, n_pixels=400,
                              fit_drift=False)
    assert known.bound.zero_point < fitted.bound.zero_point
    # broadband has 4 filters: the 3-exposure budget gives it 3/4 exposure each
    setup = fitted.setup
    one_each = filter_set_bound(FilterSet.broadband(), setup).zero_point
    quiet = setup.replace(detector=Detector(well_depth=60000.0, read_noise=0.0))
    shared = compare_filter_sets({"b": FilterSet.broadband()}, quiet, total_exposures=3)["b"]
    full = filter_set_bound(FilterSet.broadband(), quiet).zero_point
    assert_allclose(shared, full * np.sqrt(4 / 3), rtol=5e-3)
    assert fitted.comparison["broadband"] > one_each  # fewer photons per filter
    assert fitted.gain("broadband") == pytest.approx(
        fitted.comparison["broadband"] / fitted.bound.zero_point)


def test_foveon_layers_as_filters_and_coverage():
    foveon = foveon_filters()
    assert foveon.colors == ("B", "G", "R")
    setup = make_setup(RANGE, detector=DET, geometry="sequential", n_pixels=300)
    assert compare_filter_sets({"foveon": foveon}, setup, total_exposures=3) == {}
    inside = setup.replace(end=6500.0)
    assert np.isfinite(compare_filter_sets({"foveon": foveon}, inside,
                                           total_exposures=3)["foveon"])


def test_design_writes_a_filter_set_and_plots(small_catalogue, tmp_path):
    design = design_filter_set(small_catalogue, 2, RANGE, detector=DET, n_pixels=300)
    path = tmp_path / "filters.ecsv"
    design.write(path)
    back = FilterSet.read(path)
    assert back.colors == design.filters.colors
    out = design.to_dict()
    assert out["filters"] == list(design.filters.colors) and out["total_exposures"] == 2
    assert 0 < out["usable_fraction"] <= 1
    assert design.plot().axes


def test_bad_design_arguments(small_catalogue):
    with pytest.raises(ValueError, match="n_filters=9"):
        design_filter_set(small_catalogue, 9, RANGE)
    with pytest.raises(ValueError, match="n_filters must be >= 2"):
        design_filter_set(small_catalogue, 1, RANGE)
    with pytest.raises(ValueError, match="method"):
        design_filter_set(small_catalogue, 2, RANGE, method="annealing")
    with pytest.raises(TypeError, match="FilterSets"):
        combine_candidates(3)
