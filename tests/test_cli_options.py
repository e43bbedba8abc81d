"""The command line's one vocabulary: every number checked where it enters (one parser
per kind), the same option names in every subcommand (old spellings warn), text that
prints on any stream, and the documented workflows (star frames, darks) runnable from
the command line."""

import json

import astropy.units as u
import numpy as np
import pytest
from astropy.io import fits
from astropy.table import Table

from specutils_colorcal.cli import main


def _run(capsys, *argv):
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def lamp(tmp_path_factory):
    path = tmp_path_factory.mktemp("lamp") / "lamp.fits"
    assert main(["simulate-frame", "--kind", "lamp", "--output", str(path), "--pixels", "400",
                 "--rows", "0:32", "--json"]) == 0
    return path


# ---------------------------------------------------------------------- one parser per kind
BAD_VALUES = [
    (["calibrate", "{lamp}", "--sensor", "kai11002-like", "--reference", "4700,7000",
      "--search-range", "nan"], "argument --search-range: nan"),
    (["calibrate", "{lamp}", "--sensor", "kai11002-like", "--reference", "4700,7000",
      "--search-range", "0"], "argument --search-range: 0"),
    (["calibrate", "{lamp}", "--sensor", "kai11002-like", "--reference", "4700,7000",
      "--search-range=-5"], "argument --search-range: -5"),
    (["sensors", "predict", "sony-ilce-7m3", "--reference", "4700,7000", "--fill", "2"],
     "argument --fill: 2: give a fraction in (0, 1]"),
    (["sensors", "predict", "sony-ilce-7m3", "--reference", "4700,7000", "--bits", "64"],
     "argument --bits: 64: give an ADC bit depth in 1 .. 24"),
    (["simulate", "--runs", "2", "--bits", "64"], "argument --bits: 64"),
    (["simulate", "--runs", "2", "--seed=-1"], "argument --seed: -1: give a seed in 0 .."),
    (["demo", "--seed=-1", "--output-dir", "{tmp}/demo"], "argument --seed: -1"),
    (["simulate-frame", "--kind", "lamp", "--output", "{tmp}/x.fits", "--seed=-1"],
     "argument --seed: -1"),
    (["sensors", "rank", "--reference", "4700,7000", "--sensors", ""],
     "argument --sensors: '': give one name or more"),
    (["sensors", "predict", "sony-ilce-7m3", "--reference", "4700"],
     "argument --reference: '4700': give two different positive wavelengths"),
    (["sensors", "predict", "sony-ilce-7m3", "--reference", "4700,7000", "--well-depth", "0"],
     "argument --well-depth: 0: give a positive number"),
    (["sensors", "predict", "sony-ilce-7m3", "--reference", "4700,7000", "--rows", "5:2"],
     "argument --rows: '5:2': give a range A:B with 0 <= A < B"),
    (["calibrate", "{lamp}", "--sensor", "kai11002-like", "--reference", "4700,7000",
      "--rows", "9:3"], "argument --rows: '9:3'"),
]


@pytest.mark.parametrize("argv, needle", BAD_VALUES)
def test_every_number_is_checked_where_it_enters(argv, needle, lamp, tmp_path, capsys):
    argv = [a.format(lamp=lamp, tmp=tmp_path) for a in argv]
    code, out, err = _run(capsys, *argv)
    assert code == 2, (out, err)
    assert needle in err, err
    assert err.startswith("colorcal: error:") and err.count("\n") == 1, err
    assert not list(tmp_path.iterdir())  # nothing written on the error


# ---------------------------------------------------------------------- one vocabulary
def test_the_planner_takes_the_shared_names_and_the_old_ones_warn(capsys):
    common = ["sensors", "predict", "sony-ilce-7m3", "--pixels", "500", "--json"]
    code, new, err = _run(capsys, *common, "--reference", "4700,7000", "--lamp-temperature",
                          "3200K", "--well-depth", "50000", "--rows", "0:16")
    assert code == 0 and err == "", err
    code, old, err = _run(capsys, *common, "--range", "4700,7000", "--lamp", "3200K",
                          "--well", "50000", "--rows", "16")
    assert code == 0
    assert json.loads(old) == json.loads(new)
    for spelling, replacement in (("--range", "--reference"), ("--lamp", "--lamp-temperature"),
                                  ("--well", "--well-depth"), ("--rows 16", "--rows 0:16")):
        assert f"colorcal: warning: {spelling}" in err and replacement in err, err
    assert "deprecated" in err


