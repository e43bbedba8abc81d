"""Hostile and odd inputs: implausible values, silent acceptances, raw messages, outputs on
error paths, ``apply``'s header and uncertainty."""

import subprocess
import sys
from pathlib import Path

import asdf
import numpy as np
import pytest
from astropy.io import fits
from astropy.table import Table

from specutils_colorcal import ColorWavelengthSolution, SensorResponse
from specutils_colorcal.cli import main
from specutils_colorcal.exceptions import FrameError, SensorFileError, SolutionFileError
from specutils_colorcal.frames.io import read_bayer_frame, write_bayer_frame

REFERENCE = "4700,7000"
_CAL = ["--sensor", "kai11002-like", "--reference", REFERENCE]
ROOT = Path(__file__).resolve().parents[1]


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def frame_path(tmp_path, small_frame):
    return write_bayer_frame(small_frame.ccd, tmp_path / "frame.fits")


@pytest.fixture
def solution_path(tmp_path, small_frame):
    from astropy.modeling import models

    model = models.Chebyshev1D(3, c0=5850.0, c1=1150.0, domain=[0, 999])
    path = tmp_path / "sol.asdf"
    ColorWavelengthSolution(model, 1e-6 * np.eye(4), n_pixels=1000).write(path)
    return path


def _edit_tree(path, **changes):
    with asdf.open(path, lazy_load=False, memmap=False) as af:
        tree = dict(af.tree)
        tree.pop("digest")  # edited as another writer would: no digest to check
        tree.update(changes)
        out = Path(str(path).replace(".asdf", "-edited.asdf"))
        asdf.AsdfFile(tree).write_to(out)
    return out


# ---------------------------------------------------------------------- 11: ranges
@pytest.mark.parametrize("key, value", [("GAIN", 1e300), ("RDNOISE", 1e200),
                                        ("EXPTIME", 1e30)])
def test_implausible_detector_values_are_refused(tmp_path, small_frame, key, value):
    ccd = small_frame.ccd.copy()
    ccd.meta[key] = value
    path = write_bayer_frame(ccd, tmp_path / "f.fits")
    with pytest.raises(FrameError, match=f"keyword {key} = .* is implausibly large"):
        read_bayer_frame(path)


@pytest.mark.parametrize("argv, needle", [
    (["calibrate", "{frame}", *_CAL, "--degree", "99999999999"], "--degree 99999999999"),
    (["calibrate", "{frame}", *_CAL, "--degree", "5000"], "1 .. 20"),
    (["batch", "{frame}", *_CAL, "--output-dir", "{tmp}/b", "--n-workers", "100000"],
     "usable cores"),
    (["rv", "{frame}", *_CAL, "--template", "{frame}", "--n-workers", "100000"],
     "usable cores"),
    (["characterize", "--arc", "{frame}", "--lines", "neon", "--output", "{tmp}/s.ecsv",
      "--degree", "5000"], "--degree 5000"),
    (["sensors", "predict", "kai11002-like", "--reference", REFERENCE, "--pixels", "3000000000"],
     "--pixels 3000000000"),
    (["calibrate", "{frame}", *_CAL, "--rejection-threshold", "nan"], "--rejection-threshold"),
    (["calibrate", "{frame}", "--sensor", "kai11002-like", "--reference", "nan,7000"],
     "--reference"),
])
def test_out_of_range_options_are_refused_at_once(argv, needle, tmp_path, frame_path, capsys):
    names = {"frame": str(frame_path), "tmp": str(tmp_path)}
    listing = sorted(p.name for p in tmp_path.iterdir())
    code, _, err = _run(capsys, *[a.format(**names) for a in argv])
    assert code == 2 and err.count("\n") == 1 and needle in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == listing


@pytest.mark.parametrize("n_pixels, needle", [(3_000_000_000, "outside 2 .. 1048576"),
                                              (1000.5, "not an integer"),
                                              ("1000", "not an integer")])
def test_a_solution_with_a_bad_n_pixels_is_refused(solution_path, n_pixels, needle):
    bad = _edit_tree(solution_path, n_pixels=n_pixels)
    with pytest.raises(SolutionFileError, match=needle):
        ColorWavelengthSolution.read(bad)


