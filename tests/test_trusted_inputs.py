"""Input frames that can be trusted (issue 24): checksums, one exposure counted once,
resume that knows its inputs, header values checked with the keyword named, calibration
frames without BUNIT, and a batch that runs where its measured cost says."""

import shutil
from pathlib import Path

import numpy as np
import pytest
from astropy.io import fits

from specutils_colorcal.batch import calibrate_files
from specutils_colorcal.cli import EXIT_OK, EXIT_USAGE, main
from specutils_colorcal.exceptions import FrameError
from specutils_colorcal.frames.calibration import read_reduced_frame
from specutils_colorcal.frames.io import read_bayer_frame, write_bayer_frame
from specutils_colorcal.simulate import linear_reference, simulate_bayer_frame

_CAL = ["--sensor", "kai11002-like", "--reference", "4700,7000"]


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _frames(directory: Path, sensor, n: int, *, seed: int = 0) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    return [write_bayer_frame(simulate_bayer_frame(sensor, linear_reference(400), n_rows=16,
                                                   seed=seed + i).ccd,
                              directory / f"frame{i}.fits") for i in range(n)]


def _calibrator(sensor):
    import astropy.units as u

    from specutils_colorcal import ColorFractionCalibrator

    return ColorFractionCalibrator(sensor, [4700, 7000] * u.AA)


def _with_header(src: Path, dst: Path, **cards) -> Path:
    """A copy of ``src`` with ``cards`` set (checksums removed: an edit on purpose)."""
    with fits.open(src) as hdul:
        for hdu in hdul:
            hdu.header.remove("CHECKSUM", ignore_missing=True)
            hdu.header.remove("DATASUM", ignore_missing=True)
        for key, value in cards.items():
            if value is None:
                hdul[0].header.remove(key, ignore_missing=True)
            else:
                hdul[0].header[key] = value
        hdul.writeto(dst)
    return dst


# ------------------------------------------------------------------ CHECKSUM / DATASUM
def test_a_flipped_bit_under_a_datasum_is_refused_naming_file_and_hdu(tmp_path, kai_sensor,
                                                                      capsys):
    path = _frames(tmp_path, kai_sensor, 1)[0]
    header = fits.getheader(path)
    assert "CHECKSUM" in header and "DATASUM" in header  # written with checksums
    with fits.open(path) as hdul:
        start = hdul[0].fileinfo()["datLoc"]
    damaged = tmp_path / "damaged.fits"
    data = bytearray(path.read_bytes())
    data[start + 1001] ^= 0x04  # one bit of one pixel
    damaged.write_bytes(bytes(data))
    assert not np.array_equal(fits.getdata(damaged), fits.getdata(path))
    with pytest.raises(FrameError, match=r"damaged\.fits: HDU 0 does not match its DATASUM"):
        read_bayer_frame(damaged)
    code, _, err = _run(capsys, "calibrate", damaged, *_CAL)
    assert code == EXIT_USAGE and "HDU 0 does not match its DATASUM" in err
    assert read_bayer_frame(path).shape == (16, 400)  # the intact file reads


def test_an_edited_header_under_a_checksum_is_refused(tmp_path, kai_sensor):
    path = _frames(tmp_path, kai_sensor, 1)[0]
    edited = tmp_path / "edited.fits"
    with fits.open(path) as hdul:
        hdul[0].header["GAIN"] = 0.5  # the stale CHECKSUM is kept
        hdul.writeto(edited)
    with pytest.raises(FrameError, match="HDU 0 does not match its CHECKSUM.*checksum=True"):
        read_bayer_frame(edited)


# ------------------------------------------------------------------ one exposure twice
@pytest.mark.parametrize("how", ["same path", "symlink", "copy"])
def test_the_same_exposure_twice_in_one_fit_is_refused_naming_both(tmp_path, kai_sensor,
                                                                   capsys, how):
    first = _frames(tmp_path, kai_sensor, 1)[0]
    if how == "same path":
        second = first
    elif how == "symlink":
        second = tmp_path / "link.fits"
        second.symlink_to(first)
    else:  # a copy with another header: the same pixels
        second = _with_header(first, tmp_path / "copy.fits", OBJECT="another name")
    code, out, err = _run(capsys, "calibrate", first, second, *_CAL)
    assert code == EXIT_USAGE and out == ""
    assert str(first) in err and str(second) in err and "once" in err


