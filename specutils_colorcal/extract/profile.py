"""The cross-dispersion profile of a trace window: shares, outlier rejection, clipping.

Within one colour row (*slot*) of a column every pixel has the same colour, so the
share of the slot's light that a pixel holds is colour-free: it is the profile. Its
local estimate, the running median along the dispersion of each pixel's share,
predicts every pixel from its slot's total, which gives:

* `reject_outliers` - optimal-extraction rejection (Horne 1986): in every slot of every
  column the pixel furthest from its prediction is rejected while it is more than
  ``threshold`` sigma off, the slot total re-estimated each time. Cosmic rays and hot
  pixels go; nothing of a clean frame does (a 2 % profile error is allowed for);
* `clipping_bias` - what the ADC's floor adds on average to every pixel, from its
  *expected* level (not from its own value, which would bias the correction);
* `slot_weights` - each slot's share of the profile held by its usable pixels, times
  its share of a Gaussian profile of the trace's centre and width when the window
  cuts the tails (the two colour rows lose unequal parts of a truncated profile).
"""

from __future__ import annotations


import numpy as np

__all__ = ["slot_fractions", "predict", "reject_outliers", "clipping_bias", "slot_weights",
           "PROFILE_ERROR"]

#: Relative error of the local profile estimate allowed for in the rejection's sigma.
PROFILE_ERROR = 0.02

_CLIP_ITERATIONS = 3


def _slot_sums(values, parity):
    """The sums over every column's pixels of each colour row (shape (2, n))."""
    if parity.ndim == 2 and parity.strides[1] == 0:  # a parity per row (broadcast)
        # the rows of a parity alone: the same sums, without the zeros of the others
        values = np.broadcast_to(values, parity.shape)
        return np.stack([np.sum(values[rows], axis=0, dtype=float)
                         for rows in parity_rows(parity[:, 0])])
    return np.stack([np.sum(np.where(parity == s, values, 0.0), axis=0) for s in (0, 1)])


def parity_rows(row_parity):
    """The rows of parity 0 and of parity 1: slices (views, not copies) when the rows
    alternate between the two parities, else boolean masks."""
    row_parity = np.asarray(row_parity)
    if row_parity.size >= 2 and np.all(row_parity[1:] != row_parity[:-1]):
        first = int(row_parity[0])
        return [slice(first, None, 2), slice(1 - first, None, 2)]
    return [row_parity == s for s in (0, 1)]


def _per_pixel(per_slot, parity):
    """A value per slot (2, n) at every pixel of its slot."""
    if parity.ndim == 2 and parity.strides[1] == 0:  # a parity per row (broadcast)
        return per_slot[parity[:, 0]]
    return np.where(parity == 0, per_slot[0][None, :], per_slot[1][None, :])


def _finite(values):
    """``np.nan_to_num(values, copy=False)`` (one check when all are finite already)."""
    return values if np.isfinite(values).all() else np.nan_to_num(values, copy=False)


