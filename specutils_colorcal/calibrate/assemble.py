"""Assemble: a fit's result turned into a `ColorWavelengthSolution`, for every path.

The one place that builds the per-column QA samples table, the quality numbers, the
provenance meta and the warnings, whatever the input (Bayer frame, sequential-filter
observation) and the estimator (forward model, the paper's).
"""

from __future__ import annotations

import astropy.units as u
import numpy as np
from astropy.table import Table

from .._utils.warn import collected_messages
from .._version import __version__
from ..fit.models import model_wavelengths
from .diagnostics import (column_line_fraction, line_fraction, moved_spectrum_warning,
                          quality_warnings, second_order_span)
from ..solution import ColorWavelengthSolution
from ..solution.spectrum import flux_per_pixel

__all__ = ["assemble_solution", "assemble_paper_solution", "samples_table"]


def samples_table(prepared, result) -> Table:
    """Per-column QA rows of a forward fit (the columns `ColorWavelengthSolution` needs).

    ``fractions_observed``/``fractions_model`` (shape (n, K)) are every sample's share
    of its column, in the order of the column's ``colors`` label (``R/G1``,
    ``B/G/R/I``), each sample divided by its profile share and gain factor (so they
    compare with the sensor's colour fractions); ``fraction_observed``/``fraction_model``
    are the first sample's share; ``normalized_residual`` is one N(0, 1) number per
    column (`~specutils_colorcal.fit.result.FitResult.column_residual`).
    """
    samples = prepared.samples
    valid = np.isfinite(result.local_wavelength)
    scale = samples.weight * np.exp(result.log_gain)[samples.group]
    with np.errstate(invalid="ignore", divide="ignore"):
        obs = samples.counts[:, valid] / scale[:, valid]
        mod = result.model_counts[:, valid] / scale[:, valid]
        frac_obs = obs / np.nansum(obs, axis=0)
        frac_mod = mod / np.nansum(mod, axis=0)
    table = Table()
    table["x"] = samples.x[valid]
    table["colors"] = np.asarray(prepared.labels)[valid]
    table["wavelength_estimate"] = result.local_wavelength[valid] * u.AA
    table["wavelength_estimate_err"] = result.local_sigma[valid] * u.AA
    table["fraction_observed"] = frac_obs[0]
    table["fraction_model"] = frac_mod[0]
    table["fractions_observed"] = frac_obs.T
    table["fractions_model"] = frac_mod.T
    table["normalized_residual"] = result.column_residual()[valid]
    if samples.n_segments > 1:
        table["frame"] = samples.segment[valid]
    return table


def _second_order(quality, calibrator, ref_model, n_pixels: int) -> None:
    """``quality["second_order_light"]``: the first-order range (Å) the grating's second
    order can reach, when it can (the once-per-process warning's information, per fit)."""
    lam = model_wavelengths(ref_model, np.array([0.0, n_pixels - 1.0]))
    span = second_order_span(calibrator.sensor, float(np.min(lam)), float(np.max(lam)),
                             cut_on=calibrator.order_filter_cut_on,
                             fitted="order2" in calibrator.fit_options.nuisances)
    if span is not None:
        quality["second_order_light"] = [round(float(v), 1) for v in span]


def _meta(calibrator, prepared, ref_model, source, estimator: str) -> dict:
    meta = {"sensor": str(calibrator.sensor.name), "reference": repr(ref_model),
            "sensor_uncertainty": calibrator.sensor.uncertainty_status,
            "estimator": estimator, "package_version": __version__,
            "input": "" if source is None else str(source)}
    lsf = calibrator.sensor.meta.get("lsf_sigma_angstrom")
    if lsf is not None:
        meta["lsf_sigma_angstrom"] = float(lsf)
    meta.update(prepared.samples.meta)
    return meta


