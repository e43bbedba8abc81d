"""Characterisation with the lamps people own (issue 21): several arcs fitted jointly,
blended low-resolution arcs, lines identified through a prior curve's colours, a
prior refined in place over its whole range, the QA figure, the command line."""

import json
import re
import warnings

import astropy.units as u
import numpy as np
import pytest
from astropy.table import Table

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.characterize import LineSearch, PriorRefinement, characterize_sensor
from specutils_colorcal.cli import main
from specutils_colorcal.exceptions import CalibrationError, ColorCalWarning
from specutils_colorcal.frames.io import write_bayer_frame
from specutils_colorcal.fit.options import FitOptions
from specutils_colorcal.lamps.linelists import line_list
from specutils_colorcal.simulate import (linear_reference, lsf_blurred_response,
                                         perturbed_response, simulate_arc_frame,
                                         simulate_bayer_frame)

#: Hg I vacuum wavelengths (Å) and relative intensities of a low-pressure lamp (NIST).
HG = Table({"wavelength": [4047.708, 4078.988, 4359.560, 5462.268, 5771.210, 5792.276] * u.AA,
            "intensity": [12902.0, 884.0, 38125.0, 28377.0, 5510.0, 6029.0]},
           meta={"name": "mercury", "medium": "vacuum"})
N_PIX, LO, HI = 2400, 4000.0, 7000.0
DISP = (HI - LO) / (N_PIX - 1)
SEARCH = LineSearch(reference=[LO, HI] * u.AA)


@pytest.fixture(scope="module")
def neon():
    return line_list("neon")


@pytest.fixture(scope="module")
def canon():
    return SensorResponse.builtin("canon-eos-5d-mark-ii")


@pytest.fixture(scope="module")
def prior(canon):
    return perturbed_response(canon, seed=1)


def _lamps(sensor, fwhm_px, neon, *, shift_px=0.0, seed=0, lines=None, n_cont=1):
    """A neon and a mercury arc (the mercury one moved by ``shift_px``) and continua."""
    lam = linear_reference(N_PIX, LO * u.AA, HI * u.AA)
    sigma = fwhm_px / 2.3548
    rng = np.random.default_rng(seed)
    ne_lines = neon if lines is None else lines
    ne = simulate_arc_frame(sensor, lam, lines=ne_lines["wavelength"].quantity,
                            intensities=rng.uniform(0.3, 1.0, len(ne_lines)),
                            psf_sigma=sigma, n_rows=16, rng=rng)
    moved = lam - shift_px * DISP * u.AA  # a line at λ lands shift_px further along x
    hg = simulate_arc_frame(sensor, moved, lines=HG["wavelength"].quantity,
                            intensities=HG["intensity"], psf_sigma=sigma, n_rows=16, rng=rng)
    blurred = lsf_blurred_response(sensor, sigma * DISP * u.AA, temperature=3200 * u.K)
    cont = [simulate_bayer_frame(blurred, lam, n_rows=16, temperature=3200 * u.K, rng=rng).ccd
            for _ in range(n_cont)]
    return lam, ne.ccd, hg.ccd, cont


@pytest.fixture(scope="module")
def low_res(canon, neon):
    """R ~ 400: FWHM 12 pixels (15 Å); the mercury arc moved by 0.8 pixel."""
    return _lamps(canon, 12.0, neon, shift_px=0.8, seed=3, n_cont=2)


@pytest.fixture(scope="module")
def refined(low_res, neon, prior):
    lam, ne, hg, cont = low_res
    return characterize_sensor(arcs=[(ne, neon), (hg, HG)], continuum=cont, prior=prior)


