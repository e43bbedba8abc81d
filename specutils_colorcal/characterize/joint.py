"""One λ(x) for all arc frames: the joint fit, the iterations, and the line report.

`identify_arcs` runs `~specutils_colorcal.characterize.lines` from an approximate
solution to the final `~specutils_colorcal.characterize.ArcSolution`: alignment, then
line measurement and `fit_frames` in turn with a shrinking tolerance. `fit_frames`
fits ``λ = P(x - s_f)`` to the measured line groups of every frame f: P a polynomial
of the first frame's pixel (``Shift(-ref_pixel) | Polynomial1D``, specreduce's form),
``s_0 = 0`` and one pixel shift per other frame, each group weighted by its centre's
error (with a floor of `CENTRE_FLOOR` pixels for what a Gaussian profile does not
model), 3-sigma clipping on the normalised residuals. The coefficients' covariance
is the fit's (the shifts marginalised), scaled by the reduced chi-square when above 1.
"""

from __future__ import annotations

import astropy.units as u
import numpy as np
from astropy.modeling import models
from astropy.table import Table
from scipy.optimize import least_squares

from ..exceptions import CalibrationError
from .arc import ArcSolution, gate_arc_solution
from .lines import FWHM_PER_SIGMA, align, measure_features, measure_lsf

__all__ = ["fit_frames", "identify_arcs", "line_report", "CENTRE_FLOOR"]

#: Added in quadrature to every measured centre's error (pixels).
CENTRE_FLOOR = 0.02


def _poly(coef, t):
    return np.polynomial.polynomial.polyval(t, coef)


def _dpoly(coef, t):
    return np.polynomial.polynomial.polyval(t, np.polynomial.polynomial.polyder(coef))


def fit_frames(x, lam, x_err, frame, n_frames, degree, ref, *, robust=False, keep=None):
    """Weighted fit of ``λ = P(x - s_f)``; returns (coef, shifts, cov, shift_err, resid)."""
    x, lam, x_err, frame = (np.asarray(a) for a in (x, lam, x_err, frame))
    keep = np.ones(x.size, bool) if keep is None else keep
    err = np.sqrt(x_err**2 + CENTRE_FLOOR**2)
    coef0 = np.polynomial.polynomial.polyfit(x[keep] - ref, lam[keep], degree)
    p0 = np.concatenate([coef0, np.zeros(n_frames - 1)])

    def shifts(p):
        return np.concatenate([[0.0], p[degree + 1:]])[frame]

    def resid(p):
        t = x - shifts(p) - ref
        scale = np.abs(_dpoly(p[:degree + 1], t)) * err
        return ((lam - _poly(p[:degree + 1], t)) / scale)[keep]

    fit = least_squares(resid, p0, loss="soft_l1" if robust else "linear", f_scale=3.0,
                        x_scale="jac")
    p = fit.x
    r = fit.fun
    dof = max(int(keep.sum()) - p.size, 1)
    chi2 = float(np.sum(resid(p) ** 2)) / dof
    try:
        cov = np.linalg.inv(fit.jac.T @ fit.jac) * max(chi2, 1.0)
    except np.linalg.LinAlgError:
        cov = np.linalg.pinv(fit.jac.T @ fit.jac) * max(chi2, 1.0)
    del r
    coef, s = p[:degree + 1], np.concatenate([[0.0], p[degree + 1:]])
    s_err = np.concatenate([[0.0], np.sqrt(np.diag(cov)[degree + 1:])])
    t = x - s[frame] - ref
    residual = lam - _poly(coef, t)
    normalised = residual / (np.abs(_dpoly(coef, t)) * err)
    return coef, s, cov[:degree + 1, :degree + 1], s_err, residual, normalised, chi2


def weighted_rms(resid, err) -> float:
    """RMS of ``resid`` weighted by ``1/err²`` (Å): a faint line's large but expected
    residual counts as much as its centre is known, not as much as a bright line's."""
    w = 1.0 / np.asarray(err, float) ** 2
    return float(np.sqrt(np.sum(w * np.asarray(resid, float) ** 2) / np.sum(w)))


def _inverse(coef, ref, n):
    """x(λ) of the polynomial, by interpolation over the frame extended by 20 %."""
    xg = np.linspace(-0.2 * n, 1.2 * n, 4 * n)
    lg = _poly(coef, xg - ref)
    order = np.argsort(lg)
    return lambda lam: np.interp(lam, lg[order], xg[order], left=np.nan, right=np.nan)


def _initial_positions(initial, n):
    """x(λ) of the approximate solution (px -> Å callable), extrapolated linearly."""
    xg = np.arange(n, dtype=float)
    lg = np.asarray(initial(xg), dtype=float)
    order = np.argsort(lg)
    ls, xs = lg[order], xg[order]
    slope_lo = (xs[1] - xs[0]) / (ls[1] - ls[0])
    slope_hi = (xs[-1] - xs[-2]) / (ls[-1] - ls[-2])

    def positions(frame, lam):
        lam = np.asarray(lam, float)
        out = np.interp(lam, ls, xs)
        out = np.where(lam < ls[0], xs[0] + (lam - ls[0]) * slope_lo, out)
        return np.where(lam > ls[-1], xs[-1] + (lam - ls[-1]) * slope_hi, out)

    return positions


def _measured(features):
    return [f for f in features if f.status == "measured"]


