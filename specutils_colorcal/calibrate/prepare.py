"""Prepare: every accepted input of the calibrator, turned into the samples it fits.

One normaliser per input form (as specreduce's ``core.py`` has one per image form):

=================================================  ===================================
a raw Bayer frame (`~astropy.nddata.CCDData`)      noise model from its header (or the
                                                   detector), colour samples extracted
                                                   (`specutils_colorcal.extract`)
already extracted samples (`ExtractedColors`)      noise model from the detector
a sequence of Bayer frames of one set-up           each prepared, the samples joined
                                                   (`Samples.concatenate`: the flux
                                                   free per frame and column)
anything with ``forward_data`` (the sequential-    its own samples
filter observation)
=================================================  ===================================

Each returns a `PreparedInput`: the `~specutils_colorcal.fit.samples.Samples` and what
the assembly needs to describe them (mode, labels, signal-to-noise, provenance).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..detector import frame_noise_model
from ..exceptions import CalibrationError
from ..extract import ExtractedColors, ExtractionOptions, extract_colors
from ..fit.samples import Samples

__all__ = ["PreparedInput", "prepare_input", "relabel", "median_snr"]


@dataclasses.dataclass(frozen=True)
class PreparedInput:
    """An input of the calibrator, ready for the fit.

    Attributes
    ----------
    samples : `~specutils_colorcal.fit.samples.Samples`
    n_dispersion : int
        Pixels along the dispersion.
    dispersion_axis : int
    mode : str
        ``"bayer"`` or ``"sequential"``.
    snr : float
        Median signal-to-noise ratio per position.
    fit_groups : bool
        Whether the group gains are fitted (row balance of a narrow trace; lamp drift).
    group_names : tuple of str
        The groups (colour rows; filters).
    labels : list of str
        Per column, the channels its samples hold (QA).
    extracted : `~specutils_colorcal.extract.ExtractedColors` or None
        The extraction (a single Bayer frame).
    excluded : dict
        Pixels excluded, by reason (Bayer frames; summed over a stack).
    n_frames : int
        Exposures in the samples (a stack of frames).
    frames : tuple
        ``(extraction, gain, read_noise)`` of every Bayer frame, from which `relabel`
        builds the samples of another CFA pattern.
    """

    samples: Samples
    n_dispersion: int
    dispersion_axis: int
    mode: str
    snr: float
    fit_groups: bool
    group_names: tuple
    labels: list
    extracted: ExtractedColors | None = None
    excluded: dict = dataclasses.field(default_factory=dict)
    n_frames: int = 1
    frames: tuple = ()


def median_snr(samples: Samples) -> float:
    """Median over the fully usable columns of the summed signal-to-noise ratio."""
    valid = samples.valid
    g = float(samples.gain)
    signal = np.where(valid, samples.counts, 0.0) * g
    var = np.maximum(signal, 0.0) + np.where(valid, samples.read_var, 0.0) * g * g
    cols = valid.all(axis=0)
    if not cols.any():
        return 0.0
    per = signal.sum(axis=0)[cols] / np.sqrt(np.maximum(var.sum(axis=0)[cols], 1e-30))
    return float(np.median(per))


def _check_snr(snr: float, min_snr: float, what: str, samples: Samples | None = None) -> None:
    if snr < 0 or snr != snr:
        raise CalibrationError(
            f"{what} has no positive signal along the trace (median SNR per position "
            f"{snr:.3g}): the counts after bias, dark and background are zero or negative; "
            "check --dispersion-axis (the spectrum must run along that axis), the --rows "
            "of the trace, the bias/dark frames, and that this is a continuum exposure")
    if snr < min_snr and samples is not None:
        from .diagnostics import line_fraction

        flux = np.where(samples.valid, samples.counts, 0.0).sum(axis=0)
        fraction = line_fraction(flux)
        if np.isfinite(fraction) and fraction > 0.01:
            raise CalibrationError(
                f"{what} looks like an emission-line (arc) exposure: {100 * fraction:.1f} % "
                f"of the positions are in narrow lines and the median position has SNR "
                f"{snr:.3g} (need >= {min_snr:g}); colour calibration needs a continuum "
                "lamp (halogen, incandescent, the sky); an arc frame is for 'colorcal "
                "characterize --arc'")
    if snr < min_snr:
        raise CalibrationError(
            f"{what} too faint for a solution: median SNR per position {snr:.3g} "
            f"(need >= {min_snr:g}); expose longer or sum more rows")


def _from_extracted(ex: ExtractedColors, calibrator, gain, read_noise, *, check: bool):
    usable = np.isfinite(ex.counts) & (ex.weight > 0)
    if not usable.all(axis=0).any():
        parts = ", ".join(f"{v} {k}" for k, v in ex.n_excluded.items() if v) or "none usable"
        raise CalibrationError(
            f"no position along the dispersion has both colour rows usable "
            f"({parts} of {ex.n_trace_pixels} trace pixels); check the trace rows, "
            "the exposure level (saturation) and the frame's NaNs")
    samples = ex.forward_data(calibrator.sensor, gain=gain, read_noise=read_noise)
    snr = median_snr(samples)
    if check:
        _check_snr(snr, calibrator.min_snr, "frame", samples)
    row_balance = calibrator.fit_options.row_balance
    fit_groups = ex.profile_sigma < 2.0 if row_balance == "auto" else row_balance == "fit"
    return PreparedInput(samples=samples, n_dispersion=ex.n_dispersion,
                         dispersion_axis=ex.dispersion_axis, mode="bayer", snr=snr,
                         fit_groups=fit_groups, group_names=("even rows", "odd rows"),
                         labels=ex.sample_labels(), extracted=ex,
                         excluded=dict(ex.n_excluded), frames=((ex, gain, read_noise),))


def _stack(parts: list[PreparedInput], check: bool, min_snr: float) -> PreparedInput:
    """Several prepared exposures of one set-up as one input (flux free per frame)."""
    first = parts[0]
    for i, part in enumerate(parts[1:], start=1):
        if (part.n_dispersion, part.dispersion_axis) != (first.n_dispersion,
                                                         first.dispersion_axis):
            raise CalibrationError(f"frame {i} has {part.n_dispersion} pixels along the "
                                   f"dispersion, frame 0 {first.n_dispersion}: stack only "
                                   "frames of one set-up")
    _check_joint_memory(parts)
    samples = Samples.concatenate([p.samples for p in parts])
    snr = median_snr(samples)
    excluded = {}
    for part in parts:
        for key, value in part.excluded.items():
            excluded[key] = excluded.get(key, 0) + int(value)
    meta = dict(samples.meta)
    meta["gain"] = [float(p.samples.meta.get("gain", p.samples.gain)) for p in parts]
    meta["window"] = [str(p.samples.meta.get("window", "")) for p in parts]
    return PreparedInput(samples=dataclasses.replace(samples, meta=meta),
                         n_dispersion=first.n_dispersion,
                         dispersion_axis=first.dispersion_axis, mode=first.mode, snr=snr,
                         fit_groups=any(p.fit_groups for p in parts),
                         group_names=first.group_names,
                         labels=[label for p in parts for label in p.labels],
                         excluded=excluded, n_frames=len(parts),
                         frames=tuple(f for p in parts for f in p.frames))


#: The memory (bytes) that a joint fit's background error modes may take at most.
JOINT_MODES_LIMIT = 4 * 2**30


def joint_modes_bytes(parts: list[PreparedInput]) -> int:
    """The memory that the measured-background error modes of ``parts`` take when fitted
    jointly: each frame's modes act on its own columns but are held (with their
    derivatives and their columns' signatures) over all frames' columns, so the size
    grows as the square of the frame count."""
    modes = sum(0 if p.samples.offset_modes is None else p.samples.offset_modes.shape[0]
                for p in parts)
    columns = sum(p.samples.n_columns for p in parts)
    return int(modes * columns * (2 * 8 * parts[0].samples.n_samples + 1)
               + 3 * 8 * modes**2)


def _check_joint_memory(parts: list[PreparedInput]) -> None:
    need = joint_modes_bytes(parts)
    if need > JOINT_MODES_LIMIT:
        raise CalibrationError(
            f"fitting these {len(parts)} frames jointly would hold {need / 2**30:.1f} GiB of "
            "background error modes (they grow as the square of the frame count, "
            f"{JOINT_MODES_LIMIT / 2**30:.0f} GiB allowed): stack the frames first "
            "(`specutils_colorcal.frames.stack_frames`, `colorcal stack`) and fit the sum, "
            "fit fewer frames at a time, or, for frames with no background left (bias "
            "subtracted lamp frames), pass ExtractionOptions(background=\"none\")")


def single_frames(prepared: PreparedInput, calibrator) -> list[PreparedInput]:
    """Each Bayer frame of a (stacked) input as an input of its own."""
    return [_from_extracted(ex, calibrator, gain, read_noise, check=False)
            for ex, gain, read_noise in prepared.frames]


def relabel(prepared: PreparedInput, calibrator, pattern: str) -> PreparedInput:
    """The same Bayer frames' samples with the colours of another CFA ``pattern``."""
    if not prepared.frames:
        raise ValueError("only Bayer frames can be given another CFA pattern")
    parts = [_from_extracted(ex.with_pattern(pattern), calibrator, gain, read_noise,
                             check=False) for ex, gain, read_noise in prepared.frames]
    return parts[0] if len(parts) == 1 else _stack(parts, False, calibrator.min_snr)


