"""Self-calibrated radial velocities: a solar-type star through a drifting Bayer spectrograph.

Part 1 - the time series. 30 epochs (default) of a synthetic solar-type star
(`simulate.synthetic_star`: a 5800 K blackbody times 400 random absorption lines of
intrinsic depth 0.05-0.6 and FWHM 0.2-0.5 Å plus Hβ, Mg b, Na D and Hα, at a
line-spread FWHM of 1.4 Å), its barycentric velocity a sinusoid of 5 km/s amplitude,
observed with a KAI-11002-like Bayer sensor (4008 x 64 pixels, Gaussian trace σ = 8
rows) whose λ(x) takes a new random distortion of up to 1 Å at every epoch (the
paper's model, `simulate.distorted_solutions`). The star is exposed so that its
brightest pixel holds 50 % of the 60,000 e- well (a lamp is taken to 90 %). Headers
carry RA/DEC, DATE-OBS, EXPTIME and the site, so every frame is barycentric-corrected
(the simulated topocentric velocity is the true barycentric one less the correction).
The frames go through `rv.measure_rv_files` (one Dask task per frame, or ``--serial``).
Printed: the residuals about the truth (weighted mean and its error, RMS, chi-square)
against the median reported total error (target RMS <= 1.2 x); the same frames reduced
with one fixed wavelength solution - epoch 1's true λ(x), as a night-start arc would
give - and their RMS.

Part 2 - Monte Carlo of the calibration error. N frames (default 150), each with its own
distortion and noise: the self-calibrated RV minus the RV of the same spectrum on the
true λ(x) is the error the wavelength solution gives this star; its scatter against
the reported ``rv_err_calibration`` (target: within 20 %). Also the lines' error on
the true λ(x) against ``rv_err_lines``, and the bias of λ(x) from the star's lines:
the uniform and line-weighted zero-point errors (fit - truth) in units of their
reported errors, averaged over the frames.

Run: python benchmarks/self_calibration.py [--epochs 30] [--frames 150] [--seed 2026]
     [--serial] [--plot rv.png]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import astropy.units as u
import numpy as np
from astropy.nddata import StdDevUncertainty
from astropy.time import Time
from specutils import Spectrum

from specutils_colorcal import ColorFractionCalibrator, SensorResponse, write_bayer_frame
from specutils_colorcal.detector import KAI11002
from specutils_colorcal.fit.zero_point import C_M_S, velocity_zero_point
from specutils_colorcal.rv import (Template, apply_barycentric_correction, barycentric_correction,
                                   measure_radial_velocity, measure_rv_files, plot_rv_series)
from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame, synthetic_star

N_PIX, N_ROWS = 4008, 64
REFERENCE = [4700, 7000] * u.AA
FILL = 0.5                    # brightest pixel / full well for the star
AMPLITUDE, PERIOD = 5000.0, 11.3   # m/s, days
SITE = {"SITELAT": 28.7606, "SITELONG": -17.8792, "SITEELEV": 2396.0}
TARGET = {"RA": 101.2871, "DEC": -16.7161, "OBJECT": "synthetic solar-type star"}
EXPTIME = 900.0


def truth_velocity(t_jd, phase):
    return AMPLITUDE * np.sin(2 * np.pi * (t_jd - 2460300.0) / PERIOD + phase)


def on_wavelengths(spectrum, wavelength):
    return Spectrum(flux=spectrum.flux, spectral_axis=wavelength,
                    uncertainty=StdDevUncertainty(spectrum.uncertainty.array),
                    mask=spectrum.mask)


def time_series(args, sensor, star, template, cal):
    rng = np.random.default_rng(args.seed)
    truths = distorted_solutions(args.epochs, N_PIX, rng=rng)
    phase = rng.uniform(0, 2 * np.pi)
    starts = Time("2024-01-10T21:00:00") + np.sort(rng.uniform(0, 60, args.epochs)) * u.day
    with tempfile.TemporaryDirectory() as tmp:
        paths, v_true, sims = [], [], []
        for k in range(args.epochs):
            header = dict(TARGET, **SITE, EXPTIME=EXPTIME, **{"DATE-OBS": starts[k].isot})
            bc = barycentric_correction(header)
            v_bary = truth_velocity(bc.bjd_tdb, phase)
            bcv = bc.velocity.to_value(u.m / u.s)
            v_topo = (v_bary - bcv) / (1 + bcv / C_M_S)   # what the telescope sees
            sim = simulate_bayer_frame(sensor, truths[k], KAI11002, n_rows=N_ROWS,
                                       fill_fraction=FILL, exptime=EXPTIME * u.s,
                                       lamp_spectrum=star.photons(v_topo * u.m / u.s), rng=rng)
            sim.ccd.meta.update(header)
            paths.append(write_bayer_frame(sim.ccd, Path(tmp) / f"star{k:03d}.fits"))
            v_true.append(v_bary)
            sims.append((sim, bc))
        start = time.perf_counter()
        table = measure_rv_files(paths, calibrator=cal, template=template, serial=args.serial,
                                 rows=sims[0][0].trace_rows)
        elapsed = time.perf_counter() - start
    ok = np.array([s == "ok" for s in table["status"]])
    print(f"Part 1: {args.epochs} epochs, {int(ok.sum())} measured in {elapsed:.1f} s "
          f"({'serial' if args.serial else 'Dask'}); star at {FILL:.0%} of the "
          f"{KAI11002.well_depth:.0f} e- well in its brightest pixel")
    v_true = np.array(v_true)[ok]
    rv = np.asarray(table["rv"][ok], float)
    err = np.asarray(table["rv_err"][ok], float)
    res = rv - v_true
    w = 1 / err**2
    mean, mean_err = np.sum(w * res) / np.sum(w), 1 / np.sqrt(np.sum(w))
    rms = np.sqrt(np.mean(res**2))
    verdict = "consistent" if abs(mean) < 3 * mean_err else "NOT consistent"
    print(f"  self-calibrated: residual weighted mean {mean:8.1f} +- {mean_err:.1f} m/s "
          f"({abs(mean) / mean_err:.2f} sigma: {verdict} with zero)")
    print(f"  self-calibrated: RMS {rms:8.1f} m/s, median reported error "
          f"{np.median(err):.1f} m/s (lines {np.median(table['rv_err_lines'][ok]):.1f}, "
          f"calibration {np.median(table['rv_err_calibration'][ok]):.1f}); "
          f"RMS / median error {rms / np.median(err):.3f} (target <= 1.2); "
          f"chi2/N {np.mean((res / err) ** 2):.2f}")
    # the same frames with one fixed solution: epoch 1's true lambda(x) (a night-start arc)
    fixed = []
    for sim, bc in (s for s, good in zip(sims, ok) if good):
        solution = cal.fit(sim.ccd, rows=sim.trace_rows)
        result = measure_radial_velocity(on_wavelengths(solution.spectrum(), truths[0]),
                                         template)
        fixed.append(apply_barycentric_correction(result.rv, bc).to_value(u.m / u.s))
    fixed_res = np.array(fixed) - v_true
    print(f"  fixed solution (epoch 1): residual mean {np.mean(fixed_res):9.1f} m/s, RMS "
          f"{np.sqrt(np.mean(fixed_res**2)):9.1f} m/s, range {fixed_res.min():.0f} .. "
          f"{fixed_res.max():.0f} m/s")
    print(f"  RMS: self-calibrated {rms:.1f} m/s, fixed solution "
          f"{np.sqrt(np.mean(fixed_res**2)):.1f} m/s "
          f"({np.sqrt(np.mean(fixed_res**2)) / rms:.1f} x)")
    flags = sorted(set(",".join(table["flags"][ok]).split(",")) - {""}) or "none"
    print(f"  line-weighted zero point of the solutions: std "
          f"{np.std(table['zero_point_lines'][ok]):.0f} m/s (what self-calibration "
          f"corrected); flags: {flags}")
    if args.plot:
        fig = plot_rv_series(table, truth=lambda t: truth_velocity(t, phase))
        t = np.asarray(table["time"][ok], float)
        fig.axes[0].plot(t - np.floor(t.min()), np.array(fixed) / 1e3, "x", color="C3",
                         label="fixed solution (epoch 1's)")
        fig.axes[0].legend(loc="best", fontsize="small")
        fig.savefig(args.plot, dpi=100)
        print(f"  wrote {args.plot}")


def monte_carlo(args, sensor, star, template, cal):
    rng = np.random.default_rng(args.seed + 1)
    truths = distorted_solutions(args.frames, N_PIX, rng=rng)
    cal_err, cal_pred, line_err, line_pred, zp_pull, zpl_pull, q = [], [], [], [], [], [], []
    start = time.perf_counter()
    for i in range(args.frames):
        v = rng.uniform(-AMPLITUDE, AMPLITUDE)
        sim = simulate_bayer_frame(sensor, truths[i], KAI11002, n_rows=N_ROWS,
                                   fill_fraction=FILL,
                                   lamp_spectrum=star.photons(v * u.m / u.s), rng=rng)
        solution = cal.fit(sim.ccd, rows=sim.trace_rows)
        spec = solution.spectrum()
        result = measure_radial_velocity(spec, template, solution=solution)
        on_truth = measure_radial_velocity(on_wavelengths(spec, truths[i]), template)
        cal_err.append((result.rv - on_truth.rv).to_value(u.m / u.s))
        cal_pred.append(result.rv_err_calibration.to_value(u.m / u.s))
        line_err.append(on_truth.rv.to_value(u.m / u.s) - v)
        line_pred.append(on_truth.rv_err_lines.to_value(u.m / u.s))
        zp = velocity_zero_point(solution.wavelength(), truths[i]).to_value(u.m / u.s)
        zp_pull.append(zp / solution.rv_precision.to_value(u.m / u.s))
        dl = (solution.wavelength() - truths[i]).to_value(u.AA)
        zpl = C_M_S * np.sum(result.weights * dl / truths[i].to_value(u.AA))
        zpl_pull.append(zpl / cal_pred[-1])
        q.append(result.quality_factor)
    elapsed = time.perf_counter() - start
    n = args.frames
    scatter, predicted = np.std(cal_err, ddof=1), np.sqrt(np.mean(np.square(cal_pred)))
    ratio = scatter / predicted
    print(f"Part 2: {n} Monte-Carlo frames in {elapsed:.1f} s")
    print(f"  calibration error: scatter {scatter:.1f} m/s, reported rv_err_calibration "
          f"(RMS) {predicted:.1f} m/s, ratio {ratio:.3f} (target 0.8-1.2; a {n}-frame "
          f"scatter is itself uncertain by {100 / np.sqrt(2 * (n - 1)):.0f} %); "
          f"mean {np.mean(cal_err):.1f} m/s")
    print(f"  lines' error (on the true lambda): scatter {np.std(line_err, ddof=1):.1f} m/s, "
          f"reported rv_err_lines {np.sqrt(np.mean(np.square(line_pred))):.1f} m/s, "
          f"mean {np.mean(line_err):.1f} m/s; quality factor Q {np.median(q):.0f}")
    print(f"  bias of lambda(x) from the star's lines: uniform zero point "
          f"{np.mean(zp_pull):+.3f} +- {np.std(zp_pull, ddof=1) / np.sqrt(n):.3f} sigma "
          f"(pull std {np.std(zp_pull, ddof=1):.3f}), line-weighted "
          f"{np.mean(zpl_pull):+.3f} +- {np.std(zpl_pull, ddof=1) / np.sqrt(n):.3f} sigma "
          f"(pull std {np.std(zpl_pull, ddof=1):.3f})")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--serial", action="store_true")
    parser.add_argument("--plot", default=None)
    args = parser.parse_args()
    sensor = SensorResponse.builtin("kai11002-like")
    star = synthetic_star(400, seed=args.seed)
    template = Template.from_spectrum(star.template(), normalize=False)
    cal = ColorFractionCalibrator(sensor, REFERENCE)
    time_series(args, sensor, star, template, cal)
    monte_carlo(args, sensor, star, template, cal)


if __name__ == "__main__":
    main()
