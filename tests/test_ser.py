"""SER videos: the header, the four Bayer ColorIDs, 8 and 16 bits, the byte order decided
from the data (the header flag written either way), timestamps, frame selection, the
memory map, and the files refused (mono, CMY, RGB, truncated, not SER)."""

import struct

import astropy.units as u
import numpy as np
import pytest
from astropy.time import Time

from specutils_colorcal.exceptions import FrameError
from specutils_colorcal.frames import read_bayer_frame
from specutils_colorcal.frames.ser import (HEADER_BYTES, SerVideo, frame_selection, is_ser,
                                           read_ser, ticks_to_time, time_to_ticks, write_ser)

PATTERNS = ("RGGB", "GRBG", "GBRG", "BGGR")


def _video(n=4, shape=(24, 40), *, bits=16, seed=0, low=200, high=None):
    """Frames like a camera's: a smooth background, a trace, shot-like noise."""
    rng = np.random.default_rng(seed)
    top = 2**bits - 1 if high is None else high
    rows, cols = np.mgrid[0:shape[0], 0:shape[1]]
    base = low + (top - low) * (0.1 + 0.8 * np.exp(-0.5 * ((rows - shape[0] / 2) / 4) ** 2)
                                * (0.5 + 0.5 * cols / shape[1]))
    frames = base[None] + rng.normal(0, 0.01 * (top - low) + 1, (n,) + shape)
    return np.clip(np.rint(frames), 0, 2**bits - 1).astype(np.uint16 if bits > 8
                                                           else np.uint8)


def _set(path, offset, value):
    with open(path, "r+b") as stream:
        stream.seek(offset)
        stream.write(struct.pack("<i", value))


@pytest.mark.parametrize("pattern", PATTERNS)
@pytest.mark.parametrize("bits", [8, 12, 16])
@pytest.mark.parametrize("byteorder", ["little", "big"])
@pytest.mark.parametrize("flag", ["convention", "specification"])
def test_every_bayer_id_depth_and_byte_order_reads_back(tmp_path, pattern, bits, byteorder,
                                                        flag):
    """Whatever the LittleEndian flag says (0 for little-endian as capture programs write
    it, or 1 as the specification's text has it), the pixels come back as written."""
    cube = _video(bits=bits, seed=bits)
    endian = None if flag == "convention" else int(byteorder == "little")
    path = write_ser(tmp_path / "v.ser", cube, pattern=pattern, bit_depth=bits,
                     byteorder=byteorder, endian_flag=endian)
    with read_ser(path) as video:
        assert video.pattern == pattern and video.bit_depth == bits
        assert video.byteorder == (byteorder if bits > 8 else "little")
        for i in range(len(cube)):
            ccd = video.frame(i)
            np.testing.assert_array_equal(ccd.data, cube[i])
            assert ccd.data.dtype == np.float64
            assert ccd.meta["BAYERPAT"] == pattern and ccd.meta["FRAMENUM"] == i
            assert ccd.meta["SATURATE"] == 2**bits - 1 and str(ccd.unit) == "adu"
        assert any("read_ser" in str(h) and "endian" in str(h) or "8-bit" in str(h)
                   for h in ccd.meta["HISTORY"])


def test_a_full_16_bit_range_is_told_by_its_smooth_high_bytes(tmp_path):
    """Depth 16: no reading exceeds the depth; the smooth high bytes decide."""
    cube = _video(bits=16, low=1000, high=60000, seed=3)
    for byteorder in ("little", "big"):
        path = write_ser(tmp_path / f"{byteorder}.ser", cube, bit_depth=16,
                         byteorder=byteorder, endian_flag=int(byteorder == "little"))
        with read_ser(path) as video:
            assert video.byteorder == byteorder
            assert "smoothly" in video.byteorder_reason
            np.testing.assert_array_equal(video.frame(1).data, cube[1])


