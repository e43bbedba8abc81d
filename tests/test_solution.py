"""Tests of ColorWavelengthSolution: evaluation, uncertainty, gwcs, spectra, files, QA."""

from pathlib import Path

import asdf
import astropy.units as u
import numpy as np
import pytest
from astropy.coordinates import SpectralCoord
from astropy.io import fits
from astropy.modeling import models
from astropy.modeling.fitting import SplineExactKnotsFitter
from astropy.modeling.spline import Spline1D
from astropy.nddata import StdDevUncertainty
from astropy.table import Table
from astropy.tests.helper import assert_quantity_allclose
from astropy.utils.exceptions import AstropyDeprecationWarning
from astropy.wcs import WCS
from matplotlib.figure import Figure
from specutils import Spectrum, Spectrum1D

from specutils_colorcal.fit.models import design_matrix, free_parameters, with_parameters
from specutils_colorcal.exceptions import (ColorCalWarning, OutputExistsError,
                                           SolutionFileError)
from specutils_colorcal.fit.zero_point import C_M_S
from specutils_colorcal.solution import (FORMAT_NAME, FORMAT_VERSION,
                                         ColorWavelengthSolution)

N = 4008
X = np.arange(N, dtype=float)
WAVE_TOL = 1e-6  # Angstrom
PIX_TOL = 1e-6  # pixel


def _covariance(p, scale, seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(p, p))
    return scale**2 * (a @ a.T / p + 0.1 * np.eye(p))


def _chebyshev(increasing=True, n=N):
    """The paper's geometry: 4700-7000 Å across the sensor, with a quadratic distortion."""
    sign = 1.0 if increasing else -1.0
    return models.Chebyshev1D(3, c0=5850.0, c1=sign * 1150.0, c2=0.6, c3=-0.15,
                              domain=(0, n - 1))


def _spline(increasing=True, n=N):
    """A cubic B-spline holding a cubic polynomial exactly (so a power series fits it)."""
    x = np.arange(n, dtype=float)
    t = (x - 0.5 * (n - 1)) / (0.5 * (n - 1))
    sign = 1.0 if increasing else -1.0
    lam = 5850.0 + sign * 1150.0 * t + 0.6 * t**2 - 0.2 * t**3
    init = Spline1D(knots=np.linspace(0, n - 1, 9)[1:-1], degree=3, bounds=[0, n - 1])
    return SplineExactKnotsFitter()(init, x, lam)


def _solution(model, *, n=N, seed=1, scale=2e-3, systematic=None, **kwargs):
    p = free_parameters(model).size
    covariance = _covariance(p, scale, seed)
    if systematic is not None:
        covariance = (covariance, systematic)
    return ColorWavelengthSolution(model, covariance, n_pixels=n, **kwargs)


def _samples(model, n=N, seed=3):
    rng = np.random.default_rng(seed)
    x = np.arange(0, n, 4, dtype=float)
    lam = model(x)
    err = np.full(x.size, 0.5)
    frac_model = 0.3 + 0.2 * np.sin(x / n * 3.0)
    resid = rng.normal(size=x.size)
    return Table({
        "x": x,
        "colors": np.where(np.arange(x.size) % 2 == 0, "R/G1", "B/G2"),
        "wavelength_estimate": (lam + err * rng.normal(size=x.size)) * u.AA,
        "wavelength_estimate_err": err * u.AA,
        "fraction_observed": frac_model + 0.01 * resid,
        "fraction_model": frac_model,
        "normalized_residual": resid,
    })


@pytest.fixture(params=["chebyshev-up", "chebyshev-down", "spline-up", "spline-down"])
def solution(request):
    kind, direction = request.param.split("-")
    make = _chebyshev if kind == "chebyshev" else _spline
    return _solution(make(direction == "up"))


