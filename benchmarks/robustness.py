"""Robustness: the calibrator on frames with what real frames have.

Every case is 20 simulated raw Bayer frames (Nikon D5100 curves, 3200 K lamp, KAI-11002
detector, 4008 x 200 pixels, the trace in the middle with sidebands on both sides, the
paper's random distortion of λ(x), one seed per frame), calibrated with the default
calibrator and no ``rows`` (the trace is found, the background measured in sidebands,
outliers rejected). Printed per case: the zero-point error's mean and standard
deviation, the mean predicted σ (``rv_precision``), and the two targets:

* ``|mean| < 0.3 σ_pred + 3 std / sqrt(N)``  (no bias beyond a third of the error);
* ``std / σ_pred <= 1.2``                      (the error is what the fit says);

plus how often a warning was given. The second-order cases use a red set-up of their own
(5000-9400 Å, the KAI-11002-like curves: the Nikon D5100 table ends at 7350 Å), with its
own clean case to compare with, uncorrected and with ``nuisances=("order2",)``. Every
case uses the same 20 true solutions and noise seeds, so its difference from the clean
case ("vs clean") is what the imperfection itself does, free of the frames' photon
noise; with 20 frames the std / σ_pred ratio itself scatters by ±16 % (a perfect
calibrator exceeds 1.2 one time in ten). The wrong-pattern cases (a true RGGB frame with
BAYERPAT GRBG, GBRG or BGGR) must be named correctly; the 4-frame stack must halve σ
(within 15 %); on clean frames the chi-square warning may fire on at most 1 % of them; the
"line source" warning may fire on at most 1 % of noisy smooth lamps (white LED, filtered halogen, an
absorption-line star) and must fire on fluorescent and arc lamps ("lamps",
--lamp-frames); each frame a fit cannot take as it is (a zero order on the trace, a
narrow tilted trace, a vertical dispersion, no room for sidebands with scattered light,
strong second-order light) fails with an error naming its cause ("failures"). The
knee cases pass the clean frames through a response that compresses smoothly above a
knee 5 % (10 %) below the SATURATE written (`knee_frame`), with and without LINLIMIT =
SATURATE (every pixel below SATURATE used, the extraction's exclusion from 0.95 of it
off); the wide zero order has a FWHM of 10 px, centred on the trace. The per-colour
response cases multiply each CFA colour's pixels by a smooth pattern along the
dispersion of their own (0.25 % RMS, FWHM 200 px, drawn per frame), uncorrected and with
``nuisances=("response",)``; "clean (response nuisance)" is that nuisance's cost.

Run: python benchmarks/robustness.py [--frames 20] [--seed 2026] [--cases a,b,...]
[--chi2-frames 100] [--lamp-frames 100]  (about 40 minutes on two cores, and 15 more
for the lamps)
"""

from __future__ import annotations

import argparse
import time
import warnings

import astropy.units as u
import numpy as np

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.detector import KAI11002
from specutils_colorcal.exceptions import (CalibrationError, ColorCalWarning,
                                           UncharacterisedSensorWarning)
from specutils_colorcal.calibrate.pattern_check import PatternMismatchError
from specutils_colorcal.fit import FitOptions
from specutils_colorcal.lamps import ContinuumLamp
from specutils_colorcal.fit.misfit import chi2_limit
from specutils_colorcal.fit.zero_point import velocity_zero_point
from specutils_colorcal.sensor.position import PositionResponse
from specutils_colorcal.simulate import (Imperfections, ZeroOrder, distorted_solutions,
                                         simulate_bayer_frame)

SENSOR = "nikon-d5100"
REFERENCE = [4700.0, 7000.0] * u.AA
N_ROWS = 200
#: The red set-up of the second-order cases: its own range and curves (the Nikon D5100
#: table ends at 7350 Angstrom); 7000-9400 Angstrom can receive 3500-4700 Angstrom light.
RED = {"sensor": "kai11002-like", "reference": [5000.0, 9400.0] * u.AA}


def tilt(degrees):
    slope = np.tan(np.radians(degrees))
    return lambda x: (N_ROWS - 1) / 2 + slope * (x - 2003.5)


