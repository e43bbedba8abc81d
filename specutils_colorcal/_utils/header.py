"""Reading and writing keywords of a frame's meta, Header or dict alike (private)."""

from __future__ import annotations

from astropy.io import fits

__all__ = ["keyword", "set_keyword", "delete_keyword", "meta_copy"]


def keyword(header, key: str):
    """Value of ``key`` in a Header or dict-like meta (case-insensitive), else None."""
    if isinstance(header, fits.Header):
        return header.get(key)
    for name in (key, key.lower()):
        if name in header:
            value = header[name]
            # dict meta written by ccdproc may hold (value, comment) tuples
            return value[0] if isinstance(value, tuple) else value
    return None


def set_keyword(meta, key: str, value, comment=None) -> None:
    """Set ``key`` (with ``comment`` when ``meta`` is a Header)."""
    if isinstance(meta, fits.Header) and comment is not None:
        meta[key] = (value, comment)
    else:
        meta[key] = value


def delete_keyword(meta, key: str) -> None:
    """Remove ``key`` (either case) if present."""
    for name in (key, key.lower()):
        if name in meta:
            del meta[name]


def meta_copy(meta):
    """A shallow copy of ``meta`` ({} for None)."""
    return meta.copy() if meta is not None else {}
