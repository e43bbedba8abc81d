"""The 0.1 import paths of moved modules: still importable for one release, with a warning."""

import importlib
import subprocess
import sys

import pytest

from specutils_colorcal._moved import MOVED


def test_every_old_path_warns_and_gives_the_new_homes_names():
    """In a fresh interpreter (nothing imported yet), each old path in turn."""
    code = f"""
import importlib, warnings
counts = []
for old_name, targets in {dict(MOVED)!r}.items():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        old = importlib.import_module("specutils_colorcal." + old_name)
    assert any(issubclass(w.category, DeprecationWarning) and "moved to" in str(w.message)
               for w in caught), (old_name, [str(w.message) for w in caught])
    homes = [importlib.import_module("specutils_colorcal." + t) for t in targets]
    names = [n for h in homes for n in getattr(h, "__all__", ())]
    assert names, old_name
    for n in names:
        assert getattr(old, n) is next(getattr(h, n) for h in homes if hasattr(h, n)), n
    counts.append(len(names))
print(min(counts), len(counts))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [out.stdout.split()[0], str(len(MOVED))]
    assert int(out.stdout.split()[0]) > 0


def test_the_old_calibrator_path_gives_the_same_class():
    with pytest.warns(DeprecationWarning, match="calibrate.calibrator"):
        sys.modules.pop("specutils_colorcal.calibrator", None)
        old = importlib.import_module("specutils_colorcal.calibrator")
    from specutils_colorcal import ColorFractionCalibrator
    assert old.ColorFractionCalibrator is ColorFractionCalibrator
    with pytest.raises(AttributeError, match="no attribute 'nonexistent'"):
        old.nonexistent


def test_names_that_never_existed_are_not_found():
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("specutils_colorcal.no_such_module")
