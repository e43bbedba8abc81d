"""One parser per kind of command-line value, shared by every subcommand, and the
options' one vocabulary (`add_option`: a name and the old spellings it replaces).

Each parser is an argparse ``type``: it checks the text where it enters and returns
the value (a number, a `~astropy.units.Quantity`, a `slice`, a list), or raises
`argparse.ArgumentTypeError` saying what to give; argparse names the option
(``colorcal: error: sensors predict: argument --fill: 2: give a fraction in (0, 1]``,
exit status 2). An old spelling of an option still works for one release and warns
(`deprecated_spellings`, issued by the command run).
"""

from __future__ import annotations

import argparse
import math

__all__ = ["positive_length", "wavelength_pair", "fraction", "bit_depth", "seed",
           "name_list", "positive_number", "non_negative_number", "positive_velocity",
           "lamp_temperature", "row_range", "row_count", "position_degree", "add_option",
           "deprecated_spellings", "MAX_BITS", "MAX_SEED", "MAX_POSITION_DEGREE"]

#: Largest ADC bit depth: counts are exact in a float32 FITS image up to 2**24.
MAX_BITS = 24
#: Highest power of the position a sensor's position term takes from the command line
#: (a smooth shift across the chip: two or three pairs constrain a quadratic).
MAX_POSITION_DEGREE = 4
#: Largest seed numpy's generators take from the command line (unsigned 32 bit).
MAX_SEED = 2**32 - 1

_Bad = argparse.ArgumentTypeError

# Uses of an old spelling in the command line being parsed (issued by the run).
_DEPRECATED: list[str] = []


def _number(text: str, what: str, example: str) -> float:
    try:
        value = float(str(text).strip())
    except ValueError:
        raise _Bad(f"{text!r}: give {what}, e.g. {example}") from None
    if not math.isfinite(value):
        raise _Bad(f"{text}: give {what} (a finite number), e.g. {example}")
    return value


def _integer(text: str, what: str, example: str) -> int:
    try:
        return int(str(text).strip())
    except ValueError:
        raise _Bad(f"{text!r}: give {what} (a whole number), e.g. {example}") from None


def positive_number(text: str) -> float:
    """A finite number > 0 (a full well, a threshold, an exposure count).

    Examples
    --------
    >>> positive_number("6e4")
    60000.0
    """
    value = _number(text, "a positive number", "60000")
    if value <= 0:
        raise _Bad(f"{text}: give a positive number, e.g. 60000")
    return value


def non_negative_number(text: str) -> float:
    """A finite number >= 0 (a read noise)."""
    value = _number(text, "a number >= 0", "30")
    if value < 0:
        raise _Bad(f"{text}: give a number >= 0, e.g. 30")
    return value


def fraction(text: str) -> float:
    """A fraction in (0, 1] (``--fill``: brightest pixel / full well).

    Examples
    --------
    >>> fraction("0.9")
    0.9
    """
    value = _number(text, "a fraction in (0, 1]", "0.9")
    if not 0 < value <= 1:
        raise _Bad(f"{text}: give a fraction in (0, 1], e.g. 0.9")
    return value


def bit_depth(text: str) -> int:
    """An ADC bit depth, 1 .. `MAX_BITS`."""
    value = _integer(text, "a bit depth", "14")
    if not 1 <= value <= MAX_BITS:
        raise _Bad(f"{value}: give an ADC bit depth in 1 .. {MAX_BITS} (counts above "
                   f"2**{MAX_BITS} are not exact in a FITS image), e.g. 14")
    return value


def seed(text: str) -> int:
    """A random seed, 0 .. `MAX_SEED`."""
    value = _integer(text, "a seed", "1")
    if not 0 <= value <= MAX_SEED:
        raise _Bad(f"{value}: give a seed in 0 .. {MAX_SEED}, e.g. 1")
    return value


def name_list(text: str) -> list[str]:
    """A non-empty comma-separated list of names (``--sensors a,b``)."""
    names = [n.strip() for n in str(text).split(",") if n.strip()]
    if not names:
        raise _Bad(f"{text!r}: give one name or more, comma-separated, e.g. "
                   "sony-ilce-7m3,kai11002-like")
    return names


def _quantity(text, unit, what: str, example: str):
    import astropy.units as u

    try:
        q = u.Quantity(str(text).strip())
    except (TypeError, ValueError):
        raise _Bad(f"{text!r}: give {what}, e.g. {example}") from None
    if q.unit == u.dimensionless_unscaled:
        q = q.value * unit
    try:
        q = q.to(unit, equivalencies=u.temperature())
    except u.UnitConversionError:
        raise _Bad(f"{text!r}: unit {q.unit} is not convertible to {unit}; give "
                   f"{what}, e.g. {example}") from None
    if not q.isscalar or not math.isfinite(q.value) or q.value <= 0:
        raise _Bad(f"{text}: give {what} (finite, > 0), e.g. {example}")
    return q