def test_simulate_takes_lamp_temperature_and_the_old_temperature_warns(tmp_path, capsys):
    code, _, err = _run(capsys, "simulate-frame", "--kind", "lamp", "--output",
                        tmp_path / "a.fits", "--lamp-temperature", "3200K", "--pixels", "100")
    assert code == 0 and err == "", err
    code, _, err = _run(capsys, "simulate-frame", "--kind", "lamp", "--output",
                        tmp_path / "b.fits", "--temperature", "3200K", "--pixels", "100")
    assert code == 0 and "--temperature is deprecated" in err
    assert np.array_equal(fits.getdata(tmp_path / "a.fits"), fits.getdata(tmp_path / "b.fits"))


def test_debug_is_taken_after_the_subcommand_too(capsys):
    code, _, err = _run(capsys, "sensors", "predict", "sony-ilce-7m3", "--reference",
                        "4700,7000", "--pixels", "3", "--debug")
    assert code == 2 and "Traceback" in err and "--pixels 3" in err


def test_rv_help_offers_only_what_rv_takes(capsys):
    assert main(["rv", "--help"]) == 0
    out = capsys.readouterr().out
    assert "--method" not in out and "--flux" not in out
    assert "--gain" in out and "--read-noise" in out and "--template-unit" in out


# ---------------------------------------------------------------------- units, files
def test_calibrate_and_the_planner_print_the_same_unit(lamp, capsys):
    code, out, _ = _run(capsys, "calibrate", lamp, "--sensor", "kai11002-like", "--reference",
                        "4700,7000")
    assert code == 0 and " Å over 400 pixels" in out and "Angstrom" not in out


def test_a_dangling_symlink_output_is_named_as_such(lamp, tmp_path, capsys):
    link = tmp_path / "sol.asdf"
    link.symlink_to(tmp_path / "missing" / "x.asdf")
    code, _, err = _run(capsys, "calibrate", lamp, "--sensor", "kai11002-like", "--reference",
                        "4700,7000", "--output", link)
    assert code == 2 and "is a symbolic link to" in err and "does not exist" in err, err
    assert "another process" not in err
    assert link.is_symlink() and not (tmp_path / "missing").exists()


# ---------------------------------------------------------------------- rv
@pytest.fixture(scope="module")
def star_files(tmp_path_factory):
    """Two star frames (0 and 4 km/s) and their template, made by the command line."""
    root = tmp_path_factory.mktemp("star")
    for k, v in enumerate(("0", "4")):
        assert main(["simulate-frame", "--kind", "star", "--output", str(root / f"s{k}.fits"),
                     "--reference", "5500,6075", "--rows", "0:16", "--velocity", v,
                     "--seed", str(60 + 3 * k), "--date-obs", f"2024-01-{15 + k}T22:00:00",
                     "--json"]) == 0
    return [root / "s0.fits", root / "s1.fits"], root / "s0-template.fits"


def _rv(capsys, frames, template, *extra):
    return _run(capsys, "rv", *frames, "--sensor", "kai11002-like", "--reference", "5500,6075",
                "--template", template, "--serial", "--no-barycentric", *extra)


def test_rv_of_star_frames_made_by_simulate_frame(star_files, capsys):
    frames, template = star_files
    code, out, err = _rv(capsys, frames, template, "--json")
    assert code == 0, err
    report = json.loads(out)
    assert report["n_ok"] == 2
    first, second = report["frames"]
    difference = second["rv_m_s"] - first["rv_m_s"]
    error = np.hypot(first["rv_err_lines_m_s"], second["rv_err_lines_m_s"])
    # the calibration's zero points differ too: within the total errors
    assert abs(difference - 4000.0) < 4 * np.hypot(first["rv_err_m_s"], second["rv_err_m_s"])
    assert error > 0


@pytest.mark.parametrize("extra, needle", [
    (["--velocity-range", "0"], "argument --velocity-range: 0"),
    (["--velocity-range=-5"], "argument --velocity-range: -5"),
    (["--template-fwhm=-1"], "argument --template-fwhm: -1: give a positive length"),
    (["--method", "paper"], "leave out --method and --flux"),
    (["--flux", "smooth"], "a smooth flux is biased by the star's lines"),
    (["--template-unit", "kg"], "argument --template-unit: 'kg': give a wavelength unit"),
])
def test_rv_refuses_bad_options_before_any_frame(star_files, capsys, extra, needle):
    frames, template = star_files
    code, out, err = _rv(capsys, frames, template, *extra)
    assert code == 2 and needle in err, err
    assert out == ""


