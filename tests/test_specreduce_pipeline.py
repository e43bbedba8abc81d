"""The docs' specreduce pipeline, run with both calibrators chosen by name."""

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal.lamps.linelists import line_list
from specutils_colorcal.simulate import (distorted_solutions, simulate_arc_frame,
                                         simulate_bayer_frame)

pytestmark = [
    # specreduce's own fits (FitTrace's Gaussian bins, the arc-line refinement) chatter
    pytest.mark.filterwarnings("ignore:The fit may be unsuccessful"),
    pytest.mark.filterwarnings("ignore:divide by zero encountered:RuntimeWarning"),
    pytest.mark.filterwarnings("ignore:Spectrum is not below the threshold signal-to-noise"),
]


@pytest.fixture(scope="module")
def frames(kai_sensor, kai_detector):
    truth = distorted_solutions(1, 4008, seed=5)[0]
    kw = dict(n_rows=128, trace_center=63.5, trace_sigma=4.0)
    science = simulate_bayer_frame(kai_sensor, truth, kai_detector, fill_fraction=0.3, seed=1,
                                   **kw).ccd
    lamp = simulate_bayer_frame(kai_sensor, truth, kai_detector, temperature=3200 * u.K,
                                seed=2, **kw).ccd
    neon = line_list("neon")["wavelength"].quantity
    arc = simulate_arc_frame(kai_sensor, truth, kai_detector, lines=neon, seed=3, **kw).ccd
    return truth, science, lamp, arc, neon


@pytest.mark.parametrize("name", ["arc-lines", "color-fraction"])
def test_pipeline_switches_calibrator_by_name(name, frames, kai_sensor):
    from specreduce.extract import BoxcarExtract
    from specreduce.tracing import FitTrace
    from specutils import Spectrum

    from specutils_colorcal import get_calibrator

    truth, science, lamp, arc_frame, neon = frames
    trace = FitTrace(science, bins=40, guess=63.5, window=30, peak_method="gaussian")
    spectrum = BoxcarExtract(science, trace, width=24)()
    Calibrator = get_calibrator(name)
    if name == "arc-lines":
        arc = BoxcarExtract(arc_frame, trace, width=24)()
        calibration = Calibrator(arc, line_lists=neon.to_value(u.AA))
        calibration.find_lines(fwhm=3.0, noise_factor=20)
        solution = calibration.fit_dispersion(wavelength_bounds=(5800, 5900),
                                              dispersion_bounds=(0.55, 0.60),
                                              higher_order_limits=[1e-5, 1e-9],
                                              max_distance=3)
        tolerance = 0.05
    else:
        calibration = Calibrator(kai_sensor, [4700, 7000] * u.AA)
        solution = calibration.fit(lamp, trace=trace, trace_width=24)
        tolerance = 5 * float(solution.wavelength_uncertainty().max().to_value(u.AA))
    calibrated = Spectrum(spectrum.flux, wcs=solution.gwcs)
    err = (calibrated.spectral_axis - truth).to_value(u.AA)
    assert np.max(np.abs(err)) < tolerance


def _page_block():
    """The page's pipeline code block, as shown."""
    import re
    from pathlib import Path

    page = Path(__file__).resolve().parent.parent / "docs" / "specreduce_pipeline.rst"
    text = page.read_text()
    blocks = re.findall(r"\.\. code-block:: python\n\n((?:   .*\n|\n)+)", text)
    block = next(b for b in blocks if "CALIBRATOR =" in b)
    return "\n".join(line[3:] for line in block.splitlines())


@pytest.mark.parametrize("name", ["arc-lines", "color-fraction"])
def test_page_block_runs_as_shown(name, frames, kai_sensor, tmp_path, monkeypatch):
    from specutils_colorcal.frames.io import write_bayer_frame

    truth, science, lamp, arc, _ = frames
    monkeypatch.chdir(tmp_path)
    for frame, file in ((science, "science.fits"), (lamp, "lamp.fits"), (arc, "arc.fits")):
        write_bayer_frame(frame, file)
    kai_sensor.write("my-camera.ecsv")
    code = _page_block()
    assert 'CALIBRATOR = "color-fraction"' in code
    code = code.replace('CALIBRATOR = "color-fraction"', f"CALIBRATOR = {name!r}")
    namespace = {}
    exec(compile(code, "specreduce_pipeline.rst", "exec"), namespace)
    err = (namespace["calibrated"].spectral_axis - truth).to_value(u.AA)
    tolerance = 0.05 if name == "arc-lines" else 5 * float(
        namespace["solution"].wavelength_uncertainty().max().to_value(u.AA))
    assert np.max(np.abs(err)) < tolerance


def test_a_line_list_column_is_accepted_as_lines(kai_sensor):
    from specutils_colorcal.simulate import linear_reference

    column = line_list("neon")["wavelength"]  # a Column with a unit, not a Quantity
    sim = simulate_arc_frame(kai_sensor, linear_reference(500), lines=column, n_rows=16,
                             seed=1)
    assert sim.ccd.shape == (16, 500)
    with pytest.raises(TypeError, match=r"must be an astropy Quantity.*\.\.\.; e\.g\."):
        simulate_arc_frame(kai_sensor, linear_reference(500), lines=list(range(4000, 7000)),
                           seed=1)
