"""The source spectrum a forward fit carries: ColorWavelengthSolution.spectrum(), its
masking, and its place in the solution file (format version 2; version 1 still reads)."""

from pathlib import Path

import asdf
import astropy.units as u
import numpy as np
import pytest
from astropy.modeling import models
from astropy.nddata import StdDevUncertainty
from specutils import Spectrum

from specutils_colorcal import ColorFractionCalibrator
from specutils_colorcal.detector import KAI11002
from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame, synthetic_star
from specutils_colorcal.solution import ColorWavelengthSolution
from specutils_colorcal.fit import FitOptions

DATA = Path(__file__).parent / "data"
START, STOP = 5500 * u.AA, 6075 * u.AA
REFERENCE = u.Quantity([START, STOP])


@pytest.fixture(scope="module")
def star_frame(kai_sensor):
    star = synthetic_star(150, start=5400 * u.AA, stop=6200 * u.AA, seed=7)
    truth = distorted_solutions(1, 1000, START, STOP, seed=30)[0]
    return simulate_bayer_frame(kai_sensor, truth, KAI11002, n_rows=24, fill_fraction=0.5,
                                lamp_spectrum=star.photons(3 * u.km / u.s), seed=31)


@pytest.fixture(scope="module")
def star_solution(kai_sensor, star_frame):
    sim = star_frame
    return sim, ColorFractionCalibrator(kai_sensor, REFERENCE).fit(sim.ccd, rows=sim.trace_rows)


def test_solution_spectrum_is_the_profiled_flux(star_solution):
    sim, solution = star_solution
    spec = solution.spectrum()
    assert isinstance(spec, Spectrum) and spec.flux.unit == u.electron
    assert isinstance(spec.uncertainty, StdDevUncertainty)
    np.testing.assert_allclose(spec.spectral_axis.to_value(u.AA), solution.wavelength().value)
    # one colour row of the trace: half the profile of the photons per pixel
    expected = sim.photons * sim.profile[sim.trace_rows].sum() / 2
    pull = (spec.flux.value - expected) / spec.uncertainty.array
    assert abs(np.mean(pull)) < 0.15 and 0.85 < np.std(pull) < 1.2
    assert not spec.mask.any()


def test_spectrum_masks_unusable_columns(kai_sensor, star_frame):
    sim = star_frame
    ccd = sim.ccd.copy()
    ccd.data[:, 200:203] = np.nan
    solution = ColorFractionCalibrator(kai_sensor, REFERENCE).fit(ccd, rows=sim.trace_rows)
    spec = solution.spectrum()
    assert spec.mask[200:203].all() and np.isnan(spec.flux.value[200:203]).all()
    assert not spec.mask[:200].any()


def test_paper_solution_has_no_spectrum(kai_sensor, small_frame, reference):
    solution = ColorFractionCalibrator(kai_sensor, reference, fit=FitOptions(method="paper")).fit(
        small_frame.ccd)
    assert not solution.has_spectrum and solution.spectrum_flux is None
    with pytest.raises(ValueError, match="holds no spectrum"):
        solution.spectrum()


def test_spectrum_roundtrips_in_asdf_version_2(star_solution, tmp_path):
    _, solution = star_solution
    path = tmp_path / "s.asdf"
    solution.write(path)
    with asdf.open(path) as af:
        assert af.tree["meta"]["format_version"] >= 2  # the spectrum keys since version 2
        assert af.tree["spectrum_flux"].unit == u.electron
    back = ColorWavelengthSolution.read(path)
    assert back == solution
    np.testing.assert_array_equal(back.spectrum().flux, solution.spectrum().flux)


def test_reads_a_version_1_file():
    path = DATA / "solution_v1.asdf"  # written by specutils-colorcal before format 2
    with asdf.open(path) as af:
        assert af.tree["meta"]["format_version"] == 1 and "spectrum_flux" not in af.tree
    solution = ColorWavelengthSolution.read(path)
    assert solution.n_pixels == 120 and not solution.has_spectrum
    assert np.all(np.isfinite(solution.wavelength().value))
    with pytest.raises(ValueError, match="format version 1"):
        solution.spectrum()


def test_solution_spectrum_arguments_are_checked():
    args = (models.Polynomial1D(1, c0=5000.0, c1=1.0), np.eye(2) * 1e-6)
    with pytest.raises(TypeError, match="together"):
        ColorWavelengthSolution(*args, n_pixels=3, spectrum=(np.ones(3) * u.electron, None))
    with pytest.raises(TypeError, match="pair"):
        ColorWavelengthSolution(*args, n_pixels=3, spectrum=np.ones(3) * u.electron)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        ColorWavelengthSolution(*args, n_pixels=3,
                                spectrum=(np.ones(4) * u.electron, np.ones(4) * u.electron))
    with pytest.raises(u.UnitsError, match="electron"):
        ColorWavelengthSolution(*args, n_pixels=3,
                                spectrum=(np.ones(3) * u.electron, np.ones(3) * u.m))
    with pytest.warns(DeprecationWarning, match=r"spectrum_(flux|uncertainty)=.*spectrum=\("):
        old = ColorWavelengthSolution(*args, n_pixels=3, spectrum_flux=np.ones(3) * u.electron,
                                      spectrum_uncertainty=np.ones(3) * u.electron)
    assert old == ColorWavelengthSolution(*args, n_pixels=3, spectrum=(
        np.ones(3) * u.electron, np.ones(3) * u.electron))
    with pytest.raises(TypeError, match="unexpected keyword argument 'flux'"):
        ColorWavelengthSolution(*args, n_pixels=3, flux=np.ones(3) * u.electron)
