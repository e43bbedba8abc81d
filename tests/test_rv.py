"""Self-calibrated radial velocities: the solution's spectrum, the RV fit and its errors,
the barycentric correction, templates, the time series and ``colorcal rv``."""

import json
import urllib.error

import astropy.units as u
import numpy as np
import pytest
from astropy.coordinates import EarthLocation, SkyCoord
from astropy.io import fits
from astropy.nddata import StdDevUncertainty
from astropy.table import QTable, Table
from astropy.time import Time
from specutils import Spectrum

from specutils_colorcal import ColorFractionCalibrator
from specutils_colorcal.cli import main
from specutils_colorcal.detector import KAI11002
from specutils_colorcal.exceptions import CalibrationError, ColorCalWarning, FrameError
from specutils_colorcal.frames.io import write_bayer_frame
from specutils_colorcal.fit.zero_point import C_M_S
from specutils_colorcal.rv import (Template, apply_barycentric_correction,
                                   barycentric_correction, measure_radial_velocity,
                                   read_template)
from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame, synthetic_star
from specutils_colorcal.solution import ColorWavelengthSolution
from specutils_colorcal.fit import FitOptions

START, STOP = 5500 * u.AA, 6075 * u.AA  # 1000 pixels of 0.575 Angstrom, as the paper's
REFERENCE = u.Quantity([START, STOP])
HEADER = {"RA": 101.2871, "DEC": -16.7161, "DATE-OBS": "2024-01-15T22:00:00",
          "EXPTIME": 600.0, "SITELAT": 28.7606, "SITELONG": -17.8792, "SITEELEV": 2396.0}


@pytest.fixture(scope="module")
def star():
    return synthetic_star(150, start=5400 * u.AA, stop=6200 * u.AA, seed=7)


@pytest.fixture(scope="module")
def template(star):
    return Template.from_spectrum(star.template(5400 * u.AA, 6200 * u.AA), normalize=False)


def _star_frame(sensor, star, velocity, seed, *, n_rows=24):
    truth = distorted_solutions(1, 1000, START, STOP, seed=seed)[0]
    sim = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=n_rows, fill_fraction=0.5,
                               lamp_spectrum=star.photons(velocity), seed=seed + 1)
    return sim


@pytest.fixture(scope="module")
def star_solution(kai_sensor, star):
    sim = _star_frame(kai_sensor, star, 3 * u.km / u.s, 30)
    return sim, ColorFractionCalibrator(kai_sensor, REFERENCE).fit(sim.ccd, rows=sim.trace_rows)


# ---------------------------------------------------------------------- the RV fit
def _noisy_spectrum(star, velocity, rng, *, snr=200.0):
    lam = np.linspace(5500.0, 6075.0, 1000)
    flux = 1e4 * star.normalized(lam * u.AA, velocity) * (1 + lam / 1e4)
    sigma = flux / snr
    return Spectrum(flux=(flux + rng.normal(0, sigma)) * u.electron, spectral_axis=lam * u.AA,
                    uncertainty=StdDevUncertainty(sigma))


def test_shifted_template_is_recovered_within_its_error(star, template, rng):
    v = 4321.0 * u.m / u.s
    pulls = []
    for _ in range(20):
        result = measure_radial_velocity(_noisy_spectrum(star, v, rng), template)
        pulls.append(((result.rv - v) / result.rv_err_lines).to_value(u.one))
    assert result.rv_err_calibration is None and result.rv_err == result.rv_err_lines
    assert abs(pulls[0]) < 3
    assert abs(np.mean(pulls)) < 3 / np.sqrt(len(pulls))
    assert 0.6 < np.std(pulls, ddof=1) < 1.4  # the Bouchy error is the scatter
    assert 100 < result.quality_factor < 10000
    np.testing.assert_allclose(result.weights.sum(), 1.0)