def positive_length(text: str):
    """A wavelength interval > 0, in Å unless a unit is given (``50``, ``5nm``).

    Examples
    --------
    >>> positive_length("5nm")
    <Quantity 50. Angstrom>
    """
    import astropy.units as u

    return _quantity(text, u.AA, "a positive length in Angstrom", "50")


def positive_velocity(text: str):
    """A velocity > 0, in km/s unless a unit is given."""
    import astropy.units as u

    q = _quantity(text, u.km / u.s, "a positive velocity in km/s", "500")
    if q > 299792.458 * u.km / u.s:
        raise _Bad(f"{text}: give a velocity below the speed of light, e.g. 500")
    return q


def lamp_temperature(text: str):
    """A blackbody temperature, 500 .. 50000 K (``3200K``, ``3200``)."""
    import astropy.units as u

    q = _quantity(text, u.K, "a lamp temperature", "3200K")
    if not 500 <= q.value <= 50000:
        raise _Bad(f"{text}: give a lamp temperature in 500 .. 50000 K, e.g. 3200K")
    return q


def wavelength_pair(text: str):
    """Two different positive wavelengths in Å, ``L0,L1`` (first and last pixel).

    Examples
    --------
    >>> wavelength_pair("4700,7000")
    <Quantity [4700., 7000.] Angstrom>
    """
    import astropy.units as u

    try:
        parts = [float(p) for p in str(text).replace(" ", "").split(",")]
    except ValueError:
        parts = []
    if len(parts) != 2 or parts[0] == parts[1] or not all(0 < p < 1e7 for p in parts):
        raise _Bad(f"{text!r}: give two different positive wavelengths in Angstrom "
                   "(first and last pixel), e.g. 4700,7000")
    return parts * u.AA


def row_range(text: str) -> slice:
    """A range ``A:B`` of cross-dispersion indices (either end may be left out)."""
    try:
        start, stop = str(text).split(":")
        out = slice(int(start) if start.strip() else None, int(stop) if stop.strip() else None)
    except ValueError:
        raise _Bad(f"{text!r}: give a range A:B of cross-dispersion indices, "
                   "e.g. 100:164") from None
    if (out.start is not None and out.start < 0) or (out.stop is not None and out.stop < 0) \
            or (None not in (out.start, out.stop) and out.stop <= out.start):
        raise _Bad(f"{text!r}: give a range A:B with 0 <= A < B, e.g. 100:164")
    return out


def row_count(text: str) -> int:
    """The number of rows of a range ``A:B`` (B - A; ``--rows`` of the planner and of
    ``simulate-frame``). A bare count ``N``, the old spelling, is read as ``0:N`` and
    warns."""
    if ":" not in str(text):
        n = _integer(text, "a range of rows A:B", "0:16")
        _DEPRECATED.append(f"--rows {n} (a count) is deprecated and will be removed in the "
                           f"next release; give the range --rows 0:{n}")
        text = f"0:{n}"
    rows = row_range(text)
    if rows.start is None or rows.stop is None:
        raise _Bad(f"{text!r}: give both ends of the range A:B, e.g. 0:16")
    return rows.stop - rows.start


def position_degree(text: str) -> int:
    """The highest power of the position in a sensor's position term, 1 ..
    `MAX_POSITION_DEGREE`.

    Examples
    --------
    >>> position_degree("2")
    2
    """
    value = _integer(text, "a degree", "2")
    if not 1 <= value <= MAX_POSITION_DEGREE:
        raise _Bad(f"{value}: give a degree in 1 .. {MAX_POSITION_DEGREE} (the highest "
                   "power of the position across the chip), e.g. 2")
    return value


class _OldSpelling(argparse.Action):
    """An old spelling of an option: stores as the new one and records a warning."""

    def __init__(self, option_strings, dest, *, new: str, **kwargs):
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        _DEPRECATED.append(f"{option_string} is deprecated and will be removed in the next "
                           f"release; use {self.new}")
        setattr(namespace, self.dest, values)


def add_option(parser, name: str, *, old=(), required: bool = False, **kwargs):
    """``parser.add_argument(name, **kwargs)`` with the old spellings ``old`` of the
    option as hidden aliases that warn. A required option with old spellings is
    checked after parsing (`Parser` of `specutils_colorcal.cli._common`), so that an
    old spelling satisfies it."""
    dest = kwargs.pop("dest", name.lstrip("-").replace("-", "_"))
    if required and old:
        parser.__dict__.setdefault("_required_options", []).append((dest, name))
        kwargs.setdefault("default", None)
        required = False
    action = parser.add_argument(name, dest=dest, required=required, **kwargs)
    for spelling in old:
        parser.add_argument(spelling, dest=dest, action=_OldSpelling, new=name,
                            type=kwargs.get("type"), metavar=kwargs.get("metavar"),
                            default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    return action


def deprecated_spellings(*, clear: bool = True) -> list[str]:
    """The warnings of old spellings met since the last call (cleared unless asked)."""
    out = list(_DEPRECATED)
    if clear:
        _DEPRECATED.clear()
    return out
