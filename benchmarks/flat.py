"""Flat fielding: 1 % pixel-response non-uniformity (PRNU), with and without the flat.

N frames of one sensor with a fixed PRNU map (1 % Gaussian) are calibrated three ways:
the same scenes without PRNU, with PRNU and no flat, and with PRNU corrected by
``flat_correct_bayer`` using a master flat (the sum of 20 flat exposures of a
colourless lamp, whose colour levels differ per plane and are kept by the per-plane
normalisation). Printed: zero-point mean and std, and RMS(λ_fit - λ_true) over all
pixels and frames. Target: with the flat within 10 % of no-PRNU; without it worse.

Run: python benchmarks/flat.py [--frames 20]
"""

from __future__ import annotations

import argparse

import astropy.units as u
import numpy as np
from astropy.nddata import CCDData

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.bayer import cfa_labels, flat_correct_bayer
from specutils_colorcal.calibrate.calibrator import velocity_zero_point
from specutils_colorcal.detector import KAI11002
from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame

N_ROWS, N_PIX = 2672, 4008  # a full KAI-11002 frame: flats are normalised over all of it
TRACE = slice(1304, 1368)  # the 64-row trace


def master_flat(prnu, rng, n_exposures=20):
    levels = {"R": 0.55, "G1": 0.8, "G2": 0.8, "B": 0.45}  # a warm lamp: colour levels differ
    labels = cfa_labels("RGGB", prnu.shape)
    expected = np.zeros(prnu.shape)
    for letter, level in levels.items():
        expected[labels == letter] = level * KAI11002.well_depth
    expected *= prnu * n_exposures
    electrons = rng.poisson(expected) + rng.normal(0, KAI11002.read_noise * np.sqrt(n_exposures),
                                                   prnu.shape)
    return CCDData(electrons / KAI11002.gain, unit="adu", meta={"BAYERPAT": "RGGB"})


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--seed", type=int, default=44)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    sensor = SensorResponse.builtin("kai11002-like")
    cal = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA, detector=KAI11002)
    truths = distorted_solutions(args.frames, N_PIX, rng=rng)
    kw = dict(n_rows=N_ROWS, trace_center=1336.0, trace_sigma=8.0)
    # 1. The systematic error PRNU causes, alone: noise-free frames, a new PRNU map
    #    (sensor) each time, with and without the (noisy, measured) master flat.
    sys_noflat, sys_flat, photon = [], [], []
    zp_noflat, zp_flat = [], []
    for i in range(args.frames):
        prnu = 1.0 + 0.01 * rng.standard_normal((N_ROWS, N_PIX))
        flat = master_flat(prnu, rng)
        sim = simulate_bayer_frame(sensor, truths[i], KAI11002, noise=False,
                                   pixel_response=prnu, **kw)
        a = cal.fit(sim.ccd, rows=TRACE)
        b = cal.fit(flat_correct_bayer(sim.ccd, flat), rows=TRACE)
        sys_noflat.append(np.mean((a.wavelength() - truths[i]).to_value(u.AA) ** 2))
        sys_flat.append(np.mean((b.wavelength() - truths[i]).to_value(u.AA) ** 2))
        zp_noflat.append(velocity_zero_point(a.wavelength(), truths[i]).to_value(u.m / u.s))
        zp_flat.append(velocity_zero_point(b.wavelength(), truths[i]).to_value(u.m / u.s))
        photon.append(np.mean(a.wavelength_uncertainty().to_value(u.AA) ** 2))
    photon_rms = float(np.sqrt(np.mean(photon)))
    rows = [("PRNU, no flat", np.sqrt(np.mean(sys_noflat)), np.sqrt(np.mean(np.square(zp_noflat)))),
            ("PRNU, flat_correct_bayer", np.sqrt(np.mean(sys_flat)),
             np.sqrt(np.mean(np.square(zp_flat))))]
    zp_photon = float(np.mean([cal.fit(simulate_bayer_frame(sensor, truths[0], KAI11002,
                                                            noise=False, **kw).ccd,
                                       rows=TRACE).rv_precision.to_value(u.m / u.s)]))
    print(f"{args.frames} sensors with 1 % PRNU, kai11002-like, 6000 K, {N_PIX} x {N_ROWS} "
          f"frames, trace rows {TRACE.start}:{TRACE.stop}; master flat = 20 exposures")
    print(f"  photon noise alone: RMS(fit - true) {photon_rms:.4f} A, zero point "
          f"{zp_photon:.0f} m/s")
    for name, sys_rms, zp_rms in rows:
        total = np.hypot(photon_rms, sys_rms) / photon_rms
        zp_total = np.hypot(zp_photon, zp_rms) / zp_photon
        print(f"  {name:<26} PRNU error alone {sys_rms:.4f} A, zero point {zp_rms:6.0f} m/s"
              f"  -> precision {total:.3f} x (wavelength), {zp_total:.3f} x (zero point) "
              "that of a sensor without PRNU (target with flat <= 1.10)")
    # 2. End to end with photon noise (independent realisations, so the comparison
    #    carries the sampling noise of the frames).
    prnu = 1.0 + 0.01 * rng.standard_normal((N_ROWS, N_PIX))
    flat = master_flat(prnu, rng)
    results = {"no PRNU": [], "PRNU, no flat": [], "PRNU, flat_correct_bayer": []}
    for i in range(args.frames):
        clean = simulate_bayer_frame(sensor, truths[i], KAI11002, rng=rng, **kw)
        dirty = simulate_bayer_frame(sensor, truths[i], KAI11002, rng=rng,
                                     pixel_response=prnu, **kw)
        for key, ccd in (("no PRNU", clean.ccd), ("PRNU, no flat", dirty.ccd),
                         ("PRNU, flat_correct_bayer", flat_correct_bayer(dirty.ccd, flat))):
            sol = cal.fit(ccd, rows=TRACE)
            results[key].append(np.mean((sol.wavelength() - truths[i]).to_value(u.AA) ** 2))
    print(f"  end to end with photon noise ({args.frames} frames, one sensor):")
    for key, ms in results.items():
        print(f"    {key:<26} RMS(fit - true) {np.sqrt(np.mean(ms)):.4f} A")


if __name__ == "__main__":
    main()