def test_calibration_error_weights_the_zero_point_by_the_lines(star, template, rng):
    from astropy.modeling import models

    spec = _noisy_spectrum(star, 0 * u.m / u.s, rng)
    lam = spec.spectral_axis.to_value(u.AA)
    model = models.Polynomial1D(1, c0=lam[0], c1=lam[1] - lam[0])
    sigma0 = 0.02  # Angstrom, an error of the offset alone
    solution = ColorWavelengthSolution(model, np.diag([sigma0**2, 0.0]), n_pixels=lam.size)
    pixels = Spectrum(flux=spec.flux, uncertainty=spec.uncertainty)
    result = measure_radial_velocity(solution.apply_to_spectrum(pixels), template,
                                     solution=solution)
    expected = C_M_S * sigma0 * np.sum(result.weights / lam)
    assert result.rv_err_calibration.to_value(u.m / u.s) == pytest.approx(expected, rel=1e-9)
    uniform = solution.rv_precision.to_value(u.m / u.s)
    assert expected != pytest.approx(uniform, rel=1e-3)  # not the lamp-style weighting
    total = np.hypot(result.rv_err_lines, result.rv_err_calibration)
    assert result.rv_err == total


def test_self_calibrated_frame(star_solution, template):
    sim, solution = star_solution
    result = measure_radial_velocity(solution.spectrum(), template, solution=solution)
    assert abs(result.rv - 3 * u.km / u.s) < 4 * result.rv_err
    assert result.rv_err_calibration > result.rv_err_lines  # a star is faint for colour
    # the calibration part of the error is the line-weighted zero point of δλ
    spec = solution.spectrum()
    on_truth = Spectrum(flux=spec.flux, spectral_axis=sim.wavelength,
                        uncertainty=StdDevUncertainty(spec.uncertainty.array))
    truth_rv = measure_radial_velocity(on_truth, template)
    dl = (solution.wavelength() - sim.wavelength).to_value(u.AA)
    predicted = C_M_S * np.sum(result.weights * dl / sim.wavelength.to_value(u.AA))
    actual = (result.rv - truth_rv.rv).to_value(u.m / u.s)
    assert abs(actual - predicted) < 0.05 * result.rv_err_calibration.to_value(u.m / u.s)


def test_rv_input_errors(star, star_solution, template, rng):
    spec = _noisy_spectrum(star, 0 * u.m / u.s, rng)
    bare = Spectrum(flux=spec.flux, spectral_axis=spec.spectral_axis)
    with pytest.raises(ValueError, match="no uncertainty"):
        measure_radial_velocity(bare, template)
    with pytest.raises(TypeError, match="velocity_range"):
        measure_radial_velocity(spec, template, velocity_range=500)
    with pytest.raises(TypeError, match="Spectrum"):
        measure_radial_velocity(np.ones(10), template)
    with pytest.raises(TypeError, match="template must be a specutils Spectrum"):
        measure_radial_velocity(spec, np.ones(10))
    _, solution = star_solution
    with pytest.raises(ValueError, match="not this solution's"):
        measure_radial_velocity(spec, template, solution=solution)
    far = Template.from_spectrum(star.template(4600 * u.AA, 5000 * u.AA), normalize=False)
    with pytest.raises(ValueError, match="does not cover"):
        measure_radial_velocity(spec, far)


def test_fine_fit_reaches_the_same_minimum_from_a_distant_start(star, template, rng):
    v = 2500.0 * u.m / u.s
    spec = _noisy_spectrum(star, v, rng)
    near = measure_radial_velocity(spec, template)
    start = v + 15 * u.km / u.s  # half a pixel: no cross-correlation, the fit alone
    far = measure_radial_velocity(spec, template, initial_velocity=start)
    assert far.initial_velocity == start
    assert abs(far.rv - near.rv) < 0.05 * u.m / u.s  # against an error of ~250 m/s
    assert abs(far.rv - v) < 4 * far.rv_err
    assert far.iterations >= near.iterations >= 2
    with pytest.raises(CalibrationError, match="did not converge in 2 evaluations"):
        measure_radial_velocity(spec, template, initial_velocity=start, max_iterations=2)


def test_smooth_flux_solution_is_refused(kai_sensor, star, template):
    sim = _star_frame(kai_sensor, star, 0 * u.m / u.s, 50)
    with pytest.warns(ColorCalWarning, match="fits the data poorly"):  # the lines
        smooth = ColorFractionCalibrator(kai_sensor, REFERENCE, fit=FitOptions(flux="smooth")).fit(
            sim.ccd, rows=sim.trace_rows)
    with pytest.raises(ValueError, match="per-position"):
        measure_radial_velocity(smooth.spectrum(), template, solution=smooth)


