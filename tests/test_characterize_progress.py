"""Progress of ``characterize``'s long steps: the line search and every pass of the line
fits advance a bar within the step (`specutils_colorcal._utils.progress`)."""

import astropy.units as u
import pytest

import specutils_colorcal.characterize.joint as joint
import specutils_colorcal.cli.characterize as cli_characterize
from specutils_colorcal._utils.progress import report, reporting_to
from specutils_colorcal.characterize import LineSearch, characterize_sensor
from specutils_colorcal.cli import main
from specutils_colorcal.lamps.linelists import line_list
from specutils_colorcal.simulate import linear_reference, simulate_arc_frame


def _stages(log):
    """{stage: [done, ...]} in the order reported."""
    out = {}
    for stage, done, total in log:
        out.setdefault(stage, []).append((done, total))
    return out


def test_report_reaches_only_the_listener_of_its_block():
    seen = []
    report("outside", 1, 2)  # no listener: nothing
    with reporting_to(lambda *a: seen.append(a)):
        report("step", 0, 3)
        with reporting_to(lambda *a: seen.append(("inner",) + a)):
            report("nested", 1, None)
        report("step", 3, 3)
    report("after", 1, 1)
    assert seen == [("step", 0, 3), ("inner", "nested", 1, None), ("step", 3, 3)]


def test_line_fits_report_every_window_of_every_pass(kai_sensor, kai_detector):
    neon = line_list("neon")
    lam = linear_reference(1200, 4500 * u.AA, 7200 * u.AA)
    arc = simulate_arc_frame(kai_sensor, lam, kai_detector, lines=neon["wavelength"].quantity,
                             psf_sigma=1.1, n_rows=16, seed=3)
    log = []
    with reporting_to(lambda *a: log.append(a)):
        res = characterize_sensor(arc.ccd, line_list=neon,
                                  line_search=LineSearch(reference=[4500, 7200] * u.AA))
    stages = _stages(log)
    passes = [s for s in stages if s.startswith("measuring the lines, pass ")]
    assert passes[:2] == ["measuring the lines, pass 1", "measuring the lines, pass 2"]
    for stage in passes:
        done = [d for d, _ in stages[stage]]
        total = stages[stage][0][1]
        assert total >= res.arc_solution.n_lines // 2
        assert done == list(range(total + 1))  # 0, 1, ..., every window, then the end
        assert {t for _, t in stages[stage]} == {total}


def test_cli_bar_follows_the_line_search_and_tolerance_never_widens(
        tmp_path, capsys, monkeypatch):
    """No --reference: specreduce's search (two tries) is a stage of its own; a wrong
    identification's huge RMS does not widen the next pass's windows (which made every
    line's fit a scan of hundreds of pixels: minutes, for the same refusal)."""
    arc, cont = tmp_path / "neon.fits", tmp_path / "halogen.fits"
    common = ["--reference", "4500,7200", "--pixels", "1500", "--json"]
    assert main(["simulate-frame", "--kind", "arc", "--lines", "neon", "--output", str(arc),
                 *common]) == 0
    assert main(["simulate-frame", "--kind", "lamp", "--lamp-temperature", "3200K",
                 "--seed", "5", "--output", str(cont), *common]) == 0
    capsys.readouterr()
    log, tolerances = [], []

    class Bar:
        def __init__(self, total, desc, *, quiet=False, unit="run"):
            log.append((desc, 0, total))

        def update_to(self, done):
            pass

        def describe(self, text):
            pass

        def stage(self, text, done, total):
            log.append((text, done, total))

        def close(self):
            pass

    measure = joint.measure_features

    def measure_features(frame, pos, sigma, tol, **kwargs):
        if tolerances and tol > tolerances[0] + 1e-9:
            pytest.fail(f"the window grew from {tolerances[0]:.3g} to {tol:.3g} pixels")
        tolerances.append(tol)
        return measure(frame, pos, sigma, tol, **kwargs)

    monkeypatch.setattr(cli_characterize, "progress_bar", Bar)
    monkeypatch.setattr(joint, "measure_features", measure_features)
    status = main(["characterize", "--arc", str(arc), "--lines", "neon", "--continuum",
                   str(cont), "--lamp-temperature", "3200K", "--output",
                   str(tmp_path / "s.ecsv")])
    err = capsys.readouterr().err
    assert status == 2 and "not trustworthy" in err  # the same refusal as before
    assert not (tmp_path / "s.ecsv").exists()
    stages = _stages(log)
    search = "searching the arc's line pattern (specreduce)"
    assert stages[search] == [(0, 2), (1, 2), (2, 2)]
    assert list(stages).index(search) < list(stages).index("measuring the lines, pass 1")
    assert len(tolerances) >= 2
    assert all(b <= a for a, b in zip(tolerances, tolerances[1:]))
