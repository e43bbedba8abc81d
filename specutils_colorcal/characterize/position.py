"""The colour response's shift with the position on the chip, from pairs at several positions.

A characterisation from one arc + continuum pair gives curves that already hold the
position shift of the columns where each wavelength fell, ``R_tab(λ) = R(λ - s(x₁(λ)))``
(`specutils_colorcal.sensor.position`): one pair cannot tell the shift from the curves.
A second pair with the spectrum elsewhere on the chip (grating tilted, camera moved)
sees each λ at other columns. Calibrated with the first pair's table, its solution is
off from its own arc's by

    e_k(x) = λ_fit,k(x) - λ_arc,k(x) = s(x₁(λ_fit,k(x))) - s(x),

linear in the coefficients of the shift's common part (the part degenerate with λ(x),
which no fit of one frame sees). `measure_position_response` solves that for every
pair beyond the first, weighted by the solutions' covariances
propagated;
`sensor_with_position` moves the table to the centre's response,
``R(λ) = R_tab(λ + s(x₁(λ)))``, and attaches the term. The relation is first order
where λ_fit leaves the reference pair's span (the table holds the end's shift there),
so `fit_position_response` iterates: the continua calibrated again with the moved
table and its term, the remaining error solved for the same way and added (three
iterations recover a 0.5 nm edge shift to 0.01 Å on noise-free frames). The differences between the
curves' shifts are left to the ``position`` nuisance of the fit, which measures them
in every frame.
"""

from __future__ import annotations

import astropy.units as u
import numpy as np

from .._utils.validation import as_wavelength_angstrom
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


def measure_position_response(solutions, arcs, *, reference: int = 0, degree: int = 2,
                              centre: float | None = None, half_width: float | None = None,
                              colors=("R", "G", "B"), step: int = 8) -> PositionResponse:
    """The common part of the curves' position shift from pairs at several positions.

    Parameters
    ----------
    solutions : sequence of `~specutils_colorcal.ColorWavelengthSolution`
        The continuum frame of every pair calibrated with the sensor table made from
        pair ``reference`` (and no position term).
    arcs : sequence
        Each pair's arc solution (an `~specutils_colorcal.characterize.ArcSolution`, or
        the wavelength at every column as a Quantity), in the same order.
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

    Returns
    -------
    `~specutils_colorcal.sensor.position.PositionResponse`
        The same coefficients for every colour of ``colors``, with their covariance from
        the solutions' statistical covariances (the arcs' errors, usually far smaller,
        are not included).
    """
    solutions, arcs = list(solutions), list(arcs)
    if len(solutions) != len(arcs) or len(solutions) < 2:
        raise ValueError(f"give two or more pairs (solutions and arcs of the same length), "
                         f"got {len(solutions)} solutions and {len(arcs)} arcs")
    if not 0 <= int(reference) < len(solutions):
        raise ValueError(f"reference must index the pairs (0-{len(solutions) - 1}), got "
                         f"{reference!r}")
    n = solutions[reference].n_pixels
    if any(s.n_pixels != n for s in solutions):
        raise ValueError("all solutions must have the same number of columns")
    half = (n - 1) / 2.0 if half_width is None else float(half_width)
    mid = (n - 1) / 2.0 if centre is None else float(centre)
    x = np.arange(0, n, max(int(step), 1), dtype=float)
    lam_ref = _arc_wavelengths(arcs[reference], n)
    rows, values, blocks = [], [], []
    for k, (sol, arc) in enumerate(zip(solutions, arcs)):
        if k == int(reference):
            continue
        lam_arc = _arc_wavelengths(arc, n)[x.astype(int)]
        lam_fit = sol.wavelength(x).to_value(u.AA)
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
        b = design_matrix(sol.model, x[inside])
        blocks.append(b @ np.asarray(sol.covariance) @ b.T)
    a = np.vstack(rows)
    e = np.concatenate(values)
    cov_e = np.zeros((e.size, e.size))
    start = 0
    for block in blocks:
        cov_e[start:start + block.shape[0], start:start + block.shape[0]] = block
        start += block.shape[0]
    # least squares; the covariance propagated from the solutions' (each of low rank: a
    # few parameters, so no weighting by its inverse)
    project = np.linalg.pinv(a)
    coef = project @ e
    cov = project @ cov_e @ project.T
    n_colors = len(colors)
    return PositionResponse(mid, half, {c: coef for c in colors},
                            covariance=np.kron(np.ones((n_colors, n_colors)), cov))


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
        round's solutions of the continua (calibrated with it).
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
    lams = [_arc_wavelengths(a, n) for a in arcs]

    def calibrate(response):
        out = []
        for ccd, lam in zip(continua, lams):
            cal = ColorFractionCalibrator(response, [lam[0], lam[-1]] * u.AA, fit=fit,
                                          extraction=extraction)
            out.append(cal.fit(ccd))
        return out

    solutions = calibrate(sensor)
    term = measure_position_response(solutions, lams * u.AA, reference=reference,
                                     degree=degree)
    coef, cov = np.array(term.coefficients[term.colors[0]]), term.covariance
    for _ in range(max(int(iterations), 1) - 1):
        moved = sensor_with_position(sensor, term, lams[reference] * u.AA)
        solutions = calibrate(moved)
        step = measure_position_response(solutions, lams * u.AA, reference=reference,
                                         degree=degree)
        coef = coef + np.array(step.coefficients[step.colors[0]])
        term = PositionResponse(term.centre, term.half_width,
                                {c: coef for c in term.colors}, covariance=cov)
    moved = sensor_with_position(sensor, term, lams[reference] * u.AA)
    return moved, calibrate(moved)
