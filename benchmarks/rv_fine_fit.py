"""RV fine fit: scipy's least_squares against the hand-written Gauss-Newton loop it replaced.

The fine step of `~specutils_colorcal.rv.measure_radial_velocity` fits
``F(x) = P(x) T(λ(x) / (1 + v/c))`` (a degree-5 Chebyshev continuum ``P`` jointly) to a
spectrum. It ran its own Gauss-Newton loop (step halving, stop when the velocity
moves by less than 0.1 mm/s); it now calls `scipy.optimize.least_squares`
(trust-region reflective, the same analytic Jacobian). Both solve the same problem
here, side by side in one run, on seeded spectra of a synthetic star (150 lines,
1000 pixels of 0.575 Å) at S/N 30, 100 and 300, velocities uniform in ±20 km/s, each
fit started from the true velocity plus an error of the coarse step (``--offset``
km/s, either sign). Printed per solver: fits converged, the largest distance of the
fitted velocity from a reference solution (trf with 1e-15 tolerances), the pull
(fitted minus true velocity over the fit's error) and its spread, the iterations
(Jacobian evaluations) and residual evaluations, and the time per fit (best of
``--repeats``; this machine is shared and noisy). Last, the whole
``measure_radial_velocity`` per spectrum (coarse cross-correlation, clipping rounds,
errors), for the fine fit's share of it.

Run: python benchmarks/rv_fine_fit.py [--spectra 20] [--offset 3] [--repeats 5]
"""

from __future__ import annotations

import argparse
import time

import astropy.units as u
import numpy as np
from astropy.nddata import StdDevUncertainty
from numpy.polynomial import chebyshev
from scipy.optimize import least_squares
from specutils import Spectrum

from specutils_colorcal.fit.zero_point import C_M_S
from specutils_colorcal.rv import Template, measure_radial_velocity
from specutils_colorcal.rv.measure import FINE_FIT_TOLERANCES
from specutils_colorcal.simulate import synthetic_star

LAM = np.linspace(5500.0, 6075.0, 1000)


class Problem:
    """The fine fit's least-squares problem (as in rv.measure), on all pixels."""

    def __init__(self, template, flux, sigma, degree=5):
        self.template, self.flux, self.w = template, flux, 1.0 / sigma
        t = 2.0 * np.arange(LAM.size) / (LAM.size - 1) - 1.0
        self.V = chebyshev.chebvander(t, degree)

    def parts(self, p):
        v = p[-1]
        rest = LAM / (1.0 + v / C_M_S)
        value, slope = self.template(rest)
        cont = self.V @ p[:-1]
        return cont * value, value, cont * slope * (-rest / (C_M_S * (1.0 + v / C_M_S)))

    def residuals(self, p):
        return (self.parts(p)[0] - self.flux) * self.w

    def jacobian(self, p):
        _, value, dv = self.parts(p)
        return np.column_stack([self.V * value[:, None], dv]) * self.w[:, None]

    def chi2(self, p):
        return float(np.sum(self.residuals(p) ** 2))

    def start(self, v0):
        value = self.template(LAM / (1.0 + v0 / C_M_S))[0]
        a = np.linalg.lstsq(self.V * (value * self.w)[:, None], self.flux * self.w,
                            rcond=None)[0]
        return np.append(a, v0)


def gauss_newton(problem, p, max_iterations=50):
    """The former loop of rv/measure.py: (params, iterations, evaluations, converged)."""
    chi2, evaluations = problem.chi2(p), 1
    for iteration in range(1, max_iterations + 1):
        jw = problem.jacobian(p)
        rw = -problem.residuals(p)
        evaluations += 1
        scale = np.linalg.norm(jw, axis=0)
        scale[scale == 0] = 1.0
        step = np.linalg.lstsq(jw / scale, rw, rcond=None)[0] / scale
        factor = 1.0
        for _ in range(30):
            trial = p + factor * step
            trial_chi2 = problem.chi2(trial)
            evaluations += 1
            if np.isfinite(trial_chi2) and trial_chi2 <= chi2 * (1 + 1e-12):
                break
            factor *= 0.5
        else:
            return p, iteration, evaluations, False
        moved = abs(factor * step[-1])
        p, chi2 = trial, trial_chi2
        if moved < 1e-4:
            return p, iteration, evaluations, True
    return p, max_iterations, evaluations, False


