"""Arc lines found, identified and measured against an approximate λ(x), blends included.

Step 1 of `~specutils_colorcal.characterize.characterize_sensor` for any number of arc
frames, each with its own line list. It starts from an approximate solution - the
continuum's colours through a prior sensor curve (`~specutils_colorcal.characterize.
bootstrap`), the user's ``reference``, or specreduce's global line matching - and

1. **measures the line-spread function** (LSF): the widths of the strongest isolated
   peaks of the colour-summed arc (a [1, 2, 1] / 4 filter first removes the mosaic's
   column-to-column colour modulation), refined later by the line fits themselves;
2. **aligns** the line lists with the arcs: the cross-correlation of each frame's
   spectrum with a model spectrum of its list (one Gaussian of the LSF per line) over
   a shift and a stretch of the whole frame, summed over the frames; then a smooth
   correction followed from line to line (`_consensus`): every line may take one
   observed peak within the tolerance, and dynamic programming picks the matches whose
   offsets change least along the frame - which removes the curved error of an
   approximate solution from a prior curve (tens of Å at the ends, where the sensor is
   weak) without locking on a neighbouring line;
3. **measures every line**: the lines of a list are grouped where they lie closer
   than `BLEND_FWHM` LSF widths (a blend at this resolution); each group is fitted
   to the samples of its window - every sample at its own column, one
   pixel-integrated Gaussian per line with the relative positions given by the
   current solution, one amplitude per line and colour, a level per colour, the
   neighbouring groups' lines included - first by a scan of a common shift within
   the current tolerance, then by a least-squares refinement of the shift and the
   width. Lines closer than `UNRESOLVED_FWHM` widths are one profile (their
   amplitudes tied by the list's ``intensity`` column) or, without intensities,
   left out (``blend``); a group whose brightest line is below `MIN_SNR` is ``not
   found``;
4. **fits one λ(x)** to the groups of all frames
   (`~specutils_colorcal.characterize.joint.fit_frames`): a polynomial of the
   first frame's pixel, each other frame seen through a pixel shift of its own
   (frames taken minutes apart move), weighted by the centres' errors, with 3-sigma
   clipping (``outlier``); steps 3-4 are repeated with the tolerance shrunk to the
   fit's scatter.

Every line of every list is reported
(`~specutils_colorcal.characterize.joint.line_report`): used or rejected, with the
reason.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import least_squares
from scipy.special import ndtr

from .._utils.progress import report
from ..exceptions import CalibrationError

__all__ = ["ArcFrame", "Feature", "prepare_frame", "measure_lsf", "align", "measure_features",
           "BLEND_FWHM", "UNRESOLVED_FWHM", "MIN_SNR", "FWHM_PER_SIGMA"]

FWHM_PER_SIGMA = 2.0 * np.sqrt(2.0 * np.log(2.0))
#: Lines closer than this many LSF FWHM are fitted together, as one blend.
BLEND_FWHM = 1.5
#: Lines closer than this many FWHM are one profile (amplitudes tied by intensities).
UNRESOLVED_FWHM = 0.5
#: A group whose brightest line has a lower amplitude signal-to-noise is "not found".
MIN_SNR = 5.0


@dataclasses.dataclass(frozen=True)
class ArcFrame:
    """One arc exposure, ready for identification.

    ``x, colour, counts, var`` are its complete colour samples (flattened);
    ``spectrum``/``noise`` the colour-summed 1-D spectrum (continuum-normalised when a
    continuum was given) after the [1, 2, 1] / 4 filter; ``wavelengths`` and
    ``intensities`` (NaN where unknown) its line list (vacuum Å).
    """

    index: int
    x: np.ndarray
    colour: np.ndarray
    counts: np.ndarray
    var: np.ndarray
    spectrum: np.ndarray
    noise: np.ndarray
    wavelengths: np.ndarray
    intensities: np.ndarray
    label: str
    n: int


@dataclasses.dataclass
class Feature:
    """A group of lines of one frame fitted together (one line unless a blend).

    ``ref`` indexes the brightest fitted line, whose measured centre ``x`` (pixel of
    its own frame) and error ``x_err`` are the group's measurement; ``amp``/``amp_cov``
    the per-colour amplitudes of a single line (the arc-lines fallback uses them).
    """

    frame: int
    lines: np.ndarray            # indices into the frame's list
    wavelengths: np.ndarray
    status: str = "measured"     # measured | not found | blend | outside the frame
    note: str = ""
    ref: int = 0
    x: float = np.nan
    x_err: float = np.nan
    sigma: float = np.nan
    snr: float = np.nan
    amp: np.ndarray | None = None
    amp_cov: np.ndarray | None = None
    tied: bool = False
    residual: float = np.nan

    @property
    def wavelength(self) -> float:
        return float(self.wavelengths[self.ref])


# ====================================================================== preparation


def _filtered(values):
    """[1, 2, 1] / 4: removes the mosaic's alternate-column modulation exactly."""
    out = np.convolve(values, [0.25, 0.5, 0.25], mode="same")
    out[[0, -1]] = values[[0, -1]]
    return out


