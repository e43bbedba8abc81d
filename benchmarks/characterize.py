"""Closing the loop: characterise a sensor on spectrograph A, calibrate spectrograph B.

Spectrograph A (4500-7200 Angstrom over 3000 columns, 32 rows) observes a neon arc
(the built-in neon list, PSF sigma 1.3 px) and one 3200 K continuum exposure at 90 %
of the well, on the kai11002-like sensor (60,000 e-, 30 e-, 14 bit). The sensor is
characterised twice: from arc + continuum (relative QE) and from the arc alone (the
paper's arc-lines variant, colour fractions).

Spectrograph B has another dispersion (the paper's 4700-7000 Angstrom over 4008
columns, 64 rows, a 6000 K lamp at 90 % of the well, the paper's random distortion).
N frames of B are calibrated with the true response, the continuum-characterised
one and the arc-lines one. Printed per response: the zero-point (RV) error's mean
and standard deviation over the frames, the std's ratio to the true response's
(target <= 1.2), and the bias in units of the characterisation's own error budget.

The budget is the RV error that the characterisation's uncertainty alone causes:
K responses are redrawn within their errors (`CharacterizationResult.sample_responses`:
correlated spline coefficients and the arc solution's coefficients), the same M
frames are calibrated with each, and the spread over the draws of the mean RV error
is the 1-sigma budget (a fixed systematic of the characterisation, common to all
frames of B; a robust spread, 1.4826 MAD, because a few redrawn arc-lines responses
give wild solutions). The bias (mean over frames, minus the true response's mean on
the same frames) should lie within ~2 budgets.

Run: python benchmarks/characterize.py [--frames 20] [--draws 20] [--seed 2026]

``--lamps`` runs the lamps-people-own benchmark instead (`lamps_main`, issue 21): the
measured curves of a Canon EOS 5D Mark II (rawtoaces-data, shipped in
``specutils_colorcal/data/camera_ssf``) are the truth; the prior is a perturbed copy
(`~specutils_colorcal.simulate.perturbed_response`: per channel 2 % gain, 3 % tilt,
5 Å shift, a ±5 % ripple of 300 Å period), standing for the built-in curve of a
camera model that is not the user's unit. Spectrograph A (4000-7000 Angstrom over
5000 columns, 32 rows, R ~ 500 = FWHM 18.3 px, or R ~ 3000 = FWHM 3.1 px) takes a
neon arc (the built-in list; relative intensities from its ``intensity`` column when
the list has one, else drawn uniformly in 0.3-1), a mercury arc (Hg I vacuum lines
and intensities below) moved by 0.7 pixel (flexure between frames), and twenty
(``--continuum``) 3200 K halogen exposures at 90 % of the well, all blurred by the same line-spread
function; ``characterize_sensor(arcs=..., prior=...)``, no reference. Then 10 fresh
6000 K lamp frames of spectrograph B (the paper's 4700-7000 Angstrom over 4008
columns, 64 rows, randomly distorted: another dispersion and offset) are calibrated
with the true curves, the refined ones and the prior alone. Printed per case: λ(x)
rms error over the constrained span (median over frames; with the true curves: the
frames' photon noise), the characterisation's own share (refined minus true curves
on the same frames) and the share the file's own errors predict, the zero-point
z-scores' RMS against ``rv_accuracy``, the
systematic zero-point error (refined minus true, mean over frames) against the
file's own systematic budget, and the constrained-span warnings calibrate gave.

Run: python benchmarks/characterize.py --lamps [--repeats 3] [--frames 10] [--continuum 20]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the command line: small products

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import astropy.units as u  # noqa: E402
import numpy as np  # noqa: E402
from astropy.stats import mad_std  # noqa: E402
from astropy.table import Table  # noqa: E402

from specutils_colorcal import ColorFractionCalibrator, SensorResponse  # noqa: E402
from specutils_colorcal.calibrate.calibrator import velocity_zero_point  # noqa: E402
from specutils_colorcal.characterize import LineSearch, characterize_sensor  # noqa: E402
from specutils_colorcal.detector import KAI11002  # noqa: E402
from specutils_colorcal.exceptions import CalibrationError, ColorCalWarning  # noqa: E402
from specutils_colorcal.fit.options import FitOptions  # noqa: E402
from specutils_colorcal.lamps.linelists import line_list  # noqa: E402
from specutils_colorcal.simulate import (distorted_solutions, linear_reference,  # noqa: E402
                                         lsf_blurred_response, perturbed_response,
                                         simulate_arc_frame, simulate_bayer_frame)

REFERENCE_B = [4700.0, 7000.0] * u.AA


def characterise(truth, seed):
    lam_a = linear_reference(3000, 4500 * u.AA, 7200 * u.AA)
    neon = line_list("neon")
    rng = np.random.default_rng(seed)
    arc = simulate_arc_frame(truth, lam_a, KAI11002, lines=neon["wavelength"].quantity,
                             intensities=rng.uniform(0.3, 1.0, len(neon)), psf_sigma=1.3,
                             n_rows=32, rng=rng)
    cont = simulate_bayer_frame(truth, lam_a, KAI11002, n_rows=32, temperature=3200 * u.K,
                                fill_fraction=0.9, rng=rng)
    t0 = time.perf_counter()
    full = characterize_sensor(arc.ccd, cont.ccd, line_list=neon,
                               lamp=3200 * u.K,
                               line_search=LineSearch(reference=[4500, 7200] * u.AA))
    t1 = time.perf_counter()
    lines = characterize_sensor(arc.ccd, line_list=neon,
                                line_search=LineSearch(reference=[4500, 7200] * u.AA))
    t2 = time.perf_counter()
    return full, lines, (t1 - t0, t2 - t1)


def fraction_errors(result, truth):
    lam = result.wavelength
    sel = (lam >= 4800 * u.AA) & (lam <= 6900 * u.AA)
    err = np.abs(result.fraction - truth.color_fraction(lam))[:, sel]
    z = err / result.fraction_uncertainty[:, sel]
    return err.max(), np.median(result.fraction_uncertainty[:, sel]), np.mean(z < 1), \
        np.mean(z < 2)


FAILED = {}


def calibrate(sensor, frames, truths, label=""):
    """RV zero-point error of each frame (NaN where the fit fails; failures counted)."""
    cal = ColorFractionCalibrator(sensor, REFERENCE_B)
    rv = []
    for sim, truth in zip(frames, truths):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ColorCalWarning)
                sol = cal.fit(sim.ccd, rows=sim.trace_rows)
        except CalibrationError:
            FAILED[label] = FAILED.get(label, 0) + 1
            rv.append(np.nan)
            continue
        rv.append(velocity_zero_point(sol.wavelength(), truth).to_value(u.m / u.s))
    return np.array(rv)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=None)
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--budget-frames", type=int, default=5)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--lamps", action="store_true", help="the lamps-people-own benchmark")
    ap.add_argument("--continuum", type=int, default=N_CONTINUUM,
                    help="--lamps: halogen exposures per characterisation")
    ap.add_argument("--repeats", type=int, default=3, help="--lamps: characterisations per "
                    "case (independent noise)")
    args = ap.parse_args(argv)
    if args.lamps:
        args.frames = 10 if args.frames is None else args.frames
        return lamps_main(args)
    args.frames = 20 if args.frames is None else args.frames
    truth = SensorResponse.builtin("kai11002-like")
    full, lines, times = characterise(truth, args.seed)
    print("Characterisation on spectrograph A (4500-7200 A / 3000 px, neon arc, 3200 K "
          "continuum at 90 % well, 1 exposure)")
    arc = full.arc_solution
    lam_a = linear_reference(3000, 4500 * u.AA, 7200 * u.AA)
    print(f"  arc solution (specreduce WavelengthCalibration1D): degree {arc.degree}, "
          f"{arc.n_lines}/{arc.n_detected} lines, RMS {arc.rms.to_value(u.AA):.4f} A; "
          f"max |λ - truth| {np.abs(arc.wavelength() - lam_a).max().to_value(u.AA):.4f} A")
    for name, res, t in (("continuum", full, times[0]), ("arc lines", lines, times[1])):
        emax, med, c1, c2 = fraction_errors(res, truth)
        print(f"  {name:10s}: max |F - F_true| (4800-6900 A) {emax:.5f}, median sigma(F) "
              f"{med:.5f}, coverage 1σ {c1:.2f} / 2σ {c2:.2f}, knot spacing "
              f"{res.smoothing['knot_spacing'].to_value(u.AA):g} A "
              f"({res.smoothing['criterion']}), {t:.1f} s")
    rng = np.random.default_rng(args.seed + 1)
    truths = distorted_solutions(args.frames, 4008, rng=rng)
    frames = [simulate_bayer_frame(truth, lam, KAI11002, n_rows=64, temperature=6000 * u.K,
                                   rng=rng) for lam in truths]
    print(f"\nCalibration of spectrograph B (4700-7000 A / 4008 px, 6000 K lamp, "
          f"{args.frames} distorted frames)")
    t0 = time.perf_counter()
    rv_true = calibrate(truth, frames, truths, "true")
    rv_full = calibrate(full.sensor, frames, truths, "continuum")
    rv_lines = calibrate(lines.sensor, frames, truths, "arc lines")
    t1 = time.perf_counter()
    m = args.budget_frames
    budgets = {}
    for name, res in (("continuum", full), ("arc lines", lines)):
        means = []
        for d in res.sample_responses(args.draws, seed=args.seed + 2):
            rv = calibrate(d, frames[:m], truths[:m], f"{name} draws")
            means.append(np.mean(rv[np.isfinite(rv)]) if np.isfinite(rv).any() else np.nan)
        means = np.asarray(means)
        means = means[np.isfinite(means)]
        # Robust spread (1.4826 MAD): a few redrawn responses give wild solutions.
        budgets[name] = float(mad_std(means))
        budgets[name + " std"] = float(np.std(means, ddof=1))
    t2 = time.perf_counter()
    std_true = np.nanstd(rv_true, ddof=1)
    print(f"  {'response':22s} {'mean RV err':>12s} {'std':>9s} {'std/true':>9s} "
          f"{'bias vs true':>13s} {'budget 1σ':>10s} {'bias/budget':>12s}")
    print(f"  {'true':22s} {rv_true.mean():10.1f} m/s {std_true:7.1f} {1.0:9.3f}")
    for name, rv in (("continuum", rv_full), ("arc lines", rv_lines)):
        bias = np.nanmean(rv - rv_true)
        std = np.nanstd(rv, ddof=1)
        print(f"  {'characterised: ' + name:22s} {np.nanmean(rv):10.1f} m/s {std:7.1f} "
              f"{std / std_true:9.3f} {bias:10.1f} m/s {budgets[name]:7.1f} m/s "
              f"{bias / budgets[name]:12.2f}")
    print(f"  (frame-to-frame std of the difference to the true response: continuum "
          f"{np.nanstd(rv_full - rv_true, ddof=1):.1f} m/s, arc lines "
          f"{np.nanstd(rv_lines - rv_true, ddof=1):.1f} m/s; standard error of a mean over "
          f"{args.frames} frames: {std_true / np.sqrt(args.frames):.1f} m/s)")
    print(f"  budget = 1.4826 MAD over draws of the mean RV error of {m} frames (plain std: "
          f"continuum {budgets['continuum std']:.1f} m/s, arc lines "
          f"{budgets['arc lines std']:.1f} m/s)")
    print(f"  failed fits (ConvergenceError etc.): {FAILED or 'none'}")
    print(f"  calibrations {t1 - t0:.1f} s, budget ({args.draws} draws x {m} frames x 2) "
          f"{t2 - t1:.1f} s")


# ====================================================================== lamps (issue 21)

#: Hg I vacuum wavelengths (Å) and relative intensities (a low-pressure lamp).
MERCURY = Table({"wavelength": [4047.708, 4078.988, 4359.560, 5462.268, 5771.210,
                                5792.276] * u.AA,
                 "intensity": [12902.0, 884.0, 38125.0, 28377.0, 5510.0, 6029.0]},
                meta={"name": "mercury", "medium": "vacuum"})
A_PIXELS, A_LO, A_HI = 5000, 4000.0, 7000.0
N_CONTINUUM = 20
B_REF = [4700.0, 7000.0] * u.AA


def _intensities(table, rng):
    if "intensity" in table.colnames:
        return np.asarray(table["intensity"], dtype=float)
    return rng.uniform(0.3, 1.0, len(table))


def lamp_frames(truth, resolution, lists, seed, n_continuum=N_CONTINUUM):
    """Arcs (one per list; the second moved by 0.7 px) and the continua of A."""
    lam = linear_reference(A_PIXELS, A_LO * u.AA, A_HI * u.AA)
    disp = (A_HI - A_LO) / (A_PIXELS - 1)
    fwhm_px = 5500.0 / resolution / disp
    sigma = fwhm_px / 2.3548
    rng = np.random.default_rng(seed)
    arcs = []
    for k, table in enumerate(lists):
        moved = lam - 0.7 * k * disp * u.AA
        sim = simulate_arc_frame(truth, moved, KAI11002, lines=table["wavelength"].quantity,
                                 intensities=_intensities(table, rng), psf_sigma=sigma,
                                 n_rows=32, rng=rng)
        arcs.append((sim.ccd, table))
    blurred = lsf_blurred_response(truth, sigma * disp * u.AA, temperature=3200 * u.K)
    cont = [simulate_bayer_frame(blurred, lam, KAI11002, n_rows=32, temperature=3200 * u.K,
                                 fill_fraction=0.9, rng=rng).ccd for _ in range(n_continuum)]
    return lam, fwhm_px, arcs, cont


def _calibrate_b(sensor, frames, truths, search=50 * u.AA):
    """(solutions or None, constrained-span warnings) of B's frames."""
    cal = ColorFractionCalibrator(sensor, B_REF, fit=FitOptions(search_range=search))
    out, notes = [], set()
    for sim in frames:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ColorCalWarning)
            try:
                out.append(cal.fit(sim.ccd, rows=sim.trace_rows))
            except CalibrationError:
                out.append(None)
        notes |= {str(w.message).split(":")[1].split(" rest")[0].strip()
                  for w in caught if "constrained the sensor" in str(w.message)}
    return out, notes


