"""Safe ASDF files: byte-reproducible writes with block checksums, verified reads.

`write_tree` writes an ASDF tree with a checksum on every binary block (asdf's own MD5
block checksums) and the ``history.extensions`` list in a fixed order, so the same tree
gives the same bytes in every process. `open_verified` opens a file only after checking
that it is a regular file, that its YAML tree expands to a bounded number of nodes (YAML
aliases may nest into a "billion laughs"), that every block matches its checksum and
that every node converts (a truncated file does not).
"""

from __future__ import annotations

import io
import os
import re
import threading
from pathlib import Path

from .._utils.files import atomic_output, check_input
from ..exceptions import SolutionFileError
from .digest import DIGEST_KEY, PLACEHOLDER, stamp
from .plugins import solution_config

__all__ = ["write_tree", "open_verified", "check_yaml_expansion", "check_solution_tree",
           "MAX_TREE_NODES", "MAX_TREE_BYTES", "MAX_PIXELS"]

#: Most nodes the YAML tree of a file may expand to, aliases followed.
MAX_TREE_NODES = 2_000_000
#: Largest YAML tree (bytes) a file may have.
MAX_TREE_BYTES = 64 * 2**20

#: Most pixels along the dispersion a solution file may claim (the largest sensors have
#: about 15,000 columns).
MAX_PIXELS = 2**20

_BLOCK_MAGIC = b"\xd3BLK"
#: What the tag of an ASDF array holds (``tag:stsci.edu:asdf/core/ndarray-1.1.0``, ...).
_ARRAY_TAG = "/ndarray-"
_YAML_INT = "tag:yaml.org,2002:int"
_INTEGER = re.compile(r"-?[0-9]+")

#: asdf-astropy's unit converter swaps the process's warning filters
#: (``warnings.catch_warnings``, not thread-safe) while it names a unit: two threads
#: converting at once can let its 'Angstrom' deprecation through the filters of the other.
#: The package's conversions of trees (writing, reading) take turns under this lock.
CONVERSION_LOCK = threading.RLock()


def _sorted_history(first_pass: bytes) -> dict:
    """The ``history`` of a first-pass serialisation, its extensions in a fixed order."""
    import asdf

    with CONVERSION_LOCK, solution_config(), asdf.open(io.BytesIO(first_pass),
                                                       lazy_load=False, memmap=False) as af:
        history = dict(af.tree.get("history") or {})
    extensions = list(history.get("extensions") or [])
    extensions.sort(key=lambda e: (str(e.get("extension_uri")), str(e.get("extension_class"))))
    history["extensions"] = extensions
    return history


def write_tree(tree: dict, path: str | os.PathLike, *, overwrite: bool = False,
               digest: bool = False) -> None:
    """Write ``tree`` to the ASDF file ``path`` atomically, with block checksums and in a
    reproducible byte order.

    The tree is serialised twice: the first pass tells which extensions it uses; their
    history entries are then sorted and the second pass writes them in that order (asdf
    lists them in the order of an unordered set, which differs between processes). With
    ``digest``, the tree gets a top-level ``digest``: the SHA-256 of the file's bytes
    (`~specutils_colorcal.solution.digest`), which a reader checks with
    `~specutils_colorcal.solution.digest.verify_digest`.

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.solution.integrity import open_verified, write_tree
    >>> path = getfixture("tmp_path") / "tree.asdf"
    >>> write_tree({"x": np.arange(3.0)}, path)
    >>> with open_verified(path) as af:
    ...     af.tree["x"].tolist()
    [0.0, 1.0, 2.0]
    """
    import asdf

    if digest:
        if DIGEST_KEY in tree:
            raise ValueError(f"the tree already has a {DIGEST_KEY!r} key; the writer "
                             "fills it")
        tree = dict(tree, **{DIGEST_KEY: PLACEHOLDER})  # the caller's is kept
    first = io.BytesIO()
    with CONVERSION_LOCK:
        with solution_config():
            asdf.AsdfFile(tree).write_to(first, all_array_storage="internal",
                                         write_checksums=True)
        tree = dict(tree, history=_sorted_history(first.getvalue()))  # the caller's is kept
        buffer = io.BytesIO()
        with solution_config():
            asdf.AsdfFile(tree).write_to(buffer, all_array_storage="internal",
                                         write_checksums=True)
    data = stamp(buffer.getvalue()) if digest else buffer.getvalue()
    with atomic_output(path, overwrite=overwrite) as tmp:
        with open(tmp, "xb") as fh:  # asdf would write a temporary of its own to a path
            fh.write(data)