def scipy_fit(problem, p, method="trf", tolerances=FINE_FIT_TOLERANCES):
    """`scipy.optimize.least_squares` as rv.measure calls it (trf), or another method."""
    r = least_squares(problem.residuals, p, jac=problem.jacobian, method=method,
                      x_scale="jac", max_nfev=50, **tolerances)
    return r.x, r.njev, r.nfev, r.status > 0


def best_time(func, repeats):
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = func()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spectra", type=int, default=20, help="per S/N")
    parser.add_argument("--offset", type=float, default=3.0,
                        help="start this many km/s from the truth")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    star = synthetic_star(150, start=5400 * u.AA, stop=6200 * u.AA, seed=7)
    template = Template.from_spectrum(star.template(5400 * u.AA, 6200 * u.AA),
                                      normalize=False)
    rng = np.random.default_rng(args.seed)
    solvers = {"gauss-newton (former)": gauss_newton, "least_squares trf (now)": scipy_fit,
               "least_squares lm": lambda pr, p: scipy_fit(pr, p, "lm")}
    rows = {name: [] for name in solvers}
    whole = []
    for snr in (30.0, 100.0, 300.0):
        for _ in range(args.spectra):
            v = rng.uniform(-20e3, 20e3)
            clean = 1e4 * star.normalized(LAM * u.AA, v * u.m / u.s) * (1 + LAM / 1e4)
            sigma = clean / snr
            flux = clean + rng.normal(0, sigma)
            problem = Problem(template, flux, sigma)
            p0 = problem.start(v + rng.choice([-1.0, 1.0]) * args.offset * 1e3)
            ref = least_squares(problem.residuals, p0, jac=problem.jacobian, x_scale="jac",
                                xtol=1e-15, ftol=1e-15, gtol=1e-15).x[-1]
            err = np.sqrt(np.linalg.pinv((lambda j: j.T @ j)(problem.jacobian(
                np.append(p0[:-1], ref))))[-1, -1])
            for name, solve in solvers.items():
                dt, (p, njev, nfev, ok) = best_time(lambda: solve(problem, p0.copy()),
                                                    args.repeats)
                rows[name].append((ok, abs(p[-1] - ref), (p[-1] - v) / err, njev, nfev, dt))
            spec = Spectrum(flux=flux * u.electron, spectral_axis=LAM * u.AA,
                            uncertainty=StdDevUncertainty(sigma))
            whole.append(best_time(lambda: measure_radial_velocity(
                spec, template, telluric_bands=None), max(1, args.repeats // 2))[0])
    n = 3 * args.spectra
    print(f"{n} spectra (S/N 30, 100, 300), start {args.offset:g} km/s from the truth; "
          f"time: best of {args.repeats}")
    print(f"  {'solver':26s} {'converged':>9s} {'max |v - ref|':>14s} {'mean pull':>10s} "
          f"{'pull std':>9s} {'iter':>5s} {'evals':>6s} {'ms/fit':>7s} {'vs GN':>6s}")
    gn_time = np.median([r[5] for r in rows["gauss-newton (former)"]])
    for name, r in rows.items():
        a = np.array(r, dtype=float)
        t = np.median(a[:, 5])
        print(f"  {name:26s} {int(a[:, 0].sum()):>4d}/{n:<4d} {np.max(a[:, 1]):10.2e} m/s "
              f"{np.mean(a[:, 2]):10.3f} {np.std(a[:, 2], ddof=1):9.3f} "
              f"{np.median(a[:, 3]):5.0f} {np.median(a[:, 4]):6.0f} {1e3 * t:7.2f} "
              f"{t / gn_time:6.2f}")
    print(f"  (median over spectra; the fit's error at S/N 30/100/300 is about "
          f"{', '.join(f'{e:.0f}' for e in _errors(template, star))} m/s)")
    print(f"whole measure_radial_velocity: median {1e3 * np.median(whole):.1f} ms per spectrum")


def _errors(template, star):
    out = []
    for snr in (30.0, 100.0, 300.0):
        clean = 1e4 * star.normalized(LAM * u.AA, 0 * u.m / u.s) * (1 + LAM / 1e4)
        problem = Problem(template, clean, clean / snr)
        j = problem.jacobian(problem.start(0.0))
        out.append(float(np.sqrt(np.linalg.pinv(j.T @ j)[-1, -1])))
    return out


if __name__ == "__main__":
    main()