def _binned_median(values, size: int, cols_out, cols_in):
    """Median of every row over bins of ``size`` samples, interpolated linearly to
    ``cols_out`` (the rows' samples sit at ``cols_in``); NaN samples are ignored."""
    h, m = values.shape
    n_bins = max(1, int(np.ceil(m / size)))
    padded = np.full((h, n_bins * size), np.nan)
    padded[:, :m] = values
    ordered = padded.reshape(h, n_bins, size)
    ordered.sort(axis=2)  # NaN sort last (in place: no second copy)
    count = np.count_nonzero(np.isfinite(ordered), axis=2)
    lo = np.clip((count - 1) // 2, 0, size - 1)[..., None]
    hi = np.clip(count // 2, 0, size - 1)[..., None]
    med = 0.5 * (np.take_along_axis(ordered, lo, 2) + np.take_along_axis(ordered, hi, 2))[..., 0]
    med = np.where(count > 0, med, np.nan)
    binned = np.append(cols_in, np.full(n_bins * size - m, np.nan)).reshape(n_bins, size)
    known = ~np.isnan(binned)
    with np.errstate(invalid="ignore", divide="ignore"):  # nanmean's, without its warning
        centres = np.where(known, binned, 0.0).sum(axis=1) / known.sum(axis=1)
    if np.isnan(med).any():
        # a row's empty bins take the values of its nearest bins (interpolated between
        # them): a row that a tilted window holds over part of the frame only has a
        # share that changes along it, and its median elsewhere is not its share here
        index = np.arange(n_bins)
        for row in np.nonzero(np.isnan(med).any(axis=1))[0]:
            known = np.isfinite(med[row])
            med[row] = (np.interp(index, index[known], med[row, known]) if known.any()
                        else 0.0)
    if n_bins == 1:
        return np.repeat(med, cols_out.size, axis=1)
    # linear between the bins' centres, constant beyond the first and the last
    return interp_rows(cols_out, centres, med)


def interp_rows(x, xp, fp) -> np.ndarray:
    """``np.interp(x, xp, row)`` for every row of ``fp`` (h, len(xp)) at once: the same
    values (numpy's formula ``slope (x - xp[j]) + fp[j]``, ``fp[j]`` at a knot and
    beyond the ends); ``xp`` increasing, ``x`` and ``fp`` finite (else row by row)."""
    x, xp, fp = np.asarray(x, float), np.asarray(xp, float), np.asarray(fp, float)
    if not (np.isfinite(fp).all() and np.isfinite(x).all()) or xp.size < 2:
        return np.array([np.interp(x, xp, row) for row in fp]).reshape(fp.shape[0], x.size)
    j = np.searchsorted(xp, x, side="right") - 1  # xp[j] <= x < xp[j + 1]
    inner = (j >= 0) & (j < xp.size - 1)
    inner[inner] = xp[j[inner]] != x[inner]
    jj = np.clip(j, 0, xp.size - 2)
    slopes = np.diff(fp, axis=1) / np.diff(xp)[None]
    out = np.take(slopes, jj, axis=1)
    out *= (x - xp[jj])[None]
    out += np.take(fp, jj, axis=1)
    outer = np.flatnonzero(~inner)  # at a knot or beyond the ends: fp there
    out[:, outer] = fp[:, np.clip(j[outer], 0, xp.size - 1)]
    return out


def slot_fractions(block, bad, parity, *, inside=None, half: int = 5) -> np.ndarray:
    """Local profile: each pixel's share of its slot, a median along the dispersion.

    Only slots with every pixel usable give shares (a missing pixel would inflate the
    others'). The two colours a colour row alternates between are taken apart (medians
    over bins of ``2 half + 1`` columns of the same colour, interpolated between the
    bins) and then combined, weighted by their signal: the profile is the same for
    both, and the brighter colour measures it better. ``inside`` marks the pixels that
    belong to the window (a window following a trace, on a grid of whole rows).
    """
    excluded = bad if inside is None else bad | ~inside
    good = np.where(excluded, 0.0, block)
    sums = _slot_sums(good, parity)
    n_bad = _slot_sums(bad if inside is None else bad & inside, parity)
    incomplete = _per_pixel(n_bad > 0, parity)
    # (written in place: the values of the plain expressions, fewer window-sized arrays)
    slot_sum = _per_pixel(sums, parity)
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.divide(good, slot_sum, out=good)  # good / slot_sum
    np.copyto(share, np.nan, where=excluded | (slot_sum <= 0))
    del slot_sum  # (each colour's totals below from the sums)
    # the rows with a complete slot take only complete slots' shares
    usable_rows = np.any(np.isfinite(share) & ~incomplete, axis=1)
    np.copyto(share, np.nan, where=incomplete & usable_rows[:, None])
    cols = np.arange(share.shape[1], dtype=float)
    estimate = total_weight = None
    size = 2 * half + 1
    for q in (0, 1):
        sub = cols[q::2]
        if sub.size == 0:
            continue
        prof = _binned_median(share[:, q::2], size, cols, sub)
        np.clip(_finite(prof), 0.0, None, out=prof)
        # the slot totals repeat over a colour row's pixels: the medians of the rows
        # that are alike are taken once
        totals = np.where(np.isfinite(share[:, q::2]),
                          _per_pixel(sums[:, q::2], parity[:, q::2]), np.nan)
        first = {}
        which = np.array([first.setdefault(row.tobytes(), i) for i, row in enumerate(totals)])
        alike, which = np.unique(which, return_inverse=True)
        weight = _binned_median(totals[alike], size, cols, sub)
        np.clip(_finite(weight), 0.0, None, out=weight)
        weight = weight[which]
        np.multiply(weight, prof, out=prof)
        if estimate is None:  # Σ over the colours of weight x profile, and of weight
            estimate, total_weight = prof, weight
            estimate += 0.0  # (0 + x: a -0 is 0, as summed from zeros)
        else:
            estimate += prof
            total_weight += weight
    if estimate is None:
        return np.zeros(share.shape)
    positive = total_weight > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.divide(estimate, total_weight, out=estimate)
    out[~positive] = 0.0
    return out


def predict(block, bad, parity, fractions) -> np.ndarray:
    """Every pixel's prediction: its profile share times its slot's total from the
    usable pixels (the total is the ratio estimate ``Σ d / Σ f`` over them; pixels
    outside the window count as not usable)."""
    good = ~bad
    num = _slot_sums(np.where(good, block, 0.0), parity)
    den = _slot_sums(np.where(good, fractions, 0.0), parity)
    with np.errstate(invalid="ignore", divide="ignore"):
        total = np.where(den > 0, num / den, 0.0)
    return fractions * _per_pixel(total, parity)


def _sigma(pred, gain, read_noise, extra_var):
    """sqrt(max(pred, 0) / gain + read_noise² / gain² + 1/12 + extra_var
    + (PROFILE_ERROR pred)²), summed in that order in one array."""
    out = np.maximum(pred, 0.0)
    out /= gain
    out += read_noise**2 / gain**2
    out += 1.0 / 12.0
    out += extra_var
    spread = PROFILE_ERROR * pred
    out += np.multiply(spread, spread, out=spread)
    return np.sqrt(out, out=out)


def reject_outliers(block, bad, parity, fractions, *, gain: float, read_noise: float,
                    extra_var=0.0, threshold: float = 5.0, max_rounds: int = 12):
    """(bad mask with the outliers added, count rejected), Horne-style, per slot.

    Parameters
    ----------
    block : numpy.ndarray, shape (h, n)
        Window pixels, background subtracted (frame units).
    bad : numpy.ndarray of bool
        Pixels already excluded.
    parity : numpy.ndarray of int
        Colour row (0 or 1) of every pixel.
    fractions : numpy.ndarray
        The local profile (`slot_fractions`).
    gain, read_noise : float
        e-/count and e-: the noise model.
    extra_var : float or numpy.ndarray
        Further variance per pixel (the background's).
    threshold : float
        Rejection threshold in sigma.
    """
    bad = bad.copy()
    rejected = 0
    cols = np.arange(block.shape[1])
    # a parity per row: each colour row's rows taken as they are (no masking of the other)
    by_row = parity.ndim == 2 and parity.strides[1] == 0
    for _ in range(max_rounds):
        pred = predict(block, bad, parity, fractions)
        sigma = _sigma(pred, gain, read_noise, extra_var)
        z = np.abs(np.subtract(block, pred, out=pred), out=pred)
        z /= sigma  # |block - pred| / sigma
        np.copyto(z, -np.inf, where=bad)
        flagged = np.zeros_like(bad)
        for s, rows in enumerate(parity_rows(parity[:, 0]) if by_row else (None, None)):
            zs = np.where(parity == s, z, -np.inf) if rows is None else z[rows]
            worst = np.argmax(zs, axis=0)
            hit = zs[worst, cols] > threshold
            at = worst[hit] if rows is None else np.arange(z.shape[0])[rows][worst[hit]]
            flagged[at, cols[hit]] = True
        n_new = int(flagged.sum())
        if not n_new:
            break
        bad |= flagged
        rejected += n_new
    return bad, rejected


def clipping_bias(block, bad, parity, fractions, background, *, floor: float, gain: float,
                  read_noise: float, step: float = 0.0) -> np.ndarray:
    """What the ADC's ``floor`` adds, on average, to every pixel of a window.

    A pixel of expected raw level ``e`` (signal plus ``background``) and noise
    ``sigma`` reads, on average, the mean of ``max(X, floor)``: more than ``e`` when
    ``e`` lies within a few sigma of the floor. Subtracting that excess keeps every pixel
    (excluding the clipped ones would make the colours depend on how well the profile
    restores their share, to 1e-4). The expected level is the profile share times the
    slot's total *smoothed along the dispersion* (binned medians over 33 columns of a
    colour), so that a pixel's own noise does not set its correction; the totals hold
    the excess too, so they are recomputed without it (three rounds). ``step`` is the
    ADC's step (frame units; see `~specutils_colorcal.extract.background.censored_mean`).
    """
    from .background import censored_mean

    good = ~bad
    den = _slot_sums(np.where(good, fractions, 0.0), parity)
    cols = np.arange(block.shape[1], dtype=float)
    excess = np.zeros(block.shape)
    for _ in range(_CLIP_ITERATIONS):  # the totals themselves hold the excess
        num = _slot_sums(np.where(good, block - excess, 0.0), parity)
        with np.errstate(invalid="ignore", divide="ignore"):
            total = np.where(den > 0, num / den, np.nan)
        smooth = np.zeros_like(total)
        for q in (0, 1):
            sub = cols[q::2]
            if sub.size:
                smooth[:, q::2] = _binned_median(total[:, q::2], 33, sub, sub)
        smooth = np.nan_to_num(smooth)
        level = fractions * _per_pixel(smooth, parity) \
            + background
        sigma = np.sqrt(read_noise**2 / gain**2 + np.maximum(level, 0.0) / gain + 1.0 / 12.0)
        excess = censored_mean(level, floor, sigma, step=step) - level
    return excess


def slot_weights(fractions, bad, parity, row_index, *, centre, sigma,
                 inside=None, sampled: bool = False) -> np.ndarray:
    """Each slot's profile share held by its usable pixels (shape (2, n)).

    The local profile gives the share of a slot's light its usable pixels hold; for a
    profile wider than 2 pixels RMS the slot's share of a Gaussian of the trace's
    ``centre`` (per column, in rows) and ``sigma`` corrects for a window cutting the
    tails. (Narrower profiles need the row balance fitted instead.) Sums run over the
    pixels ``inside`` the window. ``sampled``: a narrow profile modelled per colour row
    (`specutils_colorcal.extract.narrow`): each slot's share is that of the Gaussian
    sampled at its usable rows' centres, relative to the column's mean over its slots.
    """
    inside = np.ones(np.shape(fractions), bool) if inside is None else inside
    if sampled:
        from .narrow import sampled_shares

        share = sampled_shares(row_index, centre, sigma)
        kept = _slot_sums(np.where(inside & ~bad, share, 0.0), parity)
        full = _slot_sums(np.where(inside, share, 0.0), parity)
        mean = full.mean(axis=0, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(mean > 0, kept / mean, 0.0)
    every = bool(inside.all())  # (a window on whole rows: nothing to mask)
    full = _slot_sums(fractions if every else np.where(inside, fractions, 0.0), parity)
    kept = _slot_sums(np.where(bad if every else bad | ~inside, 0.0, fractions), parity)
    n_all = _slot_sums(inside, parity)
    n_kept = _slot_sums(inside & ~bad, parity)
    with np.errstate(invalid="ignore", divide="ignore"):
        # without a profile (no signal) a slot's pixels count alike
        weight = np.where(full > 0, kept / full, np.where(n_all > 0, n_kept / n_all, 0.0))
    if sigma >= 2.0:
        with np.errstate(over="ignore", invalid="ignore"):
            # exp(-0.5 ((row - centre) / sigma)²), written in one array
            share = np.subtract(row_index, np.asarray(centre)[None, :])
            share /= sigma
            np.multiply(share, share, out=share)
            share *= -0.5
            np.exp(share, out=share)
        slot_share = _slot_sums(share if every else np.where(inside, share, 0.0), parity)
        weight = weight * slot_share / slot_share.mean(axis=0, keepdims=True)
    return weight