def _full_solution(**changes):
    """The fixture's solution, built afresh, with ``changes`` to its arguments."""
    model = changes.pop("model", _chebyshev())
    kwargs = {"samples": _samples(model),
              "reference_model": models.Polynomial1D(1, c0=4700.0, c1=2300.0 / (N - 1)),
              "quality": {"drift_fitted": np.bool_(True), "iterations": np.int64(7),
                          "reduced_chi2": 1.02, "masked_fraction": 0.001,
                          "misfit": 0.3, "snr": 250.0, "method": "forward"},
              "meta": {"sensor": "kai11002-like", "reference": "4700,7000",
                       "estimator": "forward", "input_file": "frame.fits"},
              "drift": {"F1": (1.001, 0.0005), "F2": (0.999, 0.0004)}}
    kwargs.update(changes)
    return _solution(model, **kwargs)


@pytest.fixture
def full_solution():
    return _full_solution()


# ---------------------------------------------------------------------- evaluation
def test_wavelength_is_the_model(solution):
    assert_quantity_allclose(solution.wavelength(), solution.model(X) * u.AA, rtol=0,
                             atol=1e-9 * u.AA)
    assert solution.wavelength(10).isscalar
    assert_quantity_allclose(solution.wavelength(10.5 * u.pix), solution.model(10.5) * u.AA)
    with pytest.raises(u.UnitsError):
        solution.wavelength(3 * u.AA)


def test_dispersion_matches_finite_differences(solution):
    x = np.linspace(1, N - 2, 57)
    h = 1e-3
    numeric = (solution.model(x + h) - solution.model(x - h)) / (2 * h)
    assert_quantity_allclose(solution.dispersion(x), numeric * u.AA / u.pix, rtol=1e-7)
    assert solution.dispersion(5.0).unit == u.AA / u.pix


def test_wavelength_uncertainty_matches_monte_carlo(solution):
    rng = np.random.default_rng(42)
    theta = free_parameters(solution.model)
    draws = rng.multivariate_normal(theta, solution.covariance, size=4000)
    x = np.array([0.0, 250.0, 1000.0, 2003.5, 3500.0, N - 1.0])
    b = design_matrix(solution.model, x)
    lam = draws @ b.T
    mc = lam.std(axis=0, ddof=1)
    predicted = solution.wavelength_uncertainty(x).to_value(u.AA)
    np.testing.assert_allclose(predicted, mc, rtol=0.05)
    # and exactly the quadratic form
    exact = np.sqrt(np.diag(b @ solution.covariance @ b.T))
    np.testing.assert_allclose(predicted, exact, rtol=1e-12)
    assert solution.wavelength_uncertainty().shape == (N,)


@pytest.mark.slow
def test_wavelength_uncertainty_monte_carlo_through_the_model():
    """Evaluate the drawn models themselves, independent of the design matrix."""
    sol = _solution(_chebyshev(), n=500, scale=0.01)
    rng = np.random.default_rng(7)
    draws = rng.multivariate_normal(free_parameters(sol.model), sol.covariance, size=3000)
    x = np.array([0.0, 100.0, 499.0])
    lam = np.array([with_parameters(sol.model, d)(x) for d in draws])
    np.testing.assert_allclose(sol.wavelength_uncertainty(x).to_value(u.AA),
                               lam.std(axis=0, ddof=1), rtol=0.05)


@pytest.mark.slow
def test_rv_precision_matches_independent_computation():
    n = 400
    sol = _solution(_chebyshev(n=n), n=n, scale=0.01)
    x = np.arange(n, dtype=float)
    b = design_matrix(sol.model, x)
    lam = sol.model(x)
    cov_lam = b @ sol.covariance @ b.T  # full N x N, fine for a small test
    expected = C_M_S / n * np.sqrt(np.sum(cov_lam / np.outer(lam, lam)))
    assert sol.rv_precision.unit == u.m / u.s
    assert_quantity_allclose(sol.rv_precision, expected * u.m / u.s, rtol=1e-10)
    # Monte Carlo of the zero point against the true solution
    rng = np.random.default_rng(11)
    draws = rng.multivariate_normal(free_parameters(sol.model), sol.covariance, size=4000)
    zp = [ColorWavelengthSolution(with_parameters(sol.model, d), sol.covariance,
                                  n_pixels=n).zero_point(sol.model).to_value(u.m / u.s)
          for d in draws[:1500]]
    assert np.std(zp, ddof=1) == pytest.approx(expected, rel=0.06)