def _yaml_text(path: Path) -> bytes:
    with open(path, "rb") as fh:
        head = fh.read(MAX_TREE_BYTES + 1)
    end = head.find(_BLOCK_MAGIC)
    text = head if end < 0 else head[:end]
    if end < 0 and len(head) > MAX_TREE_BYTES:
        raise SolutionFileError(f"{path}: its YAML tree is larger than "
                                f"{MAX_TREE_BYTES // 2**20} MiB; not a solution file")
    return text


def _is_block_index(event) -> bool:
    """Whether a YAML event is a plain integer scalar (a block index, as asdf writes it)."""
    import yaml

    if not isinstance(event, yaml.ScalarEvent):
        return False
    plain = event.tag is None and event.implicit[0]
    return (plain or event.tag == _YAML_INT) and _INTEGER.fullmatch(event.value) is not None


def check_yaml_expansion(text: bytes | str, *, limit: int = MAX_TREE_NODES,
                         where: str = "the tree") -> int:
    """The number of nodes the YAML ``text`` expands to, aliases followed; a
    `SolutionFileError` past ``limit`` (without expanding anything), or for an array
    whose data are in another file.

    An ASDF array (a mapping tagged ``core/ndarray-*``) names its binary block with
    ``source: N``; a string there (or a YAML alias, a collection or a merge key ``<<``)
    would make asdf read another file. Only those mappings are checked: a ``source`` key
    anywhere else (the provenance in a ``meta``, say) is data like any other.

    Examples
    --------
    >>> from specutils_colorcal.solution.integrity import check_yaml_expansion
    >>> check_yaml_expansion("a: &x [1, 2, 3]\\nb: [*x, *x]\\n")
    16
    >>> check_yaml_expansion("meta: {source: a camera database}\\n")
    5
    >>> check_yaml_expansion("%TAG ! tag:stsci.edu:asdf/\\n--- !core/ndarray-1.1.0\\n"
    ...                      "{source: other.asdf, shape: [3]}\\n")
    Traceback (most recent call last):
    ...
    specutils_colorcal.exceptions.SolutionFileError: the tree refers to data in another \
file (source: 'other.asdf'); a solution holds all its data itself: write it again
    """
    import yaml

    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    sizes: dict[str, int] = {}
    # per open collection: [anchor, nodes, is a mapping, is an array, expecting a key, key]
    stack: list[list] = [[None, 0, False, False, False, None]]

    def add(n: int) -> None:
        stack[-1][1] += n
        if stack[-1][1] > limit:
            raise SolutionFileError(
                f"{where} expands to more than {limit} nodes through YAML aliases "
                "(an alias bomb?); refused without expanding it")

    def check_array_entry(event) -> None:
        parent = stack[-1]
        if not parent[2]:
            return
        if parent[4]:  # a key
            parent[5] = event.value if isinstance(event, yaml.ScalarEvent) else None
            if parent[3] and parent[5] == "<<":
                raise SolutionFileError(f"{where} merges a YAML mapping into an array "
                                        "(<<); the file is not one this package wrote, "
                                        "write it again")
        elif parent[3] and parent[5] == "source" and not _is_block_index(event):
            shown = getattr(event, "value", None) if isinstance(event, yaml.ScalarEvent) \
                else type(event).__name__.replace("Event", "").lower()
            raise SolutionFileError(
                f"{where} refers to data in another file (source: {shown!r}); "
                "a solution holds all its data itself: write it again")
        parent[4] = not parent[4]

    try:
        for event in yaml.parse(text, Loader=loader):
            if isinstance(event, (yaml.ScalarEvent, yaml.AliasEvent,
                                  yaml.MappingStartEvent, yaml.SequenceStartEvent)):
                check_array_entry(event)
            if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
                mapping = isinstance(event, yaml.MappingStartEvent)
                array = mapping and _ARRAY_TAG in (event.tag or "")
                stack.append([event.anchor, 1, mapping, array, True, None])
            elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
                anchor, n = stack.pop()[:2]
                if anchor is not None:
                    sizes[anchor] = n
                add(n)
            elif isinstance(event, yaml.ScalarEvent):
                if event.anchor is not None:
                    sizes[event.anchor] = 1
                add(1)
            elif isinstance(event, yaml.AliasEvent):
                add(sizes.get(event.anchor, 1))
    except yaml.YAMLError as exc:
        reason = " ".join(str(exc).split())[:200]
        raise SolutionFileError(f"{where} is not valid YAML ({reason}); the file is "
                                "damaged or truncated, write it again") from None
    return stack[0][1]


