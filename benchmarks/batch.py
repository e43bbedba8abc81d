"""Benchmark of `specutils_colorcal.batch.calibrate_files`: serial vs a local cluster.

Writes 64 full-size (4008 x 2672, uint16) Bayer FITS frames into a temporary
directory, calibrates them serially and on an embedded `distributed.LocalCluster`
of 2 worker processes, and prints the times (with and without the cluster start-up),
their ratio and the peak resident memory of each worker. The data are deleted
afterwards.

With ``--modes`` it times whole ``colorcal batch`` commands in the default mode (the
first frames timed, the rest here or on a cluster by their measured cost) against
``--serial`` and ``--n-workers N`` at 8, 128 and 1000 frames of 1000 x 64 and
4008 x 200 (``--sizes``, ``--mode-counts``); target: the default never more than 10 %
slower than the faster of the two::

    python benchmarks/batch.py --modes [--sizes 1000x64,4008x200] [--mode-counts 8,128,1000]

Run from a checkout::

    python benchmarks/batch.py [--frames 64] [--workers 2] [--repeats 3] [--keep DIR]

Targets: parallel >= 1.5 x faster than serial excluding start-up; < 2 GiB per worker.

With ``--break-even`` it measures instead what a user of ``colorcal batch`` waits for:
the whole command (start-up, frames, the cluster's start and shutdown) run as a new
process with ``--serial`` and with ``--n-workers N`` side by side, alternating, at a few
frame counts (``--counts 4,16,32,64``), fits a line (seconds against frames) to each,
and prints the frame count from which the cluster is faster: the break-even that
`specutils_colorcal.batch.plan.SERIAL_BELOW` is set from. It also counts the lines the
cluster's shutdown printed besides colorcal's own::

    python benchmarks/batch.py --break-even [--counts 4,16,32,64] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import astropy.units as u
import numpy as np
from astropy.io import fits

N_COLUMNS, N_ROWS, TRACE_ROWS = 4008, 2672, 64


def write_frames(directory: Path, n_frames: int, seed: int = 1) -> tuple[list[str], slice]:
    """Simulate one noiseless full-size frame and write ``n_frames`` noisy uint16 copies.

    Each copy gets its own shot and read noise (a Gaussian approximation drawn per
    frame), so every file is a valid, independent calibration input.
    """
    return write_small_frames(directory, n_frames, N_COLUMNS, N_ROWS, seed)


def _cli_batch(paths, rows, out: Path, mode: list[str]) -> tuple[float, list[str]]:
    """Wall time of one ``colorcal batch`` process and the stderr lines not colorcal's."""
    argv = [sys.executable, "-m", "specutils_colorcal.cli", "batch", *paths,
            "--sensor", "kai11002-like", "--reference", "4700,7000",
            "--rows", f"{rows.start}:{rows.stop}", "--output-dir", str(out), *mode]
    start = time.perf_counter()
    done = subprocess.run(argv, capture_output=True, text=True, env=dict(os.environ))
    elapsed = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"colorcal batch {' '.join(mode)} failed ({done.returncode}):\n"
                         f"{done.stdout}{done.stderr}")
    noise = [line for line in done.stderr.splitlines()
             if line.strip() and not line.startswith("colorcal:")]
    return elapsed, noise


def break_even(paths, rows, tmp: Path, counts: list[int], workers: int,
               repeats: int) -> None:
    """Serial against a local cluster, whole commands side by side at ``counts`` frames."""
    results = {n: {"serial": [], "cluster": []} for n in counts}
    noise_lines: list[str] = []
    load_before = os.getloadavg()[0]
    for r in range(repeats):
        for n in counts:
            for name, mode in (("serial", ["--serial"]),
                               ("cluster", ["--n-workers", str(workers)])):
                out = tmp / f"{name}-{n}-{r}"
                elapsed, noise = _cli_batch(paths[:n], rows, out, mode)
                results[n][name].append(elapsed)
                noise_lines += noise
                shutil.rmtree(out, ignore_errors=True)
                print(f"  pass {r + 1}: {n:3d} frames {name:<7} {elapsed:7.2f} s", flush=True)
    print(f"\ncolorcal batch, whole command ({workers} workers for the cluster), "
          f"median of {repeats} alternating passes (1-minute load average "
          f"{load_before:.1f} before, {os.getloadavg()[0]:.1f} after, on "
          f"{os.cpu_count()} cores):")
    print("frames   serial [s]   cluster [s]   serial / cluster")
    med = {name: np.array([np.median(results[n][name]) for n in counts])
           for name in ("serial", "cluster")}
    for i, n in enumerate(counts):
        print(f"{n:6d}   {med['serial'][i]:10.2f}   {med['cluster'][i]:11.2f}   "
              f"{med['serial'][i] / med['cluster'][i]:10.2f} x")
    n_arr = np.asarray(counts, dtype=float)
    (b_s, a_s), (b_c, a_c) = (np.polyfit(n_arr, med[k], 1) for k in ("serial", "cluster"))
    print(f"serial  ≈ {a_s:6.2f} s + {b_s:5.3f} s per frame")
    print(f"cluster ≈ {a_c:6.2f} s + {b_c:5.3f} s per frame (start, warm-up and shutdown "
          "in the constant)")
    if b_s > b_c:
        n_star = (a_c - a_s) / (b_s - b_c)
        print(f"break-even: the cluster is faster from {n_star:.1f} frames")
    else:
        print("break-even: none (the cluster is not faster per frame on this machine)")
    print(f"stderr lines of the cluster runs not from colorcal (shutdown noise): "
          f"{len(noise_lines)}")
    for line in noise_lines[:5]:
        print(f"  {line}")