def test_zero_point_references():
    model = _chebyshev()
    shifted = with_parameters(model, free_parameters(model) + np.array([0.1, 0, 0, 0]))
    sol = _solution(shifted, reference_model=model)
    lam = model(X)
    expected = C_M_S * np.mean(0.1 / lam) * u.m / u.s
    assert_quantity_allclose(sol.zero_point(), expected, rtol=1e-9)
    assert_quantity_allclose(sol.zero_point(model), expected, rtol=1e-9)
    assert_quantity_allclose(sol.zero_point((lam * u.AA).to(u.nm)), expected, rtol=1e-8)
    assert_quantity_allclose(sol.zero_point(_solution(model)), expected, rtol=1e-9)
    with pytest.raises(TypeError):
        sol.zero_point(lam)
    with pytest.raises(u.UnitsError):
        sol.zero_point(lam * u.s)
    with pytest.raises(ValueError, match="pixels"):
        sol.zero_point(lam[:10] * u.AA)
    with pytest.raises(ValueError, match="reference"):
        _solution(model).zero_point()


# ---------------------------------------------------------------------- gwcs
def test_gwcs_frames_and_bounding_box(solution):
    w = solution.gwcs
    assert w is solution.gwcs  # cached
    assert solution.wcs is w
    assert w.input_frame.name == "detector"
    assert w.output_frame.name == "world"
    assert type(w.output_frame).__name__ == "SpectralFrame"
    assert w.output_frame.unit[0] == u.AA
    assert tuple(w.bounding_box.bounding_box()) == (-0.5, N - 0.5)
    assert np.isnan(w(-0.6)) and np.isnan(w(N - 0.4))


def test_gwcs_round_trip(solution):
    rng = np.random.default_rng(5)
    x = np.concatenate([[-0.5, 0.0, N - 1.0, N - 0.5], rng.uniform(-0.5, N - 0.5, 20000),
                        np.arange(N, dtype=float)])
    world = solution.gwcs.pixel_to_world(x)
    assert isinstance(world, SpectralCoord)
    assert_quantity_allclose(world.to(u.AA), solution.model(x) * u.AA, rtol=0,
                             atol=1e-9 * u.AA)
    back = solution.gwcs.world_to_pixel(world)
    assert np.max(np.abs(back - x)) < PIX_TOL
    outside = solution.gwcs.world_to_pixel(SpectralCoord([1000.0, 20000.0], u.AA))
    assert np.all(np.isnan(outside))


def test_spectrum_with_gwcs_has_model_wavelengths(solution):
    spec = Spectrum(np.ones(N) * u.electron, wcs=solution.gwcs)
    assert_quantity_allclose(spec.spectral_axis.to(u.AA), solution.model(X) * u.AA, rtol=0,
                             atol=1e-9 * u.AA)


# ---------------------------------------------------------------------- spectra
def _input_spectrum(n=N):
    rng = np.random.default_rng(9)
    flux = rng.uniform(100, 200, n) * u.electron
    mask = np.zeros(n, dtype=bool)
    mask[[3, 50]] = True
    return Spectrum(flux, uncertainty=StdDevUncertainty(np.sqrt(flux.value)), mask=mask,
                    meta={"colour": "R", "rows": [10, 20]})


