"""Start-up of the command line: ``colorcal calibrate`` on a full frame vs the imports
it cannot avoid.

Writes one full-size (4008 x 2672) simulated Bayer frame into a temporary directory,
then runs, side by side and alternately (so a busy machine slows both alike),

* ``python -c "import astropy.units, astropy.io.fits, asdf"`` (the baseline), and
* ``colorcal calibrate FRAME --sensor kai11002-like --reference 4700,7000 --rows A:B``
  (read only the trace's rows) and the same without ``--rows`` (the whole frame),

each ``--repeats`` times in a fresh interpreter, and prints the median wall times and
their ratios. The data are deleted afterwards.

Run from a checkout::

    python benchmarks/cli_startup.py [--repeats 5] [--keep DIR]

Target: ``colorcal calibrate`` <= 2 x the baseline (both ratios are printed).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

N_COLUMNS, N_ROWS, TRACE_ROWS = 4008, 2672, 64


def write_frame(directory: Path) -> tuple[str, str]:
    import numpy as np
    from astropy.io import fits

    from specutils_colorcal import SensorResponse
    from specutils_colorcal.detector import KAI11002
    from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame

    sensor = SensorResponse.builtin("kai11002-like")
    truth = distorted_solutions(1, N_COLUMNS, seed=3)[0]
    sim = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=TRACE_ROWS, seed=3)
    data = np.full((N_ROWS, N_COLUMNS), 100.0)
    y0 = N_ROWS // 2 - TRACE_ROWS // 2
    data[y0:y0 + TRACE_ROWS] = np.asarray(sim.ccd.data) + 100.0
    header = fits.Header({"BAYERPAT": "RGGB", "GAIN": KAI11002.gain, "RDNOISE": 30.0,
                          "BUNIT": "adu", "PEDESTAL": 100})
    path = directory / "frame.fits"
    fits.PrimaryHDU(np.clip(data, 0, 65535).astype(np.uint16), header).writeto(path)
    return str(path), f"{y0}:{y0 + TRACE_ROWS}"


def wall(argv: list[str], env: dict) -> float:
    start = time.perf_counter()
    result = subprocess.run(argv, env=env, capture_output=True, text=True)
    elapsed = time.perf_counter() - start
    if result.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed:\n{result.stderr}")
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--keep", default=None, help="write the frame here and keep it")
    args = parser.parse_args()
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root))
    directory = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="cc-start-"))
    directory.mkdir(parents=True, exist_ok=True)
    try:
        frame, rows = write_frame(directory)
        cli = [sys.executable, "-m", "specutils_colorcal.cli", "calibrate", frame,
               "--sensor", "kai11002-like", "--reference", "4700,7000"]
        runs = {
            "baseline (import astropy.units, astropy.io.fits, asdf)":
                [sys.executable, "-c", "import astropy.units, astropy.io.fits, asdf"],
            "colorcal calibrate --rows": cli + ["--rows", rows],
            "colorcal calibrate (whole frame)": cli,
        }
        times = {name: [] for name in runs}
        for _ in range(args.repeats):
            for name, argv in runs.items():
                times[name].append(wall(argv, env))
        base = statistics.median(times[next(iter(runs))])
        print(f"median wall time over {args.repeats} runs each, run alternately:")
        for name, values in times.items():
            t = statistics.median(values)
            print(f"  {name:<58} {t:6.2f} s   {t / base:5.2f} x baseline")
        for name in ("colorcal calibrate --rows", "colorcal calibrate (whole frame)"):
            ratio = statistics.median(times[name]) / base
            print(f"target: {name[9:]} <= 2 x baseline: "
                  f"{'met' if ratio <= 2 else 'NOT met'} ({ratio:.2f} x)")
    finally:
        if not args.keep:
            shutil.rmtree(directory, ignore_errors=True)


if __name__ == "__main__":
    main()
