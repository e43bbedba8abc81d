"""Speed: calibrating a full 4008 x 2672 frame in memory vs ``frame.sum(axis=0)``.

Both are timed side by side in one run (best of several repeats, this machine is
shared and noisy); the target is calibration <= 20 x the plain column sum.

Run: python benchmarks/speed.py [--repeats 7]
"""

from __future__ import annotations

import argparse
import time

import astropy.units as u
import numpy as np

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.detector import KAI11002
from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame


def best_of(func, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        func()
        times.append(time.perf_counter() - t0)
    return min(times), float(np.median(times))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args(argv)
    sensor = SensorResponse.builtin("kai11002-like")
    truth = distorted_solutions(1, 4008, seed=7)[0]
    sim = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=2672, trace_center=1336.0,
                               trace_sigma=8.0, seed=8)
    ccd = sim.ccd
    rows = slice(1304, 1368)  # the 64-row trace
    frame = ccd.data
    print(f"frame {frame.shape[1]} x {frame.shape[0]} {frame.dtype} "
          f"({frame.nbytes / 2**20:.0f} MiB), trace rows {rows.start}:{rows.stop}")
    calibrator = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA)
    calibrator.fit(ccd, rows=rows)  # warm-up (imports, caches)
    t_sum, t_sum_med = best_of(lambda: frame.sum(axis=0), args.repeats)
    t_cal, t_cal_med = best_of(lambda: calibrator.fit(ccd, rows=rows), args.repeats)
    print(f"frame.sum(axis=0):  best {1e3 * t_sum:8.2f} ms   median {1e3 * t_sum_med:8.2f} ms")
    print(f"calibrator.fit():   best {1e3 * t_cal:8.2f} ms   median {1e3 * t_cal_med:8.2f} ms")
    print(f"ratio (best/best):  {t_cal / t_sum:.1f} x   (target <= 20 x)")
    print(f"ratio (median):     {t_cal_med / t_sum_med:.1f} x")


if __name__ == "__main__":
    main()