def test_apply_to_spectrum_keeps_everything_and_copies(solution):
    spec = _input_spectrum()
    before = (spec.flux.copy(), spec.uncertainty.array.copy(), spec.mask.copy(),
              dict(spec.meta), spec.spectral_axis.copy())
    out = solution.apply_to_spectrum(spec)
    assert type(out) is Spectrum and out is not spec
    assert_quantity_allclose(out.spectral_axis.to(u.AA), solution.model(X) * u.AA, rtol=0,
                             atol=1e-9 * u.AA)
    assert_quantity_allclose(out.flux, spec.flux)
    assert isinstance(out.uncertainty, StdDevUncertainty)
    np.testing.assert_array_equal(out.uncertainty.array, spec.uncertainty.array)
    np.testing.assert_array_equal(out.mask, spec.mask)
    assert out.meta == spec.meta
    # the input is untouched and shares nothing with the output
    assert_quantity_allclose(spec.flux, before[0])
    np.testing.assert_array_equal(spec.uncertainty.array, before[1])
    np.testing.assert_array_equal(spec.mask, before[2])
    assert spec.meta == before[3]
    assert spec.spectral_axis.unit == u.pix
    out.meta["rows"].append(99)
    out.mask[0] = True
    assert spec.meta["rows"] == [10, 20] and not spec.mask[0]
    assert out.wcs.world_to_pixel(out.spectral_axis[:3]) == pytest.approx([0, 1, 2], abs=1e-6)


def test_apply_to_spectrum_accepts_spectrum1d():
    sol = _solution(_chebyshev(n=50), n=50)
    with pytest.warns(AstropyDeprecationWarning, match="Spectrum1D"):
        old = Spectrum1D(np.arange(50.0) * u.Jy)
    out = sol.apply_to_spectrum(old)
    assert isinstance(out, Spectrum)
    assert_quantity_allclose(out.spectral_axis.to(u.AA), sol.model(np.arange(50.0)) * u.AA)


def test_apply_to_spectrum_errors():
    sol = _solution(_chebyshev(n=50), n=50)
    with pytest.raises(TypeError, match="needs a spectrum"):
        sol.apply_to_spectrum()
    with pytest.raises(TypeError, match="Spectrum"):
        sol.apply_to_spectrum(np.ones(50))
    with pytest.raises(ValueError, match="49 pixels but the solution covers 50"):
        sol.apply_to_spectrum(Spectrum(np.ones(49) * u.Jy))
    calibrated = Spectrum(np.ones(50) * u.Jy, spectral_axis=np.linspace(5000, 6000, 50) * u.AA)
    with pytest.warns(ColorCalWarning, match="replaced"):
        out = sol.apply_to_spectrum(calibrated)
    assert_quantity_allclose(out.spectral_axis.to(u.AA), sol.wavelength(np.arange(50.0)))


def test_old_specreduce_surface(full_solution):
    assert full_solution.wcs is full_solution.gwcs
    assert isinstance(full_solution.fitted_model, models.Chebyshev1D)
    samples = full_solution.samples
    expected = samples["wavelength_estimate"] - full_solution.model(samples["x"]) * u.AA
    assert_quantity_allclose(full_solution.residuals, expected)
    empty = _solution(_chebyshev()).residuals
    assert empty.unit == u.AA and empty.size == 0


# ---------------------------------------------------------------------- specreduce
@pytest.mark.parametrize("model", [
    _chebyshev(True), _chebyshev(False),
    models.Chebyshev1D(6, c0=5850.0, c1=1150.0, c2=0.6, c3=-0.15, c4=0.05, c5=0.02, c6=-0.01,
                       domain=(-3, N + 2)),
    models.Legendre1D(4, c0=5850.0, c1=-1150.0, c2=0.6, c3=0.1, c4=-0.05, domain=(0, N - 1)),
    models.Polynomial1D(3, c0=4700.0, c1=0.57, c2=2e-6, c3=-1e-10),
    models.Polynomial1D(2, c0=5850.0, c1=-1150.0, c2=0.3, domain=(0, N - 1), window=(-1, 1)),
    _spline(True), _spline(False),
], ids=["cheb-up", "cheb-down", "cheb6-domain", "legendre", "poly", "poly-domain",
        "spline-up", "spline-down"])
