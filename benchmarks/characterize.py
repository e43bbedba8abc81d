"""Closing the loop: characterise a sensor on spectrograph A, calibrate spectrograph B.

Spectrograph A (4500-7200 Angstrom over 3000 columns, 32 rows) observes a neon arc
(the built-in neon list, PSF sigma 1.3 px) and one 3200 K continuum exposure at 90 %
of the well, on the kai11002-like sensor (60,000 e-, 30 e-, 14 bit). The sensor is
characterised twice: from arc + continuum (relative QE) and from the arc alone (the
paper's arc-lines variant, colour fractions).

Spectrograph B has another dispersion (the paper's 4700-7000 Angstrom over 4008
columns, 64 rows, a 6000 K lamp at 90 % of the well, the paper's random distortion).
N frames of B are calibrated with the true response, the continuum-characterised
one and the arc-lines one. Printed per response: the zero-point (RV) error's mean
and standard deviation over the frames, the std's ratio to the true response's
(target <= 1.2), and the bias in units of the characterisation's own error budget.

The budget is the RV error that the characterisation's uncertainty alone causes:
K responses are redrawn within their errors (`CharacterizationResult.sample_responses`:
correlated spline coefficients and the arc solution's coefficients), the same M
frames are calibrated with each, and the spread over the draws of the mean RV error
is the 1-sigma budget (a fixed systematic of the characterisation, common to all
frames of B; a robust spread, 1.4826 MAD, because a few redrawn arc-lines responses
give wild solutions). The bias (mean over frames, minus the true response's mean on
the same frames) should lie within ~2 budgets.

Run: python benchmarks/characterize.py [--frames 20] [--draws 20] [--seed 2026]
"""

from __future__ import annotations

import argparse
import time
import warnings

import astropy.units as u
import numpy as np
from astropy.stats import mad_std

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.calibrate.calibrator import velocity_zero_point
from specutils_colorcal.characterize import characterize_sensor
from specutils_colorcal.detector import KAI11002
from specutils_colorcal.exceptions import CalibrationError, ColorCalWarning
from specutils_colorcal.lamps.linelists import line_list
from specutils_colorcal.simulate import (distorted_solutions, linear_reference,
                                         simulate_arc_frame, simulate_bayer_frame)

REFERENCE_B = [4700.0, 7000.0] * u.AA


def characterise(truth, seed):
    lam_a = linear_reference(3000, 4500 * u.AA, 7200 * u.AA)
    neon = line_list("neon")
    rng = np.random.default_rng(seed)
    arc = simulate_arc_frame(truth, lam_a, KAI11002, lines=neon["wavelength"].quantity,
                             intensities=rng.uniform(0.3, 1.0, len(neon)), psf_sigma=1.3,
                             n_rows=32, rng=rng)
    cont = simulate_bayer_frame(truth, lam_a, KAI11002, n_rows=32, temperature=3200 * u.K,
                                fill_fraction=0.9, rng=rng)
    t0 = time.perf_counter()
    full = characterize_sensor(arc.ccd, cont.ccd, line_list=neon,
                               lamp=3200 * u.K, reference=[4500, 7200] * u.AA)
    t1 = time.perf_counter()
    lines = characterize_sensor(arc.ccd, line_list=neon, reference=[4500, 7200] * u.AA)
    t2 = time.perf_counter()
    return full, lines, (t1 - t0, t2 - t1)


def fraction_errors(result, truth):
    lam = result.wavelength
    sel = (lam >= 4800 * u.AA) & (lam <= 6900 * u.AA)
    err = np.abs(result.fraction - truth.color_fraction(lam))[:, sel]
    z = err / result.fraction_uncertainty[:, sel]
    return err.max(), np.median(result.fraction_uncertainty[:, sel]), np.mean(z < 1), \
        np.mean(z < 2)


FAILED = {}


