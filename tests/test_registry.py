"""Tests of the wavelength-calibrator registry (entry points + specreduce's arc lines)."""

import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest

from specutils_colorcal import registry
from specutils_colorcal.exceptions import ColorCalWarning
from specutils_colorcal.registry import (ENTRY_POINT_GROUP, LEGACY_ENTRY_POINT_GROUP,
                                         available_calibrators, get_calibrator)

ROOT = Path(__file__).resolve().parent.parent


def _ep(name, value, group=ENTRY_POINT_GROUP):
    return metadata.EntryPoint(name=name, value=value, group=group)


class _Dist:
    def __init__(self, name):
        self.name = name


class _ep_of:
    """An entry point that names its distribution (as the installed ones do)."""

    def __init__(self, dist, name, value, group):
        self._ep, self.dist = _ep(name, value, group), _Dist(dist)

    def __getattr__(self, attr):
        return getattr(self._ep, attr)


@pytest.fixture
def fake_plugins(monkeypatch):
    """Replace the installed entry points of both groups by the given ones."""
    def install(*entry_points):
        def entry_points_of(group=ENTRY_POINT_GROUP):
            return [ep for ep in entry_points if ep.group == group]
        monkeypatch.setattr(registry, "_entry_points", entry_points_of)
    return install


def test_arc_lines_is_always_offered(fake_plugins):
    from specreduce.wavecal1d import WavelengthCalibration1D

    fake_plugins()
    assert available_calibrators() == {
        "arc-lines": "specreduce.wavecal1d:WavelengthCalibration1D"}
    assert get_calibrator("arc-lines") is WavelengthCalibration1D


def test_the_group_is_in_this_packages_namespace():
    assert ENTRY_POINT_GROUP == "specutils_colorcal.calibrators"
    with open(ROOT / "pyproject.toml", "rb") as f:
        groups = tomllib.load(f)["project"]["entry-points"]
    assert groups == {ENTRY_POINT_GROUP: {
        "color-fraction": "specutils_colorcal:ColorFractionCalibrator"}}


def test_installed_entry_point_lists_color_fraction():
    dist = metadata.distribution("specutils-colorcal")
    if ENTRY_POINT_GROUP not in {ep.group for ep in dist.entry_points}:
        pytest.skip("the installed metadata predates the entry-point group; reinstall "
                    "the package (pip install -e .) to test it")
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


def test_a_plugin_of_the_old_group_still_loads_with_a_deprecation_warning(fake_plugins):
    import collections

    fake_plugins(_ep_of("old-plugin", "legacy", "collections:OrderedDict",
                        LEGACY_ENTRY_POINT_GROUP))
    words = (r"'legacy' \(collections:OrderedDict, from old-plugin\).*"
             r"'specreduce.wavelength_calibrators'.*declare it in "
             r"'specutils_colorcal\.calibrators'")
    with pytest.warns(DeprecationWarning, match=words):
        found = available_calibrators()
    assert found["legacy"] == "collections:OrderedDict"
    with pytest.warns(DeprecationWarning):
        assert get_calibrator("legacy") is collections.OrderedDict


def test_the_new_group_wins_and_this_packages_old_entry_is_silent(fake_plugins):
    # A plugin declared in both groups (moving), and this package's own entry of the old
    # group (left by an install of 0.1): no warning, the new group's target is used.
    fake_plugins(_ep_of("moving", "demo", "collections:OrderedDict", ENTRY_POINT_GROUP),
                 _ep_of("moving", "demo", "collections:Counter", LEGACY_ENTRY_POINT_GROUP),
                 _ep_of("specutils-colorcal", "color-fraction",
                        "specutils_colorcal:ColorFractionCalibrator",
                        LEGACY_ENTRY_POINT_GROUP))
    found = available_calibrators()  # filterwarnings=error: no warning at all
    assert found["demo"] == "collections:OrderedDict"
    assert found["color-fraction"] == "specutils_colorcal:ColorFractionCalibrator"
