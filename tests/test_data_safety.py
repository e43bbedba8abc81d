"""Data safety: no clobbering, no output over an input, locks, resume, checksums, signals."""

import hashlib
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from astropy.modeling import models

from specutils_colorcal import ColorWavelengthSolution
from specutils_colorcal._utils.files import (LOCK_NAME, atomic_output, check_distinct, check_input,
                                             check_output, directory_lock)
from specutils_colorcal.batch import calibrate_files, read_summary
from specutils_colorcal.cli import main
from specutils_colorcal.exceptions import (OutputExistsError, OutputLockedError,
                                           SolutionFileError, UnsafePathError)
from specutils_colorcal.frames.io import write_bayer_frame
from specutils_colorcal.simulate import linear_reference, simulate_bayer_frame

REFERENCE = "4700,7000"
_CAL = ["--sensor", "kai11002-like", "--reference", REFERENCE]
ROOT = Path(__file__).resolve().parents[1]


def _digest(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _frames(directory, sensor, n, *, seed=0):
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n):
        sim = simulate_bayer_frame(sensor, linear_reference(400), n_rows=16, seed=seed + i)
        paths.append(str(write_bayer_frame(sim.ccd, directory / f"frame{i:02d}.fits")))
    return paths


def _solution(n=500):
    model = models.Chebyshev1D(3, c0=5850.0, c1=1150.0, c2=0.5, c3=-0.1, domain=[0, n - 1])
    return ColorWavelengthSolution(model, 1e-6 * np.eye(4), n_pixels=n,
                                   meta={"sensor": "test", "input": "/data/x.fits"})


@pytest.fixture
def batch_kwargs(kai_sensor):
    import astropy.units as u

    from specutils_colorcal import ColorFractionCalibrator

    return {"calibrator": ColorFractionCalibrator(kai_sensor, [4700, 7000] * u.AA),
            "serial": True}


@pytest.fixture
def solution_file(tmp_path):
    path = tmp_path / "sol.asdf"
    _solution().write(path)
    return path


# ---------------------------------------------------------------------- 1, 6: resume
def test_resume_keeps_earlier_rows(tmp_path, kai_sensor, batch_kwargs):
    first = _frames(tmp_path / "night1", kai_sensor, 2)
    (second,) = _frames(tmp_path / "night2", kai_sensor, 1, seed=9)
    second = [str(Path(second).rename(Path(second).with_name("other.fits")))]
    out = tmp_path / "out"
    calibrate_files(first, output_dir=out, **batch_kwargs)
    summary = calibrate_files(second, output_dir=out, resume=True, **batch_kwargs)
    assert list(summary["file"]) == second  # the run's own frames are returned
    rows = read_summary(out)
    assert sorted(rows["file"]) == sorted(first + second)  # earlier rows were kept
    assert set(rows["status"]) == {"ok"}


def test_resume_refuses_a_stem_collision(tmp_path, kai_sensor, batch_kwargs, capsys):
    (old,) = _frames(tmp_path / "night1", kai_sensor, 1)
    (new,) = _frames(tmp_path / "night2", kai_sensor, 1, seed=5)  # same stem, other frame
    out = tmp_path / "out"
    calibrate_files([old], output_dir=out, **batch_kwargs)
    before = _digest(out / "frame00.asdf")
    with pytest.raises(ValueError, match="has the stem 'frame00' of .*night1.*rename the frame"):
        calibrate_files([new], output_dir=out, resume=True, **batch_kwargs)
    code = main(["batch", new, *_CAL, "--output-dir", str(out), "--serial", "--resume"])
    assert code == 2 and "earlier batch" in capsys.readouterr().err
    assert _digest(out / "frame00.asdf") == before
    assert list(read_summary(out)["file"]) == [old]
    # --overwrite says replacing it is meant
    calibrate_files([new], output_dir=out, resume=True, overwrite=True, **batch_kwargs)
    assert list(read_summary(out)["file"]) == [new]
    assert ColorWavelengthSolution.read(out / "frame00.asdf").meta["input"] == new


