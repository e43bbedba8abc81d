"""The content digest of a solution file: a SHA-256 of every byte the package wrote.

`write_tree(..., digest=True) <specutils_colorcal.solution.integrity.write_tree>` gives
the tree a top-level ``digest`` key holding `PLACEHOLDER` (``sha256:`` and 64 zeros),
serialises the whole file, and replaces the placeholder by the SHA-256 of those bytes
(`stamp`; the same length, so no offset moves). A reader (`verify_digest`) puts the
placeholder back and hashes again: any changed byte - a number of the YAML tree, a key,
a comment, a binary block, its index - makes the digests differ, and the file is refused
as changed after it was written. The binary blocks keep their own MD5 checksums too
(they tell a damaged block from an edited tree).
"""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

from ..exceptions import SolutionFileError

__all__ = ["DIGEST_KEY", "PLACEHOLDER", "stamp", "verify_digest"]

#: Top-level key of the digest in a solution file's tree.
DIGEST_KEY = "digest"
_PREFIX = "sha256:"
#: What the tree holds while the file is hashed.
PLACEHOLDER = _PREFIX + "0" * 64
#: The digest's line as the package writes it: a top-level (unindented) plain scalar.
_LINE = re.compile(rb"^" + DIGEST_KEY.encode() + rb": " + _PREFIX.encode()
                   + rb"([0-9a-f]{64})[ \t]*\r?$", re.MULTILINE)
_BLOCK_MAGIC = b"\xd3BLK"


def _lines(data: bytes) -> list[re.Match]:
    end = data.find(_BLOCK_MAGIC)
    return list(_LINE.finditer(data if end < 0 else data[:end]))


def _hash(data: bytes, match: re.Match) -> str:
    start, stop = match.span(1)
    blank = b"".join((data[:start], b"0" * (stop - start), data[stop:]))
    return hashlib.sha256(blank).hexdigest()


def stamp(data: bytes) -> bytes:
    """``data`` (a serialised tree holding `PLACEHOLDER` once, as its top-level
    ``digest``) with the placeholder replaced by the file's SHA-256.

    Examples
    --------
    >>> from specutils_colorcal.solution.digest import PLACEHOLDER, stamp
    >>> text = f"a: 1\\ndigest: {PLACEHOLDER}\\n".encode()
    >>> stamp(text)[:19]
    b'a: 1\\ndigest: sha256'
    >>> stamp(text) != text
    True
    """
    lines = _lines(data)
    if len(lines) != 1 or lines[0].group(1) != b"0" * 64:
        raise RuntimeError(f"the serialised tree holds {len(lines)} digest lines, "
                           "expected the one placeholder")
    start, stop = lines[0].span(1)
    return data[:start] + _hash(data, lines[0]).encode() + data[stop:]


def _changed(path: Path, why: str) -> SolutionFileError:
    return SolutionFileError(
        f"{path}: the file was changed after it was written ({why}); a solution file is "
        "read as written or not at all: use the original or write it again "
        "(ColorWavelengthSolution.write, 'colorcal calibrate --output')")


def verify_digest(path: str | os.PathLike, value) -> None:
    """Refuse the file ``path`` unless its bytes hash to ``value``, the ``digest`` of its
    tree (`SolutionFileError`: "the file was changed after it was written").

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.solution.integrity import write_tree
    >>> from specutils_colorcal.solution.digest import verify_digest
    >>> path = getfixture("tmp_path") / "tree.asdf"
    >>> write_tree({"x": np.arange(3.0)}, path, digest=True)
    >>> import asdf
    >>> with asdf.open(path) as af:
    ...     digest = af.tree["digest"]
    >>> verify_digest(path, digest)
    >>> data = bytearray(path.read_bytes())
    >>> data[-1] ^= 1
    >>> _ = path.write_bytes(bytes(data))
    >>> verify_digest(path, digest)
    Traceback (most recent call last):
    ...
    specutils_colorcal.exceptions.SolutionFileError: ...tree.asdf: the file was changed \
after it was written (its content no longer matches its digest)...
    """
    path = Path(path)
    if not isinstance(value, str) or not re.fullmatch(_PREFIX + "[0-9a-f]{64}", value):
        raise _changed(path, f"its digest {str(value)[:80]!r} is not the 'sha256:' and 64 "
                             "hexadecimal digits the package writes")
    with open(path, "rb") as fh:
        data = fh.read()
    lines = _lines(data)
    if len(lines) != 1:
        raise _changed(path, f"{len(lines)} digest lines where the package writes one")
    if lines[0].group(1).decode() != value[len(_PREFIX):]:
        raise _changed(path, "the digest of its tree is not the one of its text")
    if _hash(data, lines[0]) != value[len(_PREFIX):]:
        raise _changed(path, "its content no longer matches its digest")