def test_to_specreduce_agrees(model):
    from specreduce.wavesol1d import WavelengthSolution1D

    sol = _solution(model)
    ws = sol.to_specreduce()
    assert isinstance(ws, WavelengthSolution1D)
    assert isinstance(ws.p2w[0], models.Shift) and isinstance(ws.p2w[1], models.Polynomial1D)
    assert ws.unit == u.AA and ws.bounds_pix == (0, N)
    x = np.linspace(-0.5, N - 0.5, 10001)
    assert np.max(np.abs(ws.pix_to_wav(x) - model(x))) < WAVE_TOL
    assert np.max(np.abs(ws.pix_to_wav(X) - model(X))) < WAVE_TOL
    # specreduce builds a Spectrum from it
    spec = Spectrum(np.ones(N) * u.electron, wcs=ws.gwcs)
    assert np.max(np.abs(spec.spectral_axis.to_value(u.AA) - model(X))) < WAVE_TOL


def test_to_specreduce_warns_for_a_spline_no_polynomial_reproduces():
    x = np.arange(N, dtype=float)
    lam = 4700.0 + 0.57 * x + 0.8 * np.sin(x / 60.0)
    init = Spline1D(knots=np.linspace(0, N - 1, 60)[1:-1], degree=3, bounds=[0, N - 1])
    sol = _solution(SplineExactKnotsFitter()(init, x, lam))
    with pytest.warns(ColorCalWarning, match="only to"):
        ws = sol.to_specreduce()
    assert np.max(np.abs(ws.pix_to_wav(x) - sol.model(x))) < 1.0


# ---------------------------------------------------------------------- ASDF
def test_asdf_round_trip(full_solution, tmp_path):
    path = tmp_path / "solution.asdf"
    full_solution.write(path)
    back = ColorWavelengthSolution.read(path)
    assert back == full_solution
    assert np.max(np.abs(back.wavelength(X) - full_solution.wavelength(X))) < WAVE_TOL * u.AA
    assert_quantity_allclose(back.wavelength_uncertainty(), full_solution.wavelength_uncertainty())
    assert_quantity_allclose(back.rv_precision, full_solution.rv_precision)
    assert back.quality == full_solution.quality and back.quality["drift_fitted"] is True
    assert back.drift == {"F1": (1.001, 0.0005), "F2": (0.999, 0.0004)}
    assert back.meta["sensor"] == "kai11002-like" and "package_version" in back.meta
    assert "format" not in back.meta
    np.testing.assert_array_equal(back.samples["colors"], full_solution.samples["colors"])
    assert back.samples["wavelength_estimate"].unit == u.AA
    x = np.linspace(-0.5, N - 0.5, 5001)
    world = back.gwcs.pixel_to_world(x)
    assert np.max(np.abs(world.to_value(u.AA) - full_solution.model(x))) < WAVE_TOL
    assert np.max(np.abs(back.gwcs.world_to_pixel(world) - x)) < PIX_TOL


def test_asdf_tree_layout(full_solution, tmp_path):
    path = tmp_path / "solution.asdf"
    full_solution.write(path)
    with asdf.open(path) as af:
        tree = af.tree
        for key in ("wcs", "wavelength_uncertainty", "rv_precision", "covariance", "meta",
                    "model", "n_pixels", "quality", "samples", "reference_model", "drift"):
            assert key in tree
        assert tree["meta"]["format"] == FORMAT_NAME
        assert tree["meta"]["format_version"] == FORMAT_VERSION
        assert "package_version" in tree["meta"]
        assert tree["wavelength_uncertainty"].unit == u.AA
        assert tree["wavelength_uncertainty"].shape == (N,)
        assert tree["rv_precision"].unit == u.m / u.s
        np.testing.assert_array_equal(tree["covariance"], full_solution.covariance)
        # the stored gwcs works on its own, both directions
        w = tree["wcs"]
        world = w.pixel_to_world(X)
        assert np.max(np.abs(world.to_value(u.AA) - full_solution.model(X))) < WAVE_TOL
        assert np.max(np.abs(w.world_to_pixel(world) - X)) < PIX_TOL


