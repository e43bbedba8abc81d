"""The parts written by hand where a library could be expected: each against the library.

The measured reasons of the "written by hand" table in ``docs/architecture.rst``:

``driver``
    The damped Gauss-Newton driver (`specutils_colorcal.fit.lm`) against
    `scipy.optimize.least_squares` on the same fit: the per-position forward model of
    a 4008-column frame (64 rows given, no sidebands: the 4 λ parameters; 200 rows with
    sidebands: the 80 background modes of the sidebands as well), the
    same residuals and Jacobian (`~specutils_colorcal.fit.forward.ForwardProblem`), the
    variances frozen per IRLS round as the driver freezes them (scipy's solver re-run
    until no pixel's λ moves by 1e-7 Å, the driver's tolerance). Printed: processor
    time (best of ``--repeats``), rounds and function evaluations, and the largest
    difference of the two solutions' λ(x) and of their chi-squares.
``banded``
    The smooth-flux fit's step (`specutils_colorcal.fit.smooth_flux`: the flux block
    banded, eliminated by a banded Cholesky solve) against `numpy.linalg.solve` of the
    same system assembled dense (4008 x 200 frame, sidebands, knots every 16 pixels),
    wall time (median of 50); run it with ``OPENBLAS_NUM_THREADS=1`` (as ``colorcal``
    runs) and without.
``trace``
    Importing what `~specutils_colorcal.extract.trace.trace_start` needs (numpy)
    against importing specreduce's ``FitTrace``, each in a fresh interpreter (median
    of ``--repeats``), and the time of each start on a 4008 x 2672 frame.
``asdf``
    Writing a solution in a fresh interpreter with the package's plugin subset and
    C-YAML manifests (`specutils_colorcal.solution.plugins`) against the same tree
    written with asdf's own configuration (every installed plugin), median wall time.
``table``
    The uniform-grid interpolation of the paper's estimator (``_UniformTable``) against
    `numpy.interp` on a Monte-Carlo chunk (3 colours x 100 runs x 4008 locations).
``rows``
    `~specutils_colorcal.extract.profile.interp_rows` against a loop of `numpy.interp`
    over the rows of a 64-row trace window.
``cameras``
    The camera CSV reader (`specutils_colorcal.sensor.cameras`) against astropy's
    ``Table.read(format="ascii.csv")`` for one camera file, in a fresh interpreter.
``airvac``
    The air/vacuum conversion (`specutils_colorcal.lamps.linelists`) against specutils'
    ``vac_to_air``/``air_to_vac`` with the same formulas.

Run from a checkout: PYTHONPATH=. python benchmarks/hand_written.py [--cases
driver,banded,trace,asdf,table,rows,cameras,airvac] [--repeats 5]  (about 3 minutes)
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import astropy.units as u
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = [4700, 7000] * u.AA


def best_time(func, repeats):
    """(best processor time of ``repeats`` calls, the last result)."""
    times, out = [], None
    for _ in range(repeats):
        start = time.process_time()
        out = func()
        times.append(time.process_time() - start)
    return min(times), out


def fresh(code: str, repeats: int) -> float:
    """Median wall time of ``python -c code`` in a fresh interpreter (this checkout)."""
    return alternately([code], repeats)[0]


def alternately(codes: list[str], repeats: int) -> list[float]:
    """Median wall times of each ``python -c code``, run in turn ``repeats`` times (so
    that a busy machine slows all alike)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    times: list[list[float]] = [[] for _ in codes]
    for _ in range(repeats):
        for code, out in zip(codes, times):
            start = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], env=env, check=True,
                           capture_output=True)
            out.append(time.perf_counter() - start)
    return [statistics.median(t) for t in times]


# ------------------------------------------------------------------------- driver
def _problem_inputs(n_rows, sidebands):
    from specutils_colorcal import ColorFractionCalibrator, SensorResponse
    from specutils_colorcal.calibrate.prepare import prepare_input
    from specutils_colorcal.detector import KAI11002
    from specutils_colorcal.fit.terms import MeasuredOffsets, default_terms
    from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame

    sensor = SensorResponse.builtin("kai11002-like")
    truth = distorted_solutions(1, 4008, seed=5)[0]
    sim = simulate_bayer_frame(sensor, truth, KAI11002, n_rows=n_rows, seed=6,
                               trace_sigma=4.0 if sidebands else None)
    cal = ColorFractionCalibrator(sensor, REFERENCE)
    rows = None if sidebands else sim.trace_rows
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        prepared = prepare_input(cal, sim.ccd, rows=rows)
    samples = prepared.samples
    terms = default_terms(samples, prepared.fit_groups)
    if samples.offset_modes is not None and samples.offset_modes.shape[0]:
        terms = terms + (MeasuredOffsets(samples.offset_modes.shape[0]),)
    model0, _, lam_ref = cal.initial_model(prepared.n_dispersion)
    return sensor, samples, terms, model0, lam_ref[samples.x.astype(int)]


