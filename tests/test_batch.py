"""Batch calibration (serial, local cluster, external scheduler), faults, resume, drift."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import astropy.units as u
import numpy as np
import pytest
from astropy.io import fits

from specutils_colorcal import ColorFractionCalibrator, ColorWavelengthSolution, SensorResponse
from specutils_colorcal.batch import (SUMMARY_NAME, calibrate_files, drift_series, plot_drift,
                                      read_summary)
from specutils_colorcal.cli import EXIT_OK, EXIT_PARTIAL, EXIT_USAGE, main
from specutils_colorcal.detector import Detector
from specutils_colorcal.frames.io import read_bayer_frame, write_bayer_frame
from specutils_colorcal.extract import ExtractionOptions
from specutils_colorcal.simulate import linear_reference, simulate_bayer_frame


def kai_calibrator(sensor, **window):
    """The calibrator of these tests (the window's options given)."""
    return ColorFractionCalibrator(sensor, [4700, 7000] * u.AA,
                                   extraction=ExtractionOptions(**window))


C_M_S = 299792458.0
N_COLUMNS, N_ROWS = 400, 16
REFERENCE = "4700,7000"

# Known, harmless messages of distributed when clusters stop (narrowly allowed).
DASK_SHUTDOWN_WARNINGS = [
    "ignore:.*[Cc]losing.*:UserWarning",
    "ignore:.*Port .* is already in use.*:UserWarning",
]


def _write_frames(directory, sensor, n, *, seed=0, columns=N_COLUMNS, rows=N_ROWS,
                  detector=None, velocities=None):
    directory.mkdir(parents=True, exist_ok=True)
    ref = linear_reference(columns)
    paths = []
    for i in range(n):
        v = 0.0 if velocities is None else velocities[i]
        sim = simulate_bayer_frame(sensor, ref * (1 + v / C_M_S), detector, n_rows=rows,
                                   seed=seed + i)
        sim.ccd.meta["DATE-OBS"] = f"2026-02-01T{i // 60:02d}:{i % 60:02d}:00"
        paths.append(str(write_bayer_frame(sim.ccd, directory / f"frame{i:02d}.fits")))
    return paths


def _no_partial_files(directory):
    return [p.name for p in Path(directory).iterdir() if p.name.endswith(".part")]


@pytest.fixture
def frames(tmp_path, kai_sensor):
    return _write_frames(tmp_path / "frames", kai_sensor, 3)


def _check_solutions(summary, out):
    assert list(summary["status"]) == ["ok"] * len(summary)
    assert "converged" not in summary.colnames  # "ok" rows converged; failures say why
    for row in summary:
        sol = ColorWavelengthSolution.read(row["solution"])
        assert Path(row["solution"]) == out / (Path(row["file"]).stem + ".asdf")
        assert sol.n_pixels == N_COLUMNS
        assert sol.meta["input"] == row["file"]
        np.testing.assert_allclose(sol.rv_precision.to_value(u.m / u.s), row["rv_precision"],
                                   rtol=1e-9)
        # the truth is the reference: the zero point is consistent with zero
        assert abs(row["zero_point"]) < 5 * row["rv_precision"]
        assert row["degree"] == 3 and row["reduced_chi2"] > 0
        assert row["date_obs"].startswith("2026-02-01T")


# ---------------------------------------------------------------------- serial, cluster
def test_serial(frames, tmp_path, kai_sensor):
    out = tmp_path / "out"
    summary = calibrate_files(frames, kai_calibrator(kai_sensor),
                              output_dir=out, serial=True)
    _check_solutions(summary, out)
    on_disk = read_summary(out / SUMMARY_NAME)
    assert list(on_disk["file"]) == [os.path.abspath(f) for f in frames]
    assert on_disk["zero_point"].unit == u.m / u.s
    assert summary.meta["startup"] == 0.0


def test_relative_paths_are_resolved(frames, tmp_path, kai_sensor, monkeypatch):
    monkeypatch.chdir(Path(frames[0]).parent)
    summary = calibrate_files([Path(f).name for f in frames[:1]], kai_calibrator(kai_sensor),
                              output_dir="../rel",
                              serial=True)
    assert summary["file"][0] == frames[0]
    assert (tmp_path / "rel" / "frame00.asdf").is_file()


@pytest.mark.slow
@pytest.mark.filterwarnings(*DASK_SHUTDOWN_WARNINGS)
def test_local_cluster(frames, tmp_path, kai_sensor):
    out = tmp_path / "out"
    summary = calibrate_files(frames, kai_calibrator(kai_sensor),
                              output_dir=out, n_workers=1)
    _check_solutions(summary, out)
    assert len(set(summary["pid"])) == 1 and summary["pid"][0] != os.getpid()
    assert summary.meta["startup"] > 0


def test_existing_outputs_need_overwrite(frames, tmp_path, kai_sensor, capsys):
    out = tmp_path / "out"
    args = ["batch", *frames, "--sensor", "kai11002-like", "--reference", REFERENCE,
            "--output-dir", str(out), "--serial"]
    assert main(args) == EXIT_OK
    capsys.readouterr()
    assert main(args) == EXIT_USAGE
    err = capsys.readouterr().err
    assert err.startswith("colorcal: error: ") and "exists" in err and err.count("\n") == 1
    assert main(args + ["--overwrite"]) == EXIT_OK


@pytest.mark.parametrize("extra, message", [
    (["--scheduler", "tcp://127.0.0.1:1", "--scheduler-file", "s.json"], "not both"),
    (["--serial", "--scheduler", "tcp://127.0.0.1:1"], "--serial"),
    (["--n-workers", "0"], "--n-workers"),
    (["--rows", "x"], "--rows"),
])
def test_usage_errors(frames, tmp_path, capsys, extra, message):
    args = ["batch", *frames, "--sensor", "kai11002-like", "--reference", REFERENCE,
            "--output-dir", str(tmp_path / "out"), *extra]
    assert main(args) == EXIT_USAGE
    err = capsys.readouterr().err
    assert err.startswith("colorcal: error: ") and message in err and err.count("\n") == 1


# ---------------------------------------------------------------------- faults, resume
@pytest.fixture
def faulty_batch(tmp_path, kai_sensor):
    paths = _write_frames(tmp_path / "frames", kai_sensor, 10)
    truncated, all_nan = paths[3], paths[7]
    size = os.path.getsize(truncated)
    with open(truncated, "r+b") as fh:
        fh.truncate(size // 2)
    data = np.full((N_ROWS, N_COLUMNS), np.nan)
    fits.PrimaryHDU(data, fits.Header({"BAYERPAT": "RGGB", "BUNIT": "adu", "GAIN": 3.66,
                                       "DATE-OBS": "2026-02-01T00:07:00"})).writeto(
        all_nan, overwrite=True)
    return paths, truncated, all_nan


def test_faults(faulty_batch, tmp_path, capsys):
    paths, truncated, all_nan = faulty_batch
    out = tmp_path / "out"
    status = main(["batch", *paths, "--sensor", "kai11002-like", "--reference", REFERENCE,
                   "--output-dir", str(out), "--serial", "--json"])
    assert status == EXIT_PARTIAL
    report = json.loads(capsys.readouterr().out)
    assert report["n_ok"] == 8 and report["n_failed"] == 2
    solutions = sorted(p.name for p in out.glob("*.asdf"))
    assert len(solutions) == 8
    assert "frame03.asdf" not in solutions and "frame07.asdf" not in solutions
    assert _no_partial_files(out) == []
    summary = read_summary(out / SUMMARY_NAME)
    failed = summary[summary["status"] == "failed"]
    assert sorted(failed["file"]) == sorted([truncated, all_nan])
    reasons = {r["file"]: r["error"] for r in failed}
    assert "FrameError" in reasons[truncated] and "truncated" in reasons[truncated].lower()
    assert "NaN" in reasons[all_nan]
    assert all(r["solution"] == "" for r in failed)


def test_resume_redoes_only_missing(tmp_path, kai_sensor):
    paths = _write_frames(tmp_path / "frames", kai_sensor, 6)
    out = tmp_path / "out"
    common = dict(calibrator=kai_calibrator(kai_sensor), output_dir=out,
                  serial=True)
    calibrate_files(paths, **common)
    kept = out / "frame00.asdf"
    mtime = kept.stat().st_mtime_ns
    for name in ("frame02.asdf", "frame04.asdf"):
        (out / name).unlink()
    redone = []
    summary = calibrate_files(paths, resume=True, **common,
                              progress=lambda done, total, row: redone.append(row["file"]))
    assert sorted(Path(f).name for f in redone) == ["frame02.fits", "frame04.fits"]
    assert list(summary["status"]) == ["ok"] * 6
    assert kept.stat().st_mtime_ns == mtime
    assert all(Path(s).is_file() for s in summary["solution"])


def test_interrupted_batch_leaves_no_partial_output_and_resumes(tmp_path, kai_sensor):
    paths = _write_frames(tmp_path / "frames", kai_sensor, 6)
    out = tmp_path / "out"
    common = dict(calibrator=kai_calibrator(kai_sensor), output_dir=out,
                  serial=True)

    def interrupt(done, total, row):
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        calibrate_files(paths, progress=interrupt, **common)
    assert _no_partial_files(out) == []
    assert len(read_summary(out / SUMMARY_NAME)) == 3
    assert len(list(out.glob("*.asdf"))) == 3
    redone = []
    summary = calibrate_files(paths, resume=True, **common,
                              progress=lambda done, total, row: redone.append(row["file"]))
    assert len(redone) == 3 and list(summary["status"]) == ["ok"] * 6


def test_failure_while_writing_leaves_nothing(frames, tmp_path, kai_sensor, monkeypatch):
    import asdf

    def broken_write(self, fd, *args, **kwargs):  # the solution is serialised to a buffer
        if hasattr(fd, "write"):
            fd.write(b"#ASDF half")
        else:
            Path(fd).write_bytes(b"#ASDF half")
        raise OSError("disk full")

    monkeypatch.setattr(asdf.AsdfFile, "write_to", broken_write)
    out = tmp_path / "out"
    summary = calibrate_files(frames, kai_calibrator(kai_sensor),
                              output_dir=out, serial=True)
    assert set(summary["status"]) == {"failed"}
    assert all("disk full" in e for e in summary["error"])
    assert sorted(p.name for p in out.iterdir()) == [SUMMARY_NAME]


# ---------------------------------------------------------------------- external cluster
def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_port(port, proc, timeout=60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"dask scheduler exited with status {proc.returncode}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise TimeoutError(f"no dask scheduler on port {port} after {timeout} s")


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    """A `dask scheduler` and one `dask worker` (with its nanny) as subprocesses."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    log = tmp_path_factory.mktemp("dask-logs")
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    procs = []
    try:
        with open(log / "scheduler.log", "w") as fh:
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host",
                 "127.0.0.1", "--port", str(port), "--no-dashboard"],
                stdout=fh, stderr=subprocess.STDOUT, env=env))
        _wait_port(port, procs[0])
        with open(log / "worker.log", "w") as fh:
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", address, "--host",
                 "127.0.0.1", "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
                stdout=fh, stderr=subprocess.STDOUT, env=env))
        from distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(1, timeout=60)
        yield address
    finally:
        for proc in reversed(procs):
            proc.terminate()
        for proc in reversed(procs):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


@pytest.mark.slow
@pytest.mark.filterwarnings(*DASK_SHUTDOWN_WARNINGS)
def test_external_scheduler(dask_cluster, frames, tmp_path, capsys):
    out = tmp_path / "out"
    status = main(["batch", *frames, "--sensor", "kai11002-like", "--reference", REFERENCE,
                   "--output-dir", str(out), "--scheduler", dask_cluster, "--json"])
    assert status == EXIT_OK, capsys.readouterr().err
    report = json.loads(capsys.readouterr().out)
    assert report["n_ok"] == 3
    summary = read_summary(out / SUMMARY_NAME)
    _check_solutions(summary, out)
    assert os.getpid() not in set(summary["pid"])


@pytest.mark.slow
@pytest.mark.filterwarnings(*DASK_SHUTDOWN_WARNINGS)
def test_killed_worker_still_completes(dask_cluster, tmp_path, kai_sensor):
    """SIGKILL the worker process mid-batch: its nanny restarts it, Dask reruns."""
    from distributed import Client

    paths = _write_frames(tmp_path / "frames", kai_sensor, 10, columns=2000, rows=48)
    with Client(dask_cluster, timeout=60) as client:
        client.wait_for_workers(1, timeout=60)
        victim = next(iter(client.run(os.getpid).values()))

        def kill_once(done, total, row):
            if done == 1:
                os.kill(victim, signal.SIGKILL)

        summary = calibrate_files(paths, kai_calibrator(kai_sensor),
                                  output_dir=tmp_path / "out", client=client,
                                  progress=kill_once)
    assert list(summary["status"]) == ["ok"] * 10, list(summary["error"])
    assert len(list((tmp_path / "out").glob("*.asdf"))) == 10
    assert any(pid != victim for pid in summary["pid"])


# ---------------------------------------------------------------------- drift
def test_drift_recovered(tmp_path, kai_sensor, capsys):
    n = 30
    truth = np.linspace(0.0, 300.0, n)  # m/s, one frame per hour
    detector = Detector(well_depth=3e7, read_noise=30.0, bits=16)  # bright lamp, stacked
    paths = _write_frames(tmp_path / "frames", kai_sensor, n, seed=100, rows=32,
                          detector=detector, velocities=truth)
    for i, p in enumerate(paths):  # one frame an hour
        fits.setval(p, "DATE-OBS", value=f"2026-02-{1 + i // 24:02d}T{i % 24:02d}:00:00")
    out = tmp_path / "out"
    summary = calibrate_files(paths, kai_calibrator(kai_sensor),
                              output_dir=out, serial=True)
    assert list(summary["status"]) == ["ok"] * n, list(summary["error"])
    series = drift_series(out / SUMMARY_NAME)
    assert len(series) == n
    np.testing.assert_allclose(series["hours"].to_value(u.h), np.arange(n))
    slope, err = series.meta["zero_point_slope"], series.meta["zero_point_slope_err"]
    true_slope = 300.0 / (n - 1)
    assert abs(slope - true_slope) < 3 * err
    assert slope > 2 * err  # the drift is detected, not only consistent
    # per-frame errors are honest: the scatter about the true drift matches them
    offset = np.average(series["zero_point"].value - truth,
                        weights=1 / series["zero_point_err"].value ** 2)
    pull = (series["zero_point"].value - truth - offset) / series["zero_point_err"].value
    assert 0.3 < np.std(pull) < 1.5
    # a velocity shift scales the dispersion by v/c: at most 1 ppm here
    assert np.all(np.abs(series["dispersion_change_ppm"]) <
                  5 * series["dispersion_change_ppm_err"] + 1.0)

    plot = tmp_path / "drift.png"
    assert main(["drift", str(out / SUMMARY_NAME), "--plot", str(plot), "--json"]) == EXIT_OK
    report = json.loads(capsys.readouterr().out)
    assert report["n_frames"] == n and report["plot"] == str(plot)
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["drift", str(out / SUMMARY_NAME), "--plot", str(plot)]) == EXIT_USAGE
    assert "exists" in capsys.readouterr().err
    fig = plot_drift(summary)
    assert len(fig.axes) == 2 and len(fig.axes[0].lines) >= 1


def test_drift_needs_dates(tmp_path, capsys):
    from astropy.table import Table

    path = tmp_path / SUMMARY_NAME
    Table({"file": ["a"], "status": ["failed"], "date_obs": [""], "zero_point": [np.nan],
           "rv_precision": [np.nan]}).write(path, format="ascii.ecsv")
    assert main(["drift", str(path)]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert err.startswith("colorcal: error: ") and "DATE-OBS" in err


def test_batch_relative_columns_and_drift_reference(tmp_path, kai_sensor, capsys):
    """With a characterised sensor and a reference solution the summary has the absolute
    and the relative columns; drift reports changes from the batch's reference, the
    first frame, or --reference-solution."""
    unc = {c: 1e-3 * kai_sensor.qe_table(c) + 1e-5 for c in kai_sensor.colors}
    sensor = SensorResponse(kai_sensor.wavelength, {c: kai_sensor.qe_table(c)
                                                    for c in kai_sensor.colors},
                            uncertainty=unc, meta={"err_correlation_length": "100 Angstrom"})
    sensor_file = tmp_path / "char.ecsv"
    sensor.write(sensor_file)
    velocities = [0.0, 3000.0, 6000.0]
    detector = Detector(well_depth=3e7, read_noise=30.0, bits=16)
    paths = _write_frames(tmp_path / "frames", kai_sensor, 3, seed=300, detector=detector,
                          velocities=velocities)
    ref_out = tmp_path / "ref.asdf"
    assert main(["calibrate", paths[0], "--sensor", str(sensor_file), "--reference", REFERENCE,
                 "--output", str(ref_out), "--json"]) == EXIT_OK
    capsys.readouterr()
    out = tmp_path / "out"
    assert main(["batch", *paths, "--sensor", str(sensor_file), "--reference", REFERENCE,
                 "--output-dir", str(out), "--serial", "--reference-solution", str(ref_out),
                 "--json"]) == EXIT_OK
    capsys.readouterr()
    summary = read_summary(out)
    assert np.all(summary["rv_accuracy"] > summary["rv_precision"])
    rel = summary["relative_zero_point"]
    # frame 0 is the reference's own frame: change 0 (same data, errors added)
    assert abs(rel[0]) < 1e-6
    err = summary["relative_zero_point_err"]
    for i, v in enumerate(velocities):
        assert abs(rel[i] - v) < 4 * err[i] + 1e-6
    # the common sensor error removed: the change's total error is its statistical one
    acc = summary["relative_zero_point_accuracy"]
    assert np.all(acc < 1.05 * err) and np.all(acc >= err)
    assert np.all(summary["rv_accuracy"] > 1.5 * summary["rv_precision"])

    assert main(["drift", str(out), "--json"]) == EXIT_OK
    report = json.loads(capsys.readouterr().out)
    assert report["relative_to"] == "the batch's reference solution"
    assert report["relative"][2]["zero_point_m_s"] == pytest.approx(rel[2])
    series = drift_series(out, reference_solution=summary["solution"][1])
    assert series.meta["relative_to"] == summary["solution"][1]
    assert abs(series["relative_zero_point"][1].value) < 1e-6
    # a summary without the relative columns: relative to the first frame
    plain = tmp_path / "plain"
    calibrate_files(paths, kai_calibrator(kai_sensor),
                    output_dir=plain, serial=True)
    series = drift_series(plain)
    assert series.meta["relative_to"].startswith("first frame")
    assert np.all(np.isnan(series["relative_zero_point_accuracy"]))  # uncharacterised
    assert abs(series["relative_zero_point"][2].value - 6000.0) < \
        4 * series["relative_zero_point_err"][2].value
    assert main(["drift", str(plain)]) == EXIT_OK
    assert "systematic: unknown" in capsys.readouterr().out


@pytest.mark.parametrize("rows", [slice(44, 76), None])
def test_batch_fits_what_calibrate_fits(tmp_path, kai_sensor, rows):
    """A batch frame is read and fitted as ``colorcal calibrate`` fits it: with the given
    rows, their sidebands too (a +40 ADU offset is measured and removed), and without,
    the trace found in the whole frame; the solution equals the in-memory whole-frame
    fit's."""
    sim = simulate_bayer_frame(kai_sensor, linear_reference(N_COLUMNS), n_rows=120,
                               trace_center=60.0, trace_sigma=4.0, seed=5)
    ccd = sim.ccd.copy()
    ccd.data = ccd.data + 40.0
    path = str(write_bayer_frame(ccd, tmp_path / "frame.fits"))
    out = tmp_path / "out"
    summary = calibrate_files([path], kai_calibrator(kai_sensor, rows=rows), output_dir=out,
                              serial=True)
    assert list(summary["status"]) == ["ok"]
    batch = ColorWavelengthSolution.read(summary["solution"][0])
    direct = ColorFractionCalibrator(kai_sensor, [4700, 7000] * u.AA).fit(
        read_bayer_frame(path), rows=rows)
    assert batch.meta["background"]["method"] == "sidebands"
    np.testing.assert_allclose(batch.wavelength().value, direct.wavelength().value,
                               rtol=0, atol=1e-9)
    assert batch.rv_precision.value == pytest.approx(direct.rv_precision.value, rel=1e-9)


# ---------------------------------------------------------------------- serial or Dask
@pytest.mark.parametrize("kwargs, serial, message", [
    ({}, True, "colorcal: 127 frames: calibrating them in this process"),
    ({"n_frames": 128}, False, "starting a local Dask cluster of 3 worker processes for 128"),
    ({"serial": True, "n_frames": 500}, True, ""),
    ({"n_workers": 2}, False, "starting a local Dask cluster of 2 worker processes for 127"),
    ({"scheduler": "tcp://host:8786"}, False,
     "colorcal: sending 127 frames to the Dask scheduler tcp://host:8786"),
    ({"verb": "measuring", "n_frames": 1}, True, "colorcal: 1 frames: measuring them"),
], ids=["below", "at-break-even", "serial", "n-workers", "scheduler", "verb"])
def test_plan_execution(kwargs, serial, message, monkeypatch):
    """One rule for batch and rv: serial below SERIAL_BELOW frames unless told otherwise."""
    from specutils_colorcal.batch.plan import SERIAL_BELOW, plan_execution

    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    assert SERIAL_BELOW == 128  # from the break-even measured (docs/benchmarks.rst)
    kwargs = {"n_frames": SERIAL_BELOW - 1, "default_workers": 3, **kwargs}
    plan = plan_execution(kwargs.pop("n_frames"), **kwargs)
    assert plan.serial is serial
    assert message in plan.message if message else plan.message == ""


def test_plan_execution_follows_the_environment_and_refuses_bad_counts(monkeypatch):
    from specutils_colorcal.batch.plan import plan_execution

    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "tcp://env:8786")
    plan = plan_execution(2)
    assert not plan.serial and "tcp://env:8786" in plan.message
    assert plan_execution(2, serial=True).serial
    with pytest.raises(ValueError, match="n_frames must be a count"):
        plan_execution(-1)
    with pytest.raises(ValueError, match="n_frames must be a count"):
        plan_execution(2.5)


@pytest.mark.filterwarnings(*DASK_SHUTDOWN_WARNINGS)
# (an in-process cluster's unbound TCP socket may be collected during this test)
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_workers_that_cannot_calibrate_fail_the_batch_at_once(monkeypatch):
    """A cluster whose workers cannot run a calibration (here: the start-up calibration
    raises, as a worker that cannot import the package does) is refused with the
    workers' error, instead of a batch that waits for ever for workers that died."""
    from distributed import LocalCluster

    import specutils_colorcal.batch.run as run
    from specutils_colorcal.exceptions import CalibrationError

    def broken():
        raise SyntaxError("invalid syntax (assemble.py, line 16)")

    monkeypatch.setattr(run, "_warm_up", broken)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster:
        with pytest.raises(CalibrationError, match=r"workers cannot calibrate a frame: .*"
                           r"SyntaxError: invalid syntax \(assemble.py.*--serial"):
            run.Cluster(scheduler=cluster.scheduler_address)
