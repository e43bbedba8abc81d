"""matplotlib is the ``plot`` extra: without it the figures say what to install, the
command line refuses ``--plot`` before any work and ``colorcal demo`` still calibrates."""

import ast
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from astropy.modeling import models
from astropy.table import Table

from specutils_colorcal.cli import main
from specutils_colorcal.frames.io import write_bayer_frame
from specutils_colorcal.solution import ColorWavelengthSolution

PACKAGE = Path(__file__).resolve().parents[1] / "specutils_colorcal"
ADVICE = r'pip install "specutils-colorcal\[plot\]"'


@pytest.fixture
def no_matplotlib(monkeypatch):
    """Imports of matplotlib fail, as in an installation without the extra."""
    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    with pytest.raises(ImportError):
        import matplotlib.figure  # noqa: F401


def _solution():
    return ColorWavelengthSolution(models.Polynomial1D(1, c0=4700.0, c1=2.3),
                                   np.diag([1e-4, 1e-9]), n_pixels=1000)


def _drift_table():
    return Table({"file": ["a", "b"], "status": ["ok", "ok"],
                  "date_obs": ["2026-01-01T00:00:00", "2026-01-01T01:00:00"],
                  "zero_point": [0.0, 5.0], "rv_precision": [1.0, 1.0]})


def _figures():
    from specutils_colorcal import SensorResponse
    from specutils_colorcal.batch import plot_drift
    from specutils_colorcal.paper.figures import figure_color_fractions
    from specutils_colorcal.planner.figures import figure_sensor
    from specutils_colorcal.solution.qa_plot import plot_solution_qa

    sensor = SensorResponse.builtin("kai11002-like")
    return {"the QA figure": lambda: _solution().plot(),
            "plot_solution_qa": lambda: plot_solution_qa(_solution()),
            "the planner's figures": lambda: figure_sensor(sensor),
            "the paper's figures": lambda: figure_color_fractions(sensor),
            "plot_drift": lambda: plot_drift(_drift_table())}


@pytest.mark.parametrize("name", sorted(_figures()))
def test_figures_name_the_extra_without_matplotlib(name, no_matplotlib):
    with pytest.raises(ImportError, match=f"needs matplotlib, which is not installed; "
                                          f"install it with: {ADVICE}"):
        _figures()[name]()


@pytest.mark.parametrize("name", sorted(_figures()))
def test_figures_are_drawn_with_matplotlib(name):
    from matplotlib.figure import Figure

    assert isinstance(_figures()[name](), Figure)


def _matplotlib_imports(path: Path):
    """Lines importing matplotlib outside ``if TYPE_CHECKING:`` blocks."""
    tree = ast.parse(path.read_text())
    hidden = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", "") == "TYPE_CHECKING":
            hidden |= {id(n) for n in ast.walk(node)}
    for node in ast.walk(tree):
        if id(node) in hidden:
            continue
        names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                 else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
        if any(n.split(".")[0] == "matplotlib" for n in names):
            yield node.lineno


def test_only_the_optional_helper_imports_matplotlib():
    found = {str(p.relative_to(PACKAGE)): list(_matplotlib_imports(p))
             for p in PACKAGE.rglob("*.py")}
    assert {k for k, v in found.items() if v} == {"_utils/optional.py"}


# ---------------------------------------------------------------------- command line
def test_plot_option_is_refused_before_any_work(no_matplotlib, tmp_path, small_frame,
                                                capsys):
    frame = write_bayer_frame(small_frame.ccd, tmp_path / "frame.fits")
    listing = sorted(p.name for p in tmp_path.iterdir())
    status = main(["calibrate", str(frame), "--sensor", "kai11002-like", "--reference",
                   "4700,7000", "--output", str(tmp_path / "s.asdf"), "--plot",
                   str(tmp_path / "qa.png")])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1
    assert "--plot" in err and "figures need matplotlib" in err
    assert 'pip install "specutils-colorcal[plot]"' in err and "leave out --plot" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == listing  # no solution either


def test_simulate_plots_is_refused_without_matplotlib(no_matplotlib, tmp_path, capsys):
    status = main(["simulate", "--runs", "5", "--plots", str(tmp_path / "figs")])
    err = capsys.readouterr().err
    assert status == 2 and "--plots" in err and "[plot]" in err
    assert not (tmp_path / "figs").exists()


def test_demo_without_matplotlib_calibrates_and_says_the_figure_is_missing(
        no_matplotlib, tmp_path, capsys):
    out_dir = tmp_path / "d"
    status = main(["demo", "--output-dir", str(out_dir), "--json"])
    out, err = capsys.readouterr()
    assert status == 0, err
    summary = json.loads(out)
    assert summary["plot"] is None
    assert sorted(p.name for p in out_dir.iterdir()) == ["frame.fits", "solution.asdf"]
    assert ColorWavelengthSolution.read(summary["output"]).n_pixels == 4008
    assert abs(summary["zero_point_error_m_s"]) < 5 * summary["rv_precision_m_s"]
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("colorcal: warning: the QA figure")
    assert "qa.png is not drawn" in lines[0] and 'specutils-colorcal[plot]"' in lines[0]

    status = main(["demo", "--output-dir", str(out_dir), "--overwrite"])
    out, err = capsys.readouterr()
    assert status == 0 and f"wrote {out_dir / 'solution.asdf'}\n" in out
    assert "qa.png" not in out and "matplotlib" in err


def test_packaging_declares_the_extra_and_the_bounds():
    import tomllib

    pyproject = tomllib.loads((PACKAGE.parent / "pyproject.toml").read_text())
    project = pyproject["project"]
    assert not any(d.startswith("matplotlib") for d in project["dependencies"])
    extras = project["optional-dependencies"]
    assert any(d.startswith("matplotlib") for d in extras["plot"])
    assert "plot" in extras["all"][0] and any(d.startswith("matplotlib")
                                              for d in extras["test"])
    assert "asdf>=3.0,<7" in project["dependencies"]
    assert "license-files" in project  # PEP 639, which setuptools reads from 77 on
    assert "setuptools>=77" in pyproject["build-system"]["requires"]
