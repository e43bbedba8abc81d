"""Tests of the wavelength-calibrator registry (entry points + specreduce's arc lines)."""

import sys
from importlib import metadata

import pytest

from specutils_colorcal import registry
from specutils_colorcal.exceptions import ColorCalWarning
from specutils_colorcal.registry import (ENTRY_POINT_GROUP, available_calibrators,
                                         get_calibrator)


def _ep(name, value):
    return metadata.EntryPoint(name=name, value=value, group=ENTRY_POINT_GROUP)


@pytest.fixture
def fake_plugins(monkeypatch):
    """Replace the installed entry points of the group by the given ones."""
    def install(*entry_points):
        monkeypatch.setattr(registry, "_entry_points", lambda: list(entry_points))
    return install


def test_arc_lines_is_always_offered(fake_plugins):
    from specreduce.wavecal1d import WavelengthCalibration1D

    fake_plugins()
    assert available_calibrators() == {
        "arc-lines": "specreduce.wavecal1d:WavelengthCalibration1D"}
    assert get_calibrator("arc-lines") is WavelengthCalibration1D


def test_installed_entry_point_lists_color_fraction():
    names = [ep.name for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)]
    assert "color-fraction" in names
    found = available_calibrators()
    assert found["color-fraction"] == "specutils_colorcal:ColorFractionCalibrator"
    assert "arc-lines" in found
    assert list(found) == sorted(found)


def test_color_fraction_loads():
    from specutils_colorcal.calibrate.calibrator import ColorFractionCalibrator

    assert get_calibrator("color-fraction") is ColorFractionCalibrator
    assert "color-fraction" in available_calibrators(load=True)


def test_unknown_name_lists_the_available_ones(fake_plugins):
    fake_plugins(_ep("demo", "collections:OrderedDict"))
    with pytest.raises(ValueError, match="no wavelength calibrator named 'nope'; "
                                         "available: arc-lines, demo"):
        get_calibrator("nope")
    with pytest.raises(TypeError, match="string"):
        get_calibrator(3)


def test_plugins_load_lazily_and_on_request(fake_plugins):
    import collections

    sys.modules.pop("specutils_colorcal_no_such_module", None)
    fake_plugins(_ep("demo", "collections:OrderedDict"),
                 _ep("broken", "specutils_colorcal_no_such_module:Calibrator"))
    # listing reads metadata only: the broken plugin is listed, nothing is imported
    listed = available_calibrators()
    assert listed == {"arc-lines": "specreduce.wavecal1d:WavelengthCalibration1D",
                      "broken": "specutils_colorcal_no_such_module:Calibrator",
                      "demo": "collections:OrderedDict"}
    assert "specutils_colorcal_no_such_module" not in sys.modules
    assert get_calibrator("demo") is collections.OrderedDict


def test_broken_plugin_is_a_warning_not_a_crash(fake_plugins):
    fake_plugins(_ep("broken", "specutils_colorcal_no_such_module:Calibrator"),
                 _ep("demo", "collections:OrderedDict"))
    with pytest.warns(ColorCalWarning, match="'broken'.*fails to load.*ModuleNotFoundError"):
        loaded = available_calibrators(load=True)
    assert set(loaded) == {"arc-lines", "demo"}
    # the other calibrators are unaffected, and asking for the broken one says why
    assert get_calibrator("demo").__name__ == "OrderedDict"
    with pytest.raises(ValueError, match=r"'broken'.*cannot be loaded.*No module named.*"
                                         r"arc-lines, demo"):
        get_calibrator("broken")


def test_plugin_whose_attribute_is_missing(fake_plugins):
    fake_plugins(_ep("ghost", "collections:NoSuchCalibrator"))
    with pytest.raises(ValueError, match="AttributeError"):
        get_calibrator("ghost")


def test_malformed_and_duplicate_entry_points_warn(fake_plugins):
    fake_plugins(_ep("modonly", "collections"),
                 _ep("arc-lines", "collections:OrderedDict"),
                 _ep("demo", "collections:OrderedDict"),
                 _ep("demo", "collections:Counter"))
    with pytest.warns(ColorCalWarning) as record:
        found = available_calibrators()
    messages = " | ".join(str(w.message) for w in record)
    assert "'modonly'" in messages and "module:attribute" in messages
    assert "'arc-lines'" in messages and "already taken" in messages
    assert "collections:Counter" in messages
    assert found == {"arc-lines": "specreduce.wavecal1d:WavelengthCalibration1D",
                     "demo": "collections:OrderedDict"}


def test_unreadable_metadata_keeps_the_builtins(monkeypatch):
    def explode():
        raise RuntimeError("corrupt METADATA")

    monkeypatch.setattr(registry, "_entry_points", explode)
    with pytest.warns(ColorCalWarning, match="corrupt METADATA"):
        assert list(available_calibrators()) == ["arc-lines"]
