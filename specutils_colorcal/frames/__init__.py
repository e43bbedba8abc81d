"""Frames: reading, writing and reducing the exposures of a camera.

=================  ==============================================================
``io``             FITS with ``BAYERPAT`` and DSLR raw files in, FITS out
``monochrome``     frames of a monochrome sensor (sequential-filter mode)
``reduce``         bias, dark, flat, pedestal, bad-pixel masks (ccdproc semantics)
``calibration``    bias/dark/flat/mask files, read once and reduced per frame
``partial``        the rows around the trace only, for large frames
=================  ==============================================================

The names below are the public ones; each lives in one module.
"""

from .calibration import read_mask, read_reduced_frame
from .io import fits_frame_shape, read_bayer_frame, write_bayer_frame
from .monochrome import read_filter_frame
from .partial import read_for_fit
from .reduce import bad_pixel_mask, reduce_frame, remove_pedestal

__all__ = ["read_bayer_frame", "write_bayer_frame", "read_filter_frame", "fits_frame_shape",
           "reduce_frame", "remove_pedestal", "bad_pixel_mask", "read_mask",
           "read_reduced_frame", "read_for_fit"]
