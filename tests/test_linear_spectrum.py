"""1-D spectra on a linear wavelength grid (``solution.spectrum(linear=True)``,
``colorcal apply --linear``): the WCS of the file, flux conserved over any 50 Å window,
the uncertainty carried, the wavelength uncertainty, the BeSS keywords, and both outputs
read back by ``specutils.Spectrum.read``."""

import json
import warnings

import astropy.units as u
import numpy as np
import pytest
from astropy.io import fits
from astropy.modeling import models
from astropy.wcs import WCS
from specutils import Spectrum

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.cli import main
from specutils_colorcal.detector import Detector
from specutils_colorcal.exceptions import ColorCalWarning
from specutils_colorcal.extract import ExtractionOptions
from specutils_colorcal.simulate import simulate_bayer_frame
from specutils_colorcal.solution import ColorWavelengthSolution
from specutils_colorcal.solution.linear import (bess_keywords, linear_grid, resample_linear,
                                                write_linear_fits)

N_COLS = 600
OBSERVATION = {"OBJECT": "gam Cas", "DATE-OBS": "2024-10-01T21:00:00.000",
               "EXPTIME": 240.0, "OBSERVER": "A. Observer", "TELESCOP": "C8",
               "INSTRUME": "Alpy 600", "SITENAME": "Home", "SITELAT": 45.2,
               "SITELONG": -1.5, "SITEELEV": 120.0}


@pytest.fixture(scope="module")
def solution():
    """A forward fit of a simulated lamp frame (non-linear λ(x)), with its spectrum."""
    sensor = SensorResponse.builtin("nikon-d5100")
    x = np.arange(N_COLS)
    truth = (4700.0 + 3.8 * x + 4e-4 * (x - 300.0) ** 2) * u.AA
    frame = simulate_bayer_frame(sensor, truth, Detector(gain=2.0, read_noise=6.0,
                                                         well_depth=30000.0, bits=16),
                                 n_rows=64, trace_sigma=3.0, temperature=3200 * u.K,
                                 seed=4).ccd
    return ColorFractionCalibrator(sensor, [4700, 7000] * u.AA,
                                   extraction=ExtractionOptions(background="none")).fit(
        frame, rows=slice(16, 48))


def _cumulative(edges, counts):
    """The integral of a piecewise-constant density (``counts`` per bin) up to any λ."""
    total = np.concatenate([[0.0], np.cumsum(counts)])
    return lambda lam: np.interp(lam, edges, total)


def _edges(centres):
    mid = 0.5 * (centres[1:] + centres[:-1])
    return np.concatenate([[2 * centres[0] - mid[0]], mid, [2 * centres[-1] - mid[-1]]])


def _kept(lam, counts, spec, starts, width):
    """Resampled over original flux integrals of the windows ``starts + (0, width)``."""
    original = _cumulative(_edges(lam), counts)
    grid = spec.spectral_axis.to_value(u.AA)
    step = grid[1] - grid[0]
    resampled = _cumulative(np.concatenate([grid - step / 2, [grid[-1] + step / 2]]),
                            spec.flux.value * step)
    return (resampled(starts + width) - resampled(starts)) / (
        original(starts + width) - original(starts))


def test_the_flux_in_any_50_angstrom_window_is_kept(solution):
    """A lamp's counts (a smooth spectrum, 0.5 % noise) on the fitted, non-linear λ(x):
    every 50 Å window keeps its flux within 0.1 % (the ends of a window cut an output bin
    and an input pixel at different places: the error is the pixels' scatter times the
    bin's share, step / 50 Å)."""
    lam = solution.wavelength().value
    rng = np.random.default_rng(8)
    counts = 2e4 * np.exp(-0.5 * ((lam - 6200.0) / 900.0) ** 2) * (1 + rng.normal(
        0, 0.005, lam.size))
    spec = resample_linear(solution, counts * u.adu, np.sqrt(counts))
    grid = spec.spectral_axis.to_value(u.AA)
    starts = rng.uniform(grid[0], grid[-1] - 50.0, 500)
    assert np.max(np.abs(_kept(lam, counts, spec, starts, 50.0) - 1.0)) < 1e-3
    assert spec.flux.unit == u.adu / u.AA
    step = grid[1] - grid[0]
    assert step == pytest.approx((lam[-1] - lam[0]) / (lam.size - 1), rel=1e-9)