def prepare_input(calibrator, data, options: ExtractionOptions, *, traces=None,
                  fit_drift: bool = True, check: bool = True) -> PreparedInput:
    """The `PreparedInput` of any input the calibrator accepts (see the module table).

    Parameters
    ----------
    calibrator : `~specutils_colorcal.ColorFractionCalibrator`
        Its sensor, detector, row-balance rule and minimum SNR are used.
    data : `~astropy.nddata.CCDData`, `~specutils_colorcal.extract.ExtractedColors`, a \
sequence of them, or an object with ``forward_data`` \
(`~specutils_colorcal.sequential.SequentialFilterObservation`)
    options : `~specutils_colorcal.extract.ExtractionOptions`
        The extraction of Bayer frames, with this call's window (sequential
        observations take its ``rows`` and ``dispersion_axis``).
    traces : sequence of `~specutils_colorcal.extract.trace.TraceFit`, optional
        For a sequence of frames: the trace found in each (replacing the options').
    fit_drift : bool
        Sequential-filter mode: fit the lamp drift between exposures.
    check : bool
        Refuse inputs below the calibrator's ``min_snr``.
    """
    if isinstance(data, (list, tuple)):
        if not data:
            raise ValueError("an empty sequence of frames; give at least one")
        each = [options] * len(data)
        if traces is not None:
            if len(traces) != len(data):
                raise ValueError(f"{len(traces)} traces found for {len(data)} frames; give "
                                 "one per frame")
            each = [options.with_window(trace=t) for t in traces]
        parts = [prepare_input(calibrator, item, one, fit_drift=fit_drift, check=check)
                 for item, one in zip(data, each)]
        if any(p.mode != "bayer" for p in parts):
            raise TypeError("a sequence of inputs must hold Bayer frames (CCDData or "
                            "ExtractedColors); fit sequential-filter observations one by one")
        return parts[0] if len(parts) == 1 else _stack(parts, check, calibrator.min_snr)
    if traces is not None:
        raise TypeError("a sequence of traces found is for a sequence of frames")
    if isinstance(data, ExtractedColors):
        gain, read_noise, _ = frame_noise_model(data, calibrator.detector)
        return _from_extracted(data, calibrator, gain, read_noise, check=check)
    if hasattr(data, "forward_data"):
        samples = data.forward_data(calibrator.sensor, rows=options.rows,
                                    dispersion_axis=options.dispersion_axis,
                                    detector=calibrator.detector)
        snr = median_snr(samples)
        if check:
            _check_snr(snr, calibrator.min_snr, "frames")
        names = tuple(samples.channels)
        return PreparedInput(samples=samples, n_dispersion=samples.n_columns,
                             dispersion_axis=options.dispersion_axis, mode="sequential",
                             snr=snr, fit_groups=bool(fit_drift), group_names=names,
                             labels=["/".join(names)] * samples.n_columns)
    if not hasattr(data, "data"):
        raise TypeError("fit() takes a CCDData frame, ExtractedColors or a "
                        f"SequentialFilterObservation, got {type(data).__name__}")
    gain, read_noise, saturation = frame_noise_model(data, calibrator.detector)
    # (a detector's declared linearity limit is its saturation level, as LINLIMIT is)
    declared = getattr(calibrator.detector, "linearity_limit", None) is not None
    ex = extract_colors(data, options, saturation=saturation,
                        linear_fraction=1.0 if declared else None, gain=gain,
                        read_noise=read_noise)
    return _from_extracted(ex, calibrator, gain, read_noise, check=check)
