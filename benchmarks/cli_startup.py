"""Start-up of the command line: ``colorcal calibrate`` on a full frame vs the imports
it cannot avoid.

Writes one full-size (4008 x 2672) simulated Bayer frame into a temporary directory,
then runs, side by side and alternately (so a busy machine slows both alike),

* ``python -c "import astropy.units, astropy.io.fits, asdf"`` (the baseline),
* the baseline's imports with ``astropy.modeling`` and ``gwcs`` (the floor: a solution's
  λ(x) is an astropy model inside a gwcs, so no calibrate can start faster), and
* ``colorcal calibrate FRAME --sensor kai11002-like --reference 4700,7000 --rows A:B``
  (read only the trace's rows), the same without ``--rows`` (the whole frame), and the
  ``--rows`` run writing its solution (``--output``, the asdf plugins loaded),
* the minimal writer: a script importing the libraries ``calibrate --output`` uses
  (numpy, scipy, astropy, gwcs, asdf) that writes a 1-D gwcs to ASDF with asdf's own
  configuration (every installed plugin loaded, as any program using asdf has them),

each ``--repeats`` times in a fresh interpreter, and prints the median wall times and
their ratios. With ``--against CHECKOUT`` the calibrate runs are also made with another
checkout's package (e.g. the main branch's), alternately with this one's, for a before /
after side by side. The data are deleted afterwards.

Run from a checkout::

    python benchmarks/cli_startup.py [--repeats 5] [--keep DIR] [--against CHECKOUT]

Targets: ``colorcal calibrate`` <= 2 x the baseline, with ``--rows`` and on the whole
frame; ``calibrate --rows --output`` <= 1 x the minimal writer (a whole calibration
that writes its solution starts no slower than writing a gwcs at all). The ratios are
printed.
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

#: The minimal writer: the libraries of ``calibrate --output``, a 1-D gwcs, asdf as is.
MINIMAL_WRITER = """
import sys
import numpy, scipy.linalg, scipy.interpolate, scipy.special
import astropy.units as u, astropy.io.fits, astropy.table
import asdf
from astropy.modeling import models
from gwcs import coordinate_frames as cf
from gwcs.wcs import WCS

wcs = WCS(forward_transform=models.Chebyshev1D(3, c0=5850.0, c1=-1150.0, c2=0.6,
                                               domain=(0, 4007)),
          input_frame=cf.CoordinateFrame(1, ["PIXEL"], [0], unit=[u.pix], name="detector"),
          output_frame=cf.SpectralFrame(unit=[u.AA], name="world"))
asdf.AsdfFile({"wcs": wcs, "x": numpy.arange(4008.0)}).write_to(sys.argv[1])
"""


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


def wall(argv: list[str], env: dict, cwd: Path) -> float:
    start = time.perf_counter()  # (run in the data's directory: PYTHONPATH names the package)
    result = subprocess.run(argv, env=env, capture_output=True, text=True, cwd=cwd)
    elapsed = time.perf_counter() - start
    if result.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed:\n{result.stderr}")
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--keep", default=None, help="write the frame here and keep it")
    parser.add_argument("--against", default=None, metavar="CHECKOUT",
                        help="also run calibrate with this checkout's package")
    args = parser.parse_args()
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root))
    directory = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="cc-start-"))
    directory.mkdir(parents=True, exist_ok=True)
    try:
        frame, rows = write_frame(directory)
        cli = [sys.executable, "-m", "specutils_colorcal.cli", "calibrate", frame,
               "--sensor", "kai11002-like", "--reference", "4700,7000"]
        output = ["--output", str(directory / "solution.asdf"), "--overwrite"]
        runs = {
            "baseline (import astropy.units, astropy.io.fits, asdf)":
                ([sys.executable, "-c", "import astropy.units, astropy.io.fits, asdf"], env),
            # what a solution needs at all: its lambda(x) is an astropy model in a gwcs
            "floor (the baseline + astropy.modeling, gwcs)":
                ([sys.executable, "-c", "import astropy.units, astropy.io.fits, asdf, "
                  "astropy.modeling, gwcs"], env),
            "colorcal calibrate --rows": (cli + ["--rows", rows], env),
            "colorcal calibrate (whole frame)": (cli, env),
            "colorcal calibrate --rows --output": (cli + ["--rows", rows] + output, env),
            "minimal writer (the same libraries, a 1-D gwcs to ASDF)":
                ([sys.executable, "-c", MINIMAL_WRITER, str(directory / "minimal.asdf")],
                 env),
        }
        if args.against:
            other = dict(os.environ, PYTHONPATH=str(Path(args.against).resolve()))
            for name in list(runs)[2:5]:
                runs[f"{name}, {Path(args.against).name}"] = (runs[name][0], other)
        times = {name: [] for name in runs}
        for _ in range(args.repeats):
            for name, (argv, run_env) in runs.items():
                times[name].append(wall(argv, run_env, directory))
        base = statistics.median(times[next(iter(runs))])
        print(f"median wall time over {args.repeats} runs each, run alternately:")
        for name, values in times.items():
            t = statistics.median(values)
            print(f"  {name:<58} {t:6.2f} s   {t / base:5.2f} x baseline")
        for name in ("colorcal calibrate --rows", "colorcal calibrate (whole frame)"):
            ratio = statistics.median(times[name]) / base
            floor = statistics.median(times[name]) / statistics.median(times[list(runs)[1]])
            print(f"target: {name[9:]} <= 2 x baseline: "
                  f"{'met' if ratio <= 2 else 'NOT met'} ({ratio:.2f} x; "
                  f"{floor:.2f} x the floor)")
        writer = [n for n in runs if n.startswith("minimal writer")][0]
        output_run = statistics.median(times["colorcal calibrate --rows --output"])
        ratio = output_run / statistics.median(times[writer])
        print(f"target: calibrate --rows --output <= 1 x the minimal writer: "
              f"{'met' if ratio <= 1 else 'NOT met'} ({output_run:.2f} s against "
              f"{statistics.median(times[writer]):.2f} s, {ratio:.2f} x)")
    finally:
        if not args.keep:
            shutil.rmtree(directory, ignore_errors=True)


if __name__ == "__main__":
    main()