def test_badpix_refuses_one_dark_twice(tmp_path, kai_sensor, capsys):
    dark = _frames(tmp_path, kai_sensor, 1)[0]
    copy = tmp_path / "dark-copy.fits"
    shutil.copy(dark, copy)
    code, _, err = _run(capsys, "badpix", dark, copy, "--output", tmp_path / "mask.fits")
    assert code == EXIT_USAGE and "dark" in err and str(copy) in err and str(dark) in err
    assert not (tmp_path / "mask.fits").exists()


def test_a_batch_refuses_a_link_to_one_of_its_frames(tmp_path, kai_sensor):
    frames = _frames(tmp_path / "frames", kai_sensor, 2)
    link = tmp_path / "again.fits"
    link.symlink_to(frames[0])
    with pytest.raises(FrameError, match="again.fits is the same file as frame .*frame0"):
        calibrate_files([*frames, link], _calibrator(kai_sensor),
                        output_dir=tmp_path / "out", serial=True)
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------ resume
def test_resume_recalibrates_a_frame_exposed_again_under_its_name(tmp_path, kai_sensor):
    from specutils_colorcal import ColorWavelengthSolution

    frames = _frames(tmp_path / "frames", kai_sensor, 3)
    out = tmp_path / "out"
    first = calibrate_files(frames, _calibrator(kai_sensor), output_dir=out, serial=True)
    meta = ColorWavelengthSolution.read(first["solution"][1]).meta
    assert meta["input_size"] == frames[1].stat().st_size
    assert len(meta["input_sha256"]) == 64 and meta["input_mtime"].endswith("+00:00")
    # frame1 exposed again: the same name, new pixels
    write_bayer_frame(simulate_bayer_frame(kai_sensor, linear_reference(400), n_rows=16,
                                           seed=99).ccd, frames[1], overwrite=True)

    class Progress:
        def __init__(self):
            self.rows, self.notes = [], []

        def __call__(self, done, total, row):
            self.rows.append(Path(row["file"]).name)

        def note(self, text):
            self.notes.append(text)

    progress = Progress()
    again = calibrate_files(frames, _calibrator(kai_sensor), output_dir=out, serial=True,
                            resume=True, progress=progress)
    assert progress.rows == ["frame1.fits"]
    assert any("frame1.fits changed since it was calibrated" in n for n in progress.notes)
    assert again["zero_point"][1] != first["zero_point"][1]
    assert list(again["zero_point"][[0, 2]]) == list(first["zero_point"][[0, 2]])


# ------------------------------------------------------------------ header values
@pytest.mark.parametrize("cards, keyword", [
    ({"GAIN": 1e-300}, "GAIN"),
    ({"PEDESTAL": 1e30}, "PEDESTAL"),
    ({"PEDESTAL": 70000.0, "SATURATE": 65535.0}, "PEDESTAL"),
    ({"SATURATE": 1e-300}, "SATURATE"),
])
def test_implausible_header_values_are_refused_with_the_keyword_named(tmp_path, kai_sensor,
                                                                      capsys, cards, keyword):
    path = _with_header(_frames(tmp_path, kai_sensor, 1)[0], tmp_path / "bad.fits", **cards)
    with pytest.raises(FrameError, match=f"bad.fits HDU 0: keyword {keyword} = "):
        read_bayer_frame(path)
    code, _, err = _run(capsys, "calibrate", path, *_CAL)
    assert code == EXIT_USAGE and f"keyword {keyword} = " in err and "internal" not in err


def test_a_gain_given_on_the_command_line_replaces_a_bad_header_value(tmp_path, kai_sensor):
    path = _with_header(_frames(tmp_path, kai_sensor, 1)[0], tmp_path / "bad.fits",
                        GAIN=1e-300)
    frame = read_reduced_frame(path, keywords={"GAIN": 2.0})
    assert frame.meta["GAIN"] == 2.0