# ---------------------------------------------------------------------- 12: silent acceptances
def test_a_covariance_that_is_not_positive_definite_is_refused(solution_path):
    cov = -1e-6 * np.eye(4)
    with pytest.raises(SolutionFileError, match="not positive semi-definite"):
        ColorWavelengthSolution.read(_edit_tree(solution_path, covariance=cov))
    cov = 1e-6 * np.eye(4)
    cov[0, 1] = 5e-7
    with pytest.raises(SolutionFileError, match="not symmetric"):
        ColorWavelengthSolution.read(_edit_tree(solution_path, covariance=cov))
    cov = np.full((4, 4), np.nan)
    with pytest.raises(SolutionFileError, match="finite square"):
        ColorWavelengthSolution.read(_edit_tree(solution_path, covariance=cov))


def test_a_block_in_another_file_is_refused(solution_path, tmp_path):
    text = solution_path.read_bytes()
    yaml_end = text.index(b"\xd3BLK")
    head = text[:yaml_end].decode()
    digest = head.index("\ndigest: sha256:")  # another writer's file: no digest
    head = head[:digest] + head[head.index("\n", digest + 1):]
    start = head.index("covariance: !core/ndarray-1.1.0")
    line = head.index("source:", start)
    eol = head.index("\n", line)
    edited = head[:line] + "source: ext.asdf" + head[eol:]
    (tmp_path / "ext.asdf").write_bytes(text)
    bad = tmp_path / "external.asdf"
    bad.write_bytes(edited.encode() + text[yaml_end:])
    with pytest.raises(SolutionFileError, match="refers to data in another file .*ext.asdf"):
        ColorWavelengthSolution.read(bad)


def _sensor_file(path, extra="", r="0.1", g="0.2", b="0.3", err=None):
    cols = ["wavelength R G B" + (" R_err" if err is not None else "")]
    rows = [f"{w} {r} {g} {b}" + (f" {err}" if err is not None else "")
            for w in range(4000, 8000, 100)]
    header = ("# %ECSV 1.0\n# ---\n# datatype:\n"
              "# - {name: wavelength, unit: Angstrom, datatype: float64}\n"
              "# - {name: R, datatype: float64}\n# - {name: G, datatype: float64}\n"
              "# - {name: B, datatype: float64}\n"
              + ("# - {name: R_err, datatype: float64}\n" if err is not None else ""))
    path.write_text(header + "\n".join(cols + rows) + "\n")
    return path


@pytest.mark.parametrize("kwargs, needle", [
    ({"r": "0.0"}, "column 'R' is zero at every wavelength"),
    ({"err": "-0.01"}, "R_err is -0.01 at"),
    ({"err": "nan"}, "R_err is nan at"),
])
def test_sensor_files_that_were_accepted_silently(tmp_path, kwargs, needle):
    with pytest.raises(SensorFileError, match=needle):
        SensorResponse.read(_sensor_file(tmp_path / "s.ecsv", **kwargs))


def test_frame_extensions_of_another_shape_or_kind_are_refused(tmp_path, small_frame):
    data = np.asarray(small_frame.ccd.data)
    header = fits.Header({"BAYERPAT": "RGGB", "GAIN": 1.0, "BUNIT": "adu"})
    wrong_mask = tmp_path / "mask.fits"
    fits.HDUList([fits.PrimaryHDU(data, header),
                  fits.ImageHDU(np.zeros((4, 4), np.uint8), name="MASK")]).writeto(wrong_mask)
    with pytest.raises(FrameError, match=r"MASK extension has shape \(4, 4\)"):
        read_bayer_frame(wrong_mask)
    for utype, values, needle in (("conf", 1.0, "UTYPE = 'conf' is not an uncertainty"),
                                  ("StdDevUncertainty", -1.0, "negative values")):
        path = tmp_path / f"unc-{utype}.fits"
        unc = fits.ImageHDU(np.full(data.shape, values), name="UNCERT")
        unc.header["UTYPE"] = utype
        fits.HDUList([fits.PrimaryHDU(data, header), unc]).writeto(path)
        with pytest.raises(FrameError, match=needle):
            read_bayer_frame(path)