def write_small_frames(directory: Path, n_frames: int, columns: int, rows: int,
                       seed: int = 1) -> tuple[list[str], slice]:
    """``n_frames`` noisy uint16 frames of ``columns`` x ``rows`` (the trace across the
    middle rows, its sigma an eighth of the rows up to 64 - 8 rows for the full-size
    frames, ``TRACE_ROWS`` / 8), each with its own shot and read noise."""
    from specutils_colorcal import SensorResponse
    from specutils_colorcal.detector import KAI11002
    from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame

    sensor = SensorResponse.builtin("kai11002-like")
    truth = distorted_solutions(1, columns, seed=seed)[0]
    sim = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=rows,
                               trace_sigma=min(rows, 64) / 8.0, seed=seed, noise=False)
    expected = np.asarray(sim.ccd.data, dtype=np.float32)
    sigma = np.sqrt(expected / KAI11002.gain
                    + (KAI11002.read_noise / KAI11002.gain) ** 2).astype(np.float32)
    header = fits.Header({k: v for k, v in sim.ccd.meta.items()})
    rng = np.random.default_rng(seed)
    paths = []
    for i in range(n_frames):
        noisy = expected + sigma * rng.standard_normal(expected.shape, dtype=np.float32)
        data = np.clip(np.rint(noisy), 0, KAI11002.max_adu).astype(np.uint16)
        header["DATE-OBS"] = f"2026-03-01T{i // 3600:02d}:{i // 60 % 60:02d}:{i % 60:02d}"
        path = directory / f"frame{i:04d}.fits"
        fits.PrimaryHDU(data, header).writeto(path)
        paths.append(str(path))
    return paths, sim.trace_rows


def modes(tmp: Path, sizes: list[tuple[int, int]], counts: list[int], workers: int,
          repeats: int) -> None:
    """Whole ``colorcal batch`` commands: the default mode against ``--serial`` and a
    local cluster of ``workers`` (``--n-workers``), at ``counts`` frames of each size,
    the median of ``repeats`` alternating passes (one from 1000 frames)."""
    print(f"colorcal batch, whole command, median of {repeats} alternating passes (one "
          f"from 1000 frames; 1-minute load average "
          f"{os.getloadavg()[0]:.1f} before, on {os.cpu_count()} cores)")
    print("frames  size        serial [s]  cluster [s]  default [s]  default / faster")
    worst = 0.0
    for columns, rows in sizes:
        directory = tmp / f"{columns}x{rows}"
        directory.mkdir(parents=True, exist_ok=True)
        paths, trace = write_small_frames(directory, max(counts), columns, rows)
        for n in counts:
            passes = {"serial": [], "cluster": [], "default": []}
            for _ in range(repeats if n < 1000 else 1):
                for name, mode in (("serial", ["--serial"]),
                                   ("cluster", ["--n-workers", str(workers)]),
                                   ("default", [])):
                    out = tmp / f"{name}-{columns}x{rows}-{n}"
                    passes[name].append(_cli_batch(paths[:n], trace, out, mode)[0])
                    shutil.rmtree(out, ignore_errors=True)
            times = {name: float(np.median(t)) for name, t in passes.items()}
            ratio = times["default"] / min(times["serial"], times["cluster"])
            worst = max(worst, ratio)
            print(f"{n:6d}  {columns}x{rows:<5d} {times['serial']:10.1f}  "
                  f"{times['cluster']:11.1f}  {times['default']:11.1f}  {ratio:10.2f} x",
                  flush=True)
        shutil.rmtree(directory, ignore_errors=True)
    print(f"worst default / faster: {worst:.2f} x (target <= 1.10: "
          f"{'met' if worst <= 1.10 else 'NOT met'}); load average after "
          f"{os.getloadavg()[0]:.1f}")


