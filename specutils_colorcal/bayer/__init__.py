"""Colour-filter-array (Bayer) frames: the pattern algebra and ccdproc-style steps.

`specutils_colorcal.bayer.pattern` holds the algebra (patterns, header keywords, crops,
flips, transposes); `specutils_colorcal.bayer.steps` the steps on
`~astropy.nddata.CCDData` frames. Both are importable from here; the steps (and
ccdproc, whose logging they use) are imported at first use, so that code needing only
the algebra starts quickly.
"""

from importlib import import_module

from .pattern import (COLORS, PATTERNS, cfa_labels, color_mask, color_positions,
                      frame_pattern, pattern_after_crop, pattern_after_flip,
                      pattern_after_transpose, pattern_for_row_order, plane_origin,
                      resolve_pattern, validate_pattern)

_STEPS = ("parent_coordinates", "bayer_plane", "split_bayer", "merge_bayer",
          "flat_correct_bayer", "crop_bayer", "flip_bayer")

__all__ = [
    "PATTERNS", "COLORS", "validate_pattern", "cfa_labels", "pattern_after_crop",
    "pattern_after_flip", "pattern_after_transpose", "pattern_for_row_order",
    "resolve_pattern", "frame_pattern", "color_mask", "color_positions", "plane_origin",
    "parent_coordinates", "bayer_plane", "split_bayer", "merge_bayer", "flat_correct_bayer",
    "crop_bayer", "flip_bayer",
]


def __getattr__(name):
    if name in _STEPS:
        value = getattr(import_module(".steps", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
