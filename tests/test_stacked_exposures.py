"""Several exposures of one set-up fitted jointly (``fit([ccd1, ccd2, ...])``): the
flux free per frame and position, each frame's own noise model; and a frame combined
beforehand (``NCOMBINE``/``COMBTYPE``)."""

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.detector import Detector
from specutils_colorcal.fit.misfit import chi2_limit
from specutils_colorcal.exceptions import CalibrationError, FrameError
from specutils_colorcal.calibrate.pattern_check import PatternMismatchError, stack_text
from specutils_colorcal.fit.zero_point import velocity_zero_point
from specutils_colorcal.simulate import simulate_bayer_frame
from specutils_colorcal.extract import ExtractionOptions

N_COLS = 500
DETECTOR = Detector(gain=2.0, read_noise=6.0, well_depth=30000.0, bits=16)
ROWS = slice(18, 47)  # the trace +- 4.7 sigma, no room for sidebands: background "none"


@pytest.fixture(scope="module")
def sensor():
    return SensorResponse.builtin("nikon-d5100")


@pytest.fixture(scope="module")
def truth():
    x = np.arange(N_COLS)
    return (4720.0 + 4.5 * x + 3e-4 * (x - 250.0) ** 2) * u.AA


@pytest.fixture(scope="module")
def cal(sensor):
    return ColorFractionCalibrator(sensor, [4700, 7000] * u.AA,
                                   extraction=ExtractionOptions(background="none"))


def _frame(sensor, truth, seed, **kwargs):
    kwargs.setdefault("temperature", 3200 * u.K)
    return simulate_bayer_frame(sensor, truth, DETECTOR, n_rows=64, trace_sigma=3.0,
                                seed=seed, **kwargs).ccd


def _z(solution, truth):
    return float(velocity_zero_point(solution.wavelength(), truth) / solution.rv_precision)


def test_four_frames_give_half_the_error_of_one(sensor, truth, cal):
    """Fisher information adds over independent frames (no parameter but λ(x) is shared),
    so 1/σ² of the stack is the sum of the frames' 1/σ² (to 1 %: each covariance is
    evaluated at its own fit's estimates, which differ by about σ; measured 0.05 %), and
    with frames alike (their σ differ by ~1 %, the noise of the fitted fluxes) the stack
    of four has half the error of one."""
    frames = [_frame(sensor, truth, seed) for seed in (41, 42, 43, 44)]
    singles = [cal.fit(f, rows=ROWS) for f in frames]
    sigma = np.array([s.rv_precision.to_value(u.m / u.s) for s in singles])
    assert np.ptp(sigma) < 0.05 * sigma.mean()
    stack = cal.fit(frames, rows=ROWS)
    combined = 1.0 / np.sqrt(np.sum(1.0 / sigma**2))
    assert stack.rv_precision.to_value(u.m / u.s) == pytest.approx(combined, rel=0.01)
    assert stack.rv_precision.to_value(u.m / u.s) == pytest.approx(sigma.mean() / 2,
                                                                   rel=0.05)
    two = cal.fit(frames[:2], rows=ROWS)
    assert two.rv_precision.to_value(u.m / u.s) == pytest.approx(
        1.0 / np.sqrt(np.sum(1.0 / sigma[:2] ** 2)), rel=0.01)
    assert stack.quality["reduced_chi2"] < chi2_limit(stack.quality["dof"])
    assert abs(_z(stack, truth)) < 4.0


def test_stacked_errors_scatter_as_predicted(sensor, truth, cal):
    """12 stacks of two frames: the zero-point errors over their predicted sigma have an
    RMS of 1 (the 99 % range of an RMS of 12 normal values: 0.52-1.45)."""
    z = []
    for k in range(12):
        frames = [_frame(sensor, truth, 500 + 2 * k), _frame(sensor, truth, 501 + 2 * k)]
        z.append(_z(cal.fit(frames, rows=ROWS), truth))
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.5 < rms < 1.5, z


def test_the_flux_is_free_per_frame_and_position(sensor, truth, cal):
    """Frames of different lamp levels and colour temperatures (a lamp that flickered and
    warmed up): one flux shared by the frames would misfit them; free per frame and
    position, the stack fits to chi-square 1 and is unbiased."""
    frames = [_frame(sensor, truth, 61, fill_fraction=0.9),
              _frame(sensor, truth, 62, fill_fraction=0.3, temperature=2800 * u.K),
              _frame(sensor, truth, 63, fill_fraction=0.6, temperature=3600 * u.K)]
    singles = [cal.fit(f, rows=ROWS) for f in frames]
    stack = cal.fit(frames, rows=ROWS)
    assert stack.quality["reduced_chi2"] < chi2_limit(stack.quality["dof"])
    assert abs(_z(stack, truth)) < 4.0
    sigma = np.array([s.rv_precision.to_value(u.m / u.s) for s in singles])
    # the faint frame counts less: information adds, it is not averaged
    assert sigma[1] > 1.3 * sigma[0]
    assert stack.rv_precision.to_value(u.m / u.s) == pytest.approx(
        1.0 / np.sqrt(np.sum(1.0 / sigma**2)), rel=0.01)
    # the order of the frames does not matter
    reversed_stack = cal.fit(frames[::-1], rows=ROWS)
    np.testing.assert_allclose(reversed_stack.wavelength().value, stack.wavelength().value,
                               rtol=0, atol=1e-6)


