"""Figures of the planner: a sensor's curves, a prediction (like the paper's Fig. 7) and
the error against signal of several sensors (like its Fig. 8).

matplotlib's object interface (no pyplot state), so they work headless.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import astropy.units as u
import numpy as np

from .._utils.optional import figure_class

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["figure_sensor", "figure_prediction", "figure_signal_sweep"]

_COLOURS = {"R": "tab:red", "G": "tab:green", "B": "tab:blue", "G1": "tab:green",
            "G2": "darkgreen"}


def _colour(name, i):
    return _COLOURS.get(name, f"C{i}")


def figure_sensor(sensor) -> Figure:
    """QE (top) and colour fractions (bottom) of ``sensor`` over its whole table."""
    lo, hi = sensor.wavelength_range.value
    lam = np.linspace(lo, hi, 1200)
    qe = sensor.qe(lam * u.AA)
    frac = sensor.color_fraction(lam * u.AA)
    fig = figure_class("the planner's figures")(figsize=(7, 6), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    for i, c in enumerate(sensor.colors):
        top.plot(lam, qe[i], color=_colour(c, i), label=c)
        bottom.plot(lam, frac[i], color=_colour(c, i), label=c)
    source = sensor.meta.get("description") or sensor.meta.get("source", "")
    top.set_title(f"{sensor.name}" + (f"\n{source}" if source else ""), fontsize=9)
    top.set_ylabel("QE (pixel + filter)")
    bottom.set_ylabel("Colour fraction $F_c$")
    bottom.set_xlabel("Wavelength [Å]")
    top.legend(ncol=len(sensor.colors))
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    return fig


def _shade(ax, prediction):
    for rng, _ in prediction.unusable:
        ax.axvspan(*rng.value, color="0.85", zorder=0, lw=0)


def figure_prediction(prediction) -> Figure:
    """Colour fractions, per-pixel errors and the solution's error of a prediction.

    Top: the colour fractions with their stationary points (crosses); unusable
    sub-ranges shaded. Middle: the error of λ at each pixel from that position alone -
    the paper's Eqs. 10-11 for each colour (thin) and the Cramér-Rao bound of all
    colours jointly with the flux free (black), as in the paper's Fig. 7. Bottom: the
    bound on λ of the fitted λ(x) at every pixel for each flux model.
    """
    p = prediction
    s = p.setup
    lam = s.wavelength
    sensor = p.sensor
    fig = figure_class("the planner's figures")(figsize=(8, 8), layout="constrained")
    top, mid, bottom = fig.subplots(3, 1, sharex=True, height_ratios=[1, 1.3, 1])
    frac, _ = sensor.color_fraction_angstrom(lam)
    for i, c in enumerate(sensor.colors):
        top.plot(lam, frac[i], color=_colour(c, i), label=c)
    for point in p.stationary:
        i = sensor.colors.index(point.color)
        if point.kind != "flat":
            f = sensor.color_fraction(point.wavelength * u.AA, point.color)
            top.plot(point.wavelength, f, "x", color=_colour(point.color, i), ms=7)
    top.set_ylabel("$F_c$")
    top.legend(ncol=len(sensor.colors), fontsize=8)
    if p.paper_sigma is not None:
        for i, c in enumerate(sensor.colors):
            mid.plot(lam, p.paper_sigma[i].value, color=_colour(c, i), lw=0.8,
                     label=f"{c} alone (Eqs. 10-11)")
    with np.errstate(divide="ignore"):
        local = 1.0 / np.sqrt(p.information_per_angstrom * s.dispersion)
    mid.plot(lam, local, color="k", lw=1.2,
             label="all colours, flux free (Cramér-Rao, 10 Å mean information)")
    mid.set_yscale("log")
    finite = local[np.isfinite(local)]
    if finite.size:
        mid.set_ylim(0.3 * finite.min(), 100 * np.median(finite))
    mid.set_ylabel("σ(λ) of one pixel [Å]")
    mid.legend(fontsize=7, loc="upper left")
    for flux, bound in p.bounds.items():
        if bound.wavelength_sigma is not None:
            bottom.plot(lam, bound.wavelength_sigma, label=f"{flux} flux: zero point "
                        f"{bound.zero_point:.0f} m/s")
    bottom.set_ylabel("σ(λ) of the solution [Å]")
    bottom.set_xlabel("Wavelength [Å]")
    bottom.legend(fontsize=8)
    for ax in (top, mid, bottom):
        _shade(ax, p)
        ax.grid(alpha=0.3)
    det = s.detector
    top.set_title(f"{sensor.name} ({p.geometry}), {s.lamp_label}, well {det.well_depth:g} "
                  f"e-, read noise {det.read_noise:g} e-,\n{s.rows} rows x {s.exposures:g} "
                  f"exposure(s), {s.n_pixels} pixels; shaded: unusable", fontsize=9)
    return fig


def figure_signal_sweep(sweep) -> Figure:
    """Zero-point bound against signal for several sensors (like the paper's Fig. 8).

    ``sweep`` is the result of `~specutils_colorcal.planner.signal_sweep`.
    """
    fig = figure_class("the planner's figures")(figsize=(7, 5), layout="constrained")
    ax = fig.add_subplot()
    signal = sweep["signal"]
    for i, (name, values) in enumerate(sweep["bounds"].items()):
        ax.loglog(signal, values, color=f"C{i}", label=name)
        marker = sweep["marker"]
        ax.loglog(marker["signal"], marker["bounds"][name], "o", color=f"C{i}")
        if "improved" in sweep:
            imp = sweep["improved"]
            ax.loglog(imp["signal"], imp["bounds"][name], "o", color=f"C{i}", alpha=0.4)
    ax.set_xlabel("Signal per position at the brightest colour [e-]")
    ax.set_ylabel("Bound on the velocity zero point [m/s]")
    ax.set_title(sweep["title"], fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return fig