def _scipy_fit(samples, sensor, model0, terms, tolerance=1e-7, max_rounds=50):
    """The same fit by scipy's least_squares, the weights frozen per IRLS round."""
    from scipy.optimize import least_squares

    from specutils_colorcal.fit.forward import ForwardProblem

    problem = ForwardProblem(samples, sensor, model0, terms)
    sm, p, B = problem.sample_model, problem.p, problem.B
    root_w = np.sqrt(sm.prior_weight)
    params = problem.initial_parameters()
    problem.linearise(params)  # the driver's first flux guess
    lam = problem.wavelength(params)
    rounds = evaluations = 0
    for rounds in range(1, max_rounds + 1):
        var = problem.variance(problem.shapes(params), problem.flux)

        def residual(q, var=var):
            shapes = sm.shapes(problem.wavelength(q), q[p:], derivatives=False)
            r = problem._whiten(shapes, var)[4].ravel()
            return np.concatenate([r, root_w * (q[p:] - sm.prior_mean)])

        def jacobian(q, var=var):
            r, d, jn = problem.project(problem.shapes(q), var)[:3]
            j_theta = (d[:, :, None] * B[None]).reshape(-1, p)
            j_nu = jn.reshape(jn.shape[0], -1).T if jn.shape[0] else np.zeros((r.size, 0))
            top = np.hstack([j_theta, j_nu])
            prior = np.hstack([np.zeros((len(root_w), p)), np.diag(root_w)])
            return np.vstack([top, prior])

        fit = least_squares(residual, params, jac=jacobian, method="trf", x_scale="jac",
                            xtol=1e-12, ftol=1e-12, gtol=1e-12)
        evaluations += fit.nfev
        params = fit.x
        problem.flux = problem._whiten(problem.shapes(params), var)[3]
        new = problem.wavelength(params)
        moved, lam = float(np.max(np.abs(new - lam))), new
        if moved < tolerance:
            break
    var = problem.variance(problem.shapes(params), problem.flux)
    return params, problem.chi2(params, var), rounds, evaluations, problem


def run_driver(repeats):
    from specutils_colorcal.fit.forward import fit_forward

    print("the damped Gauss-Newton driver against scipy.optimize.least_squares "
          "(processor time, best of %d):" % repeats)
    for label, n_rows, sidebands in (("4008 x 64, no sidebands", 64, False),
                                     ("4008 x 200, sidebands", 200, True)):
        sensor, samples, terms, model0, lam_ref = _problem_inputs(n_rows, sidebands)
        t_lm, ours = best_time(lambda: fit_forward(samples, sensor, model0, terms=terms,
                                                   reference_wavelength=lam_ref), repeats)
        t_sp, (params, chi2, rounds, nfev, problem) = best_time(
            lambda: _scipy_fit(samples, sensor, model0, terms), repeats)
        x = samples.x
        dlam = float(np.max(np.abs(problem.wavelength(params) - ours.model(x))))
        n_par = len(params)
        print(f"  {label} ({n_par} parameters): driver {t_lm * 1e3:.0f} ms, "
              f"{ours.iterations} iterations; least_squares {t_sp * 1e3:.0f} ms, {rounds} "
              f"IRLS rounds, {nfev} evaluations ({t_sp / t_lm:.1f} x); max |Δλ| "
              f"{dlam:.1e} Å, chi-square {ours.chi2:.3f} vs {chi2:.3f}", flush=True)