def prepare_frame(index, ex_arc, flux, err, gain, rn, table, label) -> ArcFrame:
    """An `ArcFrame` from an extracted arc, its 1-D spectrum and its line list."""
    from .arc import flat_samples

    x, colour, counts, npix, full = (a.ravel() for a in flat_samples(ex_arc))
    ok = np.isfinite(counts) & (npix == full) & (npix > 0)
    c = counts[ok]
    var = np.maximum(c, 0.0) / gain + npix[ok] * ((rn / gain) ** 2 + 1.0 / 12.0) + 1.0
    lam = np.asarray(table["wavelength"].quantity.to_value("Angstrom"), dtype=float)
    inten = np.full(lam.size, np.nan)
    if "intensity" in table.colnames:
        values = np.asarray(table["intensity"], dtype=float)
        inten = np.where(np.isfinite(values) & (values > 0), values, np.nan)
    noise = np.sqrt(np.convolve(err**2, [1 / 16, 1 / 4, 1 / 16], mode="same"))
    return ArcFrame(index=index, x=x[ok].astype(float), colour=colour[ok].astype(int),
                    counts=c, var=var, spectrum=_filtered(flux), noise=noise,
                    wavelengths=lam, intensities=inten, label=label,
                    n=int(ex_arc.n_dispersion))


def _baseline(values, width):
    from scipy.ndimage import minimum_filter1d, uniform_filter1d

    size = max(int(width) | 1, 5)
    return uniform_filter1d(minimum_filter1d(values, size, mode="nearest"), size,
                            mode="nearest")


def measure_lsf(frames, hint: float | None = None) -> float:
    """The LSF's Gaussian sigma (pixels) from the isolated strong peaks of the arcs."""
    from scipy.signal import find_peaks, peak_widths

    widths = []
    for f in frames:
        s = f.spectrum - _baseline(f.spectrum, 0.05 * f.n)
        peaks, props = find_peaks(s, prominence=20.0 * f.noise, distance=2)
        if peaks.size == 0:
            continue
        w = peak_widths(s, peaks, rel_height=0.5)[0]
        gaps = np.diff(peaks)
        left = np.concatenate([[np.inf], gaps])
        right = np.concatenate([gaps, [np.inf]])
        isolated = (np.minimum(left, right) > 3.0 * w) & (w > 1.0)
        strong = props["prominences"] > np.percentile(props["prominences"], 50)
        widths.extend(w[isolated & strong] if np.any(isolated & strong) else w[isolated])
    if not widths:
        if hint is None:
            raise CalibrationError("no isolated line found in the arc frame(s) to measure "
                                   "the line width: check that the arc frames are arcs (a "
                                   "continuum has no lines); if every line is blended, "
                                   "give line_search=LineSearch(fwhm=...) (pixels)")
        return hint / FWHM_PER_SIGMA
    fwhm = float(np.median(widths))
    # The filter widens a Gaussian by a variance of 0.5 pixel².
    return float(np.sqrt(max((fwhm / FWHM_PER_SIGMA) ** 2 - 0.5, 0.09)))