# ---------------------------------------------------------------------- blends, R ~ 400
def test_blended_low_resolution_arc_is_solved(kai_sensor, neon):
    """At FWHM 17 px (the case refused before: 'the arc solution is not trustworthy')
    the blends are fitted as blends: λ(x) to a few hundredths of an Å."""
    lam = linear_reference(3000, 4500 * u.AA, 7200 * u.AA)
    sigma = 17.0 / 2.3548
    rng = np.random.default_rng(5)
    arc = simulate_arc_frame(kai_sensor, lam, lines=neon["wavelength"].quantity,
                             intensities=rng.uniform(0.3, 1.0, len(neon)), psf_sigma=sigma,
                             n_rows=16, seed=1)
    blurred = lsf_blurred_response(kai_sensor, sigma * 0.9 * u.AA, temperature=3200 * u.K)
    cont = simulate_bayer_frame(blurred, lam, n_rows=16, temperature=3200 * u.K, seed=2)
    res = characterize_sensor(arc.ccd, cont.ccd, line_list=neon, lamp=3200 * u.K,
                              line_search=LineSearch(reference=[4500, 7200] * u.AA))
    sol = res.arc_solution
    assert np.abs(sol.wavelength() - lam).max() < 0.06 * u.AA
    assert sol.lsf_fwhm.to_value(u.pix) == pytest.approx(17.0, rel=0.05)
    blends = [n for n in res.lines["note"] if "blend with" in n]
    assert len(blends) >= 5
    sel = (res.wavelength > 4800 * u.AA) & (res.wavelength < 6900 * u.AA)
    err = np.abs(res.fraction - kai_sensor.color_fraction(res.wavelength))[:, sel]
    assert err.max() < 0.002
    assert res.sensor.meta["lsf_removed"].startswith("to second order")


def _assert_within_its_errors(sol, lam):
    """λ(x) of an arc solution against the truth: within 4 σ of its own uncertainty at
    every pixel, and within the 0.1 Å the characterisation targets (R ~ 400 here: the
    errors grow beyond the bluest and reddest lines; measured max |z| 1.3, max 0.072 Å)."""
    err = (sol.wavelength() - lam).to_value(u.AA)
    z = err / sol.wavelength_uncertainty().to_value(u.AA)
    assert np.abs(z).max() < 4, np.abs(z).max()
    assert np.abs(err).max() < 0.1, np.abs(err).max()


# ---------------------------------------------------------------------- several arcs
def test_two_arcs_jointly_with_a_shift(low_res, refined, neon):
    sol = refined.arc_solution
    lam = low_res[0]
    assert sol.frame_shifts[0] == 0 * u.pix
    assert sol.frame_shifts[1].to_value(u.pix) == pytest.approx(0.8, abs=0.06)
    assert sol.frame_shift_errors[1].to_value(u.pix) < 0.05
    _assert_within_its_errors(sol, lam)
    lines = refined.lines
    # every line of both lists is named, with its frame and list
    assert len(lines) == len(neon) + len(HG)
    assert set(lines[lines["frame"] == 1]["list"]) == {"mercury"}
    hg_used = lines[(lines["frame"] == 1) & (lines["status"] == "used")]
    assert {4047.708, 4359.56, 5462.268} <= {round(float(w), 3) for w in hg_used["wavelength"]}
    rejected = lines[lines["status"] == "rejected"]
    assert np.all(rejected["reason"] != "")
    # the constrained span runs from mercury's blue line to neon's reddest in the frame
    assert refined.constrained_range.to_value(u.AA) == pytest.approx([4047.708, 6931.38],
                                                                     abs=0.05)
    summary = refined.summary()
    json.dumps(summary)
    assert summary["arc"]["frame_shifts_pixel"][1] == pytest.approx(0.8, abs=0.06)
    assert {x["status"] for x in summary["arc"]["lines"]} <= {"used", "rejected"}


def test_arcs_argument_errors(low_res, neon):
    lam, ne, hg, cont = low_res
    with pytest.raises(TypeError, match="not both"):
        characterize_sensor(ne, cont, arcs=[(hg, HG)], line_list=neon)
    with pytest.raises(TypeError, match=r"\(frame, lines\) pair"):
        characterize_sensor(arcs=[ne], continuum=cont)
    with pytest.raises(ValueError, match="arcs is empty"):
        characterize_sensor(arcs=[], continuum=cont)
    with pytest.raises(TypeError, match="line_list="):
        characterize_sensor(ne, cont)
    with pytest.raises(TypeError, match="continuum"):
        characterize_sensor(arcs=[(ne, neon)], prior="canon-eos-5d-mark-ii")
    with pytest.raises(TypeError, match="leave out"):
        characterize_sensor(arcs=[(ne, neon)], continuum=cont, prior="canon-eos-5d-mark-ii",
                            lamp=3200 * u.K)