def _table_template(path, wavelength, flux, unit="Angstrom"):
    cols = [fits.Column(name="wavelength", format="D", array=wavelength, unit=unit),
            fits.Column(name="flux", format="D", array=flux)]
    fits.BinTableHDU.from_columns(cols).writeto(path)
    return path


def test_rv_refuses_bad_templates_with_exit_2(star_files, tmp_path, capsys):
    frames, template = star_files
    good = Table.read(template)
    lam = np.asarray(good["wavelength"], dtype=float)
    flux = np.asarray(good["flux"], dtype=float)
    cases = {
        "zero": (_table_template(tmp_path / "zero.fits", lam, 0 * flux), "its flux is zero"),
        "no unit": (_table_template(tmp_path / "nounit.fits", lam, flux, unit=None),
                    "have no unit; give --template-unit"),
        "off range": (_table_template(tmp_path / "far.fits", lam + 3000, flux),
                      "covers 8400.0"),
    }
    for name, (path, needle) in cases.items():
        code, out, err = _rv(capsys, frames, path)
        assert code == 2 and needle in err, (name, err)
        assert err.strip().splitlines()[-1].startswith("colorcal: error:"), (name, err)
    # a template without a unit is read in the unit given
    nm = _table_template(tmp_path / "nm.fits", lam / 10, flux, unit=None)
    code, out, err = _rv(capsys, frames[:1], nm, "--template-unit", "nm", "--json")
    assert code == 0, err
    code, out, err = _rv(capsys, frames[:1], template, "--json")
    reference = json.loads(out)["frames"][0]["rv_m_s"]
    code, out, err = _rv(capsys, frames[:1], nm, "--template-unit", "nm", "--json")
    assert json.loads(out)["frames"][0]["rv_m_s"] == pytest.approx(reference, abs=1.0)


# ---------------------------------------------------------------------- darks, badpix
def test_darks_from_the_command_line_give_the_badpix_mask(tmp_path, capsys):
    darks = []
    for k in range(1, 6):
        darks.append(tmp_path / f"dark{k}.fits")
        code, _, err = _run(capsys, "simulate-frame", "--kind", "dark", "--seed", k,
                            "--output", darks[-1], "--pixels", "300", "--rows", "0:32")
        assert code == 0, err
    assert not np.array_equal(fits.getdata(darks[0]), fits.getdata(darks[1]))  # noise
    code, out, err = _run(capsys, "badpix", *darks, "--output", tmp_path / "mask.fits",
                          "--json")
    assert code == 0, err
    assert json.loads(out)["n_bad"] == 3
    assert int(np.count_nonzero(fits.getdata(tmp_path / "mask.fits"))) == 3


def test_sensors_show_writes_a_sensor_file_to_start_from(tmp_path, capsys):
    from specutils_colorcal import SensorResponse

    out_file = tmp_path / "my-camera.ecsv"
    code, _, err = _run(capsys, "sensors", "show", "kai11002-like", "--output", out_file,
                        "--name", "my-camera")
    assert code == 0, err
    mine = SensorResponse.read(out_file)
    builtin = SensorResponse.builtin("kai11002-like")
    assert mine.name == "my-camera" and mine.colors == builtin.colors
    lam = np.linspace(5000, 6000, 11) * u.AA
    assert np.allclose(mine.qe(lam), builtin.qe(lam))


# ---------------------------------------------------------------------- progress
def test_characterize_shows_its_steps_on_a_terminal(tmp_path, capsys, monkeypatch):
    import sys

    arc = tmp_path / "arc.fits"
    assert main(["simulate-frame", "--kind", "arc", "--output", str(arc), "--json"]) == 0
    capsys.readouterr()
    argv = ["characterize", "--arc", arc, "--lines", "neon", "--reference", "4700,7000"]
    code, out, err = _run(capsys, *argv, "--output", tmp_path / "a.ecsv")
    assert code == 0 and "fitting the lines" not in err  # not a terminal: no bar
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    code, out, err = _run(capsys, *argv, "--output", tmp_path / "b.ecsv")
    assert code == 0, err
    assert "reading arc.fits" in err and "fitting the lines and the response" in err
    assert "measuring the lines, pass 1" in err  # the bar advances within the fit
    code, out, err = _run(capsys, *argv, "--output", tmp_path / "c.ecsv", "--json")
    assert code == 0 and "fitting" not in err  # --json: quiet
