"""`deprecated_keywords`: the keyword arguments of an earlier release, checked and routed.

A public callable that kept an old keyword for one release takes it through
``**deprecated`` and hands it here with the table of old name -> new spelling: each one
known gives a `DeprecationWarning` naming the new spelling (attributed to the user's
line); any other name is a `TypeError` naming it, as Python's own (private).
"""

from __future__ import annotations

from collections.abc import Mapping

from .warn import warn

__all__ = ["deprecated_keywords"]


def deprecated_keywords(function: str, given: Mapping, spellings: Mapping[str, str]) -> dict:
    """The old keywords ``given`` to ``function``, each warned about; a `TypeError` for
    a name that ``spellings`` (old name -> new spelling) does not list.

    Examples
    --------
    >>> import warnings
    >>> from specutils_colorcal._utils.deprecation import deprecated_keywords
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     deprecated_keywords("f", {"old": 1}, {"old": "new=1"})
    {'old': 1}
    >>> print(caught[0].message)
    f(old=...) is deprecated and will be removed in the next release; use new=1
    >>> deprecated_keywords("f", {"typo": 1}, {"old": "new=1"})
    Traceback (most recent call last):
    ...
    TypeError: f() got an unexpected keyword argument 'typo'
    """
    for name in given:
        if name not in spellings:
            raise TypeError(f"{function}() got an unexpected keyword argument {name!r}")
    for name in given:
        warn(f"{function}({name}=...) is deprecated and will be removed in the next "
             f"release; use {spellings[name]}", DeprecationWarning)
    return dict(given)
