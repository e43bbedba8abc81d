"""Old import paths of modules that moved in 0.2, kept for one release (private).

``specutils_colorcal.io``, ``.calibrator``, ``.linelists`` and the other top-level
modules of 0.1 now live in the subpackage of their job (`MOVED` lists them). Importing
an old path still works and gives a module whose names are those of the new homes,
with a `DeprecationWarning` naming the new path. The finder answers only for the names
in `MOVED`; it is appended to `sys.meta_path`, so it is asked only after the ordinary
finders found nothing.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import types
import warnings

__all__ = ["MOVED", "MovedModuleFinder", "install"]

_PACKAGE = __name__.rpartition(".")[0]

#: Old module (below the package) -> the module(s) that now hold its names.
MOVED: dict[str, tuple[str, ...]] = {
    "io": ("frames.io", "frames.monochrome", "frames.raw", "frames.reading", "detector"),
    "filter_frame": ("frames.monochrome",),
    "reduce": ("frames.reduce",),
    "calibration_files": ("frames.calibration",),
    "partial_read": ("frames.partial",),
    "calibrator": ("calibrate.calibrator",),
    "prepare": ("calibrate.prepare",),
    "assemble": ("calibrate.assemble",),
    "pattern_check": ("calibrate.pattern_check",),
    "diagnostics": ("calibrate.diagnostics", "fit.misfit"),
    "linelists": ("lamps.linelists",),
    "plotting": ("solution.qa_plot",),
    "precision": ("paper.precision", "fit.zero_point"),
}


class _MovedModuleLoader(importlib.abc.Loader):
    def __init__(self, targets: tuple[str, ...]):
        self.targets = targets

    def create_module(self, spec):
        return types.ModuleType(spec.name)

    def exec_module(self, module):
        old = module.__name__
        new = [f"{_PACKAGE}.{t}" for t in self.targets]
        warnings.warn(f"{old} moved to {' and '.join(new)}; the old path will be "
                      "removed in the next release", DeprecationWarning, stacklevel=2)
        homes = [importlib.import_module(name) for name in new]
        names: list[str] = []
        for home in homes:
            names.extend(n for n in getattr(home, "__all__", ()) if n not in names)

        def __getattr__(name):
            for home in homes:
                if hasattr(home, name):
                    return getattr(home, name)
            raise AttributeError(f"module {old!r} has no attribute {name!r}")

        module.__getattr__ = __getattr__
        module.__all__ = names
        module.__doc__ = f"Moved to {', '.join(new)}."


class MovedModuleFinder(importlib.abc.MetaPathFinder):
    """Finds the old paths of `MOVED` modules (and only those)."""

    def find_spec(self, fullname, path=None, target=None):
        prefix, _, old = fullname.rpartition(".")
        if prefix != _PACKAGE or old not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(fullname, _MovedModuleLoader(MOVED[old]))


def install() -> None:
    """Append one `MovedModuleFinder` to `sys.meta_path` (once per process)."""
    if not any(isinstance(f, MovedModuleFinder) for f in sys.meta_path):
        sys.meta_path.append(MovedModuleFinder())