# ====================================================================== alignment


def _comb(positions, weights, n, sigma):
    """A model spectrum: unit-area Gaussians of ``sigma`` at ``positions`` on 0..n-1."""
    x = np.arange(n, dtype=float)
    out = np.zeros(n)
    half = int(np.ceil(4 * sigma)) + 1
    for p, w in zip(positions, weights):
        if not np.isfinite(p) or p < -half or p > n + half:
            continue
        lo, hi = max(int(p) - half, 0), min(int(p) + half + 1, n)
        if hi > lo:
            out[lo:hi] += w * np.exp(-0.5 * ((x[lo:hi] - p) / sigma) ** 2)
    return out


def _line_image(frame, sigma):
    """The frame's spectrum compressed (square root above a running minimum)."""
    s = frame.spectrum - _baseline(frame.spectrum, 8 * FWHM_PER_SIGMA * sigma)
    s = np.sqrt(np.clip(s, 0.0, None))
    scale = np.percentile(s, 99.5)
    return s / scale if scale > 0 else s


def _weights(frame):
    w = np.ones(frame.wavelengths.size)
    known = np.isfinite(frame.intensities)
    if known.any():
        rel = frame.intensities / np.nanmax(frame.intensities)
        w = np.where(known, np.clip(rel, 1e-3, None) ** 0.25, 0.5)
    return w


def _correlation(obs, model, max_lag):
    """Normalised cross-correlation at lags -max_lag..max_lag (model shifted by lag)."""
    from scipy.signal import correlate

    n = obs.size
    lags = np.arange(-max_lag, max_lag + 1)
    full = correlate(obs, model, mode="full", method="fft")
    centre = n - 1
    idx = np.clip(centre + lags, 0, full.size - 1)
    norm = np.sqrt(np.sum(obs**2) * np.sum(model**2))
    return lags, (full[idx] / norm if norm > 0 else np.zeros(lags.size))


def align(frames, positions, sigma, *, shift_tol, scale_tol, window_tol):
    """A smooth pixel correction D(x) to the approximate positions of the lists' lines.

    ``positions(frame, wavelengths)`` gives each line's approximate pixel; the global
    shift (within ``shift_tol`` pixels) and stretch (within ``scale_tol``) come first,
    then the correction followed through the peaks within ``window_tol`` pixels.
    Returns a function ``corrected(frame, wavelengths) -> pixels``.
    """
    images = [_line_image(f, sigma) for f in frames]
    weights = [_weights(f) for f in frames]
    base = [positions(f, f.wavelengths) for f in frames]
    n = frames[0].n
    centre = 0.5 * (n - 1)
    max_lag = int(np.ceil(shift_tol))
    step = max(0.5 * sigma / (0.5 * n), 1e-5)
    scales = np.arange(-scale_tol, scale_tol + 0.5 * step, step) if scale_tol > 0 else [0.0]
    best = (-np.inf, 0.0, 0.0)
    for s in scales:
        total = 0.0
        for img, w, p in zip(images, weights, base):
            model = _comb(centre + (p - centre) * (1.0 + s), w, n, sigma)
            lags, corr = _correlation(img, model, max_lag)
            total = total + corr
        k = int(np.argmax(total))
        if total[k] > best[0]:
            best = (float(total[k]), float(s), float(lags[k]))
    _, s0, d0 = best

    def globally(f, lam):
        return centre + (positions(f, lam) - centre) * (1.0 + s0) + d0

    return _consensus(frames, globally, sigma, window_tol)


