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

When asdf has already loaded its plugins in the process (another library used it),
or when its configuration does not have the form this relies on, asdf's own
configuration is used unchanged.

Loading the plugins parses their manifests (asdf-astropy alone builds ~40 extensions
from its manifests when imported), which asdf does with PyYAML's pure-Python
``yaml.safe_load``: about 0.4 s. While `solution_config` loads them, asdf's manifest
module is given PyYAML's C ``SafeLoader`` (libyaml) instead - the loader asdf itself
reads schemas and files with - and its own is restored afterwards; a manifest the C
loader fails on, or a PyYAML without libyaml, takes asdf's own path. The extensions are
the same (``tests/test_startup.py`` compares their URIs, tags, legacy class names and
converters' types, and the bytes of a solution file written, with asdf's own loading).
"""

from __future__ import annotations

import contextlib
import functools
import re
from importlib import metadata

__all__ = ["SOLUTION_PLUGIN_PACKAGES", "solution_config"]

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


class _CSafeYaml:
    """PyYAML as asdf's manifest module uses it (``yaml.safe_load``), parsing with the C
    ``SafeLoader``; a document it fails on is parsed by PyYAML's own ``safe_load``."""

    def __init__(self, yaml):
        self._yaml = yaml

    def safe_load(self, stream):
        try:
            return self._yaml.load(stream, Loader=self._yaml.CSafeLoader)  # noqa: S506
        except Exception:  # noqa: BLE001 - asdf's own path, with its own errors
            return self._yaml.safe_load(stream)

    def __getattr__(self, name):
        return getattr(self._yaml, name)


@contextlib.contextmanager
def _c_manifests():
    """asdf's manifests parsed with PyYAML's C SafeLoader within the context (when
    PyYAML has libyaml and asdf's manifest module reads them with ``yaml.safe_load``)."""
    try:
        import yaml
        from asdf.extension import _manifest as manifest_module
    except ImportError:
        manifest_module = None
    if (manifest_module is None or not getattr(yaml, "__with_libyaml__", False)
            or getattr(manifest_module, "yaml", None) is not yaml):
        yield
        return
    manifest_module.yaml = _CSafeYaml(yaml)
    try:
        yield
    finally:
        manifest_module.yaml = yaml


@functools.lru_cache(maxsize=None)
def _loaded() -> tuple[list, list]:
    """(resource mappings, extensions) of `SOLUTION_PLUGIN_PACKAGES`, loaded once."""
    import asdf
    from asdf.extension import ExtensionProxy
    from asdf.resource import ResourceMappingProxy

    with asdf.config_context() as config, _c_manifests():
        # extensions import their packages, which may read the resources: set those first
        config._resource_mappings = _plugins(_RESOURCES_GROUP, ResourceMappingProxy)
        config._resource_manager = None
        return config._resource_mappings, _plugins(_EXTENSIONS_GROUP, ExtensionProxy)


def _replaceable(config) -> bool:
    return all(getattr(config, name, 0) is None
               for name in ("_extensions", "_resource_mappings", "_resource_manager"))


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
        if _replaceable(config):
            try:
                mappings, extensions = _loaded()
            except Exception:  # noqa: BLE001 - asdf loads (and warns about) them itself
                pass
            else:
                config._resource_mappings, config._extensions = mappings, list(extensions)
        yield config