def test_line_reasons_blend_not_found_outlier(canon, neon):
    """A list with a line the lamp lacks, an unresolved pair without intensities and a
    wrong wavelength: each rejected and named with its reason; the solution unharmed."""
    lam_ne = np.asarray(neon["wavelength"].quantity.to_value(u.AA))
    wrong = lam_ne.copy()
    wrong[np.argmin(np.abs(lam_ne - 6598.95))] += 2.0       # a wrong catalogue value
    extra = [5000.0, 6250.0, 6252.0]                          # not in the lamp; a close pair
    listed = Table({"wavelength": np.concatenate([wrong, extra]) * u.AA},
                   meta={"medium": "vacuum"})
    lamp_lines = Table({"wavelength": np.concatenate([lam_ne, [6250.0, 6252.0]]) * u.AA},
                       meta={"medium": "vacuum"})
    lam, ne, _, cont = _lamps(canon, 4.0, neon, seed=8, lines=lamp_lines)
    res = characterize_sensor(ne, cont, line_list=listed, line_search=SEARCH)
    table = res.lines

    def reason(wl):
        row = table[np.argmin(np.abs(np.asarray(table["wavelength"]) - wl))]
        return str(row["status"]), str(row["reason"])

    assert reason(5000.0) == ("rejected", "not found")
    assert reason(6250.0) == ("rejected", "blend")
    assert reason(6600.95) == ("rejected", "outlier")
    assert np.abs(res.arc_solution.wavelength() - lam).max() < 0.05 * u.AA
    # with intensities the pair is one profile of known shape: used
    tied = Table(listed, copy=True)
    tied["intensity"] = np.ones(len(tied))
    res2 = characterize_sensor(ne, cont, line_list=tied, line_search=SEARCH)
    row = res2.lines[np.argmin(np.abs(np.asarray(res2.lines["wavelength"]) - 6250.0))]
    assert row["status"] == "used"


# ---------------------------------------------------------------------- prior
def test_lines_identified_through_the_prior(refined, low_res, prior, canon):
    """No reference: the continuum's colours through a prior of another unit find the
    lines (its own λ(x) is ~10-60 Å off), and the result is that prior refined."""
    lam = low_res[0]
    assert refined.method == "prior"
    meta = refined.sensor.meta
    assert "calibrator with the prior" in meta["line_identification"]
    assert meta["characterized_from"] == "prior refined with the continuum"
    assert meta["prior"] == prior.name
    # the prior alone is far off here (what the bootstrap started from)
    cal = ColorFractionCalibrator(prior, [LO, HI] * u.AA,
                                  fit=FitOptions(search_range=100 * u.AA))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ColorCalWarning)
        alone = cal.fit(low_res[3][0], rows=slice(None))
    assert np.sqrt(np.mean((alone.wavelength() - lam) ** 2)) > 5 * u.AA
    _assert_within_its_errors(refined.arc_solution, lam)


def test_prior_refined_over_its_whole_range(refined, prior, canon):
    sensor = refined.sensor
    assert sensor.wavelength_range.to_value(u.AA) == pytest.approx(
        prior.wavelength_range.to_value(u.AA), abs=5.0)
    assert sensor.characterised
    # constrained_range: two wavelengths with a unit, the span of the lines used
    span = [u.Quantity(v) for v in sensor.meta["constrained_range"]]
    assert all(v.unit == u.AA for v in span)
    assert sensor.constrained_range.to_value(u.AA) == pytest.approx([4047.71, 6931.38],
                                                                    abs=0.01)
    lam = refined.wavelength
    F, sF = refined.fraction, refined.fraction_uncertainty
    truth = canon.color_fraction(lam)
    inside = (lam > 4300 * u.AA) & (lam < 6800 * u.AA)
    assert np.abs(F - truth)[:, inside].max() < 2e-3
    assert np.abs(prior.color_fraction(lam) - truth)[:, inside].max() > 0.01
    z = np.abs(F - truth) / sF
    assert 0.5 < np.median(z[:, inside]) < 1.2
    # beyond the measured range the errors grow towards the correction's prior
    rel = np.array([sensor.qe_uncertainty(c) / sensor.qe_table(c) for c in "RGB"])
    outside = lam > 7300 * u.AA
    assert np.median(rel[:, outside]) > 20 * np.median(rel[:, inside])
    assert np.median(rel[:, outside]) < 0.2
    # the prior's channels were shifted by 5 Å each way: the fit undoes it
    for value, error in refined.refinement["prior_shifts_angstrom"].values():
        assert abs(abs(value) - 5.0) < 3 * error + 0.3 and error < 1.0