# ---------------------------------------------------------------------- templates
def test_read_template_forms(tmp_path, star):
    t = star.template(5400 * u.AA, 6200 * u.AA, 0.5 * u.AA)
    lam, flux = u.Quantity(t.spectral_axis), t.flux.value
    QTable({"wavelength": lam, "flux": flux * u.one}).write(tmp_path / "table.fits")
    hdu = fits.PrimaryHDU(flux)
    hdu.header.update(CTYPE1="WAVE", CRVAL1=5400.0, CDELT1=0.5, CRPIX1=1, CUNIT1="Angstrom")
    hdu.writeto(tmp_path / "image.fits")
    for name in ("table.fits", "image.fits"):
        spec = read_template(tmp_path / name)
        np.testing.assert_allclose(spec.spectral_axis.to_value(u.AA), lam.value)
        np.testing.assert_allclose(spec.flux.value, flux)
    (tmp_path / "junk.fits").write_bytes(b"not a spectrum")
    with pytest.raises(ValueError, match="cannot read it as a 1-D spectrum"):
        read_template(tmp_path / "junk.fits")
    with pytest.raises(FileNotFoundError):
        read_template(tmp_path / "missing.fits")


def test_read_template_without_a_unit_needs_one(tmp_path, star):
    """A FITS template stating no wavelength unit is refused, as ``colorcal rv`` does
    (its image WCS read as metres, its table as Angstrom); ``unit=`` gives it."""
    t = star.template(5400 * u.AA, 6200 * u.AA, 0.5 * u.AA)
    lam, flux = u.Quantity(t.spectral_axis).to_value(u.AA), t.flux.value
    Table({"wavelength": lam / 10, "flux": flux}).write(tmp_path / "table.fits")
    hdu = fits.PrimaryHDU(flux)
    hdu.header.update(CTYPE1="WAVE", CRVAL1=540.0, CDELT1=0.05, CRPIX1=1)
    hdu.writeto(tmp_path / "image.fits")
    for name in ("table.fits", "image.fits"):
        with pytest.raises(ValueError, match=r"its wavelengths state no unit .*give "
                           r"read_template\(path, unit='Angstrom'\)"):
            read_template(tmp_path / name)
        spec = read_template(tmp_path / name, unit="nm")
        assert spec.spectral_axis.unit == u.nm
        np.testing.assert_allclose(spec.spectral_axis.to_value(u.AA), lam, rtol=1e-12)
        np.testing.assert_allclose(spec.flux.value, flux)
        with pytest.raises(ValueError, match="not a unit of wavelength"):
            read_template(tmp_path / name, unit="kg")
        with pytest.raises(ValueError, match="is not a unit"):
            read_template(tmp_path / name, unit="parsnip")
    QTable({"wavelength": lam * u.AA, "flux": flux * u.one}).write(tmp_path / "aa.fits")
    assert read_template(tmp_path / "aa.fits", unit=u.AA).spectral_axis.unit == u.AA
    with pytest.raises(ValueError, match="states its wavelengths in Angstrom; unit=nm "
                       "contradicts it: leave out unit="):
        read_template(tmp_path / "aa.fits", unit="nm")


# ---------------------------------------------------------------------- barycentric
def test_barycentric_correction_matches_astropy():
    bc = barycentric_correction(HEADER)
    site = EarthLocation.from_geodetic(lon=-17.8792 * u.deg, lat=28.7606 * u.deg,
                                       height=2396 * u.m)
    mid = Time("2024-01-15T22:05:00", scale="utc")
    target = SkyCoord(101.2871 * u.deg, -16.7161 * u.deg)
    direct = target.radial_velocity_correction(kind="barycentric", obstime=mid, location=site)
    assert abs(bc.velocity - direct) < 1 * u.cm / u.s
    bjd = mid.tdb + mid.light_travel_time(target, kind="barycentric", location=site)
    assert abs(bc.bjd_tdb - bjd.jd) * 86400 < 1e-3
    # the same target, time and site written as N.I.N.A./FITS-standard keywords
    other = {"OBJCTRA": "06 45 08.904", "OBJCTDEC": "-16 42 57.96",
             "DATE-AVG": "2024-01-15T22:05:00", "OBSGEO-B": "28 45 38.16",
             "OBSGEO-L": "-17 52 45.12", "OBSGEO-H": 2396.0}
    assert abs(barycentric_correction(other).velocity - direct) < 1 * u.cm / u.s
    v = apply_barycentric_correction(1000 * u.m / u.s, bc)
    assert v == (1000 * u.m / u.s + bc.velocity) + 1000 * bc.velocity.to_value(u.m / u.s) \
        / C_M_S * u.m / u.s