@pytest.mark.parametrize("frame_exptime, dark_exptime, named", [
    (0.0, 10.0, "the frame sci.fits has EXPTIME = 0.0"),
    (10.0, 0.0, "the dark dark.fits has EXPTIME = 0.0"),
])
def test_a_dark_is_not_scaled_by_a_zero_exposure(tmp_path, kai_sensor, frame_exptime,
                                                 dark_exptime, named):
    frame, other = _frames(tmp_path, kai_sensor, 2)
    science = _with_header(frame, tmp_path / "sci.fits", EXPTIME=frame_exptime)
    dark = _with_header(other, tmp_path / "dark.fits", EXPTIME=dark_exptime)
    with pytest.raises(FrameError, match=f"{named}.*EXPTIME > 0"):
        read_reduced_frame(science, dark=dark)


# ------------------------------------------------------------------ BUNIT
def test_calibration_frames_without_bunit_take_the_frames_unit_without_a_warning(
        tmp_path, kai_sensor):
    frame, one, two, three = _frames(tmp_path, kai_sensor, 4)
    science = _with_header(frame, tmp_path / "science.fits", EXPTIME=10.0)
    bias = _with_header(one, tmp_path / "bias.fits", BUNIT=None)
    dark = _with_header(two, tmp_path / "dark.fits", BUNIT=None, EXPTIME=10.0)
    flat = _with_header(three, tmp_path / "flat.fits", BUNIT=None)
    # filterwarnings=error: any warning fails the read
    reduced = read_reduced_frame(science, bias=bias, dark=dark, flat=flat)
    assert str(reduced.unit) == "adu"
    # the frame itself still says it once
    bare = _with_header(frame, tmp_path / "bare.fits", BUNIT=None)
    with pytest.warns(UserWarning, match="no BUNIT keyword") as caught:
        read_reduced_frame(bare, bias=bias)
    assert len([w for w in caught if "BUNIT" in str(w.message)]) == 1


# ------------------------------------------------------------------ serial or a cluster
def test_cluster_pays_compares_measured_time_with_start_up_and_free_cores():
    from specutils_colorcal.batch.plan import CLUSTER_OVERHEAD_S, cluster_pays

    # 1000 small frames on 2 idle cores: the cluster (it took 128.5 s against 183.6 s)
    assert cluster_pays(0.18, 998, n_workers=2, cores=2, load=1.0)[0]
    # ... and on 2 cores busy with other work, serial (216 s on Dask against 166 s)
    assert not cluster_pays(0.166, 998, n_workers=2, cores=2, load=3.0)[0]
    # the same on 8 idle cores: the cluster
    faster, serial, cluster = cluster_pays(0.166, 998, n_workers=8, cores=8, load=1.0)
    assert faster and serial == pytest.approx(0.166 * 998) and cluster < serial / 2
    # a busy machine: the free cores count, not the workers asked for
    assert not cluster_pays(0.166, 998, n_workers=8, cores=8, load=8.0)[0]
    # few frames never pay the start-up, however many cores
    assert not cluster_pays(1.0, CLUSTER_OVERHEAD_S / 2, n_workers=64, cores=64, load=0)[0]


def _cluster_here(monkeypatch) -> list:
    """Replace the batch's `Cluster` and `run_tasks` by fakes that run the tasks in this
    process; the list they return records ("start", kwargs), ("run", n), ("close",)."""
    import specutils_colorcal.batch.run as run

    events = []

    class FakeCluster:
        startup = 0.0
        client = object()

        def __init__(self, **kwargs):
            events.append(("start", kwargs))

        def close(self):
            events.append(("close",))

    def tasks_here(client, task, jobs, record, failed_row):
        events.append(("run", len(jobs)))
        for job in jobs:
            record(task(*job))

    monkeypatch.setattr(run, "Cluster", FakeCluster)
    monkeypatch.setattr(run, "run_tasks", tasks_here)
    return events