CASES = {
    "clean": {},
    "offset +1 ADU": dict(imperfections=Imperfections(offset=1.0)),
    "offset +3 ADU": dict(imperfections=Imperfections(offset=3.0)),
    "offset +10 ADU": dict(imperfections=Imperfections(offset=10.0)),
    "offset -10 ADU": dict(imperfections=Imperfections(offset=-10.0)),
    "scattered light 0.1 %": dict(imperfections=Imperfections(scattered_light=0.001)),
    "scattered light 1 %": dict(imperfections=Imperfections(scattered_light=0.01)),
    "300 hot pixels + 300 cosmic rays": dict(imperfections=Imperfections(hot_pixels=300,
                                                                         cosmic_rays=300)),
    "tilt 0.5 deg": dict(trace_center=tilt(0.5)),
    "tilt 1 deg": dict(trace_center=tilt(1.0)),
    "curved trace": dict(trace_center=lambda x: (N_ROWS - 1) / 2 - 10
                         + 10 * ((x - 2003.5) / 2003.5) ** 2),
    "zero-clipped camera (offset 2 ADU)": dict(pedestal=2.0),
    "non-linear well (LINLIMIT declared)": dict(
        imperfections=Imperfections(nonlinearity=0.02, declare_linearity_limit=True),
        fill_fraction=0.97),
    "red set-up clean": dict(setup=RED),
    "second order 1 % (red set-up)": dict(setup=RED,
                                          imperfections=Imperfections(second_order=0.01)),
    "second order 1 % (red set-up) + order2": dict(
        setup=RED, imperfections=Imperfections(second_order=0.01),
        fit=FitOptions(nuisances=("order2",)), lamp=ContinuumLamp(temperature=3200 * u.K)),
    "narrow trace 0.6 px tilted 0.3 deg": dict(trace_center=tilt(0.3), trace_sigma=0.6),
    "0.9 px tilted 0.3 deg": dict(trace_center=tilt(0.3), trace_sigma=0.9),
    # a star's slitless spectrum: its zero order 2 rows off the trace at column 250, a sky
    # of 3 % of the brightest pixel rising 40 % along and 60 % across the frame
    "slitless with zero order + sky gradient": dict(imperfections=Imperfections(
        sky=0.03, sky_gradient=(0.4, 0.6),
        zero_order=ZeroOrder(3.0, column=250.0, offset=2.0, sigma=2.5))),
    # the same with a zero order of FWHM 10 px, as bright as the trace's peak, centred on it
    "slitless with wide zero order + sky gradient": dict(imperfections=Imperfections(
        sky=0.03, sky_gradient=(0.4, 0.6),
        zero_order=ZeroOrder(1.0, column=1500.0, offset=0.0, sigma=4.25))),
    "slitless sky only": dict(imperfections=Imperfections(sky=0.03, sky_gradient=(0.4, 0.6))),
    # (the lamp at 60 % of the well, so that trace and sky stay below it)
    "slitless bright sky (30 %) only": dict(imperfections=Imperfections(
        sky=0.3, sky_gradient=(0.4, 0.6)), fill_fraction=0.6),
    # a response that compresses smoothly above a knee, the header's SATURATE 5 % above it
    # and the brightest pixels exposed up to SATURATE (`knee_frame`)
    "SATURATE 5 % above a non-linear knee": dict(_knee=0.05),
    "SATURATE 5 % above a non-linear knee (LINLIMIT = SATURATE)": dict(_knee=0.05,
                                                                       _linear_to_top=True),
    "SATURATE 10 % above a non-linear knee": dict(_knee=0.10),
}


def _per_colour(edge_nm):
    """Per-colour shifts about a common one: R 1.5, G 1, B 0.5 times the edge shift."""
    return {c: f * edge_nm * u.nm for c, f in (("R", 1.5), ("G", 1.0), ("B", 0.5))}


def _position_term(shift):
    """The sensor with the right (or only the common part of a) position term."""
    term = PositionResponse.quadratic(shift, n_pixels=4008)
    return lambda sensor: sensor.with_position(term)


