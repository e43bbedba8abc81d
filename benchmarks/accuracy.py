"""Accuracy, not only precision: the sensor file's error, nuisances and differential use.

Four cases (Nikon D5100 curves, 3200 K lamp; "bright" frames have 20 times the paper
detector's well, the signal of 20 stacked frames):

``coverage``
    N in-place characterisations (a simulated neon arc and a continuum, 2000 x 16
    pixels, the paper's detector) each give a sensor file with errors; each file
    calibrates a fresh bright frame made with the true curves. Printed: the z-scores
    of the zero-point error against ``rv_accuracy`` (target: RMS 0.7-1.3) and against
    ``rv_precision`` (what the budget said before).
``nuisances``
    The issue's sensor-file errors (the frames made with the true curves, the file the
    unperturbed table): bias of the zero point without and with the matching nuisance
    (noise-free frames), in units of the reported σ; the RMS z-score of N noisy bright
    frames with the nuisance; and the residual
    ``g′ - 1`` of each error (from a noise-free fit: the map g from true to reported λ)
    with the zero-point error it leaves on a 0.3 Å drift.
``differential``
    N frame pairs with a known drift (0.3 Å plus a 20 ppm dispersion change), true
    curves those of the table, the file another "measurement" of them (R shifted by
    1 nm, G 2 % brighter, B tilted by 2 % across the band): the recovered drift against
    ``3 σ_stat + 5 %`` of the drift; the absolute zero points beside it.
``cost``
    A clean bright frame with a correct file: the zero-point σ with each nuisance
    over the σ without.

Run: python benchmarks/accuracy.py [--cases coverage,nuisances,differential,cost]
[--trials 4] [--acceptance]  (defaults: ~1 minute; --acceptance: the issue's 20
trials/frames/pairs, ~6 minutes on two cores)
"""

from __future__ import annotations

import argparse
import time
import warnings

import astropy.units as u
import numpy as np
from scipy.interpolate import CubicSpline

from specutils_colorcal import ColorFractionCalibrator, FitOptions, SensorResponse
from specutils_colorcal.characterize import LineSearch, characterize_sensor
from specutils_colorcal.detector import Detector
from specutils_colorcal.exceptions import ColorCalWarning
from specutils_colorcal.lamps.linelists import line_list
from specutils_colorcal.fit.zero_point import C_M_S
from specutils_colorcal.simulate import (Imperfections, linear_reference, simulate_arc_frame,
                                         simulate_bayer_frame)

PAPER = Detector(well_depth=60000.0, read_noise=30.0, bits=14)
BRIGHT = Detector(well_depth=20 * 60000.0, read_noise=30.0 * np.sqrt(20), bits=18)
REF = [4700, 7000] * u.AA
N_PIX = 2000
LAMP = 3200 * u.K
#: Rows of the bright frames (the trace's profile spread over them).
ROWS = 32
#: The file of the differential case is off by ~0.7 nm (median): a wider search.
WIDE = {"search_range": 200 * u.AA, "max_iterations": 200}