def test_the_default_batch_runs_here_or_on_a_cluster_by_measured_cost(tmp_path, kai_sensor,
                                                                      monkeypatch):
    import specutils_colorcal.batch.plan as plan

    frames = _frames(tmp_path / "frames", kai_sensor, 4)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    events = _cluster_here(monkeypatch)
    notes = []
    progress = type("P", (), {"__call__": lambda self, *a: None,
                              "note": lambda self, text: notes.append(text)})()
    measured = []

    def pays(seconds, remaining, **kwargs):
        measured.append((seconds, remaining))
        return verdict, 10.0, 5.0

    monkeypatch.setattr(plan, "cluster_pays", pays)
    for verdict, expected in ((False, []), (True, [{"client": None, "n_workers": None}])):
        events.clear()
        summary = calibrate_files(frames, _calibrator(kai_sensor), output_dir=tmp_path / "o",
                                  serial="auto", overwrite=True, progress=progress)
        assert list(summary["status"]) == ["ok"] * 4
        assert [e[1] for e in events if e[0] == "start"] == expected
        seconds, remaining = measured[-1]
        assert remaining == 2 and seconds == pytest.approx(min(summary["elapsed"][:2]))
        where = "a local Dask cluster" if verdict else "this process"
        assert f"the other 2 in {where}" in notes[-1]
    with pytest.raises(ValueError, match="serial must be True, False or 'auto'"):
        calibrate_files(frames, _calibrator(kai_sensor), output_dir=tmp_path / "o",
                        serial="yes", overwrite=True)


def test_the_batch_command_measures_by_default(tmp_path, kai_sensor, capsys, monkeypatch):
    import specutils_colorcal.batch.run as run

    def no_cluster(*args, **kwargs):  # pragma: no cover - the failure this test catches
        raise AssertionError("a cluster was started for three small frames")

    monkeypatch.setattr(run, "Cluster", no_cluster)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    frames = _frames(tmp_path / "frames", kai_sensor, 3)
    code, _, err = _run(capsys, "batch", *frames, *_CAL, "--output-dir", tmp_path / "out")
    assert code == EXIT_OK, err
    assert "colorcal: a frame takes" in err and "the other 1 in this process" in err


def test_busy_now_counts_the_processes_running_now():
    """Two busy processes are seen at once (the 1-minute load average would take a
    minute to show them, and as long to forget a cluster just shut down)."""
    import subprocess
    import sys
    import time

    from specutils_colorcal.batch.plan import busy_now

    spin = [subprocess.Popen([sys.executable, "-c", "import time\nt = time.time() + 5\n"
                              "while time.time() < t: pass"]) for _ in range(2)]
    try:
        time.sleep(0.3)
        assert busy_now(samples=7, interval=0.02) >= 2
    finally:
        for p in spin:
            p.kill()
            p.wait()


def test_the_default_batch_starts_its_cluster_while_it_measures(tmp_path, kai_sensor,
                                                                monkeypatch):
    """From EARLY_CLUSTER_FRAMES frames on free cores the cluster starts (in a thread)
    while the first frames are timed: used when the cost rule picks it, closed unused
    when not; the rule is given the load from before the cluster's start. On a busy
    machine nothing starts early."""
    import specutils_colorcal.batch.plan as plan
    import specutils_colorcal.batch.run as run

    frames = _frames(tmp_path / "frames", kai_sensor, 4)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    events = _cluster_here(monkeypatch)
    seen = []

    def pays(seconds, remaining, **kwargs):
        seen.append(kwargs["load"])
        return verdict, 10.0, 5.0

    monkeypatch.setattr(run, "EARLY_CLUSTER_FRAMES", 3)
    monkeypatch.setattr(plan, "cluster_pays", pays)
    monkeypatch.setattr(plan, "usable_cores", lambda: 4)
    for load, verdict, expected in (
            (1.0, True, [("start", {"n_workers": 2}), ("run", 2), ("close",)]),
            (1.0, False, [("start", {"n_workers": 2}), ("close",)]),
            (5.0, True, [("start", {"client": None, "n_workers": 2}), ("run", 2),
                         ("close",)])):
        events.clear()
        monkeypatch.setattr(plan, "busy_now", lambda: load)
        summary = calibrate_files(frames, _calibrator(kai_sensor), output_dir=tmp_path / "o",
                                  serial="auto", overwrite=True, n_workers=2)
        assert list(summary["status"]) == ["ok"] * 4
        assert events == expected
        assert seen[-1] == load