def test_paper_method_with_a_flux_model_is_refused(frame_path, capsys):
    code, _, err = _run(capsys, "calibrate", frame_path, *_CAL, "--method", "paper",
                        "--flux", "smooth")
    assert code == 2 and "--flux smooth applies to the forward model only" in err


# ---------------------------------------------------------------------- 13: messages
def test_negative_signal_names_the_likely_causes(tmp_path, small_frame, capsys):
    ccd = small_frame.ccd.copy()
    ccd.data = -np.asarray(ccd.data)
    path = write_bayer_frame(ccd, tmp_path / "neg.fits")
    code, _, err = _run(capsys, "calibrate", path, *_CAL, "--rows", "0:32")
    assert code == 2 and "no positive signal along the trace" in err
    assert "--dispersion-axis" in err and "median SNR per position -" in err


@pytest.mark.parametrize("make, needle", [
    (lambda p: fits.PrimaryHDU(np.ones(1000), fits.Header({"BUNIT": "bananas"})).writeto(p),
     "BUNIT 'bananas' is not a unit astropy knows"),
    (lambda p: Table({"flux": np.array(["a"] * 1000)}).write(p, format="fits"),
     "not numbers"),
    (lambda p: (fits.PrimaryHDU(np.ones(1000)).writeto(p),
                p.write_bytes(p.read_bytes()[:4000])),
     "truncated"),
])
def test_apply_names_a_bad_spectrum(tmp_path, solution_path, make, needle, capsys):
    spectrum = tmp_path / "spec.fits"
    make(spectrum)
    code, _, err = _run(capsys, "apply", solution_path, spectrum, "--output",
                        tmp_path / "o.fits")
    last = err.strip().splitlines()[-1]
    assert code == 2 and last.startswith("colorcal: error:") and needle in last, err
    assert not (tmp_path / "o.fits").exists()


