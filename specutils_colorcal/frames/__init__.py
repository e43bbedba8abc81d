"""Frames: reading, writing and reducing the exposures of a camera.

=================  ==============================================================
``reading``        the reading core every reader shares: path checks, the FITS
                   image (truncation refused, rows read in blocks), one set of errors
``io``             colour-camera frames in and out: FITS with ``BAYERPAT``, DSLR raw
``raw``            DSLR raw files through rawpy
``monochrome``     frames of a monochrome sensor (sequential-filter mode)
``reduce``         bias, dark, flat, pedestal, bad-pixel masks (ccdproc semantics)
``calibration``    bias/dark/flat/mask files, read once and reduced per frame
``cache``          the calibration-file cache: bounded in bytes, clearable
``partial``        the rows around the trace only, for large frames
``ser``            SER videos (colour planetary cameras), memory-mapped
``stack``          registered co-adds of short exposures (frames or a SER video)
=================  ==============================================================

The names below are the public ones; each lives in one module.
"""

from .cache import cache_info, clear_cache, set_cache_limit
from .calibration import read_mask, read_reduced_frame
from .io import fits_frame_shape, read_bayer_frame, write_bayer_frame
from .monochrome import read_filter_frame
from .partial import read_for_fit
from .reduce import bad_pixel_mask, reduce_frame, remove_pedestal
from .ser import SerVideo, read_ser, write_ser
from .stack import StackResult, stack_frames

__all__ = ["read_bayer_frame", "write_bayer_frame", "read_filter_frame", "fits_frame_shape",
           "reduce_frame", "remove_pedestal", "bad_pixel_mask", "read_mask",
           "read_reduced_frame", "read_for_fit", "clear_cache", "cache_info",
           "set_cache_limit", "SerVideo", "read_ser", "write_ser", "stack_frames",
           "StackResult"]
