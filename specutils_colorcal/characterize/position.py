"""The colour response's shift with the position on the chip, from pairs at several positions.

A characterisation from one arc + continuum pair gives curves that already hold the
position shift of the columns where each wavelength fell, ``R_tab(λ) = R(λ - s(x₁(λ)))``
(`specutils_colorcal.sensor.position`): one pair cannot tell the shift from the curves.
A second pair with the spectrum elsewhere on the chip (grating tilted, camera moved)
sees each λ at other columns. Calibrated with the first pair's table, its solution is
off from its own arc's by

    e_k(x) = λ_fit,k(x) - λ_arc,k(x) = s(x₁(λ_fit,k(x))) - s(x),

linear in the coefficients of the shift's common part (the part degenerate with λ(x),
which no fit of one frame sees). `measure_position_response` solves that by least
squares for every pair beyond the first, with the covariance propagated from the
solutions' statistical covariances, the arc solutions' and the table's error modes
(shared by the pairs). `sensor_with_position` moves the table to the centre's response,
``R(λ) = R_tab(λ + s(x₁(λ)))``, and attaches the term. Each continuum is calibrated on
the columns whose wavelengths the table covers (a pair moved along the chip puts some
outside it); the term's centre follows the window's first column. The relation is first
order, so `fit_position_response` iterates: the continua calibrated again with the moved
table and its term, the remaining error solved for the same way and added (a 0.5 nm edge
shift comes back to 0.01 Å from noise-free pairs). The differences between the curves'
shifts are left to the ``position`` nuisance of the fit, which measures them in every
frame (`specutils_colorcal.characterize.pairs` says why one pair measures nothing).
"""

from __future__ import annotations

import dataclasses

import astropy.units as u
import numpy as np

from .._utils.validation import as_wavelength_angstrom
from .._utils.warn import collect_warnings
from ..fit.models import design_matrix
from ..sensor.position import PositionResponse

__all__ = ["measure_position_response", "sensor_with_position", "fit_position_response"]


def _arc_wavelengths(arc, n: int) -> np.ndarray:
    if isinstance(arc, u.Quantity):
        lam = as_wavelength_angstrom(arc, "arc wavelength")
        if lam.shape != (n,):
            raise ValueError(f"an arc's wavelengths must give one value per column ({n}), "
                             f"got shape {lam.shape}")
        return lam
    model = getattr(arc, "model", None)
    if model is None:
        raise TypeError(f"arcs must be wavelength Quantities per column or arc solutions "
                        f"(with a model), got {type(arc).__name__}")
    return np.asarray(model(np.arange(n, dtype=float)), dtype=float)


def _pixel_of(lam_ref, lam) -> np.ndarray:
    """Column of the reference pair where each wavelength fell (clipped to its ends)."""
    x = np.arange(lam_ref.size, dtype=float)
    order = np.argsort(lam_ref)
    return np.interp(lam, lam_ref[order], x[order])


def _n_columns(arc) -> int:
    """Columns of the chip an arc (Quantity per column, or arc solution) covers."""
    if isinstance(arc, u.Quantity):
        return int(arc.size)
    n = getattr(arc, "n_pixels", None)
    if n is None:
        raise TypeError(f"arcs must be wavelength Quantities per column or arc solutions "
                        f"(with a model), got {type(arc).__name__}")
    return int(n)


def _arc_covariance(arc, x) -> np.ndarray | None:
    """The covariance (Å²) of an arc solution's λ at the columns ``x`` (None for a
    wavelength Quantity: taken as exact)."""
    cov = getattr(arc, "covariance", None)
    if isinstance(arc, u.Quantity) or cov is None:
        return None
    a = np.vander(np.asarray(x, float) - float(arc.ref_pixel), int(arc.degree) + 1,
                  increasing=True)
    return a @ np.asarray(cov, dtype=float) @ a.T


def _table_modes(solution, design) -> tuple[np.ndarray, np.ndarray]:
    """(λ change per unit of each error mode of the sensor table at the design's columns,
    the modes' identities): the table's own modes and its wavelength scale, not a
    position term's."""
    sens = getattr(solution, "sensor_sensitivity", None)
    if sens is None:
        return np.zeros((design.shape[0], 0)), np.zeros(0, dtype=int)
    keep = np.asarray(sens.modes) >= -1
    return design @ np.asarray(sens.matrix)[:, keep], np.asarray(sens.modes)[keep]


