"""The ADC's floor of a frame: its lowest value, how many usable pixels sit there and
the ADC's step above it.

A camera whose offset is too low clips the noise at the floor; the extraction
(`specutils_colorcal.extract.colors`) corrects the clipped means when the floor holds
more than a small fraction of the pixels.
"""

from __future__ import annotations

import numpy as np

__all__ = ["adc_floor"]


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
