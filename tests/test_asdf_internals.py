"""The private parts of asdf that solution files use, each checked first: when asdf's
internals are not what `specutils_colorcal.solution.asdf_internals` expects, asdf's own
loading is used and the file written is the same."""

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import asdf
import pytest
import yaml

from specutils_colorcal.solution import asdf_internals
from specutils_colorcal.solution.asdf_internals import (c_manifests, install_plugins,
                                                        internals_differ)

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def some_plugins():
    """A few of the resource mappings and extensions asdf loads itself."""
    config = asdf.get_config()
    return list(config.resource_mappings[:2]), list(config.extensions[:3])


@pytest.fixture(scope="module")
def every_extension():
    return list(asdf.get_config().extensions)


@pytest.fixture
def unloaded(some_plugins):
    """A configuration of `asdf.config_context` with no plugins loaded yet."""
    with asdf.config_context() as config:
        config.reset_extensions()
        config.reset_resources()
        yield config


def test_plugins_are_installed_when_the_internals_are_as_expected(unloaded, some_plugins):
    mappings, extensions = some_plugins
    assert internals_differ(unloaded) is None
    assert install_plugins(unloaded, mappings, extensions)
    assert unloaded.extensions == extensions and unloaded.resource_mappings == mappings
    elsewhere = []  # only that context's configuration, in this thread
    thread = threading.Thread(target=lambda: elsewhere.append(asdf.get_config().extensions))
    thread.start()
    thread.join()
    assert len(elsewhere[0]) > len(extensions)


def test_nothing_is_installed_into_a_configuration_already_loaded(some_plugins):
    mappings, extensions = some_plugins
    with asdf.config_context() as config:
        everything = list(config.extensions)
        assert internals_differ(config) == "asdf's plugins are loaded already"
        assert not install_plugins(config, mappings, extensions)
        assert config.extensions == everything


def test_another_asdf_major_version_is_not_touched(unloaded, some_plugins, monkeypatch):
    monkeypatch.setattr(asdf, "__version__", f"{asdf_internals.ASDF_BELOW}.0.0")
    assert "is not below 7.0" in internals_differ(unloaded)
    assert not install_plugins(unloaded, *some_plugins)
    assert all(getattr(unloaded, name) is None
               for name in ("_extensions", "_resource_mappings", "_resource_manager"))


def test_a_configuration_without_the_fields_is_not_touched(unloaded, some_plugins,
                                                           monkeypatch):
    monkeypatch.delattr(unloaded, "_resource_manager")
    assert internals_differ(unloaded) == "asdf's configuration has no _resource_manager"
    assert not install_plugins(unloaded, *some_plugins)
    assert unloaded._extensions is None


def test_fields_the_public_properties_do_not_read_are_put_back(unloaded, some_plugins,
                                                               every_extension, monkeypatch):
    """asdf keeping its extensions elsewhere: the fields are set, the public property
    does not return them, so they are reset and asdf loads its own."""
    everything = every_extension
    monkeypatch.setattr(type(unloaded), "extensions", property(lambda self: everything))
    assert internals_differ(unloaded) is None
    assert not install_plugins(unloaded, *some_plugins)
    assert unloaded._extensions is None and unloaded._resource_mappings is None
    assert unloaded.extensions == everything


def test_c_manifests_swaps_and_restores(monkeypatch):
    from asdf.extension import _manifest

    if not yaml.__with_libyaml__:
        pytest.skip("PyYAML without libyaml")
    with c_manifests() as swapped:
        assert swapped and _manifest.yaml is not yaml
        assert _manifest.yaml.safe_load("a: [1, 2]") == {"a": [1, 2]}
        assert _manifest.yaml.dump is yaml.dump  # the rest is PyYAML's
    assert _manifest.yaml is yaml
    with pytest.raises(RuntimeError, match="inside"), c_manifests():
        raise RuntimeError("inside")
    assert _manifest.yaml is yaml


@pytest.mark.parametrize("change", ["from_uri elsewhere", "another parser", "no libyaml"])
def test_c_manifests_leaves_another_manifest_parser_alone(change, monkeypatch):
    from asdf.extension import ManifestExtension, _manifest

    if change == "from_uri elsewhere":
        original = ManifestExtension.from_uri.__func__
        monkeypatch.setattr(ManifestExtension, "from_uri",
                            classmethod(lambda cls, uri, **kw: original(cls, uri, **kw)))
    elif change == "another parser":
        monkeypatch.setattr(_manifest, "yaml", type("Parser", (), {"safe_load": None}))
    else:
        monkeypatch.setattr(yaml, "__with_libyaml__", False)
    before = _manifest.yaml
    with c_manifests() as swapped:
        assert not swapped and _manifest.yaml is before
    assert _manifest.yaml is before


def test_one_swap_at_a_time():
    """A second thread waits for the first one's swap to end (the lock)."""
    if not yaml.__with_libyaml__:
        pytest.skip("PyYAML without libyaml")
    events, trying = [], threading.Event()

    def first():
        with c_manifests():
            events.append("first in")
            trying.wait(10)
            time.sleep(0.2)  # without the lock the second one gets in meanwhile
            events.append("first out")

    def second():
        trying.set()
        with c_manifests() as swapped:
            events.append(f"second in, swapped {swapped}")
        events.append("second out")

    a = threading.Thread(target=first)
    a.start()
    while not events:
        time.sleep(0.01)
    b = threading.Thread(target=second)
    b.start()
    a.join(30)
    b.join(30)
    assert events == ["first in", "first out", "second in, swapped True", "second out"]


