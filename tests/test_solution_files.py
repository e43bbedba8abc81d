"""Files named as users name them: long names, ``out/`` directories, FITS exports."""

import fnmatch
import os

import astropy.units as u
import numpy as np
import pytest
from astropy.io import fits
from astropy.modeling import models

from specutils_colorcal import ColorWavelengthSolution
from specutils_colorcal._utils.files import (TEMPORARY_PATTERN, atomic_output,
                                             temporary_affixes)
from specutils_colorcal.cli import main
from specutils_colorcal.exceptions import SolutionFileError, UnsafePathError
from specutils_colorcal.frames.io import write_bayer_frame

N = 300
EXPORT = "this is a FITS export; read the ASDF solution"


@pytest.fixture
def sol():
    model = models.Chebyshev1D(2, c0=5850.0, c1=1150.0, c2=0.4, domain=(0, N - 1))
    return ColorWavelengthSolution(model, 1e-6 * np.eye(3), n_pixels=N)


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


# ---------------------------------------------------------------------- long names
@pytest.mark.parametrize("name", ["s" * 245 + ".asdf", "é" * 122 + ".asdf",
                                  "x" * 255])
def test_a_name_of_up_to_255_bytes_is_written(sol, tmp_path, name):
    assert len(os.fsencode(name)) in (249, 250, 255)
    path = tmp_path / name
    sol.write(path)
    assert ColorWavelengthSolution.read(path) == sol
    assert os.listdir(tmp_path) == [name]  # no temporary left


def test_long_temporaries_fit_and_match_the_cleanup_pattern(tmp_path):
    for name in ["a.fits", "b" * 200 + ".fits", "ü" * 127, "c" * 255]:
        prefix, suffix = temporary_affixes(name)
        temporary = prefix + "12345678" + suffix
        assert len(os.fsencode(temporary)) <= 255, name
        assert fnmatch.fnmatch(temporary, TEMPORARY_PATTERN), temporary
    seen = []
    with atomic_output(tmp_path / ("d" * 255)) as tmp:
        seen.append(os.path.basename(tmp))
        with open(tmp, "w") as fh:
            fh.write("x")
    assert len(os.fsencode(seen[0])) <= 255 and seen[0].endswith(".part")
    assert os.listdir(tmp_path) == ["d" * 255]


def test_apply_writes_a_250_byte_output_name(sol, tmp_path, capsys):
    sol.write(tmp_path / "sol.asdf")
    fits.PrimaryHDU(np.ones(N)).writeto(tmp_path / "spec.fits")
    name = "o" * 245 + ".fits"
    code, _, err = _run(capsys, "apply", tmp_path / "sol.asdf", tmp_path / "spec.fits",
                        "--output", tmp_path / name)
    assert code == 0, err
    with fits.open(tmp_path / name) as hdul:
        assert len(hdul[1].data) == N


# ---------------------------------------------------------------------- out/ is a directory
def test_output_with_a_trailing_slash_writes_inside_the_directory(sol, tmp_path, capsys):
    sol.write(tmp_path / "sol.asdf")
    fits.PrimaryHDU(np.ones(N)).writeto(tmp_path / "spec.fits")
    (tmp_path / "out").mkdir()
    code, _, err = _run(capsys, "apply", tmp_path / "sol.asdf", tmp_path / "spec.fits",
                        "--output", f"{tmp_path}/out/")
    assert code == 0, err
    assert os.listdir(tmp_path / "out") == ["spec.fits"]
    listing = sorted(os.listdir(tmp_path))
    code, _, err = _run(capsys, "apply", tmp_path / "sol.asdf", tmp_path / "spec.fits",
                        "--output", f"{tmp_path}/new/")
    assert code == 2 and err.count("\n") == 1
    assert "new/: no such directory" in err and "create it first" in err, err
    assert sorted(os.listdir(tmp_path)) == listing  # neither 'new' nor a file called so


def test_calibrate_into_a_directory_names_the_solution_after_the_frame(
        tmp_path, small_frame, capsys):
    frame = write_bayer_frame(small_frame.ccd, tmp_path / "night1.fits")
    (tmp_path / "out").mkdir()
    code, _, err = _run(capsys, "calibrate", frame, "--sensor", "kai11002-like",
                        "--reference", "4700,7000", "--output", f"{tmp_path}/out/")
    assert code == 0, err
    assert os.listdir(tmp_path / "out") == ["night1.asdf"]
    back = ColorWavelengthSolution.read(tmp_path / "out" / "night1.asdf")
    assert back.n_pixels == small_frame.ccd.shape[1] == 1000


def test_a_library_write_to_a_directory_name_is_refused(sol, tmp_path):
    with pytest.raises(UnsafePathError, match="names a directory"):
        sol.write(f"{tmp_path}/")
    with pytest.raises(UnsafePathError, match="names a directory"):
        sol.write(f"{tmp_path}/new/")
    assert os.listdir(tmp_path) == []