def _peaks(frame, sigma):
    """Positions of the significant peaks of a frame's spectrum (pixels)."""
    from scipy.signal import find_peaks

    s = frame.spectrum - _baseline(frame.spectrum, 8 * FWHM_PER_SIGMA * sigma)
    peaks, _ = find_peaks(s, prominence=8.0 * frame.noise, distance=max(int(sigma), 1))
    # Sub-pixel centre: a parabola through the peak and its neighbours.
    inner = peaks[(peaks > 0) & (peaks < s.size - 1)]
    a, b, c = s[inner - 1], s[inner], s[inner + 1]
    den = a - 2 * b + c
    off = np.where(den < 0, 0.5 * (a - c) / np.where(den < 0, den, -1.0), 0.0)
    return inner + np.clip(off, -1.0, 1.0)


def _candidates(frames, globally, sigma, tol):
    """(line position, offset to an observed peak within ``tol``, line number) of every
    pair, the lines of all frames numbered in order of position."""
    n = frames[0].n
    per_line = []
    for f in frames:
        peaks = _peaks(f, sigma)
        for pk in globally(f, f.wavelengths):
            if 0 <= pk <= n - 1:
                per_line.append((pk, peaks[np.abs(peaks - pk) <= tol] - pk))
    per_line.sort(key=lambda c: c[0])
    pos, off, item = [], [], []
    for k, (pk, offsets) in enumerate(per_line):
        pos.extend([pk] * offsets.size)
        off.extend(offsets)
        item.extend([k] * offsets.size)
    return np.array(pos), np.array(off), np.array(item, dtype=int)


def _consensus(frames, globally, sigma, tol, *, slope: float = 0.02):
    """A smooth correction d(x) to the positions ``globally`` gives, followed through
    the lines: every line of the lists may take one observed peak within ``tol``
    pixels (or none); dynamic programming finds the matches whose offsets change
    least from line to line (a change of ``Δd`` over ``Δx`` pixels costs
    ``Δd² / 2 (s² + (slope Δx)²)``, s = 1.5 LSF sigma; each match gains 1). The
    offsets of the matches, interpolated along x (constant beyond the outermost), are
    the correction; frames share it."""
    pos, off, item = _candidates(frames, globally, sigma, tol)
    if pos.size < 3:
        return globally
    s0 = max(1.5 * sigma, 2.0)
    m = pos.size
    score = np.ones(m)
    back = np.full(m, -1)
    for i in range(m):
        earlier = np.flatnonzero(item < item[i])
        if earlier.size == 0:
            continue
        dx = pos[i] - pos[earlier]
        cost = (off[i] - off[earlier]) ** 2 / (2.0 * (s0**2 + (slope * dx) ** 2))
        total = score[earlier] + 1.0 - cost
        j = int(np.argmax(total))
        if total[j] > score[i]:
            score[i], back[i] = total[j], earlier[j]
    path = []
    i = int(np.argmax(score))
    while i >= 0:
        path.append(i)
        i = int(back[i])
    path = np.array(path[::-1])
    if path.size < 3:
        return globally
    xs, ds = pos[path], off[path]
    # a running median over three removes a single wrong match
    if ds.size >= 3:
        med = ds.copy()
        med[1:-1] = np.median(np.stack([ds[:-2], ds[1:-1], ds[2:]]), axis=0)
        ds = med

    # beyond the outermost matches: the straight line through the last few
    ends = []
    for sl in (slice(0, 4), slice(-4, None)):
        if xs[sl].size >= 2 and np.ptp(xs[sl]) > 0:
            ends.append(float(np.clip(np.polyfit(xs[sl], ds[sl], 1)[0], -0.2, 0.2)))
        else:
            ends.append(0.0)

    def corrected(f, lam):
        p = globally(f, lam)
        d = np.interp(p, xs, ds)
        d = np.where(p < xs[0], ds[0] + ends[0] * (p - xs[0]), d)
        d = np.where(p > xs[-1], ds[-1] + ends[1] * (p - xs[-1]), d)
        return p + d

    return corrected


# ====================================================================== line fits


