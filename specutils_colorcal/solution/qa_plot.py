"""Quality-assessment figures.

The figures are built with matplotlib's object API (`matplotlib.figure.Figure`), never
the pyplot state machine, so they work without a display and in parallel workers; save
them with ``figure.savefig(path)``.
"""

from __future__ import annotations

import astropy.units as u
import numpy as np

__all__ = ["plot_solution_qa", "robust_limits"]


_PLAIN = {"R": "red", "G": "green", "G1": "green", "G2": "green", "B": "blue"}


def _plain(name: str) -> str:
    """A colour sample's name in words: ``R/G2`` -> ``red / (red + green)``; filters of
    the sequential mode keep their names: ``B/G/R/I`` -> ``B / (B + G + R + I)``."""
    parts = name.split("/")
    if len(parts) < 2:
        return name
    words = [_PLAIN.get(p, p) for p in parts] if len(parts) == 2 else parts
    return f"{words[0]} / ({' + '.join(words)})"


def plot_solution_qa(solution, *, figure=None, truth=None):
    """QA figure of a wavelength solution, like the paper's Figs. 4 and 7.

    Four panels sharing the pixel axis:

    1. observed (points) and model (lines) colour fractions of each colour pair along x
       (a Bayer frame: ``red / (red + green)``, ``blue / (blue + green)``), or of each
       filter (sequential-filter mode: one curve per filter, its share of the column);
    2. normalized residuals of those fractions;
    3. the 1-sigma wavelength uncertainty of the solution along x (log scale): the
       statistical one and, for a characterised sensor, the total (with the sensor
       file's error); the title gives ``rv_precision`` and ``rv_accuracy`` (or says the
       systematic error is unknown);
    4. the deviation of the solution from its reference, λ_fit − λ_ref, with the ±1σ
       bands (statistical, and total when known) and the per-column estimates
       (``wavelength_estimate`` − λ_ref) with their errors.

    The columns of a compact source masked by the extraction (the zero order of a
    slitless spectrum: ``quality["masked_sources"]``) are shaded in the top two panels.

    Panels whose data the solution lacks (no samples, no reference model) say so. The
    top panel also has a wavelength axis (the solution's λ at the pixels below).

    Parameters
    ----------
    solution : `~specutils_colorcal.solution.ColorWavelengthSolution`
        The solution to show.
    figure : `matplotlib.figure.Figure`, optional
        An empty figure to draw into; a new 8 x 10 inch figure by default.
    truth : `~astropy.units.Quantity`, optional
        The true wavelength at every pixel (simulations): drawn in the bottom panel as
        truth − reference.

    Returns
    -------
    `matplotlib.figure.Figure`

    Examples
    --------
    >>> import numpy as np
    >>> from astropy.modeling import models
    >>> from specutils_colorcal.solution import ColorWavelengthSolution
    >>> from specutils_colorcal.solution.qa_plot import plot_solution_qa
    >>> sol = ColorWavelengthSolution(models.Polynomial1D(1, c0=4700.0, c1=0.5),
    ...                               np.diag([1e-4, 1e-9]), n_pixels=100,
    ...                               reference_model=models.Polynomial1D(1, c0=4700.0, c1=0.5))
    >>> fig = plot_solution_qa(sol)
    >>> len(fig.axes)
    4
    """
    from .._utils.optional import figure_class

    Figure = figure_class("the QA figure (plot_solution_qa)")
    fig = Figure(figsize=(8, 10), layout="constrained") if figure is None else figure
    ax_frac, ax_res, ax_sig, ax_dev = fig.subplots(4, 1, sharex=True)
    x = np.arange(solution.n_pixels, dtype=float)
    samples = solution.samples
    filters = []
    _mark_masked_sources((ax_frac, ax_res), getattr(solution, "quality", None) or {})

    if samples is None or len(samples) == 0:
        for ax in (ax_frac, ax_res):
            ax.text(0.5, 0.5, "no per-column samples in this solution", ha="center",
                    va="center", transform=ax.transAxes)
    else:
        sx = np.asarray(samples["x"], dtype=float)
        colors = np.asarray(samples["colors"]).astype(str)
        residual = np.asarray(samples["normalized_residual"], dtype=float)
        points = []
        for i, label in enumerate(dict.fromkeys(colors)):
            sel = colors == label
            ax_res.plot(sx[sel], residual[sel], ".", ms=2, color=f"C{i}",
                        label=_plain(label))
            points.append((sx[sel], residual[sel], f"C{i}"))
        _robust_ylim(ax_res, points, keep=np.array([-1.0, 1.0]))
        curves, filters = _fraction_curves(samples)
        points, models = [], []
        for i, (name, (cx, obs, mod)) in enumerate(curves.items()):
            order = np.argsort(cx)
            col = f"C{i}"
            ax_frac.plot(cx, obs, ".", ms=2, color=col, alpha=0.5, label=f"{name} observed")
            ax_frac.plot(cx[order], mod[order], "-", lw=1, color=col, label=f"{name} model")
            points.append((cx, obs, col))
            models.append(mod)
        _robust_ylim(ax_frac, points, keep=np.concatenate(models) if models else None)
        if filters:
            ax_frac.set_title("each filter's share of the column's signal: filter / ("
                              + " + ".join(filters) + ")", fontsize="small")
        ax_frac.legend(fontsize="small", ncols=2)
        ax_res.axhline(0.0, color="k", lw=0.8)
        for level in (-1.0, 1.0):
            ax_res.axhline(level, color="k", lw=0.5, ls=":")
    ax_frac.set_ylabel("filter fraction" if filters else "colour fraction")
    lam_axis = solution.wavelength(x).to_value(u.AA)
    if x.size > 1 and (np.all(np.diff(lam_axis) > 0) or np.all(np.diff(lam_axis) < 0)):
        # linear beyond the ends (np.interp alone would clamp and misplace the ticks)
        span = 1e3 * x.size
        xe = np.concatenate([[x[0] - span], x, [x[-1] + span]])
        le = np.concatenate([[lam_axis[0] - span * (lam_axis[1] - lam_axis[0])], lam_axis,
                             [lam_axis[-1] + span * (lam_axis[-1] - lam_axis[-2])]])
        order = np.argsort(le)
        top = ax_frac.secondary_xaxis(
            "top", functions=(lambda p: np.interp(p, xe, le),
                              lambda w: np.interp(w, le[order], xe[order])))
        top.set_xlabel("wavelength of the solution [Å]")
    ax_res.set_ylabel("normalized residual")

    sigma = solution.wavelength_uncertainty(x).to_value(u.AA)
    known = solution.rv_accuracy is not None
    total = solution.wavelength_uncertainty(x, kind="total").to_value(u.AA) if known else None
    ax_sig.plot(x, sigma, "k-", lw=1, label="statistical")
    if known:
        ax_sig.plot(x, total, "-", color="C1", lw=1, label="total (with the sensor file)")
        ax_sig.legend(fontsize="small")
    if np.any(sigma > 0):
        ax_sig.set_yscale("log")
    ax_sig.set_ylabel("σ(λ) [Å]")
    accuracy = (f"{solution.rv_accuracy.to_value('m/s'):.4g} m/s" if known
                else "unknown (systematic: unknown, uncharacterised sensor)")
    ax_sig.set_title(f"RV precision of the solution: {solution.rv_precision.to_value('m/s'):.4g}"
                     f" m/s; accuracy: {accuracy}", fontsize="small")

    reference = solution.reference_model
    if reference is None:
        ax_dev.text(0.5, 0.5, "no reference model in this solution", ha="center",
                    va="center", transform=ax_dev.transAxes)
    else:
        lam_ref = np.asarray(reference(x), dtype=float)
        dev = solution.wavelength(x).to_value(u.AA) - lam_ref
        if known:
            ax_dev.fill_between(x, dev - total, dev + total, color="C1", alpha=0.25, lw=0,
                                label="fit ±1σ total")
        ax_dev.fill_between(x, dev - sigma, dev + sigma, color="0.7",
                            label="fit ±1σ statistical")
        ax_dev.plot(x, dev, "k-", lw=1, label="fit − reference")
        if samples is not None and len(samples) > 0:
            sx = np.asarray(samples["x"], dtype=float)
            est = u.Quantity(samples["wavelength_estimate"]).to_value(u.AA, u.spectral())
            err = u.Quantity(samples["wavelength_estimate_err"]).to_value(u.AA,
                                                                          u.spectral())
            # Single columns carry little information each: show precision-weighted
            # means over bins of about 1/80 of the dispersion axis instead.
            bx, bdev, berr = _binned_estimates(sx, est - np.asarray(reference(sx), dtype=float),
                                               err, max(solution.n_pixels // 80, 1))
            ax_dev.errorbar(bx, bdev, yerr=berr, fmt="o", ms=2.5, lw=0.8, color="C3",
                            label="column estimates (binned)")
            good = np.isfinite(bdev) & np.isfinite(berr)
            if good.any():
                band = total if known else sigma
                lo = min(np.nanmin(dev - band), np.min(bdev[good] - berr[good]))
                hi = max(np.nanmax(dev + band), np.max(bdev[good] + berr[good]))
                pad = 0.1 * (hi - lo) if hi > lo else 1.0
                ax_dev.set_ylim(lo - pad, hi + pad)
        if truth is not None:
            true_dev = u.Quantity(truth).to_value(u.AA, u.spectral()) - lam_ref
            ax_dev.plot(x, true_dev, "--", color="C2", lw=1.2, label="truth − reference")
        ax_dev.legend(fontsize="small")
        zp = solution.zero_point().to_value("m/s")
        ax_dev.set_title(f"fitted solution minus the reference λ(x) (zero point "
                         f"{zp:.4g} m/s)", fontsize="small")
    ax_dev.set_ylabel("λ − λ_ref [Å]")
    ax_dev.set_xlabel("pixel x")
    ax_dev.set_xlim(-0.5, solution.n_pixels - 0.5)
    return fig


def robust_limits(values, keep=None, *, spread: float = 0.25) -> tuple[float, float]:
    """Axis limits (low, high) showing ``values`` but not their few outliers.

    The limits reach the finite values' 1st and 99th percentiles widened by ``spread``
    times the distance between them (never beyond the values' own extremes), and all
    of ``keep`` (a model curve, reference levels); padded by 5 %. A single wild value
    (a colour fraction of -15 among values near 0.5) lies outside them.

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.solution.qa_plot import robust_limits
    >>> values = np.r_[np.linspace(0.4, 0.6, 200), -15.0]
    >>> lo, hi = robust_limits(values)
    >>> bool(-1 < lo < 0.4 and 0.6 < hi < 1)
    True
    >>> [round(v, 2) for v in robust_limits(np.linspace(0.4, 0.6, 200))]
    [0.39, 0.61]
    """
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    k = np.asarray([] if keep is None else keep, dtype=float).ravel()
    k = k[np.isfinite(k)]
    if v.size == 0 and k.size == 0:
        return -1.0, 1.0
    lo, hi = np.inf, -np.inf
    if v.size:
        q1, q99 = np.percentile(v, [1.0, 99.0])
        width = max(q99 - q1, 1e-12 * max(abs(q1), abs(q99), 1.0))
        lo, hi = max(v.min(), q1 - spread * width), min(v.max(), q99 + spread * width)
    if k.size:
        lo, hi = min(lo, k.min()), max(hi, k.max())
    pad = 0.05 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.05
    return float(lo - pad), float(hi + pad)


def _robust_ylim(ax, points, *, keep=None) -> None:
    """Set ``ax``'s y-limits by `robust_limits` of the points' values; points outside
    are drawn at the edge they pass (triangles pointing out, in their colour)."""
    if not points:
        return
    values = np.concatenate([np.asarray(y, dtype=float) for _, y, _ in points])
    lo, hi = robust_limits(values, keep)
    ax.set_ylim(lo, hi)
    labelled = False
    for x, y, color in points:
        y = np.asarray(y, dtype=float)
        for side, edge, marker in ((y < lo, lo, "v"), (y > hi, hi, "^")):
            if side.any():
                ax.plot(np.asarray(x)[side], np.full(int(side.sum()), edge), marker,
                        ms=5, color=color, clip_on=False, ls="none",
                        label=None if labelled else "outside the axis (at its edge)")
                labelled = True


def _mark_masked_sources(axes, quality):
    """Shade the columns of each compact source masked (``quality["masked_sources"]``)."""
    for k, source in enumerate(quality.get("masked_sources", ())):
        lo = float(source["column"]) - float(source["radius"])
        hi = float(source["column"]) + float(source["radius"])
        for ax in axes:
            ax.axvspan(lo, hi, color="0.8", alpha=0.6, lw=0, zorder=0,
                       label="compact source masked (zero order)"
                       if k == 0 and ax is axes[0] else None)


def _fraction_curves(samples):
    """The top panel's curves: name -> (x, observed, model), and the filter names.

    A column of two samples (a Bayer colour pair) gives one curve, the first sample's
    share (the second is its complement); a column of more samples (filters inserted in
    turn) gives one curve per filter, read from the ``fractions_*`` columns. Tables
    without those (files of earlier releases) give the first sample's share only.
    """
    colors = np.asarray(samples["colors"]).astype(str)
    sx = np.asarray(samples["x"], dtype=float)
    shares = "fractions_observed" in samples.colnames
    if shares:
        obs_all = np.asarray(samples["fractions_observed"], dtype=float)
        mod_all = np.asarray(samples["fractions_model"], dtype=float)
    else:
        obs_all = np.asarray(samples["fraction_observed"], dtype=float)[:, None]
        mod_all = np.asarray(samples["fraction_model"], dtype=float)[:, None]
    parts_of = {}
    filters = []
    for label in dict.fromkeys(colors):
        parts = label.split("/")
        if len(parts) > 2 and shares:
            filters.extend(p for p in parts if p not in filters)
            for k, part in enumerate(parts):
                parts_of.setdefault(part, []).append((colors == label, k))
        else:
            parts_of.setdefault(_plain(label), []).append((colors == label, 0))
    curves = {}
    for name, pieces in parts_of.items():
        curves[name] = tuple(np.concatenate([a[sel] if a.ndim == 1 else a[sel, k]
                                             for sel, k in pieces])
                             for a in (sx, obs_all, mod_all))
    return curves, filters


def _binned_estimates(x, value, err, width):
    """Inverse-variance weighted means of ``value`` in bins of ``width`` along ``x``."""
    ok = np.isfinite(value) & np.isfinite(err) & (err > 0)
    x, value, err = x[ok], value[ok], err[ok]
    if x.size == 0:
        return np.array([]), np.array([]), np.array([])
    index = np.floor((x - x.min()) / width).astype(int)
    w = 1.0 / err**2
    n = index.max() + 1
    sw = np.bincount(index, w, n)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_x = np.bincount(index, w * x, n) / sw
        mean_v = np.bincount(index, w * value, n) / sw
        sigma = 1.0 / np.sqrt(sw)
    keep = sw > 0
    return mean_x[keep], mean_v[keep], sigma[keep]