@pytest.mark.parametrize("missing", ["RA", "DEC", "DATE-OBS", "EXPTIME", "SITELAT",
                                     "SITELONG"])
def test_missing_header_keyword_is_named(missing):
    header = {k: v for k, v in HEADER.items() if k != missing}
    with pytest.raises(FrameError, match=missing):
        barycentric_correction(header)


def test_unreadable_keyword_and_offline_observatory(monkeypatch):
    with pytest.raises(FrameError, match="DATE-OBS = 'yesterday'"):
        barycentric_correction(dict(HEADER, **{"DATE-OBS": "yesterday"}))

    def offline(name, **kwargs):
        raise urllib.error.URLError("Name or service not known")

    monkeypatch.setattr(EarthLocation, "of_site", offline)
    header = {k: v for k, v in HEADER.items() if not k.startswith("SITE")}
    with pytest.raises(FrameError, match="--site LAT,LON,HEIGHT"):
        barycentric_correction(header, observatory="Roque de los Muchachos")


# ---------------------------------------------------------------------- time series, CLI
@pytest.fixture
def science_files(tmp_path, kai_sensor, star):
    paths = []
    for k, v in enumerate((0.0, 4000.0)):
        sim = _star_frame(kai_sensor, star, v * u.m / u.s, 60 + 3 * k, n_rows=16)
        sim.ccd.meta.update(HEADER)
        sim.ccd.meta["DATE-OBS"] = f"2024-01-{15 + k}T22:00:00"
        paths.append(write_bayer_frame(sim.ccd, tmp_path / f"star{k}.fits"))
    t = star.template(5400 * u.AA, 6200 * u.AA)
    Table({"wavelength": u.Quantity(t.spectral_axis), "flux": t.flux}).write(
        tmp_path / "template.fits")
    return paths, tmp_path / "template.fits"


def run(capsys, *argv):
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def test_cli_rv_series(science_files, tmp_path, capsys):
    paths, template_file = science_files
    common = ["--sensor", "kai11002-like", "--reference", "5500,6075", "--template",
              template_file, "--serial"]
    status, out, err = run(capsys, "rv", *paths, *common, "--output", tmp_path / "rv.ecsv",
                           "--plot", tmp_path / "rv.png", "--json")
    assert status == 0, err
    report = json.loads(out)
    assert report["n_ok"] == 2 and report["time_system"] == "BJD_TDB"
    table = Table.read(tmp_path / "rv.ecsv", format="ascii.ecsv")
    for name in ("frame", "time", "rv", "rv_err", "rv_err_lines", "rv_err_calibration",
                 "barycentric_correction", "zero_point", "flags"):
        assert name in table.colnames
    assert table["rv"].unit == u.m / u.s
    for row, v in zip(table, (0.0, 4000.0)):
        assert abs(row["rv_topocentric"] - v) < 4 * row["rv_err"]
        assert row["rv"] == pytest.approx(row["rv_topocentric"] + row["barycentric_correction"]
                                          + row["rv_topocentric"]
                                          * row["barycentric_correction"] / C_M_S)
    assert (tmp_path / "rv.png").stat().st_size > 10000
    status, _, err = run(capsys, "rv", *paths, *common, "--output", tmp_path / "rv.ecsv")
    assert status == 2 and "exists" in err and err.count("\n") == 1


