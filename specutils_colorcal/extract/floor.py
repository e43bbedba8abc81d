"""The ADC's floor of a frame: its lowest value, how many usable pixels sit there and
the ADC's step above it.

A camera whose offset is too low clips the noise at the floor; the extraction
(`specutils_colorcal.extract.colors`) corrects the clipped means when the floor holds
more than a small fraction of the pixels *and* `noise_at_floor` finds the noise cut there.

Exact zeros are not clipping by themselves: a noise-free or very low-noise frame, or one
whose background was set to 0, holds long runs of zeros off the trace. Clipped noise
instead scatters the floor's pixels among pixels just above it, so that along a row a
pixel at the floor and its next pixel of the same colour differ about as often as
independent draws would (``2 p (1 - p)`` of the pairs, ``p`` the local fraction at the
floor); smooth zeros differ only where the signal leaves the floor, a few times a row.
"""

from __future__ import annotations

import numpy as np

__all__ = ["adc_floor", "noise_at_floor", "noise_is_cut", "NOISE_CUT_RATIO",
           "CHANGES_PER_FLOOR_PIXEL"]

#: Changes along the rows at the floor / those of independent draws, at and above which
#: the floor's pixels are clipped noise (`noise_is_cut`; independent draws give 1).
NOISE_CUT_RATIO = 0.5

#: Changes per pixel at the floor at and above which they are clipped noise (independent
#: draws give ``2 (1 - p)``, 0.1 with 95 % of a row's pixels at the floor).
CHANGES_PER_FLOOR_PIXEL = 0.05

#: Columns of a row over which the fraction at the floor is taken as constant.
_BLOCK = 32


def adc_floor(data, bad) -> tuple[float, float, float]:
    """(the lowest value, the fraction of the usable pixels at that value, the ADC's step
    above it (the gap to the next value, at most 1)) of ``data`` (no copies made); the
    pixels ``bad`` are left out.

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.extract.floor import adc_floor
    >>> data = np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 5.0]])
    >>> adc_floor(data, np.zeros(data.shape, bool))
    (0.0, 0.5, 1.0)
    """
    n_bad = int(np.count_nonzero(bad))
    n_good = data.size - n_bad
    if n_good == 0:
        return 0.0, 0.0, 0.0
    floor = float(np.min(data)) if n_bad == 0 else \
        float(np.min(data, where=~bad, initial=np.inf))
    if np.isfinite(floor) and (floor + 2.0) - floor == 2.0:
        # only values below floor + 2 can be at the floor or set the step (at most 1),
        # gathered a few rows at a time (small temporaries)
        rows = [slice(k, k + 64) for k in range(0, data.shape[0], 64)]
        low = np.concatenate([data[r][(data[r] < floor + 2.0) & ~bad[r]] if n_bad
                              else data[r][data[r] < floor + 2.0] for r in rows])
        n_at = int(np.count_nonzero(low == floor))
        above = low[low > floor]
        step = (min(float(above.min()) - floor, 1.0) if above.size else 1.0) \
            if n_at < n_good else 0.0
        return floor, n_at / n_good, step
    good = ~bad
    at = (data == floor) & good
    n_at = int(np.count_nonzero(at))
    step = (min(float(np.min(data, where=good & ~at, initial=np.inf)) - floor, 1.0)
            if n_at < n_good else 0.0)
    return floor, n_at / n_good, step


def noise_at_floor(data, bad, floor: float) -> tuple[float, float, float]:
    """(the changes at the floor, the changes independent draws would give, the pixels at
    the floor) along the rows of ``data`` (the dispersion along axis 1; ``bad`` pixels
    left out; no copies made).

    A change is a pair of the same colour next to each other along a row (``x`` and
    ``x + 2``) with one pixel at ``floor`` and the other above it. Noise clipped at the
    floor makes the pixels at the floor independent draws: ``2 p (1 - p)`` of the pairs
    change, ``p`` the fraction at the floor among the pair's colour in its block of 32
    columns of its row; the changes per pixel at the floor are ``2 (1 - p)``. Exact zeros
    off the trace of a noise-free frame sit in runs, which change only where they end
    (`noise_is_cut`).

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.extract.floor import noise_at_floor
    >>> rng = np.random.default_rng(1)
    >>> clipped = np.maximum(np.rint(rng.normal(0.0, 3.0, (40, 256))), 0.0)
    >>> changes, expected, n_at = noise_at_floor(clipped, np.zeros(clipped.shape, bool), 0.0)
    >>> bool(0.9 < changes / expected < 1.1), bool(changes / n_at > 0.5)
    (True, True)
    """
    n_rows, n_cols = data.shape
    n_blocks = -(-n_cols // _BLOCK)
    pad = n_blocks * _BLOCK - n_cols
    changes = expected = n_floor = 0.0

    def per_block(a, extra=0):  # counts per row, block and colour (column parity)
        a = np.pad(a, ((0, 0), (0, pad + extra)))
        return a.reshape(a.shape[0], n_blocks, _BLOCK // 2, 2).sum(axis=2)

    for k in range(0, n_rows, 64):  # (a few rows at a time: small temporaries)
        rows = slice(k, k + 64)
        good = ~bad[rows]
        at = (data[rows] == floor) & good
        pair = good[:, :-2] & good[:, 2:]
        changes += float(np.count_nonzero(pair & (at[:, :-2] != at[:, 2:])))
        n_at = per_block(at)
        p = n_at / np.maximum(per_block(good), 1)
        expected += float(np.sum(2.0 * p * (1.0 - p) * per_block(pair, 2)))
        n_floor += float(n_at.sum())
    return changes, expected, n_floor


def noise_is_cut(data, bad, floor: float) -> bool:
    """Whether the pixels of ``data`` at ``floor`` are clipped noise (`noise_at_floor`):
    they change along the rows at least half as often as independent draws would, and
    at least once every 20 pixels at the floor.

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.extract.floor import noise_is_cut
    >>> rng = np.random.default_rng(1)
    >>> no_bad = np.zeros((40, 256), bool)
    >>> noise_is_cut(np.maximum(np.rint(rng.normal(0.0, 3.0, (40, 256))), 0.0), no_bad, 0.0)
    True
    >>> smooth = np.zeros((40, 256))
    >>> smooth[15:25] = np.rint(np.linspace(-20.0, 50.0, 256)).clip(0.0)  # zeros in runs
    >>> noise_is_cut(smooth, no_bad, 0.0)
    False
    """
    changes, expected, n_at = noise_at_floor(data, bad, floor)
    return bool(expected > 0 and changes >= NOISE_CUT_RATIO * expected
                and changes >= CHANGES_PER_FLOOR_PIXEL * n_at)