def identify_arcs(frames, initial, *, degree, line_fwhm=None, shift_tol, scale_tol,
                  window_tol, n_found=None):
    """Identify and measure the lines of ``frames`` from the approximate ``initial``
    solution (px -> Å) and fit one λ(x): the final `ArcSolution`.

    ``shift_tol``/``window_tol`` (pixels) and ``scale_tol`` (relative) bound the
    alignment's search.
    """
    n = frames[0].n
    ref = 0.5 * (n - 1)
    n_frames = len(frames)
    sigma = measure_lsf(frames, None if line_fwhm is None else float(line_fwhm))
    positions = _initial_positions(initial, n)
    pos = align(frames, positions, sigma, shift_tol=shift_tol, scale_tol=scale_tol,
                window_tol=window_tol)
    tol = max(2.5 * sigma, 5.0)
    need = degree + 2
    previous = None
    for iteration in range(6):
        features = []
        for f in frames:
            stage = (f"measuring the lines, pass {iteration + 1}" if n_frames == 1 else
                     f"measuring the lines of arc #{f.index}, pass {iteration + 1}")
            features.extend(measure_features(f, pos(f, f.wavelengths), sigma, tol,
                                             stage=stage))
        good = _measured(features)
        for k in range(n_frames):
            if not any(f.frame == k for f in good):
                raise CalibrationError(
                    f"no line of {frames[k].label!r} was identified in arc frame #{k}; "
                    "check the list belongs to this lamp and covers the frame")
        if len(good) < need + n_frames - 1:
            raise CalibrationError(
                f"only {len(good)} lines (or blends) of the line list were identified in the "
                f"arc frame(s); a degree-{degree} solution needs at least "
                f"{need + n_frames - 1}: check the line lists belong to these lamps and cover "
                "the frames, or lower degree=")
        x = np.array([f.x for f in good])
        lam = np.array([f.wavelength for f in good])
        x_err = np.array([f.x_err for f in good])
        fr = np.array([f.frame for f in good])
        keep = np.ones(x.size, bool)
        coef, s, cov, s_err, resid, z, chi2 = fit_frames(x, lam, x_err, fr, n_frames, degree,
                                                         ref, robust=iteration == 0)
        for _ in range(6):
            scale = max(1.4826 * float(np.median(np.abs(z[keep]))), 1.0)
            new = np.abs(z) <= 3.0 * scale
            if new.sum() < need + n_frames - 1 or np.array_equal(new, keep):
                break
            keep = new
            coef, s, cov, s_err, resid, z, chi2 = fit_frames(x, lam, x_err, fr, n_frames,
                                                             degree, ref, keep=keep)
        disp = np.abs(_dpoly(coef, x - s[fr] - ref))
        rms_px = float(np.sqrt(np.mean((resid[keep] / disp[keep]) ** 2)))
        widths = [f.sigma for f in good if f.lines.size == 1 and not f.tied]
        if len(widths) >= 3:
            sigma = float(np.median(widths))
        inverse = _inverse(coef, ref, n)

        def pos(frame, wl, _inv=inverse, _s=s):
            return _inv(wl) + _s[frame.index]

        used = frozenset((f.frame, f.wavelength) for f, k in zip(good, keep) if k)
        if used == previous and iteration >= 1:
            break
        previous = used
        # shrinking: a fit gone wrong (an RMS of hundreds of pixels) must not widen the
        # windows to a scan of the whole frame at every line
        tol = min(tol, max(3.0 * rms_px, 0.75 * sigma, 1.0))
    for f, k, r in zip(good, keep, resid):
        f.residual = float(r)
        if not k:
            f.status = "outlier"
            f.note = f"residual {r:+.3f} Angstrom, beyond 3 sigma of the fit"
    params = {f"c{i}": float(c) for i, c in enumerate(coef)}
    model = models.Shift(-ref) | models.Polynomial1D(degree, **params)
    rms = weighted_rms(resid[keep], (disp * np.sqrt(x_err**2 + CENTRE_FLOOR**2))[keep])
    n_meas = len(good)
    gate_arc_solution(model, rms, int(keep.sum()), n_meas if n_found is None else n_found, n)
    lo, hi = float(np.min(lam[keep])), float(np.max(lam[keep]))
    report = line_report(frames, features)
    return ArcSolution(
        model=model, degree=degree, ref_pixel=float(ref),
        covariance=cov, line_pixels=x, line_wavelengths=lam, residuals=resid,
        clipped=~keep, rms=rms * u.AA, n_detected=n_meas, n_pixels=n, line_frames=fr,
        frame_shifts=s * u.pix, frame_shift_errors=s_err * u.pix,
        lsf_fwhm=FWHM_PER_SIGMA * sigma * u.pix, lines=report,
        constrained_range=[lo, hi] * u.AA), features


def line_report(frames, features) -> Table:
    """Every line of every list: frame, wavelength, status (used/rejected), reason."""
    rows = []
    for f in features:
        for j, k in enumerate(f.lines):
            frame = frames[f.frame]
            used = f.status == "measured"
            ref = j == f.ref
            reason = "" if used else f.status
            note = f.note
            if used and not ref:
                note = f"in the blend measured at {f.wavelength:.2f} Angstrom"
            rows.append((f.frame, frame.label, float(frame.wavelengths[k]),
                         float(frame.intensities[k]), "used" if used else "rejected",
                         reason, note, f.x if ref else np.nan, f.x_err if ref else np.nan,
                         getattr(f, "residual", np.nan) if ref else np.nan))
    names = ("frame", "list", "wavelength", "intensity", "status", "reason", "note", "x",
             "x_err", "residual")
    table = Table(rows=rows, names=names) if rows else Table(names=names)
    table["wavelength"].unit = u.AA
    table["x"].unit = u.pix
    table["x_err"].unit = u.pix
    table["residual"].unit = u.AA
    table.sort(["frame", "wavelength"])
    return table
