"""The planner's predictions against Monte-Carlo calibrations of simulated frames.

For three measured cameras of different makers (Canon EOS 5D Mark III, Sony ILCE-7M3,
Nikon D850: built-in sensors from rawtoaces-data) and two lamps (3200 K and 6000 K
blackbodies), `predict_precision` predicts the bound on the velocity zero point and on
λ at every pixel for a 4008 x 64 raw Bayer frame (Gaussian trace of 8 pixels sigma,
KAI-11002 electronics, the brightest pixel at 90 % of the well). N frames (default 20)
of that set-up, each with the paper's random distortion and its own noise, are
simulated (`simulate_bayer_frame`) and calibrated with the per-position and the
smooth flux model. Printed side by side per configuration and flux model:

* the predicted zero-point bound, and the calibrator's own bound on the simulated
  noise-free frame (`ColorFractionCalibrator.cramer_rao_bound`): the same number;
* the zero-point standard deviation over the frames, std / predicted and the 95 %
  range of that ratio for an estimator exactly at its bound with N frames;
* the whitened parameter error sqrt(mean δθᵀ C⁻¹ δθ / p): the prediction of the whole
  covariance of λ(x) (hence of σ(λ) at every pixel) against the frames, which uses
  p = 4 numbers per frame and is therefore about twice as precise as the zero point
  alone (95 % range printed);
* RMS over the pixels of λ_fit - λ_true against the predicted RMS σ(λ).

Run: python benchmarks/planner.py [--frames 20] [--seed 2026]
"""

from __future__ import annotations

import argparse
import time

import astropy.units as u
import numpy as np
from scipy.stats import chi2

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.detector import KAI11002
from specutils_colorcal.fit.models import design_matrix
from specutils_colorcal.planner import predict_precision
from specutils_colorcal.fit.zero_point import velocity_zero_point
from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame
from specutils_colorcal.fit import FitOptions

CAMERAS = ("canon-eos-5d-mark-iii", "sony-ilce-7m3", "nikon-d850")
LAMPS = (3200 * u.K, 6000 * u.K)
REFERENCE = [4700.0, 7000.0] * u.AA
N_PIX, N_ROWS = 4008, 64
FLUX = ("per-position", "smooth")


def study(name: str, temperature, n_frames: int, seed: int) -> dict:
    """Predict, then simulate and calibrate ``n_frames`` frames of one configuration."""
    sensor = SensorResponse.builtin(name)
    rng = np.random.default_rng(seed)
    truths = distorted_solutions(n_frames, N_PIX, rng=rng)
    expected = simulate_bayer_frame(sensor, truths[0], KAI11002, n_rows=N_ROWS,
                                    temperature=temperature, noise=False)
    rows = expected.trace_rows
    t0 = time.perf_counter()
    prediction = predict_precision(sensor, REFERENCE, lamp=temperature, detector=KAI11002,
                                   profile=expected.profile[rows], n_pixels=N_PIX)
    predict_s = time.perf_counter() - t0
    out = {"prediction": prediction, "predict_s": predict_s}
    x = np.arange(N_PIX, dtype=float)
    B = design_matrix(prediction.setup.truth(), x)
    for flux in FLUX:
        cal = ColorFractionCalibrator(sensor, REFERENCE, fit=FitOptions(flux=flux))
        own = cal.cramer_rao_bound(expected.ccd, truths[0], rows=rows)
        bound = prediction.bounds[flux]
        inv = np.linalg.inv(bound.covariance)
        zp, whitened, rms = [], [], []
        frame_rng = np.random.default_rng(seed + 1)
        for i in range(n_frames):
            sim = simulate_bayer_frame(sensor, truths[i], KAI11002, n_rows=N_ROWS,
                                       temperature=temperature, rng=frame_rng)
            sol = cal.fit(sim.ccd, rows=rows)
            err = (sol.wavelength() - truths[i]).to_value(u.AA)
            zp.append(velocity_zero_point(sol.wavelength(), truths[i]).to_value(u.m / u.s))
            theta = np.linalg.lstsq(B, err, rcond=None)[0]
            whitened.append(float(theta @ inv @ theta))
            rms.append(np.sqrt(np.mean(err**2)))
        out[flux] = {"bound": bound.zero_point,
                     "own": own["rv_zero_point"].to_value(u.m / u.s),
                     "zp": np.array(zp), "whitened": np.array(whitened),
                     "rms": float(np.sqrt(np.mean(np.square(rms)))),
                     "rms_pred": float(np.sqrt(np.mean(bound.wavelength_sigma**2)))}
    return out


def _interval(dof: int) -> tuple[float, float]:
    """95 % range of sqrt(chi2_dof / dof)."""
    return tuple(float(np.sqrt(chi2.ppf(q, dof) / dof)) for q in (0.025, 0.975))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--seed", type=int, default=2026)
    args = parser.parse_args(argv)
    n = args.frames
    p = 4
    lo_zp, hi_zp = _interval(n - 1)
    lo_w, hi_w = _interval(n * p)
    print(f"Planner vs Monte Carlo: {n} frames per configuration, {N_PIX} x {N_ROWS}, "
          f"Gaussian trace (sigma 8), KAI-11002 electronics, the paper's distortion")
    print(f"95 % ranges for an estimator at its bound: std/pred {lo_zp:.2f}-{hi_zp:.2f}, "
          f"whitened {lo_w:.2f}-{hi_w:.2f}\n")
    header = (f"{'camera':<22} {'lamp':>6} {'flux':<13} {'predicted':>10} {'own bound':>10} "
              f"{'MC std':>9} {'std/pred':>8} {'whitened':>8} {'RMS/pred':>8}")
    print(header)
    worst = []
    for seed_offset, name in enumerate(CAMERAS):
        for temperature in LAMPS:
            t0 = time.perf_counter()
            r = study(name, temperature, n, args.seed + 10 * seed_offset)
            for flux in FLUX:
                f = r[flux]
                std = f["zp"].std(ddof=1)
                white = float(np.sqrt(f["whitened"].mean() / p))
                worst.append((abs(std / f["bound"] - 1), abs(white - 1)))
                print(f"{name:<22} {temperature.to_value(u.K):>5.0f}K {flux:<13} "
                      f"{f['bound']:>8.0f} m/s {f['own']:>6.0f} m/s {std:>6.0f} m/s "
                      f"{std / f['bound']:>8.3f} {white:>8.3f} "
                      f"{f['rms'] / f['rms_pred']:>8.3f}")
            usable = r["prediction"].usable_fraction
            elapsed = time.perf_counter() - t0
            print(f"{'':<22} {'':>6} usable {100 * usable:.0f} % of the range; predicted "
                  f"in {1e3 * r['predict_s']:.0f} ms, configuration {elapsed:.0f} s")
    worst = np.array(worst)
    print(f"\nlargest |std/pred - 1| {worst[:, 0].max():.3f}; largest |whitened - 1| "
          f"{worst[:, 1].max():.3f} (target: within 0.15)")


if __name__ == "__main__":
    main()
