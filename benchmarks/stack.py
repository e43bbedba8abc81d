"""Registered co-adds of short exposures: accuracy against the joint fit, speed, memory.

**Accuracy.** ``--frames`` (default 500) simulated short exposures of a 3200 K lamp
(Nikon D5100 curves, 400 columns x 80 rows, 2 e-/ADU, 6 e- read noise) whose trace
jitters by up to ±3 pixels across the slit, written as a SER video; 2 % of them are
bad (a third each: clouds - 35 % of the light; a satellite - a bright streak crossing the
trace at an angle, or a faint one along a column; the star out of the slit - the trace
25 rows away). ``stack_frames`` on the video (each
frame less a master bias) is calibrated; the frames it rejects are compared with the bad
ones. ``calibrator.fit`` of frames jointly with a measured background needs memory
growing as the square of their number (each frame's background error modes held over
all frames' columns: 45 GiB for 490 frames; past 4 GiB the fit is refused, naming the
remedies), so the comparison with the joint fit is made twice: on the first
``--joint-frames`` (default 40) good frames, stacked and fitted jointly with the default
background, and on every frame the stack added, stacked and fitted jointly with
``background="none"`` (bias-subtracted lamp frames have no background to measure; the
memory is then linear). Printed: the zero-point difference in units of the stack's sigma
(target < 1) and the ratio of the sigmas (target within 10 %); the full stack's sigma is
set beside the 40-frame joint fit's scaled by sqrt(N).

**Speed and memory.** A ``--columns`` x ``--rows`` (default 1936 x 1096, a
ZWO ASI290/462-class sensor) 16-bit SER video of ``--frames`` frames (2.1 GB at the
defaults) with a jittering trace; each run in a fresh interpreter: reading every frame
(``SerVideo.frame``, float64 CCDData) and ``stack_frames`` of the video. Printed: wall
times, their ratio (target <= 2), peak resident memory of the stack (target <= 3 x one
float64 frame + 300 MB). The files are deleted afterwards.

Run from a checkout::

    python benchmarks/stack.py [--frames 500] [--joint-frames 40] [--columns 1936 --rows 1096]
                               [--seed 2026]
                               [--skip-accuracy] [--skip-speed] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

MB = 2**20
_CHILD = r"""
import json, resource, sys, time
from specutils_colorcal.frames import read_ser, stack_frames
path, what = sys.argv[1], sys.argv[2]
start = time.perf_counter()
if what == "read":
    with read_ser(path) as video:
        for i in range(len(video)):
            video.frame(i)
    n = len(video)
else:
    result = stack_frames(path, keywords={"GAIN": 1.0, "RDNOISE": 3.0})
    n = result.n_combined
wall = time.perf_counter() - start
try:  # this process's own peak (ru_maxrss keeps the parent's across exec on Linux)
    with open("/proc/self/status") as status:
        peak = next(int(line.split()[1]) for line in status if line.startswith("VmHWM"))