def main(argv=None) -> None:
    from specutils_colorcal import ColorFractionCalibrator, ExtractionOptions
    from specutils_colorcal.batch import calibrate_files

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=64)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3,
                        help="alternating serial and cluster passes")
    parser.add_argument("--keep", default=None, help="write the frames here and keep them")
    parser.add_argument("--break-even", action="store_true",
                        help="time whole 'colorcal batch' runs, serial vs cluster, at "
                        "--counts frames and print the break-even")
    parser.add_argument("--counts", default="4,16,32,64",
                        help="frame counts of --break-even (default 4,16,32,64)")
    parser.add_argument("--modes", action="store_true",
                        help="time whole 'colorcal batch' runs in the default mode, "
                        "--serial and --n-workers at --mode-counts frames of --sizes")
    parser.add_argument("--sizes", default="1000x64,4008x200",
                        help="frame sizes (columns x rows) of --modes")
    parser.add_argument("--mode-counts", default="8,128,1000",
                        help="frame counts of --modes (default 8,128,1000)")
    args = parser.parse_args(argv)
    counts = sorted({int(c) for c in args.counts.split(",")})
    if args.modes:
        tmp = Path(tempfile.mkdtemp(prefix="colorcal-bench-"))
        try:
            modes(tmp, [tuple(int(v) for v in size.split("x"))
                        for size in args.sizes.split(",")],
                  sorted({int(c) for c in args.mode_counts.split(",")}), args.workers,
                  args.repeats)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return
    if args.break_even:
        args.frames = max(counts)
        args.repeats = args.repeats if "--repeats" in (argv or sys.argv) else 2

    tmp = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="colorcal-bench-"))
    tmp.mkdir(parents=True, exist_ok=True)
    try:
        start = time.perf_counter()
        paths, rows = write_frames(tmp, args.frames)
        size = sum(Path(p).stat().st_size for p in paths) / 2**30
        print(f"wrote {len(paths)} frames {N_COLUMNS} x {N_ROWS} uint16 ({size:.2f} GiB) in "
              f"{time.perf_counter() - start:.1f} s; trace rows {rows.start}:{rows.stop}")
        if args.break_even:
            break_even(paths, rows, tmp, counts, args.workers, args.repeats)
            return
        reference = [4700, 7000] * u.AA
        common = dict(calibrator=ColorFractionCalibrator(
            "kai11002-like", reference, extraction=ExtractionOptions(rows=rows)), overwrite=True)
        from specutils_colorcal.batch.run import Cluster, _warm_up

        # The machine is shared and noisy: alternate serial and cluster passes over the
        # same frames and compare medians. The cluster is started once (its start-up
        # and shutdown are timed apart); the serial process is warmed up like every
        # worker.
        _warm_up()
        start = time.perf_counter()
        cluster = Cluster(n_workers=args.workers)
        t_total_start = time.perf_counter() - start
        t_serial, t_cluster = [], []
        try:
            for r in range(args.repeats):
                start = time.perf_counter()
                serial = calibrate_files(paths, output_dir=tmp / "serial", serial=True,
                                         **common)
                t_serial.append(time.perf_counter() - start)
                start = time.perf_counter()
                parallel = calibrate_files(paths, output_dir=tmp / "cluster",
                                           client=cluster.client, **common)
                t_cluster.append(time.perf_counter() - start)
        finally:
            start = time.perf_counter()
            cluster.close()
            t_shutdown = time.perf_counter() - start
        for name, table in (("serial", serial), ("cluster", parallel)):
            bad = [r["file"] for r in table if r["status"] != "ok"]
            if bad:
                raise SystemExit(f"{name}: {len(bad)} frames failed, e.g. {bad[0]}")
        diff = np.abs(np.asarray(serial["zero_point"]) - np.asarray(parallel["zero_point"]))
        med_s, med_c = float(np.median(t_serial)), float(np.median(t_cluster))
        ratio = med_s / med_c
        n = len(paths)
        print(f"passes (serial, cluster alternating): {args.repeats}")
        print("serial   " + "  ".join(f"{t:6.2f} s" for t in t_serial)
              + f"   median {med_s:6.2f} s ({med_s / n * 1e3:.0f} ms/frame)")
        print("cluster  " + "  ".join(f"{t:6.2f} s" for t in t_cluster)
              + f"   median {med_c:6.2f} s  ({args.workers} workers, frames only)")
        print("ratio    " + "  ".join(f"{a / b:6.2f} x" for a, b in zip(t_serial, t_cluster)))
        print(f"speed-up (median serial / median cluster)  {ratio:5.2f} x  (target >= 1.5: "
              f"{'met' if ratio >= 1.5 else 'NOT met'})")
        print(f"cluster start-up {t_total_start:.2f} s, shutdown {t_shutdown:.2f} s; one batch "
              f"including both: {med_c + t_total_start + t_shutdown:.2f} s "
              f"({med_s / (med_c + t_total_start + t_shutdown):.2f} x serial)")
        per_task = float(np.median(parallel["elapsed"])) / float(np.median(serial["elapsed"]))
        print(f"median time per frame, cluster / serial  {per_task:5.2f}")
        peaks = {}
        for r in parallel:
            peaks[int(r["pid"])] = max(peaks.get(int(r["pid"]), 0.0), float(r["peak_rss"]))
        for pid, peak in sorted(peaks.items()):
            k = int(np.sum(np.asarray(parallel["pid"]) == pid))
            print(f"worker pid {pid}: {k} frames, peak RSS {peak:.0f} MiB "
                  f"(target < 2048: {'met' if peak < 2048 else 'NOT met'})")
        print(f"serial process peak RSS               {float(np.max(serial['peak_rss'])):.0f} MiB")
        print(f"max |zero point serial - cluster|     {diff.max():.3g} m/s")
        print(f"median RV precision                   "
              f"{float(np.median(parallel['rv_precision'])):.0f} m/s")
    finally:
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
