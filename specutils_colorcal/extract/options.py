"""`ExtractionOptions`: how the colour samples are cut out of a raw Bayer frame.

One frozen, validated object holds every choice of the extraction - the window (fixed
rows, a trace given or the trace found), the CFA pattern, the background sidebands,
the outlier rejection - and the geometry that follows from them: how wide the window
around a trace found is, where the sidebands sit, and which rows of the frame the
extraction reads (`ExtractionOptions.rows_read`, the rows a partial read of a large
frame must hold, `specutils_colorcal.frames.partial`). The calibrator, the batch, the
command line and `~specutils_colorcal.extract.extract_colors` take the same object.
"""

from __future__ import annotations

import dataclasses
import numbers

import numpy as np

from .._utils.validation import positive_float, positive_int
from ..bayer.pattern import validate_pattern

__all__ = ["ExtractionOptions", "BACKGROUNDS", "REJECTIONS", "MAX_SIDEBAND_ROWS",
           "SIDEBAND_SIGMAS", "TRACE_SIGMAS", "DEFAULT_TRACE_WIDTH"]

#: Background modes of the extraction.
BACKGROUNDS: tuple[str, ...] = ("auto", "sidebands", "none")
#: What ``reject`` may name: outlying pixels, compact sources (when few), every one.
REJECTIONS: tuple[str, ...] = ("outliers", "sources", "all-sources")
#: Rows per sideband at most (the default ``background_width`` takes the room there, up
#: to this).
MAX_SIDEBAND_ROWS = 256
#: The sidebands start this many profile sigmas from the trace centre (default gap).
SIDEBAND_SIGMAS = 6.0
#: A window around a trace found reaches this many profile sigmas (plus one row) from
#: its centre (default ``trace_width``).
TRACE_SIGMAS = 4.0
#: Full width of a window around a trace given, when no ``trace_width`` is given.
DEFAULT_TRACE_WIDTH = 32
#: The rows whose bad-pixel map is computed around a window given: the sidebands' most
#: rows, the gap (this when it is found from the profile) and a margin.
_REGION_GAP, _REGION_MARGIN = 64, 48
#: Rows the ADC-floor estimate reaches beyond the sidebands.
_FLOOR_MARGIN = 8

_WINDOW_FIELDS = ("pattern", "rows", "trace", "trace_width", "dispersion_axis")


def _frozen_array(value, dtype) -> np.ndarray:
    out = np.array(value, dtype=dtype)
    out.setflags(write=False)
    return out


def _check_rows(rows):
    if rows is None or isinstance(rows, slice):
        return rows
    if isinstance(rows, (bool, np.bool_, str, bytes)) or not np.iterable(rows):
        raise TypeError(f"rows must be a slice or integer indices, got {rows!r}")
    idx = np.asarray(rows)
    if idx.ndim != 1 or idx.dtype.kind not in "iu":
        raise TypeError(f"rows must be a slice or a 1-D array of integer indices, got {rows!r}")
    if idx.size < 4:
        hint = (f"; for the rows {idx[0]} to {idx[1] - 1} give slice({idx[0]}, {idx[1]}) "
                f"(--rows {idx[0]}:{idx[1]})" if idx.size == 2 and idx[1] > idx[0] + 1
                else "")
        raise ValueError(f"rows={rows!r} are {idx.size} row indices, and a window needs at "
                         "least 4 (two rows of each CFA row parity)" + hint)
    return _frozen_array(idx, idx.dtype)


def _check_trace(trace):
    """A number, an array or list of centres (copied, read-only), or an object as given
    (a specreduce trace, a `~specutils_colorcal.extract.trace.TraceFit`, a function)."""
    if trace is None:
        return None
    if isinstance(trace, (bool, np.bool_, str, bytes)):
        raise TypeError(f"trace must be the trace centre (a number, one per column, a "
                        f"function of the column or a specreduce trace), got {trace!r}")
    if isinstance(trace, numbers.Real):
        value = float(trace)
        if not np.isfinite(value) or value < 0:
            raise ValueError(f"trace must be a row >= 0 (the trace centre), got {trace!r}")
        return value
    if isinstance(trace, (list, tuple, np.ndarray)):
        values = np.ma.filled(np.ma.asarray(trace, dtype=float), np.nan)
        if values.ndim != 1:
            raise ValueError(f"trace must hold one centre per column (1-D), got shape "
                             f"{values.shape}")
        return _frozen_array(values, float)
    if hasattr(trace, "trace") or hasattr(trace, "centre") or callable(trace):
        return trace
    raise TypeError(f"trace must be the trace centre (a number, one per column, a function "
                    f"of the column or a specreduce trace), got {type(trace).__name__}")