except (OSError, StopIteration):
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"wall": wall, "n": n, "rss_mib": peak / 1024}))
"""


PEDESTAL = 100.0
_META = {"BAYERPAT": "RGGB", "GAIN": 2.0, "RDNOISE": 6.0, "SATURATE": 65535 - PEDESTAL}


def _accuracy(root: Path, n_frames: int, n_joint: int, seed: int) -> None:
    import astropy.units as u
    import numpy as np
    from astropy.nddata import CCDData

    from specutils_colorcal import ColorFractionCalibrator, SensorResponse
    from specutils_colorcal.detector import Detector
    from specutils_colorcal.extract import ExtractionOptions
    from specutils_colorcal.fit.zero_point import velocity_zero_point
    from astropy.io import fits

    from specutils_colorcal.frames import stack_frames, write_ser
    from specutils_colorcal.frames.calibration import frame_reducer
    from specutils_colorcal.simulate import simulate_bayer_frame

    sensor = SensorResponse.builtin("nikon-d5100")
    detector = Detector(gain=2.0, read_noise=6.0, well_depth=30000.0, bits=16)
    x = np.arange(400)
    truth = (4720.0 + 5.6 * x + 3e-4 * (x - 200.0) ** 2) * u.AA
    rng = np.random.default_rng(seed)
    n_bad = max(3, int(round(0.02 * n_frames)))
    bad = dict(zip(rng.choice(n_frames, n_bad, replace=False).tolist(),
                   ["clouds", "satellite", "out of the slit"] * n_bad))
    frames = []
    start = time.perf_counter()
    for i in range(n_frames):
        centre = 40.0 + rng.uniform(-3.0, 3.0)
        sim = simulate_bayer_frame(sensor, truth, detector, n_rows=80, trace_sigma=2.5,
                                   trace_center=centre, temperature=3200 * u.K,
                                   fill_fraction=0.05, seed=seed + i, pedestal=PEDESTAL)
        data = np.asarray(sim.ccd.data) + PEDESTAL  # as the camera records it
        kind = bad.get(i)
        if kind == "clouds":
            data = PEDESTAL + 0.35 * (data - PEDESTAL)
        elif kind == "satellite":  # a streak across the frame, one in three along a column
            if len([k for k in bad if bad[k] == "satellite" and k <= i]) % 3 == 1:
                column = int(rng.integers(20, 380))
                data[:, column:column + 3] += 400.0
            else:
                cols = np.arange(400)
                rows = np.rint(40 + rng.uniform(0.3, 1.0) * rng.choice([-1, 1])
                               * (cols - rng.integers(100, 300))).astype(int)
                keep = (rows >= 0) & (rows < 79)
                data[rows[keep], cols[keep]] += 3000.0
                data[rows[keep] + 1, cols[keep]] += 3000.0
        elif kind == "out of the slit":
            data = np.roll(data, 25, axis=0)
        frames.append(np.clip(np.rint(data), 0, 65535).astype(np.uint16))
    path = write_ser(root / "lamp.ser", frames, bit_depth=16)
    bias = root / "bias.fits"
    fits.PrimaryHDU(np.full(frames[0].shape, PEDESTAL),
                    fits.Header({"BAYERPAT": "RGGB", "BUNIT": "adu"})).writeto(bias)
    print(f"simulated {n_frames} frames in {time.perf_counter() - start:.1f} s "
          f"({n_bad} bad: {sorted(bad.items())})")
    cal = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA)
    reduce = frame_reducer(bias=bias)
    keywords = {"GAIN": 2.0, "RDNOISE": 6.0}
    start = time.perf_counter()
    result = stack_frames(path, keywords=keywords, reduce=reduce)
    t_stack = time.perf_counter() - start
    full = cal.fit(result.ccd)
    rejected = {int(str(name).split("[")[1].rstrip("]")): reason
                for name, reason in result.rejected}
    print(f"stack of all {n_frames}: {result.n_combined} added in {t_stack:.1f} s; "
          f"rejected {len(rejected)}: the bad frames named {len(set(rejected) & set(bad))} "
          f"of {len(bad)}, good frames rejected {len(set(rejected) - set(bad))}")
    for i, reason in sorted(rejected.items()):
        print(f"    frame {i:4d} ({bad.get(i, 'good')}): {reason}")
    # with the default background the joint fit's memory grows as the square of the
    # frames (each frame's background error modes over all columns): the first n_joint
    good = [i for i in range(n_frames) if i not in bad][:n_joint]
    part = [i for i in range(good[-1] + 1) if i not in bad]
    stacked = cal.fit(stack_frames(
        [CCDData(frames[i] - PEDESTAL, unit="adu", meta=_META) for i in part]).ccd)
    s_joint = _compare(f"the first {len(part)} good frames: stacked, and fitted jointly",
                       cal, stacked, [frames[i] for i in part])
    s_full = full.rv_precision.to_value(u.m / u.s)
    expected = s_joint * np.sqrt(len(part) / result.n_combined)
    truth_gap = velocity_zero_point(full.wavelength(), truth).to_value(u.m / u.s)
    print(f"all {result.n_combined} stacked: sigma {s_full:.1f} m/s, the joint fit's of "
          f"{len(part)} scaled by sqrt(N) {expected:.1f} m/s (ratio {s_full / expected:.3f}); "
          f"zero point - truth {truth_gap:.1f} m/s = {truth_gap / s_full:+.2f} sigma; "
          f"reduced chi-square {full.quality['reduced_chi2']:.3f}")
    # every frame the stack added, fitted jointly: without a background to measure (the
    # frames are bias-subtracted lamp frames) the joint fit's memory is linear in N
    added = [i for i in range(n_frames) if i not in rejected]
    flat = ColorFractionCalibrator(sensor, [4700, 7000] * u.AA,
                                   extraction=ExtractionOptions(background="none"))
    _compare(f"all {len(added)} frames the stack added, background 'none': stacked, and "
             "fitted jointly", flat, flat.fit(result.ccd), [frames[i] for i in added])


def _compare(title, cal, stacked, frames):
    """Fit ``frames`` jointly with ``cal``, print it beside the stack's solution and
    return the joint fit's sigma (m/s)."""
    import astropy.units as u
    from astropy.nddata import CCDData

    from specutils_colorcal.fit.zero_point import velocity_zero_point

    start = time.perf_counter()
    joint = cal.fit([CCDData(f - PEDESTAL, unit="adu", meta=_META) for f in frames])
    t_joint = time.perf_counter() - start
    s_stack = stacked.rv_precision.to_value(u.m / u.s)
    s_joint = joint.rv_precision.to_value(u.m / u.s)
    gap = velocity_zero_point(stacked.wavelength(), joint.wavelength()).to_value(u.m / u.s)
    print(f"{title} ({t_joint:.1f} s)")
    print(f"  sigma (zero point)    stack {s_stack:9.1f} m/s   joint {s_joint:9.1f} m/s   "
          f"ratio {s_stack / s_joint:.3f} (target 0.90-1.10)")
    print(f"  stack - joint         {gap:9.1f} m/s = {gap / s_stack:+.2f} sigma (target "
          "|.| < 1)")
    print(f"  reduced chi-square    stack {stacked.quality['reduced_chi2']:.3f}   joint "
          f"{joint.quality['reduced_chi2']:.3f}")
    return s_joint