class _Verified:
    """Context manager of an ASDF file opened by `open_verified`."""

    def __init__(self, path: Path):
        self._path = path
        self._af = None

    def __enter__(self):
        import asdf

        path = self._path
        check_input(path, what="solution file")
        check_yaml_expansion(_yaml_text(path), where=f"{path}: the YAML tree")
        try:
            # a part that fails to convert raises (asdf's default warns and keeps a raw
            # node, which only warnings.catch_warnings - not thread-safe - could record);
            # asdf's configuration is per thread
            with CONVERSION_LOCK, solution_config() as config:
                config.warn_on_failed_conversion = False
                self._af = asdf.open(path, lazy_load=False, memmap=False,
                                     validate_checksums=True)
        except ValueError as exc:
            if "checksum" in str(exc):
                raise SolutionFileError(
                    f"{path} is damaged: a data block does not match its checksum "
                    f"({exc}); the file was altered or cut short, write it again") from None
            raise self._not_asdf(exc) from exc
        except Exception as exc:  # asdf raises several types for a non-ASDF file
            raise self._not_asdf(exc) from exc
        return self._af

    def _not_asdf(self, exc) -> SolutionFileError:
        text = " ".join(str(exc).split())[:200] or type(exc).__name__
        with open(self._path, "rb") as fh:
            ours = fh.read(5) == b"#ASDF"
        if ours:
            return SolutionFileError(f"{self._path} is a damaged or truncated ASDF file "
                                     f"({text}); write it again")
        return SolutionFileError(
            f"{self._path} is not an ASDF file ({text}); a solution is written by "
            "ColorWavelengthSolution.write or 'colorcal calibrate --output'")

    def __exit__(self, *exc):
        if self._af is not None:
            self._af.close()
        return False


def check_solution_tree(path, tree) -> None:
    """Refuse a solution tree whose ``n_pixels`` is not an integer in 2 .. `MAX_PIXELS`
    or whose ``covariance`` is not a finite, symmetric, positive semi-definite matrix
    (`SolutionFileError` naming the file)."""
    import numbers

    import numpy as np

    n = tree.get("n_pixels")
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, (numbers.Integral, np.integer)):
        raise SolutionFileError(f"{path}: n_pixels = {n!r} is not an integer; the file is "
                                "damaged, write it again")
    if not 2 <= n <= MAX_PIXELS:
        raise SolutionFileError(f"{path}: n_pixels = {n} is outside 2 .. {MAX_PIXELS}; the "
                                "file is damaged, write it again")
    try:
        cov = np.array(tree.get("covariance"), dtype=float)
    except (TypeError, ValueError):
        raise SolutionFileError(f"{path}: the covariance is not a numeric matrix; the file "
                                "is damaged, write it again") from None
    if cov.ndim != 2 or cov.shape[0] != cov.shape[1] or not np.all(np.isfinite(cov)):
        raise SolutionFileError(f"{path}: the covariance (shape {cov.shape}) is not a "
                                "finite square matrix; the file is damaged, write it again")
    scale = float(np.max(np.abs(cov))) if cov.size else 0.0
    if not np.allclose(cov, cov.T, rtol=1e-8, atol=1e-12 * scale):
        raise SolutionFileError(f"{path}: the covariance is not symmetric; the file is "
                                "damaged, write it again")
    if cov.size and np.min(np.linalg.eigvalsh(cov)) < -1e-10 * scale:
        raise SolutionFileError(f"{path}: the covariance is not positive semi-definite "
                                "(a negative variance); the file is damaged, write it again")


def open_verified(path: str | os.PathLike) -> _Verified:
    """Open the ASDF file ``path`` (a context manager giving the `asdf.AsdfFile`) after
    the checks of this module; `SolutionFileError` for a damaged or hostile file."""
    return _Verified(Path(path))