def _profile(x, centre, sigma):
    return ndtr((x + 0.5 - centre) / sigma) - ndtr((x - 0.5 - centre) / sigma)


def _design(x, colour, centres, ties, sigma):
    """Columns: one per (profile, colour), then a level per colour."""
    cols = []
    for members, ratio in ties:
        prof = sum(r * _profile(x, centres[m], sigma) for m, r in zip(members, ratio))
        for c in range(3):
            cols.append(np.where(colour == c, prof, 0.0))
    for c in range(3):
        cols.append((colour == c).astype(float))
    return np.stack(cols, axis=1)


def _solve(D, y, w):
    A = D * w[:, None]
    coef, *_ = np.linalg.lstsq(A, y * w, rcond=None)
    return coef, (y - D @ coef) * w


def _ties(wav_pos, inten, fwhm):
    """Profiles of a window: lines closer than UNRESOLVED_FWHM share one (tied)."""
    order = np.argsort(wav_pos)
    groups, current = [], [order[0]]
    for a, b in zip(order[:-1], order[1:]):
        if abs(wav_pos[b] - wav_pos[a]) < UNRESOLVED_FWHM * fwhm:
            current.append(b)
        else:
            groups.append(current)
            current = [b]
    groups.append(current)
    ties, unresolved = [], False
    for g in groups:
        if len(g) == 1:
            ties.append(([g[0]], [1.0]))
        elif np.all(np.isfinite(inten[g])):
            ties.append((list(g), list(inten[g] / np.max(inten[g]))))
        else:
            unresolved = True
            ties.append((list(g), [1.0] * len(g)))
    return ties, unresolved


def _fit_window(frame, sel, centres, ties, sigma, tol):
    """Scan, then refine, a common shift (and the width) of a window's profiles."""
    x, colour, y = frame.x[sel], frame.colour[sel], frame.counts[sel]
    w = 1.0 / np.sqrt(frame.var[sel])
    grid = np.arange(-tol, tol + 1e-9, max(sigma / 3.0, 0.05))
    chi2 = np.array([np.sum(_solve(_design(x, colour, centres + d, ties, sigma), y, w)[1] ** 2)
                     for d in grid])
    d0 = float(grid[int(np.argmin(chi2))])

    def resid(p):
        return _solve(_design(x, colour, centres + p[0], ties, p[1]), y, w)[1]

    lo_s, hi_s = 0.5 * sigma, 2.0 * sigma
    try:
        fit = least_squares(resid, [d0, sigma], x_scale=[0.1 * sigma, 0.1 * sigma],
                            bounds=([d0 - sigma, lo_s], [d0 + sigma, hi_s]))
    except (ValueError, np.linalg.LinAlgError):
        return None
    D = _design(x, colour, centres + fit.x[0], ties, fit.x[1])
    coef, r = _solve(D, y, w)
    dof = max(x.size - D.shape[1] - 2, 1)
    chi2_red = max(float(np.sum(r**2)) / dof, 1.0)
    try:
        cov_p = np.linalg.inv(fit.jac.T @ fit.jac) * chi2_red
        Dw = D * w[:, None]
        cov_a = np.linalg.inv(Dw.T @ Dw) * chi2_red
    except np.linalg.LinAlgError:
        return None
    return float(fit.x[0]), float(np.sqrt(cov_p[0, 0])), float(fit.x[1]), coef, cov_a


def _groups(pos, fwhm, n):
    """Chains of lines closer than BLEND_FWHM (indices sorted by position)."""
    inside = np.flatnonzero(np.isfinite(pos) & (pos > -1.0 * fwhm) & (pos < n - 1 + fwhm))
    order = inside[np.argsort(pos[inside])]
    groups = []
    for k in order:
        if groups and pos[k] - pos[groups[-1][-1]] < BLEND_FWHM * fwhm:
            groups[-1].append(int(k))
        else:
            groups.append([int(k)])
    return groups