# ---------------------------------------------------------------------- fresh processes
_WRITE = """
import hashlib, json, sys, threading
import asdf
import numpy as np
from astropy import units as u
from astropy.modeling import models
from gwcs import coordinate_frames as cf
from gwcs.wcs import WCS

change = sys.argv[1]
if change == "fields renamed":  # the property reads another field
    from asdf import _entry_points
    from asdf.config import AsdfConfig

    def extensions(self):
        if getattr(self, "_extension_list", None) is None:
            self._extension_list = _entry_points.get_extensions()
        return self._extension_list
    AsdfConfig.extensions = property(extensions)
elif change == "manifest parser moved":
    from asdf.extension import ManifestExtension
    original = ManifestExtension.from_uri.__func__
    ManifestExtension.from_uri = classmethod(lambda cls, uri, **kw: original(cls, uri, **kw))

from specutils_colorcal.solution import plugins
from specutils_colorcal.solution.integrity import open_verified, write_tree

loads = []
load = plugins._load
plugins._load = lambda: loads.append(1) or load()

wcs = WCS(forward_transform=models.Chebyshev1D(3, c0=5000.0, c1=1200.0, c2=-3.0),
          input_frame=cf.CoordinateFrame(1, ["PIXEL"], [0], unit=[u.pix], name="detector"),
          output_frame=cf.SpectralFrame(unit=[u.AA], name="spectral"))
tree = {"wcs": wcs, "reference": [4700.0, 7000.0] * u.AA, "x": np.arange(5.0),
        "meta": {"source": "a camera database"}}
threads = [threading.Thread(target=write_tree, args=(tree, f"s{i}.asdf")) for i in range(4)]
for t in threads:
    t.start()
for t in threads:
    t.join()
digests = {hashlib.sha256(open(f"s{i}.asdf", "rb").read()).hexdigest() for i in range(4)}
with open_verified("s0.asdf") as af:
    value = float(af.tree["wcs"](0.5))
    meta = af.tree["meta"]
with plugins.solution_config() as config:
    packages = sorted({e.package_name for e in config.extensions})
print(json.dumps({"digests": sorted(digests), "loads": len(loads), "packages": packages,
                  "subset": plugins.loaded_plugins() is not None, "value": value,
                  "meta": meta, "ndcube": "ndcube" in sys.modules}))
"""


def _write(change, directory):
    directory.mkdir()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    result = subprocess.run([sys.executable, "-c", _WRITE, change], env=env, cwd=directory,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def as_expected(tmp_path_factory):
    return _write("none", tmp_path_factory.mktemp("internals") / "none")


def test_the_subset_loads_once_for_threads_writing_at_once(as_expected):
    pytest.importorskip("gwcs")
    assert as_expected["subset"] and as_expected["loads"] == 1
    assert len(as_expected["digests"]) == 1  # four threads, the same bytes
    assert "asdf-astropy" in as_expected["packages"] and "gwcs" in as_expected["packages"]
    assert not as_expected["ndcube"]
    assert as_expected["meta"] == {"source": "a camera database"}


@pytest.mark.parametrize("change", ["fields renamed", "manifest parser moved"])
def test_changed_internals_fall_back_to_asdf_with_the_same_file(change, as_expected,
                                                                tmp_path):
    pytest.importorskip("gwcs")
    out = _write(change, tmp_path / "changed")
    assert out["digests"] == as_expected["digests"]  # the same bytes either way
    assert out["value"] == as_expected["value"] and out["meta"] == as_expected["meta"]
    if change == "manifest parser moved":  # the subset, parsed by asdf's own parser
        assert out["subset"] and out["packages"] == as_expected["packages"]
    else:  # every installed plugin, as asdf loads them
        assert not out["subset"]
        assert set(out["packages"]) > set(as_expected["packages"])


def test_solution_files_read_back_identically_either_way(tmp_path):
    """Written and read through the subset or through asdf's own configuration: the same
    bytes, and each file reads back as the solution under both."""
    pytest.importorskip("gwcs")
    import numpy as np
    from astropy.modeling import models

    from specutils_colorcal.solution import ColorWavelengthSolution, plugins

    sol = ColorWavelengthSolution(models.Chebyshev1D(2, c0=5850.0, c1=-1150.0, c2=0.3,
                                                     domain=(0, 99)),
                                  np.diag([1e-6, 4e-6, 4e-6]), n_pixels=100,
                                  meta={"source": "x", "sensor": {"source": ["y"]}})
    everything = {e.package_name for e in asdf.get_config().extensions}  # asdf's own

    def subset():
        config = asdf.config_context()
        opened = config.__enter__()
        opened.reset_extensions()
        opened.reset_resources()
        return config

    paths = {"subset": tmp_path / "subset.asdf", "own": tmp_path / "own.asdf"}
    for way, path in paths.items():
        context = subset() if way == "subset" else None
        try:
            with plugins.solution_config() as config:
                used = {e.package_name for e in config.extensions}
            assert (used < everything) == (way == "subset")
            sol.write(path)
        finally:
            if context is not None:
                context.__exit__(None, None, None)
    assert paths["subset"].read_bytes() == paths["own"].read_bytes()
    for way in paths:
        context = subset() if way == "subset" else None
        try:
            assert all(ColorWavelengthSolution.read(p) == sol for p in paths.values())
        finally:
            if context is not None:
                context.__exit__(None, None, None)
