"""The colorcal command line, called as main(argv) like a user would."""

import json

import numpy as np
import pytest
from astropy.io import fits

from specutils_colorcal.cli import main
from specutils_colorcal.frames.io import write_bayer_frame
from specutils_colorcal.solution import ColorWavelengthSolution


@pytest.fixture
def frame_file(tmp_path, small_frame):
    path = tmp_path / "frame.fits"
    write_bayer_frame(small_frame.ccd, path)
    return path


def run(capsys, *argv):
    try:
        status = main(list(argv))
    except SystemExit as exc:  # argparse's usage errors, and values checked where they enter
        status = exc.code
    out, err = capsys.readouterr()
    return status, out, err


def test_demo_writes_solution_and_plot(tmp_path, capsys):
    status, out, err = run(capsys, "demo", "--output-dir", str(tmp_path / "d"), "--json")
    assert status == 0, err
    summary = json.loads(out)
    sol = ColorWavelengthSolution.read(summary["output"])
    assert sol.n_pixels == 4008
    assert (tmp_path / "d" / "qa.png").stat().st_size > 10000
    # the actual error is consistent with the solution's own precision
    assert abs(summary["zero_point_error_m_s"]) < 5 * summary["rv_precision_m_s"]
    assert summary["rms_error_angstrom"] < 1.5 * summary["rms_predicted_angstrom"]
    status, out, err = run(capsys, "demo", "--output-dir", str(tmp_path / "d"))
    assert status == 2 and "exists" in err and "--overwrite" in err
    assert err.count("\n") == 1


def test_simulate_json_keys_and_paper_ratio(capsys):
    status, out, err = run(capsys, "simulate", "--runs", "100", "--seed", "1", "--json")
    assert status == 0, err
    summary = json.loads(out)
    for key in ("runs", "rv_error_std_m_s", "rv_error_mean_m_s", "rv_error_predicted_m_s",
                "rv_crlb_m_s", "elapsed_s"):
        assert key in summary
    assert summary["runs"] == 100
    assert 0.7 < summary["rv_error_std_m_s"] / summary["rv_error_predicted_m_s"] < 1.1
    assert 500 < summary["rv_error_std_m_s"] < 3000


def test_simulate_table(capsys):
    status, out, _ = run(capsys, "simulate", "--runs", "20", "--seed", "2")
    assert status == 0
    assert "Eq. 14 prediction" in out and "Cramér-Rao bound" in out


def test_simulate_plots(tmp_path, capsys):
    status, out, err = run(capsys, "simulate", "--runs", "20", "--seed", "3", "--plots",
                           str(tmp_path), "--json")
    assert status == 0, err
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    assert len(names) == 5 and names[0].startswith("fig3")


def test_simulate_plots_shows_progress_per_figure(tmp_path, capsys, monkeypatch):
    """simulate --plots DIR creates DIR and steps a progress bar once per figure drawn
    (the bar of the package's convention: tqdm on stderr, off for pipes and --json)."""
    import specutils_colorcal.cli.simulate as simulate

    bars = []

    class Bar:
        def __init__(self, total, desc, *, quiet=False):
            self.total, self.desc, self.quiet = total, desc, quiet
            self.steps, self.closed = [], False
            bars.append(self)

        def update_to(self, done):
            self.steps.append(done)

        def close(self):
            self.closed = True

    monkeypatch.setattr(simulate, "progress_bar", Bar)
    plots = tmp_path / "new" / "plots"
    status, out, err = run(capsys, "simulate", "--runs", "5", "--seed", "3", "--plots",
                           str(plots))
    assert status == 0, err
    figures = [b for b in bars if b.desc == "figures"]
    assert len(figures) == 1 and not figures[0].quiet
    assert figures[0].total == 5 and figures[0].steps == [1, 2, 3, 4, 5]
    assert figures[0].closed
    assert len(list(plots.glob("fig*.png"))) == 5
    bars.clear()
    status, out, err = run(capsys, "simulate", "--runs", "5", "--seed", "3", "--plots",
                           str(plots), "--overwrite", "--json")
    assert status == 0, err
    assert [b.quiet for b in bars if b.desc == "figures"] == [True]


def test_calibrate_writes_solution(tmp_path, frame_file, small_truth, capsys):
    out_path = tmp_path / "sol.asdf"
    plot = tmp_path / "qa.png"
    status, out, err = run(capsys, "calibrate", str(frame_file), "--sensor", "kai11002-like",
                           "--reference", "4700,7000", "--output", str(out_path),
                           "--plot", str(plot), "--json")
    assert status == 0, err
    summary = json.loads(out)
    assert set(summary) >= {"output", "rv_precision_m_s", "zero_point_m_s", "method"}
    sol = ColorWavelengthSolution.read(out_path)
    err_max = np.max(np.abs((sol.wavelength() - small_truth).value)
                     / sol.wavelength_uncertainty().value)
    assert err_max < 5
    assert plot.stat().st_size > 10000


