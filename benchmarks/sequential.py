"""Sequential-filter mode: precision with lamp drift, and Bayer vs filters at equal photons.

Part 1 - N simulated sets (default 20) of four broad overlapping filters
(`FilterSet.broadband`: B, G, R, I times a monochrome QE), 4008 columns x 64 rows,
the paper's random distortion, each filter exposed to ~90 % of the well, and the lamp
drifting by a random factor in [0.98, 1.02] in every exposure. Each set is calibrated
with the drift factors fitted (default) and with them fixed at 1. Printed:

* zero-point error c * mean(δλ/λ): mean, std, and |mean| < 3 std / sqrt(N)?
* the package's Cramér-Rao bound with the drift nuisances (per set, mean), and
  std / bound (target <= 1.15); the bound with the factors known, beside;
* drift factors: fitted - true, in units of their reported sigma (mean, std);
* drift fitting off: the zero-point bias (printed beside).

Part 2 - equal total photons: the package's own bound for a kai11002-like Bayer frame
(`ColorFractionCalibrator.cramer_rao_bound` on `simulate_bayer_frame(noise=False)`),
versus a monochrome sensor behind K filters whose K exposures together receive the
same lamp photons (each exposure 1/K of them): the kai11002-like R, G, B curves as
three filters, and the four broadband filters; with the drift fitted and known.

Run: python benchmarks/sequential.py [--sets 20] [--seed 2026]
"""

from __future__ import annotations

import argparse
import time
import warnings

import astropy.units as u
import numpy as np

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.calibrate.calibrator import velocity_zero_point
from specutils_colorcal.detector import KAI11002
from specutils_colorcal.exceptions import ColorCalWarning
from specutils_colorcal.sequential import sequential_cramer_rao_bound
from specutils_colorcal.sequential import FilterSet
from specutils_colorcal.simulate import (distorted_solutions, simulate_bayer_frame,
                                         simulate_sequential_frames)

N_PIX, N_ROWS = 4008, 64
REFERENCE = [4700, 7000] * u.AA


def drift_study(n_sets: int, seed: int) -> None:
    filters = FilterSet.broadband()
    rng = np.random.default_rng(seed)
    truths = distorted_solutions(n_sets, N_PIX, rng=rng)
    cal = ColorFractionCalibrator(filters, REFERENCE)
    zp, zp_off, bound, bound_known, pulls, times = [], [], [], [], [], []
    for i in range(n_sets):
        truth = truths[i]
        drift = rng.uniform(0.98, 1.02, len(filters.colors))
        sim = simulate_sequential_frames(filters, truth, KAI11002, n_rows=N_ROWS,
                                         drift=drift, rng=rng)
        obs = sim.observation()
        t0 = time.perf_counter()
        sol = cal.fit(obs, rows=sim.trace_rows)
        times.append(time.perf_counter() - t0)
        zp.append(velocity_zero_point(sol.wavelength(), truth).value)
        rel = drift / drift[0]
        for k, name in enumerate(filters.colors[1:], start=1):
            factor, sigma = sol.drift[name]
            pulls.append((factor - rel[k]) / sigma)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ColorCalWarning)  # poor fit expected
            off = cal.fit(obs, rows=sim.trace_rows, fit_drift=False)
        zp_off.append(velocity_zero_point(off.wavelength(), truth).value)
        expected = simulate_sequential_frames(filters, truth, KAI11002, n_rows=N_ROWS,
                                              drift=drift, noise=False).observation()
        b = sequential_cramer_rao_bound(cal, expected, truth, rows=sim.trace_rows,
                                        drift=drift)
        bound.append(b["rv_zero_point"].value)
        bound_known.append(sequential_cramer_rao_bound(
            cal, expected, truth, rows=sim.trace_rows, drift=drift,
            fit_drift=False)["rv_zero_point"].value)
    zp, zp_off, pulls = np.array(zp), np.array(zp_off), np.array(pulls)
    n = zp.size
    std = zp.std(ddof=1)
    b = float(np.mean(bound))
    print(f"Part 1: {n} sets of 4 broadband filters (B, G, R, I), {N_PIX} x {N_ROWS}, "
          f"lamp drift U(0.98, 1.02) per exposure; fit {1e3 * np.median(times):.0f} ms per set")
    print(f"  drift fitted : zero point mean {zp.mean():8.1f} m/s  std {std:8.1f} m/s  "
          f"|mean| < 3 std/sqrt(N) ({3 * std / np.sqrt(n):.1f})? "
          f"{abs(zp.mean()) < 3 * std / np.sqrt(n)}")
    print(f"                 bound with drift {b:8.1f} m/s   std / bound = {std / b:.3f} "
          f"(target <= 1.15)   [bound with drift known {np.mean(bound_known):.1f} m/s]")
    print(f"                 drift pulls (fitted - true) / sigma: mean {pulls.mean():+.2f}  "
          f"std {pulls.std(ddof=1):.2f}  ({pulls.size} factors)")
    print(f"  drift fixed  : zero point mean {zp_off.mean():8.1f} m/s  std "
          f"{zp_off.std(ddof=1):8.1f} m/s  mean |bias| {np.mean(np.abs(zp_off)):8.1f} m/s  "
          f"(= {np.mean(np.abs(zp_off)) / std:.1f} x the drift-fitted std)")


def equal_photons_table(seed: int) -> None:
    kai = SensorResponse.builtin("kai11002-like")
    truth = distorted_solutions(1, N_PIX, seed=seed)[0]
    bayer = simulate_bayer_frame(kai, truth, KAI11002, n_rows=N_ROWS, noise=False)
    cal = ColorFractionCalibrator(kai, REFERENCE)
    rows = bayer.trace_rows
    b_bayer = cal.cramer_rao_bound(bayer.ccd, truth, rows=rows)["rv_zero_point"].value
    total = float(np.sum(bayer.photons) * np.sum(bayer.profile[rows]))
    print(f"\nPart 2: equal total lamp photons ({total:.3g} photons in the trace window, "
          f"{N_PIX} x {N_ROWS}, KAI-11002 detector), Cramér-Rao bound on the zero point")
    print(f"  {'configuration':<44} {'exposures':>9} {'drift fitted':>13} {'drift known':>12}")
    print(f"  {'Bayer kai11002-like (one exposure)':<44} {1:>9} {'-':>13} {b_bayer:>10.1f} m/s")
    kai_rgb = FilterSet(kai.wavelength, {c: kai.qe_table(c) for c in ("B", "G", "R")},
                        name="kai11002-like R, G, B as filters")
    for label, filters in (("sequential: kai11002-like B, G, R as filters", kai_rgb),
                           ("sequential: broadband B, G, R, I", FilterSet.broadband())):
        k = len(filters.colors)
        sim = simulate_sequential_frames(filters, truth, KAI11002, n_rows=N_ROWS,
                                         photons=bayer.photons / k, noise=False)
        scal = ColorFractionCalibrator(filters, REFERENCE)
        fitted = sequential_cramer_rao_bound(scal, sim.observation(), truth, rows=rows)
        known = sequential_cramer_rao_bound(scal, sim.observation(), truth, rows=rows,
                                            fit_drift=False)
        print(f"  {label:<44} {k:>9} {fitted['rv_zero_point'].value:>9.1f} m/s "
              f"{known['rv_zero_point'].value:>8.1f} m/s")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=20)
    parser.add_argument("--seed", type=int, default=2026)
    args = parser.parse_args(argv)
    drift_study(args.sets, args.seed)
    equal_photons_table(args.seed)


if __name__ == "__main__":
    main()