# ------------------------------------------------------------------------- trace
def run_trace(repeats):
    print(f"the trace start (median of {repeats} fresh interpreters):")
    base, ours, theirs = alternately(
        ["import numpy", "import numpy; import specutils_colorcal.extract.trace",
         "import numpy; import specutils_colorcal.extract.trace; "
         "from specreduce.tracing import FitTrace"], repeats)
    print(f"  import numpy {base:.2f} s; + the package's trace module {ours:.2f} s; "
          f"+ specreduce's FitTrace as well {theirs:.2f} s ({theirs - ours:.2f} s more)")
    from specreduce.tracing import FitTrace

    from specutils_colorcal import SensorResponse
    from specutils_colorcal.extract.trace import find_trace
    from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame

    sensor = SensorResponse.builtin("kai11002-like")
    truth = distorted_solutions(1, 4008, seed=3)[0]
    sim = simulate_bayer_frame(sensor, truth, n_rows=2672, seed=3, trace_sigma=4.0)
    data = np.asarray(sim.ccd.data)
    t_ours, found = best_time(lambda: find_trace(data), repeats)
    t_fit, fitted = best_time(lambda: FitTrace(sim.ccd, bins=40, guess=1335.5, window=60,
                                               peak_method="gaussian"), repeats)
    centre = np.asarray(found.centre, dtype=float)
    print(f"  on a 4008 x 2672 frame: find_trace (numpy start + two refinements) "
          f"{t_ours:.2f} s; FitTrace alone {t_fit:.2f} s; |trace - truth (1335.5)| max "
          f"{np.max(np.abs(centre - 1335.5)):.3f} px (FitTrace "
          f"{np.max(np.abs(np.asarray(fitted.trace) - 1335.5)):.3f} px)", flush=True)


# ------------------------------------------------------------------------- asdf
_WRITE = """
import asdf
{prefix}
from specutils_colorcal.solution import ColorWavelengthSolution
sol = ColorWavelengthSolution.read({path!r})
sol.write({out!r}, overwrite=True)
"""


