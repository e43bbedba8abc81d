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

__all__ = ["DIGEST_KEY", "PLACEHOLDER", "stamp", "verify_digest", "check_tree_digest"]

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


def _damaged_block(data: bytes) -> int | None:
    """The index of the first binary block whose data do not match its MD5, if any."""
    index, position = 0, data.find(_BLOCK_MAGIC)
    while 0 <= position and position + 54 <= len(data):
        head = data[position + 6: position + 54]
        used = int.from_bytes(head[16:24], "big")
        checksum = head[32:48]
        start = position + 6 + int.from_bytes(data[position + 4: position + 6], "big")
        body = data[start: start + used]
        if checksum != bytes(16) and (len(body) < used
                                      or hashlib.md5(body).digest() != checksum):
            return index
        allocated = int.from_bytes(head[8:16], "big")
        index, position = index + 1, data.find(_BLOCK_MAGIC, start + allocated)
    return None


def verify_digest(path: str | os.PathLike) -> str | None:
    """The digest of the file ``path`` (``sha256:`` and 64 hexadecimal digits) after
    checking it against the file's bytes, or None for a file without a digest (older
    versions, other writers); `SolutionFileError` ("the file was changed after it was
    written") for a mismatch. Only bytes are read: nothing of a changed file is parsed.

    Examples
    --------
    >>> import numpy as np
    >>> from specutils_colorcal.solution.integrity import write_tree
    >>> from specutils_colorcal.solution.digest import verify_digest
    >>> path = getfixture("tmp_path") / "tree.asdf"
    >>> write_tree({"x": np.arange(3.0)}, path, digest=True)
    >>> verify_digest(path)[:7]
    'sha256:'
    >>> data = bytearray(path.read_bytes())
    >>> data[-30] ^= 1
    >>> _ = path.write_bytes(bytes(data))
    >>> verify_digest(path)
    Traceback (most recent call last):
    ...
    specutils_colorcal.exceptions.SolutionFileError: ...tree.asdf: the file was changed \
after it was written (its bytes no longer match its digest: edited, damaged or \
truncated)...
    """
    path = Path(path)
    with open(path, "rb") as fh:
        data = fh.read()
    lines = _lines(data)
    if not lines:
        return None
    if len(lines) > 1:
        raise _changed(path, f"{len(lines)} digest lines where the package writes one")
    if _hash(data, lines[0]) != lines[0].group(1).decode():
        block = _damaged_block(data)
        raise _changed(path, "its bytes no longer match its digest: edited, damaged or "
                             "truncated" if block is None else
                       f"its data block {block} does not match its checksum: damaged")
    return _PREFIX + lines[0].group(1).decode()


def check_tree_digest(path: str | os.PathLike, tree: dict, found: str | None) -> None:
    """Refuse a tree whose ``digest`` is not the one `verify_digest` found in its text
    (`SolutionFileError`)."""
    value = tree.get(DIGEST_KEY)
    if value != found:
        raise _changed(Path(path), f"the tree's digest {str(value)[:80]!r} is not the "
                                   "line the package writes")
