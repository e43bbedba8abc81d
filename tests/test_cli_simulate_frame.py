"""``colorcal simulate-frame``: frames for every command, without Python."""

import json

import astropy.units as u
import numpy as np
import pytest
from astropy.table import QTable

from specutils_colorcal import ColorWavelengthSolution
from specutils_colorcal.cli import main


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_lamp_frame_calibrates_to_its_truth(tmp_path, capsys):
    code, out, err = _run(capsys, "simulate-frame", "--kind", "lamp", "--output",
                          tmp_path / "lamp.fits", "--distorted", "--pixels", "800",
                          "--rows", "0:32", "--json")
    assert code == 0, err
    outputs = json.loads(out)["outputs"]
    assert set(outputs) == {"frame", "truth"}
    code, _, err = _run(capsys, "calibrate", outputs["frame"], "--sensor", "kai11002-like",
                        "--reference", "4700,7000", "--output", tmp_path / "s.asdf")
    assert code == 0, err
    truth = QTable.read(outputs["truth"], format="ascii.ecsv")["wavelength"]
    lam = ColorWavelengthSolution.read(tmp_path / "s.asdf").wavelength()
    rms = np.sqrt(np.mean((lam - truth).to_value(u.AA) ** 2))
    assert rms < 0.3  # the distortion is up to 1 Angstrom: a solution, not the reference
    assert np.max(np.abs(truth.to_value(u.AA) - np.linspace(4700, 7000, 800))) > 0.05


def test_filter_frames_calibrate_in_sequential_mode(tmp_path, capsys):
    code, out, err = _run(capsys, "simulate-frame", "--kind", "filters", "--output",
                          tmp_path / "seq.fits", "--pixels", "600", "--rows", "0:16", "--json")
    assert code == 0, err
    outputs = json.loads(out)["outputs"]
    frames = [v for k, v in outputs.items() if k.startswith("frame ")]
    assert len(frames) == 4
    code, out, err = _run(capsys, "calibrate", *frames, "--filters", outputs["filters"],
                          "--reference", "4700,7000", "--json")
    assert code == 0, err
    assert json.loads(out)["mode"] == "sequential"


def test_arc_frame_characterizes_a_sensor(tmp_path, capsys):
    code, _, err = _run(capsys, "simulate-frame", "--kind", "arc", "--output",
                        tmp_path / "arc.fits", "--pixels", "1000")
    assert code == 0, err
    code, out, err = _run(capsys, "characterize", "--arc", tmp_path / "arc.fits", "--lines",
                          "neon", "--reference", "4700,7000", "--output",
                          tmp_path / "s.ecsv", "--json")
    assert code == 0, err
    assert json.loads(out)["arc"]["rms_angstrom"] < 0.05


@pytest.mark.parametrize("argv, needle", [
    (["--kind", "lamp", "--output", "{tmp}/x.png"], "give a FITS file name"),
    (["--kind", "lamp", "--output", "{tmp}/x.fits", "--pixels", "10"], "--pixels 10"),
    (["--kind", "lamp", "--output", "{tmp}/x.fits", "--seed", "-1"], "argument --seed: -1"),
    (["--kind", "lamp", "--output", "{tmp}/x.fits", "--lamp-temperature", "1e9K"],
     "lamp temperature"),
    (["--kind", "spark", "--output", "{tmp}/x.fits"], "invalid choice"),
])
def test_bad_options_write_nothing(argv, needle, tmp_path, capsys):
    try:
        code, _, err = _run(capsys, "simulate-frame", *[a.format(tmp=tmp_path) for a in argv])
    except SystemExit as exc:
        code, err = exc.code, capsys.readouterr().err
    assert code == 2 and needle in err, err
    assert list(tmp_path.iterdir()) == []


def test_every_option_of_every_subcommand_has_help():
    import argparse

    from specutils_colorcal.cli import build_parser

    missing = []

    def walk(parser, name):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub_name, sub in action.choices.items():
                    walk(sub, f"{name} {sub_name}")
            elif not action.help and not isinstance(action, argparse._HelpAction):
                missing.append(f"{name} {action.option_strings or action.dest}")

    walk(build_parser(), "colorcal")
    assert missing == []


def test_an_arc_solution_without_a_reference_that_does_not_fit_is_refused(tmp_path, capsys):
    # 1000 pixels over 4700-7000 Angstrom (noise of seed 2): without --reference the global
    # search settles on a wrong dispersion that fits a few lines badly; it must not become
    # a sensor.
    code, _, err = _run(capsys, "simulate-frame", "--kind", "arc", "--output",
                        tmp_path / "arc.fits", "--seed", "2")
    assert code == 0, err
    code, _, err = _run(capsys, "characterize", "--arc", tmp_path / "arc.fits", "--lines",
                        "neon", "--output", tmp_path / "s.ecsv")
    assert code == 2, err
    assert "the arc solution is not trustworthy: RMS" in err and "--reference L0,L1" in err
    assert not (tmp_path / "s.ecsv").exists()


def test_an_arc_frame_given_to_calibrate_is_named_as_such(tmp_path, capsys):
    code, _, err = _run(capsys, "simulate-frame", "--kind", "arc", "--output",
                        tmp_path / "arc.fits")
    assert code == 0, err
    code, _, err = _run(capsys, "calibrate", tmp_path / "arc.fits", "--sensor",
                        "kai11002-like", "--reference", "4700,7000")
    assert code == 2
    assert "looks like an emission-line (arc) exposure" in err
    assert "characterize --arc" in err and "expose longer" not in err