def _shared_covariance(shared) -> np.ndarray:
    """The covariance of the pairs' errors through the one table they were calibrated
    with: a mode moves every pair's solution at once (correlated between pairs)."""
    ids = sorted({int(i) for _, modes in shared for i in modes})
    n = sum(j.shape[0] for j, _ in shared)
    jac = np.zeros((n, len(ids)))
    start = 0
    for j, modes in shared:
        for col, mode in zip(j.T, modes):
            jac[start:start + j.shape[0], ids.index(int(mode))] += col
        start += j.shape[0]
    return jac @ jac.T


def measure_position_response(solutions, arcs, *, reference: int = 0, degree: int = 2,
                              centre: float | None = None, half_width: float | None = None,
                              colors=("R", "G", "B"), step: int = 8,
                              offsets=None) -> PositionResponse:
    """The common part of the curves' position shift from pairs at several positions.

    Parameters
    ----------
    solutions : sequence of `~specutils_colorcal.ColorWavelengthSolution`
        The continuum frame of every pair calibrated with the sensor table made from
        pair ``reference`` (and no position term).
    arcs : sequence
        Each pair's arc solution (an `~specutils_colorcal.characterize.ArcSolution`, or
        the wavelength at every column as a Quantity), in the same order, over the
        whole chip.
    reference : int
        The pair the sensor table was characterised from.
    degree : int
        Highest power of the normalised position ``u``.
    centre, half_width : float, optional
        The optical centre and the half width (pixels); default the chip's middle and
        half its columns.
    colors : sequence of str
        Sensor columns given the (common) term.
    step : int
        Use every ``step``-th column (the solutions are smooth).
    offsets : sequence of int, optional
        The chip's column of each solution's first column, when a continuum was
        calibrated on a window of the chip (default 0: the whole chip).

    Returns
    -------
    `~specutils_colorcal.sensor.position.PositionResponse`
        The same coefficients for every colour of ``colors``, with their covariance from
        the solutions' statistical covariances, the arc solutions' (an arc given as a
        Quantity is taken as exact) and the sensor table's error modes (the solutions'
        `~specutils_colorcal.ColorWavelengthSolution.sensor_sensitivity`: one table,
        so correlated between the pairs).
    """
    solutions, arcs = list(solutions), list(arcs)
    if len(solutions) != len(arcs) or len(solutions) < 2:
        raise ValueError(f"give two or more pairs (solutions and arcs of the same length), "
                         f"got {len(solutions)} solutions and {len(arcs)} arcs")
    if not 0 <= int(reference) < len(solutions):
        raise ValueError(f"reference must index the pairs (0-{len(solutions) - 1}), got "
                         f"{reference!r}")
    offsets = [0] * len(solutions) if offsets is None else [int(v) for v in offsets]
    if len(offsets) != len(solutions):
        raise ValueError(f"give one offset per solution ({len(solutions)}), got "
                         f"{len(offsets)}")
    n = _n_columns(arcs[reference])
    if any(_n_columns(a) != n for a in arcs):
        raise ValueError("all arcs must have the same number of columns (one chip)")
    if any(o < 0 or o + s.n_pixels > n for o, s in zip(offsets, solutions)):
        raise ValueError(f"every solution (with its offset) must lie on the chip's {n} "
                         "columns")
    half = (n - 1) / 2.0 if half_width is None else float(half_width)
    mid = (n - 1) / 2.0 if centre is None else float(centre)
    grid = np.arange(0, n, max(int(step), 1), dtype=float)
    lam_ref = _arc_wavelengths(arcs[reference], n)
    rows, values, blocks, shared = [], [], [], []
    for k, (sol, arc, off) in enumerate(zip(solutions, arcs, offsets)):
        if k == int(reference):
            continue
        x = grid[(grid >= off) & (grid <= off + sol.n_pixels - 1)]
        lam_arc = _arc_wavelengths(arc, n)[x.astype(int)]
        lam_fit = sol.wavelength(x - off).to_value(u.AA)
        e = lam_fit - lam_arc
        u_here = (x - mid) / half
        # λ_fit - s(x₁(λ_fit)) = λ_arc - s(x): the table's own shift at the fitted λ
        u_ref = (_pixel_of(lam_ref, lam_fit) - mid) / half
        inside = (lam_fit > lam_ref.min()) & (lam_fit < lam_ref.max())  # seen by both
        if np.count_nonzero(inside) < degree + 2:
            raise ValueError(f"pair {k} shares too few wavelengths with the reference pair "
                             f"{reference}: the spectra must overlap on the chip")
        rows.append(np.stack([u_ref ** j - u_here ** j
                              for j in range(1, degree + 1)], 1)[inside])
        values.append(e[inside])
        b = design_matrix(sol.model, x[inside] - off)
        block = b @ np.asarray(sol.covariance) @ b.T
        arc_block = _arc_covariance(arc, x[inside])
        blocks.append(block if arc_block is None else block + arc_block)
        shared.append(_table_modes(sol, b))
    a = np.vstack(rows)
    e = np.concatenate(values)
    cov_e = np.zeros((e.size, e.size))
    start = 0
    for block in blocks:
        cov_e[start:start + block.shape[0], start:start + block.shape[0]] = block
        start += block.shape[0]
    cov_e += _shared_covariance(shared)
    # least squares; the covariance propagated from the solutions' (each of low rank: a
    # few parameters, so no weighting by its inverse)
    project = np.linalg.pinv(a)
    coef = project @ e
    cov = project @ cov_e @ project.T
    cov = 0.5 * (cov + cov.T)
    n_colors = len(colors)
    return PositionResponse(mid, half, {c: coef for c in colors},
                            covariance=np.kron(np.ones((n_colors, n_colors)), cov))