def test_asdf_round_trip_spline_without_extras(tmp_path):
    sol = _solution(_spline(False))
    path = tmp_path / "spline.asdf"
    sol.write(path)
    back = ColorWavelengthSolution.read(path)
    assert back == sol and back.samples is None and back.reference_model is None
    assert np.max(np.abs((back.wavelength() - sol.wavelength()).to_value(u.AA))) < WAVE_TOL


def test_read_refuses_files_that_are_not_solutions(tmp_path):
    other = tmp_path / "other.asdf"
    asdf.AsdfFile({"data": np.arange(3)}).write_to(other)
    with pytest.raises(SolutionFileError, match=r"other\.asdf is not a specutils-colorcal"):
        ColorWavelengthSolution.read(other)
    text = tmp_path / "notes.asdf"
    text.write_text("hello\n")
    with pytest.raises(SolutionFileError, match=r"notes\.asdf is not an ASDF file"):
        ColorWavelengthSolution.read(text)
    with pytest.raises(FileNotFoundError, match="missing.asdf"):
        ColorWavelengthSolution.read(tmp_path / "missing.asdf")


def test_read_refuses_a_newer_format_version(tmp_path):
    path = tmp_path / "future.asdf"
    _solution(_chebyshev()).write(path)
    with asdf.open(path, mode="rw") as af:
        af.tree["meta"]["format_version"] = FORMAT_VERSION + 1
        del af.tree["digest"]  # another writer's file: no digest
        af.update()
    with pytest.raises(SolutionFileError, match=r"future\.asdf.*newer.*upgrade"):
        ColorWavelengthSolution.read(path)


def test_write_does_not_overwrite(tmp_path):
    path = tmp_path / "solution.asdf"
    path.write_bytes(b"precious")
    sol = _solution(_chebyshev())
    with pytest.raises(OutputExistsError, match="overwrite"):
        sol.write(path)
    assert path.read_bytes() == b"precious"
    with pytest.raises(ValueError, match="names the ASDF solution"):
        sol.write_fits(path)  # FITS into an .asdf name
    assert path.read_bytes() == b"precious"
    fits_path = tmp_path / "solution.fits"
    fits_path.write_bytes(b"precious")
    with pytest.raises(OutputExistsError):
        sol.write_fits(fits_path)
    assert fits_path.read_bytes() == b"precious"
    fits_path.unlink()
    sol.write(path, overwrite=True)
    assert ColorWavelengthSolution.read(path) == sol
    assert sorted(p.name for p in tmp_path.iterdir()) == ["solution.asdf"]


def test_failed_write_leaves_nothing(tmp_path):
    sol = _solution(_chebyshev(), meta={"unserialisable": object()})
    with pytest.raises(Exception):
        sol.write(tmp_path / "bad.asdf")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- FITS
def test_fits_tab_round_trip(solution, tmp_path):
    path = tmp_path / "solution.fits"
    solution.write_fits(path)
    with fits.open(path) as hdul:
        assert hdul[0].header["CTYPE1"] == "WAVE-TAB"
        assert hdul[0].header["RVPREC"] == pytest.approx(solution.rv_precision.value)
        assert solution.rv_accuracy is None
        assert "RVACC" in hdul[0].header and hdul[0].header["RVACC"] is None  # unknown, not 0
        np.testing.assert_allclose(hdul[0].data, solution.wavelength_uncertainty().value)
        w = WCS(hdul[0].header, hdul)
        lam = np.asarray(w.pixel_to_world_values(X)) * u.Unit(w.wcs.cunit[0])
    assert np.max(np.abs(lam.to_value(u.AA) - solution.model(X))) < WAVE_TOL


