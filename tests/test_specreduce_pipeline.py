"""The docs' specreduce pipeline, run with both calibrators chosen by name."""

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal.linelists import line_list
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
