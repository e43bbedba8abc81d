"""A ccdproc reduction of simulated colour-camera files with the Bayer steps.

Bias, dark, flat and science frames are written as a camera would (uint16 FITS,
BOTTOM-UP rows, a Bayer offset, IMAGETYP), found with ``ImageFileCollection``, read
with `read_bayer_frame`, combined with ``Combiner``, reduced with ``subtract_bias``,
``subtract_dark`` and `flat_correct_bayer`, then split into colour planes.
"""

import astropy.units as u
import numpy as np
import pytest
from ccdproc import Combiner, ImageFileCollection, subtract_bias, subtract_dark

from specutils_colorcal.bayer import color_mask, flat_correct_bayer, split_bayer
from specutils_colorcal.frames.io import read_bayer_frame, write_bayer_frame

from _bayer_helpers import header_twin, write_camera_fits

SHAPE = (31, 64)           # odd row count: the bottom-up flip keeps the pattern
PATTERN = "GRBG"           # top-down pattern at data[0, 0]
RESPONSE = {"R": 0.55, "G1": 1.0, "G2": 0.98, "B": 0.35}   # science colour response
LAMP = {"R": 1.6, "G1": 1.0, "G2": 1.0, "B": 0.6}          # flat lamp colour
BIAS, DARK_RATE, READ = 1000.0, 0.5, 5.0


def _per_color(values):
    out = np.zeros(SHAPE)
    for color, value in values.items():
        out[color_mask(PATTERN, SHAPE, color)] = value
    return out


def _truth(prnu_level, seed=11):
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:SHAPE[0], 0:SHAPE[1]]
    vignette = 1 - 0.08 * ((x - 32) / 32) ** 2 - 0.05 * ((y - 15) / 15) ** 2
    prnu = 1 + prnu_level * rng.standard_normal(SHAPE)
    spectrum = 0.6 + 0.4 * np.sin(x / 9.0)          # a smooth continuum along x
    science = 40000 * spectrum * _per_color(RESPONSE) * vignette * prnu
    flat = 30000 * _per_color(LAMP) * vignette * prnu
    bias_pattern = BIAS + 3 * rng.standard_normal(SHAPE[1])[None, :]
    return {"science": science, "flat": flat, "bias": bias_pattern,
            "sky": 40000 * spectrum * _per_color(RESPONSE)}  # what a perfect flat leaves


def _write_frames(directory, truth, seed=5):
    """Camera files: uint16, BOTTOM-UP with XBAYROFF = 1, each with its IMAGETYP."""
    rng = np.random.default_rng(seed)
    header_pattern = header_twin(PATTERN, 0, 1)

    def frame(name, imagetyp, exptime, signal):
        counts = truth["bias"] + DARK_RATE * exptime + signal
        noisy = counts + rng.normal(0, 1, SHAPE) * np.sqrt(READ**2 + signal)
        data = np.clip(np.round(noisy), 0, 65535).astype(np.uint16)
        write_camera_fits(directory / name, data[::-1], BAYERPAT=header_pattern, XBAYROFF=1,
                          ROWORDER="BOTTOM-UP", IMAGETYP=imagetyp, EXPTIME=exptime,
                          GAIN=1.0, RDNOISE=READ, BUNIT="adu")

    for i in range(4):
        frame(f"bias_{i}.fits", "Bias Frame", 0.0, 0.0)
        frame(f"dark_{i}.fits", "Dark Frame", 60.0, 0.0)
    for i in range(6):
        frame(f"flat_{i}.fits", "Flat Field", 2.0, truth["flat"])
    frame("light_0.fits", "Light Frame", 60.0, truth["science"])


def _combine(frames, how):
    combiner = Combiner(frames)
    combined = combiner.average_combine() if how == "average" else combiner.median_combine()
    combined.meta = frames[0].meta.copy()
    return combined


def _reduce(directory):
    """(flat-corrected, bias- and dark-subtracted only) science frames."""
    collection = ImageFileCollection(directory)
    files = {kind: collection.files_filtered(imagetyp=kind, include_path=True)
             for kind in ("Bias Frame", "Dark Frame", "Flat Field", "Light Frame")}
    bias = _combine([read_bayer_frame(f) for f in files["Bias Frame"]], "average")
    darks = [subtract_bias(read_bayer_frame(f), bias) for f in files["Dark Frame"]]
    dark = _combine(darks, "median")
    kw = {"exposure_time": "EXPTIME", "exposure_unit": u.s, "scale": True}
    flats = [subtract_dark(subtract_bias(read_bayer_frame(f), bias), dark, **kw)
             for f in files["Flat Field"]]
    flat = _combine(flats, "average")
    (light,) = files["Light Frame"]
    science = subtract_dark(subtract_bias(read_bayer_frame(light), bias), dark, **kw)
    return flat_correct_bayer(science, flat), science


def _residual_scatter(reduced, truth):
    """Pixel scatter of reduced / ideal, each colour plane scaled to its median."""
    ratio = reduced.data / truth["sky"]
    scatter = []
    for color in RESPONSE:
        where = color_mask(PATTERN, SHAPE, color)
        plane = ratio[where]
        scatter.append(plane / np.median(plane) - 1)
    return float(np.std(np.concatenate(scatter)))


@pytest.fixture(scope="module")
def reductions(tmp_path_factory):
    out = {}
    for level in (0.0, 0.01):
        directory = tmp_path_factory.mktemp(f"prnu{level}")
        truth = _truth(level)
        _write_frames(directory, truth)
        reduced, unflat = _reduce(directory)
        out[level] = (truth, reduced, unflat)
    return out


def test_pipeline_keeps_pattern_colour_response_and_provenance(reductions, tmp_path):
    truth, reduced, _ = reductions[0.01]
    assert reduced.data.dtype == np.float64
    assert reduced.meta["BAYERPAT"] == PATTERN and reduced.meta["ROWORDER"] == "TOP-DOWN"
    for key in ("SUBBIAS", "SUBDARK", "BAYFLAT"):
        assert key in reduced.meta
    # the science frame's colour response survives: every plane has the same
    # reduced / truth level (the flat lamp's colour does not leak in)
    levels = {}
    for color in RESPONSE:
        where = color_mask(PATTERN, SHAPE, color)
        levels[color] = np.median(reduced.data[where] / truth["sky"][where])
    assert max(levels.values()) / min(levels.values()) == pytest.approx(1, abs=0.005)
    planes = split_bayer(reduced)
    for color, plane in planes.items():
        assert plane.meta["CFAPAT"] == PATTERN
        assert plane.meta["CFACOLOR"] == color
    # the result is FITS-ready (short keys) and reads back
    back = read_bayer_frame(write_bayer_frame(reduced, tmp_path / "reduced.fits"))
    np.testing.assert_array_equal(back.data, reduced.data)
    assert back.meta["BAYERPAT"] == PATTERN


def test_flat_brings_prnu_frame_back_to_the_no_prnu_precision(reductions):
    truth0, flat0, _ = reductions[0.0]
    truth1, flat1, unflat1 = reductions[0.01]
    clean = _residual_scatter(flat0, truth0)
    corrected = _residual_scatter(flat1, truth1)
    uncorrected = _residual_scatter(unflat1, truth1)
    # with 1 % PRNU and the per-colour flat: within 10 % of the PRNU-free frame
    assert corrected == pytest.approx(clean, rel=0.10)
    # without the flat the PRNU (and vignetting) stays in: clearly worse
    assert uncorrected > 1.5 * corrected