def test_resume_refuses_a_solution_of_another_frame_not_in_the_summary(
        tmp_path, kai_sensor, batch_kwargs):
    (frame,) = _frames(tmp_path / "f", kai_sensor, 1)
    out = tmp_path / "out"
    out.mkdir()
    _solution().write(out / "frame00.asdf")  # someone else's, input /data/x.fits
    before = _digest(out / "frame00.asdf")
    with pytest.raises(OutputExistsError, match="is not a solution of .*frame00.fits"):
        calibrate_files([frame], output_dir=out, resume=True, **batch_kwargs)
    assert _digest(out / "frame00.asdf") == before


def test_resume_recalibrates_a_kept_solution_that_no_longer_opens(
        tmp_path, kai_sensor, batch_kwargs):
    frames = _frames(tmp_path / "f", kai_sensor, 2)
    out = tmp_path / "out"
    calibrate_files(frames, output_dir=out, **batch_kwargs)
    damaged = out / "frame01.asdf"
    damaged.write_bytes(damaged.read_bytes()[: damaged.stat().st_size // 2])
    redone = []
    summary = calibrate_files(frames, output_dir=out, resume=True, **batch_kwargs,
                              progress=lambda done, total, row: redone.append(row["file"]))
    assert redone == [frames[1]]
    assert list(summary["status"]) == ["ok", "ok"]
    ColorWavelengthSolution.read(damaged)  # opens again


# ---------------------------------------------------------------------- 2: lock, no clobber
_LOCK_HOLDER = textwrap.dedent("""
    import os, sys
    from specutils_colorcal._utils.files import directory_lock

    with directory_lock(sys.argv[1]):
        print("held", flush=True)
        if sys.argv[2] == "crash":
            os._exit(1)  # no release, no clean-up: what SIGKILL or a crash leaves
        sys.stdin.readline()
""")


def _hold_lock(directory, how="hold"):
    """A second process holding the directory lock (it ends on a line of stdin)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-c", _LOCK_HOLDER, str(directory), how],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_lock_held_by_another_process_is_refused_with_its_pid(
        tmp_path, kai_sensor, batch_kwargs, capsys):
    frames = _frames(tmp_path / "f", kai_sensor, 1)
    out = tmp_path / "out"
    out.mkdir()
    proc = _hold_lock(out)
    try:
        with pytest.raises(OutputLockedError, match=rf"in use by another colorcal run \(PID "
                           rf"{proc.pid} on {socket.gethostname()}, since .*wait for it"):
            calibrate_files(frames, output_dir=out, **batch_kwargs)
        assert main(["batch", *frames, *_CAL, "--output-dir", str(out), "--serial"]) == 2
        assert f"PID {proc.pid}" in capsys.readouterr().err
        assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME]  # nothing written
    finally:
        proc.communicate("\n", timeout=60)
    assert proc.returncode == 0
    assert not (out / LOCK_NAME).exists()  # released and removed by its holder
    summary = calibrate_files(frames, output_dir=out, **batch_kwargs)  # free again
    assert list(summary["status"]) == ["ok"]


def test_the_lock_of_a_crashed_run_does_not_block_the_next(tmp_path, kai_sensor, batch_kwargs):
    frames = _frames(tmp_path / "f", kai_sensor, 1)
    out = tmp_path / "out"
    out.mkdir()
    proc = _hold_lock(out, "crash")
    proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert (out / LOCK_NAME).read_text().split()[0] == str(proc.pid)  # left behind
    summary = calibrate_files(frames, output_dir=out, **batch_kwargs)
    assert list(summary["status"]) == ["ok"]
    assert not (out / LOCK_NAME).exists()


def test_a_lock_file_naming_a_live_process_is_not_a_lock(tmp_path):
    (tmp_path / LOCK_NAME).write_text(f"{os.getpid()} {socket.gethostname()}\n")
    with directory_lock(tmp_path) as lock:  # only the operating system's lock counts
        assert lock.read_text().split()[0] == str(os.getpid())
    assert not lock.exists()


def test_lock_is_exclusive_between_threads_while_held(tmp_path):
    import threading

    errors = []

    def second():
        try:
            with directory_lock(tmp_path):
                errors.append(None)  # pragma: no cover - the failure this test catches
        except OutputLockedError as exc:
            errors.append(exc)

    with directory_lock(tmp_path) as lock:
        assert lock.read_text().split() == [str(os.getpid()), socket.gethostname()]
        thread = threading.Thread(target=second)
        thread.start()
        thread.join(60)
        with pytest.raises(OutputLockedError, match=f"PID {os.getpid()} "):
            with directory_lock(tmp_path):
                pass  # pragma: no cover
    assert len(errors) == 1 and isinstance(errors[0], OutputLockedError)
    assert not lock.exists()
    with directory_lock(tmp_path):  # released: the next run takes it
        pass


def test_no_clobber_when_the_output_appears_during_the_write(tmp_path):
    target = tmp_path / "out.txt"
    with pytest.raises(OutputExistsError, match="created meanwhile"):
        with atomic_output(target) as tmp:
            Path(tmp).write_text("mine")
            target.write_text("theirs")  # another process, between check and rename
    assert target.read_text() == "theirs"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


# ---------------------------------------------------------------------- 3: checksums
def _blocks(data):
    return [i for i in range(len(data)) if data.startswith(b"\xd3BLK", i)]


def test_a_flipped_bit_in_a_block_is_refused(solution_file, tmp_path, capsys):
    data = bytearray(solution_file.read_bytes())
    for start in _blocks(bytes(data)):
        flipped = bytearray(data)
        flipped[start + 60] ^= 0x01  # in the block's data (header: 6 + 48 bytes)
        bad = tmp_path / "flipped.asdf"
        bad.write_bytes(bytes(flipped))
        with pytest.raises(SolutionFileError, match="does not match its checksum"):
            ColorWavelengthSolution.read(bad)
    assert _blocks(bytes(data))  # the test did test something


@pytest.mark.parametrize("fraction", [0.2, 0.5, 0.9, 0.99])
def test_a_truncated_solution_is_refused(solution_file, tmp_path, fraction, capsys):
    data = solution_file.read_bytes()
    bad = tmp_path / "cut.asdf"
    bad.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(SolutionFileError, match="damaged|truncated|checksum"):
        ColorWavelengthSolution.read(bad)
    spectrum = tmp_path / "spec.fits"
    from astropy.io import fits

    fits.PrimaryHDU(np.ones(500)).writeto(spectrum)
    assert main(["apply", str(bad), str(spectrum), "--output", str(tmp_path / "o.fits")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cut.asdf" in err
    assert not (tmp_path / "o.fits").exists()


def test_every_block_is_written_with_a_checksum(solution_file):
    data = solution_file.read_bytes()
    starts = _blocks(data)
    assert starts
    for start in starts:  # magic 4, header size 2, flags 4, compression 4, sizes 3 x 8
        checksum = data[start + 6 + 32: start + 6 + 48]
        assert checksum != b"\0" * 16


# ---------------------------------------------------------------------- 4: outputs vs inputs
@pytest.fixture
def cli_files(tmp_path, small_frame):
    out = {"frame": write_bayer_frame(small_frame.ccd, tmp_path / "frame.fits")}
    out["solution"] = tmp_path / "sol.asdf"
    _solution(1000).write(out["solution"])
    from astropy.io import fits

    out["spectrum"] = tmp_path / "spec.fits"
    fits.PrimaryHDU(np.ones(1000)).writeto(out["spectrum"])
    out["summary"] = tmp_path / "summary.ecsv"
    out["summary"].write_text("# %ECSV 1.0\n# ---\n# datatype:\n# - {name: a, datatype: "
                              "int64}\na\n1\n")
    return out


SAME_FILE = [
    pytest.param(["calibrate", "{frame}", *_CAL, "--output", "{frame}", "--overwrite"],
                 id="calibrate-output-is-the-frame"),
    pytest.param(["calibrate", "{frame}", *_CAL, "--output", "{tmp}/x.png", "--plot",
                  "{tmp}/x.png"], id="calibrate-output-is-the-plot"),
    pytest.param(["calibrate", "{frame}", *_CAL, "--output", "{link}", "--overwrite"],
                 id="calibrate-output-is-a-symlink-to-the-frame"),
    pytest.param(["calibrate", "{frame}", *_CAL, "--output", "{hardlink}", "--overwrite"],
                 id="calibrate-output-is-a-hard-link-to-the-frame"),
    pytest.param(["apply", "{solution}", "{spectrum}", "--output", "{solution}",
                  "--overwrite"], id="apply-output-is-the-solution"),
    pytest.param(["apply", "{solution}", "{spectrum}", "--output", "{spectrum}",
                  "--overwrite"], id="apply-output-is-the-spectrum"),
    pytest.param(["drift", "{summary}", "--plot", "{summary}", "--overwrite"],
                 id="drift-plot-is-the-summary"),
    pytest.param(["characterize", "--arc", "{frame}", "--lines", "neon", "--output",
                  "{frame}", "--overwrite"], id="characterize-output-is-the-arc"),
    pytest.param(["characterize", "--arc", "{frame}", "--lines", "neon", "--output",
                  "{tmp}/s.ecsv", "--plot", "{tmp}/s.ecsv"], id="characterize-output-is-plot"),
    pytest.param(["badpix", "{frame}", "--output", "{frame}", "--overwrite"],
                 id="badpix-output-is-the-dark"),
]


@pytest.mark.parametrize("argv", SAME_FILE)
def test_an_output_that_is_an_input_or_another_output_is_refused(
        argv, tmp_path, cli_files, capsys):
    link = tmp_path / "link.asdf"
    link.symlink_to(cli_files["frame"])
    hardlink = tmp_path / "hard.asdf"
    os.link(cli_files["frame"], hardlink)
    names = {**{k: str(v) for k, v in cli_files.items()}, "tmp": str(tmp_path),
             "link": str(link), "hardlink": str(hardlink)}
    argv = [a.format(**names) for a in argv]
    before = {p: _digest(p) for p in cli_files.values()}
    listing = sorted(p.name for p in tmp_path.iterdir())
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and "is the same file as" in err, err
    assert {p: _digest(p) for p in cli_files.values()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == listing  # nothing written


def test_check_distinct_names_both_and_compares_resolved_paths(tmp_path):
    a = tmp_path / "a.fits"
    a.write_bytes(b"x")
    with pytest.raises(UnsafePathError, match=r"--output .*a.fits is the same file as an "
                       r"input \(FRAME .*a.fits\)"):
        check_distinct([("FRAME", a)], [("--output", tmp_path / "sub" / ".." / "a.fits")])
    with pytest.raises(UnsafePathError, match="same file as an output"):
        check_distinct([], [("--output", tmp_path / "b"), ("--plot", tmp_path / "b")])
    check_distinct([("FRAME", a), ("FRAME", None)], [("--output", tmp_path / "b"),
                                                     ("--plot", None)])


# ---------------------------------------------------------------------- 5, 9: file kinds
@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_only_regular_files_are_written_or_replaced(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    for target, kind in ((fifo, "FIFO"), (Path(os.devnull), "character device"),
                         (tmp_path, "directory")):
        with pytest.raises(UnsafePathError, match=kind):
            check_output(target, overwrite=True)
        with pytest.raises(UnsafePathError, match=kind):
            with atomic_output(target, overwrite=True):
                pass  # pragma: no cover
    assert fifo.exists() and not fifo.is_file()
    with pytest.raises(UnsafePathError, match="empty"):
        check_output("", overwrite=True)
    (tmp_path / "f").write_text("x")
    with pytest.raises(UnsafePathError, match="is a file, not a directory"):
        check_output(tmp_path / "f" / "out.asdf", overwrite=True)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_overwrite_onto_a_fifo_or_device_is_refused_on_the_command_line(
        tmp_path, cli_files, capsys):
    fifo = tmp_path / "out.fits"
    os.mkfifo(fifo)
    for target in (fifo, os.devnull):
        code = main(["apply", str(cli_files["solution"]), str(cli_files["spectrum"]),
                     "--output", str(target), "--overwrite"])
        err = capsys.readouterr().err
        assert code == 2 and "only a regular file may be written" in err, err
    assert not fifo.is_file() and fifo.exists()


def test_inputs_must_be_regular_files(tmp_path):
    with pytest.raises(UnsafePathError, match="character device, not a regular file"):
        check_input("/dev/zero")
    with pytest.raises(UnsafePathError, match="directory"):
        check_input(tmp_path)
    with pytest.raises(FileNotFoundError, match="no such file"):
        check_input(tmp_path / "absent.fits")


INPUT_KINDS = [
    pytest.param(["calibrate", "{bad}", *_CAL], id="calibrate"),
    pytest.param(["calibrate", "{frame}", *_CAL, "--flat", "{bad}"], id="calibrate-flat"),
    pytest.param(["calibrate", "{frame}", "--sensor", "{bad}", "--reference", REFERENCE],
                 id="calibrate-sensor"),
    pytest.param(["apply", "{solution}", "{bad}", "--output", "{tmp}/o.fits"],
                 id="apply-spectrum"),
    pytest.param(["apply", "{bad}", "{spectrum}", "--output", "{tmp}/o.fits"],
                 id="apply-solution"),
    pytest.param(["batch", "{bad}", *_CAL, "--output-dir", "{tmp}/b", "--serial"], id="batch"),
    pytest.param(["drift", "{bad}"], id="drift"),
    pytest.param(["characterize", "--arc", "{bad}", "--lines", "neon", "--output",
                  "{tmp}/s.ecsv"], id="characterize"),
    pytest.param(["badpix", "{bad}", "--output", "{tmp}/m.fits"], id="badpix"),
    pytest.param(["rv", "{bad}", *_CAL, "--template", "{spectrum}", "--serial"], id="rv"),
    pytest.param(["rv", "{frame}", *_CAL, "--template", "{bad}", "--serial"], id="rv-template"),
    pytest.param(["sensors", "show", "{bad}"], id="sensors-show"),
    pytest.param(["simulate", "--runs", "2", "--sensor", "{bad}"], id="simulate"),
]


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
@pytest.mark.parametrize("kind", ["fifo", "/dev/zero", "directory"])
@pytest.mark.parametrize("argv", INPUT_KINDS)
def test_every_command_refuses_inputs_that_are_not_regular_files(argv, kind, tmp_path,
                                                                 cli_files, capsys):
    if kind == "fifo":
        bad = tmp_path / "pipe.fits"
        os.mkfifo(bad)  # reading it would block forever
    elif kind == "directory":
        bad = tmp_path / "dir.fits"
        bad.mkdir()
    else:
        bad = Path(kind)  # reading it would grow without bound
    names = {**{k: str(v) for k, v in cli_files.items()}, "tmp": str(tmp_path),
             "bad": str(bad)}
    listing = sorted(p.name for p in tmp_path.iterdir())
    code = main([a.format(**names) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    expected = ("no such batch summary" if argv[0] == "drift" and kind == "directory"
                else "not a regular file")  # drift reads DIR/summary.ecsv of a directory
    assert err.count("\n") == 1 and expected in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == listing


# ---------------------------------------------------------------------- 7: signals
_SLOW_WRITER = textwrap.dedent("""
    import signal, sys, time
    # a process started in the background inherits SIGINT ignored; Ctrl-C in a terminal
    # raises KeyboardInterrupt, so make it do so here whatever started the tests
    signal.signal(signal.SIGINT, signal.default_int_handler)
    import specutils_colorcal.cli.simulate as cli_simulate
    from specutils_colorcal._utils.files import atomic_output
    from specutils_colorcal.cli import main

    def slow(args):
        with atomic_output(args.output_dir + "/out.bin") as tmp:
            with open(tmp, "wb") as fh:
                fh.write(b"partial")
            print("writing", flush=True)
            time.sleep(60)
        return 0

    cli_simulate._cmd_demo = slow
    sys.exit(main(["demo", "--output-dir", sys.argv[1]]))
""")


@pytest.mark.parametrize("signum, status, text", [
    (signal.SIGTERM, 128 + signal.SIGTERM, "colorcal: terminated by signal"),
    (signal.SIGINT, 130, "colorcal: interrupted"),
])
def test_signals_remove_temporaries_and_exit_in_one_line(tmp_path, signum, status, text):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-c", _SLOW_WRITER, str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                            text=True)
    try:
        assert proc.stdout.readline().strip() == "writing"
        assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".part")]
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == status, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(text), err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # neither the temporary nor the output


# ---------------------------------------------------------------------- 8: alias bombs
def _alias_bomb(path, levels=9, width=9):
    lines = ["#ASDF 1.0.0", "#ASDF_STANDARD 1.5.0", "%YAML 1.1",
             "%TAG ! tag:stsci.edu:asdf/", "--- !core/asdf-1.1.0",
             "l0: &l0 [" + ", ".join(["lol"] * width) + "]"]
    for i in range(1, levels):
        lines.append(f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * width) + "]")
    lines += ["meta: {format: specutils-colorcal solution, format_version: 1}", "..."]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_yaml_alias_bomb_is_refused_without_expanding_it(tmp_path):
    bomb = _alias_bomb(tmp_path / "bomb.asdf")
    assert bomb.stat().st_size < 1500
    code = ("import sys\nfrom specutils_colorcal import ColorWavelengthSolution as C\n"
            "try:\n    C.read(sys.argv[1])\nexcept Exception as e:\n"
            "    print(type(e).__name__, e)\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    start = time.monotonic()
    try:
        result = subprocess.run([sys.executable, "-c", code, str(bomb)], env=env, text=True,
                                capture_output=True, timeout=120)
    except subprocess.TimeoutExpired:  # pragma: no cover - the failure this test catches
        pytest.fail(f"reading a {bomb.stat().st_size}-byte alias bomb did not finish "
                    f"in {time.monotonic() - start:.0f} s")
    assert result.stdout.startswith("SolutionFileError"), result
    assert "aliases" in result.stdout


# ---------------------------------------------------------------------- 16: reproducible
@pytest.mark.slow
def test_asdf_outputs_are_byte_reproducible_across_processes(tmp_path):
    code = textwrap.dedent("""
        import sys
        import numpy as np
        from astropy.modeling import models
        from specutils_colorcal import ColorWavelengthSolution
        model = models.Chebyshev1D(3, c0=5850.0, c1=1150.0, c2=0.5, c3=-0.1,
                                   domain=[0, 499])
        ColorWavelengthSolution(model, 1e-6 * np.eye(4), n_pixels=500,
                                meta={"sensor": "test"}).write(sys.argv[1])
    """)
    digests = set()
    for i, seed in enumerate(("0", "1", "2", "3")):  # hash seeds order sets differently
        env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONHASHSEED=seed)
        path = tmp_path / f"s{i}.asdf"
        subprocess.run([sys.executable, "-c", code, str(path)], env=env, check=True,
                       timeout=120)
        digests.add(_digest(path))
    assert len(digests) == 1