def test_fits_export_names_the_method_and_claims_no_convergence_flag(full_solution,
                                                                     tmp_path):
    # Every solution returned has converged (a fit that does not raises
    # ConvergenceError): format 4 has no `converged` flag and no CCCONV card.
    path = tmp_path / "solution.fits"
    full_solution.write_fits(path)
    with fits.open(path) as hdul:
        assert hdul[0].header["CCMETHOD"] == "forward"
        assert hdul[0].header["CCFMTVER"] == FORMAT_VERSION == 4
        assert "CCCONV" not in hdul[0].header


def test_reads_a_version_3_file(tmp_path):
    """A file written by the release before format 4 (tests/data/solution_v3.asdf)."""
    path = Path(__file__).parent / "data" / "solution_v3.asdf"
    with asdf.open(path) as af:
        assert af.tree["meta"]["format_version"] == 3
        assert af.tree["quality"]["converged"] is True
    sol = ColorWavelengthSolution.read(path)
    assert sol.quality["converged"] is True and sol.quality["iterations"] == 6  # as written
    assert sol.n_pixels == 120 and sol.has_spectrum
    sol.write(tmp_path / "again.asdf")
    with asdf.open(tmp_path / "again.asdf") as af:
        assert af.tree["meta"]["format_version"] == FORMAT_VERSION
    assert ColorWavelengthSolution.read(tmp_path / "again.asdf") == sol


def test_fits_tab_half_pixel_sampling(tmp_path):
    sol = _solution(_chebyshev(n=200), n=200)
    path = tmp_path / "solution.fits"
    sol.write_fits(path, sampling=0.5)
    x = np.arange(0, 199.5, 0.5)
    with fits.open(path) as hdul:
        w = WCS(hdul[0].header, hdul)
        lam = np.asarray(w.pixel_to_world_values(x)) * u.Unit(w.wcs.cunit[0])
    assert np.max(np.abs(lam.to_value(u.AA) - sol.model(x))) < WAVE_TOL


# ---------------------------------------------------------------------- object
def test_accessors_return_copies_and_inputs_are_untouched():
    model = _chebyshev()
    params = model.parameters.copy()
    cov = _covariance(4, 1e-3, 2)
    cov_before = cov.copy()
    samples = _samples(model)
    samples_before = samples.copy()
    meta = {"sensor": "x", "nested": {"a": [1, 2]}}
    sol = ColorWavelengthSolution(model, cov, n_pixels=N, samples=samples, meta=meta)
    model.c0 = 1.0
    cov[0, 0] = 99.0
    samples["x"][0] = -5
    meta["nested"]["a"].append(3)
    assert sol.model.c0.value == params[0]
    assert sol.covariance[0, 0] == cov_before[0, 0]
    assert sol.samples["x"][0] == samples_before["x"][0]
    assert sol.meta["nested"]["a"] == [1, 2]
    got = sol.model
    got.c0 = 2.0
    c = sol.covariance
    c[:] = 0
    assert sol.model.c0.value == params[0] and sol.covariance[0, 0] == cov_before[0, 0]
    sol.meta["sensor"] = "changed"  # meta is the solution's own (as CCDData.meta) ...
    assert sol.meta["sensor"] == "changed"
    assert meta["sensor"] == "x"  # ... the input dict is not
    assert "package_version" in sol.meta and "package_version" not in meta