def test_the_flux_between_grid_edges_is_kept_exactly(solution):
    """The fit's own spectrum (whose per-pixel flux jumps by up to 60 % at the red end)
    keeps its flux exactly over windows that start and end on output-bin edges."""
    flux, _ = solution.spectrum_flux
    spec = solution.spectrum(linear=True)
    grid = spec.spectral_axis.to_value(u.AA)
    step = grid[1] - grid[0]
    rng = np.random.default_rng(9)
    first = rng.integers(0, grid.size - 14, 200)
    starts = grid[first] - step / 2
    kept = _kept(solution.wavelength().value, flux.value, spec, starts, 13 * step)
    np.testing.assert_allclose(kept, 1.0, rtol=0, atol=1e-9)
    assert spec.flux.unit == u.electron / u.AA


def test_the_uncertainty_is_carried_as_monte_carlo_says():
    """Noise realisations resampled scatter as the propagated sigma (to 5 %)."""
    sol = ColorWavelengthSolution(models.Polynomial1D(2, c0=5000.0, c1=2.0, c2=2e-3),
                                  np.eye(3) * 1e-10, n_pixels=200)
    rng = np.random.default_rng(3)
    sigma = np.full(200, 10.0)
    spec = resample_linear(sol, np.full(200, 100.0) * u.adu, sigma, step=3.1 * u.AA)
    draws = np.array([resample_linear(sol, (100.0 + rng.normal(0, 10.0, 200)) * u.adu,
                                      sigma, step=3.1 * u.AA).flux.value
                      for _ in range(300)])
    ok = np.isfinite(spec.flux.value)
    # 300 draws: each bin's scatter known to 4 %
    np.testing.assert_allclose(draws.std(axis=0)[ok], spec.uncertainty.array[ok], rtol=0.2)
    ratio = draws.std(axis=0)[ok].mean() / spec.uncertainty.array[ok].mean()
    assert ratio == pytest.approx(1.0, abs=0.05)


def test_a_file_whose_wcs_gives_the_grid(solution, tmp_path):
    spec = solution.spectrum(linear=True, step=2.5 * u.AA)
    header = bess_keywords(fits.Header(OBSERVATION))
    path = write_linear_fits(spec, tmp_path / "star.fits", header=header)
    with fits.open(path) as hdul:
        assert [h.name for h in hdul] == ["PRIMARY", "STD", "WAVEUNC"]
        primary = hdul[0].header
        wcs = WCS(primary)
        pixels = np.arange(primary["NAXIS1"])
        world = wcs.wcs_pix2world(pixels, 0)[0]
        np.testing.assert_allclose(world, spec.spectral_axis.to_value(u.AA), rtol=0,
                                   atol=1e-6)
        assert primary["CTYPE1"] == "Wavelength" and primary["CUNIT1"] == "Angstrom"
        assert primary["CDELT1"] == pytest.approx(2.5) and primary["CRPIX1"] == 1.0
        sigma_lam = hdul["WAVEUNC"].data
        assert np.all(sigma_lam > 0) and hdul["WAVEUNC"].header["BUNIT"] == "Angstrom"
        half = np.linspace(-0.5, N_COLS - 0.5, 2 * N_COLS + 1)  # the pixels' edges too
        expected = solution.wavelength_uncertainty(
            np.interp(world, solution.wavelength(half).value, half)).value
        np.testing.assert_allclose(sigma_lam, expected, rtol=1e-6)
    back = Spectrum.read(path)
    np.testing.assert_allclose(back.spectral_axis.to_value(u.AA), world, atol=1e-6)
    np.testing.assert_allclose(back.flux.value, spec.flux.value, equal_nan=True)
    np.testing.assert_allclose(back.uncertainty.array, spec.uncertainty.array,
                               equal_nan=True)
    assert back.flux.unit == u.electron / u.AA


def test_bess_keywords_from_the_header_and_the_options():
    header = bess_keywords(fits.Header(OBSERVATION), instrument="C8 + Alpy 600 + ASI183MC")
    assert header["OBJNAME"] == "gam Cas" and header["OBSERVER"] == "A. Observer"
    assert header["BSS_INST"] == "C8 + Alpy 600 + ASI183MC" and header["BSS_SITE"] == "Home"
    assert header["EXPTIME"] == 240.0 and header["DATE-OBS"] == OBSERVATION["DATE-OBS"]
    assert header["BSS_VHEL"] == 0.0 and header["BSS_LONG"] == pytest.approx(358.5)
    assert header["BSS_LAT"] == 45.2 and header["BSS_ELEV"] == 120.0
    with pytest.warns(ColorCalWarning, match=r"OBSERVER \(--observer\), BSS_INST "
                                             r"\(--instrument\), BSS_SITE \(--site-name\)"):
        bess_keywords(fits.Header({"OBJECT": "x", "DATE-OBS": "2024-01-01T00:00:00",
                                   "EXPTIME": 1.0}))
    with pytest.raises(ValueError, match="longer than 40"):
        bess_keywords(fits.Header(OBSERVATION), site="x" * 41)
    with pytest.raises(ValueError, match="non-ASCII"):
        bess_keywords(fits.Header(OBSERVATION), objname="γ Cas")