# The colour response shifted with the column (chief-ray angle through dyes and
# microlenses), quadratic about the chip's centre; "_sensor" is the sensor file the
# calibrator is given, "_fit" its FitOptions.
for _edge in (0.2, 0.5, 1.0):
    _common = Imperfections(color_shift=_edge * u.nm)
    CASES[f"colour shift with position {_edge} nm"] = dict(imperfections=_common)
    CASES[f"colour shift with position {_edge} nm (position term)"] = dict(
        imperfections=_common, _sensor=_position_term(_edge * u.nm))
for _edge in (0.2, 0.5):
    _shifts = Imperfections(color_shift=_per_colour(_edge))
    CASES[f"per-colour {_edge} nm"] = dict(imperfections=_shifts)
    CASES[f"per-colour {_edge} nm (gain+tilt+shift)"] = dict(
        imperfections=_shifts, _fit=FitOptions(nuisances=("gain", "tilt", "shift")))
    CASES[f"per-colour {_edge} nm (position nuisance)"] = dict(
        imperfections=_shifts, _fit=FitOptions(nuisances=("position",)))
    CASES[f"per-colour {_edge} nm (common term + position nuisance)"] = dict(
        imperfections=_shifts, _sensor=_position_term(_edge * u.nm),
        _fit=FitOptions(nuisances=("position",)))
    CASES[f"per-colour {_edge} nm (position term)"] = dict(
        imperfections=_shifts, _sensor=_position_term(_per_colour(_edge)))
# A smooth pixel response along the dispersion, drawn per CFA colour and per frame
# (0.25 % RMS, FWHM 200 px: a low-frequency PRNU the flat does not hold), uncorrected and
# fitted by the "response" nuisance (a log-gain spline per channel, knots every 200 px);
# and that nuisance's cost on the clean frames.
_RIPPLE = Imperfections(color_response=0.0025, color_response_scale=200.0)
CASES["per-colour response 0.25 % on 200 px"] = dict(imperfections=_RIPPLE)
CASES["per-colour response 0.25 % on 200 px (response nuisance)"] = dict(
    imperfections=_RIPPLE, _fit=FitOptions(nuisances=("response",)))
CASES["clean (response nuisance)"] = dict(_fit=FitOptions(nuisances=("response",)))
WRONG_PATTERNS = ("GRBG", "GBRG", "BGGR")


def simulate(sensor, truth, seed, **kwargs):
    return simulate_bayer_frame(sensor, truth, KAI11002, n_rows=N_ROWS, seed=seed,
                                temperature=3200 * u.K, **kwargs).ccd


def knee_frame(ccd, above, fill_fraction=0.9, detector=KAI11002, linear_to_top=False):
    """``ccd`` (counts linear in the light) through a response that is linear up to a
    knee K and compresses smoothly above it, ``K + s tanh((c - K) / s)`` (slope 1 and no
    kink at K), with ``SATURATE`` written ``above`` (a fraction) over K and the pixels
    there and above clipped to it: a header's saturation above where the sensor stops
    being linear. s = 1.2 ``above`` K (2.7 % of the signal lost where it reads
    SATURATE), and the brightest pixels' linear counts (``fill_fraction`` of the well)
    are where the response reaches SATURATE, as in a frame exposed to the header's
    limit. ``linear_to_top``: ``LINLIMIT = SATURATE`` declared (every pixel below
    SATURATE used, as before the extraction excluded the top 5 %)."""
    from astropy.nddata import CCDData

    soft = 1.2 * above  # (in units of K)
    top = 1.0 + soft * np.arctanh(above / soft)  # linear counts reading SATURATE (K = 1)
    knee = fill_fraction * detector.well_depth / detector.gain / top
    data = np.asarray(ccd.data, dtype=float)
    out = np.where(data > knee, knee * (1 + soft * np.tanh((data / knee - 1) / soft)), data)
    saturate = float(np.floor((1 + above) * knee))
    meta = ccd.meta.copy()
    meta["SATURATE"] = saturate
    if linear_to_top:
        meta["LINLIMIT"] = saturate
    return CCDData(np.minimum(np.rint(out), saturate), unit=ccd.unit, meta=meta)


