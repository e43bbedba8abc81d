"""The asdf plugins a solution file uses, loaded without the others.

asdf loads, on first use, the extensions and resource mappings of every installed
package that registers them. Some import their whole package to do so: ndcube's entry
point imports ``ndcube`` (and with it matplotlib and dask.array), specutils' imports
``specutils`` and all its readers - about 2 s of a ``colorcal calibrate`` that takes
no longer than that otherwise. A solution file holds only asdf's core types, astropy's
(units, quantities, transforms) and a gwcs, so `solution_config` gives asdf a
configuration with the plugins of those packages only (`SOLUTION_PLUGIN_PACKAGES`),
in the order asdf itself would use. The bytes written are the same: asdf records only
the extensions a file uses.

The configuration is asdf's public `asdf.config_context` (thread-local, gone at the
end of the context); the plugins are read from the entry points with
`importlib.metadata` and wrapped in asdf's public ``ExtensionProxy`` and
``ResourceMappingProxy``, as asdf does. Giving them to the configuration, and parsing
their manifests with PyYAML's C loader while they load (0.4 s less), uses private
parts of asdf: those are in `~specutils_colorcal.solution.asdf_internals` alone, each
checked first. When asdf has already loaded its plugins in the process (another
library used it), when its internals are not those expected (another major version,
other fields, another manifest parser) or when loading the subset fails, asdf's own
configuration and loading are used unchanged, and the file written is the same
(``tests/test_startup.py`` compares the extensions and the bytes both ways).
"""

from __future__ import annotations

import contextlib
import re
import threading
from importlib import metadata

from .asdf_internals import c_manifests, install_plugins, internals_differ

__all__ = ["SOLUTION_PLUGIN_PACKAGES", "solution_config", "loaded_plugins"]

#: Distributions whose asdf plugins solution files need (names normalised as in
#: packaging: lower case, runs of ``-_.`` as one ``-``).
SOLUTION_PLUGIN_PACKAGES = frozenset({
    "asdf", "asdf-standard", "asdf-astropy", "asdf-coordinates-schemas",
    "asdf-transform-schemas", "asdf-wcs-schemas", "gwcs",
})

_EXTENSIONS_GROUP = "asdf.extensions"
_RESOURCES_GROUP = "asdf.resource_mappings"


def _normalised(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _plugins(group: str, proxy_class) -> list:
    """The proxies of ``group``'s entry points of `SOLUTION_PLUGIN_PACKAGES`, in asdf's
    order (by distribution name, asdf's own last)."""
    seen, points = set(), []
    for point in metadata.entry_points(group=group):
        name = _normalised(point.dist.name)
        if name in SOLUTION_PLUGIN_PACKAGES and (name, point.value) not in seen:
            seen.add((name, point.value))  # Python < 3.12 lists some twice
            points.append(point)
    own = [p for p in points if p.dist.name == "asdf"]
    others = sorted((p for p in points if p.dist.name != "asdf"), key=lambda p: p.dist.name)
    proxies = []
    for point in others + own:
        elements = point.load()()
        for element in elements if isinstance(elements, list) else [elements]:
            proxies.append(proxy_class(element, package_name=point.dist.name,
                                       package_version=point.dist.version))
    return proxies


#: The loaded subset: None before the first load, False when it failed.
_LOADED = None
_LOAD_LOCK = threading.Lock()


def _load() -> tuple[list, list]:
    import asdf
    from asdf.extension import ExtensionProxy
    from asdf.resource import ResourceMappingProxy

    mappings = _plugins(_RESOURCES_GROUP, ResourceMappingProxy)
    with asdf.config_context() as config:
        config.reset_extensions()  # public: the fields unset, whatever the caller's
        config.reset_resources()
        # the extensions import their packages, which may read the resources: set those
        if not install_plugins(config, mappings, []):
            raise RuntimeError(internals_differ(config) or "asdf's configuration differs")
        with c_manifests():
            extensions = _plugins(_EXTENSIONS_GROUP, ExtensionProxy)
    return mappings, extensions


def loaded_plugins() -> tuple[list, list] | None:
    """(resource mappings, extensions) of `SOLUTION_PLUGIN_PACKAGES`, loaded once per
    process (thread-safe); None when they cannot be (asdf's own loading then)."""
    global _LOADED
    if _LOADED is None:
        with _LOAD_LOCK:
            if _LOADED is None:
                try:
                    _LOADED = _load()
                except Exception:  # noqa: BLE001 - asdf loads (and warns about) them itself
                    _LOADED = False
    return _LOADED or None


@contextlib.contextmanager
def solution_config():
    """A context in which asdf uses only the plugins solution files need.

    Examples
    --------
    >>> import asdf
    >>> from specutils_colorcal.solution.plugins import solution_config
    >>> with solution_config() as config:
    ...     packages = {e.package_name for e in config.extensions}
    >>> "gwcs" in packages
    True
    """
    import asdf

    with asdf.config_context() as config:
        if internals_differ(config) is None:
            plugins = loaded_plugins()
            if plugins is not None:
                install_plugins(config, *plugins)
        yield config