def _rms(values, sel):
    return float(np.sqrt(np.mean(values[sel] ** 2)))


def lamps_case(truth, prior, lists, resolution, frames, truths, sols_true, seed,
               n_continuum=N_CONTINUUM):
    """One characterisation and its calibrations of B: the row's numbers."""
    lam_a, fwhm_px, arcs, cont = lamp_frames(truth, resolution, lists, seed, n_continuum)
    t0 = time.perf_counter()
    res = characterize_sensor(arcs=arcs, continuum=cont, prior=prior)
    t_char = time.perf_counter() - t0
    lo, hi = res.constrained_range.to_value(u.AA)
    arc_err = float(np.abs(res.arc_solution.wavelength() - lam_a).max().to_value(u.AA))
    sols, notes = _calibrate_b(res.sensor, frames, truths)
    rms, share, pred, z, dz, sys_ = [], [], [], [], [], []
    for sol, ref, t in zip(sols, sols_true, truths):
        if sol is None or ref is None:
            continue
        lt = t.to_value(u.AA)
        sel = (lt >= lo) & (lt <= hi)
        lf, l0 = sol.wavelength().to_value(u.AA), ref.wavelength().to_value(u.AA)
        rms.append(_rms(lf - lt, sel))
        share.append(_rms(lf - l0, sel))
        pred.append(_rms(sol.wavelength_uncertainty(kind="systematic").to_value(u.AA), sel))
        zp = velocity_zero_point(sol.wavelength(), t).to_value(u.m / u.s)
        zp0 = velocity_zero_point(ref.wavelength(), t).to_value(u.m / u.s)
        z.append(zp / sol.rv_accuracy.to_value(u.m / u.s))
        dz.append(zp - zp0)
        sys_.append(sol.budget()["systematic_m_s"])
    return {"res": res, "fwhm": fwhm_px, "t": t_char, "arc_err": arc_err, "span": (lo, hi),
            "rms": np.median(rms), "share": np.median(share), "pred": np.median(pred),
            "z": np.asarray(z),
            "sys_err": float(np.mean(dz)), "sys": float(np.mean(sys_)),
            "failed": sum(s is None for s in sols), "notes": notes,
            "n_used": res.arc_solution.n_lines}