def run_asdf(repeats):
    from specutils_colorcal import ColorFractionCalibrator, SensorResponse
    from specutils_colorcal.simulate import linear_reference, simulate_bayer_frame

    print(f"reading and writing a solution in a fresh interpreter (median of {repeats}):")
    sensor = SensorResponse.builtin("kai11002-like")
    sim = simulate_bayer_frame(sensor, linear_reference(400), n_rows=16, seed=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sol = ColorFractionCalibrator(sensor, REFERENCE).fit(sim.ccd)
    with tempfile.TemporaryDirectory() as tmp:
        path, out = str(Path(tmp) / "in.asdf"), str(Path(tmp) / "out.asdf")
        sol.write(path)
        base = fresh("import asdf", repeats)
        # asdf's plugins loaded first: the package then uses asdf's own configuration
        full = _WRITE.format(prefix="asdf.get_config().extensions", path=path, out=out)
        subset = _WRITE.format(prefix="", path=path, out=out)
        t_subset, t_full = alternately([subset, full], repeats)
    print(f"  import asdf {base:.2f} s; the package's plugin subset and C-YAML manifests "
          f"{t_subset:.2f} s; asdf's own configuration (every installed plugin) "
          f"{t_full:.2f} s ({t_full / t_subset:.2f} x; {t_full - t_subset:.2f} s more)",
          flush=True)


# ------------------------------------------------------------------------- table
def run_table(repeats):
    from specutils_colorcal.paper.estimator import _UniformTable

    rng = np.random.default_rng(1)
    grid = np.arange(4600.0, 7100.0, 0.05)
    values = np.sin(grid / 300.0)
    table = _UniformTable(grid[0], 0.05, grid.size)
    lam = rng.uniform(4650.0, 7050.0, (3, 100, 4008))
    t_ours, a = best_time(lambda: table.value(values, *table.locate(lam)), repeats)
    t_np, b = best_time(lambda: np.interp(lam, grid, values), repeats)
    print(f"the paper estimator's uniform table: {t_ours * 1e3:.1f} ms against np.interp "
          f"{t_np * 1e3:.1f} ms per lookup of {lam.size} values ({t_np / t_ours:.1f} x); "
          f"max difference {np.max(np.abs(a - b)):.1e}", flush=True)


# ------------------------------------------------------------------------- rows
def run_rows(repeats):
    from specutils_colorcal.extract.profile import interp_rows

    rng = np.random.default_rng(2)
    xp = np.sort(rng.choice(4008, 3000, replace=False)).astype(float)
    fp = rng.normal(size=(64, xp.size))
    x = np.arange(4008.0)
    t_ours, a = best_time(lambda: interp_rows(x, xp, fp), repeats)
    t_np, b = best_time(lambda: np.array([np.interp(x, xp, row) for row in fp]), repeats)
    print(f"interp_rows over 64 rows: {t_ours * 1e3:.2f} ms against a loop of np.interp "
          f"{t_np * 1e3:.2f} ms ({t_np / t_ours:.1f} x); max difference "
          f"{np.max(np.abs(a - b)):.1e}", flush=True)


# ------------------------------------------------------------------------- cameras
def run_cameras(repeats):
    name = "arri-d21"
    path = str(ROOT / "specutils_colorcal" / "data" / "camera_ssf" / "ARRI_D21.csv")
    base, ours, theirs = alternately(
        ["import numpy; import specutils_colorcal.sensor.cameras",
         "import numpy; from specutils_colorcal.sensor.cameras import camera_table; "
         f"camera_table({name!r})",
         "import numpy; import specutils_colorcal.sensor.cameras; "
         f"from astropy.table import Table; Table.read({path!r}, format='ascii.csv', "
         "comment='#')"], repeats)
    print(f"one camera file ({name}) in a fresh interpreter, beyond importing the "
          f"module ({base:.2f} s; median of {repeats}): the package's reader "
          f"{ours - base:.3f} s, astropy's ascii.csv reader {theirs - base:.3f} s (without "
          "the header's key: value meta)", flush=True)


# ------------------------------------------------------------------------- banded
def run_banded(repeats):
    from specutils_colorcal.fit.smooth_flux import SmoothFluxProblem, _schur_solve

    sensor, samples, terms, model0, _ = _problem_inputs(200, True)
    problem = SmoothFluxProblem(samples, sensor, model0, terms, knot_spacing=16.0)
    params = problem.initial_parameters()
    dense, cross, banded, g_dense, g_flux = problem.blocks_at(params)[4][:5]
    nb = banded.shape[1]
    full = np.zeros((dense.shape[0] + nb,) * 2)
    full[:dense.shape[0], :dense.shape[0]] = dense
    full[:dense.shape[0], dense.shape[0]:] = cross
    full[dense.shape[0]:, :dense.shape[0]] = cross.T
    for k in range(4):
        idx = np.arange(nb - k)
        full[dense.shape[0] + idx, dense.shape[0] + idx + k] = banded[3 - k, k:]
        full[dense.shape[0] + idx + k, dense.shape[0] + idx] = banded[3 - k, k:]
    rhs = np.concatenate([g_dense, g_flux])

    def median_wall(func, n=50):
        times = []
        for _ in range(n):
            start = time.perf_counter()
            out = func()
            times.append(time.perf_counter() - start)
        return statistics.median(times), out

    t_ours, (a, b, _) = median_wall(lambda: _schur_solve(dense, cross, banded, g_dense,
                                                         g_flux))
    t_np, c = median_wall(lambda: np.linalg.solve(full, rhs))
    diff = np.max(np.abs(np.concatenate([a, b]) - c)) / np.max(np.abs(c))
    threads = os.environ.get("OPENBLAS_NUM_THREADS", "unset")
    print(f"the smooth-flux step ({dense.shape[0]} dense + {nb} banded unknowns; "
          f"OPENBLAS_NUM_THREADS={threads}; wall time, median of 50): banded Schur solve "
          f"{t_ours * 1e3:.2f} ms, dense np.linalg.solve {t_np * 1e3:.2f} ms "
          f"({t_np / t_ours:.1f} x); relative difference {diff:.1e}", flush=True)


# ------------------------------------------------------------------------- airvac
def run_airvac(repeats):
    from specutils.utils.wcs_utils import air_to_vac, vac_to_air

    from specutils_colorcal.lamps.linelists import air_to_vacuum, vacuum_to_air

    lam = np.linspace(3500.0, 10000.0, 100_001) * u.AA
    d_air = np.max(np.abs(vacuum_to_air(lam) - vac_to_air(lam, method="Morton2000")))
    d_vac = np.max(np.abs(air_to_vacuum(lam) - air_to_vac(lam, method="Morton2000",
                                                          scheme="Piskunov")))
    print(f"air/vacuum against specutils (Morton 2000; Piskunov's inversion), 3500-10000 "
          f"Å: max difference {d_air.to_value(u.AA):.1e} Å (vacuum -> air), "
          f"{d_vac.to_value(u.AA):.1e} Å (air -> vacuum)", flush=True)


CASES = {"driver": run_driver, "banded": run_banded, "trace": run_trace, "asdf": run_asdf,
         "table": run_table, "rows": run_rows, "cameras": run_cameras, "airvac": run_airvac}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default=",".join(CASES))
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    for case in args.cases.split(","):
        CASES[case](args.repeats)


if __name__ == "__main__":
    main()
