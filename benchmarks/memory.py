"""Peak memory of ``colorcal calibrate`` on a large frame, and the cost of odd files.

Writes, into a temporary directory,

* an 8000 x 6000 (columns x rows) uint16 Bayer frame with a simulated trace across
  its middle (`specutils_colorcal.simulate`, as ``cli_startup.py`` does for a
  4008 x 2672 frame), 96 MB of pixels;
* the same frame followed by 300 extra image HDUs (64 x 64 each);
* a 1-row-trace frame of 4008 x 2672 pixels and a sensor ECSV file whose ``#`` header
  is padded to 50 MB;

then runs, each in a fresh interpreter (``/usr/bin/time -v`` when present, else
``resource.getrusage(RUSAGE_CHILDREN)`` of a fresh wrapper process),

* ``colorcal calibrate FRAME --sensor kai11002-like --reference 4700,7000`` on the
  whole frame (the trace found), and with ``--rows A:B`` (the trace's rows only);
* the same whole-frame calibrate of the file with 300 extra HDUs;
* ``colorcal calibrate SMALL --sensor HUGE.ecsv ...`` (must be refused quickly);

and prints the peak resident memory and wall time of each against the target:
peak RSS <= 3 x the frame's bytes + 300 MB for the whole-frame calibrate. The data are
deleted afterwards.

Run from a checkout::

    python benchmarks/memory.py [--keep DIR] [--columns 8000 --rows 6000]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TRACE_ROWS = 64
MB = 1e6


def write_frame(path: Path, n_columns: int, n_rows: int, extra_hdus: int = 0) -> str:
    """Write the frame; return the ``--rows`` of its trace."""
    import numpy as np
    from astropy.io import fits

    from specutils_colorcal import SensorResponse
    from specutils_colorcal.detector import KAI11002
    from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame

    sensor = SensorResponse.builtin("kai11002-like")
    truth = distorted_solutions(1, n_columns, seed=3)[0]
    sim = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=TRACE_ROWS, seed=3)
    data = np.full((n_rows, n_columns), 100, dtype=np.uint16)
    y0 = (n_rows // 2 - TRACE_ROWS // 2) // 2 * 2
    data[y0:y0 + TRACE_ROWS] = np.clip(np.asarray(sim.ccd.data) + 100.0, 0, 65535)
    header = fits.Header({"BAYERPAT": "RGGB", "GAIN": KAI11002.gain, "RDNOISE": 30.0,
                          "BUNIT": "adu", "PEDESTAL": 100})
    hdus = [fits.PrimaryHDU(data, header)]
    hdus += [fits.ImageHDU(np.ones((64, 64), np.float32), name=f"EXTRA{i}")
             for i in range(extra_hdus)]
    fits.HDUList(hdus).writeto(path, overwrite=True)
    return f"{y0}:{y0 + TRACE_ROWS}"


def write_huge_sensor(path: Path, megabytes: int) -> None:
    from specutils_colorcal import SensorResponse

    small = path.with_name("small-sensor.ecsv")
    SensorResponse.builtin("kai11002-like").write(small, overwrite=True)
    text = small.read_text()
    line = "# " + "x" * 1022 + "\n"
    with open(path, "w") as fh:
        for _ in range(megabytes * 1024):
            fh.write(line)
        fh.write(text)


def measure(argv: list[str], env: dict, expect_ok: bool = True) -> tuple[float, float, str]:
    """(peak RSS in MB, wall time in s, last line of stderr) of ``argv`` in a fresh process."""
    start = time.perf_counter()
    if os.path.exists("/usr/bin/time"):
        result = subprocess.run(["/usr/bin/time", "-v", *argv], env=env, capture_output=True,
                                text=True)
        wall = time.perf_counter() - start
        found = re.search(r"Maximum resident set size \(kbytes\): (\d+)", result.stderr)
        peak = int(found.group(1)) * 1024 / MB
        stderr = result.stderr.split("\tCommand being timed")[0]
    else:  # a wrapper process whose only child is the command
        code = ("import resource, subprocess, sys; r = subprocess.run(sys.argv[1:]); "
                "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, "
                "file=sys.stderr); sys.exit(r.returncode)")
        result = subprocess.run([sys.executable, "-c", code, *argv], env=env,
                                capture_output=True, text=True)
        wall = time.perf_counter() - start
        lines = result.stderr.strip().splitlines()
        peak = int(lines[-1]) * 1024 / MB
        stderr = "\n".join(lines[:-1])
    if expect_ok and result.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed:\n{stderr}")
    if not expect_ok and result.returncode == 0:
        raise SystemExit(f"{' '.join(argv)} was expected to fail")
    lines = [s for s in stderr.strip().splitlines() if not s.startswith("Command exited")]
    last = lines[-1] if lines else ""
    return peak, wall, last


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--columns", type=int, default=8000)
    parser.add_argument("--rows", type=int, default=6000)
    parser.add_argument("--header-mb", type=int, default=50)
    parser.add_argument("--keep", default=None, help="write the files here and keep them")
    args = parser.parse_args()
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root))
    directory = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="cc-mem-"))
    directory.mkdir(parents=True, exist_ok=True)
    try:
        frame, many = directory / "frame.fits", directory / "many-hdus.fits"
        small, huge = directory / "small.fits", directory / "huge-sensor.ecsv"
        rows = write_frame(frame, args.columns, args.rows)
        write_frame(many, args.columns, args.rows, extra_hdus=300)
        write_frame(small, 4008, 2672)
        write_huge_sensor(huge, args.header_mb)
        frame_bytes = args.columns * args.rows * 2
        target = (3 * frame_bytes + 300e6) / MB
        cli = [sys.executable, "-m", "specutils_colorcal.cli", "calibrate"]
        opts = ["--sensor", "kai11002-like", "--reference", "4700,7000"]
        runs = [
            ("import astropy.units, astropy.io.fits, asdf (baseline)",
             [sys.executable, "-c", "import astropy.units, astropy.io.fits, asdf"], True),
            ("calibrate, whole frame (trace found)", cli + [str(frame)] + opts, True),
            (f"calibrate --rows {rows}", cli + [str(frame)] + opts + ["--rows", rows], True),
            ("calibrate, whole frame, 300 extra HDUs", cli + [str(many)] + opts, True),
            (f"calibrate --sensor (ECSV, {args.header_mb} MB header)",
             cli + [str(small), "--sensor", str(huge), "--reference", "4700,7000"], False),
        ]
        print(f"frame {args.columns} x {args.rows} uint16: {frame_bytes / MB:.0f} MB; "
              f"target for the whole-frame calibrate: peak RSS <= 3 x {frame_bytes / MB:.0f}"
              f" + 300 = {target:.0f} MB")
        results = {}
        for name, argv, ok in runs:
            peak, wall, last = measure(argv, env, expect_ok=ok)
            results[name] = peak
            note = f"   ({last[:70]})" if not ok else ""
            print(f"  {name:<52} peak RSS {peak:7.0f} MB   wall {wall:6.2f} s{note}")
        whole = results["calibrate, whole frame (trace found)"]
        print(f"target: whole-frame calibrate <= {target:.0f} MB: "
              f"{'met' if whole <= target else 'NOT met'} ({whole:.0f} MB, "
              f"{whole / target:.2f} x the target)")
    finally:
        if not args.keep:
            shutil.rmtree(directory, ignore_errors=True)


if __name__ == "__main__":
    main()