def test_frames_of_another_setup_are_refused(sensor, truth, cal):
    short = simulate_bayer_frame(sensor, truth[:400], DETECTOR, n_rows=64, trace_sigma=3.0,
                                 seed=3, temperature=3200 * u.K).ccd
    with pytest.raises(CalibrationError, match="frame 1 has 400 pixels.*one set-up"):
        cal.fit([_frame(sensor, truth, 2), short], rows=ROWS)


def test_a_frame_combined_beforehand_needs_its_combtype(sensor, truth, cal):
    """The mean of four frames with NCOMBINE = 4 and COMBTYPE = 'average' carries the
    noise model of four exposures: its σ is that of the stack of the four (the sums of
    the colour samples are the same, up to the ADC's rounding)."""
    frames = [_frame(sensor, truth, seed) for seed in (71, 72, 73, 74)]
    mean = frames[0].copy()
    mean.data = np.mean([f.data for f in frames], axis=0)
    mean.meta["NCOMBINE"] = 4
    with pytest.raises(FrameError, match="COMBTYPE"):
        cal.fit(mean, rows=ROWS)
    mean.meta["COMBTYPE"] = "average"
    combined = cal.fit(mean, rows=ROWS)
    stack = cal.fit(frames, rows=ROWS)
    assert combined.rv_precision.to_value(u.m / u.s) == pytest.approx(
        stack.rv_precision.to_value(u.m / u.s), rel=0.05)
    assert combined.quality["reduced_chi2"] < chi2_limit(combined.quality["dof"])
    assert abs(_z(combined, truth)) < 4.0


def test_each_frame_keeps_its_own_noise_model(sensor, truth, cal):
    """Frames of two gains (2 and 0.5 e-/ADU, e.g. two ISO settings): each frame's
    variance in ADU follows its own GAIN; with the first frame's gain for both, the
    reduced chi-square of the stack is 3.2 instead of 1.0 (measured)."""
    low_gain = Detector(gain=0.5, read_noise=6.0, well_depth=30000.0, bits=16)
    other = simulate_bayer_frame(sensor, truth, low_gain, n_rows=64, trace_sigma=3.0,
                                 seed=81, temperature=3200 * u.K).ccd
    assert other.meta["GAIN"] == 0.5
    frames = [_frame(sensor, truth, 80), other]
    sigma = np.array([cal.fit(f, rows=ROWS).rv_precision.to_value(u.m / u.s)
                      for f in frames])
    stack = cal.fit(frames, rows=ROWS)
    assert stack.meta["gain"] == [2.0, 0.5]
    assert stack.quality["reduced_chi2"] < chi2_limit(stack.quality["dof"])
    assert stack.quality["reduced_chi2"] > 0.8
    assert stack.rv_precision.to_value(u.m / u.s) == pytest.approx(
        1.0 / np.sqrt(np.sum(1.0 / sigma**2)), rel=0.01)
    assert abs(_z(stack, truth)) < 4.0


def test_a_stacked_frame_with_a_wrong_bayerpat_is_named(sensor, truth, cal):
    """One frame of a stack declaring another pattern makes the joint fit fail; each frame
    is then fitted alone and the one whose colours fit another pattern is named (not the
    search-range advice of the failed fit)."""
    frames = [_frame(sensor, truth, seed) for seed in (51, 52, 53)]
    frames[2].meta["BAYERPAT"] = "GBRG"
    with pytest.raises(PatternMismatchError, match=r"frame 2 of the 3 stacked") as info:
        cal.fit(frames, rows=ROWS)
    assert (info.value.declared, info.value.fitting) == ("GBRG", "RGGB")
    assert "search_range" not in str(info.value)
    assert frames[2].meta["BAYERPAT"] == "GBRG"  # the input is untouched


def test_stack_text_says_what_the_single_fits_found():
    assert "frame(s) 1 (counting from 0)" in stack_text([1.0, np.inf, 1.01])
    assert "do not share one wavelength solution" in stack_text([1.0, 1.01])


def test_a_joint_fit_too_large_for_memory_is_refused_with_the_remedies(sensor, truth,
                                                                       monkeypatch):
    """The measured-background error modes of a joint fit grow as the square of the frame
    count (45 GiB for 490 short exposures): past the limit the fit is refused before any
    allocation, naming the memory and the remedies, not left to the operating system."""
    from specutils_colorcal.calibrate import prepare

    frames = [simulate_bayer_frame(sensor, truth, DETECTOR, n_rows=96, trace_sigma=3.0,
                                   seed=s, temperature=3200 * u.K).ccd for s in (51, 52)]
    cal = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA)
    parts = [prepare.prepare_input(cal, f, ExtractionOptions()) for f in frames]
    need = prepare.joint_modes_bytes(parts)
    one = prepare.joint_modes_bytes(parts[:1])
    assert need > 3.9 * one  # the square of the frame count
    monkeypatch.setattr(prepare, "JOINT_MODES_LIMIT", need - 1)
    with pytest.raises(CalibrationError, match=r"2 frames jointly.*stack the frames first"):
        cal.fit(frames)
    monkeypatch.setattr(prepare, "JOINT_MODES_LIMIT", need)
    assert np.isfinite(cal.fit(frames).rv_precision.value)
