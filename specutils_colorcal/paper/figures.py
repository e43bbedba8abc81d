"""Figures of the paper's Sections 2-3 made from this package's own computations.

PNG analogues of Fig. 3 (colour fractions), Fig. 4 (an observation in signal and in
colour-fraction form), Fig. 6 (distorted solutions and their recovery errors),
Fig. 7 (per-colour wavelength errors with the Eq. 10/11 1-sigma bounds) and Fig. 8
(RV error against signal for several sensors, single exposure and improved). They
use matplotlib's object interface (no global pyplot state), so they work headless.
"""

from __future__ import annotations

import os
from pathlib import Path

import astropy.units as u
import numpy as np

from .._utils.files import atomic_output, check_output
from .._utils.optional import figure_class
from ..detector import Detector
from ..sensor import SensorResponse
from ..simulate.paper import simulate_paper_observation
from ..simulate.solutions import linear_reference
from .budget import error_budget
from .montecarlo import MonteCarloResult, signal_sweep

__all__ = ["figure_color_fractions", "figure_observation", "figure_distortions",
           "figure_wavelength_errors", "figure_signal_sweep", "write_paper_figures",
           "FIG8_SENSORS", "FIGURE_NAMES"]

_COLOURS = {"R": "tab:red", "G": "tab:green", "B": "tab:blue", "G1": "tab:green",
            "G2": "darkgreen"}

FIG8_SENSORS = {
    # name: (well depth e-, read noise e-, bits) - the sensors marked in the paper's Fig. 8.
    "Canon S70": (8000.0, 10.0, 12),
    "KAI-11002": (60000.0, 30.0, 14),
    "KAF-4320": (350000.0, 15.0, 16),
}


def _colour(name, i):
    return _COLOURS.get(name, f"C{i}")


def figure_color_fractions(sensor: SensorResponse, *, start=4000 * u.AA, end=7500 * u.AA):
    """Fig. 3: F_c(λ) of every colour."""
    lo = max(start.to_value(u.AA), sensor.wavelength_range[0].value)
    hi = min(end.to_value(u.AA), sensor.wavelength_range[1].value)
    lam = np.linspace(lo, hi, 1000)
    frac = sensor.color_fraction(lam * u.AA)
    fig = figure_class("the paper's figures")(figsize=(7, 4), layout="constrained")
    ax = fig.add_subplot()
    for i, c in enumerate(sensor.colors):
        ax.plot(lam, frac[i], color=_colour(c, i), label=c)
    ax.set_xlabel("Wavelength [Å]")
    ax.set_ylabel("Colour fraction $F_c$")
    ax.set_title(f"Colour fractions of {sensor.name} (Eq. 2)")
    ax.legend()
    ax.grid(alpha=0.3)
    return fig