def frame_seeds(n_frames, seed, reference=REFERENCE):
    """The true solutions and noise seeds: the same for every case, so that cases differ
    only by what they add (their difference from the clean case is the effect itself)."""
    rng = np.random.default_rng(seed)
    return (distorted_solutions(n_frames, 4008, *reference, rng=rng),
            rng.integers(0, 2**31, n_frames))


def run_case(sensor, name, kwargs, n_frames, seed, clean=None):
    kwargs = dict(kwargs)
    setup = kwargs.pop("setup", None)
    options = {k: kwargs.pop(k) for k in ("fit", "lamp") if k in kwargs}
    if "_fit" in kwargs:
        options["fit"] = kwargs.pop("_fit")
    reference = REFERENCE
    if setup is not None:
        sensor, reference = SensorResponse.builtin(setup["sensor"]), setup["reference"]
    truths, seeds = frame_seeds(n_frames, seed, reference)
    fit_sensor = kwargs.pop("_sensor", lambda s: s)(sensor)
    above, top = kwargs.pop("_knee", None), kwargs.pop("_linear_to_top", False)
    response = (lambda ccd: ccd) if above is None else \
        (lambda ccd: knee_frame(ccd, above, linear_to_top=top))
    cal = ColorFractionCalibrator(fit_sensor, reference, **options)
    errors, predicted, warned, chi2_warned, failed, times = [], [], 0, 0, 0, []
    second_warned = 0
    for truth, s in zip(truths, seeds):
        ccd = response(simulate(sensor, truth, int(s), **kwargs))
        t0 = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ColorCalWarning)
            try:
                sol = cal.fit(ccd)
            except CalibrationError as exc:
                failed += 1
                print(f"    failed: {exc}")
                continue
        times.append(time.perf_counter() - t0)
        # (the once-per-process note on a built-in curve is about the session, not a frame)
        messages = [str(w.message) for w in caught if issubclass(w.category, ColorCalWarning)
                    and not issubclass(w.category, UncharacterisedSensorWarning)]
        warned += bool(messages)
        # (the second-order warning is given once per process and set-up; every
        # solution says it in its quality)
        second_warned += "second_order_light" in sol.quality
        chi2_warned += any("fits the data poorly" in m for m in messages)
        errors.append(velocity_zero_point(sol.wavelength(), truth).to_value(u.m / u.s))
        predicted.append(sol.rv_precision.to_value(u.m / u.s))
    errors, predicted = np.array(errors), np.array(predicted)
    n = errors.size
    mean, std, pred = errors.mean(), errors.std(ddof=1), predicted.mean()
    bias_ok = abs(mean) < 0.3 * pred + 3 * std / np.sqrt(n)
    scatter_ok = std / pred <= 1.2
    paired = ""
    if clean is not None and failed == 0 and len(clean) == n:
        diff = errors - clean
        paired = (f"  vs clean: mean {diff.mean():6.0f} ({diff.mean() / pred:+.2f} sigma) "
                  f"std {diff.std(ddof=1):6.0f}")
    print(f"  {name:56s} mean {mean:7.0f}  std {std:6.0f}  pred {pred:6.0f}  "
          f"std/pred {std / pred:5.2f}  bias ok: {'yes' if bias_ok else 'NO '}  "
          f"scatter ok: {'yes' if scatter_ok else 'NO '}  warned {warned}/{n} "
          f"(chi2 {chi2_warned}; 2nd order told {second_warned})  failed {failed}  "
          f"fit {np.median(times):.2f} s{paired}",
          flush=True)
    return errors


def run_patterns(sensor, n_frames, seed):
    truths, seeds = frame_seeds(n_frames, seed)
    cal = ColorFractionCalibrator(sensor, REFERENCE)
    for declared in WRONG_PATTERNS:
        named, last = 0, ""
        for truth, s in zip(truths, seeds):
            ccd = simulate(sensor, truth, int(s))
            ccd.meta["BAYERPAT"] = declared
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", ColorCalWarning)
                    cal.fit(ccd)
            except PatternMismatchError as exc:
                named += exc.fitting == "RGGB" and "--pattern RGGB" in str(exc)
                last = str(exc)
            except CalibrationError as exc:
                last = str(exc)
        print(f"  BAYERPAT {declared} on an RGGB frame: named RGGB in {named}/{n_frames} "
              f"frames; message: {last[:200]}")