def test_calibrate_paper_method_and_rows(tmp_path, frame_file, capsys):
    status, out, err = run(capsys, "calibrate", str(frame_file), "--sensor", "kai11002-like",
                           "--reference", "4700,7000", "--rows", "4:28", "--method", "paper",
                           "--json")
    assert status == 0, err
    assert json.loads(out)["method"] == "paper"


@pytest.mark.parametrize("argv, needle", [
    (["calibrate", "missing.fits", "--sensor", "kai11002-like", "--reference", "4700,7000"],
     "missing.fits"),
    (["calibrate", "FRAME", "--sensor", "kai11002-like", "--reference", "4700"],
     "--reference"),
    (["calibrate", "FRAME", "--sensor", "nosuch", "--reference", "4700,7000"], "nosuch"),
    (["calibrate", "FRAME", "--sensor", "kai11002-like", "--reference", "9000,12000"],
     "covers"),
    (["calibrate", "FRAME", "--sensor", "kai11002-like", "--reference", "4700,7000",
      "--rows", "a:b"], "--rows"),
    (["simulate", "--runs", "0"], "runs"),
    (["simulate", "--lamp-temperature", "hot"], "--lamp-temperature"),
    ([], "subcommand"),
])
def test_bad_input_is_one_line_exit_2(argv, needle, frame_file, capsys):
    argv = [str(frame_file) if a == "FRAME" else a for a in argv]
    status, out, err = run(capsys, *argv)
    assert status == 2
    last = err.strip().splitlines()[-1]
    assert last.startswith("colorcal: error:") and needle in last
    assert "Traceback" not in err


def test_no_output_written_when_calibration_fails(tmp_path, capsys, small_frame):
    dark = small_frame.ccd.copy()
    dark.data = np.zeros(dark.shape)
    path = tmp_path / "dark.fits"
    write_bayer_frame(dark, path)
    out_path = tmp_path / "sol.asdf"
    status, _, err = run(capsys, "calibrate", str(path), "--sensor", "kai11002-like",
                         "--reference", "4700,7000", "--output", str(out_path))
    assert status == 2 and "too faint" in err
    assert not out_path.exists()
    assert list(tmp_path.iterdir()) == [path]


def test_existing_output_not_overwritten(tmp_path, frame_file, capsys):
    out_path = tmp_path / "sol.asdf"
    out_path.write_text("keep me")
    status, _, err = run(capsys, "calibrate", str(frame_file), "--sensor", "kai11002-like",
                         "--reference", "4700,7000", "--output", str(out_path))
    assert status == 2 and "--overwrite" in err
    assert out_path.read_text() == "keep me"


def test_debug_shows_traceback(capsys):
    status, _, err = run(capsys, "--debug", "calibrate", "missing.fits", "--sensor",
                         "kai11002-like", "--reference", "4700,7000")
    assert status == 2 and "Traceback" in err


def test_apply_attaches_solution_to_a_spectrum(tmp_path, frame_file, capsys):
    sol_path = tmp_path / "sol.asdf"
    assert main(["calibrate", str(frame_file), "--sensor", "kai11002-like", "--reference",
                 "4700,7000", "--output", str(sol_path)]) == 0
    spec = tmp_path / "spec.fits"
    flux = np.linspace(1, 2, 1000)
    fits.PrimaryHDU(flux, header=fits.Header({"BUNIT": "adu"})).writeto(spec)
    before = spec.read_bytes()
    out = tmp_path / "out.fits"
    capsys.readouterr()
    status, text, err = run(capsys, "apply", str(sol_path), str(spec), "--output", str(out))
    assert status == 0, err
    assert spec.read_bytes() == before
    table = fits.getdata(out, 1)
    sol = ColorWavelengthSolution.read(sol_path)
    names = [n.lower() for n in table.columns.names]
    wave = np.asarray(table.field(names.index("wavelength")), dtype=float)
    np.testing.assert_allclose(wave, sol.wavelength().value, atol=1e-6)
    np.testing.assert_allclose(np.asarray(table.field(names.index("flux"))), flux)
    status, _, err = run(capsys, "apply", str(sol_path), str(frame_file), "--output",
                         str(tmp_path / "x.fits"))
    assert status == 2 and "no 1-D spectrum" in err


def test_version(capsys):
    status, out, _ = run(capsys, "--version")
    assert status == 0 and out.startswith("colorcal ")