# ---------------------------------------------------------------------- FITS exports
def test_write_picks_the_format_from_the_suffix(sol, tmp_path):
    sol.write(tmp_path / "s.fits")
    with fits.open(tmp_path / "s.fits") as hdul:
        assert hdul[0].header["CTYPE1"] == "WAVE-TAB"
    sol.write(tmp_path / "s.asdf")
    assert (tmp_path / "s.asdf").read_bytes()[:5] == b"#ASDF"
    sol.write(tmp_path / "s.sol")  # another suffix: the solution
    assert ColorWavelengthSolution.read(tmp_path / "s.sol") == sol
    sol.write(tmp_path / "export.dat", format="fits")
    assert (tmp_path / "export.dat").read_bytes()[:9] == b"SIMPLE  ="


@pytest.mark.parametrize("name, kwargs, needle", [
    ("x.fits", {"format": "asdf"}, "suffix .fits names the FITS export; name the file x.asdf"),
    ("x.asdf", {"format": "fits"}, "suffix .asdf names the ASDF solution"),
    ("x.fits.gz", {}, "compressed"),
    ("x.asdf", {"format": "yaml"}, "format='yaml'"),
])
def test_write_refuses_a_format_its_suffix_contradicts(sol, tmp_path, name, kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        sol.write(tmp_path / name, **kwargs)
    with pytest.raises(ValueError, match="names the ASDF solution"):
        sol.write_fits(tmp_path / "y.asdf")
    assert os.listdir(tmp_path) == []


def test_read_refuses_a_fits_export_saying_what_it_is(sol, tmp_path, capsys):
    sol.write_fits(tmp_path / "export.fits")
    with pytest.raises(SolutionFileError, match=f"export.fits: {EXPORT}"):
        ColorWavelengthSolution.read(tmp_path / "export.fits")
    fits.PrimaryHDU(np.ones(N)).writeto(tmp_path / "spec.fits")
    code, _, err = _run(capsys, "apply", tmp_path / "export.fits", tmp_path / "spec.fits",
                        "--output", tmp_path / "out.fits")
    assert code == 2 and EXPORT in err and err.count("\n") == 1, err
    assert not (tmp_path / "out.fits").exists()
    with pytest.raises(SolutionFileError, match="spec.fits is a FITS file, not a solution"):
        ColorWavelengthSolution.read(tmp_path / "spec.fits")
    assert u.Quantity(sol.wavelength()).size == N


def test_calibrate_says_at_write_time_that_a_fits_output_is_an_export(
        tmp_path, small_frame, capsys):
    """``--output NAME.fits`` writes the FITS export, as ``write`` does, with one warning
    naming what reads it back (nothing) and both fixes; ``--format fits`` says it is meant."""
    frame = write_bayer_frame(small_frame.ccd, tmp_path / "night1.fits")
    argv = ["calibrate", frame, "--sensor", "kai11002-like", "--reference", "4700,7000"]
    code, out, err = _run(capsys, *argv, "--output", tmp_path / "sol.fits")
    assert code == 0, err
    said = [line for line in err.splitlines() if "--output" in line]
    assert len(said) == 1 and said[0].startswith("colorcal: warning: --output "), err
    assert "FITS -TAB export" in said[0] and "do not read" in said[0]
    assert "name it sol.asdf for the solution, or give --format fits" in said[0]
    assert "wrote " + str(tmp_path / "sol.fits") + " (the FITS -TAB export)" in out
    with fits.open(tmp_path / "sol.fits") as hdul:
        assert hdul[0].header["CTYPE1"] == "WAVE-TAB"
    code, out, err = _run(capsys, *argv, "--output", tmp_path / "meant.fits", "--format",
                          "fits")
    assert code == 0 and "--output" not in err, err
    assert (tmp_path / "meant.fits").read_bytes()[:9] == b"SIMPLE  ="
    code, out, err = _run(capsys, *argv, "--output", tmp_path / "sol.asdf", "--format", "asdf")
    assert code == 0 and "--output" not in err, err
    assert ColorWavelengthSolution.read(tmp_path / "sol.asdf").n_pixels == 1000


@pytest.mark.parametrize("output, extra, needle", [
    ("x.fits", ["--format", "asdf"], "--output {tmp}/x.fits: --format asdf but the suffix "
     ".fits names the FITS export; name the file x.asdf, or give --format fits"),
    ("x.asdf", ["--format", "fits"], "--format fits but the suffix .asdf names the ASDF"),
    ("x.asdf.gz", [], "--output {tmp}/x.asdf.gz: a compressed solution is not written"),
    (None, ["--format", "fits"], "--format fits is the format of --output; give --output"),
])
def test_calibrate_refuses_an_output_format_before_the_fit(tmp_path, small_frame, capsys,
                                                           monkeypatch, output, extra, needle):
    import specutils_colorcal.cli.calibrate as cli_calibrate

    frame = write_bayer_frame(small_frame.ccd, tmp_path / "night1.fits")
    monkeypatch.setattr(cli_calibrate, "calibrator_from_args",
                        lambda *a: pytest.fail("the fit ran before the output was checked"))
    argv = ["calibrate", frame, "--sensor", "kai11002-like", "--reference", "4700,7000",
            *extra] + ([] if output is None else ["--output", tmp_path / output])
    code, _, err = _run(capsys, *argv)
    assert code == 2 and needle.format(tmp=tmp_path) in err, err
    assert os.listdir(tmp_path) == ["night1.fits"]
