"""The QA figure of a characterisation (`CharacterizationResult.plot_qa`).

Three panels, the wavelength span constrained by arc lines shaded in each:

1. the sensor file's curves (relative QE, or colour fractions) with their 2-sigma
   error bands; with a prior, the prior's curves dashed (on the same scale);
2. the residual of every measured arc line against wavelength with its error (one
   marker per arc frame; outliers crossed), and ticks along the bottom for the lines
   left out as blends or not found;
3. the continuum's measured colour fractions minus the model's, per column, with the
   fractions' 2-sigma band (the scale set by the constrained span's scatter).
"""

from __future__ import annotations

import astropy.units as u
import numpy as np

from .._utils.optional import figure_class

__all__ = ["qa_figure"]

_COLOURS = {"R": "C3", "G": "C2", "B": "C0"}
_MARKERS = "osD^v<>p*h"


def _shade(ax, span, label=None):
    lo, hi = span
    ax.axvspan(lo, hi, color="0.92", zorder=0, lw=0, label=label)


def _curves(ax, result, span):
    lam = result.wavelength.to_value(u.AA)
    sensor = result.sensor
    _shade(ax, span, "constrained by lines")
    absolute = result.absolute
    for i, c in enumerate(("R", "G", "B")):
        if absolute:
            y = sensor.qe_table(c)
            s = sensor.qe_uncertainty(c)
        else:
            y, s = result.fraction[i], result.fraction_uncertainty[i]
        ax.fill_between(lam, y - 2 * s, y + 2 * s, color=_COLOURS[c], alpha=0.3, lw=0)
        ax.plot(lam, y, color=_COLOURS[c], lw=1, label=f"{c} (band: 2 sigma)")
    prior = getattr(result, "_prior", None)
    if prior is not None:
        q = np.nan_to_num(prior.qe(lam * u.AA))
        scale = np.max(q) if np.max(q) > 0 else 1.0
        for i, c in enumerate(prior.colors[:3]):
            ax.plot(lam, q[i] / scale, ls="--", lw=0.8, color=_COLOURS.get(c, "0.4"))
        ax.plot([], [], ls="--", color="0.4", lw=0.8, label="prior")
    ax.set_ylabel("relative QE" if absolute else "colour fraction")
    ax.set_xlabel("wavelength (Å)")
    how = ("prior refined in place" if result.method == "prior" else
           f"{result.method}: knot spacing "
           f"{result.smoothing['knot_spacing'].to_value(u.AA):g} Å "
           f"({result.smoothing['criterion']})")
    ax.set_title(how)
    ax.legend(loc="best", fontsize="small")


def _residuals(ax, result, span):
    arc = result.arc_solution
    _shade(ax, span)
    ax.axhline(0.0, color="0.6", lw=0.8)
    table = arc.lines
    if table is None:  # a solution without its report: the residuals alone
        keep = ~arc.clipped
        ax.plot(arc.line_wavelengths[keep], arc.residuals[keep], "o", ms=4, ls="none",
                label="used")
    else:
        lam = np.asarray(table["wavelength"], dtype=float)
        resid = np.asarray(table["residual"], dtype=float)
        x_err = np.asarray(table["x_err"], dtype=float)
        x_err = np.where(np.isfinite(x_err), x_err, 0.0)
        pix = np.asarray(table["x"], dtype=float)
        disp = np.abs(arc.dispersion(np.where(np.isfinite(pix), pix, 0.0)).value)
        used = (table["status"] == "used") & np.isfinite(resid)
        outlier = table["reason"] == "outlier"
        for k in np.unique(np.asarray(table["frame"])):
            sel = used & (table["frame"] == k)
            name = str(table["list"][table["frame"] == k][0])
            ax.errorbar(lam[sel], resid[sel], yerr=x_err[sel] * disp[sel],
                        fmt=_MARKERS[int(k) % len(_MARKERS)], ms=4, lw=0.8,
                        label=f"frame {k} ({name.rsplit('/', 1)[-1]})")
        if outlier.any():
            ax.plot(lam[outlier], resid[outlier], "x", color="C3", ms=6, label="outlier")
        left = ((table["status"] == "rejected") & ~outlier
                & (table["reason"] != "outside the frame"))
        if left.any():
            ax.plot(lam[left], np.zeros(int(left.sum())), "|", color="0.3", ms=10,
                    transform=ax.get_xaxis_transform(),
                    label="left out (blend, not found)")
    ax.set_xlabel("wavelength (Å)")
    ax.set_ylabel("line residual (Å)")
    shifts = ""
    if arc.frame_shifts is not None and arc.frame_shifts.size > 1:
        shifts = ", frame shifts " + ", ".join(
            f"{v:+.2f}" for v in arc.frame_shifts.to_value(u.pix)[1:]) + " px"
    ax.set_title(f"arc solution: degree {arc.degree}, {arc.n_lines} lines, RMS "
                 f"{arc.rms.to_value(u.AA):.4f} Å{shifts}")
    ax.legend(loc="best", fontsize="small")


def _fractions(ax, result, span):
    meas = result.measurements
    lam = result.wavelength.to_value(u.AA)
    _shade(ax, span)
    ax.axhline(0.0, color="0.6", lw=0.8)
    continuum = result.method != "arc-lines"
    for i, c in enumerate(("R", "G", "B")):
        s = result.fraction_uncertainty[i]
        ax.plot(meas["wavelength"], meas[f"F_{c}"] - meas[f"model_{c}"], ".",
                ms=1.5 if continuum else 5, color=_COLOURS[c], alpha=0.5)
        ax.fill_between(lam, -2 * s, 2 * s, color=_COLOURS[c], alpha=0.15, lw=0)
    ax.set_ylabel("measured - model fraction")
    ax.set_xlabel("wavelength (Å)")
    wl = np.asarray(meas["wavelength"], dtype=float)
    lo, hi = np.nanmin(wl), np.nanmax(wl)
    ax.set_xlim(min(lo, span[0]) - 50, max(hi, span[1]) + 50)
    inside = (wl >= span[0]) & (wl <= span[1])
    resid = np.concatenate([np.asarray(meas[f"F_{c}"] - meas[f"model_{c}"])[inside]
                            for c in ("R", "G", "B")])
    resid = resid[np.isfinite(resid)]
    if resid.size > 10:  # the span's scatter, not the faint ends', sets the scale
        limit = 3.0 * float(np.percentile(np.abs(resid), 99))
        ax.set_ylim(-limit, limit)


def qa_figure(result, *, figure=None):
    """The three-panel QA figure of ``result`` (a `CharacterizationResult`).

    Returns
    -------
    `matplotlib.figure.Figure`
    """
    fig = figure_class("the characterisation's QA figure")(figsize=(8, 10)) \
        if figure is None else figure
    ax1, ax2, ax3 = fig.subplots(3, 1)
    span = tuple(float(v) for v in result.constrained_range.to_value(u.AA))
    _curves(ax1, result, span)
    _residuals(ax2, result, span)
    _fractions(ax3, result, span)
    fig.tight_layout()
    return fig
