"""The paper method's chi-square check: false alarms on clean frames, bad sensor files.

``method="paper"`` inverts each colour fraction of a 2x2 cell alone, then fits λ(x);
its misfit compares the cells' colour fractions with the sensor's at the fitted λ(x)
(two numbers per cell, their Poisson and read-noise covariance), the residual the
one-wavelength-per-cell approximation leaves on the noise-free cells of the same
solution removed. The warning fires above ``chi2_limit(dof) = 1 + 5 sqrt(2 / dof)``.

Printed per case: how often it warned, the reduced chi-square's mean, standard deviation
(against the ``sqrt(2 / dof)`` of a true chi-square) and maximum, the limit, and the
same frames' chi-square without the correction (the paper's own statistic, the weighted
fit's residuals in wavelength, would warn on bright clean frames). Clean frames: the
kai11002-like sensor (KAI-11002 detector, 6000 K lamp, 90 % of the well), the paper's
random distortion of λ(x) (crossover in the middle half), one seed per frame. Bad
sensor files: the frame's own curves with the green 2 % too high, or the red shifted
by 3 Å. Target: at most 1 % false alarms on clean frames.

Run: python benchmarks/paper_chi2.py [--frames 50] [--bad-frames 10]  (about 6 minutes)
"""

from __future__ import annotations

import argparse
import time
import warnings

import astropy.units as u
import numpy as np

import specutils_colorcal.paper.estimator as estimator
from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.exceptions import ColorCalWarning
from specutils_colorcal.fit.misfit import chi2_limit
from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame

REFERENCE = [4700, 7000] * u.AA
GEOMETRIES = ((1000, 16), (1000, 64), (4008, 64))  # columns x rows


def altered(sensor, color, *, scale=1.0, shift=0.0):
    """``sensor`` with one colour's QE scaled by ``scale`` and shifted by ``shift`` Å."""
    lam = sensor.wavelength.to_value(u.AA)
    qe = {c: sensor.qe_table(c) for c in sensor.colors}
    qe[color] = np.interp(lam, lam + shift, qe[color]) * scale
    return SensorResponse(sensor.wavelength, qe)


def uncorrected(fit):
    """Run ``fit()`` with the cell approximation's own residual left in the statistic."""
    original = estimator._cell_chi2

    def without(cells, sensor, model0, model, refit):
        return original(cells, sensor, model0, model, lambda counts: model)

    estimator._cell_chi2 = without
    try:
        return fit()
    finally:
        estimator._cell_chi2 = original


def run(label, true_sensor, used_sensor, n_columns, n_rows, n_frames, seed):
    cal = ColorFractionCalibrator(used_sensor, REFERENCE, method="paper")
    fired, chi2, raw = 0, [], []
    start = time.perf_counter()
    for i in range(n_frames):
        truth = distorted_solutions(1, n_columns, seed=seed + i,
                                    crossover_width=min(2000, n_columns // 2))[0]
        ccd = simulate_bayer_frame(true_sensor, truth, n_rows=n_rows,
                                   seed=seed + 10_000 + i).ccd
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ColorCalWarning)
            sol = cal.fit(ccd)
        fired += any("fits the data poorly" in str(w.message) for w in caught)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ColorCalWarning)
            raw.append(uncorrected(lambda: cal.fit(ccd)).quality["reduced_chi2"])
        chi2.append(sol.quality["reduced_chi2"])
    chi2, raw = np.array(chi2), np.array(raw)
    dof = sol.quality["dof"]
    print(f"  {label:<14} {n_columns}x{n_rows}: warned {fired}/{n_frames}; reduced "
          f"chi-square mean {chi2.mean():.4f}, std {chi2.std(ddof=1):.4f} (chi-square "
          f"{np.sqrt(2 / dof):.4f}), max {chi2.max():.4f}, limit {chi2_limit(dof):.4f} "
          f"(dof {dof}); uncorrected mean {raw.mean():.4f}, above the limit "
          f"{int(np.sum(raw > chi2_limit(dof)))}/{n_frames} "
          f"[{time.perf_counter() - start:.0f} s]", flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=50, help="clean frames per geometry")
    parser.add_argument("--bad-frames", type=int, default=10,
                        help="frames per bad sensor file and geometry")
    parser.add_argument("--seed", type=int, default=1000)
    args = parser.parse_args()
    sensor = SensorResponse.builtin("kai11002-like")
    print("clean frames (the sensor file matches the camera):")
    for n_columns, n_rows in GEOMETRIES:
        run("clean", sensor, sensor, n_columns, n_rows, args.frames, args.seed)
    print("bad sensor files:")
    for label, bad in (("green x 1.02", altered(sensor, "G", scale=1.02)),
                       ("red + 3 A", altered(sensor, "R", shift=3.0))):
        for n_columns, n_rows in GEOMETRIES:
            run(label, sensor, bad, n_columns, n_rows, args.bad_frames, args.seed)


if __name__ == "__main__":
    main()