def run_stack(sensor, n_trials, seed):
    """Four frames of one true solution, fitted one by one and jointly, ``n_trials``
    times: the stack's error against the single frames' (all four of each trial)."""
    truths, seeds = frame_seeds(n_trials, seed)
    rng = np.random.default_rng(seeds[0])
    cal = ColorFractionCalibrator(sensor, REFERENCE)
    single, stacked, pred_single, pred_stacked = [], [], [], []
    for truth in truths:
        frames = [simulate(sensor, truth, int(k)) for k in rng.integers(0, 2**31, 4)]
        for frame in frames:
            sol = cal.fit(frame)
            single.append(velocity_zero_point(sol.wavelength(), truth).to_value(u.m / u.s))
            pred_single.append(sol.rv_precision.to_value(u.m / u.s))
        sol = cal.fit(frames)
        stacked.append(velocity_zero_point(sol.wavelength(), truth).to_value(u.m / u.s))
        pred_stacked.append(sol.rv_precision.to_value(u.m / u.s))
    s1, s4 = np.std(single, ddof=1), np.std(stacked, ddof=1)
    ratio = s1 / s4
    err = ratio * np.sqrt(1 / (2 * (len(single) - 1)) + 1 / (2 * (len(stacked) - 1)))
    p_ratio = np.mean(pred_single) / np.mean(pred_stacked)
    print(f"  4 stacked frames ({n_trials} trials): std single {s1:.0f} m/s "
          f"({len(single)} fits), stacked {s4:.0f} m/s (mean {np.mean(stacked):.0f}); "
          f"ratio {ratio:.2f} +- {err:.2f} (target 2 within 15 %: "
          f"{'yes' if abs(ratio / 2 - 1) <= 0.15 else 'NO'}); predicted sigma "
          f"{np.mean(pred_single):.0f} -> {np.mean(pred_stacked):.0f} m/s, ratio "
          f"{p_ratio:.3f}; stacked std/pred {s4 / np.mean(pred_stacked):.2f}", flush=True)


def run_chi2_false_alarms(sensor, n_frames, seed):
    """How often the poor-fit warning fires on clean frames (target: at most 1 %)."""
    rng = np.random.default_rng(seed)
    truths = distorted_solutions(n_frames, 4008, rng=rng)
    seeds = rng.integers(0, 2**31, n_frames)
    cal = ColorFractionCalibrator(sensor, REFERENCE)
    fired, chi2, errors, predicted = 0, [], [], []
    for truth, s in zip(truths, seeds):
        ccd = simulate(sensor, truth, int(s))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ColorCalWarning)
            sol = cal.fit(ccd)
        fired += any("fits the data poorly" in str(w.message) for w in caught)
        chi2.append(sol.quality["reduced_chi2"])
        errors.append(velocity_zero_point(sol.wavelength(), truth).to_value(u.m / u.s))
        predicted.append(sol.rv_precision.to_value(u.m / u.s))
    std, pred = np.std(errors, ddof=1), np.mean(predicted)
    print(f"  {n_frames} clean frames (other seeds): chi-square warning {fired}/{n_frames} "
          f"({fired / n_frames:.1%}; target <= 1 %); reduced chi-square mean "
          f"{np.mean(chi2):.4f}, std {np.std(chi2, ddof=1):.4f}, max {np.max(chi2):.4f}, "
          f"limit {chi2_limit(sol.quality['dof']):.4f}; zero point mean "
          f"{np.mean(errors):.0f} m/s, std/pred {std / pred:.3f} "
          f"(+- {std / pred / np.sqrt(2 * (n_frames - 1)):.3f})")


def white_led(lam):
    """A white LED: the blue die's peak (450 nm) and the phosphor's broad band."""
    nm = lam.to_value(u.nm)
    return np.exp(-0.5 * ((nm - 450) / 10) ** 2) + 0.6 * np.exp(-0.5 * ((nm - 570) / 55) ** 2)


def filtered_halogen(lam):
    """A 3200 K-like halogen through a band-pass filter with 40-60 Å edges."""
    a = lam.to_value(u.AA)
    band = 1 / (1 + np.exp(-(a - 5500) / 40)) / (1 + np.exp((a - 6600) / 60))
    return (0.1 + 0.9 * band) * (a / 5000.0) ** 2