#: Wavelengths (Å) kept from each end of the sensor table by a pair's window: room for
#: the fit's steps and the position term's shift of the curves.
WINDOW_MARGIN = 25.0


def _table_window(lam, table, *, what: str) -> tuple[int, int]:
    """The columns ``[x0, x1)`` of a pair whose wavelengths the table covers, less
    `WINDOW_MARGIN` at each end (``x0`` even: the window keeps the CFA pattern)."""
    inside = np.flatnonzero((lam >= table[0] + WINDOW_MARGIN)
                            & (lam <= table[1] - WINDOW_MARGIN))
    if inside.size < max(64, lam.size // 4):
        raise ValueError(f"{what} puts {lam.min():.1f}-{lam.max():.1f} Angstrom on the chip, "
                         f"the sensor table covers {table[0]:.1f}-{table[1]:.1f} Angstrom: "
                         "too little overlap; move the spectrum less between the pairs")
    x0 = int(inside[0]) + int(inside[0]) % 2
    return x0, int(inside[-1]) + 1


def sensor_with_position(sensor, position: PositionResponse, reference_arc):
    """The sensor table moved to the centre's response, with ``position`` attached.

    A table characterised from one pair holds ``R(λ - s(x₁(λ)))``; the response the
    position term describes is ``R(λ) = R_tab(λ + s(x₁(λ)))``, ``x₁`` the column where
    the reference pair's arc put λ (wavelengths beyond its columns take the end's
    shift).

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse`
        The table from the reference pair.
    position : `~specutils_colorcal.sensor.position.PositionResponse`
    reference_arc : Quantity or arc solution
        The reference pair's wavelength at every column (or its arc solution), with as
        many columns as the term's chip.
    """
    n = (reference_arc.size if isinstance(reference_arc, u.Quantity)
         else int(getattr(reference_arc, "n_pixels", round(2 * position.half_width) + 1)))
    lam_ref = _arc_wavelengths(reference_arc, n)
    grid = sensor.wavelength.to_value(u.AA)
    x1 = _pixel_of(lam_ref, grid)
    qe, unc = {}, {}
    for color in sensor.colors:
        moved = grid + position.shift_angstrom(x1, color)
        values = sensor.evaluate_angstrom(moved, [color])[0][0]
        qe[color] = np.where(np.isfinite(values), values, sensor.qe_table(color))
        err = sensor.qe_uncertainty(color)
        if err is not None:
            unc[color] = np.interp(moved, grid, err)
    from ..sensor.response import SensorResponse

    base = SensorResponse(sensor.wavelength, qe, name=sensor.name, uncertainty=unc or None,
                          meta=sensor.meta)
    return base.with_position(position)


def fit_position_response(sensor, continua, arcs, *, reference: int = 0,
                          iterations: int = 3, degree: int = 2, fit=None,
                          extraction=None):
    """The sensor with its position term, from arc + continuum pairs at several positions.

    Parameters
    ----------
    sensor : `~specutils_colorcal.SensorResponse`
        The table characterised from pair ``reference`` (no position term).
    continua : sequence of `~astropy.nddata.CCDData`
        The continuum frame of every pair.
    arcs : sequence
        Each pair's wavelength at every column (Quantity) or arc solution.
    reference : int
        The pair the table comes from.
    iterations : int
        Calibrate-and-solve rounds (the first is `measure_position_response` alone).
    degree : int
        Highest power of the normalised position.
    fit, extraction : optional
        `~specutils_colorcal.fit.FitOptions` and
        `~specutils_colorcal.extract.ExtractionOptions` of the calibrations.

    Returns
    -------
    (`~specutils_colorcal.SensorResponse`, list of `~specutils_colorcal.ColorWavelengthSolution`)
        The table moved to the centre's response with the term attached, and the last
        round's solutions of the continua (calibrated with it). Each continuum is
        calibrated on the columns whose wavelengths the table covers (less
        `WINDOW_MARGIN`; a window's pixel 0 is its first column, even); the
        calibrations' warnings are not issued but kept in each solution's
        ``quality["warnings"]``.
    """
    from ..calibrate.calibrator import ColorFractionCalibrator

    continua, arcs = list(continua), list(arcs)
    if sensor.position is not None:
        raise ValueError(f"{sensor.label} already has a position term; give the table "
                         "characterised from the reference pair alone")
    if len(continua) != len(arcs):
        raise ValueError(f"give one arc per continuum ({len(continua)} continua, "
                         f"{len(arcs)} arcs)")
    n = continua[0].shape[1]
    if any(np.shape(c)[1] != n for c in continua):
        raise ValueError("all continua must have the same number of columns (one chip)")
    lams = [_arc_wavelengths(a, n) for a in arcs]
    table = sensor.wavelength_range.to_value(u.AA)
    windows = [_table_window(lam, table, what=f"pair {k}") for k, lam in enumerate(lams)]
    offsets = [x0 for x0, _ in windows]

    def calibrate(response):
        out = []
        for ccd, lam, (x0, x1) in zip(continua, lams, windows):
            # a window's columns count from its first: the term's centre moves with it
            here = response if response.position is None or x0 == 0 else \
                response.with_position(dataclasses.replace(
                    response.position, centre=response.position.centre - x0))
            cal = ColorFractionCalibrator(here, [lam[x0], lam[x1 - 1]] * u.AA, fit=fit,
                                          extraction=extraction)
            with collect_warnings():  # a step of the measurement: kept in the quality
                out.append(cal.fit(ccd if (x0, x1) == (0, n) else ccd[:, x0:x1]))
        return out

    def measure(solutions):
        return measure_position_response(solutions, arcs, reference=reference,
                                         degree=degree, offsets=offsets)

    solutions = calibrate(sensor)
    term = measure(solutions)
    coef, cov = np.array(term.coefficients[term.colors[0]]), term.covariance
    for _ in range(max(int(iterations), 1) - 1):
        moved = sensor_with_position(sensor, term, lams[reference] * u.AA)
        solutions = calibrate(moved)
        step = measure(solutions)
        coef = coef + np.array(step.coefficients[step.colors[0]])
        term = PositionResponse(term.centre, term.half_width,
                                {c: coef for c in term.colors}, covariance=cov)
    moved = sensor_with_position(sensor, term, lams[reference] * u.AA)
    return moved, calibrate(moved)
