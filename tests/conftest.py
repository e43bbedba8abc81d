"""Shared, seeded fixtures: sensors, detectors and simulated frames."""

import astropy.units as u
import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

try:  # colour-science switches numpy to legacy printing when imported: import it once
    import colour  # noqa: F401
except ImportError:
    pass
np.set_printoptions(legacy=False)  # ... and keep numpy's own format for the doctests

from specutils_colorcal.detector import Detector  # noqa: E402
from specutils_colorcal.sensor import SensorResponse  # noqa: E402
from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame  # noqa: E402


def pytest_addoption(parser):
    parser.addoption("--fast", action="store_true",
                     help="leave out the tests marked slow (more than 5 s each), for a quick "
                          "local run; a plain run (and CI) runs them all")


def pytest_collection_modifyitems(config, items):
    if not config.getoption("--fast"):
        return
    slow = [item for item in items if item.get_closest_marker("slow")]
    if slow:
        config.hook.pytest_deselected(items=slow)
        items[:] = [item for item in items if not item.get_closest_marker("slow")]


@pytest.fixture(autouse=True)
def _second_order_warned_afresh(monkeypatch):
    """The second-order warning, once per process, is given afresh in every test (each
    test that expects it sees it, whatever ran before)."""
    from specutils_colorcal.calibrate import diagnostics

    monkeypatch.setattr(diagnostics, "_SECOND_ORDER_WARNED", set())


@pytest.fixture(scope="session")
def kai_sensor():
    """The built-in kai11002-like response."""
    return SensorResponse.builtin("kai11002-like")


@pytest.fixture(scope="session")
def kai_detector():
    """The paper's KAI-11002 detector: 60,000 e-, 30 e-, 14 bit."""
    return Detector(well_depth=60000.0, read_noise=30.0, bits=14)


@pytest.fixture(scope="session")
def reference():
    """The paper's reference: 4700 Å at the first pixel, 7000 Å at the last."""
    return [4700.0, 7000.0] * u.AA


@pytest.fixture(scope="session")
def small_truth():
    """A distorted solution over 1000 pixels (seeded)."""
    return distorted_solutions(1, 1000, seed=11)[0]


@pytest.fixture(scope="session")
def small_frame(kai_sensor, kai_detector, small_truth):
    """A 32 x 1000 simulated RGGB frame of a 6000 K lamp (seeded)."""
    return simulate_bayer_frame(kai_sensor, small_truth, kai_detector, n_rows=32, seed=12)


@pytest.fixture
def rng():
    """A fresh seeded generator for each test."""
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def bayer_samples():
    """A factory of `Samples` of one Bayer cell row per channel (R, B, G1, G2) over ``n``
    columns, unit counts: the scaffold of the nuisance terms' Jacobian tests."""
    from specutils_colorcal.fit.samples import Samples

    def make(n):
        x = np.arange(n, dtype=float)
        index = np.array([[0], [3], [1], [2]]) * np.ones((4, n), int)  # R, B, G1, G2 rows
        return Samples(x=x, counts=np.ones((4, n)), read_var=np.ones((4, n)),
                       weight=np.full((4, n), 0.7), color_index=index,
                       group=np.zeros((4, n), int), gain=1.0, colors=("R", "G", "G", "B"),
                       channels=("R", "G1", "G2", "B"))

    return make


@pytest.fixture(scope="session")
def check_jacobians():
    """A function checking a `SampleModel`'s ``dm_nu`` (each nuisance) and ``dm``
    (the wavelength) at ``(lam, nu)`` against central differences: ``dm_nu`` within
    ``rtol`` of each difference's largest value (plus ``floor``; with ``nonzero`` every
    nuisance must move the model), ``dm`` within 1e-3."""

    def check(model, lam, nu, *, rtol, floor=1e-12, nonzero=False, label=None):
        shapes = model.shapes(lam, nu)
        for p in range(model.n_params):
            h = 1e-6
            up, down = nu.copy(), nu.copy()
            up[p] += h
            down[p] -= h
            fd = (model.shapes(lam, up).m - model.shapes(lam, down).m) / (2 * h)
            if nonzero:
                assert np.abs(fd).max() > 0, (label, p)
            scale = np.abs(fd).max() + floor
            assert np.abs(shapes.dm_nu[p] - fd).max() < rtol * scale, (label, p)
        h = 1e-4
        fd_lam = (model.shapes(lam + h, nu).m - model.shapes(lam - h, nu).m) / (2 * h)
        assert np.abs(shapes.dm - fd_lam).max() < 1e-3 * np.abs(fd_lam).max(), label

    return check
