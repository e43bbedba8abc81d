"""``colorcal characterize --position-pair``: the colour response's shift with the position
on the chip measured from arc + continuum pairs, written into the sensor file with its
covariance, and used by ``colorcal calibrate``."""

import json

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal import ColorWavelengthSolution, SensorResponse
from specutils_colorcal.cli import main
from specutils_colorcal.fit.zero_point import velocity_zero_point
from specutils_colorcal.frames.io import write_bayer_frame
from specutils_colorcal.lamps.linelists import line_list
from specutils_colorcal.sensor.position import PositionResponse
from specutils_colorcal.simulate import (linear_reference, simulate_arc_frame,
                                         simulate_bayer_frame)

N = 1200
EDGE = 5.0  # Å: the curves' shift at the chip's ends (0.5 nm, quadratic about the centre)
OFFSET = 150  # px: the pairs' and the science frame's move along the chip


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    """Three noise-free pairs (the spectrum at 0, +150 and -150 px) of a sensor whose
    curves shift with the position, and a science frame at +150 px (its columns inside
    the reference pair's wavelengths)."""
    d = tmp_path_factory.mktemp("position")
    truth = SensorResponse.builtin("kai11002-like").with_position(
        PositionResponse.quadratic(EDGE * u.AA, n_pixels=N))
    neon = line_list("neon")["wavelength"].quantity
    lam0 = linear_reference(N, 4500 * u.AA, 7200 * u.AA)
    step = 2700 / (N - 1) * u.AA
    pairs = []
    for k, lam in enumerate([lam0, lam0 - OFFSET * step, lam0 + OFFSET * step]):
        arc = simulate_arc_frame(truth, lam, lines=neon, psf_sigma=1.1, n_rows=16,
                                 noise=False).ccd
        cont = simulate_bayer_frame(truth, lam, n_rows=16, temperature=3200 * u.K,
                                    noise=False).ccd
        pairs.append((write_bayer_frame(arc, d / f"arc{k}.fits"),
                      write_bayer_frame(cont, d / f"cont{k}.fits")))
    lam_s = lam0 + OFFSET * step
    keep = int(np.searchsorted(lam_s.value, 7170.0)) // 2 * 2
    science = simulate_bayer_frame(truth, lam_s, n_rows=64, temperature=3200 * u.K,
                                   noise=False).ccd[:, :keep]
    return d, pairs, write_bayer_frame(science, d / "science.fits"), lam_s[:keep]


def _characterize(pairs, output, *extra):
    (arc, cont), others = pairs[0], pairs[1:]
    argv = ["characterize", "--arc", arc, "--continuum", cont, "--lines", "neon",
            "--lamp-temperature", "3200K", "--reference", "4500,7200", "--degree", "2",
            "--output", output, *extra]
    for a, c in others:
        argv += ["--position-pair", a, c]
    return [str(v) for v in argv]


def _bias(capsys, d, science, lam, sensor):
    out = d / (sensor.stem + ".asdf")
    code, _, err = _run(capsys, "calibrate", science, "--sensor", sensor, "--reference",
                        f"{lam[0].value},{lam[-1].value}", "--output", out, "--overwrite")
    assert code == 0, err
    solution = ColorWavelengthSolution.read(out)
    return float(velocity_zero_point(solution.wavelength(), lam) / solution.rv_precision)


def test_pairs_measure_the_term_and_calibrate_uses_it(frames, capsys):
    d, pairs, science, lam = frames
    code, out, err = _run(capsys, *_characterize(pairs[:1], d / "plain.ecsv"))
    assert code == 0, err
    code, out, err = _run(capsys, *_characterize(pairs, d / "pos.ecsv", "--json"))
    assert code == 0, err
    summary = json.loads(out)["position"]
    assert summary["pairs"] == 3 and summary["degree"] == 2
    np.testing.assert_allclose(summary["pair_offsets_pixel"], [0, OFFSET, -OFFSET], atol=0.1)
    np.testing.assert_allclose(summary["coefficients_angstrom"], [0.0, EDGE], atol=0.05)
    np.testing.assert_allclose(summary["edge_shift_angstrom"], [EDGE, EDGE], atol=0.05)
    assert all(0 < e < 1.0 for e in summary["coefficient_errors_angstrom"])
    sensor = SensorResponse.read(d / "pos.ecsv")
    term = sensor.position
    assert term.colors == ("R", "G", "B") and term.centre == pytest.approx((N - 1) / 2)
    for c in term.colors:
        np.testing.assert_allclose(term.coefficients[c], [0.0, EDGE], atol=0.05)
    assert term.covariance.shape == (6, 6) and np.all(np.diag(term.covariance) > 0)
    assert SensorResponse.read(d / "plain.ecsv").position is None
    # the science frame 150 px from the reference pair: off without the term, not with it
    plain = _bias(capsys, d, science, lam, d / "plain.ecsv")
    with_term = _bias(capsys, d, science, lam, d / "pos.ecsv")
    assert plain < -3.0
    assert abs(with_term) < 0.5


def test_text_output_names_the_term(frames, capsys):
    d, pairs, _, _ = frames
    code, out, err = _run(capsys, *_characterize(pairs[:2], d / "two.ecsv"))
    assert code == 0, err
    assert "position term from 2 pairs (offsets +150.0 px)" in out
    assert SensorResponse.read(d / "two.ecsv").position.degree == 2


def _without(argv, *options):
    """``argv`` less each of ``options`` and its value."""
    out = list(argv)
    for option in options:
        i = out.index(option)
        del out[i:i + 2]
    return out


@pytest.mark.parametrize("change, needle", [
    (lambda a: _without(a, "--continuum", "--lamp-temperature"),
     "--position-pair needs the reference pair's continuum"),
    (lambda a: a + ["--dispersion-axis", "0"], "along the columns"),
    (lambda a: a + ["--position-degree", "9"], "argument --position-degree: 9"),
])
def test_bad_position_options_write_nothing(frames, capsys, tmp_path, change, needle):
    _, pairs, _, _ = frames
    argv = change(_characterize(pairs[:2], tmp_path / "s.ecsv"))
    try:
        code, _, err = _run(capsys, *argv)
    except SystemExit as exc:
        code, err = exc.code, capsys.readouterr().err
    assert code == 2 and needle in err, err
    assert not (tmp_path / "s.ecsv").exists()


def test_position_options_need_pairs(frames, capsys, tmp_path):
    _, pairs, _, _ = frames
    code, _, err = _run(capsys, *_characterize(pairs[:1], tmp_path / "s.ecsv",
                                               "--position-degree", "3"))
    assert code == 2 and "give --position-pair" in err


def test_a_pair_repeating_the_reference_is_refused(frames, capsys, tmp_path):
    _, pairs, _, _ = frames
    argv = _characterize(pairs[:1], tmp_path / "s.ecsv") + ["--position-pair",
                                                            str(pairs[0][0]), str(pairs[1][1])]
    code, _, err = _run(capsys, *argv)
    assert code == 2 and "is given twice" in err and not (tmp_path / "s.ecsv").exists()
