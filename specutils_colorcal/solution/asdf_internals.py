"""The one module that touches asdf's private parts, each checked before it is used.

asdf's public configuration (`asdf.config_context`, ``add_extension``,
``remove_extension``, ``add_resource_mapping``) cannot give a configuration with only
some installed plugins without first loading all of them, which is the cost
`~specutils_colorcal.solution.plugins` avoids (ndcube's and specutils' entry points
import their whole packages: about 2 s). Two private parts of asdf (< 7: the bound in
``pyproject.toml``, and checked here at run time) are used instead:

* the fields ``_extensions``, ``_resource_mappings`` and ``_resource_manager`` of an
  `asdf.config.AsdfConfig` (asdf fills them from the entry points on first use, when
  they are None). `install_plugins` sets them on a configuration of
  `asdf.config_context` (thread-local, discarded at the end of the context) only when
  all three exist and are None, and keeps them only when the public properties
  ``extensions`` and ``resource_mappings`` then give exactly the plugins set; otherwise
  it puts the fields back and the caller uses asdf's own loading.
* the ``yaml`` module global of ``asdf.extension._manifest``, through which
  ``ManifestExtension.from_uri`` parses manifests with PyYAML's pure-Python
  ``safe_load`` (about 0.4 s for asdf-astropy's). `c_manifests` swaps it, under a lock,
  for PyYAML's C ``SafeLoader`` (the same constructor and resolver, libyaml's parser:
  the loader asdf reads files with), falling back to ``safe_load`` for a document the C
  parser fails on, and restores it; when ``from_uri`` does not live in that module or
  does not read that global, nothing is swapped.

`internals_differ` says, for the record, which expectation failed (None when all hold).
"""

from __future__ import annotations

import contextlib
import threading

__all__ = ["ASDF_BELOW", "internals_differ", "install_plugins", "c_manifests"]

#: asdf versions below this major version have the private parts this module uses.
ASDF_BELOW = 7

_FIELDS = ("_extensions", "_resource_mappings", "_resource_manager")

#: Held while the manifest module's ``yaml`` global is swapped (module state, seen by
#: every thread).
_SWAP_LOCK = threading.Lock()


def _asdf_major() -> int | None:
    import asdf

    try:
        return int(str(asdf.__version__).split(".")[0])
    except (AttributeError, ValueError):
        return None


def internals_differ(config=None) -> str | None:
    """Why the private configuration fields cannot be used (None when they can): an
    asdf of another major version, or a configuration without the three fields unset.

    Examples
    --------
    >>> import asdf
    >>> from specutils_colorcal.solution.asdf_internals import internals_differ
    >>> with asdf.config_context() as config:
    ...     config.reset_extensions(); config.reset_resources()
    ...     internals_differ(config) is None
    True
    """
    major = _asdf_major()
    if major is None or major >= ASDF_BELOW:
        import asdf

        return (f"asdf {getattr(asdf, '__version__', '?')} is not below {ASDF_BELOW}.0, "
                "the versions whose configuration this package knows")
    if config is not None:
        missing = [name for name in _FIELDS if not hasattr(config, name)]
        if missing:
            return f"asdf's configuration has no {', '.join(missing)}"
        if any(getattr(config, name) is not None for name in _FIELDS):
            return "asdf's plugins are loaded already"
    return None


def install_plugins(config, mappings: list, extensions: list) -> bool:
    """Give ``config`` (from `asdf.config_context`) these resource mappings and
    extensions instead of every installed plugin; False (``config`` unchanged) when
    `internals_differ` or when asdf's public properties do not then return them."""
    if internals_differ(config) is not None:
        return False
    config._resource_mappings = list(mappings)
    config._resource_manager = None
    config._extensions = list(extensions)
    try:
        same = (list(config.resource_mappings) == list(mappings)
                and list(config.extensions) == list(extensions))
    except Exception:  # noqa: BLE001 - other internals: asdf's own loading instead
        same = False
    if not same:
        for name in _FIELDS:
            setattr(config, name, None)
    return same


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


def _manifest_module():
    """asdf's manifest module when ``ManifestExtension.from_uri`` parses through its
    ``yaml`` global (PyYAML with libyaml), else None."""
    try:
        import yaml
        from asdf.extension import ManifestExtension
        from asdf.extension import _manifest as module
    except ImportError:
        return None
    from_uri = getattr(ManifestExtension, "from_uri", None)
    code = getattr(getattr(from_uri, "__func__", None), "__code__", None)
    if (not getattr(yaml, "__with_libyaml__", False)
            or getattr(module, "yaml", None) is not yaml
            or getattr(from_uri, "__module__", None) != module.__name__
            or code is None or "yaml" not in code.co_names):
        return None
    return module


@contextlib.contextmanager
def c_manifests():
    """asdf's manifests parsed with PyYAML's C SafeLoader within the context, when
    asdf's manifest module is as this module expects (else asdf's own parser)."""
    with _SWAP_LOCK:  # checked and swapped by one thread at a time
        module = _manifest_module()
        if module is None:
            yield False
            return
        import yaml

        module.yaml = _CSafeYaml(yaml)
        try:
            yield True
        finally:
            module.yaml = yaml