def test_masked_pixels_and_bad_steps():
    sol = ColorWavelengthSolution(models.Polynomial1D(1, c0=5000.0, c1=2.0),
                                  np.eye(2) * 1e-10, n_pixels=40)
    flux = np.full(40, 50.0)
    flux[10] = np.nan
    spec = resample_linear(sol, flux * u.adu, np.full(40, 5.0), step=2 * u.AA)
    assert spec.mask.sum() == 1 and np.isnan(spec.flux.value[10])
    assert spec.flux.value[0] == pytest.approx(25.0)
    with pytest.raises(TypeError, match="Quantity"):
        linear_grid([5000.0, 5001.0, 5002.0] * u.AA, step=2.0)
    with pytest.raises(u.UnitsError, match="Angstrom"):
        linear_grid([5000.0, 5001.0, 5002.0] * u.AA, step=2.0 * u.s)
    with pytest.raises(ValueError, match="fewer than 2 bins"):
        linear_grid([5000.0, 5001.0, 5002.0] * u.AA, step=20 * u.AA)
    with pytest.raises(ValueError, match="linear=True"):
        ColorWavelengthSolution(models.Polynomial1D(1, c0=5000.0, c1=2.0), np.eye(2),
                                n_pixels=3, spectrum=([1.0, 2, 3] * u.electron,
                                                      [1.0, 1, 1] * u.electron)
                                ).spectrum(step=2 * u.AA)


@pytest.fixture(scope="module")
def files(tmp_path_factory, solution):
    root = tmp_path_factory.mktemp("apply")
    solution.write(root / "sol.asdf")
    flux, sigma = solution.spectrum_flux
    counts = np.nan_to_num(flux.value / 2.0, nan=0.0)  # in ADU of a 2 e-/ADU camera
    header = fits.Header(OBSERVATION)
    header["BUNIT"] = "adu"
    fits.HDUList([fits.PrimaryHDU(counts, header),
                  fits.ImageHDU(np.nan_to_num(sigma.value / 2.0, nan=1.0), name="UNCERT")]
                 ).writeto(root / "spec.fits")
    return root


def test_apply_linear_writes_a_bess_ready_file(files, capsys):
    out = files / "linear.fits"
    status = main(["apply", str(files / "sol.asdf"), str(files / "spec.fits"), "--output",
                   str(out), "--linear", "--step", "2", "--instrument", "C8 Alpy600 ASI183",
                   "--json"])
    report = json.loads(capsys.readouterr().out)
    assert status == 0 and report["format"] == "linear" and report["cdelt1"] == 2.0
    header = fits.getheader(out)
    for key in ("OBJNAME", "DATE-OBS", "EXPTIME", "OBSERVER", "BSS_INST", "BSS_SITE",
                "BSS_VHEL", "CRVAL1", "CDELT1", "CRPIX1", "CTYPE1", "CUNIT1"):
        assert key in header, key
    assert header["BSS_INST"] == "C8 Alpy600 ASI183" and header["BUNIT"] == "adu / Angstrom"
    spec = Spectrum.read(out)
    assert spec.uncertainty is not None and spec.spectral_axis[0].unit == u.AA
    table_out = files / "table.fits"
    assert main(["apply", str(files / "sol.asdf"), str(files / "spec.fits"), "--output",
                 str(table_out)]) == 0
    capsys.readouterr()
    table = Spectrum.read(table_out, format="tabular-fits")
    assert table.flux.unit == u.adu and table.flux.size == N_COLS


def test_apply_options_that_need_linear(files, capsys):
    assert main(["apply", str(files / "sol.asdf"), str(files / "spec.fits"), "--output",
                 str(files / "x.fits"), "--object", "x"]) == 2
    assert "give --linear" in capsys.readouterr().err
    assert main(["apply", str(files / "sol.asdf"), str(files / "spec.fits"), "--output",
                 str(files / "x.fits"), "--linear", "--step", "-1"]) == 2
    assert "--step" in capsys.readouterr().err
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert main(["apply", str(files / "sol.asdf"), str(files / "spec.fits"), "--output",
                     str(files / "y.fits"), "--linear", "--site-name", "y" * 41]) == 2
    assert "longer than 40" in capsys.readouterr().err