def test_constructor_validation():
    model = _chebyshev()
    good = _covariance(4, 1e-3, 0)
    with pytest.raises(ValueError, match=r"shape \(4, 4\)"):
        ColorWavelengthSolution(model, np.eye(3), n_pixels=N)
    with pytest.raises(ValueError, match="non-finite"):
        ColorWavelengthSolution(model, good * np.nan, n_pixels=N)
    with pytest.raises(TypeError, match="n_pixels"):
        ColorWavelengthSolution(model, good, n_pixels=4008.0)
    with pytest.raises(ValueError, match="at least 2"):
        ColorWavelengthSolution(model, good, n_pixels=1)
    with pytest.raises(ValueError, match="dispersion_axis"):
        ColorWavelengthSolution(model, good, n_pixels=N, dispersion_axis=2)
    with pytest.raises(ValueError, match="monotonic"):
        ColorWavelengthSolution(models.Polynomial1D(2, c0=5000, c1=1.0, c2=-2e-4), np.eye(3),
                                n_pixels=N)
    with pytest.raises(TypeError, match="unsupported"):
        ColorWavelengthSolution(models.Linear1D(1.0, 5000.0), np.eye(2), n_pixels=N)
    with pytest.raises(TypeError, match="astropy model"):
        ColorWavelengthSolution(lambda x: x, np.eye(2), n_pixels=N)
    with pytest.raises(ValueError, match="samples lacks"):
        ColorWavelengthSolution(model, good, n_pixels=N, samples=Table({"x": [1.0]}))
    bad = _samples(model)
    bad["wavelength_estimate"] = bad["wavelength_estimate"].value
    with pytest.raises(u.UnitsError, match="wavelength_estimate"):
        ColorWavelengthSolution(model, good, n_pixels=N, samples=bad)


def test_repr(full_solution):
    text = repr(full_solution)
    assert text.startswith("<ColorWavelengthSolution Chebyshev1D(degree=3), n_pixels=4008")
    assert "m/s" in text and "forward" in text


def _one_sample_changed():
    samples = _samples(_chebyshev())
    samples["normalized_residual"][5] += 1e-9
    return samples


# one argument of the solution changed by a little, each a field __eq__ must compare
_CHANGES = {
    "model": lambda: {"model": models.Chebyshev1D(3, c0=5850.0, c1=1150.0, c2=0.6,
                                                  c3=-0.15 + 1e-9, domain=(0, N - 1))},
    "covariance": lambda: {"seed": 2},
    "n_pixels": lambda: {"n": N + 1},
    "dispersion_axis": lambda: {"dispersion_axis": 0},
    "samples": lambda: {"samples": _one_sample_changed()},
    "quality": lambda: {"quality": {"drift_fitted": np.bool_(True), "iterations": np.int64(8),
                                    "reduced_chi2": 1.02, "masked_fraction": 0.001,
                                    "misfit": 0.3, "snr": 250.0, "method": "forward"}},
    "meta": lambda: {"meta": {"sensor": "kai11002-like", "reference": "4700,7000",
                              "estimator": "forward", "input_file": "frame2.fits"}},
    "reference_model": lambda: {"reference_model": models.Polynomial1D(
        1, c0=4700.0 + 1e-9, c1=2300.0 / (N - 1))},
    "no reference_model": lambda: {"reference_model": None},
    "drift": lambda: {"drift": {"F1": (1.001, 0.0005), "F2": (0.999, 0.0005)}},
    "systematic_covariance": lambda: {"systematic": 1e-8 * np.eye(4)},
    "spectrum": lambda: {"spectrum": (np.ones(N) * u.electron, np.ones(N) * u.electron)},
}


def test_equality_compares_content_not_identity():
    a, b = _full_solution(), _full_solution()
    assert a is not b and a == b and b == a
    assert not (a != b)
    assert (a == 3) is False and a != 3


@pytest.mark.parametrize("field", sorted(_CHANGES))
def test_equality_sees_every_field(full_solution, field):
    other = _full_solution(**_CHANGES[field]())
    assert full_solution != other and other != full_solution


# ---------------------------------------------------------------------- QA figure
def test_plot_full(full_solution, tmp_path):
    fig = full_solution.plot()
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 4
    assert fig.axes[2].get_yscale() == "log"
    fig.savefig(tmp_path / "qa.png")
    assert (tmp_path / "qa.png").stat().st_size > 1000


def test_plot_minimal_into_given_figure(tmp_path):
    fig = Figure()
    out = _solution(_spline(False)).plot(figure=fig)
    assert out is fig and len(fig.axes) == 4
    fig.savefig(tmp_path / "qa.png")
