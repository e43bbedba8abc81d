"""Precision of the forward calibrator against the Cramér-Rao bound and the paper's estimator.

For each lamp (6000 K and 3200 K blackbodies) and sensor (kai11002-like; the measured
Nikon D5100 from colour-science when installed), N simulated raw Bayer frames
(4008 columns x 64 rows, Gaussian profile, the paper's random distortion, one
seed per frame) are calibrated. Printed per configuration:

* zero-point error (c * mean(δλ/λ)): mean, std, and |mean| < 3 std / sqrt(N)?
* the package's Cramér-Rao bound for that configuration, and std / bound (target <= 1.15)
* RMS of λ_fit - λ_true over all pixels vs the RMS predicted by the fit's covariance
  (target <= 1.3), and the predicted RMS vs the per-pixel scatter over the frames
  (target: within 20 %)
* the same frames with the smooth flux model (flux="smooth"), against its own bound;
* the same frames through the paper's estimator (method="paper"): bias, std, RMS.

Run: python benchmarks/precision.py [--frames 20] [--seed 2026]
"""

from __future__ import annotations

import argparse
import time
import warnings

import astropy.units as u
import numpy as np
from scipy.stats import chi2

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.calibrate.calibrator import velocity_zero_point
from specutils_colorcal.detector import KAI11002
from specutils_colorcal.exceptions import ColorCalWarning
from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame
from specutils_colorcal.fit import FitOptions

REFERENCE = [4700.0, 7000.0] * u.AA


def run(sensor, temperature, n_frames, seed, n_rows=64):
    rng = np.random.default_rng(seed)
    truths = distorted_solutions(n_frames, 4008, rng=rng)
    forward = ColorFractionCalibrator(sensor, REFERENCE)
    paper = ColorFractionCalibrator(sensor, REFERENCE, fit=FitOptions(method="paper"))
    smooth = ColorFractionCalibrator(sensor, REFERENCE, fit=FitOptions(flux="smooth"))
    out = {"zp": [], "zp_paper": [], "zp_smooth": [], "err": [], "err_paper": [],
           "err_smooth": [], "pred_rms": [], "rv_precision": [], "fit_s": []}
    bound = bound_smooth = None
    for i in range(n_frames):
        sim = simulate_bayer_frame(sensor, truths[i], KAI11002, n_rows=n_rows,
                                   temperature=temperature, rng=rng)
        if bound is None:
            expected = simulate_bayer_frame(sensor, truths[i], KAI11002, n_rows=n_rows,
                                            temperature=temperature, noise=False)
            bound = forward.cramer_rao_bound(expected.ccd, truths[i], rows=sim.trace_rows)
            bound_smooth = smooth.cramer_rao_bound(expected.ccd, truths[i],
                                                   rows=sim.trace_rows)
        t0 = time.perf_counter()
        sol = forward.fit(sim.ccd, rows=sim.trace_rows)
        out["fit_s"].append(time.perf_counter() - t0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ColorCalWarning)  # the paper's misfit is expected
            sol_p = paper.fit(sim.ccd, rows=sim.trace_rows)
        lam, lam_p = sol.wavelength(), sol_p.wavelength()
        lam_s = smooth.fit(sim.ccd, rows=sim.trace_rows).wavelength()
        out["zp_smooth"].append(velocity_zero_point(lam_s, truths[i]).to_value(u.m / u.s))
        out["err_smooth"].append((lam_s - truths[i]).to_value(u.AA))
        out["zp"].append(velocity_zero_point(lam, truths[i]).to_value(u.m / u.s))
        out["zp_paper"].append(velocity_zero_point(lam_p, truths[i]).to_value(u.m / u.s))
        out["err"].append((lam - truths[i]).to_value(u.AA))
        out["err_paper"].append((lam_p - truths[i]).to_value(u.AA))
        out["pred_rms"].append(np.sqrt(np.mean(sol.wavelength_uncertainty().to_value(u.AA)**2)))
        out["rv_precision"].append(sol.rv_precision.to_value(u.m / u.s))
    out = {k: np.asarray(v) for k, v in out.items()}
    out["bound"] = bound["rv_zero_point"].to_value(u.m / u.s)
    out["bound_smooth"] = bound_smooth["rv_zero_point"].to_value(u.m / u.s)
    return out


def report(name, r, n):
    zp, zpp = r["zp"], r["zp_paper"]
    std, stdp = zp.std(ddof=1), zpp.std(ddof=1)
    consistent = abs(zp.mean()) < 3 * std / np.sqrt(n)
    rms = np.sqrt(np.mean(r["err"] ** 2))
    rms_p = np.sqrt(np.mean(r["err_paper"] ** 2))
    pred = np.sqrt(np.mean(r["pred_rms"] ** 2))
    scatter = np.sqrt(np.mean(np.var(r["err"], axis=0, ddof=1)))
    print(f"\n{name}  ({n} frames; fit {1e3 * np.median(r['fit_s']):.1f} ms per frame)")
    print(f"  forward: zero point mean {zp.mean():8.1f} m/s  std {std:8.1f} m/s  "
          f"|mean| < 3 std/sqrt(N): {'yes' if consistent else 'NO'}")
    lo, hi = np.sqrt(chi2.ppf([0.025, 0.975], n - 1) / (n - 1))
    print(f"           Cramer-Rao bound {r['bound']:8.1f} m/s   std / bound = "
          f"{std / r['bound']:.3f}  (target <= 1.15; an estimator exactly at the bound "
          f"gives {lo:.2f}-{hi:.2f} with {n} frames, 95 %)")
    print(f"           rv_precision from fit covariance (mean) {r['rv_precision'].mean():8.1f} m/s")
    print(f"           RMS(fit - true) {rms:.4f} A  predicted {pred:.4f} A  ratio "
          f"{rms / pred:.3f} (target <= 1.3)")
    print(f"           per-pixel scatter over frames {scatter:.4f} A  vs predicted: "
          f"{scatter / pred - 1:+.1%} (target within 20 %)")
    zps = r["zp_smooth"]
    print(f"  smooth flux: zero point mean {zps.mean():8.1f} m/s  std {zps.std(ddof=1):8.1f} m/s"
          f"  bound {r['bound_smooth']:8.1f} m/s  std / bound = "
          f"{zps.std(ddof=1) / r['bound_smooth']:.3f}  RMS(fit - true) "
          f"{np.sqrt(np.mean(r['err_smooth'] ** 2)):.4f} A")
    print(f"  paper  : zero point mean {zpp.mean():8.1f} m/s  std {stdp:8.1f} m/s  "
          f"RMS(fit - true) {rms_p:.4f} A   (bias {zpp.mean() / (stdp / np.sqrt(n)):+.1f} "
          "sigma of the mean)")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--seed", type=int, default=2026)
    args = parser.parse_args(argv)
    configs = [("kai11002-like, 6000 K", "kai11002-like", 6000 * u.K),
               ("kai11002-like, 3200 K", "kai11002-like", 3200 * u.K)]
    try:
        SensorResponse.builtin("nikon-d5100")
        configs += [("nikon-d5100 (measured), 6000 K", "nikon-d5100", 6000 * u.K),
                    ("nikon-d5100 (measured), 3200 K", "nikon-d5100", 3200 * u.K)]
    except Exception as exc:  # noqa: BLE001
        print(f"(skipping the Nikon D5100: {exc})")
    for i, (name, sensor_name, temp) in enumerate(configs):
        sensor = SensorResponse.builtin(sensor_name)
        report(name, run(sensor, temp, args.frames, args.seed + i), args.frames)


if __name__ == "__main__":
    main()