def fluorescent(lam):
    """A fluorescent tube: strong lines on a 2 % continuum."""
    a = lam.to_value(u.AA)
    out = np.full(a.shape, 0.02)
    for centre, height in ((4880, 0.5), (5461, 1.0), (5770, 0.3), (5791, 0.3), (6113, 0.6),
                           (6122, 0.4), (6500, 0.2)):
        out = out + height * np.exp(-0.5 * ((a - centre) / 5.0) ** 2)
    return out


def neon_like(lam):
    """An arc: 30 narrow lines (sigma 1.5 Å) of random heights on a 0.5 % continuum."""
    a = lam.to_value(u.AA)
    rng = np.random.default_rng(4)
    centres, heights = rng.uniform(4750, 6950, 30), rng.uniform(0.1, 1.0, 30)
    return 0.005 + (heights * np.exp(-0.5 * ((a[:, None] - centres) / 1.5) ** 2)).sum(axis=1)


def run_line_source_alarms(sensor, n_frames, seed):
    """How often the "line source" warning fires on noisy smooth lamps (target: at most
    1 %) and on line sources (target: always); 64-row frames, the smooth lamps filling 5 %
    of the well (noisy), the line sources 90 %; ``n_frames`` of the white LED and a fifth
    as many of the others."""
    from specutils_colorcal.simulate import synthetic_star

    star = synthetic_star(400, seed=3).photons()
    few = max(n_frames // 5, 1)
    lamps = {"white LED": (white_led, n_frames, 0.05),
             "halogen + band-pass": (filtered_halogen, few, 0.05),
             "absorption-line star": (star, few, 0.05),
             "fluorescent": (fluorescent, few, 0.9), "arc (30 lines)": (neon_like, few, 0.9)}
    cal = ColorFractionCalibrator(sensor, REFERENCE)
    for k, (name, (lamp, n, fill)) in enumerate(lamps.items()):
        rng = np.random.default_rng(seed + k)
        truths = distorted_solutions(n, 4008, rng=rng)
        fired, failed, fractions = 0, 0, []
        for truth, s in zip(truths, rng.integers(0, 2**31, n)):
            ccd = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=64, seed=int(s),
                                       lamp_spectrum=lamp, fill_fraction=fill).ccd
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", ColorCalWarning)
                try:
                    sol = cal.fit(ccd)
                except CalibrationError as exc:
                    failed += 1
                    fired += "emission-line" in str(exc)  # (a faint arc is refused)
                    continue
            fired += any("line source" in str(w.message) for w in caught)
            fractions.append(sol.quality["line_fraction"])
        top = f"{max(fractions):.4f}" if fractions else "-"
        print(f"  {name:22s} line-source warning {fired}/{n} ({fired / n:.1%})  "
              f"line_fraction max {top}  failed {failed}", flush=True)