def test_left_aligned_12_bit_data_are_read_and_saturate_at_the_word_top(tmp_path):
    """12-bit values shifted into the top of the words (multiples of 16) declared as 12
    bits: both readings exceed 12 bits, the high bytes decide; SATURATE is 65535."""
    cube = (_video(bits=12, seed=4).astype(np.uint32) * 16).astype(np.uint16)
    path = write_ser(tmp_path / "v.ser", cube, bit_depth=16, byteorder="big")
    with open(path, "r+b") as stream:  # declare 12 bits
        stream.seek(34)
        stream.write(struct.pack("<i", 12))
    with read_ser(path) as video:
        assert video.byteorder == "big"
        ccd = video.frame(0)
        np.testing.assert_array_equal(ccd.data, cube[0])
        assert ccd.meta["SATURATE"] == 65535


def test_a_constant_video_falls_back_on_the_flag_as_programs_write_it(tmp_path):
    cube = np.full((2, 8, 8), 300, np.uint16)
    path = write_ser(tmp_path / "v.ser", cube, bit_depth=16, byteorder="big")  # flag 1
    with read_ser(path) as video:
        assert video.byteorder == "big" and "LittleEndian = 1" in video.byteorder_reason
        assert video.frame(0).data[0, 0] == 300
    with read_ser(path, byteorder="little") as video:  # the caller's word wins
        assert video.frame(0).data[0, 0] == struct.unpack("<H", struct.pack(">H", 300))[0]
    with pytest.raises(ValueError, match="byteorder"):
        read_ser(path, byteorder="native")


@pytest.mark.parametrize("color_id, name", [(0, "MONO"), (16, "BAYER_CYYM"),
                                            (19, "BAYER_MYYC"), (100, "RGB"), (101, "BGR")])
def test_non_bayer_color_ids_are_refused_naming_the_id(tmp_path, color_id, name):
    path = write_ser(tmp_path / "v.ser", _video(n=1, bits=8), bit_depth=8)
    _set(path, 18, color_id)
    with pytest.raises(FrameError, match=rf"ColorID {color_id} \({name}\) is .*ColorID 8-11"):
        SerVideo(path)


def test_a_colour_camera_saved_as_mono_is_read_with_the_pattern_given(tmp_path):
    cube = _video(n=2, bits=8)
    path = write_ser(tmp_path / "v.ser", cube, bit_depth=8)
    _set(path, 18, 0)
    with pytest.raises(FrameError, match="give its pattern"):
        SerVideo(path)
    with read_ser(path, keywords={"BAYERPAT": "GBRG"}) as video:
        assert video.pattern == "GBRG" and video.frame(0).meta["BAYERPAT"] == "GBRG"


def test_an_unknown_color_id_and_a_bad_depth_are_refused(tmp_path):
    path = write_ser(tmp_path / "v.ser", _video(n=1, bits=8), bit_depth=8)
    _set(path, 18, 5)
    with pytest.raises(FrameError, match="ColorID 5 is not a SER colour ID"):
        SerVideo(path)
    _set(path, 18, 8)
    _set(path, 34, 24)
    with pytest.raises(FrameError, match="PixelDepthPerPlane = 24"):
        SerVideo(path)