def test_cli_rv_reports_bad_frames_and_options(science_files, tmp_path, capsys):
    paths, template_file = science_files
    with fits.open(paths[1], mode="update") as hdul:
        del hdul[0].header["RA"]
    common = ["--sensor", "kai11002-like", "--reference", "5500,6075", "--template",
              template_file, "--serial"]
    status, out, err = run(capsys, "rv", *paths, *common)
    assert status == 1
    assert "failed" in out and "has DEC but no RA" in out and "--no-barycentric" in out
    status, out, err = run(capsys, "rv", paths[1], *common, "--no-barycentric", "--json")
    assert status == 0 and json.loads(out)["time_system"] == "MJD_UTC"
    status, _, err = run(capsys, "rv", *paths, *common, "--flux", "smooth")
    assert status == 2 and "per-position" in err
    status, _, err = run(capsys, "rv", *paths, *common, "--site", "north")
    assert status == 2 and "--site" in err


def test_cli_rv_of_few_frames_starts_no_cluster(science_files, tmp_path, capsys,
                                                monkeypatch):
    """rv decides by batch's rule: two frames run in this process, and it says so."""
    import specutils_colorcal.batch.run as run_module

    def no_cluster(*args, **kwargs):  # pragma: no cover - the failure this test catches
        raise AssertionError("a Dask cluster was started for two frames")

    monkeypatch.setattr(run_module, "Cluster", no_cluster)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    paths, template_file = science_files
    status, out, err = run(capsys, "rv", *paths, "--sensor", "kai11002-like", "--reference",
                           "5500,6075", "--template", template_file, "--no-barycentric")
    assert status == 0, err
    assert "colorcal: 2 frames: measuring them in this process" in err
    assert "--n-workers N to start one" in err
    status, out, err = run(capsys, "rv", *paths, "--sensor", "kai11002-like", "--reference",
                           "5500,6075", "--template", template_file, "--no-barycentric",
                           "--json")
    assert status == 0 and err == "" and json.loads(out)["n_ok"] == 2
    status, out, err = run(capsys, "rv", *paths, "--sensor", "kai11002-like", "--reference",
                           "5500,6075", "--template", template_file, "--scheduler",
                           "tcp://127.0.0.1:1", "--scheduler-file", tmp_path / "s.json")
    assert status == 2 and "not both" in err


def test_cli_rv_of_a_ser_video_takes_its_gain_and_read_noise(kai_sensor, star,
                                                             tmp_path, capsys):
    """A SER video's header has no gain or read noise: ``rv`` takes them as ``--gain`` and
    ``--read-noise`` (the frames are registered and added, as ``calibrate`` does), and
    the velocity of the added frames is the star's."""
    from specutils_colorcal.frames import write_ser

    truth = distorted_solutions(1, 1000, START, STOP, seed=60)[0]
    frames = [simulate_bayer_frame(kai_sensor, truth, KAI11002, n_rows=48, trace_sigma=2.5,
                                   fill_fraction=0.3, lamp_spectrum=star.photons(2 * u.km / u.s),
                                   seed=61 + k).ccd for k in range(3)]
    gain = float(frames[0].meta["GAIN"])
    video = write_ser(tmp_path / "star.ser",
                      [np.clip(np.rint(f.data), 0, 2**14 - 1).astype(np.uint16)
                       for f in frames], bit_depth=14,
                      timestamps=Time("2024-01-15T22:00:00") + np.arange(3) * u.s)
    t = star.template(5400 * u.AA, 6200 * u.AA)
    Table({"wavelength": u.Quantity(t.spectral_axis), "flux": t.flux}).write(
        tmp_path / "template.fits")
    common = ["--sensor", "kai11002-like", "--reference", "5500,6075", "--template",
              tmp_path / "template.fits", "--serial", "--no-barycentric", "--json"]
    status, out, err = run(capsys, "rv", video, *common, "--gain", gain, "--read-noise",
                           KAI11002.read_noise)
    assert status == 0, out + err
    row = json.loads(out)["frames"][0]
    assert abs(row["rv_m_s"] - 2000.0) < 4 * row["rv_err_m_s"], row
    # the gain is used: four times the electrons per ADU, half the calibration's error
    status, out, err = run(capsys, "rv", video, *common, "--gain", 4 * gain,
                           "--read-noise", KAI11002.read_noise)
    assert status == 0, out + err
    ratio = json.loads(out)["frames"][0]["rv_err_calibration_m_s"] \
        / row["rv_err_calibration_m_s"]
    assert 0.4 < ratio < 0.6