def _fit(sensor, frame, **fit):
    """The solution of ``frame`` with these `FitOptions` fields."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ColorCalWarning)
        return ColorFractionCalibrator(sensor, REF, fit=FitOptions(**fit)).fit(
            frame.ccd, rows=frame.trace_rows)


def _m_s(q):
    return float(q.to_value(u.m / u.s))


def coverage(true, trials, seed):
    neon = line_list("neon")
    lam_c = linear_reference(N_PIX, 4500 * u.AA, 7200 * u.AA)
    sci = linear_reference(N_PIX, 4700 * u.AA, 7000 * u.AA)
    z_acc, z_prec = [], []
    for i in range(trials):
        s = seed + 10 * i
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ColorCalWarning)
            arc = simulate_arc_frame(true, lam_c, PAPER, lines=neon["wavelength"].quantity,
                                     psf_sigma=1.2, n_rows=16, seed=s + 1)
            cont = simulate_bayer_frame(true, lam_c, PAPER, n_rows=16, temperature=LAMP,
                                        seed=s + 2)
            char = characterize_sensor(arc.ccd, cont.ccd, line_list=neon,
                                       lamp=LAMP,
                                       line_search=LineSearch(
                                           reference=[4500, 7200] * u.AA)).sensor
        frame = simulate_bayer_frame(true, sci, BRIGHT, n_rows=ROWS, temperature=LAMP, seed=s + 3)
        sol = _fit(char, frame)
        err = _m_s(sol.zero_point(sci))
        b = sol.budget()
        z_acc.append(err / b["total_m_s"])
        z_prec.append(err / b["statistical_m_s"])
        print(f"  trial {i:2d}: error {err:9.0f} m/s  statistical {b['statistical_m_s']:7.0f}"
              f"  systematic {b['systematic_m_s']:7.0f}  (file: L = "
              f"{char.correlation_length.to_value(u.AA):.0f} Å)")
    rms_a = float(np.sqrt(np.mean(np.square(z_acc))))
    rms_p = float(np.sqrt(np.mean(np.square(z_prec))))
    ok = 0.7 <= rms_a <= 1.3
    print(f"coverage: RMS z vs rv_accuracy {rms_a:.2f} (target 0.7-1.3: "
          f"{'PASS' if ok else 'FAIL'}); vs rv_precision {rms_p:.2f}  [{trials} trials]")
    return ok


def _perturbed(base, kind):
    lam = base.wavelength
    q = {c: base.qe_table(c).copy() for c in base.colors}
    t = (lam.value - lam.value.mean()) / (0.5 * np.ptp(lam.value))
    if kind == "shift 0.05 nm (G)":
        q["G"] = np.nan_to_num(base.qe(lam + 0.5 * u.AA, "G"), nan=0.0)
    elif kind == "gain 1 % (R)":
        q["R"] = 1.01 * q["R"]
    elif kind == "tilt 1 % (R)":
        q["R"] = q["R"] * (1.0 + 0.01 * t)
    elif kind == "cubic interpolant":
        fine = np.arange(lam.value[0], lam.value[-1] + 0.1, 2.0)
        curves = {c: np.clip(CubicSpline(lam.value, q[c])(fine), 0.0, None) for c in q}
        return SensorResponse(fine * u.AA, curves, name="cubic")
    elif kind == "other measurement":
        q["R"] = np.nan_to_num(base.qe(lam - 10.0 * u.AA, "R"), nan=0.0)
        q["G"] = 1.02 * q["G"]
        q["B"] = q["B"] * (1.0 + 0.02 * t)
    return SensorResponse(lam, q, name=kind)


CASES = [("shift 0.05 nm (G)", "shift", None), ("gain 1 % (R)", "gain", None),
         ("tilt 1 % (R)", "tilt", None), ("cubic interpolant", None, None),
         ("crosstalk 0.1 %", "crosstalk", 0.001)]


def _noise_free(sensor_file, true, crosstalk, nuisance=None, **kwargs):
    """(zero-point bias, its σ_total, max |g′ - 1|, zero-point error left on a 0.3 Å
    drift) of a noise-free frame made with ``true`` and calibrated with ``sensor_file``."""
    sci = linear_reference(N_PIX, 4700 * u.AA, 7000 * u.AA)
    imp = Imperfections(crosstalk=crosstalk) if crosstalk else None
    frame = simulate_bayer_frame(true, sci, BRIGHT, n_rows=ROWS, temperature=LAMP, seed=1,
                                 noise=False, imperfections=imp)
    sol = _fit(sensor_file, frame, nuisances=() if nuisance is None else (nuisance,),
               **kwargs)
    lam = sci.to_value(u.AA)
    gp = np.gradient(sol.wavelength().to_value(u.AA) - lam, lam)
    inner = slice(N_PIX // 20, -N_PIX // 20)
    return (_m_s(sol.zero_point(sci)), _m_s(sol.rv_precision),
            float(np.max(np.abs(gp[inner]))), float(C_M_S * np.mean(gp * 0.3 / lam)))


def nuisances(base, frames, seed):
    """Bias from noise-free frames (in units of the reported σ); the σ's coverage from
    ``frames`` noisy ones."""
    sci = linear_reference(N_PIX, 4700 * u.AA, 7000 * u.AA)
    print(f"{'file error':22s} {'nuisance':10s} {'bias/σ without':>15s} {'bias/σ with':>12s}"
          f" {'σ with':>10s} {'RMS z with':>10s} {'max|g′-1|':>10s} {'0.3 Å drift':>11s}")
    ok = True
    for kind, nuisance, crosstalk in CASES:
        true = base if crosstalk else _perturbed(base, kind)
        imp = Imperfections(crosstalk=crosstalk) if crosstalk else None
        bias0, sig0, gp, drift_err = _noise_free(base, true, crosstalk)
        if nuisance is None:
            print(f"{kind:22s} {'-':10s} {bias0 / sig0:15.1f} {'-':>12s} {'-':>10s} "
                  f"{'-':>10s} {gp:10.2e} {drift_err:8.2f} m/s")
            continue
        bias1, sig1, _, _ = _noise_free(base, true, crosstalk, nuisance)
        z = []
        for i in range(frames):
            frame = simulate_bayer_frame(true, sci, BRIGHT, n_rows=ROWS, temperature=LAMP,
                                         seed=seed + i, imperfections=imp)
            b = _fit(base, frame, nuisances=(nuisance,))
            z.append(_m_s(b.zero_point(sci)) / _m_s(b.rv_precision))
        rms = float(np.sqrt(np.mean(np.square(z))))
        good = abs(bias1) < sig1 and rms < 1.3 + 1.0 / np.sqrt(frames)
        ok = ok and good
        print(f"{kind:22s} {nuisance:10s} {bias0 / sig0:15.1f} {bias1 / sig1:12.2f} "
              f"{sig1:6.0f} m/s {rms:10.2f} {gp:10.2e} {drift_err:8.2f} m/s"
              f"{'' if good else '  FAIL'}")
    print(f"nuisances: {'PASS' if ok else 'FAIL'} (noise-free |bias| < 1 σ, RMS z of the "
          f"noisy frames < 1.3 + 1/sqrt(N))  [{frames} frames each]")
    return ok


def differential(base, pairs, seed):
    wrong = _perturbed(base, "other measurement")
    l1 = linear_reference(N_PIX, 4700 * u.AA, 7000 * u.AA).to_value(u.AA)
    l2 = l1 + 0.3 + 20e-6 * (l1 - l1[N_PIX // 2])
    true_zp = C_M_S * np.mean((l2 - l1) / l1)
    true_ppm = 20.0
    rows, ok = [], True
    for i in range(pairs):
        f1 = simulate_bayer_frame(base, l1 * u.AA, BRIGHT, n_rows=ROWS, temperature=LAMP,
                                  seed=seed + 2 * i)
        f2 = simulate_bayer_frame(base, l2 * u.AA, BRIGHT, n_rows=ROWS, temperature=LAMP,
                                  seed=seed + 2 * i + 1)
        s1, s2 = _fit(wrong, f1, **WIDE), _fit(wrong, f2, **WIDE)
        change = s2.relative_to(s1)
        zp = _m_s(change.zero_point)
        sig = _m_s(change.zero_point_error())
        limit = 3 * sig + 0.05 * abs(true_zp)
        good = abs(zp - true_zp) < limit
        ok = ok and good
        rows.append((_m_s(s1.zero_point(l1 * u.AA)), zp - true_zp, sig,
                     change.dispersion_change_ppm - true_ppm, change.dispersion_change_error_ppm()))
    rows = np.array(rows)
    f0 = simulate_bayer_frame(base, l1 * u.AA, BRIGHT, n_rows=ROWS, temperature=LAMP, seed=1,
                              noise=False)
    off = np.median(np.abs(_fit(wrong, f0, **WIDE).wavelength().to_value(u.AA) - l1))
    _, _, gp, drift_err = _noise_free(wrong, base, None, **WIDE)
    print(f"differential: drift {true_zp:.0f} m/s + {true_ppm:.0f} ppm, file off by R 1 nm, "
          f"G 2 %, B 2 % tilt (the λ it implies: median {off:.1f} Å off); {pairs} pairs")
    print(f"  absolute zero-point error (epoch 1): mean {rows[:, 0].mean():.0f}, "
          f"RMS {np.sqrt(np.mean(rows[:, 0]**2)):.0f} m/s")
    print(f"  recovered drift - true: mean {rows[:, 1].mean():.1f}, RMS "
          f"{np.sqrt(np.mean(rows[:, 1]**2)):.1f} m/s; σ_stat {rows[:, 2].mean():.1f} m/s; "
          f"limit 3 σ_stat + 5 % = {3 * rows[:, 2].mean() + 0.05 * abs(true_zp):.0f} m/s")
    print(f"  dispersion change - true: mean {rows[:, 3].mean():.2f} ± "
          f"{rows[:, 4].mean():.2f} ppm; noise-free max|g′-1| = {gp:.2e}, zero-point "
          f"residual on a 0.3 Å drift {drift_err:.2f} m/s")
    print(f"differential: {'PASS' if ok else 'FAIL'}")
    return ok


def cost(base, seed):
    sci = linear_reference(N_PIX, 4700 * u.AA, 7000 * u.AA)
    frame = simulate_bayer_frame(base, sci, BRIGHT, n_rows=ROWS, temperature=LAMP, seed=seed)
    ref = _m_s(_fit(base, frame).rv_precision)
    parts = [f"none {ref:.0f} m/s"]
    for n in ("gain", "tilt", "crosstalk", "shift", "gain,tilt,shift,crosstalk"):
        t = time.perf_counter()
        sigma = _m_s(_fit(base, frame, nuisances=tuple(n.split(","))).rv_precision)
        parts.append(f"{n} x{sigma / ref:.2f} ({time.perf_counter() - t:.2f} s)")
    print("cost in σ (clean frame, correct file): " + "; ".join(parts))
    return True


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default="coverage,nuisances,differential,cost")
    parser.add_argument("--trials", type=int, default=4,
                        help="characterisations, frames per error, frame pairs (default 4)")
    parser.add_argument("--acceptance", action="store_true",
                        help="the issue's acceptance runs: 20 of each")
    parser.add_argument("--seed", type=int, default=2026)
    args = parser.parse_args(argv)
    n = 20 if args.acceptance else args.trials
    base = SensorResponse.builtin("nikon-d5100")
    results = {}
    for case in args.cases.split(","):
        start = time.perf_counter()
        if case == "coverage":
            results[case] = coverage(base, n, args.seed)
        elif case == "nuisances":
            results[case] = nuisances(base, n, args.seed)
        elif case == "differential":
            results[case] = differential(base, n, args.seed)
        elif case == "cost":
            results[case] = cost(base, args.seed)
        else:
            parser.error(f"unknown case {case!r}")
        print(f"  ({case}: {time.perf_counter() - start:.0f} s)\n")
    return 0 if all(results.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