def calibrate(sensor, frames, truths, label=""):
    """RV zero-point error of each frame (NaN where the fit fails; failures counted)."""
    cal = ColorFractionCalibrator(sensor, REFERENCE_B)
    rv = []
    for sim, truth in zip(frames, truths):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ColorCalWarning)
                sol = cal.fit(sim.ccd, rows=sim.trace_rows)
        except CalibrationError:
            FAILED[label] = FAILED.get(label, 0) + 1
            rv.append(np.nan)
            continue
        rv.append(velocity_zero_point(sol.wavelength(), truth).to_value(u.m / u.s))
    return np.array(rv)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--budget-frames", type=int, default=5)
    ap.add_argument("--seed", type=int, default=2026)
    args = ap.parse_args(argv)
    truth = SensorResponse.builtin("kai11002-like")
    full, lines, times = characterise(truth, args.seed)
    print("Characterisation on spectrograph A (4500-7200 A / 3000 px, neon arc, 3200 K "
          "continuum at 90 % well, 1 exposure)")
    arc = full.arc_solution
    lam_a = linear_reference(3000, 4500 * u.AA, 7200 * u.AA)
    print(f"  arc solution (specreduce WavelengthCalibration1D): degree {arc.degree}, "
          f"{arc.n_lines}/{arc.n_detected} lines, RMS {arc.rms.to_value(u.AA):.4f} A; "
          f"max |λ - truth| {np.abs(arc.wavelength() - lam_a).max().to_value(u.AA):.4f} A")
    for name, res, t in (("continuum", full, times[0]), ("arc lines", lines, times[1])):
        emax, med, c1, c2 = fraction_errors(res, truth)
        print(f"  {name:10s}: max |F - F_true| (4800-6900 A) {emax:.5f}, median sigma(F) "
              f"{med:.5f}, coverage 1σ {c1:.2f} / 2σ {c2:.2f}, knot spacing "
              f"{res.smoothing['knot_spacing'].to_value(u.AA):g} A "
              f"({res.smoothing['criterion']}), {t:.1f} s")
    rng = np.random.default_rng(args.seed + 1)
    truths = distorted_solutions(args.frames, 4008, rng=rng)
    frames = [simulate_bayer_frame(truth, lam, KAI11002, n_rows=64, temperature=6000 * u.K,
                                   rng=rng) for lam in truths]
    print(f"\nCalibration of spectrograph B (4700-7000 A / 4008 px, 6000 K lamp, "
          f"{args.frames} distorted frames)")
    t0 = time.perf_counter()
    rv_true = calibrate(truth, frames, truths, "true")
    rv_full = calibrate(full.sensor, frames, truths, "continuum")
    rv_lines = calibrate(lines.sensor, frames, truths, "arc lines")
    t1 = time.perf_counter()
    m = args.budget_frames
    budgets = {}
    for name, res in (("continuum", full), ("arc lines", lines)):
        means = []
        for d in res.sample_responses(args.draws, seed=args.seed + 2):
            rv = calibrate(d, frames[:m], truths[:m], f"{name} draws")
            means.append(np.mean(rv[np.isfinite(rv)]) if np.isfinite(rv).any() else np.nan)
        means = np.asarray(means)
        means = means[np.isfinite(means)]
        # Robust spread (1.4826 MAD): a few redrawn responses give wild solutions.
        budgets[name] = float(mad_std(means))
        budgets[name + " std"] = float(np.std(means, ddof=1))
    t2 = time.perf_counter()
    std_true = np.nanstd(rv_true, ddof=1)
    print(f"  {'response':22s} {'mean RV err':>12s} {'std':>9s} {'std/true':>9s} "
          f"{'bias vs true':>13s} {'budget 1σ':>10s} {'bias/budget':>12s}")
    print(f"  {'true':22s} {rv_true.mean():10.1f} m/s {std_true:7.1f} {1.0:9.3f}")
    for name, rv in (("continuum", rv_full), ("arc lines", rv_lines)):
        bias = np.nanmean(rv - rv_true)
        std = np.nanstd(rv, ddof=1)
        print(f"  {'characterised: ' + name:22s} {np.nanmean(rv):10.1f} m/s {std:7.1f} "
              f"{std / std_true:9.3f} {bias:10.1f} m/s {budgets[name]:7.1f} m/s "
              f"{bias / budgets[name]:12.2f}")
    print(f"  (frame-to-frame std of the difference to the true response: continuum "
          f"{np.nanstd(rv_full - rv_true, ddof=1):.1f} m/s, arc lines "
          f"{np.nanstd(rv_lines - rv_true, ddof=1):.1f} m/s; standard error of a mean over "
          f"{args.frames} frames: {std_true / np.sqrt(args.frames):.1f} m/s)")
    print(f"  budget = 1.4826 MAD over draws of the mean RV error of {m} frames (plain std: "
          f"continuum {budgets['continuum std']:.1f} m/s, arc lines "
          f"{budgets['arc lines std']:.1f} m/s)")
    print(f"  failed fits (ConvergenceError etc.): {FAILED or 'none'}")
    print(f"  calibrations {t1 - t0:.1f} s, budget ({args.draws} draws x {m} frames x 2) "
          f"{t2 - t1:.1f} s")


if __name__ == "__main__":
    main()
