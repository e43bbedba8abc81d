"""Filter-set design for the sequential-filter mode: the designed set against the
three-layer (Foveon) set and the broadband set, by bound and by Monte Carlo.

Set-up: a monochrome 4008 x 16 spectrum (Gaussian trace, 2 pixels sigma) from 4700 to
6500 Å - inside the 4000-6800 Å where the Sigma SD Merrill's layers were measured -, a
3200 K lamp, KAI-11002 electronics, the lamp drifting between exposures (the drift
fitted). Fair comparison: every set gets the same budget of 12 exposures, each filling
its brightest pixel to 90 % of the well (the 4-filter sets take 3 per filter, the
three Foveon layers used as filters 4 per filter), so the filters' absolute throughput
does not matter, only the shapes of the curves and their number.

Printed:

1. the bound on the velocity zero point of the set designed from the default catalogue
   (280 Gaussian, top-hat and edge filters), of the set designed from Gaussians only,
   of the Foveon layers as filters and of `FilterSet.broadband`, and the gains;
2. N simulated sequential observations (default 20 sets; the exposures of each filter
   co-added, a random lamp factor in [0.98, 1.02] per filter) of the designed set and
   of the Foveon set, calibrated with the drift fitted: zero-point std against the
   bound (95 % range for N sets), the whitened parameter error sqrt(mean δθᵀC⁻¹δθ / p)
   (the whole covariance, p = 4 numbers a set), the mean, and the gain std(Foveon) /
   std(designed) against the predicted gain;
3. the design for the paper's 4700-7000 Å (beyond the Foveon curves) against the
   broadband set.

Run: python benchmarks/filter_design.py [--sets 20] [--seed 2026]
"""

from __future__ import annotations

import argparse
import time

import astropy.units as u
import numpy as np
from astropy.nddata import CCDData
from scipy.stats import chi2
from scipy.stats import f as fdist

from specutils_colorcal import ColorFractionCalibrator
from specutils_colorcal.detector import KAI11002
from specutils_colorcal.fit.models import design_matrix
from specutils_colorcal.planner import make_setup
from specutils_colorcal.fit.zero_point import velocity_zero_point
from specutils_colorcal.sequential import (FilterSet, SequentialFilterObservation,
                                           default_catalogue, design_filter_set,
                                           foveon_filters)
from specutils_colorcal.sequential.design import filter_set_bound
from specutils_colorcal.simulate import distorted_solutions, simulate_sequential_frames

RANGE = [4700.0, 6500.0] * u.AA
PAPER_RANGE = [4700.0, 7000.0] * u.AA
LAMP = 3200 * u.K
N_PIX, N_ROWS, BUDGET = 4008, 16, 12


def trace_profile():
    """The simulator's cross-dispersion profile over the trace window."""
    sim = simulate_sequential_frames(FilterSet.broadband(), np.linspace(4700, 6500, 50) * u.AA,
                                     KAI11002, n_rows=N_ROWS, noise=False)
    return sim.profile[sim.trace_rows]


def observation(filters, truth, exposures, drift, rng):
    """``exposures`` simulated frames per filter, co-added (data and EXPTIME summed)."""
    sims = [simulate_sequential_frames(filters, truth, KAI11002, n_rows=N_ROWS, drift=drift,
                                       temperature=LAMP, rng=rng) for _ in range(exposures)]
    frames = []
    for k in range(len(filters.colors)):
        meta = dict(sims[0].frames[k].meta)
        meta["EXPTIME"] = sum(s.frames[k].meta["EXPTIME"] for s in sims)
        meta["SATURATE"] = exposures * meta["SATURATE"]
        meta["RDNOISE"] = np.sqrt(exposures) * meta["RDNOISE"]  # read noise of the sum
        frames.append(CCDData(sum(s.frames[k].data for s in sims), unit="adu", meta=meta))
    return SequentialFilterObservation(frames, filters=filters), sims[0].trace_rows