def test_prior_refinement_options(low_res, neon, prior):
    lam, ne, hg, cont = low_res
    tight = PriorRefinement(prior, correction_sigma=0.02)
    res = characterize_sensor(arcs=[(ne, neon), (hg, HG)], continuum=cont, prior=tight)
    rel = res.sensor.qe_uncertainty("G") / res.sensor.qe_table("G")
    outside = res.wavelength > 7300 * u.AA
    assert np.median(rel[outside]) < 0.03
    assert res.refinement["correction_sigma"] == 0.02
    with pytest.raises(ValueError, match="R, G and B"):
        PriorRefinement(prior.select(["R", "G"]))
    with pytest.raises(TypeError, match="Quantity"):
        PriorRefinement(prior, shift_sigma=5)


def test_free_fit_without_prior(low_res, neon):
    lam, ne, hg, cont = low_res
    res = characterize_sensor(arcs=[(ne, neon), (hg, HG)], continuum=cont,
                              line_search=SEARCH)
    assert res.method == "continuum" and res.refinement is None
    assert res.sensor.meta["characterized_from"] == "continuum"
    assert "reference" in res.sensor.meta["line_identification"]
    assert res.arc_solution.frame_shifts[1].to_value(u.pix) == pytest.approx(0.8, abs=0.06)


def test_calibrate_warns_beyond_the_constrained_span(kai_sensor):
    sensor = SensorResponse(kai_sensor.wavelength, {c: kai_sensor.qe_table(c)
                                                    for c in kai_sensor.colors},
                            name="characterised", meta={
                                "constrained_range": ["5000 Angstrom", "6500 Angstrom"]})
    sim = simulate_bayer_frame(kai_sensor, linear_reference(600, 4700 * u.AA, 7000 * u.AA),
                               n_rows=16, seed=4)
    cal = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA)
    with pytest.warns(ColorCalWarning, match=r"4700.0-5000.0 Angstrom and 6500.0-7000.0"):
        cal.fit(sim.ccd, rows=sim.trace_rows)
    inside = ColorFractionCalibrator(sensor, [5000, 6500] * u.AA)
    sim2 = simulate_bayer_frame(kai_sensor, linear_reference(600, 5000 * u.AA, 6500 * u.AA),
                                n_rows=16, seed=5)
    inside.fit(sim2.ccd, rows=sim2.trace_rows)  # no warning (filterwarnings = error)