def test_a_truncated_video_is_refused_with_its_frame_counts(tmp_path):
    cube = _video(n=10, shape=(8, 10))
    path = write_ser(tmp_path / "v.ser", cube)
    frame_bytes = 8 * 10 * 2
    with open(path, "r+b") as stream:
        stream.truncate(HEADER_BYTES + 7 * frame_bytes + frame_bytes // 2)
    with pytest.raises(FrameError, match=r"truncated: its header declares 10 frames of 10 x 8 "
                                         r"x 2 bytes, the file holds 7 whole frames"):
        SerVideo(path)
    _set(path, 38, 0)
    with pytest.raises(FrameError, match="declares 0 frames"):
        SerVideo(path)


def test_not_a_ser_file(tmp_path):
    path = tmp_path / "v.ser"
    path.write_bytes(b"SIMPLE  =" + bytes(400))
    with pytest.raises(FrameError, match="not a SER video"):
        SerVideo(path)
    with pytest.raises(FileNotFoundError):
        SerVideo(tmp_path / "missing.ser")


def test_timestamps_give_each_frame_its_date(tmp_path):
    times = Time("2024-03-01T21:30:00.1234567", scale="utc") + np.arange(3) * 0.25 * u.s
    path = write_ser(tmp_path / "v.ser", _video(n=3), timestamps=times,
                     instrument="ZWO ASI183MC", telescope="C8 + Alpy 600", observer="A. B.")
    with read_ser(path) as video:
        assert video.timestamps is not None and len(video.timestamps) == 3
        for i in range(3):
            meta = video.frame(i).meta
            assert abs((Time(meta["DATE-OBS"]) - times[i]).sec) < 1e-6
            assert meta["MJD-OBS"] == pytest.approx(times[i].mjd, abs=1e-10)
        assert meta["INSTRUME"] == "ZWO ASI183MC" and meta["TELESCOP"] == "C8 + Alpy 600"
        assert meta["OBSERVER"] == "A. B."


def test_without_a_trailer_every_frame_has_the_header_date(tmp_path):
    start = Time("2023-11-05T03:04:05", scale="utc")
    path = write_ser(tmp_path / "v.ser", _video(n=2), start_time=start)
    with read_ser(path) as video:
        assert video.timestamps is None
        dates = {video.frame(i).meta["DATE-OBS"] for i in range(2)}
        assert len(dates) == 1 and abs((Time(dates.pop()) - start).sec) < 1e-6
    path = write_ser(tmp_path / "none.ser", _video(n=2))
    with read_ser(path) as video:
        assert "DATE-OBS" not in video.frame(0).meta


def test_ticks_round_trip_to_100_ns():
    t = Time(["2001-01-01T00:00:00", "2020-06-30T23:59:59.9999999"], scale="utc")
    ticks = time_to_ticks(t)
    assert np.all(np.abs((ticks_to_time(ticks) - t).sec) < 2e-7)
    assert ticks_to_time(np.zeros(3, np.int64)) is None


def test_frame_selection():
    assert frame_selection("10:200", 500) == range(10, 200)
    assert frame_selection(slice(None, None, 100), 500) == range(0, 500, 100)
    assert frame_selection(None, 3) == range(3)
    with pytest.raises(ValueError, match="selects none of its 5 frames"):
        frame_selection("10:20", 5)
    with pytest.raises(ValueError, match="START:STOP"):
        frame_selection("ten", 5)
    with pytest.raises(TypeError):
        frame_selection(3, 5)


def test_frames_are_memory_mapped_and_read_one_at_a_time(tmp_path):
    cube = _video(n=6)
    path = write_ser(tmp_path / "v.ser", cube)
    with read_ser(path, keywords={"GAIN": 1.5, "RDNOISE": 3.0}) as video:
        raw = video.data(4)
        assert isinstance(raw, np.memmap) and not raw.flags.writeable
        np.testing.assert_array_equal(raw, cube[4])
        frames = list(video.frames("1:6:2"))
        assert [f.meta["FRAMENUM"] for f in frames] == [1, 3, 5]
        assert frames[0].meta["GAIN"] == 1.5 and frames[0].meta["RDNOISE"] == 3.0
        part = video.frame(2, rows=slice(4, 10))
        np.testing.assert_array_equal(part.data, cube[2, 4:10])
        assert part.meta["CROPY0"] == 4
        with pytest.raises(IndexError, match="has 6 frames"):
            video.frame(6)
        with pytest.raises(ValueError, match="even row"):
            video.frame(0, rows=slice(3, 9))


def test_a_video_is_not_one_frame_for_read_bayer_frame(tmp_path):
    path = write_ser(tmp_path / "v.ser", _video(n=2))
    assert is_ser(path)
    copy = tmp_path / "v.bin"
    copy.write_bytes(path.read_bytes())
    assert is_ser(copy)  # by its first bytes
    with pytest.raises(FrameError, match="a SER video, not one frame"):
        read_bayer_frame(path)


def test_write_ser_refuses_what_it_cannot_write(tmp_path):
    with pytest.raises(ValueError, match="more than 8 bits"):
        write_ser(tmp_path / "a.ser", np.full((1, 4, 4), 300, np.uint16), bit_depth=8)
    with pytest.raises(ValueError, match="shape"):
        write_ser(tmp_path / "a.ser", np.zeros((4, 4), np.uint16))
    with pytest.raises(ValueError, match="one timestamp per frame"):
        write_ser(tmp_path / "a.ser", np.zeros((2, 4, 4), np.uint16),
                  timestamps=Time(["2024-01-01T00:00:00"]))