def assemble_solution(calibrator, prepared, result, ref_model, source, *,
                      flux_model: str, sensitivity=None,
                      nuisances=None) -> ColorWavelengthSolution:
    """The solution of a forward fit (samples table, quality, meta; warnings given)."""
    table = samples_table(prepared, result)
    valid = np.isfinite(result.local_wavelength)
    red_chi2 = result.reduced_chi2
    quality = {"iterations": int(result.iterations),
               "reduced_chi2": float(red_chi2), "dof": int(result.dof),
               "excluded": {k: int(v) for k, v in prepared.excluded.items()},
               "masked_fraction": float(prepared.samples.masked_fraction),
               "misfit": float(np.sqrt(max(red_chi2, 0.0))), "snr": float(prepared.snr),
               "method": "forward", "flux": flux_model,
               "line_fraction": line_fraction(result.flux[valid],
                                              result.flux_sigma[valid])}
    if prepared.samples.meta.get("masked_sources"):
        quality["masked_sources"] = list(prepared.samples.meta["masked_sources"])
    drift = None
    kind, degree = calibrator.fit_options.model, calibrator.fit_options.degree
    if prepared.mode == "sequential":
        quality.update(mode="sequential", drift_fitted=bool(prepared.fit_groups),
                       n_frames=int(prepared.samples.n_groups))
        factors = np.exp(result.log_gain)
        drift = {name: (float(factors[i]), float(factors[i] * result.log_gain_sigma[i]))
                 for i, name in enumerate(prepared.group_names)}
        estimator = f"sequential forward ({kind}, degree {degree})"
    else:
        quality["row_balance"] = (float(np.exp(result.log_gain[1])) if prepared.fit_groups
                                  else 1.0)
        estimator = f"forward ({kind}, degree {degree}, {flux_model} flux)"
        moved_spectrum_warning(calibrator.sensor, result.model, prepared.n_dispersion)
    _second_order(quality, calibrator, ref_model, prepared.n_dispersion)
    quality_warnings(quality)
    quality["warnings"] = collected_messages() or []
    flux = sigma = None
    samples = prepared.samples
    if samples.n_segments == 1:  # one exposure: one flux per pixel (the source spectrum)
        flux, sigma = flux_per_pixel(samples.x, result.flux, result.flux_sigma,
                                     prepared.n_dispersion, samples.gain)
    return ColorWavelengthSolution(
        result.model,
        result.covariance if sensitivity is None else (result.covariance, sensitivity),
        n_pixels=prepared.n_dispersion,
        dispersion_axis=prepared.dispersion_axis, samples=table, quality=quality,
        meta=_meta(calibrator, prepared, ref_model, source, estimator),
        reference_model=ref_model, drift=drift, nuisances=nuisances,
        spectrum=None if flux is None else (flux, sigma))


def assemble_paper_solution(calibrator, prepared, cell_fit, ref_model,
                            source) -> ColorWavelengthSolution:
    """The solution of the paper's estimator (no per-column samples; no iterations: its
    inversions take a fixed number of Newton steps, its fit is linear)."""
    red_chi2 = cell_fit.reduced_chi2
    quality = {"reduced_chi2": float(red_chi2), "dof": int(cell_fit.dof),
               "masked_fraction": float(prepared.samples.masked_fraction),
               "misfit": float(np.sqrt(red_chi2)), "snr": float(prepared.snr),
               "method": "paper", "flux": "per-position", "row_balance": 1.0,
               "line_fraction": column_line_fraction(prepared.samples.counts)}
    moved_spectrum_warning(calibrator.sensor, cell_fit.model, prepared.n_dispersion)
    _second_order(quality, calibrator, ref_model, prepared.n_dispersion)
    quality_warnings(quality)
    quality["warnings"] = collected_messages() or []
    fit = calibrator.fit_options
    estimator = f"paper ({fit.model}, degree {fit.degree})"
    covariance = cell_fit.covariance if cell_fit.sensitivity is None else (
        cell_fit.covariance, cell_fit.sensitivity)
    return ColorWavelengthSolution(
        cell_fit.model, covariance, n_pixels=prepared.n_dispersion,
        dispersion_axis=prepared.dispersion_axis, quality=quality,
        meta=_meta(calibrator, prepared, ref_model, source, estimator),
        reference_model=ref_model)