def measure_features(frame, pos, sigma, tol, *,
                     stage: str = "measuring the lines") -> list[Feature]:
    """Fit every group of ``frame``'s list at its positions ``pos`` (pixels) ± ``tol``
    (each group fitted is reported, `specutils_colorcal._utils.progress.report`, as one
    of ``stage``)."""
    fwhm = FWHM_PER_SIGMA * sigma
    n = frame.n
    out = []
    outside = np.flatnonzero(~(np.isfinite(pos) & (pos > -1.0 * fwhm) & (pos < n - 1 + fwhm)))
    for k in outside:
        out.append(Feature(frame.index, np.array([k]), frame.wavelengths[[k]],
                           status="outside the frame"))
    margin = 3.0 * sigma + tol
    groups = _groups(pos, fwhm, n)
    for i_group, g in enumerate(groups):
        report(stage, i_group, len(groups))
        g = np.array(g)
        lo, hi = pos[g].min() - margin, pos[g].max() + margin
        feat = Feature(frame.index, g, frame.wavelengths[g])
        out.append(feat)
        sel = (frame.x >= lo) & (frame.x <= hi)
        if np.count_nonzero(sel) < 12:
            feat.status = "not found"
            feat.note = "too few samples in its window"
            continue
        near = np.flatnonzero(np.isfinite(pos) & (pos >= lo - 3 * sigma)
                              & (pos <= hi + 3 * sigma))
        members = np.union1d(near, g)
        ties, unresolved = _ties(pos[members], frame.intensities[members], fwhm)
        own = [i for i, (m, _) in enumerate(ties) if any(members[j] in g for j in m)]
        if unresolved and any(len(ties[i][0]) > 1 and not np.all(np.isfinite(
                frame.intensities[members[ties[i][0]]])) for i in own):
            feat.status = "blend"
            feat.note = (f"closer than {UNRESOLVED_FWHM:g} FWHM to another line and the "
                         "list gives no intensities to model the blend")
        res = _fit_window(frame, sel, pos[members], ties, sigma, tol)
        if res is None:
            feat.status = "not found" if feat.status == "measured" else feat.status
            feat.note = feat.note or "the profile fit failed"
            continue
        d, d_err, s_fit, coef, cov_a = res
        # The group's own profiles: the brightest by total amplitude is the reference.
        best, best_snr, best_tie = None, -np.inf, None
        for i in own:
            a = coef[3 * i:3 * i + 3]
            var = np.diag(cov_a)[3 * i:3 * i + 3]
            snr = float(np.sum(a) / np.sqrt(np.sum(var))) if np.all(var > 0) else 0.0
            if snr > best_snr:
                best, best_snr, best_tie = i, snr, ties[i]
        members_best = members[best_tie[0]]
        ref_line = members_best[int(np.argmax(best_tie[1]))]
        feat.ref = int(np.flatnonzero(g == ref_line)[0]) if ref_line in g else 0
        feat.snr = best_snr
        feat.sigma = s_fit
        feat.x = float(pos[g[feat.ref]] + d)
        feat.x_err = d_err
        feat.tied = len(best_tie[0]) > 1
        if feat.status == "measured" and best_snr < MIN_SNR:
            feat.status = "not found"
            feat.note = f"amplitude signal-to-noise {best_snr:.2g} (below {MIN_SNR:g})"
        if feat.status == "measured":
            if g.size > 1:
                others = ", ".join(f"{lam:.2f}" for lam in np.delete(feat.wavelengths, feat.ref))
                how = "tied by the list's intensities" if feat.tied else "free amplitudes"
                feat.note = f"blend with {others} Angstrom modelled ({how})"
            if len(best_tie[0]) == 1 and g.size == 1:
                feat.amp = coef[3 * best:3 * best + 3].copy()
                feat.amp_cov = cov_a[3 * best:3 * best + 3, 3 * best:3 * best + 3].copy()
    report(stage, len(groups), len(groups))
    return out