def spectrograph_b(truth, prior, n_frames, seed):
    """Fresh frames of B, their true solutions, and the true curves' and the prior's
    calibrations of them."""
    rng = np.random.default_rng(seed)
    truths = distorted_solutions(n_frames, 4008, B_REF[0], B_REF[1], rng=rng)
    frames = [simulate_bayer_frame(truth, t, KAI11002, n_rows=64, temperature=6000 * u.K,
                                   rng=rng) for t in truths]
    sols_true, _ = _calibrate_b(truth, frames, truths)
    sols_prior, _ = _calibrate_b(prior, frames, truths, search=100 * u.AA)
    base = [_rms((s.wavelength() - t).to_value(u.AA), slice(None))
            for s, t in zip(sols_true, truths)]
    z_true = [velocity_zero_point(s.wavelength(), t).to_value(u.m / u.s)
              / s.rv_precision.to_value(u.m / u.s) for s, t in zip(sols_true, truths)]
    alone = [_rms((s.wavelength() - t).to_value(u.AA), slice(None))
             for s, t in zip(sols_prior, truths) if s is not None]
    return truths, frames, sols_true, base, z_true, alone


def lamps_main(args):
    truth = SensorResponse.builtin("canon-eos-5d-mark-ii")
    prior = perturbed_response(truth, seed=1, name="canon-eos-5d-mark-ii, another unit")
    neon = line_list("neon")
    # every characterisation (repeat k) calibrates its own fresh frames of B
    sets = [spectrograph_b(truth, prior, args.frames, args.seed + 11 + k)
            for k in range(args.repeats)]
    base = np.concatenate([b[3] for b in sets])
    z_true = np.concatenate([b[4] for b in sets])
    alone = np.concatenate([b[5] for b in sets])
    n_all = args.frames * args.repeats
    print("Truth: Canon EOS 5D Mark II (rawtoaces-data); prior: a perturbed copy (2 % gain, "
          "3 % tilt, 5 A shift, +-5 % ripple of 300 A per channel)")
    print(f"Spectrograph A: {args.continuum} halogen exposures per characterisation")
    print(f"Spectrograph B: {args.frames} fresh 6000 K frames per characterisation, 4700-7000 "
          "A over 4008 px (distorted), 64 rows")
    print(f"  true curves ({n_all} frames): lambda(x) rms (photon noise) median "
          f"{np.median(base):.3f} A, zero point / rv_precision RMS "
          f"{np.sqrt(np.mean(np.square(z_true))):.2f} (per set of {args.frames}: "
          + ", ".join(f"{np.sqrt(np.mean(np.square(b[4]))):.2f}" for b in sets) + ")")
    print(f"  prior alone: lambda(x) rms median {np.median(alone) if alone.size else np.nan:.1f} "
          f"A ({n_all - alone.size} of {n_all} frames did not converge)")
    cases = [("Ne + Hg", [neon, MERCURY], 500), ("Ne + Hg", [neon, MERCURY], 3000),
             ("Ne", [neon], 500), ("Ne", [neon], 3000)]
    print(f"\n{'lamps':8s} {'R':>5s} {'FWHM':>6s} {'span (A)':>13s} {'lines':>5s} "
          f"{'arc max':>8s} {'rms':>7s} {'share':>7s} {'pred':>6s} {'z rms':>6s} {'sys err':>8s} "
          f"{'budget':>7s} {'t (s)':>6s}  warnings on B")
    for name, lists, resolution in cases:
        zs, sys_z = [], []
        for k in range(args.repeats):
            truths, frames, sols_true = sets[k][:3]
            row = lamps_case(truth, prior, lists, resolution, frames, truths, sols_true,
                             args.seed + 100 * k + resolution, args.continuum)
            zs.append(row["z"])
            sys_z.append(row["sys_err"] / row["sys"])
            lo, hi = row["span"]
            print(f"{name:8s} {resolution:5d} {row['fwhm']:5.1f}p {lo:6.0f}-{hi:6.0f} "
                  f"{row['n_used']:5d} {row['arc_err']:7.4f}A {row['rms']:6.3f}A "
                  f"{row['share']:6.3f}A {row['pred']:5.3f}A "
                  f"{np.sqrt(np.mean(row['z'] ** 2)):6.2f} "
                  f"{row['sys_err']:7.0f}  {row['sys']:6.0f}  {row['t']:6.1f}  "
                  f"{'; '.join(sorted(row['notes'])) or '-'}"
                  + (f" ({row['failed']} failed)" if row["failed"] else ""))
        allz = np.concatenate(zs)
        print(f"{'':8s} {'':5s} all {len(allz)} z-scores: RMS {np.sqrt(np.mean(allz ** 2)):.2f};"
              f" systematic / budget per characterisation: "
              f"{', '.join(f'{v:+.2f}' for v in sys_z)}")
    print("\nrms: lambda(x) - truth over the constrained span, median over frames; share: "
          "refined minus true curves on the same frames (rms over the span, median); pred: "
          "the share the file's own errors predict (rms of the solutions' systematic "
          "lambda(x) sigma over the span, median); z: "
          "zero point / rv_accuracy; sys err: mean zero-point difference to the true curves "
          "(m/s), budget: the file's systematic (m/s); arc max: |lambda(x) - truth| of the "
          "arc solution on A")


if __name__ == "__main__":
    main()