def test_cli_warnings_are_one_colorcal_line(tmp_path, small_frame):
    ccd = small_frame.ccd.copy()
    del ccd.meta["GAIN"]
    path = write_bayer_frame(ccd, tmp_path / "nogain.fits")
    result = subprocess.run([sys.executable, "-m", "specutils_colorcal.cli",
                             "calibrate", str(path), *_CAL, "--rows", "0:32"],
                            capture_output=True, text=True, timeout=300,
                            env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    lines = [ln for ln in result.stderr.splitlines() if "GAIN" in ln]
    assert lines and all(ln.startswith("colorcal: warning: ") for ln in lines), result.stderr
    assert "WARNING: ColorCalWarning" not in result.stderr


@pytest.mark.parametrize("argv, needle", [
    (["calibrate", "{frame}", *_CAL, "--output", ""], "--output '': give a file name"),
    (["calibrate", "{frame}", *_CAL, "--output", "{frame}/x.asdf"], "is a file, not a dir"),
    (["batch", "{frame}", *_CAL, "--output-dir", "{frame}", "--serial"], "is a file, not a"),
    (["demo", "--seed", "-1", "--output-dir", "{tmp}/d"], "--seed: -1"),
])
def test_misleading_messages_are_now_plain(argv, needle, tmp_path, frame_path, capsys):
    names = {"frame": str(frame_path), "tmp": str(tmp_path)}
    code, _, err = _run(capsys, *[a.format(**names) for a in argv])
    assert code == 2 and needle in err, err


# ---------------------------------------------------------------------- 14: nothing written
@pytest.mark.parametrize("argv", [
    ["batch", "{frame}", *_CAL, "--output-dir", "{tmp}/new", "--scheduler", "bogus"],
    ["demo", "--seed", "-1", "--output-dir", "{tmp}/new"],
    ["simulate", "--runs", "2", "--bits", "0", "--plots", "{tmp}/new"],
])
def test_nothing_is_created_on_an_error_path(argv, tmp_path, frame_path, capsys):
    names = {"frame": str(frame_path), "tmp": str(tmp_path)}
    code, _, err = _run(capsys, *[a.format(**names) for a in argv])
    assert code == 2, err
    assert not (tmp_path / "new").exists()


# ---------------------------------------------------------------------- 15: apply
def test_apply_drops_a_stale_wcs_keeps_the_uncertainty_and_warns(tmp_path, solution_path,
                                                                 capsys):
    header = fits.Header({"CRVAL1": 4000.0, "CDELT1": 1.0, "CTYPE1": "WAVE", "CRPIX1": 1.0,
                          "BUNIT": "adu", "OBJECT": "lamp"})
    spectrum = tmp_path / "spec.fits"
    fits.HDUList([fits.PrimaryHDU(np.full(1000, 100.0), header),
                  fits.ImageHDU(np.full(1000, 2.5), name="UNCERT")]).writeto(spectrum)
    out = tmp_path / "out.fits"
    code, _, err = _run(capsys, "apply", solution_path, spectrum, "--output", out)
    assert code == 0, err
    assert "colorcal: warning:" in err and "has a wavelength axis already (CTYPE1)" in err
    with fits.open(out) as hdul:
        for hdu in hdul:
            assert not {"CRVAL1", "CDELT1", "CTYPE1"} & set(hdu.header), hdu.header
        table = Table.read(hdul[1])
    assert "uncertainty" in table.colnames
    assert np.allclose(np.asarray(table["uncertainty"]), 2.5)
    wl = np.asarray(table["wavelength"])
    sol = ColorWavelengthSolution.read(solution_path)
    assert np.allclose(wl, sol.wavelength().value, rtol=0, atol=1e-6)


def test_apply_table_uncertainty_column_survives(tmp_path, solution_path, capsys):
    spectrum = tmp_path / "spec.fits"
    Table({"flux": np.full(1000, 10.0), "uncertainty": np.full(1000, 0.5)}).write(
        spectrum, format="fits")
    out = tmp_path / "out.fits"
    code, _, err = _run(capsys, "apply", solution_path, spectrum, "--output", out)
    assert code == 0, err and "warning" not in err
    assert np.allclose(np.asarray(Table.read(out)["uncertainty"]), 0.5)


def test_drift_reads_utc_offsets_and_names_a_bad_date(tmp_path, capsys):
    from specutils_colorcal.batch import drift_series

    t = Table({"file": ["a", "b", "c"], "status": ["ok"] * 3,
               "date_obs": ["2026-01-01T00:00:00", "2026-01-01T03:00:00+02:00",
                            "2026-01-01T02:00:00Z"],
               "zero_point": [0.0, 1.0, 2.0], "rv_precision": [1.0, 1.0, 1.0]})
    assert np.allclose(drift_series(t)["hours"].value, [0.0, 1.0, 2.0])
    t["date_obs"] = np.array(["2026-01-01T00:00:00", "yesterday", "2026-01-01T02:00:00"])
    with pytest.raises(ValueError, match="date_obs of b in the summary: 'yesterday' is not "
                       "an ISO date"):
        drift_series(t)
    path = tmp_path / "summary.ecsv"
    t.write(path, format="ascii.ecsv")
    code, _, err = _run(capsys, "drift", path)
    assert code == 2 and "'yesterday' is not an ISO date" in err and "internal" not in err


# ---------------------------------------------------------------------- 19: search range
def test_a_sensor_tabulated_over_just_the_reference_is_usable(
        kai_sensor, small_frame, small_truth):
    import astropy.units as u

    from specutils_colorcal import ColorFractionCalibrator
    from specutils_colorcal.exceptions import ColorCalWarning

    lam = kai_sensor.wavelength.to_value(u.AA)
    keep = (lam >= 4690.0) & (lam <= 7010.0)  # the truth is within 1 Angstrom of the ends
    grid = np.concatenate([[4690.0], lam[keep], [7010.0]])
    grid = np.unique(grid)
    narrow = SensorResponse(grid * u.AA, {c: kai_sensor.qe(grid * u.AA, c)
                                          for c in kai_sensor.colors}, name="narrow")
    calibrator = ColorFractionCalibrator(narrow, [4700, 7000] * u.AA)
    with pytest.warns(ColorCalWarning, match="the search is clipped to the table"):
        solution = calibrator.fit(small_frame.ccd)
    err = solution.wavelength() - small_truth
    assert np.sqrt(np.mean(err.to_value(u.AA) ** 2)) < 0.2


# ---------------------------------------------------------------------- 23: batch start-up
def test_a_small_batch_runs_in_this_process_and_says_so(tmp_path, frame_path, capsys,
                                                        monkeypatch):
    import specutils_colorcal.batch.run as run

    def no_cluster(*args, **kwargs):  # pragma: no cover - the failure this test catches
        raise AssertionError("a cluster was started for one frame")

    monkeypatch.setattr(run, "Cluster", no_cluster)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    code, _, err = _run(capsys, "batch", frame_path, *_CAL, "--output-dir", tmp_path / "b",
                        "--rows", "0:32")
    assert code == 0, err
    assert "colorcal: 1 frames: calibrating them in this process" in err
    assert "--n-workers N to start one" in err


def test_the_batch_says_which_cluster_it_starts(tmp_path, frame_path, capsys, monkeypatch):
    import specutils_colorcal.batch.run as run

    class Started(BaseException):  # not caught by main, like an interrupt
        pass

    def fake_cluster(*args, **kwargs):
        raise Started("stop here")

    monkeypatch.setattr(run, "Cluster", fake_cluster)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    with pytest.raises(Started):
        main(["batch", str(frame_path), *_CAL, "--output-dir", str(tmp_path / "b"),
              "--n-workers", "2"])
    assert "starting a local Dask cluster of 2 worker processes" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()  # nothing left behind


# ---------------------------------------------------------------------- 10: file names
def test_a_non_ascii_file_name_is_calibrated(tmp_path, small_frame, capsys):
    path = write_bayer_frame(small_frame.ccd, tmp_path / "lämp é.fits")
    assert read_bayer_frame(path).meta["FILENAME"] == "l\\xe4mp \\xe9.fits"
    code, _, err = _run(capsys, "calibrate", path, *_CAL, "--rows", "0:32", "--output",
                        tmp_path / "sol.asdf")
    assert code == 0, err
    assert ColorWavelengthSolution.read(tmp_path / "sol.asdf").meta["input"] == str(path)


# ---------------------------------------------------------------------- 17: huge headers
def test_a_table_with_a_huge_header_is_refused_without_parsing_it(tmp_path, capsys):
    from specutils_colorcal.batch import read_summary

    path = _sensor_file(tmp_path / "s.ecsv")
    text = path.read_text()
    padding = "# " + "x" * 1000 + "\n"
    huge = tmp_path / "huge.ecsv"
    huge.write_text(padding * 5000 + text)  # a 5 MB header
    with pytest.raises(SensorFileError, match="header is larger than 4 MiB"):
        SensorResponse.read(huge)
    with pytest.raises(ValueError, match="header is larger than 4 MiB"):
        read_summary(huge)
    code, _, err = _run(capsys, "calibrate", huge, "--sensor", huge, "--reference", REFERENCE)
    assert code == 2 and err.count("\n") == 1


def test_extra_hdus_are_not_loaded(tmp_path, small_frame, monkeypatch):
    from astropy.io.fits.hdu.image import ImageHDU

    data = np.asarray(small_frame.ccd.data)
    header = fits.Header({"BAYERPAT": "RGGB", "GAIN": 1.0, "BUNIT": "adu"})
    extra = [fits.ImageHDU(np.ones((200, 200)), name=f"X{i}") for i in range(50)]
    path = tmp_path / "many.fits"
    fits.HDUList([fits.PrimaryHDU(data, header), *extra]).writeto(path)
    loaded = []
    original = ImageHDU.data.fget

    def spy(self):
        loaded.append(self.name)
        return original(self)

    monkeypatch.setattr(ImageHDU, "data", property(spy))
    frame = read_bayer_frame(path)
    assert frame.shape == data.shape
    assert not [n for n in loaded if n.startswith("X")]  # only MASK/UNCERT are looked up
