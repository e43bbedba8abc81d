"""Sequential-filter mode: a monochrome sensor and colour filters inserted in turn.

The paper's Section 4 suggests, for teams that already run a monochrome
spectrograph, to insert colour filters into the light path one after another. Each
exposure then gives its own "colour" at *every* pixel: no Bayer geometry and no
neighbouring-pixel flux differences, but the lamp may drift between exposures and
the exposure times differ.

* `FilterSet` - the response of each filter times the monochrome sensor's QE, in the
  same ECSV layout as `~specutils_colorcal.SensorResponse` (one column per filter
  name); `FilterSet.from_components` multiplies a filter-transmission table by the
  sensor QE, `FilterSet.broadband` is a built-in set of four broad overlapping bands.
* `SequentialFilterObservation` - one monochrome `~astropy.nddata.CCDData` per filter,
  checked (equal shapes, known and distinct filters, exposure times) and extracted into
  the forward model's samples (`~specutils_colorcal.forward_model.ForwardData`), one
  sample slot per frame at every position.
* `fit_sequential` - what `ColorFractionCalibrator.fit` runs for an observation: the
  forward fit with one multiplicative drift factor per exposure (the first frame is
  the reference, factor 1) fitted jointly with λ(x).

Exposure-time normalisation
    The counts are kept as recorded (converted to electrons with each frame's
    ``GAIN``) and the exposure time enters the model as the sample's weight
    ``W_k = t_k / t_1``. The expected count of frame k at x is then
    ``A(x) γ_k (t_k / t_1) T_k(λ(x))`` and its variance ``μ + n (RN² + g²/12)`` holds
    exactly - dividing the counts by ``t_k`` instead would need a per-frame gain
    ``g t_k`` and read variance ``/ t_k²`` for the same result.

One frame per filter
    Two frames through the same filter are rejected (co-add them first and add their
    ``EXPTIME``): a silent combination would hide a lamp drift between them.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import astropy.units as u
import numpy as np
from astropy.table import Table
from scipy.interpolate import PchipInterpolator

from ._validation import as_quantity
from .exceptions import CalibrationError, ColorCalWarning, FrameError, SensorFileError
from .forward_model import ForwardData, fit_forward
from .sensor import SensorResponse

__all__ = ["FilterSet", "SequentialFilterObservation", "fit_sequential", "read_filter_frame"]


class FilterSet(SensorResponse):
    """Response of each filter of a sequential-filter set on a monochrome sensor.

    A `~specutils_colorcal.SensorResponse` whose columns are filter names: the
    product of each filter's transmission and the sensor's QE (0-1, or a common
    relative scale). Read and written as ECSV in the sensor layout.

    Examples
    --------
    >>> import astropy.units as u
    >>> from astropy.table import Table
    >>> from specutils_colorcal.sequential import FilterSet
    >>> trans = Table({"wavelength": [5000, 5500, 6000, 6500] * u.AA,
    ...                "blue": [0.9, 0.5, 0.1, 0.0], "red": [0.0, 0.2, 0.6, 0.9]})
    >>> qe = Table({"wavelength": [4000, 8000] * u.AA, "qe": [0.5, 0.5]})
    >>> filters = FilterSet.from_components(trans, qe)
    >>> filters.colors
    ('blue', 'red')
    >>> print(round(float(filters.qe(5000 * u.AA, "blue")), 3))
    0.45
    """

    def __repr__(self) -> str:
        return super().__repr__().replace("<SensorResponse", "<FilterSet", 1)

    @property
    def filter_names(self) -> tuple[str, ...]:
        """The filter names (the table's columns), in order."""
        return self.colors

    @classmethod
    def from_components(cls, transmission_table, sensor_qe, *,
                        name: str | None = None) -> FilterSet:
        """Multiply filter transmissions by the monochrome sensor's QE.

        Parameters
        ----------
        transmission_table : `~astropy.table.Table`, `~specutils_colorcal.SensorResponse` \
or path
            ``wavelength`` (with a unit) and one transmission column (0-1) per filter.
        sensor_qe : `~astropy.table.Table` or path
            ``wavelength`` (with a unit) and exactly one QE column; interpolated (PCHIP)
            onto the transmission grid. Transmission samples outside its range are
            dropped.
        name : str, optional

        Returns
        -------
        FilterSet

        Raises
        ------
        SensorFileError
            A table without ``wavelength``/unit, a QE table with several columns, or
            too little overlap of the two wavelength ranges.
        """
        trans = _as_table(transmission_table, "transmission table")
        qe_tab = _as_table(sensor_qe, "sensor QE table")
        response = SensorResponse.from_table(trans, source="transmission table")
        qe_cols = [c for c in qe_tab.colnames if c != "wavelength" and not c.endswith("_err")]
        if "wavelength" not in qe_tab.colnames or getattr(qe_tab["wavelength"], "unit",
                                                          None) is None:
            raise SensorFileError("sensor QE table: needs a 'wavelength' column with a unit")
        if len(qe_cols) != 1:
            raise SensorFileError(f"sensor QE table: needs exactly one QE column beside "
                                  f"'wavelength', got {qe_cols}")
        lam_qe = u.Quantity(qe_tab["wavelength"]).to_value(u.AA)
        order = np.argsort(lam_qe)
        qe_values = np.asarray(qe_tab[qe_cols[0]], dtype=float)[order]
        interp = PchipInterpolator(lam_qe[order], qe_values, extrapolate=False)
        lam = response.wavelength.to_value(u.AA)
        qe = interp(lam)
        keep = np.isfinite(qe)
        if keep.sum() < 4:
            raise SensorFileError(
                f"the sensor QE table covers {lam_qe.min():g}-{lam_qe.max():g} Angstrom and "
                f"overlaps the transmission table ({lam[0]:g}-{lam[-1]:g} Angstrom) in "
                f"{int(keep.sum())} samples; need at least 4")
        curves = {c: response.qe_table(c)[keep] * np.maximum(qe[keep], 0.0)
                  for c in response.colors}
        label = name if name is not None else "filter set"
        return cls(lam[keep] * u.AA, curves, name=label,
                   meta={"components": "transmission x sensor QE"})

    @classmethod
    def broadband(cls, wavelength=None) -> FilterSet:
        """A built-in set of four broad overlapping filters ``B``, ``G``, ``R``, ``I``.

        Smooth transmission curves (asymmetric Gaussian bands peaking at 0.9 near 4700,
        5450, 6150 and 6850 Å, with a 1 % out-of-band floor) times a smooth monochrome
        QE peaking at 0.6 near 5800 Å; a model set for simulations, not a measured
        product.

        Notes
        -----
        Filter shape matters once the drift is fitted: for bands whose log-ratios are
        nearly linear in λ (equal-width Gaussians), a drift factor and a wavelength
        shift are almost the same signature and the bound with drift grows several-fold;
        the asymmetry and floor here (like real dye filters) keep them apart.

        Parameters
        ----------
        wavelength : `~astropy.units.Quantity`, optional
            Grid (default 3800-8000 Å every 10 Å).

        Examples
        --------
        >>> from specutils_colorcal.sequential import FilterSet
        >>> FilterSet.broadband()
        <FilterSet 'broadband-bgri', colors=['B', 'G', 'R', 'I'], 3800-8000 Angstrom, 421 samples>
        """
        if wavelength is None:
            lam = np.arange(3800.0, 8000.0 + 1e-9, 10.0)
        else:
            lam = np.asarray(as_quantity(wavelength, u.AA, "wavelength").value, dtype=float)
        qe = 0.6 * np.exp(-0.5 * ((lam - 5800.0) / 1600.0) ** 2)
        bands = {"B": (4700.0, 400.0, 300.0), "G": (5450.0, 300.0, 400.0),
                 "R": (6150.0, 240.0, 700.0), "I": (6850.0, 250.0, 800.0)}
        curves = {}
        for name, (centre, blue, red) in bands.items():
            width = np.where(lam < centre, blue, red)
            curves[name] = (0.01 + 0.89 * np.exp(-0.5 * ((lam - centre) / width) ** 2)) * qe
        return cls(lam * u.AA, curves, name="broadband-bgri",
                   meta={"description": "model B/G/R/I broadband filters x monochrome QE"})


def _as_table(value, what: str) -> Table:
    if isinstance(value, SensorResponse):
        return value.to_table()
    if isinstance(value, Table):
        return value
    if isinstance(value, (str, os.PathLike)):
        path = Path(value)
        if not path.is_file():
            raise SensorFileError(f"{path}: no such {what} file")
        try:
            return Table.read(path, format="ascii.ecsv")
        except Exception as exc:  # noqa: BLE001 - any parse failure is a bad file
            raise SensorFileError(f"{path}: not a readable ECSV {what} "
                                  f"({str(exc).splitlines()[0] if str(exc) else exc!r})") from None
    raise TypeError(f"{what} must be an astropy Table, a SensorResponse or a path, "
                    f"got {type(value).__name__}")


def _resolve_filters(filters) -> SensorResponse:
    if isinstance(filters, SensorResponse):
        return filters
    if isinstance(filters, (str, os.PathLike)):
        return FilterSet.read(filters)
    raise TypeError(f"filters must be a FilterSet (or SensorResponse) or an ECSV path, "
                    f"got {type(filters).__name__}")


def read_filter_frame(path: str | os.PathLike, *, hdu: int | None = None):
    """Read a monochrome FITS frame as a float `~astropy.nddata.CCDData`.

    The image is the primary HDU, or the first image HDU with data; its header becomes
    the meta (``FILTER``, ``EXPTIME``, ``GAIN``, ``RDNOISE``, ``SATURATE``); the unit is
    ``BUNIT`` (default ADU). Non-finite pixels are masked.

    Raises
    ------
    FrameError
        Missing file, no 2-D image, or an unreadable file (the message names it).
    """
    from astropy.io import fits
    from astropy.nddata import CCDData

    path = Path(path)
    if not path.is_file():
        raise FrameError(f"{path}: no such frame file")
    try:
        with fits.open(path, memmap=False) as hdul:
            if hdu is None:
                found = [h for h in hdul if getattr(h, "data", None) is not None
                         and getattr(h, "is_image", False)]
                if not found:
                    raise FrameError(f"{path}: no image HDU with data")
                image = found[0]
            else:
                image = hdul[hdu]
            data = np.array(image.data, dtype=float)
            header = image.header.copy()
    except OSError as exc:
        raise FrameError(f"{path}: not a readable FITS file ({exc})") from None
    if data.ndim != 2:
        raise FrameError(f"{path}: the image has {data.ndim} dimensions; a 2-D frame is needed")
    bunit = str(header.get("BUNIT", "adu")).strip() or "adu"
    try:
        unit = u.Unit(bunit)
    except ValueError:
        raise FrameError(f"{path}: BUNIT {bunit!r} is not a unit") from None
    for key in ("BUNIT", "BZERO", "BSCALE"):
        header.remove(key, ignore_missing=True)
    mask = ~np.isfinite(data)
    return CCDData(data, unit=unit, meta=header, mask=mask if mask.any() else None)


class SequentialFilterObservation:
    """Monochrome frames of a broadband lamp, one per filter inserted in turn.

    Parameters
    ----------
    frames : sequence of `~astropy.nddata.CCDData`
        At least two 2-D frames of equal shape (bias/dark/flat corrected), the same
        trace on each.
    filters : `FilterSet`, `~specutils_colorcal.SensorResponse` or path
        The filter set; each frame's filter must be one of its columns.
    exptimes : `~astropy.units.Quantity`, optional
        Exposure time of each frame; default each frame's ``EXPTIME`` keyword (s).
    filter_names : sequence of str, optional
        Filter of each frame; default each frame's ``FILTER`` keyword.

    Raises
    ------
    FrameError
        Fewer than two frames, a frame that is not 2-D, shapes that differ, a frame
        without a filter name or exposure time, a filter not in the filter set, or two
        frames through the same filter (co-add those first).

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal.sequential import FilterSet, SequentialFilterObservation
    >>> from specutils_colorcal.simulate import linear_reference, simulate_sequential_frames
    >>> filters = FilterSet.broadband()
    >>> sim = simulate_sequential_frames(filters, linear_reference(300), n_rows=16, seed=1)
    >>> obs = SequentialFilterObservation(sim.frames, filters=filters)
    >>> obs.filter_names, obs.shape
    (('B', 'G', 'R', 'I'), (16, 300))
    >>> obs.extract().counts.shape
    (4, 300)
    """

    def __init__(self, frames: Sequence, *, filters, exptimes: u.Quantity | None = None,
                 filter_names: Sequence[str] | None = None) -> None:
        self.filters = _resolve_filters(filters)
        if isinstance(frames, (str, bytes)) or not isinstance(frames, Sequence):
            raise TypeError(f"frames must be a sequence of CCDData, got {type(frames).__name__}")
        frames = list(frames)
        if len(frames) < 2:
            raise FrameError(f"sequential-filter mode needs at least two frames (one per "
                             f"filter), got {len(frames)}")
        for i, frame in enumerate(frames):
            if not (hasattr(frame, "data") and hasattr(frame, "meta")):
                raise TypeError(f"frame {i} must be a CCDData, got {type(frame).__name__}")
            if np.ndim(frame.data) != 2:
                raise FrameError(f"frame {i} has {np.ndim(frame.data)} dimensions; "
                                 "each frame must be a 2-D image")
        shapes = [np.shape(f.data) for f in frames]
        if len(set(shapes)) != 1:
            odd = next(i for i, s in enumerate(shapes) if s != shapes[0])
            raise FrameError(f"frames differ in shape: frame 0 is {shapes[0]}, frame {odd} is "
                             f"{shapes[odd]}; all filter frames must have the same shape "
                             "(crop them alike)")
        self._frames = tuple(frames)
        self._names = self._filter_names(frames, filter_names)
        self._exptimes = self._exposure_times(frames, exptimes)

    # ------------------------------------------------------------------ validation
    def _filter_names(self, frames, filter_names) -> tuple[str, ...]:
        if filter_names is not None:
            if isinstance(filter_names, str) or len(filter_names) != len(frames):
                raise ValueError(f"filter_names must list one name per frame "
                                 f"({len(frames)}), got {filter_names!r}")
            names = [str(n).strip() for n in filter_names]
        else:
            names = []
            for i, frame in enumerate(frames):
                value = frame.meta.get("FILTER")
                if value is None or not str(value).strip():
                    raise FrameError(f"frame {i} has no FILTER keyword; give filter_names= "
                                     "or set FILTER in its header")
                names.append(str(value).strip())
        available = self.filters.colors
        for i, name in enumerate(names):
            if name not in available:
                raise FrameError(f"frame {i}: filter {name!r} is not in the filter set "
                                 f"({list(available)}); fix FILTER or add its column")
        seen: dict[str, int] = {}
        for i, name in enumerate(names):
            if name in seen:
                raise FrameError(f"frames {seen[name]} and {i} are both through filter "
                                 f"{name!r}; duplicate filters are rejected - co-add those "
                                 "frames first (sum the data and the EXPTIME)")
            seen[name] = i
        return tuple(names)

    def _exposure_times(self, frames, exptimes) -> np.ndarray:
        from .io import detector_keywords

        if exptimes is not None:
            t = np.atleast_1d(as_quantity(exptimes, u.s, "exptimes").value).astype(float)
            if t.shape != (len(frames),):
                raise ValueError(f"exptimes must give one time per frame ({len(frames)}), "
                                 f"got {t.size}")
        else:
            values = []
            for i, frame in enumerate(frames):
                value = detector_keywords(frame.meta)["exptime"]
                if value is None:
                    raise FrameError(f"frame {i} (filter {self._names[i]!r}) has no EXPTIME "
                                     "keyword; give exptimes= or set EXPTIME in its header")
                values.append(value)
            t = np.array(values, dtype=float)
        if not np.all(np.isfinite(t) & (t > 0)):
            bad = int(np.flatnonzero(~(np.isfinite(t) & (t > 0)))[0])
            raise FrameError(f"frame {bad} (filter {self._names[bad]!r}) has exposure time "
                             f"{t[bad]:g} s; it must be > 0")
        return t

    # ------------------------------------------------------------------ accessors
    @property
    def frames(self) -> tuple:
        """The frames, in the order given."""
        return self._frames

    @property
    def filter_names(self) -> tuple[str, ...]:
        """Filter of each frame."""
        return self._names

    @property
    def exptimes(self) -> u.Quantity:
        """Exposure time of each frame."""
        return self._exptimes.copy() * u.s

    @property
    def shape(self) -> tuple[int, int]:
        """Shape of every frame."""
        return tuple(np.shape(self._frames[0].data))

    @property
    def n_frames(self) -> int:
        return len(self._frames)

    def __repr__(self) -> str:
        return (f"<SequentialFilterObservation {self.n_frames} frames "
                f"{list(self._names)}, shape {self.shape}>")

    # ------------------------------------------------------------------ extraction
    def _detector(self, frame, detector):
        from .io import frame_noise_model

        return frame_noise_model(frame, detector, what="a filter frame", stacklevel=5)

    def extract(self, *, rows: slice | None = None, dispersion_axis: int = 1,
                detector=None) -> ForwardData:
        """Samples of every frame along the dispersion, for the forward fit.

        At each position x the usable pixels of the cross-dispersion window - those
        usable (finite, unmasked, below ``SATURATE``) in *every* frame, so the profile
        share is the same for all filters - are summed; the sum is converted to
        electrons with the frame's gain. Slot k is frame k; its weight is
        ``t_k / t_0`` (see the module notes) and its group k (the drift factor).

        Parameters
        ----------
        rows : slice, optional
            Cross-dispersion window of the trace (default: all).
        dispersion_axis : int
            1 (columns, default) or 0.
        detector : `~specutils_colorcal.detector.Detector`, optional
            Overrides the frames' ``GAIN``/``RDNOISE``/``SATURATE``.

        Returns
        -------
        `~specutils_colorcal.forward_model.ForwardData`
        """
        return self._extract(rows, dispersion_axis, detector)[0]

    def _extract(self, rows, dispersion_axis, detector):
        if dispersion_axis not in (0, 1) or isinstance(dispersion_axis, bool):
            raise ValueError(f"dispersion_axis must be 0 or 1, got {dispersion_axis!r}")
        if rows is not None and not isinstance(rows, slice):
            raise TypeError(f"rows must be a slice or None, got {type(rows).__name__}")
        window = slice(None) if rows is None else rows
        stacks, usable = [], None
        gains, read_var_px = [], []
        for frame in self._frames:
            data = np.asarray(frame.data, dtype=float)
            mask = np.zeros(data.shape, bool) if frame.mask is None else np.asarray(frame.mask,
                                                                                     bool)
            if dispersion_axis == 0:
                data, mask = data.T, mask.T
            data, mask = data[window], mask[window]
            gain, rn, sat = self._detector(frame, detector)
            ok = np.isfinite(data) & ~mask
            if sat is not None:
                ok &= ~(data >= sat)
            usable = ok if usable is None else usable & ok
            stacks.append(data)
            gains.append(gain)
            read_var_px.append(rn**2 + gain**2 / 12.0)
        if usable.shape[0] == 0:
            raise FrameError(f"the rows window {window} selects no cross-dispersion index of "
                             f"the {self.shape} frames")
        n_disp = usable.shape[1]
        n_pix = usable.sum(axis=0).astype(float)
        t = self._exptimes
        k = self.n_frames
        counts = np.full((k, n_disp), np.nan)
        for i, data in enumerate(stacks):
            summed = np.sum(np.where(usable, data, 0.0), axis=0) * gains[i]
            counts[i] = np.where(n_pix > 0, summed, np.nan)
        read_var = np.array(read_var_px)[:, None] * n_pix[None, :]
        weight = np.where(n_pix[None, :] > 0, (t / t[0])[:, None], 0.0) * np.ones((k, n_disp))
        index = np.arange(k)[:, None] * np.ones((1, n_disp), dtype=int)
        fdata = ForwardData(x=np.arange(n_disp, dtype=float), counts=counts, read_var=read_var,
                            weight=weight, color_index=index, group=index.copy(), gain=1.0,
                            colors=self._names, n_groups=k)
        self._check_alignment(stacks, usable)
        lo, hi, _ = window.indices(self.shape[1 - dispersion_axis])
        info = {"window": f"rows {lo}:{hi}", "masked_fraction": float(1 - usable.mean()),
                "n_dispersion": n_disp, "gains": gains}
        return fdata, info

    def _check_alignment(self, stacks, usable, tolerance: float = 1.0) -> None:
        """Warn when the trace centre across the dispersion differs between frames."""
        if usable.shape[0] < 3:
            return
        rows = np.arange(usable.shape[0], dtype=float)
        centres = []
        for data in stacks:
            prof = np.maximum(np.sum(np.where(usable, data, 0.0), axis=1), 0.0)
            if prof.sum() <= 0:
                return
            centres.append(float(np.sum(rows * prof) / prof.sum()))
        spread = max(centres) - min(centres)
        if spread > tolerance:
            warnings.warn(f"the filter frames are not aligned: the trace centre across the "
                          f"dispersion differs by {spread:.2f} pixels between frames "
                          f"({', '.join(f'{c:.2f}' for c in centres)}); register them first",
                          ColorCalWarning, stacklevel=4)


def _snr(fdata: ForwardData) -> float:
    valid = fdata.valid
    signal = np.where(valid, fdata.counts, 0.0)
    var = np.maximum(signal, 0.0) + np.where(valid, fdata.read_var, 0.0)
    cols = valid.all(axis=0)
    if not cols.any():
        return 0.0
    per = signal.sum(axis=0)[cols] / np.sqrt(np.maximum(var.sum(axis=0)[cols], 1e-30))
    return float(np.median(per))


def fit_sequential(calibrator, observation: SequentialFilterObservation, *,
                   rows: slice | None = None, dispersion_axis: int = 1,
                   fit_drift: bool = True, source: str | None = None):
    """Fit λ(x) to a sequential-filter observation (what `ColorFractionCalibrator.fit` runs).

    Parameters
    ----------
    calibrator : `~specutils_colorcal.ColorFractionCalibrator`
        Its ``sensor`` is the filter set (columns named by filter), its reference,
        model family, degree and search range are used.
    observation : SequentialFilterObservation
    rows, dispersion_axis :
        As for `SequentialFilterObservation.extract`.
    fit_drift : bool
        Fit one multiplicative factor per exposure (frame 0 the reference) jointly with
        λ(x) (default); False fixes them at 1 (exposure-time scaling only).
    source : str, optional
        Input name recorded in the solution's meta.

    Returns
    -------
    `~specutils_colorcal.ColorWavelengthSolution`
        ``drift`` maps each filter to its fitted ``(factor, sigma)`` (``(1.0, 0.0)`` for
        the reference frame and when ``fit_drift`` is False); ``quality["mode"]`` and
        ``meta["mode"]`` are ``"sequential"``.
    """
    from . import __version__
    from .calibrator import line_fraction
    from .solution import ColorWavelengthSolution

    if not isinstance(observation, SequentialFilterObservation):
        raise TypeError(f"observation must be a SequentialFilterObservation, got "
                        f"{type(observation).__name__}")
    if calibrator.method != "forward":
        raise CalibrationError(f"method={calibrator.method!r} has no sequential-filter form; "
                               "use method='forward'")
    sensor = calibrator.sensor
    missing = [n for n in observation.filter_names if n not in sensor.colors]
    if missing:
        raise SensorFileError(f"{sensor._label()} has no column for filter(s) "
                              f"{', '.join(missing)} of the observation; it has "
                              f"{list(sensor.colors)}")
    fdata, info = observation._extract(rows, dispersion_axis, calibrator.detector)
    snr = _snr(fdata)
    if snr < calibrator.min_snr:
        raise CalibrationError(f"frames too faint for a solution: median SNR per position "
                               f"{snr:.3g} (need >= {calibrator.min_snr:g}); expose longer or "
                               "sum more rows")
    n = info["n_dispersion"]
    model0, ref_model, lam_ref = calibrator._initial_model(n)
    fit_drift = bool(fit_drift)
    result = fit_forward(fdata, sensor, model0, fit_groups=fit_drift,
                         reference_wavelength=lam_ref, search_range=calibrator.search_range.value,
                         max_iterations=calibrator.max_iterations)
    factors = np.exp(result.log_gain)
    drift = {name: (float(factors[i]), float(factors[i] * result.log_gain_sigma[i]))
             for i, name in enumerate(observation.filter_names)}
    samples = _samples(fdata, result, factors)
    red_chi2 = result.chi2 / result.dof
    quality = {"converged": bool(result.converged), "iterations": int(result.iterations),
               "reduced_chi2": float(red_chi2), "masked_fraction": info["masked_fraction"],
               "misfit": float(np.sqrt(max(red_chi2, 0.0))), "snr": snr, "method": "forward",
               "mode": "sequential", "drift_fitted": fit_drift,
               "n_frames": observation.n_frames, "line_fraction": line_fraction(result.flux)}
    calibrator._warn_quality(quality)
    meta = {"sensor": str(sensor.name), "reference": repr(ref_model),
            "estimator": (f"sequential forward ({calibrator.model_kind}, degree "
                          f"{calibrator.degree})"),
            "mode": "sequential", "package_version": __version__,
            "input": "" if source is None else str(source),
            "filters": list(observation.filter_names),
            "exptimes_s": [float(t) for t in observation.exptimes.value],
            "window": info["window"], "gain": [float(g) for g in info["gains"]]}
    return ColorWavelengthSolution(result.model, result.covariance, n_pixels=n,
                                   dispersion_axis=dispersion_axis, samples=samples,
                                   quality=quality, meta=meta, reference_model=ref_model,
                                   drift=drift)


def _samples(fdata: ForwardData, result, factors) -> Table:
    valid = np.isfinite(result.local_wavelength)
    scale = (fdata.weight * factors[:, None])[:, valid]
    with np.errstate(invalid="ignore", divide="ignore"):
        obs = fdata.counts[:, valid] / scale
        mod = result.model_counts[:, valid] / scale
        frac_obs = obs[0] / np.nansum(obs, axis=0)
        frac_mod = mod[0] / np.nansum(mod, axis=0)
    res = result.normalized_residual[:, valid]
    samples = Table()
    samples["x"] = fdata.x[valid]
    samples["colors"] = ["/".join(fdata.colors)] * int(valid.sum())
    samples["wavelength_estimate"] = result.local_wavelength[valid] * u.AA
    samples["wavelength_estimate_err"] = result.local_sigma[valid] * u.AA
    samples["fraction_observed"] = frac_obs
    samples["fraction_model"] = frac_mod
    samples["normalized_residual"] = np.sign(res[0]) * np.sqrt(np.nansum(res**2, axis=0))
    return samples


def _drift_factors(drift, names: Sequence[str]) -> np.ndarray:
    """Factors per frame from None, a mapping filter -> factor, or a sequence."""
    if drift is None:
        return np.ones(len(names))
    if isinstance(drift, Mapping):
        unknown = [k for k in drift if k not in names]
        if unknown:
            raise ValueError(f"drift names filter(s) {unknown} not among {list(names)}")
        values = np.array([float(drift.get(n, 1.0)) for n in names])
    else:
        values = np.asarray(drift, dtype=float)
        if values.shape != (len(names),):
            raise ValueError(f"drift must give one factor per filter ({len(names)}), "
                             f"got {values.size}")
    if not np.all(np.isfinite(values) & (values > 0)):
        raise ValueError(f"drift factors must be finite and > 0, got {values.tolist()}")
    return values
