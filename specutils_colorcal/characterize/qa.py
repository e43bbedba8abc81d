"""The QA figure of a characterisation (`CharacterizationResult.plot_qa`).

Three panels, the wavelength span constrained by arc lines shaded in each:

1. the sensor file's curves (relative QE, or colour fractions) with their 2-sigma
   error bands; with a prior, the prior's curves dashed (on the same scale);
2. the residual of every measured arc line against wavelength (one marker per arc
   frame; outliers crossed), and ticks along the bottom for the lines left out as
   blends or not found;
3. the continuum's measured colour fractions minus the model's, per column, with the
   fractions' 2-sigma band.
"""

from __future__ import annotations

import astropy.units as u
import numpy as np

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
    frames = np.zeros(arc.line_pixels.size, int) if arc.line_frames is None else arc.line_frames
    table = arc.lines
    names = {}
    if table is not None:
        for row in table:
            names[int(row["frame"])] = str(row["list"])
    for k in np.unique(frames):
        sel = frames == k
        keep = sel & ~arc.clipped
        m = _MARKERS[int(k) % len(_MARKERS)]
        ax.plot(arc.line_wavelengths[keep], arc.residuals[keep], m, ms=4, ls="none",
                label=f"frame {k} ({names.get(int(k), 'lines')})")
        out = sel & arc.clipped
        if out.any():
            ax.plot(arc.line_wavelengths[out], arc.residuals[out], "x", color="C3", ms=6)
    if arc.clipped.any():
        ax.plot([], [], "x", color="C3", label="outlier")
    if table is not None:
        left = table[(table["status"] == "rejected") & (table["reason"] != "outlier")
                     & (table["reason"] != "outside the frame")]
        if len(left):
            ax.plot(np.asarray(left["wavelength"]), np.zeros(len(left)), "|", color="0.3",
                    ms=10, transform=ax.get_xaxis_transform(), label="left out (blend, "
                    "not found)")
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
    lo, hi = np.nanmin(meas["wavelength"]), np.nanmax(meas["wavelength"])
    ax.set_xlim(min(lo, span[0]) - 50, max(hi, span[1]) + 50)


def qa_figure(result, *, figure=None):
    """The three-panel QA figure of ``result`` (a `CharacterizationResult`).

    Returns
    -------
    `matplotlib.figure.Figure`
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 10)) if figure is None else figure
    ax1, ax2, ax3 = fig.subplots(3, 1)
    span = tuple(float(v) for v in result.constrained_range.to_value(u.AA))
    _curves(ax1, result, span)
    _residuals(ax2, result, span)
    _fractions(ax3, result, span)
    fig.tight_layout()
    return fig
