"""Sequential-filter mode: a monochrome sensor and colour filters inserted in turn.

The paper's Section 4 suggests, for teams that already run a monochrome
spectrograph, to insert colour filters into the light path one after another. Each
exposure then gives its own "colour" at *every* pixel: no Bayer geometry and no
neighbouring-pixel flux differences, but the lamp may drift between exposures and
the exposure times differ.

`SequentialFilterObservation` holds one monochrome `~astropy.nddata.CCDData` per
filter, checked (equal shapes, known and distinct filters, exposure times), and offers
its samples (`~specutils_colorcal.fit.samples.Samples`, one sample slot per frame at
every position, one gain group per frame: the lamp drift) to
`ColorFractionCalibrator.fit <specutils_colorcal.ColorFractionCalibrator.fit>`, which
fits them with one multiplicative drift factor per exposure (the first frame is the
reference, factor 1) jointly with λ(x).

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

from collections.abc import Sequence

import astropy.units as u
import numpy as np

from .._utils.validation import as_quantity
from .._utils.warn import warn
from ..detector import detector_keywords, frame_noise_model
from ..exceptions import FrameError, SensorFileError
from ..fit.samples import Samples
from ..fit.terms import group_factors as drift_factors
from .filters import resolve_filters

__all__ = ["SequentialFilterObservation", "fit_sequential", "sequential_cramer_rao_bound",
           "drift_factors"]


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
        self.filters = resolve_filters(filters)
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
    def extract(self, *, rows: slice | None = None, dispersion_axis: int = 1,
                detector=None) -> Samples:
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
        `~specutils_colorcal.fit.samples.Samples`
            Its ``meta`` holds the provenance (``mode``, ``filters``, ``exptimes_s``,
            ``window``, ``gain``).
        """
        return self.forward_data(rows=rows, dispersion_axis=dispersion_axis,
                                 detector=detector)

    def forward_data(self, sensor=None, *, rows: slice | None = None,
                     dispersion_axis: int = 1, detector=None) -> Samples:
        """The samples the calibrator fits (what `extract` returns).

        ``sensor``, when given, must hold a column for every frame's filter.
        """
        if sensor is not None:
            missing = [n for n in self._names if n not in sensor.colors]
            if missing:
                raise SensorFileError(f"{sensor.label} has no column for filter(s) "
                                      f"{', '.join(missing)} of the observation; it has "
                                      f"{list(sensor.colors)}")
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
            gain, rn, sat = frame_noise_model(frame, detector, what="a filter frame")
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
        self._check_alignment(stacks, usable)
        lo, hi, _ = window.indices(self.shape[1 - dispersion_axis])
        meta = {"mode": "sequential", "filters": list(self._names),
                "exptimes_s": [float(v) for v in t], "window": f"rows {lo}:{hi}",
                "gain": [float(g) for g in gains]}
        return Samples(x=np.arange(n_disp, dtype=float), counts=counts, read_var=read_var,
                       weight=weight, color_index=index, group=index.copy(), gain=1.0,
                       colors=self._names, n_groups=k,
                       n_pixels=np.broadcast_to(n_pix, (k, n_disp)).copy(), meta=meta,
                       masked_fraction=float(1 - usable.mean()))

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
            warn(f"the filter frames are not aligned: the trace centre across the "
                 f"dispersion differs by {spread:.2f} pixels between frames "
                 f"({', '.join(f'{c:.2f}' for c in centres)}); register them first")


def fit_sequential(calibrator, observation: SequentialFilterObservation, *,
                   rows: slice | None = None, dispersion_axis: int = 1,
                   fit_drift: bool = True, source: str | None = None):
    """Fit λ(x) to a sequential-filter observation: ``calibrator.fit(observation, ...)``.

    Parameters
    ----------
    calibrator : `~specutils_colorcal.ColorFractionCalibrator`
        Its ``sensor`` is the filter set (columns named by filter); its reference,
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
    if not isinstance(observation, SequentialFilterObservation):
        raise TypeError(f"observation must be a SequentialFilterObservation, got "
                        f"{type(observation).__name__}")
    return calibrator.fit(observation, rows=rows, dispersion_axis=dispersion_axis,
                          fit_drift=fit_drift, source=source)


def sequential_cramer_rao_bound(calibrator, observation, true_wavelength, *, rows=None,
                                dispersion_axis: int = 1, fit_drift: bool = True,
                                drift=None) -> dict:
    """Cramér-Rao bound of sequential-filter calibration, lamp drift a nuisance.

    ``calibrator.cramer_rao_bound(observation, ...)``: the Fisher information of the
    forward model for noise-free filter frames, with the flux at every position
    profiled out and - with ``fit_drift`` - one multiplicative factor per exposure
    (all but the first) marginalised, exactly as `ColorFractionCalibrator.fit
    <specutils_colorcal.ColorFractionCalibrator.fit>` estimates them.

    Parameters
    ----------
    calibrator : `~specutils_colorcal.ColorFractionCalibrator`
        Its sensor is the filter set; its model family and degree define λ(x).
    observation : SequentialFilterObservation
        Frames holding the *expected* counts
        (``simulate_sequential_frames(..., noise=False)``).
    true_wavelength : `~astropy.units.Quantity`
        True λ at every pixel along the dispersion.
    rows, dispersion_axis :
        Cross-dispersion window and axis, as for the fit.
    fit_drift : bool
        Include the drift nuisances (default) or treat the factors as known.
    drift : mapping or sequence of float, optional
        The true drift factors of the expected frames (default 1).

    Returns
    -------
    dict
        ``rv_zero_point`` (m/s), ``wavelength`` (Å per pixel), ``covariance`` (of the
        model parameters), ``drift_sigma`` (filter -> bound on the relative factor).

    Examples
    --------
    >>> import astropy.units as u
    >>> from specutils_colorcal import ColorFractionCalibrator
    >>> from specutils_colorcal.sequential import FilterSet, sequential_cramer_rao_bound
    >>> from specutils_colorcal.simulate import linear_reference, simulate_sequential_frames
    >>> filters = FilterSet.broadband()
    >>> truth = linear_reference(500)
    >>> sim = simulate_sequential_frames(filters, truth, n_rows=16, noise=False)
    >>> cal = ColorFractionCalibrator(filters, [4700, 7000] * u.AA)
    >>> bound = sequential_cramer_rao_bound(cal, sim.observation(), truth)
    >>> bound["rv_zero_point"].unit, sorted(bound["drift_sigma"])
    (Unit("m / s"), ['B', 'G', 'I', 'R'])
    """
    if not isinstance(observation, SequentialFilterObservation):
        raise TypeError(f"observation must be a SequentialFilterObservation, got "
                        f"{type(observation).__name__}")
    return calibrator.cramer_rao_bound(observation, true_wavelength, rows=rows,
                                       dispersion_axis=dispersion_axis, fit_drift=fit_drift,
                                       drift=drift)
