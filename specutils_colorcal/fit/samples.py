"""`Samples`: what every input kind gives the fit.

A Bayer frame, a stack of Bayer frames, monochrome frames through filters inserted in
turn and a science exposure of a star all become the same thing: at each column
(position x along the dispersion) a few *samples* k - a colour row's summed pixels, a
filter frame's summed pixels - with their counts, their additive variance, the share
of the cross-dispersion profile they hold, the channel (colour or filter) whose
response they follow and the gain group they belong to. The forward fits
(`specutils_colorcal.fit.forward`, `specutils_colorcal.fit.smooth_flux`) only ever see
this.

Several exposures of one set-up are fitted jointly by concatenating their samples
along the columns (`Samples.concatenate`): the columns of each exposure keep their
own x and their own flux (lamp flicker), and ``segment`` says which exposure a column
came from.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["Samples", "ForwardData"]


@dataclasses.dataclass(frozen=True)
class Samples:
    """Samples prepared for the forward fit (arrays of shape (K, n) unless noted).

    Attributes
    ----------
    x : numpy.ndarray, shape (n,)
        Position of each column (pixel index along the dispersion); columns of a stack
        of exposures repeat positions.
    counts : numpy.ndarray
        Summed counts of sample slot k at column x, in units of ``gain``; NaN where
        there is none.
    read_var : numpy.ndarray
        Additive variance (counts²) of each sample: pixels x (RN²/g² + 1/12), plus
        any background variance.
    weight : numpy.ndarray
        Profile share ``W`` of each sample (1 when all its pixels are used).
    color_index : numpy.ndarray of int
        Index into ``colors`` (and ``channels``) of each sample's channel.
    group : numpy.ndarray of int
        Gain group of each sample (0 .. n_groups-1).
    gain : float
        Electrons per count (1 when the counts are electrons).
    colors : tuple of str
        Sensor column of each channel (a column may serve several channels: ``G`` serves
        both greens of a Bayer mosaic).
    n_groups : int
    channels : tuple of str, optional
        Name of each channel (``R``, ``G1``, ``G2``, ``B``; filter names); default
        ``colors``.
    segment : numpy.ndarray of int, shape (n,), optional
        Exposure each column comes from (default all 0).
    n_pixels : numpy.ndarray, optional
        Pixels summed in each sample (default 1).
    meta : dict, optional
        Provenance of the samples for the solution's meta (pattern, window, gain, ...).
    masked_fraction : float, optional
        Fraction of the window's pixels excluded (saturated, non-finite, masked).
    offset_modes : numpy.ndarray, shape (m, K, n), optional
        An additive error common to the samples, as independent unit modes (in units of
        ``gain``): the uncertainty of a background already subtracted, which a nuisance
        term with unit priors carries into the covariance
        (`~specutils_colorcal.fit.terms.MeasuredOffsets`).
    """

    x: np.ndarray
    counts: np.ndarray
    read_var: np.ndarray
    weight: np.ndarray
    color_index: np.ndarray
    group: np.ndarray
    gain: float
    colors: tuple
    n_groups: int = 1
    channels: tuple | None = None
    segment: np.ndarray | None = None
    n_pixels: np.ndarray | None = None
    meta: dict = dataclasses.field(default_factory=dict)
    masked_fraction: float = 0.0
    offset_modes: np.ndarray | None = None

    def __post_init__(self):
        n = np.shape(self.x)[0]
        for name in ("counts", "read_var", "weight", "color_index", "group"):
            shape = np.shape(getattr(self, name))
            if len(shape) != 2 or shape[1] != n:
                raise ValueError(f"Samples.{name} must have shape (K, {n}), got {shape}")
        if self.channels is None:
            object.__setattr__(self, "channels", tuple(self.colors))
        if len(self.channels) != len(self.colors):
            raise ValueError("Samples.channels and Samples.colors must have equal lengths")
        if self.segment is None:
            object.__setattr__(self, "segment", np.zeros(n, dtype=int))
        if self.n_pixels is None:
            object.__setattr__(self, "n_pixels", np.ones(np.shape(self.counts)))
        if self.offset_modes is not None:
            shape = np.shape(self.offset_modes)
            if len(shape) != 3 or shape[1:] != np.shape(self.counts):
                raise ValueError(f"Samples.offset_modes must have shape (m, K, {n}), got "
                                 f"{shape}")

    @property
    def n_samples(self) -> int:
        """Sample slots per column (K)."""
        return int(np.shape(self.counts)[0])

    @property
    def n_columns(self) -> int:
        """Columns (n)."""
        return int(np.shape(self.x)[0])

    @property
    def n_segments(self) -> int:
        """Exposures the columns come from."""
        return int(np.max(self.segment)) + 1 if self.n_columns else 0

    @property
    def valid(self) -> np.ndarray:
        """Samples that enter the fit."""
        return np.isfinite(self.counts) & (self.weight > 0)

    def in_electrons(self) -> Samples:
        """The same samples with counts and variances in electrons (``gain`` 1)."""
        if self.gain == 1.0:
            return self
        g = float(self.gain)
        modes = None if self.offset_modes is None else self.offset_modes * g
        return dataclasses.replace(self, counts=self.counts * g, read_var=self.read_var * g * g,
                                   gain=1.0, offset_modes=modes)

    @classmethod
    def concatenate(cls, parts) -> Samples:
        """Join the samples of several exposures of one set-up along the columns.

        Every part must have the same sample slots, channels, groups and sensor columns;
        counts are converted to electrons, so each exposure keeps its own gain and read
        noise, and each column keeps its own flux. ``segment`` numbers the parts.

        Examples
        --------
        >>> import numpy as np
        >>> from specutils_colorcal.fit.samples import Samples
        >>> one = Samples(x=np.arange(3.0), counts=np.ones((2, 3)), read_var=np.ones((2, 3)),
        ...               weight=np.ones((2, 3)), color_index=np.array([[0] * 3, [1] * 3]),
        ...               group=np.zeros((2, 3), int), gain=2.0, colors=("R", "G"))
        >>> both = Samples.concatenate([one, one])
        >>> both.x.tolist(), both.segment.tolist(), float(both.counts[0, 0]), both.gain
        ([0.0, 1.0, 2.0, 0.0, 1.0, 2.0], [0, 0, 0, 1, 1, 1], 2.0, 1.0)
        """
        parts = [p.in_electrons() for p in parts]
        if not parts:
            raise ValueError("no samples to concatenate")
        first = parts[0]
        for i, p in enumerate(parts[1:], start=1):
            if (p.n_samples, p.colors, p.channels, p.n_groups) != (
                    first.n_samples, first.colors, first.channels, first.n_groups):
                raise ValueError(f"exposure {i} has other sample slots or channels than "
                                 "exposure 0; stack only frames of one set-up")
        offset = 0
        segments = []
        for p in parts:
            segments.append(p.segment + offset)
            offset += p.n_segments
        join = lambda name: np.concatenate([getattr(p, name) for p in parts], axis=-1)  # noqa: E731
        return cls(x=join("x"), counts=join("counts"), read_var=join("read_var"),
                   offset_modes=_block_modes(parts),
                   weight=join("weight"), color_index=join("color_index"), group=join("group"),
                   gain=1.0, colors=first.colors, n_groups=first.n_groups,
                   channels=first.channels, segment=np.concatenate(segments),
                   n_pixels=join("n_pixels"), meta=dict(first.meta),
                   masked_fraction=float(np.mean([p.masked_fraction for p in parts])))


def _block_modes(parts):
    """The parts' offset modes side by side: each exposure's modes act on its columns."""
    if all(p.offset_modes is None for p in parts):
        return None
    total = sum(0 if p.offset_modes is None else p.offset_modes.shape[0] for p in parts)
    n = sum(p.n_columns for p in parts)
    out = np.zeros((total, parts[0].n_samples, n))
    row = col = 0
    for p in parts:
        if p.offset_modes is not None:
            m = p.offset_modes.shape[0]
            out[row:row + m, :, col:col + p.n_columns] = p.offset_modes
            row += m
        col += p.n_columns
    return out


#: The name of `Samples` in earlier releases (``specutils_colorcal.fit.forward``).
ForwardData = Samples