def _child(path: Path, what: str) -> dict:
    out = subprocess.run([sys.executable, "-c", _CHILD, str(path), what], check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _speed(root: Path, n_frames: int, n_columns: int, n_rows: int, seed: int) -> None:
    import numpy as np

    from specutils_colorcal.frames import write_ser

    rng = np.random.default_rng(seed)
    rows = np.arange(n_rows, dtype=float)[:, None]
    spectrum = 2000.0 * (0.3 + np.sin(np.linspace(0.2, 2.9, n_columns)))[None, :]
    noise = rng.normal(0.0, 4.0, (n_rows, n_columns))

    def frames():
        for i in range(n_frames):
            centre = n_rows / 2 + rng.uniform(-3.0, 3.0)
            image = 100.0 + spectrum * np.exp(-0.5 * ((rows - centre) / 3.0) ** 2)
            yield np.clip(image + np.roll(noise, 7 * i, axis=1), 0, 65535).astype(np.uint16)

    start = time.perf_counter()
    path = write_ser(root / "video.ser", frames(), bit_depth=16)
    size = path.stat().st_size
    print(f"\nwrote {n_frames} frames of {n_columns} x {n_rows} ({size / 1e9:.2f} GB) in "
          f"{time.perf_counter() - start:.1f} s")
    read = [_child(path, "read") for _ in range(2)]
    stack = [_child(path, "stack") for _ in range(2)]
    t_read = min(r["wall"] for r in read)
    t_stack = min(s["wall"] for s in stack)
    frame_mib = n_columns * n_rows * 8 / MB
    target = 3 * frame_mib + 300
    rss = max(s["rss_mib"] for s in stack)
    print(f"  read every frame      {t_read:6.2f} s   (peak RSS "
          f"{max(r['rss_mib'] for r in read):.0f} MiB)")
    print(f"  stack_frames          {t_stack:6.2f} s   ratio {t_stack / t_read:.2f} "
          "(target <= 2)")
    print(f"  stack peak RSS        {rss:6.0f} MiB  (target <= 3 x {frame_mib:.1f} + 300 = "
          f"{target:.0f} MiB; the video is {size / MB:.0f} MiB)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=500)
    parser.add_argument("--columns", type=int, default=1936)
    parser.add_argument("--rows", type=int, default=1096)
    parser.add_argument("--joint-frames", type=int, default=40,
                        help="good frames fitted jointly for the comparison (default 40)")
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--skip-accuracy", action="store_true")
    parser.add_argument("--skip-speed", action="store_true")
    parser.add_argument("--keep", default=None, metavar="DIR",
                        help="write the videos here and keep them")
    args = parser.parse_args(argv)
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="stack-bench-"))
    root.mkdir(parents=True, exist_ok=True)
    try:
        if not args.skip_accuracy:
            _accuracy(root, args.frames, args.joint_frames, args.seed)
        if not args.skip_speed:
            _speed(root, args.frames, args.columns, args.rows, args.seed)
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