def monte_carlo(filters, setup, n_sets, seed):
    k = len(filters.colors)
    exposures = BUDGET // k
    bound = filter_set_bound(filters, setup.replace(exposures=exposures))
    B = design_matrix(setup.truth(), np.arange(N_PIX, dtype=float))
    inv = np.linalg.inv(bound.covariance)
    rng = np.random.default_rng(seed)
    truths = distorted_solutions(n_sets, N_PIX, *RANGE, rng=rng)
    cal = ColorFractionCalibrator(filters, RANGE)
    zp, white, times = [], [], []
    for i in range(n_sets):
        drift = rng.uniform(0.98, 1.02, k)
        obs, rows = observation(filters, truths[i], exposures, drift, rng)
        t0 = time.perf_counter()
        sol = cal.fit(obs, rows=rows)
        times.append(time.perf_counter() - t0)
        err = (sol.wavelength() - truths[i]).to_value(u.AA)
        theta = np.linalg.lstsq(B, err, rcond=None)[0]
        white.append(float(theta @ inv @ theta))
        zp.append(velocity_zero_point(sol.wavelength(), truths[i]).to_value(u.m / u.s))
    return {"bound": bound.zero_point, "zp": np.array(zp), "white": np.array(white),
            "fit_ms": 1e3 * float(np.median(times)), "exposures": exposures}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=20)
    parser.add_argument("--seed", type=int, default=2026)
    args = parser.parse_args(argv)
    profile = trace_profile()
    common = dict(lamp=LAMP, detector=KAI11002, profile=profile, n_pixels=N_PIX)
    setup = make_setup(RANGE, geometry="sequential", **common)
    foveon, broadband = foveon_filters(), FilterSet.broadband()
    compare = {"Foveon layers (sigma-sd-merrill)": foveon, "broadband B, G, R, I": broadband}

    print(f"1. Bounds, {RANGE[0].value:.0f}-{RANGE[1].value:.0f} Å, {LAMP:g} lamp, KAI-11002, "
          f"{N_PIX} x {N_ROWS} (trace sigma 2), drift fitted, {BUDGET} exposures per set")
    t0 = time.perf_counter()
    design = design_filter_set(default_catalogue(RANGE), 4, RANGE, exposures=BUDGET // 4,
                               compare=compare, **common)
    t_design = time.perf_counter() - t0
    gauss = design_filter_set(default_catalogue(RANGE, families=("gaussian",)), 4, RANGE,
                              exposures=BUDGET // 4, **common)
    print(f"   designed, all families ({design.evaluations} bounds, {t_design:.0f} s): "
          f"{', '.join(design.filters.colors)}")
    print(f"   designed, Gaussians only ({gauss.evaluations} bounds): "
          f"{', '.join(gauss.filters.colors)}")
    rows = [("designed 4 filters (all families)", design.comparison["designed"]),
            ("designed 4 filters (Gaussians only)", gauss.comparison["designed"])]
    rows += [(k, v) for k, v in design.comparison.items() if k != "designed"]
    fov = design.comparison["Foveon layers (sigma-sd-merrill)"]
    for label, value in rows:
        print(f"   {label:<38} {value:8.0f} m/s   Foveon / this = {fov / value:6.2f}")

    print(f"\n2. Monte Carlo: {args.sets} sets each, lamp drift U(0.98, 1.02) per filter, "
          "calibrated with the drift fitted")
    lo, hi = (float(np.sqrt(chi2.ppf(q, args.sets - 1) / (args.sets - 1)))
              for q in (0.025, 0.975))
    lo_w, hi_w = (float(np.sqrt(chi2.ppf(q, 4 * args.sets) / (4 * args.sets)))
                  for q in (0.025, 0.975))
    print(f"   95 % ranges at the bound: std/bound {lo:.2f}-{hi:.2f}, whitened "
          f"{lo_w:.2f}-{hi_w:.2f}")
    results = {}
    for i, (label, filters) in enumerate((("designed (all families)", design.filters),
                                          ("Foveon layers", foveon))):
        r = monte_carlo(filters, setup, args.sets, args.seed + i)
        results[label] = r
        std = r["zp"].std(ddof=1)
        white = float(np.sqrt(r["white"].mean() / 4))
        print(f"   {label:<24} {r['exposures']} exp/filter  bound {r['bound']:7.0f} m/s  "
              f"MC std {std:7.0f} m/s  std/bound {std / r['bound']:.3f}  whitened "
              f"{white:.3f}  mean {r['zp'].mean():+7.0f} m/s  fit {r['fit_ms']:.0f} ms")
    d, f = results["designed (all families)"], results["Foveon layers"]
    scale = np.sqrt(f["white"].mean() / d["white"].mean())
    dof = args.sets - 1
    f_lo, f_hi = (float(np.sqrt(fdist.ppf(q, dof, dof))) for q in (0.025, 0.975))
    print(f"   gain: predicted {f['bound'] / d['bound']:.2f} x; Monte Carlo from the "
          f"zero-point std {f['zp'].std(ddof=1) / d['zp'].std(ddof=1):.2f} x (a ratio of two "
          f"{args.sets}-set stds lies within x {f_lo:.2f}-{f_hi:.2f} of the truth, 95 %), "
          f"from the whitened errors {f['bound'] / d['bound'] * scale:.2f} x")

    print(f"\n3. The paper's range {PAPER_RANGE[0].value:.0f}-{PAPER_RANGE[1].value:.0f} Å "
          "(the Foveon layers do not cover it)")
    paper = design_filter_set(default_catalogue(PAPER_RANGE), 4, PAPER_RANGE,
                              exposures=BUDGET // 4,
                              compare={"broadband B, G, R, I": broadband}, **common)
    print(f"   designed: {', '.join(paper.filters.colors)}: {paper.bound.zero_point:.0f} m/s; "
          f"broadband {paper.comparison['broadband B, G, R, I']:.0f} m/s "
          f"(gain {paper.gain('broadband B, G, R, I'):.2f} x)")


if __name__ == "__main__":
    main()