def figure_observation(sensor: SensorResponse, detector: Detector | None = None, *,
                       temperature=6000 * u.K, seed=0):
    """Fig. 4: a simulated blackbody observation as signal and as colour fractions."""
    detector = Detector() if detector is None else detector
    lam = linear_reference()
    obs = simulate_paper_observation(sensor, lam, detector, temperature=temperature, seed=seed)
    x = np.arange(lam.size)
    electrons = obs.adu * detector.gain
    frac = obs.adu / obs.adu.sum(axis=0)
    fig = figure_class("the paper's figures")(figsize=(7, 6), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    for i, c in enumerate(sensor.colors):
        top.plot(x, electrons[i] / detector.well_depth, color=_colour(c, i), lw=0.6, label=c)
        bottom.plot(x, frac[i], color=_colour(c, i), lw=0.6, label=c)
    top.set_ylabel("Signal / well depth")
    top.set_title(f"{temperature:g} blackbody on {sensor.name}")
    top.legend()
    bottom.set_ylabel("Colour fraction (Eq. 4)")
    bottom.set_xlabel("Pixel along the dispersion")
    return fig


def figure_distortions(result: MonteCarloResult):
    """Fig. 6: distorted solutions minus reference (solid) and recovery errors (dashed)."""
    ex = result.examples
    x = np.arange(ex["reference"].size)
    fig = figure_class("the paper's figures")(figsize=(7, 4), layout="constrained")
    ax = fig.add_subplot()
    for i in range(ex["true"].shape[0]):
        dev = (ex["true"][i] - ex["reference"]).to_value(u.AA)
        err = (ex["recovered"][i] - ex["true"][i]).to_value(u.AA)
        line, = ax.plot(x, dev, lw=1.2)
        ax.plot(x, _running_mean(err, 101), ls="--", lw=0.8, color=line.get_color())
    ax.set_xlabel("Pixel along the dispersion")
    ax.set_ylabel("Wavelength [Å]")
    ax.set_title("Distorted minus reference (solid); recovered minus distorted, "
                 "101-px mean (dashed)", fontsize=9)
    ax.grid(alpha=0.3)
    return fig


def _running_mean(values, width):
    values = np.where(np.isfinite(values), values, 0.0)
    kernel = np.ones(width) / width
    return np.convolve(values, kernel, mode="same")


def figure_wavelength_errors(result: MonteCarloResult, colors):
    """Fig. 7: per-colour wavelength error of one run with the predicted 1-sigma bounds,
    and the best colour at each location."""
    ex = result.examples
    x = np.arange(ex["reference"].size)
    true = ex["true"][0].to_value(u.AA)
    est = ex["estimates"][:, 0].to_value(u.AA)
    sig = ex["sigma"][:, 0].to_value(u.AA)
    k = len(colors)
    fig = figure_class("the paper's figures")(figsize=(7, 2.2 * (k + 1)), layout="constrained")
    axes = fig.subplots(k + 1, 1, sharex=True)
    for i, c in enumerate(colors):
        axes[i].plot(x, est[i] - true, ",", color=_colour(c, i))
        axes[i].plot(x, sig[i], color="k", lw=0.8)
        axes[i].plot(x, -sig[i], color="k", lw=0.8)
        axes[i].set_ylim(-5, 5)
        axes[i].set_ylabel(f"{c} error [Å]")
    best = np.nanargmin(np.where(np.isfinite(sig), sig, np.inf), axis=0)
    cols = np.arange(x.size)
    axes[k].plot(x, est[best, cols] - true, ",", color="k")
    axes[k].plot(x, sig[best, cols], color="tab:orange", lw=0.8)
    axes[k].plot(x, -sig[best, cols], color="tab:orange", lw=0.8)
    axes[k].set_ylim(-2, 2)
    axes[k].set_ylabel("best colour [Å]")
    axes[k].set_xlabel("Pixel along the dispersion")
    axes[0].set_title("Recovered minus true wavelength, with the Eq. 10/11 1-sigma bounds")
    return fig


def figure_signal_sweep(sensor: SensorResponse, *, improved_exposures: int = 4,
                        improved_pixels: int = 20):
    """Fig. 8: RV error against signal, with the paper's sensors single and improved."""
    single = signal_sweep(sensor)
    fig = figure_class("the paper's figures")(figsize=(7, 5), layout="constrained")
    ax = fig.add_subplot()
    ax.loglog(single["signal"], single["rv_predicted"].to_value(u.m / u.s), "k-",
              label="Eq. 14 prediction")
    ax.loglog(single["signal"], single["rv_crlb"].to_value(u.m / u.s), "k:",
              label="Cramér-Rao bound")
    for i, (name, (well, rn, bits)) in enumerate(FIG8_SENSORS.items()):
        for n_exp, n_pix, style in ((1, 1, "o"), (improved_exposures, improved_pixels, "s")):
            sweep = signal_sweep(sensor, well_depths=[well], read_noise=rn, bits=bits,
                                 exposures=n_exp, pixels_per_colour=n_pix)
            s = sweep["signal"][0]
            rv = sweep["rv_predicted"][0].to_value(u.m / u.s)
            bold = n_exp == 1
            ax.loglog([s], [rv], style, color=f"C{i}", alpha=1.0 if bold else 0.45,
                      ms=8 if bold else 7,
                      label=name if bold else f"{name}, {n_exp} exp. x {n_pix} px")
    ax.set_xlabel("Electrons at the brightest pixel (combined)")
    ax.set_ylabel("RV error from calibration [m/s]")
    ax.set_title(f"RV error against signal ({sensor.name})")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return fig


#: The files `write_paper_figures` writes, in order.
FIGURE_NAMES = ("fig3_color_fractions.png", "fig4_observation.png", "fig6_distortions.png",
                "fig7_wavelength_errors.png", "fig8_signal_sweep.png")


def write_paper_figures(directory: str | os.PathLike, sensor: SensorResponse,
                        result: MonteCarloResult, detector: Detector | None = None, *,
                        overwrite: bool = False, temperature=6000 * u.K,
                        progress=None) -> list[Path]:
    """Write fig3.png, fig4.png, fig6.png, fig7.png and fig8.png into ``directory``.

    Every figure is drawn and rendered before the first file is written, so a failure
    leaves no partial set; ``progress(done)``, if given, is called after each figure
    is drawn (``done`` = 1 .. ``len(FIGURE_NAMES)``).
    """
    import io

    directory = Path(directory)
    if not directory.is_dir():
        raise FileNotFoundError(f"plot directory {directory} does not exist; create it first")
    # Refuse before writing anything, so an existing file never leaves a partial set.
    for name in FIGURE_NAMES:
        check_output(directory / name, overwrite=overwrite)
    makers = (lambda: figure_color_fractions(sensor),
              lambda: figure_observation(sensor, detector, temperature=temperature),
              lambda: figure_distortions(result),
              lambda: figure_wavelength_errors(result, sensor.colors),
              lambda: figure_signal_sweep(sensor))
    rendered = {}
    for done, (name, make) in enumerate(zip(FIGURE_NAMES, makers), start=1):
        buffer = io.BytesIO()
        make().savefig(buffer, dpi=110, format="png")
        rendered[name] = buffer.getvalue()
        if progress is not None:
            progress(done)
    written = []
    for name, data in rendered.items():
        path = directory / name
        with atomic_output(path, overwrite=overwrite) as tmp:
            with open(tmp, "wb") as handle:
                handle.write(data)
        written.append(path)
    return written


def rv_improvement_factor(sensor, *, base=(60000.0, 30.0, 14), improved_well=350000.0,
                          exposures: int = 4, pixels_per_colour: int = 20) -> float:
    """Eq. 14 error of the base sensor / that of the paper's improved configuration."""
    well, rn, bits = base
    b0 = error_budget(sensor, Detector(well_depth=well, read_noise=rn, bits=bits))
    b1 = error_budget(sensor, Detector(well_depth=improved_well, read_noise=rn, bits=bits),
                      exposures=exposures, pixels_per_colour=pixels_per_colour)
    return float(b0.rv_predicted / b1.rv_predicted)