def test_calibrate_follows_a_trace_given_on_the_command_line(tmp_path, capsys):
    code, _, err = _run(capsys, "simulate-frame", "--kind", "lamp", "--output",
                        tmp_path / "f.fits", "--rows", "0:256", "--pixels", "800")
    assert code == 0, err
    code, out, err = _run(capsys, "calibrate", tmp_path / "f.fits", "--sensor",
                          "kai11002-like", "--reference", "4700,7000", "--trace", "127.5",
                          "--trace-width", "40", "--json")
    assert code == 0, err
    assert json.loads(out)["reduced_chi2"] < 1.5
    for extra, needle in ((["--trace", "x"], "--trace 'x'"),
                          (["--trace", "10", "--rows", "0:20"], "not both"),
                          (["--trace-width", "9"], "--trace-width needs --trace")):
        code, _, err = _run(capsys, "calibrate", tmp_path / "f.fits", "--sensor",
                            "kai11002-like", "--reference", "4700,7000", *extra)
        assert code == 2 and needle in err, err


def test_the_qa_figure_has_a_wavelength_axis_the_truth_and_a_plain_title():
    import numpy as np
    from astropy.modeling import models

    from specutils_colorcal.solution.qa_plot import plot_solution_qa

    sol = ColorWavelengthSolution(models.Polynomial1D(1, c0=4700.0, c1=0.5),
                                  np.diag([1e-4, 1e-9]), n_pixels=100,
                                  reference_model=models.Polynomial1D(1, c0=4700.0, c1=0.5))
    truth = (4700.0 + 0.5 * np.arange(100) + 0.01) * u.AA
    fig = plot_solution_qa(sol, truth=truth)
    top = fig.axes[0].child_axes[0]
    assert "wavelength" in top.get_xlabel()
    bottom = fig.axes[3]
    assert "truth − reference" in [t.get_text() for t in bottom.get_legend().get_texts()]
    assert bottom.get_title().startswith("fitted solution minus the reference")


def test_the_qa_figure_names_the_colour_samples_plainly(kai_sensor, small_frame):
    from specutils_colorcal import ColorFractionCalibrator

    calibrator = ColorFractionCalibrator(kai_sensor, [4700, 7000] * u.AA)
    sol = calibrator.fit(small_frame.ccd, rows=slice(0, 32))
    texts = [t.get_text() for t in sol.plot().axes[0].get_legend().get_texts()]
    assert "red / (red + green) observed" in texts
    assert "green / (green + blue) model" in texts
    assert not [t for t in texts if "/G" in t or "G1" in t]


def test_batch_follows_a_trace_given_on_the_command_line(tmp_path, capsys):
    """``batch`` takes ``--trace``/``--trace-width`` as ``calibrate`` does (every
    calibrate option reaches it): the window in the solution is the one asked for."""
    code, _, err = _run(capsys, "simulate-frame", "--kind", "lamp", "--output",
                        tmp_path / "f.fits", "--rows", "0:256", "--pixels", "800")
    assert code == 0, err
    code, out, err = _run(capsys, "batch", tmp_path / "f.fits", "--sensor", "kai11002-like",
                          "--reference", "4700,7000", "--trace", "127.5", "--trace-width",
                          "40", "--serial", "--output-dir", tmp_path / "out")
    assert code == 0, err
    solution = ColorWavelengthSolution.read(tmp_path / "out" / "f.asdf")
    assert solution.meta["window"] == "trace ±20"  # given (not "trace found"), 40 rows
    code, _, err = _run(capsys, "batch", tmp_path / "f.fits", "--sensor", "kai11002-like",
                        "--reference", "4700,7000", "--trace", "10", "--rows", "0:20",
                        "--serial", "--output-dir", tmp_path / "out2")
    assert code == 2 and "not both" in err, err
    assert not (tmp_path / "out2").exists()


def test_one_outlier_fraction_does_not_squash_the_qa_figure(kai_sensor, small_frame):
    """A colour fraction of -15 among fractions near 0.5: the top panel keeps the
    curves' scale and marks the outlier at its lower edge."""
    import numpy as np

    from specutils_colorcal import ColorFractionCalibrator
    from specutils_colorcal.solution.qa_plot import plot_solution_qa

    calibrator = ColorFractionCalibrator(kai_sensor, [4700, 7000] * u.AA)
    sol = calibrator.fit(small_frame.ccd, rows=slice(0, 32))
    samples = sol.samples
    k = len(samples) // 2
    for name in ("fraction_observed", "fractions_observed"):
        if name in samples.colnames:
            samples[name][k] = -15.0
    bad = ColorWavelengthSolution(sol.model, sol.covariance, n_pixels=sol.n_pixels,
                                  samples=samples, reference_model=sol.reference_model)
    top = plot_solution_qa(bad).axes[0]
    lo, hi = top.get_ylim()
    fractions = np.asarray(sol.samples["fraction_observed"], dtype=float)
    assert lo > -1.0 and hi < 2.0  # not stretched to -15
    assert hi - lo < 3 * (np.nanmax(fractions) - np.nanmin(fractions))
    edge = [line for line in top.get_lines() if line.get_marker() == "v"]
    assert edge and np.allclose(edge[0].get_ydata(), lo)
    assert "outside the axis (at its edge)" in [t.get_text()
                                                for t in top.get_legend().get_texts()]