def _check_reject(reject):
    """True or False as given, else the words of `REJECTIONS` named (a tuple, in their
    order)."""
    if isinstance(reject, (bool, np.bool_)):
        return bool(reject)
    words = (reject,) if reject in REJECTIONS else reject
    if not isinstance(words, (tuple, list, set, frozenset)) or \
            not all(isinstance(w, str) for w in words):
        raise TypeError(f"reject must be True, False or names among {REJECTIONS} (e.g. "
                        f"('outliers',)), got {reject!r}")
    unknown = [w for w in words if w not in REJECTIONS]
    if unknown:
        raise ValueError(f"reject names {unknown[0]!r}; give names among {REJECTIONS} "
                         f"(e.g. ('outliers',): no compact-source mask), or True/False")
    if "sources" in words and "all-sources" in words:
        raise ValueError("reject names both 'sources' and 'all-sources'; give one (all-"
                         "sources: every compact source found masked, however many)")
    return tuple(w for w in REJECTIONS if w in words)


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and \
            a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=True))
    if isinstance(a, (int, float, str, slice, type(None))):
        return type(a) is type(b) and a == b
    return a is b


@dataclasses.dataclass(frozen=True, eq=False)
class ExtractionOptions:
    """How the colour samples of a raw Bayer frame are extracted.

    Every field is checked on construction (a `TypeError` or `ValueError` naming it);
    `replace` gives a changed copy, checked again. The object never changes: arrays
    given (``rows``, ``trace``) are copied read-only.

    Parameters
    ----------
    pattern : str, optional
        CFA pattern of ``data[0, 0]`` (``"RGGB"``, ``"BGGR"``, ``"GRBG"``, ``"GBRG"``);
        default the frame's ``BAYERPAT`` with its offsets and ``ROWORDER``. ``"auto"``
        (the calibrator only): the best-fitting of the four patterns.
    rows : slice or array of int, optional
        Cross-dispersion indices of a fixed window (``slice(None)``: every row).
    trace : float, array-like, callable or specreduce trace, optional
        Instead of ``rows``: the trace centre at every position along the dispersion (a
        number for a straight trace, an array or list, a function of the column,
        ``FlatTrace``, ``FitTrace``, ``ArrayTrace``, or a
        `~specutils_colorcal.extract.trace.TraceFit` found in a frame read in parts);
        the window follows it. With neither ``rows`` nor ``trace`` the trace is found
        and followed.
    trace_width : int, optional
        Full width (rows) of a window around a trace; default `DEFAULT_TRACE_WIDTH`
        for a trace given, and ``TRACE_SIGMAS`` profile sigmas on each side (plus a
        row) for a trace found.
    dispersion_axis : int
        1: dispersion along ``data[row, x]`` (default); 0: along ``data[x, column]``.
    background : {"auto", "sidebands", "none"}
        Subtract the per-colour background measured in sidebands beyond the window
        (``auto``, default: when the frame has the rows for them; ``sidebands``:
        required).
    background_gap : int, optional
        Rows between the window and each sideband; default: the sidebands start
        ``SIDEBAND_SIGMAS`` profile widths from the trace centre, clear of its wings.
    background_width : int, optional
        Rows per sideband (at least 4); default as many as the frame has, up to
        `MAX_SIDEBAND_ROWS`.
    background_smooth : int
        Knot spacing (columns) of the background's spline along the dispersion.
    reject : bool, str or tuple of str
        What is rejected besides the unusable pixels, among `REJECTIONS`:
        ``"outliers"`` - outlying pixels (cosmic rays, hot pixels) against the local
        cross-dispersion profile, per colour row; ``"sources"`` - compact sources (a
        slitless frame's zero-order image) found and masked, unless more than
        `~specutils_colorcal.extract.stages.MAX_COMPACT_SOURCES` are found (the
        emission lines of a line lamp); ``"all-sources"`` - every compact source found
        masked, however many. True (default) is ``("outliers", "sources")``, False is
        ``("sources",)`` (no outlier rejection); ``("outliers",)`` keeps the compact
        sources in, ``()`` rejects nothing.
    rejection_threshold : float
        The rejection threshold in sigma.
    window_drift_limit : float or None
        Warn when the profile's centre moves by more than this (pixels) across a fixed
        window (a tilted trace the window does not follow); None: never.

    Examples
    --------
    >>> from specutils_colorcal.extract import ExtractionOptions
    >>> options = ExtractionOptions(rows=slice(20, 44), background="sidebands")
    >>> options.rows, options.reject
    (slice(20, 44, None), True)
    >>> options.replace(reject=False).reject
    False
    >>> ExtractionOptions(background="sky")
    Traceback (most recent call last):
    ...
    ValueError: background must be one of ('auto', 'sidebands', 'none'), got 'sky'

    The rows the extraction reads for a window of rows 100..120 of a 2000-row frame
    (its sidebands, their gap and the margin of the ADC-floor estimate):

    >>> ExtractionOptions(background_width=40).rows_read(100, 120, 2000, sigma=2.0,
    ...                                                  half=10)
    (0, 695)
    """

    pattern: str | None = None
    rows: slice | np.ndarray | None = None
    trace: object = None
    trace_width: int | None = None
    dispersion_axis: int = 1
    background: str = "auto"
    background_gap: int | None = None
    background_width: int | None = None
    background_smooth: int = 512
    reject: bool = True
    rejection_threshold: float = 5.0
    window_drift_limit: float | None = 0.5

    def __post_init__(self):
        def set_(name, value):
            object.__setattr__(self, name, value)

        if self.pattern is not None:
            if not isinstance(self.pattern, str):
                raise TypeError(f"pattern must be a CFA pattern name such as 'RGGB' (or "
                                f"'auto'), got {self.pattern!r}")
            text = self.pattern.strip()
            set_("pattern", "auto" if text.lower() == "auto" else validate_pattern(text))
        set_("rows", _check_rows(self.rows))
        set_("trace", _check_trace(self.trace))
        if self.rows is not None and self.trace is not None:
            raise TypeError("give rows or trace, not both (rows: a fixed window; trace: "
                            "a window that follows the trace)")
        if self.trace_width is not None:
            set_("trace_width", positive_int(self.trace_width, "trace_width", minimum=2))
        if isinstance(self.dispersion_axis, (bool, np.bool_)) or \
                self.dispersion_axis not in (0, 1):
            raise ValueError(f"dispersion_axis must be 0 or 1, got {self.dispersion_axis!r}")
        set_("dispersion_axis", int(self.dispersion_axis))
        if self.background not in BACKGROUNDS:
            raise ValueError(f"background must be one of {BACKGROUNDS}, got "
                             f"{self.background!r}")
        if self.background_gap is not None:
            set_("background_gap", positive_int(self.background_gap, "background_gap",
                                                minimum=0))
        if self.background_width is not None:
            set_("background_width", positive_int(self.background_width, "background_width",
                                                  minimum=4))
        set_("background_smooth", positive_int(self.background_smooth, "background_smooth"))
        set_("reject", _check_reject(self.reject))
        set_("rejection_threshold", positive_float(self.rejection_threshold,
                                                   "rejection_threshold"))
        if self.window_drift_limit is not None:
            set_("window_drift_limit", positive_float(self.window_drift_limit,
                                                      "window_drift_limit", allow_zero=True))

    def __eq__(self, other):
        if not isinstance(other, ExtractionOptions):
            return NotImplemented
        return all(_same(getattr(self, f.name), getattr(other, f.name))
                   for f in dataclasses.fields(self))

    __hash__ = None

    def replace(self, **changes) -> ExtractionOptions:
        """A copy with some fields changed (checked like the original)."""
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            raise TypeError(f"ExtractionOptions has no field {unknown[0]!r}; the fields are "
                            f"{', '.join(f.name for f in dataclasses.fields(self))}")
        return dataclasses.replace(self, **changes)

    def with_window(self, *, pattern=None, rows=None, trace=None, trace_width=None,
                    dispersion_axis=None) -> ExtractionOptions:
        """These options with the window of one frame: the values given (not None)
        replace the options' own; ``rows`` or ``trace`` replaces both of them."""
        changes = {k: v for k, v in (("pattern", pattern), ("trace_width", trace_width),
                                     ("dispersion_axis", dispersion_axis)) if v is not None}
        if rows is not None or trace is not None:
            changes.update(rows=rows, trace=trace)
        return self.replace(**changes) if changes else self

    @property
    def window(self) -> dict:
        """The window fields (``pattern``, ``rows``, ``trace``, ``trace_width``,
        ``dispersion_axis``), as keywords of `with_window`."""
        return {name: getattr(self, name) for name in _WINDOW_FIELDS}

    @property
    def rejects_outliers(self) -> bool:
        """Whether outlying pixels are rejected (``reject`` True or naming "outliers")."""
        return self.reject is True or (not isinstance(self.reject, bool)
                                       and "outliers" in self.reject)

    @property
    def source_masking(self) -> str:
        """How compact sources are masked: ``"auto"`` (when few are found), ``"off"`` or
        ``"force"`` (every one found), from ``reject``.

        Examples
        --------
        >>> from specutils_colorcal.extract import ExtractionOptions
        >>> [ExtractionOptions(reject=r).source_masking
        ...  for r in (True, False, ("outliers",), ("outliers", "all-sources"))]
        ['auto', 'auto', 'off', 'force']
        """
        if isinstance(self.reject, bool):
            return "auto"
        return "force" if "all-sources" in self.reject else \
            "auto" if "sources" in self.reject else "off"

    # ------------------------------------------------------------------ geometry
    def found_trace_half(self, sigma: float) -> int:
        """Half height (rows) of the window around a trace found with profile ``sigma``."""
        if self.trace_width is not None:
            return self.trace_width // 2
        return int(np.ceil(TRACE_SIGMAS * sigma)) + 1

    def given_trace_half(self) -> int:
        """Half height (rows) of the window around a trace given."""
        return (DEFAULT_TRACE_WIDTH if self.trace_width is None else self.trace_width) // 2

    def sideband_gap(self, half: float, sigma: float | None) -> int:
        """Rows between a window of half height ``half`` and each sideband: the
        ``background_gap`` given, else clear of the profile's wings."""
        if self.background_gap is not None:
            return int(self.background_gap)
        wing = SIDEBAND_SIGMAS * sigma if sigma is not None and np.isfinite(sigma) \
            else half + 3
        return int(max(3, np.ceil(wing - half)))

    def sideband_geometry(self, idx: np.ndarray, n_cross: int,
                          sigma: float | None) -> tuple[int, int]:
        """(gap, width) of the sidebands of the window ``idx`` (row indices, shape
        (h, n) or (h, 1)) in a frame of ``n_cross`` rows: clear of the trace's wings,
        as wide as there is room (on the roomier side), up to `MAX_SIDEBAND_ROWS`."""
        gap = self.sideband_gap(0.5 * (idx.max(axis=0) - idx.min(axis=0)).min(), sigma)
        width = self.background_width
        if width is None:
            lower = idx.min(axis=0) - gap
            upper = n_cross - 1 - idx.max(axis=0) - gap
            room = max(float(np.median(lower)), float(np.median(upper)))
            width = int(np.clip(room, 4, MAX_SIDEBAND_ROWS))
        return int(gap), int(width)

    def region_margin(self) -> int:
        """Rows beyond a window given whose bad-pixel map the extraction computes."""
        gap = self.background_gap if self.background_gap is not None else _REGION_GAP
        return MAX_SIDEBAND_ROWS + gap + _REGION_MARGIN

    @staticmethod
    def floor_reach(height: int, sigma: float | None) -> int:
        """Rows about a window of ``height`` rows over which the ADC's floor is found."""
        return height + 2 * (MAX_SIDEBAND_ROWS + int(SIDEBAND_SIGMAS * (sigma or 0.0))
                             + _FLOOR_MARGIN)

    def rows_read(self, lo: int, hi: int, n_rows: int, *, sigma: float | None,
                  half: int) -> tuple[int, int]:
        """(start, stop) of the rows the extraction reads for a window of rows
        ``lo..hi`` of an ``n_rows`` frame (its sidebands, the region of its ADC floor
        and of its bad-pixel map), the start even so that the CFA pattern stays that of
        the frame.

        ``sigma`` is the profile's width when known (a trace found), ``half`` the
        window's half height.
        """
        gap = self.sideband_gap(half, sigma)
        width = self.background_width or MAX_SIDEBAND_ROWS
        margin = max(self.floor_reach(hi - lo, sigma), self.region_margin(),
                     gap + width + 1) + 2
        start = max(lo - margin, 0) // 2 * 2
        return start, min(hi + margin + 1, n_rows)
