"""The ``slow`` marker does something: ``pytest --fast`` leaves those tests out."""

from types import SimpleNamespace

import pytest

from conftest import pytest_collection_modifyitems


class _Item:
    def __init__(self, name, *markers):
        self.name, self.markers = name, markers

    def get_closest_marker(self, name):
        return pytest.mark.slow.mark if name in self.markers else None


def _run(fast):
    deselected = []
    config = SimpleNamespace(
        getoption=lambda name: fast if name == "--fast" else None,
        hook=SimpleNamespace(pytest_deselected=lambda items: deselected.extend(items)))
    items = [_Item("a"), _Item("b", "slow"), _Item("c", "other"), _Item("d", "slow")]
    pytest_collection_modifyitems(config, items)
    return [i.name for i in items], [i.name for i in deselected]


def test_fast_leaves_out_the_slow_tests_and_reports_them_deselected():
    assert _run(True) == (["a", "c"], ["b", "d"])


def test_a_plain_run_keeps_every_test():
    assert _run(False) == (["a", "b", "c", "d"], [])


def test_the_marker_is_registered_and_marks_the_heavy_tests(request):
    assert any(line.startswith("slow:") for line in request.config.getini("markers"))
    from test_docs import PAGES

    slow = {p.values[0] for p in PAGES if not isinstance(p, str)
            and any(m.name == "slow" for m in p.marks)}
    assert slow == {"amateur.rst", "calibrate.rst", "characterize_your_camera.rst", "planner.rst",
                    "rv.rst", "simulate.rst"}
