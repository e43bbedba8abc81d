"""A sensor file's long-range errors as explicit smooth modes (meta ``err_smooth_modes``):
read and checked, written back, used by `error_modes`, and written by a refined prior."""

import astropy.units as u
import numpy as np
import pytest

from specutils_colorcal import SensorResponse
from specutils_colorcal.exceptions import SensorFileError
from specutils_colorcal.sensor.smooth_modes import project_smooth
from specutils_colorcal.sensor.uncertainty import error_fingerprint, error_modes

GRID = np.arange(4000.0, 7000.1, 10.0)


def _sensor(meta=None, sigma=0.01):
    qe = {"R": np.linspace(0.1, 0.6, GRID.size), "G": np.full(GRID.size, 0.4),
          "B": np.linspace(0.6, 0.1, GRID.size)}
    return SensorResponse(GRID * u.AA, qe, uncertainty={c: sigma * v for c, v in qe.items()},
                          meta={"err_correlation_length": "20 Angstrom", **(meta or {})})


def _common_offset(size=0.008):
    """One mode: every colour's QE off by the same relative ``size`` on R only."""
    return {"basis": "legendre", "range": ["400 nm", "700 nm"], "degree": 2,
            "colors": ["R", "G", "B"], "coefficients": [[size, 0, 0] + [0] * 6]}


def test_modes_read_write_and_fingerprint(tmp_path):
    s = _sensor({"err_smooth_modes": _common_offset()})
    assert s.smooth_modes.n_modes == 1
    assert s.smooth_modes.relative(np.array([5000.0]), "R")[0, 0] == pytest.approx(0.008)
    s.write(tmp_path / "s.ecsv")
    back = SensorResponse.read(tmp_path / "s.ecsv")
    assert np.array_equal(back.smooth_modes.coefficients, s.smooth_modes.coefficients)
    assert error_fingerprint(back) == error_fingerprint(s)
    # the modes are part of the error: another size, another fingerprint; none, the old one
    assert error_fingerprint(_sensor({"err_smooth_modes": _common_offset(0.004)})) \
        != error_fingerprint(s)
    assert error_fingerprint(_sensor()) != error_fingerprint(s)
    # a selection of the colours keeps the modes of those it keeps
    assert s.select(["R", "G"]).smooth_modes.n_modes == 1


@pytest.mark.parametrize("field, value, message", [
    ("basis", "chebyshev", "basis: legendre"),
    ("degree", 2.5, r"'degree'\] = 2.5"),
    ("degree", 99, "0..60"),
    ("colors", ["X"], "'colors'"),
    ("colors", ["R", "R", "G"], "'colors'"),
    ("coefficients", [[0.01, 0, 0]], "rows of 9 finite numbers"),
    ("coefficients", [[np.nan] * 9], "rows of 9 finite numbers"),
    ("range", ["700 nm", "400 nm"], "two increasing"),
    ("range", [400, 700], "with a unit"),
])
def test_malformed_modes_are_refused_naming_the_field(field, value, message):
    meta = _common_offset()
    meta[field] = value
    with pytest.raises(SensorFileError, match=message):
        _sensor({"err_smooth_modes": meta})


def test_error_modes_rebuild_the_variance_and_the_long_range_part():
    """With a smooth mode, the local modes carry only the rest of each point's variance
    (the total unchanged), and a mean over the whole range keeps the smooth part that
    20 Å local modes alone average down."""
    with_modes = _sensor({"err_smooth_modes": _common_offset()})
    without = _sensor()
    for s in (with_modes, without):
        grid, modes, ids = error_modes(s, ("R", "G", "B"), 4000.0, 7000.0)
        var = np.sum(modes**2, axis=0)
        expect = np.array([s.qe_uncertainty(c) for c in "RGB"])
        keep = (s.wavelength.value >= grid[0]) & (s.wavelength.value <= grid[-1])
        np.testing.assert_allclose(var, expect[:, keep] ** 2, rtol=1e-6)
        assert len(set(ids.tolist())) == ids.size
        mean_r = modes[:, 0, :] @ (np.ones(grid.size) / grid.size)
        rel = np.sqrt(np.sum(mean_r**2)) / np.mean(s.qe_table("R"))
        if s is with_modes:
            assert ids.max() == 3 * GRID.size  # the smooth mode's identity, after the local
            assert rel == pytest.approx(0.008 * np.mean(s.qe_table("R"))
                                        / np.mean(s.qe_table("R")), rel=0.15)
        else:
            assert rel < 0.004  # averaged down over ~150 correlation lengths


def test_project_smooth_keeps_a_long_range_error_and_drops_a_local_one():
    grid = GRID
    n = grid.size
    # parameters: one offset common to the range, then one independent error per point
    rows = np.zeros((1, n, 1 + n))
    rows[0, :, 0] = 1.0
    rows[0, :, 1:] = np.eye(n)
    cov = np.diag([0.01**2] + [0.02**2] * n)
    sigma = np.sqrt(np.full((1, n), 0.01**2 + 0.02**2))
    m = project_smooth(rows, cov, grid, sigma, ["G"], 6)
    mean = m.relative(grid, "G").mean(axis=1)
    # the mean's variance: the offset's 1e-4 plus the local errors' averaged down
    assert np.sum(mean**2) == pytest.approx(1e-4 + 4e-4 / n, rel=0.05)


def test_sensors_show_summarises_the_modes(tmp_path, capsys):
    from specutils_colorcal.cli import main

    path = tmp_path / "mine.ecsv"
    _sensor({"err_smooth_modes": _common_offset()}).write(path)
    assert main(["sensors", "show", str(path)]) == 0
    out = capsys.readouterr().out
    assert "err_smooth_modes: 1 smooth error modes (Legendre degree 2, 4000-7000" in out
    assert "coefficients" not in out