def _failure_frames(sensor, truth, seed):
    """The frames a fit cannot take as they are (issue 23's table), each with the words
    its error must carry: (name, frame, sensor, reference, words)."""
    from astropy.nddata import CCDData

    base = dict(seed=seed, temperature=3200 * u.K)
    sim = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=N_ROWS, **base)
    data = np.asarray(sim.ccd.data, dtype=float)
    r, c = np.mgrid[:data.shape[0], :data.shape[1]]
    blob = np.exp(-0.5 * (((r - (N_ROWS - 1) / 2) / 2.0) ** 2 + ((c - 1500) / 2.0) ** 2))
    zero = CCDData(data + 20 * data.max() * blob, unit="adu", meta=sim.ccd.meta)
    narrow = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=N_ROWS, trace_sigma=0.6,
                                  trace_center=tilt(0.3), **base).ccd
    vertical = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=N_ROWS,
                                    dispersion_axis=0, **base).ccd
    cramped = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=20, trace_sigma=2.5,
                                   imperfections=Imperfections(scattered_light=0.02),
                                   **base).ccd
    kai = SensorResponse.builtin("kai11002-like")
    red = (7200.0 + 0.64 * np.arange(4008)) * u.AA
    common = dict(n_rows=N_ROWS, noise=False, temperature=3200 * u.K)
    first = simulate_bayer_frame(kai, red, KAI11002, **common).ccd
    second = simulate_bayer_frame(kai, red / 2, KAI11002, **common).ccd
    rng = np.random.default_rng(seed)
    electrons = (np.asarray(first.data) + 0.3 * np.asarray(second.data)) * KAI11002.gain
    noisy = (rng.poisson(electrons) + rng.normal(0.0, KAI11002.read_noise, electrons.shape))
    order2 = CCDData(np.rint(noisy / KAI11002.gain), unit="adu", meta=first.meta)
    return [("zero order on the trace", zero, sensor, REFERENCE, "compact source"),
            ("narrow trace 0.6 px tilted 0.3 deg", narrow, sensor, REFERENCE,
             "the trace is narrow"),
            ("vertical dispersion", vertical, sensor, REFERENCE, "dispersion_axis=0"),
            ("no room for sidebands + 2 % scatter", cramped, sensor, REFERENCE,
             "No background was subtracted"),
            ("second order 30 % (7200-9765 A, KAI)", order2, kai,
             [7200.0, float(red[-1].value)] * u.AA, "order-blocking")]


def run_failure_messages(sensor, seed):
    """Each frame a fit cannot take as it is: does the error name its cause (and drop
    the advice to widen search_range)?"""
    truth = distorted_solutions(1, 4008, seed=seed)[0]
    for name, ccd, frame_sensor, reference, words in _failure_frames(sensor, truth, seed):
        t0 = time.perf_counter()
        cal = ColorFractionCalibrator(frame_sensor, reference)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ColorCalWarning)
            try:
                sol = cal.fit(ccd)
                z = (velocity_zero_point(sol.wavelength(), truth) / sol.rv_precision
                     if frame_sensor is sensor else np.nan)
                text = (f"(converged: reduced chi-square {sol.quality['reduced_chi2']:.3g}, "
                        f"zero point {float(z):+.2f} sigma, {len(caught)} warning(s))")
            except CalibrationError as exc:
                text = str(exc)
        named = words in text and "widen search_range" not in text
        print(f"  {name:38s} cause named: {'yes' if named else 'NO '}  "
              f"({time.perf_counter() - t0:.0f} s)  {text[:160]}", flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--cases", default=None, help="comma-separated subset of the cases "
                        "(names as printed, or patterns, stack, chi2, lamps, failures)")
    parser.add_argument("--stack-trials", type=int, default=40,
                        help="trials of four frames each in the stacking study")
    parser.add_argument("--chi2-frames", type=int, default=100,
                        help="clean frames of the chi-square false-alarm study")
    parser.add_argument("--lamp-frames", type=int, default=100,
                        help="white-LED frames of the line-source false-alarm study")
    args = parser.parse_args()
    sensor = SensorResponse.builtin(SENSOR)
    print(f"{SENSOR}, 3200 K, KAI-11002 detector, 4008 x {N_ROWS} frames, "
          f"{args.frames} frames per case, no rows given")
    chosen = CASES if args.cases is None else {k: v for k, v in CASES.items()
                                               if k in args.cases.split(",")}
    clean = {}  # the clean case of each set-up
    for name, kwargs in chosen.items():
        setup = "red" if "setup" in kwargs else "default"
        errors = run_case(sensor, name, kwargs, args.frames, args.seed, clean.get(setup))
        if name in ("clean", "red set-up clean"):
            clean[setup] = errors
    if args.cases is None or "patterns" in args.cases:
        run_patterns(sensor, args.frames, args.seed)
    if args.cases is None or "stack" in args.cases:
        run_stack(sensor, args.stack_trials, args.seed + 200)
    if args.cases is None or "chi2" in args.cases:
        run_chi2_false_alarms(sensor, args.chi2_frames, args.seed + 300)
    if args.cases is None or "failures" in args.cases:
        run_failure_messages(sensor, args.seed + 500)
    if args.cases is None or "lamps" in args.cases:
        run_line_source_alarms(sensor, args.lamp_frames, args.seed + 400)


if __name__ == "__main__":
    main()
