"""Paper figures (PNG analogues of Figs. 3, 4, 6, 7, 8) and the Fig. 8 improvement law."""

import numpy as np
import pytest
from matplotlib.figure import Figure

from specutils_colorcal.exceptions import OutputExistsError
from specutils_colorcal.paper.montecarlo import run_paper_monte_carlo
from specutils_colorcal.paper.figures import (
    FIG8_SENSORS,
    figure_color_fractions,
    figure_signal_sweep,
    rv_improvement_factor,
    write_paper_figures,
)

_PNG = b"\x89PNG\r\n\x1a\n"
_NAMES = ["fig3_color_fractions.png", "fig4_observation.png", "fig6_distortions.png",
          "fig7_wavelength_errors.png", "fig8_signal_sweep.png"]


@pytest.fixture(scope="module")
def small_result(kai_sensor):
    return run_paper_monte_carlo(kai_sensor, runs=5, seed=2)


def test_rv_improvement_factor_is_the_papers(kai_sensor):
    factor = rv_improvement_factor(kai_sensor)
    assert 21.5 * 0.9 <= factor <= 21.5 * 1.1
    # Eq. 14 scales as 1/sqrt(signal): sqrt(350000/60000 * 4 * 20).
    assert factor == pytest.approx(np.sqrt(350000 / 60000 * 80), rel=1e-9)
    assert rv_improvement_factor(kai_sensor, exposures=1, pixels_per_colour=1) == \
        pytest.approx(np.sqrt(350000 / 60000), rel=1e-9)


def test_write_paper_figures(tmp_path, kai_sensor, kai_detector, small_result):
    written = write_paper_figures(tmp_path, kai_sensor, small_result, kai_detector)
    assert [p.name for p in written] == _NAMES
    for path in written:
        data = path.read_bytes()
        assert data.startswith(_PNG) and len(data) > 5000
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(_NAMES)   # no temporaries
    before = {p.name: p.stat().st_mtime_ns for p in written}
    with pytest.raises(OutputExistsError, match="overwrite"):
        write_paper_figures(tmp_path, kai_sensor, small_result, kai_detector)
    assert {p.name: p.stat().st_mtime_ns for p in written} == before
    again = write_paper_figures(tmp_path, kai_sensor, small_result, kai_detector,
                                overwrite=True)
    assert all(p.read_bytes().startswith(_PNG) for p in again)
    # One existing output is refused before anything is written.
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    (fresh / _NAMES[-1]).write_bytes(b"mine")
    with pytest.raises(OutputExistsError, match=_NAMES[-1]):
        write_paper_figures(fresh, kai_sensor, small_result, kai_detector)
    assert [p.name for p in fresh.iterdir()] == [_NAMES[-1]]
    assert (fresh / _NAMES[-1]).read_bytes() == b"mine"
    with pytest.raises(FileNotFoundError, match="does not exist"):
        write_paper_figures(tmp_path / "missing", kai_sensor, small_result)


def test_figure_contents(kai_sensor):
    fig = figure_color_fractions(kai_sensor)
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    assert [line.get_label() for line in ax.get_lines()] == list(kai_sensor.colors)
    total = np.sum([line.get_ydata() for line in ax.get_lines()], axis=0)
    np.testing.assert_allclose(total, 1.0, atol=1e-12)
    sweep = figure_signal_sweep(kai_sensor)
    ax = sweep.axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    labels = [line.get_label() for line in ax.get_lines()]
    for name in FIG8_SENSORS:
        assert name in labels
        assert f"{name}, 4 exp. x 20 px" in labels


def test_write_paper_figures_reports_each_figure(tmp_path, kai_sensor, kai_detector,
                                                 small_result, monkeypatch):
    """progress(done) once per figure, each after that figure is drawn, before any file
    is written (a figure that fails leaves no partial set)."""
    import specutils_colorcal.paper.figures as figures

    steps = []

    def record(done):
        steps.append((done, sorted(p.name for p in tmp_path.iterdir())))

    write_paper_figures(tmp_path, kai_sensor, small_result, kai_detector, progress=record)
    assert steps == [(k, []) for k in range(1, len(_NAMES) + 1)]
    assert list(figures.FIGURE_NAMES) == _NAMES

    def broken(sensor, **kwargs):
        raise RuntimeError("fig8 failed")

    monkeypatch.setattr(figures, "figure_signal_sweep", broken)
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    with pytest.raises(RuntimeError, match="fig8 failed"):
        write_paper_figures(fresh, kai_sensor, small_result, kai_detector)
    assert list(fresh.iterdir()) == []