# ---------------------------------------------------------------------- QA figure
def test_qa_figure(refined):
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon, Rectangle

    def extent(patch):
        if isinstance(patch, Rectangle):
            return patch.get_x(), patch.get_x() + patch.get_width()
        xy = np.asarray(patch.get_xy())
        return xy[:, 0].min(), xy[:, 0].max()

    fig = refined.plot_qa()
    assert isinstance(fig, Figure) and len(fig.axes) == 3
    lo, hi = refined.constrained_range.to_value(u.AA)
    for ax in fig.axes:
        spans = [extent(p) for p in ax.patches if isinstance(p, (Polygon, Rectangle))]
        assert spans, "the constrained span is shaded"
        assert np.isclose(min(a for a, _ in spans), lo)
        assert np.isclose(max(b for _, b in spans), hi)
    labels = [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
    assert any("mercury" in t for t in labels) and any("neon" in t for t in labels)
    assert any("prior" in t.get_text() for t in fig.axes[0].get_legend().get_texts())


# ---------------------------------------------------------------------- command line
def test_cli_several_arcs(tmp_path, low_res, capsys):
    lam, ne, hg, cont = low_res
    ne_file = write_bayer_frame(ne, tmp_path / "ne.fits")
    hg_file = write_bayer_frame(hg, tmp_path / "hg.fits")
    cont_file = write_bayer_frame(cont[0], tmp_path / "halogen.fits")
    hg_list = tmp_path / "mercury.ecsv"
    HG.write(hg_list)
    out, qa = tmp_path / "sensor.ecsv", tmp_path / "qa.png"
    argv = ["characterize", "--arc", str(ne_file), "--lines", "neon", "--arc", str(hg_file),
            "--lines", str(hg_list), "--continuum", str(cont_file), "--reference",
            f"{LO},{HI}", "--output", str(out), "--plot", str(qa)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert re.search(r"arc #1 \(mercury.ecsv, shift \+0\.[78]\d* px\)", text)
    assert "rejected 7034.35 (outside the frame)" in text
    assert "4047.71" in text
    sensor = SensorResponse.read(out)
    assert sensor.meta["arc_frames"] == 2 and len(sensor.meta["frame_shifts_pixel"]) == 2
    assert qa.stat().st_size > 10000
    assert main(argv[:6] + argv[8:] + ["--overwrite", "--json"]) == 2
    err = capsys.readouterr().err
    assert "one --lines per --arc" in err and "2 --arc and 1 --lines" in err
    assert main(argv[:-4] + ["--output", str(out), "--overwrite", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert len(summary["arc"]["lines"]) == len(line_list("neon")) + len(HG)
    assert main(["characterize", "--arc", str(ne_file), "--lines", "neon", "--prior",
                 "canon-eos-5d-mark-ii", "--output", str(tmp_path / "x.ecsv")]) == 2
    assert "--continuum" in capsys.readouterr().err


def test_too_few_lines_names_the_lists(canon):
    lam = linear_reference(N_PIX, LO * u.AA, HI * u.AA)
    hg = simulate_arc_frame(canon, lam, lines=HG["wavelength"].quantity[:3], psf_sigma=2.0,
                            n_rows=16, seed=2)
    with pytest.raises(CalibrationError, match="needs at least"):
        characterize_sensor(hg.ccd, line_list=HG[:3], line_search=SEARCH)


def test_lsf_blurred_response_blurs_lamp_times_qe(kai_sensor):
    from specutils_colorcal.lamps.photons import blackbody_photons
    from specutils_colorcal.sensor.lsf import convolved_response

    temp = 3200 * u.K
    b = lsf_blurred_response(kai_sensor, 8 * u.AA, temperature=temp)
    lam = np.arange(4500, 7000, 50.0) * u.AA
    lamp = blackbody_photons(lam, temp)
    fine = np.arange(4000, 7500, 0.25) * u.AA
    lit = SensorResponse(fine, {c: kai_sensor.qe(fine, c) * blackbody_photons(fine, temp)
                                for c in kai_sensor.colors})
    expected = convolved_response(lit, 8 * u.AA).qe(lam) / lamp
    np.testing.assert_allclose(b.qe(lam), expected, rtol=2e-4)
    assert not np.allclose(b.qe(lam), kai_sensor.qe(lam), rtol=1e-5)


def test_perturbed_response_is_another_unit(canon):
    a = perturbed_response(canon, seed=4)
    b = perturbed_response(canon, seed=4)
    np.testing.assert_array_equal(a.qe_table("G"), b.qe_table("G"))
    lam = np.arange(4500, 6500, 10.0) * u.AA
    ratio = a.qe(lam) / np.clip(canon.qe(lam), 1e-9, None)
    assert 0.85 < np.median(ratio) < 1.15
    shifted = perturbed_response(canon, gain=0, tilt=0, ripple=0, seed=4)
    assert not np.allclose(shifted.color_fraction(lam), canon.color_fraction(lam), atol=1e-3)


def test_cli_bias_is_subtracted(tmp_path, low_res, neon, capsys):
    """--bias (and --dark, --mask) reduce every arc and continuum frame first."""
    from astropy.io import fits

    lam, ne, hg, cont = low_res
    paths = []
    for name, frame in (("ne", ne), ("hg", hg), ("halogen", cont[0])):
        raised = frame.copy()
        raised.data = np.asarray(frame.data, dtype=float) + 300.0
        paths.append(write_bayer_frame(raised, tmp_path / f"{name}.fits"))
    header = fits.Header({"BAYERPAT": ne.meta["BAYERPAT"], "BUNIT": "adu"})
    fits.PrimaryHDU(np.full(ne.shape, 300.0), header).writeto(tmp_path / "bias.fits")
    hg_list = tmp_path / "mercury.ecsv"
    HG.write(hg_list)
    out = tmp_path / "sensor.ecsv"
    assert main(["characterize", "--arc", str(paths[0]), "--lines", "neon", "--arc",
                 str(paths[1]), "--lines", str(hg_list), "--continuum", str(paths[2]),
                 "--bias", str(tmp_path / "bias.fits"), "--reference", f"{LO},{HI}",
                 "--output", str(out), "--json"]) == 0
    capsys.readouterr()
    direct = characterize_sensor(arcs=[(ne, neon), (hg, HG)], continuum=cont[0],
                                 line_search=SEARCH)
    got = SensorResponse.read(out)
    np.testing.assert_allclose(got.qe_table("G"), direct.sensor.qe_table("G"), rtol=1e-4,
                               atol=1e-7)


def test_a_prior_whose_colours_say_nothing_falls_back_on_the_reference(low_res, neon, prior,
                                                                       monkeypatch):
    """When the continuum's colours through the prior give no λ(x) (a continuum too faint
    or too short), the lines are identified from ``LineSearch(reference=)`` instead and
    the file says so; without a reference the colours' error is raised, naming the fix."""
    import specutils_colorcal.characterize.sensor as sensor_module

    def says_nothing(*args, **kwargs):
        raise CalibrationError("the continuum is too faint or too short to bootstrap λ(x) "
                               "from the prior curve; give reference=")

    monkeypatch.setattr(sensor_module, "colour_solution", says_nothing)
    lam, ne, hg, cont = low_res
    res = characterize_sensor(arcs=[(ne, neon), (hg, HG)], continuum=cont, prior=prior,
                              line_search=SEARCH)
    assert "reference" in res.sensor.meta["line_identification"]
    assert res.refinement is not None  # the prior is still refined
    assert np.max(np.abs(res.arc_solution.wavelength() - lam)).to_value(u.AA) < 0.1
    with pytest.raises(CalibrationError, match="give reference="):
        characterize_sensor(arcs=[(ne, neon), (hg, HG)], continuum=cont, prior=prior)


@pytest.fixture(scope="module")
def sharp(canon, neon):
    """R ~ 2000 lamps (FWHM 3 pixels), one continuum."""
    return _lamps(canon, 3.0, neon, seed=3, n_cont=1)


def test_arcs_that_cannot_be_identified_name_the_cause(sharp, neon):
    """A list of another lamp, a reference away from the list, a continuum given as the
    arc: each refused with the cause and what to check, not a fit that fails later."""
    lam, ne, hg, cont = sharp
    with pytest.raises(CalibrationError, match=r"no line of 'argon' was identified in arc "
                                               r"frame #1; check the list belongs to this lamp"):
        characterize_sensor(arcs=[(ne, neon), (hg, line_list("argon"))], continuum=cont,
                            line_search=SEARCH)
    with pytest.raises(CalibrationError, match=r"the line list covers 4047.7-5792.3 Angstrom "
                                               r"\(vacuum\) but the arc spans about "
                                               r"8000.0-9000.0 Angstrom"):
        characterize_sensor(arcs=[(hg, HG)], continuum=cont,
                            line_search=LineSearch(reference=[8000, 9000] * u.AA))
    with pytest.raises(CalibrationError, match=r"no isolated line found .*check that the arc "
                                               r"frames are arcs \(a continuum has no lines\)"):
        characterize_sensor(arcs=[(cont[0], neon)], continuum=cont, line_search=SEARCH)
